//! What a session folder holds: the telemetry samples as CSV, text files, and a plot drawn as
//! SVG by hand (axes, ticks, polylines and dots: nothing a browser cannot show).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};

use super::rig::Sample;

/// The nodes' names in the CSV header, node order.
const NODES: [&str; 4] = ["left", "right", "link1", "link2"];

/// Writes `text` to `dir/name`.
pub(crate) fn write(dir: &Path, name: &str, text: &str) -> Result<()> {
    let path = dir.join(name);
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
}

/// Every telemetry frame: time, per node reference, measured, PWM and current counts, and the
/// true joint angles when the sim gave them.
pub(crate) fn samples_csv(samples: &[Sample]) -> String {
    let mut s = String::from("t_s");
    for n in NODES {
        write!(s, ",{n}_ref,{n}_measured,{n}_pwm,{n}_current").unwrap();
    }
    s.push_str(",link1_true_rad,link2_true_rad\n");
    for x in samples {
        write!(s, "{:.6}", x.t_s).unwrap();
        for n in &x.nodes {
            write!(
                s,
                ",{},{},{},{}",
                n.reference_counts, n.measured_counts, n.pwm, n.current_counts
            )
            .unwrap();
        }
        match x.joint_rad {
            Some(q) => writeln!(s, ",{:.6},{:.6}", q[0], q[1]).unwrap(),
            None => s.push_str(",,\n"),
        }
    }
    s
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Mark {
    Line,
    Dots,
}

/// One series of a plot.
#[derive(Debug, Clone)]
pub(crate) struct Series {
    pub(crate) label: String,
    pub(crate) points: Vec<(f64, f64)>,
    pub(crate) mark: Mark,
}

impl Series {
    pub(crate) fn new(label: impl Into<String>, mark: Mark, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
            mark,
        }
    }
}

const COLOURS: [&str; 6] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
];

/// One panel: a title, axis labels and its series.
#[derive(Debug, Clone)]
pub(crate) struct Panel {
    pub(crate) title: String,
    pub(crate) x_label: String,
    pub(crate) y_label: String,
    pub(crate) series: Vec<Series>,
}

/// Panels stacked vertically in one SVG.
pub(crate) fn svg(panels: &[Panel]) -> String {
    let (w, h) = (760.0, 320.0);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{}\" \
         font-family=\"sans-serif\" font-size=\"11\">\n<rect width=\"100%\" height=\"100%\" \
         fill=\"white\"/>\n",
        h * panels.len() as f64
    );
    for (i, p) in panels.iter().enumerate() {
        panel(&mut s, p, 0.0, h * i as f64, w, h);
    }
    s.push_str("</svg>\n");
    s
}

fn panel(s: &mut String, p: &Panel, x0: f64, y0: f64, w: f64, h: f64) {
    let (left, right, top, bottom) = (70.0, 150.0, 30.0, 45.0);
    let (pw, ph) = (w - left - right, h - top - bottom);
    let pts = p
        .series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        xmin = xmin.min(x);
        xmax = xmax.max(x);
        ymin = ymin.min(y);
        ymax = ymax.max(y);
    }
    if xmin > xmax {
        (xmin, xmax, ymin, ymax) = (0.0, 1.0, 0.0, 1.0);
    }
    let pad = |lo: f64, hi: f64| {
        let span = (hi - lo).max(1e-9);
        (lo - 0.05 * span, hi + 0.05 * span)
    };
    let (xmin, xmax) = pad(xmin, xmax);
    let (ymin, ymax) = pad(ymin, ymax);
    let sx = |x: f64| x0 + left + (x - xmin) / (xmax - xmin) * pw;
    let sy = |y: f64| y0 + top + (ymax - y) / (ymax - ymin) * ph;
    writeln!(
        s,
        "<text x=\"{}\" y=\"{}\" font-size=\"13\">{}</text>",
        x0 + left,
        y0 + 18.0,
        escape(&p.title)
    )
    .unwrap();
    writeln!(
        s,
        "<rect x=\"{}\" y=\"{}\" width=\"{pw}\" height=\"{ph}\" fill=\"none\" stroke=\"black\"/>",
        x0 + left,
        y0 + top
    )
    .unwrap();
    for k in 0..=4 {
        let f = f64::from(k) / 4.0;
        let (xv, yv) = (xmin + f * (xmax - xmin), ymin + f * (ymax - ymin));
        writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>",
            sx(xv),
            y0 + top + ph + 14.0,
            tick(xv)
        )
        .unwrap();
        writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            x0 + left - 4.0,
            sy(yv) + 4.0,
            tick(yv)
        )
        .unwrap();
        writeln!(
            s,
            "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#ddd\"/>",
            x0 + left,
            sy(yv),
            x0 + left + pw,
            sy(yv)
        )
        .unwrap();
    }
    writeln!(
        s,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>",
        x0 + left + pw / 2.0,
        y0 + h - 8.0,
        escape(&p.x_label)
    )
    .unwrap();
    writeln!(
        s,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" transform=\"rotate(-90 {:.1} {:.1})\">{}</text>",
        x0 + 16.0,
        y0 + top + ph / 2.0,
        x0 + 16.0,
        y0 + top + ph / 2.0,
        escape(&p.y_label)
    )
    .unwrap();
    for (i, series) in p.series.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let finite = series
            .points
            .iter()
            .filter(|(x, y)| x.is_finite() && y.is_finite());
        match series.mark {
            Mark::Line => {
                let path: Vec<String> = finite
                    .map(|&(x, y)| format!("{:.1},{:.1}", sx(x), sy(y)))
                    .collect();
                writeln!(
                    s,
                    "<polyline fill=\"none\" stroke=\"{colour}\" stroke-width=\"1.5\" points=\"{}\"/>",
                    path.join(" ")
                )
                .unwrap();
            }
            Mark::Dots => {
                for &(x, y) in finite {
                    writeln!(
                        s,
                        "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{colour}\"/>",
                        sx(x),
                        sy(y)
                    )
                    .unwrap();
                }
            }
        }
        let ly = y0 + top + 12.0 + 16.0 * i as f64;
        let lx = x0 + left + pw + 10.0;
        writeln!(
            s,
            "<rect x=\"{lx:.1}\" y=\"{:.1}\" width=\"10\" height=\"10\" fill=\"{colour}\"/>\
             <text x=\"{:.1}\" y=\"{ly:.1}\">{}</text>",
            ly - 9.0,
            lx + 14.0,
            escape(&series.label)
        )
        .unwrap();
    }
}

/// A tick label with as many decimals as its magnitude needs.
fn tick(v: f64) -> String {
    let a = v.abs();
    if a >= 100.0 || a == 0.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.4}")
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::msg::NodeTelemetry;

    #[test]
    fn csv_has_a_column_per_node_field_and_the_truth() {
        let n = NodeTelemetry {
            reference_counts: 300,
            measured_counts: 298,
            pwm: -40,
            current_counts: 3,
        };
        let csv = samples_csv(&[Sample {
            t_s: 0.02,
            nodes: [n; 4],
            joint_rad: Some([0.1, -0.5]),
        }]);
        let mut lines = csv.lines();
        let header = lines.next().unwrap();
        assert_eq!(header.split(',').count(), 1 + 16 + 2);
        assert!(header.starts_with("t_s,left_ref,left_measured,left_pwm,left_current,right_ref"));
        let row = lines.next().unwrap();
        assert_eq!(row.split(',').count(), 19);
        assert!(row.starts_with("0.020000,300,298,-40,3,"), "{row}");
        assert!(row.ends_with(",0.100000,-0.500000"), "{row}");
    }

    #[test]
    fn svg_draws_each_series_and_escapes_labels() {
        let p = Panel {
            title: "a < b".into(),
            x_label: "counts".into(),
            y_label: "rad".into(),
            series: vec![
                Series::new("fit", Mark::Line, vec![(0.0, 0.0), (1.0, 1.0)]),
                Series::new("points", Mark::Dots, vec![(0.5, 0.4), (f64::NAN, 1.0)]),
            ],
        };
        let s = svg(&[p]);
        assert!(s.starts_with("<svg") && s.trim_end().ends_with("</svg>"));
        assert_eq!(s.matches("<polyline").count(), 1);
        assert_eq!(s.matches("<circle").count(), 1, "the NaN point is left out");
        assert!(s.contains("a &lt; b") && !s.contains("NaN"));
    }
}
