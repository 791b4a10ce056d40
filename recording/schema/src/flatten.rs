//! The recorder's image filter: featureless dark blocks stored as their mean.
//!
//! A camera's sensor noise is fresh in every pixel of every frame, and its entropy bounds any
//! lossless codec to ≈ 2.35× on the pipeline's images (BENCHMARKS.md, "recorder
//! compression"): 2 × 30 fps of 640 × 480 cannot go below ≈ 8 MB/s exactly. Most of an image is
//! a dark background whose only content is that noise. This filter replaces every
//! [`BLOCK_PX`] × [`BLOCK_PX`] block that
//!
//! - spans at most [`Flatten::max_range_grey`] grey levels (brightest − darkest pixel), and
//! - lies wholly at or below [`Flatten::at_most_grey`], the segmentation threshold,
//!
//! by its rounded mean, so that the chunk compressor sees runs of one byte. What the segmenter
//! can see stays exact: every pixel above the threshold, and every pixel of a block that holds
//! one, is the camera's own byte, so thresholding, moments, peaks and saturation counts of a
//! replay are those of the live run (a lower threshold than the floor in force may differ). A
//! flattened pixel is off by at most its block's range, so by at most `max_range_grey`.
//!
//! Blocks at the right and bottom edges are the remainder (narrower or shorter); bytes between
//! a row's width and its stride are copied as they are.

/// The side of a block, px.
pub const BLOCK_PX: usize = 8;

/// Which blocks are flattened ([`Flatten::EXACT`]: none).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Flatten {
    /// A block spanning at most this many grey levels is featureless (0: none is).
    pub max_range_grey: u8,
    /// … when its brightest pixel is at most this (the segmentation threshold: pixels strictly
    /// above it are the target).
    pub at_most_grey: u8,
}

impl Flatten {
    /// Every pixel as it is.
    pub const EXACT: Flatten = Flatten {
        max_range_grey: 0,
        at_most_grey: 0,
    };

    /// Whether no pixel can change.
    pub fn is_exact(&self) -> bool {
        self.max_range_grey == 0
    }

    /// The same rule, flattening nothing brighter than `threshold` from now on either (the
    /// floor only goes down: a block is never flattened across a threshold in force).
    pub fn lower_to(&mut self, threshold: u8) {
        self.at_most_grey = self.at_most_grey.min(threshold);
    }
}

impl Flatten {
    /// The recording's `momac.images` metadata record ([`crate::topics::METADATA_IMAGES`]).
    pub fn metadata(&self) -> std::collections::BTreeMap<String, String> {
        let rule = if self.is_exact() {
            "every pixel as the camera gave it".to_owned()
        } else {
            format!(
                "every {BLOCK_PX}×{BLOCK_PX} block spanning at most {} grey levels, none above \
                 {} (the segmentation threshold; lower from a lower one asked on \
                 /config/update), stored as its rounded mean; every other pixel exact",
                self.max_range_grey, self.at_most_grey
            )
        };
        [
            ("flatten_max_range_grey", self.max_range_grey.to_string()),
            ("flatten_at_most_grey", self.at_most_grey.to_string()),
            ("flatten_block_px", BLOCK_PX.to_string()),
            ("rule", rule),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect()
    }
}

/// The blocks of one `width × height` image.
pub fn blocks_of(width: usize, height: usize) -> usize {
    width.div_ceil(BLOCK_PX) * height.div_ceil(BLOCK_PX)
}

/// Below this share of blocks flattened, a recording is told its camera is noisier than the
/// rule ([`advice`]).
pub const FEW_FLATTENED: f64 = 0.5;

/// What to tell the user when `flatten` flattened only `flattened` of `blocks` image blocks:
/// `None` when it flattens none by choice, too few images have been seen to tell, or at
/// least [`FEW_FLATTENED`] of the blocks were flattened.
pub fn advice(flatten: Flatten, flattened: u64, blocks: u64, images: u64) -> Option<String> {
    /// Two seconds of both cameras at 30 fps: long enough for a scene to settle.
    const ENOUGH_IMAGES: u64 = 120;
    if flatten.is_exact() || images < ENOUGH_IMAGES || blocks == 0 {
        return None;
    }
    let share = flattened as f64 / blocks as f64;
    (share < FEW_FLATTENED).then(|| {
        format!(
            "only {:.0} % of the image blocks were featureless enough to store as their mean (--flatten-grey {}): the camera's dark background spans more than {} grey levels in an 8×8 block, so the images compress little (lz4 keeps them nearly raw). Raise --flatten-grey to that span (pixels then move by up to it), or keep every pixel with --flatten-grey 0 --compression zstd (about half the raw size)",
            100.0 * share,
            flatten.max_range_grey,
            flatten.max_range_grey
        )
    })
}

/// One image of `height` rows, `stride` bytes apart, of which the first `width` are pixels:
/// `pixels` filtered by `flatten`, appended to `out` (every byte of `pixels`, so the length is
/// kept; rows that `pixels` does not hold whole, or a `stride` below `width`, are copied as
/// they are). The number of blocks flattened.
pub fn flatten_into(
    pixels: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    flatten: Flatten,
    out: &mut Vec<u8>,
) -> usize {
    if flatten.is_exact() || width == 0 || stride < width {
        out.extend_from_slice(pixels);
        return 0;
    }
    out.reserve(pixels.len());
    let height = height.min(pixels.len() / stride);
    let mut col_min = vec![0u8; width];
    let mut col_max = vec![0u8; width];
    let mut col_sum = vec![0u16; width];
    let mut means: Vec<Option<u8>> = vec![None; width.div_ceil(BLOCK_PX)];
    let mut flattened = 0;
    // One pass over the image, a band of BLOCK_PX rows at a time: the band is read from the
    // frame once (into the cache), its blocks decided, then written out from the cache.
    for band_top in (0..height).step_by(BLOCK_PX) {
        let rows = BLOCK_PX.min(height - band_top);
        let band = &pixels[band_top * stride..(band_top + rows) * stride];
        // Column-wise over the band's rows, one simple loop each (they vectorise), then
        // across each block's columns.
        let first = &band[..width];
        col_min.copy_from_slice(first);
        col_max.copy_from_slice(first);
        for (s, &p) in col_sum.iter_mut().zip(first) {
            *s = u16::from(p);
        }
        for row in band.chunks_exact(stride).skip(1) {
            let row = &row[..width];
            for (lo, &p) in col_min.iter_mut().zip(row) {
                *lo = (*lo).min(p);
            }
            for (hi, &p) in col_max.iter_mut().zip(row) {
                *hi = (*hi).max(p);
            }
            for (s, &p) in col_sum.iter_mut().zip(row) {
                *s += u16::from(p);
            }
        }
        let (min_blocks, min_rest) = col_min.as_chunks::<BLOCK_PX>();
        let (max_blocks, max_rest) = col_max.as_chunks::<BLOCK_PX>();
        let (sum_blocks, sum_rest) = col_sum.as_chunks::<BLOCK_PX>();
        let whole = min_blocks.iter().zip(max_blocks).zip(sum_blocks);
        for (mean, ((lo, hi), sum)) in means.iter_mut().zip(whole) {
            *mean = block_mean(lo, hi, sum, rows, flatten);
        }
        if !min_rest.is_empty()
            && let Some(last) = means.last_mut()
        {
            *last = block_mean(min_rest, max_rest, sum_rest, rows, flatten);
        }
        let band_start = out.len();
        out.extend_from_slice(band);
        let n = means.iter().filter(|m| m.is_some()).count();
        if n == 0 {
            continue;
        }
        flattened += n;
        for row in out[band_start..].chunks_exact_mut(stride) {
            let row = &mut row[..width];
            // Whole blocks as fixed-size stores (a `fill` of a slice is a call per block).
            let (whole, rest) = row.as_chunks_mut::<BLOCK_PX>();
            for (block, mean) in whole.iter_mut().zip(&means) {
                if let Some(m) = *mean {
                    *block = [m; BLOCK_PX];
                }
            }
            if let Some(Some(m)) = means.last()
                && !rest.is_empty()
            {
                rest.fill(*m);
            }
        }
    }
    // Bytes past the last whole row (a payload longer than the header says) as they are.
    out.extend_from_slice(&pixels[height * stride..]);
    flattened
}

/// A block's rounded mean if `flatten` flattens it: its columns' minima, maxima and sums over
/// `rows` rows.
#[inline(always)]
fn block_mean(lo: &[u8], hi: &[u8], sum: &[u16], rows: usize, flatten: Flatten) -> Option<u8> {
    let hi = hi.iter().fold(0, |a, &b| a.max(b));
    let lo = lo.iter().fold(u8::MAX, |a, &b| a.min(b));
    if hi > flatten.at_most_grey || hi - lo > flatten.max_range_grey {
        return None;
    }
    let n = (sum.len() * rows) as u32;
    let sum: u32 = sum.iter().map(|&s| u32::from(s)).sum();
    // The rounded mean lies in [lo, hi]: every pixel moves by at most hi − lo.
    Some(((sum + n / 2) / n) as u8)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn filtered(px: &[u8], w: usize, h: usize, stride: usize, f: Flatten) -> (Vec<u8>, usize) {
        let mut out = vec![7, 7];
        let n = flatten_into(px, w, h, stride, f, &mut out);
        assert_eq!(&out[..2], &[7, 7], "appended, what was there kept");
        (out.split_off(2), n)
    }

    const RULE: Flatten = Flatten {
        max_range_grey: 12,
        at_most_grey: 200,
    };

    #[test]
    fn a_noisy_dark_block_becomes_its_mean_and_a_bright_one_stays() {
        // 16 × 8: the left block noise around 25, the right one holding a pixel above 200.
        let mut px = vec![0u8; 16 * 8];
        for (i, p) in px.iter_mut().enumerate() {
            *p = 20 + (i * 7 % 11) as u8;
        }
        px[7 * 16 + 12] = 230;
        let (out, n) = filtered(&px, 16, 8, 16, RULE);
        assert_eq!(n, 1);
        let left_sum: u32 = (0..8)
            .flat_map(|r| px[r * 16..r * 16 + 8].iter())
            .map(|&p| u32::from(p))
            .sum();
        let mean = ((left_sum + 32) / 64) as u8;
        for r in 0..8 {
            assert!(out[r * 16..r * 16 + 8].iter().all(|&p| p == mean));
            assert_eq!(out[r * 16 + 8..r * 16 + 16], px[r * 16 + 8..r * 16 + 16]);
        }
    }

    #[test]
    fn exact_is_a_copy_and_a_wide_range_is_a_feature() {
        let px: Vec<u8> = (0..64).map(|i| (i * 3) as u8).collect();
        assert_eq!(filtered(&px, 8, 8, 8, Flatten::EXACT), (px.clone(), 0));
        assert_eq!(filtered(&px, 8, 8, 8, RULE), (px, 0));
    }

    #[test]
    fn a_header_the_pixels_do_not_match_is_copied_whole() {
        let px = [25u8; 100];
        // 100 bytes hold 10 of the 12 rows: they are filtered (four blocks), nothing is lost.
        assert_eq!(filtered(&px, 10, 12, 10, RULE), (px.to_vec(), 4));
        assert_eq!(filtered(&px, 10, 8, 4, RULE), (px.to_vec(), 0));
    }

    #[test]
    fn the_floor_only_goes_down() {
        let mut f = RULE;
        f.lower_to(220);
        assert_eq!(f.at_most_grey, 200);
        f.lower_to(150);
        assert_eq!(f.at_most_grey, 150);
        // A flat block at 160 is above the new floor: kept.
        assert_eq!(filtered(&[160; 64], 8, 8, 8, f), (vec![160; 64], 0));
        assert_eq!(filtered(&[140; 64], 8, 8, 8, f), (vec![140; 64], 1));
    }

    #[test]
    fn too_few_flattened_blocks_are_told_once_enough_images_are_seen() {
        assert_eq!(blocks_of(640, 480), 80 * 60);
        assert_eq!(blocks_of(641, 1), 81);
        let blocks = 200 * blocks_of(640, 480) as u64;
        assert_eq!(advice(RULE, 0, blocks, 100), None, "too early to tell");
        assert_eq!(
            advice(Flatten::EXACT, 0, blocks, 200),
            None,
            "none by choice"
        );
        assert_eq!(advice(RULE, blocks * 9 / 10, blocks, 200), None);
        let told = advice(RULE, blocks / 10, blocks, 200).expect("advice");
        assert!(
            told.contains("only 10 %") && told.contains("--flatten-grey 12"),
            "{told}"
        );
    }

    /// xorshift64 from `seed`: cheap noise for the properties.
    fn xorshift(seed: u64) -> impl Iterator<Item = u64> {
        let mut rng = seed | 1;
        std::iter::repeat_with(move || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            rng
        })
    }

    proptest! {
        #[test]
        fn the_segmenters_pixels_stay_and_no_pixel_moves_beyond_the_range(
            w in 1usize..40,
            h in 1usize..30,
            pad in 0usize..5,
            base in 0u8..=255,
            spread in 0u8..=40,
            max_range_grey in 0u8..=30,
            at_most_grey in 0u8..=255,
            seed in any::<u64>(),
        ) {
            let stride = w + pad;
            let px: Vec<u8> = xorshift(seed)
                .take(stride * h)
                .map(|r| {
                    let d = (r % (u64::from(spread) + 1)) as u8;
                    // A few bright outliers, as LEDs and glints.
                    if r >> 60 == 0 { 255 } else { base.saturating_add(d) }
                })
                .collect();
            let f = Flatten { max_range_grey, at_most_grey };
            let (out, n) = filtered(&px, w, h, stride, f);
            prop_assert_eq!(out.len(), px.len());
            let mut changed_blocks = std::collections::BTreeSet::new();
            for y in 0..h {
                for x in 0..stride {
                    let (a, b) = (px[y * stride + x], out[y * stride + x]);
                    if x >= w || a > at_most_grey {
                        prop_assert_eq!(a, b, "padding and bright pixels are exact");
                    }
                    // The segmenter's view: which pixels are above the floor.
                    prop_assert_eq!(a > at_most_grey, b > at_most_grey);
                    prop_assert!(a.abs_diff(b) <= max_range_grey);
                    if a != b {
                        changed_blocks.insert((y / BLOCK_PX, x / BLOCK_PX));
                    }
                }
            }
            prop_assert!(changed_blocks.len() <= n);
            if max_range_grey == 0 {
                prop_assert_eq!(n, 0);
            }
        }

        #[test]
        fn flattening_twice_is_flattening_once(
            w in 1usize..40, h in 1usize..30, seed in any::<u64>(),
        ) {
            let px: Vec<u8> = xorshift(seed).take(w * h).map(|r| 20 + (r % 14) as u8).collect();
            let (once, _) = filtered(&px, w, h, w, RULE);
            let (twice, _) = filtered(&once, w, h, w, RULE);
            prop_assert_eq!(once, twice);
        }
    }
}
