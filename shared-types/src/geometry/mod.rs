//! The robot and camera model every process shares: camera projection and its inverse, rigid
//! frame transforms, arm kinematics and potentiometer calibration, differential-drive kinematics.
//!
//! Written once here so that `triangulate`, `control`, `sim` and the `capture` renderer agree
//! to the last bit on what a pixel, a joint angle or a wheel speed means.

pub mod arm;
pub mod camera;
pub mod drive;
pub mod frames;
pub mod rig;

pub use arm::{ArmGeometry, JointAngles, OutOfReach, PotCalibration};
pub use camera::{Camera, Distortion, Pixel};
pub use drive::{DeadReckoning, DriveGeometry, Pose2};
pub use frames::ArmMount;
pub use rig::StereoRig;
