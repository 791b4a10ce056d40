//! # momac-sim
//!
//! The simulated robot: what sits on the other end of the serial line in place of the thesis's
//! main controller, its four servo nodes and the mechanics they drive. The `sim` process
//! (`processes/sim/bin`) wires these together; this library has no IPC (it does not depend on
//! iceoryx2) and every part is tested on its own.
//!
//! - [`firmware`]: the servo nodes' laws in the integer fixed point a PIC uses — the discrete PI
//!   of eq 6.9 (wheels: velocity, Table 7.2 `Kp 400, Ki 10`; links: position, `Kp 1200, Ki 4`
//!   and `Kp 1400, Ki 6`) with anti-windup, the model-based P + gravity/spring bias law of
//!   eq 7.47–7.48 (bias lines eq 7.40–7.43 in Q16), the motor polarity a node is wired with,
//!   and the PWM encoding (1024 slots, ±512 effort, ±12 V);
//! - [`body`]: the physics the nodes drive — PMDC motors (eq 6.1–6.7) with back-EMF and
//!   current sensing through 10-bit ADCs (eq 2.1–2.2), the platform with wheel dynamics
//!   (eq 3.17–3.27), the 2-link arm with gravity, springs and stick-slip friction (eq 3.76,
//!   3.84–3.92 corrected), hobby servos; `physics.toml`; and the bias-line identification of
//!   fig 7.17–7.18 run on the simulated arm;
//! - [`scenario`]: the world around the robot — scenario files, target motion, grasp;
//! - [`main_controller`]: the main controller's firmware speaking `docs/protocol.md`: handshake,
//!   acks, relaying references, telemetry every cycle, the 250 ms watchdog;
//! - [`line`](mod@line): the serial line's speed (a pty is instant, 38400 baud is 260 µs a byte);
//! - [`pty`]: the pseudo-terminal and its symlink at the configured port path;
//! - [`settings`]: the simulator's own file, `sim.toml`;
//! - [`simulator`]: all of it advanced together as the `sim` process runs it, sans I/O — the
//!   physics tick, the line, world truth and the run's outcome;
//! - [`diagnosis`]: why the run ended so — what the pipeline saw (blobs, estimates, control's
//!   phase) against the world, reduced to one reason.
//!
//! ```
//! use momac_sim::firmware::{JointServo, PiLaw, ServoLaw, duty_slots_from_effort, volts_from_effort};
//! use momac_types::config::{ControllerConfig, RobotConfig};
//! use momac_types::msg::JointLaw;
//!
//! let (ctrl, robot) = (ControllerConfig::default(), RobotConfig::default());
//!
//! // The two link nodes, running the thesis's P + bias law (the default).
//! let [mut link1, _link2] = JointServo::links(&ctrl.joints, robot.pwm_limit())?;
//! assert_eq!(link1.law(), JointLaw::PBias);
//! // Reference 500, potentiometer at 420 ADC counts: 1200·80/256 + u1+(420) = 375 − 162.76.
//! let effort = link1.step(500, 420);
//! assert_eq!(effort, 212);
//! assert_eq!(duty_slots_from_effort(effort), 724); // of 1024 slots
//! assert!((volts_from_effort(effort) - 4.97).abs() < 0.01);
//!
//! // The PC switches the node to its PI: the integrator starts from zero.
//! link1.select(JointLaw::Pi);
//! assert_eq!(link1.step(500, 420), 376); // (1200·80 + 4·80)/256
//!
//! // A wheel node's velocity PI saturates at the PWM limit.
//! let mut wheel = PiLaw::new(ctrl.wheel_pi, robot.pwm_limit())?;
//! assert_eq!(wheel.step(900, 0), 512);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub mod body;
pub mod diagnosis;
pub mod firmware;
pub mod line;
pub mod main_controller;
pub mod pty;
pub mod scenario;
pub mod settings;
pub mod simulator;
