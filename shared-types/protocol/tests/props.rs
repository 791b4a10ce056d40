//! Property tests: encode∘decode is the identity for every packet of both directions, and the
//! decoder survives garbage, truncation and bit errors, resynchronising at every delimiter.

use momac_protocol::{
    BiasQ16, Command, DELIMITER, DecodeError, Decoder, FromRobot, Law, LawConfig, MAX_FRAME_BYTES,
    Message, NackReason, NodeState, Packet, Telemetry, ToRobot, encode,
};
use proptest::prelude::*;

fn law() -> impl Strategy<Value = Law> {
    prop_oneof![Just(Law::Pi), Just(Law::PBias)]
}

fn bias() -> impl Strategy<Value = BiasQ16> {
    (any::<i32>(), any::<i32>()).prop_map(|(slope_q16, offset_q16)| BiasQ16 {
        slope_q16,
        offset_q16,
    })
}

fn to_robot() -> impl Strategy<Value = ToRobot> {
    prop_oneof![
        any::<u8>().prop_map(|version| ToRobot::Hello { version }),
        (
            any::<[i16; 2]>(),
            any::<[u16; 2]>(),
            any::<[u16; 3]>(),
            any::<u8>()
        )
            .prop_map(|(w, j, s, flags)| ToRobot::Command(Command {
                wheel_ref_counts: w,
                joint_ref_counts: j,
                servo_pulse_us: s,
                flags,
            })),
        (0..4u8, law(), any::<u32>(), any::<u32>(), bias(), bias()).prop_map(
            |(node, law, kp, ki, bias_minus, bias_plus)| ToRobot::SetLaw(LawConfig {
                node,
                law,
                kp,
                ki,
                bias_minus,
                bias_plus,
            })
        ),
        Just(ToRobot::Stop),
        any::<u32>().prop_map(|pc_time_us| ToRobot::Ping { pc_time_us }),
    ]
}

fn nack_reason() -> impl Strategy<Value = NackReason> {
    prop_oneof![
        Just(NackReason::NotAgreed),
        Just(NackReason::BadValue),
        Just(NackReason::UnknownKind),
        Just(NackReason::BadLength),
        Just(NackReason::LawNotSupported),
    ]
}

fn node_state() -> impl Strategy<Value = NodeState> {
    any::<[i16; 4]>().prop_map(|[r, m, p, c]| NodeState {
        reference_counts: r,
        measured_counts: m,
        pwm: p,
        current_counts: c,
    })
}

fn from_robot() -> impl Strategy<Value = FromRobot> {
    prop_oneof![
        (any::<u8>(), any::<bool>(), any::<[u8; 8]>()).prop_map(
            |(version, accepted, firmware_id)| FromRobot::HelloAck {
                version,
                accepted,
                firmware_id,
            }
        ),
        (any::<u16>(), any::<u32>()).prop_map(|(acked_seq, firmware_time_us)| FromRobot::Ack {
            acked_seq,
            firmware_time_us,
        }),
        (any::<u16>(), nack_reason()).prop_map(|(seq, reason)| FromRobot::Nack { seq, reason }),
        (
            any::<u32>(),
            any::<u16>(),
            [node_state(), node_state(), node_state(), node_state()],
            any::<[u16; 3]>(),
            any::<u8>(),
            law(),
            law()
        )
            .prop_map(|(t, acked, nodes, servo, watchdog, l1, l2)| {
                FromRobot::Telemetry(Telemetry {
                    firmware_time_us: t,
                    last_acked_seq: acked,
                    nodes,
                    servo_pulse_us: servo,
                    watchdog,
                    laws: Telemetry::pack_laws(l1, l2),
                })
            }),
        (any::<u32>(), any::<u32>()).prop_map(|(pc_time_us, firmware_time_us)| FromRobot::Pong {
            pc_time_us,
            firmware_time_us,
        }),
    ]
}

fn packet<M: Message>(msg: impl Strategy<Value = M>) -> impl Strategy<Value = Packet<M>> {
    (any::<u16>(), msg).prop_map(|(seq, msg)| Packet { seq, msg })
}

fn wire<M: Message>(p: &Packet<M>) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME_BYTES];
    let n = encode(p, &mut out);
    out[..n].to_vec()
}

/// Bytes with many zeros (one in eight on average) and many 0x01/0xFF (COBS edge codes), so
/// that garbage makes short frames that reach the CRC and length checks, not only overlong ones.
fn garbage(max_len: usize) -> impl Strategy<Value = Vec<u8>> {
    // A plain byte vector mapped (cheap to generate and shrink, unlike a per-byte union).
    prop::collection::vec(any::<u8>(), 0..max_len).prop_map(|bytes| {
        bytes
            .into_iter()
            .map(|b| match b {
                0..=31 => 0,
                32..=47 => 1,
                48..=63 => 0xFF,
                _ => b,
            })
            .collect()
    })
}

type Results<M> = Vec<Result<Packet<M>, DecodeError>>;

fn decode_all<M: Message>(bytes: &[u8]) -> (Results<M>, Decoder<M>) {
    let mut d = Decoder::<M>::new();
    let mut out = Vec::new();
    d.feed(bytes, |r| out.push(r));
    (out, d)
}

/// The delimiter-terminated, non-empty segments of `bytes` (a trailing unterminated one is
/// still pending in the decoder and has no result yet).
fn terminated_segments(bytes: &[u8]) -> Vec<&[u8]> {
    let mut segs: Vec<&[u8]> = bytes.split(|&b| b == DELIMITER).collect();
    segs.pop(); // after the last delimiter: unterminated (or empty)
    segs.into_iter().filter(|s| !s.is_empty()).collect()
}

/// The checks that hold for any input: the stream's results are exactly the results of its
/// delimiter-terminated segments decoded one by one (the decoder carries nothing across a
/// delimiter), every frame is counted once, `bytes_discarded` is the bytes of the rejected
/// segments, and every packet decoded re-encodes to a frame that decodes to it.
fn check_any_input<M: Message + Eq>(bytes: &[u8]) -> Result<Results<M>, TestCaseError> {
    let (results, d) = decode_all::<M>(bytes);
    let segs = terminated_segments(bytes);
    prop_assert_eq!(results.len(), segs.len());
    let mut discarded = 0u64;
    for (seg, r) in segs.iter().zip(&results) {
        let mut alone = seg.to_vec();
        alone.push(DELIMITER);
        let (single, _) = decode_all::<M>(&alone);
        prop_assert_eq!(&single, &vec![*r]);
        match r {
            Ok(p) => prop_assert_eq!(decode_all::<M>(&wire(p)).0, vec![Ok(*p)]),
            Err(_) => discarded += seg.len() as u64,
        }
    }
    let c = d.counts();
    prop_assert_eq!(c.frames_ok + c.bad_frames(), results.len() as u64);
    prop_assert_eq!(
        c.frames_ok,
        results.iter().filter(|r| r.is_ok()).count() as u64
    );
    prop_assert_eq!(c.bytes_discarded, discarded);
    Ok(results)
}

/// The positions of `wire` (an encoded frame with its delimiter) that hold COBS data bytes,
/// not code bytes.
fn data_positions(wire: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut code_at = 0;
    while code_at < wire.len() - 1 {
        let code = usize::from(wire[code_at]);
        out.extend(code_at + 1..code_at + code);
        code_at += code;
    }
    out
}

#[derive(Debug, Clone)]
enum Chunk<M> {
    Frame(Packet<M>),
    Garbage(Vec<u8>),
}

fn chunks<M: Message>(
    msg: impl Strategy<Value = M> + 'static,
) -> impl Strategy<Value = Vec<Chunk<M>>> {
    prop::collection::vec(
        prop_oneof![
            3 => packet(msg).prop_map(Chunk::Frame),
            1 => garbage(40).prop_map(Chunk::Garbage),
        ],
        0..24,
    )
}

/// Garbage between frames: every frame whose previous byte on the line is a delimiter (or
/// that starts the stream) is decoded, in order; garbage costs only the frame it runs into.
fn check_interleaved<M: Message + Eq>(chunks: &[Chunk<M>]) -> Result<(), TestCaseError> {
    let mut stream = Vec::new();
    let mut untouched = Vec::new();
    let mut touched = 0;
    for c in chunks {
        match c {
            Chunk::Frame(p) => {
                if stream.last().is_none_or(|&b| b == DELIMITER) {
                    untouched.push(*p);
                } else {
                    touched += 1;
                }
                stream.extend_from_slice(&wire(p));
            }
            Chunk::Garbage(g) => stream.extend_from_slice(g),
        }
    }
    let results = check_any_input::<M>(&stream)?;
    let ok: Vec<Packet<M>> = results.iter().filter_map(|r| r.ok()).collect();
    // `untouched` is a subsequence of `ok` (garbage can, once in 65536, pass a CRC: extra
    // packets are allowed, missing ones are not).
    let mut it = ok.iter();
    for p in &untouched {
        prop_assert!(it.any(|q| q == p), "lost untouched frame {:?}", p);
    }
    // A frame garbage ran into is lost, and counted as bad (it ends at its own delimiter).
    prop_assert!(results.iter().filter(|r| r.is_err()).count() >= touched);
    Ok(())
}

proptest! {
    #[test]
    fn to_robot_encode_decode_is_identity(p in packet(to_robot())) {
        let w = wire(&p);
        prop_assert_eq!(w.len(), p.msg.encoded_len());
        prop_assert!(w.len() <= MAX_FRAME_BYTES);
        prop_assert_eq!(w.iter().position(|&b| b == DELIMITER), Some(w.len() - 1));
        let (r, d) = decode_all::<ToRobot>(&w);
        prop_assert_eq!(r, vec![Ok(p)]);
        prop_assert_eq!(d.counts().frames_ok, 1);
        prop_assert_eq!(d.counts().bad_frames(), 0);
        prop_assert!(!d.in_frame());
    }

    #[test]
    fn from_robot_encode_decode_is_identity(p in packet(from_robot())) {
        let w = wire(&p);
        prop_assert_eq!(w.len(), p.msg.encoded_len());
        prop_assert!(w.len() <= MAX_FRAME_BYTES);
        prop_assert_eq!(w.iter().position(|&b| b == DELIMITER), Some(w.len() - 1));
        let (r, d) = decode_all::<FromRobot>(&w);
        prop_assert_eq!(r, vec![Ok(p)]);
        prop_assert_eq!(d.counts().frames_ok, 1);
        prop_assert_eq!(d.counts().bad_frames(), 0);
    }

    #[test]
    fn back_to_back_frames_all_decode(ps in prop::collection::vec(packet(from_robot()), 0..40)) {
        let stream: Vec<u8> = ps.iter().flat_map(wire).collect();
        let (r, d) = decode_all::<FromRobot>(&stream);
        prop_assert_eq!(r, ps.iter().map(|p| Ok(*p)).collect::<Vec<_>>());
        prop_assert_eq!(d.counts().bytes_discarded, 0);
    }

    #[test]
    fn garbage_between_to_robot_frames_costs_only_the_frame_it_touches(
        c in chunks(to_robot())
    ) {
        check_interleaved(&c)?;
    }

    #[test]
    fn garbage_between_from_robot_frames_costs_only_the_frame_it_touches(
        c in chunks(from_robot())
    ) {
        check_interleaved(&c)?;
    }

    #[test]
    fn a_truncated_frame_costs_itself_and_the_frame_it_runs_into(
        a in packet(to_robot()),
        b in packet(to_robot()),
        c in packet(to_robot()),
        cut in 0.0..1.0f64,
    ) {
        let wa = wire(&a);
        // Keep 1..=len−2 bytes: at least one, and at least the last data byte is cut off.
        let keep = 1 + (cut * (wa.len() - 2) as f64) as usize;
        let keep = keep.min(wa.len() - 2);

        // The sender went away mid-frame and the next frame follows directly: the two merge
        // into one bad frame, and the frame after that decodes.
        let mut stream = wa[..keep].to_vec();
        stream.extend_from_slice(&wire(&b));
        stream.extend_from_slice(&wire(&c));
        let r = check_any_input::<ToRobot>(&stream)?;
        prop_assert_eq!(r.len(), 2);
        prop_assert_eq!(r[1], Ok(c));

        // The sender reopened the port and wrote its lone delimiter first: only the
        // truncated frame is lost, always as an error (a strict prefix of a frame is too
        // short for its kind even if its last two bytes happen to match a CRC).
        let mut stream = wa[..keep].to_vec();
        stream.push(DELIMITER);
        stream.extend_from_slice(&wire(&b));
        let r = check_any_input::<ToRobot>(&stream)?;
        prop_assert_eq!(r.len(), 2);
        prop_assert!(r[0].is_err(), "{:?}", r[0]);
        prop_assert_eq!(r[1], Ok(b));
    }

    #[test]
    fn a_flipped_data_bit_is_always_rejected(
        p in packet(from_robot()),
        pick in any::<prop::sample::Index>(),
        bit in 0..8u32,
        next in packet(from_robot()),
    ) {
        let mut w = wire(&p);
        let positions = data_positions(&w);
        let at = positions[pick.index(positions.len())];
        w[at] ^= 1 << bit;
        w.extend_from_slice(&wire(&next));
        let r = check_any_input::<FromRobot>(&w)?;
        // A data byte that became 0x00 splits the frame in two: both halves are rejected.
        // Otherwise it is one bit error in the frame, which CRC-16 always detects.
        prop_assert!(r.len() >= 2);
        for bad in &r[..r.len() - 1] {
            prop_assert!(bad.is_err(), "{:?}", bad);
        }
        prop_assert_eq!(*r.last().unwrap(), Ok(next));
    }

    #[test]
    fn any_bytes_never_panic_and_are_all_accounted_for(bytes in garbage(3000)) {
        check_any_input::<ToRobot>(&bytes)?;
        check_any_input::<FromRobot>(&bytes)?;
    }

    #[test]
    fn any_short_frame_with_a_valid_crc_is_accounted_for(
        kind in prop_oneof![1..=5u8, 0x81..=0x85u8, any::<u8>()],
        seq in any::<u16>(),
        body in prop::collection::vec(any::<u8>(), 0..60),
    ) {
        // Frames with a right CRC and arbitrary kind/body: reach the kind, length and value
        // checks, which random garbage rarely does.
        let mut raw = vec![kind];
        raw.extend_from_slice(&seq.to_le_bytes());
        raw.extend_from_slice(&body);
        let crc = momac_protocol::crc16(&raw);
        raw.extend_from_slice(&crc.to_le_bytes());
        let mut w = vec![0u8; momac_protocol::cobs::max_encoded_len(raw.len()) + 1];
        let n = momac_protocol::cobs::encode(&raw, &mut w);
        w.truncate(n);
        w.push(DELIMITER);
        let to = check_any_input::<ToRobot>(&w)?;
        let from = check_any_input::<FromRobot>(&w)?;
        for r in to.iter().map(|r| r.map(|_| ())).chain(from.iter().map(|r| r.map(|_| ()))) {
            match r {
                Ok(()) | Err(DecodeError::UnknownKind { .. })
                | Err(DecodeError::BadLength { .. }) | Err(DecodeError::BadValue { .. })
                | Err(DecodeError::Overlong { .. }) => {}
                Err(e) => prop_assert!(false, "a frame with a valid CRC gave {e}"),
            }
        }
        // No frame is both directions' message.
        prop_assert!(!(to[0].is_ok() && from[0].is_ok()));
    }
}
