//! `halo sim-survey`: several vehicles flying waypoint tracks over an aerial
//! photo; one recording per vehicle (ring with world targets, then survey
//! cameras, `/ground_truth`, the noisy reported `/vehicle_state`) and
//! `truth.json` with the true poses, targets and aerial.

use super::sim_rig::{decode_rgb, decode_rgba, parse_rgb, write_frame_set, Projection};
use crate::exit;
use crate::sim::scenario::VehicleSpec;
use crate::sim::survey_truth::{document, VehicleTruth, World};
use crate::sim::{parse_scenario, Aerial, Patch, Photo, RigOptions, SwarmVehicle, Target};
use crate::stitch::render::SourceProjection;
use clap::Args;
use halo_hal::recording::{JsonTopic, RecordingInfo, RecordingWriter, WriterOptions};
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct SimSurveyArgs {
    /// Scenario TOML (see tests/fixtures/swarm/scenario.toml).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Airframe of every vehicle that names none in the scenario.
    #[arg(long)]
    pub airframe: Option<PathBuf>,
    /// Frame sets to render per vehicle.
    #[arg(long)]
    pub frames: u32,
    /// Frame rate [default: the first vehicle's first camera's fps].
    #[arg(long)]
    pub fps: Option<f64>,
    /// Output folder: `<vehicle-id>.mcap` each, and `truth.json`.
    #[arg(long)]
    pub out_dir: PathBuf,
    /// Aerial photo, instead of the scenario's `aerial.image`.
    #[arg(long)]
    pub aerial: Option<PathBuf>,
    /// 360° photo behind the ring, as `sim-rig --panorama` [default: flat sky over flat ground].
    #[arg(long)]
    pub panorama: Option<PathBuf>,
    /// How the panorama's rows map to elevation.
    #[arg(long, value_enum, default_value = "equirect")]
    pub projection: Projection,
    /// Elevation of the panorama's top edge [default: 90 equirect, the airframe's top-deg cylindrical].
    #[arg(long, allow_hyphen_values = true)]
    pub top_deg: Option<f64>,
    /// Elevation of the panorama's bottom edge [default: -90 equirect, the airframe's bottom-deg cylindrical].
    #[arg(long, allow_hyphen_values = true)]
    pub bottom_deg: Option<f64>,
    /// Seed of the sensor noise (the reported-pose error has the scenario's seeds).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sensor noise standard deviation, grey levels (0 = none).
    #[arg(long, default_value_t = 1.0)]
    pub noise: f64,
    /// JPEG quality of the recorded frames.
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(u8).range(1..=100))]
    pub jpeg_quality: u8,
    /// Sky colour, `R,G,B` (and of the photo's transparent parts).
    #[arg(long, default_value = "170,190,215", value_parser = parse_rgb)]
    pub sky: [u8; 3],
}

type Failure = (u8, String);

pub fn main(a: SimSurveyArgs) -> u8 {
    match sim_survey(a) {
        Ok(()) => exit::OK,
        Err((code, msg)) => {
            eprintln!("halo sim-survey: {msg}");
            code
        }
    }
}

fn load_airframe(path: &Path) -> Result<halo_config::Airframe, Failure> {
    halo_config::load(path).map_err(|errs| {
        let lines: Vec<String> = errs.0.iter().map(ToString::to_string).collect();
        (exit::CONFIG, lines.join("\n"))
    })
}

fn sim_survey(a: SimSurveyArgs) -> Result<(), Failure> {
    let usage = |m: String| (exit::USAGE, m);
    let data = |m: String| (exit::DATA, m);
    if a.frames == 0 {
        return Err(usage("--frames must be at least 1".into()));
    }
    let text = std::fs::read_to_string(&a.scenario)
        .map_err(|e| data(format!("{}: {e}", a.scenario.display())))?;
    let mut sc = parse_scenario(&a.scenario, &text).map_err(|e| (exit::CONFIG, e.to_string()))?;
    if let Some(p) = &a.aerial {
        sc.aerial.image.clone_from(p);
    }
    let mut airframes = Vec::with_capacity(sc.vehicle.len());
    for v in &sc.vehicle {
        let Some(path) = v.airframe.as_ref().or(a.airframe.as_ref()) else {
            return Err(usage(format!(
                "vehicle {:?} names no airframe: give --airframe",
                v.id
            )));
        };
        let af = load_airframe(path)?;
        if let Some(s) = af.swarm.as_ref().filter(|s| s.vehicle_id != v.id) {
            eprintln!(
                "halo sim-survey: warning: {} has swarm.vehicle-id {:?}, the scenario's vehicle is {:?}",
                path.display(),
                s.vehicle_id,
                v.id
            );
        }
        airframes.push(af);
    }
    let fps = a
        .fps
        .or_else(|| {
            airframes
                .first()
                .and_then(|af| af.file_cameras().next())
                .map(|c| c.fps)
        })
        .unwrap_or(5.0);
    if !(fps.is_finite() && fps > 0.0) {
        return Err(usage(format!("--fps must be positive, got {fps}")));
    }
    let (w, h, rgb) = decode_rgb(&sc.aerial.image).map_err(data)?;
    let origin = (sc.aerial.origin_lat_deg, sc.aerial.origin_lon_deg);
    let mut aerial = Aerial::new(w, h, rgb, sc.aerial.gsd_m, origin)
        .map_err(|e| data(format!("{}: {e}", sc.aerial.image.display())))?;
    for r in &sc.low_texture {
        aerial.paint(r);
    }
    let mut targets = Vec::with_capacity(sc.target.len());
    for spec in &sc.target {
        let (pw, ph, rgb) = decode_rgb(&spec.image).map_err(data)?;
        let patch = Patch::cut(pw, ph, &rgb, spec.crop)
            .map_err(|e| data(format!("{}: {e}", spec.image.display())))?;
        targets.push(Target {
            spec: spec.clone(),
            patch,
        });
    }
    let photo = panorama(&a, &airframes).map_err(data)?;
    std::fs::create_dir_all(&a.out_dir)
        .map_err(|e| data(format!("{}: {e}", a.out_dir.display())))?;
    let total = u64::from(a.frames) * sc.vehicle.len() as u64;
    let progress = crate::progress::bar("sim-survey", Some(total), "frame sets");
    let world = World {
        aerial: &aerial,
        targets: &targets,
        scenario: &sc,
    };
    let mut truths = Vec::with_capacity(sc.vehicle.len());
    for (k, (v, af)) in sc.vehicle.iter().zip(&airframes).enumerate() {
        let opts = RigOptions {
            fps,
            noise_sigma: a.noise,
            // Each vehicle its own sensor noise.
            seed: a.seed ^ ((k as u64) << 40),
        };
        let sim = SwarmVehicle::new(&af.cameras, &af.survey_cameras, &photo.source(), opts)
            .map_err(|e| (exit::CONFIG, format!("{}: {e}", af.file.display())))?;
        let out = a.out_dir.join(format!("{}.mcap", v.id));
        let t =
            write_vehicle(&a, &world, v, af, &sim, &out, fps, &|| progress.inc(1)).map_err(data)?;
        truths.push(t);
    }
    progress.finish_and_clear();
    let truth = document(&world, fps, a.frames, truths);
    let path = a.out_dir.join("truth.json");
    let text = serde_json::to_string_pretty(&truth).map_err(|e| data(e.to_string()))?;
    std::fs::write(&path, text).map_err(|e| data(format!("{}: {e}", path.display())))?;
    println!(
        "{}: {} vehicles x {} frame sets at {fps} fps, truth.json",
        a.out_dir.display(),
        sc.vehicle.len(),
        a.frames
    );
    Ok(())
}

/// The ring's background: the given 360° photo, else sky over plain ground.
fn panorama(a: &SimSurveyArgs, airframes: &[halo_config::Airframe]) -> Result<Photo, String> {
    let Some(path) = &a.panorama else {
        let ground = [96, 104, 88, 255];
        let sky = [a.sky[0], a.sky[1], a.sky[2], 255];
        let rgba: Vec<u8> = [sky, sky, ground, ground].concat();
        let projection = SourceProjection::Equirectangular {
            top_deg: 90.0,
            bottom_deg: -90.0,
        };
        return Ok(Photo::from_rgba(2, 2, &rgba, projection, a.sky));
    };
    let pano = airframes.first().map(|af| af.panorama);
    let projection = match a.projection {
        Projection::Equirect => SourceProjection::Equirectangular {
            top_deg: a.top_deg.unwrap_or(90.0),
            bottom_deg: a.bottom_deg.unwrap_or(-90.0),
        },
        Projection::Cylindrical => SourceProjection::Cylindrical {
            top_deg: a.top_deg.or(pano.map(|p| p.top_deg)).unwrap_or(15.0),
            bottom_deg: a.bottom_deg.or(pano.map(|p| p.bottom_deg)).unwrap_or(-20.0),
        },
    };
    let (w, h, rgba) = decode_rgba(path)?;
    Ok(Photo::from_rgba(w, h, &rgba, projection, a.sky))
}

/// Every file camera of the airframe (ring then survey, with their roles:
/// the ground station needs the survey camera's geometry) at `fps`.
fn recording_info(af: &halo_config::Airframe, fps: f64) -> RecordingInfo {
    let mut info = RecordingInfo::from_airframe(af);
    for c in &mut info.cameras {
        c.fps = fps;
    }
    info
}

#[allow(clippy::too_many_arguments)]
fn write_vehicle(
    a: &SimSurveyArgs,
    world: &World<'_>,
    v: &VehicleSpec,
    af: &halo_config::Airframe,
    sim: &SwarmVehicle,
    out: &Path,
    fps: f64,
    tick: &dyn Fn(),
) -> Result<VehicleTruth, String> {
    let opts = WriterOptions {
        max_file_bytes: None,
        jpeg_quality: a.jpeg_quality,
    };
    // Beside the target, renamed at the end: never a half recording under the real name.
    let tmp = out.with_extension("mcap.tmp");
    let info = recording_info(af, fps);
    let mut w = RecordingWriter::create(&tmp, info, opts).map_err(|e| e.to_string())?;
    let cams: Vec<&halo_config::Camera> = af.file_cameras().collect();
    let mut frames = vec![Vec::new(); cams.len()];
    let frame_ll = world.aerial.frame();
    let amsl0 = world.scenario.aerial.ground_amsl_m;
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned());
    let mut truth = VehicleTruth::new(v, name.unwrap_or_default());
    for n in 0..a.frames {
        tick();
        let t_s = f64::from(n) / fps;
        let (pose, vel) = v.pose_at(t_s);
        let gt = sim
            .render(n, &pose, world.aerial, world.targets, &mut frames)
            .map_err(|e| e.to_string())?;
        let ts = sim.timestamp_ns(n);
        write_frame_set(&mut w, n, ts, &frames, cams.iter().copied(), &gt)?;
        let rep = v.reported(&pose, n);
        let (lat, lon) = frame_ll.to_lat_lon([rep.north_m, rep.east_m]);
        let state = serde_json::json!({
            "t_s": ts as f64 * 1e-9, "roll_deg": rep.roll_deg, "pitch_deg": rep.pitch_deg,
            "yaw_deg": rep.yaw_deg, "alt_m": rep.alt_m, "vx": vel[0], "vy": vel[1], "vz": vel[2],
            "lat_deg": lat, "lon_deg": lon, "amsl_m": amsl0 + rep.alt_m, "armed": true,
        });
        w.write_json(JsonTopic::VehicleState, n, ts, state.to_string().as_bytes())
            .map_err(|e| e.to_string())?;
        truth.push(n, t_s, &pose, world, sim);
    }
    w.finish().map_err(|e| e.to_string())?;
    std::fs::rename(&tmp, out).map_err(|e| format!("{}: {e}", out.display()))?;
    Ok(truth)
}
