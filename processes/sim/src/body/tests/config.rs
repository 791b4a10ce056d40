//! `config/physics.toml`: it parses, equals `BodyParams::default()`, and a bad file names its
//! key and line.

use std::path::{Path, PathBuf};

use crate::body::{BodyParams, DEFAULT_EMF_COUNTS_PER_RAD_S, load_physics, parse_physics};
use crate::firmware::MotorPolarity;

fn shipped_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/physics.toml")
}

fn shipped() -> String {
    std::fs::read_to_string(shipped_path()).unwrap()
}

/// The shipped text with one replacement, and the 1-based line it is on.
fn edit(find: &str, replace: &str) -> (String, usize) {
    let text = shipped();
    let at = text
        .find(find)
        .unwrap_or_else(|| panic!("{find} not in physics.toml"));
    let line = 1 + text[..at].matches('\n').count();
    (text.replacen(find, replace, 1), line)
}

fn assert_names(text: &str, key: &str, line: usize) {
    let err = parse_physics(text, Path::new("physics.toml")).unwrap_err();
    let p = err
        .problems
        .iter()
        .find(|p| p.key.as_deref() == Some(key))
        .unwrap_or_else(|| panic!("no problem names `{key}`: {err}"));
    assert_eq!(p.line, Some(line), "{err}");
    assert!(
        err.to_string()
            .contains(&format!("physics.toml:{line}: `{key}`: ")),
        "{err}"
    );
}

#[test]
fn the_shipped_file_is_the_default() {
    let from_file = load_physics(shipped_path()).unwrap();
    assert_eq!(from_file, BodyParams::default());
    assert_eq!(from_file.links[0].polarity, MotorPolarity::Reversed);
}

#[test]
fn the_velocity_constant_is_k_through_the_divider_into_the_adc() {
    let p = BodyParams::default();
    assert_eq!(p.emf_counts_per_rad_s(), DEFAULT_EMF_COUNTS_PER_RAD_S);
    assert!((DEFAULT_EMF_COUNTS_PER_RAD_S - 61.44).abs() < 1e-9);
    // 200 mm/s on a 50 mm wheel: 4 rad/s, 245.8 counts.
    assert!((200.0 / 50.0 * p.emf_counts_per_rad_s() - 245.76).abs() < 1e-9);
}

/// The motors meet the thesis's ratings: 60 rpm worm motors at 12 V, ~30 rpm on link 1.
#[test]
fn the_motors_meet_the_thesis_ratings() {
    let p = BodyParams::default();
    let w = p.wheels;
    let k = w.motor.back_emf_v_s_per_rad;
    let no_load_with_friction = (k * 12.0 / w.motor.resistance_ohm - w.kinetic_nm)
        / (k * k / w.motor.resistance_ohm + w.motor.viscous_nm_s_per_rad);
    let rpm = |rad_s: f64| rad_s * 60.0 / std::f64::consts::TAU;
    assert!(
        (rpm(no_load_with_friction) - 60.0).abs() < 0.5,
        "{}",
        rpm(no_load_with_friction)
    );
    assert!((rpm(p.links[0].motor.no_load_rad_s(12.0)) - 30.0).abs() < 2.0);
    assert_eq!(
        p.links[1].motor, w.motor,
        "link 2 has the wheels' motor (SPEC §1)"
    );
}

#[test]
fn out_of_range_values_name_key_and_line() {
    let cases = [
        ("mass_kg = 10.0", "mass_kg = -10.0", "platform.mass_kg"),
        (
            "physics_step_us = 250",
            "physics_step_us = 2000",
            "timing.physics_step_us",
        ),
        (
            "node_period_us = 1000",
            "node_period_us = 1100",
            "timing.node_period_us",
        ),
        ("static_nm = 0.14", "static_nm = 0.1", "wheels.static_nm"),
        (
            "kinetic_ratio = 0.95        #",
            "kinetic_ratio = 1.5  #",
            "link1.kinetic_ratio",
        ),
        ("max_rad = 2.7", "max_rad = -1.0", "link1.max_rad"),
        ("bias_v = 2.5", "bias_v = 6.0", "sensing.bias_v"),
        (
            "finger_open_rad = 1.0",
            "finger_open_rad = 0.0",
            "servos.finger_open_rad",
        ),
        (
            "resistance_ohm = 1.5",
            "resistance_ohm = 0.0",
            "link1.resistance_ohm",
        ),
    ];
    for (find, replace, key) in cases {
        let (text, line) = edit(find, replace);
        assert_names(&text, key, line);
    }
}

#[test]
fn an_inline_table_value_is_named() {
    let (text, line) = edit(
        "pitch = { time_constant_s = 0.15,",
        "pitch = { time_constant_s = -0.15,",
    );
    assert_names(&text, "servos.pitch.time_constant_s", line);
}

#[test]
fn unknown_missing_and_mistyped_keys_are_errors_with_their_line() {
    let (text, line) = edit("spring_rest_rad = 3.532", "spring_rset_rad = 3.532");
    let err = parse_physics(&text, Path::new("physics.toml")).unwrap_err();
    assert_eq!(err.problems[0].line, Some(line), "{err}");
    assert!(err.to_string().contains("spring_rset_rad"), "{err}");

    let (text, _) = edit("yaw_inertia_kg_m2 = 0.3\n", "\n");
    let err = parse_physics(&text, Path::new("physics.toml")).unwrap_err();
    assert!(err.to_string().contains("yaw_inertia_kg_m2"), "{err}");

    let (text, line) = edit(
        "polarity = \"reversed\"       #",
        "polarity = \"sideways\" #",
    );
    let err = parse_physics(&text, Path::new("physics.toml")).unwrap_err();
    assert_eq!(err.problems[0].line, Some(line), "{err}");
    assert_eq!(
        err.problems[0].key.as_deref(),
        Some("link1.polarity"),
        "{err}"
    );

    let (text, line) = edit("mass_kg = 0.8", "mass_kg = \"heavy\"");
    let err = parse_physics(&text, Path::new("physics.toml")).unwrap_err();
    assert_eq!(err.problems[0].line, Some(line), "{err}");
}

#[test]
fn every_problem_is_reported_at_once() {
    let (text, _) = edit("mass_kg = 10.0", "mass_kg = 0.0");
    let text = text.replacen("com_mm = 200.0", "com_mm = -1.0", 1);
    let err = parse_physics(&text, Path::new("physics.toml")).unwrap_err();
    assert!(
        err.mentions("platform.mass_kg") && err.mentions("link1.com_mm"),
        "{err}"
    );
}

#[test]
fn a_missing_file_is_an_error_naming_it() {
    let err = load_physics("/nonexistent/physics.toml").unwrap_err();
    assert!(
        err.to_string()
            .starts_with("/nonexistent/physics.toml: cannot read"),
        "{err}"
    );
}
