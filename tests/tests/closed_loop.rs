//! The closed loop in simulation, end to end: `launch` runs sim, bridge, capture, segment,
//! triangulate and control as separate processes; the robot must drive to the LED and grip
//! it. Every assertion is on world truth, recorded by the test from `sim/world` — not on what
//! the pipeline believes.
//!
//! Each test has its own iceoryx2 prefix and root, pty, config copy and session folder, so they
//! run in parallel. They run in real time; the scenarios grip in well under a minute.

mod common;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use common::{Launch, Run, Watcher, alive, kill, session, workspace};
use momac_types::msg::WorldTruth;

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
    thread: Option<JoinHandle<Vec<WorldTruth>>>,
}

impl TruthRecorder {
    fn start(run: &Run) -> TruthRecorder {
        let stop = Arc::new(AtomicBool::new(false));
        let (prefix, root) = (run.prefix.clone(), run.iox_root.clone());
        let flag = stop.clone();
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
                std::thread::sleep(Duration::from_millis(2));
            }
            sub.drain(|t| truths.push(*t));
            drop(sub);
            process.shutdown();
            truths
        });
        TruthRecorder {
            stop,
            thread: Some(thread),
        }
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
    let text = format!(
        r#"[run]
name = "closed-loop"
session_dir = "{sessions}"
iox_prefix = "{prefix}"
heartbeat_period_ms = 100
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

[[process]]
name = "bridge"
binary = "bridge"
args = ["--port", "{port}"]

[[process]]
name = "capture"
binary = "capture"

[[process]]
name = "segment"
binary = "segment"

[[process]]
name = "triangulate"
binary = "triangulate"

[[process]]
name = "control"
binary = "control"
args = [{control_args}]
{control_keys}
"#,
        sessions = run.dir.join("sessions").display(),
        prefix = run.prefix,
        config = config.display(),
        port = run.port().display(),
        scenario = workspace().join(setup.scenario).display(),
        control_keys = setup.control_keys,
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
        let truths = self.recorder.finish();
        let log = self.launch.log();
        let report =
            std::fs::read_to_string(session(&self.run).join("report.json")).unwrap_or_default();
        Finished {
            code,
            truths,
            log,
            report,
            _run: self.run,
        }
    }
}

/// A trial that ended.
struct Finished {
    code: Option<i32>,
    truths: Vec<WorldTruth>,
    log: String,
    report: String,
    _run: Run,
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
    }
}

/// The run ended by itself with a grip: launch exit 0 on sim's announcement, the target held
/// in world truth within `limit_s` of sim time, the platform at rest at the grasp.
fn assert_gripped(f: &Finished, limit_s: f64) -> Outcome {
    let o = outcome(&f.truths);
    println!("{o:?}");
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
    assert!(
        f.report.contains("\"outcome\": \"success\""),
        "report.json: {}",
        f.report
    );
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
}

#[allow(dead_code)]
fn unused(_: &Path, _: Instant, _: &Watcher) {
    let _ = (
        alive(0),
        kill as fn(u32, i32),
        bearing_rad as fn(&WorldTruth) -> f64,
    );
}
