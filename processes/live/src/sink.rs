//! The live view's side of the tap: every sample the recorder would write goes to the Foxglove
//! channel of the same topic (same schema, same encoding, same bytes, through the recorder's
//! own conversion, `momac_recording_schema::tap`), except the images, which go out at the
//! viewer's rate and size, raw and as JPEG.

use std::collections::HashMap;
use std::sync::Arc;

use anyhow::{Context as _, Result};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema};
use momac_harness::FrameSample;
use momac_recorder::channels::TapSink;
use momac_recording_schema::foxglove_msgs::{self, Side};
use momac_recording_schema::tap::{self, Encoded, Recordable, Tap};
use momac_recording_schema::topics::{self, Topic};
use momac_types::msg::{ConfigStatus, Message, RobotTelemetry};

use crate::images::{Mono8, RateGate, downscale_into, jpeg_into};

/// The JPEG of each camera, a live-only topic (the recording keeps the exact pixels).
pub const LEFT_JPEG: &str = "/camera/left/image/compressed";
/// The right camera's JPEG.
pub const RIGHT_JPEG: &str = "/camera/right/image/compressed";

/// How images go out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageSettings {
    /// At most this many stereo frames per second.
    pub max_hz: f64,
    /// Each side this many times smaller (1, 2 or 4).
    pub downscale: u32,
    /// JPEG quality, 1–100.
    pub jpeg_quality: u8,
}

/// What the loop must act on, seen among the samples.
#[derive(Debug, Clone, PartialEq)]
pub enum Observed {
    /// An owner's answer to a config update.
    Status(Box<ConfigStatus>),
    /// Whether bridge holds the robot for the operator.
    Hold(bool),
}

/// Per-stage costs of the image path, for the process's log and the benches.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ImageCounts {
    /// Stereo frames whose images went out.
    pub frames_sent: u64,
    /// Stereo frames skipped by the rate gate, or because no viewer wanted images.
    pub frames_skipped: u64,
    /// JPEG bytes sent (both sides).
    pub jpeg_bytes: u64,
    /// JPEGs encoded.
    pub jpegs: u64,
    /// Time spent encoding them, ns.
    pub jpeg_ns: u64,
}

struct SideChannels {
    raw: Arc<RawChannel>,
    jpeg: Arc<RawChannel>,
}

/// The Foxglove channels and the tap feeding them.
pub struct LiveSink {
    tap: Tap,
    by_topic: HashMap<&'static str, Arc<RawChannel>>,
    sides: [SideChannels; 2],
    settings: ImageSettings,
    gate: RateGate,
    scratch: Mono8,
    jpeg: Vec<u8>,
    batch: Vec<Encoded>,
    observed: Vec<Observed>,
    counts: ImageCounts,
}

impl std::fmt::Debug for LiveSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveSink")
            .field("settings", &self.settings)
            .field("counts", &self.counts)
            .finish_non_exhaustive()
    }
}

impl LiveSink {
    /// A channel in `ctx` for every recording topic (and each camera's JPEG), fed by `tap`.
    ///
    /// # Errors
    ///
    /// A channel the context refuses (a duplicate topic).
    pub fn new(ctx: &Arc<Context>, tap: Tap, settings: ImageSettings) -> Result<Self> {
        let mut by_topic = HashMap::new();
        for (topic, spec) in topics::ALL.iter().zip(tap::channel_specs()) {
            let channel = ChannelBuilder::new(spec.topic.as_str())
                .context(ctx)
                .message_encoding(spec.message_encoding.as_str())
                .schema(Schema::new(
                    spec.schema_name.as_str(),
                    spec.schema_encoding.as_str(),
                    spec.schema_data,
                ))
                .build_raw()
                .with_context(|| format!("advertising {}", topic.name))?;
            by_topic.insert(topic.name, channel);
        }
        let jpeg_schema = foxglove_msgs::schema_of::<foxglove::messages::CompressedImage>();
        let jpeg = |name: &str| {
            ChannelBuilder::new(name)
                .context(ctx)
                .message_encoding("protobuf")
                .schema(Schema::new(
                    jpeg_schema.name.as_str(),
                    jpeg_schema.encoding.as_str(),
                    jpeg_schema.data.clone(),
                ))
                .build_raw()
                .with_context(|| format!("advertising {name}"))
        };
        let raw = |t: Topic| Arc::clone(&by_topic[t.name]);
        let sides = [
            SideChannels {
                raw: raw(topics::LEFT_IMAGE),
                jpeg: jpeg(LEFT_JPEG)?,
            },
            SideChannels {
                raw: raw(topics::RIGHT_IMAGE),
                jpeg: jpeg(RIGHT_JPEG)?,
            },
        ];
        Ok(Self {
            tap: tap.with_annotation_downscale(settings.downscale),
            by_topic,
            sides,
            settings,
            gate: RateGate::new(settings.max_hz),
            scratch: Mono8::default(),
            jpeg: Vec::new(),
            batch: Vec::new(),
            observed: Vec::new(),
            counts: ImageCounts::default(),
        })
    }

    /// What the loop must act on since the last call.
    pub fn take_observed(&mut self) -> Vec<Observed> {
        std::mem::take(&mut self.observed)
    }

    /// The image path's counts so far.
    pub fn image_counts(&self) -> ImageCounts {
        self.counts
    }

    fn log(&self, e: &Encoded) {
        if let Some(ch) = self.by_topic.get(e.topic.name) {
            ch.log_with_meta(&e.data, PartialMetadata::with_log_time(e.log_time_ns));
        }
    }

    fn any_viewer(&self) -> bool {
        self.by_topic.values().any(|c| c.has_sinks())
            || self.sides.iter().any(|s| s.jpeg.has_sinks())
    }

    fn wants_images(&self) -> bool {
        self.sides
            .iter()
            .any(|s| s.raw.has_sinks() || s.jpeg.has_sinks())
    }

    fn send_image(&mut self, k: usize, sample: &FrameSample, e: &Encoded) -> Result<()> {
        let h = sample.header();
        let (side, pixels) = match k {
            0 => (Side::Left, sample.left()),
            _ => (Side::Right, sample.right()),
        };
        let f = self.settings.downscale;
        let meta = || PartialMetadata::with_log_time(e.log_time_ns);
        let ch = &self.sides[k];
        let (raw, jpeg) = (ch.raw.has_sinks(), ch.jpeg.has_sinks());
        if raw && f == 1 {
            let img = foxglove_msgs::raw_image(h, side, pixels, e.publish_time_ns);
            ch.raw.log_with_meta(&foxglove_msgs::encode(&img), meta());
        }
        if !(jpeg || (raw && f > 1)) {
            return Ok(());
        }
        downscale_into(
            pixels,
            h.width_px,
            h.height_px,
            h.stride_bytes,
            f,
            &mut self.scratch,
        );
        let ch = &self.sides[k];
        if raw && f > 1 {
            let s = &self.scratch;
            let img = foxglove_msgs::mono8_image(
                side,
                s.width_px,
                s.height_px,
                s.width_px,
                &s.pixels,
                e.publish_time_ns,
            );
            ch.raw.log_with_meta(&foxglove_msgs::encode(&img), meta());
        }
        if jpeg {
            let t0 = momac_harness::monotonic_ns();
            jpeg_into(&self.scratch, self.settings.jpeg_quality, &mut self.jpeg)?;
            self.counts.jpeg_ns += momac_harness::monotonic_ns().saturating_sub(t0);
            self.counts.jpegs += 1;
            self.counts.jpeg_bytes += self.jpeg.len() as u64;
            let img = foxglove_msgs::jpeg_image(side, &self.jpeg, e.publish_time_ns);
            self.sides[k]
                .jpeg
                .log_with_meta(&foxglove_msgs::encode(&img), meta());
        }
        Ok(())
    }
}

impl TapSink for LiveSink {
    fn frame(&mut self, sample: &FrameSample, now_ns: u64) -> Result<()> {
        if !self.any_viewer() {
            self.counts.frames_skipped += 1;
            return Ok(());
        }
        let head = self.tap.frame_header(sample.header(), now_ns);
        self.log(&head);
        if self.wants_images() && self.gate.admit(now_ns) {
            self.counts.frames_sent += 1;
            self.send_image(0, sample, &head)?;
            self.send_image(1, sample, &head)?;
        } else {
            self.counts.frames_skipped += 1;
        }
        Ok(())
    }

    fn message<M: Recordable + Message + 'static>(&mut self, m: &M, now_ns: u64) {
        // Nobody watching: keep the scene's state, encode nothing (≈ 0 CPU without viewers).
        if self.any_viewer() {
            self.tap.message(m, now_ns, &mut self.batch);
        } else {
            self.tap.observe(m);
        }
        let any = m as &dyn std::any::Any;
        if let Some(s) = any.downcast_ref::<ConfigStatus>() {
            self.observed.push(Observed::Status(Box::new(*s)));
        } else if let Some(t) = any.downcast_ref::<RobotTelemetry>() {
            self.observed.push(Observed::Hold(t.is_operator_hold()));
        }
    }

    fn batch_done(&mut self) -> Result<()> {
        let batch = std::mem::take(&mut self.batch);
        for e in &batch {
            self.log(e);
        }
        self.batch = batch;
        self.batch.clear();
        Ok(())
    }
}
