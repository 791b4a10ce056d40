//! `launch` end to end: the real supervisor running the real `sim` and `bridge` on a pty, each
//! test in its own iceoryx2 prefix, root, pty and session folder.
//!
//! Timing figures are measured from stamps, not from the test's polling: a heartbeat carries the
//! monotonic time it was sent (CLOCK_MONOTONIC is system-wide), so "first heartbeat of the new
//! process after the death" is `heartbeat.stamp_ns − kill time`.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::machine::alone;
use common::{
    Launch, Run, Watcher, alive, binary, config_with, kill, session, workspace, zombies_of,
};
use momac_harness::monotonic_ns;

/// A launch file for `run`: sim + bridge on the run's pty, plus `extra` process tables.
fn launch_file(run: &Run, run_keys: &str, defaults: &str, extra: &str) -> PathBuf {
    let port = run.port();
    let text = format!(
        r#"[run]
name = "test"
session_dir = "{sessions}"
iox_prefix = "{prefix}"
heartbeat_period_ms = 100
status_period_ms = 200
status_lines_period_ms = 500
stop_grace_ms = 3000
{run_keys}

[defaults]
config = "config"
{defaults}

[[process]]
name = "sim"
binary = "sim"
args = ["--port", "{port}"]

[[process]]
name = "bridge"
binary = "bridge"
args = ["--port", "{port}"]
{extra}
"#,
        sessions = run.dir.join("sessions").display(),
        prefix = run.prefix,
        port = port.display(),
    );
    let path = run.dir.join("test-launch.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// A launch file of `processes` alone (no sim, no bridge) in the run's prefix and folder.
fn bare_launch_file(run: &Run, name: &str, run_keys: &str, processes: &str) -> PathBuf {
    let text = format!(
        "[run]\nsession_dir = \"{}\"\niox_prefix = \"{}\"\n{run_keys}\n{processes}",
        run.dir.join("sessions").display(),
        run.prefix,
    );
    let path = run.dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

/// kill -9 of one process: only it restarts, its new incarnation's first heartbeat within
/// 200 ms of the death, the other's pid unchanged, no zombie. Then Ctrl-C: every child gone,
/// nothing of the run left in /dev/shm, exit 0.
#[test]
fn kill_9_restarts_only_the_dead_process_and_ctrl_c_cleans_up() {
    let run = Run::new("launch-kill");
    let file = launch_file(&run, "", "", "");
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    let watch = Watcher::new(&run, &launch);
    let mut worst_ms: f64 = 0.0;
    for (victim, other) in [("sim", "bridge"), ("bridge", "sim")] {
        let old = watch.ready_pid(victim);
        let other_pid = watch.ready_pid(other);
        let t_kill = monotonic_ns();
        kill(old, libc::SIGKILL);
        let first = watch.wait(victim, Duration::from_secs(10), |hb| hb.pid != old);
        let ms = (first.stamp_ns - t_kill) as f64 / 1e6;
        eprintln!(
            "{victim}: killed pid {old}; new pid {} first heartbeat {ms:.1} ms after the death",
            first.pid
        );
        worst_ms = worst_ms.max(ms);
        assert!(
            ms <= 200.0,
            "{victim}: first heartbeat {ms:.1} ms after the death (limit 200 ms)"
        );
        // The peer kept running as the same process.
        let hb = watch.wait(other, Duration::from_secs(5), |_| true);
        assert_eq!(hb.pid, other_pid, "{other} was restarted too");
        assert!(alive(other_pid));
        assert!(
            zombies_of(launch.pid()).is_empty(),
            "zombies: {:?}",
            zombies_of(launch.pid())
        );
        assert!(!alive(old), "the killed {victim} is still there");
        // And the new one becomes ready.
        watch.wait(victim, Duration::from_secs(10), |hb| {
            hb.pid == first.pid && hb.ready != 0
        });
    }
    eprintln!("worst restart: {worst_ms:.1} ms");
    launch.wait_for_log("sim: restart 1", Duration::from_secs(1));
    let sim_now = watch.ready_pid("sim");
    let bridge_now = watch.ready_pid("bridge");
    watch.close();

    launch.stop(libc::SIGINT);
    assert!(
        !alive(sim_now) && !alive(bridge_now),
        "children outlived launch"
    );
    let left = momac_harness::prefix_files(&run.prefix);
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    let log = launch.log();
    // Reverse start order: bridge (started second) stops first.
    let b = log
        .find("bridge (pid")
        .and_then(|_| log.rfind("bridge (pid"))
        .unwrap();
    let s = log.rfind("sim (pid").unwrap();
    assert!(b < s, "bridge must stop before sim:\n{log}");
    let session = session(&run);
    for f in [
        "report.txt",
        "report.json",
        "launch.log",
        "launch.toml",
        "logs/sim.log",
        "logs/bridge.log",
    ] {
        assert!(
            session.join(f).exists(),
            "{f} missing in {}",
            session.display()
        );
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(session.join("report.json")).unwrap())
            .unwrap();
    let text = report.to_string();
    assert!(text.contains("SIGINT"), "{text}");
}

/// A process that stops heartbeating (SIGSTOP: alive, silent) is killed and restarted within
/// health_timeout + 100 ms. Measured alone: the 100 ms include the new process's start (a debug
/// build), which nine other launches starting and stopping beside it on 2 cores would stretch.
#[test]
fn a_hung_process_is_killed_and_restarted_within_the_health_timeout() {
    let _alone = alone();
    let run = Run::new("launch-hang");
    let file = launch_file(
        &run,
        "",
        "health_timeout_ms = 600\nrestart_delay_ms = 10",
        "",
    );
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    let watch = Watcher::new(&run, &launch);
    let sim = watch.ready_pid("sim");
    let old = watch.ready_pid("bridge");
    // Stop it right after a heartbeat, the worst case is then the full timeout.
    watch.wait("bridge", Duration::from_secs(5), |hb| hb.pid == old);
    let t_stop = monotonic_ns();
    kill(old, libc::SIGSTOP);
    let first = watch.wait("bridge", Duration::from_secs(10), |hb| hb.pid != old);
    let ms = (first.stamp_ns - t_stop) as f64 / 1e6;
    eprintln!(
        "bridge hung at pid {old}; new pid {} first heartbeat {ms:.1} ms later (timeout 600 ms)",
        first.pid
    );
    assert!(
        ms <= 700.0,
        "restarted {ms:.1} ms after the hang (limit 600 + 100 ms)\n{}",
        launch.log()
    );
    assert!(
        ms >= 400.0,
        "restarted {ms:.1} ms after the hang: before the health timeout?"
    );
    assert!(!alive(old), "the hung bridge was not killed");
    assert_eq!(watch.wait("sim", Duration::from_secs(5), |_| true).pid, sim);
    launch.wait_for_log("no heartbeat for 600 ms", Duration::from_secs(1));
    watch.close();
    launch.stop(libc::SIGTERM);
}

/// A process that crashes at once, over and over: restarted after doubling delays, given up
/// after max_restarts within the window, loudly; the others keep running; launch goes on.
#[test]
fn a_crash_loop_backs_off_then_is_given_up_while_the_others_run() {
    let run = Run::new("launch-crash");
    let crasher = r#"
[[process]]
name = "crasher"
binary = "sh"
heartbeat = false
args = ["-c", "echo 'crasher: cannot go on' >&2; exit 1"]
restart = "always"
restart_delay_ms = 40
max_restart_delay_ms = 1000
max_restarts = 3
restart_window_s = 30
"#;
    let file = launch_file(&run, "", "", crasher);
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    let watch = Watcher::new(&run, &launch);
    let sim = watch.ready_pid("sim");
    let bridge = watch.ready_pid("bridge");
    let t0 = Instant::now();
    launch.wait_for_log("crasher: GIVING UP", Duration::from_secs(10));
    let gave_up_after = t0.elapsed();
    let log = launch.log();
    for (n, delay) in [(1, "40 ms"), (2, "80 ms"), (3, "160 ms")] {
        let line = format!("crasher: restart {n} of at most 3 within 30.0 s in {delay}");
        assert!(log.contains(&line), "no {line:?} in:\n{log}");
    }
    assert!(!log.contains("crasher: restart 4"), "{log}");
    assert!(log.contains("after 3 restarts within 30.0 s"), "{log}");
    assert!(
        log.contains("cannot go on"),
        "the crash reason is not shown:\n{log}"
    );
    assert!(gave_up_after < Duration::from_secs(10));
    // The backoff really happened: launch marks each start in the process's log with its time
    // since the run began; consecutive starts are one delay (plus a ~ms-long life) apart.
    let crasher_log = std::fs::read_to_string(session(&run).join("logs/crasher.log")).unwrap();
    let starts: Vec<f64> = crasher_log
        .lines()
        .filter_map(|l| {
            l.split(" of crasher at ")
                .nth(1)?
                .split(" s:")
                .next()?
                .parse()
                .ok()
        })
        .collect();
    assert_eq!(starts.len(), 4, "{crasher_log}");
    for (k, want_ms) in [40.0, 80.0, 160.0].into_iter().enumerate() {
        let gap_ms = (starts[k + 1] - starts[k]) * 1e3;
        eprintln!(
            "crasher: start {} → {}: {gap_ms:.1} ms (delay {want_ms} ms)",
            k + 1,
            k + 2
        );
        assert!(
            gap_ms >= want_ms - 1.0 && gap_ms <= want_ms + 150.0,
            "start {} → {}: {gap_ms:.1} ms apart, the delay is {want_ms} ms",
            k + 1,
            k + 2
        );
    }
    // The others run on, as the same processes.
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(watch.wait("sim", Duration::from_secs(5), |_| true).pid, sim);
    assert_eq!(
        watch.wait("bridge", Duration::from_secs(5), |_| true).pid,
        bridge
    );
    assert!(zombies_of(launch.pid()).is_empty());
    watch.close();
    launch.stop(libc::SIGINT);
    let report = std::fs::read_to_string(session(&run).join("report.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&report).unwrap();
    let crasher = json["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "crasher")
        .expect("crasher in the report");
    assert_eq!(crasher["gave_up"], true, "{crasher}");
    assert_eq!(crasher["starts"], 4, "{crasher}");
}

/// A malformed launch file: the error names the file and line; nothing is started or created.
#[test]
fn a_malformed_launch_file_names_the_line_and_starts_nothing() {
    let run = Run::new("launch-bad");
    let file = launch_file(&run, "", "restart = \"sometimes\"", "");
    let text = std::fs::read_to_string(&file).unwrap();
    let line = 1 + text.lines().position(|l| l.contains("sometimes")).unwrap();
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    assert_eq!(launch.wait(Duration::from_secs(20)), Some(2));
    let err = launch.log();
    let want = format!("{}:{line}", file.display());
    assert!(err.contains(&want), "{want} not in: {err}");
    assert!(err.contains("sometimes"), "{err}");
    assert!(
        !run.dir.join("sessions").exists(),
        "a session folder was created"
    );
    assert!(!run.port().exists(), "sim was started");
    let left = momac_harness::prefix_files(&run.prefix);
    assert!(left.is_empty(), "iceoryx2 files left: {left:?}");
}

/// The shipped launch files are valid: values, binaries, config paths, and every process's
/// configuration. The robot's file needs the cameras: a build without OpenCV refuses it, and
/// says so.
#[test]
fn the_shipped_launch_files_validate() {
    let run = Run::new("launch-files");
    for f in [
        "launch/sim.toml",
        "launch/thesis.toml",
        "launch/robot.toml",
        "launch/jog.toml",
        "launch/jog-robot.toml",
    ] {
        let mut launch = Launch::start(&run, Path::new(f), &["--check"]);
        let code = launch.wait(Duration::from_secs(60));
        if f == "launch/robot.toml" && code == Some(2) {
            let err = launch.log();
            assert!(
                err.contains("capture") && err.contains("--features opencv"),
                "{f}: {err}"
            );
            continue;
        }
        assert_eq!(code, Some(0), "{f}: {}\n{}", launch.log(), launch.out());
        assert!(
            launch.out().contains(&format!("{f}: ok")),
            "{}",
            launch.out()
        );
    }
}

/// The pipeline's processes (sim, bridge, segment, triangulate, control; all required) on
/// `config`, sim on `scenario`.
fn pipeline_file(run: &Run, config: &Path, scenario: &Path) -> PathBuf {
    let port = run.port();
    let processes = format!(
        r#"[defaults]
config = "{config}"
required = true

[[process]]
name = "sim"
binary = "sim"
args = ["--port", "{port}", "--scenario", "{scenario}"]

[[process]]
name = "bridge"
binary = "bridge"
args = ["--port", "{port}"]

[[process]]
name = "segment"
binary = "segment"

[[process]]
name = "triangulate"
binary = "triangulate"

[[process]]
name = "control"
binary = "control"
"#,
        config = config.display(),
        port = port.display(),
        scenario = scenario.display(),
    );
    bare_launch_file(run, "pipeline", "heartbeat_period_ms = 100", &processes)
}

/// Launch refused to start: exit 2, `want` (a file:line) in what it printed, nothing started.
fn assert_refused(run: &Run, launch: &mut Launch, want: &str) {
    let code = launch.wait(Duration::from_secs(60));
    let err = launch.log();
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains(want), "{want} not in:\n{err}");
    assert!(err.contains("nothing was started"), "{err}");
    assert!(
        !run.dir.join("sessions").exists(),
        "a session folder was created"
    );
    assert!(!run.port().exists(), "sim was started");
    let left = momac_harness::prefix_files(&run.prefix);
    assert!(left.is_empty(), "iceoryx2 files left: {left:?}");
}

/// A bad value in controller.toml (read by every pipeline process): launch checks each
/// process's configuration with its own binary first, starts nothing and exits 2 with the
/// file:line — instead of each process exiting 2 in turn and launch exiting 0.
#[test]
fn a_bad_controller_value_starts_nothing_and_names_the_line() {
    let run = Run::new("launch-badcfg");
    let (config, line) = config_with(
        &run,
        "controller.toml",
        "min_area_px = 4 ",
        "min_area_px = 0",
    );
    let file = pipeline_file(
        &run,
        &config,
        &workspace().join("config/scenarios/static-1500-ahead.toml"),
    );
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    let want = format!("{}:{line}", config.join("controller.toml").display());
    assert_refused(&run, &mut launch, &want);
    let err = launch.log();
    assert!(err.contains("segment.min_area_px"), "{err}");
    // Every process that reads the file said so; the same words are shown once, with the
    // names of all who said them.
    let problem: Vec<&str> = err
        .lines()
        .filter(|l| l.starts_with("  ") && l.contains("segment.min_area_px"))
        .collect();
    assert_eq!(problem.len(), 1, "{err}");
    for name in ["sim", "bridge", "segment", "triangulate", "control"] {
        assert!(
            problem[0].contains(&format!("{name}, ")) || problem[0].contains(&format!("{name}: ")),
            "{name} not in:\n{err}"
        );
    }
}

/// A bad scenario file (sim's alone): nothing starts — not the rest of the loop without a
/// robot — and the file:line is shown.
#[test]
fn a_bad_scenario_starts_nothing_and_names_the_line() {
    let run = Run::new("launch-badscn");
    let scenario = run.dir.join("bad-scenario.toml");
    let text = std::fs::read_to_string(workspace().join("config/scenarios/static-1500-ahead.toml"))
        .unwrap()
        .replace("time_limit_s = 60.0", "time_limit_s = -5.0");
    let line = 1 + text
        .lines()
        .position(|l| l.contains("time_limit_s"))
        .unwrap();
    std::fs::write(&scenario, text).unwrap();
    let file = pipeline_file(&run, &workspace().join("config"), &scenario);
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    assert_refused(&run, &mut launch, &format!("{}:{line}", scenario.display()));
    assert!(launch.log().contains("\n  sim: "), "{}", launch.log());
}

/// A required process that crash-loops: given up after max_restarts, and the run ends at once
/// as a failure naming it (exit 1, the reason on launch's last line and in report.json); a
/// process that is not required is given up and the run goes on (the crash-loop test above).
#[test]
fn a_required_process_given_up_fails_the_run_and_names_it() {
    let run = Run::new("launch-required");
    let crasher = r#"
[[process]]
name = "crasher"
binary = "sh"
heartbeat = false
required = true
args = ["-c", "echo 'crasher: the camera is gone' >&2; exit 1"]
restart = "always"
restart_delay_ms = 20
max_restarts = 2
restart_window_s = 30
"#;
    let file = launch_file(&run, "", "", crasher);
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    let code = launch.wait(Duration::from_secs(60));
    let (err, out) = (launch.log(), launch.out());
    assert_eq!(code, Some(1), "{err}\n{out}");
    assert!(err.contains("crasher: GIVING UP"), "{err}");
    assert!(
        err.contains("the run cannot do without it: ending it"),
        "{err}"
    );
    let last = out.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("failure: crasher was given up, and the run cannot do without it"),
        "{out}"
    );
    assert!(last.contains("the camera is gone"), "{last}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(session(&run).join("report.json")).unwrap())
            .unwrap();
    assert_eq!(json["run"]["outcome"], "failure", "{json}");
    assert_eq!(json["run"]["reason"], "process_gave_up", "{json}");
    assert!(
        json["run"]["reason_text"]
            .as_str()
            .unwrap()
            .contains("crasher"),
        "{json}"
    );
    // The others were stopped, their shared memory removed.
    let left = momac_harness::prefix_files(&run.prefix);
    assert!(left.is_empty(), "iceoryx2 files left: {left:?}");
}

/// A run of fixed duration ends on its own with exit 0 and writes the report; the HDR logs it
/// leaves read in Python's hdrh with the report's p99 (±1 %).
#[test]
fn a_timed_run_ends_by_itself_and_python_reads_its_latency_logs() {
    let run = Run::new("launch-timed");
    let file = launch_file(&run, "duration_s = 3", "", "");
    let mut launch = Launch::start(&run, &file, &[]);
    assert_eq!(
        launch.wait(Duration::from_secs(60)),
        Some(0),
        "{}",
        launch.log()
    );
    let out = launch.out();
    assert!(out.contains("status:"), "no status lines off a TTY:\n{out}");
    assert!(
        launch.log().contains("duration 3.0 s reached")
            || launch.log().contains("duration 3000 ms reached"),
        "{}",
        launch.log()
    );
    let session = session(&run);
    let hlog = session.join("latency.hlog");
    assert!(hlog.exists());
    let json = std::fs::read_to_string(session.join("report.json")).unwrap();
    assert!(json.contains("sim.period"), "{json}");
    // What each process used: its CPU read as it ended, its own final counters.
    let report: serde_json::Value = serde_json::from_str(&json).unwrap();
    for name in ["sim", "bridge"] {
        let p = report["processes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == name)
            .unwrap_or_else(|| panic!("{name} not in {json}"));
        let u = &p["usage"];
        let alive_s = u["alive_s"].as_f64().unwrap();
        let cpu_s = u["cpu_s"].as_f64().unwrap();
        assert!((2.0..10.0).contains(&alive_s), "{name}: {u}");
        // sim steps its physics at 1 kHz and bridge talks to it: neither is idle, neither
        // can use more than the machine over its life.
        assert!(cpu_s > 0.0 && cpu_s < alive_s * 2.0, "{name}: {u}");
        assert!(u["cpu_percent"].as_f64().unwrap() > 0.0, "{name}: {u}");
        // Peak resident memory from the reaping: a process maps its shared memory and
        // libraries (over 1 MB), and none of these holds a GB.
        let rss_kib = u["peak_rss_kib"].as_u64().unwrap();
        assert!((1_000..1_000_000).contains(&rss_kib), "{name}: {u}");
        assert!(u["messages_published"].as_u64().unwrap() > 0, "{name}: {u}");
    }
    let script = workspace().join("tests/python/check_hlog.py");
    let python = Command::new("python3")
        .arg("-c")
        .arg("import hdrh")
        .status()
        .is_ok_and(|s| s.success());
    if !python {
        assert!(
            std::env::var_os("CI").is_none(),
            "python3 with hdrh is required in CI (.ci/run: pip install hdrhistogram)"
        );
        eprintln!(
            "SKIP python check: python3 with the hdrh module is not installed (pip install hdrhistogram)"
        );
        return;
    }
    let check = Command::new("python3")
        .arg(&script)
        .arg(&hlog)
        .arg(session.join("report.json"))
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&check.stdout).to_string()
        + &String::from_utf8_lossy(&check.stderr);
    eprintln!("{said}");
    assert!(check.status.success(), "{said}");
}

/// A second Ctrl-C while launch waits for a process that ignores SIGTERM kills it at once
/// instead of waiting out the grace period; launch still exits 0 and leaves nothing behind.
#[test]
fn a_second_ctrl_c_kills_what_ignores_sigterm_at_once() {
    let run = Run::new("launch-twice");
    let file = bare_launch_file(
        &run,
        "twice",
        "stop_grace_ms = 30000",
        r#"[[process]]
name = "stubborn"
binary = "sh"
heartbeat = false
args = ["-c", "trap '' TERM; echo ignoring; sleep 60"]
"#,
    );
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    launch.wait_for_log("stubborn: started (pid ", Duration::from_secs(20));
    let log = launch.log();
    let pid: u32 = log
        .split("stubborn: started (pid ")
        .nth(1)
        .and_then(|r| r.split(')').next())
        .and_then(|p| p.parse().ok())
        .expect("stubborn's pid in the log");
    std::thread::sleep(Duration::from_millis(300));
    launch.signal(libc::SIGINT);
    launch.wait_for_log("launch: stopping", Duration::from_secs(5));
    std::thread::sleep(Duration::from_millis(300));
    assert!(alive(pid), "stubborn should ignore SIGTERM");
    let t = Instant::now();
    launch.signal(libc::SIGINT);
    assert_eq!(
        launch.wait(Duration::from_secs(10)),
        Some(0),
        "{}",
        launch.log()
    );
    let took = t.elapsed();
    eprintln!("second Ctrl-C → launch gone in {took:?}");
    assert!(
        took < Duration::from_secs(5),
        "took {took:?}: the grace (30 s) was waited out?"
    );
    assert!(!alive(pid), "stubborn survived");
    assert!(
        launch.log().contains("second termination signal"),
        "{}",
        launch.log()
    );
    let left = momac_harness::prefix_files(&run.prefix);
    assert!(left.is_empty(), "iceoryx2 files left: {left:?}");
}

/// A second launch in the same iceoryx2 prefix refuses to start (exit 2), names the first, and
/// creates nothing; the first runs on.
#[test]
fn a_second_launch_in_the_same_prefix_refuses_to_start() {
    let run = Run::new("launch-busy");
    let file = bare_launch_file(
        &run,
        "busy",
        "",
        r#"[[process]]
name = "sleeper"
binary = "sleep"
heartbeat = false
args = ["60"]
"#,
    );
    let mut first = Launch::start(&run, &file, &["--no-status"]);
    first.wait_for_log("sleeper: started (pid ", Duration::from_secs(20));
    let out = Command::new(binary("launch"))
        .current_dir(workspace())
        .arg(&file)
        .arg("--iox-root")
        .arg(&run.iox_root)
        .arg("--no-build")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("another launch (pid {})", first.pid())),
        "{err}"
    );
    assert_eq!(
        std::fs::read_dir(run.dir.join("sessions")).unwrap().count(),
        1
    );
    assert!(first.log().matches("sleeper: started").count() == 1);
    first.stop(libc::SIGTERM);
}

/// If launch itself dies (kill -9: no chance to stop anyone), its children stop too — through
/// their parent-death signal — instead of driving on unsupervised: bridge exits, and the
/// robot's firmware watchdog stops the wheels.
#[test]
fn the_children_stop_when_launch_is_killed() {
    let run = Run::new("launch-orphans");
    let file = launch_file(&run, "", "", "");
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    let watch = Watcher::new(&run, &launch);
    let sim = watch.ready_pid("sim");
    let bridge = watch.ready_pid("bridge");
    watch.close();
    kill(launch.pid(), libc::SIGKILL);
    assert_eq!(
        launch.wait(Duration::from_secs(5)),
        None,
        "killed by a signal"
    );
    let end = Instant::now() + Duration::from_secs(5);
    while (alive(sim) || alive(bridge)) && Instant::now() < end {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(!alive(sim), "sim outlived launch");
    assert!(!alive(bridge), "bridge outlived launch");
}

/// A run whose processes all end by themselves (exit 0 under `on-failure`, or given up) ends
/// too, with exit 0 and its report.
#[test]
fn a_run_ends_when_no_process_is_left() {
    let run = Run::new("launch-empty");
    let file = bare_launch_file(
        &run,
        "empty",
        "",
        r#"[[process]]
name = "job"
binary = "sh"
heartbeat = false
args = ["-c", "echo done"]
"#,
    );
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    assert_eq!(
        launch.wait(Duration::from_secs(20)),
        Some(0),
        "{}",
        launch.log()
    );
    assert!(
        launch.log().contains("no process is left running"),
        "{}",
        launch.log()
    );
    assert!(launch.log().contains("job (pid"), "{}", launch.log());
    let log = std::fs::read_to_string(session(&run).join("logs/job.log")).unwrap();
    assert!(log.contains("done"), "{log}");
    assert!(session(&run).join("report.json").exists());
}
