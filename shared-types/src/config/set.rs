//! All four files of a run, loaded together and checked against each other.

use std::path::{Path, PathBuf};

use super::controller_file::parse_controller;
use super::rig_file::parse_rig;
use super::robot_file::parse_robot;
use super::source::{Checker, ConfigError, Source};
use super::timing_file::parse_timing;
use super::typed::{ControllerConfig, ReferenceColumn, RigConfig, RobotConfig, TimingConfig};

/// Where the four files are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigPaths {
    /// `robot.toml`.
    pub robot: PathBuf,
    /// `rig.toml`.
    pub rig: PathBuf,
    /// `controller.toml`.
    pub controller: PathBuf,
    /// `timing.toml`.
    pub timing: PathBuf,
}

impl ConfigPaths {
    /// The four files by their default names in one folder.
    pub fn in_dir(dir: impl AsRef<Path>) -> Self {
        let dir = dir.as_ref();
        Self {
            robot: dir.join("robot.toml"),
            rig: dir.join("rig.toml"),
            controller: dir.join("controller.toml"),
            timing: dir.join("timing.toml"),
        }
    }
}

/// The validated configuration of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// The robot.
    pub robot: RobotConfig,
    /// The stereo rig.
    pub rig: RigConfig,
    /// Vision and control parameters.
    pub controller: ControllerConfig,
    /// Loop periods and watchdogs.
    pub timing: TimingConfig,
}

/// Loads and validates `robot.toml`.
pub fn load_robot(path: impl AsRef<Path>) -> Result<RobotConfig, ConfigError> {
    parse_robot(&Source::read(path)?)
}

/// Loads and validates `rig.toml`.
pub fn load_rig(path: impl AsRef<Path>) -> Result<RigConfig, ConfigError> {
    parse_rig(&Source::read(path)?)
}

/// Loads and validates `controller.toml`.
pub fn load_controller(path: impl AsRef<Path>) -> Result<ControllerConfig, ConfigError> {
    parse_controller(&Source::read(path)?)
}

/// Loads and validates `serial.toml`.
pub fn load_serial(path: impl AsRef<Path>) -> Result<super::SerialConfig, ConfigError> {
    super::parse_serial(&Source::read(path)?)
}

/// Loads and validates `timing.toml`.
pub fn load_timing(path: impl AsRef<Path>) -> Result<TimingConfig, ConfigError> {
    parse_timing(&Source::read(path)?)
}

impl Config {
    /// Loads all four files and checks them against each other.
    pub fn load(paths: &ConfigPaths) -> Result<Self, ConfigError> {
        let robot_src = Source::read(&paths.robot)?;
        let controller_src = Source::read(&paths.controller)?;
        let config = Config {
            robot: parse_robot(&robot_src)?,
            rig: load_rig(&paths.rig)?,
            controller: parse_controller(&controller_src)?,
            timing: load_timing(&paths.timing)?,
        };
        config.cross_check(&controller_src)?;
        Ok(config)
    }

    /// Consistency between files; problems are reported against `controller.toml`, the file
    /// whose values depend on the others.
    pub(super) fn cross_check(&self, controller_src: &Source) -> Result<(), ConfigError> {
        let mut c = Checker::default();
        let reach = self.robot.arm().reach_mm();
        let p = &self.controller.platform;
        // The platform stops at d_r (a floor-plane distance from the arm base): the arm must
        // reach that far, or the robot parks where it cannot grip.
        c.require(
            p.stop_distance_mm < reach,
            "platform.stop_distance_mm",
            || {
                format!(
                    "must be below the arm's reach l1 + l2 = {reach} mm from robot.toml (got {})",
                    p.stop_distance_mm
                )
            },
        );
        // The search rotation turns in place with rim speeds ±ω·b/2 (eq 7.30): no faster than
        // the angular law may turn the platform (Δw_max), a speed the wheels are known to take.
        let track_mm = self.robot.drive().track_width_mm;
        let rate = self.controller.search.turn_rate_rad_s();
        let rim_mm_s = 0.5 * rate * track_mm;
        c.require(
            rim_mm_s <= p.max_turn_mm_s + 1e-9,
            "search.turn_rate_deg_s",
            || {
                format!(
                    "{:.1}°/s needs rim speeds of ±{rim_mm_s:.1} mm/s with robot.toml's {track_mm} mm track, above platform.max_turn_mm_s = {} mm/s (at most {:.1}°/s)",
                    rate.to_degrees(),
                    p.max_turn_mm_s,
                    (2.0 * p.max_turn_mm_s / track_mm).to_degrees(),
                )
            },
        );
        if let ReferenceColumn::Fixed { column_px } = p.reference_column {
            let width = self.rig.left.width_px as f64;
            c.require((0.0..width).contains(&column_px), "platform.fixed_column_px", || {
                format!("must be inside the left image, 0..{width} px from rig.toml (got {column_px})")
            });
        }
        c.finish(controller_src, || ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::StereoRig;

    fn repo_config() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config")
    }

    #[test]
    fn shipped_files_are_the_thesis_defaults() {
        let cfg =
            Config::load(&ConfigPaths::in_dir(repo_config())).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(cfg.robot, RobotConfig::default());
        assert_eq!(cfg.controller, ControllerConfig::default());
        assert_eq!(cfg.timing, TimingConfig::default());
        let thesis = StereoRig::thesis();
        assert_eq!(cfg.rig.left, thesis.left);
        assert_eq!(cfg.rig.right, thesis.right);
        // From the same numbers through the same code: bit-identical.
        assert_eq!(cfg.rig.right_from_left, thesis.right_from_left);
        assert_eq!(cfg.rig.arm_from_left, thesis.arm_from_left);
    }

    #[test]
    fn thesis_timing_file_is_180_over_60() {
        let t =
            load_timing(repo_config().join("timing-thesis.toml")).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(t, TimingConfig::thesis());
    }
}
