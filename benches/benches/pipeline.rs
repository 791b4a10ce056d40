//! The whole pipeline end to end: `launch` runs the simulated closed
//! loop — sim, bridge, capture, segment, triangulate, control, and the recorder — from the
//! release binaries, and each run's session report gives every stage's latency, the chain from
//! a frame's capture instant to the command's last byte handed to the serial port
//! (`bridge.e2e`), and what each process used and did (`report.json`'s `usage`: CPU time read
//! from `/proc` when it ended, its final counters).
//!
//! The runs, one after another:
//! - **30 fps in simulation** (`capture --source sim`), 12 s each (the first, whose recording
//!   the max-rate runs replay, 30 s): recorder on (as it ships: lz4, images flattened) and off,
//!   pinned as `launch/sim.toml` pins (pipeline on core 0, sim/capture/recorder on core 1) and
//!   not pinned (same real-time priorities, any core);
//! - **where the time goes**: pinned, no recorder, control answering each estimate
//!   (`--trigger estimate`) instead of on its 20 ms tick;
//! - **the recorder** as it ships (the first run), with zstd instead of lz4, and keeping every
//!   pixel (`--flatten-grey 0`) with zstd, lz4 and no compression;
//! - **max rate**: the first run's recording replayed (`capture --source replay:… --rate max`:
//!   the next frame goes out when segment has answered the last and the recorder's writer has
//!   taken in all but its subscription's buffer), recorder on and off, pinned and not;
//! - **as shipped**: `launch/sim.toml` unchanged (the live view and the recorder on, its
//!   pinning and priorities), what `cargo run --release` gives a new user, 12 s.
//!
//! It writes two result files, `pipeline.json` and `recorder.json` (`momac_benches::results`).
//!
//! `cargo bench -p momac-benches --bench pipeline` (a few minutes); `cargo test -p momac-benches
//! --benches` (or `-- --test`) does one short run of each kind with the debug binaries, to
//! check that it works.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail, ensure};
use momac_benches::launch_run::{Report, build_binaries, run_launch, run_prefix, workspace};
use momac_benches::results::{self, Results, Table, share_of, thesis_row};
use momac_recording_file::Session;
use momac_types::display::{ms_2dp, ms_2dp_or_dash};
use momac_types::thesis::{CONTROL_PERIOD_NS, VISION_PERIOD_NS};
use serde_json::Value;

/// The stages in pipeline order, with their tags in the session report.
const STAGES: [(&str, &str); 6] = [
    ("capture", "capture"),
    ("segment", "segment"),
    ("triangulate", "triangulate"),
    ("control", "control"),
    ("bridge", "bridge"),
    ("e2e: capture instant → command on the wire", "bridge.e2e"),
];

/// The processes whose CPU the tables show, in launch order.
const PROCESSES: [&str; 8] = [
    "recorder",
    "live",
    "sim",
    "bridge",
    "segment",
    "triangulate",
    "control",
    "capture",
];

/// Bytes of one stereo pair at 640×480 mono8: what the recorder's MB/s is compared with.
const PAIR_BYTES: f64 = 2.0 * 640.0 * 480.0;

/// Where the frames come from.
#[derive(Clone)]
enum Source {
    /// Rendered from sim's world truth at the timing file's 30 fps.
    Sim,
    /// A recorded session, as fast as segment takes it.
    ReplayMax(PathBuf),
}

/// One run's configuration.
#[derive(Clone)]
struct Variant {
    /// Its name (session and iceoryx2 prefix).
    name: &'static str,
    /// What the tables call it.
    label: &'static str,
    source: Source,
    /// Pinned as `launch/sim.toml` (else no `cpu` key: the scheduler places them).
    pinned: bool,
    /// The recorder's settings, or no recorder.
    recorder: Option<Recorder>,
    /// Control answers each estimate (`--trigger estimate`) instead of its 20 ms tick.
    on_estimate: bool,
    /// Run length (sim source; a replay ends when the recording does).
    duration_s: u32,
    /// `launch/sim.toml` as shipped — what `cargo run --release` runs — instead of a file of
    /// the bench's own (the other fields only label it).
    shipped: bool,
}

/// A recorder's settings in a run.
#[derive(Clone, Copy)]
struct Recorder {
    /// What the recorder table calls it.
    label: &'static str,
    /// Its `args` in the launch file.
    args: &'static [&'static str],
}

/// The recorder as it ships: its defaults (lz4, featureless dark blocks flattened).
const RECORDER_DEFAULT: Recorder = Recorder {
    label: "lz4, flatten 16 grey (the default)",
    args: &[],
};

/// The recorder settings the recorder table compares with the default: run name, label,
/// args.
const RECORDER_OTHERS: [(&str, &str, &[&str]); 4] = [
    (
        "rec_zstd",
        "zstd 1, flatten 16 grey",
        &["--compression", "zstd"],
    ),
    (
        "rec_zstd_exact",
        "zstd 1, every pixel exact (the old default)",
        &["--compression", "zstd", "--flatten-grey", "0"],
    ),
    (
        "rec_lz4_exact",
        "lz4, every pixel exact",
        &["--flatten-grey", "0"],
    ),
    (
        "rec_none_exact",
        "none, every pixel exact",
        &["--compression", "none", "--flatten-grey", "0"],
    ),
];

/// What one run gave.
struct RunResult {
    variant: Variant,
    report: Report,
    session: PathBuf,
}

impl RunResult {
    fn latency(&self, tag: &str) -> Option<&Value> {
        self.report.latency(tag)
    }

    fn usage(&self, process: &str) -> Option<&Value> {
        self.report.usage(process)
    }

    fn count(&self, process: &str, field: &str) -> Option<u64> {
        self.report.count(process, field)
    }

    fn fps(&self) -> Option<f64> {
        self.report.fps()
    }

    /// CPU of `process` in % of one core: over its life for a sim run, over the frames'
    /// span for a replay.
    fn cpu_percent(&self, process: &str) -> Option<f64> {
        let u = self.usage(process)?;
        match self.variant.source {
            Source::Sim => u["cpu_percent"].as_f64(),
            Source::ReplayMax(_) => {
                Some(100.0 * u["cpu_s"].as_f64()? / self.report.frame_span_s()?)
            }
        }
    }

    /// Messages the vision stages lost to overflow or skipped as stale.
    fn vision_dropped(&self) -> u64 {
        ["segment", "triangulate"]
            .iter()
            .filter_map(|p| self.count(p, "dropped"))
            .sum()
    }
}

fn launch_file(v: &Variant, dir: &Path, timing: &Path) -> String {
    let port = dir.join("robot.tty");
    let cpu = |core: u32| {
        if v.pinned {
            format!("cpu = {core}\n")
        } else {
            String::new()
        }
    };
    let prefix = run_prefix();
    let duration_s = match v.source {
        Source::Sim => v.duration_s,
        Source::ReplayMax(_) => 120,
    };
    let mut text = format!(
        r#"[run]
name = "{name}"
session_dir = "{sessions}"
iox_prefix = "{prefix}"
heartbeat_period_ms = 250
end_on_done = {end_on_done}
duration_s = {duration_s}

[defaults]
config = "config"
timing = "{timing}"
restart = "never"
"#,
        name = v.name,
        sessions = dir.join("sessions").display(),
        timing = timing.display(),
        // A sim run goes its full length (the grip at ~8 s does not end it); a replay ends
        // when capture says the recording is done.
        end_on_done = matches!(v.source, Source::ReplayMax(_)),
    );
    if let Some(recorder) = v.recorder {
        let args: Vec<String> = recorder.args.iter().map(|a| format!("{a:?}")).collect();
        text += &format!(
            "\n[[process]]\nname = \"recorder\"\nbinary = \"recorder\"\nargs = [{}]\n{}",
            args.join(", "),
            cpu(1)
        );
    }
    text += &format!(
        "\n[[process]]\nname = \"sim\"\nbinary = \"sim\"\nargs = [\"--port\", \"{port}\", \"--scenario\", \"config/scenarios/static-1500-ahead.toml\"]\n{}",
        cpu(1),
        port = port.display()
    );
    text += &format!(
        "\n[[process]]\nname = \"bridge\"\nbinary = \"bridge\"\nargs = [\"--port\", \"{port}\"]\npriority = 80\n{}",
        cpu(0),
        port = port.display()
    );
    text += &format!(
        "\n[[process]]\nname = \"segment\"\nbinary = \"segment\"\n{}",
        cpu(0)
    );
    text += &format!(
        "\n[[process]]\nname = \"triangulate\"\nbinary = \"triangulate\"\n{}",
        cpu(0)
    );
    let capture_args = match &v.source {
        Source::Sim => r#"["--source", "sim"]"#.to_owned(),
        Source::ReplayMax(session) => format!(
            r#"["--source", "replay:{}", "--rate", "max", "--frames", "all", "--stamps", "replay"]"#,
            session.display()
        ),
    };
    text += &format!(
        "\n[[process]]\nname = \"capture\"\nbinary = \"capture\"\nargs = {capture_args}\n{}",
        cpu(1)
    );
    // Control after capture, so launch (which stops in reverse order) stops it first: a
    // control still ticking after the last frame would send commands on an ever older
    // estimate (a fill-in every 20 ms until it is stopped), and their e2e — 60, 80, 100 ms —
    // would be the run's tail, a measure of the shutdown rather than of the pipeline.
    let control_args = if v.on_estimate {
        r#"args = ["--trigger", "estimate"]"#
    } else {
        r#"args = ["--trigger", "period"]"#
    };
    text += &format!(
        "\n[[process]]\nname = \"control\"\nbinary = \"control\"\n{control_args}\npriority = 70\n{}",
        cpu(0)
    );
    text
}

/// Runs `v` under launch; its session folder stays in `root` until the bench ends.
fn run(bin: &Path, root: &Path, v: &Variant) -> Result<RunResult> {
    let dir = root.join(v.name);
    std::fs::create_dir_all(dir.join("iox")).with_context(|| format!("{}", dir.display()))?;
    // momac's timing; with control on each estimate its period is the frame period, so a
    // fill-in command comes only after 50 ms without an estimate.
    let timing = dir.join("timing.toml");
    let base = std::fs::read_to_string(workspace().join("config/timing.toml"))
        .context("config/timing.toml")?;
    let text = if v.on_estimate {
        base.replace("control_period_ms = 20.0", "control_period_ms = 33.333333")
    } else {
        base
    };
    std::fs::write(&timing, text)?;
    let mut args: Vec<std::ffi::OsString> = Vec::new();
    if v.shipped {
        // Only what keeps runs apart: its own prefix, root and session folder, and the
        // run's length.
        args.push(workspace().join("launch/sim.toml").into());
        args.extend(["--duration".into(), v.duration_s.to_string().into()]);
        args.extend(["--iox-prefix".into(), run_prefix().into()]);
        args.extend(["--session-dir".into(), dir.join("sessions").into()]);
    } else {
        let file = dir.join(format!("{}.toml", v.name));
        std::fs::write(&file, launch_file(v, &dir, &timing))?;
        args.push(file.into());
    }
    eprintln!("pipeline: {} ({})", v.label, v.name);
    let (report, session) =
        run_launch(bin, &args, &dir.join("iox"), &dir.join("sessions")).with_context(|| v.name)?;
    Ok(RunResult {
        variant: v.clone(),
        report,
        session,
    })
}

fn field_ns(row: Option<&Value>, key: &str) -> Option<u64> {
    row?[key].as_u64()
}

fn opt<T>(v: Option<T>, f: impl Fn(T) -> String) -> String {
    v.map_or("–".to_owned(), f)
}

/// A table of `rows` closed by the thesis's vision period row.
fn with_vision_row(
    title: &str,
    columns: Vec<String>,
    mut rows: Vec<Vec<String>>,
    label: &str,
    notes: Vec<String>,
) -> Table {
    rows.push(thesis_row(label, columns.len(), "100 %"));
    Table {
        title: title.to_owned(),
        columns,
        rows,
        notes,
    }
}

/// e2e latency, throughput and losses: one row per run.
fn summary_table(title: &str, runs: &[&RunResult]) -> Table {
    let columns: Vec<String> = [
        "configuration",
        "e2e p50 ms",
        "e2e p99 ms",
        "e2e p99.9 ms",
        "e2e max ms",
        "fps sustained",
        "frames",
        "frames without an estimate",
        "dropped by segment + triangulate",
        "estimates superseded before control's tick",
        "recorder missed",
        "e2e p99 / 180 ms",
    ]
    .map(str::to_owned)
    .to_vec();
    let mut rows = Vec::new();
    for r in runs {
        let e2e = r.latency("bridge.e2e");
        let frames = r.count("capture", "messages_published");
        let estimates = r.count("triangulate", "messages_published");
        rows.push(vec![
            r.variant.label.to_owned(),
            ms_2dp_or_dash(field_ns(e2e, "p50_ns")),
            ms_2dp_or_dash(field_ns(e2e, "p99_ns")),
            ms_2dp_or_dash(field_ns(e2e, "p999_ns")),
            ms_2dp_or_dash(field_ns(e2e, "max_ns")),
            opt(r.fps(), |f| format!("{f:.1}")),
            opt(frames, |f| f.to_string()),
            match (frames, estimates) {
                (Some(f), Some(e)) => f.saturating_sub(e).to_string(),
                _ => "–".to_owned(),
            },
            r.vision_dropped().to_string(),
            opt(r.count("control", "dropped"), |d| d.to_string()),
            match r.variant.recorder {
                None => "no recorder".to_owned(),
                Some(_) => {
                    recorded(&r.session).map_or_else(|e| format!("{e:#}"), |x| x.missed_cell())
                }
            },
            opt(field_ns(e2e, "p99_ns"), |ns| {
                share_of(ns as f64, VISION_PERIOD_NS)
            }),
        ]);
    }
    with_vision_row(
        title,
        columns,
        rows,
        "thesis: vision period 180 ms (one stereo pair processed per period)",
        vec![
            "e2e = bridge.e2e: from the frame's capture instant (its trace stamp) to the last byte of the command it led to handed to the serial port; percentiles from the merged HdrHistogram interval logs of the whole run (launch's report.json)".into(),
            "frames without an estimate: in flight when the run ended (launch stops the processes in reverse start order, triangulate before segment); frames and estimates: capture's and triangulate's own final counts of samples published (their last stats, sent at shutdown); dropped: what segment and triangulate counted as lost to overflow or skipped as stale; superseded: estimates control skipped because a newer one had arrived by its tick (it acts on the newest); fps: 1 / capture's mean frame interval (its loop period histogram)".into(),
            "recorder missed: messages on the pipeline's channels that never reached the file, of all it recorded + missed, per channel (its last /recorder/missed report): gaps in each publisher's sequence numbers, and samples read but dropped because the writer's queue was full. Every channel overflows safely (the oldest sample is dropped), so a recorder that falls behind loses samples and counts them; it never slows the pipeline, except a --rate max replay, which waits for it (recorder/progress)".into(),
            "ratio: e2e p99 against the thesis's vision period (180 ms)".into(),
        ],
    )
}

/// Per-stage latency: one row per stage, one column per run.
fn stage_table(title: &str, runs: &[&RunResult]) -> Table {
    let mut columns = vec!["stage".to_owned()];
    columns.extend(
        runs.iter()
            .map(|r| format!("{}: p50 / p99 / p99.9 / max ms", r.variant.label)),
    );
    columns.push("first run's p99 / 180 ms".into());
    let mut rows = Vec::new();
    for (label, tag) in STAGES {
        let mut row = vec![label.to_owned()];
        for r in runs {
            let l = r.latency(tag);
            row.push(format!(
                "{} / {} / {} / {}",
                ms_2dp_or_dash(field_ns(l, "p50_ns")),
                ms_2dp_or_dash(field_ns(l, "p99_ns")),
                ms_2dp_or_dash(field_ns(l, "p999_ns")),
                ms_2dp_or_dash(field_ns(l, "max_ns"))
            ));
        }
        row.push(opt(
            runs.first()
                .and_then(|r| field_ns(r.latency(tag), "p99_ns")),
            |ns| share_of(ns as f64, VISION_PERIOD_NS),
        ));
        rows.push(row);
    }
    with_vision_row(
        title,
        columns,
        rows,
        "thesis: vision period 180 ms",
        vec![
            "a stage's latency is from its input's trace stamp to its output published (capture: from the capture instant to the frame published; bridge: from the command's stamp to its last byte written); control's includes waiting for its tick when it runs on its period".into(),
        ],
    )
}

/// CPU per process: one row per process, one column per run.
fn cpu_table(title: &str, runs: &[&RunResult], over: &str) -> Table {
    let mut columns = vec!["process".to_owned()];
    columns.extend(runs.iter().map(|r| format!("{} %", r.variant.label)));
    columns.push("first run: CPU per frame / 180 ms".into());
    let mut rows = Vec::new();
    for p in PROCESSES {
        let mut row = vec![p.to_owned()];
        for r in runs {
            row.push(opt(r.cpu_percent(p), |c| format!("{c:.1}")));
        }
        let per_frame_ns = runs.first().and_then(|r| {
            let cpu_s = r.usage(p)?["cpu_s"].as_f64()?;
            let frames = r.count("capture", "messages_published")? as f64;
            (frames > 0.0).then(|| cpu_s / frames * 1e9)
        });
        row.push(opt(per_frame_ns, |ns| share_of(ns, VISION_PERIOD_NS)));
        rows.push(row);
    }
    with_vision_row(
        title,
        columns,
        rows,
        "thesis: vision period 180 ms",
        vec![
            format!("CPU: user + system time of every thread, read from /proc/<pid>/stat as the process ended (launch's report.json `usage`), in % of one core {over}; – where the run has no such process"),
            "last column: the first run's CPU time per stereo pair, as a share of the thesis's vision period".into(),
        ],
    )
}

/// The hops of a command's trace, in order: each stage's latency is its stamp minus the
/// previous stage's (`Trace::stage_latency_ns`), so they add up to e2e exactly per message.
/// Capture's own (capture instant → frame published) is inside the first hop.
const HOPS: [(&str, &str); 4] = [
    (
        "capture instant → blobs published (render, publish, transport, segment)",
        "segment",
    ),
    ("→ estimate published (triangulate)", "triangulate"),
    (
        "→ command published (control: the estimate's wait for the tick, the laws)",
        "control",
    ),
    (
        "→ its last byte written to the serial port (bridge)",
        "bridge",
    ),
];

/// Where e2e time goes: each hop's median beside the e2e median, control on its tick and
/// control on each estimate.
fn budget_table(period: &RunResult, on_estimate: &RunResult) -> Table {
    let columns: Vec<String> = [
        "hop of the trace",
        "control every 20 ms: p50 ms",
        "control on each estimate: p50 ms",
        "on each estimate: share of e2e p50",
        "on each estimate / 60 ms",
    ]
    .map(str::to_owned)
    .to_vec();
    let e2e_est = field_ns(on_estimate.latency("bridge.e2e"), "p50_ns").unwrap_or(0);
    let share = |ns: u64| {
        if e2e_est > 0 {
            format!("{:.0} %", 100.0 * ns as f64 / e2e_est as f64)
        } else {
            "–".to_owned()
        }
    };
    let mut rows = Vec::new();
    let (mut sum_p, mut sum_e) = (0u64, 0u64);
    for (label, tag) in HOPS {
        let p = field_ns(period.latency(tag), "p50_ns");
        let e = field_ns(on_estimate.latency(tag), "p50_ns");
        sum_p += p.unwrap_or(0);
        sum_e += e.unwrap_or(0);
        rows.push(vec![
            label.to_owned(),
            ms_2dp_or_dash(p),
            ms_2dp_or_dash(e),
            opt(e, share),
            opt(e, |e| share_of(e as f64, CONTROL_PERIOD_NS)),
        ]);
        if tag == "segment" {
            let p = field_ns(period.latency("capture"), "p50_ns");
            let e = field_ns(on_estimate.latency("capture"), "p50_ns");
            rows.push(vec![
                "  of which capture: render + publish".into(),
                ms_2dp_or_dash(p),
                ms_2dp_or_dash(e),
                opt(e, share),
                opt(e, |e| share_of(e as f64, CONTROL_PERIOD_NS)),
            ]);
        }
    }
    rows.push(vec![
        "sum of the hops' medians".into(),
        ms_2dp_or_dash(Some(sum_p)),
        ms_2dp_or_dash(Some(sum_e)),
        share(sum_e),
        share_of(sum_e as f64, CONTROL_PERIOD_NS),
    ]);
    rows.push(vec![
        "e2e median (measured as one chain)".into(),
        ms_2dp_or_dash(field_ns(period.latency("bridge.e2e"), "p50_ns")),
        ms_2dp_or_dash(Some(e2e_est)),
        share(e2e_est),
        share_of(e2e_est as f64, CONTROL_PERIOD_NS),
    ]);
    rows.push(thesis_row(
        "thesis: control period 60 ms",
        columns.len(),
        "100 %",
    ));
    Table {
        title: "where the e2e time goes: 30 fps, pinned, no recorder, medians of each hop, ms"
            .into(),
        columns,
        rows,
        notes: vec![
            "a hop is one stage's stamp minus the previous stage's on the same message, so per message the hops add up to e2e; medians do not add exactly, so the sum is close to, not equal to, the e2e median".into(),
            "on its 20 ms period, control acts on the newest estimate, which arrives every 33 ms: its age at the tick is spread over 0–33 ms, and that wait is most of e2e; answering each estimate (`--trigger estimate`) removes it".into(),
            "ratio: against the thesis's control period (60 ms)".into(),
        ],
    }
}

/// What the recorder wrote: bytes on disk over the recording's span, its misses, its CPU.
struct Recorded {
    file_bytes: u64,
    span_s: f64,
    frames: u64,
    /// Messages recorded on the pipeline's channels (not the recorder's own `/recorder/…`).
    messages: u64,
    /// The channels with misses, most first.
    missed_by_topic: Vec<(String, u64)>,
}

impl Recorded {
    /// "0", or "1269 of 5305 (24 %): /camera/right/image 690, /camera/left/image 482, 5 more
    /// channels" (the two channels that lost most).
    fn missed_cell(&self) -> String {
        let missed: u64 = self.missed_by_topic.iter().map(|(_, n)| n).sum();
        if missed == 0 {
            return "0".to_owned();
        }
        let of = self.messages + missed;
        let mut topics: Vec<String> = self
            .missed_by_topic
            .iter()
            .take(2)
            .map(|(t, n)| format!("{t} {n}"))
            .collect();
        if let Some(more) = self.missed_by_topic.len().checked_sub(2).filter(|&n| n > 0) {
            topics.push(format!("{more} more channels"));
        }
        format!(
            "{} of {of} ({:.0} %): {}",
            missed,
            100.0 * missed as f64 / of as f64,
            topics.join(", ")
        )
    }
}

fn recorded(session: &Path) -> Result<Recorded> {
    let rec = Session::open(session).with_context(|| format!("{}", session.display()))?;
    let file_bytes = rec.files().iter().map(|f| f.bytes().len() as u64).sum();
    let (mut first, mut last, mut frames, mut messages) = (u64::MAX, 0u64, 0u64, 0u64);
    let mut missed_by_topic: Vec<(String, u64)> = Vec::new();
    rec.for_each_message(|m| {
        first = first.min(m.log_time_ns);
        last = last.max(m.log_time_ns);
        if m.topic == "/stereo/frame" {
            frames += 1;
        }
        if !m.topic.starts_with("/recorder/") {
            messages += 1;
        }
        if m.topic == "/recorder/missed"
            && let Ok(v) = serde_json::from_slice::<Value>(m.data)
        {
            // Each report holds the counts since start: the last one is the total.
            missed_by_topic = v["missed"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(|t| Some((t["topic"].as_str()?.to_owned(), t["missed"].as_u64()?)))
                .filter(|(_, n)| *n > 0)
                .collect();
        }
        Ok(())
    })
    .with_context(|| format!("reading {}", session.display()))?;
    ensure!(last > first, "{}: an empty recording", session.display());
    missed_by_topic.sort_by_key(|(_, n)| std::cmp::Reverse(*n));
    Ok(Recorded {
        file_bytes,
        span_s: (last - first) as f64 / 1e9,
        frames,
        messages,
        missed_by_topic,
    })
}

fn recorder_table(runs: &[&RunResult]) -> Result<Table> {
    let columns: Vec<String> = [
        "recorder",
        "on disk MB/s",
        "of the raw frame rate",
        "recorder CPU %",
        "CPU per stereo pair ms",
        "frames recorded",
        "missed",
        "CPU per pair / 180 ms",
    ]
    .map(str::to_owned)
    .to_vec();
    let mut rows = Vec::new();
    for r in runs {
        let rec = recorded(&r.session)?;
        let raw_mb_s = rec.frames as f64 * PAIR_BYTES / rec.span_s / 1e6;
        let mb_s = rec.file_bytes as f64 / rec.span_s / 1e6;
        let cpu_s = r.usage("recorder").and_then(|u| u["cpu_s"].as_f64());
        let per_pair_ns = cpu_s
            .filter(|_| rec.frames > 0)
            .map(|c| c / rec.frames as f64 * 1e9);
        rows.push(vec![
            r.variant.recorder.map_or("?", |x| x.label).to_owned(),
            format!("{mb_s:.1}"),
            format!("{:.0} %", 100.0 * mb_s / raw_mb_s),
            opt(r.cpu_percent("recorder"), |c| format!("{c:.1}")),
            opt(per_pair_ns, ms_2dp),
            rec.frames.to_string(),
            rec.missed_cell(),
            opt(per_pair_ns, |ns| share_of(ns, VISION_PERIOD_NS)),
        ]);
    }
    rows.push(thesis_row(
        "thesis: vision period 180 ms",
        columns.len(),
        "100 %",
    ));
    Ok(Table {
        title: "recorder at 2 × 30 fps (640×480 mono8): sustained write rate and CPU".into(),
        columns,
        rows,
        notes: vec![
            "each row a 30 fps simulated run, pinned, recorder on core 1 with sim and capture; MB/s = bytes of the session's .mcap files / span of their messages' log times; raw frame rate = frames recorded × 2 × 307200 B over the same span (images only, so the states' JSON can make a file exceed 100 %)".into(),
            "recorder CPU: its user + system time over its life (launch's report.json); missed: the last /recorder/missed report's total (gaps in the publishers' sequence numbers, and samples its writer's full queue turned away), of all it recorded + missed".into(),
            "ratio: the recorder's CPU time per stereo pair against the thesis's vision period (180 ms)".into(),
            "flatten 16 grey: the recorder's --flatten-grey 16 (its default): every 8×8 image block spanning at most 16 grey levels with no pixel above the segmentation threshold stored as its mean, every other pixel exact; every pixel exact: --flatten-grey 0".into(),
        ],
    })
}

fn variants(test_mode: bool) -> Vec<Variant> {
    let d = if test_mode { 4 } else { 12 };
    let sim = |name, label, pinned, recorder, on_estimate| Variant {
        name,
        label,
        source: Source::Sim,
        pinned,
        recorder,
        on_estimate,
        duration_s: d,
        shipped: false,
    };
    let shipped = Variant {
        shipped: true,
        ..sim(
            "shipped",
            "as shipped: launch/sim.toml (live view and recorder on)",
            true,
            Some(RECORDER_DEFAULT),
            false,
        )
    };
    if test_mode {
        return vec![
            sim(
                "pin_rec",
                "pinned, recorder",
                true,
                Some(RECORDER_DEFAULT),
                false,
            ),
            shipped,
        ];
    }
    // The first run's recording is what the max-rate runs replay: long enough that the
    // replay's CPU time (10 ms clock ticks) and tail percentiles mean something.
    let source = Variant {
        duration_s: 30,
        ..sim(
            "pin_rec",
            "pinned, recorder",
            true,
            Some(RECORDER_DEFAULT),
            false,
        )
    };
    vec![
        source,
        sim("pin", "pinned, no recorder", true, None, false),
        sim(
            "unpin_rec",
            "not pinned, recorder",
            false,
            Some(RECORDER_DEFAULT),
            false,
        ),
        sim("unpin", "not pinned, no recorder", false, None, false),
        sim(
            "pin_on_estimate",
            "pinned, no recorder, control on each estimate",
            true,
            None,
            true,
        ),
    ]
    .into_iter()
    .chain(
        RECORDER_OTHERS.iter().map(|&(name, label, args)| {
            sim(name, label, true, Some(Recorder { label, args }), false)
        }),
    )
    .chain([shipped])
    .collect()
}

fn replays(source: &Path, test_mode: bool) -> Vec<Variant> {
    let replay = |name, label, pinned, recorder| Variant {
        name,
        label,
        source: Source::ReplayMax(source.to_path_buf()),
        pinned,
        recorder,
        on_estimate: false,
        duration_s: 0,
        shipped: false,
    };
    if test_mode {
        return vec![replay(
            "max_pin",
            "max rate, pinned, no recorder",
            true,
            None,
        )];
    }
    vec![
        replay(
            "max_pin_rec",
            "max rate, pinned, recorder",
            true,
            Some(RECORDER_DEFAULT),
        ),
        replay("max_pin", "max rate, pinned, no recorder", true, None),
        replay(
            "max_unpin_rec",
            "max rate, not pinned, recorder",
            false,
            Some(RECORDER_DEFAULT),
        ),
        replay(
            "max_unpin",
            "max rate, not pinned, no recorder",
            false,
            None,
        ),
    ]
}

fn main() -> Result<()> {
    let test_mode = results::test_mode();
    let bin = build_binaries(&PROCESSES)?;
    // Short (`/tmp/mbp-<pid>/<run>/iox` is iceoryx2's root): see the prefix in `launch_file`.
    let root = std::env::temp_dir().join(format!("mbp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root)?;
    let outcome = measure(&bin, &root, test_mode);
    if outcome.is_ok() {
        let _ = std::fs::remove_dir_all(&root);
    } else {
        eprintln!("pipeline: sessions kept in {}", root.display());
    }
    outcome
}

fn measure(bin: &Path, root: &Path, test_mode: bool) -> Result<()> {
    let mut sim_runs = Vec::new();
    for v in variants(test_mode) {
        sim_runs.push(run(bin, root, &v)?);
    }
    let source = sim_runs[0].session.clone();
    let mut max_runs = Vec::new();
    for v in replays(&source, test_mode) {
        max_runs.push(run(bin, root, &v)?);
    }
    for r in sim_runs.iter().chain(&max_runs) {
        if r.latency("bridge.e2e").is_none() {
            bail!("{}: the report has no e2e figures", r.variant.name);
        }
    }
    let by_name: BTreeMap<&str, &RunResult> =
        sim_runs.iter().map(|r| (r.variant.name, r)).collect();
    let pick = |names: &[&str]| -> Vec<&RunResult> {
        names
            .iter()
            .filter_map(|n| by_name.get(n).copied())
            .collect()
    };
    let fps30 = pick(&["pin_rec", "pin", "unpin_rec", "unpin", "pin_on_estimate"]);
    let shipped = pick(&["shipped"]);
    let max: Vec<&RunResult> = max_runs.iter().collect();
    let mut tables = vec![
        summary_table(
            "pipeline at 30 fps in simulation: end to end, throughput, losses",
            &fps30,
        ),
        stage_table(
            "pipeline at 30 fps: latency per stage, ms",
            &fps30[..fps30.len().min(4)],
        ),
        cpu_table(
            "pipeline at 30 fps: CPU per process",
            &fps30[..fps30.len().min(4)],
            "over its life",
        ),
        summary_table(
            "pipeline at max rate (a 30 fps recording replayed with --rate max): end to end, throughput, losses",
            &max,
        ),
        stage_table("pipeline at max rate: latency per stage, ms", &max),
        cpu_table(
            "pipeline at max rate: CPU per process",
            &max,
            "over the span of the replayed frames (capture's figure includes its indexing pass over the whole recording before the first frame: one more decompression of every chunk)",
        ),
    ];
    tables.push(summary_table(
        "as shipped: `cargo run --release` (launch/sim.toml unchanged, its first seconds): end to end, throughput, losses",
        &shipped,
    ));
    tables.push(cpu_table(
        "as shipped: CPU per process",
        &shipped,
        "over its life",
    ));
    if let (Some(period), Some(on_estimate)) = (by_name.get("pin"), by_name.get("pin_on_estimate"))
    {
        tables.push(budget_table(period, on_estimate));
    }
    results::write(&Results {
        benchmark: "pipeline".into(),
        test_mode,
        tables,
    })?;
    let recorder_names: Vec<&str> = std::iter::once("pin_rec")
        .chain(RECORDER_OTHERS.iter().map(|(name, _, _)| *name))
        .collect();
    let recorder_runs = pick(&recorder_names);
    results::write(&Results {
        benchmark: "recorder".into(),
        test_mode,
        tables: vec![recorder_table(&recorder_runs)?],
    })?;
    Ok(())
}
