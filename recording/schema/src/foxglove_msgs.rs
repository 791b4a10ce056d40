//! Foxglove's well-known messages for a momac recording: the camera images as
//! `foxglove.RawImage`, the frame tree as `foxglove.FrameTransforms` and the scene as
//! `foxglove.SceneUpdate`, so Foxglove's Image and 3D panels show a run without a momac plugin.
//!
//! Foxglove works in metres and quaternions; momac in millimetres and radians. Every length is
//! converted here, once, by [`MM_PER_M`], and every rotation goes through `nalgebra`'s unit
//! quaternions built from the same `momac_types::geometry` isometries the simulator and
//! triangulation use, so the 3D panel shows the frames the pipeline computes with.
//!
//! # The frame tree (SPEC §2)
//!
//! ```text
//! world ─┬─ robot ── arm_base ─┬─ link1 ── link2 ── gripper
//!        │   (Fv)     (Fm)     ├─ camera_left   (FL, eq 7.22)
//!        │                     ├─ camera_right  (FR, Table 7.1 extrinsics)
//!        │                     └─ target_estimate
//!        └─ target_truth
//! ```
//!
//! - `world` is `F0` (floor, z up); `robot` is `Fv` (origin mid-axle, x forward, y left, z up)
//!   at the world truth's `robot_pose`. Without a world truth (a real robot) there is no
//!   `world` frame and `robot` is the root.
//! - `arm_base` is `Fm` (first joint axis, x forward, y up, z right), from the robot file's
//!   arm mount ([`ArmMount::vehicle_from_arm`]).
//! - `link1` sits on the first joint axis in the arm plane `z = d2`, turned by `θ1` about `z`
//!   of `Fm`, its x along link 1; `link2` sits at the elbow (`l1` along `link1`'s x), turned by
//!   `θ2`; `gripper` at the wrist (`l2` along `link2`'s x), pitched by `θ3` about `z` and
//!   rolled about its own x — the same chain the simulator's gripper pose uses, so composing
//!   `world → … → gripper` lands on `WorldTruth::gripper_world_mm`.
//! - `camera_left` / `camera_right` are `FL` / `FR` (x right, y down, z along the optical axis),
//!   which is also the image frame convention of `foxglove.RawImage`, so the images' `frame_id`
//!   names them directly.
//! - `target_estimate` is the triangulated `point_arm_mm` (axes of `Fm`), present only while
//!   the estimate is valid; `target_truth` is the simulator's target centre, its z along an
//!   elongated target's long axis.

use std::collections::HashMap;

use foxglove::messages::{
    Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, LinePrimitive,
    Point3 as FgPoint3, Pose, Quaternion, RawImage, SceneEntity, SceneEntityDeletion, SceneUpdate,
    SpherePrimitive, Timestamp, Vector3 as FgVector3, line_primitive, scene_entity_deletion,
};
use momac_types::config::{Config, ServoRange};
use momac_types::geometry::{ArmGeometry, ArmMount, Camera, DriveGeometry, PotCalibration};
use momac_types::msg::{
    ActuatorCommand, RobotTelemetry, StereoFrameHeader, TargetEstimate, WorldTruth, telemetry::node,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::flatten::{self, Flatten};

/// Millimetres per metre: momac lengths are mm, Foxglove's are m.
pub const MM_PER_M: f64 = 1000.0;

/// The frame ids of the tree (see the module documentation).
pub mod frame {
    /// `F0`, the floor; only with a world truth.
    pub const WORLD: &str = "world";
    /// `Fv`, the vehicle: mid-axle, x forward, y left, z up.
    pub const ROBOT: &str = "robot";
    /// `Fm`, the manipulator base: x forward, y up, z right.
    pub const ARM_BASE: &str = "arm_base";
    /// Link 1, on the first joint axis, x along the link.
    pub const LINK1: &str = "link1";
    /// Link 2, on the elbow axis, x along the link.
    pub const LINK2: &str = "link2";
    /// The gripper, at the wrist (the gripping point), x along the gripper.
    pub const GRIPPER: &str = "gripper";
    /// `FL`, the left camera (x right, y down, z optical axis).
    pub const CAMERA_LEFT: &str = "camera_left";
    /// `FR`, the right camera.
    pub const CAMERA_RIGHT: &str = "camera_right";
    /// The triangulated target (axes of `Fm`).
    pub const TARGET_ESTIMATE: &str = "target_estimate";
    /// The simulator's target (z along an elongated target's axis).
    pub const TARGET_TRUTH: &str = "target_truth";
}

/// Which camera of the stereo pair an image comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The left camera, `FL`: the reference frame of triangulation.
    Left,
    /// The right camera, `FR`.
    Right,
}

impl Side {
    /// The camera's frame id in the tree (and its images' `frame_id`).
    pub const fn frame_id(self) -> &'static str {
        match self {
            Side::Left => frame::CAMERA_LEFT,
            Side::Right => frame::CAMERA_RIGHT,
        }
    }
}

/// A Foxglove timestamp for `epoch_ns` (ns since the Unix epoch). Instants past 2106, which a
/// `u32` second count cannot hold, saturate at Foxglove's maximum rather than wrap.
pub fn timestamp(epoch_ns: u64) -> Timestamp {
    let Ok(sec) = u32::try_from(epoch_ns / 1_000_000_000) else {
        return Timestamp::MAX;
    };
    let nsec = (epoch_ns % 1_000_000_000) as u32;
    Timestamp::new_checked(sec, nsec).unwrap_or(Timestamp::MAX)
}

/// One camera image of a stereo frame as `foxglove.RawImage`.
///
/// `frame_id` is the camera's frame (`camera_left` / `camera_right`), `encoding` is `mono8`
/// (the only pixel encoding the pipeline has), `step` is the frame's stride, and `data` is
/// exactly `pixels`, byte for byte: replay feeds these bytes back into the pipeline, so they
/// are neither repacked nor trimmed (`pixels` is normally `stride × height` bytes, one half of
/// [`StereoFrameHeader::split`]).
pub fn raw_image(
    header: &StereoFrameHeader,
    side: Side,
    pixels: &[u8],
    stamp_epoch_ns: u64,
) -> RawImage {
    mono8_image(
        side,
        header.width_px,
        header.height_px,
        header.stride_bytes,
        pixels,
        stamp_epoch_ns,
    )
}

/// A mono8 image of camera `side` as `foxglove.RawImage` (rows `stride_bytes` apart): a
/// frame's image as captured ([`raw_image`]) or made smaller for a viewer.
pub fn mono8_image(
    side: Side,
    width_px: u32,
    height_px: u32,
    stride_bytes: u32,
    pixels: &[u8],
    stamp_epoch_ns: u64,
) -> RawImage {
    RawImage {
        timestamp: Some(timestamp(stamp_epoch_ns)),
        frame_id: side.frame_id().to_owned(),
        width: width_px,
        height: height_px,
        encoding: "mono8".to_owned(),
        step: stride_bytes,
        data: prost::bytes::Bytes::copy_from_slice(pixels),
    }
}

/// [`raw_image`]'s protobuf bytes written into `out` (cleared first; its capacity is reused),
/// its pixels filtered by `flatten` on the way: with [`Flatten::EXACT`], byte for byte what
/// [`encode`] makes of it, without first copying the pixels into the message. prost writes
/// fields in tag order and omits empty ones, and the pixels (`data`, tag 6) come just before
/// the last field (`frame_id`, tag 7): the fields up to tag 5 are encoded alone, then the two
/// are appended. The number of blocks flattened.
pub fn encode_raw_image_into(
    header: &StereoFrameHeader,
    side: Side,
    pixels: &[u8],
    stamp_epoch_ns: u64,
    flatten: Flatten,
    out: &mut Vec<u8>,
) -> usize {
    /// `RawImage.data`'s and `RawImage.frame_id`'s keys: wire type 2 (length-delimited).
    const DATA_KEY: u8 = (6 << 3) | 2;
    const FRAME_ID_KEY: u8 = (7 << 3) | 2;
    fn field(out: &mut Vec<u8>, key: u8, bytes: &[u8], append: impl FnOnce(&mut Vec<u8>, &[u8])) {
        if bytes.is_empty() {
            return;
        }
        out.push(key);
        let mut len = bytes.len() as u64;
        while len >= 0x80 {
            out.push((len as u8 & 0x7F) | 0x80);
            len >>= 7;
        }
        out.push(len as u8);
        append(out, bytes);
    }
    out.clear();
    let mut head = raw_image(header, side, &[], stamp_epoch_ns);
    let frame_id = std::mem::take(&mut head.frame_id);
    out.reserve(
        foxglove::Encode::encoded_len(&head).unwrap_or(0) + 2 * 11 + pixels.len() + frame_id.len(),
    );
    if let Err(e) = foxglove::Encode::encode(&head, out) {
        panic!("encoding into a growable buffer failed: {e}");
    }
    let mut flattened = 0;
    field(out, DATA_KEY, pixels, |out, px| {
        flattened = flatten::flatten_into(
            px,
            header.width_px as usize,
            header.height_px as usize,
            header.stride_bytes as usize,
            flatten,
            out,
        );
    });
    field(out, FRAME_ID_KEY, frame_id.as_bytes(), |out, b| {
        out.extend_from_slice(b)
    });
    flattened
}

/// A JPEG of camera `side` as `foxglove.CompressedImage`.
pub fn jpeg_image(
    side: Side,
    jpeg: &[u8],
    stamp_epoch_ns: u64,
) -> foxglove::messages::CompressedImage {
    foxglove::messages::CompressedImage {
        timestamp: Some(timestamp(stamp_epoch_ns)),
        frame_id: side.frame_id().to_owned(),
        data: prost::bytes::Bytes::copy_from_slice(jpeg),
        format: "jpeg".to_owned(),
    }
}

/// Decodes a `foxglove.RawImage` from its protobuf bytes (replay reads the images back with it).
pub fn decode_raw_image(bytes: &[u8]) -> Result<RawImage, prost::DecodeError> {
    <RawImage as prost::Message>::decode(bytes)
}

/// The message's protobuf bytes, as an MCAP message record holds them.
///
/// # Panics
///
/// Only if `M`'s encoder fails on a growable buffer, which the `foxglove::messages` types
/// (prost) never do: prost fails only when the buffer has too little room, and a `Vec` grows.
pub fn encode<M: foxglove::Encode>(m: &M) -> Vec<u8> {
    let mut buf = Vec::with_capacity(m.encoded_len().unwrap_or(0));
    if let Err(e) = m.encode(&mut buf) {
        panic!("encoding into a growable buffer failed: {e}");
    }
    buf
}

/// An MCAP schema record's content.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    /// The schema's name, e.g. `foxglove.RawImage` (matches `topics::Topic::schema_name`).
    pub name: String,
    /// The schema encoding, `protobuf` for the Foxglove messages.
    pub encoding: String,
    /// The schema itself: a serialised protobuf `FileDescriptorSet`.
    pub data: Vec<u8>,
}

/// The schema of a Foxglove message type, from its `get_schema()`.
///
/// A type without a schema gets its Rust type name and an empty encoding and data, which MCAP
/// reads as "no schema" (no `foxglove::messages` type is like that).
pub fn schema_of<M: foxglove::Encode>() -> Schema {
    match M::get_schema() {
        Some(s) => Schema {
            name: s.name,
            encoding: s.encoding,
            data: s.data.into_owned(),
        },
        None => Schema {
            name: std::any::type_name::<M>().to_owned(),
            encoding: String::new(),
            data: Vec::new(),
        },
    }
}

/// The channel's `message_encoding` for a Foxglove message type (`protobuf`).
pub fn message_encoding_of<M: foxglove::Encode>() -> String {
    M::get_message_encoding()
}

/// The arm's joint and wrist angles that place the link and gripper frames.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArmPose {
    /// Link 1 from the forward axis and link 2 relative to link 1, rad (SPEC §6 convention).
    pub joint_rad: [f64; 2],
    /// Gripper pitch relative to link 2 (`θ3`), rad.
    pub pitch_rad: f64,
    /// Gripper roll about its own axis, rad.
    pub roll_rad: f64,
}

impl ArmPose {
    /// The arm straight ahead, level: what the tree shows when nothing says otherwise.
    pub const STRAIGHT: Self = Self {
        joint_rad: [0.0, 0.0],
        pitch_rad: 0.0,
        roll_rad: 0.0,
    };

    /// The simulator's true arm angles.
    pub fn from_world(world: &WorldTruth) -> Self {
        Self {
            joint_rad: world.joint_rad.map(finite),
            pitch_rad: finite(world.gripper_rad[0]),
            roll_rad: finite(world.gripper_rad[1]),
        }
    }
}

/// What the 3D panel needs of the robot, taken once from the configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneModel {
    arm: ArmGeometry,
    mount: ArmMount,
    drive: DriveGeometry,
    pots: [PotCalibration; 2],
    pitch_servo: ServoRange,
    roll_servo: ServoRange,
    arm_from_left: Isometry3<f64>,
    arm_from_right: Isometry3<f64>,
    left: Camera,
    right: Camera,
}

/// How far the camera frustums reach in the scene, mm (a marker, not the field of view's end).
const FRUSTUM_DEPTH_MM: f64 = 120.0;
/// Cross-section of the drawn arm links, mm.
const LINK_WIDTH_MM: f64 = 30.0;
/// Diameter of the drawn estimated target, mm.
const ESTIMATE_DIAMETER_MM: f64 = 20.0;
/// Width of the drawn wheels, mm.
const WHEEL_WIDTH_MM: f64 = 30.0;

/// Scene entity ids (one entity per frame it is drawn on).
mod entity {
    pub const ROBOT: &str = "robot";
    pub const LINK1: &str = "link1";
    pub const LINK2: &str = "link2";
    pub const GRIPPER: &str = "gripper";
    pub const CAMERA_LEFT: &str = "camera_left";
    pub const CAMERA_RIGHT: &str = "camera_right";
    pub const TARGET: &str = "target";
    pub const DISTRACTORS: &str = "distractors";
    pub const TARGET_ESTIMATE: &str = "target_estimate";
}

const BODY_COLOR: Color = rgba(0.55, 0.57, 0.62, 1.0);
const WHEEL_COLOR: Color = rgba(0.15, 0.15, 0.15, 1.0);
const LINK_COLOR: Color = rgba(0.95, 0.65, 0.1, 1.0);
const JOINT_COLOR: Color = rgba(0.3, 0.3, 0.35, 1.0);
const GRIPPER_COLOR: Color = rgba(0.2, 0.45, 0.9, 1.0);
const CAMERA_COLOR: Color = rgba(0.1, 0.8, 0.9, 1.0);
const TARGET_COLOR: Color = rgba(1.0, 0.15, 0.1, 1.0);
const GRASPED_TARGET_COLOR: Color = rgba(1.0, 0.55, 0.5, 1.0);
const DISTRACTOR_COLOR: Color = rgba(1.0, 1.0, 0.6, 0.9);
const ESTIMATE_COLOR: Color = rgba(0.1, 0.9, 0.2, 0.8);

impl SceneModel {
    /// The robot's geometry (link lengths, arm mount, wheels, pot and servo calibration) and the
    /// rig's camera poses in the arm frame (eq 7.22 for the left camera, the stereo extrinsics
    /// for the right).
    pub fn new(config: &Config) -> Self {
        let robot = &config.robot;
        let rig = &config.rig;
        Self {
            arm: robot.arm(),
            mount: robot.mount(),
            drive: robot.drive(),
            pots: robot.pots(),
            pitch_servo: robot.pitch_servo(),
            roll_servo: robot.roll_servo(),
            arm_from_left: rig.arm_from_left,
            arm_from_right: rig.arm_from_left * rig.left_from_right(),
            left: rig.left,
            right: rig.right,
        }
    }

    /// The arm as the nodes measure it: potentiometer counts through eq 6.10–6.11, the wrist
    /// servos' output pulses through their ranges (a real robot has no world truth).
    pub fn arm_pose_from_telemetry(&self, telemetry: &RobotTelemetry) -> ArmPose {
        let counts = |n: usize| f64::from(telemetry.nodes[n].measured_counts);
        ArmPose {
            joint_rad: [
                finite(self.pots[0].angle_rad(counts(node::LINK1))),
                finite(self.pots[1].angle_rad(counts(node::LINK2))),
            ],
            pitch_rad: finite(self.pitch_servo.angle_rad(telemetry.servo_pulse_us[0])),
            roll_rad: finite(self.roll_servo.angle_rad(telemetry.servo_pulse_us[1])),
        }
    }

    /// The arm as `control` asks for it: the joint references (counts) through eq 6.10–6.11
    /// and the servo pulses through their ranges.
    pub fn arm_pose_from_command(&self, command: &ActuatorCommand) -> ArmPose {
        let counts = |i: usize| f64::from(command.joint_ref_counts[i]);
        ArmPose {
            joint_rad: [
                finite(self.pots[0].angle_rad(counts(0))),
                finite(self.pots[1].angle_rad(counts(1))),
            ],
            pitch_rad: finite(self.pitch_servo.angle_rad(command.servo_pulse_us[0])),
            roll_rad: finite(self.roll_servo.angle_rad(command.servo_pulse_us[1])),
        }
    }

    /// The frame tree at one instant (see the module documentation), the arm placed by the
    /// world truth's joint angles, or straight ahead without a world truth.
    pub fn transforms(
        &self,
        world: Option<&WorldTruth>,
        estimate: Option<&TargetEstimate>,
        stamp_epoch_ns: u64,
    ) -> FrameTransforms {
        self.transforms_with_arm(world, None, estimate, stamp_epoch_ns)
    }

    /// [`SceneModel::transforms`] with the arm placed by `arm` when given (e.g. from
    /// [`SceneModel::arm_pose_from_telemetry`] on a real robot), else by the world truth, else
    /// straight ahead ([`ArmPose::STRAIGHT`]).
    pub fn transforms_with_arm(
        &self,
        world: Option<&WorldTruth>,
        arm: Option<&ArmPose>,
        estimate: Option<&TargetEstimate>,
        stamp_epoch_ns: u64,
    ) -> FrameTransforms {
        let ts = timestamp(stamp_epoch_ns);
        let arm = arm
            .copied()
            .or_else(|| world.map(ArmPose::from_world))
            .unwrap_or(ArmPose::STRAIGHT);
        let mut out = Vec::with_capacity(10);
        let mut push = |parent: &str, child: &str, iso: Isometry3<f64>| {
            out.push(frame_transform(parent, child, &iso, ts));
        };

        if let Some(w) = world {
            push(frame::WORLD, frame::ROBOT, world_from_robot(w));
        }
        push(frame::ROBOT, frame::ARM_BASE, self.mount.vehicle_from_arm());
        for (parent, child, iso) in self.arm_chain(&arm) {
            push(parent, child, iso);
        }
        push(frame::ARM_BASE, frame::CAMERA_LEFT, self.arm_from_left);
        push(frame::ARM_BASE, frame::CAMERA_RIGHT, self.arm_from_right);
        if let Some(p) = estimate.and_then(estimate_point_mm) {
            push(
                frame::ARM_BASE,
                frame::TARGET_ESTIMATE,
                Isometry3::from_parts(Translation3::from(p), UnitQuaternion::identity()),
            );
        }
        if let Some(w) = world {
            push(frame::WORLD, frame::TARGET_TRUTH, world_from_target(w));
        }
        FrameTransforms { transforms: out }
    }

    /// `arm_base → link1 → link2 → gripper` for an arm pose: each joint turns about `z` of
    /// `Fm` (the arm plane's normal), as [`ArmGeometry::forward`] and the simulator's gripper
    /// pose have it.
    fn arm_chain(&self, arm: &ArmPose) -> [(&'static str, &'static str, Isometry3<f64>); 3] {
        let about_z = |a: f64| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a);
        let shoulder = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, finite(self.mount.plane_offset_mm)),
            about_z(arm.joint_rad[0]),
        );
        let elbow = Isometry3::from_parts(
            Translation3::new(finite(self.arm.l1_mm), 0.0, 0.0),
            about_z(arm.joint_rad[1]),
        );
        let wrist = Isometry3::from_parts(
            Translation3::new(finite(self.arm.l2_mm), 0.0, 0.0),
            about_z(arm.pitch_rad)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), arm.roll_rad),
        );
        [
            (frame::ARM_BASE, frame::LINK1, shoulder),
            (frame::LINK1, frame::LINK2, elbow),
            (frame::LINK2, frame::GRIPPER, wrist),
        ]
    }

    /// The scene: the robot body and wheels (on `robot`), the links and joints (on `link1`,
    /// `link2`), the gripper, the camera frustums, and — with a world truth — the target (a
    /// sphere, or a capsule for an elongated target, on `target_truth`) and the distractors
    /// (spheres on `world`), and the estimated target (a small green sphere on
    /// `target_estimate`) while the estimate is valid.
    ///
    /// Every entity is frame-locked, so it follows [`SceneModel::transforms`]; an entity this
    /// instant has none of (no world truth, an invalid estimate) is deleted, so a stale target
    /// does not linger in the panel.
    pub fn scene(
        &self,
        world: Option<&WorldTruth>,
        estimate: Option<&TargetEstimate>,
        stamp_epoch_ns: u64,
    ) -> SceneUpdate {
        let ts = timestamp(stamp_epoch_ns);
        let mut entities = vec![
            self.robot_entity(ts),
            self.link_entity(entity::LINK1, frame::LINK1, self.arm.l1_mm, ts),
            self.link_entity(entity::LINK2, frame::LINK2, self.arm.l2_mm, ts),
            gripper_entity(ts),
            camera_entity(entity::CAMERA_LEFT, frame::CAMERA_LEFT, &self.left, ts),
            camera_entity(entity::CAMERA_RIGHT, frame::CAMERA_RIGHT, &self.right, ts),
        ];
        let mut deletions = Vec::new();
        let mut delete = |id: &str| {
            deletions.push(SceneEntityDeletion {
                timestamp: Some(ts),
                r#type: scene_entity_deletion::Type::MatchingId as i32,
                id: id.to_owned(),
            });
        };
        match world {
            Some(w) => {
                entities.push(target_entity(w, ts));
                entities.push(distractors_entity(w, ts));
            }
            None => {
                delete(entity::TARGET);
                delete(entity::DISTRACTORS);
            }
        }
        if estimate.and_then(estimate_point_mm).is_some() {
            let mut e = new_entity(entity::TARGET_ESTIMATE, frame::TARGET_ESTIMATE, ts);
            e.spheres.push(sphere(
                Vector3::zeros(),
                ESTIMATE_DIAMETER_MM,
                ESTIMATE_COLOR,
            ));
            entities.push(e);
        } else {
            delete(entity::TARGET_ESTIMATE);
        }
        SceneUpdate {
            deletions,
            entities,
        }
    }

    /// The platform: a box from the axle height to just under the arm base, as long ahead of
    /// the axle as the arm base sits and as far behind, between the wheels; and the two wheels.
    fn robot_entity(&self, ts: Timestamp) -> SceneEntity {
        let r_w = positive_or(self.drive.wheel_radius_mm, 50.0);
        let track = positive_or(self.drive.track_width_mm, 320.0);
        let half_len = positive_or(self.mount.forward_mm.abs(), 150.0);
        let bottom = r_w * 0.5;
        let top = (self.mount.height_mm - 40.0).max(bottom + 20.0);
        let width = (track - 2.0 * WHEEL_WIDTH_MM).max(50.0);
        let mut e = new_entity(entity::ROBOT, frame::ROBOT, ts);
        e.cubes.push(CubePrimitive {
            pose: Some(pose_mm(
                Vector3::new(0.0, 0.0, 0.5 * (bottom + top)),
                UnitQuaternion::identity(),
            )),
            size: Some(vector_mm(Vector3::new(2.0 * half_len, width, top - bottom))),
            color: Some(BODY_COLOR),
        });
        // A cylinder's axis is its z; the wheels turn about the robot's y.
        let axle = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
        for side in [0.5, -0.5] {
            e.cylinders.push(cylinder(
                Vector3::new(0.0, side * track, r_w),
                axle,
                2.0 * r_w,
                WHEEL_WIDTH_MM,
                WHEEL_COLOR,
            ));
        }
        e
    }

    /// A link: a bar from its joint to the next along its frame's x, and its joint as a
    /// cylinder about the joint axis (the frame's z).
    fn link_entity(&self, id: &str, frame_id: &str, length_mm: f64, ts: Timestamp) -> SceneEntity {
        let length_mm = finite(length_mm).abs();
        let mut e = new_entity(id, frame_id, ts);
        e.cubes.push(CubePrimitive {
            pose: Some(pose_mm(
                Vector3::new(0.5 * length_mm, 0.0, 0.0),
                UnitQuaternion::identity(),
            )),
            size: Some(vector_mm(Vector3::new(
                length_mm,
                LINK_WIDTH_MM,
                LINK_WIDTH_MM,
            ))),
            color: Some(LINK_COLOR),
        });
        e.cylinders.push(cylinder(
            Vector3::zeros(),
            UnitQuaternion::identity(),
            1.6 * LINK_WIDTH_MM,
            1.4 * LINK_WIDTH_MM,
            JOINT_COLOR,
        ));
        e
    }
}

/// The gripper: a block centred on the gripping point, longest along the gripper's x.
fn gripper_entity(ts: Timestamp) -> SceneEntity {
    let mut e = new_entity(entity::GRIPPER, frame::GRIPPER, ts);
    e.cubes.push(CubePrimitive {
        pose: Some(pose_mm(Vector3::zeros(), UnitQuaternion::identity())),
        size: Some(vector_mm(Vector3::new(50.0, 20.0, 40.0))),
        color: Some(GRIPPER_COLOR),
    });
    e
}

/// A camera's frustum: lines from the optical centre through the image corners (pinhole, no
/// distortion) to [`FRUSTUM_DEPTH_MM`], and the far rectangle.
fn camera_entity(id: &str, frame_id: &str, camera: &Camera, ts: Timestamp) -> SceneEntity {
    let d = FRUSTUM_DEPTH_MM;
    let (w, h) = (f64::from(camera.width_px), f64::from(camera.height_px));
    // The image's outer edges: pixel centres are integers, so the edges are half a pixel out.
    let corner = |u: f64, v: f64| {
        let x = (u - camera.cx_px) / camera.fx_px * d;
        let y = (v - camera.cy_px) / camera.fy_px * d;
        point_mm(Vector3::new(finite(x), finite(y), d))
    };
    let points = vec![
        point_mm(Vector3::zeros()),
        corner(-0.5, -0.5),
        corner(w - 0.5, -0.5),
        corner(w - 0.5, h - 0.5),
        corner(-0.5, h - 0.5),
    ];
    let mut e = new_entity(id, frame_id, ts);
    e.lines.push(LinePrimitive {
        r#type: line_primitive::Type::LineList as i32,
        pose: Some(pose_mm(Vector3::zeros(), UnitQuaternion::identity())),
        thickness: 2.0,
        scale_invariant: true,
        points,
        color: Some(CAMERA_COLOR),
        colors: Vec::new(),
        indices: vec![0, 1, 0, 2, 0, 3, 0, 4, 1, 2, 2, 3, 3, 4, 4, 1],
    });
    e
}

/// The target on `target_truth`: a sphere, or for an elongated target a capsule (a cylinder
/// and two end spheres) along the frame's z, which [`world_from_target`] turns onto its axis.
fn target_entity(w: &WorldTruth, ts: Timestamp) -> SceneEntity {
    let radius = finite(w.target_radius_mm).abs();
    let color = if w.is_grasped() {
        GRASPED_TARGET_COLOR
    } else {
        TARGET_COLOR
    };
    let mut e = new_entity(entity::TARGET, frame::TARGET_TRUTH, ts);
    let body_mm = (finite(w.target_length_mm) - 2.0 * radius).max(0.0);
    if target_axis(w).is_some() && body_mm > 0.0 {
        e.cylinders.push(cylinder(
            Vector3::zeros(),
            UnitQuaternion::identity(),
            2.0 * radius,
            body_mm,
            color,
        ));
        for end in [0.5, -0.5] {
            e.spheres.push(sphere(
                Vector3::new(0.0, 0.0, end * body_mm),
                2.0 * radius,
                color,
            ));
        }
    } else {
        e.spheres
            .push(sphere(Vector3::zeros(), 2.0 * radius, color));
    }
    e
}

/// The distractors, spheres on `world`.
fn distractors_entity(w: &WorldTruth, ts: Timestamp) -> SceneEntity {
    let mut e = new_entity(entity::DISTRACTORS, frame::WORLD, ts);
    for (centre, radius) in w.distractors() {
        e.spheres.push(sphere(
            Vector3::from(centre.map(finite)),
            2.0 * finite(radius).abs(),
            DISTRACTOR_COLOR,
        ));
    }
    e
}

/// `Fv` in `F0` from the world truth's robot pose (SPEC §2: mid-axle on the floor).
fn world_from_robot(w: &WorldTruth) -> Isometry3<f64> {
    let [x, y, theta] = w.robot_pose.map(finite);
    Isometry3::from_parts(
        Translation3::new(x, y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
    )
}

/// The target centre in `F0`, its z along an elongated target's axis (identity for a sphere).
fn world_from_target(w: &WorldTruth) -> Isometry3<f64> {
    let rotation = target_axis(w).map_or_else(UnitQuaternion::identity, |axis| {
        UnitQuaternion::rotation_between(&Vector3::z(), &axis).unwrap_or_else(|| {
            // Antiparallel to z: any half turn about a horizontal axis.
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        })
    });
    Isometry3::from_parts(
        Translation3::from(Vector3::from(w.target_world_mm.map(finite))),
        rotation,
    )
}

/// An elongated target's unit axis, if it has one (finite, non-zero).
fn target_axis(w: &WorldTruth) -> Option<Vector3<f64>> {
    let axis = Vector3::from(w.target_axis);
    let norm = axis.norm();
    (norm.is_finite() && norm > 1e-9 && w.target_length_mm > 0.0).then(|| axis / norm)
}

/// The estimate's point in `Fm` (mm) if it is valid and finite.
fn estimate_point_mm(e: &TargetEstimate) -> Option<Vector3<f64>> {
    let p = Vector3::from(e.point_arm_mm);
    (e.is_valid() && p.iter().all(|v| v.is_finite())).then_some(p)
}

/// A transform from a momac isometry (mm), converted to metres.
fn frame_transform(
    parent: &str,
    child: &str,
    parent_from_child_mm: &Isometry3<f64>,
    ts: Timestamp,
) -> FrameTransform {
    FrameTransform {
        timestamp: Some(ts),
        parent_frame_id: parent.to_owned(),
        child_frame_id: child.to_owned(),
        translation: Some(vector_mm(parent_from_child_mm.translation.vector)),
        rotation: Some(quaternion(&parent_from_child_mm.rotation)),
    }
}

/// A frame-locked entity with no primitives yet.
fn new_entity(id: &str, frame_id: &str, ts: Timestamp) -> SceneEntity {
    SceneEntity {
        timestamp: Some(ts),
        frame_id: frame_id.to_owned(),
        id: id.to_owned(),
        frame_locked: true,
        ..SceneEntity::default()
    }
}

fn sphere(centre_mm: Vector3<f64>, diameter_mm: f64, color: Color) -> SpherePrimitive {
    SpherePrimitive {
        pose: Some(pose_mm(centre_mm, UnitQuaternion::identity())),
        size: Some(vector_mm(Vector3::repeat(diameter_mm))),
        color: Some(color),
    }
}

fn cylinder(
    centre_mm: Vector3<f64>,
    rotation: UnitQuaternion<f64>,
    diameter_mm: f64,
    length_mm: f64,
    color: Color,
) -> CylinderPrimitive {
    CylinderPrimitive {
        pose: Some(pose_mm(centre_mm, rotation)),
        size: Some(vector_mm(Vector3::new(diameter_mm, diameter_mm, length_mm))),
        bottom_scale: 1.0,
        top_scale: 1.0,
        color: Some(color),
    }
}

fn pose_mm(position_mm: Vector3<f64>, rotation: UnitQuaternion<f64>) -> Pose {
    Pose {
        position: Some(vector_mm(position_mm)),
        orientation: Some(quaternion(&rotation)),
    }
}

/// A vector in mm as a Foxglove vector in m.
fn vector_mm(v: Vector3<f64>) -> FgVector3 {
    FgVector3 {
        x: finite(v.x) / MM_PER_M,
        y: finite(v.y) / MM_PER_M,
        z: finite(v.z) / MM_PER_M,
    }
}

/// A point in mm as a Foxglove point in m.
fn point_mm(v: Vector3<f64>) -> FgPoint3 {
    let v = vector_mm(v);
    FgPoint3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

/// A unit quaternion as Foxglove's (x, y, z, w); a non-finite one becomes the identity.
fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    let c = q.coords; // [i, j, k, w]
    if c.iter().all(|v| v.is_finite()) {
        Quaternion {
            x: c[0],
            y: c[1],
            z: c[2],
            w: c[3],
        }
    } else {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// `v`, or 0 when it is NaN or infinite: nothing non-finite reaches a Foxglove message.
fn finite(v: f64) -> f64 {
    if v.is_finite() { v } else { 0.0 }
}

/// `v` when finite and positive, else `fallback` (keeps drawn sizes sensible).
fn positive_or(v: f64, fallback: f64) -> f64 {
    if v.is_finite() && v > 0.0 {
        v
    } else {
        fallback
    }
}

/// The transforms of a [`FrameTransforms`] by child frame, as `(parent, parent_from_child)`
/// in mm: what a consumer composes to place one frame in another.
pub fn tree_mm(tf: &FrameTransforms) -> HashMap<String, (String, Isometry3<f64>)> {
    tf.transforms
        .iter()
        .map(|t| {
            let v = t.translation.unwrap_or_default();
            let q = t.rotation.unwrap_or(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            });
            let iso = Isometry3::from_parts(
                Translation3::new(v.x * MM_PER_M, v.y * MM_PER_M, v.z * MM_PER_M),
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
            );
            (t.child_frame_id.clone(), (t.parent_frame_id.clone(), iso))
        })
        .collect()
}

/// `frame_id` expressed in `root` (mm), by composing the tree's transforms from `frame_id` up
/// to `root`; `None` if `root` is not among its ancestors.
pub fn compose_mm(tf: &FrameTransforms, root: &str, frame_id: &str) -> Option<Isometry3<f64>> {
    let tree = tree_mm(tf);
    let mut iso = Isometry3::identity();
    let mut at = frame_id.to_owned();
    // A tree has at most as many edges as transforms: more steps means a cycle.
    for _ in 0..=tree.len() {
        if at == root {
            return Some(iso);
        }
        let (parent, parent_from_at) = tree.get(&at)?;
        iso = parent_from_at * iso;
        at = parent.clone();
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::config::{ControllerConfig, RobotConfig, TimingConfig};
    use momac_types::geometry::frames::world_from_arm_point;
    use momac_types::geometry::{JointAngles, Pose2, StereoRig};
    use momac_types::msg::estimate::flags;
    use nalgebra::Point3;

    fn config() -> Config {
        Config {
            robot: RobotConfig::default(),
            rig: StereoRig::thesis(),
            controller: ControllerConfig::default(),
            timing: TimingConfig::default(),
        }
    }

    /// A robot whose arm plane is off the base and whose mount is not the default, so that a
    /// frame placed in the wrong parent or with a swapped axis shows.
    fn odd_config() -> Config {
        let mut c = config();
        c.robot = c
            .robot
            .with_mount(ArmMount {
                forward_mm: 130.0,
                height_mm: 270.0,
                plane_offset_mm: 25.0,
            })
            .and_then(|r| {
                r.with_arm(ArmGeometry {
                    l1_mm: 310.0,
                    l2_mm: 240.0,
                })
            })
            .unwrap();
        c
    }

    fn dist(a: &Point3<f64>, b: &Point3<f64>) -> f64 {
        (a - b).norm()
    }

    /// A world truth built from momac-types' own geometry, independently of the tree.
    fn world(
        c: &Config,
        pose: Pose2,
        q: [f64; 2],
        pitch_rad: f64,
        target_arm_mm: [f64; 3],
    ) -> WorldTruth {
        let (x, y) = c.robot.arm().forward(JointAngles {
            theta1_rad: q[0],
            theta2_rad: q[1],
        });
        let wrist_arm = Point3::new(x, y, c.robot.mount().plane_offset_mm);
        let gripper = world_from_arm_point(pose, &c.robot.mount(), &wrist_arm);
        let target = world_from_arm_point(pose, &c.robot.mount(), &Point3::from(target_arm_mm));
        WorldTruth {
            robot_pose: [pose.x_mm, pose.y_mm, pose.theta_rad],
            joint_rad: q,
            gripper_rad: [pitch_rad, 0.4, 0.1],
            gripper_world_mm: gripper.coords.into(),
            target_world_mm: target.coords.into(),
            target_radius_mm: 12.0,
            ..WorldTruth::default()
        }
    }

    fn pose() -> Pose2 {
        Pose2 {
            x_mm: 1234.0,
            y_mm: -567.0,
            theta_rad: 2.3,
        }
    }

    fn no_non_finite(debug: &str) -> bool {
        !debug.contains("NaN") && !debug.contains(": inf") && !debug.contains(": -inf")
    }

    #[test]
    fn raw_image_round_trips_through_protobuf() {
        let mut header = StereoFrameHeader::mono8(7, 1_000, 5, 3);
        header.stride_bytes = 8; // padded rows: step must be the stride, data untouched
        let pixels: Vec<u8> = (0..header.image_len())
            .map(|i| (i * 37 % 251) as u8)
            .collect();
        let img = raw_image(&header, Side::Right, &pixels, 1_700_000_000_123_456_789);
        let back = decode_raw_image(&encode(&img)).expect("decodes");
        assert_eq!(back, img);
        assert_eq!((back.width, back.height, back.step), (5, 3, 8));
        assert_eq!(&back.data[..], &pixels[..]);
        assert_eq!(back.encoding, "mono8");
        assert_eq!(back.frame_id, "camera_right");
        let ts = back.timestamp.expect("stamped");
        assert_eq!((ts.sec(), ts.nsec()), (1_700_000_000, 123_456_789));
        assert!(decode_raw_image(&[0xff, 0xff, 0xff]).is_err());
    }

    #[test]
    fn an_image_encoded_in_place_is_byte_for_byte_the_message() {
        // Sizes whose length varint takes 1, 2 and 3 bytes, and no pixels at all.
        for (w, h) in [(5, 3), (40, 10), (640, 480), (0, 0)] {
            let header = StereoFrameHeader::mono8(3, 9, w, h);
            let pixels: Vec<u8> = (0..header.image_len()).map(|i| (i % 253) as u8).collect();
            let img = raw_image(&header, Side::Left, &pixels, 1_700_000_000_000_000_001);
            let mut out = vec![9; 3]; // stale bytes are cleared
            encode_raw_image_into(
                &header,
                Side::Left,
                &pixels,
                1_700_000_000_000_000_001,
                Flatten::EXACT,
                &mut out,
            );
            assert_eq!(out, encode(&img), "{w}×{h}");
        }
    }

    #[test]
    fn timestamps_beyond_u32_seconds_saturate() {
        assert_eq!(timestamp(u64::MAX), Timestamp::MAX);
        assert_eq!(timestamp(0).total_nanos(), 0);
        let last = u64::from(u32::MAX) * 1_000_000_000 + 5;
        assert_eq!(timestamp(last).total_nanos(), last);
        assert_eq!(timestamp(last + 1_000_000_000), Timestamp::MAX);
    }

    #[test]
    fn schema_names_match_the_topic_table() {
        use crate::topics;
        let img = schema_of::<RawImage>();
        let tf = schema_of::<FrameTransforms>();
        let scene = schema_of::<SceneUpdate>();
        assert_eq!(img.name, topics::LEFT_IMAGE.schema_name);
        assert_eq!(img.name, topics::RIGHT_IMAGE.schema_name);
        assert_eq!(tf.name, topics::TF.schema_name);
        assert_eq!(scene.name, topics::SCENE.schema_name);
        for (s, topic) in [
            (img, topics::LEFT_IMAGE),
            (tf, topics::TF),
            (scene, topics::SCENE),
        ] {
            assert_eq!(s.encoding, topic.encoding.schema_encoding());
            assert!(!s.data.is_empty(), "{} has no descriptor", s.name);
        }
        assert_eq!(
            message_encoding_of::<RawImage>(),
            topics::LEFT_IMAGE.encoding.message_encoding()
        );
    }

    #[test]
    fn gripper_composed_through_the_tree_is_the_world_truth_gripper() {
        for c in [config(), odd_config()] {
            let model = SceneModel::new(&c);
            for (q, pitch) in [([0.7, -1.2], 0.5), ([-0.3, -2.0], -0.2), ([2.5, 0.8], 1.0)] {
                let w = world(&c, pose(), q, pitch, [400.0, 0.0, 0.0]);
                let tf = model.transforms(Some(&w), None, 5);
                let g = compose_mm(&tf, frame::WORLD, frame::GRIPPER).expect("gripper in world");
                let truth = Point3::from(w.gripper_world_mm);
                assert!(
                    dist(&(g * Point3::origin()), &truth) < 1.0,
                    "{q:?}: {} vs {truth}",
                    g * Point3::origin()
                );
                // The gripper's x is the arm's forward axis turned by the absolute pitch about
                // the arm plane's normal (z of Fm).
                let arm = compose_mm(&tf, frame::WORLD, frame::ARM_BASE).expect("arm in world");
                let abs_pitch = q[0] + q[1] + pitch;
                let expected = arm * Vector3::new(abs_pitch.cos(), abs_pitch.sin(), 0.0);
                assert!((g * Vector3::x() - expected).norm() < 1e-9);
            }
        }
    }

    #[test]
    fn estimate_and_cameras_place_the_target_where_the_world_has_it() {
        let c = odd_config();
        let model = SceneModel::new(&c);
        let target_arm = [420.0, -60.0, 30.0];
        let w = world(&c, pose(), [0.3, -0.9], 0.0, target_arm);
        // What triangulation would report for that target: its point in FL, and eq 7.22.
        let p_left = c.rig.arm_to_left(&Point3::from(target_arm));
        let estimate = TargetEstimate {
            flags: flags::VALID | flags::SEEN_LEFT | flags::SEEN_RIGHT,
            point_left_mm: p_left.coords.into(),
            point_arm_mm: c.rig.to_arm(&p_left).coords.into(),
            ..TargetEstimate::default()
        };
        let tf = model.transforms(Some(&w), Some(&estimate), 5);
        let truth = Point3::from(w.target_world_mm);

        let est = compose_mm(&tf, frame::WORLD, frame::TARGET_ESTIMATE).expect("estimate frame");
        assert!(dist(&(est * Point3::origin()), &truth) < 2.0);
        let tt = compose_mm(&tf, frame::WORLD, frame::TARGET_TRUTH).expect("truth frame");
        assert!(dist(&(tt * Point3::origin()), &truth) < 1e-6);
        // The point seen from each camera frame lands on the target too: the camera frames
        // are eq 7.22 and the stereo extrinsics, not just named after them.
        let left = compose_mm(&tf, frame::WORLD, frame::CAMERA_LEFT).expect("left camera");
        assert!(dist(&(left * p_left), &truth) < 2.0);
        let right = compose_mm(&tf, frame::WORLD, frame::CAMERA_RIGHT).expect("right camera");
        assert!(dist(&(right * c.rig.to_right(&p_left)), &truth) < 2.0);
        // The target is in front of the cameras (z along the optical axis).
        assert!(p_left.z > 0.0);
    }

    #[test]
    fn an_invalid_estimate_has_no_frame_and_its_sphere_is_deleted() {
        let model = SceneModel::new(&config());
        let mut e = TargetEstimate {
            point_arm_mm: [400.0, 0.0, 0.0],
            ..TargetEstimate::default()
        };
        let has_frame = |e: &TargetEstimate| {
            model
                .transforms(None, Some(e), 1)
                .transforms
                .iter()
                .any(|t| t.child_frame_id == frame::TARGET_ESTIMATE)
        };
        assert!(!has_frame(&e));
        let scene = model.scene(None, Some(&e), 1);
        assert!(
            scene
                .deletions
                .iter()
                .any(|d| d.id == entity::TARGET_ESTIMATE)
        );
        e.flags = flags::VALID;
        assert!(has_frame(&e));
        let scene = model.scene(None, Some(&e), 1);
        assert!(
            scene
                .entities
                .iter()
                .any(|x| x.id == entity::TARGET_ESTIMATE)
        );
        e.point_arm_mm[1] = f64::NAN;
        assert!(!has_frame(&e));
    }

    #[test]
    fn without_a_world_the_robot_is_the_root() {
        let model = SceneModel::new(&config());
        let tf = model.transforms(None, None, 1);
        assert!(
            tf.transforms
                .iter()
                .all(|t| t.parent_frame_id != frame::WORLD
                    && t.child_frame_id != frame::TARGET_TRUTH)
        );
        // Every frame reaches the robot; the arm is straight ahead.
        for f in [
            frame::ARM_BASE,
            frame::LINK1,
            frame::LINK2,
            frame::GRIPPER,
            frame::CAMERA_LEFT,
            frame::CAMERA_RIGHT,
        ] {
            assert!(compose_mm(&tf, frame::ROBOT, f).is_some(), "{f}");
        }
        let g = compose_mm(&tf, frame::ROBOT, frame::GRIPPER).expect("gripper") * Point3::origin();
        let m = ArmMount::THESIS_ASSUMED;
        assert!(dist(&g, &Point3::new(m.forward_mm + 550.0, 0.0, m.height_mm)) < 1e-6);
    }

    #[test]
    fn telemetry_and_command_angles_follow_the_pot_calibration() {
        let c = config();
        let model = SceneModel::new(&c);
        let mut t = RobotTelemetry::default();
        t.nodes[node::LINK1].measured_counts = 400;
        t.nodes[node::LINK2].measured_counts = 300;
        t.servo_pulse_us = [2000, 1500, 1000];
        let a = model.arm_pose_from_telemetry(&t);
        assert!((a.joint_rad[0] - c.robot.pots()[0].angle_rad(400.0)).abs() < 1e-12);
        assert!((a.joint_rad[1] - c.robot.pots()[1].angle_rad(300.0)).abs() < 1e-12);
        assert!((a.pitch_rad - c.robot.pitch_servo().max_rad).abs() < 1e-12);
        let cmd = ActuatorCommand {
            joint_ref_counts: [400, 300],
            servo_pulse_us: [2000, 1500, 1000],
            ..ActuatorCommand::default()
        };
        assert_eq!(model.arm_pose_from_command(&cmd), a);
        // The given arm pose wins over the default and places the gripper by forward
        // kinematics.
        let tf = model.transforms_with_arm(None, Some(&a), None, 1);
        let g =
            compose_mm(&tf, frame::ARM_BASE, frame::GRIPPER).expect("gripper") * Point3::origin();
        let (x, y) = c.robot.arm().forward(JointAngles {
            theta1_rad: a.joint_rad[0],
            theta2_rad: a.joint_rad[1],
        });
        assert!(dist(&g, &Point3::new(x, y, 0.0)) < 1e-6);
    }

    #[test]
    fn no_nan_for_an_empty_or_broken_world() {
        let model = SceneModel::new(&config());
        let broken = WorldTruth {
            robot_pose: [f64::NAN, f64::INFINITY, f64::NAN],
            joint_rad: [f64::NAN, 1.0],
            target_world_mm: [f64::NEG_INFINITY, 0.0, 0.0],
            target_axis: [f64::NAN, 0.0, 1.0],
            target_radius_mm: f64::NAN,
            target_length_mm: 50.0,
            ..WorldTruth::default()
        };
        let valid_nan = TargetEstimate {
            flags: flags::VALID,
            point_arm_mm: [f64::NAN; 3],
            ..TargetEstimate::default()
        };
        let empty = WorldTruth::default();
        let no_estimate = TargetEstimate::default();
        for (w, e) in [
            (None, None),
            (Some(&empty), Some(&no_estimate)),
            (Some(&broken), Some(&valid_nan)),
        ] {
            let tf = model.transforms(w, e, 0);
            let scene = model.scene(w, e, 0);
            assert!(no_non_finite(&format!("{tf:?}")), "{tf:?}");
            assert!(no_non_finite(&format!("{scene:?}")), "{scene:?}");
        }
        // The check itself sees a non-finite number when there is one.
        let nan = FgVector3 {
            x: f64::NAN,
            y: f64::INFINITY,
            z: 0.0,
        };
        assert!(!no_non_finite(&format!("{nan:?}")));
    }

    #[test]
    fn an_elongated_target_is_a_capsule_along_its_axis() {
        let c = config();
        let model = SceneModel::new(&c);
        let mut w = world(&c, pose(), [0.0, 0.0], 0.0, [400.0, 0.0, 0.0]);
        w.target_axis = [1.0, 0.0, 0.0];
        w.target_length_mm = 100.0;
        w.target_radius_mm = 10.0;
        let scene = model.scene(Some(&w), None, 3);
        let target = scene
            .entities
            .iter()
            .find(|e| e.id == entity::TARGET)
            .expect("target entity");
        assert_eq!(target.frame_id, frame::TARGET_TRUTH);
        assert_eq!((target.cylinders.len(), target.spheres.len()), (1, 2));
        let size = target.cylinders[0].size.expect("sized");
        assert!((size.z - 0.080).abs() < 1e-12 && (size.x - 0.020).abs() < 1e-12);
        // target_truth's z is the target's axis in the world.
        let tf = model.transforms(Some(&w), None, 3);
        let tt = compose_mm(&tf, frame::WORLD, frame::TARGET_TRUTH).expect("truth frame");
        assert!((tt * Vector3::z() - Vector3::x()).norm() < 1e-9);
        // A sphere target is one sphere of the target's diameter.
        w.target_length_mm = 0.0;
        let scene = model.scene(Some(&w), None, 3);
        let target = scene
            .entities
            .iter()
            .find(|e| e.id == entity::TARGET)
            .expect("target");
        assert_eq!((target.cylinders.len(), target.spheres.len()), (0, 1));
    }

    #[test]
    fn scene_entities_sit_on_frames_of_the_tree_and_encode() {
        let c = config();
        let model = SceneModel::new(&c);
        let mut w = world(&c, pose(), [0.5, -1.0], 0.0, [400.0, 0.0, 0.0]);
        w.distractor_count = 2;
        w.distractors_mm[0] = [100.0, 200.0, 150.0, 8.0];
        w.distractors_mm[1] = [300.0, -200.0, 150.0, 8.0];
        let estimate = TargetEstimate {
            flags: flags::VALID,
            point_arm_mm: [400.0, 0.0, 0.0],
            ..TargetEstimate::default()
        };
        let tf = model.transforms(Some(&w), Some(&estimate), 9);
        let scene = model.scene(Some(&w), Some(&estimate), 9);
        assert!(scene.deletions.is_empty());
        for e in &scene.entities {
            assert!(
                e.frame_id == frame::WORLD
                    || tf.transforms.iter().any(|t| t.child_frame_id == e.frame_id),
                "{} on unknown frame {}",
                e.id,
                e.frame_id
            );
            assert!(e.frame_locked);
        }
        let d = scene
            .entities
            .iter()
            .find(|e| e.id == entity::DISTRACTORS)
            .expect("distractors");
        assert_eq!(d.spheres.len(), 2);
        let back = <SceneUpdate as prost::Message>::decode(&encode(&scene)[..]).expect("decodes");
        assert_eq!(back, scene);
        let back = <FrameTransforms as prost::Message>::decode(&encode(&tf)[..]).expect("decodes");
        assert_eq!(back, tf);
    }
}
