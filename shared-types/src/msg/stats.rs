//! `process/stats` and `process/heartbeat`: each process's liveness and its own figures.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use super::channel::{Channel, PROCESS_QOS};
use super::code_enum;
use super::trace::Trace;

code_enum! {
    /// How a run ended, as the process that ends it announces it (`Heartbeat::run_outcome`).
    RunOutcome {
        /// The task was done (the target gripped, a replay at its end).
        Success = 1,
        /// The run gave up (a time limit passed without the grip).
        Failure = 2,
    }
}

/// The stats channel (one message per process per second).
pub const STATS_CHANNEL: Channel = Channel {
    service: "momac/process/stats",
    event: "momac/process/stats/event",
    qos: PROCESS_QOS,
};

/// The heartbeat channel (launch's health check).
pub const HEARTBEAT_CHANNEL: Channel = Channel {
    service: "momac/process/heartbeat",
    event: "momac/process/heartbeat/event",
    qos: PROCESS_QOS,
};

/// A process name as fixed-capacity UTF-8, zero padded.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("momac::ProcessName")]
pub struct ProcessName {
    /// UTF-8 bytes, zero padded.
    pub bytes: [u8; 24],
}

impl ProcessName {
    /// The name, cut at a character boundary to the 24-byte capacity.
    pub fn new(name: &str) -> Self {
        let mut end = name.len().min(24);
        while !name.is_char_boundary(end) {
            end -= 1;
        }
        let mut bytes = [0u8; 24];
        bytes[..end].copy_from_slice(&name.as_bytes()[..end]);
        Self { bytes }
    }

    /// The name; bytes that are not UTF-8 (a misbehaving peer) give `"?"`.
    pub fn as_str(&self) -> &str {
        let len = self
            .bytes
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(self.bytes.len());
        std::str::from_utf8(&self.bytes[..len]).unwrap_or("?")
    }
}

/// "I am alive", once per second and right after start (launch's readiness signal).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("momac::Heartbeat")]
pub struct Heartbeat {
    /// No frame and no stage (`frame_seq` 0); carried so every channel has the same header.
    pub trace: Trace,
    /// Which process.
    pub process: ProcessName,
    /// Its OS process id.
    pub pid: u32,
    /// Non-zero once the process has finished `start` and is processing.
    pub ready: u8,
    /// Non-zero when the process announces that the run is done (control after the grasp, a
    /// replay at the end of its file): launch then stops everything and reports.
    pub run_done: u8,
    /// With `run_done`: how the run ended, a [`RunOutcome`] code (0 before it is done).
    pub run_outcome: u8,
    /// Reserved, zero.
    pub reserved: u8,
    /// Heartbeat counter since start, from 0.
    pub sequence: u64,
    /// Monotonic time of sending, ns.
    pub stamp_ns: u64,
}

/// Percentiles of one HDR histogram over the last stats interval, ns.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("momac::LatencySummary")]
pub struct LatencySummary {
    /// Values recorded in the interval.
    pub count: u64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Maximum, ns.
    pub max_ns: u64,
}

/// A process's own figures, once per second.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("momac::ProcessStats")]
pub struct ProcessStats {
    /// No frame and no stage (`frame_seq` 0); carried so every channel has the same header.
    pub trace: Trace,
    /// Which process.
    pub process: ProcessName,
    /// Its OS process id.
    pub pid: u32,
    /// CPU the process is pinned to, or −1 when not pinned.
    pub cpu_core: i32,
    /// Monotonic time of this report, ns.
    pub stamp_ns: u64,
    /// Time since the process started, ns.
    pub uptime_ns: u64,
    /// Messages received since start.
    pub messages_in: u64,
    /// Messages out since start: published, plus a process's own output elsewhere (bridge:
    /// commands written to the serial line).
    pub messages_out: u64,
    /// Samples published on the process's pipeline channel since start (what a subscriber
    /// that missed nothing received; the recorder's count is checked against it).
    pub messages_published: u64,
    /// Messages lost to overflow or skipped as stale since start.
    pub dropped: u64,
    /// Deadlines missed (an upstream went silent) since start.
    pub deadline_misses: u64,
    /// Errors handled (bad frames, failed writes) since start.
    pub errors: u64,
    /// The process's own stage latency (input trace stamp → its output) this interval.
    pub stage_latency: LatencySummary,
    /// Its loop period this interval.
    pub loop_period: LatencySummary,
    /// CPU time used this interval, in thousandths of one core.
    pub cpu_permille: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_cut_at_char_boundaries() {
        assert_eq!(ProcessName::new("segment").as_str(), "segment");
        let long = "ééééééééééééééééééééé"; // 42 bytes
        let n = ProcessName::new(long);
        assert_eq!(n.as_str().len(), 24);
        let mut bad = ProcessName::default();
        bad.bytes[0] = 0xff;
        assert_eq!(bad.as_str(), "?");
    }
}
