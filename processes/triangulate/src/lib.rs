//! # momac-triangulate
//!
//! The library of the `triangulate` process: where the target is, in 3-D, from the two blob
//! centroids `segment` found (SPEC §4, thesis §4.4 and §7.2).
//!
//! - [`triangulation`]: undistortion of both centroids with the shared camera model
//!   ([`Camera::undistort`](momac_types::geometry::Camera::undistort)), then either the
//!   standard midpoint triangulation (eq 4.13–4.16, 7.3–7.6) or the thesis's planar-projection
//!   method (eq 7.7–7.19, eq 7.12 corrected), selectable at run time; the point in the left
//!   camera frame `FL` and, by eq 7.22, in the arm frame `Fm`. Degenerate rays are a flag,
//!   never a NaN; so is a pair the rig's geometry rules out ([`Plausibility`]: off the
//!   epipolar line, beyond the range, below the floor, above the ceiling).
//! - [`predict`]: latency compensation (eq 7.33–7.36) on measured capture timestamps: hold,
//!   the thesis's linear extrapolation, a constant-velocity Kalman filter and an alpha-beta
//!   filter; and the eq 7.36 re-projection of a predicted point to an image column.
//! - [`skew`]: the right blob moved to the left image's instant with its tracked image
//!   velocity, for cameras that are not exposed together (`BlobPair::left_right_skew_ns`).
//! - [`stage`]: [`Triangulate`], the stage itself: `BlobPair` in, `TargetEstimate` out. It
//!   knows nothing of IPC (this crate does not depend on iceoryx2); the process binary's
//!   harness moves the messages and stamps `Stage::Triangulate`.
//!
//! ```
//! use momac_triangulate::Triangulate;
//! use momac_types::config::ControllerConfig;
//! use momac_types::geometry::{ArmMount, Pixel, StereoRig};
//! use momac_types::msg::estimate::flags;
//! use momac_types::msg::{BlobPair, CameraBlob, Trace};
//! use nalgebra::Point3;
//!
//! let rig = StereoRig::thesis(); // Table 7.1
//! let target_left_mm = Point3::new(50.0, 20.0, 900.0);
//! let blob = |px: Pixel| CameraBlob {
//!     seen: 1,
//!     m00: 20.0,
//!     centroid_u_px: px.u,
//!     centroid_v_px: px.v,
//!     major_axis_px: 3.0,
//!     minor_axis_px: 3.0,
//!     ..CameraBlob::default()
//! };
//! let pair = BlobPair {
//!     trace: Trace::for_frame(1, 1_000_000_000),
//!     left: blob(rig.left.project(&target_left_mm).unwrap()),
//!     right: blob(rig.right.project(&rig.to_right(&target_left_mm)).unwrap()),
//!     left_right_skew_ns: 0,
//! };
//!
//! let config = ControllerConfig::default();
//! let mut stage = Triangulate::new(rig.clone(), &config, ArmMount::THESIS_ASSUMED)?;
//! let estimate = stage.step(&pair);
//! assert!(estimate.is_valid() && estimate.has(flags::SEEN_LEFT | flags::SEEN_RIGHT));
//! assert!((estimate.point_left_mm[2] - 900.0).abs() < 1e-6);
//! let arm = rig.to_arm(&target_left_mm); // eq 7.22
//! assert!((estimate.point_arm_mm[0] - arm.x).abs() < 1e-6);
//! # Ok::<(), momac_triangulate::ConfigError>(())
//! ```
#![warn(missing_docs)]

pub mod predict;
pub mod skew;
pub mod stage;
pub mod triangulation;

#[cfg(test)]
mod robustness_tests;
#[cfg(test)]
mod test_noise;

pub use predict::{
    MotionPredictor, Prediction, UpdateOutcome, left_column_of_arm_point_px, reproject_column_px,
};
pub use skew::{SkewCompensator, SkewOutcome};
pub use stage::{ConfigError, Triangulate};
pub use triangulation::{
    Implausible, NoSolution, Outcome, Plausibility, StereoPoint, TriangulationFailure, Triangulator,
};
