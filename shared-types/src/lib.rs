//! # momac-types
//!
//! The API boundary between momac's processes. Everything one process hands another lives here:
//!
//! - [`msg`]: the shared-memory messages (`#[repr(C)]`, plain data, iceoryx2 `ZeroCopySend`), one
//!   module per channel with its service name and QoS beside the type, and the [`msg::Trace`]
//!   header every message carries so any downstream process can compute per-stage latency;
//! - [`config`]: the robot, rig, controller and timing files, loaded in two stages (serde reads a
//!   raw struct, `validate` checks ranges and consistency) with errors that name file, key and line;
//! - [`geometry`]: the robot and camera model every process must agree on (camera projection and
//!   undistortion, frame transforms, arm and drive kinematics).
//!
//! ```
//! use momac_types::geometry::{StereoRig, Pixel};
//! use nalgebra::Point3;
//!
//! let rig = StereoRig::thesis(); // Table 7.1
//! let p_left = Point3::new(100.0, 50.0, 800.0); // mm, left camera frame
//! let px = rig.left.project(&p_left).unwrap();
//! let ray = rig.left.undistort(px).unwrap();
//! assert!((ray.x - 0.125).abs() < 1e-9 && (ray.y - 0.0625).abs() < 1e-9);
//! let p_arm = rig.to_arm(&p_left); // eq 7.22
//! assert!((p_arm.x - 882.0).abs() < 1e-9);
//! # let _ = Pixel::new(0.0, 0.0);
//! ```
#![warn(missing_docs)]

pub mod config;
pub mod display;
pub mod geometry;
pub mod msg;
pub mod thesis;
