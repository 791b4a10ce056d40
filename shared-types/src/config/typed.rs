//! The validated configuration every process receives. Defaults are the thesis's values
//! (Table 7.1 rig, Tables 7.2/7.3 gains, SPEC §1 assumed geometry); the files under `config/`
//! hold the same numbers.

use std::time::Duration;

use crate::geometry::{ArmGeometry, ArmMount, DriveGeometry, PotCalibration, StereoRig};
use crate::msg::{JointLaw, Predictor, Triangulation};

/// Default wheel EMF calibration: a PMDC wheel motor with K = 1.8 V·s/rad referred to the wheel
/// (60 rpm at 12 V, SPEC §1) seen through gain 1/6 into the 10-bit ADC (1024 codes over 5 V,
/// zero at code 512): 1.8·1024/30. The simulator's wheel model (`physics.toml`) has the same K.
pub const WHEEL_EMF_COUNTS_PER_RAD_S: f64 = 61.44;

/// `robot.toml`: the robot's geometry and calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotConfig {
    /// Link lengths.
    pub arm: ArmGeometry,
    /// Where the arm base sits on the vehicle.
    pub mount: ArmMount,
    /// Wheels and axle.
    pub drive: DriveGeometry,
    /// Back-EMF velocity calibration of the wheel nodes: signed ADC counts of the EMF estimate
    /// (eq 2.1–2.2: armature voltage through gain 1/6 and a 2.5 V bias into the 10-bit ADC) per
    /// rad/s of the wheel. The wheel PI loops run on these counts; `bridge` converts rim mm/s
    /// with it.
    pub wheel_emf_counts_per_rad_s: f64,
    /// Potentiometer calibration of link 1 and link 2 (eq 6.10–6.11).
    pub pots: [PotCalibration; 2],
    /// Gripper pitch servo.
    pub pitch_servo: ServoRange,
    /// Gripper roll servo.
    pub roll_servo: ServoRange,
    /// Finger servo pulses.
    pub fingers: FingerPulses,
    /// PWM saturation, counts either side of zero (±512 = ±12 V).
    pub pwm_limit: i16,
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
    /// Triangulation method (`triangulate`).
    pub triangulation: Triangulation,
    /// Latency compensation (`triangulate` filters, `control` predicts).
    pub prediction: PredictionConfig,
    /// Mobile platform laws (eq 7.30–7.32, Table 7.2).
    pub platform: PlatformConfig,
    /// Task sequencer (SPEC §7).
    pub sequencer: SequencerConfig,
    /// Wheel velocity PI gains (Table 7.2: 400, 10), both wheels.
    pub wheel_pi: PiGains,
    /// Arm joint laws (Table 7.2, eq 7.40–7.48).
    pub joints: JointsConfig,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            segment: SegmentConfig::default(),
            triangulation: Triangulation::PlanarProjection,
            prediction: PredictionConfig::default(),
            platform: PlatformConfig::default(),
            sequencer: SequencerConfig::default(),
            wheel_pi: PiGains { kp: 400, ki: 10 },
            joints: JointsConfig::default(),
        }
    }
}

/// Threshold + moments (§2.4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentConfig {
    /// Pixels strictly brighter than this are the target, grey level.
    pub threshold: u8,
    /// Fewer bright pixels than this is "not seen".
    pub min_area_px: u32,
    /// Major/minor axis ratio above which the target counts as elongated (gripper vertical).
    pub elongation_ratio: f64,
    /// Which bright pixels the moments are taken over.
    pub selection: BlobSelection,
    /// With [`BlobSelection::Tracking`]: how far beyond the blob's own extent the window
    /// around the previous frame's blob reaches, px — the most the target may move in the
    /// image from one frame to the next and stay tracked.
    pub tracking_gate_px: u32,
}

/// Which bright pixels make the target's blob.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BlobSelection {
    /// All of them: the thesis's global moments (eq 3.46–3.47). With another bright spot in
    /// view the centroid lands between the spots.
    #[default]
    Global,
    /// The largest connected bright region only: the LED when smaller distractors are in view.
    Largest,
    /// The largest region to acquire, then the largest inside a window around the previous
    /// frame's blob (`tracking_gate_px`): the LED even when a distractor later outgrows it.
    Tracking,
}

impl Default for SegmentConfig {
    fn default() -> Self {
        Self {
            threshold: 200,
            min_area_px: 12,
            elongation_ratio: 2.0,
            selection: BlobSelection::Global,
            tracking_gate_px: 64,
        }
    }
}

/// Latency compensation (eq 7.33–7.36).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictionConfig {
    /// Which predictor.
    pub method: Predictor,
    /// Kalman: white-acceleration spectral density, (mm/s²)²·s.
    pub kalman_accel_noise: f64,
    /// Kalman: measurement noise standard deviation, mm.
    pub kalman_measurement_noise_mm: f64,
    /// Alpha-beta: position gain (0, 1].
    pub alpha: f64,
    /// Alpha-beta: velocity gain (0, 2).
    pub beta: f64,
    /// Estimates older than this are "lost" rather than extrapolated.
    pub max_extrapolation: Duration,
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

/// Platform laws (eq 7.31–7.32, Table 7.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlatformConfig {
    /// Stopping distance `d_r`, mm.
    pub stop_distance_mm: f64,
    /// Maximum forward speed `w_max`, mm/s.
    pub max_speed_mm_s: f64,
    /// Normalising width of the angular law's column error, px.
    pub angular_width_px: f64,
    /// Normalising width of the linear law's distance error, mm.
    pub linear_width_mm: f64,
    /// Maximum differential rim speed `Δw_max`, mm/s.
    pub max_turn_mm_s: f64,
    /// Reference column.
    pub reference_column: ReferenceColumn,
}

impl Default for PlatformConfig {
    fn default() -> Self {
        Self {
            stop_distance_mm: 500.0,
            max_speed_mm_s: 100.0,
            angular_width_px: 160.0,
            linear_width_mm: 160.0,
            max_turn_mm_s: 80.0,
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

/// The task sequencer (SPEC §7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SequencerConfig {
    /// Sequential or cooperative.
    pub mode: SequencerMode,
    /// "Oriented": `|C_T − C_r|` below this, px.
    pub orient_tolerance_px: f64,
    /// "Reached": `d_T ≤ d_r + reach_tolerance_mm`. The proportional linear law only approaches
    /// `d_r` asymptotically, so the literal `d_T ≤ d_r` would never become true; the arm takes
    /// up the remainder.
    pub reach_tolerance_mm: f64,
    /// Wrist within this distance of the target counts as on target, mm.
    pub grip_tolerance_mm: f64,
    /// Time on target before the fingers close.
    pub grip_dwell: Duration,
    /// Time for the fingers to close before the target counts as held.
    pub close_time: Duration,
    /// No valid estimate for this long: the target is lost.
    pub lost_timeout: Duration,
    /// Workspace limit `r` of the workspace function (Table 7.3), mm.
    pub workspace_limit_mm: f64,
}

impl Default for SequencerConfig {
    fn default() -> Self {
        Self {
            mode: SequencerMode::Sequential,
            orient_tolerance_px: 10.0,
            reach_tolerance_mm: 15.0,
            grip_tolerance_mm: 15.0,
            grip_dwell: Duration::from_millis(500),
            close_time: Duration::from_millis(500),
            lost_timeout: Duration::from_millis(600),
            workspace_limit_mm: 600.0,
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
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingConfig {
    /// Camera frame period (vision period), e.g. 180 ms in thesis mode.
    pub frame_period: Duration,
    /// Control period, e.g. 60 ms in thesis mode.
    pub control_period: Duration,
    /// Bridge watchdog: no fresh command for this long → Stop (default 3 control periods).
    pub command_timeout: Duration,
    /// Firmware watchdog: the PC silent this long → wheels stop (250 ms).
    pub firmware_watchdog: Duration,
    /// Heartbeat and stats interval.
    pub stats_period: Duration,
}

impl TimingConfig {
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
