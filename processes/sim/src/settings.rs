//! `sim.toml`: how the simulator runs — its firmware cycle and how often it publishes world
//! truth — and the camera profiles of the simulated cameras (rendered by `capture`, validated
//! here too so that a broken profile stops `sim` as well). The body's physical parameters are `physics.toml` ([`crate::body`]), the world is a
//! scenario file ([`crate::scenario`]), the line is `serial.toml`.

use std::path::Path;
use std::time::Duration;

use momac_types::config::{CameraProfiles, Checker, ConfigError, Source, parse_camera_profiles};
use serde::Deserialize;

/// `sim.toml`.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSettings {
    /// The main controller's cycle: one telemetry frame each (docs/protocol.md budget).
    pub telemetry_period: Duration,
    /// World truth is published this often (≥ 100 Hz: the camera renderer samples it).
    pub truth_period: Duration,
    /// The camera profiles and `sim.toml`'s selection (`capture` renders with them).
    pub cameras: CameraProfiles,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self {
            telemetry_period: Duration::from_millis(20),
            truth_period: Duration::from_millis(5),
            cameras: CameraProfiles::default(),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSim {
    telemetry_period_ms: f64,
    truth_period_ms: f64,
    // Read and checked by `parse_camera_profiles`.
    #[allow(dead_code)]
    camera_profile: toml::Value,
    #[allow(dead_code)]
    camera_profiles: toml::Value,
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
    let settings = c.finish(source, || {
        (ms(raw.telemetry_period_ms), ms(raw.truth_period_ms))
    });
    let cameras = parse_camera_profiles(source);
    let (telemetry_period, truth_period) = settings?;
    Ok(SimSettings {
        telemetry_period,
        truth_period,
        cameras: cameras?,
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
        let text = "telemetry_period_ms = 5.0\ntruth_period_ms = 5.0\ncamera_profile = \"x\"\n\
                    [camera_profiles]\n";
        let err = parse_sim_settings(&Source::from_text("sim.toml", text)).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("sim.toml:1: `telemetry_period_ms`"),
            "{err}"
        );
    }
}
