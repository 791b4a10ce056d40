//! The process binaries refuse a bad configuration before touching anything: exit code 2 and
//! an error naming the file, the key and the line.

mod common;

use std::process::Command;

use common::{Run, binary, workspace};

/// A copy of `config/` with one file's text edited.
fn config_with(run: &Run, file: &str, from: &str, to: &str) -> std::path::PathBuf {
    let dir = run.dir.join("config");
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir(workspace().join("config"))
        .unwrap()
        .flatten()
    {
        if e.path().is_file() {
            std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
        }
    }
    let path = dir.join(file);
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains(from), "{file} has no {from:?}");
    std::fs::write(&path, text.replace(from, to)).unwrap();
    dir
}

fn run_bin(run: &Run, bin: &str, args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(binary(bin))
        .current_dir(workspace())
        .args(args)
        .args(["--iox-prefix", &run.prefix])
        .arg("--iox-root")
        .arg(&run.iox_root)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bridge_refuses_a_bad_serial_file_with_its_line() {
    let run = Run::new("cli-bridge");
    let dir = config_with(&run, "serial.toml", "baud = 38400", "baud = 38000");
    let (code, err) = run_bin(&run, "bridge", &["--config", dir.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{err}");
    let line = std::fs::read_to_string(dir.join("serial.toml"))
        .unwrap()
        .lines()
        .position(|l| l.starts_with("baud"))
        .unwrap()
        + 1;
    let expected = format!("serial.toml:{line}: `baud`: must be one of");
    assert!(err.contains(&expected), "expected {expected:?} in:\n{err}");
}

#[test]
fn sim_refuses_a_bad_physics_file_and_a_missing_scenario() {
    let run = Run::new("cli-sim");
    let dir = config_with(&run, "physics.toml", "mass_kg = 10.0", "mass_kg = -1.0");
    let (code, err) = run_bin(&run, "sim", &["--config", dir.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("physics.toml:") && err.contains("platform.mass_kg"),
        "{err}"
    );
    let (code, err) = run_bin(
        &run,
        "sim",
        &["--scenario", "config/scenarios/no-such.toml"],
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("no-such.toml"), "{err}");
    // Nothing was created: no pty symlink at the configured port.
    assert!(!run.port().exists());
}
