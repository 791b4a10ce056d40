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
/// gets it at once.
pub const PROGRESS_QOS: ChannelQos = ChannelQos {
    history_size: 1,
    subscriber_max_buffer_size: 4,
    subscriber_max_borrowed_samples: 1,
    publisher_max_loaned_samples: 1,
    max_subscribers: 4,
    max_publishers: 1,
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
}
