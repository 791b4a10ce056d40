//! `operator/request`: a person's stop and resume, from the live view's services or from a
//! terminal (`momac stop` / `momac resume`). `bridge` obeys: on Stop it sends the robot Stop at
//! once and ignores control's commands until a Resume; it reports the hold in
//! [`super::RobotTelemetry::operator_hold`].

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use super::channel::{Channel, ChannelQos};
use super::code_enum;
use super::trace::Trace;

/// QoS of the operator's requests: rare, never to be lost in a queue, and the latest one on
/// connect (a bridge that restarts while the robot is held sees the Stop again, as long as its
/// sender lives).
pub const OPERATOR_QOS: ChannelQos = ChannelQos {
    history_size: 1,
    subscriber_max_buffer_size: 8,
    subscriber_max_borrowed_samples: 1,
    publisher_max_loaned_samples: 1,
    max_subscribers: 4,
    max_publishers: 4,
    enable_safe_overflow: true,
};

/// The operator's channel.
pub const CHANNEL: Channel = Channel {
    service: "momac/operator/request",
    event: "momac/operator/request/event",
    qos: OPERATOR_QOS,
};

code_enum! {
    /// What the operator asks.
    OperatorAction {
        /// Stop the robot now and ignore control until resumed.
        Stop = 1,
        /// Let control drive the robot again.
        Resume = 2,
    }
}

code_enum! {
    /// Where the request came from.
    RequestSource {
        /// `momac stop` / `momac resume` on a terminal.
        Terminal = 1,
        /// A viewer of the live process (`/momac/stop`, `/momac/resume`).
        Live = 2,
    }
}

/// One request of the operator.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("momac::OperatorRequest")]
pub struct OperatorRequest {
    /// No frame and no stage; carried so every channel has the same header.
    pub trace: Trace,
    /// When it was asked, monotonic ns.
    pub stamp_ns: u64,
    /// The sender's own number for it (echoed in logs).
    pub request_id: u32,
    /// [`OperatorAction`] code.
    pub action: u8,
    /// [`RequestSource`] code.
    pub source: u8,
    /// Reserved, zero.
    pub reserved: [u8; 2],
}

impl OperatorRequest {
    /// A request of `action` from `source`, asked at monotonic `stamp_ns`.
    pub fn new(
        action: OperatorAction,
        source: RequestSource,
        request_id: u32,
        stamp_ns: u64,
    ) -> Self {
        Self {
            stamp_ns,
            request_id,
            action: action.code(),
            source: source.code(),
            ..Self::default()
        }
    }

    /// The action; `None` for a code this build does not know (ignored, and logged).
    pub fn action(&self) -> Option<OperatorAction> {
        OperatorAction::from_code(self.action)
    }

    /// The source; `None` for a code this build does not know.
    pub fn source(&self) -> Option<RequestSource> {
        RequestSource::from_code(self.source)
    }
}
