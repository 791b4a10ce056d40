//! Garbage and truncated frames on a real pty are counted and skipped, and the valid frames
//! after them still decode — at both ends: the test plays the robot against the real `bridge`,
//! then the PC against the real `sim`.

mod common;

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use common::{Run, wait_until};
use momac_protocol::{
    Decoder, FromRobot, Law, MAX_FRAME_BYTES, NackReason, NodeState, PROTOCOL_VERSION, Packet,
    Telemetry, ToRobot, encode,
};
use momac_sim::pty::Pty;
use momac_types::msg::{ProcessStats, RobotTelemetry};

fn frame<M: momac_protocol::Message>(seq: u16, msg: M) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_BYTES];
    let n = encode(&Packet { seq, msg }, &mut buf);
    buf[..n].to_vec()
}

/// A frame with a good CRC and COBS but a kind nobody defined.
fn unknown_kind_frame(seq: u16) -> Vec<u8> {
    let mut raw = vec![0x7f, seq as u8, (seq >> 8) as u8, 1, 2, 3];
    let crc = momac_protocol::crc16(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());
    let mut out = [0u8; 64];
    let n = momac_protocol::cobs::encode(&raw, &mut out);
    let mut v = out[..n].to_vec();
    v.push(0);
    v
}

fn telemetry(fw_us: u32) -> FromRobot {
    FromRobot::Telemetry(Telemetry {
        firmware_time_us: fw_us,
        last_acked_seq: 0,
        nodes: [NodeState::default(); 4],
        servo_pulse_us: [1500, 1500, 1000],
        watchdog: 0,
        laws: Telemetry::pack_laws(Law::PBias, Law::PBias),
    })
}

/// Reads from a non-blocking fd-like source until `f` is satisfied.
fn read_until<T>(
    timeout: Duration,
    mut read: impl FnMut(&mut [u8]) -> usize,
    mut f: impl FnMut(&[u8]) -> Option<T>,
) -> T {
    let mut buf = [0u8; 256];
    wait_until(timeout, "bytes from the other end", || {
        let n = read(&mut buf);
        f(&buf[..n])
    })
}

#[test]
fn the_bridge_counts_and_skips_garbage_and_decodes_the_frames_after_it() {
    let run = Run::new("garbage-bridge");
    // The test is the robot: its own pty at the port path.
    let pty = Pty::open(&run.port()).unwrap();
    let _bridge = run.bridge("bridge", &[]);
    let watcher = run.process("test-watch");
    let telemetry_sub = watcher.subscriber::<RobotTelemetry>().unwrap();
    let stats_sub = watcher.subscriber::<ProcessStats>().unwrap();

    let mut from_pc = Decoder::<ToRobot>::new();
    let hello = read_until(
        Duration::from_secs(5),
        |b| pty.read(b).unwrap(),
        |bytes| {
            bytes.iter().find_map(|&b| match from_pc.push(b) {
                Some(Ok(p)) => matches!(p.msg, ToRobot::Hello { .. }).then_some(p),
                _ => None,
            })
        },
    );
    assert!(matches!(
        hello.msg,
        ToRobot::Hello {
            version: PROTOCOL_VERSION
        }
    ));
    let ack = FromRobot::HelloAck {
        version: PROTOCOL_VERSION,
        accepted: true,
        firmware_id: *b"testbot!",
    };
    pty.write(&frame(1, ack)).unwrap();

    let good_a = frame(2, telemetry(1_000));
    let good_b = frame(3, telemetry(21_000));
    let mut line = Vec::new();
    line.extend_from_slice(&[0x55, 0xaa, 0x13, 0x00]); // noise, then a delimiter: 1 bad frame
    line.extend_from_slice(&good_a[..20]); // a frame cut short …
    line.push(0x00); // … by the line resetting: 1 bad frame
    line.extend_from_slice(&good_a);
    line.extend_from_slice(&[0x42; 90]); // longer than any frame: 1 bad frame
    line.push(0x00);
    line.extend_from_slice(&unknown_kind_frame(9)); // good CRC, unknown kind: 1 bad frame
    line.extend_from_slice(&good_b);
    assert_eq!(pty.write(&line).unwrap(), line.len());

    let mut got = Vec::new();
    wait_until(
        Duration::from_secs(5),
        "both valid telemetry frames",
        || {
            telemetry_sub.drain(|t| got.push(t.firmware_time_us));
            (got.len() >= 2).then_some(())
        },
    );
    assert_eq!(got, [1_000, 21_000], "exactly the valid frames, in order");
    let errors = wait_until(
        Duration::from_secs(3),
        "bridge stats counting 4 bad frames",
        || {
            let mut errors = None;
            stats_sub.drain(|s| {
                if s.process.as_str() == "bridge" {
                    errors = Some(s.errors);
                }
            });
            errors.filter(|&e| e >= 4)
        },
    );
    println!("bridge counted {errors} errors for 4 bad frames");
}

#[test]
fn the_sim_counts_and_skips_garbage_and_answers_the_hello_after_it() {
    let run = Run::new("garbage-sim");
    let mut sim = run.sim(&[]);
    // The test is the PC: it opens the port the sim created (raw mode is set on the tty).
    let mut port = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(run.port())
        .unwrap();
    let hello = frame(
        5,
        ToRobot::Hello {
            version: PROTOCOL_VERSION,
        },
    );
    let mut line = vec![0x00, 0xde, 0xad, 0xbe, 0xef, 0x00];
    line.extend_from_slice(&hello[..4]); // truncated
    line.push(0x00);
    line.extend_from_slice(&unknown_kind_frame(6)); // → Nack UnknownKind
    line.extend_from_slice(&hello);
    port.write_all(&line).unwrap();
    let start = Instant::now();
    let mut dec = Decoder::<FromRobot>::new();
    let mut answers = Vec::new();
    let mut buf = [0u8; 128];
    while answers.len() < 2 && start.elapsed() < Duration::from_secs(5) {
        // The sim answers at 38400 baud: these reads block until bytes arrive.
        let n = port.read(&mut buf).unwrap();
        for &b in &buf[..n] {
            if let Some(Ok(p)) = dec.push(b) {
                answers.push(p.msg);
            }
        }
    }
    assert!(
        matches!(
            answers[0],
            FromRobot::Nack {
                seq: 6,
                reason: NackReason::UnknownKind
            }
        ),
        "{answers:?}"
    );
    assert!(
        matches!(
            answers[1],
            FromRobot::HelloAck {
                accepted: true,
                version: PROTOCOL_VERSION,
                ..
            }
        ),
        "{answers:?}"
    );
    drop(port);
    assert_eq!(sim.terminate(), Some(0));
    let log = std::fs::read_to_string(&sim.log).unwrap();
    assert!(log.contains("3 bad frames from the PC"), "{log}");
}

/// The line's speed is real: a burst of Pings keeps the robot → PC direction busy, so the
/// Pongs arrive one wire time apart — 15 bytes at 38400 baud 8N1 = 3.906 ms (SPEC §9) — though
/// a pty itself would deliver them all at once.
#[test]
fn the_sim_carries_bytes_at_the_baud_rate() {
    let run = Run::new("baud");
    let _sim = run.sim(&[]);
    let mut port = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(run.port())
        .unwrap();
    let mut burst = Vec::new();
    for i in 0..25u16 {
        burst.extend_from_slice(&frame(
            100 + i,
            ToRobot::Ping {
                pc_time_us: u32::from(i),
            },
        ));
    }
    let pong_bytes = frame(
        1,
        FromRobot::Pong {
            pc_time_us: 0,
            firmware_time_us: 0,
        },
    )
    .len();
    port.write_all(&burst).unwrap();
    let mut dec = Decoder::<FromRobot>::new();
    let mut arrivals = Vec::new();
    let mut buf = [0u8; 64];
    let start = Instant::now();
    while arrivals.len() < 25 && start.elapsed() < Duration::from_secs(5) {
        let n = port.read(&mut buf).unwrap();
        let now = Instant::now();
        for &b in &buf[..n] {
            if let Some(Ok(Packet {
                msg: FromRobot::Pong { .. },
                ..
            })) = dec.push(b)
            {
                arrivals.push(now);
            }
        }
    }
    assert_eq!(arrivals.len(), 25, "every ping answered");
    // Skip the first few: until the robot→PC direction is saturated the pongs follow the
    // pings (11 bytes, 2.86 ms apart).
    // The mean gap over the whole saturated stretch: a busy machine delays single reads
    // (one gap long, the next short), not the rate the line carries bytes at.
    let stretch = &arrivals[5..];
    let gaps = (stretch.len() - 1) as f64;
    let mean = (stretch[stretch.len() - 1] - stretch[0]).as_secs_f64() * 1e3 / gaps;
    let expected = pong_bytes as f64 * 10.0 / 38_400.0 * 1e3;
    println!(
        "pong ({pong_bytes} B) every {mean:.3} ms (mean of {gaps} gaps), line model {expected:.3} ms"
    );
    assert!(
        (mean - expected).abs() < 0.1 * expected,
        "{mean:.3} ms vs {expected:.3} ms"
    );
    // And the whole burst took at least its wire time: 25 pongs cannot cross faster.
    let total = (arrivals[24] - start).as_secs_f64() * 1e3;
    assert!(
        total >= 25.0 * expected * 0.95,
        "{total:.1} ms for 25 pongs"
    );
}
