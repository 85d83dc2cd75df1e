//! `halo bench --plot OUT.png`: latency over time (top) and the per-stage
//! breakdown of the median and 99th-percentile frame set (bottom).

use super::canvas::{Canvas, PngError, Rgb};
use super::Report;
use crate::latency::{Sample, Stage};
use std::path::Path;

const W: i64 = 900;
const H: i64 = 520;
const BG: Rgb = [255, 255, 255];
const INK: Rgb = [40, 40, 40];
const GRID: Rgb = [220, 220, 220];

fn colour(s: Stage) -> Rgb {
    match s {
        Stage::Capture => [230, 140, 20],
        Stage::Stitch => [40, 160, 60],
        Stage::Detect => [40, 90, 200],
        Stage::Avoid => [150, 60, 170],
        Stage::EndToEnd => [210, 30, 30],
    }
}

fn value(s: &Sample, st: Stage) -> f64 {
    match st {
        Stage::Capture => s.capture_ms,
        Stage::Stitch => s.stitch_ms,
        Stage::Detect => s.detect_ms,
        Stage::Avoid => s.avoid_ms,
        Stage::EndToEnd => s.e2e_ms,
    }
}

/// 1, 2 or 5 times a power of ten, at least `x`.
pub fn nice_ceiling(x: f64) -> f64 {
    if !x.is_finite() || x <= 0.0 {
        return 1.0;
    }
    let p = 10f64.powf(x.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * p)
        .find(|v| *v >= x)
        .unwrap_or(10.0 * p)
}

fn label(v: f64) -> String {
    if v >= 10.0 || v == 0.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

/// Draw the chart of one run.
pub fn render(series: &[Sample], report: &Report) -> Canvas {
    let mut c = Canvas::new(W as u32, H as u32, BG);
    let title = format!(
        "HALO BENCH  {} FRAME SETS  {:.2} FPS  BOUND BY {}",
        report.frames,
        report.fps,
        report.bounding().name()
    );
    c.text(20, 12, &title, INK, 3);
    time_panel(&mut c, series, (70, 50, W - 90, 260));
    breakdown_panel(&mut c, report, (70, 370, W - 90, 110));
    c
}

fn time_panel(c: &mut Canvas, series: &[Sample], (x0, y0, w, h): (i64, i64, i64, i64)) {
    let ymax = nice_ceiling(
        series
            .iter()
            .flat_map(|s| Stage::ALL.map(|st| value(s, st)))
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max),
    );
    let tmax = nice_ceiling(series.last().map_or(1.0, |s| s.t_ms / 1000.0));
    for i in 0..=4 {
        let y = y0 + h - h * i / 4;
        c.rect(x0, y, w, 1, GRID);
        let l = label(ymax * i as f64 / 4.0);
        c.text(x0 - 8 - 8 * l.len() as i64, y - 5, &l, INK, 2);
    }
    for i in 0..=4 {
        let x = x0 + w * i / 4;
        c.rect(x, y0, 1, h, GRID);
        c.text(x - 6, y0 + h + 8, &label(tmax * i as f64 / 4.0), INK, 2);
    }
    c.text(x0 - 60, y0 - 16, "MS", INK, 2);
    c.text(x0 + w - 140, y0 + h + 24, "CAPTURE TIME S", INK, 2);
    let px = |t_ms: f64| x0 + ((t_ms / 1000.0 / tmax) * w as f64).round() as i64;
    let py = |v: f64| y0 + h - ((v / ymax).min(1.0) * h as f64).round() as i64;
    for st in Stage::ALL {
        let mut prev: Option<(i64, i64)> = None;
        for s in series {
            let v = value(s, st);
            // Frame sets the link never sent (superseded) leave a gap, not a break.
            if !v.is_finite() {
                continue;
            }
            let p = (px(s.t_ms), py(v));
            match prev {
                Some(q) => c.line(q, p, colour(st)),
                None => c.rect(p.0 - 1, p.1 - 1, 3, 3, colour(st)),
            }
            prev = Some(p);
        }
    }
    let mut lx = x0 + 10;
    for st in Stage::ALL {
        let name = if st == Stage::EndToEnd {
            "CAPTURE>SEND"
        } else {
            st.name()
        };
        c.rect(lx, y0 + 8, 14, 10, colour(st));
        lx += 20 + c.text(lx + 20, y0 + 8, name, colour(st), 2) + 16;
    }
}

fn breakdown_panel(c: &mut Canvas, r: &Report, (x0, y0, w, h): (i64, i64, i64, i64)) {
    let stages = [Stage::Capture, Stage::Stitch, Stage::Detect, Stage::Avoid];
    let get = |st: Stage| r.stages.get(st as usize).copied().unwrap_or_default();
    let total99: f64 = stages.iter().map(|s| get(*s).p99_ms).sum();
    let scale = nice_ceiling(total99.max(get(Stage::EndToEnd).p99_ms));
    c.text(x0 - 60, y0 - 26, "PER STAGE MS (STACKED)", INK, 2);
    let bar_h = h / 3;
    for (row, (name, pick)) in [("P50", 0usize), ("P99", 1usize)].iter().enumerate() {
        let y = y0 + row as i64 * (bar_h + 16);
        c.text(x0 - 60, y + bar_h / 2 - 5, name, INK, 2);
        let mut x = x0;
        for st in stages {
            let s = get(st);
            let v = if *pick == 0 { s.p50_ms } else { s.p99_ms };
            let bw = ((v / scale) * w as f64).round() as i64;
            c.rect(x, y, bw.max(1), bar_h, colour(st));
            if bw > 60 {
                c.text(x + 4, y + bar_h / 2 - 5, &label(v), BG, 2);
            }
            x += bw;
        }
        let e2e = get(Stage::EndToEnd);
        let ev = if *pick == 0 { e2e.p50_ms } else { e2e.p99_ms };
        if ev.is_finite() && e2e.count > 0 {
            let ex = x0 + ((ev / scale) * w as f64).round() as i64;
            c.rect(ex, y - 4, 3, bar_h + 8, colour(Stage::EndToEnd));
        }
    }
    c.text(x0 + w - 60, y0 + h + 4, &label(scale), INK, 2);
    c.text(x0, y0 + h + 4, "0", INK, 2);
}

/// Render and write the plot.
pub fn write(path: &Path, series: &[Sample], report: &Report) -> Result<(), PngError> {
    render(series, report).write_png(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::latency::Summary;

    #[test]
    fn nice_ceilings() {
        assert_eq!(nice_ceiling(0.0), 1.0);
        assert_eq!(nice_ceiling(3.0), 5.0);
        assert_eq!(nice_ceiling(11.0), 20.0);
        assert_eq!(nice_ceiling(1000.0), 1000.0);
        assert_eq!(nice_ceiling(f64::NAN), 1.0);
    }

    #[test]
    fn chart_draws_every_stage_colour() {
        let series: Vec<Sample> = (0..20)
            .map(|i| Sample {
                t_ms: f64::from(i) * 100.0,
                stamp_ns: 0,
                capture_ms: 5.0,
                stitch_ms: 40.0,
                detect_ms: 300.0,
                avoid_ms: 2.0,
                e2e_ms: if i % 2 == 0 { 400.0 } else { f64::NAN },
            })
            .collect();
        let mk = |v| Summary {
            count: 20,
            p50_ms: v,
            p99_ms: v * 1.5,
            max_ms: v * 2.0,
        };
        let report = Report {
            frames: 20,
            fps: 2.5,
            stages: [mk(5.0), mk(40.0), mk(300.0), mk(2.0), mk(400.0)],
            ..Report::default()
        };
        let c = render(&series, &report);
        for st in Stage::ALL {
            let want = colour(st);
            let found = (0..c.height).any(|y| (0..c.width).any(|x| c.get(x, y) == Some(want)));
            assert!(found, "{st:?} not drawn");
        }
    }
}
