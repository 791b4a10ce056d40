//! `bridge`: the only process that touches the robot. Subscribes to `control/command`, writes
//! each command to the serial line as soon as it arrives, publishes `robot/telemetry` from what
//! the robot reports, stops the robot when control goes quiet, and survives the port vanishing.
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM), 2 bad configuration or arguments, 1 runtime failure.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use momac_bridge::backoff::Backoff;
use momac_bridge::link::{FrameKind, Link, LinkConfig, LinkEvent};
use momac_bridge::port::Port;
use momac_harness::{ConfigArgs, Interest, Process, ProcessOptions, SerialArgs, Token, Wake};
use momac_types::config::{self, ConfigError};
use momac_types::msg::{ActuatorCommand, RobotTelemetry, Stage};
use tracing::{debug, info, warn};

/// The bridge between control and the robot's serial line.
#[derive(Parser, Debug)]
#[command(name = "bridge", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessOptions,
    /// Reads robot.toml, controller.toml, timing.toml and serial.toml.
    #[command(flatten)]
    config: ConfigArgs,
    #[command(flatten)]
    serial: SerialArgs,
}

struct Settings {
    robot: config::RobotConfig,
    controller: config::ControllerConfig,
    timing: config::TimingConfig,
    serial: config::SerialConfig,
}

fn load(args: &Args) -> Result<Settings, ConfigError> {
    let paths = args.config.paths();
    Ok(Settings {
        robot: config::load_robot(&paths.robot)?,
        controller: config::load_controller(&paths.controller)?,
        timing: config::load_timing(&paths.timing)?,
        serial: args.config.serial(&args.serial)?,
    })
}

fn main() -> ExitCode {
    momac_harness::init_logging();
    let args = Args::parse();
    let opts = args.process.clone().named("bridge");
    momac_harness::exit_code("bridge", load(&args), |s| run(opts, s))
}

/// Control stamp → the command's last byte across the wire, smoothed over recent commands
/// (an exponential average with weight 1/8): what `control` adds to `now` to predict the target
/// to the instant its command acts (`RobotTelemetry::command_latency_ns`).
#[derive(Default)]
struct CommandLatency(std::cell::Cell<u64>);

impl CommandLatency {
    fn record(&self, ns: u64) {
        let avg = self.0.get();
        self.0
            .set(if avg == 0 { ns } else { avg - avg / 8 + ns / 8 });
    }

    fn get(&self) -> u64 {
        self.0.get()
    }
}

/// The open port and its registration in the event loop.
struct OpenPort {
    port: Port,
    /// The port's readability watch (not watched while `resume` is pending).
    token: Token,
    /// While a frame is arriving: the timer at which its last byte can have arrived, the port
    /// unwatched until then ([`pause_for_frame`]).
    resume: Option<Token>,
}

/// A frame in progress needs at least this many more bytes for the bridge to stop watching
/// the port until they can have arrived (4 bytes: ~1 ms at 38400 baud); fewer, and it simply
/// waits for the next readable wake.
const PAUSE_MIN_BYTES: usize = 4;

/// Sleeps through the rest of a frame in progress: the line brings a byte every 260 µs and a
/// pty or USB adapter hands them over in small chunks, so watching the port would wake the
/// bridge for every few bytes of each 53-byte telemetry frame (measured ~800 wakes/s, 3.8 %
/// of a core). The kind byte gives the frame's length ([`Link::bytes_to_frame_end`]); the port
/// is watched again when the last byte can have arrived, and whatever is there is read at
/// once. A frame cannot arrive sooner than its bytes' line time, so nothing is received later
/// than it could be used.
fn pause_for_frame(
    lp: &mut momac_harness::EventLoop<'_>,
    p: &mut OpenPort,
    link: &Link,
    byte_ns: u64,
) {
    if let Some(bytes) = link.bytes_to_frame_end().filter(|&b| b >= PAUSE_MIN_BYTES) {
        lp.unwatch(p.token);
        p.resume = Some(lp.after(Duration::from_nanos(bytes as u64 * byte_ns)));
    }
}

fn run(opts: ProcessOptions, s: Settings) -> Result<()> {
    let process = Process::start(opts)?;
    let commands = process.subscriber::<ActuatorCommand>()?;
    let telemetry = process.publisher::<RobotTelemetry>()?;
    let stats = process.stats();
    let ack_rtt = stats.histogram("ack_rtt");
    let write_time = stats.histogram("port_write");
    let wire_time = stats.histogram("wire");
    let e2e = stats.histogram("e2e");
    let byte_ns = s.serial.byte_time().as_nanos() as u64;

    let link_config = LinkConfig {
        command_timeout: s.timing.command_timeout,
        handshake_timeout: s.serial.handshake_timeout,
    };
    let mut link = Link::new(link_config, &s.robot, &s.controller);
    let mut backoff = Backoff::new(s.serial.reconnect_min, s.serial.reconnect_max);
    let path = s.serial.port.clone();
    let baud = s.serial.baud;

    let mut lp = process.event_loop();
    let command_token = lp.watch(&commands, None);
    let mut port: Option<OpenPort> = None;
    let mut retry: Option<Token> = None;
    let mut link_timer: Option<(Token, u64)> = None;
    let mut down_since_ns = Some(lp.now_ns());
    let mut buf = [0u8; 512];
    let command_latency = CommandLatency::default();

    info!(
        "bridge: serial {} at {baud} baud, command timeout {:?}",
        path.display(),
        s.timing.command_timeout
    );
    process.ready()?;

    // Opens the port; on failure schedules the next attempt. Logs the first failure of an
    // outage and the recovery, not every attempt.
    let try_open = |lp: &mut momac_harness::EventLoop<'_>,
                    link: &mut Link,
                    backoff: &mut Backoff,
                    retry: &mut Option<Token>,
                    port: &mut Option<OpenPort>,
                    down_since_ns: &mut Option<u64>| {
        match Port::open(&path, baud) {
            Ok(p) => {
                let token = lp.watch_fd(p.raw_fd(), Interest::Readable);
                let attempts = backoff.failures();
                backoff.succeeded();
                let down_ms = down_since_ns
                    .take()
                    .map_or(0, |t| (lp.now_ns() - t) / 1_000_000);
                info!(
                    "bridge: port {} open (after {attempts} failed attempts, {down_ms} ms without it); handshaking",
                    path.display()
                );
                link.port_opened(lp.now_ns());
                // A lone delimiter ends whatever line noise preceded us (docs/protocol.md).
                let mut p = p;
                if let Err(e) = p.write_frame(&[0]) {
                    debug!("bridge: {e}");
                }
                *port = Some(OpenPort {
                    port: p,
                    token,
                    resume: None,
                });
            }
            Err(e) => {
                let wait = backoff.failed();
                if backoff.failures() == 1 {
                    warn!(
                        "bridge: {e}; retrying every ≤ {:?} until it is back",
                        s.serial.reconnect_max
                    );
                } else {
                    debug!("bridge: {e}; next attempt in {wait:?}");
                }
                *retry = Some(lp.after(wait));
            }
        }
    };

    try_open(
        &mut lp,
        &mut link,
        &mut backoff,
        &mut retry,
        &mut port,
        &mut down_since_ns,
    );
    // The handler writes what the link queued (the Hello): run it once right away.
    lp.after(Duration::ZERO);

    let exit = lp.run(|lp, wake| {
        let now = lp.now_ns();
        let mut lost: Option<String> = None;
        let mut on_event = |event: LinkEvent| match event {
            LinkEvent::Telemetry(mut t) => {
                t.command_latency_ns = command_latency.get();
                if let Err(e) = telemetry.publish(&t) {
                    warn!("bridge(robot/telemetry): {e:#}");
                    stats.count_error();
                }
            }
            LinkEvent::Acked {
                kind, round_trip_ns, ..
            } => {
                if kind == FrameKind::Command {
                    ack_rtt.record(round_trip_ns);
                }
            }
            LinkEvent::Up { firmware_id } => info!(
                "bridge: robot up, firmware {:?}, protocol agreed",
                String::from_utf8_lossy(&firmware_id)
            ),
            LinkEvent::VersionRefused { robot_version } => {
                warn!("bridge: the robot speaks protocol version {robot_version}; refusing to drive it");
                stats.count_error();
            }
            LinkEvent::RobotReset => warn!("bridge: the robot restarted; handshaking again"),
            LinkEvent::Nacked { seq, reason } => {
                warn!("bridge: robot refused frame {seq}: {reason:?}");
                stats.count_error();
            }
            LinkEvent::WatchdogStop { silent_ns } => {
                // Control missed its deadline: counted as such in the stats message.
                stats.count_deadline_miss();
                warn!(
                "bridge: no fresh command for {} ms (timeout {:?}): sent Stop (wheels 0, arm holds)",
                silent_ns / 1_000_000,
                s.timing.command_timeout
            );
            }
            LinkEvent::WatchdogCleared => info!("bridge: commands are back; watchdog cleared"),
            LinkEvent::BadFrame(e) => {
                debug!("bridge: skipped a bad frame from the robot: {e}");
                stats.count_error();
            }
        };
        match wake {
            Wake::Message(t) if t == command_token => {
                if let Some(cmd) = commands.latest() {
                    link.command(&cmd, now, &mut on_event);
                }
            }
            Wake::Readable(t) if port.as_ref().is_some_and(|p| p.token == t && p.resume.is_none()) => {
                let p = port.as_mut().expect("checked above");
                loop {
                    match p.port.read_available(&mut buf) {
                        Ok(0) => break,
                        Ok(n) => {
                            link.received(&buf[..n], lp.now_ns(), &mut on_event);
                            if n < buf.len() {
                                break; // drained
                            }
                        }
                        Err(e) => {
                            lost = Some(e.to_string());
                            break;
                        }
                    }
                }
                if lost.is_none() {
                    pause_for_frame(lp, p, &link, byte_ns);
                }
            }
            Wake::Timer(t) if port.as_ref().is_some_and(|p| p.resume == Some(t)) => {
                let p = port.as_mut().expect("checked above");
                p.resume = None;
                p.token = lp.watch_fd(p.port.raw_fd(), Interest::Readable);
            }
            Wake::Hangup(t) if port.as_ref().is_some_and(|p| p.token == t) => {
                lost = Some(format!("{}: hung up", path.display()));
            }
            Wake::Timer(t) if retry == Some(t) => {
                retry = None;
                try_open(lp, &mut link, &mut backoff, &mut retry, &mut port, &mut down_since_ns);
            }
            Wake::Timer(t) if link_timer.is_some_and(|(tok, _)| tok == t) => {
                link_timer = None;
            }
            _ => {}
        }
        link.tick(lp.now_ns(), &mut on_event);

        // Write what the link wants written, stamping each command when its last byte is
        // with the driver.
        if lost.is_none()
            && let Some(p) = port.as_mut()
        {
            while let Some(frame) = link.next_frame() {
                let before = lp.now_ns();
                if let Err(e) = p.port.write_frame(frame.bytes()) {
                    lost = Some(e.to_string());
                    break;
                }
                let done = lp.now_ns();
                write_time.record(done - before);
                wire_time.record(frame.bytes().len() as u64 * byte_ns);
                if let Some(trace) = link.written(frame.seq, done) {
                    if let Some(c) = trace.at(Stage::Control)
                        && let Some(ns) = done.checked_sub(c)
                    {
                        command_latency.record(ns + frame.bytes().len() as u64 * byte_ns);
                    }
                    stats.count_out(1);
                    stats.loop_tick(done);
                    if let Some(ns) = trace.stage_latency_ns(Stage::Bridge) {
                        stats.record_stage_latency_ns(ns);
                    }
                    if let Some(ns) = trace.end_to_end_ns() {
                        e2e.record(ns);
                    }
                }
            }
        }
        if let Some(why) = lost {
            if let Some(p) = port.take() {
                lp.unwatch(p.token);
                if let Some(t) = p.resume {
                    lp.unwatch(t);
                }
            }
            link.port_lost();
            stats.count_error();
            down_since_ns = Some(lp.now_ns());
            let wait = backoff.failed();
            warn!("bridge: lost the port ({why}); the robot's own watchdog stops it; reopening with backoff");
            if let Some(t) = retry.take() {
                lp.unwatch(t);
            }
            retry = Some(lp.after(wait));
        }
        // One timer for the link's next deadline (handshake retry, watchdog).
        match link.next_deadline_ns() {
            Some(due) if link_timer.is_none_or(|(_, d)| d != due) => {
                if let Some((t, _)) = link_timer.take() {
                    lp.unwatch(t);
                }
                let delay = Duration::from_nanos(due.saturating_sub(lp.now_ns()));
                link_timer = Some((lp.after(delay), due));
            }
            None => {
                if let Some((t, _)) = link_timer.take() {
                    lp.unwatch(t);
                }
            }
            _ => {}
        }
        Ok(())
    });
    let exit = exit.context("bridge: event loop")?;
    let c = link.counters();
    let d = link.decode_counts();
    info!(
        "bridge: stopping ({exit:?}): {} commands sent, {} dropped while down, {} acked, {} watchdog stops, {} bad frames",
        c.commands_sent,
        c.commands_dropped,
        c.acked,
        c.watchdog_stops,
        d.bad_frames(),
    );
    for (what, h) in [
        ("command → ack round trip", &ack_rtt),
        ("command frame on the wire", &wire_time),
        ("port write", &write_time),
        ("capture → on the wire (e2e)", &e2e),
    ] {
        info!("bridge: {what}: {}", summary_ms(&h.whole_run()));
    }
    drop(lp);
    process.shutdown();
    Ok(())
}

/// `n, p50 …, p99 …, max … ms` of a whole-run histogram.
fn summary_ms(s: &momac_types::msg::LatencySummary) -> String {
    if s.count == 0 {
        return "no samples".into();
    }
    let ms = |ns: u64| ns as f64 / 1e6;
    format!(
        "n {}, p50 {:.2} ms, p99 {:.2} ms, p99.9 {:.2} ms, max {:.2} ms",
        s.count,
        ms(s.p50_ns),
        ms(s.p99_ns),
        ms(s.p999_ns),
        ms(s.max_ns)
    )
}
