//! The frames every peer sends: `count` distinct stereo pairs rendered once, at start, by
//! momac's own simulated cameras (`momac-capture`'s `SimSource`, the renderer `capture --source
//! sim` runs), of a scenario's world at t = 0 through a camera profile of `sim.toml` — then
//! handed out in a cycle, each stamped with the instant it is emitted.
//!
//! Rendering is taken out of the measured loop so that every runtime compared gets the same
//! pixels at the same cost: the only per-frame work left to the source is copying one pair
//! into the runtime's message, which any camera driver does too.

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use momac_capture::sim_source::{SimOptions, SimSource};
use momac_capture::source::{CaptureInfo, FrameGeometry};
use momac_sim::scenario::{RobotTruth, World, load_scenario};
use momac_types::config::{Config, ConfigPaths, load_camera_profiles};
use momac_types::msg::{FrameSource, StereoFrameHeader};

/// The default scenario file, in the configuration folder.
pub const DEFAULT_SCENARIO: &str = "scenarios/static-1500-ahead.toml";
/// The default camera profile (`sim.toml`'s `[camera_profiles.lab]`, the closed loop's).
pub const DEFAULT_PROFILE: &str = "lab";
/// The default number of distinct frames.
pub const DEFAULT_COUNT: usize = 64;
/// The seed `capture --source sim` renders with by default (`--seed 1`).
const CAPTURE_SEED: u64 = 1;
/// How far apart the two world truths given to the renderer for each frame are (sim's truth
/// period): the renderer moves the world between the last two, and the world is static.
const TRUTH_PERIOD_NS: u64 = 5_000_000;

/// What to render.
#[derive(Debug, Clone)]
pub struct FrameSpec {
    /// momac's configuration folder (`config/`: robot, rig, controller, timing, sim.toml).
    pub config_dir: PathBuf,
    /// The scenario file whose world at t = 0 the frames show.
    pub scenario: PathBuf,
    /// A `[camera_profiles.NAME]` of `sim.toml`.
    pub profile: String,
    /// How many distinct frames (each with its own noise, skew and sub-exposures).
    pub count: usize,
}

impl FrameSpec {
    /// The default frames of `config_dir`: [`DEFAULT_COUNT`] frames of [`DEFAULT_SCENARIO`]
    /// through [`DEFAULT_PROFILE`].
    pub fn defaults(config_dir: impl AsRef<Path>) -> Self {
        let config_dir = config_dir.as_ref().to_path_buf();
        Self {
            scenario: config_dir.join(DEFAULT_SCENARIO),
            config_dir,
            profile: DEFAULT_PROFILE.into(),
            count: DEFAULT_COUNT,
        }
    }
}

/// One rendered pair: both images, left then right (the layout of momac's frame payload),
/// and the right camera's skew.
#[derive(Debug, Clone)]
struct Pair {
    pixels: Box<[u8]>,
    skew_ns: i64,
}

/// The rendered frames, ready to be cycled through.
#[derive(Debug, Clone)]
pub struct Frames {
    geometry: FrameGeometry,
    pairs: Vec<Pair>,
    /// How long rendering them took.
    pub render_time: Duration,
}

impl Frames {
    /// Renders `spec.count` frames with momac's simulated cameras, exactly as `capture
    /// --source sim --camera-profile PROFILE` would see the scenario's world at t = 0.
    ///
    /// # Errors
    ///
    /// A configuration file, scenario or profile that does not load (the message names it), or
    /// a zero count.
    pub fn render(spec: &FrameSpec) -> Result<Self> {
        ensure!(spec.count > 0, "frames: the count must be at least 1");
        let started = Instant::now();
        let config = Config::load(&ConfigPaths::in_dir(&spec.config_dir))
            .with_context(|| format!("frames: loading {}", spec.config_dir.display()))?;
        let sim_toml = spec.config_dir.join("sim.toml");
        let profiles = load_camera_profiles(&sim_toml)?;
        let Some(profile) = profiles.get(&spec.profile) else {
            bail!(
                "{}: no [camera_profiles.{}] (known: {})",
                sim_toml.display(),
                spec.profile,
                profiles.names().collect::<Vec<_>>().join(", ")
            );
        };
        let scenario = load_scenario(&spec.scenario)?;
        let options = SimOptions {
            seed: CAPTURE_SEED,
            ..SimOptions::default()
        };
        options.check_threshold(config.controller.segment.threshold())?;
        let mut sim = SimSource::with_profile(
            &config.rig,
            &config.robot,
            config.timing.frame_period(),
            &options,
            profile,
        )?;
        let world = World::new(&scenario, &config.robot);
        let robot = RobotTruth {
            pose: scenario.robot_start,
            joint_rad: scenario.arm_start_rad,
            gripper_rad: [0.0; 3],
        };
        let geometry = sim.renderer().geometry();
        let image = geometry.image_len();
        let period_ns = sim.period_ns();
        let mut pairs = Vec::with_capacity(spec.count);
        for i in 0..spec.count as u64 {
            // Any instant will do for a static world; one frame period apart, as a camera.
            let capture_ns = 1_000_000_000 + i * period_ns;
            for stamp_ns in [capture_ns - TRUTH_PERIOD_NS, capture_ns] {
                sim.observe(&world.truth(&robot, stamp_ns, stamp_ns, [0.0; 2]));
            }
            let mut pixels = vec![0u8; geometry.payload_len()].into_boxed_slice();
            let (left, right) = pixels.split_at_mut(image);
            let skew_ns = sim.render_at(i + 1, capture_ns, left, right)?;
            pairs.push(Pair { pixels, skew_ns });
        }
        Ok(Self {
            geometry,
            pairs,
            render_time: started.elapsed(),
        })
    }

    /// The frames' size and layout.
    pub fn geometry(&self) -> FrameGeometry {
        self.geometry
    }

    /// How many distinct frames.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Never: [`Frames::render`] renders at least one.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// Bytes of one frame's payload (both images).
    pub fn payload_len(&self) -> usize {
        self.geometry.payload_len()
    }

    /// A cycle through the frames, from the first.
    pub fn cycle(&self) -> FrameCycle<'_> {
        FrameCycle {
            frames: self,
            emitted: 0,
        }
    }
}

/// Hands out the frames in turn, each as a new frame: sequence numbers count from 1 and the
/// capture instant is the moment of emission.
#[derive(Debug, Clone)]
pub struct FrameCycle<'a> {
    frames: &'a Frames,
    emitted: u64,
}

impl<'a> FrameCycle<'a> {
    /// The next frame, captured at `capture_ns` (`CLOCK_MONOTONIC`, as momac's stamps): its
    /// header (as `capture` writes it) and its two images.
    pub fn next_frame(&mut self, capture_ns: u64) -> (StereoFrameHeader, &'a [u8]) {
        let pair = &self.frames.pairs[(self.emitted % self.frames.pairs.len() as u64) as usize];
        self.emitted += 1;
        let info = CaptureInfo {
            sequence: self.emitted,
            capture_ns,
            skew_ns: pair.skew_ns,
        };
        (
            info.header(&self.frames.geometry, FrameSource::Simulated),
            &pair.pixels,
        )
    }

    /// Frames handed out so far.
    pub fn emitted(&self) -> u64 {
        self.emitted
    }
}

/// How fast the source emits: at a fixed rate, or as fast as the pipeline takes frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    /// Frames per second.
    Hz(f64),
    /// The next frame as soon as the runtime asks for one.
    Max,
}

impl Rate {
    /// The period between frames; `None` at `max`.
    pub fn period(self) -> Option<Duration> {
        match self {
            Rate::Hz(hz) => Some(Duration::from_secs_f64(1.0 / hz)),
            Rate::Max => None,
        }
    }
}

impl FromStr for Rate {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "max" {
            return Ok(Rate::Max);
        }
        match s.parse::<f64>() {
            Ok(hz) if hz.is_finite() && hz > 0.0 && hz <= 100_000.0 => Ok(Rate::Hz(hz)),
            _ => Err(format!(
                "`{s}`: a rate is frames per second (above 0, at most 100000) or `max`"
            )),
        }
    }
}

impl std::fmt::Display for Rate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Rate::Hz(hz) => write!(f, "{hz}"),
            Rate::Max => f.write_str("max"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config")
    }

    #[test]
    fn frames_are_distinct_and_show_the_led() {
        let spec = FrameSpec {
            count: 3,
            ..FrameSpec::defaults(config_dir())
        };
        let frames = Frames::render(&spec).unwrap();
        assert_eq!(frames.len(), 3);
        let mut cycle = frames.cycle();
        let (h1, p1) = cycle.next_frame(10);
        let (_, p2) = cycle.next_frame(20);
        let (_, _) = cycle.next_frame(30);
        let (h4, p4) = cycle.next_frame(40);
        assert_eq!((h1.sequence(), h4.sequence()), (1, 4));
        assert_eq!(h4.trace.stamps_ns[0], 40);
        assert_ne!(p1, p2, "each frame has its own noise");
        assert_eq!(p1, p4, "the cycle starts again");
        assert_eq!(p1.len(), frames.payload_len());
        assert!(p1.contains(&255), "the LED saturates");
    }

    #[test]
    fn an_unknown_profile_is_named() {
        let spec = FrameSpec {
            profile: "nope".into(),
            ..FrameSpec::defaults(config_dir())
        };
        let e = Frames::render(&spec).unwrap_err().to_string();
        assert!(e.contains("nope") && e.contains("lab"), "{e}");
    }

    #[test]
    fn rates_parse() {
        assert_eq!("max".parse::<Rate>(), Ok(Rate::Max));
        assert_eq!("30".parse::<Rate>(), Ok(Rate::Hz(30.0)));
        assert!("0".parse::<Rate>().is_err());
        assert!("fast".parse::<Rate>().is_err());
        assert_eq!(Rate::Hz(30.0).to_string(), "30");
    }
}
