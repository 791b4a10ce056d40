//! `control`: one actuator command every control period (60 ms in the thesis, 20 ms by
//! default). Each tick it takes the freshest `vision/estimate`, predicts the target to the
//! instant the command will act — now plus the command latency `bridge` measured and reports
//! in `robot/telemetry` (eq 7.33–7.36) — runs the task sequencer, the platform laws and the
//! arm's inverse kinematics (`momac-control`), stamps `Stage::Control` and publishes the
//! `control/command`. Measured joint positions from the telemetry gate the grip.
//!
//! With `--trigger estimate` it computes a command the moment a new estimate arrives, and
//! fills silences longer than 1.5 control periods (well inside bridge's 3-period watchdog):
//! the lowest latency from frame to wheels, for benchmarks and fast rigs.
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM), 2 bad configuration or arguments, 1 runtime failure.

use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, ValueEnum};
use momac_control::Controller;
use momac_control::prediction::extrapolate;
use momac_harness::{ConfigArgs, EventLoop, Process, ProcessOptions, Wake};
use momac_types::config::{Config, ConfigError};
use momac_types::msg::telemetry::node;
use momac_types::msg::{ActuatorCommand, Phase, RobotTelemetry, Stage, TargetEstimate};
use tracing::{info, warn};

/// When a command is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Trigger {
    /// Every control period (timing.toml `control_period_ms`), as the thesis.
    Period,
    /// On every new estimate, and after 1.5 control periods without one.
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
    #[arg(long, value_enum, default_value_t = Trigger::Period)]
    trigger: Trigger,
}

fn main() -> ExitCode {
    momac_harness::init_logging();
    let args = Args::parse();
    let opts = args.process.clone().named("control");
    let trigger = args.trigger;
    let load = || -> Result<Config, ConfigError> { Config::load(&args.config.paths()) };
    momac_harness::exit_code("control", load(), |c| run(opts, c, trigger))
}

/// What control knows between ticks.
struct State {
    controller: Controller,
    /// The newest estimate received (moved forward anew on every tick).
    estimate: Option<TargetEstimate>,
    /// bridge's measured control → wire latency, ns (0 before the first telemetry says).
    command_latency_ns: u64,
    phase: Phase,
}

/// Joint feedback: the potentiometer counts of link 1 and link 2 (the nodes' measured value;
/// a negative reading is not a pot position and is not used).
fn joint_counts(t: &RobotTelemetry) -> Option<[u16; 2]> {
    let c = |i: usize| u16::try_from(t.nodes[i].measured_counts).ok();
    Some([c(node::LINK1)?, c(node::LINK2)?])
}

fn run(opts: ProcessOptions, config: Config, trigger: Trigger) -> Result<()> {
    let controller = Controller::new(&config.robot, &config.rig, &config.controller);
    let period = config.timing.control_period();
    let max_extrapolation = config.controller.prediction.max_extrapolation();
    let rig = config.rig.clone();

    let process = Process::start(opts)?;
    let estimates = process.subscriber::<TargetEstimate>()?;
    let telemetry = process.subscriber::<RobotTelemetry>()?;
    let commands = process.publisher::<ActuatorCommand>()?;
    let stats = process.stats();
    let mut lp = process.event_loop();
    // On its period, a periodic timer; on estimates, a one-shot re-armed after every command,
    // so the period only fills silences and never repeats an estimate just acted on.
    let fill_in = period + period / 2;
    let mut tick = match trigger {
        Trigger::Period => lp.every(period),
        Trigger::Estimate => lp.after(fill_in),
    };
    let estimate_token = (trigger == Trigger::Estimate).then(|| lp.watch(&estimates, None));
    let mut state = State {
        controller,
        estimate: None,
        command_latency_ns: 0,
        phase: Phase::Search,
    };
    info!(
        "control: every {period:?} (trigger {trigger:?}), sequencer {:?}, joints {:?}, prediction {:?}, triangulation {:?}",
        config.controller.sequencer.mode(),
        config.controller.joints.law,
        config.controller.prediction.method(),
        config.controller.triangulation,
    );
    process.ready()?;

    let one_command = |lp: &mut EventLoop<'_>, state: &mut State| -> Result<()> {
        telemetry.drain(|t| {
            if let Some(counts) = joint_counts(t) {
                state.controller.observe_joints(t.received_ns, counts);
            }
            state.command_latency_ns = t.command_latency_ns;
        });
        if let Some(e) = estimates.latest() {
            state.estimate = Some(e);
        }
        let now = lp.now_ns();
        // The instant this command acts on the robot: the target is predicted to it.
        let act_ns = now + state.command_latency_ns;
        let predicted = state
            .estimate
            .map(|e| extrapolate(&e, &rig, act_ns, max_extrapolation));
        let mut command = state.controller.step(now, predicted.as_ref());
        let done = lp.now_ns();
        command.trace.stamp(Stage::Control, done);
        commands.publish(&command)?;
        if let Some(ns) = command.trace.stage_latency_ns(Stage::Control) {
            stats.record_stage_latency_ns(ns);
        }
        stats.loop_tick(done);
        let phase = state.controller.phase();
        if phase != state.phase {
            info!(
                "control: {:?} → {:?} (command {})",
                state.phase, phase, command.sequence
            );
            state.phase = phase;
        }
        Ok(())
    };

    let exit = lp.run(|lp, wake| {
        match wake {
            Wake::Timer(t) if t == tick => one_command(lp, &mut state)?,
            Wake::Message(t) if Some(t) == estimate_token => one_command(lp, &mut state)?,
            _ => return Ok(()),
        }
        if trigger == Trigger::Estimate {
            lp.unwatch(tick);
            tick = lp.after(fill_in);
        }
        Ok(())
    })?;
    if state.phase != Phase::Gripped {
        warn!("control: stopping in phase {:?}", state.phase);
    }
    info!("control: stopping ({exit:?})");
    drop(lp);
    drop((estimates, telemetry, commands));
    process.shutdown();
    Ok(())
}
