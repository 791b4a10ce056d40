//! `capture`: stereo frames into shared memory. Each frame is written straight into a sample
//! loaned from the `stereo/frames` service — the source renders or converts into it, nothing
//! is copied afterwards — stamped with the instant the frame represents, and sent.
//!
//! Sources (`--source`):
//! - `sim` (default): the simulated rig renders both images from the simulator's world truth
//!   through the full camera model (Table 7.1 intrinsics with distortion, eq 7.22), at
//!   timing.toml's frame period, through a camera profile of sim.toml (skew, motion blur,
//!   bloom, clutter, jitter and drops, vignetting and gain): `--camera-profile NAME`, else the
//!   `camera_profile` of the `--scenario` file sim runs, else sim.toml's `camera_profile`.
//! - `camera`: the two cameras of cameras.toml through OpenCV (a build with `--features
//!   opencv`); paced by the cameras themselves.
//! - `replay:PATH`: the frames of a recording (a `.mcap` file or a session folder) republished
//!   with their original timing (`--rate 1`, or scaled) or as fast as segment and the
//!   recorder take them (`--rate max`), with the recorded stamps shifted to now (`--stamps recorded`) or fresh
//!   ones (`--stamps replay`); `--frames processed` republishes only the frames segment
//!   processed live; `--start S` / `--end S` replay only the frames captured between those
//!   offsets (seconds after the recording's first frame), `--loop` replays them over and over.
//!   With `--frames processed --rate max --stamps recorded` and the run's
//!   configuration, triangulate reproduces the recorded estimates bit for bit. At the end of
//!   the recording (never, with `--loop`) capture announces the run done (success).
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM) or the source ended, 2 bad configuration or
//! arguments (a recording that cannot be replayed included), 1 runtime failure (a camera
//! vanished: launch restarts capture).

use std::path::PathBuf;
use std::process::ExitCode;
use std::str::FromStr;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use momac_capture::camera::CameraSource;
use momac_capture::camera_file::load_cameras;
use momac_capture::replay_source::{FrameSelection, Rate, ReplayOptions, ReplaySource, Stamps};
use momac_capture::sim_source::{SimOptions, SimSource};
use momac_capture::source::{CaptureInfo, FrameConsumer, FrameGeometry, SourceError, StereoSource};
use momac_harness::{ConfigArgs, FRAME_MAX_PAYLOAD_BYTES, Process, ProcessOptions, Wake};
use momac_types::config::{Config, ConfigError, load_camera_profiles};
use momac_types::msg::{
    BlobPair, FrameSource, RecorderProgress, RunOutcome, StereoFrameHeader, WorldTruth,
};
use tracing::{info, warn};

/// Where frames come from: `sim`, `camera` or `replay:PATH`.
#[derive(Debug, Clone, PartialEq, Eq)]
enum SourceKind {
    /// Rendered from the simulator's world truth through the rig model.
    Sim,
    /// The stereo pair of cameras.toml (needs a build with `--features opencv`).
    Camera,
    /// The frames of a recording (a `.mcap` file or a session folder).
    Replay(PathBuf),
}

impl FromStr for SourceKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "sim" => Ok(SourceKind::Sim),
            "camera" => Ok(SourceKind::Camera),
            _ => match s.strip_prefix("replay:") {
                Some(path) if !path.is_empty() => Ok(SourceKind::Replay(path.into())),
                _ => Err(format!(
                    "`{s}`: a source is `sim`, `camera` or `replay:PATH` (a .mcap file or a session folder)"
                )),
            },
        }
    }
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
    /// Where frames come from: `sim` (rendered from the simulator's world truth), `camera`
    /// (cameras.toml, needs `--features opencv`) or `replay:PATH` (a recording: a `.mcap` file
    /// or a session folder).
    #[arg(long, default_value = "sim")]
    source: SourceKind,
    /// `--source sim`: seed of the rendered images' noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// `--source sim`: the scenario file sim runs (the same as sim's `--scenario`): its
    /// top-level `camera_profile` key, if any, selects the camera profile.
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// `--source sim`: the camera profile (a `[camera_profiles.NAME]` of sim.toml), over the
    /// scenario's and sim.toml's selection.
    #[arg(long, value_name = "NAME")]
    camera_profile: Option<String>,
    /// `--source replay:…`: the pace. A factor of the recorded timing (`1` the original,
    /// `2` twice as fast, `0.5` half as fast), or `max`: the next frame as soon as segment's
    /// blob pair for the previous one arrived and the recorder is at most 2 frames behind,
    /// each only if it runs (a consumer silent for `--stall-ms` is not waited on until it
    /// reports again).
    #[arg(long, default_value = "1")]
    rate: Rate,
    /// `--source replay:…`: `all` recorded frames, or only those segment `processed` live
    /// (their frame_seq is on /vision/blobs): with `--rate max` triangulate then sees the
    /// same measurements as live, and reproduces its estimates bit for bit.
    #[arg(long, default_value = "all")]
    frames: FrameSelection,
    /// `--source replay:…`: `recorded`: each frame keeps its recorded frame_seq and capture
    /// instant shifted by one constant (the first frame is stamped now; every difference is
    /// the recorded one, so triangulate's estimates are bit-identical); `replay`: each frame
    /// is stamped when it is republished (the replay run's latency figures are its own).
    #[arg(long, default_value = "recorded")]
    stamps: Stamps,
    /// `--source replay:… --rate max`: how long to wait for segment's blob pair or the
    /// recorder's progress before sending the next frame anyway (counted as a stall), ms.
    #[arg(long, default_value_t = 500)]
    stall_ms: u64,
    /// `--source replay:…`: begin S seconds after the recording's first frame.
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    start: f64,
    /// `--source replay:…`: end S seconds after the recording's first frame (default: at its
    /// last frame).
    #[arg(long, value_name = "S")]
    end: Option<f64>,
    /// `--source replay:…`: at the end (of `--end`), start again at `--start`, until stopped;
    /// frame numbers and capture stamps keep increasing from one pass to the next.
    #[arg(long = "loop")]
    looped: bool,
}

fn load(args: &Args) -> Result<Box<dyn StereoSource>, ConfigError> {
    let config = Config::load(&args.config.paths())?;
    Ok(match &args.source {
        SourceKind::Sim => {
            let options = SimOptions {
                seed: args.seed,
                ..SimOptions::default()
            };
            let sim_toml = args.config.file("sim.toml");
            let profiles = load_camera_profiles(&sim_toml)?;
            let (name, profile) = match (&args.camera_profile, &args.scenario) {
                (Some(name), _) => match profiles.get(name) {
                    Some(p) => (name.as_str(), p),
                    None => {
                        return Err(ConfigError::whole_file(
                            &sim_toml,
                            format!(
                                "--camera-profile {name}: no [camera_profiles.{name}] (known: {})",
                                profiles.names().collect::<Vec<_>>().join(", ")
                            ),
                        ));
                    }
                },
                (None, Some(scenario)) => profiles.for_scenario_file(scenario)?,
                (None, None) => (profiles.selected_name(), profiles.selected()),
            };
            info!("capture: camera profile {name:?}");
            let sim = options
                .check_threshold(config.controller.segment.threshold())
                .and_then(|()| {
                    SimSource::with_profile(
                        &config.rig,
                        &config.robot,
                        config.timing.frame_period(),
                        &options,
                        profile,
                    )
                })
                .map_err(|e| {
                    ConfigError::whole_file(args.config.paths().controller, e.to_string())
                })?;
            Box::new(sim)
        }
        SourceKind::Camera => {
            let path = args.config.file("cameras.toml");
            let cameras = load_cameras(&path, &config.rig)?;
            let camera = CameraSource::new(cameras)
                .map_err(|e| ConfigError::whole_file(&path, e.to_string()))?;
            Box::new(camera)
        }
        SourceKind::Replay(path) => {
            let options = ReplayOptions {
                rate: args.rate,
                frames: args.frames,
                stamps: args.stamps,
                stall: Duration::from_millis(args.stall_ms),
                start_s: args.start,
                end_s: args.end,
                looped: args.looped,
            };
            let replay = ReplaySource::open(path, &options)
                .map_err(|e| ConfigError::whole_file(path, e.to_string()))?;
            info!(
                "capture: replaying {} of {} recorded frames of {} ({} incomplete skipped): rate {}, frames {}, stamps {}, from {} s to {}{}",
                replay.frame_count(),
                replay.recorded_frame_count(),
                path.display(),
                replay.incomplete_frame_count(),
                options.rate,
                options.frames,
                options.stamps,
                options.start_s,
                options
                    .end_s
                    .map_or_else(|| "the end".into(), |e| format!("{e} s")),
                if options.looped { ", looped" } else { "" }
            );
            Box::new(replay)
        }
    })
}

fn main() -> ExitCode {
    momac_harness::init_logging();
    let args = Args::parse();
    let opts = args.process.clone().named("capture");
    momac_harness::exit_code_for(opts, load(&args), run)
}

fn run(opts: ProcessOptions, mut source: Box<dyn StereoSource>) -> Result<()> {
    let process = Process::start(opts)?;
    let geometry: FrameGeometry = source.geometry();
    let needs = source.needs();
    // Sized to the source's frames (a camera or a rig beyond 640×480, a recording of one),
    // and never below the default, whose ring every consumer's budget counts on.
    let frames =
        process.frame_publisher_with_max(geometry.payload_len().max(FRAME_MAX_PAYLOAD_BYTES))?;
    let truth = needs
        .world_truth
        .then(|| process.subscriber::<WorldTruth>())
        .transpose()?;
    // A replay at full speed paces on the frame consumers that report progress.
    let answers = needs
        .consumer_progress
        .then(|| process.subscriber::<BlobPair>())
        .transpose()?;
    let recorder = needs
        .consumer_progress
        .then(|| process.subscriber::<RecorderProgress>())
        .transpose()?;
    // Who is there to wait for, asked before each frame: a consumer with no publisher (never
    // started, or exited) is not waited on. `true`: that released the next frame.
    let refresh = |source: &mut Box<dyn StereoSource>| {
        let mut release = false;
        if let Some(a) = &answers {
            release |= source.consumer_present(FrameConsumer::Segment, a.publisher_count() > 0);
        }
        if let Some(r) = &recorder {
            release |= source.consumer_present(FrameConsumer::Recorder, r.publisher_count() > 0);
        }
        while let Some(warning) = source.take_warning() {
            warn!("capture: {warning}");
        }
        release
    };
    let stats = process.stats();
    let kind: FrameSource = source.kind();
    source.start().context("capture: starting the source")?;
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
    let answers_token = answers.as_ref().map(|a| lp.watch(a, None));
    let recorder_token = recorder.as_ref().map(|r| lp.watch(r, None));
    refresh(&mut source);
    let mut next = lp.after(delay_to(&lp, source.next_due_ns()));
    process.ready()?;

    let exit = lp.run(|lp, wake| {
        if let Some(answers) = &answers
            && Some(wake) == answers_token.map(Wake::Message)
        {
            let mut release = false;
            answers.drain(|pair| {
                release |= source.progress(FrameConsumer::Segment, pair.trace.frame_seq);
            });
            if release {
                next = lp.after(Duration::ZERO);
            }
            return Ok(());
        }
        if let Some(recorder) = &recorder
            && Some(wake) == recorder_token.map(Wake::Message)
        {
            let mut release = false;
            recorder.drain(|p| {
                release |= source.progress(FrameConsumer::Recorder, p.last_frame_seq);
            });
            if release {
                next = lp.after(Duration::ZERO);
            }
            return Ok(());
        }
        if wake != Wake::Timer(next) {
            return Ok(());
        }
        // A consumer that arrived since holds the frame back: wait for it (or its timeout)
        // here, in the loop, rather than in the source.
        refresh(&mut source);
        if let Some(due) = source.next_due_ns()
            && due > lp.now_ns()
        {
            next = lp.after(delay_to(lp, Some(due)));
            return Ok(());
        }
        let late_before = source.late_frames();
        if let Some(truth) = &truth {
            truth.drain(|w| source.observe_truth(w));
        }
        let mut failure: Option<SourceError> = None;
        let sent =
            frames.publish_if(
                template,
                |h: &mut StereoFrameHeader, left, right| match source.next_into(left, right) {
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
        refresh(&mut source);
        match sent {
            Some(info) => {
                let now = lp.now_ns();
                stats.record_stage_latency_ns(now.saturating_sub(info.capture_ns));
                stats.loop_tick(info.capture_ns);
                for _ in late_before..source.late_frames() {
                    stats.count_deadline_miss();
                }
                next = lp.after(delay_to(lp, source.next_due_ns()));
            }
            None => {
                info!("capture: {}", source.end_summary());
                lp.process().announce_done(RunOutcome::Success)?;
            }
        }
        Ok(())
    })?;
    info!("capture: stopping ({exit:?})");
    source.stop();
    drop(lp);
    drop((frames, truth, answers, recorder));
    process.shutdown();
    Ok(())
}
