//! Bad files: every error names the file, the key and the line.

use std::path::{Path, PathBuf};

use super::*;

fn shipped(name: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config")
        .join(name);
    std::fs::read_to_string(path).unwrap()
}

/// The shipped file with one line replaced; returns the text and the 1-based line changed.
fn edit(name: &str, find: &str, replace: &str) -> (Source, usize) {
    let text = shipped(name);
    let line = 1 + text[..text
        .find(find)
        .unwrap_or_else(|| panic!("{find} not in {name}"))]
        .matches('\n')
        .count();
    (
        Source::from_text(name, text.replacen(find, replace, 1)),
        line,
    )
}

fn assert_names(err: &ConfigError, key: &str, line: usize) {
    let p = err
        .problems
        .iter()
        .find(|p| p.key.as_deref() == Some(key))
        .unwrap_or_else(|| panic!("no problem names `{key}`: {err}"));
    assert_eq!(p.line, Some(line), "{err}");
    let text = err.to_string();
    assert!(text.contains(&format!(":{line}: `{key}`: ")), "{text}");
}

/// File, text to find, its replacement, the key the error must name, the parser.
type Case = (
    &'static str,
    &'static str,
    &'static str,
    &'static str,
    Parser,
);
type Parser = fn(&Source) -> Result<(), ConfigError>;

#[test]
fn out_of_range_values_name_key_and_line() {
    let cases: [Case; 8] = [
        (
            "robot.toml",
            "l1_mm = 300.0",
            "l1_mm = -300.0",
            "arm.l1_mm",
            |s| parse_robot(s).map(drop),
        ),
        (
            "robot.toml",
            "track_width_mm = 320.0",
            "track_width_mm = 0.0",
            "drive.track_width_mm",
            |s| parse_robot(s).map(drop),
        ),
        (
            "robot.toml",
            "pwm_limit = 512",
            "pwm_limit = 600",
            "servos.pwm_limit",
            |s| parse_robot(s).map(drop),
        ),
        (
            "rig.toml",
            "cc_px = [327.31297",
            "cc_px = [927.31297",
            "left.cc_px[0]",
            |s| parse_rig(s).map(drop),
        ),
        (
            "rig.toml",
            "[0.0, 0.0, 1.0, 82.0]",
            "[0.0, 0.0, 2.0, 82.0]",
            "arm_from_left.rows[0]",
            |s| parse_rig(s).map(drop),
        ),
        (
            "controller.toml",
            "threshold = 200",
            "threshold = 255",
            "segment.threshold",
            |s| parse_controller(s).map(drop),
        ),
        (
            "controller.toml",
            "beta = 0.3",
            "beta = 3.5",
            "prediction.beta",
            |s| parse_controller(s).map(drop),
        ),
        (
            "timing.toml",
            "control_period_ms = 20.0",
            "control_period_ms = 50.0",
            "control_period_ms",
            |s| parse_timing(s).map(drop),
        ),
    ];
    for (file, find, replace, key, parse) in cases {
        let (source, line) = edit(file, find, replace);
        let err = parse(&source).expect_err(key);
        assert_names(&err, key, line);
        assert!(err.to_string().starts_with(file), "{err}");
    }
}

/// The values the stages used to refuse when a config was built by hand: the loader refuses
/// them, naming key and line, and the typed configs cannot hold them any other way.
#[test]
fn values_the_stages_cannot_use_are_refused_by_loading() {
    let cases: [(&str, &str, &str); 17] = [
        ("threshold = 200", "threshold = 255", "segment.threshold"),
        ("min_area_px = 4 ", "min_area_px = 0", "segment.min_area_px"),
        (
            "elongation_ratio = 2.0",
            "elongation_ratio = 0.5",
            "segment.elongation_ratio",
        ),
        (
            "elongation_ratio = 2.0",
            "elongation_ratio = inf",
            "segment.elongation_ratio",
        ),
        (
            "elongation_ratio = 2.0",
            "elongation_ratio = nan",
            "segment.elongation_ratio",
        ),
        ("alpha = 0.5", "alpha = 0.0", "prediction.alpha"),
        ("alpha = 0.5", "alpha = 1.5", "prediction.alpha"),
        ("beta = 0.3", "beta = nan", "prediction.beta"),
        (
            "kalman_measurement_noise_mm = 2.0",
            "kalman_measurement_noise_mm = 0.0",
            "prediction.kalman_measurement_noise_mm",
        ),
        (
            "kalman_accel_noise = 2500.0",
            "kalman_accel_noise = -1.0",
            "prediction.kalman_accel_noise",
        ),
        (
            "max_extrapolation_ms = 1000.0",
            "max_extrapolation_ms = 0.0",
            "prediction.max_extrapolation_ms",
        ),
        (
            "angular_width_px = 160.0",
            "angular_width_px = 0.0",
            "platform.angular_width_px",
        ),
        (
            "grip_tolerance_mm = 15.0",
            "grip_tolerance_mm = nan",
            "sequencer.grip_tolerance_mm",
        ),
        (
            "epipolar_tolerance_px = 3.0",
            "epipolar_tolerance_px = 0.0",
            "triangulation.epipolar_tolerance_px",
        ),
        (
            "max_range_mm = 6000.0",
            "max_range_mm = -1.0",
            "triangulation.max_range_mm",
        ),
        (
            "ceiling_mm = 1200.0",
            "ceiling_mm = nan",
            "triangulation.ceiling_mm",
        ),
        (
            "skew_velocity_max_gap_ms = 400.0",
            "skew_velocity_max_gap_ms = 0.0",
            "triangulation.skew_velocity_max_gap_ms",
        ),
    ];
    for (find, replace, key) in cases {
        let (source, line) = edit("controller.toml", find, replace);
        let err = parse_controller(&source).expect_err(replace);
        assert_names(&err, key, line);
    }
}

/// The robot values `control` used to refuse when a robot was built by hand: the loader
/// refuses them, naming key and line, and [`RobotConfig`] cannot hold them any other way.
#[test]
fn robots_the_laws_cannot_use_are_refused_by_loading() {
    let pitch =
        "pitch = { min_deg = -90.0, max_deg = 90.0, min_pulse_us = 1000, max_pulse_us = 2000 }";
    let cases: [(&str, &str, &str); 7] = [
        ("l2_mm = 250.0", "l2_mm = 0.0", "arm.l2_mm"),
        (
            "plane_offset_mm = 0.0",
            "plane_offset_mm = nan",
            "mount.plane_offset_mm",
        ),
        (
            "rad_per_count = 0.0087",
            "rad_per_count = 0.0",
            "pots.link1.rad_per_count",
        ),
        (
            "offset_rad = -3.3175",
            "offset_rad = inf",
            "pots.link2.offset_rad",
        ),
        (
            pitch,
            "pitch = { min_deg = -90.0, max_deg = 90.0, min_pulse_us = 1000, max_pulse_us = 900 }",
            "servos.pitch.max_pulse_us",
        ),
        (
            pitch,
            "pitch = { min_deg = 90.0, max_deg = 90.0, min_pulse_us = 1000, max_pulse_us = 2000 }",
            "servos.pitch.max_deg",
        ),
        (
            "finger_closed_us = 2000",
            "finger_closed_us = 1000",
            "servos.finger_closed_us",
        ),
    ];
    for (find, replace, key) in cases {
        let (source, line) = edit("robot.toml", find, replace);
        let err = parse_robot(&source).expect_err(replace);
        assert_names(&err, key, line);
    }
}

#[test]
fn robot_setters_apply_the_loaders_rules() {
    use crate::geometry::{ArmGeometry, ArmMount, DriveGeometry, PotCalibration};

    let robot = RobotConfig::default();
    let short = ServoRange {
        max_pulse_us: 900,
        ..ServoRange::HOBBY_180
    };
    let err = robot.clone().with_pitch_servo(short).unwrap_err();
    assert!(
        err.to_string()
            .starts_with("(set in code): `servos.pitch.max_pulse_us`: must be"),
        "{err}"
    );
    let empty = ServoRange {
        max_rad: ServoRange::HOBBY_180.min_rad,
        ..ServoRange::HOBBY_180
    };
    assert!(
        robot
            .clone()
            .with_roll_servo(empty)
            .unwrap_err()
            .mentions("servos.roll.max_deg")
    );
    assert!(robot.clone().with_roll_servo(ServoRange::HOBBY_180).is_ok());
    let arm = ArmGeometry {
        l1_mm: 300.0,
        l2_mm: -1.0,
    };
    assert!(
        robot
            .clone()
            .with_arm(arm)
            .unwrap_err()
            .mentions("arm.l2_mm")
    );
    let mount = ArmMount {
        plane_offset_mm: f64::NAN,
        ..robot.mount()
    };
    assert!(robot.clone().with_mount(mount).is_err());
    let drive = DriveGeometry {
        wheel_radius_mm: 0.0,
        ..robot.drive()
    };
    assert!(robot.clone().with_drive(drive).is_err());
    assert!(robot.clone().with_wheel_emf_counts_per_rad_s(0.0).is_err());
    let flat = PotCalibration {
        rad_per_count: 0.0,
        offset_rad: 0.0,
    };
    let err = robot
        .clone()
        .with_pots([robot.pots()[0], flat])
        .unwrap_err();
    assert!(err.mentions("pots.link2.rad_per_count"), "{err}");
    let stuck = FingerPulses {
        open_us: 1500,
        closed_us: 1500,
    };
    assert!(robot.clone().with_fingers(stuck).is_err());
    assert!(robot.clone().with_pwm_limit(0).is_err());
    assert_eq!(robot.clone().with_pwm_limit(256).unwrap().pwm_limit(), 256);
}

#[test]
fn a_fixed_reference_column_outside_the_image_is_refused() {
    let dir = tempdir("column");
    for f in ["robot.toml", "rig.toml", "timing.toml"] {
        std::fs::write(dir.join(f), shipped(f)).unwrap();
    }
    let controller = shipped("controller.toml")
        .replace(
            "reference_column = \"depth\"",
            "reference_column = \"fixed\"",
        )
        .replace("fixed_column_px = 513.0", "fixed_column_px = 700.0");
    std::fs::write(dir.join("controller.toml"), &controller).unwrap();
    let err = Config::load(&ConfigPaths::in_dir(&dir)).unwrap_err();
    let line = 1 + controller[..controller.find("fixed_column_px").unwrap()]
        .matches('\n')
        .count();
    assert_names(&err, "platform.fixed_column_px", line);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn setters_apply_the_loaders_rules() {
    let segment = SegmentConfig::default();
    let err = segment.with_threshold(255).unwrap_err();
    assert!(err.mentions("segment.threshold"), "{err}");
    assert!(
        err.to_string()
            .starts_with("(set in code): `segment.threshold`: must be 0..=254"),
        "{err}"
    );
    assert!(segment.with_min_area_px(0).is_err());
    assert!(segment.with_elongation_ratio(0.5).is_err());
    assert!(segment.with_elongation_ratio(f64::NAN).is_err());
    assert!(segment.with_tracking_gate_px(0).is_err());
    assert_eq!(segment.with_threshold(254).unwrap().threshold(), 254);
    let prediction = PredictionConfig::default();
    assert!(prediction.with_alpha_beta(0.0, 0.3).is_err());
    assert!(prediction.with_alpha_beta(0.5, 3.0).is_err());
    // β = 2 lies inside 4 − 2α for α < 1, but the filter is held to β < 2.
    assert!(prediction.with_alpha_beta(0.5, 2.0).is_err());
    assert!(prediction.with_alpha_beta(0.5, 1.9).is_ok());
    assert!(prediction.with_kalman_noise(2500.0, 0.0).is_err());
    assert!(
        prediction
            .with_max_extrapolation(std::time::Duration::ZERO)
            .is_err()
    );
    let platform = PlatformConfig::default();
    assert!(
        platform
            .with_reference_column(ReferenceColumn::Fixed {
                column_px: f64::NAN
            })
            .is_err()
    );
    let sequencer = SequencerConfig::default();
    assert!(
        sequencer
            .with_grip_dwell(std::time::Duration::from_secs(61))
            .is_err()
    );
}

#[test]
fn elongated_is_strictly_above_the_ratio() {
    use crate::msg::CameraBlob;
    let cfg = SegmentConfig::default(); // ratio 2
    let blob = |major_axis_px, minor_axis_px| CameraBlob {
        seen: 1,
        major_axis_px,
        minor_axis_px,
        ..CameraBlob::default()
    };
    assert!(cfg.is_elongated(&blob(9.0, 3.0)));
    assert!(
        !cfg.is_elongated(&blob(6.0, 3.0)),
        "equal to the ratio: compact"
    );
    assert!(!cfg.is_elongated(&blob(5.0, 3.0)));
    // A one-pixel-wide line is elongated, a single pixel is not, an unseen blob never is.
    assert!(cfg.is_elongated(&blob(5.0, 0.0)));
    assert!(!cfg.is_elongated(&blob(0.0, 0.0)));
    assert!(!cfg.is_elongated(&CameraBlob::default()));
}

#[test]
fn every_problem_is_listed_not_just_the_first() {
    let text = shipped("robot.toml")
        .replace("l1_mm = 300.0", "l1_mm = 0.0")
        .replace("wheel_radius_mm = 50.0", "wheel_radius_mm = nan");
    let err = parse_robot(&Source::from_text("robot.toml", text)).unwrap_err();
    assert!(
        err.mentions("arm.l1_mm") && err.mentions("drive.wheel_radius_mm"),
        "{err}"
    );
}

#[test]
fn wrong_types_name_key_and_line() {
    let (source, line) = edit("robot.toml", "l2_mm = 250.0", "l2_mm = \"250\"");
    let err = parse_robot(&source).unwrap_err();
    assert_names(&err, "arm.l2_mm", line);
}

#[test]
fn unknown_keys_are_rejected_with_their_line() {
    // A typo must not silently leave the real key at a default.
    let (source, line) = edit("controller.toml", "min_area_px = 4 ", "min_aera_px = 4 ");
    let err = parse_controller(&source).unwrap_err();
    assert_eq!(err.problems[0].line, Some(line), "{err}");
    assert!(err.problems[0].message.contains("min_aera_px"), "{err}");
}

#[test]
fn missing_keys_are_rejected() {
    let (source, _) = edit("timing.toml", "stats_period_ms = 1000.0", "");
    let err = parse_timing(&source).unwrap_err();
    assert!(err.to_string().contains("stats_period_ms"), "{err}");
}

#[test]
fn unknown_method_names_are_rejected_with_their_line() {
    let (source, line) = edit(
        "controller.toml",
        "method = \"linear\"",
        "method = \"quadratic\"",
    );
    let err = parse_controller(&source).unwrap_err();
    assert_eq!(err.problems[0].line, Some(line), "{err}");
    assert_eq!(
        err.problems[0].key.as_deref(),
        Some("prediction.method"),
        "{err}"
    );
}

#[test]
fn syntax_errors_name_the_line() {
    let (source, line) = edit("rig.toml", "width_px = 640", "width_px = = 640");
    let err = parse_rig(&source).unwrap_err();
    assert_eq!(err.problems[0].line, Some(line), "{err}");
}

#[test]
fn cross_file_inconsistency_names_the_dependent_key() {
    let dir = tempdir("cross");
    for f in ["robot.toml", "rig.toml", "controller.toml", "timing.toml"] {
        std::fs::write(dir.join(f), shipped(f)).unwrap();
    }
    // An arm of 200 + 200 mm cannot reach a target the platform parks 500 mm away.
    let robot = shipped("robot.toml")
        .replace("l1_mm = 300.0", "l1_mm = 200.0")
        .replace("l2_mm = 250.0", "l2_mm = 200.0");
    std::fs::write(dir.join("robot.toml"), robot).unwrap();
    let err = Config::load(&ConfigPaths::in_dir(&dir)).unwrap_err();
    let line = 1 + shipped("controller.toml")
        [..shipped("controller.toml").find("stop_distance_mm").unwrap()]
        .matches('\n')
        .count();
    assert_names(&err, "platform.stop_distance_mm", line);
    assert!(err.file.ends_with("controller.toml"));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn unreadable_file_says_which() {
    let err = load_robot("/nonexistent/momac/robot.toml").unwrap_err();
    assert!(
        err.to_string()
            .starts_with("/nonexistent/momac/robot.toml: cannot read"),
        "{err}"
    );
}

fn tempdir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("momac-config-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn search_and_tracking_values_are_checked_with_key_and_line() {
    for (find, replace, key) in [
        (
            "turn_rate_deg_s = 20.0",
            "turn_rate_deg_s = 0.0",
            "search.turn_rate_deg_s",
        ),
        (
            "turn_rate_deg_s = 20.0",
            "turn_rate_deg_s = nan",
            "search.turn_rate_deg_s",
        ),
        ("pause_ms = 1000.0", "pause_ms = -5.0", "search.pause_ms"),
        (
            "give_up_after_turns = 2",
            "give_up_after_turns = 101",
            "search.give_up_after_turns",
        ),
        (
            "track_integral_ms = 1500.0",
            "track_integral_ms = -1.0",
            "platform.track_integral_ms",
        ),
        (
            "unreachable_after_ms = 3000.0",
            "unreachable_after_ms = 0.0",
            "sequencer.unreachable_after_ms",
        ),
    ] {
        let (source, line) = edit("controller.toml", find, replace);
        let err = parse_controller(&source).expect_err(replace);
        assert_names(&err, key, line);
    }
    // Not a direction: a type error on its line.
    let (source, line) = edit(
        "controller.toml",
        "default_direction = \"left\"",
        "default_direction = \"up\"",
    );
    let err = parse_controller(&source).unwrap_err();
    assert_eq!(err.problems[0].line, Some(line), "{err}");
    // Setters: the same rules.
    let s = SearchConfig::default();
    assert!(s.with_turn_rate_deg_s(0.0).is_err());
    assert!(s.with_turn_rate_deg_s(400.0).is_err());
    assert!(s.with_pause(std::time::Duration::from_secs(61)).is_err());
    assert!(s.with_give_up_after_turns(101).is_err());
    assert_eq!(
        s.with_give_up_after_turns(0).unwrap().give_up_after_turns(),
        None
    );
    let full = s.with_turn_rate_deg_s(30.0).unwrap().full_turn();
    assert!((full.as_secs_f64() - 12.0).abs() < 1e-9, "{full:?}");
    assert!(
        PlatformConfig::default()
            .with_track_integral(std::time::Duration::from_secs(61))
            .is_err()
    );
}

#[test]
fn a_search_faster_than_the_platform_may_turn_is_refused() {
    let dir = tempdir("search");
    for f in ["robot.toml", "rig.toml", "timing.toml"] {
        std::fs::write(dir.join(f), shipped(f)).unwrap();
    }
    // 40°/s on the 320 mm track: rim speeds of ±112 mm/s, above Δw_max = 80 mm/s.
    let controller =
        shipped("controller.toml").replace("turn_rate_deg_s = 20.0", "turn_rate_deg_s = 40.0");
    std::fs::write(dir.join("controller.toml"), &controller).unwrap();
    let err = Config::load(&ConfigPaths::in_dir(&dir)).unwrap_err();
    let line = 1 + controller[..controller.find("turn_rate_deg_s").unwrap()]
        .matches('\n')
        .count();
    assert_names(&err, "search.turn_rate_deg_s", line);
    assert!(err.to_string().contains("28.6°/s"), "{err}");
    std::fs::remove_dir_all(dir).unwrap();
}
