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

code_enum! {
    /// Why a run ended as it did ([`RunReason::code`]): what a person reads to act on.
    OutcomeReason {
        /// The target was gripped and held.
        Gripped = 1,
        /// The target was never seen (by both cameras, with a solution) during the run.
        NeverSeen = 2,
        /// The target was seen, then lost for [`RunReason::duration_ms`] until the end.
        Lost = 3,
        /// The target can never be gripped where it is (above the arm's reach, below the
        /// floor band, too small to see at its range).
        Unreachable = 4,
        /// The fingers closed on nothing [`RunReason::count`] times.
        GripMissed = 5,
        /// The time limit passed while the target was seen and pursued.
        TimeLimit = 6,
        /// A process the run cannot do without was given up ([`RunReason::process`]).
        ProcessGaveUp = 7,
        /// The run was stopped from outside (Ctrl-C, SIGTERM, the run's duration).
        Stopped = 8,
        /// The source of the run's input ended (a replay at the end of its recording).
        SourceEnded = 9,
    }
}

/// Capacity of [`RunReason::detail`], bytes.
pub const REASON_DETAIL_BYTES: usize = 96;

/// Why a run ended: a reason code with the figures it names and a one-line detail, carried
/// with the outcome in every heartbeat once the run is done (`Heartbeat::run_reason`).
///
/// ```
/// use momac_types::msg::{OutcomeReason, RunReason};
///
/// let r = RunReason::lost(4.3).with_detail("last seen 800 mm ahead");
/// assert_eq!(r.code(), Some(OutcomeReason::Lost));
/// assert_eq!(r.to_string(), "the target was lost for 4.3 s until the end (last seen 800 mm ahead)");
/// ```
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("momac::RunReason")]
pub struct RunReason {
    /// An [`OutcomeReason`] code; 0: none given.
    pub reason: u8,
    /// Reserved, zero.
    pub reserved: [u8; 3],
    /// With `grip_missed`: how many times the fingers closed on nothing.
    pub count: u32,
    /// With `lost`: how long the target was out of sight at the end, ms; with `gripped`: the
    /// run's time to grip, ms (0 when unknown).
    pub duration_ms: u32,
    /// With `process_gave_up`: the process.
    pub process: ProcessName,
    /// What the data says beyond the code (sizes, ranges, thresholds), UTF-8, zero padded.
    pub detail: [u8; REASON_DETAIL_BYTES],
}

impl Default for RunReason {
    fn default() -> Self {
        Self {
            reason: 0,
            reserved: [0; 3],
            count: 0,
            duration_ms: 0,
            process: ProcessName::default(),
            detail: [0; REASON_DETAIL_BYTES],
        }
    }
}

impl RunReason {
    /// A reason of `code` alone.
    pub fn new(code: OutcomeReason) -> Self {
        Self {
            reason: code.code(),
            ..Self::default()
        }
    }

    /// The target was gripped, `time_s` after the start (0: unknown).
    pub fn gripped(time_s: f64) -> Self {
        Self {
            duration_ms: duration_ms(time_s),
            ..Self::new(OutcomeReason::Gripped)
        }
    }

    /// The target was lost for `seconds` until the end.
    pub fn lost(seconds: f64) -> Self {
        Self {
            duration_ms: duration_ms(seconds),
            ..Self::new(OutcomeReason::Lost)
        }
    }

    /// The fingers closed on nothing `count` times.
    pub fn grip_missed(count: u32) -> Self {
        Self {
            count,
            ..Self::new(OutcomeReason::GripMissed)
        }
    }

    /// The target can never be gripped, and `why` (control's verdict).
    pub fn unreachable(why: &str) -> Self {
        Self::new(OutcomeReason::Unreachable).with_detail(why)
    }

    /// Process `name` was given up.
    pub fn process_gave_up(name: &str) -> Self {
        Self {
            process: ProcessName::new(name),
            ..Self::new(OutcomeReason::ProcessGaveUp)
        }
    }

    /// The same reason with `detail`, cut at a character boundary to
    /// [`REASON_DETAIL_BYTES`].
    pub fn with_detail(mut self, detail: &str) -> Self {
        self.detail = super::text::pack(detail);
        self
    }

    /// [`RunReason::duration_ms`] in seconds.
    pub fn seconds(&self) -> f64 {
        self.duration_ms as f64 / 1e3
    }

    /// The reason; `None` when none was given or the code is unknown to this build.
    pub fn code(&self) -> Option<OutcomeReason> {
        OutcomeReason::from_code(self.reason)
    }

    /// The detail; bytes that are not UTF-8 (a misbehaving peer) give `"?"`.
    pub fn detail(&self) -> &str {
        super::text::unpack(&self.detail)
    }

    /// The code's name as reports spell it (`never_seen`), `""` when none was given.
    pub fn name(&self) -> &'static str {
        match self.code() {
            None => "",
            Some(OutcomeReason::Gripped) => "gripped",
            Some(OutcomeReason::NeverSeen) => "never_seen",
            Some(OutcomeReason::Lost) => "lost",
            Some(OutcomeReason::Unreachable) => "unreachable",
            Some(OutcomeReason::GripMissed) => "grip_missed",
            Some(OutcomeReason::TimeLimit) => "time_limit",
            Some(OutcomeReason::ProcessGaveUp) => "process_gave_up",
            Some(OutcomeReason::Stopped) => "stopped",
            Some(OutcomeReason::SourceEnded) => "source_ended",
        }
    }
}

/// Seconds as [`RunReason::duration_ms`]: NaN and negative give 0, beyond `u32` saturates.
fn duration_ms(s: f64) -> u32 {
    if s.is_finite() {
        (s * 1e3).round().clamp(0.0, u32::MAX as f64) as u32
    } else {
        0
    }
}

impl std::fmt::Display for RunReason {
    /// One line a person can act on: what happened, then the detail in parentheses.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.code() {
            None if self.reason == 0 => write!(f, "no reason given")?,
            None => write!(f, "reason code {} (unknown to this build)", self.reason)?,
            Some(OutcomeReason::Gripped) if self.duration_ms > 0 => {
                write!(f, "the target was gripped after {:.1} s", self.seconds())?
            }
            Some(OutcomeReason::Gripped) => write!(f, "the target was gripped")?,
            Some(OutcomeReason::NeverSeen) => write!(f, "the target was never seen")?,
            Some(OutcomeReason::Lost) => write!(
                f,
                "the target was lost for {:.1} s until the end",
                self.seconds()
            )?,
            Some(OutcomeReason::Unreachable) => write!(f, "the target cannot be reached")?,
            Some(OutcomeReason::GripMissed) => write!(
                f,
                "the grip missed {} time{}",
                self.count,
                if self.count == 1 { "" } else { "s" }
            )?,
            Some(OutcomeReason::TimeLimit) => write!(f, "the time limit passed before the grip")?,
            Some(OutcomeReason::ProcessGaveUp) => write!(
                f,
                "{} was given up, and the run cannot do without it",
                self.process.as_str()
            )?,
            Some(OutcomeReason::Stopped) => write!(f, "stopped")?,
            Some(OutcomeReason::SourceEnded) => write!(f, "the input ended")?,
        }
        match self.detail() {
            "" => Ok(()),
            d => write!(f, " ({d})"),
        }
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
        Self {
            bytes: super::text::pack(name),
        }
    }

    /// The name; bytes that are not UTF-8 (a misbehaving peer) give `"?"`.
    pub fn as_str(&self) -> &str {
        super::text::unpack(&self.bytes)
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
    /// With `run_done`: why the run ended so (reason 0: none given).
    pub run_reason: RunReason,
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

    #[test]
    fn reasons_read_as_one_line_and_survive_any_bytes() {
        assert_eq!(
            RunReason::grip_missed(3).to_string(),
            "the grip missed 3 times"
        );
        assert_eq!(
            RunReason::process_gave_up("sim")
                .with_detail("exited 2 (bad configuration)")
                .to_string(),
            "sim was given up, and the run cannot do without it (exited 2 (bad configuration))"
        );
        assert_eq!(RunReason::lost(f64::NAN).duration_ms, 0);
        assert_eq!(RunReason::lost(-1.0).duration_ms, 0);
        assert_eq!(RunReason::lost(1e12).duration_ms, u32::MAX);
        assert_eq!(RunReason::default().to_string(), "no reason given");
        for code in OutcomeReason::ALL {
            let r = RunReason::new(*code);
            assert_eq!(r.code(), Some(*code));
            assert!(!r.name().is_empty());
        }
        let mut rng = 0x9e37_79b9_7f4a_7c15_u64;
        for _ in 0..2000 {
            let mut r = RunReason::default();
            for b in r.detail.iter_mut().chain(std::iter::once(&mut r.reason)) {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                *b = rng as u8;
            }
            let _ = (r.to_string(), r.name(), r.detail());
        }
    }

    #[test]
    fn details_are_cut_at_char_boundaries() {
        let long = "é".repeat(REASON_DETAIL_BYTES);
        let r = RunReason::new(OutcomeReason::TimeLimit).with_detail(&long);
        assert_eq!(r.detail().len(), REASON_DETAIL_BYTES);
        let r = RunReason::new(OutcomeReason::TimeLimit)
            .with_detail("ab")
            .with_detail("c");
        assert_eq!(r.detail(), "c");
    }
}
