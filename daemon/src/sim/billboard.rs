//! Obstacles as flat billboards in the body frame, facing the body origin,
//! drawn into each camera by ray casting so overlaps agree.

use super::obstacles::{ObstacleSpec, Patch};
use crate::stitch::camera_model::{direction_from_az_el, CameraModel, Vec3};
use serde::Serialize;

fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn add(a: Vec3, b: Vec3, s: f64) -> Vec3 {
    [a[0] + b[0] * s, a[1] + b[1] * s, a[2] + b[2] * s]
}

fn normalize(a: Vec3) -> Vec3 {
    let n = dot(a, a).sqrt();
    [a[0] / n, a[1] / n, a[2] / n]
}

/// Where a billboard is at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// Centre in the body frame, metres.
    pub centre: Vec3,
    /// Unit vector from the origin to the centre (also the plane normal).
    pub axis: Vec3,
    /// In-plane unit vectors: right (clockwise) and up.
    pub right: Vec3,
    pub up: Vec3,
    pub half_width_m: f64,
    pub half_height_m: f64,
    pub range_m: f64,
    /// Elevation of the centre seen from the origin.
    pub elevation_deg: f64,
}

impl Placement {
    /// The billboard of `spec` at time `t_s`; its width follows the patch aspect.
    pub fn at(spec: &ObstacleSpec, patch: &Patch, t_s: f64) -> Self {
        let range_m = (spec.range_m + spec.velocity_mps * t_s).max(spec.min_range_m);
        let half_height_m = spec.height_m / 2.0;
        let elevation_deg = match spec.ground_m {
            // The (tilted) bottom edge `g` below the origin: with z down,
            // −r·sin(el) + h·cos(el) = g, i.e. el = atan2(h, r) − asin(g / √(r² + h²)).
            Some(g) => {
                let l = range_m.hypot(half_height_m);
                (half_height_m.atan2(range_m) - (g / l).clamp(-1.0, 1.0).asin()).to_degrees()
            }
            None => spec.elevation_deg,
        };
        let axis = direction_from_az_el(spec.bearing_deg, elevation_deg);
        // Body "up" is −z; right = axis × up is +y when looking forward.
        let right = normalize(cross(axis, [0.0, 0.0, -1.0]));
        let up = cross(right, axis);
        let half_width_m = half_height_m * f64::from(patch.width) / f64::from(patch.height);
        Self {
            centre: [axis[0] * range_m, axis[1] * range_m, axis[2] * range_m],
            axis,
            right,
            up,
            half_width_m,
            half_height_m,
            range_m,
            elevation_deg,
        }
    }

    /// Angular (width, height) in degrees seen from the origin: 2·atan(s/2r).
    pub fn angular_size_deg(&self) -> (f64, f64) {
        let a = |half: f64| 2.0 * (half / self.range_m).atan().to_degrees();
        (a(self.half_width_m), a(self.half_height_m))
    }

    /// Ray `o + t·d` against the billboard: (t, u, v) with u, v in [−1, 1]
    /// across the patch, or `None` when it misses.
    fn hit(&self, o: Vec3, d: Vec3) -> Option<(f64, f64, f64)> {
        let den = dot(self.axis, d);
        if den <= 1e-9 {
            return None;
        }
        let rel = [
            self.centre[0] - o[0],
            self.centre[1] - o[1],
            self.centre[2] - o[2],
        ];
        let t = dot(self.axis, rel) / den;
        if t <= 0.0 {
            return None;
        }
        let x = add(o, d, t);
        let q = [
            x[0] - self.centre[0],
            x[1] - self.centre[1],
            x[2] - self.centre[2],
        ];
        let (u, v) = (
            dot(q, self.right) / self.half_width_m,
            dot(q, self.up) / self.half_height_m,
        );
        (u.abs() <= 1.0 && v.abs() <= 1.0).then_some((t, u, v))
    }

    /// Pixel bounding box [x0, y0, x1) × [y0, y1) of the billboard in `model`,
    /// from points along its border; the whole image when part of it cannot
    /// be projected (behind the camera or outside the lens field).
    fn pixel_box(&self, model: &CameraModel) -> Option<[u32; 4]> {
        const N: usize = 16;
        let (w, h) = (f64::from(model.width()), f64::from(model.height()));
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        let mut partial = false;
        for k in 0..=N {
            let s = 2.0 * k as f64 / N as f64 - 1.0;
            for (u, v) in [(s, -1.0), (s, 1.0), (-1.0, s), (1.0, s)] {
                let p = add(
                    add(self.centre, self.right, u * self.half_width_m),
                    self.up,
                    v * self.half_height_m,
                );
                match model.project_point(p) {
                    Some(px) => {
                        for i in 0..2 {
                            lo[i] = lo[i].min(px[i]);
                            hi[i] = hi[i].max(px[i]);
                        }
                    }
                    None => partial = true,
                }
            }
        }
        if partial {
            return Some([0, 0, model.width(), model.height()]);
        }
        // One pixel of margin for curvature between the border samples.
        let x0 = (lo[0] - 1.0).floor().max(0.0);
        let y0 = (lo[1] - 1.0).floor().max(0.0);
        let x1 = (hi[0] + 2.0).ceil().min(w);
        let y1 = (hi[1] + 2.0).ceil().min(h);
        (x0 < x1 && y0 < y1).then_some([x0 as u32, y0 as u32, x1 as u32, y1 as u32])
    }
}

/// Draws every billboard (nearest wins) into `model`'s RGB24 image `out`.
/// Returns how many pixels it painted.
pub fn composite(model: &CameraModel, items: &[(Placement, &Patch)], out: &mut [u8]) -> usize {
    let w = model.width() as usize;
    let o = model.position();
    let mut painted = 0;
    for (i, (pl, _)) in items.iter().enumerate() {
        let Some([x0, y0, x1, y1]) = pl.pixel_box(model) else {
            continue;
        };
        for y in y0..y1 {
            for x in x0..x1 {
                // Pixel centres at integer coordinates, as in stitch::render.
                let Some(d) = model.unproject_dir([f64::from(x), f64::from(y)]) else {
                    continue;
                };
                let Some((t, u, v)) = pl.hit(o, d) else {
                    continue;
                };
                // Another billboard nearer along this ray owns the pixel.
                let nearer = items
                    .iter()
                    .enumerate()
                    .any(|(j, (q, _))| j != i && q.hit(o, d).is_some_and(|(tq, _, _)| tq < t));
                if nearer {
                    continue;
                }
                let p = items[i].1;
                let px = (u + 1.0) / 2.0 * f64::from(p.width);
                let py = (1.0 - v) / 2.0 * f64::from(p.height);
                let k = (y as usize * w + x as usize) * 3;
                out[k..k + 3].copy_from_slice(&p.sample(px, py));
                painted += 1;
            }
        }
    }
    painted
}

/// One obstacle's truth at one frame set (the `/ground_truth` JSON item).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TruthObstacle {
    pub class: String,
    pub bearing_deg: f64,
    pub elevation_deg: f64,
    pub range_m: f64,
    pub width_deg: f64,
    pub height_deg: f64,
    pub velocity_mps: f64,
}

impl TruthObstacle {
    pub fn new(spec: &ObstacleSpec, pl: &Placement) -> Self {
        let (width_deg, height_deg) = pl.angular_size_deg();
        Self {
            class: spec.class.clone(),
            bearing_deg: spec.bearing_deg,
            elevation_deg: pl.elevation_deg,
            range_m: pl.range_m,
            width_deg,
            height_deg,
            velocity_mps: if pl.range_m > spec.min_range_m {
                spec.velocity_mps
            } else {
                0.0
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_billboard_on_the_ground_keeps_its_bottom_on_it_while_it_moves() {
        let spec = ObstacleSpec {
            class: "person".into(),
            image: "p.jpg".into(),
            crop: None,
            bearing_deg: 30.0,
            elevation_deg: 5.0,
            ground_m: Some(1.0),
            range_m: 12.0,
            height_m: 1.75,
            velocity_mps: -2.0,
            min_range_m: 1.0,
        };
        let patch = Patch {
            width: 50,
            height: 100,
            rgb: vec![0; 50 * 100 * 3],
        };
        for t in [0.0, 1.5, 3.0] {
            let pl = Placement::at(&spec, &patch, t);
            // Body z is down: the bottom edge lies 1 m below the origin.
            let bottom_z = pl.centre[2] - pl.up[2] * pl.half_height_m;
            assert!((bottom_z - 1.0).abs() < 1e-9, "t {t}: {bottom_z}");
            assert!((pl.range_m - (12.0 - 2.0 * t)).abs() < 1e-9);
            assert!(pl.elevation_deg < 0.0);
        }
    }
}
