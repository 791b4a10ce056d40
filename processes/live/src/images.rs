//! The camera images a viewer gets: at most `--image-hz`, optionally `--image-scale` times
//! smaller, as `foxglove.RawImage` (mono8, the recording's topic) or JPEG
//! (`foxglove.CompressedImage`, `…/compressed`). Both cameras at full rate are 2 × 640 × 480
//! × 30 ≈ 18 MB/s, more than a Wi-Fi link carries for a viewer; at 10 Hz, halved and as
//! JPEG it is a few hundred kB/s.

use anyhow::{Result, bail};

/// How often images go out: the first frame at or after each period.
#[derive(Debug, Clone)]
pub struct RateGate {
    period_ns: u64,
    next_due_ns: Option<u64>,
}

impl RateGate {
    /// At most `hz` per second (`hz` > 0).
    pub fn new(hz: f64) -> Self {
        Self {
            period_ns: (1e9 / hz.max(1e-3)).round() as u64,
            next_due_ns: None,
        }
    }

    /// Whether a frame at monotonic `now_ns` goes out (and if so, the next one is due a
    /// period later, counted from the schedule so that 30 fps at 10 Hz gives every third
    /// frame rather than drifting).
    pub fn admit(&mut self, now_ns: u64) -> bool {
        match self.next_due_ns {
            // A tenth of a period early counts as on time: frames 33.3 ms apart hit a 100 ms
            // slot a few ns early, and skipping them would give every fourth frame.
            Some(due) if now_ns + self.period_ns / 10 < due => false,
            Some(due) => {
                // On schedule, the next slot; after a pause (no frames for a period), a new
                // schedule from now, without a burst to catch up.
                self.next_due_ns = Some(if now_ns.saturating_sub(due) >= self.period_ns {
                    now_ns + self.period_ns
                } else {
                    due + self.period_ns
                });
                true
            }
            None => {
                self.next_due_ns = Some(now_ns + self.period_ns);
                true
            }
        }
    }
}

/// A mono8 image: its pixels (rows of `width_px`, no padding) and size.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Mono8 {
    /// Pixels, row by row.
    pub pixels: Vec<u8>,
    /// Columns.
    pub width_px: u32,
    /// Rows.
    pub height_px: u32,
}

/// `src` (`width_px` × `height_px`, rows `stride_bytes` apart) made `factor` times smaller by
/// averaging each `factor × factor` block (a box filter: no aliasing of a small LED into
/// nothing). A partial block at the right or bottom edge is dropped. Into `out`, reused.
pub fn downscale_into(
    src: &[u8],
    width_px: u32,
    height_px: u32,
    stride_bytes: u32,
    factor: u32,
    out: &mut Mono8,
) {
    let f = factor.max(1) as usize;
    let (w, h, stride) = (width_px as usize, height_px as usize, stride_bytes as usize);
    let (ow, oh) = (w / f, h / f);
    out.width_px = ow as u32;
    out.height_px = oh as u32;
    out.pixels.clear();
    out.pixels.resize(ow * oh, 0);
    if f == 1 {
        for (v, row) in out.pixels.chunks_exact_mut(ow.max(1)).enumerate().take(oh) {
            row.copy_from_slice(&src[v * stride..v * stride + ow]);
        }
        return;
    }
    let area = (f * f) as u32;
    let mut sums = vec![0u32; ow];
    for ov in 0..oh {
        sums.iter_mut().for_each(|s| *s = 0);
        for dv in 0..f {
            let row = &src[(ov * f + dv) * stride..][..ow * f];
            for (s, block) in sums.iter_mut().zip(row.chunks_exact(f)) {
                *s += block.iter().map(|&p| u32::from(p)).sum::<u32>();
            }
        }
        let dst = &mut out.pixels[ov * ow..(ov + 1) * ow];
        for (d, s) in dst.iter_mut().zip(&sums) {
            *d = ((s + area / 2) / area) as u8;
        }
    }
}

/// JPEG of a mono8 image at `quality` (1–100), into `out` (reused).
///
/// # Errors
///
/// An image the encoder refuses (zero or over 65535 px on a side).
pub fn jpeg_into(image: &Mono8, quality: u8, out: &mut Vec<u8>) -> Result<()> {
    let (Ok(w), Ok(h)) = (
        u16::try_from(image.width_px),
        u16::try_from(image.height_px),
    ) else {
        bail!(
            "a {}×{} image is too large for JPEG",
            image.width_px,
            image.height_px
        );
    };
    if w == 0 || h == 0 {
        bail!("an empty image has no JPEG");
    }
    out.clear();
    jpeg_encoder::Encoder::new(&mut *out, quality.clamp(1, 100))
        .encode(&image.pixels, w, h, jpeg_encoder::ColorType::Luma)
        .map_err(|e| anyhow::anyhow!("JPEG encoding failed: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_gate_at_10_hz_admits_every_third_frame_at_30_fps_and_does_not_burst_after_a_pause() {
        let mut gate = RateGate::new(10.0);
        let frame_ns = 33_333_333;
        let admitted: Vec<u64> = (0..30u64)
            .filter(|k| gate.admit(1_000 + k * frame_ns))
            .collect();
        assert_eq!(admitted.len(), 10, "{admitted:?}");
        // A 1 s gap: one frame, then the rate again.
        let t = 1_000 + 60 * frame_ns;
        assert!(gate.admit(t));
        assert!(!gate.admit(t + frame_ns));
        assert!(!gate.admit(t + 2 * frame_ns));
        assert!(gate.admit(t + 3 * frame_ns));
    }

    #[test]
    fn downscaling_averages_blocks_and_honours_the_stride() {
        // 4×2 image in rows of 6 bytes (2 bytes of padding).
        let src = [10, 20, 30, 40, 99, 99, 30, 40, 50, 60, 99, 99];
        let mut out = Mono8::default();
        downscale_into(&src, 4, 2, 6, 2, &mut out);
        assert_eq!((out.width_px, out.height_px), (2, 1));
        assert_eq!(out.pixels, vec![25, 45]);
        downscale_into(&src, 4, 2, 6, 1, &mut out);
        assert_eq!(out.pixels, vec![10, 20, 30, 40, 30, 40, 50, 60]);
    }

    proptest! {
        #[test]
        fn downscaled_images_have_the_block_means(
            w in 1u32..40, h in 1u32..30, pad in 0u32..4, f in 1u32..5, seed in any::<u64>()
        ) {
            let stride = w + pad;
            let src: Vec<u8> = (0..(stride * h) as u64)
                .map(|i| (i.wrapping_mul(seed | 1) >> 7) as u8)
                .collect();
            let mut out = Mono8::default();
            downscale_into(&src, w, h, stride, f, &mut out);
            prop_assert_eq!(out.width_px, w / f);
            prop_assert_eq!(out.height_px, h / f);
            for ov in 0..out.height_px {
                for ou in 0..out.width_px {
                    let mut sum = 0u32;
                    for dv in 0..f {
                        for du in 0..f {
                            sum += u32::from(src[((ov * f + dv) * stride + ou * f + du) as usize]);
                        }
                    }
                    let mean = f64::from(sum) / f64::from(f * f);
                    let got = f64::from(out.pixels[(ov * out.width_px + ou) as usize]);
                    prop_assert!((got - mean).abs() <= 0.5, "{} vs {}", got, mean);
                }
            }
        }
    }

    #[test]
    fn a_jpeg_is_much_smaller_than_the_raw_image_and_starts_with_its_marker() {
        let (w, h) = (640u32, 480u32);
        let pixels: Vec<u8> = (0..w * h)
            .map(|i| ((i % w) / 3 + (i / w) / 5) as u8)
            .collect();
        let image = Mono8 {
            pixels,
            width_px: w,
            height_px: h,
        };
        let mut jpeg = Vec::new();
        jpeg_into(&image, 80, &mut jpeg).unwrap();
        assert_eq!(&jpeg[..2], &[0xff, 0xd8]);
        assert!(jpeg.len() < (w * h / 4) as usize, "{} bytes", jpeg.len());
        assert!(jpeg_into(&Mono8::default(), 80, &mut jpeg).is_err());
    }
}
