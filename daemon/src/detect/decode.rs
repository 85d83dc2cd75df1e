//! Output decoders for the three supported layouts. Each reads one batch element and
//! appends candidates (model-input pixels, x1 y1 x2 y2) above the score threshold.
//! The output vector is preallocated; when it is full, further candidates are dropped
//! rather than growing it on the frame path.

use halo_config::DetectorFormat;

/// One box before NMS, in model-input pixels until mapped back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub x1: f32,
    pub y1: f32,
    pub x2: f32,
    pub y2: f32,
    pub score: f32,
    pub class: u16,
    /// Box touches a tile edge that cuts the image ([`CUT_LEFT`] | [`CUT_RIGHT`]): it may
    /// show only part of the object.
    pub cut: u8,
}

pub const CUT_LEFT: u8 = 1;
pub const CUT_RIGHT: u8 = 2;

/// Malformed output tensor.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("output dims {dims:?} with {len} values do not fit {format} with {classes} classes")]
pub struct DecodeError {
    pub format: &'static str,
    pub dims: [usize; 2],
    pub len: usize,
    pub classes: usize,
}

fn push(out: &mut Vec<Candidate>, c: Candidate) {
    if out.len() < out.capacity() {
        out.push(c);
    }
}

fn from_center(cx: f32, cy: f32, w: f32, h: f32, score: f32, class: usize) -> Candidate {
    Candidate {
        x1: cx - w / 2.0,
        y1: cy - h / 2.0,
        x2: cx + w / 2.0,
        y2: cy + h / 2.0,
        score,
        class: u16::try_from(class).unwrap_or(u16::MAX),
        cut: 0,
    }
}

/// Best class and its score from a strided score row.
fn best_class(n_classes: usize, score_at: impl Fn(usize) -> f32) -> (usize, f32) {
    let mut best = (0, f32::NEG_INFINITY);
    for k in 0..n_classes {
        let s = score_at(k);
        if s > best.1 {
            best = (k, s);
        }
    }
    best
}

/// Decode one batch element: `dims` are the two dims after batch, `data` their values.
pub fn decode(
    format: DetectorFormat,
    dims: [usize; 2],
    data: &[f32],
    n_classes: usize,
    score_threshold: f32,
    out: &mut Vec<Candidate>,
) -> Result<(), DecodeError> {
    let err = || DecodeError {
        format: format.name(),
        dims,
        len: data.len(),
        classes: n_classes,
    };
    if data.len() != dims[0] * dims[1] {
        return Err(err());
    }
    match format {
        DetectorFormat::Yolov8 => {
            // [4+nc, N], channel-major: no objectness, class scores are final.
            let [c, n] = dims;
            if c != 4 + n_classes {
                return Err(err());
            }
            for j in 0..n {
                let (k, s) = best_class(n_classes, |k| data[(4 + k) * n + j]);
                if s >= score_threshold {
                    let at = |r: usize| data[r * n + j];
                    push(out, from_center(at(0), at(1), at(2), at(3), s, k));
                }
            }
        }
        DetectorFormat::Yolov5 => {
            // [N, 5+nc], anchor-major: score = objectness × class probability.
            let [n, c] = dims;
            if c != 5 + n_classes {
                return Err(err());
            }
            for row in data.chunks_exact(c).take(n) {
                let obj = row[4];
                if obj < score_threshold {
                    continue; // product cannot exceed objectness for probabilities ≤ 1
                }
                let (k, p) = best_class(n_classes, |k| row[5 + k]);
                let s = obj * p;
                if s >= score_threshold {
                    push(out, from_center(row[0], row[1], row[2], row[3], s, k));
                }
            }
        }
        DetectorFormat::End2end => {
            // [K, 6]: x1 y1 x2 y2 score class, NMS already done in the graph.
            if dims[1] != 6 {
                return Err(err());
            }
            for row in data.chunks_exact(6) {
                let (s, cls) = (row[4], row[5]);
                // Written so NaN scores or classes are rejected too.
                let keep = s >= score_threshold && cls >= 0.0 && (cls.round() as usize) < n_classes;
                if !keep {
                    continue;
                }
                push(
                    out,
                    Candidate {
                        x1: row[0],
                        y1: row[1],
                        x2: row[2],
                        y2: row[3],
                        score: s,
                        class: cls.round() as u16,
                        cut: 0,
                    },
                );
            }
        }
    }
    Ok(())
}
