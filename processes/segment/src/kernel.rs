//! The fused threshold + raw-moments pass: one pass over the image, no mask image, no
//! allocation.
//!
//! # How it stays memory-bandwidth bound
//!
//! The LED is small, so almost every pixel of a frame is dark. The pass is built around making
//! a dark pixel cost as close to nothing as possible:
//!
//! 1. **Band test.** The rows are taken in bands of [`BAND`]; the band's maximum is an
//!    element-wise max of its 64-byte chunks into one `[u8; 64]` accumulator, which LLVM
//!    vectorises into packed `max` instructions (SSE2 `pmaxub` on the x86-64 baseline), with one
//!    horizontal reduction per band. A band whose maximum is not above the threshold is done:
//!    on a dark frame this is the whole cost, about that of reading the bytes.
//! 2. **Row and chunk tests.** In a bright band (re-read from L1), a row whose maximum is not
//!    above the threshold is skipped; a bright row is walked in [`CHUNK`]-byte chunks
//!    (`[u8; 64]`, so the compiler knows the length) and dark chunks are skipped.
//! 3. **Masked sums.** In a bright chunk each pixel yields a mask `0` or `!0`; the chunk's count,
//!    `Σk` and `Σk²` (k = index in the chunk) are sums of `mask & J[k]` and `mask & JJ[k]` over
//!    two constant tables — branch-free, multiply-free, vectorised `and`/`add` on `u16` lanes,
//!    one half chunk at a time.
//!
//! The chunk's local sums are then shifted to absolute columns (`u = b + k` for a chunk starting
//! at column `b`): `Σu = c·b + Σk`, `Σu² = c·b² + 2b·Σk + Σk²`, and each row folds into the
//! image moments with its row index `v`: `m00 += c`, `m10 += Σu`, `m01 += v·c`, `m20 += Σu²`,
//! `m11 += v·Σu`, `m02 += v²·c`.
//!
//! # Why the integers cannot overflow
//!
//! Per half chunk: `c ≤ 32`, `Σj ≤ 496`, `Σj² ≤ 10 416` (`u16`); per chunk: `c ≤ 64`,
//! `Σk ≤ 2016`, `Σk² ≤ 85 344` (`u32`). Per row (width ≤ 4096, so `u ≤ 4095`): `c ≤ 4096`,
//! `Σu ≤ 8 386 560`, `Σu² ≤ 2.3·10¹⁰` (`u64`). Per image (height ≤ 4096):
//! `m20, m02 ≤ 4096 · 2.3·10¹⁰ ≈ 9.4·10¹³` and `m11 ≤ (8.4·10⁶)² ≈ 7·10¹³`, far inside `u64`
//! — and below 2⁵³ ≈ 9·10¹⁵, so the `f64` moments of [`momac_types::msg::CameraBlob`] are
//! exact too. [`crate::Segmenter::new`] refuses larger images.

use crate::moments::RawMoments;

/// Bytes per chunk of the chunk test: a cache line, four SSE2 or two AVX2 registers.
pub(crate) const CHUNK: usize = 64;

/// Pixels per half chunk of the masked sums.
const HALF: usize = CHUNK / 2;

/// `J[j] = j`: the column of a pixel within its half chunk.
const J: [u16; HALF] = {
    let mut t = [0; HALF];
    let mut j = 0;
    while j < HALF {
        t[j] = j as u16;
        j += 1;
    }
    t
};

/// `JJ[j] = j²`, tabulated so the masked sums need no vector multiply.
const JJ: [u16; HALF] = {
    let mut t = [0; HALF];
    let mut j = 0;
    while j < HALF {
        t[j] = (j * j) as u16;
        j += 1;
    }
    t
};

/// A half-open rectangle of pixels, `u0..u1` × `v0..v1`, already clipped to the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Window {
    /// First column.
    pub u0: usize,
    /// One past the last column.
    pub u1: usize,
    /// First row.
    pub v0: usize,
    /// One past the last row.
    pub v1: usize,
}

impl Window {
    /// The whole `width × height` image.
    pub(crate) fn full(width: usize, height: usize) -> Self {
        Self {
            u0: 0,
            u1: width,
            v0: 0,
            v1: height,
        }
    }

    /// Whether the window holds no pixel.
    pub(crate) fn is_empty(&self) -> bool {
        self.u0 >= self.u1 || self.v0 >= self.v1
    }
}

/// Raw moments of the pixels of `window` strictly brighter than `threshold`, in one pass.
///
/// `image` holds rows of `stride` bytes; the caller guarantees that `window` lies inside the
/// image (`window.u1 ≤ stride` and every row of the window is inside `image`) and is at most
/// 4096 × 4096 px with `u1, v1 ≤ 4096` (see the module docs for why). Bytes outside the window —
/// other columns, the padding at the end of a row — are never read.
pub(crate) fn accumulate(image: &[u8], stride: usize, window: Window, threshold: u8) -> RawMoments {
    let mut m = RawMoments::default();
    if window.is_empty() {
        return m;
    }
    let row_len = window.u1 - window.u0;
    let row = |v: usize| {
        let start = v * stride + window.u0;
        &image[start..start + row_len]
    };
    let u0 = window.u0 as u64;
    let mut band_start = window.v0;
    while band_start < window.v1 {
        let band_end = (band_start + BAND).min(window.v1);
        let band = band_start..band_end;
        band_start = band_end;
        if band_max(band.clone().map(row)) <= threshold {
            continue;
        }
        for v in band {
            let px = row(v);
            if max_of(px) <= threshold {
                continue;
            }
            let r = row_sums(px, u0, threshold);
            let v = v as u64;
            m.m00 += r.count;
            m.m10 += r.sum_u;
            m.m01 += v * r.count;
            m.m20 += r.sum_uu;
            m.m11 += v * r.sum_u;
            m.m02 += v * v * r.count;
        }
    }
    m
}

/// Rows per band of the band test.
pub(crate) const BAND: usize = 8;

/// Brightest value of a band of rows. The chunks of all rows fold element-wise into one
/// `[u8; CHUNK]` accumulator (packed `max`, no horizontal step), reduced once per band. A
/// per-row test pays a horizontal reduction and a branch per row; per band they amortise.
#[inline]
pub(crate) fn band_max<'a>(rows: impl Iterator<Item = &'a [u8]>) -> u8 {
    let mut acc = [0u8; CHUNK];
    let mut tails = 0u8;
    for row in rows {
        let (chunks, tail) = row.as_chunks::<CHUNK>();
        for chunk in chunks {
            for (a, &p) in acc.iter_mut().zip(chunk) {
                *a = (*a).max(p);
            }
        }
        tails = tails.max(max_of(tail));
    }
    max_of(&acc).max(tails)
}

/// Brightest value of `px` (0 for none). Written as a plain fold so that it vectorises.
#[inline(always)]
pub(crate) fn max_of(px: &[u8]) -> u8 {
    px.iter().fold(0, |m, &p| m.max(p))
}

/// One row's bright pixels: count, `Σu`, `Σu²` in absolute columns.
#[derive(Debug, Default, Clone, Copy)]
struct RowSums {
    count: u64,
    sum_u: u64,
    sum_uu: u64,
}

impl RowSums {
    /// Adds the local sums of a chunk that starts at absolute column `base`.
    #[inline(always)]
    fn add_chunk(&mut self, base: u64, (c, sk, skk): (u32, u32, u32)) {
        let (c, sk, skk) = (u64::from(c), u64::from(sk), u64::from(skk));
        self.count += c;
        self.sum_u += c * base + sk;
        self.sum_uu += c * base * base + 2 * base * sk + skk;
    }
}

/// Sums over one row of a window whose first column is `u0`.
#[inline]
fn row_sums(row: &[u8], u0: u64, threshold: u8) -> RowSums {
    let mut sums = RowSums::default();
    let (chunks, tail) = row.as_chunks::<CHUNK>();
    let mut base = u0;
    for chunk in chunks {
        if max_of(chunk) > threshold {
            sums.add_chunk(base, masked_sums(chunk, threshold));
        }
        base += CHUNK as u64;
    }
    if !tail.is_empty() {
        sums.add_chunk(base, masked_sums(tail, threshold));
    }
    sums
}

/// `(count, Σk, Σk²)` over the pixels of `px` (at most [`CHUNK`] of them; `k` = index in `px`)
/// strictly brighter than `threshold`.
///
/// Summed in two halves of [`HALF`] pixels on `u16` lanes (eight per SSE2 register instead of
/// four `u32`): per half `c ≤ 32`, `Σj ≤ 496`, `Σj² ≤ 10 416`; the second half, `k = 32 + j`,
/// is shifted with `Σk = 32c + Σj`, `Σk² = 1024c + 64Σj + Σj²`.
#[inline(always)]
fn masked_sums(px: &[u8], threshold: u8) -> (u32, u32, u32) {
    debug_assert!(px.len() <= CHUNK);
    let (lo, hi) = px.split_at(px.len().min(HALF));
    let (c0, s0, ss0) = masked_sums_half(lo, threshold);
    let (c1, s1, ss1) = masked_sums_half(hi, threshold);
    let h = HALF as u32;
    (
        c0 + c1,
        s0 + h * c1 + s1,
        ss0 + h * h * c1 + 2 * h * s1 + ss1,
    )
}

/// `(count, Σj, Σj²)` over at most [`HALF`] pixels, `j` = index in `px`.
#[inline(always)]
fn masked_sums_half(px: &[u8], threshold: u8) -> (u32, u32, u32) {
    debug_assert!(px.len() <= HALF);
    let (mut c, mut sj, mut sjj) = (0u16, 0u16, 0u16);
    for ((&p, &j), &jj) in px.iter().zip(&J).zip(&JJ) {
        let bright = u16::from(p > threshold);
        let mask = 0u16.wrapping_sub(bright); // 0 or all ones
        c += bright;
        sj += mask & j;
        sjj += mask & jj;
    }
    (u32::from(c), u32::from(sj), u32::from(sjj))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_hold_index_and_square() {
        assert_eq!((J[0], J[31], JJ[0], JJ[7], JJ[31]), (0, 31, 0, 49, 961));
    }

    #[test]
    fn masked_sums_of_a_full_bright_chunk() {
        let all = [255u8; CHUNK];
        assert_eq!(masked_sums(&all, 0), (64, 63 * 64 / 2, 63 * 64 * 127 / 6));
        for len in [0, 1, 31, 32, 33, 63] {
            let k = len as u32;
            let expected = (
                k,
                k * k.saturating_sub(1) / 2,
                k.saturating_sub(1) * k * (2 * k).saturating_sub(1) / 6,
            );
            assert_eq!(masked_sums(&all[..len], 0), expected, "{len}");
        }
    }

    #[test]
    fn masked_sums_count_only_strictly_brighter_pixels() {
        let px = [10, 11, 12, 11, 200];
        assert_eq!(masked_sums(&px, 11), (2, 2 + 4, 4 + 16));
        assert_eq!(masked_sums(&px, 200), (0, 0, 0));
        assert_eq!(masked_sums(&[], 0), (0, 0, 0));
    }

    #[test]
    fn chunk_sums_shift_to_absolute_columns() {
        // One bright pixel per chunk at local index 3, row starting at column 5.
        let mut row = [0u8; 2 * CHUNK + 7];
        row[3] = 255;
        row[CHUNK + 3] = 255;
        row[2 * CHUNK + 3] = 255;
        let r = row_sums(&row, 5, 0);
        let us = [5 + 3, 5 + CHUNK as u64 + 3, 5 + 2 * CHUNK as u64 + 3];
        assert_eq!(r.count, 3);
        assert_eq!(r.sum_u, us.iter().sum::<u64>());
        assert_eq!(r.sum_uu, us.iter().map(|u| u * u).sum::<u64>());
    }

    #[test]
    fn pixels_outside_the_window_are_never_counted() {
        // 3 rows of stride 8, window columns 2..5, rows 1..3; everything is bright.
        let image = [255u8; 24];
        let w = Window {
            u0: 2,
            u1: 5,
            v0: 1,
            v1: 3,
        };
        let m = accumulate(&image, 8, w, 0);
        assert_eq!(m.m00, 6);
        assert_eq!(m.m10, 2 * (2 + 3 + 4));
        assert_eq!(m.m01, 3 + 3 * 2);
        assert_eq!(m.m20, 2 * (4 + 9 + 16));
        assert_eq!(m.m11, (2 + 3 + 4) * (1 + 2));
        assert_eq!(m.m02, 3 + 3 * 4);
        assert_eq!(
            accumulate(
                &image,
                8,
                Window {
                    u0: 3,
                    u1: 3,
                    v0: 0,
                    v1: 3
                },
                0
            ),
            RawMoments::default()
        );
    }
}
