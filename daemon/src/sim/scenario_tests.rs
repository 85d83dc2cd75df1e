#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use super::*;

const GOOD: &str = r#"
[aerial]
image = "aero.jpg"
gsd-m = 0.15
origin-lat-deg = 48.2
origin-lon-deg = 16.4
ground-amsl-m = 180.0

[[low-texture]]
north-m = [-5.0, 5.0]
east-m = [0.0, 10.0]

[[vehicle]]
id = "uav-1"
gps-noise-m = 1.5
yaw-noise-deg = 2.0
seed = 3
[[vehicle.waypoint]]
t-s = 0.0
north-m = -20.0
east-m = 0.0
alt-m = 20.0
yaw-deg = 350.0
[[vehicle.waypoint]]
t-s = 10.0
north-m = 20.0
east-m = 10.0
alt-m = 30.0
yaw-deg = 10.0

[[target]]
class = "car"
north-m = 5.0
east-m = 1.0
image = "../detect/dog.jpg"
crop = [466, 75, 690, 170]
height-m = 1.5
"#;

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    parse_scenario(Path::new("/s/scenario.toml"), text)
}

#[test]
fn a_good_scenario_parses_with_paths_resolved() {
    let s = parse(GOOD).unwrap();
    assert_eq!(s.aerial.image, Path::new("/s/aero.jpg"));
    assert_eq!(s.target[0].image, Path::new("/s/../detect/dog.jpg"));
    assert_eq!(s.low_texture[0].rgb, [112, 118, 104]);
    assert_eq!(s.vehicle[0].waypoint.len(), 2);
    // An absolute path stays as it is.
    let abs = GOOD.replace("\"aero.jpg\"", "\"/usr/share/a.jpg\"");
    assert_eq!(
        parse(&abs).unwrap().aerial.image,
        Path::new("/usr/share/a.jpg")
    );
}

#[test]
fn unknown_fields_are_refused_by_name_with_the_file() {
    for (from, to, name) in [
        ("gsd-m", "gsd", "gsd"),
        ("yaw-noise-deg", "yaw-noise", "yaw-noise"),
        ("height-m = 1.5", "height-m = 1.5\nheigth = 2", "heigth"),
        ("alt-m = 30.0", "alt-m = 30.0\nspeed = 1", "speed"),
    ] {
        let text = GOOD.replacen(from, to, 1);
        let err = parse(&text).unwrap_err().to_string();
        assert!(err.contains("/s/scenario.toml"), "{err}");
        assert!(err.contains(&format!("`{name}`")), "{name}: {err}");
    }
}

#[test]
fn bad_values_are_listed_together() {
    let text = GOOD
        .replace("gsd-m = 0.15", "gsd-m = 0.0")
        .replace("t-s = 10.0", "t-s = 0.0")
        .replace("id = \"uav-1\"", "id = \"uav 1\"");
    let err = parse(&text).unwrap_err().to_string();
    for want in [
        "aerial.gsd-m = 0",
        "vehicle[0].waypoint[1].t-s = 0",
        "vehicle[0].id = \"uav 1\"",
    ] {
        assert!(err.contains(want), "{want}: {err}");
    }
}

#[test]
fn the_track_interpolates_linearly_and_holds_at_the_ends() {
    let s = parse(GOOD).unwrap();
    let v = &s.vehicle[0];
    let (p, vel) = v.pose_at(5.0);
    assert!((p.north_m - 0.0).abs() < 1e-9 && (p.east_m - 5.0).abs() < 1e-9);
    assert!((p.alt_m - 25.0).abs() < 1e-9);
    // 350° → 10° turns through north, not back through 180°.
    assert!(
        p.yaw_deg.abs() < 1e-9 || (p.yaw_deg - 360.0).abs() < 1e-9,
        "{}",
        p.yaw_deg
    );
    assert_eq!(vel, [4.0, 1.0, -1.0]);
    let (p, _) = v.pose_at(2.5);
    assert!((p.yaw_deg - 355.0).abs() < 1e-9, "{}", p.yaw_deg);
    let (p, vel) = v.pose_at(-1.0);
    assert_eq!((p.north_m, vel), (-20.0, [0.0; 3]));
    let (p, vel) = v.pose_at(99.0);
    assert_eq!((p.north_m, p.east_m, vel), (20.0, 10.0, [0.0; 3]));
}

#[test]
fn the_reported_pose_errs_by_the_configured_sigma_deterministically() {
    let s = parse(GOOD).unwrap();
    let v = &s.vehicle[0];
    let truth = v.pose_at(1.0).0;
    let n = 4000;
    let (mut sn, mut sy) = (0.0, 0.0);
    for f in 0..n {
        let r = v.reported(&truth, f);
        assert_eq!(r, v.reported(&truth, f));
        assert_eq!(r.alt_m, truth.alt_m);
        sn += (r.north_m - truth.north_m).powi(2);
        sy += angle_diff(truth.yaw_deg, r.yaw_deg).powi(2);
    }
    let (rn, ry) = ((sn / f64::from(n)).sqrt(), (sy / f64::from(n)).sqrt());
    assert!((rn - 1.5).abs() < 0.08, "{rn}");
    assert!((ry - 2.0).abs() < 0.1, "{ry}");
}
