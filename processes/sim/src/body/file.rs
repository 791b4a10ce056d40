//! `physics.toml`: raw form and validation, in the two stages of `momac_types::config`
//! (serde with unknown and missing keys as errors, then a [`Checker`] naming key and line).

use std::path::Path;

use momac_types::config::{Checker, ConfigError, Source};
use serde::Deserialize;

use super::params::{
    BodyParams, HobbyServoParams, LinkParams, MotorParams, PlatformParams, SensingParams,
    ServoParams, TimingParams, WheelParams,
};
use crate::firmware::MotorPolarity;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPhysics {
    timing: RawTiming,
    sensing: RawSensing,
    platform: RawPlatform,
    wheels: RawWheels,
    link1: RawLink,
    link2: RawLink,
    servos: RawServos,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTiming {
    node_period_us: i64,
    physics_step_us: i64,
    servo_frame_us: i64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSensing {
    armature_divider: f64,
    bias_v: f64,
    adc_ref_v: f64,
    shunt_ohm: f64,
    current_gain: f64,
    filter_hz: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlatform {
    mass_kg: f64,
    yaw_inertia_kg_m2: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWheels {
    back_emf_v_s_per_rad: f64,
    resistance_ohm: f64,
    viscous_nm_s_per_rad: f64,
    inertia_kg_m2: f64,
    kinetic_nm: f64,
    static_nm: f64,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "snake_case")]
enum RawPolarity {
    Direct,
    Reversed,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLink {
    mass_kg: f64,
    com_mm: f64,
    inertia_kg_m2: f64,
    back_emf_v_s_per_rad: f64,
    resistance_ohm: f64,
    viscous_nm_s_per_rad: f64,
    rotor_inertia_kg_m2: f64,
    breakaway_nm: f64,
    breakaway_per_load: f64,
    kinetic_ratio: f64,
    spring_nm_per_rad: f64,
    spring_rest_rad: f64,
    min_rad: f64,
    max_rad: f64,
    polarity: RawPolarity,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawServo {
    time_constant_s: f64,
    max_rate_rad_s: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawServos {
    pitch: RawServo,
    roll: RawServo,
    fingers: RawServo,
    finger_open_rad: f64,
}

/// Parses and validates the text of a physics file; `file` names it in errors.
pub fn parse_physics(text: &str, file: &Path) -> Result<BodyParams, ConfigError> {
    parse_physics_source(&Source::from_text(file, text))
}

/// Loads and validates a physics file.
pub fn load_physics(path: impl AsRef<Path>) -> Result<BodyParams, ConfigError> {
    parse_physics_source(&Source::read(path)?)
}

/// A finite number ≥ `min`.
fn at_least(c: &mut Checker, key: &str, value: f64, min: f64, unit: &str) {
    c.require(value.is_finite() && value >= min, key, || {
        format!("must be a finite number of at least {min} {unit} (got {value})")
    });
}

fn microseconds(c: &mut Checker, key: &str, value: i64, min: i64, max: i64) -> u32 {
    c.require((min..=max).contains(&value), key, || {
        format!("must be {min}..={max} µs (got {value})")
    });
    value.clamp(min, max) as u32
}

fn motor(c: &mut Checker, table: &str, k: f64, r: f64, b: f64) -> MotorParams {
    // Above 1000 Ω the current channel's counts would be noise; the firmware's R·i product
    // stays small in 32 bits for any accepted value.
    c.within(
        &format!("{table}.back_emf_v_s_per_rad"),
        k,
        1e-3,
        100.0,
        "V·s/rad",
    );
    c.within(&format!("{table}.resistance_ohm"), r, 1e-3, 1000.0, "Ω");
    at_least(
        c,
        &format!("{table}.viscous_nm_s_per_rad"),
        b,
        0.0,
        "N·m·s/rad",
    );
    MotorParams {
        back_emf_v_s_per_rad: k,
        resistance_ohm: r,
        viscous_nm_s_per_rad: b,
    }
}

fn link(c: &mut Checker, table: &str, raw: &RawLink) -> LinkParams {
    let key = |k: &str| format!("{table}.{k}");
    c.above(&key("mass_kg"), raw.mass_kg, 0.0, "kg");
    c.above(&key("com_mm"), raw.com_mm, 0.0, "mm");
    at_least(c, &key("inertia_kg_m2"), raw.inertia_kg_m2, 0.0, "kg·m²");
    let motor = motor(
        c,
        table,
        raw.back_emf_v_s_per_rad,
        raw.resistance_ohm,
        raw.viscous_nm_s_per_rad,
    );
    at_least(
        c,
        &key("rotor_inertia_kg_m2"),
        raw.rotor_inertia_kg_m2,
        0.0,
        "kg·m²",
    );
    at_least(c, &key("breakaway_nm"), raw.breakaway_nm, 0.0, "N·m");
    at_least(
        c,
        &key("breakaway_per_load"),
        raw.breakaway_per_load,
        0.0,
        "",
    );
    c.within(&key("kinetic_ratio"), raw.kinetic_ratio, 0.0, 1.0, "");
    at_least(
        c,
        &key("spring_nm_per_rad"),
        raw.spring_nm_per_rad,
        0.0,
        "N·m/rad",
    );
    c.within(
        &key("spring_rest_rad"),
        raw.spring_rest_rad,
        -100.0,
        100.0,
        "rad",
    );
    let turn = 2.0 * std::f64::consts::PI;
    c.within(&key("min_rad"), raw.min_rad, -turn, turn, "rad");
    c.within(&key("max_rad"), raw.max_rad, -turn, turn, "rad");
    c.require(raw.max_rad > raw.min_rad, &key("max_rad"), || {
        format!(
            "must be above min_rad = {} (got {})",
            raw.min_rad, raw.max_rad
        )
    });
    LinkParams {
        mass_kg: raw.mass_kg,
        com_mm: raw.com_mm,
        inertia_kg_m2: raw.inertia_kg_m2,
        motor,
        rotor_inertia_kg_m2: raw.rotor_inertia_kg_m2,
        breakaway_nm: raw.breakaway_nm,
        breakaway_per_load: raw.breakaway_per_load,
        kinetic_ratio: raw.kinetic_ratio,
        spring_nm_per_rad: raw.spring_nm_per_rad,
        spring_rest_rad: raw.spring_rest_rad,
        min_rad: raw.min_rad,
        max_rad: raw.max_rad,
        polarity: match raw.polarity {
            RawPolarity::Direct => MotorPolarity::Direct,
            RawPolarity::Reversed => MotorPolarity::Reversed,
        },
    }
}

fn servo(c: &mut Checker, key: &str, raw: &RawServo) -> HobbyServoParams {
    c.within(
        &format!("{key}.time_constant_s"),
        raw.time_constant_s,
        1e-3,
        10.0,
        "s",
    );
    c.within(
        &format!("{key}.max_rate_rad_s"),
        raw.max_rate_rad_s,
        1e-3,
        1000.0,
        "rad/s",
    );
    HobbyServoParams {
        time_constant_s: raw.time_constant_s,
        max_rate_rad_s: raw.max_rate_rad_s,
    }
}

fn parse_physics_source(source: &Source) -> Result<BodyParams, ConfigError> {
    let raw: RawPhysics = source.parse()?;
    let mut c = Checker::default();

    let t = &raw.timing;
    let physics_step_us = microseconds(
        &mut c,
        "timing.physics_step_us",
        t.physics_step_us,
        10,
        1000,
    );
    let node_period_us = microseconds(
        &mut c,
        "timing.node_period_us",
        t.node_period_us,
        100,
        20_000,
    );
    let servo_frame_us = microseconds(
        &mut c,
        "timing.servo_frame_us",
        t.servo_frame_us,
        1000,
        100_000,
    );
    // Node ticks and servo frames fall on physics steps: the laws see a state that exists.
    for (key, period) in [
        ("timing.node_period_us", t.node_period_us),
        ("timing.servo_frame_us", t.servo_frame_us),
    ] {
        c.require(
            t.physics_step_us > 0 && period % t.physics_step_us == 0,
            key,
            || {
                format!(
                    "must be a whole number of physics_step_us = {} (got {period})",
                    t.physics_step_us
                )
            },
        );
    }

    let s = &raw.sensing;
    c.within(
        "sensing.armature_divider",
        s.armature_divider,
        1.0,
        100.0,
        "",
    );
    c.within("sensing.adc_ref_v", s.adc_ref_v, 0.5, 50.0, "V");
    c.require(
        s.bias_v.is_finite() && s.bias_v > 0.0 && s.bias_v < s.adc_ref_v,
        "sensing.bias_v",
        || {
            format!(
                "must lie inside the ADC range 0..{} V (got {})",
                s.adc_ref_v, s.bias_v
            )
        },
    );
    c.within("sensing.shunt_ohm", s.shunt_ohm, 1e-5, 10.0, "Ω");
    c.within("sensing.current_gain", s.current_gain, 1e-3, 1e4, "");
    c.within("sensing.filter_hz", s.filter_hz, 1.0, 1e5, "Hz");

    c.above("platform.mass_kg", raw.platform.mass_kg, 0.0, "kg");
    c.above(
        "platform.yaw_inertia_kg_m2",
        raw.platform.yaw_inertia_kg_m2,
        0.0,
        "kg·m²",
    );

    let w = &raw.wheels;
    let wheel_motor = motor(
        &mut c,
        "wheels",
        w.back_emf_v_s_per_rad,
        w.resistance_ohm,
        w.viscous_nm_s_per_rad,
    );
    c.above("wheels.inertia_kg_m2", w.inertia_kg_m2, 0.0, "kg·m²");
    at_least(&mut c, "wheels.kinetic_nm", w.kinetic_nm, 0.0, "N·m");
    c.require(
        w.static_nm.is_finite() && w.static_nm >= w.kinetic_nm,
        "wheels.static_nm",
        || {
            format!(
                "must be a finite number of at least kinetic_nm = {} N·m (got {})",
                w.kinetic_nm, w.static_nm
            )
        },
    );

    let links = [
        link(&mut c, "link1", &raw.link1),
        link(&mut c, "link2", &raw.link2),
    ];

    let sv = &raw.servos;
    let servos = ServoParams {
        pitch: servo(&mut c, "servos.pitch", &sv.pitch),
        roll: servo(&mut c, "servos.roll", &sv.roll),
        fingers: servo(&mut c, "servos.fingers", &sv.fingers),
        finger_open_rad: sv.finger_open_rad,
    };
    c.within(
        "servos.finger_open_rad",
        sv.finger_open_rad,
        1e-3,
        std::f64::consts::PI,
        "rad",
    );

    c.finish(source, || BodyParams {
        timing: TimingParams {
            node_period_us,
            physics_step_us,
            servo_frame_us,
        },
        sensing: SensingParams {
            armature_divider: s.armature_divider,
            bias_v: s.bias_v,
            adc_ref_v: s.adc_ref_v,
            shunt_ohm: s.shunt_ohm,
            current_gain: s.current_gain,
            filter_hz: s.filter_hz,
        },
        platform: PlatformParams {
            mass_kg: raw.platform.mass_kg,
            yaw_inertia_kg_m2: raw.platform.yaw_inertia_kg_m2,
        },
        wheels: WheelParams {
            motor: wheel_motor,
            inertia_kg_m2: w.inertia_kg_m2,
            kinetic_nm: w.kinetic_nm,
            static_nm: w.static_nm,
        },
        links,
        servos,
    })
}
