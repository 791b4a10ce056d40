//! End-to-end latency of the whole pipeline in simulation at 30 fps: `launch` runs sim,
//! bridge, capture, segment, triangulate and control (release build), and the session's
//! report gives each stage's latency and the chain from the frame's capture instant to the
//! command's last byte handed to the serial port (`bridge.e2e`).
//!
//! Two runs: control triggered by each estimate (`--trigger estimate`, fill-ins only after
//! 50 ms of silence: the pipeline's own latency) and control on its 20 ms period (the default: adds the
//! wait for the next tick).
//!
//! `cargo bench -p momac-benches --bench pipeline` (a full run until the grip, ≈ 20 s each);
//! with `-- --test` one short run, to check that it works.

use std::path::{Path, PathBuf};
use std::process::Command;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Builds the process binaries in this bench's profile directory; returns it.
fn build() -> PathBuf {
    let exe = std::env::current_exe().expect("bench path");
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>");
    let target_dir = profile_dir.parent().expect("target dir");
    let mut cmd = Command::new(env!("CARGO"));
    cmd.current_dir(workspace())
        .args(["build", "--quiet", "--release"])
        .env("CARGO_TARGET_DIR", target_dir);
    for p in [
        "sim",
        "bridge",
        "capture",
        "segment",
        "triangulate",
        "control",
    ] {
        cmd.args(["-p", p, "--bin", p]);
    }
    cmd.args(["-p", "momac-launch", "--bin", "launch"]);
    assert!(
        cmd.status().expect("cargo build").success(),
        "cargo build failed"
    );
    target_dir.join("release")
}

/// One run; the report.json of its session.
/// `control_period_ms` of the run's timing file (frames at 30 fps either way).
fn run(
    bin: &Path,
    name: &str,
    control_args: &str,
    control_period_ms: f64,
    duration_s: u32,
) -> serde_json::Value {
    let dir = std::env::temp_dir().join(format!("momac-bench-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("iox")).unwrap();
    let timing = dir.join("timing.toml");
    let text = std::fs::read_to_string(workspace().join("config/timing.toml"))
        .unwrap()
        .replace(
            "control_period_ms = 20.0",
            &format!("control_period_ms = {control_period_ms}"),
        );
    std::fs::write(&timing, text).unwrap();
    let port = dir.join("robot.tty");
    let text = format!(
        r#"[run]
name = "{name}"
duration_s = {duration_s}
session_dir = "{sessions}"
iox_prefix = "bench{pid}_{name}_"
heartbeat_period_ms = 500

[defaults]
config = "config"
timing = "{timing}"
restart = "never"

[[process]]
name = "sim"
binary = "sim"
args = ["--port", "{port}", "--scenario", "config/scenarios/static-1500-ahead.toml"]
cpu = 1

[[process]]
name = "bridge"
binary = "bridge"
args = ["--port", "{port}"]
cpu = 0

[[process]]
name = "capture"
binary = "capture"
cpu = 1

[[process]]
name = "segment"
binary = "segment"
cpu = 0

[[process]]
name = "triangulate"
binary = "triangulate"
cpu = 0

[[process]]
name = "control"
binary = "control"
args = [{control_args}]
cpu = 0
"#,
        sessions = dir.join("sessions").display(),
        pid = std::process::id(),
        port = port.display(),
        timing = timing.display(),
    );
    let file = dir.join("bench.toml");
    std::fs::write(&file, text).unwrap();
    let status = Command::new(bin.join("launch"))
        .current_dir(workspace())
        .arg(&file)
        .args(["--no-status", "--no-build", "--iox-root"])
        .arg(dir.join("iox"))
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .status()
        .expect("launch");
    assert!(status.success(), "launch failed: {status}");
    let session = std::fs::read_dir(dir.join("sessions"))
        .unwrap()
        .flatten()
        .next()
        .expect("a session")
        .path();
    let report = std::fs::read_to_string(session.join("report.json")).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    serde_json::from_str(&report).unwrap()
}

fn row<'a>(report: &'a serde_json::Value, tag: &str) -> Option<&'a serde_json::Value> {
    ["stages", "end_to_end"]
        .iter()
        .filter_map(|g| report[*g].as_array())
        .flatten()
        .find(|r| r["tag"] == tag)
}

fn print(title: &str, report: &serde_json::Value) {
    println!(
        "\n{title} ({} s, {})",
        report["run"]["duration_s"], report["run"]["end_reason"]
    );
    println!(
        "  {:<12} {:>7} {:>9} {:>9} {:>9}",
        "stage", "count", "p50 ms", "p99 ms", "max ms"
    );
    for tag in [
        "capture",
        "segment",
        "triangulate",
        "control",
        "bridge",
        "bridge.e2e",
    ] {
        if let Some(r) = row(report, tag) {
            let ms = |k: &str| r[k].as_f64().unwrap_or(f64::NAN) / 1e6;
            println!(
                "  {:<12} {:>7} {:>9.3} {:>9.3} {:>9.3}",
                tag,
                r["count"],
                ms("p50_ns"),
                ms("p99_ns"),
                ms("max_ns")
            );
        }
    }
    if let Some(e2e) = row(report, "bridge.e2e") {
        let p99_ms = e2e["p99_ns"].as_f64().unwrap() / 1e6;
        println!(
            "  e2e p99 {p99_ms:.3} ms = {:.4} of the thesis's vision period (180 ms); goal < 1 ms",
            p99_ms / 180.0
        );
    }
}

fn main() {
    let test_mode = std::env::args().any(|a| a == "--test");
    let bin = build();
    if test_mode {
        let r = run(&bin, "smoke", "\"--trigger\", \"estimate\"", 33.333333, 4);
        print("pipeline smoke run, control on each estimate", &r);
        assert!(row(&r, "bridge.e2e").is_some(), "no e2e figures");
        return;
    }
    // The control period equal to the frame period: a fill-in comes only after 50 ms without
    // an estimate, so every command answers a fresh one.
    let on_estimate = run(
        &bin,
        "estimate",
        "\"--trigger\", \"estimate\"",
        33.333333,
        40,
    );
    print(
        "30 fps, control on each estimate (--trigger estimate)",
        &on_estimate,
    );
    let on_period = run(&bin, "period", "", 20.0, 40);
    print("30 fps, control every 20 ms (the default)", &on_period);
}
