//! # momac-segment
//!
//! The library of the `segment` process: finds the LED target in each camera image by
//! threshold and image moments (thesis §2.4, eq 3.46–3.47; SPEC §4).
//!
//! In: a mono8 image (or a `stereo/frames` header and payload holding two). Out: a
//! [`CameraBlob`](momac_types::msg::CameraBlob) per image (a
//! [`BlobPair`](momac_types::msg::BlobPair) per frame) with
//!
//! - the raw moments `m00, m10, m01, m20, m11, m02` of the pixels **strictly brighter** than
//!   the threshold — exact integers, in pixel coordinates (column `u`, row `v`, origin at the
//!   top-left pixel centre);
//! - the centroid `(m10/m00, m01/m00)`;
//! - the orientation of the major axis `θ = ½·atan2(2μ'11, μ'20 − μ'02)` from the normalised
//!   central moments — eq 3.47, with `atan2` where the thesis wrote `tan⁻¹`, so that θ covers
//!   (−π/2, π/2] instead of folding two quadrants together;
//! - the semi-axes `2√λ1`, `2√λ2` of the ellipse with the same second moments, from the
//!   eigenvalues of the covariance matrix of eq 3.46. Their ratio tells a compact target from an
//!   elongated one, which chooses the gripper pitch
//!   ([`SegmentConfig::is_elongated`](momac_types::config::SegmentConfig::is_elongated), applied
//!   once, by `triangulate`).
//!
//! Fewer than `min_area_px` bright pixels is "not seen": the `seen` flag is 0 and every derived
//! field is 0 — never NaN, here or anywhere else (a one-pixel blob or a one-pixel-wide line
//! gives zero axes, not a division by zero).
//!
//! The thesis computes global moments over all bright pixels; that is the default. An optional
//! tracking window ([`Roi`], [`Segmenter::set_roi`]) restricts them to a region around the
//! predicted target. With other bright spots in view (reflections, lamps) global moments put the
//! centroid between the spots; [`Selection::Largest`] ([`Segmenter::set_selection`]) takes the
//! moments of the largest 8-connected bright region only — one pass with a union-find over
//! runs, in tables allocated once, and exactly the global moments when only one region is
//! bright (SPEC §4: the thesis's behaviour stays available and stays the default).
//!
//! [`Selection::Scored`] (the configuration's default) takes the region that looks most like a
//! lit LED ([`led_score`]) and tracks it; [`StereoSegmenter::step_checked`] replaces a pair
//! the rig's geometry refuses with the best plausible pair of each image's leading
//! candidates.
//!
//! What still fools it, found with randomized campaigns and the synthetic rooms of
//! [`synthetic`]: a light that is round, saturated and plausible in both images — a lamp
//! within the ceiling bound and the range, a second LED — is a target as good as the LED
//! (the scene has no other cue); more than [`STEREO_CANDIDATES`] lights that outscore the
//! LED in one image hide it from the stereo check; a frame with more bright runs than the
//! region table holds gives no candidate at all; an LED smaller than `min_area_px` at its
//! range is never seen.
//!
//! The library knows nothing of IPC: the `segment` binary receives frames, calls
//! [`StereoSegmenter::step_checked`], stamps `Stage::Segment` and publishes.
//!
//! ```
//! use momac_segment::{Roi, Segmenter, Selection};
//! use momac_types::config::SegmentConfig;
//!
//! // A dark 64×48 image with a bright 4×2 patch: columns 20..24, rows 10..12.
//! let (width, height) = (64u32, 48u32);
//! let mut image = vec![12u8; (width * height) as usize];
//! for v in 10..12 {
//!     for u in 20..24 {
//!         image[v * width as usize + u] = 250;
//!     }
//! }
//! let config = SegmentConfig::default().with_threshold(200)?.with_min_area_px(4)?;
//! let mut segmenter = Segmenter::new(&config, width, height, width)?;
//!
//! let blob = segmenter.step(&image)?;
//! assert!(blob.is_seen());
//! assert_eq!(blob.m00, 8.0);
//! assert_eq!((blob.centroid_u_px, blob.centroid_v_px), (21.5, 10.5));
//! assert_eq!(blob.orientation_rad, 0.0); // wider than tall: the major axis is along +u
//! assert!(blob.major_axis_px > blob.minor_axis_px);
//!
//! // A tracking window elsewhere sees nothing: a flag, not an error.
//! segmenter.set_roi(Some(Roi::new(40, 30, 16, 16)));
//! assert!(!segmenter.step(&image)?.is_seen());
//!
//! // A buffer of the wrong size is an error.
//! assert!(segmenter.step(&image[1..]).is_err());
//!
//! // A larger distractor, 3×3 at columns 40..43: global moments land between the two…
//! segmenter.set_roi(None);
//! for v in 30..33 {
//!     for u in 40..43 {
//!         image[v * width as usize + u] = 250;
//!     }
//! }
//! assert_eq!(segmenter.step(&image)?.m00, 17.0);
//! // …the largest region is the 3×3 one alone.
//! segmenter.set_selection(Selection::Largest);
//! let blob = segmenter.step(&image)?;
//! assert_eq!((blob.m00, blob.centroid_u_px, blob.centroid_v_px), (9.0, 41.0, 31.0));
//! assert_eq!(segmenter.last_region_count(), 2);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Performance and exactness
//!
//! [`Segmenter::step`] is one fused pass — threshold and moments together, no mask image, no
//! allocation — shaped so that the compiler vectorises it without `unsafe`: a row whose
//! maximum is not above the threshold costs one vectorised max reduction; in a bright row,
//! 64-byte chunks are tested the same way and only bright chunks pay for branch-free masked
//! sums. Per row it accumulates count, `Σu`, `Σu²` in integers and folds them in with the row
//! index: `m00 += c`, `m10 += Σu`, `m01 += v·c`, `m20 += Σu²`, `m11 += v·Σu`, `m02 += v²·c`.
//! On the mostly dark images of an LED target the pass runs at memory bandwidth.
//!
//! Images are limited to [`MAX_WIDTH_PX`] × [`MAX_HEIGHT_PX`] (4096 × 4096): then no integer can
//! overflow and every moment stays below 2⁵³, so the `f64` moments of the message are exact as
//! well. The covariance is formed from the integers exactly (`i128`) before dividing.
//!
//! [`naive`] is the textbook two-pass reference (mask, then moments), kept for tests and
//! benchmarks; the fused pass must and does give exactly the same moments.
#![warn(missing_docs)]

mod components;
mod error;
mod kernel;
mod moments;
pub mod naive;
mod roi;
mod segmenter;
pub mod synthetic;

pub use components::{
    Candidate, DEFAULT_RUN_CAPACITY, ELLIPTICITY_SLACK, MIN_SHAPE_AREA_PX, ParseSelectionError,
    SIZE_SATURATION_PX, Selection, led_score,
};
pub use error::{CreateError, FrameError};
pub use moments::{RawMoments, Shape};
pub use roi::Roi;
pub use segmenter::{MAX_HEIGHT_PX, MAX_WIDTH_PX, STEREO_CANDIDATES, Segmenter, StereoSegmenter};

#[cfg(test)]
mod clutter_tests;
#[cfg(test)]
mod tests;
