//! The messages: what the PC sends ([`ToRobot`]), what the robot answers ([`FromRobot`]), and
//! their bodies' byte layouts (`docs/protocol.md` has the same layouts as tables).
//!
//! Every integer is little-endian. A body is written and read field by field (no `repr(C)`
//! transmute): the layout is the wire's, independent of the host's padding and endianness.

use core::fmt::Debug;

/// Kind bytes. PC → robot kinds have the high bit clear, robot → PC kinds have it set, so a
/// frame that reaches the wrong decoder (a loopback, crossed wires) is an unknown kind, not a
/// misread message.
pub mod kind {
    /// [`ToRobot::Hello`](super::ToRobot::Hello).
    pub const HELLO: u8 = 0x01;
    /// [`ToRobot::Command`](super::ToRobot::Command).
    pub const COMMAND: u8 = 0x02;
    /// [`ToRobot::SetLaw`](super::ToRobot::SetLaw).
    pub const SET_LAW: u8 = 0x03;
    /// [`ToRobot::Stop`](super::ToRobot::Stop).
    pub const STOP: u8 = 0x04;
    /// [`ToRobot::Ping`](super::ToRobot::Ping).
    pub const PING: u8 = 0x05;
    /// [`FromRobot::HelloAck`](super::FromRobot::HelloAck).
    pub const HELLO_ACK: u8 = 0x81;
    /// [`FromRobot::Ack`](super::FromRobot::Ack).
    pub const ACK: u8 = 0x82;
    /// [`FromRobot::Nack`](super::FromRobot::Nack).
    pub const NACK: u8 = 0x83;
    /// [`FromRobot::Telemetry`](super::FromRobot::Telemetry).
    pub const TELEMETRY: u8 = 0x84;
    /// [`FromRobot::Pong`](super::FromRobot::Pong).
    pub const PONG: u8 = 0x85;
}

/// Servo node indices: [`LawConfig::node`] and the index into [`Telemetry::nodes`] (the same
/// order as `momac_types::msg::telemetry::node`).
pub mod node {
    /// Left wheel (velocity PI on back-EMF counts).
    pub const LEFT_WHEEL: u8 = 0;
    /// Right wheel (velocity PI on back-EMF counts).
    pub const RIGHT_WHEEL: u8 = 1;
    /// Link 1, the shoulder (position loop on potentiometer counts).
    pub const LINK1: u8 = 2;
    /// Link 2, the elbow (position loop on potentiometer counts).
    pub const LINK2: u8 = 3;
    /// How many servo nodes there are.
    pub const COUNT: usize = 4;
}

/// Bits of [`Command::flags`]. Bits not listed are reserved: sent as 0, ignored by the robot.
pub mod command_flags {
    /// The joint references are to be followed; without it the arm holds where it is and
    /// `joint_ref_counts` are ignored.
    pub const ARM_ACTIVE: u8 = 1 << 0;
}

/// Bits of [`Telemetry::watchdog`]. Bits not listed are reserved: sent as 0, ignored by the PC.
pub mod watchdog_bits {
    /// The firmware watchdog fired: no Command, SetLaw or Stop for the watchdog time
    /// (250 ms by default), so the wheels were stopped and the arm holds. Cleared by the next
    /// applied Command.
    pub const FIRMWARE_TRIPPED: u8 = 1 << 0;
    /// A Stop is in force (wheels at zero, arm holding) until the next applied Command.
    pub const STOPPED: u8 = 1 << 1;
}

/// The largest gain the firmware accepts (`Kp`, `Ki`, both "per 256", Q8): with the error
/// clamped to ±1023 counts it keeps `Kp·e` below 2³⁰ in the node's 32-bit arithmetic (the
/// same bound as `momac_types::config::MAX_GAIN` and the simulator's firmware).
pub const MAX_GAIN: u32 = 1 << 20;

/// A servo node's control law (SPEC §6). The codes are those of `momac_types::msg::JointLaw`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Law {
    /// PI (eq 6.9): `u = Kp·e + Ki·Σe`. The only law of the wheel nodes.
    Pi = 1,
    /// Proportional with gravity/spring bias (eq 7.47–7.48): `u = Kp·e + u_bias^±(θ)`, the
    /// sign of `e` choosing the bias line. Link nodes only.
    PBias = 2,
}

impl Law {
    /// The wire code.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The law with wire code `code`, if there is one.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            1 => Some(Self::Pi),
            2 => Some(Self::PBias),
            _ => None,
        }
    }
}

/// Why the robot refused a frame ([`FromRobot::Nack`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum NackReason {
    /// No version agreed yet (no accepted Hello since the robot's reset): only Hello and Ping
    /// are answered. The PC must redo the handshake.
    NotAgreed = 1,
    /// A field holds a value the robot does not accept: an enum code it does not know, a node
    /// index ≥ 4, a gain above [`MAX_GAIN`], a bias line the node cannot evaluate in 32 bits.
    BadValue = 2,
    /// The frame's CRC was right but its kind is unknown to this firmware.
    UnknownKind = 3,
    /// The frame's CRC was right but its body has the wrong size for its kind.
    BadLength = 4,
    /// The law is not available on that node (wheels run PI only).
    LawNotSupported = 5,
}

impl NackReason {
    /// The wire code.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The reason with wire code `code`, if there is one.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            1 => Some(Self::NotAgreed),
            2 => Some(Self::BadValue),
            3 => Some(Self::UnknownKind),
            4 => Some(Self::BadLength),
            5 => Some(Self::LawNotSupported),
            _ => None,
        }
    }
}

/// One control period's references, PC → robot.
///
/// The firmware clamps what is its business to clamp (joint references to the ADC's 0..=1023
/// and the arm's limits, servo pulses to 1000..=2000 µs, wheel references to what the node's
/// loop can track); the decoder does not reject such values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct Command {
    /// Left and right wheel velocity references, back-EMF ADC counts (signed: + forward;
    /// eq 2.1–2.2 relate them to rad/s).
    pub wheel_ref_counts: [i16; 2],
    /// Link 1 and link 2 position references, potentiometer ADC counts 0..=1023
    /// (eq 6.10–6.11). Followed only with [`command_flags::ARM_ACTIVE`].
    pub joint_ref_counts: [u16; 2],
    /// Gripper pitch, roll and finger servo pulse widths, µs (1000..=2000).
    pub servo_pulse_us: [u16; 3],
    /// Bit set of [`command_flags`].
    pub flags: u8,
}

/// One bias line `u = slope·θ + offset` of the P + bias law (eq 7.40–7.43; θ in potentiometer
/// ADC counts, u in PWM counts), both coefficients in Q16 (units of 2⁻¹⁶), as the firmware
/// evaluates it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct BiasQ16 {
    /// Slope, 2⁻¹⁶ PWM counts per ADC count.
    pub slope_q16: i32,
    /// Offset, 2⁻¹⁶ PWM counts.
    pub offset_q16: i32,
}

/// A node's control law and gains, PC → robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LawConfig {
    /// Node index, one of [`node`] (0..=3). The decoder rejects ≥ 4.
    pub node: u8,
    /// The law. Wheels accept only [`Law::Pi`].
    pub law: Law,
    /// Proportional gain, per 256 (Q8), 0..=[`MAX_GAIN`].
    pub kp: u32,
    /// Integral gain, per 256 (Q8), 0..=[`MAX_GAIN`]. Unused by [`Law::PBias`].
    pub ki: u32,
    /// Bias line for a negative error (`u⁻`, eq 7.47). Unused by [`Law::Pi`].
    pub bias_minus: BiasQ16,
    /// Bias line for a positive error (`u⁺`, eq 7.48). Unused by [`Law::Pi`].
    pub bias_plus: BiasQ16,
}

impl LawConfig {
    /// The checks a robot makes before it applies the configuration, beyond what the decoder
    /// already guarantees: node in range, the law available on that node (wheels: PI only),
    /// gains ≤ [`MAX_GAIN`]. The bias lines' 32-bit bound is the firmware's own check.
    /// The bridge can call it before sending; the simulated firmware answers a failure with
    /// `Nack { reason }`.
    pub fn check(&self) -> Result<(), NackReason> {
        if usize::from(self.node) >= node::COUNT {
            return Err(NackReason::BadValue);
        }
        if self.node <= node::RIGHT_WHEEL && self.law != Law::Pi {
            return Err(NackReason::LawNotSupported);
        }
        if self.kp > MAX_GAIN || self.ki > MAX_GAIN {
            return Err(NackReason::BadValue);
        }
        Ok(())
    }
}

/// One servo node's loop state in [`Telemetry`]. Wheels: velocity in back-EMF ADC counts;
/// links: position in potentiometer ADC counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct NodeState {
    /// Reference the node is following, counts.
    pub reference_counts: i16,
    /// Measured value, counts.
    pub measured_counts: i16,
    /// Signed PWM effort, −512..=512 (+512 = +12 V).
    pub pwm: i16,
    /// Motor current, shunt ADC counts (0.01 Ω, gain 48).
    pub current_counts: i16,
}

/// What the main controller reports every firmware cycle, robot → PC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct Telemetry {
    /// The robot's clock, µs since its reset, wrapping at 2³² (71.6 min).
    pub firmware_time_us: u32,
    /// Sequence number of the last PC frame answered by an Ack; 0 before the first.
    pub last_acked_seq: u16,
    /// The four servo nodes, indexed by [`node`].
    pub nodes: [NodeState; 4],
    /// Gripper pitch, roll and finger pulse widths being output, µs.
    pub servo_pulse_us: [u16; 3],
    /// Bit set of [`watchdog_bits`].
    pub watchdog: u8,
    /// The links' active laws: link 1's [`Law`] code in bits 0–1, link 2's in bits 2–3,
    /// bits 4–7 zero ([`Telemetry::pack_laws`]). The decoder rejects any other value.
    pub laws: u8,
}

impl Telemetry {
    /// The [`Telemetry::laws`] byte for link 1 running `link1` and link 2 running `link2`.
    pub const fn pack_laws(link1: Law, link2: Law) -> u8 {
        link1.code() | (link2.code() << 2)
    }

    /// The law of `link` (0 = link 1, 1 = link 2), `None` for another index or a code that
    /// is not a [`Law`] (which a decoded telemetry never holds).
    pub const fn link_law(&self, link: usize) -> Option<Law> {
        if link > 1 {
            return None;
        }
        Law::from_code((self.laws >> (2 * link)) & 0b11)
    }
}

/// PC → robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ToRobot {
    /// Version handshake: the robot answers [`FromRobot::HelloAck`]. Until one is accepted it
    /// answers everything but Hello and Ping with `Nack(NotAgreed)`. Layout frozen across
    /// versions.
    Hello {
        /// The PC's [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION).
        version: u8,
    },
    /// The references of one control period; answered by [`FromRobot::Ack`].
    Command(Command),
    /// One node's law and gains; answered by [`FromRobot::Ack`] or `Nack`.
    SetLaw(LawConfig),
    /// Wheels to zero, arm holds, until the next Command; answered by [`FromRobot::Ack`].
    Stop,
    /// Clock probe; answered by [`FromRobot::Pong`] echoing `pc_time_us`. Layout frozen.
    Ping {
        /// The PC's clock when it sent the ping, µs (any epoch; echoed unchanged).
        pc_time_us: u32,
    },
}

/// Robot → PC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FromRobot {
    /// Answer to [`ToRobot::Hello`]. Layout frozen across versions.
    HelloAck {
        /// The robot's protocol version.
        version: u8,
        /// Whether the robot speaks the PC's version (then the session is agreed).
        accepted: bool,
        /// Firmware identification, ASCII, padded with zeros (e.g. `b"momacsim"`).
        firmware_id: [u8; 8],
    },
    /// A PC frame was decoded and applied. Sent at once, ahead of queued telemetry.
    Ack {
        /// The `seq` of the PC frame.
        acked_seq: u16,
        /// When it was applied, robot clock, µs.
        firmware_time_us: u32,
    },
    /// A PC frame was decoded (its CRC was right) but refused.
    Nack {
        /// The `seq` of the PC frame.
        seq: u16,
        /// Why.
        reason: NackReason,
    },
    /// Every firmware cycle, once a version is agreed.
    Telemetry(Telemetry),
    /// Answer to [`ToRobot::Ping`].
    Pong {
        /// The ping's `pc_time_us`, unchanged.
        pc_time_us: u32,
        /// When the ping was received, robot clock, µs.
        firmware_time_us: u32,
    },
}

/// Why a body did not decode (the decoder turns it into a
/// [`DecodeError`](crate::DecodeError) with the frame's kind and seq).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BodyError {
    /// No message of this direction has the kind.
    UnknownKind,
    /// The body has the wrong size for its kind.
    BadLength {
        /// The size the kind's body has, bytes.
        expected: usize,
    },
    /// A field holds a value outside its code set.
    BadValue {
        /// The field, as named in `docs/protocol.md`.
        field: &'static str,
    },
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for super::ToRobot {}
    impl Sealed for super::FromRobot {}
}

/// A message of one direction: [`ToRobot`] or [`FromRobot`] (sealed: the wire format is
/// this crate's).
pub trait Message: sealed::Sealed + Copy + Debug + PartialEq {
    /// The largest body of this direction, bytes.
    const MAX_BODY_BYTES: usize;
    /// The kind byte.
    fn kind(&self) -> u8;
    /// The body's size, bytes (fixed per kind).
    fn body_len(&self) -> usize;
    /// The body size of kind `kind`, `None` for a kind not of this direction.
    fn body_len_for_kind(kind: u8) -> Option<usize>;
    /// Writes the body into `out`, which is exactly [`Message::body_len`] bytes.
    fn write_body(&self, out: &mut [u8]);
    /// Reads a message of kind `kind` from `body` (any length: checked here).
    fn read_body(kind: u8, body: &[u8]) -> Result<Self, BodyError>;
    /// The frame's size on the wire, bytes: COBS-encoded kind + seq + body + CRC, and the
    /// trailing delimiter.
    fn encoded_len(&self) -> usize {
        crate::frame::encoded_len_for_body(self.body_len())
    }
}

/// Little-endian writer over a body of exactly the right size.
struct Writer<'a> {
    out: &'a mut [u8],
    at: usize,
}

impl<'a> Writer<'a> {
    fn new(out: &'a mut [u8]) -> Self {
        Self { out, at: 0 }
    }
    fn bytes(&mut self, bytes: &[u8]) -> &mut Self {
        self.out[self.at..self.at + bytes.len()].copy_from_slice(bytes);
        self.at += bytes.len();
        self
    }
    fn u8(&mut self, v: u8) -> &mut Self {
        self.bytes(&[v])
    }
    fn u16(&mut self, v: u16) -> &mut Self {
        self.bytes(&v.to_le_bytes())
    }
    fn i16(&mut self, v: i16) -> &mut Self {
        self.bytes(&v.to_le_bytes())
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        self.bytes(&v.to_le_bytes())
    }
    fn i32(&mut self, v: i32) -> &mut Self {
        self.bytes(&v.to_le_bytes())
    }
    /// Checks (in debug builds) that the body was filled exactly: a layout bug, not input.
    fn done(&self) {
        debug_assert_eq!(self.at, self.out.len(), "body layout and body_len disagree");
    }
}

/// Little-endian reader over a body whose length was checked against its kind first, so that
/// every read is in bounds.
struct Reader<'a> {
    body: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    /// A reader if `body` has exactly `expected` bytes.
    fn exact(body: &'a [u8], expected: usize) -> Result<Self, BodyError> {
        if body.len() == expected {
            Ok(Self { body, at: 0 })
        } else {
            Err(BodyError::BadLength { expected })
        }
    }
    fn array<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0u8; N];
        a.copy_from_slice(&self.body[self.at..self.at + N]);
        self.at += N;
        a
    }
    fn u8(&mut self) -> u8 {
        self.array::<1>()[0]
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.array())
    }
    fn i16(&mut self) -> i16 {
        i16::from_le_bytes(self.array())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.array())
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.array())
    }
}

/// Body sizes, bytes (the layouts in `docs/protocol.md`).
mod body_len {
    pub const HELLO: usize = 1;
    pub const COMMAND: usize = 2 * 2 + 2 * 2 + 3 * 2 + 1;
    pub const SET_LAW: usize = 1 + 1 + 4 + 4 + 2 * (4 + 4);
    pub const STOP: usize = 0;
    pub const PING: usize = 4;
    pub const HELLO_ACK: usize = 1 + 1 + 8;
    pub const ACK: usize = 2 + 4;
    pub const NACK: usize = 2 + 1;
    pub const TELEMETRY: usize = 4 + 2 + 4 * (4 * 2) + 3 * 2 + 1 + 1;
    pub const PONG: usize = 4 + 4;
}

const fn max(a: usize, b: usize) -> usize {
    if a > b { a } else { b }
}

impl Message for ToRobot {
    const MAX_BODY_BYTES: usize = max(
        max(body_len::HELLO, body_len::COMMAND),
        max(max(body_len::SET_LAW, body_len::STOP), body_len::PING),
    );

    fn kind(&self) -> u8 {
        match self {
            Self::Hello { .. } => kind::HELLO,
            Self::Command(_) => kind::COMMAND,
            Self::SetLaw(_) => kind::SET_LAW,
            Self::Stop => kind::STOP,
            Self::Ping { .. } => kind::PING,
        }
    }

    fn body_len(&self) -> usize {
        // Every kind of ours is known.
        Self::body_len_for_kind(self.kind()).unwrap_or(0)
    }

    fn body_len_for_kind(kind: u8) -> Option<usize> {
        Some(match kind {
            kind::HELLO => body_len::HELLO,
            kind::COMMAND => body_len::COMMAND,
            kind::SET_LAW => body_len::SET_LAW,
            kind::STOP => body_len::STOP,
            kind::PING => body_len::PING,
            _ => return None,
        })
    }

    fn write_body(&self, out: &mut [u8]) {
        let mut w = Writer::new(out);
        match self {
            Self::Hello { version } => {
                w.u8(*version);
            }
            Self::Command(c) => {
                for &v in &c.wheel_ref_counts {
                    w.i16(v);
                }
                for &v in &c.joint_ref_counts {
                    w.u16(v);
                }
                for &v in &c.servo_pulse_us {
                    w.u16(v);
                }
                w.u8(c.flags);
            }
            Self::SetLaw(l) => {
                w.u8(l.node).u8(l.law.code()).u32(l.kp).u32(l.ki);
                for line in [l.bias_minus, l.bias_plus] {
                    w.i32(line.slope_q16).i32(line.offset_q16);
                }
            }
            Self::Stop => {}
            Self::Ping { pc_time_us } => {
                w.u32(*pc_time_us);
            }
        }
        w.done();
    }

    fn read_body(kind: u8, body: &[u8]) -> Result<Self, BodyError> {
        let expected = Self::body_len_for_kind(kind).ok_or(BodyError::UnknownKind)?;
        let mut r = Reader::exact(body, expected)?;
        Ok(match kind {
            kind::HELLO => Self::Hello { version: r.u8() },
            kind::COMMAND => Self::Command(Command {
                wheel_ref_counts: [r.i16(), r.i16()],
                joint_ref_counts: [r.u16(), r.u16()],
                servo_pulse_us: [r.u16(), r.u16(), r.u16()],
                flags: r.u8(),
            }),
            kind::SET_LAW => {
                let node = r.u8();
                if usize::from(node) >= node::COUNT {
                    return Err(BodyError::BadValue { field: "node" });
                }
                let law = Law::from_code(r.u8()).ok_or(BodyError::BadValue { field: "law" })?;
                Self::SetLaw(LawConfig {
                    node,
                    law,
                    kp: r.u32(),
                    ki: r.u32(),
                    bias_minus: BiasQ16 {
                        slope_q16: r.i32(),
                        offset_q16: r.i32(),
                    },
                    bias_plus: BiasQ16 {
                        slope_q16: r.i32(),
                        offset_q16: r.i32(),
                    },
                })
            }
            kind::STOP => Self::Stop,
            // PING: the only kind left that body_len_for_kind knows.
            _ => Self::Ping {
                pc_time_us: r.u32(),
            },
        })
    }
}

impl Message for FromRobot {
    const MAX_BODY_BYTES: usize = max(
        max(body_len::HELLO_ACK, body_len::ACK),
        max(max(body_len::NACK, body_len::TELEMETRY), body_len::PONG),
    );

    fn kind(&self) -> u8 {
        match self {
            Self::HelloAck { .. } => kind::HELLO_ACK,
            Self::Ack { .. } => kind::ACK,
            Self::Nack { .. } => kind::NACK,
            Self::Telemetry(_) => kind::TELEMETRY,
            Self::Pong { .. } => kind::PONG,
        }
    }

    fn body_len(&self) -> usize {
        Self::body_len_for_kind(self.kind()).unwrap_or(0)
    }

    fn body_len_for_kind(kind: u8) -> Option<usize> {
        Some(match kind {
            kind::HELLO_ACK => body_len::HELLO_ACK,
            kind::ACK => body_len::ACK,
            kind::NACK => body_len::NACK,
            kind::TELEMETRY => body_len::TELEMETRY,
            kind::PONG => body_len::PONG,
            _ => return None,
        })
    }

    fn write_body(&self, out: &mut [u8]) {
        let mut w = Writer::new(out);
        match self {
            Self::HelloAck {
                version,
                accepted,
                firmware_id,
            } => {
                w.u8(*version).u8(u8::from(*accepted)).bytes(firmware_id);
            }
            Self::Ack {
                acked_seq,
                firmware_time_us,
            } => {
                w.u16(*acked_seq).u32(*firmware_time_us);
            }
            Self::Nack { seq, reason } => {
                w.u16(*seq).u8(reason.code());
            }
            Self::Telemetry(t) => {
                w.u32(t.firmware_time_us).u16(t.last_acked_seq);
                for n in &t.nodes {
                    w.i16(n.reference_counts)
                        .i16(n.measured_counts)
                        .i16(n.pwm)
                        .i16(n.current_counts);
                }
                for &v in &t.servo_pulse_us {
                    w.u16(v);
                }
                w.u8(t.watchdog).u8(t.laws);
            }
            Self::Pong {
                pc_time_us,
                firmware_time_us,
            } => {
                w.u32(*pc_time_us).u32(*firmware_time_us);
            }
        }
        w.done();
    }

    fn read_body(kind: u8, body: &[u8]) -> Result<Self, BodyError> {
        let expected = Self::body_len_for_kind(kind).ok_or(BodyError::UnknownKind)?;
        let mut r = Reader::exact(body, expected)?;
        Ok(match kind {
            kind::HELLO_ACK => {
                let version = r.u8();
                let accepted = match r.u8() {
                    0 => false,
                    1 => true,
                    _ => return Err(BodyError::BadValue { field: "accepted" }),
                };
                Self::HelloAck {
                    version,
                    accepted,
                    firmware_id: r.array(),
                }
            }
            kind::ACK => Self::Ack {
                acked_seq: r.u16(),
                firmware_time_us: r.u32(),
            },
            kind::NACK => {
                let seq = r.u16();
                let reason =
                    NackReason::from_code(r.u8()).ok_or(BodyError::BadValue { field: "reason" })?;
                Self::Nack { seq, reason }
            }
            kind::TELEMETRY => {
                let firmware_time_us = r.u32();
                let last_acked_seq = r.u16();
                let nodes = [(); 4].map(|()| NodeState {
                    reference_counts: r.i16(),
                    measured_counts: r.i16(),
                    pwm: r.i16(),
                    current_counts: r.i16(),
                });
                let servo_pulse_us = [r.u16(), r.u16(), r.u16()];
                let watchdog = r.u8();
                let laws = r.u8();
                let t = Telemetry {
                    firmware_time_us,
                    last_acked_seq,
                    nodes,
                    servo_pulse_us,
                    watchdog,
                    laws,
                };
                if laws >> 4 != 0 || t.link_law(0).is_none() || t.link_law(1).is_none() {
                    return Err(BodyError::BadValue { field: "laws" });
                }
                Self::Telemetry(t)
            }
            // PONG: the only kind left that body_len_for_kind knows.
            _ => Self::Pong {
                pc_time_us: r.u32(),
                firmware_time_us: r.u32(),
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_sizes_are_the_documented_ones() {
        assert_eq!(body_len::COMMAND, 15);
        assert_eq!(body_len::SET_LAW, 26);
        assert_eq!(body_len::TELEMETRY, 46);
        assert_eq!(ToRobot::MAX_BODY_BYTES, 26);
        assert_eq!(FromRobot::MAX_BODY_BYTES, 46);
    }

    #[test]
    fn codes_round_trip_and_unknown_codes_are_none() {
        for law in [Law::Pi, Law::PBias] {
            assert_eq!(Law::from_code(law.code()), Some(law));
        }
        for reason in [
            NackReason::NotAgreed,
            NackReason::BadValue,
            NackReason::UnknownKind,
            NackReason::BadLength,
            NackReason::LawNotSupported,
        ] {
            assert_eq!(NackReason::from_code(reason.code()), Some(reason));
        }
        assert_eq!(Law::from_code(0), None);
        assert_eq!(Law::from_code(3), None);
        assert_eq!(NackReason::from_code(0), None);
        assert_eq!(NackReason::from_code(6), None);
    }

    #[test]
    fn pack_laws_puts_link1_low() {
        let t = Telemetry {
            laws: Telemetry::pack_laws(Law::PBias, Law::Pi),
            ..Telemetry::default()
        };
        assert_eq!(t.laws, 0b0110);
        assert_eq!(t.link_law(0), Some(Law::PBias));
        assert_eq!(t.link_law(1), Some(Law::Pi));
        assert_eq!(t.link_law(2), None);
        assert_eq!(Telemetry::default().link_law(0), None);
    }

    fn law(node: u8, law: Law, kp: u32, ki: u32) -> LawConfig {
        LawConfig {
            node,
            law,
            kp,
            ki,
            bias_minus: BiasQ16::default(),
            bias_plus: BiasQ16::default(),
        }
    }

    #[test]
    fn law_check_refuses_pbias_on_wheels_and_big_gains() {
        assert_eq!(law(node::LINK1, Law::PBias, 1200, 0).check(), Ok(()));
        assert_eq!(law(node::LEFT_WHEEL, Law::Pi, 400, 10).check(), Ok(()));
        assert_eq!(
            law(node::LINK2, Law::Pi, MAX_GAIN, MAX_GAIN).check(),
            Ok(())
        );
        for wheel in [node::LEFT_WHEEL, node::RIGHT_WHEEL] {
            assert_eq!(
                law(wheel, Law::PBias, 400, 0).check(),
                Err(NackReason::LawNotSupported)
            );
        }
        assert_eq!(
            law(node::LINK1, Law::Pi, MAX_GAIN + 1, 0).check(),
            Err(NackReason::BadValue)
        );
        assert_eq!(
            law(node::LINK1, Law::Pi, 0, MAX_GAIN + 1).check(),
            Err(NackReason::BadValue)
        );
        assert_eq!(law(4, Law::Pi, 1, 1).check(), Err(NackReason::BadValue));
    }

    #[test]
    fn bodies_round_trip_and_refuse_wrong_sizes() {
        let msgs = [
            ToRobot::Hello { version: 1 },
            ToRobot::Command(Command {
                wheel_ref_counts: [-300, 301],
                joint_ref_counts: [1023, 7],
                servo_pulse_us: [1000, 1500, 2000],
                flags: command_flags::ARM_ACTIVE,
            }),
            ToRobot::SetLaw(LawConfig {
                bias_minus: BiasQ16 {
                    slope_q16: -28_665,
                    offset_q16: 18_684_591,
                },
                ..law(node::LINK1, Law::PBias, 1200, 0)
            }),
            ToRobot::Stop,
            ToRobot::Ping { pc_time_us: 77 },
        ];
        for m in msgs {
            let mut body = [0u8; ToRobot::MAX_BODY_BYTES + 1];
            let n = m.body_len();
            m.write_body(&mut body[..n]);
            assert_eq!(ToRobot::read_body(m.kind(), &body[..n]), Ok(m));
            assert_eq!(
                ToRobot::read_body(m.kind(), &body[..n + 1]),
                Err(BodyError::BadLength { expected: n })
            );
            if n > 0 {
                assert_eq!(
                    ToRobot::read_body(m.kind(), &body[..n - 1]),
                    Err(BodyError::BadLength { expected: n })
                );
            }
            // The other direction does not know the kind.
            assert_eq!(
                FromRobot::read_body(m.kind(), &body[..n]),
                Err(BodyError::UnknownKind)
            );
        }
    }

    #[test]
    fn out_of_set_codes_are_bad_values() {
        let mut body = [0u8; body_len::SET_LAW];
        ToRobot::SetLaw(law(node::LINK2, Law::Pi, 1, 2)).write_body(&mut body);
        let mut bad = body;
        bad[0] = 4;
        assert_eq!(
            ToRobot::read_body(kind::SET_LAW, &bad),
            Err(BodyError::BadValue { field: "node" })
        );
        let mut bad = body;
        bad[1] = 0;
        assert_eq!(
            ToRobot::read_body(kind::SET_LAW, &bad),
            Err(BodyError::BadValue { field: "law" })
        );

        let mut body = [0u8; body_len::NACK];
        FromRobot::Nack {
            seq: 9,
            reason: NackReason::BadLength,
        }
        .write_body(&mut body);
        body[2] = 0;
        assert_eq!(
            FromRobot::read_body(kind::NACK, &body),
            Err(BodyError::BadValue { field: "reason" })
        );

        let mut body = [0u8; body_len::HELLO_ACK];
        body[1] = 2;
        assert_eq!(
            FromRobot::read_body(kind::HELLO_ACK, &body),
            Err(BodyError::BadValue { field: "accepted" })
        );

        let good = Telemetry {
            laws: Telemetry::pack_laws(Law::Pi, Law::PBias),
            ..Telemetry::default()
        };
        let mut body = [0u8; body_len::TELEMETRY];
        FromRobot::Telemetry(good).write_body(&mut body);
        assert_eq!(
            FromRobot::read_body(kind::TELEMETRY, &body),
            Ok(FromRobot::Telemetry(good))
        );
        for laws in [0x00, 0x03 | 0x04, 0x01 | 0x0C, 0x05 | 0x10, 0xFF] {
            body[body_len::TELEMETRY - 1] = laws;
            assert_eq!(
                FromRobot::read_body(kind::TELEMETRY, &body),
                Err(BodyError::BadValue { field: "laws" }),
                "laws {laws:#04x}"
            );
        }
    }
}
