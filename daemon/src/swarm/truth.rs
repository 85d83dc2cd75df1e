//! `swarm.targets-from = "ground-truth"`: the targets a simulated vehicle
//! reports are the recording's `/ground_truth` obstacles (`halo sim-survey`
//! writes them), so a swarm test can measure geo-referencing and fusion
//! without four detectors sharing one CPU. Read whole at start (a few KB per
//! minute), looked up by recording time.

use super::RawTarget;
use halo_hal::recording::{JsonTopic, ReadMode, RecordingReader};
use std::path::Path;

#[derive(serde::Deserialize)]
struct Frame {
    #[serde(default)]
    obstacles: Vec<Obstacle>,
}

#[derive(serde::Deserialize)]
struct Obstacle {
    class: String,
    bearing_deg: f64,
    #[serde(default)]
    elevation_deg: f64,
    /// From the body origin to the billboard: slant, not horizontal.
    range_m: f64,
}

/// Truth per recorded frame set, in recording time order.
#[derive(Debug, Default)]
pub struct TruthTable {
    frames: Vec<(u64, Vec<RawTarget>)>,
}

impl TruthTable {
    /// Every `/ground_truth` message of the recording; class names mapped
    /// to the detector's class ids (unknown names are skipped).
    pub fn load(path: &Path, classes: &[String]) -> Result<Self, String> {
        let mut r = RecordingReader::open(path, ReadMode::Strict).map_err(|e| e.to_string())?;
        r.set_filter(|c| c.json == Some(JsonTopic::GroundTruth));
        let mut frames = Vec::new();
        while let Some(m) = r.next_message().map_err(|e| e.to_string())? {
            let Ok(f) = serde_json::from_slice::<Frame>(m.data) else {
                continue;
            };
            let targets = f
                .obstacles
                .iter()
                .enumerate()
                .filter_map(|(i, o)| {
                    let class_id = classes.iter().position(|c| *c == o.class)?;
                    Some(RawTarget {
                        // Truth lists obstacles in scenario order: the index
                        // stands for a track id.
                        track: u32::try_from(i).unwrap_or(u32::MAX),
                        class_id: u16::try_from(class_id).unwrap_or(u16::MAX),
                        score: 1.0,
                        bearing_deg: o.bearing_deg as f32,
                        // Targets carry horizontal range, as avoidance's do.
                        range_m: (o.range_m * o.elevation_deg.to_radians().cos()) as f32,
                        range_sigma_m: 0.0,
                    })
                })
                .collect();
            frames.push((m.log_time, targets));
        }
        Ok(Self { frames })
    }

    /// The truth of the last frame set at or before recording time `t_ns`.
    pub fn at(&self, t_ns: u64) -> &[RawTarget] {
        let i = self.frames.partition_point(|(t, _)| *t <= t_ns);
        i.checked_sub(1)
            .and_then(|i| self.frames.get(i))
            .map_or(&[], |(_, v)| v.as_slice())
    }
}
