//! The fixed-point PI of the servo nodes (eq 2.4 = eq 6.9).

use momac_types::config::PiGains;

use super::{
    GAIN_SCALE, GainError, ServoLaw, check_gain, check_pwm_limit, error_counts, round_q8, saturate,
};

/// The discrete PI every servo node runs in its PI mode (eq 6.9, `u(k) = Kp·e(k) + Ki·Σe(i)`,
/// the sum including the current error), in integer arithmetic with gains per 256:
///
/// `u(k) = sat(round((Kp·e(k) + Ki·Σe) / 256))`, `sat` = ±`pwm_limit`.
///
/// The wheels use it as a velocity loop (Table 7.2: `Kp 400, Ki 10`), the links as a position
/// loop on potentiometer counts (Table 7.2 PI: `Kp 1200, Ki 4` and `Kp 1400, Ki 6`).
///
/// # Anti-windup
///
/// The thesis saw the integrator's cost on the arm (§7.4, fig 7.15: oscillation, and a slow
/// build-up before a link breaks away). Two guards keep it bounded:
///
/// 1. **Conditional integration** (the "clamping" scheme): the error is not accumulated in a
///    period where accumulating it would leave the unsaturated effort beyond the limit *in the
///    error's direction*. A link held against an end stop or a load it cannot lift therefore
///    stops integrating as soon as the output saturates, and the overshoot after it is released
///    no longer grows with how long it was held.
/// 2. **Integrator clamp**: `|Σe| ≤ 256·pwm_limit / Ki`, so the integral term alone can never
///    exceed the limit (`|Ki·Σe| ≤ 256·pwm_limit`). This is what bounds the 32-bit sum for any
///    input sequence; with `Ki > 256·pwm_limit` it leaves no room at all and the law is pure P.
///
/// `Ki = 0` gives a pure proportional law (the integrator stays at zero).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PiLaw {
    kp: i32,
    ki: i32,
    limit_counts: i16,
    /// `256·limit / Ki`, count·periods (0 when `Ki = 0`).
    integrator_limit: i32,
    /// `Σe`, count·periods.
    integrator: i32,
}

impl PiLaw {
    /// A PI with `gains` (each 0..=[`MAX_GAIN`](super::MAX_GAIN)) saturating at
    /// ±`pwm_limit_counts` (1..=512), integrator cleared.
    pub fn new(gains: PiGains, pwm_limit_counts: i16) -> Result<Self, GainError> {
        let limit_counts = check_pwm_limit(pwm_limit_counts)?;
        let (kp, ki) = (check_gain("kp", gains.kp)?, check_gain("ki", gains.ki)?);
        let limit_q8 = i32::from(limit_counts) * GAIN_SCALE;
        let integrator_limit = if ki == 0 { 0 } else { limit_q8 / ki };
        Ok(Self {
            kp,
            ki,
            limit_counts,
            integrator_limit,
            integrator: 0,
        })
    }

    /// The gains.
    pub fn gains(&self) -> PiGains {
        PiGains {
            kp: self.kp,
            ki: self.ki,
        }
    }

    /// Changes the gains (validated as in [`new`](Self::new)) and clears the integrator: the
    /// old sum was accumulated for another `Ki` and would be a step in the effort. On an error
    /// the law is unchanged.
    pub fn set_gains(&mut self, gains: PiGains) -> Result<(), GainError> {
        *self = Self::new(gains, self.limit_counts)?;
        Ok(())
    }

    /// The saturation, PWM counts either side of zero.
    pub fn pwm_limit_counts(&self) -> i16 {
        self.limit_counts
    }

    /// The accumulated error `Σe`, count·periods.
    pub fn integrator_counts(&self) -> i32 {
        self.integrator
    }

    /// The integrator clamp `256·pwm_limit / Ki`, count·periods.
    pub fn integrator_limit_counts(&self) -> i32 {
        self.integrator_limit
    }

    /// `Kp·e + Ki·Σe` in Q8 (per 256 PWM counts). `|e| ≤ 1023` and the clamp on `Σe` keep it
    /// below 2³⁰ + 2¹⁷ (module docs).
    fn effort_q8(&self, error: i32, integrator: i32) -> i32 {
        self.kp * error + self.ki * integrator
    }
}

impl ServoLaw for PiLaw {
    fn step(&mut self, reference_counts: i16, measured_counts: i16) -> i16 {
        let e = error_counts(reference_counts, measured_counts);
        let limit_q8 = i32::from(self.limit_counts) * GAIN_SCALE;
        let candidate = (self.integrator + e).clamp(-self.integrator_limit, self.integrator_limit);
        let effort = self.effort_q8(e, candidate);
        // Compared in Q8, before rounding: exactly "the real-valued effort exceeds the limit".
        let winding_up = (effort > limit_q8 && e > 0) || (effort < -limit_q8 && e < 0);
        if !winding_up {
            self.integrator = candidate;
        }
        // The output is always the law evaluated with the integrator it keeps.
        saturate(
            round_q8(self.effort_q8(e, self.integrator)),
            self.limit_counts,
        )
    }

    fn reset(&mut self) {
        self.integrator = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::firmware::MAX_GAIN;
    use crate::firmware::plant::{IntegratorPlant, NaivePi, run};
    use proptest::prelude::*;

    const LINK1: PiGains = PiGains { kp: 1200, ki: 4 };
    const LINK2: PiGains = PiGains { kp: 1400, ki: 6 };
    const WHEEL: PiGains = PiGains { kp: 400, ki: 10 };

    fn pi(gains: PiGains) -> PiLaw {
        PiLaw::new(gains, 512).unwrap()
    }

    #[test]
    fn saturates_at_the_limit_with_the_error_sign() {
        let mut law = pi(LINK1);
        assert_eq!(law.step(1023, 0), 512);
        law.reset();
        assert_eq!(law.step(0, 1023), -512);
        law.reset();
        // (1200·100 + 4·100)/256 = 470.3: the first period's sum already holds e(1).
        assert_eq!(law.step(600, 500), 470);
        law.reset();
        assert_eq!(law.step(500, 600), -470);
        // A tighter limit.
        let mut law = PiLaw::new(LINK2, 300).unwrap();
        assert_eq!(law.step(1000, 0), 300);
        assert_eq!(law.step(0, 1000), -300);
        // Zero error, zero effort.
        let mut law = pi(WHEEL);
        assert_eq!(law.step(300, 300), 0);
    }

    #[test]
    fn is_odd_symmetric_from_rest() {
        for e in -1023i16..=1023 {
            let (mut up, mut down) = (pi(LINK2), pi(LINK2));
            assert_eq!(up.step(e, 0), -down.step(0, e), "e = {e}");
        }
    }

    #[test]
    fn the_first_step_is_eq_6_9() {
        // u(1) = (Kp·e + Ki·e) / 256, rounded: the sum includes the current error.
        let mut law = pi(PiGains { kp: 256, ki: 128 });
        assert_eq!(law.step(10, 0), 15); // (2560 + 1280)/256 = 15
        assert_eq!(law.integrator_counts(), 10);
        assert_eq!(law.step(10, 0), 20); // (2560 + 2560)/256 = 20
        assert_eq!(law.step(0, 0), 10); // (0 + 2560)/256 = 10
        law.reset();
        assert_eq!(law.integrator_counts(), 0);
        assert_eq!(law.step(0, 0), 0);
    }

    #[test]
    fn set_gains_resets_and_validates() {
        let mut law = pi(LINK1);
        law.step(520, 500);
        assert_ne!(law.integrator_counts(), 0);
        law.set_gains(LINK2).unwrap();
        assert_eq!(law.integrator_counts(), 0);
        assert_eq!(law.gains(), LINK2);
        let before = law.clone();
        assert!(law.set_gains(PiGains { kp: -1, ki: 0 }).is_err());
        assert_eq!(law, before);
    }

    #[test]
    fn bad_gains_are_rejected() {
        let kp = PiLaw::new(PiGains { kp: -1, ki: 4 }, 512).unwrap_err();
        assert_eq!(
            kp,
            GainError::GainOutOfRange {
                gain: "kp",
                value: -1
            }
        );
        let ki = PiLaw::new(
            PiGains {
                kp: 1200,
                ki: MAX_GAIN + 1,
            },
            512,
        )
        .unwrap_err();
        assert_eq!(
            ki,
            GainError::GainOutOfRange {
                gain: "ki",
                value: MAX_GAIN + 1
            }
        );
        assert_eq!(
            PiLaw::new(LINK1, 0).unwrap_err(),
            GainError::PwmLimitOutOfRange { value: 0 }
        );
        assert!(PiLaw::new(LINK1, 513).is_err());
        assert!(
            PiLaw::new(
                PiGains {
                    kp: MAX_GAIN,
                    ki: MAX_GAIN
                },
                512
            )
            .is_ok()
        );
    }

    #[test]
    fn the_integrator_clamp_is_the_limit_over_ki() {
        assert_eq!(pi(LINK1).integrator_limit_counts(), 512 * 256 / 4);
        assert_eq!(pi(WHEEL).integrator_limit_counts(), 512 * 256 / 10);
        assert_eq!(pi(PiGains { kp: 1200, ki: 0 }).integrator_limit_counts(), 0);
        // Ki beyond 256·limit: no room for any integral.
        assert_eq!(
            pi(PiGains { kp: 1, ki: 200_000 }).integrator_limit_counts(),
            0
        );
    }

    /// A link pulled down by a constant load (gravity, −100 PWM counts): P alone settles with
    /// the error that makes `Kp·e/256` lift the load (100·256/1200 ≈ 21 counts); the PI's
    /// integral takes the load over and the error goes to zero.
    #[test]
    fn integral_action_removes_a_constant_offset() {
        let plant = || IntegratorPlant::new(500.0, -100.0);
        let reference = 600;
        let (mut p_only, mut with_i) = (pi(PiGains { kp: 1200, ki: 0 }), pi(LINK1));

        let p_run = run(&mut p_only, plant(), reference, 4000);
        let tail = &p_run[3500..];
        for &x in tail {
            let e = f64::from(reference) - x;
            assert!((20.0..=23.0).contains(&e), "P alone: steady error {e}");
        }

        let pi_run = run(&mut with_i, plant(), reference, 4000);
        for &x in &pi_run[3500..] {
            let e = f64::from(reference) - x;
            assert!(e.abs() <= 1.0, "PI: steady error {e}");
        }
        // The integral holds the load: Ki·Σe/256 ≈ 100.
        let i_term = f64::from(LINK1.ki * with_i.integrator_counts()) / 256.0;
        assert!((i_term - 100.0).abs() <= 6.0, "integral term {i_term}");

        // Both link gain sets settle the same way.
        let pi_run = run(&mut pi(LINK2), plant(), reference, 4000);
        assert!(
            pi_run[3500..]
                .iter()
                .all(|&x| (f64::from(reference) - x).abs() <= 1.0)
        );
    }

    /// Overshoot after a link was held 50 counts short of its reference (an obstacle) for
    /// `hold` periods and then released; the naive (unguarded) PI's too.
    fn overshoot_after_hold(hold: usize) -> (f64, f64) {
        let reference = 600;
        let overshoot = |positions: Vec<f64>| {
            positions
                .iter()
                .map(|&x| x - f64::from(reference))
                .fold(0.0, f64::max)
        };
        let mut plant = IntegratorPlant::new(550.0, 0.0);
        plant.blocked_for = hold;
        let ours = overshoot(run(&mut pi(LINK1), plant.clone(), reference, hold + 3000));
        let naive = overshoot(run(
            &mut NaivePi::new(LINK1, 512),
            plant,
            reference,
            hold + 3000,
        ));
        (ours, naive)
    }

    /// Anti-windup: held 50 counts short (unsaturated P = 234 counts, so the integral builds up
    /// until the output saturates, then stops), the overshoot after release is ≈ 54 counts
    /// (asserted ≤ 60) whether the hold lasted 500 or 5000 periods; the naive PI's grows with
    /// the hold (≈ 76 counts after 500 periods, over 1000 after 5000). The same step without a
    /// hold overshoots ≈ 1.5 counts.
    #[test]
    fn anti_windup_bounds_the_overshoot_after_a_long_saturation() {
        let (fresh, _) = overshoot_after_hold(0);
        let (short, naive_short) = overshoot_after_hold(500);
        let (long, naive_long) = overshoot_after_hold(5000);
        assert!(fresh <= 3.0, "overshoot {fresh} without a hold");
        assert!(long <= 60.0, "overshoot {long} counts after a long hold");
        assert!(
            (long - short).abs() < 1.0,
            "overshoot grows with the hold: {short} → {long}"
        );
        assert!(naive_short > short, "naive {naive_short} vs {short}");
        assert!(naive_long > 1000.0, "naive PI overshoot only {naive_long}");
        assert!(long < naive_long / 10.0);
    }

    /// Saturated from the first period (a big step into an obstacle): nothing is integrated at
    /// all, so the response after release is the same as from a fresh start there.
    #[test]
    fn a_saturated_hold_integrates_nothing() {
        let mut law = pi(LINK1);
        for _ in 0..10_000 {
            assert_eq!(law.step(900, 200), 512);
        }
        assert_eq!(law.integrator_counts(), 0);
        for _ in 0..10_000 {
            assert_eq!(law.step(200, 900), -512);
        }
        assert_eq!(law.integrator_counts(), 0);
    }

    /// Float reference of the same law, to check the integer arithmetic against.
    struct FloatPi {
        kp: f64,
        ki: f64,
        limit: f64,
        sum_limit: f64,
        sum: f64,
    }

    impl FloatPi {
        fn new(gains: PiGains, limit: i16) -> Self {
            let (kp, ki, limit) = (f64::from(gains.kp), f64::from(gains.ki), f64::from(limit));
            let sum_limit = if ki == 0.0 {
                0.0
            } else {
                (256.0 * limit / ki).floor()
            };
            Self {
                kp: kp / 256.0,
                ki: ki / 256.0,
                limit,
                sum_limit,
                sum: 0.0,
            }
        }

        /// The real-valued effort, unrounded, saturated.
        fn step(&mut self, reference: i16, measured: i16) -> f64 {
            let e = (f64::from(reference) - f64::from(measured)).clamp(-1023.0, 1023.0);
            let candidate = (self.sum + e).clamp(-self.sum_limit, self.sum_limit);
            let u = self.kp * e + self.ki * candidate;
            if !((u > self.limit && e > 0.0) || (u < -self.limit && e < 0.0)) {
                self.sum = candidate;
            }
            (self.kp * e + self.ki * self.sum).clamp(-self.limit, self.limit)
        }
    }

    fn gains() -> impl Strategy<Value = PiGains> {
        (0..=MAX_GAIN, 0..=MAX_GAIN).prop_map(|(kp, ki)| PiGains { kp, ki })
    }

    proptest! {
        /// Any gains in 0..=MAX_GAIN, any limit, any positions (the ADC's 0..=1023 and beyond):
        /// no overflow (debug builds trap), output within the limit, the integral term within
        /// the limit.
        #[test]
        fn never_overflows_and_stays_within_the_limit(
            gains in gains(),
            limit in 1i16..=512,
            steps in prop::collection::vec((any::<i16>(), any::<i16>()), 1..200),
        ) {
            let mut law = PiLaw::new(gains, limit).unwrap();
            for (r, m) in steps {
                let u = law.step(r, m);
                prop_assert!(u.abs() <= limit);
                let i_term = i64::from(gains.ki) * i64::from(law.integrator_counts());
                prop_assert!(i_term.abs() <= 256 * i64::from(limit));
            }
        }

        /// The same with the thesis's gain sets and potentiometer readings.
        #[test]
        fn never_overflows_on_adc_readings(
            gains in prop::sample::select(vec![LINK1, LINK2, WHEEL]),
            steps in prop::collection::vec((0i16..=1023, 0i16..=1023), 1..400),
        ) {
            let mut law = pi(gains);
            for (r, m) in steps {
                prop_assert!(law.step(r, m).abs() <= 512);
            }
        }

        /// The integer law is the real-valued law rounded to the nearest count, step by step
        /// over a whole trajectory (the integrator's Σe is exact in both).
        #[test]
        fn agrees_with_the_float_reference(
            gains in (0..=4000i32, 0..=64i32).prop_map(|(kp, ki)| PiGains { kp, ki }),
            limit in 1i16..=512,
            steps in prop::collection::vec((0i16..=1023, 0i16..=1023), 1..300),
        ) {
            let mut fixed = PiLaw::new(gains, limit).unwrap();
            let mut float = FloatPi::new(gains, limit);
            for (r, m) in steps {
                let u = f64::from(fixed.step(r, m));
                let uf = float.step(r, m);
                prop_assert!((u - uf).abs() <= 0.5, "fixed {} vs float {}", u, uf);
                prop_assert_eq!(f64::from(fixed.integrator_counts()), float.sum);
            }
        }
    }
}
