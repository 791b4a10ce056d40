//! What the recorder subscribes to — the stereo frames and every state channel, each with the
//! channel's own QoS (safe overflow: a publisher never waits for a tap) — and which
//! subscription a wake-up is for. The live view subscribes to the same set through the same
//! code, so it shows exactly what a recording holds.

use anyhow::Result;
use momac_harness::{EventLoop, FrameSample, FrameSub, Process, Sub, Token, monotonic_ns};
use momac_recording_schema::tap::Recordable;
use momac_types::msg::{
    ActuatorCommand, BlobPair, ConfigStatus, ConfigUpdate, Heartbeat, Message, OperatorRequest,
    ProcessStats, RobotTelemetry, TargetEstimate, WorldTruth,
};

/// Where a tap's samples go: the recorder's writer, the live view's server.
pub trait TapSink {
    /// A stereo frame read at monotonic `now_ns`.
    ///
    /// # Errors
    ///
    /// The sink's own (a recorder's disk).
    fn frame(&mut self, sample: &FrameSample, now_ns: u64) -> Result<()>;

    /// A state message read at monotonic `now_ns`.
    fn message<M: Recordable + Message + 'static>(&mut self, m: &M, now_ns: u64);

    /// Every message waiting on one channel was handed over.
    ///
    /// # Errors
    ///
    /// The sink's own.
    fn batch_done(&mut self) -> Result<()>;
}

/// Every subscription of a tap.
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

/// Subscriptions in [`Channels`].
const COUNT: usize = 11;

/// The event loop's token of each subscription, in [`Channels`] order.
#[derive(Debug, Clone)]
pub struct Watched([Token; COUNT]);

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

    /// Hands what waits on the channel of `token` to `sink`; `false` if it is none of them.
    ///
    /// # Errors
    ///
    /// The sink's.
    pub fn deliver_woken<S: TapSink>(
        &self,
        watched: &Watched,
        token: Token,
        sink: &mut S,
    ) -> Result<bool> {
        match watched.0.iter().position(|t| *t == token) {
            Some(k) => self.deliver(k, sink).map(|()| true),
            None => Ok(false),
        }
    }

    /// Hands what waits on every channel to `sink` (what arrived while stopping: the other
    /// processes' final stats).
    ///
    /// # Errors
    ///
    /// The sink's.
    pub fn deliver_all<S: TapSink>(&self, sink: &mut S) -> Result<()> {
        (0..COUNT).try_for_each(|k| self.deliver(k, sink))
    }

    /// Samples the subscriptions lost to overflow, all channels together.
    pub fn dropped(&self) -> u64 {
        self.frames.dropped()
            + self.blobs.dropped()
            + self.estimates.dropped()
            + self.commands.dropped()
            + self.telemetry.dropped()
            + self.world.dropped()
            + self.stats.dropped()
            + self.heartbeats.dropped()
            + self.operator.dropped()
            + self.config_updates.dropped()
            + self.config_statuses.dropped()
    }

    fn deliver<S: TapSink>(&self, k: usize, sink: &mut S) -> Result<()> {
        match k {
            0 => {
                while let Some(sample) = self.frames.next() {
                    sink.frame(&sample, monotonic_ns())?;
                }
                Ok(())
            }
            1 => drain(&self.blobs, sink),
            2 => drain(&self.estimates, sink),
            3 => drain(&self.commands, sink),
            4 => drain(&self.telemetry, sink),
            5 => drain(&self.world, sink),
            6 => drain(&self.stats, sink),
            7 => drain(&self.heartbeats, sink),
            8 => drain(&self.operator, sink),
            9 => drain(&self.config_updates, sink),
            _ => drain(&self.config_statuses, sink),
        }
    }
}

fn drain<M: Recordable + Message + 'static, S: TapSink>(sub: &Sub<M>, sink: &mut S) -> Result<()> {
    sub.drain(|m| sink.message(m, monotonic_ns()));
    sink.batch_done()
}
