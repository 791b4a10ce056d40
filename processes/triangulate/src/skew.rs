//! Stereo skew: two unsynchronised USB cameras expose the right image `left_right_skew_ns`
//! after the left one (the frame header says by how much, `segment` carries it in the
//! `BlobPair`). While the platform turns, the image moves by hundreds of px/s, so the right
//! centroid is displaced along the baseline by the motion during the skew — straight into the
//! disparity, and so into the depth. [`SkewCompensator`] moves the right centroid back to the
//! left image's instant with the right blob's own image velocity, estimated from successive
//! frames.
//!
//! The velocity is the difference of the two last right centroids over the difference of their
//! own instants (capture time + that frame's skew, which may vary frame to frame). It is
//! unknown — and the centroid left where it is, flagged — on the first frame, after a frame in
//! which the right blob was not seen, when the two frames are more than
//! `triangulation.skew_velocity_max_gap_ms` apart, and when the centroid jumped farther than
//! `segment.tracking_gate_px` (the most the target moves between frames: beyond it the
//! segmenter has switched to another blob, and the "velocity" would be the jump).

use momac_types::geometry::Pixel;
use nalgebra::Vector2;

/// What [`SkewCompensator::step`] did with a right centroid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SkewOutcome {
    /// The frame is not skewed (or the right blob not seen): the centroid as it is.
    NotSkewed,
    /// Moved to the left image's instant.
    Compensated(Pixel),
    /// Skewed, but no velocity is known (or compensation is off): the centroid as it is.
    Uncompensated,
}

/// One right centroid and the instant its image was exposed.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    /// Capture time of the right image, monotonic ns (as `i128`: capture + a signed skew).
    t_ns: i128,
    centroid: Vector2<f64>,
}

/// The right blob's image velocity across frames and the correction it gives.
#[derive(Debug, Clone, PartialEq)]
pub struct SkewCompensator {
    enabled: bool,
    max_gap_ns: i128,
    max_jump_px: f64,
    last: Option<Sample>,
    /// px/s, from the last two samples; `None` when unknown.
    velocity_px_s: Option<Vector2<f64>>,
}

impl SkewCompensator {
    /// A compensator (`enabled` false: it only tracks, never moves a centroid) that takes
    /// velocities from frames at most `max_gap_ns` apart whose centroids moved at most
    /// `max_jump_px`.
    pub fn new(enabled: bool, max_gap_ns: u64, max_jump_px: f64) -> Self {
        Self {
            enabled,
            max_gap_ns: i128::from(max_gap_ns),
            max_jump_px,
            last: None,
            velocity_px_s: None,
        }
    }

    /// Turns the correction on or off; the velocity keeps being tracked either way, so a
    /// compensation turned on corrects the next frame at once.
    pub fn set_enabled(&mut self, enabled: bool) {
        self.enabled = enabled;
    }

    /// Whether the correction is on.
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// The right blob's image velocity after the last frame, px/s, if known.
    pub fn velocity_px_s(&self) -> Option<Vector2<f64>> {
        self.velocity_px_s
    }

    /// Files the right centroid of one frame (`None` when the right camera did not see the
    /// target, or the frame has no capture stamp) and returns it moved to the left image's
    /// instant `capture_ns` when the frame is skewed by `skew_ns` and a velocity is known.
    pub fn step(
        &mut self,
        capture_ns: Option<u64>,
        skew_ns: i64,
        right: Option<Pixel>,
    ) -> SkewOutcome {
        let (Some(capture_ns), Some(right)) = (capture_ns, right) else {
            // The track is broken: the next velocity needs two new frames.
            self.last = None;
            self.velocity_px_s = None;
            return SkewOutcome::NotSkewed;
        };
        let now = Sample {
            t_ns: i128::from(capture_ns) + i128::from(skew_ns),
            centroid: Vector2::new(right.u, right.v),
        };
        self.velocity_px_s = self.last.and_then(|last| {
            let dt_ns = now.t_ns - last.t_ns;
            let moved = now.centroid - last.centroid;
            let plausible =
                dt_ns > 0 && dt_ns <= self.max_gap_ns && moved.norm() <= self.max_jump_px;
            plausible.then(|| moved / (dt_ns as f64 * 1e-9))
        });
        self.last = Some(now).filter(|s| s.centroid.iter().all(|c| c.is_finite()));
        if skew_ns == 0 {
            return SkewOutcome::NotSkewed;
        }
        match self.velocity_px_s.filter(|_| self.enabled) {
            // The right image was exposed skew_ns after the left: back by velocity × skew.
            Some(v) => {
                let back = now.centroid - v * (skew_ns as f64 * 1e-9);
                SkewOutcome::Compensated(Pixel::new(back.x, back.y))
            }
            None => SkewOutcome::Uncompensated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn px(u: f64, v: f64) -> Option<Pixel> {
        Some(Pixel::new(u, v))
    }

    #[test]
    fn a_constant_image_velocity_is_undone() {
        let mut s = SkewCompensator::new(true, 400 * MS, 64.0);
        // 600 px/s along u, -100 px/s along v; right image 15 ms late; frames 33 ms apart.
        let at = |t_ms: f64| px(100.0 + 0.6 * t_ms, 200.0 - 0.1 * t_ms);
        assert_eq!(
            s.step(Some(0), 15 * MS as i64, at(15.0)),
            SkewOutcome::Uncompensated
        );
        let out = s.step(Some(33 * MS), 15 * MS as i64, at(48.0));
        let SkewOutcome::Compensated(p) = out else {
            panic!("{out:?}")
        };
        let truth = at(33.0).unwrap();
        assert!(
            (p.u - truth.u).abs() < 1e-9 && (p.v - truth.v).abs() < 1e-9,
            "{p:?}"
        );
        // A skew that changes from frame to frame: the velocity uses each frame's own instant.
        let out = s.step(Some(66 * MS), 4 * MS as i64, at(70.0));
        let SkewOutcome::Compensated(p) = out else {
            panic!("{out:?}")
        };
        assert!((p.u - at(66.0).unwrap().u).abs() < 1e-9);
        // An unskewed frame is left alone (and keeps the track).
        assert_eq!(s.step(Some(99 * MS), 0, at(99.0)), SkewOutcome::NotSkewed);
        assert!(s.velocity_px_s().is_some());
    }

    #[test]
    fn no_velocity_after_a_loss_a_gap_or_a_jump() {
        let mut s = SkewCompensator::new(true, 400 * MS, 64.0);
        let skew = 15 * MS as i64;
        s.step(Some(0), skew, px(100.0, 100.0));
        assert!(matches!(
            s.step(Some(33 * MS), skew, px(110.0, 100.0)),
            SkewOutcome::Compensated(_)
        ));
        // Lost: the next frame has no velocity.
        assert_eq!(s.step(Some(66 * MS), skew, None), SkewOutcome::NotSkewed);
        assert_eq!(
            s.step(Some(99 * MS), skew, px(130.0, 100.0)),
            SkewOutcome::Uncompensated
        );
        // A jump beyond the gate (another blob).
        assert_eq!(
            s.step(Some(132 * MS), skew, px(300.0, 100.0)),
            SkewOutcome::Uncompensated
        );
        assert!(matches!(
            s.step(Some(165 * MS), skew, px(305.0, 100.0)),
            SkewOutcome::Compensated(_)
        ));
        // Frames too far apart.
        assert_eq!(
            s.step(Some(1_000 * MS), skew, px(310.0, 100.0)),
            SkewOutcome::Uncompensated
        );
        // No capture stamp: nothing to time it by.
        assert_eq!(s.step(None, skew, px(310.0, 100.0)), SkewOutcome::NotSkewed);
        // A NaN centroid is never a velocity.
        s.step(Some(2_000 * MS), skew, px(f64::NAN, 1.0));
        assert_eq!(
            s.step(Some(2_033 * MS), skew, px(1.0, 1.0)),
            SkewOutcome::Uncompensated
        );
    }

    #[test]
    fn disabled_it_flags_but_never_moves() {
        let mut s = SkewCompensator::new(false, 400 * MS, 64.0);
        let skew = 15 * MS as i64;
        s.step(Some(0), skew, px(100.0, 100.0));
        assert_eq!(
            s.step(Some(33 * MS), skew, px(110.0, 100.0)),
            SkewOutcome::Uncompensated
        );
        assert!(s.velocity_px_s().is_some());
    }
}
