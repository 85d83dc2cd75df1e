//! Class-aware greedy NMS, optionally periodic in x (panorama wrap-around).

use super::decode::Candidate;

/// IoU of two boxes; with `period`, b is also compared shifted by ±period.
pub fn iou(a: &Candidate, b: &Candidate, period: Option<f32>) -> f32 {
    let one = |dx: f32| {
        let iw = (a.x2.min(b.x2 + dx) - a.x1.max(b.x1 + dx)).max(0.0);
        let ih = (a.y2.min(b.y2) - a.y1.max(b.y1)).max(0.0);
        let inter = iw * ih;
        let union = (a.x2 - a.x1) * (a.y2 - a.y1) + (b.x2 - b.x1) * (b.y2 - b.y1) - inter;
        if union > 0.0 { inter / union } else { 0.0 }
    };
    match period {
        None => one(0.0),
        Some(p) => one(0.0).max(one(p)).max(one(-p)),
    }
}

/// Sort by score and suppress, in place: on return `boxes[..n]` are the kept boxes,
/// best first, n ≤ `max_keep`. No allocation.
pub fn nms_in_place(boxes: &mut [Candidate], iou_threshold: f32, period: Option<f32>, max_keep: usize) -> usize {
    boxes.sort_unstable_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept = 0;
    for i in 0..boxes.len() {
        if kept >= max_keep {
            break;
        }
        let cand = boxes[i];
        let suppressed = boxes[..kept]
            .iter()
            .any(|k| k.class == cand.class && iou(k, &cand, period) > iou_threshold);
        if !suppressed {
            boxes[kept] = cand;
            kept += 1;
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(x1: f32, x2: f32, score: f32, class: u16) -> Candidate {
        Candidate { x1, y1: 0.0, x2, y2: 10.0, score, class }
    }

    #[test]
    fn suppresses_same_class_only_and_keeps_best() {
        let mut v = vec![b(0.0, 10.0, 0.5, 0), b(1.0, 11.0, 0.9, 0), b(1.0, 11.0, 0.8, 1), b(50.0, 60.0, 0.3, 0)];
        let n = nms_in_place(&mut v, 0.5, None, 10);
        assert_eq!(n, 3);
        assert_eq!(v[0].score, 0.9);
        assert_eq!(v[1].class, 1);
        assert_eq!(v[2].x1, 50.0);
    }

    #[test]
    fn wrap_period_matches_across_seam() {
        // Same object seen at x≈-5..5 and x≈95..105 on a 100 px panorama.
        let a = b(-5.0, 5.0, 0.9, 0);
        let c = b(95.0, 105.0, 0.8, 0);
        assert_eq!(iou(&a, &c, None), 0.0);
        assert!((iou(&a, &c, Some(100.0)) - 1.0).abs() < 1e-6);
        let mut v = vec![c, a];
        assert_eq!(nms_in_place(&mut v, 0.5, Some(100.0), 10), 1);
        assert_eq!(v[0].score, 0.9);
    }
}
