//! `sim.toml`: how the simulator runs — its firmware cycle and how often it publishes world
//! truth. The body's physical parameters are `physics.toml` ([`crate::body`]), the world is a
//! scenario file ([`crate::scenario`]), the line is `serial.toml`.

use std::path::Path;
use std::time::Duration;

use momac_types::config::{Checker, ConfigError, Source};
use serde::Deserialize;

/// `sim.toml`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimSettings {
    /// The main controller's cycle: one telemetry frame each (docs/protocol.md budget).
    pub telemetry_period: Duration,
    /// World truth is published this often (≥ 100 Hz: the camera renderer samples it).
    pub truth_period: Duration,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self {
            telemetry_period: Duration::from_millis(20),
            truth_period: Duration::from_millis(5),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSim {
    telemetry_period_ms: f64,
    truth_period_ms: f64,
}

/// Parses and validates `sim.toml`.
pub fn parse_sim_settings(source: &Source) -> Result<SimSettings, ConfigError> {
    let raw: RawSim = source.parse()?;
    let mut c = Checker::default();
    // At 38400 baud a telemetry frame takes ≈ 14 ms on the wire: a shorter cycle overruns the
    // line (docs/protocol.md).
    c.within(
        "telemetry_period_ms",
        raw.telemetry_period_ms,
        15.0,
        1000.0,
        "ms",
    );
    c.within(
        "truth_period_ms",
        raw.truth_period_ms,
        1.0,
        10.0,
        "ms (≥ 100 Hz)",
    );
    let ms = |v: f64| {
        Duration::from_secs_f64(if v.is_finite() && v > 0.0 {
            v / 1000.0
        } else {
            0.0
        })
    };
    c.finish(source, || SimSettings {
        telemetry_period: ms(raw.telemetry_period_ms),
        truth_period: ms(raw.truth_period_ms),
    })
}

/// Loads and validates `sim.toml`.
pub fn load_sim_settings(path: impl AsRef<Path>) -> Result<SimSettings, ConfigError> {
    parse_sim_settings(&Source::read(path)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_file_is_the_default() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/sim.toml");
        assert_eq!(
            load_sim_settings(path).unwrap_or_else(|e| panic!("{e}")),
            SimSettings::default()
        );
    }

    #[test]
    fn a_cycle_the_line_cannot_carry_is_refused_with_its_line() {
        let text = "telemetry_period_ms = 5.0\ntruth_period_ms = 5.0\n";
        let err = parse_sim_settings(&Source::from_text("sim.toml", text)).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("sim.toml:1: `telemetry_period_ms`"),
            "{err}"
        );
    }
}
