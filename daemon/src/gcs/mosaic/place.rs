//! Placing one keyframe: pose prediction, registration against the painted
//! mosaic (or the pose fallback), canvas growth and painting.

use super::canvas::bbox;
use super::ground::{self, apply, corners, image_to_ground, mul, normalise, H3};
use super::register::{choose_model, find_matches, ModelChoice, PoseGuard};
use super::{Keyframe, Method, Mosaic, Registration};
use crate::geo::LocalFrame;

impl Mosaic {
    pub(super) fn place(&mut self, kf: &Keyframe, candidate: Option<H3>) -> Registration {
        let at = [kf.pose.lat_deg, kf.pose.lon_deg];
        let mut reg = Registration {
            vehicle: kf.vehicle.clone(),
            seq: kf.seq,
            t_s: kf.t_s,
            method: Method::Pose,
            matches: 0,
            inliers: 0,
            residual_px: 0.0,
            rejected: None,
            // Until placed: the camera's position.
            corners_deg: [at; 4],
            centre_deg: at,
        };
        let (w, h) = (kf.width as usize, kf.height as usize);
        if w < 2 || h < 2 || kf.rgb.len() != w * h * 3 {
            reg.rejected = Some(format!(
                "image {w}x{h} with {} bytes is not RGB24 of that size",
                kf.rgb.len()
            ));
            return reg;
        }
        let frame = *self
            .frame
            .get_or_insert_with(|| LocalFrame::new(kf.pose.lat_deg, kf.pose.lon_deg));
        let ne = frame.to_ne(kf.pose.lat_deg, kf.pose.lon_deg);
        let g = match image_to_ground(&kf.pose, &kf.camera, kf.width, kf.height, ne) {
            Ok(g) => g,
            Err(e) => {
                reg.rejected = Some(e.to_string());
                return reg;
            }
        };
        if !(self.canvas.gsd_m > 0.0 && self.canvas.gsd_m.is_finite()) {
            let q = corners(kf.width, kf.height).map(|c| apply(&g, c));
            let area = match q {
                [Some(a), Some(b), Some(c), Some(d)] => ground::quad_area(&[a, b, c, d]),
                _ => f64::NAN,
            };
            let gsd = (area / (w * h) as f64).sqrt();
            if !(gsd > 0.0 && gsd.is_finite()) {
                reg.rejected = Some(format!("footprint gives no usable GSD ({gsd} m)"));
                return reg;
            }
            self.canvas.gsd_m = gsd;
        }
        let h_pose = normalise(&mul(&self.canvas.ground_to_px(), &g));
        let centre = [f64::from(kf.width) / 2.0, f64::from(kf.height) / 2.0];
        let choice = if self.canvas.is_empty() {
            pose_choice(h_pose, "first keyframe: nothing to match yet".into())
        } else {
            match find_matches(&self.canvas, kf, &h_pose, &self.p) {
                Ok(m) => {
                    reg.matches = m.len();
                    let guard = self.guard(h_pose, kf);
                    choose_model(&m, centre, &self.p.ransac, &guard, candidate)
                }
                Err(why) => pose_choice(h_pose, why),
            }
        };
        reg.method = choice.method;
        reg.inliers = choice.inliers;
        reg.residual_px = choice.residual_px;
        reg.rejected = choice.rejected;
        let placed = corners(kf.width, kf.height).map(|c| apply(&choice.h, c));
        let ([Some(a), Some(b), Some(c), Some(d)], Some(m)) = (placed, apply(&choice.h, centre))
        else {
            note(&mut reg, "placement reaches infinity: not painted".into());
            return reg;
        };
        let ll = |p: [f64; 2]| {
            let (lat, lon) = self.lat_lon_of_pixel(p[0], p[1]);
            [lat, lon]
        };
        reg.corners_deg = [ll(a), ll(b), ll(c), ll(d)];
        reg.centre_deg = ll(m);
        let bx = bbox(&[a, b, c, d]);
        match self.canvas.grow_to(bx, self.p.max_size_px) {
            Ok((dx, dy)) => {
                let (dx, dy) = (dx as f64, dy as f64);
                let t = [[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]];
                let hh = mul(&t, &choice.h);
                let bx = [bx[0] + dx, bx[1] + dx, bx[2] + dy, bx[3] + dy];
                self.canvas.paint(&kf.rgb, w, h, &hh, bx);
            }
            Err(why) => note(&mut reg, why),
        }
        reg
    }

    fn guard(&self, h_pose: H3, kf: &Keyframe) -> PoseGuard {
        let q = corners(kf.width, kf.height).map(|c| apply(&h_pose, c).unwrap_or([0.0; 2]));
        let b = bbox(&q);
        let size_m = (b[1] - b[0]).max(b[3] - b[2]) * self.canvas.gsd_m;
        let bound_m = self.p.max_shift_m.max(self.p.max_shift_frac * size_m);
        PoseGuard {
            h_pose,
            width: kf.width,
            height: kf.height,
            max_shift_px: bound_m / self.canvas.gsd_m,
        }
    }
}

fn pose_choice(h: H3, why: String) -> ModelChoice {
    ModelChoice {
        method: Method::Pose,
        h,
        inliers: 0,
        residual_px: 0.0,
        rejected: Some(why),
    }
}

fn note(reg: &mut Registration, why: String) {
    reg.rejected = Some(match reg.rejected.take() {
        Some(r) => format!("{r}; {why}"),
        None => why,
    });
}
