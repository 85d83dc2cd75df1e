//! Constant-velocity Kalman filter in the level frame.
//!
//! State: obstacle position relative to the vehicle (x forward, y right) and
//! the obstacle's own velocity. The vehicle's velocity enters as a known
//! input, so a static obstacle needs no velocity estimate to get its
//! time-to-collision right from the first frames.

type M4 = [[f64; 4]; 4];
pub(crate) type M2 = [[f64; 2]; 2];

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Kf {
    pub x: [f64; 4],
    pub p: M4,
}

/// Position covariance of a (range, bearing) measurement.
pub(crate) fn polar_cov(range: f64, bearing_rad: f64, sigma_r: f64, sigma_b_rad: f64) -> M2 {
    let (s, c) = bearing_rad.sin_cos();
    // J = d(x, y)/d(r, b) with x = r·cos b, y = r·sin b.
    let j = [[c, -range * s], [s, range * c]];
    let d = [sigma_r * sigma_r, sigma_b_rad * sigma_b_rad];
    let mut r = [[0.0; 2]; 2];
    for (a, row) in r.iter_mut().enumerate() {
        for (b, v) in row.iter_mut().enumerate() {
            *v = j[a][0] * d[0] * j[b][0] + j[a][1] * d[1] * j[b][1];
        }
    }
    r
}

fn inv2(m: &M2) -> Option<M2> {
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    if det.is_nan() || det.abs() <= 1e-12 {
        return None;
    }
    Some([
        [m[1][1] / det, -m[0][1] / det],
        [-m[1][0] / det, m[0][0] / det],
    ])
}

impl Kf {
    pub fn new(pos: [f64; 2], r: &M2, vel_var: f64) -> Self {
        let mut p = [[0.0; 4]; 4];
        p[0][0] = r[0][0];
        p[0][1] = r[0][1];
        p[1][0] = r[1][0];
        p[1][1] = r[1][1];
        p[2][2] = vel_var;
        p[3][3] = vel_var;
        Self {
            x: [pos[0], pos[1], 0.0, 0.0],
            p,
        }
    }

    /// Advance by `dt` with the vehicle moving at `v_vehicle` (level frame).
    pub fn predict(&mut self, dt: f64, v_vehicle: [f64; 2], accel_var: f64) {
        if dt.is_nan() || dt <= 0.0 {
            return;
        }
        self.x[0] += (self.x[2] - v_vehicle[0]) * dt;
        self.x[1] += (self.x[3] - v_vehicle[1]) * dt;
        // P = F P Fᵀ with F = [[I, dt·I], [0, I]], done in place.
        let p = &mut self.p;
        for row in p.iter_mut() {
            row[0] += dt * row[2];
            row[1] += dt * row[3];
        }
        let (r2, r3) = (p[2], p[3]);
        p[0].iter_mut().zip(r2).for_each(|(v, b)| *v += dt * b);
        p[1].iter_mut().zip(r3).for_each(|(v, b)| *v += dt * b);
        let (q11, q12, q22) = (dt.powi(4) / 4.0, dt.powi(3) / 2.0, dt * dt);
        for a in 0..2 {
            p[a][a] += q11 * accel_var;
            p[a][a + 2] += q12 * accel_var;
            p[a + 2][a] += q12 * accel_var;
            p[a + 2][a + 2] += q22 * accel_var;
        }
    }

    /// Re-express the state after the level frame turned by `dpsi` (vehicle yawed right).
    pub fn rotate(&mut self, dpsi: f64) {
        let (s, c) = dpsi.sin_cos();
        // g = block-diag(Rot(−dpsi), Rot(−dpsi)); x = g x, P = g P gᵀ.
        let g = |v: [f64; 4]| {
            [
                c * v[0] + s * v[1],
                -s * v[0] + c * v[1],
                c * v[2] + s * v[3],
                -s * v[2] + c * v[3],
            ]
        };
        self.x = g(self.x);
        let mut cols = self.p;
        for row in cols.iter_mut() {
            *row = g(*row);
        }
        // cols = P gᵀ (rows rotated); now rotate columns.
        let mut out = [[0.0; 4]; 4];
        for j in 0..4 {
            let col = g([cols[0][j], cols[1][j], cols[2][j], cols[3][j]]);
            for i in 0..4 {
                out[i][j] = col[i];
            }
        }
        self.p = out;
    }

    fn innovation(&self, z: [f64; 2], r: &M2) -> ([f64; 2], M2) {
        let y = [z[0] - self.x[0], z[1] - self.x[1]];
        let s = [
            [self.p[0][0] + r[0][0], self.p[0][1] + r[0][1]],
            [self.p[1][0] + r[1][0], self.p[1][1] + r[1][1]],
        ];
        (y, s)
    }

    /// Squared Mahalanobis distance of a position measurement.
    pub fn distance2(&self, z: [f64; 2], r: &M2) -> f64 {
        let (y, s) = self.innovation(z, r);
        match inv2(&s) {
            Some(si) => {
                y[0] * (si[0][0] * y[0] + si[0][1] * y[1])
                    + y[1] * (si[1][0] * y[0] + si[1][1] * y[1])
            }
            None => f64::INFINITY,
        }
    }

    pub fn update(&mut self, z: [f64; 2], r: &M2) {
        let (y, s) = self.innovation(z, r);
        let Some(si) = inv2(&s) else { return };
        // K = P Hᵀ S⁻¹ (4×2); P Hᵀ is the first two columns of P.
        let mut k = [[0.0; 2]; 4];
        for (i, row) in k.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = self.p[i][0] * si[0][j] + self.p[i][1] * si[1][j];
            }
        }
        for (i, row) in k.iter().enumerate() {
            self.x[i] += row[0] * y[0] + row[1] * y[1];
        }
        // P −= K H P, H P being the first two rows of P.
        let hp = [self.p[0], self.p[1]];
        for (i, krow) in k.iter().enumerate() {
            let row = self.p[i].iter_mut().zip(hp[0]).zip(hp[1]);
            row.for_each(|((v, a), b)| *v -= krow[0] * a + krow[1] * b);
        }
        // Keep P symmetric against rounding drift.
        for i in 0..4 {
            for j in i + 1..4 {
                let m = 0.5 * (self.p[i][j] + self.p[j][i]);
                self.p[i][j] = m;
                self.p[j][i] = m;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const R: M2 = [[0.04, 0.0], [0.0, 0.04]];

    #[test]
    fn static_obstacle_with_known_vehicle_velocity() {
        let mut kf = Kf::new([10.0, 0.0], &R, 1.0);
        for k in 1..=20 {
            kf.predict(0.1, [2.0, 0.0], 0.1);
            kf.update([10.0 - 0.2 * k as f64, 0.0], &R);
        }
        assert!((kf.x[0] - 6.0).abs() < 0.05, "{:?}", kf.x);
        assert!(kf.x[2].abs() < 0.1, "object velocity {:?}", kf.x);
    }

    #[test]
    fn learns_relative_velocity_without_vehicle_velocity() {
        let mut kf = Kf::new([10.0, 0.0], &R, 9.0);
        for k in 1..=30 {
            kf.predict(0.1, [0.0, 0.0], 1.0);
            kf.update([10.0 - 0.2 * k as f64, 0.0], &R);
        }
        assert!((kf.x[2] + 2.0).abs() < 0.2, "{:?}", kf.x);
    }

    #[test]
    fn rotation_follows_yaw() {
        let mut kf = Kf::new([10.0, 0.0], &R, 1.0);
        kf.rotate(90f64.to_radians());
        // The vehicle turned right 90°: the obstacle is now on its left.
        assert!(
            kf.x[0].abs() < 1e-9 && (kf.x[1] + 10.0).abs() < 1e-9,
            "{:?}",
            kf.x
        );
        assert!((kf.p[0][0] - 0.04).abs() < 1e-12 && (kf.p[2][2] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn gating_distance_grows_with_innovation() {
        let kf = Kf::new([10.0, 0.0], &R, 1.0);
        let near = kf.distance2([10.1, 0.0], &R);
        let far = kf.distance2([12.0, 0.0], &R);
        assert!((near - 0.125).abs() < 1e-9, "{near}");
        assert!(far > 9.21, "{far}");
    }

    #[test]
    fn polar_covariance_rotates_with_bearing() {
        let r = polar_cov(10.0, 90f64.to_radians(), 1.0, 0.01);
        // At 90° range error lies along y, bearing error along x.
        assert!((r[1][1] - 1.0).abs() < 1e-9 && (r[0][0] - 0.01).abs() < 1e-9);
    }
}
