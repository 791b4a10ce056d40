//! OpenCV's calibration output ↔ Bouguet's parameters (thesis Table 7.1) ↔ momac's
//! [`Camera`] and [`StereoRig`](momac_types::geometry::StereoRig).
//!
//! | OpenCV | Bouguet | momac |
//! |---|---|---|
//! | `K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]` | `fc = [fx, fy]`, `cc = [cx, cy]`, `alpha_c = s/fx` | `fx_px, fy_px, cx_px, cy_px` (skew 0) |
//! | `dist = [k1, k2, p1, p2, k3]` | `kc = [k1, k2, p1, p2, k3]` | `Distortion { k1, k2, p1, p2 }` (no k3) |
//! | `R`, `T` of `stereoCalibrate`: `X₂ = R·X₁ + T` | `om = rodrigues(R)`, `T` (right from left) | `right_from_left` |
//!
//! The three agree on the distortion polynomial (OpenCV's `x'' = x(1+k1r²+k2r⁴+k3r⁶) +
//! 2p1xy + p2(r²+2x²)` is Bouguet's and SPEC §3's) and on pixel coordinates (origin at the
//! centre of the top-left pixel). They agree on the stereo direction too: OpenCV's `R, T` map
//! the first (left) camera's frame into the second's, Bouguet's `om, T` likewise, and
//! [`StereoRig::right_from_left`](momac_types::geometry::StereoRig::right_from_left) is that; the thesis's own `R_LR, T_LR` (eq 4.10/7.1, used by
//! triangulation) are its inverse, [`StereoRig::left_from_right`](momac_types::geometry::StereoRig::left_from_right).
//!
//! momac's camera has neither skew nor `k3` (the thesis's calibration has none), so
//! calibration fixes both (OpenCV has no skew; `CALIB_FIX_K3`) and the conversion refuses a
//! non-zero value rather than drop it.

use momac_types::geometry::rig::{bouguet_om, isometry_from_bouguet};
use momac_types::geometry::{Camera, Distortion};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::CalibrateError;

/// A camera as OpenCV holds it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpenCvCamera {
    /// The camera matrix `K`, rows.
    pub k: [[f64; 3]; 3],
    /// `[k1, k2, p1, p2, k3]`.
    pub dist: [f64; 5],
    /// Image width, px.
    pub width_px: u32,
    /// Image height, px.
    pub height_px: u32,
}

/// Bouguet's parameters of one camera, as the Calib toolbox prints them (Table 7.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BouguetCamera {
    /// Focal lengths `[fx, fy]`, px.
    pub fc_px: [f64; 2],
    /// Principal point `[cx, cy]`, px.
    pub cc_px: [f64; 2],
    /// Skew coefficient (angle between the pixel axes), dimensionless.
    pub alpha_c: f64,
    /// Distortion `[k1, k2, p1, p2, k3]`.
    pub kc: [f64; 5],
}

/// Tolerance for "zero" skew and `k3`: what `calibrateCamera` leaves in parameters it fixed.
const FIXED_ZERO: f64 = 1e-12;

impl OpenCvCamera {
    /// OpenCV's form of a momac camera (`k3 = 0`, skew 0).
    pub fn from_camera(camera: &Camera) -> Self {
        let d = camera.distortion;
        Self {
            k: [
                [camera.fx_px, 0.0, camera.cx_px],
                [0.0, camera.fy_px, camera.cy_px],
                [0.0, 0.0, 1.0],
            ],
            dist: [d.k1, d.k2, d.p1, d.p2, 0.0],
            width_px: camera.width_px,
            height_px: camera.height_px,
        }
    }

    /// Bouguet's parameters.
    pub fn bouguet(&self) -> BouguetCamera {
        BouguetCamera {
            fc_px: [self.k[0][0], self.k[1][1]],
            cc_px: [self.k[0][2], self.k[1][2]],
            alpha_c: self.k[0][1] / self.k[0][0],
            kc: self.dist,
        }
    }

    /// momac's camera.
    ///
    /// # Errors
    ///
    /// [`CalibrateError::NotRepresentable`] if `K` has skew, a bottom row other than
    /// `[0, 0, 1]`, a non-positive focal length, or `k3 ≠ 0`.
    pub fn camera(&self) -> Result<Camera, CalibrateError> {
        let k = &self.k;
        let all_finite = k.iter().flatten().chain(&self.dist).all(|v| v.is_finite());
        if !all_finite {
            return Err(CalibrateError::NotRepresentable(
                "a camera parameter is not finite".into(),
            ));
        }
        if k[0][1].abs() > FIXED_ZERO * k[0][0].abs() || k[1][0] != 0.0 {
            return Err(CalibrateError::NotRepresentable(format!(
                "skew K[0][1] = {}: momac's camera model has none",
                k[0][1]
            )));
        }
        if k[2] != [0.0, 0.0, 1.0] {
            return Err(CalibrateError::NotRepresentable(format!(
                "camera matrix bottom row {:?} is not [0, 0, 1]",
                k[2]
            )));
        }
        if !(k[0][0] > 0.0 && k[1][1] > 0.0) {
            return Err(CalibrateError::NotRepresentable(format!(
                "focal lengths {} / {} px must be positive",
                k[0][0], k[1][1]
            )));
        }
        if self.dist[4].abs() > FIXED_ZERO {
            return Err(CalibrateError::NotRepresentable(format!(
                "k3 = {}: momac's distortion is kc = [k1, k2, p1, p2] (calibrate with k3 fixed)",
                self.dist[4]
            )));
        }
        let [k1, k2, p1, p2, _] = self.dist;
        Ok(Camera {
            fx_px: k[0][0],
            fy_px: k[1][1],
            cx_px: k[0][2],
            cy_px: k[1][2],
            distortion: Distortion { k1, k2, p1, p2 },
            width_px: self.width_px,
            height_px: self.height_px,
        })
    }
}

/// OpenCV's stereo extrinsics `R` (rows), `T` (mm) — `X_R = R·X_L + T` — as momac's
/// `right_from_left`. `R` is re-orthonormalised (OpenCV's is a rotation to ~1e-15 already).
///
/// # Errors
///
/// [`CalibrateError::NotRepresentable`] if `R` is not a rotation to 1e-6 or a value is not
/// finite.
pub fn right_from_left(
    r: &[[f64; 3]; 3],
    t_mm: &[f64; 3],
) -> Result<Isometry3<f64>, CalibrateError> {
    if !r.iter().flatten().chain(t_mm).all(|v| v.is_finite()) {
        return Err(CalibrateError::NotRepresentable(
            "a stereo extrinsic is not finite".into(),
        ));
    }
    let m = Matrix3::from_fn(|i, j| r[i][j]);
    let orthonormal = (m.transpose() * m - Matrix3::identity()).abs().max() < 1e-6;
    if !orthonormal || (m.determinant() - 1.0).abs() > 1e-6 {
        return Err(CalibrateError::NotRepresentable(format!(
            "stereo R {r:?} is not a rotation"
        )));
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m));
    Ok(Isometry3::from_parts(
        Translation3::from(Vector3::from(*t_mm)),
        rotation,
    ))
}

/// Bouguet's `om` (Rodrigues vector, rad) and `T` (mm) of momac's `right_from_left`.
pub fn bouguet_extrinsics(right_from_left: &Isometry3<f64>) -> ([f64; 3], [f64; 3]) {
    let t = right_from_left.translation.vector;
    (bouguet_om(&right_from_left.rotation), [t.x, t.y, t.z])
}

/// OpenCV's `R` (rows) and `T` (mm) of momac's `right_from_left`.
pub fn opencv_extrinsics(right_from_left: &Isometry3<f64>) -> ([[f64; 3]; 3], [f64; 3]) {
    let m = right_from_left.rotation.to_rotation_matrix().into_inner();
    let t = right_from_left.translation.vector;
    (
        [
            [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
            [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
            [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
        ],
        [t.x, t.y, t.z],
    )
}

/// The inverse of [`bouguet_extrinsics`] (momac's own reader, re-exported for symmetry).
pub fn from_bouguet_extrinsics(om: [f64; 3], t_mm: [f64; 3]) -> Isometry3<f64> {
    isometry_from_bouguet(om, t_mm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use momac_types::geometry::StereoRig;
    use nalgebra::Point3;

    #[test]
    fn camera_round_trips_through_opencv_form() {
        let rig = StereoRig::thesis();
        for cam in [rig.left, rig.right] {
            let cv = OpenCvCamera::from_camera(&cam);
            assert_eq!(cv.camera().unwrap(), cam);
            let b = cv.bouguet();
            assert_eq!(b.fc_px, [cam.fx_px, cam.fy_px]);
            assert_eq!(b.cc_px, [cam.cx_px, cam.cy_px]);
            assert_eq!(b.alpha_c, 0.0);
            assert_eq!(&b.kc[..4], &cam.distortion.kc());
        }
    }

    #[test]
    fn skew_and_k3_are_refused_not_dropped() {
        let mut cv = OpenCvCamera::from_camera(&StereoRig::thesis().left);
        cv.dist[4] = 0.01;
        assert!(cv.camera().unwrap_err().to_string().contains("k3 = 0.01"));
        let mut cv = OpenCvCamera::from_camera(&StereoRig::thesis().left);
        cv.k[0][1] = 0.5;
        assert!(cv.camera().unwrap_err().to_string().contains("skew"));
        let mut cv = OpenCvCamera::from_camera(&StereoRig::thesis().left);
        cv.k[1][1] = f64::NAN;
        assert!(cv.camera().is_err());
    }

    /// OpenCV's `X₂ = R·X₁ + T` is momac's `right_from_left`: the point the right camera sees
    /// is the same either way, and the thesis's `T_LR` (right centre in FL) is `−Rᵀ·T`.
    #[test]
    fn stereo_direction_is_right_from_left() {
        let rig = StereoRig::thesis();
        let (r, t) = opencv_extrinsics(&rig.right_from_left);
        let back = right_from_left(&r, &t).unwrap();
        let p = Point3::new(120.0, -40.0, 900.0);
        let by_opencv = Matrix3::from_fn(|i, j| r[i][j]) * p.coords + Vector3::from(t);
        assert_relative_eq!(rig.to_right(&p).coords, by_opencv, epsilon = 1e-9);
        assert_relative_eq!((back * p).coords, by_opencv, epsilon = 1e-9);
        let (om, t_b) = bouguet_extrinsics(&back);
        // Table 7.1's numbers come back.
        for (a, b) in om.iter().zip([0.01138, -0.00432, 0.02229]) {
            assert!((a - b).abs() < 1e-12, "om {om:?}");
        }
        for (a, b) in t_b.iter().zip([-110.37198, -3.80882, 4.79475]) {
            assert!((a - b).abs() < 1e-9, "T {t_b:?}");
        }
        // The right camera sits at x ≈ +110 mm in the left frame (right of it).
        let centre = rig.translation_lr();
        assert!(centre.x > 109.0 && centre.x < 111.0, "T_LR {centre}");
        assert_relative_eq!(
            centre,
            -(Matrix3::from_fn(|i, j| r[i][j]).transpose() * Vector3::from(t)),
            epsilon = 1e-9
        );
        let iso = from_bouguet_extrinsics(om, t_b);
        assert_relative_eq!((iso * p).coords, by_opencv, epsilon = 1e-9);
    }

    #[test]
    fn non_rotations_are_refused() {
        let r = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]];
        assert!(right_from_left(&r, &[1.0, 0.0, 0.0]).is_err());
        let r = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(right_from_left(&r, &[f64::INFINITY, 0.0, 0.0]).is_err());
    }
}
