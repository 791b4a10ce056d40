//! `timing.toml`: raw form and validation.

use std::cmp::Ordering;

use serde::Deserialize;

use super::controller_file::millis;
use super::source::{Checker, ConfigError, Source};
use super::typed::TimingConfig;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTiming {
    frame_period_ms: f64,
    control_period_ms: f64,
    command_timeout_periods: f64,
    firmware_watchdog_ms: f64,
    stats_period_ms: f64,
}

/// Parses and validates `timing.toml`.
pub fn parse_timing(source: &Source) -> Result<TimingConfig, ConfigError> {
    let raw: RawTiming = source.parse()?;
    let mut c = Checker::default();
    let frame_period = millis(
        &mut c,
        "frame_period_ms",
        raw.frame_period_ms,
        1.0,
        10_000.0,
    );
    let control_period = millis(
        &mut c,
        "control_period_ms",
        raw.control_period_ms,
        0.5,
        10_000.0,
    );
    // The thesis runs three control ticks per vision update (fig 7.11); a control loop slower
    // than vision would throw estimates away unused.
    c.require(
        raw.control_period_ms.partial_cmp(&raw.frame_period_ms) != Some(Ordering::Greater),
        "control_period_ms",
        || {
            format!(
                "must not exceed frame_period_ms = {} (control would drop estimates) (got {})",
                raw.frame_period_ms, raw.control_period_ms
            )
        },
    );
    c.within(
        "command_timeout_periods",
        raw.command_timeout_periods,
        1.0,
        100.0,
        "control periods",
    );
    let firmware_watchdog = millis(
        &mut c,
        "firmware_watchdog_ms",
        raw.firmware_watchdog_ms,
        1.0,
        10_000.0,
    );
    c.require(
        raw.firmware_watchdog_ms.partial_cmp(&raw.control_period_ms) != Some(Ordering::Less)
            && raw.firmware_watchdog_ms != raw.control_period_ms,
        "firmware_watchdog_ms",
        || format!(
            "must exceed control_period_ms = {} or the robot stops between two commands (got {})",
            raw.control_period_ms, raw.firmware_watchdog_ms
        ),
    );
    let stats_period = millis(
        &mut c,
        "stats_period_ms",
        raw.stats_period_ms,
        10.0,
        60_000.0,
    );
    c.finish(source, || TimingConfig {
        frame_period,
        control_period,
        command_timeout: control_period.mul_f64(raw.command_timeout_periods.clamp(1.0, 100.0)),
        firmware_watchdog,
        stats_period,
    })
}
