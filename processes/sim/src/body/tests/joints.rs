//! The link laws on the simulated arm: fig 6.3–6.4's tuning steps, PI vs P + bias (fig 7.15 vs
//! 7.20), and the thesis's own bias lines in the simulator.

use super::*;

/// Time for the first 30 % of the step, s (P alone never gets near 90 % under load).
fn t30(trace: &[Sample], from: i16, to: i16) -> Option<f64> {
    let span = f64::from(to - from);
    trace
        .iter()
        .find(|s| f64::from(s.measured - from) / span >= 0.3)
        .map(|s| s.t_s)
}

/// Fig 6.3 (link 1) and 6.4 (link 2): P alone at Kp 800, 1000, 2000, then the PI with the
/// thesis's first (Ki 10) and final (Ki 4 / 6) integral gains, on a 150-count step. Higher
/// Kp rises faster and leaves less error; P alone leaves an error under the static load; the
/// final PI removes it.
#[test]
fn link_step_responses_like_fig_6_3_and_6_4() {
    for (link, from, to, pi) in [
        (0usize, 300i16, 450i16, (1200, 4)),
        (1, 500, 650, (1400, 6)),
    ] {
        println!(
            "link {} step {from} → {to} counts (other link level/straight):",
            link + 1
        );
        let mut p_only = Vec::new();
        for kp in [800, 1000, 2000] {
            let (trace, r) = link_step(
                link,
                JointLaw::Pi,
                PiGains { kp, ki: 0 },
                from,
                to,
                0.0,
                3.0,
            );
            let rise = t30(&trace, from, to);
            println!(
                "  P  Kp {kp:4}        : 30 % at {rise:?} s, final error {:3} counts, overshoot {:2}, peak {} PWM",
                r.final_error_counts, r.overshoot_counts, r.peak_effort
            );
            p_only.push((rise, r));
        }
        for w in p_only.windows(2) {
            let ((ra, a), (rb, b)) = (w[0], w[1]);
            assert!(
                rb.unwrap() <= ra.unwrap(),
                "higher Kp rises faster: {ra:?} {rb:?}"
            );
            assert!(b.final_error_counts < a.final_error_counts, "{a:?} {b:?}");
        }
        assert!(
            p_only.iter().all(|(_, r)| r.final_error_counts > 2),
            "P alone leaves a steady error under load"
        );
        for ki in [10, pi.1] {
            let gains = PiGains { kp: pi.0, ki };
            let (trace, r) = link_step(link, JointLaw::Pi, gains, from, to, 0.0, 12.0);
            println!(
                "  PI Kp {} Ki {ki:2}: rise {:?} s, overshoot {:2} counts, final error {:2}, settle(±2) {:?} s, 30 % at {:?} s",
                pi.0,
                r.rise_s,
                r.overshoot_counts,
                r.final_error_counts,
                r.settle_s,
                t30(&trace, from, to)
            );
            if ki == pi.1 {
                assert!(
                    r.final_error_counts.abs() <= 2,
                    "the final PI removes the error: {r:?}"
                );
                assert!(r.settle_s.is_some(), "{r:?}");
            }
        }
    }
}

/// One link's steps up and down, PI and P + bias (the controller's defaults: Table 7.2's
/// gains, the thesis's lines): each converges to ±2 counts, and P + bias settles faster.
fn compare(link: usize, steps: &[(i16, i16)]) -> (f64, f64) {
    let ctrl = ControllerConfig::default();
    let pi = ctrl.joints.pi[link];
    let (mut sum_pi, mut sum_pb) = (0.0, 0.0);
    for &(from, to) in steps {
        let (_, a) = link_step(link, JointLaw::Pi, pi, from, to, 0.0, 14.0);
        let (_, b) = link_step(link, JointLaw::PBias, pi, from, to, 0.0, 3.0);
        println!(
            "link {} {from} → {to}: PI settle(±2) {:?} s overshoot {} final {} | P+bias settle {:?} s overshoot {} final {}",
            link + 1,
            a.settle_s,
            a.overshoot_counts,
            a.final_error_counts,
            b.settle_s,
            b.overshoot_counts,
            b.final_error_counts
        );
        assert!(a.final_error_counts.abs() <= 2, "PI {from} → {to}: {a:?}");
        assert!(
            b.final_error_counts.abs() <= 2,
            "P + bias {from} → {to}: {b:?}"
        );
        sum_pi += a.settle_s.expect("PI settles");
        sum_pb += b.settle_s.expect("P + bias settles");
    }
    (sum_pi, sum_pb)
}

#[test]
fn link_1_p_bias_settles_faster_than_pi_like_fig_7_20_vs_7_15() {
    let (pi, pb) = compare(0, &[(310, 370), (370, 310), (300, 340), (350, 320)]);
    println!("link 1 total settling: PI {pi:.2} s, P + bias {pb:.2} s");
    assert!(pb < 0.25 * pi, "P + bias {pb} s vs PI {pi} s");
}

#[test]
fn link_2_p_bias_settles_faster_than_pi_like_fig_7_20_vs_7_15() {
    let (pi, pb) = compare(1, &[(540, 620), (620, 540), (560, 600), (600, 530)]);
    println!("link 2 total settling: PI {pi:.2} s, P + bias {pb:.2} s");
    assert!(pb < pi, "P + bias {pb} s vs PI {pi} s");
}

/// Without the polarity the thesis's law is positive feedback on this arm: the link runs to a
/// stop instead of the reference.
#[test]
fn a_direct_node_on_a_reversed_motor_runs_away() {
    let q = [angle(0, 330.0), 0.0];
    let mut body = body_at(q);
    let mut wrong = body.clone();
    body.set_joint_refs([450, 754]);
    body.step(2.0);
    assert!((body.nodes()[node::LINK1].measured_counts - 450).abs() <= 2);
    // The same arm with link 1's node built as if its motor were direct.
    wrong.links[0].servo = wrong.links[0]
        .servo
        .clone()
        .with_polarity(crate::firmware::MotorPolarity::Direct);
    wrong.set_joint_refs([450, 754]);
    wrong.step(4.0);
    let m = wrong.nodes()[node::LINK1].measured_counts;
    let stop =
        RobotConfig::default().pots()[0].counts_exact(BodyParams::default().links[0].min_rad);
    assert!(
        f64::from(m) < stop + 2.0,
        "a mis-wired node drives the link to its stop, got {m}"
    );
}
