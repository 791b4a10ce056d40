//! The closed loop in simulation, end to end: `launch` runs sim, bridge, capture, segment,
//! triangulate and control as separate processes; the robot must drive to the LED and grip
//! it. Every assertion is on world truth, recorded by the test from `sim/world` — not on what
//! the pipeline believes.
//!
//! Each test has its own iceoryx2 prefix and root, pty, config copy and session folder, so they
//! run in parallel. They run in real time; the scenarios grip in well under a minute. A
//! measurement that the other trials' load would spoil (the heading oscillation: a figure
//! made of timing) runs its trials alone ([`common::machine::alone`]).

mod common;

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use common::machine::alone;
use common::{Launch, Run, Watcher, alive, kill, session, wait_until, workspace};
use momac_types::msg::{E2E_PER_COMMAND, E2E_PER_FRAME, WorldTruth};

/// How a trial is set up.
#[derive(Default)]
struct Setup<'a> {
    /// Scenario file, relative to the workspace.
    scenario: &'a str,
    /// `--timing` file for every process (None: config/timing.toml).
    timing: Option<&'a str>,
    /// `(old, new)` text replacements applied to the test's copy of controller.toml.
    controller: &'a [(&'a str, &'a str)],
    /// Extra keys for control's `[[process]]` table.
    control_keys: &'a str,
    /// Extra arguments for control.
    control_args: &'a [&'a str],
    /// Every process's heartbeat and stats period, ms (None: 100, so that the tests see
    /// restarts and health quickly; the launch files use 500).
    heartbeat_period_ms: Option<u32>,
    /// Pin the processes to cores as launch/sim.toml does (sim and capture on cpu 1, the rest
    /// on cpu 0) instead of leaving them to the scheduler.
    pinned: bool,
}

/// A running trial: launch, and the test's recording of world truth.
struct Trial {
    run: Run,
    launch: Launch,
    recorder: TruthRecorder,
}

/// Records every `sim/world` message from a thread of its own (iceoryx2 ports are `!Send`).
struct TruthRecorder {
    stop: Arc<AtomicBool>,
    latest: Arc<Mutex<Option<WorldTruth>>>,
    thread: Option<JoinHandle<Vec<WorldTruth>>>,
}

impl TruthRecorder {
    fn start(run: &Run) -> TruthRecorder {
        let stop = Arc::new(AtomicBool::new(false));
        let (prefix, root) = (run.prefix.clone(), run.iox_root.clone());
        let flag = stop.clone();
        let latest = Arc::new(Mutex::new(None));
        let newest = latest.clone();
        let thread = std::thread::spawn(move || {
            let process = momac_harness::Process::start(
                momac_harness::ProcessOptions::new("test-truth")
                    .prefix(&prefix)
                    .root(&root)
                    .stats_period(Duration::from_millis(500)),
            )
            .expect("truth recorder process");
            let sub = process.subscriber::<WorldTruth>().expect("sim/world");
            let mut truths = Vec::with_capacity(20_000);
            while !flag.load(Ordering::Relaxed) {
                sub.drain(|t| truths.push(*t));
                if let Some(t) = truths.last() {
                    *newest.lock().unwrap() = Some(*t);
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            sub.drain(|t| truths.push(*t));
            drop(sub);
            process.shutdown();
            truths
        });
        TruthRecorder {
            stop,
            latest,
            thread: Some(thread),
        }
    }

    /// The newest world truth so far.
    fn latest(&self) -> Option<WorldTruth> {
        *self.latest.lock().unwrap()
    }

    fn finish(mut self) -> Vec<WorldTruth> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread
            .take()
            .expect("running")
            .join()
            .expect("recorder thread")
    }
}

/// The test's copy of `config/` with `setup`'s edits of controller.toml.
fn config_copy(run: &Run, setup: &Setup<'_>) -> PathBuf {
    let dir = run.dir.join("config");
    std::fs::create_dir_all(&dir).unwrap();
    for entry in std::fs::read_dir(workspace().join("config"))
        .unwrap()
        .flatten()
    {
        if entry.path().is_file() {
            std::fs::copy(entry.path(), dir.join(entry.file_name())).unwrap();
        }
    }
    let path = dir.join("controller.toml");
    let mut text = std::fs::read_to_string(&path).unwrap();
    for (old, new) in setup.controller {
        assert!(text.contains(old), "controller.toml has no {old:?}");
        text = text.replace(old, new);
    }
    std::fs::write(&path, text).unwrap();
    dir
}

/// The whole pipeline on the run's pty, in the run's prefix and folder.
fn pipeline_launch_file(run: &Run, setup: &Setup<'_>) -> PathBuf {
    let config = config_copy(run, setup);
    let timing = setup
        .timing
        .map(|t| format!("timing = \"{}\"", workspace().join(t).display()))
        .unwrap_or_default();
    let control_args = setup
        .control_args
        .iter()
        .map(|a| format!("{a:?}"))
        .collect::<Vec<_>>()
        .join(", ");
    let cpu = |n: u32| {
        if setup.pinned {
            format!("cpu = {n}")
        } else {
            String::new()
        }
    };
    let text = format!(
        r#"[run]
name = "closed-loop"
session_dir = "{sessions}"
iox_prefix = "{prefix}"
heartbeat_period_ms = {heartbeat}
status_lines_period_ms = 5000
stop_grace_ms = 3000

[defaults]
config = "{config}"
{timing}
restart = "on-failure"
health_timeout_ms = 3000

[[process]]
name = "sim"
binary = "sim"
args = ["--port", "{port}", "--scenario", "{scenario}"]
{cpu1}

[[process]]
name = "bridge"
binary = "bridge"
args = ["--port", "{port}"]
{cpu0}

[[process]]
name = "capture"
binary = "capture"
args = ["--source", "sim", "--scenario", "{scenario}"]
{cpu1}

[[process]]
name = "segment"
binary = "segment"
{cpu0}

[[process]]
name = "triangulate"
binary = "triangulate"
{cpu0}

[[process]]
name = "control"
binary = "control"
args = [{control_args}]
{cpu0}
{control_keys}
"#,
        cpu0 = cpu(0),
        cpu1 = cpu(1),
        sessions = run.dir.join("sessions").display(),
        prefix = run.prefix,
        config = config.display(),
        port = run.port().display(),
        scenario = workspace().join(setup.scenario).display(),
        control_keys = setup.control_keys,
        heartbeat = setup.heartbeat_period_ms.unwrap_or(100),
    );
    let path = run.dir.join("closed-loop.toml");
    std::fs::write(&path, text).unwrap();
    path
}

impl Trial {
    fn start(tag: &str, setup: &Setup<'_>) -> Trial {
        let run = Run::new(tag);
        let file = pipeline_launch_file(&run, setup);
        let recorder = TruthRecorder::start(&run);
        let launch = Launch::start(&run, &file, &["--no-status"]);
        Trial {
            run,
            launch,
            recorder,
        }
    }

    /// Waits for launch to end by itself; its exit code and the world truth of the run.
    fn finish(mut self, timeout: Duration) -> Finished {
        let code = self.launch.wait(timeout);
        self.finished(code)
    }

    /// Ends the run with Ctrl-C (it must end cleanly); what it recorded.
    fn stop(mut self) -> Finished {
        self.launch.signal(libc::SIGINT);
        let code = self.launch.wait(Duration::from_secs(20));
        assert_eq!(code, Some(0), "{}", self.launch.log());
        self.finished(code)
    }

    fn finished(self, code: Option<i32>) -> Finished {
        let truths = self.recorder.finish();
        let log = self.launch.log();
        let session = session(&self.run);
        let report = std::fs::read_to_string(session.join("report.json"))
            .map(|t| serde_json::from_str(&t).expect("report.json parses"))
            .unwrap_or(serde_json::Value::Null);
        Finished {
            code,
            truths,
            log,
            out: self.launch.out(),
            report,
            session,
            _run: self.run,
        }
    }
}

/// A trial that ended.
struct Finished {
    code: Option<i32>,
    truths: Vec<WorldTruth>,
    log: String,
    /// launch's stdout: the report, then the line saying how the run went and why.
    out: String,
    report: serde_json::Value,
    session: PathBuf,
    _run: Run,
}

impl Finished {
    fn process_log(&self, name: &str) -> String {
        std::fs::read_to_string(self.session.join("logs").join(format!("{name}.log")))
            .unwrap_or_default()
    }
}

/// What world truth says about a run.
#[derive(Debug)]
struct Outcome {
    /// Sim time of the first message with the target held, s.
    grasped_at_s: Option<f64>,
    /// Floor distance from the arm base to the target at the start and at the grasp, mm.
    start_distance_mm: f64,
    grasp_distance_mm: Option<f64>,
    /// The platform's speed at the grasp, mm/s (from the wheel speeds).
    grasp_platform_speed_mm_s: Option<f64>,
    /// The target's bearing from the robot's heading at the grasp, degrees.
    grasp_bearing_deg: Option<f64>,
}

/// Robot geometry the checks need (robot.toml: wheel radius, arm-base offset).
const WHEEL_RADIUS_MM: f64 = 50.0;
const ARM_BASE_AHEAD_MM: f64 = 150.0;

fn arm_base_xy(t: &WorldTruth) -> (f64, f64) {
    let [x, y, th] = t.robot_pose;
    (
        x + ARM_BASE_AHEAD_MM * th.cos(),
        y + ARM_BASE_AHEAD_MM * th.sin(),
    )
}

fn floor_distance_mm(t: &WorldTruth) -> f64 {
    let (x, y) = arm_base_xy(t);
    (t.target_world_mm[0] - x).hypot(t.target_world_mm[1] - y)
}

/// Bearing of the target from the robot's heading, rad (positive to the left).
fn bearing_rad(t: &WorldTruth) -> f64 {
    let (x, y) = arm_base_xy(t);
    let b = (t.target_world_mm[1] - y).atan2(t.target_world_mm[0] - x) - t.robot_pose[2];
    b.sin().atan2(b.cos())
}

fn platform_speed_mm_s(t: &WorldTruth) -> f64 {
    0.5 * (t.wheel_rad_s[0] + t.wheel_rad_s[1]) * WHEEL_RADIUS_MM
}

fn outcome(truths: &[WorldTruth]) -> Outcome {
    let first = truths.first().expect("world truth was recorded");
    let grasp = truths.iter().find(|t| t.is_grasped());
    Outcome {
        grasped_at_s: grasp.map(|t| t.sim_time_ns as f64 * 1e-9),
        start_distance_mm: floor_distance_mm(first),
        grasp_distance_mm: grasp.map(floor_distance_mm),
        grasp_platform_speed_mm_s: grasp.map(platform_speed_mm_s),
        grasp_bearing_deg: grasp.map(|t| bearing_rad(t).to_degrees()),
    }
}

/// The run ended by itself with a grip: launch exit 0 on sim's announcement, the target held
/// in world truth within `limit_s` of sim time, the platform at rest at the grasp.
fn assert_gripped(f: &Finished, limit_s: f64) -> Outcome {
    let o = outcome(&f.truths);
    println!("{o:?}");
    if f.code != Some(0) {
        // What the pipeline said, for the failure's reader (the run folder is removed).
        for name in ["segment", "triangulate", "control"] {
            let log = f.process_log(name);
            let tail: Vec<&str> = log.lines().rev().take(15).collect();
            println!("--- {name}.log (last lines)");
            for line in tail.iter().rev() {
                println!("{line}");
            }
        }
    }
    assert_eq!(f.code, Some(0), "launch:\n{}", f.log);
    assert!(
        f.log.contains("sim announced the run is done: success"),
        "{}",
        f.log
    );
    let t = o
        .grasped_at_s
        .unwrap_or_else(|| panic!("never grasped:\n{}", f.log));
    assert!(t < limit_s, "grasped at {t:.1} s, limit {limit_s} s");
    let speed = o.grasp_platform_speed_mm_s.unwrap();
    assert!(
        speed.abs() < 15.0,
        "platform moving at {speed:.1} mm/s at the grasp"
    );
    assert_eq!(
        f.report["run"]["outcome"], "success",
        "report.json: {}",
        f.report
    );
    assert_eq!(f.report["run"]["reason"], "gripped", "{}", f.report);
    // The last line on the terminal says so, with the time to grip.
    let last = f.out.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("success: the target was gripped after "),
        "{}",
        f.out
    );
    o
}

/// As [`assert_gripped`], for a target that keeps moving: the platform follows it through
/// the grasp, so it may be moving at up to the target's speed then.
fn assert_gripped_moving(f: &Finished, limit_s: f64) -> Outcome {
    let o = outcome(&f.truths);
    println!("{o:?}");
    assert_eq!(
        f.code,
        Some(0),
        "launch:\n{}\ncontrol:\n{}",
        f.log,
        f.process_log("control")
    );
    let t = o
        .grasped_at_s
        .unwrap_or_else(|| panic!("never grasped:\n{}", f.log));
    assert!(t < limit_s, "grasped at {t:.1} s, limit {limit_s} s");
    assert_eq!(f.report["run"]["outcome"], "success", "{}", f.report);
    o
}

#[test]
fn the_default_scenario_orients_approaches_and_grips() {
    let trial = Trial::start(
        "cl-default",
        &Setup {
            scenario: "config/scenarios/static-1500-ahead.toml",
            ..Setup::default()
        },
    );
    let f = trial.finish(Duration::from_secs(90));
    let o = assert_gripped(&f, 60.0);
    assert!(o.start_distance_mm > 1400.0, "{o:?}");
    let d = o.grasp_distance_mm.unwrap();
    assert!(d < 620.0, "grasped {d:.0} mm away: beyond the workspace");
    let b = o.grasp_bearing_deg.unwrap();
    assert!(
        b.abs() < 5.0,
        "not oriented: target {b:.1}° off the arm plane"
    );
    // Every stage reported, and the chain end to end.
    for tag in ["capture", "segment", "triangulate", "control", "bridge.e2e"] {
        let row = report_row(&f.report, tag);
        assert!(row["count"].as_u64().unwrap() > 100, "{tag}: {row}");
    }
    // Per frame counts a frame's first command only: never more samples than per command.
    let per_command = report_row(&f.report, "bridge.e2e");
    let per_frame = report_row(&f.report, "bridge.e2e_frame");
    assert_eq!(per_command["measure"], E2E_PER_COMMAND.label);
    assert_eq!(per_frame["measure"], E2E_PER_FRAME.label);
    let count = |r: &serde_json::Value| r["count"].as_u64().unwrap();
    assert!(
        count(per_frame) > 100 && count(per_frame) <= count(per_command),
        "{per_frame} vs {per_command}"
    );
}

/// An LED too small for its range (r 2 mm at 2.9 m: a pixel or two, below `min_area_px`) is
/// never seen: the run fails at the scenario's time limit, and launch's last line says why in
/// terms a person can act on — the LED, its range and segment's threshold.
#[test]
fn a_target_too_small_to_see_fails_with_the_reason_on_the_terminal() {
    let scenario_dir = std::env::temp_dir().join(format!("momac-cl-tiny-{}", std::process::id()));
    std::fs::create_dir_all(&scenario_dir).unwrap();
    let scenario = scenario_dir.join("tiny-far.toml");
    let text = std::fs::read_to_string(workspace().join("config/scenarios/static-1500-ahead.toml"))
        .unwrap()
        .replace(
            "name = \"static-1500-ahead\"",
            // Ideal cameras: the LED's size alone decides (lab's bloom would make it a few
            // pixels, seen but too small to triangulate reliably).
            "camera_profile = \"ideal\"\nname = \"tiny-far\"",
        )
        .replace("time_limit_s = 60.0", "time_limit_s = 12.0")
        .replace(
            "position_mm = [1650.0, 39.0, 150.0]",
            "position_mm = [2900.0, 39.0, 150.0]",
        )
        .replace("radius_mm = 10.0 ", "radius_mm = 2.0 ");
    std::fs::write(&scenario, text).unwrap();
    let trial = Trial::start(
        "cl-tiny",
        &Setup {
            scenario: scenario.to_str().unwrap(),
            ..Setup::default()
        },
    );
    let f = trial.finish(Duration::from_secs(90));
    let _ = std::fs::remove_dir_all(&scenario_dir);
    assert_eq!(f.code, Some(1), "launch:\n{}\n{}", f.log, f.out);
    assert_eq!(f.report["run"]["outcome"], "failure", "{}", f.report);
    let last = f.out.lines().last().unwrap_or_default();
    println!("{last}");
    // Control may judge such a target unreachable before the time limit; otherwise sim, at
    // the limit, names what segment found.
    match f.report["run"]["reason"].as_str() {
        Some("never_seen") => {
            assert!(
                last.starts_with("failure: the target was never seen (LED r 2 mm at 2.9 m"),
                "{}",
                f.out
            );
            assert!(last.contains("min_area_px = 4"), "{last}");
        }
        Some("unreachable") => assert!(last.starts_with("failure: the target cannot be reached")),
        other => panic!("reason {other:?}: {}", f.report),
    }
    assert!(f.log.contains("the run failed: "), "{}", f.log);
}

#[test]
fn the_thesis_timing_grips() {
    let trial = Trial::start(
        "cl-thesis",
        &Setup {
            scenario: "config/scenarios/static-1500-ahead.toml",
            timing: Some("config/timing-thesis.toml"),
            // A command every control period, as the thesis (launch/thesis.toml).
            control_args: &["--trigger", "period"],
            ..Setup::default()
        },
    );
    let f = trial.finish(Duration::from_secs(90));
    assert_gripped(&f, 60.0);
    // The loops ran at the thesis's periods: 180 ms frames, 60 ms commands.
    let period = |tag: &str| report_p50_ms(&f.report, tag);
    assert!(
        (period("capture.period") - 180.0).abs() < 5.0,
        "{}",
        f.report
    );
    assert!(
        (period("control.period") - 60.0).abs() < 3.0,
        "{}",
        f.report
    );
}

#[test]
fn the_cooperative_mode_grips() {
    let trial = Trial::start(
        "cl-coop",
        &Setup {
            scenario: "config/scenarios/static-1200-right.toml",
            controller: &[("mode = \"sequential\"", "mode = \"cooperative\"")],
            ..Setup::default()
        },
    );
    let f = trial.finish(Duration::from_secs(90));
    assert_gripped(&f, 60.0);
    assert!(f.process_log("control").contains("sequencer Cooperative"));
}

#[test]
fn a_target_moving_on_a_line_is_followed_and_gripped() {
    let trial = Trial::start(
        "cl-line",
        &Setup {
            scenario: "config/scenarios/line-1500.toml",
            ..Setup::default()
        },
    );
    let f = trial.finish(Duration::from_secs(90));
    let o = assert_gripped(&f, 60.0);
    let moved = target_travel_mm(&f.truths);
    assert!(moved > 100.0, "the target moved only {moved:.0} mm: {o:?}");
}

#[test]
fn a_target_moving_on_a_circle_is_followed_and_gripped() {
    let trial = Trial::start(
        "cl-circle",
        &Setup {
            scenario: "config/scenarios/circle-1500.toml",
            ..Setup::default()
        },
    );
    let f = trial.finish(Duration::from_secs(90));
    let o = assert_gripped(&f, 60.0);
    let moved = target_travel_mm(&f.truths);
    assert!(moved > 100.0, "the target moved only {moved:.0} mm: {o:?}");
}

#[test]
fn the_tracked_blob_is_gripped_among_distractors() {
    let trial = Trial::start(
        "cl-distractor",
        &Setup {
            // The default selection ("scored") tracks the LED it acquired.
            scenario: "config/scenarios/distractor-1500.toml",
            ..Setup::default()
        },
    );
    let f = trial.finish(Duration::from_secs(90));
    assert_gripped(&f, 60.0);
}

#[test]
fn an_elongated_target_is_gripped_with_the_gripper_vertical() {
    let trial = Trial::start(
        "cl-elongated",
        &Setup {
            scenario: "config/scenarios/elongated-1200.toml",
            ..Setup::default()
        },
    );
    let f = trial.finish(Duration::from_secs(90));
    assert_gripped(&f, 60.0);
    // Absolute pitch θ1 + θ2 + θ3 at the grasp: pointing down (sim's grasp rule checks it too).
    let t = f.truths.iter().find(|t| t.is_grasped()).unwrap();
    let pitch_deg = (t.joint_rad[0] + t.joint_rad[1] + t.gripper_rad[0]).to_degrees();
    assert!(
        (pitch_deg + 90.0).abs() < 15.0,
        "gripper pitch {pitch_deg:.1}°"
    );
}

#[test]
fn search_finds_a_target_behind_the_robot_and_grips_it() {
    let trial = Trial::start(
        "cl-behind",
        &Setup {
            scenario: "config/scenarios/static-1500-behind.toml",
            ..Setup::default()
        },
    );
    let f = trial.finish(Duration::from_secs(90));
    let o = assert_gripped(&f, 60.0);
    let first = f.truths.first().unwrap();
    assert!(
        bearing_rad(first).abs() > 150f64.to_radians(),
        "the target starts behind: {o:?}"
    );
    assert!(f.process_log("control").contains("Search → Approach"));
}

/// A target crossing in front at 40 mm/s, never stopping: gripped, with one Approach → Reach.
#[test]
fn a_target_crossing_at_40_mm_s_is_gripped() {
    let trial = Trial::start(
        "cl-crossing",
        &Setup {
            scenario: "config/scenarios/line-crossing-40.toml",
            ..Setup::default()
        },
    );
    let f = trial.finish(Duration::from_secs(90));
    let o = assert_gripped_moving(&f, 60.0);
    let moved = target_travel_mm(&f.truths);
    assert!(moved > 300.0, "the target moved only {moved:.0} mm: {o:?}");
    let control = f.process_log("control");
    let cycles = control.matches("Reach → Approach").count();
    assert!(
        cycles <= 1,
        "Reach gave the target back {cycles} times:\n{control}"
    );
}

/// A target 900 mm above the floor, seen from 3 m: control's verdict says it is unreachable
/// while it is still in view, and the run ends there, long before its time limit, with the
/// reason on launch's last line.
#[test]
fn a_target_above_the_reach_ends_the_run_early_with_its_reason() {
    let trial = Trial::start(
        "cl-unreachable",
        &Setup {
            scenario: "config/scenarios/static-unreachable-high.toml",
            ..Setup::default()
        },
    );
    let started = std::time::Instant::now();
    let f = trial.finish(Duration::from_secs(90));
    let took = started.elapsed();
    assert_eq!(f.code, Some(1), "launch:\n{}\n{}", f.log, f.out);
    assert_eq!(f.report["run"]["outcome"], "failure", "{}", f.report);
    assert_eq!(f.report["run"]["reason"], "unreachable", "{}", f.report);
    let last = f.out.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("failure: the target cannot be reached (above the highest point"),
        "{}",
        f.out
    );
    assert!(
        f.process_log("control")
            .contains("verdict: the target is unreachable")
    );
    // Early: well before the scenario's 60 s time limit.
    assert!(took < Duration::from_secs(45), "ended after {took:?}");
    assert!(f.truths.iter().all(|t| !t.is_grasped()));
}

/// Without prediction, at the thesis's timing and high wheel gains, the heading oscillates
/// more than with it (the thesis's fig 7.9 vs 7.13). The figure: the bearing error's total
/// variation during the approach beyond its net change — zero for a monotonic convergence,
/// growing with every swing.
///
/// One trial's figure hangs on the phase of the 180 ms frame grid against the 60 ms control
/// ticks (random per run: single trials measured none 0.2–1.8° against linear 0.0–0.4°), so
/// the test compares the medians of three trials each, run alone on the machine.
#[test]
fn prediction_damps_the_heading_oscillation() {
    // The wheels' velocity PI at Kp 1000/256 (Table 7.2: 400): a fast platform, as the
    // thesis's fig 7.9 (b) and 7.13 (b).
    let high_gains: &[(&str, &str)] = &[("kp = 400", "kp = 1000")];
    let figure = |tag: &str, method: &str| {
        let mut edits = high_gains.to_vec();
        let m = format!("method = \"{method}\"           # \"none\"");
        edits.push(("method = \"linear\"           # \"none\"", m.as_str()));
        let trial = Trial::start(
            tag,
            &Setup {
                scenario: "config/scenarios/static-1000-left.toml",
                timing: Some("config/timing-thesis.toml"),
                controller: &edits,
                ..Setup::default()
            },
        );
        // The turn onto the target is over within ~3 s, the approach within ~7 s.
        std::thread::sleep(Duration::from_secs(7));
        let f = trial.stop();
        heading_oscillation_deg(&f.truths)
    };
    let _alone = alone();
    let (mut with, mut without) = (Vec::new(), Vec::new());
    for k in 0..3 {
        with.push(figure(&format!("cl-osc-linear-{k}"), "linear"));
        without.push(figure(&format!("cl-osc-none-{k}"), "none"));
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (m_with, m_without) = (median(&mut with), median(&mut without));
    println!(
        "heading oscillation (median of 3): prediction none {m_without:.2}° {without:.2?}, linear {m_with:.2}° {with:.2?}"
    );
    assert!(
        m_without > m_with,
        "no prediction {m_without:.2}° {without:.2?} should oscillate more than linear {m_with:.2}° {with:.2?}"
    );
}

/// kill -9 of each pipeline process and of bridge in turn, mid-run: each is restarted, the
/// others keep their pids, and the run still grips.
#[test]
fn kill_9_of_any_stage_mid_run_is_survived_and_still_grips() {
    let trial = Trial::start(
        "cl-kill",
        &Setup {
            scenario: "config/scenarios/static-1500-ahead.toml",
            ..Setup::default()
        },
    );
    let watcher = Watcher::new(&trial.run, &trial.launch);
    // This launch file runs the loop without the recorder (tests/recorder.rs kills that).
    let mut pids: Vec<(&str, u32)> = common::PROCESS_BINARIES
        .iter()
        .filter(|n| **n != "recorder")
        .map(|n| (*n, watcher.ready_pid(n)))
        .collect();
    std::thread::sleep(Duration::from_secs(1));
    for victim in ["capture", "segment", "triangulate", "control", "bridge"] {
        let old = pids.iter().find(|(n, _)| *n == victim).unwrap().1;
        kill(old, libc::SIGKILL);
        let new = watcher
            .wait(victim, Duration::from_secs(15), |hb| {
                hb.ready != 0 && hb.pid != old
            })
            .pid;
        assert!(!alive(old), "{victim} {old} still alive");
        for (name, pid) in &pids {
            if *name != victim {
                assert!(alive(*pid), "{name} ({pid}) died when {victim} was killed");
            }
        }
        pids.iter_mut().find(|(n, _)| *n == victim).unwrap().1 = new;
        std::thread::sleep(Duration::from_millis(700));
    }
    watcher.close();
    let f = trial.finish(Duration::from_secs(90));
    assert_gripped(&f, 60.0);
    for victim in ["capture", "segment", "triangulate", "control", "bridge"] {
        assert_eq!(restarts(&f.report, victim), 1, "{victim}: {}", f.report);
    }
}

/// control killed and not restarted while the platform drives: bridge's watchdog sends Stop
/// after 3 control periods and world truth shows the platform at rest soon after.
#[test]
fn the_wheels_stop_when_control_dies() {
    let trial = Trial::start(
        "cl-watchdog",
        &Setup {
            scenario: "config/scenarios/static-1500-ahead.toml",
            control_keys: "restart = \"never\"",
            ..Setup::default()
        },
    );
    let watcher = Watcher::new(&trial.run, &trial.launch);
    let control = watcher.ready_pid("control");
    watcher.close();
    // Wait until the platform drives at a good speed (world truth), then kill control.
    wait_until(Duration::from_secs(30), "the platform driving", || {
        trial
            .recorder
            .latest()
            .filter(|t| platform_speed_mm_s(t) > 40.0)
    });
    let killed_ns = momac_harness::monotonic_ns();
    kill(control, libc::SIGKILL);
    std::thread::sleep(Duration::from_secs(2));
    let f = trial.stop();
    let after: Vec<&WorldTruth> = f
        .truths
        .iter()
        .filter(|t| t.stamp_ns >= killed_ns)
        .collect();
    let speed_at_kill = platform_speed_mm_s(after.first().expect("truth after the kill"));
    let rest = after
        .iter()
        .find(|t| {
            t.wheel_rad_s
                .iter()
                .all(|w| (w * WHEEL_RADIUS_MM).abs() < 2.0)
        })
        .unwrap_or_else(|| panic!("the platform never came to rest:\n{}", f.log));
    let rest_ms = (rest.stamp_ns - killed_ns) as f64 / 1e6;
    println!("control killed at {speed_at_kill:.0} mm/s; wheels at rest {rest_ms:.0} ms later");
    let bridge_log = f.process_log("bridge");
    assert!(bridge_log.contains("sent Stop"), "{bridge_log}");
    // 3 control periods of 20 ms until bridge's Stop, then the wheels' own braking.
    assert!(
        rest_ms < 60.0 + 250.0,
        "at rest only {rest_ms:.0} ms after control died"
    );
    assert!(!alive(control));
    assert_eq!(restarts(&f.report, "control"), 0, "{}", f.report);
}

/// The row of `tag` in report.json (stages, end to end, loop periods, other).
fn report_row<'a>(report: &'a serde_json::Value, tag: &str) -> &'a serde_json::Value {
    ["stages", "end_to_end", "loop_periods", "other"]
        .iter()
        .filter_map(|g| report[*g].as_array())
        .flatten()
        .find(|r| r["tag"] == tag)
        .unwrap_or_else(|| panic!("no {tag} in {report}"))
}

/// The median of `tag` in report.json, ms.
fn report_p50_ms(report: &serde_json::Value, tag: &str) -> f64 {
    report_row(report, tag)["p50_ns"].as_f64().expect("p50_ns") / 1e6
}

/// How often `name` was restarted, from report.json.
fn restarts(report: &serde_json::Value, name: &str) -> u64 {
    report["processes"]
        .as_array()
        .and_then(|ps| ps.iter().find(|p| p["name"] == name))
        .and_then(|p| p["restarts"].as_u64())
        .unwrap_or(0)
}

/// How far the target travelled, mm (path length in world truth).
fn target_travel_mm(truths: &[WorldTruth]) -> f64 {
    truths
        .windows(2)
        .map(|w| {
            let (a, b) = (w[0].target_world_mm, w[1].target_world_mm);
            ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt()
        })
        .sum()
}

/// The heading-oscillation figure, degrees: over the approach (the platform driving forward),
/// the total variation of the target's bearing from the heading beyond its net change, the
/// bearing sampled every 100 ms (slower than the wheels' own dither, faster than a swing). A
/// monotonic turn onto the target gives 0; each overshoot and swing back adds twice its
/// amplitude.
fn heading_oscillation_deg(truths: &[WorldTruth]) -> f64 {
    let mut samples: Vec<f64> = Vec::new();
    let mut next_ns = 0;
    for t in truths.iter().take_while(|t| !t.is_grasped()) {
        if platform_speed_mm_s(t) > 5.0 && t.stamp_ns >= next_ns {
            samples.push(bearing_rad(t).to_degrees());
            next_ns = t.stamp_ns + 100_000_000;
        }
    }
    if samples.len() < 2 {
        return 0.0;
    }
    let variation: f64 = samples.windows(2).map(|w| (w[1] - w[0]).abs()).sum();
    variation - (samples[samples.len() - 1] - samples[0]).abs()
}

/// CPU time of `pid` so far, ns: the scheduler's own account (`/proc/<pid>/schedstat`, time
/// on a CPU), exact where utime + stime of `/proc/<pid>/stat` count whole 10 ms ticks.
fn cpu_ns(pid: u32) -> u64 {
    let stat =
        std::fs::read_to_string(format!("/proc/{pid}/schedstat")).expect("/proc/<pid>/schedstat");
    stat.split_whitespace()
        .next()
        .and_then(|f| f.parse().ok())
        .expect("schedstat format")
}

/// Each process's CPU share over `window`, percent of one core.
fn cpu_percent(pids: &[(&'static str, u32)], window: Duration) -> Vec<(&'static str, f64)> {
    let before: Vec<u64> = pids.iter().map(|(_, p)| cpu_ns(*p)).collect();
    let start = std::time::Instant::now();
    std::thread::sleep(window);
    let elapsed_ns = start.elapsed().as_nanos() as f64;
    pids.iter()
        .zip(before)
        .map(|((name, pid), b)| (*name, 100.0 * (cpu_ns(*pid) - b) as f64 / elapsed_ns))
        .collect()
}

/// With nothing to do each pipeline process sleeps: the target out of view with frames
/// flowing, and then the camera stopped. Run alone on the machine (another trial's load slows
/// every wake-up through shared cores and caches) with launch/sim.toml's pinning and 500 ms
/// heartbeat.
///
/// What "nothing to do" means per process: with the camera stopped, segment and triangulate
/// have no input at all, and with the target out of view triangulate gets only "not seen"
/// pairs — each must stay under 2 % of a core. capture (rendering 30 fps), control (its
/// fixed-period command stream, which the bridge watchdog relies on) and bridge (that stream
/// and the robot's 50 Hz telemetry over the serial line) keep working by design; they must not
/// spin (under 10 %), and their figures are printed. On a small shared machine the same
/// process's share varies severalfold from run to run (the cost of a wake-up there), hence the
/// loose bounds.
#[test]
fn an_idle_pipeline_uses_almost_no_cpu() {
    let run_dir = std::env::temp_dir().join(format!("momac-idle-scenario-{}", std::process::id()));
    std::fs::create_dir_all(&run_dir).unwrap();
    let text = std::fs::read_to_string(workspace().join("config/scenarios/static-1500-ahead.toml"))
        .unwrap()
        .replace(
            "position_mm = [1650.0, 39.0, 150.0]",
            "position_mm = [1650.0, 39.0, 3000.0]",
        );
    // 3 m up: above the cameras' view from anywhere the search turns the robot to.
    let scenario = run_dir.join("overhead.toml");
    std::fs::write(&scenario, text).unwrap();
    let _alone = alone();
    let trial = Trial::start(
        "cl-idle",
        &Setup {
            scenario: scenario.to_str().unwrap(),
            heartbeat_period_ms: Some(500),
            pinned: true,
            ..Setup::default()
        },
    );
    let watcher = Watcher::new(&trial.run, &trial.launch);
    let stages = ["capture", "segment", "triangulate", "control", "bridge"];
    let pids: Vec<(&'static str, u32)> =
        stages.iter().map(|n| (*n, watcher.ready_pid(n))).collect();
    watcher.close();
    std::thread::sleep(Duration::from_secs(2));
    let flowing = cpu_percent(&pids, Duration::from_secs(5));
    println!("target out of view, frames flowing (% of a core): {flowing:.2?}");
    // A camera that delivers nothing: capture frozen (shorter than launch's health timeout
    // of 3 s, which would restart it).
    kill(pids[0].1, libc::SIGSTOP);
    let stopped = cpu_percent(&pids[1..], Duration::from_millis(2500));
    println!("camera stopped (% of a core): {stopped:.2?}");
    kill(pids[0].1, libc::SIGCONT);
    let f = trial.stop();
    let _ = std::fs::remove_dir_all(&run_dir);
    assert!(f.truths.iter().all(|t| !t.is_grasped()));
    let idle = flowing.iter().filter(|(n, _)| *n == "triangulate").chain(
        stopped
            .iter()
            .filter(|(n, _)| ["segment", "triangulate"].contains(n)),
    );
    for (name, pct) in idle {
        assert!(*pct < 2.0, "{name} used {pct:.2} % CPU with nothing to do");
    }
    for (name, pct) in flowing.iter().chain(&stopped) {
        assert!(*pct < 10.0, "{name} used {pct:.2} % CPU: spinning?");
    }
}
