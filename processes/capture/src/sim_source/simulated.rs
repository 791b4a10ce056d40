//! [`SimSource`]: the simulated stereo camera as a [`StereoSource`], paced on its own frame grid
//! and rendering the world truth moved to each frame's capture instant.

use std::time::Duration;

use momac_types::config::{CameraProfile, RobotConfig};
use momac_types::geometry::{ArmMount, Pose2, StereoRig};
use momac_types::msg::{FrameSource, WorldTruth};

use super::SimOptions;
use super::realism::max_jitter_for;
use super::render::{RenderScratch, SimRenderer};
use super::scene::{Scene, left_from_world};
use super::truth::TruthHistory;
use crate::source::{
    CaptureInfo, FrameGeometry, SourceError, SourceNeeds, StereoSource, monotonic_now_ns,
};

/// The simulated stereo camera: a [`SimRenderer`] fed with the simulator's world truth
/// (`sim/world`, 200 Hz) and paced like a camera.
///
/// - **Pacing.** From [`StereoSource::start`] the source keeps a grid of due instants one
///   frame period apart, starting at the start instant; [`SimSource::next_due_ns`] says when
///   the next frame is due, so the process can sleep until then in its event loop. Called
///   early, [`StereoSource::next_into`] sleeps until the due instant (`clock_nanosleep`,
///   absolute, never spinning). The capture instant is `max(due, now)`; a call more than a
///   period late skips the grid slots it missed (counted by [`SimSource::missed_slots`])
///   rather than bursting frames to catch up, as a free-running camera would.
/// - **What a frame shows.** The truth moved linearly to the capture instant from the last
///   two truths ([`truth_at`](super::truth_at); see the `truth` module for why), through
///   the whole frame chain: world → vehicle (the pose) → arm base (`robot.toml` mount) → left
///   camera (eq 7.22) → right camera. Before the first truth it renders the background only —
///   the target is "not seen" — and [`SimSource::has_truth`] says so.
/// - **The camera profile** (the renderer's, `sim.toml`): each capture instant lies up to
///   `frame_jitter` after its grid slot, a slot may be dropped (no frame: a period's gap in
///   the stamps, counted by [`SimSource::dropped_slots`]), the right image is rendered at its
///   own instant `skew` after the left (the frame header's `left_right_skew_ns`), and each
///   image integrates the scenes of its sub-exposures. The right image (and the later half of
///   an exposure) lies a little ahead of the newest truth: the truth is moved there linearly,
///   as for the capture instant itself.
#[derive(Debug, Clone)]
pub struct SimSource {
    renderer: SimRenderer,
    mount: ArmMount,
    period_ns: u64,
    history: TruthHistory,
    next_due_ns: Option<u64>,
    /// The grid slot `next_due_ns` belongs to: its index from the start and its instant.
    next_slot: (u64, u64),
    sequence: u64,
    missed_slots: u64,
    dropped_slots: u64,
    warned_without_truth: bool,
    /// Per camera, the scenes of the current frame's sub-exposures (reused).
    scenes: [Vec<Scene>; 2],
    scratch: Option<RenderScratch>,
}

impl SimSource {
    /// A simulated camera for `rig`, on the robot `robot` (its arm mount places the rig on
    /// the vehicle), one frame every `frame_period` (`timing.toml`).
    ///
    /// # Errors
    ///
    /// As [`SimRenderer::new`], and [`SourceError::Config`] for a zero or absurd period.
    pub fn new(
        rig: &StereoRig,
        robot: &RobotConfig,
        frame_period: Duration,
        options: &SimOptions,
    ) -> Result<Self, SourceError> {
        Self::from_renderer(SimRenderer::new(rig, options)?, robot.mount(), frame_period)
    }

    /// [`SimSource::new`] through a camera profile (`sim.toml`; see
    /// [`SimRenderer::with_profile`]).
    ///
    /// # Errors
    ///
    /// As [`SimSource::new`], and [`SourceError::Config`] for a frame jitter of half the
    /// frame period or more.
    pub fn with_profile(
        rig: &StereoRig,
        robot: &RobotConfig,
        frame_period: Duration,
        options: &SimOptions,
        profile: &CameraProfile,
    ) -> Result<Self, SourceError> {
        Self::from_renderer(
            SimRenderer::with_profile(rig, options, profile)?,
            robot.mount(),
            frame_period,
        )
    }

    /// A simulated camera around an existing renderer (building one undistorts every pixel
    /// of both cameras; a renderer can be cloned instead).
    ///
    /// # Errors
    ///
    /// [`SourceError::Config`] for a frame period of zero or above an hour, or one the
    /// profile's frame jitter does not fit in twice.
    pub fn from_renderer(
        renderer: SimRenderer,
        mount: ArmMount,
        frame_period: Duration,
    ) -> Result<Self, SourceError> {
        if frame_period.is_zero() || frame_period > Duration::from_secs(3600) {
            return Err(SourceError::Config {
                key: "frame_period_ms".into(),
                message: format!(
                    "{frame_period:?}: the simulated camera needs a period above 0 and up to an hour"
                ),
            });
        }
        let jitter = renderer.profile().frame_jitter();
        if jitter >= max_jitter_for(frame_period) && !jitter.is_zero() {
            return Err(SourceError::Config {
                key: "frame_jitter_ms".into(),
                message: format!(
                    "{jitter:?} is not below half the frame period {frame_period:?}: frames \
                     would overtake each other"
                ),
            });
        }
        let samples = renderer.profile().blur_samples();
        let scratch = renderer
            .effects()
            .map(|_| RenderScratch::new(renderer.geometry()));
        Ok(Self {
            renderer,
            mount,
            period_ns: frame_period.as_nanos() as u64,
            history: TruthHistory::default(),
            next_due_ns: None,
            next_slot: (0, 0),
            sequence: 0,
            missed_slots: 0,
            dropped_slots: 0,
            warned_without_truth: false,
            scenes: [Vec::with_capacity(samples), Vec::with_capacity(samples)],
            scratch,
        })
    }

    /// Feeds the latest world truth. The last two (by stamp) are kept; a truth older than
    /// the newest kept one is ignored. Returns whether it was kept.
    pub fn observe(&mut self, truth: &WorldTruth) -> bool {
        self.history.observe(truth)
    }

    /// Whether any truth has arrived: without one, frames are background only.
    pub fn has_truth(&self) -> bool {
        self.history.has_truth()
    }

    /// When the next frame is due, `CLOCK_MONOTONIC` ns; `None` unless started.
    pub fn next_due_ns(&self) -> Option<u64> {
        self.next_due_ns
    }

    /// The frame period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Grid slots skipped because [`StereoSource::next_into`] was called more than a period
    /// late (frames a camera would have dropped).
    pub fn missed_slots(&self) -> u64 {
        self.missed_slots
    }

    /// Grid slots the camera profile dropped (no frame was captured in them).
    pub fn dropped_slots(&self) -> u64 {
        self.dropped_slots
    }

    /// The renderer.
    pub fn renderer(&self) -> &SimRenderer {
        &self.renderer
    }

    /// The world truth at `t_ns` as the next frame would use it; `None` before any truth.
    pub fn truth_at(&self, t_ns: u64) -> Option<WorldTruth> {
        self.history
            .at(t_ns, self.renderer.options().max_extrapolation)
    }

    /// The scene at `t_ns` in the left camera frame `FL`, with the camera profile's
    /// world-fixed clutter (empty before any truth).
    pub fn scene_at(&self, t_ns: u64) -> Scene {
        match self.truth_at(t_ns) {
            Some(truth) => {
                let [x_mm, y_mm, theta_rad] = truth.robot_pose;
                let pose = Pose2 {
                    x_mm,
                    y_mm,
                    theta_rad,
                };
                let iso = left_from_world(self.renderer.rig(), &self.mount, pose);
                let mut scene = Scene::from_truth(&truth, &iso);
                if let Some(effects) = self.renderer.effects() {
                    effects.add_clutter(&mut scene, &iso);
                }
                scene
            }
            None => Scene::empty(),
        }
    }

    /// Renders frame `sequence` as captured at `capture_ns` into `left` and `right`, without
    /// any pacing (what [`StereoSource::next_into`] does once the frame is due); returns the
    /// right camera's skew, ns.
    ///
    /// # Errors
    ///
    /// [`SourceError::BufferLength`] unless both buffers hold exactly one image.
    pub fn render_at(
        &mut self,
        sequence: u64,
        capture_ns: u64,
        left: &mut [u8],
        right: &mut [u8],
    ) -> Result<i64, SourceError> {
        let Some(effects) = self.renderer.effects() else {
            let scene = self.scene_at(capture_ns);
            self.renderer.render(&scene, sequence, left, right)?;
            return Ok(0);
        };
        let skew_ns = effects.skew_ns(sequence);
        let mut scenes = std::mem::take(&mut self.scenes);
        for (k, list) in scenes.iter_mut().enumerate() {
            list.clear();
            let at_ns = i128::from(capture_ns) + i128::from(skew_ns) * k as i128;
            for offset in effects.sub_exposure_offsets_ns() {
                let t = (at_ns + i128::from(offset)).clamp(0, i128::from(u64::MAX));
                list.push(self.scene_at(t as u64));
            }
        }
        let scratch = self.scratch.as_mut().expect("a profile has scratch");
        let result =
            self.renderer
                .render_exposure([&scenes[0], &scenes[1]], sequence, left, right, scratch);
        self.scenes = scenes;
        result.map(|_| skew_ns)
    }

    /// The grid slot after `slot` (index, instant) that the profile does not drop, counting
    /// the dropped ones; and its due instant (the slot plus its jitter).
    fn advance(&mut self, slot: (u64, u64), by: u64) -> u64 {
        let (mut index, mut at_ns) = (slot.0 + by, slot.1 + by * self.period_ns);
        if let Some(effects) = self.renderer.effects() {
            // A long run of drops is vanishingly unlikely (p ≤ 0.5 each), but the loop is
            // bounded anyway: a camera that drops everything is not a camera.
            let mut run = 0;
            while effects.dropped(index) && run < 8 {
                index += 1;
                at_ns += self.period_ns;
                self.dropped_slots += 1;
                run += 1;
            }
            self.next_slot = (index, at_ns);
            return at_ns + effects.jitter_ns(index);
        }
        self.next_slot = (index, at_ns);
        at_ns
    }
}

/// Sleeps until `deadline_ns` on `CLOCK_MONOTONIC` (absolute, so a signal that interrupts
/// the sleep costs no drift: it is simply resumed; the wait is at most one frame period).
fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec for the call, the remainder pointer may be null
        // with TIMER_ABSTIME, and CLOCK_MONOTONIC exists on Linux; the call only sleeps.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

impl StereoSource for SimSource {
    fn kind(&self) -> FrameSource {
        FrameSource::Simulated
    }

    fn geometry(&self) -> FrameGeometry {
        self.renderer.geometry()
    }

    /// Starts the frame grid now: the first frame is due at once (plus its jitter).
    fn start(&mut self) -> Result<(), SourceError> {
        let now = monotonic_now_ns();
        let jitter = self.renderer.effects().map_or(0, |e| e.jitter_ns(0));
        self.next_slot = (0, now);
        self.next_due_ns = Some(now + jitter);
        Ok(())
    }

    /// Sleeps until the next frame is due, renders the scene at the capture instant into
    /// `left` and `right` and advances the grid. Never ends (`Ok(None)` is never returned).
    fn next_into(
        &mut self,
        left: &mut [u8],
        right: &mut [u8],
    ) -> Result<Option<CaptureInfo>, SourceError> {
        let due_ns = self.next_due_ns.ok_or(SourceError::NotStarted)?;
        self.geometry().check_buffers(left, right)?;
        if monotonic_now_ns() < due_ns {
            sleep_until(due_ns);
        }
        let capture_ns = monotonic_now_ns().max(due_ns);
        self.sequence += 1;
        let skew_ns = self.render_at(self.sequence, capture_ns, left, right)?;
        // The next slot of the grid after this capture; slots already past are skipped.
        let slot = self.next_slot;
        let late_slots = (capture_ns - due_ns) / self.period_ns;
        self.missed_slots += late_slots;
        self.next_due_ns = Some(self.advance(slot, late_slots + 1));
        Ok(Some(CaptureInfo {
            sequence: self.sequence,
            capture_ns,
            skew_ns,
        }))
    }

    fn stop(&mut self) {
        self.next_due_ns = None;
    }

    fn needs(&self) -> SourceNeeds {
        SourceNeeds {
            world_truth: true,
            ..SourceNeeds::default()
        }
    }

    /// The frame grid's next slot.
    fn next_due_ns(&self) -> Option<u64> {
        self.next_due_ns
    }

    fn observe_truth(&mut self, truth: &WorldTruth) {
        self.observe(truth);
    }

    fn take_warning(&mut self) -> Option<String> {
        if self.has_truth() || self.warned_without_truth {
            return None;
        }
        self.warned_without_truth = true;
        Some("no world truth from sim yet: frames show no target".into())
    }
}
