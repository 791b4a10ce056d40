//! Framing: a packet ⇄ `COBS(kind, seq, body, CRC) 0x00` on the line.

use core::marker::PhantomData;

use crate::cobs;
use crate::crc::crc16;
use crate::message::{BodyError, FromRobot, Message, NackReason, ToRobot};

/// The frame delimiter. Every encoded frame ends with it; COBS guarantees it occurs nowhere
/// else. A sender writes one lone delimiter when it opens the port, so that a partial frame
/// left in the receiver (from before a reset) ends there and not inside its first frame.
pub const DELIMITER: u8 = 0x00;

/// Kind (1) and seq (2) before the body, bytes.
pub const HEADER_BYTES: usize = 3;

/// The CRC after the body, bytes.
pub const CRC_BYTES: usize = 2;

/// The largest body of either direction, bytes (telemetry's).
pub const MAX_BODY_BYTES: usize = if ToRobot::MAX_BODY_BYTES > FromRobot::MAX_BODY_BYTES {
    ToRobot::MAX_BODY_BYTES
} else {
    FromRobot::MAX_BODY_BYTES
};

/// The largest frame before COBS (kind + seq + body + CRC), bytes: the decoder's buffer.
pub const MAX_RAW_FRAME_BYTES: usize = HEADER_BYTES + MAX_BODY_BYTES + CRC_BYTES;

/// The largest encoded frame, bytes: COBS overhead and the trailing delimiter included.
pub const MAX_FRAME_BYTES: usize = cobs::max_encoded_len(MAX_RAW_FRAME_BYTES) + 1;

/// The on-the-wire size of a frame with a `body_len`-byte body (COBS, delimiter included).
pub const fn encoded_len_for_body(body_len: usize) -> usize {
    cobs::max_encoded_len(HEADER_BYTES + body_len + CRC_BYTES) + 1
}

/// A message and the sequence number of its frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Packet<M> {
    /// The sender's sequence number: its own counter per direction, wrapping at 2¹⁶
    /// ([`SeqCounter`](crate::SeqCounter), [`seq_newer`](crate::seq_newer)).
    pub seq: u16,
    /// The message.
    pub msg: M,
}

/// Encodes `packet` into `out` and returns how many bytes of it to write: the COBS-encoded
/// frame and its trailing [`DELIMITER`]. No leading delimiter (see [`DELIMITER`]). No
/// allocation; the encoder does not validate ranges (the decoder and the firmware do).
///
/// ```
/// use momac_protocol::{encode, Packet, ToRobot, MAX_FRAME_BYTES};
/// let mut out = [0u8; MAX_FRAME_BYTES];
/// let n = encode(&Packet { seq: 1, msg: ToRobot::Stop }, &mut out);
/// assert_eq!(&out[..n], [0x03, 0x04, 0x01, 0x03, 0x6D, 0x23, 0x00]);
/// ```
pub fn encode<M: Message>(packet: &Packet<M>, out: &mut [u8; MAX_FRAME_BYTES]) -> usize {
    let mut raw = [0u8; MAX_RAW_FRAME_BYTES];
    let body_end = HEADER_BYTES + packet.msg.body_len();
    raw[0] = packet.msg.kind();
    raw[1..HEADER_BYTES].copy_from_slice(&packet.seq.to_le_bytes());
    packet.msg.write_body(&mut raw[HEADER_BYTES..body_end]);
    let crc = crc16(&raw[..body_end]);
    raw[body_end..body_end + CRC_BYTES].copy_from_slice(&crc.to_le_bytes());
    let n = cobs::encode(
        &raw[..body_end + CRC_BYTES],
        &mut out[..MAX_FRAME_BYTES - 1],
    );
    out[n] = DELIMITER;
    n + 1
}

/// An encoded frame by value (what [`encode`] writes, with its length): for a sender that
/// wants to keep or queue a frame without a buffer of its own.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct EncodedFrame {
    bytes: [u8; MAX_FRAME_BYTES],
    len: usize,
}

impl EncodedFrame {
    /// Encodes `packet`.
    pub fn new<M: Message>(packet: &Packet<M>) -> Self {
        let mut bytes = [0u8; MAX_FRAME_BYTES];
        let len = encode(packet, &mut bytes);
        Self { bytes, len }
    }

    /// The bytes to write, trailing delimiter included.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }
}

impl core::fmt::Debug for EncodedFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "EncodedFrame({:02x?})", self.as_bytes())
    }
}

impl<M: Message> Packet<M> {
    /// This packet as an [`EncodedFrame`].
    pub fn to_frame(&self) -> EncodedFrame {
        EncodedFrame::new(self)
    }
}

/// Why a frame was rejected. One per non-empty frame that did not decode; each variant has
/// its counter in [`DecodeCounts`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The frame ended (delimiter) inside a COBS block: a truncated frame, or garbage.
    /// Counted in [`DecodeCounts::bad_cobs`].
    #[error("bad COBS: the frame ended {missing} byte(s) short of its last block")]
    BadCobs {
        /// Bytes the last block still announced.
        missing: u8,
    },
    /// The frame decoded to more than [`MAX_RAW_FRAME_BYTES`]: the rest of it up to the next
    /// delimiter was discarded. Counted in [`DecodeCounts::overlong`].
    #[error("overlong frame: {encoded_bytes} encoded bytes, more than a frame can hold")]
    Overlong {
        /// Encoded bytes received before the delimiter.
        encoded_bytes: usize,
    },
    /// Too short to hold kind, seq and CRC (fewer than 5 decoded bytes). Counted in
    /// [`DecodeCounts::bad_length`].
    #[error("frame too short: {decoded_len} decoded byte(s), at least 5 needed")]
    TooShort {
        /// Decoded bytes.
        decoded_len: usize,
    },
    /// The CRC does not match the frame. Counted in [`DecodeCounts::bad_crc`].
    #[error("CRC mismatch: frame carries {received:#06x}, its bytes give {computed:#06x}")]
    BadCrc {
        /// The CRC the frame carries.
        received: u16,
        /// The CRC of its kind, seq and body.
        computed: u16,
    },
    /// The CRC is right but no message of this direction has the kind. Counted in
    /// [`DecodeCounts::unknown_kind`].
    #[error("unknown kind {kind:#04x} (seq {seq})")]
    UnknownKind {
        /// The kind byte.
        kind: u8,
        /// The frame's seq.
        seq: u16,
    },
    /// The CRC is right but the body has the wrong size for its kind. Counted in
    /// [`DecodeCounts::bad_length`].
    #[error("kind {kind:#04x} (seq {seq}): body of {body_len} bytes, {expected} expected")]
    BadLength {
        /// The kind byte.
        kind: u8,
        /// The frame's seq.
        seq: u16,
        /// The body's size, bytes.
        body_len: usize,
        /// The kind's body size, bytes.
        expected: usize,
    },
    /// The CRC and size are right but a field holds a value outside its code set (an
    /// unknown law or nack reason, a node ≥ 4, a bool that is not 0/1, a telemetry laws
    /// byte that is not two law codes). Counted in [`DecodeCounts::bad_value`].
    #[error("kind {kind:#04x} (seq {seq}): bad value in field `{field}`")]
    BadValue {
        /// The kind byte.
        kind: u8,
        /// The frame's seq.
        seq: u16,
        /// The field, as named in `docs/protocol.md`.
        field: &'static str,
    },
}

impl DecodeError {
    /// For an error found after the CRC matched (so the seq is the sender's): that seq and
    /// the reason to Nack it with. `None` for framing errors, whose seq cannot be trusted:
    /// those are only counted.
    pub fn nack(&self) -> Option<(u16, NackReason)> {
        match *self {
            Self::UnknownKind { seq, .. } => Some((seq, NackReason::UnknownKind)),
            Self::BadLength { seq, .. } => Some((seq, NackReason::BadLength)),
            Self::BadValue { seq, .. } => Some((seq, NackReason::BadValue)),
            Self::BadCobs { .. }
            | Self::Overlong { .. }
            | Self::TooShort { .. }
            | Self::BadCrc { .. } => None,
        }
    }
}

/// What a [`Decoder`] has seen since it was made (counters never reset; [`Decoder::reset`]
/// keeps them). Each non-empty frame adds one to exactly one of the frame counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct DecodeCounts {
    /// Frames decoded into a packet.
    pub frames_ok: u64,
    /// [`DecodeError::BadCrc`].
    pub bad_crc: u64,
    /// [`DecodeError::BadCobs`].
    pub bad_cobs: u64,
    /// [`DecodeError::Overlong`].
    pub overlong: u64,
    /// [`DecodeError::TooShort`] and [`DecodeError::BadLength`].
    pub bad_length: u64,
    /// [`DecodeError::UnknownKind`].
    pub unknown_kind: u64,
    /// [`DecodeError::BadValue`].
    pub bad_value: u64,
    /// Encoded bytes of rejected frames (their delimiters not counted), and of a partial
    /// frame dropped by [`Decoder::reset`].
    pub bytes_discarded: u64,
}

impl DecodeCounts {
    /// Rejected frames, all reasons.
    pub fn bad_frames(&self) -> u64 {
        self.bad_crc
            + self.bad_cobs
            + self.overlong
            + self.bad_length
            + self.unknown_kind
            + self.bad_value
    }
}

/// A byte-at-a-time frame decoder for messages `M` ([`ToRobot`] on the robot, [`FromRobot`]
/// on the PC).
///
/// COBS is undone as the bytes arrive, into a fixed buffer of [`MAX_RAW_FRAME_BYTES`]: the
/// type is plain fixed-size data (no heap field, nothing to drop; a test asserts
/// `!needs_drop`), so it never allocates, per byte or at all. It never panics on any input
/// (fuzzed), and resynchronises at every delimiter: garbage costs the frame it touches and
/// nothing after the next `0x00`. Two delimiters in a row (an empty frame) are not an error.
///
/// ```
/// use momac_protocol::{Decoder, Packet, ToRobot};
/// let mut decoder = Decoder::<ToRobot>::new();
/// let mut got = None;
/// // Line noise, then a Stop with seq 1.
/// decoder.feed(&[0x37, 0xFE, 0x00, 0x03, 0x04, 0x01, 0x03, 0x6D, 0x23, 0x00], |r| {
///     if let Ok(p) = r {
///         got = Some(p);
///     }
/// });
/// assert_eq!(got, Some(Packet { seq: 1, msg: ToRobot::Stop }));
/// assert_eq!(decoder.counts().frames_ok, 1);
/// assert_eq!(decoder.counts().bad_frames(), 1);
/// ```
#[derive(Clone)]
pub struct Decoder<M> {
    /// The frame decoded so far.
    buf: [u8; MAX_RAW_FRAME_BYTES],
    /// Bytes of `buf` in use.
    len: usize,
    /// Encoded (non-delimiter) bytes of the current frame, for `bytes_discarded`.
    encoded_len: usize,
    /// Data bytes still to come in the current COBS block; 0: the next byte is a code byte.
    block_left: u8,
    /// The last block closed stands for a trailing zero, written if another block follows.
    zero_pending: bool,
    /// The frame overflowed `buf`: skip to the next delimiter.
    overlong: bool,
    counts: DecodeCounts,
    /// `fn() -> M`: the decoder makes `M`s, it does not hold one (keeps it `Send`/`Sync`).
    _msg: PhantomData<fn() -> M>,
}

impl<M: Message> Default for Decoder<M> {
    fn default() -> Self {
        Self::new()
    }
}

impl<M> core::fmt::Debug for Decoder<M> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Decoder")
            .field("pending_bytes", &self.encoded_len)
            .field("counts", &self.counts)
            .finish_non_exhaustive()
    }
}

impl<M: Message> Decoder<M> {
    /// A decoder between frames, all counts zero.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_RAW_FRAME_BYTES],
            len: 0,
            encoded_len: 0,
            block_left: 0,
            zero_pending: false,
            overlong: false,
            counts: DecodeCounts {
                frames_ok: 0,
                bad_crc: 0,
                bad_cobs: 0,
                overlong: 0,
                bad_length: 0,
                unknown_kind: 0,
                bad_value: 0,
                bytes_discarded: 0,
            },
            _msg: PhantomData,
        }
    }

    /// Takes one byte from the line. Returns a result when `byte` is the delimiter that ends
    /// a non-empty frame (the packet, or why the frame was rejected), `None` otherwise.
    pub fn push(&mut self, byte: u8) -> Option<Result<Packet<M>, DecodeError>> {
        if byte == DELIMITER {
            if self.encoded_len == 0 {
                return None;
            }
            let result = self.finish();
            match &result {
                Ok(_) => self.counts.frames_ok += 1,
                Err(e) => {
                    let counter = match e {
                        DecodeError::BadCobs { .. } => &mut self.counts.bad_cobs,
                        DecodeError::Overlong { .. } => &mut self.counts.overlong,
                        DecodeError::TooShort { .. } | DecodeError::BadLength { .. } => {
                            &mut self.counts.bad_length
                        }
                        DecodeError::BadCrc { .. } => &mut self.counts.bad_crc,
                        DecodeError::UnknownKind { .. } => &mut self.counts.unknown_kind,
                        DecodeError::BadValue { .. } => &mut self.counts.bad_value,
                    };
                    *counter += 1;
                    self.counts.bytes_discarded += self.encoded_len as u64;
                }
            }
            self.start_frame();
            return Some(result);
        }
        self.encoded_len = self.encoded_len.saturating_add(1);
        if self.overlong {
            return None;
        }
        if self.block_left == 0 {
            // A code byte: opens a block of `byte − 1` data bytes.
            if self.zero_pending {
                self.put(0);
            }
            self.block_left = byte - 1;
            self.zero_pending = byte != 0xFF;
        } else {
            self.put(byte);
            self.block_left -= 1;
        }
        None
    }

    /// Pushes every byte of `bytes`, calling `on_result` with each result in order.
    pub fn feed(
        &mut self,
        bytes: &[u8],
        mut on_result: impl FnMut(Result<Packet<M>, DecodeError>),
    ) {
        for &byte in bytes {
            if let Some(result) = self.push(byte) {
                on_result(result);
            }
        }
    }

    /// The counts so far.
    pub fn counts(&self) -> DecodeCounts {
        self.counts
    }

    /// Drops a partial frame (e.g. when the port is reopened), counting its bytes as
    /// discarded; the counts are kept.
    pub fn reset(&mut self) {
        self.counts.bytes_discarded += self.encoded_len as u64;
        self.start_frame();
    }

    /// Whether bytes of an unfinished frame are buffered.
    pub fn in_frame(&self) -> bool {
        self.encoded_len != 0
    }

    /// Bytes still to come for the frame in progress, its delimiter included, as its kind
    /// byte announces (bodies are fixed per kind, so the wire length follows from the kind).
    /// A receiver uses it to sleep until a frame can be complete instead of waking for every
    /// few bytes of it. `None` between frames, before the kind byte, for a kind not of this
    /// direction, and once a frame is longer than its kind allows (only a delimiter can end
    /// it then).
    pub fn bytes_to_frame_end(&self) -> Option<usize> {
        if self.encoded_len == 0 || self.len == 0 || self.overlong {
            return None;
        }
        let wire = encoded_len_for_body(M::body_len_for_kind(self.buf[0])?);
        wire.checked_sub(self.encoded_len).filter(|&k| k > 0)
    }

    fn start_frame(&mut self) {
        self.len = 0;
        self.encoded_len = 0;
        self.block_left = 0;
        self.zero_pending = false;
        self.overlong = false;
    }

    fn put(&mut self, byte: u8) {
        match self.buf.get_mut(self.len) {
            Some(slot) => {
                *slot = byte;
                self.len += 1;
            }
            None => self.overlong = true,
        }
    }

    /// The frame just ended at a delimiter: check it and read its packet.
    fn finish(&self) -> Result<Packet<M>, DecodeError> {
        if self.overlong {
            return Err(DecodeError::Overlong {
                encoded_bytes: self.encoded_len,
            });
        }
        if self.block_left != 0 {
            return Err(DecodeError::BadCobs {
                missing: self.block_left,
            });
        }
        decode_raw(&self.buf[..self.len])
    }
}

/// Checks and reads one COBS-decoded frame (kind, seq, body, CRC).
fn decode_raw<M: Message>(raw: &[u8]) -> Result<Packet<M>, DecodeError> {
    let Some(crc_at) = raw
        .len()
        .checked_sub(CRC_BYTES)
        .filter(|&at| at >= HEADER_BYTES)
    else {
        return Err(DecodeError::TooShort {
            decoded_len: raw.len(),
        });
    };
    let (covered, crc_bytes) = raw.split_at(crc_at);
    let received = u16::from_le_bytes([crc_bytes[0], crc_bytes[1]]);
    let computed = crc16(covered);
    if received != computed {
        return Err(DecodeError::BadCrc { received, computed });
    }
    let kind = covered[0];
    let seq = u16::from_le_bytes([covered[1], covered[2]]);
    let body = &covered[HEADER_BYTES..];
    match M::read_body(kind, body) {
        Ok(msg) => Ok(Packet { seq, msg }),
        Err(BodyError::UnknownKind) => Err(DecodeError::UnknownKind { kind, seq }),
        Err(BodyError::BadLength { expected }) => Err(DecodeError::BadLength {
            kind,
            seq,
            body_len: body.len(),
            expected,
        }),
        Err(BodyError::BadValue { field }) => Err(DecodeError::BadValue { kind, seq, field }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::{Command, LawConfig, Telemetry, kind};
    use crate::{BiasQ16, Law};

    /// A frame from raw parts with a correct CRC (whatever the body), COBS-encoded with its
    /// delimiter: for frames the encoder would never make.
    fn wire_from_parts(kind: u8, seq: u16, body: &[u8]) -> Vec<u8> {
        let mut raw = vec![kind];
        raw.extend_from_slice(&seq.to_le_bytes());
        raw.extend_from_slice(body);
        let crc = crc16(&raw);
        raw.extend_from_slice(&crc.to_le_bytes());
        cobs_wire(&raw)
    }

    fn cobs_wire(raw: &[u8]) -> Vec<u8> {
        let mut out = vec![0u8; cobs::max_encoded_len(raw.len()) + 1];
        let n = cobs::encode(raw, &mut out);
        out[n] = DELIMITER;
        out.truncate(n + 1);
        out
    }

    fn results<M: Message>(
        decoder: &mut Decoder<M>,
        bytes: &[u8],
    ) -> Vec<Result<Packet<M>, DecodeError>> {
        let mut out = Vec::new();
        decoder.feed(bytes, |r| out.push(r));
        out
    }

    fn stop(seq: u16) -> Packet<ToRobot> {
        Packet {
            seq,
            msg: ToRobot::Stop,
        }
    }

    fn telemetry() -> FromRobot {
        FromRobot::Telemetry(Telemetry {
            laws: Telemetry::pack_laws(Law::Pi, Law::Pi),
            ..Telemetry::default()
        })
    }

    #[test]
    fn sizes_are_the_budgeted_ones() {
        assert_eq!(MAX_BODY_BYTES, 46);
        assert_eq!(MAX_RAW_FRAME_BYTES, 51);
        assert_eq!(MAX_FRAME_BYTES, 53);
        assert_eq!(ToRobot::Command(Command::default()).encoded_len(), 22);
        assert_eq!(telemetry().encoded_len(), 53);
        assert_eq!(telemetry().encoded_len(), MAX_FRAME_BYTES);
        // The computed size is the size encode really writes.
        let mut out = [0u8; MAX_FRAME_BYTES];
        let p = Packet {
            seq: 0xFFFF,
            msg: telemetry(),
        };
        assert_eq!(encode(&p, &mut out), p.msg.encoded_len());
    }

    #[test]
    fn encoded_frame_matches_encode() {
        let mut out = [0u8; MAX_FRAME_BYTES];
        let n = encode(&stop(9), &mut out);
        assert_eq!(stop(9).to_frame().as_bytes(), &out[..n]);
        assert_eq!(*out[..n].last().unwrap(), DELIMITER);
        assert!(!out[..n - 1].contains(&DELIMITER));
    }

    #[test]
    fn empty_frames_are_not_errors() {
        let mut d = Decoder::<ToRobot>::new();
        assert!(results(&mut d, &[0, 0, 0, 0]).is_empty());
        let mut bytes = vec![0, 0];
        bytes.extend_from_slice(stop(3).to_frame().as_bytes());
        bytes.extend_from_slice(&[0, 0]);
        assert_eq!(results(&mut d, &bytes), [Ok(stop(3))]);
        assert_eq!(
            d.counts(),
            DecodeCounts {
                frames_ok: 1,
                ..DecodeCounts::default()
            }
        );
    }

    #[test]
    fn too_short_frames_are_bad_length() {
        let mut d = Decoder::<ToRobot>::new();
        for raw in [&[0x04][..], &[0x04, 0x01, 0x00, 0x6D]] {
            let r = results(&mut d, &cobs_wire(raw));
            assert_eq!(
                r,
                [Err(DecodeError::TooShort {
                    decoded_len: raw.len()
                })]
            );
        }
        assert_eq!(d.counts().bad_length, 2);
        assert_eq!(d.counts().bad_frames(), 2);
    }

    #[test]
    fn a_flipped_bit_is_a_bad_crc_and_the_next_frame_decodes() {
        let good = stop(1).to_frame();
        let mut bad = good.as_bytes().to_vec();
        bad[2] ^= 0x10; // seq byte: still non-zero, so COBS is intact
        bad.extend_from_slice(stop(2).to_frame().as_bytes());
        let mut d = Decoder::<ToRobot>::new();
        let r = results(&mut d, &bad);
        assert!(matches!(r[0], Err(DecodeError::BadCrc { .. })), "{r:?}");
        assert_eq!(r[1], Ok(stop(2)));
        assert_eq!(d.counts().bad_crc, 1);
        assert_eq!(d.counts().frames_ok, 1);
        assert_eq!(d.counts().bytes_discarded, good.as_bytes().len() as u64 - 1);
        assert_eq!(r[0].unwrap_err().nack(), None);
    }

    #[test]
    fn a_kind_of_the_other_direction_is_unknown_and_nackable() {
        let wire = Packet {
            seq: 0x1234,
            msg: telemetry(),
        }
        .to_frame();
        let mut d = Decoder::<ToRobot>::new();
        let r = results(&mut d, wire.as_bytes());
        let err = DecodeError::UnknownKind {
            kind: kind::TELEMETRY,
            seq: 0x1234,
        };
        assert_eq!(r, [Err(err)]);
        assert_eq!(err.nack(), Some((0x1234, NackReason::UnknownKind)));
        assert_eq!(d.counts().unknown_kind, 1);
    }

    #[test]
    fn a_wrong_body_size_is_bad_length_and_nackable() {
        let mut d = Decoder::<ToRobot>::new();
        let r = results(&mut d, &wire_from_parts(kind::STOP, 77, &[1]));
        let err = DecodeError::BadLength {
            kind: kind::STOP,
            seq: 77,
            body_len: 1,
            expected: 0,
        };
        assert_eq!(r, [Err(err)]);
        assert_eq!(err.nack(), Some((77, NackReason::BadLength)));
        let r = results(&mut d, &wire_from_parts(kind::COMMAND, 78, &[0; 14]));
        assert!(matches!(
            r[0],
            Err(DecodeError::BadLength { expected: 15, .. })
        ));
        assert_eq!(d.counts().bad_length, 2);
    }

    #[test]
    fn an_unknown_node_or_law_is_bad_value_and_nackable() {
        let law = LawConfig {
            node: 2,
            law: Law::PBias,
            kp: 1200,
            ki: 0,
            bias_minus: BiasQ16::default(),
            bias_plus: BiasQ16::default(),
        };
        let mut body = [0u8; 26];
        ToRobot::SetLaw(law).write_body(&mut body);
        let mut d = Decoder::<ToRobot>::new();
        body[0] = 4;
        let r = results(&mut d, &wire_from_parts(kind::SET_LAW, 5, &body));
        let err = DecodeError::BadValue {
            kind: kind::SET_LAW,
            seq: 5,
            field: "node",
        };
        assert_eq!(r, [Err(err)]);
        assert_eq!(err.nack(), Some((5, NackReason::BadValue)));
        body[0] = 2;
        body[1] = 7;
        let r = results(&mut d, &wire_from_parts(kind::SET_LAW, 6, &body));
        assert!(matches!(
            r[0],
            Err(DecodeError::BadValue { field: "law", .. })
        ));
        body[1] = Law::PBias.code();
        let r = results(&mut d, &wire_from_parts(kind::SET_LAW, 7, &body));
        assert_eq!(
            r,
            [Ok(Packet {
                seq: 7,
                msg: ToRobot::SetLaw(law)
            })]
        );
        assert_eq!(d.counts().bad_value, 2);
        assert_eq!(d.counts().frames_ok, 1);
    }

    #[test]
    fn a_frame_cut_inside_a_block_is_bad_cobs() {
        // Stop seq 1 on the wire: 03 04 01 03 6d 23 00. Cut after "03 6d": the last block
        // announced two data bytes, one arrived.
        let wire = stop(1).to_frame();
        assert_eq!(wire.as_bytes(), [0x03, 0x04, 0x01, 0x03, 0x6D, 0x23, 0x00]);
        let mut bytes = wire.as_bytes()[..5].to_vec();
        bytes.push(DELIMITER);
        bytes.extend_from_slice(wire.as_bytes());
        let mut d = Decoder::<ToRobot>::new();
        let r = results(&mut d, &bytes);
        assert_eq!(r, [Err(DecodeError::BadCobs { missing: 1 }), Ok(stop(1))]);
        assert_eq!(d.counts().bad_cobs, 1);
        assert_eq!(d.counts().bytes_discarded, 5);
    }

    #[test]
    fn an_overlong_frame_is_skipped_to_the_next_delimiter() {
        let mut bytes = vec![0x5A; 1000];
        bytes.push(DELIMITER);
        bytes.extend_from_slice(stop(4).to_frame().as_bytes());
        let mut d = Decoder::<ToRobot>::new();
        let r = results(&mut d, &bytes);
        assert_eq!(
            r,
            [
                Err(DecodeError::Overlong {
                    encoded_bytes: 1000
                }),
                Ok(stop(4))
            ]
        );
        assert_eq!(d.counts().overlong, 1);
        assert_eq!(d.counts().bytes_discarded, 1000);
        // Exactly the buffer's worth decodes (to a bad CRC), one more byte is overlong.
        let fits = cobs_wire(&[0x11; MAX_RAW_FRAME_BYTES]);
        assert!(matches!(
            results(&mut d, &fits)[0],
            Err(DecodeError::BadCrc { .. })
        ));
        let over = cobs_wire(&[0x11; MAX_RAW_FRAME_BYTES + 1]);
        assert!(matches!(
            results(&mut d, &over)[0],
            Err(DecodeError::Overlong { .. })
        ));
        // Zeros count too: code bytes 0x01 each decode to one zero.
        let zeros = cobs_wire(&[0x00; MAX_RAW_FRAME_BYTES + 1]);
        assert!(matches!(
            results(&mut d, &zeros)[0],
            Err(DecodeError::Overlong { .. })
        ));
    }

    #[test]
    fn the_kind_byte_announces_how_many_bytes_the_frame_still_needs() {
        let mut d = Decoder::<FromRobot>::new();
        let wire = Packet {
            seq: 3,
            msg: telemetry(),
        }
        .to_frame();
        let bytes = wire.as_bytes();
        assert_eq!(d.bytes_to_frame_end(), None, "between frames");
        assert!(results(&mut d, &bytes[..1]).is_empty());
        assert_eq!(
            d.bytes_to_frame_end(),
            None,
            "only the COBS code byte so far"
        );
        for k in 2..bytes.len() {
            assert!(results(&mut d, &bytes[k - 1..k]).is_empty());
            assert_eq!(
                d.bytes_to_frame_end(),
                Some(bytes.len() - k),
                "after {k} bytes"
            );
        }
        assert_eq!(results(&mut d, &bytes[bytes.len() - 1..]).len(), 1);
        assert_eq!(d.bytes_to_frame_end(), None, "after the delimiter");
        // A kind of the other direction announces nothing.
        let mut d = Decoder::<FromRobot>::new();
        assert!(results(&mut d, &stop(1).to_frame().as_bytes()[..3]).is_empty());
        assert_eq!(d.bytes_to_frame_end(), None);
        // Noise past the announced length: only the delimiter can end it.
        let mut d = Decoder::<FromRobot>::new();
        let mut long = bytes[..bytes.len() - 1].to_vec();
        long.extend([0x11, 0x22]);
        assert!(results(&mut d, &long).is_empty());
        assert_eq!(d.bytes_to_frame_end(), None);
    }

    #[test]
    fn reset_drops_a_partial_frame_and_keeps_counts() {
        let mut d = Decoder::<ToRobot>::new();
        let wire = stop(8).to_frame();
        assert!(results(&mut d, &wire.as_bytes()[..4]).is_empty());
        assert!(d.in_frame());
        d.reset();
        assert!(!d.in_frame());
        assert_eq!(results(&mut d, wire.as_bytes()), [Ok(stop(8))]);
        assert_eq!(d.counts().bytes_discarded, 4);
        assert_eq!(d.counts().frames_ok, 1);
    }

    #[test]
    fn the_decoder_owns_no_heap_memory() {
        // A type with a Vec, Box or String field needs drop glue; a decoder has none, so it
        // cannot allocate (it is its fixed buffer and a few counters).
        assert!(!core::mem::needs_drop::<Decoder<ToRobot>>());
        assert!(!core::mem::needs_drop::<Decoder<FromRobot>>());
        assert!(core::mem::size_of::<Decoder<FromRobot>>() < 160);
    }

    #[test]
    fn errors_read_as_sentences() {
        let e = DecodeError::BadCrc {
            received: 0x1234,
            computed: 0xABCD,
        };
        assert_eq!(
            e.to_string(),
            "CRC mismatch: frame carries 0x1234, its bytes give 0xabcd"
        );
        let e = DecodeError::BadValue {
            kind: 3,
            seq: 9,
            field: "law",
        };
        assert_eq!(e.to_string(), "kind 0x03 (seq 9): bad value in field `law`");
    }
}
