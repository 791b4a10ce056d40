//! `sim.toml`'s camera profiles: how real the simulated cameras look, and which profile a run
//! uses.
//!
//! `sim.toml` holds the profiles as `[camera_profiles.NAME]` tables and selects one with the
//! top-level `camera_profile = "NAME"`; a scenario file may override the selection with its own
//! top-level `camera_profile` key. `capture` (which renders) and `sim` (which owns the file)
//! both load them through [`parse_camera_profiles`], so a broken profile stops the run before
//! any frame, with the file, key and line. Every key of a profile is required (no effect is
//! silently left at a default); `ideal` is the perfectly synchronised, noise-only camera.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use serde::Deserialize;

use super::source::{Checker, ConfigError, Source};

/// The most world-fixed ceiling lamps a profile may place (the scene's fixed capacity).
pub const MAX_LAMPS: usize = 8;

/// The most sub-exposures a blurred frame integrates.
pub const MAX_BLUR_SAMPLES: usize = 16;

/// The most floor highlights a camera image may carry.
pub const MAX_FLOOR_HIGHLIGHTS: usize = 16;

/// One camera profile: every imperfection of the simulated stereo pair, each off at its
/// neutral value (zero, or one for the gains).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraProfile {
    seed: u64,
    max_skew: Duration,
    exposure: Duration,
    blur_samples: usize,
    led_gain: f64,
    bloom_radius_px: f64,
    bloom_fraction: f64,
    gradient_grey: u8,
    window_grey: u8,
    window_centre_mm: [f64; 3],
    window_size_mm: [f64; 2],
    lamp_count: usize,
    lamp_radius_mm: f64,
    lamp_height_mm: f64,
    lamp_spread_mm: f64,
    floor_highlight_count: usize,
    floor_highlight_grey: u8,
    floor_highlight_radius_px: f64,
    frame_jitter: Duration,
    drop_probability: f64,
    vignetting: f64,
    right_gain: f64,
}

impl CameraProfile {
    /// Seed of every random choice of the profile (skew, jitter, drops, clutter placement).
    pub fn seed(&self) -> u64 {
        self.seed
    }
    /// The right camera is exposed between 0 and this after the left, drawn per frame.
    pub fn max_skew(&self) -> Duration {
        self.max_skew
    }
    /// Exposure time, centred on each camera's capture instant (zero: instantaneous).
    pub fn exposure(&self) -> Duration {
        self.exposure
    }
    /// Sub-exposures the exposure is integrated from (1: no motion blur).
    pub fn blur_samples(&self) -> usize {
        self.blur_samples
    }
    /// An LED's radiance relative to the level that just saturates the sensor (≥ 1): a pixel
    /// covered by `1/led_gain` of an LED already reads white.
    pub fn led_gain(&self) -> f64 {
        self.led_gain
    }
    /// Radius of the halo around every bright object, px (0: none).
    pub fn bloom_radius_px(&self) -> f64 {
        self.bloom_radius_px
    }
    /// The halo's light relative to the object's own light (0–1).
    pub fn bloom_fraction(&self) -> f64 {
        self.bloom_fraction
    }
    /// Amplitude of the smooth illumination gradient across each image, grey levels.
    pub fn gradient_grey(&self) -> u8 {
        self.gradient_grey
    }
    /// Grey level of the window (before vignetting and gain; 0: no window).
    pub fn window_grey(&self) -> u8 {
        self.window_grey
    }
    /// Centre of the window in the world frame `F0`, mm (its plane is vertical, facing the
    /// world origin).
    pub fn window_centre_mm(&self) -> [f64; 3] {
        self.window_centre_mm
    }
    /// Width and height of the window, mm.
    pub fn window_size_mm(&self) -> [f64; 2] {
        self.window_size_mm
    }
    /// Ceiling lamps fixed in the world (0 to [`MAX_LAMPS`]).
    pub fn lamp_count(&self) -> usize {
        self.lamp_count
    }
    /// Radius of each lamp (a bright sphere), mm.
    pub fn lamp_radius_mm(&self) -> f64 {
        self.lamp_radius_mm
    }
    /// Height of the lamps above the floor, mm.
    pub fn lamp_height_mm(&self) -> f64 {
        self.lamp_height_mm
    }
    /// The lamps are placed uniformly in the square ±this around the world origin, mm.
    pub fn lamp_spread_mm(&self) -> f64 {
        self.lamp_spread_mm
    }
    /// Specular highlights on the floor per camera image (they move with the robot, so they
    /// stay put in the image).
    pub fn floor_highlight_count(&self) -> usize {
        self.floor_highlight_count
    }
    /// Peak grey level a floor highlight adds.
    pub fn floor_highlight_grey(&self) -> u8 {
        self.floor_highlight_grey
    }
    /// Radius of a floor highlight, px.
    pub fn floor_highlight_radius_px(&self) -> f64 {
        self.floor_highlight_radius_px
    }
    /// Each frame's capture instant lies between 0 and this after its grid slot.
    pub fn frame_jitter(&self) -> Duration {
        self.frame_jitter
    }
    /// Probability that a grid slot gives no frame at all (the camera dropped it).
    pub fn drop_probability(&self) -> f64 {
        self.drop_probability
    }
    /// Fraction of the light lost in the image corners (0: none; quadratic in the distance
    /// from the image centre).
    pub fn vignetting(&self) -> f64 {
        self.vignetting
    }
    /// The right camera's gain relative to the left's.
    pub fn right_gain(&self) -> f64 {
        self.right_gain
    }

    /// Whether the profile changes nothing: the renderer then draws exactly the ideal image.
    pub fn is_ideal(&self) -> bool {
        self.max_skew.is_zero()
            && (self.exposure.is_zero() || self.blur_samples == 1)
            && self.led_gain == 1.0
            && (self.bloom_radius_px == 0.0 || self.bloom_fraction == 0.0)
            && self.gradient_grey == 0
            && self.window_grey == 0
            && self.lamp_count == 0
            && (self.floor_highlight_count == 0 || self.floor_highlight_grey == 0)
            && self.frame_jitter.is_zero()
            && self.drop_probability == 0.0
            && self.vignetting == 0.0
            && self.right_gain == 1.0
    }

    /// The perfect camera pair: synchronised, instantaneous, no clutter.
    pub fn ideal() -> Self {
        Self {
            seed: 1,
            max_skew: Duration::ZERO,
            exposure: Duration::ZERO,
            blur_samples: 1,
            led_gain: 1.0,
            bloom_radius_px: 0.0,
            bloom_fraction: 0.0,
            gradient_grey: 0,
            window_grey: 0,
            window_centre_mm: [0.0; 3],
            window_size_mm: [0.0; 2],
            lamp_count: 0,
            lamp_radius_mm: 0.0,
            lamp_height_mm: 0.0,
            lamp_spread_mm: 0.0,
            floor_highlight_count: 0,
            floor_highlight_grey: 0,
            floor_highlight_radius_px: 0.0,
            frame_jitter: Duration::ZERO,
            drop_probability: 0.0,
            vignetting: 0.0,
            right_gain: 1.0,
        }
    }

    /// Two unsynchronised USB cameras in a lit lab.
    pub fn lab() -> Self {
        Self {
            seed: 1,
            max_skew: Duration::from_millis(8),
            exposure: Duration::from_millis(6),
            blur_samples: 3,
            led_gain: 3.0,
            bloom_radius_px: 3.0,
            bloom_fraction: 0.3,
            gradient_grey: 25,
            window_grey: 150,
            window_centre_mm: [3500.0, 2500.0, 1300.0],
            window_size_mm: [1200.0, 1000.0],
            lamp_count: 4,
            lamp_radius_mm: 40.0,
            lamp_height_mm: 1800.0,
            lamp_spread_mm: 5000.0,
            floor_highlight_count: 3,
            floor_highlight_grey: 120,
            floor_highlight_radius_px: 3.0,
            frame_jitter: Duration::from_millis(1),
            drop_probability: 0.01,
            vignetting: 0.25,
            right_gain: 0.92,
        }
    }

    /// Everything worse: long skew and exposure, a saturating window, lamps and glints.
    pub fn harsh() -> Self {
        Self {
            seed: 1,
            max_skew: Duration::from_millis(15),
            exposure: Duration::from_millis(16),
            blur_samples: 4,
            led_gain: 6.0,
            bloom_radius_px: 5.0,
            bloom_fraction: 0.5,
            gradient_grey: 50,
            window_grey: 230,
            window_centre_mm: [3500.0, 2500.0, 1300.0],
            window_size_mm: [1600.0, 1200.0],
            lamp_count: 8,
            lamp_radius_mm: 60.0,
            lamp_height_mm: 1800.0,
            lamp_spread_mm: 5000.0,
            floor_highlight_count: 6,
            floor_highlight_grey: 230,
            floor_highlight_radius_px: 4.0,
            frame_jitter: Duration::from_millis(3),
            drop_probability: 0.05,
            vignetting: 0.45,
            right_gain: 0.8,
        }
    }
}

/// The profiles of `sim.toml` and the one it selects.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraProfiles {
    selected: String,
    profiles: BTreeMap<String, CameraProfile>,
}

impl Default for CameraProfiles {
    /// The shipped `sim.toml`: `ideal`, `lab` and `harsh`, `lab` selected.
    fn default() -> Self {
        Self {
            selected: "lab".into(),
            profiles: [
                ("ideal", CameraProfile::ideal()),
                ("lab", CameraProfile::lab()),
                ("harsh", CameraProfile::harsh()),
            ]
            .into_iter()
            .map(|(n, p)| (n.to_string(), p))
            .collect(),
        }
    }
}

impl CameraProfiles {
    /// The name `sim.toml` selects.
    pub fn selected_name(&self) -> &str {
        &self.selected
    }

    /// The profile `sim.toml` selects.
    pub fn selected(&self) -> &CameraProfile {
        &self.profiles[&self.selected]
    }

    /// The profile called `name`, if there is one.
    pub fn get(&self, name: &str) -> Option<&CameraProfile> {
        self.profiles.get(name)
    }

    /// Every profile's name, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.profiles.keys().map(String::as_str)
    }

    /// `"harsh, ideal, lab"`: for messages.
    fn known(&self) -> String {
        self.names().collect::<Vec<_>>().join(", ")
    }

    /// The profile a run of `scenario` uses: the scenario's top-level `camera_profile` if it
    /// has one, else `sim.toml`'s selection. Returns its name and the profile.
    ///
    /// # Errors
    ///
    /// The scenario's file, line and key for a `camera_profile` that is not a string or names
    /// no profile (the message lists the known ones).
    pub fn for_scenario(&self, scenario: &Source) -> Result<(&str, &CameraProfile), ConfigError> {
        #[derive(Deserialize)]
        struct RawScenario {
            camera_profile: Option<String>,
        }
        let raw: RawScenario = scenario.parse()?;
        match raw.camera_profile {
            None => Ok((self.selected_name(), self.selected())),
            Some(name) => match self.profiles.get_key_value(&name) {
                Some((k, p)) => Ok((k.as_str(), p)),
                None => Err(scenario.invalid(vec![(
                    "camera_profile".into(),
                    format!(
                        "no camera profile `{name}` in sim.toml (known: {})",
                        self.known()
                    ),
                )])),
            },
        }
    }

    /// [`CameraProfiles::for_scenario`] for the scenario file at `path`.
    ///
    /// # Errors
    ///
    /// As [`CameraProfiles::for_scenario`], and the file unreadable.
    pub fn for_scenario_file(
        &self,
        path: impl AsRef<Path>,
    ) -> Result<(&str, &CameraProfile), ConfigError> {
        self.for_scenario(&Source::read(path)?)
    }
}

#[derive(Debug, Deserialize)]
struct RawFile {
    camera_profile: String,
    camera_profiles: BTreeMap<String, RawProfile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProfile {
    seed: i64,
    max_skew_ms: f64,
    exposure_ms: f64,
    blur_samples: i64,
    led_gain: f64,
    bloom_radius_px: f64,
    bloom_fraction: f64,
    gradient_grey: i64,
    window_grey: i64,
    window_centre_mm: [f64; 3],
    window_size_mm: [f64; 2],
    lamp_count: i64,
    lamp_radius_mm: f64,
    lamp_height_mm: f64,
    lamp_spread_mm: f64,
    floor_highlight_count: i64,
    floor_highlight_grey: i64,
    floor_highlight_radius_px: f64,
    frame_jitter_ms: f64,
    drop_probability: f64,
    vignetting: f64,
    right_gain: f64,
}

fn ms(v: f64) -> Duration {
    Duration::from_secs_f64(if v.is_finite() && v > 0.0 {
        v / 1000.0
    } else {
        0.0
    })
}

fn grey(c: &mut Checker, key: &str, v: i64) -> u8 {
    c.require((0..=255).contains(&v), key, || {
        format!("must be a grey level 0..=255 (got {v})")
    });
    v.clamp(0, 255) as u8
}

fn count(c: &mut Checker, key: &str, v: i64, max: usize) -> usize {
    c.require((0..=max as i64).contains(&v), key, || {
        format!("must be 0..={max} (got {v})")
    });
    v.clamp(0, max as i64) as usize
}

fn check_profile(c: &mut Checker, name: &str, r: &RawProfile) -> CameraProfile {
    let k = |key: &str| format!("camera_profiles.{name}.{key}");
    c.require(r.seed >= 0, &k("seed"), || {
        format!("must be a non-negative integer (got {})", r.seed)
    });
    // The right image is moved from the world truth by up to the skew: the renderer
    // extrapolates the truth by at most 50 ms.
    c.within(&k("max_skew_ms"), r.max_skew_ms, 0.0, 40.0, "ms");
    c.within(&k("exposure_ms"), r.exposure_ms, 0.0, 40.0, "ms");
    c.require(
        (1..=MAX_BLUR_SAMPLES as i64).contains(&r.blur_samples),
        &k("blur_samples"),
        || format!("must be 1..={MAX_BLUR_SAMPLES} (got {})", r.blur_samples),
    );
    c.within(&k("led_gain"), r.led_gain, 1.0, 100.0, "× saturation");
    c.within(&k("bloom_radius_px"), r.bloom_radius_px, 0.0, 16.0, "px");
    c.within(&k("bloom_fraction"), r.bloom_fraction, 0.0, 1.0, "");
    let gradient_grey = grey(c, &k("gradient_grey"), r.gradient_grey);
    let window_grey = grey(c, &k("window_grey"), r.window_grey);
    for (i, v) in r.window_centre_mm.iter().enumerate() {
        c.finite(&format!("{}[{i}]", k("window_centre_mm")), *v);
    }
    for (i, v) in r.window_size_mm.iter().enumerate() {
        let key = format!("{}[{i}]", k("window_size_mm"));
        if window_grey > 0 {
            c.within(
                &key,
                *v,
                1.0,
                100_000.0,
                "mm (a window with a grey level needs a size)",
            );
        } else {
            c.within(&key, *v, 0.0, 100_000.0, "mm");
        }
    }
    // A window around the world origin would face nowhere.
    let [wx, wy, _] = r.window_centre_mm;
    c.require(
        window_grey == 0 || wx.hypot(wy) >= 100.0,
        &k("window_centre_mm"),
        || "must be at least 100 mm from the world's vertical axis (the window faces it)".into(),
    );
    let lamp_count = count(c, &k("lamp_count"), r.lamp_count, MAX_LAMPS);
    if lamp_count > 0 {
        c.within(&k("lamp_radius_mm"), r.lamp_radius_mm, 1.0, 1000.0, "mm");
    } else {
        c.within(&k("lamp_radius_mm"), r.lamp_radius_mm, 0.0, 1000.0, "mm");
    }
    c.within(&k("lamp_height_mm"), r.lamp_height_mm, 0.0, 20_000.0, "mm");
    c.within(&k("lamp_spread_mm"), r.lamp_spread_mm, 0.0, 50_000.0, "mm");
    let floor_highlight_count = count(
        c,
        &k("floor_highlight_count"),
        r.floor_highlight_count,
        MAX_FLOOR_HIGHLIGHTS,
    );
    let floor_highlight_grey = grey(c, &k("floor_highlight_grey"), r.floor_highlight_grey);
    if floor_highlight_count > 0 {
        c.within(
            &k("floor_highlight_radius_px"),
            r.floor_highlight_radius_px,
            0.5,
            32.0,
            "px",
        );
    } else {
        c.within(
            &k("floor_highlight_radius_px"),
            r.floor_highlight_radius_px,
            0.0,
            32.0,
            "px",
        );
    }
    c.within(&k("frame_jitter_ms"), r.frame_jitter_ms, 0.0, 100.0, "ms");
    c.within(&k("drop_probability"), r.drop_probability, 0.0, 0.5, "");
    c.within(&k("vignetting"), r.vignetting, 0.0, 0.9, "");
    c.within(
        &k("right_gain"),
        r.right_gain,
        0.5,
        2.0,
        "× the left camera's",
    );
    CameraProfile {
        seed: r.seed.max(0) as u64,
        max_skew: ms(r.max_skew_ms),
        exposure: ms(r.exposure_ms),
        blur_samples: r.blur_samples.clamp(1, MAX_BLUR_SAMPLES as i64) as usize,
        led_gain: r.led_gain,
        bloom_radius_px: r.bloom_radius_px,
        bloom_fraction: r.bloom_fraction,
        gradient_grey,
        window_grey,
        window_centre_mm: r.window_centre_mm,
        window_size_mm: r.window_size_mm,
        lamp_count,
        lamp_radius_mm: r.lamp_radius_mm,
        lamp_height_mm: r.lamp_height_mm,
        lamp_spread_mm: r.lamp_spread_mm,
        floor_highlight_count,
        floor_highlight_grey,
        floor_highlight_radius_px: r.floor_highlight_radius_px,
        frame_jitter: ms(r.frame_jitter_ms),
        drop_probability: r.drop_probability,
        vignetting: r.vignetting,
        right_gain: r.right_gain,
    }
}

/// Parses and validates the camera profiles of `sim.toml` (its other keys are `sim`'s and
/// left alone here).
///
/// # Errors
///
/// Every problem with its key and line: a missing or unknown profile key, a value out of
/// range, or a `camera_profile` selection that names no profile (listing the known ones).
pub fn parse_camera_profiles(source: &Source) -> Result<CameraProfiles, ConfigError> {
    let raw: RawFile = source.parse()?;
    let mut c = Checker::default();
    let profiles: BTreeMap<String, CameraProfile> = raw
        .camera_profiles
        .iter()
        .map(|(name, r)| (name.clone(), check_profile(&mut c, name, r)))
        .collect();
    if !profiles.contains_key(&raw.camera_profile) {
        let known = profiles.keys().cloned().collect::<Vec<_>>().join(", ");
        c.problem(
            "camera_profile",
            format!(
                "no profile `{}` among [camera_profiles.*] (known: {known})",
                raw.camera_profile
            ),
        );
    }
    c.finish(source, || CameraProfiles {
        selected: raw.camera_profile,
        profiles,
    })
}

/// Loads and validates the camera profiles of the `sim.toml` at `path`.
///
/// # Errors
///
/// As [`parse_camera_profiles`], and the file unreadable.
pub fn load_camera_profiles(path: impl AsRef<Path>) -> Result<CameraProfiles, ConfigError> {
    parse_camera_profiles(&Source::read(path)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> String {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml");
        std::fs::read_to_string(path).unwrap()
    }

    #[test]
    fn the_shipped_file_holds_the_default_profiles() {
        let profiles = parse_camera_profiles(&Source::from_text("sim.toml", shipped()))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(profiles, CameraProfiles::default());
        assert!(profiles.get("ideal").unwrap().is_ideal());
        assert!(!profiles.get("lab").unwrap().is_ideal());
        assert!(!profiles.get("harsh").unwrap().is_ideal());
    }

    #[test]
    fn an_unknown_selection_lists_the_known_profiles_with_its_line() {
        let text = shipped().replace("camera_profile = \"lab\"", "camera_profile = \"lab2\"");
        let err = parse_camera_profiles(&Source::from_text("sim.toml", text.clone())).unwrap_err();
        let line = 1 + text
            .lines()
            .position(|l| l.starts_with("camera_profile ="))
            .unwrap();
        let s = err.to_string();
        assert!(
            s.starts_with(&format!("sim.toml:{line}: `camera_profile`")),
            "{s}"
        );
        assert!(s.contains("harsh, ideal, lab"), "{s}");
    }

    #[test]
    fn out_of_range_and_unknown_profile_keys_name_key_and_line() {
        let text = shipped();
        let bad = text.replacen("drop_probability = 0.05", "drop_probability = 0.9", 1);
        assert_ne!(bad, text);
        let err = parse_camera_profiles(&Source::from_text("sim.toml", bad)).unwrap_err();
        assert!(
            err.mentions("camera_profiles.harsh.drop_probability"),
            "{err}"
        );
        assert!(err.problems[0].line.is_some(), "{err}");
        let bad = text.replacen("right_gain = 0.8", "right_gain = 0.8\nblurr = 1", 1);
        let err = parse_camera_profiles(&Source::from_text("sim.toml", bad)).unwrap_err();
        assert!(err.to_string().contains("blurr"), "{err}");
        assert!(err.problems[0].line.is_some(), "{err}");
    }

    #[test]
    fn a_scenario_overrides_the_selection_and_an_unknown_name_is_refused() {
        let profiles = CameraProfiles::default();
        let plain = Source::from_text("s.toml", "name = \"x\"\n");
        assert_eq!(profiles.for_scenario(&plain).unwrap().0, "lab");
        let lab = Source::from_text("s.toml", "name = \"x\"\ncamera_profile = \"harsh\"\n");
        let (name, p) = profiles.for_scenario(&lab).unwrap();
        assert_eq!((name, p), ("harsh", &CameraProfile::harsh()));
        let bad = Source::from_text("s.toml", "name = \"x\"\ncamera_profile = \"hrash\"\n");
        let err = profiles.for_scenario(&bad).unwrap_err().to_string();
        assert!(err.starts_with("s.toml:2: `camera_profile`"), "{err}");
        assert!(err.contains("known: harsh, ideal, lab"), "{err}");
        let wrong = Source::from_text("s.toml", "camera_profile = 3\n");
        assert!(profiles.for_scenario(&wrong).is_err());
    }
}
