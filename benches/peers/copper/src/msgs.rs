//! The messages between the tasks. Copper wants its payloads to serialize (bincode for its
//! log, serde for its tools), which momac's `#[repr(C)]` messages do not: [`Plain`] wraps one
//! and writes its bytes, and [`Frame`] carries the pixels in a pooled copper buffer.

use cu29::bincode::de::Decoder;
use cu29::bincode::enc::Encoder;
use cu29::bincode::error::{DecodeError, EncodeError};
use cu29::bincode::{Decode, Encode};
use cu29::pool::CuHandle;
use cu29::prelude::Reflect;
use momac_types::msg::{ActuatorCommand, BlobPair, StereoFrameHeader, TargetEstimate};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A momac message that is plain data: `#[repr(C)]`, `Copy`, every field an integer or float
/// (enumerations and flags are integer codes) and no padding, so that any byte pattern of its
/// size is a valid value — momac's rule for everything it puts in shared memory.
///
/// # Safety
///
/// Only for types that keep that rule.
pub unsafe trait PlainData:
    Copy + Default + std::fmt::Debug + Send + Sync + 'static
{
}

// SAFETY: momac's shared-memory messages (shared-types/src/msg): plain `#[repr(C)]` data whose
// enumerations and booleans are integer codes, padded explicitly with `reserved` fields.
unsafe impl PlainData for StereoFrameHeader {}
// SAFETY: as above.
unsafe impl PlainData for BlobPair {}
// SAFETY: as above.
unsafe impl PlainData for TargetEstimate {}
// SAFETY: as above.
unsafe impl PlainData for ActuatorCommand {}

/// A momac message as a copper payload.
#[derive(Debug, Clone, Copy, Default, Reflect)]
pub struct Plain<T: PlainData>(pub T);

impl<T: PlainData> Plain<T> {
    fn bytes(&self) -> &[u8] {
        // SAFETY: `T: PlainData` has no padding, so all its bytes are initialised.
        unsafe { std::slice::from_raw_parts((&self.0 as *const T).cast::<u8>(), size_of::<T>()) }
    }

    fn from_bytes(bytes: &[u8]) -> Option<Self> {
        if bytes.len() != size_of::<T>() {
            return None;
        }
        let mut value = T::default();
        // SAFETY: `T: PlainData` is valid for any bytes of its size; the lengths are equal.
        unsafe {
            std::ptr::copy_nonoverlapping(
                bytes.as_ptr(),
                (&mut value as *mut T).cast::<u8>(),
                size_of::<T>(),
            );
        }
        Some(Plain(value))
    }
}

impl<T: PlainData> Encode for Plain<T> {
    fn encode<E: Encoder>(&self, encoder: &mut E) -> Result<(), EncodeError> {
        self.bytes().encode(encoder)
    }
}

impl<T: PlainData> Decode<()> for Plain<T> {
    fn decode<D: Decoder<Context = ()>>(decoder: &mut D) -> Result<Self, DecodeError> {
        let bytes: Vec<u8> = Decode::decode(decoder)?;
        Self::from_bytes(&bytes).ok_or(DecodeError::Other("a momac message of another size"))
    }
}

impl<T: PlainData> Serialize for Plain<T> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_bytes(self.bytes())
    }
}

impl<'de, T: PlainData> Deserialize<'de> for Plain<T> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let bytes = Vec::<u8>::deserialize(deserializer)?;
        Self::from_bytes(&bytes)
            .ok_or_else(|| serde::de::Error::custom("a momac message of another size"))
    }
}

/// A stereo frame: momac's header and both images (left then right, as momac's frame
/// payload) in a buffer of the source's pool.
#[derive(Debug, Clone, Serialize, Deserialize, Reflect)]
pub struct Frame {
    pub header: Plain<StereoFrameHeader>,
    pub pixels: CuHandle<Vec<u8>>,
}

impl Default for Frame {
    /// An empty frame (copper asks payloads for a default; a pooled handle has none).
    fn default() -> Self {
        Self {
            header: Plain::default(),
            pixels: CuHandle::new_detached(Vec::new()),
        }
    }
}

impl Encode for Frame {
    fn encode<E: Encoder>(&self, encoder: &mut E) -> Result<(), EncodeError> {
        self.header.encode(encoder)?;
        self.pixels.encode(encoder)
    }
}

impl Decode<()> for Frame {
    fn decode<D: Decoder<Context = ()>>(decoder: &mut D) -> Result<Self, DecodeError> {
        Ok(Self {
            header: Decode::decode(decoder)?,
            pixels: Decode::decode(decoder)?,
        })
    }
}

/// segment → triangulate.
pub type Blobs = Plain<BlobPair>;
/// triangulate → control.
pub type Estimate = Plain<TargetEstimate>;
/// control → the sink.
pub type Command = Plain<ActuatorCommand>;

#[cfg(test)]
mod tests {
    use super::*;
    use cu29::bincode::config::standard;
    use momac_types::msg::{Stage, Trace};

    #[test]
    fn a_momac_message_round_trips_through_copper_s_encoding() {
        let mut pair = BlobPair {
            trace: Trace::for_frame(7, 1_234),
            ..BlobPair::default()
        };
        pair.trace.stamp(Stage::Segment, 5_678);
        pair.left.centroid_u_px = 321.25;
        let bytes = cu29::bincode::encode_to_vec(Plain(pair), standard()).unwrap();
        let (back, _): (Blobs, _) = cu29::bincode::decode_from_slice(&bytes, standard()).unwrap();
        assert_eq!(back.0, pair);
        // Another message's bytes are refused, not misread.
        let other = cu29::bincode::encode_to_vec(Plain(ActuatorCommand::default()), standard());
        assert!(cu29::bincode::decode_from_slice::<Blobs, _>(&other.unwrap(), standard()).is_err());
    }

    #[test]
    fn a_frame_keeps_its_header_and_pixels() {
        let frame = Frame {
            header: Plain(StereoFrameHeader::mono8(3, 99, 4, 2)),
            pixels: CuHandle::new_detached((0..16).collect()),
        };
        let bytes = cu29::bincode::encode_to_vec(&frame, standard()).unwrap();
        let (back, _): (Frame, _) = cu29::bincode::decode_from_slice(&bytes, standard()).unwrap();
        assert_eq!(back.header.0, frame.header.0);
        let pixels = back.pixels.with_inner(|p| p.to_vec());
        assert_eq!(pixels, (0..16).collect::<Vec<u8>>());
    }
}
