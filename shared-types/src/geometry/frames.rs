//! Where the manipulator base sits on the vehicle (SPEC §2): the chain world `F0` → vehicle
//! `Fv` → manipulator base `Fm` used by the simulator, the camera renderer and the recorder.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::drive::Pose2;

/// The manipulator base on the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmMount {
    /// First joint axis ahead of the mid-axle point, mm.
    pub forward_mm: f64,
    /// First joint axis above the floor, mm.
    pub height_mm: f64,
    /// Lateral offset of the arm plane in `Fm` (z, to the right), mm: the `d2` of the thesis.
    pub plane_offset_mm: f64,
}

impl ArmMount {
    /// SPEC §1's assumed default: 150 mm ahead of the axle, 250 mm above the floor, arm plane
    /// through the base.
    pub const THESIS_ASSUMED: Self = Self {
        forward_mm: 150.0,
        height_mm: 250.0,
        plane_offset_mm: 0.0,
    };

    /// `Fm` in `Fv`: `Fm` is x forward, y up, z right; `Fv` is x forward, y left, z up.
    pub fn vehicle_from_arm(&self) -> Isometry3<f64> {
        // Columns: Fm's axes expressed in Fv.
        let r = Matrix3::from_columns(&[
            Vector3::new(1.0, 0.0, 0.0),  // x_m = forward = x_v
            Vector3::new(0.0, 0.0, 1.0),  // y_m = up = z_v
            Vector3::new(0.0, -1.0, 0.0), // z_m = right = −y_v
        ]);
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        Isometry3::from_parts(
            Translation3::new(self.forward_mm, 0.0, self.height_mm),
            rotation,
        )
    }
}

/// `Fv` in `F0` for a floor pose.
pub fn world_from_vehicle(pose: Pose2) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(pose.x_mm, pose.y_mm, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pose.theta_rad),
    )
}

/// A point in the manipulator frame of a robot at `pose`, in the world frame.
pub fn world_from_arm_point(pose: Pose2, mount: &ArmMount, p_arm: &Point3<f64>) -> Point3<f64> {
    world_from_vehicle(pose) * (mount.vehicle_from_arm() * p_arm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn arm_axes_land_on_vehicle_axes() {
        let iso = ArmMount::THESIS_ASSUMED.vehicle_from_arm();
        assert_relative_eq!(
            iso * Point3::origin(),
            Point3::new(150.0, 0.0, 250.0),
            epsilon = 1e-9
        );
        assert_relative_eq!(
            iso * Point3::new(100.0, 0.0, 0.0),
            Point3::new(250.0, 0.0, 250.0),
            epsilon = 1e-9
        );
        assert_relative_eq!(
            iso * Point3::new(0.0, 100.0, 0.0),
            Point3::new(150.0, 0.0, 350.0),
            epsilon = 1e-9
        );
        assert_relative_eq!(
            iso * Point3::new(0.0, 0.0, 100.0),
            Point3::new(150.0, -100.0, 250.0),
            epsilon = 1e-9
        );
    }

    #[test]
    fn floor_is_the_arm_xz_plane_at_minus_height() {
        let m = ArmMount::THESIS_ASSUMED;
        let p = world_from_arm_point(Pose2::default(), &m, &Point3::new(300.0, -250.0, 40.0));
        assert!(p.z.abs() < 1e-12);
    }

    #[test]
    fn turned_robot_points_its_arm_along_its_heading() {
        let pose = Pose2 {
            x_mm: 1000.0,
            y_mm: 500.0,
            theta_rad: std::f64::consts::FRAC_PI_2,
        };
        let p = world_from_arm_point(pose, &ArmMount::THESIS_ASSUMED, &Point3::origin());
        assert_relative_eq!(p, Point3::new(1000.0, 650.0, 250.0), epsilon = 1e-9);
    }
}
