//! `cargo bench -p halo --bench stitch`: stitch time for 5 × 640×480 RGB24 →
//! 2048×512, single- and multi-threaded (and single-threaded with the scalar
//! kernels, and from YUYV and NV12 frames), beside a memcpy of the same
//! bytes, a nearest-neighbour gather over the same maps, and OpenCV
//! (`cv2.remap` + weighted blend on the same maps, run by `stitch_opencv.py`
//! with the Python from `HALO_PYTHON`, else `.venv/bin/python`, else
//! `python3`). Short on purpose: minimum (and median) of a few dozen frames.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use halo::stitch::render::{render_camera, SourceImage, SourceProjection};
use halo::stitch::{InputFormat, InputImage, StitchOptions, Stitcher};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Frames per measurement under `cargo bench`; `cargo test --benches` runs
/// the same code once as a smoke test.
fn frame_count() -> usize {
    if std::env::args().any(|a| a == "--bench") {
        40
    } else {
        2
    }
}

/// CPU time of the calling thread: on a shared, loaded machine this is the
/// single-threaded figure that other processes disturb least.
fn thread_cpu_ms() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: plain syscall writing into a valid timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 / 1e6
}

#[derive(Clone, Copy, PartialEq)]
enum Clock {
    /// Thread CPU time (single-threaded work).
    Cpu,
    /// Wall time (multi-threaded work).
    Wall,
}

/// Minimum over the frames (the median is printed too).
fn time_ms(label: &str, clock: Clock, mut f: impl FnMut()) -> f64 {
    f();
    let n = frame_count();
    let mut t: Vec<f64> = (0..n)
        .map(|_| {
            let (s, c) = (Instant::now(), thread_cpu_ms());
            f();
            match clock {
                Clock::Cpu => thread_cpu_ms() - c,
                Clock::Wall => s.elapsed().as_secs_f64() * 1e3,
            }
        })
        .collect();
    t.sort_by(f64::total_cmp);
    let kind = if clock == Clock::Cpu { "cpu" } else { "wall" };
    println!(
        "  {label:<34} {:8.3} ms {kind} (median {:.3} ms)",
        t[0],
        t[n / 2]
    );
    t[0]
}

fn sphere(w: u32, h: u32) -> Vec<u8> {
    let mut img = vec![0u8; (w * h * 3) as usize];
    for (i, px) in img.chunks_exact_mut(3).enumerate() {
        let (x, y) = ((i as u32 % w) as f64, (i as u32 / w) as f64);
        px[0] = (128.0 + 100.0 * (x * 0.05).sin() * (y * 0.03).cos()) as u8;
        px[1] = (128.0 + 90.0 * (x * 0.013 + y * 0.07).sin()) as u8;
        px[2] = ((x * 7.0 + y * 3.0) % 256.0) as u8;
    }
    img
}

/// BT.601 limited-range YUYV or NV12 of an RGB24 frame (chroma of the
/// pixel pair's / 2×2 block's first pixel; the figures only need the layout).
fn to_yuv(fmt: InputFormat, rgb: &[u8], w: usize, h: usize) -> Vec<u8> {
    let px = |x: usize, y: usize| {
        let p = &rgb[(y * w + x) * 3..];
        let (r, g, b) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        [
            16.0 + 0.257 * r + 0.504 * g + 0.098 * b,
            128.0 - 0.148 * r - 0.291 * g + 0.439 * b,
            128.0 + 0.439 * r - 0.368 * g - 0.071 * b,
        ]
        .map(|v| v.round().clamp(0.0, 255.0) as u8)
    };
    let mut out = Vec::with_capacity(w * h * 2);
    for y in 0..h {
        for x in (0..w).step_by(2) {
            let ([y0, u, v], [y1, ..]) = (px(x, y), px(x + 1, y));
            match fmt {
                InputFormat::Yuyv => out.extend([y0, u, y1, v]),
                _ => out.extend([y0, y1]),
            }
        }
    }
    if fmt == InputFormat::Nv12 {
        for y in (0..h).step_by(2) {
            for x in (0..w).step_by(2) {
                let [_, u, v] = px(x, y);
                out.extend([u, v]);
            }
        }
    }
    out
}

fn python() -> PathBuf {
    if let Ok(p) = std::env::var("HALO_PYTHON") {
        return p.into();
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    if venv.exists() {
        venv
    } else {
        "python3".into()
    }
}

fn write_f32(path: &Path, v: &[f32]) {
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(path, bytes).unwrap();
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let af = halo_config::load(&root.join("config/airframes/sim-5cam.toml")).unwrap();
    let threads = std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .max(2);
    let (sw, sh) = (2048u32, 1024u32);
    let photo = sphere(sw, sh);
    let src = SourceImage {
        width: sw,
        height: sh,
        data: &photo,
        projection: SourceProjection::Equirectangular {
            top_deg: 90.0,
            bottom_deg: -90.0,
        },
    };

    let t = Instant::now();
    let mut single = Stitcher::new(&af.cameras, &af.panorama, 1).unwrap();
    let lut_ms = t.elapsed().as_secs_f64() * 1e3;
    let mut multi = Stitcher::new(&af.cameras, &af.panorama, threads).unwrap();
    let plain_opts = StitchOptions {
        threads: 1,
        gain_compensation: false,
        ..StitchOptions::default()
    };
    let mut plain =
        Stitcher::from_models(single.models().to_vec(), *single.mapping(), plain_opts).unwrap();
    let scalar_opts = StitchOptions {
        threads: 1,
        simd: false,
        ..StitchOptions::default()
    };
    let mut scalar =
        Stitcher::from_models(single.models().to_vec(), *single.mapping(), scalar_opts).unwrap();
    let frames: Vec<Vec<u8>> = single
        .models()
        .iter()
        .map(|m| {
            let mut f = vec![0u8; (m.width() * m.height() * 3) as usize];
            render_camera(m, &src, &mut f).unwrap();
            f
        })
        .collect();
    let inputs: Vec<_> = frames
        .iter()
        .map(|f| Some(InputImage::packed(InputFormat::Rgb24, 640, 480, f)))
        .collect();
    let (w, h) = (af.panorama.width as usize, af.panorama.height as usize);
    let (mut rgb, mut mask) = (vec![0u8; w * h * 3], vec![0u8; w * h]);

    println!(
        "stitch bench: 5 x 640x480 RGB24 -> {w}x{h} (+mask), min of {} frames",
        frame_count()
    );
    println!("  LUT build (once)                   {lut_ms:8.1} ms");
    println!("  kernels                            {}", single.kernels());
    let st1 = time_ms("halo stitch, 1 thread", Clock::Cpu, || {
        single.stitch(&inputs, &mut rgb, &mut mask).unwrap();
    });
    let st1_plain = time_ms("halo stitch, 1 thread, gains off", Clock::Cpu, || {
        plain.stitch(&inputs, &mut rgb, &mut mask).unwrap();
    });
    time_ms("halo stitch, 1 thread, scalar", Clock::Cpu, || {
        scalar.stitch(&inputs, &mut rgb, &mut mask).unwrap();
    });
    // Camera formats other than RGB24 run the scalar kernels.
    for fmt in [InputFormat::Yuyv, InputFormat::Nv12] {
        let raw: Vec<Vec<u8>> = frames.iter().map(|f| to_yuv(fmt, f, 640, 480)).collect();
        let yuv: Vec<_> = raw
            .iter()
            .map(|f| Some(InputImage::packed(fmt, 640, 480, f)))
            .collect();
        time_ms(
            &format!("halo stitch, 1 thread, {fmt:?}"),
            Clock::Cpu,
            || {
                single.stitch(&yuv, &mut rgb, &mut mask).unwrap();
            },
        );
    }
    let stn = time_ms(
        &format!("halo stitch, {threads} threads"),
        Clock::Wall,
        || {
            multi.stitch(&inputs, &mut rgb, &mut mask).unwrap();
        },
    );
    let in_bytes: usize = frames.iter().map(Vec::len).sum();
    let src_all: Vec<u8> = frames.concat();
    let mut dst_all = vec![0u8; in_bytes];
    let memcpy_in = time_ms(
        &format!("memcpy input bytes ({:.1} MB)", in_bytes as f64 / 1e6),
        Clock::Cpu,
        || {
            dst_all.copy_from_slice(std::hint::black_box(&src_all));
        },
    );
    let out_src = vec![7u8; w * h * 4];
    let mut out_dst = vec![0u8; w * h * 4];
    let memcpy_out = time_ms(
        &format!("memcpy output bytes ({:.1} MB)", (w * h * 4) as f64 / 1e6),
        Clock::Cpu,
        || {
            out_dst.copy_from_slice(std::hint::black_box(&out_src));
        },
    );
    let floor = gather_floor(&single, &frames, &mut rgb);
    plain.stitch(&inputs, &mut rgb, &mut mask).unwrap();

    println!(
        "  halo 1 thread / memcpy(input) = {:.1}x; {threads} threads / memcpy = {:.1}x",
        st1 / memcpy_in,
        stn / memcpy_in
    );
    println!(
        "  nearest-neighbour gather / memcpy(input) = {:.1}x (a plain per-pixel gather, no arithmetic)",
        floor / memcpy_in
    );
    let _ = (st1_plain, memcpy_out);
    opencv(&single, &frames, &rgb, threads, [st1, stn]);
}

/// The cheapest remap over the same maps: per panorama pixel one 3-byte
/// copy from the nearest source pixel of its heaviest camera (no
/// interpolation, no blend, offsets precomputed). Its time bounds from below
/// what any remap of these maps costs on this machine.
fn gather_floor(st: &Stitcher, frames: &[Vec<u8>], out: &mut [u8]) -> f64 {
    let tables = st.remap_tables();
    let src: Vec<u8> = frames.concat();
    let mut base = 0usize;
    let mut best = vec![(0.0f32, u32::MAX); out.len() / 3];
    for (t, (m, f)) in tables.iter().zip(st.models().iter().zip(frames)) {
        let w = m.width() as usize;
        for (px, b) in best.iter_mut().enumerate() {
            if t.weight[px] > b.0 {
                let (x, y) = (t.map_x[px].round() as usize, t.map_y[px].round() as usize);
                let x = x.min(w - 1);
                let y = y.min(m.height() as usize - 1);
                *b = (t.weight[px], (base + (y * w + x) * 3) as u32);
            }
        }
        base += f.len();
    }
    let idx: Vec<u32> = best.iter().map(|b| b.1).collect();
    time_ms("nearest-neighbour gather (floor)", Clock::Cpu, || {
        let src = std::hint::black_box(&src);
        for (o, &i) in out.chunks_exact_mut(3).zip(&idx) {
            if let Some(p) = src.get(i as usize..i as usize + 3) {
                o.copy_from_slice(p);
            }
        }
    })
}

/// Exports maps and frames, runs the OpenCV script, prints its figures and
/// how closely its output matches halo's.
fn opencv(st: &Stitcher, frames: &[Vec<u8>], halo_rgb: &[u8], threads: usize, halo_ms: [f64; 2]) {
    let dir = std::env::temp_dir().join(format!("halo-stitch-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tables = st.remap_tables();
    let mut cams = Vec::new();
    for (i, (t, f)) in tables.iter().zip(frames).enumerate() {
        std::fs::write(dir.join(format!("cam{i}.rgb")), f).unwrap();
        write_f32(&dir.join(format!("map{i}_x.f32")), &t.map_x);
        write_f32(&dir.join(format!("map{i}_y.f32")), &t.map_y);
        write_f32(&dir.join(format!("map{i}_w.f32")), &t.weight);
        let m = &st.models()[i];
        cams.push(format!(
            "{{\"width\":{},\"height\":{}}}",
            m.width(),
            m.height()
        ));
    }
    let (w, h) = (st.mapping().width(), st.mapping().height());
    let meta = format!(
        "{{\"width\":{w},\"height\":{h},\"frames\":{},\"threads\":{threads},\"cameras\":[{}]}}",
        frame_count(),
        cams.join(",")
    );
    std::fs::write(dir.join("meta.json"), meta).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/stitch_opencv.py");
    let py = python();
    match std::process::Command::new(&py)
        .arg(&script)
        .arg(&dir)
        .output()
    {
        Ok(o) if o.status.success() => {
            let line = String::from_utf8_lossy(&o.stdout);
            let v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
            let (s, m) = (
                v["opencv_single_ms"].as_f64().unwrap(),
                v["opencv_multi_ms"].as_f64().unwrap(),
            );
            let (sm, mm) = (
                v["opencv_single_median_ms"].as_f64().unwrap(),
                v["opencv_multi_median_ms"].as_f64().unwrap(),
            );
            println!("  OpenCV {} remap+blend, 1 thread  {s:8.3} ms  (median {sm:.3} ms; halo {:.2}x faster)", v["opencv_version"], s / halo_ms[0]);
            println!("  OpenCV remap+blend, {threads} threads         {m:8.3} ms  (median {mm:.3} ms; halo {:.2}x faster)", m / halo_ms[1]);
            let cv = std::fs::read(dir.join("opencv.rgb")).unwrap();
            let mad = cv
                .iter()
                .zip(halo_rgb)
                .map(|(a, b)| f64::from(a.abs_diff(*b)))
                .sum::<f64>()
                / cv.len() as f64;
            println!(
                "  OpenCV vs halo output: mean |diff| {mad:.3} (same maps, different rounding)"
            );
        }
        Ok(o) => println!(
            "  OpenCV: skipped, {} failed: {}",
            py.display(),
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => println!("  OpenCV: skipped, cannot run {}: {e}", py.display()),
    }
    let _ = std::fs::remove_dir_all(&dir);
}
