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
    let (source, line) = edit("controller.toml", "min_area_px = 12", "min_aera_px = 12");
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
