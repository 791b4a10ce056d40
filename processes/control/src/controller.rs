//! The [`Controller`] facade: one estimate in, one [`ActuatorCommand`] out, every control tick.

use std::time::Duration;

use momac_types::config::{ControllerConfig, RobotConfig, SequencerMode};
use momac_types::geometry::{JointAngles, StereoRig};
use momac_types::msg::command::flags as cmd;
use momac_types::msg::estimate::flags as est;
use momac_types::msg::{ActuatorCommand, JointLaw, Phase, TargetEstimate, Trace};
use nalgebra::Point3;

use crate::arm::{ArmSolver, GripShape, JointTarget, ReachError};
use crate::platform::{PlatformLaws, TrackingState, WheelSpeeds, floor_distance_mm};
use crate::reference::{ReferenceColumnModel, in_common_field_of_view, target_column_px};
use crate::sequencer::{ArmMode, Decision, Observation, PlatformMode, Sequencer};
use crate::workspace::{CooperativeShare, Measurement};

/// Joint references sent before any target was ever reached and without joint feedback: ADC
/// mid-scale. They carry no meaning (`ARM_ACTIVE` is clear until the arm tracks), they only
/// keep the field a legal reading.
pub const UNCOMMANDED_JOINT_COUNTS: [u16; 2] = [512, 512];

/// What control has concluded about the run, once it is certain
/// ([`Controller::verdict`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// The target can never be gripped: no platform position brings it into the efficient
    /// workspace (arm reach ∩ both cameras' view, fig 7.16).
    Unreachable {
        /// Why, in a few words (for the run's outcome and the log).
        why: &'static str,
    },
    /// Search turned `[search] give_up_after_turns` full turns in a row without a sighting:
    /// the target is too small or too far to see from where the robot is, or not there.
    NotFound {
        /// Search cycles turned without a sighting.
        turns: u32,
        /// Seconds since the last sighting; `None` when the target was never seen.
        since_seen_s: Option<f64>,
    },
}

/// How far outside the reachable height band a target must be seen before it counts as out
/// of it, mm: triangulation noise at a few metres must not condemn a target at the band's edge.
const HEIGHT_MARGIN_MM: f64 = 20.0;

/// The grid the reachable height band is found on, mm.
const BAND_STEP_MM: f64 = 5.0;

/// The heights of `Fm` (y, up) at which a target in the arm plane is in the efficient
/// workspace at *some* floor distance: the arm reaches it and both cameras see it. Only the
/// height decides, as the platform can bring the target to any floor distance and bearing.
/// `None` when no height is (a robot that can never grip).
pub fn reachable_height_band_mm(robot: &RobotConfig, rig: &StereoRig) -> Option<(f64, f64)> {
    let arm = ArmSolver::new(robot);
    let reach = robot.arm().reach_mm();
    let floor = -robot.mount().height_mm;
    let d2 = robot.mount().plane_offset_mm;
    let steps = |from: f64, to: f64| {
        let n = ((to - from) / BAND_STEP_MM).ceil().max(0.0) as usize;
        (0..=n).map(move |i| from + i as f64 * BAND_STEP_MM)
    };
    let mut band: Option<(f64, f64)> = None;
    for y in steps(floor, reach) {
        let seen = steps(0.0, reach).any(|x| {
            let p = Point3::new(x, y, d2);
            arm.solve(&p).is_ok() && in_common_field_of_view(rig, &p)
        });
        if seen {
            band = Some(band.map_or((y, y), |(lo, _)| (lo, y)));
        }
    }
    band
}

/// The control stage: platform laws, reference column, arm IK and the task sequencer behind
/// one `step`.
///
/// `step` is a pure function of its inputs and the controller's own state (no clock, no I/O):
/// the time is passed in, the estimate is passed in. Latency compensation is *not* done here:
/// `triangulate` filters the target's velocity, and the caller moves the estimate to the time
/// the command will act ([`crate::prediction::extrapolate`], eq 7.33–7.35) before `step`. The
/// controller uses the point it is given; the orientation law's column `C_T` is re-projected
/// from that point (eq 7.36), so a predicted point gives a predicted column.
///
/// The command's `PREDICTED` flag is set when the estimate it acted on was moved forward in
/// time (the estimate's own `PREDICTED` flag, set by [`crate::prediction::extrapolate`]).
#[derive(Debug, Clone)]
pub struct Controller {
    laws: PlatformLaws,
    reference: ReferenceColumnModel,
    rig: StereoRig,
    arm: ArmSolver,
    sequencer: Sequencer,
    share: CooperativeShare,
    mode: SequencerMode,
    joint_law: JointLaw,
    feedback_timeout: Duration,
    sequence: u32,
    /// The latest valid estimate, re-used on ticks without a new one.
    last_valid: Option<TargetEstimate>,
    /// The last reachable joint references (what the arm holds).
    held: Option<JointTarget>,
    /// Latest measured joint readings and when.
    measured: Option<(u64, [u16; 2])>,
    /// Shape and image orientation of the last valid target (wrist pitch and roll).
    grip: (GripShape, f64),
    /// The tracking laws' integrals.
    tracking: TrackingState,
    /// Rim speed of the search rotation, mm/s (`ω·b/2`).
    search_rim_mm_s: f64,
    /// The vehicle frame from the arm frame (bearings are the vehicle's).
    vehicle_from_arm: nalgebra::Isometry3<f64>,
    /// Heights (Fm y) at which some platform position puts the target in reach and view.
    height_band_mm: Option<(f64, f64)>,
    unreachable_after: Duration,
    /// A target seen out of the height band: `(since, last)` measurement instants and why.
    out_of_band: Option<(u64, u64, &'static str)>,
    verdict: Option<Verdict>,
    /// `[search] give_up_after_turns`.
    give_up_after_turns: Option<u32>,
}

/// What one valid estimate says, worked out once per tick.
struct Seen {
    estimate: TargetEstimate,
    target_arm_mm: Point3<f64>,
    target_column_px: Option<f64>,
    reference_column_px: Option<f64>,
    floor_distance_mm: f64,
    solution: Result<JointTarget, ReachError>,
    in_fov: bool,
}

impl Controller {
    /// A controller for `robot` seen through `rig`, with the laws of `cfg`.
    ///
    /// Both configurations are valid by construction (loaded, or set through their checked
    /// setters), and a fixed reference column was checked against the rig when the files were
    /// loaded together, so nothing is checked again here. No I/O.
    pub fn new(robot: &RobotConfig, rig: &StereoRig, cfg: &ControllerConfig) -> Self {
        let p = &cfg.platform;
        let s = &cfg.sequencer;
        Self {
            laws: PlatformLaws::new(p),
            reference: ReferenceColumnModel::new(
                p.reference_column(),
                robot.mount().plane_offset_mm,
                rig,
            ),
            rig: rig.clone(),
            arm: ArmSolver::new(robot),
            give_up_after_turns: cfg.search.give_up_after_turns(),
            sequencer: Sequencer::new(s, &cfg.search),
            share: CooperativeShare::new(s.workspace_limit_mm(), p.max_speed_mm_s()),
            mode: s.mode(),
            joint_law: cfg.joints.law,
            feedback_timeout: s.lost_timeout(),
            sequence: 0,
            last_valid: None,
            held: None,
            measured: None,
            grip: (GripShape::Compact, 0.0),
            tracking: TrackingState::default(),
            search_rim_mm_s: 0.5 * cfg.search.turn_rate_rad_s() * robot.drive().track_width_mm,
            vehicle_from_arm: robot.mount().vehicle_from_arm(),
            height_band_mm: reachable_height_band_mm(robot, rig),
            unreachable_after: s.unreachable_after(),
            out_of_band: None,
            verdict: None,
        }
    }

    /// Runs on with `cfg` (a change made while running), from the next step: the platform
    /// laws' gains and widths (the tracking integrals kept), the sequencer's tolerances and
    /// timeouts (its phase kept), and the cooperative share's speed limit — the keys
    /// [`tunable`](momac_types::config::tunable) gives control. The robot, the rig, the mode,
    /// the reference column, the search and the joint laws stay as built.
    pub fn retune(&mut self, cfg: &ControllerConfig) {
        let s = &cfg.sequencer;
        self.laws = PlatformLaws::new(&cfg.platform);
        self.sequencer.set_config(s);
        self.share.set_max_speed_mm_s(cfg.platform.max_speed_mm_s());
        self.feedback_timeout = s.lost_timeout();
        self.unreachable_after = s.unreachable_after();
    }

    /// What control has concluded about the run: `Some` once it is certain the target can
    /// never be gripped — seen steadily for `sequencer.unreachable_after_ms` at a height no
    /// platform position brings into reach and view ([`reachable_height_band_mm`]). Pure: it
    /// reads what [`Controller::step`] saw; once given, it stays.
    pub fn verdict(&self) -> Option<Verdict> {
        self.verdict
    }

    /// Weighs a tick without a sighting for the verdict: so many search turns in a row find
    /// nothing.
    fn judge_search(&mut self, now_ns: u64) {
        let (Some(turns), None) = (self.give_up_after_turns, self.verdict) else {
            return;
        };
        if self.sequencer.search_cycles(now_ns) >= turns {
            let since_seen_s = self
                .sequencer
                .last_seen_ns()
                .map(|t| now_ns.saturating_sub(t) as f64 * 1e-9);
            self.verdict = Some(Verdict::NotFound {
                turns,
                since_seen_s,
            });
        }
    }

    /// Weighs one fresh sighting for the verdict.
    fn judge(&mut self, seen: &Seen) {
        if self.verdict.is_some() {
            return;
        }
        let t = seen.estimate.measured_ns();
        let y = seen.target_arm_mm.y;
        let why = match self.height_band_mm {
            None => Some("no height is both in the arm's reach and in both cameras' view"),
            Some((_, hi)) if y > hi + HEIGHT_MARGIN_MM => {
                Some("above the highest point the arm reaches in both cameras' view")
            }
            Some((lo, _)) if y < lo - HEIGHT_MARGIN_MM => {
                Some("below the lowest point the arm reaches in both cameras' view")
            }
            _ => None,
        };
        let Some(why) = why else {
            self.out_of_band = None;
            return;
        };
        let gap_ok =
            |last: u64| u128::from(t.saturating_sub(last)) <= self.feedback_timeout.as_nanos();
        let since = match self.out_of_band {
            Some((since, last, w)) if w == why && gap_ok(last) => since,
            _ => t,
        };
        self.out_of_band = Some((since, t, why));
        if u128::from(t.saturating_sub(since)) >= self.unreachable_after.as_nanos() {
            self.verdict = Some(Verdict::Unreachable { why });
        }
    }

    /// The target's bearing from the vehicle's heading (rad, positive left) and its rate
    /// (rad/s, 0 without a velocity).
    fn bearing(&self, e: &TargetEstimate, p_arm: &Point3<f64>) -> (f64, f64) {
        let p = self.vehicle_from_arm * p_arm;
        let bearing = p.y.atan2(p.x);
        let r2 = p.x * p.x + p.y * p.y;
        let rate = if e.has(est::VELOCITY_VALID) && r2 > 1.0 {
            let v = self.vehicle_from_arm * nalgebra::Vector3::from(e.velocity_arm_mm_s);
            (p.x * v.y - p.y * v.x) / r2
        } else {
            0.0
        };
        let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
        (finite(bearing), finite(rate))
    }

    /// The sequencer's current phase.
    pub fn phase(&self) -> Phase {
        self.sequencer.phase()
    }

    /// The sequence number of the last command made (0 before the first).
    pub fn sequence(&self) -> u32 {
        self.sequence
    }

    /// Feeds the measured joint positions (potentiometer counts of link 1 and link 2, from
    /// `robot/telemetry`), read at `now_ns`. Optional: with them the grip dwell waits for the
    /// *measured* wrist to be on the target; without them (or when they are older than
    /// `lost_timeout`) it uses the commanded wrist, which is on the target as soon as it is
    /// commanded, so the dwell then only checks that the target stayed reachable and aligned.
    pub fn observe_joints(&mut self, now_ns: u64, counts: [u16; 2]) {
        self.measured = Some((now_ns, counts));
    }

    fn fresh_measured(&self, now_ns: u64) -> Option<[u16; 2]> {
        let (t, c) = self.measured?;
        (u128::from(now_ns.saturating_sub(t)) <= self.feedback_timeout.as_nanos()).then_some(c)
    }

    /// `triangulate` decided it ([`SegmentConfig::is_elongated`]); the flag is the answer.
    ///
    /// [`SegmentConfig::is_elongated`]: momac_types::config::SegmentConfig::is_elongated
    fn shape_of(e: &TargetEstimate) -> GripShape {
        if e.has(est::ELONGATED) {
            GripShape::Elongated
        } else {
            GripShape::Compact
        }
    }

    fn see(&self, e: &TargetEstimate) -> Seen {
        let p = Point3::from(e.point_arm_mm);
        let centroid = Some(e.left_centroid_px[0]).filter(|u| u.is_finite());
        Seen {
            estimate: *e,
            target_arm_mm: p,
            target_column_px: target_column_px(&self.rig, &p).or(centroid),
            reference_column_px: self.reference.column_px(&p),
            floor_distance_mm: floor_distance_mm(&p),
            solution: self.arm.solve(&p),
            in_fov: in_common_field_of_view(&self.rig, &p),
        }
    }

    fn observation(&self, now_ns: u64, seen: &Seen) -> Observation {
        let (bearing_rad, bearing_rate_rad_s) = self.bearing(&seen.estimate, &seen.target_arm_mm);
        let wrist = match self.fresh_measured(now_ns) {
            Some(counts) => Some(self.arm.wrist_from_counts(counts)),
            None => seen
                .solution
                .as_ref()
                .ok()
                .map(|j| self.arm.wrist_from_counts(j.counts)),
        };
        Observation {
            measured_ns: seen.estimate.measured_ns(),
            column_error_px: seen
                .target_column_px
                .zip(seen.reference_column_px)
                .map(|(t, r)| t - r),
            floor_distance_mm: seen.floor_distance_mm,
            in_workspace: seen.solution.is_ok() && seen.in_fov,
            wrist_error_mm: wrist.map(|w| (w - seen.target_arm_mm).norm()),
            bearing_rad,
            bearing_rate_rad_s,
        }
    }

    /// One control tick at `now_ns` (monotonic ns) with the latest estimate, if any (already
    /// predicted to the time the command acts).
    ///
    /// `None` means no new estimate this tick: the last valid one is used until it is older
    /// than `lost_timeout`. An estimate without `VALID` means the target is not seen: `Lost`
    /// at once (stop the platform, hold the arm), never driving blind. The command's trace is
    /// the estimate's (the caller stamps `Stage::Control`); `sequence` counts calls from 1.
    pub fn step(&mut self, now_ns: u64, estimate: Option<&TargetEstimate>) -> ActuatorCommand {
        self.sequence = self.sequence.wrapping_add(1).max(1);
        let valid =
            |e: &&TargetEstimate| e.is_valid() && e.point_arm_mm.iter().all(|c| c.is_finite());
        let (current, trace) = match estimate {
            Some(e) if valid(&e) => {
                self.last_valid = Some(*e);
                (Some(*e), e.trace)
            }
            Some(e) => {
                self.last_valid = None;
                (None, e.trace)
            }
            None => (
                self.last_valid,
                self.last_valid.map(|e| e.trace).unwrap_or_default(),
            ),
        };
        let seen = current.map(|e| self.see(&e));
        let obs = seen.as_ref().map(|s| self.observation(now_ns, s));
        let decision = self
            .sequencer
            .step(now_ns, obs.as_ref(), self.laws.stop_distance_mm());
        // A command made without a (fresh) target derives from no frame, unless it answers an
        // estimate that said "not seen".
        let trace = if decision.target_lost && estimate.is_none() {
            Trace::default()
        } else {
            trace
        };
        let seen = seen.filter(|_| !decision.target_lost);
        if let Some(seen) = &seen {
            self.judge(seen);
        } else {
            self.judge_search(now_ns);
        }
        self.command(now_ns, trace, &decision, seen.as_ref())
    }

    fn wheels(&mut self, now_ns: u64, decision: &Decision, seen: Option<&Seen>) -> WheelSpeeds {
        let rotate =
            |d: momac_types::config::TurnDirection, rim: f64| WheelSpeeds::mix(0.0, d.sign() * rim);
        let Some(seen) = seen else {
            self.share.reset();
            self.tracking.reset();
            let wheels = match decision.platform {
                PlatformMode::Rotate(d) => rotate(d, self.search_rim_mm_s),
                _ => WheelSpeeds::STOPPED,
            };
            self.share.record_command(now_ns, 0.0);
            return wheels;
        };
        self.tracking
            .observe_distance(seen.estimate.measured_ns(), seen.floor_distance_mm);
        let columns = seen.target_column_px.zip(seen.reference_column_px);
        let laws = self.laws;
        let turn = |tracking: &mut TrackingState| match columns {
            Some((t, r)) => laws.turn_tracking_mm_s(tracking, now_ns, t, r),
            None => 0.0,
        };
        // The share follows every new measurement, whatever the phase, so that it has a
        // previous one to difference against the moment cooperative Reach begins.
        let shared = if self.mode == SequencerMode::Cooperative {
            let e = &seen.estimate;
            self.share.update(&Measurement {
                key: (e.trace.frame_seq, e.measured_ns()),
                time_ns: e.measured_ns(),
                target_arm_mm: seen.target_arm_mm,
            })
        } else {
            0.0
        };
        let mut tracking = self.tracking;
        let wheels = match decision.platform {
            PlatformMode::Stopped => {
                tracking.reset();
                WheelSpeeds::STOPPED
            }
            PlatformMode::Rotate(d) => {
                tracking.reset();
                rotate(d, self.search_rim_mm_s)
            }
            PlatformMode::Approach => {
                let dw = turn(&mut tracking);
                let v = laws.forward_approach_mm_s(&mut tracking, now_ns, seen.floor_distance_mm);
                WheelSpeeds::mix(v, dw)
            }
            PlatformMode::Track => {
                let dw = turn(&mut tracking);
                let v = laws.forward_tracking_mm_s(&mut tracking, now_ns, seen.floor_distance_mm);
                WheelSpeeds::mix(v, dw)
            }
            PlatformMode::Share => {
                let dw = turn(&mut tracking);
                WheelSpeeds::mix(shared, dw)
            }
        };
        self.tracking = tracking;
        self.share
            .record_command(now_ns, 0.5 * (wheels.left_mm_s + wheels.right_mm_s));
        wheels
    }

    fn command(
        &mut self,
        now_ns: u64,
        trace: Trace,
        decision: &Decision,
        seen: Option<&Seen>,
    ) -> ActuatorCommand {
        let mut flags = 0;
        let wheels = self.wheels(now_ns, decision, seen);

        if let Some(seen) = seen {
            let e = &seen.estimate;
            self.grip = (Self::shape_of(e), e.orientation_rad);
            if e.has(est::PREDICTED) {
                flags |= cmd::PREDICTED;
            }
            if seen.solution.is_err() {
                flags |= cmd::OUT_OF_REACH;
            }
            if decision.arm == ArmMode::Track
                && let Ok(j) = seen.solution
            {
                self.held = Some(j);
            }
        }
        let arm_active = match decision.arm {
            ArmMode::Track => true,
            ArmMode::Hold => decision.phase == Phase::Gripped,
        };
        if arm_active && self.held.is_some() {
            flags |= cmd::ARM_ACTIVE;
        }
        if decision.target_lost {
            flags |= cmd::TARGET_LOST;
            // Stop, unless turning in place to look for the target (Stop would zero the
            // wheels) or holding a grip.
            let rotating = matches!(decision.platform, PlatformMode::Rotate(_));
            if decision.phase != Phase::Gripped && !rotating {
                flags |= cmd::STOP;
            }
        }

        let counts = self
            .held
            .map(|j| j.counts)
            .or_else(|| self.fresh_measured(now_ns))
            .unwrap_or(UNCOMMANDED_JOINT_COUNTS);
        let angles: JointAngles = self.arm.angles_from_counts(counts);
        let (shape, orientation) = self.grip;
        ActuatorCommand {
            trace,
            sequence: self.sequence,
            flags,
            wheel_rim_mm_s: wheels.as_array(),
            joint_ref_counts: counts,
            servo_pulse_us: self.arm.servo_pulses_us(
                angles,
                shape,
                orientation,
                decision.fingers_closed,
            ),
            joint_law: self.joint_law.code(),
            phase: decision.phase.code(),
            reserved: [0; 4],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::config::{SearchConfig, SequencerConfig};
    use momac_types::msg::{Predictor, Stage};

    const MS: u64 = 1_000_000;

    fn controller(mode: SequencerMode) -> Controller {
        let cfg = ControllerConfig {
            sequencer: SequencerConfig::default()
                .with_mode(mode)
                .with_close_time(Duration::from_millis(500))
                .unwrap(),
            ..ControllerConfig::default()
        };
        Controller::new(&RobotConfig::default(), &StereoRig::thesis(), &cfg)
    }

    /// A noiseless, unpredicted estimate of a target at `p` (in `Fm`), captured at `t_ms`.
    fn estimate(frame: u64, t_ms: u64, p: [f64; 3]) -> TargetEstimate {
        let rig = StereoRig::thesis();
        let p_left = rig.arm_to_left(&Point3::from(p));
        let px = rig.left.project(&p_left).unwrap();
        let mut trace = Trace::for_frame(frame, t_ms * MS);
        trace.stamp(Stage::Triangulate, t_ms * MS + 20 * MS);
        TargetEstimate {
            trace,
            flags: est::VALID | est::SEEN_LEFT | est::SEEN_RIGHT,
            point_left_mm: p_left.coords.into(),
            point_arm_mm: p,
            left_centroid_px: [px.u, px.v],
            elongation: 1.0,
            ..TargetEstimate::default()
        }
    }

    fn not_seen(frame: u64, t_ms: u64) -> TargetEstimate {
        TargetEstimate {
            trace: Trace::for_frame(frame, t_ms * MS),
            ..TargetEstimate::default()
        }
    }

    #[test]
    fn search_without_a_target_rotates_and_numbers_the_commands() {
        let mut c = controller(SequencerMode::Sequential);
        // The default: left at 20°/s, rim speeds ±ω·b/2 on the 320 mm track.
        let rim = 0.5 * 20f64.to_radians() * 320.0;
        for k in 1..=3 {
            let out = c.step(k * 60 * MS, None);
            assert_eq!(out.sequence, k as u32);
            assert_eq!(out.phase(), Some(Phase::Search));
            let [l, r] = out.wheel_rim_mm_s;
            assert!((l + rim).abs() < 1e-9 && (r - rim).abs() < 1e-9, "{l} {r}");
            assert!(!out.has(cmd::STOP), "Stop would zero the wheels");
            assert!(out.has(cmd::TARGET_LOST) && !out.has(cmd::ARM_ACTIVE));
            assert_eq!(out.trace, Trace::default());
            assert_eq!(out.joint_law(), Some(JointLaw::PBias));
            assert_eq!(out.servo_pulse_us[2], 1000, "fingers open");
        }
    }

    /// The shipped controller.toml with `key = value` applied as a running control would.
    fn tuned(key: &str, value: &str) -> ControllerConfig {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let paths = momac_types::config::ConfigPaths::in_dir(&dir);
        let config = momac_types::config::Config::load(&paths).unwrap();
        let text = std::fs::read_to_string(&paths.controller).unwrap();
        momac_types::config::tunable::apply_update(&config, &text, key, value)
            .unwrap()
            .1
    }

    #[test]
    fn retuning_changes_the_laws_from_the_next_step_and_keeps_the_phase() {
        let mut c = Controller::new(
            &RobotConfig::default(),
            &StereoRig::thesis(),
            &ControllerConfig::default(),
        );
        let far = [1300.0, -100.0, 250.0];
        let speed = |out: &ActuatorCommand| 0.5 * (out.wheel_rim_mm_s[0] + out.wheel_rim_mm_s[1]);
        let out = c.step(10 * MS, Some(&estimate(1, 0, far)));
        assert_eq!(out.phase(), Some(Phase::Approach));
        assert!((speed(&out) - 100.0).abs() < 1e-9, "w_max of the file");

        c.retune(&tuned("platform.max_speed_mm_s", "150"));
        let out = c.step(60 * MS, Some(&estimate(2, 50, far)));
        assert_eq!(out.phase(), Some(Phase::Approach), "the phase is kept");
        assert!((speed(&out) - 150.0).abs() < 1e-9, "{}", speed(&out));
        // A sequencer timeout: the same silence is "lost" under a shorter one.
        let mut short = c.clone();
        short.retune(&tuned("sequencer.lost_timeout_ms", "100.0"));
        assert_eq!(c.step(260 * MS, None).phase(), Some(Phase::Approach));
        assert_eq!(short.step(260 * MS, None).phase(), Some(Phase::Lost));
    }

    #[test]
    fn approach_turns_toward_and_drives_to_a_far_target() {
        let mut c = controller(SequencerMode::Sequential);
        let e = estimate(1, 0, [1300.0, -100.0, 250.0]); // far, to the right
        let out = c.step(10 * MS, Some(&e));
        assert_eq!(out.phase(), Some(Phase::Approach));
        assert_eq!(out.trace, e.trace);
        let [l, r] = out.wheel_rim_mm_s;
        assert!(l > r, "turns right toward the target: {l} {r}");
        assert!(
            (0.5 * (l + r) - 100.0).abs() < 1e-9,
            "saturated forward speed"
        );
        assert!(out.has(cmd::OUT_OF_REACH) && !out.has(cmd::ARM_ACTIVE) && !out.has(cmd::STOP));
        assert!(!out.has(cmd::PREDICTED));
    }

    #[test]
    fn sequential_reach_tracks_the_target_and_grips_after_the_dwell() {
        let mut c = controller(SequencerMode::Sequential);
        let p = [480.0, -100.0, 0.0]; // in the arm plane, inside d_r and reach
        let mut t = 0;
        let out = c.step(t * MS, Some(&estimate(1, t, p)));
        assert_eq!(out.phase(), Some(Phase::Reach));
        // 20 mm inside d_r: backs off slowly (the linear law both ways while the arm works),
        // no turn (in line).
        let [l, r] = out.wheel_rim_mm_s;
        assert!((l + 12.5).abs() < 1e-9 && (l - r).abs() < 1e-9, "{l} {r}");
        assert!(out.has(cmd::ARM_ACTIVE) && !out.has(cmd::OUT_OF_REACH));
        let arm = ArmSolver::new(&RobotConfig::default());
        let wrist = arm.wrist_from_counts(out.joint_ref_counts);
        assert!((wrist - Point3::from(p)).norm() < 3.0);
        // Fresh frames every 60 ms: Grip at 500 ms, Gripped 500 ms later.
        let mut phases = vec![];
        while t < 1200 {
            t += 60;
            let out = c.step(t * MS, Some(&estimate(t / 60 + 1, t, p)));
            // The robot of this test does not move: the distance integral backs it off ever
            // faster, straight.
            let [l, r] = out.wheel_rim_mm_s;
            if out.phase() == Some(Phase::Gripped) {
                assert_eq!([l, r], [0.0, 0.0]);
            } else {
                assert!(l < 0.0 && (l - r).abs() < 1e-9, "{l} {r}");
            }
            phases.push((t, out.phase().unwrap(), out.servo_pulse_us[2]));
        }
        let first = |ph| phases.iter().find(|x| x.1 == ph).map(|x| (x.0, x.2));
        assert_eq!(first(Phase::Grip), Some((540, 2000)));
        assert_eq!(first(Phase::Gripped), Some((1080, 2000)));
    }

    #[test]
    fn measured_joints_delay_the_grip_until_the_wrist_arrives() {
        let mut c = controller(SequencerMode::Sequential);
        let p = [480.0, -100.0, 0.0];
        let arm = ArmSolver::new(&RobotConfig::default());
        let far = arm.solve(&Point3::new(200.0, 200.0, 0.0)).unwrap().counts;
        let mut t = 0;
        let out = c.step(0, Some(&estimate(1, 0, p)));
        let goal = out.joint_ref_counts;
        // The arm is still elsewhere for a second.
        while t < 1000 {
            t += 60;
            c.observe_joints(t * MS, far);
            assert_eq!(
                c.step(t * MS, Some(&estimate(t, t, p))).phase(),
                Some(Phase::Reach)
            );
        }
        // It arrives; the dwell starts now.
        let arrived = t;
        while c.phase() == Phase::Reach {
            t += 60;
            c.observe_joints(t * MS, goal);
            c.step(t * MS, Some(&estimate(t, t, p)));
        }
        assert!(t - arrived >= 500, "{arrived} → {t}");
        assert_eq!(c.phase(), Phase::Grip);
    }

    #[test]
    fn lost_target_stops_wheels_exactly_and_holds_the_arm_then_recovers() {
        let mut c = controller(SequencerMode::Sequential);
        let p = [700.0, -100.0, 60.0];
        let out = c.step(0, Some(&estimate(1, 0, p)));
        assert_eq!(out.phase(), Some(Phase::Approach));
        assert!(out.wheel_rim_mm_s.iter().all(|w| w.abs() > 1.0));
        let held = out.joint_ref_counts;
        // The next frame does not see it.
        let out = c.step(60 * MS, Some(&not_seen(2, 60)));
        assert_eq!(out.phase(), Some(Phase::Lost));
        assert_eq!(out.wheel_rim_mm_s, [0.0, 0.0]);
        assert!(out.has(cmd::STOP) && out.has(cmd::TARGET_LOST) && !out.has(cmd::ARM_ACTIVE));
        assert_eq!(out.joint_ref_counts, held);
        assert_eq!(out.trace.frame_seq, 2, "answers the frame that lost it");
        // No new estimate: still lost, the invalid one is not forgotten into a valid one.
        let out = c.step(120 * MS, None);
        assert_eq!(
            (out.phase(), out.wheel_rim_mm_s),
            (Some(Phase::Lost), [0.0, 0.0])
        );
        // Seen again: Approach resumes and drives.
        let out = c.step(180 * MS, Some(&estimate(3, 180, p)));
        assert_eq!(out.phase(), Some(Phase::Approach));
        assert!(!out.has(cmd::STOP) && out.wheel_rim_mm_s.iter().all(|w| w.abs() > 1.0));
    }

    #[test]
    fn a_stale_estimate_times_out() {
        let mut c = controller(SequencerMode::Sequential);
        let e = estimate(1, 0, [900.0, -100.0, 0.0]);
        let out = c.step(0, Some(&e));
        assert_eq!(out.phase(), Some(Phase::Approach));
        // Ticks without a new estimate keep acting on it until lost_timeout (600 ms).
        let out = c.step(540 * MS, None);
        assert_eq!(out.phase(), Some(Phase::Approach));
        assert_eq!(out.trace, e.trace);
        // Lost, and lost_timeout after the sighting: it turns in place toward the target's
        // bearing (straight ahead, so either way).
        let out = c.step(600 * MS, None);
        assert_eq!(out.phase(), Some(Phase::Lost));
        let [l, r] = out.wheel_rim_mm_s;
        assert!(l.abs() > 50.0 && (l + r).abs() < 1e-9, "{l} {r}");
        assert!(!out.has(cmd::STOP));
        assert_eq!(out.trace, Trace::default());
    }

    #[test]
    fn out_of_reach_is_flagged_and_the_arm_keeps_the_last_reachable_pose() {
        let mut c = controller(SequencerMode::Cooperative);
        let p = [480.0, -100.0, 0.0];
        let out = c.step(0, Some(&estimate(1, 0, p)));
        assert_eq!(out.phase(), Some(Phase::Reach));
        let reached = out.joint_ref_counts;
        // The next frame puts the target beyond reach: back to Approach, refs held.
        let out = c.step(180 * MS, Some(&estimate(2, 180, [900.0, -100.0, 0.0])));
        assert!(out.has(cmd::OUT_OF_REACH));
        assert_eq!(out.phase(), Some(Phase::Approach));
        assert_eq!(out.joint_ref_counts, reached);
        assert!(out.wheel_rim_mm_s.iter().all(|w| w.is_finite()));
    }

    #[test]
    fn cooperative_platform_speed_is_the_one_minus_alpha_share() {
        let mut c = controller(SequencerMode::Cooperative);
        let p1 = [480.0, -100.0, 0.0];
        let out = c.step(0, Some(&estimate(1, 0, p1)));
        assert_eq!(out.phase(), Some(Phase::Reach));
        assert_eq!(out.wheel_rim_mm_s, [0.0, 0.0], "nothing to share yet");
        // The target moves 9 mm away in 180 ms; the platform stood still meanwhile.
        let p2 = [489.0, -100.0, 0.0];
        let out = c.step(180 * MS, Some(&estimate(2, 180, p2)));
        let x1 = 480f64.hypot(100.0);
        let x2 = 489f64.hypot(100.0);
        let alpha = crate::workspace::workspace_alpha(x2, 600.0);
        let v = (1.0 - alpha) * (x2 - x1) / 0.18;
        let [l, r] = out.wheel_rim_mm_s;
        assert!((0.5 * (l + r) - v).abs() < 1e-9, "{l} {r} vs {v}");
        assert!(v > 40.0 && (l - r).abs() < 1e-6, "forward, no turn");
        assert_eq!(out.phase(), Some(Phase::Reach));
        assert!(out.has(cmd::ARM_ACTIVE));
        // Held on the next tick without a new frame.
        let out = c.step(240 * MS, None);
        assert!((0.5 * (out.wheel_rim_mm_s[0] + out.wheel_rim_mm_s[1]) - v).abs() < 1e-9);
    }

    #[test]
    fn elongated_target_is_gripped_vertically() {
        let arm = ArmSolver::new(&RobotConfig::default());
        let p = [480.0, -100.0, 0.0];
        let q = arm.solve(&Point3::from(p)).unwrap();
        let q = arm.angles_from_counts(q.counts);
        let mut c = controller(SequencerMode::Sequential);
        let mut e = estimate(1, 0, p);
        e.flags |= est::ELONGATED;
        e.elongation = 3.0;
        e.orientation_rad = 0.25;
        let out = c.step(0, Some(&e));
        let servo = RobotConfig::default().pitch_servo();
        assert_eq!(
            out.servo_pulse_us[0],
            servo.pulse_us(-std::f64::consts::FRAC_PI_2 - q.theta1_rad - q.theta2_rad)
        );
        assert_eq!(
            out.servo_pulse_us[1],
            RobotConfig::default().roll_servo().pulse_us(0.25)
        );
        let mut c = controller(SequencerMode::Sequential);
        let out = c.step(0, Some(&estimate(1, 0, p)));
        assert_eq!(
            out.servo_pulse_us[0],
            servo.pulse_us(-q.theta1_rad - q.theta2_rad)
        );
        assert_eq!(out.servo_pulse_us[1], 1500);
    }

    #[test]
    fn predicted_estimates_are_flagged() {
        let mut c = controller(SequencerMode::Sequential);
        let mut e = estimate(1, 10, [900.0, -100.0, 0.0]);
        e.flags |= est::VELOCITY_VALID;
        e.predictor = Predictor::Linear.code();
        // A velocity alone is not a prediction: only an estimate moved forward is.
        assert!(!c.step(30 * MS, Some(&e)).has(cmd::PREDICTED));
        let moved = crate::prediction::extrapolate(
            &e,
            &StereoRig::thesis(),
            50 * MS,
            std::time::Duration::from_secs(1),
        );
        assert!(moved.has(est::PREDICTED) && moved.predicted_to_ns == 50 * MS);
        assert!(c.step(60 * MS, Some(&moved)).has(cmd::PREDICTED));
    }

    #[test]
    fn nonsense_estimates_never_produce_nan() {
        let mut c = controller(SequencerMode::Cooperative);
        for (k, p) in [
            [f64::NAN, 0.0, 0.0],
            [1e12, -1e12, 3.0],
            [-500.0, 0.0, 0.0],
            [83.0, 0.0, 0.0],
        ]
        .into_iter()
        .enumerate()
        {
            let mut e = estimate(1, 0, [500.0, -100.0, 0.0]);
            e.point_arm_mm = p;
            e.left_centroid_px = [f64::NAN, f64::NAN];
            let out = c.step(k as u64 * 60 * MS, Some(&e));
            assert!(
                out.wheel_rim_mm_s.iter().all(|w| w.is_finite()),
                "{p:?}: {out:?}"
            );
            assert!(out.servo_pulse_us.iter().all(|s| (1000..=2000).contains(s)));
        }
    }

    /// SPEC §1: at the stopping distance the LED must be about 40–310 mm above the floor to be
    /// reachable and seen (a pinhole estimate; the lens's barrel distortion moves the edges
    /// by some 10–20 mm); the 150 mm stand of the scenarios is well inside.
    #[test]
    fn the_reachable_height_band_holds_the_spec_band() {
        let robot = RobotConfig::default();
        let (lo, hi) = reachable_height_band_mm(&robot, &StereoRig::thesis()).unwrap();
        let floor = robot.mount().height_mm;
        println!(
            "reachable: {:.0}–{:.0} mm above the floor",
            lo + floor,
            hi + floor
        );
        assert!((lo + floor - 40.0).abs() < 25.0, "{lo}");
        assert!((hi + floor - 310.0).abs() < 40.0, "{hi}");
        assert!(lo + floor < 100.0 && hi + floor > 200.0);
        // An arm too short for anything the cameras see: no band.
        let tiny = robot
            .with_arm(momac_types::geometry::ArmGeometry {
                l1_mm: 40.0,
                l2_mm: 30.0,
            })
            .unwrap();
        assert_eq!(reachable_height_band_mm(&tiny, &StereoRig::thesis()), None);
    }

    /// Sightings of a target `height_mm` above the floor at `distance_mm`, 30 fps from `t0`
    /// for `for_ms`; the verdict after each.
    fn watch(
        c: &mut Controller,
        t0_ms: u64,
        for_ms: u64,
        distance_mm: f64,
        height_mm: f64,
    ) -> Vec<(u64, Option<Verdict>)> {
        let y = height_mm - RobotConfig::default().mount().height_mm;
        (0..for_ms / 33)
            .map(|k| {
                let t = t0_ms + k * 33;
                c.step(
                    t * MS,
                    Some(&estimate(t / 33 + 1, t, [distance_mm, y, 0.0])),
                );
                (t, c.verdict())
            })
            .collect()
    }

    proptest::proptest! {
        /// A target seen steadily out of the band is unreachable once `unreachable_after_ms`
        /// (3 s) has passed, not before; one inside the band never is.
        #[test]
        fn the_verdict_comes_after_steady_sightings_out_of_the_band(
            high in proptest::bool::ANY,
            distance_mm in 900.0f64..3500.0,
            height_mm in 0.0f64..300.0,
            t0_ms in 0u64..100_000,
        ) {
            let mut c = controller(SequencerMode::Sequential);
            let robot = RobotConfig::default();
            let (lo, hi) = reachable_height_band_mm(&robot, &StereoRig::thesis()).unwrap();
            let floor = robot.mount().height_mm;
            let out = if high { hi + floor + 30.0 + height_mm } else { lo + floor - 30.0 - height_mm * 0.5 };
            for (t, v) in watch(&mut c, t0_ms, 4000, distance_mm, out) {
                if t < t0_ms + 3000 {
                    proptest::prop_assert_eq!(v, None, "at {} ms", t - t0_ms);
                } else {
                    let Some(Verdict::Unreachable { why }) = v else {
                        return Err(proptest::test_runner::TestCaseError::fail(format!("no verdict at {} ms", t - t0_ms)));
                    };
                    proptest::prop_assert!(why.contains(if high { "above" } else { "below" }), "{}", why);
                }
            }
            let mut c = controller(SequencerMode::Sequential);
            let inside = lo + floor + (hi - lo) * height_mm / 300.0;
            for (_, v) in watch(&mut c, t0_ms, 5000, distance_mm, inside) {
                proptest::prop_assert_eq!(v, None);
            }
        }
    }

    /// With `[search] give_up_after_turns`, so many search cycles without a sighting are a
    /// verdict: "never seen" before any sighting, "lost" after one; a sighting in between
    /// restarts the count.
    #[test]
    fn search_gives_up_after_its_turns() {
        let search = SearchConfig::default()
            .with_turn_rate_deg_s(90.0)
            .unwrap()
            .with_pause(Duration::from_millis(1000))
            .unwrap()
            .with_give_up_after_turns(2)
            .unwrap();
        let cfg = ControllerConfig {
            search,
            ..ControllerConfig::default()
        };
        let mut c = Controller::new(&RobotConfig::default(), &StereoRig::thesis(), &cfg);
        // A cycle is a 4 s turn and a 1 s pause: two are 10 s from the first tick.
        let tick = |c: &mut Controller, t_ms: u64| {
            c.step(t_ms * MS, None);
            c.verdict()
        };
        assert_eq!(tick(&mut c, 0), None);
        assert_eq!(tick(&mut c, 9_900), None);
        assert_eq!(
            tick(&mut c, 10_000),
            Some(Verdict::NotFound {
                turns: 2,
                since_seen_s: None
            })
        );

        let mut c = Controller::new(&RobotConfig::default(), &StereoRig::thesis(), &cfg);
        c.step(0, None);
        // Seen at 6 s (mid-search): the count restarts once it is lost and searched for again.
        c.step(6_000 * MS, Some(&estimate(1, 6_000, [1500.0, -100.0, 0.0])));
        let mut t_ms = 6_060;
        while c.verdict().is_none() && t_ms < 60_000 {
            c.step(t_ms * MS, None);
            t_ms += 60;
        }
        match c.verdict() {
            Some(Verdict::NotFound {
                turns: 2,
                since_seen_s: Some(s),
            }) => assert!(s > 10.0 && s < 20.0, "{s}"),
            other => panic!("{other:?} at {t_ms} ms"),
        }
        assert!(t_ms > 16_000, "the sighting restarted the count: {t_ms}");

        // 0 turns: search until the run ends.
        let cfg = ControllerConfig {
            search: search.with_give_up_after_turns(0).unwrap(),
            ..ControllerConfig::default()
        };
        let mut c = Controller::new(&RobotConfig::default(), &StereoRig::thesis(), &cfg);
        assert_eq!(tick(&mut c, 0), None);
        assert_eq!(tick(&mut c, 600_000), None);
    }

    #[test]
    fn a_gap_in_the_sightings_restarts_the_verdicts_clock() {
        let mut c = controller(SequencerMode::Sequential);
        assert!(
            watch(&mut c, 0, 2000, 2500.0, 900.0)
                .iter()
                .all(|(_, v)| v.is_none())
        );
        // Out of sight for a second (longer than lost_timeout).
        c.step(2500 * MS, None);
        assert!(
            watch(&mut c, 3000, 2900, 2500.0, 900.0)
                .iter()
                .all(|(_, v)| v.is_none())
        );
        let v = watch(&mut c, 5900, 300, 2500.0, 900.0);
        assert!(v.last().unwrap().1.is_some(), "{v:?}");
        // Once given it stays, whatever is seen next.
        assert!(
            watch(&mut c, 6300, 500, 600.0, 150.0)
                .iter()
                .all(|(_, v)| v.is_some())
        );
    }

    proptest::proptest! {
        /// Seen at a bearing, then lost: after lost_timeout the platform turns in place toward
        /// where the target was.
        #[test]
        fn a_lost_target_is_looked_for_on_its_side(
            lateral_mm in 50.0f64..600.0,
            left in proptest::bool::ANY,
            distance_mm in 700.0f64..2500.0,
        ) {
            let mut c = controller(SequencerMode::Sequential);
            let z = if left { -lateral_mm } else { lateral_mm }; // Fm z is to the right
            c.step(0, Some(&estimate(1, 0, [distance_mm, -100.0, z])));
            c.step(30 * MS, Some(&not_seen(2, 30)));
            let out = c.step(700 * MS, None);
            let [l, r] = out.wheel_rim_mm_s;
            proptest::prop_assert!((l + r).abs() < 1e-9 && l != 0.0, "in place: {} {}", l, r);
            proptest::prop_assert_eq!(r > l, left, "turns left (r > l) toward a left target: {} {}", l, r);
        }
    }
}
