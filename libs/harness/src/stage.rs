//! The pipeline stages' one publishing step: stamp the stage, publish, record its latency, tick
//! the loop. Written once here rather than in every stage binary.
//!
//! The stage is part of the message type ([`StageOutput`]): a [`StagePub`] of `BlobPair`
//! stamps `Stage::Segment` and nothing else, so a binary cannot forget the stamp or stamp the
//! wrong slot.

use std::fmt::Debug;

use anyhow::Result;
use momac_types::msg::{ActuatorCommand, BlobPair, Message, Stage, TargetEstimate};

use crate::ports::Pub;
use crate::stats::Stats;

/// A message one pipeline stage produces: the stage whose slot of the trace its publisher
/// stamps. Implemented for the three stage outputs; not meant to be implemented elsewhere.
pub trait StageOutput: Message {
    /// The stage that produces this message.
    const STAGE: Stage;
}

impl StageOutput for BlobPair {
    const STAGE: Stage = Stage::Segment;
}

impl StageOutput for TargetEstimate {
    const STAGE: Stage = Stage::Triangulate;
}

impl StageOutput for ActuatorCommand {
    const STAGE: Stage = Stage::Control;
}

/// A stage's output port: [`StagePub::publish`] stamps [`StageOutput::STAGE`], publishes,
/// records the stage latency and ticks the loop period, in that order.
pub struct StagePub<M: StageOutput + 'static> {
    publisher: Pub<M>,
    stats: Stats,
}

impl<M: StageOutput + 'static> Debug for StagePub<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "StagePub({}, {:?})", M::CHANNEL.service, M::STAGE)
    }
}

impl<M: StageOutput + 'static> StagePub<M> {
    pub(crate) fn new(publisher: Pub<M>, stats: Stats) -> Self {
        Self { publisher, stats }
    }

    /// The stage this port stamps.
    pub fn stage(&self) -> Stage {
        M::STAGE
    }

    /// Stamps `M::STAGE` into `msg`'s trace at `now_ns` (monotonic, the instant the stage's
    /// output is done), publishes a copy (as [`Pub::publish`]), then records the stage latency
    /// (from the nearest earlier stamp, usually the input's) and ticks the loop period at
    /// `now_ns`: one output is one turn of a stage's loop. A failed publish records nothing.
    /// Returns how many subscribers received it.
    pub fn publish(&self, msg: &mut M, now_ns: u64) -> Result<usize> {
        msg.trace_mut().stamp(M::STAGE, now_ns);
        let delivered = self.publisher.publish(msg)?;
        record(&self.stats, msg, now_ns);
        Ok(delivered)
    }
}

/// What a stage's output counts once it went out: its stage latency and one loop tick.
fn record<M: StageOutput>(stats: &Stats, msg: &M, now_ns: u64) {
    if let Some(ns) = msg.trace().stage_latency_ns(M::STAGE) {
        stats.record_stage_latency_ns(ns);
    }
    stats.loop_tick(now_ns);
}

#[cfg(test)]
mod tests {
    use momac_types::msg::Trace;

    use super::*;

    #[test]
    fn each_output_names_its_own_stage() {
        assert_eq!(BlobPair::STAGE, Stage::Segment);
        assert_eq!(TargetEstimate::STAGE, Stage::Triangulate);
        assert_eq!(ActuatorCommand::STAGE, Stage::Control);
    }

    #[test]
    fn an_output_records_its_stage_latency_and_one_loop_tick() {
        let stats = Stats::default();
        for (i, now) in [3_000_u64, 23_000].into_iter().enumerate() {
            let mut pair = BlobPair {
                trace: Trace::for_frame(i as u64 + 1, now - 1_000),
                ..BlobPair::default()
            };
            pair.trace.stamp(Stage::Segment, now);
            record(&stats, &pair, now);
        }
        let latency = stats.stage_latency_whole_run();
        assert_eq!((latency.count, latency.max_ns), (2, 1_000));
        // Two ticks, one period between them.
        let period = stats.loop_period_whole_run();
        assert_eq!(period.count, 1);
        assert!(period.max_ns.abs_diff(20_000) <= 20, "{period:?}");
    }

    #[test]
    fn an_output_without_an_earlier_stamp_only_ticks() {
        let stats = Stats::default();
        let mut command = ActuatorCommand::default();
        command.trace.stamp(Stage::Control, 5_000);
        record(&stats, &command, 5_000);
        assert_eq!(stats.stage_latency_whole_run().count, 0);
    }
}
