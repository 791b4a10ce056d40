//! A process's own figures: counters, HDR histograms (per stats interval and for the whole run),
//! CPU use. Published once per stats period as `ProcessStats`.

use std::cell::{Cell, RefCell};
use std::rc::Rc;

use hdrhistogram::Histogram;
use momac_types::msg::LatencySummary;

use crate::hlog::HistogramKind;

/// Largest value a histogram tracks, ns (60 s); larger values are clamped to it.
pub const HISTOGRAM_MAX_NS: u64 = 60_000_000_000;
/// Significant decimal digits the histograms keep (0.1 % relative error).
pub const HISTOGRAM_SIGFIG: u8 = 3;

fn new_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, HISTOGRAM_MAX_NS, HISTOGRAM_SIGFIG)
        .expect("constant histogram bounds are valid")
}

/// Percentiles of a histogram as the shared-memory message carries them.
pub fn summarize(h: &Histogram<u64>) -> LatencySummary {
    if h.is_empty() {
        return LatencySummary::default();
    }
    LatencySummary {
        count: h.len(),
        p50_ns: h.value_at_quantile(0.50),
        p99_ns: h.value_at_quantile(0.99),
        p999_ns: h.value_at_quantile(0.999),
        max_ns: h.max(),
    }
}

/// One measured quantity: its histogram over the current stats interval and over the run.
#[derive(Debug, Clone)]
pub struct HistogramPair {
    interval: Histogram<u64>,
    whole_run: Histogram<u64>,
}

impl Default for HistogramPair {
    fn default() -> Self {
        Self {
            interval: new_histogram(),
            whole_run: new_histogram(),
        }
    }
}

impl HistogramPair {
    /// Records one value, ns (0 is recorded as 1 ns; beyond [`HISTOGRAM_MAX_NS`] clamped).
    pub fn record(&mut self, ns: u64) {
        let v = ns.clamp(1, HISTOGRAM_MAX_NS);
        self.interval.saturating_record(v);
        self.whole_run.saturating_record(v);
    }

    /// The summary of the current interval.
    pub fn interval(&self) -> LatencySummary {
        summarize(&self.interval)
    }

    /// The summary of the whole run.
    pub fn whole_run(&self) -> LatencySummary {
        summarize(&self.whole_run)
    }

    /// The whole-run histogram itself (for reports that want other quantiles).
    pub fn whole_run_histogram(&self) -> &Histogram<u64> {
        &self.whole_run
    }

    /// Ends the interval: returns its summary and starts a new one.
    pub fn take_interval(&mut self) -> LatencySummary {
        let s = summarize(&self.interval);
        // An idle process has nothing to reset: skip walking the ≈ 27k buckets.
        if !self.interval.is_empty() {
            self.interval.reset();
        }
        s
    }
}

/// A named extra histogram (e.g. the bridge's `ack_rtt`), a cheap handle into the process's
/// [`Stats`]. Not carried in `ProcessStats`; read it with [`NamedHistogram::whole_run`] or
/// [`Stats::named_whole_run`] to log or print.
#[derive(Debug, Clone)]
pub struct NamedHistogram {
    name: Rc<str>,
    pair: Rc<RefCell<HistogramPair>>,
}

impl NamedHistogram {
    /// Records one value, ns.
    pub fn record(&self, ns: u64) {
        self.pair.borrow_mut().record(ns);
    }

    /// Its name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The summary of the current stats interval.
    pub fn interval(&self) -> LatencySummary {
        self.pair.borrow().interval()
    }

    /// The summary of the whole run.
    pub fn whole_run(&self) -> LatencySummary {
        self.pair.borrow().whole_run()
    }
}

/// The counters of `ProcessStats`, all since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Messages received.
    pub messages_in: u64,
    /// Messages out: published, plus what a process counts as its own output (bridge: the
    /// commands written to the serial line).
    pub messages_out: u64,
    /// Samples published on the process's counted ports (its pipeline channel): the number a
    /// subscriber that missed nothing received.
    pub published: u64,
    /// Messages lost to overflow or skipped as stale.
    pub dropped: u64,
    /// Deadlines missed.
    pub deadline_misses: u64,
    /// Errors handled.
    pub errors: u64,
}

#[derive(Debug, Default)]
struct Inner {
    messages_in: Cell<u64>,
    messages_out: Cell<u64>,
    published: Cell<u64>,
    dropped: Cell<u64>,
    deadline_misses: Cell<u64>,
    errors: Cell<u64>,
    stage_latency: RefCell<HistogramPair>,
    loop_period: RefCell<HistogramPair>,
    last_tick_ns: Cell<Option<u64>>,
    named: RefCell<Vec<NamedHistogram>>,
}

/// The process's figures. A cheap handle (`Rc`): ports and the event loop hold clones and count
/// into it; the process records its stage latency and loop ticks through
/// [`Process::stats`](crate::Process::stats). Single-threaded, like the iceoryx2 ports.
#[derive(Debug, Clone, Default)]
pub struct Stats {
    inner: Rc<Inner>,
}

fn bump(c: &Cell<u64>, n: u64) {
    c.set(c.get().saturating_add(n));
}

impl Stats {
    /// Records the process's own stage latency (input trace stamp → its output), ns.
    pub fn record_stage_latency_ns(&self, ns: u64) {
        self.inner.stage_latency.borrow_mut().record(ns);
    }

    /// A tap's wake-up handled (a process with no trace to measure from: the recorder, the
    /// live view): its work since `started_ns` is the stage latency, and the loop ticks now.
    pub fn wake_handled(&self, started_ns: u64) {
        let now = crate::sched::monotonic_ns();
        self.record_stage_latency_ns(now.saturating_sub(started_ns));
        self.loop_tick(now);
    }

    /// Marks one iteration of the process's main activity at `now_ns` (monotonic): the interval
    /// since the previous tick goes into the loop-period histogram. The first tick only sets the
    /// reference.
    pub fn loop_tick(&self, now_ns: u64) {
        if let Some(prev) = self.inner.last_tick_ns.get()
            && now_ns >= prev
        {
            self.inner.loop_period.borrow_mut().record(now_ns - prev);
        }
        self.inner.last_tick_ns.set(Some(now_ns));
    }

    /// Counts one handled error (a bad frame, a failed write).
    pub fn count_error(&self) {
        bump(&self.inner.errors, 1);
    }

    /// Counts `n` messages lost or skipped as stale.
    pub fn count_dropped(&self, n: u64) {
        bump(&self.inner.dropped, n);
    }

    /// Counts `n` messages received (ports do this themselves).
    pub fn count_in(&self, n: u64) {
        bump(&self.inner.messages_in, n);
    }

    /// Counts `n` messages out that are not samples on a port (bridge's serial commands);
    /// ports count what they publish themselves, in `published` too.
    pub fn count_out(&self, n: u64) {
        bump(&self.inner.messages_out, n);
    }

    /// Counts `n` samples published on a counted port (also messages out).
    pub(crate) fn count_published(&self, n: u64) {
        bump(&self.inner.messages_out, n);
        bump(&self.inner.published, n);
    }

    /// Counts one missed deadline (the event loop does this itself).
    pub fn count_deadline_miss(&self) {
        bump(&self.inner.deadline_misses, 1);
    }

    /// The histogram called `name`, created on first use.
    pub fn histogram(&self, name: &str) -> NamedHistogram {
        let mut named = self.inner.named.borrow_mut();
        if let Some(h) = named.iter().find(|h| &*h.name == name) {
            return h.clone();
        }
        let h = NamedHistogram {
            name: name.into(),
            pair: Rc::default(),
        };
        named.push(h.clone());
        h
    }

    /// Whole-run summaries of every named histogram, in creation order.
    pub fn named_whole_run(&self) -> Vec<(String, LatencySummary)> {
        self.inner
            .named
            .borrow()
            .iter()
            .map(|h| (h.name.to_string(), h.whole_run()))
            .collect()
    }

    /// The counters since start.
    pub fn counters(&self) -> Counters {
        let i = &self.inner;
        Counters {
            messages_in: i.messages_in.get(),
            messages_out: i.messages_out.get(),
            published: i.published.get(),
            dropped: i.dropped.get(),
            deadline_misses: i.deadline_misses.get(),
            errors: i.errors.get(),
        }
    }

    /// Whole-run stage latency.
    pub fn stage_latency_whole_run(&self) -> LatencySummary {
        self.inner.stage_latency.borrow().whole_run()
    }

    /// Whole-run loop period.
    pub fn loop_period_whole_run(&self) -> LatencySummary {
        self.inner.loop_period.borrow().whole_run()
    }

    /// Ends a stats interval: `(stage latency, loop period)` of the interval, then resets the
    /// interval histograms (named ones too); whole-run histograms keep everything.
    #[cfg(test)]
    pub(crate) fn take_interval(&self) -> (LatencySummary, LatencySummary) {
        self.take_interval_with(&mut |_, _| {})
    }

    /// Ends a stats interval like `take_interval`, first showing `visit` every non-empty interval histogram
    /// (stage latency, loop period, then the named ones in creation order) — the interval log
    /// writes them there, before the reset.
    pub(crate) fn take_interval_with(
        &self,
        visit: &mut dyn FnMut(HistogramKind<'_>, &Histogram<u64>),
    ) -> (LatencySummary, LatencySummary) {
        let mut take = |kind: HistogramKind<'_>, pair: &RefCell<HistogramPair>| {
            let mut pair = pair.borrow_mut();
            if !pair.interval.is_empty() {
                visit(kind, &pair.interval);
            }
            pair.take_interval()
        };
        let stage = take(HistogramKind::StageLatency, &self.inner.stage_latency);
        let period = take(HistogramKind::LoopPeriod, &self.inner.loop_period);
        for h in self.inner.named.borrow().iter() {
            let s = take(HistogramKind::Named(&h.name), &h.pair);
            if s.count > 0 {
                tracing::debug!(
                    "{}: count {} p50 {} ns p99 {} ns max {} ns",
                    h.name,
                    s.count,
                    s.p50_ns,
                    s.p99_ns,
                    s.max_ns
                );
            }
        }
        (stage, period)
    }
}

/// CPU time of this process between two reports (`getrusage(RUSAGE_SELF)`: all threads).
#[derive(Debug)]
pub(crate) struct CpuMeter {
    last_cpu_us: u64,
    last_wall_ns: u64,
}

pub(crate) fn process_cpu_us() -> u64 {
    // SAFETY: a zeroed rusage is a valid out-parameter for getrusage.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `ru` is a valid, writable rusage.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) } != 0 {
        return 0;
    }
    let tv = |t: libc::timeval| t.tv_sec as u64 * 1_000_000 + t.tv_usec as u64;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

impl CpuMeter {
    pub(crate) fn new(now_ns: u64) -> Self {
        Self {
            last_cpu_us: process_cpu_us(),
            last_wall_ns: now_ns,
        }
    }

    /// CPU used since the previous call, in thousandths of one core.
    pub(crate) fn permille(&mut self, now_ns: u64) -> u32 {
        let cpu = process_cpu_us();
        let d_cpu_ns = cpu.saturating_sub(self.last_cpu_us) * 1000;
        let d_wall_ns = now_ns.saturating_sub(self.last_wall_ns);
        self.last_cpu_us = cpu;
        self.last_wall_ns = now_ns;
        if d_wall_ns == 0 {
            return 0;
        }
        (d_cpu_ns as u128 * 1000 / d_wall_ns as u128).min(u32::MAX as u128) as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_reset_but_the_whole_run_keeps_everything() {
        let s = Stats::default();
        for v in [1_000, 2_000, 3_000] {
            s.record_stage_latency_ns(v);
        }
        let (stage, period) = s.take_interval();
        assert_eq!(stage.count, 3);
        assert_eq!(period.count, 0);
        assert!(stage.max_ns >= 2_998 && stage.max_ns <= 3_002, "{stage:?}");
        s.record_stage_latency_ns(10_000);
        let (stage, _) = s.take_interval();
        assert_eq!(stage.count, 1);
        assert_eq!(s.stage_latency_whole_run().count, 4);
    }

    #[test]
    fn loop_ticks_record_intervals() {
        let s = Stats::default();
        for t in [100, 20_100, 40_100, 60_200] {
            s.loop_tick(t);
        }
        let w = s.loop_period_whole_run();
        assert_eq!(w.count, 3);
        // 3 significant digits: within 0.1 % (HDR reports the bucket's highest value).
        assert!((19_980..=20_020).contains(&w.p50_ns), "{w:?}");
        assert!((20_080..=20_120).contains(&w.max_ns), "{w:?}");
    }

    #[test]
    fn named_histograms_are_shared_by_name() {
        let s = Stats::default();
        s.histogram("ack_rtt").record(5_000);
        s.histogram("ack_rtt").record(7_000);
        s.histogram("wire").record(1);
        let all = s.named_whole_run();
        assert_eq!(all.len(), 2);
        assert_eq!((all[0].0.as_str(), all[0].1.count), ("ack_rtt", 2));
    }

    #[test]
    fn take_interval_with_shows_each_non_empty_histogram_before_the_reset() {
        let s = Stats::default();
        s.record_stage_latency_ns(1_000);
        s.histogram("idle");
        s.histogram("ack_rtt").record(5_000);
        s.histogram("ack_rtt").record(6_000);
        let mut seen = Vec::new();
        s.take_interval_with(&mut |kind, h| seen.push((format!("{kind:?}"), h.len())));
        assert_eq!(
            seen,
            [
                ("StageLatency".to_string(), 1),
                ("Named(\"ack_rtt\")".to_string(), 2)
            ]
        );
        let mut again = 0;
        s.take_interval_with(&mut |_, _| again += 1);
        assert_eq!(again, 0, "the intervals were reset");
    }

    #[test]
    fn an_empty_histogram_summarizes_to_zero() {
        assert_eq!(summarize(&new_histogram()), LatencySummary::default());
    }
}
