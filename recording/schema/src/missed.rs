//! Counting what the recorder missed, per topic, from the publishers' own sequence numbers.
//!
//! The recorder subscribes with overflow allowed: a publisher never waits for it, and a sample
//! the recorder did not read in time is overwritten. Every sample carries its publisher's
//! `publish_seq` and pid ([`Trace`]); a jump from 3 to 5 from one pid is one sample missed. A
//! pid seen for the first time (the recorder started after it, or it restarted) starts a new
//! count without a miss. Samples the recorder read but could not write (its own queue full)
//! count too.

use std::collections::{BTreeMap, HashMap};

use momac_types::msg::Trace;

use crate::json::{MissedChannelJson, MissedJson};

#[derive(Debug, Default)]
struct TopicCount {
    recorded: u64,
    missed: u64,
    filtered: u64,
    last_seq: HashMap<u32, u32>,
}

/// Per-topic counts of recorded and missed messages.
#[derive(Debug, Default)]
pub struct MissedCounter {
    topics: BTreeMap<&'static str, TopicCount>,
    stopped: Option<String>,
}

impl MissedCounter {
    /// An empty counter.
    pub fn new() -> Self {
        Self::default()
    }

    /// A sample of `topic` arrived with `trace`: counts it, and the gap before it.
    pub fn observe(&mut self, topic: &'static str, trace: &Trace) {
        let t = self.topics.entry(topic).or_default();
        t.recorded += 1;
        if trace.publish_seq == 0 {
            return; // not published through the harness: nothing to count gaps with
        }
        if let Some(last) = t.last_seq.insert(trace.publisher_pid, trace.publish_seq) {
            let gap = trace.publish_seq.wrapping_sub(last).wrapping_sub(1);
            // A sequence that went backwards is a new publisher that reused the pid (rare):
            // a new count, not 4 billion misses.
            if gap < u32::MAX / 2 {
                t.missed += u64::from(gap);
            }
        }
    }

    /// `n` samples of `topic` were read but not written (the writer's queue was full): one
    /// less recorded, `n` more missed.
    pub fn not_written(&mut self, topic: &'static str, n: u64) {
        let t = self.topics.entry(topic).or_default();
        t.recorded = t.recorded.saturating_sub(n);
        t.missed += n;
    }

    /// `n` samples of `topic` left out by choice (the recording's selection): one less
    /// recorded, `n` more filtered, none missed.
    pub fn filtered(&mut self, topic: &'static str, n: u64) {
        let t = self.topics.entry(topic).or_default();
        t.recorded = t.recorded.saturating_sub(n);
        t.filtered += n;
    }

    /// Messages of `topic` left out by choice.
    pub fn filtered_count(&self, topic: &str) -> u64 {
        self.topics.get(topic).map_or(0, |t| t.filtered)
    }

    /// Why no file is written now (`None`: writing); said in every report until cleared.
    pub fn set_stopped(&mut self, why: Option<String>) {
        self.stopped = why;
    }

    /// Messages missed on `topic`.
    pub fn missed(&self, topic: &str) -> u64 {
        self.topics.get(topic).map_or(0, |t| t.missed)
    }

    /// Messages missed on every topic.
    pub fn total_missed(&self) -> u64 {
        self.topics.values().map(|t| t.missed).sum()
    }

    /// Messages recorded on `topic`.
    pub fn recorded(&self, topic: &str) -> u64 {
        self.topics.get(topic).map_or(0, |t| t.recorded)
    }

    /// The `/recorder/missed` message.
    pub fn report(&self, stamp_ns: u64) -> MissedJson {
        MissedJson {
            stamp_ns,
            missed: self
                .topics
                .iter()
                .map(|(topic, t)| MissedChannelJson {
                    topic: (*topic).to_owned(),
                    recorded: t.recorded,
                    missed: t.missed,
                    filtered: t.filtered,
                })
                .collect(),
            stopped: self.stopped.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace(pid: u32, seq: u32) -> Trace {
        Trace {
            publish_seq: seq,
            publisher_pid: pid,
            ..Trace::default()
        }
    }

    #[test]
    fn gaps_per_publisher_are_misses_and_a_new_pid_is_not() {
        let mut c = MissedCounter::new();
        for seq in [10, 11, 13, 14, 18] {
            c.observe("/a", &trace(1, seq));
        }
        assert_eq!((c.recorded("/a"), c.missed("/a")), (5, 1 + 3));
        // A restarted publisher: new pid, counting from 1; interleaved with the old one.
        c.observe("/a", &trace(2, 1));
        c.observe("/a", &trace(1, 19));
        c.observe("/a", &trace(2, 2));
        assert_eq!(c.missed("/a"), 4);
        c.observe("/b", &trace(1, 5));
        c.observe("/b", &trace(1, 3)); // backwards: a new count
        c.not_written("/b", 1);
        assert_eq!((c.recorded("/b"), c.missed("/b")), (1, 1));
        c.observe("/c", &trace(1, 1));
        c.observe("/c", &trace(1, 2));
        c.filtered("/c", 1);
        assert_eq!(
            (c.recorded("/c"), c.missed("/c"), c.filtered_count("/c")),
            (1, 0, 1),
            "left out by choice is not missed"
        );
        assert_eq!(c.total_missed(), 5);
        c.set_stopped(Some("disk full".into()));
        let r = c.report(7);
        assert_eq!(r.stopped.as_deref(), Some("disk full"));
        assert_eq!(r.missed.len(), 3);
        assert_eq!(r.missed[0].topic, "/a");
    }
}
