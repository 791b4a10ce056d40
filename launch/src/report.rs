//! The latency report at the end of a run, from the processes' HDR interval logs.
//!
//! Every process running under launch appends its interval histograms to
//! `SESSION/hlog/<name>.<pid>.hlog` every stats period (the harness's
//! [`momac_harness::HlogWriter`]; a restart is a new pid, so a new file). [`build`]
//! reads them all, merges each tag over every process and restart into one whole-run histogram,
//! writes every interval of every file into one log, `SESSION/latency.hlog` (sorted by absolute
//! start, same tags, V2 deflate — readable by any HdrHistogram tool; `tests/python/check_hlog.py`
//! reads it with Python `hdrh` and checks it against `report.json`), and returns the [`Report`]:
//!
//! - **stages**: tag `<process>`, the process's stage latency (input trace stamp → its output);
//! - **end to end**: the bridge's capture → on the wire, two measures of it (defined once in
//!   [`momac_types::msg::END_TO_END`]): tag `bridge.e2e` per command (every command written,
//!   re-issues from a held estimate included) and `bridge.e2e_frame` per frame (the first
//!   command derived from each frame);
//! - **loop periods**: tags `<process>.period`;
//! - **other** named histograms (`bridge.ack_rtt`, `bridge.port_write`, `bridge.wire`, …);
//!
//! each with count, p50, p99, p99.9 and max, next to the thesis's reference: MOMAC ran vision
//! every 180 ms and control every 60 ms (thesis ch. 7, fig 7.11; SPEC §8). Capture, segment and
//! triangulate belong to the vision loop, control and bridge to the control loop; the end to
//! end path is the vision feedback. A period row should match its reference when the run
//! reproduces the thesis's timing (`config/timing-thesis.toml`); a latency row must fit within
//! it. [`Report::write`] puts `report.txt` and `report.json` in the session folder.
//!
//! A corrupt line in a log (the last line of a process killed mid-write) is skipped with a
//! warning naming the file and line; the rest of the file still counts.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::io::ErrorKind;
use std::path::{Path, PathBuf};
use std::time::{Duration, UNIX_EPOCH};

use anyhow::{Context, Result};
use hdrhistogram::Histogram;
use momac_harness::{
    HISTOGRAM_MAX_NS, HISTOGRAM_SIGFIG, HLOG_DIR, HlogReader, HlogWriter, PERIOD_SUFFIX,
    sanitize_tag,
};
use momac_types::display::ns_as_ms;
use momac_types::msg::{END_TO_END, EndToEnd};
use momac_types::thesis::{CONTROL_PERIOD_MS, VISION_PERIOD_MS};
use serde::{Deserialize, Serialize};

/// The merged interval log in the session folder.
pub const MERGED_HLOG: &str = "latency.hlog";
/// The text report in the session folder.
pub const REPORT_TXT: &str = "report.txt";
/// The JSON report in the session folder.
pub const REPORT_JSON: &str = "report.json";

pub use momac_types::thesis::{CONTROL_PERIOD_NS, VISION_PERIOD_NS};

/// The end-to-end measure a tag's histogram name within its process stands for.
fn end_to_end_measure(histogram: &str) -> Option<EndToEnd> {
    END_TO_END.into_iter().find(|m| m.histogram == histogram)
}

/// One supervised process over the whole run (launch's supervisor fills it in).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessSummary {
    /// Its name in the launch file.
    pub name: String,
    /// How many times it was started.
    pub starts: u32,
    /// How many of those starts were restarts.
    pub restarts: u32,
    /// How each run ended, in order: `"exit 1"`, `"signal 9 (SIGKILL)"`,
    /// `"killed: no heartbeat for 1.5 s"`.
    pub exits: Vec<String>,
    /// Its state when the run ended.
    pub final_state: String,
    /// Whether launch stopped restarting it (restart budget spent).
    pub gave_up: bool,
    /// What it used and did (CPU over every incarnation, counters of the last one).
    #[serde(default)]
    pub usage: ProcessUsage,
}

/// A process's resource use and message counts over the run: what `BENCHMARKS.md` and a user
/// comparing runs want per process beyond latency.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ProcessUsage {
    /// CPU time (user + system, every thread) over all its incarnations, s: the resource
    /// usage `wait4` gives when launch reaps it.
    pub cpu_s: f64,
    /// Wall time it was alive over all its incarnations, s.
    pub alive_s: f64,
    /// `cpu_s / alive_s`, in percent of one core (`None` if it never ran).
    pub cpu_percent: Option<f64>,
    /// The peak resident memory of its largest incarnation, KiB (`ru_maxrss` when it was
    /// reaped; `None` if it never ran).
    #[serde(default)]
    pub peak_rss_kib: Option<u64>,
    /// From its last stats report (the last incarnation): samples published on its pipeline
    /// channel since it started.
    pub messages_published: Option<u64>,
    /// From its last stats report: messages received since it started.
    pub messages_in: Option<u64>,
    /// From its last stats report: messages lost to overflow or skipped as stale.
    pub dropped: Option<u64>,
    /// Pipeline samples per second between its first and last stats reports (the last
    /// incarnation's steady rate: start-up is left out).
    pub published_per_s: Option<f64>,
}

/// The run the report is about.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// The launch file.
    pub launch_file: PathBuf,
    /// When launch started, seconds since the epoch.
    pub started_unix_s: f64,
    /// How long the run lasted.
    pub duration: Duration,
    /// Why it ended (`"run done (bridge)"`, `"SIGINT"`, …).
    pub end_reason: String,
    /// `"success"`/`"failure"` as announced by the process that ended the run; `None` when the
    /// run ended otherwise (Ctrl-C, duration).
    #[serde(default)]
    pub outcome: Option<String>,
    /// Why, as a code name (`never_seen`, `process_gave_up`, `stopped`, …; `None`: none given).
    #[serde(default)]
    pub reason: Option<String>,
    /// Why, as the line launch prints (`the target was never seen (LED r 3 mm at 2.7 m: …)`).
    #[serde(default)]
    pub reason_text: Option<String>,
    /// Every process, in launch-file order.
    pub processes: Vec<ProcessSummary>,
}

/// The run as the report shows it (units in the names).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSection {
    /// The launch file.
    pub launch_file: String,
    /// When launch started, seconds since the epoch.
    pub started_unix_s: f64,
    /// The same, UTC, `YYYY-MM-DD hh:mm:ss.sss UTC`.
    pub started_utc: String,
    /// How long the run lasted, ns.
    pub duration_ns: u64,
    /// How long the run lasted, s.
    pub duration_s: f64,
    /// Why it ended.
    pub end_reason: String,
    /// `"success"`/`"failure"` when a process ended the run and said how.
    pub outcome: Option<String>,
    /// Why, as a code name (`never_seen`, `lost`, `process_gave_up`, `stopped`, …).
    #[serde(default)]
    pub reason: Option<String>,
    /// Why, as one line a person can act on.
    #[serde(default)]
    pub reason_text: Option<String>,
}

/// The row groups of the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    /// A process's stage latency (tag `<process>`).
    Stage,
    /// End to end (tags `<process>.e2e` per command, `<process>.e2e_frame` per frame).
    EndToEnd,
    /// A loop period (tag `<process>.period`).
    LoopPeriod,
    /// Any other named histogram.
    Other,
}

/// The thesis figure a row stands next to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThesisReference {
    /// `"vision"` or `"control"`.
    pub loop_name: String,
    /// The thesis's period of that loop, ns.
    pub period_ns: u64,
    /// The same, ms.
    pub period_ms: f64,
}

/// The thesis's reference for a row: the loop the process belongs to (vision: capture, segment,
/// triangulate; control: control, bridge); end to end is the vision feedback path; other named
/// histograms (serial round trip, port write) have none.
pub fn thesis_reference(process: &str, group: Group) -> Option<ThesisReference> {
    let vision = || ThesisReference {
        loop_name: "vision".to_string(),
        period_ns: VISION_PERIOD_NS,
        period_ms: VISION_PERIOD_MS,
    };
    let control = || ThesisReference {
        loop_name: "control".to_string(),
        period_ns: CONTROL_PERIOD_NS,
        period_ms: CONTROL_PERIOD_MS,
    };
    let is = |base: &str| {
        process == base
            || process
                .strip_prefix(base)
                .is_some_and(|rest| rest.starts_with(['-', '_']))
    };
    match group {
        Group::Other => None,
        Group::EndToEnd => Some(vision()),
        Group::Stage | Group::LoopPeriod => {
            if ["capture", "segment", "triangulate"].iter().any(|b| is(b)) {
                Some(vision())
            } else if ["control", "bridge"].iter().any(|b| is(b)) {
                Some(control())
            } else {
                None
            }
        }
    }
}

/// One tag's whole-run figures (every process and restart merged). Quantiles are `None` for a
/// tag with no samples (never NaN).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatencyRow {
    /// The interval-log tag.
    pub tag: String,
    /// The process it belongs to.
    pub process: String,
    /// The histogram within the process: `"stage"`, `"period"` or the named histogram.
    pub histogram: String,
    /// Its group.
    pub group: Group,
    /// For an end-to-end row, the measure's label (`end to end per command`, `… per frame`).
    #[serde(default)]
    pub measure: Option<String>,
    /// Values recorded.
    pub count: u64,
    /// Interval lines merged.
    pub intervals: u64,
    /// Median, ns.
    pub p50_ns: Option<u64>,
    /// 99th percentile, ns.
    pub p99_ns: Option<u64>,
    /// 99.9th percentile, ns.
    pub p999_ns: Option<u64>,
    /// Largest value, ns.
    pub max_ns: Option<u64>,
    /// Mean, ns (for a loop period: count × mean is the time the loop ran, so 1 / mean is
    /// the rate it sustained).
    #[serde(default)]
    pub mean_ns: Option<u64>,
    /// Median, ms.
    pub p50_ms: Option<f64>,
    /// 99th percentile, ms.
    pub p99_ms: Option<f64>,
    /// 99.9th percentile, ms.
    pub p999_ms: Option<f64>,
    /// Largest value, ms.
    pub max_ms: Option<f64>,
    /// The thesis's figure for this row.
    pub thesis: Option<ThesisReference>,
}

/// One interval log read.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct HlogFileSummary {
    /// The file name inside `SESSION/hlog/`.
    pub file: String,
    /// Intervals merged from it.
    pub intervals: u64,
    /// Lines skipped.
    pub bad_lines: u64,
}

/// The latency report of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The run.
    pub run: RunSection,
    /// Stage latencies.
    pub stages: Vec<LatencyRow>,
    /// End-to-end latencies.
    pub end_to_end: Vec<LatencyRow>,
    /// Loop periods.
    pub loop_periods: Vec<LatencyRow>,
    /// Other named histograms.
    pub other: Vec<LatencyRow>,
    /// The processes.
    pub processes: Vec<ProcessSummary>,
    /// The interval logs read.
    pub hlog_files: Vec<HlogFileSummary>,
    /// The merged interval log written.
    pub merged_hlog: String,
    /// What could not be read (file and line).
    pub warnings: Vec<String>,
}

fn new_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, HISTOGRAM_MAX_NS, HISTOGRAM_SIGFIG)
        .expect("constant histogram bounds are valid")
}

/// One interval kept for the merged log: its place in time and its encoded histogram.
struct MergedInterval {
    start_unix_s: f64,
    length_s: f64,
    tag: String,
    max: u64,
    encoded: String,
    /// File index and line, to keep the order of equal start times stable.
    order: (usize, usize),
}

/// Everything read from `SESSION/hlog/`.
#[derive(Default)]
struct Merged {
    /// Tag → (whole-run histogram, intervals merged).
    per_tag: BTreeMap<String, (Histogram<u64>, u64)>,
    intervals: Vec<MergedInterval>,
    files: Vec<HlogFileSummary>,
    warnings: Vec<String>,
}

impl Merged {
    fn warn(&mut self, w: String) {
        tracing::warn!("report: {w}");
        self.warnings.push(w);
    }

    fn read_dir(&mut self, dir: &Path) {
        let entries = match fs::read_dir(dir) {
            Ok(e) => e,
            Err(e) if e.kind() == ErrorKind::NotFound => {
                self.warn(format!(
                    "{}: no interval logs (no process wrote one)",
                    dir.display()
                ));
                return;
            }
            Err(e) => {
                self.warn(format!("{}: {e}", dir.display()));
                return;
            }
        };
        let mut paths: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "hlog") && p.is_file())
            .collect();
        paths.sort();
        for (k, path) in paths.iter().enumerate() {
            self.read_file(k, path);
        }
    }

    fn read_file(&mut self, k: usize, path: &Path) {
        let file = path.file_name().map_or_else(
            || path.display().to_string(),
            |f| f.to_string_lossy().into(),
        );
        let bytes = match fs::read(path) {
            Ok(b) => b,
            Err(e) => {
                self.warn(format!("{}: {e}", path.display()));
                return;
            }
        };
        let mut summary = HlogFileSummary {
            file,
            intervals: 0,
            bad_lines: 0,
        };
        for item in HlogReader::new(&bytes) {
            let iv = match item {
                Ok(iv) => iv,
                Err(bad) => {
                    summary.bad_lines += 1;
                    self.warn(format!(
                        "{} line {}: skipped ({})",
                        path.display(),
                        bad.line,
                        bad.reason
                    ));
                    continue;
                }
            };
            let tag = iv
                .tag
                .as_deref()
                .map_or_else(|| "untagged".to_string(), sanitize_tag);
            let (merged, n) = self
                .per_tag
                .entry(tag.clone())
                .or_insert_with(|| (new_histogram(), 0));
            if let Err(e) = merged.add(&iv.histogram) {
                summary.bad_lines += 1;
                self.warn(format!(
                    "{} line {}: skipped (values outside 1 ns..60 s: {e:?})",
                    path.display(),
                    iv.line
                ));
                continue;
            }
            *n += 1;
            summary.intervals += 1;
            self.intervals.push(MergedInterval {
                start_unix_s: iv.start_unix_s,
                length_s: iv.length_s,
                max: iv.histogram.max(),
                tag,
                encoded: iv.encoded,
                order: (k, iv.line),
            });
        }
        self.files.push(summary);
    }

    /// Writes every interval, sorted by absolute start, into `path` (through a temporary file:
    /// a reader never sees half a log). BaseTime is the earliest of launch's start and every
    /// interval's, so no timestamp is negative.
    fn write(&mut self, path: &Path, run: &RunInfo) -> Result<()> {
        self.intervals.sort_by(|a, b| {
            a.start_unix_s
                .total_cmp(&b.start_unix_s)
                .then(a.order.cmp(&b.order))
        });
        let base_s = self
            .intervals
            .first()
            .map_or(run.started_unix_s, |i| i.start_unix_s)
            .min(run.started_unix_s)
            .max(0.0);
        let base = UNIX_EPOCH + Duration::from_millis((base_s * 1e3).floor() as u64);
        let tmp = path.with_extension("hlog.tmp");
        match fs::remove_file(&tmp) {
            Err(e) if e.kind() != ErrorKind::NotFound => {
                return Err(e).with_context(|| format!("removing {}", tmp.display()));
            }
            _ => {}
        }
        let comment = format!(
            "momac run of {}: every process's interval histograms merged, ns; tags: <process> = stage latency, \
             <process>.period = loop period, <process>.<name> = named histograms; interval start in s since BaseTime",
            run.launch_file.display()
        );
        let mut w = HlogWriter::create(&tmp, &comment, base, 0)
            .with_context(|| format!("creating {}", tmp.display()))?;
        for iv in &self.intervals {
            w.write_encoded_unix(&iv.tag, iv.start_unix_s, iv.length_s, iv.max, &iv.encoded)
                .with_context(|| format!("writing {}", tmp.display()))?;
        }
        w.flush()
            .with_context(|| format!("writing {}", tmp.display()))?;
        drop(w);
        fs::rename(&tmp, path)
            .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
    }
}

/// Splits a tag into (process, histogram within it, group). The process is the longest known
/// process name (sanitized) the tag starts with, else the part before the first `.`.
fn classify(tag: &str, known: &[String]) -> (String, String, Group) {
    let process = known
        .iter()
        .filter(|p| {
            tag == p.as_str()
                || tag
                    .strip_prefix(p.as_str())
                    .is_some_and(|r| r.starts_with('.'))
        })
        .max_by_key(|p| p.len())
        .cloned()
        .unwrap_or_else(|| tag.split('.').next().unwrap_or(tag).to_string());
    let rest = tag[process.len()..].trim_start_matches('.');
    let (histogram, group) = match rest {
        "" => ("stage", Group::Stage),
        PERIOD_SUFFIX => (PERIOD_SUFFIX, Group::LoopPeriod),
        e2e if end_to_end_measure(e2e).is_some() => (e2e, Group::EndToEnd),
        other => (other, Group::Other),
    };
    (process, histogram.to_string(), group)
}

fn row(tag: &str, h: &Histogram<u64>, intervals: u64, known: &[String]) -> LatencyRow {
    let (process, histogram, group) = classify(tag, known);
    let q = |q: f64| (!h.is_empty()).then(|| h.value_at_quantile(q));
    let (p50, p99, p999) = (q(0.50), q(0.99), q(0.999));
    let max = (!h.is_empty()).then(|| h.max());
    let measure = (group == Group::EndToEnd)
        .then(|| end_to_end_measure(&histogram))
        .flatten()
        .map(|m| m.label.to_string());
    LatencyRow {
        tag: tag.to_string(),
        thesis: thesis_reference(&process, group),
        measure,
        process,
        histogram,
        group,
        count: h.len(),
        intervals,
        p50_ns: p50,
        p99_ns: p99,
        p999_ns: p999,
        max_ns: max,
        mean_ns: (!h.is_empty()).then(|| h.mean().round() as u64),
        p50_ms: p50.map(ns_as_ms),
        p99_ms: p99.map(ns_as_ms),
        p999_ms: p999.map(ns_as_ms),
        max_ms: max.map(ns_as_ms),
    }
}

/// `YYYY-MM-DD hh:mm:ss.sss UTC` of a Unix time (civil-from-days, H. Hinnant's algorithm).
fn utc(unix_s: f64) -> String {
    let total_ms = (unix_s.max(0.0) * 1e3).round() as i64;
    let (days, ms_of_day) = (
        total_ms.div_euclid(86_400_000),
        total_ms.rem_euclid(86_400_000),
    );
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    let s = ms_of_day / 1000;
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}.{:03} UTC",
        s / 3600,
        s / 60 % 60,
        s % 60,
        ms_of_day % 1000
    )
}

/// Reads `session_dir/hlog/*.hlog`, merges each tag over every process and restart, writes
/// `session_dir/latency.hlog` (every interval of every file, sorted by absolute start time)
/// and returns the report. Unreadable logs and lines are warnings in the report, not errors;
/// an error is only a merged log that cannot be written.
pub fn build(session_dir: &Path, run: &RunInfo) -> Result<Report> {
    let mut merged = Merged::default();
    merged.read_dir(&session_dir.join(HLOG_DIR));
    let merged_path = session_dir.join(MERGED_HLOG);
    merged.write(&merged_path, run)?;

    let mut known: Vec<String> = run
        .processes
        .iter()
        .map(|p| sanitize_tag(&p.name))
        .collect();
    known.dedup();
    let mut rows: Vec<LatencyRow> = merged
        .per_tag
        .iter()
        .map(|(tag, (h, n))| row(tag, h, *n, &known))
        .collect();
    // Launch-file order (the pipeline's), then processes launch did not start, by name.
    let rank = |p: &str| known.iter().position(|k| k == p).unwrap_or(usize::MAX);
    rows.sort_by(|a, b| {
        (rank(&a.process), &a.process, &a.tag).cmp(&(rank(&b.process), &b.process, &b.tag))
    });
    let take =
        |g: Group| -> Vec<LatencyRow> { rows.iter().filter(|r| r.group == g).cloned().collect() };
    let duration_ns = run.duration.as_nanos().min(u64::MAX as u128) as u64;
    Ok(Report {
        run: RunSection {
            launch_file: run.launch_file.display().to_string(),
            started_unix_s: run.started_unix_s,
            started_utc: utc(run.started_unix_s),
            duration_ns,
            duration_s: run.duration.as_secs_f64(),
            end_reason: run.end_reason.clone(),
            outcome: run.outcome.clone(),
            reason: run.reason.clone(),
            reason_text: run.reason_text.clone(),
        },
        stages: take(Group::Stage),
        end_to_end: take(Group::EndToEnd),
        loop_periods: take(Group::LoopPeriod),
        other: take(Group::Other),
        processes: run.processes.clone(),
        hlog_files: merged.files,
        merged_hlog: merged_path.display().to_string(),
        warnings: merged.warnings,
    })
}

impl Report {
    /// Every latency row, group by group.
    pub fn rows(&self) -> impl Iterator<Item = &LatencyRow> {
        self.stages
            .iter()
            .chain(&self.end_to_end)
            .chain(&self.loop_periods)
            .chain(&self.other)
    }

    /// The row of `tag`.
    pub fn row(&self, tag: &str) -> Option<&LatencyRow> {
        self.rows().find(|r| r.tag == tag)
    }

    /// The report as text: run, the four groups of latency rows (ms, 3 decimals) beside the
    /// thesis's figures, the processes, the logs read and any warnings.
    pub fn text(&self) -> String {
        let mut t = String::new();
        let r = &self.run;
        let _ = writeln!(t, "momac latency report");
        let _ = writeln!(t, "  launch file  {}", r.launch_file);
        let _ = writeln!(
            t,
            "  started      {} (unix {:.3} s)",
            r.started_utc, r.started_unix_s
        );
        let _ = writeln!(t, "  duration     {:.3} s", r.duration_s);
        let _ = writeln!(t, "  ended        {}", r.end_reason);
        if let Some(outcome) = &r.outcome {
            let _ = writeln!(t, "  outcome      {outcome}");
        }
        if let Some(why) = &r.reason_text {
            let _ = writeln!(t, "  reason       {why}");
        }
        let _ = writeln!(t);
        let _ = writeln!(
            t,
            "Thesis (ch. 7, fig 7.11): MOMAC ran vision every 180 ms and control every 60 ms. A loop \
             period matches its figure when the run reproduces the thesis's timing; a latency fits \
             within it."
        );
        let width = self.rows().map(|r| r.tag.len()).max().unwrap_or(0).max(10);
        let groups: [(&str, &[LatencyRow]); 4] = [
            ("Stages (input trace stamp -> output)", &self.stages),
            ("End to end (capture -> on the wire)", &self.end_to_end),
            ("Loop periods", &self.loop_periods),
            ("Other histograms", &self.other),
        ];
        for (title, rows) in groups {
            let _ = writeln!(t);
            let _ = writeln!(t, "{title}, ms");
            if rows.is_empty() {
                let _ = writeln!(t, "  (none)");
                continue;
            }
            // End-to-end rows name their measure after the thesis's figure.
            let measures = rows.iter().any(|r| r.measure.is_some());
            let _ = writeln!(
                t,
                "  {:<width$} {:>9} {:>10} {:>10} {:>10} {:>10}  {}",
                "tag",
                "count",
                "p50",
                "p99",
                "p99.9",
                "max",
                if measures {
                    "thesis          measure"
                } else {
                    "thesis"
                }
            );
            for row in rows {
                let thesis = row.thesis.as_ref().map_or_else(
                    || "\u{2014}".to_string(),
                    |th| format!("{} {} ms", th.loop_name, th.period_ms),
                );
                let thesis = match &row.measure {
                    Some(m) => format!("{thesis:<15} {m}"),
                    None => thesis,
                };
                let cell =
                    |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{v:.3}"));
                if row.count == 0 {
                    let _ = writeln!(
                        t,
                        "  {:<width$} {:>9} {:>43}  {thesis}",
                        row.tag, 0, "no samples"
                    );
                    continue;
                }
                let _ = writeln!(
                    t,
                    "  {:<width$} {:>9} {:>10} {:>10} {:>10} {:>10}  {thesis}",
                    row.tag,
                    row.count,
                    cell(row.p50_ms),
                    cell(row.p99_ms),
                    cell(row.p999_ms),
                    cell(row.max_ms),
                );
            }
            for m in END_TO_END {
                if rows.iter().any(|r| r.measure.as_deref() == Some(m.label)) {
                    let _ = writeln!(t, "  {}: {}", m.label, m.definition);
                }
            }
        }
        let _ = writeln!(t);
        let _ = writeln!(t, "Processes");
        if self.processes.is_empty() {
            let _ = writeln!(t, "  (none)");
        } else {
            let pw = self
                .processes
                .iter()
                .map(|p| p.name.len())
                .max()
                .unwrap_or(0)
                .max(7);
            let sw = self
                .processes
                .iter()
                .map(|p| p.final_state.len())
                .max()
                .unwrap_or(0)
                .max(11);
            let _ = writeln!(
                t,
                "  {:<pw$} {:>6} {:>8}  {:<sw$}  {:<7}  {:>6}  {:>8}  exits",
                "process", "starts", "restarts", "final state", "gave up", "cpu", "peak mem"
            );
            for p in &self.processes {
                let exits = if p.exits.is_empty() {
                    "\u{2014}".to_string()
                } else {
                    p.exits.join("; ")
                };
                let cpu = p
                    .usage
                    .cpu_percent
                    .map_or_else(|| "\u{2014}".to_string(), |c| format!("{c:.1} %"));
                let mem = p.usage.peak_rss_kib.map_or_else(
                    || "\u{2014}".to_string(),
                    |k| format!("{:.1} MB", k as f64 * 1024.0 / 1e6),
                );
                let _ = writeln!(
                    t,
                    "  {:<pw$} {:>6} {:>8}  {:<sw$}  {:<7}  {cpu:>6}  {mem:>8}  {exits}",
                    p.name,
                    p.starts,
                    p.restarts,
                    p.final_state,
                    if p.gave_up { "yes" } else { "no" },
                );
            }
        }
        let _ = writeln!(t);
        let intervals: u64 = self.hlog_files.iter().map(|f| f.intervals).sum();
        let bad: u64 = self.hlog_files.iter().map(|f| f.bad_lines).sum();
        let _ = writeln!(
            t,
            "Interval logs: {} file(s), {intervals} interval(s) merged, {bad} line(s) skipped -> {}",
            self.hlog_files.len(),
            self.merged_hlog
        );
        if !self.warnings.is_empty() {
            let _ = writeln!(t, "Warnings");
            for w in &self.warnings {
                let _ = writeln!(t, "  {w}");
            }
        }
        t
    }

    /// The report as JSON (the same fields; ns as integers, ms as numbers, `null` for the
    /// quantiles of a tag with no samples).
    pub fn json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("the report serializes (string keys, finite numbers)")
    }

    /// Writes `report.txt` and `report.json` into the session folder.
    pub fn write(&self, session_dir: &Path) -> Result<()> {
        let txt = session_dir.join(REPORT_TXT);
        fs::write(&txt, self.text()).with_context(|| format!("writing {}", txt.display()))?;
        let json = session_dir.join(REPORT_JSON);
        let mut body = serde_json::to_string_pretty(&self.json())?;
        body.push('\n');
        fs::write(&json, body).with_context(|| format!("writing {}", json.display()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::msg::{E2E_PER_COMMAND, E2E_PER_FRAME};
    use std::time::SystemTime;

    /// A deterministic pseudo-random stream (xorshift64*), so the test needs no `rand`.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
        }
        /// Log-uniform between `lo` and `hi` ns: a latency-like spread over decades.
        fn latency(&mut self, lo: u64, hi: u64) -> u64 {
            let u = (self.next() >> 11) as f64 / (1u64 << 53) as f64;
            ((lo as f64) * ((hi as f64) / (lo as f64)).powf(u)) as u64
        }
    }

    fn temp_dir(name: &str) -> PathBuf {
        let nanos = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap()
            .as_nanos();
        let d = std::env::temp_dir().join(format!(
            "momac_report_{name}_{}_{nanos}",
            std::process::id()
        ));
        fs::create_dir_all(d.join(HLOG_DIR)).unwrap();
        d
    }

    fn summary(name: &str, starts: u32) -> ProcessSummary {
        ProcessSummary {
            name: name.to_string(),
            starts,
            restarts: starts - 1,
            exits: (1..starts)
                .map(|_| "signal 9 (SIGKILL)".to_string())
                .collect(),
            final_state: "stopped".to_string(),
            gave_up: false,
            usage: ProcessUsage::default(),
        }
    }

    fn run_info(processes: Vec<ProcessSummary>) -> RunInfo {
        RunInfo {
            launch_file: PathBuf::from("config/sim.launch.toml"),
            started_unix_s: 1_700_000_000.0,
            duration: Duration::from_millis(12_345),
            end_reason: "run done (bridge)".to_string(),
            outcome: None,
            reason: Some("never_seen".to_string()),
            reason_text: Some("the target was never seen (LED r 3 mm at 2.7 m)".to_string()),
            processes,
        }
    }

    /// Writes one process's log: `shape.0` one-second intervals from `start_s` (unix), each
    /// with `shape.1` values per tag, recording every value also into `direct[tag]`.
    fn write_process_log(
        session: &Path,
        file: &str,
        start_s: u64,
        tags: &[(&str, u64, u64)],
        shape: (u64, usize),
        rng: &mut Rng,
        direct: &mut BTreeMap<String, Histogram<u64>>,
    ) -> PathBuf {
        let (periods, per_period) = shape;
        let path = session.join(HLOG_DIR).join(file);
        let wall = UNIX_EPOCH + Duration::from_secs(start_s);
        let mono0 = 1_000_000_000;
        let mut w = HlogWriter::create(&path, file, wall, mono0).unwrap();
        for k in 0..periods {
            let (a, b) = (mono0 + k * 1_000_000_000, mono0 + (k + 1) * 1_000_000_000);
            for &(tag, lo, hi) in tags {
                let mut h = new_histogram();
                for _ in 0..per_period {
                    let v = rng.latency(lo, hi);
                    h.record(v).unwrap();
                    direct
                        .entry(tag.to_string())
                        .or_insert_with(new_histogram)
                        .record(v)
                        .unwrap();
                }
                w.write_interval(tag, &h, a, b).unwrap();
            }
        }
        w.flush().unwrap();
        path
    }

    /// Two processes, one of them restarted (two files), merge into counts that add up and
    /// quantiles equal to one histogram built directly from every value; the merged log holds
    /// every interval in time order; a truncated last line is skipped with file and line.
    #[test]
    fn logs_of_processes_and_restarts_merge_into_the_direct_histogram() {
        let session = temp_dir("merge");
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let mut direct = BTreeMap::new();
        let seg = [
            ("segment", 2_000_000, 40_000_000),
            ("segment.period", 170_000_000, 190_000_000),
        ];
        let bridge = [
            ("bridge", 20_000, 900_000),
            ("bridge.e2e", 20_000_000, 120_000_000),
            ("bridge.e2e_frame", 15_000_000, 100_000_000),
            ("bridge.ack_rtt", 6_000_000, 15_000_000),
            ("bridge.period", 55_000_000, 65_000_000),
        ];
        let t0 = 1_700_000_001;
        write_process_log(
            &session,
            "segment.100.hlog",
            t0,
            &seg,
            (6, 50),
            &mut rng,
            &mut direct,
        );
        write_process_log(
            &session,
            "bridge.101.hlog",
            t0,
            &bridge,
            (3, 40),
            &mut rng,
            &mut direct,
        );
        // The restart: a new pid, a new file, later on the same time base.
        let restarted = write_process_log(
            &session,
            "bridge.205.hlog",
            t0 + 4,
            &bridge,
            (2, 40),
            &mut rng,
            &mut direct,
        );
        // Killed mid-write: a last line cut short (not counted in `direct`).
        let mut text = fs::read_to_string(&restarted).unwrap();
        let lines = text.lines().count();
        text.push_str("Tag=bridge,6.000,1.000,900000.000,HISTFAAAAC");
        fs::write(&restarted, text).unwrap();
        fs::write(session.join(HLOG_DIR).join("notes.txt"), "not a log").unwrap();

        let run = run_info(vec![summary("segment", 1), summary("bridge", 2)]);
        let report = build(&session, &run).unwrap();

        assert_eq!(report.hlog_files.len(), 3);
        assert_eq!(report.warnings.len(), 1, "{:?}", report.warnings);
        let w = &report.warnings[0];
        assert!(
            w.contains("bridge.205.hlog") && w.contains(&format!("line {}", lines + 1)),
            "{w}"
        );
        assert_eq!(
            report.hlog_files.iter().map(|f| f.bad_lines).sum::<u64>(),
            1
        );

        assert_eq!(report.rows().count(), direct.len());
        for (tag, h) in &direct {
            let row = report.row(tag).unwrap_or_else(|| panic!("no row {tag}"));
            assert_eq!(row.count, h.len(), "{tag}");
            assert_eq!(row.p50_ns, Some(h.value_at_quantile(0.5)), "{tag}");
            assert_eq!(row.p99_ns, Some(h.value_at_quantile(0.99)), "{tag}");
            assert_eq!(row.p999_ns, Some(h.value_at_quantile(0.999)), "{tag}");
            assert_eq!(row.max_ns, Some(h.max()), "{tag}");
            assert_eq!(row.p99_ms, Some(h.value_at_quantile(0.99) as f64 / 1e6));
        }
        assert_eq!(report.row("bridge").unwrap().count, 5 * 40);
        assert_eq!(report.row("bridge").unwrap().intervals, 5);
        assert_eq!(report.row("segment").unwrap().count, 6 * 50);

        let names = |rows: &[LatencyRow]| rows.iter().map(|r| r.tag.clone()).collect::<Vec<_>>();
        assert_eq!(names(&report.stages), ["segment", "bridge"]);
        assert_eq!(
            names(&report.end_to_end),
            ["bridge.e2e", "bridge.e2e_frame"]
        );
        let measures: Vec<_> = report
            .end_to_end
            .iter()
            .map(|r| r.measure.clone())
            .collect();
        assert_eq!(
            measures,
            [
                Some(E2E_PER_COMMAND.label.to_string()),
                Some(E2E_PER_FRAME.label.to_string())
            ]
        );
        assert!(report.stages.iter().all(|r| r.measure.is_none()));
        assert_eq!(
            names(&report.loop_periods),
            ["segment.period", "bridge.period"]
        );
        assert_eq!(names(&report.other), ["bridge.ack_rtt"]);

        // The merged log: every interval, sorted by absolute start, same per-tag counts.
        let merged = momac_harness::read_hlog(&fs::read(session.join(MERGED_HLOG)).unwrap());
        assert!(merged.bad_lines.is_empty(), "{:?}", merged.bad_lines);
        assert_eq!(merged.intervals.len(), 6 * 2 + 3 * 5 + 2 * 5);
        assert!(
            merged
                .intervals
                .windows(2)
                .all(|w| w[0].start_unix_s <= w[1].start_unix_s)
        );
        assert_eq!(merged.intervals[0].start_unix_s, t0 as f64);
        let last = merged.intervals.last().unwrap();
        assert_eq!(last.start_unix_s, (t0 + 5) as f64);
        for (tag, h) in &direct {
            let mut m = new_histogram();
            for iv in merged
                .intervals
                .iter()
                .filter(|i| i.tag.as_deref() == Some(tag))
            {
                m.add(&iv.histogram).unwrap();
            }
            assert_eq!(&m, h, "{tag}");
        }
        fs::remove_dir_all(&session).unwrap();
    }

    #[test]
    fn the_text_has_the_rows_processes_and_thesis_references() {
        let session = temp_dir("text");
        let mut rng = Rng(7);
        let mut direct = BTreeMap::new();
        let tags = [
            ("control", 10_000, 50_000),
            ("control.period", 59_000_000, 61_000_000),
            ("capture.period", 179_000_000, 181_000_000),
            ("sim.period", 1_000_000, 2_000_000),
            ("bridge.e2e", 20_000_000, 90_000_000),
            ("bridge.e2e_frame", 10_000_000, 60_000_000),
        ];
        write_process_log(
            &session,
            "x.1.hlog",
            1_700_000_000,
            &tags,
            (2, 10),
            &mut rng,
            &mut direct,
        );
        let mut run = run_info(vec![summary("capture", 1), summary("control", 3)]);
        run.processes[1].gave_up = true;
        run.processes[1].exits = vec!["exit 1".into(), "killed: no heartbeat for 1.5 s".into()];
        let report = build(&session, &run).unwrap();
        let text = report.text();
        for want in [
            "180 ms",
            "60 ms",
            "config/sim.launch.toml",
            "2023-11-14 22:13:20.000 UTC",
            "12.345 s",
            "run done (bridge)",
            "exit 1; killed: no heartbeat for 1.5 s",
        ] {
            assert!(text.contains(want), "missing {want:?} in\n{text}");
        }
        // The first line starting with `tag` (a latency row comes before the processes table).
        let lines = |tag: &str| -> Vec<String> {
            let l: Vec<String> = text
                .lines()
                .filter(|l| l.split_whitespace().next() == Some(tag))
                .map(str::to_string)
                .collect();
            assert!(!l.is_empty(), "no line for {tag} in\n{text}");
            l
        };
        let line = |tag: &str| lines(tag)[0].clone();
        assert!(line("capture.period").ends_with("vision 180 ms"), "{text}");
        assert!(line("control.period").ends_with("control 60 ms"), "{text}");
        assert!(line("control").ends_with("control 60 ms"), "{text}");
        assert!(line("sim.period").ends_with('\u{2014}'), "{text}");
        // Both end-to-end measures, each under its label and defined below the rows.
        for m in END_TO_END {
            let tag = format!("bridge.{}", m.histogram);
            assert!(line(&tag).ends_with(m.label), "{tag} in\n{text}");
            assert!(
                text.contains(&format!("  {}: {}", m.label, m.definition)),
                "{text}"
            );
        }
        let p99 = report.row("control.period").unwrap().p99_ms.unwrap();
        assert!(
            line("control.period").contains(&format!("{p99:.3}")),
            "{text}"
        );
        let process_row = lines("control").last().unwrap().clone();
        let cells: Vec<&str> = process_row.split_whitespace().collect();
        assert_eq!(
            cells[..5],
            ["control", "3", "2", "stopped", "yes"],
            "{text}"
        );
        assert!(!text.contains("NaN"));
        fs::remove_dir_all(&session).unwrap();
    }

    #[test]
    fn the_json_round_trips_and_names_its_units() {
        let session = temp_dir("json");
        let mut rng = Rng(11);
        let mut direct = BTreeMap::new();
        let tags = [
            ("bridge.e2e", 1_000_000, 90_000_000),
            ("triangulate", 5_000, 80_000),
        ];
        write_process_log(
            &session,
            "b.1.hlog",
            1_700_000_000,
            &tags,
            (3, 20),
            &mut rng,
            &mut direct,
        );
        let report = build(&session, &run_info(vec![summary("bridge", 1)])).unwrap();
        let json = report.json();
        let back: Report = serde_json::from_value(json.clone()).unwrap();
        assert_eq!(back, report);
        let text = serde_json::to_string(&json).unwrap();
        assert_eq!(serde_json::from_str::<Report>(&text).unwrap(), report);
        let e2e = &json["end_to_end"][0];
        assert_eq!(e2e["tag"], "bridge.e2e");
        assert_eq!(e2e["group"], "end_to_end");
        assert!(e2e["p99_ns"].is_u64());
        assert_eq!(
            e2e["p99_ns"].as_u64(),
            Some(direct["bridge.e2e"].value_at_quantile(0.99))
        );
        assert!(e2e["p99_ms"].is_f64());
        assert_eq!(e2e["thesis"]["period_ns"], VISION_PERIOD_NS);
        assert_eq!(json["stages"][0]["tag"], "triangulate");
        assert_eq!(json["stages"][0]["thesis"]["loop_name"], "vision");
        assert_eq!(json["run"]["duration_ns"], 12_345_000_000u64);
        assert_eq!(json["run"]["reason"], "never_seen");
        assert!(
            report
                .text()
                .contains("  reason       the target was never seen (LED r 3 mm"),
            "{}",
            report.text()
        );

        report.write(&session).unwrap();
        let on_disk: Report =
            serde_json::from_str(&fs::read_to_string(session.join(REPORT_JSON)).unwrap()).unwrap();
        assert_eq!(on_disk, report);
        assert_eq!(
            fs::read_to_string(session.join(REPORT_TXT)).unwrap(),
            report.text()
        );
        fs::remove_dir_all(&session).unwrap();
    }

    /// A run where no process wrote a log still gets a report (and an empty merged log), and
    /// a tag without samples shows as such, never as NaN.
    #[test]
    fn no_logs_and_empty_tags_are_reported_plainly() {
        let session = temp_dir("empty");
        fs::remove_dir_all(session.join(HLOG_DIR)).unwrap();
        let report = build(&session, &run_info(vec![])).unwrap();
        assert_eq!(report.rows().count(), 0);
        assert!(
            report.warnings[0].contains("no interval logs"),
            "{:?}",
            report.warnings
        );
        assert!(session.join(MERGED_HLOG).is_file());
        assert!(report.text().contains("(none)"));

        // An interval with an empty histogram (another tool's log): a row with no samples.
        fs::create_dir_all(session.join(HLOG_DIR)).unwrap();
        let mut w = HlogWriter::create(
            &session.join(HLOG_DIR).join("e.1.hlog"),
            "e",
            UNIX_EPOCH + Duration::from_secs(1_700_000_000),
            0,
        )
        .unwrap();
        w.write_interval("control.period", &new_histogram(), 0, 1_000_000_000)
            .unwrap();
        w.flush().unwrap();
        drop(w);
        let report = build(&session, &run_info(vec![])).unwrap();
        let row = report.row("control.period").unwrap();
        assert_eq!((row.count, row.p99_ns, row.p99_ms), (0, None, None));
        let text = report.text();
        assert!(
            text.contains("no samples") && !text.contains("NaN"),
            "{text}"
        );
        assert!(report.json()["loop_periods"][0]["p99_ns"].is_null());
        fs::remove_dir_all(&session).unwrap();
    }

    #[test]
    fn tags_are_classified_by_known_process_names() {
        let known = vec!["bridge".to_string(), "my.cam".to_string()];
        assert_eq!(
            classify("bridge", &known),
            ("bridge".into(), "stage".into(), Group::Stage)
        );
        assert_eq!(
            classify("bridge.period", &known),
            ("bridge".into(), "period".into(), Group::LoopPeriod)
        );
        assert_eq!(classify("bridge.e2e", &known).2, Group::EndToEnd);
        assert_eq!(classify("bridge.e2e_frame", &known).2, Group::EndToEnd);
        assert_eq!(classify("bridge.port_write", &known).2, Group::Other);
        assert_eq!(
            classify("my.cam.period", &known),
            ("my.cam".into(), "period".into(), Group::LoopPeriod)
        );
        assert_eq!(
            classify("sim.period", &known),
            ("sim".into(), "period".into(), Group::LoopPeriod)
        );
        assert_eq!(
            thesis_reference("capture-left", Group::LoopPeriod)
                .unwrap()
                .period_ns,
            VISION_PERIOD_NS
        );
        assert_eq!(
            thesis_reference("bridge", Group::Stage).unwrap().period_ns,
            CONTROL_PERIOD_NS
        );
        assert_eq!(thesis_reference("bridge", Group::Other), None);
        assert_eq!(thesis_reference("capturex", Group::Stage), None);
        assert_eq!(utc(0.0), "1970-01-01 00:00:00.000 UTC");
        assert_eq!(utc(951_782_400.5), "2000-02-29 00:00:00.500 UTC");
    }
}
