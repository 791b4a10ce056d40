//! `controller.toml`: raw form and validation (Tables 7.2/7.3, SPEC §4–§7).

use std::time::Duration;

use serde::Deserialize;

use super::rules;
use super::source::{Checker, ConfigError, Source};
use super::typed::{
    BiasLine, BlobSelection, ControllerConfig, JointsConfig, PBiasGains, PiGains, PlatformConfig,
    PredictionConfig, ReferenceColumn, SearchConfig, SegmentConfig, SequencerConfig, SequencerMode,
    TriangulationConfig, TurnDirection,
};
use crate::msg::{JointLaw, Predictor, Triangulation};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawController {
    segment: RawSegment,
    triangulation: RawTriangulation,
    prediction: RawPrediction,
    platform: RawPlatform,
    sequencer: RawSequencer,
    search: RawSearch,
    wheels: RawPi,
    joints: RawJoints,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSegment {
    threshold: i64,
    min_area_px: i64,
    max_area_px: i64,
    elongation_ratio: f64,
    selection: BlobSelection,
    tracking_gate_px: i64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTriangulation {
    method: Triangulation,
    epipolar_tolerance_px: f64,
    max_range_mm: f64,
    floor_margin_mm: f64,
    ceiling_mm: f64,
    skew_compensation: bool,
    skew_velocity_max_gap_ms: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPrediction {
    method: Predictor,
    kalman_accel_noise: f64,
    kalman_measurement_noise_mm: f64,
    alpha: f64,
    beta: f64,
    max_extrapolation_ms: f64,
}

#[derive(Debug, Deserialize)]
#[serde(rename_all = "snake_case")]
enum RawReferenceColumn {
    Fixed,
    Depth,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlatform {
    stop_distance_mm: f64,
    max_speed_mm_s: f64,
    angular_width_px: f64,
    linear_width_mm: f64,
    max_turn_mm_s: f64,
    track_integral_ms: f64,
    reference_column: RawReferenceColumn,
    fixed_column_px: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSequencer {
    mode: SequencerMode,
    orient_tolerance_px: f64,
    reach_tolerance_mm: f64,
    grip_tolerance_mm: f64,
    grip_dwell_ms: f64,
    close_time_ms: f64,
    lost_timeout_ms: f64,
    workspace_limit_mm: f64,
    unreachable_after_ms: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSearch {
    turn_rate_deg_s: f64,
    default_direction: TurnDirection,
    pause_ms: f64,
    give_up_after_turns: u32,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPi {
    kp: i64,
    ki: i64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLine {
    slope: f64,
    offset: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPBias {
    kp: i64,
    minus: RawLine,
    plus: RawLine,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLink {
    pi: RawPi,
    p_bias: RawPBias,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoints {
    law: JointLaw,
    link1: RawLink,
    link2: RawLink,
}

/// Gains beyond this would overflow the firmware's 32-bit products (e ≤ 1023 counts); the
/// fixed-point laws in `momac_sim::firmware` rely on it (a test there keeps the two equal).
pub const MAX_GAIN: i64 = 1 << 20;

/// A duration given in milliseconds.
pub(super) fn millis(c: &mut Checker, key: &str, ms: f64, min_ms: f64, max_ms: f64) -> Duration {
    c.within(key, ms, min_ms, max_ms, "ms");
    if ms.is_finite() && ms >= 0.0 {
        Duration::from_secs_f64(ms / 1000.0)
    } else {
        Duration::ZERO
    }
}

fn pi(c: &mut Checker, key: &str, raw: &RawPi) -> PiGains {
    for (k, v) in [("kp", raw.kp), ("ki", raw.ki)] {
        c.require((0..=MAX_GAIN).contains(&v), &format!("{key}.{k}"), || {
            format!("must be 0..={MAX_GAIN} (got {v})")
        });
    }
    PiGains {
        kp: raw.kp.clamp(0, MAX_GAIN) as i32,
        ki: raw.ki.clamp(0, MAX_GAIN) as i32,
    }
}

fn line(c: &mut Checker, key: &str, raw: &RawLine) -> BiasLine {
    c.within(
        &format!("{key}.slope"),
        raw.slope,
        -16.0,
        16.0,
        "PWM counts per ADC count",
    );
    c.within(
        &format!("{key}.offset"),
        raw.offset,
        -4096.0,
        4096.0,
        "PWM counts",
    );
    BiasLine {
        slope: raw.slope,
        offset: raw.offset,
    }
}

fn p_bias(c: &mut Checker, key: &str, raw: &RawPBias) -> PBiasGains {
    c.require(
        (0..=MAX_GAIN).contains(&raw.kp),
        &format!("{key}.kp"),
        || format!("must be 0..={MAX_GAIN} (got {})", raw.kp),
    );
    PBiasGains {
        kp: raw.kp.clamp(0, MAX_GAIN) as i32,
        bias_minus: line(c, &format!("{key}.minus"), &raw.minus),
        bias_plus: line(c, &format!("{key}.plus"), &raw.plus),
    }
}

/// Parses and validates `controller.toml`.
pub fn parse_controller(source: &Source) -> Result<ControllerConfig, ConfigError> {
    let raw: RawController = source.parse()?;
    let mut c = Checker::default();

    let s = &raw.segment;
    rules::threshold(&mut c, s.threshold);
    rules::min_area_px(&mut c, s.min_area_px);
    rules::max_area_px(&mut c, s.min_area_px, s.max_area_px);
    rules::tracking_gate_px(&mut c, s.tracking_gate_px);
    rules::elongation_ratio(&mut c, s.elongation_ratio);

    let t = &raw.triangulation;
    rules::triangulation_bounds(
        &mut c,
        t.epipolar_tolerance_px,
        t.max_range_mm,
        t.floor_margin_mm,
        t.ceiling_mm,
    );
    let skew_velocity_max_gap = millis(
        &mut c,
        "triangulation.skew_velocity_max_gap_ms",
        t.skew_velocity_max_gap_ms,
        1.0,
        10_000.0,
    );

    let p = &raw.prediction;
    rules::kalman_noise(&mut c, p.kalman_accel_noise, p.kalman_measurement_noise_mm);
    rules::alpha_beta(&mut c, p.alpha, p.beta);
    let max_extrapolation = rules::max_extrapolation_ms(&mut c, p.max_extrapolation_ms);

    let pl = &raw.platform;
    c.above("platform.stop_distance_mm", pl.stop_distance_mm, 0.0, "mm");
    c.above("platform.max_speed_mm_s", pl.max_speed_mm_s, 0.0, "mm/s");
    c.above("platform.angular_width_px", pl.angular_width_px, 0.0, "px");
    c.above("platform.linear_width_mm", pl.linear_width_mm, 0.0, "mm");
    c.above("platform.max_turn_mm_s", pl.max_turn_mm_s, 0.0, "mm/s");
    rules::fixed_column_px(&mut c, pl.fixed_column_px);
    let track_integral = rules::track_integral_ms(&mut c, pl.track_integral_ms);
    let reference_column = match pl.reference_column {
        RawReferenceColumn::Fixed => ReferenceColumn::Fixed {
            column_px: pl.fixed_column_px,
        },
        RawReferenceColumn::Depth => ReferenceColumn::Depth,
    };

    let q = &raw.sequencer;
    c.above(
        "sequencer.orient_tolerance_px",
        q.orient_tolerance_px,
        0.0,
        "px",
    );
    c.above(
        "sequencer.reach_tolerance_mm",
        q.reach_tolerance_mm,
        0.0,
        "mm",
    );
    c.above(
        "sequencer.grip_tolerance_mm",
        q.grip_tolerance_mm,
        0.0,
        "mm",
    );
    let grip_dwell = rules::grip_dwell_ms(&mut c, q.grip_dwell_ms);
    let close_time = rules::close_time_ms(&mut c, q.close_time_ms);
    let lost_timeout = millis(
        &mut c,
        "sequencer.lost_timeout_ms",
        q.lost_timeout_ms,
        1.0,
        60_000.0,
    );
    c.above(
        "sequencer.workspace_limit_mm",
        q.workspace_limit_mm,
        0.0,
        "mm",
    );
    let unreachable_after = millis(
        &mut c,
        "sequencer.unreachable_after_ms",
        q.unreachable_after_ms,
        100.0,
        600_000.0,
    );

    let r = &raw.search;
    rules::search_turn_rate_deg_s(&mut c, r.turn_rate_deg_s);
    let search_pause = rules::search_pause_ms(&mut c, r.pause_ms);
    rules::search_give_up_after_turns(&mut c, r.give_up_after_turns);

    let wheel_pi = pi(&mut c, "wheels", &raw.wheels);
    let j = &raw.joints;
    let joints = JointsConfig {
        law: j.law,
        pi: [
            pi(&mut c, "joints.link1.pi", &j.link1.pi),
            pi(&mut c, "joints.link2.pi", &j.link2.pi),
        ],
        p_bias: [
            p_bias(&mut c, "joints.link1.p_bias", &j.link1.p_bias),
            p_bias(&mut c, "joints.link2.p_bias", &j.link2.p_bias),
        ],
    };

    c.finish(source, || ControllerConfig {
        segment: SegmentConfig {
            threshold: s.threshold.clamp(0, 254) as u8,
            min_area_px: s.min_area_px.max(1) as u32,
            max_area_px: s.max_area_px.clamp(1, 1 << 24) as u32,
            elongation_ratio: s.elongation_ratio,
            selection: s.selection,
            tracking_gate_px: s.tracking_gate_px.clamp(1, 4096) as u32,
        },
        triangulation: TriangulationConfig {
            method: t.method,
            epipolar_tolerance_px: t.epipolar_tolerance_px,
            max_range_mm: t.max_range_mm,
            floor_margin_mm: t.floor_margin_mm,
            ceiling_mm: t.ceiling_mm,
            skew_compensation: t.skew_compensation,
            skew_velocity_max_gap,
        },
        prediction: PredictionConfig {
            method: p.method,
            kalman_accel_noise: p.kalman_accel_noise,
            kalman_measurement_noise_mm: p.kalman_measurement_noise_mm,
            alpha: p.alpha,
            beta: p.beta,
            max_extrapolation,
        },
        platform: PlatformConfig {
            stop_distance_mm: pl.stop_distance_mm,
            max_speed_mm_s: pl.max_speed_mm_s,
            angular_width_px: pl.angular_width_px,
            linear_width_mm: pl.linear_width_mm,
            max_turn_mm_s: pl.max_turn_mm_s,
            track_integral,
            reference_column,
        },
        sequencer: SequencerConfig {
            mode: q.mode,
            orient_tolerance_px: q.orient_tolerance_px,
            reach_tolerance_mm: q.reach_tolerance_mm,
            grip_tolerance_mm: q.grip_tolerance_mm,
            grip_dwell,
            close_time,
            lost_timeout,
            workspace_limit_mm: q.workspace_limit_mm,
            unreachable_after,
        },
        search: SearchConfig {
            turn_rate_rad_s: r.turn_rate_deg_s.to_radians(),
            default_direction: r.default_direction,
            pause: search_pause,
            give_up_after_turns: r.give_up_after_turns,
        },
        wheel_pi,
        joints,
    })
}
