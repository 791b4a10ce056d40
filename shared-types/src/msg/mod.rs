//! The messages processes exchange through iceoryx2 shared memory: one module per channel, the
//! type beside its service name and QoS.
//!
//! Every type here is `#[repr(C)]` plain data (no pointers, no `String`/`Vec`), derives
//! `ZeroCopySend` with a stable `type_name` (the cross-process identity iceoryx2 checks), and
//! stores enumerations and booleans as integer codes with typed accessors: a peer process can
//! write any byte pattern into shared memory, and an invalid `enum` or `bool` would be undefined
//! behaviour where an unknown integer code is merely "unknown".
//!
//! Every message carries a [`Trace`]: the frame sequence it derives from and the monotonic
//! timestamp at which each stage produced it.

pub mod blob;
pub mod channel;
pub mod command;
pub mod estimate;
pub mod frame;
pub mod operator;
pub mod recorder;
pub mod stats;
pub mod telemetry;
pub mod text;
pub mod trace;
pub mod tuning;
pub mod world;

pub use blob::{BlobPair, CameraBlob};
pub use channel::{Channel, ChannelQos};
pub use command::{ActuatorCommand, JointLaw, Phase};
pub use estimate::{Predictor, TargetEstimate, Triangulation};
pub use frame::{Encoding, FrameSource, StereoFrameHeader};
pub use operator::{OperatorAction, OperatorRequest, RequestSource};
pub use recorder::{RecorderProgress, SnapshotRequest, SnapshotTrigger};
pub use stats::{
    Heartbeat, LatencySummary, OutcomeReason, ProcessName, ProcessStats, REASON_DETAIL_BYTES,
    RunOutcome, RunReason,
};
pub use telemetry::{NodeTelemetry, RobotTelemetry};
pub use trace::{E2E_PER_COMMAND, E2E_PER_FRAME, END_TO_END, EndToEnd, FirstOfFrame, Stage, Trace};
pub use tuning::{ConfigStatus, ConfigUpdate};
pub use world::{MAX_DISTRACTORS, WorldTruth};

/// Every channel of the pipeline, in data-flow order (for the recorder and for docs).
pub const ALL_CHANNELS: [Channel; 11] = [
    frame::CHANNEL,
    blob::CHANNEL,
    estimate::CHANNEL,
    command::CHANNEL,
    telemetry::CHANNEL,
    world::CHANNEL,
    stats::STATS_CHANNEL,
    stats::HEARTBEAT_CHANNEL,
    operator::CHANNEL,
    tuning::UPDATE_CHANNEL,
    tuning::STATUS_CHANNEL,
];

/// A message of one channel: what the process harness needs to publish and subscribe to it
/// generically, and what the recorder needs to log it.
pub trait Message:
    Copy + std::fmt::Debug + iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend
{
    /// The channel this message travels on (for frames: the user header of the frame channel).
    const CHANNEL: Channel;
    /// The trace header every message carries.
    fn trace(&self) -> &Trace;
    /// The trace header, to stamp (the harness sets the publish sequence at publish time).
    fn trace_mut(&mut self) -> &mut Trace;
}

macro_rules! impl_message {
    ($($ty:ty => $channel:expr),+ $(,)?) => {
        $(impl Message for $ty {
            const CHANNEL: Channel = $channel;
            fn trace(&self) -> &Trace {
                &self.trace
            }
            fn trace_mut(&mut self) -> &mut Trace {
                &mut self.trace
            }
        })+
    };
}

impl_message! {
    StereoFrameHeader => frame::CHANNEL,
    BlobPair => blob::CHANNEL,
    TargetEstimate => estimate::CHANNEL,
    ActuatorCommand => command::CHANNEL,
    RobotTelemetry => telemetry::CHANNEL,
    WorldTruth => world::CHANNEL,
    ProcessStats => stats::STATS_CHANNEL,
    Heartbeat => stats::HEARTBEAT_CHANNEL,
    OperatorRequest => operator::CHANNEL,
    ConfigUpdate => tuning::UPDATE_CHANNEL,
    ConfigStatus => tuning::STATUS_CHANNEL,
    SnapshotRequest => recorder::SNAPSHOT_CHANNEL,
    RecorderProgress => recorder::PROGRESS_CHANNEL,
}

/// Reads a `u8` code back into an enum; unknown codes give `None`.
macro_rules! code_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $variant:ident = $code:literal),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
        #[serde(rename_all = "snake_case")]
        #[repr(u8)]
        pub enum $name {
            $($(#[$vm])* $variant = $code),+
        }
        impl $name {
            /// Every variant, in code order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];
            /// The wire/shared-memory code of this variant.
            pub const fn code(self) -> u8 {
                self as u8
            }
            /// The variant of a code; `None` for a code this build does not know.
            pub const fn from_code(code: u8) -> Option<Self> {
                match code {
                    $($code => Some($name::$variant),)+
                    _ => None,
                }
            }
        }
    };
}
pub(crate) use code_enum;

#[cfg(test)]
mod tests {
    use super::*;

    fn channel_of<M: Message>() -> Channel {
        M::CHANNEL
    }

    #[test]
    fn every_channel_has_exactly_one_message_type() {
        let mut by_type = [
            channel_of::<StereoFrameHeader>(),
            channel_of::<BlobPair>(),
            channel_of::<TargetEstimate>(),
            channel_of::<ActuatorCommand>(),
            channel_of::<RobotTelemetry>(),
            channel_of::<WorldTruth>(),
            channel_of::<ProcessStats>(),
            channel_of::<Heartbeat>(),
            channel_of::<OperatorRequest>(),
            channel_of::<ConfigUpdate>(),
            channel_of::<ConfigStatus>(),
        ]
        .map(|c| c.service);
        let mut all = ALL_CHANNELS.map(|c| c.service);
        by_type.sort();
        all.sort();
        assert_eq!(by_type, all);
    }

    #[test]
    fn messages_stay_small() {
        // The shared-memory budget of docs/ARCHITECTURE.md counts ≤ 256 B a state sample, and
        // 384 B for the world truth (sim's whole scene: the target and up to 4 distractors),
        // 272 B for a blob pair (the tracking windows), 384 B for a config status (its key, value and a refusal's reason as text; rare).
        for (name, size, budget) in [
            ("BlobPair", std::mem::size_of::<BlobPair>(), 272),
            ("TargetEstimate", std::mem::size_of::<TargetEstimate>(), 256),
            (
                "ActuatorCommand",
                std::mem::size_of::<ActuatorCommand>(),
                256,
            ),
            ("RobotTelemetry", std::mem::size_of::<RobotTelemetry>(), 256),
            ("WorldTruth", std::mem::size_of::<WorldTruth>(), 384),
            ("ProcessStats", std::mem::size_of::<ProcessStats>(), 256),
            ("Heartbeat", std::mem::size_of::<Heartbeat>(), 256),
            (
                "OperatorRequest",
                std::mem::size_of::<OperatorRequest>(),
                256,
            ),
            ("ConfigUpdate", std::mem::size_of::<ConfigUpdate>(), 256),
            ("ConfigStatus", std::mem::size_of::<ConfigStatus>(), 384),
            (
                "SnapshotRequest",
                std::mem::size_of::<SnapshotRequest>(),
                256,
            ),
            (
                "RecorderProgress",
                std::mem::size_of::<RecorderProgress>(),
                256,
            ),
        ] {
            assert!(size <= budget, "{name} is {size} B, budget {budget} B");
        }
    }
}
