//! The stitcher's lookup table as plain float remap tables (OpenCV
//! `cv2.remap` convention), for comparisons and diagnostics. Allocates.

use super::format::FRAC_ONE;
use super::lut::{Lut, NONE, W_ONE};

/// One camera's share of the panorama: where each panorama pixel samples the
/// camera (pixel-centre coordinates, −1 where the camera does not contribute)
/// and with which blend weight (0..1; weights of all cameras sum to 1 where
/// any camera covers the pixel).
#[derive(Debug, Clone, PartialEq)]
pub struct RemapTable {
    pub width: usize,
    pub height: usize,
    pub map_x: Vec<f32>,
    pub map_y: Vec<f32>,
    pub weight: Vec<f32>,
}

pub(crate) fn remap_tables(lut: &Lut, cameras: usize) -> Vec<RemapTable> {
    let n = lut.width * lut.height;
    let mut out: Vec<RemapTable> = (0..cameras)
        .map(|_| RemapTable {
            width: lut.width,
            height: lut.height,
            map_x: vec![-1.0; n],
            map_y: vec![-1.0; n],
            weight: vec![0.0; n],
        })
        .collect();
    for row in 0..lut.height {
        let (lo, hi) = (lut.row_runs[row] as usize, lut.row_runs[row + 1] as usize);
        for run in &lut.runs[lo..hi] {
            if run.a == NONE {
                continue;
            }
            let per = if run.b == NONE { 1 } else { 2 };
            for i in 0..usize::from(run.len) {
                let px = row * lut.width + usize::from(run.col) + i;
                for (k, cam) in [run.a, run.b].into_iter().take(per).enumerate() {
                    let t = lut.taps[run.tap as usize + i * per + k];
                    let Some(tab) = out.get_mut(usize::from(cam)) else {
                        continue;
                    };
                    let one = FRAC_ONE as f32;
                    tab.map_x[px] = f32::from(t.x()) + f32::from(t.fx()) / one;
                    tab.map_y[px] = f32::from(t.y()) + f32::from(t.fy()) / one;
                    tab.weight[px] = if per == 1 {
                        1.0
                    } else {
                        f32::from(t.w()) / f32::from(W_ONE)
                    };
                }
            }
        }
    }
    out
}
