//! Physics sanity: falls, energy, sticking, servos, no NaN, determinism.

use proptest::prelude::*;

use super::*;
use crate::body::arm::Arm;
use crate::body::servo;

/// Friction, springs and motor torque off.
fn frictionless(mut p: BodyParams) -> BodyParams {
    for l in &mut p.links {
        l.breakaway_nm = 0.0;
        l.breakaway_per_load = 0.0;
        l.spring_nm_per_rad = 0.0;
    }
    p
}

#[test]
fn with_zero_pwm_and_no_spring_or_friction_the_arm_falls_to_its_stops() {
    let p = frictionless(BodyParams::default());
    let mut body = body_with(&p, &ControllerConfig::default(), [0.3, -0.5]);
    for n in [node::LINK1, node::LINK2] {
        body.set_duty_override(n, Some(0)).unwrap();
    }
    let mut at_stop_s = None;
    for _ in 0..8000 {
        body.step(0.001);
        let s = body.state();
        assert!(
            s.joint_rad
                .iter()
                .chain(&s.joint_rad_s)
                .all(|x| x.is_finite())
        );
        if at_stop_s.is_none() && s.joint_rad[0] == p.links[0].min_rad {
            at_stop_s = Some(s.time_s);
        }
    }
    let s = body.state();
    // Link 1 falls forward and down onto its lower stop and stays there; link 2 swings to
    // hang straight down (θ1 + θ2 = −π/2, inside its stops) and comes to rest.
    assert_eq!(s.joint_rad[0], p.links[0].min_rad, "{s:?}");
    assert_eq!(s.joint_rad_s[0], 0.0);
    let absolute = s.joint_rad[0] + s.joint_rad[1];
    assert!(
        (absolute + std::f64::consts::FRAC_PI_2).abs() < 0.01,
        "{s:?}"
    );
    assert!(s.joint_rad_s[1].abs() < 0.01, "{s:?}");
    // The shorted motors (0 V across them) brake the fall: 1.2 rad takes seconds, not the
    // ~0.3 s of a free fall.
    let t = at_stop_s.expect("reached the stop");
    assert!((1.0..7.0).contains(&t), "reached the stop after {t} s");
}

/// With the motors disconnected, no friction and no stops in reach, the arm is a
/// conservative double pendulum: semi-implicit Euler at 1 ms keeps its energy (no growth).
#[test]
fn energy_does_not_blow_up_with_a_1_ms_step() {
    let mut p = frictionless(BodyParams::default());
    for l in &mut p.links {
        l.motor.back_emf_v_s_per_rad = 1e-12;
        l.motor.viscous_nm_s_per_rad = 0.0;
        l.min_rad = -100.0;
        l.max_rad = 100.0;
    }
    for dt in [1e-3, 250e-6] {
        let mut arm = Arm::new(p.links, [300.0, 250.0], [0.3, -0.4]);
        arm.set_state([0.3, -0.4], [1.0, -2.0]);
        let e0 = arm.kinetic_energy() + arm.potential_energy(arm.angles());
        let mut worst = 0.0f64;
        let steps = (5.0 / dt) as usize;
        for _ in 0..steps {
            arm.step([0.0, 0.0], dt);
            let e = arm.kinetic_energy() + arm.potential_energy(arm.angles());
            worst = worst.max((e - e0).abs());
        }
        println!("dt {dt}: worst energy error {worst:.4} J of E0 {e0:.3} J");
        // Energy scale: the potential swing of the arm, m·g·l ≈ 5 J.
        let tol = if dt > 5e-4 { 0.05 } else { 0.015 };
        assert!(
            worst < tol * 5.0,
            "dt {dt}: energy strayed {worst} J from {e0} J"
        );
    }
}

#[test]
fn a_link_at_rest_below_breakaway_stays_at_rest() {
    let p = BodyParams::default();
    let robot = RobotConfig::default();
    let q = [angle(0, 330.0), angle(1, 580.0)];
    let mut body = body_with(&p, &ControllerConfig::default(), q);
    // The predicted breakaway band of each link at this pose; link 2 is held at its centre,
    // link 1 at its centre and at ± 90 % of its half-width.
    let band = |link| {
        let (um, up) = crate::body::identify::predicted_breakaway(&p, &robot, link, q);
        (0.5 * (um + up), 0.5 * (um - up).abs(), up)
    };
    let (c1, half1, up1) = band(0);
    let (c2, _, _) = band(1);
    for frac in [-0.9, 0.0, 0.9] {
        let u = (c1 + frac * half1).round() as i16;
        body.set_duty_override(node::LINK1, Some(u)).unwrap();
        body.set_duty_override(node::LINK2, Some(c2.round() as i16))
            .unwrap();
        body.step(1.0);
        let s = body.state();
        assert_eq!(s.joint_rad[0], q[0], "u {u} moved link 1");
        assert_eq!(s.joint_rad_s, [0.0, 0.0]);
    }
    // Past the breakaway it moves, up for the u⁺ side.
    body.set_duty_override(node::LINK1, Some((up1 - 3.0).round() as i16))
        .unwrap();
    body.step(0.5);
    assert!(body.state().joint_rad[0] > q[0]);
}

#[test]
fn servos_track_with_their_time_constant_after_the_next_frame() {
    let mut body = body_at([0.0, 0.0]);
    let robot = RobotConfig::default();
    assert_eq!(body.servo_pulse_us(), [1500, 1500, robot.fingers().open_us]);
    body.step(0.010);
    // A small step (slew limit not reached): 1500 → 1550 µs is 9° of pitch.
    body.set_servo_pulses([1550, 1500, robot.fingers().open_us]);
    body.step(0.001);
    assert_eq!(
        body.servo_pulse_us()[servo::PITCH],
        1500,
        "not before the next frame"
    );
    let target = robot.pitch_servo().angle_rad(1550);
    let mut t_frame = None;
    let mut t63 = None;
    for _ in 0..2000 {
        body.step(0.0005);
        let t = body.time_s();
        if t_frame.is_none() && body.servo_pulse_us()[servo::PITCH] == 1550 {
            t_frame = Some(t);
        }
        if t63.is_none() && body.state().gripper_rad[servo::PITCH] >= 0.632 * target {
            t63 = Some(t);
        }
    }
    let (t_frame, t63) = (t_frame.unwrap(), t63.unwrap());
    // Seen at the end of the 0.5 ms call that crossed the 40 ms frame.
    assert!(
        t_frame > 0.040 && t_frame <= 0.0405 + 1e-9,
        "the pulse changed at {t_frame} s, not the 40 ms frame"
    );
    let tau = BodyParams::default().servos.pitch.time_constant_s;
    assert!(
        ((t63 - 0.040) - tau).abs() < 0.002,
        "63 % after {} s",
        t63 - 0.040
    );
    // The fingers close to 0 from the open angle; pulses outside the range are clamped.
    body.set_servo_pulses([2600, 10, robot.fingers().closed_us]);
    body.step(2.0);
    assert_eq!(
        body.servo_pulse_us(),
        [2000, 1000, robot.fingers().closed_us]
    );
    let g = body.state().gripper_rad;
    assert!(g[servo::FINGERS].abs() < 1e-3, "{g:?}");
    assert!((g[servo::PITCH] - std::f64::consts::FRAC_PI_2).abs() < 1e-3);
}

#[test]
fn a_large_servo_step_is_slew_limited() {
    let mut body = body_at([0.0, 0.0]);
    // Commanded before the first step: output from the frame at t = 0.
    body.set_servo_pulses([2000, 1500, 1000]);
    body.step(0.1);
    // 90° away with τ = 0.15 s would start at 10 rad/s: the 5.2 rad/s limit holds it.
    let pitch = body.state().gripper_rad[servo::PITCH];
    assert!((pitch - 0.52).abs() < 1e-9, "{pitch}");
}

#[test]
fn step_carries_remainders_and_ignores_nonsense() {
    let mut a = body_at([0.2, -0.6]);
    let mut b = a.clone();
    a.set_wheel_refs([150, 120]);
    b.set_wheel_refs([150, 120]);
    // 1 s in one call vs 10000 calls of 0.1 ms (each below the 0.25 ms step).
    a.step(1.0);
    for _ in 0..10_000 {
        b.step(1e-4);
    }
    assert_eq!(a.state(), b.state());
    assert_eq!(a.nodes(), b.nodes());
    assert!((a.time_s() - 1.0).abs() < 1e-12);
    a.step(0.0);
    assert!((a.time_s() - 1.0).abs() < 1e-12);
}

#[test]
fn runs_are_deterministic() {
    let run = || {
        let mut b = body_at([0.2, -0.6]);
        b.set_wheel_refs([200, -90]);
        b.set_joint_refs([360, 600]);
        b.set_servo_pulses([1200, 1800, 2000]);
        b.step(2.0);
        (b.state(), b.nodes())
    };
    assert_eq!(run(), run());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// Whatever the commands (full efforts into the stops, wild references and pulses), every
    /// state stays finite and within the stops.
    #[test]
    fn no_command_sequence_makes_a_nan(
        cmds in proptest::collection::vec(
            (any::<[i16; 2]>(), any::<[u16; 2]>(), any::<[u16; 3]>(), -600i16..=600, -600i16..=600, 0.0f64..0.2),
            1..12,
        ),
    ) {
        let p = BodyParams::default();
        let mut body = body_at([0.0, -1.0]);
        for (wheels, joints, pulses, u1, u2, dt) in cmds {
            body.set_wheel_refs(wheels);
            body.set_joint_refs(joints);
            body.set_servo_pulses(pulses);
            if u1 % 3 == 0 {
                body.set_duty_override(node::LINK1, Some(u1)).unwrap();
                body.set_duty_override(node::LINK2, Some(u2)).unwrap();
            } else {
                body.set_duty_override(node::LINK1, None).unwrap();
                body.set_duty_override(node::LINK2, None).unwrap();
            }
            body.step(dt);
            let s = body.state();
            let all = [
                s.pose.x_mm, s.pose.y_mm, s.pose.theta_rad, s.wheel_rad_s[0], s.wheel_rad_s[1],
                s.joint_rad[0], s.joint_rad[1], s.joint_rad_s[0], s.joint_rad_s[1],
                s.gripper_rad[0], s.gripper_rad[1], s.gripper_rad[2],
            ];
            prop_assert!(all.iter().all(|x| x.is_finite()), "{:?}", s);
            for i in 0..2 {
                prop_assert!((p.links[i].min_rad..=p.links[i].max_rad).contains(&s.joint_rad[i]));
            }
            for n in body.nodes() {
                prop_assert!(n.pwm.abs() <= 512);
            }
        }
    }
}
