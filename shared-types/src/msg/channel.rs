//! Service names and QoS of every channel, in one place.
//!
//! iceoryx2 preallocates, per publisher, `subscribers × (buffer + borrowed) + history + loans`
//! samples. The numbers below are chosen so that `/dev/shm` holds a few megabytes per run (the
//! stereo frames dominate: see `docs/ARCHITECTURE.md` for the arithmetic).

/// The iceoryx2 QoS of one publish-subscribe channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelQos {
    /// Samples a late-joining subscriber receives on connect.
    pub history_size: usize,
    /// Samples each subscriber's queue holds before overflow.
    pub subscriber_max_buffer_size: usize,
    /// Samples a subscriber may hold at once.
    pub subscriber_max_borrowed_samples: usize,
    /// Samples a publisher may have loaned at once.
    pub publisher_max_loaned_samples: usize,
    /// Subscribers the service admits.
    pub max_subscribers: usize,
    /// Publishers the service admits.
    pub max_publishers: usize,
    /// Overflow replaces the oldest sample instead of blocking the publisher: a slow reader
    /// (the recorder) never back-pressures the pipeline; it counts what it missed instead.
    pub enable_safe_overflow: bool,
}

/// A publish-subscribe channel: its iceoryx2 service name and QoS.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Channel {
    /// The iceoryx2 service name.
    pub service: &'static str,
    /// The service name of the event that wakes subscribers when a sample is published.
    pub event: &'static str,
    /// QoS of the service.
    pub qos: ChannelQos,
}

/// QoS for small, frequent state messages (blobs, estimates, commands, telemetry, world truth):
/// a short queue, the latest value on connect.
pub const STATE_QOS: ChannelQos = ChannelQos {
    history_size: 1,
    subscriber_max_buffer_size: 8,
    subscriber_max_borrowed_samples: 2,
    publisher_max_loaned_samples: 2,
    max_subscribers: 8,
    max_publishers: 2,
    enable_safe_overflow: true,
};

/// QoS for stereo frames (≈ 600 KiB each at 2×640×480): no history (a late subscriber wants the
/// next frame, not an old one), a queue of two, four subscribers (segment, recorder, live, one
/// spare for tools): `4 × (2 + 1) + 0 + 1 = 13` samples ≈ 7.6 MiB of `/dev/shm`.
pub const FRAME_QOS: ChannelQos = ChannelQos {
    history_size: 0,
    subscriber_max_buffer_size: 2,
    subscriber_max_borrowed_samples: 1,
    publisher_max_loaned_samples: 1,
    max_subscribers: 4,
    max_publishers: 1,
    enable_safe_overflow: true,
};

/// QoS for per-process stats and heartbeats: every process publishes, launch and the recorder
/// read.
pub const PROCESS_QOS: ChannelQos = ChannelQos {
    history_size: 0,
    subscriber_max_buffer_size: 16,
    subscriber_max_borrowed_samples: 2,
    publisher_max_loaned_samples: 1,
    max_subscribers: 4,
    max_publishers: 16,
    enable_safe_overflow: true,
};

impl ChannelQos {
    /// Samples iceoryx2 preallocates for one publisher of this QoS.
    pub const fn preallocated_samples(&self) -> usize {
        self.max_subscribers
            * (self.subscriber_max_buffer_size + self.subscriber_max_borrowed_samples)
            + self.history_size
            + self.publisher_max_loaned_samples
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::ALL_CHANNELS;

    #[test]
    fn service_and_event_names_are_unique() {
        let mut names: Vec<&str> = ALL_CHANNELS
            .iter()
            .flat_map(|c| [c.service, c.event])
            .collect();
        names.sort();
        let before = names.len();
        names.dedup();
        assert_eq!(before, names.len());
    }

    #[test]
    fn frame_channel_stays_small() {
        let bytes = FRAME_QOS.preallocated_samples() * 2 * 640 * 480;
        assert!(bytes < 8 << 20, "{bytes} bytes of /dev/shm for frames");
    }
}
