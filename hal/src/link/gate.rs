//! Safety gate for velocity setpoints: pure, no I/O. A command that is not
//! finite or leaves the airframe's envelope is dropped, never clamped, so a
//! bug upstream shows up as a counted drop rather than a silently altered command.

use super::types::VelocitySetpoint;

/// The envelope, from `[avoidance]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Horizontal speed limit, m/s.
    pub max_speed_mps: f32,
    /// |vz| limit, m/s.
    pub max_vertical_speed_mps: f32,
    /// |yaw rate| limit, rad/s.
    pub max_yaw_rate_rps: f32,
}

impl Envelope {
    pub fn from_config(a: &halo_config::Avoidance) -> Self {
        Self {
            max_speed_mps: a.max_speed_mps as f32,
            max_vertical_speed_mps: a.max_vertical_speed_mps as f32,
            max_yaw_rate_rps: a.max_yaw_rate_dps.to_radians() as f32,
        }
    }
}

/// Why a setpoint was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    NotFinite,
    HorizontalSpeed,
    VerticalSpeed,
    YawRate,
}

/// Pass or reject one command.
pub fn check(sp: &VelocitySetpoint, env: &Envelope) -> Result<(), Reject> {
    let all = [sp.vx, sp.vy, sp.vz, sp.yaw_rate];
    if all.iter().any(|v| !v.is_finite()) {
        return Err(Reject::NotFinite);
    }
    // Compare squared speeds in f64 so huge finite values cannot overflow to inf.
    let h2 = f64::from(sp.vx).powi(2) + f64::from(sp.vy).powi(2);
    if h2 > f64::from(env.max_speed_mps).powi(2) {
        return Err(Reject::HorizontalSpeed);
    }
    if sp.vz.abs() > env.max_vertical_speed_mps {
        return Err(Reject::VerticalSpeed);
    }
    if sp.yaw_rate.abs() > env.max_yaw_rate_rps {
        return Err(Reject::YawRate);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const ENV: Envelope = Envelope {
        max_speed_mps: 2.0,
        max_vertical_speed_mps: 1.0,
        max_yaw_rate_rps: 0.5,
    };

    fn sp(vx: f32, vy: f32, vz: f32, yaw_rate: f32) -> VelocitySetpoint {
        VelocitySetpoint {
            vx,
            vy,
            vz,
            yaw_rate,
            stamp_ns: 0,
        }
    }

    #[test]
    fn inside_envelope_passes() {
        assert_eq!(check(&sp(1.2, -1.5, 0.9, -0.4), &ENV), Ok(()));
        assert_eq!(check(&sp(0.0, 0.0, 0.0, 0.0), &ENV), Ok(()));
        assert_eq!(
            check(&sp(2.0, 0.0, -1.0, 0.5), &ENV),
            Ok(()),
            "limits inclusive"
        );
    }

    #[test]
    fn non_finite_is_dropped() {
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            assert_eq!(check(&sp(bad, 0.0, 0.0, 0.0), &ENV), Err(Reject::NotFinite));
            assert_eq!(check(&sp(0.0, 0.0, 0.0, bad), &ENV), Err(Reject::NotFinite));
        }
    }

    #[test]
    fn horizontal_limit_is_on_the_norm() {
        // Each axis is under 2 m/s but the norm is 2.12.
        assert_eq!(
            check(&sp(1.5, 1.5, 0.0, 0.0), &ENV),
            Err(Reject::HorizontalSpeed)
        );
        assert_eq!(
            check(&sp(f32::MAX, f32::MAX, 0.0, 0.0), &ENV),
            Err(Reject::HorizontalSpeed)
        );
    }

    #[test]
    fn vertical_and_yaw_limits() {
        assert_eq!(
            check(&sp(0.0, 0.0, -1.01, 0.0), &ENV),
            Err(Reject::VerticalSpeed)
        );
        assert_eq!(check(&sp(0.0, 0.0, 0.0, 0.51), &ENV), Err(Reject::YawRate));
    }

    #[test]
    fn envelope_converts_degrees() {
        let mut a = halo_config::Avoidance {
            min_distance_m: 0.3,
            max_distance_m: 20.0,
            sector_inflation_m: 0.3,
            stale_after_ms: 300,
            offboard: true,
            max_speed_mps: 3.0,
            max_vertical_speed_mps: 1.0,
            max_yaw_rate_dps: 90.0,
            cruise_velocity_mps: None,
            guide_angle_deg: 60.0,
            lookahead_s: 2.0,
            brake_time_s: 3.0,
            ttc_slow_s: 4.0,
            ttc_stop_s: 1.0,
            setpoint_hz: 20.0,
            setpoint_frame: halo_config::SetpointFrame::LocalNed,
            confirm_hits: 3,
            coast_misses: 5,
        };
        let e = Envelope::from_config(&a);
        assert!((e.max_yaw_rate_rps - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        a.max_speed_mps = 1.0;
        assert_eq!(Envelope::from_config(&a).max_speed_mps, 1.0);
    }
}
