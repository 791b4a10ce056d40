//! `momac-dora-bench`: runs the dataflow under dora for S seconds and prints ONE JSON line.
//!
//! Isolated from any other dora on the machine: its own `HOME` (dora keeps the coordinator's
//! store and logs under it), its own coordinator port, a run folder under `runs/`. It starts
//! the daemon and the coordinator (`dora up`, mode `start`; or lets `dora run` be the daemon,
//! mode `run`), starts the dataflow, waits for the first command, measures for S seconds, stops
//! the dataflow and tears dora down.
//!
//! Figures: from the nodes' reports (`MOMAC_DORA_OUT`) — frames emitted, frames that produced
//! a command, e2e per frame (capture → control stamp); from `/proc` — CPU of every process
//! (utime + stime over the measured window ÷ its wall time, % of one core) and its peak
//! resident memory (VmHWM); start-up — `dora start` (or `dora run`) → first command.
//!
//! `--kill-segment-after T`: kill -9 of the segment node T s into the window; the JSON's
//! `fault` says whether the daemon restarted it, after how long, and whether the commands came
//! back.
//!
//! Usage: `momac-dora-bench [--seconds S] [--rate HZ|max] [--frames N] [--mode start|run]
//! [--dataflow FILE] [--dora PATH] [--kill-segment-after T]
//! [--restart-policy never|on-failure|always] [--keep]`
//!
//! `--restart-policy`: runs a copy of the dataflow file (in the run folder, node paths made
//! absolute) with that `restart_policy` on every node.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use momac_dora_peer::{Rate, SinkReport, SinkTimeline, SourceReport, StageReport, monotonic_ns};
use serde::Serialize;
use serde_json::json;

/// The node binaries, in pipeline order.
const NODES: [&str; 5] = ["source", "segment", "triangulate", "control", "sink"];
/// How long dora may take from start to the first command.
const STARTUP_LIMIT: Duration = Duration::from_secs(60);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    /// `dora up` (coordinator + daemon), `dora start`, `dora stop`, `dora down`.
    Start,
    /// `dora run`: the CLI process is the daemon; no coordinator.
    Run,
}

#[derive(Debug)]
struct Args {
    seconds: f64,
    rate: Rate,
    frames: usize,
    mode: Mode,
    dataflow: PathBuf,
    dora: PathBuf,
    kill_segment_after: Option<f64>,
    /// Another `restart_policy` for every node than the dataflow file's.
    restart_policy: Option<String>,
    keep: bool,
}

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        seconds: 10.0,
        rate: Rate::Hz(30.0),
        frames: momac_peer_frames::DEFAULT_FRAME_COUNT,
        mode: Mode::Start,
        dataflow: crate_dir().join("dataflow.yml"),
        dora: crate_dir().join(".venv/bin/dora"),
        kill_segment_after: None,
        restart_policy: None,
        keep: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().with_context(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--seconds" => a.seconds = value()?.parse().context("--seconds")?,
            "--rate" => a.rate = value()?.parse().map_err(anyhow::Error::msg)?,
            "--frames" => a.frames = value()?.parse().context("--frames")?,
            "--mode" => {
                a.mode = match value()?.as_str() {
                    "start" => Mode::Start,
                    "run" => Mode::Run,
                    m => bail!("--mode {m}: start or run"),
                }
            }
            "--dataflow" => a.dataflow = value()?.into(),
            "--dora" => a.dora = value()?.into(),
            "--kill-segment-after" => {
                a.kill_segment_after = Some(value()?.parse().context("--kill-segment-after")?)
            }
            "--restart-policy" => {
                let p = value()?;
                ensure!(
                    ["never", "on-failure", "always"].contains(&p.as_str()),
                    "--restart-policy {p}: never, on-failure or always"
                );
                a.restart_policy = Some(p);
            }
            "--keep" => a.keep = true,
            "-h" | "--help" => {
                println!(
                    "momac-dora-bench [--seconds S] [--rate HZ|max] [--frames N] [--mode start|run] \
                     [--dataflow FILE] [--dora PATH] [--kill-segment-after T] \
                     [--restart-policy never|on-failure|always] [--keep]"
                );
                std::process::exit(0);
            }
            f => bail!("unknown flag {f} (--help)"),
        }
    }
    ensure!(
        a.seconds > 0.0 && a.seconds <= 3600.0,
        "--seconds must be in (0, 3600]"
    );
    ensure!(a.frames > 0, "--frames must be at least 1");
    ensure!(
        a.dora.exists(),
        "{}: no dora CLI (run.sh installs it: pip install dora-rs-cli==1.1.0 in .venv)",
        a.dora.display()
    );
    for n in NODES {
        let bin = crate_dir().join("target/release").join(n);
        ensure!(
            bin.exists(),
            "{}: not built (cargo build --release in {})",
            bin.display(),
            crate_dir().display()
        );
    }
    Ok(a)
}

/// One run's dora: its environment and folders.
struct Dora {
    cli: PathBuf,
    env: Vec<(String, String)>,
    marker: String,
    out: PathBuf,
}

impl Dora {
    fn command(&self) -> Command {
        let mut c = Command::new(&self.cli);
        c.envs(self.env.iter().map(|(k, v)| (k, v)));
        c
    }

    /// Runs a CLI command to its end; its output, or an error with it.
    fn run(&self, args: &[&str]) -> Result<String> {
        let out = self
            .command()
            .args(args)
            .stdin(Stdio::null())
            .output()
            .with_context(|| format!("dora {}", args.join(" ")))?;
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        ensure!(
            out.status.success(),
            "dora {}: {}\n{text}",
            args.join(" "),
            out.status
        );
        Ok(text)
    }

    fn sink(&self) -> Option<SinkReport> {
        read_json(&self.out.join("sink.json"))
    }
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Option<T> {
    serde_json::from_slice(&std::fs::read(path).ok()?).ok()
}

fn free_port() -> Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(l.local_addr()?.port())
}

/// The processes of this run (their environment carries the run's marker): node name, daemon
/// or coordinator → pid.
fn run_processes(marker: &str, nodes_dir: &Path) -> BTreeMap<String, i32> {
    let mut found = BTreeMap::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return found;
    };
    let needle = format!("MOMAC_DORA_RUN={marker}");
    for e in dir.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<i32>().ok()) else {
            continue;
        };
        let Ok(environ) = std::fs::read(e.path().join("environ")) else {
            continue;
        };
        if !environ.split(|&b| b == 0).any(|v| v == needle.as_bytes()) {
            continue;
        }
        let cmdline = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
        let argv: Vec<String> = cmdline
            .split(|&b| b == 0)
            .map(|s| String::from_utf8_lossy(s).into_owned())
            .collect();
        let exe = std::fs::read_link(e.path().join("exe")).unwrap_or_default();
        let name = if exe.parent() == Some(nodes_dir) {
            exe.file_name().map(|n| n.to_string_lossy().into_owned())
        } else if argv.iter().any(|a| a == "coordinator") {
            Some("coordinator".into())
        } else if argv.iter().any(|a| a == "daemon") || argv.iter().any(|a| a == "run") {
            Some("daemon".into())
        } else {
            None
        };
        if let Some(n) = name {
            found.insert(n, pid);
        }
    }
    found
}

/// utime + stime of `pid`, in clock ticks.
fn cpu_ticks(pid: i32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which may hold spaces) in parentheses.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

/// Peak resident memory of `pid`, kB (VmHWM).
fn vm_hwm_kb(pid: i32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

fn clock_ticks_per_s() -> f64 {
    // SAFETY: sysconf only reads a system constant.
    (unsafe { libc::sysconf(libc::_SC_CLK_TCK) }) as f64
}

#[derive(Debug, Default, Serialize)]
struct Fault {
    killed_after_s: f64,
    segment_pid_killed: i32,
    /// A new segment process appeared (the daemon restarted it).
    restarted: bool,
    restart_ms: Option<f64>,
    new_segment_pid: Option<i32>,
    #[serde(skip)]
    kill_ns: u64,
    /// Commands received after the kill.
    commands_after_kill: u64,
    /// Kill → the first command derived from a frame captured after the kill, ms: how long
    /// the pipeline was blind.
    blind_ms: Option<f64>,
    /// Frames captured between the last one that made a command before the kill and the first
    /// after it that produced none.
    frames_lost: u64,
    /// Nodes still running at the end (the dataflow's other nodes carried on or not).
    running_at_end: Vec<String>,
    /// `dora list` after the kill.
    dora_list: String,
}

fn main() -> Result<()> {
    let args = parse_args()?;
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)?
        .as_secs();
    let marker = format!("{stamp}-{}", std::process::id());
    let run_dir = crate_dir().join("runs").join(&marker);
    let (out, home) = (run_dir.join("out"), run_dir.join("home"));
    std::fs::create_dir_all(&out)?;
    std::fs::create_dir_all(&home)?;
    let port = free_port()?;
    let dora = Dora {
        cli: args.dora.clone(),
        env: vec![
            ("HOME".into(), home.display().to_string()),
            ("DORA_COORDINATOR_PORT".into(), port.to_string()),
            ("MOMAC_DORA_RUN".into(), marker.clone()),
            ("MOMAC_DORA_OUT".into(), out.display().to_string()),
            ("MOMAC_RATE".into(), args.rate.to_string()),
            ("MOMAC_FRAME_COUNT".into(), args.frames.to_string()),
            // No zenoh multicast scouting: the daemon tells its nodes where to connect, every
            // link stays on loopback, and no other dora on the machine is discovered.
            ("DORA_ZENOH_MULTICAST".into(), "off".into()),
        ],
        marker,
        out,
    };
    let result = dataflow_file(&args, &run_dir).and_then(|df| measure(&args, &dora, &df));
    // Tear down whatever happened.
    if args.mode == Mode::Start {
        let _ = dora.run(&["down"]);
    }
    let line = result?;
    println!("{line}");
    if !args.keep {
        let _ = std::fs::remove_dir_all(&run_dir);
    }
    Ok(())
}

/// The dataflow file to start: the one given, or its copy with another restart policy.
fn dataflow_file(args: &Args, run_dir: &Path) -> Result<PathBuf> {
    let Some(policy) = &args.restart_policy else {
        return Ok(args.dataflow.clone());
    };
    let text = std::fs::read_to_string(&args.dataflow)
        .with_context(|| format!("{}", args.dataflow.display()))?;
    let base = args.dataflow.parent().context("dataflow folder")?;
    let mut out = String::new();
    for line in text.lines() {
        let trimmed = line.trim_start();
        let indent = &line[..line.len() - trimmed.len()];
        if let Some(path) = trimmed.strip_prefix("path: ") {
            out += &format!("{indent}path: {}\n", base.join(path).display());
        } else if trimmed.starts_with("restart_policy:") {
            out += &format!("{indent}restart_policy: {policy}\n");
        } else {
            out += line;
            out.push('\n');
        }
    }
    let copy = run_dir.join("dataflow.yml");
    std::fs::write(&copy, out)?;
    Ok(copy)
}

fn measure(args: &Args, dora: &Dora, dataflow: &Path) -> Result<String> {
    let nodes_dir = crate_dir().join("target/release");
    let mut child: Option<Child> = None;
    let name = format!("momac-{}", dora.marker);
    let t_start;
    match args.mode {
        Mode::Start => {
            let t = Instant::now();
            dora.run(&["up"])?;
            eprintln!("dora up: {:.0} ms", t.elapsed().as_secs_f64() * 1e3);
            t_start = monotonic_ns();
            let df = dataflow.display().to_string();
            dora.run(&["start", &df, "--name", &name, "--detach"])?;
        }
        Mode::Run => {
            t_start = monotonic_ns();
            let log = std::fs::File::create(dora.out.join("dora-run.log"))?;
            child = Some(
                dora.command()
                    .args(["run", &dataflow.display().to_string()])
                    .stdin(Stdio::null())
                    .stdout(log.try_clone()?)
                    .stderr(log)
                    .spawn()
                    .context("dora run")?,
            );
        }
    }
    let r = window(args, dora, &nodes_dir, t_start);
    match (args.mode, child) {
        (Mode::Start, _) => {
            let _ = dora.run(&["stop", &name, "--grace-duration", "5s"]);
        }
        (Mode::Run, Some(mut c)) => {
            // Ctrl-C to our own `dora run`: it stops the dataflow as a user's would.
            // SAFETY: kill(2) on the pid of the child this runner spawned.
            unsafe { libc::kill(c.id() as i32, libc::SIGINT) };
            let _ = c.wait();
        }
        (Mode::Run, None) => {}
    }
    // The nodes write their final reports as they stop.
    std::thread::sleep(Duration::from_millis(300));
    let (window, mut fault) = r?;
    if let (Some(f), Some(t)) = (
        fault.as_mut(),
        read_json::<SinkTimeline>(&dora.out.join("sink-timeline.json")),
    ) {
        read_fault(f, &t);
    }
    let source: SourceReport = read_json(&dora.out.join("source.json")).unwrap_or_default();
    // Where frames went missing: gaps in the frame numbers each node's input saw.
    let skipped: BTreeMap<&str, u64> = [
        ("segment", "segment"),
        ("triangulate", "triangulate"),
        ("control", "control"),
        ("sink", "sink-input"),
    ]
    .into_iter()
    .map(|(node, file)| {
        let r: StageReport = read_json(&dora.out.join(format!("{file}.json"))).unwrap_or_default();
        (node, r.skipped)
    })
    .collect();
    let segment: StageReport = read_json(&dora.out.join("segment.json")).unwrap_or_default();
    let sink = dora.sink().unwrap_or_default();
    let startup_ms = sink.first_command_ns.saturating_sub(t_start) as f64 / 1e6;
    let line = json!({
        "runtime": "dora",
        "version": "1.1.0",
        "mode": match args.mode { Mode::Start => "up+start", Mode::Run => "run" },
        "rate": args.rate.to_string(),
        "seconds": args.seconds,
        "frames_emitted": source.frames_emitted,
        "frames_with_command": sink.frames_with_command,
        // Frames up to the newest that produced a command, less those that did: the ones
        // still in flight when the run stopped are not losses.
        "dropped": sink.last_frame_seq.saturating_sub(sink.frames_with_command),
        "in_flight_at_stop": source.frames_emitted.saturating_sub(sink.last_frame_seq),
        "frames_missing_at_input": skipped,
        "segment_errors": segment.errors,
        "commands": sink.commands,
        "e2e_us": sink.e2e_us,
        "hops_p50_p99_us": {
            "capture_to_segment": [sink.hops_us[0].p50, sink.hops_us[0].p99],
            "segment_to_triangulate": [sink.hops_us[1].p50, sink.hops_us[1].p99],
            "triangulate_to_control": [sink.hops_us[2].p50, sink.hops_us[2].p99],
        },
        "cpu_percent": window.cpu_percent,
        "peak_rss_kb": window.peak_rss_kb,
        "startup_ms": startup_ms,
        "render_ms": source.render_ms,
        "source_stalls": source.stalls,
        "source_missed_slots": source.missed_slots,
        "source_first_send_ms": source.first_send_ms,
        "restart_policy": args.restart_policy.as_deref().unwrap_or("as in the dataflow file"),
        "fault": fault,
    });
    Ok(line.to_string())
}

struct Window {
    cpu_percent: BTreeMap<String, f64>,
    peak_rss_kb: BTreeMap<String, u64>,
}

/// Waits for the first command, then measures for `args.seconds` (killing segment on the way
/// if asked).
fn window(
    args: &Args,
    dora: &Dora,
    nodes_dir: &Path,
    t_start: u64,
) -> Result<(Window, Option<Fault>)> {
    let deadline = Instant::now() + STARTUP_LIMIT;
    while dora.sink().is_none_or(|s| s.first_command_ns == 0) {
        ensure!(
            Instant::now() < deadline,
            "no command {STARTUP_LIMIT:?} after the start (logs: {})",
            dora.out.display()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    eprintln!(
        "first command {:.0} ms after the start",
        dora.sink()
            .map_or(0, |s| s.first_command_ns.saturating_sub(t_start)) as f64
            / 1e6
    );
    let pids = run_processes(&dora.marker, nodes_dir);
    let t0 = Instant::now();
    let start_ticks: BTreeMap<String, u64> = pids
        .iter()
        .filter_map(|(n, &p)| Some((n.clone(), cpu_ticks(p)?)))
        .collect();
    // Ticks a killed process used in the window, and its peak memory.
    let mut dead_ticks: BTreeMap<String, u64> = BTreeMap::new();
    let mut fault = None;
    let end = t0 + Duration::from_secs_f64(args.seconds);
    if let Some(after) = args.kill_segment_after {
        std::thread::sleep(Duration::from_secs_f64(after.min(args.seconds)));
        let pid = *pids.get("segment").context("no segment process found")?;
        let used = cpu_ticks(pid).unwrap_or(0) - start_ticks.get("segment").copied().unwrap_or(0);
        dead_ticks.insert("segment".into(), used);
        let kill_ns = monotonic_ns();
        // SAFETY: kill(2) on the segment node this run's daemon spawned (found by the run's
        // marker in its environment).
        unsafe { libc::kill(pid, libc::SIGKILL) };
        let mut f = Fault {
            killed_after_s: after,
            segment_pid_killed: pid,
            kill_ns,
            ..Fault::default()
        };
        while Instant::now() < end {
            let now_pids = run_processes(&dora.marker, nodes_dir);
            if let Some(&p) = now_pids.get("segment").filter(|&&p| p != pid) {
                f.restarted = true;
                f.new_segment_pid = Some(p);
                f.restart_ms = Some((monotonic_ns() - kill_ns) as f64 / 1e6);
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        if args.mode == Mode::Start {
            std::thread::sleep(Duration::from_millis(200));
            f.dora_list = dora.run(&["list"]).unwrap_or_else(|e| e.to_string());
        }
        fault = Some(f);
    }
    let now = Instant::now();
    if end > now {
        std::thread::sleep(end - now);
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let end_pids = run_processes(&dora.marker, nodes_dir);
    let hz = clock_ticks_per_s();
    let mut cpu_percent = BTreeMap::new();
    let mut peak_rss_kb = BTreeMap::new();
    for (n, &p) in &end_pids {
        let Some(t) = cpu_ticks(p) else { continue };
        // A process that started in the window (a restart) counts from its start.
        let from = if pids.get(n) == Some(&p) {
            start_ticks.get(n).copied().unwrap_or(0)
        } else {
            0
        };
        let ticks = t - from + dead_ticks.get(n).copied().unwrap_or(0);
        cpu_percent.insert(n.clone(), round2(100.0 * ticks as f64 / hz / wall_s));
        if let Some(kb) = vm_hwm_kb(p) {
            peak_rss_kb.insert(n.clone(), kb);
        }
    }
    if let Some(f) = fault.as_mut() {
        f.running_at_end = end_pids.keys().cloned().collect();
    }
    Ok((
        Window {
            cpu_percent,
            peak_rss_kb,
        },
        fault,
    ))
}

/// What the kill did to the commands: how long no new frame made one, how many were lost.
fn read_fault(f: &mut Fault, t: &SinkTimeline) {
    let after = t.received_ns.iter().filter(|&&r| r > f.kill_ns).count();
    f.commands_after_kill = after as u64;
    let last_before = t
        .received_ns
        .iter()
        .zip(&t.frame_seq)
        .filter(|(r, _)| **r <= f.kill_ns)
        .map(|(_, &s)| s)
        .max()
        .unwrap_or(0);
    let first_new = t
        .received_ns
        .iter()
        .zip(t.capture_ns.iter().zip(&t.frame_seq))
        .find(|(r, (c, _))| **r > f.kill_ns && **c > f.kill_ns);
    if let Some((&r, (_, &seq))) = first_new {
        f.blind_ms = Some((r - f.kill_ns) as f64 / 1e6);
        let made: std::collections::BTreeSet<u64> = t.frame_seq.iter().copied().collect();
        f.frames_lost = (last_before + 1..seq).filter(|s| !made.contains(s)).count() as u64;
    }
}

fn round2(x: f64) -> f64 {
    (x * 100.0).round() / 100.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_kill_reads_as_blind_time_and_lost_frames() {
        // Frames 1–3 answered, segment killed at 100, frames 4–5 lost, frame 6 answered at 160.
        let t = SinkTimeline {
            received_ns: vec![10, 40, 70, 160, 190],
            capture_ns: vec![5, 35, 65, 150, 180],
            frame_seq: vec![1, 2, 3, 6, 7],
        };
        let mut f = Fault {
            kill_ns: 100,
            ..Fault::default()
        };
        read_fault(&mut f, &t);
        assert_eq!(f.commands_after_kill, 2);
        assert_eq!(f.blind_ms, Some(60e-6));
        assert_eq!(f.frames_lost, 2);
    }

    #[test]
    fn no_command_after_a_kill_leaves_the_blind_time_open() {
        let t = SinkTimeline {
            received_ns: vec![10],
            capture_ns: vec![5],
            frame_seq: vec![1],
        };
        let mut f = Fault {
            kill_ns: 100,
            ..Fault::default()
        };
        read_fault(&mut f, &t);
        assert_eq!((f.commands_after_kill, f.blind_ms), (0, None));
    }

    #[test]
    fn the_dataflow_copy_has_the_policy_and_absolute_paths() {
        let dir =
            std::env::temp_dir().join(format!("momac-dora-bench-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let args = Args {
            seconds: 1.0,
            rate: Rate::Max,
            frames: 1,
            mode: Mode::Run,
            dataflow: crate_dir().join("dataflow.yml"),
            dora: PathBuf::new(),
            kill_segment_after: None,
            restart_policy: Some("never".into()),
            keep: false,
        };
        let copy = std::fs::read_to_string(dataflow_file(&args, &dir).unwrap()).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        let policies: Vec<&str> = copy
            .lines()
            .filter(|l| l.trim_start().starts_with("restart_policy:"))
            .collect();
        assert_eq!(policies.len(), NODES.len());
        assert!(
            policies.iter().all(|l| l.ends_with("never")),
            "{policies:?}"
        );
        let release = crate_dir().join("target/release");
        for n in NODES {
            let path = format!("path: {}", release.join(n).display());
            assert!(copy.contains(&path), "{path} in\n{copy}");
        }
    }

    #[test]
    fn cpu_ticks_are_read_for_this_process() {
        assert!(cpu_ticks(std::process::id() as i32).is_some());
        assert!(vm_hwm_kb(std::process::id() as i32).unwrap() > 0);
    }
}
