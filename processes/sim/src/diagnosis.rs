//! Why a simulated run ended as it did. The simulator knows the world (where the LED is, how
//! big, whether the fingers closed on it); what the pipeline saw of it — segment's blobs,
//! triangulate's estimates, control's phase — comes from the messages `sim` reads beside its
//! physics. [`Diagnosis`] is fed both and, when the run ends, names the reason once:
//! `never_seen` (with what segment found against `min_area_px`), `grip_missed`, `lost` for so
//! many seconds, or plainly `time_limit`; `gripped` on success.
//!
//! Pure: time is a parameter (monotonic ns, the clock the messages are stamped with), so the
//! rules are unit-tested on made-up sequences without processes or shared memory.
//!
//! ```
//! use momac_sim::diagnosis::{Diagnosis, Scene};
//! use momac_types::msg::{BlobPair, OutcomeReason};
//!
//! let mut d = Diagnosis::new(0);
//! let mut pair = BlobPair::default();
//! pair.left.m00 = 5.0; // a few bright pixels, below min_area_px: not seen
//! d.observe_blobs(&pair);
//! let scene = Scene { led_radius_mm: 3.0, range_mm: 2700.0, gripper_distance_mm: 2500.0, min_area_px: 12, time_limit_s: 60.0 };
//! let reason = d.at_time_limit(60_000_000_000, &scene);
//! assert_eq!(reason.code(), Some(OutcomeReason::NeverSeen));
//! assert!(reason.to_string().contains("min_area_px = 12"), "{reason}");
//! ```

use std::fmt::Write as _;
use std::time::Duration;

use momac_types::msg::estimate::flags as estimate_flags;
use momac_types::msg::{
    ActuatorCommand, BlobPair, OutcomeReason, Phase, RunReason, TargetEstimate,
};

/// A target out of sight this long at the end was lost, not merely between two frames: well
/// above any frame period and a dropped frame or two, well below a time limit.
pub const LOST_AFTER: Duration = Duration::from_secs(1);

/// The world as it was when the run ended: what a reason is worded with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scene {
    /// The LED's radius, mm.
    pub led_radius_mm: f64,
    /// The LED's horizontal distance from the robot's mid-axle point, mm.
    pub range_mm: f64,
    /// The LED's distance from the gripping point, mm.
    pub gripper_distance_mm: f64,
    /// segment's `min_area_px`: fewer bright pixels are "not seen".
    pub min_area_px: u32,
    /// The scenario's time limit, s.
    pub time_limit_s: f64,
}

/// What the pipeline saw during a run, reduced to what a reason needs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Diagnosis {
    start_ns: u64,
    pairs: u64,
    /// Most bright pixels one blob had, left and right (seen or not).
    largest_px: [f64; 2],
    /// Pairs in which each camera saw the target.
    seen_frames: [u64; 2],
    /// Pairs in which both did.
    both_frames: u64,
    estimates: u64,
    valid: u64,
    no_solution: u64,
    last_valid_ns: Option<u64>,
    phase: Option<Phase>,
    grip_entries: u32,
    misses: u32,
}

impl Diagnosis {
    /// Nothing seen yet; the run started at `start_ns`.
    pub fn new(start_ns: u64) -> Self {
        Self {
            start_ns,
            ..Self::default()
        }
    }

    /// A blob pair segment published.
    pub fn observe_blobs(&mut self, pair: &BlobPair) {
        self.pairs += 1;
        for (i, blob) in [&pair.left, &pair.right].into_iter().enumerate() {
            if blob.m00.is_finite() {
                self.largest_px[i] = self.largest_px[i].max(blob.m00);
            }
            if blob.is_seen() {
                self.seen_frames[i] += 1;
            }
        }
        if pair.left.is_seen() && pair.right.is_seen() {
            self.both_frames += 1;
        }
    }

    /// An estimate triangulate published, read at `now_ns`.
    pub fn observe_estimate(&mut self, estimate: &TargetEstimate, now_ns: u64) {
        self.estimates += 1;
        if estimate.flags & estimate_flags::VALID != 0 {
            self.valid += 1;
            self.last_valid_ns = Some(self.last_valid_ns.map_or(now_ns, |t| t.max(now_ns)));
        } else if estimate.flags & estimate_flags::NO_SOLUTION != 0 {
            self.no_solution += 1;
        }
    }

    /// A command control published (its phase; an unknown code is ignored).
    pub fn observe_command(&mut self, command: &ActuatorCommand) {
        let Some(phase) = Phase::from_code(command.phase) else {
            return;
        };
        if phase == Phase::Grip && self.phase != Some(Phase::Grip) {
            self.grip_entries += 1;
        }
        self.phase = Some(phase);
    }

    /// The fingers closed on nothing.
    pub fn observe_miss(&mut self) {
        self.misses += 1;
    }

    /// How many times the fingers closed on nothing.
    pub fn misses(&self) -> u32 {
        self.misses
    }

    /// The reason of a grip held at sim time `time_s`.
    pub fn gripped(&self, time_s: f64) -> RunReason {
        let mut detail = String::new();
        if self.misses > 0 {
            let _ = write!(detail, "after {} missed grip(s)", self.misses);
        }
        RunReason::gripped(time_s).with_detail(&detail)
    }

    /// The reason the time limit passed at `now_ns` without a grip: never seen, then a grip
    /// that missed, then lost for longer than [`LOST_AFTER`], else the time limit itself.
    pub fn at_time_limit(&self, now_ns: u64, scene: &Scene) -> RunReason {
        let led = format!(
            "LED r {:.0} mm at {:.1} m",
            scene.led_radius_mm,
            scene.range_mm / 1e3
        );
        if self.valid == 0 {
            let detail = if self.pairs == 0 {
                format!("{led}: segment published no blob pair: no frame reached it")
            } else if self.seen_frames == [0, 0] {
                format!(
                    "{led}: segment found no blob ≥ min_area_px = {} in any frame (largest {:.0} px)",
                    scene.min_area_px,
                    self.largest_px[0].max(self.largest_px[1])
                )
            } else if self.both_frames == 0 {
                let (side, n) = if self.seen_frames[0] > 0 {
                    ("left", self.seen_frames[0])
                } else {
                    ("right", self.seen_frames[1])
                };
                format!("{led}: only the {side} camera saw it ({n} frames)")
            } else if self.estimates == 0 {
                format!(
                    "{led}: both cameras saw it in {} frames; triangulate published nothing",
                    self.both_frames
                )
            } else {
                format!(
                    "{led}: both cameras saw it in {} frames, no triangulation ({} without a solution)",
                    self.both_frames, self.no_solution
                )
            };
            return RunReason::new(OutcomeReason::NeverSeen).with_detail(&detail);
        }
        if self.misses > 0 {
            return RunReason::grip_missed(self.misses).with_detail(&format!(
                "target {:.0} mm from the gripping point at {:.0} s",
                scene.gripper_distance_mm, scene.time_limit_s
            ));
        }
        let last = self.last_valid_ns.unwrap_or(self.start_ns);
        let unseen_ns = now_ns.saturating_sub(last);
        if Duration::from_nanos(unseen_ns) > LOST_AFTER {
            return RunReason::lost(unseen_ns as f64 / 1e9).with_detail(&format!(
                "last seen {:.1} s into the run; {led} at the end",
                last.saturating_sub(self.start_ns) as f64 / 1e9
            ));
        }
        let phase = self.phase.map_or("no command".to_string(), |p| {
            format!("{p:?}").to_lowercase()
        });
        RunReason::new(OutcomeReason::TimeLimit).with_detail(&format!(
            "{:.0} s; control in {phase}, target {:.0} mm from the gripping point",
            scene.time_limit_s, scene.gripper_distance_mm
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::msg::REASON_DETAIL_BYTES;
    use proptest::prelude::*;

    const MS: u64 = 1_000_000;

    fn scene(min_area_px: u32) -> Scene {
        Scene {
            led_radius_mm: 3.0,
            range_mm: 2700.0,
            gripper_distance_mm: 2400.0,
            min_area_px,
            time_limit_s: 30.0,
        }
    }

    /// One thing that happens during a made-up run.
    #[derive(Debug, Clone)]
    enum Step {
        Blobs {
            left_px: f64,
            right_px: f64,
            left: bool,
            right: bool,
        },
        Estimate {
            valid: bool,
            no_solution: bool,
        },
        Phase(u8),
        Miss,
        Wait {
            ms: u64,
        },
    }

    fn step() -> impl Strategy<Value = Step> {
        prop_oneof![
            (0.0..400.0f64, 0.0..400.0f64, any::<bool>(), any::<bool>()).prop_map(
                |(left_px, right_px, left, right)| Step::Blobs {
                    left_px,
                    right_px,
                    left,
                    right
                }
            ),
            (any::<bool>(), any::<bool>())
                .prop_map(|(valid, no_solution)| Step::Estimate { valid, no_solution }),
            (0u8..8).prop_map(Step::Phase),
            Just(Step::Miss),
            (0u64..3000).prop_map(|ms| Step::Wait { ms }),
        ]
    }

    /// Plays `steps` from t = 0; returns the diagnosis, the end time and the facts an
    /// independent reading of the same steps gives.
    fn play(steps: &[Step]) -> (Diagnosis, u64, u64, u32, Option<u64>, bool) {
        let mut d = Diagnosis::new(0);
        let (mut now, mut valid, mut misses, mut last, mut any_seen) = (0, 0, 0, None, false);
        for s in steps {
            match *s {
                Step::Blobs {
                    left_px,
                    right_px,
                    left,
                    right,
                } => {
                    let mut p = BlobPair::default();
                    p.left.m00 = left_px;
                    p.right.m00 = right_px;
                    p.left.seen = left as u8;
                    p.right.seen = right as u8;
                    any_seen |= left || right;
                    d.observe_blobs(&p);
                }
                Step::Estimate {
                    valid: v,
                    no_solution,
                } => {
                    let mut e = TargetEstimate::default();
                    if v {
                        e.flags |= estimate_flags::VALID;
                        valid += 1;
                        last = Some(now);
                    }
                    if no_solution {
                        e.flags |= estimate_flags::NO_SOLUTION;
                    }
                    d.observe_estimate(&e, now);
                }
                Step::Phase(p) => {
                    let c = ActuatorCommand {
                        phase: p,
                        ..ActuatorCommand::default()
                    };
                    d.observe_command(&c);
                }
                Step::Miss => {
                    misses += 1;
                    d.observe_miss();
                }
                Step::Wait { ms } => now += ms * MS,
            }
        }
        let _ = any_seen;
        (d, now, valid, misses, last, any_seen)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        /// Exactly one reason, chosen in order: never seen, missed, lost, time limit; its
        /// figures are the run's own.
        #[test]
        fn one_reason_in_order_with_the_runs_figures(
            steps in prop::collection::vec(step(), 0..60),
            tail_ms in 0u64..5000,
            min_area in 1u32..200,
        ) {
            let (d, now, valid, misses, last, _) = play(&steps);
            let end = now + tail_ms * MS;
            let r = d.at_time_limit(end, &scene(min_area));
            let line = r.to_string();
            prop_assert!(r.detail().len() <= REASON_DETAIL_BYTES);
            prop_assert!(!r.detail().is_empty(), "{line}");
            let want = if valid == 0 {
                OutcomeReason::NeverSeen
            } else if misses > 0 {
                OutcomeReason::GripMissed
            } else if end - last.unwrap() > LOST_AFTER.as_nanos() as u64 {
                OutcomeReason::Lost
            } else {
                OutcomeReason::TimeLimit
            };
            prop_assert_eq!(r.code(), Some(want), "{}", line);
            match want {
                OutcomeReason::GripMissed => prop_assert_eq!(r.count, misses),
                OutcomeReason::Lost => {
                    let ms = (end - last.unwrap()) / MS;
                    prop_assert!(r.duration_ms as u64 == ms, "{} vs {}", r.duration_ms, ms);
                }
                _ => {}
            }
        }

        /// A run in which segment never had min_area_px bright pixels in one blob says so,
        /// with the threshold and the largest blob it found.
        #[test]
        fn too_few_pixels_is_named_with_the_threshold(
            areas in prop::collection::vec((0.0..50.0f64, 0.0..50.0f64), 1..40),
            min_area in 51u32..500,
        ) {
            let mut d = Diagnosis::new(0);
            let mut largest: f64 = 0.0;
            for (l, r) in &areas {
                let mut p = BlobPair::default();
                p.left.m00 = *l;
                p.right.m00 = *r;
                largest = largest.max(*l).max(*r);
                d.observe_blobs(&p);
            }
            let r = d.at_time_limit(30_000 * MS, &scene(min_area));
            prop_assert_eq!(r.code(), Some(OutcomeReason::NeverSeen));
            let want_threshold = format!("min_area_px = {min_area}");
            let want_largest = format!("largest {largest:.0} px");
            prop_assert!(r.detail().contains(&want_threshold), "{}", r);
            prop_assert!(r.detail().contains(&want_largest), "{}", r);
        }
    }

    #[test]
    fn one_camera_and_no_solution_are_told_apart() {
        let mut d = Diagnosis::new(0);
        let mut p = BlobPair::default();
        p.right.seen = 1;
        p.right.m00 = 40.0;
        d.observe_blobs(&p);
        let r = d.at_time_limit(10 * MS, &scene(12));
        assert!(r.detail().contains("only the right camera"), "{r}");
        p.left.seen = 1;
        d.observe_blobs(&p);
        let e = TargetEstimate {
            flags: estimate_flags::NO_SOLUTION,
            ..TargetEstimate::default()
        };
        d.observe_estimate(&e, 5 * MS);
        let r = d.at_time_limit(10 * MS, &scene(12));
        assert!(r.detail().contains("1 without a solution"), "{r}");
    }

    #[test]
    fn grip_entries_count_transitions_and_a_grip_names_earlier_misses() {
        let mut d = Diagnosis::new(0);
        for p in [
            Phase::Reach,
            Phase::Grip,
            Phase::Grip,
            Phase::Reach,
            Phase::Grip,
        ] {
            d.observe_command(&ActuatorCommand {
                phase: p.code(),
                ..ActuatorCommand::default()
            });
        }
        assert_eq!(d.grip_entries, 2);
        d.observe_miss();
        let r = d.gripped(12.5);
        assert_eq!(r.code(), Some(OutcomeReason::Gripped));
        assert_eq!(r.duration_ms, 12_500);
        assert!(r.to_string().contains("after 1 missed grip"), "{r}");
    }
}
