//! momac beside the runtimes a user would pick instead: the same pipeline — stereo 640×480
//! mono8 frames → segment → triangulate → control → a command, from the same stage libraries
//! and configuration — on momac (processes over iceoryx2, under `launch`), on dora-rs 1.1 (a
//! dataflow of nodes, started with the `dora` CLI) and on copper-rs (cu29 1.3, one process, a
//! task graph), at 30 frames/s and at the most each sustains, in one run; then a kill -9 of the
//! segment stage mid-run on each.
//!
//! - **momac**: 3 s of the default scenario rendered and recorded (sim and capture), replayed
//!   looped (`capture --source replay:… --loop --stamps replay`, at `--rate 1` or `max`: the
//!   next frame when segment answered the last) through segment, triangulate and control
//!   (`--trigger estimate`, as the peers answer each estimate) with sim and bridge, pinned as
//!   `launch/sim.toml` pins. A recorder keeps `/control/command`; its traces give each frame's
//!   e2e. CPU: `/proc/<pid>/stat` of every process launch started, over a window that opens 3 s
//!   after launch started; memory: the session report's peak resident memory per process.
//! - **dora, copper**: `benches/peers/{dora,copper}/run.sh` (their READMEs say what each runs
//!   and how), built here first; each prints one JSON line of the same measures. Their frames
//!   are 64 pairs rendered at start by the same renderer, profile, scenario and seed (one
//!   crate, `benches/peers/common`, so both peers send the same pixels).
//!
//! E2e is per frame at control's output: the frame's capture stamp → the first command
//! derived from it (`CLOCK_MONOTONIC`), so bridge's serial write is not in it for any runtime.
//!
//! `cargo bench -p momac-benches --bench peers` (about 3 minutes, and the peers' builds the
//! first time: dora's takes about 20 minutes on 2 cores). `cargo test --benches` and
//! `benchmarks --quick` run momac's rows only, shortly: the peers are not built.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use momac_benches::launch_run::{
    FrameCommand, REPLAY_PROCESSES, build_binaries, finished_run, frame_commands, record_frames,
    replay_pipeline, scratch_dir, strings, workspace,
};
use momac_benches::results::{self, Results, Table, percentile};
use momac_types::thesis::VISION_PERIOD_NS;
use serde_json::Value;

/// momac's processes that carry the chain (what each peer's total is compared with).
const MOMAC_CHAIN: [&str; 4] = ["capture", "segment", "triangulate", "control"];
/// The stages every runtime has, by the same names.
const STAGES: [&str; 3] = ["segment", "triangulate", "control"];
/// When momac's measuring window opens after launch starts (its start-up is over by then).
const MOMAC_WARM_UP: Duration = Duration::from_secs(3);
/// The kill -9 comes this far into a run's window.
const KILL_AFTER_S: f64 = 3.0;

/// The rate a run asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Rate {
    Fps30,
    Max,
}

impl Rate {
    fn flag(self) -> &'static str {
        match self {
            Rate::Fps30 => "30",
            Rate::Max => "max",
        }
    }

    fn label(self) -> &'static str {
        match self {
            Rate::Fps30 => "30 frames/s",
            Rate::Max => "the most each sustains",
        }
    }
}

/// One runtime's run at one rate, in the measures every runtime gives.
#[derive(Debug, Clone, Default)]
struct Run {
    /// E2e per frame at control, µs: p50, p99, p99.9, max.
    e2e_us: [f64; 4],
    e2e_samples: u64,
    frames_emitted: u64,
    frames_commanded: u64,
    /// Frames that got no command.
    dropped: u64,
    /// The window the frames and CPU are counted over, s.
    seconds: f64,
    /// CPU per process over the window, % of one core.
    cpu_percent: BTreeMap<String, f64>,
    /// Peak resident memory per process, KiB.
    peak_rss_kib: BTreeMap<String, u64>,
    /// The processes that carry the chain (the totals' set).
    chain: Vec<String>,
    /// Start → the first command, ms.
    startup_ms: f64,
    /// What the runner said beside the figures.
    notes: Vec<String>,
}

impl Run {
    fn fps(&self) -> f64 {
        if self.seconds > 0.0 {
            self.frames_commanded as f64 / self.seconds
        } else {
            0.0
        }
    }

    fn chain_cpu(&self) -> f64 {
        self.chain
            .iter()
            .filter_map(|p| self.cpu_percent.get(p))
            .sum()
    }

    fn stages_cpu(&self) -> Option<f64> {
        STAGES
            .iter()
            .map(|s| self.cpu_percent.get(*s))
            .sum::<Option<f64>>()
    }

    /// The stages' peak resident memory (segment, triangulate and control), MB; `None` for a
    /// runtime without a process per stage.
    fn stages_rss_mb(&self) -> Option<f64> {
        let kib = STAGES
            .iter()
            .map(|s| self.peak_rss_kib.get(*s).copied())
            .sum::<Option<u64>>()?;
        Some(kib as f64 * 1024.0 / 1e6)
    }

    fn chain_rss_mb(&self) -> f64 {
        let kib: u64 = self
            .chain
            .iter()
            .filter_map(|p| self.peak_rss_kib.get(p))
            .sum();
        kib as f64 * 1024.0 / 1e6
    }
}

/// What a kill -9 of the segment stage did.
#[derive(Debug, Clone, Default)]
struct Fault {
    what_happened: String,
    restarted: Option<bool>,
    restart_ms: Option<f64>,
    blind_ms: Option<f64>,
    frames_lost: Option<u64>,
    others_ran_on: String,
}

// ---- momac -------------------------------------------------------------------------------

/// A process's utime + stime, clock ticks, and its parent's pid, from `/proc/<pid>/stat`.
fn stat(pid: u32) -> Option<(String, u32, u64)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let open = text.find('(')?;
    let close = text.rfind(')')?;
    let comm = text[open + 1..close].to_owned();
    let fields: Vec<&str> = text[close + 1..].split_whitespace().collect();
    // After the name: state (3), ppid (4), …, utime (14), stime (15).
    let ppid = fields.get(1)?.parse().ok()?;
    let ticks = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some((comm, ppid, ticks))
}

/// The children of `parent`: name → (pid, CPU ticks).
fn children(parent: u32) -> BTreeMap<String, (u32, u64)> {
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter_map(|pid| {
            let (comm, ppid, ticks) = stat(pid)?;
            (ppid == parent).then_some((comm, (pid, ticks)))
        })
        .collect()
}

fn clock_ticks_per_s() -> f64 {
    // SAFETY: sysconf only reads a configuration value.
    (unsafe { libc::sysconf(libc::_SC_CLK_TCK) }).max(1) as f64
}

/// momac's run: the replay of `recording` at `rate` through launch, its CPU sampled over a
/// `window_s` window, segment killed with SIGKILL `kill_after_s` into it if asked.
fn momac_run(
    bin: &Path,
    dir: &Path,
    recording: &Path,
    rate: Rate,
    window_s: f64,
    kill_after_s: Option<f64>,
) -> Result<(Run, Option<Fault>)> {
    std::fs::create_dir_all(dir)?;
    let config = workspace().join("config");
    let duration_s = (MOMAC_WARM_UP.as_secs_f64() + window_s + 1.0).ceil() as u32;
    let factor = match rate {
        Rate::Fps30 => "1",
        Rate::Max => "max",
    };
    let mut text = replay_pipeline(dir, &config, recording, factor, duration_s);
    if kill_after_s.is_some() {
        // As launch/sim.toml: a process that dies is restarted.
        text = text.replace("restart = \"never\"", "restart = \"on-failure\"");
    }
    let file = dir.join("run.toml");
    std::fs::write(&file, &text)?;
    let iox = dir.join("iox");
    std::fs::create_dir_all(&iox)?;
    let started_ns = momac_harness::monotonic_ns();
    let t0 = Instant::now();
    let mut launch = Command::new(bin.join("launch"))
        .current_dir(workspace())
        .arg(&file)
        .args(["--no-status", "--no-build", "--iox-root"])
        .arg(&iox)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()
        .context("starting launch")?;
    let launch_pid = launch.id();
    std::thread::sleep(MOMAC_WARM_UP.saturating_sub(t0.elapsed()));
    let window_start_ns = momac_harness::monotonic_ns();
    let before = children(launch_pid);
    let mut fault = None;
    if let Some(after) = kill_after_s {
        std::thread::sleep(Duration::from_secs_f64(after));
        let (old, _) = *before
            .get("segment")
            .context("no segment process to kill")?;
        let kill_ns = momac_harness::monotonic_ns();
        // SAFETY: kill(2) on the segment process this run's launch started.
        unsafe { libc::kill(old as i32, libc::SIGKILL) };
        let mut restart_ms = None;
        while t0.elapsed() < MOMAC_WARM_UP + Duration::from_secs_f64(window_s) {
            if let Some((new, _)) = children(launch_pid).get("segment")
                && *new != old
            {
                restart_ms = Some((momac_harness::monotonic_ns() - kill_ns) as f64 / 1e6);
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        fault = Some((kill_ns, restart_ms));
    }
    std::thread::sleep(
        (MOMAC_WARM_UP + Duration::from_secs_f64(window_s)).saturating_sub(t0.elapsed()),
    );
    let window_end_ns = momac_harness::monotonic_ns();
    let after = children(launch_pid);
    let status = launch.wait().context("waiting for launch")?;
    let (report, session) = finished_run(status, &dir.join("sessions"))?;
    let window_s = (window_end_ns - window_start_ns) as f64 / 1e9;
    let hz = clock_ticks_per_s();
    let mut cpu_percent = BTreeMap::new();
    for (name, (pid, end_ticks)) in &after {
        // A process restarted in the window counts from its start (its first incarnation's
        // CPU up to the kill is not read: the row says so).
        let start_ticks = before
            .get(name)
            .filter(|(p, _)| p == pid)
            .map_or(0, |(_, t)| *t);
        cpu_percent.insert(
            name.clone(),
            100.0 * end_ticks.saturating_sub(start_ticks) as f64 / hz / window_s,
        );
    }
    let peak_rss_kib = REPLAY_PROCESSES
        .iter()
        .filter_map(|p| Some(((*p).to_owned(), report.usage(p)?["peak_rss_kib"].as_u64()?)))
        .collect();
    let commands = frame_commands(&session.join("recording"))?;
    let startup_ms = commands.first().map_or(0.0, |c| {
        c.control_ns.saturating_sub(started_ns) as f64 / 1e6
    });
    let in_window: Vec<&FrameCommand> = commands
        .iter()
        .filter(|c| (window_start_ns..window_end_ns).contains(&c.capture_ns))
        .collect();
    let mut e2e: Vec<u64> = in_window.iter().map(|c| c.e2e_ns()).collect();
    e2e.sort_unstable();
    let frames_emitted = match (in_window.first(), in_window.last()) {
        (Some(a), Some(b)) => b.frame_seq - a.frame_seq + 1,
        _ => 0,
    };
    let us = |q: f64| percentile(&e2e, q) as f64 / 1e3;
    let run = Run {
        e2e_us: [us(0.5), us(0.99), us(0.999), us(1.0)],
        e2e_samples: e2e.len() as u64,
        frames_emitted,
        frames_commanded: in_window.len() as u64,
        dropped: frames_emitted.saturating_sub(in_window.len() as u64),
        seconds: window_s,
        cpu_percent,
        peak_rss_kib,
        chain: MOMAC_CHAIN.iter().map(|s| (*s).to_owned()).collect(),
        startup_ms,
        notes: vec![],
    };
    let fault = fault.map(|(kill_ns, restart_ms)| {
        let before_kill = commands.iter().rfind(|c| c.capture_ns < kill_ns);
        let after_kill = commands.iter().find(|c| c.capture_ns >= kill_ns);
        let segment_restarts = report
            .0["processes"]
            .as_array()
            .and_then(|ps| ps.iter().find(|p| p["name"] == "segment"))
            .and_then(|p| p["restarts"].as_u64())
            .unwrap_or(0);
        let others: Vec<&str> = ["capture", "triangulate", "control"]
            .into_iter()
            .filter(|p| before.get(*p).map(|b| b.0) == after.get(*p).map(|a| a.0))
            .collect();
        Fault {
            what_happened: format!(
                "launch restarted segment ({segment_restarts} restart{}); its peers kept their ports",
                if segment_restarts == 1 { "" } else { "s" }
            ),
            restarted: Some(restart_ms.is_some()),
            restart_ms,
            blind_ms: after_kill.map(|c| c.control_ns.saturating_sub(kill_ns) as f64 / 1e6),
            frames_lost: match (before_kill, after_kill) {
                (Some(b), Some(a)) => Some(a.frame_seq.saturating_sub(b.frame_seq + 1)),
                _ => None,
            },
            others_ran_on: if others.len() == 3 {
                "yes: capture, triangulate, control never stopped".into()
            } else {
                format!("only {}", others.join(", "))
            },
        }
    });
    Ok((run, fault))
}

// ---- the peers ---------------------------------------------------------------------------

/// The peers' folder.
fn peers_dir() -> PathBuf {
    workspace().join("benches/peers")
}

/// The environment a peer is built and run in: the user's shell's, without what `cargo bench`
/// adds for its bench (`CARGO_*` of this package, `LD_LIBRARY_PATH`, …), which would make the
/// peers' build scripts see a changed environment and rebuild them on every switch between
/// `run.sh` by hand and this bench.
fn peer_command(program: impl AsRef<std::ffi::OsStr>) -> Command {
    const KEPT: [&str; 9] = [
        "PATH",
        "HOME",
        "USER",
        "TMPDIR",
        "LANG",
        "TERM",
        "CARGO_HOME",
        "CARGO_BUILD_JOBS",
        "CARGO_NET_OFFLINE",
    ];
    let mut cmd = Command::new(program);
    cmd.env_clear();
    for (k, v) in std::env::vars_os() {
        let name = k.to_string_lossy();
        // Every `RUSTUP_*` too: without the user's toolchain choice (`RUSTUP_TOOLCHAIN`) and
        // `RUSTUP_AUTO_INSTALL=0`, rustup's proxies may start installing a toolchain, each
        // racing the others.
        if KEPT.contains(&name.as_ref()) || name.starts_with("RUSTUP_") {
            cmd.env(k, v);
        }
    }
    cmd
}

/// Runs `cmd`, its output to our stderr, failing with `what` and how to skip it.
fn build_step(what: &str, cmd: &mut Command) -> Result<()> {
    let status = cmd
        .stdout(Stdio::inherit())
        .status()
        .with_context(|| format!("{what}: could not start"))?;
    ensure!(
        status.success(),
        "{what} failed ({status}); `benchmarks --quick` or `--only` without `peers` skips the peers"
    );
    Ok(())
}

/// Installs dora's CLI and builds both peers (their own workspaces and target folders);
/// returns how long it took, s.
fn build_peers() -> Result<f64> {
    let t = Instant::now();
    let dora = peers_dir().join("dora");
    if !dora.join(".venv/bin/dora").is_file() {
        eprintln!(
            "peers: installing dora-rs-cli 1.1.0 into {}",
            dora.join(".venv").display()
        );
        build_step(
            "python3 -m venv",
            peer_command("python3")
                .args(["-m", "venv", ".venv"])
                .current_dir(&dora),
        )?;
        build_step(
            "pip install dora-rs-cli==1.1.0",
            peer_command(dora.join(".venv/bin/pip"))
                .args(["install", "--quiet", "dora-rs-cli==1.1.0"])
                .current_dir(&dora),
        )?;
    }
    for peer in ["dora", "copper"] {
        let here = peers_dir().join(peer);
        eprintln!("peers: building {} (release)", here.display());
        build_step(
            &format!("cargo build of the {peer} peer"),
            peer_command(env!("CARGO"))
                .args(["build", "--release", "--quiet"])
                .current_dir(&here)
                // Each peer is its own workspace with its own target folder (dora's dataflow
                // names its nodes by that path).
                .env("CARGO_TARGET_DIR", here.join("target")),
        )?;
    }
    Ok(t.elapsed().as_secs_f64())
}

/// Runs a peer's `run.sh` with `args`; its one JSON line.
fn peer_json(peer: &str, args: &[&str]) -> Result<Value> {
    let here = peers_dir().join(peer);
    eprintln!("peers: {peer} {}", args.join(" "));
    let out = peer_command(here.join("run.sh"))
        .args(args)
        .env("CARGO_TARGET_DIR", here.join("target"))
        .stderr(Stdio::inherit())
        .output()
        .with_context(|| format!("running {}/run.sh", here.display()))?;
    ensure!(
        out.status.success(),
        "{peer}/run.sh {} failed ({})",
        args.join(" "),
        out.status
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .rfind(|l| l.trim_start().starts_with('{'))
        .with_context(|| format!("{peer}/run.sh printed no JSON line: {text}"))?;
    serde_json::from_str(line).with_context(|| format!("{peer}/run.sh: not JSON: {line}"))
}

/// A number at `path` (keys separated by '.') of a peer's JSON, or an error naming it.
fn num(v: &Value, peer: &str, path: &str) -> Result<f64> {
    path.split('.')
        .try_fold(v, |v, k| v.get(k))
        .and_then(Value::as_f64)
        .with_context(|| format!("{peer}'s JSON has no number at {path}: {v}"))
}

fn map_of<T>(v: &Value, f: impl Fn(&Value) -> Option<T>) -> BTreeMap<String, T> {
    v.as_object()
        .into_iter()
        .flatten()
        .filter_map(|(k, x)| Some((k.clone(), f(x)?)))
        .collect()
}

/// dora's run at `rate`.
fn dora_run(rate: Rate, seconds: f64) -> Result<Run> {
    let v = peer_json(
        "dora",
        &["--rate", rate.flag(), "--seconds", &seconds.to_string()],
    )?;
    dora_from(&v)
}

fn dora_from(v: &Value) -> Result<Run> {
    let cpu_percent = map_of(&v["cpu_percent"], Value::as_f64);
    ensure!(
        !cpu_percent.is_empty(),
        "dora's JSON has no cpu_percent: {v}"
    );
    let frames_commanded = num(v, "dora", "frames_with_command")? as u64;
    Ok(Run {
        e2e_us: [
            num(v, "dora", "e2e_us.p50")?,
            num(v, "dora", "e2e_us.p99")?,
            num(v, "dora", "e2e_us.p999")?,
            num(v, "dora", "e2e_us.max")?,
        ],
        e2e_samples: num(v, "dora", "e2e_us.count")? as u64,
        frames_emitted: num(v, "dora", "frames_emitted")? as u64,
        frames_commanded,
        dropped: num(v, "dora", "dropped")? as u64,
        seconds: num(v, "dora", "seconds")?,
        // The sink is the measuring node, as momac's recorder: not in the chain.
        chain: cpu_percent
            .keys()
            .filter(|k| k.as_str() != "sink")
            .cloned()
            .collect(),
        cpu_percent,
        peak_rss_kib: map_of(&v["peak_rss_kb"], Value::as_u64),
        startup_ms: num(v, "dora", "startup_ms")?,
        notes: vec![format!(
            "start-up includes pre-rendering the frames, {:.0} ms",
            num(v, "dora", "render_ms").unwrap_or(0.0)
        )],
    })
}

/// copper's run at `rate`, with copper's CopperList log on (as it ships) or off.
fn copper_run(rate: Rate, seconds: f64, log: bool) -> Result<Run> {
    let v = peer_json(
        "copper",
        &[
            "--rate",
            rate.flag(),
            "--seconds",
            &seconds.to_string(),
            "--copper-log",
            if log { "on" } else { "off" },
        ],
    )?;
    let p = "copper";
    let process = "copper (one process)".to_owned();
    Ok(Run {
        e2e_us: [
            num(&v, p, "e2e_p50_us")?,
            num(&v, p, "e2e_p99_us")?,
            num(&v, p, "e2e_p999_us")?,
            num(&v, p, "e2e_max_us")?,
        ],
        e2e_samples: num(&v, p, "e2e_samples")? as u64,
        frames_emitted: num(&v, p, "frames_emitted")? as u64,
        frames_commanded: num(&v, p, "frames_commanded")? as u64,
        dropped: num(&v, p, "dropped")? as u64,
        seconds: num(&v, p, "seconds")?,
        cpu_percent: BTreeMap::from([(process.clone(), num(&v, p, "cpu_percent")?)]),
        peak_rss_kib: BTreeMap::from([(process.clone(), num(&v, p, "peak_rss_kib")? as u64)]),
        chain: vec![process],
        startup_ms: num(&v, p, "startup_ms")?,
        notes: vec![format!(
            "start-up includes pre-rendering the frames, {:.0} ms",
            num(&v, p, "prerender_ms").unwrap_or(0.0)
        )],
    })
}

/// dora's kill -9 of its segment node, with the dataflow's restart policy (`on-failure`).
fn dora_fault(seconds: f64) -> Result<Fault> {
    let v = peer_json(
        "dora",
        &[
            "--rate",
            "30",
            "--seconds",
            &seconds.to_string(),
            "--kill-segment-after",
            &KILL_AFTER_S.to_string(),
        ],
    )?;
    let f = &v["fault"];
    ensure!(f.is_object(), "dora's JSON has no fault: {v}");
    let restarted = f["restarted"].as_bool();
    let running = f["running_at_end"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(Value::as_str)
        .collect::<Vec<_>>();
    Ok(Fault {
        what_happened: if restarted == Some(true) {
            "the daemon restarted the segment node (restart_policy: on-failure)".into()
        } else {
            "the segment node stayed dead; no restart".into()
        },
        restarted,
        restart_ms: f["restart_ms"].as_f64(),
        blind_ms: f["blind_ms"].as_f64(),
        frames_lost: f["frames_lost"].as_u64(),
        others_ran_on: format!("running at the end: {}", running.join(", ")),
    })
}

/// copper's kill -9 of its segment stage: the stage is a task in the one process, so the
/// process is what is killed; whether anything of the pipeline runs on afterwards.
fn copper_fault(seconds: f64) -> Result<Fault> {
    let exe = peers_dir().join("copper/target/release/momac-copper-peer");
    ensure!(exe.is_file(), "{} not built", exe.display());
    let mut child = peer_command(&exe)
        .args(["--rate", "30", "--seconds", &seconds.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .with_context(|| format!("{}", exe.display()))?;
    // Its start-up (the pre-render) and KILL_AFTER_S of running.
    std::thread::sleep(Duration::from_secs_f64(2.0 + KILL_AFTER_S));
    let pid = child.id();
    ensure!(
        child.try_wait()?.is_none(),
        "the copper peer ended before the kill"
    );
    // SAFETY: kill(2) on the child this bench spawned.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    let status = child.wait()?;
    let mut line = String::new();
    if let Some(mut out) = child.stdout.take() {
        use std::io::Read;
        let _ = out.read_to_string(&mut line);
    }
    let left = std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|p| {
            stat(*p).is_some_and(|(comm, ppid, _)| ppid == pid || comm == "momac-copper-pe")
        })
        .count();
    Ok(Fault {
        what_happened: format!(
            "the whole pipeline ended ({status}), {}; copper restarts nothing (an outside supervisor would restart the process)",
            if line.trim().is_empty() {
                "no report"
            } else {
                "a report line"
            }
        ),
        restarted: Some(false),
        restart_ms: None,
        blind_ms: None,
        frames_lost: None,
        others_ran_on: format!("no: one process, {left} left running"),
    })
}

// ---- the tables --------------------------------------------------------------------------

/// A runtime's column.
struct Column {
    name: &'static str,
    run: Option<Run>,
}

fn ratio(momac: f64, peer: f64) -> String {
    if peer > 0.0 && momac.is_finite() {
        format!("{:.2}", momac / peer)
    } else {
        "–".into()
    }
}

fn side_by_side(rate: Rate, cols: &[Column], not_run: &str) -> Table {
    let mut columns = vec!["measure".to_owned()];
    columns.extend(cols.iter().map(|c| c.name.to_owned()));
    columns.extend(cols[1..].iter().map(|c| format!("momac : {}", c.name)));
    columns.push("thesis".into());
    type Measure = (&'static str, fn(&Run) -> Option<f64>, usize, String);
    let measures: Vec<Measure> = vec![
        (
            "e2e per frame p50, ms",
            |r| Some(r.e2e_us[0] / 1e3),
            2,
            "–".into(),
        ),
        (
            "e2e per frame p99, ms",
            |r| Some(r.e2e_us[1] / 1e3),
            2,
            format!("≤ {} (vision period)", VISION_PERIOD_NS / 1_000_000),
        ),
        (
            "e2e per frame p99.9, ms",
            |r| Some(r.e2e_us[2] / 1e3),
            2,
            "–".into(),
        ),
        (
            "e2e per frame max, ms",
            |r| Some(r.e2e_us[3] / 1e3),
            2,
            "–".into(),
        ),
        (
            "frames/s with a command",
            |r| Some(r.fps()),
            1,
            format!("{:.1}", 1e9 / VISION_PERIOD_NS as f64),
        ),
        (
            "frames emitted",
            |r| Some(r.frames_emitted as f64),
            0,
            "–".into(),
        ),
        (
            "frames dropped (no command)",
            |r| Some(r.dropped as f64),
            0,
            "–".into(),
        ),
        (
            "CPU of the chain, % of a core",
            |r| Some(r.chain_cpu()),
            1,
            "–".into(),
        ),
        (
            "CPU of segment + triangulate + control, %",
            Run::stages_cpu,
            1,
            "–".into(),
        ),
        (
            "CPU per frame of the chain, µs",
            |r| (r.fps() > 0.0).then(|| r.chain_cpu() / 100.0 / r.fps() * 1e6),
            0,
            "–".into(),
        ),
        (
            "peak resident memory of the chain, MB",
            |r| Some(r.chain_rss_mb()),
            1,
            "–".into(),
        ),
        (
            "peak resident memory of segment + triangulate + control, MB",
            Run::stages_rss_mb,
            1,
            "–".into(),
        ),
        (
            "start-up: start → first command, ms",
            |r| Some(r.startup_ms),
            0,
            "–".into(),
        ),
    ];
    let rows = measures
        .iter()
        .map(|(label, f, digits, thesis)| {
            let mut row = vec![(*label).to_owned()];
            let values: Vec<Option<f64>> =
                cols.iter().map(|c| c.run.as_ref().and_then(f)).collect();
            row.extend(cols.iter().zip(&values).map(|(c, v)| match (&c.run, v) {
                (_, Some(x)) => format!("{x:.digits$}", digits = *digits),
                // Run, but it has no such figure (copper has no process per stage).
                (Some(_), None) => "–".to_owned(),
                (None, None) => not_run.to_owned(),
            }));
            row.extend(values[1..].iter().map(|v| match (values[0], v) {
                (Some(m), Some(p)) => ratio(m, *p),
                _ => "–".into(),
            }));
            row.push(thesis.clone());
            row
        })
        .collect();
    let mut notes = vec![
        "e2e per frame: the frame's capture stamp → the first command derived from it at control's output (CLOCK_MONOTONIC), every runtime the same way; momac's from the recorded /control/command traces in its window, the peers' from their sink's HDR histogram over the whole run".into(),
        "the chain: momac's capture, segment, triangulate and control (not sim, bridge or the recorder that measures); dora's nodes but the sink, with its daemon and coordinator; copper's one process; momac : peer is momac's figure ÷ the peer's (below 1: momac's is lower)".into(),
        "memory of the chain: the peers' sources pre-render their frames with momac's renderer, whose peak stays in their figure; momac's capture replays a recording and renders nothing; the stages' row compares like with like".into(),
        "momac's frames: a recording (uncompressed) replayed looped, capture copying each pair from the file's pages into shared memory; the peers': the same 64 pairs for both (benches/peers/common), rendered before the first frame and copied into their transport per frame; same renderer, camera profile, scenario and seed as momac's recording, not its exact frames; copper's rows have no per-stage figure (one process)".into(),
    ];
    if rate == Rate::Max {
        notes.push("max: each runtime's next frame goes out when the last one has been answered by segment (momac's replay --rate max and dora's ack) or when the last CopperList ended (copper): the most each sustains with nothing queued".into());
    }
    for c in cols {
        if let Some(r) = &c.run {
            notes.extend(r.notes.iter().map(|n| format!("{}: {n}", c.name)));
        }
    }
    Table {
        title: format!("the same pipeline on three runtimes, at {}", rate.label()),
        columns,
        rows,
        notes,
    }
}

fn process_table(runs: &[(&str, Rate, &Run)]) -> Table {
    let mut rows = Vec::new();
    for (name, rate, run) in runs {
        for (process, cpu) in &run.cpu_percent {
            rows.push(vec![
                (*name).to_owned(),
                rate.flag().to_owned(),
                process.clone(),
                format!("{cpu:.1}"),
                run.peak_rss_kib
                    .get(process)
                    .map_or("–".into(), |k| format!("{:.1}", *k as f64 * 1024.0 / 1e6)),
                if run.chain.contains(process) {
                    "yes"
                } else {
                    "no"
                }
                .into(),
            ]);
        }
    }
    Table {
        title: "CPU and peak resident memory of every process".into(),
        columns: strings(&[
            "runtime",
            "rate",
            "process",
            "CPU, % of a core",
            "peak resident, MB",
            "in the chain",
        ]),
        rows,
        notes: vec![
            "CPU: utime + stime from /proc over each run's window ÷ its wall time; momac's processes are pinned as launch/sim.toml pins (the chain on core 0), the peers' are not pinned (neither offers it by default); peak resident: momac's from launch's report (ru_maxrss when each process was reaped), the peers' VmHWM at the end of the window".into(),
        ],
    }
}

fn fault_table(faults: &[(&str, Result<Fault>)]) -> Table {
    let opt = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.0}"));
    let rows = faults
        .iter()
        .map(|(name, f)| match f {
            Ok(f) => vec![
                (*name).to_owned(),
                f.what_happened.clone(),
                f.restarted
                    .map_or("–".into(), |r| if r { "yes" } else { "no" }.into()),
                opt(f.restart_ms),
                opt(f.blind_ms),
                f.frames_lost.map_or("–".into(), |n| n.to_string()),
                f.others_ran_on.clone(),
            ],
            Err(e) => {
                let mut row = vec![(*name).to_owned(), format!("not measured: {e:#}")];
                row.extend(std::iter::repeat_n("–".to_owned(), 5));
                row
            }
        })
        .collect();
    Table {
        title: format!("kill -9 of the segment stage {KILL_AFTER_S} s into a 30 frames/s run"),
        columns: strings(&[
            "runtime",
            "what happens",
            "segment back",
            "restart, ms",
            "blind: kill → a new frame's command, ms",
            "frames lost",
            "the rest ran on",
        ]),
        rows,
        notes: vec![
            "momac: launch (launch/sim.toml's restart = on-failure) notices the death on the pidfd and starts a new segment; dora: restart_policy: on-failure in the dataflow (dora's default is never); copper: the stage is a task of the one process, so kill -9 takes the process".into(),
        ],
    }
}

fn main() -> Result<()> {
    let test_mode = results::test_mode();
    let bin = build_binaries(&REPLAY_PROCESSES)?;
    let root = scratch_dir("mbr")?;
    let seconds = if test_mode { 2.0 } else { 10.0 };
    let outcome = (|| -> Result<Vec<Table>> {
        let peers_built_s = if test_mode {
            None
        } else {
            Some(build_peers()?)
        };
        let recording = record_frames(&bin, &root.join("record"), &workspace().join("config"), 3)?;
        let mut tables = Vec::new();
        let mut every = Vec::new();
        for rate in [Rate::Fps30, Rate::Max] {
            eprintln!("peers: momac at {}", rate.flag());
            let (momac, _) = momac_run(
                &bin,
                &root.join(format!("momac-{}", rate.flag())),
                &recording,
                rate,
                seconds,
                None,
            )?;
            ensure!(
                momac.e2e_samples > 0,
                "momac at {}: no command in the window",
                rate.flag()
            );
            let (dora, copper, copper_nolog) = if test_mode {
                (None, None, None)
            } else {
                (
                    Some(dora_run(rate, seconds)?),
                    Some(copper_run(rate, seconds, true)?),
                    Some(copper_run(rate, seconds, false)?),
                )
            };
            let cols = [
                Column {
                    name: "momac",
                    run: Some(momac),
                },
                Column {
                    name: "dora-rs 1.1",
                    run: dora,
                },
                Column {
                    name: "copper-rs 1.3",
                    run: copper,
                },
                Column {
                    name: "copper-rs 1.3, log off",
                    run: copper_nolog,
                },
            ];
            let mut t = side_by_side(rate, &cols, "not run (smoke run)");
            if let Some(s) = peers_built_s {
                t.notes.push(format!(
                    "the peers' install and builds took {s:.0} s of this run (nothing to do once built)"
                ));
            }
            tables.push(t);
            for c in cols {
                if let Some(r) = c.run {
                    every.push((c.name, rate, r));
                }
            }
        }
        let refs: Vec<(&str, Rate, &Run)> = every.iter().map(|(n, r, x)| (*n, *r, x)).collect();
        tables.push(process_table(&refs));
        eprintln!("peers: kill -9 of segment");
        let fault_s = if test_mode { 5.0 } else { 8.0 };
        let (_, momac_fault) = momac_run(
            &bin,
            &root.join("momac-kill"),
            &recording,
            Rate::Fps30,
            fault_s,
            Some(if test_mode { 1.5 } else { KILL_AFTER_S }),
        )?;
        let mut faults = vec![(
            "momac",
            momac_fault.context("the kill run gave no fault figures"),
        )];
        if !test_mode {
            faults.push(("dora-rs 1.1", dora_fault(fault_s)));
            faults.push(("copper-rs 1.3", copper_fault(fault_s)));
        }
        tables.push(fault_table(&faults));
        Ok(tables)
    })();
    match outcome {
        Ok(tables) => {
            let _ = std::fs::remove_dir_all(&root);
            results::write(&Results {
                benchmark: "peers".into(),
                test_mode,
                tables,
            })?;
            Ok(())
        }
        Err(e) => {
            eprintln!("peers: sessions kept in {}", root.display());
            bail!(e)
        }
    }
}
