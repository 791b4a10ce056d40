//! The calibrated stereo rig (SPEC §3, thesis Table 7.1) and the left camera's pose on the arm
//! base (eq 7.22).

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::camera::{Camera, Distortion};

/// Two calibrated cameras and how they sit relative to each other and to the arm base.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoRig {
    /// The left camera (frame `FL`, the reference frame of triangulation).
    pub left: Camera,
    /// The right camera (frame `FR`).
    pub right: Camera,
    /// Bouguet's stereo extrinsics, right from left: `X_R = R·X_L + T` (mm).
    pub right_from_left: Isometry3<f64>,
    /// Eq 7.22: the left camera frame `FL` expressed in the manipulator base frame `Fm`,
    /// `mP = mHL · LP` (mm).
    pub arm_from_left: Isometry3<f64>,
}

/// Eq 7.22's `mHL`: `Fm` is x forward, y up, z right; `FL` is x right, y down, z forward.
pub const THESIS_ARM_FROM_LEFT: [[f64; 4]; 4] = [
    [0.0, 0.0, 1.0, 82.0],
    [0.0, -1.0, 0.0, -70.0],
    [1.0, 0.0, 0.0, -107.0],
    [0.0, 0.0, 0.0, 1.0],
];

impl StereoRig {
    /// The thesis's calibration (Table 7.1, 640×480 cameras) and eq 7.22 mounting: the default
    /// rig file `config/rig.toml` holds exactly these numbers (a test keeps them equal).
    pub fn thesis() -> Self {
        let left = Camera {
            fx_px: 726.11070,
            fy_px: 725.97108,
            cx_px: 327.31297,
            cy_px: 264.42672,
            distortion: Distortion::from_kc([-0.43031, 0.45677, 0.00322, -0.00026]),
            width_px: 640,
            height_px: 480,
        };
        let right = Camera {
            fx_px: 749.31536,
            fy_px: 751.04768,
            cx_px: 308.20238,
            cy_px: 251.60095,
            distortion: Distortion::from_kc([-0.35503, 0.00000, 0.00531, 0.00145]),
            width_px: 640,
            height_px: 480,
        };
        Self {
            left,
            right,
            right_from_left: isometry_from_bouguet(
                [0.01138, -0.00432, 0.02229],
                [-110.37198, -3.80882, 4.79475],
            ),
            arm_from_left: isometry_from_rows(&THESIS_ARM_FROM_LEFT)
                .expect("eq 7.22 is a rigid transform"),
        }
    }

    /// The thesis's direction (eq 4.10/7.1): left from right, `P_L = R_LR·P_R + T_LR`, with
    /// `R_LR = Rᵀ`, `T_LR = −Rᵀ·T`.
    pub fn left_from_right(&self) -> Isometry3<f64> {
        self.right_from_left.inverse()
    }

    /// `R_LR` as a matrix.
    pub fn rotation_lr(&self) -> Matrix3<f64> {
        *self
            .left_from_right()
            .rotation
            .to_rotation_matrix()
            .matrix()
    }

    /// `T_LR`: the right camera's centre in the left camera frame, mm.
    pub fn translation_lr(&self) -> Vector3<f64> {
        self.left_from_right().translation.vector
    }

    /// Distance between the two optical centres, mm.
    pub fn baseline_mm(&self) -> f64 {
        self.right_from_left.translation.vector.norm()
    }

    /// A point in the left camera frame seen from the right camera frame.
    pub fn to_right(&self, p_left: &Point3<f64>) -> Point3<f64> {
        self.right_from_left * p_left
    }

    /// A point in the left camera frame expressed in the manipulator base frame (eq 7.22).
    pub fn to_arm(&self, p_left: &Point3<f64>) -> Point3<f64> {
        self.arm_from_left * p_left
    }

    /// A point in the manipulator base frame expressed in the left camera frame.
    pub fn arm_to_left(&self, p_arm: &Point3<f64>) -> Point3<f64> {
        self.arm_from_left.inverse_transform_point(p_arm)
    }
}

/// Bouguet's `om` (Rodrigues vector, rad) and `T` (mm) as an isometry.
pub fn isometry_from_bouguet(om: [f64; 3], t_mm: [f64; 3]) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_scaled_axis(Vector3::from(om));
    Isometry3::from_parts(Translation3::from(Vector3::from(t_mm)), rotation)
}

/// Bouguet's `om` of a rotation (inverse of the Rodrigues formula), rad.
pub fn bouguet_om(rotation: &UnitQuaternion<f64>) -> [f64; 3] {
    let v = rotation.scaled_axis();
    [v.x, v.y, v.z]
}

/// Why a 4×4 matrix is not a rigid transform.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RigidTransformError {
    /// The last row is not `[0, 0, 0, 1]`.
    #[error("the last row must be [0, 0, 0, 1]")]
    NotAffine,
    /// The 3×3 block is not orthonormal with determinant +1 (to 1e-6).
    #[error("the rotation block is not a proper rotation (RᵀR = I, det R = +1, to 1e-6)")]
    NotRotation,
    /// A value is NaN or infinite.
    #[error("a value is not finite")]
    NotFinite,
}

/// A homogeneous 4×4 matrix given by rows (as eq 7.22 prints it) as an isometry.
pub fn isometry_from_rows(rows: &[[f64; 4]; 4]) -> Result<Isometry3<f64>, RigidTransformError> {
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err(RigidTransformError::NotFinite);
    }
    if rows[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(RigidTransformError::NotAffine);
    }
    let r = Matrix3::from_fn(|i, j| rows[i][j]);
    let orthonormal = (r.transpose() * r - Matrix3::identity()).abs().max() < 1e-6;
    if !orthonormal || (r.determinant() - 1.0).abs() > 1e-6 {
        return Err(RigidTransformError::NotRotation);
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = Vector3::new(rows[0][3], rows[1][3], rows[2][3]);
    Ok(Isometry3::from_parts(Translation3::from(t), rotation))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn thesis_baseline_is_about_110_mm() {
        let b = StereoRig::thesis().baseline_mm();
        assert!((b - 110.54).abs() < 0.1, "baseline {b}");
    }

    #[test]
    fn left_from_right_is_transposed_rotation_and_minus_rt_t() {
        let rig = StereoRig::thesis();
        let r = rig
            .right_from_left
            .rotation
            .to_rotation_matrix()
            .into_inner();
        let t = rig.right_from_left.translation.vector;
        assert_relative_eq!(rig.rotation_lr(), r.transpose(), epsilon = 1e-12);
        assert_relative_eq!(rig.translation_lr(), -(r.transpose() * t), epsilon = 1e-9);
    }

    #[test]
    fn eq_7_22_maps_left_camera_axes_onto_arm_axes() {
        let rig = StereoRig::thesis();
        // The camera's optical axis (z) is the arm's forward axis (x).
        let p = rig.to_arm(&Point3::new(0.0, 0.0, 1000.0));
        assert_relative_eq!(p, Point3::new(1082.0, -70.0, -107.0), epsilon = 1e-9);
        // Camera "down" (y) is arm "down" (−y).
        let p = rig.to_arm(&Point3::new(0.0, 10.0, 0.0));
        assert_relative_eq!(p, Point3::new(82.0, -80.0, -107.0), epsilon = 1e-9);
        let back = rig.arm_to_left(&p);
        assert_relative_eq!(back, Point3::new(0.0, 10.0, 0.0), epsilon = 1e-9);
    }

    #[test]
    fn rodrigues_round_trip() {
        let om = [0.01138, -0.00432, 0.02229];
        let iso = isometry_from_bouguet(om, [1.0, 2.0, 3.0]);
        let back = bouguet_om(&iso.rotation);
        for i in 0..3 {
            assert!((back[i] - om[i]).abs() < 1e-15);
        }
    }

    #[test]
    fn non_rigid_matrices_are_rejected() {
        let mut rows = THESIS_ARM_FROM_LEFT;
        rows[0][2] = 2.0;
        assert_eq!(
            isometry_from_rows(&rows),
            Err(RigidTransformError::NotRotation)
        );
        let mut rows = THESIS_ARM_FROM_LEFT;
        rows[3][0] = 1.0;
        assert_eq!(
            isometry_from_rows(&rows),
            Err(RigidTransformError::NotAffine)
        );
        // A reflection is orthonormal but has det −1.
        let mut rows = THESIS_ARM_FROM_LEFT;
        rows[1][1] = 1.0;
        assert_eq!(
            isometry_from_rows(&rows),
            Err(RigidTransformError::NotRotation)
        );
    }
}
