//! The identification experiment of fig 7.17–7.18 on the simulated arm.

use momac_types::config::{BiasLine, JointsConfig};

use super::*;
use crate::body::identify::{
    IdentificationPlan, IdentifiedLines, IdentifyError, identify_bias_lines, predicted_breakaway,
};
use crate::firmware::MotorPolarity;

fn identify(params: &BodyParams) -> [IdentifiedLines; 2] {
    identify_bias_lines(
        params,
        &RobotConfig::default(),
        &ControllerConfig::default(),
        &IdentificationPlan::thesis(),
    )
    .unwrap()
}

fn at(line: BiasLine, counts: f64) -> f64 {
    line.slope * counts + line.offset
}

/// The pose a sample was taken at.
fn pose(link: usize, counts: f64) -> [f64; 2] {
    let mut q = IdentificationPlan::thesis().other_link_rad;
    q[link] = angle(link, counts);
    q
}

/// Every breakaway the experiment finds is the model's static breakaway, a few counts late
/// (the duty keeps rising while the link covers the half count the reading needs); the link
/// rises for negative duties (the polarity read off the arm), and the lines bracket the
/// static load as the model has it.
#[test]
fn identified_breakaways_are_the_load_models() {
    let p = BodyParams::default();
    let robot = RobotConfig::default();
    let lines = identify(&p);
    for (link, l) in lines.iter().enumerate() {
        assert!(
            l.stalled_counts.is_empty() && l.unheld_counts.is_empty(),
            "{l:?}"
        );
        assert_eq!(
            l.samples.len(),
            2 * IdentificationPlan::thesis().positions_counts[link].len()
        );
        for s in &l.samples {
            let (um, up) =
                predicted_breakaway(&p, &robot, link, pose(link, f64::from(s.position_counts)));
            let (predicted, sign) = if s.moved_up { (up, -1.0) } else { (um, 1.0) };
            // Reversed motors: up needs a negative duty, down a positive one (here).
            assert_eq!(f64::from(s.effort_counts).signum(), sign, "{s:?}");
            // Found at or beyond the prediction by at most 8 counts.
            let late = (f64::from(s.effort_counts) - predicted) * sign;
            assert!(
                (-1.0..=8.0).contains(&late),
                "link {} {s:?}: predicted {predicted:.1}",
                link + 1
            );
        }
        for &c in &IdentificationPlan::thesis().positions_counts[link] {
            let c = f64::from(c);
            // u⁺ below u⁻ everywhere (reversed), and the band's centre is the static load.
            assert!(at(l.plus, c) < at(l.minus, c));
            let (um, up) = predicted_breakaway(&p, &robot, link, pose(link, c));
            let centre = 0.5 * (at(l.plus, c) + at(l.minus, c));
            assert!(
                (centre - 0.5 * (um + up)).abs() < 12.0,
                "link {} at {c}: {centre} vs {}",
                link + 1,
                0.5 * (um + up)
            );
        }
        assert!(
            l.rms_minus_counts < 12.0 && l.rms_plus_counts < 12.0,
            "{l:?}"
        );
    }
}

/// The identified lines against eq 7.40–7.43 over the plan's positions (printed for the
/// record): within 25 PWM counts, the same signs and the same ordering.
#[test]
fn identified_lines_are_close_to_the_thesis_lines() {
    let lines = identify(&BodyParams::default());
    let thesis = JointsConfig::default().p_bias;
    for (link, l) in lines.iter().enumerate() {
        let t = thesis[link];
        println!(
            "link {}: identified u- = {:.4}·θ + {:.2}, u+ = {:.4}·θ + {:.2} (rms {:.1}, {:.1}) | thesis u- = {}·θ + {}, u+ = {}·θ + {}",
            link + 1,
            l.minus.slope,
            l.minus.offset,
            l.plus.slope,
            l.plus.offset,
            l.rms_minus_counts,
            l.rms_plus_counts,
            t.bias_minus.slope,
            t.bias_minus.offset,
            t.bias_plus.slope,
            t.bias_plus.offset
        );
        let mut worst = 0.0f64;
        for &c in &IdentificationPlan::thesis().positions_counts[link] {
            let c = f64::from(c);
            let dm = at(l.minus, c) - at(t.bias_minus, c);
            let dp = at(l.plus, c) - at(t.bias_plus, c);
            println!(
                "  θ {c:5.0}: u- {:7.1} vs {:7.1} ({dm:+5.1}), u+ {:7.1} vs {:7.1} ({dp:+5.1})",
                at(l.minus, c),
                at(t.bias_minus, c),
                at(l.plus, c),
                at(t.bias_plus, c)
            );
            worst = worst.max(dm.abs()).max(dp.abs());
        }
        println!("  worst difference {worst:.1} PWM counts");
        assert!(worst < 25.0, "link {}: {worst}", link + 1);
    }
}

/// The lines the experiment found, used in the P + bias law: every step over the identified
/// range ends within 2 counts.
#[test]
fn p_bias_with_the_identified_lines_holds_within_2_counts() {
    let p = BodyParams::default();
    let lines = identify(&p);
    let mut ctrl = ControllerConfig::default();
    for (gains, l) in ctrl.joints.p_bias.iter_mut().zip(&lines) {
        *gains = l.gains(gains.kp);
    }
    for (link, steps) in [
        (
            0usize,
            [(295i16, 385i16), (385, 295), (320, 340), (360, 330)],
        ),
        (1, [(525, 620), (620, 525), (550, 575), (600, 560)]),
    ] {
        for (from, to) in steps {
            let mut q = IdentificationPlan::thesis().other_link_rad;
            q[link] = angle(link, f64::from(from));
            let mut body = body_with(&p, &ctrl, q);
            let mut refs = [0u16; 2];
            refs[link] = to as u16;
            refs[1 - link] = body.nodes()[node::LINK1 + 1 - link].measured_counts as u16;
            body.set_joint_refs(refs);
            let trace = record(&mut body, node::LINK1 + link, 3.0);
            let r = response(&trace, from, to, 2);
            println!("identified lines, link {} {from} → {to}: {r:?}", link + 1);
            assert!(
                r.final_error_counts.abs() <= 2,
                "link {} {from} → {to}: {r:?}",
                link + 1
            );
            assert!(r.settle_s.is_some_and(|t| t < 2.0), "{r:?}");
        }
    }
}

/// The experiment assumes no polarity: on an arm wired directly it finds `u⁺ > u⁻`.
#[test]
fn the_experiment_reads_the_polarity_off_the_arm() {
    let mut p = BodyParams::default();
    p.links[1].polarity = MotorPolarity::Direct;
    let plan = IdentificationPlan {
        positions_counts: [vec![300, 340], vec![540, 600]],
        ..IdentificationPlan::thesis()
    };
    let lines = identify_bias_lines(
        &p,
        &RobotConfig::default(),
        &ControllerConfig::default(),
        &plan,
    )
    .unwrap();
    for c in [540.0, 600.0] {
        assert!(at(lines[1].plus, c) > at(lines[1].minus, c));
        assert!(at(lines[1].plus, c) > 0.0);
    }
    assert!(at(lines[0].plus, 300.0) < at(lines[0].minus, 300.0));
}

#[test]
fn a_plan_that_cannot_give_lines_is_an_error() {
    let (p, r, c) = (
        BodyParams::default(),
        RobotConfig::default(),
        ControllerConfig::default(),
    );
    let one = IdentificationPlan {
        positions_counts: [vec![330], vec![540, 600]],
        ..IdentificationPlan::thesis()
    };
    let err = identify_bias_lines(&p, &r, &c, &one).unwrap_err();
    assert!(
        matches!(err, IdentifyError::TooFewSamples { link: 1, .. }),
        "{err}"
    );
    // Beyond the stops.
    let outside = IdentificationPlan {
        positions_counts: [vec![100, 330], vec![540, 600]],
        ..IdentificationPlan::thesis()
    };
    let err = identify_bias_lines(&p, &r, &c, &outside).unwrap_err();
    assert!(
        matches!(
            err,
            IdentifyError::Start {
                link: 1,
                position_counts: 100,
                ..
            }
        ),
        "{err}"
    );
    let bad = IdentificationPlan {
        ramp_step_s: 0.0,
        ..IdentificationPlan::thesis()
    };
    assert!(matches!(
        identify_bias_lines(&p, &r, &c, &bad),
        Err(IdentifyError::BadTiming(..))
    ));
}
