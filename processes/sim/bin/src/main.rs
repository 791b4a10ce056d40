//! `sim`: the robot, for everyone without one. A pseudo-terminal at the configured port path
//! speaks `docs/protocol.md` at the configured baud rate, as the thesis's main controller would;
//! behind it the four servo nodes' firmware and the physics of the platform, the arm and the
//! gripper run in wall-clock real time; world truth goes to shared memory.
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM), 2 bad configuration or arguments, 1 runtime failure.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use momac_harness::{ConfigArgs, Deadline, Interest, Process, ProcessOptions, SerialArgs, Wake};
use momac_sim::body::{self, BodyParams};
use momac_sim::main_controller::FirmwareConfig;
use momac_sim::pty::Pty;
use momac_sim::scenario::{self, Scenario};
use momac_sim::settings::{self, SimSettings};
use momac_sim::simulator::{PHYSICS_TICK, SimEvent, Simulator};
use momac_types::config::{self, ConfigError};
use momac_types::msg::{ActuatorCommand, BlobPair, TargetEstimate, WorldTruth};
use tracing::{error, info, warn};

/// The simulated robot behind a pseudo-terminal.
#[derive(Parser, Debug)]
#[command(name = "sim", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessOptions,
    /// Reads robot.toml, controller.toml, timing.toml (its firmware watchdog), serial.toml,
    /// sim.toml and physics.toml.
    #[command(flatten)]
    config: ConfigArgs,
    #[command(flatten)]
    serial: SerialArgs,
    /// The scenario: robot start, target, its motion, grasp rule.
    #[arg(long, default_value = scenario::DEFAULT_SCENARIO_PATH, value_name = "FILE")]
    scenario: PathBuf,
    /// Physics file instead of DIR/physics.toml.
    #[arg(long, value_name = "FILE")]
    physics: Option<PathBuf>,
}

struct Settings {
    robot: config::RobotConfig,
    controller: config::ControllerConfig,
    timing: config::TimingConfig,
    serial: config::SerialConfig,
    sim: SimSettings,
    physics: BodyParams,
    scenario: Scenario,
}

fn load(args: &Args) -> Result<Settings, ConfigError> {
    let paths = args.config.paths();
    let robot = config::load_robot(&paths.robot)?;
    let physics = args
        .physics
        .clone()
        .unwrap_or_else(|| args.config.file("physics.toml"));
    let sim = settings::load_sim_settings(args.config.file("sim.toml"))?;
    let scenario = scenario::load_scenario_for(&args.scenario, &robot)?;
    // The camera profile is capture's; a scenario naming one sim.toml lacks is refused here
    // too, so the run does not start with a robot but no cameras.
    sim.cameras.for_scenario_file(&args.scenario)?;
    Ok(Settings {
        controller: config::load_controller(&paths.controller)?,
        timing: config::load_timing(&paths.timing)?,
        serial: args.config.serial(&args.serial)?,
        sim,
        physics: body::load_physics(physics)?,
        scenario,
        robot,
    })
}

fn main() -> ExitCode {
    momac_harness::init_logging();
    let args = Args::parse();
    let opts = args.process.clone().named("sim");
    momac_harness::exit_code_for(opts, load(&args), run)
}

fn run(opts: ProcessOptions, s: Settings) -> Result<()> {
    let firmware = FirmwareConfig {
        telemetry_period: s.sim.telemetry_period,
        watchdog: s.timing.firmware_watchdog(),
    };
    let mut sim = Simulator::new(
        &s.physics,
        &s.robot,
        &s.controller,
        &s.scenario,
        firmware,
        s.serial.baud,
    )
    .context("sim: physics.toml / robot.toml / the scenario's start do not make a body")?;

    let process = Process::start(opts)?;
    let truth_pub = process.publisher::<WorldTruth>()?;
    // What the pipeline saw and did, for the reason of the outcome (read every physics tick:
    // no wake of their own).
    let blobs = process.subscriber::<BlobPair>()?;
    let estimates = process.subscriber::<TargetEstimate>()?;
    let commands = process.subscriber::<ActuatorCommand>()?;
    let pty = Pty::open(&s.serial.port).with_context(|| {
        format!(
            "sim: creating the pseudo-terminal at {}",
            s.serial.port.display()
        )
    })?;
    let mut lp = process.event_loop();
    sim.start(lp.now_ns());
    let tick = lp.every(PHYSICS_TICK);
    let truth_timer = lp.every(s.sim.truth_period);
    let pty_token = lp.watch_fd(pty.raw_fd(), Interest::Readable);
    let mut line_timer = Deadline::default();
    let mut buf = [0u8; 512];
    info!(
        "sim: robot at {} (pty {}), {} baud, scenario {:?}: {}",
        s.serial.port.display(),
        pty.slave_path().display(),
        s.serial.baud,
        s.scenario.name,
        s.scenario.description
    );
    process.ready()?;

    let exit = lp.run(|lp, wake| {
        let now = lp.now_ns();
        match wake {
            Wake::Readable(t) if t == pty_token => loop {
                let n = pty.read(&mut buf).context("sim: reading the pty")?;
                if n == 0 {
                    break;
                }
                sim.from_pc(&buf[..n], now);
            },
            Wake::Timer(t) if t == tick => {
                blobs.drain(|p| sim.observe_blobs(p));
                estimates.drain(|e| sim.observe_estimate(e, now));
                commands.drain(|c| sim.observe_command(c));
                sim.step_physics(now);
                lp.stats().loop_tick(now);
            }
            Wake::Timer(t) if t == truth_timer => {
                truth_pub.publish(&sim.truth(now))?;
            }
            Wake::Timer(t) if line_timer.is(t) => line_timer.fired(),
            Wake::Hangup(t) if t == pty_token => anyhow::bail!("sim: the pty master hung up"),
            _ => {}
        }
        sim.serve_line(now);
        while let Some(event) = sim.poll_event() {
            if matches!(event, SimEvent::WatchdogTripped { .. }) {
                pty.discard_unread();
            }
            report(&event, &s.scenario);
            if let (Some(outcome), Some(reason)) = (event.outcome(), event.reason()) {
                lp.process().announce_done_because(outcome, reason)?;
            }
        }
        let to_pc = sim.to_pc();
        if !to_pc.is_empty() {
            let written = pty.write(to_pc).context("sim: writing the pty")?;
            if written < to_pc.len() {
                // Nobody reads the port: the bytes fall off the end of the line.
                lp.stats().count_dropped((to_pc.len() - written) as u64);
            }
        }
        line_timer.bring_forward(lp, sim.next_line_wake_ns());
        Ok(())
    });
    let exit = exit.context("sim: event loop")?;
    let c = sim.counters();
    info!(
        "sim: stopping ({exit:?}) after {:.1} s: {} frames, {} commands, {} nacks, {} telemetry, {} watchdog trips, {} bad frames from the PC",
        sim.body().time_s(),
        c.frames,
        c.commands,
        c.nacks,
        c.telemetry,
        c.watchdog_trips,
        sim.decode_counts().bad_frames()
    );
    drop(lp);
    drop((blobs, estimates, commands));
    drop(pty);
    process.shutdown();
    Ok(())
}

/// Logs what the simulator reports.
fn report(event: &SimEvent, scenario: &Scenario) {
    match *event {
        SimEvent::Grasped {
            time_s,
            distance_mm,
        } => info!(
            "sim: target grasped at {time_s:.2} s ({distance_mm:.1} mm from the gripping point)"
        ),
        SimEvent::Missed {
            distance_mm,
            pitch_error_rad,
        } => info!(
            "sim: fingers closed on nothing: target {distance_mm:.1} mm away, pitch off by {:.1}°",
            pitch_error_rad.to_degrees()
        ),
        SimEvent::Released => info!("sim: target released"),
        SimEvent::Gripped { held_s, time_s, .. } => {
            info!("sim: the target is gripped (held {held_s:.1} s); run done at {time_s:.2} s")
        }
        SimEvent::TimedOut {
            time_limit_s,
            distance_mm,
            reason,
        } => error!(
            "sim: time limit {time_limit_s:.0} s of scenario {:?} passed without a grip; target {distance_mm:.0} mm from the gripping point: {reason}",
            scenario.name
        ),
        SimEvent::WatchdogTripped { watchdog } => {
            warn!("sim: firmware watchdog: the PC has been silent > {watchdog:?}; wheels stopped")
        }
    }
}
