use crate::exit;
use std::path::PathBuf;

/// Every file is checked and every error printed, then one exit code.
pub fn main(files: &[PathBuf]) -> u8 {
    let mut bad = false;
    for f in files {
        match halo_config::check(f) {
            Ok(None) => println!("{}: ok (fragment, for include)", f.display()),
            Ok(Some(a)) => println!(
                "{}: ok ({}, {} cameras, link {})",
                f.display(),
                a.vehicle.name,
                a.cameras.len(),
                a.link.address
            ),
            Err(errors) => {
                bad = true;
                for e in &errors.0 {
                    eprintln!("{e}");
                }
            }
        }
    }
    if bad {
        exit::CONFIG
    } else {
        exit::OK
    }
}
