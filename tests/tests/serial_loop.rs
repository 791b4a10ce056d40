//! `bridge` ↔ `sim` over a real pseudo-terminal at 38400 baud, the test playing `control`:
//! commands drive the simulated robot as dead reckoning predicts, the joints converge under
//! both laws, both watchdogs stop the wheels, the bridge outlives a restarted sim, and garbage
//! on the line is counted and skipped. Every assertion is on world truth or on what the
//! processes publish.

mod common;

use std::time::{Duration, Instant};

use common::{Run, wait_until};
use momac_harness::monotonic_ns;
use momac_types::config::{RobotConfig, TimingConfig};
use momac_types::geometry::{DriveGeometry, Pose2};
use momac_types::msg::command::flags;
use momac_types::msg::telemetry::{node, watchdog};
use momac_types::msg::{
    ActuatorCommand, JointLaw, ProcessStats, RobotTelemetry, Stage, Trace, WorldTruth,
};

/// Control's period in these tests (timing.toml's default).
const PERIOD: Duration = Duration::from_millis(20);

/// The test as `control`: publishes commands, watches telemetry and world truth.
struct Control {
    process: momac_harness::Process,
    commands: momac_harness::Pub<ActuatorCommand>,
    telemetry: momac_harness::Sub<RobotTelemetry>,
    world: momac_harness::Sub<WorldTruth>,
    sequence: u32,
    last_telemetry: Option<RobotTelemetry>,
    last_world: Option<WorldTruth>,
}

impl Control {
    fn new(run: &Run) -> Self {
        let process = run.process("test-control");
        Self {
            commands: process.publisher().unwrap(),
            telemetry: process.subscriber().unwrap(),
            world: process.subscriber().unwrap(),
            process,
            sequence: 0,
            last_telemetry: None,
            last_world: None,
        }
    }

    fn send(&mut self, wheels_mm_s: [f64; 2], joints: Option<([u16; 2], JointLaw)>) {
        self.sequence += 1;
        let (joint_ref_counts, law, arm) = match joints {
            Some((j, law)) => (j, law, flags::ARM_ACTIVE),
            None => ([0, 0], JointLaw::PBias, 0),
        };
        // A trace as the pipeline would carry it: a frame "captured" 50 ms ago, the command
        // computed now; the bridge adds its stamp when the bytes are handed to the port.
        let now = monotonic_ns();
        let mut trace = Trace::for_frame(u64::from(self.sequence), now - 50_000_000);
        trace.stamp(Stage::Control, now);
        let cmd = ActuatorCommand {
            trace,
            sequence: self.sequence,
            flags: arm,
            wheel_rim_mm_s: wheels_mm_s,
            joint_ref_counts,
            servo_pulse_us: [1500, 1500, 1000],
            joint_law: law.code(),
            ..Default::default()
        };
        self.commands.publish(&cmd).unwrap();
    }

    fn poll(&mut self) {
        if let Some(t) = self.telemetry.latest() {
            self.last_telemetry = Some(t);
        }
        if let Some(w) = self.world.latest() {
            self.last_world = Some(w);
        }
    }

    /// Sends the same command every control period for `d`, collecting what comes back.
    fn hold(&mut self, d: Duration, wheels_mm_s: [f64; 2], joints: Option<([u16; 2], JointLaw)>) {
        let end = Instant::now() + d;
        while Instant::now() < end {
            self.send(wheels_mm_s, joints);
            let next = Instant::now() + PERIOD;
            while Instant::now() < next {
                self.poll();
                std::thread::sleep(Duration::from_millis(2));
            }
        }
    }

    /// Waits for the first telemetry frame: the link is up.
    fn wait_link_up(&mut self) -> RobotTelemetry {
        wait_until(Duration::from_secs(10), "telemetry from the bridge", || {
            self.poll();
            self.last_telemetry
        })
    }

    fn world_now(&mut self) -> WorldTruth {
        let t0 = monotonic_ns();
        wait_until(Duration::from_secs(2), "fresh world truth", || {
            self.poll();
            self.last_world.filter(|w| w.stamp_ns >= t0)
        })
    }
}

fn pose(w: &WorldTruth) -> Pose2 {
    Pose2 {
        x_mm: w.robot_pose[0],
        y_mm: w.robot_pose[1],
        theta_rad: w.robot_pose[2],
    }
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// Tolerance of the drive test: 5 % of the distance predicted, 3° of heading. The wheel PI
/// runs on back-EMF counts quantised by the ADC (≈ 0.8 mm/s a count), so the true rim speed
/// differs from the reference by a few counts.
#[test]
fn commanded_wheel_speeds_move_the_robot_as_dead_reckoning_predicts() {
    let run = Run::new("drive");
    let _sim = run.sim(&[]);
    let mut bridge = run.bridge("bridge", &[]);
    let mut c = Control::new(&run);
    c.hold(Duration::from_millis(200), [0.0, 0.0], None);
    c.wait_link_up();
    let drive: DriveGeometry = RobotConfig::default().drive();
    for (wheels, what) in [
        ([100.0, 100.0], "straight"),
        ([60.0, 140.0], "arc to the left"),
    ] {
        // Let the wheel loops settle, then compare 2 s of motion with the kinematic model.
        c.hold(Duration::from_millis(700), wheels, None);
        let w0 = c.world_now();
        c.hold(Duration::from_secs(2), wheels, None);
        let w1 = c.world_now();
        let dt_s = (w1.sim_time_ns - w0.sim_time_ns) as f64 * 1e-9;
        let predicted = drive.integrate(pose(&w0), wheels[0], wheels[1], dt_s);
        let travelled = ((w1.robot_pose[0] - w0.robot_pose[0]).powi(2)
            + (w1.robot_pose[1] - w0.robot_pose[1]).powi(2))
        .sqrt();
        let expected = ((predicted.x_mm - w0.robot_pose[0]).powi(2)
            + (predicted.y_mm - w0.robot_pose[1]).powi(2))
        .sqrt();
        let position_error = ((w1.robot_pose[0] - predicted.x_mm).powi(2)
            + (w1.robot_pose[1] - predicted.y_mm).powi(2))
        .sqrt();
        let heading_error = wrap(w1.robot_pose[2] - predicted.theta_rad).abs();
        println!(
            "{what}: travelled {travelled:.1} mm in {dt_s:.3} s, dead reckoning {expected:.1} mm; \
             position error {position_error:.1} mm, heading error {:.2}°",
            heading_error.to_degrees()
        );
        assert!(
            position_error < 0.05 * expected,
            "{what}: {position_error:.1} mm off of {expected:.1}"
        );
        assert!(
            heading_error < 3f64.to_radians(),
            "{what}: heading {:.2}° off",
            heading_error.to_degrees()
        );
    }
    c.hold(Duration::from_millis(100), [0.0, 0.0], None);
    // Telemetry carries the trace of the last command the robot acknowledged, stamped by the
    // bridge after control: the end-to-end chain reaches the wire.
    let t = c.last_telemetry.expect("telemetry");
    let control = t.trace.at(Stage::Control).expect("control stamp");
    let on_wire = t.trace.at(Stage::Bridge).expect("bridge stamp");
    assert!(t.trace.frame_seq > 0 && on_wire >= control, "{:?}", t.trace);
    let e2e = t.trace.end_to_end_ns().unwrap();
    assert!(
        (50_000_000..100_000_000).contains(&e2e),
        "capture → wire {e2e} ns"
    );
    assert_eq!(bridge.terminate(), Some(0), "bridge exits 0 on SIGTERM");
    let log = std::fs::read_to_string(&bridge.log).unwrap();
    let summary = log
        .lines()
        .filter(|l| {
            l.contains("round trip") || l.contains("on the wire") || l.contains("end to end")
        })
        .collect::<Vec<_>>();
    println!("{}", summary.join("\n"));
    assert!(
        summary
            .iter()
            .any(|l| l.contains("command → ack round trip: n ")),
        "the bridge measured the ack round trip:\n{log}"
    );
    for measure in momac_types::msg::END_TO_END {
        assert!(
            summary
                .iter()
                .any(|l| l.contains(&format!("{}: n ", measure.label))),
            "the bridge measured capture → wire ({}):\n{log}",
            measure.label
        );
    }
}

fn settle_time(samples: &[(f64, i16, i16)], tolerance: i16) -> Option<f64> {
    // The first instant after which |ref − measured| stays within the tolerance.
    let mut settled_at = None;
    for &(t, r, m) in samples {
        if (r - m).abs() <= tolerance {
            settled_at.get_or_insert(t);
        } else {
            settled_at = None;
        }
    }
    settled_at
}

/// Steps both links by +40 counts under each law and records the node telemetry: both laws
/// converge to ≤ 2 counts, and P + bias settles faster than PI (thesis fig 7.20 vs 7.15).
#[test]
fn joint_references_converge_under_pi_and_p_bias_and_p_bias_settles_faster() {
    let run = Run::new("joints");
    // The default scenario starts stowed (link 1 vertical), outside the range the bias lines
    // were identified on (fig 7.17–7.18); start inside it: link 1 at 320 counts (8.65°), link 2
    // at 550 (−51.4°), eq 6.10–6.11.
    let scenario = run.dir.join("joints.toml");
    let text = std::fs::read_to_string(
        common::workspace().join("config/scenarios/static-1500-ahead.toml"),
    )
    .unwrap()
    .replace(
        "arm_start_deg = [90.0, -135.0]",
        "arm_start_deg = [8.65, -51.4]",
    );
    assert!(
        text.contains("[8.65, -51.4]"),
        "the scenario's arm start line changed"
    );
    std::fs::write(&scenario, text).unwrap();
    let _sim = run.sim(&["--scenario", scenario.to_str().unwrap()]);
    let _bridge = run.bridge("bridge", &[]);
    let mut c = Control::new(&run);
    c.hold(Duration::from_millis(200), [0.0, 0.0], None);
    let first = c.wait_link_up();
    let start = [
        first.nodes[node::LINK1].measured_counts,
        first.nodes[node::LINK2].measured_counts,
    ];
    let mut settle = Vec::new();
    let home = [start[0] as u16, start[1] as u16];
    let target = [(start[0] + 40) as u16, (start[1] + 40) as u16];
    for law in [JointLaw::Pi, JointLaw::PBias] {
        // From the start pose, at rest, the same step under each law.
        c.hold(Duration::from_secs(3), [0.0, 0.0], Some((home, law)));
        let mut samples: [Vec<(f64, i16, i16)>; 2] = [Vec::new(), Vec::new()];
        let t0 = Instant::now();
        let end = t0 + Duration::from_secs(6);
        let mut seen = 0;
        while Instant::now() < end {
            c.send([0.0, 0.0], Some((target, law)));
            let next = Instant::now() + PERIOD;
            while Instant::now() < next {
                c.poll();
                if let Some(t) = c.last_telemetry
                    && t.telemetry_sequence != seen
                {
                    seen = t.telemetry_sequence;
                    for (i, n) in [node::LINK1, node::LINK2].into_iter().enumerate() {
                        let s = t.nodes[n];
                        if s.reference_counts == target[i] as i16 {
                            samples[i].push((
                                t0.elapsed().as_secs_f64(),
                                s.reference_counts,
                                s.measured_counts,
                            ));
                        }
                    }
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        for (i, s) in samples.iter().enumerate() {
            // Steady state: every telemetry frame of the last second of the window.
            let end_s = s.last().expect("telemetry during the step").0;
            let tail: Vec<i16> = s
                .iter()
                .filter(|x| x.0 > end_s - 1.0)
                .map(|x| x.1 - x.2)
                .collect();
            let err = tail
                .iter()
                .map(|e| e.abs())
                .max()
                .expect("frames in the last second");
            let t = settle_time(s, 2);
            println!(
                "{law:?} link {}: largest error over the last second {err} counts ({} frames), settled (±2 counts) after {t:?} s",
                i + 1,
                tail.len()
            );
            assert!(
                err <= 2,
                "{law:?} link {}: steady error up to {err} counts",
                i + 1
            );
            settle.push((law, i, t.expect("settles within the window")));
        }
    }
    for link in 0..2 {
        let pi = settle
            .iter()
            .find(|s| s.0 == JointLaw::Pi && s.1 == link)
            .unwrap()
            .2;
        let pb = settle
            .iter()
            .find(|s| s.0 == JointLaw::PBias && s.1 == link)
            .unwrap()
            .2;
        assert!(
            pb < pi,
            "link {}: P + bias settled in {pb:.2} s, PI in {pi:.2} s",
            link + 1
        );
    }
}

/// No fresh command for `command_timeout` (3 control periods): the bridge sends Stop and says
/// so in its log and in telemetry; the robot stops.
#[test]
fn the_bridge_watchdog_stops_the_wheels_when_commands_stop() {
    let run = Run::new("bridgewd");
    let _sim = run.sim(&[]);
    let bridge = run.bridge("bridge", &[]);
    let mut c = Control::new(&run);
    c.hold(Duration::from_millis(200), [0.0, 0.0], None);
    c.wait_link_up();
    c.hold(Duration::from_secs(1), [150.0, 150.0], None);
    let moving = c.world_now();
    assert!(
        moving.wheel_rad_s[0] > 2.0,
        "driving at 150 mm/s: {:?}",
        moving.wheel_rad_s
    );
    // Control goes quiet.
    let quiet = Instant::now();
    let flagged = wait_until(
        Duration::from_secs(2),
        "telemetry with the bridge's Stop",
        || {
            c.poll();
            c.last_telemetry
                .filter(|t| t.watchdog & watchdog::BRIDGE_STOP != 0)
                .map(|_| quiet.elapsed())
        },
    );
    // The flag is the bridge's; the robot obeys once the Stop frame has crossed the line.
    let obeyed = wait_until(
        Duration::from_secs(1),
        "the robot's wheel references at 0",
        || {
            c.poll();
            c.last_telemetry
                .filter(|t| {
                    t.nodes[node::LEFT_WHEEL].reference_counts == 0
                        && t.nodes[node::RIGHT_WHEEL].reference_counts == 0
                })
                .map(|_| quiet.elapsed())
        },
    );
    let timeout = TimingConfig::default().command_timeout();
    println!(
        "Stop flagged {flagged:?} and obeyed {obeyed:?} after the last command (the last one was sent up to 20 ms before; timeout {timeout:?})"
    );
    assert!(obeyed < timeout + Duration::from_millis(150), "{obeyed:?}");
    bridge.wait_for_log("sent Stop", Duration::from_secs(1));
    std::thread::sleep(Duration::from_millis(1500));
    let w = c.world_now();
    assert!(
        w.wheel_rad_s.iter().all(|v| v.abs() < 0.05),
        "wheels still turning: {:?}",
        w.wheel_rad_s
    );
    let before = c.world_now();
    std::thread::sleep(Duration::from_millis(500));
    let after = c.world_now();
    let crept = (after.robot_pose[0] - before.robot_pose[0])
        .hypot(after.robot_pose[1] - before.robot_pose[1]);
    assert!(crept < 1.0, "robot crept {crept:.2} mm while stopped");
}

/// The bridge dies (SIGKILL) while the robot drives: the firmware's own watchdog stops the
/// wheels once the line has been silent for 250 ms.
#[test]
fn the_firmware_watchdog_stops_the_wheels_when_the_bridge_dies() {
    let run = Run::new("fwwd");
    let sim = run.sim(&[]);
    let mut bridge = run.bridge("bridge", &[]);
    let mut c = Control::new(&run);
    c.hold(Duration::from_millis(200), [0.0, 0.0], None);
    c.wait_link_up();
    c.hold(Duration::from_secs(1), [150.0, 150.0], None);
    bridge.kill();
    let killed = Instant::now();
    // Control keeps commanding: only the firmware can stop the robot now.
    let stopped_after = wait_until(
        Duration::from_secs(3),
        "wheels at rest in world truth",
        || {
            c.send([150.0, 150.0], None);
            c.poll();
            c.last_world
                .filter(|w| w.wheel_rad_s.iter().all(|v| v.abs() < 0.05))
                .map(|_| killed.elapsed())
        },
    );
    println!("wheels at rest {stopped_after:?} after the bridge was killed (watchdog 250 ms)");
    assert!(
        stopped_after > Duration::from_millis(200),
        "stopped before the watchdog could fire"
    );
    sim.wait_for_log("firmware watchdog", Duration::from_secs(1));
    // A new bridge (launch would restart it) finds a robot that forgot the old session and
    // left no stale telemetry in the port: it handshakes and drives again.
    std::thread::sleep(Duration::from_millis(300));
    let _bridge2 = run.bridge("bridge2", &[]);
    c.last_telemetry = None;
    c.hold(Duration::from_millis(100), [0.0, 0.0], None);
    c.wait_link_up();
    c.hold(Duration::from_secs(1), [100.0, 100.0], None);
    let w = c.world_now();
    assert!(
        w.wheel_rad_s[0] > 1.0,
        "driving again after the new bridge: {:?}",
        w.wheel_rad_s
    );
}

/// The sim is killed and restarted (a robot reset, an unplugged cable): the bridge logs once,
/// retries with backoff, and resumes — same pid, telemetry flowing, commands obeyed.
#[test]
fn the_bridge_survives_the_sim_being_killed_and_restarted() {
    let run = Run::new("restart");
    let mut sim = run.sim(&[]);
    let mut bridge = run.bridge("bridge", &[]);
    let pid = bridge.pid();
    let mut c = Control::new(&run);
    c.hold(Duration::from_millis(200), [0.0, 0.0], None);
    c.wait_link_up();
    sim.kill();
    bridge.wait_for_log("lost the port", Duration::from_secs(2));
    // While the robot is away the bridge sleeps: a second of outage is a handful of attempts.
    c.hold(Duration::from_secs(1), [100.0, 100.0], None);
    assert!(
        bridge.is_running(),
        "bridge exited when the port vanished:\n{}",
        bridge.log_text()
    );
    let _sim2 = run.sim(&[]);
    c.last_telemetry = None;
    c.hold(Duration::from_millis(100), [0.0, 0.0], None);
    let back = Instant::now();
    c.wait_link_up();
    println!(
        "telemetry back {:?} after the sim restarted",
        back.elapsed()
    );
    c.hold(Duration::from_secs(1), [100.0, 100.0], None);
    let w = c.world_now();
    assert!(
        w.wheel_rad_s[0] > 1.0,
        "the new robot obeys commands: {:?}",
        w.wheel_rad_s
    );
    assert_eq!(bridge.pid(), pid);
    let log = bridge.log_text();
    assert_eq!(
        log.matches("lost the port").count(),
        1,
        "logged once:\n{log}"
    );
    assert!(log.contains("robot up"), "{log}");
    let stats = wait_until(Duration::from_secs(2), "bridge stats", || {
        let sub = c.process.subscriber::<ProcessStats>().ok()?;
        std::thread::sleep(Duration::from_millis(300));
        let mut found = None;
        sub.drain(|s| {
            if s.process.as_str() == "bridge" {
                found = Some(*s);
            }
        });
        found
    });
    assert!(stats.errors >= 1, "the loss is counted: {stats:?}");
}

/// World truth (for the camera renderer and the recorder) comes at `sim.toml`'s 200 Hz — at
/// least the 100 Hz — with the scenario's target and a finite robot state.
#[test]
fn world_truth_is_published_at_200_hz() {
    let run = Run::new("truth");
    let _sim = run.sim(&[]);
    let watcher = run.process("test-truth");
    let world = watcher.subscriber::<WorldTruth>().unwrap();
    // Connect, then count over two seconds (the queue holds 8: drain every 2 ms).
    wait_until(Duration::from_secs(5), "first world truth", || {
        world.latest()
    });
    let start = Instant::now();
    let mut stamps = Vec::new();
    while start.elapsed() < Duration::from_secs(2) {
        world.drain(|w| stamps.push((w.stamp_ns, *w)));
        std::thread::sleep(Duration::from_millis(2));
    }
    let span_s = (stamps.last().unwrap().0 - stamps[0].0) as f64 * 1e-9;
    let rate = (stamps.len() - 1) as f64 / span_s;
    println!(
        "world truth at {rate:.1} Hz ({} messages over {span_s:.2} s)",
        stamps.len()
    );
    assert!(rate > 150.0, "{rate:.1} Hz");
    let w = stamps.last().unwrap().1;
    // static-1500-ahead: the LED on its stand 150 mm above the floor, not held.
    assert!(
        (w.target_world_mm[2] - 150.0).abs() < 1e-9,
        "{:?}",
        w.target_world_mm
    );
    assert!(!w.is_grasped());
    assert!(
        w.robot_pose
            .iter()
            .chain(&w.joint_rad)
            .chain(&w.gripper_world_mm)
            .all(|v| v.is_finite())
    );
}
