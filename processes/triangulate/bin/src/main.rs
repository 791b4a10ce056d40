//! `triangulate`: where the LED is. Wakes on each `vision/blobs` pair, triangulates it with
//! the configured method (planar projection eq 7.7–7.19 or midpoint eq 4.13–4.16), moves the
//! point to the arm frame (eq 7.22), files it in the configured velocity filter on the frame's
//! capture time, and publishes a `vision/estimate` carrying the frame's trace with
//! `Stage::Triangulate` stamped.
//!
//! Every pair is used in arrival order (the velocity filter needs each measurement); "not
//! seen" and "no solution" are flags in the estimate, never NaN.
//!
//! Tuning while running: triangulate owns `prediction.method`, `alpha`, `beta`,
//! `segment.elongation_ratio` and `triangulation.skew_compensation`
//! (`momac_types::config::tunable`); an accepted `config/update` applies from the next blob
//! pair, and its `config/status` names that pair's frame. A restart starts from
//! controller.toml again.
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM), 2 bad configuration or arguments, 1 runtime failure.

use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use momac_harness::{ConfigArgs, Process, ProcessOptions, Tuner, Wake};
use momac_triangulate::Triangulate;
use momac_types::config::tunable::Owner;
use momac_types::config::{Config, ConfigError};
use momac_types::msg::{BlobPair, TargetEstimate};
use tracing::info;

/// Triangulation and motion filtering of the blob pairs.
#[derive(Parser, Debug)]
#[command(name = "triangulate", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessOptions,
    /// Reads robot.toml, rig.toml, controller.toml (`[triangulation]`, `[prediction]`) and
    /// timing.toml.
    #[command(flatten)]
    config: ConfigArgs,
}

fn main() -> ExitCode {
    momac_harness::init_logging();
    let args = Args::parse();
    let opts = args.process.clone().named("triangulate");
    let load = || -> Result<Config, ConfigError> { Config::load(&args.config.paths()) };
    let controller = args.config.paths().controller;
    momac_harness::exit_code_for(opts, load(), |opts, c| run(opts, c, &controller))
}

fn run(opts: ProcessOptions, config: Config, controller: &Path) -> Result<()> {
    let mut stage = Triangulate::new(config.rig.clone(), &config.controller, config.robot.mount())
        .context("triangulate: rig.toml / controller.toml")?;
    let process = Process::start(opts)?;
    let blobs = process.subscriber::<BlobPair>()?;
    let estimates = process.stage_publisher::<TargetEstimate>()?;
    let tuner = Tuner::open(&process, Owner::Triangulate, &config, controller)?;
    let mut lp = process.event_loop();
    let blobs_token = lp.watch(&blobs, None);
    let tuner_token = lp.watch(&tuner, None);
    // The frame of the last pair triangulated: a change applies from the next one.
    let mut last_seq: Option<u64> = None;
    info!(
        "triangulate: method {:?}, prediction {:?}",
        config.controller.triangulation,
        config.controller.prediction.method()
    );
    process.ready()?;

    let exit = lp.run(|lp, wake| {
        match wake {
            Wake::Message(t) if t == blobs_token => {}
            Wake::Message(t) if t == tuner_token => {
                let next = last_seq.map_or(0, |s| s.saturating_add(1));
                if let Some(c) = tuner.poll(next, lp.now_ns())? {
                    stage.retune(&c);
                }
                return Ok(());
            }
            _ => return Ok(()),
        }
        let mut result = Ok(());
        blobs.drain(|pair| {
            if result.is_err() {
                return;
            }
            last_seq = Some(pair.trace.frame_seq);
            let mut estimate = stage.step(pair);
            result = estimates.publish(&mut estimate, lp.now_ns()).map(drop);
        });
        result
    })?;
    info!("triangulate: stopping ({exit:?})");
    drop(lp);
    drop((blobs, estimates, tuner));
    process.shutdown();
    Ok(())
}
