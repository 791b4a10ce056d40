//! `control`: one actuator command every control period (60 ms in the thesis, 20 ms by
//! default). Each tick it takes the freshest `vision/estimate`, predicts the target to the
//! instant the command will act — now plus the command latency `bridge` measured and reports
//! in `robot/telemetry` (eq 7.33–7.36) — runs the task sequencer, the platform laws and the
//! arm's inverse kinematics (`momac-control`), stamps `Stage::Control` and publishes the
//! `control/command`. Measured joint positions from the telemetry gate the grip.
//!
//! By default (`--trigger estimate`) it computes a command the moment a new estimate arrives
//! — the lowest latency from frame to wheels — and fills a silence (an estimate late or
//! missing) once it has lasted a frame period plus half a control period, or sooner if
//! bridge's watchdog (`command_timeout`) would otherwise stop the robot. `--trigger period`
//! computes one every control period, as the thesis (`launch/thesis.toml`).
//!
//! Tuning while running: control owns the platform laws' gains and widths and the
//! sequencer's tolerances and timeouts (`momac_types::config::tunable`); an accepted
//! `config/update` applies from the next command. A restart starts from controller.toml again.
//!
//! When the controller is certain the target can never be gripped it says so once in the
//! log (`control: verdict: …`) and announces the run done as a failure with that reason.
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM), 2 bad configuration or arguments, 1 runtime failure.

mod tick;

use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Result;
use clap::{Parser, ValueEnum};
use momac_harness::{ConfigArgs, Process, ProcessOptions, Tuner, Wake};
use momac_types::config::tunable::Owner;
use momac_types::config::{Config, ConfigError};
use momac_types::msg::{ActuatorCommand, Phase, RobotTelemetry, RunOutcome, TargetEstimate};
use tick::ControlTick;
use tracing::{info, warn};

/// When a command is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Trigger {
    /// Every control period (timing.toml `control_period_ms`), as the thesis.
    Period,
    /// On every new estimate, and after a frame period and a half control period without one
    /// (never later than bridge's watchdog allows).
    Estimate,
}

/// The sequencer, the visual-servo laws and the arm's inverse kinematics.
#[derive(Parser, Debug)]
#[command(name = "control", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessOptions,
    /// Reads robot.toml, rig.toml, controller.toml and timing.toml (`control_period_ms`).
    #[command(flatten)]
    config: ConfigArgs,
    /// When to compute a command.
    #[arg(long, value_enum, default_value_t = Trigger::Estimate)]
    trigger: Trigger,
}

fn main() -> ExitCode {
    momac_harness::init_logging();
    let args = Args::parse();
    let opts = args.process.clone().named("control");
    let trigger = args.trigger;
    let load = || -> Result<Config, ConfigError> { Config::load(&args.config.paths()) };
    let controller = args.config.paths().controller;
    momac_harness::exit_code_for(opts, load(), |opts, c| run(opts, c, trigger, &controller))
}

/// How long a silence `--trigger estimate` waits before filling it: a frame period and half a
/// control period (an estimate due, plus slack for its jitter, so a fill-in never lands just
/// before each estimate), but at most `command_timeout` less half a control period, so bridge's
/// watchdog never stops a robot whose estimates are merely late; never under one control period.
fn fill_in_after(frame: Duration, control: Duration, command_timeout: Duration) -> Duration {
    (frame + control / 2)
        .min(command_timeout.saturating_sub(control / 2))
        .max(control)
}

fn run(opts: ProcessOptions, config: Config, trigger: Trigger, controller: &Path) -> Result<()> {
    let mut control = ControlTick::new(&config);
    let period = config.timing.control_period();
    let process = Process::start(opts)?;
    let estimates = process.subscriber::<TargetEstimate>()?;
    let telemetry = process.subscriber::<RobotTelemetry>()?;
    let commands = process.stage_publisher::<ActuatorCommand>()?;
    let tuner = Tuner::open(&process, Owner::Control, &config, controller)?;
    let mut lp = process.event_loop();
    // On its period, a periodic timer; on estimates, a one-shot re-armed after every command,
    // so the fill-in only covers a silence and never repeats an estimate just acted on.
    let fill_in = fill_in_after(
        config.timing.frame_period(),
        period,
        config.timing.command_timeout(),
    );
    let mut tick = match trigger {
        Trigger::Period => lp.every(period),
        Trigger::Estimate => lp.after(fill_in),
    };
    let estimate_token = (trigger == Trigger::Estimate).then(|| lp.watch(&estimates, None));
    let tuner_token = lp.watch(&tuner, None);
    info!(
        "control: every {period:?} (trigger {trigger:?}), sequencer {:?}, joints {:?}, prediction {:?}, triangulation {:?}",
        config.controller.sequencer.mode(),
        config.controller.joints.law,
        config.controller.prediction.method(),
        config.controller.triangulation,
    );
    process.ready()?;

    let exit = lp.run(|lp, wake| {
        match wake {
            Wake::Timer(t) if t == tick => {}
            Wake::Message(t) if Some(t) == estimate_token => {}
            Wake::Message(t) if t == tuner_token => {
                // Between two commands: the next one is computed with the change.
                if let Some(c) = tuner.poll(0, lp.now_ns())? {
                    control.retune(&c);
                }
                return Ok(());
            }
            _ => return Ok(()),
        }
        telemetry.drain(|t| control.observe_telemetry(t));
        if let Some(e) = estimates.latest() {
            control.observe_estimate(e);
        }
        let mut command = control.command(lp.now_ns());
        commands.publish(&mut command, lp.now_ns())?;
        control.log_phase_change(&command);
        if let Some(reason) = control.new_verdict() {
            lp.process()
                .announce_done_because(RunOutcome::Failure, reason)?;
        }
        if trigger == Trigger::Estimate {
            lp.unwatch(tick);
            tick = lp.after(fill_in);
        }
        Ok(())
    })?;
    if control.phase() != Phase::Gripped {
        warn!("control: stopping in phase {:?}", control.phase());
    }
    info!("control: stopping ({exit:?})");
    drop(lp);
    drop((estimates, telemetry, commands, tuner));
    process.shutdown();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::config::TimingConfig;

    #[test]
    fn fill_ins_wait_for_a_late_estimate_and_beat_the_watchdog() {
        let t = TimingConfig::default(); // 33.3 ms frames, 20 ms control, 60 ms watchdog
        let f = fill_in_after(t.frame_period(), t.control_period(), t.command_timeout());
        assert!(f > t.frame_period() && f < t.command_timeout(), "{f:?}");
        let t = TimingConfig::thesis(); // 180 ms frames, 60 ms control, 180 ms watchdog
        let f = fill_in_after(t.frame_period(), t.control_period(), t.command_timeout());
        assert_eq!(f, Duration::from_millis(150));
    }
}
