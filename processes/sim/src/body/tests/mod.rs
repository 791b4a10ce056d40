//! Body tests: configuration, physics sanity, the wheels against dead reckoning, the joint laws'
//! step responses (fig 6.3–6.5, 7.15, 7.20) and the identification experiment (fig 7.17–7.18).

mod api;
mod config;
mod identify;
mod joints;
mod physics;
mod wheels;

use momac_types::config::{ControllerConfig, PiGains, RobotConfig};
use momac_types::geometry::Pose2;
use momac_types::msg::JointLaw;
use momac_types::msg::telemetry::node;

use super::step_response::step_metrics;
use super::{Body, BodyParams, BodyStart};

/// A body with the shipped parameters at rest at joint angles `q`.
pub fn body_at(q: [f64; 2]) -> Body {
    body_with(&BodyParams::default(), &ControllerConfig::default(), q)
}

pub fn body_with(params: &BodyParams, ctrl: &ControllerConfig, q: [f64; 2]) -> Body {
    let start = BodyStart {
        pose: Pose2::default(),
        joint_rad: q,
    };
    Body::new(params, &RobotConfig::default(), ctrl, start).unwrap()
}

/// The angle of a potentiometer reading.
pub fn angle(link: usize, counts: f64) -> f64 {
    RobotConfig::default().pots()[link].angle_rad(counts)
}

/// One sample of a node's loop: time, reference, measured, effort.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    pub t_s: f64,
    pub measured: i16,
    pub effort: i16,
}

/// Runs `body` for `secs`, sampling node `n` every millisecond.
pub fn record(body: &mut Body, n: usize, secs: f64) -> Vec<Sample> {
    let steps = (secs * 1000.0).round() as usize;
    (0..steps)
        .map(|_| {
            body.step(0.001);
            let t = body.nodes()[n];
            Sample {
                t_s: body.time_s(),
                measured: t.measured_counts,
                effort: t.pwm,
            }
        })
        .collect()
}

/// Step-response figures of a recorded trace, from `from` to `to` counts.
#[derive(Debug, Clone, Copy)]
pub struct Response {
    /// 10 % → 90 % of the step, s (None: never reached 90 %).
    pub rise_s: Option<f64>,
    /// Beyond the target, counts (≥ 0).
    pub overshoot_counts: f64,
    /// `to − measured` at the end, counts.
    pub final_error_counts: i32,
    /// Last time the error was outside ±`band`, s from the step (None: never inside).
    pub settle_s: Option<f64>,
    /// Peak |effort|.
    pub peak_effort: i16,
}

pub fn response(trace: &[Sample], from: i16, to: i16, band: i32) -> Response {
    // Rise, overshoot and settling as `momac experiment step` measures them.
    let t0 = trace.first().map_or(0.0, |s| s.t_s - 0.001);
    let pts: Vec<(f64, f64)> = trace
        .iter()
        .map(|s| (s.t_s, f64::from(s.measured)))
        .collect();
    let m = step_metrics(
        &pts,
        t0,
        f64::from(from),
        f64::from(to),
        Some(f64::from(band)),
    )
    .expect("a step to measure");
    let last = trace.last().unwrap();
    Response {
        rise_s: m.rise_s,
        overshoot_counts: m.overshoot_counts,
        final_error_counts: i32::from(to) - i32::from(last.measured),
        settle_s: m.settle_s,
        peak_effort: trace.iter().map(|s| s.effort.abs()).max().unwrap_or(0),
    }
}

/// A link's step response under a law: the body at rest at `from` (the other link at
/// `other_rad`), the reference stepped to `to`, run for `secs`.
pub fn link_step(
    link: usize,
    law: JointLaw,
    gains: PiGains,
    from: i16,
    to: i16,
    other_rad: f64,
    secs: f64,
) -> (Vec<Sample>, Response) {
    let mut q = [other_rad; 2];
    q[link] = angle(link, f64::from(from));
    let mut body = body_at(q);
    let n = node::LINK1 + link;
    body.set_law(n, law, gains.kp, gains.ki, None).unwrap();
    let mut refs = [0u16; 2];
    refs[link] = to as u16;
    refs[1 - link] = body.nodes()[node::LINK1 + 1 - link].measured_counts as u16;
    body.set_joint_refs(refs);
    let trace = record(&mut body, n, secs);
    let r = response(&trace, from, to, 2);
    (trace, r)
}
