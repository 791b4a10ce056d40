//! The rules of the `controller.toml` values that code may also set (the typed configs'
//! `with_*` setters): one function per rule, called by the loader and by the setters alike,
//! so a value built in code passes exactly the checks a value read from the file does.

use super::controller_file::millis;
use super::source::Checker;

/// `segment.threshold`: a grey level with at least one level above it.
pub(super) fn threshold(c: &mut Checker, threshold: i64) {
    c.require(
        (0..=254).contains(&threshold),
        "segment.threshold",
        || {
            format!(
                "must be 0..=254 grey levels (pixels strictly above it are the target) (got {threshold})"
            )
        },
    );
}

/// `segment.min_area_px`: an empty image is never "seen".
pub(super) fn min_area_px(c: &mut Checker, min_area_px: i64) {
    c.require(
        (1..=1 << 24).contains(&min_area_px),
        "segment.min_area_px",
        || format!("must be at least 1 px (got {min_area_px})"),
    );
}

/// `segment.tracking_gate_px`.
pub(super) fn tracking_gate_px(c: &mut Checker, gate_px: i64) {
    c.require(
        (1..=4096).contains(&gate_px),
        "segment.tracking_gate_px",
        || format!("must be 1..=4096 px (got {gate_px})"),
    );
}

/// `segment.elongation_ratio`: major over minor axis is never below 1.
pub(super) fn elongation_ratio(c: &mut Checker, ratio: f64) {
    c.within("segment.elongation_ratio", ratio, 1.0, 100.0, "");
}

/// `prediction.alpha` and `prediction.beta`.
pub(super) fn alpha_beta(c: &mut Checker, alpha: f64, beta: f64) {
    c.require(
        alpha.is_finite() && alpha > 0.0 && alpha <= 1.0,
        "prediction.alpha",
        || format!("must be in (0, 1] (got {alpha})"),
    );
    // Alpha-beta stability needs 0 < β < 4 − 2α; with α ≤ 1 the bound β < 2 implies it, and is
    // the one the filter has always been held to.
    c.require(
        beta.is_finite() && beta > 0.0 && beta < 2.0,
        "prediction.beta",
        || format!("must be in (0, 2) for a stable filter (got {beta})"),
    );
}

/// `prediction.kalman_accel_noise` and `prediction.kalman_measurement_noise_mm` (a zero
/// measurement noise would divide by zero).
pub(super) fn kalman_noise(c: &mut Checker, accel_noise: f64, measurement_noise_mm: f64) {
    c.above(
        "prediction.kalman_accel_noise",
        accel_noise,
        0.0,
        "(mm/s²)²·s",
    );
    c.above(
        "prediction.kalman_measurement_noise_mm",
        measurement_noise_mm,
        0.0,
        "mm",
    );
}

/// `prediction.max_extrapolation_ms`: zero would call every prediction "lost".
pub(super) fn max_extrapolation_ms(c: &mut Checker, ms: f64) -> std::time::Duration {
    millis(c, "prediction.max_extrapolation_ms", ms, 1.0, 60_000.0)
}

/// `platform.fixed_column_px` (inside the left image is checked against `rig.toml`).
pub(super) fn fixed_column_px(c: &mut Checker, column_px: f64) {
    c.finite("platform.fixed_column_px", column_px);
}

/// `sequencer.grip_dwell_ms`.
pub(super) fn grip_dwell_ms(c: &mut Checker, ms: f64) -> std::time::Duration {
    millis(c, "sequencer.grip_dwell_ms", ms, 0.0, 60_000.0)
}
