//! Vehicle-state intake: decoded messages in, [`VehicleSnapshot`] out. Pure
//! (no I/O, no clock of its own) so tests and the fuzz target drive it directly.

use super::frame::dialect::{MavMessage, MavSensorOrientation};
use super::frame::{self, Decoder, Rejected, Signer};
use super::mode::Autopilot;
use super::vehicle::{Attitude, GlobalPosition, LocalPosition, Stamped, VehicleSnapshot};
use mavlink::MavHeader;

/// Something the link task must act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// An autopilot was found (first time, or back after a timeout).
    AutopilotFound { system_id: u8, component_id: u8 },
    /// A COMMAND_ACK addressed to us.
    CommandAck { command: u16, result: u8 },
    /// The autopilot's MESSAGE_INTERVAL (its answer to MAV_CMD_GET_MESSAGE_INTERVAL):
    /// -1 = stream disabled, 0 = no rate known/available, else µs between messages.
    MessageInterval { message_id: u16, interval_us: i32 },
}

/// Counts of messages the intake did not take as flight state.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IntakeStats {
    /// From a system other than the autopilot we follow (a GCS forwarded by the
    /// autopilot, another vehicle, a second autopilot): normal on a shared link.
    pub other_systems: u64,
    /// Failed or missing signature: bad input.
    pub bad_signature: u64,
    /// CRC fine but the payload did not decode: bad input.
    pub bad_payload: u64,
}

/// Follows one autopilot: the first component whose HEARTBEAT names a real
/// autopilot (and matches `link.system-id` when set).
#[derive(Debug)]
pub struct Intake {
    want_sysid: Option<u8>,
    timeout_ns: u64,
    /// Our component id: ACKs for others are not ours.
    own_component: u8,
    state: VehicleSnapshot,
    pub stats: IntakeStats,
}

impl Intake {
    pub fn new(want_sysid: Option<u8>, own_component: u8, timeout_ns: u64) -> Self {
        Self {
            want_sysid,
            timeout_ns,
            own_component,
            state: VehicleSnapshot::default(),
            stats: IntakeStats::default(),
        }
    }

    pub fn snapshot(&self) -> VehicleSnapshot {
        self.state
    }

    /// Mark the autopilot lost when its HEARTBEAT is overdue. True on the transition.
    pub fn check_timeout(&mut self, now_ns: u64) -> bool {
        let s = &self.state;
        if s.alive && now_ns.saturating_sub(s.heartbeat_rx_ns) > self.timeout_ns {
            self.lost();
            return true;
        }
        false
    }

    /// The autopilot is unreachable (timeout, or the transport went down).
    pub fn lost(&mut self) {
        let s = &mut self.state;
        s.alive = false;
        if self.want_sysid.is_none() {
            // Free to follow whichever autopilot shows up next.
            s.system_id = 0;
            s.component_id = 0;
        }
    }

    /// Apply one message received at `now_ns`.
    pub fn handle(&mut self, h: &MavHeader, msg: &MavMessage, now_ns: u64) -> Option<Event> {
        let sysid = u8::try_from(h.system_id).ok()?;
        let s = &mut self.state;
        // A GCS (sysid 255 forwarded by PX4), another vehicle, a second autopilot.
        let followed = s.system_id != 0 || self.want_sysid.is_some();
        if followed && sysid != self.want_sysid.unwrap_or(s.system_id) {
            self.stats.other_systems += 1;
            return None;
        }
        if let MavMessage::HEARTBEAT(hb) = msg {
            let Some(ap) = Autopilot::from_mav(hb.autopilot as u8) else {
                return None; // a GCS, a camera, another companion
            };
            if s.system_id == 0 {
                s.system_id = sysid;
                s.component_id = h.component_id;
            }
            if h.component_id != s.component_id {
                return None; // another autopilot component of our vehicle
            }
            let found = !s.alive;
            s.alive = true;
            s.autopilot = ap;
            s.heartbeat_rx_ns = now_ns.max(1);
            s.base_mode = hb.base_mode.bits();
            s.custom_mode = hb.custom_mode;
            s.armed = hb.base_mode.bits() & 0x80 != 0;
            s.system_status = hb.system_status as u8;
            return found.then_some(Event::AutopilotFound {
                system_id: sysid,
                component_id: h.component_id,
            });
        }
        if s.system_id == 0 {
            return None; // nobody followed yet
        }
        if h.component_id != s.component_id {
            return None; // another component of our vehicle: not flight state
        }
        let rx = now_ns.max(1);
        match msg {
            MavMessage::ATTITUDE(a) => {
                s.attitude = Stamped {
                    value: Attitude {
                        roll: a.roll,
                        pitch: a.pitch,
                        yaw: a.yaw,
                        rollspeed: a.rollspeed,
                        pitchspeed: a.pitchspeed,
                        yawspeed: a.yawspeed,
                    },
                    rx_ns: rx,
                }
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                s.local_position = Stamped {
                    value: LocalPosition {
                        x: p.x,
                        y: p.y,
                        z: p.z,
                        vx: p.vx,
                        vy: p.vy,
                        vz: p.vz,
                    },
                    rx_ns: rx,
                }
            }
            // Out-of-range readings say "no ground in view", not a height.
            MavMessage::DISTANCE_SENSOR(d)
                if d.orientation == MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270
                    && (d.min_distance..=d.max_distance).contains(&d.current_distance) =>
            {
                s.rangefinder_m = Stamped {
                    value: f32::from(d.current_distance) / 100.0,
                    rx_ns: rx,
                };
            }
            MavMessage::ALTITUDE(a) if a.altitude_relative.is_finite() => {
                s.altitude_relative_m = Stamped {
                    value: a.altitude_relative,
                    rx_ns: rx,
                }
            }
            MavMessage::GLOBAL_POSITION_INT(g) => {
                s.global_relative_m = Stamped {
                    value: g.relative_alt as f32 / 1000.0,
                    rx_ns: rx,
                };
                s.global = Stamped {
                    value: GlobalPosition {
                        lat_e7: g.lat,
                        lon_e7: g.lon,
                        alt_mm: g.alt,
                        relative_alt_mm: g.relative_alt,
                        vx_cms: g.vx,
                        vy_cms: g.vy,
                        vz_cms: g.vz,
                        hdg_cdeg: g.hdg,
                    },
                    rx_ns: rx,
                };
            }
            MavMessage::MESSAGE_INTERVAL(m) => {
                return Some(Event::MessageInterval {
                    message_id: m.message_id,
                    interval_us: m.interval_us,
                })
            }
            MavMessage::COMMAND_ACK(a) => {
                let to_us = a.target_component == 0 || a.target_component == self.own_component;
                if to_us {
                    return Some(Event::CommandAck {
                        command: u16::try_from(a.command as u32).unwrap_or(u16::MAX),
                        result: u8::try_from(a.result as u32).unwrap_or(u8::MAX),
                    });
                }
            }
            _ => {}
        }
        None
    }
}

/// Bytes → vehicle state in one piece: the decoder, signature policy and
/// intake the link task uses, without any I/O. For tests and fuzzing.
#[derive(Debug)]
pub struct Parser {
    pub decoder: Decoder,
    pub intake: Intake,
    signer: Option<Signer>,
}

impl Parser {
    pub fn new(cfg: &halo_config::Link) -> Self {
        Self {
            decoder: Decoder::new(),
            intake: Intake::new(
                cfg.system_id,
                cfg.component_id,
                u64::from(cfg.heartbeat_timeout_ms) * 1_000_000,
            ),
            signer: cfg.signing.as_ref().map(Signer::new),
        }
    }

    /// Feed raw bytes received at `now_ns`; returns how many events fired.
    pub fn feed(&mut self, bytes: &[u8], now_ns: u64) -> usize {
        let Self {
            decoder,
            intake,
            signer,
        } = self;
        let mut events = 0;
        decoder.push(bytes, |raw| match frame::decode(raw, signer.as_ref()) {
            Ok(_) if !frame::trusted(raw, signer.as_ref()) => {}
            Ok((h, m)) => events += usize::from(intake.handle(&h, &m, now_ns).is_some()),
            Err(Rejected::Signature) => intake.stats.bad_signature += 1,
            Err(Rejected::Payload) => intake.stats.bad_payload += 1,
        });
        intake.check_timeout(now_ns);
        events
    }

    pub fn vehicle(&self) -> VehicleSnapshot {
        self.intake.snapshot()
    }
}

#[cfg(test)]
#[path = "intake_tests.rs"]
mod tests;
