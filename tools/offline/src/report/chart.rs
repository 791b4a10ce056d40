//! Charts as data, drawn to SVG with plotters. A figure builder says what to plot (series,
//! reference lines, axis names); this module alone knows plotters: ranges, equal aspect for
//! floor plans, decimation of long series, fonts and the legend.

use plotters::coord::Shift;
use plotters::prelude::*;

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mark {
    /// A solid line.
    Line,
    /// A dashed line (the thesis's "-- reference").
    Dashed,
    /// Filled dots of this radius, px.
    Dots(u32),
    /// Crosses (the thesis's "x actual").
    Crosses,
    /// A step line: each value holds until the next.
    Step,
    /// Histogram bars of this width; points are (left edge, height).
    Bars(f64),
    /// A horizontal reference line across the panel at each point's y.
    HLine,
    /// A vertical reference line across the panel at each point's x.
    VLine,
}

/// One series of a panel.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// How it is drawn.
    pub mark: Mark,
    /// Its colour.
    pub color: RGBColor,
    /// Its points (non-finite ones are left out).
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A series; points that are not finite are dropped here, so nothing downstream sees NaN.
    pub fn new(
        label: impl Into<String>,
        mark: Mark,
        color: RGBColor,
        points: Vec<(f64, f64)>,
    ) -> Self {
        Self {
            label: label.into(),
            mark,
            color,
            points: points
                .into_iter()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect(),
        }
    }
}

/// A place in the plot for the legend (the one with the fewest points).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LegendAt {
    /// Top left.
    UpperLeft,
    /// Top right.
    UpperRight,
    /// Bottom left.
    LowerLeft,
    /// Bottom right.
    LowerRight,
    /// Top centre.
    UpperMiddle,
    /// Bottom centre.
    LowerMiddle,
    /// Left, halfway up.
    MiddleLeft,
    /// Right, halfway up.
    MiddleRight,
}

impl LegendAt {
    fn position(self) -> SeriesLabelPosition {
        match self {
            LegendAt::UpperLeft => SeriesLabelPosition::UpperLeft,
            LegendAt::UpperRight => SeriesLabelPosition::UpperRight,
            LegendAt::LowerLeft => SeriesLabelPosition::LowerLeft,
            LegendAt::LowerRight => SeriesLabelPosition::LowerRight,
            LegendAt::UpperMiddle => SeriesLabelPosition::UpperMiddle,
            LegendAt::LowerMiddle => SeriesLabelPosition::LowerMiddle,
            LegendAt::MiddleLeft => SeriesLabelPosition::MiddleLeft,
            LegendAt::MiddleRight => SeriesLabelPosition::MiddleRight,
        }
    }
}

/// One chart: axes, series, legend.
#[derive(Debug, Clone)]
pub struct Panel {
    /// A caption above the chart (for panels of a multi-panel figure).
    pub title: Option<String>,
    /// X axis name with unit.
    pub x_desc: String,
    /// Y axis name with unit.
    pub y_desc: String,
    /// The series, drawn in order (later on top).
    pub series: Vec<Series>,
    /// One mm on x is one mm on y (floor plans, the arm plane).
    pub equal_aspect: bool,
    /// Names for integer y values (a categorical axis, e.g. the sequencer phase).
    pub y_names: Vec<(i64, String)>,
    /// Force the y range to include 0 (histograms, distances).
    pub y_from_zero: bool,
    /// A fixed x range (a histogram's bins), instead of the data's padded extent.
    pub x_range: Option<(f64, f64)>,
}

impl Panel {
    /// An empty panel with axis names.
    pub fn new(x_desc: impl Into<String>, y_desc: impl Into<String>) -> Self {
        Self {
            title: None,
            x_desc: x_desc.into(),
            y_desc: y_desc.into(),
            series: Vec::new(),
            equal_aspect: false,
            y_names: Vec::new(),
            y_from_zero: false,
            x_range: None,
        }
    }

    /// Adds a series.
    pub fn with(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }

    /// Whether any series has a point to draw (reference lines do not count).
    pub fn has_data(&self) -> bool {
        self.series
            .iter()
            .any(|s| !matches!(s.mark, Mark::HLine | Mark::VLine) && !s.points.is_empty())
    }
}

/// Colours that stay apart for the colour-blind and on paper (Okabe–Ito).
pub mod palette {
    use plotters::style::RGBColor;
    /// Blue.
    pub const BLUE: RGBColor = RGBColor(0, 114, 178);
    /// Vermillion.
    pub const RED: RGBColor = RGBColor(213, 94, 0);
    /// Bluish green.
    pub const GREEN: RGBColor = RGBColor(0, 158, 115);
    /// Orange.
    pub const ORANGE: RGBColor = RGBColor(230, 159, 0);
    /// Reddish purple.
    pub const PURPLE: RGBColor = RGBColor(204, 121, 167);
    /// Near black, for references.
    pub const INK: RGBColor = RGBColor(40, 40, 40);
}

/// Most points a line keeps (min and max of each bucket beyond this, so peaks stay).
const MAX_LINE_POINTS: usize = 3000;
/// Most markers a series keeps (every k-th beyond this).
const MAX_MARKERS: usize = 1500;

const FONT: &str = "sans-serif";
/// plotters divides text sizes by 1.24 for SVG: these give about 16, 15 and 14 px.
const CAPTION_SIZE: f64 = 21.0;
const DESC_SIZE: f64 = 19.0;
const LABEL_SIZE: f64 = 17.0;

/// Draws `panels` in a grid of `cols` columns into one SVG of `size` pixels.
pub fn render(panels: &[Panel], cols: usize, size: (u32, u32)) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let cols = cols.max(1);
        let rows = panels.len().div_ceil(cols).max(1);
        let areas = root.split_evenly((rows, cols));
        for (panel, area) in panels.iter().zip(areas.iter()) {
            draw_panel(panel, area)?;
        }
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(svg)
}

/// A closed interval with some room, never empty, never NaN.
fn padded(lo: f64, hi: f64, pad: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) || lo > hi {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    if span <= f64::EPSILON * lo.abs().max(hi.abs()).max(1.0) {
        let d = (lo.abs() * 0.1).max(1.0);
        return (lo - d, hi + d);
    }
    (lo - span * pad, hi + span * pad)
}

/// Data ranges of a panel (x, y), before padding.
fn extent(panel: &Panel) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for s in &panel.series {
        for &(x, y) in &s.points {
            match s.mark {
                Mark::HLine => {
                    y0 = y0.min(y);
                    y1 = y1.max(y);
                }
                Mark::VLine => {
                    x0 = x0.min(x);
                    x1 = x1.max(x);
                }
                Mark::Bars(w) => {
                    x0 = x0.min(x);
                    x1 = x1.max(x + w);
                    y0 = y0.min(y.min(0.0));
                    y1 = y1.max(y);
                }
                _ => {
                    x0 = x0.min(x);
                    x1 = x1.max(x);
                    y0 = y0.min(y);
                    y1 = y1.max(y);
                }
            }
        }
    }

    if panel.y_from_zero && y0.is_finite() {
        y0 = y0.min(0.0);
        y1 = y1.max(0.0);
    }
    for (v, _) in &panel.y_names {
        y0 = y0.min(*v as f64);
        y1 = y1.max(*v as f64);
    }
    ((x0, x1), (y0, y1))
}

/// Grows the shorter range so one unit spans as many pixels on x as on y.
fn equalize(x: (f64, f64), y: (f64, f64), px: (f64, f64)) -> ((f64, f64), (f64, f64)) {
    let (sx, sy) = (x.1 - x.0, y.1 - y.0);
    if !(sx > 0.0 && sy > 0.0 && px.0 > 0.0 && px.1 > 0.0) {
        return (x, y);
    }
    let per_px = (sx / px.0).max(sy / px.1);
    let grow = |r: (f64, f64), want: f64| {
        let c = 0.5 * (r.0 + r.1);
        (c - 0.5 * want, c + 0.5 * want)
    };
    (grow(x, per_px * px.0), grow(y, per_px * px.1))
}

/// Fewer points for long lines: per bucket its first, min, max and last points in order.
fn thin_line(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    if points.len() <= MAX_LINE_POINTS {
        return points.to_vec();
    }
    let bucket = points.len().div_ceil(MAX_LINE_POINTS / 4);
    let mut out = Vec::with_capacity(MAX_LINE_POINTS + 4);
    for chunk in points.chunks(bucket) {
        let (mut lo, mut hi) = (0, 0);
        for (i, p) in chunk.iter().enumerate() {
            if p.1 < chunk[lo].1 {
                lo = i;
            }
            if p.1 > chunk[hi].1 {
                hi = i;
            }
        }
        let mut keep = [0, lo.min(hi), lo.max(hi), chunk.len() - 1];
        keep.sort_unstable();
        let mut last = usize::MAX;
        for k in keep {
            if k != last {
                out.push(chunk[k]);
                last = k;
            }
        }
    }
    out
}

fn thin_markers(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let k = points.len().div_ceil(MAX_MARKERS).max(1);
    points.iter().step_by(k).copied().collect()
}

/// A step line through `points`: each value holds until the next point.
fn steps(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(points.len() * 2);
    for (i, p) in points.iter().enumerate() {
        if i > 0 {
            out.push((p.0, points[i - 1].1));
        }
        out.push(*p);
    }
    out
}

/// The label of a tick: the decimals the axis span needs, trailing zeros and `-0` dropped.
fn tick(v: f64, span: f64) -> String {
    let mag = if span > 0.0 && span.is_finite() {
        span.log10().floor()
    } else {
        0.0
    };
    let decimals = (3.0 - mag).clamp(0.0, 6.0) as usize;
    let mut s = format!("{v:.decimals$}");
    if s.contains('.') {
        s = s.trim_end_matches('0').trim_end_matches('.').to_owned();
    }
    if s == "-0" { "0".to_owned() } else { s }
}

fn draw_panel(panel: &Panel, area: &DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<std::io::Error>| e.to_string();
    let ((x0, x1), (y0, y1)) = extent(panel);
    let mut xr = padded(x0, x1, 0.03);
    let mut yr = padded(y0, y1, 0.06);
    if panel.y_from_zero && y0 >= 0.0 {
        yr.0 = 0.0;
    }
    if let Some((lo, hi)) = panel.x_range
        && lo.is_finite()
        && hi.is_finite()
        && hi > lo
    {
        xr = (lo, hi);
    }
    let (w, h) = area.dim_in_pixel();
    let y_label_px: u32 = if panel.y_names.is_empty() { 86 } else { 110 };
    let x_label_px: u32 = 62;
    let caption_px: u32 = if panel.title.is_some() { 34 } else { 0 };
    if panel.equal_aspect {
        let plot_px = (
            f64::from(w.saturating_sub(y_label_px + 30)),
            f64::from(h.saturating_sub(x_label_px + caption_px + 20)),
        );
        (xr, yr) = equalize(xr, yr, plot_px);
    }
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(12)
        .margin_right(24)
        .x_label_area_size(x_label_px)
        .y_label_area_size(y_label_px);
    if let Some(t) = &panel.title {
        builder.caption(t, (FONT, CAPTION_SIZE));
    }
    let mut chart = builder
        .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
        .map_err(err)?;
    let (xs, ys) = (xr.1 - xr.0, yr.1 - yr.0);
    let x_fmt = move |v: &f64| tick(*v, xs);
    let names = panel.y_names.clone();
    let y_fmt = move |v: &f64| {
        if names.is_empty() {
            tick(*v, ys)
        } else {
            names
                .iter()
                .find(|(k, _)| (*k as f64 - v).abs() < 1e-6)
                .map(|(_, n)| n.clone())
                .unwrap_or_default()
        }
    };
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(&panel.x_desc)
        .y_desc(&panel.y_desc)
        .axis_desc_style((FONT, DESC_SIZE))
        .label_style((FONT, LABEL_SIZE))
        .x_labels(9)
        .max_light_lines(1)
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(215, 215, 215))
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt);
    if panel.y_names.is_empty() {
        mesh.y_labels(7);
    } else {
        // One label per category: ask for a tick at every integer of the range.
        mesh.y_labels((ys.ceil() as usize + 1).max(2));
    }
    mesh.draw().map_err(err)?;

    let mut labelled = false;
    for s in &panel.series {
        if s.points.is_empty() {
            continue;
        }
        let color = s.color;
        let line = color.stroke_width(2);
        let anno = match s.mark {
            Mark::Line => chart
                .draw_series(LineSeries::new(thin_line(&s.points), line))
                .map_err(err)?,
            Mark::Step => chart
                .draw_series(LineSeries::new(thin_line(&steps(&s.points)), line))
                .map_err(err)?,
            Mark::Dashed => chart
                .draw_series(DashedLineSeries::new(thin_line(&s.points), 10, 6, line))
                .map_err(err)?,
            Mark::Dots(r) => chart
                .draw_series(
                    thin_markers(&s.points)
                        .into_iter()
                        .map(|p| Circle::new(p, r, color.filled())),
                )
                .map_err(err)?,
            Mark::Crosses => chart
                .draw_series(
                    thin_markers(&s.points)
                        .into_iter()
                        .map(|p| Cross::new(p, 4, color.stroke_width(1))),
                )
                .map_err(err)?,
            Mark::Bars(bw) => chart
                .draw_series(s.points.iter().map(|&(x, y)| {
                    Rectangle::new([(x, 0.0), (x + bw, y)], color.mix(0.75).filled())
                }))
                .map_err(err)?,
            Mark::HLine => chart
                .draw_series(DashedLineSeries::new(
                    s.points
                        .iter()
                        .take(1)
                        .flat_map(|&(_, y)| [(xr.0, y), (xr.1, y)]),
                    12,
                    6,
                    INK_DASH.stroke_width(2),
                ))
                .map_err(err)?,
            Mark::VLine => chart
                .draw_series(s.points.iter().map(|&(x, _)| {
                    PathElement::new(vec![(x, yr.0), (x, yr.1)], color.stroke_width(3))
                }))
                .map_err(err)?,
        };
        if s.label.is_empty() {
            continue;
        }
        labelled = true;
        let mark = s.mark;
        anno.label(s.label.clone())
            .legend(move |(x, y)| legend_glyph(mark, color, x, y));
    }
    if labelled {
        chart
            .configure_series_labels()
            .position(emptiest_corner(panel, xr, yr).position())
            .label_font((FONT, LABEL_SIZE))
            .background_style(WHITE.mix(0.92))
            .border_style(RGBColor(180, 180, 180))
            .margin(10)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// The place for the legend: the corner (else the edge middle) with the fewest points.
fn emptiest_corner(panel: &Panel, xr: (f64, f64), yr: (f64, f64)) -> LegendAt {
    let fx = |x: f64| (x - xr.0) / (xr.1 - xr.0);
    let fy = |y: f64| (y - yr.0) / (yr.1 - yr.0);
    let corners = [
        (LegendAt::UpperRight, 0.55, 1.0, 0.6, 1.0),
        (LegendAt::UpperLeft, 0.0, 0.45, 0.6, 1.0),
        (LegendAt::LowerRight, 0.55, 1.0, 0.0, 0.4),
        (LegendAt::LowerLeft, 0.0, 0.45, 0.0, 0.4),
        (LegendAt::UpperMiddle, 0.3, 0.7, 0.6, 1.0),
        (LegendAt::MiddleRight, 0.55, 1.0, 0.3, 0.7),
        (LegendAt::LowerMiddle, 0.3, 0.7, 0.0, 0.4),
        (LegendAt::MiddleLeft, 0.0, 0.45, 0.3, 0.7),
    ];
    let mut best = (usize::MAX, LegendAt::UpperRight);
    for (at, x0, x1, y0, y1) in corners {
        let (inx, iny) = (
            |u: f64| (x0..=x1).contains(&u),
            |v: f64| (y0..=y1).contains(&v),
        );
        let mut n = 0usize;
        for s in &panel.series {
            let line = matches!(s.mark, Mark::Line | Mark::Dashed | Mark::Step);
            for (k, &(x, y)) in s.points.iter().enumerate() {
                let (u, v) = (fx(x), fy(y));
                n += match s.mark {
                    // A reference line crosses the whole corner: worth many points.
                    Mark::HLine if iny(v) => 50,
                    Mark::VLine if inx(u) => 50,
                    Mark::HLine | Mark::VLine => 0,
                    // A bar fills everything below its top.
                    Mark::Bars(_) if inx(u) && v >= y0 => 1,
                    _ if inx(u) && iny(v) => 1,
                    _ => 0,
                };
                // A line counts along its segments, not only at its vertices.
                if line && k > 0 {
                    let (pu, pv) = (fx(s.points[k - 1].0), fy(s.points[k - 1].1));
                    n += (1..10)
                        .map(|i| f64::from(i) / 10.0)
                        .filter(|f| inx(pu + f * (u - pu)) && iny(pv + f * (v - pv)))
                        .count();
                }
            }
        }
        if n < best.0 {
            best = (n, at);
        }
    }
    best.1
}

/// Horizontal reference lines are drawn in ink, whatever the series colour.
const INK_DASH: RGBColor = palette::INK;

/// A dashed stroke: the legend of a dashed line.
fn dashes<DB: DrawingBackend>(
    color: RGBColor,
    x: i32,
    y: i32,
) -> DynElement<'static, DB, (i32, i32)> {
    plotters::element::DashedPathElement::new(
        vec![(x, y), (x + 22, y)],
        7,
        4,
        color.stroke_width(2),
    )
    .into_dyn()
}

fn legend_glyph<DB: DrawingBackend>(
    mark: Mark,
    color: RGBColor,
    x: i32,
    y: i32,
) -> DynElement<'static, DB, (i32, i32)> {
    match mark {
        Mark::Dots(r) => Circle::new((x + 10, y), r.min(6), color.filled()).into_dyn(),
        Mark::Crosses => Cross::new((x + 10, y), 5, color.stroke_width(2)).into_dyn(),
        Mark::Bars(_) => {
            Rectangle::new([(x + 2, y - 6), (x + 18, y + 6)], color.mix(0.75).filled()).into_dyn()
        }
        Mark::HLine => dashes(INK_DASH, x, y),
        Mark::Dashed => dashes(color, x, y),
        _ => PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3)).into_dyn(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_never_empty_or_nan() {
        assert_eq!(padded(f64::INFINITY, f64::NEG_INFINITY, 0.1), (0.0, 1.0));
        let (a, b) = padded(5.0, 5.0, 0.1);
        assert!(a < 5.0 && b > 5.0);
        let (a, b) = padded(0.0, 10.0, 0.1);
        assert!((a + 1.0).abs() < 1e-12 && (b - 11.0).abs() < 1e-12);
    }

    #[test]
    fn equal_aspect_grows_the_short_axis() {
        let (x, y) = equalize((0.0, 100.0), (0.0, 10.0), (500.0, 500.0));
        assert!(((x.1 - x.0) - (y.1 - y.0)).abs() < 1e-9);
        assert!((x.1 - x.0 - 100.0).abs() < 1e-9);
    }

    #[test]
    fn thinning_keeps_the_peaks() {
        let mut pts: Vec<(f64, f64)> = (0..100_000).map(|i| (f64::from(i), 0.0)).collect();
        pts[54_321].1 = 7.0;
        pts[12_345].1 = -3.0;
        let thin = thin_line(&pts);
        assert!(thin.len() <= MAX_LINE_POINTS + 4);
        assert!(thin.iter().any(|p| p.1 == 7.0) && thin.iter().any(|p| p.1 == -3.0));
        assert!(thin.windows(2).all(|w| w[0].0 < w[1].0), "order kept");
    }

    #[test]
    fn ticks_use_the_decimals_the_spacing_needs() {
        assert_eq!(tick(2.5, 10.0), "2.5");
        assert_eq!(tick(250.0, 1000.0), "250");
        assert_eq!(tick(-0.0001, 1000.0), "0");
        assert_eq!(tick(0.125, 0.8), "0.125");
        assert_eq!(tick(180.0, 300.0), "180");
    }

    #[test]
    fn a_chart_is_an_svg_with_its_axis_names() {
        let p = Panel::new("time, s", "distance, mm")
            .with(Series::new(
                "d",
                Mark::Line,
                palette::BLUE,
                vec![(0.0, 1.0), (1.0, f64::NAN), (2.0, 3.0)],
            ))
            .with(Series::new(
                "ref",
                Mark::HLine,
                palette::INK,
                vec![(0.0, 2.0)],
            ));
        let svg = render(&[p], 1, (600, 300)).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("<polyline"));
        let texts: Vec<&str> = svg
            .split("</text>")
            .filter_map(|t| t.rsplit_once('>').map(|(_, x)| x.trim()))
            .collect();
        assert!(
            texts.contains(&"time, s") && texts.contains(&"distance, mm"),
            "{texts:?}"
        );
        assert!(!svg.contains("NaN"));
    }
}
