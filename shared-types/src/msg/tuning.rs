//! `config/update` and `config/status`: a parameter of `controller.toml` changed while the
//! pipeline runs. A viewer of the live process (or a tool) asks for `key = value`; the process
//! that owns the key's section checks the edited file with the same checks as loading it,
//! applies it between two steps, and answers on `config/status` (accepted from which frame, or
//! refused and why). The recorder records both, so a replay check applies the same change at
//! the same frame.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use super::channel::{Channel, ChannelQos};
use super::stats::ProcessName;
use super::text;
use super::trace::Trace;

/// Bytes of a key (`segment.threshold`).
pub const KEY_BYTES: usize = 48;
/// Bytes of a value, as a TOML literal (`180`, `2.5`, `"kalman"`).
pub const VALUE_BYTES: usize = 48;
/// Bytes of a refusal's reason.
pub const REASON_BYTES: usize = 160;

/// QoS of updates and statuses: rare, none lost in a queue, no history (an old update must
/// not be applied again by a process that restarts: it starts from its file).
pub const TUNING_QOS: ChannelQos = ChannelQos {
    history_size: 0,
    subscriber_max_buffer_size: 16,
    subscriber_max_borrowed_samples: 1,
    publisher_max_loaned_samples: 1,
    max_subscribers: 8,
    max_publishers: 8,
    enable_safe_overflow: true,
};

/// The update channel.
pub const UPDATE_CHANNEL: Channel = Channel {
    service: "momac/config/update",
    event: "momac/config/update/event",
    qos: TUNING_QOS,
};

/// The status channel.
pub const STATUS_CHANNEL: Channel = Channel {
    service: "momac/config/status",
    event: "momac/config/status/event",
    qos: TUNING_QOS,
};

/// "Set `key` to `value`."
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("momac::ConfigUpdate")]
pub struct ConfigUpdate {
    /// No frame and no stage.
    pub trace: Trace,
    /// When it was asked, monotonic ns.
    pub stamp_ns: u64,
    /// The sender's number for it, echoed in the status.
    pub request_id: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The dotted key of `controller.toml`, UTF-8, zero padded.
    pub key: [u8; KEY_BYTES],
    /// The value as a TOML literal, UTF-8, zero padded.
    pub value: [u8; VALUE_BYTES],
}

impl Default for ConfigUpdate {
    fn default() -> Self {
        Self {
            trace: Trace::default(),
            stamp_ns: 0,
            request_id: 0,
            reserved: 0,
            key: [0; KEY_BYTES],
            value: [0; VALUE_BYTES],
        }
    }
}

impl ConfigUpdate {
    /// `key = value` (a TOML literal); `None` when either does not fit.
    pub fn new(request_id: u32, key: &str, value_toml: &str, stamp_ns: u64) -> Option<Self> {
        (text::fits::<KEY_BYTES>(key) && text::fits::<VALUE_BYTES>(value_toml)).then(|| Self {
            stamp_ns,
            request_id,
            key: text::pack(key),
            value: text::pack(value_toml),
            ..Self::default()
        })
    }

    /// The key.
    pub fn key(&self) -> &str {
        text::unpack(&self.key)
    }

    /// The value, a TOML literal.
    pub fn value(&self) -> &str {
        text::unpack(&self.value)
    }
}

/// What the owning process did with an update.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("momac::ConfigStatus")]
pub struct ConfigStatus {
    /// No frame and no stage.
    pub trace: Trace,
    /// When it was decided, monotonic ns.
    pub stamp_ns: u64,
    /// The first frame processed with the new value (accepted; 0 for a process that is not
    /// per frame, or when refused).
    pub applied_from_frame_seq: u64,
    /// The update's `request_id`.
    pub request_id: u32,
    /// Non-zero: applied. Zero: refused, [`ConfigStatus::reason`] says why.
    pub accepted: u8,
    /// Reserved, zero.
    pub reserved: [u8; 3],
    /// Which process decided.
    pub owner: ProcessName,
    /// The key, as in the update.
    pub key: [u8; KEY_BYTES],
    /// The value, as in the update.
    pub value: [u8; VALUE_BYTES],
    /// Why it was refused, UTF-8, zero padded.
    pub reason: [u8; REASON_BYTES],
}

impl Default for ConfigStatus {
    fn default() -> Self {
        Self {
            trace: Trace::default(),
            stamp_ns: 0,
            applied_from_frame_seq: 0,
            request_id: 0,
            accepted: 0,
            reserved: [0; 3],
            owner: ProcessName::default(),
            key: [0; KEY_BYTES],
            value: [0; VALUE_BYTES],
            reason: [0; REASON_BYTES],
        }
    }
}

impl ConfigStatus {
    /// `update` applied by `owner` from frame `from_frame_seq` on.
    pub fn accepted(
        update: &ConfigUpdate,
        owner: &str,
        from_frame_seq: u64,
        stamp_ns: u64,
    ) -> Self {
        Self {
            stamp_ns,
            applied_from_frame_seq: from_frame_seq,
            request_id: update.request_id,
            accepted: 1,
            owner: ProcessName::new(owner),
            key: update.key,
            value: update.value,
            ..Self::default()
        }
    }

    /// `update` refused by `owner` because of `reason` (cut to [`REASON_BYTES`]).
    pub fn refused(update: &ConfigUpdate, owner: &str, reason: &str, stamp_ns: u64) -> Self {
        Self {
            stamp_ns,
            request_id: update.request_id,
            owner: ProcessName::new(owner),
            key: update.key,
            value: update.value,
            reason: text::pack(reason),
            ..Self::default()
        }
    }

    /// Whether it was applied.
    pub fn is_accepted(&self) -> bool {
        self.accepted != 0
    }

    /// The key.
    pub fn key(&self) -> &str {
        text::unpack(&self.key)
    }

    /// The value, a TOML literal.
    pub fn value(&self) -> &str {
        text::unpack(&self.value)
    }

    /// Why it was refused (`""` when accepted).
    pub fn reason(&self) -> &str {
        text::unpack(&self.reason)
    }
}
