//! `momac experiment step` (fig 6.3–6.5): one node's step response under a law and gains of
//! the experiment's choosing. A link is brought to `--from` by its PI, switched to the law
//! under test, held there, then its reference steps to `--to`; a wheel (both wheels get the
//! reference, so the platform drives straight) steps its velocity reference. The figures are
//! [`step_metrics`]'s — the body's own step tests' — rise 10–90 %, overshoot, settling into
//! a band, steady-state error.
//!
//! On the sim a link's step is also run in process on the body built from the sim's files
//! (the body tests' `link_step`: at rest at `from`, the other link where the experiment held
//! it), and both sets of figures are tabled: the serial line's 20 ms telemetry and latency
//! against the body's 1 ms loop.

use std::time::Duration;

use anyhow::{Context, Result, bail};
use momac_protocol::{BiasQ16, Law, LawConfig};
use momac_sim::body::{Body, BodyStart};
use momac_types::geometry::Pose2;
use momac_types::msg::JointLaw;

use super::output::{self, Mark, Panel, Series};
use super::rig::Rig;
use super::{Common, Files, finish, progress, session_dir};
use momac_sim::body::step_response::{StepMetrics, step_metrics};

/// Settled at the start: within this many counts, still …
const AT_REST_BAND_COUNTS: i32 = 2;
/// … for this long.
const AT_REST_FOR: Duration = Duration::from_millis(300);
const MOVE_TIMEOUT: Duration = Duration::from_secs(15);
/// Held at `from` under the law under test this long before the step.
const HOLD_BEFORE_STEP: Duration = Duration::from_millis(500);

/// The node stepped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum Node {
    Link1,
    Link2,
    Left,
    Right,
}

impl Node {
    /// The protocol's node index.
    fn index(self) -> usize {
        match self {
            Node::Left => 0,
            Node::Right => 1,
            Node::Link1 => 2,
            Node::Link2 => 3,
        }
    }

    fn link(self) -> Option<usize> {
        self.index().checked_sub(2)
    }
}

/// The law under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum LawArg {
    /// PI, eq 6.9.
    Pi,
    /// P + bias, eq 7.47–7.48 (links only; the bias lines of controller.toml).
    PBias,
}

/// `momac experiment step`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    #[command(flatten)]
    pub(crate) common: Common,
    /// The node stepped.
    #[arg(long, value_enum, default_value = "link1")]
    node: Node,
    /// The law (default: controller.toml's joints.law for a link; a wheel runs its PI).
    #[arg(long, value_enum)]
    law: Option<LawArg>,
    /// Proportional gain, per 256 (default: controller.toml's for the node and law).
    #[arg(long)]
    kp: Option<i32>,
    /// Integral gain, per 256 (PI only; default: controller.toml's).
    #[arg(long)]
    ki: Option<i32>,
    /// Start, counts: pot counts for a link, back-EMF counts for a wheel (default: link 1
    /// 300, link 2 500, wheels 0).
    #[arg(long, allow_hyphen_values = true)]
    from: Option<i16>,
    /// Target, counts (default: 150 counts above --from for a link, 120 for a wheel).
    #[arg(long, allow_hyphen_values = true)]
    to: Option<i16>,
    /// The other link's reference while a link steps, pot counts (default: its 0 rad, link 1
    /// level or link 2 in line, as the thesis's tuning held it).
    #[arg(long)]
    other: Option<u16>,
    /// How long the response is recorded after the step, s.
    #[arg(long, default_value_t = 4.0)]
    duration_s: f64,
    /// The settling band, counts either side of --to (default: 2 % of the step, at least one
    /// count).
    #[arg(long)]
    band: Option<f64>,
}

/// What the experiment runs, resolved from the flags and controller.toml.
#[derive(Debug, Clone, Copy)]
struct Plan {
    node: Node,
    law: JointLaw,
    kp: i32,
    ki: i32,
    from: i16,
    to: i16,
    other: u16,
    duration: Duration,
}

impl Args {
    pub(crate) fn check(&self, files: &Files) -> Result<()> {
        self.plan(files).map(|_| ())
    }

    fn plan(&self, files: &Files) -> Result<Plan> {
        let c = &files.controller;
        let law = match (self.node.link(), self.law) {
            (None, Some(LawArg::PBias)) => bail!("--law p-bias is for a link: a wheel runs its PI"),
            (None, _) | (Some(_), Some(LawArg::Pi)) => JointLaw::Pi,
            (Some(_), Some(LawArg::PBias)) => JointLaw::PBias,
            (Some(_), None) => c.joints.law,
        };
        let (kp, ki) = match (self.node.link(), law) {
            (None, _) => (c.wheel_pi.kp, c.wheel_pi.ki),
            (Some(l), JointLaw::Pi) => (c.joints.pi[l].kp, c.joints.pi[l].ki),
            (Some(l), JointLaw::PBias) => (c.joints.p_bias[l].kp, 0),
        };
        let kp = self.kp.unwrap_or(kp);
        let ki = if law == JointLaw::PBias {
            if self.ki.is_some_and(|k| k != 0) {
                bail!("--ki is for the PI: P + bias has no integral");
            }
            0
        } else {
            self.ki.unwrap_or(ki)
        };
        let max = momac_types::config::MAX_GAIN as i32;
        for (name, g) in [("--kp", kp), ("--ki", ki)] {
            if !(0..=max).contains(&g) {
                bail!("{name} {g} is outside 0..={max} (per 256)");
            }
        }
        let from = self.from.unwrap_or(match self.node {
            Node::Link1 => 300,
            Node::Link2 => 500,
            _ => 0,
        });
        let to = self
            .to
            .unwrap_or(from + if self.node.link().is_some() { 150 } else { 120 });
        if from == to {
            bail!("--from and --to are both {from}: no step");
        }
        if !(self.duration_s.is_finite() && (0.5..=120.0).contains(&self.duration_s)) {
            bail!("--duration-s must be 0.5..=120 s");
        }
        if self.band.is_some_and(|b| !(b.is_finite() && b > 0.0)) {
            bail!("--band must be a positive number of counts");
        }
        let mut other = 0;
        match self.node.link() {
            Some(l) => {
                let o = 1 - l;
                other = match self.other {
                    Some(c) => c,
                    None => files.robot.pots()[o]
                        .counts(0.0)
                        .context("the other link's 0 rad is outside its potentiometer")?,
                };
                // The end stops are checked again on every command; here so that a bad flag
                // is a usage error before anything moves.
                let range = super::rig::joint_range(files);
                for (what, link, c) in [("--from", l, from), ("--to", l, to)] {
                    let (lo, hi) = range[link];
                    if !(i32::from(lo)..=i32::from(hi)).contains(&i32::from(c)) {
                        bail!(
                            "{what} {c} is outside link {}'s {lo}..={hi} counts (the end stops of \
                             physics.toml less the margin)",
                            link + 1
                        );
                    }
                }
                let (lo, hi) = range[o];
                if !(lo..=hi).contains(&other) {
                    bail!(
                        "--other {other} is outside link {}'s {lo}..={hi} counts",
                        o + 1
                    );
                }
            }
            None => {
                let limit = momac_bridge::convert::WHEEL_REF_LIMIT_COUNTS;
                if from.abs() > limit || to.abs() > limit {
                    bail!("wheel references are at most ±{limit} back-EMF counts");
                }
            }
        }
        Ok(Plan {
            node: self.node,
            law,
            kp,
            ki,
            from,
            to,
            other,
            duration: Duration::from_secs_f64(self.duration_s),
        })
    }
}

/// The law under test as the protocol carries it (P + bias with controller.toml's lines).
fn law_config(files: &Files, plan: &Plan) -> LawConfig {
    let zero = BiasQ16 {
        slope_q16: 0,
        offset_q16: 0,
    };
    let mut cfg = LawConfig {
        node: plan.node.index() as u8,
        law: Law::Pi,
        kp: plan.kp as u32,
        ki: plan.ki as u32,
        bias_minus: zero,
        bias_plus: zero,
    };
    if let (Some(l), JointLaw::PBias) = (plan.node.link(), plan.law) {
        // The controller file's lines, converted exactly as bridge converts them.
        let mut c = files.controller.clone();
        c.joints.p_bias[l].kp = plan.kp;
        cfg = momac_bridge::convert::law_configs(&c, JointLaw::PBias)[2 + l];
    }
    cfg
}

/// Runs the experiment.
pub(crate) fn run(args: &Args, files: &Files) -> Result<()> {
    let plan = args.plan(files)?;
    let dir = session_dir(&args.common, "step")?;
    let mut rig = Rig::open(&args.common, files, &dir)?;
    let result = respond(files, &plan, &mut rig);
    let (t0, trace) = finish(rig, &dir, result)?;
    report(args, &plan, &dir, t0, &trace)
}

/// One sample of the response: time, reference, measured, PWM.
type Point = (f64, i16, i16, i16);

fn respond(files: &Files, plan: &Plan, rig: &mut Rig) -> Result<(f64, Vec<Point>)> {
    let n = plan.node.index();
    rig.set_links_pi()?;
    let cfg = law_config(files, plan);
    let mut refs = [0u16; 2];
    let step_to = |refs: &mut [u16; 2], c: i16| {
        if let Some(l) = plan.node.link() {
            refs[l] = c.max(0) as u16;
            refs[1 - l] = plan.other;
        }
    };
    step_to(&mut refs, plan.from);
    match plan.node.link() {
        Some(_) => {
            progress("step", &format!("to {} counts on the PI", plan.from));
            rig.move_links(refs, AT_REST_BAND_COUNTS, AT_REST_FOR, MOVE_TIMEOUT)?;
            rig.set_law(cfg)?;
            rig.run_for(HOLD_BEFORE_STEP)?;
        }
        None => {
            rig.set_law(cfg)?;
            let hold = rig.latest().context("telemetry")?;
            let arm = [hold.nodes[2], hold.nodes[3]].map(|s| s.measured_counts.max(0) as u16);
            rig.set_command([plan.from; 2], Some(arm))?;
            rig.run_for(Duration::from_secs(1) + HOLD_BEFORE_STEP)?;
        }
    }
    progress("step", &format!("{} → {} counts", plan.from, plan.to));
    let t0 = rig.latest().context("telemetry")?.t_s;
    let mark = rig.samples().len();
    match plan.node.link() {
        Some(_) => {
            step_to(&mut refs, plan.to);
            rig.set_command([0, 0], Some(refs))?;
        }
        None => {
            let s = rig.latest().context("telemetry")?;
            let arm = [s.nodes[2], s.nodes[3]].map(|s| s.measured_counts.max(0) as u16);
            rig.set_command([plan.to; 2], Some(arm))?;
        }
    }
    rig.run_for(plan.duration)?;
    if plan.node.link().is_none() {
        // The platform is rolling: stop it before anything else.
        rig.stop()?;
    }
    let trace = rig.samples()[mark..]
        .iter()
        .map(|s| {
            let x = s.nodes[n];
            (s.t_s, x.reference_counts, x.measured_counts, x.pwm)
        })
        .collect();
    Ok((t0, trace))
}

/// The same step in process on the body built from the sim's files: `(t_s, measured)` every
/// millisecond from the step.
fn in_process(args: &Args, plan: &Plan) -> Result<Option<Vec<(f64, f64)>>> {
    let (Some(link), None) = (plan.node.link(), &args.common.port) else {
        return Ok(None);
    };
    let dir = args.common.sim_config_dir();
    let robot = momac_types::config::load_robot(dir.join("robot.toml"))?;
    let controller = momac_types::config::load_controller(dir.join("controller.toml"))?;
    let physics = momac_sim::body::load_physics(dir.join("physics.toml"))?;
    let pots = robot.pots();
    let mut joint_rad = [0.0; 2];
    joint_rad[link] = pots[link].angle_rad(f64::from(plan.from));
    joint_rad[1 - link] = pots[1 - link].angle_rad(f64::from(plan.other));
    let start = BodyStart {
        pose: Pose2::default(),
        joint_rad,
    };
    let mut body = Body::new(&physics, &robot, &controller, start)
        .context("the in-process body at the step's start")?;
    let n = plan.node.index();
    let other = controller.joints.pi[1 - link];
    body.set_law(2 + 1 - link, JointLaw::Pi, other.kp, other.ki, None)
        .context("the other link's PI")?;
    let bias = (plan.law == JointLaw::PBias).then(|| {
        let g = controller.joints.p_bias[link];
        (g.bias_minus, g.bias_plus)
    });
    body.set_law(n, plan.law, plan.kp, plan.ki, bias)
        .context("the law under test in process")?;
    let mut refs = [0u16; 2];
    refs[link] = plan.to.max(0) as u16;
    refs[1 - link] = plan.other;
    body.set_joint_refs(refs);
    let t0 = body.time_s();
    let steps = (plan.duration.as_secs_f64() * 1000.0).round() as usize;
    Ok(Some(
        (0..steps)
            .map(|_| {
                body.step(0.001);
                (
                    body.time_s() - t0,
                    f64::from(body.nodes()[n].measured_counts),
                )
            })
            .collect(),
    ))
}

fn figures(m: &StepMetrics) -> [String; 5] {
    let opt = |v: Option<f64>| v.map_or("never".to_owned(), |t| format!("{t:.3} s"));
    [
        opt(m.rise_s),
        format!(
            "{:.1} counts ({:.1} %)",
            m.overshoot_counts, m.overshoot_pct
        ),
        opt(m.settle_s),
        format!("±{:.1} counts", m.band_counts),
        format!("{:+.2} counts", m.steady_error_counts),
    ]
}

fn report(args: &Args, plan: &Plan, dir: &std::path::Path, t0: f64, trace: &[Point]) -> Result<()> {
    let (from, to) = (f64::from(plan.from), f64::from(plan.to));
    let measured: Vec<(f64, f64)> = trace.iter().map(|p| (p.0, f64::from(p.2))).collect();
    let m = step_metrics(&measured, t0, from, to, args.band)?;
    let ip = in_process(args, plan)?;
    let ip_m = ip
        .as_ref()
        .map(|t| step_metrics(t, 0.0, from, to, args.band))
        .transpose()?;
    let mut csv = String::from("t_s,reference_counts,measured_counts,pwm\n");
    for p in trace {
        csv.push_str(&format!("{:.4},{},{},{}\n", p.0 - t0, p.1, p.2, p.3));
    }
    let law = match plan.law {
        JointLaw::Pi => format!("PI kp {} ki {}", plan.kp, plan.ki),
        JointLaw::PBias => format!("P + bias kp {} (controller.toml's lines)", plan.kp),
    };
    let mut table = format!(
        "momac experiment step (fig 6.3–6.5): {:?} {} → {} counts, {law}\n\n",
        plan.node, plan.from, plan.to
    );
    let names = [
        "rise time (10–90 %)",
        "overshoot",
        "settling time",
        "settling band",
        "steady-state error",
    ];
    let ours = figures(&m);
    let theirs = ip_m.as_ref().map(figures);
    table.push_str(&format!(
        "{:22} {:>24}{}\n",
        "",
        "serial line (20 ms)",
        if theirs.is_some() {
            format!(" {:>24}", "in process (1 ms)")
        } else {
            String::new()
        }
    ));
    for (i, name) in names.iter().enumerate() {
        table.push_str(&format!(
            "{name:22} {:>24}{}\n",
            ours[i],
            theirs
                .as_ref()
                .map_or(String::new(), |t| format!(" {:>24}", t[i]))
        ));
    }
    let mut metrics =
        String::from("source,rise_s,overshoot_counts,settle_s,band_counts,steady_error_counts\n");
    for (what, x) in [("serial", Some(m)), ("in_process", ip_m)] {
        if let Some(x) = x {
            let o = |v: Option<f64>| v.map_or(String::new(), |t| format!("{t:.4}"));
            metrics.push_str(&format!(
                "{what},{},{:.2},{},{:.2},{:.3}\n",
                o(x.rise_s),
                x.overshoot_counts,
                o(x.settle_s),
                x.band_counts,
                x.steady_error_counts
            ));
        }
    }
    output::write(dir, "step.csv", &csv)?;
    output::write(dir, "metrics.csv", &metrics)?;
    output::write(dir, "table.txt", &table)?;
    let mut series = vec![
        Series::new(
            "reference",
            Mark::Line,
            trace.iter().map(|p| (p.0 - t0, f64::from(p.1))).collect(),
        ),
        Series::new(
            "measured",
            Mark::Line,
            measured.iter().map(|p| (p.0 - t0, p.1)).collect(),
        ),
    ];
    if let Some(t) = &ip {
        series.push(Series::new("in process", Mark::Line, t.clone()));
    }
    let panels = [
        Panel {
            title: format!("{:?}: step {} → {}, {law}", plan.node, plan.from, plan.to),
            x_label: "time since the step, s".into(),
            y_label: "counts".into(),
            series,
        },
        Panel {
            title: "effort".into(),
            x_label: "time since the step, s".into(),
            y_label: "PWM counts".into(),
            series: vec![Series::new(
                "PWM",
                Mark::Line,
                trace.iter().map(|p| (p.0 - t0, f64::from(p.3))).collect(),
            )],
        },
    ];
    output::write(dir, "plot.svg", &output::svg(&panels))?;
    println!("{table}");
    println!("session: {}", dir.display());
    Ok(())
}
