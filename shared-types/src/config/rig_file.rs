//! `rig.toml`: raw form and validation (Bouguet's convention, as Table 7.1).

use nalgebra::Isometry3;
use serde::Deserialize;

use super::source::{Checker, ConfigError, Source};
use crate::geometry::rig::{isometry_from_bouguet, isometry_from_rows};
use crate::geometry::{Camera, Distortion, StereoRig};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRig {
    left: RawCamera,
    right: RawCamera,
    stereo: RawStereo,
    arm_from_left: RawTransform,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    width_px: u32,
    height_px: u32,
    fc_px: [f64; 2],
    cc_px: [f64; 2],
    kc: [f64; 4],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStereo {
    om_rad: [f64; 3],
    t_mm: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTransform {
    rows: [[f64; 4]; 4],
}

fn camera(c: &mut Checker, key: &str, raw: &RawCamera) -> Camera {
    c.require(
        (16..=8192).contains(&raw.width_px),
        &format!("{key}.width_px"),
        || format!("must be 16..=8192 px (got {})", raw.width_px),
    );
    c.require(
        (16..=8192).contains(&raw.height_px),
        &format!("{key}.height_px"),
        || format!("must be 16..=8192 px (got {})", raw.height_px),
    );
    for (i, f) in raw.fc_px.iter().enumerate() {
        c.above(&format!("{key}.fc_px[{i}]"), *f, 0.0, "px");
    }
    // A principal point outside the image is a calibration gone wrong (or a file written for
    // another resolution): the image size and the calibration must belong together.
    let size = [raw.width_px as f64, raw.height_px as f64];
    for (i, (cc, size)) in raw.cc_px.iter().zip(size).enumerate() {
        c.within(
            &format!("{key}.cc_px[{i}]"),
            *cc,
            0.0,
            size,
            "px (inside the image)",
        );
    }
    for (i, k) in raw.kc.iter().enumerate() {
        c.within(&format!("{key}.kc[{i}]"), *k, -10.0, 10.0, "");
    }
    Camera {
        fx_px: raw.fc_px[0],
        fy_px: raw.fc_px[1],
        cx_px: raw.cc_px[0],
        cy_px: raw.cc_px[1],
        distortion: Distortion::from_kc(raw.kc),
        width_px: raw.width_px,
        height_px: raw.height_px,
    }
}

/// Parses and validates `rig.toml`.
pub fn parse_rig(source: &Source) -> Result<StereoRig, ConfigError> {
    let raw: RawRig = source.parse()?;
    let mut c = Checker::default();
    let left = camera(&mut c, "left", &raw.left);
    let right = camera(&mut c, "right", &raw.right);
    for i in 0..3 {
        c.within(
            &format!("stereo.om_rad[{i}]"),
            raw.stereo.om_rad[i],
            -std::f64::consts::PI,
            std::f64::consts::PI,
            "rad",
        );
        c.finite(&format!("stereo.t_mm[{i}]"), raw.stereo.t_mm[i]);
    }
    let baseline = raw.stereo.t_mm.iter().map(|v| v * v).sum::<f64>().sqrt();
    c.require(baseline > 1.0, "stereo.t_mm", || {
        format!("baseline is {baseline:.3} mm: the cameras must be apart to triangulate")
    });
    // Point at the offending row where one row alone is wrong.
    let rows = &raw.arm_from_left.rows;
    let mut row_problem = false;
    for (i, row) in rows.iter().take(3).enumerate() {
        let norm = (row[0] * row[0] + row[1] * row[1] + row[2] * row[2]).sqrt();
        if !(norm - 1.0).abs().lt(&1e-6) {
            row_problem = true;
            c.problem(
                &format!("arm_from_left.rows[{i}]"),
                format!(
                    "the rotation part of this row has length {norm}, a rigid transform needs 1"
                ),
            );
        }
    }
    if rows[3] != [0.0, 0.0, 0.0, 1.0] {
        row_problem = true;
        c.problem(
            "arm_from_left.rows[3]",
            "the last row of a rigid transform must be [0, 0, 0, 1]",
        );
    }
    let arm_from_left = match isometry_from_rows(rows) {
        Ok(iso) => iso,
        Err(e) => {
            if !row_problem {
                c.problem("arm_from_left.rows", format!("not a rigid transform: {e}"));
            }
            Isometry3::identity()
        }
    };
    c.finish(source, || StereoRig {
        left,
        right,
        right_from_left: isometry_from_bouguet(raw.stereo.om_rad, raw.stereo.t_mm),
        arm_from_left,
    })
}
