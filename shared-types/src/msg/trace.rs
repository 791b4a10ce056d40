//! The trace header: which frame a message derives from and when each stage produced it.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use super::code_enum;

code_enum! {
    /// A stage of the pipeline, in data-flow order; the index into [`Trace::stamps_ns`].
    Stage {
        /// The instant the frame represents (exposure), stamped by `capture`.
        Capture = 0,
        /// `segment` published the blob pair.
        Segment = 1,
        /// `triangulate` published the target estimate.
        Triangulate = 2,
        /// `control` published the actuator command.
        Control = 3,
        /// `bridge` handed the command's last byte to the serial port (the write completed).
        Bridge = 4,
    }
}

/// Number of [`Stage`]s.
pub const STAGE_COUNT: usize = 5;

impl Stage {
    /// The stage's name as reports and histograms tag it.
    pub const fn name(self) -> &'static str {
        match self {
            Stage::Capture => "capture",
            Stage::Segment => "segment",
            Stage::Triangulate => "triangulate",
            Stage::Control => "control",
            Stage::Bridge => "bridge",
        }
    }
}

/// Carried by every message: the frame it derives from and the `CLOCK_MONOTONIC` time (ns) at
/// which each stage produced it, 0 where a stage has not (yet) touched it. Each stage copies
/// its input's trace and stamps its own slot, so any downstream process can compute per-stage
/// and end-to-end latency without asking anyone.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("momac::Trace")]
pub struct Trace {
    /// Sequence number of the stereo frame this message derives from (frames count from 1;
    /// 0 = derived from no frame, e.g. a command issued while the target is lost).
    pub frame_seq: u64,
    /// Monotonic time per [`Stage`] (index = `Stage::code()`), ns; 0 = not stamped.
    pub stamps_ns: [u64; STAGE_COUNT],
    /// The publisher's own count of the samples it sent on this channel, this one included
    /// (from 1), stamped by the process harness at publish time: a reader that sees 5 after 3
    /// from the same [`Trace::publisher_pid`] missed one (the recorder counts what it missed
    /// this way). 0 = not published through the harness.
    pub publish_seq: u32,
    /// OS process id of the publisher that stamped `publish_seq` (a restarted process counts
    /// from 1 again under its new pid).
    pub publisher_pid: u32,
}

impl Trace {
    /// A trace for frame `frame_seq` captured at `capture_ns`.
    pub fn for_frame(frame_seq: u64, capture_ns: u64) -> Self {
        let mut t = Trace {
            frame_seq,
            ..Trace::default()
        };
        t.stamp(Stage::Capture, capture_ns);
        t
    }

    /// Records that `stage` produced this message at `now_ns`.
    pub fn stamp(&mut self, stage: Stage, now_ns: u64) {
        self.stamps_ns[stage.code() as usize] = now_ns;
    }

    /// When `stage` produced this message, if it did.
    pub fn at(&self, stage: Stage) -> Option<u64> {
        match self.stamps_ns[stage.code() as usize] {
            0 => None,
            t => Some(t),
        }
    }

    /// Time from `from` to `to`, ns; `None` unless both are stamped and in order.
    pub fn latency_ns(&self, from: Stage, to: Stage) -> Option<u64> {
        self.at(to)?.checked_sub(self.at(from)?)
    }

    /// The latency of `stage` itself: from the nearest earlier stamped stage to it.
    pub fn stage_latency_ns(&self, stage: Stage) -> Option<u64> {
        let end = self.at(stage)?;
        let prev = (0..stage.code())
            .rev()
            .find_map(|c| self.at(Stage::from_code(c)?))?;
        end.checked_sub(prev)
    }

    /// Capture to command on the wire: the end-to-end figure of SPEC §8.
    pub fn end_to_end_ns(&self) -> Option<u64> {
        self.latency_ns(Stage::Capture, Stage::Bridge)
    }
}

/// One end-to-end measure: what it counts, the histogram it is kept in and the label every
/// report shows it under.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EndToEnd {
    /// The bridge's histogram (its interval-log tag is `bridge.<histogram>`).
    pub histogram: &'static str,
    /// The name reports show it under.
    pub label: &'static str,
    /// What one sample is, as one line for a report's footnote.
    pub definition: &'static str,
}

/// Every command written to the wire: capture of the frame it derives from → its last byte on
/// the wire. Control answers on its own period from the newest estimate, so a frame's
/// estimate is re-issued in several commands, each later than the first: this measure counts
/// them all (SPEC §8's end to end as the robot feels it).
pub const E2E_PER_COMMAND: EndToEnd = EndToEnd {
    histogram: "e2e",
    label: "end to end per command",
    definition: "every command written: capture of the frame it derives from -> its last byte                  on the wire (commands re-issued from a held estimate included)",
};

/// The first command derived from each frame: capture → its last byte on the wire. How soon a
/// new image reaches the robot; never more samples than [`E2E_PER_COMMAND`].
pub const E2E_PER_FRAME: EndToEnd = EndToEnd {
    histogram: "e2e_frame",
    label: "end to end per frame",
    definition: "the first command derived from each frame: its capture -> that command's last                  byte on the wire",
};

/// Both end-to-end measures, per command first.
pub const END_TO_END: [EndToEnd; 2] = [E2E_PER_COMMAND, E2E_PER_FRAME];

/// Tells the first command of each frame ([`E2E_PER_FRAME`]) in a stream of commands taken in
/// the order they reached the wire. A frame is told by its capture instant, not its
/// `frame_seq` (a restarted capture counts from 1 again); a command of a frame no later than
/// the newest already counted is a re-issue (or an older frame overtaken), not a first.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FirstOfFrame {
    newest_capture_ns: u64,
}

impl FirstOfFrame {
    /// Whether the command whose frame was captured at `capture_ns` is its frame's first;
    /// 0 (derived from no frame) never is.
    pub fn is_first(&mut self, capture_ns: u64) -> bool {
        if capture_ns == 0 || capture_ns <= self.newest_capture_ns {
            return false;
        }
        self.newest_capture_ns = capture_ns;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latencies_follow_the_stamps() {
        let mut t = Trace::for_frame(7, 1_000);
        t.stamp(Stage::Segment, 1_500);
        t.stamp(Stage::Control, 4_000);
        t.stamp(Stage::Bridge, 10_000);
        assert_eq!(t.stage_latency_ns(Stage::Segment), Some(500));
        // Triangulate not stamped: control's latency counts from the segment stamp.
        assert_eq!(t.stage_latency_ns(Stage::Control), Some(2_500));
        assert_eq!(t.stage_latency_ns(Stage::Triangulate), None);
        assert_eq!(t.end_to_end_ns(), Some(9_000));
        assert_eq!(t.stage_latency_ns(Stage::Capture), None);
    }

    #[test]
    fn out_of_order_stamps_give_no_latency() {
        let mut t = Trace::for_frame(1, 5_000);
        t.stamp(Stage::Segment, 4_000);
        assert_eq!(t.latency_ns(Stage::Capture, Stage::Segment), None);
    }

    #[test]
    fn only_the_first_command_of_a_newer_frame_is_a_first() {
        let mut f = FirstOfFrame::default();
        // Frame at 100: a command, then two re-issues; frame 200; an overtaken 150; no frame.
        let firsts: Vec<bool> = [100, 100, 100, 200, 150, 0, 200, 300]
            .into_iter()
            .map(|c| f.is_first(c))
            .collect();
        assert_eq!(
            firsts,
            [true, false, false, true, false, false, false, true]
        );
        assert_ne!(E2E_PER_COMMAND.histogram, E2E_PER_FRAME.histogram);
        assert_ne!(E2E_PER_COMMAND.label, E2E_PER_FRAME.label);
    }

    #[test]
    fn stage_codes_round_trip() {
        assert_eq!(Stage::ALL.len(), STAGE_COUNT);
        for s in Stage::ALL {
            assert_eq!(Stage::from_code(s.code()), Some(*s));
        }
        assert_eq!(Stage::from_code(200), None);
    }
}
