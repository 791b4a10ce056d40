//! `bridge`: the only process that touches the robot. Subscribes to `control/command`, writes
//! each command to the serial line as soon as it arrives, publishes `robot/telemetry` from what
//! the robot reports, stops the robot when control goes quiet, obeys the operator's Stop and
//! Resume (`operator/request`; the hold kept in the session folder outlives a restart), and
//! survives the port vanishing.
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM), 2 bad configuration or arguments, 1 runtime failure.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use momac_bridge::connection::{Connection, ConnectionEvent, PortAction};
use momac_bridge::end_to_end::EndToEnd;
use momac_bridge::hold::{HoldFile, OperatorEvent};
use momac_bridge::link::{FrameKind, LinkEvent};
use momac_bridge::port::Port;
use momac_harness::{
    ConfigArgs, Deadline, EventLoop, Interest, NamedHistogram, Process, ProcessOptions, SerialArgs,
    Stats, Token, Wake,
};
use momac_types::config::{self, ConfigError};
use momac_types::display::{latency_summary_ms, ns_ms_or_secs};
use momac_types::msg::{
    ActuatorCommand, E2E_PER_COMMAND, E2E_PER_FRAME, OperatorRequest, RobotTelemetry, Stage,
};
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
    momac_harness::exit_code_for(opts, load(&args), run)
}

fn run(opts: ProcessOptions, s: Settings) -> Result<()> {
    let hold_file = opts.session.as_deref().map(HoldFile::in_session);
    let process = Process::start(opts)?;
    let commands = process.subscriber::<ActuatorCommand>()?;
    let requests = process.subscriber::<OperatorRequest>()?;
    let telemetry = process.publisher::<RobotTelemetry>()?;
    let stats = process.stats();
    let mut figures = Figures::new(stats);
    let mut lp = process.event_loop();
    let command_token = lp.watch(&commands, None);
    let request_token = lp.watch(&requests, None);
    let mut conn = Connection::new(
        &s.serial,
        s.timing.command_timeout(),
        &s.robot,
        &s.controller,
        lp.now_ns(),
    );
    match &hold_file {
        Some(file) => {
            let restored = file.restore();
            if let Some(e) = restored.problem {
                stats.count_error();
                warn!("bridge: {e}; holding the robot stopped until a Resume");
            }
            conn.restore_operator(restored.last, lp.now_ns());
        }
        None => info!(
            "bridge: no session folder (--session): an operator's hold lasts as long as this bridge"
        ),
    }
    // A request sent while no bridge ran (history) waits in the queue without a wake.
    requests.drain(|r| conn.operator_request(r, lp.now_ns()));
    let mut serial = Serial::new(s.serial.port.clone(), s.serial.baud);
    // The first open attempt is due now: the first wake makes it.
    let mut timer = Deadline::default();
    timer.set(&mut lp, conn.next_deadline_ns());

    info!(
        "bridge: serial {} at {} baud, command timeout {:?}",
        serial.path.display(),
        serial.baud,
        s.timing.command_timeout()
    );
    process.ready()?;

    let exit = lp.run(|lp, wake| {
        let now = lp.now_ns();
        match wake {
            Wake::Message(t) if t == command_token => {
                if let Some(cmd) = commands.latest() {
                    conn.command(&cmd, now);
                }
            }
            Wake::Message(t) if t == request_token => {
                requests.drain(|r| conn.operator_request(r, now));
            }
            Wake::Readable(t) if serial.watches(t) => serial.read(&mut conn, lp),
            Wake::Hangup(t) if serial.watches(t) => {
                conn.port_lost(format_args!("{}: hung up", serial.path.display()), now);
            }
            Wake::Timer(t) if timer.is(t) => timer.fired(),
            _ => {}
        }
        conn.tick(lp.now_ns());
        serial.carry_out(&mut conn, lp);
        serial.write(&mut conn, lp, &mut figures);
        serial.carry_out(&mut conn, lp);
        // After the writes: the operator's Stop is on its way before its file is written.
        while let Some(event) = conn.poll_event() {
            report(
                event,
                &telemetry,
                &figures,
                s.timing.command_timeout(),
                &s.serial,
                hold_file.as_ref(),
                now,
            );
        }
        timer.set(lp, conn.next_deadline_ns());
        Ok(())
    });
    let exit = exit.context("bridge: event loop")?;
    let c = conn.counters();
    info!(
        "bridge: stopping ({exit:?}): {} commands sent, {} dropped while down, {} ignored while held by the operator, {} acked, {} watchdog stops, {} bad frames",
        c.commands_sent,
        c.commands_dropped,
        c.commands_held,
        c.acked,
        c.watchdog_stops,
        conn.link().decode_counts().bad_frames(),
    );
    for (what, h) in [
        ("command → ack round trip", &figures.ack_rtt),
        ("command frame on the wire", &figures.wire_time),
        ("port write", &figures.write_time),
        (E2E_PER_COMMAND.label, &figures.e2e_per_command),
        (E2E_PER_FRAME.label, &figures.e2e_per_frame),
    ] {
        info!("bridge: {what}: {}", latency_summary_ms(&h.whole_run()));
    }
    drop(lp);
    process.shutdown();
    Ok(())
}

/// The bridge's stats and its histograms.
struct Figures<'a> {
    stats: &'a Stats,
    ack_rtt: NamedHistogram,
    write_time: NamedHistogram,
    wire_time: NamedHistogram,
    e2e_per_command: NamedHistogram,
    e2e_per_frame: NamedHistogram,
    /// Which commands are their frame's first.
    e2e: EndToEnd,
}

impl<'a> Figures<'a> {
    fn new(stats: &'a Stats) -> Self {
        Self {
            stats,
            ack_rtt: stats.histogram("ack_rtt"),
            write_time: stats.histogram("port_write"),
            wire_time: stats.histogram("wire"),
            e2e_per_command: stats.histogram(E2E_PER_COMMAND.histogram),
            e2e_per_frame: stats.histogram(E2E_PER_FRAME.histogram),
            e2e: EndToEnd::default(),
        }
    }
}

/// The port as the event loop sees it: the device and its readability watch.
struct Serial {
    path: PathBuf,
    baud: u32,
    port: Option<Port>,
    token: Option<Token>,
    buf: [u8; 512],
}

impl Serial {
    fn new(path: PathBuf, baud: u32) -> Self {
        Self {
            path,
            baud,
            port: None,
            token: None,
            buf: [0; 512],
        }
    }

    fn watches(&self, token: Token) -> bool {
        self.token == Some(token)
    }

    /// Carries out what the connection asks of the port.
    fn carry_out(&mut self, conn: &mut Connection, lp: &mut EventLoop<'_>) {
        while let Some(action) = conn.poll_action() {
            match action {
                PortAction::Open => match Port::open(&self.path, self.baud) {
                    Ok(mut port) => {
                        if let Err(e) = port.write_frame(&[0]) {
                            debug!("bridge: {e}");
                        }
                        self.port = Some(port);
                        conn.opened(lp.now_ns());
                    }
                    Err(e) => conn.open_failed(e, lp.now_ns()),
                },
                PortAction::Watch => {
                    if let Some(port) = &self.port {
                        self.token = Some(lp.watch_fd(port.raw_fd(), Interest::Readable));
                    }
                }
                PortAction::Unwatch => {
                    if let Some(t) = self.token.take() {
                        lp.unwatch(t);
                    }
                }
                PortAction::Close => {
                    if let Some(t) = self.token.take() {
                        lp.unwatch(t);
                    }
                    self.port = None;
                }
            }
        }
    }

    /// Reads everything the driver holds.
    fn read(&mut self, conn: &mut Connection, lp: &EventLoop<'_>) {
        let Some(port) = self.port.as_mut() else {
            return;
        };
        loop {
            match port.read_available(&mut self.buf) {
                Ok(0) => break,
                Ok(n) => {
                    conn.received(&self.buf[..n], lp.now_ns());
                    if n < self.buf.len() {
                        break; // drained
                    }
                }
                Err(e) => {
                    conn.port_lost(e, lp.now_ns());
                    break;
                }
            }
        }
    }

    /// Writes what the link wants written, stamping each command when its last byte is with
    /// the driver.
    fn write(&mut self, conn: &mut Connection, lp: &EventLoop<'_>, f: &mut Figures<'_>) {
        let Some(port) = self.port.as_mut() else {
            return;
        };
        while let Some(frame) = conn.next_frame() {
            let before = lp.now_ns();
            if let Err(e) = port.write_frame(frame.bytes()) {
                conn.port_lost(e, lp.now_ns());
                break;
            }
            let done = lp.now_ns();
            f.write_time.record(done - before);
            f.wire_time.record(conn.wire_ns(&frame));
            if let Some(trace) = conn.written(&frame, done) {
                f.stats.count_out(1);
                f.stats.loop_tick(done);
                if let Some(ns) = trace.stage_latency_ns(Stage::Bridge) {
                    f.stats.record_stage_latency_ns(ns);
                }
                if let Some(e2e) = f.e2e.written(&trace) {
                    f.e2e_per_command.record(e2e.per_command_ns);
                    if let Some(ns) = e2e.per_frame_ns {
                        f.e2e_per_frame.record(ns);
                    }
                }
            }
        }
    }
}

/// Logs, counts, publishes or persists what the connection reports.
fn report(
    event: ConnectionEvent,
    telemetry: &momac_harness::Pub<RobotTelemetry>,
    f: &Figures<'_>,
    command_timeout: Duration,
    serial: &config::SerialConfig,
    hold_file: Option<&HoldFile>,
    now_ns: u64,
) {
    let stats = f.stats;
    match event {
        ConnectionEvent::Operator(e) => {
            if let (Some(file), Some(obeyed)) = (hold_file, e.to_persist())
                && let Err(e) = file.save(obeyed)
            {
                stats.count_error();
                warn!("bridge: {e}; a restarted bridge would not know it");
            }
            report_operator(e, now_ns, hold_file);
        }
        ConnectionEvent::Opened {
            failed_attempts,
            down_ms,
        } => info!(
            "bridge: port {} open (after {failed_attempts} failed attempts, {down_ms} ms without it); handshaking",
            serial.port.display()
        ),
        ConnectionEvent::OpenFailed {
            error,
            retry_in,
            first,
        } => {
            if first {
                warn!(
                    "bridge: {error}; retrying every ≤ {:?} until it is back",
                    serial.reconnect_max
                );
            } else {
                debug!("bridge: {error}; next attempt in {retry_in:?}");
            }
        }
        ConnectionEvent::Lost { why, .. } => {
            stats.count_error();
            warn!(
                "bridge: lost the port ({why}); the robot's own watchdog stops it; reopening with backoff"
            );
        }
        ConnectionEvent::Link(LinkEvent::Telemetry(t)) => {
            if let Err(e) = telemetry.publish(&t) {
                warn!("bridge(robot/telemetry): {e:#}");
                stats.count_error();
            }
        }
        ConnectionEvent::Link(LinkEvent::Acked {
            kind,
            round_trip_ns,
            ..
        }) => {
            if kind == FrameKind::Command {
                f.ack_rtt.record(round_trip_ns);
            }
        }
        ConnectionEvent::Link(LinkEvent::Up { firmware_id }) => info!(
            "bridge: robot up, firmware {:?}, protocol agreed",
            String::from_utf8_lossy(&firmware_id)
        ),
        ConnectionEvent::Link(LinkEvent::VersionRefused { robot_version }) => {
            warn!(
                "bridge: the robot speaks protocol version {robot_version}; refusing to drive it"
            );
            stats.count_error();
        }
        ConnectionEvent::Link(LinkEvent::RobotReset) => {
            warn!("bridge: the robot restarted; handshaking again")
        }
        ConnectionEvent::Link(LinkEvent::Nacked { seq, reason }) => {
            warn!("bridge: robot refused frame {seq}: {reason:?}");
            stats.count_error();
        }
        ConnectionEvent::Link(LinkEvent::WatchdogStop { silent_ns }) => {
            // Control missed its deadline: counted as such in the stats message.
            stats.count_deadline_miss();
            warn!(
                "bridge: no fresh command for {} ms (timeout {command_timeout:?}): sent Stop (wheels 0, arm holds)",
                silent_ns / 1_000_000,
            );
        }
        ConnectionEvent::Link(LinkEvent::WatchdogCleared) => {
            info!("bridge: commands are back; watchdog cleared")
        }
        ConnectionEvent::Link(LinkEvent::CommandsIgnored) => {
            info!(
                "bridge: held by the operator: control's commands are ignored (counted) until a Resume"
            )
        }
        ConnectionEvent::Link(LinkEvent::BadFrame(e)) => {
            debug!("bridge: skipped a bad frame from the robot: {e}");
            stats.count_error();
        }
    }
}

/// Logs what an operator request decided.
fn report_operator(event: OperatorEvent, now_ns: u64, hold_file: Option<&HoldFile>) {
    let ago = |stamp_ns: u64| ns_ms_or_secs(now_ns.saturating_sub(stamp_ns));
    match event {
        OperatorEvent::Held {
            by,
            restored: false,
        } => {
            warn!("bridge: operator {by}: robot stopped; control's commands ignored until a Resume")
        }
        OperatorEvent::Held { by, restored: true } => warn!(
            "bridge: the operator's hold is in force ({}: {by}, asked {} ago): the robot stays stopped until a Resume",
            hold_file.map_or_else(Default::default, |f| f.path().display().to_string()),
            ago(by.stamp_ns),
        ),
        OperatorEvent::Released {
            by,
            held_ns,
            commands_ignored,
        } => info!(
            "bridge: operator {by}: released after {} held ({commands_ignored} commands ignored); control drives again",
            ns_ms_or_secs(held_ns),
        ),
        OperatorEvent::Repeated(by) => debug!("bridge: operator {by}: already in force"),
        OperatorEvent::Stale {
            request_id,
            in_force,
            ..
        } => debug!("bridge: operator request {request_id} is not newer than {in_force}: ignored"),
        OperatorEvent::UnknownAction {
            code,
            request_id,
            source,
        } => warn!(
            "bridge: operator request {request_id} (source code {source}) has action code {code}, which this build does not know: ignored"
        ),
    }
}
