//! Launch files the end-to-end tests write: one header (the run's prefix, session folder and
//! the workspace's `config/`), processes as TOML blocks, and the simulated closed loop.

use std::path::{Path, PathBuf};

use super::{Run, workspace};

/// One `[[process]]`: binary `name` with `args`, and more keys (TOML lines, may be empty).
pub fn process(name: &str, args: &[&str], keys: &str) -> String {
    let args = args
        .iter()
        .map(|a| format!("{a:?}"))
        .collect::<Vec<_>>()
        .join(", ");
    format!("[[process]]\nname = \"{name}\"\nbinary = \"{name}\"\nargs = [{args}]\n{keys}\n")
}

/// The simulated closed loop, every process `required`: sim on the run's pty and `scenario`,
/// bridge, the pipeline, and capture last rendering sim's scenario (every stage is subscribed
/// before the first frame).
pub fn closed_loop(run: &Run, scenario: &Path) -> String {
    let (port, scenario) = (run.port(), scenario.display().to_string());
    let port = port.display().to_string();
    let required = "required = true";
    [
        process("sim", &["--port", &port, "--scenario", &scenario], required),
        process("bridge", &["--port", &port], required),
        process("segment", &[], required),
        process("triangulate", &[], required),
        process("control", &[], required),
        process(
            "capture",
            &["--source", "sim", "--scenario", &scenario],
            required,
        ),
    ]
    .concat()
}

/// `run_dir/name.toml`: the run `name` in the run's prefix and session folder, on the
/// workspace's `config/`, heartbeats every 200 ms, then `processes`.
pub fn launch_file(run: &Run, name: &str, processes: &str) -> PathBuf {
    let text = format!(
        r#"[run]
name = "{name}"
session_dir = "{sessions}"
iox_prefix = "{prefix}"
heartbeat_period_ms = 200
stop_grace_ms = 3000

[defaults]
config = "{config}"
restart = "on-failure"
health_timeout_ms = 3000

{processes}"#,
        sessions = run.dir.join("sessions").display(),
        prefix = run.prefix,
        config = workspace().join("config").display(),
    );
    let path = run.dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

/// The shipped static scenario most end-to-end tests run.
pub fn static_scenario() -> PathBuf {
    workspace().join("config/scenarios/static-1500-ahead.toml")
}
