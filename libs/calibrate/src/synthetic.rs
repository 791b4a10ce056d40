//! Checkerboard image pairs rendered through a known rig: ground truth for testing calibration
//! (and a way to try `momac calibrate` without a camera).
//!
//! Each pixel is rendered by *inverse* mapping through the full camera model: every
//! sub-sample position of the pixel is undistorted ([`Camera::undistort`], the exact inverse
//! of the projection with Bouguet distortion), its ray intersected with the board plane, and
//! the square found there gives the colour; the pixel is the mean of its `s × s` sub-samples
//! (box-filter antialiasing), so a corner's sub-pixel position survives in the grey values as
//! it does in a real, slightly blurred image. The rays are computed once per camera, so a
//! pair costs one ray–plane intersection per sub-sample.

use momac_types::geometry::{Camera, StereoRig};
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};

use crate::Board;

/// Grey value of the dark squares.
pub const DARK: u8 = 35;
/// Grey value of the light squares and of the board's white margin.
pub const LIGHT: u8 = 215;
/// Grey value outside the board.
pub const BACKGROUND: u8 = 120;
/// Width of the light margin around the outer squares, in squares.
pub const MARGIN_SQUARES: f64 = 0.75;

/// An 8-bit grey image, rows top to bottom, tightly packed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GreyImage {
    /// Width, px.
    pub width_px: u32,
    /// Height, px.
    pub height_px: u32,
    /// `width × height` bytes.
    pub pixels: Vec<u8>,
}

impl GreyImage {
    /// The grey value at column `u`, row `v`.
    pub fn at(&self, u: u32, v: u32) -> u8 {
        self.pixels[(v * self.width_px + u) as usize]
    }

    /// The image as a binary PGM (`P5`), which OpenCV's `imread` reads: a lossless file format
    /// that needs no image library to write.
    pub fn to_pgm(&self) -> Vec<u8> {
        let mut out = format!("P5\n{} {}\n255\n", self.width_px, self.height_px).into_bytes();
        out.extend_from_slice(&self.pixels);
        out
    }
}

/// Renders checkerboard pairs as the rig's two cameras see them.
#[derive(Debug, Clone)]
pub struct BoardRenderer {
    rig: StereoRig,
    supersample: u32,
    /// Per camera: the undistorted normalised ray of every sub-sample (`None` where the lens
    /// model has no inverse), row-major by pixel then sub-sample.
    rays: [Vec<Option<[f64; 2]>>; 2],
}

impl BoardRenderer {
    /// A renderer for `rig`, averaging `supersample × supersample` sub-samples per pixel
    /// (1..=8; 3 is plenty for sub-pixel corner accuracy).
    pub fn new(rig: &StereoRig, supersample: u32) -> Self {
        let supersample = supersample.clamp(1, 8);
        let rays_of = |cam: &Camera| {
            let s = supersample as usize;
            let mut rays =
                Vec::with_capacity(cam.width_px as usize * cam.height_px as usize * s * s);
            for v in 0..cam.height_px {
                for u in 0..cam.width_px {
                    for sy in 0..s {
                        for sx in 0..s {
                            // Pixel (u, v) covers [u − ½, u + ½] × [v − ½, v + ½].
                            let du = (sx as f64 + 0.5) / s as f64 - 0.5;
                            let dv = (sy as f64 + 0.5) / s as f64 - 0.5;
                            rays.push(undistort(cam, u as f64 + du, v as f64 + dv));
                        }
                    }
                }
            }
            rays
        };
        // One camera per thread: the ray maps are the renderer's whole set-up cost.
        let (left, right) = std::thread::scope(|scope| {
            let right = scope.spawn(|| rays_of(&rig.right));
            (rays_of(&rig.left), right.join().expect("ray map thread"))
        });
        Self {
            rays: [left, right],
            rig: rig.clone(),
            supersample,
        }
    }

    /// The rig rendered through.
    pub fn rig(&self) -> &StereoRig {
        &self.rig
    }

    /// The left and right images of `board` placed at `board_to_left` (board frame → left
    /// camera frame, mm).
    pub fn render_pair(
        &self,
        board: &Board,
        board_to_left: &Isometry3<f64>,
    ) -> (GreyImage, GreyImage) {
        let left_from_right = self.rig.left_from_right();
        (
            self.render(
                0,
                &self.rig.left,
                board,
                board_to_left,
                &Isometry3::identity(),
            ),
            self.render(1, &self.rig.right, board, board_to_left, &left_from_right),
        )
    }

    fn render(
        &self,
        index: usize,
        cam: &Camera,
        board: &Board,
        board_to_left: &Isometry3<f64>,
        left_from_cam: &Isometry3<f64>,
    ) -> GreyImage {
        // Everything in the board frame: camera centre and the map from a camera ray (x, y, 1)
        // to its direction.
        let board_from_cam = board_to_left.inverse() * left_from_cam;
        let origin = board_from_cam.translation.vector;
        let m: Matrix3<f64> = board_from_cam.rotation.to_rotation_matrix().into_inner();
        let s = board.square_mm;
        let (x_min, x_max) = (
            -(1.0 + MARGIN_SQUARES) * s,
            (board.cols as f64 + MARGIN_SQUARES) * s,
        );
        let (y_min, y_max) = (
            -(1.0 + MARGIN_SQUARES) * s,
            (board.rows as f64 + MARGIN_SQUARES) * s,
        );
        let grey_at = |ray: &Option<[f64; 2]>| -> f64 {
            let Some([x, y]) = *ray else {
                return BACKGROUND as f64;
            };
            let d = Vector3::new(
                m[(0, 0)] * x + m[(0, 1)] * y + m[(0, 2)],
                m[(1, 0)] * x + m[(1, 1)] * y + m[(1, 2)],
                m[(2, 0)] * x + m[(2, 1)] * y + m[(2, 2)],
            );
            if d.z.abs() < 1e-12 {
                return BACKGROUND as f64;
            }
            let lambda = -origin.z / d.z;
            if lambda <= 0.0 {
                return BACKGROUND as f64;
            }
            let (bx, by) = (origin.x + lambda * d.x, origin.y + lambda * d.y);
            if !(x_min..=x_max).contains(&bx) || !(y_min..=y_max).contains(&by) {
                return BACKGROUND as f64;
            }
            let (i, j) = ((bx / s).floor() as i64, (by / s).floor() as i64);
            let on_squares =
                (-1..board.cols as i64).contains(&i) && (-1..board.rows as i64).contains(&j);
            if on_squares && Board::is_dark(i, j) {
                DARK as f64
            } else {
                LIGHT as f64
            }
        };
        let n = (self.supersample * self.supersample) as usize;
        let pixels = self.rays[index]
            .chunks_exact(n)
            .map(|samples| {
                let sum: f64 = samples.iter().map(grey_at).sum();
                (sum / n as f64).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        GreyImage {
            width_px: cam.width_px,
            height_px: cam.height_px,
            pixels,
        }
    }
}

/// [`Camera::undistort`] of the pixel `(u, v)`, written with scalars: the same Newton
/// iteration on the same polynomial (SPEC §3), without the small-matrix machinery that makes
/// it slow in unoptimised test builds, where the renderer solves millions of them. A unit
/// test holds it equal to [`Camera::undistort`]; where it does not converge it defers to it.
fn undistort(cam: &Camera, u: f64, v: f64) -> Option<[f64; 2]> {
    let d = cam.distortion;
    let (tx, ty) = ((u - cam.cx_px) / cam.fx_px, (v - cam.cy_px) / cam.fy_px);
    let (mut x, mut y) = (tx, ty);
    for _ in 0..30 {
        let r2 = x * x + y * y;
        let radial = 1.0 + d.k1 * r2 + d.k2 * r2 * r2;
        let fx = x * radial + 2.0 * d.p1 * x * y + d.p2 * (r2 + 2.0 * x * x) - tx;
        let fy = y * radial + d.p1 * (r2 + 2.0 * y * y) + 2.0 * d.p2 * x * y - ty;
        let dr = 2.0 * (d.k1 + 2.0 * d.k2 * r2);
        let j11 = radial + x * x * dr + 2.0 * d.p1 * y + 6.0 * d.p2 * x;
        let j12 = x * y * dr + 2.0 * d.p1 * x + 2.0 * d.p2 * y;
        let j22 = radial + y * y * dr + 6.0 * d.p1 * y + 2.0 * d.p2 * x;
        let det = j11 * j22 - j12 * j12;
        if det <= 1e-9 {
            break;
        }
        let (sx, sy) = ((j22 * fx - j12 * fy) / det, (j11 * fy - j12 * fx) / det);
        x -= sx;
        y -= sy;
        if sx.hypot(sy) < 1e-12 {
            return Some([x, y]);
        }
    }
    cam.undistort(momac_types::geometry::Pixel::new(u, v))
        .map(|n| [n.x, n.y])
}

/// Whether the whole board, margin included, is inside both images with `margin_px` to spare,
/// on the side of the lens model where it is invertible.
pub fn visible_in_both(
    rig: &StereoRig,
    board: &Board,
    board_to_left: &Isometry3<f64>,
    margin_px: f64,
) -> bool {
    let s = board.square_mm;
    let (x0, x1) = (
        -(1.0 + MARGIN_SQUARES) * s,
        (board.cols as f64 + MARGIN_SQUARES) * s,
    );
    let (y0, y1) = (
        -(1.0 + MARGIN_SQUARES) * s,
        (board.rows as f64 + MARGIN_SQUARES) * s,
    );
    const STEPS: usize = 24;
    let mut outline = Vec::with_capacity(4 * STEPS);
    for k in 0..STEPS {
        let t = k as f64 / STEPS as f64;
        outline.push(Point3::new(x0 + t * (x1 - x0), y0, 0.0));
        outline.push(Point3::new(x1, y0 + t * (y1 - y0), 0.0));
        outline.push(Point3::new(x1 - t * (x1 - x0), y1, 0.0));
        outline.push(Point3::new(x0, y1 - t * (y1 - y0), 0.0));
    }
    outline.iter().all(|q| {
        let p_left = board_to_left * q;
        [(rig.left, p_left), (rig.right, rig.to_right(&p_left))]
            .iter()
            .all(|(cam, p)| {
                let Some(px) = cam.project(p) else {
                    return false;
                };
                let inside = px.u >= margin_px
                    && px.v >= margin_px
                    && px.u <= cam.width_px as f64 - 1.0 - margin_px
                    && px.v <= cam.height_px as f64 - 1.0 - margin_px;
                // Beyond the fold of the distortion polynomial the image is not a lens image.
                let invertible = cam
                    .undistort(px)
                    .is_some_and(|n| (n - Vector2::new(p.x / p.z, p.y / p.z)).norm() < 1e-6);
                inside && invertible
            })
    })
}

/// A board pose: centre of the inner-corner grid at `centre_mm` in the left camera frame,
/// turned by `pitch` (about x), `yaw` (about y), `roll` (about z), rad, from facing the
/// camera squarely (board x along image right, y along image down).
pub fn board_pose(
    board: &Board,
    centre_mm: Point3<f64>,
    pitch_rad: f64,
    yaw_rad: f64,
    roll_rad: f64,
) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_euler_angles(pitch_rad, yaw_rad, roll_rad);
    let grid_centre = Vector3::new(
        (board.cols - 1) as f64 * board.square_mm / 2.0,
        (board.rows - 1) as f64 * board.square_mm / 2.0,
        0.0,
    );
    let t = centre_mm.coords - rotation * grid_centre;
    Isometry3::from_parts(Translation3::from(t), rotation)
}

/// `count` varied board poses, all fully visible to both cameras: 0.55–1.25 m away, tilted
/// up to ±35° about each in-plane axis and ±20° in-plane, spread across the shared field of
/// view so that the corners sample the lens's distortion out to the image edges. Deterministic
/// for a `seed`. Fewer than `count` only if the rig can hardly see anything.
pub fn calibration_poses(
    rig: &StereoRig,
    board: &Board,
    count: usize,
    seed: u64,
) -> Vec<Isometry3<f64>> {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut uniform = move |lo: f64, hi: f64| {
        // PCG-style LCG step; the top 53 bits as a fraction.
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        lo + (hi - lo) * ((state >> 11) as f64 / (1u64 << 53) as f64)
    };
    // The middle of the baseline, where both cameras look.
    let mid_x = rig.translation_lr().x / 2.0;
    let mut poses = Vec::with_capacity(count);
    for _ in 0..count * 400 {
        if poses.len() == count {
            break;
        }
        let z = uniform(550.0, 1250.0);
        let spread = z / 1000.0;
        let centre = Point3::new(
            mid_x + uniform(-260.0, 260.0) * spread,
            uniform(-200.0, 200.0) * spread,
            z,
        );
        let deg = std::f64::consts::PI / 180.0;
        let pose = board_pose(
            board,
            centre,
            uniform(-35.0, 35.0) * deg,
            uniform(-35.0, 35.0) * deg,
            uniform(-20.0, 20.0) * deg,
        );
        if visible_in_both(rig, board, &pose, 4.0) {
            poses.push(pose);
        }
    }
    poses
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pgm_has_header_and_pixels() {
        let image = GreyImage {
            width_px: 3,
            height_px: 2,
            pixels: vec![1, 2, 3, 4, 5, 6],
        };
        assert_eq!(image.to_pgm(), b"P5\n3 2\n255\n\x01\x02\x03\x04\x05\x06");
        assert_eq!(image.at(2, 1), 6);
    }

    #[test]
    fn the_scalar_undistortion_is_the_camera_models() {
        let rig = StereoRig::thesis();
        for cam in [rig.left, rig.right] {
            let mut worst: f64 = 0.0;
            for v in (0..480).step_by(7) {
                for u in (0..640).step_by(7) {
                    let (u, v) = (u as f64 + 0.25, v as f64 - 0.25);
                    let a = undistort(&cam, u, v).unwrap();
                    let b = cam
                        .undistort(momac_types::geometry::Pixel::new(u, v))
                        .unwrap();
                    worst = worst.max((a[0] - b.x).hypot(a[1] - b.y));
                }
            }
            assert!(worst < 1e-12, "worst difference {worst}");
        }
    }

    #[test]
    fn a_board_facing_the_camera_shows_its_squares_where_the_model_projects_them() {
        let rig = StereoRig::thesis();
        let board = Board::new(9, 6, 30.0).unwrap();
        let renderer = BoardRenderer::new(&rig, 2);
        let pose = board_pose(&board, Point3::new(55.0, 0.0, 800.0), 0.0, 0.0, 0.0);
        assert!(visible_in_both(&rig, &board, &pose, 4.0));
        let (left, right) = renderer.render_pair(&board, &pose);
        for (cam, image, to_cam) in [
            (rig.left, &left, Isometry3::identity()),
            (rig.right, &right, rig.right_from_left),
        ] {
            // Centres of squares (0,0) (dark) and (1,0) (light), and a point far outside.
            for (q, expected) in [
                (Point3::new(15.0, 15.0, 0.0), DARK),
                (Point3::new(45.0, 15.0, 0.0), LIGHT),
            ] {
                let px = cam.project(&(to_cam * (pose * q))).unwrap();
                assert_eq!(image.at(px.u.round() as u32, px.v.round() as u32), expected);
            }
            assert_eq!(image.at(2, 2), BACKGROUND);
        }
    }

    #[test]
    fn poses_are_varied_and_visible() {
        let rig = StereoRig::thesis();
        let board = Board::new(9, 6, 30.0).unwrap();
        let poses = calibration_poses(&rig, &board, 20, 7);
        assert_eq!(poses.len(), 20);
        let depths: Vec<f64> = poses.iter().map(|p| p.translation.vector.z).collect();
        let spread = depths.iter().cloned().fold(f64::MIN, f64::max)
            - depths.iter().cloned().fold(f64::MAX, f64::min);
        assert!(spread > 150.0, "depths {depths:?}");
        assert!(poses.iter().all(|p| visible_in_both(&rig, &board, p, 4.0)));
        // Deterministic.
        assert_eq!(poses, calibration_poses(&rig, &board, 20, 7));
    }
}
