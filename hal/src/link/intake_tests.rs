use super::*;
use crate::link::frame::dialect::*;
use crate::link::frame::Encoder;
use crate::link::mode::px4_custom_mode;

fn hb(autopilot: MavAutopilot, custom_mode: u32, armed: bool) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot,
        base_mode: base,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn header(sysid: u32, comp: u8) -> MavHeader {
    MavHeader {
        system_id: sysid,
        component_id: comp,
        sequence: 0,
    }
}

const S: u64 = 1_000_000_000;

fn link_cfg(signing: Option<halo_config::Signing>) -> halo_config::Link {
    halo_config::Link {
        address: "udpin:127.0.0.1:14540".parse().unwrap(),
        system_id: None,
        component_id: 196,
        heartbeat_hz: 1.0,
        obstacle_hz: 10.0,
        heartbeat_timeout_ms: 3000,
        signing,
        ardupilot_unknown: halo_config::ArduPilotUnknown::MinDistance,
    }
}

#[test]
fn follows_the_first_autopilot_and_decodes_px4_mode() {
    let mut i = Intake::new(None, 196, 3 * S);
    let gcs = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..HEARTBEAT_DATA::DEFAULT
    });
    assert_eq!(
        i.handle(&header(255, 190), &gcs, S),
        None,
        "a GCS is not followed"
    );
    let ev = i.handle(
        &header(1, 1),
        &hb(MavAutopilot::MAV_AUTOPILOT_PX4, px4_custom_mode(6, 0), true),
        S,
    );
    assert_eq!(
        ev,
        Some(Event::AutopilotFound {
            system_id: 1,
            component_id: 1
        })
    );
    let v = i.snapshot();
    assert_eq!(v.autopilot, Autopilot::Px4);
    assert!(v.alive && v.armed);
    assert_eq!(v.mode_name(), "OFFBOARD");
    assert!(v.accepts_setpoints());
    // A second autopilot is counted and ignored.
    i.handle(
        &header(42, 1),
        &hb(MavAutopilot::MAV_AUTOPILOT_PX4, 0, false),
        S,
    );
    i.handle(
        &header(42, 1),
        &MavMessage::ATTITUDE(ATTITUDE_DATA::DEFAULT),
        S,
    );
    assert_eq!(i.stats.other_systems, 2);
    assert_eq!(i.snapshot().system_id, 1);
}

#[test]
fn state_messages_are_stamped() {
    let mut i = Intake::new(Some(7), 196, 3 * S);
    // Not the configured system id: never followed.
    i.handle(
        &header(1, 1),
        &hb(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 4, false),
        S,
    );
    assert_eq!(i.snapshot().system_id, 0);
    i.handle(
        &header(7, 1),
        &hb(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 4, false),
        S,
    );
    assert_eq!(i.snapshot().mode_name(), "GUIDED");
    let att = ATTITUDE_DATA {
        roll: 0.1,
        pitch: -0.2,
        yaw: 1.5,
        ..ATTITUDE_DATA::DEFAULT
    };
    i.handle(&header(7, 1), &MavMessage::ATTITUDE(att), 2 * S);
    let pos = LOCAL_POSITION_NED_DATA {
        x: 1.0,
        z: -3.0,
        ..LOCAL_POSITION_NED_DATA::DEFAULT
    };
    i.handle(&header(7, 1), &MavMessage::LOCAL_POSITION_NED(pos), 3 * S);
    let rng = DISTANCE_SENSOR_DATA {
        min_distance: 10,
        max_distance: 4000,
        current_distance: 250,
        orientation: MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270,
        ..DISTANCE_SENSOR_DATA::DEFAULT
    };
    i.handle(
        &header(7, 1),
        &MavMessage::DISTANCE_SENSOR(rng.clone()),
        3 * S,
    );
    let forward = DISTANCE_SENSOR_DATA {
        orientation: MavSensorOrientation::MAV_SENSOR_ROTATION_NONE,
        current_distance: 99,
        ..rng
    };
    i.handle(&header(7, 1), &MavMessage::DISTANCE_SENSOR(forward), 3 * S);
    let v = i.snapshot();
    assert_eq!(v.attitude.value.yaw, 1.5);
    assert_eq!(v.attitude.rx_ns, 2 * S);
    assert_eq!(v.local_position.value.z, -3.0);
    assert_eq!(v.local_position.age_ns(4 * S), Some(S));
    assert_eq!(
        v.altitude_above_ground(3 * S, S).map(|a| a.0),
        Some(2.5),
        "downward only"
    );
}

#[test]
fn heartbeat_timeout_frees_the_lock() {
    let mut i = Intake::new(None, 196, 3 * S);
    i.handle(
        &header(1, 1),
        &hb(MavAutopilot::MAV_AUTOPILOT_PX4, 0, false),
        S,
    );
    assert!(!i.check_timeout(3 * S));
    assert!(i.check_timeout(5 * S));
    assert!(!i.snapshot().alive);
    assert!(!i.check_timeout(6 * S), "reported once");
    let ev = i.handle(
        &header(2, 1),
        &hb(MavAutopilot::MAV_AUTOPILOT_PX4, 0, false),
        6 * S,
    );
    assert!(matches!(
        ev,
        Some(Event::AutopilotFound { system_id: 2, .. })
    ));
}

#[test]
fn transport_loss_marks_the_autopilot_lost_at_once() {
    let mut i = Intake::new(Some(1), 196, 3 * S);
    i.handle(
        &header(1, 1),
        &hb(MavAutopilot::MAV_AUTOPILOT_PX4, 0, false),
        S,
    );
    i.lost();
    let v = i.snapshot();
    assert!(!v.alive);
    assert_eq!(v.system_id, 1, "a configured system id stays");
    let ev = i.handle(
        &header(1, 1),
        &hb(MavAutopilot::MAV_AUTOPILOT_PX4, 0, false),
        2 * S,
    );
    assert!(ev.is_some(), "found again");
}

#[test]
fn acks_for_us_become_events() {
    let mut i = Intake::new(None, 196, 3 * S);
    i.handle(
        &header(1, 1),
        &hb(MavAutopilot::MAV_AUTOPILOT_PX4, 0, false),
        S,
    );
    let ack = |comp| {
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            result: MavResult::MAV_RESULT_ACCEPTED,
            target_component: comp,
            ..COMMAND_ACK_DATA::DEFAULT
        })
    };
    assert_eq!(
        i.handle(&header(1, 1), &ack(196), S),
        Some(Event::CommandAck {
            command: 511,
            result: 0
        })
    );
    assert_eq!(i.handle(&header(1, 1), &ack(190), S), None);
}

#[test]
fn parser_goes_from_bytes_to_state() {
    let mut p = Parser::new(&link_cfg(None));
    let mut e = Encoder::new();
    let mut bytes = vec![1, 2, 3];
    bytes.extend(e.encode(
        1,
        1,
        &hb(
            MavAutopilot::MAV_AUTOPILOT_PX4,
            px4_custom_mode(3, 0),
            false,
        ),
        None,
    ));
    assert_eq!(p.feed(&bytes, S), 1);
    assert_eq!(p.vehicle().mode_name(), "POSCTL");
    assert_eq!(p.decoder.stats.garbage_bytes, 3);
}

#[test]
fn gcs_traffic_counts_as_other_systems_and_changes_nothing() {
    let mut i = Intake::new(None, 196, 3 * S);
    let px4 = hb(
        MavAutopilot::MAV_AUTOPILOT_PX4,
        px4_custom_mode(3, 0),
        false,
    );
    i.handle(&header(1, 1), &px4, S);
    let before = i.snapshot();
    // What PX4 forwards from QGC: its HEARTBEAT, and commands to the vehicle.
    let gcs_hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..HEARTBEAT_DATA::DEFAULT
    });
    let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    });
    for m in [&gcs_hb, &cmd, &MavMessage::ATTITUDE(ATTITUDE_DATA::DEFAULT)] {
        assert_eq!(i.handle(&header(255, 190), m, 2 * S), None);
    }
    assert_eq!(i.stats.other_systems, 3);
    assert_eq!((i.stats.bad_payload, i.stats.bad_signature), (0, 0));
    assert_eq!(i.snapshot(), before, "nothing of the GCS is flight state");
}

#[test]
fn message_interval_from_the_autopilot_is_an_event() {
    let mut i = Intake::new(None, 196, 3 * S);
    let mi = MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
        message_id: 30,
        interval_us: 10_000,
    });
    assert_eq!(i.handle(&header(1, 1), &mi, S), None, "nobody followed");
    i.handle(
        &header(1, 1),
        &hb(MavAutopilot::MAV_AUTOPILOT_PX4, 0, false),
        S,
    );
    assert_eq!(
        i.handle(&header(1, 1), &mi, S),
        Some(Event::MessageInterval {
            message_id: 30,
            interval_us: 10_000
        })
    );
    assert_eq!(i.handle(&header(2, 1), &mi, S), None, "another system's");
}

#[test]
fn with_signing_only_signed_frames_drive_the_vehicle_state() {
    let key = halo_config::Signing {
        key: [5; 32],
        key_file: "k".into(),
        link_id: 0,
        accept_unsigned: false,
    };
    let mut p = Parser::new(&link_cfg(Some(key.clone())));
    let mut e = Encoder::new();
    let armed = hb(MavAutopilot::MAV_AUTOPILOT_PX4, px4_custom_mode(6, 0), true);
    let radio = MavMessage::RADIO_STATUS(RADIO_STATUS_DATA::DEFAULT);
    // A spoofer: unsigned HEARTBEAT (refused) and RADIO_STATUS (let in, drives nothing).
    let mut spoof = e.encode(1, 1, &armed, None).to_vec();
    spoof.extend(e.encode(1, 1, &radio, None));
    assert_eq!(p.feed(&spoof, S), 0);
    assert!(!p.vehicle().alive && p.vehicle().system_id == 0);
    assert_eq!(p.intake.stats.bad_signature, 1);
    let signer = frame::Signer::new(&key);
    let real = hb(
        MavAutopilot::MAV_AUTOPILOT_PX4,
        px4_custom_mode(3, 0),
        false,
    );
    assert_eq!(p.feed(e.encode(1, 1, &real, Some(&signer)), 2 * S), 1);
    assert_eq!(p.vehicle().mode_name(), "POSCTL");
    assert_eq!(p.feed(&spoof, 3 * S), 0);
    let v = p.vehicle();
    assert!(
        !v.armed && v.mode_name() == "POSCTL",
        "the spoofer changed nothing"
    );
}

#[test]
fn global_position_int_is_kept_whole_for_the_swarm() {
    let mut i = Intake::new(None, 196, 3 * S);
    i.handle(
        &header(1, 1),
        &hb(MavAutopilot::MAV_AUTOPILOT_PX4, 0, true),
        S,
    );
    let g = GLOBAL_POSITION_INT_DATA {
        time_boot_ms: 1000,
        lat: 473_977_420,
        lon: 85_455_940,
        alt: 488_123,
        relative_alt: 25_004,
        vx: -150,
        vy: 320,
        vz: 12,
        hdg: 9_000,
    };
    i.handle(
        &header(1, 1),
        &MavMessage::GLOBAL_POSITION_INT(g.clone()),
        2 * S,
    );
    let v = i.snapshot();
    assert_eq!(v.global.rx_ns, 2 * S);
    let p = v.global.value;
    assert!(p.has_fix());
    assert!((p.lat_deg() - 47.397_742).abs() < 1e-9 && (p.lon_deg() - 8.545_594).abs() < 1e-9);
    assert_eq!((p.alt_mm, p.relative_alt_mm), (488_123, 25_004));
    assert_eq!(
        (p.vx_cms, p.vy_cms, p.vz_cms, p.hdg_cdeg),
        (-150, 320, 12, 9_000)
    );
    assert!((v.global_relative_m.value - 25.004).abs() < 1e-4);
    // Another system's position is not this vehicle's.
    let mut other = g;
    other.lat = 1;
    i.handle(
        &header(42, 1),
        &MavMessage::GLOBAL_POSITION_INT(other),
        3 * S,
    );
    assert_eq!(i.snapshot().global.value.lat_e7, 473_977_420);
}
