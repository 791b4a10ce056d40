//! The two end-to-end measures of a command on the wire ([`E2E_PER_COMMAND`] and
//! [`E2E_PER_FRAME`], defined once in `momac_types::msg::trace`): which of them a command
//! just written counts in, and its sample.

#[cfg(doc)]
use momac_types::msg::{E2E_PER_COMMAND, E2E_PER_FRAME};
use momac_types::msg::{FirstOfFrame, Trace};

/// One command's end-to-end samples, ns: capture of its frame → its last byte on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EndToEndSample {
    /// Every command written counts ([`E2E_PER_COMMAND`]).
    pub per_command_ns: u64,
    /// Only the first command of each frame ([`E2E_PER_FRAME`]).
    pub per_frame_ns: Option<u64>,
}

/// Sorts the commands written, in wire order, into the two measures.
#[derive(Debug, Clone, Default)]
pub struct EndToEnd {
    frames: FirstOfFrame,
}

impl EndToEnd {
    /// The samples of a command whose trace (bridge-stamped) is `trace`; `None` when it lacks
    /// a capture or a bridge stamp (a stop derived from no frame).
    pub fn written(&mut self, trace: &Trace) -> Option<EndToEndSample> {
        let ns = trace.end_to_end_ns()?;
        let capture_ns = trace.at(momac_types::msg::Stage::Capture)?;
        Some(EndToEndSample {
            per_command_ns: ns,
            per_frame_ns: self.frames.is_first(capture_ns).then_some(ns),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::msg::Stage;

    fn command(frame_seq: u64, capture_ns: u64, wire_ns: u64) -> Trace {
        let mut t = Trace::for_frame(frame_seq, capture_ns);
        t.stamp(Stage::Control, wire_ns - 1);
        t.stamp(Stage::Bridge, wire_ns);
        t
    }

    #[test]
    fn a_reissued_command_counts_only_per_command() {
        // Frame 1 at 0 ms answered at 10 ms, re-issued at 30 and 50 ms from the held estimate;
        // frame 2 at 33 ms answered at 70 ms; a capture restarted (frame_seq 1 again) at 80 ms.
        let ms = 1_000_000;
        let stream = [
            command(1, 1, 10 * ms),
            command(1, 1, 30 * ms),
            command(1, 1, 50 * ms),
            command(2, 33 * ms, 70 * ms),
            command(1, 80 * ms, 90 * ms),
        ];
        let mut e2e = EndToEnd::default();
        let samples: Vec<EndToEndSample> = stream.iter().filter_map(|t| e2e.written(t)).collect();
        let per_command: Vec<u64> = samples.iter().map(|s| s.per_command_ns / ms).collect();
        let per_frame: Vec<u64> = samples
            .iter()
            .filter_map(|s| s.per_frame_ns)
            .map(|ns| ns / ms)
            .collect();
        assert_eq!(per_command, [9, 29, 49, 37, 10]);
        assert_eq!(per_frame, [9, 37, 10], "one per frame, the first command's");
        assert!(per_frame.len() <= per_command.len());
        // A stop derived from no frame carries no end-to-end sample at all.
        let mut stop = Trace::default();
        stop.stamp(Stage::Bridge, 100 * ms);
        assert_eq!(e2e.written(&stop), None);
    }
}
