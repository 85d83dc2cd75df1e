//! Zero allocations per frame in steady state, single- and multi-threaded,
//! across every input format and with cameras coming and going. The only
//! test in this binary, so the counter sees nothing but the stitcher.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod stitch_common;

use halo::stitch::{InputFormat, InputImage, StitchOptions, Stitcher};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use stitch_common::*;

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn steady_state_stitching_allocates_nothing() {
    let sphere = synthetic_sphere(360, 180);
    let src = sphere_source(360, 180, &sphere);
    let models = ring(5, 160, 120, 67.0, NO_DIST, -5.0);
    let frames = render_all(&models, &src);
    let yuyv: Vec<Vec<u8>> = frames.iter().map(|f| to_yuyv(f, 160, 120)).collect();
    let nv12: Vec<Vec<u8>> = frames.iter().map(|f| to_nv12(f, 160, 120)).collect();
    let mut inputs: Vec<Option<InputImage<'_>>> = rgb_inputs(&models, &frames);
    inputs[1] = Some(InputImage::packed(InputFormat::Yuyv, 160, 120, &yuyv[1]));
    inputs[3] = Some(InputImage::packed(InputFormat::Nv12, 160, 120, &nv12[3]));
    let map = mapping(512, 128, 15.0, -20.0);
    let (mut rgb, mut mask) = (vec![0u8; 512 * 128 * 3], vec![0u8; 512 * 128]);
    for threads in [1, 3] {
        let opts = StitchOptions {
            threads,
            ..StitchOptions::default()
        };
        let mut st = Stitcher::from_models(models.clone(), map, opts).unwrap();
        // Warm up: first frames may touch lazily initialised runtime state.
        for _ in 0..3 {
            st.stitch(&inputs, &mut rgb, &mut mask).unwrap();
        }
        let before = ALLOCS.load(Ordering::SeqCst);
        let mut valid = 0;
        for frame in 0..20 {
            let saved = inputs[2];
            if frame % 5 == 0 {
                inputs[2] = None;
            }
            valid += st
                .stitch(&inputs, &mut rgb, &mut mask)
                .unwrap()
                .valid_pixels;
            inputs[2] = saved;
        }
        let after = ALLOCS.load(Ordering::SeqCst);
        assert_eq!(
            after - before,
            0,
            "{threads} threads: {} allocations in 20 frames",
            after - before
        );
        assert!(valid > 0);
    }
}
