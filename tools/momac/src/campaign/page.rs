//! `campaign.json` and `campaign.html`: what the campaign found.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::generate::Params;
use super::runner::{Outcome, RunResult};
use super::stats::{Percentiles, Z_95, percentiles, wilson_interval};

/// The campaign file.
pub const CAMPAIGN_JSON: &str = "campaign.json";
/// The page.
pub const CAMPAIGN_HTML: &str = "campaign.html";

/// `campaign.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Campaign {
    /// `--seed` (`None` with `--scenarios`).
    pub seed: Option<u64>,
    /// The distribution file (`None` with `--scenarios`).
    pub distribution: Option<PathBuf>,
    /// `--scenarios DIR`.
    pub scenarios_dir: Option<PathBuf>,
    /// The launch file.
    pub launch: PathBuf,
    /// Runs at once.
    pub jobs: usize,
    /// `--kill-every`, s.
    pub kill_every_s: Option<f64>,
    /// Whether the runs were recorded.
    pub record: bool,
    /// When the campaign started, UTC.
    pub started_utc: String,
    /// Its wall time, s.
    pub wall_s: f64,
    /// The figures.
    pub summary: Summary,
    /// Every scenario, in index order.
    pub scenarios: Vec<Entry>,
}

/// The campaign's figures.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Scenarios run.
    pub scenarios: usize,
    /// Gripped.
    pub gripped: usize,
    /// Ended without a grip.
    pub failed: usize,
    /// Could not be run.
    pub errors: usize,
    /// `gripped / scenarios` (`None` for none).
    pub grip_rate: Option<f64>,
    /// Its 95 % Wilson score interval.
    pub grip_rate_95: Option<[f64; 2]>,
    /// Time to grip over the gripped scenarios, s.
    pub time_to_grip_s: Option<Percentiles>,
    /// Scenarios not gripped, by reason.
    pub failures_by_reason: BTreeMap<String, usize>,
}

/// One scenario in `campaign.json`: the scenario and how its run went (the run's fields
/// inline).
#[derive(Debug, Clone, Serialize)]
pub struct Entry {
    /// The scenario file.
    pub file: PathBuf,
    /// Its seed (generated scenarios).
    pub seed: Option<u64>,
    /// What it was.
    pub parameters: Params,
    /// How it went.
    #[serde(flatten)]
    pub run: RunResult,
}

impl Entry {
    /// The entry of a run.
    pub fn new(file: PathBuf, seed: Option<u64>, parameters: Params, run: RunResult) -> Self {
        Self {
            file,
            seed,
            parameters,
            run,
        }
    }
}

/// The figures of a set of entries.
pub fn summarize(entries: &[Entry]) -> Summary {
    let n = entries.len();
    let gripped = entries
        .iter()
        .filter(|e| e.run.outcome == Outcome::Gripped)
        .count();
    let errors = entries
        .iter()
        .filter(|e| e.run.outcome == Outcome::Error)
        .count();
    let times: Vec<f64> = entries
        .iter()
        .filter(|e| e.run.outcome == Outcome::Gripped)
        .filter_map(|e| e.run.time_to_grip_s)
        .collect();
    let mut failures_by_reason = BTreeMap::new();
    for e in entries.iter().filter(|e| e.run.outcome != Outcome::Gripped) {
        *failures_by_reason.entry(e.run.reason.clone()).or_insert(0) += 1;
    }
    Summary {
        scenarios: n,
        gripped,
        failed: n - gripped - errors,
        errors,
        grip_rate: (n > 0).then(|| gripped as f64 / n as f64),
        grip_rate_95: wilson_interval(gripped as u64, n as u64, Z_95).map(|(a, b)| [a, b]),
        time_to_grip_s: percentiles(&times),
        failures_by_reason,
    }
}

/// Writes `campaign.json` and `campaign.html` into `out`.
pub fn write(out: &Path, c: &Campaign) -> std::io::Result<()> {
    let json = serde_json::to_string_pretty(c).map_err(std::io::Error::other)?;
    std::fs::write(out.join(CAMPAIGN_JSON), json + "\n")?;
    std::fs::write(out.join(CAMPAIGN_HTML), html(out, c))
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn pct(v: f64) -> String {
    format!("{:.1} %", 100.0 * v)
}

/// A path as a link relative to the page's folder when it is inside it.
fn href(out: &Path, p: &Path) -> String {
    let out_abs = std::path::absolute(out).unwrap_or_else(|_| out.to_path_buf());
    let p_abs = std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    p_abs
        .strip_prefix(&out_abs)
        .map(Path::to_path_buf)
        .unwrap_or(p_abs)
        .display()
        .to_string()
}

/// The page: the grip rate with its interval, time-to-grip percentiles, failures by reason,
/// and every scenario with a link to each kept (failed) session.
fn html(out: &Path, c: &Campaign) -> String {
    let s = &c.summary;
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>momac campaign</title>\n<style>\
         body{{font-family:sans-serif;margin:2em;max-width:72em}}\
         table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 6px;text-align:right}}\
         td.l,th.l{{text-align:left}}.gripped{{color:#070}}.failed{{color:#a00}}.error{{color:#a60}}\
         .big{{font-size:1.6em}}</style></head><body>\n<h1>momac campaign</h1>\n"
    );
    let source = match (&c.distribution, &c.scenarios_dir, c.seed) {
        (_, Some(dir), _) => format!(
            "scenarios from <code>{}</code>",
            esc(&dir.display().to_string())
        ),
        (Some(d), _, Some(seed)) => format!(
            "{} scenarios from <code>{}</code>, seed {seed}",
            s.scenarios,
            esc(&d.display().to_string())
        ),
        _ => String::new(),
    };
    let _ = writeln!(
        h,
        "<p>{source}; launch file <code>{}</code>; {} at once; {}{}; started {} UTC, {:.0} s.</p>",
        esc(&c.launch.display().to_string()),
        c.jobs,
        c.kill_every_s
            .map_or("no kills".to_string(), |k| format!("kill -9 every {k} s")),
        if c.record { ", recorded" } else { "" },
        esc(&c.started_utc),
        c.wall_s
    );
    let rate = match (s.grip_rate, s.grip_rate_95) {
        (Some(r), Some([lo, hi])) => format!(
            "<span class=\"big\">{} gripped</span> ({} of {}), 95 % confidence interval {} – {} (Wilson)",
            pct(r),
            s.gripped,
            s.scenarios,
            pct(lo),
            pct(hi)
        ),
        _ => "no scenarios".into(),
    };
    let _ = writeln!(h, "<h2>Grip rate</h2>\n<p>{rate}</p>");
    let _ = writeln!(h, "<h2>Time to grip</h2>");
    match &s.time_to_grip_s {
        Some(p) => {
            let _ = writeln!(
                h,
                "<table><tr><th>p50</th><th>p90</th><th>max</th></tr>\
                 <tr><td>{:.1} s</td><td>{:.1} s</td><td>{:.1} s</td></tr></table>\
                 <p>Sim time from the scenario's start to the grasp that held, over the {} gripped scenarios.</p>",
                p.p50, p.p90, p.max, s.gripped
            );
        }
        None => {
            let _ = writeln!(h, "<p>Nothing gripped.</p>");
        }
    }
    let _ = writeln!(h, "<h2>Failures by reason</h2>");
    if s.failures_by_reason.is_empty() {
        let _ = writeln!(h, "<p>None.</p>");
    } else {
        let _ = writeln!(
            h,
            "<table><tr><th class=\"l\">reason</th><th>scenarios</th></tr>"
        );
        for (reason, n) in &s.failures_by_reason {
            let _ = writeln!(
                h,
                "<tr><td class=\"l\">{}</td><td>{n}</td></tr>",
                esc(reason)
            );
        }
        let _ = writeln!(h, "</table>");
    }
    let _ = writeln!(
        h,
        "<h2>Scenarios</h2>\n<table><tr><th>#</th><th class=\"l\">outcome</th><th class=\"l\">reason</th>\
         <th>grip s</th><th class=\"l\">motion</th><th>mm/s</th><th>distance mm</th><th>bearing °</th>\
         <th>height mm</th><th>radius mm</th><th class=\"l\">profile</th><th>kills</th>\
         <th class=\"l\">scenario</th><th class=\"l\">session</th></tr>"
    );
    for e in &c.scenarios {
        let p = &e.parameters;
        let class = match e.run.outcome {
            Outcome::Gripped => "gripped",
            Outcome::Failed => "failed",
            Outcome::Error => "error",
        };
        let session = e.run.session.as_ref().map_or(String::new(), |s| {
            let link = href(out, s);
            format!("<a href=\"{}\">{}</a>", esc(&link), esc(&link))
        });
        let file = href(out, &e.file);
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td class=\"l {class}\">{class}</td><td class=\"l\">{}</td><td>{}</td>\
             <td class=\"l\">{}</td><td>{:.1}</td><td>{:.0}</td><td>{:.1}</td><td>{:.0}</td><td>{:.1}</td>\
             <td class=\"l\">{}</td><td>{}</td><td class=\"l\"><a href=\"{}\">{}</a></td><td class=\"l\">{session}</td></tr>",
            e.run.index,
            esc(&e.run.reason),
            e.run
                .time_to_grip_s
                .map_or(String::new(), |t| format!("{t:.1}")),
            p.motion.kind(),
            p.motion.speed_mm_s(),
            p.distance_mm,
            p.bearing_deg,
            p.target_mm[2],
            p.radius_mm,
            esc(p.camera_profile.as_deref().unwrap_or("default")),
            e.run.kills.len(),
            esc(&file),
            esc(&file),
        );
    }
    let _ = writeln!(h, "</table>\n</body></html>");
    h
}
