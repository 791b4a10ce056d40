//! Scenario files (`config/scenarios/*.toml`): raw form and validation.
//!
//! The same two stages as the robot's own configuration files (`momac_types::config`): serde
//! reads a raw structure that mirrors the file, unknown and missing keys being errors; then
//! validation turns it into a [`Scenario`], checking ranges and which keys belong to which
//! `shape` and `kind`. Every problem names the file, the key and its line, and all of them are
//! reported at once.

use momac_types::msg::MAX_DISTRACTORS;
use std::path::Path;
use std::time::Duration;

use momac_types::config::{Checker, ConfigError, RobotConfig, Source};
use momac_types::geometry::Pose2;
use serde::Deserialize;

use super::motion::{Direction, Motion, Trajectory};

/// The fastest a scripted target may move, mm/s: the platform's top speed `w_max` of Table
/// 7.2. A target faster than the robot can never be caught, so a file asking for one is a
/// mistake, not an experiment. (The shipped moving targets stay at or below 50 mm/s; a test
/// holds them to that.)
pub const MAX_TARGET_SPEED_MM_S: f64 = 100.0;

/// The scenario a run uses when none is named, relative to the repository root.
pub const DEFAULT_SCENARIO_PATH: &str = "config/scenarios/static-1500-ahead.toml";

/// One experiment: where the robot starts, the target and how it moves, what else is bright
/// in view, when a grasp holds, and how long the run may take.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Short name (the file's stem for the shipped files), for reports.
    pub name: String,
    /// What the scenario is for, one or two sentences.
    pub description: String,
    /// The robot's floor pose at t = 0 (mid-axle point and heading in `F0`).
    pub robot_start: Pose2,
    /// Link 1 and link 2 joint angles at t = 0, rad.
    pub arm_start_rad: [f64; 2],
    /// The target (the LED).
    pub target: TargetSpec,
    /// How the target moves while nobody holds it.
    pub motion: Motion,
    /// Other bright spots the camera renderer draws: what segmentation must not take for the
    /// target.
    pub distractors: Vec<Distractor>,
    /// When closing fingers hold the target.
    pub grasp: GraspSpec,
    /// The run fails if the target is not held by then (the shipped scenarios: 60 s).
    pub time_limit: Duration,
    /// The camera profile the run renders with (a `[camera_profiles.NAME]` of `sim.toml`);
    /// `None`: `sim.toml`'s `camera_profile`. The name is checked against `sim.toml` by
    /// `momac_types::config::CameraProfiles::for_scenario`.
    pub camera_profile: Option<String>,
}

/// The target: a bright LED.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetSpec {
    /// The centre at t = 0, `F0` mm.
    pub start_mm: [f64; 3],
    /// Its shape.
    pub shape: TargetShape,
}

/// What the LED looks like: the camera renderer draws it, segmentation's moments tell the two
/// apart (SPEC §4) and the wrist pitch follows (SPEC §6).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TargetShape {
    /// A small bright ball.
    Sphere {
        /// Radius, mm.
        radius_mm: f64,
    },
    /// A bright capsule: a cylinder of `radius_mm` with hemispherical ends, `length_mm` tip to
    /// tip along `axis`.
    Elongated {
        /// Radius, mm.
        radius_mm: f64,
        /// Tip-to-tip length, mm (more than `2 · radius_mm`).
        length_mm: f64,
        /// Unit vector of the long axis in `F0` at t = 0 (a scripted target keeps it).
        axis: [f64; 3],
    },
}

impl TargetShape {
    /// The radius, mm.
    pub fn radius_mm(&self) -> f64 {
        match *self {
            TargetShape::Sphere { radius_mm } | TargetShape::Elongated { radius_mm, .. } => {
                radius_mm
            }
        }
    }

    /// The long axis (unit, `F0`) of an elongated target; `None` for a sphere.
    pub fn axis(&self) -> Option<[f64; 3]> {
        match *self {
            TargetShape::Sphere { .. } => None,
            TargetShape::Elongated { axis, .. } => Some(axis),
        }
    }

    /// How far the shape reaches below its centre with the axis as at t = 0, mm: what must
    /// stay above the floor.
    pub fn depth_below_centre_mm(&self) -> f64 {
        match *self {
            TargetShape::Sphere { radius_mm } => radius_mm,
            TargetShape::Elongated {
                radius_mm,
                length_mm,
                axis,
            } => axis[2].abs() * (0.5 * length_mm - radius_mm) + radius_mm,
        }
    }
}

/// A bright spot that is not the target; static.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Distractor {
    /// Centre, `F0` mm.
    pub position_mm: [f64; 3],
    /// Radius, mm.
    pub radius_mm: f64,
}

/// The grasp rule (see [`crate::scenario::World::step`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspSpec {
    /// The fingers catch the target when they close with its centre at most this far from the
    /// gripping point, mm.
    pub tolerance_mm: f64,
    /// The fingers count as closed when the finger opening is at or below this, rad (the
    /// opening is 0 when the fingers touch, positive open).
    pub closed_below_rad: f64,
    /// The absolute gripper pitch `θ1 + θ2 + θ3` in the arm plane (eq 3.43–3.45: 0 horizontal,
    /// −π/2 pointing down) the grasp needs, rad.
    pub pitch_rad: f64,
    /// How far the pitch may be off `pitch_rad`, rad; π accepts any pitch.
    pub pitch_tolerance_rad: f64,
}

impl Scenario {
    /// The target centre at `t_s` if nobody touches it, `F0` mm.
    pub fn target_position_at(&self, t_s: f64) -> [f64; 3] {
        Trajectory::new(self.target.start_mm, &self.motion)
            .position_at(t_s)
            .into()
    }

    /// Checks the scenario against the robot that will run it: the arm's start angles must be
    /// ones the potentiometers can read (eq 6.10–6.11, 0..=1023 counts), or the firmware would
    /// start outside its own range. Problems name the key; the lines are the scenario file's
    /// business, so `source` (the scenario's file) is used to find them.
    pub fn check_robot(&self, robot: &RobotConfig, source: &Source) -> Result<(), ConfigError> {
        let mut c = Checker::default();
        for (i, (angle, pot)) in self.arm_start_rad.iter().zip(&robot.pots()).enumerate() {
            c.require(pot.counts(*angle).is_some(), &format!("robot.arm_start_deg[{i}]"), || {
                format!(
                    "{:.2}° is outside link {}'s potentiometer range ({:.2}°..{:.2}° by robot.toml)",
                    angle.to_degrees(),
                    i + 1,
                    pot.angle_rad(0.0).to_degrees(),
                    pot.angle_rad(1023.0).to_degrees(),
                )
            });
        }
        c.finish(source, || ())
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: String,
    description: String,
    time_limit_s: f64,
    robot: RawRobot,
    target: RawTarget,
    motion: RawMotion,
    grasp: RawGrasp,
    distractors: Vec<RawDistractor>,
    #[serde(default)]
    camera_profile: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    start: RawPose,
    arm_start_deg: [f64; 2],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPose {
    x_mm: f64,
    y_mm: f64,
    heading_deg: f64,
}

#[derive(Debug, Deserialize)]
#[serde(rename_all = "lowercase")]
enum RawShape {
    Sphere,
    Elongated,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTarget {
    shape: RawShape,
    position_mm: [f64; 3],
    radius_mm: f64,
    length_mm: Option<f64>,
    axis: Option<[f64; 3]>,
}

#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
enum RawKind {
    Static,
    Line,
    Circle,
    Waypoints,
}

/// Every key any `kind` uses; validation says which belong to which.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMotion {
    kind: RawKind,
    speed_mm_s: Option<f64>,
    to_mm: Option<[f64; 3]>,
    repeat: Option<bool>,
    centre_mm: Option<[f64; 2]>,
    direction: Option<Direction>,
    points_mm: Option<Vec<[f64; 3]>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGrasp {
    tolerance_mm: f64,
    closed_below_rad: f64,
    pitch_deg: f64,
    pitch_tolerance_deg: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDistractor {
    position_mm: [f64; 3],
    radius_mm: f64,
}

/// Positions must lie within this of the world origin, mm: a lab floor, not a typo'd exponent.
const MAX_COORDINATE_MM: f64 = 100_000.0;
/// The largest LED or distractor radius, mm.
const MAX_RADIUS_MM: f64 = 200.0;
/// The longest elongated target, mm (more than the arm's span makes no graspable LED).
const MAX_LENGTH_MM: f64 = 1000.0;
/// The longest run, s.
const MAX_TIME_LIMIT_S: f64 = 24.0 * 3600.0;

/// Parses and validates a scenario given as text (`file` is only used in messages).
pub fn parse_scenario(text: &str, file: &Path) -> Result<Scenario, ConfigError> {
    validate_scenario(&Source::from_text(file, text))
}

/// Reads, parses and validates a scenario file.
pub fn load_scenario(path: impl AsRef<Path>) -> Result<Scenario, ConfigError> {
    validate_scenario(&Source::read(path)?)
}

/// Reads a scenario file and checks it against the robot that will run it
/// ([`Scenario::check_robot`]): what a simulator binary calls.
pub fn load_scenario_for(
    path: impl AsRef<Path>,
    robot: &RobotConfig,
) -> Result<Scenario, ConfigError> {
    let source = Source::read(path)?;
    let scenario = validate_scenario(&source)?;
    scenario.check_robot(robot, &source)?;
    Ok(scenario)
}

/// Validates a scenario read into a [`Source`] (to keep the source for
/// [`Scenario::check_robot`]).
pub fn validate_scenario(source: &Source) -> Result<Scenario, ConfigError> {
    let raw: RawScenario = source.parse()?;
    let mut c = Checker::default();

    c.require(!raw.name.trim().is_empty(), "name", || {
        "must not be empty".to_string()
    });
    c.above("time_limit_s", raw.time_limit_s, 0.0, "s");
    c.require(raw.time_limit_s <= MAX_TIME_LIMIT_S, "time_limit_s", || {
        format!(
            "must not exceed {MAX_TIME_LIMIT_S} s (got {})",
            raw.time_limit_s
        )
    });

    let p = &raw.robot.start;
    point(&mut c, "robot.start.x_mm", p.x_mm);
    point(&mut c, "robot.start.y_mm", p.y_mm);
    c.within(
        "robot.start.heading_deg",
        p.heading_deg,
        -360.0,
        360.0,
        "deg",
    );
    for (i, a) in raw.robot.arm_start_deg.iter().enumerate() {
        c.within(
            &format!("robot.arm_start_deg[{i}]"),
            *a,
            -360.0,
            360.0,
            "deg",
        );
    }

    let shape = target_shape(&mut c, &raw.target);
    for (i, v) in raw.target.position_mm.iter().enumerate() {
        point(&mut c, &format!("target.position_mm[{i}]"), *v);
    }
    let below = shape.depth_below_centre_mm();
    above_floor(
        &mut c,
        "target.position_mm[2]",
        raw.target.position_mm,
        below,
    );

    let motion = motion(&mut c, &raw.motion, raw.target.position_mm, below);

    let g = &raw.grasp;
    c.within(
        "grasp.tolerance_mm",
        g.tolerance_mm,
        0.1,
        MAX_RADIUS_MM,
        "mm",
    );
    c.within(
        "grasp.closed_below_rad",
        g.closed_below_rad,
        1e-6,
        std::f64::consts::PI,
        "rad",
    );
    c.within("grasp.pitch_deg", g.pitch_deg, -180.0, 180.0, "deg");
    c.within(
        "grasp.pitch_tolerance_deg",
        g.pitch_tolerance_deg,
        0.1,
        180.0,
        "deg (180 accepts any pitch)",
    );

    c.require(
        raw.distractors.len() <= MAX_DISTRACTORS,
        "distractors",
        || {
            format!(
                "{} distractors; world truth carries at most {MAX_DISTRACTORS}",
                raw.distractors.len()
            )
        },
    );
    let mut distractors = Vec::with_capacity(raw.distractors.len());
    for (i, d) in raw.distractors.iter().enumerate() {
        let key = format!("distractors[{i}]");
        for (j, v) in d.position_mm.iter().enumerate() {
            point(&mut c, &format!("{key}.position_mm[{j}]"), *v);
        }
        c.within(
            &format!("{key}.radius_mm"),
            d.radius_mm,
            0.1,
            MAX_RADIUS_MM,
            "mm",
        );
        above_floor(
            &mut c,
            &format!("{key}.position_mm[2]"),
            d.position_mm,
            d.radius_mm,
        );
        distractors.push(Distractor {
            position_mm: d.position_mm,
            radius_mm: d.radius_mm,
        });
    }

    c.finish(source, || Scenario {
        name: raw.name.trim().to_string(),
        description: raw.description.trim().to_string(),
        robot_start: Pose2 {
            x_mm: p.x_mm,
            y_mm: p.y_mm,
            theta_rad: p.heading_deg.to_radians(),
        },
        arm_start_rad: raw.robot.arm_start_deg.map(f64::to_radians),
        target: TargetSpec {
            start_mm: raw.target.position_mm,
            shape,
        },
        motion,
        distractors,
        grasp: GraspSpec {
            tolerance_mm: g.tolerance_mm,
            closed_below_rad: g.closed_below_rad,
            pitch_rad: g.pitch_deg.to_radians(),
            pitch_tolerance_rad: g.pitch_tolerance_deg.to_radians(),
        },
        time_limit: Duration::from_secs_f64(raw.time_limit_s),
        camera_profile: raw.camera_profile,
    })
}

fn point(c: &mut Checker, key: &str, v: f64) {
    c.within(key, v, -MAX_COORDINATE_MM, MAX_COORDINATE_MM, "mm");
}

/// A shape reaching `below_mm` under its centre at `p` must not go through the floor (z = 0).
fn above_floor(c: &mut Checker, key: &str, p: [f64; 3], below_mm: f64) {
    if p[2].is_finite() && below_mm.is_finite() {
        c.require(p[2] >= below_mm, key, || {
            format!(
                "the shape reaches {below_mm:.1} mm below its centre at z = {} mm: it would be under the floor",
                p[2]
            )
        });
    }
}

fn target_shape(c: &mut Checker, raw: &RawTarget) -> TargetShape {
    c.within("target.radius_mm", raw.radius_mm, 0.1, MAX_RADIUS_MM, "mm");
    match raw.shape {
        RawShape::Sphere => {
            for (k, present) in [
                ("target.length_mm", raw.length_mm.is_some()),
                ("target.axis", raw.axis.is_some()),
            ] {
                c.require(!present, k, || {
                    "is for shape = \"elongated\" only; remove it or change the shape".into()
                });
            }
            TargetShape::Sphere {
                radius_mm: raw.radius_mm,
            }
        }
        RawShape::Elongated => {
            let length_mm = required(c, "target", "length_mm", "elongated", raw.length_mm);
            let axis = required(c, "target", "axis", "elongated", raw.axis);
            let (length_mm, axis) = (length_mm.unwrap_or(0.0), axis.unwrap_or([0.0, 0.0, 1.0]));
            if raw.length_mm.is_some() {
                c.within(
                    "target.length_mm",
                    length_mm,
                    2.0 * raw.radius_mm,
                    MAX_LENGTH_MM,
                    "mm (tip to tip: more than the diameter)",
                );
            }
            let norm = axis.iter().map(|v| v * v).sum::<f64>().sqrt();
            let unit = if raw.axis.is_some() {
                c.require(norm.is_finite() && norm > 1e-9, "target.axis", || {
                    format!("must be a non-zero finite vector (got {axis:?})")
                });
                if norm.is_finite() && norm > 1e-9 {
                    axis.map(|v| v / norm)
                } else {
                    [0.0, 0.0, 1.0]
                }
            } else {
                axis
            };
            TargetShape::Elongated {
                radius_mm: raw.radius_mm,
                length_mm,
                axis: unit,
            }
        }
    }
}

/// A key that `kind`/`shape` = `what` needs: a problem against the table when it is missing.
fn required<T: Copy>(
    c: &mut Checker,
    table: &str,
    key: &str,
    what: &str,
    value: Option<T>,
) -> Option<T> {
    if value.is_none() {
        c.problem(
            table,
            format!("`{what}` needs `{key}`, which is missing from this table"),
        );
    }
    value
}

fn motion(c: &mut Checker, raw: &RawMotion, start: [f64; 3], below_mm: f64) -> Motion {
    let name = match raw.kind {
        RawKind::Static => "static",
        RawKind::Line => "line",
        RawKind::Circle => "circle",
        RawKind::Waypoints => "waypoints",
    };
    let uses: &[&str] = match raw.kind {
        RawKind::Static => &[],
        RawKind::Line => &["speed_mm_s", "to_mm", "repeat"],
        RawKind::Circle => &["speed_mm_s", "centre_mm", "direction"],
        RawKind::Waypoints => &["speed_mm_s", "points_mm", "repeat"],
    };
    let present = [
        ("speed_mm_s", raw.speed_mm_s.is_some()),
        ("to_mm", raw.to_mm.is_some()),
        ("repeat", raw.repeat.is_some()),
        ("centre_mm", raw.centre_mm.is_some()),
        ("direction", raw.direction.is_some()),
        ("points_mm", raw.points_mm.is_some()),
    ];
    for (key, is_present) in present {
        if is_present && !uses.contains(&key) {
            c.problem(
                &format!("motion.{key}"),
                format!(
                    "is not used by kind = \"{name}\" (it takes: {})",
                    list(uses)
                ),
            );
        }
        if !is_present && uses.contains(&key) {
            c.problem(
                "motion.kind",
                format!("kind = \"{name}\" needs `motion.{key}`, which is missing"),
            );
        }
    }
    if raw.kind == RawKind::Static {
        return Motion::Static;
    }
    let speed_mm_s = raw.speed_mm_s.unwrap_or(0.0);
    if raw.speed_mm_s.is_some() {
        c.within(
            "motion.speed_mm_s",
            speed_mm_s,
            1e-3,
            MAX_TARGET_SPEED_MM_S,
            "mm/s (the platform's top speed w_max: a faster target cannot be caught)",
        );
    }
    let repeat = raw.repeat.unwrap_or(false);
    match raw.kind {
        RawKind::Static => Motion::Static,
        RawKind::Line => {
            let to_mm = raw.to_mm.unwrap_or(start);
            if raw.to_mm.is_some() {
                path_points(c, "motion.to_mm", &[to_mm], below_mm);
                let len = dist(start, to_mm);
                c.require(len >= 1.0, "motion.to_mm", || {
                    format!(
                        "is {len:.3} mm from the start (target.position_mm): a line needs two ends"
                    )
                });
            }
            Motion::Line {
                to_mm,
                speed_mm_s,
                repeat,
            }
        }
        RawKind::Waypoints => {
            let points_mm = raw.points_mm.clone().unwrap_or_default();
            if raw.points_mm.is_some() {
                c.require(!points_mm.is_empty(), "motion.points_mm", || {
                    "needs at least one point after the start".into()
                });
                path_points(c, "motion.points_mm", &points_mm, below_mm);
                let mut len = 0.0;
                let mut prev = start;
                for p in &points_mm {
                    len += dist(prev, *p);
                    prev = *p;
                }
                if !points_mm.is_empty() {
                    c.require(len >= 1.0, "motion.points_mm", || {
                        format!("the path is {len:.3} mm long: the target would not move")
                    });
                }
            }
            Motion::Waypoints {
                points_mm,
                speed_mm_s,
                repeat,
            }
        }
        RawKind::Circle => {
            let centre_xy_mm = raw.centre_mm.unwrap_or([start[0], start[1]]);
            if raw.centre_mm.is_some() {
                for (i, v) in centre_xy_mm.iter().enumerate() {
                    point(c, &format!("motion.centre_mm[{i}]"), *v);
                }
                let r = (start[0] - centre_xy_mm[0]).hypot(start[1] - centre_xy_mm[1]);
                c.require(r >= 1.0, "motion.centre_mm", || {
                    format!(
                        "the circle's radius (the start's horizontal distance from the centre) is {r:.3} mm: \
                         put the centre beside target.position_mm"
                    )
                });
            }
            Motion::Circle {
                centre_xy_mm,
                speed_mm_s,
                direction: raw.direction.unwrap_or(Direction::Ccw),
            }
        }
    }
}

/// Every point of a path: finite, in the lab, above the floor.
fn path_points(c: &mut Checker, key: &str, points: &[[f64; 3]], below_mm: f64) {
    let single = points.len() == 1 && key.ends_with("to_mm");
    for (i, p) in points.iter().enumerate() {
        let base = if single {
            key.to_string()
        } else {
            format!("{key}[{i}]")
        };
        for (j, v) in p.iter().enumerate() {
            point(c, &format!("{base}[{j}]"), *v);
        }
        above_floor(c, &format!("{base}[2]"), *p, below_mm);
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn list(keys: &[&str]) -> String {
    if keys.is_empty() {
        "no other keys".into()
    } else {
        keys.iter()
            .map(|k| format!("`{k}`"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}
