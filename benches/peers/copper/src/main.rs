//! `momac-copper-peer`: momac's vision → control pipeline as a copper-rs application
//! (`copperconfig.ron`), run for `--seconds S` at `--rate HZ|max`, then ONE JSON line on
//! stdout (`report::PeerReport`): frames emitted and commanded, end to end (capture
//! stamp → control output) p50/p99/p99.9/max, CPU, peak RSS, start-up.
//!
//! ```text
//! momac-copper-peer [--rate 30|max] [--seconds 10] [--config DIR] [--frames 64]
//!                   [--profile lab] [--scenario FILE] [--log-dir DIR] [--keep-log]
//!                   [--copper-log on|off]
//! ```
//!
//! The run is stopped as a copper user stops one: Ctrl-C (SIGINT, raised by a timer thread
//! after S seconds), which copper's handler turns into a clean stop of every task.
//!
//! Exit codes: 0 the run happened, 2 bad arguments or configuration, 1 the run failed.

mod msgs;
mod report;
mod setup;
mod tasks;

/// The segment binary's per-frame step, as the binary compiles it (`retune` and
/// `next_frame_seq` serve its tuning, which the peer has not).
#[allow(dead_code)]
#[path = "../../../../processes/segment/bin/src/frames.rs"]
mod segment_frames;

/// The control binary's per-command step, as the binary compiles it (`retune` and `phase`
/// serve its tuning and exit paths, which the peer has not).
#[allow(dead_code)]
#[path = "../../../../processes/control/bin/src/tick.rs"]
mod control_tick;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use cu29::prelude::*;
use momac_peer_frames::{FrameSet, FrameSpec, Rate};
use momac_types::config::{Config, ConfigPaths};
use report::{PeerReport, RunWindow};

#[copper_runtime(config = "copperconfig.ron")]
struct MomacCopperApp {}

/// The same graph without copper's CopperList log (`--copper-log off`): a second runtime (in
/// copper the log is compiled in), in its own module as copper's generated items require.
mod nolog {
    use crate::{msgs, tasks};
    use cu29::prelude::*;

    #[copper_runtime(config = "copperconfig-nolog.ron")]
    struct MomacCopperAppNoLog {}

    /// The generated application (the macro imports it into this module privately).
    pub type App = MomacCopperAppNoLog;
}

/// The command line.
struct Args {
    rate: Rate,
    seconds: f64,
    spec: FrameSpec,
    log_dir: PathBuf,
    keep_log: bool,
    /// Copper's CopperList log (`logging.enable_task_logging`): on as copper ships it.
    copper_log: bool,
}

const USAGE: &str = "momac-copper-peer [--rate 30|max] [--seconds S] [--config DIR] \
[--frames N] [--profile NAME] [--scenario FILE] [--log-dir DIR] [--keep-log] [--copper-log on|off]";

fn parse_args() -> Result<Args> {
    let default_config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config");
    let (mut rate, mut seconds) = (Rate::Hz(30.0), 10.0);
    let (mut config, mut frames, mut profile, mut scenario) = (default_config, None, None, None);
    let (mut log_dir, mut keep_log, mut copper_log) = (std::env::temp_dir(), false, true);
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        if flag == "--keep-log" {
            keep_log = true;
            continue;
        }
        if flag == "--help" || flag == "-h" {
            println!("{USAGE}");
            std::process::exit(0);
        }
        let value = it
            .next()
            .with_context(|| format!("{flag} needs a value ({USAGE})"))?;
        match flag.as_str() {
            "--rate" => rate = value.parse().map_err(anyhow::Error::msg)?,
            "--seconds" => {
                seconds = value
                    .parse()
                    .ok()
                    .filter(|s: &f64| s.is_finite() && *s > 0.0)
                    .with_context(|| format!("--seconds {value}: a positive number"))?
            }
            "--config" => config = value.into(),
            "--frames" => {
                frames = Some(
                    value
                        .parse::<usize>()
                        .ok()
                        .filter(|n| *n > 0)
                        .with_context(|| format!("--frames {value}: a count from 1"))?,
                )
            }
            "--profile" => profile = Some(value),
            "--scenario" => scenario = Some(PathBuf::from(value)),
            "--log-dir" => log_dir = value.into(),
            "--copper-log" => {
                copper_log = match value.as_str() {
                    "on" => true,
                    "off" => false,
                    _ => bail!("--copper-log {value}: `on` or `off`"),
                }
            }
            _ => bail!("unknown flag {flag} ({USAGE})"),
        }
    }
    if let Rate::Hz(hz) = rate
        && (hz.fract() != 0.0 || hz < 1.0)
    {
        bail!("--rate {hz}: copper's rate_target_hz is a whole number of Hz");
    }
    let mut spec = FrameSpec::defaults(&config);
    if let Some(n) = frames {
        spec.count = n;
    }
    if let Some(p) = profile {
        spec.camera_profile = p;
    }
    if let Some(s) = scenario {
        spec.scenario = s;
    }
    Ok(Args {
        rate,
        seconds,
        spec,
        log_dir,
        keep_log,
        copper_log,
    })
}

/// The application's RON (`file`, in this crate's folder, as the macro read it) with the rate
/// asked: copper's own loop limiter at `HZ`, none at `max`.
fn copper_config(file: &str, rate: Rate) -> Result<CuConfig> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
    let mut config = cu29::config::read_configuration(&path.to_string_lossy())
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let runtime = config.runtime.get_or_insert_with(Default::default);
    runtime.rate_target_hz = match rate {
        Rate::Hz(hz) => Some(hz as u64),
        Rate::Max => None,
    };
    Ok(config)
}

fn run(args: &Args) -> Result<PeerReport> {
    let config = Config::load(&ConfigPaths::in_dir(&args.spec.config_dir))
        .with_context(|| format!("loading {}", args.spec.config_dir.display()))?;
    let started = std::time::Instant::now();
    let frames = FrameSet::render(&args.spec).context("rendering the frames")?;
    let prerender_ms = started.elapsed().as_secs_f64() * 1e3;
    let frame_count = frames.len();
    setup::install(setup::Setup { config, frames });

    let log_dir = args
        .log_dir
        .join(format!("momac-copper-peer-{}", std::process::id()));
    std::fs::create_dir_all(&log_dir).with_context(|| format!("creating {}", log_dir.display()))?;
    let log_path = log_dir.join("momac.copper");
    // The run: copper starts every task, iterates until Ctrl-C, stops every task.
    macro_rules! run_copper {
        ($app:ty, $ron:literal) => {{
            let app = <$app>::builder()
                .with_config(copper_config($ron, args.rate)?)
                .with_log_path(&log_path, Some(LOG_SLAB_BYTES))
                .map_err(|e| anyhow::anyhow!("copper log {}: {e}", log_path.display()))?
                .build()
                .map_err(|e| anyhow::anyhow!("building the copper application: {e}"))?;
            let mut window = RunWindow::begin()?;
            let seconds = args.seconds;
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_secs_f64(seconds));
                // SAFETY: kill(2) on our own pid with SIGINT: copper's Ctrl-C handler takes it.
                unsafe { libc::kill(libc::getpid(), libc::SIGINT) };
            });
            let stopped = app
                .run_until_shutdown()
                .map_err(|e| anyhow::anyhow!("copper run: {e}"))?;
            window.end()?;
            drop(stopped);
            window
        }};
    }
    let window = if args.copper_log {
        run_copper!(MomacCopperApp, "copperconfig.ron")
    } else {
        run_copper!(nolog::App, "copperconfig-nolog.ron")
    };
    let e2e = setup::take_e2e().context("the sink never stopped")?;
    let (valid, estimates) = setup::estimates();
    let report = PeerReport::new(
        "copper",
        args.rate,
        &window,
        setup::emitted(),
        &e2e,
        prerender_ms,
        vec![
            format!("cu29 {CU29_VERSION}, default features, one process, one thread"),
            format!(
                "{frame_count} pre-rendered frames ({}, {}), copied into a copper pool buffer per frame",
                args.spec.camera_profile,
                args.spec.scenario.display()
            ),
            if args.copper_log {
                "copper log on (copperlists of blobs, estimates, commands; not the frames)".into()
            } else {
                "copper log off (--copper-log off)".into()
            },
            format!("{valid} of {estimates} estimates valid (target seen and triangulated)"),
        ],
    )?;
    if !args.keep_log {
        let _ = std::fs::remove_dir_all(&log_dir);
    } else {
        eprintln!("copper log: {}", log_path.display());
    }
    Ok(report)
}

/// The unified log's slab size: small messages at up to a few kHz for a few tens of seconds.
const LOG_SLAB_BYTES: usize = 64 * 1024 * 1024;

/// The copper release this peer is built against (Cargo.toml).
const CU29_VERSION: &str = "1.3";

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("momac-copper-peer: {e:#}");
            return ExitCode::from(2);
        }
    };
    match run(&args) {
        Ok(report) => {
            println!("{}", report.to_json_line());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("momac-copper-peer: {e:#}");
            ExitCode::FAILURE
        }
    }
}
