//! `segment`: the LED in each camera image. Wakes on each `stereo/frames` sample, reads both
//! images in place in shared memory (no copy), runs the fused threshold + moments pass of
//! `momac-segment` (eq 3.46–3.47) and publishes a `vision/blobs` pair carrying the frame's
//! trace, `Stage::Segment` stamped.
//!
//! With the scored selection, a pair the rig's geometry says cannot be one target (a lamp
//! seen by both cameras, measured above the ceiling or beyond range) is replaced by the best
//! plausible pair of each image's leading candidates: the same check as triangulate's, with
//! the same rig and bounds.
//!
//! A frame that arrives while an older one waits makes the older one stale: segment always
//! works on the newest (the skipped ones are counted as dropped in its stats).
//!
//! Tuning while running: segment owns `segment.threshold`, `min_area_px`, `max_area_px` and
//! `selection` (`momac_types::config::tunable`); an accepted `config/update` applies from the
//! next frame it segments, and its `config/status` names that frame. A restart starts from
//! controller.toml again.
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM), 2 bad configuration or arguments, 1 runtime failure.

mod frames;

use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use frames::Frames;
use momac_harness::{ConfigArgs, Process, ProcessOptions, Tuner, Wake};
use momac_triangulate::Triangulate;
use momac_types::config::tunable::Owner;
use momac_types::config::{Config, ConfigError};
use momac_types::msg::BlobPair;
use tracing::info;

/// Threshold + moments on every stereo frame.
#[derive(Parser, Debug)]
#[command(name = "segment", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessOptions,
    /// Reads controller.toml (`[segment]`, `[triangulation]`), rig.toml and robot.toml
    /// (`[mount]`: where the floor is) for the stereo check.
    #[command(flatten)]
    config: ConfigArgs,
}

fn load(args: &Args) -> Result<Config, ConfigError> {
    Config::load(&args.config.paths())
}

fn main() -> ExitCode {
    momac_harness::init_logging();
    let args = Args::parse();
    let opts = args.process.clone().named("segment");
    let controller = args.config.paths().controller;
    momac_harness::exit_code_for(opts, load(&args), |opts, cfg| run(opts, cfg, &controller))
}

fn run(opts: ProcessOptions, cfg: Config, controller: &Path) -> Result<()> {
    let check = Triangulate::new(cfg.rig.clone(), &cfg.controller, cfg.robot.mount())
        .context("segment: rig.toml / controller.toml")?;
    let mut stage = Frames::new(cfg.controller.segment, check);
    let process = Process::start(opts)?;
    let frames = process.frame_subscriber()?;
    let blobs = process.stage_publisher::<BlobPair>()?;
    let tuner = Tuner::open(&process, Owner::Segment, &cfg, controller)?;
    let stats = process.stats();
    let mut lp = process.event_loop();
    let frames_token = lp.watch(&frames, None);
    let tuner_token = lp.watch(&tuner, None);
    process.ready()?;

    let exit = lp.run(|lp, wake| {
        match wake {
            Wake::Message(t) if t == frames_token => {}
            Wake::Message(t) if t == tuner_token => {
                // Between two frames: the next one is segmented with the change.
                if let Some(c) = tuner.poll(stage.next_frame_seq(), lp.now_ns())? {
                    stage.retune(&c.segment);
                }
                return Ok(());
            }
            _ => return Ok(()),
        }
        while let Some(frame) = frames.latest() {
            let pair = stage.segment(frame.header(), frame.payload());
            // Released before publishing: a frame subscriber borrows one sample at a time.
            drop(frame);
            match pair {
                Some(mut pair) => {
                    blobs.publish(&mut pair, lp.now_ns())?;
                }
                None => stats.count_error(),
            }
        }
        Ok(())
    })?;
    info!("segment: stopping ({exit:?})");
    drop(lp);
    drop((frames, blobs, tuner));
    process.shutdown();
    Ok(())
}
