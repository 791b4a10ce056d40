//! What the recorder subscribes to: the stereo frames and every state channel, each with the
//! channel's own QoS (safe overflow: a publisher never waits for the recorder), and which
//! subscription a wake-up is for.

use anyhow::Result;
use momac_harness::{EventLoop, FrameSub, Process, Sub, Token, monotonic_ns};
use momac_recording_schema::tap::Recordable;
use momac_types::msg::{
    ActuatorCommand, BlobPair, ConfigStatus, ConfigUpdate, Heartbeat, Message, OperatorRequest,
    ProcessStats, RobotTelemetry, TargetEstimate, WorldTruth,
};

use crate::recorder::Recorder;

/// Every subscription of the recorder.
pub struct Channels {
    frames: FrameSub,
    blobs: Sub<BlobPair>,
    estimates: Sub<TargetEstimate>,
    commands: Sub<ActuatorCommand>,
    telemetry: Sub<RobotTelemetry>,
    world: Sub<WorldTruth>,
    stats: Sub<ProcessStats>,
    heartbeats: Sub<Heartbeat>,
    operator: Sub<OperatorRequest>,
    config_updates: Sub<ConfigUpdate>,
    config_statuses: Sub<ConfigStatus>,
}

/// The event loop's token of each subscription, in [`Channels`] order.
#[derive(Debug, Clone)]
pub struct Watched([Token; 11]);

impl Channels {
    /// Subscribes to every channel.
    ///
    /// # Errors
    ///
    /// A subscription that cannot be created.
    pub fn open(process: &Process) -> Result<Self> {
        Ok(Self {
            frames: process.frame_subscriber()?,
            blobs: process.subscriber()?,
            estimates: process.subscriber()?,
            commands: process.subscriber()?,
            telemetry: process.subscriber()?,
            world: process.subscriber()?,
            stats: process.subscriber()?,
            heartbeats: process.subscriber()?,
            operator: process.subscriber()?,
            config_updates: process.subscriber()?,
            config_statuses: process.subscriber()?,
        })
    }

    /// Wakes `lp` on every channel.
    pub fn watch<'a>(&'a self, lp: &mut EventLoop<'a>) -> Watched {
        Watched([
            lp.watch(&self.frames, None),
            lp.watch(&self.blobs, None),
            lp.watch(&self.estimates, None),
            lp.watch(&self.commands, None),
            lp.watch(&self.telemetry, None),
            lp.watch(&self.world, None),
            lp.watch(&self.stats, None),
            lp.watch(&self.heartbeats, None),
            lp.watch(&self.operator, None),
            lp.watch(&self.config_updates, None),
            lp.watch(&self.config_statuses, None),
        ])
    }

    /// Records what waits on the channel of `token`; `false` if it is none of them.
    ///
    /// # Errors
    ///
    /// As [`Recorder::write`].
    pub fn record_woken(
        &self,
        watched: &Watched,
        token: Token,
        rec: &mut Recorder,
    ) -> Result<bool> {
        match watched.0.iter().position(|t| *t == token) {
            Some(k) => self.record(k, rec).map(|()| true),
            None => Ok(false),
        }
    }

    /// Records what waits on every channel (what arrived while stopping: the other processes'
    /// final stats).
    ///
    /// # Errors
    ///
    /// As [`Recorder::write`].
    pub fn record_all(&self, rec: &mut Recorder) -> Result<()> {
        (0..11).try_for_each(|k| self.record(k, rec))
    }

    fn record(&self, k: usize, rec: &mut Recorder) -> Result<()> {
        match k {
            0 => {
                while let Some(sample) = self.frames.next() {
                    let now = monotonic_ns();
                    rec.frame(sample.header(), sample.left(), sample.right(), now)?;
                }
                Ok(())
            }
            1 => drain(&self.blobs, rec),
            2 => drain(&self.estimates, rec),
            3 => drain(&self.commands, rec),
            4 => drain(&self.telemetry, rec),
            5 => drain(&self.world, rec),
            6 => drain(&self.stats, rec),
            7 => drain(&self.heartbeats, rec),
            8 => drain(&self.operator, rec),
            9 => drain(&self.config_updates, rec),
            _ => drain(&self.config_statuses, rec),
        }
    }
}

fn drain<M: Recordable + Message + 'static>(sub: &Sub<M>, rec: &mut Recorder) -> Result<()> {
    sub.drain(|m| rec.message(m, monotonic_ns()));
    rec.write_batch()
}
