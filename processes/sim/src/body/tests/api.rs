//! The `Body` API the main controller's emulation drives.

use momac_types::config::BiasLine;
use momac_types::geometry::ArmGeometry;

use super::*;
use crate::body::{BodyError, NoSuchNode, SetLawError};
use crate::firmware::GainError;

#[test]
fn a_new_body_holds_where_it_starts() {
    let q = [angle(0, 340.0), angle(1, 600.0)];
    let body = body_at(q);
    let n = body.nodes();
    assert_eq!(n[node::LINK1].measured_counts, 340);
    assert_eq!(n[node::LINK2].measured_counts, 600);
    assert_eq!(n[node::LINK1].reference_counts, 340);
    assert_eq!(n[node::LEFT_WHEEL].reference_counts, 0);
    assert_eq!(body.joint_laws(), [JointLaw::PBias; 2]);
    let s = body.state();
    assert_eq!(s.joint_rad, q);
    assert_eq!(s.time_s, 0.0);
}

#[test]
fn joint_references_follow_and_hold_arm_freezes_them() {
    let mut body = body_at([angle(0, 320.0), angle(1, 560.0)]);
    body.set_joint_refs([360, 5000]);
    assert_eq!(
        body.nodes()[node::LINK2].reference_counts,
        1023,
        "clamped to the ADC"
    );
    body.set_joint_refs([360, 590]);
    body.step(0.3);
    // Moving: hold where it is now.
    body.hold_arm();
    let held = body.nodes().map(|n| n.reference_counts);
    let now = body.state().joint_rad;
    let pots = RobotConfig::default().pots();
    assert_eq!(held[node::LINK1], pots[0].counts(now[0]).unwrap() as i16);
    assert_eq!(held[node::LINK2], pots[1].counts(now[1]).unwrap() as i16);
    body.step(2.0);
    for (n, l) in [(node::LINK1, 0usize), (node::LINK2, 1)] {
        let m = body.nodes()[n].measured_counts;
        assert!(
            (m - held[n]).abs() <= 3,
            "link {} {m} vs {}",
            l + 1,
            held[n]
        );
    }
}

#[test]
fn set_law_switches_and_validates() {
    let mut body = body_at([angle(0, 330.0), angle(1, 580.0)]);
    body.set_law(node::LINK1, JointLaw::Pi, 1200, 4, None)
        .unwrap();
    assert_eq!(body.joint_laws(), [JointLaw::Pi, JointLaw::PBias]);
    assert_eq!(
        body.links[0].servo.pi().gains(),
        PiGains { kp: 1200, ki: 4 }
    );
    // New lines in, exactly as Q16 values divided by 2¹⁶.
    let minus = BiasLine {
        slope: -19_000.0 / 65_536.0,
        offset: 16_000_000.0 / 65_536.0,
    };
    let plus = BiasLine {
        slope: 37_000.0 / 65_536.0,
        offset: -27_000_000.0 / 65_536.0,
    };
    body.set_law(node::LINK1, JointLaw::PBias, 1100, 0, Some((minus, plus)))
        .unwrap();
    let g = body.links[0].servo.p_bias().gains();
    assert_eq!((g.kp, g.bias_minus, g.bias_plus), (1100, minus, plus));
    // Lines kept when none are given.
    body.set_law(node::LINK1, JointLaw::PBias, 1300, 0, None)
        .unwrap();
    assert_eq!(body.links[0].servo.p_bias().gains().bias_plus, plus);
    // The wheels run their PI only.
    body.set_law(node::RIGHT_WHEEL, JointLaw::Pi, 500, 12, None)
        .unwrap();
    assert_eq!(body.wheels[1].pi.gains(), PiGains { kp: 500, ki: 12 });
    assert_eq!(
        body.set_law(node::LEFT_WHEEL, JointLaw::PBias, 1, 0, None),
        Err(SetLawError::WheelLaw {
            node: 0,
            law: JointLaw::PBias
        })
    );
    assert_eq!(
        body.set_law(4, JointLaw::Pi, 1, 0, None),
        Err(SetLawError::NoSuchNode(NoSuchNode(4)))
    );
    // Bad gains leave the node as it was.
    let before = body.links[1].servo.clone();
    let err = body
        .set_law(node::LINK2, JointLaw::Pi, -5, 0, None)
        .unwrap_err();
    assert!(matches!(
        err,
        SetLawError::Gains {
            node: 3,
            source: GainError::GainOutOfRange { gain: "kp", .. }
        }
    ));
    let nan = BiasLine {
        slope: f64::NAN,
        offset: 0.0,
    };
    assert!(
        body.set_law(node::LINK2, JointLaw::PBias, 1400, 0, Some((nan, plus)))
            .is_err()
    );
    assert_eq!(body.links[1].servo, before);
}

#[test]
fn a_duty_override_drives_open_loop_within_the_limit() {
    let mut body = body_at([angle(0, 330.0), angle(1, 580.0)]);
    body.set_duty_override(node::LEFT_WHEEL, Some(900)).unwrap();
    body.step(0.002);
    assert_eq!(body.nodes()[node::LEFT_WHEEL].pwm, 512);
    body.step(0.5);
    assert!(body.state().wheel_rad_s[0] > 5.0);
    body.set_duty_override(node::LEFT_WHEEL, None).unwrap();
    body.step(1.0);
    assert!(body.state().wheel_rad_s[0].abs() < 0.05);
    assert_eq!(body.set_duty_override(7, Some(0)), Err(NoSuchNode(7)));
}

#[test]
fn currents_are_reported_in_shunt_counts() {
    let mut body = body_at([0.0, 0.0]);
    // Stall-ish: full duty on a wheel from rest, 12 V / 8 Ω = 1.5 A → 147 counts at first.
    body.set_duty_override(node::LEFT_WHEEL, Some(512)).unwrap();
    body.step(0.003);
    let c = body.nodes()[node::LEFT_WHEEL].current_counts;
    assert!((100..=148).contains(&c), "{c}");
    // Running free it draws little.
    body.step(1.0);
    let c = body.nodes()[node::LEFT_WHEEL].current_counts;
    assert!((0..30).contains(&c), "{c}");
}

#[test]
fn bad_starts_are_refused() {
    let p = BodyParams::default();
    let (r, c) = (RobotConfig::default(), ControllerConfig::default());
    let start = |q: [f64; 2]| BodyStart {
        pose: Pose2::default(),
        joint_rad: q,
    };
    assert_eq!(
        Body::new(&p, &r, &c, start([f64::NAN, 0.0])).unwrap_err(),
        BodyError::StartNotFinite
    );
    assert!(matches!(
        Body::new(&p, &r, &c, start([3.0, 0.0])).unwrap_err(),
        BodyError::StartOutsideStops { link: 1, .. }
    ));
    let short = r
        .clone()
        .with_arm(ArmGeometry {
            l2_mm: 150.0,
            ..r.arm()
        })
        .unwrap();
    assert!(matches!(
        Body::new(&p, &short, &c, start([0.0, 0.0])).unwrap_err(),
        BodyError::ComBeyondLink { link: 2, .. }
    ));
    let mut wide = p.clone();
    wide.links[1].min_rad = -3.4;
    assert!(matches!(
        Body::new(&wide, &r, &c, start([0.0, 0.0])).unwrap_err(),
        BodyError::StopOutsidePot { link: 2, .. }
    ));
    let mut gains = c.clone();
    gains.wheel_pi.ki = -1;
    assert!(matches!(
        Body::new(&p, &r, &gains, start([0.0, 0.0])).unwrap_err(),
        BodyError::WheelGains(_)
    ));
    let mut gains = c.clone();
    gains.joints.pi[1].kp = -1;
    assert!(matches!(
        Body::new(&p, &r, &gains, start([0.0, 0.0])).unwrap_err(),
        BodyError::LinkGains(_)
    ));
}
