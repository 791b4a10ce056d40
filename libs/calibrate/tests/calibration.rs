//! Calibration recovers a known rig: checkerboard pairs rendered
//! through the Table 7.1 rig, distortion included, at 18 poses, calibrated from PNG files, and
//! the result compared with the rig they were rendered through.
#![cfg(feature = "opencv")]

use std::path::{Path, PathBuf};

use momac_calibrate::synthetic::{BoardRenderer, GreyImage, calibration_poses};
use momac_calibrate::{Board, CalibrateError, CalibrateOptions, pairs_in_dir};
use momac_triangulate::Triangulator;
use momac_types::geometry::StereoRig;
use momac_types::msg::Triangulation;
use nalgebra::Point3;
use opencv::core::{Mat, Vector};
use opencv::imgcodecs;

const POSES: usize = 18;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("momac-calibrate-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write_png(path: &Path, image: &GreyImage) {
    let mat = Mat::new_rows_cols_with_data::<u8>(
        image.height_px as i32,
        image.width_px as i32,
        &image.pixels,
    )
    .unwrap();
    assert!(imgcodecs::imwrite(path.to_str().unwrap(), &mat, &Vector::new()).unwrap());
}

/// Renders `poses` pairs into `dir` as `left_NN.png` / `right_NN.png`, plus a pair with no board
/// at all (`blank`) and a pair whose right image misses the board (`halfblank`).
fn render_into(dir: &Path, rig: &StereoRig, board: &Board, poses: usize) {
    let renderer = BoardRenderer::new(rig, 3);
    for (k, pose) in calibration_poses(rig, board, poses, 2008)
        .iter()
        .enumerate()
    {
        let (left, right) = renderer.render_pair(board, pose);
        write_png(&dir.join(format!("left_{k:02}.png")), &left);
        write_png(&dir.join(format!("right_{k:02}.png")), &right);
    }
    let blank = GreyImage {
        width_px: 640,
        height_px: 480,
        pixels: vec![120; 640 * 480],
    };
    write_png(&dir.join("left_blank.png"), &blank);
    write_png(&dir.join("right_blank.png"), &blank);
    let pose = calibration_poses(rig, board, 1, 99)[0];
    write_png(
        &dir.join("left_halfblank.png"),
        &renderer.render_pair(board, &pose).0,
    );
    write_png(&dir.join("right_halfblank.png"), &blank);
}

#[test]
fn calibration_recovers_the_table_7_1_rig_from_rendered_boards() {
    let rig = StereoRig::thesis();
    let board = Board::new(9, 6, 30.0).unwrap();
    let dir = temp_dir("recover");
    render_into(&dir, &rig, &board, POSES);

    let found = pairs_in_dir(&dir).unwrap();
    assert_eq!(found.pairs.len(), POSES + 2);
    assert!(found.unpaired.is_empty());
    let mut seen = Vec::new();
    let calibration =
        momac_calibrate::calibrate(&found.pairs, &CalibrateOptions::new(board), |p| {
            seen.push((p.index, p.total, p.report.name.clone()));
        })
        .unwrap();
    // Progress once per pair, in order.
    assert_eq!(seen.len(), POSES + 2);
    assert!(
        seen.iter()
            .enumerate()
            .all(|(i, (index, total, _))| *index == i + 1 && *total == POSES + 2)
    );

    // The pairs without a board are listed, with the reason, not dropped.
    assert_eq!(calibration.stereo_pairs.len(), POSES);
    assert_eq!(calibration.rejected.len(), 2);
    let reason = |name: &str| {
        calibration
            .rejected
            .iter()
            .find(|r| r.name == name)
            .unwrap_or_else(|| panic!("{name} not listed: {:?}", calibration.rejected))
            .reason
            .clone()
    };
    assert_eq!(
        reason("blank"),
        "left: board 9x6 not found; right: board 9x6 not found"
    );
    assert_eq!(
        reason("halfblank"),
        "right: board 9x6 not found; (left image used for the left intrinsics only)"
    );
    assert_eq!(
        (calibration.left_views, calibration.right_views),
        (POSES + 1, POSES)
    );

    let got = &calibration.rig;
    let mut report = String::new();
    for (name, truth, est) in [
        ("left", rig.left, got.left),
        ("right", rig.right, got.right),
    ] {
        let fx_pct = 100.0 * (est.fx_px - truth.fx_px).abs() / truth.fx_px;
        let fy_pct = 100.0 * (est.fy_px - truth.fy_px).abs() / truth.fy_px;
        let cc_px = (est.cx_px - truth.cx_px).hypot(est.cy_px - truth.cy_px);
        report.push_str(&format!(
            "{name}: fx {:.3} (true {:.3}, {fx_pct:.4} %), fy {:.3} (true {:.3}, {fy_pct:.4} %), \
             cc ({:.3}, {:.3}) vs ({:.3}, {:.3}) = {cc_px:.3} px, kc {:?} vs {:?}\n",
            est.fx_px,
            truth.fx_px,
            est.fy_px,
            truth.fy_px,
            est.cx_px,
            est.cy_px,
            truth.cx_px,
            truth.cy_px,
            est.distortion.kc(),
            truth.distortion.kc()
        ));
        assert!(
            fx_pct < 0.5 && fy_pct < 0.5,
            "{name} focal lengths: {report}"
        );
        assert!(cc_px < 2.0, "{name} principal point: {report}");
    }
    let baseline_error_mm = (got.baseline_mm() - rig.baseline_mm()).abs();
    let t_error_mm = (got.translation_lr() - rig.translation_lr()).norm();
    let rotation_error_rad = got
        .right_from_left
        .rotation
        .angle_to(&rig.right_from_left.rotation);
    report.push_str(&format!(
        "baseline {:.3} mm (true {:.3}, error {baseline_error_mm:.3} mm), |ΔT_LR| {t_error_mm:.3} mm, \
         rotation error {:.5}°\nRMS left {:.4} px, right {:.4} px, stereo {:.4} px\n",
        got.baseline_mm(),
        rig.baseline_mm(),
        rotation_error_rad.to_degrees(),
        calibration.left_rms_px,
        calibration.right_rms_px,
        calibration.stereo_rms_px
    ));
    eprintln!("{report}");
    assert!(baseline_error_mm < 1.0, "{report}");
    assert!(calibration.stereo_rms_px < 0.3, "{report}");
    assert!(
        calibration.left_rms_px < 0.3 && calibration.right_rms_px < 0.3,
        "{report}"
    );

    // What matters downstream: points the true rig sees at some pixels, triangulated with the
    // calibrated rig from those pixels, land close to where they are.
    let truth = Triangulator::new(rig.clone(), Triangulation::Midpoint);
    let calibrated = Triangulator::new(got.clone(), Triangulation::Midpoint);
    let mut worst_mm: f64 = 0.0;
    for p in [
        Point3::new(0.0, 0.0, 600.0),
        Point3::new(55.0, 0.0, 1000.0),
        Point3::new(150.0, -90.0, 1200.0),
        Point3::new(-80.0, 60.0, 800.0),
    ] {
        let l = rig.left.project(&p).unwrap();
        let r = rig.right.project(&rig.to_right(&p)).unwrap();
        assert!((truth.triangulate_px(l, r).unwrap().left_mm - p).norm() < 1e-6);
        let est = calibrated.triangulate_px(l, r).unwrap().left_mm;
        worst_mm = worst_mm.max((est - p).norm());
    }
    eprintln!("worst triangulation error with the calibrated rig, 0.6-1.2 m: {worst_mm:.2} mm");
    assert!(worst_mm < 10.0, "{worst_mm} mm\n{report}");

    // Written as the project's rig file and read back by the project's reader.
    let out = dir.join("rig.toml");
    calibration.write(&out).unwrap();
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.contains("stereo "), "{text}");
    assert!(text.contains("blank: left: board 9x6 not found"), "{text}");
    let back = momac_types::config::load_rig(&out).unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert!((back.left.fx_px - got.left.fx_px).abs() < 1e-5);
    assert!((back.right.cy_px - got.right.cy_px).abs() < 1e-5);
    assert!((back.baseline_mm() - got.baseline_mm()).abs() < 1e-4);
    assert_eq!(
        back.arm_from_left.translation.vector,
        rig.arm_from_left.translation.vector
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn too_few_usable_pairs_is_an_error_listing_why() {
    let rig = StereoRig::thesis();
    let board = Board::new(9, 6, 30.0).unwrap();
    let dir = temp_dir("few");
    render_into(&dir, &rig, &board, 3);
    let found = pairs_in_dir(&dir).unwrap();
    let err = momac_calibrate::calibrate(&found.pairs, &CalibrateOptions::new(board), |_| {})
        .unwrap_err();
    match &err {
        CalibrateError::TooFewPairs {
            usable,
            required,
            rejected,
        } => {
            assert_eq!((*usable, *required, rejected.len()), (3, 8, 2));
        }
        other => panic!("expected TooFewPairs, got {other:?}"),
    }
    assert!(
        err.to_string().contains("blank: left: board 9x6 not found"),
        "{err}"
    );
    // The wrong board size finds nothing.
    let wrong = Board::new(7, 5, 30.0).unwrap();
    let err = momac_calibrate::calibrate(&found.pairs, &CalibrateOptions::new(wrong), |_| {})
        .unwrap_err();
    assert!(
        matches!(err, CalibrateError::TooFewPairs { usable: 0, .. }),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
