//! Differential-drive kinematics (thesis §3.3, eq 3.10–3.15 and 3.27, corrected per SPEC §5):
//! body velocities from rim speeds, the exact arc integration (eq 3.14–3.15 with the sign of
//! 3.15 corrected) used for simulation, and dead reckoning (§3.3.2).

/// Wheel and axle geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveGeometry {
    /// Driven wheel radius, mm.
    pub wheel_radius_mm: f64,
    /// Distance between the two driven wheels' contact points, mm (`b`).
    pub track_width_mm: f64,
}

impl DriveGeometry {
    /// SPEC §1's assumed default: `r_w = 50 mm`, `b = 320 mm`.
    pub const THESIS_ASSUMED: Self = Self {
        wheel_radius_mm: 50.0,
        track_width_mm: 320.0,
    };

    /// Forward speed `v = ½(v_r + v_l)` (mm/s) and yaw rate `θ' = (v_r − v_l)/b` (rad/s) from
    /// the left and right rim speeds (mm/s).
    pub fn body_velocity(&self, v_left_mm_s: f64, v_right_mm_s: f64) -> (f64, f64) {
        (
            0.5 * (v_right_mm_s + v_left_mm_s),
            (v_right_mm_s - v_left_mm_s) / self.track_width_mm,
        )
    }

    /// Rim speed (mm/s) of a wheel turning at `omega_rad_s`.
    pub fn rim_speed_mm_s(&self, omega_rad_s: f64) -> f64 {
        omega_rad_s * self.wheel_radius_mm
    }

    /// Wheel angular speed (rad/s) for a rim speed (mm/s).
    pub fn wheel_rad_s(&self, rim_mm_s: f64) -> f64 {
        rim_mm_s / self.wheel_radius_mm
    }

    /// Integrates a pose exactly over `dt_s` of constant rim speeds.
    ///
    /// SPEC §5: on an arc of radius `R = b(v_r+v_l)/(2(v_r−v_l))`,
    /// `x = x0 + R(sin θ − sin θ0)`, `y = y0 − R(cos θ − cos θ0)` (the thesis prints `+` in the
    /// last one). Written here in the equivalent chord form
    /// `Δ = v·dt·sinc(Δθ/2)` along `θ0 + Δθ/2`, which has no division by `v_r − v_l` and so
    /// needs no separate straight-line branch.
    pub fn integrate(&self, pose: Pose2, v_left_mm_s: f64, v_right_mm_s: f64, dt_s: f64) -> Pose2 {
        let (v, omega) = self.body_velocity(v_left_mm_s, v_right_mm_s);
        let dtheta = omega * dt_s;
        let half = 0.5 * dtheta;
        let sinc = if half.abs() < 1e-6 {
            1.0 - half * half / 6.0
        } else {
            half.sin() / half
        };
        let chord = v * dt_s * sinc;
        let heading = pose.theta_rad + half;
        Pose2 {
            x_mm: pose.x_mm + chord * heading.cos(),
            y_mm: pose.y_mm + chord * heading.sin(),
            theta_rad: pose.theta_rad + dtheta,
        }
    }
}

/// Dead reckoning (thesis §3.3.2): the pose from a stream of timestamped wheel rim speeds,
/// each held constant until the next sample (zero-order hold) and integrated exactly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeadReckoning {
    geometry: DriveGeometry,
    pose: Pose2,
    last: Option<(u64, f64, f64)>,
}

impl DeadReckoning {
    /// Starts at `pose`.
    pub fn new(geometry: DriveGeometry, pose: Pose2) -> Self {
        Self {
            geometry,
            pose,
            last: None,
        }
    }

    /// Adds a measurement of the rim speeds (mm/s) at monotonic time `t_ns`; the previous
    /// speeds are integrated up to `t_ns`. Samples that go back in time are ignored (they
    /// carry no interval to integrate) and reported as `false`.
    pub fn update(&mut self, t_ns: u64, v_left_mm_s: f64, v_right_mm_s: f64) -> bool {
        if let Some((t0, vl, vr)) = self.last {
            let Some(dt_ns) = t_ns.checked_sub(t0) else {
                return false;
            };
            self.pose = self
                .geometry
                .integrate(self.pose, vl, vr, dt_ns as f64 * 1e-9);
        }
        if v_left_mm_s.is_finite() && v_right_mm_s.is_finite() {
            self.last = Some((t_ns, v_left_mm_s, v_right_mm_s));
        } else {
            // A non-finite speed is no measurement: hold still rather than poison the pose.
            self.last = Some((t_ns, 0.0, 0.0));
        }
        true
    }

    /// The pose at the last update.
    pub fn pose(&self) -> Pose2 {
        self.pose
    }
}

/// A planar pose on the floor (`F0`): position of the mid-axle point and heading.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2 {
    /// x in the world frame, mm.
    pub x_mm: f64,
    /// y in the world frame, mm.
    pub y_mm: f64,
    /// Heading from the world x axis, counter-clockwise, rad (not wrapped).
    pub theta_rad: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const DRIVE: DriveGeometry = DriveGeometry::THESIS_ASSUMED;

    /// SPEC §5's arc formula, written out literally, to check the chord form against.
    fn arc_formula(p: Pose2, vl: f64, vr: f64, dt: f64) -> Pose2 {
        let b = DRIVE.track_width_mm;
        let r = b * (vr + vl) / (2.0 * (vr - vl));
        let theta = p.theta_rad + (vr - vl) / b * dt;
        Pose2 {
            x_mm: p.x_mm + r * (theta.sin() - p.theta_rad.sin()),
            y_mm: p.y_mm - r * (theta.cos() - p.theta_rad.cos()),
            theta_rad: theta,
        }
    }

    proptest! {
        #[test]
        fn chord_form_equals_spec_arc_formula(
            vl in -200.0f64..200.0, dv in prop_oneof![-300.0f64..-1.0, 1.0f64..300.0],
            theta0 in -4.0f64..4.0, dt in 0.001f64..5.0,
        ) {
            let p0 = Pose2 { x_mm: 12.0, y_mm: -7.0, theta_rad: theta0 };
            let a = DRIVE.integrate(p0, vl, vl + dv, dt);
            let b = arc_formula(p0, vl, vl + dv, dt);
            prop_assert!((a.x_mm - b.x_mm).abs() < 1e-6 && (a.y_mm - b.y_mm).abs() < 1e-6);
            prop_assert!((a.theta_rad - b.theta_rad).abs() < 1e-12);
        }

        /// Exact integration does not depend on the step size for constant wheel speeds.
        #[test]
        fn one_step_equals_many_steps(vl in -200.0f64..200.0, vr in -200.0f64..200.0) {
            let p0 = Pose2::default();
            let once = DRIVE.integrate(p0, vl, vr, 2.0);
            let mut many = p0;
            for _ in 0..1000 {
                many = DRIVE.integrate(many, vl, vr, 0.002);
            }
            prop_assert!((once.x_mm - many.x_mm).abs() < 1e-6);
            prop_assert!((once.y_mm - many.y_mm).abs() < 1e-6);
        }
    }

    #[test]
    fn dead_reckoning_matches_one_exact_step_per_constant_segment() {
        let mut dr = DeadReckoning::new(DRIVE, Pose2::default());
        assert!(dr.update(0, 100.0, 120.0));
        assert!(dr.update(1_000_000_000, -50.0, 50.0));
        assert!(dr.update(1_500_000_000, 0.0, 0.0));
        let p1 = DRIVE.integrate(Pose2::default(), 100.0, 120.0, 1.0);
        let p2 = DRIVE.integrate(p1, -50.0, 50.0, 0.5);
        assert_eq!(dr.pose(), p2);
        // Back in time: ignored, pose unchanged.
        assert!(!dr.update(1_000_000_000, 500.0, 500.0));
        assert_eq!(dr.pose(), p2);
        // A NaN speed holds still.
        assert!(dr.update(2_000_000_000, f64::NAN, 1.0));
        assert!(dr.update(3_000_000_000, 0.0, 0.0));
        assert_eq!(dr.pose(), p2);
    }

    #[test]
    fn straight_line_when_speeds_equal() {
        let p = DRIVE.integrate(
            Pose2 {
                theta_rad: 0.5,
                ..Pose2::default()
            },
            100.0,
            100.0,
            2.0,
        );
        assert!((p.x_mm - 200.0 * 0.5f64.cos()).abs() < 1e-9);
        assert!((p.y_mm - 200.0 * 0.5f64.sin()).abs() < 1e-9);
        assert_eq!(p.theta_rad, 0.5);
    }

    #[test]
    fn faster_right_wheel_turns_left() {
        // θ' = (v_r − v_l)/b > 0: counter-clockwise, towards +y.
        let p = DRIVE.integrate(Pose2::default(), 50.0, 100.0, 1.0);
        assert!(p.theta_rad > 0.0 && p.y_mm > 0.0);
    }

    #[test]
    fn spin_in_place_keeps_position() {
        let p = DRIVE.integrate(Pose2::default(), -80.0, 80.0, 3.0);
        assert!(p.x_mm.abs() < 1e-9 && p.y_mm.abs() < 1e-9);
        assert!((p.theta_rad - 160.0 * 3.0 / 320.0).abs() < 1e-12);
    }
}
