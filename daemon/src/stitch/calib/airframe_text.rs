//! Writes refined extrinsics back into an airframe file's text, changing
//! only the `yaw-deg` / `pitch-deg` / `roll-deg` values so comments, order
//! and formatting survive. Pure: the caller reads and writes the file.

use halo_config::Extrinsics;

#[derive(Debug, thiserror::Error, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum AirframeTextError {
    #[error("the file defines {found} [[camera]] tables, {given} cameras were calibrated (cameras from included files cannot be updated here)")]
    CameraCount { found: usize, given: usize },
    #[error("camera {0} has no [camera.extrinsics] table in this file")]
    NoExtrinsics(usize),
}

const KEYS: [&str; 3] = ["yaw-deg", "pitch-deg", "roll-deg"];

fn values(e: &Extrinsics) -> [f64; 3] {
    [e.yaw_deg, e.pitch_deg, e.roll_deg]
}

/// Splits `key = value  # comment` into (indent+key+" = ", comment part).
fn key_line<'a>(line: &'a str, key: &str) -> Option<(&'a str, &'a str)> {
    let t = line.trim_start();
    let rest = t.strip_prefix(key)?;
    let eq = rest.trim_start().strip_prefix('=')?;
    let value_start = line.len() - eq.trim_start().len();
    let comment = eq.find('#').map_or("", |i| &eq[i..]);
    Some((&line[..value_start], comment))
}

fn format_value(v: f64) -> String {
    // Four decimals is 0.0001°, far below calibration accuracy; keep a `.0`.
    let s = format!("{:.4}", v);
    let s = s.trim_end_matches('0');
    if s.ends_with('.') {
        format!("{s}0")
    } else {
        s.to_string()
    }
}

/// Returns `text` with camera i's angles set to `ext[i]`.
pub fn update_extrinsics(text: &str, ext: &[Extrinsics]) -> Result<String, AirframeTextError> {
    let found = text
        .lines()
        .filter(|l| l.trim_start().starts_with("[[camera]]"))
        .count();
    if found != ext.len() {
        return Err(AirframeTextError::CameraCount {
            found,
            given: ext.len(),
        });
    }
    let mut out = Vec::new();
    let mut cam: Option<usize> = None;
    let mut in_ext = false;
    let mut seen = vec![[false; 3]; ext.len()];
    let mut has_section = vec![false; ext.len()];
    let mut header_line = vec![0usize; ext.len()];
    for line in text.lines() {
        let t = line.trim_start();
        if t.starts_with('[') {
            if t.starts_with("[[camera]]") {
                cam = Some(cam.map_or(0, |c| c + 1));
            }
            in_ext = t.starts_with("[camera.extrinsics]");
            if let (true, Some(c)) = (in_ext, cam) {
                has_section[c] = true;
                header_line[c] = out.len();
            }
            out.push(line.to_string());
            continue;
        }
        if let (true, Some(c)) = (in_ext, cam) {
            if let Some(k) = KEYS.iter().position(|k| key_line(line, k).is_some()) {
                if let Some((head, comment)) = key_line(line, KEYS[k]) {
                    let v = format_value(values(&ext[c])[k]);
                    let sep = if comment.is_empty() { "" } else { " " };
                    out.push(format!("{head}{v}{sep}{comment}"));
                    seen[c][k] = true;
                    continue;
                }
            }
        }
        out.push(line.to_string());
    }
    // Keys a file left at their default get inserted under the header, last camera first
    // so earlier insertion points stay valid.
    for c in (0..ext.len()).rev() {
        if !has_section[c] {
            return Err(AirframeTextError::NoExtrinsics(c));
        }
        for k in (0..3).rev() {
            if !seen[c][k] {
                out.insert(
                    header_line[c] + 1,
                    format!("{} = {}", KEYS[k], format_value(values(&ext[c])[k])),
                );
            }
        }
    }
    let mut s = out.join("\n");
    if text.ends_with('\n') {
        s.push('\n');
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "# rig\n[[camera]]\nname = \"a\"\n[camera.extrinsics]\nyaw-deg = 0.0   # forward\npitch-deg = -5.0\n\n[[camera]]\nname = \"b\"\n[camera.intrinsics]\nfx = 1.0\n[camera.extrinsics]\nyaw-deg = 180.0\n";

    fn e(y: f64, p: f64, r: f64) -> Extrinsics {
        Extrinsics {
            yaw_deg: y,
            pitch_deg: p,
            roll_deg: r,
            position_m: [0.0; 3],
        }
    }

    #[test]
    fn replaces_values_and_keeps_comments() {
        let out = update_extrinsics(TEXT, &[e(0.12345, -4.5, 0.0), e(181.0, 1.0, -0.25)]).unwrap();
        assert!(out.contains("yaw-deg = 0.1235 # forward"), "{out}");
        assert!(out.contains("pitch-deg = -4.5\n"));
        assert!(out.starts_with("# rig\n"));
        assert!(out.contains("fx = 1.0"));
        // Missing keys are added under the camera's extrinsics header.
        assert!(
            out.contains("[camera.extrinsics]\nroll-deg = 0.0\nyaw-deg = 0.1235"),
            "{out}"
        );
        assert!(
            out.contains(
                "[camera.extrinsics]\npitch-deg = 1.0\nroll-deg = -0.25\nyaw-deg = 181.0\n"
            ),
            "{out}"
        );
        assert!(out.ends_with('\n'));
    }

    #[test]
    fn counts_cameras() {
        assert!(matches!(
            update_extrinsics(TEXT, &[e(0.0, 0.0, 0.0)]),
            Err(AirframeTextError::CameraCount { found: 2, given: 1 })
        ));
        let no_ext = "[[camera]]\nname = \"a\"\n";
        assert_eq!(
            update_extrinsics(no_ext, &[e(0.0, 0.0, 0.0)]),
            Err(AirframeTextError::NoExtrinsics(0))
        );
    }
}
