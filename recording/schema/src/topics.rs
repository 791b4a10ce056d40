//! The layout of a momac recording: which MCAP topic each channel becomes, with which schema
//! and encoding. One table, read by the recorder (to register channels), by replay (to find
//! the frames), by the report and by the checks (Rust and Python), so they cannot disagree.

/// How a topic's messages are encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// A Foxglove protobuf schema (`foxglove.*`), from the `foxglove` crate.
    Protobuf,
    /// JSON, with a JSON schema generated from the mirror struct (`crate::json`).
    Json,
}

impl Encoding {
    /// The MCAP channel's `message_encoding`.
    pub const fn message_encoding(self) -> &'static str {
        match self {
            Encoding::Protobuf => "protobuf",
            Encoding::Json => "json",
        }
    }

    /// The MCAP schema's `encoding`.
    pub const fn schema_encoding(self) -> &'static str {
        match self {
            Encoding::Protobuf => "protobuf",
            Encoding::Json => "jsonschema",
        }
    }
}

/// One topic of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic {
    /// The MCAP topic.
    pub name: &'static str,
    /// The schema's name (`foxglove.RawImage`, `momac.TargetEstimate`, …).
    pub schema_name: &'static str,
    /// Its encoding.
    pub encoding: Encoding,
    /// The iceoryx2 service it records (empty for topics the recorder derives).
    pub service: &'static str,
}

const fn json(name: &'static str, schema_name: &'static str, service: &'static str) -> Topic {
    Topic {
        name,
        schema_name,
        encoding: Encoding::Json,
        service,
    }
}

const fn proto(name: &'static str, schema_name: &'static str, service: &'static str) -> Topic {
    Topic {
        name,
        schema_name,
        encoding: Encoding::Protobuf,
        service,
    }
}

use momac_types::msg;

/// The left camera image of each stereo frame (mono8, the bytes exactly as published).
pub const LEFT_IMAGE: Topic = proto(
    "/camera/left/image",
    "foxglove.RawImage",
    msg::frame::CHANNEL.service,
);
/// The right camera image.
pub const RIGHT_IMAGE: Topic = proto(
    "/camera/right/image",
    "foxglove.RawImage",
    msg::frame::CHANNEL.service,
);
/// What segment found in the left image, drawn over it (`foxglove.ImageAnnotations`).
pub const LEFT_ANNOTATIONS: Topic =
    proto("/camera/left/annotations", "foxglove.ImageAnnotations", "");
/// What segment found in the right image.
pub const RIGHT_ANNOTATIONS: Topic =
    proto("/camera/right/annotations", "foxglove.ImageAnnotations", "");
/// The stereo frame's header (sequence, capture instant, size, source).
pub const STEREO_FRAME: Topic = json(
    "/stereo/frame",
    "momac.StereoFrame",
    msg::frame::CHANNEL.service,
);
/// `vision/blobs`.
pub const BLOBS: Topic = json(
    "/vision/blobs",
    "momac.BlobPair",
    msg::blob::CHANNEL.service,
);
/// `vision/estimate`.
pub const ESTIMATE: Topic = json(
    "/vision/estimate",
    "momac.TargetEstimate",
    msg::estimate::CHANNEL.service,
);
/// `control/command`.
pub const COMMAND: Topic = json(
    "/control/command",
    "momac.ActuatorCommand",
    msg::command::CHANNEL.service,
);
/// `robot/telemetry`.
pub const TELEMETRY: Topic = json(
    "/robot/telemetry",
    "momac.RobotTelemetry",
    msg::telemetry::CHANNEL.service,
);
/// `sim/world` (simulation only).
pub const WORLD: Topic = json(
    "/sim/world",
    "momac.WorldTruth",
    msg::world::CHANNEL.service,
);
/// `process/stats`.
pub const STATS: Topic = json(
    "/process/stats",
    "momac.ProcessStats",
    msg::stats::STATS_CHANNEL.service,
);
/// `process/heartbeat`.
pub const HEARTBEAT: Topic = json(
    "/process/heartbeat",
    "momac.Heartbeat",
    msg::stats::HEARTBEAT_CHANNEL.service,
);
/// `operator/request`: stop and resume.
pub const OPERATOR: Topic = json(
    "/operator/request",
    "momac.OperatorRequest",
    msg::operator::CHANNEL.service,
);
/// `config/update`: a parameter change asked while running.
pub const CONFIG_UPDATE: Topic = json(
    "/config/update",
    "momac.ConfigUpdate",
    msg::tuning::UPDATE_CHANNEL.service,
);
/// `config/status`: the owning process's answer (applied from which frame, or refused).
pub const CONFIG_STATUS: Topic = json(
    "/config/status",
    "momac.ConfigStatus",
    msg::tuning::STATUS_CHANNEL.service,
);
/// The frame tree (world, robot, arm, links, cameras, target) for Foxglove's 3D panel.
pub const TF: Topic = proto("/tf", "foxglove.FrameTransforms", "");
/// The scene (target, distractors, robot, arm, rays) for Foxglove's 3D panel.
pub const SCENE: Topic = proto("/scene", "foxglove.SceneUpdate", "");
/// What the recorder missed, per channel.
pub const MISSED: Topic = json("/recorder/missed", "momac.RecorderMissed", "");

/// The three topics of a recorded stereo frame, in the order the recorder writes them (left
/// image, right image, header: [`crate::tap::Tap::frame`]), for
/// [`momac_recording_file::Session::frames`].
pub const FRAME: momac_recording_file::frames::FrameTopics<'static> =
    momac_recording_file::frames::FrameTopics {
        left: LEFT_IMAGE.name,
        right: RIGHT_IMAGE.name,
        header: STEREO_FRAME.name,
    };

/// Every topic, in the order the recorder registers them.
pub const ALL: [Topic; 18] = [
    LEFT_IMAGE,
    RIGHT_IMAGE,
    STEREO_FRAME,
    BLOBS,
    ESTIMATE,
    COMMAND,
    TELEMETRY,
    WORLD,
    STATS,
    HEARTBEAT,
    OPERATOR,
    CONFIG_UPDATE,
    CONFIG_STATUS,
    TF,
    SCENE,
    LEFT_ANNOTATIONS,
    RIGHT_ANNOTATIONS,
    MISSED,
];

/// The metadata record describing the run (launch file, hostname, git revision, start time).
pub const METADATA_RUN: &str = "momac.run";
/// The metadata record holding every configuration and calibration file, by path.
pub const METADATA_CONFIG: &str = "momac.config";
/// The metadata record of the recording's selection: `topics`, `exclude`, `max_hz` as given,
/// and `left_out`, the topics left out entirely by choice.
pub const METADATA_SELECTION: &str = "momac.selection";
/// The metadata record of how the images were stored: `flatten_max_range_grey` (0: every
/// pixel exact), `flatten_at_most_grey` (the segmentation threshold when the recording
/// started; it goes down with every lower one asked on `/config/update`), `flatten_block_px`
/// and `rule`, in words ([`crate::flatten`]).
pub const METADATA_IMAGES: &str = "momac.images";

/// The topic of `name`, if it is one of momac's.
pub fn by_name(name: &str) -> Option<Topic> {
    ALL.iter().copied().find(|t| t.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_pipeline_channel_is_recorded_and_names_are_unique() {
        for ch in msg::ALL_CHANNELS {
            assert!(
                ALL.iter().any(|t| t.service == ch.service),
                "{} has no topic",
                ch.service
            );
        }
        let mut names: Vec<_> = ALL.iter().map(|t| t.name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), ALL.len());
        assert_eq!(by_name("/vision/estimate"), Some(ESTIMATE));
        assert_eq!(by_name("/nope"), None);
    }
}
