//! The process binaries refuse a bad configuration before touching anything: exit code 2 and
//! an error naming the file, the key and the line.

mod common;

use std::process::Command;

use common::{Run, binary, config_with, workspace};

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
    let dir = config_with(&run, "serial.toml", "baud = 38400", "baud = 38000").0;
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
    let dir = config_with(&run, "physics.toml", "mass_kg = 10.0", "mass_kg = -1.0").0;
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

/// Every process binary honours `--check-config`: with the shipped configuration it says so
/// and exits 0, with a bad one it exits 2 naming file and line — and in neither case does it
/// start: no iceoryx2 node in the run's root, no pty, no recording written. capture is checked
/// with each of its sources (a replay of a recording that is not there is refused).
#[test]
fn every_process_binary_checks_its_configuration_and_starts_nothing() {
    let run = Run::new("cli-check");
    let (bad, _) = config_with(
        &run,
        "controller.toml",
        "min_area_px = 4 ",
        "min_area_px = 0",
    );
    let line = 1 + std::fs::read_to_string(bad.join("controller.toml"))
        .unwrap()
        .lines()
        .position(|l| l.contains("min_area_px = 0"))
        .unwrap();
    let port = run.port();
    let out = run.dir.join("recording");
    let missing = run.dir.join("no-such-recording.mcap");
    let replay = format!("replay:{}", missing.display());
    let cases: [(&str, Vec<&str>); 9] = [
        ("recorder", vec!["--out", out.to_str().unwrap()]),
        ("sim", vec!["--port", port.to_str().unwrap()]),
        ("bridge", vec!["--port", port.to_str().unwrap()]),
        ("capture", vec!["--source", "sim"]),
        ("capture", vec!["--source", "camera"]),
        ("capture", vec!["--source", &replay]),
        ("segment", vec![]),
        ("triangulate", vec![]),
        ("control", vec![]),
    ];
    for (bin, args) in &cases {
        let mut good: Vec<&str> = args.clone();
        good.push("--check-config");
        let (code, err) = run_bin(&run, bin, &good);
        let source = args.get(1).copied().unwrap_or_default();
        if source.starts_with("replay:") {
            assert_eq!(code, Some(2), "{bin} {args:?}: {err}");
            assert!(err.contains("no-such-recording"), "{bin}: {err}");
        } else if source == "camera" {
            // The cameras need OpenCV: without it the check refuses, and says how to get it.
            assert!(
                code == Some(0) || (code == Some(2) && err.contains("--features opencv")),
                "{bin} {args:?}: {code:?} {err}"
            );
        } else {
            assert_eq!(code, Some(0), "{bin} {args:?}: {err}");
        }
        let mut bad_args = good.clone();
        bad_args.extend(["--config", bad.to_str().unwrap()]);
        let (code, err) = run_bin(&run, bin, &bad_args);
        assert_eq!(code, Some(2), "{bin} {args:?}: {err}");
        let want = format!("controller.toml:{line}");
        assert!(err.contains(&want), "{bin} {args:?}: {want} not in {err}");
    }
    assert!(!port.exists(), "sim created its pty");
    assert!(!out.exists(), "the recorder wrote a recording");
    let nodes = std::fs::read_dir(&run.iox_root)
        .map(|d| d.count())
        .unwrap_or(0);
    assert_eq!(nodes, 0, "something was created in the iceoryx2 root");
    let left = momac_harness::prefix_files(&run.prefix);
    assert!(left.is_empty(), "iceoryx2 files left: {left:?}");
}
