//! Two real cameras (or two video files, or two image sequences) through OpenCV's
//! `VideoCapture`, as the thesis captured (§2.4): the [`CameraSource`].
//!
//! Per frame: `grab()` the left camera, then the right one, taking the monotonic time as each
//! grab completes; only then `retrieve()` (decode) both. Grabbing is quick (it dequeues the
//! driver's buffer), decoding is slow, so grabbing both first keeps the two exposures of the
//! "stereo pair" as close in time as unsynchronised USB cameras allow, and the difference of
//! the two grab times is published as the frame's measured skew
//! (`StereoFrameHeader::left_right_skew_ns`).
//!
//! Mono8 conversion writes **straight into the caller's buffer**: the buffer is wrapped in a
//! `Mat` that borrows it (`Mat::new_rows_cols_with_data_mut`), and `cvtColor(BGR → GRAY)`
//! writes into that `Mat`; the source then checks that OpenCV did not reallocate it. The one
//! intermediate image that cannot be avoided is OpenCV's decoded frame: `retrieve()` always
//! produces an image it owns (BGR for cameras and video files, whatever the driver's YUYV or
//! MJPG was), so the pixels are written once into that reused decode buffer and once, as grey,
//! into the loaned sample. A frame that already is 8-bit grey is copied once.
//!
//! The capture time is the left grab's completion on `CLOCK_MONOTONIC`, the skew the right
//! grab's completion minus it: what can be measured for any backend. (V4L2's own buffer
//! timestamps, which OpenCV exposes as `CAP_PROP_POS_MSEC`, would date the exposure itself;
//! they are not used yet because they could not be checked against a real camera here.)
//!
//! A camera that fails: opening a missing or busy device is [`SourceError::Open`] naming it
//! and what is known (node missing, node present but unusable). An unplugged camera makes the
//! next `grab()` fail (the driver answers `ENODEV`): [`SourceError::Vanished`], saying whether
//! the device node is gone, so the capture process exits and its supervisor restarts it. A camera that stays plugged in but stops streaming
//! is waited for by OpenCV's V4L2 backend for its `select()` timeout — 10 s unless the
//! environment variable `OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT` (seconds, read once by OpenCV)
//! says otherwise; the capture process should set it (before starting threads) to a few frame
//! periods — and then is [`SourceError::Vanished`] too: a bounded wait, never a hang.
//!
//! Without the `opencv` feature [`CameraSource::new`] returns
//! [`SourceError::BuiltWithoutOpenCv`]: the configuration types still exist so that a process
//! can validate its configuration and say what is missing.

use std::fmt;
use std::path::PathBuf;

use crate::source::SourceError;

/// Where one camera's frames come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Device {
    /// A V4L2 camera by index (`/dev/video<N>`).
    Index(u32),
    /// A V4L2 camera by device path (e.g. `/dev/v4l/by-id/usb-…-video-index0`, stable across
    /// replugging, unlike an index).
    V4l2Path(PathBuf),
    /// A video file (any container/codec OpenCV's FFmpeg backend reads).
    VideoFile(PathBuf),
    /// An image sequence: a `printf` pattern such as `frames/left_%04d.png` (OpenCV's
    /// `CAP_IMAGES` backend; the first number found is the start).
    ImageSequence(String),
}

impl Device {
    /// Reads a device as written in configuration: all digits is an index, a path under
    /// `/dev/` a V4L2 device, a pattern with `%` an image sequence, anything else a video file.
    ///
    /// # Errors
    ///
    /// [`SourceError::Config`] for an empty string.
    pub fn parse(key: &str, text: &str) -> Result<Self, SourceError> {
        let text = text.trim();
        if text.is_empty() {
            return Err(SourceError::Config {
                key: key.to_owned(),
                message: "empty device: give an index (0), a V4L2 path (/dev/video0), a video file or an image pattern (left_%04d.png)".to_owned(),
            });
        }
        Ok(if text.bytes().all(|b| b.is_ascii_digit()) {
            match text.parse() {
                Ok(index) => Device::Index(index),
                Err(_) => {
                    return Err(SourceError::Config {
                        key: key.to_owned(),
                        message: format!("camera index {text} is out of range"),
                    });
                }
            }
        } else if text.starts_with("/dev/") {
            Device::V4l2Path(PathBuf::from(text))
        } else if text.contains('%') {
            Device::ImageSequence(text.to_owned())
        } else {
            Device::VideoFile(PathBuf::from(text))
        })
    }

    /// Whether this is a live camera (as opposed to a file or sequence that ends).
    pub fn is_live(&self) -> bool {
        matches!(self, Device::Index(_) | Device::V4l2Path(_))
    }
}

impl fmt::Display for Device {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Device::Index(i) => write!(f, "camera {i} (/dev/video{i})"),
            Device::V4l2Path(p) => write!(f, "camera {}", p.display()),
            Device::VideoFile(p) => write!(f, "video file {}", p.display()),
            Device::ImageSequence(p) => write!(f, "image sequence {p}"),
        }
    }
}

/// How a file or sequence source hands out frames (live cameras are paced by their exposure).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// As fast as they decode (tests, offline processing).
    AsFastAsPossible,
    /// One frame per `1 / rate_hz`, sleeping in between (replaying as if live).
    Realtime,
}

/// Configuration of a [`CameraSource`].
#[derive(Debug, Clone, PartialEq)]
pub struct CameraConfig {
    /// The left camera.
    pub left: Device,
    /// The right camera.
    pub right: Device,
    /// Image width requested from cameras and required of files, px.
    pub width_px: u32,
    /// Image height, px.
    pub height_px: u32,
    /// Frame rate requested from cameras (and the pace of [`Pacing::Realtime`]), Hz.
    pub rate_hz: f64,
    /// Pacing of file and sequence sources.
    pub pacing: Pacing,
}

impl CameraConfig {
    /// The thesis's rig: two 640×480 cameras, here at 30 Hz (the `timing.toml` frame rate).
    pub fn thesis(left: Device, right: Device) -> Self {
        Self {
            left,
            right,
            width_px: 640,
            height_px: 480,
            rate_hz: 30.0,
            pacing: Pacing::AsFastAsPossible,
        }
    }

    /// Checks the values a source cannot work with.
    ///
    /// # Errors
    ///
    /// [`SourceError::Config`] naming the key.
    pub fn validate(&self) -> Result<(), SourceError> {
        let problem = |key: &str, message: String| {
            Err(SourceError::Config {
                key: key.to_owned(),
                message,
            })
        };
        // The segment stage's limit (momac_segment::MAX_WIDTH_PX/MAX_HEIGHT_PX) and the rig
        // file's lower bound.
        if !(16..=4096).contains(&self.width_px) {
            return problem(
                "width_px",
                format!("must be 16..=4096 (got {})", self.width_px),
            );
        }
        if !(16..=4096).contains(&self.height_px) {
            return problem(
                "height_px",
                format!("must be 16..=4096 (got {})", self.height_px),
            );
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            return problem(
                "rate_hz",
                format!("must be in (0, 1000] Hz (got {})", self.rate_hz),
            );
        }
        if self.left == self.right {
            return problem(
                "right",
                format!("the same device as the left camera ({})", self.left),
            );
        }
        Ok(())
    }
}

#[cfg(feature = "opencv")]
pub use with_opencv::CameraSource;
#[cfg(not(feature = "opencv"))]
pub use without_opencv::CameraSource;

#[cfg(not(feature = "opencv"))]
mod without_opencv {
    use momac_types::msg::FrameSource;

    use super::CameraConfig;
    use crate::source::{CaptureInfo, FrameGeometry, SourceError, StereoSource};

    /// Two cameras through OpenCV — not in this build: [`CameraSource::new`] always fails with
    /// [`SourceError::BuiltWithoutOpenCv`].
    #[derive(Debug)]
    pub struct CameraSource {
        _never: std::convert::Infallible,
    }

    impl CameraSource {
        /// Always [`SourceError::BuiltWithoutOpenCv`] (after checking the configuration, so
        /// that a wrong value is reported first).
        ///
        /// # Errors
        ///
        /// [`SourceError::Config`] or [`SourceError::BuiltWithoutOpenCv`].
        pub fn new(config: CameraConfig) -> Result<Self, SourceError> {
            config.validate()?;
            Err(SourceError::BuiltWithoutOpenCv)
        }
    }

    impl StereoSource for CameraSource {
        fn kind(&self) -> FrameSource {
            match self._never {}
        }
        fn geometry(&self) -> FrameGeometry {
            match self._never {}
        }
        fn start(&mut self) -> Result<(), SourceError> {
            match self._never {}
        }
        fn next_into(
            &mut self,
            _: &mut [u8],
            _: &mut [u8],
        ) -> Result<Option<CaptureInfo>, SourceError> {
            match self._never {}
        }
    }
}

#[cfg(feature = "opencv")]
mod with_opencv {
    use std::path::Path;
    use std::time::{Duration, Instant};

    use momac_types::msg::FrameSource;
    use opencv::core::{CV_8U, Mat, MatTraitConst};
    use opencv::imgproc;
    use opencv::prelude::VideoCaptureTrait;
    use opencv::prelude::VideoCaptureTraitConst;
    use opencv::videoio::{self, VideoCapture};

    use super::{CameraConfig, Device, Pacing};
    use crate::source::{
        CaptureInfo, FrameGeometry, Side, SourceError, StereoSource, monotonic_now_ns,
    };

    /// One opened camera (or file) and its reused decode buffer.
    struct Opened {
        capture: VideoCapture,
        /// OpenCV's decoded frame (BGR), reused across frames: `retrieve()` reallocates it only
        /// if the frame size changes.
        decoded: Mat,
    }

    /// Two cameras (or files, or sequences) through OpenCV, as one [`StereoSource`].
    ///
    /// ```no_run
    /// use momac_capture::camera::{CameraConfig, CameraSource, Device};
    /// use momac_capture::source::StereoSource;
    ///
    /// let config = CameraConfig::thesis(Device::Index(0), Device::Index(1));
    /// let mut cameras = CameraSource::new(config)?;
    /// cameras.start()?; // opens both, sets 640x480 @ 30 Hz, checks what they accepted
    /// let geometry = cameras.geometry();
    /// let mut payload = vec![0u8; geometry.payload_len()]; // the capture process: a loaned sample
    /// let info = cameras.next_into_payload(&mut payload)?.expect("a camera never ends");
    /// println!("frame {} skew {} ns", info.sequence, info.skew_ns);
    /// # Ok::<(), momac_capture::source::SourceError>(())
    /// ```
    pub struct CameraSource {
        config: CameraConfig,
        opened: Option<[Opened; 2]>,
        sequence: u64,
        /// Realtime pacing of files: when the first frame was due.
        paced_from: Option<Instant>,
    }

    impl std::fmt::Debug for CameraSource {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("CameraSource")
                .field("config", &self.config)
                .field("started", &self.opened.is_some())
                .field("sequence", &self.sequence)
                .finish()
        }
    }

    impl CameraSource {
        /// A source for `config`; opens nothing yet ([`StereoSource::start`] does).
        ///
        /// # Errors
        ///
        /// [`SourceError::Config`] (see [`CameraConfig::validate`]).
        pub fn new(config: CameraConfig) -> Result<Self, SourceError> {
            config.validate()?;
            Ok(Self {
                config,
                opened: None,
                sequence: 0,
                paced_from: None,
            })
        }

        /// The configuration.
        pub fn config(&self) -> &CameraConfig {
            &self.config
        }

        fn device(&self, which: Side) -> &Device {
            match which {
                Side::Left => &self.config.left,
                Side::Right => &self.config.right,
            }
        }

        fn backend_error(&self, which: Side, e: opencv::Error) -> SourceError {
            SourceError::Backend {
                which,
                device: self.device(which).to_string(),
                message: e.to_string(),
            }
        }

        /// Opens one device and, for a camera, asks for the configured size and rate.
        fn open(&self, which: Side) -> Result<Opened, SourceError> {
            let device = self.device(which);
            let oc = |e| self.backend_error(which, e);
            let capture = match device {
                Device::Index(i) => VideoCapture::new(*i as i32, videoio::CAP_V4L2).map_err(oc)?,
                Device::V4l2Path(p) => VideoCapture::from_file(p, videoio::CAP_V4L2).map_err(oc)?,
                Device::VideoFile(p) => VideoCapture::from_file(p, videoio::CAP_ANY).map_err(oc)?,
                Device::ImageSequence(p) => {
                    VideoCapture::from_file(p, videoio::CAP_IMAGES).map_err(oc)?
                }
            };
            let mut opened = Opened {
                capture,
                decoded: Mat::default(),
            };
            if !opened.capture.is_opened().map_err(oc)? {
                return Err(SourceError::Open {
                    which,
                    device: device.to_string(),
                    reason: why_not_open(device),
                });
            }
            let (w, h) = (self.config.width_px, self.config.height_px);
            if device.is_live() {
                let capture = &mut opened.capture;
                // Requests; a camera may pick the nearest mode it has, so the result is read
                // back below. A one-buffer queue makes `grab()` return the freshest exposure
                // instead of one queued behind it (V4L2 honours it; others ignore it).
                capture
                    .set(videoio::CAP_PROP_FRAME_WIDTH, w as f64)
                    .map_err(oc)?;
                capture
                    .set(videoio::CAP_PROP_FRAME_HEIGHT, h as f64)
                    .map_err(oc)?;
                capture
                    .set(videoio::CAP_PROP_FPS, self.config.rate_hz)
                    .map_err(oc)?;
                capture.set(videoio::CAP_PROP_BUFFERSIZE, 1.0).map_err(oc)?;
            }
            // Files report their size (sequences report it after the first image is read,
            // which `open` has done); anything other than the configured size is an error
            // now rather than at the first frame.
            let actual_w = opened
                .capture
                .get(videoio::CAP_PROP_FRAME_WIDTH)
                .map_err(oc)?;
            let actual_h = opened
                .capture
                .get(videoio::CAP_PROP_FRAME_HEIGHT)
                .map_err(oc)?;
            if actual_w > 0.0
                && actual_h > 0.0
                && (actual_w.round() as u32, actual_h.round() as u32) != (w, h)
            {
                return Err(SourceError::SizeMismatch {
                    which,
                    device: device.to_string(),
                    width_px: w,
                    height_px: h,
                    actual_width_px: actual_w.round() as u32,
                    actual_height_px: actual_h.round() as u32,
                });
            }
            Ok(opened)
        }

        /// Writes `opened`'s grabbed frame as mono8 into `buffer` (see the module doc).
        fn retrieve_into(
            &self,
            which: Side,
            opened: &mut Opened,
            buffer: &mut [u8],
        ) -> Result<(), SourceError> {
            let oc = |e| self.backend_error(which, e);
            let device = self.device(which);
            if !opened
                .capture
                .retrieve(&mut opened.decoded, 0)
                .map_err(oc)?
            {
                return Err(self.ended_or_vanished(which, "retrieve() failed"));
            }
            let decoded = &opened.decoded;
            let (w, h) = (self.config.width_px, self.config.height_px);
            let (cols, rows) = (decoded.cols(), decoded.rows());
            if (cols as u32, rows as u32) != (w, h) {
                return Err(SourceError::SizeMismatch {
                    which,
                    device: device.to_string(),
                    width_px: w,
                    height_px: h,
                    actual_width_px: cols.max(0) as u32,
                    actual_height_px: rows.max(0) as u32,
                });
            }
            let channels = decoded.channels();
            if decoded.depth() != CV_8U || !matches!(channels, 1 | 3 | 4) {
                return Err(SourceError::UnsupportedFormat {
                    which,
                    device: device.to_string(),
                    detail: format!(
                        "{channels}-channel frames of OpenCV depth {}",
                        decoded.depth()
                    ),
                });
            }
            let target = buffer.as_ptr();
            let mut grey =
                Mat::new_rows_cols_with_data_mut::<u8>(rows, cols, buffer).map_err(oc)?;
            match channels {
                1 => decoded.copy_to(&mut grey).map_err(oc)?,
                3 => imgproc::cvt_color_def(decoded, &mut grey, imgproc::COLOR_BGR2GRAY)
                    .map_err(oc)?,
                _ => imgproc::cvt_color_def(decoded, &mut grey, imgproc::COLOR_BGRA2GRAY)
                    .map_err(oc)?,
            }
            // `cvtColor` calls `create()` on its output: with the right size and type that is a
            // no-op, so it wrote into our buffer. Had it reallocated, the pixels would be in a
            // Mat about to be dropped: refuse rather than deliver a stale image.
            if grey.data() != target {
                return Err(SourceError::Backend {
                    which,
                    device: device.to_string(),
                    message:
                        "OpenCV reallocated the output instead of writing into the frame buffer"
                            .to_owned(),
                });
            }
            Ok(())
        }

        /// A failed grab/retrieve: the end of a file, or a camera that went away.
        fn ended_or_vanished(&self, which: Side, reason: &str) -> SourceError {
            let device = self.device(which);
            let reason = if let Device::Index(_) | Device::V4l2Path(_) = device {
                let path = match device {
                    Device::Index(i) => std::path::PathBuf::from(format!("/dev/video{i}")),
                    Device::V4l2Path(p) => p.clone(),
                    _ => unreachable!(),
                };
                if path.exists() {
                    format!(
                        "{reason} (the device node still exists: driver error or stalled stream)"
                    )
                } else {
                    format!("{reason} ({} is gone: unplugged?)", path.display())
                }
            } else {
                reason.to_owned()
            };
            SourceError::Vanished {
                which,
                device: device.to_string(),
                last_sequence: self.sequence,
                reason,
            }
        }

        /// Sleeps until the next frame is due under [`Pacing::Realtime`] (files only).
        fn pace(&mut self) {
            if self.config.pacing != Pacing::Realtime
                || (self.config.left.is_live() && self.config.right.is_live())
            {
                return;
            }
            let start = *self.paced_from.get_or_insert_with(Instant::now);
            let period = Duration::from_secs_f64(1.0 / self.config.rate_hz);
            let due = start + period.mul_f64(self.sequence as f64);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
    }

    /// What can be said about a device that did not open (OpenCV only says "not opened").
    fn why_not_open(device: &Device) -> String {
        let exists = |p: &Path, what: &str| {
            if p.exists() {
                format!(
                    "{} exists but OpenCV could not open it as {what}",
                    p.display()
                )
            } else {
                format!("{} does not exist", p.display())
            }
        };
        match device {
            Device::Index(i) => {
                let path = format!("/dev/video{i}");
                if Path::new(&path).exists() {
                    format!(
                        "{path} exists but could not be opened (busy, no permission, or not a capture device)"
                    )
                } else {
                    format!("{path} does not exist (camera not plugged in?)")
                }
            }
            Device::V4l2Path(p) => exists(p, "a V4L2 capture device (busy, no permission?)"),
            Device::VideoFile(p) => exists(p, "a video (unknown container or codec?)"),
            Device::ImageSequence(p) => format!(
                "no image matching the pattern {p} could be read (first file missing or not an image)"
            ),
        }
    }

    impl StereoSource for CameraSource {
        fn kind(&self) -> FrameSource {
            if self.config.left.is_live() || self.config.right.is_live() {
                FrameSource::Camera
            } else {
                FrameSource::Replay
            }
        }

        fn geometry(&self) -> FrameGeometry {
            FrameGeometry::mono8(self.config.width_px, self.config.height_px)
        }

        fn start(&mut self) -> Result<(), SourceError> {
            self.stop();
            let left = self.open(Side::Left)?;
            let right = self.open(Side::Right)?;
            self.opened = Some([left, right]);
            self.sequence = 0;
            self.paced_from = None;
            Ok(())
        }

        fn next_into(
            &mut self,
            left: &mut [u8],
            right: &mut [u8],
        ) -> Result<Option<CaptureInfo>, SourceError> {
            self.geometry().check_buffers(left, right)?;
            if self.opened.is_none() {
                return Err(SourceError::NotStarted);
            }
            self.pace();
            let mut opened = self.opened.take().expect("checked above");
            let result = self.grab_and_retrieve(&mut opened, left, right);
            self.opened = Some(opened);
            let info = result?;
            if info.is_some() {
                self.sequence += 1;
            }
            Ok(info.map(|(capture_ns, skew_ns)| CaptureInfo {
                sequence: self.sequence,
                capture_ns,
                skew_ns,
            }))
        }

        fn stop(&mut self) {
            if let Some(mut opened) = self.opened.take() {
                for o in &mut opened {
                    // Release errors have no one to be reported to: the device is going away.
                    let _ = o.capture.release();
                }
            }
        }
    }

    impl CameraSource {
        /// Grab both, timing each, then retrieve both: `(capture_ns, skew_ns)`, or `None` at the
        /// end of a file.
        fn grab_and_retrieve(
            &self,
            opened: &mut [Opened; 2],
            left: &mut [u8],
            right: &mut [u8],
        ) -> Result<Option<(u64, i64)>, SourceError> {
            let [l, r] = opened;
            let left_ok = l
                .capture
                .grab()
                .map_err(|e| self.backend_error(Side::Left, e))?;
            let left_ns = monotonic_now_ns();
            let right_ok = r
                .capture
                .grab()
                .map_err(|e| self.backend_error(Side::Right, e))?;
            let right_ns = monotonic_now_ns();
            for (ok, which) in [(left_ok, Side::Left), (right_ok, Side::Right)] {
                if !ok {
                    if self.device(which).is_live() {
                        return Err(self.ended_or_vanished(which, "grab() failed"));
                    }
                    // A file or sequence has ended; when one ends first there is no pair.
                    return Ok(None);
                }
            }
            self.retrieve_into(Side::Left, l, left)?;
            self.retrieve_into(Side::Right, r, right)?;
            let skew_ns = i64::try_from(right_ns - left_ns).unwrap_or(i64::MAX);
            Ok(Some((left_ns, skew_ns)))
        }
    }

    impl Drop for CameraSource {
        fn drop(&mut self) {
            self.stop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_parse_by_shape() {
        assert_eq!(Device::parse("left", "0").unwrap(), Device::Index(0));
        assert_eq!(
            Device::parse("left", " /dev/video2 ").unwrap(),
            Device::V4l2Path("/dev/video2".into())
        );
        assert_eq!(
            Device::parse("left", "run/left_%04d.png").unwrap(),
            Device::ImageSequence("run/left_%04d.png".into())
        );
        assert_eq!(
            Device::parse("left", "left.mkv").unwrap(),
            Device::VideoFile("left.mkv".into())
        );
        assert!(Device::parse("left", "").is_err());
        assert!(Device::parse("left", "99999999999").is_err());
        assert!(Device::Index(3).is_live() && !Device::VideoFile("a".into()).is_live());
    }

    #[test]
    fn configuration_is_validated_before_anything_opens() {
        let ok = CameraConfig::thesis(Device::Index(0), Device::Index(1));
        assert!(ok.validate().is_ok());
        let same = CameraConfig::thesis(Device::Index(0), Device::Index(0));
        assert!(matches!(same.validate(), Err(SourceError::Config { key, .. }) if key == "right"));
        let slow = CameraConfig {
            rate_hz: 0.0,
            ..ok.clone()
        };
        assert!(
            matches!(slow.validate(), Err(SourceError::Config { key, .. }) if key == "rate_hz")
        );
        let huge = CameraConfig {
            width_px: 5000,
            ..ok.clone()
        };
        assert!(
            matches!(CameraSource::new(huge), Err(SourceError::Config { key, .. }) if key == "width_px")
        );
    }

    #[cfg(not(feature = "opencv"))]
    #[test]
    fn without_opencv_the_source_says_how_to_get_it() {
        let err = CameraSource::new(CameraConfig::thesis(Device::Index(0), Device::Index(1)))
            .unwrap_err();
        assert_eq!(err, SourceError::BuiltWithoutOpenCv);
        assert!(err.to_string().contains("--features opencv"));
        assert!(err.to_string().contains("scripts/install-opencv.sh"));
    }

    #[cfg(feature = "opencv")]
    #[test]
    fn a_missing_camera_is_a_clear_open_error_not_a_hang() {
        use crate::source::{Side, StereoSource};
        // Index 63: no machine this runs on has 64 cameras.
        let mut source =
            CameraSource::new(CameraConfig::thesis(Device::Index(63), Device::Index(62))).unwrap();
        let err = source.start().unwrap_err();
        match &err {
            SourceError::Open { which, reason, .. } => {
                assert_eq!(*which, Side::Left);
                assert!(reason.contains("/dev/video63"), "{reason}");
            }
            other => panic!("expected Open, got {other:?}"),
        }
        let mut buf = vec![0u8; 640 * 480];
        let mut buf2 = vec![0u8; 640 * 480];
        assert_eq!(
            source.next_into(&mut buf, &mut buf2),
            Err(SourceError::NotStarted)
        );
        let missing_file = CameraConfig::thesis(
            Device::VideoFile("/nonexistent/left.mkv".into()),
            Device::VideoFile("/nonexistent/right.mkv".into()),
        );
        let err = CameraSource::new(missing_file)
            .unwrap()
            .start()
            .unwrap_err();
        assert!(
            err.to_string()
                .contains("/nonexistent/left.mkv does not exist"),
            "{err}"
        );
    }
}
