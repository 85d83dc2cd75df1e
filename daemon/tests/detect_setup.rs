//! onnxruntime library lookup and its errors. Own test binary: it loads nothing
//! into the process, so it cannot disturb the tests that do.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use halo::detect::runtime::{find_library, needed_version, setup_library};
use halo::detect::{Detector, ErrorKind, LoadError};
use std::ffi::OsString;

#[test]
fn lookup_order_env_then_config_then_setup_location() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.so"), dir.path().join("b.so"));
    std::fs::write(&a, b"x").unwrap();
    std::fs::write(&b, b"x").unwrap();
    let root = dir.path().join("root");
    assert_eq!(
        find_library(Some(OsString::from(&a)), Some(&b), &root).unwrap(),
        a
    );
    assert_eq!(
        find_library(Some(OsString::new()), Some(&b), &root).unwrap(),
        b
    );
    assert_eq!(find_library(None, Some(&b), &root).unwrap(), b);

    // Setup location: <root>/.venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so*
    assert!(setup_library(&root).is_none());
    let capi = root.join(".venv/lib/python3.11/site-packages/onnxruntime/capi");
    std::fs::create_dir_all(&capi).unwrap();
    std::fs::write(capi.join("libonnxruntime_providers_shared.so"), b"x").unwrap();
    assert!(setup_library(&root).is_none());
    std::fs::write(capi.join("libonnxruntime.so.1.24.4"), b"x").unwrap();
    assert_eq!(
        find_library(None, None, &root).unwrap(),
        capi.join("libonnxruntime.so.1.24.4")
    );
}

#[test]
fn missing_library_errors_name_path_and_version() {
    let dir = tempfile::tempdir().unwrap();
    let gone = dir.path().join("nope/libonnxruntime.so");
    let e = find_library(Some(gone.clone().into()), None, dir.path()).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains(&gone.display().to_string()) && msg.contains(&needed_version()),
        "{msg}"
    );
    assert!(msg.contains("ORT_DYLIB_PATH"), "{msg}");
    assert_eq!(e.kind(), ErrorKind::Config);
    let e = find_library(None, None, dir.path()).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, LoadError::LibraryNotFound { .. }));
    assert!(
        msg.contains(".venv/lib/python3*") && msg.contains(">= 1.24"),
        "{msg}"
    );
}

#[test]
fn unloadable_library_is_a_config_error() {
    // A file that is not a shared library: dlopen fails, nothing gets loaded.
    let dir = tempfile::tempdir().unwrap();
    let fake = dir.path().join("libonnxruntime.so.1.99.0");
    std::fs::write(&fake, b"not a library").unwrap();
    let path = halo::detect::runtime::workspace_root().join("config/airframes/sim-5cam.toml");
    let mut cfg = halo_config::load(&path).unwrap().detector;
    cfg.onnxruntime = Some(fake.clone());
    if std::env::var_os("ORT_DYLIB_PATH").is_some() {
        panic!("unset ORT_DYLIB_PATH for this test: it checks detector.onnxruntime");
    }
    let e = Detector::new(&cfg).unwrap_err();
    let msg = e.to_string();
    assert_eq!(e.kind(), ErrorKind::Config, "{msg}");
    assert!(
        msg.contains(&fake.display().to_string()) && msg.contains(&needed_version()),
        "{msg}"
    );
}
