//! Target fusion across vehicles: the same class within a distance and a
//! time window is one target, listing every vehicle that saw it.
//!
//! Each vehicle's track keeps its link to the target it joined (so a track
//! does not hop between targets as its estimate moves); a new track joins
//! the nearest target of its class within `max(distance_m, 2·σ)` seen in the
//! window, else starts a new one. A target's position is the inverse-
//! variance mean of the latest estimate of every track in it, so a long
//! track does not outweigh a second vehicle's view.

use crate::geo::distance_m;
use serde::Serialize;
use std::collections::BTreeMap;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionParams {
    /// Same class within this many metres is one target.
    pub distance_m: f64,
    /// A target not seen for this long no longer takes new tracks, seconds.
    pub window_s: f64,
}

impl Default for FusionParams {
    fn default() -> Self {
        Self {
            distance_m: 8.0,
            window_s: 30.0,
        }
    }
}

/// One observation: a vehicle's track at one time.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation<'a> {
    pub vehicle: &'a str,
    pub track: u32,
    pub class: &'a str,
    pub score: f32,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub uncertainty_m: f64,
    pub t_s: f64,
}

#[derive(Debug, Clone, PartialEq)]
struct Member {
    lat: f64,
    lon: f64,
    sigma: f64,
}

/// A fused target.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fused {
    pub id: u32,
    pub class: String,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// One-sigma of the fused position, metres.
    pub uncertainty_m: f64,
    pub score: f32,
    pub vehicles: Vec<String>,
    pub first_seen_s: f64,
    pub last_seen_s: f64,
    pub observations: u64,
    #[serde(skip)]
    members: BTreeMap<(String, u32), Member>,
}

impl Fused {
    fn recompute(&mut self) {
        let (mut w, mut lat, mut lon) = (0.0, 0.0, 0.0);
        for m in self.members.values() {
            let wi = 1.0 / m.sigma.max(0.1).powi(2);
            w += wi;
            lat += wi * m.lat;
            lon += wi * m.lon;
        }
        if w > 0.0 {
            self.lat_deg = lat / w;
            self.lon_deg = lon / w;
            self.uncertainty_m = (1.0 / w).sqrt();
        }
        let mut v: Vec<String> = self.members.keys().map(|(v, _)| v.clone()).collect();
        v.dedup();
        self.vehicles = v;
    }
}

#[derive(Debug, Default)]
pub struct Fusion {
    params: FusionParams,
    targets: Vec<Fused>,
    /// (vehicle, track) → index into `targets`.
    links: BTreeMap<(String, u32), usize>,
}

impl Fusion {
    pub fn new(params: FusionParams) -> Self {
        Self {
            params,
            ..Self::default()
        }
    }

    /// Adds one observation; returns the id of the target it went to.
    pub fn add(&mut self, o: &Observation<'_>) -> u32 {
        let key = (o.vehicle.to_string(), o.track);
        let member = Member {
            lat: o.lat_deg,
            lon: o.lon_deg,
            sigma: o.uncertainty_m,
        };
        let linked = self.links.get(&key).copied().filter(|&i| {
            self.targets.get(i).is_some_and(|t| {
                t.class == o.class && o.t_s - t.last_seen_s <= self.params.window_s
            })
        });
        let i = match linked.or_else(|| self.nearest(o)) {
            Some(i) => i,
            None => {
                let id = u32::try_from(self.targets.len() + 1).unwrap_or(u32::MAX);
                self.targets.push(Fused {
                    id,
                    class: o.class.to_string(),
                    lat_deg: o.lat_deg,
                    lon_deg: o.lon_deg,
                    uncertainty_m: o.uncertainty_m,
                    score: o.score,
                    vehicles: Vec::new(),
                    first_seen_s: o.t_s,
                    last_seen_s: o.t_s,
                    observations: 0,
                    members: BTreeMap::new(),
                });
                self.targets.len() - 1
            }
        };
        self.links.insert(key.clone(), i);
        let Some(t) = self.targets.get_mut(i) else {
            return 0;
        };
        t.members.insert(key, member);
        t.score = t.score.max(o.score);
        t.first_seen_s = t.first_seen_s.min(o.t_s);
        t.last_seen_s = t.last_seen_s.max(o.t_s);
        t.observations += 1;
        t.recompute();
        t.id
    }

    fn nearest(&self, o: &Observation<'_>) -> Option<usize> {
        let mut best: Option<(usize, f64)> = None;
        for (i, t) in self.targets.iter().enumerate() {
            if t.class != o.class || o.t_s - t.last_seen_s > self.params.window_s {
                continue;
            }
            let d = distance_m((t.lat_deg, t.lon_deg), (o.lat_deg, o.lon_deg));
            let gate = self
                .params
                .distance_m
                .max(2.0 * o.uncertainty_m.hypot(t.uncertainty_m));
            if d <= gate && best.is_none_or(|(_, bd)| d < bd) {
                best = Some((i, d));
            }
        }
        best.map(|(i, _)| i)
    }

    pub fn targets(&self) -> &[Fused] {
        &self.targets
    }

    /// The targets as a GeoJSON FeatureCollection of Points (CONTRACT).
    pub fn geojson(&self) -> serde_json::Value {
        let features: Vec<serde_json::Value> = self
            .targets
            .iter()
            .map(|t| {
                serde_json::json!({
                    "type": "Feature",
                    "id": t.id,
                    "geometry": {"type": "Point", "coordinates": [t.lon_deg, t.lat_deg]},
                    "properties": {
                        "class": t.class,
                        "score": t.score,
                        "vehicles": t.vehicles,
                        "first_seen_s": t.first_seen_s,
                        "last_seen_s": t.last_seen_s,
                        "uncertainty_m": t.uncertainty_m,
                        "observations": t.observations,
                    }
                })
            })
            .collect();
        serde_json::json!({"type": "FeatureCollection", "features": features})
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::offset;

    fn obs<'a>(v: &'a str, track: u32, class: &'a str, n: f64, e: f64, t: f64) -> Observation<'a> {
        let (lat, lon) = offset(46.0, 5.0, n, e);
        Observation {
            vehicle: v,
            track,
            class,
            score: 0.8,
            lat_deg: lat,
            lon_deg: lon,
            uncertainty_m: 2.0,
            t_s: t,
        }
    }

    #[test]
    fn two_vehicles_seeing_one_object_make_one_target() {
        let mut f = Fusion::new(FusionParams::default());
        let a = f.add(&obs("v1", 3, "person", 10.0, 10.0, 0.0));
        let b = f.add(&obs("v2", 7, "person", 12.0, 9.0, 1.0));
        assert_eq!(a, b);
        assert_eq!(f.targets().len(), 1);
        let t = &f.targets()[0];
        assert_eq!(t.vehicles, vec!["v1".to_string(), "v2".to_string()]);
        let (lat, lon) = offset(46.0, 5.0, 11.0, 9.5);
        assert!(distance_m((t.lat_deg, t.lon_deg), (lat, lon)) < 0.05);
    }

    #[test]
    fn other_classes_far_objects_and_old_targets_stay_apart() {
        let mut f = Fusion::new(FusionParams::default());
        f.add(&obs("v1", 1, "person", 0.0, 0.0, 0.0));
        f.add(&obs("v2", 1, "car", 1.0, 0.0, 0.0));
        f.add(&obs("v2", 2, "person", 40.0, 0.0, 0.0));
        f.add(&obs("v3", 1, "person", 0.5, 0.0, 100.0));
        assert_eq!(f.targets().len(), 4);
    }

    #[test]
    fn a_track_stays_with_its_target_as_its_estimate_moves() {
        let mut f = Fusion::new(FusionParams::default());
        let a = f.add(&obs("v1", 1, "person", 0.0, 0.0, 0.0));
        f.add(&obs("v2", 1, "person", 30.0, 0.0, 0.0));
        // v1's estimate drifts towards the second target: it does not hop.
        let b = f.add(&obs("v1", 1, "person", 20.0, 0.0, 1.0));
        assert_eq!(a, b);
        assert_eq!(f.targets()[0].observations, 2);
        let g = f.geojson();
        assert_eq!(g["features"].as_array().map(Vec::len), Some(2));
        assert_eq!(g["features"][0]["properties"]["class"], "person");
    }
}
