//! `momac report` on synthetic recordings written with the `mcap` crate: a simulated robot
//! drives to a target, reaches and grips it (~10 s; commands every 60 ms, estimates every
//! 180 ms, telemetry every 20 ms, one process restarted), then the same run without world
//! truth or bridge stamps (a real robot), and a session that holds only process stats.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use momac_offline::report::{ReportSummary, default_output, write_report};
use momac_recording_schema::json::{
    self, ActuatorCommandJson, HeartbeatJson, MissedJson, ProcessStatsJson, RobotTelemetryJson,
    TargetEstimateJson, WorldTruthJson,
};
use momac_recording_schema::topics::{self, Topic};
use momac_types::geometry::{ArmGeometry, PotCalibration};
use momac_types::msg::{
    self, ActuatorCommand, Heartbeat, Phase, ProcessName, ProcessStats, RobotTelemetry, RunOutcome,
    RunReason, Stage, TargetEstimate, Trace, WorldTruth,
};

/// Monotonic time of the first sample, ns.
const M0: u64 = 1_000_000_000_000;
/// Epoch time of the first sample, ns.
const E0: u64 = 1_700_000_000_000_000_000;
/// Publisher → recorder delay, ns.
const DELAY_NS: u64 = 300_000;
const MS: u64 = 1_000_000;
const RUN_NS: u64 = 10_000 * MS;
/// Arm base ahead of the axle and above the floor (SPEC §1 defaults), mm.
const FORWARD_MM: f64 = 150.0;
const HEIGHT_MM: f64 = 250.0;
const TARGET: [f64; 3] = [1600.0, 500.0, 150.0];
const STOP_MM: f64 = 500.0;

/// What the synthetic session holds.
#[derive(Clone, Copy)]
struct Options {
    world: bool,
    bridge_stamps: bool,
}

/// One recorded message.
struct Rec {
    log_ns: u64,
    topic: Topic,
    seq: u32,
    data: Vec<u8>,
}

#[derive(Default)]
struct Out {
    msgs: Vec<Rec>,
    /// Monotonic instant the simulated gripper first held the target.
    grip_ns: Option<u64>,
}

impl Out {
    fn push<T: serde::Serialize>(&mut self, topic: Topic, mono_ns: u64, mirror: &T) {
        self.msgs.push(Rec {
            log_ns: E0 + (mono_ns - M0) + DELAY_NS,
            topic,
            seq: self.msgs.len() as u32,
            data: json::to_bytes(mirror),
        });
    }
}

/// Small deterministic jitter in ±`amp_ns`.
fn jitter(k: u64, amp_ns: u64) -> u64 {
    let h = k
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407)
        >> 33;
    h % (2 * amp_ns + 1)
}

/// A target in the arm frame of a robot at `pose`: (x forward, y up, z right), mm.
fn arm_from_world(pose: [f64; 3], p: [f64; 3]) -> [f64; 3] {
    let (dx, dy) = (p[0] - pose[0], p[1] - pose[1]);
    let (s, c) = pose[2].sin_cos();
    let (xv, yv) = (c * dx + s * dy, -s * dx + c * dy);
    [xv - FORWARD_MM, p[2] - HEIGHT_MM, -yv]
}

fn world_from_arm(pose: [f64; 3], p: [f64; 3]) -> [f64; 3] {
    let (xv, yv) = (p[0] + FORWARD_MM, -p[2]);
    let (s, c) = pose[2].sin_cos();
    [
        pose[0] + c * xv - s * yv,
        pose[1] + s * xv + c * yv,
        p[1] + HEIGHT_MM,
    ]
}

/// The simulated run: a unicycle that turns toward the target and drives until it is
/// `STOP_MM` from the arm base, then the gripper moves to the target in 2 s and holds it.
fn simulate(opt: Options) -> Out {
    let mut out = Out::default();
    let mut pose = [0.0, 0.0, -0.3];
    let stow_arm = [200.0, 0.0, 0.0];
    let mut reach_from: Option<u64> = None;
    let mut phase = Phase::Approach;
    let mut estimates: Vec<Trace> = Vec::new();
    let mut last_command: Option<Trace> = None;
    let mut cmd_seq = 0u32;
    let mut next_frame = M0 + 5 * MS;
    let mut next_cmd = M0 + 2 * MS;
    let mut frame_seq = 0u64;

    let mut ref_link = [0.9f64, -1.4f64];
    let mut meas_link = [0.9f64, -1.4f64];
    let mut meas_wheel = [0.0f64, 0.0f64];
    let dt_ns = 20 * MS;
    let mut t = M0;
    while t <= M0 + RUN_NS {
        // Platform and arm.
        let p_arm = arm_from_world(pose, TARGET);
        let d_t = p_arm[0].hypot(p_arm[2]);
        let bearing = (-p_arm[2]).atan2(p_arm[0]);
        if phase == Phase::Approach && d_t <= STOP_MM {
            phase = Phase::Reach;
            reach_from = Some(t);
        }
        let (v_mm_s, w_rad_s) = if phase == Phase::Approach {
            (200.0, 1.5 * bearing)
        } else {
            (0.0, 0.0)
        };
        let s = reach_from.map_or(0.0, |r| ((t - r) as f64 * 1e-9 / 2.0).min(1.0));
        let grip_arm = [
            stow_arm[0] + s * (p_arm[0] - stow_arm[0]),
            stow_arm[1] + s * (p_arm[1] - stow_arm[1]),
            stow_arm[2] + s * (p_arm[2] - stow_arm[2]),
        ];
        let grasped = s >= 1.0;
        if grasped && out.grip_ns.is_none() {
            out.grip_ns = Some(t);
            phase = Phase::Gripped;
        } else if s > 0.9 && phase == Phase::Reach {
            phase = Phase::Grip;
        }
        // The joints that put the wrist at the gripper's point of the arm plane.
        if let Ok(q) = ArmGeometry::THESIS_ASSUMED.inverse(grip_arm[0], grip_arm[1]) {
            ref_link = [q.theta1_rad, q.theta2_rad];
        }
        for k in 0..2 {
            meas_link[k] += 0.3 * (ref_link[k] - meas_link[k]);
        }
        let rim = [v_mm_s - w_rad_s * 160.0, v_mm_s + w_rad_s * 160.0];
        for k in 0..2 {
            meas_wheel[k] += 0.4 * (rim[k] / 50.0 - meas_wheel[k]);
        }
        if opt.world {
            let mut w = WorldTruth {
                sim_time_ns: t - M0,
                stamp_ns: t,
                robot_pose: pose,
                wheel_rad_s: meas_wheel,
                joint_rad: meas_link,
                gripper_world_mm: world_from_arm(pose, grip_arm),
                target_world_mm: TARGET,
                target_radius_mm: 20.0,
                grasped: u8::from(grasped),
                ..WorldTruth::default()
            };
            w.trace.publish_seq = (t - M0).div_ceil(dt_ns) as u32 + 1;
            out.push(topics::WORLD, t, &WorldTruthJson::from(&w));
        }

        // Vision: a frame every 180 ms, its estimate 12 ms later.
        while next_frame <= t {
            frame_seq += 1;
            let capture = next_frame;
            let mut trace = Trace::for_frame(frame_seq, capture);
            trace.stamp(Stage::Segment, capture + 8 * MS);
            trace.stamp(Stage::Triangulate, capture + 12 * MS);
            trace.publisher_pid = 300;
            let e = TargetEstimate {
                trace,
                flags: msg::estimate::flags::VALID
                    | msg::estimate::flags::SEEN_LEFT
                    | msg::estimate::flags::SEEN_RIGHT,
                point_arm_mm: p_arm,
                ..TargetEstimate::default()
            };
            out.push(
                topics::ESTIMATE,
                capture + 12 * MS,
                &TargetEstimateJson::from(&e),
            );
            estimates.push(trace);
            next_frame += 180 * MS - 3 * MS + jitter(frame_seq, 3 * MS);
        }
        // Control: every 60 ms, from the latest estimate.
        while next_cmd <= t {
            cmd_seq += 1;
            // The latest estimate published by now.
            let mut trace = estimates
                .iter()
                .rev()
                .find(|e| e.at(Stage::Triangulate).is_some_and(|tri| tri <= next_cmd))
                .copied()
                .unwrap_or_default();
            trace.stamp(Stage::Control, next_cmd);
            trace.publisher_pid = 400;
            let pot = [PotCalibration::THESIS_LINK1, PotCalibration::THESIS_LINK2];
            let c = ActuatorCommand {
                trace,
                sequence: cmd_seq,
                wheel_rim_mm_s: rim,
                joint_ref_counts: [
                    pot[0].counts(ref_link[0]).unwrap_or(512),
                    pot[1].counts(ref_link[1]).unwrap_or(512),
                ],
                phase: phase.code(),
                ..ActuatorCommand::default()
            };
            out.push(topics::COMMAND, next_cmd, &ActuatorCommandJson::from(&c));
            let mut wire = trace;
            if opt.bridge_stamps {
                wire.stamp(Stage::Bridge, next_cmd + 2 * MS);
            }
            last_command = Some(wire);
            next_cmd += 60 * MS - MS + jitter(u64::from(cmd_seq) + 7, MS);
        }
        // Telemetry every 20 ms, carrying the last command's trace.
        let mut tm = RobotTelemetry {
            trace: last_command.unwrap_or_default(),
            received_ns: t,
            ..RobotTelemetry::default()
        };
        let emf = |rad_s: f64| (rad_s * 61.44).round() as i16;
        let pots = [PotCalibration::THESIS_LINK1, PotCalibration::THESIS_LINK2];
        for k in 0..2 {
            let (r, m) = (emf(rim[k] / 50.0), emf(meas_wheel[k]));
            tm.nodes[k].reference_counts = r;
            tm.nodes[k].measured_counts = m;
            tm.nodes[k].pwm = (4 * (r - m) + r).clamp(-512, 512);
            let (r, m) = (
                pots[k].counts_exact(ref_link[k]).round() as i16,
                pots[k].counts_exact(meas_link[k]).round() as i16,
            );
            tm.nodes[2 + k].reference_counts = r;
            tm.nodes[2 + k].measured_counts = m;
            tm.nodes[2 + k].pwm = (3 * (r - m)).clamp(-512, 512);
        }
        out.push(topics::TELEMETRY, t, &RobotTelemetryJson::from(&tm));

        // Stats and heartbeats once a second; segment restarts at 5 s.
        if (t - M0).is_multiple_of(1000 * MS) {
            let secs = (t - M0) / (1000 * MS);
            for (name, pid0) in [("segment", 101u32), ("triangulate", 102), ("control", 103)] {
                let restarted = name == "segment" && secs >= 5;
                let pid = if restarted { 201 } else { pid0 };
                let dropped = match (name, restarted) {
                    ("segment", false) => secs.min(3),
                    ("segment", true) => (secs - 5).min(2),
                    _ => 0,
                };
                let s = ProcessStats {
                    process: ProcessName::new(name),
                    pid,
                    stamp_ns: t,
                    dropped,
                    cpu_permille: 125,
                    ..ProcessStats::default()
                };
                out.push(topics::STATS, t, &ProcessStatsJson::from(&s));
                let done = name == "control" && out.grip_ns.is_some();
                let h = Heartbeat {
                    process: ProcessName::new(name),
                    pid,
                    ready: 1,
                    run_done: u8::from(done),
                    run_outcome: if done { RunOutcome::Success.code() } else { 0 },
                    run_reason: if done {
                        RunReason::gripped(12.5)
                    } else {
                        RunReason::default()
                    },
                    sequence: secs,
                    stamp_ns: t,
                    ..Heartbeat::default()
                };
                out.push(topics::HEARTBEAT, t, &HeartbeatJson::from(&h));
            }
        }

        // Integrate the platform.
        let dt = dt_ns as f64 * 1e-9;
        pose[0] += v_mm_s * pose[2].cos() * dt;
        pose[1] += v_mm_s * pose[2].sin() * dt;
        pose[2] += w_rad_s * dt;
        t += dt_ns;
    }
    // What the recorder itself writes at the end (its tap's report, its clock's stamps), so the
    // page reads the record as recorded: the session's one monotonic → epoch offset.
    let mut tap = momac_recording_schema::tap::Tap::new(
        momac_recording_schema::clock::EpochClock::from_pair(M0, i128::from(E0 + DELAY_NS)),
        &momac_types::config::Config::load(&momac_types::config::ConfigPaths::in_dir(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config"
        )))
        .unwrap(),
        50 * MS,
    );
    for seq in [1u32, 2, 5] {
        let r = RobotTelemetry {
            trace: Trace {
                publish_seq: seq,
                publisher_pid: 1,
                ..Trace::default()
            },
            ..RobotTelemetry::default()
        };
        tap.message(&r, t, &mut Vec::new());
    }
    let missed = tap.missed_report(t);
    let report: MissedJson = serde_json::from_slice(&missed.data).unwrap();
    assert_eq!(report.missed[0].missed, 2);
    out.msgs.push(Rec {
        log_ns: missed.log_time_ns,
        topic: topics::MISSED,
        seq: out.msgs.len() as u32,
        data: missed.data,
    });
    out
}

/// Writes `msgs` (sorted by log time) into `files` MCAP files under `dir`.
fn write_mcap(dir: &Path, msgs: Vec<Rec>, files: usize) -> Vec<PathBuf> {
    write_mcap_with(dir, msgs, files, &BTreeMap::new())
}

/// The configuration files the recorder stores (`momac.config`): the repository's own, with
/// the stopping distance changed to 450 mm so the page can be seen to use them.
fn session_config() -> BTreeMap<String, String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let robot = std::fs::read_to_string(root.join("robot.toml")).unwrap();
    let controller = std::fs::read_to_string(root.join("controller.toml"))
        .unwrap()
        .replace("stop_distance_mm = 500.0", "stop_distance_mm = 450.0");
    assert!(controller.contains("stop_distance_mm = 450.0"));
    BTreeMap::from([
        ("config/robot.toml".to_owned(), robot),
        ("config/controller.toml".to_owned(), controller),
    ])
}

/// As [`write_mcap`], with `config` as every file's `momac.config` metadata record.
fn write_mcap_with(
    dir: &Path,
    mut msgs: Vec<Rec>,
    files: usize,
    config: &BTreeMap<String, String>,
) -> Vec<PathBuf> {
    std::fs::create_dir_all(dir).unwrap();
    msgs.sort_by_key(|m| m.log_ns);
    let per = msgs.len().div_ceil(files.max(1)).max(1);
    let mut paths = Vec::new();
    for (i, chunk) in msgs.chunks(per).enumerate() {
        let path = dir.join(format!("recording-{i:03}.mcap"));
        let mut w = mcap::Writer::new(BufWriter::new(File::create(&path).unwrap())).unwrap();
        if !config.is_empty() {
            w.write_metadata(&mcap::records::Metadata {
                name: topics::METADATA_CONFIG.to_owned(),
                metadata: config.clone(),
            })
            .unwrap();
        }
        let mut channels: BTreeMap<&str, u16> = BTreeMap::new();
        for m in chunk {
            let id = match channels.get(m.topic.name) {
                Some(id) => *id,
                None => {
                    let schema = w
                        .add_schema(
                            m.topic.schema_name,
                            m.topic.encoding.schema_encoding(),
                            b"{}",
                        )
                        .unwrap();
                    let id = w
                        .add_channel(
                            schema,
                            m.topic.name,
                            m.topic.encoding.message_encoding(),
                            &BTreeMap::new(),
                        )
                        .unwrap();
                    channels.insert(m.topic.name, id);
                    id
                }
            };
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: id,
                    sequence: m.seq,
                    log_time: m.log_ns,
                    publish_time: m.log_ns - DELAY_NS,
                },
                &m.data,
            )
            .unwrap();
        }
        w.finish().unwrap();
        paths.push(path);
    }
    paths
}

/// The `<figure>` sections of the page, by title.
fn figure_sections(html: &str) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    for part in html.split("<figure data-title=\"").skip(1) {
        let (title, rest) = part.split_once('"').unwrap();
        let body = rest.split("</figure>").next().unwrap();
        out.insert(title.to_owned(), body.to_owned());
    }
    out
}

/// With `MOMAC_REPORT_OUT` set, keeps a copy of the page there to look at.
fn keep(page: &Path, name: &str) {
    if let Some(dir) = std::env::var_os("MOMAC_REPORT_OUT") {
        let dir = PathBuf::from(dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(page, dir.join(name)).unwrap();
    }
}

const TITLES: [&str; 11] = [
    "Platform trajectory on the floor",
    "End-effector trajectory in the arm plane",
    "Platform error dynamics",
    "Left wheel: reference, actual and control effort",
    "Right wheel: reference, actual and control effort",
    "First link: reference, actual and control effort",
    "Second link: reference, actual and control effort",
    "Sequencer phase",
    "Latency per stage and end to end",
    "Vision period",
    "Control period",
];

/// The (trimmed) contents of an SVG's `<text>` elements.
fn svg_texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let (_, rest) = t.split_once('>')?;
            Some(rest.split("</text>").next()?.trim().to_owned())
        })
        .collect()
}

fn check_plotted(html: &str, summary: &ReportSummary, title: &str, axis_texts: &[&str]) {
    let sections = figure_sections(html);
    let body = sections
        .get(title)
        .unwrap_or_else(|| panic!("no figure {title:?}"));
    assert!(
        !summary.skipped.iter().any(|s| s == title),
        "{title} skipped"
    );
    assert!(body.contains("<svg"), "{title}: no svg");
    assert!(
        body.contains("<polyline") || body.contains("<path"),
        "{title}: no line"
    );
    let texts = svg_texts(body);
    assert!(texts.len() >= 6, "{title}: too few labels: {texts:?}");
    for t in axis_texts {
        assert!(
            texts.iter().any(|x| x == t),
            "{title}: no label {t:?} in {texts:?}"
        );
    }
}

#[test]
fn a_simulated_run_gets_every_figure_and_the_right_summary() {
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("session");
    let sim = simulate(Options {
        world: true,
        bridge_stamps: true,
    });
    let grip_ns = sim.grip_ns.expect("the simulated robot grips");
    write_mcap_with(&session.join("recording"), sim.msgs, 2, &session_config());

    let s = write_report(&session, None).unwrap();
    keep(&s.path, "sim.html");
    assert_eq!(s.path, session.join("report-recording.html"));
    assert_eq!(s.figures, TITLES);
    assert!(s.skipped.is_empty(), "skipped: {:?}", s.skipped);
    assert_eq!(s.outcome, "success");
    assert_eq!(
        s.reason.as_deref(),
        Some("the target was gripped after 12.5 s")
    );
    let want = (grip_ns - M0) as f64 * 1e-9;
    let got = s.time_to_grip_s.unwrap();
    assert!((got - want).abs() < 1e-6, "time to grip {got} vs {want}");
    assert!(
        want > 4.0 && want < 9.5,
        "the scenario grips mid-run: {want}"
    );
    assert_eq!(s.restarts, 1);
    assert_eq!(s.drops, 3 + 2);
    assert_eq!(s.recorder_missed, 2);
    assert!(s.bridge_stamped && s.has_world_truth);
    // e2e: 12 ms to the estimate, up to one 60 ms tick to control, 2 ms to the wire.
    let e2e = s.e2e_per_frame_p50_ms.unwrap();
    assert!(e2e > 14.0 && e2e < 74.0, "e2e per frame p50 {e2e}");
    // Control answers every 60 ms from the newest estimate, which comes every 180 ms: each
    // frame's estimate is re-issued, so there are more commands than frames, and later ones.
    assert!(
        s.e2e_per_frame_samples > 0 && s.e2e_per_frame_samples < s.e2e_per_command_samples,
        "{} frames, {} commands",
        s.e2e_per_frame_samples,
        s.e2e_per_command_samples
    );
    assert!(s.e2e_per_command_p50_ms.unwrap() > e2e);
    assert!((s.duration_s - 10.0).abs() < 0.05, "{}", s.duration_s);

    let html = std::fs::read_to_string(&s.path).unwrap();
    assert!(
        !html.contains("NaN") && !html.contains(">inf") && !html.contains("\"inf"),
        "no NaN or inf"
    );
    let time = "time since the first message, s";
    check_plotted(
        &html,
        &s,
        TITLES[0],
        &["x in the world frame F0, mm", "y in F0, mm"],
    );
    check_plotted(&html, &s, TITLES[1], &["y up from the first joint, mm"]);
    // The session's configuration is used: its stopping distance is the reference line.
    assert!(html.contains("robot geometry from the session's config/robot.toml"));
    check_plotted(&html, &s, TITLES[2], &["d_r = 450 mm (reference)"]);
    check_plotted(
        &html,
        &s,
        TITLES[2],
        &[time, "distance, mm", "bearing, degrees (+ left)"],
    );
    for t in &TITLES[3..5] {
        check_plotted(
            &html,
            &s,
            t,
            &[
                time,
                "velocity, back-EMF counts",
                "PWM effort (±512 = ±12 V)",
            ],
        );
    }
    for t in &TITLES[5..7] {
        check_plotted(&html, &s, t, &[time, "position, potentiometer counts"]);
    }
    check_plotted(
        &html,
        &s,
        TITLES[7],
        &[time, "phase", "approach", "gripped"],
    );
    check_plotted(
        &html,
        &s,
        TITLES[8],
        &[
            "latency, ms",
            "fraction of samples at or below",
            "end to end per command",
            "end to end per frame",
        ],
    );
    check_plotted(&html, &s, TITLES[9], &["period, ms", "thesis: 180 ms"]);
    check_plotted(&html, &s, TITLES[10], &["period, ms", "thesis: 60 ms"]);
    // Captions cite the thesis; the summary sits above the first figure.
    for cite in [
        "7.9", "7.13", "7.22a", "7.22b", "7.22c", "7.22d", "7.22e", "7.22f", "7.22g",
    ] {
        assert!(html.contains(cite), "no citation of fig {cite}");
    }
    let summary_at = html.find("id=\"summary\"").unwrap();
    assert!(summary_at < html.find("<figure").unwrap());
    assert!(html.contains("<span class=\"success\">success</span>"));
    // The per-process table shows segment's two pids.
    assert!(html.contains("<td>segment</td><td>101, 201</td><td class=\"num\">1</td>"));
    // The vision and control medians are the thesis's 180 and 60 ms (the jitter is ±3, ±1 ms).
    for (row, want) in [
        ("Vision period (thesis 180 ms)", 180.0),
        ("Control period (thesis 60 ms)", 60.0),
    ] {
        let cell = html.split(&format!("{row}</th><td>p50 ")).nth(1).unwrap();
        let p50: f64 = cell.split(" ms").next().unwrap().parse().unwrap();
        assert!((p50 - want).abs() <= 3.0, "{row}: p50 {p50}");
    }
}

#[test]
fn a_real_robot_run_skips_the_truth_only_figure_and_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let sim = simulate(Options {
        world: false,
        bridge_stamps: false,
    });
    let paths = write_mcap(dir.path(), sim.msgs, 1);
    let file = &paths[0];
    let s = write_report(file, None).unwrap();
    keep(&s.path, "real.html");
    assert_eq!(s.path, default_output(file));
    assert_eq!(s.path, dir.path().join("recording-000.html"));
    assert_eq!(s.figures, TITLES);
    assert_eq!(s.skipped, vec![TITLES[0].to_owned()]);
    assert!(!s.has_world_truth && !s.bridge_stamped);
    // Without truth, the grip time comes from the command phase: the first command made in
    // the simulation step that gripped (at most one step early) or the next tick.
    let want = (sim.grip_ns.unwrap() - M0) as f64 * 1e-9;
    let got = s.time_to_grip_s.unwrap();
    assert!(got > want - 0.021 && got < want + 0.07, "{got} vs {want}");
    let html = std::fs::read_to_string(&s.path).unwrap();
    assert!(!html.contains("NaN"));
    let sections = figure_sections(&html);
    assert!(
        sections[TITLES[0]].contains("class=\"note\"")
            && sections[TITLES[0]].contains("No /sim/world")
    );
    // The arm plane and the error dynamics still come from telemetry and vision.
    check_plotted(&html, &s, TITLES[1], &["y up from the first joint, mm"]);
    check_plotted(
        &html,
        &s,
        TITLES[2],
        &["distance, mm", "d_r = 500 mm (reference)"],
    );
    assert!(html.contains("no robot.toml in the session"));
    assert!(
        html.contains("no bridge stamps"),
        "the page says the e2e stops at control"
    );
    for measure in ["per command", "per frame"] {
        assert!(
            html.contains(&format!(
                "End to end {measure} (capture → control: no bridge stamps)"
            )),
            "{measure}"
        );
    }
}

#[test]
fn a_session_with_only_stats_still_gets_a_page() {
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("stats-only");
    let msgs: Vec<Rec> = simulate(Options {
        world: true,
        bridge_stamps: true,
    })
    .msgs
    .into_iter()
    .filter(|m| m.topic == topics::STATS)
    .collect();
    write_mcap(&session, msgs, 1);
    // No heartbeat says why the run ended; launch's report.json does (a process given up).
    let why = "sim was given up, and the run cannot do without it (exited 2 (bad configuration))";
    std::fs::write(
        session.join("report.json"),
        serde_json::json!({ "run": { "reason_text": why } }).to_string(),
    )
    .unwrap();
    let s = write_report(&session, None).unwrap();
    keep(&s.path, "stats-only.html");
    assert_eq!(s.reason.as_deref(), Some(why));
    assert!(
        std::fs::read_to_string(&s.path)
            .unwrap()
            .contains("sim was given up")
    );
    assert_eq!(s.figures, TITLES);
    assert_eq!(
        s.skipped.len(),
        TITLES.len(),
        "nothing to plot: {:?}",
        s.skipped
    );
    assert_eq!(s.restarts, 1);
    assert_eq!(s.time_to_grip_s, None);
    assert!(s.outcome.starts_with("not announced"), "{}", s.outcome);
    let html = std::fs::read_to_string(&s.path).unwrap();
    assert!(!html.contains("NaN"));
    assert_eq!(figure_sections(&html).len(), TITLES.len());
    assert_eq!(html.matches("class=\"note\"").count(), TITLES.len());
}

#[test]
fn a_missing_session_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let e = write_report(&dir.path().join("nope"), None).unwrap_err();
    assert!(e.to_string().contains("nope"), "{e}");
}
