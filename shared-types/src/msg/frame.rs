//! `stereo/frames`: both camera images of one instant. The header travels as the iceoryx2 user
//! header; the pixels travel as the `[u8]` payload, left image then right image, each
//! `stride × height` bytes, written by `capture` directly into the loaned sample.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use super::channel::{Channel, FRAME_QOS};
use super::code_enum;
use super::trace::{Stage, Trace};

/// The stereo frame channel.
pub const CHANNEL: Channel = Channel {
    service: "momac/stereo/frames",
    event: "momac/stereo/frames/event",
    qos: FRAME_QOS,
};

code_enum! {
    /// Pixel encoding of both images.
    Encoding {
        /// 8-bit grey, one byte per pixel.
        Mono8 = 1,
    }
}

code_enum! {
    /// Where the frame came from.
    FrameSource {
        /// Rendered from the simulator's world truth.
        Simulated = 1,
        /// Real cameras.
        Camera = 2,
        /// Replayed from a recording.
        Replay = 3,
    }
}

/// Header of a stereo frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("momac::StereoFrameHeader")]
pub struct StereoFrameHeader {
    /// `trace.frame_seq` is this frame's sequence (from 1); `Stage::Capture` its capture time.
    pub trace: Trace,
    /// Width of each image, px.
    pub width_px: u32,
    /// Height of each image, px.
    pub height_px: u32,
    /// Bytes from one row to the next in each image (≥ width × bytes per pixel).
    pub stride_bytes: u32,
    /// [`Encoding`] code.
    pub encoding: u8,
    /// [`FrameSource`] code.
    pub source: u8,
    /// Reserved, zero.
    pub reserved: [u8; 2],
    /// Right capture time minus left capture time, ns (0 for a simulated, perfectly
    /// synchronised pair).
    pub left_right_skew_ns: i64,
}

impl StereoFrameHeader {
    /// A mono8 header for two tightly packed `width × height` images.
    pub fn mono8(frame_seq: u64, capture_ns: u64, width_px: u32, height_px: u32) -> Self {
        Self {
            trace: Trace::for_frame(frame_seq, capture_ns),
            width_px,
            height_px,
            stride_bytes: width_px,
            encoding: Encoding::Mono8.code(),
            ..Self::default()
        }
    }

    /// The frame's sequence number.
    pub fn sequence(&self) -> u64 {
        self.trace.frame_seq
    }

    /// The instant the frame represents, monotonic ns.
    pub fn capture_ns(&self) -> u64 {
        self.trace.stamps_ns[Stage::Capture.code() as usize]
    }

    /// The encoding, if this build knows it.
    pub fn encoding(&self) -> Option<Encoding> {
        Encoding::from_code(self.encoding)
    }

    /// Bytes of one image in the payload.
    pub fn image_len(&self) -> usize {
        self.stride_bytes as usize * self.height_px as usize
    }

    /// Bytes of the whole payload (both images).
    pub fn payload_len(&self) -> usize {
        2 * self.image_len()
    }

    /// Splits a payload into the left and right image; `None` if the payload does not have
    /// the length this header announces or the stride is shorter than a row.
    pub fn split<'a>(&self, payload: &'a [u8]) -> Option<(&'a [u8], &'a [u8])> {
        if payload.len() != self.payload_len() || self.stride_bytes < self.width_px {
            return None;
        }
        Some(payload.split_at(self.image_len()))
    }

    /// The mutable variant of [`StereoFrameHeader::split`], for writing into a loaned sample.
    pub fn split_mut<'a>(&self, payload: &'a mut [u8]) -> Option<(&'a mut [u8], &'a mut [u8])> {
        if payload.len() != self.payload_len() || self.stride_bytes < self.width_px {
            return None;
        }
        Some(payload.split_at_mut(self.image_len()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_checks_the_announced_length() {
        let h = StereoFrameHeader::mono8(1, 10, 4, 2);
        let payload = [0u8, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15];
        let (l, r) = h.split(&payload).unwrap();
        assert_eq!((l.len(), r.len(), r[0]), (8, 8, 8));
        assert!(h.split(&payload[..15]).is_none());
        assert_eq!(h.capture_ns(), 10);
        assert_eq!(h.encoding(), Some(Encoding::Mono8));
    }
}
