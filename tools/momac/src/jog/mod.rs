//! `momac jog`: drive the robot from the keyboard, in place of `control`. Every control period
//! (timing.toml) it publishes an `ActuatorCommand` made from the keys pressed
//! ([`state::Jog`]: speed steps capped by controller.toml's platform limits, link steps in pot
//! counts, robot.toml's finger pulses, the dead man), and it reads bridge's telemetry for a
//! one-line status. Keys come from the terminal (raw mode, restored on every way out:
//! [`terminal`]) or from a key file (`--keys`, [`keys::parse_key_file`]).
//!
//! It is a momac process like the pipeline's (the harness's flags, `--check-config`, a
//! heartbeat), so a launch file can run it (`launch/jog.toml`, its `terminal = true` giving it
//! launch's terminal).

mod keys;
mod state;
mod terminal;

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, anyhow};
use momac_harness::{ConfigArgs, ExitReason, Failure, Interest, Process, ProcessOptions, Wake};
use momac_types::config::{ControllerConfig, RobotConfig, TimingConfig};
use momac_types::msg::{ActuatorCommand, Heartbeat, RobotTelemetry};

use keys::{Key, KeyDecoder, ScriptedKey};
use state::{Effect, Jog, Limits, Steps};

/// Arguments of `momac jog`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    #[command(flatten)]
    process: ProcessOptions,
    /// Reads robot.toml (finger pulses, wheels), controller.toml (platform limits, joint law)
    /// and timing.toml (the control period).
    #[command(flatten)]
    config: ConfigArgs,
    /// Scripted keys instead of the terminal: lines `<ms> <key>` (ms since start, in time
    /// order; key names as the help lists them: up, down, left, right, space, q, a, w, s, o,
    /// c, x; `#` comments). `x` at the end quits.
    #[arg(long, value_name = "FILE")]
    keys: Option<PathBuf>,
    /// Forward speed per up/down key, mm/s (at most platform.max_speed_mm_s).
    #[arg(long, default_value_t = 20.0, value_name = "MM_S")]
    speed_step_mm_s: f64,
    /// Turn (rim speed difference) per left/right key, mm/s (at most platform.max_turn_mm_s).
    #[arg(long, default_value_t = 20.0, value_name = "MM_S")]
    turn_step_mm_s: f64,
    /// Link reference per link key, pot counts.
    #[arg(long, default_value_t = 8, value_name = "COUNTS")]
    joint_step_counts: u16,
    /// How far a link's reference may lead the link, pot counts (more than the law's error at
    /// which the link's gear breaks away, or the link never moves).
    #[arg(long, default_value_t = 96, value_name = "COUNTS")]
    joint_lead_counts: u16,
    /// No key this long and the wheels stop, ms.
    #[arg(long, default_value_t = 300, value_name = "MS")]
    dead_man_ms: u64,
}

/// Where keys come from.
enum Input {
    Terminal,
    Script(Vec<ScriptedKey>),
}

struct Settings {
    limits: Limits,
    timing: TimingConfig,
    input: Input,
}

fn load(args: &Args) -> Result<Settings, anyhow::Error> {
    let paths = args.config.paths();
    let robot: RobotConfig = momac_types::config::load_robot(&paths.robot)?;
    let controller: ControllerConfig = momac_types::config::load_controller(&paths.controller)?;
    let timing = momac_types::config::load_timing(&paths.timing)?;
    let steps = Steps {
        speed_mm_s: args.speed_step_mm_s,
        turn_mm_s: args.turn_step_mm_s,
        joint_counts: args.joint_step_counts,
        joint_lead_counts: args.joint_lead_counts,
        dead_man: Duration::from_millis(args.dead_man_ms),
    };
    let limits = Limits::new(&robot, &controller, steps).map_err(|e| anyhow!(e))?;
    let input = match &args.keys {
        Some(path) => Input::Script(keys::load_key_file(path).map_err(|e| anyhow!(e))?),
        None => Input::Terminal,
    };
    Ok(Settings {
        limits,
        timing,
        input,
    })
}

pub(crate) fn run(args: &Args) -> Result<(), Failure> {
    let opts = args.process.clone().named("jog");
    let name = opts.checked_name().map_err(Failure::Usage)?.to_string();
    let settings = load(args).map_err(Failure::Usage)?;
    if opts.check_config {
        println!("{name}: configuration ok");
        return Ok(());
    }
    if matches!(settings.input, Input::Terminal) && !std::io::stdin().is_terminal() {
        return Err(Failure::Usage(anyhow!(
            "stdin is not a terminal: run jog in one, or give it --keys FILE"
        )));
    }
    drive(opts, settings).map_err(Failure::Runtime)
}

/// Where the help, the key notes and the status go: a terminal redraws the status in place,
/// anything else gets plain lines.
struct Screen {
    tty: bool,
}

impl Screen {
    /// A line that stays (the help, a key's note when not on a terminal).
    fn line(&self, text: &str) {
        let mut out = std::io::stdout().lock();
        let _ = if self.tty {
            write!(out, "\r\x1b[2K{text}\r\n")
        } else {
            writeln!(out, "{text}")
        };
        let _ = out.flush();
    }

    /// The status: in place on a terminal (cut to its width, so it never wraps).
    fn status(&self, text: &str) {
        if !self.tty {
            return self.line(&format!("jog: {text}"));
        }
        let width = terminal::columns().saturating_sub(1);
        let cut: String = text.chars().take(width).collect();
        let mut out = std::io::stdout().lock();
        let _ = write!(out, "\r\x1b[2K{cut}");
        let _ = out.flush();
    }
}

/// How often the status is redrawn on a terminal, and printed as a line elsewhere.
const STATUS_TTY: Duration = Duration::from_millis(100);
const STATUS_PLAIN: Duration = Duration::from_secs(1);

fn drive(opts: ProcessOptions, s: Settings) -> anyhow::Result<()> {
    let period = s.timing.control_period();
    let mut jog = Jog::new(s.limits);
    let process = Process::start(opts)?;
    let telemetry = process.subscriber::<RobotTelemetry>()?;
    let heartbeats = process.subscriber::<Heartbeat>()?;
    // Whoever else commands the robot (control, a second jog) would mix its commands with
    // ours: jog starts only as the one publisher, and ends if another appears.
    let others = process.subscriber::<ActuatorCommand>()?;
    if others.publisher_count() > 0 {
        anyhow::bail!("{}", another_commander());
    }
    let commands = process.stage_publisher::<ActuatorCommand>()?;
    let raw = match s.input {
        Input::Terminal => Some(terminal::RawTerminal::enter().context("raw mode on stdin")?),
        Input::Script(_) => None,
    };
    let mut script = match s.input {
        Input::Script(keys) => keys,
        Input::Terminal => Vec::new(),
    }
    .into_iter()
    .peekable();
    let screen = Screen {
        tty: raw.is_some() && std::io::stdout().is_terminal(),
    };
    let mut lp = process.event_loop();
    let tick = lp.every(period);
    let telemetry_token = lp.watch(&telemetry, None);
    let heartbeat_token = lp.watch(&heartbeats, None);
    let key_token = raw
        .as_ref()
        .map(|r| lp.watch_fd(r.fd(), Interest::Readable));
    let status_timer = lp.every(if screen.tty { STATUS_TTY } else { STATUS_PLAIN });
    screen.line(&format!(
        "momac jog: nothing moves until you press a key; no key for {} ms and the wheels stop",
        jog.limits().steps.dead_man.as_millis()
    ));
    screen.line(&keys::help());
    process.ready()?;
    let start_ns = lp.now_ns();
    let mut decoder = KeyDecoder::default();
    let mut pressed: Vec<Key> = Vec::new();
    let mut buf = [0u8; 64];
    let mut note = String::new();
    let exit = lp.run(|lp, wake| {
        let now = lp.now_ns();
        match wake {
            Wake::Timer(t) if t == tick => {
                others.drain(|_| {}); // our own
                if others.publisher_count() > 1 {
                    anyhow::bail!("{}", another_commander());
                }
                let elapsed = Duration::from_nanos(now - start_ns);
                while let Some(k) = script.next_if(|k| k.at <= elapsed) {
                    pressed.push(k.key);
                }
                if press_all(&mut jog, &mut pressed, now, start_ns, &screen, &mut note) {
                    lp.stop();
                }
                let mut cmd = jog.command(now);
                commands.publish(&mut cmd, now)?;
            }
            Wake::Message(t) if t == telemetry_token => {
                telemetry.drain(|t| jog.observe(t));
            }
            Wake::Message(t) if t == heartbeat_token => {
                heartbeats.drain(|h| {
                    if h.process.as_str() == state::BRIDGE_NAME {
                        jog.observe_bridge(h.stamp_ns);
                    }
                });
            }
            Wake::Readable(t) if Some(t) == key_token => {
                let fd = raw.as_ref().map_or(-1, terminal::RawTerminal::fd);
                match terminal::read_available(fd, &mut buf).context("reading the terminal")? {
                    Some(0) => lp.stop(), // the terminal is gone
                    Some(n) => decoder.feed(&buf[..n], &mut pressed),
                    None => {}
                }
                if press_all(&mut jog, &mut pressed, now, start_ns, &screen, &mut note) {
                    lp.stop();
                }
            }
            Wake::Hangup(t) if Some(t) == key_token => lp.stop(),
            Wake::Timer(t) if t == status_timer => {
                screen.status(&format!("{}{note}", jog.status(now)));
            }
            _ => {}
        }
        Ok(())
    });
    // Whatever ended the loop, the last command is a Stop: the wheels stop now, not when
    // bridge's watchdog notices the silence.
    jog.key(keys::Action::Quit, lp.now_ns());
    let mut stop = jog.command(lp.now_ns());
    let stopped = commands.publish(&mut stop, lp.now_ns());
    drop(raw); // the terminal back as it was, before anything else is printed
    let exit = exit?;
    stopped?;
    let why = match exit {
        ExitReason::Stopped => "quit".to_string(),
        ExitReason::Signal => match momac_harness::termination_signal() {
            Some(libc::SIGINT) => "SIGINT".into(),
            Some(libc::SIGTERM) => "SIGTERM".into(),
            s => format!("signal {s:?}"),
        },
    };
    screen.line(&format!("momac jog: stopped the robot and ended ({why})"));
    drop(lp);
    drop((telemetry, heartbeats, others, commands));
    process.shutdown();
    Ok(())
}

/// Why jog will not command the robot beside another publisher of commands.
fn another_commander() -> String {
    format!(
        "another process publishes {} (control, or a second jog): jog must be the only one commanding the robot; stop it first",
        momac_types::msg::command::CHANNEL.service
    )
}

/// Applies the keys pressed since the last call, in order; notes each (a line when not on a
/// terminal, naming the command it takes effect from); whether one of them quits.
fn press_all(
    jog: &mut Jog,
    pressed: &mut Vec<Key>,
    now_ns: u64,
    start_ns: u64,
    screen: &Screen,
    note: &mut String,
) -> bool {
    for key in pressed.drain(..) {
        let Some(action) = keys::action(key) else {
            continue;
        };
        let name = keys::name(key);
        let effect = jog.key(action, now_ns);
        let ignored = match &effect {
            Effect::Done | Effect::Quit => String::new(),
            Effect::Ignored(why) => format!(" ignored: {why}"),
        };
        *note = format!(" | key {name}{ignored}");
        if !screen.tty {
            screen.line(&format!(
                "jog: key {name} at {:.3} s, from command {}{ignored}",
                (now_ns - start_ns) as f64 * 1e-9,
                jog.next_sequence(),
            ));
        }
        if effect == Effect::Quit {
            return true;
        }
    }
    false
}
