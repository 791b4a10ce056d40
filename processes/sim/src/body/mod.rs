//! The robot body: the four servo nodes (their fixed-point laws, [`crate::firmware`]) and the
//! mechanics they drive — PMDC motors, the differential-drive platform, the 2-link arm with
//! gravity, springs and gear friction, and the gripper's hobby servos. The main controller's
//! emulation (protocol, watchdog, telemetry framing) drives it through [`Body`].
//!
//! ```
//! use momac_sim::body::{Body, BodyParams, BodyStart};
//! use momac_types::config::{ControllerConfig, RobotConfig};
//! use momac_types::geometry::Pose2;
//! use momac_types::msg::telemetry::node;
//!
//! let (params, robot, ctrl) = (BodyParams::default(), RobotConfig::default(), ControllerConfig::default());
//! let start = BodyStart { pose: Pose2::default(), joint_rad: [0.3, -0.8] };
//! let mut body = Body::new(&params, &robot, &ctrl, start)?;
//!
//! // 200 mm/s on both rims, in the wheels' back-EMF velocity counts.
//! let counts = (200.0 / robot.drive().wheel_radius_mm * params.emf_counts_per_rad_s()).round();
//! body.set_wheel_refs([counts as i16; 2]);
//! body.step(1.0);
//! let t = body.nodes();
//! assert!((t[node::LEFT_WHEEL].measured_counts - counts as i16).abs() <= 3);
//! let s = body.state();
//! assert!(s.pose.x_mm > 150.0 && s.pose.y_mm.abs() < 1.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Model
//!
//! - **Motors** (eq 6.1–6.4): `V − K·ω = R·i` (the inductance neglected, as eq 6.7 does: its
//!   pole is far above the mechanical one, and the current then needs no substeps),
//!   `T = K·i`, viscous `B`, all referred to the gear's output. PWM effort ±512 → ±12 V
//!   ([`crate::firmware::volts_from_effort`]), held between node periods.
//! - **Platform** (eq 3.17–3.27): wheel-space dynamics of the platform's mass and yaw inertia
//!   and the wheels' own inertia, no slip, Coulomb friction with sticking; the pose by exact arc
//!   integration ([`momac_types::geometry::DriveGeometry::integrate`]).
//! - **Arm** (eq 3.76, 3.84–3.92 corrected per SPEC §6): full `M(q)`, `C(q,q')`, `G(q)`, the
//!   rotors' reflected inertia, a torsion spring per joint, viscous friction, and gear
//!   friction with sticking: breakaway `f0 + μ·|G − τ_spring|` (a high-ratio gear's mesh
//!   friction grows with the torque it holds), sliding a fixed fraction of it; inelastic end
//!   stops.
//! - **Sensing** (eq 2.1–2.2): armature voltage and current channels low-passed at 162 Hz into
//!   the 10-bit ADC, the wheels' velocity as the integer back-EMF estimate `V_a − R·i`; the
//!   potentiometers through eq 6.10–6.11 inverted. No noise: quantisation only (deterministic).
//! - **Hobby servos**: first-order trackers with a slew limit of the angle their pulse
//!   commands, a new pulse taking effect at the next 40 ms frame.
//! - **Timing**: the nodes run every 1 ms (a PIC reading three ADC channels and running one
//!   integer law fits easily; fast enough that the wheel loop's integral time `Kp/Ki·T = 40 ms`
//!   is below the 60 ms control period); the physics steps every 250 µs (semi-implicit Euler;
//!   four steps per node period keep the stick–slip transitions and the 162 Hz filter, τ ≈ 1
//!   ms, resolved).
//!
//! # Units at the boundary
//!
//! - Wheel references and measurements: **back-EMF velocity counts**, the armature channel's
//!   counts of `V_emf = V_a − R·i` around its 2.5 V zero: [`BodyParams::emf_counts_per_rad_s`]
//!   per wheel rad/s, [`DEFAULT_EMF_COUNTS_PER_RAD_S`] = 1.8 V·s/rad · 1024/(5 V · 6) = 61.44
//!   with the shipped file (245.8 counts for 200 mm/s on a 50 mm wheel). Positive rolls forward
//!   on both wheels (the main controller's wiring; no slip).
//! - Link references and measurements: potentiometer ADC counts (eq 6.10–6.11 inverted,
//!   rounded).
//! - Current: the shunt channel's signed counts around its zero (code 512 = 2.5 V = 0 A),
//!   0.01 Ω · 48 · 1024/5 V = 98.3 counts per A in the bridge's sign, saturating at ±5.2 A.
//!
//! # How the parameters were chosen (`config/physics.toml`)
//!
//! - **Wheels**: `K = 1.8 V·s/rad`, `R = 8 Ω`, `B = 0.0058 N·m·s/rad`, Coulomb 0.12 N·m
//!   (breakaway 0.14): 60 rpm at 12 V with that friction, 1.5 A / 2.7 N·m at stall — a small
//!   12 V worm gear motor. Platform 10 kg, 0.3 kg·m²; 0.0123 kg·m² of rotor and wheel per axle.
//!   With Table 7.2's PI (400, 10) the measured step to 200 mm/s (fig 6.5): rise (10–90 %)
//!   73 ms, overshoot 9 counts (3.7 %), ±3 counts after 0.23 s; P alone (400, 0) stops 118
//!   counts short (the loop gain is about 1.2).
//! - **Link 1**: the 250:1 motor, `K = 3.7 V·s/rad`, `R = 1.5 Ω` (31 rpm at 12 V no load),
//!   0.3 kg·m² of reflected rotor; 0.8 kg at 200 mm (the link and link 2's motor at the elbow).
//!   **Link 2**: the wheels' motor; 0.5 kg at 210 mm (link, wrist servos, gripper).
//! - **Load model**, fitted to the thesis's lines: with the masses and motors fixed, each
//!   link's spring (stiffness, rest angle) was fitted by least squares to the centre of eq
//!   7.40–7.43's band, `−(u⁺ + u⁻)/2` (the static load, in PWM counts through `K/R·12/512`),
//!   and the breakaway's `f0` and `μ` to its half-width `(u⁻ − u⁺)/2`, over the efficient
//!   workspace of [`IdentificationPlan::thesis`]. The thesis's link-1 half-width is almost
//!   exactly proportional to its static load (`w ≈ 4.4·h − 3.5`: both lines cross where the
//!   load vanishes, θ1 ≈ 655 counts), the signature of a self-locking gear whose friction grows
//!   with the torque it holds; link 2's is nearly constant (`f0` 0.81 N·m, `μ` 0.13). Gravity
//!   is a cosine and the springs are linear, so the fit is close but not exact (below).
//!   Sliding friction is 95 % of breakaway: with 90 % the PI hunts by ±2–4 counts around the
//!   reference for ever (stick–slip); at 95 % it converges, slowly, as fig 7.15 shows.
//!
//! # Step responses (fig 6.3–6.4, 7.15, 7.20; `cargo test -p momac-sim body::tests::joints -- --nocapture`)
//!
//! 150-count steps, the other link level (link 1: 300 → 450, link 2: 500 → 650):
//!
//! | law | link 1: 30 % at | final error | link 2: 30 % at | final error |
//! |---|---|---|---|---|
//! | P, Kp 800 | 0.39 s | 49 counts | 0.16 s | 82 counts |
//! | P, Kp 1000 | 0.28 s | 30 | 0.13 s | 62 |
//! | P, Kp 2000 | 0.27 s (saturated) | 9 | 0.13 s | 23 |
//! | PI, Ki 10 | rise 0.53 s, overshoot 41, settles (±2) in 6.4 s | 1 | rise 0.23 s, overshoot 5, 1.8 s | −1 |
//! | PI, final (Ki 4 / 6) | rise 0.54 s, overshoot 38, 4.9 s | 0 | rise 0.28 s, overshoot 1, 0.85 s | −1 |
//!
//! P alone stops where `Kp·e` falls below the breakaway; the PI's integral brings it in but
//! winds up on the way (overshoot) and then has to cross the whole friction band to reverse,
//! which on link 1 takes seconds — fig 7.15's "dead zone like effects" and oscillation.
//! P + bias on four steps per link (the thesis's lines, Kp 1200 / 1400): link 1 settles in
//! 2.7 s in total against the PI's 30.1 s, link 2 in 1.0 s against 3.4 s, all within ±2
//! counts (0 on most).
//!
//! # Polarity and the bias lines (SPEC §6)
//!
//! The thesis's lines have `u⁺ < u⁻` over the working range, which only a motor wired so
//! that +PWM drives the count down produces ([`crate::firmware::MotorPolarity`]); both links
//! are `reversed` here, and the nodes multiply their feedback terms by the polarity while the
//! raw bias lines are added as they are. **Both readings of SPEC §6 hold**: the load model
//! (gravity, springs, load-dependent static friction, polarity) is fitted so that the thesis's
//! lines are meaningful on the simulated arm, and the identification experiment of fig
//! 7.17–7.18 runs on it ([`identify_bias_lines`], as it should be run on a real robot). Over
//! [`IdentificationPlan::thesis`] it finds (one PWM count per 20 ms, motion = one count)
//!
//! | | identified | thesis (eq 7.40–7.43) | worst difference |
//! |---|---|---|---|
//! | `u1⁻` | −0.3064·θ + 246.16 | −0.4374·θ + 285.10 | 12.2 counts (at 390) |
//! | `u1⁺` | 0.5618·θ − 414.84 | 0.6933·θ − 453.95 | 12.2 |
//! | `u2⁻` | −0.6302·θ + 399.02 | −0.6089·θ + 383.60 | 4.4 |
//! | `u2⁺` | −0.8183·θ + 157.58 | −0.7962·θ + 148.79 | 5.0 |
//!
//! (the link-1 samples curve: gravity's cosine is flat near the horizontal; rms residuals
//! 5.3 and 9.7 counts). The P + bias law converges to ±2 counts with either set of lines
//! inside that workspace. Outside it the lines, one-dimensional, miss the other link's share
//! of the load (the thesis's own caveat): e.g. link 2 with link 1 vertical needs far more than
//! `u2⁺(θ2)` and stops about 20 counts short.

mod arm;
mod file;
mod hobby;
pub mod identify;
mod params;
mod platform;
mod sensing;
pub mod step_response;
mod stick;

#[cfg(test)]
mod tests;

pub use file::{load_physics, parse_physics};
pub use hobby::servo;
pub use identify::{
    BreakawaySample, IdentificationPlan, IdentifiedLines, IdentifyError, identify_bias_lines,
};
pub use params::{
    BodyParams, DEFAULT_EMF_COUNTS_PER_RAD_S, GRAVITY_M_S2, HobbyServoParams, LinkParams,
    MotorParams, PlatformParams, SensingParams, ServoParams, TimingParams, WheelParams,
};

use momac_types::config::{BiasLine, ControllerConfig, PBiasGains, PiGains, RobotConfig};
use momac_types::geometry::arm::ADC_MAX_COUNTS;
use momac_types::geometry::{Pose2, PotCalibration};
use momac_types::msg::{JointLaw, NodeTelemetry};

use crate::firmware::{GainError, JointServo, LinkGainError, PiLaw, ServoLaw, volts_from_effort};
use arm::Arm;
use hobby::Gripper;
use platform::Platform;
use sensing::{Channel, FrontEnd};

/// Node indices (the same as `momac_types::msg::telemetry::node`).
const LEFT: usize = 0;
const RIGHT: usize = 1;
const LINK1: usize = 2;

/// The longest `dt` one [`Body::step`] call simulates, s (a guard against a wild value
/// looping for ever; callers step in milliseconds).
pub const MAX_STEP_S: f64 = 3600.0;

/// Where the robot starts, at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyStart {
    /// The platform on the floor, mm and rad.
    pub pose: Pose2,
    /// Joint angles θ1, θ2, rad (within the end stops).
    pub joint_rad: [f64; 2],
}

/// The body's true state (what a perfect observer would see; the world/scenario uses it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    /// The platform: mid-axle point and heading in the world, mm and rad.
    pub pose: Pose2,
    /// Left and right wheel speeds, rad/s (positive rolls forward).
    pub wheel_rad_s: [f64; 2],
    /// θ1, θ2, rad.
    pub joint_rad: [f64; 2],
    /// θ1', θ2', rad/s.
    pub joint_rad_s: [f64; 2],
    /// Wrist pitch and roll servo angles and the finger opening, rad.
    pub gripper_rad: [f64; 3],
    /// Simulated time since the start, s.
    pub time_s: f64,
}

/// Why a body cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BodyError {
    /// A start value is NaN or infinite.
    #[error("the start pose or joint angles are not finite")]
    StartNotFinite,
    /// A start angle lies outside the link's end stops.
    #[error(
        "link {link}: start angle {angle_rad} rad is outside the end stops {min_rad}..={max_rad} rad"
    )]
    StartOutsideStops {
        /// 1 or 2.
        link: u8,
        /// The start angle, rad.
        angle_rad: f64,
        /// Lower stop, rad.
        min_rad: f64,
        /// Upper stop, rad.
        max_rad: f64,
    },
    /// A link's centre of mass lies beyond its length (physics.toml vs robot.toml).
    #[error("link {link}: com_mm = {com_mm} lies beyond the link's length {length_mm} mm")]
    ComBeyondLink {
        /// 1 or 2.
        link: u8,
        /// physics.toml's `com_mm`.
        com_mm: f64,
        /// robot.toml's link length, mm.
        length_mm: f64,
    },
    /// An end stop reads outside the potentiometer's range: the node could not see the link
    /// reach it.
    #[error("link {link}: end stop {angle_rad} rad reads {counts:.0} ADC counts, outside 0..=1023")]
    StopOutsidePot {
        /// 1 or 2.
        link: u8,
        /// The stop, rad.
        angle_rad: f64,
        /// Its reading by eq 6.10–6.11, counts.
        counts: f64,
    },
    /// The wheel velocity PI gains or the PWM limit cannot be used.
    #[error("wheel velocity PI (controller `wheels`)")]
    WheelGains(#[source] GainError),
    /// A link's law gains cannot be used.
    #[error(transparent)]
    LinkGains(#[from] LinkGainError),
}

/// There is no servo node with this index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("no servo node {0} (0 left wheel, 1 right wheel, 2 link 1, 3 link 2)")]
pub struct NoSuchNode(pub usize);

/// Why a [`Body::set_law`] was refused (the node keeps its law and gains).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetLawError {
    /// No such node.
    #[error(transparent)]
    NoSuchNode(#[from] NoSuchNode),
    /// The wheels run a velocity PI only.
    #[error("node {node} is a wheel: its only law is the velocity PI (got {law:?})")]
    WheelLaw {
        /// The node.
        node: usize,
        /// The law asked for.
        law: JointLaw,
    },
    /// The gains (or bias lines) cannot be used.
    #[error("node {node}")]
    Gains {
        /// The node.
        node: usize,
        /// What is wrong.
        #[source]
        source: GainError,
    },
}

/// One wheel's servo node.
#[derive(Debug, Clone)]
struct WheelNode {
    pi: PiLaw,
    reference: i16,
    measured: i16,
    current: i16,
    effort: i16,
    duty_override: Option<i16>,
}

/// One link's servo node.
#[derive(Debug, Clone)]
struct LinkNode {
    servo: JointServo,
    reference: i16,
    measured: i16,
    current: i16,
    effort: i16,
    duty_override: Option<i16>,
}

/// The simulated robot body: nodes and mechanics, advanced by [`step`](Self::step).
#[derive(Debug, Clone)]
pub struct Body {
    params: BodyParams,
    pots: [PotCalibration; 2],
    pwm_limit: i16,
    front_end: FrontEnd,
    platform: Platform,
    arm: Arm,
    gripper: Gripper,
    channels: [Channel; 4],
    wheels: [WheelNode; 2],
    links: [LinkNode; 2],
    /// Bridge voltages, V, per node, held between node ticks.
    volts: [f64; 4],
    step_ns: u64,
    node_every: u64,
    frame_every: u64,
    substeps: u64,
    pending_ns: u64,
}

impl Body {
    /// A body at rest at `start`: wheel references zero, joint references at the measured
    /// positions (the arm holds), the links running `controller.joints.law`, the gripper at its
    /// rest pulses (pitch and roll centred, fingers open).
    pub fn new(
        params: &BodyParams,
        robot: &RobotConfig,
        controller: &ControllerConfig,
        start: BodyStart,
    ) -> Result<Self, BodyError> {
        let p = start.pose;
        if !(p.x_mm.is_finite()
            && p.y_mm.is_finite()
            && p.theta_rad.is_finite()
            && start.joint_rad.iter().all(|q| q.is_finite()))
        {
            return Err(BodyError::StartNotFinite);
        }
        let lengths = [robot.arm().l1_mm, robot.arm().l2_mm];
        for (i, link) in params.links.iter().enumerate() {
            let n = i as u8 + 1;
            if link.com_mm > lengths[i] {
                return Err(BodyError::ComBeyondLink {
                    link: n,
                    com_mm: link.com_mm,
                    length_mm: lengths[i],
                });
            }
            for stop in [link.min_rad, link.max_rad] {
                let counts = robot.pots()[i].counts_exact(stop);
                if !(0.0..=f64::from(ADC_MAX_COUNTS)).contains(&counts) {
                    return Err(BodyError::StopOutsidePot {
                        link: n,
                        angle_rad: stop,
                        counts,
                    });
                }
            }
            let q = start.joint_rad[i];
            if !(link.min_rad..=link.max_rad).contains(&q) {
                return Err(BodyError::StartOutsideStops {
                    link: n,
                    angle_rad: q,
                    min_rad: link.min_rad,
                    max_rad: link.max_rad,
                });
            }
        }
        let wheel_pi =
            PiLaw::new(controller.wheel_pi, robot.pwm_limit()).map_err(BodyError::WheelGains)?;
        let polarity = [params.links[0].polarity, params.links[1].polarity];
        let servos = JointServo::links_wired(&controller.joints, robot.pwm_limit(), polarity)?;
        let t = params.timing;
        let step_s = f64::from(t.physics_step_us) * 1e-6;
        let resistance = [
            params.wheels.motor.resistance_ohm,
            params.wheels.motor.resistance_ohm,
            params.links[0].motor.resistance_ohm,
            params.links[1].motor.resistance_ohm,
        ];
        let wheel = |pi: PiLaw| WheelNode {
            pi,
            reference: 0,
            measured: 0,
            current: 0,
            effort: 0,
            duty_override: None,
        };
        let [s1, s2] = servos;
        let link = |servo: JointServo, pot: &PotCalibration, q: f64| {
            let measured = FrontEnd::pot_counts(pot, q);
            LinkNode {
                servo,
                reference: measured,
                measured,
                current: 0,
                effort: 0,
                duty_override: None,
            }
        };
        let rest =
            Gripper::rest_pulses(&robot.pitch_servo(), &robot.roll_servo(), &robot.fingers());
        Ok(Self {
            params: params.clone(),
            pots: robot.pots(),
            pwm_limit: robot.pwm_limit(),
            front_end: FrontEnd::new(params.sensing, resistance, step_s),
            platform: Platform::new(&params.platform, params.wheels, robot.drive(), start.pose),
            arm: Arm::new(params.links, lengths, start.joint_rad),
            gripper: Gripper::new(
                &params.servos,
                robot.pitch_servo(),
                robot.roll_servo(),
                robot.fingers(),
                rest,
            ),
            channels: [Channel::default(); 4],
            wheels: [wheel(wheel_pi.clone()), wheel(wheel_pi)],
            links: [
                link(s1, &robot.pots()[0], start.joint_rad[0]),
                link(s2, &robot.pots()[1], start.joint_rad[1]),
            ],
            volts: [0.0; 4],
            step_ns: u64::from(t.physics_step_us) * 1000,
            node_every: u64::from(t.node_period_us / t.physics_step_us),
            frame_every: u64::from(t.servo_frame_us / t.physics_step_us),
            substeps: 0,
            pending_ns: 0,
        })
    }

    /// The parameters the body was built with.
    pub fn params(&self) -> &BodyParams {
        &self.params
    }

    /// Wheel velocity references, back-EMF counts (positive rolls forward;
    /// [`BodyParams::emf_counts_per_rad_s`] per wheel rad/s).
    pub fn set_wheel_refs(&mut self, counts: [i16; 2]) {
        self.wheels[LEFT].reference = counts[0];
        self.wheels[RIGHT].reference = counts[1];
    }

    /// Joint position references, potentiometer counts (clamped to 0..=1023).
    pub fn set_joint_refs(&mut self, counts: [u16; 2]) {
        for (node, c) in self.links.iter_mut().zip(counts) {
            node.reference = c.min(ADC_MAX_COUNTS) as i16;
        }
    }

    /// Holds the arm where it is: the joint references become the potentiometers' readings now.
    pub fn hold_arm(&mut self) {
        let q = self.arm.angles();
        for (i, node) in self.links.iter_mut().enumerate() {
            node.reference = FrontEnd::pot_counts(&self.pots[i], q[i]);
        }
    }

    /// Stops the wheels: references zero and the velocity integrators cleared (the node's
    /// Stop; the main controller's watchdog calls it when the PC falls silent).
    pub fn stop_wheels(&mut self) {
        for w in &mut self.wheels {
            w.reference = 0;
            w.pi.reset();
        }
    }

    /// New gripper pulse widths (pitch, roll, fingers), µs, clamped to each servo's range;
    /// output from the next servo frame.
    pub fn set_servo_pulses(&mut self, pulse_us: [u16; 3]) {
        self.gripper.command(pulse_us);
    }

    /// A node's law and gains, as a protocol `SetLaw` carries them.
    ///
    /// - Wheels (nodes 0, 1): `law` must be [`JointLaw::Pi`]; `(kp, ki)` become the velocity PI's
    ///   gains (integrator cleared); `bias` is ignored.
    /// - Links (nodes 2, 3): [`JointLaw::Pi`] sets the PI gains `(kp, ki)`;
    ///   [`JointLaw::PBias`] sets `kp` and, when given, the bias lines `(u⁻, u⁺)` (raw PWM
    ///   counts per ADC count and PWM counts; converted to Q16, so Q16 values divided by 2¹⁶
    ///   come through exactly), keeping the present lines otherwise (`ki` is unused). The node
    ///   then runs `law` (a change resets it).
    ///
    /// On an error the node is unchanged.
    pub fn set_law(
        &mut self,
        node: usize,
        law: JointLaw,
        kp: i32,
        ki: i32,
        bias: Option<(BiasLine, BiasLine)>,
    ) -> Result<(), SetLawError> {
        let gains_err = |source| SetLawError::Gains { node, source };
        match node {
            LEFT | RIGHT => {
                if law != JointLaw::Pi {
                    return Err(SetLawError::WheelLaw { node, law });
                }
                self.wheels[node]
                    .pi
                    .set_gains(PiGains { kp, ki })
                    .map_err(gains_err)
            }
            2 | 3 => {
                let servo = &mut self.links[node - LINK1].servo;
                match law {
                    JointLaw::Pi => servo.set_pi_gains(PiGains { kp, ki }).map_err(gains_err)?,
                    JointLaw::PBias => {
                        let now = servo.p_bias().gains();
                        let (bias_minus, bias_plus) =
                            bias.unwrap_or((now.bias_minus, now.bias_plus));
                        servo
                            .set_p_bias_gains(PBiasGains {
                                kp,
                                bias_minus,
                                bias_plus,
                            })
                            .map_err(gains_err)?;
                    }
                }
                servo.select(law);
                Ok(())
            }
            _ => Err(NoSuchNode(node).into()),
        }
    }

    /// Drives a node open loop at a fixed effort (PWM counts, clamped to ±`pwm_limit`) instead
    /// of its law, or back to its law with `None` (which is reset). The identification
    /// experiment of fig 7.17 uses it; a real node would need a firmware command for it.
    pub fn set_duty_override(
        &mut self,
        node: usize,
        effort_counts: Option<i16>,
    ) -> Result<(), NoSuchNode> {
        let limit = self.pwm_limit;
        let effort = effort_counts.map(|e| e.clamp(-limit, limit));
        match node {
            LEFT | RIGHT => {
                let w = &mut self.wheels[node];
                if effort.is_none() && w.duty_override.is_some() {
                    w.pi.reset();
                }
                w.duty_override = effort;
            }
            2 | 3 => {
                let l = &mut self.links[node - LINK1];
                if effort.is_none() && l.duty_override.is_some() {
                    l.servo.reset();
                }
                l.duty_override = effort;
            }
            _ => return Err(NoSuchNode(node)),
        }
        Ok(())
    }

    /// Advances the physics and the node loops by `dt_s` (≥ 0; NaN and negative values are
    /// ignored, more than [`MAX_STEP_S`] is cut to it). Time advances in whole physics steps;
    /// the remainder is carried to the next call, so any sequence of calls adds up exactly.
    pub fn step(&mut self, dt_s: f64) {
        debug_assert!(dt_s.is_finite() && dt_s >= 0.0, "Body::step({dt_s})");
        if dt_s.is_nan() || dt_s <= 0.0 {
            return;
        }
        self.pending_ns += (dt_s.min(MAX_STEP_S) * 1e9).round() as u64;
        while self.pending_ns >= self.step_ns {
            self.pending_ns -= self.step_ns;
            self.substep();
        }
    }

    /// One physics step, with the node ticks and servo frames that fall on its start.
    fn substep(&mut self) {
        if self.substeps.is_multiple_of(self.frame_every) {
            self.gripper.frame();
        }
        if self.substeps.is_multiple_of(self.node_every) {
            self.node_tick();
        }
        let h = self.step_ns as f64 * 1e-9;
        let v = self.volts;
        let iw = self.platform.step([v[0], v[1]], h);
        let ia = self.arm.step([v[2], v[3]], h);
        let currents = [iw[0], iw[1], ia[0], ia[1]];
        for (n, ch) in self.channels.iter_mut().enumerate() {
            self.front_end.filter(ch, v[n], currents[n]);
        }
        self.gripper.advance(h);
        self.substeps += 1;
    }

    /// Every node samples its ADC channels and runs its law (or its override); the new
    /// efforts drive the bridges until the next tick.
    fn node_tick(&mut self) {
        let limit = self.pwm_limit;
        for (n, w) in self.wheels.iter_mut().enumerate() {
            let ch = &self.channels[n];
            let (a, i) = (
                self.front_end.armature_counts(ch),
                self.front_end.current_counts(ch),
            );
            w.measured = clamp_i16(self.front_end.emf_counts(n, a, i));
            w.current = clamp_i16(i);
            w.effort = match w.duty_override {
                Some(u) => u,
                None => w.pi.step(w.reference, w.measured),
            };
            self.volts[n] = volts_from_effort(w.effort.clamp(-limit, limit));
        }
        let q = self.arm.angles();
        for (l, node) in self.links.iter_mut().enumerate() {
            let n = LINK1 + l;
            node.measured = FrontEnd::pot_counts(&self.pots[l], q[l]);
            node.current = clamp_i16(self.front_end.current_counts(&self.channels[n]));
            node.effort = match node.duty_override {
                Some(u) => u,
                None => node.servo.step(node.reference, node.measured),
            };
            self.volts[n] = volts_from_effort(node.effort.clamp(-limit, limit));
        }
    }

    /// The four nodes' loop state as of their last tick (index:
    /// `momac_types::msg::telemetry::node`): wheels in back-EMF velocity counts, links in
    /// potentiometer counts; `current_counts` are the shunt channel's signed counts around its
    /// 2.5 V zero (code 512), ≈ 98.3 per A in the bridge's sign.
    pub fn nodes(&self) -> [NodeTelemetry; 4] {
        let w = |n: &WheelNode| NodeTelemetry {
            reference_counts: n.reference,
            measured_counts: n.measured,
            pwm: n.effort,
            current_counts: n.current,
        };
        let l = |n: &LinkNode| NodeTelemetry {
            reference_counts: n.reference,
            measured_counts: n.measured,
            pwm: n.effort,
            current_counts: n.current,
        };
        [
            w(&self.wheels[0]),
            w(&self.wheels[1]),
            l(&self.links[0]),
            l(&self.links[1]),
        ]
    }

    /// The gripper pulses being output (pitch, roll, fingers), µs.
    pub fn servo_pulse_us(&self) -> [u16; 3] {
        self.gripper.output_us()
    }

    /// The link node's law now running (link 1 first).
    pub fn joint_laws(&self) -> [JointLaw; 2] {
        [self.links[0].servo.law(), self.links[1].servo.law()]
    }

    /// The true state.
    pub fn state(&self) -> BodyState {
        BodyState {
            pose: self.platform.pose(),
            wheel_rad_s: self.platform.wheel_rad_s(),
            joint_rad: self.arm.angles(),
            joint_rad_s: self.arm.rates(),
            gripper_rad: self.gripper.angles_rad(),
            time_s: self.time_s(),
        }
    }

    /// Simulated time since the start, s (whole physics steps).
    pub fn time_s(&self) -> f64 {
        self.substeps as f64 * self.step_ns as f64 * 1e-9
    }
}

fn clamp_i16(x: i32) -> i16 {
    x.clamp(i32::from(i16::MIN), i32::from(i16::MAX)) as i16
}
