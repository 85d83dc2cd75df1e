//! Plain input types the other stages produce.

/// One detection on the panorama, in body FRD angles (CONTRACT conventions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Index into `detector.classes`.
    pub class_id: u16,
    pub score: f32,
    /// Box centre bearing, clockwise from forward, in [0, 360).
    pub bearing_deg: f32,
    /// Box centre elevation, positive up.
    pub elevation_deg: f32,
    /// Angular width of the box.
    pub width_deg: f32,
    /// Angular height of the box (top elevation minus bottom elevation).
    pub height_deg: f32,
    /// Elevation of the bottom edge of the box.
    pub bottom_elevation_deg: f32,
}

impl Detection {
    /// Elevation of the top edge of the box.
    pub fn top_elevation_deg(&self) -> f32 {
        self.bottom_elevation_deg + self.height_deg
    }

    pub fn is_finite(&self) -> bool {
        [
            self.score,
            self.bearing_deg,
            self.elevation_deg,
            self.width_deg,
            self.height_deg,
            self.bottom_elevation_deg,
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}

/// A value and how old it was when the snapshot was taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aged<T> {
    pub value: T,
    pub age_s: f32,
}

impl<T: Copy> Aged<T> {
    pub fn new(value: T, age_s: f32) -> Self {
        Self { value, age_s }
    }

    /// The value if it is no older than `max_age_s`.
    pub fn fresh(&self, max_age_s: f32) -> Option<T> {
        (self.age_s.is_finite() && self.age_s <= max_age_s).then_some(self.value)
    }
}

/// Vehicle attitude (body to NED), radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attitude {
    pub roll_rad: f32,
    pub pitch_rad: f32,
    pub yaw_rad: f32,
}

impl Attitude {
    pub const LEVEL: Self = Self {
        roll_rad: 0.0,
        pitch_rad: 0.0,
        yaw_rad: 0.0,
    };

    pub fn is_finite(&self) -> bool {
        self.roll_rad.is_finite() && self.pitch_rad.is_finite() && self.yaw_rad.is_finite()
    }
}

/// What the link knows about the vehicle, as of one frame set.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleState {
    /// From ATTITUDE.
    pub attitude: Option<Aged<Attitude>>,
    /// From LOCAL_POSITION_NED (vx, vy, vz).
    pub velocity_ned_mps: Option<Aged<[f32; 3]>>,
    /// From DISTANCE_SENSOR (downward) or altitude above home.
    pub height_above_ground_m: Option<Aged<f32>>,
    /// The autopilot's current velocity setpoint (POSITION_TARGET_LOCAL_NED), NED.
    pub setpoint_velocity_ned_mps: Option<Aged<[f32; 3]>>,
}
