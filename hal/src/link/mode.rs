//! Flight-mode names from HEARTBEAT `custom_mode`, for PX4 and ArduPilot copter.

/// Which autopilot firmware is on the other end (from HEARTBEAT `autopilot`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Autopilot {
    #[default]
    Unknown,
    Px4,
    ArduPilot,
    /// Another firmware that still claims to be an autopilot.
    Other,
}

impl Autopilot {
    /// From MAV_AUTOPILOT: 3 = ARDUPILOTMEGA, 12 = PX4, 8 = INVALID (not an autopilot).
    pub fn from_mav(autopilot: u8) -> Option<Self> {
        match autopilot {
            8 => None,
            3 => Some(Self::ArduPilot),
            12 => Some(Self::Px4),
            _ => Some(Self::Other),
        }
    }
    pub(crate) fn code(self) -> u64 {
        match self {
            Self::Unknown => 0,
            Self::Px4 => 1,
            Self::ArduPilot => 2,
            Self::Other => 3,
        }
    }
    pub(crate) fn from_code(c: u64) -> Self {
        match c {
            1 => Self::Px4,
            2 => Self::ArduPilot,
            3 => Self::Other,
            _ => Self::Unknown,
        }
    }
}

/// The mode's name, e.g. "OFFBOARD", "AUTO.MISSION" (PX4) or "GUIDED" (ArduPilot).
/// `custom_enabled` is MAV_MODE_FLAG_CUSTOM_MODE_ENABLED from `base_mode`.
pub fn mode_name(ap: Autopilot, custom_enabled: bool, custom_mode: u32) -> &'static str {
    if !custom_enabled {
        return "UNKNOWN";
    }
    match ap {
        Autopilot::Px4 => px4_name(custom_mode),
        Autopilot::ArduPilot => copter_name(custom_mode),
        Autopilot::Unknown | Autopilot::Other => "UNKNOWN",
    }
}

/// Whether velocity setpoints may be streamed in this mode.
pub fn accepts_setpoints(ap: Autopilot, custom_enabled: bool, custom_mode: u32) -> bool {
    matches!(
        (ap, mode_name(ap, custom_enabled, custom_mode)),
        (Autopilot::Px4, "OFFBOARD") | (Autopilot::ArduPilot, "GUIDED")
    )
}

/// PX4 packs main mode in bits 16..24 and sub mode in bits 24..32.
pub fn px4_custom_mode(main: u8, sub: u8) -> u32 {
    (u32::from(main) << 16) | (u32::from(sub) << 24)
}

fn px4_name(custom_mode: u32) -> &'static str {
    let main = (custom_mode >> 16) & 0xFF;
    let sub = (custom_mode >> 24) & 0xFF;
    match (main, sub) {
        (1, _) => "MANUAL",
        (2, _) => "ALTCTL",
        (3, 1) => "POSCTL.ORBIT",
        (3, _) => "POSCTL",
        (4, 1) => "AUTO.READY",
        (4, 2) => "AUTO.TAKEOFF",
        (4, 3) => "AUTO.LOITER",
        (4, 4) => "AUTO.MISSION",
        (4, 5) => "AUTO.RTL",
        (4, 6) => "AUTO.LAND",
        (4, 8) => "AUTO.FOLLOW_TARGET",
        (4, 9) => "AUTO.PRECLAND",
        (4, 10) => "AUTO.VTOL_TAKEOFF",
        (4, _) => "AUTO",
        (5, _) => "ACRO",
        (6, _) => "OFFBOARD",
        (7, _) => "STABILIZED",
        (8, _) => "RATTITUDE",
        _ => "UNKNOWN",
    }
}

fn copter_name(custom_mode: u32) -> &'static str {
    match custom_mode {
        0 => "STABILIZE",
        1 => "ACRO",
        2 => "ALT_HOLD",
        3 => "AUTO",
        4 => "GUIDED",
        5 => "LOITER",
        6 => "RTL",
        7 => "CIRCLE",
        9 => "LAND",
        11 => "DRIFT",
        13 => "SPORT",
        14 => "FLIP",
        15 => "AUTOTUNE",
        16 => "POSHOLD",
        17 => "BRAKE",
        18 => "THROW",
        19 => "AVOID_ADSB",
        20 => "GUIDED_NOGPS",
        21 => "SMART_RTL",
        22 => "FLOWHOLD",
        23 => "FOLLOW",
        24 => "ZIGZAG",
        25 => "SYSTEMID",
        26 => "AUTOROTATE",
        27 => "AUTO_RTL",
        28 => "TURTLE",
        _ => "UNKNOWN",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_modes_decode() {
        let px4 = Autopilot::Px4;
        assert_eq!(mode_name(px4, true, px4_custom_mode(6, 0)), "OFFBOARD");
        assert_eq!(mode_name(px4, true, px4_custom_mode(3, 0)), "POSCTL");
        assert_eq!(mode_name(px4, true, px4_custom_mode(4, 4)), "AUTO.MISSION");
        assert_eq!(mode_name(px4, true, px4_custom_mode(4, 3)), "AUTO.LOITER");
        assert_eq!(mode_name(px4, true, px4_custom_mode(99, 0)), "UNKNOWN");
        assert_eq!(mode_name(px4, false, px4_custom_mode(6, 0)), "UNKNOWN");
    }

    #[test]
    fn copter_modes_decode() {
        let ap = Autopilot::ArduPilot;
        assert_eq!(mode_name(ap, true, 4), "GUIDED");
        assert_eq!(mode_name(ap, true, 5), "LOITER");
        assert_eq!(mode_name(ap, true, 16), "POSHOLD");
        assert_eq!(mode_name(ap, true, 8), "UNKNOWN");
    }

    #[test]
    fn setpoints_only_in_offboard_or_guided() {
        assert!(accepts_setpoints(
            Autopilot::Px4,
            true,
            px4_custom_mode(6, 0)
        ));
        assert!(!accepts_setpoints(
            Autopilot::Px4,
            true,
            px4_custom_mode(3, 0)
        ));
        assert!(accepts_setpoints(Autopilot::ArduPilot, true, 4));
        assert!(!accepts_setpoints(Autopilot::ArduPilot, true, 5));
        // Copter GUIDED's number means nothing on PX4, and vice versa.
        assert!(!accepts_setpoints(Autopilot::Px4, true, 4));
        assert!(!accepts_setpoints(
            Autopilot::ArduPilot,
            true,
            px4_custom_mode(6, 0)
        ));
        assert!(!accepts_setpoints(Autopilot::Other, true, 4));
        assert!(!accepts_setpoints(Autopilot::ArduPilot, false, 4));
    }

    #[test]
    fn autopilot_from_heartbeat_field() {
        assert_eq!(Autopilot::from_mav(12), Some(Autopilot::Px4));
        assert_eq!(Autopilot::from_mav(3), Some(Autopilot::ArduPilot));
        assert_eq!(Autopilot::from_mav(8), None);
        assert_eq!(Autopilot::from_mav(0), Some(Autopilot::Other));
    }
}
