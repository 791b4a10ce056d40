//! The world truth at the capture instant, from the last two truths the simulator published.
//!
//! The simulator publishes its state every 5 ms (200 Hz); a frame's stamp is the instant the
//! image represents, and everything downstream (triangulation, the measured latencies, the
//! latency compensation of eq 7.33–7.36) takes it at its word. Rendering the newest truth as
//! is would show the world up to one truth period (plus the delivery delay) *older* than the
//! stamp — a systematic error of a few milliseconds, ≈ 2 px at 1.5 m for a robot turning at
//! 0.5 rad/s — that would then look like pipeline latency. So the scene is the truth moved
//! linearly to the capture instant from the last two truths (interpolated when the instant
//! lies between them, extrapolated past the newest). Over the 5–10 ms involved the robot's
//! arc and the target's path are straight to a few micrometres.
//!
//! Linear extrapolation is only trusted for [`SimOptions::max_extrapolation`]: a newest truth
//! older than that (the simulator paused, stalled or ended) is used as it is, so the picture
//! freezes with the world instead of drifting on a stale velocity.
//!
//! [`SimOptions::max_extrapolation`]: super::SimOptions::max_extrapolation

use std::f64::consts::{PI, TAU};
use std::time::Duration;

use momac_types::msg::WorldTruth;

/// The last two world truths by stamp (older, newer).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct TruthHistory {
    older: Option<WorldTruth>,
    newer: Option<WorldTruth>,
}

impl TruthHistory {
    /// Keeps `truth` if it is not older than the newest kept one (a truth with the newest's
    /// stamp replaces it); returns whether it was kept.
    pub(crate) fn observe(&mut self, truth: &WorldTruth) -> bool {
        match self.newer {
            Some(newer) if truth.stamp_ns < newer.stamp_ns => false,
            Some(newer) if truth.stamp_ns == newer.stamp_ns => {
                self.newer = Some(*truth);
                true
            }
            Some(newer) => {
                self.older = Some(newer);
                self.newer = Some(*truth);
                true
            }
            None => {
                self.newer = Some(*truth);
                true
            }
        }
    }

    /// Whether any truth has arrived.
    pub(crate) fn has_truth(&self) -> bool {
        self.newer.is_some()
    }

    /// The truth at `t_ns` ([`truth_at`]); `None` before the first truth.
    pub(crate) fn at(&self, t_ns: u64, max_extrapolation: Duration) -> Option<WorldTruth> {
        let newer = self.newer.as_ref()?;
        Some(match &self.older {
            Some(older) => truth_at(older, newer, t_ns, max_extrapolation),
            None => *newer,
        })
    }
}

/// `d` wrapped into (−π, π]: the short way round from one heading to the next.
fn wrap_angle(d: f64) -> f64 {
    let w = d - TAU * (d / TAU).round();
    if w <= -PI { w + TAU } else { w }
}

/// The world at `t_ns`, moved linearly from the truths `older` and `newer` (stamps
/// `t0 < t1`): each moving quantity is `v1 + (v1 − v0)·(t − t1)/(t1 − t0)` — the robot's
/// position, its heading (the step `θ1 − θ0` taken the short way round, so a heading that
/// wraps at ±π does not spin the robot), the joint angles, the gripper, target and
/// distractor centres and the target's axis (renormalised; an axis is a direction without a
/// sign, so a flipped one is flipped back first). The rest (sizes, wheel and servo states,
/// the grasp flag) is `newer`'s; `stamp_ns` is `t_ns`.
///
/// Used as is, without moving anything: `newer` when `t_ns` is more than
/// `max_extrapolation` past it, `older` when more than that before it, and `newer` when the
/// two stamps are not increasing.
pub fn truth_at(
    older: &WorldTruth,
    newer: &WorldTruth,
    t_ns: u64,
    max_extrapolation: Duration,
) -> WorldTruth {
    let (t0, t1) = (older.stamp_ns, newer.stamp_ns);
    let cap = max_extrapolation.as_nanos();
    if t1 <= t0 || u128::from(t_ns) > u128::from(t1) + cap {
        return *newer;
    }
    if u128::from(t_ns) + cap < u128::from(t0) {
        return *older;
    }
    let k = (i128::from(t_ns) - i128::from(t1)) as f64 / (t1 - t0) as f64;
    let lerp = |v0: f64, v1: f64| v1 + (v1 - v0) * k;
    let lerp3 = |v0: [f64; 3], v1: [f64; 3]| std::array::from_fn(|i| lerp(v0[i], v1[i]));

    let mut out = *newer;
    out.stamp_ns = t_ns;
    out.sim_time_ns = lerp(older.sim_time_ns as f64, newer.sim_time_ns as f64).round() as u64;
    let [x0, y0, h0] = older.robot_pose;
    let [x1, y1, h1] = newer.robot_pose;
    out.robot_pose = [lerp(x0, x1), lerp(y0, y1), h1 + wrap_angle(h1 - h0) * k];
    out.joint_rad = std::array::from_fn(|i| lerp(older.joint_rad[i], newer.joint_rad[i]));
    out.gripper_world_mm = lerp3(older.gripper_world_mm, newer.gripper_world_mm);
    out.target_world_mm = lerp3(older.target_world_mm, newer.target_world_mm);

    let a1 = newer.target_axis;
    if a1 != [0.0; 3] {
        let mut a0 = older.target_axis;
        if (0..3).map(|i| a0[i] * a1[i]).sum::<f64>() < 0.0 {
            a0 = a0.map(|c| -c);
        }
        let a = lerp3(a0, a1);
        let norm = a.iter().map(|c| c * c).sum::<f64>().sqrt();
        if norm > 1e-9 && norm.is_finite() {
            out.target_axis = a.map(|c| c / norm);
        }
    }
    if older.distractor_count == newer.distractor_count {
        for (d, (d0, d1)) in out
            .distractors_mm
            .iter_mut()
            .zip(older.distractors_mm.iter().zip(&newer.distractors_mm))
        {
            let c = lerp3([d0[0], d0[1], d0[2]], [d1[0], d1[1], d1[2]]);
            *d = [c[0], c[1], c[2], d1[3]];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAP: Duration = Duration::from_millis(50);

    fn truth(stamp_ns: u64, x_mm: f64, heading_rad: f64) -> WorldTruth {
        WorldTruth {
            stamp_ns,
            sim_time_ns: stamp_ns.saturating_sub(1_000_000),
            robot_pose: [x_mm, 2.0 * x_mm, heading_rad],
            joint_rad: [0.1 * x_mm, -0.2 * x_mm],
            target_world_mm: [1000.0 + x_mm, 0.0, 150.0],
            target_axis: [0.0, 0.0, 1.0],
            target_radius_mm: 6.0,
            target_length_mm: 60.0,
            distractor_count: 1,
            distractors_mm: [[500.0 - x_mm, 1.0, 2.0, 10.0], [0.0; 4], [0.0; 4], [0.0; 4]],
            ..WorldTruth::default()
        }
    }

    #[test]
    fn interpolates_between_and_extrapolates_past_the_two_truths() {
        let (a, b) = (truth(10_000_000, 0.0, 0.1), truth(15_000_000, 5.0, 0.2));
        for (t, x) in [
            (12_500_000, 2.5),
            (15_000_000, 5.0),
            (25_000_000, 15.0),
            (5_000_000, -5.0),
        ] {
            let w = truth_at(&a, &b, t, CAP);
            assert_eq!(w.stamp_ns, t);
            assert!(
                (w.robot_pose[0] - x).abs() < 1e-9,
                "t {t}: {:?}",
                w.robot_pose
            );
            assert!((w.robot_pose[1] - 2.0 * x).abs() < 1e-9);
            assert!((w.robot_pose[2] - (0.1 + 0.02 * x)).abs() < 1e-12);
            assert!((w.joint_rad[1] + 0.2 * x).abs() < 1e-9);
            assert!((w.target_world_mm[0] - 1000.0 - x).abs() < 1e-9);
            assert!((w.distractors_mm[0][0] - 500.0 + x).abs() < 1e-9);
            assert_eq!(w.distractors_mm[0][3], 10.0);
            assert_eq!(w.sim_time_ns, t - 1_000_000);
            assert_eq!(w.target_axis, [0.0, 0.0, 1.0]);
        }
    }

    #[test]
    fn heading_steps_the_short_way_across_pi() {
        let (a, b) = (
            truth(0, 0.0, PI - 0.004),
            truth(5_000_000, 0.0, -PI + 0.001),
        );
        let w = truth_at(&a, &b, 10_000_000, CAP);
        // Turned +0.005 rad in 5 ms; 5 ms later another +0.005.
        assert!(
            (w.robot_pose[2] - (-PI + 0.006)).abs() < 1e-12,
            "{}",
            w.robot_pose[2]
        );
    }

    #[test]
    fn stale_truth_is_held_not_extrapolated() {
        let (a, b) = (truth(10_000_000, 0.0, 0.0), truth(15_000_000, 5.0, 0.0));
        assert_eq!(
            truth_at(&a, &b, 15_000_000 + 50_000_000, CAP).robot_pose[0],
            55.0
        );
        assert_eq!(truth_at(&a, &b, 15_000_000 + 50_000_001, CAP), b);
        assert_eq!(
            truth_at(&b, &a, 20_000_000, CAP),
            a,
            "stamps not increasing"
        );
    }

    #[test]
    fn flipped_axis_is_the_same_axis() {
        let mut a = truth(0, 0.0, 0.0);
        let mut b = truth(5_000_000, 0.0, 0.0);
        a.target_axis = [0.0, -1.0, 0.0];
        b.target_axis = [0.0, 0.6, 0.8];
        let w = truth_at(&a, &b, 2_500_000, CAP);
        let n: f64 = w.target_axis.iter().map(|c| c * c).sum();
        assert!((n - 1.0).abs() < 1e-12);
        assert!(w.target_axis[1] > 0.6 && w.target_axis[2] < 0.8 && w.target_axis[2] > 0.0);
    }

    #[test]
    fn history_keeps_the_newest_two_and_ignores_older_ones() {
        let mut h = TruthHistory::default();
        assert!(!h.has_truth());
        assert_eq!(h.at(0, CAP), None);
        assert!(h.observe(&truth(10, 1.0, 0.0)));
        assert_eq!(
            h.at(1_000, CAP).unwrap().robot_pose[0],
            1.0,
            "one truth: as is"
        );
        assert!(h.observe(&truth(20, 2.0, 0.0)));
        assert!(!h.observe(&truth(15, 9.0, 0.0)));
        assert!(h.observe(&truth(30, 3.0, 0.0)));
        assert!((h.at(40, CAP).unwrap().robot_pose[0] - 4.0).abs() < 1e-9);
    }
}
