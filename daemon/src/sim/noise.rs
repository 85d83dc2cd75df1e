//! Deterministic sensor noise: a counter-based generator, so a frame's noise
//! depends only on (seed, frame, camera), never on rendering order.

pub(super) fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Adds zero-mean noise of standard deviation `sigma` grey levels to `img`.
/// Each draw sums four uniform bytes (Irwin–Hall), close enough to Gaussian
/// for a camera and cheap.
pub fn add_noise(img: &mut [u8], sigma: f64, seed: u64, frame: u32, camera: usize) {
    if sigma <= 0.0 {
        return;
    }
    // Sum of 4 uniforms on [0, 255]: mean 510, sd = 255·sqrt(4/12).
    let scale = sigma / (255.0 * (4.0f64 / 12.0).sqrt());
    let mut state = splitmix(seed ^ (u64::from(frame) << 20) ^ ((camera as u64) << 52));
    for (i, p) in img.iter_mut().enumerate() {
        if i % 2 == 0 {
            state = splitmix(state);
        }
        let bits = if i % 2 == 0 { state } else { state >> 32 };
        let s: u32 = (0..4).map(|k| ((bits >> (8 * k)) & 0xff) as u32).sum();
        let n = (f64::from(s) - 510.0) * scale;
        *p = (f64::from(*p) + n).round().clamp(0.0, 255.0) as u8;
    }
}
