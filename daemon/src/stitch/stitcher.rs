//! The per-frame stitcher: LUT built once, then every frame sampled straight
//! from the camera buffers into the caller's panorama and mask buffers.

use super::camera_model::{CameraModel, CameraModelError};
use super::export::RemapTable;
use super::format::InputImage;
use super::gain::GainSolver;
use super::kernel::{stitch_band, FrameCtx, PairAcc};
use super::lut::{self, Lut};
use super::mapping::{MappingError, PanoramaMapping};
use super::pool::Pool;
use super::simd::Isa;
use halo_config::{Camera, Panorama};
use std::sync::Mutex;

/// Broad classes of stitch failures, for callers that only branch on kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The airframe's cameras or panorama cannot be stitched.
    Config,
    /// A per-frame argument (buffer size, input count) is wrong.
    Input,
    /// The OS refused a resource (threads).
    Resource,
    /// A worker panicked; the frame's output is incomplete.
    Internal,
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StitchError {
    #[error("camera {index}: {source}")]
    Camera {
        index: usize,
        source: CameraModelError,
    },
    #[error("panorama: {0}")]
    Mapping(#[from] MappingError),
    #[error("{0} cameras given; the stitcher handles 1 to 32")]
    CameraCount(usize),
    #[error("camera {index} is {width}x{height}; the stitcher handles up to 65535x65535")]
    CameraTooLarge {
        index: usize,
        width: u32,
        height: u32,
    },
    #[error("{got} inputs given for {expected} cameras")]
    InputCount { expected: usize, got: usize },
    #[error("output buffer is {got} bytes, the panorama needs {expected}")]
    OutputSize { expected: usize, got: usize },
    #[error("mask buffer is {got} bytes, the panorama needs {expected}")]
    MaskSize { expected: usize, got: usize },
    #[error("cannot start stitch worker threads: {0}")]
    Threads(#[source] std::io::Error),
    #[error("a stitch worker panicked; this frame's panorama is incomplete")]
    WorkerPanicked,
}

impl StitchError {
    pub fn kind(&self) -> ErrorKind {
        match self {
            Self::Camera { .. }
            | Self::Mapping(_)
            | Self::CameraCount(_)
            | Self::CameraTooLarge { .. } => ErrorKind::Config,
            Self::InputCount { .. } | Self::OutputSize { .. } | Self::MaskSize { .. } => {
                ErrorKind::Input
            }
            Self::Threads(_) => ErrorKind::Resource,
            Self::WorkerPanicked => ErrorKind::Internal,
        }
    }
}

/// Tuning knobs; `Default` is what the daemon uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StitchOptions {
    /// Threads including the caller's (1 = single-threaded). Leave a core for the detector.
    pub threads: usize,
    /// Rows per work unit; small enough to balance, large enough to amortise.
    pub band_rows: usize,
    pub gain_compensation: bool,
    /// Weight of each frame's new gain estimate (exponential smoothing), (0, 1].
    pub gain_smoothing: f64,
    /// Use the CPU's SIMD kernels (SSE4.1, NEON) for RGB24 cameras; false
    /// forces the portable scalar kernels, which give the same bytes.
    pub simd: bool,
}

impl Default for StitchOptions {
    fn default() -> Self {
        Self {
            threads: 1,
            band_rows: 16,
            gain_compensation: true,
            gain_smoothing: 0.1,
            simd: true,
        }
    }
}

/// What one frame produced.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StitchStats {
    /// Panorama pixels covered by a live camera (mask = 255).
    pub valid_pixels: u64,
    /// Bit i set: camera i contributed this frame.
    pub live_cameras: u32,
    /// Bit i set: camera i's input was given but unusable (wrong size or
    /// buffer too small) and was treated as lost.
    pub rejected_inputs: u32,
}

/// Raw output pointer handed to the workers; bands write disjoint rows.
#[derive(Clone, Copy)]
struct OutPtr(*mut u8);
// SAFETY: each band derives a slice over its own rows only (see `stitch`).
unsafe impl Sync for OutPtr {}
unsafe impl Send for OutPtr {}

#[derive(Debug)]
pub struct Stitcher {
    models: Vec<CameraModel>,
    mapping: PanoramaMapping,
    opts: StitchOptions,
    lut: Lut,
    pool: Pool,
    live: Vec<bool>,
    gains_q: Vec<u32>,
    solver: GainSolver,
    band_acc: Vec<Mutex<Vec<PairAcc>>>,
    totals: Vec<PairAcc>,
    isa: Isa,
}

impl Stitcher {
    /// Stitcher for an airframe's cameras and panorama, using `threads` threads.
    pub fn new(cams: &[Camera], pano: &Panorama, threads: usize) -> Result<Self, StitchError> {
        let opts = StitchOptions {
            threads,
            ..StitchOptions::default()
        };
        let models = cams
            .iter()
            .enumerate()
            .map(|(index, c)| {
                CameraModel::new(c).map_err(|source| StitchError::Camera { index, source })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Self::from_models(models, PanoramaMapping::new(pano)?, opts)
    }

    /// Stitcher from already-built camera models (tests, calibration).
    pub fn from_models(
        models: Vec<CameraModel>,
        mapping: PanoramaMapping,
        opts: StitchOptions,
    ) -> Result<Self, StitchError> {
        if models.is_empty() || models.len() > 32 {
            return Err(StitchError::CameraCount(models.len()));
        }
        // Taps store source coordinates as u16.
        if let Some((index, m)) = models
            .iter()
            .enumerate()
            .find(|(_, m)| m.width() > 65535 || m.height() > 65535)
        {
            return Err(StitchError::CameraTooLarge {
                index,
                width: m.width(),
                height: m.height(),
            });
        }
        let opts = StitchOptions {
            threads: opts.threads.max(1),
            band_rows: opts.band_rows.max(1),
            gain_smoothing: opts.gain_smoothing.clamp(1e-3, 1.0),
            ..opts
        };
        let lut = lut::build(&models, &mapping);
        let pool = Pool::new(opts.threads - 1).map_err(StitchError::Threads)?;
        let bands = lut.height.div_ceil(opts.band_rows);
        let npairs = lut.pairs.len();
        let n = models.len();
        Ok(Self {
            band_acc: (0..bands)
                .map(|_| Mutex::new(vec![PairAcc::default(); npairs]))
                .collect(),
            totals: vec![PairAcc::default(); npairs],
            isa: if opts.simd {
                Isa::detect()
            } else {
                Isa::SCALAR
            },
            live: vec![false; n],
            gains_q: vec![256; n],
            solver: GainSolver::new(n),
            models,
            mapping,
            opts,
            lut,
            pool,
        })
    }

    pub fn mapping(&self) -> &PanoramaMapping {
        &self.mapping
    }

    pub fn models(&self) -> &[CameraModel] {
        &self.models
    }

    pub fn threads(&self) -> usize {
        self.pool.threads()
    }

    /// The kernels in use: "sse4.1", "neon" or "scalar".
    pub fn kernels(&self) -> &'static str {
        self.isa.name()
    }

    /// Current smoothed gain per camera (1.0 = unchanged).
    pub fn gains(&self) -> &[f64] {
        &self.solver.gains
    }

    /// Bytes of the RGB24 panorama buffer (W·H·3); the mask takes W·H.
    pub fn output_len(&self) -> usize {
        self.lut.width * self.lut.height * 3
    }

    /// Stitches one frame set. `inputs[i]` is camera i's frame, `None` when the
    /// camera is lost: its exclusive region goes invalid (mask 0, black) at
    /// once and overlaps fall back to the other camera at full weight.
    /// `out_rgb` is W·H·3 bytes, `out_mask` W·H bytes (255 valid, 0 invalid).
    pub fn stitch(
        &mut self,
        inputs: &[Option<InputImage<'_>>],
        out_rgb: &mut [u8],
        out_mask: &mut [u8],
    ) -> Result<StitchStats, StitchError> {
        let n = self.models.len();
        if inputs.len() != n {
            return Err(StitchError::InputCount {
                expected: n,
                got: inputs.len(),
            });
        }
        let (w, h) = (self.lut.width, self.lut.height);
        if out_rgb.len() != w * h * 3 {
            return Err(StitchError::OutputSize {
                expected: w * h * 3,
                got: out_rgb.len(),
            });
        }
        if out_mask.len() != w * h {
            return Err(StitchError::MaskSize {
                expected: w * h,
                got: out_mask.len(),
            });
        }
        let mut stats = StitchStats::default();
        for (k, (inp, m)) in inputs.iter().zip(&self.models).enumerate() {
            let usable = inp
                .as_ref()
                .map(|i| i.width == m.width() && i.height == m.height() && i.is_consistent());
            self.live[k] = usable == Some(true);
            if usable == Some(false) {
                stats.rejected_inputs |= 1 << k;
            }
            if self.live[k] {
                stats.live_cameras |= 1 << k;
            }
            let g = if self.opts.gain_compensation {
                self.solver.gains[k]
            } else {
                1.0
            };
            self.gains_q[k] = (g * 256.0).round() as u32;
        }
        for a in &self.band_acc {
            a.lock()
                .unwrap_or_else(|e| e.into_inner())
                .fill(PairAcc::default());
        }
        let ctx = FrameCtx {
            lut: &self.lut,
            inputs,
            live: &self.live,
            gains: &self.gains_q,
            isa: self.isa,
        };
        let (rgb, mask) = (OutPtr(out_rgb.as_mut_ptr()), OutPtr(out_mask.as_mut_ptr()));
        let band_rows = self.opts.band_rows;
        let band_acc = &self.band_acc;
        let valid = std::sync::atomic::AtomicU64::new(0);
        let ok = self.pool.run(band_acc.len(), &|band: usize| {
            let r0 = band * band_rows;
            let r1 = (r0 + band_rows).min(h);
            if r0 >= r1 {
                return;
            }
            let (rgb, mask) = (rgb, mask);
            // SAFETY: bands cover disjoint row ranges inside the buffers whose
            // lengths were checked above, and `stitch` holds their unique
            // borrows until `run` returns, after every band has finished.
            let (rgb, mask) = unsafe {
                (
                    std::slice::from_raw_parts_mut(rgb.0.add(r0 * w * 3), (r1 - r0) * w * 3),
                    std::slice::from_raw_parts_mut(mask.0.add(r0 * w), (r1 - r0) * w),
                )
            };
            let mut acc = band_acc[band].lock().unwrap_or_else(|e| e.into_inner());
            let v = stitch_band(&ctx, r0, r1, rgb, mask, &mut acc);
            valid.fetch_add(v, std::sync::atomic::Ordering::Relaxed);
        });
        if !ok {
            return Err(StitchError::WorkerPanicked);
        }
        stats.valid_pixels = valid.into_inner();
        if self.opts.gain_compensation {
            self.update_gains();
        }
        Ok(stats)
    }

    fn update_gains(&mut self) {
        self.totals.fill(PairAcc::default());
        for a in &self.band_acc {
            let a = a.lock().unwrap_or_else(|e| e.into_inner());
            for (t, b) in self.totals.iter_mut().zip(a.iter()) {
                t.sum_a += b.sum_a;
                t.sum_b += b.sum_b;
                t.n += b.n;
            }
        }
        self.solver
            .update(&self.lut.pairs, &self.totals, self.opts.gain_smoothing);
    }

    /// Camera pairs that overlap somewhere in the panorama, (lower, higher index).
    pub fn overlap_pairs(&self) -> &[[u8; 2]] {
        &self.lut.pairs
    }

    /// The LUT as per-camera float remap tables (see [`RemapTable`]); allocates.
    pub fn remap_tables(&self) -> Vec<RemapTable> {
        super::export::remap_tables(&self.lut, self.models.len())
    }

    /// Per-pixel camera coverage of the LUT (bit i: camera i samples it),
    /// for tests and diagnostics; allocates.
    pub fn coverage(&self) -> Vec<u32> {
        let mut cov = vec![0u32; self.lut.width * self.lut.height];
        for row in 0..self.lut.height {
            let (lo, hi) = (
                self.lut.row_runs[row] as usize,
                self.lut.row_runs[row + 1] as usize,
            );
            for run in &self.lut.runs[lo..hi] {
                let mut bits = 0u32;
                for c in [run.a, run.b] {
                    if c != lut::NONE {
                        bits |= 1 << c;
                    }
                }
                let s = row * self.lut.width + usize::from(run.col);
                cov[s..s + usize::from(run.len)].fill(bits);
            }
        }
        cov
    }
}
