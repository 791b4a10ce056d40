//! # momac-peer-frames
//!
//! What every peer runtime of the pipeline benchmark (momac's pipeline rebuilt on another
//! framework) shares, so that the runtimes differ only in how the messages travel:
//!
//! - [`FrameSet`]: N distinct stereo pairs rendered once, before the run, by momac's own
//!   simulated camera (`momac-capture`'s [`SimSource`], seeded as `capture --source sim`)
//!   in one scenario and camera profile — the same pixels for every runtime. A source emits
//!   them cycling ([`FrameSet::frame`], [`FrameCycle`]), each stamped with the instant it is
//!   emitted, so no runtime pays for rendering.
//! - [`Rate`]: how fast a source emits, as every peer's command line takes it.
//! - [`monotonic_ns`]: the clock of every momac stamp (`CLOCK_MONOTONIC`).
//! - [`bytes_of`] / [`read_message`]: a `#[repr(C)]` momac message as the bytes a peer
//!   framework carries, and back.

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use momac_capture::SimSource;
use momac_capture::sim_source::SimOptions;
use momac_capture::source::{CaptureInfo, FrameGeometry};
use momac_sim::scenario::{RobotTruth, World, load_scenario_for};
use momac_types::config::{Config, ConfigError, ConfigPaths, load_camera_profiles};
use momac_types::msg::{FrameSource, Message, StereoFrameHeader};

/// The scenario the frames show unless told otherwise (relative to the configuration folder).
pub const DEFAULT_SCENARIO: &str = "scenarios/static-1500-ahead.toml";
/// The camera profile of `config/sim.toml` the frames are rendered through by default.
pub const DEFAULT_CAMERA_PROFILE: &str = "lab";
/// Distinct pairs rendered by default: enough that the noise, skew and blur differ from one
/// frame to the next over a second at 30 fps, few enough to render in about a second.
pub const DEFAULT_FRAME_COUNT: usize = 64;
/// The seed `capture --source sim` renders with by default (`--seed 1`).
const CAPTURE_SEED: u64 = 1;
/// How far apart the two world truths given to the renderer for each frame are (sim's truth
/// period): the renderer moves the world between the last two, and the world is static.
const TRUTH_PERIOD_NS: u64 = 5_000_000;

/// Why the frames could not be made.
#[derive(Debug, thiserror::Error)]
pub enum FramesError {
    /// A configuration file (config/*.toml, the scenario) is missing or invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// `config/sim.toml` has no camera profile of that name.
    #[error("{}: no [camera_profiles.{name}] (known: {known})", file.display())]
    UnknownProfile {
        /// `sim.toml`.
        file: PathBuf,
        /// The profile asked for.
        name: String,
        /// The profiles it has, comma-separated.
        known: String,
    },
    /// The simulated camera refused its setup or a buffer.
    #[error("simulated camera: {0}")]
    Source(String),
    /// Zero frames asked for.
    #[error("frame count must be at least 1")]
    NoFrames,
}

/// What to render.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameSpec {
    /// momac's `config/` folder (robot.toml, rig.toml, controller.toml, timing.toml, sim.toml).
    pub config_dir: PathBuf,
    /// The scenario file: where the robot and the LED are.
    pub scenario: PathBuf,
    /// The `[camera_profiles.NAME]` of `sim.toml`.
    pub camera_profile: String,
    /// How many distinct pairs.
    pub count: usize,
}

impl FrameSpec {
    /// The defaults ([`DEFAULT_SCENARIO`], [`DEFAULT_CAMERA_PROFILE`], [`DEFAULT_FRAME_COUNT`])
    /// of the configuration folder `config_dir` (momac's `config/`).
    pub fn defaults(config_dir: &Path) -> Self {
        Self {
            config_dir: config_dir.to_path_buf(),
            scenario: config_dir.join(DEFAULT_SCENARIO),
            camera_profile: DEFAULT_CAMERA_PROFILE.to_owned(),
            count: DEFAULT_FRAME_COUNT,
        }
    }
}

/// The momac repository this crate was built from (`benches/peers/common/../../..`), where
/// `config/` is.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../..")
}

/// N stereo pairs rendered once: the pixels (left image then right, as momac's frame payload)
/// and each pair's left/right skew.
#[derive(Debug, Clone)]
pub struct FrameSet {
    geometry: FrameGeometry,
    pairs: Vec<(i64, Vec<u8>)>,
}

/// One frame to emit: its header (sequence, capture stamp, skew, geometry) and its pixels.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// momac's frame header, as capture writes it.
    pub header: StereoFrameHeader,
    /// Left image then right image.
    pub payload: &'a [u8],
}

impl FrameSet {
    /// Renders `spec.count` pairs with the simulated camera, as `capture --source sim
    /// --camera-profile PROFILE` would: the scenario's world at t = 0 (robot at its start
    /// pose, LED where the scenario puts it) seen at successive frame instants one
    /// `timing.toml` frame period apart, so each pair has its own noise, skew and blur
    /// samples while the LED stays put.
    ///
    /// # Errors
    ///
    /// [`FramesError`] naming the file or setting that is wrong.
    pub fn render(spec: &FrameSpec) -> Result<Self, FramesError> {
        if spec.count == 0 {
            return Err(FramesError::NoFrames);
        }
        let config = Config::load(&ConfigPaths::in_dir(&spec.config_dir))?;
        let sim_toml = spec.config_dir.join("sim.toml");
        let profiles = load_camera_profiles(&sim_toml)?;
        let profile =
            profiles
                .get(&spec.camera_profile)
                .ok_or_else(|| FramesError::UnknownProfile {
                    file: sim_toml.clone(),
                    name: spec.camera_profile.clone(),
                    known: profiles.names().collect::<Vec<_>>().join(", "),
                })?;
        let scenario = load_scenario_for(&spec.scenario, &config.robot)?;
        let options = SimOptions {
            seed: CAPTURE_SEED,
            ..SimOptions::default()
        };
        let source_err = |e: momac_capture::source::SourceError| FramesError::Source(e.to_string());
        options
            .check_threshold(config.controller.segment.threshold())
            .map_err(source_err)?;
        let period = config.timing.frame_period();
        let mut sim =
            SimSource::with_profile(&config.rig, &config.robot, period, &options, profile)
                .map_err(source_err)?;
        let world = World::new(&scenario, &config.robot);
        let robot = RobotTruth {
            pose: scenario.robot_start,
            joint_rad: scenario.arm_start_rad,
            gripper_rad: [0.0; 3],
        };
        let geometry = sim.renderer().geometry();
        let image_len = geometry.image_len();
        // Away from 0: the blur's sub-exposures reach before each frame's instant.
        let t0_ns = 1_000_000_000u64;
        let period_ns = period.as_nanos() as u64;
        let mut pairs = Vec::with_capacity(spec.count);
        for k in 0..spec.count as u64 {
            let at_ns = t0_ns + k * period_ns;
            // The world is still: two truths one sim period apart, the last at the frame's
            // instant, as sim publishes them.
            for t in [at_ns - TRUTH_PERIOD_NS, at_ns] {
                sim.observe(&world.truth(&robot, t, t, [0.0; 2]));
            }
            let mut payload = vec![0u8; 2 * image_len];
            let (left, right) = payload.split_at_mut(image_len);
            let skew_ns = sim
                .render_at(k + 1, at_ns, left, right)
                .map_err(source_err)?;
            pairs.push((skew_ns, payload));
        }
        Ok(Self { geometry, pairs })
    }

    /// How many distinct pairs.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Whether there is none (never, once rendered).
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// The images' shape.
    pub fn geometry(&self) -> FrameGeometry {
        self.geometry
    }

    /// Bytes of one frame's payload (both images).
    pub fn payload_len(&self) -> usize {
        self.geometry.payload_len()
    }

    /// The `index`-th frame emitted (from 0; the pairs cycle), as captured at `capture_ns`:
    /// sequence `index + 1`, as momac's capture numbers frames.
    pub fn frame(&self, index: u64, capture_ns: u64) -> Frame<'_> {
        let (skew_ns, payload) = &self.pairs[(index % self.pairs.len() as u64) as usize];
        let info = CaptureInfo {
            sequence: index + 1,
            capture_ns,
            skew_ns: *skew_ns,
        };
        Frame {
            header: info.header(&self.geometry, FrameSource::Simulated),
            payload,
        }
    }

    /// A cycle through the frames, from the first.
    pub fn cycle(&self) -> FrameCycle<'_> {
        FrameCycle {
            frames: self,
            emitted: 0,
        }
    }
}

/// Hands out the frames of a [`FrameSet`] in turn, each as a new frame: sequence numbers
/// count from 1 and the capture instant is the moment of emission.
#[derive(Debug, Clone)]
pub struct FrameCycle<'a> {
    frames: &'a FrameSet,
    emitted: u64,
}

impl<'a> FrameCycle<'a> {
    /// The next frame, captured at `capture_ns` (`CLOCK_MONOTONIC`, as momac's stamps).
    pub fn next_frame(&mut self, capture_ns: u64) -> Frame<'a> {
        let frame = self.frames.frame(self.emitted, capture_ns);
        self.emitted += 1;
        frame
    }

    /// Frames handed out so far.
    pub fn emitted(&self) -> u64 {
        self.emitted
    }
}

/// How fast a source emits: at a fixed rate, or as fast as the pipeline takes frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    /// Frames per second.
    Hz(f64),
    /// The next frame as soon as the runtime is ready for one (the last one answered).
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

/// The `CLOCK_MONOTONIC` time, ns: the clock of every momac stamp, so the peers' latencies
/// compare with momac's own.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The bytes of a momac message, as a peer framework carries them (the `#[repr(C)]` layout
/// of this build; both ends are built from the same source).
pub fn bytes_of<M: Message>(message: &M) -> &[u8] {
    // SAFETY: `M` is a `Copy` `#[repr(C)]` message (the `Message` trait's bound
    // `ZeroCopySend` promises a self-contained layout); reading its bytes, padding included,
    // is what iceoryx2 does with it too.
    unsafe { std::slice::from_raw_parts((message as *const M).cast::<u8>(), size_of::<M>()) }
}

/// The message whose bytes are `bytes`; `None` unless exactly one message's length.
pub fn read_message<M: Message>(bytes: &[u8]) -> Option<M> {
    if bytes.len() != size_of::<M>() {
        return None;
    }
    // SAFETY: the length is right and the read is unaligned-safe; every momac message is
    // plain data whose enumerations and booleans are integer codes (docs/ARCHITECTURE.md),
    // so any bit pattern is a valid value.
    Some(unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<M>()) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::msg::{ActuatorCommand, Stage};

    #[test]
    fn frames_differ_and_cycle_with_fresh_stamps() {
        let spec = FrameSpec {
            count: 3,
            ..FrameSpec::defaults(&repo_root().join("config"))
        };
        let set = FrameSet::render(&spec).unwrap();
        assert_eq!(set.len(), 3);
        let (a, b) = (set.frame(0, 10), set.frame(1, 20));
        assert_ne!(a.payload, b.payload, "each pair has its own noise");
        assert_eq!(a.payload.len(), 2 * 640 * 480);
        let again = set.frame(3, 40);
        assert_eq!(again.payload, a.payload, "pairs cycle");
        assert_eq!(
            (
                again.header.sequence(),
                again.header.trace.at(Stage::Capture)
            ),
            (4, Some(40))
        );
        // The LED saturates some pixels in both images.
        let (l, r) = a.payload.split_at(640 * 480);
        assert!(l.contains(&255) && r.contains(&255));
        // A cycle hands out the same frames, numbered on.
        let mut cycle = set.cycle();
        let first = cycle.next_frame(50);
        assert_eq!(first.payload, a.payload);
        let second = cycle.next_frame(60);
        assert_eq!(second.header.sequence(), 2);
        assert_eq!(cycle.emitted(), 2);
    }

    #[test]
    fn unknown_profile_is_named() {
        let spec = FrameSpec {
            camera_profile: "nope".into(),
            ..FrameSpec::defaults(&repo_root().join("config"))
        };
        let e = FrameSet::render(&spec).unwrap_err().to_string();
        assert!(
            e.contains("camera_profiles.nope") && e.contains("lab"),
            "{e}"
        );
    }

    #[test]
    fn rates_parse() {
        assert_eq!("max".parse::<Rate>(), Ok(Rate::Max));
        assert_eq!("30".parse::<Rate>(), Ok(Rate::Hz(30.0)));
        assert!("0".parse::<Rate>().is_err());
        assert!("fast".parse::<Rate>().is_err());
        assert_eq!(Rate::Hz(30.0).to_string(), "30");
        assert_eq!(Rate::Max.period(), None);
    }

    #[test]
    fn messages_round_trip_as_bytes() {
        let mut c = ActuatorCommand::default();
        c.trace.stamp(Stage::Control, 1234);
        let back: ActuatorCommand = read_message(bytes_of(&c)).unwrap();
        assert_eq!(back.trace, c.trace);
        assert!(read_message::<ActuatorCommand>(&[0u8; 3]).is_none());
    }
}
