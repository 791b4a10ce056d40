//! # momac-recording-file
//!
//! momac's session files: MCAP, written by the `recorder` process and read by
//! replay, the report and the checks.
//!
//! - [`read`]: a session folder's files in order, memory-mapped, their messages and metadata;
//! - [`frames`]: the recorded stereo frames, each header paired with the two images just
//!   before it, read through a zero-copy message cursor;
//! - [`writer`]: chunked, compressed (zstd level 1 by default, lz4 or none) files flushed at least every
//!   second, rotated by size or duration, locked while written;
//! - [`mod@recover`]: a file a crash cut short (no summary, half a chunk) rewritten whole, with
//!   every message that reached the disk.
//!
//! Nothing here knows the pipeline's messages: topics, schemas and payloads are bytes from
//! `momac-recording-schema`.
#![warn(missing_docs)]

mod error;
pub mod frames;
pub mod read;
pub mod recover;
pub mod sink;
pub mod store;
pub mod writer;

pub use error::RecordingError;
pub use read::{McapFile, MetadataRecords, RecordedMessage, Session, recording_files};
pub use recover::{RecoverReport, is_complete, is_locked, recover, recover_incomplete_in};
pub use writer::{ChannelId, ChannelSpec, Compression, Recording, WriterOptions};

/// The folder of a launch session that holds its recording files.
pub const SESSION_SUBDIR: &str = "recording";
