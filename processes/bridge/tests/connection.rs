//! The port's life around the link, fed events as the `bridge` process would feed them:
//! opening and its backoff, a vanished port, pausing the read watch while a frame crosses the
//! line, garbage on the line, the command latency, the operator's hold and its file across a
//! restart — no port, no clock.

use std::time::Duration;

use momac_bridge::connection::{
    CommandLatency, Connection, ConnectionEvent, PAUSE_MIN_BYTES, PortAction,
};
use momac_bridge::hold::{HoldFile, Obeyed, OperatorEvent};
use momac_bridge::link::{FrameKind, LinkEvent, LinkState};
use momac_protocol::{
    FromRobot, Law, MAX_FRAME_BYTES, NodeState, PROTOCOL_VERSION, Packet, Telemetry, encode,
};
use momac_types::config::{ControllerConfig, RobotConfig, SerialConfig};
use momac_types::msg::command::flags;
use momac_types::msg::{
    ActuatorCommand, JointLaw, OperatorAction, OperatorRequest, RequestSource, Stage, Trace,
};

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

// The operator's hold.

fn stop(id: u32, stamp_ns: u64) -> OperatorRequest {
    OperatorRequest::new(OperatorAction::Stop, RequestSource::Terminal, id, stamp_ns)
}

fn resume(id: u32, stamp_ns: u64) -> OperatorRequest {
    OperatorRequest::new(OperatorAction::Resume, RequestSource::Live, id, stamp_ns)
}

/// What `e` asks the bridge to write to the hold file.
fn persisted(e: &ConnectionEvent) -> Option<Obeyed> {
    match e {
        ConnectionEvent::Operator(e) => e.to_persist().copied(),
        _ => None,
    }
}

/// The one telemetry message a frame received at `now_ns` gives.
fn telemetry_at(c: &mut Connection, fw_us: u32, now_ns: u64) -> momac_types::msg::RobotTelemetry {
    c.received(&frame(2, telemetry(fw_us)), now_ns);
    let ev = events(c);
    match &ev[..] {
        [ConnectionEvent::Link(LinkEvent::Telemetry(t))] => *t,
        _ => panic!("one telemetry: {ev:?}"),
    }
}

/// Control sends a command every 20 ms from `from_ns` to `to_ns` (the link ticked at each):
/// the frames written, with the time they were written.
fn control_every_20_ms(
    c: &mut Connection,
    first_seq: u32,
    from_ns: u64,
    to_ns: u64,
) -> Vec<(u64, FrameKind)> {
    let mut written = Vec::new();
    let mut seq = first_seq;
    let mut now = from_ns;
    while now <= to_ns {
        c.command(&command(seq, now), now);
        c.tick(now);
        written.extend(drain(c, now).into_iter().map(|k| (now, k)));
        seq += 1;
        now += 20 * MS;
    }
    written
}

#[test]
fn an_operator_stop_is_the_next_frame_written_ahead_of_unsent_commands() {
    let mut c = up();
    // A command queued in this wake, not yet written, when the Stop arrives.
    c.command(&command(1, 19 * MS), 20 * MS);
    c.operator_request(&stop(1, 20 * MS), 20 * MS);
    assert_eq!(drain(&mut c, 20 * MS), [FrameKind::Stop], "at once, alone");
    let ev = events(&mut c);
    let [
        ConnectionEvent::Operator(OperatorEvent::Held {
            by,
            restored: false,
        }),
    ] = &ev[..]
    else {
        panic!("{ev:?}")
    };
    assert_eq!((by.request_id, by.stamp_ns), (1, 20 * MS));
    assert_eq!(persisted(&ev[0]), Some(*by));
    assert!(c.link().is_held());
    assert_eq!(c.counters().hold_stops, 1);
}

#[test]
fn while_held_commands_are_ignored_and_counted_and_stops_repeat_at_the_period() {
    let mut c = up();
    c.operator_request(&stop(1, 20 * MS), 20 * MS);
    drain(&mut c, 20 * MS);
    events(&mut c);
    // Control keeps commanding for 400 ms.
    let written = control_every_20_ms(&mut c, 1, 40 * MS, 440 * MS);
    let ev = events(&mut c);
    assert!(
        written.iter().all(|(_, k)| *k == FrameKind::Stop),
        "{written:?}"
    );
    // Every command_timeout (60 ms), on the ticks control's commands cause: the robot stays
    // stopped and the firmware's 250 ms watchdog stays fed.
    let times: Vec<u64> = written.iter().map(|(t, _)| t / MS).collect();
    assert_eq!(times, [80, 140, 200, 260, 320, 380, 440]);
    assert_eq!(c.counters().commands_held, 21);
    assert_eq!(c.counters().commands_sent, 0);
    assert_eq!(
        ev,
        [ConnectionEvent::Link(LinkEvent::CommandsIgnored)],
        "reported once per hold; the bridge's watchdog rests"
    );
    // Between commands the link's own deadline keeps the period.
    assert_eq!(c.next_deadline_ns(), Some(500 * MS));
    let t = telemetry_at(&mut c, 1_000, 450 * MS);
    assert!(t.is_operator_hold());
    assert_eq!(t.watchdog, 0, "neither watchdog's doing");
}

#[test]
fn resume_lets_the_next_fresh_command_through() {
    let mut c = up();
    c.operator_request(&stop(1, 20 * MS), 20 * MS);
    control_every_20_ms(&mut c, 1, 40 * MS, 100 * MS);
    events(&mut c);
    c.operator_request(&resume(2, 110 * MS), 115 * MS);
    assert!(
        drain(&mut c, 115 * MS).is_empty(),
        "a Resume sends nothing itself"
    );
    let ev = events(&mut c);
    let [
        ConnectionEvent::Operator(OperatorEvent::Released {
            by,
            held_ns,
            commands_ignored,
        }),
    ] = &ev[..]
    else {
        panic!("{ev:?}")
    };
    assert_eq!(
        (by.request_id, *held_ns, *commands_ignored),
        (2, 95 * MS, 4)
    );
    assert!(!c.link().is_held());
    assert!(!telemetry_at(&mut c, 1_000, 118 * MS).is_operator_hold());
    let written = control_every_20_ms(&mut c, 10, 120 * MS, 160 * MS);
    assert_eq!(
        written.iter().map(|(_, k)| *k).collect::<Vec<_>>(),
        [FrameKind::Command; 3]
    );
    assert_eq!(c.counters().commands_sent, 3);
}

#[test]
fn control_quiet_through_a_hold_meets_the_watchdog_after_the_resume() {
    let mut c = up();
    c.command(&command(1, 19 * MS), 20 * MS);
    drain(&mut c, 20 * MS);
    c.operator_request(&stop(1, 30 * MS), 30 * MS);
    drain(&mut c, 30 * MS);
    events(&mut c);
    // Control dies during the hold: only the hold's Stops go out, no watchdog report.
    for now in (40..=400).step_by(10).map(|ms| ms * MS) {
        c.tick(now);
        drain(&mut c, now);
    }
    assert!(events(&mut c).is_empty());
    assert_eq!(c.counters().watchdog_stops, 0);
    c.operator_request(&resume(2, 400 * MS), 400 * MS);
    events(&mut c);
    // No fresh command since 20 ms: the watchdog stops the robot at once and says why.
    assert_eq!(c.next_deadline_ns(), Some(80 * MS));
    c.tick(401 * MS);
    assert!(matches!(
        events(&mut c)[..],
        [ConnectionEvent::Link(LinkEvent::WatchdogStop { silent_ns })] if silent_ns == 381 * MS
    ));
    assert_eq!(drain(&mut c, 401 * MS), [FrameKind::Stop]);
}

#[test]
fn a_hold_asked_while_the_port_is_down_stops_each_new_session_first() {
    let mut c = connection(0);
    c.operator_request(&stop(1, 0), 0);
    c.tick(0);
    actions(&mut c);
    c.opened(0);
    assert_eq!(drain(&mut c, 0), [FrameKind::Hello]);
    c.received(&frame(1, hello_ack()), 10 * MS);
    c.tick(10 * MS);
    let after_hello = drain(&mut c, 10 * MS);
    assert_eq!(
        after_hello.last(),
        Some(&FrameKind::Stop),
        "{after_hello:?}"
    );
    assert!(after_hello[..4].iter().all(|k| *k == FrameKind::SetLaw));
    // The port vanishes and comes back: the new session is stopped first too.
    c.port_lost("gone", 20 * MS);
    c.tick(120 * MS);
    actions(&mut c);
    c.opened(120 * MS);
    drain(&mut c, 120 * MS);
    c.received(&frame(2, hello_ack()), 130 * MS);
    c.tick(130 * MS);
    assert_eq!(drain(&mut c, 130 * MS).last(), Some(&FrameKind::Stop));
    assert!(c.link().is_held());
}

#[test]
fn unknown_operator_actions_are_ignored() {
    let mut c = up();
    let mut garbage = stop(7, 20 * MS);
    garbage.action = 0xee;
    c.operator_request(&garbage, 20 * MS);
    assert!(drain(&mut c, 20 * MS).is_empty());
    assert_eq!(
        events(&mut c),
        [ConnectionEvent::Operator(OperatorEvent::UnknownAction {
            code: 0xee,
            request_id: 7,
            source: RequestSource::Terminal.code(),
        })]
    );
    assert!(!c.link().is_held());
    assert_eq!(
        control_every_20_ms(&mut c, 1, 30 * MS, 30 * MS),
        [(30 * MS, FrameKind::Command)]
    );
}

/// A bridge holding the robot is killed; the next one starts from the session's hold file: it
/// stops the robot in its first session and ignores control — and a Stop handed over again by
/// the channel's history after the Resume does not hold the robot again.
#[test]
fn the_hold_survives_a_restart_through_the_session_file() {
    let session = tempfile::tempdir().unwrap();
    let file = HoldFile::in_session(session.path());
    let persist = |c: &mut Connection| {
        for e in events(c) {
            if let Some(o) = persisted(&e) {
                file.save(&o).unwrap();
            }
        }
    };
    let mut first = up();
    first.operator_request(&stop(1, 20 * MS), 20 * MS);
    drain(&mut first, 20 * MS);
    persist(&mut first);
    drop(first); // kill -9

    let mut second = connection(1_000 * MS);
    let restored = file.restore();
    assert!(restored.problem.is_none());
    second.restore_operator(restored.last, 1_000 * MS);
    assert!(matches!(
        events(&mut second)[..],
        [ConnectionEvent::Operator(OperatorEvent::Held {
            restored: true,
            ..
        })]
    ));
    second.tick(1_000 * MS);
    actions(&mut second);
    second.opened(1_000 * MS);
    drain(&mut second, 1_000 * MS);
    second.received(&frame(1, hello_ack()), 1_010 * MS);
    second.tick(1_010 * MS);
    assert_eq!(
        drain(&mut second, 1_010 * MS).last(),
        Some(&FrameKind::Stop)
    );
    events(&mut second);
    // The sender of the Stop still lives: its history arrives — the same request, stale.
    second.operator_request(&stop(1, 20 * MS), 1_011 * MS);
    assert!(matches!(
        events(&mut second)[..],
        [ConnectionEvent::Operator(OperatorEvent::Stale {
            request_id: 1,
            ..
        })]
    ));
    let written = control_every_20_ms(&mut second, 50, 1_020 * MS, 1_060 * MS);
    assert!(
        written.iter().all(|(_, k)| *k == FrameKind::Stop),
        "{written:?}"
    );
    assert_eq!(
        events(&mut second),
        [ConnectionEvent::Link(LinkEvent::CommandsIgnored)]
    );
    assert!(telemetry_at(&mut second, 5_000, 1_065 * MS).is_operator_hold());
    second.operator_request(&resume(2, 1_070 * MS), 1_070 * MS);
    persist(&mut second);
    drop(second);

    // A third bridge starts free, and the first Stop handed over again stays stale.
    let mut third = up();
    third.restore_operator(file.load().unwrap(), 2_000 * MS);
    assert!(events(&mut third).is_empty());
    third.operator_request(&stop(1, 20 * MS), 2_000 * MS);
    assert!(!third.link().is_held());
    assert_eq!(
        control_every_20_ms(&mut third, 90, 2_010 * MS, 2_010 * MS),
        [(2_010 * MS, FrameKind::Command)]
    );
}
