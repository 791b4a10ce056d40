//! JSON mirrors of the state messages: what the recorder writes for every channel except the
//! images, with a JSON schema each so Foxglove's Plot panel lists their fields.
//!
//! A mirror decodes what the `#[repr(C)]` message stores as codes (phase, law, method, flag
//! bits, booleans) into names and booleans a person can plot and read, drops the reserved
//! bytes, and names the trace's stamps by stage. Floats are written by `serde_json`'s shortest
//! round-trip form and read back with its `float_roundtrip` feature, so a value read from a
//! recording is bit for bit the value that was published (the replay check relies on it).
//!
//! Every mirror is `From<&Message>`; the ones replay and the checks need also convert back.

use momac_types::msg::{
    self, ActuatorCommand, BlobPair, CameraBlob, ConfigStatus, ConfigUpdate, Heartbeat, JointLaw,
    LatencySummary, OperatorAction, OperatorRequest, Phase, Predictor, ProcessStats, RequestSource,
    RobotTelemetry, RunOutcome, Stage, StereoFrameHeader, TargetEstimate, Trace, Triangulation,
    WorldTruth,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The monotonic stamps of a [`Trace`], by stage, ns (0 = not stamped).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct StampsJson {
    /// `Stage::Capture`: the instant the frame represents.
    pub capture_ns: u64,
    /// `Stage::Segment`.
    pub segment_ns: u64,
    /// `Stage::Triangulate`.
    pub triangulate_ns: u64,
    /// `Stage::Control`.
    pub control_ns: u64,
    /// `Stage::Bridge`.
    pub bridge_ns: u64,
}

/// A [`Trace`], plus the publisher's sequence the recorder counts misses with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct TraceJson {
    /// The stereo frame the message derives from (0 = none).
    pub frame_seq: u64,
    /// Per-stage monotonic stamps, ns.
    pub stamps: StampsJson,
    /// The publisher's own count of samples sent on the channel, this one included.
    pub publish_seq: u32,
    /// The publisher's OS process id.
    pub publisher_pid: u32,
    /// Capture to command on the wire (the end-to-end figure), µs; 0 unless both are stamped
    /// (a command bridge relays in its telemetry). For plotting: derived, never read back.
    #[serde(default)]
    pub end_to_end_us: u64,
}

impl From<&Trace> for TraceJson {
    fn from(t: &Trace) -> Self {
        let s = |stage: Stage| t.stamps_ns[stage.code() as usize];
        Self {
            frame_seq: t.frame_seq,
            stamps: StampsJson {
                capture_ns: s(Stage::Capture),
                segment_ns: s(Stage::Segment),
                triangulate_ns: s(Stage::Triangulate),
                control_ns: s(Stage::Control),
                bridge_ns: s(Stage::Bridge),
            },
            publish_seq: t.publish_seq,
            publisher_pid: t.publisher_pid,
            end_to_end_us: t.end_to_end_ns().map_or(0, |ns| ns / 1_000),
        }
    }
}

impl From<&TraceJson> for Trace {
    fn from(t: &TraceJson) -> Self {
        let s = &t.stamps;
        Trace {
            frame_seq: t.frame_seq,
            stamps_ns: [
                s.capture_ns,
                s.segment_ns,
                s.triangulate_ns,
                s.control_ns,
                s.bridge_ns,
            ],
            publish_seq: t.publish_seq,
            publisher_pid: t.publisher_pid,
        }
    }
}

/// `/stereo/frame`: the header of one stereo frame (the images go to `/camera/*/image`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct StereoFrameJson {
    /// The frame's trace (`frame_seq` is its sequence, `stamps.capture_ns` its instant).
    pub trace: TraceJson,
    /// Width of each image, px.
    pub width_px: u32,
    /// Height of each image, px.
    pub height_px: u32,
    /// Bytes from one row to the next.
    pub stride_bytes: u32,
    /// Encoding code (1 = mono8).
    pub encoding: u8,
    /// `FrameSource` code (1 simulated, 2 camera, 3 replay).
    pub source: u8,
    /// Right minus left capture time, ns.
    pub left_right_skew_ns: i64,
}

impl From<&StereoFrameHeader> for StereoFrameJson {
    fn from(h: &StereoFrameHeader) -> Self {
        Self {
            trace: (&h.trace).into(),
            width_px: h.width_px,
            height_px: h.height_px,
            stride_bytes: h.stride_bytes,
            encoding: h.encoding,
            source: h.source,
            left_right_skew_ns: h.left_right_skew_ns,
        }
    }
}

impl From<&StereoFrameJson> for StereoFrameHeader {
    fn from(j: &StereoFrameJson) -> Self {
        Self {
            trace: (&j.trace).into(),
            width_px: j.width_px,
            height_px: j.height_px,
            stride_bytes: j.stride_bytes,
            encoding: j.encoding,
            source: j.source,
            reserved: [0; 2],
            left_right_skew_ns: j.left_right_skew_ns,
        }
    }
}

/// One camera's blob: image moments and what follows from them (eq 3.46–3.47).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct CameraBlobJson {
    /// The target was found in this image.
    pub seen: bool,
    /// Raw moments m00 (area, px²) … m02.
    pub m00: f64,
    /// m10.
    pub m10: f64,
    /// m01.
    pub m01: f64,
    /// m20.
    pub m20: f64,
    /// m11.
    pub m11: f64,
    /// m02.
    pub m02: f64,
    /// Centroid column, px.
    pub centroid_u_px: f64,
    /// Centroid row, px.
    pub centroid_v_px: f64,
    /// Orientation of the major axis, rad.
    pub orientation_rad: f64,
    /// Major axis length, px.
    pub major_axis_px: f64,
    /// Minor axis length, px.
    pub minor_axis_px: f64,
    /// The tracking window searched first: u0, v0, u1, v1 (px, end exclusive); all zero
    /// for the whole image.
    #[serde(default)]
    pub window_px: [u16; 4],
}

impl From<&CameraBlob> for CameraBlobJson {
    fn from(b: &CameraBlob) -> Self {
        Self {
            seen: b.is_seen(),
            m00: b.m00,
            m10: b.m10,
            m01: b.m01,
            m20: b.m20,
            m11: b.m11,
            m02: b.m02,
            centroid_u_px: b.centroid_u_px,
            centroid_v_px: b.centroid_v_px,
            orientation_rad: b.orientation_rad,
            major_axis_px: b.major_axis_px,
            minor_axis_px: b.minor_axis_px,
            window_px: b.window_px,
        }
    }
}

impl From<&CameraBlobJson> for CameraBlob {
    fn from(b: &CameraBlobJson) -> Self {
        Self {
            seen: u8::from(b.seen),
            m00: b.m00,
            m10: b.m10,
            m01: b.m01,
            m20: b.m20,
            m11: b.m11,
            m02: b.m02,
            centroid_u_px: b.centroid_u_px,
            centroid_v_px: b.centroid_v_px,
            orientation_rad: b.orientation_rad,
            major_axis_px: b.major_axis_px,
            minor_axis_px: b.minor_axis_px,
            window_px: b.window_px,
            ..CameraBlob::default()
        }
    }
}

/// `/vision/blobs`: both cameras' blobs of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct BlobPairJson {
    /// The frame's trace, `Stage::Segment` stamped.
    pub trace: TraceJson,
    /// Left camera.
    pub left: CameraBlobJson,
    /// Right camera.
    pub right: CameraBlobJson,
    /// Right capture time minus left capture time, ns.
    pub left_right_skew_ns: i64,
}

impl From<&BlobPair> for BlobPairJson {
    fn from(b: &BlobPair) -> Self {
        Self {
            trace: (&b.trace).into(),
            left: (&b.left).into(),
            right: (&b.right).into(),
            left_right_skew_ns: b.left_right_skew_ns,
        }
    }
}

/// A recorded blob pair back as the message (the replay check feeds it to triangulate).
impl From<&BlobPairJson> for BlobPair {
    fn from(j: &BlobPairJson) -> Self {
        Self {
            trace: (&j.trace).into(),
            left: (&j.left).into(),
            right: (&j.right).into(),
            left_right_skew_ns: j.left_right_skew_ns,
        }
    }
}

/// The flags of a [`TargetEstimate`], one boolean each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct EstimateFlagsJson {
    /// The point is a triangulated (or predicted) position.
    pub valid: bool,
    /// The left camera saw the target.
    pub seen_left: bool,
    /// The right camera saw the target.
    pub seen_right: bool,
    /// The rays gave no solution.
    pub no_solution: bool,
    /// Undistortion failed for a centroid.
    pub undistort_failed: bool,
    /// `velocity_arm_mm_s` holds an estimate.
    pub velocity_valid: bool,
    /// The blob is elongated (orientation meaningful).
    pub elongated: bool,
    /// The point was predicted across latency.
    pub predicted: bool,
    /// Not seen: the pair breaks the rig's epipolar geometry.
    pub epipolar_mismatch: bool,
    /// Not seen: the point is beyond `triangulation.max_range_mm`.
    pub beyond_range: bool,
    /// Not seen: the point is below the floor.
    pub below_floor: bool,
    /// Not seen: the point is above `triangulation.ceiling_mm`.
    pub above_ceiling: bool,
    /// The right blob was moved to the left's instant (stereo skew).
    pub skew_compensated: bool,
    /// Skewed frame, but no image velocity known: not compensated.
    pub skew_uncompensated: bool,
    /// The raw bits (for anything this mirror does not name).
    pub bits: u32,
}

impl EstimateFlagsJson {
    fn from_bits(bits: u32) -> Self {
        use msg::estimate::flags as f;
        let has = |b: u32| bits & b != 0;
        Self {
            valid: has(f::VALID),
            seen_left: has(f::SEEN_LEFT),
            seen_right: has(f::SEEN_RIGHT),
            no_solution: has(f::NO_SOLUTION),
            undistort_failed: has(f::UNDISTORT_FAILED),
            velocity_valid: has(f::VELOCITY_VALID),
            elongated: has(f::ELONGATED),
            predicted: has(f::PREDICTED),
            epipolar_mismatch: has(f::EPIPOLAR_MISMATCH),
            beyond_range: has(f::BEYOND_RANGE),
            below_floor: has(f::BELOW_FLOOR),
            above_ceiling: has(f::ABOVE_CEILING),
            skew_compensated: has(f::SKEW_COMPENSATED),
            skew_uncompensated: has(f::SKEW_UNCOMPENSATED),
            bits,
        }
    }
}

/// A point or vector in mm (or mm/s), by axis, so each axis plots as its own series.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Xyz {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl From<[f64; 3]> for Xyz {
    fn from([x, y, z]: [f64; 3]) -> Self {
        Self { x, y, z }
    }
}

impl From<Xyz> for [f64; 3] {
    fn from(p: Xyz) -> Self {
        [p.x, p.y, p.z]
    }
}

fn code_name<T: std::fmt::Debug>(code: Option<T>, raw: u8) -> String {
    code.map_or_else(|| format!("unknown({raw})"), |c| snake(&format!("{c:?}")))
}

/// `PlanarProjection` → `planar_projection`.
fn snake(camel: &str) -> String {
    let mut out = String::with_capacity(camel.len() + 4);
    for (i, ch) in camel.chars().enumerate() {
        if ch.is_ascii_uppercase() {
            if i > 0 {
                out.push('_');
            }
            out.push(ch.to_ascii_lowercase());
        } else {
            out.push(ch);
        }
    }
    out
}

/// `/vision/estimate`: where the target is (SPEC §4).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct TargetEstimateJson {
    /// The frame's trace, `Stage::Triangulate` stamped.
    pub trace: TraceJson,
    /// The estimate's flags.
    pub flags: EstimateFlagsJson,
    /// `midpoint` or `planar_projection`.
    pub method: String,
    /// `none`, `linear`, `kalman` or `alpha_beta`.
    pub predictor: String,
    /// The target in the left camera frame, mm.
    pub point_left_mm: Xyz,
    /// The target in the arm frame, mm (eq 7.22).
    pub point_arm_mm: Xyz,
    /// Its velocity in the arm frame, mm/s.
    pub velocity_arm_mm_s: Xyz,
    /// Left image centroid, px (u, v).
    pub left_centroid_px: [f64; 2],
    /// Orientation of the target's long axis, rad.
    pub orientation_rad: f64,
    /// Major / minor axis ratio.
    pub elongation: f64,
    /// The instant the point was predicted to, monotonic ns (0 = not predicted).
    pub predicted_to_ns: u64,
}

impl From<&TargetEstimate> for TargetEstimateJson {
    fn from(e: &TargetEstimate) -> Self {
        Self {
            trace: (&e.trace).into(),
            flags: EstimateFlagsJson::from_bits(e.flags),
            method: code_name(Triangulation::from_code(e.method), e.method),
            predictor: code_name(Predictor::from_code(e.predictor), e.predictor),
            point_left_mm: e.point_left_mm.into(),
            point_arm_mm: e.point_arm_mm.into(),
            velocity_arm_mm_s: e.velocity_arm_mm_s.into(),
            left_centroid_px: e.left_centroid_px,
            orientation_rad: e.orientation_rad,
            elongation: e.elongation,
            predicted_to_ns: e.predicted_to_ns,
        }
    }
}

/// The flags of an [`ActuatorCommand`], one boolean each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct CommandFlagsJson {
    /// Stop: wheels to zero, arm holds.
    pub stop: bool,
    /// The joint references are to be followed.
    pub arm_active: bool,
    /// The target is outside the arm's reach.
    pub out_of_reach: bool,
    /// The estimate used was predicted.
    pub predicted: bool,
    /// No fresh estimate.
    pub target_lost: bool,
    /// The raw bits.
    pub bits: u32,
}

/// `/control/command`: what control asks of the robot (SPEC §5–§7).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct ActuatorCommandJson {
    /// The estimate's trace, `Stage::Control` stamped (`Stage::Bridge` is stamped in bridge's
    /// copy only).
    pub trace: TraceJson,
    /// Command counter.
    pub sequence: u32,
    /// The command's flags.
    pub flags: CommandFlagsJson,
    /// Sequencer phase: `search`, `approach`, `reach`, `grip`, `gripped`, `lost`.
    pub phase: String,
    /// The phase's code (0 search … 5 lost), for plotting.
    pub phase_code: u8,
    /// `pi` or `p_bias`.
    pub joint_law: String,
    /// Left and right wheel rim speed references, mm/s.
    pub wheel_rim_mm_s: [f64; 2],
    /// Link 1 and link 2 potentiometer references, ADC counts.
    pub joint_ref_counts: [u16; 2],
    /// Gripper pitch, roll and finger servo pulses, µs.
    pub servo_pulse_us: [u16; 3],
}

impl From<&ActuatorCommand> for ActuatorCommandJson {
    fn from(c: &ActuatorCommand) -> Self {
        use msg::command::flags as f;
        let has = |b: u32| c.flags & b != 0;
        Self {
            trace: (&c.trace).into(),
            sequence: c.sequence,
            flags: CommandFlagsJson {
                stop: has(f::STOP),
                arm_active: has(f::ARM_ACTIVE),
                out_of_reach: has(f::OUT_OF_REACH),
                predicted: has(f::PREDICTED),
                target_lost: has(f::TARGET_LOST),
                bits: c.flags,
            },
            phase: code_name(Phase::from_code(c.phase), c.phase),
            phase_code: c.phase,
            joint_law: code_name(JointLaw::from_code(c.joint_law), c.joint_law),
            wheel_rim_mm_s: c.wheel_rim_mm_s,
            joint_ref_counts: c.joint_ref_counts,
            servo_pulse_us: c.servo_pulse_us,
        }
    }
}

/// One servo node's telemetry: reference, measurement, effort, current.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct NodeTelemetryJson {
    /// Reference, counts (back-EMF for wheels, potentiometer for joints).
    pub reference_counts: i16,
    /// Measurement, counts.
    pub measured_counts: i16,
    /// Control effort (PWM duty).
    pub pwm: i16,
    /// Motor current, ADC counts.
    pub current_counts: i16,
}

/// `/robot/telemetry`: the main controller's report, as bridge received it.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct RobotTelemetryJson {
    /// Trace (the last command's, as bridge relays it).
    pub trace: TraceJson,
    /// Firmware clock, µs.
    pub firmware_time_us: u64,
    /// Monotonic time bridge received it, ns.
    pub received_ns: u64,
    /// Command round trip (write → ack), ns.
    pub command_latency_ns: u64,
    /// Last command sequence the robot acknowledged.
    pub last_acked_sequence: u32,
    /// Telemetry counter.
    pub telemetry_sequence: u32,
    /// Left wheel node.
    pub left_wheel: NodeTelemetryJson,
    /// Right wheel node.
    pub right_wheel: NodeTelemetryJson,
    /// Link 1 node.
    pub link1: NodeTelemetryJson,
    /// Link 2 node.
    pub link2: NodeTelemetryJson,
    /// Servo pulses (pitch, roll, fingers), µs.
    pub servo_pulse_us: [u16; 3],
    /// The firmware's watchdog tripped.
    pub firmware_watchdog_tripped: bool,
    /// Bridge sent a watchdog Stop.
    pub bridge_stop: bool,
    /// The operator holds the robot stopped (`/momac/stop`, `momac stop`).
    #[serde(default)]
    pub operator_hold: bool,
}

impl From<&RobotTelemetry> for RobotTelemetryJson {
    fn from(t: &RobotTelemetry) -> Self {
        use msg::telemetry::{node, watchdog};
        let n = |i: usize| {
            let x = &t.nodes[i];
            NodeTelemetryJson {
                reference_counts: x.reference_counts,
                measured_counts: x.measured_counts,
                pwm: x.pwm,
                current_counts: x.current_counts,
            }
        };
        Self {
            trace: (&t.trace).into(),
            firmware_time_us: t.firmware_time_us,
            received_ns: t.received_ns,
            command_latency_ns: t.command_latency_ns,
            last_acked_sequence: t.last_acked_sequence,
            telemetry_sequence: t.telemetry_sequence,
            left_wheel: n(node::LEFT_WHEEL),
            right_wheel: n(node::RIGHT_WHEEL),
            link1: n(node::LINK1),
            link2: n(node::LINK2),
            servo_pulse_us: t.servo_pulse_us,
            firmware_watchdog_tripped: t.watchdog & watchdog::FIRMWARE_TRIPPED != 0,
            bridge_stop: t.watchdog & watchdog::BRIDGE_STOP != 0,
            operator_hold: t.is_operator_hold(),
        }
    }
}

/// A robot pose on the floor: mid-axle x, y (mm) and heading (rad).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct PoseJson {
    /// x in `F0`, mm.
    pub x_mm: f64,
    /// y in `F0`, mm.
    pub y_mm: f64,
    /// Heading, rad.
    pub heading_rad: f64,
}

/// A distractor: a bright spot that is not the target.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct DistractorJson {
    /// Centre in `F0`, mm.
    pub centre_mm: Xyz,
    /// Radius, mm.
    pub radius_mm: f64,
}

/// `/sim/world`: the simulated world's truth (sim only).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct WorldTruthJson {
    /// Trace (no frame).
    pub trace: TraceJson,
    /// Simulation time since start, ns.
    pub sim_time_ns: u64,
    /// Monotonic time of this state, ns.
    pub stamp_ns: u64,
    /// Robot pose on the floor.
    pub robot_pose: PoseJson,
    /// Left and right wheel speeds, rad/s.
    pub wheel_rad_s: [f64; 2],
    /// Link 1 and link 2 joint angles, rad.
    pub joint_rad: [f64; 2],
    /// Gripper pitch, roll, finger opening, rad.
    pub gripper_rad: [f64; 3],
    /// Gripper centre in `F0`, mm.
    pub gripper_world_mm: Xyz,
    /// Target centre in `F0`, mm.
    pub target_world_mm: Xyz,
    /// Target long axis (unit vector; zero for a sphere).
    pub target_axis: Xyz,
    /// Target radius, mm.
    pub target_radius_mm: f64,
    /// Target length, mm (0 for a sphere).
    pub target_length_mm: f64,
    /// The distractors in the scene.
    pub distractors: Vec<DistractorJson>,
    /// The fingers hold the target.
    pub grasped: bool,
}

impl From<&WorldTruth> for WorldTruthJson {
    fn from(w: &WorldTruth) -> Self {
        Self {
            trace: (&w.trace).into(),
            sim_time_ns: w.sim_time_ns,
            stamp_ns: w.stamp_ns,
            robot_pose: PoseJson {
                x_mm: w.robot_pose[0],
                y_mm: w.robot_pose[1],
                heading_rad: w.robot_pose[2],
            },
            wheel_rad_s: w.wheel_rad_s,
            joint_rad: w.joint_rad,
            gripper_rad: w.gripper_rad,
            gripper_world_mm: w.gripper_world_mm.into(),
            target_world_mm: w.target_world_mm.into(),
            target_axis: w.target_axis.into(),
            target_radius_mm: w.target_radius_mm,
            target_length_mm: w.target_length_mm,
            distractors: w
                .distractors()
                .map(|(c, r)| DistractorJson {
                    centre_mm: c.into(),
                    radius_mm: r,
                })
                .collect(),
            grasped: w.is_grasped(),
        }
    }
}

/// Percentiles of one interval histogram, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct LatencySummaryJson {
    /// Values in the interval.
    pub count: u64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Maximum, ns.
    pub max_ns: u64,
}

impl From<&LatencySummary> for LatencySummaryJson {
    fn from(l: &LatencySummary) -> Self {
        Self {
            count: l.count,
            p50_ns: l.p50_ns,
            p99_ns: l.p99_ns,
            p999_ns: l.p999_ns,
            max_ns: l.max_ns,
        }
    }
}

/// `/process/stats`: one process's own figures, once per stats period.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct ProcessStatsJson {
    /// Trace (no frame).
    pub trace: TraceJson,
    /// Process name.
    pub process: String,
    /// OS process id.
    pub pid: u32,
    /// Pinned core, −1 when not pinned.
    pub cpu_core: i32,
    /// Monotonic time of the report, ns.
    pub stamp_ns: u64,
    /// Time since start, ns.
    pub uptime_ns: u64,
    /// Messages received since start.
    pub messages_in: u64,
    /// Messages out since start (published, and bridge's serial commands).
    pub messages_out: u64,
    /// Samples published on the pipeline channel since start.
    pub messages_published: u64,
    /// Messages dropped (overflow, stale) since start.
    pub dropped: u64,
    /// Deadlines missed since start.
    pub deadline_misses: u64,
    /// Errors handled since start.
    pub errors: u64,
    /// Stage latency this interval.
    pub stage_latency: LatencySummaryJson,
    /// Loop period this interval.
    pub loop_period: LatencySummaryJson,
    /// CPU this interval, percent of one core.
    pub cpu_percent: f64,
}

impl From<&ProcessStats> for ProcessStatsJson {
    fn from(s: &ProcessStats) -> Self {
        Self {
            trace: (&s.trace).into(),
            process: s.process.as_str().to_owned(),
            pid: s.pid,
            cpu_core: s.cpu_core,
            stamp_ns: s.stamp_ns,
            uptime_ns: s.uptime_ns,
            messages_in: s.messages_in,
            messages_out: s.messages_out,
            messages_published: s.messages_published,
            dropped: s.dropped,
            deadline_misses: s.deadline_misses,
            errors: s.errors,
            stage_latency: (&s.stage_latency).into(),
            loop_period: (&s.loop_period).into(),
            cpu_percent: f64::from(s.cpu_permille) / 10.0,
        }
    }
}

/// `/process/heartbeat`: one process is alive.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct HeartbeatJson {
    /// Trace (no frame).
    pub trace: TraceJson,
    /// Process name.
    pub process: String,
    /// OS process id.
    pub pid: u32,
    /// Set up and processing.
    pub ready: bool,
    /// The process announced the run is done.
    pub run_done: bool,
    /// With `run_done`: `success` or `failure` (empty before).
    pub run_outcome: String,
    /// With `run_done`: why, as a code name (`never_seen`, `lost`, …; empty when none given).
    #[serde(default)]
    pub run_reason: String,
    /// With `run_done`: why, as one line (`the target was lost for 4.3 s until the end (…)`;
    /// empty when none given).
    #[serde(default)]
    pub run_reason_text: String,
    /// Heartbeat counter since start, from 0.
    pub sequence: u64,
    /// Monotonic time of sending, ns.
    pub stamp_ns: u64,
}

impl From<&Heartbeat> for HeartbeatJson {
    fn from(h: &Heartbeat) -> Self {
        Self {
            trace: (&h.trace).into(),
            process: h.process.as_str().to_owned(),
            pid: h.pid,
            ready: h.ready != 0,
            run_done: h.run_done != 0,
            run_outcome: match h.run_outcome {
                0 => String::new(),
                c => code_name(RunOutcome::from_code(c), c),
            },
            run_reason: h.run_reason.name().to_owned(),
            run_reason_text: match h.run_reason.reason {
                0 => String::new(),
                _ => h.run_reason.to_string(),
            },
            sequence: h.sequence,
            stamp_ns: h.stamp_ns,
        }
    }
}

/// `/recorder/missed`: what the recorder missed, per channel, since it started (one message
/// per stats period while anything was missed, and one at the end).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct MissedJson {
    /// Monotonic time of the report, ns.
    pub stamp_ns: u64,
    /// Per channel (topic name): messages missed since the recorder started.
    pub missed: Vec<MissedChannelJson>,
    /// Why the recorder writes no file now (free space below `--min-free-mb`, a full disk);
    /// absent while it writes. What it reads meanwhile is counted as missed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stopped: Option<String>,
}

/// One channel's misses.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct MissedChannelJson {
    /// The MCAP topic.
    pub topic: String,
    /// Messages the recorder saw.
    pub recorded: u64,
    /// Messages it missed (gaps in a publisher's `publish_seq`, queue overflow, no file to
    /// write to).
    pub missed: u64,
    /// Messages it left out by choice (`--topics`, `--exclude`, `--max-hz`): not missed.
    #[serde(default)]
    pub filtered: u64,
}

/// The JSON schema of `T`, as the bytes of an MCAP `jsonschema` schema record. Subschemas
/// are inlined (no `$ref`/`$defs`): Foxglove's panels read a flat schema most reliably.
pub fn schema_bytes<T: JsonSchema>() -> Vec<u8> {
    let generator = schemars::generate::SchemaSettings::draft07()
        .with(|s| s.inline_subschemas = true)
        .into_generator();
    let schema = generator.into_root_schema_for::<T>();
    serde_json::to_vec(&schema).expect("a JSON schema serializes")
}

/// The JSON bytes of a mirror (what an MCAP `json` message holds).
pub fn to_bytes<T: Serialize>(mirror: &T) -> Vec<u8> {
    serde_json::to_vec(mirror).expect("mirrors hold only finite numbers, strings and arrays")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_read_back_bit_for_bit() {
        let e = TargetEstimate {
            trace: Trace {
                frame_seq: 42,
                publish_seq: 7,
                ..Trace::default()
            },
            point_arm_mm: [0.1 + 0.2, 1.0 / 3.0, -123456.789012345],
            velocity_arm_mm_s: [f64::MIN_POSITIVE, 5e-324, 1.7976931348623157e308],
            ..TargetEstimate::default()
        };
        let j = TargetEstimateJson::from(&e);
        let back: TargetEstimateJson = serde_json::from_slice(&to_bytes(&j)).unwrap();
        assert_eq!(back, j);
        for (a, b) in <[f64; 3]>::from(back.point_arm_mm)
            .iter()
            .chain(<[f64; 3]>::from(back.velocity_arm_mm_s).iter())
            .zip(e.point_arm_mm.iter().chain(e.velocity_arm_mm_s.iter()))
        {
            assert_eq!(a.to_bits(), b.to_bits());
        }
    }

    #[test]
    fn codes_become_names_and_unknown_codes_say_so() {
        let mut c = ActuatorCommand {
            phase: Phase::Reach.code(),
            joint_law: JointLaw::PBias.code(),
            flags: msg::command::flags::ARM_ACTIVE | msg::command::flags::PREDICTED,
            ..ActuatorCommand::default()
        };
        let j = ActuatorCommandJson::from(&c);
        assert_eq!(
            (j.phase.as_str(), j.joint_law.as_str()),
            ("reach", "p_bias")
        );
        assert!(j.flags.arm_active && j.flags.predicted && !j.flags.stop);
        c.phase = 99;
        assert_eq!(ActuatorCommandJson::from(&c).phase, "unknown(99)");
        let e = TargetEstimate {
            method: Triangulation::PlanarProjection.code(),
            ..TargetEstimate::default()
        };
        assert_eq!(TargetEstimateJson::from(&e).method, "planar_projection");
    }

    #[test]
    fn frame_header_round_trips() {
        let mut h = StereoFrameHeader::mono8(9, 123_456_789, 640, 480);
        h.trace.publish_seq = 9;
        h.trace.publisher_pid = 4242;
        h.left_right_skew_ns = -17;
        let j = StereoFrameJson::from(&h);
        let back: StereoFrameJson = serde_json::from_slice(&to_bytes(&j)).unwrap();
        assert_eq!(StereoFrameHeader::from(&back), h);
    }

    #[test]
    fn blob_pairs_carry_the_skew_and_estimates_name_the_reasons() {
        let pair = BlobPair {
            trace: Trace::for_frame(3, 1_000),
            left_right_skew_ns: 15_000_000,
            ..BlobPair::default()
        };
        let j = BlobPairJson::from(&pair);
        let back: BlobPairJson = serde_json::from_slice(&to_bytes(&j)).unwrap();
        assert_eq!(BlobPair::from(&back), pair);
        use msg::estimate::flags as f;
        for (bit, name) in [
            (f::EPIPOLAR_MISMATCH, "epipolar_mismatch"),
            (f::BEYOND_RANGE, "beyond_range"),
            (f::BELOW_FLOOR, "below_floor"),
            (f::ABOVE_CEILING, "above_ceiling"),
            (f::SKEW_COMPENSATED, "skew_compensated"),
            (f::SKEW_UNCOMPENSATED, "skew_uncompensated"),
        ] {
            let e = TargetEstimate {
                flags: bit | f::SEEN_LEFT,
                ..TargetEstimate::default()
            };
            let v: serde_json::Value =
                serde_json::from_slice(&to_bytes(&TargetEstimateJson::from(&e))).unwrap();
            let flags = v["flags"].as_object().unwrap();
            let mut set: Vec<&str> = flags
                .iter()
                .filter(|(_, b)| b.as_bool() == Some(true))
                .map(|(k, _)| k.as_str())
                .collect();
            set.sort_unstable();
            let mut expected = ["seen_left", name];
            expected.sort_unstable();
            assert_eq!(set, expected, "bit {bit:#x}");
        }
    }

    #[test]
    fn schemas_name_the_fields_a_plot_uses() {
        let s = String::from_utf8(schema_bytes::<ActuatorCommandJson>()).unwrap();
        for field in ["wheel_rim_mm_s", "phase_code", "publish_seq", "capture_ns"] {
            assert!(s.contains(field), "{field} missing from {s}");
        }
        let v: serde_json::Value = serde_json::from_str(&s).unwrap();
        assert_eq!(v["type"], "object");
        assert!(!s.contains("$ref"), "subschemas are inlined: {s}");
        assert_eq!(
            v["properties"]["trace"]["properties"]["stamps"]["type"],
            "object"
        );
    }
}

/// `/operator/request`: a person's stop or resume.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct OperatorRequestJson {
    /// Trace (no frame).
    pub trace: TraceJson,
    /// `stop` or `resume`.
    pub action: String,
    /// `terminal` or `live`.
    pub source: String,
    /// The sender's number for it.
    pub request_id: u32,
    /// Monotonic time it was asked, ns.
    pub stamp_ns: u64,
}

impl From<&OperatorRequest> for OperatorRequestJson {
    fn from(r: &OperatorRequest) -> Self {
        Self {
            trace: (&r.trace).into(),
            action: code_name(OperatorAction::from_code(r.action), r.action),
            source: code_name(RequestSource::from_code(r.source), r.source),
            request_id: r.request_id,
            stamp_ns: r.stamp_ns,
        }
    }
}

/// `/config/update`: "set `key` to `value`", as asked.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct ConfigUpdateJson {
    /// Trace (no frame).
    pub trace: TraceJson,
    /// The dotted key of `controller.toml`.
    pub key: String,
    /// The value, a TOML literal.
    pub value: String,
    /// The sender's number for it.
    pub request_id: u32,
    /// Monotonic time it was asked, ns.
    pub stamp_ns: u64,
}

impl From<&ConfigUpdate> for ConfigUpdateJson {
    fn from(u: &ConfigUpdate) -> Self {
        Self {
            trace: (&u.trace).into(),
            key: u.key().to_owned(),
            value: u.value().to_owned(),
            request_id: u.request_id,
            stamp_ns: u.stamp_ns,
        }
    }
}

/// `/config/status`: what the owning process did with an update. The replay check applies
/// the accepted ones from `applied_from_frame_seq` on.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct ConfigStatusJson {
    /// Trace (no frame).
    pub trace: TraceJson,
    /// The process that decided.
    pub owner: String,
    /// The dotted key.
    pub key: String,
    /// The value, a TOML literal.
    pub value: String,
    /// Applied.
    pub accepted: bool,
    /// Why not (empty when accepted).
    pub reason: String,
    /// The first frame processed with it (0: not per frame, or refused).
    pub applied_from_frame_seq: u64,
    /// The update's number.
    pub request_id: u32,
    /// Monotonic time it was decided, ns.
    pub stamp_ns: u64,
}

impl From<&ConfigStatus> for ConfigStatusJson {
    fn from(s: &ConfigStatus) -> Self {
        Self {
            trace: (&s.trace).into(),
            owner: s.owner.as_str().to_owned(),
            key: s.key().to_owned(),
            value: s.value().to_owned(),
            accepted: s.is_accepted(),
            reason: s.reason().to_owned(),
            applied_from_frame_seq: s.applied_from_frame_seq,
            request_id: s.request_id,
            stamp_ns: s.stamp_ns,
        }
    }
}
