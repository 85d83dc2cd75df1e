use super::*;
use crate::link::frame::Encoder;
use crate::link::mode::px4_custom_mode;
use mavlink::dialects::common::*;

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
    assert_eq!(i.stats.foreign_sysid, 2);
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
    let cfg = halo_config::Link {
        address: "udpin:127.0.0.1:14540".parse().unwrap(),
        system_id: None,
        component_id: 196,
        heartbeat_hz: 1.0,
        obstacle_hz: 10.0,
        heartbeat_timeout_ms: 3000,
        signing: None,
    };
    let mut p = Parser::new(&cfg);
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
