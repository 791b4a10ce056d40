//! The PC end of the protocol against a scripted robot: handshake, laws after it, acks and
//! their round trip, the watchdog, resets and garbage on the line — no port needed.

use std::time::Duration;

use momac_bridge::link::{FrameKind, Link, LinkConfig, LinkEvent, LinkState};
use momac_protocol::{
    Decoder, FromRobot, Law, MAX_FRAME_BYTES, NodeState, PROTOCOL_VERSION, Packet, Telemetry,
    ToRobot, encode,
};
use momac_types::config::{ControllerConfig, RobotConfig};
use momac_types::msg::command::flags;
use momac_types::msg::telemetry::watchdog;
use momac_types::msg::{ActuatorCommand, JointLaw, Stage, Trace};

const MS: u64 = 1_000_000;

fn link() -> Link {
    let config = LinkConfig {
        command_timeout: Duration::from_millis(60),
        handshake_timeout: Duration::from_millis(250),
    };
    Link::new(
        config,
        &RobotConfig::default(),
        &ControllerConfig::default(),
    )
}

fn frame(seq: u16, msg: FromRobot) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_BYTES];
    let n = encode(&Packet { seq, msg }, &mut buf);
    buf[..n].to_vec()
}

/// Everything the link wants written, decoded as the robot would, with the time it was
/// "written" recorded on the link.
fn drain(link: &mut Link, now_ns: u64) -> Vec<(Packet<ToRobot>, FrameKind)> {
    let mut out = Vec::new();
    while let Some(f) = link.next_frame() {
        link.written(f.seq, now_ns);
        let mut d = Decoder::<ToRobot>::new();
        let mut got = None;
        for &b in f.bytes() {
            if let Some(r) = d.push(b) {
                got = Some(r.expect("the link writes valid frames"));
            }
        }
        out.push((got.expect("one packet per frame"), f.kind));
    }
    out
}

fn events(link: &mut Link, bytes: &[u8], now_ns: u64) -> Vec<LinkEvent> {
    let mut ev = Vec::new();
    link.received(bytes, now_ns, &mut |e| ev.push(e));
    ev
}

fn hello_ack() -> FromRobot {
    FromRobot::HelloAck {
        version: PROTOCOL_VERSION,
        accepted: true,
        firmware_id: *b"testbot!",
    }
}

fn telemetry(fw_us: u32, acked: u16) -> FromRobot {
    FromRobot::Telemetry(Telemetry {
        firmware_time_us: fw_us,
        last_acked_seq: acked,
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

/// A link that completed the handshake at t = 10 ms, its set-up frames drained.
fn up_link() -> Link {
    let mut l = link();
    l.port_opened(0);
    drain(&mut l, 0);
    let ev = events(&mut l, &frame(1, hello_ack()), 10 * MS);
    assert!(matches!(ev[..], [LinkEvent::Up { .. }]), "{ev:?}");
    drain(&mut l, 10 * MS);
    l
}

fn command(seq: u32, rim_mm_s: f64) -> ActuatorCommand {
    let mut trace = Trace::for_frame(u64::from(seq), MS);
    trace.stamp(Stage::Control, 2 * MS);
    ActuatorCommand {
        trace,
        sequence: seq,
        flags: flags::ARM_ACTIVE,
        wheel_rim_mm_s: [rim_mm_s, rim_mm_s],
        joint_ref_counts: [500, 600],
        servo_pulse_us: [1500, 1500, 1000],
        joint_law: JointLaw::PBias.code(),
        ..Default::default()
    }
}

#[test]
fn handshake_then_laws_for_all_four_nodes() {
    let mut l = link();
    l.port_opened(0);
    let first = drain(&mut l, 0);
    assert!(matches!(
        first[..],
        [(
            Packet {
                msg: ToRobot::Hello {
                    version: PROTOCOL_VERSION
                },
                ..
            },
            FrameKind::Hello
        )]
    ));
    assert!(matches!(l.state(), LinkState::Handshaking { .. }));
    // No answer: Hello again after the handshake timeout, not before.
    l.tick(200 * MS, &mut |_| {});
    assert!(drain(&mut l, 200 * MS).is_empty());
    l.tick(251 * MS, &mut |_| {});
    assert_eq!(drain(&mut l, 251 * MS).len(), 1);
    events(&mut l, &frame(1, hello_ack()), 260 * MS);
    assert_eq!(l.state(), LinkState::Up);
    let laws = drain(&mut l, 260 * MS);
    let nodes: Vec<(u8, Law)> = laws
        .iter()
        .map(|(p, _)| match p.msg {
            ToRobot::SetLaw(c) => (c.node, c.law),
            ref m => panic!("expected SetLaw, got {m:?}"),
        })
        .collect();
    assert_eq!(
        nodes,
        [(0, Law::Pi), (1, Law::Pi), (2, Law::PBias), (3, Law::PBias)]
    );
}

#[test]
fn a_refused_version_keeps_the_link_down() {
    let mut l = link();
    l.port_opened(0);
    drain(&mut l, 0);
    let refused = FromRobot::HelloAck {
        version: 9,
        accepted: false,
        firmware_id: [0; 8],
    };
    let ev = events(&mut l, &frame(1, refused), MS);
    assert_eq!(ev, [LinkEvent::VersionRefused { robot_version: 9 }]);
    assert_eq!(l.state(), LinkState::Down);
    // Commands are not sent to a robot that does not speak our protocol.
    l.command(&command(1, 100.0), 2 * MS, &mut |_| {});
    assert!(l.next_frame().is_none());
    assert_eq!(l.counters().commands_dropped, 1);
}

#[test]
fn commands_are_stamped_when_written_and_their_ack_gives_the_round_trip() {
    let mut l = up_link();
    l.command(&command(1, 100.0), 20 * MS, &mut |_| {});
    let f = l.next_frame().unwrap();
    assert_eq!(f.kind, FrameKind::Command);
    let trace = l.written(f.seq, 21 * MS).expect("a command's trace");
    assert_eq!(trace.at(Stage::Bridge), Some(21 * MS));
    assert_eq!(trace.end_to_end_ns(), Some(20 * MS)); // captured at 1 ms
    let ack = FromRobot::Ack {
        acked_seq: f.seq,
        firmware_time_us: 5,
    };
    let ev = events(&mut l, &frame(2, ack), 31 * MS + 500_000);
    assert_eq!(
        ev,
        [LinkEvent::Acked {
            seq: f.seq,
            kind: FrameKind::Command,
            round_trip_ns: 10 * MS + 500_000
        }]
    );
    // Telemetry now carries the trace of the acknowledged command.
    let ev = events(&mut l, &frame(3, telemetry(1_000, f.seq)), 40 * MS);
    let LinkEvent::Telemetry(t) = &ev[0] else {
        panic!("{ev:?}")
    };
    assert_eq!(t.trace, trace);
    assert_eq!(t.received_ns, 40 * MS);
    assert_eq!(t.last_acked_sequence, u32::from(f.seq));
    assert_eq!(t.nodes[2].current_counts, 4);
    assert_eq!(t.watchdog, 0);
}

#[test]
fn the_wire_command_carries_counts_not_millimetres() {
    let mut l = up_link();
    l.command(&command(1, 100.0), 20 * MS, &mut |_| {});
    let sent = drain(&mut l, 20 * MS);
    let ToRobot::Command(c) = sent[0].0.msg else {
        panic!("{sent:?}")
    };
    assert_eq!(c.wheel_ref_counts, [123, 123]); // 100 mm/s / 50 mm · 61.44
    assert_eq!(c.joint_ref_counts, [500, 600]);
    assert_eq!(c.flags, momac_protocol::command_flags::ARM_ACTIVE);
}

#[test]
fn the_watchdog_stops_the_robot_when_control_goes_quiet_and_clears_when_it_returns() {
    let mut l = up_link();
    l.command(&command(1, 100.0), 20 * MS, &mut |_| {});
    drain(&mut l, 20 * MS);
    let mut ev = Vec::new();
    l.tick(79 * MS, &mut |e| ev.push(e));
    assert!(
        ev.is_empty() && l.next_frame().is_none(),
        "59 ms of silence is within 60"
    );
    assert_eq!(l.next_deadline_ns(), Some(80 * MS));
    l.tick(80 * MS, &mut |e| ev.push(e));
    assert_eq!(ev, [LinkEvent::WatchdogStop { silent_ns: 60 * MS }]);
    assert!(matches!(
        drain(&mut l, 80 * MS)[..],
        [(
            Packet {
                msg: ToRobot::Stop,
                ..
            },
            FrameKind::Stop
        )]
    ));
    assert!(l.watchdog_stopped());
    // Still quiet: Stop is repeated every timeout (not logged again), which also keeps the
    // firmware's own watchdog from firing while the bridge is alive.
    ev.clear();
    l.tick(141 * MS, &mut |e| ev.push(e));
    assert!(ev.is_empty());
    assert_eq!(drain(&mut l, 141 * MS).len(), 1);
    // Telemetry says so.
    let tel = events(&mut l, &frame(5, telemetry(9, 0)), 150 * MS);
    let LinkEvent::Telemetry(t) = &tel[0] else {
        panic!()
    };
    assert_ne!(t.watchdog & watchdog::BRIDGE_STOP, 0);
    // The same command again is not fresh; a new one is, and clears the watchdog.
    l.command(&command(1, 100.0), 160 * MS, &mut |e| ev.push(e));
    assert!(ev.is_empty());
    l.command(&command(2, 100.0), 161 * MS, &mut |e| ev.push(e));
    assert_eq!(ev, [LinkEvent::WatchdogCleared]);
    assert!(!l.watchdog_stopped());
    assert_eq!(l.counters().watchdog_stops, 2);
}

#[test]
fn switching_the_joint_law_reconfigures_only_the_links() {
    let mut l = up_link();
    let mut c = command(1, 0.0);
    c.joint_law = JointLaw::Pi.code();
    l.command(&c, 20 * MS, &mut |_| {});
    let sent = drain(&mut l, 20 * MS);
    let kinds: Vec<_> = sent.iter().map(|(_, k)| *k).collect();
    assert_eq!(
        kinds,
        [FrameKind::SetLaw, FrameKind::SetLaw, FrameKind::Command]
    );
    for (p, _) in &sent[..2] {
        let ToRobot::SetLaw(cfg) = p.msg else {
            panic!()
        };
        assert!(cfg.node >= 2 && cfg.law == Law::Pi);
    }
}

#[test]
fn a_robot_whose_clock_jumps_back_has_reset_and_is_greeted_again() {
    let mut l = up_link();
    events(&mut l, &frame(2, telemetry(5_000_000, 0)), 20 * MS);
    let ev = events(&mut l, &frame(1, telemetry(20_000, 0)), 40 * MS);
    assert_eq!(ev, [LinkEvent::RobotReset]);
    assert!(matches!(l.state(), LinkState::Handshaking { .. }));
    assert!(matches!(
        drain(&mut l, 40 * MS)[..],
        [(
            Packet {
                msg: ToRobot::Hello { .. },
                ..
            },
            _
        )]
    ));
    assert_eq!(l.counters().robot_resets, 1);
}

#[test]
fn garbage_and_truncated_frames_are_counted_and_the_next_frame_still_decodes() {
    let mut l = up_link();
    let good = frame(7, telemetry(1_000, 0));
    let mut line = vec![0x13, 0x37, 0xff, 0x00]; // noise, ended by a delimiter
    line.extend_from_slice(&good[..good.len() / 2]); // a frame cut short …
    line.push(0x00); // … by a reset of the line
    line.extend_from_slice(&[0x42; 80]); // an overlong run of garbage
    line.push(0x00);
    line.extend_from_slice(&good);
    let ev = events(&mut l, &line, 20 * MS);
    let bad = ev
        .iter()
        .filter(|e| matches!(e, LinkEvent::BadFrame(_)))
        .count();
    let tel = ev
        .iter()
        .filter(|e| matches!(e, LinkEvent::Telemetry(_)))
        .count();
    assert_eq!((bad, tel), (3, 1), "{ev:?}");
    assert_eq!(l.decode_counts().bad_frames(), 3);
    assert_eq!(l.decode_counts().frames_ok, 2); // the HelloAck and this telemetry
}

#[test]
fn losing_the_port_drops_commands_until_the_handshake_is_redone() {
    let mut l = up_link();
    l.port_lost();
    assert_eq!(l.state(), LinkState::Down);
    l.command(&command(1, 50.0), 20 * MS, &mut |_| {});
    assert!(l.next_frame().is_none());
    assert_eq!(l.next_deadline_ns(), None, "no timers while down");
    l.port_opened(30 * MS);
    assert!(matches!(
        drain(&mut l, 30 * MS)[..],
        [(
            Packet {
                msg: ToRobot::Hello { .. },
                ..
            },
            _
        )]
    ));
}

/// A tool driving the robot itself (`momac experiment`): its own laws and commands in wire
/// units go out only once the link is up, a command keeps the watchdog quiet, and its Stop
/// overtakes the commands not yet written.
#[test]
fn a_tool_sends_its_own_laws_commands_in_counts_and_stops() {
    let mut down = link();
    let wire = momac_protocol::Command {
        wheel_ref_counts: [40, -40],
        joint_ref_counts: [320, 560],
        servo_pulse_us: [1500, 1500, 1000],
        flags: momac_protocol::command_flags::ARM_ACTIVE,
    };
    let duty = momac_protocol::LawConfig {
        node: 2,
        law: Law::PBias,
        kp: 0,
        ki: 0,
        bias_minus: momac_protocol::BiasQ16 {
            slope_q16: 0,
            offset_q16: 40 << 16,
        },
        bias_plus: momac_protocol::BiasQ16 {
            slope_q16: 0,
            offset_q16: 40 << 16,
        },
    };
    assert!(!down.set_law(duty) && !down.command_counts(wire, 0) && !down.stop_now());

    let mut l = up_link();
    assert!(l.set_law(duty));
    assert!(l.command_counts(wire, 20 * MS));
    let sent = drain(&mut l, 20 * MS);
    assert!(
        matches!(
            sent[..],
            [
                (
                    Packet {
                        msg: ToRobot::SetLaw(c),
                        ..
                    },
                    FrameKind::SetLaw
                ),
                (
                    Packet {
                        msg: ToRobot::Command(w),
                        ..
                    },
                    FrameKind::Command
                )
            ] if c == duty && w == wire
        ),
        "{sent:?}"
    );
    // Fresh 20 ms ago with a 60 ms timeout: no watchdog Stop at 70 ms.
    let mut ev = Vec::new();
    l.tick(70 * MS, &mut |e| ev.push(e));
    assert!(ev.is_empty() && drain(&mut l, 70 * MS).is_empty(), "{ev:?}");
    assert!(l.command_counts(wire, 80 * MS) && l.stop_now());
    let sent = drain(&mut l, 80 * MS);
    assert!(
        matches!(
            sent[..],
            [(
                Packet {
                    msg: ToRobot::Stop,
                    ..
                },
                FrameKind::Stop
            )]
        ),
        "the Stop drops the command not yet written: {sent:?}"
    );
}
