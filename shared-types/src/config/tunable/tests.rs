//! Updates are judged as loading the edited file judges it.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use proptest::prelude::*;

use super::*;
use crate::config::{ConfigPaths, load_controller};

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config")
}

fn shipped() -> (Config, String) {
    let paths = ConfigPaths::in_dir(config_dir());
    let config = Config::load(&paths).unwrap_or_else(|e| panic!("{e}"));
    (config, std::fs::read_to_string(&paths.controller).unwrap())
}

/// What `Config::load` makes of the shipped files with `controller_text` as controller.toml.
fn load_with(controller_text: &str) -> Result<ControllerConfig, ConfigError> {
    static N: AtomicUsize = AtomicUsize::new(0);
    let path = std::env::temp_dir().join(format!(
        "momac-tunable-{}-{}.toml",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::write(&path, controller_text).unwrap();
    let paths = ConfigPaths {
        controller: path.clone(),
        ..ConfigPaths::in_dir(config_dir())
    };
    let loaded = Config::load(&paths).map(|c| c.controller);
    std::fs::remove_file(&path).ok();
    loaded
}

fn changed_lines(a: &str, b: &str) -> Vec<(String, String)> {
    assert_eq!(a.lines().count(), b.lines().count());
    a.lines()
        .zip(b.lines())
        .filter(|(x, y)| x != y)
        .map(|(x, y)| (x.to_string(), y.to_string()))
        .collect()
}

#[test]
fn an_accepted_update_edits_only_its_line_and_keeps_the_comment() {
    let (config, text) = shipped();
    let (edited, controller) = apply_update(&config, &text, "segment.threshold", "180").unwrap();
    assert_eq!(controller.segment.threshold(), 180);
    let expected = ControllerConfig {
        segment: config.controller.segment.with_threshold(180).unwrap(),
        ..config.controller.clone()
    };
    assert_eq!(controller, expected);
    let changed = changed_lines(&text, &edited);
    assert_eq!(changed.len(), 1, "{changed:?}");
    assert_eq!(
        changed[0].1,
        changed[0].0.replacen("200", "180", 1),
        "the comment and its column stay"
    );
    assert_eq!(
        literal_in(&edited, "segment.threshold").as_deref(),
        Some("180")
    );
}

#[test]
fn out_of_range_values_are_refused_with_the_loaders_rule() {
    let (config, text) = shipped();
    let refused = |key: &str, value: &str| apply_update(&config, &text, key, value).unwrap_err();
    assert_eq!(
        refused("segment.threshold", "300"),
        "`segment.threshold`: must be 0..=254 grey levels (pixels strictly above it are the target) (got 300)"
    );
    let r = refused("prediction.alpha", "1.5");
    assert!(
        r.starts_with("`prediction.alpha`: must be in (0, 1]"),
        "{r}"
    );
    let r = refused("platform.angular_width_px", "-1.0");
    assert!(
        r.starts_with("`platform.angular_width_px`: must be a finite number above 0"),
        "{r}"
    );
    // A rule between two keys names the one it is about.
    let r = refused("segment.min_area_px", "9000");
    assert!(
        r.starts_with("`segment.max_area_px`: must be at least segment.min_area_px (9000)"),
        "{r}"
    );
    // The cross-file checks of Config::load: the arm's reach from robot.toml ...
    let r = refused("platform.stop_distance_mm", "900.0");
    assert!(
        r.starts_with("`platform.stop_distance_mm`: must be below the arm's reach"),
        "{r}"
    );
    // ... and the search rotation against the angular law's limit.
    let r = refused("platform.max_turn_mm_s", "10.0");
    assert!(
        r.starts_with("`search.turn_rate_deg_s`: 20.0°/s needs rim speeds"),
        "{r}"
    );
    for r in [
        refused("segment.threshold", "300"),
        refused("platform.max_turn_mm_s", "10.0"),
    ] {
        assert!(!r.contains("controller.toml:") && !r.contains('\n'), "{r}");
    }
}

#[test]
fn values_of_the_wrong_type_are_refused_naming_the_key() {
    let (config, text) = shipped();
    for (key, value) in [
        ("segment.threshold", "\"bright\""),
        ("segment.threshold", "180.5"),
        ("segment.selection", "3"),
        ("segment.selection", "\"biggest\""),
        ("prediction.method", "kalman"),
        ("triangulation.skew_compensation", "1"),
        ("platform.max_speed_mm_s", "\"fast\""),
    ] {
        let r = apply_update(&config, &text, key, value).unwrap_err();
        assert!(r.starts_with(&format!("`{key}`: ")), "{key} = {value}: {r}");
        assert!(!r.contains('\n'), "{r}");
    }
    let r = apply_update(&config, &text, "segment.threshold", "18 0").unwrap_err();
    assert_eq!(
        r,
        "`segment.threshold`: `18 0` is not a TOML value (a string is quoted)"
    );
}

#[test]
fn unknown_and_untunable_keys_are_refused() {
    let (config, text) = shipped();
    let r = apply_update(&config, &text, "segment.brightness", "1").unwrap_err();
    assert_eq!(r, "`segment.brightness`: no such key in controller.toml");
    let r = apply_update(&config, &text, "segment", "1").unwrap_err();
    assert_eq!(r, "`segment`: no such key in controller.toml");
    let r = apply_update(&config, &text, "segment.tracking_gate_px", "32").unwrap_err();
    assert_eq!(
        r,
        "`segment.tracking_gate_px`: not tunable while running (edit controller.toml and restart)"
    );
    assert!(tunable("segment.tracking_gate_px").is_none());
}

#[test]
fn every_tunable_key_is_in_the_file_with_a_value_of_its_kind() {
    let (config, text) = shipped();
    for t in TUNABLE {
        let current =
            literal_in(&text, t.key).unwrap_or_else(|| panic!("{} not in the file", t.key));
        let parsed: Value = current.parse().unwrap();
        let fits = match t.kind {
            Kind::Integer => parsed.is_integer(),
            Kind::Float => parsed.is_float(),
            Kind::Bool => parsed.is_bool(),
            Kind::Choice(choices) => parsed.as_str().is_some_and(|s| choices.contains(&s)),
        };
        assert!(fits, "{} = {current} is not a {}", t.key, t.kind);
        // Setting the current value changes nothing.
        let (edited, controller) = apply_update(&config, &text, t.key, &current).unwrap();
        assert_eq!(edited, text, "{}", t.key);
        assert_eq!(controller, config.controller, "{}", t.key);
        assert_eq!(tunable(t.key), Some(t));
    }
    let mut keys: Vec<_> = TUNABLE.iter().map(|t| t.key).collect();
    keys.sort_unstable();
    keys.dedup();
    assert_eq!(keys.len(), TUNABLE.len(), "a key is listed twice");
}

#[test]
fn every_choice_is_accepted_and_loads() {
    let (config, text) = shipped();
    for t in TUNABLE {
        let choices: Vec<String> = match t.kind {
            Kind::Bool => vec!["true".into(), "false".into()],
            Kind::Choice(choices) => choices.iter().map(|c| t.literal(c)).collect(),
            Kind::Integer | Kind::Float => continue,
        };
        for c in choices {
            let (edited, controller) = apply_update(&config, &text, t.key, &c)
                .unwrap_or_else(|e| panic!("{} = {c}: {e}", t.key));
            assert_eq!(load_with(&edited).unwrap(), controller, "{} = {c}", t.key);
        }
    }
}

#[test]
fn literals_as_typed_become_toml() {
    let t = |key| tunable(key).unwrap();
    assert_eq!(t("prediction.method").literal("kalman"), "\"kalman\"");
    assert_eq!(t("prediction.method").literal("\"kalman\""), "\"kalman\"");
    assert_eq!(t("platform.max_speed_mm_s").literal("150"), "150");
    assert_eq!(t("segment.threshold").literal(" 180 "), "180");
    assert_eq!(t("segment.threshold").literal("1.5"), "1.5");
    assert_eq!(
        t("triangulation.skew_compensation").literal("false"),
        "false"
    );
    assert_eq!(Owner::Segment.process_name(), "segment");
    assert!(Owner::Triangulate.is_per_frame() && !Owner::Control.is_per_frame());
    assert_eq!(
        Kind::Choice(&["a", "b"]).to_string(),
        "\"a\" | \"b\"",
        "a parameter panel's choices"
    );
}

/// A literal a viewer might send for any key: numbers in and out of range, every choice,
/// and things that are not values at all.
fn literal() -> impl Strategy<Value = String> {
    prop_oneof![
        (-100i64..20_000).prop_map(|v| v.to_string()),
        (-100.0f64..20_000.0).prop_map(|v| format!("{v:?}")),
        Just("0.0".to_string()),
        Just("nan".to_string()),
        Just("inf".to_string()),
        proptest::sample::select(
            SELECTIONS
                .iter()
                .chain(PREDICTORS)
                .chain(&["bogus", "true", "false"])
                .copied()
                .collect::<Vec<_>>()
        )
        .prop_map(|c| format!("\"{c}\"")),
        Just("true".to_string()),
        Just("[1, 2]".to_string()),
        Just("{ a = 1 }".to_string()),
        "[a-z0-9 .\"=]{0,8}",
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(192))]

    /// An update is accepted exactly when the edited file loads, and to the same configuration.
    #[test]
    fn accepted_exactly_when_the_edited_file_loads(
        key in proptest::sample::select(TUNABLE.iter().map(|t| t.key).collect::<Vec<_>>()),
        value in literal(),
    ) {
        let (config, text) = shipped();
        match apply_update(&config, &text, key, &value) {
            Ok((edited, controller)) => {
                let loaded = load_with(&edited);
                prop_assert_eq!(loaded.as_ref(), Ok(&controller), "{} = {}", key, value);
                prop_assert_eq!(load_controller(edited_path(&edited)).ok(), Some(controller));
            }
            Err(reason) => {
                prop_assert!(!reason.is_empty() && !reason.contains('\n'), "{:?}", reason);
                // Whatever text the update would have written, no file holding it loads.
                let mut doc: DocumentMut = text.parse().unwrap();
                if let (Some(Item::Value(v)), Ok(new)) = (item_mut(&mut doc, key), value.trim().parse::<Value>()) {
                    *v = new;
                    prop_assert!(load_with(&doc.to_string()).is_err(), "{} = {} refused ({}) but loads", key, value, reason);
                }
            }
        }
    }
}

/// `text` in a file of its own (left in the temporary folder for a failing case to show).
fn edited_path(text: &str) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let path = std::env::temp_dir().join(format!(
        "momac-tunable-edited-{}-{}.toml",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed) % 4
    ));
    std::fs::write(&path, text).unwrap();
    path
}
