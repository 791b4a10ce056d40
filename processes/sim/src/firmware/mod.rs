//! The servo nodes' embedded control laws, as the PIC firmware runs them.
//!
//! Four servo nodes run one loop each (SPEC §1): the two wheels a velocity PI (eq 6.9, Table
//! 7.2: `Kp 400, Ki 10`), the two links either a position PI (eq 6.9: `Kp 1200, Ki 4` and
//! `Kp 1400, Ki 6`) or the thesis's model-based P law with a gravity/spring bias (eq 7.47–7.48).
//! This module is those laws and nothing else: no physics, no serial protocol, no I/O.
//!
//! - [`PiLaw`]: `u(k) = Kp·e(k) + Ki·Σe(i)` with anti-windup;
//! - [`PBiasLaw`]: `u = Kp·e + u_bias^±(θ)` with the bias lines in Q16 ([`BiasLineQ16`]);
//! - [`JointServo`]: one link's node holding both laws, the active one chosen at run time by
//!   [`JointLaw`](momac_types::msg::JointLaw) as the PC relays it, and the wiring
//!   [`MotorPolarity`] of its motor;
//! - [`ServoLaw`]: the `step`/`reset` interface all three share;
//! - [`pwm`]: signed effort ↔ duty slots ↔ volts.
//!
//! # Fixed-point conventions
//!
//! The loop is integer arithmetic only, as on a 16/32-bit PIC: `int` (i16) for positions and
//! efforts, `long` (i32) for products and sums. Floats appear only at construction (the bias
//! lines come from the config as `f64`) and in the PWM-to-volts conversion the physics uses.
//!
//! - **Error**: `e = reference − measured` in ADC counts, clamped to ±[`ERROR_LIMIT_COUNTS`]
//!   (1023, the span of the 10-bit ADC). Positions never exceed it; for the velocity loop it is
//!   far beyond saturation for any useful gain (`Kp ≥ 128` saturates ±512 before ±1023 counts).
//! - **Gains** are integers "per 256" (Q8): the effort is first formed in Q8,
//!   `Kp·e + Ki·Σe` (PI) or `Kp·e + 256·u_bias` (P + bias), then scaled by 2⁻[`GAIN_SHIFT`].
//!   The thesis says the PIC used fixed point, "multiplying or dividing the real number with
//!   fixed value like 2ⁿ" (§2), and gives integer gains but not `n`; 2⁻⁸ is `momac-types`'
//!   `PiGains` convention. With it `Kp 1200` is 4.7 PWM counts per count of error, saturating
//!   ±512 at 109 counts (≈ 0.95 rad of link 1 by eq 6.10).
//! - **Rounding**: to the nearest count, ties away from zero ([`round_q8`]), not a bare
//!   `>> 8`. A bare arithmetic shift floors, so the law would not be odd-symmetric (`e = −1`
//!   with `Kp = 128` would give −1, `e = +1` would give 0: a one-count bias towards negative
//!   effort); truncation toward zero (C's `/ 256`) is symmetric but up to a whole count off.
//!   Nearest rounding is both symmetric and within ½ count of the real-valued law, which is what
//!   lets the P + bias law match the thesis's float formula within one count. On a PIC it is an
//!   add and a shift on the magnitude.
//! - **Saturation**: the rounded effort is clamped to ±`pwm_limit` (1..=512 counts, validated;
//!   ±512 is ±12 V).
//! - **Overflow**: `|e| ≤ 1023 < 2¹⁰` and `0 ≤ Kp ≤ MAX_GAIN = 2²⁰` give `|Kp·e| < 2³⁰`; the
//!   integrator clamp keeps `|Ki·Σe| ≤ 256·512 = 2¹⁷`; the bias is at most
//!   [`MAX_BIAS_COUNTS`]·256 < 2²³ in Q8. Every sum therefore stays below 2³¹: plain 32-bit
//!   arithmetic, no i64 and no wrapping, checked at compile time for the constants and by
//!   property tests (debug builds trap on overflow) for every input and gain in range.

mod p_bias;
mod pi;
pub mod pwm;
mod servo;

#[cfg(test)]
mod plant;

pub use p_bias::{BiasLineQ16, PBiasLaw};
pub use pi::PiLaw;
pub use pwm::{
    EFFORT_MAX_COUNTS, PWM_SLOTS, PWM_ZERO_SLOTS, SUPPLY_VOLTS, duty_slots_from_effort,
    effort_from_duty_slots, volts_from_duty_slots, volts_from_effort,
};
pub use servo::{JointServo, LinkGainError};

/// Which way a link's motor turns its potentiometer: a fact of the wiring, which the node's
/// firmware is built for.
///
/// The feedback terms of the link laws (the PI, and the `Kp·e` of P + bias) are computed in the
/// laws' convention — a positive error `e = reference − measured` asks for a higher count —
/// and multiplied by [`sign`](Self::sign) to give the PWM effort. The bias lines of eq
/// 7.40–7.43 are *not*: they were identified as raw duties (fig 7.17–7.18: raise the duty
/// until the link moves), so they already carry the wiring.
///
/// The thesis's lines say its links were [`Reversed`](Self::Reversed): `u⁺` (the duty that
/// starts the count rising) lies below `u⁻` over the working range (eq 7.40–7.43; at 420
/// counts `u1⁺ = −162.8`, `u1⁻ = +101.4`). For a motor where +PWM raised the count, the duty
/// that raises it against a static load and static friction would be the *larger* one, whatever
/// the load; only a reversed motor makes `u⁺ < u⁻`. Printed with a [`Direct`](Self::Direct)
/// `Kp·e`, eq 7.47–7.48 would be positive feedback on such a motor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MotorPolarity {
    /// A positive effort drives the potentiometer count up.
    #[default]
    Direct,
    /// A positive effort drives the potentiometer count down.
    Reversed,
}

impl MotorPolarity {
    /// `+1` (direct) or `−1` (reversed): what the feedback terms are multiplied by.
    pub const fn sign(self) -> i32 {
        match self {
            Self::Direct => 1,
            Self::Reversed => -1,
        }
    }
}

use momac_types::geometry::arm::ADC_MAX_COUNTS;

/// The gains' fixed-point scale: efforts are formed in units of 2⁻⁸ PWM counts ("per 256").
pub const GAIN_SHIFT: u32 = 8;

/// 2^[`GAIN_SHIFT`]: a gain of `GAIN_SCALE` gives one PWM count per count of error.
pub const GAIN_SCALE: i32 = 1 << GAIN_SHIFT;

/// The largest accepted gain (`Kp`, `Ki`), the same as `momac_types::config::MAX_GAIN`: with
/// `|e| ≤ 1023` it keeps `Kp·e` below 2³⁰, leaving room for the integral or bias term in 31
/// bits.
pub const MAX_GAIN: i32 = 1 << 20;

/// The error is clamped to ± this many counts before it is multiplied (the ADC's span).
pub const ERROR_LIMIT_COUNTS: i32 = ADC_MAX_COUNTS as i32;

/// The largest PWM limit a law accepts: the PWM's 1024 slots hold ±512 around 512.
pub const PWM_LIMIT_MAX_COUNTS: i16 = EFFORT_MAX_COUNTS;

/// Fraction bits of the bias lines' slope and offset (Q16).
pub const BIAS_FRAC_BITS: u32 = 16;

/// The largest magnitude bound `|slope|·1023 + |offset|`, PWM counts, of a bias line: its Q16
/// evaluation `slope·θ + offset` must fit a 32-bit long (`32767·2¹⁶ < 2³¹`). Useful biases are
/// within ±512; the controller config accepts lines up to `16·1023 + 4096 = 20464`, inside it.
pub const MAX_BIAS_COUNTS: i32 = i16::MAX as i32;

// The overflow budget of the module docs, checked where the constants are defined.
const _: () = {
    let half_count_q8 = 1i64 << (GAIN_SHIFT - 1);
    let p_term = MAX_GAIN as i64 * ERROR_LIMIT_COUNTS as i64;
    assert!(p_term < 1 << 30);
    // PI: Kp·e + Ki·Σe with |Ki·Σe| ≤ 256·limit, plus the rounding half-count.
    let i_term = PWM_LIMIT_MAX_COUNTS as i64 * GAIN_SCALE as i64;
    assert!(p_term + i_term + half_count_q8 <= i32::MAX as i64);
    // The integrator's update Σe + e before its clamp (|Σe| ≤ 256·limit when Ki ≥ 1).
    assert!(i_term + ERROR_LIMIT_COUNTS as i64 <= i32::MAX as i64);
    // Q16 bias accumulator: the line's bound |s|·1023 + |o|, the slope's and offset's rounding
    // (½ LSB each, the slope's times 1023), and the half added when it is rounded (to Q8, or to
    // counts).
    let acc_q16 =
        ((MAX_BIAS_COUNTS as i64) << BIAS_FRAC_BITS) + (ERROR_LIMIT_COUNTS as i64 + 1) / 2;
    assert!(acc_q16 + (1 << (BIAS_FRAC_BITS - 1)) <= i32::MAX as i64);
    // P + bias: Kp·e + the Q8 bias, plus the rounding half-count.
    let bias_q8 = (acc_q16 >> (BIAS_FRAC_BITS - GAIN_SHIFT)) + 1;
    assert!(p_term + bias_q8 + half_count_q8 <= i32::MAX as i64);
};

/// Why a law's gains or limit cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GainError {
    /// A gain outside `0..=MAX_GAIN` (negative gains would be positive feedback; larger ones
    /// could overflow the 32-bit products).
    #[error("{gain} = {value} is outside 0..={MAX_GAIN}")]
    GainOutOfRange {
        /// Which gain (`kp`, `ki`).
        gain: &'static str,
        /// The rejected value.
        value: i32,
    },
    /// A PWM limit outside `1..=512` counts.
    #[error(
        "pwm_limit = {value} counts is outside 1..=512 (the PWM has 1024 slots, ±512 around 512)"
    )]
    PwmLimitOutOfRange {
        /// The rejected value.
        value: i16,
    },
    /// A bias line's slope or offset is NaN or infinite.
    #[error("{field} = {value} is not finite")]
    NonFinite {
        /// Which value (`bias_minus.slope`, …).
        field: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// A bias line's magnitude bound over the ADC range, `|slope|·1023 + |offset|`, exceeds
    /// [`MAX_BIAS_COUNTS`]: its Q16 evaluation would overflow 32 bits.
    #[error(
        "{field}: |slope|·1023 + |offset| = {reach_counts:.1} PWM counts exceeds \
         {MAX_BIAS_COUNTS} (its Q16 evaluation over 0..=1023 ADC counts would overflow 32 bits)"
    )]
    BiasOutOfRange {
        /// Which line (`bias_minus`, `bias_plus`).
        field: &'static str,
        /// `|slope|·1023 + |offset|`, PWM counts.
        reach_counts: f64,
    },
}

/// What a servo node runs every control period: a reference and a measurement in, a signed
/// PWM effort out. Implemented by [`PiLaw`], [`PBiasLaw`] and [`JointServo`], so a node (and
/// the simulator's physics) can drive any of them.
pub trait ServoLaw {
    /// One control period: the signed effort, PWM counts within ±`pwm_limit`, for a reference
    /// and a measurement in ADC counts (positions) or velocity counts (wheels). A positive
    /// error gives a non-negative proportional effort times the law's [`MotorPolarity`] sign
    /// ([`PiLaw`] has none: a velocity loop on back-EMF counts measures in the bridge's own
    /// sign, so its polarity is always direct).
    fn step(&mut self, reference_counts: i16, measured_counts: i16) -> i16;

    /// Forgets the loop's history (the PI integrator), as the node does on Stop, on a gain
    /// change and on switching laws.
    fn reset(&mut self);
}

/// Rounds a Q8 effort to whole PWM counts: nearest, ties away from zero, so that
/// `round_q8(−x) = −round_q8(x)`. `x` must not be `i32::MIN` (the laws' sums stay below 2³¹
/// in magnitude).
pub const fn round_q8(effort_q8: i32) -> i32 {
    round_shift(effort_q8, GAIN_SHIFT)
}

/// `x / 2^shift` rounded to nearest, ties away from zero (`0 < shift < 31`, `x ≠ i32::MIN`).
const fn round_shift(x: i32, shift: u32) -> i32 {
    let half = 1 << (shift - 1);
    if x >= 0 {
        (x + half) >> shift
    } else {
        -((-x + half) >> shift)
    }
}

/// `reference − measured`, clamped to ±[`ERROR_LIMIT_COUNTS`].
fn error_counts(reference_counts: i16, measured_counts: i16) -> i32 {
    (i32::from(reference_counts) - i32::from(measured_counts))
        .clamp(-ERROR_LIMIT_COUNTS, ERROR_LIMIT_COUNTS)
}

/// Clamps a rounded effort to ±`limit_counts` (≤ 512, so the cast is exact).
fn saturate(effort_counts: i32, limit_counts: i16) -> i16 {
    let limit = i32::from(limit_counts);
    effort_counts.clamp(-limit, limit) as i16
}

fn check_gain(gain: &'static str, value: i32) -> Result<i32, GainError> {
    if (0..=MAX_GAIN).contains(&value) {
        Ok(value)
    } else {
        Err(GainError::GainOutOfRange { gain, value })
    }
}

fn check_pwm_limit(value: i16) -> Result<i16, GainError> {
    if (1..=PWM_LIMIT_MAX_COUNTS).contains(&value) {
        Ok(value)
    } else {
        Err(GainError::PwmLimitOutOfRange { value })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn max_gain_matches_the_controller_config() {
        assert_eq!(i64::from(MAX_GAIN), momac_types::config::MAX_GAIN);
    }

    /// Nearest, ties away from zero — and not what a bare `>> 8` gives for negative values.
    #[test]
    fn rounding_is_nearest_ties_away_from_zero() {
        let cases = [
            (0, 0),
            (127, 0),
            (128, 1),
            (129, 1),
            (383, 1),
            (384, 2),
            (-127, 0),
            (-128, -1),
            (-129, -1),
            (-384, -2),
            (-1, 0),
        ];
        for (q8, counts) in cases {
            assert_eq!(round_q8(q8), counts, "round_q8({q8})");
        }
        // The arithmetic shift would floor: −1 >> 8 = −1, −128 >> 8 = −1, 128 >> 8 = 0.
        assert_eq!(-1 >> GAIN_SHIFT, -1);
        assert_ne!(round_q8(-1), -1 >> GAIN_SHIFT);
        assert_ne!(round_q8(128), 128 >> GAIN_SHIFT);
    }

    proptest! {
        /// Odd symmetry and the ½-count bound over the whole range the laws produce.
        #[test]
        fn rounding_is_symmetric_and_within_half_a_count(x in -(1i32 << 30)..(1 << 30)) {
            prop_assert_eq!(round_q8(-x), -round_q8(x));
            let exact = f64::from(x) / f64::from(GAIN_SCALE);
            prop_assert!((f64::from(round_q8(x)) - exact).abs() <= 0.5);
        }
    }

    #[test]
    fn error_is_clamped_to_the_adc_span() {
        assert_eq!(error_counts(1023, 0), 1023);
        assert_eq!(error_counts(0, 1023), -1023);
        assert_eq!(error_counts(i16::MAX, i16::MIN), ERROR_LIMIT_COUNTS);
        assert_eq!(error_counts(i16::MIN, i16::MAX), -ERROR_LIMIT_COUNTS);
        assert_eq!(error_counts(500, 420), 80);
    }

    #[test]
    fn limits_and_gains_are_range_checked() {
        assert_eq!(
            check_pwm_limit(0),
            Err(GainError::PwmLimitOutOfRange { value: 0 })
        );
        assert_eq!(
            check_pwm_limit(513),
            Err(GainError::PwmLimitOutOfRange { value: 513 })
        );
        assert_eq!(
            check_pwm_limit(-5),
            Err(GainError::PwmLimitOutOfRange { value: -5 })
        );
        assert_eq!(check_pwm_limit(512), Ok(512));
        assert_eq!(
            check_gain("kp", -1),
            Err(GainError::GainOutOfRange {
                gain: "kp",
                value: -1
            })
        );
        assert!(check_gain("ki", MAX_GAIN + 1).is_err());
        assert_eq!(check_gain("kp", MAX_GAIN), Ok(MAX_GAIN));
        assert_eq!(check_gain("kp", 0), Ok(0));
        let msg = check_gain("kp", -1).unwrap_err().to_string();
        assert_eq!(msg, format!("kp = -1 is outside 0..={MAX_GAIN}"));
    }
}
