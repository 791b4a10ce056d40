//! `momac experiment pots` (Table 6.1, eq 6.10–6.11): each link is moved to positions spread
//! over the range its end stops allow; at each, at rest, the potentiometer's reading and the
//! link's true angle are paired — from the sim's world truth, or typed in by the person
//! measuring the real arm — and `θ = rad_per_count·V + offset_rad` is fitted per link by least
//! squares. The output is robot.toml's `[pots]` lines.

use std::io::BufRead;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use momac_types::config::{Source, parse_robot};
use momac_types::geometry::PotCalibration;

use super::fit::{PotFit, fit_pot, spread};
use super::output::{self, Mark, Panel, Series};
use super::rig::Rig;
use super::{Common, Files, finish, progress, session_dir};

/// At rest: both links within this many counts of their references, still …
const AT_REST_BAND_COUNTS: i32 = 6;
/// … for this long.
const AT_REST_FOR: Duration = Duration::from_millis(400);
/// Readings and angles averaged over this long at each position.
const AVERAGE_OVER: Duration = Duration::from_millis(300);
/// A move may take this long (the PI's integral does the last counts slowly).
const MOVE_TIMEOUT: Duration = Duration::from_secs(15);
/// The positions keep this fraction of the allowed range off each end.
const RANGE_INSET: f64 = 0.15;

/// `momac experiment pots`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    #[command(flatten)]
    pub(crate) common: Common,
    /// Positions per link, spread over the range the end stops allow.
    #[arg(long, default_value_t = 6, value_name = "N")]
    positions: usize,
    /// With --port: the measured angles in degrees, one a line in the order the experiment
    /// asks for them (link 1's positions, then link 2's; `#` starts a comment), instead of
    /// typing each at the prompt.
    #[arg(long, value_name = "FILE")]
    angles_file: Option<PathBuf>,
}

/// One position: the mean reading and the angle it stands for.
#[derive(Debug, Clone, Copy)]
struct Point {
    link: usize,
    reference_counts: u16,
    counts: f64,
    angle_rad: f64,
}

/// One typed (or filed) line: where it came from, and its text.
type Line = Result<(String, String)>;

/// Where the known angles come from.
enum Angles {
    /// World truth (sim).
    Truth,
    /// Typed by the person measuring the arm, or read from a file, in degrees. Lines arrive
    /// through a channel (stdin is read on a thread of its own): while the person measures,
    /// the experiment keeps commanding the robot, or its 250 ms watchdog would end the
    /// session.
    Typed(mpsc::Receiver<Line>),
}

impl Angles {
    fn open(args: &Args, world: bool) -> Result<Self> {
        if world {
            return Ok(Self::Truth);
        }
        let (tx, rx) = mpsc::channel::<Line>();
        match &args.angles_file {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                let name = path.display().to_string();
                for (i, l) in text.lines().enumerate() {
                    if !l.split('#').next().unwrap_or("").trim().is_empty() {
                        // The receiver is ours, alive: a send cannot fail here.
                        let _ = tx.send(Ok((format!("{name}:{}", i + 1), l.to_owned())));
                    }
                }
            }
            None => {
                // Ends with stdin (EOF: no more angles) or with momac.
                std::thread::spawn(move || {
                    for (i, l) in std::io::stdin().lock().lines().enumerate() {
                        let line = l
                            .map(|l| (format!("stdin line {}", i + 1), l))
                            .context("reading the angle from stdin");
                        if tx.send(line).is_err() {
                            break;
                        }
                    }
                });
            }
        }
        Ok(Self::Typed(rx))
    }

    /// The angle of `link` at rest at `counts`, rad.
    fn at(&mut self, rig: &mut Rig, link: usize, counts: f64, from: usize) -> Result<f64> {
        match self {
            Self::Truth => {
                let s = &rig.samples()[from..];
                let q: Vec<f64> = s
                    .iter()
                    .filter_map(|s| s.joint_rad)
                    .map(|q| q[link])
                    .collect();
                if q.is_empty() {
                    bail!(
                        "no world truth from the sim while link {} was at rest",
                        link + 1
                    );
                }
                Ok(q.iter().sum::<f64>() / q.len() as f64)
            }
            Self::Typed(lines) => {
                eprint!(
                    "link {} is at rest at {counts:.1} counts: its angle in degrees (eq 6.10–6.11's \
                     zero: link 1 level, link 2 in line with link 1)? ",
                    link + 1
                );
                let line = loop {
                    match lines.try_recv() {
                        Ok(l) => break Some(l),
                        Err(mpsc::TryRecvError::Disconnected) => break None,
                        // The link held where it is, the robot's watchdog fed.
                        Err(mpsc::TryRecvError::Empty) => rig.run_for(Duration::from_millis(50))?,
                    }
                };
                let deg = typed_angle(line, link, counts)?;
                eprintln!("{deg}");
                Ok(deg.to_radians())
            }
        }
    }
}

impl Args {
    pub(crate) fn check(&self) -> Result<()> {
        if self.positions < 2 {
            bail!("--positions must be at least 2 (a line needs two points)");
        }
        if self.angles_file.is_some() && self.common.port.is_none() {
            bail!("--angles-file is for a real robot (--port): the sim's angles are known");
        }
        Ok(())
    }
}

/// The angle of one typed (or filed) line, degrees: `(where, text)` as [`Angles`] reads them,
/// `#` starting a comment.
fn typed_angle(line: Option<Line>, link: usize, counts: f64) -> Result<f64> {
    let Some(line) = line else {
        bail!("no angle given for link {} at {counts:.1} counts", link + 1);
    };
    let (place, text) = line?;
    let text = text.split('#').next().unwrap_or("").trim().to_owned();
    match text.parse::<f64>() {
        Ok(deg) if deg.is_finite() && deg.abs() <= 360.0 => Ok(deg),
        _ => bail!("{place}: {text:?} is not an angle in degrees (-360..=360)"),
    }
}

/// Runs the experiment.
pub(crate) fn run(args: &Args, files: &Files) -> Result<()> {
    let dir = session_dir(&args.common, "pots")?;
    let mut rig = Rig::open(&args.common, files, &dir)?;
    let mut angles = Angles::open(args, rig.has_world())?;
    let result = sweep(args, &mut rig, &mut angles);
    let points = finish(rig, &dir, result)?;
    report(args, files, &dir, &points)
}

fn sweep(args: &Args, rig: &mut Rig, angles: &mut Angles) -> Result<Vec<Point>> {
    // The PI (eq 6.9, controller.toml's gains): it reaches any position, where P + bias is
    // only good over the range its lines were identified on.
    rig.set_links_pi()?;
    let range = rig.joint_range();
    let start = rig.latest().context("no telemetry after the handshake")?;
    let mut hold = [0u16; 2];
    for i in 0..2 {
        let (lo, hi) = range[i];
        hold[i] = (start.nodes[2 + i].measured_counts.max(0) as u16).clamp(lo, hi);
    }
    let mut points = Vec::new();
    for link in 0..2 {
        let (lo, hi) = range[link];
        let inset = (RANGE_INSET * f64::from(hi - lo)).round() as u16;
        for c in spread(lo + inset, hi - inset, args.positions) {
            let mut refs = hold;
            refs[link] = c;
            progress("pots", &format!("link {} → {c} counts", link + 1));
            rig.move_links(refs, AT_REST_BAND_COUNTS, AT_REST_FOR, MOVE_TIMEOUT)?;
            let from = rig.samples().len();
            rig.run_for(AVERAGE_OVER)?;
            let s = &rig.samples()[from..];
            let counts = s
                .iter()
                .map(|s| f64::from(s.nodes[2 + link].measured_counts))
                .sum::<f64>()
                / s.len().max(1) as f64;
            let angle_rad = angles.at(rig, link, counts, from)?;
            progress(
                "pots",
                &format!(
                    "link {} at {counts:.2} counts: {:.3}°",
                    link + 1,
                    angle_rad.to_degrees()
                ),
            );
            points.push(Point {
                link,
                reference_counts: c,
                counts,
                angle_rad,
            });
        }
        // Back where it started before the other link moves.
        rig.move_links(hold, AT_REST_BAND_COUNTS, AT_REST_FOR, MOVE_TIMEOUT)?;
    }
    Ok(points)
}

/// The `[pots]` lines of robot.toml for two fitted lines.
pub(crate) fn pots_lines(fits: &[PotFit; 2]) -> String {
    let mut s = String::from(
        "[pots]                    # potentiometer lines, θ = rad_per_count · V + offset (eq 6.10–6.11)\n",
    );
    for (i, f) in fits.iter().enumerate() {
        s.push_str(&format!(
            "link{} = {{ rad_per_count = {:.7}, offset_rad = {:.5} }}\n",
            i + 1,
            f.line.rad_per_count,
            f.line.offset_rad
        ));
    }
    s
}

/// robot.toml's `text` with its `[pots]` lines replaced by `lines`, parsed and validated as
/// loading the file would: the pot lines the file then holds.
pub(crate) fn check_pots_lines(text: &str, lines: &str) -> Result<[PotCalibration; 2]> {
    let mut doc: toml_edit::DocumentMut = text.parse().context("robot.toml is not TOML")?;
    let new: toml_edit::DocumentMut = lines.parse().context("the [pots] lines are not TOML")?;
    doc["pots"] = new["pots"].clone();
    let robot = parse_robot(&Source::from_text(
        "robot.toml (with the new [pots])",
        doc.to_string(),
    ))?;
    Ok(robot.pots())
}

fn report(args: &Args, files: &Files, dir: &std::path::Path, points: &[Point]) -> Result<()> {
    let fit = |l: usize| {
        let pts: Vec<(f64, f64)> = points
            .iter()
            .filter(|p| p.link == l)
            .map(|p| (p.counts, p.angle_rad))
            .collect();
        fit_pot(l, &pts)
    };
    let fits = [fit(0)?, fit(1)?];
    let lines = pots_lines(&fits);
    let parsed = check_pots_lines(&files.robot_text, &lines)?;

    let mut csv = String::from("link,reference_counts,counts,angle_rad,fitted_rad,residual_rad\n");
    let mut table = String::from(
        "momac experiment pots (Table 6.1, eq 6.10–6.11)\n\n link  ref  reading   angle °   fit °   residual mrad\n",
    );
    for p in points {
        let fitted = fits[p.link].line.angle_rad(p.counts);
        csv.push_str(&format!(
            "{},{},{:.3},{:.6},{:.6},{:.6}\n",
            p.link + 1,
            p.reference_counts,
            p.counts,
            p.angle_rad,
            fitted,
            p.angle_rad - fitted
        ));
        table.push_str(&format!(
            "  {}   {:4}  {:7.2}  {:8.3}  {:7.3}  {:7.2}\n",
            p.link + 1,
            p.reference_counts,
            p.counts,
            p.angle_rad.to_degrees(),
            fitted.to_degrees(),
            1e3 * (p.angle_rad - fitted)
        ));
    }
    table.push('\n');
    // What the sim was built with, when it was the sim (the check), and momac's own file.
    let sim_pots = if args.common.port.is_none() {
        let path = args.common.sim_config_dir().join("robot.toml");
        Some(momac_types::config::load_robot(&path)?.pots())
    } else {
        None
    };
    for (l, f) in fits.iter().enumerate() {
        table.push_str(&format!(
            "link {}: θ = {:.7}·V {:+.5} rad (rms {:.2} mrad over {} points)\n",
            l + 1,
            f.line.rad_per_count,
            f.line.offset_rad,
            1e3 * f.rms_rad,
            points.iter().filter(|p| p.link == l).count()
        ));
        let mut compare = |what: &str, c: PotCalibration| {
            let (lo, hi) = span(points, l);
            let worst = [lo, hi]
                .iter()
                .map(|&v| (f.line.angle_rad(v) - c.angle_rad(v)).abs())
                .fold(0.0, f64::max);
            table.push_str(&format!(
                "        {what}: {:.7}·V {:+.5} rad: rad_per_count {:+.2} %, offset_rad {:+.4} rad, \
                 angle over the readings {:.0}..{:.0} within {:.2} mrad\n",
                c.rad_per_count,
                c.offset_rad,
                100.0 * (f.line.rad_per_count / c.rad_per_count - 1.0),
                f.line.offset_rad - c.offset_rad,
                lo,
                hi,
                1e3 * worst
            ));
        };
        if let Some(s) = sim_pots {
            compare("the sim's robot.toml", s[l]);
        }
        compare("momac's robot.toml  ", files.robot.pots()[l]);
    }
    table.push_str("\nrobot.toml (robot-pots.toml):\n");
    table.push_str(&lines);
    debug_assert!(parsed.iter().all(|p| p.rad_per_count != 0.0));

    output::write(dir, "points.csv", &csv)?;
    output::write(dir, "table.txt", &table)?;
    output::write(dir, "robot-pots.toml", &lines)?;
    let panels: Vec<Panel> = (0..2)
        .map(|l| {
            let (lo, hi) = span(points, l);
            let line = |c: PotCalibration| {
                vec![
                    (lo, c.angle_rad(lo).to_degrees()),
                    (hi, c.angle_rad(hi).to_degrees()),
                ]
            };
            let mut series = vec![
                Series::new(
                    "measured",
                    Mark::Dots,
                    points
                        .iter()
                        .filter(|p| p.link == l)
                        .map(|p| (p.counts, p.angle_rad.to_degrees()))
                        .collect(),
                ),
                Series::new("fit", Mark::Line, line(fits[l].line)),
                Series::new("robot.toml", Mark::Line, line(files.robot.pots()[l])),
            ];
            if let Some(s) = sim_pots {
                series.push(Series::new("sim's robot.toml", Mark::Line, line(s[l])));
            }
            Panel {
                title: format!("link {}: potentiometer line (eq 6.1{})", l + 1, l),
                x_label: "reading, ADC counts".into(),
                y_label: "angle, °".into(),
                series,
            }
        })
        .collect();
    output::write(dir, "plot.svg", &output::svg(&panels))?;
    println!("{table}");
    println!("session: {}", dir.display());
    Ok(())
}

/// The readings' span of a link's points, counts.
fn span(points: &[Point], link: usize) -> (f64, f64) {
    points
        .iter()
        .filter(|p| p.link == link)
        .fold((f64::MAX, f64::MIN), |(lo, hi), p| {
            (lo.min(p.counts), hi.max(p.counts))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn typed_angles_are_degrees_with_comments_and_bad_ones_name_their_line() {
        let line = |t: &str| Some(Ok(("angles.txt:3".to_owned(), t.to_owned())));
        assert_eq!(
            typed_angle(line(" -12.5  # link 1, first"), 0, 300.0).unwrap(),
            -12.5
        );
        let err = typed_angle(line("twelve"), 0, 300.0)
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("angles.txt:3: \"twelve\""), "{err}");
        assert!(typed_angle(line("400"), 0, 300.0).is_err());
        assert!(typed_angle(line("NaN"), 0, 300.0).is_err());
        let err = typed_angle(None, 1, 512.0).unwrap_err().to_string();
        assert_eq!(err, "no angle given for link 2 at 512.0 counts");
    }

    #[test]
    fn the_pots_lines_replace_robot_tomls_and_validate() {
        let text = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/robot.toml"),
        )
        .unwrap();
        let fits = [
            PotFit {
                line: PotCalibration {
                    rad_per_count: 0.00891234,
                    offset_rad: -2.5123456,
                },
                rms_rad: 0.0,
            },
            PotFit {
                line: PotCalibration::THESIS_LINK2,
                rms_rad: 0.0,
            },
        ];
        let lines = pots_lines(&fits);
        let pots = check_pots_lines(&text, &lines).unwrap();
        assert_eq!(pots[0].rad_per_count, 0.0089123);
        assert_eq!(pots[0].offset_rad, -2.51235);
        assert_eq!(pots[1], PotCalibration::THESIS_LINK2);
        // A line the file cannot hold is refused by robot.toml's own rules.
        let bad = lines.replace("0.0089123", "0.0");
        assert!(check_pots_lines(&text, &bad).is_err());
    }
}
