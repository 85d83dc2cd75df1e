//! `halo sim-rig`: render the airframe's camera ring from a 360° photo, with
//! optional obstacles, into a recording with ground truth.

use crate::exit;
use crate::sim::{parse_obstacles, Obstacle, Patch, Photo, Rig, RigOptions};
use crate::stitch::render::SourceProjection;
use clap::{Args, ValueEnum};
use halo_hal::camera::PixelFormat;
use halo_hal::recording::{JsonTopic, RecordingInfo, RecordingWriter, WriterOptions};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Projection {
    /// Rows linear in elevation (Stellarium "spherical" landscapes, most 360° photos).
    Equirect,
    /// CONTRACT's panorama: rows linear in tan(elevation).
    Cylindrical,
}

#[derive(Debug, Args)]
pub struct SimRigArgs {
    /// Airframe file whose cameras are simulated.
    #[arg(long)]
    pub airframe: PathBuf,
    /// 360° photo (PNG or JPEG); column 0 is forward, columns run clockwise.
    #[arg(long)]
    pub panorama: PathBuf,
    /// How the photo's rows map to elevation.
    #[arg(long, value_enum, default_value = "equirect")]
    pub projection: Projection,
    /// Elevation of the photo's top edge [default: 90 equirect, the airframe's panorama top-deg cylindrical].
    #[arg(long, allow_hyphen_values = true)]
    pub top_deg: Option<f64>,
    /// Elevation of the photo's bottom edge [default: -90 equirect, the airframe's bottom-deg cylindrical].
    #[arg(long, allow_hyphen_values = true)]
    pub bottom_deg: Option<f64>,
    /// Obstacles TOML (see `daemon/src/sim/obstacles.rs` and tests/fixtures/recordings/README.md).
    #[arg(long)]
    pub obstacles: Option<PathBuf>,
    /// Frame sets to render.
    #[arg(long)]
    pub frames: u32,
    /// Output recording (MCAP).
    #[arg(long)]
    pub out: PathBuf,
    /// Frame rate [default: the first camera's fps].
    #[arg(long)]
    pub fps: Option<f64>,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sensor noise standard deviation, grey levels (0 = none).
    #[arg(long, default_value_t = 1.0)]
    pub noise: f64,
    /// JPEG quality of the recorded frames.
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(u8).range(1..=100))]
    pub jpeg_quality: u8,
    /// Height of the cameras above the ground: written as the recording's
    /// `/vehicle_state` (level, still), which `halo replay` ranges with.
    #[arg(long)]
    pub altitude_m: Option<f64>,
    /// Record the vehicle as armed (an offboard replay then streams setpoints).
    #[arg(long, requires = "altitude_m")]
    pub armed: bool,
    /// Colour of the sky where the photo is transparent or ends, `R,G,B`.
    #[arg(long, default_value = "170,190,215", value_parser = parse_rgb)]
    pub sky: [u8; 3],
}

pub(super) fn parse_rgb(s: &str) -> Result<[u8; 3], String> {
    let v: Vec<u8> = s
        .split(',')
        .map(|p| p.trim().parse::<u8>().map_err(|e| format!("{p}: {e}")))
        .collect::<Result<_, _>>()?;
    <[u8; 3]>::try_from(v).map_err(|_| "expected R,G,B".to_string())
}

pub(super) fn decode_rgba(path: &Path) -> Result<(u32, u32, Vec<u8>), String> {
    let img = image::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let rgba = img.into_rgba8();
    Ok((rgba.width(), rgba.height(), rgba.into_raw()))
}

pub(super) fn decode_rgb(path: &Path) -> Result<(u32, u32, Vec<u8>), String> {
    let img = image::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let rgb = img.into_rgb8();
    Ok((rgb.width(), rgb.height(), rgb.into_raw()))
}

/// One rendered frame set: every camera's RGB24 image, then its truth.
pub(super) fn write_frame_set<'c>(
    w: &mut RecordingWriter,
    n: u32,
    ts: u64,
    frames: &[Vec<u8>],
    cams: impl IntoIterator<Item = &'c halo_config::Camera>,
    truth: &impl serde::Serialize,
) -> Result<(), String> {
    for (i, (img, c)) in frames.iter().zip(cams).enumerate() {
        w.write_raw(
            i,
            n,
            ts,
            PixelFormat::Rgb24,
            c.width,
            c.height,
            c.width * 3,
            img,
        )
        .map_err(|e| e.to_string())?;
    }
    let json = serde_json::to_vec(truth).map_err(|e| e.to_string())?;
    w.write_json(JsonTopic::GroundTruth, n, ts, &json)
        .map_err(|e| e.to_string())
}

pub fn main(a: SimRigArgs) -> u8 {
    match sim_rig(a) {
        Ok(()) => exit::OK,
        Err((code, msg)) => {
            eprintln!("halo sim-rig: {msg}");
            code
        }
    }
}

fn sim_rig(a: SimRigArgs) -> Result<(), (u8, String)> {
    let usage = |m: String| (exit::USAGE, m);
    let data = |m: String| (exit::DATA, m);
    if a.frames == 0 {
        return Err(usage("--frames must be at least 1".into()));
    }
    let af = halo_config::load(&a.airframe).map_err(|errs| {
        let lines: Vec<String> = errs.0.iter().map(ToString::to_string).collect();
        (exit::CONFIG, lines.join("\n"))
    })?;
    let fps = a
        .fps
        .or_else(|| af.cameras.first().map(|c| c.fps))
        .unwrap_or(30.0);
    if !(fps.is_finite() && fps > 0.0) {
        return Err(usage(format!("--fps must be positive, got {fps}")));
    }
    let projection = match a.projection {
        Projection::Equirect => SourceProjection::Equirectangular {
            top_deg: a.top_deg.unwrap_or(90.0),
            bottom_deg: a.bottom_deg.unwrap_or(-90.0),
        },
        Projection::Cylindrical => SourceProjection::Cylindrical {
            top_deg: a.top_deg.unwrap_or(af.panorama.top_deg),
            bottom_deg: a.bottom_deg.unwrap_or(af.panorama.bottom_deg),
        },
    };
    let (w, h, rgba) = decode_rgba(&a.panorama).map_err(data)?;
    let photo = Photo::from_rgba(w, h, &rgba, projection, a.sky);
    let mut obstacles = Vec::new();
    if let Some(path) = &a.obstacles {
        let text =
            std::fs::read_to_string(path).map_err(|e| data(format!("{}: {e}", path.display())))?;
        let specs = parse_obstacles(path, &text).map_err(|e| (exit::CONFIG, e.to_string()))?;
        for spec in specs {
            let (pw, ph, rgb) = decode_rgb(&spec.image).map_err(data)?;
            let patch = Patch::cut(pw, ph, &rgb, spec.crop)
                .map_err(|e| data(format!("{}: {e}", spec.image.display())))?;
            obstacles.push(Obstacle { spec, patch });
        }
    }
    let opts = RigOptions {
        fps,
        noise_sigma: a.noise,
        seed: a.seed,
    };
    let rig = Rig::new(&af.cameras, &photo.source(), obstacles, opts).map_err(|e| {
        // A bad projection range is the user's flags; the rest is the airframe.
        (exit::USAGE, e.to_string())
    })?;
    let mut info = RecordingInfo::from_airframe(&af);
    for c in &mut info.cameras {
        c.fps = fps;
    }
    write(&a, &af, &rig, info).map_err(data)?;
    println!(
        "{}: {} frame sets x {} cameras at {fps} fps",
        a.out.display(),
        a.frames,
        af.cameras.len()
    );
    Ok(())
}

fn write(
    a: &SimRigArgs,
    af: &halo_config::Airframe,
    rig: &Rig,
    info: RecordingInfo,
) -> Result<(), String> {
    let opts = WriterOptions {
        max_file_bytes: None,
        jpeg_quality: a.jpeg_quality,
    };
    // Write beside the target and rename at the end, so an interrupted run
    // never leaves a half recording under the real name.
    let tmp = a.out.with_extension("mcap.tmp");
    let mut w = RecordingWriter::create(&tmp, info, opts).map_err(|e| e.to_string())?;
    let mut frames = vec![Vec::new(); af.cameras.len()];
    let progress = crate::progress::bar("sim-rig", Some(u64::from(a.frames)), "frame sets");
    for n in 0..a.frames {
        progress.inc(1);
        let truth = rig.render(n, &mut frames).map_err(|e| e.to_string())?;
        let ts = rig.timestamp_ns(n);
        write_frame_set(&mut w, n, ts, &frames, &af.cameras, &truth)?;
        if let Some(alt) = a.altitude_m {
            let state = serde_json::json!({
                "t_s": ts as f64 * 1e-9, "roll_deg": 0.0, "pitch_deg": 0.0, "yaw_deg": 0.0,
                "alt_m": alt, "vx": 0.0, "vy": 0.0, "vz": 0.0, "armed": a.armed,
            });
            w.write_json(JsonTopic::VehicleState, n, ts, state.to_string().as_bytes())
                .map_err(|e| e.to_string())?;
        }
    }
    progress.finish_and_clear();
    w.finish().map_err(|e| e.to_string())?;
    std::fs::rename(&tmp, &a.out).map_err(|e| format!("{}: {e}", a.out.display()))
}
