//! Shared helpers of the sim-rig tests: a synthetic 360° photo and patch, so
//! the geometry tests need no external files.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, dead_code)]

use std::path::{Path, PathBuf};

pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

pub fn sim_5cam() -> halo_config::Airframe {
    halo_config::load(&repo().join("config/airframes/sim-5cam.toml")).unwrap()
}

/// Equirectangular RGBA photo (full sphere): smooth greens and blues that
/// never reach the patch's magenta, with texture so shifts would show.
pub fn photo_rgba(w: u32, h: u32) -> Vec<u8> {
    let mut out = Vec::with_capacity((w * h * 4) as usize);
    for y in 0..h {
        for x in 0..w {
            let g = 60 + ((x * 7 + y * 3) % 120) as u8;
            let b = 80 + ((x / 4 + y * 5) % 100) as u8;
            out.extend_from_slice(&[20, g, b, 255]);
        }
    }
    out
}

/// RGB patch: magenta with a darker band, so the billboard is unmistakable.
pub fn patch_rgb(w: u32, h: u32) -> Vec<u8> {
    let mut out = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for _ in 0..w {
            if (y / 8) % 2 == 0 {
                out.extend_from_slice(&[250, 0, 250]);
            } else {
                out.extend_from_slice(&[200, 0, 160]);
            }
        }
    }
    out
}

pub fn write_png_rgba(path: &Path, w: u32, h: u32, rgba: &[u8]) {
    image::save_buffer(path, rgba, w, h, image::ExtendedColorType::Rgba8).unwrap();
}

pub fn write_png_rgb(path: &Path, w: u32, h: u32, rgb: &[u8]) {
    image::save_buffer(path, rgb, w, h, image::ExtendedColorType::Rgb8).unwrap();
}
