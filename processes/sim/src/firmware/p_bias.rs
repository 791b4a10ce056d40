//! The thesis's model-based P law with gravity/spring bias (eq 7.40–7.48), in fixed point.

use momac_types::config::{BiasLine, PBiasGains};

use super::{
    BIAS_FRAC_BITS, ERROR_LIMIT_COUNTS, GAIN_SHIFT, GainError, MAX_BIAS_COUNTS, MotorPolarity,
    ServoLaw, check_gain, check_pwm_limit, error_counts, round_q8, round_shift, saturate,
};

/// One bias line `u = slope·θ + offset` (eq 7.40–7.43; θ in ADC counts, u in PWM counts) in
/// Q16: slope and offset are integers in units of 2⁻¹⁶ PWM counts, converted once from the
/// config's floats (rounded to nearest) so that the loop evaluates it with one 32-bit multiply
/// and add, as the node's PIC would.
///
/// θ is clamped to the ADC's 0..=1023 before it is multiplied: the lines were identified over
/// the potentiometer's range only, and the clamp is what bounds the product. Over that range
/// the Q16 line is within `½·2⁻¹⁶·1024 ≈ 0.008` PWM counts of the float line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BiasLineQ16 {
    slope_q16: i32,
    offset_q16: i32,
}

/// Field names of one line in errors.
struct LineNames {
    line: &'static str,
    slope: &'static str,
    offset: &'static str,
}

const MINUS: LineNames = LineNames {
    line: "bias_minus",
    slope: "bias_minus.slope",
    offset: "bias_minus.offset",
};
const PLUS: LineNames = LineNames {
    line: "bias_plus",
    slope: "bias_plus.slope",
    offset: "bias_plus.offset",
};
const SINGLE: LineNames = LineNames {
    line: "bias",
    slope: "bias.slope",
    offset: "bias.offset",
};

impl BiasLineQ16 {
    /// Converts a line to Q16. Rejects a non-finite slope or offset, and a line whose
    /// magnitude bound over θ = 0..=1023, `|slope|·1023 + |offset|`, exceeds
    /// [`MAX_BIAS_COUNTS`] PWM counts: the Q16 product `slope·θ`, and its sum with the offset,
    /// would not fit 32 bits. (The bound, not the line's value at its ends: the product alone
    /// must fit before the offset is added.)
    pub fn new(line: BiasLine) -> Result<Self, GainError> {
        Self::named(line, &SINGLE)
    }

    fn named(line: BiasLine, names: &LineNames) -> Result<Self, GainError> {
        for (field, value) in [(names.slope, line.slope), (names.offset, line.offset)] {
            if !value.is_finite() {
                return Err(GainError::NonFinite { field, value });
            }
        }
        let reach_counts = line.slope.abs() * f64::from(ERROR_LIMIT_COUNTS) + line.offset.abs();
        // Finite inputs: the bound is finite or +∞ (never NaN), so `>` catches overflow too.
        if reach_counts > f64::from(MAX_BIAS_COUNTS) {
            return Err(GainError::BiasOutOfRange {
                field: names.line,
                reach_counts,
            });
        }
        // |offset| ≤ 32767 and |slope| ≤ 32767/1023 < 33 here: both fit i32 in Q16.
        let scale = f64::from(1u32 << BIAS_FRAC_BITS);
        let q = Self {
            slope_q16: (line.slope * scale).round() as i32,
            offset_q16: (line.offset * scale).round() as i32,
        };
        debug_assert!(
            i64::from(q.slope_q16).abs() * i64::from(ERROR_LIMIT_COUNTS)
                + i64::from(q.offset_q16).abs()
                <= (i64::from(MAX_BIAS_COUNTS) << BIAS_FRAC_BITS) + 512,
            "Q16 bound"
        );
        Ok(q)
    }

    /// The mean of two lines, slope and offset each rounded to the nearest LSB (ties away
    /// from zero). Its magnitude bound is at most the larger of the two lines', so it is in
    /// range whenever they are.
    pub fn mean(a: Self, b: Self) -> Self {
        let half = |x: i32, y: i32| {
            let sum = i64::from(x) + i64::from(y);
            // |sum| ≤ 2·|i32::MAX|: the halved, rounded value fits i32.
            (if sum >= 0 {
                (sum + 1) / 2
            } else {
                (sum - 1) / 2
            }) as i32
        };
        Self {
            slope_q16: half(a.slope_q16, b.slope_q16),
            offset_q16: half(a.offset_q16, b.offset_q16),
        }
    }

    /// Slope, 2⁻¹⁶ PWM counts per ADC count.
    pub fn slope_q16(&self) -> i32 {
        self.slope_q16
    }

    /// Offset, 2⁻¹⁶ PWM counts.
    pub fn offset_q16(&self) -> i32 {
        self.offset_q16
    }

    /// The line this Q16 form stands for exactly (what the firmware really applies).
    pub fn line(&self) -> BiasLine {
        let scale = f64::from(1u32 << BIAS_FRAC_BITS);
        BiasLine {
            slope: f64::from(self.slope_q16) / scale,
            offset: f64::from(self.offset_q16) / scale,
        }
    }

    /// The bias at `theta_counts` (clamped to 0..=1023), Q16 PWM counts.
    pub fn bias_q16(&self, theta_counts: i16) -> i32 {
        let theta = i32::from(theta_counts).clamp(0, ERROR_LIMIT_COUNTS);
        self.slope_q16 * theta + self.offset_q16
    }

    /// The bias at `theta_counts`, rounded to Q8 (the gains' scale, to be added to `Kp·e`).
    pub fn bias_q8(&self, theta_counts: i16) -> i32 {
        round_shift(self.bias_q16(theta_counts), BIAS_FRAC_BITS - GAIN_SHIFT)
    }

    /// The bias at `theta_counts`, rounded to whole PWM counts (nearest, ties away from 0).
    pub fn bias_counts(&self, theta_counts: i16) -> i32 {
        round_shift(self.bias_q16(theta_counts), BIAS_FRAC_BITS)
    }
}

/// The model-based proportional law of eq 7.47–7.48 for one link:
///
/// `u = sat(round((Kp·e + 256·u_bias(θ)) / 256))`, `e = θ_r − θ_c`, `θ = θ_c`,
///
/// with `u_bias = u^+` for `e > 0` and `u^−` for `e < 0` (eq 7.40–7.43: the duty that just
/// starts the link moving in that direction from rest, against gravity and the springs at that
/// pose, fig 7.17–7.18), `Kp` per 256 as in the PI, and `sat` = ±`pwm_limit`. The thesis runs
/// it with `Kp 1200` (link 1) and `Kp 1400` (link 2). Stateless: no integrator to wind up,
/// which is why the thesis preferred it to the PI (§7.4).
///
/// # `e = 0`
///
/// Eq 7.47–7.48 leave `e = 0` undefined. Here it takes the **mean of both lines**,
/// `(u^+ + u^−)/2`. The two lines bound, at each pose, the band of efforts that leave the link
/// at rest (below `u^+`'s breakaway in one direction, short of `u^−`'s in the other); its centre
/// is the effort that balances the static (gravity + spring) load with neither friction
/// direction assumed, the farthest from either breakaway. A zero effort instead would let the
/// link sag wherever the static load exceeds static friction, turning a reached reference into
/// a limit cycle between the two lines. The mean line is the mean of the two Q16 lines
/// (slope and offset each rounded to the nearest LSB), so that the law is a function of its
/// Q16 lines alone and [`gains`](Self::gains) rebuilds it exactly.
///
/// # Polarity
///
/// On the thesis's lines `u^+` lies *below* `u^−` over most of the range (link 2 everywhere,
/// link 1 below θ ≈ 654 counts): the robot needed a more negative duty to move its count up
/// than to move it down, which only a motor wired so that +PWM drives the count *down* gives
/// ([`MotorPolarity`]). The lines are raw duties and are added as they are; the proportional
/// term is multiplied by the node's polarity,
///
/// `u = sat(round((p·Kp·e + 256·u_bias(θ)) / 256))`, `p = ±1`,
///
/// so that the feedback is negative on the robot the lines were identified on.
/// [`new`](Self::new) builds the law with [`MotorPolarity::Direct`] (`p = +1`, eq 7.47–7.48
/// exactly as printed); [`with_polarity`](Self::with_polarity) takes the wiring.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PBiasLaw {
    kp: i32,
    polarity: MotorPolarity,
    minus: BiasLineQ16,
    plus: BiasLineQ16,
    hold: BiasLineQ16,
    limit_counts: i16,
}

impl PBiasLaw {
    /// The law for `gains` (`kp` in 0..=[`MAX_GAIN`](super::MAX_GAIN); lines finite with
    /// `|slope|·1023 + |offset| ≤` [`MAX_BIAS_COUNTS`]), saturating at ±`pwm_limit_counts`
    /// (1..=512), for a [`MotorPolarity::Direct`] motor.
    pub fn new(gains: PBiasGains, pwm_limit_counts: i16) -> Result<Self, GainError> {
        Self::with_polarity(gains, pwm_limit_counts, MotorPolarity::Direct)
    }

    /// The law for `gains` on a motor wired with `polarity`: the proportional term is
    /// multiplied by its sign, the bias lines are not.
    pub fn with_polarity(
        gains: PBiasGains,
        pwm_limit_counts: i16,
        polarity: MotorPolarity,
    ) -> Result<Self, GainError> {
        let limit_counts = check_pwm_limit(pwm_limit_counts)?;
        let kp = check_gain("kp", gains.kp)?;
        let minus = BiasLineQ16::named(gains.bias_minus, &MINUS)?;
        let plus = BiasLineQ16::named(gains.bias_plus, &PLUS)?;
        let hold = BiasLineQ16::mean(minus, plus);
        Ok(Self {
            kp,
            polarity,
            minus,
            plus,
            hold,
            limit_counts,
        })
    }

    /// The proportional gain, per 256.
    pub fn kp(&self) -> i32 {
        self.kp
    }

    /// The saturation, PWM counts either side of zero.
    pub fn pwm_limit_counts(&self) -> i16 {
        self.limit_counts
    }

    /// The motor wiring the proportional term is signed for.
    pub fn polarity(&self) -> MotorPolarity {
        self.polarity
    }

    /// The gains this law runs, the lines as their exact Q16 values (so that
    /// `PBiasLaw::new(law.gains(), …)` rebuilds the same law).
    pub fn gains(&self) -> PBiasGains {
        PBiasGains {
            kp: self.kp,
            bias_minus: self.minus.line(),
            bias_plus: self.plus.line(),
        }
    }

    /// `u^−`, used for a negative error.
    pub fn bias_minus(&self) -> BiasLineQ16 {
        self.minus
    }

    /// `u^+`, used for a positive error.
    pub fn bias_plus(&self) -> BiasLineQ16 {
        self.plus
    }

    /// The mean of `u^+` and `u^−`, used for a zero error.
    pub fn bias_hold(&self) -> BiasLineQ16 {
        self.hold
    }

    /// The bias line eq 7.47–7.48 pick for an error, counts: `u^+` above zero, `u^−` below,
    /// the mean at zero.
    pub fn bias_line(&self, error_counts: i32) -> BiasLineQ16 {
        match error_counts.signum() {
            1 => self.plus,
            -1 => self.minus,
            _ => self.hold,
        }
    }

    /// The effort for a reference and the measured position, ADC counts. Pure: the same
    /// inputs always give the same effort.
    pub fn effort(&self, reference_counts: i16, measured_counts: i16) -> i16 {
        let e = error_counts(reference_counts, measured_counts);
        let bias_q8 = self.bias_line(e).bias_q8(measured_counts);
        // |Kp·e| < 2³⁰ and |bias_q8| < 2²³ (module docs); the sign flip keeps the bound.
        let p_term = self.polarity.sign() * self.kp * e;
        saturate(round_q8(p_term + bias_q8), self.limit_counts)
    }
}

impl ServoLaw for PBiasLaw {
    fn step(&mut self, reference_counts: i16, measured_counts: i16) -> i16 {
        self.effort(reference_counts, measured_counts)
    }

    /// Nothing to forget: the law has no state.
    fn reset(&mut self) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::firmware::MAX_GAIN;
    use momac_types::config::JointsConfig;
    use proptest::prelude::*;

    fn thesis() -> [PBiasGains; 2] {
        JointsConfig::default().p_bias
    }

    fn float_bias(line: BiasLine, theta: i16) -> f64 {
        line.slope * f64::from(theta) + line.offset
    }

    /// The thesis's law in real arithmetic (eq 7.47–7.48 with the mean at e = 0), saturated.
    fn float_law(g: &PBiasGains, limit: i16, reference: i16, measured: i16) -> f64 {
        let e = f64::from(reference) - f64::from(measured);
        let bias = if e > 0.0 {
            float_bias(g.bias_plus, measured)
        } else if e < 0.0 {
            float_bias(g.bias_minus, measured)
        } else {
            0.5 * (float_bias(g.bias_plus, measured) + float_bias(g.bias_minus, measured))
        };
        let limit = f64::from(limit);
        (f64::from(g.kp) / 256.0 * e + bias).clamp(-limit, limit)
    }

    #[test]
    fn the_thesis_lines_at_a_few_poses() {
        let [l1, l2] = thesis();
        let (m1, p1) = (
            BiasLineQ16::new(l1.bias_minus).unwrap(),
            BiasLineQ16::new(l1.bias_plus).unwrap(),
        );
        let (m2, p2) = (
            BiasLineQ16::new(l2.bias_minus).unwrap(),
            BiasLineQ16::new(l2.bias_plus).unwrap(),
        );
        // Eq 7.40: −0.4374·420 + 285.1043 = 101.3963; eq 7.41: 0.6933·420 − 453.9456 = −162.7596.
        assert_eq!(m1.bias_counts(420), 101);
        assert_eq!(p1.bias_counts(420), -163);
        assert_eq!(m1.bias_counts(0), 285);
        assert_eq!(p1.bias_counts(0), -454);
        assert_eq!(m1.bias_counts(1023), -162); // −162.3559
        assert_eq!(p1.bias_counts(1023), 255); // 255.3003
        // Eq 7.42: −0.6089·300 + 383.6040 = 200.934; eq 7.43: −0.7962·300 + 148.7899 = −90.0701.
        assert_eq!(m2.bias_counts(300), 201);
        assert_eq!(p2.bias_counts(300), -90);
        assert_eq!(m2.bias_counts(1023), -239); // −239.3007
        assert_eq!(p2.bias_counts(1023), -666); // −665.7227
        // Q16 values: round(−0.4374·65536) = −28665, round(285.1043·65536) = 18684767.
        assert_eq!((m1.slope_q16(), m1.offset_q16()), (-28665, 18_684_595));
        // θ outside the ADC's range is clamped.
        assert_eq!(m1.bias_counts(-50), m1.bias_counts(0));
        assert_eq!(m1.bias_counts(5000), m1.bias_counts(1023));
    }

    #[test]
    fn the_sign_of_the_error_chooses_the_line() {
        // Kp = 0 isolates the bias: the effort is the chosen line's value at the measured θ.
        let [l1, _] = thesis();
        let law = PBiasLaw::new(PBiasGains { kp: 0, ..l1 }, 512).unwrap();
        assert_eq!(law.effort(421, 420), -163); // e > 0: u1+ at 420
        assert_eq!(law.effort(1023, 420), -163);
        assert_eq!(law.effort(419, 420), 101); // e < 0: u1− at 420
        assert_eq!(law.effort(0, 420), 101);
        assert_eq!(law.bias_line(5), law.bias_plus());
        assert_eq!(law.bias_line(-5), law.bias_minus());
        assert_eq!(law.bias_line(0), law.bias_hold());
        // With the thesis's Kp: 1200·80/256 = 375 on top of u1+(420) = −162.76 → 212.24.
        let law = PBiasLaw::new(l1, 512).unwrap();
        assert_eq!(law.effort(500, 420), 212);
        // e = −80: −375 + u1−(420) = −273.60.
        assert_eq!(law.effort(340, 420), -274);
    }

    /// `e = 0` gives the mean of both lines at the measured pose.
    #[test]
    fn zero_error_holds_with_the_mean_of_both_lines() {
        let [l1, l2] = thesis();
        let (law1, law2) = (
            PBiasLaw::new(l1, 512).unwrap(),
            PBiasLaw::new(l2, 512).unwrap(),
        );
        // (101.3963 − 162.7596)/2 = −30.68165.
        assert_eq!(law1.effort(420, 420), -31);
        // (200.934 − 90.0701)/2 = 55.43195.
        assert_eq!(law2.effort(300, 300), 55);
        for theta in [0i16, 1, 100, 420, 654, 777, 1023] {
            for (g, law) in [(l1, &law1), (l2, &law2)] {
                let mean = 0.5 * (float_bias(g.bias_plus, theta) + float_bias(g.bias_minus, theta));
                let u = f64::from(law.effort(theta, theta));
                assert!((u - mean).abs() <= 0.51, "θ {theta}: {u} vs {mean}");
                // Strictly between the two breakaway efforts (or equal when they cross).
                let (lo, hi) = {
                    let (a, b) = (
                        float_bias(g.bias_plus, theta),
                        float_bias(g.bias_minus, theta),
                    );
                    (a.min(b) - 0.51, a.max(b) + 0.51)
                };
                assert!((lo..=hi).contains(&u));
            }
        }
    }

    /// A reversed motor flips the proportional term and nothing else: the bias lines are raw
    /// duties, the hold at `e = 0` is the same, and the gains read back exactly.
    #[test]
    fn reversed_polarity_flips_only_the_proportional_term() {
        let [l1, _] = thesis();
        let direct = PBiasLaw::new(l1, 512).unwrap();
        let reversed = PBiasLaw::with_polarity(l1, 512, MotorPolarity::Reversed).unwrap();
        assert_eq!(direct.polarity(), MotorPolarity::Direct);
        assert_eq!(reversed.polarity(), MotorPolarity::Reversed);
        // e = +10 at 420: ±1200·10/256 = ±46.875 on top of u1+(420) = −162.76.
        assert_eq!(direct.effort(430, 420), -116);
        assert_eq!(reversed.effort(430, 420), -210);
        // e = −10: ∓46.875 on top of u1−(420) = +101.40.
        assert_eq!(direct.effort(410, 420), 55);
        assert_eq!(reversed.effort(410, 420), 148);
        // e = 0: the mean of the lines, whatever the wiring.
        assert_eq!(direct.effort(420, 420), reversed.effort(420, 420));
        // Large errors saturate the other way.
        assert_eq!(reversed.effort(1023, 0), -512);
        assert_eq!(reversed.effort(0, 1023), 512);
        // The Q16 gains rebuild the same law.
        let again =
            PBiasLaw::with_polarity(reversed.gains(), 512, MotorPolarity::Reversed).unwrap();
        assert_eq!(again, reversed);
        assert_eq!(reversed.gains().kp, 1200);
    }

    proptest! {
        /// On a reversed motor the law is the mirror image of the direct one about its bias.
        #[test]
        fn reversed_is_the_direct_law_with_the_error_negated_in_the_p_term(
            reference in 0i16..=1023,
            measured in 0i16..=1023,
            link in 0usize..2,
        ) {
            let g = thesis()[link];
            let reversed = PBiasLaw::with_polarity(g, 512, MotorPolarity::Reversed).unwrap();
            let e = f64::from(reference) - f64::from(measured);
            let line = reversed.bias_line(e as i32).line();
            let bias = line.slope * f64::from(measured) + line.offset;
            let expect = (-f64::from(g.kp) / 256.0 * e + bias).clamp(-512.0, 512.0);
            let u = f64::from(reversed.effort(reference, measured));
            prop_assert!((u - expect).abs() <= 0.51, "{} vs {}", u, expect);
        }
    }

    #[test]
    fn saturates_at_the_limit() {
        let [l1, l2] = thesis();
        let law = PBiasLaw::new(l1, 512).unwrap();
        assert_eq!(law.effort(1023, 0), 512);
        assert_eq!(law.effort(0, 1023), -512);
        let law = PBiasLaw::new(l2, 200).unwrap();
        assert_eq!(law.effort(1023, 0), 200);
        assert_eq!(law.effort(0, 1023), -200);
        // Link 2's u2+ at 1023 is −665.6: a bias alone beyond the limit is saturated too.
        let law = PBiasLaw::new(PBiasGains { kp: 0, ..l2 }, 512).unwrap();
        assert_eq!(law.effort(1023, 1022), -512);
    }

    #[test]
    fn bad_gains_are_rejected() {
        let [l1, _] = thesis();
        let nan = BiasLine {
            slope: f64::NAN,
            offset: 0.0,
        };
        let err = PBiasLaw::new(
            PBiasGains {
                bias_plus: nan,
                ..l1
            },
            512,
        )
        .unwrap_err();
        assert!(
            matches!(
                err,
                GainError::NonFinite {
                    field: "bias_plus.slope",
                    ..
                }
            ),
            "{err}"
        );
        let inf = BiasLine {
            slope: 0.0,
            offset: f64::NEG_INFINITY,
        };
        let err = PBiasLaw::new(
            PBiasGains {
                bias_minus: inf,
                ..l1
            },
            512,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            GainError::NonFinite {
                field: "bias_minus.offset",
                ..
            }
        ));
        assert_eq!(err.to_string(), "bias_minus.offset = -inf is not finite");

        // A slope whose Q16 form overflows: 40·1023 = 40920 counts > 32767.
        let steep = BiasLine {
            slope: 40.0,
            offset: 0.0,
        };
        let err = PBiasLaw::new(
            PBiasGains {
                bias_plus: steep,
                ..l1
            },
            512,
        )
        .unwrap_err();
        assert_eq!(
            err,
            GainError::BiasOutOfRange {
                field: "bias_plus",
                reach_counts: 40920.0
            }
        );
        // Small at both ends, but slope·θ alone overflows before the offset is added.
        let tilted = BiasLine {
            slope: -55.0,
            offset: 30000.0,
        };
        assert!(BiasLineQ16::new(tilted).is_err());
        assert!(err.to_string().contains("Q16"), "{err}");
        // Finite values whose product overflows f64 are rejected, not NaN-passed.
        let huge = BiasLine {
            slope: f64::MAX,
            offset: -f64::MAX,
        };
        assert!(BiasLineQ16::new(huge).is_err());
        // An offset alone out of range, either sign.
        assert!(
            BiasLineQ16::new(BiasLine {
                slope: 0.0,
                offset: 32768.0
            })
            .is_err()
        );
        assert!(
            BiasLineQ16::new(BiasLine {
                slope: 0.0,
                offset: -32768.0
            })
            .is_err()
        );
        // The edges that are accepted: ±32767 counts, and the config's widest line.
        assert!(
            BiasLineQ16::new(BiasLine {
                slope: 0.0,
                offset: 32767.0
            })
            .is_ok()
        );
        assert!(
            BiasLineQ16::new(BiasLine {
                slope: -32.0,
                offset: 32767.0 - 32.0 * 1023.0
            })
            .is_ok()
        );
        assert!(
            BiasLineQ16::new(BiasLine {
                slope: 32.0,
                offset: 1000.0
            })
            .is_err()
        );
        assert!(
            BiasLineQ16::new(BiasLine {
                slope: 16.0,
                offset: 4096.0
            })
            .is_ok()
        );

        let err = PBiasLaw::new(PBiasGains { kp: -5, ..l1 }, 512).unwrap_err();
        assert_eq!(
            err,
            GainError::GainOutOfRange {
                gain: "kp",
                value: -5
            }
        );
        assert!(
            PBiasLaw::new(
                PBiasGains {
                    kp: MAX_GAIN + 1,
                    ..l1
                },
                512
            )
            .is_err()
        );
        assert!(PBiasLaw::new(l1, 0).is_err());
        assert!(PBiasLaw::new(l1, 1024).is_err());
    }

    #[test]
    fn the_q16_line_reads_back() {
        let [l1, _] = thesis();
        let q = BiasLineQ16::new(l1.bias_plus).unwrap();
        let back = q.line();
        assert!((back.slope - 0.6933).abs() <= 0.5 / 65536.0);
        assert!((back.offset + 453.9456).abs() <= 0.5 / 65536.0);
    }

    /// A line anywhere in the config's accepted range (slope ±16, offset ±4096).
    fn config_line() -> impl Strategy<Value = BiasLine> {
        (-16.0f64..=16.0, -4096.0f64..=4096.0)
            .prop_map(|(slope, offset)| BiasLine { slope, offset })
    }

    /// Any line the firmware accepts, up to the edge of the Q16 range.
    fn extreme_line() -> impl Strategy<Value = BiasLine> {
        // Share the budget |slope|·1023 + |offset| ≤ 32767 between the two, up to its edge.
        (0.0f64..=1.0, 0.0f64..=1.0, any::<bool>(), any::<bool>())
            .prop_map(|(share, fill, neg_slope, neg_offset)| {
                let budget = f64::from(MAX_BIAS_COUNTS) * (1.0 - 1e-12);
                let slope = share * budget / 1023.0;
                let offset = (1.0 - share) * budget * fill.sqrt();
                BiasLine {
                    slope: if neg_slope { -slope } else { slope },
                    offset: if neg_offset { -offset } else { offset },
                }
            })
            .prop_filter("within the Q16 range", |l| BiasLineQ16::new(*l).is_ok())
    }

    proptest! {
        /// The Q16 thesis lines equal the float formulas within ½ count (+ Q16 error ≤ 0.008).
        #[test]
        fn the_thesis_lines_match_the_float_formulas(theta in 0i16..=1023) {
            for g in thesis() {
                for line in [g.bias_minus, g.bias_plus] {
                    let q = BiasLineQ16::new(line).unwrap();
                    let exact = float_bias(line, theta);
                    prop_assert!((f64::from(q.bias_counts(theta)) - exact).abs() <= 0.51);
                    prop_assert!((f64::from(q.bias_q8(theta)) / 256.0 - exact).abs() <= 0.01);
                }
            }
        }

        /// The whole law against eq 7.47–7.48 in real arithmetic, θ and e over the ADC range:
        /// within 0.51 PWM counts (rounding ½, bias Q8 rounding ≤ 0.002, Q16 ≤ 0.008).
        #[test]
        fn agrees_with_the_float_law(
            reference in 0i16..=1023,
            measured in 0i16..=1023,
            link in 0usize..2,
        ) {
            let g = thesis()[link];
            let law = PBiasLaw::new(g, 512).unwrap();
            let u = f64::from(law.effort(reference, measured));
            let uf = float_law(&g, 512, reference, measured);
            prop_assert!((u - uf).abs() <= 0.51, "fixed {} vs float {}", u, uf);
        }

        /// The same for any gains and lines in the config's range, and any limit.
        #[test]
        fn agrees_with_the_float_law_for_configured_gains(
            kp in 0..=20_000i32,
            minus in config_line(),
            plus in config_line(),
            limit in 1i16..=512,
            reference in 0i16..=1023,
            measured in 0i16..=1023,
        ) {
            let g = PBiasGains { kp, bias_minus: minus, bias_plus: plus };
            let law = PBiasLaw::new(g, limit).unwrap();
            let u = f64::from(law.effort(reference, measured));
            let uf = float_law(&g, limit, reference, measured);
            prop_assert!((u - uf).abs() <= 0.51, "fixed {} vs float {}", u, uf);
        }

        /// No overflow (debug builds trap) for any gain in 0..=MAX_GAIN, any accepted line,
        /// any limit and any i16 reference and measurement; always within the limit.
        #[test]
        fn never_overflows(
            kp in 0..=MAX_GAIN,
            minus in extreme_line(),
            plus in extreme_line(),
            limit in 1i16..=512,
            reference in any::<i16>(),
            measured in any::<i16>(),
        ) {
            let g = PBiasGains { kp, bias_minus: minus, bias_plus: plus };
            let mut law = PBiasLaw::new(g, limit).unwrap();
            let u = law.step(reference, measured);
            prop_assert!(u.abs() <= limit);
            prop_assert_eq!(u, law.effort(reference, measured));
            for theta in [0i16, 1023, reference, measured] {
                for line in [law.bias_minus(), law.bias_plus(), law.bias_hold()] {
                    let _ = (line.bias_counts(theta), line.bias_q8(theta));
                }
            }
        }

        /// The line is chosen by the sign of e alone: with Kp = 0 the effort is the chosen
        /// line's value, whatever the size of the error.
        #[test]
        fn only_the_sign_of_the_error_matters_to_the_bias(
            measured in 0i16..=1023,
            e in 1i16..=1023,
        ) {
            let [l1, _] = thesis();
            let law = PBiasLaw::new(PBiasGains { kp: 0, ..l1 }, 512).unwrap();
            let up = measured.saturating_add(e);
            let down = measured.saturating_sub(e);
            let at = |line: BiasLineQ16| round_q8(line.bias_q8(measured)).clamp(-512, 512) as i16;
            prop_assert_eq!(law.effort(up, measured), at(law.bias_plus()));
            prop_assert_eq!(law.effort(down, measured), at(law.bias_minus()));
        }
    }
}
