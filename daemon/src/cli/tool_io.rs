//! Input/output shared by the offline tool commands (`detect`, `import`,
//! `stitch`, `calibrate`): airframe loading with the CONTRACT's exit 78, one
//! frame set of a recording decoded to RGB24, PNG output.

use crate::exit;
use halo_config::{Airframe, PixelFormat};
use halo_hal::camera::mjpeg::{decode_into, DecodeError};
use halo_hal::recording::{FrameSet, FrameSetReader, ReadError, ReadMode};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Exit code for an output file that cannot be written (sysexits EX_CANTCREAT).
pub const CANT_CREATE: u8 = 73;

/// Loads an airframe; on failure prints every error and returns exit 78.
pub fn load_airframe(path: &Path) -> Result<Airframe, u8> {
    halo_config::load(path).map_err(|errors| {
        for e in &errors.0 {
            eprintln!("{e}");
        }
        exit::CONFIG
    })
}

/// One frame set, decoded: `frames[i]` is airframe camera i as packed RGB24,
/// `None` when the recording has no frame of that camera in this set.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodedSet {
    pub index: u32,
    pub timestamp_ns: u64,
    pub frames: Vec<Option<Vec<u8>>>,
}

/// Why frame set N could not be taken from a recording.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FrameSetError {
    /// The file is missing, unreadable or damaged (the message names the byte offset).
    #[error("{0}")]
    Read(#[from] ReadError),
    #[error("{path}: no frame set {want} (it has {count} frame sets{})",
        .last.map(|l| format!(", the last numbered {l}")).unwrap_or_default())]
    NoSuchSet {
        path: PathBuf,
        want: u32,
        count: u32,
        last: Option<u32>,
    },
    #[error("{path}: frame set {set}, camera {camera} ({name}): {source}")]
    Decode {
        path: PathBuf,
        set: u32,
        camera: usize,
        name: String,
        #[source]
        source: DecodeError,
    },
}

impl FrameSetError {
    /// CONTRACT exit code: a bad `--frame` is usage (64), everything else bad data (65).
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::NoSuchSet { .. } => exit::USAGE,
            Self::Read(_) | Self::Decode { .. } => exit::DATA,
        }
    }

    /// Byte offset of the damage in the recording, where the file is damaged.
    pub fn offset(&self) -> Option<u64> {
        match self {
            Self::Read(e) if e.is_damage() => e.offset(),
            _ => None,
        }
    }
}

/// Decodes every airframe camera's JPEG of `s` at the size the airframe gives it.
fn decode_set(af: &Airframe, path: &Path, s: &FrameSet) -> Result<DecodedSet, FrameSetError> {
    let mut frames = Vec::with_capacity(af.cameras.len());
    let mut timestamp_ns = 0;
    for (i, cam) in af.cameras.iter().enumerate() {
        let Some(slot) = s.frames.get(i).filter(|f| f.present) else {
            frames.push(None);
            continue;
        };
        timestamp_ns = timestamp_ns.max(slot.timestamp_ns);
        let mut rgb = vec![0u8; cam.width as usize * cam.height as usize * 3];
        decode_into(
            &slot.jpeg,
            PixelFormat::Rgb24,
            cam.width,
            cam.height,
            &mut rgb,
        )
        .map_err(|source| FrameSetError::Decode {
            path: path.to_path_buf(),
            set: s.index,
            camera: i,
            name: cam.name.clone(),
            source,
        })?;
        frames.push(Some(rgb));
    }
    Ok(DecodedSet {
        index: s.index,
        timestamp_ns,
        frames,
    })
}

/// Reads frame set `want` (the recording's frame-set number), decoded. The
/// whole file's structure is checked first, so damage anywhere is reported,
/// not only damage before set `want`.
pub fn read_frame_set(af: &Airframe, path: &Path, want: u32) -> Result<DecodedSet, FrameSetError> {
    let mut sets = FrameSetReader::open(path, ReadMode::Strict)?;
    let (mut count, mut last) = (0u32, None);
    while let Some(s) = sets.next_set()? {
        count += 1;
        last = Some(s.index);
        if s.index == want {
            return decode_set(af, path, s);
        }
    }
    Err(FrameSetError::NoSuchSet {
        path: path.to_path_buf(),
        want,
        count,
        last,
    })
}

/// The first `limit` frame sets in file order, decoded (at least one, else
/// [`FrameSetError::NoSuchSet`] for set 0).
pub fn read_first_sets(
    af: &Airframe,
    path: &Path,
    limit: usize,
) -> Result<Vec<DecodedSet>, FrameSetError> {
    let mut sets = FrameSetReader::open(path, ReadMode::Strict)?;
    let mut out = Vec::new();
    while out.len() < limit {
        let Some(s) = sets.next_set()? else { break };
        out.push(decode_set(af, path, s)?);
    }
    if out.is_empty() {
        return Err(FrameSetError::NoSuchSet {
            path: path.to_path_buf(),
            want: 0,
            count: 0,
            last: None,
        });
    }
    Ok(out)
}

/// Prints a [`FrameSetError`] for `command` and returns its exit code.
pub fn report_frame_set_error(command: &str, e: &FrameSetError) -> u8 {
    match e.offset() {
        Some(at) => eprintln!("halo {command}: damaged recording (byte offset {at}): {e}"),
        None => eprintln!("halo {command}: {e}"),
    }
    e.exit_code()
}

/// Writing a PNG or text output file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: png: {source}")]
    Png {
        path: PathBuf,
        #[source]
        source: png::EncodingError,
    },
}

/// Writes 8-bit RGB (`channels` = 3) or grey (`channels` = 1) pixels as a PNG.
pub fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    channels: u8,
    data: &[u8],
) -> Result<(), OutputError> {
    let io = |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    };
    let png = |source| OutputError::Png {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut enc = png::Encoder::new(BufWriter::new(file), width, height);
    enc.set_color(if channels == 1 {
        png::ColorType::Grayscale
    } else {
        png::ColorType::Rgb
    });
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(png)?;
    w.write_image_data(data).map_err(png)?;
    w.finish().map_err(png)
}

/// Writes `text` to `path` through a temporary file in the same folder, so a
/// reader (or the input itself, when `path` is the input) never sees half a file.
pub fn write_text_atomic(path: &Path, text: &str) -> Result<(), OutputError> {
    let io = |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "airframe.toml".into());
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    let mut f = std::fs::File::create(&tmp).map_err(io)?;
    f.write_all(text.as_bytes()).map_err(io)?;
    f.sync_all().map_err(io)?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(io)
}
