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
pub mod stats;
pub mod telemetry;
pub mod trace;
pub mod world;

pub use blob::{BlobPair, CameraBlob};
pub use channel::{Channel, ChannelQos};
pub use command::{ActuatorCommand, JointLaw, Phase};
pub use estimate::{Predictor, TargetEstimate, Triangulation};
pub use frame::{Encoding, FrameSource, StereoFrameHeader};
pub use stats::{Heartbeat, LatencySummary, ProcessName, ProcessStats};
pub use telemetry::{NodeTelemetry, RobotTelemetry};
pub use trace::{Stage, Trace};
pub use world::WorldTruth;

/// Every channel of the pipeline, in data-flow order (for the recorder and for docs).
pub const ALL_CHANNELS: [Channel; 8] = [
    frame::CHANNEL,
    blob::CHANNEL,
    estimate::CHANNEL,
    command::CHANNEL,
    telemetry::CHANNEL,
    world::CHANNEL,
    stats::STATS_CHANNEL,
    stats::HEARTBEAT_CHANNEL,
];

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
