//! What the bench targets that run the real pipeline under `launch` share: building the
//! process binaries in the bench's own profile, a run's iceoryx2 prefix, running one launch
//! file, and reading its session's `report.json`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, Result, ensure};
use serde_json::Value;

/// The workspace's root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Builds launch and `processes` (binary names; each is its package's name, but the live
/// view's, `momac-live`) in the calling bench's own profile (release under `cargo bench`,
/// debug under `cargo test --benches`); returns their folder.
///
/// # Errors
///
/// The bench's own path is not in a target dir, or cargo fails.
pub fn build_binaries(processes: &[&str]) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("bench path")?;
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .context("target/<profile>")?;
    let target_dir = profile_dir.parent().context("target dir")?;
    let release = profile_dir.file_name().is_some_and(|n| n == "release");
    let mut cmd = Command::new(env!("CARGO"));
    cmd.current_dir(workspace())
        .args(["build", "--quiet"])
        .env("CARGO_TARGET_DIR", target_dir);
    if release {
        cmd.arg("--release");
    }
    for p in processes {
        let package = if *p == "live" { "momac-live" } else { p };
        cmd.args(["-p", package, "--bin", p]);
    }
    cmd.args(["-p", "momac-launch", "--bin", "launch"]);
    let status = cmd.status().context("running cargo build")?;
    ensure!(
        status.success(),
        "cargo build of the process binaries failed"
    );
    Ok(profile_dir.to_path_buf())
}

/// A fresh scratch folder for a bench's runs: `/tmp/<tag>-<pid>`. Short: iceoryx2's root is
/// inside it, and its event sockets' paths must fit sun_path.
///
/// # Errors
///
/// It cannot be created.
pub fn scratch_dir(tag: &str) -> Result<PathBuf> {
    let root = std::env::temp_dir().join(format!("{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).with_context(|| format!("{}", root.display()))?;
    Ok(root)
}

/// Runs started so far in this process: each gets its own iceoryx2 prefix.
static RUNS: AtomicUsize = AtomicUsize::new(0);

/// A new run's iceoryx2 prefix. Short: the iceoryx2 event sockets' paths (root + prefix +
/// name) must fit sun_path.
pub fn run_prefix() -> String {
    format!(
        "mb{}_{}_",
        std::process::id(),
        RUNS.fetch_add(1, Ordering::Relaxed)
    )
}

/// Runs `launch` from `bin` with `args` (the launch file first), its iceoryx2 root `iox_root`,
/// and returns the one session it wrote in `sessions` (the folder its launch file or
/// `--session-dir` names) with that session's report.
///
/// # Errors
///
/// launch fails (the error names the session's logs), or writes no readable report.
pub fn run_launch(
    bin: &Path,
    args: &[std::ffi::OsString],
    iox_root: &Path,
    sessions: &Path,
) -> Result<(Report, PathBuf)> {
    std::fs::create_dir_all(iox_root).with_context(|| format!("{}", iox_root.display()))?;
    let status = Command::new(bin.join("launch"))
        .current_dir(workspace())
        .args(args)
        .args(["--no-status", "--no-build", "--iox-root"])
        .arg(iox_root)
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .status()
        .context("running launch")?;
    finished_run(status, sessions)
}

/// The one session a launch run that ended with `status` wrote in `sessions`, with its
/// report.
///
/// # Errors
///
/// launch failed (the error names the session's logs), or wrote no readable report.
pub fn finished_run(
    status: std::process::ExitStatus,
    sessions: &Path,
) -> Result<(Report, PathBuf)> {
    let session = std::fs::read_dir(sessions)
        .with_context(|| format!("no session folder in {}", sessions.display()))?
        .flatten()
        .next()
        .context("no session")?
        .path();
    ensure!(
        status.success(),
        "launch failed ({status}); logs in {}",
        session.join("logs").display()
    );
    let path = session.join("report.json");
    let report: Value = serde_json::from_str(
        &std::fs::read_to_string(&path).with_context(|| format!("{}", path.display()))?,
    )
    .with_context(|| format!("{}: not JSON", path.display()))?;
    Ok((Report(report), session))
}

/// A session's `report.json`, as launch wrote it.
#[derive(Debug, Clone)]
pub struct Report(pub Value);

impl Report {
    /// The latency row `tag` (a stage's, or an end-to-end measure's).
    pub fn latency(&self, tag: &str) -> Option<&Value> {
        ["stages", "end_to_end"]
            .iter()
            .filter_map(|g| self.0[*g].as_array())
            .flatten()
            .find(|r| r["tag"] == tag)
    }

    /// What `process` used and did (`usage`: CPU, final counters).
    pub fn usage(&self, process: &str) -> Option<&Value> {
        self.0["run"]["processes"]
            .as_array()
            .or_else(|| self.0["processes"].as_array())?
            .iter()
            .find(|p| p["name"] == process)
            .map(|p| &p["usage"])
    }

    /// One of `process`'s final counters.
    pub fn count(&self, process: &str, field: &str) -> Option<u64> {
        self.usage(process)?[field].as_u64()
    }

    /// Capture's frame interval (its loop period): count and mean, ns.
    pub fn frame_interval(&self) -> Option<(u64, f64)> {
        let row = self.0["loop_periods"]
            .as_array()?
            .iter()
            .find(|r| r["tag"] == "capture.period")?;
        Some((row["count"].as_u64()?, row["mean_ns"].as_f64()?))
    }

    /// Frames per second the capture sustained: 1 / its mean frame interval.
    pub fn fps(&self) -> Option<f64> {
        let (_, mean_ns) = self.frame_interval()?;
        (mean_ns > 0.0).then(|| 1e9 / mean_ns)
    }

    /// The wall time the frames took (first to last frame): what a replay's CPU share is
    /// measured over (the processes are idle, at ~0 CPU, before the first frame and after
    /// the last).
    pub fn frame_span_s(&self) -> Option<f64> {
        let (count, mean_ns) = self.frame_interval()?;
        Some(count as f64 * mean_ns / 1e9).filter(|s| *s > 0.0)
    }
}

/// The scenario the benches that replay a recording render it from: the target still,
/// 1.5 m ahead, in view of both cameras from the first frame.
pub const SCENARIO: &str = "config/scenarios/static-1500-ahead.toml";

/// `&str`s as the `String`s a launch file's `args` takes.
pub fn strings(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| (*s).to_owned()).collect()
}

/// A launch file's `[[process]]` entry: `name` runs its own binary with `args`, pinned to
/// `cpu` if given, `extra` (TOML lines) appended. Required: a process that fails ends the
/// run as a failure, so no row is measured without it.
pub fn process_entry(name: &str, args: &[String], cpu: Option<u32>, extra: &str) -> String {
    let args = args
        .iter()
        .map(|a| format!("{a:?}"))
        .collect::<Vec<_>>()
        .join(", ");
    let cpu = cpu.map_or(String::new(), |c| format!("cpu = {c}\n"));
    format!(
        "\n[[process]]\nname = \"{name}\"\nbinary = \"{name}\"\nargs = [{args}]\n{cpu}required = true\n{extra}"
    )
}

/// A launch file's `[run]` and `[defaults]`: its sessions in `dir/sessions`, a fresh
/// iceoryx2 prefix, `duration_s` long, nothing restarted unless a process says so.
pub fn run_header(name: &str, dir: &Path, config: &Path, duration_s: u32) -> String {
    format!(
        "[run]\nname = \"{name}\"\nsession_dir = \"{}\"\niox_prefix = \"{}\"\nheartbeat_period_ms = 250\nend_on_done = false\nduration_s = {duration_s}\n\n[defaults]\nconfig = \"{}\"\nrestart = \"never\"\n",
        dir.join("sessions").display(),
        run_prefix(),
        config.display()
    )
}

/// Writes the launch file `text` as `dir/run.toml` and runs it (its iceoryx2 root in `dir`).
///
/// # Errors
///
/// As [`run_launch`], naming `dir`.
pub fn run_in(bin: &Path, dir: &Path, text: &str) -> Result<(Report, PathBuf)> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
    let file = dir.join("run.toml");
    std::fs::write(&file, text).with_context(|| format!("{}", file.display()))?;
    run_launch(
        bin,
        &[std::ffi::OsString::from(&file)],
        &dir.join("iox"),
        &dir.join("sessions"),
    )
    .with_context(|| format!("{}", dir.display()))
}

/// The pseudo-terminal sim opens for a run in `dir` (bridge's `--port`).
fn robot_port(dir: &Path) -> String {
    dir.join("robot.tty").display().to_string()
}

/// sim running [`SCENARIO`] behind [`robot_port`], on core 1.
fn sim_entry(dir: &Path) -> String {
    process_entry(
        "sim",
        &strings(&["--port", &robot_port(dir), "--scenario", SCENARIO]),
        Some(1),
        "",
    )
}

/// Renders and records `seconds` of [`SCENARIO`] at timing.toml's rate with the configuration
/// in `config` (sim and capture only: the robot stands still, so every frame shows the same
/// scene with fresh sensor noise), uncompressed; returns the recording's folder.
///
/// # Errors
///
/// The run fails.
pub fn record_frames(bin: &Path, dir: &Path, config: &Path, seconds: u32) -> Result<PathBuf> {
    let mut text = run_header("record", dir, config, seconds);
    text += &process_entry(
        "recorder",
        // Uncompressed: replaying it costs capture a copy of each pair, as a camera driver's
        // buffer would, not a decompression.
        &strings(&[
            "--topics",
            "/camera/left/image,/camera/right/image,/stereo/frame",
            "--compression",
            "none",
        ]),
        Some(1),
        "",
    );
    text += &sim_entry(dir);
    text += &process_entry(
        "capture",
        &strings(&["--source", "sim", "--scenario", SCENARIO]),
        Some(1),
        "",
    );
    let (_, session) = run_in(bin, dir, &text)?;
    Ok(session.join("recording"))
}

/// The first command of one frame, from a recording's `/control/command`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameCommand {
    /// The frame's number.
    pub frame_seq: u64,
    /// The frame's capture instant, ns (`CLOCK_MONOTONIC`).
    pub capture_ns: u64,
    /// When control published the command, ns (`CLOCK_MONOTONIC`).
    pub control_ns: u64,
}

impl FrameCommand {
    /// Capture instant → command published: e2e per frame at control.
    pub fn e2e_ns(&self) -> u64 {
        self.control_ns.saturating_sub(self.capture_ns)
    }
}

/// The first command of every frame (`E2E_PER_FRAME`: control's re-issues of a held estimate
/// do not count) in the recording in `dir`, in recorded order; commands derived from no
/// frame, or stamped out of order, are left out.
///
/// # Errors
///
/// The recording does not open, or a command does not read back.
pub fn frame_commands(dir: &Path) -> Result<Vec<FrameCommand>> {
    use momac_recording_schema::json::ActuatorCommandJson;
    let mut out = Vec::new();
    let mut first_of_frame = momac_types::msg::trace::FirstOfFrame::default();
    let mut bad = 0usize;
    momac_recording_file::Session::open(dir)?.for_each_message(|m| {
        if m.topic == momac_recording_schema::topics::COMMAND.name {
            match serde_json::from_slice::<ActuatorCommandJson>(m.data) {
                Ok(c) => {
                    let s = c.trace.stamps;
                    if c.trace.frame_seq != 0
                        && first_of_frame.is_first(s.capture_ns)
                        && s.control_ns >= s.capture_ns
                    {
                        out.push(FrameCommand {
                            frame_seq: c.trace.frame_seq,
                            capture_ns: s.capture_ns,
                            control_ns: s.control_ns,
                        });
                    }
                }
                Err(_) => bad += 1,
            }
        }
        Ok(())
    })?;
    ensure!(
        bad == 0,
        "{}: {bad} /control/command records do not read back",
        dir.display()
    );
    Ok(out)
}

/// The processes [`replay_pipeline`] starts (what [`build_binaries`] builds for it).
pub const REPLAY_PROCESSES: [&str; 7] = [
    "recorder",
    "sim",
    "bridge",
    "capture",
    "segment",
    "triangulate",
    "control",
];

/// A launch file that replays `recording`, looped, at `rate` (`capture --rate`: a factor of
/// the recorded timing, or `max`) with fresh stamps, for `seconds`, through segment,
/// triangulate and control (answering each estimate, `--trigger estimate`) with sim and
/// bridge, pinned as `launch/sim.toml` pins (the chain on core 0, the rest on core 1); a
/// recorder keeps only `/control/command`, whose traces give each frame's e2e at control
/// ([`frame_commands`]).
pub fn replay_pipeline(
    dir: &Path,
    config: &Path,
    recording: &Path,
    rate: &str,
    seconds: u32,
) -> String {
    let port = robot_port(dir);
    let source = format!("replay:{}", recording.display());
    let mut text = run_header("replay", dir, config, seconds);
    text += &process_entry(
        "recorder",
        &strings(&["--topics", "/control/command", "--compression", "none"]),
        Some(1),
        "",
    );
    text += &sim_entry(dir);
    text += &process_entry(
        "bridge",
        &strings(&["--port", &port]),
        Some(0),
        "priority = 80\n",
    );
    text += &process_entry("segment", &[], Some(0), "");
    text += &process_entry("triangulate", &[], Some(0), "");
    text += &process_entry(
        "control",
        &strings(&["--trigger", "estimate"]),
        Some(0),
        "priority = 70\n",
    );
    // Capture last: every stage is subscribed before the first frame.
    text += &process_entry(
        "capture",
        &strings(&[
            "--source", &source, "--rate", rate, "--loop", "--frames", "all", "--stamps", "replay",
        ]),
        Some(1),
        "",
    );
    text
}
