use super::*;
use halo_config::{Airframe, Extrinsics};
use std::path::Path;

fn sim() -> Airframe {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/airframes/sim-5cam.toml");
    halo_config::load(&p).unwrap()
}

fn bins(list: impl IntoIterator<Item = usize>) -> BinMask {
    let mut m = BinMask::EMPTY;
    list.into_iter().for_each(|b| m.insert(b));
    m
}

#[test]
fn front_camera_pitched_down_covers_plus_minus_49_9_deg() {
    // u = fx·tan(b)/cos(5°) + cx reaches 640 at b = 49.89°.
    let cov = Coverage::from_airframe(&sim()).unwrap();
    assert_eq!(cov.camera_bins(0), bins((0..=9).chain(63..=71)));
}

#[test]
fn whole_ring_sees_every_bin() {
    let cov = Coverage::from_airframe(&sim()).unwrap();
    assert_eq!(cov.cameras(), 5);
    assert_eq!(cov.seen_bins(&[true; 5]), BinMask::ALL);
}

#[test]
fn losing_camera_2_loses_only_its_exclusive_bins() {
    // Neighbours reach 121.89° and 166.11°: bins 24 ([117.5,122.5)) to 33 go dark.
    let cov = Coverage::from_airframe(&sim()).unwrap();
    let seen = cov.seen_bins(&[true, true, false, true, true]);
    assert_eq!(seen, BinMask::ALL.difference(bins(24..=33)));
    // Missing status entries count as lost.
    assert_eq!(
        cov.seen_bins(&[true, true]),
        cov.camera_bins(0).union(cov.camera_bins(1))
    );
    assert_eq!(cov.seen_bins(&[]), BinMask::EMPTY);
}

#[test]
fn roll_90_uses_the_vertical_field_of_view() {
    let mut cam = sim().cameras[0].clone();
    cam.extrinsics = Extrinsics {
        yaw_deg: 0.0,
        pitch_deg: 0.0,
        roll_deg: 90.0,
        position_m: [0.0; 3],
    };
    // Half FOV atan(240 / 268.5) = 41.8°.
    let cov = Coverage::from_cameras(&[cam]).unwrap();
    assert_eq!(cov.camera_bins(0), bins((0..=7).chain(65..=71)));
}

#[test]
fn fisheye_sees_past_90_deg() {
    let mut cam = sim().cameras[0].clone();
    cam.extrinsics.pitch_deg = 0.0;
    cam.intrinsics.fx = 200.0;
    cam.intrinsics.lens = Lens::Fisheye {
        k1: 0.0,
        k2: 0.0,
        k3: 0.0,
        k4: 0.0,
    };
    // Equidistant: theta = 320 / 200 rad = 91.7°.
    let cov = Coverage::from_cameras(&[cam]).unwrap();
    assert_eq!(cov.camera_bins(0), bins((0..=17).chain(55..=71)));
}

#[test]
fn too_many_cameras_is_an_error() {
    let cams = vec![sim().cameras[0].clone(); MAX_CAMERAS + 1];
    assert_eq!(
        Coverage::from_cameras(&cams),
        Err(CoverageError::TooManyCameras {
            count: MAX_CAMERAS + 1,
            max: MAX_CAMERAS
        })
    );
}
