//! Where latency compensation plugs in (eq 7.33–7.36, SPEC §4): *before*
//! [`Controller::step`](crate::Controller::step), never inside it.
//!
//! `triangulate` publishes the raw triangulated point of each frame with its predictor's
//! velocity, filed at the frame's capture time (`VELOCITY_VALID`). The command acts later (the
//! control tick, then the bridge and the serial line). The `control` binary therefore moves
//! each estimate to the instant the command will act (`now + measured bridge latency`) and
//! hands the moved estimate to `step`, which stays a pure function of what it is given:
//!
//! ```text
//! estimate ──► extrapolate(estimate, rig, act_ns, max_extrapolation) ──► Controller::step
//! ```
//!
//! [`extrapolate`] is the thesis's linear prediction (eq 7.34–7.35) over the *measured*
//! interval, with whatever velocity `triangulate`'s filter produced (two-point difference,
//! Kalman or alpha-beta), and eq 7.36's re-projection of the left centroid with the full
//! camera model. A binary that wants the filters' own (smoothed) position instead can run
//! `momac_triangulate::MotionPredictor` at this same point; the controller does not care.

use std::time::Duration;

use momac_types::geometry::StereoRig;
use momac_types::msg::TargetEstimate;
use momac_types::msg::estimate::flags;
use nalgebra::{Point3, Vector3};

/// `estimate` moved to `act_ns`: `p̂ = p + v̂·(act − t_capture)` in `Fm` (eq 7.34–7.35), the
/// left-camera point and the left centroid re-projected from it (eq 7.22, eq 7.36).
///
/// Returned unchanged when there is nothing to extrapolate with: the estimate is not valid,
/// has no valid velocity (`VELOCITY_VALID`), or no capture stamp, or `act_ns` is not after the
/// capture. An estimate older than `max_extrapolation` at `act_ns` comes back with `VALID`
/// cleared: "lost rather than extrapolated" (`PredictionConfig::max_extrapolation`). The
/// trace (capture time included) is kept, so the controller's `lost_timeout` still counts
/// from the measurement.
pub fn extrapolate(
    estimate: &TargetEstimate,
    rig: &StereoRig,
    act_ns: u64,
    max_extrapolation: Duration,
) -> TargetEstimate {
    let mut out = *estimate;
    let captured_ns = estimate.measured_ns();
    if !estimate.is_valid() || captured_ns == 0 || act_ns <= captured_ns {
        return out;
    }
    let horizon_ns = act_ns - captured_ns;
    if u128::from(horizon_ns) > max_extrapolation.as_nanos() {
        out.flags &= !flags::VALID;
        return out;
    }
    if !estimate.has(flags::VELOCITY_VALID) {
        return out;
    }
    let v = Vector3::from(estimate.velocity_arm_mm_s);
    let p = Point3::from(estimate.point_arm_mm) + v * (horizon_ns as f64 * 1e-9);
    if !p.coords.iter().all(|c| c.is_finite()) {
        return out;
    }
    let p_left = rig.arm_to_left(&p);
    out.point_arm_mm = p.coords.into();
    out.point_left_mm = p_left.coords.into();
    if let Some(px) = rig.left.project(&p_left) {
        out.left_centroid_px = [px.u, px.v];
    }
    out.flags |= flags::PREDICTED;
    out.predicted_to_ns = act_ns;
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::msg::Trace;

    const MS: u64 = 1_000_000;
    const MAX: Duration = Duration::from_millis(1000);

    fn moving(t_ms: u64) -> TargetEstimate {
        let rig = StereoRig::thesis();
        let p = Point3::new(800.0, -100.0, 50.0);
        let p_left = rig.arm_to_left(&p);
        let px = rig.left.project(&p_left).unwrap();
        TargetEstimate {
            trace: Trace::for_frame(1, t_ms * MS),
            flags: flags::VALID | flags::VELOCITY_VALID,
            point_arm_mm: p.coords.into(),
            point_left_mm: p_left.coords.into(),
            velocity_arm_mm_s: [-100.0, 0.0, 40.0],
            left_centroid_px: [px.u, px.v],
            ..TargetEstimate::default()
        }
    }

    #[test]
    fn moves_the_point_by_velocity_times_the_measured_interval() {
        let rig = StereoRig::thesis();
        let e = moving(1000);
        let p = extrapolate(&e, &rig, 1250 * MS, MAX);
        let moved = Point3::from(p.point_arm_mm);
        assert!(
            (moved - Point3::new(775.0, -100.0, 60.0)).norm() < 1e-9,
            "{moved}"
        );
        let left = rig.arm_to_left(&moved);
        assert_eq!(p.point_left_mm, <[f64; 3]>::from(left.coords));
        // Eq 7.36: the centroid moves with it (right, the target drifts right and closer).
        assert!(p.left_centroid_px[0] > e.left_centroid_px[0]);
        assert_eq!(p.left_centroid_px[0], rig.left.project(&left).unwrap().u);
        assert_eq!(p.trace, e.trace);
    }

    #[test]
    fn nothing_to_extrapolate_with_leaves_it_unchanged() {
        let rig = StereoRig::thesis();
        let mut e = moving(1000);
        e.flags &= !flags::VELOCITY_VALID;
        assert_eq!(extrapolate(&e, &rig, 1200 * MS, MAX), e);
        let e = moving(1000);
        assert_eq!(
            extrapolate(&e, &rig, 900 * MS, MAX),
            e,
            "act before capture"
        );
        let mut e = moving(1000);
        e.flags = 0;
        assert_eq!(extrapolate(&e, &rig, 1200 * MS, MAX), e);
    }

    #[test]
    fn too_old_is_lost_not_extrapolated() {
        let rig = StereoRig::thesis();
        let p = extrapolate(&moving(1000), &rig, 2001 * MS, MAX);
        assert!(!p.is_valid());
        assert!(extrapolate(&moving(1000), &rig, 2000 * MS, MAX).is_valid());
    }
}
