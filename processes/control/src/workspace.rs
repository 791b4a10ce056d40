//! The workspace function and cooperative task sharing (thesis §7.5, eq 7.49–7.56, Table 7.3,
//! SPEC §7).
//!
//! A change `Δx` of the target's distance can be taken up by the platform (driving) or by the
//! arm (extending). The thesis shares it with `α = exp(−x_i/(r/5))`: close to the arm base the
//! arm takes most of it, beyond the workspace limit `r` the platform takes all of it
//! (eq 7.51–7.54). Eq 7.55–7.56 give the platform `(1 − α)·Δx` and the arm `α·Δx`.
//!
//! # How the share is realised
//!
//! The arm tracks the instantaneous target by IK, so it takes whatever the platform has not
//! (yet) covered; the platform is given the speed `v = (1 − α)·Δx_i/Δt` (eq 7.55 divided by
//! the time between the two measurements, forward positive). Once the platform has moved, the
//! arm is left with the `α` share. [`CooperativeShare`] computes `v`.
//!
//! `Δx_i` must be the change of the *target's* distance, not of the measured distance: vision
//! measures the target relative to the robot, so the platform's own travel shows up in
//! `x_i` too. Used raw, the law would feed the platform's motion back into itself and settle
//! at `(1 − α)/(2 − α)` of the target's speed (about half) instead of `(1 − α)`. The previous
//! measurement is therefore moved into the current robot frame by the platform's travel
//! between the two capture times, integrated from the commands this controller issued
//! ([`CommandOdometer`]). The rotation by the angular law over one vision period is ignored
//! (it is a second-order change of the distance).

use nalgebra::Point3;

/// The workspace function (eq 7.52/7.54): `α = exp(−x_i/(r/5))`, in (0, 1].
///
/// `x_i` below zero is treated as zero (α = 1); a non-finite `x_i` or a non-positive limit
/// gives 0 (all to the platform, which then does nothing without a finite `Δx`).
pub fn workspace_alpha(distance_mm: f64, workspace_limit_mm: f64) -> f64 {
    if !(distance_mm.is_finite() && workspace_limit_mm.is_finite() && workspace_limit_mm > 0.0) {
        return 0.0;
    }
    (-distance_mm.max(0.0) / (workspace_limit_mm / 5.0)).exp()
}

/// Eq 7.53: `x_i = sqrt(x_T² + y_T²)`, the target's distance from the arm base in the arm
/// plane (`Fm` x forward, y up), mm.
pub fn arm_plane_distance_mm(target_arm_mm: &Point3<f64>) -> f64 {
    target_arm_mm.x.hypot(target_arm_mm.y)
}

/// One change of target distance split between platform and arm (eq 7.49–7.50).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Share {
    /// The platform's part `(1 − α)·Δx` (eq 7.55), mm.
    pub platform_mm: f64,
    /// The arm's part `α·Δx` (eq 7.56), mm.
    pub arm_mm: f64,
}

/// Splits `delta_mm` with the workspace function's `alpha` (eq 7.55–7.56).
pub fn share(delta_mm: f64, alpha: f64) -> Share {
    Share {
        platform_mm: (1.0 - alpha) * delta_mm,
        arm_mm: alpha * delta_mm,
    }
}

/// Capacity of [`CommandOdometer`]: enough for several vision periods at any control rate the
/// pipeline runs (128 × 20 ms = 2.56 s); older captures are clamped to the oldest entry.
const ODOMETER_CAPACITY: usize = 128;

/// Dead reckoning of the *commanded* forward speed: how far the platform was told to travel
/// between two instants. Fixed capacity, allocation free.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandOdometer {
    /// `(t_ns, travel at t_ns in mm, speed commanded from t_ns in mm/s)`, a ring.
    entries: [(u64, f64, f64); ODOMETER_CAPACITY],
    len: usize,
    head: usize,
}

impl Default for CommandOdometer {
    fn default() -> Self {
        Self {
            entries: [(0, 0.0, 0.0); ODOMETER_CAPACITY],
            len: 0,
            head: 0,
        }
    }
}

impl CommandOdometer {
    /// Records that from `now_ns` on the platform is commanded `forward_mm_s`. Calls must come
    /// in time order; an earlier time is ignored.
    pub fn record(&mut self, now_ns: u64, forward_mm_s: f64) {
        let v = if forward_mm_s.is_finite() {
            forward_mm_s
        } else {
            0.0
        };
        if self.newest().is_some_and(|&(t_last, _, _)| now_ns < t_last) {
            return;
        }
        let s = self.travel_at_mm(now_ns);
        self.head = (self.head + 1) % ODOMETER_CAPACITY;
        self.entries[self.head] = (now_ns, s, v);
        self.len = (self.len + 1).min(ODOMETER_CAPACITY);
    }

    fn newest(&self) -> Option<&(u64, f64, f64)> {
        (self.len > 0).then(|| &self.entries[self.head])
    }

    /// Commanded travel since the first record, at `t_ns`, mm (piecewise-constant speeds,
    /// extrapolated past the newest record, clamped before the oldest kept one).
    pub fn travel_at_mm(&self, t_ns: u64) -> f64 {
        let mut oldest = None;
        for i in 0..self.len {
            let idx = (self.head + ODOMETER_CAPACITY - i) % ODOMETER_CAPACITY;
            let (t, s, v) = self.entries[idx];
            if t <= t_ns {
                return s + v * (t_ns - t) as f64 * 1e-9;
            }
            oldest = Some(s);
        }
        oldest.unwrap_or(0.0)
    }

    /// Commanded travel from `from_ns` to `to_ns`, mm.
    pub fn travel_between_mm(&self, from_ns: u64, to_ns: u64) -> f64 {
        self.travel_at_mm(to_ns) - self.travel_at_mm(from_ns)
    }
}

/// A target measurement as the sharing law sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Identifies the measurement (frame sequence and capture time): the same measurement seen
    /// on several control ticks counts once.
    pub key: (u64, u64),
    /// The instant the measurement represents, ns.
    pub time_ns: u64,
    /// The target in `Fm`, mm.
    pub target_arm_mm: Point3<f64>,
}

/// The platform's share of the target's distance changes (eq 7.53–7.55) as a speed.
#[derive(Debug, Clone, PartialEq)]
pub struct CooperativeShare {
    workspace_limit_mm: f64,
    max_speed_mm_s: f64,
    odometer: CommandOdometer,
    last: Option<Measurement>,
    speed_mm_s: f64,
    alpha: f64,
}

impl CooperativeShare {
    /// Sharing with workspace limit `r` (Table 7.3: 600 mm); the platform speed it asks for is
    /// clamped to `±max_speed_mm_s` (`w_max`).
    pub fn new(workspace_limit_mm: f64, max_speed_mm_s: f64) -> Self {
        Self {
            workspace_limit_mm,
            max_speed_mm_s,
            odometer: CommandOdometer::default(),
            last: None,
            speed_mm_s: 0.0,
            alpha: 0.0,
        }
    }

    /// Clamps the platform speed it asks for to `±max_speed_mm_s` from now on (a change made
    /// while running); what it measured so far is kept.
    pub fn set_max_speed_mm_s(&mut self, max_speed_mm_s: f64) {
        self.max_speed_mm_s = max_speed_mm_s;
    }

    /// Records the forward speed this tick's command gives the platform (whatever law chose
    /// it), so that later distance changes can be corrected for the platform's own travel.
    pub fn record_command(&mut self, now_ns: u64, forward_mm_s: f64) {
        self.odometer.record(now_ns, forward_mm_s);
    }

    /// Forgets the last measurement and the speed held from it (after a loss of the target:
    /// a distance change across the gap says nothing reliable).
    pub fn reset(&mut self) {
        self.last = None;
        self.speed_mm_s = 0.0;
    }

    /// The `α` of the latest new measurement.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// Feeds a measurement; returns the platform speed `v = (1 − α)·Δx_i/Δt`, mm/s, forward
    /// positive, held between new measurements. The first measurement (after `new` or
    /// [`CooperativeShare::reset`]) gives 0: there is no change to share yet.
    pub fn update(&mut self, m: &Measurement) -> f64 {
        if self.last.is_some_and(|l| l.key == m.key) {
            return self.speed_mm_s;
        }
        let x_i = arm_plane_distance_mm(&m.target_arm_mm);
        if let Some(prev) = self.last
            && m.time_ns > prev.time_ns
            && x_i.is_finite()
        {
            let dt_s = (m.time_ns - prev.time_ns) as f64 * 1e-9;
            // The previous target seen from where the platform is now.
            let travel = self.odometer.travel_between_mm(prev.time_ns, m.time_ns);
            let p = prev.target_arm_mm;
            let prev_now = (p.x - travel).hypot(p.y);
            let delta = x_i - prev_now;
            self.alpha = workspace_alpha(x_i, self.workspace_limit_mm);
            let v = share(delta, self.alpha).platform_mm / dt_s;
            self.speed_mm_s = if v.is_finite() {
                v.clamp(-self.max_speed_mm_s, self.max_speed_mm_s)
            } else {
                0.0
            };
        }
        self.last = Some(*m);
        self.speed_mm_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Fig 7.23: at x = 200 mm with r = 600 mm, α = e^(−5/3) = 0.1889 (the caption's 0.1989 is
    /// a typo of it, and 0.8111 is 1 − 0.1889).
    #[test]
    fn alpha_at_200_mm_is_0_1889() {
        let a = workspace_alpha(200.0, 600.0);
        assert!((a - 0.1889).abs() < 1e-4, "{a}");
        let s = share(10.0, a);
        assert!((s.platform_mm - 8.111).abs() < 1e-3 && (s.arm_mm - 1.889).abs() < 1e-3);
    }

    #[test]
    fn alpha_limits() {
        assert_eq!(workspace_alpha(0.0, 600.0), 1.0);
        assert_eq!(workspace_alpha(-5.0, 600.0), 1.0);
        assert!(workspace_alpha(600.0, 600.0) < 0.007); // e^-5: "α ≈ 0 for x > r"
        assert_eq!(workspace_alpha(f64::NAN, 600.0), 0.0);
        assert_eq!(workspace_alpha(100.0, 0.0), 0.0);
    }

    #[test]
    fn arm_plane_distance_is_eq_7_53() {
        assert_eq!(
            arm_plane_distance_mm(&Point3::new(300.0, -400.0, 999.0)),
            500.0
        );
    }

    proptest! {
        /// The two shares always add up to the change (eq 7.49–7.50) and α stays in (0, 1].
        #[test]
        fn shares_add_up(x in 0.0f64..5000.0, dx in -500.0f64..500.0) {
            let a = workspace_alpha(x, 600.0);
            prop_assert!(a > 0.0 && a <= 1.0);
            let s = share(dx, a);
            prop_assert!((s.platform_mm + s.arm_mm - dx).abs() < 1e-9);
        }
    }

    #[test]
    fn odometer_integrates_piecewise_constant_speeds() {
        let mut o = CommandOdometer::default();
        o.record(1_000_000_000, 100.0);
        o.record(1_500_000_000, -20.0);
        assert!((o.travel_between_mm(1_000_000_000, 1_500_000_000) - 50.0).abs() < 1e-9);
        assert!((o.travel_between_mm(1_250_000_000, 2_000_000_000) - (25.0 - 10.0)).abs() < 1e-9);
        // Before the first record: clamped.
        assert!((o.travel_between_mm(0, 1_000_000_000)).abs() < 1e-9);
        // An out-of-order record is ignored.
        o.record(1_200_000_000, 1e6);
        assert!((o.travel_at_mm(2_000_000_000) - 40.0).abs() < 1e-9);
    }

    #[test]
    fn odometer_ring_keeps_the_newest_entries() {
        let mut o = CommandOdometer::default();
        for k in 0..1000u64 {
            o.record(k * 10_000_000, 50.0); // 10 ms ticks at 50 mm/s
        }
        let t = 999 * 10_000_000;
        assert!((o.travel_between_mm(t - 500_000_000, t) - 25.0).abs() < 1e-6);
    }

    fn m(seq: u64, t_s: f64, x: f64, y: f64) -> Measurement {
        let t = (t_s * 1e9) as u64;
        Measurement {
            key: (seq, t),
            time_ns: t,
            target_arm_mm: Point3::new(x, y, 0.0),
        }
    }

    #[test]
    fn platform_speed_is_the_one_minus_alpha_share_of_the_target_motion() {
        let mut c = CooperativeShare::new(600.0, 100.0);
        // Target at 200 mm (α = 0.1889), moving away 18 mm in 0.18 s: 100 mm/s, platform still.
        assert_eq!(c.update(&m(1, 1.0, 200.0, 0.0)), 0.0);
        c.record_command(1_000_000_000, 0.0);
        let v = c.update(&m(2, 1.18, 218.0, 0.0));
        let expected = (1.0 - workspace_alpha(218.0, 600.0)) * 18.0 / 0.18;
        assert!((v - expected).abs() < 1e-9, "{v} vs {expected}");
        // The same measurement again: speed held, not recomputed.
        assert_eq!(c.update(&m(2, 1.18, 218.0, 0.0)), v);
    }

    #[test]
    fn platform_travel_is_not_mistaken_for_target_motion() {
        let mut c = CooperativeShare::new(600.0, 100.0);
        c.update(&m(1, 1.0, 400.0, -100.0));
        // The platform drove 9 mm toward a static target: it now measures 9 mm closer.
        c.record_command(1_000_000_000, 50.0);
        let v = c.update(&m(2, 1.18, 391.0, -100.0));
        assert!(v.abs() < 1e-9, "{v}");
        // Without the correction the same data would have read as the target approaching.
        let mut raw = CooperativeShare::new(600.0, 100.0);
        raw.update(&m(1, 1.0, 400.0, -100.0));
        assert!(raw.update(&m(2, 1.18, 391.0, -100.0)) < -30.0);
    }

    #[test]
    fn platform_speed_is_clamped_and_reset() {
        let mut c = CooperativeShare::new(600.0, 100.0);
        c.update(&m(1, 1.0, 400.0, 0.0));
        assert_eq!(c.update(&m(2, 1.1, 100.0, 0.0)), -100.0);
        c.reset();
        assert_eq!(c.update(&m(3, 1.2, 300.0, 0.0)), 0.0);
    }
}
