//! `robot.toml`: raw form and validation.

use serde::Deserialize;

use super::rules;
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

fn servo(c: &mut Checker, key: &str, raw: &RawServo) -> ServoRange {
    rules::servo(
        c,
        key,
        raw.min_deg,
        raw.max_deg,
        raw.min_pulse_us,
        raw.max_pulse_us,
    );
    ServoRange {
        min_rad: raw.min_deg.to_radians(),
        max_rad: raw.max_deg.to_radians(),
        min_pulse_us: raw.min_pulse_us.clamp(0, u16::MAX as i64) as u16,
        max_pulse_us: raw.max_pulse_us.clamp(0, u16::MAX as i64) as u16,
    }
}

fn pot(c: &mut Checker, key: &str, raw: &RawPot) -> PotCalibration {
    rules::pot(c, key, raw.rad_per_count, raw.offset_rad);
    PotCalibration {
        rad_per_count: raw.rad_per_count,
        offset_rad: raw.offset_rad,
    }
}

/// Parses and validates `robot.toml`.
pub fn parse_robot(source: &Source) -> Result<RobotConfig, ConfigError> {
    let raw: RawRobot = source.parse()?;
    let mut c = Checker::default();
    rules::arm(&mut c, raw.arm.l1_mm, raw.arm.l2_mm);
    let m = &raw.mount;
    rules::mount(&mut c, m.forward_mm, m.height_mm, m.plane_offset_mm);
    rules::drive(&mut c, raw.drive.wheel_radius_mm, raw.drive.track_width_mm);
    rules::emf_counts_per_rad_s(&mut c, raw.drive.emf_counts_per_rad_s);
    let pots = [
        pot(&mut c, "pots.link1", &raw.pots.link1),
        pot(&mut c, "pots.link2", &raw.pots.link2),
    ];
    let s = &raw.servos;
    rules::pwm_limit(&mut c, s.pwm_limit);
    let pitch_servo = servo(&mut c, "servos.pitch", &s.pitch);
    let roll_servo = servo(&mut c, "servos.roll", &s.roll);
    rules::fingers(&mut c, s.finger_open_us, s.finger_closed_us);
    c.finish(source, || RobotConfig {
        arm: ArmGeometry {
            l1_mm: raw.arm.l1_mm,
            l2_mm: raw.arm.l2_mm,
        },
        mount: ArmMount {
            forward_mm: m.forward_mm,
            height_mm: m.height_mm,
            plane_offset_mm: m.plane_offset_mm,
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
