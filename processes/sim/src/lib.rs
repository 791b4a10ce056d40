//! # momac-sim
//!
//! The simulated robot: what sits on the other end of the serial line in place of the thesis's
//! main controller, its four servo nodes and the mechanics they drive. Its first part, here, is
//! [`firmware`]: the control laws the PIC servo nodes run, in the integer fixed-point arithmetic
//! a 16/32-bit microcontroller uses —
//!
//! - the discrete PI of eq 6.9 (wheels: velocity, Table 7.2 `Kp 400, Ki 10`; links: position,
//!   `Kp 1200, Ki 4` and `Kp 1400, Ki 6`), with anti-windup;
//! - the thesis's model-based P law with gravity/spring bias of eq 7.47–7.48, the bias lines of
//!   eq 7.40–7.43 in Q16;
//! - the run-time choice between them a link node makes, and the PWM encoding (1024 slots,
//!   ±512 effort, ±12 V).
//!
//! The physics (arm dynamics eq 3.76, 3.84–3.92, DC motors eq 6.1–6.7, the platform), the
//! serial protocol and the pseudo-terminal the simulated firmware speaks it over come with a
//! later issue. This library has no IPC: it does not depend on iceoryx2, and its laws know
//! nothing of where their references come from.
//!
//! ```
//! use momac_sim::firmware::{JointServo, PiLaw, ServoLaw, duty_slots_from_effort, volts_from_effort};
//! use momac_types::config::{ControllerConfig, RobotConfig};
//! use momac_types::msg::JointLaw;
//!
//! let (ctrl, robot) = (ControllerConfig::default(), RobotConfig::default());
//!
//! // The two link nodes, running the thesis's P + bias law (the default).
//! let [mut link1, _link2] = JointServo::links(&ctrl.joints, robot.pwm_limit)?;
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
//! let mut wheel = PiLaw::new(ctrl.wheel_pi, robot.pwm_limit)?;
//! assert_eq!(wheel.step(900, 0), 512);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub mod body;
pub mod firmware;
pub mod scenario;
