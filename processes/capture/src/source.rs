//! The capture source trait: what every producer of stereo frames implements — the real
//! cameras ([`crate::camera`]), the simulator's renderer ([`crate::sim_source`]) and replay
//! ([`crate::replay_source`]).
//!
//! Each source also paces itself, so the capture process has one path for all of them: it
//! asks [`StereoSource::next_due_ns`] when to call [`StereoSource::next_into`] next (the
//! simulated rig by its frame period, a replay by its recorded instants or segment's
//! answers; a camera blocks in `next_into` until its next exposure), and feeds the source the
//! inputs it asks for in [`StereoSource::needs`].
//!
//! A source *fills buffers the caller provides*. That is what lets the `capture` process hand
//! it the two halves of the payload of a sample loaned from the `stereo/frames` service, so the
//! pixels are written once, straight into shared memory (docs/ARCHITECTURE.md, "no frame
//! copy"), while this library stays free of iceoryx2.

use std::fmt;

use momac_types::msg::{Encoding, FrameSource, StereoFrameHeader, WorldTruth};

/// Which camera of the pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// The left camera (frame `FL`, the reference of triangulation).
    Left,
    /// The right camera (frame `FR`).
    Right,
}

impl fmt::Display for Side {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Side::Left => "left",
            Side::Right => "right",
        })
    }
}

/// The shape of the images a source writes: fixed for the source's life, known before the
/// first frame (so the capture process can size the frame service once).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameGeometry {
    /// Width of each image, px.
    pub width_px: u32,
    /// Height of each image, px.
    pub height_px: u32,
    /// Bytes from one row to the next (≥ `width_px` for mono8).
    pub stride_bytes: u32,
    /// Pixel encoding of both images.
    pub encoding: Encoding,
}

impl FrameGeometry {
    /// Two tightly packed `width × height` mono8 images.
    pub const fn mono8(width_px: u32, height_px: u32) -> Self {
        Self {
            width_px,
            height_px,
            stride_bytes: width_px,
            encoding: Encoding::Mono8,
        }
    }

    /// Bytes of one image.
    pub fn image_len(&self) -> usize {
        self.stride_bytes as usize * self.height_px as usize
    }

    /// Bytes of the whole `stereo/frames` payload (left image then right image).
    pub fn payload_len(&self) -> usize {
        2 * self.image_len()
    }

    /// Checks that both buffers have exactly one image's length.
    ///
    /// # Errors
    ///
    /// [`SourceError::BufferLength`] naming the first buffer that does not.
    pub fn check_buffers(&self, left: &[u8], right: &[u8]) -> Result<(), SourceError> {
        for (which, buffer) in [(Side::Left, left), (Side::Right, right)] {
            if buffer.len() != self.image_len() {
                return Err(SourceError::BufferLength {
                    which,
                    expected: self.image_len(),
                    actual: buffer.len(),
                    width_px: self.width_px,
                    height_px: self.height_px,
                });
            }
        }
        Ok(())
    }
}

/// What a source says about the frame it just wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CaptureInfo {
    /// The frame's sequence number: 1 for the first frame of the source, then +1 per frame.
    pub sequence: u64,
    /// The instant the frame represents (the left image), `CLOCK_MONOTONIC` ns: this becomes
    /// `Trace.stamps_ns[Capture]`, the origin of every latency figure and of the measured
    /// timestamps prediction uses (eq 7.33–7.36).
    pub capture_ns: u64,
    /// Right capture time minus left capture time, ns: how far apart in time the two images of
    /// the "stereo pair" are (0 for a perfectly synchronised, simulated pair).
    pub skew_ns: i64,
}

impl CaptureInfo {
    /// The `stereo/frames` header for this frame: geometry, sequence, capture stamp and skew.
    pub fn header(&self, geometry: &FrameGeometry, source: FrameSource) -> StereoFrameHeader {
        let mut header = StereoFrameHeader::mono8(
            self.sequence,
            self.capture_ns,
            geometry.width_px,
            geometry.height_px,
        );
        header.stride_bytes = geometry.stride_bytes;
        header.encoding = geometry.encoding.code();
        header.source = source.code();
        header.left_right_skew_ns = self.skew_ns;
        header
    }
}

/// A process that takes the published frames and says how far it has got: what a replay
/// at full speed paces on ([`StereoSource::progress`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameConsumer {
    /// Segment: the `frame_seq` of each blob pair it publishes.
    Segment,
    /// The recorder: `RecorderProgress::last_frame_seq`, the last frame its writer took in.
    Recorder,
}

/// What a source needs from the capture process besides buffers to fill.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SourceNeeds {
    /// The simulator's world truth, fed through [`StereoSource::observe_truth`].
    pub world_truth: bool,
    /// Segment's blob pairs and the recorder's progress, fed through
    /// [`StereoSource::progress`], and whether each has a publisher, through
    /// [`StereoSource::consumer_present`] (a replay paced by its frame consumers).
    pub consumer_progress: bool,
}

/// A producer of stereo frames (lifecycle: construct = validate, [`start`] = open
/// devices or files, [`next_into`] per frame, [`stop`] = release).
///
/// [`start`]: StereoSource::start
/// [`next_into`]: StereoSource::next_into
/// [`stop`]: StereoSource::stop
pub trait StereoSource {
    /// What the frames are (goes into `StereoFrameHeader::source`).
    fn kind(&self) -> FrameSource;

    /// The shape of every frame this source writes.
    fn geometry(&self) -> FrameGeometry;

    /// Opens what the source reads from. Calling it again after [`StereoSource::stop`] reopens.
    ///
    /// # Errors
    ///
    /// [`SourceError::Open`] for a device or file that cannot be opened,
    /// [`SourceError::SizeMismatch`] if it cannot deliver the configured geometry.
    fn start(&mut self) -> Result<(), SourceError>;

    /// Writes the next frame's left and right image into `left` and `right` (each exactly
    /// [`FrameGeometry::image_len`] bytes) and says what it was. Blocks until the frame exists
    /// (a camera's next exposure, a replay's next due time); never spins.
    ///
    /// `Ok(None)` when the source has ended (the end of a video file): nothing to do is not an
    /// error. A live camera never ends; it fails with
    /// [`SourceError::Vanished`].
    ///
    /// # Errors
    ///
    /// [`SourceError`]: wrong buffer lengths, a device that vanished, a frame of the wrong size
    /// or format, not started.
    fn next_into(
        &mut self,
        left: &mut [u8],
        right: &mut [u8],
    ) -> Result<Option<CaptureInfo>, SourceError>;

    /// Releases devices and files. Idempotent.
    fn stop(&mut self) {}

    /// The inputs this source listens to (none by default).
    fn needs(&self) -> SourceNeeds {
        SourceNeeds::default()
    }

    /// When [`StereoSource::next_into`] should be called next, `CLOCK_MONOTONIC` ns (at or
    /// before now: at once). `None` (the default): at once, the source blocks until its frame
    /// exists, or it has ended.
    fn next_due_ns(&self) -> Option<u64> {
        None
    }

    /// The simulator's latest world truth (when [`SourceNeeds::world_truth`]).
    fn observe_truth(&mut self, truth: &WorldTruth) {
        let _ = truth;
    }

    /// `consumer` has got as far as frame `frame_seq` (when
    /// [`SourceNeeds::consumer_progress`]). `true`: the next frame is due now, whatever
    /// [`StereoSource::next_due_ns`] said before.
    fn progress(&mut self, consumer: FrameConsumer, frame_seq: u64) -> bool {
        let _ = (consumer, frame_seq);
        false
    }

    /// Whether `consumer` has a publisher on its channel now (when
    /// [`SourceNeeds::consumer_progress`]): an absent one is not waited for. `true`: the next
    /// frame is due now.
    fn consumer_present(&mut self, consumer: FrameConsumer, present: bool) -> bool {
        let _ = (consumer, present);
        false
    }

    /// Frames sent late since [`StereoSource::start`] (a replay's stalls): the process counts
    /// each as a deadline miss.
    fn late_frames(&self) -> u64 {
        0
    }

    /// A condition worth one log line, once (frames without a target yet, a first stall).
    fn take_warning(&mut self) -> Option<String> {
        None
    }

    /// What to log when the source has ended.
    fn end_summary(&self) -> String {
        "the source has ended".into()
    }

    /// [`StereoSource::next_into`] on a whole `stereo/frames` payload (left image then right
    /// image), as the capture process holds it in its loaned sample.
    ///
    /// # Errors
    ///
    /// [`SourceError::PayloadLength`] if `payload` is not two images long; otherwise as
    /// [`StereoSource::next_into`].
    fn next_into_payload(
        &mut self,
        payload: &mut [u8],
    ) -> Result<Option<CaptureInfo>, SourceError> {
        let geometry = self.geometry();
        if payload.len() != geometry.payload_len() {
            return Err(SourceError::PayloadLength {
                expected: geometry.payload_len(),
                actual: payload.len(),
            });
        }
        let (left, right) = payload.split_at_mut(geometry.image_len());
        self.next_into(left, right)
    }
}

/// Why a source could not deliver a frame. Messages start with `capture(<side>)` and name the
/// device, so a log line says which camera to look at.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SourceError {
    /// A device or file could not be opened.
    #[error("capture({which}): cannot open {device}: {reason}")]
    Open {
        /// Which camera.
        which: Side,
        /// The device as configured (index, path, file or pattern).
        device: String,
        /// What is known about why.
        reason: String,
    },
    /// An opened camera stopped delivering frames (unplugged, driver error): the process should
    /// fail so that its supervisor restarts it, rather than hang.
    #[error(
        "capture({which}): {device} stopped delivering frames after frame {last_sequence}: {reason}"
    )]
    Vanished {
        /// Which camera.
        which: Side,
        /// The device as configured.
        device: String,
        /// The last frame delivered (0: none).
        last_sequence: u64,
        /// What failed.
        reason: String,
    },
    /// The device delivers (or accepted) another image size than the configured one.
    #[error(
        "capture({which}): {device} delivers {actual_width_px}x{actual_height_px}, configured {width_px}x{height_px}"
    )]
    SizeMismatch {
        /// Which camera.
        which: Side,
        /// The device as configured.
        device: String,
        /// Configured width, px.
        width_px: u32,
        /// Configured height, px.
        height_px: u32,
        /// Delivered width, px.
        actual_width_px: u32,
        /// Delivered height, px.
        actual_height_px: u32,
    },
    /// The device delivers a pixel format that cannot be turned into mono8.
    #[error(
        "capture({which}): {device} delivers {detail}; only 8-bit grey, BGR or BGRA frames convert to mono8"
    )]
    UnsupportedFormat {
        /// Which camera.
        which: Side,
        /// The device as configured.
        device: String,
        /// The format delivered.
        detail: String,
    },
    /// A buffer handed to [`StereoSource::next_into`] does not hold one image.
    #[error(
        "capture({which}): buffer of {actual} bytes, a {width_px}x{height_px} image needs {expected}"
    )]
    BufferLength {
        /// Which buffer.
        which: Side,
        /// Required length, bytes.
        expected: usize,
        /// Given length, bytes.
        actual: usize,
        /// Image width, px.
        width_px: u32,
        /// Image height, px.
        height_px: u32,
    },
    /// A payload handed to [`StereoSource::next_into_payload`] does not hold two images.
    #[error("capture: payload of {actual} bytes, two images need {expected}")]
    PayloadLength {
        /// Required length, bytes.
        expected: usize,
        /// Given length, bytes.
        actual: usize,
    },
    /// [`StereoSource::next_into`] before [`StereoSource::start`] (or after `stop`).
    #[error("capture: the source is not started")]
    NotStarted,
    /// A configuration value the source cannot work with.
    #[error("capture: `{key}`: {message}")]
    Config {
        /// The configuration key.
        key: String,
        /// What is wrong with it.
        message: String,
    },
    /// OpenCV reported an error.
    #[error("capture({which}): {device}: OpenCV: {message}")]
    Backend {
        /// Which camera.
        which: Side,
        /// The device as configured.
        device: String,
        /// OpenCV's message.
        message: String,
    },
    /// This build has no camera support.
    #[error(
        "capture: built without OpenCV: rebuild with --features opencv; see scripts/install-opencv.sh"
    )]
    BuiltWithoutOpenCv,
}

/// Now, `CLOCK_MONOTONIC` ns: the clock of every timestamp in momac (docs/ARCHITECTURE.md,
/// "Time").
pub fn monotonic_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the duration of the call, and
    // CLOCK_MONOTONIC is always available on Linux, so the call only writes `ts`.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0, "clock_gettime(CLOCK_MONOTONIC) cannot fail");
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A source that writes a counter pattern: exercises the trait's provided method.
    struct Counter {
        geometry: FrameGeometry,
        sequence: u64,
        started: bool,
    }

    impl StereoSource for Counter {
        fn kind(&self) -> FrameSource {
            FrameSource::Simulated
        }
        fn geometry(&self) -> FrameGeometry {
            self.geometry
        }
        fn start(&mut self) -> Result<(), SourceError> {
            self.started = true;
            Ok(())
        }
        fn next_into(
            &mut self,
            left: &mut [u8],
            right: &mut [u8],
        ) -> Result<Option<CaptureInfo>, SourceError> {
            if !self.started {
                return Err(SourceError::NotStarted);
            }
            self.geometry.check_buffers(left, right)?;
            self.sequence += 1;
            left.fill(self.sequence as u8);
            right.fill(100 + self.sequence as u8);
            Ok(Some(CaptureInfo {
                sequence: self.sequence,
                capture_ns: monotonic_now_ns(),
                skew_ns: 0,
            }))
        }
    }

    #[test]
    fn payload_is_split_left_then_right_and_header_carries_the_info() {
        let geometry = FrameGeometry::mono8(4, 3);
        let mut source = Counter {
            geometry,
            sequence: 0,
            started: false,
        };
        let mut payload = vec![0u8; geometry.payload_len()];
        assert_eq!(
            source.next_into_payload(&mut payload),
            Err(SourceError::NotStarted)
        );
        source.start().unwrap();
        let info = source.next_into_payload(&mut payload).unwrap().unwrap();
        assert_eq!(&payload[..12], &[1u8; 12]);
        assert_eq!(&payload[12..], &[101u8; 12]);
        let header = CaptureInfo {
            skew_ns: -42,
            ..info
        }
        .header(&geometry, source.kind());
        assert_eq!(header.sequence(), 1);
        assert_eq!(header.capture_ns(), info.capture_ns);
        assert_eq!(
            (header.width_px, header.height_px, header.stride_bytes),
            (4, 3, 4)
        );
        assert_eq!(header.encoding(), Some(Encoding::Mono8));
        assert_eq!(header.source, FrameSource::Simulated.code());
        assert_eq!(header.left_right_skew_ns, -42);
        assert_eq!(header.split(&payload).unwrap().1[0], 101);
    }

    #[test]
    fn wrong_lengths_are_named() {
        let geometry = FrameGeometry::mono8(4, 3);
        let mut source = Counter {
            geometry,
            sequence: 0,
            started: true,
        };
        let mut short = vec![0u8; 23];
        assert_eq!(
            source.next_into_payload(&mut short),
            Err(SourceError::PayloadLength {
                expected: 24,
                actual: 23
            })
        );
        let (mut l, mut r) = (vec![0u8; 12], vec![0u8; 11]);
        let err = source.next_into(&mut l, &mut r).unwrap_err();
        assert!(matches!(
            err,
            SourceError::BufferLength {
                which: Side::Right,
                expected: 12,
                actual: 11,
                ..
            }
        ));
        assert!(
            err.to_string()
                .starts_with("capture(right): buffer of 11 bytes")
        );
    }

    #[test]
    fn monotonic_clock_does_not_go_back() {
        let a = monotonic_now_ns();
        let b = monotonic_now_ns();
        assert!(a > 0 && b >= a);
    }
}
