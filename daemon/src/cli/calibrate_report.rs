//! Text output of `halo calibrate`: per-pair outcome and residuals, per-camera
//! corrections, and the diff-like summary of what the airframe file would get.

use crate::stitch::calib::{CalibrationReport, PairOutcome, PairResidual};
use halo_config::{Camera, Extrinsics};
use std::fmt::Write;

const KEYS: [&str; 3] = ["yaw-deg", "pitch-deg", "roll-deg"];

fn angles(e: &Extrinsics) -> [f64; 3] {
    [e.yaw_deg, e.pitch_deg, e.roll_deg]
}

fn residual(list: &[PairResidual], a: usize, b: usize) -> Option<&PairResidual> {
    list.iter().find(|r| r.a == a && r.b == b)
}

/// RMS over the pairs that include camera `k` (each pair's RMS counted once:
/// the solve weights pairs by their match count, this summary does not).
fn camera_rms(list: &[PairResidual], k: usize) -> Option<(f64, f64)> {
    let rs: Vec<&PairResidual> = list.iter().filter(|r| r.a == k || r.b == k).collect();
    if rs.is_empty() {
        return None;
    }
    let n = rs.len() as f64;
    let px = rs.iter().map(|r| r.rms_px * r.rms_px).sum::<f64>() / n;
    let deg = rs.iter().map(|r| r.rms_deg * r.rms_deg).sum::<f64>() / n;
    Some((px.sqrt(), deg.sqrt()))
}

/// Pair lines, then camera lines. `cams` names the cameras.
pub fn residuals(cams: &[Camera], rep: &CalibrationReport) -> String {
    let name = |i: usize| cams.get(i).map_or("?", |c| c.name.as_str());
    let mut s = String::from("pairs:\n");
    for p in &rep.pairs {
        let _ = write!(s, "  {}-{} ({} / {}): ", p.a, p.b, name(p.a), name(p.b));
        match &p.outcome {
            PairOutcome::Accepted {
                kind,
                matches,
                inliers,
                rms_px,
            } => {
                let _ = write!(
                    s,
                    "accepted ({kind:?}, {inliers} of {matches} matches, model {rms_px:.2} px)"
                );
                let sol = rep.solution.as_ref();
                if let (Some(b), Some(a)) = (
                    sol.and_then(|x| residual(&x.before, p.a, p.b)),
                    sol.and_then(|x| residual(&x.after, p.a, p.b)),
                ) {
                    let _ = write!(
                        s,
                        "; residual {:.2} px / {:.3}° -> {:.2} px / {:.3}°",
                        b.rms_px, b.rms_deg, a.rms_px, a.rms_deg
                    );
                }
            }
            PairOutcome::Rejected { matches, reason } => {
                let _ = write!(s, "rejected ({matches} matches): {reason}");
            }
        }
        s.push('\n');
    }
    s += "cameras:\n";
    for (k, cam) in cams.iter().enumerate() {
        let _ = write!(s, "  {k} ({}): ", cam.name);
        let Some(sol) = &rep.solution else {
            s += "kept (no pair accepted)\n";
            continue;
        };
        match (camera_rms(&sol.before, k), camera_rms(&sol.after, k)) {
            (Some(b), Some(a)) => {
                let c = sol.corrections_deg.get(k).copied().unwrap_or([0.0; 3]);
                let _ = writeln!(
                    s,
                    "correction yaw {:+.3}° pitch {:+.3}° roll {:+.3}°; residual {:.2} px / {:.3}° -> {:.2} px / {:.3}°",
                    c[0], c[1], c[2], b.0, b.1, a.0, a.1
                );
            }
            _ => s += "kept (no accepted pair includes it)\n",
        }
    }
    s
}

/// `-`/`+` lines for every angle that changes at the file's 4-decimal precision.
pub fn diff(cams: &[Camera], new: &[Extrinsics]) -> String {
    let mut s = String::new();
    for (k, (cam, e)) in cams.iter().zip(new).enumerate() {
        let (old, new) = (angles(&cam.extrinsics), angles(e));
        let changed: Vec<usize> = (0..3)
            .filter(|&i| format!("{:.4}", old[i]) != format!("{:.4}", new[i]))
            .collect();
        if changed.is_empty() {
            continue;
        }
        let _ = writeln!(s, "camera {k} ({}) [camera.extrinsics]", cam.name);
        for i in changed {
            let _ = writeln!(s, "-   {} = {:?}", KEYS[i], old[i]);
            let _ = writeln!(s, "+   {} = {:.4}", KEYS[i], new[i]);
        }
    }
    if s.is_empty() {
        s += "no extrinsics change\n";
    }
    s
}
