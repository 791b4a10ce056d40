//! The thesis's bias identification experiment (§7.4, fig 7.17–7.18), run on the simulated
//! arm: "starting from arbitrary initial angular position, a computer program apply duty cycle
//! incrementally from zero to value motion is detected"; per position and direction the duty
//! that starts the link moving is logged, and a line is fitted per direction (eq 7.40–7.43).
//!
//! For each position of the plan the link starts at rest there, the other link is held by its
//! PI at the plan's angle (the thesis held θ2 at zero for link 1: "the maximal interaction
//! moment"), and the duty is stepped by one PWM count per `ramp_step_s` from zero upwards
//! (then, from rest again, downwards) until the potentiometer reading moves by
//! `motion_counts`. A sample belongs to `u⁺` if the count rose, `u⁻` if it fell, whatever the
//! sign of the duty — so the experiment reads the motor's polarity off the arm rather than
//! assuming it.

use momac_types::config::{BiasLine, ControllerConfig, PBiasGains, RobotConfig};
use momac_types::geometry::Pose2;
use momac_types::msg::JointLaw;

use super::{Body, BodyError, BodyParams, BodyStart, LINK1};

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct IdentificationPlan {
    /// Positions to start from, potentiometer counts, per link.
    pub positions_counts: [Vec<u16>; 2],
    /// The other link's angle while one is identified, rad: θ2 for link 1's experiment, θ1
    /// for link 2's.
    pub other_link_rad: [f64; 2],
    /// How long each duty count is held, s. The link moves slowly just past breakaway (the
    /// back-EMF brakes it), so the duty keeps rising while it covers the half count the
    /// reading needs to change: a slower ramp measures closer to the true breakaway.
    pub ramp_step_s: f64,
    /// How long the link is watched at zero duty before each ramp, s: a link that moves on
    /// its own there (its static load beats its friction) has no breakaway to measure in
    /// that direction.
    pub settle_s: f64,
    /// A change of the reading by this many counts from the start is "motion".
    pub motion_counts: u16,
}

impl IdentificationPlan {
    /// The plan the shipped parameters were fitted on: the efficient workspace of the default
    /// robot (targets at the stopping distance, 40–310 mm above the floor): link 1 over
    /// 290..=390 counts (θ1 ≈ −0.11..0.76 rad) with link 2 straight (θ2 = 0, as the thesis did),
    /// link 2 over 520..=625 counts (θ2 ≈ −1.03..−0.57 rad) with link 1 level (θ1 = 0); one
    /// PWM count per 20 ms (a control period), 0.2 s at rest first, motion = one count.
    pub fn thesis() -> Self {
        Self {
            positions_counts: [
                (290..=390).step_by(10).collect(),
                (520..=625).step_by(15).collect(),
            ],
            other_link_rad: [0.0, 0.0],
            ramp_step_s: 0.02,
            settle_s: 0.2,
            motion_counts: 1,
        }
    }
}

/// One breakaway: the duty at which the link, at rest at `position_counts`, moved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BreakawaySample {
    /// Where the link was at rest, potentiometer counts.
    pub position_counts: u16,
    /// The duty that moved it, signed PWM counts.
    pub effort_counts: i16,
    /// Whether the count rose (a `u⁺` sample) or fell (`u⁻`).
    pub moved_up: bool,
}

/// One link's identified bias lines.
#[derive(Debug, Clone, PartialEq)]
pub struct IdentifiedLines {
    /// `u⁻`: least-squares line through the samples where the count fell.
    pub minus: BiasLine,
    /// `u⁺`: through the samples where the count rose.
    pub plus: BiasLine,
    /// Every sample, in the order taken.
    pub samples: Vec<BreakawaySample>,
    /// Positions where a ramp reached the PWM limit without the link moving.
    pub stalled_counts: Vec<u16>,
    /// Positions where the link moved at zero duty (one entry per ramp affected).
    pub unheld_counts: Vec<u16>,
    /// RMS residual of the `u⁻` fit, PWM counts.
    pub rms_minus_counts: f64,
    /// RMS residual of the `u⁺` fit, PWM counts.
    pub rms_plus_counts: f64,
}

impl IdentifiedLines {
    /// The P + bias gains with these lines.
    pub fn gains(&self, kp: i32) -> PBiasGains {
        PBiasGains {
            kp,
            bias_minus: self.minus,
            bias_plus: self.plus,
        }
    }
}

/// Why the experiment could not produce lines.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    /// A start pose is not a valid body.
    #[error("link {link} at {position_counts} counts")]
    Start {
        /// 1 or 2.
        link: u8,
        /// The position.
        position_counts: u16,
        /// Why.
        #[source]
        source: BodyError,
    },
    /// Fewer than two distinct positions gave a sample in one direction: no line.
    #[error("link {link}: {count} position(s) moved the count {direction}; a line needs two")]
    TooFewSamples {
        /// 1 or 2.
        link: u8,
        /// `"up"` or `"down"`.
        direction: &'static str,
        /// How many did.
        count: usize,
    },
    /// The ramp step or the settle time is not a positive finite duration.
    #[error("ramp_step_s = {0} and settle_s = {1} must be positive numbers of seconds")]
    BadTiming(f64, f64),
}

/// How one ramp ended.
enum Ramp {
    Moved(BreakawaySample),
    /// The PWM limit did not move the link.
    Stalled,
    /// The link moved before any duty was applied.
    Unheld,
}

/// Runs the experiment of fig 7.17–7.18 on the simulated arm built from `params` and `robot`
/// (the other link held by `controller`'s PI) and fits the lines per link.
pub fn identify_bias_lines(
    params: &BodyParams,
    robot: &RobotConfig,
    controller: &ControllerConfig,
    plan: &IdentificationPlan,
) -> Result<[IdentifiedLines; 2], IdentifyError> {
    let positive = |t: f64| t.is_finite() && t > 0.0;
    if !(positive(plan.ramp_step_s) && positive(plan.settle_s)) {
        return Err(IdentifyError::BadTiming(plan.ramp_step_s, plan.settle_s));
    }
    let link = |l: usize| -> Result<IdentifiedLines, IdentifyError> {
        let mut samples = Vec::new();
        let mut stalled_counts = Vec::new();
        let mut unheld_counts = Vec::new();
        for &c in &plan.positions_counts[l] {
            for direction in [1i16, -1] {
                match breakaway(params, robot, controller, plan, l, c, direction)? {
                    Ramp::Moved(s) => samples.push(s),
                    Ramp::Stalled => stalled_counts.push(c),
                    Ramp::Unheld => unheld_counts.push(c),
                }
            }
        }
        let fit = |up: bool| {
            let pts: Vec<(f64, f64)> = samples
                .iter()
                .filter(|s| s.moved_up == up)
                .map(|s| (f64::from(s.position_counts), f64::from(s.effort_counts)))
                .collect();
            let distinct = {
                let mut xs: Vec<u64> = pts.iter().map(|p| p.0 as u64).collect();
                xs.sort_unstable();
                xs.dedup();
                xs.len()
            };
            if distinct < 2 {
                return Err(IdentifyError::TooFewSamples {
                    link: l as u8 + 1,
                    direction: if up { "up" } else { "down" },
                    count: distinct,
                });
            }
            Ok(fit_line(&pts))
        };
        let ((minus, rms_minus_counts), (plus, rms_plus_counts)) = (fit(false)?, fit(true)?);
        Ok(IdentifiedLines {
            minus,
            plus,
            samples,
            stalled_counts,
            unheld_counts,
            rms_minus_counts,
            rms_plus_counts,
        })
    };
    Ok([link(0)?, link(1)?])
}

/// One ramp from rest at `position_counts` with duties of sign `direction`.
fn breakaway(
    params: &BodyParams,
    robot: &RobotConfig,
    controller: &ControllerConfig,
    plan: &IdentificationPlan,
    link: usize,
    position_counts: u16,
    direction: i16,
) -> Result<Ramp, IdentifyError> {
    let other = 1 - link;
    let mut joint_rad = [0.0; 2];
    joint_rad[link] = robot.pots()[link].angle_rad(f64::from(position_counts));
    joint_rad[other] = plan.other_link_rad[link];
    let start = BodyStart {
        pose: Pose2::default(),
        joint_rad,
    };
    let mut body =
        Body::new(params, robot, controller, start).map_err(|source| IdentifyError::Start {
            link: link as u8 + 1,
            position_counts,
            source,
        })?;
    let node = LINK1 + link;
    let pi = controller.joints.pi[other];
    body.set_law(LINK1 + other, JointLaw::Pi, pi.kp, pi.ki, None)
        .expect("the controller's PI gains built the body");
    let at_rest = body.nodes()[node].measured_counts;
    let moved =
        |body: &Body| body.nodes()[node].measured_counts.abs_diff(at_rest) >= plan.motion_counts;
    body.set_duty_override(node, Some(0)).expect("a link node");
    body.step(plan.settle_s);
    if moved(&body) {
        return Ok(Ramp::Unheld);
    }
    for k in 1..=body.pwm_limit {
        let effort = direction * k;
        body.set_duty_override(node, Some(effort))
            .expect("a link node");
        body.step(plan.ramp_step_s);
        if moved(&body) {
            return Ok(Ramp::Moved(BreakawaySample {
                position_counts: at_rest as u16,
                effort_counts: effort,
                moved_up: body.nodes()[node].measured_counts > at_rest,
            }));
        }
    }
    Ok(Ramp::Stalled)
}

/// Least-squares line `y = slope·x + offset` and its RMS residual, over at least two points
/// with two distinct `x` (the caller's check: with fewer the slope is not finite). The one fit
/// of the identification experiments: this one in process, `momac experiment bias` and `pots`
/// through the serial line.
pub fn fit_line(pts: &[(f64, f64)]) -> (BiasLine, f64) {
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let slope = sxy / sxx;
    let offset = my - slope * mx;
    let rms = (pts
        .iter()
        .map(|p| (p.1 - slope * p.0 - offset).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    (BiasLine { slope, offset }, rms)
}

/// The model's own breakaway duties at a pose, PWM counts `(u⁻, u⁺)`: from rest the link
/// moves when the motor's torque `p·(K/R)·(12/512)·u` overcomes the static load `G − τ_spring`
/// plus the breakaway friction. What the experiment should find, to within its one-count
/// steps.
pub fn predicted_breakaway(
    params: &BodyParams,
    robot: &RobotConfig,
    link: usize,
    joint_rad: [f64; 2],
) -> (f64, f64) {
    let arm = super::arm::Arm::new(
        params.links,
        [robot.arm().l1_mm, robot.arm().l2_mm],
        joint_rad,
    );
    let load = arm.static_load(joint_rad)[link];
    let friction = arm.breakaway(joint_rad)[link];
    let p = &params.links[link];
    let per_count = f64::from(p.polarity.sign()) * p.motor.stall_nm_per_effort();
    ((load - friction) / per_count, (load + friction) / per_count)
}
