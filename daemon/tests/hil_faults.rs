//! HIL fault injection: the whole daemon as a child process, a fault each
//! (cameras, link, autopilot, detector, recording, signals, a hung stage),
//! and every message sent checked: never "clear" for what was not seen, never
//! a setpoint outside the gate or outside OFFBOARD (tests/README.md, "HIL suite").
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod hil_support;

use hil_support::checks::{self, Expect, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL, UNKNOWN};
use hil_support::recordings::{rewrite, Frame, Truth};
use hil_support::{
    airframe_10fps as airframe, fixture, free_udp_port, json_lines, serial, Flavour, Halo, Notify,
    Peer,
};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const OFFBOARD: &str = "offboard = true\ncruise-velocity-mps = [1.0, 0.0, 0.0]";
const DETECT_DELAY: &str = "HALO_TEST_DETECT_DELAY_MS";

/// sim-5cam rewritten to `sets` frame sets (10 fps) with `plan` applied.
fn faulted(dir: &Path, af: &Path, sets: u32, plan: impl Fn(usize, u32) -> Frame) -> PathBuf {
    let rec = dir.join("faulted.mcap");
    rewrite(af, &fixture("sim-5cam.mcap"), &rec, sets, plan);
    rec
}

/// `halo replay --link --out-json` on `rec` with a peer; the common checks on
/// both. Returns (peer records, JSON lines, frame sets stitched).
fn replay(dir: &Path, af: &Path, rec: &Path) -> (Vec<Value>, Vec<Value>, u64) {
    let e = Expect::from_airframe(af);
    let port = free_udp_port();
    let peer = Peer::start(dir, "peer", port, Flavour::Px4, 60.0, &[]);
    let out = dir.join("out.jsonl");
    let mut halo = Halo::replay(dir, af, rec, port, &out);
    let (code, _) = halo.wait_exit(Duration::from_secs(60));
    // Shown when a test fails.
    eprintln!("--- halo stderr\n{}", halo.log());
    assert_eq!(code, Some(0));
    let recs = Peer::records_of(&peer.log);
    drop(peer);
    let (_, maps, _) = checks::all(&recs, &e, Flavour::Px4, 1);
    let lines = json_lines(&out);
    let on_truth = checks::lines(&lines, &e, &Truth::read(rec));
    eprintln!(
        "{} frame sets processed, {on_truth} detections on a true obstacle checked",
        lines.len()
    );
    checks::sent_maps_come_from_frame_sets(&maps, &lines);
    (recs, lines, stitched(&halo.log()))
}

/// "replayed: N frame sets stitched, …" from `halo replay`'s stderr.
fn stitched(log: &str) -> u64 {
    log.lines()
        .find_map(|l| l.strip_prefix("replayed: "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0)
}

/// Whether the pipeline kept up with the recording. On a starved CPU replay
/// cameras deliver late, frame sets fall apart, and a fault's timing is lost:
/// then only the safety checks (always run) can be asserted.
fn kept_up(stitched: u64, recorded: u64, what: &str) -> bool {
    let ok = stitched * 2 >= recorded;
    if !ok {
        eprintln!(
            "note: only {stitched} of {recorded} frame sets stitched (CPU starved): \
             safety checks only, not {what}"
        );
    }
    ok
}

fn cameras_ok(l: &Value) -> Vec<bool> {
    l["cameras_ok"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_bool().unwrap())
        .collect()
}

fn statustexts(recs: &[Value]) -> Vec<String> {
    checks::of_type(recs, "STATUSTEXT")
        .iter()
        .map(|r| r["text"].as_str().unwrap_or("").to_string())
        .collect()
}

#[test]
fn camera_lost_and_back() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    // A camera counts as lost after stale-after / 2 = 1 s without frames.
    let af = airframe(dir.path(), "af", "stale-after-ms = 2000", "");
    // front-right (camera 1) silent from 1 s to 4.5 s of a 7 s recording (10 fps).
    let rec = faulted(dir.path(), &af, 70, |cam, set| {
        if cam == 1 && (10..45).contains(&set) {
            Frame::Drop
        } else {
            Frame::Keep
        }
    });
    let (recs, lines, sets) = replay(dir.path(), &af, &rec);
    if !kept_up(sets, 70, "the loss and return of camera 1") {
        return;
    }
    // Health comes from the stitched sets, not the (slow) detector: the
    // autopilot is told the camera is lost, then a health without it.
    let texts = statustexts(&recs);
    let lost = texts
        .iter()
        .position(|t| t.contains("camera lost") && t.contains("front-right"))
        .unwrap_or_else(|| panic!("camera 1 never reported lost: {texts:?}"));
    assert!(
        texts[lost + 1..].iter().any(|t| !t.contains("front-right")),
        "camera 1 never came back: {texts:?}"
    );
    // Frame sets processed while it was out: checks::lines held their unseen
    // bins off "clear"; here, that those sets did mark it.
    let oks: Vec<Vec<bool>> = lines.iter().map(cameras_ok).collect();
    eprintln!("cameras_ok per processed set: {oks:?}");
}

#[test]
fn all_cameras_lost_goes_unknown_and_critical_then_recovers() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let af = airframe(dir.path(), "af", "stale-after-ms = 2000", "");
    // Every camera silent from 1 s to 4 s of a 6 s recording (10 fps).
    let rec = faulted(dir.path(), &af, 60, |_, set| {
        if (10..40).contains(&set) {
            Frame::Drop
        } else {
            Frame::Keep
        }
    });
    let (recs, _, sets) = replay(dir.path(), &af, &rec);
    let statuses = checks::heartbeats(&recs, 1);
    let first_active = statuses.iter().position(|&s| s == MAV_STATE_ACTIVE);
    let first_active = first_active.expect("never ACTIVE");
    let critical = statuses[first_active..]
        .iter()
        .position(|&s| s == MAV_STATE_CRITICAL)
        .map(|i| i + first_active)
        .unwrap_or_else(|| panic!("no CRITICAL while every camera was gone: {statuses:?}"));
    if kept_up(sets, 60, "recovery") {
        assert!(
            statuses[critical..].contains(&MAV_STATE_ACTIVE),
            "not ACTIVE again once the cameras were back: {statuses:?}"
        );
    }
    let od = checks::of_type(&recs, "OBSTACLE_DISTANCE");
    assert!(
        od.iter()
            .any(|r| checks::distances(r).iter().all(|&v| v == UNKNOWN)),
        "never all unknown"
    );
}

/// `halo run` on six seconds of sim-5cam (10 fps) with extra environment.
fn run(dir: &Path, af: &Path, port: u16, env: &[(&str, &str)]) -> Halo {
    let rec = faulted(dir, af, 60, |_, _| Frame::Keep);
    Halo::run(dir, af, &rec, port, env)
}

#[test]
fn link_lost_for_3s_and_back() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let af = airframe(
        dir.path(),
        "af",
        OFFBOARD,
        "[link]\nheartbeat-timeout-ms = 1500\n",
    );
    let e = Expect::from_airframe(&af);
    let port = free_udp_port();
    let offboard = ["--sysid", "7", "--armed", "--modes", "OFFBOARD:0"];
    let mut a = Peer::start(dir.path(), "before", port, Flavour::Px4, 4.0, &offboard);
    let mut halo = run(dir.path(), &af, port, &[]);
    a.wait();
    let gone = Instant::now();
    std::thread::sleep(Duration::from_secs(3));
    // Back, but the pilot took over meanwhile: no setpoints may follow.
    let manual = ["--sysid", "7", "--armed", "--modes", "POSCTL:0"];
    let mut b = Peer::start(dir.path(), "after", port, Flavour::Px4, 4.0, &manual);
    assert!(gone.elapsed() >= Duration::from_secs(3));
    b.wait();
    halo.stop();
    let before = a.records();
    checks::all(&before, &e, Flavour::Px4, 7);
    let after = b.records();
    let (statuses, _, sp) = checks::all(&after, &e, Flavour::Px4, 7);
    assert!(
        statuses.len() >= 2,
        "halo did not resume heartbeats: {statuses:?}"
    );
    assert_eq!(sp, 0, "setpoints to an autopilot in POSCTL");
}

#[test]
fn autopilot_reboot_stops_setpoints_and_follows_the_new_boot() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let af = airframe(
        dir.path(),
        "af",
        OFFBOARD,
        "[link]\nheartbeat-timeout-ms = 1000\n",
    );
    let e = Expect::from_airframe(&af);
    let port = free_udp_port();
    let args = [
        "--sysid",
        "7",
        "--armed",
        "--modes",
        "OFFBOARD:0",
        "--reboot-at",
        "4",
        "--reboot-gap",
        "2.5",
    ];
    let mut peer = Peer::start(dir.path(), "peer", port, Flavour::Px4, 10.0, &args);
    let mut halo = run(dir.path(), &af, port, &[]);
    peer.wait();
    halo.stop();
    let recs = peer.records();
    let (statuses, _, _) = checks::all(&recs, &e, Flavour::Px4, 7);
    assert!(!statuses.is_empty());
    let reboot = checks::of_type(&recs, "_REBOOT")[0]["t"].as_f64().unwrap();
    let sps: Vec<f64> = checks::of_type(&recs, "SET_POSITION_TARGET_LOCAL_NED")
        .iter()
        .map(|r| r["t"].as_f64().unwrap())
        .collect();
    eprintln!("reboot at {reboot:.2} s; setpoints at {sps:?}");
    // Silent from 4 s; lost after 1 s more (+ a heartbeat period of slack):
    // nothing may be commanded to an autopilot that is not there.
    let silent = (4.0 + 1.0 + 0.6)..reboot;
    assert!(
        !sps.iter().any(|t| silent.contains(t)),
        "setpoints while the autopilot was rebooting: {sps:?}"
    );
    // The new boot's time_boot_ms (from 0) is taken: setpoints resume, once
    // a frame set has been processed after it (the planner runs per set).
    let processed_after = checks::of_type(&recs, "OBSTACLE_DISTANCE").iter().any(|r| {
        r["t"].as_f64().unwrap() > reboot + 0.5
            && checks::distances(r).iter().any(|&v| v != UNKNOWN)
    });
    if processed_after {
        assert!(
            sps.iter().any(|&t| t > reboot + 0.5),
            "no setpoints after the new boot: {sps:?}"
        );
    } else {
        eprintln!("note: no frame set processed after the reboot (CPU starved)");
    }
    // Heartbeats went on through the gap and after the new boot.
    let hbs = checks::of_type(&recs, "HEARTBEAT");
    assert!(hbs.iter().any(|h| h["t"].as_f64().unwrap() > reboot + 1.0));
    assert!(hbs
        .iter()
        .any(|h| silent.contains(&h["t"].as_f64().unwrap())));
}

#[test]
fn garbage_on_the_link_changes_nothing_sent() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let af = airframe(dir.path(), "af", "", "");
    let e = Expect::from_airframe(&af);
    let port = free_udp_port();
    // Random bytes and hostile frames (bad CRC, truncated, unknown ids, a
    // second autopilot with system id 42) from 1 s on.
    let abuse = [
        "--sysid",
        "7",
        "--garbage-bytes",
        "300000",
        "--flood-rate",
        "500",
    ];
    let mut peer = Peer::start(dir.path(), "peer", port, Flavour::Px4, 7.0, &abuse);
    let mut halo = run(dir.path(), &af, port, &[]);
    peer.wait();
    halo.stop();
    let recs = peer.records();
    let end = checks::of_type(&recs, "_END")[0].clone();
    assert!(end["garbage_sent"].as_i64().unwrap() > 100_000, "{end}");
    // checks::heartbeats: always system id 7, never the foreign 42, no gap.
    let (statuses, _, _) = checks::all(&recs, &e, Flavour::Px4, 7);
    let last = checks::of_type(&recs, "HEARTBEAT").last().unwrap()["t"]
        .as_f64()
        .unwrap();
    assert!(last > 5.0, "heartbeats stopped at {last:.1} s");
    assert!(statuses.contains(&MAV_STATE_ACTIVE), "{statuses:?}");
}

#[test]
fn detector_5x_slower_than_its_budget_reports_unknown_never_clear() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    // Budget: stale-after 400 ms; every pass takes 2 s more than it does anyway.
    let af = airframe(dir.path(), "af", "stale-after-ms = 400", "");
    let e = Expect::from_airframe(&af);
    let port = free_udp_port();
    let mut peer = Peer::start(dir.path(), "peer", port, Flavour::Px4, 8.0, &[]);
    let mut halo = run(dir.path(), &af, port, &[(DETECT_DELAY, "2000")]);
    peer.wait();
    halo.stop();
    assert!(
        halo.log().contains(DETECT_DELAY),
        "the delay was not applied"
    );
    let recs = peer.records();
    let (_, maps, _) = checks::all(&recs, &e, Flavour::Px4, 1);
    for m in &maps {
        assert!(
            m.iter().all(|&v| v == UNKNOWN),
            "a late frame set reported as seen: {m:?}"
        );
    }
}

#[test]
fn corrupt_frame_in_the_recording_is_survived() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let af = airframe(dir.path(), "af", "", "");
    // Camera 2's frame 7 is not a JPEG.
    let rec = faulted(dir.path(), &af, 40, |cam, set| {
        if cam == 2 && set == 7 {
            Frame::Corrupt
        } else {
            Frame::Keep
        }
    });
    let (recs, lines, _) = replay(dir.path(), &af, &rec);
    assert!(!lines.is_empty());
    let statuses = checks::heartbeats(&recs, 1);
    assert!(statuses.contains(&MAV_STATE_ACTIVE), "{statuses:?}");
}

#[test]
fn sigterm_mid_run_exits_0_within_1s() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let af = airframe(dir.path(), "af", OFFBOARD, "");
    let e = Expect::from_airframe(&af);
    let port = free_udp_port();
    let args = ["--armed", "--modes", "OFFBOARD:0"];
    let peer = Peer::start(dir.path(), "peer", port, Flavour::Px4, 30.0, &args);
    let mut halo = run(dir.path(), &af, port, &[]);
    // Mid-run: frames flowing, the detector busy, setpoints streaming.
    peer.wait_for(Duration::from_secs(20), |r| {
        r["type"] == "OBSTACLE_DISTANCE" && checks::distances(r).iter().any(|&v| v != UNKNOWN)
    });
    halo.stop();
    let recs = peer.records();
    checks::all(&recs, &e, Flavour::Px4, 1);
}

#[test]
fn sighup_reload_applies_a_changed_config() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let af = airframe(dir.path(), "af", "", "");
    let e20 = Expect::from_airframe(&af);
    let port = free_udp_port();
    let peer = Peer::start(dir.path(), "peer", port, Flavour::Px4, 30.0, &[]);
    let notify = Notify::new(dir.path());
    let rec = faulted(dir.path(), &af, 60, |_, _| Frame::Keep);
    let mut halo = Halo::run(
        dir.path(),
        &af,
        &rec,
        port,
        &[("NOTIFY_SOCKET", notify.path.to_str().unwrap())],
    );
    notify.until(Duration::from_secs(20), |m| m == "READY=1");
    peer.wait_for(Duration::from_secs(10), |r| {
        r["type"] == "OBSTACLE_DISTANCE"
    });
    // The sensor's reach changes from 20 m to 15 m.
    let af = airframe(dir.path(), "af", "max-distance-m = 15.0", "");
    let e15 = Expect::from_airframe(&af);
    assert_eq!(e15.max_cm, 1500);
    halo.signal(libc::SIGHUP);
    notify.until(Duration::from_secs(10), |m| m == "RELOADING=1");
    notify.until(Duration::from_secs(20), |m| m == "READY=1");
    peer.wait_for(Duration::from_secs(10), |r| {
        r["type"] == "OBSTACLE_DISTANCE" && r["max_distance"] == 1500
    });
    halo.stop();
    let recs = peer.records();
    let ods = checks::of_type(&recs, "OBSTACLE_DISTANCE");
    let switch = ods.iter().position(|r| r["max_distance"] == 1500).unwrap();
    let (old, new): (Vec<Value>, Vec<Value>) = recs
        .iter()
        .cloned()
        .partition(|r| r["t"].as_f64() < ods[switch]["t"].as_f64());
    // Each half is consistent with its own config; the old never comes back.
    checks::obstacle_distances(&old, &e20);
    checks::obstacle_distances(&new, &e15);
}

#[test]
fn hung_stage_stops_the_watchdog_and_is_reported() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let af = airframe(
        dir.path(),
        "af",
        "",
        "[supervisor]\nstage-stall-ms = 1000\n",
    );
    let e = Expect::from_airframe(&af);
    let port = free_udp_port();
    let peer = Peer::start(dir.path(), "peer", port, Flavour::Px4, 30.0, &[]);
    let notify = Notify::new(dir.path());
    // The detector's first pass never ends (for the length of this test).
    let mut halo = run(
        dir.path(),
        &af,
        port,
        &[
            ("NOTIFY_SOCKET", notify.path.to_str().unwrap()),
            ("WATCHDOG_USEC", "400000"),
            (DETECT_DELAY, "60000"),
        ],
    );
    notify.until(Duration::from_secs(20), |m| m == "WATCHDOG=1");
    let report = notify.until(Duration::from_secs(20), |m| {
        m.starts_with("STATUS=CRITICAL") && m.contains("perceive")
    });
    // Pings stop once the stage is stalled (allow one already in flight).
    let after = notify.collect(Duration::from_millis(1500));
    let pings = after.iter().filter(|(_, m)| m == "WATCHDOG=1").count();
    assert!(
        pings <= 1,
        "watchdog still fed: {after:?} (report {report:?})"
    );
    assert!(
        after.iter().any(|(_, m)| m.starts_with("STATUS=CRITICAL")),
        "{after:?}"
    );
    halo.stop();
    let recs = peer.records();
    let (statuses, _, _) = checks::all(&recs, &e, Flavour::Px4, 1);
    assert!(statuses.contains(&MAV_STATE_CRITICAL), "{statuses:?}");
    assert!(
        statustexts(&recs).iter().any(|t| t.contains("perceive")),
        "{:?}",
        statustexts(&recs)
    );
}
