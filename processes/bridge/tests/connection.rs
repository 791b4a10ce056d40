//! The port's life around the link, fed events as the `bridge` process would feed them:
//! opening and its backoff, a vanished port, pausing the read watch while a frame crosses the
//! line, garbage on the line, the command latency — no port, no clock.

use std::time::Duration;

use momac_bridge::connection::{
    CommandLatency, Connection, ConnectionEvent, PAUSE_MIN_BYTES, PortAction,
};
use momac_bridge::link::{FrameKind, LinkEvent, LinkState};
use momac_protocol::{
    FromRobot, Law, MAX_FRAME_BYTES, NodeState, PROTOCOL_VERSION, Packet, Telemetry, encode,
};
use momac_types::config::{ControllerConfig, RobotConfig, SerialConfig};
use momac_types::msg::command::flags;
use momac_types::msg::{ActuatorCommand, JointLaw, Stage, Trace};

const MS: u64 = 1_000_000;

fn serial() -> SerialConfig {
    SerialConfig {
        reconnect_min: Duration::from_millis(100),
        reconnect_max: Duration::from_millis(1000),
        handshake_timeout: Duration::from_millis(250),
        ..SerialConfig::default()
    }
}

fn byte_ns() -> u64 {
    serial().byte_time().as_nanos() as u64
}

fn connection(now_ns: u64) -> Connection {
    Connection::new(
        &serial(),
        Duration::from_millis(60),
        &RobotConfig::default(),
        &ControllerConfig::default(),
        now_ns,
    )
}

fn actions(c: &mut Connection) -> Vec<PortAction> {
    std::iter::from_fn(|| c.poll_action()).collect()
}

fn events(c: &mut Connection) -> Vec<ConnectionEvent> {
    std::iter::from_fn(|| c.poll_event()).collect()
}

/// Writes everything the connection wants written at `now_ns`; returns the frames' kinds.
fn drain(c: &mut Connection, now_ns: u64) -> Vec<FrameKind> {
    let mut kinds = Vec::new();
    while let Some(f) = c.next_frame() {
        c.written(&f, now_ns);
        kinds.push(f.kind);
    }
    kinds
}

fn frame(seq: u16, msg: FromRobot) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_BYTES];
    let n = encode(&Packet { seq, msg }, &mut buf);
    buf[..n].to_vec()
}

fn hello_ack() -> FromRobot {
    FromRobot::HelloAck {
        version: PROTOCOL_VERSION,
        accepted: true,
        firmware_id: *b"testbot!",
    }
}

fn telemetry(fw_us: u32) -> FromRobot {
    FromRobot::Telemetry(Telemetry {
        firmware_time_us: fw_us,
        last_acked_seq: 0,
        nodes: [NodeState {
            reference_counts: 1,
            measured_counts: 2,
            pwm: 3,
            current_counts: 4,
        }; 4],
        servo_pulse_us: [1500, 1500, 1000],
        watchdog: 0,
        laws: Telemetry::pack_laws(Law::PBias, Law::PBias),
    })
}

fn command(seq: u32, control_ns: u64) -> ActuatorCommand {
    let mut trace = Trace::for_frame(u64::from(seq), MS);
    trace.stamp(Stage::Control, control_ns);
    ActuatorCommand {
        trace,
        sequence: seq,
        flags: flags::ARM_ACTIVE,
        wheel_rim_mm_s: [100.0, 100.0],
        joint_ref_counts: [500, 600],
        servo_pulse_us: [1500, 1500, 1000],
        joint_law: JointLaw::PBias.code(),
        ..Default::default()
    }
}

/// A connection whose port opened at 0 and whose robot answered Hello at 10 ms; everything
/// drained.
fn up() -> Connection {
    let mut c = connection(0);
    c.tick(0);
    assert_eq!(actions(&mut c), [PortAction::Open]);
    c.opened(0);
    assert_eq!(actions(&mut c), [PortAction::Watch]);
    assert_eq!(drain(&mut c, 0), [FrameKind::Hello]);
    c.received(&frame(1, hello_ack()), 10 * MS);
    c.tick(10 * MS);
    assert_eq!(c.link().state(), LinkState::Up);
    assert!(actions(&mut c).is_empty(), "a whole frame read: no pause");
    drain(&mut c, 10 * MS);
    events(&mut c);
    c
}

#[test]
fn the_first_open_attempt_is_due_at_once() {
    let mut c = connection(5 * MS);
    assert_eq!(c.next_deadline_ns(), Some(5 * MS));
    c.tick(4 * MS);
    assert!(actions(&mut c).is_empty());
    c.tick(5 * MS);
    assert_eq!(actions(&mut c), [PortAction::Open]);
    // While the caller opens it, nothing else is due.
    assert_eq!(c.next_deadline_ns(), None);
    assert!(c.next_frame().is_none());
}

#[test]
fn reopen_attempts_back_off_doubling_to_the_cap() {
    let mut c = connection(0);
    let mut now = 0;
    let mut waits = Vec::new();
    let mut first = Vec::new();
    for _ in 0..6 {
        c.tick(now);
        assert_eq!(actions(&mut c), [PortAction::Open]);
        c.open_failed("no such device", now);
        let due = c.next_deadline_ns().expect("a retry is due");
        waits.push((due - now) / MS);
        let [
            ConnectionEvent::OpenFailed {
                error,
                retry_in,
                first: f,
            },
        ] = &events(&mut c)[..]
        else {
            panic!("one OpenFailed per attempt")
        };
        assert_eq!(error, "no such device");
        assert_eq!(retry_in.as_nanos() as u64, due - now);
        first.push(*f);
        // Not before it is due.
        c.tick(due - 1);
        assert!(actions(&mut c).is_empty());
        now = due;
    }
    assert_eq!(waits, [100, 200, 400, 800, 1000, 1000]);
    assert_eq!(first, [true, false, false, false, false, false]);

    // It opens: the outage's account, and the next loss starts from the minimum again.
    c.tick(now);
    actions(&mut c);
    c.opened(now);
    assert_eq!(
        events(&mut c),
        [ConnectionEvent::Opened {
            failed_attempts: 6,
            down_ms: now / MS,
        }]
    );
    assert_eq!(actions(&mut c), [PortAction::Watch]);
    c.port_lost("gone", now + 50 * MS);
    assert_eq!(c.next_deadline_ns(), Some(now + 150 * MS));
}

#[test]
fn a_vanished_port_is_closed_and_reopened_with_a_fresh_handshake() {
    let mut c = up();
    c.command(&command(1, 19 * MS), 20 * MS);
    c.port_lost("/dev/ttyUSB0: hung up", 21 * MS);
    assert_eq!(actions(&mut c), [PortAction::Close]);
    assert_eq!(
        events(&mut c),
        [ConnectionEvent::Lost {
            why: "/dev/ttyUSB0: hung up".into(),
            retry_in: Duration::from_millis(100),
        }]
    );
    assert!(!c.is_open());
    assert_eq!(c.link().state(), LinkState::Down);
    // The command queued before the loss is not written to the next port.
    assert!(c.next_frame().is_none());
    // A second report of the same loss (the hang-up after a failed read) changes nothing.
    c.port_lost("again", 22 * MS);
    assert!(actions(&mut c).is_empty() && events(&mut c).is_empty());
    // Commands while down are dropped, and bytes read late are ignored.
    c.command(&command(2, 30 * MS), 30 * MS);
    c.received(&frame(2, telemetry(1_000)), 30 * MS);
    assert_eq!(c.counters().commands_dropped, 1);
    assert!(events(&mut c).is_empty());
    // The link has no deadline while down: the only one is the reopen attempt.
    assert_eq!(c.next_deadline_ns(), Some(121 * MS));
    c.tick(121 * MS);
    assert_eq!(actions(&mut c), [PortAction::Open]);
    c.opened(122 * MS);
    assert_eq!(
        events(&mut c),
        [ConnectionEvent::Opened {
            failed_attempts: 1,
            down_ms: 101,
        }]
    );
    assert_eq!(actions(&mut c), [PortAction::Watch]);
    assert_eq!(drain(&mut c, 122 * MS), [FrameKind::Hello]);
}

#[test]
fn the_watch_pauses_while_a_frame_crosses_the_line() {
    let mut c = up();
    let bytes = frame(2, telemetry(1_000));
    // Bytes trickle in until the frame's kind says how many are still to come.
    let mut read = 0;
    while c.link().bytes_to_frame_end().is_none() {
        c.received(&bytes[read..read + 1], 20 * MS);
        read += 1;
    }
    let to_come = c.link().bytes_to_frame_end().unwrap();
    assert!(to_come >= PAUSE_MIN_BYTES, "{to_come}");
    c.tick(20 * MS);
    assert_eq!(actions(&mut c), [PortAction::Unwatch]);
    assert!(!c.is_watching());
    let resume = 20 * MS + to_come as u64 * byte_ns();
    assert!(c.next_deadline_ns().is_some_and(|d| d <= resume));
    // Other wakes meanwhile (a command) do not end the pause early.
    c.tick(resume - 1);
    assert!(actions(&mut c).is_empty());
    c.tick(resume);
    assert_eq!(actions(&mut c), [PortAction::Watch]);
    assert!(c.is_watching());
    // The rest of the frame is there at once, and nothing is left to wait for.
    c.received(&bytes[read..], resume);
    c.tick(resume);
    assert!(actions(&mut c).is_empty());
    assert!(matches!(
        events(&mut c)[..],
        [ConnectionEvent::Link(LinkEvent::Telemetry(_))]
    ));
}

#[test]
fn a_frame_about_to_end_is_not_worth_a_pause() {
    let mut c = up();
    let bytes = frame(2, telemetry(1_000));
    // All but the last few bytes: fewer than PAUSE_MIN_BYTES to come.
    let read = bytes.len() - (PAUSE_MIN_BYTES - 1);
    c.received(&bytes[..read], 20 * MS);
    assert!(
        c.link()
            .bytes_to_frame_end()
            .is_some_and(|b| b < PAUSE_MIN_BYTES)
    );
    c.tick(20 * MS);
    assert!(actions(&mut c).is_empty());
    assert!(c.is_watching());
}

#[test]
fn a_read_error_mid_frame_closes_without_a_pause() {
    let mut c = up();
    let bytes = frame(2, telemetry(1_000));
    c.received(&bytes[..6], 20 * MS);
    c.port_lost("I/O error", 20 * MS);
    c.tick(20 * MS);
    assert_eq!(actions(&mut c), [PortAction::Close]);
}

#[test]
fn garbage_on_the_line_is_counted_and_the_port_stays() {
    let mut c = up();
    let garbage: Vec<u8> = (0..200u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .chain([0, 0])
        .collect();
    c.received(&garbage, 20 * MS);
    c.tick(20 * MS);
    let ev = events(&mut c);
    assert!(
        ev.iter()
            .any(|e| matches!(e, ConnectionEvent::Link(LinkEvent::BadFrame(_)))),
        "{ev:?}"
    );
    assert!(
        !ev.iter().any(|e| matches!(e, ConnectionEvent::Lost { .. })),
        "{ev:?}"
    );
    assert!(c.link().decode_counts().bad_frames() > 0);
    // After the delimiters the next good frame decodes.
    c.received(&frame(3, telemetry(2_000)), 21 * MS);
    assert!(matches!(
        events(&mut c)[..],
        [ConnectionEvent::Link(LinkEvent::Telemetry(_))]
    ));
    assert!(c.is_open());
    assert_eq!(c.link().state(), LinkState::Up);
}

#[test]
fn telemetry_carries_the_smoothed_command_latency() {
    let mut c = up();
    assert_eq!(c.command_latency().get(), 0);
    // Control stamped the command at 19 ms; its last byte was with the driver at 21 ms.
    c.command(&command(1, 19 * MS), 20 * MS);
    let f = c.next_frame().expect("the command");
    assert_eq!(f.kind, FrameKind::Command);
    let trace = c.written(&f, 21 * MS).expect("a command's trace");
    assert_eq!(trace.at(Stage::Bridge), Some(21 * MS));
    let expected = 2 * MS + c.wire_ns(&f);
    assert_eq!(c.wire_ns(&f), f.bytes().len() as u64 * byte_ns());
    assert_eq!(c.command_latency().get(), expected);
    c.received(&frame(2, telemetry(1_000)), 30 * MS);
    let [ConnectionEvent::Link(LinkEvent::Telemetry(t))] = &events(&mut c)[..] else {
        panic!("one telemetry")
    };
    assert_eq!(t.command_latency_ns, expected);
}

#[test]
fn the_watchdog_deadline_is_the_connections_deadline() {
    let mut c = up();
    // Up at 10 ms, no command: the watchdog's Stop is due at 10 + 60 ms.
    assert_eq!(c.next_deadline_ns(), Some(70 * MS));
    c.tick(70 * MS);
    assert!(matches!(
        events(&mut c)[..],
        [ConnectionEvent::Link(LinkEvent::WatchdogStop { .. })]
    ));
    assert_eq!(drain(&mut c, 70 * MS), [FrameKind::Stop]);
}

#[test]
fn command_latency_is_an_average_with_weight_an_eighth() {
    let mut l = CommandLatency::default();
    l.record(8_000);
    assert_eq!(l.get(), 8_000);
    l.record(16_000);
    assert_eq!(l.get(), 8_000 - 1_000 + 2_000);
}
