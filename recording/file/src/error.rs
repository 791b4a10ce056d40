//! What can go wrong with a recording file, naming the file.

use std::path::{Path, PathBuf};

/// An error reading, writing or recovering a recording; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// An I/O error on `path` while `doing` something.
    #[error("{}: {doing}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What was being done ("opening", "writing", …).
        doing: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid MCAP (or is truncated: `momac recover` makes it whole).
    #[error("{}: not a readable MCAP file: {source} (if a crash cut it short, `momac recover {}` makes it whole)", path.display(), path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What the MCAP reader or writer said.
        source: mcap::McapError,
    },
    /// The file is cut short or damaged part-way, after `after_messages` messages were read
    /// (a crash: `momac recover` makes it whole).
    #[error("{}: after message {after_messages}: {source} (a file a crash cut short: run `momac recover` on it)", path.display())]
    Damaged {
        /// The file.
        path: PathBuf,
        /// Messages read before the damage.
        after_messages: u64,
        /// What the MCAP reader said.
        source: mcap::McapError,
    },
    /// No `*.mcap` file where a recording was expected.
    #[error("{}: no recording (*.mcap) here or in its recording/ folder", path.display())]
    NoRecording {
        /// The path given.
        path: PathBuf,
    },
    /// Another process holds the file open for writing (a live recorder).
    #[error("{}: being written by a running recorder (it holds the file's lock); stop it first", path.display())]
    Locked {
        /// The file.
        path: PathBuf,
    },
    /// The MCAP writer failed on `path` (the disk is full, the file was removed, …).
    #[error("{}: writing the recording: {source}", path.display())]
    Write {
        /// The file being written.
        path: PathBuf,
        /// What the MCAP writer said.
        source: mcap::McapError,
    },
    /// A message was written to a channel the recording was not created with.
    #[error("{}: no channel {channel}: the recording has {channels} channels", path.display())]
    UnknownChannel {
        /// The file being written.
        path: PathBuf,
        /// The channel asked for.
        channel: usize,
        /// How many channels the recording has.
        channels: usize,
    },
    /// A message could not be decoded.
    #[error("{}: {topic}: message {index}: {reason}", path.display())]
    BadMessage {
        /// The file.
        path: PathBuf,
        /// Its topic.
        topic: String,
        /// Index of the message on its topic, from 0.
        index: u64,
        /// What is wrong with it.
        reason: String,
    },
}

impl RecordingError {
    /// An [`RecordingError::Io`].
    pub fn io(path: &Path, doing: &'static str, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_owned(),
            doing,
            source,
        }
    }
}

impl RecordingError {
    /// Whether the disk (or the user's quota) is full: the recorder waits for space instead
    /// of failing.
    pub fn is_out_of_space(&self) -> bool {
        let os = |e: &std::io::Error| {
            matches!(e.raw_os_error(), Some(libc::ENOSPC) | Some(libc::EDQUOT))
                || e.kind() == std::io::ErrorKind::StorageFull
        };
        match self {
            RecordingError::Io { source, .. } => os(source),
            RecordingError::Write {
                source: mcap::McapError::Io(e),
                ..
            } => os(e),
            _ => false,
        }
    }
}
