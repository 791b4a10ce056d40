//! `launch`: runs a momac launch file — starts the processes pinned and in order, restarts the
//! one that dies, shows the live status, and writes the latency report at the end.
//!
//! Exit codes: 0 after a normal end (Ctrl-C/SIGTERM, the duration, a process announcing the
//! run is done with success); 2 when the launch file, the command line or a process's
//! configuration cannot be used, or another launch runs in the same iceoryx2 prefix (nothing
//! was started); 1 when the run failed (announced so, or a required process was given up) or
//! launch itself failed while running. The last line says how the run went and why.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use momac_harness::Failure;
use momac_launch::launch_file::{LaunchFile, available_cores};
use momac_launch::status::Console;
use momac_launch::{preflight, report, supervisor};
use tracing::{info, warn};

/// Runs a momac launch file: the whole closed loop in simulation by default.
#[derive(Parser, Debug)]
#[command(name = "launch", version, about)]
struct Args {
    /// The launch file.
    #[arg(default_value = "launch/sim.toml", value_name = "FILE")]
    file: PathBuf,
    /// Stop after this many seconds (overrides `run.duration_s`; 0: until Ctrl-C).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Parent folder of the session folders (overrides `run.session_dir`).
    #[arg(long, value_name = "DIR")]
    session_dir: Option<PathBuf>,
    /// iceoryx2 prefix of the run (overrides `run.iox_prefix`).
    #[arg(long, value_name = "PREFIX")]
    iox_prefix: Option<String>,
    /// iceoryx2 root directory for node and service files (iceoryx2's default when absent).
    #[arg(long, env = "MOMAC_IOX_ROOT", value_name = "DIR")]
    iox_root: Option<PathBuf>,
    /// No live status table.
    #[arg(long)]
    no_status: bool,
    /// Check the launch file, its binaries and every process's configuration, print the plan,
    /// start nothing.
    #[arg(long)]
    check: bool,
    /// Under `cargo run`, do not build the process binaries first.
    #[arg(long)]
    no_build: bool,
    /// Do not record the session: leaves out the launch file's `recorder` process(es).
    #[arg(long)]
    no_record: bool,
    /// No live view: leaves out the launch file's `live` process(es) (Foxglove WebSocket).
    #[arg(long)]
    no_live: bool,
}

fn main() -> ExitCode {
    let console = Console::new();
    let session_log = SessionLog::default();
    init_logging(&console, &session_log);
    let args = Args::parse();
    let outcome = prepare(&args)
        .map_err(Failure::Usage)
        .and_then(|(file, binaries)| {
            if args.check {
                for (p, b) in file.processes.iter().zip(&binaries) {
                    let words: Vec<&str> = p
                        .subcommand
                        .iter()
                        .chain(&p.args)
                        .map(String::as_str)
                        .collect();
                    println!("{}: {} {}", p.name, b.display(), words.join(" "));
                }
                println!("{}: ok", file.path.display());
                return Ok(());
            }
            run(&args, file, binaries, &console, &session_log).map_err(|e| {
                console.finish(); // the error prints below the last status, not into it
                session_log.note(&format!("launch: {e:#}"));
                Failure::Runtime(e)
            })
        });
    momac_harness::exit("launch", outcome)
}

/// Loads and checks the launch file with the command-line overrides, builds the binaries when
/// started by `cargo run`, finds them and checks the cores.
fn prepare(args: &Args) -> Result<(LaunchFile, Vec<PathBuf>)> {
    let mut file = LaunchFile::load(&args.file).map_err(|e| {
        if !args.file.exists() && args.file == Path::new("launch/sim.toml") {
            anyhow::anyhow!("{e}\n(run from the workspace root, or pass a launch file)")
        } else {
            anyhow::anyhow!("{e}")
        }
    })?;
    if let Some(d) = args.duration {
        anyhow::ensure!(d.is_finite() && d >= 0.0, "--duration {d}: must be ≥ 0 s");
        file.run.duration = (d > 0.0).then(|| std::time::Duration::from_secs_f64(d));
    }
    if let Some(dir) = &args.session_dir {
        file.run.session_dir = dir.clone();
    }
    if let Some(p) = &args.iox_prefix {
        file.run.iox_prefix = p.clone();
    }
    if args.no_record {
        file.processes.retain(|p| p.binary != "recorder");
    }
    if args.no_live {
        file.processes.retain(|p| p.binary != "live");
    }
    let exe = std::env::current_exe().context("finding launch's own binary")?;
    let beside = exe.parent().map(Path::to_path_buf);
    if !args.no_build && !args.check {
        build_under_cargo(&file, beside.as_deref())?;
    }
    let resolved = file
        .resolve(beside.as_deref(), &available_cores())
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    for w in &resolved.warnings {
        warn!("launch: {w}");
    }
    let verdicts = preflight::check_all(&file, &resolved.binaries);
    if let Some(msg) = preflight::failure_message(&verdicts) {
        anyhow::bail!("{msg}");
    }
    info!(
        "launch: the configuration of {} process(es) loads",
        verdicts.len()
    );
    if !args.check {
        supervisor::check_domain(&file.run.iox_prefix, args.iox_root.as_deref())?;
    }
    Ok((file, resolved.binaries))
}

/// Under `cargo run` (cargo sets `CARGO` and `CARGO_PKG_NAME` for the program it runs), builds
/// the launch file's binaries that are workspace binaries, with launch's own profile, so that
/// `cargo run --release` on a fresh clone runs the whole loop: cargo only builds the binary it
/// runs, and the processes are other packages' binaries.
fn build_under_cargo(file: &LaunchFile, beside: Option<&Path>) -> Result<()> {
    let (Some(cargo), Ok(pkg)) = (std::env::var_os("CARGO"), std::env::var("CARGO_PKG_NAME"))
    else {
        return Ok(());
    };
    if pkg != env!("CARGO_PKG_NAME") {
        return Ok(());
    }
    let Some(dir) = beside else { return Ok(()) };
    let release = dir.file_name().is_some_and(|n| n == "release");
    let workspace_bins = workspace_binaries(&cargo)?;
    let mut bins: Vec<&str> = file
        .processes
        .iter()
        .map(|p| p.binary.as_str())
        .filter(|b| !b.contains('/') && workspace_bins.iter().any(|w| w == b))
        .collect();
    bins.dedup();
    if bins.is_empty() {
        return Ok(());
    }
    let mut cmd = std::process::Command::new(cargo);
    cmd.args(["build", "--quiet", "--workspace"]);
    for b in &bins {
        cmd.args(["--bin", b]);
    }
    if release {
        cmd.arg("--release");
    }
    if let Some(target) = dir.parent() {
        cmd.env("CARGO_TARGET_DIR", target);
    }
    info!(
        "launch: started by cargo: building {} ({})",
        bins.join(", "),
        if release { "release" } else { "debug" }
    );
    let status = cmd.status().context("running cargo build")?;
    anyhow::ensure!(
        status.success(),
        "cargo build of {} failed (see above)",
        bins.join(", ")
    );
    Ok(())
}

/// The names of the workspace's binaries, from `cargo metadata` (so a process added to the
/// workspace is built without a list to keep here).
fn workspace_binaries(cargo: &std::ffi::OsStr) -> Result<Vec<String>> {
    let out = std::process::Command::new(cargo)
        .args(["metadata", "--no-deps", "--format-version", "1"])
        .output()
        .context("running cargo metadata")?;
    anyhow::ensure!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr).trim()
    );
    let meta: serde_json::Value =
        serde_json::from_slice(&out.stdout).context("reading cargo metadata's output")?;
    let mut bins = Vec::new();
    for package in meta["packages"].as_array().into_iter().flatten() {
        for target in package["targets"].as_array().into_iter().flatten() {
            let is_bin = target["kind"]
                .as_array()
                .is_some_and(|k| k.iter().any(|k| k == "bin"));
            if is_bin && let Some(name) = target["name"].as_str() {
                bins.push(name.to_string());
            }
        }
    }
    Ok(bins)
}

fn run(
    args: &Args,
    file: LaunchFile,
    binaries: Vec<PathBuf>,
    console: &Console,
    session_log: &SessionLog,
) -> Result<()> {
    let session = supervisor::create_session_dir(&file.run.session_dir, &file.run.name)?;
    session_log.open(&session.join("launch.log"))?;
    supervisor::snapshot_inputs(&file, &session)?;
    if let Some(p) = file.processes.iter().find(|p| p.terminal) {
        // The terminal is the child's from its start on: launch draws nothing over it.
        info!(
            "launch: {} has the terminal; launch's status and log go to {} until the run ends",
            p.name,
            session.join("launch.log").display()
        );
        console.divert(Box::new(session_log.clone()));
    }
    let outcome = supervisor::run(
        supervisor::Options {
            file,
            binaries,
            session: session.clone(),
            iox_root: args.iox_root.clone(),
            status: !args.no_status,
        },
        console,
    );
    // The terminal child (if any) has ended: the terminal is launch's for the last lines.
    momac_launch::child::reclaim_terminal();
    let outcome = outcome?;
    console.finish();
    let report = report::build(&session, &outcome.run)?;
    report.write(&session)?;
    println!("{}", report.text());
    info!(
        "launch: ended ({}); session {}",
        outcome.end_reason,
        session.display()
    );
    // The one line to act on, last on the terminal.
    let how = outcome
        .run_outcome
        .map_or("ended".to_string(), supervisor::outcome_name);
    println!("{how}: {}", outcome.reason);
    if outcome.run_outcome == Some(momac_types::msg::RunOutcome::Failure) {
        anyhow::bail!(
            "the run failed: {}; session {}",
            outcome.reason,
            session.display()
        );
    }
    Ok(())
}

/// launch's own log, also written to the session folder once it exists.
#[derive(Clone, Default)]
struct SessionLog(std::sync::Arc<std::sync::Mutex<Option<std::fs::File>>>);

impl SessionLog {
    /// Appends a line to the session's log only (the terminal has it already).
    fn note(&self, line: &str) {
        if let Some(f) = self.0.lock().unwrap_or_else(|p| p.into_inner()).as_mut() {
            let _ = writeln!(f, "{line}");
        }
    }

    fn open(&self, path: &Path) -> Result<()> {
        let f =
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        *self.0.lock().unwrap_or_else(|p| p.into_inner()) = Some(f);
        Ok(())
    }
}

impl std::io::Write for SessionLog {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self.0.lock().unwrap_or_else(|p| p.into_inner()).as_mut() {
            Some(f) => f.write(buf),
            None => Ok(buf.len()),
        }
    }
    fn flush(&mut self) -> std::io::Result<()> {
        match self.0.lock().unwrap_or_else(|p| p.into_inner()).as_mut() {
            Some(f) => f.flush(),
            None => Ok(()),
        }
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for SessionLog {
    type Writer = SessionLog;
    fn make_writer(&'a self) -> Self::Writer {
        self.clone()
    }
}

/// Logs to the console (above the live status) and to the session's `launch.log`.
fn init_logging(console: &Console, session_log: &SessionLog) {
    use tracing_subscriber::prelude::*;
    use tracing_subscriber::{EnvFilter, fmt};
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::registry()
        .with(filter)
        .with(
            fmt::layer()
                .with_target(false)
                .with_writer(console.log_writer())
                .with_ansi(console.log_ansi()),
        )
        .with(
            fmt::layer()
                .with_target(false)
                .with_writer(session_log.clone())
                .with_ansi(false),
        )
        .try_init();
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
}
