//! The `triangulate` stage: one [`BlobPair`] in, one [`TargetEstimate`] out.
//!
//! No IPC here: the process binary's harness receives the blob pair, calls
//! [`Triangulate::step`], stamps `Stage::Triangulate` and publishes the estimate.

use momac_types::config::{ControllerConfig, PredictionConfig, SegmentConfig, TriangulationConfig};
use momac_types::geometry::{ArmMount, Pixel, StereoRig};
use momac_types::msg::estimate::flags;
use momac_types::msg::{BlobPair, CameraBlob, Stage, TargetEstimate, Triangulation};

use crate::predict::MotionPredictor;
use crate::skew::{SkewCompensator, SkewOutcome};
use crate::triangulation::{Triangulator, camera_is_usable};

pub use momac_types::msg::blob::PIXEL_MINOR_AXIS_PX;

/// Why [`Triangulate::new`] refused a rig. The controller configuration is valid by
/// construction; the rig is checked here because a [`StereoRig`] is also built in code (the
/// calibration tools make one), not only loaded from `rig.toml`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A camera of the rig has a non-positive or non-finite focal length, or a non-finite
    /// principal point or distortion coefficient.
    #[error(
        "triangulate(config): rig.{camera}: intrinsics must be finite with positive focal lengths"
    )]
    Camera {
        /// `"left"` or `"right"`.
        camera: &'static str,
    },
    /// The rig's extrinsics or its eq 7.22 mounting contain a non-finite value.
    #[error("triangulate(config): rig: extrinsics and arm mounting must be finite")]
    Extrinsics,
}

/// The stage: moves the right blob to the left image's instant (stereo skew), triangulates
/// the pair with the selected method, declares a geometrically implausible pair "not seen"
/// with its reason, filters the target's velocity across frames, and fills the
/// [`TargetEstimate`] message.
#[derive(Debug, Clone)]
pub struct Triangulate {
    triangulator: Triangulator,
    predictor: MotionPredictor,
    segment: SegmentConfig,
    skew: SkewCompensator,
}

impl Triangulate {
    /// Builds the stage from the rig, the controller configuration (its `triangulation`,
    /// `prediction` and `segment`, whose elongation rule and tracking gate it applies) and
    /// the arm base's mount (robot.toml `[mount]`: where the floor is). Checks the rig; does
    /// no I/O.
    pub fn new(
        rig: StereoRig,
        config: &ControllerConfig,
        mount: ArmMount,
    ) -> Result<Self, ConfigError> {
        Self::from_parts(
            rig,
            &config.triangulation,
            &config.prediction,
            &config.segment,
            mount,
        )
    }

    /// [`Triangulate::new`] from the individual parts of the configuration.
    pub fn from_parts(
        rig: StereoRig,
        triangulation: &TriangulationConfig,
        prediction: &PredictionConfig,
        segment: &SegmentConfig,
        mount: ArmMount,
    ) -> Result<Self, ConfigError> {
        for (camera, cam) in [("left", &rig.left), ("right", &rig.right)] {
            if !camera_is_usable(cam) {
                return Err(ConfigError::Camera { camera });
            }
        }
        let finite =
            |iso: &nalgebra::Isometry3<f64>| iso.to_homogeneous().iter().all(|v| v.is_finite());
        if !(finite(&rig.right_from_left) && finite(&rig.arm_from_left)) {
            return Err(ConfigError::Extrinsics);
        }
        let triangulator = Triangulator::configured(rig, triangulation, mount);
        let max_gap_ns =
            u64::try_from(triangulation.skew_velocity_max_gap().as_nanos()).unwrap_or(u64::MAX);
        Ok(Self {
            triangulator,
            predictor: MotionPredictor::new(prediction),
            segment: *segment,
            skew: SkewCompensator::new(
                triangulation.skew_compensation(),
                max_gap_ns,
                f64::from(segment.tracking_gate_px()),
            ),
        })
    }

    /// The triangulator (rig and method).
    pub fn triangulator(&self) -> &Triangulator {
        &self.triangulator
    }

    /// The stereo-skew compensator (the right blob's image velocity).
    pub fn skew(&self) -> &SkewCompensator {
        &self.skew
    }

    /// The velocity filter, running in the arm frame `Fm` on capture timestamps.
    pub fn predictor(&self) -> &MotionPredictor {
        &self.predictor
    }

    /// Runs on with `config` (a change made while running), from the next blob pair: the
    /// velocity filter ([`MotionPredictor::retune`]: a new method starts a new track), the
    /// elongation rule and whether the skew is compensated — the keys
    /// [`tunable`](momac_types::config::tunable) gives triangulate. The rig, the method and
    /// the plausibility bounds stay as built. The `triangulate` process and the offline
    /// replay check both retune here.
    pub fn retune(&mut self, config: &ControllerConfig) {
        self.predictor.retune(&config.prediction);
        self.segment = config.segment;
        self.skew
            .set_enabled(config.triangulation.skew_compensation());
    }

    /// Switches the triangulation method at run time; the velocity track carries on (both
    /// methods measure the same point).
    pub fn set_method(&mut self, method: Triangulation) {
        self.triangulator.set_method(method);
    }

    /// Whether two seen blobs can be one target by this stage's rig and bounds (segment's
    /// stereo check, [`Triangulator::pair_is_plausible`]).
    pub fn pair_is_plausible(&self, left: &CameraBlob, right: &CameraBlob) -> bool {
        self.triangulator.pair_is_plausible(left, right)
    }

    /// Triangulates one blob pair.
    ///
    /// Always returns an estimate: not seen, undistortion failure, no solution and an
    /// implausible pair (`EPIPOLAR_MISMATCH`, `BEYOND_RANGE`, `BELOW_FLOOR`, `ABOVE_CEILING`:
    /// no `VALID`, no point) are flags in the message, and every number in the message is
    /// finite. A skewed frame's right centroid is first moved to the left's instant
    /// (`SKEW_COMPENSATED`) or, with no image velocity known, used as it is
    /// (`SKEW_UNCOMPENSATED`). The trace is the blob pair's,
    /// unchanged; the caller stamps `Stage::Triangulate` when it publishes.
    ///
    /// - `point_left_mm`, `point_arm_mm`: the raw triangulated point (with `VALID`), eq 7.22 for
    ///   the arm frame; zero otherwise.
    /// - `velocity_arm_mm_s`: the predictor's velocity after this frame's point, filed at the
    ///   frame's capture time (with `VELOCITY_VALID`: a valid point, a capture stamp, and at
    ///   least two measurements in the track; never for `Predictor::None`).
    /// - `left_centroid_px`, `orientation_rad`, `elongation`: the left blob (with `SEEN_LEFT`);
    ///   `ELONGATED` when the left blob [`SegmentConfig::is_elongated`] — the one place that
    ///   rule is applied; `control` reads the flag.
    pub fn step(&mut self, blobs: &BlobPair) -> TargetEstimate {
        let measured = Pixel::new(blobs.right.centroid_u_px, blobs.right.centroid_v_px);
        let capture_ns = blobs.trace.at(Stage::Capture);
        let skewed = self.skew.step(
            capture_ns,
            blobs.left_right_skew_ns,
            blobs.right.is_seen().then_some(measured),
        );
        let (right, skew_flag) = match skewed {
            SkewOutcome::NotSkewed => (measured, 0),
            SkewOutcome::Compensated(p) => (p, flags::SKEW_COMPENSATED),
            SkewOutcome::Uncompensated => (measured, flags::SKEW_UNCOMPENSATED),
        };
        let outcome = self.triangulator.triangulate_blobs(blobs, right);
        let skew_flag = if blobs.both_seen() { skew_flag } else { 0 };
        let mut estimate = TargetEstimate {
            trace: blobs.trace,
            flags: outcome.flags | skew_flag,
            method: self.triangulator.method().code(),
            predictor: self.predictor.method().code(),
            ..TargetEstimate::default()
        };
        if let Some(point) = outcome.point {
            estimate.point_left_mm = point.left_mm.coords.into();
            estimate.point_arm_mm = point.arm_mm.coords.into();
            if let Some(t_ns) = capture_ns {
                self.predictor.update(t_ns, point.arm_mm);
                if let Some(p) = self.predictor.predict(t_ns).filter(|p| p.velocity_valid) {
                    estimate.velocity_arm_mm_s = p.velocity_mm_s.into();
                    estimate.flags |= flags::VELOCITY_VALID;
                }
            }
        }
        if blobs.left.is_seen() {
            self.fill_left_features(&blobs.left, &mut estimate);
        }
        estimate
    }

    fn fill_left_features(&self, left: &CameraBlob, estimate: &mut TargetEstimate) {
        let finite_or_zero = |v: f64| if v.is_finite() { v } else { 0.0 };
        estimate.left_centroid_px = [
            finite_or_zero(left.centroid_u_px),
            finite_or_zero(left.centroid_v_px),
        ];
        estimate.orientation_rad = finite_or_zero(left.orientation_rad);
        estimate.elongation = left.shape_elongation().unwrap_or(0.0);
        if self.segment.is_elongated(left) {
            estimate.flags |= flags::ELONGATED;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::geometry::Pixel;
    use momac_types::msg::{Predictor, Trace};
    use nalgebra::{Point3, Vector3};

    const MS: u64 = 1_000_000;

    fn blob(px: Pixel) -> CameraBlob {
        let m00 = 30.0;
        CameraBlob {
            seen: 1,
            m00,
            m10: m00 * px.u,
            m01: m00 * px.v,
            centroid_u_px: px.u,
            centroid_v_px: px.v,
            orientation_rad: 0.3,
            major_axis_px: 4.0,
            minor_axis_px: 3.0,
            ..CameraBlob::default()
        }
    }

    /// The blob pair the rig sees of `p` (in `FL`, mm) in frame `seq` captured at `t_ns`.
    fn pair_of(rig: &StereoRig, p: &Point3<f64>, seq: u64, t_ns: u64) -> BlobPair {
        let mut trace = Trace::for_frame(seq, t_ns);
        trace.stamp(Stage::Segment, t_ns + 5 * MS);
        BlobPair {
            trace,
            left: blob(rig.left.project(p).unwrap()),
            right: blob(rig.right.project(&rig.to_right(p)).unwrap()),
            left_right_skew_ns: 0,
        }
    }

    fn stage(method: Triangulation, predictor: Predictor) -> Triangulate {
        let cfg = ControllerConfig {
            triangulation: TriangulationConfig::default().with_method(method),
            prediction: PredictionConfig::default().with_method(predictor),
            ..ControllerConfig::default()
        };
        Triangulate::new(StereoRig::thesis(), &cfg, ArmMount::THESIS_ASSUMED).unwrap()
    }

    #[test]
    fn a_seen_target_fills_the_estimate() {
        let rig = StereoRig::thesis();
        let truth = Point3::new(60.0, 40.0, 850.0);
        let pair = pair_of(&rig, &truth, 7, 1_000 * MS);
        for method in Triangulation::ALL {
            let mut s = stage(*method, Predictor::Linear);
            let e = s.step(&pair);
            assert_eq!(e.trace, pair.trace, "trace copied, not stamped");
            assert_eq!(e.flags, flags::VALID | flags::SEEN_LEFT | flags::SEEN_RIGHT);
            assert_eq!(e.method(), Some(*method));
            assert_eq!(e.predictor, Predictor::Linear.code());
            let left = Point3::from(e.point_left_mm);
            assert!((left - truth).norm() < 1e-6, "{method:?}: {left}");
            assert!((Point3::from(e.point_arm_mm) - rig.to_arm(&truth)).norm() < 1e-6);
            assert_eq!(
                e.left_centroid_px,
                [pair.left.centroid_u_px, pair.left.centroid_v_px]
            );
            assert_eq!(e.orientation_rad, 0.3);
            assert!((e.elongation - 4.0 / 3.0).abs() < 1e-12);
            assert_eq!(e.velocity_arm_mm_s, [0.0; 3], "one frame, no velocity");
            assert_eq!(e.measured_ns(), 1_000 * MS);
        }
    }

    #[test]
    fn velocity_is_filtered_in_the_arm_frame_on_capture_times() {
        let rig = StereoRig::thesis();
        let v_left = Vector3::new(100.0, 0.0, -200.0); // mm/s in FL
        for predictor in [Predictor::Linear, Predictor::Kalman, Predictor::AlphaBeta] {
            let mut s = stage(Triangulation::PlanarProjection, predictor);
            let mut last = TargetEstimate::default();
            // Irregular capture intervals: the measured times matter, not a nominal period.
            let mut t_ns = 10_000 * MS;
            for (k, gap_ms) in [180u64, 170, 195, 180, 160, 185, 180, 175, 190, 180]
                .iter()
                .enumerate()
            {
                t_ns += gap_ms * MS;
                let p = Point3::new(-100.0, 30.0, 1500.0) + v_left * (t_ns as f64 * 1e-9 - 10.0);
                last = s.step(&pair_of(&rig, &p, k as u64 + 1, t_ns));
                assert_eq!(
                    last.has(flags::VELOCITY_VALID),
                    k >= 1,
                    "{predictor:?} frame {k}"
                );
            }
            let v_arm = rig.arm_from_left.rotation * v_left;
            let err = (Vector3::from(last.velocity_arm_mm_s) - v_arm).norm();
            assert!(err < 0.5, "{predictor:?}: velocity error {err} mm/s");
        }
    }

    #[test]
    fn predictor_none_never_reports_a_velocity() {
        let rig = StereoRig::thesis();
        let mut s = stage(Triangulation::Midpoint, Predictor::None);
        for k in 1..5u64 {
            let p = Point3::new(10.0 * k as f64, 0.0, 900.0);
            let e = s.step(&pair_of(&rig, &p, k, k * 100 * MS));
            assert!(e.is_valid() && !e.has(flags::VELOCITY_VALID));
            assert_eq!(e.predictor, Predictor::None.code());
        }
    }

    #[test]
    fn unseen_or_unsolvable_targets_are_flags_not_numbers() {
        let rig = StereoRig::thesis();
        let good = pair_of(&rig, &Point3::new(0.0, 0.0, 1000.0), 1, 100 * MS);
        let mut s = stage(Triangulation::PlanarProjection, Predictor::Linear);

        let nothing = BlobPair {
            trace: good.trace,
            ..BlobPair::default()
        };
        let e = s.step(&nothing);
        assert_eq!(e.flags, 0);
        assert_eq!(
            e,
            TargetEstimate {
                trace: good.trace,
                method: 2,
                predictor: 1,
                ..TargetEstimate::default()
            }
        );

        let left_only = BlobPair {
            right: CameraBlob::default(),
            ..good
        };
        let e = s.step(&left_only);
        assert_eq!(e.flags, flags::SEEN_LEFT);
        assert_eq!(
            e.left_centroid_px,
            [good.left.centroid_u_px, good.left.centroid_v_px]
        );
        assert_eq!(e.point_left_mm, [0.0; 3]);

        let diverging = BlobPair {
            left: blob(Pixel::new(150.0, 240.0)),
            right: blob(Pixel::new(500.0, 240.0)),
            ..good
        };
        let e = s.step(&diverging);
        assert_eq!(
            e.flags,
            flags::SEEN_LEFT | flags::SEEN_RIGHT | flags::NO_SOLUTION
        );

        let nan = BlobPair {
            left: blob(Pixel::new(f64::NAN, f64::INFINITY)),
            ..good
        };
        let e = s.step(&nan);
        assert_eq!(
            e.flags,
            flags::SEEN_LEFT | flags::SEEN_RIGHT | flags::UNDISTORT_FAILED
        );
        assert_eq!(e.left_centroid_px, [0.0, 0.0], "never a NaN in the message");
        // None of these fed the predictor.
        assert_eq!(s.predictor().last_update_ns(), None);
    }

    #[test]
    fn a_frame_without_capture_stamp_is_triangulated_but_not_filtered() {
        let rig = StereoRig::thesis();
        let mut pair = pair_of(&rig, &Point3::new(0.0, 0.0, 1000.0), 1, 100 * MS);
        pair.trace = Trace::default();
        let mut s = stage(Triangulation::Midpoint, Predictor::Kalman);
        let e = s.step(&pair);
        assert!(e.is_valid());
        assert_eq!(s.predictor().last_update_ns(), None);
    }

    #[test]
    fn elongation_follows_the_left_blob_and_the_configured_ratio() {
        let rig = StereoRig::thesis();
        let mut pair = pair_of(&rig, &Point3::new(0.0, 0.0, 1000.0), 1, 100 * MS);
        let mut s = stage(Triangulation::Midpoint, Predictor::Linear);
        pair.left.major_axis_px = 9.0;
        pair.left.minor_axis_px = 3.0;
        let e = s.step(&pair);
        assert!(e.has(flags::ELONGATED) && e.elongation == 3.0);
        pair.left.major_axis_px = 5.0;
        pair.left.minor_axis_px = 3.0; // 1.67 < 2.0 default ratio
        assert!(!s.step(&pair).has(flags::ELONGATED));
        // The right blob does not matter.
        pair.right.major_axis_px = 50.0;
        pair.right.minor_axis_px = 1.0;
        assert!(!s.step(&pair).has(flags::ELONGATED));
        // A one-pixel-wide line: finite and elongated.
        pair.left.minor_axis_px = 0.0;
        let e = s.step(&pair);
        assert!(e.has(flags::ELONGATED) && e.elongation.is_finite() && e.elongation > 5.0);
        // A single pixel: compact.
        pair.left.major_axis_px = 0.0;
        let e = s.step(&pair);
        assert!(!e.has(flags::ELONGATED) && e.elongation == 1.0);
    }

    #[test]
    fn retuning_applies_from_the_next_pair() {
        let rig = StereoRig::thesis();
        let mut s = stage(Triangulation::Midpoint, Predictor::Linear);
        let mut pair = pair_of(&rig, &Point3::new(0.0, 0.0, 1000.0), 1, 100 * MS);
        pair.left.major_axis_px = 5.0; // 1.67: compact at the default ratio of 2
        s.step(&pair);
        let mut cfg = ControllerConfig {
            segment: SegmentConfig::default().with_elongation_ratio(1.5).unwrap(),
            prediction: PredictionConfig::default().with_method(Predictor::Linear),
            ..ControllerConfig::default()
        };
        cfg.triangulation = cfg.triangulation.with_skew_compensation(false);
        s.retune(&cfg);
        pair.trace = Trace::for_frame(2, 200 * MS);
        let e = s.step(&pair);
        assert!(e.has(flags::ELONGATED), "the new ratio");
        assert!(
            e.has(flags::VELOCITY_VALID),
            "the same filter kept its track"
        );
        assert!(!s.skew().is_enabled());
        cfg.prediction = cfg.prediction.with_method(Predictor::Kalman);
        s.retune(&cfg);
        pair.trace = Trace::for_frame(3, 300 * MS);
        let e = s.step(&pair);
        assert_eq!(e.predictor, Predictor::Kalman.code());
        assert!(
            !e.has(flags::VELOCITY_VALID),
            "another filter starts a new track"
        );
        assert_eq!(
            s.triangulator().method(),
            Triangulation::Midpoint,
            "the method stays"
        );
    }

    #[test]
    fn the_method_can_be_switched_at_run_time() {
        let rig = StereoRig::thesis();
        let pair = pair_of(&rig, &Point3::new(30.0, 10.0, 1200.0), 1, 100 * MS);
        let mut s = stage(Triangulation::Midpoint, Predictor::Linear);
        assert_eq!(s.step(&pair).method(), Some(Triangulation::Midpoint));
        s.set_method(Triangulation::PlanarProjection);
        assert_eq!(s.triangulator().method(), Triangulation::PlanarProjection);
        assert_eq!(
            s.step(&pair).method(),
            Some(Triangulation::PlanarProjection)
        );
    }

    #[test]
    fn bad_rigs_are_refused() {
        let rig = StereoRig::thesis();
        let mut bad_rig = rig.clone();
        bad_rig.right.fx_px = 0.0;
        let err = Triangulate::new(
            bad_rig,
            &ControllerConfig::default(),
            ArmMount::THESIS_ASSUMED,
        )
        .unwrap_err();
        assert_eq!(err, ConfigError::Camera { camera: "right" });

        let mut bad_rig = rig;
        bad_rig.right_from_left.translation.vector.x = f64::NAN;
        let err = Triangulate::new(
            bad_rig,
            &ControllerConfig::default(),
            ArmMount::THESIS_ASSUMED,
        )
        .unwrap_err();
        assert_eq!(err, ConfigError::Extrinsics);
    }
}
