//! Exact k-d tree over 64-d descriptors with two-nearest-neighbour queries,
//! for the ratio test.

#[derive(Debug, Clone)]
enum Node {
    Leaf(Vec<usize>),
    Split {
        dim: usize,
        value: f32,
        left: usize,
        right: usize,
    },
}

#[derive(Debug, Clone)]
pub struct KdTree<'a> {
    points: &'a [[f32; 64]],
    nodes: Vec<Node>,
}

const LEAF: usize = 8;

fn dist2(a: &[f32; 64], b: &[f32; 64]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

impl<'a> KdTree<'a> {
    pub fn new(points: &'a [[f32; 64]]) -> Self {
        let mut t = Self {
            points,
            nodes: Vec::new(),
        };
        t.build((0..points.len()).collect());
        t
    }

    fn build(&mut self, mut idx: Vec<usize>) -> usize {
        let me = self.nodes.len();
        if idx.len() <= LEAF {
            self.nodes.push(Node::Leaf(idx));
            return me;
        }
        // Split on the widest dimension at its median.
        let dim = (0..64)
            .max_by(|&a, &b| {
                let spread = |d: usize| {
                    let (lo, hi) = idx.iter().fold((f32::MAX, f32::MIN), |(lo, hi), &i| {
                        (lo.min(self.points[i][d]), hi.max(self.points[i][d]))
                    });
                    hi - lo
                };
                spread(a).total_cmp(&spread(b))
            })
            .unwrap_or(0);
        idx.sort_by(|&a, &b| self.points[a][dim].total_cmp(&self.points[b][dim]));
        let mid = idx.len() / 2;
        let value = self.points[idx[mid]][dim];
        let right_idx = idx.split_off(mid);
        self.nodes.push(Node::Leaf(Vec::new()));
        let left = self.build(idx);
        let right = self.build(right_idx);
        self.nodes[me] = Node::Split {
            dim,
            value,
            left,
            right,
        };
        me
    }

    /// The two nearest points to `q`: ((index, squared distance), second).
    pub fn nearest2(&self, q: &[f32; 64]) -> Option<((usize, f32), (usize, f32))> {
        let mut best = [(usize::MAX, f32::INFINITY); 2];
        if !self.nodes.is_empty() {
            self.search(0, q, &mut best);
        }
        (best[1].0 != usize::MAX).then_some((best[0], best[1]))
    }

    fn search(&self, node: usize, q: &[f32; 64], best: &mut [(usize, f32); 2]) {
        match &self.nodes[node] {
            Node::Leaf(idx) => {
                for &i in idx {
                    let d = dist2(q, &self.points[i]);
                    if d < best[0].1 {
                        best[1] = best[0];
                        best[0] = (i, d);
                    } else if d < best[1].1 {
                        best[1] = (i, d);
                    }
                }
            }
            Node::Split {
                dim,
                value,
                left,
                right,
            } => {
                let diff = q[*dim] - value;
                let (near, far) = if diff < 0.0 {
                    (*left, *right)
                } else {
                    (*right, *left)
                };
                self.search(near, q, best);
                if diff * diff < best[1].1 {
                    self.search(far, q, best);
                }
            }
        }
    }
}

/// Matches of `a` into `b` that pass Lowe's ratio test (distance ratio
/// below `ratio`) and are mutual nearest neighbours: (index in a, index in b).
pub fn match_descriptors(a: &[[f32; 64]], b: &[[f32; 64]], ratio: f32) -> Vec<(usize, usize)> {
    let (ta, tb) = (KdTree::new(a), KdTree::new(b));
    let r2 = ratio * ratio;
    a.iter()
        .enumerate()
        .filter_map(|(i, q)| {
            let ((j, d1), (_, d2)) = tb.nearest2(q)?;
            if d1 >= r2 * d2 {
                return None;
            }
            let ((back, _), _) = ta.nearest2(&b[j])?;
            (back == i).then_some((i, j))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(n: usize, seed: u64) -> Vec<[f32; 64]> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                let mut p = [0.0f32; 64];
                for v in &mut p {
                    s = s
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    *v = (s >> 40) as f32 / (1u64 << 24) as f32;
                }
                p
            })
            .collect()
    }

    #[test]
    fn nearest2_matches_brute_force() {
        let p = pts(300, 1);
        let t = KdTree::new(&p);
        for q in pts(40, 2) {
            let mut d: Vec<(usize, f32)> = p
                .iter()
                .enumerate()
                .map(|(i, x)| (i, dist2(&q, x)))
                .collect();
            d.sort_by(|a, b| a.1.total_cmp(&b.1));
            let (a, b) = t.nearest2(&q).unwrap();
            assert_eq!((a.0, b.0), (d[0].0, d[1].0));
        }
    }

    #[test]
    fn ratio_test_keeps_distinct_matches() {
        let a = pts(100, 3);
        let mut b: Vec<[f32; 64]> = a.iter().map(|p| p.map(|v| v + 0.001)).collect();
        b.extend(pts(50, 4));
        let m = match_descriptors(&a, &b, 0.8);
        assert_eq!(m.len(), 100);
        assert!(m.iter().all(|&(i, j)| i == j));
    }
}
