//! What the link knows about the vehicle: a `Copy` snapshot the stages read
//! lock-free. Every reading carries its receive time (link clock, ns; 0 = never).

use super::mode::{self, Autopilot};
use super::seqlock::{f32x2, un_f32x2, Words};

/// One reading and when it arrived.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stamped<T> {
    pub value: T,
    /// Receive time on the link's clock, ns; 0 = never received.
    pub rx_ns: u64,
}

impl<T: Copy> Stamped<T> {
    /// Age at `now_ns`; `None` when never received.
    pub fn age_ns(&self, now_ns: u64) -> Option<u64> {
        (self.rx_ns != 0).then(|| now_ns.saturating_sub(self.rx_ns))
    }
    /// The value if it is younger than `max_age_ns`.
    pub fn fresh(&self, now_ns: u64, max_age_ns: u64) -> Option<T> {
        match self.age_ns(now_ns) {
            Some(a) if a <= max_age_ns => Some(self.value),
            _ => None,
        }
    }
}

/// ATTITUDE: radians and rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Attitude {
    pub roll: f32,
    pub pitch: f32,
    pub yaw: f32,
    pub rollspeed: f32,
    pub pitchspeed: f32,
    pub yawspeed: f32,
}

/// LOCAL_POSITION_NED: metres and m/s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LocalPosition {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub vx: f32,
    pub vy: f32,
    pub vz: f32,
}

/// GLOBAL_POSITION_INT as sent (WGS84 1e-7 degrees, millimetres, cm/s,
/// centidegrees): kept in the message's own integers so the swarm's poses
/// carry exactly what the autopilot said.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GlobalPosition {
    pub lat_e7: i32,
    pub lon_e7: i32,
    /// Above mean sea level.
    pub alt_mm: i32,
    pub relative_alt_mm: i32,
    /// NED ground speed.
    pub vx_cms: i16,
    pub vy_cms: i16,
    pub vz_cms: i16,
    /// Heading, centidegrees; `u16::MAX` = unknown.
    pub hdg_cdeg: u16,
}

impl GlobalPosition {
    pub fn lat_deg(&self) -> f64 {
        f64::from(self.lat_e7) * 1e-7
    }
    pub fn lon_deg(&self) -> f64 {
        f64::from(self.lon_e7) * 1e-7
    }
    /// A fix of (0, 0) is what autopilots send before they have one.
    pub fn has_fix(&self) -> bool {
        self.lat_e7 != 0 || self.lon_e7 != 0
    }
}

/// Where an altitude-above-ground figure came from, best first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AglSource {
    /// Downward DISTANCE_SENSOR.
    Rangefinder,
    /// ALTITUDE.altitude_relative.
    Altitude,
    /// GLOBAL_POSITION_INT.relative_alt.
    GlobalPosition,
}

/// The vehicle as last heard.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleSnapshot {
    pub autopilot: Autopilot,
    /// The autopilot's system and component id (0 until one is found).
    pub system_id: u8,
    pub component_id: u8,
    /// The autopilot's HEARTBEAT arrived within `link.heartbeat-timeout-ms`.
    pub alive: bool,
    pub armed: bool,
    pub base_mode: u8,
    pub custom_mode: u32,
    /// MAV_STATE the autopilot reports.
    pub system_status: u8,
    pub heartbeat_rx_ns: u64,
    pub attitude: Stamped<Attitude>,
    pub local_position: Stamped<LocalPosition>,
    /// Downward rangefinder, metres.
    pub rangefinder_m: Stamped<f32>,
    /// ALTITUDE.altitude_relative, metres.
    pub altitude_relative_m: Stamped<f32>,
    /// GLOBAL_POSITION_INT.relative_alt, metres.
    pub global_relative_m: Stamped<f32>,
    /// GLOBAL_POSITION_INT, whole (the swarm's pose and target geo-referencing).
    pub global: Stamped<GlobalPosition>,
}

impl VehicleSnapshot {
    /// Named flight mode ("OFFBOARD", "GUIDED", "AUTO.MISSION", ... or "UNKNOWN").
    pub fn mode_name(&self) -> &'static str {
        mode::mode_name(self.autopilot, self.base_mode & 1 != 0, self.custom_mode)
    }
    /// Alive and in OFFBOARD (PX4) / GUIDED (ArduPilot).
    pub fn accepts_setpoints(&self) -> bool {
        self.alive
            && mode::accepts_setpoints(self.autopilot, self.base_mode & 1 != 0, self.custom_mode)
    }
    /// Height above ground from the best source read within `max_age_ns` of
    /// `at_ns` (either side: a capture time may precede the reading), and
    /// when that reading arrived.
    pub fn altitude_above_ground_at(&self, at_ns: u64, max_age_ns: u64) -> Option<(f32, u64)> {
        let f = |s: &Stamped<f32>| {
            (s.rx_ns != 0 && s.rx_ns.abs_diff(at_ns) <= max_age_ns).then_some((s.value, s.rx_ns))
        };
        f(&self.rangefinder_m)
            .or_else(|| f(&self.altitude_relative_m))
            .or_else(|| f(&self.global_relative_m))
    }

    /// Height above ground from the best source younger than `max_age_ns`.
    pub fn altitude_above_ground(&self, now_ns: u64, max_age_ns: u64) -> Option<(f32, AglSource)> {
        let f = |s: &Stamped<f32>, src| s.fresh(now_ns, max_age_ns).map(|v| (v, src));
        f(&self.rangefinder_m, AglSource::Rangefinder)
            .or_else(|| f(&self.altitude_relative_m, AglSource::Altitude))
            .or_else(|| f(&self.global_relative_m, AglSource::GlobalPosition))
    }
}

pub(crate) const VEHICLE_WORDS: usize = 20;

fn i32x2(a: i32, b: i32) -> u64 {
    u64::from(a as u32) | (u64::from(b as u32) << 32)
}

fn un_i32x2(w: u64) -> (i32, i32) {
    ((w & 0xFFFF_FFFF) as u32 as i32, (w >> 32) as u32 as i32)
}

impl Words<VEHICLE_WORDS> for VehicleSnapshot {
    fn to_words(&self) -> [u64; VEHICLE_WORDS] {
        let a = &self.attitude.value;
        let p = &self.local_position.value;
        let g = &self.global.value;
        [
            self.autopilot.code()
                | (u64::from(self.system_id) << 8)
                | (u64::from(self.component_id) << 16)
                | (u64::from(self.base_mode) << 24)
                | (u64::from(self.system_status) << 32)
                | (u64::from(self.alive) << 40)
                | (u64::from(self.armed) << 41),
            u64::from(self.custom_mode),
            self.heartbeat_rx_ns,
            f32x2(a.roll, a.pitch),
            f32x2(a.yaw, a.rollspeed),
            f32x2(a.pitchspeed, a.yawspeed),
            self.attitude.rx_ns,
            f32x2(p.x, p.y),
            f32x2(p.z, p.vx),
            f32x2(p.vy, p.vz),
            self.local_position.rx_ns,
            f32x2(self.rangefinder_m.value, self.altitude_relative_m.value),
            f32x2(self.global_relative_m.value, 0.0),
            self.rangefinder_m.rx_ns,
            self.altitude_relative_m.rx_ns,
            self.global_relative_m.rx_ns,
            i32x2(g.lat_e7, g.lon_e7),
            i32x2(g.alt_mm, g.relative_alt_mm),
            u64::from(g.vx_cms as u16)
                | (u64::from(g.vy_cms as u16) << 16)
                | (u64::from(g.vz_cms as u16) << 32)
                | (u64::from(g.hdg_cdeg) << 48),
            self.global.rx_ns,
        ]
    }
    fn from_words(w: &[u64; VEHICLE_WORDS]) -> Self {
        let byte = |s: u32| ((w[0] >> s) & 0xFF) as u8;
        let (roll, pitch) = un_f32x2(w[3]);
        let (yaw, rollspeed) = un_f32x2(w[4]);
        let (pitchspeed, yawspeed) = un_f32x2(w[5]);
        let (x, y) = un_f32x2(w[7]);
        let (z, vx) = un_f32x2(w[8]);
        let (vy, vz) = un_f32x2(w[9]);
        let (rng, alt) = un_f32x2(w[11]);
        let (gpi, _) = un_f32x2(w[12]);
        let (lat_e7, lon_e7) = un_i32x2(w[16]);
        let (alt_mm, relative_alt_mm) = un_i32x2(w[17]);
        let half = |s: u32| ((w[18] >> s) & 0xFFFF) as u16;
        Self {
            autopilot: Autopilot::from_code(w[0] & 0xFF),
            system_id: byte(8),
            component_id: byte(16),
            base_mode: byte(24),
            system_status: byte(32),
            alive: (w[0] >> 40) & 1 == 1,
            armed: (w[0] >> 41) & 1 == 1,
            custom_mode: (w[1] & 0xFFFF_FFFF) as u32,
            heartbeat_rx_ns: w[2],
            attitude: Stamped {
                value: Attitude {
                    roll,
                    pitch,
                    yaw,
                    rollspeed,
                    pitchspeed,
                    yawspeed,
                },
                rx_ns: w[6],
            },
            local_position: Stamped {
                value: LocalPosition {
                    x,
                    y,
                    z,
                    vx,
                    vy,
                    vz,
                },
                rx_ns: w[10],
            },
            rangefinder_m: Stamped {
                value: rng,
                rx_ns: w[13],
            },
            altitude_relative_m: Stamped {
                value: alt,
                rx_ns: w[14],
            },
            global_relative_m: Stamped {
                value: gpi,
                rx_ns: w[15],
            },
            global: Stamped {
                value: GlobalPosition {
                    lat_e7,
                    lon_e7,
                    alt_mm,
                    relative_alt_mm,
                    vx_cms: half(0) as i16,
                    vy_cms: half(16) as i16,
                    vz_cms: half(32) as i16,
                    hdg_cdeg: half(48),
                },
                rx_ns: w[19],
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snapshot_round_trips_through_words() {
        let s = VehicleSnapshot {
            autopilot: Autopilot::ArduPilot,
            system_id: 7,
            component_id: 1,
            alive: true,
            armed: true,
            base_mode: 0x81,
            custom_mode: 4,
            system_status: 4,
            heartbeat_rx_ns: 11,
            attitude: Stamped {
                value: Attitude {
                    roll: 0.1,
                    pitch: 0.2,
                    yaw: 0.3,
                    rollspeed: 0.4,
                    pitchspeed: 0.5,
                    yawspeed: 0.6,
                },
                rx_ns: 12,
            },
            local_position: Stamped {
                value: LocalPosition {
                    x: 1.0,
                    y: 2.0,
                    z: 3.0,
                    vx: 4.0,
                    vy: 5.0,
                    vz: 6.0,
                },
                rx_ns: 13,
            },
            rangefinder_m: Stamped {
                value: 2.5,
                rx_ns: 14,
            },
            altitude_relative_m: Stamped {
                value: 3.5,
                rx_ns: 15,
            },
            global_relative_m: Stamped {
                value: 4.5,
                rx_ns: 16,
            },
            global: Stamped {
                value: GlobalPosition {
                    lat_e7: 461_234_567,
                    lon_e7: -49_876_543,
                    alt_mm: 250_123,
                    relative_alt_mm: -1_500,
                    vx_cms: -120,
                    vy_cms: 340,
                    vz_cms: -5,
                    hdg_cdeg: 35_999,
                },
                rx_ns: 17,
            },
        };
        assert_eq!(VehicleSnapshot::from_words(&s.to_words()), s);
        assert_eq!(s.mode_name(), "GUIDED");
        assert!(s.accepts_setpoints());
    }

    #[test]
    fn agl_prefers_fresh_rangefinder_then_falls_back() {
        let mut s = VehicleSnapshot::default();
        assert_eq!(s.altitude_above_ground(100, 10), None);
        s.global_relative_m = Stamped {
            value: 9.0,
            rx_ns: 95,
        };
        s.rangefinder_m = Stamped {
            value: 2.0,
            rx_ns: 50,
        };
        assert_eq!(
            s.altitude_above_ground(100, 10),
            Some((9.0, AglSource::GlobalPosition)),
            "rangefinder is stale"
        );
        s.rangefinder_m.rx_ns = 99;
        assert_eq!(
            s.altitude_above_ground(100, 10),
            Some((2.0, AglSource::Rangefinder))
        );
    }
}
