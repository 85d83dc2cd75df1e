//! Records the daemon hands to the link: health, sector map, setpoint.

use super::seqlock::{f32x2, un_f32x2, Words};

/// Bins in OBSTACLE_DISTANCE (CONTRACT: 72 bins of 5°).
pub const OBSTACLE_BINS: usize = 72;
/// "Nothing trustworthy covers this sector" (CONTRACT).
pub const UNKNOWN_CM: u16 = u16::MAX;
/// STATUSTEXT carries at most 50 characters.
pub const REASON_LEN: usize = 50;

/// The daemon's health, reported as HEARTBEAT `system_status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SystemStatus {
    /// Starting: stages not yet producing.
    #[default]
    Boot,
    /// Every stage healthy.
    Active,
    /// A stage is stale or a camera is lost.
    Critical,
}

impl SystemStatus {
    pub fn name(self) -> &'static str {
        match self {
            Self::Boot => "BOOT",
            Self::Active => "ACTIVE",
            Self::Critical => "CRITICAL",
        }
    }
    fn code(self) -> u64 {
        match self {
            Self::Boot => 0,
            Self::Active => 1,
            Self::Critical => 2,
        }
    }
    fn from_code(c: u64) -> Self {
        match c {
            1 => Self::Active,
            2 => Self::Critical,
            _ => Self::Boot,
        }
    }
}

/// Health plus a short human reason, stored together so they never mismatch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Health {
    pub status: SystemStatus,
    pub reason: [u8; REASON_LEN],
    pub reason_len: u8,
}

impl Health {
    pub fn new(status: SystemStatus, reason: &str) -> Self {
        let mut buf = [0u8; REASON_LEN];
        // Cut on a char boundary so the text stays valid UTF-8.
        let mut n = reason.len().min(REASON_LEN);
        while !reason.is_char_boundary(n) {
            n -= 1;
        }
        buf[..n].copy_from_slice(&reason.as_bytes()[..n]);
        Self {
            status,
            reason: buf,
            reason_len: u8::try_from(n).unwrap_or(0),
        }
    }
    pub fn reason(&self) -> &str {
        std::str::from_utf8(&self.reason[..usize::from(self.reason_len)]).unwrap_or("")
    }
}

// 1 word status+len, 7 words of text (56 bytes >= 50).
impl Words<8> for Health {
    fn to_words(&self) -> [u64; 8] {
        let mut w = [0u64; 8];
        w[0] = self.status.code() | (u64::from(self.reason_len) << 8);
        for (i, b) in self.reason.iter().enumerate() {
            w[1 + i / 8] |= u64::from(*b) << ((i % 8) * 8);
        }
        w
    }
    fn from_words(w: &[u64; 8]) -> Self {
        let mut reason = [0u8; REASON_LEN];
        for (i, b) in reason.iter_mut().enumerate() {
            *b = ((w[1 + i / 8] >> ((i % 8) * 8)) & 0xFF) as u8;
        }
        let len = ((w[0] >> 8) & 0xFF).min(REASON_LEN as u64) as u8;
        Self {
            status: SystemStatus::from_code(w[0] & 0xFF),
            reason,
            reason_len: len,
        }
    }
}

/// The sector map sent as OBSTACLE_DISTANCE.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObstacleMap {
    /// Bin i covers bearings [i·5 − 2.5, i·5 + 2.5) in body FRD; CONTRACT semantics.
    pub distances_cm: [u16; OBSTACLE_BINS],
    pub min_cm: u16,
    pub max_cm: u16,
    /// Capture time of the frames this map came from (clock ns): staleness and latency.
    pub stamp_ns: u64,
}

impl ObstacleMap {
    /// A map that claims nothing: every sector unknown.
    pub fn unknown(min_cm: u16, max_cm: u16) -> Self {
        Self {
            distances_cm: [UNKNOWN_CM; OBSTACLE_BINS],
            min_cm,
            max_cm,
            stamp_ns: 0,
        }
    }
}

pub(crate) const MAP_WORDS: usize = OBSTACLE_BINS / 4 + 2;

impl Words<MAP_WORDS> for ObstacleMap {
    fn to_words(&self) -> [u64; MAP_WORDS] {
        let mut w = [0u64; MAP_WORDS];
        for (i, d) in self.distances_cm.iter().enumerate() {
            w[i / 4] |= u64::from(*d) << ((i % 4) * 16);
        }
        w[OBSTACLE_BINS / 4] = u64::from(self.min_cm) | (u64::from(self.max_cm) << 16);
        w[OBSTACLE_BINS / 4 + 1] = self.stamp_ns;
        w
    }
    fn from_words(w: &[u64; MAP_WORDS]) -> Self {
        let mut distances_cm = [0u16; OBSTACLE_BINS];
        for (i, d) in distances_cm.iter_mut().enumerate() {
            *d = ((w[i / 4] >> ((i % 4) * 16)) & 0xFFFF) as u16;
        }
        let mm = w[OBSTACLE_BINS / 4];
        Self {
            distances_cm,
            min_cm: (mm & 0xFFFF) as u16,
            max_cm: ((mm >> 16) & 0xFFFF) as u16,
            stamp_ns: w[OBSTACLE_BINS / 4 + 1],
        }
    }
}

/// A velocity command for offboard avoidance, in the airframe's setpoint frame
/// (`avoidance.setpoint-frame`: LOCAL_NED or BODY_NED). Yaw rate in rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VelocitySetpoint {
    pub vx: f32,
    pub vy: f32,
    pub vz: f32,
    pub yaw_rate: f32,
    /// When the command was computed (clock ns); old commands are not streamed.
    pub stamp_ns: u64,
}

impl Words<3> for VelocitySetpoint {
    fn to_words(&self) -> [u64; 3] {
        [
            f32x2(self.vx, self.vy),
            f32x2(self.vz, self.yaw_rate),
            self.stamp_ns,
        ]
    }
    fn from_words(w: &[u64; 3]) -> Self {
        let (vx, vy) = un_f32x2(w[0]);
        let (vz, yaw_rate) = un_f32x2(w[1]);
        Self {
            vx,
            vy,
            vz,
            yaw_rate,
            stamp_ns: w[2],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_round_trips_through_words() {
        let mut m = ObstacleMap::unknown(30, 2000);
        for (i, d) in m.distances_cm.iter_mut().enumerate() {
            *d = (i as u16) * 911;
        }
        m.stamp_ns = 0xDEAD_BEEF_1234;
        assert_eq!(ObstacleMap::from_words(&m.to_words()), m);
    }

    #[test]
    fn health_truncates_on_char_boundary() {
        let long = "é".repeat(40); // 80 bytes
        let h = Health::new(SystemStatus::Critical, &long);
        assert_eq!(h.reason().len(), 50);
        let back = Health::from_words(&h.to_words());
        assert_eq!(back, h);
        assert_eq!(back.status, SystemStatus::Critical);
    }

    #[test]
    fn setpoint_round_trips() {
        let s = VelocitySetpoint {
            vx: 1.0,
            vy: -2.0,
            vz: 0.5,
            yaw_rate: 0.1,
            stamp_ns: 77,
        };
        assert_eq!(VelocitySetpoint::from_words(&s.to_words()), s);
    }
}
