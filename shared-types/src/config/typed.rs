//! The validated configuration every process receives. Defaults are the thesis's values
//! (Table 7.1 rig, Tables 7.2/7.3 gains, SPEC §1 assumed geometry); the files under `config/`
//! hold the same numbers.

use std::time::Duration;

use super::rules;
use super::source::{Checker, ConfigError};
use crate::geometry::{ArmGeometry, ArmMount, DriveGeometry, PotCalibration, StereoRig};
use crate::msg::{CameraBlob, JointLaw, Predictor, Triangulation};

/// Default wheel EMF calibration: a PMDC wheel motor with K = 1.8 V·s/rad referred to the wheel
/// (60 rpm at 12 V, SPEC §1) seen through gain 1/6 into the 10-bit ADC (1024 codes over 5 V,
/// zero at code 512): 1.8·1024/30. The simulator's wheel model (`physics.toml`) has the same K.
pub const WHEEL_EMF_COUNTS_PER_RAD_S: f64 = 61.44;

/// `robot.toml`: the robot's geometry and calibration.
///
/// Holds only values the loader accepts, as [`SegmentConfig`]: [`parse_robot`](super::parse_robot)
/// builds it from `robot.toml`, code starts from [`Default`] (the thesis's robot) and changes it
/// with the checked `with_*` setters, which apply the loader's own rules. The stages use it
/// without checking again: arm lengths are positive, pot slopes non-zero, servo ranges
/// non-empty, so no law divides by zero or takes a NaN.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotConfig {
    pub(super) arm: ArmGeometry,
    pub(super) mount: ArmMount,
    pub(super) drive: DriveGeometry,
    pub(super) wheel_emf_counts_per_rad_s: f64,
    pub(super) pots: [PotCalibration; 2],
    pub(super) pitch_servo: ServoRange,
    pub(super) roll_servo: ServoRange,
    pub(super) fingers: FingerPulses,
    pub(super) pwm_limit: i16,
}

impl RobotConfig {
    /// Link lengths (both above 0 mm).
    pub fn arm(&self) -> ArmGeometry {
        self.arm
    }

    /// Where the arm base sits on the vehicle (finite, base above the floor).
    pub fn mount(&self) -> ArmMount {
        self.mount
    }

    /// Wheels and axle (radius and track above 0 mm).
    pub fn drive(&self) -> DriveGeometry {
        self.drive
    }

    /// Back-EMF velocity calibration of the wheel nodes: signed ADC counts of the EMF estimate
    /// (eq 2.1–2.2: armature voltage through gain 1/6 and a 2.5 V bias into the 10-bit ADC) per
    /// rad/s of the wheel, above 0. The wheel PI loops run on these counts; `bridge` converts
    /// rim mm/s with it.
    pub fn wheel_emf_counts_per_rad_s(&self) -> f64 {
        self.wheel_emf_counts_per_rad_s
    }

    /// Potentiometer calibration of link 1 and link 2 (eq 6.10–6.11): finite, non-zero slopes.
    pub fn pots(&self) -> [PotCalibration; 2] {
        self.pots
    }

    /// Gripper pitch servo (a non-empty angle and pulse range).
    pub fn pitch_servo(&self) -> ServoRange {
        self.pitch_servo
    }

    /// Gripper roll servo (a non-empty angle and pulse range).
    pub fn roll_servo(&self) -> ServoRange {
        self.roll_servo
    }

    /// Finger servo pulses (two different servo pulses).
    pub fn fingers(&self) -> FingerPulses {
        self.fingers
    }

    /// PWM saturation, counts either side of zero (1..=512; ±512 = ±12 V).
    pub fn pwm_limit(&self) -> i16 {
        self.pwm_limit
    }

    /// With other link lengths (`arm.l1_mm`, `arm.l2_mm`).
    pub fn with_arm(self, arm: ArmGeometry) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::arm(&mut c, arm.l1_mm, arm.l2_mm);
        c.in_code(|| Self { arm, ..self })
    }

    /// With another arm mount (`mount.*`).
    pub fn with_mount(self, mount: ArmMount) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::mount(
            &mut c,
            mount.forward_mm,
            mount.height_mm,
            mount.plane_offset_mm,
        );
        c.in_code(|| Self { mount, ..self })
    }

    /// With other wheels and axle (`drive.wheel_radius_mm`, `drive.track_width_mm`).
    pub fn with_drive(self, drive: DriveGeometry) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::drive(&mut c, drive.wheel_radius_mm, drive.track_width_mm);
        c.in_code(|| Self { drive, ..self })
    }

    /// With another EMF calibration (`drive.emf_counts_per_rad_s`).
    pub fn with_wheel_emf_counts_per_rad_s(
        self,
        counts_per_rad_s: f64,
    ) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::emf_counts_per_rad_s(&mut c, counts_per_rad_s);
        c.in_code(|| Self {
            wheel_emf_counts_per_rad_s: counts_per_rad_s,
            ..self
        })
    }

    /// With other pot calibrations (`pots.link1`, `pots.link2`).
    pub fn with_pots(self, pots: [PotCalibration; 2]) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        for (key, pot) in ["pots.link1", "pots.link2"].into_iter().zip(&pots) {
            rules::pot(&mut c, key, pot.rad_per_count, pot.offset_rad);
        }
        c.in_code(|| Self { pots, ..self })
    }

    /// With another pitch servo (`servos.pitch`).
    pub fn with_pitch_servo(self, servo: ServoRange) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        servo.check(&mut c, "servos.pitch");
        c.in_code(|| Self {
            pitch_servo: servo,
            ..self
        })
    }

    /// With another roll servo (`servos.roll`).
    pub fn with_roll_servo(self, servo: ServoRange) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        servo.check(&mut c, "servos.roll");
        c.in_code(|| Self {
            roll_servo: servo,
            ..self
        })
    }

    /// With other finger pulses (`servos.finger_open_us`, `servos.finger_closed_us`).
    pub fn with_fingers(self, fingers: FingerPulses) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::fingers(&mut c, fingers.open_us.into(), fingers.closed_us.into());
        c.in_code(|| Self { fingers, ..self })
    }

    /// With another PWM saturation (`servos.pwm_limit`).
    pub fn with_pwm_limit(self, pwm_limit: i16) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::pwm_limit(&mut c, pwm_limit.into());
        c.in_code(|| Self { pwm_limit, ..self })
    }
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            arm: ArmGeometry::THESIS_ASSUMED,
            mount: ArmMount::THESIS_ASSUMED,
            drive: DriveGeometry::THESIS_ASSUMED,
            wheel_emf_counts_per_rad_s: WHEEL_EMF_COUNTS_PER_RAD_S,
            pots: [PotCalibration::THESIS_LINK1, PotCalibration::THESIS_LINK2],
            pitch_servo: ServoRange::HOBBY_180,
            roll_servo: ServoRange::HOBBY_180,
            fingers: FingerPulses {
                open_us: 1000,
                closed_us: 2000,
            },
            pwm_limit: 512,
        }
    }
}

/// A hobby servo: pulse width 1000–2000 µs (every 40 ms) maps linearly onto its angle range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoRange {
    /// Angle at `min_pulse_us`, rad.
    pub min_rad: f64,
    /// Angle at `max_pulse_us`, rad.
    pub max_rad: f64,
    /// Shortest pulse, µs.
    pub min_pulse_us: u16,
    /// Longest pulse, µs.
    pub max_pulse_us: u16,
}

impl ServoRange {
    /// ±90° over 1000–2000 µs, a common hobby servo.
    pub const HOBBY_180: Self = Self {
        min_rad: -std::f64::consts::FRAC_PI_2,
        max_rad: std::f64::consts::FRAC_PI_2,
        min_pulse_us: 1000,
        max_pulse_us: 2000,
    };

    /// The pulse for an angle, clamped to the servo's range; a non-finite angle gives the
    /// centre pulse (never a NaN on the wire).
    pub fn pulse_us(&self, angle_rad: f64) -> u16 {
        let span = (self.max_pulse_us - self.min_pulse_us) as f64;
        let t = (angle_rad - self.min_rad) / (self.max_rad - self.min_rad);
        let t = if t.is_finite() {
            t.clamp(0.0, 1.0)
        } else {
            0.5
        };
        (self.min_pulse_us as f64 + t * span).round() as u16
    }

    /// The loader's rules for a servo under `key` (`servos.pitch`), on the range in code.
    fn check(&self, c: &mut Checker, key: &str) {
        rules::servo(
            c,
            key,
            self.min_rad.to_degrees(),
            self.max_rad.to_degrees(),
            self.min_pulse_us.into(),
            self.max_pulse_us.into(),
        );
    }

    /// The angle a pulse commands, rad (pulses outside the range are clamped).
    pub fn angle_rad(&self, pulse_us: u16) -> f64 {
        let p = pulse_us.clamp(self.min_pulse_us, self.max_pulse_us);
        let t = (p - self.min_pulse_us) as f64 / (self.max_pulse_us - self.min_pulse_us) as f64;
        self.min_rad + t * (self.max_rad - self.min_rad)
    }
}

/// Finger servo pulses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FingerPulses {
    /// Fingers open, µs.
    pub open_us: u16,
    /// Fingers closed on the target, µs.
    pub closed_us: u16,
}

/// `rig.toml`: the calibrated stereo rig (Table 7.1) and eq 7.22.
pub type RigConfig = StereoRig;

/// `controller.toml`: vision, prediction and control parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// Segmentation (`segment`).
    pub segment: SegmentConfig,
    /// Triangulation method and the geometric checks of a pair (`triangulate`).
    pub triangulation: TriangulationConfig,
    /// Latency compensation (`triangulate` filters, `control` predicts).
    pub prediction: PredictionConfig,
    /// Mobile platform laws (eq 7.30–7.32, Table 7.2).
    pub platform: PlatformConfig,
    /// Task sequencer (SPEC §7).
    pub sequencer: SequencerConfig,
    /// Rotating in place while nothing is seen.
    pub search: SearchConfig,
    /// Wheel velocity PI gains (Table 7.2: 400, 10), both wheels.
    pub wheel_pi: PiGains,
    /// Arm joint laws (Table 7.2, eq 7.40–7.48).
    pub joints: JointsConfig,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            segment: SegmentConfig::default(),
            triangulation: TriangulationConfig::default(),
            prediction: PredictionConfig::default(),
            platform: PlatformConfig::default(),
            sequencer: SequencerConfig::default(),
            search: SearchConfig::default(),
            wheel_pi: PiGains { kp: 400, ki: 10 },
            joints: JointsConfig::default(),
        }
    }
}

/// Threshold + moments (§2.4).
///
/// Holds only values the loader accepts: [`parse_controller`](super::parse_controller) builds
/// it from `controller.toml`, code starts from [`Default`] (the shipped values) and changes it
/// with the checked `with_*` setters, which apply the loader's own rules. The stages use it
/// without checking again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentConfig {
    pub(super) threshold: u8,
    pub(super) min_area_px: u32,
    pub(super) max_area_px: u32,
    pub(super) elongation_ratio: f64,
    pub(super) selection: BlobSelection,
    pub(super) tracking_gate_px: u32,
}

impl SegmentConfig {
    /// Pixels strictly brighter than this are the target, grey level (0..=254).
    pub fn threshold(&self) -> u8 {
        self.threshold
    }

    /// Fewer bright pixels than this is "not seen" (at least 1).
    pub fn min_area_px(&self) -> u32 {
        self.min_area_px
    }

    /// With [`BlobSelection::Scored`]: regions of more bright pixels than this are no LED
    /// candidates (a window, a lit wall), at least [`SegmentConfig::min_area_px`].
    pub fn max_area_px(&self) -> u32 {
        self.max_area_px
    }

    /// Major/minor axis ratio above which the target counts as elongated (gripper vertical),
    /// 1..=100; see [`SegmentConfig::is_elongated`].
    pub fn elongation_ratio(&self) -> f64 {
        self.elongation_ratio
    }

    /// Which bright pixels the moments are taken over.
    pub fn selection(&self) -> BlobSelection {
        self.selection
    }

    /// With [`BlobSelection::Tracking`]: how far beyond the blob's own extent the window
    /// around the previous frame's blob reaches, px (1..=4096) — the most the target may move
    /// in the image from one frame to the next and stay tracked.
    pub fn tracking_gate_px(&self) -> u32 {
        self.tracking_gate_px
    }

    /// With another threshold (`segment.threshold`).
    pub fn with_threshold(self, threshold: u8) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::threshold(&mut c, threshold.into());
        c.in_code(|| Self { threshold, ..self })
    }

    /// With another least area (`segment.min_area_px`; at most `max_area_px`).
    pub fn with_min_area_px(self, min_area_px: u32) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::min_area_px(&mut c, min_area_px.into());
        rules::max_area_px(&mut c, min_area_px.into(), self.max_area_px.into());
        c.in_code(|| Self {
            min_area_px,
            ..self
        })
    }

    /// With another largest candidate area (`segment.max_area_px`; at least `min_area_px`).
    pub fn with_max_area_px(self, max_area_px: u32) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::max_area_px(&mut c, self.min_area_px.into(), max_area_px.into());
        c.in_code(|| Self {
            max_area_px,
            ..self
        })
    }

    /// With another elongation ratio (`segment.elongation_ratio`).
    pub fn with_elongation_ratio(self, elongation_ratio: f64) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::elongation_ratio(&mut c, elongation_ratio);
        c.in_code(|| Self {
            elongation_ratio,
            ..self
        })
    }

    /// With another blob selection (`segment.selection`; every one is valid).
    pub fn with_selection(self, selection: BlobSelection) -> Self {
        Self { selection, ..self }
    }

    /// With another tracking gate (`segment.tracking_gate_px`).
    pub fn with_tracking_gate_px(self, tracking_gate_px: u32) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::tracking_gate_px(&mut c, tracking_gate_px.into());
        c.in_code(|| Self {
            tracking_gate_px,
            ..self
        })
    }

    /// Whether a blob counts as elongated: seen, and its
    /// [`shape_elongation`](CameraBlob::shape_elongation) strictly above
    /// [`elongation_ratio`](SegmentConfig::elongation_ratio). This is the one rule: `triangulate`
    /// applies it to the left blob and carries the answer as the estimate's `ELONGATED` flag,
    /// which is all `control` looks at to choose the gripper pitch (thesis §3.4.3, SPEC §6).
    ///
    /// Strictly above, as the key's documentation says ("above this = elongated") and as the
    /// estimate's flag was always set; a ratio exactly equal to the threshold is compact.
    pub fn is_elongated(&self, blob: &CameraBlob) -> bool {
        blob.shape_elongation()
            .is_some_and(|e| e > self.elongation_ratio)
    }
}

/// Which bright pixels make the target's blob.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BlobSelection {
    /// All of them: the thesis's global moments (eq 3.46–3.47). With another bright spot in
    /// view the centroid lands between the spots.
    Global,
    /// The largest connected bright region only: the LED when smaller distractors are in view.
    Largest,
    /// The largest region to acquire, then the largest inside a window around the previous
    /// frame's blob (`tracking_gate_px`): the LED even when a distractor later outgrows it.
    Tracking,
    /// As `Tracking`, with the best LED candidate (saturated core, round, filled, of
    /// `min_area_px..=max_area_px` pixels) instead of the largest region: the LED in clutter.
    /// The default.
    #[default]
    Scored,
}

impl Default for SegmentConfig {
    fn default() -> Self {
        Self {
            threshold: 200,
            min_area_px: 4,
            max_area_px: 8000,
            elongation_ratio: 2.0,
            selection: BlobSelection::Scored,
            tracking_gate_px: 64,
        }
    }
}

/// Triangulation (SPEC §4): the method, when a seen pair is geometrically implausible and
/// declared "not seen" with a reason, and the stereo-skew compensation. Valid by
/// construction, as [`SegmentConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangulationConfig {
    pub(super) method: Triangulation,
    pub(super) epipolar_tolerance_px: f64,
    pub(super) max_range_mm: f64,
    pub(super) floor_margin_mm: f64,
    pub(super) ceiling_mm: f64,
    pub(super) skew_compensation: bool,
    pub(super) skew_velocity_max_gap: Duration,
}

impl TriangulationConfig {
    /// Which triangulation.
    pub fn method(&self) -> Triangulation {
        self.method
    }

    /// Farthest the undistorted right centroid may lie from the left centroid's epipolar line
    /// before the pair counts as two different objects, px of the right image (0.1..=100).
    pub fn epipolar_tolerance_px(&self) -> f64 {
        self.epipolar_tolerance_px
    }

    /// Farthest a target may be from the left camera, mm (above 0).
    pub fn max_range_mm(&self) -> f64 {
        self.max_range_mm
    }

    /// How far below the floor a triangulated point may lie and still be the target, mm
    /// (0..=10 000): the depth error of a point at floor level.
    pub fn floor_margin_mm(&self) -> f64 {
        self.floor_margin_mm
    }

    /// Highest a target may be above the floor, mm (above 0).
    pub fn ceiling_mm(&self) -> f64 {
        self.ceiling_mm
    }

    /// Whether the right blob is moved to the left's instant when the frame is skewed.
    pub fn skew_compensation(&self) -> bool {
        self.skew_compensation
    }

    /// The right blob's image velocity is taken from two frames at most this far apart
    /// (1 ms to 10 s); older, it is unknown.
    pub fn skew_velocity_max_gap(&self) -> Duration {
        self.skew_velocity_max_gap
    }

    /// With another method (`triangulation.method`; every one is valid).
    pub fn with_method(self, method: Triangulation) -> Self {
        Self { method, ..self }
    }

    /// With skew compensation on or off (`triangulation.skew_compensation`).
    pub fn with_skew_compensation(self, on: bool) -> Self {
        Self {
            skew_compensation: on,
            ..self
        }
    }

    /// With other plausibility bounds (`triangulation.epipolar_tolerance_px`,
    /// `max_range_mm`, `floor_margin_mm`, `ceiling_mm`).
    pub fn with_bounds(
        self,
        epipolar_tolerance_px: f64,
        max_range_mm: f64,
        floor_margin_mm: f64,
        ceiling_mm: f64,
    ) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::triangulation_bounds(
            &mut c,
            epipolar_tolerance_px,
            max_range_mm,
            floor_margin_mm,
            ceiling_mm,
        );
        c.in_code(|| Self {
            epipolar_tolerance_px,
            max_range_mm,
            floor_margin_mm,
            ceiling_mm,
            ..self
        })
    }
}

impl Default for TriangulationConfig {
    fn default() -> Self {
        Self {
            method: Triangulation::PlanarProjection,
            epipolar_tolerance_px: 3.0,
            max_range_mm: 6000.0,
            floor_margin_mm: 100.0,
            ceiling_mm: 1200.0,
            skew_compensation: true,
            skew_velocity_max_gap: Duration::from_millis(400),
        }
    }
}

/// Latency compensation (eq 7.33–7.36). Valid by construction, as [`SegmentConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictionConfig {
    pub(super) method: Predictor,
    pub(super) kalman_accel_noise: f64,
    pub(super) kalman_measurement_noise_mm: f64,
    pub(super) alpha: f64,
    pub(super) beta: f64,
    pub(super) max_extrapolation: Duration,
}

impl PredictionConfig {
    /// Which predictor.
    pub fn method(&self) -> Predictor {
        self.method
    }

    /// Kalman: white-acceleration spectral density, (mm/s²)²·s, above 0.
    pub fn kalman_accel_noise(&self) -> f64 {
        self.kalman_accel_noise
    }

    /// Kalman: measurement noise standard deviation, mm, above 0.
    pub fn kalman_measurement_noise_mm(&self) -> f64 {
        self.kalman_measurement_noise_mm
    }

    /// Alpha-beta: position gain, in (0, 1].
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// Alpha-beta: velocity gain, in (0, 2) (with α ≤ 1, a stable filter: β < 4 − 2α).
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// Estimates older than this are "lost" rather than extrapolated (1 ms to 60 s).
    pub fn max_extrapolation(&self) -> Duration {
        self.max_extrapolation
    }

    /// With another predictor (`prediction.method`; every one is valid).
    pub fn with_method(self, method: Predictor) -> Self {
        Self { method, ..self }
    }

    /// With other alpha-beta gains (`prediction.alpha`, `prediction.beta`).
    pub fn with_alpha_beta(self, alpha: f64, beta: f64) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::alpha_beta(&mut c, alpha, beta);
        c.in_code(|| Self {
            alpha,
            beta,
            ..self
        })
    }

    /// With other Kalman noises (`prediction.kalman_accel_noise`,
    /// `prediction.kalman_measurement_noise_mm`).
    pub fn with_kalman_noise(
        self,
        accel_noise: f64,
        measurement_noise_mm: f64,
    ) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::kalman_noise(&mut c, accel_noise, measurement_noise_mm);
        c.in_code(|| Self {
            kalman_accel_noise: accel_noise,
            kalman_measurement_noise_mm: measurement_noise_mm,
            ..self
        })
    }

    /// With another extrapolation limit (`prediction.max_extrapolation_ms`).
    pub fn with_max_extrapolation(self, max_extrapolation: Duration) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::max_extrapolation_ms(&mut c, max_extrapolation.as_secs_f64() * 1000.0);
        c.in_code(|| Self {
            max_extrapolation,
            ..self
        })
    }
}

impl Default for PredictionConfig {
    fn default() -> Self {
        Self {
            method: Predictor::Linear,
            kalman_accel_noise: 2500.0,
            kalman_measurement_noise_mm: 2.0,
            alpha: 0.5,
            beta: 0.3,
            max_extrapolation: Duration::from_millis(1000),
        }
    }
}

/// Where the reference column `C_r` of the angular law comes from (SPEC §5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReferenceColumn {
    /// Thesis: one learned column, px.
    Fixed {
        /// The column, px.
        column_px: f64,
    },
    /// The arm plane's image column at the target's current depth.
    Depth,
}

/// Platform laws (eq 7.31–7.32, Table 7.2). Valid by construction, as [`SegmentConfig`]; that
/// a fixed reference column lies inside the left image is checked against `rig.toml` when the
/// files are loaded together ([`Config::load`](super::Config::load)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlatformConfig {
    pub(super) stop_distance_mm: f64,
    pub(super) max_speed_mm_s: f64,
    pub(super) angular_width_px: f64,
    pub(super) linear_width_mm: f64,
    pub(super) max_turn_mm_s: f64,
    pub(super) track_integral: Duration,
    pub(super) reference_column: ReferenceColumn,
}

impl PlatformConfig {
    /// Stopping distance `d_r`, mm, above 0.
    pub fn stop_distance_mm(&self) -> f64 {
        self.stop_distance_mm
    }

    /// Maximum forward speed `w_max`, mm/s, above 0.
    pub fn max_speed_mm_s(&self) -> f64 {
        self.max_speed_mm_s
    }

    /// Normalising width of the angular law's column error, px, above 0.
    pub fn angular_width_px(&self) -> f64 {
        self.angular_width_px
    }

    /// Normalising width of the linear law's distance error, mm, above 0.
    pub fn linear_width_mm(&self) -> f64 {
        self.linear_width_mm
    }

    /// Maximum differential rim speed `Δw_max`, mm/s, above 0.
    pub fn max_turn_mm_s(&self) -> f64 {
        self.max_turn_mm_s
    }

    /// Integral time of the tracking laws (0 to 60 s; zero: none, the thesis's pure
    /// proportional laws). With it the angular law integrates the column error and, while
    /// the arm works, the linear law the distance error: a target that keeps moving is
    /// followed without the steady lag a proportional law leaves (a ramp needs an integrator).
    pub fn track_integral(&self) -> Duration {
        self.track_integral
    }

    /// With another integral time of the tracking laws (`platform.track_integral_ms`).
    pub fn with_track_integral(self, track_integral: Duration) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::track_integral_ms(&mut c, track_integral.as_secs_f64() * 1000.0);
        c.in_code(|| Self {
            track_integral,
            ..self
        })
    }

    /// Reference column (a fixed one is finite).
    pub fn reference_column(&self) -> ReferenceColumn {
        self.reference_column
    }

    /// With another reference column (`platform.reference_column`,
    /// `platform.fixed_column_px`).
    pub fn with_reference_column(
        self,
        reference_column: ReferenceColumn,
    ) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        if let ReferenceColumn::Fixed { column_px } = reference_column {
            rules::fixed_column_px(&mut c, column_px);
        }
        c.in_code(|| Self {
            reference_column,
            ..self
        })
    }
}

impl Default for PlatformConfig {
    fn default() -> Self {
        Self {
            stop_distance_mm: 500.0,
            max_speed_mm_s: 100.0,
            angular_width_px: 160.0,
            linear_width_mm: 160.0,
            max_turn_mm_s: 80.0,
            track_integral: Duration::from_millis(1500),
            reference_column: ReferenceColumn::Depth,
        }
    }
}

/// Sequential (Table 7.2) or cooperative (Table 7.3, eq 7.49–7.56) task sharing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SequencerMode {
    /// Platform first, then the arm.
    Sequential,
    /// Platform and arm share distance changes through the workspace function.
    Cooperative,
}

/// The task sequencer (SPEC §7). Valid by construction, as [`SegmentConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SequencerConfig {
    pub(super) mode: SequencerMode,
    pub(super) orient_tolerance_px: f64,
    pub(super) reach_tolerance_mm: f64,
    pub(super) grip_tolerance_mm: f64,
    pub(super) grip_dwell: Duration,
    pub(super) close_time: Duration,
    pub(super) lost_timeout: Duration,
    pub(super) workspace_limit_mm: f64,
    pub(super) unreachable_after: Duration,
}

impl SequencerConfig {
    /// Sequential or cooperative.
    pub fn mode(&self) -> SequencerMode {
        self.mode
    }

    /// "Oriented": `|C_T − C_r|` below this, px (above 0).
    pub fn orient_tolerance_px(&self) -> f64 {
        self.orient_tolerance_px
    }

    /// "Reached": `d_T ≤ d_r + reach_tolerance_mm` (above 0). The proportional linear law only
    /// approaches `d_r` asymptotically, so the literal `d_T ≤ d_r` would never become true;
    /// the arm takes up the remainder.
    pub fn reach_tolerance_mm(&self) -> f64 {
        self.reach_tolerance_mm
    }

    /// Wrist within this distance of the target counts as on target, mm (above 0).
    pub fn grip_tolerance_mm(&self) -> f64 {
        self.grip_tolerance_mm
    }

    /// Time on target before the fingers close (up to 60 s).
    pub fn grip_dwell(&self) -> Duration {
        self.grip_dwell
    }

    /// Time for the fingers to close before the target counts as held (up to 60 s). Platform
    /// and arm keep tracking the target meanwhile, so it must cover the finger servo's whole
    /// travel: a target that keeps moving escapes a gripper that stops before it has closed.
    pub fn close_time(&self) -> Duration {
        self.close_time
    }

    /// No valid estimate for this long: the target is lost (1 ms to 60 s).
    pub fn lost_timeout(&self) -> Duration {
        self.lost_timeout
    }

    /// Workspace limit `r` of the workspace function (Table 7.3), mm (above 0).
    pub fn workspace_limit_mm(&self) -> f64 {
        self.workspace_limit_mm
    }

    /// A target seen steadily this long at a height no platform position brings into the
    /// efficient workspace is declared unreachable (100 ms to 10 min).
    pub fn unreachable_after(&self) -> Duration {
        self.unreachable_after
    }

    /// With another mode (`sequencer.mode`; both are valid).
    pub fn with_mode(self, mode: SequencerMode) -> Self {
        Self { mode, ..self }
    }

    /// With another closing time (`sequencer.close_time_ms`).
    pub fn with_close_time(self, close_time: Duration) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::close_time_ms(&mut c, close_time.as_secs_f64() * 1000.0);
        c.in_code(|| Self { close_time, ..self })
    }

    /// With another grip dwell (`sequencer.grip_dwell_ms`).
    pub fn with_grip_dwell(self, grip_dwell: Duration) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::grip_dwell_ms(&mut c, grip_dwell.as_secs_f64() * 1000.0);
        c.in_code(|| Self { grip_dwell, ..self })
    }
}

impl Default for SequencerConfig {
    fn default() -> Self {
        Self {
            mode: SequencerMode::Sequential,
            orient_tolerance_px: 10.0,
            reach_tolerance_mm: 15.0,
            grip_tolerance_mm: 15.0,
            grip_dwell: Duration::from_millis(500),
            close_time: Duration::from_millis(1500),
            lost_timeout: Duration::from_millis(600),
            workspace_limit_mm: 600.0,
            unreachable_after: Duration::from_millis(3000),
        }
    }
}

/// Which way the platform turns, seen from above.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TurnDirection {
    /// Counter-clockwise (the heading grows, `Fv` z up).
    Left,
    /// Clockwise.
    Right,
}

impl TurnDirection {
    /// `+1` for left (counter-clockwise), `−1` for right: the sign of the yaw rate and of the
    /// turn term `Δw` of eq 7.30.
    pub fn sign(self) -> f64 {
        match self {
            TurnDirection::Left => 1.0,
            TurnDirection::Right => -1.0,
        }
    }

    /// The direction toward a bearing (positive to the left); `None` for 0 or a non-finite one.
    pub fn toward(bearing_rad: f64) -> Option<Self> {
        if bearing_rad > 0.0 {
            Some(TurnDirection::Left)
        } else if bearing_rad < 0.0 {
            Some(TurnDirection::Right)
        } else {
            None
        }
    }
}

/// Search (`[search]`): with nothing seen the platform rotates in place a full turn at a
/// time, then stands still for a pause, and again. Valid by construction, as
/// [`SegmentConfig`]; that its rim speed is one the platform's turn limit allows is checked
/// against `robot.toml` when the files are loaded together.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchConfig {
    pub(super) turn_rate_rad_s: f64,
    pub(super) default_direction: TurnDirection,
    pub(super) pause: Duration,
    pub(super) give_up_after_turns: u32,
}

impl SearchConfig {
    /// The yaw rate of the search rotation, rad/s (above 0, at most one turn a second).
    pub fn turn_rate_rad_s(&self) -> f64 {
        self.turn_rate_rad_s
    }

    /// The first turn's direction when no bearing of the target is known.
    pub fn default_direction(&self) -> TurnDirection {
        self.default_direction
    }

    /// Standing still between two turns (up to 60 s).
    pub fn pause(&self) -> Duration {
        self.pause
    }

    /// Search cycles (a full turn and the pause) in a row without a sighting after which the
    /// target counts as not to be found and the run ends; `None`: search until the run ends.
    pub fn give_up_after_turns(&self) -> Option<u32> {
        (self.give_up_after_turns > 0).then_some(self.give_up_after_turns)
    }

    /// With another give-up count (`search.give_up_after_turns`; 0: never).
    pub fn with_give_up_after_turns(self, turns: u32) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::search_give_up_after_turns(&mut c, turns);
        c.in_code(|| Self {
            give_up_after_turns: turns,
            ..self
        })
    }

    /// How long one full turn takes at [`turn_rate_rad_s`](Self::turn_rate_rad_s).
    pub fn full_turn(&self) -> Duration {
        Duration::from_secs_f64(std::f64::consts::TAU / self.turn_rate_rad_s)
    }

    /// With another rate (`search.turn_rate_deg_s`).
    pub fn with_turn_rate_deg_s(self, deg_s: f64) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::search_turn_rate_deg_s(&mut c, deg_s);
        c.in_code(|| Self {
            turn_rate_rad_s: deg_s.to_radians(),
            ..self
        })
    }

    /// With another default direction (`search.default_direction`; both are valid).
    pub fn with_default_direction(self, default_direction: TurnDirection) -> Self {
        Self {
            default_direction,
            ..self
        }
    }

    /// With another pause (`search.pause_ms`).
    pub fn with_pause(self, pause: Duration) -> Result<Self, ConfigError> {
        let mut c = Checker::default();
        rules::search_pause_ms(&mut c, pause.as_secs_f64() * 1000.0);
        c.in_code(|| Self { pause, ..self })
    }
}

impl Default for SearchConfig {
    /// 20°/s: see `config/controller.toml` for why.
    fn default() -> Self {
        Self {
            turn_rate_rad_s: 20f64.to_radians(),
            default_direction: TurnDirection::Left,
            pause: Duration::from_millis(1000),
            give_up_after_turns: 2,
        }
    }
}

/// Integer PI gains of an embedded loop (eq 6.9); the firmware scales the sum by 2⁻⁸.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PiGains {
    /// Proportional gain.
    pub kp: i32,
    /// Integral gain.
    pub ki: i32,
}

/// A gravity/spring bias line (eq 7.40–7.43): `u = slope·θ + offset`, θ in ADC counts, u in PWM
/// counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiasLine {
    /// PWM counts per ADC count.
    pub slope: f64,
    /// PWM counts at θ = 0.
    pub offset: f64,
}

/// Gains of the model-based P law of one link (eq 7.47–7.48).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PBiasGains {
    /// Proportional gain.
    pub kp: i32,
    /// Bias for a negative error (`u^-`).
    pub bias_minus: BiasLine,
    /// Bias for a positive error (`u^+`).
    pub bias_plus: BiasLine,
}

/// Arm joint laws.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointsConfig {
    /// Which law the nodes run.
    pub law: JointLaw,
    /// PI gains of link 1 and link 2 (Table 7.2 PI: 1200/4, 1400/6).
    pub pi: [PiGains; 2],
    /// P + bias gains of link 1 and link 2 (1200, 1400; eq 7.40–7.43).
    pub p_bias: [PBiasGains; 2],
}

impl Default for JointsConfig {
    fn default() -> Self {
        Self {
            law: JointLaw::PBias,
            pi: [PiGains { kp: 1200, ki: 4 }, PiGains { kp: 1400, ki: 6 }],
            p_bias: [
                PBiasGains {
                    kp: 1200,
                    bias_minus: BiasLine {
                        slope: -0.4374,
                        offset: 285.1043,
                    },
                    bias_plus: BiasLine {
                        slope: 0.6933,
                        offset: -453.9456,
                    },
                },
                PBiasGains {
                    kp: 1400,
                    bias_minus: BiasLine {
                        slope: -0.6089,
                        offset: 383.6040,
                    },
                    bias_plus: BiasLine {
                        slope: -0.7962,
                        offset: 148.7899,
                    },
                },
            ],
        }
    }
}

/// `timing.toml`: loop periods and watchdogs.
///
/// Holds only values the loader accepts, as [`RobotConfig`]: [`parse_timing`](super::parse_timing)
/// builds it from `timing.toml` and code starts from [`Default`] or [`TimingConfig::thesis`].
/// Its rules tie the fields together (control no slower than vision, the firmware watchdog
/// longer than a control period), so there are no per-field setters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingConfig {
    pub(super) frame_period: Duration,
    pub(super) control_period: Duration,
    pub(super) command_timeout: Duration,
    pub(super) firmware_watchdog: Duration,
    pub(super) stats_period: Duration,
}

impl TimingConfig {
    /// Camera frame period (vision period), e.g. 180 ms in thesis mode (1 ms to 10 s).
    pub fn frame_period(&self) -> Duration {
        self.frame_period
    }

    /// Control period, e.g. 60 ms in thesis mode; never longer than
    /// [`frame_period`](Self::frame_period).
    pub fn control_period(&self) -> Duration {
        self.control_period
    }

    /// Bridge watchdog: no fresh command for this long → Stop (1 to 100 control periods,
    /// default 3).
    pub fn command_timeout(&self) -> Duration {
        self.command_timeout
    }

    /// Firmware watchdog: the PC silent this long → wheels stop (250 ms); longer than a
    /// control period.
    pub fn firmware_watchdog(&self) -> Duration {
        self.firmware_watchdog
    }

    /// Heartbeat and stats interval (10 ms to 60 s).
    pub fn stats_period(&self) -> Duration {
        self.stats_period
    }

    /// The thesis's timing: vision 180 ms, control 60 ms.
    pub fn thesis() -> Self {
        Self {
            frame_period: Duration::from_millis(180),
            control_period: Duration::from_millis(60),
            command_timeout: Duration::from_millis(180),
            firmware_watchdog: Duration::from_millis(250),
            stats_period: Duration::from_secs(1),
        }
    }
}

impl Default for TimingConfig {
    /// momac's own default: 30 fps vision, 20 ms control.
    fn default() -> Self {
        Self {
            frame_period: Duration::from_nanos(33_333_333),
            control_period: Duration::from_millis(20),
            command_timeout: Duration::from_millis(60),
            firmware_watchdog: Duration::from_millis(250),
            stats_period: Duration::from_secs(1),
        }
    }
}
