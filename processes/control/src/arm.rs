//! The manipulator's references (thesis §3.4.3, §7.4, SPEC §6): a target in `Fm` becomes two
//! joint references in potentiometer counts and three servo pulses.
//!
//! The chain is: target in `Fm` → arm-plane coordinates (`x` forward, `y` up; the plane is
//! `z = d2`, the lateral offset is left to the platform's angular law) → inverse kinematics
//! (the shared [`ArmGeometry::inverse`], eq 7.37–7.39 corrected) → ADC counts (the shared
//! [`PotCalibration::counts`], the inverse of eq 6.10–6.11). Every failure along it is a
//! [`ReachError`], which the controller turns into the `OUT_OF_REACH` flag: never a NaN.

use momac_types::config::{FingerPulses, RobotConfig, ServoRange};
use momac_types::geometry::{ArmGeometry, JointAngles, OutOfReach, PotCalibration};
use nalgebra::Point3;
use std::f64::consts::FRAC_PI_2;

/// A target in the arm's working plane, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneTarget {
    /// Forward (`Fm` x), mm.
    pub x_mm: f64,
    /// Up (`Fm` y), mm.
    pub y_mm: f64,
    /// How far the target lies to the right of the arm plane (`z − d2`), mm: the planar arm
    /// cannot take it up, the platform's turn must.
    pub lateral_mm: f64,
}

/// Why a target cannot be turned into joint references.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ReachError {
    /// The target's plane projection is outside the annulus the two links reach.
    #[error("control(arm): {0}")]
    OutOfReach(#[from] OutOfReach),
    /// IK solved, but a joint angle lies outside the potentiometer's 0..=1023 counts.
    #[error(
        "control(arm): link {link} angle {angle_rad:.4} rad is outside the potentiometer's ADC range"
    )]
    OutsideAdcRange {
        /// Which link, 1 or 2.
        link: u8,
        /// The angle IK asked for, rad.
        angle_rad: f64,
    },
}

/// A reachable target's joint references.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTarget {
    /// The IK solution, rad.
    pub angles: JointAngles,
    /// The same as potentiometer references, ADC counts (link 1, link 2).
    pub counts: [u16; 2],
}

/// How the gripper should meet the target (§3.4.3, fig 3.6).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GripShape {
    /// A compact blob: the gripper stays parallel to the floor (eq 3.45).
    Compact,
    /// An elongated blob: the gripper points down, vertical (eq 3.44).
    Elongated,
}

impl GripShape {
    /// The gripper's absolute pitch `θ1 + θ2 + θ3` in the arm plane for this shape, rad:
    /// 0 (horizontal) or −π/2 (pointing down). SPEC §6 states eq 3.43–3.45 this way; the
    /// thesis's own angle bookkeeping there measures `θ2`, `θ3` as inner angles of the
    /// trapezoid, the sum form is what it means in our joint convention.
    pub fn absolute_pitch_rad(self) -> f64 {
        match self {
            GripShape::Compact => 0.0,
            GripShape::Elongated => -FRAC_PI_2,
        }
    }
}

/// Turns targets in `Fm` into joint references and servo pulses for one robot.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmSolver {
    geometry: ArmGeometry,
    pots: [PotCalibration; 2],
    plane_offset_mm: f64,
    pitch_servo: ServoRange,
    roll_servo: ServoRange,
    fingers: FingerPulses,
}

impl ArmSolver {
    /// The solver of a (validated) robot.
    pub fn new(robot: &RobotConfig) -> Self {
        Self {
            geometry: robot.arm(),
            pots: robot.pots(),
            plane_offset_mm: robot.mount().plane_offset_mm,
            pitch_servo: robot.pitch_servo(),
            roll_servo: robot.roll_servo(),
            fingers: robot.fingers(),
        }
    }

    /// The link lengths.
    pub fn geometry(&self) -> &ArmGeometry {
        &self.geometry
    }

    /// A target of `Fm` in the arm plane (`x` forward, `y` up) and its offset from it.
    pub fn plane_target(&self, target_arm_mm: &Point3<f64>) -> PlaneTarget {
        PlaneTarget {
            x_mm: target_arm_mm.x,
            y_mm: target_arm_mm.y,
            lateral_mm: target_arm_mm.z - self.plane_offset_mm,
        }
    }

    /// Joint references that put the wrist on the target's projection onto the arm plane:
    /// IK (eq 7.37–7.39 corrected) then the inverse calibration (eq 6.10–6.11).
    pub fn solve(&self, target_arm_mm: &Point3<f64>) -> Result<JointTarget, ReachError> {
        let t = self.plane_target(target_arm_mm);
        let angles = self.geometry.inverse(t.x_mm, t.y_mm)?;
        let c1 = self.pots[0]
            .counts(angles.theta1_rad)
            .ok_or(ReachError::OutsideAdcRange {
                link: 1,
                angle_rad: angles.theta1_rad,
            })?;
        let c2 = self.pots[1]
            .counts(angles.theta2_rad)
            .ok_or(ReachError::OutsideAdcRange {
                link: 2,
                angle_rad: angles.theta2_rad,
            })?;
        Ok(JointTarget {
            angles,
            counts: [c1, c2],
        })
    }

    /// The joint angles potentiometer readings (or references) stand for, rad (eq 6.10–6.11).
    pub fn angles_from_counts(&self, counts: [u16; 2]) -> JointAngles {
        JointAngles {
            theta1_rad: self.pots[0].angle_rad(counts[0] as f64),
            theta2_rad: self.pots[1].angle_rad(counts[1] as f64),
        }
    }

    /// Where the wrist is, in `Fm`, for joint readings in counts: forward kinematics in the
    /// arm plane `z = d2`, mm.
    pub fn wrist_from_counts(&self, counts: [u16; 2]) -> Point3<f64> {
        let (x, y) = self.geometry.forward(self.angles_from_counts(counts));
        Point3::new(x, y, self.plane_offset_mm)
    }

    /// The pitch servo's own angle `θ3` that gives the absolute pitch of `shape` with the arm
    /// at `angles`: `θ3 = pitch − θ1 − θ2`, rad (eq 3.43–3.45, SPEC §6).
    pub fn wrist_pitch_rad(&self, angles: JointAngles, shape: GripShape) -> f64 {
        shape.absolute_pitch_rad() - angles.theta1_rad - angles.theta2_rad
    }

    /// The three gripper servo pulses `[pitch, roll, finger]`, µs.
    ///
    /// Pitch from [`ArmSolver::wrist_pitch_rad`]; roll follows the blob's image orientation
    /// (eq 3.47) for an elongated target and is neutral (0) for a compact one, whose
    /// orientation is noise; both are clamped to the servo's range by
    /// [`ServoRange::pulse_us`] (a pitch the servo cannot reach is the nearest it can).
    /// Fingers from [`FingerPulses`].
    pub fn servo_pulses_us(
        &self,
        angles: JointAngles,
        shape: GripShape,
        orientation_rad: f64,
        fingers_closed: bool,
    ) -> [u16; 3] {
        let roll = match shape {
            GripShape::Elongated => orientation_rad,
            GripShape::Compact => 0.0,
        };
        [
            self.pitch_servo
                .pulse_us(self.wrist_pitch_rad(angles, shape)),
            self.roll_servo.pulse_us(roll),
            self.finger_pulse_us(fingers_closed),
        ]
    }

    /// The finger servo pulse, µs.
    pub fn finger_pulse_us(&self, closed: bool) -> u16 {
        if closed {
            self.fingers.closed_us
        } else {
            self.fingers.open_us
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::geometry::ArmMount;
    use proptest::prelude::*;

    fn solver() -> ArmSolver {
        ArmSolver::new(&RobotConfig::default())
    }

    /// The wrist displacement half an ADC count on each joint can cause at `rho` mm from the
    /// base: link 1 swings the whole arm (ρ), link 2 only itself (l2).
    fn quantisation_bound_mm(rho: f64) -> f64 {
        let r = RobotConfig::default();
        0.5 * (r.pots()[0].rad_per_count.abs() * rho
            + r.pots()[1].rad_per_count.abs() * r.arm().l2_mm)
    }

    #[test]
    fn target_to_counts_and_back_lands_on_the_target() {
        let s = solver();
        // The stand target at the stopping distance, and a few more in front of the robot.
        for p in [
            Point3::new(500.0, -100.0, 0.0),
            Point3::new(420.0, 50.0, 0.0),
            Point3::new(300.0, -200.0, 0.0),
            Point3::new(150.0, 100.0, 0.0),
        ] {
            let j = s.solve(&p).unwrap();
            let wrist = s.wrist_from_counts(j.counts);
            let err = (wrist - p).norm();
            let bound = quantisation_bound_mm(p.x.hypot(p.y));
            assert!(err <= bound, "{p}: {err} mm > {bound} mm");
        }
    }

    #[test]
    fn far_and_too_close_targets_are_out_of_reach() {
        let s = solver();
        assert!(matches!(
            s.solve(&Point3::new(1500.0, -100.0, 0.0)),
            Err(ReachError::OutOfReach(_))
        ));
        assert!(matches!(
            s.solve(&Point3::new(20.0, 0.0, 0.0)),
            Err(ReachError::OutOfReach(_))
        ));
        assert!(s.solve(&Point3::new(f64::NAN, 0.0, 0.0)).is_err());
    }

    #[test]
    fn angles_the_potentiometer_cannot_read_are_flagged() {
        // Nearly stretched out behind and a little below the base: IK gives θ1 ≈ −2.83 rad,
        // below eq 6.10's −2.633 rad at 0 counts.
        let s = solver();
        let err = s.solve(&Point3::new(-534.0, -76.0, 0.0)).unwrap_err();
        assert!(
            matches!(err, ReachError::OutsideAdcRange { link: 1, .. }),
            "{err:?}"
        );
    }

    #[test]
    fn lateral_offset_is_reported_not_reached() {
        let mount = ArmMount {
            plane_offset_mm: 20.0,
            ..RobotConfig::default().mount()
        };
        let robot = RobotConfig::default().with_mount(mount).unwrap();
        let s = ArmSolver::new(&robot);
        let t = s.plane_target(&Point3::new(400.0, -50.0, 35.0));
        assert_eq!((t.x_mm, t.y_mm, t.lateral_mm), (400.0, -50.0, 15.0));
        let wrist = s.wrist_from_counts(s.solve(&Point3::new(400.0, -50.0, 35.0)).unwrap().counts);
        assert_eq!(wrist.z, 20.0);
    }

    #[test]
    fn wrist_pitch_is_horizontal_for_compact_and_vertical_for_elongated() {
        let s = solver();
        let j = s.solve(&Point3::new(480.0, -100.0, 0.0)).unwrap();
        let q = j.angles;
        let compact = s.wrist_pitch_rad(q, GripShape::Compact);
        let elongated = s.wrist_pitch_rad(q, GripShape::Elongated);
        assert!((q.theta1_rad + q.theta2_rad + compact).abs() < 1e-12);
        assert!((q.theta1_rad + q.theta2_rad + elongated + FRAC_PI_2).abs() < 1e-12);
        // The servo pulses differ by a quarter turn of a 180°-over-1000-µs servo: 500 µs.
        let pc = s.servo_pulses_us(q, GripShape::Compact, 0.3, false);
        let pe = s.servo_pulses_us(q, GripShape::Elongated, 0.3, false);
        assert_eq!(pc[0] as i32 - pe[0] as i32, 500, "{pc:?} vs {pe:?}");
        // Roll follows the orientation only for an elongated target.
        assert_eq!(pc[1], 1500);
        assert_eq!(pe[1], ServoRange::HOBBY_180.pulse_us(0.3));
    }

    #[test]
    fn finger_pulses_come_from_config() {
        let s = solver();
        assert_eq!(s.finger_pulse_us(false), 1000);
        assert_eq!(s.finger_pulse_us(true), 2000);
        let q = JointAngles {
            theta1_rad: 0.0,
            theta2_rad: 0.0,
        };
        assert_eq!(s.servo_pulses_us(q, GripShape::Compact, 0.0, true)[2], 2000);
    }

    #[test]
    fn wild_orientation_stays_a_valid_pulse() {
        let s = solver();
        let q = JointAngles {
            theta1_rad: 0.4,
            theta2_rad: -1.0,
        };
        for o in [f64::NAN, 10.0, -10.0] {
            let p = s.servo_pulses_us(q, GripShape::Elongated, o, false);
            assert!(p.iter().all(|p| (1000..=2000).contains(p)), "{p:?}");
        }
    }

    proptest! {
        /// Anywhere the arm reaches in front of the robot, counts → FK lands on the target
        /// within ADC quantisation.
        #[test]
        fn ik_counts_fk_round_trip(rho in 60.0f64..549.0, phi in -1.4f64..1.4) {
            let s = solver();
            let p = Point3::new(rho * phi.cos(), rho * phi.sin(), 0.0);
            let j = s.solve(&p).unwrap();
            let err = (s.wrist_from_counts(j.counts) - p).norm();
            prop_assert!(err <= quantisation_bound_mm(rho) + 1e-9, "{p}: {err}");
        }

        /// Outside the reach it is always an error, never a panic or NaN counts.
        #[test]
        fn beyond_reach_is_an_error(rho in 551.0f64..5000.0, phi in -3.1f64..3.1, z in -500.0f64..500.0) {
            let p = Point3::new(rho * phi.cos(), rho * phi.sin(), z);
            prop_assert!(solver().solve(&p).is_err());
        }
    }
}
