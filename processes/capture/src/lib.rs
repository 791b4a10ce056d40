//! # momac-capture
//!
//! Where momac's stereo frames come from: the library of the `capture` process.
//!
//! - [`source`]: the [`StereoSource`](source::StereoSource) trait every producer of frames
//!   implements — fill two caller-provided buffers (the halves of a loaned `stereo/frames`
//!   sample) and say the frame's sequence, capture time and left/right skew, and pace itself
//!   (when the next frame is due, what inputs it listens to) — with the
//!   [`FrameGeometry`](source::FrameGeometry) it announces and the typed
//!   [`SourceError`](source::SourceError).
//! - [`camera`]: the [`CameraSource`](camera::CameraSource): two cameras by V4L2 index or
//!   path, or two video files, or two image sequences, through OpenCV's `VideoCapture`
//!   (feature `opencv`; without it the source reports that it was built without OpenCV).
//! - [`camera_file`]: `config/cameras.toml`, which cameras at what size and rate, checked
//!   against the rig file's calibrated image size.
//! - [`sim_source`]: the simulated stereo camera — the [`SimRenderer`] drawing the
//!   simulator's LED and distractors through the full rig model, and the [`SimSource`]
//!   rendering the world truth at each frame's capture instant.
//! - [`replay_source`]: the [`ReplaySource`] republishing a recording's frames, at
//!   the recorded pace (scaled) or as fast as segment takes them, with the recorded stamps
//!   shifted to now or fresh ones.
//!
//! This crate does not depend on iceoryx2 (docs/ARCHITECTURE.md): the capture process owns the
//! ports and hands the loaned payload to [`StereoSource::next_into_payload`].
//!
//! ```
//! use momac_capture::source::{CaptureInfo, FrameGeometry};
//! use momac_types::msg::{Encoding, FrameSource};
//!
//! let geometry = FrameGeometry::mono8(640, 480);
//! let info = CaptureInfo { sequence: 1, capture_ns: 5_000_000, skew_ns: 1_200 };
//! let header = info.header(&geometry, FrameSource::Camera);
//! assert_eq!(header.payload_len(), 2 * 640 * 480);
//! assert_eq!((header.sequence(), header.left_right_skew_ns), (1, 1_200));
//! assert_eq!(header.encoding(), Some(Encoding::Mono8));
//! ```
//!
//! [`StereoSource::next_into_payload`]: source::StereoSource::next_into_payload
#![warn(missing_docs)]

pub mod camera;
pub mod camera_file;
pub mod replay_source;
pub mod sim_source;
pub mod source;

pub use replay_source::{ReplayOptions, ReplaySource};
pub use sim_source::{SimOptions, SimRenderer, SimSource};
