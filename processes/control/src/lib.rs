//! # momac-control
//!
//! The control stage of momac (thesis §7.3–§7.5, SPEC §5–§7): every control period it turns
//! the latest target estimate (`vision/estimate`, in the arm frame `Fm`) into one
//! [`ActuatorCommand`](momac_types::msg::ActuatorCommand) (`control/command`): wheel rim
//! speeds, joint references in potentiometer counts, gripper servo pulses, the sequencer phase
//! and flags.
//!
//! The library knows nothing of IPC (it does not depend on iceoryx2): the `control` binary
//! reads the estimate, calls [`Controller::step`] and publishes the result. One module per job:
//!
//! - [`platform`]: the angular law (eq 7.31, saturation corrected, turn sign fixed to turn
//!   *toward* the target — see the module docs), the linear law (eq 7.32) and the wheel mixing
//!   (eq 7.30);
//! - [`reference`](mod@reference): the reference column `C_r`, fixed (thesis) or from the target's depth,
//!   and `C_T` re-projected from the point (eq 7.36);
//! - [`arm`]: target → arm plane → IK (eq 7.37–7.39) → ADC counts (eq 6.10–6.11), wrist pitch
//!   (eq 3.43–3.45), roll (eq 3.47), fingers;
//! - [`workspace`]: the workspace function `α` (eq 7.52–7.54) and the cooperative sharing
//!   (eq 7.55–7.56);
//! - [`sequencer`]: `Search → Approach → Reach → Grip → Gripped`, plus `Lost`, as a pure
//!   state machine (Tables 7.2–7.3), with the search rotation and the platform tracking the
//!   target through Reach and Grip;
//! - [`prediction`]: where latency compensation plugs in, before `step`;
//! - [`Controller`]: the facade that wires them together, and its [`Verdict`] on a target
//!   that can never be gripped.
//!
//! All geometry (IK/FK, calibration lines, camera projection, frames) is the shared model of
//! `momac_types::geometry`, so `control`, `triangulate` and `sim` agree on every number.
//!
//! **Prediction** (eq 7.33–7.36) is not done inside [`Controller::step`], which is a pure
//! function of the estimate it is given: `triangulate` filters the velocity, and the `control`
//! binary moves each estimate to the instant the command will act ([`prediction::extrapolate`])
//! before calling `step`. Because `C_T` is re-projected from the point, a predicted point also
//! predicts the column.
//!
//! ```
//! use momac_control::Controller;
//! use momac_types::config::{ControllerConfig, RobotConfig};
//! use momac_types::geometry::StereoRig;
//! use momac_types::msg::{command::flags, estimate, Phase, TargetEstimate, Trace};
//! use nalgebra::Point3;
//!
//! let rig = StereoRig::thesis();
//! let mut control =
//!     Controller::new(&RobotConfig::default(), &rig, &ControllerConfig::default());
//!
//! // Nothing seen yet: the platform turns in place to look for the target (left by default).
//! let cmd = control.step(0, None);
//! assert_eq!(cmd.phase(), Some(Phase::Search));
//! let [left, right] = cmd.wheel_rim_mm_s;
//! assert!(!cmd.has(flags::STOP) && right > 0.0 && left == -right);
//!
//! // A target 1.2 m ahead, 150 mm right of the arm plane, on a stand 150 mm above the floor.
//! let target = Point3::new(1200.0, -100.0, 150.0); // Fm: x forward, y up, z right, mm
//! let p_left = rig.arm_to_left(&target);
//! let px = rig.left.project(&p_left).unwrap();
//! let est = TargetEstimate {
//!     trace: Trace::for_frame(1, 40_000_000),
//!     flags: estimate::flags::VALID | estimate::flags::SEEN_LEFT | estimate::flags::SEEN_RIGHT,
//!     point_left_mm: p_left.coords.into(),
//!     point_arm_mm: target.coords.into(),
//!     left_centroid_px: [px.u, px.v],
//!     elongation: 1.0,
//!     ..TargetEstimate::default()
//! };
//! let cmd = control.step(60_000_000, Some(&est));
//! assert_eq!(cmd.phase(), Some(Phase::Approach));
//! let [left, right] = cmd.wheel_rim_mm_s;
//! assert!(left > right, "turns right, toward the target");
//! assert!(cmd.has(flags::OUT_OF_REACH) && !cmd.has(flags::ARM_ACTIVE));
//! assert_eq!(cmd.sequence, 2);
//! ```
#![warn(missing_docs)]

pub mod arm;
mod controller;
pub mod platform;
pub mod prediction;
pub mod reference;
pub mod sequencer;
pub mod workspace;

pub use controller::{Controller, UNCOMMANDED_JOINT_COUNTS, Verdict, reachable_height_band_mm};
