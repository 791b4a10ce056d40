//! Replay: the frames of a recording republished as if the cameras delivered them,
//! so segment, triangulate and control run on real recorded data.
//!
//! [`ReplaySource::open`] reads the recording once (a `.mcap` file or a session folder, through
//! [`momac_recording_file::Session`]) and builds the frame list: each `/stereo/frame` header paired
//! with the `/camera/left/image` and `/camera/right/image` messages the recorder wrote just
//! before it, every image checked to be the mono8 image of its header's size, and all frames of
//! the first frame's size. It keeps positions, not pixels: while replaying, the files stay
//! mapped and each image is decompressed by MCAP's reader into a buffer it reuses and copied
//! from there straight into the caller's buffers (the halves of the loaned shared-memory
//! sample), once.
//!
//! The choices ([`ReplayOptions`]):
//!
//! - **which part**: the frames captured between [`ReplayOptions::start_s`] and
//!   [`ReplayOptions::end_s`] seconds after the recording's first frame, once or
//!   ([`ReplayOptions::looped`]) over and over: each pass moves the sequence numbers and capture
//!   instants on by one pass's span, so downstream stages and the recorder see one long run
//!   without a repeated frame or time going back.
//!
//! - **which frames** ([`FrameSelection`]): all of them, or only those segment processed live
//!   (their `frame_seq` is on `/vision/blobs`). Segment skips a frame when a newer one arrives
//!   before it is done, so the live triangulate filtered velocity over the processed frames only;
//!   replaying exactly those (at a pace segment keeps up with) gives triangulate the same
//!   sequence of measurements, hence bit-identical estimates.
//! - **which stamps** ([`Stamps`]): the recorded `frame_seq` and capture instants shifted by one
//!   constant, so the first replayed frame is stamped "now" and every difference between capture
//!   instants is exactly the recorded one (triangulate's velocity filter only uses differences:
//!   its estimates are bit-identical); or each frame stamped at the instant it is republished,
//!   so the replay run's latency figures are its own.
//! - **what pace** ([`Rate`]): the original timing scaled by a factor (frame `k` is due
//!   `(capture_k − capture_0) / rate` after the first), or as fast as the pipeline takes them
//!   (`max`): the next frame once neither segment (its blob pair of the previous frame) nor
//!   the recorder (its progress, [`window`] frames behind at most) holds it back
//!   ([`StereoSource::progress`]), each only while present; a consumer that does not report
//!   within [`ReplayOptions::stall`] is not waited on until it reports again (a stall,
//!   counted).
//!
//! The pacing and stamping rules are [`ReplayPacing`]'s, fed with instants.
//! [`StereoSource::next_due_ns`] says when the next frame is due, for the capture process's
//! timer; [`StereoSource::next_into`] also waits for it when called early. At the end of the
//! recording (never, looped) `next_into` returns `Ok(None)`.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use momac_recording_file::Session;
use momac_recording_file::frames::MessageCursor;
use momac_types::msg::{FrameSource, StereoFrameHeader};

use crate::source::{
    CaptureInfo, FrameConsumer, FrameGeometry, Side, SourceError, SourceNeeds, StereoSource,
    monotonic_now_ns,
};

mod index;
pub mod pacing;

#[cfg(test)]
mod tests;

use index::{ImageRef, Index};
pub use pacing::{ReplayPacing, window};

/// How fast frames are republished.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    /// The recorded timing scaled: 1 the original pace, 2 twice as fast, 0.5 half as fast.
    Factor(f64),
    /// As fast as the pipeline takes them: the next frame when segment answered the previous
    /// one and the recorder is at most [`window`] frames behind (or after the stall timeout).
    Max,
}

impl Default for Rate {
    fn default() -> Self {
        Rate::Factor(1.0)
    }
}

impl FromStr for Rate {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.eq_ignore_ascii_case("max") {
            return Ok(Rate::Max);
        }
        match s.parse::<f64>() {
            Ok(r) if r.is_finite() && r > 0.0 => Ok(Rate::Factor(r)),
            _ => Err(format!(
                "`{s}`: a rate is `max` or a positive factor of the recorded pace (1, 0.5, 2)"
            )),
        }
    }
}

impl fmt::Display for Rate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Rate::Factor(r) => write!(f, "{r}"),
            Rate::Max => f.write_str("max"),
        }
    }
}

/// Which recorded frames are republished.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FrameSelection {
    /// Every frame with both images.
    #[default]
    All,
    /// Only the frames segment processed live (their `frame_seq` is on `/vision/blobs`).
    Processed,
}

impl FromStr for FrameSelection {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "all" => Ok(FrameSelection::All),
            "processed" => Ok(FrameSelection::Processed),
            _ => Err(format!("`{s}`: frames are `all` or `processed`")),
        }
    }
}

impl fmt::Display for FrameSelection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FrameSelection::All => "all",
            FrameSelection::Processed => "processed",
        })
    }
}

/// How replayed frames are stamped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Stamps {
    /// The recorded `frame_seq`, and the recorded capture instant shifted by one constant (the
    /// first replayed frame is stamped when it is republished): differences are exact.
    #[default]
    Recorded,
    /// The recorded `frame_seq`, and the instant the frame is republished as its capture
    /// instant: the replay run's latency figures are its own.
    Replay,
}

impl FromStr for Stamps {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "recorded" => Ok(Stamps::Recorded),
            "replay" => Ok(Stamps::Replay),
            _ => Err(format!("`{s}`: stamps are `recorded` or `replay`")),
        }
    }
}

impl fmt::Display for Stamps {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Stamps::Recorded => "recorded",
            Stamps::Replay => "replay",
        })
    }
}

/// How a recording is replayed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayOptions {
    /// The pace.
    pub rate: Rate,
    /// Which frames.
    pub frames: FrameSelection,
    /// Which stamps.
    pub stamps: Stamps,
    /// With [`Rate::Max`]: how long to wait for a frame consumer's progress before sending the
    /// next frame anyway (a stall; that consumer is not waited on until it reports again).
    pub stall: Duration,
    /// Where to begin: seconds after the recording's first frame (`--start`).
    pub start_s: f64,
    /// Where to end: seconds after the recording's first frame (`--end`); `None`: its last.
    pub end_s: Option<f64>,
    /// At the end, start again at the beginning, forever (`--loop`).
    pub looped: bool,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self {
            rate: Rate::default(),
            frames: FrameSelection::default(),
            stamps: Stamps::default(),
            stall: Duration::from_millis(500),
            start_s: 0.0,
            end_s: None,
            looped: false,
        }
    }
}

impl ReplayOptions {
    /// Checks the options.
    ///
    /// # Errors
    ///
    /// [`ReplayError::Option`] for a rate that is not a positive finite factor, or a zero stall.
    pub fn validate(&self) -> Result<(), ReplayError> {
        if let Rate::Factor(r) = self.rate
            && !(r.is_finite() && r > 0.0)
        {
            return Err(ReplayError::Option {
                key: "rate",
                message: format!("{r}: must be a positive factor or `max`"),
            });
        }
        if self.stall.is_zero() {
            return Err(ReplayError::Option {
                key: "stall-ms",
                message: "0: must be at least 1 ms".into(),
            });
        }
        let offset = |key: &'static str, s: f64| {
            if s.is_finite() && s >= 0.0 {
                Ok(())
            } else {
                Err(ReplayError::Option {
                    key,
                    message: format!(
                        "{s}: must be a finite number of seconds ≥ 0 after the recording's first frame"
                    ),
                })
            }
        };
        offset("start", self.start_s)?;
        if let Some(end_s) = self.end_s {
            offset("end", end_s)?;
            if end_s <= self.start_s {
                return Err(ReplayError::Option {
                    key: "end",
                    message: format!("{end_s} s: must be after --start {} s", self.start_s),
                });
            }
        }
        Ok(())
    }

    /// Keeps the frames of `index` captured within [`ReplayOptions::start_s`,
    /// [`ReplayOptions::end_s`]] of the recording's first frame.
    fn select_span(&self, index: &mut Index, path: &Path) -> Result<(), ReplayError> {
        let (first_ns, last_ns) = index.recorded_span_ns;
        let span_s = (last_ns - first_ns) as f64 * 1e-9;
        if self.start_s > span_s {
            return Err(ReplayError::Option {
                key: "start",
                message: format!(
                    "{} s: beyond the recording's span: its frames run from 0 to {span_s:.3} s after its first ({})",
                    self.start_s,
                    path.display()
                ),
            });
        }
        let start_ns = first_ns.saturating_add(seconds_ns(self.start_s));
        let end_ns = self
            .end_s
            .map_or(u64::MAX, |e| first_ns.saturating_add(seconds_ns(e)));
        index.frames.retain(|f| {
            let t = f.header.capture_ns();
            start_ns <= t && t <= end_ns
        });
        if index.frames.is_empty() {
            return Err(ReplayError::NoFrames {
                path: path.to_owned(),
                why: format!(
                    "none between --start {} s and --end {} s of a recording spanning 0 to {span_s:.3} s",
                    self.start_s,
                    self.end_s
                        .map_or_else(|| format!("{span_s:.3}"), |e| e.to_string())
                ),
            });
        }
        if self.looped && index.frames.len() < 2 {
            return Err(ReplayError::Option {
                key: "loop",
                message: format!(
                    "a single frame between --start {} s and --end: a loop needs two to know the recording's pace",
                    self.start_s
                ),
            });
        }
        Ok(())
    }
}

/// `s` seconds in ns, rounded (`s` is finite and ≥ 0: checked by [`ReplayOptions::validate`]).
fn seconds_ns(s: f64) -> u64 {
    (s * 1e9).round() as u64
}

/// How far each pass of a looped replay moves the recorded sequence numbers and capture
/// instants, so both keep increasing from one pass to the next: downstream stages and the
/// recorder see one long run, never a repeated frame or time going back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct LoopShift {
    /// The sequence span of one pass, plus one.
    seq: u64,
    /// The capture span of one pass plus one mean frame interval, ns (the gap between the
    /// last frame and the next pass's first).
    ns: u64,
}

impl LoopShift {
    /// For `frames` (at least two, in recorded order).
    fn of(frames: &[index::Frame]) -> Self {
        let (first, last) = (frames[0].header, frames[frames.len() - 1].header);
        let span_ns = last.capture_ns().saturating_sub(first.capture_ns());
        let mean_interval_ns = (span_ns / (frames.len() as u64 - 1)).max(1);
        Self {
            seq: last.sequence() - first.sequence() + 1,
            ns: span_ns + mean_interval_ns,
        }
    }
}

/// Why a recording cannot be replayed. Each names the file, and the topic and message index
/// (its position among the file's messages, from 0) where it applies.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// The recording cannot be opened (no such file, no `.mcap` in the folder, unreadable).
    #[error("replay: {message}")]
    Open {
        /// The recording as given.
        path: PathBuf,
        /// Why (`momac-recording-file`'s message, which names the file).
        message: String,
    },
    /// A file is damaged or cut short.
    #[error("replay: {}: {message} (a file a crash cut short: run `momac recover` on it)", file.display())]
    Damaged {
        /// The file.
        file: PathBuf,
        /// What the MCAP reader said, and where.
        message: String,
    },
    /// A topic replay needs is absent.
    #[error("replay: {}: no `{topic}` messages: {why}", path.display())]
    MissingTopic {
        /// The recording.
        path: PathBuf,
        /// The topic.
        topic: &'static str,
        /// What follows.
        why: &'static str,
    },
    /// Nothing to replay.
    #[error("replay: {}: no frame to replay ({why})", path.display())]
    NoFrames {
        /// The recording.
        path: PathBuf,
        /// What was found.
        why: String,
    },
    /// A message cannot be read (bad JSON, undecodable or wrongly sized image).
    #[error("replay: {}: {topic} message {index}: {message}", file.display())]
    BadMessage {
        /// The file.
        file: PathBuf,
        /// The message's topic.
        topic: &'static str,
        /// Its index in the file.
        index: u64,
        /// What is wrong.
        message: String,
    },
    /// A frame of another size than the first: one replay has one size.
    #[error(
        "replay: {}: frame {frame_seq} (/stereo/frame message {index}) is {}x{} stride {}, frame {first_seq} was {}x{} stride {}: a replay keeps one frame size",
        file.display(), size.0, size.1, size.2, first_size.0, first_size.1, first_size.2
    )]
    SizeChanged {
        /// The file.
        file: PathBuf,
        /// The header message's index in the file.
        index: u64,
        /// The frame.
        frame_seq: u64,
        /// Its width, height and stride.
        size: (u32, u32, u32),
        /// The first frame.
        first_seq: u64,
        /// The first frame's width, height and stride.
        first_size: (u32, u32, u32),
    },
    /// A replay option is unusable.
    #[error("replay: --{key}: {message}")]
    Option {
        /// The option.
        key: &'static str,
        /// What is wrong.
        message: String,
    },
}

/// A [`StereoSource`] replaying a recording (see the module docs).
pub struct ReplaySource {
    path: PathBuf,
    session: Session,
    options: ReplayOptions,
    index: Index,
    /// The reading position while replaying (`None`: not started).
    cursor: Option<MessageCursor>,
    /// The next frame's position in the frame list.
    next: usize,
    /// Passes over the frame list completed ([`ReplayOptions::looped`]).
    passes: u64,
    /// Frames republished since [`StereoSource::start`].
    sent: u64,
    /// The sequence number of the last frame republished (0: none).
    last_sequence: u64,
    shift: Option<LoopShift>,
    pacing: ReplayPacing,
}

impl fmt::Debug for ReplaySource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ReplaySource")
            .field("path", &self.path)
            .field("options", &self.options)
            .field("frames", &self.index.frames.len())
            .field("next", &self.next)
            .finish_non_exhaustive()
    }
}

impl ReplaySource {
    /// Opens the recording at `path` (a `.mcap` file, or a session folder) and builds its frame
    /// list. Reads every file once; holds no pixels.
    ///
    /// # Errors
    ///
    /// [`ReplayError`]: bad options, a recording that cannot be opened or is damaged, missing
    /// topics, bad JSON, an undecodable image or one of another size than its header, frames
    /// changing size, no frame to replay.
    pub fn open(path: &Path, options: &ReplayOptions) -> Result<Self, ReplayError> {
        options.validate()?;
        let session = Session::open(path).map_err(|e| ReplayError::Open {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        let mut index = index::build(&session, path, options.frames)?;
        options.select_span(&mut index, path)?;
        let shift = options.looped.then(|| LoopShift::of(&index.frames));
        Ok(Self {
            path: path.to_owned(),
            session,
            options: *options,
            index,
            cursor: None,
            next: 0,
            passes: 0,
            sent: 0,
            last_sequence: 0,
            shift,
            pacing: ReplayPacing::new(options),
        })
    }

    /// The recording as given.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The options.
    pub fn options(&self) -> &ReplayOptions {
        &self.options
    }

    /// Frames to replay (in one pass, with [`ReplayOptions::looped`]).
    pub fn frame_count(&self) -> usize {
        self.index.frames.len()
    }

    /// Frames in the recording with both images (before [`FrameSelection::Processed`]).
    pub fn recorded_frame_count(&self) -> u64 {
        self.index.recorded
    }

    /// Frame headers in the recording without their two images just before them (the recorder
    /// missed an image): skipped.
    pub fn incomplete_frame_count(&self) -> u64 {
        self.index.incomplete
    }

    /// The recorded headers of the frames to replay, in order.
    pub fn recorded_headers(&self) -> impl Iterator<Item = &StereoFrameHeader> {
        self.index.frames.iter().map(|f| &f.header)
    }

    /// Frames republished since [`StereoSource::start`].
    pub fn frames_sent(&self) -> u64 {
        self.sent
    }

    /// Passes over the frames completed since [`StereoSource::start`] (more than one only
    /// with [`ReplayOptions::looped`]).
    pub fn passes(&self) -> u64 {
        self.passes
    }

    /// Every frame has been republished (never with [`ReplayOptions::looped`]).
    pub fn is_finished(&self) -> bool {
        self.next >= self.index.frames.len()
    }

    /// The next frame to republish, its sequence number and its capture instant as recorded,
    /// moved by the passes already made (see [`LoopShift`]); `None` at the end.
    fn upcoming(&self) -> Option<(index::Frame, u64, u64)> {
        let frame = *self.index.frames.get(self.next)?;
        let (seq_shift, ns_shift) = self
            .shift
            .map_or((0, 0), |s| (s.seq * self.passes, s.ns * self.passes));
        Some((
            frame,
            frame.header.sequence() + seq_shift,
            frame.header.capture_ns() + ns_shift,
        ))
    }

    /// With [`Rate::Max`]: frames sent after the stall timeout without segment's answer to the
    /// previous one.
    pub fn stalls(&self) -> u64 {
        self.pacing.stalls()
    }

    fn vanished(&self, which: Side, reason: String) -> SourceError {
        SourceError::Vanished {
            which,
            device: self.path.display().to_string(),
            last_sequence: self.last_sequence,
            reason,
        }
    }

    /// Copies the pixels of `at` into `dst`, moving the cursor forward to it.
    fn copy_image(&mut self, at: ImageRef, dst: &mut [u8]) -> Result<(), String> {
        let files = self.session.files();
        let cursor = self.cursor.as_mut().ok_or("not started")?;
        while cursor.file() < at.file {
            *cursor = MessageCursor::new(cursor.file() + 1);
        }
        let file = files
            .get(at.file)
            .ok_or("the frame list names a missing file")?;
        loop {
            let found = cursor
                .next(file, |m| {
                    if m.index < at.index {
                        return Ok(false);
                    }
                    if m.index > at.index {
                        return Err(format!("message {} was passed", at.index));
                    }
                    let px = m
                        .data
                        .get(at.start..at.end)
                        .filter(|px| px.len() == dst.len())
                        .ok_or_else(|| {
                            format!("message {} changed since it was indexed", m.index)
                        })?;
                    dst.copy_from_slice(px);
                    Ok(true)
                })
                .map_err(|e| e.to_string())?;
            match found {
                Some(Ok(true)) => return Ok(()),
                Some(Ok(false)) => {}
                Some(Err(e)) => return Err(format!("{}: {e}", file.path().display())),
                None => {
                    return Err(format!(
                        "{}: ended before message {}",
                        file.path().display(),
                        at.index
                    ));
                }
            }
        }
    }
}

impl StereoSource for ReplaySource {
    fn kind(&self) -> FrameSource {
        FrameSource::Replay
    }

    fn geometry(&self) -> FrameGeometry {
        self.index.geometry
    }

    /// Rewinds to the first frame.
    fn start(&mut self) -> Result<(), SourceError> {
        self.cursor = Some(MessageCursor::new(0));
        self.next = 0;
        self.passes = 0;
        self.sent = 0;
        self.last_sequence = 0;
        self.pacing.restart();
        Ok(())
    }

    /// Waits until the next frame is due, copies its images, and says its sequence (the
    /// recorded `frame_seq`) and capture instant (see [`Stamps`]).
    fn next_into(
        &mut self,
        left: &mut [u8],
        right: &mut [u8],
    ) -> Result<Option<CaptureInfo>, SourceError> {
        if self.cursor.is_none() {
            return Err(SourceError::NotStarted);
        }
        self.index.geometry.check_buffers(left, right)?;
        let Some((frame, sequence, recorded_ns)) = self.upcoming() else {
            return Ok(None);
        };
        let due_ns = self.pacing.due_ns(recorded_ns);
        let mut now_ns = monotonic_now_ns();
        if now_ns < due_ns {
            std::thread::sleep(Duration::from_nanos(due_ns - now_ns));
            now_ns = monotonic_now_ns();
        }
        self.copy_image(frame.left, left)
            .map_err(|e| self.vanished(Side::Left, e))?;
        self.copy_image(frame.right, right)
            .map_err(|e| self.vanished(Side::Right, e))?;
        let capture_ns = self.pacing.send(sequence, recorded_ns, now_ns);
        self.next += 1;
        self.sent += 1;
        self.last_sequence = sequence;
        if self.shift.is_some() && self.is_finished() {
            // Again from the first frame: the cursor only reads forward.
            self.next = 0;
            self.passes += 1;
            self.cursor = Some(MessageCursor::new(0));
        }
        Ok(Some(CaptureInfo {
            sequence,
            capture_ns,
            skew_ns: frame.header.left_right_skew_ns,
        }))
    }

    /// Releases the reader's buffers (the files stay mapped for a restart).
    fn stop(&mut self) {
        self.cursor = None;
    }

    /// Segment's blob pairs and the recorder's progress with [`Rate::Max`]; a frame service
    /// of the recording's size.
    fn needs(&self) -> SourceNeeds {
        SourceNeeds {
            consumer_progress: self.options.rate == Rate::Max,
            ..SourceNeeds::default()
        }
    }

    /// When the next frame is due (0: now); `None` at the end.
    fn next_due_ns(&self) -> Option<u64> {
        self.upcoming()
            .map(|(_, _, recorded_ns)| self.pacing.due_ns(recorded_ns))
    }

    /// With [`Rate::Max`]: `true` when that released the next frame and one exists.
    fn progress(&mut self, consumer: FrameConsumer, frame_seq: u64) -> bool {
        self.pacing.progress(consumer, frame_seq) && !self.is_finished()
    }

    /// With [`Rate::Max`]: `true` when that released the next frame and one exists.
    fn consumer_present(&mut self, consumer: FrameConsumer, present: bool) -> bool {
        self.pacing.set_present(consumer, present) && !self.is_finished()
    }

    fn late_frames(&self) -> u64 {
        self.pacing.stalls()
    }

    /// A consumer given up on or gone, once each.
    fn take_warning(&mut self) -> Option<String> {
        self.pacing.take_warning()
    }

    fn end_summary(&self) -> String {
        format!(
            "the replay has ended: {} frames republished in {} pass(es), {} stalls",
            self.frames_sent(),
            self.passes().max(1),
            self.stalls()
        )
    }
}
