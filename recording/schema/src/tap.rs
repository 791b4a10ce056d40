//! The recorder's per-sample work, without shared memory: a sample in, the MCAP records it
//! becomes out (topic, sequence, log and publish time, bytes), with the misses counted.
//!
//! Times: `log_time` is when the recorder read the sample, `publish_time` when its publisher
//! stamped it (the frame's capture instant, a stage stamp, a report's own stamp), both
//! converted from monotonic to epoch by the run's one [`EpochClock`].

use foxglove::messages::{FrameTransforms, SceneUpdate};
use momac_types::config::Config;
use momac_types::config::tunable::SEGMENT_THRESHOLD_KEY;
use momac_types::msg::{
    ActuatorCommand, BlobPair, ConfigStatus, ConfigUpdate, Heartbeat, OperatorRequest,
    ProcessStats, RobotTelemetry, Stage, StereoFrameHeader, TargetEstimate, Trace, WorldTruth,
};

use crate::annotations::OverlayModel;
use crate::clock::EpochClock;
use crate::flatten::{self, Flatten};
use crate::foxglove_msgs::{self, SceneModel, Side};
use crate::json::{self, MissedJson};
use crate::missed::MissedCounter;
use crate::topics::{self, Topic};

/// What a state message brings besides its own record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Derives {
    /// Nothing.
    Nothing,
    /// The frame tree and scene, when due (world truth, estimates).
    FrameTree,
    /// Both images' annotations (blob pairs).
    Annotations,
}

/// The image topic of a camera.
pub const fn image_topic(side: Side) -> Topic {
    match side {
        Side::Left => topics::LEFT_IMAGE,
        Side::Right => topics::RIGHT_IMAGE,
    }
}

/// One MCAP message ready to be written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Encoded {
    /// Where it goes.
    pub topic: Topic,
    /// The MCAP sequence: the publisher's `publish_seq` (0 for derived topics).
    pub sequence: u32,
    /// When the recorder read it, epoch ns.
    pub log_time_ns: u64,
    /// When its publisher stamped it, epoch ns.
    pub publish_time_ns: u64,
    /// The encoded message.
    pub data: Vec<u8>,
}

impl Encoded {
    /// The same topic, sequence and times, without the bytes.
    pub fn clone_without_data(&self) -> Self {
        Self {
            data: Vec::new(),
            ..*self
        }
    }
}

/// A state message the recorder writes as JSON: its topic, its JSON mirror, its own stamp.
pub trait Recordable {
    /// The topic it is recorded on.
    const TOPIC: Topic;
    /// The JSON bytes of its mirror.
    fn json(&self) -> Vec<u8>;
    /// Its trace.
    fn trace_of(&self) -> &Trace;
    /// When its publisher made it, monotonic ns (0 = unknown: the read time is used).
    fn stamp_ns(&self) -> u64;
}

/// The latest stage stamp of a trace: when the message's own stage produced it.
fn latest_stamp(t: &Trace) -> u64 {
    Stage::ALL.iter().rev().find_map(|s| t.at(*s)).unwrap_or(0)
}

macro_rules! recordable {
    ($($ty:ty => $topic:expr, $mirror:ty, |$m:ident| $stamp:expr;)+) => {
        $(impl Recordable for $ty {
            const TOPIC: Topic = $topic;
            fn json(&self) -> Vec<u8> {
                json::to_bytes(&<$mirror>::from(self))
            }
            fn trace_of(&self) -> &Trace {
                &self.trace
            }
            fn stamp_ns(&self) -> u64 {
                let $m = self;
                $stamp
            }
        })+
    };
}

recordable! {
    BlobPair => topics::BLOBS, json::BlobPairJson, |m| latest_stamp(&m.trace);
    TargetEstimate => topics::ESTIMATE, json::TargetEstimateJson, |m| latest_stamp(&m.trace);
    ActuatorCommand => topics::COMMAND, json::ActuatorCommandJson, |m| latest_stamp(&m.trace);
    RobotTelemetry => topics::TELEMETRY, json::RobotTelemetryJson, |m| m.received_ns;
    WorldTruth => topics::WORLD, json::WorldTruthJson, |m| m.stamp_ns;
    ProcessStats => topics::STATS, json::ProcessStatsJson, |m| m.stamp_ns;
    Heartbeat => topics::HEARTBEAT, json::HeartbeatJson, |m| m.stamp_ns;
    OperatorRequest => topics::OPERATOR, json::OperatorRequestJson, |m| m.stamp_ns;
    ConfigUpdate => topics::CONFIG_UPDATE, json::ConfigUpdateJson, |m| m.stamp_ns;
    ConfigStatus => topics::CONFIG_STATUS, json::ConfigStatusJson, |m| m.stamp_ns;
}

/// The recorder's state: the clock, the scene model, the miss counts, the last world truth
/// and estimate (for the frame tree), and when the tree was last written.
#[derive(Debug)]
pub struct Tap {
    clock: EpochClock,
    scene: SceneModel,
    overlay: OverlayModel,
    missed: MissedCounter,
    world: Option<WorldTruth>,
    estimate: Option<TargetEstimate>,
    telemetry: Option<RobotTelemetry>,
    tf_period_ns: u64,
    annotation_downscale: u32,
    flatten: Flatten,
    flattened_blocks: u64,
    image_blocks: u64,
    images: u64,
    last_tf_ns: Option<u64>,
}

impl Tap {
    /// A tap converting with `clock`, drawing the robot of `config`, writing the frame tree
    /// and scene at most every `tf_period_ns` (on the world truth's and the estimates'
    /// arrival).
    pub fn new(clock: EpochClock, config: &Config, tf_period_ns: u64) -> Self {
        Self {
            clock,
            scene: SceneModel::new(config),
            overlay: OverlayModel::new(config),
            missed: MissedCounter::new(),
            world: None,
            estimate: None,
            telemetry: None,
            tf_period_ns,
            annotation_downscale: 1,
            flatten: Flatten::EXACT,
            flattened_blocks: 0,
            image_blocks: 0,
            images: 0,
            last_tf_ns: None,
        }
    }

    /// The same tap storing the images' featureless dark blocks as their mean
    /// ([`crate::flatten`]): blocks spanning at most `max_range_grey` grey levels, none above
    /// `config`'s segmentation threshold, nor, from the moment one is asked for on
    /// `/config/update`, above any lower threshold. 0: every pixel exact (the default).
    pub fn with_flatten(mut self, max_range_grey: u8, config: &Config) -> Self {
        self.flatten = Flatten {
            max_range_grey,
            at_most_grey: config.controller.segment.threshold(),
        };
        self
    }

    /// The image filter in force now.
    pub fn flatten(&self) -> Flatten {
        self.flatten
    }

    /// Blocks flattened so far, of both cameras.
    pub fn flattened_blocks(&self) -> u64 {
        self.flattened_blocks
    }

    /// What to tell the user about the filter so far ([`crate::flatten::advice`]).
    pub fn flatten_advice(&self) -> Option<String> {
        flatten::advice(
            self.flatten,
            self.flattened_blocks,
            self.image_blocks,
            self.images,
        )
    }

    /// The same tap drawing its image annotations for images shown `downscale` times smaller
    /// than the cameras' (the live view's `--image-scale`; 1, the recorder's, by default).
    pub fn with_annotation_downscale(mut self, downscale: u32) -> Self {
        self.annotation_downscale = downscale.max(1);
        self
    }

    /// The run's clock.
    pub fn clock(&self) -> &EpochClock {
        &self.clock
    }

    /// The miss counts.
    pub fn missed(&self) -> &MissedCounter {
        &self.missed
    }

    /// Samples of `topic` read but not written (the writer's queue was full, no file open).
    pub fn not_written(&mut self, topic: &'static str, n: u64) {
        self.missed.not_written(topic, n);
    }

    /// Samples of `topic` left out by choice (the recording's selection).
    pub fn filtered(&mut self, topic: &'static str, n: u64) {
        self.missed.filtered(topic, n);
    }

    /// Why no file is written now (`None`: writing), for every `/recorder/missed` from now.
    pub fn set_stopped(&mut self, why: Option<String>) {
        self.missed.set_stopped(why);
    }

    fn times(&self, stamp_ns: u64, now_ns: u64) -> (u64, u64) {
        let log = self.clock.epoch_ns(now_ns);
        let publish = match stamp_ns {
            0 => log,
            s => self.clock.epoch_ns(s),
        };
        (log, publish)
    }

    /// A state message read, without encoding it: the misses counted and the state the
    /// derived topics are drawn from (world, estimate, telemetry, phase) updated — what a tap
    /// that nobody reads (a live view without viewers) still does, so that the first viewer
    /// sees the current scene. What the message derives.
    pub fn observe<M: Recordable + 'static>(&mut self, m: &M) -> Derives {
        self.missed.observe(M::TOPIC.name, m.trace_of());
        let any = m as &dyn std::any::Any;
        if let Some(w) = any.downcast_ref::<WorldTruth>() {
            self.world = Some(*w);
            Derives::FrameTree
        } else if let Some(e) = any.downcast_ref::<TargetEstimate>() {
            self.estimate = Some(*e);
            self.overlay.observe_estimate(e);
            Derives::FrameTree
        } else if let Some(t) = any.downcast_ref::<RobotTelemetry>() {
            self.telemetry = Some(*t);
            Derives::Nothing
        } else if let Some(c) = any.downcast_ref::<ActuatorCommand>() {
            self.overlay.observe_command(c);
            Derives::Nothing
        } else if any.is::<BlobPair>() {
            Derives::Annotations
        } else if let Some(u) = any.downcast_ref::<ConfigUpdate>() {
            // Asked, not yet applied: the floor goes down before segment sees the new
            // threshold, and stays down if segment refuses it (never a block across one).
            if u.key() == SEGMENT_THRESHOLD_KEY
                && let Ok(t) = u.value().trim().parse::<i64>()
            {
                self.flatten.lower_to(t.clamp(0, 255) as u8);
            }
            Derives::Nothing
        } else {
            Derives::Nothing
        }
    }

    /// A stereo frame read at monotonic `now_ns`: the left and right images and the header,
    /// in that order (replay pairs them by this order).
    pub fn frame(
        &mut self,
        header: &StereoFrameHeader,
        left: &[u8],
        right: &[u8],
        now_ns: u64,
    ) -> [Encoded; 3] {
        let records = self.frame_into(
            header,
            left,
            right,
            now_ns,
            [Some(Vec::new()), Some(Vec::new())],
        );
        records
            .try_into()
            .unwrap_or_else(|_| unreachable!("two images and a header"))
    }

    /// [`Tap::frame`], the images encoded into `buffers` (left, right; cleared, their capacity
    /// reused: a recorder recycles its image buffers instead of allocating 2 × 300 KiB a
    /// frame); an image without a buffer is not encoded (the recording leaves it out). The
    /// records in the order of [`Tap::frame`].
    pub fn frame_into(
        &mut self,
        header: &StereoFrameHeader,
        left: &[u8],
        right: &[u8],
        now_ns: u64,
        buffers: [Option<Vec<u8>>; 2],
    ) -> Vec<Encoded> {
        let head = self.frame_header(header, now_ns);
        let [left_buf, right_buf] = buffers;
        let flatten = self.flatten;
        let mut flattened = 0;
        let mut image = |side: Side, px: &[u8], mut buf: Vec<u8>| -> Encoded {
            flattened += foxglove_msgs::encode_raw_image_into(
                header,
                side,
                px,
                head.publish_time_ns,
                flatten,
                &mut buf,
            );
            Encoded {
                topic: image_topic(side),
                data: buf,
                ..head.clone_without_data()
            }
        };
        let mut out = Vec::with_capacity(3);
        out.extend(left_buf.map(|b| image(Side::Left, left, b)));
        out.extend(right_buf.map(|b| image(Side::Right, right, b)));
        let encoded = out.len() as u64;
        self.flattened_blocks += flattened as u64;
        self.images += encoded;
        self.image_blocks += encoded
            * flatten::blocks_of(header.width_px as usize, header.height_px as usize) as u64;
        out.push(head);
        out
    }

    /// The header record of a stereo frame read at monotonic `now_ns` (its misses counted):
    /// what a tap that does not keep every image (the live view) writes for every frame. Its
    /// times are the images' too.
    pub fn frame_header(&mut self, header: &StereoFrameHeader, now_ns: u64) -> Encoded {
        self.missed
            .observe(topics::STEREO_FRAME.name, &header.trace);
        let (log, publish) = self.times(header.capture_ns(), now_ns);
        Encoded {
            topic: topics::STEREO_FRAME,
            sequence: header.trace.publish_seq,
            log_time_ns: log,
            publish_time_ns: publish,
            data: json::to_bytes(&json::StereoFrameJson::from(header)),
        }
    }

    /// A state message read at monotonic `now_ns`: its record, and the frame tree and scene
    /// when a world truth or estimate makes them due.
    pub fn message<M: Recordable + 'static>(&mut self, m: &M, now_ns: u64, out: &mut Vec<Encoded>) {
        let (log, publish) = self.times(m.stamp_ns(), now_ns);
        out.push(Encoded {
            topic: M::TOPIC,
            sequence: m.trace_of().publish_seq,
            log_time_ns: log,
            publish_time_ns: publish,
            data: m.json(),
        });
        match self.observe(m) {
            Derives::Nothing => return,
            Derives::Annotations => {
                let any = m as &dyn std::any::Any;
                if let Some(b) = any.downcast_ref::<BlobPair>() {
                    out.extend(self.annotations(b, now_ns, self.annotation_downscale));
                }
                return;
            }
            Derives::FrameTree => {}
        }
        let due = self
            .last_tf_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= self.tf_period_ns);
        if due {
            self.last_tf_ns = Some(now_ns);
            // The arm as sim says it is; on a real robot (no world truth) as its potentiometers
            // and servo pulses say.
            let arm = match (&self.world, &self.telemetry) {
                (None, Some(t)) => Some(self.scene.arm_pose_from_telemetry(t)),
                _ => None,
            };
            let tf: FrameTransforms = self.scene.transforms_with_arm(
                self.world.as_ref(),
                arm.as_ref(),
                self.estimate.as_ref(),
                log,
            );
            let scene: SceneUpdate =
                self.scene
                    .scene(self.world.as_ref(), self.estimate.as_ref(), log);
            for (topic, data) in [
                (topics::TF, foxglove_msgs::encode(&tf)),
                (topics::SCENE, foxglove_msgs::encode(&scene)),
            ] {
                out.push(Encoded {
                    topic,
                    sequence: 0,
                    log_time_ns: log,
                    publish_time_ns: log,
                    data,
                });
            }
        }
    }

    /// The annotations of both images of the frame `blobs` came from, read at monotonic
    /// `now_ns`, for images shown `downscale` times smaller (1: as recorded). Stamped with the
    /// frame's capture instant, as its images are.
    pub fn annotations(&self, blobs: &BlobPair, now_ns: u64, downscale: u32) -> [Encoded; 2] {
        let (log, capture) = self.times(blobs.trace.at(Stage::Capture).unwrap_or(0), now_ns);
        let side = |topic: Topic, side: Side, blob| Encoded {
            topic,
            sequence: blobs.trace.publish_seq,
            log_time_ns: log,
            publish_time_ns: capture,
            data: foxglove_msgs::encode(&self.overlay.annotations(blob, side, capture, downscale)),
        };
        [
            side(topics::LEFT_ANNOTATIONS, Side::Left, &blobs.left),
            side(topics::RIGHT_ANNOTATIONS, Side::Right, &blobs.right),
        ]
    }

    /// The `/recorder/missed` record at monotonic `now_ns`.
    pub fn missed_report(&self, now_ns: u64) -> Encoded {
        let log = self.clock.epoch_ns(now_ns);
        // Its own stamp is monotonic, as every state message's: a reader maps them all with
        // one offset (the log time is the epoch one).
        let report: MissedJson = self.missed.report(now_ns);
        Encoded {
            topic: topics::MISSED,
            sequence: 0,
            log_time_ns: log,
            publish_time_ns: log,
            data: json::to_bytes(&report),
        }
    }
}

/// The MCAP channel of every topic, in [`topics::ALL`] order (a topic's index there is its
/// `ChannelId`).
pub fn channel_specs() -> Vec<momac_recording_file::writer::ChannelSpec> {
    use foxglove::messages as fg;
    topics::ALL
        .iter()
        .map(|t| {
            let (schema_name, schema_encoding, schema_data) = match t.name {
                n if n == topics::LEFT_IMAGE.name || n == topics::RIGHT_IMAGE.name => {
                    let s = foxglove_msgs::schema_of::<fg::RawImage>();
                    (s.name, s.encoding, s.data)
                }
                n if n == topics::TF.name => {
                    let s = foxglove_msgs::schema_of::<fg::FrameTransforms>();
                    (s.name, s.encoding, s.data)
                }
                n if n == topics::SCENE.name => {
                    let s = foxglove_msgs::schema_of::<fg::SceneUpdate>();
                    (s.name, s.encoding, s.data)
                }
                n if n == topics::LEFT_ANNOTATIONS.name || n == topics::RIGHT_ANNOTATIONS.name => {
                    let s = foxglove_msgs::schema_of::<fg::ImageAnnotations>();
                    (s.name, s.encoding, s.data)
                }
                _ => (
                    t.schema_name.to_owned(),
                    t.encoding.schema_encoding().to_owned(),
                    json_schema(t),
                ),
            };
            momac_recording_file::writer::ChannelSpec {
                topic: t.name.to_owned(),
                schema_name,
                schema_encoding,
                schema_data,
                message_encoding: t.encoding.message_encoding().to_owned(),
            }
        })
        .collect()
}

fn json_schema(t: &Topic) -> Vec<u8> {
    use json::*;
    match t.name {
        n if n == topics::STEREO_FRAME.name => schema_bytes::<StereoFrameJson>(),
        n if n == topics::BLOBS.name => schema_bytes::<BlobPairJson>(),
        n if n == topics::ESTIMATE.name => schema_bytes::<TargetEstimateJson>(),
        n if n == topics::COMMAND.name => schema_bytes::<ActuatorCommandJson>(),
        n if n == topics::TELEMETRY.name => schema_bytes::<RobotTelemetryJson>(),
        n if n == topics::WORLD.name => schema_bytes::<WorldTruthJson>(),
        n if n == topics::STATS.name => schema_bytes::<ProcessStatsJson>(),
        n if n == topics::HEARTBEAT.name => schema_bytes::<HeartbeatJson>(),
        n if n == topics::OPERATOR.name => schema_bytes::<OperatorRequestJson>(),
        n if n == topics::CONFIG_UPDATE.name => schema_bytes::<ConfigUpdateJson>(),
        n if n == topics::CONFIG_STATUS.name => schema_bytes::<ConfigStatusJson>(),
        n if n == topics::MISSED.name => schema_bytes::<MissedJson>(),
        other => unreachable!("{other} is not a JSON topic"),
    }
}

/// The channel index of `topic` in [`channel_specs`].
pub fn channel_index(topic: &Topic) -> usize {
    topics::ALL
        .iter()
        .position(|t| t.name == topic.name)
        .expect("every Topic constant is in topics::ALL")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> Config {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config");
        Config::load(&momac_types::config::ConfigPaths::in_dir(dir)).expect("config/ loads")
    }

    #[test]
    fn a_frame_becomes_two_images_and_its_header_with_one_clock() {
        let clock = EpochClock::from_pair(1_000_000, 1_700_000_000_000_000_000);
        let mut tap = Tap::new(clock, &config(), 50_000_000);
        let mut h = StereoFrameHeader::mono8(3, 900_000, 4, 2);
        h.trace.publish_seq = 3;
        h.trace.publisher_pid = 77;
        let [l, r, head] = tap.frame(&h, &[1; 8], &[2; 8], 1_000_500);
        assert_eq!(l.topic, topics::LEFT_IMAGE);
        assert_eq!(r.topic, topics::RIGHT_IMAGE);
        assert_eq!(head.log_time_ns - head.publish_time_ns, 100_500);
        let img = foxglove_msgs::decode_raw_image(&r.data).unwrap();
        assert_eq!(
            (img.width, img.height, &img.data[..]),
            (4, 2, &[2u8; 8][..])
        );
        let j: json::StereoFrameJson = serde_json::from_slice(&head.data).unwrap();
        assert_eq!(StereoFrameHeader::from(&j), h);
    }

    #[test]
    fn a_lower_threshold_asked_for_keeps_its_pixels_exact_from_then_on() {
        let config = config();
        let threshold = config.controller.segment.threshold();
        let mut tap = Tap::new(EpochClock::from_pair(0, 0), &config, 0).with_flatten(16, &config);
        assert_eq!(tap.flatten().at_most_grey, threshold);
        // One 8 × 8 block of noise just below the configured threshold.
        let noisy: Vec<u8> = (0..64)
            .map(|i| threshold - 10 + (i * 5 % 9) as u8)
            .collect();
        let h = StereoFrameHeader::mono8(1, 10, 8, 8);
        let pixels_of = |e: &Encoded| {
            foxglove_msgs::decode_raw_image(&e.data)
                .unwrap()
                .data
                .to_vec()
        };
        let [l, _, _] = tap.frame(&h, &noisy, &noisy, 20);
        let flat = pixels_of(&l);
        assert!(
            flat.iter().all(|&p| p == flat[0]),
            "below the threshold: flattened"
        );
        assert_eq!(tap.flattened_blocks(), 2);
        // Asked to segment from below the block: its pixels are the segmenter's now, and
        // stay exact even if segment refused the value.
        let ask =
            ConfigUpdate::new(1, SEGMENT_THRESHOLD_KEY, &(threshold - 20).to_string(), 30).unwrap();
        tap.message(&ask, 30, &mut Vec::new());
        assert_eq!(tap.flatten().at_most_grey, threshold - 20);
        let [l, r, _] = tap.frame(&h, &noisy, &noisy, 40);
        assert_eq!(
            (pixels_of(&l), pixels_of(&r)),
            (noisy.clone(), noisy.clone())
        );
        // Another key, or a value that is no number, changes nothing.
        for (key, value) in [
            ("segment.min_area_px", "3"),
            (SEGMENT_THRESHOLD_KEY, "\"x\""),
        ] {
            tap.message(
                &ConfigUpdate::new(2, key, value, 50).unwrap(),
                50,
                &mut Vec::new(),
            );
        }
        assert_eq!(tap.flatten().at_most_grey, threshold - 20);
        assert_eq!(tap.flattened_blocks(), 2);
    }

    #[test]
    fn without_a_world_the_arm_in_the_frame_tree_follows_the_telemetry() {
        let config = config();
        let mut tap = Tap::new(EpochClock::from_pair(0, 0), &config, 0);
        let mut t = RobotTelemetry::default();
        t.nodes[momac_types::msg::telemetry::node::LINK1].measured_counts = 300;
        t.nodes[momac_types::msg::telemetry::node::LINK2].measured_counts = 700;
        let mut out = Vec::new();
        tap.message(&t, 1, &mut out);
        tap.message(&TargetEstimate::default(), 2, &mut out);
        let tf = out
            .iter()
            .find(|e| e.topic == topics::TF)
            .expect("a frame tree");
        let tf: FrameTransforms = prost::Message::decode(tf.data.as_slice()).unwrap();
        let model = SceneModel::new(&config);
        let want =
            model.transforms_with_arm(None, Some(&model.arm_pose_from_telemetry(&t)), None, 0);
        let root = foxglove_msgs::frame::ROBOT;
        let got = foxglove_msgs::compose_mm(&tf, root, foxglove_msgs::frame::GRIPPER).unwrap();
        let expected =
            foxglove_msgs::compose_mm(&want, root, foxglove_msgs::frame::GRIPPER).unwrap();
        assert!((got.translation.vector - expected.translation.vector).norm() < 1e-6);
        let straight = model.transforms(None, None, 0);
        let straight =
            foxglove_msgs::compose_mm(&straight, root, foxglove_msgs::frame::GRIPPER).unwrap();
        assert!((got.translation.vector - straight.translation.vector).norm() > 1.0);
    }

    #[test]
    fn world_and_estimates_bring_the_frame_tree_at_most_every_period() {
        let mut tap = Tap::new(EpochClock::from_pair(0, 0), &config(), 50_000_000);
        let mut out = Vec::new();
        for k in 0..20u64 {
            let w = WorldTruth {
                stamp_ns: k * 5_000_000 + 1,
                trace: Trace {
                    publish_seq: k as u32 + 1,
                    publisher_pid: 1,
                    ..Trace::default()
                },
                ..WorldTruth::default()
            };
            tap.message(&w, k * 5_000_000 + 1, &mut out);
        }
        let count = |t: Topic| out.iter().filter(|e| e.topic == t).count();
        assert_eq!(count(topics::WORLD), 20);
        assert_eq!(count(topics::TF), 2, "every 50 ms over 95 ms");
        assert_eq!(count(topics::SCENE), 2);
        assert_eq!(tap.missed().missed(topics::WORLD.name), 0);
        let specs = channel_specs();
        assert_eq!(specs.len(), topics::ALL.len());
        assert_eq!(
            specs[channel_index(&topics::TF)].schema_name,
            "foxglove.FrameTransforms"
        );
        assert_eq!(
            specs[channel_index(&topics::ESTIMATE)].schema_encoding,
            "jsonschema"
        );
    }
}
