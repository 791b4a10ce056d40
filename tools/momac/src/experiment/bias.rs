//! `momac experiment bias` (§7.4, fig 7.17–7.18, eq 7.40–7.43): the gravity-bias
//! identification of [`momac_sim::body::identify`], through the serial line. At each position
//! of the plan the link is brought to rest by its PI, then driven by a constant duty raised by
//! one PWM count per telemetry frame (the plan's one count per 20 ms) from zero — once upwards,
//! once downwards — until its reading moves; a sample belongs to `u⁺` if the count rose, `u⁻`
//! if it fell, and a least-squares line is fitted per direction and link.
//!
//! The constant duty is the P + bias law with `kp = 0` and both lines `u = 0·θ + duty`: the
//! firmware picks `u⁺`, `u⁻` or their mean by the error's sign (eq 7.47–7.48), and all three
//! are the duty; the proportional term, the only one the motor's polarity signs, is zero. So
//! the protocol needs nothing new.
//!
//! A coarse ramp (`--coarse-step` counts a frame) first finds roughly where the link breaks
//! away; the fine ramp then starts a few coarse steps below it, from rest again. Below the
//! breakaway the link does not move whatever the duty's history, so this finds what a ramp
//! from zero finds, in a fraction of the time.

use std::time::Duration;

use anyhow::{Context, Result, bail};
use momac_protocol::{BiasQ16, Law, LawConfig};
use momac_sim::body::identify::{fit_line, predicted_breakaway};
use momac_sim::body::{BreakawaySample, IdentificationPlan, IdentifiedLines, identify_bias_lines};
use momac_types::config::{
    BiasLine, ControllerConfig, PBiasGains, RobotConfig, Source, parse_controller,
};

use super::fit::{distinct, pick};
use super::output::{self, Mark, Panel, Series};
use super::rig::Rig;
use super::{Common, Files, finish, progress, session_dir};

/// Brought to rest by the PI within this many counts of the position, still …
const AT_REST_BAND_COUNTS: i32 = 2;
/// … for this long.
const AT_REST_FOR: Duration = Duration::from_millis(300);
const MOVE_TIMEOUT: Duration = Duration::from_secs(15);
/// At zero duty the link may slip this many counts off the PI's position and still count as
/// held by friction there.
const UNHELD_SLIP_COUNTS: u16 = 2;
/// The fine ramp starts at this fraction of the coarse ramp's breakaway duty: the coarse ramp
/// finds it late (the duty rises a coarse step a frame while the link covers the fraction of
/// a count the reading needs), by up to a third on the sim's slow link 1.
const FINE_START_FRACTION: f64 = 0.6;

/// Where a fine ramp starts below a breakaway `effort` found coarsely, |PWM counts|.
fn fine_start(effort: i16) -> i16 {
    (f64::from(effort.abs()) * FINE_START_FRACTION).floor() as i16
}

/// `momac experiment bias`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    #[command(flatten)]
    pub(crate) common: Common,
    /// Positions per link, picked evenly from the thesis plan's (link 1 290..=390 by 10,
    /// link 2 520..=625 by 15 counts); 0: all of them.
    #[arg(long, default_value_t = 0, value_name = "N")]
    positions: usize,
    /// The coarse ramp's step, PWM counts a frame (1: no coarse ramp, one from zero).
    #[arg(long, default_value_t = 8, value_name = "COUNTS")]
    coarse_step: i16,
    /// The largest duty a ramp applies, PWM counts (default: robot.toml's pwm_limit); a
    /// position where it does not move the link is reported as stalled.
    #[arg(long, value_name = "COUNTS")]
    max_duty: Option<i16>,
}

impl Args {
    pub(crate) fn check(&self, files: &Files) -> Result<()> {
        if !(1..=64).contains(&self.coarse_step) {
            bail!("--coarse-step must be 1..=64 PWM counts");
        }
        if let Some(d) = self.max_duty
            && !(1..=files.robot.pwm_limit()).contains(&d)
        {
            bail!(
                "--max-duty must be 1..={} PWM counts (robot.toml's pwm_limit)",
                files.robot.pwm_limit()
            );
        }
        if self.positions == 1 {
            bail!("--positions must be 0 (all) or at least 2 (a line needs two)");
        }
        // The other link's plan angle must be a reference the end stops allow.
        let plan = plan(self);
        for l in 0..2 {
            let other = 1 - l;
            if files.robot.pots()[other]
                .counts(plan.other_link_rad[l])
                .is_none()
            {
                bail!(
                    "link {}: the plan's angle is outside the potentiometer",
                    other + 1
                );
            }
        }
        Ok(())
    }
}

/// The thesis plan (identify.rs's), with `--positions` of its positions.
fn plan(args: &Args) -> IdentificationPlan {
    let mut p = IdentificationPlan::thesis();
    for l in 0..2 {
        p.positions_counts[l] = pick(&p.positions_counts[l], args.positions);
    }
    p
}

/// How one ramp ended (as identify.rs's ramps end).
enum Ramp {
    Moved(BreakawaySample),
    Stalled,
    Unheld,
}

/// The law that applies `duty` PWM counts whatever the position and the reference.
fn constant_duty(link: usize, duty: i16) -> LawConfig {
    let line = BiasQ16 {
        slope_q16: 0,
        offset_q16: i32::from(duty) << 16,
    };
    LawConfig {
        node: 2 + link as u8,
        law: Law::PBias,
        kp: 0,
        ki: 0,
        bias_minus: line,
        bias_plus: line,
    }
}

/// Runs the experiment.
pub(crate) fn run(args: &Args, files: &Files) -> Result<()> {
    let dir = session_dir(&args.common, "bias")?;
    let plan = plan(args);
    let mut rig = Rig::open(&args.common, files, &dir)?;
    let result = sweep(args, files, &plan, &mut rig);
    let ramps = finish(rig, &dir, result)?;
    let lines = [fit(0, &ramps[0])?, fit(1, &ramps[1])?];
    report(args, files, &plan, &dir, &lines)
}

/// What the ramps of one link gave.
#[derive(Debug, Default)]
struct LinkRamps {
    samples: Vec<BreakawaySample>,
    stalled: Vec<u16>,
    unheld: Vec<u16>,
}

fn sweep(
    args: &Args,
    files: &Files,
    plan: &IdentificationPlan,
    rig: &mut Rig,
) -> Result<[LinkRamps; 2]> {
    rig.set_links_pi()?;
    let pots = files.robot.pots();
    let mut out: [LinkRamps; 2] = Default::default();
    let limit = args.max_duty.unwrap_or(files.robot.pwm_limit());
    for link in 0..2 {
        let other = 1 - link;
        let mut refs = [0u16; 2];
        refs[other] = pots[other]
            .counts(plan.other_link_rad[link])
            .context("the plan's angle of the other link")?;
        for &c in &plan.positions_counts[link] {
            refs[link] = c;
            for direction in [1i16, -1] {
                let mut start = 0;
                if args.coarse_step > 1 {
                    match ramp(rig, plan, link, refs, direction, 0, args.coarse_step, limit)? {
                        Ramp::Moved(s) => start = fine_start(s.effort_counts),
                        other => {
                            record(&mut out[link], link, c, other, direction * limit);
                            continue;
                        }
                    }
                }
                let mut r = ramp(rig, plan, link, refs, direction, start, 1, limit)?;
                // Moved at the fine ramp's first duty: the breakaway may lie below it (the
                // reading's count boundary can be far from where the link rests); again
                // from lower down.
                while let Ramp::Moved(s) = &r
                    && start > 0
                    && s.effort_counts.abs() <= start + 1
                {
                    start = fine_start(start);
                    r = ramp(rig, plan, link, refs, direction, start, 1, limit)?;
                }
                if let Ramp::Moved(s) = &r {
                    progress(
                        "bias",
                        &format!(
                            "link {} at {} counts: moved {} at {} PWM",
                            link + 1,
                            s.position_counts,
                            if s.moved_up { "up" } else { "down" },
                            s.effort_counts
                        ),
                    );
                }
                record(&mut out[link], link, c, r, direction * limit);
            }
        }
    }
    rig.set_links_pi()?;
    Ok(out)
}

/// Files a ramp's outcome; `last_duty` is where a stalled ramp gave up.
fn record(r: &mut LinkRamps, link: usize, position: u16, ramp: Ramp, last_duty: i16) {
    match ramp {
        Ramp::Moved(s) => r.samples.push(s),
        Ramp::Stalled => {
            progress(
                "bias",
                &format!(
                    "link {} at {position} counts: {last_duty} PWM (the limit) did not move it",
                    link + 1
                ),
            );
            r.stalled.push(position);
        }
        Ramp::Unheld => {
            progress(
                "bias",
                &format!(
                    "link {} at {position} counts: it moved at zero duty",
                    link + 1
                ),
            );
            r.unheld.push(position);
        }
    }
}

/// One ramp of duties `direction·k`, `k = start, start + step, …` up to the PWM limit, one a
/// telemetry frame, from rest at `refs` (the link under test back on its PI to get there).
#[allow(clippy::too_many_arguments)]
fn ramp(
    rig: &mut Rig,
    plan: &IdentificationPlan,
    link: usize,
    refs: [u16; 2],
    direction: i16,
    start: i16,
    step: i16,
    limit: i16,
) -> Result<Ramp> {
    rig.set_links_pi()?;
    rig.move_links(refs, AT_REST_BAND_COUNTS, AT_REST_FOR, MOVE_TIMEOUT)?;
    let node = 2 + link;
    // Off the PI to zero duty: the link, held still by the PI's effort, may slip a count
    // before friction alone holds it (the PI leaves it ±1 count, not dead still). It is at
    // rest once it has not moved for the settle time; one that keeps going — or slides more
    // than a few counts — is not held by friction there, and has no breakaway to measure.
    rig.set_law(constant_duty(link, 0))?;
    let reading = |rig: &Rig| rig.latest().map(|s| s.nodes[node].measured_counts);
    let first = reading(rig).context("telemetry")?;
    let settle = Duration::from_secs_f64(plan.settle_s);
    let mut at_rest = first;
    let mut quiet_since = rig.next_sample()?.t_s;
    loop {
        let s = rig.next_sample()?;
        let m = s.nodes[node].measured_counts;
        if m.abs_diff(first) > UNHELD_SLIP_COUNTS {
            rig.set_links_pi()?;
            return Ok(Ramp::Unheld);
        }
        if m != at_rest {
            at_rest = m;
            quiet_since = s.t_s;
        } else if s.t_s - quiet_since >= settle.as_secs_f64() {
            break;
        }
    }
    let moved = |m: i16| m.abs_diff(at_rest) >= plan.motion_counts;
    let mut k = start.max(step);
    while k <= limit {
        rig.set_law(constant_duty(link, direction * k))?;
        let s = rig.next_sample()?;
        let m = s.nodes[node].measured_counts;
        if moved(m) {
            // Zero at once: the link must not run on while the PI is set up again.
            rig.set_law(constant_duty(link, 0))?;
            return Ok(Ramp::Moved(BreakawaySample {
                position_counts: at_rest.max(0) as u16,
                // The duty in force when the motion was seen, as the in-process ramp logs it.
                effort_counts: s.nodes[node].pwm,
                moved_up: m > at_rest,
            }));
        }
        k += step;
    }
    rig.set_law(constant_duty(link, 0))?;
    Ok(Ramp::Stalled)
}

/// The two lines of one link through its samples.
fn fit(link: usize, r: &LinkRamps) -> Result<IdentifiedLines> {
    let line = |up: bool| -> Result<(BiasLine, f64)> {
        let pts: Vec<(f64, f64)> = r
            .samples
            .iter()
            .filter(|s| s.moved_up == up)
            .map(|s| (f64::from(s.position_counts), f64::from(s.effort_counts)))
            .collect();
        let n = distinct(&pts);
        if n < 2 {
            bail!(
                "link {}: {n} position(s) moved the count {}; a line needs two",
                link + 1,
                if up { "up" } else { "down" }
            );
        }
        Ok(fit_line(&pts))
    };
    let ((minus, rms_minus_counts), (plus, rms_plus_counts)) = (line(false)?, line(true)?);
    Ok(IdentifiedLines {
        minus,
        plus,
        samples: r.samples.clone(),
        stalled_counts: r.stalled.clone(),
        unheld_counts: r.unheld.clone(),
        rms_minus_counts,
        rms_plus_counts,
    })
}

/// controller.toml's `p_bias` lines for the identified lines, each link with `kp`.
pub(crate) fn p_bias_lines(gains: &[PBiasGains; 2]) -> String {
    let mut s = String::new();
    for (i, g) in gains.iter().enumerate() {
        if i > 0 {
            s.push('\n');
        }
        s.push_str(&format!(
            "[joints.link{}]\n# eq 7.4{}–7.4{}, θ in ADC counts, u in PWM counts\n\
             p_bias = {{ kp = {}, minus = {{ slope = {:.4}, offset = {:.4} }}, plus = {{ slope = {:.4}, offset = {:.4} }} }}\n",
            i + 1,
            2 * i,
            2 * i + 1,
            g.kp,
            g.bias_minus.slope,
            g.bias_minus.offset,
            g.bias_plus.slope,
            g.bias_plus.offset
        ));
    }
    s
}

/// controller.toml's `text` with both links' `p_bias` replaced by `lines`, parsed and
/// validated as loading the file would: the P + bias gains the file then holds.
pub(crate) fn check_p_bias_lines(text: &str, lines: &str) -> Result<[PBiasGains; 2]> {
    let mut doc: toml_edit::DocumentMut = text.parse().context("controller.toml is not TOML")?;
    let new: toml_edit::DocumentMut = lines.parse().context("the p_bias lines are not TOML")?;
    for l in ["link1", "link2"] {
        doc["joints"][l]["p_bias"] = new["joints"][l]["p_bias"].clone();
    }
    let c: ControllerConfig = parse_controller(&Source::from_text(
        "controller.toml (with the new p_bias)",
        doc.to_string(),
    ))?;
    Ok(c.joints.p_bias)
}

/// The line's value at `counts`.
fn at(line: BiasLine, counts: f64) -> f64 {
    line.slope * counts + line.offset
}

/// What the sim's own configuration says, for the check: its files, the model's breakaways
/// and the in-process identification on the same plan.
struct SimTruth {
    robot: RobotConfig,
    physics: momac_sim::body::BodyParams,
    /// The plan as the sim's body saw it (the other link's true angle).
    plan: IdentificationPlan,
    in_process: [IdentifiedLines; 2],
}

fn sim_truth(args: &Args, files: &Files, plan: &IdentificationPlan) -> Result<Option<SimTruth>> {
    if args.common.port.is_some() {
        return Ok(None);
    }
    let dir = args.common.sim_config_dir();
    let robot = momac_types::config::load_robot(dir.join("robot.toml"))?;
    let controller = momac_types::config::load_controller(dir.join("controller.toml"))?;
    let physics = momac_sim::body::load_physics(dir.join("physics.toml"))?;
    // The other link was held at the reading momac's pot line gives the plan's angle; its
    // true angle is what the sim's line makes of that reading (the same unless --sim-config
    // gave the sim other pots).
    let mut sim_plan = plan.clone();
    for l in 0..2 {
        let o = 1 - l;
        if let Some(c) = files.robot.pots()[o].counts(plan.other_link_rad[l]) {
            sim_plan.other_link_rad[l] = robot.pots()[o].angle_rad(f64::from(c));
        }
    }
    let in_process = identify_bias_lines(&physics, &robot, &controller, &sim_plan)
        .context("the in-process identification on the sim's files")?;
    Ok(Some(SimTruth {
        robot,
        physics,
        plan: sim_plan,
        in_process,
    }))
}

fn report(
    args: &Args,
    files: &Files,
    plan: &IdentificationPlan,
    dir: &std::path::Path,
    lines: &[IdentifiedLines; 2],
) -> Result<()> {
    let kp = files.controller.joints.p_bias.map(|g| g.kp);
    let gains = [lines[0].gains(kp[0]), lines[1].gains(kp[1])];
    let toml_lines = p_bias_lines(&gains);
    check_p_bias_lines(&files.controller_text, &toml_lines)?;
    let truth = sim_truth(args, files, plan)?;
    let predicted = |link: usize, counts: u16| {
        truth.as_ref().map(|t| {
            let mut joint_rad = [t.plan.other_link_rad[link]; 2];
            joint_rad[link] = t.robot.pots()[link].angle_rad(f64::from(counts));
            predicted_breakaway(&t.physics, &t.robot, link, joint_rad)
        })
    };

    let mut csv = String::from("link,position_counts,direction,effort_counts,predicted_counts\n");
    let mut table = String::from(
        "momac experiment bias (§7.4, fig 7.17–7.18, eq 7.40–7.43)\n\n\
         link  position  moved  duty PWM  predicted  late\n",
    );
    let mut worst_late: f64 = 0.0;
    for (link, l) in lines.iter().enumerate() {
        for s in &l.samples {
            let p =
                predicted(link, s.position_counts).map(|(um, up)| if s.moved_up { up } else { um });
            let e = f64::from(s.effort_counts);
            // How far beyond the model's breakaway, in the duty's direction.
            let late = p.map(|p| (e - p) * e.signum());
            if let Some(x) = late {
                worst_late = worst_late.max(x.abs());
            }
            csv.push_str(&format!(
                "{},{},{},{},{}\n",
                link + 1,
                s.position_counts,
                if s.moved_up { "up" } else { "down" },
                s.effort_counts,
                p.map_or(String::new(), |p| format!("{p:.2}"))
            ));
            table.push_str(&format!(
                "  {}     {:4}     {:4}   {:6}    {:>8}  {:>5}\n",
                link + 1,
                s.position_counts,
                if s.moved_up { "up" } else { "down" },
                s.effort_counts,
                p.map_or("-".into(), |p| format!("{p:.1}")),
                late.map_or("-".into(), |x| format!("{x:+.1}"))
            ));
        }
    }
    table.push('\n');
    for (link, l) in lines.iter().enumerate() {
        table.push_str(&format!(
            "link {}: u- = {:.4}·θ {:+.4} (rms {:.1}), u+ = {:.4}·θ {:+.4} (rms {:.1}) PWM counts\n",
            link + 1,
            l.minus.slope,
            l.minus.offset,
            l.rms_minus_counts,
            l.plus.slope,
            l.plus.offset,
            l.rms_plus_counts
        ));
        if !l.stalled_counts.is_empty() || !l.unheld_counts.is_empty() {
            table.push_str(&format!(
                "        no breakaway: stalled at {:?}, moved at zero duty at {:?}\n",
                l.stalled_counts, l.unheld_counts
            ));
        }
        if let Some(t) = &truth {
            let ip = &t.in_process[link];
            let worst = plan.positions_counts[link]
                .iter()
                .map(|&c| {
                    let c = f64::from(c);
                    (at(l.minus, c) - at(ip.minus, c))
                        .abs()
                        .max((at(l.plus, c) - at(ip.plus, c)).abs())
                })
                .fold(0.0, f64::max);
            table.push_str(&format!(
                "        in process (identify.rs, same plan): u- = {:.4}·θ {:+.4}, u+ = {:.4}·θ {:+.4}; \
                 the lines differ by at most {worst:.1} PWM counts over the positions\n",
                ip.minus.slope, ip.minus.offset, ip.plus.slope, ip.plus.offset
            ));
        }
    }
    if truth.is_some() {
        table.push_str(&format!(
            "breakaways vs the model's (predicted_breakaway): at most {worst_late:.1} PWM counts \
             apart\n"
        ));
    }
    table.push_str("\ncontroller.toml (controller-p-bias.toml):\n");
    table.push_str(&toml_lines);

    output::write(dir, "points.csv", &csv)?;
    output::write(dir, "table.txt", &table)?;
    output::write(dir, "controller-p-bias.toml", &toml_lines)?;
    let panels: Vec<Panel> = (0..2)
        .map(|link| {
            let l = &lines[link];
            let pos = &plan.positions_counts[link];
            let (lo, hi) = (
                f64::from(*pos.iter().min().unwrap_or(&0)),
                f64::from(*pos.iter().max().unwrap_or(&1)),
            );
            let line = |b: BiasLine| vec![(lo, at(b, lo)), (hi, at(b, hi))];
            let dots = |up: bool| -> Vec<(f64, f64)> {
                l.samples
                    .iter()
                    .filter(|s| s.moved_up == up)
                    .map(|s| (f64::from(s.position_counts), f64::from(s.effort_counts)))
                    .collect()
            };
            let mut series = vec![
                Series::new("u- samples", Mark::Dots, dots(false)),
                Series::new("u+ samples", Mark::Dots, dots(true)),
                Series::new("u- fit", Mark::Line, line(l.minus)),
                Series::new("u+ fit", Mark::Line, line(l.plus)),
            ];
            if let Some(t) = &truth {
                series.push(Series::new(
                    "u- in process",
                    Mark::Line,
                    line(t.in_process[link].minus),
                ));
                series.push(Series::new(
                    "u+ in process",
                    Mark::Line,
                    line(t.in_process[link].plus),
                ));
            }
            Panel {
                title: format!("link {}: breakaway duty (fig 7.1{})", link + 1, 7 + link),
                x_label: "position, pot counts".into(),
                y_label: "duty, PWM counts".into(),
                series,
            }
        })
        .collect();
    output::write(dir, "plot.svg", &output::svg(&panels))?;
    println!("{table}");
    println!("session: {}", dir.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::config::JointsConfig;

    #[test]
    fn the_constant_duty_is_the_same_on_both_lines_and_without_gain() {
        let c = constant_duty(1, -37);
        assert_eq!((c.node, c.law, c.kp, c.ki), (3, Law::PBias, 0, 0));
        assert_eq!(c.bias_minus, c.bias_plus);
        assert_eq!(c.bias_plus.slope_q16, 0);
        assert_eq!(c.bias_plus.offset_q16, -37 * 65536);
        assert!(c.check().is_ok());
    }

    #[test]
    fn the_p_bias_lines_replace_controller_tomls_and_validate() {
        let text = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/controller.toml"),
        )
        .unwrap();
        let mut gains = JointsConfig::default().p_bias;
        gains[1].bias_plus.offset = 151.23456;
        let lines = p_bias_lines(&gains);
        let parsed = check_p_bias_lines(&text, &lines).unwrap();
        assert_eq!(parsed[0], JointsConfig::default().p_bias[0]);
        assert_eq!(parsed[1].bias_plus.offset, 151.2346);
        assert_eq!(parsed[1].kp, 1400);
        // A line the firmware cannot evaluate is refused by controller.toml's own rules.
        let bad = lines.replace("offset = 285.1043", "offset = 1e9");
        assert!(check_p_bias_lines(&text, &bad).is_err());
    }
}
