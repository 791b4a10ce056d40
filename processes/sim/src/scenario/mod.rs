//! Scenario files and the world around the robot: where the robot starts, the target (an LED)
//! and how it moves, the bright distractors the cameras also see, and the grasp.
//!
//! - [`Scenario`], read from `config/scenarios/*.toml` by [`load_scenario`] /
//!   [`parse_scenario`] in the two stages of `momac_types::config` (serde with unknown keys
//!   refused, then validation naming file, key and line); an optional top-level
//!   `camera_profile = "NAME"` picks the simulated cameras' profile of `sim.toml` for the run
//!   (checked against `sim.toml` by `momac_types::config::CameraProfiles::for_scenario`;
//!   `capture` renders with it);
//! - [`Motion`] / [`Trajectory`]: static, line, circle or waypoints, in closed form of the sim
//!   time;
//! - [`World`]: steps the target along with the robot's state ([`RobotTruth`], from the body
//!   simulation), applies the grasp rule and builds the
//!   [`WorldTruth`](momac_types::msg::WorldTruth) message the camera renderer and the recorder
//!   read.
//!
//! ```
//! use momac_sim::scenario::{parse_scenario, GraspEvent, RobotTruth, World};
//! use momac_types::config::RobotConfig;
//! use momac_types::geometry::Pose2;
//! use std::path::Path;
//!
//! let text = r#"
//! name = "doc"
//! description = "A ball right at the wrist of a robot at the origin."
//! time_limit_s = 60.0
//! distractors = []
//! [robot]
//! start = { x_mm = 0.0, y_mm = 0.0, heading_deg = 0.0 }
//! arm_start_deg = [0.0, 0.0]
//! [target]
//! shape = "sphere"
//! position_mm = [700.0, 0.0, 250.0]
//! radius_mm = 10.0
//! [motion]
//! kind = "static"
//! [grasp]
//! tolerance_mm = 20.0
//! closed_below_rad = 0.1
//! pitch_deg = 0.0
//! pitch_tolerance_deg = 180.0
//! "#;
//! let scenario = parse_scenario(text, Path::new("doc.toml"))?;
//! let mut world = World::new(&scenario, &RobotConfig::default());
//!
//! // Arm straight out: the wrist is 150 + 550 = 700 mm ahead of the axle, 250 mm up.
//! let mut robot = RobotTruth { pose: Pose2::default(), joint_rad: [0.0, 0.0], gripper_rad: [0.0, 0.0, 0.8] };
//! assert_eq!(world.step(0.00, &robot), None);        // fingers open
//! robot.gripper_rad[2] = 0.0;
//! assert!(matches!(world.step(0.01, &robot), Some(GraspEvent::Grasped { .. })));
//!
//! // Drive 100 mm forward: the ball comes along.
//! robot.pose.x_mm = 100.0;
//! world.step(0.02, &robot);
//! let truth = world.truth(&robot, 20_000_000, 123, [0.0, 0.0]);
//! assert!(truth.is_grasped());
//! assert!((truth.target_world_mm[0] - 800.0).abs() < 1e-9);
//! # Ok::<(), momac_types::config::ConfigError>(())
//! ```

mod file;
mod motion;
mod world;

pub use file::{
    DEFAULT_SCENARIO_PATH, Distractor, GraspSpec, MAX_TARGET_SPEED_MM_S, Scenario, TargetShape,
    TargetSpec, load_scenario, load_scenario_for, parse_scenario, validate_scenario,
};
pub use motion::{Direction, Motion, Trajectory};
pub use world::{GraspEvent, RobotTruth, World};

#[cfg(test)]
mod tests;
