//! What the README shows is what the code does (snippets that cannot drift).

use std::path::{Path, PathBuf};

use momac_types::config::{Config, ConfigPaths};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The README's example configuration error is the one the shipped files give when the arm is
/// shortened to 200 + 200 mm.
#[test]
fn readme_config_error_example_is_real() {
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    let example = readme
        .split("```text\n")
        .nth(1)
        .and_then(|rest| rest.split("\n```").next())
        .expect("README has a ```text block with the example error");

    let dir = std::env::temp_dir().join(format!("momac-readme-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let robot = std::fs::read_to_string(repo().join("config/robot.toml"))
        .unwrap()
        .replace("l1_mm = 300.0", "l1_mm = 200.0")
        .replace("l2_mm = 250.0", "l2_mm = 200.0");
    std::fs::write(dir.join("robot.toml"), robot).unwrap();

    // Paths relative to the repository root, as a user in the checkout would give them.
    std::env::set_current_dir(repo()).unwrap();
    let paths = ConfigPaths {
        robot: dir.join("robot.toml"),
        ..ConfigPaths::in_dir("config")
    };
    let err = Config::load(&paths).unwrap_err();
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(err.to_string(), example);
}
