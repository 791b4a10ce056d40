//! The serial connection's life around the [`Link`]: the port opening, failing to open,
//! vanishing and being reopened with [`Backoff`]; its read watch paused while a frame is
//! crossing the line; the link's own timers; the operator's hold ([`OperatorHold`]) carried
//! out on the link; and the command latency the bridge reports.
//!
//! Sans-IO like [`crate::link`]: the caller (the `bridge` process) tells a [`Connection`] what
//! happened — the port opened or would not, bytes were read, a frame was written, the port
//! failed, time passed, a command or an operator request arrived — and carries out what it asks for: the
//! [`PortAction`]s ([`Connection::poll_action`]), the frames to write
//! ([`Connection::next_frame`]) and one timer at [`Connection::next_deadline_ns`]. What it
//! should log, count or publish comes out as [`ConnectionEvent`]s. No port, no clock, no
//! shared memory: every rule is tested by feeding it events.

use std::collections::VecDeque;
use std::time::Duration;

use momac_types::config::{ControllerConfig, RobotConfig, SerialConfig};
use momac_types::msg::{ActuatorCommand, OperatorRequest, Stage, Trace};

use crate::backoff::Backoff;
use crate::hold::{Obeyed, OperatorEvent, OperatorHold};
use crate::link::{Link, LinkConfig, LinkCounters, LinkEvent, OutFrame};

/// A frame in progress needs at least this many more bytes for the bridge to stop watching
/// the port until they can have arrived (4 bytes: ~1 ms at 38400 baud); fewer, and it simply
/// waits for the next readable wake.
pub const PAUSE_MIN_BYTES: usize = 4;

/// Something the caller must do to the port.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PortAction {
    /// Try to open the port now; answer with [`Connection::opened`] or
    /// [`Connection::open_failed`]. Right after opening, write a lone frame delimiter (one
    /// `0x00` byte, errors ignored): it ends whatever line noise preceded us
    /// (`docs/protocol.md`).
    Open,
    /// Watch the open port for readability (it just opened, or a pause ended).
    Watch,
    /// Stop watching the port: a frame is crossing the line and cannot have arrived yet.
    Unwatch,
    /// The port is lost: stop watching it and close it.
    Close,
}

/// What the caller should log, count or publish.
#[derive(Debug, Clone, PartialEq)]
pub enum ConnectionEvent {
    /// Something the link reported ([`LinkEvent::Telemetry`] carries the command latency).
    Link(LinkEvent),
    /// What an operator request decided (already carried out on the link); write
    /// [`OperatorEvent::to_persist`] to the hold file.
    Operator(OperatorEvent),
    /// The port opened; the link is handshaking.
    Opened {
        /// Failed attempts before this one.
        failed_attempts: u32,
        /// How long the bridge was without the port, ms.
        down_ms: u64,
    },
    /// Opening failed; the next attempt is in `retry_in`.
    OpenFailed {
        /// What the OS said.
        error: String,
        /// Until the next attempt.
        retry_in: Duration,
        /// Whether this is the first report of the outage (worth a warning; later attempts are
        /// detail). A lost port reports itself with [`ConnectionEvent::Lost`], so the
        /// attempts after it are not first.
        first: bool,
    },
    /// The port failed while in use (read or write error, hang-up): closed, reopened after
    /// `retry_in`. The robot's own watchdog stops it meanwhile.
    Lost {
        /// What failed.
        why: String,
        /// Until the first reopen attempt.
        retry_in: Duration,
    },
}

/// Control stamp → the command's last byte across the wire, smoothed over recent commands
/// (an exponential average with weight 1/8): what `control` adds to `now` to predict the target
/// to the instant its command acts (`RobotTelemetry::command_latency_ns`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CommandLatency(u64);

impl CommandLatency {
    /// One command's latency, ns.
    pub fn record(&mut self, ns: u64) {
        let avg = self.0;
        self.0 = if avg == 0 { ns } else { avg - avg / 8 + ns / 8 };
    }

    /// The smoothed latency, ns (0 before the first command).
    pub fn get(&self) -> u64 {
        self.0
    }
}

/// Where the port stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PortState {
    /// No port since `down_since_ns`; the next open attempt at `retry_ns` (`None` while the
    /// caller is opening it).
    Closed {
        down_since_ns: u64,
        retry_ns: Option<u64>,
    },
    /// Open; not watched until `resume_ns` while a frame crosses the line.
    Open { resume_ns: Option<u64> },
}

/// The serial connection: the [`Link`] and the life of the port under it.
pub struct Connection {
    link: Link,
    operator: OperatorHold,
    backoff: Backoff,
    byte_ns: u64,
    port: PortState,
    /// Bytes were read since the last [`Connection::tick`]: decide whether to pause.
    read_since_tick: bool,
    latency: CommandLatency,
    actions: VecDeque<PortAction>,
    events: VecDeque<ConnectionEvent>,
}

impl Connection {
    /// A connection with no port yet; its first open attempt is due at `now_ns`.
    pub fn new(
        serial: &SerialConfig,
        command_timeout: Duration,
        robot: &RobotConfig,
        controller: &ControllerConfig,
        now_ns: u64,
    ) -> Self {
        let config = LinkConfig {
            command_timeout,
            handshake_timeout: serial.handshake_timeout,
        };
        Self {
            link: Link::new(config, robot, controller),
            operator: OperatorHold::default(),
            backoff: Backoff::new(serial.reconnect_min, serial.reconnect_max),
            byte_ns: serial.byte_time().as_nanos() as u64,
            port: PortState::Closed {
                down_since_ns: now_ns,
                retry_ns: Some(now_ns),
            },
            read_since_tick: false,
            latency: CommandLatency::default(),
            actions: VecDeque::with_capacity(4),
            events: VecDeque::with_capacity(16),
        }
    }

    /// The link (its state, counters, decode counts).
    pub fn link(&self) -> &Link {
        &self.link
    }

    /// The operator's decisions so far (the hold in force).
    pub fn operator(&self) -> &OperatorHold {
        &self.operator
    }

    /// Starts from the operator request a previous bridge obeyed (the hold file), before
    /// anything else happens: a Stop holds the robot from its first session on.
    pub fn restore_operator(&mut self, last: Option<Obeyed>, now_ns: u64) {
        self.operator = OperatorHold::new(last);
        if let Some(&by) = self.operator.held_by() {
            self.link.hold(now_ns);
            self.events
                .push_back(ConnectionEvent::Operator(OperatorEvent::Held {
                    by,
                    restored: true,
                }));
        }
    }

    /// An operator request arrived at `now_ns`: a Stop holds the robot (its Stop frame is the
    /// next frame written), a Resume releases it.
    pub fn operator_request(&mut self, req: &OperatorRequest, now_ns: u64) {
        let mut event = self.operator.request(req, now_ns);
        match &mut event {
            OperatorEvent::Held { .. } => self.link.hold(now_ns),
            OperatorEvent::Released {
                commands_ignored, ..
            } => *commands_ignored = self.link.release(),
            _ => {}
        }
        self.events.push_back(ConnectionEvent::Operator(event));
    }

    /// The link's counters.
    pub fn counters(&self) -> LinkCounters {
        self.link.counters()
    }

    /// Whether the port is open.
    pub fn is_open(&self) -> bool {
        matches!(self.port, PortState::Open { .. })
    }

    /// Whether the caller should be watching the port for readability now.
    pub fn is_watching(&self) -> bool {
        self.port == PortState::Open { resume_ns: None }
    }

    /// The smoothed command latency.
    pub fn command_latency(&self) -> CommandLatency {
        self.latency
    }

    /// The next thing to do to the port.
    pub fn poll_action(&mut self) -> Option<PortAction> {
        self.actions.pop_front()
    }

    /// The next thing to log, count or publish.
    pub fn poll_event(&mut self) -> Option<ConnectionEvent> {
        self.events.pop_front()
    }

    /// The port opened at `now_ns` (after [`PortAction::Open`]): handshake.
    pub fn opened(&mut self, now_ns: u64) {
        let down_since_ns = match self.port {
            PortState::Closed { down_since_ns, .. } => down_since_ns,
            PortState::Open { .. } => return,
        };
        let failed_attempts = self.backoff.failures();
        self.backoff.succeeded();
        self.events.push_back(ConnectionEvent::Opened {
            failed_attempts,
            down_ms: now_ns.saturating_sub(down_since_ns) / 1_000_000,
        });
        self.port = PortState::Open { resume_ns: None };
        self.link.port_opened(now_ns);
        self.actions.push_back(PortAction::Watch);
    }

    /// Opening the port failed at `now_ns`: try again after the backoff.
    pub fn open_failed(&mut self, error: impl std::fmt::Display, now_ns: u64) {
        let PortState::Closed { down_since_ns, .. } = self.port else {
            return;
        };
        let retry_in = self.backoff.failed();
        self.events.push_back(ConnectionEvent::OpenFailed {
            error: error.to_string(),
            retry_in,
            first: self.backoff.failures() == 1,
        });
        self.port = PortState::Closed {
            down_since_ns,
            retry_ns: Some(now_ns + retry_in.as_nanos() as u64),
        };
    }

    /// The port failed at `now_ns` (a read or write error, a hang-up): close it, reopen it
    /// after the backoff. Ignored when no port is open.
    pub fn port_lost(&mut self, why: impl std::fmt::Display, now_ns: u64) {
        if !self.is_open() {
            return;
        }
        self.link.port_lost();
        let retry_in = self.backoff.failed();
        self.port = PortState::Closed {
            down_since_ns: now_ns,
            retry_ns: Some(now_ns + retry_in.as_nanos() as u64),
        };
        self.read_since_tick = false;
        self.actions.push_back(PortAction::Close);
        self.events.push_back(ConnectionEvent::Lost {
            why: why.to_string(),
            retry_in,
        });
    }

    /// A command from control arrived at `now_ns`.
    pub fn command(&mut self, cmd: &ActuatorCommand, now_ns: u64) {
        let events = &mut self.events;
        self.link.command(cmd, now_ns, &mut |e| {
            events.push_back(ConnectionEvent::Link(e))
        });
    }

    /// Bytes read from the port at `now_ns`. Read until the driver's queue is drained, then
    /// [`Connection::tick`]: it decides whether to pause the watch for the rest of a frame.
    pub fn received(&mut self, bytes: &[u8], now_ns: u64) {
        if !self.is_open() {
            return;
        }
        self.read_since_tick = true;
        let latency = self.latency.get();
        let events = &mut self.events;
        self.link.received(bytes, now_ns, &mut |e| {
            events.push_back(ConnectionEvent::Link(match e {
                LinkEvent::Telemetry(mut t) => {
                    t.command_latency_ns = latency;
                    LinkEvent::Telemetry(t)
                }
                e => e,
            }))
        });
    }

    /// Time passed (call after every wake, with the wake's inputs fed): a due reopen attempt,
    /// the end of a pause, the pause after a read, the link's handshake retries and watchdog.
    pub fn tick(&mut self, now_ns: u64) {
        match &mut self.port {
            PortState::Closed { retry_ns, .. } if retry_ns.is_some_and(|t| t <= now_ns) => {
                *retry_ns = None;
                self.actions.push_back(PortAction::Open);
            }
            PortState::Open { resume_ns } if resume_ns.is_some_and(|t| t <= now_ns) => {
                *resume_ns = None;
                self.actions.push_back(PortAction::Watch);
            }
            _ => {}
        }
        if std::mem::take(&mut self.read_since_tick) {
            self.pause_for_frame(now_ns);
        }
        let events = &mut self.events;
        self.link
            .tick(now_ns, &mut |e| events.push_back(ConnectionEvent::Link(e)));
    }

    /// Sleeps through the rest of a frame in progress: the line brings a byte every 260 µs and
    /// a pty or USB adapter hands them over in small chunks, so watching the port would wake
    /// the bridge for every few bytes of each 53-byte telemetry frame. The kind byte gives the
    /// frame's length ([`Link::bytes_to_frame_end`]); the port is watched again when the last
    /// byte can have arrived, and whatever is there is read at once. A frame cannot arrive
    /// sooner than its bytes' line time, so nothing is received later than it could be used.
    fn pause_for_frame(&mut self, now_ns: u64) {
        if !self.is_watching() {
            return;
        }
        if let Some(bytes) = self
            .link
            .bytes_to_frame_end()
            .filter(|&b| b >= PAUSE_MIN_BYTES)
        {
            self.port = PortState::Open {
                resume_ns: Some(now_ns + bytes as u64 * self.byte_ns),
            };
            self.actions.push_back(PortAction::Unwatch);
        }
    }

    /// The next frame to write (none while the port is closed). After writing it, call
    /// [`Connection::written`], or [`Connection::port_lost`] if the write failed.
    pub fn next_frame(&mut self) -> Option<OutFrame> {
        if !self.is_open() {
            return None;
        }
        self.link.next_frame()
    }

    /// How long `frame` takes on the wire at the line's rate, ns.
    pub fn wire_ns(&self, frame: &OutFrame) -> u64 {
        frame.bytes().len() as u64 * self.byte_ns
    }

    /// `frame`'s last byte was handed to the port at `done_ns`. Returns the trace of the
    /// command it carried, stamped [`Stage::Bridge`] (`None` for other frames); a command with
    /// a control stamp updates the command latency (to its last byte across the wire).
    pub fn written(&mut self, frame: &OutFrame, done_ns: u64) -> Option<Trace> {
        let trace = self.link.written(frame.seq, done_ns)?;
        if let Some(c) = trace.at(Stage::Control)
            && let Some(ns) = done_ns.checked_sub(c)
        {
            self.latency.record(ns + self.wire_ns(frame));
        }
        Some(trace)
    }

    /// When [`Connection::tick`] next has something to do, monotonic ns: the next open attempt,
    /// the end of a pause, the link's next deadline — whichever is first (`None`: nothing
    /// until something happens).
    pub fn next_deadline_ns(&self) -> Option<u64> {
        let port = match self.port {
            PortState::Closed { retry_ns, .. } => retry_ns,
            PortState::Open { resume_ns } => resume_ns,
        };
        match (port, self.link.next_deadline_ns()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }
}
