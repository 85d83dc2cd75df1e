//! Small dense least squares for the calibration fits.

/// Solves the n × n system `a · x = b` (row-major `a`) by Gaussian
/// elimination with partial pivoting; `None` when singular.
pub(crate) fn solve(mut a: Vec<f64>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    if a.len() != n * n {
        return None;
    }
    for c in 0..n {
        let piv = (c..n).max_by(|&i, &j| a[i * n + c].abs().total_cmp(&a[j * n + c].abs()))?;
        if a[piv * n + c].abs() < 1e-300 {
            return None;
        }
        if piv != c {
            for k in 0..n {
                a.swap(piv * n + k, c * n + k);
            }
            b.swap(piv, c);
        }
        for r in c + 1..n {
            let f = a[r * n + c] / a[c * n + c];
            if f != 0.0 {
                for k in c..n {
                    a[r * n + k] -= f * a[c * n + k];
                }
                b[r] -= f * b[c];
            }
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|k| a[r * n + k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r * n + r];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Accumulates normal equations AᵀA x = Aᵀb one row at a time.
#[derive(Debug, Clone)]
pub(crate) struct Normal {
    n: usize,
    ata: Vec<f64>,
    atb: Vec<f64>,
}

impl Normal {
    pub(crate) fn new(n: usize) -> Self {
        Self {
            n,
            ata: vec![0.0; n * n],
            atb: vec![0.0; n],
        }
    }

    pub(crate) fn add(&mut self, row: &[f64], rhs: f64, weight: f64) {
        for i in 0..self.n {
            for j in 0..self.n {
                self.ata[i * self.n + j] += weight * row[i] * row[j];
            }
            self.atb[i] += weight * row[i] * rhs;
        }
    }

    pub(crate) fn solve(self) -> Option<Vec<f64>> {
        solve(self.ata, self.atb)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_small_system() {
        let x = solve(
            vec![2.0, 1.0, 0.0, 1.0, 3.0, 1.0, 0.0, 1.0, 4.0],
            vec![3.0, 5.0, 5.0],
        )
        .unwrap();
        for (v, w) in x.iter().zip([1.0, 1.0, 1.0]) {
            assert!((v - w).abs() < 1e-12);
        }
        assert!(solve(vec![1.0, 2.0, 2.0, 4.0], vec![1.0, 2.0]).is_none());
    }
}
