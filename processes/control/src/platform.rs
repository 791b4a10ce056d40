//! The mobile platform's two image/position-based laws (thesis §7.3, eq 7.30–7.32, SPEC §5) and
//! the wheel mixing that turns them into rim speeds.
//!
//! Both laws are pure functions of one measured quantity each: the column error of the target
//! in the left image drives the turn, the floor distance of the target drives the forward
//! speed. Neither knows about phases or time; the [`crate::sequencer`] decides when they run.
//!
//! # The turn sign
//!
//! SPEC §5 writes the angular law as `Δw = clamp(e, −1, 1)·Δw_max` with
//! `e = (C_T − C_r)/width`, and the mixing as `v_l = v − Δw`, `v_r = v + Δw` (eq 7.30). Taken
//! together and literally, those **turn away from the target**:
//!
//! - the image column `u` grows to the right (SPEC §2, `FL` is x right), so a target right of
//!   the reference column has `C_T > C_r`, `e > 0`, `Δw > 0`;
//! - `Δw > 0` makes `v_r > v_l`, i.e. `θ' = (v_r − v_l)/b = 2Δw/b > 0`: counter-clockwise seen
//!   from above, a **left** turn (`DriveGeometry::integrate`, `Fv` has y left and z up);
//! - turning left moves a world-fixed point to the **right** in the image: the error grows.
//!
//! The thesis's eq 7.27–7.28 and 7.30 have the same sign chain (`w_c = K·(x_i − x_r)`, with
//! `w_c` counter-clockwise in eq 7.30). The law here keeps the SPEC's magnitude, saturation and
//! the eq 7.30 mixing (so `Δw` stays "half the rim-speed difference, positive = left turn",
//! consistent with `DriveGeometry`) and flips the sign of the angular law:
//! `Δw = −clamp(e, −1, 1)·Δw_max`. A target on the right therefore gives `v_l > v_r`, a
//! clockwise (right) turn toward it. The test `turn_brings_a_right_target_toward_the_reference`
//! proves it in closed loop with `DriveGeometry::integrate` and the rig projection, and shows
//! that the literal sign would turn away.

use momac_types::config::PlatformConfig;
use nalgebra::Point3;

/// Left and right wheel rim speed references, mm/s (eq 7.30).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelSpeeds {
    /// Left wheel rim speed, mm/s (positive drives forward).
    pub left_mm_s: f64,
    /// Right wheel rim speed, mm/s (positive drives forward).
    pub right_mm_s: f64,
}

impl WheelSpeeds {
    /// Both wheels at rest: what the platform gets whenever it must not move.
    pub const STOPPED: Self = Self {
        left_mm_s: 0.0,
        right_mm_s: 0.0,
    };

    /// Eq 7.30 in rim speeds: `v_l = v − Δw`, `v_r = v + Δw`, with `Δw` positive for a left
    /// (counter-clockwise) turn, so the yaw rate is `ω = 2Δw/b`.
    pub fn mix(forward_mm_s: f64, turn_mm_s: f64) -> Self {
        Self {
            left_mm_s: forward_mm_s - turn_mm_s,
            right_mm_s: forward_mm_s + turn_mm_s,
        }
    }

    /// As the command's `wheel_rim_mm_s` field: `[left, right]`.
    pub fn as_array(&self) -> [f64; 2] {
        [self.left_mm_s, self.right_mm_s]
    }
}

/// The yaw rate a turn term produces on a platform of track width `track_width_mm`, rad/s
/// (`ω = (v_r − v_l)/b = 2Δw/b`, eq 7.30).
pub fn yaw_rate_rad_s(turn_mm_s: f64, track_width_mm: f64) -> f64 {
    2.0 * turn_mm_s / track_width_mm
}

/// `d_T` of eq 7.29/7.32: the Euclidean norm of the floor-plane components (x and z) of the
/// target in `Fm`, mm. Height does not count: the platform can only close the floor distance.
pub fn floor_distance_mm(target_arm_mm: &Point3<f64>) -> f64 {
    target_arm_mm.x.hypot(target_arm_mm.z)
}

/// The two platform laws with their Table 7.2 parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlatformLaws {
    stop_distance_mm: f64,
    max_speed_mm_s: f64,
    angular_width_px: f64,
    linear_width_mm: f64,
    max_turn_mm_s: f64,
    track_integral_s: f64,
}

/// The longest time step one integration takes, s: after a gap (a lost target, a stalled
/// loop) the integral must not jump.
const MAX_INTEGRATION_STEP_S: f64 = 0.1;

/// The integral part of a tracking law, in units of the law's normalised error (`e/width`).
///
/// Conditional integration (anti-windup): it integrates only while the law is unsaturated,
/// `|e + I| < 1`, or when integrating brings it back, and stays within ±1 (the law's
/// saturation). Reset whenever the target is lost: an integral says how the target moved, and
/// across a gap that is unknown.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Integral {
    value: f64,
    last_ns: Option<u64>,
}

impl Integral {
    /// Forgets everything.
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// The integral's value.
    pub fn value(&self) -> f64 {
        self.value
    }

    /// Integrates `e` (normalised) over the time since the previous call, with integral time
    /// `ti_s` (0: never), when `allowed` and the anti-windup rule let it; returns `e + I`.
    pub fn step(&mut self, now_ns: u64, e: f64, ti_s: f64, allowed: bool) -> f64 {
        if !e.is_finite() {
            return 0.0;
        }
        if let Some(last) = self.last_ns
            && allowed
            && ti_s > 0.0
        {
            let dt = (now_ns.saturating_sub(last) as f64 * 1e-9).min(MAX_INTEGRATION_STEP_S);
            let next = (self.value + e * dt / ti_s).clamp(-1.0, 1.0);
            if (e + next).abs() < 1.0 || (e + next).abs() < (e + self.value).abs() {
                self.value = next;
            }
        }
        self.last_ns = Some(now_ns);
        e + self.value
    }
}

/// The state of the tracking laws between ticks: the two integrals and how fast the gap to
/// `d_r` is closing.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackingState {
    turn: Integral,
    forward: Integral,
    /// `(measured_ns, d_T)` of the last new measurement and the low-passed `d(d_T)/dt`, mm/s.
    closing: Option<((u64, f64), f64)>,
}

/// Time constant of the low pass on `d(d_T)/dt`, s: a few frames, so that the pixel noise of
/// single distances averages out.
const CLOSING_RATE_TAU_S: f64 = 0.3;

/// Below this (mm/s, negative = closing in) the platform is closing in on the target by its
/// own proportional speed and the distance integral must not grow: a static target would
/// wind it up and overshoot `d_r`.
const CLOSING_RATE_MM_S: f64 = -5.0;

impl TrackingState {
    /// Forgets the integrals and the rate (the target was lost).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Feeds the distance of a measurement (the same measurement on several ticks counts once).
    pub fn observe_distance(&mut self, measured_ns: u64, floor_distance_mm: f64) {
        if !floor_distance_mm.is_finite() {
            return;
        }
        self.closing = match self.closing {
            Some(((t, d), rate)) if measured_ns > t => {
                let dt = (measured_ns - t) as f64 * 1e-9;
                let raw = (floor_distance_mm - d) / dt;
                let k = dt / (CLOSING_RATE_TAU_S + dt);
                let rate = if raw.is_finite() {
                    rate + k * (raw - rate)
                } else {
                    rate
                };
                Some(((measured_ns, floor_distance_mm), rate))
            }
            Some(same) => Some(same),
            None => Some(((measured_ns, floor_distance_mm), 0.0)),
        };
    }

    /// The low-passed rate of change of `d_T`, mm/s (0 before two measurements).
    pub fn closing_rate_mm_s(&self) -> f64 {
        self.closing.map_or(0.0, |(_, r)| r)
    }
}

impl PlatformLaws {
    /// The laws of a platform configuration (valid by construction: positive widths and limits).
    pub fn new(cfg: &PlatformConfig) -> Self {
        Self {
            stop_distance_mm: cfg.stop_distance_mm(),
            max_speed_mm_s: cfg.max_speed_mm_s(),
            angular_width_px: cfg.angular_width_px(),
            linear_width_mm: cfg.linear_width_mm(),
            max_turn_mm_s: cfg.max_turn_mm_s(),
            track_integral_s: cfg.track_integral().as_secs_f64(),
        }
    }

    /// The stopping distance `d_r`, mm.
    pub fn stop_distance_mm(&self) -> f64 {
        self.stop_distance_mm
    }

    /// The maximum forward speed `w_max`, mm/s.
    pub fn max_speed_mm_s(&self) -> f64 {
        self.max_speed_mm_s
    }

    /// Angular law (eq 7.31, saturation sign corrected per SPEC §5, turn sign per the module
    /// docs): `e = (C_T − C_r)/width`, `Δw = −clamp(e, −1, 1)·Δw_max`, mm/s, positive = turn
    /// left. Proportional within `width` pixels of the reference, saturated beyond.
    ///
    /// A non-finite column gives no turn (0), never a NaN on the wire.
    pub fn turn_mm_s(&self, target_column_px: f64, reference_column_px: f64) -> f64 {
        let e = (target_column_px - reference_column_px) / self.angular_width_px;
        if !e.is_finite() {
            return 0.0;
        }
        -e.clamp(-1.0, 1.0) * self.max_turn_mm_s
    }

    /// Linear law (eq 7.32): `e = (d_T − d_r)/width`; `v = 0` for `e ≤ 0` (the goal is the
    /// target inside the workspace, not a pose: the law never reverses), `e·w_max` for
    /// `0 < e ≤ 1`, `w_max` above, mm/s.
    ///
    /// A non-finite distance gives no motion (0).
    pub fn forward_mm_s(&self, floor_distance_mm: f64) -> f64 {
        let e = (floor_distance_mm - self.stop_distance_mm) / self.linear_width_mm;
        if !e.is_finite() || e <= 0.0 {
            return 0.0;
        }
        e.min(1.0) * self.max_speed_mm_s
    }

    /// The angular law with the integral of the column error (`platform.track_integral_ms`):
    /// `Δw = −clamp(e + I, −1, 1)·Δw_max`. A target that keeps moving across needs a steady
    /// turn, which the proportional law only gives with a steady error — the lag that takes a
    /// crossing target out of the arm's plane; the integral supplies the turn instead.
    pub fn turn_tracking_mm_s(
        &self,
        state: &mut TrackingState,
        now_ns: u64,
        target_column_px: f64,
        reference_column_px: f64,
    ) -> f64 {
        let e = (target_column_px - reference_column_px) / self.angular_width_px;
        if !e.is_finite() {
            return 0.0;
        }
        let u = state.turn.step(now_ns, e, self.track_integral_s, true);
        -u.clamp(-1.0, 1.0) * self.max_turn_mm_s
    }

    /// The linear law while approaching, with the integral of the distance error: it grows
    /// only while the gap to `d_r` is not closing (a receding target the proportional law
    /// alone would follow at a steady distance beyond "reached"), so a static target is
    /// approached as by the thesis's law. Never reverses, as eq 7.32.
    pub fn forward_approach_mm_s(
        &self,
        state: &mut TrackingState,
        now_ns: u64,
        floor_distance_mm: f64,
    ) -> f64 {
        let e = (floor_distance_mm - self.stop_distance_mm) / self.linear_width_mm;
        if !e.is_finite() {
            return 0.0;
        }
        let receding = state.closing_rate_mm_s() > CLOSING_RATE_MM_S;
        let u = state
            .forward
            .step(now_ns, e, self.track_integral_s, receding && e > 0.0);
        u.clamp(0.0, 1.0) * self.max_speed_mm_s
    }

    /// The linear law while the arm works (sequential Reach and Grip): both ways around `d_r`,
    /// with the integral of the distance error, so that the target stays at the distance the
    /// arm has its margin at, whichever way it moves.
    pub fn forward_tracking_mm_s(
        &self,
        state: &mut TrackingState,
        now_ns: u64,
        floor_distance_mm: f64,
    ) -> f64 {
        let e = (floor_distance_mm - self.stop_distance_mm) / self.linear_width_mm;
        if !e.is_finite() {
            return 0.0;
        }
        let u = state.forward.step(now_ns, e, self.track_integral_s, true);
        u.clamp(-1.0, 1.0) * self.max_speed_mm_s
    }

    /// Both laws mixed into rim speeds (eq 7.30–7.32): what the platform does while it
    /// approaches the target.
    pub fn approach(
        &self,
        target_column_px: f64,
        reference_column_px: f64,
        floor_distance_mm: f64,
    ) -> WheelSpeeds {
        WheelSpeeds::mix(
            self.forward_mm_s(floor_distance_mm),
            self.turn_mm_s(target_column_px, reference_column_px),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn laws() -> PlatformLaws {
        PlatformLaws::new(&PlatformConfig::default()) // Table 7.2: 500, 100, 160, 160, 80
    }

    #[test]
    fn angular_law_is_proportional_inside_width_and_saturates_on_both_sides() {
        let l = laws();
        // e = 80/160 = 0.5 → |Δw| = 40 mm/s.
        assert!((l.turn_mm_s(400.0, 320.0) + 40.0).abs() < 1e-12);
        assert!((l.turn_mm_s(240.0, 320.0) - 40.0).abs() < 1e-12);
        // Exactly at the edge of the proportional band.
        assert!((l.turn_mm_s(480.0, 320.0) + 80.0).abs() < 1e-12);
        // Saturated at ±Δw_max on both sides (eq 7.31's lower branch carries −Δw_max, the
        // thesis prints +Δw_max: SPEC §5's correction).
        assert_eq!(l.turn_mm_s(639.0, 320.0), -80.0);
        assert_eq!(l.turn_mm_s(0.0, 320.0), 80.0);
        assert_eq!(l.turn_mm_s(320.0, 320.0), 0.0);
    }

    #[test]
    fn a_target_right_of_the_reference_turns_the_robot_right() {
        // Right in the image (C_T > C_r) → Δw < 0 → v_l > v_r → clockwise yaw.
        let w = laws().approach(400.0, 320.0, 500.0);
        assert!(w.left_mm_s > w.right_mm_s);
        assert!(yaw_rate_rad_s(laws().turn_mm_s(400.0, 320.0), 320.0) < 0.0);
        let w = laws().approach(200.0, 320.0, 500.0);
        assert!(w.right_mm_s > w.left_mm_s);
    }

    #[test]
    fn linear_law_stops_at_or_inside_the_stopping_distance_and_saturates() {
        let l = laws();
        assert_eq!(l.forward_mm_s(500.0), 0.0); // e = 0
        assert_eq!(l.forward_mm_s(300.0), 0.0); // e < 0: never reverses
        assert_eq!(l.forward_mm_s(0.0), 0.0);
        assert!((l.forward_mm_s(580.0) - 50.0).abs() < 1e-12); // e = 0.5
        assert!((l.forward_mm_s(660.0) - 100.0).abs() < 1e-12); // e = 1
        assert_eq!(l.forward_mm_s(661.0), 100.0);
        assert_eq!(l.forward_mm_s(5000.0), 100.0);
    }

    #[test]
    fn non_finite_inputs_do_not_move_the_platform() {
        let l = laws();
        assert_eq!(l.turn_mm_s(f64::NAN, 320.0), 0.0);
        assert_eq!(l.turn_mm_s(320.0, f64::INFINITY), 0.0);
        assert_eq!(l.forward_mm_s(f64::NAN), 0.0);
        assert_eq!(l.forward_mm_s(f64::INFINITY), 0.0);
    }

    #[test]
    fn mixing_follows_eq_7_30() {
        let w = WheelSpeeds::mix(60.0, 20.0);
        assert_eq!(w.as_array(), [40.0, 80.0]);
        assert!((yaw_rate_rad_s(20.0, 320.0) - 40.0 / 320.0).abs() < 1e-15);
    }

    #[test]
    fn floor_distance_ignores_height() {
        let d = floor_distance_mm(&Point3::new(300.0, -250.0, 400.0));
        assert!((d - 500.0).abs() < 1e-12);
    }

    /// Closed-loop kinematic check of the turn sign (SPEC §5: "prove it"). A world-fixed
    /// target right of the reference column; the angular law's wheel speeds, integrated with
    /// the shared `DriveGeometry::integrate` for 0.3 s, must bring its re-projected column
    /// closer to the (depth) reference column. The SPEC's literal sign must do the opposite.
    #[test]
    fn turn_brings_a_right_target_toward_the_reference() {
        use crate::reference::{ReferenceColumnModel, target_column_px};
        use momac_types::config::ReferenceColumn;
        use momac_types::geometry::frames::{world_from_arm_point, world_from_vehicle};
        use momac_types::geometry::{ArmMount, DriveGeometry, Pose2, StereoRig};

        let rig = StereoRig::thesis();
        let mount = ArmMount::THESIS_ASSUMED;
        let drive = DriveGeometry::THESIS_ASSUMED;
        let reference = ReferenceColumnModel::new(ReferenceColumn::Depth, 0.0, &rig);
        let l = laws();
        let column_error = |pose: Pose2, world: &Point3<f64>| {
            let arm_from_world = (world_from_vehicle(pose) * mount.vehicle_from_arm()).inverse();
            let p = arm_from_world * world;
            target_column_px(&rig, &p).unwrap() - reference.column_px(&p).unwrap()
        };
        for (right_mm, depth_mm) in [(150.0, 900.0), (60.0, 600.0), (-150.0, 900.0)] {
            // The target in Fm of the robot at the origin (z right), then in the world.
            let start = Pose2::default();
            let world =
                world_from_arm_point(start, &mount, &Point3::new(depth_mm, -100.0, right_mm));
            let e0 = column_error(start, &world);
            assert_eq!(
                e0 > 0.0,
                right_mm > 0.0,
                "a target right of the arm plane is right of C_r"
            );
            let turn_and_measure = |sign: f64| {
                let mut pose = start;
                for _ in 0..5 {
                    let e = column_error(pose, &world);
                    let dw = sign * l.turn_mm_s(e, 0.0);
                    let w = WheelSpeeds::mix(0.0, dw);
                    pose = drive.integrate(pose, w.left_mm_s, w.right_mm_s, 0.06);
                }
                (pose, column_error(pose, &world))
            };
            let (pose, e1) = turn_and_measure(1.0);
            assert!(e1.abs() < 0.8 * e0.abs(), "{right_mm} mm: |{e1}| !< |{e0}|");
            // Right target: clockwise (θ < 0).
            assert_eq!(pose.theta_rad < 0.0, right_mm > 0.0);
            // The SPEC's literal `Δw = +clamp(e)·Δw_max` with `v_r = v + Δw` turns away.
            let (_, e_literal) = turn_and_measure(-1.0);
            assert!(
                e_literal.abs() > e0.abs(),
                "{right_mm} mm: literal sign |{e_literal}| !> |{e0}|"
            );
        }
    }

    proptest! {
        /// The angular law is bounded by Δw_max and odd about the reference column.
        #[test]
        fn angular_law_is_bounded_and_odd(c_r in -1000.0f64..2000.0, delta in -5000.0f64..5000.0) {
            let l = laws();
            let right = l.turn_mm_s(c_r + delta, c_r);
            let left = l.turn_mm_s(c_r - delta, c_r);
            prop_assert!(right.abs() <= 80.0 + 1e-12);
            prop_assert!((right + left).abs() < 1e-9, "{right} vs {left}");
            // And it always turns toward the target (or not at all).
            prop_assert!(right * delta <= 0.0);
        }

        /// The linear law is bounded to [0, w_max] and monotone non-decreasing in distance.
        #[test]
        fn linear_law_is_bounded_and_monotone(d in -1000.0f64..10_000.0, dd in 0.0f64..1000.0) {
            let l = laws();
            let v = l.forward_mm_s(d);
            prop_assert!((0.0..=100.0).contains(&v));
            prop_assert!(l.forward_mm_s(d + dd) >= v);
        }

        /// Mixing: the mean of the wheels is the forward speed, half their difference the turn.
        #[test]
        fn mixing_is_invertible(v in -200.0f64..200.0, dw in -100.0f64..100.0) {
            let w = WheelSpeeds::mix(v, dw);
            prop_assert!((0.5 * (w.left_mm_s + w.right_mm_s) - v).abs() < 1e-9);
            prop_assert!((0.5 * (w.right_mm_s - w.left_mm_s) - dw).abs() < 1e-9);
        }
    }
}
