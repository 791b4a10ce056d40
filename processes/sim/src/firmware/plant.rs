//! Test plants for the laws' closed-loop tests (the real physics is in `body`).

use momac_types::config::PiGains;

use super::ServoLaw;

/// Counts the position advances per PWM count of effort per period: a motor whose speed is
/// proportional to its voltage (inertia and inductance neglected, eq 6.7 with a fast pole),
/// full effort moving 8 counts per period.
pub const COUNTS_PER_EFFORT_PERIOD: f64 = 1.0 / 64.0;

/// A first-order integrator plant with a constant load: `x(k+1) = x(k) + (u + d)/64`, `d` in
/// PWM counts (a negative `d` pulls the link down like gravity). While `blocked_for > 0` the
/// position does not move (an obstacle, a hand holding the link).
#[derive(Debug, Clone)]
pub struct IntegratorPlant {
    /// Position, ADC counts (real-valued; the ADC reading is its rounding).
    pub position_counts: f64,
    /// Constant load, PWM counts of effort.
    pub disturbance_counts: f64,
    /// Periods left before the plant is released.
    pub blocked_for: usize,
}

impl IntegratorPlant {
    /// At `position_counts`, with a constant load.
    pub fn new(position_counts: f64, disturbance_counts: f64) -> Self {
        Self {
            position_counts,
            disturbance_counts,
            blocked_for: 0,
        }
    }

    /// The ADC reading.
    pub fn measured_counts(&self) -> i16 {
        self.position_counts.round().clamp(0.0, 1023.0) as i16
    }

    /// One period under `effort_counts`.
    pub fn advance(&mut self, effort_counts: i16) {
        if self.blocked_for > 0 {
            self.blocked_for -= 1;
            return;
        }
        self.position_counts +=
            (f64::from(effort_counts) + self.disturbance_counts) * COUNTS_PER_EFFORT_PERIOD;
    }
}

/// Closes the loop for `periods` periods; the positions after each.
pub fn run(
    law: &mut impl ServoLaw,
    mut plant: IntegratorPlant,
    reference_counts: i16,
    periods: usize,
) -> Vec<f64> {
    (0..periods)
        .map(|_| {
            let u = law.step(reference_counts, plant.measured_counts());
            plant.advance(u);
            plant.position_counts
        })
        .collect()
}

/// A PI with no anti-windup at all (i64, unclamped integrator), to show what the guards buy.
pub struct NaivePi {
    gains: PiGains,
    limit: i64,
    sum: i64,
}

impl NaivePi {
    /// With `gains`, saturating at ±`limit`.
    pub fn new(gains: PiGains, limit: i16) -> Self {
        Self {
            gains,
            limit: i64::from(limit),
            sum: 0,
        }
    }
}

impl ServoLaw for NaivePi {
    fn step(&mut self, reference_counts: i16, measured_counts: i16) -> i16 {
        let e = i64::from(reference_counts) - i64::from(measured_counts);
        self.sum += e;
        let u = (i64::from(self.gains.kp) * e + i64::from(self.gains.ki) * self.sum) / 256;
        u.clamp(-self.limit, self.limit) as i16
    }

    fn reset(&mut self) {
        self.sum = 0;
    }
}
