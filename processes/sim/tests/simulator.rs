//! The simulated robot as the `sim` process runs it, fed bytes and time as the process would
//! feed them: the line's pace, the firmware watchdog, the run's outcome — no pty, no clock.

use std::path::Path;
use std::time::Duration;

use momac_protocol::{
    Command, Decoder, FromRobot, MAX_FRAME_BYTES, PROTOCOL_VERSION, Packet, ToRobot, encode,
};
use momac_sim::body::BodyParams;
use momac_sim::main_controller::FirmwareConfig;
use momac_sim::scenario::{Scenario, parse_scenario};
use momac_sim::simulator::{GRIP_HOLD, PHYSICS_TICK, SimEvent, Simulator};
use momac_types::config::{ControllerConfig, RobotConfig};
use momac_types::msg::{OutcomeReason, RunOutcome};

const MS: u64 = 1_000_000;
const BAUD: u32 = 38_400;

/// A ball right at the wrist of a robot at the origin, arm straight out.
fn scenario(time_limit_s: f64) -> Scenario {
    let text = format!(
        r#"
name = "at-the-wrist"
description = "A ball right at the wrist."
time_limit_s = {time_limit_s}
distractors = []
[robot]
start = {{ x_mm = 0.0, y_mm = 0.0, heading_deg = 0.0 }}
arm_start_deg = [0.0, 0.0]
[target]
shape = "sphere"
position_mm = [700.0, 0.0, 250.0]
radius_mm = 10.0
[motion]
kind = "static"
[grasp]
tolerance_mm = 100.0
closed_below_rad = 0.1
pitch_deg = 0.0
pitch_tolerance_deg = 180.0
"#
    );
    parse_scenario(&text, Path::new("at-the-wrist.toml")).unwrap_or_else(|e| panic!("{e}"))
}

fn firmware() -> FirmwareConfig {
    FirmwareConfig {
        telemetry_period: Duration::from_millis(20),
        watchdog: Duration::from_millis(250),
    }
}

fn simulator(time_limit_s: f64) -> Simulator {
    let mut sim = Simulator::new(
        &BodyParams::default(),
        &RobotConfig::default(),
        &ControllerConfig::default(),
        &scenario(time_limit_s),
        firmware(),
        BAUD,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    sim.start(0);
    sim
}

fn to_robot(seq: u16, msg: ToRobot) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_BYTES];
    let n = encode(&Packet { seq, msg }, &mut buf);
    buf[..n].to_vec()
}

fn events(sim: &mut Simulator) -> Vec<SimEvent> {
    std::iter::from_fn(|| sim.poll_event()).collect()
}

/// Runs the simulator as the process does, one physics tick at a time, from `from_ns` for
/// `for_ns`: every event, and every packet that reached the PC.
fn run(sim: &mut Simulator, from_ns: u64, for_ns: u64) -> (Vec<SimEvent>, Vec<FromRobot>) {
    let tick = PHYSICS_TICK.as_nanos() as u64;
    let mut decoder = Decoder::<FromRobot>::new();
    let (mut ev, mut packets) = (Vec::new(), Vec::new());
    let mut now = from_ns;
    while now < from_ns + for_ns {
        now += tick;
        sim.step_physics(now);
        sim.serve_line(now);
        ev.extend(events(sim));
        for &b in sim.to_pc() {
            if let Some(Ok(p)) = decoder.push(b) {
                packets.push(p.msg);
            }
        }
    }
    (ev, packets)
}

#[test]
fn bytes_cross_the_line_at_its_pace_both_ways() {
    let mut sim = simulator(60.0);
    let hello = to_robot(
        1,
        ToRobot::Hello {
            version: PROTOCOL_VERSION,
        },
    );
    sim.from_pc(&hello, MS);
    let byte_ns = 1e9 * 10.0 / f64::from(BAUD);
    let arrives = MS + (hello.len() as f64 * byte_ns) as u64;
    // The firmware's wake is when the Hello has crossed the line, not the next physics tick.
    let wake = sim.next_line_wake_ns().expect("a frame is crossing");
    assert!(
        wake.abs_diff(arrives) <= hello.len() as u64,
        "{wake} vs {arrives}"
    );
    sim.serve_line(wake - 1_000);
    assert!(sim.to_pc().is_empty());
    sim.serve_line(wake);
    assert!(sim.to_pc().is_empty(), "the answer is still on the line");
    // The HelloAck crosses back as fast as the line carries it.
    let answer_end = sim.next_line_wake_ns().expect("the HelloAck is crossing");
    assert!(answer_end > wake);
    sim.serve_line(answer_end);
    let mut d = Decoder::<FromRobot>::new();
    let got: Vec<_> = sim.to_pc().iter().filter_map(|&b| d.push(b)).collect();
    assert!(
        matches!(
            got[..],
            [Ok(Packet {
                msg: FromRobot::HelloAck { accepted: true, .. },
                ..
            })]
        ),
        "{got:?}"
    );
}

#[test]
fn the_firmware_watchdog_trip_is_reported_once() {
    let mut sim = simulator(60.0);
    sim.from_pc(
        &to_robot(
            1,
            ToRobot::Hello {
                version: PROTOCOL_VERSION,
            },
        ),
        0,
    );
    // The PC says Hello and nothing more: 250 ms later the watchdog stops the wheels.
    let (ev, packets) = run(&mut sim, 0, 600 * MS);
    let trips: Vec<_> = ev
        .iter()
        .filter(|e| matches!(e, SimEvent::WatchdogTripped { .. }))
        .collect();
    assert_eq!(
        trips,
        [&SimEvent::WatchdogTripped {
            watchdog: Duration::from_millis(250)
        }]
    );
    assert!(
        packets
            .iter()
            .any(|p| matches!(p, FromRobot::HelloAck { .. }))
    );
    assert_eq!(sim.counters().watchdog_trips, 1);
}

#[test]
fn the_time_limit_fails_the_run_once() {
    let mut sim = simulator(1.0);
    let (ev, _) = run(&mut sim, 0, 1_500 * MS);
    let outcomes: Vec<_> = ev.iter().filter_map(SimEvent::outcome).collect();
    assert_eq!(outcomes, [RunOutcome::Failure]);
    let Some(SimEvent::TimedOut {
        time_limit_s,
        distance_mm,
        reason,
    }) = ev.iter().find(|e| e.outcome().is_some())
    else {
        panic!("{ev:?}")
    };
    assert_eq!(*time_limit_s, 1.0);
    assert!(distance_mm.is_finite());
    // Nothing of the pipeline was fed: the target was never seen, and the reason says why.
    assert_eq!(reason.code(), Some(OutcomeReason::NeverSeen), "{reason}");
    assert!(reason.detail().contains("no blob pair"), "{reason}");
}

#[test]
fn a_grip_held_long_enough_succeeds_the_run_once() {
    let robot = RobotConfig::default();
    let mut sim = simulator(60.0);
    let closed = robot.fingers().closed_us;
    let pulses = sim.body().servo_pulse_us();
    let hello = ToRobot::Hello {
        version: PROTOCOL_VERSION,
    };
    sim.from_pc(&to_robot(1, hello), 0);
    let (ev, _) = run(&mut sim, 0, 50 * MS);
    assert!(ev.is_empty(), "{ev:?}");
    let close = ToRobot::Command(Command {
        wheel_ref_counts: [0, 0],
        joint_ref_counts: [0, 0],
        servo_pulse_us: [pulses[0], pulses[1], closed],
        flags: 0,
    });
    sim.from_pc(&to_robot(2, close), 50 * MS);
    let (ev, _) = run(&mut sim, 50 * MS, 2_000 * MS);
    let grasped = ev
        .iter()
        .find_map(|e| match e {
            SimEvent::Grasped { time_s, .. } => Some(*time_s),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no grasp: {ev:?}"));
    let outcomes: Vec<_> = ev.iter().filter_map(SimEvent::outcome).collect();
    assert_eq!(outcomes, [RunOutcome::Success]);
    let Some(SimEvent::Gripped {
        held_s,
        time_s,
        reason,
    }) = ev.iter().find(|e| e.outcome().is_some())
    else {
        panic!("{ev:?}")
    };
    assert_eq!(reason.code(), Some(OutcomeReason::Gripped), "{reason}");
    assert_eq!(reason.duration_ms, (*time_s * 1e3).round() as u32);
    assert_eq!(*held_s, GRIP_HOLD.as_secs_f64());
    assert!(
        *time_s - grasped >= GRIP_HOLD.as_secs_f64(),
        "{time_s} {grasped}"
    );
    // World truth says so too, stamped with the caller's clock.
    let truth = sim.truth(2_050 * MS);
    assert!(truth.is_grasped());
    assert_eq!(truth.stamp_ns, 2_050 * MS);
}
