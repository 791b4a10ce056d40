//! # momac-calibrate
//!
//! Stereo calibration from checkerboard image pairs, written as momac's rig file — what the
//! thesis did with Bouguet's Matlab toolbox (§4.3, Table 7.1), done here with OpenCV
//! (feature `opencv`) and run as `momac calibrate`.
//!
//! The pipeline ([`calibrate`]): for every left/right pair ([`pairs`]), find the board's inner
//! corners (`findChessboardCorners`) and refine them (`cornerSubPix`); calibrate each camera
//! on every image where its board was found (`calibrateCamera`, skew 0 and `k3` fixed at 0:
//! momac's model is Bouguet's `kc = [k1, k2, p1, p2]`); then the extrinsics on the pairs found
//! in both (`stereoCalibrate`, intrinsics fixed). The result ([`Calibration`]) converts to
//! Bouguet's parameters ([`convert`]) and is written in the exact format of `config/rig.toml`
//! ([`rig_file`]), with the per-camera and stereo reprojection RMS in its header. Pairs that
//! could not be used are listed with the reason ([`Rejected`]); fewer usable pairs than
//! [`CalibrateOptions::min_pairs`] is an error.
//!
//! The camera's pose on the arm (eq 7.22, `arm_from_left`) is not something a checkerboard
//! can measure: it is taken from [`CalibrateOptions::arm_from_left`] (by default the
//! thesis's mounting) and the file says so.
//!
//! Without the `opencv` feature this crate still holds the rig-file writer, the
//! OpenCV ↔ Bouguet conversion and the [`synthetic`] checkerboard renderer; [`calibrate`]
//! returns [`CalibrateError::BuiltWithoutOpenCv`].
//!
//! ```
//! use momac_calibrate::{Board, CalibrateOptions};
//!
//! let board = Board::parse("9x6", 30.0)?; // inner corners, 30 mm squares
//! let options = CalibrateOptions::new(board);
//! assert_eq!(options.min_pairs, 8);
//! # #[cfg(not(feature = "opencv"))]
//! assert!(matches!(
//!     momac_calibrate::calibrate(&[], &options, |_| {}),
//!     Err(momac_calibrate::CalibrateError::BuiltWithoutOpenCv)
//! ));
//! # Ok::<(), momac_calibrate::CalibrateError>(())
//! ```
#![warn(missing_docs)]

use std::path::PathBuf;

use momac_types::geometry::StereoRig;
use momac_types::geometry::rig::{THESIS_ARM_FROM_LEFT, isometry_from_rows};
use nalgebra::Isometry3;

mod board;
pub mod convert;
pub mod pairs;
pub mod rig_file;
pub mod synthetic;

#[cfg(feature = "opencv")]
mod pipeline;

pub use board::Board;
pub use pairs::{FoundPairs, ImagePair, pairs_from_dirs, pairs_in_dir};

/// A pair (or image) that could not be used, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rejected {
    /// The pair's name.
    pub name: String,
    /// Why, e.g. `left: board 9x6 not found`.
    pub reason: String,
}

impl std::fmt::Display for Rejected {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.name, self.reason)
    }
}

/// What went wrong. Messages start with `calibrate:` and name the file or the pairs.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CalibrateError {
    /// This build has no OpenCV.
    #[error(
        "calibrate: built without OpenCV: rebuild with --features opencv; see scripts/install-opencv.sh"
    )]
    BuiltWithoutOpenCv,
    /// The board description is unusable.
    #[error("calibrate: board {0}")]
    Board(String),
    /// No image was found where images were expected.
    #[error("calibrate: {0}")]
    NoImages(String),
    /// Two files of one folder pair with the same partner.
    #[error("calibrate: ambiguous pairing: {0}")]
    Ambiguous(String),
    /// A file or folder could not be read or written.
    #[error("calibrate: {}: {message}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The system's message.
        message: String,
    },
    /// Not enough pairs had the board found in both images.
    #[error(
        "calibrate: only {usable} usable pair(s), at least {required} needed; not used:{}",
        rejected_list(.rejected)
    )]
    TooFewPairs {
        /// Pairs with the board found in both images.
        usable: usize,
        /// [`CalibrateOptions::min_pairs`].
        required: usize,
        /// Every pair that was not used, with the reason.
        rejected: Vec<Rejected>,
    },
    /// OpenCV failed.
    #[error("calibrate: OpenCV {stage}: {message}")]
    OpenCv {
        /// What was being done.
        stage: String,
        /// OpenCV's message.
        message: String,
    },
    /// OpenCV's result cannot be expressed in momac's camera model.
    #[error("calibrate: result not representable in momac's rig file: {0}")]
    NotRepresentable(String),
}

fn rejected_list(rejected: &[Rejected]) -> String {
    if rejected.is_empty() {
        return " none".to_owned();
    }
    rejected.iter().map(|r| format!("\n  {r}")).collect()
}

/// What the calibration needs besides the images.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrateOptions {
    /// The board.
    pub board: Board,
    /// The image size every image must have; `None`: the first image's.
    pub image_size_px: Option<(u32, u32)>,
    /// Fewest pairs with the board found in both images (default 8; Bouguet recommends 15–20
    /// views with varied tilts).
    pub min_pairs: usize,
    /// The left camera's pose on the arm base (eq 7.22), written to the rig file unchanged:
    /// a checkerboard does not measure it. Default: the thesis's.
    pub arm_from_left: Isometry3<f64>,
    /// Whether `stereoCalibrate` refines both cameras' intrinsics together with the
    /// extrinsics (as Bouguet's stereo calibration does) instead of holding the per-camera
    /// results. Joint refinement uses the rigid link between the cameras as one more
    /// constraint on each; default on.
    pub refine_intrinsics_in_stereo: bool,
}

impl CalibrateOptions {
    /// Defaults for `board`: any image size, 8 pairs, the thesis's mounting.
    pub fn new(board: Board) -> Self {
        Self {
            board,
            image_size_px: None,
            min_pairs: 8,
            arm_from_left: isometry_from_rows(&THESIS_ARM_FROM_LEFT)
                .expect("eq 7.22 is a rigid transform"),
            refine_intrinsics_in_stereo: true,
        }
    }
}

/// How one pair went, reported as it is processed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PairReport {
    /// The pair's name.
    pub name: String,
    /// The left image: corners found, or why not.
    pub left: Result<usize, String>,
    /// The right image.
    pub right: Result<usize, String>,
}

impl PairReport {
    /// Whether the board was found in both images (the pair enters the stereo calibration).
    pub fn is_stereo(&self) -> bool {
        self.left.is_ok() && self.right.is_ok()
    }

    /// Why the pair is not used for the stereo calibration, if it is not.
    pub fn rejection(&self) -> Option<Rejected> {
        let mut reasons = Vec::new();
        if let Err(e) = &self.left {
            reasons.push(format!("left: {e}"));
        }
        if let Err(e) = &self.right {
            reasons.push(format!("right: {e}"));
        }
        if reasons.is_empty() {
            return None;
        }
        if self.left.is_ok() {
            reasons.push("(left image used for the left intrinsics only)".into());
        } else if self.right.is_ok() {
            reasons.push("(right image used for the right intrinsics only)".into());
        }
        Some(Rejected {
            name: self.name.clone(),
            reason: reasons.join("; "),
        })
    }
}

/// Progress over the images: called once per pair, after it was processed.
#[derive(Debug, Clone, Copy)]
pub struct Progress<'a> {
    /// This pair's position, from 1.
    pub index: usize,
    /// Number of pairs.
    pub total: usize,
    /// What was found.
    pub report: &'a PairReport,
}

/// A finished calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The calibrated rig (with [`CalibrateOptions::arm_from_left`] as its mounting).
    pub rig: StereoRig,
    /// The board used.
    pub board: Board,
    /// Image size, px.
    pub image_size_px: (u32, u32),
    /// Left camera's reprojection RMS from its own calibration (`calibrateCamera` over every
    /// left image with the board found, before the stereo step), px.
    pub left_rms_px: f64,
    /// Right camera's reprojection RMS from its own calibration, px.
    pub right_rms_px: f64,
    /// Stereo reprojection RMS over both cameras of the stereo pairs, px.
    pub stereo_rms_px: f64,
    /// Images used for the left intrinsics.
    pub left_views: usize,
    /// Images used for the right intrinsics.
    pub right_views: usize,
    /// Pairs used for the extrinsics, by name.
    pub stereo_pairs: Vec<String>,
    /// Pairs not used for the extrinsics, with the reason (includes unpaired images).
    pub rejected: Vec<Rejected>,
}

impl Calibration {
    /// The rig file's text (format of `config/rig.toml`), its header saying how it was made.
    pub fn rig_file_text(&self) -> String {
        let mut comments = vec![
            "momac stereo rig, written by `momac calibrate` (OpenCV 4 findChessboardCorners +"
                .to_owned(),
            "cornerSubPix, calibrateCamera per camera, stereoCalibrate), in Bouguet's convention"
                .to_owned(),
            "(thesis Table 7.1).".to_owned(),
            format!(
                "Board: {}; images {}x{} px.",
                self.board, self.image_size_px.0, self.image_size_px.1
            ),
            format!(
                "Reprojection RMS: left {:.4} px ({} views), right {:.4} px ({} views), stereo {:.4} px ({} pairs).",
                self.left_rms_px,
                self.left_views,
                self.right_rms_px,
                self.right_views,
                self.stereo_rms_px,
                self.stereo_pairs.len()
            ),
        ];
        if self.rejected.is_empty() {
            comments.push("Every pair was used.".to_owned());
        } else {
            comments.push(format!(
                "Not used for the stereo extrinsics ({}):",
                self.rejected.len()
            ));
            comments.extend(self.rejected.iter().map(|r| format!("  {r}")));
        }
        comments.push(
            "arm_from_left (eq 7.22) is not measured by a checkerboard: it was given to the tool."
                .to_owned(),
        );
        rig_file::rig_file_text(&self.rig, &comments)
    }

    /// Writes [`Calibration::rig_file_text`] to `path`.
    ///
    /// # Errors
    ///
    /// [`CalibrateError::Io`].
    pub fn write(&self, path: &std::path::Path) -> Result<(), CalibrateError> {
        std::fs::write(path, self.rig_file_text()).map_err(|e| CalibrateError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }
}

/// Calibrates the rig from `pairs` (see the crate doc), calling `progress` after each pair.
///
/// # Errors
///
/// [`CalibrateError::TooFewPairs`] (listing every pair not used and why),
/// [`CalibrateError::OpenCv`], [`CalibrateError::NotRepresentable`];
/// [`CalibrateError::BuiltWithoutOpenCv`] without the `opencv` feature.
#[cfg(feature = "opencv")]
pub fn calibrate(
    pairs: &[ImagePair],
    options: &CalibrateOptions,
    progress: impl FnMut(&Progress<'_>),
) -> Result<Calibration, CalibrateError> {
    pipeline::calibrate(pairs, options, progress)
}

/// Calibrates the rig from `pairs` — not in this build.
///
/// # Errors
///
/// Always [`CalibrateError::BuiltWithoutOpenCv`].
#[cfg(not(feature = "opencv"))]
pub fn calibrate(
    pairs: &[ImagePair],
    options: &CalibrateOptions,
    progress: impl FnMut(&Progress<'_>),
) -> Result<Calibration, CalibrateError> {
    let _ = (pairs, options, progress);
    Err(CalibrateError::BuiltWithoutOpenCv)
}

/// Whether this build can calibrate (was built with the `opencv` feature).
pub const HAS_OPENCV: bool = cfg!(feature = "opencv");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejections_say_which_side_and_what_was_still_used() {
        let r = PairReport {
            name: "07".into(),
            left: Ok(54),
            right: Err("board 9x6 not found".into()),
        };
        assert!(!r.is_stereo());
        let rej = r.rejection().unwrap();
        assert_eq!(
            rej.to_string(),
            "07: right: board 9x6 not found; (left image used for the left intrinsics only)"
        );
        let ok = PairReport {
            name: "01".into(),
            left: Ok(54),
            right: Ok(54),
        };
        assert!(ok.is_stereo() && ok.rejection().is_none());
    }

    #[test]
    fn too_few_pairs_lists_every_rejected_pair() {
        let err = CalibrateError::TooFewPairs {
            usable: 1,
            required: 8,
            rejected: vec![Rejected {
                name: "03".into(),
                reason: "left: board 9x6 not found".into(),
            }],
        };
        assert_eq!(
            err.to_string(),
            "calibrate: only 1 usable pair(s), at least 8 needed; not used:\n  03: left: board 9x6 not found"
        );
    }

    #[cfg(not(feature = "opencv"))]
    #[test]
    fn without_opencv_calibrate_says_how_to_get_it() {
        let options = CalibrateOptions::new(Board::new(9, 6, 30.0).unwrap());
        let err = calibrate(&[], &options, |_| {}).unwrap_err();
        assert_eq!(err, CalibrateError::BuiltWithoutOpenCv);
        assert!(err.to_string().contains("--features opencv"));
        const { assert!(!HAS_OPENCV) };
    }
}
