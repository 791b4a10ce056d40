//! One scenario through `launch`: the launch file with the scenario and the run's own pty,
//! iceoryx2 prefix and root, and session folder; the optional `kill -9` of a pipeline process
//! every few seconds; and what the session says happened.
//!
//! Isolation, as the end-to-end tests do it: each run has its own prefix (`--iox-prefix`), its
//! own iceoryx2 root under `/dev/shm` (`--iox-root`), its own pty path (sim's and bridge's
//! `--port`), its own session folder (`--session-dir`), so runs side by side (`--jobs`) and
//! any other launch on the machine never meet. The processes `--kill-every` kills are found as
//! the children of this run's launch (`/proc/<launch>/task/*/children`), never by name
//! machine-wide.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde::Serialize;
use toml_edit::{Array, DocumentMut, Item, Value};

use super::generate::SplitMix64;

/// The processes `--kill-every` picks from.
pub const VICTIMS: [&str; 5] = ["segment", "triangulate", "control", "capture", "bridge"];

/// Launch's own start-up and shutdown on top of the scenario's time limit: the `--duration`
/// given to launch is the limit plus this (sim's limit counts from sim's start, and a run whose
/// robot gave up would otherwise run on).
const LAUNCH_MARGIN_S: f64 = 30.0;
/// After launch's own duration: how long before the campaign kills a launch that did not end.
const HARD_MARGIN_S: f64 = 30.0;
/// How often a running run looks for a termination signal to pass on to its launch.
const SIGNAL_POLL: Duration = Duration::from_secs(1);

/// What every run of the campaign shares.
#[derive(Debug, Clone)]
pub struct Runner {
    /// The `launch` binary.
    pub launch_bin: PathBuf,
    /// The launch file's text (a template: each run gets its own copy).
    pub launch_text: String,
    /// Where the runs' folders go (`OUT/runs/NNN/`).
    pub runs_dir: PathBuf,
    /// Keep the recorder.
    pub record: bool,
    /// `kill -9` a pipeline process this often.
    pub kill_every: Option<Duration>,
    /// Prefix of the runs' iceoryx2 prefixes and roots (unique per campaign).
    pub tag: String,
}

/// One `kill -9` made.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Kill {
    /// Seconds after launch started.
    pub at_s: f64,
    /// The process picked.
    pub process: String,
    /// The pid killed (`None`: it was not running then, e.g. restarting).
    pub pid: Option<u32>,
}

/// How a scenario ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The target was gripped: the run's outcome is success.
    Gripped,
    /// The run ended without a grip.
    Failed,
    /// The run could not be made (launch refused it, or died).
    Error,
}

/// What one run gave.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    /// Scenario index.
    pub index: usize,
    /// How it ended.
    pub outcome: Outcome,
    /// Why, as a short code (`gripped`, `time_limit`, `process_gave_up`, …).
    pub reason: String,
    /// The reason as report.json has it (when launch writes one), or details.
    pub reason_detail: Option<serde_json::Value>,
    /// Sim time of the grasp that held, s.
    pub time_to_grip_s: Option<f64>,
    /// Wall time of the whole launch, s.
    pub wall_s: f64,
    /// launch's exit code.
    pub exit_code: Option<i32>,
    /// The session folder (removed after a grip unless `--keep-all`).
    pub session: Option<PathBuf>,
    /// The run's folder (launch file, launch's output, sessions).
    #[serde(skip)]
    pub run_dir: PathBuf,
    /// The `kill -9`s made.
    pub kills: Vec<Kill>,
}

impl Runner {
    /// Runs scenario `index` (its file `scenario`, time limit `time_limit_s`); `kill_seed`
    /// seeds the choice of victims.
    pub fn run(
        &self,
        index: usize,
        scenario: &Path,
        time_limit_s: f64,
        kill_seed: u64,
    ) -> Result<RunResult> {
        let run_dir = self.runs_dir.join(format!("{index:03}"));
        std::fs::create_dir_all(&run_dir)
            .with_context(|| format!("creating {}", run_dir.display()))?;
        let scenario = std::path::absolute(scenario)?;
        let port = std::path::absolute(run_dir.join("robot.tty"))?;
        let launch_file = run_dir.join("launch.toml");
        let text = launch_file_for(&self.launch_text, index, &scenario, &port)?;
        std::fs::write(&launch_file, text)
            .with_context(|| format!("writing {}", launch_file.display()))?;
        let prefix = format!("{}_{index}_", self.tag);
        let iox_root = Path::new("/dev/shm").join(format!("momac-iox-{}-{index}", self.tag));
        let _ = std::fs::remove_dir_all(&iox_root);
        std::fs::create_dir_all(&iox_root)
            .with_context(|| format!("creating {}", iox_root.display()))?;
        let sessions = run_dir.join("sessions");
        let duration_s = time_limit_s + LAUNCH_MARGIN_S;

        let mut cmd = Command::new(&self.launch_bin);
        // Not "started by cargo": launch would build the workspace first.
        for (k, _) in std::env::vars_os() {
            if k.to_string_lossy().starts_with("CARGO") {
                cmd.env_remove(k);
            }
        }
        // No live view: runs go on side by side, and nobody watches a campaign's runs.
        cmd.arg(&launch_file)
            .args([
                "--no-status",
                "--no-build",
                "--no-live",
                "--iox-prefix",
                &prefix,
            ])
            .arg("--iox-root")
            .arg(&iox_root)
            .arg("--session-dir")
            .arg(&sessions)
            .args(["--duration", &format!("{duration_s}")]);
        if !self.record {
            cmd.arg("--no-record");
        }
        let out = std::fs::File::create(run_dir.join("launch.stdout"))?;
        let err = std::fs::File::create(run_dir.join("launch.stderr"))?;
        let started = Instant::now();
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .with_context(|| format!("starting {}", self.launch_bin.display()))?;
        let pid = child.id();

        // The side thread kills pipeline processes on schedule and launch itself if it
        // overstays; it stops as soon as launch has exited, before launch is reaped (so the
        // pid it signals is never another process's).
        let (stop_tx, stop_rx) = mpsc::channel::<()>();
        let kill_every = self.kill_every;
        let hard_limit = Duration::from_secs_f64(duration_s + HARD_MARGIN_S);
        let side = std::thread::spawn(move || {
            side_thread(pid, started, kill_every, kill_seed, hard_limit, &stop_rx)
        });
        wait_exited_unreaped(pid);
        let _ = stop_tx.send(());
        let kills = side.join().unwrap_or_default();
        let status = child.wait().context("waiting for launch")?;
        let wall_s = started.elapsed().as_secs_f64();
        momac_harness::remove_prefix_files(&prefix);
        let _ = std::fs::remove_dir_all(&iox_root);

        let session = only_subdir(&sessions);
        let mut result = RunResult {
            index,
            outcome: Outcome::Error,
            reason: String::new(),
            reason_detail: None,
            time_to_grip_s: None,
            wall_s,
            exit_code: status.code(),
            session: session.clone(),
            run_dir: run_dir.clone(),
            kills,
        };
        read_session(&mut result, session.as_deref(), &run_dir);
        Ok(result)
    }
}

/// The run's launch file: `template` with the run named after the scenario, sim given the
/// scenario, capture too when it renders the simulated cameras (the scenario's camera
/// profile), and sim and bridge the run's own pty.
pub fn launch_file_for(
    template: &str,
    index: usize,
    scenario: &Path,
    port: &Path,
) -> Result<String> {
    let mut doc: DocumentMut = template.parse().context("the launch file is not TOML")?;
    if let Some(run) = doc.get_mut("run").and_then(Item::as_table_like_mut) {
        run.insert("name", toml_edit::value(format!("campaign-{index:03}")));
    }
    let Some(processes) = doc
        .get_mut("process")
        .and_then(Item::as_array_of_tables_mut)
    else {
        bail!("the launch file has no [[process]]");
    };
    let mut has_sim = false;
    for p in processes.iter_mut() {
        let binary = p
            .get("binary")
            .and_then(Item::as_str)
            .map(|b| {
                Path::new(b)
                    .file_name()
                    .map(|f| f.to_string_lossy().into_owned())
            })
            .unwrap_or_default()
            .unwrap_or_default();
        let is_sim = binary == "sim";
        if !is_sim && binary != "bridge" && binary != "capture" {
            continue;
        }
        has_sim |= is_sim;
        if !p.contains_key("args") {
            p.insert("args", toml_edit::value(Array::new()));
        }
        let Some(args) = p.get_mut("args").and_then(Item::as_array_mut) else {
            bail!("a [[process]]'s `args` is not an array");
        };
        if binary == "capture" {
            if renders_sim(args) {
                set_flag(args, "--scenario", &scenario.to_string_lossy());
            }
            continue;
        }
        set_flag(args, "--port", &port.to_string_lossy());
        if is_sim {
            set_flag(args, "--scenario", &scenario.to_string_lossy());
        }
    }
    if !has_sim {
        bail!("the launch file runs no `sim`: a campaign needs the simulated robot");
    }
    Ok(doc.to_string())
}

/// Whether capture's arguments select the simulated renderer (`--source sim`, its default).
fn renders_sim(args: &Array) -> bool {
    let strs: Vec<&str> = args.iter().filter_map(|v| v.as_str()).collect();
    match strs.iter().position(|s| *s == "--source") {
        Some(i) => strs.get(i + 1) == Some(&"sim"),
        None => !strs.iter().any(|s| s.starts_with("--source=")) || strs.contains(&"--source=sim"),
    }
}

/// Sets `flag value` in an argument list: replaces the value after an existing `flag` (or
/// `flag=…`), else appends both.
fn set_flag(args: &mut Array, flag: &str, value: &str) {
    let strs: Vec<Option<String>> = args
        .iter()
        .map(|v| v.as_str().map(str::to_string))
        .collect();
    if let Some(i) = strs.iter().position(|s| s.as_deref() == Some(flag))
        && i + 1 < strs.len()
    {
        args.replace(i + 1, value);
        return;
    }
    let eq = format!("{flag}=");
    if let Some(i) = strs
        .iter()
        .position(|s| s.as_deref().is_some_and(|s| s.starts_with(&eq)))
    {
        args.replace(i, format!("{eq}{value}"));
        return;
    }
    args.push(Value::from(flag));
    args.push(Value::from(value));
}

/// Blocks until process `pid` (a child) has exited, without reaping it.
fn wait_exited_unreaped(pid: u32) {
    loop {
        // SAFETY: waitid on our own child with a zeroed siginfo it fills in; WNOWAIT leaves
        // the child waitable, so `Child::wait` reaps it afterwards.
        let rc = unsafe {
            let mut info: libc::siginfo_t = std::mem::zeroed();
            libc::waitid(
                libc::P_PID,
                pid as libc::id_t,
                &mut info,
                libc::WEXITED | libc::WNOWAIT,
            )
        };
        if rc == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::EINTR) {
            return;
        }
    }
}

/// Kills a pipeline process every `kill_every` (picked with a generator of `seed`), and
/// launch if it runs past `hard_limit`; returns when `stop` says launch has exited.
fn side_thread(
    launch_pid: u32,
    started: Instant,
    kill_every: Option<Duration>,
    seed: u64,
    hard_limit: Duration,
    stop: &mpsc::Receiver<()>,
) -> Vec<Kill> {
    let mut rng = SplitMix64::new(seed);
    let mut kills = Vec::new();
    let mut next_kill = kill_every.map(|k| started + k);
    let hard = started + hard_limit;
    let mut killed_launch = false;
    let mut forwarded = false;
    loop {
        let now = Instant::now();
        // Wakes at least every second to pass on a Ctrl-C or SIGTERM the campaign got.
        let mut wake = now + SIGNAL_POLL;
        if let Some(k) = next_kill {
            wake = wake.min(k);
        }
        if !killed_launch {
            wake = wake.min(hard);
        }
        match stop.recv_timeout(wake.saturating_duration_since(now)) {
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            _ => return kills,
        }
        let now = Instant::now();
        if !forwarded && momac_harness::termination_signal().is_some() {
            // SAFETY: kill(2) on our own child, not yet reaped (see `Runner::run`). Launch
            // ends the run cleanly; the campaign starts no more.
            unsafe { libc::kill(launch_pid as i32, libc::SIGTERM) };
            forwarded = true;
        }
        if now >= hard && !killed_launch {
            // SAFETY: kill(2) on our own child, not yet reaped (see `Runner::run`).
            unsafe { libc::kill(launch_pid as i32, libc::SIGKILL) };
            killed_launch = true;
            next_kill = None;
            continue;
        }
        if let (Some(k), Some(every)) = (next_kill, kill_every)
            && now >= k
        {
            let victim = VICTIMS[(rng.next_u64() % VICTIMS.len() as u64) as usize];
            let pid = children(launch_pid)
                .into_iter()
                .find(|c| comm(*c).as_deref() == Some(victim));
            if let Some(pid) = pid {
                // SAFETY: kill(2) on a child of this run's launch, just listed.
                unsafe { libc::kill(pid as i32, libc::SIGKILL) };
            }
            kills.push(Kill {
                at_s: (now - started).as_secs_f64(),
                process: victim.to_string(),
                pid,
            });
            next_kill = Some(k + every);
        }
    }
}

/// The children of `pid` (every thread's), from `/proc`.
fn children(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return out;
    };
    for t in tasks.flatten() {
        if let Ok(text) = std::fs::read_to_string(t.path().join("children")) {
            out.extend(
                text.split_whitespace()
                    .filter_map(|p| p.parse::<u32>().ok()),
            );
        }
    }
    out
}

/// A process's command name (`/proc/<pid>/comm`: the binary's name, 15 bytes at most).
fn comm(pid: u32) -> Option<String> {
    std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .ok()
        .map(|s| s.trim().to_string())
}

/// The one folder in `dir` (launch's session folder), if exactly one.
fn only_subdir(dir: &Path) -> Option<PathBuf> {
    let dirs: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    (dirs.len() == 1).then(|| dirs[0].clone())
}

/// Fills in outcome, reason and time to grip from the session folder.
fn read_session(r: &mut RunResult, session: Option<&Path>, run_dir: &Path) {
    let last_line = |file: &str| {
        std::fs::read_to_string(run_dir.join(file))
            .ok()
            .and_then(|t| {
                t.lines()
                    .rev()
                    .find(|l| !l.trim().is_empty())
                    .map(str::to_string)
            })
            .unwrap_or_default()
    };
    let Some(session) = session else {
        r.outcome = Outcome::Error;
        r.reason = if r.exit_code == Some(2) {
            "launch_refused".into()
        } else {
            "no_session".into()
        };
        r.reason_detail = Some(serde_json::Value::String(last_line("launch.stderr")));
        return;
    };
    let report: Option<serde_json::Value> = std::fs::read_to_string(session.join("report.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let sim_log = std::fs::read_to_string(session.join("logs").join("sim.log")).unwrap_or_default();
    r.time_to_grip_s = report
        .as_ref()
        .and_then(|v| v["run"]["time_to_grip_s"].as_f64())
        .or_else(|| grasp_time_s(&sim_log));
    let Some(report) = report else {
        r.outcome = Outcome::Error;
        r.reason = "no_report".into();
        r.reason_detail = Some(serde_json::Value::String(last_line("launch.stderr")));
        return;
    };
    let run = &report["run"];
    let success = run["outcome"].as_str() == Some("success");
    r.outcome = if success {
        Outcome::Gripped
    } else {
        Outcome::Failed
    };
    if !success {
        r.time_to_grip_s = None;
    }
    // launch's reason (its code, and the sentence it printed last) when it gives one; else
    // what the logs and the processes say.
    if let Some(code) = run["reason"].as_str().filter(|c| !c.is_empty()) {
        r.reason = code.to_string();
        r.reason_detail = run["reason_text"].as_str().map(serde_json::Value::from);
        return;
    }
    if success {
        r.reason = "gripped".into();
        return;
    }
    let gave_up: Vec<&str> = report["processes"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|p| p["gave_up"].as_bool() == Some(true))
        .filter_map(|p| p["name"].as_str())
        .collect();
    let end = run["end_reason"].as_str().unwrap_or_default().to_string();
    (r.reason, r.reason_detail) = if sim_log.contains("passed without a grip") {
        let line = sim_log
            .lines()
            .rev()
            .find(|l| l.contains("passed without a grip"))
            .unwrap_or_default();
        ("time_limit".into(), Some(line.trim().into()))
    } else if !gave_up.is_empty() {
        (
            "process_gave_up".into(),
            Some(serde_json::json!({ "process": gave_up })),
        )
    } else if run["outcome"].is_null() {
        ("no_outcome".into(), Some(end.into()))
    } else {
        ("failure".into(), Some(end.into()))
    };
}

/// The sim time of the grasp that held: the last "target grasped at T s" sim logged.
pub fn grasp_time_s(sim_log: &str) -> Option<f64> {
    const MARK: &str = "sim: target grasped at ";
    let line = sim_log.lines().rev().find(|l| l.contains(MARK))?;
    let rest = &line[line.find(MARK)? + MARK.len()..];
    rest.split_whitespace().next()?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEMPLATE: &str = r#"
[run]
name = "sim"
iox_prefix = "momac_"

[[process]]
name = "recorder"
binary = "recorder"

[[process]]
name = "sim"
binary = "sim"
args = ["--scenario", "config/scenarios/static-1500-ahead.toml"]

[[process]]
name = "bridge"
binary = "bridge"
cpu = 0

[[process]]
name = "capture"
binary = "capture"
args = ["--source", "sim"]
"#;

    #[test]
    fn the_run_gets_its_scenario_and_its_own_pty() {
        let text = launch_file_for(
            TEMPLATE,
            7,
            Path::new("/tmp/c/007.toml"),
            Path::new("/tmp/c/robot.tty"),
        )
        .unwrap();
        let doc: toml::Table = text.parse().unwrap();
        assert_eq!(doc["run"]["name"].as_str(), Some("campaign-007"));
        let p = doc["process"].as_array().unwrap();
        let args = |i: usize| -> Vec<&str> {
            p[i].get("args")
                .and_then(|a| a.as_array())
                .map(|a| a.iter().map(|v| v.as_str().unwrap()).collect())
                .unwrap_or_default()
        };
        assert_eq!(args(0), Vec::<&str>::new());
        assert_eq!(
            args(1),
            [
                "--scenario",
                "/tmp/c/007.toml",
                "--port",
                "/tmp/c/robot.tty"
            ]
        );
        assert_eq!(args(2), ["--port", "/tmp/c/robot.tty"]);
        // capture renders the scenario's camera profile, and has no port.
        assert_eq!(
            args(3),
            ["--source", "sim", "--scenario", "/tmp/c/007.toml"]
        );
    }

    #[test]
    fn a_launch_file_without_sim_is_refused() {
        let e = launch_file_for(
            "[[process]]\nname = \"bridge\"\nbinary = \"bridge\"\n",
            0,
            Path::new("a"),
            Path::new("b"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("no `sim`"), "{e}");
    }

    #[test]
    fn the_grasp_time_is_the_last_grasp() {
        let log = "x sim: target grasped at 3.10 s (2.0 mm from the gripping point)\n\
                   x sim: target released\n\
                   x sim: target grasped at 12.25 s (4.1 mm from the gripping point)\n\
                   x sim: the target is gripped (held 1.0 s); run done at 13.25 s\n";
        assert_eq!(grasp_time_s(log), Some(12.25));
        assert_eq!(grasp_time_s("nothing"), None);
    }

    #[test]
    fn children_of_this_process_are_found() {
        let mut child = Command::new("sleep").arg("5").spawn().unwrap();
        let found = children(std::process::id());
        let _ = child.kill();
        let _ = child.wait();
        assert!(found.contains(&child.id()), "{found:?}");
    }
}
