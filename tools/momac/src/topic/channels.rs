//! The channels `momac topic` knows how to read: every channel of `momac_types::msg`, named
//! by its iceoryx2 service (`momac/control/command`), its short form (`control/command`) or
//! its recording topic (`/control/command`, `/camera/left/image`), and a subscription to one
//! of them behind one object-safe trait, so list, echo and hz read any of them alike.

use anyhow::{Result, anyhow};
use momac_harness::{EventLoop, FrameSub, Process, Sub, Token};
use momac_recording_schema::json::{StereoFrameJson, to_bytes};
use momac_recording_schema::tap::Recordable;
use momac_recording_schema::topics;
use momac_types::msg::{
    self, ActuatorCommand, BlobPair, Channel, ConfigStatus, ConfigUpdate, Heartbeat, Message,
    OperatorRequest, ProcessStats, RecorderProgress, RobotTelemetry, SnapshotRequest,
    StereoFrameHeader, TargetEstimate, Trace, WorldTruth,
};

/// One message as `momac topic` shows it.
pub(crate) trait Shown {
    /// Its trace (publisher, publish sequence).
    fn trace(&self) -> &Trace;
    /// When its publisher made it, monotonic ns; 0 when it carries no such instant.
    fn stamp_ns(&self) -> u64;
    /// Its JSON, byte for byte the recording's mirror; `None` for a channel the recorder does
    /// not record (it has no mirror).
    fn json(&self) -> Option<Vec<u8>>;
    /// Its fields as Rust prints them (for a channel without a JSON mirror).
    fn debug(&self) -> String;
}

macro_rules! recorded {
    ($($ty:ty),+ $(,)?) => {
        $(impl Shown for $ty {
            fn trace(&self) -> &Trace {
                &self.trace
            }
            fn stamp_ns(&self) -> u64 {
                Recordable::stamp_ns(self)
            }
            fn json(&self) -> Option<Vec<u8>> {
                Some(Recordable::json(self))
            }
            fn debug(&self) -> String {
                format!("{self:#?}")
            }
        })+
    };
}

recorded!(
    BlobPair,
    TargetEstimate,
    ActuatorCommand,
    RobotTelemetry,
    WorldTruth,
    ProcessStats,
    Heartbeat,
    OperatorRequest,
    ConfigUpdate,
    ConfigStatus,
);

macro_rules! unrecorded {
    ($($ty:ty),+ $(,)?) => {
        $(impl Shown for $ty {
            fn trace(&self) -> &Trace {
                &self.trace
            }
            fn stamp_ns(&self) -> u64 {
                self.stamp_ns
            }
            fn json(&self) -> Option<Vec<u8>> {
                None
            }
            fn debug(&self) -> String {
                format!("{self:#?}")
            }
        })+
    };
}

unrecorded!(SnapshotRequest, RecorderProgress);

impl Shown for StereoFrameHeader {
    fn trace(&self) -> &Trace {
        &self.trace
    }
    fn stamp_ns(&self) -> u64 {
        self.capture_ns()
    }
    fn json(&self) -> Option<Vec<u8>> {
        Some(to_bytes(&StereoFrameJson::from(self)))
    }
    fn debug(&self) -> String {
        format!("{self:#?}")
    }
}

/// A subscription to one known channel.
pub(crate) trait Probe {
    /// The channel.
    fn channel(&self) -> &'static Known;
    /// Wakes `lp` when a message arrives.
    fn watch<'a>(&'a self, lp: &mut EventLoop<'a>) -> Token;
    /// Hands every waiting message to `f`, oldest first.
    fn drain(&self, f: &mut dyn FnMut(&dyn Shown));
    /// Publishers on the channel now.
    fn publishers(&self) -> usize;
    /// Subscribers on the channel now, this probe included.
    fn subscribers(&self) -> usize;
}

struct StateProbe<M: Message + Shown + 'static> {
    known: &'static Known,
    sub: Sub<M>,
}

impl<M: Message + Shown + 'static> Probe for StateProbe<M> {
    fn channel(&self) -> &'static Known {
        self.known
    }
    fn watch<'a>(&'a self, lp: &mut EventLoop<'a>) -> Token {
        lp.watch(&self.sub, None)
    }
    fn drain(&self, f: &mut dyn FnMut(&dyn Shown)) {
        self.sub.drain(|m| f(m));
    }
    fn publishers(&self) -> usize {
        self.sub.publisher_count()
    }
    fn subscribers(&self) -> usize {
        self.sub.subscriber_count()
    }
}

struct FrameProbe {
    known: &'static Known,
    sub: FrameSub,
}

impl Probe for FrameProbe {
    fn channel(&self) -> &'static Known {
        self.known
    }
    fn watch<'a>(&'a self, lp: &mut EventLoop<'a>) -> Token {
        lp.watch(&self.sub, None)
    }
    fn drain(&self, f: &mut dyn FnMut(&dyn Shown)) {
        // One sample borrowed at a time, released before the next: a reader here holds the
        // publisher's memory no longer than it takes to copy a header.
        while let Some(sample) = self.sub.next() {
            let header = *sample.header();
            drop(sample);
            f(&header);
        }
    }
    fn publishers(&self) -> usize {
        self.sub.publisher_count()
    }
    fn subscribers(&self) -> usize {
        self.sub.subscriber_count()
    }
}

/// A channel `momac topic` can read.
#[derive(Debug)]
pub(crate) struct Known {
    /// The channel (service, event, QoS).
    pub channel: Channel,
    /// Its recording topics; empty for a channel the recorder does not record.
    pub topics: &'static [&'static str],
    open: fn(&'static Known, &Process) -> Result<Box<dyn Probe>>,
}

impl Known {
    /// Subscribes to it as an ordinary subscriber: the channel's own QoS, whose overflow is
    /// safe, so a slow reader here loses its own samples and never holds a publisher back.
    ///
    /// # Errors
    ///
    /// The subscription cannot be made (every subscriber slot of the channel taken).
    pub(crate) fn subscribe(&'static self, process: &Process) -> Result<Box<dyn Probe>> {
        (self.open)(self, process).map_err(|e| {
            anyhow!(
                "{e:#} (the channel allows {} subscribers; `momac topic list` shows how many it has)",
                self.channel.qos.max_subscribers
            )
        })
    }

    /// The service name without the project's `momac/` namespace.
    pub(crate) fn short(&self) -> &'static str {
        self.channel
            .service
            .strip_prefix("momac/")
            .unwrap_or(self.channel.service)
    }
}

fn state<M: Message + Shown + 'static>(
    known: &'static Known,
    process: &Process,
) -> Result<Box<dyn Probe>> {
    Ok(Box::new(StateProbe {
        known,
        sub: process.subscriber::<M>()?,
    }))
}

fn frames(known: &'static Known, process: &Process) -> Result<Box<dyn Probe>> {
    Ok(Box::new(FrameProbe {
        known,
        sub: process.frame_subscriber()?,
    }))
}

macro_rules! known {
    ($ty:ty, [$($topic:expr),*]) => {
        Known {
            channel: <$ty as Message>::CHANNEL,
            topics: &[$($topic.name),*],
            open: state::<$ty>,
        }
    };
}

/// Every channel of the pipeline.
pub(crate) static KNOWN: [Known; 13] = [
    Known {
        channel: msg::frame::CHANNEL,
        topics: &[
            topics::STEREO_FRAME.name,
            topics::LEFT_IMAGE.name,
            topics::RIGHT_IMAGE.name,
        ],
        open: frames,
    },
    known!(BlobPair, [topics::BLOBS]),
    known!(TargetEstimate, [topics::ESTIMATE]),
    known!(ActuatorCommand, [topics::COMMAND]),
    known!(RobotTelemetry, [topics::TELEMETRY]),
    known!(WorldTruth, [topics::WORLD]),
    known!(ProcessStats, [topics::STATS]),
    known!(Heartbeat, [topics::HEARTBEAT]),
    known!(OperatorRequest, [topics::OPERATOR]),
    known!(ConfigUpdate, [topics::CONFIG_UPDATE]),
    known!(ConfigStatus, [topics::CONFIG_STATUS]),
    known!(SnapshotRequest, []),
    known!(RecorderProgress, []),
];

/// The channel `name` names: its service (`momac/control/command`), the service without
/// `momac/` (`control/command`), or one of its recording topics (`/control/command`).
pub(crate) fn resolve(name: &str) -> Option<&'static Known> {
    KNOWN
        .iter()
        .find(|k| k.channel.service == name || k.short() == name || k.topics.contains(&name))
}

/// The channel whose samples or wake-ups service `service` carries.
pub(crate) fn of_service(service: &str) -> Option<&'static Known> {
    KNOWN
        .iter()
        .find(|k| k.channel.service == service || k.channel.event == service)
}

/// What a name that is no channel is told: every name it could have been.
pub(crate) fn unknown(name: &str) -> String {
    let names: Vec<String> = KNOWN
        .iter()
        .map(|k| match k.topics.first() {
            Some(t) => format!("{} ({t})", k.short()),
            None => k.short().to_string(),
        })
        .collect();
    format!(
        "{name:?} is no momac channel; the channels: {}",
        names.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_channel_and_recorded_topic_is_known_once() {
        for ch in msg::ALL_CHANNELS {
            assert_eq!(
                resolve(ch.service).map(|k| k.channel.service),
                Some(ch.service)
            );
        }
        for t in topics::ALL.iter().filter(|t| !t.service.is_empty()) {
            let k = resolve(t.name).unwrap_or_else(|| panic!("{} unknown", t.name));
            assert_eq!(k.channel.service, t.service, "{}", t.name);
        }
        let mut services: Vec<_> = KNOWN.iter().map(|k| k.channel.service).collect();
        services.sort();
        services.dedup();
        assert_eq!(services.len(), KNOWN.len());
    }

    #[test]
    fn names_resolve_in_each_form() {
        for name in [
            "momac/control/command",
            "control/command",
            "/control/command",
        ] {
            assert_eq!(
                resolve(name).map(|k| k.channel.service),
                Some("momac/control/command"),
                "{name}"
            );
        }
        assert_eq!(
            resolve("/camera/right/image").map(|k| k.channel.service),
            Some(msg::frame::CHANNEL.service)
        );
        assert_eq!(
            of_service("momac/control/command/event").map(|k| k.channel.service),
            Some("momac/control/command")
        );
        assert!(resolve("/control/comand").is_none());
        let why = unknown("/control/comand");
        assert!(why.contains("control/command (/control/command)"), "{why}");
    }
}
