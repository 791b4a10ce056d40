//! Stereo triangulation: the standard midpoint method (thesis eq 4.13–4.16, 7.3–7.6) and the
//! thesis's own planar-projection method (eq 7.7–7.19, with eq 7.12 corrected as SPEC §4 says).
//!
//! Both work on *undistorted normalised* coordinates `(x, y)` with `X = x·Z`, `Y = y·Z`, which
//! [`Camera::undistort`] produces from a centroid, and both return the point in the left camera
//! frame `FL` (x right, y down, z forward, mm). The thesis writes the rig in the left-from-right
//! direction, `P_L = R_LR·P_R + T_LR` (eq 4.10/7.1); [`StereoRig::rotation_lr`] and
//! [`StereoRig::translation_lr`] give exactly those, so nothing here re-derives the extrinsics.
//!
//! Neither method ever returns NaN: a degenerate geometry is a [`NoSolution`].

use momac_types::config::TriangulationConfig;
use momac_types::geometry::{ArmMount, Camera, Pixel, StereoRig};
use momac_types::msg::estimate::flags;
use momac_types::msg::{BlobPair, CameraBlob, Triangulation};
use nalgebra::{Matrix3, Point3, Vector2, Vector3};

/// Rays whose directions make an angle with a sine below this are "near parallel": no solution.
///
/// At the thesis's 110 mm baseline that is a point more than 100 km away, far beyond any depth
/// the rig can resolve (at 3 m one pixel of disparity is already ≈ 0.1 m of depth), so the
/// threshold only catches truly degenerate input (identical directions, rounding noise), never
/// a real target. The same threshold serves both methods so they fail on the same inputs.
pub const MIN_RAY_SINE: f64 = 1e-6;

/// Why two rays give no point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum NoSolution {
    /// The rays (for the planar method: their projections on the XZ plane of `FL`) are parallel
    /// to within [`MIN_RAY_SINE`]: they meet at infinity or not at all.
    #[error("the two rays are near parallel (sine of their angle below {MIN_RAY_SINE})")]
    NearParallel,
    /// The rays meet behind one of the cameras (non-positive depth): the centroids cannot be
    /// the same point.
    #[error("the two rays meet behind a camera (depth <= 0)")]
    Behind,
}

/// Why a pair of centroids that do triangulate is not the target: the geometry of the rig
/// says the two blobs cannot be one object, or the point cannot be where a target is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Implausible {
    /// The undistorted right centroid is farther from the left one's epipolar line than
    /// [`Plausibility::epipolar_tolerance_px`].
    #[error("the right centroid is off the left one's epipolar line")]
    EpipolarMismatch,
    /// Farther from the left camera than [`Plausibility::max_range_mm`].
    #[error("the point is beyond the maximum range")]
    BeyondRange,
    /// Below the floor by more than the margin.
    #[error("the point is below the floor")]
    BelowFloor,
    /// Above the ceiling.
    #[error("the point is above the ceiling")]
    AboveCeiling,
}

impl Implausible {
    /// The [`flags`] bit of `TargetEstimate` this reason sets.
    pub fn flag(&self) -> u32 {
        match self {
            Implausible::EpipolarMismatch => flags::EPIPOLAR_MISMATCH,
            Implausible::BeyondRange => flags::BEYOND_RANGE,
            Implausible::BelowFloor => flags::BELOW_FLOOR,
            Implausible::AboveCeiling => flags::ABOVE_CEILING,
        }
    }
}

/// The bounds a triangulated pair must keep to be the target (SPEC §4: "not seen" is a flag,
/// never a wild estimate). [`Plausibility::NONE`] accepts every point that triangulates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plausibility {
    /// Largest distance of the undistorted right centroid from the epipolar line of the left
    /// one, px of the right image.
    pub epipolar_tolerance_px: f64,
    /// Largest distance of the point from the left camera's centre, mm.
    pub max_range_mm: f64,
    /// Lowest `y` of the point in the arm frame `Fm` (y up), mm: the floor minus the margin.
    pub min_y_arm_mm: f64,
    /// Highest `y` in `Fm`, mm: the ceiling.
    pub max_y_arm_mm: f64,
}

impl Plausibility {
    /// No bounds: every point that triangulates is accepted.
    pub const NONE: Self = Self {
        epipolar_tolerance_px: f64::INFINITY,
        max_range_mm: f64::INFINITY,
        min_y_arm_mm: f64::NEG_INFINITY,
        max_y_arm_mm: f64::INFINITY,
    };

    /// The bounds of `config` (`[triangulation]`) for an arm base mounted as `mount`: the
    /// floor lies `mount.height_mm` below `Fm`'s origin, so a point of height `h` above the
    /// floor has `y = h − height_mm`.
    pub fn new(config: &TriangulationConfig, mount: ArmMount) -> Self {
        Self {
            epipolar_tolerance_px: config.epipolar_tolerance_px(),
            max_range_mm: config.max_range_mm(),
            min_y_arm_mm: -mount.height_mm - config.floor_margin_mm(),
            max_y_arm_mm: config.ceiling_mm() - mount.height_mm,
        }
    }

    /// Why `point` cannot be the target, if it cannot.
    pub fn check_point(&self, point: &StereoPoint) -> Result<(), Implausible> {
        let y = point.arm_mm.y;
        if !at_most(point.left_mm.coords.norm(), self.max_range_mm) {
            Err(Implausible::BeyondRange)
        } else if !at_most(self.min_y_arm_mm, y) {
            Err(Implausible::BelowFloor)
        } else if !at_most(y, self.max_y_arm_mm) {
            Err(Implausible::AboveCeiling)
        } else {
            Ok(())
        }
    }
}

/// Why a pair of centroids gives no point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TriangulationFailure {
    /// [`Camera::undistort`] did not converge (or was given a non-finite centroid).
    #[error("undistortion failed (left: {left}, right: {right})")]
    UndistortFailed {
        /// The left centroid failed.
        left: bool,
        /// The right centroid failed.
        right: bool,
    },
    /// The rays are degenerate.
    #[error(transparent)]
    NoSolution(#[from] NoSolution),
    /// The rays give a point, but the pair cannot be the target.
    #[error(transparent)]
    Implausible(#[from] Implausible),
}

impl TriangulationFailure {
    /// The [`flags`] bit of `TargetEstimate` this failure sets.
    pub fn flag(&self) -> u32 {
        match self {
            TriangulationFailure::UndistortFailed { .. } => flags::UNDISTORT_FAILED,
            TriangulationFailure::NoSolution(_) => flags::NO_SOLUTION,
            TriangulationFailure::Implausible(why) => why.flag(),
        }
    }
}

/// A triangulated target, in both frames the pipeline uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoPoint {
    /// In the left camera frame `FL` (x right, y down, z forward), mm.
    pub left_mm: Point3<f64>,
    /// In the manipulator base frame `Fm` (x forward, y up, z right), mm: eq 7.22.
    pub arm_mm: Point3<f64>,
}

/// What one blob pair gave: the [`flags`] bits triangulation decides and, when `VALID`, the point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// Some of `VALID`, `SEEN_LEFT`, `SEEN_RIGHT`, `NO_SOLUTION`, `UNDISTORT_FAILED` and one
    /// of the [`Implausible`] reasons.
    pub flags: u32,
    /// The point; `Some` exactly when `flags` has `VALID`.
    pub point: Option<StereoPoint>,
}

impl Outcome {
    /// Whether triangulation produced a point.
    pub fn is_valid(&self) -> bool {
        self.flags & flags::VALID != 0
    }
}

/// Triangulates centroid pairs with the calibrated rig, by the method chosen at run time.
///
/// `new` caches what every call needs (`R_LR`, `T_LR`, the focal lengths of eq 7.7–7.8, the
/// essential matrix), so a call does no allocation and no matrix inversion: this is the
/// per-frame hot path. [`Triangulator::triangulate_px`] also checks the pair against the
/// [`Plausibility`] bounds ([`Triangulator::set_plausibility`]; none by default).
#[derive(Debug, Clone)]
pub struct Triangulator {
    rig: StereoRig,
    method: Triangulation,
    plausibility: Plausibility,
    /// The essential matrix `E = [T]×·R` of `X_R = R·X_L + T`: `p_Rᵀ·E·p_L = 0` for the
    /// normalised coordinates of one point seen by both cameras.
    essential: Matrix3<f64>,
    /// `R_LR` (eq 4.10/7.1): right camera axes expressed in `FL`.
    rotation_lr: Matrix3<f64>,
    /// `T_LR`: the right camera's centre `O_R` in `FL` (eq 7.10), mm.
    translation_lr_mm: Vector3<f64>,
    /// `f_L` of eq 7.7/7.15: the left focal length along x, px (used as a length, see
    /// [`Triangulator::planar_projection`]).
    focal_left_px: f64,
    /// `f_R` of eq 7.8/7.12, px.
    focal_right_px: f64,
}

impl Triangulator {
    /// A triangulator for `rig` using `method`.
    pub fn new(rig: StereoRig, method: Triangulation) -> Self {
        let r = *rig.right_from_left.rotation.to_rotation_matrix().matrix();
        let t = rig.right_from_left.translation.vector;
        Self {
            plausibility: Plausibility::NONE,
            essential: t.cross_matrix() * r,
            rotation_lr: rig.rotation_lr(),
            translation_lr_mm: rig.translation_lr(),
            focal_left_px: rig.left.fx_px,
            focal_right_px: rig.right.fx_px,
            rig,
            method,
        }
    }

    /// The rig.
    pub fn rig(&self) -> &StereoRig {
        &self.rig
    }

    /// The method in use.
    pub fn method(&self) -> Triangulation {
        self.method
    }

    /// Switches method (both are always available: SPEC §4 makes them selectable at run time).
    pub fn set_method(&mut self, method: Triangulation) {
        self.method = method;
    }

    /// A triangulator for `rig` by `config`'s method that checks pairs against `config`'s
    /// bounds for an arm base mounted as `mount`: the triangulate stage's, and the one
    /// segment's stereo check asks.
    pub fn configured(rig: StereoRig, config: &TriangulationConfig, mount: ArmMount) -> Self {
        let mut t = Self::new(rig, config.method());
        t.set_plausibility(Plausibility::new(config, mount));
        t
    }

    /// Whether the centroids of two seen blobs can be one target: they triangulate, and the
    /// point keeps the plausibility bounds (skew not compensated: a check, not an estimate).
    pub fn pair_is_plausible(&self, left: &CameraBlob, right: &CameraBlob) -> bool {
        left.is_seen()
            && right.is_seen()
            && self
                .triangulate_px(
                    Pixel::new(left.centroid_u_px, left.centroid_v_px),
                    Pixel::new(right.centroid_u_px, right.centroid_v_px),
                )
                .is_ok()
    }

    /// Sets the bounds a pair must keep ([`Plausibility::NONE`] by default).
    pub fn set_plausibility(&mut self, plausibility: Plausibility) {
        self.plausibility = plausibility;
    }

    /// The bounds in force.
    pub fn plausibility(&self) -> Plausibility {
        self.plausibility
    }

    /// Distance of the right point from the epipolar line of the left one, px of the right
    /// image, for undistorted normalised coordinates. The line `l = E·p_L` lives in the right
    /// camera's normalised plane; in its pixels (`x = K_R·p_R`) it is `K_R⁻ᵀ·l`, whose first
    /// two components are `(l.x/f_x, l.y/f_y)`, and `(K_R⁻ᵀ·l)·x = l·p_R`. A NaN input gives
    /// NaN (which no tolerance accepts).
    pub fn epipolar_distance_px(&self, n_left: Vector2<f64>, n_right: Vector2<f64>) -> f64 {
        let l = self.essential * Vector3::new(n_left.x, n_left.y, 1.0);
        let (fx, fy) = (self.rig.right.fx_px, self.rig.right.fy_px);
        let norm = (l.x / fx).hypot(l.y / fy);
        (l.dot(&Vector3::new(n_right.x, n_right.y, 1.0))).abs() / norm
    }

    /// Triangulates a blob pair: undistorts both centroids and intersects the rays.
    ///
    /// Never fails: "not seen", "undistortion failed", "no solution" and the [`Implausible`]
    /// reasons are flags.
    pub fn triangulate_pair(&self, pair: &BlobPair) -> Outcome {
        let centroid = |b: &CameraBlob| Pixel::new(b.centroid_u_px, b.centroid_v_px);
        self.triangulate_blobs(pair, centroid(&pair.right))
    }

    /// As [`Triangulator::triangulate_pair`], with the right centroid given (the stage moves
    /// it to the left image's instant first).
    pub fn triangulate_blobs(&self, pair: &BlobPair, right: Pixel) -> Outcome {
        let seen = |blob: &CameraBlob, flag: u32| if blob.is_seen() { flag } else { 0 };
        let mut bits = seen(&pair.left, flags::SEEN_LEFT) | seen(&pair.right, flags::SEEN_RIGHT);
        if !pair.both_seen() {
            return Outcome {
                flags: bits,
                point: None,
            };
        }
        let left = Pixel::new(pair.left.centroid_u_px, pair.left.centroid_v_px);
        match self.triangulate_px(left, right) {
            Ok(point) => Outcome {
                flags: bits | flags::VALID,
                point: Some(point),
            },
            Err(failure) => {
                bits |= failure.flag();
                Outcome {
                    flags: bits,
                    point: None,
                }
            }
        }
    }

    /// Triangulates two (distorted) pixel centroids with the full camera model: undistortion of
    /// both (SPEC §3), the selected method (rays that give no point are [`NoSolution`]), then
    /// the epipolar check, eq 7.22 to the arm frame and the range, floor and ceiling checks
    /// ([`Plausibility`]).
    pub fn triangulate_px(
        &self,
        left: Pixel,
        right: Pixel,
    ) -> Result<StereoPoint, TriangulationFailure> {
        let (n_left, n_right) = (
            self.rig.left.undistort(left),
            self.rig.right.undistort(right),
        );
        let (Some(n_left), Some(n_right)) = (n_left, n_right) else {
            return Err(TriangulationFailure::UndistortFailed {
                left: n_left.is_none(),
                right: n_right.is_none(),
            });
        };
        let left_mm = self.triangulate_normalized(n_left, n_right)?;
        let tolerance = self.plausibility.epipolar_tolerance_px;
        if tolerance.is_finite() && !at_most(self.epipolar_distance_px(n_left, n_right), tolerance)
        {
            return Err(Implausible::EpipolarMismatch.into());
        }
        let point = StereoPoint {
            left_mm,
            arm_mm: self.rig.to_arm(&left_mm),
        };
        self.plausibility.check_point(&point)?;
        Ok(point)
    }

    /// Triangulates undistorted normalised coordinates (`p = (x, y, 1)` in each camera) by the
    /// selected method; the point is in `FL`, mm.
    #[inline]
    pub fn triangulate_normalized(
        &self,
        n_left: Vector2<f64>,
        n_right: Vector2<f64>,
    ) -> Result<Point3<f64>, NoSolution> {
        match self.method {
            Triangulation::Midpoint => self.midpoint(n_left, n_right),
            Triangulation::PlanarProjection => self.planar_projection(n_left, n_right),
        }
    }

    /// Standard triangulation (eq 4.13–4.16, 7.3–7.6): the midpoint of the closest points of
    /// the two rays, in `FL`, mm.
    ///
    /// Eq 7.3 `z_L·p_L = R_LR·z_R·p_R + T_LR` has three equations in two unknowns; calibration
    /// errors mean the rays do not meet, so (as Bouguet's `stereo_triangulation`) eq 7.5 solves
    /// `A·[z_R, z_L]ᵀ = T_LR`, `A = [−R_LR·p_R, p_L]`, in the least-squares sense. That residual
    /// is exactly the vector between the two ray points, so the solution gives the closest pair
    /// of points and the estimate is their midpoint. The 2×2 normal equations `AᵀA·z = AᵀT` are
    /// solved by Cramer's rule; `z_R`'s numerator is eq 4.16's.
    ///
    /// [`NoSolution::NearParallel`] when `det(AᵀA) = ‖a‖²‖b‖²·sin²θ` says the rays are parallel
    /// to within [`MIN_RAY_SINE`]; [`NoSolution::Behind`] when either depth is not positive.
    #[inline]
    pub fn midpoint(
        &self,
        n_left: Vector2<f64>,
        n_right: Vector2<f64>,
    ) -> Result<Point3<f64>, NoSolution> {
        let t = &self.translation_lr_mm;
        let p_l = Vector3::new(n_left.x, n_left.y, 1.0);
        // The right ray's direction in FL; A's first column is its negative.
        let d_r = self.rotation_lr * Vector3::new(n_right.x, n_right.y, 1.0);
        // AᵀA = [[‖d_r‖², −d_r·p_L], [−d_r·p_L, ‖p_L‖²]], AᵀT = [−d_r·T, p_L·T].
        let a11 = d_r.dot(&d_r);
        let a12 = -d_r.dot(&p_l);
        let a22 = p_l.dot(&p_l);
        let b1 = -d_r.dot(t);
        let b2 = p_l.dot(t);
        let det = a11 * a22 - a12 * a12;
        if !exceeds(det, MIN_RAY_SINE * MIN_RAY_SINE * a11 * a22) {
            return Err(NoSolution::NearParallel);
        }
        let z_r = (a22 * b1 - a12 * b2) / det; // eq 4.16 / 7.6
        let z_l = (a11 * b2 - a12 * b1) / det;
        if !(z_l > 0.0 && z_r > 0.0) {
            return Err(NoSolution::Behind);
        }
        // Closest points: z_L·p_L on the left ray, O_R + z_R·R_LR·p_R on the right one (eq 7.2).
        let on_left = p_l * z_l;
        let on_right = t + d_r * z_r;
        Ok(Point3::from((on_left + on_right) * 0.5))
    }

    /// The thesis's planar-projection triangulation (eq 7.7–7.19, eq 7.12 corrected), in `FL`,
    /// mm.
    ///
    /// Both rays are projected on the XZ plane of `FL` and intersected there with homogeneous
    /// 2-D geometry: points `O_L' = (0, 0, 1)` (eq 7.13), `O_R' = (T_LR.x, T_LR.z, 1)`
    /// (eq 7.14), `p_L' = (f_L·x_L, f_L, 1)` (eq 7.15), `p_R'` = the XZ part of
    /// `O_R + R_LR·(f_R·x_R, f_R·y_R, f_R)` (eq 7.12 + 7.16; the thesis omits `+ O_R`, without
    /// which the point is not on the right ray); lines `l_L = O_L' × p_L'` (eq 7.18),
    /// `l_R = O_R' × p_R'` (eq 7.17); their intersection `P' = l_L × l_R` (eq 7.19) gives
    /// `(X, Z) = (P'₁/P'₃, P'₂/P'₃)`. Then `z_L = Z` and the left perspective projection gives
    /// `X_L = x_L·z_L`, `Y_L = y_L·z_L`: the point lies on the left ray, and the right camera's
    /// vertical coordinate `y_R` only enters through the rotation.
    ///
    /// `f_L`, `f_R` are the focal lengths in px used as lengths in mm, as the thesis does; they
    /// only place `p_L'`, `p_R'` along their rays (≈ 0.75 m out, well clear of `O_R'` for a
    /// well-conditioned line), so the result does not depend on them.
    ///
    /// [`NoSolution::NearParallel`] when `|P'₃| = |n_L|·|n_R|·sinθ` (the line normals' cross
    /// product) says the projected rays are parallel to within [`MIN_RAY_SINE`];
    /// [`NoSolution::Behind`] when `Z ≤ 0` or the intersection lies behind the right camera
    /// along its projected ray (the line is infinite both ways; a point behind the camera
    /// cannot be the target).
    #[inline]
    pub fn planar_projection(
        &self,
        n_left: Vector2<f64>,
        n_right: Vector2<f64>,
    ) -> Result<Point3<f64>, NoSolution> {
        let t = &self.translation_lr_mm;
        let (f_l, f_r) = (self.focal_left_px, self.focal_right_px);
        // Eq 7.12 corrected: a point of the right ray in FL.
        let ray_r = self.rotation_lr * Vector3::new(f_r * n_right.x, f_r * n_right.y, f_r);
        let o_r = Vector3::new(t.x, t.z, 1.0); // eq 7.14
        let p_r = Vector3::new(t.x + ray_r.x, t.z + ray_r.z, 1.0); // eq 7.16
        // Eq 7.18 with O_L' = (0, 0, 1) and p_L' = (f_L·x_L, f_L, 1) (eq 7.13, 7.15):
        // (0, 0, 1) × (a, b, 1) = (−b, a, 0), written out because O_L' is constant.
        let l_l = Vector3::new(-f_l, f_l * n_left.x, 0.0);
        let l_r = o_r.cross(&p_r); // eq 7.17
        let p = l_l.cross(&l_r); // eq 7.19
        let normals = (l_l.x * l_l.x + l_l.y * l_l.y) * (l_r.x * l_r.x + l_r.y * l_r.y);
        if !exceeds(p.z * p.z, MIN_RAY_SINE * MIN_RAY_SINE * normals) {
            return Err(NoSolution::NearParallel);
        }
        let (x, z) = (p.x / p.z, p.y / p.z);
        // In front of the right camera: (X, Z) − O_R' points along O_R' → p_R'.
        let ahead_of_right = (x - o_r.x) * ray_r.x + (z - o_r.y) * ray_r.z;
        if !(z > 0.0 && ahead_of_right > 0.0) {
            return Err(NoSolution::Behind);
        }
        Ok(Point3::new(n_left.x * z, n_left.y * z, z))
    }
}

/// `value ≤ limit`, false when either is NaN: a NaN point is never plausible.
#[inline(always)]
fn at_most(value: f64, limit: f64) -> bool {
    matches!(
        value.partial_cmp(&limit),
        Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
    )
}

/// `value > limit`, false when either is NaN: a NaN ray is a degenerate ray, never a point.
#[inline(always)]
fn exceeds(value: f64, limit: f64) -> bool {
    value.partial_cmp(&limit) == Some(std::cmp::Ordering::Greater)
}

/// Whether `camera` has a usable intrinsic model: finite, positive focal lengths and a finite
/// principal point and distortion. (The stage checks the rig with it before triangulating.)
pub(crate) fn camera_is_usable(camera: &Camera) -> bool {
    let finite = [camera.cx_px, camera.cy_px]
        .into_iter()
        .chain(camera.distortion.kc())
        .all(f64::is_finite);
    finite
        && camera.fx_px.is_finite()
        && camera.fy_px.is_finite()
        && camera.fx_px > 0.0
        && camera.fy_px > 0.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn rig() -> StereoRig {
        StereoRig::thesis()
    }

    /// The pixels at which the rig sees `p` (in `FL`, mm), when both cameras see it with their
    /// lens model valid: inside the image, and undistortion recovers the ray (so the point is
    /// not beyond the fold of the distortion polynomial, where the model stops being a lens).
    fn pixels_of(rig: &StereoRig, p: &Point3<f64>) -> Option<(Pixel, Pixel)> {
        let mut out = [Pixel::new(0.0, 0.0); 2];
        for (i, (cam, q)) in [(rig.left, *p), (rig.right, rig.to_right(p))]
            .iter()
            .enumerate()
        {
            let px = cam.project(q)?;
            if !cam.contains(px) {
                return None;
            }
            let n = cam.undistort(px)?;
            if (n - Vector2::new(q.x / q.z, q.y / q.z)).norm() > 1e-9 {
                return None;
            }
            out[i] = px;
        }
        Some((out[0], out[1]))
    }

    /// A point in `FL` at depth `z_mm` seen at pixel `(u, v)` of the left image.
    fn point_at_left_pixel(rig: &StereoRig, u: f64, v: f64, z_mm: f64) -> Point3<f64> {
        let n = rig
            .left
            .undistort(Pixel::new(u, v))
            .expect("inside the image");
        Point3::new(n.x * z_mm, n.y * z_mm, z_mm)
    }

    fn both(rig: &StereoRig) -> [Triangulator; 2] {
        [
            Triangulator::new(rig.clone(), Triangulation::Midpoint),
            Triangulator::new(rig.clone(), Triangulation::PlanarProjection),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

        /// SPEC §4: both methods recover noiseless points through the Table 7.1 rig, with its
        /// distortion, to a fraction of a millimetre over 0.3–3 m, and agree with each other.
        #[test]
        fn both_methods_recover_points_seen_by_both_cameras(
            u in 0.0..639.0f64,
            v in 0.0..479.0f64,
            z_mm in 300.0..3000.0f64,
        ) {
            let rig = rig();
            let truth = point_at_left_pixel(&rig, u, v, z_mm);
            let pixels = pixels_of(&rig, &truth);
            prop_assume!(pixels.is_some(), "not in the right field of view");
            let (left, right) = pixels.unwrap();
            let [mid, planar] = both(&rig);
            let a = mid.triangulate_px(left, right).unwrap();
            let b = planar.triangulate_px(left, right).unwrap();
            prop_assert!((a.left_mm - truth).norm() < 0.1, "midpoint {} vs {}", a.left_mm, truth);
            prop_assert!((b.left_mm - truth).norm() < 0.1, "planar {} vs {}", b.left_mm, truth);
            prop_assert!((a.left_mm - b.left_mm).norm() < 0.1);
            let arm = rig.to_arm(&truth);
            prop_assert!((a.arm_mm - arm).norm() < 0.1 && (b.arm_mm - arm).norm() < 0.1);
        }

        /// Swapping in rays that diverge (the right ray points left of the left one, so the
        /// lines meet behind the rig) is "behind" for both methods, never a point.
        #[test]
        fn diverging_rays_meet_behind(x_l in -0.4..0.4f64, y in -0.3..0.3f64, spread in 0.05..0.3f64) {
            for t in both(&rig()) {
                let r = t.triangulate_normalized(Vector2::new(x_l, y), Vector2::new(x_l + spread, y));
                prop_assert_eq!(r, Err(NoSolution::Behind), "{:?}", t.method());
            }
        }
    }

    #[test]
    fn recovers_fixed_points_exactly_enough() {
        let rig = rig();
        for truth in [
            Point3::new(0.0, 0.0, 1000.0),
            Point3::new(100.0, 50.0, 800.0),
            Point3::new(-50.0, 100.0, 450.0),
            Point3::new(300.0, -200.0, 2500.0),
            Point3::new(55.0, 0.0, 300.0),
        ] {
            let (l, r) = pixels_of(&rig, &truth).expect("in both views");
            for t in both(&rig) {
                let p = t.triangulate_px(l, r).unwrap().left_mm;
                assert!(
                    (p - truth).norm() < 1e-6,
                    "{:?}: {p} vs {truth}",
                    t.method()
                );
            }
        }
    }

    #[test]
    fn the_selected_method_is_the_one_used() {
        let rig = rig();
        let (l, r) = (Vector2::new(0.1, 0.05), Vector2::new(-0.02, 0.06)); // inconsistent y
        let mut t = Triangulator::new(rig, Triangulation::Midpoint);
        assert_eq!(t.triangulate_normalized(l, r), t.midpoint(l, r));
        t.set_method(Triangulation::PlanarProjection);
        assert_eq!(t.method(), Triangulation::PlanarProjection);
        assert_eq!(t.triangulate_normalized(l, r), t.planar_projection(l, r));
        // With inconsistent rows the two genuinely differ: planar stays on the left ray.
        let (a, b) = (
            t.midpoint(l, r).unwrap(),
            t.planar_projection(l, r).unwrap(),
        );
        assert!((a - b).norm() > 1e-3);
        assert!((b.x / b.z - l.x).abs() < 1e-12 && (b.y / b.z - l.y).abs() < 1e-12);
    }

    #[test]
    fn parallel_rays_have_no_solution() {
        let rig = rig();
        // The right ray given the very direction of the left one: parallel in 3-D and in XZ.
        for n_left in [
            Vector2::new(0.0, 0.0),
            Vector2::new(0.3, -0.2),
            Vector2::new(-0.4, 0.3),
        ] {
            let d = rig.rotation_lr().transpose() * Vector3::new(n_left.x, n_left.y, 1.0);
            let n_right = Vector2::new(d.x / d.z, d.y / d.z);
            for t in both(&rig) {
                let r = t.triangulate_normalized(n_left, n_right);
                assert_eq!(
                    r,
                    Err(NoSolution::NearParallel),
                    "{:?} at {n_left}",
                    t.method()
                );
            }
        }
    }

    #[test]
    fn non_finite_rays_have_no_solution_not_nan() {
        for t in both(&rig()) {
            let r = t.triangulate_normalized(Vector2::new(f64::NAN, 0.0), Vector2::new(0.0, 0.0));
            assert!(r.is_err(), "{:?}", t.method());
        }
    }

    #[test]
    fn a_target_far_beyond_the_workspace_still_triangulates() {
        // 100 m: rays 1 mrad apart, well above MIN_RAY_SINE.
        let rig = rig();
        let truth = Point3::new(0.0, 0.0, 100_000.0);
        let n_l = Vector2::new(0.0, 0.0);
        let q = rig.to_right(&truth);
        let n_r = Vector2::new(q.x / q.z, q.y / q.z);
        for t in both(&rig) {
            let p = t.triangulate_normalized(n_l, n_r).unwrap();
            assert!((p - truth).norm() < 1.0, "{:?}: {p}", t.method());
        }
    }

    use crate::test_noise::Noise;

    /// Pixel noise of σ = 0.5 px on all four centroid coordinates, over a grid of points in
    /// both views at 0.5–2 m. Per point, the error is normalised by the depth resolution
    /// `z²/(f·b)` (mm per pixel of disparity), so one bound covers every depth.
    ///
    /// Measured (162 points, this seed): RMS normalised error 0.85 for the midpoint and 0.86
    /// for the planar method — the `√2·σ = 0.71` px of disparity noise, a little more at the
    /// image edges where barrel distortion spreads a pixel over more of the ray — i.e. about
    /// 2.7 mm at 0.5 m, 11 mm at 1 m and 43 mm at 2 m. The methods differ from each other by
    /// an RMS 0.05 (6 % of their error): to first order they are the same estimator, both
    /// measuring disparity along x.
    #[test]
    fn pixel_noise_gives_comparable_bounded_errors() {
        let rig = rig();
        let [mid, planar] = both(&rig);
        let mut noise = Noise(0x9e37_79b9_7f4a_7c15);
        let sigma_px = 0.5;
        let (mut sq_mid, mut sq_planar, mut sq_between, mut n) = (0.0, 0.0, 0.0, 0usize);
        for z_mm in [500.0, 1000.0, 1500.0, 2000.0] {
            for u in (40..=600).step_by(80) {
                for v in (40..=440).step_by(80) {
                    let truth = point_at_left_pixel(&rig, u as f64, v as f64, z_mm);
                    let Some((l, r)) = pixels_of(&rig, &truth) else {
                        continue;
                    };
                    let mut jitter = |p: Pixel| {
                        Pixel::new(
                            p.u + sigma_px * noise.gaussian(),
                            p.v + sigma_px * noise.gaussian(),
                        )
                    };
                    let (l, r) = (jitter(l), jitter(r));
                    let a = mid.triangulate_px(l, r).unwrap().left_mm;
                    let b = planar.triangulate_px(l, r).unwrap().left_mm;
                    let scale_mm_per_px = z_mm * z_mm / (rig.left.fx_px * rig.baseline_mm());
                    let e_mid = (a - truth).norm() / scale_mm_per_px;
                    let e_planar = (b - truth).norm() / scale_mm_per_px;
                    let e_between = (a - b).norm() / scale_mm_per_px;
                    // No single point may be wildly off: 5σ of disparity noise.
                    assert!(
                        e_mid < 5.0 * 2f64.sqrt() * sigma_px,
                        "midpoint {e_mid} at {truth}"
                    );
                    assert!(
                        e_planar < 5.0 * 2f64.sqrt() * sigma_px,
                        "planar {e_planar} at {truth}"
                    );
                    sq_mid += e_mid * e_mid;
                    sq_planar += e_planar * e_planar;
                    sq_between += e_between * e_between;
                    n += 1;
                }
            }
        }
        let rms = |s: f64| (s / n as f64).sqrt();
        let (rms_mid, rms_planar, rms_between) = (rms(sq_mid), rms(sq_planar), rms(sq_between));
        println!(
            "{n} points, σ = {sigma_px} px: RMS error / (z²/fb) midpoint {rms_mid:.3}, \
             planar {rms_planar:.3}, between them {rms_between:.3}"
        );
        assert!(n > 100, "only {n} points in both views");
        // Depth error ≈ disparity error √2·σ ≈ 0.71 px; allow sampling spread.
        for rms in [rms_mid, rms_planar] {
            assert!((0.5..1.2).contains(&rms), "RMS {rms}");
        }
        assert!(
            rms_between < 0.25 * rms_mid.min(rms_planar),
            "methods differ by {rms_between}"
        );
    }

    #[test]
    fn undistortion_failure_is_reported_per_camera() {
        let t = Triangulator::new(rig(), Triangulation::PlanarProjection);
        let good = Pixel::new(320.0, 240.0);
        let bad = Pixel::new(f64::NAN, 240.0);
        assert_eq!(
            t.triangulate_px(bad, good),
            Err(TriangulationFailure::UndistortFailed {
                left: true,
                right: false
            })
        );
        assert_eq!(
            t.triangulate_px(good, bad),
            Err(TriangulationFailure::UndistortFailed {
                left: false,
                right: true
            })
        );
        assert_eq!(
            TriangulationFailure::UndistortFailed {
                left: true,
                right: true
            }
            .flag(),
            flags::UNDISTORT_FAILED
        );
    }

    fn blob(px: Pixel) -> CameraBlob {
        CameraBlob {
            seen: 1,
            m00: 20.0,
            centroid_u_px: px.u,
            centroid_v_px: px.v,
            major_axis_px: 3.0,
            minor_axis_px: 2.0,
            ..CameraBlob::default()
        }
    }

    #[test]
    fn blob_pairs_give_flags() {
        let rig = rig();
        let truth = Point3::new(40.0, -30.0, 700.0);
        let (l, r) = pixels_of(&rig, &truth).unwrap();
        let t = Triangulator::new(rig, Triangulation::Midpoint);
        let pair = BlobPair {
            left: blob(l),
            right: blob(r),
            ..BlobPair::default()
        };

        let ok = t.triangulate_pair(&pair);
        assert_eq!(
            ok.flags,
            flags::VALID | flags::SEEN_LEFT | flags::SEEN_RIGHT
        );
        assert!(ok.is_valid());
        let p = ok.point.unwrap();
        assert!((p.left_mm - truth).norm() < 1e-6);
        assert_eq!(p.arm_mm, t.rig().to_arm(&p.left_mm));

        let left_only = BlobPair {
            right: CameraBlob::default(),
            ..pair
        };
        assert_eq!(
            t.triangulate_pair(&left_only),
            Outcome {
                flags: flags::SEEN_LEFT,
                point: None
            }
        );
        let right_only = BlobPair {
            left: CameraBlob::default(),
            ..pair
        };
        assert_eq!(
            t.triangulate_pair(&right_only),
            Outcome {
                flags: flags::SEEN_RIGHT,
                point: None
            }
        );
        assert_eq!(t.triangulate_pair(&BlobPair::default()).flags, 0);

        let nan = BlobPair {
            left: blob(Pixel::new(f64::NAN, 1.0)),
            ..pair
        };
        let o = t.triangulate_pair(&nan);
        assert_eq!(
            o.flags,
            flags::SEEN_LEFT | flags::SEEN_RIGHT | flags::UNDISTORT_FAILED
        );
        assert!(o.point.is_none());

        // The left ray points left of the axis, the right one (110 mm to the right) right of
        // it: they diverge and their closest points are behind the rig.
        let behind = BlobPair {
            left: blob(Pixel::new(200.0, 240.0)),
            right: blob(Pixel::new(450.0, 240.0)),
            ..pair
        };
        let o = t.triangulate_pair(&behind);
        assert_eq!(
            o.flags,
            flags::SEEN_LEFT | flags::SEEN_RIGHT | flags::NO_SOLUTION
        );
    }

    #[test]
    fn cameras_with_bad_intrinsics_are_unusable() {
        let good = rig().left;
        assert!(camera_is_usable(&good));
        assert!(!camera_is_usable(&Camera { fx_px: 0.0, ..good }));
        assert!(!camera_is_usable(&Camera {
            fy_px: -1.0,
            ..good
        }));
        assert!(!camera_is_usable(&Camera {
            cx_px: f64::NAN,
            ..good
        }));
    }
}
