//! The campaign's distribution file (`config/campaign.toml`): what randomized scenarios may be.
//!
//! Two stages, as the robot's own configuration files: serde reads [`RawDistribution`] (unknown
//! and missing keys are errors with their line), then [`validate`] checks every range and what
//! they must satisfy together and returns a [`Distribution`], naming file, key and line for
//! every problem at once. The target's height band is checked against the robot that will run
//! the scenarios ([`HeightLimits`], from robot.toml and controller.toml).

use std::path::Path;

use momac_sim::scenario::MAX_TARGET_SPEED_MM_S;
use momac_types::config::{Checker, ConfigError, ControllerConfig, RobotConfig, Source};
use serde::{Deserialize, Serialize};

/// The camera profile names a scenario's `camera_profile` key takes (the contract with sim's
/// scenario parser), plus [`DEFAULT_PROFILE`].
pub const PROFILES: [&str; 3] = ["ideal", "lab", "harsh"];

/// The profile name meaning "write no `camera_profile` key": sim.toml's own choice.
pub const DEFAULT_PROFILE: &str = "default";

/// The most waypoints a generated path has after its start.
pub const MAX_WAYPOINTS: u32 = 16;

/// The longest scenario time limit, s (sim's own bound).
const MAX_TIME_LIMIT_S: f64 = 24.0 * 3600.0;
/// Robot start coordinates stay within this of the origin, mm (sim's bound on positions, less
/// the room a target 3 m away needs).
const MAX_START_MM: f64 = 90_000.0;
/// Farthest target, mm: beyond this an LED is a few pixels and the campaign measures nothing.
const MAX_DISTANCE_MM: f64 = 10_000.0;
/// Sim's LED radius bounds, mm.
const MIN_RADIUS_MM: f64 = 0.1;
const MAX_RADIUS_MM: f64 = 200.0;

/// A closed range `[min, max]` a value is drawn from uniformly.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "[f64; 2]", into = "[f64; 2]")]
pub struct Range {
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Range {
    /// `[min, max]`.
    pub const fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }

    /// Whether `v` lies in the range.
    pub fn contains(&self, v: f64) -> bool {
        (self.min..=self.max).contains(&v)
    }

    /// `max − min`.
    pub fn width(&self) -> f64 {
        self.max - self.min
    }
}

impl From<[f64; 2]> for Range {
    fn from([min, max]: [f64; 2]) -> Self {
        Self { min, max }
    }
}

impl From<Range> for [f64; 2] {
    fn from(r: Range) -> Self {
        [r.min, r.max]
    }
}

/// The range of a whole count, `[min, max]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "[u32; 2]", into = "[u32; 2]")]
pub struct CountRange {
    /// Fewest.
    pub min: u32,
    /// Most.
    pub max: u32,
}

impl From<[u32; 2]> for CountRange {
    fn from([min, max]: [u32; 2]) -> Self {
        Self { min, max }
    }
}

impl From<CountRange> for [u32; 2] {
    fn from(r: CountRange) -> Self {
        [r.min, r.max]
    }
}

/// The distribution as the file has it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDistribution {
    /// Every generated scenario's time limit, s.
    pub time_limit_s: f64,
    /// The robot's start pose.
    pub start: RawStart,
    /// The target at t = 0.
    pub target: RawTarget,
    /// How it moves.
    pub motion: RawMotion,
    /// The camera realism profile.
    pub camera: RawCamera,
}

/// `[start]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawStart {
    /// Mid-axle x in `F0`, mm.
    pub x_mm: Range,
    /// Mid-axle y in `F0`, mm.
    pub y_mm: Range,
    /// Heading in `F0`, degrees.
    pub heading_deg: Range,
}

/// `[target]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTarget {
    /// Floor distance from the arm base at t = 0, mm; every point of a moving target's path
    /// stays in it too.
    pub distance_mm: Range,
    /// Bearing from the robot's heading, degrees, positive to the left.
    pub bearing_deg: Range,
    /// Height of the LED's centre above the floor, mm, over its whole path.
    pub height_mm: Range,
    /// LED radius, mm.
    pub radius_mm: Range,
}

/// `[motion]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMotion {
    /// Relative weight of each kind (0 leaves it out).
    pub weights: KindWeights,
    /// Speed along the path, mm/s.
    pub speed_mm_s: Range,
    /// A line's length, a circle's radius, a waypoint leg's length, mm.
    pub size_mm: Range,
    /// How many points a waypoint path has after its start.
    pub waypoints: CountRange,
}

/// `[motion.weights]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KindWeights {
    /// Standing still.
    #[serde(rename = "static")]
    pub still: f64,
    /// A straight line, once or back and forth.
    pub line: f64,
    /// A horizontal circle.
    pub circle: f64,
    /// Straight legs through random points.
    pub waypoints: f64,
}

/// `[camera]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCamera {
    /// Relative weight of each profile name (`default`, `ideal`, `lab`, `harsh`).
    pub profiles: std::collections::BTreeMap<String, f64>,
}

/// A validated distribution (only [`validate`] makes one).
#[derive(Debug, Clone, PartialEq)]
pub struct Distribution {
    raw: RawDistribution,
    /// `(name, weight)` with weight > 0, in name order.
    profiles: Vec<(String, f64)>,
}

impl Distribution {
    /// The values as read.
    pub fn raw(&self) -> &RawDistribution {
        &self.raw
    }

    /// The profiles with a positive weight, in name order.
    pub fn profiles(&self) -> &[(String, f64)] {
        &self.profiles
    }
}

impl Default for Distribution {
    /// What `config/campaign.toml` holds.
    fn default() -> Self {
        let raw = RawDistribution {
            time_limit_s: 60.0,
            start: RawStart {
                x_mm: Range::new(-2000.0, 2000.0),
                y_mm: Range::new(-2000.0, 2000.0),
                heading_deg: Range::new(-180.0, 180.0),
            },
            target: RawTarget {
                distance_mm: Range::new(800.0, 3000.0),
                bearing_deg: Range::new(-180.0, 180.0),
                height_mm: Range::new(60.0, 300.0),
                radius_mm: Range::new(5.0, 15.0),
            },
            motion: RawMotion {
                weights: KindWeights {
                    still: 1.0,
                    line: 1.0,
                    circle: 1.0,
                    waypoints: 1.0,
                },
                speed_mm_s: Range::new(5.0, 50.0),
                size_mm: Range::new(100.0, 400.0),
                waypoints: CountRange { min: 2, max: 4 },
            },
            camera: RawCamera {
                profiles: [(DEFAULT_PROFILE.to_string(), 1.0)].into(),
            },
        };
        Self {
            profiles: vec![(DEFAULT_PROFILE.to_string(), 1.0)],
            raw,
        }
    }
}

/// The heights a target can be gripped at, from the robot that runs the scenarios: the arm
/// reaches `l1 + l2` from its base, and the sequencer stops the platform with the target
/// `stop_distance_mm` away on the floor, so the wrist reaches `√((l1+l2)² − d_r²)` above and
/// below the base's height there (SPEC §1). Above the floor, the LED's radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeightLimits {
    /// Lowest reachable centre height, mm.
    pub min_mm: f64,
    /// Highest, mm.
    pub max_mm: f64,
}

impl HeightLimits {
    /// The band of the given robot and controller.
    pub fn of(robot: &RobotConfig, controller: &ControllerConfig) -> Self {
        let reach = robot.arm().l1_mm + robot.arm().l2_mm;
        let d_r = controller.platform.stop_distance_mm();
        let half = (reach * reach - d_r * d_r).max(0.0).sqrt();
        let base = robot.mount().height_mm;
        Self {
            min_mm: (base - half).max(0.0),
            max_mm: base + half,
        }
    }
}

/// Reads and validates a distribution file.
pub fn load_distribution(
    path: impl AsRef<Path>,
    heights: HeightLimits,
) -> Result<Distribution, ConfigError> {
    validate(&Source::read(path)?, heights)
}

/// Validates a distribution read into a [`Source`].
pub fn validate(source: &Source, heights: HeightLimits) -> Result<Distribution, ConfigError> {
    let raw: RawDistribution = source.parse()?;
    let mut c = Checker::default();

    c.above("time_limit_s", raw.time_limit_s, 0.0, "s");
    c.require(raw.time_limit_s <= MAX_TIME_LIMIT_S, "time_limit_s", || {
        format!("must not exceed {MAX_TIME_LIMIT_S} s")
    });

    let s = &raw.start;
    range(
        &mut c,
        "start.x_mm",
        s.x_mm,
        -MAX_START_MM,
        MAX_START_MM,
        "mm",
    );
    range(
        &mut c,
        "start.y_mm",
        s.y_mm,
        -MAX_START_MM,
        MAX_START_MM,
        "mm",
    );
    range(
        &mut c,
        "start.heading_deg",
        s.heading_deg,
        -360.0,
        360.0,
        "deg",
    );

    let t = &raw.target;
    range(
        &mut c,
        "target.distance_mm",
        t.distance_mm,
        1.0,
        MAX_DISTANCE_MM,
        "mm",
    );
    range(
        &mut c,
        "target.bearing_deg",
        t.bearing_deg,
        -360.0,
        360.0,
        "deg",
    );
    range(
        &mut c,
        "target.radius_mm",
        t.radius_mm,
        MIN_RADIUS_MM,
        MAX_RADIUS_MM,
        "mm",
    );
    let reach = format!(
        "mm (the band robot.toml's arm reaches at controller.toml's stop_distance_mm: {:.0}..{:.0} mm)",
        heights.min_mm, heights.max_mm
    );
    range(
        &mut c,
        "target.height_mm",
        t.height_mm,
        heights.min_mm,
        heights.max_mm,
        &reach,
    );
    c.require(t.height_mm.min >= t.radius_mm.max, "target.height_mm", || {
        format!(
            "starts at {} mm, below the largest radius {} mm: that LED would be under the floor",
            t.height_mm.min, t.radius_mm.max
        )
    });

    let m = &raw.motion;
    let w = m.weights;
    let weights = [
        ("static", w.still),
        ("line", w.line),
        ("circle", w.circle),
        ("waypoints", w.waypoints),
    ];
    for (name, v) in weights {
        c.require(
            v.is_finite() && v >= 0.0,
            &format!("motion.weights.{name}"),
            || format!("must be a finite weight ≥ 0 (got {v})"),
        );
    }
    c.require(
        weights.iter().map(|(_, v)| v.max(0.0)).sum::<f64>() > 0.0,
        "motion.weights",
        || "at least one kind needs a weight above 0".into(),
    );
    let moving = w.line > 0.0 || w.circle > 0.0 || w.waypoints > 0.0;
    if moving {
        range(
            &mut c,
            "motion.speed_mm_s",
            m.speed_mm_s,
            1e-3,
            MAX_TARGET_SPEED_MM_S,
            "mm/s (sim's limit: the platform's top speed)",
        );
        range(
            &mut c,
            "motion.size_mm",
            m.size_mm,
            1.0,
            MAX_DISTANCE_MM,
            "mm",
        );
        // A path must fit in the distance band: a leg pointing straight at or away from the
        // arm base always does when the band is twice the longest leg wide.
        c.require(
            t.distance_mm.width() >= 2.0 * m.size_mm.max,
            "motion.size_mm",
            || {
                format!(
                    "the longest path leg {} mm needs target.distance_mm at least twice as wide (it is {} mm)",
                    m.size_mm.max,
                    t.distance_mm.width()
                )
            },
        );
    }
    c.require(
        m.waypoints.min >= 1
            && m.waypoints.min <= m.waypoints.max
            && m.waypoints.max <= MAX_WAYPOINTS,
        "motion.waypoints",
        || {
            format!(
                "must be [min, max] with 1 ≤ min ≤ max ≤ {MAX_WAYPOINTS} (got [{}, {}])",
                m.waypoints.min, m.waypoints.max
            )
        },
    );

    let mut profiles = Vec::new();
    for (name, v) in &raw.camera.profiles {
        let key = format!("camera.profiles.{name}");
        c.require(
            name == DEFAULT_PROFILE || PROFILES.contains(&name.as_str()),
            &key,
            || format!("unknown profile: `{DEFAULT_PROFILE}` or one of {PROFILES:?}"),
        );
        c.require(v.is_finite() && *v >= 0.0, &key, || {
            format!("must be a finite weight ≥ 0 (got {v})")
        });
        if v.is_finite() && *v > 0.0 {
            profiles.push((name.clone(), *v));
        }
    }
    c.require(!profiles.is_empty(), "camera.profiles", || {
        format!("at least one profile needs a weight above 0 (`{DEFAULT_PROFILE}`: sim.toml's)")
    });

    c.finish(source, || Distribution { raw, profiles })
}

/// `[min, max]` finite, ordered and within `[lo, hi]`.
fn range(c: &mut Checker, key: &str, r: Range, lo: f64, hi: f64, unit: &str) {
    c.require(
        r.min.is_finite() && r.max.is_finite() && r.min <= r.max,
        key,
        || {
            format!(
                "must be [min, max] with min ≤ max (got [{}, {}])",
                r.min, r.max
            )
        },
    );
    c.require(r.min >= lo && r.max <= hi, key, || {
        format!(
            "must lie within {lo}..{hi} {unit} (got [{}, {}])",
            r.min, r.max
        )
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped_path() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/campaign.toml")
    }

    fn limits() -> HeightLimits {
        HeightLimits::of(&RobotConfig::default(), &ControllerConfig::default())
    }

    #[test]
    fn shipped_file_is_the_default() {
        let d = load_distribution(shipped_path(), limits()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(d, Distribution::default());
    }

    #[test]
    fn the_height_band_follows_the_robot() {
        // SPEC §1's figures: 550 mm reach, d_r = 500 mm, base 250 mm up: ±229 mm.
        let h = limits();
        assert!((h.max_mm - (250.0 + 229.13)).abs() < 0.1, "{h:?}");
        assert!((h.min_mm - (250.0 - 229.13)).abs() < 0.1, "{h:?}");
    }

    fn edited(from: &str, to: &str) -> (Result<Distribution, ConfigError>, usize) {
        let text = std::fs::read_to_string(shipped_path()).unwrap();
        assert!(text.contains(from), "no {from:?}");
        let text = text.replacen(from, to, 1);
        let line = 1 + text[..text.find(to).unwrap()].matches('\n').count();
        (
            validate(&Source::from_text("campaign.toml", text), limits()),
            line,
        )
    }

    #[test]
    fn bad_values_are_refused_with_their_key_and_line() {
        for (from, to, key) in [
            (
                "height_mm = [60.0, 300.0]",
                "height_mm = [60.0, 600.0]",
                "target.height_mm",
            ),
            (
                "radius_mm = [5.0, 15.0]",
                "radius_mm = [15.0, 5.0]",
                "target.radius_mm",
            ),
            (
                "speed_mm_s = [5.0, 50.0]",
                "speed_mm_s = [5.0, 500.0]",
                "motion.speed_mm_s",
            ),
            (
                "size_mm = [100.0, 400.0]",
                "size_mm = [100.0, 1400.0]",
                "motion.size_mm",
            ),
            ("default = 1.0", "fisheye = 1.0", "camera.profiles.fisheye"),
            ("time_limit_s = 60.0", "time_limit_s = -1.0", "time_limit_s"),
        ] {
            let (r, line) = edited(from, to);
            let e = r.expect_err(to).to_string();
            assert!(
                e.contains(&format!("campaign.toml:{line}: `{key}`")),
                "{to}: expected line {line} and key {key} in {e}"
            );
        }
    }

    #[test]
    fn unknown_keys_are_refused() {
        let (r, _) = edited("[motion]", "[motion]\nspeed = 3.0");
        assert!(r.unwrap_err().to_string().contains("speed"));
    }
}
