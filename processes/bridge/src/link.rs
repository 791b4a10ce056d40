//! The PC end of the serial protocol, without the port: handshake, sequence numbers, the
//! acknowledgement bookkeeping that makes the command → ack round trip measurable, the law
//! set-up, the watchdog that stops the robot when control goes quiet, and the operator's hold
//! (Stop now, control ignored until released).
//!
//! Sans-IO (like quinn-proto): the caller feeds it what happened — a command from control,
//! bytes from the port, the port opening or vanishing, the time — and drains the frames it
//! wants written ([`Link::next_frame`]) and the events it reports ([`LinkEvent`]). So every
//! rule here is unit-tested without a serial port, a pty or shared memory.

use std::collections::VecDeque;
use std::time::Duration;

use momac_protocol::{
    DecodeError, Decoder, FromRobot, MAX_FRAME_BYTES, NackReason, PROTOCOL_VERSION, Packet,
    ToRobot, encode,
};
use momac_types::config::{ControllerConfig, RobotConfig};
use momac_types::msg::command::flags;
use momac_types::msg::{ActuatorCommand, JointLaw, RobotTelemetry, Stage, Trace};

use crate::convert::{Units, law_configs, telemetry};

/// Frames kept awaiting their Ack: at 50 Hz commands and a ≈ 10 ms round trip a handful are in
/// flight; older ones are forgotten (counted as unacknowledged).
const IN_FLIGHT: usize = 32;

/// Timing rules of the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkConfig {
    /// No fresh command for this long → Stop (timing.toml `command_timeout`).
    pub command_timeout: Duration,
    /// Hello unanswered this long → ask again (serial.toml `handshake_timeout`).
    pub handshake_timeout: Duration,
}

/// Where the link stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkState {
    /// No port.
    Down,
    /// Port open, Hello sent at `hello_sent_ns`, no answer yet.
    Handshaking {
        /// When the last Hello was queued, monotonic ns.
        hello_sent_ns: u64,
    },
    /// The robot agreed on the protocol version: commands flow.
    Up,
}

/// What a frame carries, for the caller's figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    /// Hello (handshake).
    Hello,
    /// A node's law and gains.
    SetLaw,
    /// An actuator command from control.
    Command,
    /// A Stop (from control, the watchdog or the operator's hold).
    Stop,
    /// A ping.
    Ping,
}

/// One encoded frame to write to the port.
#[derive(Clone)]
pub struct OutFrame {
    bytes: [u8; MAX_FRAME_BYTES],
    len: usize,
    /// Its sequence number.
    pub seq: u16,
    /// What it carries.
    pub kind: FrameKind,
}

impl OutFrame {
    /// The bytes to hand to the port, delimiters included.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }
}

impl std::fmt::Debug for OutFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OutFrame")
            .field("seq", &self.seq)
            .field("kind", &self.kind)
            .field("len", &self.len)
            .finish()
    }
}

/// Something the caller should know, log or publish.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkEvent {
    /// The robot agreed on the protocol version.
    Up {
        /// The firmware's identification string.
        firmware_id: [u8; 8],
    },
    /// The robot refused the version (it speaks `robot_version`): the link stays down.
    VersionRefused {
        /// The robot's protocol version.
        robot_version: u8,
    },
    /// The robot restarted (its clock went back, or it no longer knows the handshake): the link
    /// handshakes again.
    RobotReset,
    /// A telemetry frame, as the message `bridge` publishes.
    Telemetry(RobotTelemetry),
    /// A frame was acknowledged.
    Acked {
        /// Its sequence number.
        seq: u16,
        /// What it carried.
        kind: FrameKind,
        /// From its last byte handed to the port to the Ack decoded, ns.
        round_trip_ns: u64,
    },
    /// The robot refused a frame.
    Nacked {
        /// Its sequence number.
        seq: u16,
        /// Why.
        reason: NackReason,
    },
    /// Control went quiet: the watchdog sent Stop (once per silence; logged and counted).
    WatchdogStop {
        /// How long since the last fresh command (or since the link came up), ns.
        silent_ns: u64,
    },
    /// Control is back after a watchdog Stop.
    WatchdogCleared,
    /// The operator holds the robot and control sent a command: ignored (and counted), as
    /// every command until the Resume; reported once per hold.
    CommandsIgnored,
    /// A frame from the robot did not decode (line noise, a truncated frame): skipped and
    /// counted; the decoder resynchronises on the next delimiter.
    BadFrame(DecodeError),
}

/// Counters of the link, for the stats message and the log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Commands from control turned into frames.
    pub commands_sent: u64,
    /// Commands from control dropped because the link was not up.
    pub commands_dropped: u64,
    /// Stops the watchdog sent (each resend counted).
    pub watchdog_stops: u64,
    /// Commands from control ignored because the operator held the robot.
    pub commands_held: u64,
    /// Stops sent while the operator held the robot (each resend counted).
    pub hold_stops: u64,
    /// Frames the robot acknowledged.
    pub acked: u64,
    /// Frames the robot refused.
    pub nacked: u64,
    /// Hellos sent.
    pub hellos: u64,
    /// Robot resets noticed.
    pub robot_resets: u64,
}

/// The operator's hold in force on the link.
#[derive(Debug, Clone, Copy, Default)]
struct Hold {
    /// When its Stop was last sent (`None`: not yet on this port's session).
    stop_sent_ns: Option<u64>,
    /// Control's commands ignored since it began.
    commands_ignored: u64,
}

#[derive(Debug, Clone, Copy)]
struct InFlight {
    seq: u16,
    kind: FrameKind,
    /// When its last byte was handed to the port; 0 until [`Link::written`].
    written_ns: u64,
    trace: Trace,
}

/// The PC end of the protocol.
pub struct Link {
    config: LinkConfig,
    units: Units,
    controller: ControllerConfig,
    state: LinkState,
    next_seq: u16,
    decoder: Decoder<FromRobot>,
    out: VecDeque<OutFrame>,
    in_flight: VecDeque<InFlight>,
    /// The links' law in force on the robot (after the last SetLaw acked or sent).
    law: JointLaw,
    /// Last command from control: its sequence and arrival.
    last_command: Option<(u32, u64)>,
    /// Since when the link has been up (the watchdog's reference before any command).
    up_since_ns: u64,
    /// The watchdog's Stop is in force; when it was last sent.
    watchdog_stop_ns: Option<u64>,
    /// The operator holds the robot ([`Link::hold`]).
    hold: Option<Hold>,
    acked_trace: Trace,
    last_firmware_us: Option<u32>,
    firmware_epoch_us: u64,
    counters: LinkCounters,
}

impl Link {
    /// A link with nothing open yet.
    pub fn new(config: LinkConfig, robot: &RobotConfig, controller: &ControllerConfig) -> Self {
        Self {
            config,
            units: Units::new(robot),
            controller: controller.clone(),
            state: LinkState::Down,
            next_seq: 1,
            decoder: Decoder::new(),
            out: VecDeque::with_capacity(16),
            in_flight: VecDeque::with_capacity(IN_FLIGHT),
            law: controller.joints.law,
            last_command: None,
            up_since_ns: 0,
            watchdog_stop_ns: None,
            hold: None,
            acked_trace: Trace::default(),
            last_firmware_us: None,
            firmware_epoch_us: 0,
            counters: LinkCounters::default(),
        }
    }

    /// Where the link stands.
    pub fn state(&self) -> LinkState {
        self.state
    }

    /// Counters since start.
    pub fn counters(&self) -> LinkCounters {
        self.counters
    }

    /// The decoder's counts of bad frames (garbage on the line).
    pub fn decode_counts(&self) -> momac_protocol::DecodeCounts {
        self.decoder.counts()
    }

    /// Whether the watchdog's Stop is in force.
    pub fn watchdog_stopped(&self) -> bool {
        self.watchdog_stop_ns.is_some()
    }

    /// Whether the operator holds the robot.
    pub fn is_held(&self) -> bool {
        self.hold.is_some()
    }

    /// The operator holds the robot from `now_ns`: its Stop goes out at once (first in line:
    /// commands not yet written are dropped) — or right after the handshake when the link is
    /// not up — and again every `command_timeout` while held, which keeps the wheels stopped
    /// and the firmware's own watchdog fed. Control's commands are ignored until
    /// [`Link::release`]; the bridge's watchdog rests meanwhile (the hold's Stops do its work).
    /// Holding again while held changes nothing.
    pub fn hold(&mut self, now_ns: u64) {
        if self.hold.is_some() {
            return;
        }
        self.hold = Some(Hold::default());
        self.out.retain(|f| f.kind != FrameKind::Command);
        if self.state == LinkState::Up {
            self.hold_stop(now_ns);
        }
    }

    /// The operator released the robot: control's next fresh command goes through. Returns how
    /// many of control's commands the hold ignored (0 if there was no hold).
    pub fn release(&mut self) -> u64 {
        self.hold.take().map_or(0, |h| h.commands_ignored)
    }

    fn hold_stop(&mut self, now_ns: u64) {
        if let Some(h) = &mut self.hold {
            h.stop_sent_ns = Some(now_ns);
            self.counters.hold_stops += 1;
            self.queue(ToRobot::Stop, FrameKind::Stop, Trace::default());
        }
    }

    /// The port opened: handshake.
    pub fn port_opened(&mut self, now_ns: u64) {
        // Whatever half frame was in the decoder belongs to the old port.
        self.decoder.reset();
        self.out.clear();
        self.in_flight.clear();
        self.last_firmware_us = None;
        self.hello(now_ns);
    }

    /// The port vanished: nothing flows until it is back.
    pub fn port_lost(&mut self) {
        self.state = LinkState::Down;
        self.out.clear();
        self.in_flight.clear();
    }

    fn hello(&mut self, now_ns: u64) {
        if let Some(h) = &mut self.hold {
            h.stop_sent_ns = None; // the new session gets its Stop once agreed
        }
        self.state = LinkState::Handshaking {
            hello_sent_ns: now_ns,
        };
        self.counters.hellos += 1;
        self.queue(
            ToRobot::Hello {
                version: PROTOCOL_VERSION,
            },
            FrameKind::Hello,
            Trace::default(),
        );
    }

    fn queue(&mut self, msg: ToRobot, kind: FrameKind, trace: Trace) {
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1).max(1);
        let mut bytes = [0u8; MAX_FRAME_BYTES];
        let len = encode(&Packet { seq, msg }, &mut bytes);
        if self.out.len() == self.out.capacity() {
            // The port is not keeping up (or nobody drains): the oldest unsent frame is stale.
            self.out.pop_front();
        }
        self.out.push_back(OutFrame {
            bytes,
            len,
            seq,
            kind,
        });
        if self.in_flight.len() == IN_FLIGHT {
            self.in_flight.pop_front();
        }
        self.in_flight.push_back(InFlight {
            seq,
            kind,
            written_ns: 0,
            trace,
        });
    }

    /// The next frame to write, if any. After writing it, call [`Link::written`].
    pub fn next_frame(&mut self) -> Option<OutFrame> {
        self.out.pop_front()
    }

    /// Frame `seq`'s last byte was handed to the port at `now_ns`. Returns the trace of the
    /// command it carried, stamped [`Stage::Bridge`] (`None` for other frames).
    pub fn written(&mut self, seq: u16, now_ns: u64) -> Option<Trace> {
        let f = self.in_flight.iter_mut().rev().find(|f| f.seq == seq)?;
        f.written_ns = now_ns;
        if f.kind == FrameKind::Command || f.kind == FrameKind::Stop && f.trace.frame_seq != 0 {
            f.trace.stamp(Stage::Bridge, now_ns);
            Some(f.trace)
        } else {
            None
        }
    }

    /// A command from control arrived at `now_ns`.
    pub fn command(
        &mut self,
        cmd: &ActuatorCommand,
        now_ns: u64,
        events: &mut impl FnMut(LinkEvent),
    ) {
        if self
            .last_command
            .is_some_and(|(seq, _)| seq == cmd.sequence)
        {
            return; // the same sample again (history on reconnect): not fresh
        }
        self.last_command = Some((cmd.sequence, now_ns));
        if self.watchdog_stop_ns.take().is_some() {
            events(LinkEvent::WatchdogCleared);
        }
        // A held robot ignores control, but control is alive: the command still counts as
        // fresh for the watchdog once the hold ends.
        if let Some(h) = &mut self.hold {
            h.commands_ignored += 1;
            self.counters.commands_held += 1;
            if h.commands_ignored == 1 {
                events(LinkEvent::CommandsIgnored);
            }
            return;
        }
        if self.state != LinkState::Up {
            self.counters.commands_dropped += 1;
            return;
        }
        if cmd.has(flags::STOP) {
            self.queue(ToRobot::Stop, FrameKind::Stop, cmd.trace);
            self.counters.commands_sent += 1;
            return;
        }
        if let Some(law) = cmd.joint_law()
            && law != self.law
        {
            self.law = law;
            for cfg in &law_configs(&self.controller, law)[2..] {
                self.queue(ToRobot::SetLaw(*cfg), FrameKind::SetLaw, Trace::default());
            }
        }
        let wire = self.units.command(cmd);
        self.queue(ToRobot::Command(wire), FrameKind::Command, cmd.trace);
        self.counters.commands_sent += 1;
    }

    /// A command already in the wire's units (a tool driving the robot itself, as `momac
    /// experiment` does: wheel references in back-EMF counts, not rim speeds), fresh at
    /// `now_ns` for the watchdog. Queued only when the link is up and the operator does not
    /// hold the robot; returns whether it was.
    pub fn command_counts(&mut self, cmd: momac_protocol::Command, now_ns: u64) -> bool {
        if self.hold.is_some() {
            self.counters.commands_held += 1;
            return false;
        }
        if self.state != LinkState::Up {
            self.counters.commands_dropped += 1;
            return false;
        }
        let seq = self.last_command.map_or(1, |(s, _)| s.wrapping_add(1));
        self.last_command = Some((seq, now_ns));
        self.watchdog_stop_ns = None;
        self.queue(ToRobot::Command(cmd), FrameKind::Command, Trace::default());
        self.counters.commands_sent += 1;
        true
    }

    /// A node's law and gains of the caller's choosing (an experiment's constant duty or the
    /// gains under test). Queued only when the link is up; returns whether it was. It holds
    /// until the next handshake, after which the controller file's laws are sent again — and
    /// until a [`Link::command`] whose joint law differs from the one in force.
    pub fn set_law(&mut self, cfg: momac_protocol::LawConfig) -> bool {
        if self.state != LinkState::Up {
            return false;
        }
        self.queue(ToRobot::SetLaw(cfg), FrameKind::SetLaw, Trace::default());
        true
    }

    /// Stop now (wheels zero, arm holding), first in line: commands not yet written are
    /// dropped. Queued only when the link is up; returns whether it was.
    pub fn stop_now(&mut self) -> bool {
        if self.state != LinkState::Up {
            return false;
        }
        self.out.retain(|f| f.kind != FrameKind::Command);
        self.queue(ToRobot::Stop, FrameKind::Stop, Trace::default());
        true
    }

    /// Time passed: handshake retries and the watchdog. Call at least every control period.
    pub fn tick(&mut self, now_ns: u64, events: &mut impl FnMut(LinkEvent)) {
        match self.state {
            LinkState::Down => {}
            LinkState::Handshaking { hello_sent_ns } => {
                if now_ns.saturating_sub(hello_sent_ns)
                    >= self.config.handshake_timeout.as_nanos() as u64
                {
                    self.hello(now_ns);
                }
            }
            LinkState::Up => {
                let timeout = self.config.command_timeout.as_nanos() as u64;
                if let Some(h) = self.hold {
                    if h.stop_sent_ns
                        .is_none_or(|t| now_ns.saturating_sub(t) >= timeout)
                    {
                        self.hold_stop(now_ns);
                    }
                    return;
                }
                let last = self
                    .last_command
                    .map_or(self.up_since_ns, |(_, t)| t.max(self.up_since_ns));
                let silent = now_ns.saturating_sub(last);
                if silent < timeout {
                    return;
                }
                // Stop, and repeat it every timeout while control stays quiet: the robot stays
                // stopped, and the firmware's own watchdog (which trips only when the PC is
                // silent) knows the bridge is alive.
                let due = self
                    .watchdog_stop_ns
                    .is_none_or(|t| now_ns.saturating_sub(t) >= timeout);
                if due {
                    if self.watchdog_stop_ns.is_none() {
                        events(LinkEvent::WatchdogStop { silent_ns: silent });
                    }
                    self.watchdog_stop_ns = Some(now_ns);
                    self.counters.watchdog_stops += 1;
                    self.queue(ToRobot::Stop, FrameKind::Stop, Trace::default());
                }
            }
        }
    }

    /// When [`Link::tick`] next has something to do, monotonic ns (for the caller's timer).
    pub fn next_deadline_ns(&self) -> Option<u64> {
        match self.state {
            LinkState::Down => None,
            LinkState::Handshaking { hello_sent_ns } => {
                Some(hello_sent_ns + self.config.handshake_timeout.as_nanos() as u64)
            }
            LinkState::Up => {
                let timeout = self.config.command_timeout.as_nanos() as u64;
                if let Some(h) = self.hold {
                    return Some(h.stop_sent_ns.unwrap_or(self.up_since_ns) + timeout);
                }
                Some(match self.watchdog_stop_ns {
                    Some(t) => t + timeout,
                    None => {
                        self.last_command
                            .map_or(self.up_since_ns, |(_, t)| t.max(self.up_since_ns))
                            + timeout
                    }
                })
            }
        }
    }

    /// Bytes still to come for the robot's frame in progress, as its kind announces
    /// ([`momac_protocol::Decoder::bytes_to_frame_end`]); `None` between frames.
    pub fn bytes_to_frame_end(&self) -> Option<usize> {
        self.decoder.bytes_to_frame_end()
    }

    /// Bytes read from the port at `now_ns`.
    pub fn received(&mut self, bytes: &[u8], now_ns: u64, events: &mut impl FnMut(LinkEvent)) {
        for &b in bytes {
            match self.decoder.push(b) {
                Some(Ok(packet)) => self.packet(packet, now_ns, events),
                Some(Err(e)) => events(LinkEvent::BadFrame(e)),
                None => {}
            }
        }
    }

    fn packet(
        &mut self,
        packet: Packet<FromRobot>,
        now_ns: u64,
        events: &mut impl FnMut(LinkEvent),
    ) {
        match packet.msg {
            FromRobot::HelloAck {
                version,
                accepted,
                firmware_id,
            } => {
                if !accepted || version != PROTOCOL_VERSION {
                    self.state = LinkState::Down;
                    events(LinkEvent::VersionRefused {
                        robot_version: version,
                    });
                    return;
                }
                if self.state != LinkState::Up {
                    self.state = LinkState::Up;
                    self.up_since_ns = now_ns;
                    for cfg in law_configs(&self.controller, self.law) {
                        self.queue(ToRobot::SetLaw(cfg), FrameKind::SetLaw, Trace::default());
                    }
                    // A new session starts stopped anyway; the Stop says so explicitly and
                    // starts the hold's period.
                    self.hold_stop(now_ns);
                    events(LinkEvent::Up { firmware_id });
                }
            }
            FromRobot::Ack { acked_seq, .. } => {
                if let Some(i) = self.in_flight.iter().position(|f| f.seq == acked_seq) {
                    let f = self.in_flight.remove(i).expect("index from position");
                    self.counters.acked += 1;
                    if f.kind == FrameKind::Command {
                        self.acked_trace = f.trace;
                    }
                    if f.written_ns != 0 {
                        events(LinkEvent::Acked {
                            seq: acked_seq,
                            kind: f.kind,
                            round_trip_ns: now_ns.saturating_sub(f.written_ns),
                        });
                    }
                }
            }
            FromRobot::Nack { seq, reason } => {
                self.counters.nacked += 1;
                if reason == NackReason::NotAgreed && self.state == LinkState::Up {
                    self.reset(now_ns, events);
                }
                events(LinkEvent::Nacked { seq, reason });
            }
            // Before the handshake, telemetry is from an earlier session (bytes left in the
            // port's buffer): not the robot's state now.
            FromRobot::Telemetry(_) if self.state != LinkState::Up => {}
            FromRobot::Telemetry(t) => {
                if let Some(prev) = self.last_firmware_us {
                    // The firmware clock is u32 µs (71 min): a small step back is a reset,
                    // a huge one is the wrap.
                    let back = prev.wrapping_sub(t.firmware_time_us);
                    if t.firmware_time_us < prev
                        && back < u32::MAX / 2
                        && self.state == LinkState::Up
                    {
                        self.last_firmware_us = Some(t.firmware_time_us);
                        self.reset(now_ns, events);
                        return;
                    }
                    if t.firmware_time_us < prev {
                        self.firmware_epoch_us += 1 << 32;
                    }
                }
                self.last_firmware_us = Some(t.firmware_time_us);
                let fw_us = self.firmware_epoch_us + u64::from(t.firmware_time_us);
                events(LinkEvent::Telemetry(telemetry(
                    &t,
                    packet.seq,
                    now_ns,
                    fw_us,
                    self.acked_trace,
                    self.watchdog_stopped(),
                    self.is_held(),
                )));
            }
            // The bridge measures round trips with Acks; a Pong answers a ping from a tool.
            FromRobot::Pong { .. } => {}
        }
    }

    fn reset(&mut self, now_ns: u64, events: &mut impl FnMut(LinkEvent)) {
        self.counters.robot_resets += 1;
        events(LinkEvent::RobotReset);
        self.out.clear();
        self.in_flight.clear();
        self.hello(now_ns);
    }
}
