//! Raw moments and what follows from them: centroid, covariance (eq 3.46), orientation
//! (eq 3.47) and the equivalent ellipse.

use momac_types::msg::CameraBlob;

/// Raw image moments up to second order of a set of pixels, exact integers.
///
/// Pixel coordinates: column `u`, row `v`, origin at the centre of the top-left pixel (so the
/// pixel in column 3 contributes `u = 3`). `m_pq = Σ u^p v^q` over the set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct RawMoments {
    /// `m00`: number of pixels.
    pub m00: u64,
    /// `m10 = Σu`, px.
    pub m10: u64,
    /// `m01 = Σv`, px.
    pub m01: u64,
    /// `m20 = Σu²`, px².
    pub m20: u64,
    /// `m11 = Σuv`, px².
    pub m11: u64,
    /// `m02 = Σv²`, px².
    pub m02: u64,
}

/// The shape of a non-empty pixel set: centroid, normalised central moments and the ellipse
/// with the same second moments.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shape {
    /// Centroid column `m10/m00`, px.
    pub centroid_u_px: f64,
    /// Centroid row `m01/m00`, px.
    pub centroid_v_px: f64,
    /// `μ'20 = m20/m00 − ū²`: variance along `u`, px² (eq 3.46).
    pub mu20_px2: f64,
    /// `μ'11 = m11/m00 − ū·v̄`: covariance of `u` and `v`, px² (eq 3.46).
    pub mu11_px2: f64,
    /// `μ'02 = m02/m00 − v̄²`: variance along `v`, px² (eq 3.46).
    pub mu02_px2: f64,
    /// Direction of the major axis, `½·atan2(2μ'11, μ'20 − μ'02)` (eq 3.47 with atan2, so the
    /// quadrant is right), rad in (−π/2, π/2], from +u towards +v (clockwise on screen).
    pub orientation_rad: f64,
    /// Larger eigenvalue `λ1` of the covariance, px².
    pub lambda_major_px2: f64,
    /// Smaller eigenvalue `λ2` of the covariance, px² (≥ 0; exactly 0 for collinear pixels).
    pub lambda_minor_px2: f64,
    /// Semi-major axis of the equivalent ellipse, `2√λ1`, px.
    pub major_axis_px: f64,
    /// Semi-minor axis of the equivalent ellipse, `2√λ2`, px.
    pub minor_axis_px: f64,
}

impl RawMoments {
    /// Adds one pixel at column `u`, row `v` (the reference path: the fused kernel adds whole
    /// row sums instead).
    pub fn add_pixel(&mut self, u: u64, v: u64) {
        self.m00 += 1;
        self.m10 += u;
        self.m01 += v;
        self.m20 += u * u;
        self.m11 += u * v;
        self.m02 += v * v;
    }

    /// The shape of the pixel set, or `None` for the empty set (`m00 = 0`).
    ///
    /// The central moments are formed exactly in `i128` (`m00²·μ'20 = m00·m20 − m10²`, …) and
    /// only then divided, so they are never negative through cancellation, however far the blob
    /// is from the origin. The covariance of eq 3.46 has eigenvalues
    /// `λ = (μ'20 + μ'02)/2 ± √(((μ'20 − μ'02)/2)² + μ'11²)`; the small one is taken as
    /// `det/λ1` with the determinant also exact (`m00³·det = det [[m00,m10,m01],[m10,m20,m11],
    /// [m01,m11,m02]]`), so a one-pixel-wide line has a minor axis of exactly 0 and nothing here
    /// can be NaN.
    pub fn shape(&self) -> Option<Shape> {
        if self.m00 == 0 {
            return None;
        }
        let n = self.m00 as f64;
        let (c20, c11, c02, det) = self
            .scaled_central()
            .unwrap_or_else(|| self.scaled_central_f64());
        let n2 = n * n;
        let (mu20, mu11, mu02) = (c20 / n2, c11 / n2, c02 / n2);
        let det = (det / (n2 * n)).max(0.0);

        let half_trace = 0.5 * (mu20 + mu02);
        let radius = (0.5 * (mu20 - mu02)).hypot(mu11);
        let lambda_major = half_trace + radius;
        let lambda_minor = if lambda_major > 0.0 {
            (det / lambda_major).min(lambda_major)
        } else {
            0.0
        };

        let mut orientation = 0.5 * (2.0 * mu11).atan2(mu20 - mu02);
        if orientation <= -std::f64::consts::FRAC_PI_2 {
            orientation += std::f64::consts::PI;
        }
        Some(Shape {
            centroid_u_px: self.m10 as f64 / n,
            centroid_v_px: self.m01 as f64 / n,
            mu20_px2: mu20,
            mu11_px2: mu11,
            mu02_px2: mu02,
            orientation_rad: orientation,
            lambda_major_px2: lambda_major,
            lambda_minor_px2: lambda_minor,
            major_axis_px: 2.0 * lambda_major.sqrt(),
            minor_axis_px: 2.0 * lambda_minor.sqrt(),
        })
    }

    /// The message for one camera: `seen` when at least `min_area_px` pixels (and at least
    /// one) are in the set. The moments are always filled in; when not seen every derived
    /// field is zero — "not seen" is the flag, never a NaN.
    pub fn to_blob(&self, min_area_px: u32) -> CameraBlob {
        let mut blob = CameraBlob {
            m00: self.m00 as f64,
            m10: self.m10 as f64,
            m01: self.m01 as f64,
            m20: self.m20 as f64,
            m11: self.m11 as f64,
            m02: self.m02 as f64,
            ..CameraBlob::default()
        };
        if self.m00 < u64::from(min_area_px) {
            return blob;
        }
        if let Some(s) = self.shape() {
            blob.seen = 1;
            blob.centroid_u_px = s.centroid_u_px;
            blob.centroid_v_px = s.centroid_v_px;
            blob.orientation_rad = s.orientation_rad;
            blob.major_axis_px = s.major_axis_px;
            blob.minor_axis_px = s.minor_axis_px;
        }
        blob
    }

    /// `(m00²μ'20, m00²μ'11, m00²μ'02, m00³·det)` in exact integers, or `None` if they overflow
    /// `i128` — which moments of an image this crate accepts (≤ 4096 × 4096) never do.
    fn scaled_central(&self) -> Option<(f64, f64, f64, f64)> {
        let [n, m10, m01, m20, m11, m02] =
            [self.m00, self.m10, self.m01, self.m20, self.m11, self.m02].map(i128::from);
        let c20 = n.checked_mul(m20)?.checked_sub(m10.checked_mul(m10)?)?;
        let c11 = n.checked_mul(m11)?.checked_sub(m10.checked_mul(m01)?)?;
        let c02 = n.checked_mul(m02)?.checked_sub(m01.checked_mul(m01)?)?;
        // Cofactor expansion along the first row of the 3×3 moment matrix.
        let minor0 = m20.checked_mul(m02)?.checked_sub(m11.checked_mul(m11)?)?;
        let minor1 = m10.checked_mul(m02)?.checked_sub(m11.checked_mul(m01)?)?;
        let minor2 = m10.checked_mul(m11)?.checked_sub(m20.checked_mul(m01)?)?;
        let det = n
            .checked_mul(minor0)?
            .checked_sub(m10.checked_mul(minor1)?)?
            .checked_add(m01.checked_mul(minor2)?)?;
        Some((c20 as f64, c11 as f64, c02 as f64, det as f64))
    }

    /// The same in `f64`, for moments too large for the exact path (not produced by this
    /// crate; kept so that [`RawMoments::shape`] is total). Clamped so it stays NaN-free.
    fn scaled_central_f64(&self) -> (f64, f64, f64, f64) {
        let [n, m10, m01, m20, m11, m02] =
            [self.m00, self.m10, self.m01, self.m20, self.m11, self.m02].map(|m| m as f64);
        let c20 = (n * m20 - m10 * m10).max(0.0);
        let c11 = n * m11 - m10 * m01;
        let c02 = (n * m02 - m01 * m01).max(0.0);
        let det = (c20 * c02 - c11 * c11) * n;
        (c20, c11, c02, det)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Moments of an explicit list of pixels.
    fn of(pixels: &[(u64, u64)]) -> RawMoments {
        let mut m = RawMoments::default();
        for &(u, v) in pixels {
            m.add_pixel(u, v);
        }
        m
    }

    #[test]
    fn empty_set_has_no_shape_and_is_not_seen() {
        assert_eq!(RawMoments::default().shape(), None);
        let blob = RawMoments::default().to_blob(0);
        assert_eq!(blob, CameraBlob::default());
    }

    #[test]
    fn single_pixel_is_a_point_with_zero_axes() {
        let s = of(&[(4000, 3000)]).shape().unwrap();
        assert_eq!((s.centroid_u_px, s.centroid_v_px), (4000.0, 3000.0));
        assert_eq!((s.mu20_px2, s.mu11_px2, s.mu02_px2), (0.0, 0.0, 0.0));
        assert_eq!(
            (s.orientation_rad, s.major_axis_px, s.minor_axis_px),
            (0.0, 0.0, 0.0)
        );
    }

    #[test]
    fn one_pixel_wide_lines_have_minor_axis_exactly_zero() {
        let horizontal: Vec<_> = (100..140).map(|u| (u, 7)).collect();
        let vertical: Vec<_> = (100..140).map(|v| (7, v)).collect();
        let diagonal: Vec<_> = (0..40).map(|k| (300 + k, 200 + k)).collect();
        let anti: Vec<_> = (0..40).map(|k| (300 + 2 * k, 400 - k)).collect();
        let cases = [
            (horizontal, 0.0),
            (vertical, std::f64::consts::FRAC_PI_2),
            (diagonal, std::f64::consts::FRAC_PI_4),
            (anti, -(0.5f64).atan()),
        ];
        for (pixels, angle) in cases {
            let s = of(&pixels).shape().unwrap();
            assert_eq!(s.minor_axis_px, 0.0, "{pixels:?}");
            assert!(s.major_axis_px > 20.0, "{s:?}");
            assert!(
                (s.orientation_rad - angle).abs() < 1e-12,
                "{s:?} vs {angle}"
            );
            let blob = of(&pixels).to_blob(1);
            assert!(blob.is_seen());
            assert_eq!(blob.elongation(), None);
        }
    }

    #[test]
    fn two_pixels_give_the_textbook_variance() {
        // u ∈ {10, 12}: mean 11, variance 1 → semi-major axis 2.
        let s = of(&[(10, 5), (12, 5)]).shape().unwrap();
        assert_eq!(
            (s.centroid_u_px, s.mu20_px2, s.major_axis_px),
            (11.0, 1.0, 2.0)
        );
    }

    #[test]
    fn orientation_stays_in_the_half_open_interval() {
        // A vertical pair: μ20 − μ02 < 0, μ11 = 0 → exactly +π/2, never −π/2.
        let s = of(&[(3, 3), (3, 4)]).shape().unwrap();
        assert_eq!(s.orientation_rad, std::f64::consts::FRAC_PI_2);
    }

    #[test]
    fn below_min_area_only_the_moments_are_filled() {
        let m = of(&[(1, 1), (2, 1), (3, 1)]);
        let blob = m.to_blob(4);
        assert!(!blob.is_seen());
        assert_eq!((blob.m00, blob.m10, blob.m02), (3.0, 6.0, 3.0));
        let zeroed = CameraBlob {
            m00: 3.0,
            m10: 6.0,
            m01: 3.0,
            m20: 14.0,
            m11: 6.0,
            m02: 3.0,
            ..Default::default()
        };
        assert_eq!(blob, zeroed);
        assert!(m.to_blob(3).is_seen());
    }

    #[test]
    fn huge_moments_take_the_f64_path_without_nan() {
        let m = RawMoments {
            m00: u64::MAX,
            m10: u64::MAX,
            m01: 1,
            m20: u64::MAX,
            m11: 7,
            m02: u64::MAX,
        };
        let s = m.shape().unwrap();
        for x in [
            s.centroid_u_px,
            s.orientation_rad,
            s.major_axis_px,
            s.minor_axis_px,
        ] {
            assert!(x.is_finite(), "{s:?}");
        }
    }
}
