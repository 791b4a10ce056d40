//! # momac-peer-frames
//!
//! What every peer runtime of the pipeline benchmark (momac's pipeline rebuilt on another
//! framework) shares, so that the runtimes differ only in how the messages travel:
//!
//! - [`FrameSet`]: N distinct stereo pairs rendered once, before the run, by momac's own
//!   simulated camera (`momac-capture`'s [`SimSource`]) in one scenario and camera profile —
//!   the same pixels for every runtime. A source emits them cycling ([`FrameSet::frame`]),
//!   each stamped with the instant it is emitted, so no runtime pays for rendering.
//! - [`monotonic_ns`]: the clock of every momac stamp (`CLOCK_MONOTONIC`).
//! - [`bytes_of`] / [`read_message`]: a `#[repr(C)]` momac message as the bytes a peer
//!   framework carries, and back.

use std::path::{Path, PathBuf};

use momac_capture::SimSource;
use momac_capture::sim_source::SimOptions;
use momac_capture::source::{CaptureInfo, FrameGeometry};
use momac_sim::scenario::{RobotTruth, World, load_scenario_for};
use momac_types::config::{Config, ConfigError, ConfigPaths, load_camera_profiles};
use momac_types::msg::{FrameSource, Message, StereoFrameHeader};

/// The scenario the frames show unless told otherwise (relative to the repository root).
pub const DEFAULT_SCENARIO: &str = "config/scenarios/static-1500-ahead.toml";
/// The camera profile of `config/sim.toml` the frames are rendered through by default.
pub const DEFAULT_CAMERA_PROFILE: &str = "lab";
/// Distinct pairs rendered by default: enough that the noise, skew and blur differ from one
/// frame to the next over a second at 30 fps, few enough to render in about a second.
pub const DEFAULT_FRAME_COUNT: usize = 64;

/// Why the frames could not be made.
#[derive(Debug, thiserror::Error)]
pub enum FramesError {
    /// A configuration file (config/*.toml, the scenario) is missing or invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// `config/sim.toml` has no camera profile of that name.
    #[error("{file}: no [camera_profiles.{name}]")]
    UnknownProfile {
        /// `sim.toml`.
        file: PathBuf,
        /// The profile asked for.
        name: String,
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
    /// in the repository at `repo_root`.
    pub fn defaults(repo_root: &Path) -> Self {
        Self {
            config_dir: repo_root.join("config"),
            scenario: repo_root.join(DEFAULT_SCENARIO),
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
    /// Renders `spec.count` pairs with the simulated camera: the scenario's world at t = 0
    /// (robot at its start pose, LED where the scenario puts it) seen at successive frame
    /// instants one `timing.toml` frame period apart, so each pair has its own noise, skew
    /// and blur samples while the LED stays put.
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
                })?;
        let scenario = load_scenario_for(&spec.scenario, &config.robot)?;
        let options = SimOptions::default();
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
            // The world is still: the truth at the frame's instant, its neighbours for the
            // sub-exposures before and after it.
            for t in [at_ns.saturating_sub(period_ns), at_ns, at_ns + period_ns] {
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
            ..FrameSpec::defaults(&repo_root())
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
    }

    #[test]
    fn unknown_profile_is_named() {
        let spec = FrameSpec {
            camera_profile: "nope".into(),
            ..FrameSpec::defaults(&repo_root())
        };
        let e = FrameSet::render(&spec).unwrap_err().to_string();
        assert!(e.contains("camera_profiles.nope"), "{e}");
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
