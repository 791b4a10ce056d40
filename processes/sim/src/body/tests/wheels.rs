//! The wheels: commanded speeds move the robot as dead reckoning predicts; fig 6.5's step.

use momac_types::geometry::{DeadReckoning, DriveGeometry};

use super::*;

const DRIVE: DriveGeometry = DriveGeometry::THESIS_ASSUMED;

/// Rim speed (mm/s) → the wheel node's reference, back-EMF counts.
fn counts(rim_mm_s: f64) -> i16 {
    (DRIVE.wheel_rad_s(rim_mm_s) * BodyParams::default().emf_counts_per_rad_s()).round() as i16
}

/// After `settle_s` at the commanded rim speeds, the body over the next `run_s` against
/// dead reckoning fed with the *commanded* speeds from the settled pose. Returns the position
/// error, the distance travelled and the heading error.
fn against_dead_reckoning(v_left: f64, v_right: f64, settle_s: f64, run_s: f64) -> (f64, f64, f64) {
    let mut body = body_at([0.0, 0.0]);
    body.set_wheel_refs([counts(v_left), counts(v_right)]);
    body.step(settle_s);
    let start = body.state().pose;
    let mut dr = DeadReckoning::new(DRIVE, start);
    dr.update(0, v_left, v_right);
    let ms = (run_s * 1000.0) as u64;
    for k in 1..=ms {
        body.step(0.001);
        dr.update(k * 1_000_000, v_left, v_right);
    }
    let (got, want) = (body.state().pose, dr.pose());
    let err = (got.x_mm - want.x_mm).hypot(got.y_mm - want.y_mm);
    let travelled = (want.x_mm - start.x_mm).hypot(want.y_mm - start.y_mm);
    (err, travelled, (got.theta_rad - want.theta_rad).abs())
}

/// Tolerance: 3 % of the distance, 2° of heading (the references are whole counts, 0.4 %
/// of rim speed per count at 100 mm/s, and the PI holds the measured EMF within a count).
#[test]
fn commanded_wheel_speeds_move_the_robot_as_dead_reckoning_predicts() {
    for (vl, vr) in [
        (200.0, 200.0),
        (100.0, 180.0),
        (150.0, 60.0),
        (-120.0, 120.0),
        (-100.0, -100.0),
    ] {
        let (err, dist, heading) = against_dead_reckoning(vl, vr, 0.5, 2.0);
        println!(
            "rims {vl:6.1} {vr:6.1} mm/s: position error {err:5.2} mm over {dist:6.1} mm, heading {:.3}°",
            heading.to_degrees()
        );
        assert!(
            err <= 0.03 * dist.max(10.0),
            "({vl}, {vr}): {err} mm over {dist} mm"
        );
        assert!(
            heading < 2f64.to_radians(),
            "({vl}, {vr}): heading off {heading} rad"
        );
    }
}

#[test]
fn straight_at_200_mm_s_the_measured_counts_hold_the_reference() {
    let mut body = body_at([0.0, 0.0]);
    let c = counts(200.0);
    assert_eq!(c, 246);
    body.set_wheel_refs([c, c]);
    body.step(0.5);
    let x0 = body.state().pose.x_mm;
    let mut worst = 0;
    for _ in 0..1000 {
        body.step(0.001);
        for n in [node::LEFT_WHEEL, node::RIGHT_WHEEL] {
            worst = worst.max((body.nodes()[n].measured_counts - c).abs());
        }
    }
    assert!(worst <= 3, "measured strays {worst} counts from {c}");
    let s = body.state();
    let speed = s.pose.x_mm - x0;
    assert!((speed - 200.0).abs() < 2.0, "{speed} mm/s");
    assert!(
        s.pose.y_mm.abs() < 1e-6 && s.pose.theta_rad.abs() < 1e-9,
        "{s:?}"
    );
    // The truth agrees with the counts: 246 / 61.44 = 4.004 rad/s.
    assert!((s.wheel_rad_s[0] - 246.0 / 61.44).abs() < 0.02, "{s:?}");
}

#[test]
fn stop_wheels_stops_the_robot_and_clears_the_integrators() {
    let mut body = body_at([0.0, 0.0]);
    body.set_wheel_refs([counts(150.0), counts(150.0)]);
    body.step(1.0);
    body.stop_wheels();
    for n in [node::LEFT_WHEEL, node::RIGHT_WHEEL] {
        assert_eq!(body.nodes()[n].reference_counts, 0);
    }
    let x = body.state().pose.x_mm;
    body.step(1.0);
    let s = body.state();
    assert_eq!(s.wheel_rad_s, [0.0, 0.0], "{s:?}");
    // It coasts to a stop in well under 30 mm (the shorted motors and the worm gears brake).
    assert!(s.pose.x_mm - x < 30.0, "coasted {} mm", s.pose.x_mm - x);
    // At rest the PI integrates the ±1-count quantisation of the EMF estimate, but stays
    // inside the wheels' breakaway (0.14 N·m ≈ 26 PWM counts): the robot stays put.
    let x = body.state().pose.x_mm;
    for _ in 0..5000 {
        body.step(0.001);
        assert!(body.nodes()[node::LEFT_WHEEL].pwm.abs() <= 30);
    }
    assert!(
        (body.state().pose.x_mm - x).abs() < 1.0,
        "crept {} mm",
        body.state().pose.x_mm - x
    );
}

/// Fig 6.5: the wheels' step under the PI of Table 7.2 (400, 10), next to P alone.
#[test]
fn wheel_step_response_like_fig_6_5() {
    let to = counts(200.0);
    let mut rows = Vec::new();
    for (kp, ki) in [(400, 0), (400, 10)] {
        let mut body = body_at([0.0, 0.0]);
        for n in [node::LEFT_WHEEL, node::RIGHT_WHEEL] {
            body.set_law(n, JointLaw::Pi, kp, ki, None).unwrap();
        }
        body.set_wheel_refs([to, to]);
        let trace = record(&mut body, node::LEFT_WHEEL, 1.5);
        let r = response(&trace, 0, to, 3);
        println!(
            "wheel Kp {kp} Ki {ki:2}: rise {:?} s, overshoot {:.0} counts, final error {} counts, settle(±3) {:?} s, peak {} PWM",
            r.rise_s, r.overshoot_counts, r.final_error_counts, r.settle_s, r.peak_effort
        );
        rows.push(r);
    }
    let (p, pi) = (rows[0], rows[1]);
    // P alone leaves the error the loop gain allows (about half the step, eq 6.7 × Kp/256).
    assert!(p.final_error_counts > 60, "{p:?}");
    assert!(pi.final_error_counts.abs() <= 2, "{pi:?}");
    let rise = pi.rise_s.unwrap();
    assert!((0.03..0.2).contains(&rise), "{pi:?}");
    assert!(pi.overshoot_counts <= 0.1 * f64::from(to), "{pi:?}");
    assert!(pi.settle_s.unwrap() < 0.5, "{pi:?}");
}
