//! Errors: one enum per fallible operation — creating a segmenter, segmenting a frame.
//!
//! Messages name the offending value and what it was checked against. They carry no process or
//! channel prefix; the `segment` binary adds that context (`segment(stereo/frames): …`).

use crate::segmenter::{MAX_HEIGHT_PX, MAX_WIDTH_PX};

/// Why [`crate::Segmenter::new`] (or [`crate::StereoSegmenter::new`]) refused a configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CreateError {
    /// Width or height is zero.
    #[error("image size {width_px}x{height_px} has no pixels")]
    EmptyImage {
        /// Requested width, px.
        width_px: u32,
        /// Requested height, px.
        height_px: u32,
    },
    /// Wider than the integer accumulators are sized for.
    #[error(
        "image width {width_px} px exceeds the supported {MAX_WIDTH_PX} px (the exact integer moments are sized for it)"
    )]
    TooWide {
        /// Requested width, px.
        width_px: u32,
    },
    /// Taller than the integer accumulators are sized for.
    #[error(
        "image height {height_px} px exceeds the supported {MAX_HEIGHT_PX} px (the exact integer moments are sized for it)"
    )]
    TooTall {
        /// Requested height, px.
        height_px: u32,
    },
    /// A row would not fit in its stride.
    #[error(
        "stride {stride_bytes} bytes is shorter than a row of {width_px} px (mono8, 1 byte per px)"
    )]
    StrideTooShort {
        /// Requested stride, bytes.
        stride_bytes: u32,
        /// Requested width, px.
        width_px: u32,
    },
    /// `stride × height` does not fit in this machine's address space.
    #[error("an image of {stride_bytes} bytes x {height_px} rows does not fit in memory")]
    TooLarge {
        /// Requested stride, bytes.
        stride_bytes: u32,
        /// Requested height, px.
        height_px: u32,
    },
    /// The frame header announces an encoding other than mono8.
    #[error("frame encoding code {code} is not mono8 ({mono8}); segment reads 8-bit grey only")]
    UnsupportedEncoding {
        /// The header's encoding code.
        code: u8,
        /// The mono8 code.
        mono8: u8,
    },
}

/// Why [`crate::Segmenter::step`] or [`crate::StereoSegmenter::step`] could not segment a frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// The image buffer is not `stride × height` bytes.
    #[error(
        "image buffer is {actual} bytes, expected {expected} (stride {stride_bytes} bytes x {height_px} rows)"
    )]
    ImageLength {
        /// Bytes given.
        actual: usize,
        /// Bytes expected.
        expected: usize,
        /// Configured stride, bytes.
        stride_bytes: u32,
        /// Configured height, px.
        height_px: u32,
    },
    /// The frame header's geometry differs from the one the segmenter was built for.
    #[error(
        "frame {width_px}x{height_px} (stride {stride_bytes}) does not match the configured \
         {expected_width_px}x{expected_height_px} (stride {expected_stride_bytes})"
    )]
    Geometry {
        /// Header width, px.
        width_px: u32,
        /// Header height, px.
        height_px: u32,
        /// Header stride, bytes.
        stride_bytes: u32,
        /// Configured width, px.
        expected_width_px: u32,
        /// Configured height, px.
        expected_height_px: u32,
        /// Configured stride, bytes.
        expected_stride_bytes: u32,
    },
    /// The frame header announces an encoding other than mono8.
    #[error("frame encoding code {code} is not mono8 ({mono8})")]
    Encoding {
        /// The header's encoding code.
        code: u8,
        /// The mono8 code.
        mono8: u8,
    },
    /// The payload is not the two images the header announces.
    #[error("payload is {actual} bytes, the header announces {expected} (two images)")]
    PayloadLength {
        /// Bytes given.
        actual: usize,
        /// Bytes the header announces.
        expected: usize,
    },
}
