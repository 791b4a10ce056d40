//! The background: a dark, noisy sensor image that costs one `memcpy` per frame.
//!
//! A real sensor's dark image is a few grey levels of read and shot noise around a black level.
//! Drawing that per pixel per frame would cost an RNG call per pixel (0.3 M per image); instead
//! one buffer a few rows longer than an image is filled once, from a seed, and each frame copies
//! an image's worth of it from a frame-dependent offset. Consecutive frames then differ at every
//! pixel (the noise moves) and the copy runs at memory speed.

/// SplitMix64 (Steele, Lea, Flood 2014): a tiny, seedable, statistically sound generator — all
/// the background needs, without a dependency.
#[derive(Debug, Clone)]
pub(crate) struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator started at `seed`.
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next 64 random bits.
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix(self.0)
    }
}

/// SplitMix64's output function: a bijective 64-bit mixer, also used to hash a frame number
/// into an offset.
pub(crate) fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Rows of noise beyond one image: the number of distinct per-frame offsets is this many rows'
/// worth of pixels (40 960 at 640 px), so a frame repeats another's background with
/// probability 1/40 960.
pub(crate) const EXTRA_ROWS: usize = 64;

/// `len` background pixels: `mean` plus triangular noise in `[−amplitude, +amplitude]` (the sum
/// of two uniform draws: σ = amplitude/√6, bell-shaped like real sensor noise but bounded, so
/// no pixel can ever approach the LED threshold).
pub(crate) fn background(len: usize, mean: u8, amplitude: u8, seed: u64) -> Vec<u8> {
    let mut rng = SplitMix64::new(seed);
    let span = 2 * u64::from(amplitude) + 1;
    (0..len)
        .map(|_| {
            let bits = rng.next_u64();
            // Two independent uniform draws in 0..=2a from the two halves of the word; their
            // mean minus a is triangular in [−a, a] (rounded down: a half-level bias, kept).
            let a = (bits & 0xFFFF_FFFF) % span;
            let b = (bits >> 32) % span;
            let centred = (a + b) as i32 / 2 - i32::from(amplitude);
            (i32::from(mean) + centred).clamp(0, 255) as u8
        })
        .collect()
}

/// Where in the noise buffer frame `frame`'s image of camera `camera` (0 left, 1 right)
/// starts: any of `0..=extra` (a whole-row step is a vertical shift, any other step a
/// horizontal one as well).
pub(crate) fn offset(seed: u64, frame: u64, camera: u64, extra: usize) -> usize {
    let h = mix(seed ^ mix(frame.wrapping_mul(2).wrapping_add(camera)));
    (h % (extra as u64 + 1)) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn background_stays_within_its_amplitude_around_the_mean() {
        let noise = background(100_000, 25, 6, 7);
        let (min, max) = (*noise.iter().min().unwrap(), *noise.iter().max().unwrap());
        assert!(min >= 19 && max <= 31, "{min}..{max}");
        let mean = noise.iter().map(|&v| f64::from(v)).sum::<f64>() / noise.len() as f64;
        // Triangular on −6..=6 rounded down: mean ≈ 25 − 0.25.
        assert!((mean - 24.75).abs() < 0.1, "mean {mean}");
        let var = noise
            .iter()
            .map(|&v| (f64::from(v) - mean).powi(2))
            .sum::<f64>()
            / noise.len() as f64;
        assert!((2.0..3.0).contains(&var.sqrt()), "σ {}", var.sqrt());
    }

    #[test]
    fn seeds_and_frames_give_different_offsets() {
        assert_eq!(background(64, 25, 6, 1), background(64, 25, 6, 1));
        assert_ne!(background(64, 25, 6, 1), background(64, 25, 6, 2));
        let offsets: std::collections::HashSet<usize> =
            (0..100).map(|f| offset(3, f, 0, 40_960)).collect();
        assert!(offsets.len() > 95);
        assert_ne!(offset(3, 5, 0, 40_960), offset(3, 5, 1, 40_960));
        assert!((0..1000).all(|f| offset(9, f, 1, 10) <= 10));
    }
}
