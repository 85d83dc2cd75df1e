//! Test helper: the other process of the frame-transport tests.
//!
//!   halo-frames-peer pub ROOT PREFIX SERVICE_PREFIX CAMERA INTERVAL_MS
//!   halo-frames-peer sub ROOT PREFIX SERVICE_PREFIX CAMERA
//!
//! Prints `ready` once its port exists; `sub` then prints `got SEQ OK|BAD`
//! per frame (OK when the pixels hold the publisher's pattern). Both run
//! until killed.

use halo_hal::camera::PixelFormat;
use halo_hal::frames::{FrameBus, FrameHeader, FramesConfig};
use std::io::Write;
use std::time::Duration;

const W: u32 = 320;
const H: u32 = 240;

/// Byte `i` of frame `seq`: lets the receiver check every byte arrived.
fn pattern_byte(seq: u64, i: usize) -> u8 {
    ((seq as usize + i) % 251) as u8
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize| {
        args.get(i)
            .cloned()
            .ok_or_else(|| format!("missing argument {i}"))
    };
    let cfg = FramesConfig {
        root_path: Some(arg(2)?.into()),
        prefix: Some(arg(3)?),
        service_prefix: arg(4)?,
        ..FramesConfig::default()
    };
    let camera: u32 = arg(5)?.parse().map_err(|e| format!("camera: {e}"))?;
    let bus = FrameBus::new(&cfg).map_err(|e| e.to_string())?;
    let mut out = std::io::stdout();
    let len = (W * H) as usize;
    match arg(1)?.as_str() {
        "pub" => {
            let ms: u64 = arg(6)?.parse().map_err(|e| format!("interval: {e}"))?;
            let mut p = bus.publisher(camera, len).map_err(|e| e.to_string())?;
            let _ = writeln!(out, "ready");
            let _ = out.flush();
            for seq in 0u64.. {
                let mut loan = p.loan(len).map_err(|e| e.to_string())?;
                for (i, b) in loan.pixels_mut().iter_mut().enumerate() {
                    *b = pattern_byte(seq, i);
                }
                *loan.header_mut() = FrameHeader {
                    camera_id: camera,
                    pixel_format: FrameHeader::code(PixelFormat::Grey),
                    sequence: seq,
                    timestamp_ns: halo_hal::clock::monotonic_ns(),
                    width: W,
                    height: H,
                    stride: W,
                    len: len as u32,
                };
                loan.send().map_err(|e| e.to_string())?;
                std::thread::sleep(Duration::from_millis(ms));
            }
        }
        "sub" => {
            let mut s = bus.subscriber(camera).map_err(|e| e.to_string())?;
            let _ = writeln!(out, "ready");
            let _ = out.flush();
            loop {
                match s.receive().map_err(|e| e.to_string())? {
                    Some(f) => {
                        let seq = f.header().sequence;
                        let ok = f.pixels().len() == len
                            && f.pixels()
                                .iter()
                                .enumerate()
                                .all(|(i, &b)| b == pattern_byte(seq, i));
                        let _ = writeln!(out, "got {seq} {}", if ok { "OK" } else { "BAD" });
                        let _ = out.flush();
                    }
                    None => std::thread::sleep(Duration::from_millis(1)),
                }
            }
        }
        other => return Err(format!("unknown mode {other}")),
    }
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("halo-frames-peer: {e}");
        std::process::exit(1);
    }
}
