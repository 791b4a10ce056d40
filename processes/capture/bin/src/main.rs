//! `capture`: stereo frames into shared memory. Each frame is written straight into a sample
//! loaned from the `stereo/frames` service — the source renders or converts into it, nothing
//! is copied afterwards — stamped with the instant the frame represents, and sent.
//!
//! Sources (`--source`):
//! - `sim` (default): the simulated rig renders both images from the simulator's world truth
//!   through the full camera model (Table 7.1 intrinsics with distortion, eq 7.22), at
//!   timing.toml's frame period.
//! - `camera`: the two cameras of cameras.toml through OpenCV (a build with `--features
//!   opencv`); paced by the cameras themselves.
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM) or the source ended, 2 bad configuration or
//! arguments, 1 runtime failure (a camera vanished: launch restarts capture).

use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Parser, ValueEnum};
use momac_capture::camera::CameraSource;
use momac_capture::camera_file::load_cameras;
use momac_capture::sim_source::{SimOptions, SimSource};
use momac_capture::source::{CaptureInfo, FrameGeometry, SourceError, StereoSource};
use momac_harness::{ConfigArgs, Process, ProcessOptions, Wake};
use momac_types::config::{Config, ConfigError};
use momac_types::msg::{FrameSource, RunOutcome, StereoFrameHeader, WorldTruth};
use tracing::{info, warn};

/// Where frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum SourceKind {
    /// Rendered from the simulator's world truth through the rig model.
    Sim,
    /// The stereo pair of cameras.toml (needs a build with `--features opencv`).
    Camera,
}

/// Stereo frames into shared memory.
#[derive(Parser, Debug)]
#[command(name = "capture", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessOptions,
    /// Reads robot.toml, rig.toml, controller.toml, timing.toml (`frame_period_ms`) and, for
    /// `--source camera`, cameras.toml.
    #[command(flatten)]
    config: ConfigArgs,
    /// Where frames come from.
    #[arg(long, value_enum, default_value_t = SourceKind::Sim)]
    source: SourceKind,
    /// `--source sim`: seed of the rendered images' noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// The configured source.
enum Source {
    Sim(Box<SimSource>),
    Camera(Box<CameraSource>),
}

impl Source {
    fn as_dyn(&mut self) -> &mut dyn StereoSource {
        match self {
            Source::Sim(s) => s.as_mut(),
            Source::Camera(c) => c.as_mut(),
        }
    }

    /// When the next frame is due, for a source paced by the process (`None`: the source
    /// blocks until its next frame exists).
    fn next_due_ns(&self) -> Option<u64> {
        match self {
            Source::Sim(s) => s.next_due_ns(),
            Source::Camera(_) => None,
        }
    }
}

fn load(args: &Args) -> Result<Source, ConfigError> {
    let config = Config::load(&args.config.paths())?;
    Ok(match args.source {
        SourceKind::Sim => {
            let options = SimOptions {
                seed: args.seed,
                ..SimOptions::default()
            };
            let sim = options
                .check_threshold(config.controller.segment.threshold)
                .and_then(|()| {
                    SimSource::new(
                        &config.rig,
                        &config.robot,
                        config.timing.frame_period,
                        &options,
                    )
                })
                .map_err(|e| {
                    ConfigError::whole_file(args.config.paths().controller, e.to_string())
                })?;
            Source::Sim(Box::new(sim))
        }
        SourceKind::Camera => {
            let path = args.config.file("cameras.toml");
            let cameras = load_cameras(&path, &config.rig)?;
            let camera = CameraSource::new(cameras)
                .map_err(|e| ConfigError::whole_file(&path, e.to_string()))?;
            Source::Camera(Box::new(camera))
        }
    })
}

fn main() -> ExitCode {
    momac_harness::init_logging();
    let args = Args::parse();
    let opts = args.process.clone().named("capture");
    momac_harness::exit_code("capture", load(&args), |s| run(opts, s))
}

fn run(opts: ProcessOptions, mut source: Source) -> Result<()> {
    let process = Process::start(opts)?;
    let frames = process.frame_publisher()?;
    let truth = match source {
        Source::Sim(_) => Some(process.subscriber::<WorldTruth>()?),
        Source::Camera(_) => None,
    };
    let stats = process.stats();
    let geometry: FrameGeometry = source.as_dyn().geometry();
    let kind: FrameSource = source.as_dyn().kind();
    source
        .as_dyn()
        .start()
        .context("capture: starting the source")?;
    let template = CaptureInfo {
        sequence: 0,
        capture_ns: 0,
        skew_ns: 0,
    }
    .header(&geometry, kind);
    info!(
        "capture: {kind:?} frames {}x{} mono8",
        geometry.width_px, geometry.height_px
    );

    let mut lp = process.event_loop();
    let delay_to = |lp: &momac_harness::EventLoop<'_>, due: Option<u64>| {
        Duration::from_nanos(due.map_or(0, |d| d.saturating_sub(lp.now_ns())))
    };
    let mut next = lp.after(delay_to(&lp, source.next_due_ns()));
    let mut without_truth_warned = false;
    process.ready()?;

    let exit = lp.run(|lp, wake| {
        let Wake::Timer(t) = wake else {
            return Ok(());
        };
        if t != next {
            return Ok(());
        }
        if let (Some(truth), Source::Sim(sim)) = (&truth, &mut source) {
            truth.drain(|w| {
                sim.observe(w);
            });
            if !sim.has_truth() && !without_truth_warned {
                warn!("capture: no world truth from sim yet: frames show no target");
                without_truth_warned = true;
            }
        }
        let mut failure: Option<SourceError> = None;
        let sent =
            frames.publish_if(
                template,
                |h: &mut StereoFrameHeader, left, right| match source
                    .as_dyn()
                    .next_into(left, right)
                {
                    Ok(Some(info)) => {
                        *h = info.header(&geometry, kind);
                        Some(info)
                    }
                    Ok(None) => None,
                    Err(e) => {
                        failure = Some(e);
                        None
                    }
                },
            )?;
        if let Some(e) = failure {
            return Err(e).context("capture");
        }
        match sent {
            Some(info) => {
                let now = lp.now_ns();
                stats.record_stage_latency_ns(now.saturating_sub(info.capture_ns));
                stats.loop_tick(info.capture_ns);
                next = lp.after(delay_to(lp, source.next_due_ns()));
            }
            None => {
                info!("capture: the source has ended");
                lp.process().announce_done(RunOutcome::Success)?;
            }
        }
        Ok(())
    })?;
    info!("capture: stopping ({exit:?})");
    source.as_dyn().stop();
    drop(lp);
    drop((frames, truth));
    process.shutdown();
    Ok(())
}
