use super::*;
use crate::link::frame::{decode, Decoder};

fn airframe(capture: &std::path::Path) -> halo_config::Airframe {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut a = halo_config::load(&root.join("config/airframes/sim-5cam.toml")).unwrap();
    a.link.address = LinkAddress::File(capture.to_path_buf());
    a.link.heartbeat_hz = 1.0;
    a.link.obstacle_hz = 10.0;
    a
}

/// (sequence, message id) of every frame in a capture.
fn read(path: &std::path::Path) -> Vec<(u8, MavMessage)> {
    let bytes = std::fs::read(path).unwrap();
    let mut d = Decoder::new();
    let mut out = Vec::new();
    d.push(&bytes, |raw| {
        let (h, m) = decode(raw, None).unwrap();
        out.push((h.sequence, m));
    });
    assert_eq!(d.stats.garbage_bytes, 0);
    out
}

fn run(path: &std::path::Path) {
    let mut l = LockstepLink::open(&airframe(path)).unwrap();
    let mut map = ObstacleMap::unknown(30, 2000);
    for k in 0..30u64 {
        // 2 s of frame sets at 15 fps, starting at 1 s.
        let t = 1_000_000_000 + k * 66_666_667;
        map.distances_cm = [2001; 72];
        map.stamp_ns = t;
        l.publish_obstacles(&map);
        if k == 3 {
            l.set_health(SystemStatus::Active, "ok");
        }
        l.advance(t).unwrap();
    }
    l.finish().unwrap();
}

#[test]
fn streams_tick_on_caller_time_and_repeat_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.bin"), dir.path().join("b.bin"));
    run(&a);
    run(&b);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let frames = read(&a);
    let count = |f: fn(&MavMessage) -> bool| frames.iter().filter(|(_, m)| f(m)).count();
    // 1 Hz over [1 s, 2.93 s]: ticks at 1 s and 2 s, plus one with the STATUSTEXT.
    assert_eq!(count(|m| matches!(m, MavMessage::HEARTBEAT(_))), 3);
    assert_eq!(count(|m| matches!(m, MavMessage::STATUSTEXT(_))), 1);
    // 10 Hz: 1.0, 1.1, ... 2.9 s.
    assert_eq!(count(|m| matches!(m, MavMessage::OBSTACLE_DISTANCE(_))), 20);
    for (i, (seq, _)) in frames.iter().enumerate() {
        assert_eq!(usize::from(*seq), i % 256, "sequence numbers from 0");
    }
    let MavMessage::OBSTACLE_DISTANCE(o) = &frames[1].1 else {
        panic!("{:?}", frames[1].1)
    };
    assert_eq!(o.time_usec, 1_000_000, "recording time, not wall time");
    assert_eq!(o.distances, [2001; 72]);
}

#[test]
fn a_map_older_than_stale_after_goes_out_unknown() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.bin");
    let mut l = LockstepLink::open(&airframe(&p)).unwrap();
    let mut map = ObstacleMap::unknown(30, 2000);
    map.distances_cm = [500; 72];
    map.stamp_ns = 1_000_000_000;
    l.publish_obstacles(&map);
    l.advance(1_000_000_000).unwrap();
    l.advance(3_000_000_000).unwrap();
    l.finish().unwrap();
    let last = read(&p)
        .into_iter()
        .rev()
        .find_map(|(_, m)| match m {
            MavMessage::OBSTACLE_DISTANCE(o) => Some(o),
            _ => None,
        })
        .unwrap();
    assert_eq!(last.distances, [u16::MAX; 72]);
}

#[test]
fn stream_transports_are_refused() {
    let mut a = airframe(std::path::Path::new("unused"));
    a.link.address = "tcpout:localhost:5760".parse().unwrap();
    assert!(matches!(
        LockstepLink::open(&a),
        Err(LockstepError::Unsupported(_))
    ));
}
