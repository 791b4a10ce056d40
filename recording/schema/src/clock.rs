//! Monotonic → epoch time, converted once per recorder run.
//!
//! Every stamp in the pipeline is `CLOCK_MONOTONIC` (it never jumps, so latencies are
//! honest); MCAP and Foxglove want ns since the Unix epoch. The recorder reads both clocks
//! once at start and shifts every stamp by that one offset, so intervals in the file are
//! exactly the monotonic intervals (an NTP step during the run moves nothing).

use std::time::{SystemTime, UNIX_EPOCH};

/// The offset from monotonic to epoch time, fixed for a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpochClock {
    offset_ns: i128,
}

impl EpochClock {
    /// Reads the wall clock now, against `monotonic_now_ns` read at (nearly) the same instant.
    pub fn read(monotonic_now_ns: u64) -> Self {
        let epoch_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i128);
        Self::from_pair(monotonic_now_ns, epoch_ns)
    }

    /// The clock for which monotonic `monotonic_ns` is epoch `epoch_ns`.
    pub fn from_pair(monotonic_ns: u64, epoch_ns: i128) -> Self {
        Self {
            offset_ns: epoch_ns - i128::from(monotonic_ns),
        }
    }

    /// Epoch ns of monotonic `monotonic_ns` (clamped to `0..=u64::MAX`; 0 stays 0: "not
    /// stamped" must not become the recorder's start time).
    pub fn epoch_ns(&self, monotonic_ns: u64) -> u64 {
        if monotonic_ns == 0 {
            return 0;
        }
        (i128::from(monotonic_ns) + self.offset_ns).clamp(0, i128::from(u64::MAX)) as u64
    }

    /// Monotonic ns of epoch `epoch_ns` (the inverse, for readers of a recording).
    pub fn monotonic_ns(&self, epoch_ns: u64) -> u64 {
        (i128::from(epoch_ns) - self.offset_ns).clamp(0, i128::from(u64::MAX)) as u64
    }

    /// The offset, ns (epoch − monotonic), as the run metadata records it.
    pub fn offset_ns(&self) -> i128 {
        self.offset_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_offset_keeps_intervals_exact() {
        let c = EpochClock::from_pair(1_000, 1_700_000_000_000_000_000);
        assert_eq!(c.epoch_ns(1_000), 1_700_000_000_000_000_000);
        assert_eq!(c.epoch_ns(1_234) - c.epoch_ns(1_000), 234);
        assert_eq!(c.monotonic_ns(c.epoch_ns(98_765)), 98_765);
        assert_eq!(c.epoch_ns(0), 0);
        let now = EpochClock::read(5);
        assert!(now.epoch_ns(5) > 1_600_000_000_000_000_000);
    }
}
