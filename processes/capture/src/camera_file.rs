//! `cameras.toml`: which two cameras, at what resolution and rate — the real-hardware capture
//! source's configuration, read in the project's two stages (serde with unknown and missing
//! keys as errors, then validation naming key and line) and checked against the rig file: the
//! cameras must deliver the image size the calibration was made at.

use std::path::Path;

use momac_types::config::{Checker, ConfigError, RigConfig, Source};
use serde::Deserialize;

use crate::camera::{CameraConfig, Device, Pacing};
use crate::source::SourceError;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCameras {
    left: String,
    right: String,
    width_px: i64,
    height_px: i64,
    rate_hz: f64,
    pacing: String,
}

/// Parses and validates `cameras.toml`.
pub fn parse_cameras(source: &Source) -> Result<CameraConfig, ConfigError> {
    let raw: RawCameras = source.parse()?;
    let mut c = Checker::default();
    let mut device = |key: &str, text: &str| match Device::parse(key, text) {
        Ok(d) => Some(d),
        Err(e) => {
            c.problem(key, message(&e));
            None
        }
    };
    let left = device("left", &raw.left);
    let right = device("right", &raw.right);
    let pacing = match raw.pacing.as_str() {
        "as_fast_as_possible" => Pacing::AsFastAsPossible,
        "realtime" => Pacing::Realtime,
        other => {
            c.problem(
                "pacing",
                format!("must be \"realtime\" or \"as_fast_as_possible\" (got {other:?})"),
            );
            Pacing::AsFastAsPossible
        }
    };
    let size = |v: i64| u32::try_from(v).unwrap_or(0);
    let config = left.zip(right).map(|(left, right)| CameraConfig {
        left,
        right,
        width_px: size(raw.width_px),
        height_px: size(raw.height_px),
        rate_hz: raw.rate_hz,
        pacing,
    });
    if let Some(cfg) = &config
        && let Err(SourceError::Config { key, message }) = cfg.validate()
    {
        c.problem(&key, message);
    }
    c.finish(source, || {
        config.expect("devices parsed when the checker is clean")
    })
}

fn message(e: &SourceError) -> String {
    match e {
        SourceError::Config { message, .. } => message.clone(),
        other => other.to_string(),
    }
}

/// Loads `cameras.toml` and checks it against the rig it will be triangulated with.
pub fn load_cameras(path: impl AsRef<Path>, rig: &RigConfig) -> Result<CameraConfig, ConfigError> {
    let source = Source::read(path)?;
    let cfg = parse_cameras(&source)?;
    let mut c = Checker::default();
    let (w, h) = (rig.left.width_px, rig.left.height_px);
    c.require(cfg.width_px == w && cfg.height_px == h, "width_px", || {
        format!(
            "the rig file was calibrated at {w}x{h}; these cameras deliver {}x{} (recalibrate with `momac calibrate`, or set the size the rig was calibrated at)",
            cfg.width_px, cfg.height_px
        )
    });
    c.finish(&source, || cfg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::geometry::StereoRig;

    fn shipped() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/cameras.toml")
    }

    #[test]
    fn the_shipped_file_is_two_640x480_cameras_at_30_hz_and_fits_the_rig() {
        let cfg = load_cameras(shipped(), &StereoRig::thesis()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            cfg,
            CameraConfig::thesis(Device::Index(0), Device::Index(2))
        );
    }

    #[test]
    fn bad_values_name_key_and_line() {
        let text = "left = \"0\"\nright = \"0\"\nwidth_px = 8\nheight_px = 480\nrate_hz = 30.0\npacing = \"fast\"\n";
        let err = parse_cameras(&Source::from_text("cameras.toml", text)).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("cameras.toml:6: `pacing`"), "{msg}");
        // The size is reported first, before the same-device check can be made.
        assert!(
            msg.contains("cameras.toml:3: `width_px`: must be 16..=4096"),
            "{msg}"
        );
        let text = "left = \"\"\nright = \"2\"\nwidth_px = 640\nheight_px = 480\nrate_hz = 30.0\npacing = \"realtime\"\n";
        let err = parse_cameras(&Source::from_text("cameras.toml", text)).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("cameras.toml:1: `left`: empty device"),
            "{err}"
        );
        let text = "left = \"0\"\nright = \"0\"\nwidth_px = 640\nheight_px = 480\nrate_hz = 30.0\npacing = \"realtime\"\n";
        let err = parse_cameras(&Source::from_text("cameras.toml", text)).unwrap_err();
        assert!(
            err.to_string()
                .contains("cameras.toml:2: `right`: the same device"),
            "{err}"
        );
    }

    #[test]
    fn a_size_the_rig_was_not_calibrated_at_is_refused() {
        let dir = std::env::temp_dir().join(format!("momac-cameras-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cameras.toml");
        let text = std::fs::read_to_string(shipped()).unwrap();
        std::fs::write(
            &path,
            text.replace("width_px = 640", "width_px = 1280")
                .replace("height_px = 480", "height_px = 720"),
        )
        .unwrap();
        let err = load_cameras(&path, &StereoRig::thesis()).unwrap_err();
        std::fs::remove_dir_all(&dir).ok();
        assert!(
            err.to_string()
                .contains("`width_px`: the rig file was calibrated at 640x480"),
            "{err}"
        );
    }
}
