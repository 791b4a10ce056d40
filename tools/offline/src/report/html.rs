//! The page: one self-contained HTML file (inline SVG and CSS, nothing fetched), the summary
//! tables at the top, then each figure with its caption.

use std::fmt::Write as _;

use momac_types::display::ms_1dp_unit_or_dash;
use momac_types::thesis::{CONTROL_PERIOD_MS, VISION_PERIOD_MS};

use super::analysis::{Latencies, Summary, quantile};
use super::figures::{Body, Figure};
use super::load::Recording;

/// Everything the page shows.
pub(crate) struct Page<'a> {
    /// The session's path as given.
    pub session: &'a str,
    /// The recording.
    pub rec: &'a Recording,
    /// The summary numbers.
    pub summary: &'a Summary,
    /// Latencies.
    pub lat: &'a Latencies,
    /// Vision periods, ms.
    pub vision_ms: &'a [f64],
    /// Control periods, ms.
    pub control_ms: &'a [f64],
    /// The figures, in order.
    pub figures: &'a [Figure],
    /// Where the robot geometry and `d_r` came from.
    pub geometry: &'a str,
}

/// `s` with `& < > "` escaped, for text and attribute values.
pub(crate) fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            c => out.push(c),
        }
    }
    out
}

const STYLE: &str = "
body { font-family: system-ui, -apple-system, 'Segoe UI', 'DejaVu Sans', sans-serif;
       font-size: 17px; line-height: 1.45; color: #222; max-width: 1160px; margin: 2em auto;
       padding: 0 1em; }
h1 { font-size: 1.8em; margin-bottom: 0.2em; }
h2 { font-size: 1.3em; margin-top: 2.2em; border-bottom: 1px solid #ddd; padding-bottom: 0.2em; }
.sub { color: #666; margin-top: 0; }
table { border-collapse: collapse; margin: 0.8em 0 1.2em; font-size: 0.95em; }
th, td { border: 1px solid #d0d0d0; padding: 0.3em 0.7em; text-align: left;
         vertical-align: top; }
th { background: #f3f3f3; font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.success { color: #0a6e31; font-weight: 700; }
.failure { color: #b00020; font-weight: 700; }
figure { margin: 1em 0 2em; }
figure svg { width: 100%; height: auto; display: block; border: 1px solid #e4e4e4; }
figcaption { margin-top: 0.5em; color: #333; }
.note { background: #fff8e1; border-left: 4px solid #f0b400; padding: 0.7em 1em; }
nav ol { columns: 2; }
";

fn row(out: &mut String, key: &str, value: &str) {
    let _ = writeln!(out, "<tr><th>{}</th><td>{value}</td></tr>", esc(key));
}

fn pct(samples: &[f64]) -> String {
    if samples.is_empty() {
        return "no samples".to_owned();
    }
    format!(
        "p50 {} · p99 {} · max {} ({} samples)",
        ms_1dp_unit_or_dash(quantile(samples, 0.5)),
        ms_1dp_unit_or_dash(quantile(samples, 0.99)),
        ms_1dp_unit_or_dash(quantile(samples, 1.0)),
        samples.len()
    )
}

/// The page's HTML.
pub(crate) fn page(p: &Page<'_>) -> String {
    let s = p.summary;
    let rec = p.rec;
    let mut out = String::with_capacity(1 << 20);
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>momac report: {}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n",
        esc(p.session)
    );
    let _ = writeln!(out, "<h1>momac session report</h1>");
    let _ = writeln!(out, "<p class=\"sub\">{}</p>", esc(p.session));

    let _ = writeln!(
        out,
        "<h2 id=\"summary\">Summary</h2>\n<table class=\"summary\">"
    );
    let class = match s.outcome.as_str() {
        "success" => " class=\"success\"",
        "failure" => " class=\"failure\"",
        _ => "",
    };
    let by = s
        .outcome_by
        .as_deref()
        .map_or_else(String::new, |b| format!(" (announced by {})", esc(b)));
    row(
        &mut out,
        "Outcome",
        &format!("<span{class}>{}</span>{by}", esc(&s.outcome)),
    );
    if let Some(reason) = &s.reason {
        row(&mut out, "Reason", &esc(reason));
    }
    row(
        &mut out,
        "Time to grip",
        &s.time_to_grip_s.map_or_else(
            || "no grip recorded".to_owned(),
            |t| format!("{t:.2} s after the first message ({})", esc(s.grip_source)),
        ),
    );
    row(&mut out, "Duration", &format!("{:.2} s", rec.duration_s));
    row(
        &mut out,
        "Messages",
        &format!("{} in {} file(s)", rec.messages, rec.files.len()),
    );
    row(
        &mut out,
        "Restarts",
        &format!("{} (distinct pids per process, minus one)", s.restarts()),
    );
    row(
        &mut out,
        "Drops",
        &format!(
            "{} (each pid's last <code>dropped</code>, summed)",
            s.drops()
        ),
    );
    row(
        &mut out,
        "Recorder missed",
        &if s.missed.is_empty() {
            "no /recorder/missed report".to_owned()
        } else {
            format!("{} messages", s.missed_total())
        },
    );
    if let Some(g) = s.final_gap_mm {
        row(
            &mut out,
            "Gripper to target at the end",
            &format!("{g:.1} mm (truth)"),
        );
    }
    for (measure, samples) in p.lat.end_to_end() {
        let end = if p.lat.bridge_stamped {
            "capture → bridge"
        } else {
            "capture → control: no bridge stamps"
        };
        let label = format!("{} ({end})", measure.label);
        let mut first = label.chars();
        let label = first
            .next()
            .map_or_else(String::new, |c| c.to_uppercase().chain(first).collect());
        row(&mut out, &label, &pct(samples));
    }
    row(
        &mut out,
        &format!("Vision period (thesis {VISION_PERIOD_MS:.0} ms)"),
        &pct(p.vision_ms),
    );
    row(
        &mut out,
        &format!("Control period (thesis {CONTROL_PERIOD_MS:.0} ms)"),
        &pct(p.control_ms),
    );
    row(
        &mut out,
        "World truth",
        if rec.world.is_empty() {
            "none (real robot, or not recorded): truth-based plots are skipped"
        } else {
            "recorded (/sim/world)"
        },
    );
    row(&mut out, "Robot geometry", &esc(p.geometry));
    let _ = writeln!(out, "</table>");

    if !s.processes.is_empty() {
        let _ = writeln!(
            out,
            "<table class=\"processes\"><tr><th>process</th><th>pids</th><th>restarts</th>\
             <th>dropped</th><th>deadline misses</th><th>errors</th><th>CPU (last)</th></tr>"
        );
        for r in &s.processes {
            let pids: Vec<String> = r.pids.iter().map(u32::to_string).collect();
            let _ = writeln!(
                out,
                "<tr><td>{}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td>\
                 <td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                esc(&r.name),
                pids.join(", "),
                r.restarts(),
                r.dropped,
                r.deadline_misses,
                r.errors,
                r.cpu_percent
                    .map_or_else(|| "–".to_owned(), |c| format!("{c:.1} %"))
            );
        }
        let _ = writeln!(out, "</table>");
    }

    let _ = writeln!(
        out,
        "<table class=\"topics\"><tr><th>topic</th><th>messages</th><th>undecodable</th>\
         <th>recorder missed</th></tr>"
    );
    for (topic, n) in &rec.per_topic {
        let bad = rec.undecodable.get(topic).copied().unwrap_or(0);
        let missed = s
            .missed
            .get(topic)
            .map_or_else(|| "–".to_owned(), |m| m.1.to_string());
        let _ = writeln!(
            out,
            "<tr><td><code>{}</code></td><td class=\"num\">{n}</td><td class=\"num\">{bad}</td>\
             <td class=\"num\">{missed}</td></tr>",
            esc(topic)
        );
    }
    let _ = writeln!(out, "</table>");

    let _ = writeln!(out, "<nav><ol>");
    for f in p.figures {
        let _ = writeln!(out, "<li><a href=\"#{}\">{}</a></li>", f.id, esc(f.title));
    }
    let _ = writeln!(out, "</ol></nav>");

    for (i, f) in p.figures.iter().enumerate() {
        let _ = writeln!(
            out,
            "<h2 id=\"{}\">Figure {} — {} <small>({})</small></h2>",
            f.id,
            i + 1,
            esc(f.title),
            esc(f.thesis)
        );
        let _ = writeln!(out, "<figure data-title=\"{}\">", esc(f.title));
        match &f.body {
            Body::Svg(svg) => out.push_str(svg),
            Body::Note(n) => {
                let _ = write!(out, "<p class=\"note\">{}</p>", esc(n));
            }
        }
        let _ = writeln!(
            out,
            "\n<figcaption><b>Figure {} ({}).</b> {}</figcaption>\n</figure>",
            i + 1,
            esc(f.thesis),
            esc(&f.caption)
        );
    }
    let _ = writeln!(out, "</body>\n</html>");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup() {
        assert_eq!(esc("a<b & \"c\">"), "a&lt;b &amp; &quot;c&quot;&gt;");
    }
}
