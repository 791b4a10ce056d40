//! The recorder's own channels, not recorded: `recorder/snapshot` asks a black-box recorder to
//! write the seconds it holds (launch on a crash, a give-up or a failed run; `momac snapshot`;
//! the live view), and `recorder/progress` says how far the recorder's writer has got, so a
//! replay at full speed can wait for it instead of outrunning it.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use super::channel::{Channel, ChannelQos};
use super::code_enum;
use super::text;
use super::trace::Trace;

/// Bytes of a snapshot's reason ("segment exited on signal 9").
pub const SNAPSHOT_REASON_BYTES: usize = 120;

/// QoS of snapshot requests: rare, none lost in a queue, no history (a recorder that restarts
/// must not write an old request's snapshot again).
pub const SNAPSHOT_QOS: ChannelQos = ChannelQos {
    history_size: 0,
    subscriber_max_buffer_size: 16,
    subscriber_max_borrowed_samples: 1,
    publisher_max_loaned_samples: 1,
    max_subscribers: 4,
    max_publishers: 8,
    enable_safe_overflow: true,
};

/// The snapshot request channel.
pub const SNAPSHOT_CHANNEL: Channel = Channel {
    service: "momac/recorder/snapshot",
    event: "momac/recorder/snapshot/event",
    qos: SNAPSHOT_QOS,
};

/// QoS of the recorder's progress: only the latest matters, and a reader that connects late
/// gets it at once. Several recorders may run (one writing continuously, one a black box).
pub const PROGRESS_QOS: ChannelQos = ChannelQos {
    history_size: 1,
    subscriber_max_buffer_size: 4,
    subscriber_max_borrowed_samples: 1,
    publisher_max_loaned_samples: 1,
    max_subscribers: 4,
    max_publishers: 4,
    enable_safe_overflow: true,
};

/// The progress channel.
pub const PROGRESS_CHANNEL: Channel = Channel {
    service: "momac/recorder/progress",
    event: "momac/recorder/progress/event",
    qos: PROGRESS_QOS,
};

code_enum! {
    /// Why a snapshot is asked for.
    SnapshotTrigger {
        /// A supervised process crashed (launch).
        Crash = 1,
        /// Launch gave up restarting a process.
        GaveUp = 2,
        /// The run ended with a failed outcome (launch).
        FailedRun = 3,
        /// `momac snapshot` on a terminal.
        Terminal = 4,
        /// A viewer of the live process (`/momac/snapshot`).
        Live = 5,
        /// SIGUSR1 to the recorder (it asks itself; never sent on the channel).
        Signal = 6,
    }
}

impl SnapshotTrigger {
    /// Its name in logs and in the snapshot's metadata.
    pub fn name(self) -> &'static str {
        match self {
            SnapshotTrigger::Crash => "crash",
            SnapshotTrigger::GaveUp => "gave_up",
            SnapshotTrigger::FailedRun => "failed_run",
            SnapshotTrigger::Terminal => "terminal",
            SnapshotTrigger::Live => "live",
            SnapshotTrigger::Signal => "signal",
        }
    }
}

/// "Write what you hold now."
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("momac::SnapshotRequest")]
pub struct SnapshotRequest {
    /// No frame and no stage.
    pub trace: Trace,
    /// When it was asked, monotonic ns.
    pub stamp_ns: u64,
    /// The sender's number for it (echoed in the recorder's log).
    pub request_id: u32,
    /// [`SnapshotTrigger`] code.
    pub trigger: u8,
    /// Reserved, zero.
    pub reserved: [u8; 3],
    /// Why, as text (UTF-8, zero padded).
    pub reason: [u8; SNAPSHOT_REASON_BYTES],
}

impl Default for SnapshotRequest {
    fn default() -> Self {
        Self {
            trace: Trace::default(),
            stamp_ns: 0,
            request_id: 0,
            trigger: 0,
            reserved: [0; 3],
            reason: [0; SNAPSHOT_REASON_BYTES],
        }
    }
}

impl SnapshotRequest {
    /// A request for `trigger`, asked at monotonic `stamp_ns`; `reason` is cut to fit.
    pub fn new(trigger: SnapshotTrigger, request_id: u32, stamp_ns: u64, reason: &str) -> Self {
        Self {
            stamp_ns,
            request_id,
            trigger: trigger.code(),
            reason: text::pack(reason),
            ..Self::default()
        }
    }

    /// The trigger; `None` for a code this build does not know.
    pub fn trigger(&self) -> Option<SnapshotTrigger> {
        SnapshotTrigger::from_code(self.trigger)
    }

    /// The reason's text.
    pub fn reason(&self) -> &str {
        text::unpack(&self.reason)
    }
}

/// How far the recorder's writer has got.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("momac::RecorderProgress")]
pub struct RecorderProgress {
    /// No frame and no stage.
    pub trace: Trace,
    /// When it was published, monotonic ns.
    pub stamp_ns: u64,
    /// `frame_seq` of the last stereo frame whose images and header the writer has taken in
    /// whole (written, or held in the black box's ring); 0 before the first.
    pub last_frame_seq: u64,
    /// Stereo frames taken in since the recorder started.
    pub frames: u64,
    /// Stereo frames it could not take in (its queue was full) since it started.
    pub frames_missed: u64,
}

/// The first bytes of a black-box snapshot's file name: `snapshot-NNN.mcap` in the recorder's
/// output folder (`SESSION/recording` by default).
pub const SNAPSHOT_FILE_PREFIX: &str = "snapshot-";

/// The MCAP format's magic: a file starts with it, and a complete one (footer written) also
/// ends with it. The mcap crate's `MAGIC`; kept here so that launch and tools that wait for a
/// snapshot need no MCAP reader (a test in `tests/tests/snapshot.rs` holds them equal).
pub const MCAP_MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// The snapshot files in `dir` (none if it does not exist), by name.
pub fn snapshot_files(dir: &std::path::Path) -> std::collections::BTreeSet<std::path::PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Default::default();
    };
    entries
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(SNAPSHOT_FILE_PREFIX) && n.ends_with(".mcap"))
        })
        .collect()
}

/// Whether the MCAP file at `path` is complete: it ends with [`MCAP_MAGIC`] (its writer wrote
/// the footer and closed it).
pub fn is_complete_mcap(path: &std::path::Path) -> bool {
    use std::io::{Read, Seek, SeekFrom};
    let Ok(mut f) = std::fs::File::open(path) else {
        return false;
    };
    let n = MCAP_MAGIC.len() as i64;
    let mut tail = [0u8; 8];
    f.metadata().is_ok_and(|m| m.len() >= 2 * n as u64)
        && f.seek(SeekFrom::End(-n)).is_ok()
        && f.read_exact(&mut tail).is_ok()
        && &tail == MCAP_MAGIC
}

/// A complete snapshot file in `dir` that is not in `before` (what [`snapshot_files`] listed
/// before the request), the last by name if several.
pub fn new_complete_snapshot(
    dir: &std::path::Path,
    before: &std::collections::BTreeSet<std::path::PathBuf>,
) -> Option<std::path::PathBuf> {
    snapshot_files(dir)
        .into_iter()
        .rev()
        .find(|p| !before.contains(p) && is_complete_mcap(p))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_keeps_its_trigger_and_reason() {
        let r = SnapshotRequest::new(SnapshotTrigger::Crash, 7, 11, "segment exited on signal 9");
        assert_eq!(r.trigger(), Some(SnapshotTrigger::Crash));
        assert_eq!(r.reason(), "segment exited on signal 9");
        let unknown = SnapshotRequest { trigger: 99, ..r };
        assert_eq!(unknown.trigger(), None);
        let names: std::collections::BTreeSet<_> =
            SnapshotTrigger::ALL.iter().map(|t| t.name()).collect();
        assert_eq!(names.len(), SnapshotTrigger::ALL.len());
    }

    #[test]
    fn only_a_new_snapshot_that_ends_with_the_magic_is_complete() {
        let dir = std::env::temp_dir().join(format!("momac-snapshot-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let magic = MCAP_MAGIC.as_slice();
        let old = dir.join("snapshot-000.mcap");
        std::fs::write(&old, [magic, b"old", magic].concat()).unwrap();
        std::fs::write(dir.join("recording-000.mcap"), [magic, magic].concat()).unwrap();
        let before = snapshot_files(&dir);
        assert_eq!(before.len(), 1);
        assert_eq!(
            new_complete_snapshot(&dir, &before),
            None,
            "only the old one"
        );
        let new = dir.join("snapshot-001.mcap");
        std::fs::write(&new, [magic, b"chunks"].concat()).unwrap();
        assert_eq!(
            new_complete_snapshot(&dir, &before),
            None,
            "still being written"
        );
        std::fs::write(&new, [magic, b"chunks", magic].concat()).unwrap();
        assert_eq!(new_complete_snapshot(&dir, &before), Some(new));
        assert!(snapshot_files(&dir.join("absent")).is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
