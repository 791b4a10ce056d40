//! The rules of the `robot.toml` and `controller.toml` values that code may also set (the typed
//! configs' `with_*` setters): one function per rule, called by the loader and by the setters
//! alike, so a value built in code passes exactly the checks a value read from the file does.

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

/// `segment.max_area_px`: a candidate range that is not empty.
pub(super) fn max_area_px(c: &mut Checker, min_area_px: i64, max_area_px: i64) {
    c.require(
        (min_area_px..=1 << 24).contains(&max_area_px),
        "segment.max_area_px",
        || format!("must be at least segment.min_area_px ({min_area_px}) and at most 2^24 px (got {max_area_px})"),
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

/// `triangulation.epipolar_tolerance_px`, `max_range_mm`, `floor_margin_mm`, `ceiling_mm`.
pub(super) fn triangulation_bounds(
    c: &mut Checker,
    epipolar_tolerance_px: f64,
    max_range_mm: f64,
    floor_margin_mm: f64,
    ceiling_mm: f64,
) {
    c.within(
        "triangulation.epipolar_tolerance_px",
        epipolar_tolerance_px,
        0.1,
        100.0,
        "px",
    );
    c.within("triangulation.max_range_mm", max_range_mm, 1.0, 1e6, "mm");
    c.within(
        "triangulation.floor_margin_mm",
        floor_margin_mm,
        0.0,
        10_000.0,
        "mm",
    );
    c.within("triangulation.ceiling_mm", ceiling_mm, 1.0, 1e6, "mm");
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

/// `sequencer.close_time_ms`.
pub(super) fn close_time_ms(c: &mut Checker, ms: f64) -> std::time::Duration {
    millis(c, "sequencer.close_time_ms", ms, 0.0, 60_000.0)
}

/// `sequencer.grip_dwell_ms`.
pub(super) fn grip_dwell_ms(c: &mut Checker, ms: f64) -> std::time::Duration {
    millis(c, "sequencer.grip_dwell_ms", ms, 0.0, 60_000.0)
}

/// `platform.track_integral_ms` (0: no integral).
pub(super) fn track_integral_ms(c: &mut Checker, ms: f64) -> std::time::Duration {
    millis(c, "platform.track_integral_ms", ms, 0.0, 60_000.0)
}

/// `search.turn_rate_deg_s`: turning, and no faster than a turn a second.
pub(super) fn search_turn_rate_deg_s(c: &mut Checker, deg_s: f64) {
    c.require(
        deg_s.is_finite() && deg_s > 0.0 && deg_s <= 360.0,
        "search.turn_rate_deg_s",
        || format!("must be in (0, 360] °/s (got {deg_s})"),
    );
}

/// `search.give_up_after_turns` (0: search until the run ends).
pub(super) fn search_give_up_after_turns(c: &mut Checker, turns: u32) {
    c.require(turns <= 100, "search.give_up_after_turns", || {
        format!("must be at most 100 turns, or 0 to search until the run ends (got {turns})")
    });
}

/// `search.pause_ms`.
pub(super) fn search_pause_ms(c: &mut Checker, ms: f64) -> std::time::Duration {
    millis(c, "search.pause_ms", ms, 0.0, 60_000.0)
}

/// `arm.l1_mm` and `arm.l2_mm`: the IK (eq 7.37–7.39) divides by both.
pub(super) fn arm(c: &mut Checker, l1_mm: f64, l2_mm: f64) {
    c.above("arm.l1_mm", l1_mm, 0.0, "mm");
    c.above("arm.l2_mm", l2_mm, 0.0, "mm");
}

/// `mount.*`: the arm base sits above the floor.
pub(super) fn mount(c: &mut Checker, forward_mm: f64, height_mm: f64, plane_offset_mm: f64) {
    c.finite("mount.forward_mm", forward_mm);
    c.above("mount.height_mm", height_mm, 0.0, "mm");
    c.finite("mount.plane_offset_mm", plane_offset_mm);
}

/// `drive.wheel_radius_mm` and `drive.track_width_mm`: the wheel mixing (eq 7.30) divides by
/// both.
pub(super) fn drive(c: &mut Checker, wheel_radius_mm: f64, track_width_mm: f64) {
    c.above("drive.wheel_radius_mm", wheel_radius_mm, 0.0, "mm");
    c.above("drive.track_width_mm", track_width_mm, 0.0, "mm");
}

/// `drive.emf_counts_per_rad_s`: positive, so a forward wheel reads positive counts.
pub(super) fn emf_counts_per_rad_s(c: &mut Checker, counts_per_rad_s: f64) {
    c.above(
        "drive.emf_counts_per_rad_s",
        counts_per_rad_s,
        0.0,
        "counts per rad/s",
    );
}

/// `pots.link1` / `pots.link2` under `key`: counts → angle (eq 6.10–6.11) is inverted, so the
/// slope must not be zero.
pub(super) fn pot(c: &mut Checker, key: &str, rad_per_count: f64, offset_rad: f64) {
    c.require(
        rad_per_count.is_finite() && rad_per_count != 0.0,
        &format!("{key}.rad_per_count"),
        || format!("must be a finite, non-zero slope (got {rad_per_count})"),
    );
    c.finite(&format!("{key}.offset_rad"), offset_rad);
}

/// `servos.pwm_limit`.
pub(super) fn pwm_limit(c: &mut Checker, pwm_limit: i64) {
    c.require((1..=512).contains(&pwm_limit), "servos.pwm_limit", || {
        format!("must be 1..=512 PWM counts (the PWM has 1024 slots, ±512) (got {pwm_limit})")
    });
}

/// Hobby-servo pulses outside this are not servo pulses (thesis §2.3: 1–2 ms, some servos
/// accept 0.5–2.5 ms).
const PULSE_RANGE_US: (i64, i64) = (500, 2500);

/// One servo pulse under `key`.
fn pulse_us(c: &mut Checker, key: &str, pulse_us: i64) {
    c.require(
        (PULSE_RANGE_US.0..=PULSE_RANGE_US.1).contains(&pulse_us),
        key,
        || {
            format!(
                "must be a servo pulse of {}..={} µs (got {pulse_us})",
                PULSE_RANGE_US.0, PULSE_RANGE_US.1
            )
        },
    );
}

/// `servos.pitch` / `servos.roll` under `key`: a non-empty angle range mapped onto a
/// non-empty pulse range (the servo's line divides by both spans).
pub(super) fn servo(
    c: &mut Checker,
    key: &str,
    min_deg: f64,
    max_deg: f64,
    min_pulse_us: i64,
    max_pulse_us: i64,
) {
    c.within(&format!("{key}.min_deg"), min_deg, -360.0, 360.0, "deg");
    c.within(&format!("{key}.max_deg"), max_deg, -360.0, 360.0, "deg");
    c.require(max_deg > min_deg, &format!("{key}.max_deg"), || {
        format!("must be above min_deg = {min_deg} (got {max_deg})")
    });
    pulse_us(c, &format!("{key}.min_pulse_us"), min_pulse_us);
    pulse_us(c, &format!("{key}.max_pulse_us"), max_pulse_us);
    c.require(
        max_pulse_us > min_pulse_us,
        &format!("{key}.max_pulse_us"),
        || format!("must be above min_pulse_us = {min_pulse_us} (got {max_pulse_us})"),
    );
}

/// `servos.finger_open_us` and `servos.finger_closed_us`.
pub(super) fn fingers(c: &mut Checker, open_us: i64, closed_us: i64) {
    pulse_us(c, "servos.finger_open_us", open_us);
    pulse_us(c, "servos.finger_closed_us", closed_us);
    c.require(open_us != closed_us, "servos.finger_closed_us", || {
        "must differ from finger_open_us (the fingers would never move)".into()
    });
}
