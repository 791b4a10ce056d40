//! Writes momac's rig file (`config/rig.toml`'s format, read by
//! `momac_types::config::load_rig`): Bouguet's convention, as Table 7.1.

use momac_types::geometry::StereoRig;
use nalgebra::Isometry3;

use crate::convert::{OpenCvCamera, bouguet_extrinsics};

/// A float as TOML reads it back: fixed `decimals`, trailing zeros trimmed (one digit kept
/// after the point), never `-0`.
fn float(value: f64, decimals: usize) -> String {
    let mut s = format!("{value:.decimals$}");
    if s.contains('.') {
        while s.ends_with('0') && !s.ends_with(".0") {
            s.pop();
        }
    }
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s = "0.0".to_owned();
    }
    s
}

fn list(values: &[f64], decimals: usize) -> String {
    let items: Vec<String> = values.iter().map(|v| float(*v, decimals)).collect();
    format!("[{}]", items.join(", "))
}

fn camera_table(name: &str, rig_camera: &momac_types::geometry::Camera) -> String {
    let b = OpenCvCamera::from_camera(rig_camera).bouguet();
    format!(
        "[{name}]\n\
         width_px = {}\n\
         height_px = {}\n\
         fc_px = {}     # focal lengths fx, fy\n\
         cc_px = {}     # principal point cx, cy\n\
         kc = {}\n",
        rig_camera.width_px,
        rig_camera.height_px,
        list(&b.fc_px, 5),
        list(&b.cc_px, 5),
        list(&b.kc[..4], 6),
    )
}

fn rows(iso: &Isometry3<f64>) -> String {
    let m = iso.to_homogeneous();
    let mut out = String::from("rows = [\n");
    for i in 0..4 {
        let row: Vec<f64> = (0..4).map(|j| m[(i, j)]).collect();
        out.push_str(&format!("  {},\n", list(&row, 9)));
    }
    out.push_str("]\n");
    out
}

/// The text of a rig file for `rig`, with `comments` (one per line, without `#`) at the top.
///
/// Precision: focal lengths and principal point to 1e-5 px, `kc` to 1e-6, `om` to 1e-8 rad,
/// `T` to 1e-5 mm, the mounting to 1e-9 — far below what a calibration resolves, and enough
/// that `arm_from_left`'s rows stay unit length to the 1e-6 the reader checks.
pub fn rig_file_text(rig: &StereoRig, comments: &[String]) -> String {
    let mut out = String::new();
    for c in comments {
        if c.is_empty() {
            out.push_str("#\n");
        } else {
            for line in c.lines() {
                out.push_str(&format!("# {line}\n"));
            }
        }
    }
    out.push_str(
        "# Camera model (SPEC §3): pinhole, skew 0, distortion kc = [k1, k2, p1, p2].\n\n",
    );
    out.push_str(&camera_table("left", &rig.left));
    out.push('\n');
    out.push_str(&camera_table("right", &rig.right));
    let (om, t) = bouguet_extrinsics(&rig.right_from_left);
    out.push_str(&format!(
        "\n[stereo]                            # right from left (Bouguet): X_R = R(om)·X_L + T\n\
         om_rad = {}\n\
         t_mm = {}\n",
        list(&om, 8),
        list(&t, 5)
    ));
    out.push_str(
        "\n[arm_from_left]                     # eq 7.22: mP = mHL · LP (Fm: x forward, y up, z right)\n",
    );
    out.push_str(&rows(&rig.arm_from_left));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::config::{Source, parse_rig};
    use momac_types::geometry::rig::isometry_from_bouguet;

    #[test]
    fn floats_are_valid_toml_and_never_negative_zero() {
        assert_eq!(float(82.0, 9), "82.0");
        assert_eq!(float(-0.0000000001, 9), "0.0");
        assert_eq!(float(-0.43031, 6), "-0.43031");
        assert_eq!(float(726.110701234, 5), "726.1107");
        assert_eq!(float(1.0, 5), "1.0");
    }

    #[test]
    fn the_thesis_rig_round_trips_through_the_project_reader() {
        let rig = StereoRig::thesis();
        let text = rig_file_text(&rig, &["written by a test".into(), String::new()]);
        assert!(text.starts_with("# written by a test\n#\n"));
        let back = parse_rig(&Source::from_text("written.toml", text.clone()))
            .unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(back.left, rig.left);
        assert_eq!(back.right, rig.right);
        let p = nalgebra::Point3::new(10.0, 20.0, 800.0);
        assert!((back.to_right(&p) - rig.to_right(&p)).norm() < 1e-6);
        assert!((back.to_arm(&p) - rig.to_arm(&p)).norm() < 1e-6);
    }

    #[test]
    fn the_written_file_matches_config_rig_toml() {
        // The file in the repository and the writer's output parse to the same rig.
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/rig.toml");
        let repo = momac_types::config::load_rig(path).unwrap();
        let text = rig_file_text(&repo, &[]);
        let written = parse_rig(&Source::from_text("written.toml", text)).unwrap();
        assert_eq!(written.left, repo.left);
        assert_eq!(written.right, repo.right);
        let (om_a, t_a) = bouguet_extrinsics(&written.right_from_left);
        let (om_b, t_b) = bouguet_extrinsics(&repo.right_from_left);
        for i in 0..3 {
            assert!((om_a[i] - om_b[i]).abs() < 1e-8 && (t_a[i] - t_b[i]).abs() < 1e-5);
        }
    }

    #[test]
    fn arbitrary_extrinsics_round_trip_to_the_written_precision() {
        let mut rig = StereoRig::thesis();
        rig.right_from_left = isometry_from_bouguet([0.3, -0.2, 0.1], [-250.123456, 7.5, -3.25]);
        rig.left.fx_px = 700.123456789;
        rig.left.distortion.k2 = 0.1234567;
        let text = rig_file_text(&rig, &[]);
        let back = parse_rig(&Source::from_text("w.toml", text)).unwrap();
        assert!((back.left.fx_px - rig.left.fx_px).abs() <= 0.5e-5);
        assert!((back.left.distortion.k2 - rig.left.distortion.k2).abs() <= 0.5e-6);
        let (om, t) = bouguet_extrinsics(&back.right_from_left);
        for (a, b) in om.iter().zip([0.3, -0.2, 0.1]) {
            assert!((a - b).abs() <= 1e-8, "{om:?}");
        }
        for (a, b) in t.iter().zip([-250.123456, 7.5, -3.25]) {
            assert!((a - b).abs() <= 0.5e-5, "{t:?}");
        }
    }
}
