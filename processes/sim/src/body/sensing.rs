//! The servo node's analogue front end (thesis §2.3, eq 2.1–2.2): the armature voltage through
//! a 1/6 divider with a 2.5 V bias, the current through a 0.01 Ω shunt, gain 48 and the same
//! bias (so that the current is signed), both low-passed at 162 Hz, into a 10-bit ADC; the
//! potentiometers through the same ADC.
//!
//! ADC: `code = clamp(round(V·1024/V_ref), 0, 1023)` — the ideal converter's transfer with the
//! code boundaries offset by half an LSB, so that the 2.5 V bias is exactly code 512. Signed
//! channel counts are `code − 512`.

use momac_types::geometry::PotCalibration;
use momac_types::geometry::arm::ADC_MAX_COUNTS;

use super::params::SensingParams;
use crate::firmware::{GAIN_SCALE, round_q8};

/// The measurement chain's constants, derived once.
#[derive(Debug, Clone, Copy)]
pub struct FrontEnd {
    params: SensingParams,
    zero_code: i32,
    /// Low-pass update factor per physics step, `1 − e^(−h/τ)` (exact for an input held over
    /// the step).
    alpha: f64,
    /// `R·(counts per A)⁻¹·(counts per V)` in Q8: the firmware's `R·i` in armature counts.
    r_comp_q8: [i32; 4],
}

/// One motor channel pair: the filter states.
#[derive(Debug, Clone, Copy, Default)]
pub struct Channel {
    /// Low-passed armature (bridge) voltage, V.
    pub armature_v: f64,
    /// Low-passed current, A.
    pub current_a: f64,
}

impl FrontEnd {
    /// The front end with motor resistances `resistance_ohm` (the firmware's calibrated `R`
    /// per node, wheels then links) and physics step `step_s`.
    pub fn new(params: SensingParams, resistance_ohm: [f64; 4], step_s: f64) -> Self {
        let tau = 1.0 / (2.0 * std::f64::consts::PI * params.filter_hz);
        let mut fe = Self {
            params,
            zero_code: 0,
            alpha: 1.0 - (-step_s / tau).exp(),
            r_comp_q8: [0; 4],
        };
        fe.zero_code = fe.code(params.bias_v);
        fe.r_comp_q8 = resistance_ohm.map(|r| {
            let per_count = r * params.emf_counts_per_volt() / params.current_counts_per_amp();
            (per_count * f64::from(GAIN_SCALE)).round() as i32
        });
        fe
    }

    /// The ADC code of an input voltage.
    pub fn code(&self, volts: f64) -> i32 {
        let c = (volts * self.params.codes_per_volt()).round();
        // NaN never reaches here (debug-asserted states); clamp maps ±∞ to the rails.
        c.clamp(0.0, f64::from(ADC_MAX_COUNTS)) as i32
    }

    /// Low-passes one step of bridge voltage and current into `ch`.
    pub fn filter(&self, ch: &mut Channel, armature_v: f64, current_a: f64) {
        ch.armature_v += (armature_v - ch.armature_v) * self.alpha;
        ch.current_a += (current_a - ch.current_a) * self.alpha;
    }

    /// Signed armature counts of a channel (≈ 34.1 per V).
    pub fn armature_counts(&self, ch: &Channel) -> i32 {
        let p = &self.params;
        self.code(ch.armature_v / p.armature_divider + p.bias_v) - self.zero_code
    }

    /// Signed current counts of a channel (≈ 98.3 per A; ±5.2 A full scale).
    pub fn current_counts(&self, ch: &Channel) -> i32 {
        let p = &self.params;
        self.code(ch.current_a * p.shunt_ohm * p.current_gain + p.bias_v) - self.zero_code
    }

    /// The firmware's back-EMF estimate (eq 2.2, `V_emf = V_a − R·i`) in armature counts, from
    /// the two ADC readings of node `node`, integer arithmetic as the PIC does it.
    pub fn emf_counts(&self, node: usize, armature_counts: i32, current_counts: i32) -> i32 {
        armature_counts - round_q8(self.r_comp_q8[node] * current_counts)
    }

    /// The potentiometer's reading of a joint angle (eq 6.10–6.11 inverted, rounded, clamped
    /// to the ADC range).
    pub fn pot_counts(cal: &PotCalibration, angle_rad: f64) -> i16 {
        let c = cal.counts_exact(angle_rad).round();
        c.clamp(0.0, f64::from(ADC_MAX_COUNTS)) as i16
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::params::BodyParams;

    fn fe() -> FrontEnd {
        FrontEnd::new(BodyParams::default().sensing, [8.0, 8.0, 1.5, 8.0], 250e-6)
    }

    #[test]
    fn zero_is_code_512_and_the_channels_scale_as_the_thesis_says() {
        let f = fe();
        assert_eq!(f.zero_code, 512);
        let mut ch = Channel {
            armature_v: 12.0,
            current_a: 1.0,
        };
        // 12 V / 6 = 2 V above the bias: 2·204.8 = 409.6 → 410 counts.
        assert_eq!(f.armature_counts(&ch), 410);
        // 1 A · 0.01 Ω · 48 = 0.48 V: 98.3 counts.
        assert_eq!(f.current_counts(&ch), 98);
        ch.armature_v = -12.0;
        ch.current_a = -10.0;
        assert_eq!(f.armature_counts(&ch), -410);
        // −4.8 V saturates at code 0.
        assert_eq!(f.current_counts(&ch), -512);
        ch.current_a = 10.0;
        assert_eq!(f.current_counts(&ch), 511);
    }

    #[test]
    fn the_emf_estimate_subtracts_the_resistive_drop() {
        let f = fe();
        // Wheel: R = 8 Ω, r_comp = 8·34.133/98.304 = 2.778 → Q8 711.
        assert_eq!(f.r_comp_q8[0], 711);
        // 7.88 V with 0.085 A: 268.96 − 8·2.778 ≈ 246 counts ≈ 1.8·4.0·34.13 = 245.8.
        let ch = Channel {
            armature_v: 7.88,
            current_a: 0.085,
        };
        let (a, i) = (f.armature_counts(&ch), f.current_counts(&ch));
        let emf = f.emf_counts(0, a, i);
        assert!((emf - 246).abs() <= 1, "{emf}");
    }

    #[test]
    fn the_filter_has_the_162_hz_time_constant() {
        let f = fe();
        let mut ch = Channel::default();
        let tau = 1.0 / (2.0 * std::f64::consts::PI * 162.0);
        let steps = (tau / 250e-6).round() as usize;
        for _ in 0..steps {
            f.filter(&mut ch, 1.0, 1.0);
        }
        // After one time constant: 1 − 1/e (to the step's rounding of τ).
        let t = steps as f64 * 250e-6;
        assert!((ch.armature_v - (1.0 - (-t / tau).exp())).abs() < 1e-12);
        assert!((ch.current_a - 0.632).abs() < 0.02);
    }

    #[test]
    fn pots_read_eq_6_10_counts() {
        let cal = PotCalibration::THESIS_LINK1;
        assert_eq!(FrontEnd::pot_counts(&cal, cal.angle_rad(420.0)), 420);
        assert_eq!(FrontEnd::pot_counts(&cal, cal.angle_rad(420.49)), 420);
        assert_eq!(FrontEnd::pot_counts(&cal, cal.angle_rad(420.51)), 421);
        assert_eq!(FrontEnd::pot_counts(&cal, -100.0), 0);
        assert_eq!(FrontEnd::pot_counts(&cal, 100.0), 1023);
    }
}
