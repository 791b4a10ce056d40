//! The operator's stop and resume, end to end: `momac stop` and `momac resume` against `sim` and
//! `bridge` over a real pty, the test playing `control` (commands that keep driving the
//! wheels); and once through `launch` with the whole closed loop, which must still grip.
//! Every claim about the robot is checked on `sim/world` — world truth, not telemetry.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::machine::alone;
use common::stopping::{assert_stopped_in_time, at_rest, braking, platform_speed_mm_s};
use common::{Launch, Proc, Run, Watcher, alive, kill, launch_files, session, workspace};
use momac_bridge::hold::HOLD_FILE;
use momac_harness::{Pub, Sub, monotonic_ns};
use momac_types::msg::telemetry::watchdog;
use momac_types::msg::{
    ActuatorCommand, OperatorAction, OperatorRequest, RequestSource, RobotTelemetry, Stage, Trace,
    WorldTruth,
};

/// Control's period in these tests (timing.toml's default).
const PERIOD: Duration = Duration::from_millis(20);

/// The rim speed the test's "control" keeps commanding, mm/s (3 rad/s on 50 mm wheels).
const DRIVE_MM_S: f64 = 150.0;

/// `momac stop|resume` in the run's prefix and root; its stdout and stderr in files.
fn momac(run: &Run, what: &str, extra: &[&str]) -> (Child, PathBuf, PathBuf) {
    let out = run.dir.join(format!("momac-{what}.stdout"));
    let err = run.dir.join(format!("momac-{what}.stderr"));
    let child = Command::new(common::binary("momac"))
        .current_dir(workspace())
        .arg(what)
        .args(["--iox-prefix", &run.prefix])
        .arg("--iox-root")
        .arg(&run.iox_root)
        .args(extra)
        .env_remove("MOMAC_SESSION")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out).unwrap())
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .expect("starting momac");
    (child, out, err)
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// The test as `control`, and as a watcher of world truth, telemetry and operator requests.
struct Control {
    commands: Pub<ActuatorCommand>,
    world: Sub<WorldTruth>,
    telemetry: Sub<RobotTelemetry>,
    requests: Sub<OperatorRequest>,
    sequence: u32,
    truths: Vec<WorldTruth>,
    telemetries: Vec<RobotTelemetry>,
    seen_requests: Vec<OperatorRequest>,
    /// Last: the ports go before their node.
    _process: momac_harness::Process,
}

impl Control {
    fn new(run: &Run) -> Self {
        let process = run.process("test-control");
        Self {
            commands: process.publisher().unwrap(),
            world: process.subscriber().unwrap(),
            telemetry: process.subscriber().unwrap(),
            requests: process.subscriber().unwrap(),
            _process: process,
            sequence: 0,
            truths: Vec::new(),
            telemetries: Vec::new(),
            seen_requests: Vec::new(),
        }
    }

    fn send(&mut self, rim_mm_s: f64) {
        self.sequence += 1;
        let now = monotonic_ns();
        let mut trace = Trace::for_frame(u64::from(self.sequence), now - 50_000_000);
        trace.stamp(Stage::Control, now);
        let cmd = ActuatorCommand {
            trace,
            sequence: self.sequence,
            wheel_rim_mm_s: [rim_mm_s; 2],
            servo_pulse_us: [1500, 1500, 1000],
            ..Default::default()
        };
        self.commands.publish(&cmd).unwrap();
    }

    fn poll(&mut self) {
        self.world.drain(|w| self.truths.push(*w));
        self.telemetry.drain(|t| self.telemetries.push(*t));
        self.requests.drain(|r| self.seen_requests.push(*r));
    }

    /// Commands `rim_mm_s` every control period until `until` says stop (checked every 2 ms).
    fn drive_until(
        &mut self,
        rim_mm_s: f64,
        timeout: Duration,
        mut until: impl FnMut(&mut Self) -> bool,
    ) {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            self.send(rim_mm_s);
            let next = Instant::now() + PERIOD;
            while Instant::now() < next {
                self.poll();
                if until(self) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        panic!("still driving after {timeout:?}");
    }

    fn drive_for(&mut self, rim_mm_s: f64, d: Duration) {
        let end = Instant::now() + d;
        self.drive_until(rim_mm_s, d + Duration::from_secs(1), |_| {
            Instant::now() >= end
        });
    }

    /// Keeps driving while `child` runs; its exit code.
    fn drive_while_running(&mut self, child: &mut Child) -> Option<i32> {
        let mut code = None;
        self.drive_until(DRIVE_MM_S, Duration::from_secs(10), |_| {
            match child.try_wait().unwrap() {
                Some(status) => {
                    code = status.code();
                    true
                }
                None => false,
            }
        });
        code
    }

    /// The operator request the test saw with `action`, newest first.
    fn request(&self, action: OperatorAction) -> OperatorRequest {
        *self
            .seen_requests
            .iter()
            .rev()
            .find(|r| r.action() == Some(action))
            .unwrap_or_else(|| panic!("no {action:?} request seen: {:?}", self.seen_requests))
    }
}

/// Starts sim and a bridge with a session folder, and drives until the wheels turn.
fn driving(tag: &str) -> (Run, Proc, Proc, Control, PathBuf) {
    let run = Run::new(tag);
    let session = run.dir.join("session");
    std::fs::create_dir_all(&session).unwrap();
    let sim = run.sim(&[]);
    let bridge = run.bridge("bridge", &["--session", session.to_str().unwrap()]);
    let mut c = Control::new(&run);
    // Near its speed (2.8 rad/s of 50 mm wheels is 140 mm/s of the 150 commanded) before
    // anyone stops it: what the braking figures are measured from.
    c.drive_until(DRIVE_MM_S, Duration::from_secs(15), |c| {
        c.truths
            .last()
            .is_some_and(|w| w.wheel_rad_s.iter().all(|v| *v > 2.8))
    });
    (run, sim, bridge, c, session)
}

/// `momac stop` (control keeps driving meanwhile): it exits 0 with the acknowledgement; the
/// request it sent.
fn operator_stop(run: &Run, c: &mut Control) -> OperatorRequest {
    let (mut child, out, err) = momac(run, "stop", &[]);
    let code = c.drive_while_running(&mut child);
    assert_eq!(code, Some(0), "momac stop:\n{}{}", read(&out), read(&err));
    let said = read(&out);
    println!("momac stop: {}", said.trim());
    assert!(
        said.starts_with("bridge holds the robot stopped (telemetry ")
            && said.contains(" after the request)"),
        "{said}"
    );
    let req = c.request(OperatorAction::Stop);
    assert_eq!(req.source(), Some(RequestSource::Terminal));
    req
}

/// `momac resume`: exits 0 with the acknowledgement.
fn operator_resume(run: &Run, c: &mut Control) {
    let (mut child, out, err) = momac(run, "resume", &[]);
    let code = c.drive_while_running(&mut child);
    assert_eq!(code, Some(0), "momac resume:\n{}{}", read(&out), read(&err));
    let said = read(&out);
    println!("momac resume: {}", said.trim());
    assert!(
        said.starts_with("bridge lets control drive the robot again (telemetry "),
        "{said}"
    );
}

fn crept_mm(a: &WorldTruth, b: &WorldTruth) -> f64 {
    (b.robot_pose[0] - a.robot_pose[0]).hypot(b.robot_pose[1] - a.robot_pose[1])
}

/// `momac stop` while control drives at 150 mm/s: in world truth the wheels are at rest within
/// 100 ms plus one Stop frame of the request, and stay there while control keeps commanding;
/// the session records the hold; `momac resume` and the wheels turn again.
#[test]
fn momac_stop_brings_the_wheels_to_rest_and_resume_drives_again() {
    // A figure made of timing: not beside this binary's closed loop.
    let _alone = alone();
    let (run, _sim, bridge, mut c, session) = driving("opstop");
    let req = operator_stop(&run, &mut c);
    // Control keeps driving for a second: nothing moves.
    c.drive_for(DRIVE_MM_S, Duration::from_secs(1));
    let b = assert_stopped_in_time(&c.truths, req.stamp_ns);
    // Moving when stopped (control's commands can lapse for a tick on a loaded machine, and
    // the platform slows a little: the figure is the braking, not the speed).
    assert!(b.speed_mm_s > 0.5 * DRIVE_MM_S, "{b:?}");
    let held: Vec<&RobotTelemetry> = c
        .telemetries
        .iter()
        .filter(|t| t.received_ns > req.stamp_ns + 30_000_000)
        .collect();
    assert!(
        held.len() > 20 && held.iter().all(|t| t.is_operator_hold()),
        "telemetry flags the hold throughout"
    );
    assert!(
        held.iter()
            .all(|t| t.watchdog & watchdog::FIRMWARE_TRIPPED == 0),
        "the hold's Stops keep the firmware's watchdog fed"
    );
    assert!(
        held.iter()
            .all(|t| t.nodes[0].reference_counts == 0 && t.nodes[1].reference_counts == 0),
        "the robot's wheel references stay 0 while control commands 150 mm/s"
    );
    let file = read(&session.join(HOLD_FILE));
    assert!(file.starts_with("stop "), "{file}");
    bridge.wait_for_log("control's commands are ignored", Duration::from_secs(1));
    let log = bridge.log_text();
    assert_eq!(
        log.matches("ignored (counted)").count(),
        1,
        "logged once per hold:\n{log}"
    );
    let hold = log
        .split("robot stopped; control's commands ignored until a Resume")
        .nth(1)
        .unwrap_or_else(|| panic!("bridge logged the hold:\n{log}"));
    assert!(
        !hold.contains("sent Stop"),
        "the bridge's watchdog rests during the hold:\n{log}"
    );

    operator_resume(&run, &mut c);
    let resumed = monotonic_ns();
    c.drive_until(DRIVE_MM_S, Duration::from_secs(3), |c| {
        c.truths
            .last()
            .is_some_and(|w| w.stamp_ns > resumed && w.wheel_rad_s.iter().all(|v| *v > 2.5))
    });
    assert!(read(&session.join(HOLD_FILE)).starts_with("resume "));
    bridge.wait_for_log("released after", Duration::from_secs(1));
}

/// The bridge is killed (SIGKILL) while the operator holds the robot and started again on the
/// same session, as launch would: the new bridge holds the robot from its first session on —
/// it stays at rest while control keeps commanding — until `momac resume`.
#[test]
fn the_hold_survives_a_bridge_killed_and_restarted() {
    let (run, _sim, mut bridge, mut c, session) = driving("oprestart");
    let req = operator_stop(&run, &mut c);
    c.drive_for(DRIVE_MM_S, Duration::from_millis(300));
    let rest_ns = req.stamp_ns + braking(&c.truths, req.stamp_ns).at_rest.as_nanos() as u64;
    bridge.kill();
    // Longer than the firmware's watchdog (250 ms): the robot forgets the old session.
    c.drive_for(DRIVE_MM_S, Duration::from_millis(400));
    let bridge2 = run.bridge("bridge2", &["--session", session.to_str().unwrap()]);
    let pid = bridge2.pid();
    bridge2.wait_for_log("the operator's hold is in force", Duration::from_secs(1));
    c.drive_until(DRIVE_MM_S, Duration::from_secs(10), |c| {
        c.telemetries
            .iter()
            .filter(|t| t.trace.publisher_pid == pid)
            .count()
            > 50
    });
    let new: Vec<&RobotTelemetry> = c
        .telemetries
        .iter()
        .filter(|t| t.trace.publisher_pid == pid)
        .collect();
    assert!(
        new.iter().all(|t| t.is_operator_hold()),
        "the new bridge's telemetry flags the hold"
    );
    let since_stop: Vec<WorldTruth> = c
        .truths
        .iter()
        .filter(|w| w.stamp_ns >= rest_ns)
        .copied()
        .collect();
    assert!(
        since_stop.iter().all(at_rest),
        "the wheels moved during the hold: {:?}",
        since_stop
            .iter()
            .find(|w| !at_rest(w))
            .map(|w| w.wheel_rad_s)
    );
    let crept = crept_mm(&since_stop[0], since_stop.last().unwrap());
    assert!(crept < 1.0, "the robot crept {crept:.2} mm while held");
    println!(
        "held through the restart: {} world-truth samples at rest over {:.1} s",
        since_stop.len(),
        (since_stop.last().unwrap().stamp_ns - since_stop[0].stamp_ns) as f64 * 1e-9
    );

    operator_resume(&run, &mut c);
    let resumed = monotonic_ns();
    c.drive_until(DRIVE_MM_S, Duration::from_secs(3), |c| {
        c.truths
            .last()
            .is_some_and(|w| w.stamp_ns > resumed && w.wheel_rad_s.iter().all(|v| *v > 2.5))
    });
}

/// Without a run in its prefix, `momac stop` says so and exits 1 after its timeout.
#[test]
fn momac_stop_without_a_run_says_so() {
    let run = Run::new("opnorun");
    let started = Instant::now();
    let (mut child, out, err) = momac(&run, "stop", &["--timeout", "0.3"]);
    let status = child.wait().unwrap();
    let waited = started.elapsed();
    let said = read(&err);
    assert_eq!(status.code(), Some(1), "{}{said}", read(&out));
    assert!(
        said.contains(&format!(
            "no telemetry from bridge within 0.3 s: is a run going with --iox-prefix {}?",
            run.prefix
        )),
        "{said}"
    );
    assert!(waited >= Duration::from_millis(300), "{waited:?}");
    // A bad timeout is a usage error.
    let (mut child, _, err) = momac(&run, "resume", &["--timeout", "0"]);
    assert_eq!(child.wait().unwrap().code(), Some(2), "{}", read(&err));
}

/// The closed loop through launch, its pipeline on the run's pty.
fn pipeline_launch_file(run: &Run) -> PathBuf {
    launch_files::launch_file(
        run,
        "operator",
        &launch_files::closed_loop(run, &launch_files::static_scenario()),
    )
}

/// The test as a watcher of world truth and the operator's requests in a launched run.
struct Observer {
    process: momac_harness::Process,
    world: Sub<WorldTruth>,
    requests: Sub<OperatorRequest>,
    truths: Vec<WorldTruth>,
    seen_requests: Vec<OperatorRequest>,
}

impl Observer {
    fn new(run: &Run) -> Self {
        let process = run.process("test-operator");
        Self {
            world: process.subscriber().unwrap(),
            requests: process.subscriber().unwrap(),
            process,
            truths: Vec::with_capacity(20_000),
            seen_requests: Vec::new(),
        }
    }

    /// Collects world truth and requests until `until` holds (checked every 2 ms).
    fn watch_until(&mut self, timeout: Duration, what: &str, mut until: impl FnMut(&Self) -> bool) {
        let end = Instant::now() + timeout;
        loop {
            self.world.drain(|w| self.truths.push(*w));
            self.requests.drain(|r| self.seen_requests.push(*r));
            if until(self) {
                return;
            }
            assert!(
                Instant::now() < end,
                "timed out after {timeout:?} waiting for {what}"
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    fn watch_for(&mut self, d: Duration) {
        let end = Instant::now() + d;
        self.watch_until(d + Duration::from_secs(1), "time to pass", |_| {
            Instant::now() >= end
        });
    }

    /// `momac what` while watching; its stdout (it must exit 0).
    fn momac(&mut self, run: &Run, what: &str) -> String {
        let (mut child, out, err) = momac(run, what, &[]);
        let mut code = None;
        self.watch_until(Duration::from_secs(10), "momac", |_| {
            code = child.try_wait().unwrap().map(|s| s.code());
            code.is_some()
        });
        assert_eq!(
            code,
            Some(Some(0)),
            "momac {what}:\n{}{}",
            read(&out),
            read(&err)
        );
        let said = read(&out);
        println!("momac {what}: {}", said.trim());
        said
    }

    fn request(&self, action: OperatorAction) -> OperatorRequest {
        *self
            .seen_requests
            .iter()
            .rev()
            .find(|r| r.action() == Some(action))
            .unwrap_or_else(|| panic!("no {action:?} request seen"))
    }

    fn close(self) -> Vec<WorldTruth> {
        drop((self.world, self.requests));
        self.process.shutdown();
        self.truths
    }
}

/// The whole closed loop under launch: stopped by `momac stop` while it approaches the LED, the
/// platform comes to rest in time and stays there while control keeps commanding — through a
/// kill -9 of bridge, which launch restarts on the same session — and after `momac resume`
/// the run goes on and grips.
#[test]
fn the_closed_loop_stopped_mid_approach_holds_through_a_bridge_restart_and_grips_after_resume() {
    let run = Run::new("opcl");
    let file = pipeline_launch_file(&run);
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    let watcher = Watcher::new(&run, &launch);
    let mut o = Observer::new(&run);
    o.watch_until(Duration::from_secs(40), "the platform approaching", |o| {
        o.truths
            .last()
            .is_some_and(|w| platform_speed_mm_s(w) > 40.0)
    });
    let said = o.momac(&run, "stop");
    assert!(said.starts_with("bridge holds the robot stopped"), "{said}");
    let stop = o.request(OperatorAction::Stop);
    o.watch_for(Duration::from_secs(1));
    let b = assert_stopped_in_time(&o.truths, stop.stamp_ns);
    assert!(b.speed_mm_s > 40.0, "{b:?}");

    let old = watcher.ready_pid("bridge");
    kill(old, libc::SIGKILL);
    let new = watcher
        .wait("bridge", Duration::from_secs(15), |hb| {
            hb.ready != 0 && hb.pid != old
        })
        .pid;
    assert!(!alive(old));
    watcher.close();
    o.watch_for(Duration::from_secs(1));
    let rest_ns = stop.stamp_ns + b.at_rest.as_nanos() as u64;
    let held: Vec<&WorldTruth> = o.truths.iter().filter(|w| w.stamp_ns >= rest_ns).collect();
    assert!(
        held.iter().all(|w| at_rest(w)),
        "the platform moved during the hold: {:?}",
        held.iter().find(|w| !at_rest(w)).map(|w| w.wheel_rad_s)
    );
    let crept = crept_mm(held[0], held.last().unwrap());
    assert!(crept < 1.0, "the platform crept {crept:.2} mm while held");
    println!(
        "held {:.1} s through bridge's restart (pid {old} → {new})",
        (held.last().unwrap().stamp_ns - held[0].stamp_ns) as f64 * 1e-9
    );

    let said = o.momac(&run, "resume");
    assert!(
        said.starts_with("bridge lets control drive the robot again"),
        "{said}"
    );
    let resume = o.request(OperatorAction::Resume);
    o.watch_until(Duration::from_secs(90), "the run to end", |_| {
        !launch.proc.is_running()
    });
    let code = launch.wait(Duration::from_secs(1));
    let truths = o.close();
    let session = session(&run);
    let bridge_log = read(&session.join("logs/bridge.log"));
    assert_eq!(
        code,
        Some(0),
        "launch:\n{}\nbridge:\n{bridge_log}",
        launch.log()
    );
    assert!(
        launch
            .log()
            .contains("sim announced the run is done: success"),
        "{}",
        launch.log()
    );
    let moved = truths
        .iter()
        .find(|w| w.stamp_ns > resume.stamp_ns && !at_rest(w))
        .expect("the platform moved again after the Resume");
    let grasped = truths
        .iter()
        .find(|w| w.is_grasped())
        .expect("gripped (world truth)");
    assert!(
        grasped.stamp_ns > resume.stamp_ns,
        "gripped before the Resume"
    );
    println!(
        "moving {:.0} ms after the Resume; gripped {:.1} s after it",
        (moved.stamp_ns - resume.stamp_ns) as f64 / 1e6,
        (grasped.stamp_ns - resume.stamp_ns) as f64 * 1e-9
    );
    // The restarted bridge read the hold from the session and said so; the file ends free.
    assert!(
        bridge_log.contains("the operator's hold is in force"),
        "{bridge_log}"
    );
    assert!(read(&session.join(HOLD_FILE)).starts_with("resume "));
}
