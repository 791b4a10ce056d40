//! # momac-recording-schema
//!
//! What a momac recording holds and how Foxglove shows it. The `recorder` process
//! subscribes to every channel and hands each sample to this library, which turns it into MCAP
//! message bytes:
//!
//! - [`topics`]: the topic table (channel → MCAP topic, schema, encoding), shared by the
//!   recorder, replay, the report and the checks;
//! - [`json`]: JSON-schema mirrors of the state messages (blobs, estimates, commands,
//!   telemetry, world truth, stats, heartbeats), whose fields plot in Foxglove's Plot panel and
//!   whose floats read back bit for bit;
//! - [`foxglove_msgs`]: the camera images as `foxglove.RawImage`, and the robot, arm, cameras
//!   and target as `foxglove.FrameTransforms` / `SceneUpdate` for the 3D panel;
//! - [`flatten`]: the images' featureless dark blocks stored as their mean, what makes a
//!   recording of noisy camera images small;
//! - [`annotations`]: what segment found, drawn over each image (`foxglove.ImageAnnotations`);
//! - [`tap`]: one sample in, its MCAP records out, with [`clock`] (monotonic → epoch, one
//!   offset per run) and [`missed`] (gaps in the publishers' own sequence numbers).
//!
//! Writing files (chunks, compression, flush, rotation, crash recovery) is `momac-recording-file`'s
//! job; this crate knows nothing of files or shared memory.
#![warn(missing_docs)]

pub mod annotations;
pub mod clock;
pub mod flatten;
pub mod foxglove_msgs;
pub mod json;
pub mod missed;
pub mod tap;
pub mod topics;
