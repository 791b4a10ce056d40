//! # momac-dora-peer
//!
//! momac's vision → control pipeline as a dora-rs 1.1 dataflow (`dataflow.yml`), for the
//! benchmark that compares momac with the frameworks a user would pick instead. One node
//! binary per stage, each driving the same momac library, with the same configuration, as
//! momac's own process does per message:
//!
//! `source` (pre-rendered stereo frames, `momac-peer-frames`) → `segment`
//! (`momac-segment`'s `StereoSegmenter`, stereo-checked by `momac-triangulate`) →
//! `triangulate` (`momac-triangulate`'s `Triangulate`) → `control` (`momac-control`'s
//! `Controller`, the estimate predicted to now) → `sink` (end-to-end latency capture → control
//! in an HDR histogram). The runner `momac-dora-bench` starts dora, runs the dataflow and
//! prints one JSON line.
//!
//! On the wire: a frame is one Arrow `UInt8` array, the `StereoFrameHeader`'s bytes then both
//! images (dora moves a message of 4 KB or more through shared memory, written in place by
//! `send_output_raw`); the small messages (`BlobPair`, `TargetEstimate`, `ActuatorCommand`)
//! are the bytes of their `#[repr(C)]` momac struct, the same way.
//!
//! Each node reads its settings from its environment (dora's nodes inherit the daemon's, or
//! `dora run`'s): `MOMAC_CONFIG_DIR` (default: this repository's `config/`), and for the
//! runner's figures `MOMAC_DORA_OUT`, a folder where each node writes its report when it
//! stops.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use dora_node_api::dora_core::config::DataId;
use dora_node_api::{DoraArray, DoraNode, MetadataParameters};
use momac_types::config::{Config, ConfigPaths};
use momac_types::msg::{Message, StereoFrameHeader};
use serde::{Deserialize, Serialize};

pub use momac_peer_frames::{Rate, bytes_of, monotonic_ns, read_message};

/// Bytes of the frame header that precedes the pixels in a frame message.
pub const FRAME_HEADER_LEN: usize = size_of::<StereoFrameHeader>();

/// The folder of momac's configuration files.
pub fn config_dir() -> PathBuf {
    std::env::var_os("MOMAC_CONFIG_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| momac_peer_frames::repo_root().join("config"))
}

/// momac's pipeline configuration (robot, rig, controller, timing), loaded and checked as
/// momac's processes load it.
pub fn load_config() -> Result<Config> {
    let dir = config_dir();
    Config::load(&ConfigPaths::in_dir(&dir)).with_context(|| format!("{}", dir.display()))
}

/// The bytes of an input: every message of this dataflow is one Arrow `UInt8` array.
pub fn input_bytes(data: &DoraArray) -> Result<&[u8]> {
    <&[u8]>::try_from(data).map_err(|e| anyhow::anyhow!("expected a UInt8 array: {e}"))
}

/// A momac message from an input's bytes.
pub fn input_message<M: Message>(data: &DoraArray) -> Result<M> {
    let bytes = input_bytes(data)?;
    match read_message(bytes) {
        Some(m) => Ok(m),
        None => bail!(
            "{} bytes where a {} of {} bytes was expected",
            bytes.len(),
            std::any::type_name::<M>(),
            size_of::<M>()
        ),
    }
}

/// Sends `message` on `output` as its bytes.
pub fn send_message<M: Message>(node: &mut DoraNode, output: &DataId, message: &M) -> Result<()> {
    let bytes = bytes_of(message);
    node.send_output_raw(
        output.clone(),
        MetadataParameters::default(),
        bytes.len(),
        |out| out.copy_from_slice(bytes),
    )
    .map_err(|e| anyhow::anyhow!("send {output}: {e}"))
}

/// A frame message's header and pixels; an error unless the length matches the header.
pub fn split_frame(bytes: &[u8]) -> Result<(StereoFrameHeader, &[u8])> {
    if bytes.len() < FRAME_HEADER_LEN {
        bail!("a frame message of {} bytes has no header", bytes.len());
    }
    let (head, payload) = bytes.split_at(FRAME_HEADER_LEN);
    let header: StereoFrameHeader = read_message(head).context("frame header")?;
    if payload.len() != header.payload_len() {
        bail!(
            "frame {}: {} bytes of pixels, the header says {}",
            header.sequence(),
            payload.len(),
            header.payload_len()
        );
    }
    Ok((header, payload))
}

/// What the source did, written when it stops.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct SourceReport {
    /// Frames sent.
    pub frames_emitted: u64,
    /// `--rate max`: frames sent because segment had not answered within the stall time.
    pub stalls: u64,
    /// Paced: frame slots skipped because the source was late by more than a period.
    pub missed_slots: u64,
    /// Time to render the frame set at start, ms.
    pub render_ms: f64,
    /// `CLOCK_MONOTONIC` of the first frame sent, ns.
    pub first_frame_ns: u64,
    /// How long sending the first frame took, ms (dora and zenoh set up on first use).
    pub first_send_ms: f64,
}

/// What a stage node received, written when it stops (`<node>.json`).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct StageReport {
    /// Messages received.
    pub received: u64,
    /// Frames never received: gaps in the frame sequence numbers of its input (dora dropped
    /// them at this node's input, or upstream dropped or refused them).
    pub skipped: u64,
    /// Messages the stage refused.
    pub errors: u64,
    #[serde(skip)]
    last_seq: Option<u64>,
}

impl StageReport {
    /// A message of frame `frame_seq` arrived.
    pub fn observe(&mut self, frame_seq: u64) {
        self.received += 1;
        if let Some(last) = self.last_seq {
            self.skipped += frame_seq.saturating_sub(last + 1);
        }
        self.last_seq = Some(self.last_seq.map_or(frame_seq, |l| l.max(frame_seq)));
    }
}

/// What the sink measured, written when it stops.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct SinkReport {
    /// Commands received.
    pub commands: u64,
    /// Frames that produced a command (the first command of each frame).
    pub frames_with_command: u64,
    /// The newest frame that produced a command: the frames up to it that produced none were
    /// lost on the way (those sent after it were still in flight when the run stopped).
    pub last_frame_seq: u64,
    /// `CLOCK_MONOTONIC` of the first command, ns (0: none).
    pub first_command_ns: u64,
    /// `CLOCK_MONOTONIC` of the last command, ns.
    pub last_command_ns: u64,
    /// Longest time between two commands, ns.
    pub longest_gap_ns: u64,
    /// When that gap ended, ns.
    pub longest_gap_end_ns: u64,
    /// End to end per frame, capture → control stamp, µs: p50, p99, p99.9, max, mean.
    pub e2e_us: Percentiles,
    /// The same frames' hops, µs: capture → segment, segment → triangulate, triangulate →
    /// control (each stage's stamp minus the previous stage's: transport plus the stage's work).
    pub hops_us: [Percentiles; 3],
}

/// Every command the sink received, in order, written when it stops (`sink-timeline.json`):
/// when it arrived, and the frame it derives from. The runner reads a fault's effect from it.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct SinkTimeline {
    /// `CLOCK_MONOTONIC` arrival of each command, ns.
    pub received_ns: Vec<u64>,
    /// Its frame's capture stamp, ns (0: none).
    pub capture_ns: Vec<u64>,
    /// Its frame's sequence number.
    pub frame_seq: Vec<u64>,
}

/// Percentiles of a latency histogram, µs.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
    /// Mean.
    pub mean: f64,
}

impl Percentiles {
    /// The percentiles of `h`, a histogram of ns.
    pub fn of_ns(h: &hdrhistogram::Histogram<u64>) -> Self {
        let us = |ns: u64| ns as f64 / 1e3;
        Self {
            count: h.len(),
            p50: us(h.value_at_quantile(0.5)),
            p99: us(h.value_at_quantile(0.99)),
            p999: us(h.value_at_quantile(0.999)),
            max: us(h.max()),
            mean: h.mean() / 1e3,
        }
    }
}

/// The folder the nodes write their reports to, if the runner set one.
pub fn out_dir() -> Option<PathBuf> {
    std::env::var_os("MOMAC_DORA_OUT").map(PathBuf::from)
}

/// Writes `report` as `<MOMAC_DORA_OUT>/<node>.json` (nothing without `MOMAC_DORA_OUT`). A
/// restarted node overwrites its predecessor's: the file is the last instance's.
pub fn write_report<T: Serialize>(node: &str, report: &T) -> Result<()> {
    let Some(dir) = out_dir() else {
        return Ok(());
    };
    let path = dir.join(format!("{node}.json"));
    write_json(&path, report)
}

/// Writes `value` as JSON at `path` (through a temporary file, so a reader never sees half).
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_vec(value)?)
        .with_context(|| format!("{}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("{}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_in_the_frame_numbers_count_as_skipped() {
        let mut r = StageReport::default();
        for seq in [1, 2, 5, 6, 6, 9] {
            r.observe(seq);
        }
        assert_eq!((r.received, r.skipped), (6, 4));
    }

    #[test]
    fn a_frame_message_splits_into_its_header_and_pixels() {
        let header = StereoFrameHeader::mono8(7, 123, 4, 2);
        let mut msg = bytes_of(&header).to_vec();
        msg.extend_from_slice(&[9u8; 16]);
        let (h, px) = split_frame(&msg).unwrap();
        assert_eq!((h.sequence(), px.len()), (7, 16));
        msg.pop();
        assert!(
            split_frame(&msg)
                .unwrap_err()
                .to_string()
                .contains("15 bytes")
        );
        assert!(split_frame(&[0u8; 3]).is_err());
    }
}
