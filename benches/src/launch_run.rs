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
