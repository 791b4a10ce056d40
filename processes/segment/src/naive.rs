//! The reference implementation: threshold into a mask image, then sum the moments pixel by
//! pixel — the textbook two-pass form, as the thesis's OpenCV program did it (`cvThreshold`,
//! then `cvMoments`).
//!
//! **Not for production.** It allocates a mask per call and reads every pixel twice. It exists
//! so that tests can check the fused pass of [`crate::Segmenter`] against something obviously
//! right (exact equality of the integer moments), and so that benchmarks can show what the
//! fused pass gains.

use momac_types::msg::CameraBlob;

use crate::moments::RawMoments;

/// Pass 1: a `width × height` mask (row-major, no padding), 1 where the pixel is strictly
/// brighter than `threshold`, else 0. `image` has rows `stride` bytes apart.
///
/// # Panics
///
/// If `stride < width` or `image` is shorter than `stride × (height − 1) + width`.
pub fn threshold_mask(
    image: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    threshold: u8,
) -> Vec<u8> {
    assert!(
        stride >= width,
        "stride {stride} is shorter than the width {width}"
    );
    let mut mask = Vec::with_capacity(width * height);
    for v in 0..height {
        for u in 0..width {
            mask.push(u8::from(image[v * stride + u] > threshold));
        }
    }
    mask
}

/// Pass 2: raw moments of the set pixels of a `width`-wide mask, summing `u^p·v^q` per pixel.
///
/// # Panics
///
/// If `width` is 0 while `mask` is not empty.
pub fn mask_moments(mask: &[u8], width: usize) -> RawMoments {
    let mut m = RawMoments::default();
    if mask.is_empty() {
        return m;
    }
    for (v, row) in mask.chunks(width).enumerate() {
        for (u, &set) in row.iter().enumerate() {
            if set != 0 {
                m.add_pixel(u as u64, v as u64);
            }
        }
    }
    m
}

/// Both passes: raw moments of the pixels strictly brighter than `threshold`.
///
/// # Panics
///
/// As [`threshold_mask`].
pub fn raw_moments(
    image: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    threshold: u8,
) -> RawMoments {
    mask_moments(
        &threshold_mask(image, width, height, stride, threshold),
        width,
    )
}

/// Both passes and the derived blob, as [`crate::Segmenter::step`] gives it (global moments).
///
/// # Panics
///
/// As [`threshold_mask`].
pub fn segment(
    image: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    threshold: u8,
    min_area_px: u32,
) -> CameraBlob {
    raw_moments(image, width, height, stride, threshold).to_blob(min_area_px)
}
