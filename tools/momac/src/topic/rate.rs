//! A channel's rate and the jitter of its period over a rolling window of message instants:
//! what `momac topic hz` prints and `momac topic list` summarises. Pure, no shared memory.

use std::collections::VecDeque;

/// The instants of the last `window` messages of one channel, monotonic ns.
#[derive(Debug, Clone)]
pub(crate) struct Periods {
    window: usize,
    instants_ns: VecDeque<u64>,
    total: u64,
}

/// Rate and period over a window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RateSummary {
    /// Messages per second over the window: periods ÷ their span.
    pub rate_hz: f64,
    /// Mean period, ms.
    pub mean_ms: f64,
    /// Shortest period, ms.
    pub min_ms: f64,
    /// Longest period, ms.
    pub max_ms: f64,
    /// Standard deviation of the period (its jitter), ms.
    pub std_dev_ms: f64,
    /// Periods in the window.
    pub periods: usize,
}

impl Periods {
    /// Keeps the last `window` instants (at least 2: one period).
    pub(crate) fn new(window: usize) -> Self {
        let window = window.max(2);
        Self {
            window,
            instants_ns: VecDeque::with_capacity(window),
            total: 0,
        }
    }

    /// One message at `t_ns`. An instant before the previous one (a publisher restarted
    /// with another clock origin cannot happen on one machine's monotonic clock, but a
    /// stamp of 0 can) starts the window afresh rather than giving a negative period.
    pub(crate) fn push(&mut self, t_ns: u64) {
        self.total += 1;
        if self.instants_ns.back().is_some_and(|&last| t_ns < last) {
            self.instants_ns.clear();
        }
        if self.instants_ns.len() == self.window {
            self.instants_ns.pop_front();
        }
        self.instants_ns.push_back(t_ns);
    }

    /// Messages pushed since the start.
    pub(crate) fn total(&self) -> u64 {
        self.total
    }

    /// The window's rate and period; `None` below two messages (no period yet).
    pub(crate) fn summary(&self) -> Option<RateSummary> {
        let n = self.instants_ns.len().checked_sub(1).filter(|&n| n > 0)?;
        let periods_ms: Vec<f64> = self
            .instants_ns
            .iter()
            .zip(self.instants_ns.iter().skip(1))
            .map(|(a, b)| (b - a) as f64 / 1e6)
            .collect();
        let span_ms: f64 = periods_ms.iter().sum();
        let mean_ms = span_ms / n as f64;
        let variance = periods_ms
            .iter()
            .map(|p| (p - mean_ms).powi(2))
            .sum::<f64>()
            / n as f64;
        let (min_ms, max_ms) = periods_ms
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), &p| {
                (lo.min(p), hi.max(p))
            });
        Some(RateSummary {
            // All messages in one instant: no rate to speak of (0, not infinite).
            rate_hz: if span_ms > 0.0 {
                n as f64 * 1e3 / span_ms
            } else {
                0.0
            },
            mean_ms,
            min_ms,
            max_ms,
            std_dev_ms: variance.sqrt(),
            periods: n,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_steady_channel_has_its_rate_and_no_jitter() {
        let mut p = Periods::new(100);
        for k in 0..31 {
            p.push(1_000_000_000 + k * 33_333_333);
        }
        let s = p.summary().unwrap();
        assert!((s.rate_hz - 30.0).abs() < 1e-3, "{s:?}");
        assert!((s.mean_ms - 33.333_333).abs() < 1e-6);
        assert!(s.std_dev_ms < 1e-9);
        assert_eq!(s.periods, 30);
        assert_eq!(p.total(), 31);
    }

    #[test]
    fn jitter_is_the_period_s_standard_deviation() {
        let mut p = Periods::new(10);
        // Periods 10, 30, 10, 30 ms: mean 20, deviation 10.
        for t_ms in [0u64, 10, 40, 50, 80] {
            p.push(t_ms * 1_000_000);
        }
        let s = p.summary().unwrap();
        assert!((s.mean_ms - 20.0).abs() < 1e-9);
        assert!((s.std_dev_ms - 10.0).abs() < 1e-9);
        assert!((s.min_ms - 10.0).abs() < 1e-9 && (s.max_ms - 30.0).abs() < 1e-9);
        assert!((s.rate_hz - 50.0).abs() < 1e-9);
    }

    #[test]
    fn the_window_forgets_old_periods() {
        let mut p = Periods::new(3);
        for t_ms in [0u64, 100, 200, 210, 220] {
            p.push(t_ms * 1_000_000);
        }
        let s = p.summary().unwrap();
        assert_eq!(s.periods, 2);
        assert!((s.rate_hz - 100.0).abs() < 1e-9, "{s:?}");
        assert_eq!(p.total(), 5);
    }

    #[test]
    fn fewer_than_two_messages_have_no_rate_and_a_step_back_restarts() {
        let mut p = Periods::new(10);
        assert_eq!(p.summary(), None);
        p.push(5);
        assert_eq!(p.summary(), None);
        p.push(3);
        assert_eq!(p.summary(), None, "a stamp before the last starts afresh");
        p.push(3);
        assert_eq!(p.summary().unwrap().rate_hz, 0.0);
    }

    proptest! {
        #[test]
        fn figures_are_finite_and_ordered(gaps in prop::collection::vec(0u64..1_000_000_000, 1..200)) {
            let mut p = Periods::new(64);
            let mut t = 0u64;
            p.push(t);
            for g in gaps {
                t += g;
                p.push(t);
            }
            let s = p.summary().unwrap();
            for v in [s.rate_hz, s.mean_ms, s.min_ms, s.max_ms, s.std_dev_ms] {
                prop_assert!(v.is_finite() && v >= 0.0);
            }
            prop_assert!(s.min_ms <= s.mean_ms + 1e-9 && s.mean_ms <= s.max_ms + 1e-9);
        }
    }
}
