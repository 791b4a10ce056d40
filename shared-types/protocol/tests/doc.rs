//! `docs/protocol.md` cannot drift from the code: its hex examples are what the encoder
//! produces (and decode back to the packets it shows, as `Debug` prints them), and its budget
//! tables are the encoder's sizes and wire times.

use std::collections::BTreeMap;

use momac_protocol::{
    BAUD, BiasQ16, Command, Decoder, FromRobot, Law, LawConfig, MAX_FRAME_BYTES,
    MAX_RAW_FRAME_BYTES, Message, NackReason, NodeState, Packet, Telemetry, ToRobot, crc16, encode,
    wire_time_ns,
};

const DOC: &str = include_str!("../../../docs/protocol.md");

/// A packet of either direction.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Any {
    To(Packet<ToRobot>),
    From(Packet<FromRobot>),
}

impl Any {
    fn kind(&self) -> u8 {
        match self {
            Any::To(p) => p.msg.kind(),
            Any::From(p) => p.msg.kind(),
        }
    }
    fn body_len(&self) -> usize {
        match self {
            Any::To(p) => p.msg.body_len(),
            Any::From(p) => p.msg.body_len(),
        }
    }
    fn wire(&self) -> Vec<u8> {
        let mut out = [0u8; MAX_FRAME_BYTES];
        let n = match self {
            Any::To(p) => encode(p, &mut out),
            Any::From(p) => encode(p, &mut out),
        };
        out[..n].to_vec()
    }
    /// The frame before COBS, built field by field here (not by the encoder).
    fn raw(&self) -> Vec<u8> {
        let (seq, mut body) = match self {
            Any::To(p) => (p.seq, vec![0u8; p.msg.body_len()]),
            Any::From(p) => (p.seq, vec![0u8; p.msg.body_len()]),
        };
        match self {
            Any::To(p) => p.msg.write_body(&mut body),
            Any::From(p) => p.msg.write_body(&mut body),
        }
        let mut raw = vec![self.kind()];
        raw.extend_from_slice(&seq.to_le_bytes());
        raw.extend_from_slice(&body);
        let crc = crc16(&raw);
        raw.extend_from_slice(&crc.to_le_bytes());
        raw
    }
    fn debug(&self) -> String {
        match self {
            Any::To(p) => format!("{p:?}"),
            Any::From(p) => format!("{p:?}"),
        }
    }
    /// Decodes `wire` with the decoder of this packet's direction.
    fn decode_same_direction(&self, wire: &[u8]) -> Vec<Any> {
        let mut out = Vec::new();
        match self {
            Any::To(_) => Decoder::<ToRobot>::new().feed(wire, |r| out.push(Any::To(r.unwrap()))),
            Any::From(_) => {
                Decoder::<FromRobot>::new().feed(wire, |r| out.push(Any::From(r.unwrap())))
            }
        }
        out
    }
    fn direction(&self) -> &'static str {
        match self {
            Any::To(_) => "PC → robot",
            Any::From(_) => "robot → PC",
        }
    }
    fn name(&self) -> &'static str {
        match self {
            Any::To(p) => match p.msg {
                ToRobot::Hello { .. } => "Hello",
                ToRobot::Command(_) => "Command",
                ToRobot::SetLaw(_) => "SetLaw",
                ToRobot::Stop => "Stop",
                ToRobot::Ping { .. } => "Ping",
            },
            Any::From(p) => match p.msg {
                FromRobot::HelloAck { .. } => "HelloAck",
                FromRobot::Ack { .. } => "Ack",
                FromRobot::Nack { .. } => "Nack",
                FromRobot::Telemetry(_) => "Telemetry",
                FromRobot::Pong { .. } => "Pong",
            },
        }
    }
}

/// The doc's examples, by name: one per kind.
fn examples() -> BTreeMap<&'static str, Any> {
    let to = |seq, msg| Any::To(Packet { seq, msg });
    let from = |seq, msg| Any::From(Packet { seq, msg });
    let q16 = |x: f64| (x * 65536.0).round() as i32;
    BTreeMap::from([
        ("hello", to(1, ToRobot::Hello { version: 1 })),
        (
            "command",
            to(
                2,
                ToRobot::Command(Command {
                    wheel_ref_counts: [120, -80],
                    joint_ref_counts: [512, 300],
                    servo_pulse_us: [1500, 1200, 2000],
                    flags: momac_protocol::command_flags::ARM_ACTIVE,
                }),
            ),
        ),
        (
            "set_law",
            to(
                3,
                ToRobot::SetLaw(LawConfig {
                    node: momac_protocol::node::LINK1,
                    law: Law::PBias,
                    kp: 1200,
                    ki: 0,
                    // eq 7.40–7.41, link 1.
                    bias_minus: BiasQ16 {
                        slope_q16: q16(-0.4374),
                        offset_q16: q16(285.1043),
                    },
                    bias_plus: BiasQ16 {
                        slope_q16: q16(0.6933),
                        offset_q16: q16(-453.9456),
                    },
                }),
            ),
        ),
        ("stop", to(4, ToRobot::Stop)),
        (
            "ping",
            to(
                5,
                ToRobot::Ping {
                    pc_time_us: 123_456_789,
                },
            ),
        ),
        (
            "hello_ack",
            from(
                1,
                FromRobot::HelloAck {
                    version: 1,
                    accepted: true,
                    firmware_id: *b"momacsim",
                },
            ),
        ),
        (
            "ack",
            from(
                2,
                FromRobot::Ack {
                    acked_seq: 2,
                    firmware_time_us: 1_250_000,
                },
            ),
        ),
        (
            "nack",
            from(
                3,
                FromRobot::Nack {
                    seq: 7,
                    reason: NackReason::NotAgreed,
                },
            ),
        ),
        (
            "telemetry",
            from(
                4,
                FromRobot::Telemetry(Telemetry {
                    firmware_time_us: 1_260_000,
                    last_acked_seq: 2,
                    nodes: [
                        node(120, 118, 201, 35),
                        node(-80, -77, -140, -22),
                        node(512, 509, -96, 14),
                        node(300, 305, 88, 9),
                    ],
                    servo_pulse_us: [1500, 1200, 2000],
                    watchdog: 0,
                    laws: Telemetry::pack_laws(Law::PBias, Law::Pi),
                }),
            ),
        ),
        (
            "pong",
            from(
                5,
                FromRobot::Pong {
                    pc_time_us: 123_456_789,
                    firmware_time_us: 1_310_000,
                },
            ),
        ),
    ])
}

fn node(reference: i16, measured: i16, pwm: i16, current: i16) -> NodeState {
    NodeState {
        reference_counts: reference,
        measured_counts: measured,
        pwm,
        current_counts: current,
    }
}

/// One `example:` block of the doc: its `key: value` fields, continuation lines (indented)
/// joined with a space.
struct DocExample {
    line: usize,
    fields: BTreeMap<String, String>,
}

fn doc_examples() -> BTreeMap<String, DocExample> {
    let mut out = BTreeMap::new();
    let mut lines = DOC.lines().enumerate();
    while let Some((i, line)) = lines.next() {
        let Some(name) = line.strip_prefix("example: ") else {
            continue;
        };
        let mut fields: BTreeMap<String, String> = BTreeMap::new();
        let mut last: Option<String> = None;
        for (j, l) in lines.by_ref() {
            if l.starts_with("```") {
                break;
            }
            if l.starts_with(char::is_whitespace) {
                let key = last
                    .clone()
                    .unwrap_or_else(|| panic!("docs/protocol.md:{}: continuation first", j + 1));
                let v = fields.get_mut(&key).unwrap();
                v.push(' ');
                v.push_str(l.trim());
            } else {
                let (k, v) = l
                    .split_once(':')
                    .unwrap_or_else(|| panic!("docs/protocol.md:{}: not `key: value`", j + 1));
                fields.insert(k.to_string(), v.trim().to_string());
                last = Some(k.to_string());
            }
        }
        let prev = out.insert(
            name.trim().to_string(),
            DocExample {
                line: i + 1,
                fields,
            },
        );
        assert!(
            prev.is_none(),
            "docs/protocol.md:{}: example {name} twice",
            i + 1
        );
    }
    out
}

fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn parse_hex(s: &str, at: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|t| u8::from_str_radix(t, 16).unwrap_or_else(|_| panic!("{at}: bad hex byte {t:?}")))
        .collect()
}

fn squash(s: &str) -> String {
    s.chars().filter(|c| !c.is_whitespace()).collect()
}

#[test]
fn every_kind_has_exactly_one_example_in_the_doc() {
    let doc: Vec<String> = doc_examples().into_keys().collect();
    let code: Vec<String> = examples().into_keys().map(String::from).collect();
    assert_eq!(doc, code);
    let mut kinds: Vec<u8> = examples().values().map(Any::kind).collect();
    kinds.sort();
    kinds.dedup();
    assert_eq!(kinds.len(), 10, "one example per kind");
}

#[test]
fn doc_hex_examples_are_what_the_encoder_produces() {
    let examples = examples();
    for (name, ex) in doc_examples() {
        let at = format!("docs/protocol.md:{} (example {name})", ex.line);
        let packet = examples[name.as_str()];
        let field = |k: &str| {
            ex.fields
                .get(k)
                .unwrap_or_else(|| panic!("{at}: no `{k}:` line"))
        };
        assert_eq!(
            squash(field("packet")),
            squash(&packet.debug()),
            "{at}: packet"
        );
        let doc_raw = parse_hex(field("frame"), &at);
        assert_eq!(hex(&doc_raw), hex(&packet.raw()), "{at}: frame before COBS");
        let doc_wire = parse_hex(field("wire"), &at);
        assert_eq!(hex(&doc_wire), hex(&packet.wire()), "{at}: wire bytes");
        assert_eq!(
            packet.decode_same_direction(&doc_wire),
            [packet],
            "{at}: the doc's wire bytes decode to the doc's packet"
        );
    }
}

/// The rows of the markdown table between `<!-- name -->` and `<!-- /name -->`, header and
/// separator dropped, cells trimmed, with their line numbers.
fn table(name: &str) -> Vec<(usize, Vec<String>)> {
    let open = format!("<!-- {name} -->");
    let close = format!("<!-- /{name} -->");
    let start = DOC
        .lines()
        .position(|l| l.trim() == open)
        .unwrap_or_else(|| panic!("docs/protocol.md: no {open}"));
    DOC.lines()
        .enumerate()
        .skip(start + 1)
        .take_while(|(_, l)| l.trim() != close)
        .filter(|(_, l)| l.starts_with('|'))
        .skip(2)
        .map(|(i, l)| {
            let cells = l.trim().trim_matches('|').split('|');
            (i + 1, cells.map(|c| c.trim().to_string()).collect())
        })
        .collect()
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

#[test]
fn doc_frame_budget_table_is_the_encoders_sizes() {
    let examples = examples();
    let rows = table("budget:frames");
    assert_eq!(rows.len(), 10, "one row per kind");
    for (line, cells) in rows {
        let at = format!("docs/protocol.md:{line}");
        let packet = examples
            .values()
            .find(|p| p.name() == cells[0])
            .unwrap_or_else(|| panic!("{at}: no message {}", cells[0]));
        let wire = packet.wire().len();
        let expected = [
            packet.name().to_string(),
            packet.direction().to_string(),
            format!("0x{:02x}", packet.kind()),
            packet.body_len().to_string(),
            packet.raw().len().to_string(),
            wire.to_string(),
            format!("{:.2}", ms(wire_time_ns(wire, BAUD))),
        ];
        assert_eq!(cells, expected, "{at}");
    }
    assert!(DOC.contains(&format!("`MAX_FRAME_BYTES` = {MAX_FRAME_BYTES}")));
    assert!(DOC.contains(&format!("`MAX_RAW_FRAME_BYTES` = {MAX_RAW_FRAME_BYTES}")));
}

#[test]
fn doc_cycle_budget_table_adds_up() {
    let examples = examples();
    let rows = table("budget:cycle");
    assert_eq!(rows.len(), 4);
    for (line, cells) in rows {
        let at = format!("docs/protocol.md:{line}");
        let period_ms: f64 = cells[1].parse().unwrap_or_else(|_| panic!("{at}: period"));
        let mut bytes = 0;
        for term in cells[3].split(" + ") {
            let (count, name) = term
                .split_once(' ')
                .unwrap_or_else(|| panic!("{at}: `{term}` is not `N Kind`"));
            let count: usize = count.parse().unwrap_or_else(|_| panic!("{at}: count"));
            let packet = examples
                .values()
                .find(|p| p.name() == name)
                .unwrap_or_else(|| panic!("{at}: no message {name}"));
            assert_eq!(
                packet.direction(),
                cells[0],
                "{at}: {name} is not {}",
                cells[0]
            );
            bytes += count * packet.wire().len();
        }
        let wire_ms = ms(wire_time_ns(bytes, BAUD));
        assert!(wire_ms < period_ms, "{at}: does not fit its period");
        let expected = [
            bytes.to_string(),
            format!("{wire_ms:.2}"),
            format!("{:.1}", 100.0 * wire_ms / period_ms),
            format!("{:.2}", period_ms - wire_ms),
        ];
        assert_eq!(cells[4..8], expected, "{at}");
    }
}
