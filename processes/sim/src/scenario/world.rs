//! The world around the robot: the target's scripted motion, the grasp rule, and the world
//! truth the simulator publishes.

use momac_types::config::RobotConfig;
use momac_types::geometry::arm::wrap_pi;
use momac_types::geometry::frames::world_from_vehicle;
use momac_types::geometry::{ArmGeometry, ArmMount, JointAngles, Pose2};
use momac_types::msg::MAX_DISTRACTORS;
use momac_types::msg::{Trace, WorldTruth};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::file::{Distractor, GraspSpec, Scenario, TargetShape};
use super::motion::Trajectory;

/// The robot's state as the body simulation holds it: all the world needs to know of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotTruth {
    /// Mid-axle point and heading in `F0`.
    pub pose: Pose2,
    /// Link 1 and link 2 joint angles `θ1`, `θ2`, rad (`momac_types::geometry::arm`'s
    /// convention: `θ1` from the forward axis, `θ2` relative to link 1).
    pub joint_rad: [f64; 2],
    /// Gripper `[pitch, roll, finger opening]`, rad, as the servos hold them: the pitch servo's
    /// own angle `θ3` relative to link 2, the roll about the gripper's axis, and the finger
    /// opening (0 with the fingers touching, positive open).
    pub gripper_rad: [f64; 3],
}

impl RobotTruth {
    /// Whether every number is finite.
    pub fn is_finite(&self) -> bool {
        [self.pose.x_mm, self.pose.y_mm, self.pose.theta_rad]
            .iter()
            .chain(&self.joint_rad)
            .chain(&self.gripper_rad)
            .all(|v| v.is_finite())
    }

    /// The gripper's absolute pitch in the arm plane, `θ1 + θ2 + θ3`, rad (eq 3.43–3.45 as
    /// SPEC §6 states them: 0 parallel to the floor, −π/2 pointing down).
    pub fn absolute_pitch_rad(&self) -> f64 {
        self.joint_rad[0] + self.joint_rad[1] + self.gripper_rad[0]
    }
}

/// What a [`World::step`] changed about the grasp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GraspEvent {
    /// The fingers closed on the target: it now moves with the gripper.
    Grasped {
        /// Target centre to gripping point when they closed, mm.
        distance_mm: f64,
    },
    /// The fingers closed but did not catch the target.
    Missed {
        /// Target centre to gripping point when they closed, mm.
        distance_mm: f64,
        /// `|θ1 + θ2 + θ3 − required pitch|` when they closed, rad.
        pitch_error_rad: f64,
    },
    /// The fingers opened and let go of the target.
    Released,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Hold {
    /// Nobody has touched it: it follows its motion.
    Scripted,
    /// In the fingers: fixed in the gripper frame.
    Held {
        centre_in_gripper: Point3<f64>,
        axis_in_gripper: Vector3<f64>,
    },
    /// Let go: it stays where it was released.
    Released,
}

/// The target, the distractors and the grasp, stepped along with the robot's body.
///
/// The grasp rule, evaluated on every [`World::step`]:
///
/// - **Closing** — on the step where the finger opening goes from above
///   [`GraspSpec::closed_below_rad`] to at or below it, the target is caught if its centre
///   is within [`GraspSpec::tolerance_mm`] of the gripping point and the gripper's absolute
///   pitch `θ1 + θ2 + θ3` is within [`GraspSpec::pitch_tolerance_rad`] of
///   [`GraspSpec::pitch_rad`]. Only the transition counts: fingers that are already shut do
///   not pick up a target that drifts into them, and the first step (no earlier opening to
///   compare with) is never a closing.
/// - **Held** — the target keeps the position and axis it had in the gripper frame when it was
///   caught, and so moves with the platform, the links, pitch and roll.
/// - **Opening** — on the step the opening rises above the threshold again, the target is let
///   go and *stays where it was released* (no gravity: as if set down on whatever is there).
///   It no longer follows its scripted motion (it was taken off its stand), and a later
///   closing can catch it again.
///
/// The gripping point is the wrist, the end of link 2 (forward kinematics in the arm plane
/// `z = d2`): the point the controller's inverse kinematics puts on the target (eq 7.37–7.39),
/// and the pitch axis the gripper turns about.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    arm: ArmGeometry,
    mount: ArmMount,
    trajectory: Trajectory,
    shape: TargetShape,
    distractors: Vec<Distractor>,
    grasp: GraspSpec,
    time_s: f64,
    target: Point3<f64>,
    /// Unit long axis in `F0` (for a sphere: +z, never reported).
    axis: Vector3<f64>,
    hold: Hold,
    /// Whether the fingers were closed at the last step (`None` before the first).
    fingers_closed: Option<bool>,
    /// The last finite robot state seen, to keep NaN out of [`World::truth`].
    last_robot: RobotTruth,
}

impl World {
    /// The world of `scenario` at t = 0, for the robot of `robot`.
    pub fn new(scenario: &Scenario, robot: &RobotConfig) -> Self {
        let axis = scenario.target.shape.axis().unwrap_or([0.0, 0.0, 1.0]);
        let trajectory = Trajectory::new(scenario.target.start_mm, &scenario.motion);
        Self {
            arm: robot.arm(),
            mount: robot.mount(),
            target: trajectory.position_at(0.0),
            trajectory,
            shape: scenario.target.shape,
            distractors: scenario.distractors.clone(),
            grasp: scenario.grasp,
            time_s: 0.0,
            axis: Vector3::from(axis),
            hold: Hold::Scripted,
            fingers_closed: None,
            last_robot: RobotTruth {
                pose: scenario.robot_start,
                joint_rad: scenario.arm_start_rad,
                gripper_rad: [0.0; 3],
            },
        }
    }

    /// Advances to absolute sim time `t_s` with the robot as it now is: moves the target
    /// (scripted motion, or with the gripper if held) and applies the grasp rule (see
    /// [`World`]). A non-finite time keeps the previous one; a robot state with a non-finite
    /// number moves nothing it carries and triggers no grasp event.
    pub fn step(&mut self, t_s: f64, robot: &RobotTruth) -> Option<GraspEvent> {
        if t_s.is_finite() {
            self.time_s = t_s;
        }
        let robot_ok = robot.is_finite();
        if robot_ok {
            self.last_robot = *robot;
        }
        match self.hold {
            Hold::Scripted => self.target = self.trajectory.position_at(self.time_s),
            Hold::Held {
                centre_in_gripper,
                axis_in_gripper,
            } if robot_ok => {
                let g = self.gripper_pose(robot);
                self.target = g * centre_in_gripper;
                self.axis = g.rotation * axis_in_gripper;
            }
            Hold::Held { .. } | Hold::Released => {}
        }
        if !robot_ok {
            return None;
        }
        let closed = robot.gripper_rad[2] <= self.grasp.closed_below_rad;
        let was_closed = self.fingers_closed.replace(closed);
        match (was_closed, closed, self.hold) {
            (Some(false), true, Hold::Scripted | Hold::Released) => Some(self.try_grasp(robot)),
            (Some(true), false, Hold::Held { .. }) => {
                self.hold = Hold::Released;
                Some(GraspEvent::Released)
            }
            _ => None,
        }
    }

    fn try_grasp(&mut self, robot: &RobotTruth) -> GraspEvent {
        let g = self.gripper_pose(robot);
        let distance_mm = (self.target - Point3::from(g.translation.vector)).norm();
        let pitch_error_rad = wrap_pi(robot.absolute_pitch_rad() - self.grasp.pitch_rad).abs();
        if distance_mm <= self.grasp.tolerance_mm
            && pitch_error_rad <= self.grasp.pitch_tolerance_rad
        {
            self.hold = Hold::Held {
                centre_in_gripper: g.inverse_transform_point(&self.target),
                axis_in_gripper: g.inverse_transform_vector(&self.axis),
            };
            GraspEvent::Grasped { distance_mm }
        } else {
            GraspEvent::Missed {
                distance_mm,
                pitch_error_rad,
            }
        }
    }

    /// The gripper frame in `F0`: origin at the gripping point (the wrist), x along the
    /// gripper (the arm's forward axis turned by the absolute pitch `θ1 + θ2 + θ3` about the
    /// arm plane's normal `z` of `Fm`, then rolled about itself), through the frame chain
    /// `F0 ← Fv ← Fm` of SPEC §2.
    pub fn gripper_pose(&self, robot: &RobotTruth) -> Isometry3<f64> {
        let (x, y) = self.arm.forward(JointAngles {
            theta1_rad: robot.joint_rad[0],
            theta2_rad: robot.joint_rad[1],
        });
        let orientation =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), robot.absolute_pitch_rad())
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), robot.gripper_rad[1]);
        let in_arm = Isometry3::from_parts(
            Translation3::new(x, y, self.mount.plane_offset_mm),
            orientation,
        );
        world_from_vehicle(robot.pose) * self.mount.vehicle_from_arm() * in_arm
    }

    /// The gripping point (the wrist) in `F0`, mm.
    pub fn gripper_world_mm(&self, robot: &RobotTruth) -> [f64; 3] {
        self.gripper_pose(robot).translation.vector.into()
    }

    /// The target centre in `F0` at the last step, mm.
    pub fn target_world_mm(&self) -> [f64; 3] {
        self.target.into()
    }

    /// The unit long axis of an elongated target in `F0` at the last step; `None` for a sphere.
    pub fn target_axis(&self) -> Option<[f64; 3]> {
        match self.shape {
            TargetShape::Sphere { .. } => None,
            TargetShape::Elongated { .. } => Some(self.axis.into()),
        }
    }

    /// The target's shape (its axis at t = 0; [`World::target_axis`] has the current one).
    pub fn target_shape(&self) -> &TargetShape {
        &self.shape
    }

    /// The distractors (static bright spots).
    pub fn distractors(&self) -> &[Distractor] {
        &self.distractors
    }

    /// Whether the fingers hold the target.
    pub fn is_grasped(&self) -> bool {
        matches!(self.hold, Hold::Held { .. })
    }

    /// The sim time of the last step, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Target centre to gripping point, mm.
    pub fn target_distance_mm(&self, robot: &RobotTruth) -> f64 {
        (self.target - Point3::from(self.gripper_world_mm(robot))).norm()
    }

    /// The world truth message for the robot as it is at `sim_time_ns` (monotonic `stamp_ns`),
    /// with the wheels turning at `wheel_rad_s` (left, right). Every field is filled and
    /// finite: a non-finite robot number is replaced by the last finite one [`World::step`]
    /// saw (the scenario's start before any), a non-finite wheel speed by 0. The trace is
    /// empty: world truth is the cause of frames, not derived from one.
    pub fn truth(
        &self,
        robot: &RobotTruth,
        sim_time_ns: u64,
        stamp_ns: u64,
        wheel_rad_s: [f64; 2],
    ) -> WorldTruth {
        let r = finite_or(robot, &self.last_robot);
        WorldTruth {
            trace: Trace::default(),
            sim_time_ns,
            stamp_ns,
            robot_pose: [r.pose.x_mm, r.pose.y_mm, r.pose.theta_rad],
            wheel_rad_s: wheel_rad_s.map(|w| if w.is_finite() { w } else { 0.0 }),
            joint_rad: r.joint_rad,
            gripper_rad: r.gripper_rad,
            gripper_world_mm: self.gripper_world_mm(&r),
            target_world_mm: self.target_world_mm(),
            target_axis: self.target_axis().unwrap_or([0.0; 3]),
            target_radius_mm: self.shape.radius_mm(),
            target_length_mm: match self.shape {
                TargetShape::Sphere { .. } => 0.0,
                TargetShape::Elongated { length_mm, .. } => length_mm,
            },
            distractors_mm: std::array::from_fn(|i| {
                self.distractors.get(i).map_or([0.0; 4], |d| {
                    let [x, y, z] = d.position_mm;
                    [x, y, z, d.radius_mm]
                })
            }),
            grasped: u8::from(self.is_grasped()),
            distractor_count: self.distractors.len().min(MAX_DISTRACTORS) as u8,
            reserved: [0; 6],
        }
    }
}

/// `robot` with each non-finite number replaced by `fallback`'s.
fn finite_or(robot: &RobotTruth, fallback: &RobotTruth) -> RobotTruth {
    let pick = |v: f64, f: f64| if v.is_finite() { v } else { f };
    RobotTruth {
        pose: Pose2 {
            x_mm: pick(robot.pose.x_mm, fallback.pose.x_mm),
            y_mm: pick(robot.pose.y_mm, fallback.pose.y_mm),
            theta_rad: pick(robot.pose.theta_rad, fallback.pose.theta_rad),
        },
        joint_rad: [0, 1].map(|i| pick(robot.joint_rad[i], fallback.joint_rad[i])),
        gripper_rad: [0, 1, 2].map(|i| pick(robot.gripper_rad[i], fallback.gripper_rad[i])),
    }
}
