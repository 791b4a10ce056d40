//! `momac replay --check FILE`: re-runs the vision stages on a recording's frames
//! and diffs what they compute against what was recorded, bit for bit.
//!
//! Live, segment skips a frame when a newer one arrives before it is done, and triangulate
//! steps its velocity filter on every blob pair segment published, in order. The check does
//! exactly that: it takes the frames that have a `/vision/blobs` message (the ones segment
//! processed), in recorded order, runs them through the same segmenter the segment process
//! builds from `controller.toml` (threshold, minimum area, selection, tracking gate; rebuilt
//! when the frame size changes, as live), and feeds each blob pair to
//! [`momac_triangulate::Triangulate`] built from the same rig and controller configuration.
//! Each recomputed blob pair is compared with the recorded one and each recomputed estimate
//! with the recorded estimate of the same `frame_seq`: every geometric field and flag, bit for
//! bit (floats by their bits, so `-0.0 ≠ 0.0` and one ulp is a difference).
//!
//! A frame segment processed but whose images the recorder missed cannot be re-segmented; its
//! recorded blob pair is fed to triangulate instead (so the filter sees the same sequence) and
//! the frame is counted in [`CheckReport::frames_without_images`].
//!
//! The recording's floats read back bit for bit (`momac_recording_schema::json`), and triangulate uses
//! only capture-time differences, so with the run's configuration the check finds every
//! estimate identical; any difference is a change in the vision code, its configuration, or
//! its determinism.
//!
//! A run tuned while running is checked as it ran: every `/config/status` an owner accepted
//! for a key of segment or triangulate ([`momac_types::config::tunable`]) is applied to that
//! stage's own copy of the controller file's text ([`CheckOptions::controller_text`]) with the
//! same check, and the stage is retuned as live ([`StereoSegmenter::retune`],
//! [`Triangulate::retune`]) before the first frame at or after its `applied_from_frame_seq`
//! (live, the owner applied it from the first frame it had not processed yet).
//!
//! ```no_run
//! use momac_offline::replay_check::{CheckOptions, check};
//! use momac_types::config::{Config, ConfigPaths};
//!
//! // The run's configuration, with controller.toml's text for the updates made while running.
//! let opts = CheckOptions::load(&ConfigPaths::in_dir("config"))?;
//! let report = check(std::path::Path::new("runs/latest"), &opts)?;
//! println!("{report}");
//! std::process::exit(if report.is_identical() { 0 } else { 1 });
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::collections::{HashMap, HashSet, VecDeque};
use std::fmt;
use std::path::{Path, PathBuf};

use momac_recording_file::frames::{FrameRead, ImageSide, MessageRef, RecordedFrame};
use momac_recording_file::{RecordingError, Session};

use crate::progress::{Progress, Unit, message_total};
use momac_recording_schema::foxglove_msgs::decode_raw_image;
use momac_recording_schema::json::{
    BlobPairJson, CameraBlobJson, ConfigStatusJson, StereoFrameJson, TargetEstimateJson, Xyz,
};
use momac_recording_schema::topics;
use momac_segment::StereoSegmenter;
use momac_triangulate::Triangulate;
use momac_types::config::tunable::{Owner, apply_update, tunable};
use momac_types::config::{Config, ConfigError, ConfigPaths, ControllerConfig, SegmentConfig};
use momac_types::msg::{BlobPair, Encoding, StereoFrameHeader, Trace};

#[cfg(test)]
mod tests;

/// How many differences a [`CheckReport`] lists (all are counted).
pub const MAX_LISTED: usize = 10;

/// What the check runs with.
#[derive(Debug, Clone)]
pub struct CheckOptions {
    /// The configuration of the run (rig, `controller.toml`'s segment, triangulation and
    /// prediction settings): the same as live, or the check reports the differences it makes.
    pub config: Config,
    /// The text of the run's `controller.toml` (the file `config.controller` was loaded
    /// from): the updates accepted while running are applied to it. `None`: a recording with
    /// such updates cannot be checked ([`CheckError::Tuning`]).
    pub controller_text: Option<String>,
}

impl CheckOptions {
    /// The configuration in `paths`, with the controller file's text.
    ///
    /// # Errors
    ///
    /// The files do not load ([`Config::load`]).
    pub fn load(paths: &ConfigPaths) -> Result<Self, ConfigError> {
        let config = Config::load(paths)?;
        let text = std::fs::read_to_string(&paths.controller)
            .map_err(|e| ConfigError::whole_file(&paths.controller, format!("cannot read: {e}")))?;
        Ok(Self {
            config,
            controller_text: Some(text),
        })
    }
}

/// One field that differs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldDifference {
    /// The field (`point_arm_mm.y`, `left.m00`, `flags.bits`, …).
    pub field: String,
    /// Its recorded value (floats in their shortest round-trip form).
    pub recorded: String,
    /// Its recomputed value.
    pub recomputed: String,
}

/// A recomputed message that is not the recorded one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Difference {
    /// The frame.
    pub frame_seq: u64,
    /// The message's topic (`/vision/blobs` or `/vision/estimate`).
    pub topic: &'static str,
    /// The fields that differ.
    pub fields: Vec<FieldDifference>,
}

/// What the check found.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckReport {
    /// The recording checked.
    pub recording: PathBuf,
    /// Frames in the recording with both images.
    pub recorded_frames: u64,
    /// Frames re-run through segment (those segment processed live).
    pub frames: u64,
    /// Frames segment processed live whose images are not in the recording: their recorded
    /// blob pairs went to triangulate.
    pub frames_without_images: u64,
    /// Blob pairs compared.
    pub blobs_compared: u64,
    /// Blob pairs bit-identical to the recorded ones.
    pub blobs_identical: u64,
    /// Estimates compared.
    pub compared: u64,
    /// Estimates bit-identical to the recorded ones.
    pub identical: u64,
    /// The first [`MAX_LISTED`] differences, blob pairs and estimates, in frame order.
    pub differing: Vec<Difference>,
    /// Messages that differ, listed or not.
    pub differing_total: u64,
    /// Recorded estimates with no recomputed one, and recomputed ones with no recorded one.
    pub missing: u64,
    /// The largest difference of a position coordinate (`point_left_mm`, `point_arm_mm`), mm.
    pub max_abs_diff_mm: f64,
    /// The updates accepted while running that were applied, in the order applied.
    pub applied_updates: Vec<ConfigStatusJson>,
    /// The recorder stored featureless image blocks at or below this grey level as their
    /// mean (`momac.images`); `None`: every pixel exact, or a recording that does not say.
    pub images_flattened_at_most_grey: Option<u8>,
    /// The segmentation threshold the check started with.
    pub threshold_checked: u8,
}

impl CheckReport {
    /// The recording's images were flattened above the threshold the check segments at:
    /// pixels between the two are not the camera's.
    pub fn flattened_above_the_threshold(&self) -> Option<u8> {
        self.images_flattened_at_most_grey
            .filter(|&floor| floor > self.threshold_checked)
    }

    /// Something was compared, and everything recomputed is what was recorded.
    pub fn is_identical(&self) -> bool {
        self.compared > 0
            && self.identical == self.compared
            && self.blobs_identical == self.blobs_compared
            && self.differing_total == 0
            && self.missing == 0
    }

    fn push(&mut self, frame_seq: u64, topic: &'static str, fields: Vec<FieldDifference>) {
        self.differing_total += 1;
        if self.differing.len() < MAX_LISTED {
            self.differing.push(Difference {
                frame_seq,
                topic,
                fields,
            });
        }
    }
}

impl fmt::Display for CheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let verdict = if self.is_identical() {
            "IDENTICAL: every recomputed blob pair and estimate is the recorded one, bit for bit"
        } else if self.compared == 0 {
            "NOTHING COMPARED: no recorded estimate of a processed frame"
        } else {
            "DIFFERENT: the vision stages do not reproduce the recording"
        };
        writeln!(f, "replay check of {}", self.recording.display())?;
        writeln!(f, "  {verdict}")?;
        writeln!(
            f,
            "  frames re-run:  {} of {} recorded (the ones segment processed live)",
            self.frames, self.recorded_frames
        )?;
        if self.frames_without_images > 0 {
            writeln!(
                f,
                "                  + {} processed live without images in the recording (their recorded blobs fed triangulate)",
                self.frames_without_images
            )?;
        }
        writeln!(
            f,
            "  blob pairs:     {} compared, {} identical",
            self.blobs_compared, self.blobs_identical
        )?;
        writeln!(
            f,
            "  estimates:      {} compared, {} identical, {} missing",
            self.compared, self.identical, self.missing
        )?;
        if !self.is_identical()
            && let Some(floor) = self.flattened_above_the_threshold()
        {
            writeln!(
                f,
                "  note: the recorder stored featureless image blocks at or below grey {floor} as their mean (momac.images); segmenting at {} sees pixels the live run never had: check at the run's threshold, or record with --flatten-grey 0",
                self.threshold_checked
            )?;
        }
        if !self.applied_updates.is_empty() {
            let list: Vec<String> = self
                .applied_updates
                .iter()
                .map(|u| {
                    format!(
                        "{} = {} from frame {}",
                        u.key, u.value, u.applied_from_frame_seq
                    )
                })
                .collect();
            writeln!(
                f,
                "  tuned while running, applied as live: {}",
                list.join(", ")
            )?;
        }
        if self.max_abs_diff_mm == 0.0 {
            writeln!(f, "  largest position difference: 0 mm")?;
        } else {
            writeln!(
                f,
                "  largest position difference: {:.3e} mm",
                self.max_abs_diff_mm
            )?;
        }
        if self.differing_total > 0 {
            writeln!(
                f,
                "  {} {}{}:",
                self.differing_total,
                if self.differing_total == 1 {
                    "message differs"
                } else {
                    "messages differ"
                },
                if self.differing_total > self.differing.len() as u64 {
                    format!(", the first {}", self.differing.len())
                } else {
                    String::new()
                }
            )?;
            for d in &self.differing {
                writeln!(f, "    frame {} {}:", d.frame_seq, d.topic)?;
                for x in &d.fields {
                    writeln!(
                        f,
                        "      {:<24} recorded {:<24} recomputed {}",
                        x.field, x.recorded, x.recomputed
                    )?;
                }
            }
        }
        Ok(())
    }
}

/// Why the check could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CheckError {
    /// The recording cannot be opened or read.
    #[error("replay check: {0}")]
    Recording(#[from] RecordingError),
    /// A message cannot be decoded.
    #[error("replay check: {}: {topic} message {index}: {message}", file.display())]
    BadMessage {
        /// The file.
        file: PathBuf,
        /// The message's topic.
        topic: &'static str,
        /// Its index among the file's messages, from 0.
        index: u64,
        /// What is wrong.
        message: String,
    },
    /// The configuration cannot build triangulate.
    #[error("replay check: {0}")]
    Triangulate(#[from] momac_triangulate::ConfigError),
    /// The configuration cannot build a segmenter for the recorded frames.
    #[error("replay check: segment for frame {frame_seq}: {message}")]
    Segment {
        /// The frame.
        frame_seq: u64,
        /// Why.
        message: String,
    },
    /// An update accepted while running cannot be applied: no controller text to apply it
    /// to, a key this build cannot tune, or a value the configuration refuses.
    #[error("replay check: {0}")]
    Tuning(String),
    /// The recording holds nothing to check.
    #[error("replay check: {}: {why}", path.display())]
    Nothing {
        /// The recording.
        path: PathBuf,
        /// What it lacks.
        why: String,
    },
}

/// Re-runs segment and triangulate on the frames of `recording` (a `.mcap` file or a session
/// folder) that segment processed live, and compares what they compute with what was
/// recorded (see the module docs).
///
/// # Errors
///
/// [`CheckError`]: an unreadable recording, a message that cannot be decoded (naming file,
/// topic and message index), a configuration the stages refuse, a recording without frame
/// headers or blob pairs.
pub fn check(recording: &Path, opts: &CheckOptions) -> Result<CheckReport, CheckError> {
    check_with_progress(recording, opts, &mut Progress::hidden())
}

/// The grey level at or below which the recorder flattened featureless image blocks, from
/// the recording's `momac.images` metadata (`None`: every pixel exact, or not said).
fn flatten_floor(session: &Session) -> Result<Option<u8>, CheckError> {
    let metadata = session.metadata()?;
    let images = metadata
        .iter()
        .find(|(name, _)| name == topics::METADATA_IMAGES)
        .map(|(_, m)| m);
    let field = |key: &str| {
        images
            .and_then(|m| m.get(key))
            .and_then(|v| v.parse::<u8>().ok())
    };
    Ok(match field("flatten_max_range_grey") {
        Some(range) if range > 0 => field("flatten_at_most_grey"),
        _ => None,
    })
}

/// [`check`] advancing `progress` by the messages read (each is read twice: once for the
/// recorded results, once for the frames).
///
/// # Errors
///
/// As [`check`].
pub fn check_with_progress(
    recording: &Path,
    opts: &CheckOptions,
    progress: &mut Progress,
) -> Result<CheckReport, CheckError> {
    let session = Session::open(recording)?;
    progress.begin(2 * message_total(&session), Unit::Messages);
    let recorded = read_results(&session, progress)?;
    if recorded.blobs.is_empty() {
        return Err(CheckError::Nothing {
            path: recording.to_owned(),
            why: format!(
                "no `{}` messages: segment processed nothing while it was recorded",
                topics::BLOBS.name
            ),
        });
    }
    let triangulate = Triangulate::new(
        opts.config.rig.clone(),
        &opts.config.controller,
        opts.config.robot.mount(),
    )?;
    let tuned = |owner: Owner| -> Result<Retuning, CheckError> {
        let pending: VecDeque<_> = recorded.updates[&owner].iter().cloned().collect();
        let text = match (&opts.controller_text, pending.front()) {
            (Some(text), _) => text.clone(),
            (None, None) => String::new(),
            (None, Some(u)) => {
                return Err(CheckError::Tuning(format!(
                    "{}: {owner} accepted `{} = {}` while running: the check needs the run's controller.toml text to apply it",
                    recording.display(),
                    u.key,
                    u.value
                )));
            }
        };
        Ok(Retuning { text, pending })
    };
    let (segment_tuning, triangulate_tuning) = (tuned(Owner::Segment)?, tuned(Owner::Triangulate)?);
    let mut rerun = Rerun {
        config: opts.config.clone(),
        segment_tuning,
        triangulate_tuning,
        segment_config: opts.config.controller.segment,
        segmenter: None,
        triangulate,
        next_blob: 0,
        payload: Vec::new(),
        compared_estimates: HashSet::new(),
        report: CheckReport {
            recording: recording.to_owned(),
            recorded_frames: 0,
            frames: 0,
            frames_without_images: 0,
            blobs_compared: 0,
            blobs_identical: 0,
            compared: 0,
            identical: 0,
            differing: Vec::new(),
            differing_total: 0,
            missing: 0,
            max_abs_diff_mm: 0.0,
            applied_updates: Vec::new(),
            images_flattened_at_most_grey: flatten_floor(&session)?,
            threshold_checked: opts.config.controller.segment.threshold(),
        },
        recorded,
    };
    let mut headers = 0u64;
    for frame in session.frames(topics::FRAME, FrameReader { progress }) {
        headers += 1;
        if let RecordedFrame::Complete {
            header: (header, file),
            left,
            right,
        } = frame?
        {
            rerun.recorded_frame();
            rerun.frame(&header, &left, &right, session.files()[file].path())?;
        }
    }
    if headers == 0 {
        return Err(CheckError::Nothing {
            path: recording.to_owned(),
            why: format!("no `{}` messages", topics::STEREO_FRAME.name),
        });
    }
    rerun.catch_up(rerun.recorded.blobs.len())?;
    let mut report = rerun.report;
    report.missing += rerun
        .recorded
        .estimates
        .keys()
        .filter(|seq| !rerun.compared_estimates.contains(seq))
        .count() as u64;
    Ok(report)
}

/// The recorded results of the vision stages.
#[derive(Debug)]
struct Recorded {
    /// Every recorded blob pair, in recorded order (the order triangulate received them).
    blobs: Vec<BlobPairJson>,
    /// Where each frame's blob pair is in `blobs` (the first, if repeated).
    blob_of: HashMap<u64, usize>,
    /// Every recorded estimate by frame (the first, if repeated).
    estimates: HashMap<u64, TargetEstimateJson>,
    /// The updates segment and triangulate accepted while running, each in recorded order.
    updates: HashMap<Owner, Vec<ConfigStatusJson>>,
}

impl Default for Recorded {
    fn default() -> Self {
        Self {
            blobs: Vec::new(),
            blob_of: HashMap::new(),
            estimates: HashMap::new(),
            updates: [Owner::Segment, Owner::Triangulate]
                .into_iter()
                .map(|o| (o, Vec::new()))
                .collect(),
        }
    }
}

/// A stage's own copy of the controller file's text and the updates still to apply to it.
struct Retuning {
    text: String,
    pending: VecDeque<ConfigStatusJson>,
}

impl Retuning {
    /// Applies every update due by frame `seq` (accepted live from that frame or an earlier
    /// one) with the owners' check; the configuration they lead to, if any was due.
    fn due(
        &mut self,
        config: &Config,
        seq: u64,
        applied: &mut Vec<ConfigStatusJson>,
    ) -> Result<Option<ControllerConfig>, CheckError> {
        let mut tuned = None;
        while let Some(u) = self
            .pending
            .front()
            .filter(|u| u.applied_from_frame_seq <= seq)
        {
            let (text, controller) =
                apply_update(config, &self.text, &u.key, &u.value).map_err(|reason| {
                    CheckError::Tuning(format!(
                        "`{} = {}`, accepted by {} from frame {}, is refused with this configuration: {reason}",
                        u.key, u.value, u.owner, u.applied_from_frame_seq
                    ))
                })?;
            self.text = text;
            tuned = Some(controller);
            applied.extend(self.pending.pop_front());
        }
        Ok(tuned)
    }
}

/// First pass: the recorded blob pairs and estimates.
fn read_results(session: &Session, progress: &mut Progress) -> Result<Recorded, CheckError> {
    let mut out = Recorded::default();
    for file in session.files() {
        let path = file.path();
        let mut index = 0u64;
        let mut failure: Option<CheckError> = None;
        let walked = file.for_each_message(|m| {
            progress.add(1);
            let i = index;
            index += 1;
            let bad = |topic: &'static str, e: serde_json::Error| CheckError::BadMessage {
                file: path.to_owned(),
                topic,
                index: i,
                message: format!("JSON: {e}"),
            };
            let result = if m.topic == topics::BLOBS.name {
                serde_json::from_slice::<BlobPairJson>(m.data)
                    .map(|b| {
                        out.blob_of
                            .entry(b.trace.frame_seq)
                            .or_insert(out.blobs.len());
                        out.blobs.push(b);
                    })
                    .map_err(|e| bad(topics::BLOBS.name, e))
            } else if m.topic == topics::CONFIG_STATUS.name {
                serde_json::from_slice::<ConfigStatusJson>(m.data)
                    .map_err(|e| bad(topics::CONFIG_STATUS.name, e))
                    .and_then(|s| {
                        if !s.accepted {
                            return Ok(());
                        }
                        let Some(t) = tunable(&s.key) else {
                            return Err(CheckError::Tuning(format!(
                                "{}: {} accepted `{} = {}` while running, a key this build cannot tune",
                                path.display(),
                                s.owner,
                                s.key,
                                s.value
                            )));
                        };
                        if let Some(list) = out.updates.get_mut(&t.owner) {
                            list.push(s);
                        }
                        Ok(())
                    })
            } else if m.topic == topics::ESTIMATE.name {
                serde_json::from_slice::<TargetEstimateJson>(m.data)
                    .map(|e| {
                        out.estimates.entry(e.trace.frame_seq).or_insert(e);
                    })
                    .map_err(|e| bad(topics::ESTIMATE.name, e))
            } else {
                Ok(())
            };
            result.map_err(|e| {
                let stop = RecordingError::BadMessage {
                    path: path.to_owned(),
                    topic: m.topic.to_owned(),
                    index: i,
                    reason: e.to_string(),
                };
                failure = Some(e);
                stop
            })
        });
        if let Some(e) = failure {
            return Err(e);
        }
        walked?;
    }
    Ok(out)
}

/// An image waiting for its header: its pixels and where it was.
struct Image {
    data: Vec<u8>,
    width: u32,
    height: u32,
    step: u32,
    encoding: String,
    index: u64,
}

fn bad_message(m: &MessageRef<'_>, topic: &'static str, message: String) -> CheckError {
    CheckError::BadMessage {
        file: m.path.to_owned(),
        topic,
        index: m.index,
        message,
    }
}

/// Second pass: what a frame's messages become, for [`Session::frames`] to pair (the pixels
/// copied: segment takes both images as one payload); every message read advances the
/// progress line.
struct FrameReader<'p> {
    progress: &'p mut Progress,
}

impl FrameRead for FrameReader<'_> {
    type Image = Image;
    /// The header, and which file of the session its message is in.
    type Header = (StereoFrameHeader, usize);
    type Error = CheckError;

    fn image(&mut self, side: ImageSide, m: &MessageRef<'_>) -> Result<Image, CheckError> {
        self.progress.add(1);
        let topic = match side {
            ImageSide::Left => topics::LEFT_IMAGE.name,
            ImageSide::Right => topics::RIGHT_IMAGE.name,
        };
        let img = decode_raw_image(m.data)
            .map_err(|e| bad_message(m, topic, format!("protobuf: {e}")))?;
        Ok(Image {
            data: img.data.to_vec(),
            width: img.width,
            height: img.height,
            step: img.step,
            encoding: img.encoding,
            index: m.index,
        })
    }

    fn header(&mut self, m: &MessageRef<'_>) -> Result<(StereoFrameHeader, usize), CheckError> {
        self.progress.add(1);
        let j: StereoFrameJson = serde_json::from_slice(m.data)
            .map_err(|e| bad_message(m, topics::STEREO_FRAME.name, format!("JSON: {e}")))?;
        Ok((StereoFrameHeader::from(&j), m.file))
    }

    fn other(&mut self, _m: &MessageRef<'_>) -> Result<(), CheckError> {
        self.progress.add(1);
        Ok(())
    }
}

/// The stages, re-run, and what they found so far.
struct Rerun {
    /// The run's configuration (the other files, for the updates' cross-file checks).
    config: Config,
    /// segment's updates made while running.
    segment_tuning: Retuning,
    /// triangulate's.
    triangulate_tuning: Retuning,
    segment_config: SegmentConfig,
    segmenter: Option<StereoSegmenter>,
    triangulate: Triangulate,
    recorded: Recorded,
    /// The next recorded blob pair triangulate has not stepped on.
    next_blob: usize,
    /// Both images of the frame being segmented.
    payload: Vec<u8>,
    /// The frames whose recorded estimate was compared.
    compared_estimates: HashSet<u64>,
    report: CheckReport,
}

impl Rerun {
    fn recorded_frame(&mut self) {
        self.report.recorded_frames += 1;
    }

    /// One recorded frame with both images.
    fn frame(
        &mut self,
        header: &StereoFrameHeader,
        left: &Image,
        right: &Image,
        file: &Path,
    ) -> Result<(), CheckError> {
        let seq = header.sequence();
        let Some(&k) = self.recorded.blob_of.get(&seq) else {
            return Ok(()); // segment skipped it live
        };
        if k < self.next_blob {
            return Ok(()); // a repeated frame: triangulate has had its blobs
        }
        self.catch_up(k)?;
        self.next_blob = k + 1;
        self.report.frames += 1;
        // As live: segment applied an update between two frames, from the next it segmented.
        if let Some(c) =
            self.segment_tuning
                .due(&self.config, seq, &mut self.report.applied_updates)?
        {
            self.segment_config = c.segment;
            if let Some(s) = self.segmenter.as_mut() {
                s.retune(&c.segment);
            }
        }

        for (topic, img) in [
            (topics::LEFT_IMAGE.name, left),
            (topics::RIGHT_IMAGE.name, right),
        ] {
            let fits = img.encoding == "mono8"
                && (img.width, img.height, img.step)
                    == (header.width_px, header.height_px, header.stride_bytes)
                && img.data.len() == header.image_len();
            if !fits {
                return Err(CheckError::BadMessage {
                    file: file.to_owned(),
                    topic,
                    index: img.index,
                    message: format!(
                        "frame {seq}: a {} image {}x{} step {} with {} bytes, its header says mono8 {}x{} stride {}",
                        img.encoding,
                        img.width,
                        img.height,
                        img.step,
                        img.data.len(),
                        header.width_px,
                        header.height_px,
                        header.stride_bytes
                    ),
                });
            }
        }
        if header.encoding() != Some(Encoding::Mono8) {
            return Err(CheckError::Segment {
                frame_seq: seq,
                message: format!("encoding code {}, segment needs mono8", header.encoding),
            });
        }
        let fits = |s: &StereoSegmenter| {
            let l = s.left();
            (l.width_px(), l.height_px(), l.stride_bytes())
                == (header.width_px, header.height_px, header.stride_bytes)
        };
        if !self.segmenter.as_ref().is_some_and(fits) {
            self.segmenter = Some(
                StereoSegmenter::configured(&self.segment_config, header).map_err(|e| {
                    CheckError::Segment {
                        frame_seq: seq,
                        message: e.to_string(),
                    }
                })?,
            );
        }
        let Some(segmenter) = self.segmenter.as_mut() else {
            return Ok(());
        };
        self.payload.clear();
        self.payload.extend_from_slice(&left.data);
        self.payload.extend_from_slice(&right.data);
        let recorded = self.recorded.blobs[k];
        let check = &self.triangulate;
        let pair = match segmenter
            .step_checked(header, &self.payload, |l, r| check.pair_is_plausible(l, r))
        {
            Ok(mut pair) => {
                // Live, triangulate got segment's pair with `Stage::Segment` stamped: the
                // recorded trace is that one.
                pair.trace = Trace::from(&recorded.trace);
                self.compare_blobs(&recorded, &pair);
                pair
            }
            Err(e) => {
                self.report.blobs_compared += 1;
                self.report.push(
                    seq,
                    topics::BLOBS.name,
                    vec![FieldDifference {
                        field: "segment".into(),
                        recorded: "a blob pair".into(),
                        recomputed: format!("error: {e}"),
                    }],
                );
                BlobPair::from(&recorded)
            }
        };
        self.triangulate_pair(&pair)
    }

    /// Steps triangulate on the recorded blob pairs before `k` it has not had (frames
    /// processed live whose images are not in the recording).
    fn catch_up(&mut self, k: usize) -> Result<(), CheckError> {
        while self.next_blob < k {
            let pair = BlobPair::from(&self.recorded.blobs[self.next_blob]);
            self.next_blob += 1;
            self.report.frames_without_images += 1;
            self.triangulate_pair(&pair)?;
        }
        Ok(())
    }

    fn triangulate_pair(&mut self, pair: &BlobPair) -> Result<(), CheckError> {
        // As live: triangulate applied an update between two pairs, from the next one.
        if let Some(c) = self.triangulate_tuning.due(
            &self.config,
            pair.trace.frame_seq,
            &mut self.report.applied_updates,
        )? {
            self.triangulate.retune(&c);
        }
        let estimate = TargetEstimateJson::from(&self.triangulate.step(pair));
        let seq = estimate.trace.frame_seq;
        if !self.compared_estimates.insert(seq) {
            return Ok(()); // the recorded estimate of this frame was compared already
        }
        let Some(recorded) = self.recorded.estimates.get(&seq) else {
            self.report.missing += 1;
            return Ok(());
        };
        self.report.compared += 1;
        let mut d = Differ::default();
        estimate_fields(&mut d, recorded, &estimate);
        self.report.max_abs_diff_mm = self.report.max_abs_diff_mm.max(d.max_abs_mm);
        if d.fields.is_empty() {
            self.report.identical += 1;
        } else {
            self.report.push(seq, topics::ESTIMATE.name, d.fields);
        }
        Ok(())
    }

    fn compare_blobs(&mut self, recorded: &BlobPairJson, recomputed: &BlobPair) {
        self.report.blobs_compared += 1;
        let recomputed = BlobPairJson::from(recomputed);
        let mut d = Differ::default();
        blob_fields(&mut d, "left", &recorded.left, &recomputed.left);
        blob_fields(&mut d, "right", &recorded.right, &recomputed.right);
        if d.fields.is_empty() {
            self.report.blobs_identical += 1;
        } else {
            self.report
                .push(recorded.trace.frame_seq, topics::BLOBS.name, d.fields);
        }
    }
}

/// Collects the fields that differ.
#[derive(Default)]
struct Differ {
    fields: Vec<FieldDifference>,
    max_abs_mm: f64,
}

impl Differ {
    fn value<T: PartialEq + fmt::Debug>(
        &mut self,
        field: impl Into<String>,
        recorded: &T,
        recomputed: &T,
    ) {
        if recorded != recomputed {
            self.fields.push(FieldDifference {
                field: field.into(),
                recorded: format!("{recorded:?}"),
                recomputed: format!("{recomputed:?}"),
            });
        }
    }

    /// Floats by their bits: one ulp, or `-0.0` against `0.0`, is a difference.
    fn float(&mut self, field: impl Into<String>, recorded: f64, recomputed: f64) {
        if recorded.to_bits() != recomputed.to_bits() {
            self.fields.push(FieldDifference {
                field: field.into(),
                recorded: format!("{recorded:?}"),
                recomputed: format!("{recomputed:?}"),
            });
        }
    }

    fn xyz(&mut self, field: &str, recorded: &Xyz, recomputed: &Xyz, mm: bool) {
        for (axis, a, b) in [
            ("x", recorded.x, recomputed.x),
            ("y", recorded.y, recomputed.y),
            ("z", recorded.z, recomputed.z),
        ] {
            self.float(format!("{field}.{axis}"), a, b);
            let diff = (a - b).abs();
            if mm && diff.is_finite() {
                self.max_abs_mm = self.max_abs_mm.max(diff);
            }
        }
    }
}

fn estimate_fields(d: &mut Differ, r: &TargetEstimateJson, c: &TargetEstimateJson) {
    d.value("trace.frame_seq", &r.trace.frame_seq, &c.trace.frame_seq);
    d.value(
        "trace.stamps.capture_ns",
        &r.trace.stamps.capture_ns,
        &c.trace.stamps.capture_ns,
    );
    d.value("flags.bits", &r.flags.bits, &c.flags.bits);
    d.value("method", &r.method, &c.method);
    d.value("predictor", &r.predictor, &c.predictor);
    d.xyz("point_left_mm", &r.point_left_mm, &c.point_left_mm, true);
    d.xyz("point_arm_mm", &r.point_arm_mm, &c.point_arm_mm, true);
    d.xyz(
        "velocity_arm_mm_s",
        &r.velocity_arm_mm_s,
        &c.velocity_arm_mm_s,
        false,
    );
    d.float(
        "left_centroid_px.u",
        r.left_centroid_px[0],
        c.left_centroid_px[0],
    );
    d.float(
        "left_centroid_px.v",
        r.left_centroid_px[1],
        c.left_centroid_px[1],
    );
    d.float("orientation_rad", r.orientation_rad, c.orientation_rad);
    d.float("elongation", r.elongation, c.elongation);
    // The prediction horizon, not the instant: stamps move with the run.
    let horizon = |e: &TargetEstimateJson| {
        (e.predicted_to_ns != 0)
            .then(|| i128::from(e.predicted_to_ns) - i128::from(e.trace.stamps.capture_ns))
    };
    d.value("predicted_to_ns - capture_ns", &horizon(r), &horizon(c));
}

fn blob_fields(d: &mut Differ, side: &str, r: &CameraBlobJson, c: &CameraBlobJson) {
    d.value(format!("{side}.seen"), &r.seen, &c.seen);
    for (name, a, b) in [
        ("m00", r.m00, c.m00),
        ("m10", r.m10, c.m10),
        ("m01", r.m01, c.m01),
        ("m20", r.m20, c.m20),
        ("m11", r.m11, c.m11),
        ("m02", r.m02, c.m02),
        ("centroid_u_px", r.centroid_u_px, c.centroid_u_px),
        ("centroid_v_px", r.centroid_v_px, c.centroid_v_px),
        ("orientation_rad", r.orientation_rad, c.orientation_rad),
        ("major_axis_px", r.major_axis_px, c.major_axis_px),
        ("minor_axis_px", r.minor_axis_px, c.minor_axis_px),
    ] {
        d.float(format!("{side}.{name}"), a, b);
    }
}
