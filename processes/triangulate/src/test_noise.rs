//! Reproducible Gaussian noise for the tests, without a dependency.

use nalgebra::Vector3;

/// Standard normal deviates from a fixed xorshift stream (Box–Muller).
pub(crate) struct Noise(pub(crate) u64);

impl Noise {
    /// Uniform in (0, 1).
    pub(crate) fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal.
    pub(crate) fn gaussian(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }

    /// Three independent normal deviates of standard deviation `sd`.
    pub(crate) fn vector(&mut self, sd: f64) -> Vector3<f64> {
        Vector3::new(self.gaussian(), self.gaussian(), self.gaussian()) * sd
    }
}
