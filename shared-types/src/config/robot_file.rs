//! `robot.toml`: raw form and validation.

use serde::Deserialize;

use super::source::{Checker, ConfigError, Source};
use super::typed::{FingerPulses, RobotConfig, ServoRange};
use crate::geometry::{ArmGeometry, ArmMount, DriveGeometry, PotCalibration};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    arm: RawArm,
    mount: RawMount,
    drive: RawDrive,
    pots: RawPots,
    servos: RawServos,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawArm {
    l1_mm: f64,
    l2_mm: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMount {
    forward_mm: f64,
    height_mm: f64,
    plane_offset_mm: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDrive {
    wheel_radius_mm: f64,
    track_width_mm: f64,
    emf_counts_per_rad_s: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPots {
    link1: RawPot,
    link2: RawPot,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPot {
    rad_per_count: f64,
    offset_rad: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawServos {
    pwm_limit: i64,
    pitch: RawServo,
    roll: RawServo,
    finger_open_us: i64,
    finger_closed_us: i64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawServo {
    min_deg: f64,
    max_deg: f64,
    min_pulse_us: i64,
    max_pulse_us: i64,
}

/// Hobby-servo pulses outside this are not servo pulses (thesis §2.3: 1–2 ms, some servos
/// accept 0.5–2.5 ms).
const PULSE_RANGE_US: (i64, i64) = (500, 2500);

fn servo(c: &mut Checker, key: &str, raw: &RawServo) -> ServoRange {
    c.within(&format!("{key}.min_deg"), raw.min_deg, -360.0, 360.0, "deg");
    c.within(&format!("{key}.max_deg"), raw.max_deg, -360.0, 360.0, "deg");
    c.require(raw.max_deg > raw.min_deg, &format!("{key}.max_deg"), || {
        format!(
            "must be above min_deg = {} (got {})",
            raw.min_deg, raw.max_deg
        )
    });
    for (k, v) in [
        ("min_pulse_us", raw.min_pulse_us),
        ("max_pulse_us", raw.max_pulse_us),
    ] {
        c.require(
            (PULSE_RANGE_US.0..=PULSE_RANGE_US.1).contains(&v),
            &format!("{key}.{k}"),
            || {
                format!(
                    "must be a servo pulse of {}..={} µs (got {v})",
                    PULSE_RANGE_US.0, PULSE_RANGE_US.1
                )
            },
        );
    }
    c.require(
        raw.max_pulse_us > raw.min_pulse_us,
        &format!("{key}.max_pulse_us"),
        || {
            format!(
                "must be above min_pulse_us = {} (got {})",
                raw.min_pulse_us, raw.max_pulse_us
            )
        },
    );
    ServoRange {
        min_rad: raw.min_deg.to_radians(),
        max_rad: raw.max_deg.to_radians(),
        min_pulse_us: raw.min_pulse_us.clamp(0, u16::MAX as i64) as u16,
        max_pulse_us: raw.max_pulse_us.clamp(0, u16::MAX as i64) as u16,
    }
}

fn pot(c: &mut Checker, key: &str, raw: &RawPot) -> PotCalibration {
    c.require(
        raw.rad_per_count.is_finite() && raw.rad_per_count != 0.0,
        &format!("{key}.rad_per_count"),
        || {
            format!(
                "must be a finite, non-zero slope (got {})",
                raw.rad_per_count
            )
        },
    );
    c.finite(&format!("{key}.offset_rad"), raw.offset_rad);
    PotCalibration {
        rad_per_count: raw.rad_per_count,
        offset_rad: raw.offset_rad,
    }
}

/// Parses and validates `robot.toml`.
pub fn parse_robot(source: &Source) -> Result<RobotConfig, ConfigError> {
    let raw: RawRobot = source.parse()?;
    let mut c = Checker::default();
    c.above("arm.l1_mm", raw.arm.l1_mm, 0.0, "mm");
    c.above("arm.l2_mm", raw.arm.l2_mm, 0.0, "mm");
    c.finite("mount.forward_mm", raw.mount.forward_mm);
    c.above("mount.height_mm", raw.mount.height_mm, 0.0, "mm");
    c.finite("mount.plane_offset_mm", raw.mount.plane_offset_mm);
    c.above(
        "drive.wheel_radius_mm",
        raw.drive.wheel_radius_mm,
        0.0,
        "mm",
    );
    c.above("drive.track_width_mm", raw.drive.track_width_mm, 0.0, "mm");
    c.above(
        "drive.emf_counts_per_rad_s",
        raw.drive.emf_counts_per_rad_s,
        0.0,
        "counts per rad/s",
    );
    let pots = [
        pot(&mut c, "pots.link1", &raw.pots.link1),
        pot(&mut c, "pots.link2", &raw.pots.link2),
    ];
    let s = &raw.servos;
    c.require((1..=512).contains(&s.pwm_limit), "servos.pwm_limit", || {
        format!(
            "must be 1..=512 PWM counts (the PWM has 1024 slots, ±512) (got {})",
            s.pwm_limit
        )
    });
    let pitch_servo = servo(&mut c, "servos.pitch", &s.pitch);
    let roll_servo = servo(&mut c, "servos.roll", &s.roll);
    for (k, v) in [
        ("servos.finger_open_us", s.finger_open_us),
        ("servos.finger_closed_us", s.finger_closed_us),
    ] {
        c.require(
            (PULSE_RANGE_US.0..=PULSE_RANGE_US.1).contains(&v),
            k,
            || {
                format!(
                    "must be a servo pulse of {}..={} µs (got {v})",
                    PULSE_RANGE_US.0, PULSE_RANGE_US.1
                )
            },
        );
    }
    c.require(
        s.finger_open_us != s.finger_closed_us,
        "servos.finger_closed_us",
        || "must differ from finger_open_us (the fingers would never move)".into(),
    );
    c.finish(source, || RobotConfig {
        arm: ArmGeometry {
            l1_mm: raw.arm.l1_mm,
            l2_mm: raw.arm.l2_mm,
        },
        mount: ArmMount {
            forward_mm: raw.mount.forward_mm,
            height_mm: raw.mount.height_mm,
            plane_offset_mm: raw.mount.plane_offset_mm,
        },
        drive: DriveGeometry {
            wheel_radius_mm: raw.drive.wheel_radius_mm,
            track_width_mm: raw.drive.track_width_mm,
        },
        wheel_emf_counts_per_rad_s: raw.drive.emf_counts_per_rad_s,
        pots,
        pitch_servo,
        roll_servo,
        fingers: FingerPulses {
            open_us: s.finger_open_us as u16,
            closed_us: s.finger_closed_us as u16,
        },
        pwm_limit: s.pwm_limit as i16,
    })
}
