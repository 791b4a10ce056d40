//! Latency compensation (SPEC §4, thesis eq 7.33–7.36): predicting where the target is *now*
//! (or when the next command will act) from estimates that are late and sparse.
//!
//! Vision output arrives one pipeline latency after capture and only once per vision period
//! (the thesis: every 180 ms, three 60 ms control ticks, fig 7.11). The thesis extrapolates
//! linearly from the last two estimates over an assumed `3τ`; here every estimate carries the
//! *measured* capture time of its frame (`Trace` stamp `Capture`, `CLOCK_MONOTONIC` ns) and the
//! predictor extrapolates over the real interval to whatever instant the caller asks for.
//!
//! [`MotionPredictor`] offers the variants of [`Predictor`]: `None` (hold the last
//! measurement), `Linear` (the thesis), and two constant-velocity filters, `Kalman` and
//! `AlphaBeta`, which trade a little lag for much less noise amplification than the two-point
//! difference (the thesis notes that "prediction by using derivatives increases the sensitivity
//! of control system to deviations", §7.3). Points are in any one frame, in mm; the stage uses
//! the arm frame `Fm`.

use momac_types::config::PredictionConfig;
use momac_types::geometry::{Camera, StereoRig};
use momac_types::msg::Predictor;
use nalgebra::{Matrix2, Point3, Vector3};

/// Kalman: standard deviation of the velocity prior when a track starts, mm/s. Large against
/// any speed the robot or a handled target reaches (< 1 m/s), so the second measurement all but
/// sets the velocity, as the thesis's two-point difference does.
pub const KALMAN_INITIAL_VELOCITY_SD_MM_S: f64 = 1000.0;

/// A predicted target state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Predicted position, mm (in the frame the measurements were given in).
    pub point_mm: Point3<f64>,
    /// Estimated velocity, mm/s; zero unless `velocity_valid`.
    pub velocity_mm_s: Vector3<f64>,
    /// The velocity rests on at least two measurements at distinct times (never for
    /// `Predictor::None`).
    pub velocity_valid: bool,
}

/// What [`MotionPredictor::update`] did with a measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpdateOutcome {
    /// Used: later than the previous measurement of a live track (or the first of a track).
    Accepted,
    /// Used as a second measurement of the instant already held (equal timestamp): no time
    /// elapsed, so positions are corrected but no velocity is differenced from it.
    SameInstant,
    /// Used, but it came more than `max_extrapolation` after the previous one: the old track
    /// was lost and a new one starts here (no velocity across the gap).
    Restarted,
    /// Ignored: older than the measurement already held (out of order).
    Stale,
    /// Ignored: a coordinate is NaN or infinite.
    NotFinite,
}

impl UpdateOutcome {
    /// Whether the measurement changed the predictor.
    pub fn was_used(self) -> bool {
        matches!(self, Self::Accepted | Self::SameInstant | Self::Restarted)
    }
}

/// Predicts a point's motion across latency from timestamped measurements.
///
/// Timestamps are the capture time of each frame, `u64` monotonic ns. Measurements arriving out
/// of order are ignored, a repeated timestamp is a second look at the same instant (nothing is
/// ever divided by a zero interval), and a gap longer than `max_extrapolation` starts a new
/// track, as does [`MotionPredictor::reset`].
#[derive(Debug, Clone)]
pub struct MotionPredictor {
    method: Predictor,
    max_extrapolation_ns: u64,
    alpha: f64,
    beta: f64,
    /// Kalman `q`, (mm/s²)²·s.
    accel_noise: f64,
    /// Kalman `R = σ²`, mm².
    measurement_variance_mm2: f64,
    track: Option<Track>,
}

#[derive(Debug, Clone)]
struct Track {
    /// Time of the latest measurement, ns.
    last_ns: u64,
    /// Distinct measurement times in this track (saturating).
    instants: u32,
    state: State,
}

#[derive(Debug, Clone)]
enum State {
    Hold {
        point: Point3<f64>,
    },
    Linear {
        last: Point3<f64>,
        /// The measurement before `last` (at a strictly earlier time).
        previous: Option<(u64, Point3<f64>)>,
        velocity: Vector3<f64>,
    },
    /// Three independent `[p, v]` filters, one per axis. They share `H`, `R`, `Q` and every
    /// `Δt`, so their covariances are identical: one 2×2 `covariance` serves all three.
    Kalman {
        position: Vector3<f64>,
        velocity: Vector3<f64>,
        covariance: Matrix2<f64>,
    },
    AlphaBeta {
        position: Vector3<f64>,
        velocity: Vector3<f64>,
    },
}

/// `to − from` in seconds (negative when `to` is earlier), exact for any pair of `u64`s.
fn seconds_between(from_ns: u64, to_ns: u64) -> f64 {
    (to_ns as i128 - from_ns as i128) as f64 * 1e-9
}

impl MotionPredictor {
    /// A predictor of the kind and with the parameters `config` names (valid by
    /// construction: the gains are in range, the measurement noise and the extrapolation
    /// limit are above zero).
    pub fn new(config: &PredictionConfig) -> Self {
        let max_extrapolation_ns =
            u64::try_from(config.max_extrapolation().as_nanos()).unwrap_or(u64::MAX);
        Self {
            method: config.method(),
            max_extrapolation_ns,
            alpha: config.alpha(),
            beta: config.beta(),
            accel_noise: config.kalman_accel_noise(),
            measurement_variance_mm2: config.kalman_measurement_noise_mm().powi(2),
            track: None,
        }
    }

    /// Runs on with `config` (a change made while running): a new method starts a new track
    /// (the old one's state means nothing to it); the same method keeps its track and takes
    /// the new gains, noises and extrapolation limit from the next measurement on.
    pub fn retune(&mut self, config: &PredictionConfig) {
        let track = self.track.take();
        let method = self.method;
        *self = Self::new(config);
        if self.method == method {
            self.track = track;
        }
    }

    /// Which predictor this is.
    pub fn method(&self) -> Predictor {
        self.method
    }

    /// Longest interval over which a prediction is made, ns.
    pub fn max_extrapolation_ns(&self) -> u64 {
        self.max_extrapolation_ns
    }

    /// Time of the latest measurement of the current track, ns.
    pub fn last_update_ns(&self) -> Option<u64> {
        self.track.as_ref().map(|t| t.last_ns)
    }

    /// Forgets the track (target lost, or a new one chosen).
    pub fn reset(&mut self) {
        self.track = None;
    }

    /// Adds the measurement `point_mm` of the frame captured at `t_ns`.
    pub fn update(&mut self, t_ns: u64, point_mm: Point3<f64>) -> UpdateOutcome {
        if !point_mm.coords.iter().all(|c| c.is_finite()) {
            return UpdateOutcome::NotFinite;
        }
        let mut outcome = UpdateOutcome::Accepted;
        if let Some(track) = &self.track {
            if t_ns < track.last_ns {
                return UpdateOutcome::Stale;
            }
            if t_ns - track.last_ns > self.max_extrapolation_ns {
                self.track = None;
                outcome = UpdateOutcome::Restarted;
            }
        }
        let Some(track) = &mut self.track else {
            self.track = Some(Track {
                last_ns: t_ns,
                instants: 1,
                state: self.initial_state(point_mm),
            });
            return outcome;
        };
        let dt_s = seconds_between(track.last_ns, t_ns);
        let z = point_mm.coords;
        match &mut track.state {
            State::Hold { point } => *point = point_mm,
            State::Linear {
                last,
                previous,
                velocity,
            } => {
                // Eq 7.33 with measured times: v̂ = (p_k − p_{k−1}) / (t_k − t_{k−1}).
                if t_ns > track.last_ns {
                    *previous = Some((track.last_ns, *last));
                }
                *last = point_mm;
                if let Some((t_prev, p_prev)) = previous {
                    // t_prev < t_ns always: `previous` only ever holds an earlier instant.
                    *velocity = (point_mm - *p_prev) / seconds_between(*t_prev, t_ns);
                }
            }
            State::Kalman {
                position,
                velocity,
                covariance,
            } => {
                kalman_step(
                    position,
                    velocity,
                    covariance,
                    dt_s,
                    z,
                    self.accel_noise,
                    self.measurement_variance_mm2,
                );
            }
            State::AlphaBeta { position, velocity } => {
                if track.instants == 1 && dt_s > 0.0 {
                    // Two-point start: the thesis's difference, then the filter takes over.
                    *velocity = (z - *position) / dt_s;
                    *position = z;
                } else {
                    let predicted = *position + *velocity * dt_s;
                    let residual = z - predicted;
                    *position = predicted + residual * self.alpha;
                    if dt_s > 0.0 {
                        *velocity += residual * (self.beta / dt_s);
                    }
                }
            }
        }
        if t_ns > track.last_ns {
            track.instants = track.instants.saturating_add(1);
            track.last_ns = t_ns;
        } else {
            outcome = UpdateOutcome::SameInstant;
        }
        outcome
    }

    /// The predicted state at `t_ns` (eq 7.34–7.35 for `Linear`: `p̂(t) = p_k + v̂·(t − t_k)`).
    ///
    /// `None` when there is no measurement, or `t_ns` is more than `max_extrapolation` from the
    /// latest one: the target is lost, not somewhere a stale velocity would put it.
    pub fn predict(&self, t_ns: u64) -> Option<Prediction> {
        let track = self.track.as_ref()?;
        if t_ns.abs_diff(track.last_ns) > self.max_extrapolation_ns {
            return None;
        }
        let dt_s = seconds_between(track.last_ns, t_ns);
        let moving = track.instants >= 2;
        let (point, velocity, velocity_valid) = match &track.state {
            State::Hold { point } => (*point, Vector3::zeros(), false),
            State::Linear {
                last,
                previous,
                velocity,
            } => (last + velocity * dt_s, *velocity, previous.is_some()),
            State::Kalman {
                position, velocity, ..
            }
            | State::AlphaBeta { position, velocity } => {
                (Point3::from(position + velocity * dt_s), *velocity, moving)
            }
        };
        Some(Prediction {
            point_mm: point,
            velocity_mm_s: velocity,
            velocity_valid,
        })
    }

    fn initial_state(&self, p: Point3<f64>) -> State {
        match self.method {
            Predictor::None => State::Hold { point: p },
            Predictor::Linear => State::Linear {
                last: p,
                previous: None,
                velocity: Vector3::zeros(),
            },
            Predictor::Kalman => State::Kalman {
                position: p.coords,
                velocity: Vector3::zeros(),
                covariance: Matrix2::new(
                    self.measurement_variance_mm2,
                    0.0,
                    0.0,
                    KALMAN_INITIAL_VELOCITY_SD_MM_S.powi(2),
                ),
            },
            Predictor::AlphaBeta => State::AlphaBeta {
                position: p.coords,
                velocity: Vector3::zeros(),
            },
        }
    }
}

/// One predict + update cycle of the per-axis constant-velocity Kalman filter.
///
/// Model: `x = [p, v]`, `F = [[1, Δt], [0, 1]]`, continuous white acceleration of spectral
/// density `q`, so `Q = q·[[Δt³/3, Δt²/2], [Δt²/2, Δt]]`; measurement `H = [1, 0]`, `R = σ²`.
/// `Δt = 0` (a repeated timestamp) makes `F = I`, `Q = 0`: a plain measurement update. The
/// innovation variance `S ≥ R > 0`, so nothing divides by zero.
fn kalman_step(
    position: &mut Vector3<f64>,
    velocity: &mut Vector3<f64>,
    p: &mut Matrix2<f64>,
    dt_s: f64,
    z: Vector3<f64>,
    q: f64,
    r: f64,
) {
    // Predict.
    *position += *velocity * dt_s;
    let (dt2, dt3) = (dt_s * dt_s, dt_s * dt_s * dt_s);
    let p00 = p[(0, 0)] + 2.0 * dt_s * p[(0, 1)] + dt2 * p[(1, 1)] + q * dt3 / 3.0;
    let p01 = p[(0, 1)] + dt_s * p[(1, 1)] + q * dt2 / 2.0;
    let p11 = p[(1, 1)] + q * dt_s;
    // Update.
    let s = p00 + r;
    let (k0, k1) = (p00 / s, p01 / s);
    let innovation = z - *position;
    *position += innovation * k0;
    *velocity += innovation * k1;
    // P = (I − K·H)·P⁻, kept symmetric.
    let n00 = (1.0 - k0) * p00;
    let n01 = (1.0 - k0) * p01;
    let n11 = p11 - k1 * p01;
    *p = Matrix2::new(n00, n01, n01, n11);
}

/// Eq 7.36 with the full camera model: the image column (px) at which `camera` would see a
/// (predicted) point given in its own frame (mm). The thesis writes `Ĉ_T = f_L·x̂/ẑ`, a
/// distortion-free pinhole without the principal point; the measured centroid `C_T` it is
/// compared with is a distorted pixel, so the prediction must go through the same lens
/// (SPEC §4). `None` when the point is not in front of the camera.
pub fn reproject_column_px(camera: &Camera, point_camera_mm: &Point3<f64>) -> Option<f64> {
    camera.project(point_camera_mm).map(|px| px.u)
}

/// [`reproject_column_px`] for the left camera of `rig`, from a point in the arm frame `Fm`
/// (where the stage's predictor runs), mm.
pub fn left_column_of_arm_point_px(rig: &StereoRig, point_arm_mm: &Point3<f64>) -> Option<f64> {
    reproject_column_px(&rig.left, &rig.arm_to_left(point_arm_mm))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::time::Duration;

    const MS: u64 = 1_000_000;

    fn config(method: Predictor) -> PredictionConfig {
        PredictionConfig::default().with_method(method)
    }

    fn predictor(method: Predictor) -> MotionPredictor {
        MotionPredictor::new(&config(method))
    }

    const ALL: [Predictor; 4] = [
        Predictor::None,
        Predictor::Linear,
        Predictor::Kalman,
        Predictor::AlphaBeta,
    ];

    use crate::test_noise::Noise;

    fn along(p0: Point3<f64>, v_mm_s: Vector3<f64>, t_ns: u64) -> Point3<f64> {
        p0 + v_mm_s * (t_ns as f64 * 1e-9)
    }

    proptest! {
        /// Thesis eq 7.33–7.35 with measured times: exact on noiseless constant velocity, for
        /// irregular frame intervals and any look-ahead within `max_extrapolation`.
        #[test]
        fn linear_is_exact_on_constant_velocity(
            p0 in prop::array::uniform3(-2000.0..2000.0f64),
            v in prop::array::uniform3(-1000.0..1000.0f64),
            gaps_ms in prop::collection::vec(1u64..200, 2..10),
            ahead_ms in 0u64..1000,
        ) {
            let (p0, v) = (Point3::from(p0), Vector3::from(v));
            let mut lin = predictor(Predictor::Linear);
            let mut t = 5_000 * MS;
            for gap in &gaps_ms {
                t += gap * MS;
                prop_assert_eq!(lin.update(t, along(p0, v, t)), UpdateOutcome::Accepted);
            }
            let at = t + ahead_ms * MS;
            let p = lin.predict(at).unwrap();
            prop_assert!(p.velocity_valid);
            prop_assert!((p.point_mm - along(p0, v, at)).norm() < 1e-6, "{} vs {}", p.point_mm, along(p0, v, at));
            prop_assert!((p.velocity_mm_s - v).norm() < 1e-6);
        }

        /// Kalman and alpha-beta on noiseless constant velocity: after one second of frames
        /// (at least ten) the predicted point 100 ms ahead is within 0.01 mm (alpha-beta's
        /// two-point start is exact; the Kalman filter's finite velocity prior leaves a residue
        /// that decays as frames accumulate).
        #[test]
        fn filters_converge_on_noiseless_constant_velocity(
            p0 in prop::array::uniform3(-2000.0..2000.0f64),
            v in prop::array::uniform3(-1000.0..1000.0f64),
            period_ms in 10u64..200,
        ) {
            let (p0, v) = (Point3::from(p0), Vector3::from(v));
            for method in [Predictor::Kalman, Predictor::AlphaBeta] {
                let mut f = predictor(method);
                let mut t = 0;
                for _ in 0..(1000 / period_ms).max(10) {
                    t += period_ms * MS;
                    f.update(t, along(p0, v, t));
                }
                let at = t + 100 * MS;
                let p = f.predict(at).unwrap();
                prop_assert!(p.velocity_valid);
                let err = (p.point_mm - along(p0, v, at)).norm();
                prop_assert!(err < 0.01, "{:?}: error {} mm", method, err);
            }
        }

        /// Whatever the timestamps (repeated, out of order, huge), no predictor ever produces a
        /// non-finite number.
        #[test]
        fn arbitrary_timestamps_never_give_nan(
            times in prop::collection::vec(0u64..2_000_000_000, 1..20),
            repeat in prop::collection::vec(any::<bool>(), 20),
        ) {
            for method in ALL {
                let mut f = predictor(method);
                let mut last = 0;
                for (i, t) in times.iter().enumerate() {
                    let t = if repeat[i] { last } else { *t };
                    last = t;
                    f.update(t, Point3::new(i as f64, -(i as f64), 2.0 * i as f64));
                    if let Some(p) = f.predict(t + 50 * MS) {
                        prop_assert!(p.point_mm.coords.iter().all(|c| c.is_finite()), "{:?}", method);
                        prop_assert!(p.velocity_mm_s.iter().all(|c| c.is_finite()), "{:?}", method);
                    }
                }
            }
        }
    }

    /// With measurement noise σ = 2 mm on a target at 300 mm/s seen every 33 ms, predicting
    /// 60 ms ahead (one bridge latency): RMS error over frames 30–600 (after convergence).
    ///
    /// Measured (this seed, default gains): Kalman 2.8 mm, alpha-beta 4.3 mm, linear 11.8 mm
    /// (the two-point difference amplifies noise: `σ_v = √2·σ/Δt ≈ 86 mm/s`, 5 mm over 60 ms
    /// on top of the 2 mm of the point itself, per axis).
    #[test]
    fn filters_beat_the_two_point_difference_under_noise() {
        let (p0, v) = (
            Point3::new(100.0, -50.0, 900.0),
            Vector3::new(300.0, 0.0, -100.0),
        );
        let sigma_mm = 2.0;
        let period_ns = 33 * MS;
        let ahead_ns = 60 * MS;
        let rms_of = |method: Predictor| {
            let mut f = predictor(method);
            let mut noise = Noise(0x2545_f491_4f6c_dd1d);
            let (mut sq, mut n) = (0.0, 0);
            for k in 1..=600u64 {
                let t = k * period_ns;
                f.update(t, along(p0, v, t) + noise.vector(sigma_mm));
                if k >= 30 {
                    let p = f.predict(t + ahead_ns).unwrap();
                    sq += (p.point_mm - along(p0, v, t + ahead_ns)).norm_squared();
                    n += 1;
                }
            }
            (sq / n as f64).sqrt()
        };
        let (kalman, alpha_beta, linear) = (
            rms_of(Predictor::Kalman),
            rms_of(Predictor::AlphaBeta),
            rms_of(Predictor::Linear),
        );
        println!(
            "RMS error 60 ms ahead: kalman {kalman:.2} mm, alpha-beta {alpha_beta:.2} mm, linear {linear:.2} mm"
        );
        assert!(kalman < 4.0, "kalman {kalman}");
        assert!(alpha_beta < 6.0, "alpha-beta {alpha_beta}");
        assert!(kalman < 0.5 * linear && alpha_beta < 0.5 * linear);
    }

    /// A step change of velocity (the target starts moving): bounded lag, then convergence.
    #[test]
    fn filters_follow_a_velocity_change() {
        for method in [Predictor::Kalman, Predictor::AlphaBeta, Predictor::Linear] {
            let mut f = predictor(method);
            let v = Vector3::new(0.0, 0.0, 200.0);
            let truth = |t: u64| {
                let t0 = 1000 * MS;
                Point3::new(0.0, 0.0, 500.0) + v * (t.saturating_sub(t0) as f64 * 1e-9)
            };
            let mut t = 0;
            while t < 3000 * MS {
                t += 33 * MS;
                f.update(t, truth(t));
            }
            let p = f.predict(t + 60 * MS).unwrap();
            let err = (p.point_mm - truth(t + 60 * MS)).norm();
            assert!(err < 0.5, "{method:?}: {err} mm two seconds after the step");
            assert!(
                (p.velocity_mm_s - v).norm() < 2.0,
                "{method:?}: {}",
                p.velocity_mm_s
            );
        }
    }

    #[test]
    fn none_returns_the_last_measurement() {
        let mut f = predictor(Predictor::None);
        assert_eq!(f.predict(0), None);
        f.update(10 * MS, Point3::new(1.0, 2.0, 3.0));
        f.update(20 * MS, Point3::new(4.0, 5.0, 6.0));
        let p = f.predict(80 * MS).unwrap();
        assert_eq!(p.point_mm, Point3::new(4.0, 5.0, 6.0));
        assert_eq!(p.velocity_mm_s, Vector3::zeros());
        assert!(!p.velocity_valid);
        assert_eq!(f.method(), Predictor::None);
    }

    #[test]
    fn no_data_means_no_prediction_and_one_point_no_velocity() {
        for method in ALL {
            let mut f = predictor(method);
            assert_eq!(f.predict(123), None, "{method:?}");
            assert_eq!(f.last_update_ns(), None);
            f.update(100 * MS, Point3::new(1.0, 2.0, 3.0));
            let p = f.predict(150 * MS).unwrap();
            assert_eq!(p.point_mm, Point3::new(1.0, 2.0, 3.0), "{method:?}");
            assert!(!p.velocity_valid, "{method:?}");
            f.reset();
            assert_eq!(f.predict(150 * MS), None);
        }
    }

    #[test]
    fn predictions_time_out_after_max_extrapolation() {
        for method in ALL {
            let cfg = config(method)
                .with_max_extrapolation(Duration::from_millis(300))
                .unwrap();
            let mut f = MotionPredictor::new(&cfg);
            assert_eq!(f.max_extrapolation_ns(), 300 * MS);
            f.update(1000 * MS, Point3::new(0.0, 0.0, 500.0));
            f.update(1033 * MS, Point3::new(0.0, 0.0, 510.0));
            assert!(f.predict(1333 * MS).is_some(), "{method:?}");
            assert_eq!(f.predict(1333 * MS + 1), None, "{method:?}: lost");
            assert_eq!(f.predict(700 * MS), None, "{method:?}: far in the past");
            // A measurement after the gap restarts the track: no velocity across it.
            assert_eq!(
                f.update(2000 * MS, Point3::new(0.0, 0.0, 900.0)),
                UpdateOutcome::Restarted
            );
            let p = f.predict(2000 * MS).unwrap();
            assert!(!p.velocity_valid, "{method:?}");
            assert_eq!(p.point_mm, Point3::new(0.0, 0.0, 900.0));
        }
    }

    #[test]
    fn retuning_keeps_the_track_of_the_same_method_and_starts_anew_for_another() {
        let feed = |f: &mut MotionPredictor, from: u64| {
            for k in from..from + 3 {
                // Accelerating, so that the gains matter.
                f.update(k * 100 * MS, Point3::new(10.0 * (k * k) as f64, 0.0, 500.0));
            }
        };
        let ab = config(Predictor::AlphaBeta);
        let mut f = MotionPredictor::new(&ab);
        feed(&mut f, 0);
        // New gains: the track goes on (its last measurement is still there) ...
        let stiffer = ab.with_alpha_beta(0.9, 0.6).unwrap();
        f.retune(&stiffer);
        assert_eq!(f.last_update_ns(), Some(200 * MS));
        assert!(f.predict(250 * MS).unwrap().velocity_valid);
        // ... and the next measurement is filed with them.
        let mut same_track = f.clone();
        let mut old_gains = MotionPredictor::new(&ab);
        feed(&mut old_gains, 0);
        feed(&mut same_track, 3);
        feed(&mut old_gains, 3);
        assert_ne!(
            same_track.predict(500 * MS).unwrap().point_mm,
            old_gains.predict(500 * MS).unwrap().point_mm
        );
        // Another method: a new track.
        f.retune(&config(Predictor::Kalman));
        assert_eq!((f.method(), f.last_update_ns()), (Predictor::Kalman, None));
    }

    #[test]
    fn equal_timestamps_do_not_divide_by_zero() {
        for method in ALL {
            let mut f = predictor(method);
            assert_eq!(
                f.update(50 * MS, Point3::new(0.0, 0.0, 500.0)),
                UpdateOutcome::Accepted
            );
            assert_eq!(
                f.update(50 * MS, Point3::new(0.0, 0.0, 502.0)),
                UpdateOutcome::SameInstant
            );
            let p = f.predict(60 * MS).unwrap();
            assert!(!p.velocity_valid, "{method:?}: one instant is no velocity");
            assert!(
                p.point_mm
                    .coords
                    .iter()
                    .chain(p.velocity_mm_s.iter())
                    .all(|c| c.is_finite())
            );
            assert!(
                (p.point_mm.z - 500.0).abs() <= 2.0 + 1e-9,
                "{method:?}: {}",
                p.point_mm
            );
            // Then moving on normally, and a repeat of the newest instant.
            f.update(100 * MS, Point3::new(0.0, 0.0, 510.0));
            f.update(100 * MS, Point3::new(0.0, 0.0, 510.0));
            let p = f.predict(100 * MS).unwrap();
            assert!(p.velocity_mm_s.iter().all(|c| c.is_finite()), "{method:?}");
            assert_eq!(p.velocity_valid, method != Predictor::None, "{method:?}");
        }
    }

    #[test]
    fn linear_repeat_of_the_newest_instant_replaces_it() {
        let mut f = predictor(Predictor::Linear);
        f.update(0, Point3::new(0.0, 0.0, 0.0));
        f.update(100 * MS, Point3::new(10.0, 0.0, 0.0));
        f.update(100 * MS, Point3::new(20.0, 0.0, 0.0));
        let p = f.predict(100 * MS).unwrap();
        assert_eq!(p.point_mm, Point3::new(20.0, 0.0, 0.0));
        assert!((p.velocity_mm_s.x - 200.0).abs() < 1e-9);
    }

    #[test]
    fn out_of_order_and_non_finite_measurements_are_ignored() {
        for method in ALL {
            let mut f = predictor(method);
            f.update(100 * MS, Point3::new(1.0, 0.0, 0.0));
            f.update(200 * MS, Point3::new(2.0, 0.0, 0.0));
            let before = f.predict(250 * MS);
            assert_eq!(
                f.update(150 * MS, Point3::new(99.0, 0.0, 0.0)),
                UpdateOutcome::Stale
            );
            assert_eq!(
                f.update(300 * MS, Point3::new(f64::NAN, 0.0, 0.0)),
                UpdateOutcome::NotFinite
            );
            assert!(!UpdateOutcome::Stale.was_used() && UpdateOutcome::SameInstant.was_used());
            assert_eq!(f.predict(250 * MS), before, "{method:?}");
            assert_eq!(f.last_update_ns(), Some(200 * MS));
        }
    }

    #[test]
    fn reprojection_uses_the_full_camera_model() {
        let rig = StereoRig::thesis();
        let p = Point3::new(200.0, 80.0, 700.0);
        let u = reproject_column_px(&rig.left, &p).unwrap();
        assert_eq!(u, rig.left.project(&p).unwrap().u);
        // Barrel distortion pulls the column towards the centre compared with the thesis's
        // pinhole `Ĉ_T = f_L·x̂/ẑ` (plus the principal point).
        let pinhole = rig.left.cx_px + rig.left.fx_px * p.x / p.z;
        assert!(u < pinhole - 5.0, "{u} vs {pinhole}");
        assert_eq!(
            reproject_column_px(&rig.left, &Point3::new(0.0, 0.0, -5.0)),
            None
        );
        let arm = rig.to_arm(&p);
        assert!((left_column_of_arm_point_px(&rig, &arm).unwrap() - u).abs() < 1e-9);
    }
}
