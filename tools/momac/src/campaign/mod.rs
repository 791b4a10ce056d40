//! `momac campaign`: randomized scenarios through `launch`, and what share of them grip.
//!
//! - [`distribution`]: the distribution file (`config/campaign.toml`), validated once;
//! - [`generate`](mod@generate): one scenario file per seed, a pure function of the distribution;
//! - [`runner`]: one scenario through `launch`, isolated from every other run, with the
//!   optional `kill -9` of a pipeline process;
//! - [`stats`]: the Wilson interval and percentiles;
//! - [`page`]: `campaign.json` and `campaign.html`.
//!
//! Exit codes: 0 the campaign ran (whatever the grip rate), unless `--min-grip-rate` is given
//! and not met, or the campaign was interrupted (1); 2 bad arguments or input (the
//! distribution file, a scenario, the launch file).

pub mod distribution;
pub mod generate;
pub mod page;
pub mod runner;
pub mod stats;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use momac_harness::Failure;
use momac_sim::scenario::{Direction, Motion, Scenario, load_scenario_for};
use momac_types::config::{self, RobotConfig};

use distribution::{HeightLimits, load_distribution};
use generate::{MotionParams, Params, generate, scenario_seed};
use page::{Campaign, Entry};
use runner::{Outcome, Runner};

/// Arguments of `momac campaign`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// How many scenarios to generate.
    #[arg(long, short = 'n', default_value_t = 20, value_name = "N")]
    count: usize,
    /// The campaign's seed: scenario i is generated from a seed derived from it and i.
    #[arg(long, default_value_t = 1, value_name = "SEED")]
    seed: u64,
    /// The distribution the scenarios are drawn from.
    #[arg(long, default_value = "config/campaign.toml", value_name = "FILE")]
    distribution: PathBuf,
    /// Run the scenario files (`*.toml`) of DIR instead of generating.
    #[arg(long, value_name = "DIR")]
    scenarios: Option<PathBuf>,
    /// The launch file; its `sim` gets each scenario, sim and bridge the run's own pty.
    #[arg(long, default_value = "launch/sim.toml", value_name = "FILE")]
    launch: PathBuf,
    /// Configuration folder whose robot.toml and controller.toml the scenarios are checked
    /// against (the launch file's processes read their own `config`).
    #[arg(long, default_value = "config", value_name = "DIR")]
    config: PathBuf,
    /// Output folder (default `campaigns/<YYYYmmdd-HHMMSS>-seed<SEED>`).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Scenarios run at once, each with its own iceoryx2 prefix and root, pty and session.
    #[arg(long, short = 'j', default_value_t = 1, value_name = "N")]
    jobs: usize,
    /// `kill -9` a pipeline process (segment, triangulate, control, capture or bridge, at
    /// random) every S seconds of each run.
    #[arg(long, value_name = "S")]
    kill_every: Option<f64>,
    /// Record each run (the launch file's recorder); default without.
    #[arg(long)]
    record: bool,
    /// Keep the session folders of gripped scenarios too (failed ones are always kept).
    #[arg(long)]
    keep_all: bool,
    /// Exit 1 if the grip rate is below this (0..=1).
    #[arg(long, value_name = "X")]
    min_grip_rate: Option<f64>,
}

/// Where the scenarios come from.
enum Input {
    /// `--scenarios DIR`, parsed.
    Given(Vec<Planned>),
    /// Drawn from this distribution.
    Drawn(Box<distribution::Distribution>),
}

/// A scenario to run.
#[derive(Debug)]
struct Planned {
    file: PathBuf,
    seed: Option<u64>,
    params: Params,
}

pub(crate) fn run(args: &Args) -> Result<(), Failure> {
    let usage = Failure::Usage;
    if args.jobs == 0 {
        return Err(usage(anyhow!("--jobs 0: at least one run at a time")));
    }
    if let Some(k) = args.kill_every
        && !(k.is_finite() && k > 0.0)
    {
        return Err(usage(anyhow!(
            "--kill-every {k}: must be a positive number of seconds"
        )));
    }
    if let Some(x) = args.min_grip_rate
        && !(0.0..=1.0).contains(&x)
    {
        return Err(usage(anyhow!(
            "--min-grip-rate {x}: must be between 0 and 1"
        )));
    }
    if args.scenarios.is_none() && args.count == 0 {
        return Err(usage(anyhow!("--count 0: nothing to run")));
    }
    let paths = config::ConfigPaths::in_dir(&args.config);
    let robot = config::load_robot(&paths.robot).map_err(|e| usage(anyhow!(e)))?;
    let controller = config::load_controller(&paths.controller).map_err(|e| usage(anyhow!(e)))?;
    let launch_text = std::fs::read_to_string(&args.launch)
        .with_context(|| format!("reading the launch file {}", args.launch.display()))
        .map_err(usage)?;
    runner::launch_file_for(&launch_text, 0, Path::new("s.toml"), Path::new("p"))
        .with_context(|| args.launch.display().to_string())
        .map_err(usage)?;
    let launch_bin = find_launch().map_err(usage)?;

    let started_utc = utc_stamp("%Y-%m-%d %H:%M:%S");
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("campaigns").join(format!(
            "{}-{}",
            utc_stamp("%Y%m%d-%H%M%S"),
            match &args.scenarios {
                Some(_) => "given".to_string(),
                None => format!("seed{}", args.seed),
            }
        ))
    });
    let forward_mm = robot.mount().forward_mm;
    // Every input is checked before anything is written.
    let input = match &args.scenarios {
        Some(dir) => Input::Given(given_scenarios(dir, &robot, forward_mm).map_err(usage)?),
        None => Input::Drawn(Box::new(
            load_distribution(&args.distribution, HeightLimits::of(&robot, &controller))
                .map_err(|e| usage(anyhow!(e)))?,
        )),
    };
    let scenario_dir = out.join("scenarios");
    std::fs::create_dir_all(&scenario_dir)
        .with_context(|| format!("creating {}", scenario_dir.display()))
        .map_err(Failure::Runtime)?;

    let plan = match input {
        Input::Given(plan) => plan,
        Input::Drawn(dist) => {
            let mut plan = Vec::with_capacity(args.count);
            for i in 0..args.count {
                let seed = scenario_seed(args.seed, i);
                let g = generate(&dist, forward_mm, seed, &format!("campaign-{i:03}"));
                let file = scenario_dir.join(format!("{i:03}.toml"));
                std::fs::write(&file, &g.toml)
                    .with_context(|| format!("writing {}", file.display()))
                    .map_err(Failure::Runtime)?;
                // Sim's own parser must take it, or the run would only find out in sim's log.
                load_scenario_for(&file, &robot).map_err(|e| {
                    usage(anyhow!(
                        "{e}\n(a generated scenario sim does not take: {})",
                        if g.params.camera_profile.is_some() {
                            "does this sim know the `camera_profile` key?"
                        } else {
                            "a generator bug"
                        }
                    ))
                })?;
                plan.push(Planned {
                    file,
                    seed: Some(seed),
                    params: g.params,
                });
            }
            plan
        }
    };
    if plan.is_empty() {
        return Err(usage(anyhow!("no scenario files (*.toml) to run")));
    }
    check_launch(&launch_bin, &launch_text, &plan[0].file, &out).map_err(usage)?;
    // Ctrl-C reaches the launches in our process group themselves; the campaign then starts
    // no more runs and writes what it has.
    momac_harness::install_supervisor().map_err(Failure::Runtime)?;

    let runner = Arc::new(Runner {
        launch_bin,
        launch_text,
        runs_dir: out.join("runs"),
        record: args.record,
        kill_every: args.kill_every.map(Duration::from_secs_f64),
        tag: format!("mc{}", std::process::id()),
    });
    println!(
        "campaign: {} scenarios ({}), {} at once; output {}",
        plan.len(),
        match &args.scenarios {
            Some(d) => format!("from {}", d.display()),
            None => format!("seed {}, {}", args.seed, args.distribution.display()),
        },
        args.jobs,
        out.display()
    );
    let t0 = Instant::now();
    let entries = run_all(&runner, &plan, args);
    let interrupted = momac_harness::termination_signal().is_some();
    let campaign = Campaign {
        seed: args.scenarios.is_none().then_some(args.seed),
        distribution: args.scenarios.is_none().then(|| args.distribution.clone()),
        scenarios_dir: args.scenarios.clone(),
        launch: args.launch.clone(),
        jobs: args.jobs,
        kill_every_s: args.kill_every,
        record: args.record,
        started_utc: started_utc.clone(),
        wall_s: t0.elapsed().as_secs_f64(),
        summary: page::summarize(&entries),
        scenarios: entries,
    };
    page::write(&out, &campaign)
        .with_context(|| format!("writing the campaign files into {}", out.display()))
        .map_err(Failure::Runtime)?;
    let s = &campaign.summary;
    let rate = s.grip_rate.unwrap_or(0.0);
    let [lo, hi] = s.grip_rate_95.unwrap_or([0.0, 0.0]);
    println!(
        "campaign: {} of {} gripped: {:.1} % (95 % CI {:.1}–{:.1} %){}; {:.0} s; {}",
        s.gripped,
        s.scenarios,
        100.0 * rate,
        100.0 * lo,
        100.0 * hi,
        s.time_to_grip_s
            .map(|p| format!(
                ", time to grip p50 {:.1} s p90 {:.1} s max {:.1} s",
                p.p50, p.p90, p.max
            ))
            .unwrap_or_default(),
        campaign.wall_s,
        out.join(page::CAMPAIGN_HTML).display()
    );
    if interrupted {
        return Err(Failure::Runtime(anyhow!(
            "interrupted after {} of {} scenarios",
            s.scenarios,
            plan.len()
        )));
    }
    if let Some(min) = args.min_grip_rate
        && rate < min
    {
        return Err(Failure::Runtime(anyhow!(
            "grip rate {:.1} % is below --min-grip-rate {:.1} %",
            100.0 * rate,
            100.0 * min
        )));
    }
    Ok(())
}

/// Runs the plan, `args.jobs` at a time; prints one line per finished scenario; the entries in
/// index order (runs not started after a termination signal are left out).
fn run_all(runner: &Arc<Runner>, plan: &[Planned], args: &Args) -> Vec<Entry> {
    let next = Arc::new(AtomicUsize::new(0));
    let (tx, rx) = mpsc::channel();
    let total = plan.len();
    std::thread::scope(|scope| {
        for _ in 0..args.jobs.min(total) {
            let (next, tx, runner) = (Arc::clone(&next), tx.clone(), Arc::clone(runner));
            scope.spawn(move || {
                loop {
                    if momac_harness::termination_signal().is_some() {
                        return;
                    }
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(p) = plan.get(i) else { return };
                    let r = runner.run(
                        i,
                        &p.file,
                        p.params.time_limit_s,
                        p.seed.unwrap_or(i as u64) ^ 0x6b69_6c6c,
                    );
                    if tx.send((i, r)).is_err() {
                        return;
                    }
                }
            });
        }
        drop(tx);
        let mut entries = Vec::with_capacity(total);
        for (done, (i, r)) in rx.into_iter().enumerate() {
            let p = &plan[i];
            let mut r = match r {
                Ok(r) => r,
                Err(e) => runner::RunResult {
                    index: i,
                    outcome: Outcome::Error,
                    reason: "campaign_error".into(),
                    reason_detail: Some(format!("{e:#}").into()),
                    time_to_grip_s: None,
                    wall_s: 0.0,
                    exit_code: None,
                    session: None,
                    run_dir: runner.runs_dir.join(format!("{i:03}")),
                    kills: Vec::new(),
                },
            };
            if r.outcome != Outcome::Gripped && momac_harness::termination_signal().is_some() {
                r.reason = "stopped".into();
            }
            if r.outcome == Outcome::Gripped && !args.keep_all {
                let _ = std::fs::remove_dir_all(&r.run_dir);
                r.session = None;
            }
            println!("{}", progress_line(done + 1, total, &r, p));
            entries.push(Entry::new(p.file.clone(), p.seed, p.params.clone(), r));
        }
        entries.sort_by_key(|e| e.run.index);
        entries
    })
}

/// `[ 3/20] #007 gripped in 14.2 s  (static, 1234 mm at 12°)`.
fn progress_line(done: usize, total: usize, r: &runner::RunResult, p: &Planned) -> String {
    let w = total.to_string().len();
    let what = format!(
        "{} {:.0} mm at {:.0}°{}",
        p.params.motion.kind(),
        p.params.distance_mm,
        p.params.bearing_deg,
        if r.kills.is_empty() {
            String::new()
        } else {
            format!(", {} kills", r.kills.len())
        }
    );
    let outcome = match r.outcome {
        Outcome::Gripped => format!(
            "gripped in {}",
            r.time_to_grip_s
                .map_or("? s".to_string(), |t| format!("{t:.1} s"))
        ),
        Outcome::Failed | Outcome::Error => {
            let detail = match &r.reason_detail {
                Some(serde_json::Value::String(s)) if !s.is_empty() => format!(": {s}"),
                Some(v) if !v.is_null() && !v.is_string() => format!(": {v}"),
                _ => String::new(),
            };
            format!(
                "{} ({}{detail}); session {}",
                if r.outcome == Outcome::Failed {
                    "failed"
                } else {
                    "error"
                },
                r.reason,
                r.session.as_ref().unwrap_or(&r.run_dir).display()
            )
        }
    };
    format!(
        "[{done:>w$}/{total}] #{:03} {outcome}  ({what}; {:.0} s)",
        r.index, r.wall_s
    )
}

/// The `*.toml` files of `dir`, each checked with sim's parser against `robot`.
fn given_scenarios(
    dir: &Path,
    robot: &RobotConfig,
    forward_mm: f64,
) -> anyhow::Result<Vec<Planned>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml") && p.is_file())
        .collect();
    files.sort();
    let mut plan = Vec::with_capacity(files.len());
    for file in files {
        let s = load_scenario_for(&file, robot).map_err(|e| anyhow!(e))?;
        // The profile key is sim's (the contract); read it beside the parser.
        let profile = std::fs::read_to_string(&file)
            .ok()
            .and_then(|t| t.parse::<toml::Table>().ok())
            .and_then(|t| t.get("camera_profile")?.as_str().map(str::to_string));
        let params = params_of(&s, profile, forward_mm);
        plan.push(Planned {
            file,
            seed: None,
            params,
        });
    }
    Ok(plan)
}

/// A parsed scenario in the generator's terms.
fn params_of(s: &Scenario, camera_profile: Option<String>, forward_mm: f64) -> Params {
    let p = s.robot_start;
    let base = [
        p.x_mm + forward_mm * p.theta_rad.cos(),
        p.y_mm + forward_mm * p.theta_rad.sin(),
    ];
    let t = s.target.start_mm;
    let (dx, dy) = (t[0] - base[0], t[1] - base[1]);
    let mut bearing_deg = (dy.atan2(dx) - p.theta_rad).to_degrees() % 360.0;
    if bearing_deg > 180.0 {
        bearing_deg -= 360.0;
    } else if bearing_deg <= -180.0 {
        bearing_deg += 360.0;
    }
    let motion = match &s.motion {
        Motion::Static => MotionParams::Static,
        Motion::Line {
            to_mm,
            speed_mm_s,
            repeat,
        } => MotionParams::Line {
            to_mm: *to_mm,
            speed_mm_s: *speed_mm_s,
            repeat: *repeat,
        },
        Motion::Circle {
            centre_xy_mm,
            speed_mm_s,
            direction,
        } => MotionParams::Circle {
            centre_mm: *centre_xy_mm,
            speed_mm_s: *speed_mm_s,
            ccw: *direction == Direction::Ccw,
        },
        Motion::Waypoints {
            points_mm,
            speed_mm_s,
            repeat,
        } => MotionParams::Waypoints {
            points_mm: points_mm.clone(),
            speed_mm_s: *speed_mm_s,
            repeat: *repeat,
        },
    };
    Params {
        start: [p.x_mm, p.y_mm, p.theta_rad.to_degrees()],
        arm_base_mm: base,
        target_mm: t,
        distance_mm: dx.hypot(dy),
        bearing_deg,
        radius_mm: s.target.shape.radius_mm(),
        motion,
        camera_profile,
        time_limit_s: s.time_limit.as_secs_f64(),
    }
}

/// The `launch` binary: beside this one (the same build), else on `PATH`.
fn find_launch() -> anyhow::Result<PathBuf> {
    let beside = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(|d| d.join("launch")))
        .filter(|p| p.is_file());
    if let Some(p) = beside {
        return Ok(p);
    }
    std::env::var_os("PATH")
        .into_iter()
        .flat_map(|p| std::env::split_paths(&p).collect::<Vec<_>>())
        .map(|d| d.join("launch"))
        .find(|p| p.is_file())
        .ok_or_else(|| {
            anyhow!(
                "no `launch` binary beside momac or on PATH: build the workspace first \
                 (`cargo build --workspace`, with --release for a release momac)"
            )
        })
}

/// `launch --check` on the first run's launch file: a launch file or binaries launch refuses
/// stop the campaign before it starts (exit 2).
fn check_launch(
    launch_bin: &Path,
    template: &str,
    scenario: &Path,
    out: &Path,
) -> anyhow::Result<()> {
    let path = out.join("launch-check.toml");
    let text = runner::launch_file_for(
        template,
        0,
        &std::path::absolute(scenario)?,
        &std::path::absolute(out.join("check.tty"))?,
    )?;
    std::fs::write(&path, text)?;
    let o = std::process::Command::new(launch_bin)
        .arg(&path)
        .args(["--check", "--no-build"])
        .env_remove("CARGO")
        .output()
        .with_context(|| format!("running {} --check", launch_bin.display()))?;
    let _ = std::fs::remove_file(&path);
    anyhow::ensure!(
        o.status.success(),
        "launch --check refused the launch file:\n{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    Ok(())
}

/// The UTC time now in a `strftime` format.
pub(crate) fn utc_stamp(format: &str) -> String {
    let fmt = std::ffi::CString::new(format).unwrap_or_default();
    let mut buf = [0u8; 64];
    // SAFETY: time(NULL), gmtime_r into a zeroed tm, strftime into a buffer of the length
    // given, with a NUL-terminated format.
    let n = unsafe {
        let t = libc::time(std::ptr::null_mut());
        let mut tm: libc::tm = std::mem::zeroed();
        libc::gmtime_r(&t, &mut tm);
        libc::strftime(buf.as_mut_ptr().cast(), buf.len(), fmt.as_ptr(), &tm)
    };
    String::from_utf8_lossy(&buf[..n]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn given_scenarios_are_read_with_their_parameters() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios");
        let plan = given_scenarios(&dir, &RobotConfig::default(), 150.0).unwrap();
        assert!(plan.len() >= 8, "{}", plan.len());
        let default = plan
            .iter()
            .find(|p| p.file.ends_with("static-1500-ahead.toml"))
            .unwrap();
        // The shipped default: 1500 mm ahead, 39 mm to the left (its comments).
        let d = &default.params;
        assert!((d.distance_mm - 1500.5).abs() < 0.1, "{d:?}");
        assert!((d.bearing_deg - 1.49).abs() < 0.01, "{d:?}");
        assert_eq!(d.motion, MotionParams::Static);
        assert_eq!(d.camera_profile, None);
        let circle = plan
            .iter()
            .find(|p| p.file.ends_with("circle-1500.toml"))
            .unwrap();
        assert_eq!(circle.params.motion.kind(), "circle");
        assert_eq!(circle.params.motion.speed_mm_s(), 20.0);
    }

    #[test]
    fn a_folder_with_a_bad_scenario_is_refused_naming_it() {
        let dir = std::env::temp_dir().join(format!("momac-campaign-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("x.toml"), "name = \"x\"\n").unwrap();
        let e = given_scenarios(&dir, &RobotConfig::default(), 150.0).unwrap_err();
        let _ = std::fs::remove_dir_all(&dir);
        assert!(e.to_string().contains("x.toml"), "{e}");
    }

    #[test]
    fn utc_stamps_have_their_format() {
        let s = utc_stamp("%Y%m%d-%H%M%S");
        assert_eq!(s.len(), 15, "{s}");
        assert!(s.starts_with("20"), "{s}");
    }
}
