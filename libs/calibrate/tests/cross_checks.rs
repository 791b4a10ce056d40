//! momac's own vision math against OpenCV's, on the same inputs:
//!
//! - undistortion (`Camera::undistort`, Newton) vs `undistortPoints` — agreement < 0.01 px
//!   over the whole image of both Table 7.1 cameras, with OpenCV iterated to convergence
//!   (`undistortPointsIter`). Its default five fixed-point steps are measured and reported:
//!   about 0.001 px off in the left camera's corners but 0.46 px in the right's, whose
//!   distortion (k2 = 0) the fixed-point iteration converges on more slowly;
//! - both triangulations (midpoint, eq 4.13–4.16; planar projection, eq 7.7–7.19) vs
//!   `triangulatePoints` (linear DLT) with projection matrices built from the rig: < 0.1 mm on
//!   noiseless correspondences (measured ≈ 1e-9 mm); on noisy ones (σ = 0.3 px, 1–2 m) the
//!   methods are different estimators: they differ from the DLT by ≈ 0.8 mm (midpoint) and
//!   ≈ 0.6 mm (planar) RMS while all three are ≈ 15 mm from the truth;
//! - the fused threshold + moments of `segment` vs `threshold` + `moments(binaryImage)`:
//!   exactly equal m00..m02, centroid and central moments to rounding.
#![cfg(feature = "opencv")]

use momac_calibrate::convert::{OpenCvCamera, opencv_extrinsics};
use momac_segment::Segmenter;
use momac_triangulate::Triangulator;
use momac_types::config::SegmentConfig;
use momac_types::geometry::{Camera, Pixel, StereoRig};
use momac_types::msg::Triangulation;
use nalgebra::{Point3, Vector2};
use opencv::calib3d;
use opencv::core::{self, Mat, Point2d, TermCriteria, Vector};
use opencv::imgproc;
use opencv::prelude::*;

/// A small deterministic generator (tests must not depend on a seed from the environment).
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
    /// Standard normal (Box–Muller).
    fn normal(&mut self) -> f64 {
        let u1 = self.next_f64().max(1e-300);
        let u2 = self.next_f64();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

fn k_mat(cam: &Camera) -> Mat {
    let cv = OpenCvCamera::from_camera(cam);
    Mat::from_slice_2d(&cv.k).unwrap()
}

fn dist_mat(cam: &Camera) -> Mat {
    let cv = OpenCvCamera::from_camera(cam);
    Mat::from_slice(&cv.dist).unwrap().try_clone().unwrap()
}

/// OpenCV's undistortion of `pixels` to normalised coordinates.
fn opencv_undistort(
    cam: &Camera,
    pixels: &[Pixel],
    criteria: Option<TermCriteria>,
) -> Vec<Vector2<f64>> {
    let src: Vector<Point2d> = pixels.iter().map(|p| Point2d::new(p.u, p.v)).collect();
    let mut dst = Vector::<Point2d>::new();
    let (k, d) = (k_mat(cam), dist_mat(cam));
    match criteria {
        Some(c) => calib3d::undistort_points_iter(
            &src,
            &mut dst,
            &k,
            &d,
            &core::no_array(),
            &core::no_array(),
            c,
        )
        .unwrap(),
        None => calib3d::undistort_points_def(&src, &mut dst, &k, &d).unwrap(),
    }
    dst.iter().map(|p| Vector2::new(p.x, p.y)).collect()
}

fn converged() -> TermCriteria {
    TermCriteria::new(
        core::TermCriteria_Type::COUNT as i32 + core::TermCriteria_Type::EPS as i32,
        10_000,
        1e-10,
    )
    .unwrap()
}

#[test]
fn undistortion_agrees_with_undistort_points_over_the_whole_image() {
    let rig = StereoRig::thesis();
    for (name, cam) in [("left", rig.left), ("right", rig.right)] {
        let pixels: Vec<Pixel> = (0..=480)
            .step_by(8)
            .flat_map(|v| {
                (0..=640)
                    .step_by(8)
                    .map(move |u| Pixel::new(u.min(639) as f64, v.min(479) as f64))
            })
            .collect();
        let ours: Vec<Vector2<f64>> = pixels.iter().map(|p| cam.undistort(*p).unwrap()).collect();
        let theirs = opencv_undistort(&cam, &pixels, Some(converged()));
        let default5 = opencv_undistort(&cam, &pixels, None);
        let px = |a: &Vector2<f64>, b: &Vector2<f64>| {
            ((a.x - b.x) * cam.fx_px).hypot((a.y - b.y) * cam.fy_px)
        };
        let worst = ours
            .iter()
            .zip(&theirs)
            .map(|(a, b)| px(a, b))
            .fold(0.0, f64::max);
        let worst_default = ours
            .iter()
            .zip(&default5)
            .map(|(a, b)| px(a, b))
            .fold(0.0, f64::max);
        eprintln!(
            "{name}: {} pixels, momac vs undistortPointsIter (converged): worst {worst:.2e} px; \
             vs undistortPoints (default 5 iterations): worst {worst_default:.3} px",
            pixels.len()
        );
        assert!(worst < 0.01, "{name}: worst {worst} px");
    }
}

/// Points in the left camera frame that both cameras see (inside both images, lens model
/// invertible), with their exact pixels.
fn visible_points(
    rig: &StereoRig,
    rng: &mut Rng,
    count: usize,
) -> Vec<(Point3<f64>, Pixel, Pixel)> {
    let mut out = Vec::with_capacity(count);
    while out.len() < count {
        let z = rng.uniform(400.0, 3000.0);
        let p = Point3::new(
            rng.uniform(-0.45, 0.55) * z,
            rng.uniform(-0.35, 0.35) * z,
            z,
        );
        let (Some(l), Some(r)) = (rig.left.project(&p), rig.right.project(&rig.to_right(&p)))
        else {
            continue;
        };
        let back_ok = |cam: &Camera, px: Pixel, q: &Point3<f64>| {
            cam.contains(px)
                && cam
                    .undistort(px)
                    .is_some_and(|n| (n - Vector2::new(q.x / q.z, q.y / q.z)).norm() < 1e-9)
        };
        if back_ok(&rig.left, l, &p) && back_ok(&rig.right, r, &rig.to_right(&p)) {
            out.push((p, l, r));
        }
    }
    out
}

/// `triangulatePoints` on normalised coordinates with `P_L = [I | 0]`, `P_R = [R | T]`
/// (OpenCV's direction, X_R = R·X_L + T): the DLT point in the left camera frame, mm.
fn dlt(rig: &StereoRig, left: &[Vector2<f64>], right: &[Vector2<f64>]) -> Vec<Point3<f64>> {
    let (r, t) = opencv_extrinsics(&rig.right_from_left);
    let p_left = Mat::from_slice_2d(&[
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ])
    .unwrap();
    let p_right = Mat::from_slice_2d(&[
        [r[0][0], r[0][1], r[0][2], t[0]],
        [r[1][0], r[1][1], r[1][2], t[1]],
        [r[2][0], r[2][1], r[2][2], t[2]],
    ])
    .unwrap();
    let rows = |pts: &[Vector2<f64>]| {
        let xs: Vec<f64> = pts.iter().map(|p| p.x).collect();
        let ys: Vec<f64> = pts.iter().map(|p| p.y).collect();
        Mat::from_slice_2d(&[xs, ys]).unwrap()
    };
    let mut homogeneous = Mat::default();
    calib3d::triangulate_points(
        &p_left,
        &p_right,
        &rows(left),
        &rows(right),
        &mut homogeneous,
    )
    .unwrap();
    (0..left.len() as i32)
        .map(|i| {
            let h = |row: i32| *homogeneous.at_2d::<f64>(row, i).unwrap();
            let w = h(3);
            Point3::new(h(0) / w, h(1) / w, h(2) / w)
        })
        .collect()
}

#[test]
fn both_triangulations_agree_with_triangulate_points_on_exact_correspondences() {
    let rig = StereoRig::thesis();
    let mut rng = Rng(0x5eed_7a1e);
    let points = visible_points(&rig, &mut rng, 400);
    let undistort = |cam: &Camera, px: Pixel| cam.undistort(px).unwrap();
    let left: Vec<_> = points
        .iter()
        .map(|(_, l, _)| undistort(&rig.left, *l))
        .collect();
    let right: Vec<_> = points
        .iter()
        .map(|(_, _, r)| undistort(&rig.right, *r))
        .collect();
    let opencv = dlt(&rig, &left, &right);
    for method in [Triangulation::Midpoint, Triangulation::PlanarProjection] {
        let t = Triangulator::new(rig.clone(), method);
        let mut worst_vs_dlt: f64 = 0.0;
        let mut worst_vs_truth: f64 = 0.0;
        for (i, (truth, _, _)) in points.iter().enumerate() {
            let ours = t.triangulate_normalized(left[i], right[i]).unwrap();
            worst_vs_dlt = worst_vs_dlt.max((ours - opencv[i]).norm());
            worst_vs_truth = worst_vs_truth.max((ours - truth).norm());
        }
        eprintln!(
            "{method:?}, {} exact correspondences 0.4-3 m: vs triangulatePoints worst {worst_vs_dlt:.2e} mm, \
             vs truth worst {worst_vs_truth:.2e} mm",
            points.len()
        );
        assert!(worst_vs_dlt < 0.1, "{method:?}: {worst_vs_dlt} mm");
        assert!(worst_vs_truth < 0.1, "{method:?}: {worst_vs_truth} mm");
    }

    // The whole chain, each side with its own undistortion: momac's pixels → point against
    // OpenCV's undistortPoints → triangulatePoints.
    let pixels_left: Vec<Pixel> = points.iter().map(|(_, l, _)| *l).collect();
    let pixels_right: Vec<Pixel> = points.iter().map(|(_, _, r)| *r).collect();
    let opencv_chain = dlt(
        &rig,
        &opencv_undistort(&rig.left, &pixels_left, Some(converged())),
        &opencv_undistort(&rig.right, &pixels_right, Some(converged())),
    );
    let t = Triangulator::new(rig.clone(), Triangulation::Midpoint);
    let worst = points
        .iter()
        .zip(&opencv_chain)
        .map(|((_, l, r), cv)| (t.triangulate_px(*l, *r).unwrap().left_mm - cv).norm())
        .fold(0.0, f64::max);
    eprintln!(
        "pixels → point, momac vs undistortPointsIter + triangulatePoints: worst {worst:.2e} mm"
    );
    assert!(worst < 0.1, "{worst} mm");
}

#[test]
fn on_noisy_correspondences_the_methods_differ_by_less_than_the_noise_moves_them() {
    // 0.3 px of centroid noise (about the segmentation's accuracy on a real LED), 1–2 m.
    let rig = StereoRig::thesis();
    let mut rng = Rng(0xdead_beef_cafe);
    let points: Vec<_> = visible_points(&rig, &mut rng, 3000)
        .into_iter()
        .filter(|(p, _, _)| (1000.0..=2000.0).contains(&p.z))
        .collect();
    let sigma_px = 0.3;
    let mut noisy = |px: Pixel| {
        Pixel::new(
            px.u + sigma_px * rng.normal(),
            px.v + sigma_px * rng.normal(),
        )
    };
    let mut left = Vec::new();
    let mut right = Vec::new();
    let mut truth = Vec::new();
    for (p, l, r) in &points {
        let (nl, nr) = (
            rig.left.undistort(noisy(*l)),
            rig.right.undistort(noisy(*r)),
        );
        if let (Some(nl), Some(nr)) = (nl, nr) {
            left.push(nl);
            right.push(nr);
            truth.push(*p);
        }
    }
    let opencv = dlt(&rig, &left, &right);
    let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt();
    let dlt_error: Vec<f64> = opencv
        .iter()
        .zip(&truth)
        .map(|(a, b)| (a - b).norm())
        .collect();
    eprintln!(
        "{} noisy correspondences (σ = {sigma_px} px, 1-2 m): triangulatePoints vs truth RMS {:.3} mm",
        truth.len(),
        rms(&dlt_error)
    );
    for method in [Triangulation::Midpoint, Triangulation::PlanarProjection] {
        let t = Triangulator::new(rig.clone(), method);
        let ours: Vec<Point3<f64>> = left
            .iter()
            .zip(&right)
            .map(|(l, r)| t.triangulate_normalized(*l, *r).unwrap())
            .collect();
        let vs_dlt: Vec<f64> = ours
            .iter()
            .zip(&opencv)
            .map(|(a, b)| (a - b).norm())
            .collect();
        let vs_truth: Vec<f64> = ours
            .iter()
            .zip(&truth)
            .map(|(a, b)| (a - b).norm())
            .collect();
        let worst = vs_dlt.iter().cloned().fold(0.0, f64::max);
        eprintln!(
            "{method:?}: vs triangulatePoints RMS {:.3} mm (worst {worst:.3}), vs truth RMS {:.3} mm",
            rms(&vs_dlt),
            rms(&vs_truth)
        );
        // Different estimators on the same noisy rays (the DLT minimises an algebraic
        // residual, the midpoint the distance between the rays, the planar method intersects
        // the rays' projections on the XZ plane and keeps the point on the left ray): they
        // disagree by a few percent of the error the noise causes in all of them — measured
        // ≈ 5 % (midpoint) and ≈ 4 % (planar) at σ = 0.3 px — and none is measurably worse.
        assert!(rms(&vs_dlt) < 0.1 * rms(&dlt_error), "{method:?}");
        assert!(rms(&vs_truth) < 1.05 * rms(&dlt_error), "{method:?}");
    }
}

/// A mono8 image with `blobs` filled ellipses (some pixels exactly at the threshold) on a
/// noisy background that also crosses the threshold in places.
fn blob_image(rng: &mut Rng, width: usize, height: usize, threshold: u8) -> Vec<u8> {
    let mut image: Vec<u8> = (0..width * height)
        .map(|_| rng.uniform(0.0, 180.0) as u8)
        .collect();
    for _ in 0..(1 + (rng.next_f64() * 4.0) as usize) {
        let (cu, cv) = (
            rng.uniform(0.0, width as f64),
            rng.uniform(0.0, height as f64),
        );
        let (a, b) = (rng.uniform(1.0, 40.0), rng.uniform(1.0, 25.0));
        let theta = rng.uniform(0.0, std::f64::consts::PI);
        let (s, c) = theta.sin_cos();
        for v in 0..height {
            for u in 0..width {
                let (du, dv) = (u as f64 - cu, v as f64 - cv);
                let (x, y) = (c * du + s * dv, -s * du + c * dv);
                if (x / a).powi(2) + (y / b).powi(2) <= 1.0 {
                    image[v * width + u] = match rng.next_f64() {
                        f if f < 0.1 => threshold, // exactly at the threshold: not counted
                        f if f < 0.2 => threshold.saturating_add(1),
                        _ => 255,
                    };
                }
            }
        }
    }
    // Stray single bright pixels.
    for _ in 0..20 {
        let i = (rng.next_f64() * (width * height) as f64) as usize;
        image[i] = 250;
    }
    image
}

#[test]
fn fused_moments_equal_opencv_moments_of_the_thresholded_image() {
    let mut rng = Rng(0x0b10_b5e9);
    for (k, (width, height)) in [
        (640usize, 480usize),
        (1280, 720),
        (97, 61),
        (640, 480),
        (33, 1),
    ]
    .into_iter()
    .enumerate()
    {
        for threshold in [200u8, 127, 0, 254] {
            let image = blob_image(&mut rng, width, height, threshold);
            let config = SegmentConfig::default()
                .with_threshold(threshold)
                .and_then(|c| c.with_min_area_px(1))
                .unwrap();
            let seg = Segmenter::new(&config, width as u32, height as u32, width as u32).unwrap();
            let ours = seg.moments(&image).unwrap();

            let src =
                Mat::new_rows_cols_with_data::<u8>(height as i32, width as i32, &image).unwrap();
            let mut binary = Mat::default();
            // THRESH_BINARY: 255 where src > threshold — the same strict comparison.
            imgproc::threshold(
                &src,
                &mut binary,
                threshold as f64,
                255.0,
                imgproc::THRESH_BINARY,
            )
            .unwrap();
            let cv = imgproc::moments(&binary, true).unwrap();
            let label = format!("image {k} {width}x{height} threshold {threshold}");
            assert_eq!(
                [cv.m00, cv.m10, cv.m01, cv.m20, cv.m11, cv.m02],
                [ours.m00, ours.m10, ours.m01, ours.m20, ours.m11, ours.m02].map(|m| m as f64),
                "{label}"
            );
            if let Some(shape) = ours.shape() {
                let n = cv.m00;
                let close = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-9 * scale.max(1.0);
                assert!(
                    close(shape.centroid_u_px, cv.m10 / n, width as f64),
                    "{label}"
                );
                assert!(
                    close(shape.centroid_v_px, cv.m01 / n, height as f64),
                    "{label}"
                );
                let scale = (width * width + height * height) as f64;
                assert!(
                    close(shape.mu20_px2, cv.mu20 / n, scale),
                    "{label}: mu20 {} vs {}",
                    shape.mu20_px2,
                    cv.mu20 / n
                );
                assert!(close(shape.mu11_px2, cv.mu11 / n, scale), "{label}: mu11");
                assert!(close(shape.mu02_px2, cv.mu02 / n, scale), "{label}: mu02");
            } else {
                assert_eq!(cv.m00, 0.0, "{label}");
            }
        }
    }
}

/// The OpenCV ↔ Bouguet conversion is the one OpenCV itself applies: `projectPoints` with the
/// converted (K, dist, R, T) puts a left-frame point where momac's camera model puts it in the
/// right image, and `Rodrigues(R)` is Bouguet's `om`.
#[test]
fn converted_parameters_project_like_opencv_project_points() {
    let rig = StereoRig::thesis();
    let (r, t) = opencv_extrinsics(&rig.right_from_left);
    let r_mat = Mat::from_slice_2d(&r).unwrap();
    let mut rvec = Mat::default();
    calib3d::rodrigues_def(&r_mat, &mut rvec).unwrap();
    let om = momac_calibrate::convert::bouguet_extrinsics(&rig.right_from_left).0;
    for (i, om_i) in om.iter().enumerate() {
        let cv_om = *rvec.at::<f64>(i as i32).unwrap();
        assert!((cv_om - om_i).abs() < 1e-12, "om[{i}]: {cv_om} vs {om_i}");
    }
    let tvec = Mat::from_slice(&t).unwrap().try_clone().unwrap();
    let mut rng = Rng(77);
    let points = visible_points(&rig, &mut rng, 200);
    let object: Vector<core::Point3d> = points
        .iter()
        .map(|(p, _, _)| core::Point3d::new(p.x, p.y, p.z))
        .collect();
    let mut projected = Vector::<Point2d>::new();
    calib3d::project_points_def(
        &object,
        &rvec,
        &tvec,
        &k_mat(&rig.right),
        &dist_mat(&rig.right),
        &mut projected,
    )
    .unwrap();
    let mut worst: f64 = 0.0;
    for ((_, _, ours), theirs) in points.iter().zip(projected.iter()) {
        worst = worst.max((ours.u - theirs.x).hypot(ours.v - theirs.y));
    }
    eprintln!(
        "right camera: momac projection vs projectPoints(K, dist, R, T) worst {worst:.2e} px"
    );
    assert!(worst < 1e-6, "{worst} px");
}
