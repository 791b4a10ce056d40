//! The serial protocol between the PC (`bridge`) and the robot's main controller (the real
//! one, or the simulator's firmware over a pseudo-terminal): COBS framing, CRC-16, a version
//! handshake, sequence numbers and acknowledgements (SPEC §9). `docs/protocol.md` is its
//! specification, with the byte layouts and the 38400-baud budget; this crate is the one
//! implementation both ends use.
//!
//! - [`ToRobot`] (PC → robot) and [`FromRobot`] (robot → PC) are the messages, each in a
//!   [`Packet`] with its sequence number.
//! - [`encode`] (or [`EncodedFrame`]) turns a packet into the bytes to write:
//!   `COBS(kind, seq, body, CRC-16) 0x00`.
//! - [`Decoder`] takes the bytes read, one at a time, and yields packets or
//!   [`DecodeError`]s, counting each kind of bad frame ([`DecodeCounts`]).
//!
//! Plain Rust: no I/O, no serial port, no IPC, and no allocation anywhere (fixed arrays
//! sized by [`MAX_FRAME_BYTES`] and [`MAX_RAW_FRAME_BYTES`]).
//!
//! ```
//! use momac_protocol::{
//!     Command, Decoder, FromRobot, MAX_FRAME_BYTES, Packet, SeqCounter, ToRobot, command_flags,
//!     encode,
//! };
//!
//! // PC side: encode a command.
//! let mut seq = SeqCounter::new();
//! let command = Packet {
//!     seq: seq.next_seq(),
//!     msg: ToRobot::Command(Command {
//!         wheel_ref_counts: [120, 80],
//!         joint_ref_counts: [512, 600],
//!         servo_pulse_us: [1500, 1500, 1000],
//!         flags: command_flags::ARM_ACTIVE,
//!     }),
//! };
//! let mut wire = [0u8; MAX_FRAME_BYTES];
//! let n = encode(&command, &mut wire);
//! assert_eq!(n, 22); // 5.73 ms at 38400 baud
//!
//! // Robot side: decode it, acknowledge it.
//! let mut decoder = Decoder::<ToRobot>::new();
//! let mut received = None;
//! decoder.feed(&wire[..n], |result| received = result.ok());
//! assert_eq!(received, Some(command));
//! let ack = Packet {
//!     seq: 1,
//!     msg: FromRobot::Ack { acked_seq: command.seq, firmware_time_us: 1_000 },
//! };
//! assert_eq!(ack.to_frame().as_bytes().len(), 13);
//! ```
#![warn(missing_docs)]

pub mod cobs;
pub mod crc;
mod frame;
mod message;

pub use crc::crc16;
pub use frame::{
    CRC_BYTES, DELIMITER, DecodeCounts, DecodeError, Decoder, EncodedFrame, HEADER_BYTES,
    MAX_BODY_BYTES, MAX_FRAME_BYTES, MAX_RAW_FRAME_BYTES, Packet, encode, encoded_len_for_body,
};
pub use message::{
    BiasQ16, BodyError, Command, FromRobot, Law, LawConfig, MAX_GAIN, Message, NackReason,
    NodeState, Telemetry, ToRobot, command_flags, kind, node, watchdog_bits,
};

/// The protocol version this crate speaks, exchanged by [`ToRobot::Hello`] /
/// [`FromRobot::HelloAck`]. Bump it on any change of a layout other than Hello, HelloAck,
/// Ping, Pong and Nack (whose layouts are frozen so that two versions can still tell each
/// other apart).
pub const PROTOCOL_VERSION: u8 = 1;

/// The line's rate, baud (SPEC §1, §9).
pub const BAUD: u32 = 38_400;

/// Bits per byte on the line: 8N1 is a start bit, 8 data bits and a stop bit.
pub const BITS_PER_BYTE: u32 = 10;

/// Time `bytes` take on a line at `baud` (8N1), ns, rounded to nearest: the physical floor
/// of a frame's latency. At 38400 baud a byte is 260 417 ns.
pub const fn wire_time_ns(bytes: usize, baud: u32) -> u64 {
    let bits = bytes as u64 * BITS_PER_BYTE as u64;
    (bits * 1_000_000_000 + baud as u64 / 2) / baud as u64
}

/// Whether sequence number `a` is newer than `b` (serial-number arithmetic, RFC 1982): `a`
/// is ahead of `b` by 1..=32767 modulo 2¹⁶. Correct across the wrap as long as the two are
/// less than half the space apart (32 768 frames: 11 minutes of commands at 20 ms).
pub const fn seq_newer(a: u16, b: u16) -> bool {
    let ahead = a.wrapping_sub(b);
    ahead != 0 && ahead < 0x8000
}

/// A sender's sequence counter: 1, 2, …, 65535, 1, … — it skips 0, which
/// [`Telemetry::last_acked_seq`] uses for "nothing acknowledged yet".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SeqCounter {
    last: u16,
}

impl SeqCounter {
    /// A counter whose first number is 1.
    pub const fn new() -> Self {
        Self { last: 0 }
    }

    /// The next sequence number.
    pub fn next_seq(&mut self) -> u16 {
        self.last = match self.last.wrapping_add(1) {
            0 => 1,
            n => n,
        };
        self.last
    }

    /// The number last returned (0 before the first).
    pub const fn last(&self) -> u16 {
        self.last
    }
}

/// Whether the robot clock went backwards from `previous_us` to `now_us` (both
/// `firmware_time_us` of successive telemetry or acks): the robot was reset and the PC must
/// redo the handshake. Wrap-safe: the clock's wrap at 2³² µs (71.6 min) is a small forward
/// step, not a step back.
pub const fn firmware_time_backwards(previous_us: u32, now_us: u32) -> bool {
    (now_us.wrapping_sub(previous_us) as i32) < 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seq_newer_handles_the_wrap() {
        assert!(seq_newer(2, 1));
        assert!(!seq_newer(1, 2));
        assert!(!seq_newer(5, 5));
        assert!(seq_newer(0, 65535));
        assert!(seq_newer(3, 65530));
        assert!(!seq_newer(65530, 3));
        assert!(seq_newer(32767, 0));
        assert!(!seq_newer(32768, 0));
    }

    #[test]
    fn seq_counter_starts_at_1_and_skips_0() {
        let mut c = SeqCounter::new();
        assert_eq!(c.last(), 0);
        assert_eq!(c.next_seq(), 1);
        assert_eq!(c.next_seq(), 2);
        let mut c = SeqCounter { last: 65534 };
        assert_eq!(c.next_seq(), 65535);
        assert_eq!(c.next_seq(), 1);
        assert!(seq_newer(1, 65535));
    }

    #[test]
    fn wire_time_at_38400() {
        assert_eq!(wire_time_ns(1, BAUD), 260_417);
        // SPEC §9: a 24-byte frame takes 6.25 ms.
        assert_eq!(wire_time_ns(24, BAUD), 6_250_000);
        assert_eq!(wire_time_ns(3840, BAUD), 1_000_000_000);
    }

    #[test]
    fn firmware_time_backwards_is_wrap_safe() {
        assert!(!firmware_time_backwards(1_000, 21_000));
        assert!(firmware_time_backwards(5_000_000, 20_000));
        assert!(!firmware_time_backwards(u32::MAX - 5_000, 15_000));
        assert!(!firmware_time_backwards(7, 7));
    }
}
