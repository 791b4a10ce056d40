//! When a replayed frame goes out and how it is stamped, without a clock or a file: the
//! replay's rules fed with instants, so every decision is tested by numbers.
//!
//! - [`Rate::Factor`]: frame `k` is due `(capture_k − capture_0) / rate` after the first
//!   frame went out.
//! - [`Rate::Max`]: the next frame is due as soon as no frame consumer that reports progress
//!   is too far behind ([`window`]): segment (its blob pairs) and the recorder (its
//!   `recorder/progress`), each only while it is present (has a publisher on that channel:
//!   one absent from the start is not waited on, one that exits is waited on no more).
//!   A consumer still too far behind the stall timeout after the last frame went out is
//!   not waited on until it reports a newer frame (a hung or killed one does not hold the
//!   replay); the frame sent then is a stall, counted.
//! - [`Stamps::Recorded`]: the recorded capture instant shifted by one constant (the first
//!   frame is stamped when it goes out); [`Stamps::Replay`]: the instant it goes out.

use std::collections::VecDeque;

use momac_types::msg::channel::FRAME_QOS;
use momac_types::msg::{blob, recorder};

use super::{Rate, ReplayOptions, Stamps};
use crate::source::FrameConsumer;

/// How many published frames `consumer` may not have reported yet before [`Rate::Max`]
/// waits for it.
///
/// - Segment: 1. It reads the newest frame and skips older ones, so a second frame in
///   flight would go unprocessed; one at a time, it processes every frame, which is what lets
///   `--frames processed` reproduce the recorded estimates bit for bit.
/// - The recorder: as many as its frame subscription buffers
///   (`FRAME_QOS.subscriber_max_buffer_size`). It reports a frame once its writer has taken
///   it in, and a frame not yet read is not yet taken in, so no more than that many can wait
///   in the subscription: none is overwritten, however long the recorder's loop is kept from
///   the CPU. (A wider window lets the buffer overflow on a busy machine.)
pub const fn window(consumer: FrameConsumer) -> usize {
    match consumer {
        FrameConsumer::Segment => 1,
        FrameConsumer::Recorder => FRAME_QOS.subscriber_max_buffer_size,
    }
}

/// The largest [`window`]: how many published frames [`ReplayPacing`] remembers.
const MAX_WINDOW: usize = 8;

impl FrameConsumer {
    const ALL: [FrameConsumer; 2] = [FrameConsumer::Segment, FrameConsumer::Recorder];

    fn slot(self) -> usize {
        self as usize
    }

    /// Its name in log lines.
    pub fn name(self) -> &'static str {
        match self {
            FrameConsumer::Segment => "segment",
            FrameConsumer::Recorder => "the recorder",
        }
    }

    /// The channel it reports progress on.
    pub fn service(self) -> &'static str {
        match self {
            FrameConsumer::Segment => blob::CHANNEL.service,
            FrameConsumer::Recorder => recorder::PROGRESS_CHANNEL.service,
        }
    }
}

/// What [`ReplayPacing`] knows of one frame consumer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Follower {
    /// It has a publisher on its progress channel.
    present: bool,
    /// The newest frame it reported (0: none yet).
    last_seq: u64,
    /// It did not report in time: not waited on until it reports a newer frame.
    given_up: bool,
    /// Its first give-up or departure was logged.
    warned: bool,
}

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
    /// The sequence numbers of the last [`MAX_WINDOW`] frames sent, oldest first.
    recent: VecDeque<u64>,
    /// When the last frame went out.
    last_sent_ns: u64,
    /// By [`FrameConsumer::slot`].
    followers: [Follower; 2],
    stalls: u64,
    warnings: VecDeque<String>,
}

impl ReplayPacing {
    /// Pacing by `options`, before the first frame. Segment is taken as present and the
    /// recorder as absent until [`ReplayPacing::set_present`] says otherwise.
    pub fn new(options: &ReplayOptions) -> Self {
        let follower = |present| Follower {
            present,
            last_seq: 0,
            given_up: false,
            warned: false,
        };
        Self {
            rate: options.rate,
            stamps: options.stamps,
            stall_ns: options.stall.as_nanos() as u64,
            anchor: None,
            recent: VecDeque::with_capacity(MAX_WINDOW),
            last_sent_ns: 0,
            followers: [follower(true), follower(false)],
            stalls: 0,
            warnings: VecDeque::new(),
        }
    }

    /// Back to before the first frame (who is present stays).
    pub fn restart(&mut self) {
        self.anchor = None;
        self.recent.clear();
        self.stalls = 0;
        self.warnings.clear();
        for f in &mut self.followers {
            *f = Follower {
                present: f.present,
                last_seq: 0,
                given_up: false,
                warned: false,
            };
        }
    }

    /// Published frames `consumer` has not reported yet (at most [`MAX_WINDOW`]).
    fn behind(&self, consumer: FrameConsumer) -> usize {
        let last = self.followers[consumer.slot()].last_seq;
        self.recent.iter().rev().take_while(|&&s| s > last).count()
    }

    /// `consumer` holds the next frame back.
    fn holds(&self, consumer: FrameConsumer) -> bool {
        let f = self.followers[consumer.slot()];
        self.rate == Rate::Max
            && f.present
            && !f.given_up
            && self.behind(consumer) >= window(consumer)
    }

    /// Some consumer holds the next frame back.
    pub fn is_held(&self) -> bool {
        FrameConsumer::ALL.into_iter().any(|c| self.holds(c))
    }

    /// When the frame recorded at `recorded_ns` is due, `CLOCK_MONOTONIC` ns (0: now).
    pub fn due_ns(&self, recorded_ns: u64) -> u64 {
        match self.rate {
            Rate::Factor(rate) => self.anchor.map_or(0, |a| {
                let dt_ns = recorded_ns.saturating_sub(a.capture0_ns);
                a.start_ns.saturating_add(scale_ns(dt_ns, rate))
            }),
            Rate::Max if self.is_held() => self.last_sent_ns.saturating_add(self.stall_ns),
            Rate::Max => 0,
        }
    }

    /// Frame `sequence`, recorded at `recorded_ns`, goes out at `now_ns`: a consumer still
    /// holding it back is not waited on any more (a stall, counted and logged once), and the
    /// frame's capture stamp is returned.
    pub fn send(&mut self, sequence: u64, recorded_ns: u64, now_ns: u64) -> u64 {
        let mut stalled = false;
        for c in FrameConsumer::ALL {
            if !self.holds(c) {
                continue;
            }
            stalled = true;
            let last = self.recent.back().copied().unwrap_or(0);
            let f = &mut self.followers[c.slot()];
            f.given_up = true;
            if !std::mem::replace(&mut f.warned, true) {
                let timeout_ms = self.stall_ns / 1_000_000;
                let reported = match f.last_seq {
                    0 => "none yet".to_owned(),
                    s => format!("frame {s}"),
                };
                self.warnings.push_back(format!(
                    "replay: no progress from {} within {timeout_ms} ms of frame {last} (its last report: {reported}): frame {sequence} sent anyway, and {} is not waited on until it reports a newer frame (stalls are counted; logged once)",
                    c.name(),
                    c.name(),
                ));
            }
        }
        self.stalls += u64::from(stalled);
        let anchor = *self.anchor.get_or_insert(Anchor {
            start_ns: now_ns,
            capture0_ns: recorded_ns,
        });
        if self.recent.len() == MAX_WINDOW {
            self.recent.pop_front();
        }
        self.recent.push_back(sequence);
        self.last_sent_ns = now_ns;
        match self.stamps {
            Stamps::Recorded => shifted_ns(recorded_ns, anchor.capture0_ns, anchor.start_ns),
            Stamps::Replay => now_ns,
        }
    }

    /// With [`Rate::Max`]: `consumer` has got as far as frame `frame_seq`. `true` when that
    /// releases the next frame (it is due now). A report of a frame not sent yet (a report
    /// from before this replay) is ignored.
    pub fn progress(&mut self, consumer: FrameConsumer, frame_seq: u64) -> bool {
        let newest = self.recent.back().copied().unwrap_or(0);
        if self.rate != Rate::Max || frame_seq > newest {
            return false;
        }
        let held = self.is_held();
        let f = &mut self.followers[consumer.slot()];
        if frame_seq > f.last_seq {
            f.given_up = false;
        }
        f.last_seq = frame_seq;
        held && !self.is_held()
    }

    /// Whether `consumer` has a publisher on its progress channel now. `true` when its
    /// absence releases the next frame. One that leaves after it reported, or while waited
    /// on, is logged once.
    pub fn set_present(&mut self, consumer: FrameConsumer, present: bool) -> bool {
        let held = self.is_held();
        let waited_on = self.holds(consumer);
        let f = &mut self.followers[consumer.slot()];
        // Said when it matters: it was waited on, or had been reporting (not at the start).
        let mattered = waited_on || (f.present && !f.given_up && f.last_seq > 0);
        if mattered && !present && !std::mem::replace(&mut f.warned, true) {
            self.warnings.push_back(format!(
                "replay: {} has gone (no publisher on {}): not waited on until it is back (logged once)",
                consumer.name(),
                consumer.service()
            ));
        }
        f.present = present;
        held && !self.is_held()
    }

    /// Frames sent while a consumer still held them back.
    pub fn stalls(&self) -> u64 {
        self.stalls
    }

    /// The next condition worth one log line (a consumer given up on, or gone).
    pub fn take_warning(&mut self) -> Option<String> {
        self.warnings.pop_front()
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
        assert!(
            !p.progress(FrameConsumer::Segment, 1),
            "a factor is not paced by answers"
        );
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
            !p.progress(FrameConsumer::Segment, 9),
            "another frame's answer does not release it"
        );
        assert!(p.progress(FrameConsumer::Segment, 1));
        assert_eq!(p.due_ns(2 * MS), 0, "answered: the next is due now");
        assert!(
            !p.progress(FrameConsumer::Segment, 1),
            "an answer counts once"
        );
        p.send(2, 2 * MS, 20 * MS);
        assert_eq!(p.stalls(), 0);
        // No answer to frame 2: frame 3 goes out at the timeout, a stall.
        assert_eq!(p.send(3, 3 * MS, 520 * MS), 12 * MS);
        assert_eq!(p.stalls(), 1);
        p.restart();
        assert_eq!((p.stalls(), p.due_ns(4 * MS)), (0, 0));
    }

    /// Sends frames `seqs` at 1 ms intervals from `t0_ms`, each when due (asserted due now).
    fn send_all(p: &mut ReplayPacing, seqs: std::ops::RangeInclusive<u64>, t0_ms: u64) {
        for (k, seq) in seqs.enumerate() {
            assert_eq!(p.due_ns(seq * MS), 0, "frame {seq} is due at once");
            p.send(seq, seq * MS, (t0_ms + k as u64) * MS);
        }
    }

    #[test]
    fn max_runs_at_most_a_window_ahead_of_the_recorder() {
        let w = window(FrameConsumer::Recorder) as u64;
        let mut p = pacing(Rate::Max, Stamps::Recorded);
        p.set_present(FrameConsumer::Segment, false);
        p.set_present(FrameConsumer::Recorder, true);
        send_all(&mut p, 1..=w, 100);
        assert!(p.is_held(), "{w} frames unreported: the window is full");
        assert_eq!(
            p.due_ns((w + 1) * MS),
            (100 + w - 1) * MS + 500 * MS,
            "or the timeout"
        );
        assert!(
            !p.progress(FrameConsumer::Recorder, w + 1),
            "frame {} is not sent yet",
            w + 1
        );
        assert!(
            p.progress(FrameConsumer::Recorder, 1),
            "one taken in: one more may go"
        );
        assert_eq!(p.due_ns((w + 1) * MS), 0);
        assert!(!p.progress(FrameConsumer::Recorder, 2), "already free");
        send_all(&mut p, w + 1..=w + 2, 200);
        assert!(p.is_held());
        assert_eq!(p.stalls(), 0);
        assert_eq!(p.take_warning(), None);
    }

    #[test]
    fn max_waits_for_the_slowest_present_consumer() {
        let w = window(FrameConsumer::Recorder) as u64;
        let mut p = pacing(Rate::Max, Stamps::Recorded);
        p.set_present(FrameConsumer::Recorder, true);
        // Segment answers every frame at once; the recorder takes nothing in.
        for seq in 1..=w {
            assert_eq!(p.due_ns(0), 0, "frame {seq}");
            p.send(seq, 0, seq * MS);
            assert!(p.is_held(), "segment has frame {seq} to answer");
            let released = p.progress(FrameConsumer::Segment, seq);
            assert_eq!(
                released,
                seq < w,
                "frame {seq}: the recorder holds the next"
            );
        }
        assert!(p.progress(FrameConsumer::Recorder, w / 2));
        p.send(w + 1, 0, 20 * MS);
        assert!(
            !p.progress(FrameConsumer::Recorder, w / 2 + 1),
            "segment still has frame {} to answer",
            w + 1
        );
        assert!(p.progress(FrameConsumer::Segment, w + 1));

        // Nobody present: nothing to wait for, ever.
        let mut p = pacing(Rate::Max, Stamps::Replay);
        p.set_present(FrameConsumer::Segment, false);
        send_all(&mut p, 1..=50, 0);
        assert_eq!((p.stalls(), p.take_warning()), (0, None));

        // A factor paces by the clock alone.
        let mut p = pacing(Rate::Factor(1.0), Stamps::Recorded);
        p.set_present(FrameConsumer::Recorder, true);
        p.send(1, MS, 10 * MS);
        p.send(2, 2 * MS, 11 * MS);
        assert!(!p.is_held());
        assert!(!p.progress(FrameConsumer::Recorder, 1));
        assert_eq!(p.due_ns(3 * MS), 12 * MS);
    }

    #[test]
    fn a_hung_consumer_is_given_up_until_it_reports_and_a_gone_one_is_not_waited_on() {
        let w = window(FrameConsumer::Recorder) as u64;
        let mut p = pacing(Rate::Max, Stamps::Recorded);
        p.set_present(FrameConsumer::Segment, false);
        p.set_present(FrameConsumer::Recorder, true);
        send_all(&mut p, 1..=w, 0);
        p.progress(FrameConsumer::Recorder, 2);
        send_all(&mut p, w + 1..=w + 2, 10);
        // Hung: the next frame goes at the timeout, a stall, said once.
        assert_eq!(p.due_ns(0), 511 * MS);
        p.send(w + 3, 0, 511 * MS);
        assert_eq!(p.stalls(), 1);
        let warning = p.take_warning().expect("said once");
        assert!(
            warning.contains("the recorder")
                && warning.contains(&format!("500 ms of frame {}", w + 2))
                && warning.contains("frame 2"),
            "{warning}"
        );
        send_all(&mut p, w + 4..=30, 600);
        assert_eq!(
            (p.stalls(), p.take_warning()),
            (1, None),
            "given up: not waited on"
        );
        // Reporting again: waited on again, a window behind at most.
        assert!(
            !p.progress(FrameConsumer::Recorder, 2),
            "no newer frame: still given up"
        );
        assert!(!p.is_held());
        p.progress(FrameConsumer::Recorder, 30 - w - 1);
        assert!(p.is_held(), "{} frames behind", w + 1);
        assert!(
            !p.progress(FrameConsumer::Recorder, 30 - w),
            "{w} behind: the window is full"
        );
        assert!(p.progress(FrameConsumer::Recorder, 30 - w + 1));

        // Gone while waited on: the frame is free at once, said once; back: waited on again.
        let mut p = pacing(Rate::Max, Stamps::Recorded);
        p.set_present(FrameConsumer::Segment, true);
        p.send(1, 0, 0);
        assert!(p.is_held());
        assert!(p.set_present(FrameConsumer::Segment, false));
        let w = p.take_warning().expect("said");
        assert!(
            w.contains("segment has gone") && w.contains("momac/vision/blobs"),
            "{w}"
        );
        send_all(&mut p, 2..=3, 1);
        assert!(!p.set_present(FrameConsumer::Segment, true));
        assert!(p.is_held(), "back, with frames to answer");
        assert_eq!(p.stalls(), 0, "a departure is not a stall");
        p.restart();
        assert!(!p.is_held());
    }

    #[test]
    fn recorded_stamps_never_become_zero() {
        assert_eq!(shifted_ns(5, 10, 3), 1);
        assert_eq!(shifted_ns(15, 10, 3), 8);
        assert_eq!(scale_ns(1_000, 3.0), 333);
    }
}
