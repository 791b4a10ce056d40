//! `triangulate`: where the LED is. Wakes on each `vision/blobs` pair, triangulates it with
//! the configured method (planar projection eq 7.7–7.19 or midpoint eq 4.13–4.16), moves the
//! point to the arm frame (eq 7.22), files it in the configured velocity filter on the frame's
//! capture time, and publishes a `vision/estimate` carrying the frame's trace with
//! `Stage::Triangulate` stamped.
//!
//! Every pair is used in arrival order (the velocity filter needs each measurement); "not
//! seen" and "no solution" are flags in the estimate, never NaN.
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM), 2 bad configuration or arguments, 1 runtime failure.

use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use momac_harness::{ConfigArgs, Process, ProcessOptions, Wake};
use momac_triangulate::Triangulate;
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
    momac_harness::exit_code_for(opts, load(), run)
}

fn run(opts: ProcessOptions, config: Config) -> Result<()> {
    let mut stage = Triangulate::new(config.rig.clone(), &config.controller, config.robot.mount())
        .context("triangulate: rig.toml / controller.toml")?;
    let process = Process::start(opts)?;
    let blobs = process.subscriber::<BlobPair>()?;
    let estimates = process.stage_publisher::<TargetEstimate>()?;
    let mut lp = process.event_loop();
    let blobs_token = lp.watch(&blobs, None);
    info!(
        "triangulate: method {:?}, prediction {:?}",
        config.controller.triangulation,
        config.controller.prediction.method()
    );
    process.ready()?;

    let exit = lp.run(|lp, wake| {
        if !matches!(wake, Wake::Message(t) if t == blobs_token) {
            return Ok(());
        }
        let mut result = Ok(());
        blobs.drain(|pair| {
            if result.is_err() {
                return;
            }
            let mut estimate = stage.step(pair);
            result = estimates.publish(&mut estimate, lp.now_ns()).map(drop);
        });
        result
    })?;
    info!("triangulate: stopping ({exit:?})");
    drop(lp);
    drop((blobs, estimates));
    process.shutdown();
    Ok(())
}
