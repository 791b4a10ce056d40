//! `momac calibrate`, the real binary: checkerboard pairs rendered through the
//! Table 7.1 rig (distortion included) at 20 poses, calibrated by the tool, and the rig file
//! it writes read back by the project's reader and compared with the rig the images came from
//! (focal lengths within 0.5 %, principal points within 2 px, baseline within
//! 1 mm, stereo RMS below 0.3 px). Also its exit codes.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("momac-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn momac(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_momac"))
        .args(args)
        .output()
        .expect("run momac")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn bad_arguments_exit_2() {
    let dir = temp_dir("args");
    let out = dir.join("rig.toml");
    // No input folder.
    let o = momac(&[
        "calibrate",
        "--board",
        "9x6",
        "--square-mm",
        "30",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    // A board that is not COLSxROWS.
    let o = momac(&[
        "calibrate",
        "--pairs",
        s(&dir),
        "--board",
        "9",
        "--square-mm",
        "30",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("expected COLSxROWS"),
        "{}",
        text(&o.stderr)
    );
    // An output that exists is not overwritten without --force.
    std::fs::write(&out, "keep me").unwrap();
    let o = momac(&[
        "calibrate",
        "--pairs",
        s(&dir),
        "--board",
        "9x6",
        "--square-mm",
        "30",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("pass --force"),
        "{}",
        text(&o.stderr)
    );
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "keep me");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[cfg(not(feature = "opencv"))]
#[test]
fn without_opencv_the_tool_says_how_to_get_it() {
    let dir = temp_dir("no-opencv");
    let o = momac(&[
        "calibrate",
        "--pairs",
        s(&dir),
        "--board",
        "9x6",
        "--square-mm",
        "30",
        "--out",
        s(&dir.join("rig.toml")),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = text(&o.stderr);
    assert!(
        err.contains("built without OpenCV: rebuild with --features opencv"),
        "{err}"
    );
    assert!(err.contains("scripts/install-opencv.sh"), "{err}");
    assert!(!dir.join("rig.toml").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[cfg(feature = "opencv")]
mod with_opencv {
    use super::*;
    use momac_calibrate::Board;
    use momac_calibrate::synthetic::{BoardRenderer, calibration_poses};
    use momac_types::geometry::StereoRig;

    /// Renders `count` pairs as PGM files: `left/NN.pgm` and `right/NN.pgm` when `two_dirs`,
    /// else `leftNN.pgm` / `rightNN.pgm` in `dir`.
    fn render(dir: &Path, count: usize, seed: u64, two_dirs: bool) {
        let rig = StereoRig::thesis();
        let board = Board::new(9, 6, 30.0).unwrap();
        let renderer = BoardRenderer::new(&rig, 3);
        if two_dirs {
            std::fs::create_dir_all(dir.join("left")).unwrap();
            std::fs::create_dir_all(dir.join("right")).unwrap();
        }
        for (k, pose) in calibration_poses(&rig, &board, count, seed)
            .iter()
            .enumerate()
        {
            let (l, r) = renderer.render_pair(&board, pose);
            let (lp, rp) = if two_dirs {
                (
                    dir.join(format!("left/{k:02}.pgm")),
                    dir.join(format!("right/{k:02}.pgm")),
                )
            } else {
                (
                    dir.join(format!("left{k:02}.pgm")),
                    dir.join(format!("right{k:02}.pgm")),
                )
            };
            std::fs::write(lp, l.to_pgm()).unwrap();
            std::fs::write(rp, r.to_pgm()).unwrap();
        }
    }

    #[test]
    fn momac_calibrate_recovers_the_rig_it_was_shown() {
        let dir = temp_dir("recover");
        const PAIRS: usize = 20;
        render(&dir, PAIRS, 7, true);
        // An image without a partner is listed, not silently dropped.
        std::fs::copy(dir.join("left/00.pgm"), dir.join("left/99.pgm")).unwrap();
        let out = dir.join("rig.toml");
        let o = momac(&[
            "calibrate",
            "--left",
            s(&dir.join("left")),
            "--right",
            s(&dir.join("right")),
            "--board",
            "9x6",
            "--square-mm",
            "30",
            "--image-size",
            "640x480",
            "--out",
            s(&out),
        ]);
        let (stdout, stderr) = (text(&o.stdout), text(&o.stderr));
        assert_eq!(
            o.status.code(),
            Some(0),
            "stdout:\n{stdout}\nstderr:\n{stderr}"
        );
        eprintln!("{stdout}");
        // Progress over the images on stderr, one line per pair.
        assert_eq!(stderr.matches("calibrate: [").count(), PAIRS, "{stderr}");
        assert!(
            stderr.contains("calibrate: [ 1/20] 00: left 54 corners, right 54 corners"),
            "{stderr}"
        );
        assert!(stderr.contains("skipping 99:"), "{stderr}");
        assert!(stdout.contains("99: "), "{stdout}");

        let truth = StereoRig::thesis();
        let got = momac_types::config::load_rig(&out).unwrap();
        for (name, t, g) in [
            ("left", truth.left, got.left),
            ("right", truth.right, got.right),
        ] {
            for (what, a, b) in [("fx", g.fx_px, t.fx_px), ("fy", g.fy_px, t.fy_px)] {
                let pct = 100.0 * (a - b).abs() / b;
                assert!(pct < 0.5, "{name} {what}: {a} vs {b} ({pct:.3} %)");
            }
            let cc = (g.cx_px - t.cx_px).hypot(g.cy_px - t.cy_px);
            assert!(cc < 2.0, "{name} principal point off by {cc} px");
        }
        let baseline_error = (got.baseline_mm() - truth.baseline_mm()).abs();
        assert!(baseline_error < 1.0, "baseline off by {baseline_error} mm");
        // The stereo RMS as the tool prints it.
        let rms: f64 = stdout
            .split("stereo ")
            .nth(1)
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no stereo RMS in:\n{stdout}"));
        assert!(rms < 0.3, "stereo RMS {rms} px");
        // The file says how it was made.
        let file = std::fs::read_to_string(&out).unwrap();
        assert!(
            file.starts_with("# momac stereo rig, written by `momac calibrate`"),
            "{file}"
        );
        assert!(
            file.contains("Board: 9x6 inner corners, 30 mm squares"),
            "{file}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn too_few_usable_pairs_exits_2_and_says_which() {
        let dir = temp_dir("few");
        render(&dir, 3, 11, false);
        std::fs::write(
            dir.join("left_blank.pgm"),
            momac_calibrate::synthetic::GreyImage {
                width_px: 640,
                height_px: 480,
                pixels: vec![120; 640 * 480],
            }
            .to_pgm(),
        )
        .unwrap();
        std::fs::copy(dir.join("left_blank.pgm"), dir.join("right_blank.pgm")).unwrap();
        let out = dir.join("rig.toml");
        let o = momac(&[
            "calibrate",
            "--pairs",
            s(&dir),
            "--board",
            "9x6",
            "--square-mm",
            "30",
            "--out",
            s(&out),
        ]);
        let stderr = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{stderr}");
        assert!(
            stderr.contains("only 3 usable pair(s), at least 8 needed"),
            "{stderr}"
        );
        assert!(
            stderr.contains("blank: left: board 9x6 not found; right: board 9x6 not found"),
            "{stderr}"
        );
        assert!(!out.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
