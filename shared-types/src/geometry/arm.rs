//! Planar 2-link arm kinematics (thesis §3.4, eq 7.37–7.39 corrected per SPEC §6) and the
//! potentiometer calibration lines (eq 6.10–6.11).
//!
//! The arm works in the vertical x–y plane of `Fm` (x forward, y up). Joint angles: `θ1` of
//! link 1 from the x axis, `θ2` of link 2 relative to link 1, counter-clockwise positive seen
//! from +z; the elbow configuration is the thesis's (Table 6.1: `θ2` negative, elbow up).

/// Link lengths of the planar arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmGeometry {
    /// Shoulder to elbow, mm.
    pub l1_mm: f64,
    /// Elbow to wrist (the gripper's pitch axis), mm.
    pub l2_mm: f64,
}

/// The two arm joint angles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointAngles {
    /// Link 1 from the forward axis, rad.
    pub theta1_rad: f64,
    /// Link 2 relative to link 1, rad.
    pub theta2_rad: f64,
}

/// The point is outside the annulus `|l1 − l2| ≤ ρ ≤ l1 + l2` the arm can reach.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("({x_mm:.1}, {y_mm:.1}) mm is out of reach (cos θ2 would be {cos_theta2:.4})")]
pub struct OutOfReach {
    /// Requested x in the arm plane, mm.
    pub x_mm: f64,
    /// Requested y in the arm plane, mm.
    pub y_mm: f64,
    /// The `D` of eq 7.38, outside [−1, 1] (or NaN for non-finite input).
    pub cos_theta2: f64,
}

impl ArmGeometry {
    /// SPEC §1's assumed default robot: `l1 = 300 mm`, `l2 = 250 mm`.
    pub const THESIS_ASSUMED: Self = Self {
        l1_mm: 300.0,
        l2_mm: 250.0,
    };

    /// The farthest reach, mm.
    pub fn reach_mm(&self) -> f64 {
        self.l1_mm + self.l2_mm
    }

    /// Forward kinematics: the wrist position `(x, y)` in the arm plane, mm.
    pub fn forward(&self, q: JointAngles) -> (f64, f64) {
        let t12 = q.theta1_rad + q.theta2_rad;
        (
            self.l1_mm * q.theta1_rad.cos() + self.l2_mm * t12.cos(),
            self.l1_mm * q.theta1_rad.sin() + self.l2_mm * t12.sin(),
        )
    }

    /// Inverse kinematics, eq 7.37–7.39 as corrected by SPEC §6 (the thesis drops the 2 of the
    /// law of cosines): `D = (x² + y² − l1² − l2²)/(2·l1·l2)`, `θ2 = −acos D`,
    /// `θ1 = atan2(y, x) − atan2(l2 sin θ2, l1 + l2 cos θ2)`.
    ///
    /// `|D| > 1` is [`OutOfReach`]; `D` within 1e-12 of ±1 is clamped so that a point on the
    /// boundary (arm straight or folded) still solves.
    pub fn inverse(&self, x_mm: f64, y_mm: f64) -> Result<JointAngles, OutOfReach> {
        let (l1, l2) = (self.l1_mm, self.l2_mm);
        let d = (x_mm * x_mm + y_mm * y_mm - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
        if d.is_nan() || d.abs() > 1.0 + 1e-12 {
            return Err(OutOfReach {
                x_mm,
                y_mm,
                cos_theta2: d,
            });
        }
        let theta2 = -d.clamp(-1.0, 1.0).acos();
        let theta1 = y_mm.atan2(x_mm) - (l2 * theta2.sin()).atan2(l1 + l2 * theta2.cos());
        Ok(JointAngles {
            theta1_rad: wrap_pi(theta1),
            theta2_rad: theta2,
        })
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

/// A potentiometer's calibration line (eq 6.10–6.11): `θ = rad_per_count · V + offset_rad`,
/// V in counts of the 10-bit ADC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PotCalibration {
    /// Slope, rad per ADC count.
    pub rad_per_count: f64,
    /// Angle at 0 counts, rad.
    pub offset_rad: f64,
}

/// Full scale of the 10-bit ADC, counts.
pub const ADC_MAX_COUNTS: u16 = 1023;

impl PotCalibration {
    /// Eq 6.10, link 1: `θ1 = 0.0087·V − 2.6331`.
    pub const THESIS_LINK1: Self = Self {
        rad_per_count: 0.0087,
        offset_rad: -2.6331,
    };
    /// Eq 6.11, link 2: `θ2 = 0.0044·V − 3.3175`.
    pub const THESIS_LINK2: Self = Self {
        rad_per_count: 0.0044,
        offset_rad: -3.3175,
    };

    /// The angle a reading stands for, rad.
    pub fn angle_rad(&self, counts: f64) -> f64 {
        self.rad_per_count * counts + self.offset_rad
    }

    /// The exact (fractional) reading of an angle, counts.
    pub fn counts_exact(&self, angle_rad: f64) -> f64 {
        (angle_rad - self.offset_rad) / self.rad_per_count
    }

    /// The ADC reading that stands for an angle, rounded; `None` when it falls outside
    /// `0..=1023` (the joint cannot be commanded there).
    pub fn counts(&self, angle_rad: f64) -> Option<u16> {
        let c = self.counts_exact(angle_rad).round();
        (0.0..=ADC_MAX_COUNTS as f64)
            .contains(&c)
            .then_some(c as u16)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    const ARM: ArmGeometry = ArmGeometry::THESIS_ASSUMED;

    proptest! {
        /// FK∘IK is the identity over the whole reachable annulus (< 1e-6 mm).
        #[test]
        fn fk_inverts_ik_over_the_reachable_workspace(
            rho in 50.0f64..550.0, phi in -PI..PI,
        ) {
            let (x, y) = (rho * phi.cos(), rho * phi.sin());
            let q = ARM.inverse(x, y).unwrap();
            let (fx, fy) = ARM.forward(q);
            prop_assert!((fx - x).hypot(fy - y) < 1e-6, "({x}, {y}) -> ({fx}, {fy})");
            prop_assert!(q.theta2_rad <= 0.0);
        }

        /// IK∘FK recovers elbow-up joint angles.
        #[test]
        fn ik_inverts_fk_for_elbow_up_angles(t1 in -3.0f64..3.0, t2 in -3.1f64..-0.01) {
            let q = JointAngles { theta1_rad: t1, theta2_rad: t2 };
            let (x, y) = ARM.forward(q);
            let back = ARM.inverse(x, y).unwrap();
            prop_assert!((wrap_pi(back.theta1_rad - t1)).abs() < 1e-7);
            prop_assert!((back.theta2_rad - t2).abs() < 1e-7);
        }

        /// Outside the annulus is flagged, never NaN.
        #[test]
        fn out_of_reach_is_flagged(rho in 550.001f64..5000.0, phi in -PI..PI) {
            let err = ARM.inverse(rho * phi.cos(), rho * phi.sin()).unwrap_err();
            prop_assert!(err.cos_theta2 > 1.0);
        }
    }

    #[test]
    fn too_close_and_non_finite_are_out_of_reach() {
        // Inside the inner radius |l1 − l2| = 50 mm.
        assert!(ARM.inverse(10.0, 0.0).is_err());
        assert!(ARM.inverse(f64::NAN, 0.0).is_err());
        assert!(ARM.inverse(f64::INFINITY, 0.0).is_err());
    }

    #[test]
    fn boundary_points_solve() {
        let q = ARM.inverse(550.0, 0.0).unwrap();
        assert!(q.theta1_rad.abs() < 1e-6 && q.theta2_rad.abs() < 1e-6);
        let q = ARM.inverse(0.0, 50.0).unwrap();
        assert!((q.theta2_rad + PI).abs() < 1e-6);
    }

    #[test]
    fn elbow_is_up_for_a_point_ahead() {
        // θ2 < 0 with the target ahead and level: link 1 rises above the line to the target.
        let q = ARM.inverse(400.0, 0.0).unwrap();
        assert!(q.theta2_rad < 0.0 && q.theta1_rad > 0.0);
    }

    /// Eq 6.11 reproduces Table 6.1's link-2 column within ±0.015 rad. (Table 6.1's link-1
    /// column does not fit eq 6.10, a thesis inconsistency; SPEC §6 says not to test it.)
    #[test]
    fn eq_6_11_matches_table_6_1_link_2() {
        let table = [
            (-3.0 * PI / 4.0, 220.0),
            (-2.0 * PI / 3.0, 280.0),
            (-PI / 2.0, 400.0),
        ];
        for (angle, counts) in table {
            let model = PotCalibration::THESIS_LINK2.angle_rad(counts);
            assert!(
                (model - angle).abs() <= 0.015,
                "{counts} counts: {model} vs {angle}"
            );
        }
    }

    #[test]
    fn counts_round_trip_and_range() {
        let cal = PotCalibration::THESIS_LINK1;
        for c in [0u16, 1, 302, 511, 1023] {
            assert_eq!(cal.counts(cal.angle_rad(c as f64)), Some(c));
        }
        assert_eq!(cal.counts(cal.angle_rad(-1.0)), None);
        assert_eq!(cal.counts(cal.angle_rad(1024.0)), None);
        assert_eq!(cal.counts(f64::NAN), None);
    }

    #[test]
    fn wrap_pi_stays_in_range() {
        for a in [-10.0, -PI, -1.0, 0.0, 1.0, PI, 7.0, 100.0] {
            let w = wrap_pi(a);
            assert!(w > -PI - 1e-12 && w <= PI + 1e-12);
            assert!(
                ((w - a) / std::f64::consts::TAU).fract().abs() < 1e-9
                    || (1.0 - ((w - a) / std::f64::consts::TAU).fract().abs()) < 1e-9
            );
        }
    }
}
