//! `momac report SESSION`: one self-contained HTML page a person would rather look
//! at than a table — the thesis's figures redrawn from a recording, and a summary at the top.
//!
//! - the platform's trajectory on the floor with the target (thesis fig 7.9, 7.13, 7.22a);
//! - the end effector in the arm plane (7.22b) and the platform's error dynamics (7.10, 7.22c);
//! - both wheels and both links: reference, actual and control effort (7.22d–g);
//! - the sequencer phase, per-stage latency, end to end per command and per frame (7.11; named
//!   as in launch's report) and the vision and control periods against the thesis's 180 ms and
//!   60 ms;
//! - a summary: outcome, time to grip, restarts, drops, what the recorder missed.
//!
//! A session without `/sim/world` (a real robot) gets the figures it has data for and a note
//! in place of the truth-only ones; an empty topic gives a "no data" note, never a panic.
//!
//! ```no_run
//! let summary = momac_offline::report::write_report(std::path::Path::new("runs/2024-05-01"), None)?;
//! println!("{} ({} figures)", summary.path.display(), summary.figures.len());
//! # Ok::<(), momac_offline::report::ReportError>(())
//! ```

mod analysis;
pub mod chart;
mod figures;
mod html;
mod load;

use std::path::{Path, PathBuf};

use crate::progress::Progress;
use momac_recording_file::RecordingError;

/// What [`write_report`] wrote and found.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportSummary {
    /// The HTML page written.
    pub path: PathBuf,
    /// The figure titles, in page order (every figure, plotted or not).
    pub figures: Vec<String>,
    /// The titles of the figures shown as a note instead of a plot (no data for them).
    pub skipped: Vec<String>,
    /// `success`, `failure`, or how the outcome is unknown (from the `run_done` heartbeat).
    pub outcome: String,
    /// Why, as one line: what the process that ended the run announced, else what launch
    /// wrote in the session's `report.json` (a process given up, a Ctrl-C).
    pub reason: Option<String>,
    /// Seconds from the first message to the grip (world truth's `grasped`, else the first
    /// command in phase `gripped`).
    pub time_to_grip_s: Option<f64>,
    /// Messages read, all topics.
    pub messages: u64,
    /// Seconds from the first to the last message.
    pub duration_s: f64,
    /// Process restarts: distinct pids per process minus one, summed.
    pub restarts: u64,
    /// Messages the processes dropped: each pid's last `dropped`, summed.
    pub drops: u64,
    /// Messages the recorder missed (its last `/recorder/missed`), all topics.
    pub recorder_missed: u64,
    /// Median end-to-end latency per command ([`momac_types::msg::E2E_PER_COMMAND`]), ms
    /// (capture → bridge, or → control without bridge stamps).
    pub e2e_per_command_p50_ms: Option<f64>,
    /// Commands in it.
    pub e2e_per_command_samples: usize,
    /// Median end-to-end latency per frame ([`momac_types::msg::E2E_PER_FRAME`]), ms.
    pub e2e_per_frame_p50_ms: Option<f64>,
    /// Frames in it.
    pub e2e_per_frame_samples: usize,
    /// Whether the end-to-end latency reaches the bridge (telemetry carried bridge stamps).
    pub bridge_stamped: bool,
    /// Whether the session has world truth (`/sim/world`).
    pub has_world_truth: bool,
}

/// Why a report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The recording could not be read (the cause names the file).
    #[error("report: reading the recording {}: {source}", path.display())]
    Read {
        /// The session given.
        path: PathBuf,
        /// The cause.
        #[source]
        source: RecordingError,
    },
    /// The page could not be written.
    #[error("report: writing {}: {source}", path.display())]
    Write {
        /// The page's path.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

/// Where the page goes by default: `SESSION/report-recording.html` for a folder, `<stem>.html`
/// beside a file.
pub fn default_output(session: &Path) -> PathBuf {
    if session.is_file() {
        let stem = session
            .file_stem()
            .map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned());
        session.with_file_name(format!("{stem}.html"))
    } else {
        session.join("report-recording.html")
    }
}

/// The reason launch wrote in a session folder's `report.json` (`run.reason_text`), if any:
/// launch's own reasons (a required process given up, a Ctrl-C) are in no recorded heartbeat.
fn launch_reason(session: &Path) -> Option<String> {
    let text = std::fs::read_to_string(session.join("report.json")).ok()?;
    let json: serde_json::Value = serde_json::from_str(&text).ok()?;
    json["run"]["reason_text"]
        .as_str()
        .filter(|r| !r.is_empty())
        .map(str::to_owned)
}

/// Reads the session at `session` (a folder holding the recording files, in it or in its
/// `recording/` subfolder, or one `.mcap`) and writes its report to `out` (default:
/// [`default_output`]).
pub fn write_report(session: &Path, out: Option<&Path>) -> Result<ReportSummary, ReportError> {
    write_report_with_progress(session, out, &mut Progress::hidden())
}

/// [`write_report`] advancing `progress` by the messages read.
pub fn write_report_with_progress(
    session: &Path,
    out: Option<&Path>,
    progress: &mut Progress,
) -> Result<ReportSummary, ReportError> {
    let rec = load::load(session, progress).map_err(|source| ReportError::Read {
        path: session.to_owned(),
        source,
    })?;
    let geo = analysis::Geometry::of(&rec);
    let mut summary = analysis::Summary::of(&rec);
    if summary.reason.is_none() {
        summary.reason = launch_reason(session);
    }
    let lat = analysis::Latencies::of(&rec);
    let (vision_ms, control_ms) = analysis::periods_ms(&rec);
    let figs = figures::all(&figures::Inputs {
        rec: &rec,
        geo: &geo,
        lat: &lat,
        vision_ms: &vision_ms,
        control_ms: &control_ms,
    });
    let session_name = session.display().to_string();
    let page = html::page(&html::Page {
        session: &session_name,
        rec: &rec,
        summary: &summary,
        lat: &lat,
        vision_ms: &vision_ms,
        control_ms: &control_ms,
        figures: &figs,
        geometry: &geo.source,
    });
    let path = out.map_or_else(|| default_output(session), Path::to_owned);
    std::fs::write(&path, page).map_err(|source| ReportError::Write {
        path: path.clone(),
        source,
    })?;
    Ok(ReportSummary {
        path,
        figures: figs.iter().map(|f| f.title.to_owned()).collect(),
        skipped: figs
            .iter()
            .filter(|f| matches!(f.body, figures::Body::Note(_)))
            .map(|f| f.title.to_owned())
            .collect(),
        outcome: summary.outcome.clone(),
        reason: summary.reason.clone(),
        time_to_grip_s: summary.time_to_grip_s,
        messages: rec.messages,
        duration_s: rec.duration_s,
        restarts: summary.restarts(),
        drops: summary.drops(),
        recorder_missed: summary.missed_total(),
        e2e_per_command_p50_ms: analysis::quantile(&lat.e2e_per_command, 0.5),
        e2e_per_command_samples: lat.e2e_per_command.len(),
        e2e_per_frame_p50_ms: analysis::quantile(&lat.e2e_per_frame, 0.5),
        e2e_per_frame_samples: lat.e2e_per_frame.len(),
        bridge_stamped: lat.bridge_stamped,
        has_world_truth: !rec.world.is_empty(),
    })
}
