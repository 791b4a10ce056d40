//! Configuration files: `robot.toml`, `rig.toml`, `controller.toml`, `timing.toml`, the
//! serial line's `serial.toml`, and the simulated cameras' profiles in `sim.toml`.
//!
//! Two stages, as ripgrep's `LowArgs → HiArgs`: serde reads a raw struct that mirrors the file
//! (unknown and missing keys are errors: no value silently falls back to a default), then
//! validation turns it into the typed config, checking ranges and fields against each other.
//! Every error names the file, the key and its line:
//!
//! ```
//! use momac_types::config::{parse_timing, Source};
//!
//! let text = "frame_period_ms = 33.3\ncontrol_period_ms = 50.0\ncommand_timeout_periods = 3\n\
//!             firmware_watchdog_ms = 250.0\nstats_period_ms = 1000.0\n";
//! let err = parse_timing(&Source::from_text("timing.toml", text)).unwrap_err();
//! assert!(err.to_string().starts_with("timing.toml:2: `control_period_ms`: must not exceed"));
//! ```

mod camera_profile_file;
mod controller_file;
mod rig_file;
mod robot_file;
mod rules;
mod serial_file;
mod set;
mod source;
mod timing_file;
pub mod tunable;
mod typed;

pub use camera_profile_file::{
    CameraProfile, CameraProfiles, MAX_BLUR_SAMPLES, MAX_FLOOR_HIGHLIGHTS, MAX_LAMPS,
    load_camera_profiles, parse_camera_profiles,
};
pub use controller_file::{MAX_GAIN, parse_controller};
pub use rig_file::parse_rig;
pub use robot_file::parse_robot;
pub use serial_file::{STANDARD_BAUDS, SerialConfig, parse_serial};
pub use set::{
    Config, ConfigPaths, load_controller, load_rig, load_robot, load_serial, load_timing,
};
pub use source::{Checker, ConfigError, IN_CODE, Problem, Source};
pub use timing_file::parse_timing;
pub use typed::*;

#[cfg(test)]
mod tests;
