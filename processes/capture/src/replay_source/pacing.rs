//! When a replayed frame goes out and how it is stamped, without a clock or a file: the
//! replay's rules fed with instants, so every decision is tested by numbers.
//!
//! - [`Rate::Factor`]: frame `k` is due `(capture_k − capture_0) / rate` after the first
//!   frame went out.
//! - [`Rate::Max`]: the next frame is due when segment's blob pair of the previous one arrives
//!   ([`ReplayPacing::acknowledge`]), or the stall timeout after it went out; a frame sent
//!   while the previous answer is still awaited is a stall, counted.
//! - [`Stamps::Recorded`]: the recorded capture instant shifted by one constant (the first
//!   frame is stamped when it goes out); [`Stamps::Replay`]: the instant it goes out.

use super::{Rate, ReplayOptions, Stamps};

/// The first replayed frame: when it went out and its recorded capture instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Anchor {
    start_ns: u64,
    capture0_ns: u64,
}

/// The replay's pacing and stamping state (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayPacing {
    rate: Rate,
    stamps: Stamps,
    stall_ns: u64,
    anchor: Option<Anchor>,
    /// With [`Rate::Max`]: the frame sent last whose blob pair has not arrived, and when it
    /// was sent.
    awaiting: Option<(u64, u64)>,
    stalls: u64,
}

impl ReplayPacing {
    /// Pacing by `options`, before the first frame.
    pub fn new(options: &ReplayOptions) -> Self {
        Self {
            rate: options.rate,
            stamps: options.stamps,
            stall_ns: options.stall.as_nanos() as u64,
            anchor: None,
            awaiting: None,
            stalls: 0,
        }
    }

    /// Back to before the first frame.
    pub fn restart(&mut self) {
        self.anchor = None;
        self.awaiting = None;
        self.stalls = 0;
    }

    /// When the frame recorded at `recorded_ns` is due, `CLOCK_MONOTONIC` ns (0: now).
    pub fn due_ns(&self, recorded_ns: u64) -> u64 {
        match self.rate {
            Rate::Factor(rate) => self.anchor.map_or(0, |a| {
                let dt_ns = recorded_ns.saturating_sub(a.capture0_ns);
                a.start_ns.saturating_add(scale_ns(dt_ns, rate))
            }),
            Rate::Max => self
                .awaiting
                .map_or(0, |(_, sent_ns)| sent_ns.saturating_add(self.stall_ns)),
        }
    }

    /// Frame `sequence`, recorded at `recorded_ns`, goes out at `now_ns`: counts a stall if
    /// the previous answer is still awaited, and returns the frame's capture stamp.
    pub fn send(&mut self, sequence: u64, recorded_ns: u64, now_ns: u64) -> u64 {
        if self.awaiting.is_some() {
            self.stalls += 1;
        }
        let anchor = *self.anchor.get_or_insert(Anchor {
            start_ns: now_ns,
            capture0_ns: recorded_ns,
        });
        if self.rate == Rate::Max {
            self.awaiting = Some((sequence, now_ns));
        }
        match self.stamps {
            Stamps::Recorded => shifted_ns(recorded_ns, anchor.capture0_ns, anchor.start_ns),
            Stamps::Replay => now_ns,
        }
    }

    /// With [`Rate::Max`]: segment's blob pair of frame `frame_seq` arrived. `true` when that
    /// was the answer awaited: the next frame (if any) is due now.
    pub fn acknowledge(&mut self, frame_seq: u64) -> bool {
        match self.awaiting {
            Some((seq, _)) if seq == frame_seq && self.rate == Rate::Max => {
                self.awaiting = None;
                true
            }
            _ => false,
        }
    }

    /// Frames sent while the previous answer was still awaited.
    pub fn stalls(&self) -> u64 {
        self.stalls
    }
}

/// `dt_ns / rate`, rounded; exact for the rate 1.
fn scale_ns(dt_ns: u64, rate: f64) -> u64 {
    if rate == 1.0 {
        dt_ns
    } else {
        (dt_ns as f64 / rate).round() as u64
    }
}

/// `capture_ns` moved by `start_ns − capture0_ns` (kept at least 1: 0 means "not stamped").
fn shifted_ns(capture_ns: u64, capture0_ns: u64, start_ns: u64) -> u64 {
    let v = i128::from(capture_ns) - i128::from(capture0_ns) + i128::from(start_ns);
    v.clamp(1, i128::from(u64::MAX)) as u64
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;
    use crate::replay_source::FrameSelection;

    fn pacing(rate: Rate, stamps: Stamps) -> ReplayPacing {
        ReplayPacing::new(&ReplayOptions {
            rate,
            frames: FrameSelection::All,
            stamps,
            stall: Duration::from_millis(500),
            ..ReplayOptions::default()
        })
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn a_factor_scales_the_recorded_intervals_from_the_first_frame_out() {
        let mut p = pacing(Rate::Factor(2.0), Stamps::Recorded);
        // Recorded at 10 s, 10.1 s, 10.3 s; the first goes out at 50 s.
        assert_eq!(p.due_ns(10_000 * MS), 0, "the first frame is due at once");
        assert_eq!(p.send(1, 10_000 * MS, 50_000 * MS), 50_000 * MS);
        assert_eq!(
            p.due_ns(10_100 * MS),
            50_050 * MS,
            "100 ms at twice the pace"
        );
        // Sent late: the stamp keeps the recorded difference, the next due stays on the grid.
        assert_eq!(p.send(2, 10_100 * MS, 50_070 * MS), 50_100 * MS);
        assert_eq!(p.due_ns(10_300 * MS), 50_150 * MS);
        assert!(!p.acknowledge(1), "a factor is not paced by answers");
        assert_eq!(p.stalls(), 0);

        let mut p = pacing(Rate::Factor(1.0), Stamps::Replay);
        p.send(7, 3 * MS, 100 * MS);
        assert_eq!(
            p.due_ns(4 * MS),
            101 * MS,
            "the rate 1 is the recorded pace exactly"
        );
        assert_eq!(
            p.send(8, 4 * MS, 101 * MS + 5),
            101 * MS + 5,
            "stamped when it goes out"
        );
    }

    #[test]
    fn max_waits_for_the_answer_or_the_stall_timeout() {
        let mut p = pacing(Rate::Max, Stamps::Recorded);
        assert_eq!(p.due_ns(MS), 0);
        p.send(1, MS, 10 * MS);
        assert_eq!(
            p.due_ns(2 * MS),
            510 * MS,
            "the stall timeout after it went out"
        );
        assert!(
            !p.acknowledge(9),
            "another frame's answer does not release it"
        );
        assert!(p.acknowledge(1));
        assert_eq!(p.due_ns(2 * MS), 0, "answered: the next is due now");
        assert!(!p.acknowledge(1), "an answer counts once");
        p.send(2, 2 * MS, 20 * MS);
        assert_eq!(p.stalls(), 0);
        // No answer to frame 2: frame 3 goes out at the timeout, a stall.
        assert_eq!(p.send(3, 3 * MS, 520 * MS), 12 * MS);
        assert_eq!(p.stalls(), 1);
        p.restart();
        assert_eq!((p.stalls(), p.due_ns(4 * MS)), (0, 0));
    }

    #[test]
    fn recorded_stamps_never_become_zero() {
        assert_eq!(shifted_ns(5, 10, 3), 1);
        assert_eq!(shifted_ns(15, 10, 3), 8);
        assert_eq!(scale_ns(1_000, 3.0), 333);
    }
}
