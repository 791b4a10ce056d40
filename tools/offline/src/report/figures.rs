//! The page's figures, in page order: what each plots from the recording, and the note that
//! replaces it when the session lacks its data (no world truth on a real robot, an empty
//! topic). Drawing is [`super::chart`]'s job.

use momac_recording_schema::json::{NodeTelemetryJson, RobotTelemetryJson, WorldTruthJson, Xyz};
use momac_types::display::ms_1dp_unit_or_dash;
use momac_types::msg::{E2E_PER_COMMAND, E2E_PER_FRAME};
use momac_types::thesis;

use super::analysis::{Geometry, Latencies, distance, platform_error, quantile};
use super::chart::{Mark, Panel, Series, palette, render};
use super::load::{Recording, Stamped};

/// What a figure shows.
#[derive(Debug, Clone)]
pub(crate) enum Body {
    /// An inline SVG.
    Svg(String),
    /// Why there is no plot.
    Note(String),
}

/// One figure of the page.
#[derive(Debug, Clone)]
pub(crate) struct Figure {
    /// Anchor id.
    pub id: &'static str,
    /// Title.
    pub title: &'static str,
    /// The thesis figures it corresponds to.
    pub thesis: &'static str,
    /// What is plotted and how to read it.
    pub caption: String,
    /// The plot, or the note.
    pub body: Body,
}

/// Everything the figures are computed from.
pub(crate) struct Inputs<'a> {
    /// The recording.
    pub rec: &'a Recording,
    /// Robot geometry.
    pub geo: &'a Geometry,
    /// Trace latencies.
    pub lat: &'a Latencies,
    /// Vision periods, ms.
    pub vision_ms: &'a [f64],
    /// Control periods, ms.
    pub control_ms: &'a [f64],
}

const TIME: &str = "time since the first message, s";
const WIDE: (u32, u32) = (1100, 520);
const TALL: (u32, u32) = (1100, 760);

/// Every figure, in page order.
pub(crate) fn all(inp: &Inputs<'_>) -> Vec<Figure> {
    vec![
        platform_trajectory(inp),
        end_effector(inp),
        error_dynamics(inp),
        node_figure(inp, Node::LeftWheel),
        node_figure(inp, Node::RightWheel),
        node_figure(inp, Node::Link1),
        node_figure(inp, Node::Link2),
        phases(inp),
        latency(inp),
        period(inp, true),
        period(inp, false),
    ]
}

/// A figure's identity: anchor, title, thesis figures, caption.
type Meta = (&'static str, &'static str, &'static str, String);

/// A figure from its panels (in `cols` columns, `size` pixels), or `note` when none has data.
fn figure(
    (id, title, thesis, caption): Meta,
    panels: &[Panel],
    (cols, size): (usize, (u32, u32)),
    note: impl FnOnce() -> String,
) -> Figure {
    let body = if panels.iter().any(Panel::has_data) {
        match render(panels, cols, size) {
            Ok(svg) => Body::Svg(svg),
            Err(e) => Body::Note(format!("the plot could not be drawn: {e}")),
        }
    } else {
        Body::Note(note())
    };
    Figure {
        id,
        title,
        thesis,
        caption,
        body,
    }
}

fn no_world() -> String {
    "No /sim/world in this session (a real-robot run?): the platform's pose and the \
     target's position are only known in simulation."
        .to_owned()
}

/// The world sample nearest in time to `t_s`.
fn world_at(rec: &Recording, t_s: f64) -> Option<&WorldTruthJson> {
    let w = &rec.world;
    let i = w.partition_point(|m| rec.clock.of(m) < t_s);
    let near = [i.checked_sub(1), (i < w.len()).then_some(i)];
    near.into_iter()
        .flatten()
        .min_by(|&a, &b| {
            (rec.clock.of(&w[a]) - t_s)
                .abs()
                .total_cmp(&(rec.clock.of(&w[b]) - t_s).abs())
        })
        .map(|k| &w[k].msg)
}

/// The valid estimates: (time, point in `Fm`).
fn valid_estimates(rec: &Recording) -> Vec<(f64, Xyz)> {
    rec.estimates
        .iter()
        .filter(|e| e.msg.flags.valid)
        .map(|e| (rec.clock.of(e), e.msg.point_arm_mm))
        .collect()
}

fn platform_trajectory(inp: &Inputs<'_>) -> Figure {
    let rec = inp.rec;
    let world = &rec.world;
    let path: Vec<(f64, f64)> = world
        .iter()
        .map(|w| (w.msg.robot_pose.x_mm, w.msg.robot_pose.y_mm))
        .collect();
    let gripper: Vec<(f64, f64)> = world
        .iter()
        .map(|w| (w.msg.gripper_world_mm.x, w.msg.gripper_world_mm.y))
        .collect();
    let mut target: Vec<(f64, f64)> = world
        .iter()
        .map(|w| (w.msg.target_world_mm.x, w.msg.target_world_mm.y))
        .collect();
    target.dedup_by(|a, b| (a.0 - b.0).hypot(a.1 - b.1) < 0.5);
    let seen: Vec<(f64, f64)> = if world.is_empty() {
        Vec::new()
    } else {
        valid_estimates(rec)
            .iter()
            .filter_map(|(t, p)| world_at(rec, *t).map(|w| inp.geo.world_from_arm(w, p)))
            .collect()
    };
    let mut p = Panel::new("x in the world frame F0, mm", "y in F0, mm");
    p.equal_aspect = true;
    p = p
        .with(Series::new(
            "platform mid-axle (measured)",
            Mark::Line,
            palette::BLUE,
            path.clone(),
        ))
        .with(Series::new(
            "gripper centre",
            Mark::Line,
            palette::GREEN,
            gripper,
        ))
        .with(Series::new(
            "target as vision saw it (reference)",
            Mark::Crosses,
            palette::PURPLE,
            seen,
        ))
        .with(Series::new(
            "target (truth)",
            if target.len() > 1 {
                Mark::Line
            } else {
                Mark::Dots(8)
            },
            palette::ORANGE,
            target,
        ));
    if let (Some(a), Some(b)) = (path.first(), path.last()) {
        p = p
            .with(Series::new("start", Mark::Dots(6), palette::INK, vec![*a]))
            .with(Series::new("end", Mark::Dots(6), palette::RED, vec![*b]));
    }
    figure(
        (
            "platform-trajectory",
            "Platform trajectory on the floor",
            "thesis fig 7.9, 7.13, 7.22a",
            "Top view of the floor (equal scale on both axes). The platform's mid-axle path \
             and the gripper's path are the simulator's truth; the crosses are the target \
             where each valid vision estimate put it, placed on the floor with the true pose \
             of that instant and the arm mount of the robot geometry (see the summary). The \
             thesis drew measured positions as rectangles and references in bold."
                .to_owned(),
        ),
        &[p],
        (1, (1100, 760)),
        no_world,
    )
}

fn end_effector(inp: &Inputs<'_>) -> Figure {
    let rec = inp.rec;
    let g = inp.geo;
    let moving = |n: &NodeTelemetryJson| n.measured_counts != 0 || n.reference_counts != 0;
    let arm_tm: Vec<&RobotTelemetryJson> = rec
        .telemetry
        .iter()
        .map(|t| &t.msg)
        .filter(|t| moving(&t.link1) || moving(&t.link2))
        .collect();
    let actual: Vec<(f64, f64)> = arm_tm
        .iter()
        .map(|t| g.wrist_from_counts(t.link1.measured_counts, t.link2.measured_counts))
        .collect();
    let reference: Vec<(f64, f64)> = arm_tm
        .iter()
        .map(|t| g.wrist_from_counts(t.link1.reference_counts, t.link2.reference_counts))
        .collect();
    let vision: Vec<(f64, f64)> = valid_estimates(rec)
        .iter()
        .map(|(_, p)| (p.x, p.y))
        .collect();
    let truth: Vec<(f64, f64)> = rec
        .world
        .iter()
        .map(|w| {
            let a = g.arm_from_world(&w.msg, &w.msg.gripper_world_mm);
            (a.x, a.y)
        })
        .collect();
    let target: Vec<(f64, f64)> = rec
        .world
        .iter()
        .map(|w| {
            let a = g.arm_from_world(&w.msg, &w.msg.target_world_mm);
            (a.x, a.y)
        })
        .collect();
    let mut p = Panel::new(
        "x forward of the first joint (arm frame Fm), mm",
        "y up from the first joint, mm",
    );
    p.equal_aspect = true;
    p = p
        .with(Series::new(
            "wrist from the potentiometers (actual)",
            Mark::Line,
            palette::RED,
            actual,
        ))
        .with(Series::new(
            "wrist at the link references (reference)",
            Mark::Dashed,
            palette::INK,
            reference,
        ))
        .with(Series::new(
            "gripper centre (truth)",
            Mark::Line,
            palette::GREEN,
            truth,
        ))
        .with(Series::new(
            "target (truth)",
            Mark::Line,
            palette::ORANGE,
            target,
        ))
        .with(Series::new(
            "target, vision estimate",
            Mark::Crosses,
            palette::PURPLE,
            vision,
        ));
    figure(
        (
            "end-effector",
            "End-effector trajectory in the arm plane",
            "thesis fig 7.22b",
            format!(
                "The arm's vertical plane seen from the side, x forward and y up from the first \
             joint axis (equal scale). The wrist positions follow from /robot/telemetry's link \
             potentiometer readings and references by forward kinematics (eq 6.10–6.11, link \
             lengths {:.0} and {:.0} mm); the crosses are vision's estimates in Fm; the truth \
             lines are the simulator's gripper and target seen from the moving arm base.",
                g.arm.l1_mm, g.arm.l2_mm
            ),
        ),
        &[p],
        (1, (1100, 700)),
        || "No arm telemetry, estimates or world truth in this session.".to_owned(),
    )
}

fn error_dynamics(inp: &Inputs<'_>) -> Figure {
    let rec = inp.rec;
    let g = inp.geo;
    let mut d_truth = Vec::new();
    let mut b_truth = Vec::new();
    let mut gap = Vec::new();
    for w in &rec.world {
        let t = rec.clock.of(w);
        let (d, b) = platform_error(&g.arm_from_world(&w.msg, &w.msg.target_world_mm));
        d_truth.push((t, d));
        b_truth.push((t, b));
        gap.push((t, distance(&w.msg.target_world_mm, &w.msg.gripper_world_mm)));
    }
    let (mut d_vis, mut b_vis) = (Vec::new(), Vec::new());
    for (t, p) in valid_estimates(rec) {
        let (d, b) = platform_error(&p);
        d_vis.push((t, d));
        b_vis.push((t, b));
    }
    let any = !(d_truth.is_empty() && d_vis.is_empty());
    let mut dist = Panel::new(TIME, "distance, mm");
    dist.title = Some("Distance to the target".to_owned());
    dist.y_from_zero = true;
    dist = dist
        .with(Series::new(
            "d_T, platform to target (truth)",
            Mark::Line,
            palette::BLUE,
            d_truth,
        ))
        .with(Series::new(
            "d_T from vision (actual)",
            Mark::Crosses,
            palette::PURPLE,
            d_vis,
        ))
        .with(Series::new(
            "gripper to target (truth)",
            Mark::Line,
            palette::GREEN,
            gap,
        ));
    if any {
        dist = dist.with(Series::new(
            format!("d_r = {:.0} mm (reference)", g.stop_distance_mm),
            Mark::HLine,
            palette::INK,
            vec![(0.0, g.stop_distance_mm)],
        ));
    }
    let mut bearing = Panel::new(TIME, "bearing, degrees (+ left)");
    bearing.title = Some("Bearing of the target from the arm base".to_owned());
    bearing = bearing
        .with(Series::new(
            "bearing (truth)",
            Mark::Line,
            palette::BLUE,
            b_truth,
        ))
        .with(Series::new(
            "bearing from vision (actual)",
            Mark::Crosses,
            palette::PURPLE,
            b_vis,
        ));
    if any {
        bearing = bearing.with(Series::new(
            "0° (reference)",
            Mark::HLine,
            palette::INK,
            vec![(0.0, 0.0)],
        ));
    }
    figure(
        (
            "error-dynamics",
            "Platform error dynamics",
            "thesis fig 7.10, 7.22c",
            "The platform laws' errors over time (SPEC §5): d_T, the floor distance from the arm \
         base to the target, against the stopping distance d_r; and the bearing of the target, \
         which the angular law turns to zero. Lines are the simulator's truth (absent on a real \
         robot), crosses what vision measured (valid estimates, at their frames' capture time). \
         The green line is the gripper's distance to the target: zero at the grip."
                .to_owned(),
        ),
        &[dist, bearing],
        (1, TALL),
        || "No /sim/world and no valid /vision/estimate in this session.".to_owned(),
    )
}

#[derive(Debug, Clone, Copy)]
enum Node {
    LeftWheel,
    RightWheel,
    Link1,
    Link2,
}

fn node_figure(inp: &Inputs<'_>, node: Node) -> Figure {
    let rec = inp.rec;
    let (id, title, thesis, what, unit): (_, _, _, _, _) = match node {
        Node::LeftWheel => (
            "left-wheel",
            "Left wheel: reference, actual and control effort",
            "thesis fig 7.22d",
            "left wheel's velocity loop",
            "velocity, back-EMF counts",
        ),
        Node::RightWheel => (
            "right-wheel",
            "Right wheel: reference, actual and control effort",
            "thesis fig 7.22e",
            "right wheel's velocity loop",
            "velocity, back-EMF counts",
        ),
        Node::Link1 => (
            "link1",
            "First link: reference, actual and control effort",
            "thesis fig 7.22f",
            "first link's position loop",
            "position, potentiometer counts",
        ),
        Node::Link2 => (
            "link2",
            "Second link: reference, actual and control effort",
            "thesis fig 7.22g",
            "second link's position loop",
            "position, potentiometer counts",
        ),
    };
    let pick = |t: &RobotTelemetryJson| match node {
        Node::LeftWheel => t.left_wheel,
        Node::RightWheel => t.right_wheel,
        Node::Link1 => t.link1,
        Node::Link2 => t.link2,
    };
    let series = |f: fn(&NodeTelemetryJson) -> i16| -> Vec<(f64, f64)> {
        rec.telemetry
            .iter()
            .map(|t: &Stamped<RobotTelemetryJson>| (rec.clock.of(t), f64::from(f(&pick(&t.msg)))))
            .collect()
    };
    let mut resp = Panel::new(TIME, unit);
    resp.title = Some("Time response".to_owned());
    // The reference is drawn over the actual value, so a close track still shows both.
    resp = resp
        .with(Series::new(
            "actual",
            Mark::Line,
            palette::RED,
            series(|n| n.measured_counts),
        ))
        .with(Series::new(
            "reference",
            Mark::Dashed,
            palette::INK,
            series(|n| n.reference_counts),
        ));
    let mut effort = Panel::new(TIME, "PWM effort (±512 = ±12 V)");
    effort.title = Some("Control signal".to_owned());
    effort = effort.with(Series::new(
        "control effort",
        Mark::Line,
        palette::BLUE,
        series(|n| n.pwm),
    ));
    figure(
        (
            id,
            title,
            thesis,
            format!(
                "The {what} as the embedded node reports it in /robot/telemetry: reference (dashed) \
             and measured value (solid) in ADC counts, and the PWM effort it applies. The thesis \
             drew the reference dashed, the actual as crosses and the control signal as a line."
            ),
        ),
        &[resp, effort],
        (1, TALL),
        || "No /robot/telemetry in this session.".to_owned(),
    )
}

fn phases(inp: &Inputs<'_>) -> Figure {
    let rec = inp.rec;
    let pts: Vec<(f64, f64)> = rec
        .commands
        .iter()
        .map(|c| (rec.clock.of(c), f64::from(c.msg.phase_code)))
        .collect();
    let mut p = Panel::new(TIME, "phase");
    p.y_names = ["search", "approach", "reach", "grip", "gripped", "lost"]
        .iter()
        .enumerate()
        .map(|(i, n)| (i as i64, (*n).to_owned()))
        .collect();
    for c in &rec.commands {
        let code = i64::from(c.msg.phase_code);
        if !p.y_names.iter().any(|(k, _)| *k == code) {
            p.y_names.push((code, c.msg.phase.clone()));
        }
    }
    p = p.with(Series::new("", Mark::Step, palette::BLUE, pts));
    figure(
        (
            "phases",
            "Sequencer phase",
            "thesis §7.5, SPEC §7",
            "The phase of every /control/command over time: the platform approaches until the \
         target is in the arm's workspace, then the arm reaches and the fingers grip \
         (sequential control, thesis Table 7.2)."
                .to_owned(),
        ),
        &[p],
        (1, (1100, 420)),
        || "No /control/command in this session.".to_owned(),
    )
}

/// A histogram of `samples` over `[lo, hi)` in `bins` bins.
struct Hist {
    /// (left edge, count) of the non-empty bins.
    bars: Vec<(f64, f64)>,
    /// Bin width.
    width: f64,
    /// Samples below `lo`.
    below: usize,
    /// Samples at or above `hi`.
    above: usize,
}

fn histogram(samples: &[f64], lo: f64, hi: f64, bins: usize) -> Hist {
    let bins = bins.max(1);
    let (lo, hi) = if lo.is_finite() && hi.is_finite() && hi > lo {
        (lo, hi)
    } else {
        (0.0, 1.0)
    };
    let width = (hi - lo) / bins as f64;
    let mut counts = vec![0u64; bins];
    let (mut below, mut above) = (0, 0);
    for &s in samples.iter().filter(|s| s.is_finite()) {
        let k = ((s - lo) / width).floor();
        if k < 0.0 {
            below += 1;
        } else if k >= bins as f64 {
            above += 1;
        } else {
            counts[k as usize] += 1;
        }
    }
    let bars = counts
        .iter()
        .enumerate()
        .filter(|(_, c)| **c > 0)
        .map(|(i, c)| (lo + i as f64 * width, *c as f64))
        .collect();
    Hist {
        bars,
        width,
        below,
        above,
    }
}

/// How many samples a histogram leaves out, for its title (empty when none).
fn outside(h: &Hist) -> String {
    match h.below + h.above {
        0 => String::new(),
        n => format!(" ({n} outside the axis)"),
    }
}

/// The empirical CDF of `samples`, thinned to at most ~400 points.
fn cdf(samples: &[f64]) -> Vec<(f64, f64)> {
    let mut v: Vec<f64> = samples.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let step = n.div_ceil(400).max(1);
    let mut out: Vec<(f64, f64)> = v
        .iter()
        .enumerate()
        .step_by(step)
        .map(|(i, x)| (*x, (i + 1) as f64 / n as f64))
        .collect();
    if let Some(last) = v.last()
        && out.last().is_none_or(|p| p.1 < 1.0)
    {
        out.push((*last, 1.0));
    }
    out
}

fn latency(inp: &Inputs<'_>) -> Figure {
    let lat = inp.lat;
    let colors = [
        palette::BLUE,
        palette::GREEN,
        palette::ORANGE,
        palette::PURPLE,
        palette::RED,
    ];
    let mut all: Vec<(String, &[f64])> = lat
        .stages
        .iter()
        .map(|(n, v)| ((*n).to_owned(), v.as_slice()))
        .collect();
    let mut counted = vec!["frames"; all.len()];
    for (measure, v) in lat.end_to_end() {
        all.push((lat.e2e_label(measure), v));
        counted.push(if measure == E2E_PER_COMMAND {
            "commands"
        } else {
            "frames"
        });
    }
    let mut panels = Vec::new();
    let mut cdf_panel = Panel::new("latency, ms", "fraction of samples at or below");
    cdf_panel.title = Some("Cumulative distributions".to_owned());
    for (k, (name, v)) in all.iter().enumerate() {
        let hi = quantile(v, 0.995).map_or(1.0, |q| (q * 1.15).max(0.5));
        let h = histogram(v, 0.0, hi, 40);
        let mut p = Panel::new("latency, ms", counted[k]);
        p.y_from_zero = true;
        p.x_range = Some((0.0, hi));
        let short = name.split(" (").next().unwrap_or(name);
        p.title = Some(if v.is_empty() {
            format!("{short}: no samples")
        } else {
            format!(
                "{short}: p50 {}, p99 {}{}",
                ms_1dp_unit_or_dash(quantile(v, 0.5)),
                ms_1dp_unit_or_dash(quantile(v, 0.99)),
                outside(&h)
            )
        });
        p = p.with(Series::new(
            "",
            Mark::Bars(h.width),
            colors[k % colors.len()],
            h.bars,
        ));
        panels.push(p);
        cdf_panel = cdf_panel.with(Series::new(
            short,
            Mark::Line,
            colors[k % colors.len()],
            cdf(v),
        ));
    }
    panels.push(cdf_panel);
    let bridge_note = if lat.bridge_stamped {
        "Bridge stamps come from /robot/telemetry, which carries the trace of the last command \
         the robot acknowledged: per command counts each distinct command telemetry carried \
         (bridge's own per-command figure in launch's report counts every command written)."
    } else {
        "This recording has no bridge stamps (no /robot/telemetry with a stamped trace): the \
         end-to-end figures shown are capture → control, without the serial write."
    };
    figure(
        (
            "latency",
            "Latency per stage and end to end",
            "thesis fig 7.11, SPEC §8",
            format!(
                "Per-stage latency from the trace stamps, one sample per frame: segment − capture \
             and triangulate − segment from /vision/estimate, control − triangulate from the \
             first /control/command made from the frame, bridge − control from the first \
             command of the frame on the wire. End to end two ways, as launch's report: {} — \
             {}; {} — {}. {bridge_note} Each histogram spans 0 to 1.15 × its 99.5th \
             percentile; the last panel overlays the cumulative distributions.",
                E2E_PER_COMMAND.label,
                E2E_PER_COMMAND.definition,
                E2E_PER_FRAME.label,
                E2E_PER_FRAME.definition,
            ),
        ),
        &panels,
        (2, (1100, 1500)),
        || {
            "No traces with stamps in this session (no estimates, commands or telemetry)."
                .to_owned()
        },
    )
}

fn period(inp: &Inputs<'_>, vision: bool) -> Figure {
    let (v, reference, id, title, what) = if vision {
        (
            inp.vision_ms,
            thesis::VISION_PERIOD_MS,
            "vision-period",
            "Vision period",
            "consecutive /vision/estimate capture stamps",
        )
    } else {
        (
            inp.control_ms,
            thesis::CONTROL_PERIOD_MS,
            "control-period",
            "Control period",
            "consecutive /control/command control stamps",
        )
    };
    // Zoomed on the bulk of the intervals and the thesis's value: the jitter is the point.
    let lo = quantile(v, 0.005).map_or(0.0, |q| q.min(reference));
    let hi = quantile(v, 0.995).map_or(2.0 * reference, |q| q.max(reference));
    let pad = ((hi - lo) * 0.1).max(reference * 0.02);
    let range = ((lo - pad).max(0.0), hi + pad);
    let h = histogram(v, range.0, range.1, 60);
    let mut p = Panel::new("period, ms", "intervals");
    p.x_range = Some(range);
    p.y_from_zero = true;
    p.title = Some(if v.is_empty() {
        "no samples".to_owned()
    } else {
        format!(
            "{} intervals: p50 {}, p99 {}, max {}{}",
            v.len(),
            ms_1dp_unit_or_dash(quantile(v, 0.5)),
            ms_1dp_unit_or_dash(quantile(v, 0.99)),
            ms_1dp_unit_or_dash(quantile(v, 1.0)),
            outside(&h)
        )
    });
    p = p
        .with(Series::new(
            "measured",
            Mark::Bars(h.width),
            palette::BLUE,
            h.bars,
        ))
        .with(Series::new(
            format!("thesis: {reference:.0} ms"),
            Mark::VLine,
            palette::RED,
            vec![(reference, 0.0)],
        ));
    let beyond = match h.below + h.above {
        0 => String::new(),
        n => format!(
            " The axis spans the middle 99% of the intervals and the thesis's value; {n} \
             intervals outside it (restarts, stalls) are counted in the title only."
        ),
    };
    figure(
        (
            id,
            title,
            "thesis §7.3: vision 180 ms, control 60 ms",
            format!(
                "Histogram of the differences of {what}, against the thesis's {reference:.0} ms \
             (red).{beyond}"
            ),
        ),
        &[p],
        (1, WIDE),
        || format!("No samples: fewer than two {what}."),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_counts_and_reports_overflow() {
        let h = histogram(&[-1.0, 0.5, 1.5, 1.6, 9.0, f64::NAN], 0.0, 4.0, 4);
        assert_eq!(h.width, 1.0);
        assert_eq!(h.bars, vec![(0.0, 1.0), (1.0, 2.0)]);
        assert_eq!((h.below, h.above), (1, 1));
        assert_eq!(outside(&h), " (2 outside the axis)");
        let h = histogram(&[10.5], 10.0, 12.0, 4);
        assert_eq!(h.bars, vec![(10.5, 1.0)]);
    }

    #[test]
    fn cdf_ends_at_one() {
        let c = cdf(&(0..1000).map(f64::from).collect::<Vec<_>>());
        assert!(c.len() <= 402);
        assert_eq!(c.last(), Some(&(999.0, 1.0)));
        assert!(c.windows(2).all(|w| w[0].1 <= w[1].1 && w[0].0 <= w[1].0));
        assert!(cdf(&[]).is_empty());
    }
}
