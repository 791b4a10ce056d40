//! The OpenCV calibration pipeline (feature `opencv`); see the crate doc.

use opencv::calib3d;
use opencv::core::{self, Mat, Point2f, Point3f, Size, TermCriteria, Vector};
use opencv::imgcodecs;
use opencv::imgproc;
use opencv::prelude::*;

use crate::convert::{OpenCvCamera, right_from_left};
use crate::{
    Board, CalibrateError, CalibrateOptions, Calibration, ImagePair, PairReport, Progress,
};
use momac_types::geometry::StereoRig;

fn cv(stage: &str) -> impl Fn(opencv::Error) -> CalibrateError + '_ {
    move |e| CalibrateError::OpenCv {
        stage: stage.to_owned(),
        message: e.to_string(),
    }
}

/// The refined inner corners of one image, in the board's order (see [`normalise_order`]).
pub(crate) type Corners = Vector<Point2f>;

/// Loads an image as 8-bit grey.
fn load(path: &std::path::Path) -> Result<Mat, String> {
    let Some(name) = path.to_str() else {
        return Err(format!("{}: path is not UTF-8", path.display()));
    };
    match imgcodecs::imread(name, imgcodecs::IMREAD_GRAYSCALE) {
        Ok(m) if !m.empty() => Ok(m),
        Ok(_) => Err(format!(
            "cannot read {} (missing, or not an image OpenCV decodes)",
            path.display()
        )),
        Err(e) => Err(format!("cannot read {}: {e}", path.display())),
    }
}

/// Finds and refines the board's corners in a grey image; `Err` says why not.
pub(crate) fn detect(image: &Mat, board: &Board) -> Result<Corners, String> {
    let pattern = Size::new(board.cols as i32, board.rows as i32);
    let mut corners = Corners::new();
    let found = calib3d::find_chessboard_corners(
        image,
        pattern,
        &mut corners,
        calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE,
    )
    .map_err(|e| format!("findChessboardCorners: {e}"))?;
    if !found || corners.len() != board.corner_count() {
        return Err(format!("board {}x{} not found", board.cols, board.rows));
    }
    // cornerSubPix's window must stay inside the squares around a corner, or it pulls in the
    // neighbouring corners: half-width 40 % of the smallest corner spacing, 2..=11 px.
    let spacing = smallest_spacing(&corners, board);
    let half = (spacing * 0.4).floor().clamp(2.0, 11.0) as i32;
    imgproc::corner_sub_pix(
        image,
        &mut corners,
        Size::new(half, half),
        Size::new(-1, -1),
        TermCriteria::new(
            core::TermCriteria_Type::COUNT as i32 + core::TermCriteria_Type::EPS as i32,
            100,
            1e-4,
        )
        .map_err(|e| format!("cornerSubPix: {e}"))?,
    )
    .map_err(|e| format!("cornerSubPix: {e}"))?;
    normalise_order(image, board, &mut corners)?;
    Ok(corners)
}

fn smallest_spacing(corners: &Corners, board: &Board) -> f64 {
    let (cols, rows) = (board.cols as usize, board.rows as usize);
    let at = |i: usize| corners.get(i).expect("corner_count checked");
    let mut smallest = f64::MAX;
    for j in 0..rows {
        for i in 0..cols {
            let p = at(j * cols + i);
            for q in [
                (i + 1 < cols).then(|| at(j * cols + i + 1)),
                (j + 1 < rows).then(|| at((j + 1) * cols + i)),
            ]
            .into_iter()
            .flatten()
            {
                smallest = smallest.min(((p.x - q.x) as f64).hypot((p.y - q.y) as f64));
            }
        }
    }
    smallest
}

/// `findChessboardCorners` may start at either end of the grid (the two orders differ by a
/// 180° turn of the board); the two images of a pair must agree, or `stereoCalibrate` sees the
/// board turned between the cameras. On a board with `cols + rows` odd the first inner square
/// has a colour its 180° partner does not: order the corners so that it is the dark one
/// (momac's board convention, [`Board::is_dark`]). Symmetric boards are left as detected.
fn normalise_order(image: &Mat, board: &Board, corners: &mut Corners) -> Result<(), String> {
    if !board.is_asymmetric() {
        return Ok(());
    }
    let cols = board.cols as usize;
    let at = |i: usize| corners.get(i).expect("corner_count checked");
    let centre = |a: usize, b: usize, c: usize, d: usize| {
        let (pa, pb, pc, pd) = (at(a), at(b), at(c), at(d));
        (
            (pa.x + pb.x + pc.x + pd.x) / 4.0,
            (pa.y + pb.y + pc.y + pd.y) / 4.0,
        )
    };
    // Square (0,0) and its neighbour (1,0): one dark, one light.
    let first = mean_around(image, centre(0, 1, cols, cols + 1))?;
    let next = mean_around(image, centre(1, 2, cols + 1, cols + 2))?;
    if first > next {
        let mut reversed: Vec<Point2f> = corners.to_vec();
        reversed.reverse();
        *corners = Corners::from(reversed);
    }
    Ok(())
}

/// Mean grey of the 3×3 pixels around `(u, v)`.
fn mean_around(image: &Mat, (u, v): (f32, f32)) -> Result<f64, String> {
    let (cu, cv) = (u.round() as i32, v.round() as i32);
    let mut sum = 0.0;
    let mut n = 0.0;
    for dv in -1..=1 {
        for du in -1..=1 {
            let (x, y) = (cu + du, cv + dv);
            if x >= 0 && y >= 0 && x < image.cols() && y < image.rows() {
                sum += *image
                    .at_2d::<u8>(y, x)
                    .map_err(|e| format!("reading pixels: {e}"))? as f64;
                n += 1.0;
            }
        }
    }
    Ok(if n > 0.0 { sum / n } else { 0.0 })
}

/// What one image gave.
enum View {
    Found(Corners),
    Missing(String),
}

/// See [`crate::calibrate`].
pub(crate) fn calibrate(
    pairs: &[ImagePair],
    options: &CalibrateOptions,
    mut progress: impl FnMut(&Progress<'_>),
) -> Result<Calibration, CalibrateError> {
    let board = &options.board;
    let mut size = options.image_size_px;
    let mut views: Vec<(String, View, View)> = Vec::with_capacity(pairs.len());
    let mut reports = Vec::with_capacity(pairs.len());
    for (index, pair) in pairs.iter().enumerate() {
        let mut sides = [View::Missing(String::new()), View::Missing(String::new())];
        for (slot, path) in sides.iter_mut().zip([&pair.left, &pair.right]) {
            *slot = match load(path) {
                Err(e) => View::Missing(e),
                Ok(image) => {
                    let this = (image.cols() as u32, image.rows() as u32);
                    let expected = *size.get_or_insert(this);
                    if this != expected {
                        View::Missing(format!(
                            "image is {}x{}, expected {}x{}",
                            this.0, this.1, expected.0, expected.1
                        ))
                    } else {
                        match detect(&image, board) {
                            Ok(c) => View::Found(c),
                            Err(e) => View::Missing(e),
                        }
                    }
                }
            };
        }
        let [left, right] = sides;
        let side = |v: &View| match v {
            View::Found(c) => Ok(c.len()),
            View::Missing(e) => Err(e.clone()),
        };
        let report = PairReport {
            name: pair.name.clone(),
            left: side(&left),
            right: side(&right),
        };
        progress(&Progress {
            index: index + 1,
            total: pairs.len(),
            report: &report,
        });
        reports.push(report);
        views.push((pair.name.clone(), left, right));
    }
    let rejected: Vec<_> = reports.iter().filter_map(PairReport::rejection).collect();
    let stereo_count = reports.iter().filter(|r| r.is_stereo()).count();
    if stereo_count < options.min_pairs.max(3) {
        return Err(CalibrateError::TooFewPairs {
            usable: stereo_count,
            required: options.min_pairs.max(3),
            rejected,
        });
    }
    let (width, height) = size.expect("a stereo pair was read, so the size is known");
    let image_size = Size::new(width as i32, height as i32);

    let object: Vector<Point3f> = board
        .object_points()
        .iter()
        .map(|p| Point3f::new(p.x as f32, p.y as f32, p.z as f32))
        .collect();
    let criteria = TermCriteria::new(
        core::TermCriteria_Type::COUNT as i32 + core::TermCriteria_Type::EPS as i32,
        200,
        1e-12,
    )
    .map_err(cv("TermCriteria"))?;

    // Each camera on every image where its board was found.
    let mut intrinsics = Vec::with_capacity(2);
    for side in 0..2 {
        let mut object_points = Vector::<Vector<Point3f>>::new();
        let mut image_points = Vector::<Vector<Point2f>>::new();
        for (_, l, r) in &views {
            if let View::Found(c) = if side == 0 { l } else { r } {
                object_points.push(object.clone());
                image_points.push(c.clone());
            }
        }
        let mut k = Mat::default();
        let mut dist = Mat::default();
        let mut rvecs = Vector::<Mat>::new();
        let mut tvecs = Vector::<Mat>::new();
        let rms = calib3d::calibrate_camera(
            &object_points,
            &image_points,
            image_size,
            &mut k,
            &mut dist,
            &mut rvecs,
            &mut tvecs,
            calib3d::CALIB_FIX_K3,
            criteria,
        )
        .map_err(cv("calibrateCamera"))?;
        intrinsics.push((k, dist, rms, image_points.len()));
    }

    // The extrinsics on the pairs found in both, intrinsics held.
    let mut object_points = Vector::<Vector<Point3f>>::new();
    let mut left_points = Vector::<Vector<Point2f>>::new();
    let mut right_points = Vector::<Vector<Point2f>>::new();
    let mut stereo_pairs = Vec::new();
    for (name, l, r) in &views {
        if let (View::Found(cl), View::Found(cr)) = (l, r) {
            object_points.push(object.clone());
            left_points.push(cl.clone());
            right_points.push(cr.clone());
            stereo_pairs.push(name.clone());
        }
    }
    let [
        (mut k_l, mut d_l, left_rms, left_views),
        (mut k_r, mut d_r, right_rms, right_views),
    ]: [_; 2] = intrinsics
        .try_into()
        .map_err(|_| CalibrateError::NotRepresentable("two cameras".into()))?;
    let mut r = Mat::default();
    let mut t = Mat::default();
    let mut e = Mat::default();
    let mut f = Mat::default();
    let stereo_rms = calib3d::stereo_calibrate(
        &object_points,
        &left_points,
        &right_points,
        &mut k_l,
        &mut d_l,
        &mut k_r,
        &mut d_r,
        image_size,
        &mut r,
        &mut t,
        &mut e,
        &mut f,
        if options.refine_intrinsics_in_stereo {
            calib3d::CALIB_USE_INTRINSIC_GUESS | calib3d::CALIB_FIX_K3
        } else {
            calib3d::CALIB_FIX_INTRINSIC
        },
        criteria,
    )
    .map_err(cv("stereoCalibrate"))?;

    let left = opencv_camera(&k_l, &d_l, width, height)?.camera()?;
    let right = opencv_camera(&k_r, &d_r, width, height)?.camera()?;
    let r = mat3(&r).map_err(cv("reading R"))?;
    let t = [
        mat_at(&t, 0).map_err(cv("reading T"))?,
        mat_at(&t, 1).map_err(cv("reading T"))?,
        mat_at(&t, 2).map_err(cv("reading T"))?,
    ];
    let rig = StereoRig {
        left,
        right,
        right_from_left: right_from_left(&r, &t)?,
        arm_from_left: options.arm_from_left,
    };
    Ok(Calibration {
        rig,
        board: *board,
        image_size_px: (width, height),
        left_rms_px: left_rms,
        right_rms_px: right_rms,
        stereo_rms_px: stereo_rms,
        left_views,
        right_views,
        stereo_pairs,
        rejected,
    })
}

fn mat_at(m: &Mat, i: i32) -> opencv::Result<f64> {
    m.at::<f64>(i).copied()
}

fn mat3(m: &Mat) -> opencv::Result<[[f64; 3]; 3]> {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = *m.at_2d::<f64>(i as i32, j as i32)?;
        }
    }
    Ok(out)
}

fn opencv_camera(
    k: &Mat,
    dist: &Mat,
    width: u32,
    height: u32,
) -> Result<OpenCvCamera, CalibrateError> {
    let read = cv("reading the camera matrix");
    let k = mat3(k).map_err(&read)?;
    let mut d = [0.0; 5];
    let n = dist.total() as i32;
    for (i, v) in d.iter_mut().enumerate().take(n.min(5) as usize) {
        *v = mat_at(dist, i as i32).map_err(&read)?;
    }
    Ok(OpenCvCamera {
        k,
        dist: d,
        width_px: width,
        height_px: height,
    })
}
