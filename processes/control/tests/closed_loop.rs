//! Closed-loop kinematic runs of the whole controller: a world-fixed (or moving) target, the
//! rig's own projection as a perfect vision system at the thesis's 180 ms, the controller at
//! 60 ms, the shared `DriveGeometry::integrate` as the platform and an arm that reaches its
//! references at a bounded joint speed. No firmware, no noise: what is checked is that the
//! laws, the sequencer and the frames fit together (turn toward, stop at `d_r`, grip).

use momac_control::Controller;
use momac_control::arm::ArmSolver;
use momac_types::config::{ControllerConfig, RobotConfig, SequencerMode};
use momac_types::geometry::frames::{world_from_arm_point, world_from_vehicle};
use momac_types::geometry::{Pose2, StereoRig};
use momac_types::msg::estimate::flags as est;
use momac_types::msg::{ActuatorCommand, Stage};
use momac_types::msg::{Phase, TargetEstimate, Trace, command::flags};
use nalgebra::Point3;
use proptest::prelude::*;

const CONTROL_MS: u64 = 60;
const VISION_EVERY: u64 = 3; // 180 ms
const MS: u64 = 1_000_000;

struct World {
    robot: RobotConfig,
    rig: StereoRig,
    controller: Controller,
    pose: Pose2,
    /// Measured joint counts: move toward the references by at most this many counts a tick.
    joints: [u16; 2],
    frame: u64,
}

impl World {
    fn new(mode: SequencerMode, pose: Pose2) -> Self {
        let mut cfg = ControllerConfig::default();
        cfg.sequencer = cfg.sequencer.with_mode(mode);
        Self::with_config(&cfg, pose)
    }

    fn with_config(cfg: &ControllerConfig, pose: Pose2) -> Self {
        let robot = RobotConfig::default();
        let rig = StereoRig::thesis();
        let controller = Controller::new(&robot, &rig, cfg);
        // The arm starts folded up: link 1 up, link 2 folded back.
        let arm = ArmSolver::new(&robot);
        let joints = arm.solve(&Point3::new(60.0, 150.0, 0.0)).unwrap().counts;
        Self {
            robot,
            rig,
            controller,
            pose,
            joints,
            frame: 0,
        }
    }

    fn target_in_arm(&self, world: &Point3<f64>) -> Point3<f64> {
        let arm_from_world =
            (world_from_vehicle(self.pose) * self.robot.mount().vehicle_from_arm()).inverse();
        arm_from_world * world
    }

    /// A perfect stereo measurement of a world point, or "not seen".
    fn measure(&mut self, now_ns: u64, world: &Point3<f64>) -> TargetEstimate {
        self.frame += 1;
        let p = self.target_in_arm(world);
        let p_left = self.rig.arm_to_left(&p);
        let mut trace = Trace::for_frame(self.frame, now_ns);
        trace.stamp(Stage::Triangulate, now_ns + 1);
        let left = self
            .rig
            .left
            .project(&p_left)
            .filter(|px| self.rig.left.contains(*px));
        let right = self
            .rig
            .right
            .project(&self.rig.to_right(&p_left))
            .filter(|px| self.rig.right.contains(*px));
        match (left, right) {
            (Some(l), Some(_)) => TargetEstimate {
                trace,
                flags: est::VALID | est::SEEN_LEFT | est::SEEN_RIGHT,
                point_left_mm: p_left.coords.into(),
                point_arm_mm: p.coords.into(),
                left_centroid_px: [l.u, l.v],
                elongation: 1.0,
                ..TargetEstimate::default()
            },
            _ => TargetEstimate {
                trace,
                ..TargetEstimate::default()
            },
        }
    }

    /// One control tick at tick index `k`.
    fn tick(&mut self, k: u64, world: &Point3<f64>, feedback: bool) -> ActuatorCommand {
        let now = k * CONTROL_MS * MS;
        // Frames on ticks 1, 4, 7, …: tick 0 has seen nothing yet.
        let fresh = (k % VISION_EVERY == 1).then(|| self.measure(now, world));
        if feedback {
            self.controller.observe_joints(now, self.joints);
        }
        let cmd = self.controller.step(now, fresh.as_ref());
        // The platform follows its rim speeds exactly (STOP means zero).
        let [l, r] = if cmd.has(flags::STOP) {
            [0.0, 0.0]
        } else {
            cmd.wheel_rim_mm_s
        };
        self.pose = self
            .robot
            .drive()
            .integrate(self.pose, l, r, CONTROL_MS as f64 * 1e-3);
        // The arm moves at most 8 counts a tick toward active references (~30 rpm on link 1).
        if cmd.has(flags::ARM_ACTIVE) && !cmd.has(flags::STOP) {
            for (j, goal) in self.joints.iter_mut().zip(cmd.joint_ref_counts) {
                let step = (goal as i32 - *j as i32).clamp(-8, 8);
                *j = (*j as i32 + step) as u16;
            }
        }
        cmd
    }
}

#[test]
fn sequential_run_turns_toward_stops_at_the_stopping_distance_and_grips() {
    // The target on its 150 mm stand, 1.6 m ahead and 350 mm to the right of the robot.
    let mut w = World::new(SequencerMode::Sequential, Pose2::default());
    let world = world_from_arm_point(
        Pose2::default(),
        &w.robot.mount(),
        &Point3::new(1600.0, -100.0, 350.0),
    );
    let mut reach_at = None;
    let mut phases = vec![];
    for k in 0..1000 {
        let cmd = w.tick(k, &world, true);
        let phase = cmd.phase().unwrap();
        if phases.last() != Some(&phase) {
            phases.push(phase);
        }
        if phase == Phase::Reach && reach_at.is_none() {
            reach_at = Some(k);
            let p = w.target_in_arm(&world);
            let d_t = p.x.hypot(p.z);
            assert!(d_t <= 500.0 + 15.0 && d_t > 450.0, "stopped at d_T = {d_t}");
            assert!(
                p.z.abs() < 15.0,
                "aligned with the arm plane: lateral {} mm",
                p.z
            );
        }
        if matches!(phase, Phase::Reach | Phase::Grip | Phase::Gripped) {
            let [l, r] = cmd.wheel_rim_mm_s;
            assert!(
                l.abs() < 15.0 && r.abs() < 15.0,
                "a static target: the platform only creeps while the arm works ({l}, {r})"
            );
        }
        if phase == Phase::Gripped {
            break;
        }
        assert!(k < 999, "no grip after 60 s: phases {phases:?}");
    }
    assert_eq!(
        phases,
        [
            Phase::Search,
            Phase::Approach,
            Phase::Reach,
            Phase::Grip,
            Phase::Gripped
        ]
    );
    // The robot turned right (clockwise) toward the target.
    assert!(w.pose.theta_rad < -0.05, "heading {}", w.pose.theta_rad);
    // The measured wrist is on the target.
    let wrist = ArmSolver::new(&w.robot).wrist_from_counts(w.joints);
    let err = (wrist - w.target_in_arm(&world)).norm();
    assert!(err < 15.0, "wrist {err} mm from the target");
}

#[test]
fn losing_the_target_in_approach_stops_then_resumes() {
    let mut w = World::new(SequencerMode::Sequential, Pose2::default());
    let visible = world_from_arm_point(
        Pose2::default(),
        &w.robot.mount(),
        &Point3::new(1500.0, -100.0, 100.0),
    );
    // Behind the robot: never seen.
    let hidden = Point3::new(-3000.0, 0.0, 150.0);
    for k in 0..30 {
        w.tick(k, &visible, false);
    }
    assert_eq!(w.controller.phase(), Phase::Approach);
    // A dropout shorter than lost_timeout (600 ms = 10 ticks after the last frame): the
    // platform stands still, it does not drive blind.
    for k in 30..37 {
        let cmd = w.tick(k, &hidden, false);
        if k >= 30 + VISION_EVERY {
            assert_eq!(cmd.phase(), Some(Phase::Lost));
            assert_eq!(cmd.wheel_rim_mm_s, [0.0, 0.0]);
        }
    }
    let pose = w.pose;
    for k in 37..40 {
        w.tick(k, &visible, false);
    }
    assert_eq!(w.controller.phase(), Phase::Approach);
    let cmd = w.tick(40, &visible, false);
    assert!(cmd.wheel_rim_mm_s.iter().all(|v| *v > 0.0));
    assert!(w.pose.x_mm > pose.x_mm, "drives again");
}

/// Runs `w` against a target at `target(t_s)` (world) until Gripped or `limit_s`; the phases
/// in order (consecutive repeats merged) and when it gripped.
fn run(
    w: &mut World,
    limit_s: f64,
    target: impl Fn(f64) -> Point3<f64>,
) -> (Vec<Phase>, Option<f64>) {
    let mut phases = vec![];
    let ticks = (limit_s * 1000.0 / CONTROL_MS as f64) as u64;
    for k in 0..ticks {
        let t_s = (k * CONTROL_MS) as f64 * 1e-3;
        let cmd = w.tick(k, &target(t_s), true);
        let phase = cmd.phase().unwrap();
        if phases.last() != Some(&phase) {
            phases.push(phase);
        }
        if phase == Phase::Gripped {
            return (phases, Some(t_s));
        }
    }
    (phases, None)
}

fn approach_to_reach(phases: &[Phase]) -> usize {
    phases
        .windows(2)
        .filter(|w| w[0] == Phase::Approach && w[1] == Phase::Reach)
        .count()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// A target anywhere around the robot, behind it included, at 0.8–2.5 m: Search turns
    /// until it is in view and the robot grips it.
    #[test]
    fn search_finds_a_target_anywhere_around_and_grips_it(
        bearing_deg in -180.0f64..180.0,
        distance_mm in 800.0f64..2500.0,
    ) {
        let mut w = World::new(SequencerMode::Sequential, Pose2::default());
        let b = bearing_deg.to_radians();
        let world = Point3::new(150.0 + distance_mm * b.cos(), distance_mm * b.sin(), 150.0);
        let (phases, gripped) = run(&mut w, 90.0, |_| world);
        prop_assert!(gripped.is_some(), "{phases:?}");
        prop_assert_eq!(approach_to_reach(&phases), 1, "{:?}", phases);
    }

    /// A target moving at up to 50 mm/s in any direction, from 0.9–1.8 m ahead: the robot
    /// follows it, Approach hands it to Reach at most twice — no Approach ↔ Reach cycle — and
    /// grips it.
    #[test]
    fn a_moving_target_is_followed_without_an_approach_reach_cycle(
        bearing_deg in -15.0f64..15.0,
        distance_mm in 900.0f64..1800.0,
        heading_deg in -180.0f64..180.0,
        speed_mm_s in 0.0f64..50.0,
    ) {
        let mut w = World::new(SequencerMode::Sequential, Pose2::default());
        let b = bearing_deg.to_radians();
        let start = Point3::new(150.0 + distance_mm * b.cos(), distance_mm * b.sin(), 150.0);
        let h = heading_deg.to_radians();
        let v = nalgebra::Vector3::new(h.cos(), h.sin(), 0.0) * speed_mm_s;
        let (phases, gripped) = run(&mut w, 60.0, |t| start + v * t);
        prop_assert!(approach_to_reach(&phases) <= 2, "{:?}", phases);
        prop_assert!(gripped.is_some(), "{speed_mm_s:.0} mm/s at {heading_deg:.0}°: {phases:?}");
    }
}

/// A target crossing in front of the robot at 40 mm/s is gripped.
#[test]
fn a_crossing_target_is_gripped() {
    for (speed, side) in [(40.0, 1.0), (40.0, -1.0), (50.0, 1.0), (30.0, -1.0)] {
        let mut w = World::new(SequencerMode::Sequential, Pose2::default());
        let start = Point3::new(1650.0, 0.0, 150.0);
        let (phases, gripped) = run(&mut w, 60.0, |t| {
            start + nalgebra::Vector3::new(0.0, side * speed * t, 0.0)
        });
        assert!(gripped.is_some(), "{speed} mm/s: {phases:?}");
        assert_eq!(approach_to_reach(&phases), 1, "{speed} mm/s: {phases:?}");
    }
}

#[test]
fn cooperative_run_shares_a_receding_target() {
    // Start already close: the target reaches the workspace within a few ticks. No grip in
    // this run (it would stop the platform): the dwell is a minute, the most the file allows
    // and far longer than this run.
    let mut cfg = ControllerConfig::default();
    cfg.sequencer = cfg
        .sequencer
        .with_mode(SequencerMode::Cooperative)
        .with_grip_dwell(std::time::Duration::from_secs(60))
        .unwrap();
    let mut w = World::with_config(&cfg, Pose2::default());
    let start = world_from_arm_point(
        Pose2::default(),
        &w.robot.mount(),
        &Point3::new(560.0, -100.0, 0.0),
    );
    let mut k = 0;
    while w.controller.phase() != Phase::Reach {
        w.tick(k, &start, true);
        k += 1;
        assert!(k < 200, "never reached the workspace");
    }
    // The target now recedes along the robot's heading at 30 mm/s for 3 s.
    let speed = 30.0;
    let t0 = k;
    let x0 = w.pose.x_mm;
    let mut sum_v = 0.0;
    let mut n = 0.0;
    for i in 0..50 {
        let t = (i as f64) * CONTROL_MS as f64 * 1e-3;
        let world = Point3::new(start.x + speed * t, start.y, start.z);
        let cmd = w.tick(t0 + i, &world, true);
        assert_eq!(cmd.phase(), Some(Phase::Reach));
        if i >= 10 {
            sum_v += 0.5 * (cmd.wheel_rim_mm_s[0] + cmd.wheel_rim_mm_s[1]);
            n += 1.0;
        }
    }
    let mean = sum_v / n;
    let x_i = {
        let p = w.target_in_arm(&Point3::new(start.x + speed * 3.0, start.y, start.z));
        p.x.hypot(p.y)
    };
    let alpha = momac_control::workspace::workspace_alpha(x_i, 600.0);
    let expected = (1.0 - alpha) * speed;
    assert!(
        (mean - expected).abs() < 0.1 * expected,
        "platform {mean} mm/s vs (1−α)·v = {expected}"
    );
    assert!(w.pose.x_mm - x0 > 50.0, "the platform followed");
}
