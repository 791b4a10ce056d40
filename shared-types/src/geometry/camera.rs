//! Pinhole camera with Bouguet / Heikkilä–Silvén distortion (SPEC §3, thesis §4.3 and
//! Table 7.1), and its iterative inverse.
//!
//! Conventions: camera frame x right, y down, z along the optical axis; pixel origin at the
//! centre of the top-left pixel; normalised coordinates `x = X/Z`, `y = Y/Z`.

use nalgebra::{Matrix2, Point3, Vector2};

/// A pixel position in image coordinates, px (origin at the top-left pixel centre).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pixel {
    /// Column, px, growing to the right.
    pub u: f64,
    /// Row, px, growing downwards.
    pub v: f64,
}

impl Pixel {
    /// A pixel at column `u`, row `v`.
    pub const fn new(u: f64, v: f64) -> Self {
        Self { u, v }
    }
}

/// Lens distortion coefficients in Bouguet's order `kc = [k1, k2, p1, p2]`: two radial and two
/// tangential terms (no k3, as in the thesis's calibration).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    /// Radial coefficient of r².
    pub k1: f64,
    /// Radial coefficient of r⁴.
    pub k2: f64,
    /// First tangential coefficient.
    pub p1: f64,
    /// Second tangential coefficient.
    pub p2: f64,
}

impl Distortion {
    /// From Bouguet's `kc` vector `[k1, k2, p1, p2]`.
    pub const fn from_kc(kc: [f64; 4]) -> Self {
        Self {
            k1: kc[0],
            k2: kc[1],
            p1: kc[2],
            p2: kc[3],
        }
    }

    /// Bouguet's `kc` vector `[k1, k2, p1, p2]`.
    pub const fn kc(&self) -> [f64; 4] {
        [self.k1, self.k2, self.p1, self.p2]
    }

    /// Distorts a normalised point (SPEC §3):
    /// `xd = x(1+k1 r²+k2 r⁴) + 2 p1 x y + p2 (r²+2x²)`,
    /// `yd = y(1+k1 r²+k2 r⁴) + p1 (r²+2y²) + 2 p2 x y`.
    #[inline]
    pub fn apply(&self, n: Vector2<f64>) -> Vector2<f64> {
        let (x, y) = (n.x, n.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        Vector2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// The distorted point and the Jacobian `∂(xd, yd)/∂(x, y)`, for Newton's method.
    #[inline]
    fn apply_with_jacobian(&self, n: Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let (x, y) = (n.x, n.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        // d(radial)/dx = 2x·(k1 + 2 k2 r²), likewise for y.
        let dradial = 2.0 * (self.k1 + 2.0 * self.k2 * r2);
        let (p1, p2) = (self.p1, self.p2);
        let j = Matrix2::new(
            radial + x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x,
            x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y,
            x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y,
            radial + y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x,
        );
        (self.apply(n), j)
    }
}

/// One calibrated camera: intrinsics, distortion and image size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Focal length along x (Bouguet `fc[0]`), px.
    pub fx_px: f64,
    /// Focal length along y (Bouguet `fc[1]`), px.
    pub fy_px: f64,
    /// Principal point column (Bouguet `cc[0]`), px.
    pub cx_px: f64,
    /// Principal point row (Bouguet `cc[1]`), px.
    pub cy_px: f64,
    /// Lens distortion.
    pub distortion: Distortion,
    /// Image width, px.
    pub width_px: u32,
    /// Image height, px.
    pub height_px: u32,
}

/// Newton iterations allowed for [`Camera::undistort`]; it converges in 3–6 over the thesis
/// cameras' whole image, the cap only bounds pathological calibrations.
const UNDISTORT_MAX_ITERATIONS: usize = 30;
/// Convergence threshold in normalised units (≈ 1e-9 px at f = 700 px).
const UNDISTORT_TOLERANCE: f64 = 1e-12;

impl Camera {
    /// Projects a normalised point (`x = X/Z`, `y = Y/Z`) through the lens to a pixel.
    #[inline]
    pub fn pixel_from_normalized(&self, n: Vector2<f64>) -> Pixel {
        let d = self.distortion.apply(n);
        Pixel::new(self.fx_px * d.x + self.cx_px, self.fy_px * d.y + self.cy_px)
    }

    /// Projects a point given in this camera's frame (mm) to a pixel; `None` when the point is
    /// not in front of the camera (`Z ≤ 0`).
    #[inline]
    pub fn project(&self, p: &Point3<f64>) -> Option<Pixel> {
        if p.z <= 0.0 || !p.coords.iter().all(|c| c.is_finite()) {
            return None;
        }
        Some(self.pixel_from_normalized(Vector2::new(p.x / p.z, p.y / p.z)))
    }

    /// Whether a pixel lies inside the image (pixel centres `0..width-1`, `0..height-1`,
    /// extended by half a pixel to the sensor edge).
    pub fn contains(&self, px: Pixel) -> bool {
        px.u >= -0.5
            && px.v >= -0.5
            && px.u <= self.width_px as f64 - 0.5
            && px.v <= self.height_px as f64 - 0.5
    }

    /// The distorted normalised coordinates of a pixel (intrinsics removed, lens not).
    #[inline]
    pub fn distorted_normalized(&self, px: Pixel) -> Vector2<f64> {
        Vector2::new(
            (px.u - self.cx_px) / self.fx_px,
            (px.v - self.cy_px) / self.fy_px,
        )
    }

    /// Undistorts a pixel to normalised coordinates `(x, y)` with `X = x·Z, Y = y·Z`: the
    /// iterative inverse of [`Camera::pixel_from_normalized`] (what OpenCV's `undistortPoints`
    /// computes).
    ///
    /// OpenCV uses a fixed-point iteration; with the thesis's strong barrel distortion
    /// (`k1 = −0.43`) that needs many steps at the image corners, so this uses Newton's method
    /// on the 2×2 system, started at the distorted point. `None` when it does not converge
    /// or lands where the distortion model folds over (non-positive Jacobian determinant):
    /// "no solution" is a flag for the caller, never a NaN.
    pub fn undistort(&self, px: Pixel) -> Option<Vector2<f64>> {
        let target = self.distorted_normalized(px);
        if !(target.x.is_finite() && target.y.is_finite()) {
            return None;
        }
        let mut n = target;
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            let (d, j) = self.distortion.apply_with_jacobian(n);
            let residual = d - target;
            let det = j.determinant();
            if det <= 1e-9 {
                return None;
            }
            let step = j.try_inverse()? * residual;
            n -= step;
            if step.norm() < UNDISTORT_TOLERANCE {
                let (_, j) = self.distortion.apply_with_jacobian(n);
                return (j.determinant() > 0.0).then_some(n);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::StereoRig;

    /// Maximum project∘undistort round-trip error over every pixel centre of a camera's image.
    fn worst_round_trip_px(cam: &Camera) -> f64 {
        let mut worst: f64 = 0.0;
        for v in 0..cam.height_px {
            for u in 0..cam.width_px {
                let px = Pixel::new(u as f64, v as f64);
                let n = cam
                    .undistort(px)
                    .unwrap_or_else(|| panic!("undistort failed at ({u}, {v})"));
                let back = cam.pixel_from_normalized(n);
                worst = worst.max((back.u - px.u).hypot(back.v - px.v));
            }
        }
        worst
    }

    #[test]
    fn undistort_inverts_projection_over_every_pixel_of_both_thesis_cameras() {
        let rig = StereoRig::thesis();
        for (name, cam) in [("left", rig.left), ("right", rig.right)] {
            let worst = worst_round_trip_px(&cam);
            assert!(worst < 0.01, "{name}: worst round trip {worst} px");
        }
    }

    #[test]
    fn undistort_of_principal_point_is_the_optical_axis() {
        let cam = StereoRig::thesis().left;
        let n = cam.undistort(Pixel::new(cam.cx_px, cam.cy_px)).unwrap();
        assert!(n.norm() < 1e-15);
    }

    #[test]
    fn barrel_distortion_pulls_corners_inwards() {
        // k1 < 0: a distorted corner pixel comes from a point farther from the axis.
        let cam = StereoRig::thesis().left;
        let corner = Pixel::new(0.0, 0.0);
        let n = cam.undistort(corner).unwrap();
        assert!(n.norm() > cam.distorted_normalized(corner).norm());
    }

    #[test]
    fn points_behind_the_camera_do_not_project() {
        let cam = StereoRig::thesis().left;
        assert!(cam.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
        assert!(cam.project(&Point3::new(0.0, 0.0, 0.0)).is_none());
        assert!(cam.project(&Point3::new(f64::NAN, 0.0, 1.0)).is_none());
    }

    #[test]
    fn non_finite_pixels_are_rejected() {
        let cam = StereoRig::thesis().left;
        assert!(cam.undistort(Pixel::new(f64::NAN, 1.0)).is_none());
        assert!(cam.undistort(Pixel::new(f64::INFINITY, 1.0)).is_none());
    }

    #[test]
    fn no_distortion_is_plain_pinhole() {
        let cam = Camera {
            distortion: Distortion::default(),
            ..StereoRig::thesis().left
        };
        let px = cam.project(&Point3::new(100.0, -50.0, 1000.0)).unwrap();
        assert!((px.u - (cam.cx_px + cam.fx_px * 0.1)).abs() < 1e-12);
        assert!((px.v - (cam.cy_px - cam.fy_px * 0.05)).abs() < 1e-12);
    }
}
