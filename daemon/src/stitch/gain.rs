//! Per-camera exposure gain compensation from overlap statistics.
//!
//! Each frame yields, for each overlapping pair (i, j), the mean intensity of
//! camera i and of camera j over their shared pixels. Gains minimise
//! Σ N_ij [ (g_i·Ī_ij − g_j·Ī_ji)² / σ_n² + ((1 − g_i)² + (1 − g_j)²) / σ_g² ],
//! a small linear system solved in preallocated scratch; the result is then
//! smoothed over time so exposure flicker does not pump the panorama.

use super::kernel::PairAcc;

/// Expected intensity noise in overlaps (0..255 scale).
const SIGMA_N: f64 = 2.0;
/// Prior spread of gains around 1.
const SIGMA_G: f64 = 0.25;
/// Pairs with fewer shared pixels give no reliable estimate.
const MIN_PIXELS: u64 = 64;

#[derive(Debug, Clone)]
pub(crate) struct GainSolver {
    n: usize,
    /// Row-major n × (n + 1) augmented matrix.
    m: Vec<f64>,
    seen: Vec<bool>,
    pub gains: Vec<f64>,
}

impl GainSolver {
    pub(crate) fn new(n: usize) -> Self {
        Self {
            n,
            m: vec![0.0; n * (n + 1)],
            seen: vec![false; n],
            gains: vec![1.0; n],
        }
    }

    /// Folds one frame's pair statistics into the smoothed gains; `alpha` in
    /// (0, 1] is the weight of the new estimate.
    pub(crate) fn update(&mut self, pairs: &[[u8; 2]], acc: &[PairAcc], alpha: f64) {
        let (n, cols) = (self.n, self.n + 1);
        self.m.fill(0.0);
        self.seen.fill(false);
        for (p, a) in pairs.iter().zip(acc) {
            if a.n < MIN_PIXELS {
                continue;
            }
            let (i, j) = (usize::from(p[0]), usize::from(p[1]));
            if i >= n || j >= n {
                continue;
            }
            let cnt = a.n as f64;
            // Means over the three channels of each pixel.
            let ii = a.sum_a as f64 / (3.0 * cnt);
            let ij = a.sum_b as f64 / (3.0 * cnt);
            let (sn, sg) = (SIGMA_N * SIGMA_N, SIGMA_G * SIGMA_G);
            self.m[i * cols + i] += cnt * (ii * ii / sn + 1.0 / sg);
            self.m[j * cols + j] += cnt * (ij * ij / sn + 1.0 / sg);
            self.m[i * cols + j] -= cnt * ii * ij / sn;
            self.m[j * cols + i] -= cnt * ii * ij / sn;
            self.m[i * cols + n] += cnt / sg;
            self.m[j * cols + n] += cnt / sg;
            self.seen[i] = true;
            self.seen[j] = true;
        }
        for k in 0..n {
            if !self.seen[k] {
                // Unconstrained camera: pin to its current gain.
                self.m[k * cols + k] = 1.0;
                self.m[k * cols + n] = self.gains[k];
            }
        }
        if !solve_in_place(&mut self.m, n) {
            return;
        }
        for k in 0..n {
            if self.seen[k] {
                let g = self.m[k * cols + n].clamp(0.25, 4.0);
                self.gains[k] += alpha * (g - self.gains[k]);
            }
        }
    }
}

/// Gauss–Jordan elimination with partial pivoting on an n × (n + 1)
/// augmented matrix; the solution is left in the last column.
fn solve_in_place(m: &mut [f64], n: usize) -> bool {
    let cols = n + 1;
    for c in 0..n {
        let Some(piv) =
            (c..n).max_by(|&a, &b| m[a * cols + c].abs().total_cmp(&m[b * cols + c].abs()))
        else {
            return false;
        };
        if m[piv * cols + c].abs() < 1e-12 {
            return false;
        }
        if piv != c {
            for k in 0..cols {
                m.swap(piv * cols + k, c * cols + k);
            }
        }
        let d = m[c * cols + c];
        for k in 0..cols {
            m[c * cols + k] /= d;
        }
        for r in 0..n {
            if r != c {
                let f = m[r * cols + c];
                if f != 0.0 {
                    for k in 0..cols {
                        m[r * cols + k] -= f * m[c * cols + k];
                    }
                }
            }
        }
    }
    m.iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn acc(mean_a: f64, mean_b: f64) -> PairAcc {
        let n = 10_000u64;
        PairAcc {
            sum_a: (mean_a * 3.0 * n as f64) as u64,
            sum_b: (mean_b * 3.0 * n as f64) as u64,
            n,
        }
    }

    #[test]
    fn darker_camera_gets_brighter_gain() {
        let mut s = GainSolver::new(3);
        // Camera 1 is 20 % darker than its neighbours.
        let pairs = [[0, 1], [1, 2], [0, 2]];
        let stats = [acc(120.0, 96.0), acc(96.0, 120.0), acc(120.0, 120.0)];
        s.update(&pairs, &stats, 1.0);
        let g = &s.gains;
        assert!(g[1] > 1.1 && g[0] < 1.02 && g[2] < 1.02, "{g:?}");
        let ratio = g[1] * 96.0 / (g[0] * 120.0);
        assert!((ratio - 1.0).abs() < 0.05, "{ratio}");
    }

    #[test]
    fn smoothing_moves_part_way() {
        let mut s = GainSolver::new(2);
        s.update(&[[0, 1]], &[acc(100.0, 80.0)], 1.0);
        let full = s.gains[1];
        let mut t = GainSolver::new(2);
        t.update(&[[0, 1]], &[acc(100.0, 80.0)], 0.25);
        assert!((t.gains[1] - 1.0 - 0.25 * (full - 1.0)).abs() < 1e-9);
    }

    #[test]
    fn cameras_without_overlap_keep_their_gain() {
        let mut s = GainSolver::new(3);
        s.gains[2] = 1.3;
        s.update(&[[0, 1]], &[acc(100.0, 100.0)], 1.0);
        assert_eq!(s.gains[2], 1.3);
        assert!((s.gains[0] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn solver_solves() {
        let mut m = vec![2.0, 1.0, 5.0, 1.0, 3.0, 10.0];
        assert!(solve_in_place(&mut m, 2));
        assert!((m[2] - 1.0).abs() < 1e-12 && (m[5] - 3.0).abs() < 1e-12);
    }
}
