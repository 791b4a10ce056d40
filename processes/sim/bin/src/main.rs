//! `sim`: the robot, for everyone without one. A pseudo-terminal at the configured port path
//! speaks `docs/protocol.md` at the configured baud rate, as the thesis's main controller would;
//! behind it the four servo nodes' firmware and the physics of the platform, the arm and the
//! gripper run in wall-clock real time; world truth goes to shared memory.
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM), 2 bad configuration or arguments, 1 runtime failure.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use momac_harness::{ConfigArgs, Interest, Process, ProcessOptions, SerialArgs, Wake};
use momac_sim::body::{self, Body, BodyParams, BodyStart};
use momac_sim::line::Line;
use momac_sim::main_controller::{FirmwareConfig, MainController};
use momac_sim::pty::Pty;
use momac_sim::scenario::{self, GraspEvent, RobotTruth, Scenario, World};
use momac_sim::settings::{self, SimSettings};
use momac_types::config::{self, ConfigError};
use momac_types::msg::{RunOutcome, WorldTruth};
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
    Ok(Settings {
        controller: config::load_controller(&paths.controller)?,
        timing: config::load_timing(&paths.timing)?,
        serial: args.config.serial(&args.serial)?,
        sim: settings::load_sim_settings(args.config.file("sim.toml"))?,
        physics: body::load_physics(physics)?,
        scenario: scenario::load_scenario_for(&args.scenario, &robot)?,
        robot,
    })
}

fn main() -> ExitCode {
    momac_harness::init_logging();
    let args = Args::parse();
    let opts = args.process.clone().named("sim");
    momac_harness::exit_code("sim", load(&args), |s| run(opts, s))
}

/// How often the physics and the firmware are advanced (the nodes' own periods are inside
/// [`Body`]; this is how often the simulator catches up with the wall clock).
const PHYSICS_TICK: Duration = Duration::from_millis(1);

/// How long the fingers must hold the target before the run counts as a grip: a grasp that
/// slips at once is not one.
const GRIP_HOLD: Duration = Duration::from_millis(300);

fn truth_of(state: &body::BodyState) -> RobotTruth {
    RobotTruth {
        pose: state.pose,
        joint_rad: state.joint_rad,
        gripper_rad: state.gripper_rad,
    }
}

fn run(opts: ProcessOptions, s: Settings) -> Result<()> {
    let start = BodyStart {
        pose: s.scenario.robot_start,
        joint_rad: s.scenario.arm_start_rad,
    };
    let mut body = Body::new(&s.physics, &s.robot, &s.controller, start)
        .context("sim: physics.toml / robot.toml / the scenario's start do not make a body")?;
    let mut world = World::new(&s.scenario, &s.robot);

    let process = Process::start(opts)?;
    let truth_pub = process.publisher::<WorldTruth>()?;
    let pty = Pty::open(&s.serial.port).with_context(|| {
        format!(
            "sim: creating the pseudo-terminal at {}",
            s.serial.port.display()
        )
    })?;
    let mut lp = process.event_loop();
    let boot_ns = lp.now_ns();
    let firmware = FirmwareConfig {
        telemetry_period: s.sim.telemetry_period,
        watchdog: s.timing.firmware_watchdog,
    };
    let mut mc = MainController::new(firmware, body.joint_laws(), boot_ns);
    let mut line = Line::new(s.serial.baud);
    let tick = lp.every(PHYSICS_TICK);
    let truth_timer = lp.every(s.sim.truth_period);
    let pty_token = lp.watch_fd(pty.raw_fd(), Interest::Readable);
    let mut line_timer = None;
    let mut last_ns = boot_ns;
    let mut rx = Vec::with_capacity(256);
    let mut tx = Vec::with_capacity(256);
    let mut buf = [0u8; 512];
    let mut was_open = false;
    let mut grasped_at_s: Option<f64> = None;
    let mut announced = false;
    let time_limit_s = s.scenario.time_limit.as_secs_f64();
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
                line.to_robot.offer(&buf[..n], now);
            },
            Wake::Timer(t) if t == tick => {
                // Physics to now, in the simulator's real time.
                let dt_s = (now - last_ns) as f64 * 1e-9;
                last_ns = now;
                body.step(dt_s);
                let state = body.state();
                match world.step(state.time_s, &truth_of(&state)) {
                    Some(GraspEvent::Grasped { distance_mm }) => {
                        info!(
                            "sim: target grasped at {:.2} s ({distance_mm:.1} mm from the gripping point)",
                            state.time_s
                        );
                        grasped_at_s = Some(state.time_s);
                    }
                    Some(GraspEvent::Missed {
                        distance_mm,
                        pitch_error_rad,
                    }) => info!(
                        "sim: fingers closed on nothing: target {distance_mm:.1} mm away, pitch off by {:.1}°",
                        pitch_error_rad.to_degrees()
                    ),
                    Some(GraspEvent::Released) => {
                        info!("sim: target released");
                        grasped_at_s = None;
                    }
                    None => {}
                }
                // The run's outcome is world truth: the grip held for GRIP_HOLD, or the
                // scenario's time limit passed without it.
                if !announced {
                    if let Some(t) = grasped_at_s
                        && state.time_s - t >= GRIP_HOLD.as_secs_f64()
                    {
                        info!(
                            "sim: the target is gripped (held {:.1} s); run done at {:.2} s",
                            GRIP_HOLD.as_secs_f64(),
                            state.time_s
                        );
                        lp.process().announce_done(RunOutcome::Success)?;
                        announced = true;
                    } else if state.time_s >= time_limit_s {
                        error!(
                            "sim: time limit {time_limit_s:.0} s of scenario {:?} passed without a grip; target {:.0} mm from the gripping point",
                            s.scenario.name,
                            world.target_distance_mm(&truth_of(&state))
                        );
                        lp.process().announce_done(RunOutcome::Failure)?;
                        announced = true;
                    }
                }
                lp.stats().loop_tick(now);
            }
            Wake::Timer(t) if t == truth_timer => {
                let state = body.state();
                let truth = world.truth(
                    &truth_of(&state),
                    (state.time_s * 1e9) as u64,
                    now,
                    state.wheel_rad_s,
                );
                truth_pub.publish(&truth)?;
            }
            Wake::Timer(t) if line_timer.is_some_and(|(tok, _)| tok == t) => line_timer = None,
            Wake::Hangup(t) if t == pty_token => {
                anyhow::bail!("sim: the pty master hung up");
            }
            _ => {}
        }
        // Bytes that have finished crossing the line reach the firmware …
        rx.clear();
        if line.to_robot.deliver(now, &mut rx) > 0 {
            mc.received(&rx, &mut body, now, &mut |frame| line.to_pc.offer(frame, now));
        }
        mc.tick(&mut body, now, &mut |frame| line.to_pc.offer(frame, now));
        if was_open && !mc.session_open() {
            warn!("sim: firmware watchdog: the PC has been silent > {:?}; wheels stopped", firmware.watchdog);
            pty.discard_unread();
        }
        was_open = mc.session_open();
        // … and the firmware's bytes reach the PC as fast as the line carries them.
        tx.clear();
        if line.to_pc.deliver(now, &mut tx) > 0 {
            let written = pty.write(&tx).context("sim: writing the pty")?;
            if written < tx.len() {
                // Nobody reads the port: the bytes fall off the end of the line.
                lp.stats().count_dropped((tx.len() - written) as u64);
            }
        }
        // Wake exactly when the next frame on the line has finished crossing it; bytes in
        // between go at the 1 ms tick. Without this the tick would add up to a millisecond to
        // every frame.
        let due = line.next_chunk_end_ns();
        if let Some(due) = due
            && line_timer.is_none_or(|(_, d)| due < d)
        {
            if let Some((t, _)) = line_timer.take() {
                lp.unwatch(t);
            }
            let delay = Duration::from_nanos(due.saturating_sub(lp.now_ns()));
            line_timer = Some((lp.after(delay), due));
        }
        Ok(())
    });
    let exit = exit.context("sim: event loop")?;
    let c = mc.counters();
    info!(
        "sim: stopping ({exit:?}) after {:.1} s: {} frames, {} commands, {} nacks, {} telemetry, {} watchdog trips, {} bad frames from the PC",
        body.time_s(),
        c.frames,
        c.commands,
        c.nacks,
        c.telemetry,
        c.watchdog_trips,
        mc.decode_counts().bad_frames()
    );
    drop(lp);
    drop(pty);
    process.shutdown();
    Ok(())
}
