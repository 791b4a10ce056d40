//! Randomized scenarios: one scenario file per seed, drawn from a [`Distribution`].
//!
//! The generator is a pure function of the distribution, the robot's arm-base offset and the
//! seed ([`generate`]); its random numbers come from [`SplitMix64`], written here so that a
//! seed means the same scenario whatever crate versions build it. Floats are written in
//! Rust's shortest round-trip form, so the file sim reads holds exactly the numbers
//! [`Params`] reports.

use std::f64::consts::TAU;
use std::fmt::Write as _;

use serde::Serialize;

use super::distribution::{DEFAULT_PROFILE, Distribution, Range};

/// A small, fast, well-mixed 64-bit generator (Steele, Lea, Flood 2014; the seeding generator
/// of xoshiro). Not cryptographic; stable forever, which is the point.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`, 53 bits.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[r.min, r.max]` (exactly `min` for an empty range).
    pub fn in_range(&mut self, r: Range) -> f64 {
        (r.min + self.unit() * r.width()).clamp(r.min, r.max)
    }

    /// Uniform in `[lo, hi]`, whole numbers.
    pub fn count(&mut self, lo: u32, hi: u32) -> u32 {
        lo + (self.next_u64() % u64::from(hi - lo + 1)) as u32
    }

    /// An index drawn with the given non-negative weights (at least one positive).
    pub fn weighted(&mut self, weights: &[f64]) -> usize {
        let total: f64 = weights.iter().sum();
        let mut x = self.unit() * total;
        for (i, w) in weights.iter().enumerate() {
            if x < *w {
                return i;
            }
            x -= w;
        }
        weights.iter().rposition(|w| *w > 0.0).unwrap_or(0)
    }

    /// A fair coin.
    pub fn coin(&mut self) -> bool {
        self.next_u64() >> 63 == 1
    }
}

/// Scenario `index`'s seed in a campaign of seed `seed`: each scenario can be generated again
/// alone from its own seed.
pub fn scenario_seed(seed: u64, index: usize) -> u64 {
    let mut g = SplitMix64::new(seed ^ (index as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93));
    g.next_u64()
}

/// What a scenario is, in the terms of the distribution (for `campaign.json` and the page).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Params {
    /// The robot's start: mid-axle x, y (`F0` mm) and heading (degrees).
    pub start: [f64; 3],
    /// The arm base at t = 0, `F0` mm (x, y).
    pub arm_base_mm: [f64; 2],
    /// The LED's centre at t = 0, `F0` mm.
    pub target_mm: [f64; 3],
    /// Floor distance from the arm base at t = 0, mm.
    pub distance_mm: f64,
    /// Bearing from the heading at t = 0, degrees, positive left, in (−180, 180].
    pub bearing_deg: f64,
    /// LED radius, mm.
    pub radius_mm: f64,
    /// The motion.
    pub motion: MotionParams,
    /// `camera_profile` written in the file (`None`: sim.toml's).
    pub camera_profile: Option<String>,
    /// The scenario's time limit, s.
    pub time_limit_s: f64,
}

/// A generated motion.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum MotionParams {
    /// Standing still.
    Static,
    /// To `to_mm` (and back, with `repeat`).
    Line {
        /// The far end, `F0` mm.
        to_mm: [f64; 3],
        /// mm/s.
        speed_mm_s: f64,
        /// Back and forth.
        repeat: bool,
    },
    /// Round a vertical axis.
    Circle {
        /// The axis's x, y, `F0` mm.
        centre_mm: [f64; 2],
        /// mm/s.
        speed_mm_s: f64,
        /// Counter-clockwise seen from above.
        ccw: bool,
    },
    /// Through points.
    Waypoints {
        /// The points after the start, `F0` mm.
        points_mm: Vec<[f64; 3]>,
        /// mm/s.
        speed_mm_s: f64,
        /// Loop back to the start and round again.
        repeat: bool,
    },
}

impl MotionParams {
    /// The kind's name as the scenario file has it.
    pub fn kind(&self) -> &'static str {
        match self {
            MotionParams::Static => "static",
            MotionParams::Line { .. } => "line",
            MotionParams::Circle { .. } => "circle",
            MotionParams::Waypoints { .. } => "waypoints",
        }
    }

    /// Speed along the path, mm/s (0 when static).
    pub fn speed_mm_s(&self) -> f64 {
        match self {
            MotionParams::Static => 0.0,
            MotionParams::Line { speed_mm_s, .. }
            | MotionParams::Circle { speed_mm_s, .. }
            | MotionParams::Waypoints { speed_mm_s, .. } => *speed_mm_s,
        }
    }
}

/// One generated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Generated {
    /// The seed it came from.
    pub seed: u64,
    /// What it is.
    pub params: Params,
    /// The scenario file's text.
    pub toml: String,
}

/// How often a random direction is tried for a path leg before taking the radial one.
const LEG_TRIES: usize = 32;

/// The scenario of `seed` from `dist`, for a robot whose arm base is `arm_forward_mm` ahead of
/// its mid-axle point (robot.toml `mount.forward_mm`). `name` becomes the scenario's name.
pub fn generate(dist: &Distribution, arm_forward_mm: f64, seed: u64, name: &str) -> Generated {
    let d = dist.raw();
    let mut g = SplitMix64::new(seed);
    let x = g.in_range(d.start.x_mm);
    let y = g.in_range(d.start.y_mm);
    let heading_deg = g.in_range(d.start.heading_deg);
    let h = heading_deg.to_radians();
    let base = [x + arm_forward_mm * h.cos(), y + arm_forward_mm * h.sin()];
    let band = d.target.distance_mm;
    let heights = d.target.height_mm;
    let radius_mm = g.in_range(d.target.radius_mm);
    let z = g.in_range(heights);

    let w = d.motion.weights;
    let kind = g.weighted(&[w.still, w.line, w.circle, w.waypoints]);
    let at = |dist_mm: f64, bearing_rad: f64, z: f64| {
        [
            base[0] + dist_mm * (h + bearing_rad).cos(),
            base[1] + dist_mm * (h + bearing_rad).sin(),
            z,
        ]
    };
    let (target, motion) = match kind {
        2 => {
            // The centre first, so that the whole circle stays in the distance band.
            let r = g.in_range(d.motion.size_mm);
            let c_band = Range::new(band.min + r, band.max - r);
            let c = at(
                g.in_range(c_band),
                g.in_range(d.target.bearing_deg).to_radians(),
                z,
            );
            let psi = g.unit() * TAU;
            let start = [c[0] + r * psi.cos(), c[1] + r * psi.sin(), z];
            let motion = MotionParams::Circle {
                centre_mm: [c[0], c[1]],
                speed_mm_s: g.in_range(d.motion.speed_mm_s),
                ccw: g.coin(),
            };
            (start, motion)
        }
        _ => {
            let start = at(
                g.in_range(band),
                g.in_range(d.target.bearing_deg).to_radians(),
                z,
            );
            let motion = match kind {
                0 => MotionParams::Static,
                1 => MotionParams::Line {
                    to_mm: leg(&mut g, start, base, band, heights, d.motion.size_mm),
                    speed_mm_s: g.in_range(d.motion.speed_mm_s),
                    repeat: g.coin(),
                },
                _ => {
                    let n = g.count(d.motion.waypoints.min, d.motion.waypoints.max);
                    let mut points_mm = Vec::with_capacity(n as usize);
                    let mut from = start;
                    for _ in 0..n {
                        from = leg(&mut g, from, base, band, heights, d.motion.size_mm);
                        points_mm.push(from);
                    }
                    // Looping goes straight back to the start: only if that leg stays in too.
                    let repeat = g.coin() && segment_in_band(from, start, base, band);
                    MotionParams::Waypoints {
                        points_mm,
                        speed_mm_s: g.in_range(d.motion.speed_mm_s),
                        repeat,
                    }
                }
            };
            (start, motion)
        }
    };

    let profiles = dist.profiles();
    let weights: Vec<f64> = profiles.iter().map(|(_, w)| *w).collect();
    let profile = &profiles[g.weighted(&weights)].0;
    let camera_profile = (profile != DEFAULT_PROFILE).then(|| profile.clone());

    let (dx, dy) = (target[0] - base[0], target[1] - base[1]);
    let mut bearing_deg = (dy.atan2(dx) - h).to_degrees() % 360.0;
    if bearing_deg > 180.0 {
        bearing_deg -= 360.0;
    } else if bearing_deg <= -180.0 {
        bearing_deg += 360.0;
    }
    let params = Params {
        start: [x, y, heading_deg],
        arm_base_mm: base,
        target_mm: target,
        distance_mm: dx.hypot(dy),
        bearing_deg,
        radius_mm,
        motion,
        camera_profile,
        time_limit_s: d.time_limit_s,
    };
    let toml = scenario_text(&params, seed, name);
    Generated { seed, params, toml }
}

/// A path leg from `from`: `size` long in a random horizontal direction to a random height,
/// staying in the distance band around `base`; when no random direction does, straight at or
/// away from the base (the distribution guarantees the band is twice the longest leg wide, so
/// one of the two fits).
fn leg(
    g: &mut SplitMix64,
    from: [f64; 3],
    base: [f64; 2],
    band: Range,
    heights: Range,
    size: Range,
) -> [f64; 3] {
    let len = g.in_range(size);
    let z = g.in_range(heights);
    for _ in 0..LEG_TRIES {
        let phi = g.unit() * TAU;
        let to = [from[0] + len * phi.cos(), from[1] + len * phi.sin(), z];
        if segment_in_band(from, to, base, band) {
            return to;
        }
    }
    let (dx, dy) = (from[0] - base[0], from[1] - base[1]);
    let d = dx.hypot(dy).max(1e-9);
    let (ux, uy) = (dx / d, dy / d);
    let target_d = if d + len <= band.max {
        d + len
    } else {
        (d - len).max(band.min)
    };
    [base[0] + ux * target_d, base[1] + uy * target_d, z]
}

/// Whether every point of the floor segment `a`–`b` lies between `band.min` and `band.max`
/// from `base`: the farthest point is an end, the nearest the foot of the perpendicular.
pub fn segment_in_band(a: [f64; 3], b: [f64; 3], base: [f64; 2], band: Range) -> bool {
    let (ax, ay) = (a[0] - base[0], a[1] - base[1]);
    let (bx, by) = (b[0] - base[0], b[1] - base[1]);
    let far = ax.hypot(ay).max(bx.hypot(by));
    let (sx, sy) = (bx - ax, by - ay);
    let len2 = sx * sx + sy * sy;
    let t = if len2 > 0.0 {
        (-(ax * sx + ay * sy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let near = (ax + t * sx).hypot(ay + t * sy);
    far <= band.max && near >= band.min
}

/// The scenario file for `p`, in the shipped files' layout.
fn scenario_text(p: &Params, seed: u64, name: &str) -> String {
    let mut s = String::new();
    let f = |v: f64| format!("{v:?}");
    let v3 = |v: [f64; 3]| format!("[{}, {}, {}]", f(v[0]), f(v[1]), f(v[2]));
    // Infallible: writing to a String.
    let _ = writeln!(
        s,
        "# momac scenario generated by `momac campaign` from seed {seed}.\n\
         # Target {:.0} mm from the arm base at bearing {:.1}°, {:.0} mm up, radius {:.1} mm; \
         motion {} at {:.1} mm/s.\n",
        p.distance_mm,
        p.bearing_deg,
        p.target_mm[2],
        p.radius_mm,
        p.motion.kind(),
        p.motion.speed_mm_s()
    );
    let _ = writeln!(s, "name = {name:?}");
    let _ = writeln!(
        s,
        "description = \"Randomized: seed {seed}, {} target {:.0} mm away at {:.0}°.\"",
        p.motion.kind(),
        p.distance_mm,
        p.bearing_deg
    );
    let _ = writeln!(s, "time_limit_s = {}", f(p.time_limit_s));
    let _ = writeln!(s, "distractors = []");
    if let Some(profile) = &p.camera_profile {
        let _ = writeln!(s, "camera_profile = {profile:?}");
    }
    let _ = writeln!(
        s,
        "\n[robot]\nstart = {{ x_mm = {}, y_mm = {}, heading_deg = {} }}\narm_start_deg = [90.0, -135.0]",
        f(p.start[0]),
        f(p.start[1]),
        f(p.start[2])
    );
    let _ = writeln!(
        s,
        "\n[target]\nshape = \"sphere\"\nposition_mm = {}\nradius_mm = {}",
        v3(p.target_mm),
        f(p.radius_mm)
    );
    let _ = writeln!(s, "\n[motion]\nkind = {:?}", p.motion.kind());
    match &p.motion {
        MotionParams::Static => {}
        MotionParams::Line {
            to_mm,
            speed_mm_s,
            repeat,
        } => {
            let _ = writeln!(
                s,
                "to_mm = {}\nspeed_mm_s = {}\nrepeat = {repeat}",
                v3(*to_mm),
                f(*speed_mm_s)
            );
        }
        MotionParams::Circle {
            centre_mm,
            speed_mm_s,
            ccw,
        } => {
            let _ = writeln!(
                s,
                "centre_mm = [{}, {}]\nspeed_mm_s = {}\ndirection = \"{}\"",
                f(centre_mm[0]),
                f(centre_mm[1]),
                f(*speed_mm_s),
                if *ccw { "ccw" } else { "cw" }
            );
        }
        MotionParams::Waypoints {
            points_mm,
            speed_mm_s,
            repeat,
        } => {
            let points: Vec<String> = points_mm.iter().map(|p| v3(*p)).collect();
            let _ = writeln!(
                s,
                "points_mm = [{}]\nspeed_mm_s = {}\nrepeat = {repeat}",
                points.join(", "),
                f(*speed_mm_s)
            );
        }
    }
    // The shipped scenarios' grasp rule for a ball.
    let _ = writeln!(
        s,
        "\n[grasp]\ntolerance_mm = 20.0\nclosed_below_rad = 0.1\npitch_deg = 0.0\npitch_tolerance_deg = 180.0"
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::distribution::{HeightLimits, validate};
    use momac_sim::scenario::{Motion, parse_scenario};
    use momac_types::config::{ControllerConfig, RobotConfig, Source};
    use proptest::prelude::*;
    use std::path::Path;

    const FORWARD_MM: f64 = 150.0;

    fn default_dist() -> Distribution {
        Distribution::default()
    }

    /// A distribution with every profile and only `kind` (or all kinds) weighted.
    fn dist_with(kinds: &str, profiles: &str) -> Distribution {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/campaign.toml"),
        )
        .unwrap()
        .replace(
            "weights = { static = 1.0, line = 1.0, circle = 1.0, waypoints = 1.0 }",
            kinds,
        )
        .replace("profiles = { default = 1.0 }", profiles);
        let limits = HeightLimits::of(&RobotConfig::default(), &ControllerConfig::default());
        validate(&Source::from_text("campaign.toml", text), limits).unwrap()
    }

    /// The floor distance of a point from the arm base.
    fn dist_of(p: [f64; 3], base: [f64; 2]) -> f64 {
        (p[0] - base[0]).hypot(p[1] - base[1])
    }

    /// Every point the target visits stays in the distribution's bands: checked on the path
    /// sim itself computes, sampled over the time the scenario lasts.
    fn assert_respects(d: &Distribution, g: &Generated) {
        let raw = d.raw();
        let p = &g.params;
        let eps = 1e-6;
        assert!(raw.start.x_mm.contains(p.start[0]));
        assert!(raw.start.y_mm.contains(p.start[1]));
        assert!(raw.start.heading_deg.contains(p.start[2]));
        assert!(raw.target.radius_mm.contains(p.radius_mm));
        assert!(
            raw.target.distance_mm.contains(p.distance_mm),
            "{}",
            p.distance_mm
        );
        if p.motion.kind() != "circle" {
            // A circle's start is wherever on it the draw put it; its centre's bearing was
            // drawn from the band instead.
            let b = raw.target.bearing_deg;
            let in_band = (-1..=1).any(|k| b.contains(p.bearing_deg + 360.0 * f64::from(k)));
            assert!(in_band, "bearing {} not in {b:?}", p.bearing_deg);
        }
        let speed = p.motion.speed_mm_s();
        if p.motion.kind() != "static" {
            assert!(raw.motion.speed_mm_s.contains(speed), "{speed}");
        }
        let scenario = parse_scenario(&g.toml, Path::new("generated.toml"))
            .unwrap_or_else(|e| panic!("{e}\n{}", g.toml));
        assert_eq!(scenario.target.start_mm, p.target_mm);
        assert_eq!(scenario.motion.speed_mm_s(), speed);
        assert_eq!(scenario.time_limit.as_secs_f64(), p.time_limit_s);
        let band = raw.target.distance_mm;
        let heights = raw.target.height_mm;
        let steps = 400;
        for k in 0..=steps {
            let t = p.time_limit_s * f64::from(k) / f64::from(steps);
            let q = scenario.target_position_at(t);
            let r = dist_of(q, p.arm_base_mm);
            assert!(
                r >= band.min - eps && r <= band.max + eps,
                "at {t:.1} s the target is {r:.1} mm from the base, outside {band:?}\n{}",
                g.toml
            );
            assert!(
                q[2] >= heights.min - eps && q[2] <= heights.max + eps,
                "at {t:.1} s z = {}\n{}",
                q[2],
                g.toml
            );
        }
        match (&p.motion, &scenario.motion) {
            (MotionParams::Static, Motion::Static)
            | (MotionParams::Line { .. }, Motion::Line { .. })
            | (MotionParams::Circle { .. }, Motion::Circle { .. })
            | (MotionParams::Waypoints { .. }, Motion::Waypoints { .. }) => {}
            (a, b) => panic!("{a:?} written, {b:?} read"),
        }
        if let MotionParams::Waypoints { points_mm, .. } = &p.motion {
            let n = points_mm.len() as u32;
            assert!(raw.motion.waypoints.min <= n && n <= raw.motion.waypoints.max);
        }
    }

    proptest! {
        #[test]
        fn every_generated_scenario_parses_and_respects_the_default_distribution(seed in any::<u64>()) {
            let d = default_dist();
            let g = generate(&d, FORWARD_MM, seed, "p");
            assert_respects(&d, &g);
            prop_assert!(g.params.camera_profile.is_none());
            prop_assert!(!g.toml.contains("camera_profile"));
        }

        #[test]
        fn each_motion_kind_respects_the_distribution(seed in any::<u64>(), kind in 0usize..4) {
            let kinds = [
                "weights = { static = 1.0, line = 0.0, circle = 0.0, waypoints = 0.0 }",
                "weights = { static = 0.0, line = 1.0, circle = 0.0, waypoints = 0.0 }",
                "weights = { static = 0.0, line = 0.0, circle = 1.0, waypoints = 0.0 }",
                "weights = { static = 0.0, line = 0.0, circle = 0.0, waypoints = 1.0 }",
            ];
            let d = dist_with(kinds[kind], "profiles = { default = 1.0 }");
            let g = generate(&d, FORWARD_MM, seed, "p");
            prop_assert_eq!(
                g.params.motion.kind(),
                ["static", "line", "circle", "waypoints"][kind]
            );
            assert_respects(&d, &g);
        }

        #[test]
        fn the_same_seed_gives_the_same_scenario(seed in any::<u64>()) {
            let d = default_dist();
            prop_assert_eq!(
                generate(&d, FORWARD_MM, seed, "a"),
                generate(&d, FORWARD_MM, seed, "a")
            );
        }

        #[test]
        fn a_profile_is_written_only_when_not_the_default(seed in any::<u64>()) {
            let d = dist_with(
                "weights = { static = 1.0, line = 1.0, circle = 1.0, waypoints = 1.0 }",
                "profiles = { default = 1.0, lab = 1.0, harsh = 1.0 }",
            );
            let g = generate(&d, FORWARD_MM, seed, "p");
            let table: toml::Table = g.toml.parse().unwrap();
            let written = table.get("camera_profile").and_then(|v| v.as_str());
            prop_assert_eq!(written, g.params.camera_profile.as_deref());
            prop_assert!(written != Some(DEFAULT_PROFILE));
            // Sim's parser takes everything else in the file.
            let without: String = g
                .toml
                .lines()
                .filter(|l| !l.starts_with("camera_profile"))
                .collect::<Vec<_>>()
                .join("\n");
            parse_scenario(&without, Path::new("generated.toml"))
                .unwrap_or_else(|e| panic!("{e}"));
        }
    }

    #[test]
    fn different_seeds_give_different_scenarios() {
        let d = default_dist();
        let all: std::collections::BTreeSet<String> = (0..50)
            .map(|i| generate(&d, FORWARD_MM, scenario_seed(7, i), "s").toml)
            .collect();
        assert_eq!(all.len(), 50);
    }

    #[test]
    fn the_draws_cover_the_distribution() {
        // Over many seeds every kind turns up, and the bearings reach behind the robot.
        let d = default_dist();
        let mut kinds = std::collections::BTreeMap::new();
        let mut behind = 0;
        for i in 0..400 {
            let g = generate(&d, FORWARD_MM, scenario_seed(1, i), "s");
            *kinds.entry(g.params.motion.kind()).or_insert(0) += 1;
            if g.params.bearing_deg.abs() > 120.0 {
                behind += 1;
            }
        }
        assert_eq!(kinds.len(), 4, "{kinds:?}");
        assert!(kinds.values().all(|n| *n > 60), "{kinds:?}");
        assert!(behind > 60, "{behind}");
    }

    #[test]
    fn splitmix_matches_its_reference_sequence() {
        // The first outputs for seed 1234567 from the reference C implementation.
        let mut g = SplitMix64::new(1_234_567);
        assert_eq!(g.next_u64(), 6_457_827_717_110_365_317);
        assert_eq!(g.next_u64(), 3_203_168_211_198_807_973);
        assert_eq!(g.next_u64(), 9_817_491_932_198_370_423);
    }

    #[test]
    fn a_segment_through_the_inner_circle_is_out_of_band() {
        let band = Range::new(800.0, 3000.0);
        let base = [0.0, 0.0];
        // Both ends 1000 mm away, the middle 600 mm.
        let a = [600.0, 800.0, 0.0];
        let b = [600.0, -800.0, 0.0];
        assert!(!segment_in_band(a, b, base, band));
        assert!(segment_in_band(a, [600.0, 900.0, 0.0], base, band));
        assert!(!segment_in_band(a, [3000.0, 800.0, 0.0], base, band));
    }
}
