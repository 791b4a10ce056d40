//! The numbers behind the page: outcome, time to grip, restarts and drops per process,
//! per-stage and end-to-end latency from the traces, vision and control periods, and the
//! robot geometry the truth is turned into the arm's frame with.

use std::collections::{BTreeMap, BTreeSet};

use momac_recording_schema::json::{StampsJson, WorldTruthJson, Xyz};
use momac_types::config::{self, Source};
use momac_types::geometry::{ArmGeometry, ArmMount, PotCalibration};
use momac_types::msg::{E2E_PER_COMMAND, E2E_PER_FRAME, EndToEnd, FirstOfFrame};

use super::load::Recording;

/// The robot geometry and the platform law's stopping distance: from the configuration the
/// recorder stored with the session, else the defaults (SPEC §1, Table 7.2).
#[derive(Debug, Clone)]
pub(crate) struct Geometry {
    /// Link lengths.
    pub arm: ArmGeometry,
    /// The arm base on the vehicle.
    pub mount: ArmMount,
    /// Potentiometer calibration of link 1 and 2.
    pub pots: [PotCalibration; 2],
    /// `d_r`, mm.
    pub stop_distance_mm: f64,
    /// Where the numbers came from, for the page.
    pub source: String,
}

impl Geometry {
    /// The session's geometry.
    pub fn of(rec: &Recording) -> Self {
        let robot_default = config::RobotConfig::default();
        let mut notes = Vec::new();
        let robot = match rec.config_file("robot.toml") {
            Some((path, text)) => match config::parse_robot(&Source::from_text(path, text)) {
                Ok(r) => {
                    notes.push(format!("robot geometry from the session's {path}"));
                    r
                }
                Err(e) => {
                    notes.push(format!(
                        "the session's {path} did not parse ({e}): defaults used"
                    ));
                    robot_default
                }
            },
            None => {
                notes.push("no robot.toml in the session: SPEC §1 default geometry".to_owned());
                robot_default
            }
        };
        let stop = match rec.config_file("controller.toml") {
            Some((path, text)) => match config::parse_controller(&Source::from_text(path, text)) {
                Ok(c) => Some(c.platform.stop_distance_mm()),
                Err(e) => {
                    notes.push(format!("the session's controller.toml does not load ({e})"));
                    None
                }
            },
            None => None,
        };
        if stop.is_none() {
            notes.push("d_r is Table 7.2's 500 mm".to_owned());
        }
        Self {
            arm: robot.arm(),
            mount: robot.mount(),
            pots: robot.pots(),
            stop_distance_mm: stop.unwrap_or(500.0),
            source: notes.join("; "),
        }
    }

    /// A world point seen from the arm base of the robot in `w`: `Fm` (x forward, y up,
    /// z right), mm.
    pub fn arm_from_world(&self, w: &WorldTruthJson, p: &Xyz) -> Xyz {
        let pose = &w.robot_pose;
        let (dx, dy) = (p.x - pose.x_mm, p.y - pose.y_mm);
        let (s, c) = pose.heading_rad.sin_cos();
        let (xv, yv) = (c * dx + s * dy, -s * dx + c * dy);
        Xyz {
            x: xv - self.mount.forward_mm,
            y: p.z - self.mount.height_mm,
            z: -yv,
        }
    }

    /// An arm-frame point on the floor, from the robot pose in `w`, mm (x, y of `F0`).
    pub fn world_from_arm(&self, w: &WorldTruthJson, p: &Xyz) -> (f64, f64) {
        let pose = &w.robot_pose;
        let (xv, yv) = (p.x + self.mount.forward_mm, -p.z);
        let (s, c) = pose.heading_rad.sin_cos();
        (pose.x_mm + c * xv - s * yv, pose.y_mm + s * xv + c * yv)
    }

    /// The wrist in the arm plane (x forward, y up) for two potentiometer readings, mm.
    pub fn wrist_from_counts(&self, link1: i16, link2: i16) -> (f64, f64) {
        let q = momac_types::geometry::JointAngles {
            theta1_rad: self.pots[0].angle_rad(f64::from(link1)),
            theta2_rad: self.pots[1].angle_rad(f64::from(link2)),
        };
        self.arm.forward(q)
    }
}

/// The platform's errors toward a target at `p` in `Fm` (SPEC §5): the floor distance `d_T`
/// (mm) and the bearing, degrees, positive to the left.
pub(crate) fn platform_error(p: &Xyz) -> (f64, f64) {
    (p.x.hypot(p.z), (-p.z).atan2(p.x).to_degrees())
}

/// One process's restarts and losses.
#[derive(Debug, Clone, Default)]
pub(crate) struct ProcessRow {
    /// Process name.
    pub name: String,
    /// The pids it ran under, in order of appearance.
    pub pids: Vec<u32>,
    /// Sum over its pids of the last `dropped` each reported.
    pub dropped: u64,
    /// Likewise `deadline_misses`.
    pub deadline_misses: u64,
    /// Likewise `errors`.
    pub errors: u64,
    /// CPU in its last stats message, percent of one core.
    pub cpu_percent: Option<f64>,
}

impl ProcessRow {
    /// Restarts: pids beyond the first.
    pub fn restarts(&self) -> u64 {
        self.pids.len().saturating_sub(1) as u64
    }
}

/// The run at a glance.
#[derive(Debug, Clone, Default)]
pub(crate) struct Summary {
    /// `success`, `failure`, or how it is unknown.
    pub outcome: String,
    /// Who announced it.
    pub outcome_by: Option<String>,
    /// Why, as one line (from the `run_done` heartbeat, else the session's `report.json`).
    pub reason: Option<String>,
    /// Seconds from the first message to the grip.
    pub time_to_grip_s: Option<f64>,
    /// What the grip time was read from.
    pub grip_source: &'static str,
    /// Per process, by name.
    pub processes: Vec<ProcessRow>,
    /// Per topic: (recorded, missed), from the last `/recorder/missed`.
    pub missed: BTreeMap<String, (u64, u64)>,
    /// Gripper to target at the end (truth), mm.
    pub final_gap_mm: Option<f64>,
}

impl Summary {
    /// Restarts over all processes.
    pub fn restarts(&self) -> u64 {
        self.processes.iter().map(ProcessRow::restarts).sum()
    }

    /// Drops over all processes.
    pub fn drops(&self) -> u64 {
        self.processes.iter().map(|p| p.dropped).sum()
    }

    /// Messages the recorder missed, all topics.
    pub fn missed_total(&self) -> u64 {
        self.missed.values().map(|m| m.1).sum()
    }

    /// The summary of `rec`.
    pub fn of(rec: &Recording) -> Self {
        let mut s = Summary::default();
        match rec
            .heartbeats
            .iter()
            .filter(|h| h.msg.run_done)
            .max_by_key(|h| h.log_ns)
        {
            Some(h) => {
                s.outcome = if h.msg.run_outcome.is_empty() {
                    "done (no outcome given)".to_owned()
                } else {
                    h.msg.run_outcome.clone()
                };
                s.outcome_by = Some(h.msg.process.clone());
                s.reason = Some(h.msg.run_reason_text.clone()).filter(|r| !r.is_empty());
            }
            None => s.outcome = "not announced (no run_done heartbeat)".to_owned(),
        }
        if let Some(w) = rec.world.iter().find(|w| w.msg.grasped) {
            s.time_to_grip_s = Some(rec.clock.of(w));
            s.grip_source = "world truth (grasped)";
        } else if let Some(c) = rec.commands.iter().find(|c| c.msg.phase == "gripped") {
            s.time_to_grip_s = Some(rec.clock.of(c));
            s.grip_source = "command phase gripped";
        }
        s.final_gap_mm = rec
            .world
            .last()
            .map(|w| distance(&w.msg.target_world_mm, &w.msg.gripper_world_mm));
        s.processes = processes(rec);
        if let Some(m) = rec.missed.iter().max_by_key(|m| m.log_ns) {
            for c in &m.msg.missed {
                s.missed.insert(c.topic.clone(), (c.recorded, c.missed));
            }
        }
        s
    }
}

fn processes(rec: &Recording) -> Vec<ProcessRow> {
    // Every (process, pid) in order of first appearance, from stats and heartbeats.
    let mut events: Vec<(u64, &str, u32)> = rec
        .stats
        .iter()
        .map(|m| (m.log_ns, m.msg.process.as_str(), m.msg.pid))
        .chain(
            rec.heartbeats
                .iter()
                .map(|m| (m.log_ns, m.msg.process.as_str(), m.msg.pid)),
        )
        .filter(|e| e.2 != 0)
        .collect();
    events.sort();
    let mut seen: BTreeSet<(&str, u32)> = BTreeSet::new();
    let mut rows: BTreeMap<&str, ProcessRow> = BTreeMap::new();
    for (_, name, pid) in events {
        if seen.insert((name, pid)) {
            rows.entry(name)
                .or_insert_with(|| ProcessRow {
                    name: name.to_owned(),
                    ..ProcessRow::default()
                })
                .pids
                .push(pid);
        }
    }
    // The counters are cumulative while a pid lives: each pid's largest, summed over pids.
    let mut last: BTreeMap<(&str, u32), (u64, u64, u64)> = BTreeMap::new();
    for m in &rec.stats {
        let e = last.entry((m.msg.process.as_str(), m.msg.pid)).or_default();
        e.0 = e.0.max(m.msg.dropped);
        e.1 = e.1.max(m.msg.deadline_misses);
        e.2 = e.2.max(m.msg.errors);
    }
    for ((name, _), (d, m, e)) in last {
        if let Some(row) = rows.get_mut(name) {
            row.dropped += d;
            row.deadline_misses += m;
            row.errors += e;
        }
    }
    for m in &rec.stats {
        if let Some(row) = rows.get_mut(m.msg.process.as_str()) {
            row.cpu_percent = Some(m.msg.cpu_percent).filter(|c| c.is_finite());
        }
    }
    rows.into_values().collect()
}

/// Euclidean distance, mm.
pub(crate) fn distance(a: &Xyz, b: &Xyz) -> f64 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2) + (a.z - b.z).powi(2)).sqrt()
}

/// Latency samples, ms, per stage and end to end (SPEC §8).
#[derive(Debug, Clone, Default)]
pub(crate) struct Latencies {
    /// (stage name, samples): segment, triangulate, control, bridge.
    pub stages: Vec<(&'static str, Vec<f64>)>,
    /// End to end per command ([`E2E_PER_COMMAND`]): capture → bridge, or capture → control
    /// without bridge stamps.
    pub e2e_per_command: Vec<f64>,
    /// End to end per frame ([`E2E_PER_FRAME`]), the same way.
    pub e2e_per_frame: Vec<f64>,
    /// The recording has bridge stamps (telemetry carries the acknowledged command's trace).
    pub bridge_stamped: bool,
}

impl Latencies {
    /// The label of `measure` on the page: launch's, and where it ends.
    pub fn e2e_label(&self, measure: EndToEnd) -> String {
        if self.bridge_stamped {
            format!("{} (capture → bridge)", measure.label)
        } else {
            format!("{} (capture → control)", measure.label)
        }
    }

    /// Both end-to-end measures, per command first, with their samples.
    pub fn end_to_end(&self) -> [(EndToEnd, &[f64]); 2] {
        [
            (E2E_PER_COMMAND, &self.e2e_per_command),
            (E2E_PER_FRAME, &self.e2e_per_frame),
        ]
    }

    /// Latencies of `rec`. The stages take one sample per frame: the first estimate, command
    /// and command on the wire derived from each frame (frames are told apart by their
    /// capture instant, which a restarted capture's repeated `frame_seq` does not do). End to
    /// end is both measures: every command seen (on the wire: each distinct trace telemetry
    /// carried; without bridge stamps: every command at control) and the first of each frame.
    pub fn of(rec: &Recording) -> Self {
        let ms = |from: u64, to: u64| -> Option<f64> {
            (from != 0 && to != 0 && to >= from).then(|| (to - from) as f64 * 1e-6)
        };
        let first_per_frame = |traces: &mut dyn Iterator<Item = StampsJson>,
                               key: fn(&StampsJson) -> u64| {
            let mut by: BTreeMap<u64, StampsJson> = BTreeMap::new();
            for s in traces {
                if s.capture_ns == 0 || key(&s) == 0 {
                    continue;
                }
                by.entry(s.capture_ns)
                    .and_modify(|o| {
                        if key(&s) < key(o) {
                            *o = s;
                        }
                    })
                    .or_insert(s);
            }
            by.into_values().collect::<Vec<_>>()
        };
        let est = first_per_frame(&mut rec.estimates.iter().map(|e| e.msg.trace.stamps), |s| {
            s.triangulate_ns
        });
        let cmd = first_per_frame(&mut rec.commands.iter().map(|c| c.msg.trace.stamps), |s| {
            s.control_ns
        });
        let wire = first_per_frame(&mut rec.telemetry.iter().map(|t| t.msg.trace.stamps), |s| {
            s.bridge_ns
        });
        let seg: Vec<f64> = est
            .iter()
            .filter_map(|s| ms(s.capture_ns, s.segment_ns))
            .collect();
        let tri: Vec<f64> = est
            .iter()
            .filter_map(|s| ms(s.segment_ns, s.triangulate_ns))
            .collect();
        let ctl: Vec<f64> = cmd
            .iter()
            .filter_map(|s| ms(s.triangulate_ns, s.control_ns))
            .collect();
        let brg: Vec<f64> = wire
            .iter()
            .filter_map(|s| ms(s.control_ns, s.bridge_ns))
            .collect();
        let bridge_stamped = !wire.is_empty();
        let (e2e_per_command, e2e_per_frame) = if bridge_stamped {
            end_to_end(rec.telemetry.iter().map(|t| t.msg.trace.stamps), |s| {
                s.bridge_ns
            })
        } else {
            end_to_end(rec.commands.iter().map(|c| c.msg.trace.stamps), |s| {
                s.control_ns
            })
        };
        Self {
            stages: vec![
                ("segment (capture → segment)", seg),
                ("triangulate (segment → triangulate)", tri),
                ("control (triangulate → control)", ctl),
                ("bridge (control → bridge)", brg),
            ],
            e2e_per_command,
            e2e_per_frame,
            bridge_stamped,
        }
    }
}

/// The two end-to-end measures, ms, of the commands whose traces are `traces` (repeats of one
/// command — telemetry carries the last acknowledged command's trace until the next — are one
/// command), capture → `end`: every command, and the first of each frame in the order `end`
/// stamped them ([`FirstOfFrame`], the rule the bridge counts by).
pub(crate) fn end_to_end(
    traces: impl Iterator<Item = StampsJson>,
    end: fn(&StampsJson) -> u64,
) -> (Vec<f64>, Vec<f64>) {
    let commands: BTreeSet<(u64, u64, u64)> = traces
        .filter(|s| s.capture_ns != 0 && end(s) >= s.capture_ns)
        .map(|s| (end(&s), s.capture_ns, s.control_ns))
        .collect();
    let mut frames = FirstOfFrame::default();
    let (mut per_command, mut per_frame) = (Vec::new(), Vec::new());
    for (end_ns, capture_ns, _) in commands {
        let ms = (end_ns - capture_ns) as f64 * 1e-6;
        per_command.push(ms);
        if frames.is_first(capture_ns) {
            per_frame.push(ms);
        }
    }
    (per_command, per_frame)
}

/// Periods, ms: vision from consecutive estimates' capture stamps, control from consecutive
/// commands' control stamps.
pub(crate) fn periods_ms(rec: &Recording) -> (Vec<f64>, Vec<f64>) {
    fn diffs(mut stamps: Vec<u64>) -> Vec<f64> {
        stamps.retain(|&s| s != 0);
        stamps.sort_unstable();
        stamps.dedup();
        stamps
            .windows(2)
            .map(|w| (w[1] - w[0]) as f64 * 1e-6)
            .collect()
    }
    (
        diffs(
            rec.estimates
                .iter()
                .map(|e| e.msg.trace.stamps.capture_ns)
                .collect(),
        ),
        diffs(
            rec.commands
                .iter()
                .map(|c| c.msg.trace.stamps.control_ns)
                .collect(),
        ),
    )
}

/// The `q` quantile (0..=1) by nearest rank; `None` for no samples.
pub(crate) fn quantile(samples: &[f64], q: f64) -> Option<f64> {
    let mut v: Vec<f64> = samples.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let rank = (q.clamp(0.0, 1.0) * v.len() as f64).ceil() as usize;
    Some(v[rank.clamp(1, v.len()) - 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), Some(50.0));
        assert_eq!(quantile(&v, 0.99), Some(99.0));
        assert_eq!(quantile(&v, 1.0), Some(100.0));
        assert_eq!(quantile(&v, 0.0), Some(1.0));
        assert_eq!(quantile(&[], 0.5), None);
    }

    fn stamps(capture_ns: u64, control_ns: u64, bridge_ns: u64) -> StampsJson {
        StampsJson {
            capture_ns,
            control_ns,
            bridge_ns,
            ..StampsJson::default()
        }
    }

    #[test]
    fn a_reissued_command_counts_only_per_command() {
        let ms = 1_000_000;
        // Telemetry order: frame at 0 ms answered at 10 ms (seen twice), re-issued at 30 ms,
        // a frame at 33 ms at 40 ms, an unstamped command.
        let telemetry = [
            stamps(1, 9 * ms, 10 * ms),
            stamps(1, 9 * ms, 10 * ms),
            stamps(1, 29 * ms, 30 * ms),
            stamps(33 * ms, 39 * ms, 40 * ms),
            stamps(0, 45 * ms, 46 * ms),
        ];
        let (per_command, per_frame) = end_to_end(telemetry.into_iter(), |s| s.bridge_ns);
        let round = |v: &[f64]| v.iter().map(|x| x.round() as u64).collect::<Vec<_>>();
        assert_eq!(round(&per_command), [10, 30, 7]);
        assert_eq!(round(&per_frame), [10, 7]);
        assert!(per_frame.len() <= per_command.len());
    }

    #[test]
    fn arm_and_world_frames_are_inverse() {
        let g = Geometry {
            arm: ArmGeometry::THESIS_ASSUMED,
            mount: ArmMount::THESIS_ASSUMED,
            pots: [PotCalibration::THESIS_LINK1, PotCalibration::THESIS_LINK2],
            stop_distance_mm: 500.0,
            source: String::new(),
        };
        let mut w = WorldTruthJson::default();
        w.robot_pose.x_mm = 100.0;
        w.robot_pose.y_mm = -40.0;
        w.robot_pose.heading_rad = 0.7;
        let p = Xyz {
            x: 900.0,
            y: 300.0,
            z: 150.0,
        };
        let a = g.arm_from_world(&w, &p);
        let (x, y) = g.world_from_arm(&w, &a);
        assert!((x - p.x).abs() < 1e-9 && (y - p.y).abs() < 1e-9);
        assert!(
            (a.y + 100.0).abs() < 1e-9,
            "150 mm high is 100 mm below the base"
        );
        // Straight ahead of the base: bearing 0, d_T the distance ahead.
        w.robot_pose = Default::default();
        let (d, b) = platform_error(&g.arm_from_world(
            &w,
            &Xyz {
                x: 650.0,
                y: 0.0,
                z: 150.0,
            },
        ));
        assert!((d - 500.0).abs() < 1e-9 && b.abs() < 1e-9);
        // To the left (+y in F0 with heading 0) is a positive bearing.
        let (_, b) = platform_error(&g.arm_from_world(
            &w,
            &Xyz {
                x: 650.0,
                y: 100.0,
                z: 150.0,
            },
        ));
        assert!(b > 0.0);
    }
}
