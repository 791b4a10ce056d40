//! The task sequencer (thesis §7.1, §7.5, Tables 7.2–7.3, SPEC §7) as a pure state machine.
//!
//! Phases (`momac_types::msg::Phase`): `Search → Approach → Reach → Grip → Gripped`, plus
//! `Lost`. Each [`Sequencer::step`] takes the time and what the controller made of the latest
//! estimate (an [`Observation`], or `None` when the target is not seen) and returns a
//! [`Decision`]: the phase and what platform, arm and fingers must do. No clock, no I/O: a
//! test drives it with made-up times and observations.
//!
//! | phase | platform | arm | fingers | leaves for |
//! |---|---|---|---|---|
//! | Search | rotates in place a full turn (`[search]`), pauses, again; toward the last known bearing, else the default direction | holds | open | Approach when seen |
//! | Approach | laws (eq 7.31–7.32) | holds | open | Reach when the target is in the workspace and reached (`d_T ≤ d_r + reach_tolerance_mm`); sequential: and oriented |
//! | Reach | sequential: tracks (angular law, linear law both ways around `d_r`); cooperative: angular law + share (eq 7.55) | tracks by IK | open | Grip after `grip_dwell` on target; Approach if the target leaves the workspace (sequential: or turns 2× the tolerance out of line) |
//! | Grip | as Reach | tracks | closed | Gripped after `close_time` |
//! | Gripped | stopped | holds the grip | closed | — (terminal) |
//! | Lost | stopped for `lost_timeout` after the last sighting, then turns toward the predicted bearing | holds | unchanged | the phase it came from, when seen again; Search once turned that far |
//!
//! # Where the thesis's Reach limit-cycles
//!
//! Table 7.2 stops the platform for Reach. A target that keeps moving then walks out of the
//! arm's plane (the planar arm cannot follow sideways) or out of line, Reach gives it back to
//! Approach, the platform re-aligns, Reach stops it again: Approach ↔ Reach for as long as the
//! target moves. Here the platform keeps tracking the (predicted) target through Reach and
//! Grip, and every threshold crossed both ways has a hysteresis: oriented below
//! `orient_tolerance_px`, out of line beyond twice it; reached at `d_r + reach_tolerance_mm`,
//! given back only out of the arm's reach; on target within `grip_tolerance_mm`, off target
//! (the dwell restarts) only beyond [`Sequencer::GRIP_RELEASE_FACTOR`] times it.

use std::time::Duration;

use momac_types::config::{SearchConfig, SequencerConfig, SequencerMode, TurnDirection};
use momac_types::msg::Phase;

/// What the controller measured about the target this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// The instant the estimate represents (its capture time), ns: an estimate older than
    /// `lost_timeout` counts as lost even when it keeps being offered.
    pub measured_ns: u64,
    /// `C_T − C_r` in the left image, px; `None` when either column is unknown.
    pub column_error_px: Option<f64>,
    /// `d_T`, the target's floor distance from the arm base, mm.
    pub floor_distance_mm: f64,
    /// The target is in the efficient workspace (fig 7.16): the arm reaches it (IK solved,
    /// within the potentiometers' range) and both cameras see it.
    pub in_workspace: bool,
    /// Distance from the wrist to the target, mm; `None` when unknown.
    pub wrist_error_mm: Option<f64>,
    /// The target's bearing from the vehicle's heading, seen from the mid-axle point, rad,
    /// positive to the left.
    pub bearing_rad: f64,
    /// How fast that bearing changes, rad/s (from the estimate's velocity; 0 when unknown):
    /// where a target that disappears is to be looked for.
    pub bearing_rate_rad_s: f64,
}

/// What the platform does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlatformMode {
    /// Wheels at exactly zero.
    Stopped,
    /// Both platform laws (eq 7.31–7.32): approach.
    Approach,
    /// Sequential Reach and Grip: the angular law and the linear law both ways around `d_r`
    /// keep the target where the arm works.
    Track,
    /// Cooperative: the angular law and the `(1 − α)` share of distance changes (eq 7.55).
    Share,
    /// Turning in place at the search rate.
    Rotate(TurnDirection),
}

/// What the arm does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmMode {
    /// The arm keeps its last references (or is not commanded at all before the first).
    Hold,
    /// The arm follows the instantaneous target by IK.
    Track,
}

/// One tick's decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decision {
    /// The phase after this tick.
    pub phase: Phase,
    /// Platform behaviour.
    pub platform: PlatformMode,
    /// Arm behaviour.
    pub arm: ArmMode,
    /// Fingers closed (`true`) or open.
    pub fingers_closed: bool,
    /// No usable target this tick.
    pub target_lost: bool,
}

/// The rotation of Search, or Lost's turn toward the predicted bearing.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Turning {
    /// When it began, ns.
    since_ns: u64,
    direction: TurnDirection,
}

/// The state machine.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequencer {
    cfg: SequencerConfig,
    search: SearchConfig,
    phase: Phase,
    /// The phase `Lost` came from and resumes.
    resume: Phase,
    /// When the wrist came within `grip_tolerance_mm` (Reach).
    on_target_since_ns: Option<u64>,
    /// When the fingers started closing (Grip).
    closing_since_ns: Option<u64>,
    /// The latest fresh observation.
    last_seen: Option<Observation>,
    /// Search's rotation cycle, or Lost's turn (with how long it turns, ns).
    turning: Option<(Turning, Option<u64>)>,
}

fn elapsed(now_ns: u64, since_ns: u64, d: Duration) -> bool {
    u128::from(now_ns.saturating_sub(since_ns)) >= d.as_nanos()
}

impl Sequencer {
    /// Factor on `orient_tolerance_px` beyond which a sequential Reach gives the target back to
    /// the platform: a hysteresis, so that noise around the tolerance does not toggle phases.
    pub const REORIENT_FACTOR: f64 = 2.0;

    /// Factor on `grip_tolerance_mm` beyond which the wrist counts as off target again and the
    /// grip dwell restarts: a hysteresis, so that a wrist following a moving target at the
    /// edge of the tolerance does not restart the dwell on every wobble. 4/3 of the default
    /// 15 mm is 20 mm, the grasp tolerance of the shipped scenarios.
    pub const GRIP_RELEASE_FACTOR: f64 = 4.0 / 3.0;

    /// A sequencer in `Search`, searching as `search` says.
    pub fn new(cfg: &SequencerConfig, search: &SearchConfig) -> Self {
        Self {
            cfg: *cfg,
            search: *search,
            phase: Phase::Search,
            resume: Phase::Search,
            on_target_since_ns: None,
            closing_since_ns: None,
            last_seen: None,
            turning: None,
        }
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The configuration it runs with.
    pub fn config(&self) -> &SequencerConfig {
        &self.cfg
    }

    /// Runs on with `cfg` from the next step (a change made while running): the phase, the
    /// dwell and closing clocks and the last sighting are kept, and judged by the new
    /// tolerances and timeouts.
    pub fn set_config(&mut self, cfg: &SequencerConfig) {
        self.cfg = *cfg;
    }

    /// Whether an observation is fresh enough to act on at `now_ns`.
    fn fresh(&self, now_ns: u64, obs: &Observation) -> bool {
        !elapsed(now_ns, obs.measured_ns, self.cfg.lost_timeout())
    }

    fn oriented(&self, obs: &Observation, factor: f64) -> bool {
        obs.column_error_px
            .is_some_and(|e| e.abs() < factor * self.cfg.orient_tolerance_px())
    }

    /// Approach is done: the target is reached and in the workspace, and in sequential mode
    /// also oriented (Table 7.2); cooperative mode does not wait for the orientation, its
    /// angular law keeps running (Table 7.3).
    ///
    /// "Reached" is `d_T ≤ d_r + reach_tolerance_mm`, not the literal `d_T ≤ d_r`: the linear
    /// law is proportional (`v = e·w_max`), so from beyond `d_r` the distance only approaches
    /// it asymptotically (with the vision delay `k·τ ≈ 0.11 < 1/e` it does not even overshoot)
    /// and the literal test would wait forever. The arm takes up the remaining few mm.
    ///
    /// Cooperative mode needs "reached" too, although SPEC §7 only says "once the target is in
    /// the workspace": entering at the first reachable tick puts the arm at full stretch
    /// (`x_i ≈ l1 + l2`, `α ≈ 0.01`), where the platform's delayed share cannot keep any
    /// recession of the target inside the reach and the phases chatter. At `d_r` the arm has
    /// the margin the thesis chose `d_r` for.
    fn approach_done(&self, obs: &Observation, stop_distance_mm: f64) -> bool {
        let reached = obs.floor_distance_mm <= stop_distance_mm + self.cfg.reach_tolerance_mm();
        let oriented = match self.cfg.mode() {
            SequencerMode::Sequential => self.oriented(obs, 1.0),
            SequencerMode::Cooperative => true,
        };
        obs.in_workspace && reached && oriented
    }

    /// Reach must go back to Approach.
    fn reach_lost(&self, obs: &Observation) -> bool {
        match self.cfg.mode() {
            SequencerMode::Sequential => {
                !obs.in_workspace || !self.oriented(obs, Self::REORIENT_FACTOR)
            }
            SequencerMode::Cooperative => !obs.in_workspace,
        }
    }

    /// The platform's mode while the arm works.
    fn working_platform(&self) -> PlatformMode {
        match self.cfg.mode() {
            SequencerMode::Sequential => PlatformMode::Track,
            SequencerMode::Cooperative => PlatformMode::Share,
        }
    }

    fn fingers_closed(phase: Phase) -> bool {
        matches!(phase, Phase::Grip | Phase::Gripped)
    }

    /// Search's platform at `now_ns`: a full turn, then the pause, over and over from when
    /// the rotation began.
    fn search_platform(&self, now_ns: u64) -> PlatformMode {
        let Some((turning, _)) = self.turning else {
            return PlatformMode::Stopped;
        };
        let turn_ns = self.search.full_turn().as_nanos();
        let cycle_ns = turn_ns + self.search.pause().as_nanos();
        let into = u128::from(now_ns.saturating_sub(turning.since_ns)) % cycle_ns.max(1);
        if into < turn_ns {
            PlatformMode::Rotate(turning.direction)
        } else {
            PlatformMode::Stopped
        }
    }

    fn decision(&self, now_ns: u64, target_lost: bool) -> Decision {
        let (platform, arm) = match self.phase {
            Phase::Search => (self.search_platform(now_ns), ArmMode::Hold),
            Phase::Lost => match self.turning {
                Some((t, _)) => (PlatformMode::Rotate(t.direction), ArmMode::Hold),
                None => (PlatformMode::Stopped, ArmMode::Hold),
            },
            Phase::Approach => (PlatformMode::Approach, ArmMode::Hold),
            Phase::Reach | Phase::Grip => (self.working_platform(), ArmMode::Track),
            Phase::Gripped => (PlatformMode::Stopped, ArmMode::Hold),
        };
        let fingers_phase = if self.phase == Phase::Lost {
            self.resume
        } else {
            self.phase
        };
        Decision {
            phase: self.phase,
            platform,
            arm,
            fingers_closed: Self::fingers_closed(fingers_phase),
            target_lost,
        }
    }

    fn enter(&mut self, phase: Phase, now_ns: u64) {
        match phase {
            Phase::Reach => self.on_target_since_ns = None,
            Phase::Grip if self.phase != Phase::Lost => self.closing_since_ns = Some(now_ns),
            _ => {}
        }
        if phase != Phase::Lost && phase != Phase::Search {
            self.turning = None;
        }
        self.phase = phase;
    }

    /// Whole search cycles (a full turn and the pause) turned since Search last began without
    /// a sighting; 0 outside Search.
    pub fn search_cycles(&self, now_ns: u64) -> u32 {
        match (self.phase, self.turning) {
            (Phase::Search, Some((t, None))) => {
                let cycle_ns = (self.search.full_turn() + self.search.pause()).as_nanos();
                let cycles = u128::from(now_ns.saturating_sub(t.since_ns)) / cycle_ns.max(1);
                u32::try_from(cycles).unwrap_or(u32::MAX)
            }
            _ => 0,
        }
    }

    /// When the target was last seen (its measurement instant, ns); `None`: never.
    pub fn last_seen_ns(&self) -> Option<u64> {
        self.last_seen.map(|o| o.measured_ns)
    }

    /// Where the target is predicted to be at `now_ns`, as a bearing (rad, positive left),
    /// from the latest sighting and its bearing rate; `None` before the first sighting.
    pub fn predicted_bearing_rad(&self, now_ns: u64) -> Option<f64> {
        let o = self.last_seen?;
        let dt_s = now_ns.saturating_sub(o.measured_ns) as f64 * 1e-9;
        let b = o.bearing_rad + o.bearing_rate_rad_s * dt_s;
        b.is_finite().then(|| b.sin().atan2(b.cos()))
    }

    /// The direction to turn: toward the predicted bearing, else the default.
    fn turn_direction(&self, now_ns: u64) -> TurnDirection {
        self.predicted_bearing_rad(now_ns)
            .and_then(TurnDirection::toward)
            .unwrap_or(self.search.default_direction())
    }

    /// Nothing seen at `now_ns`: what Search and Lost do.
    fn unseen(&mut self, now_ns: u64) {
        match self.phase {
            Phase::Search => {
                if self.turning.is_none() {
                    let direction = self.turn_direction(now_ns);
                    self.turning = Some((
                        Turning {
                            since_ns: now_ns,
                            direction,
                        },
                        None,
                    ));
                }
            }
            Phase::Lost => {
                // The fingers of a Grip keep closing open loop, vision or not: the grasp
                // completes while the target is out of sight; the platform does not move
                // under a closing gripper.
                if self.resume == Phase::Grip {
                    if self
                        .closing_since_ns
                        .is_some_and(|t| elapsed(now_ns, t, self.cfg.close_time()))
                    {
                        self.phase = Phase::Gripped;
                    }
                    return;
                }
                match self.turning {
                    None => {
                        // A dropout is not worth moving for: wait `lost_timeout` after the
                        // last sighting, then turn toward where the target went.
                        let last_ns = self.last_seen.map_or(0, |o| o.measured_ns);
                        if elapsed(now_ns, last_ns, self.cfg.lost_timeout()) {
                            let bearing = self.predicted_bearing_rad(now_ns).unwrap_or(0.0);
                            let direction = self.turn_direction(now_ns);
                            let turn_ns = (bearing.abs() / self.search.turn_rate_rad_s() * 1e9)
                                .min(self.search.full_turn().as_nanos() as f64)
                                as u64;
                            self.turning = Some((
                                Turning {
                                    since_ns: now_ns,
                                    direction,
                                },
                                Some(turn_ns),
                            ));
                        }
                    }
                    Some((t, Some(turn_ns))) if now_ns.saturating_sub(t.since_ns) >= turn_ns => {
                        // Turned as far as the prediction said: search on, the same way.
                        self.phase = Phase::Search;
                        self.resume = Phase::Search;
                        self.turning = Some((
                            Turning {
                                since_ns: now_ns,
                                direction: t.direction,
                            },
                            None,
                        ));
                    }
                    Some(_) => {}
                }
            }
            other => {
                self.resume = other;
                self.phase = Phase::Lost;
                self.turning = None;
                self.unseen(now_ns);
            }
        }
    }

    /// Advances the machine by one control tick.
    ///
    /// `obs` is `None` when there is no valid estimate (the latest one is invalid, or there has
    /// never been one); an observation older than `lost_timeout` counts as none. `stop_distance_mm`
    /// is the platform's `d_r` (the "reached" threshold of Table 7.2).
    pub fn step(
        &mut self,
        now_ns: u64,
        obs: Option<&Observation>,
        stop_distance_mm: f64,
    ) -> Decision {
        let obs = obs.filter(|o| self.fresh(now_ns, o));

        // Gripped is terminal: the target is in the fingers (and may be hidden by them).
        if self.phase == Phase::Gripped {
            return self.decision(now_ns, obs.is_none());
        }

        let Some(obs) = obs else {
            self.unseen(now_ns);
            return self.decision(now_ns, true);
        };
        self.last_seen = Some(*obs);

        if self.phase == Phase::Lost {
            let resume = self.resume;
            self.enter(resume, now_ns);
        }

        if self.phase == Phase::Search {
            self.enter(Phase::Approach, now_ns);
        }
        if self.phase == Phase::Reach && self.reach_lost(obs) {
            self.enter(Phase::Approach, now_ns);
        } else if self.phase == Phase::Approach && self.approach_done(obs, stop_distance_mm) {
            self.enter(Phase::Reach, now_ns);
        }
        // The dwell starts on the tick the wrist is on target, including the tick Reach began,
        // and restarts only once the wrist is clearly off it.
        if self.phase == Phase::Reach {
            let tol = self.cfg.grip_tolerance_mm();
            match obs.wrist_error_mm {
                Some(e) if e <= tol => {
                    let since = *self.on_target_since_ns.get_or_insert(now_ns);
                    if elapsed(now_ns, since, self.cfg.grip_dwell()) {
                        self.enter(Phase::Grip, now_ns);
                    }
                }
                Some(e) if e <= tol * Self::GRIP_RELEASE_FACTOR => {
                    if let Some(since) = self.on_target_since_ns
                        && elapsed(now_ns, since, self.cfg.grip_dwell())
                    {
                        self.enter(Phase::Grip, now_ns);
                    }
                }
                _ => self.on_target_since_ns = None,
            }
        }
        if self.phase == Phase::Grip
            && self
                .closing_since_ns
                .is_some_and(|t| elapsed(now_ns, t, self.cfg.close_time()))
        {
            self.enter(Phase::Gripped, now_ns);
        }
        self.decision(now_ns, false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const MS: u64 = 1_000_000;
    const D_R: f64 = 500.0;

    fn cfg(mode: SequencerMode) -> SequencerConfig {
        // tol 10 px, 15 mm, dwell 500 ms, closing 500 ms, lost 600 ms
        SequencerConfig::default()
            .with_mode(mode)
            .with_close_time(Duration::from_millis(500))
            .unwrap()
    }

    /// A target seen at `t_ms` with the given column error, distance and reach.
    fn seen(t_ms: u64, err_px: f64, d_mm: f64, in_ws: bool, wrist_mm: f64) -> Observation {
        Observation {
            measured_ns: t_ms * MS,
            column_error_px: Some(err_px),
            floor_distance_mm: d_mm,
            in_workspace: in_ws,
            wrist_error_mm: Some(wrist_mm),
            bearing_rad: -err_px / 726.0,
            bearing_rate_rad_s: 0.0,
        }
    }

    #[test]
    fn search_rotates_until_seen_then_approaches() {
        let mut s = Sequencer::new(&cfg(SequencerMode::Sequential), &SearchConfig::default());
        let d = s.step(0, None, D_R);
        assert_eq!(
            (d.phase, d.platform, d.arm),
            (
                Phase::Search,
                PlatformMode::Rotate(TurnDirection::Left),
                ArmMode::Hold
            )
        );
        assert!(d.target_lost && !d.fingers_closed);
        let d = s.step(60 * MS, Some(&seen(60, 100.0, 1500.0, false, 900.0)), D_R);
        assert_eq!(
            (d.phase, d.platform),
            (Phase::Approach, PlatformMode::Approach)
        );
        assert!(!d.target_lost);
    }

    #[test]
    fn approach_needs_orientation_distance_and_workspace_in_sequential_mode() {
        let mut s = Sequencer::new(&cfg(SequencerMode::Sequential), &SearchConfig::default());
        s.step(0, Some(&seen(0, 100.0, 1500.0, false, 900.0)), D_R);
        // Reached and in the workspace but not oriented.
        assert_eq!(
            s.step(60 * MS, Some(&seen(60, 12.0, 480.0, true, 5.0)), D_R)
                .phase,
            Phase::Approach
        );
        // Oriented and in the workspace but not reached.
        assert_eq!(
            s.step(120 * MS, Some(&seen(120, 3.0, 520.0, true, 5.0)), D_R)
                .phase,
            Phase::Approach
        );
        // Oriented and reached but out of the workspace.
        assert_eq!(
            s.step(180 * MS, Some(&seen(180, 3.0, 480.0, false, 5.0)), D_R)
                .phase,
            Phase::Approach
        );
        // All three.
        let d = s.step(240 * MS, Some(&seen(240, -3.0, 500.0, true, 5.0)), D_R);
        assert_eq!(
            (d.phase, d.platform, d.arm),
            (Phase::Reach, PlatformMode::Track, ArmMode::Track)
        );
    }

    #[test]
    fn reach_grip_gripped_with_dwell_timing() {
        let mut s = Sequencer::new(&cfg(SequencerMode::Sequential), &SearchConfig::default());
        s.step(0, Some(&seen(0, 0.0, 490.0, true, 200.0)), D_R);
        assert_eq!(s.phase(), Phase::Reach);
        // The arm moves: off target, then on target from t = 300 ms.
        assert_eq!(
            s.step(100 * MS, Some(&seen(100, 0.0, 490.0, true, 80.0)), D_R)
                .phase,
            Phase::Reach
        );
        let mut t = 300;
        while t < 800 {
            let d = s.step(t * MS, Some(&seen(t, 0.0, 490.0, true, 10.0)), D_R);
            assert_eq!(d.phase, Phase::Reach, "at {t} ms");
            assert!(!d.fingers_closed);
            t += 60;
        }
        // A wobble clearly out of tolerance restarts the dwell (one inside the hysteresis,
        // 15–20 mm, would not).
        s.step(800 * MS, Some(&seen(800, 0.0, 490.0, true, 21.0)), D_R);
        for t in [860, 1000, 1300] {
            assert_eq!(
                s.step(t * MS, Some(&seen(t, 0.0, 490.0, true, 14.0)), D_R)
                    .phase,
                Phase::Reach
            );
        }
        // 500 ms after 860 ms: grip.
        let d = s.step(1360 * MS, Some(&seen(1360, 0.0, 490.0, true, 14.0)), D_R);
        assert_eq!(
            (d.phase, d.arm, d.platform),
            (Phase::Grip, ArmMode::Track, PlatformMode::Track)
        );
        assert!(d.fingers_closed);
        assert_eq!(
            s.step(1800 * MS, Some(&seen(1800, 0.0, 490.0, true, 14.0)), D_R)
                .phase,
            Phase::Grip
        );
        let d = s.step(1860 * MS, Some(&seen(1860, 0.0, 490.0, true, 14.0)), D_R);
        assert_eq!(
            (d.phase, d.arm, d.platform),
            (Phase::Gripped, ArmMode::Hold, PlatformMode::Stopped)
        );
        assert!(d.fingers_closed);
        // Terminal, seen or not.
        assert_eq!(s.step(5000 * MS, None, D_R).phase, Phase::Gripped);
        assert_eq!(
            s.step(
                5060 * MS,
                Some(&seen(5060, 200.0, 900.0, false, 300.0)),
                D_R
            )
            .phase,
            Phase::Gripped
        );
    }

    #[test]
    fn invalid_estimate_loses_the_target_and_stops_everything_then_recovers() {
        let mut s = Sequencer::new(&cfg(SequencerMode::Sequential), &SearchConfig::default());
        s.step(0, Some(&seen(0, 50.0, 1200.0, false, 700.0)), D_R);
        assert_eq!(s.phase(), Phase::Approach);
        let d = s.step(60 * MS, None, D_R);
        assert_eq!(
            (d.phase, d.platform, d.arm),
            (Phase::Lost, PlatformMode::Stopped, ArmMode::Hold)
        );
        assert!(d.target_lost);
        assert_eq!(s.step(120 * MS, None, D_R).phase, Phase::Lost);
        // Seen again: back to Approach.
        let d = s.step(180 * MS, Some(&seen(180, 40.0, 1100.0, false, 600.0)), D_R);
        assert_eq!(
            (d.phase, d.platform),
            (Phase::Approach, PlatformMode::Approach)
        );
    }

    #[test]
    fn a_stale_estimate_times_out_into_lost() {
        let mut s = Sequencer::new(&cfg(SequencerMode::Sequential), &SearchConfig::default());
        let old = seen(0, 50.0, 1200.0, false, 700.0);
        // The same estimate offered tick after tick: fine until lost_timeout (600 ms).
        for t in [0, 60, 300, 599] {
            assert_eq!(
                s.step(t * MS, Some(&old), D_R).phase,
                Phase::Approach,
                "{t} ms"
            );
        }
        // Stale: lost, and as the last sighting is lost_timeout old, it turns toward it at once
        // (the target was 50 px right of the reference).
        let d = s.step(600 * MS, Some(&old), D_R);
        assert_eq!(
            (d.phase, d.platform),
            (Phase::Lost, PlatformMode::Rotate(TurnDirection::Right))
        );
    }

    #[test]
    fn lost_during_reach_resumes_reach_with_a_fresh_dwell() {
        let mut s = Sequencer::new(&cfg(SequencerMode::Sequential), &SearchConfig::default());
        s.step(0, Some(&seen(0, 0.0, 490.0, true, 5.0)), D_R);
        s.step(400 * MS, Some(&seen(400, 0.0, 490.0, true, 5.0)), D_R);
        let d = s.step(460 * MS, None, D_R);
        assert_eq!((d.phase, d.arm), (Phase::Lost, ArmMode::Hold));
        assert!(!d.fingers_closed);
        let d = s.step(520 * MS, Some(&seen(520, 0.0, 490.0, true, 5.0)), D_R);
        assert_eq!((d.phase, d.arm), (Phase::Reach, ArmMode::Track));
        // The dwell restarted at 520 ms, not at 0.
        assert_eq!(
            s.step(1000 * MS, Some(&seen(1000, 0.0, 490.0, true, 5.0)), D_R)
                .phase,
            Phase::Reach
        );
        assert_eq!(
            s.step(1020 * MS, Some(&seen(1020, 0.0, 490.0, true, 5.0)), D_R)
                .phase,
            Phase::Grip
        );
    }

    #[test]
    fn a_grip_completes_while_the_target_is_out_of_sight() {
        let mut s = Sequencer::new(&cfg(SequencerMode::Sequential), &SearchConfig::default());
        s.step(0, Some(&seen(0, 0.0, 490.0, true, 5.0)), D_R);
        assert_eq!(
            s.step(500 * MS, Some(&seen(500, 0.0, 490.0, true, 5.0)), D_R)
                .phase,
            Phase::Grip
        );
        let d = s.step(700 * MS, None, D_R);
        assert_eq!(d.phase, Phase::Lost);
        assert!(d.fingers_closed, "the fingers keep closing");
        assert_eq!(s.step(1000 * MS, None, D_R).phase, Phase::Gripped);
    }

    #[test]
    fn reach_returns_to_approach_when_the_target_leaves() {
        let mut s = Sequencer::new(&cfg(SequencerMode::Sequential), &SearchConfig::default());
        s.step(0, Some(&seen(0, 0.0, 490.0, true, 5.0)), D_R);
        assert_eq!(s.phase(), Phase::Reach);
        // Within the hysteresis (< 2 × 10 px): stays.
        assert_eq!(
            s.step(60 * MS, Some(&seen(60, 15.0, 490.0, true, 5.0)), D_R)
                .phase,
            Phase::Reach
        );
        assert_eq!(
            s.step(120 * MS, Some(&seen(120, 25.0, 490.0, true, 5.0)), D_R)
                .phase,
            Phase::Approach
        );
        s.step(180 * MS, Some(&seen(180, 0.0, 490.0, true, 5.0)), D_R);
        assert_eq!(s.phase(), Phase::Reach);
        assert_eq!(
            s.step(240 * MS, Some(&seen(240, 0.0, 700.0, false, 5.0)), D_R)
                .phase,
            Phase::Approach
        );
    }

    #[test]
    fn cooperative_mode_shares_once_in_the_workspace() {
        let mut s = Sequencer::new(&cfg(SequencerMode::Cooperative), &SearchConfig::default());
        s.step(0, Some(&seen(0, 80.0, 900.0, false, 400.0)), D_R);
        assert_eq!(s.phase(), Phase::Approach);
        // Reachable but beyond d_r: the arm would be at full stretch, keep approaching.
        assert_eq!(
            s.step(60 * MS, Some(&seen(60, 30.0, 540.0, true, 40.0)), D_R)
                .phase,
            Phase::Approach
        );
        // Reached, in the workspace and not oriented: cooperative Reach all the same.
        let d = s.step(120 * MS, Some(&seen(120, 30.0, 505.0, true, 40.0)), D_R);
        assert_eq!(
            (d.phase, d.platform, d.arm),
            (Phase::Reach, PlatformMode::Share, ArmMode::Track)
        );
        // Orientation and distance do not send it back; leaving the workspace does.
        assert_eq!(
            s.step(180 * MS, Some(&seen(180, 60.0, 540.0, true, 40.0)), D_R)
                .phase,
            Phase::Reach
        );
        assert_eq!(
            s.step(240 * MS, Some(&seen(240, 0.0, 800.0, false, 40.0)), D_R)
                .phase,
            Phase::Approach
        );
    }

    proptest! {
        /// Search turns a full turn, pauses, and again, from the first tick without a target,
        /// whatever the rate, the pause and the ticks.
        #[test]
        fn search_is_a_full_turn_then_a_pause(
            rate_deg_s in 5.0f64..60.0,
            pause_ms in 0u64..3000,
            right in any::<bool>(),
            start_ms in 0u64..10_000,
            ticks in prop::collection::vec(1u64..200, 1..200),
        ) {
            let dir = if right { TurnDirection::Right } else { TurnDirection::Left };
            let search = SearchConfig::default()
                .with_turn_rate_deg_s(rate_deg_s).unwrap()
                .with_pause(Duration::from_millis(pause_ms)).unwrap()
                .with_default_direction(dir);
            let mut s = Sequencer::new(&cfg(SequencerMode::Sequential), &search);
            let turn_ns = search.full_turn().as_nanos() as u64;
            let cycle_ns = turn_ns + pause_ms * MS;
            let mut t = start_ms * MS;
            for dt in std::iter::once(0).chain(ticks) {
                t += dt * MS * 10;
                let d = s.step(t, None, D_R);
                prop_assert_eq!(d.phase, Phase::Search);
                let into = (t - start_ms * MS) % cycle_ns;
                let expected = if into < turn_ns { PlatformMode::Rotate(dir) } else { PlatformMode::Stopped };
                prop_assert_eq!(d.platform, expected, "{} ns into the cycle", into);
            }
        }

        /// Lost in Approach or Reach: still for lost_timeout after the last sighting, then it
        /// turns toward the bearing the target was predicted at, as far as that bearing, and
        /// searches on the same way.
        #[test]
        fn lost_turns_toward_the_predicted_bearing_then_searches(
            bearing_deg in -170.0f64..170.0,
            rate_deg_s in -20.0f64..20.0,
            reach in any::<bool>(),
            default_right in any::<bool>(),
        ) {
            let default = if default_right { TurnDirection::Right } else { TurnDirection::Left };
            let search = SearchConfig::default().with_default_direction(default);
            let mut s = Sequencer::new(&cfg(SequencerMode::Sequential), &search);
            let mut o = if reach { seen(0, 0.0, 490.0, true, 200.0) } else { seen(0, 30.0, 1200.0, false, 500.0) };
            o.bearing_rad = bearing_deg.to_radians();
            o.bearing_rate_rad_s = rate_deg_s.to_radians();
            s.step(0, Some(&o), D_R);
            prop_assert_eq!(s.phase(), if reach { Phase::Reach } else { Phase::Approach });
            let mut t = 30;
            while t < 600 {
                let d = s.step(t * MS, None, D_R);
                prop_assert_eq!((d.phase, d.platform), (Phase::Lost, PlatformMode::Stopped));
                t += 30;
            }
            let predicted = (bearing_deg + rate_deg_s * 0.6).to_radians();
            let predicted = predicted.sin().atan2(predicted.cos());
            let dir = TurnDirection::toward(predicted).unwrap_or(default);
            let d = s.step(600 * MS, None, D_R);
            prop_assert_eq!((d.phase, d.platform), (Phase::Lost, PlatformMode::Rotate(dir)));
            let turn_ms = predicted.abs() / search.turn_rate_rad_s() * 1e3;
            let end = 600 + turn_ms.ceil() as u64 + 1;
            while t < end + 100 {
                let d = s.step(t * MS, None, D_R);
                prop_assert_eq!(d.platform, PlatformMode::Rotate(dir));
                if t > end {
                    prop_assert_eq!(d.phase, Phase::Search);
                } else if (t as f64) < 600.0 + turn_ms - 1.0 {
                    prop_assert_eq!(d.phase, Phase::Lost);
                }
                t += 20;
            }
        }
    }

    #[test]
    fn the_first_search_turns_the_default_way_and_a_later_one_toward_the_target() {
        let search = SearchConfig::default().with_default_direction(TurnDirection::Right);
        let mut s = Sequencer::new(&cfg(SequencerMode::Sequential), &search);
        assert_eq!(
            s.step(0, None, D_R).platform,
            PlatformMode::Rotate(TurnDirection::Right)
        );
        // Seen 30° to the left, then gone: after the loss it turns left.
        let mut o = seen(100, 0.0, 1500.0, false, 900.0);
        o.bearing_rad = 30f64.to_radians();
        assert_eq!(s.step(100 * MS, Some(&o), D_R).phase, Phase::Approach);
        let d = s.step(800 * MS, None, D_R);
        assert_eq!(d.platform, PlatformMode::Rotate(TurnDirection::Left));
        // 30° at 20°/s: 1.5 s later it searches, still turning left.
        let d = s.step(2400 * MS, None, D_R);
        assert_eq!(
            (d.phase, d.platform),
            (Phase::Search, PlatformMode::Rotate(TurnDirection::Left))
        );
    }

    #[test]
    fn a_wrist_inside_the_release_band_keeps_the_dwell() {
        let mut s = Sequencer::new(&cfg(SequencerMode::Sequential), &SearchConfig::default());
        s.step(0, Some(&seen(0, 0.0, 490.0, true, 10.0)), D_R);
        // 15–20 mm: neither starts nor restarts the dwell; it completes on time.
        for t in [100, 200, 300, 400] {
            assert_eq!(
                s.step(t * MS, Some(&seen(t, 0.0, 490.0, true, 19.0)), D_R)
                    .phase,
                Phase::Reach
            );
        }
        assert_eq!(
            s.step(500 * MS, Some(&seen(500, 0.0, 490.0, true, 19.0)), D_R)
                .phase,
            Phase::Grip
        );
        // A dwell does not start inside the band.
        let mut s = Sequencer::new(&cfg(SequencerMode::Sequential), &SearchConfig::default());
        for t in [0, 300, 600, 900] {
            assert_eq!(
                s.step(t * MS, Some(&seen(t, 0.0, 490.0, true, 19.0)), D_R)
                    .phase,
                Phase::Reach
            );
        }
    }
}
