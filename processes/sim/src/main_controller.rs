//! The robot's main controller (thesis §2.3, fig 2.3): the PIC between the PC's serial line
//! and the four servo nodes on I²C. It speaks `docs/protocol.md` — handshake, acks, commands,
//! laws — relays references to the nodes, reports their state every firmware cycle, and stops
//! the wheels when the PC goes silent.
//!
//! It owns no I/O: bytes come in already paced by the [`line`](crate::line), and its frames go
//! out into the line's other direction. The body it commands is [`Body`].

use std::time::Duration;

use momac_protocol::{
    Command, Decoder, FromRobot, Law, LawConfig, MAX_FRAME_BYTES, NackReason, NodeState,
    PROTOCOL_VERSION, Packet, Telemetry, ToRobot, command_flags, encode, watchdog_bits,
};
use momac_types::config::BiasLine;
use momac_types::msg::JointLaw;

use crate::body::Body;

/// The firmware's identification, reported in HelloAck.
pub const FIRMWARE_ID: [u8; 8] = *b"momacsim";

/// The main controller's timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FirmwareConfig {
    /// Telemetry every this long (the firmware cycle).
    pub telemetry_period: Duration,
    /// The PC silent this long → wheels stop (SPEC §1: 250 ms).
    pub watchdog: Duration,
}

/// Counters of the main controller.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FirmwareCounters {
    /// Frames decoded and applied.
    pub frames: u64,
    /// Commands applied.
    pub commands: u64,
    /// Frames refused (Nack).
    pub nacks: u64,
    /// Telemetry frames sent.
    pub telemetry: u64,
    /// Times the watchdog stopped the wheels.
    pub watchdog_trips: u64,
}

/// The simulated main controller.
pub struct MainController {
    config: FirmwareConfig,
    decoder: Decoder<ToRobot>,
    agreed: bool,
    next_seq: u16,
    last_acked_seq: u16,
    boot_ns: u64,
    last_valid_ns: u64,
    tripped: bool,
    stopped: bool,
    arm_active: bool,
    laws: [JointLaw; 2],
    next_telemetry_ns: u64,
    counters: FirmwareCounters,
}

impl MainController {
    /// A controller that booted at `now_ns` (its firmware clock starts there).
    pub fn new(config: FirmwareConfig, laws: [JointLaw; 2], now_ns: u64) -> Self {
        Self {
            config,
            decoder: Decoder::new(),
            agreed: false,
            next_seq: 1,
            last_acked_seq: 0,
            boot_ns: now_ns,
            last_valid_ns: now_ns,
            // Until a PC speaks, the wheels are held stopped, as after the watchdog.
            tripped: false,
            stopped: true,
            arm_active: false,
            laws,
            next_telemetry_ns: now_ns + config.telemetry_period.as_nanos() as u64,
            counters: FirmwareCounters::default(),
        }
    }

    /// Counters since boot.
    pub fn counters(&self) -> FirmwareCounters {
        self.counters
    }

    /// The decoder's counts of bad frames.
    pub fn decode_counts(&self) -> momac_protocol::DecodeCounts {
        self.decoder.counts()
    }

    /// Whether a PC has said Hello and not gone silent since.
    pub fn session_open(&self) -> bool {
        self.agreed
    }

    /// Whether the firmware watchdog has stopped the wheels.
    pub fn watchdog_tripped(&self) -> bool {
        self.tripped
    }

    /// The firmware clock, µs since boot (wraps at 2³², as a PIC's 32-bit timer would).
    pub fn firmware_time_us(&self, now_ns: u64) -> u32 {
        (now_ns.saturating_sub(self.boot_ns) / 1_000) as u32
    }

    /// When [`MainController::tick`] next has something to do.
    pub fn next_deadline_ns(&self) -> u64 {
        let wd = self.last_valid_ns + self.config.watchdog.as_nanos() as u64;
        if self.tripped {
            self.next_telemetry_ns
        } else {
            self.next_telemetry_ns.min(wd)
        }
    }

    /// Bytes that finished arriving over the line by `now_ns`; answers go to `send`.
    pub fn received(
        &mut self,
        bytes: &[u8],
        body: &mut Body,
        now_ns: u64,
        send: &mut impl FnMut(&[u8]),
    ) {
        for &b in bytes {
            match self.decoder.push(b) {
                Some(Ok(packet)) => self.apply(packet, body, now_ns, send),
                // A frame whose CRC held but whose kind, length or value did not: the PC
                // sent it, so tell it (docs/protocol.md); line noise is only counted.
                Some(Err(e)) => {
                    if let Some((seq, reason)) = e.nack() {
                        self.nack(seq, reason, send);
                    }
                }
                None => {}
            }
        }
    }

    fn reply(&mut self, msg: FromRobot, send: &mut impl FnMut(&[u8])) {
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1).max(1);
        let mut buf = [0u8; MAX_FRAME_BYTES];
        let n = encode(&Packet { seq, msg }, &mut buf);
        send(&buf[..n]);
    }

    fn apply(
        &mut self,
        packet: Packet<ToRobot>,
        body: &mut Body,
        now_ns: u64,
        send: &mut impl FnMut(&[u8]),
    ) {
        let seq = packet.seq;
        let fw_us = self.firmware_time_us(now_ns);
        match packet.msg {
            ToRobot::Hello { version } => {
                let accepted = version == PROTOCOL_VERSION;
                self.agreed = accepted;
                self.counters.frames += 1;
                if accepted {
                    // A new PC session starts stopped: nothing moves until its first Command.
                    body.stop_wheels();
                    body.hold_arm();
                    self.arm_active = false;
                    self.stopped = true;
                    // The watchdog counts from here, not from a previous session's silence.
                    self.last_valid_ns = now_ns;
                    self.tripped = false;
                }
                self.reply(
                    FromRobot::HelloAck {
                        version: PROTOCOL_VERSION,
                        accepted,
                        firmware_id: FIRMWARE_ID,
                    },
                    send,
                );
                return;
            }
            // A ping proves the PC's serial code is alive, not its control loop: it does not
            // feed the watchdog.
            ToRobot::Ping { pc_time_us } => {
                self.reply(
                    FromRobot::Pong {
                        pc_time_us,
                        firmware_time_us: fw_us,
                    },
                    send,
                );
                return;
            }
            _ if !self.agreed => {
                self.nack(seq, NackReason::NotAgreed, send);
                return;
            }
            ToRobot::Command(cmd) => {
                self.command(&cmd, body);
                self.counters.commands += 1;
            }
            ToRobot::SetLaw(cfg) => {
                if let Err(reason) = self.set_law(&cfg, body) {
                    self.nack(seq, reason, send);
                    return;
                }
            }
            ToRobot::Stop => {
                body.stop_wheels();
                body.hold_arm();
                self.arm_active = false;
                self.stopped = true;
            }
        }
        self.last_valid_ns = now_ns;
        self.last_acked_seq = seq;
        self.counters.frames += 1;
        self.reply(
            FromRobot::Ack {
                acked_seq: seq,
                firmware_time_us: fw_us,
            },
            send,
        );
    }

    fn nack(&mut self, seq: u16, reason: NackReason, send: &mut impl FnMut(&[u8])) {
        self.counters.nacks += 1;
        self.reply(FromRobot::Nack { seq, reason }, send);
    }

    fn command(&mut self, cmd: &Command, body: &mut Body) {
        self.tripped = false;
        self.stopped = false;
        body.set_wheel_refs(cmd.wheel_ref_counts);
        let active = cmd.flags & command_flags::ARM_ACTIVE != 0;
        if active {
            body.set_joint_refs(cmd.joint_ref_counts.map(|c| c.min(1023)));
        } else if self.arm_active {
            body.hold_arm();
        }
        self.arm_active = active;
        body.set_servo_pulses(cmd.servo_pulse_us);
    }

    fn set_law(&mut self, cfg: &LawConfig, body: &mut Body) -> Result<(), NackReason> {
        cfg.check()?;
        let node = usize::from(cfg.node);
        let law = match cfg.law {
            Law::Pi => JointLaw::Pi,
            Law::PBias => JointLaw::PBias,
        };
        let gain = |g: u32| i32::try_from(g).map_err(|_| NackReason::BadValue);
        let line = |b: momac_protocol::BiasQ16| BiasLine {
            slope: f64::from(b.slope_q16) / 65536.0,
            offset: f64::from(b.offset_q16) / 65536.0,
        };
        let bias = (law == JointLaw::PBias).then(|| (line(cfg.bias_minus), line(cfg.bias_plus)));
        body.set_law(node, law, gain(cfg.kp)?, gain(cfg.ki)?, bias)
            .map_err(|_| NackReason::BadValue)?;
        if node >= 2 {
            self.laws[node - 2] = law;
        }
        Ok(())
    }

    /// Time passed: the watchdog, and telemetry when the firmware cycle is due.
    pub fn tick(&mut self, body: &mut Body, now_ns: u64, send: &mut impl FnMut(&[u8])) {
        let silent = now_ns.saturating_sub(self.last_valid_ns);
        if !self.tripped && silent > self.config.watchdog.as_nanos() as u64 {
            self.tripped = true;
            self.counters.watchdog_trips += 1;
            body.stop_wheels();
            // The PC is gone: forget its session. It must say Hello again (a command now gets
            // Nack NotAgreed), and until then the line stays quiet.
            self.agreed = false;
        }
        if now_ns >= self.next_telemetry_ns {
            if !self.agreed {
                // Nobody has said Hello: keep quiet (docs/protocol.md), just keep the phase.
                self.next_telemetry_ns = now_ns + self.config.telemetry_period.as_nanos() as u64;
                return;
            }
            let period = self.config.telemetry_period.as_nanos() as u64;
            // Skip missed cycles rather than bursting (a stalled sim must not flood the line).
            while self.next_telemetry_ns <= now_ns {
                self.next_telemetry_ns += period;
            }
            let t = self.telemetry(body, now_ns);
            self.counters.telemetry += 1;
            self.reply(FromRobot::Telemetry(t), send);
        }
    }

    fn telemetry(&self, body: &Body, now_ns: u64) -> Telemetry {
        let mut wd = 0;
        if self.tripped {
            wd |= watchdog_bits::FIRMWARE_TRIPPED;
        }
        if self.stopped {
            wd |= watchdog_bits::STOPPED;
        }
        let wire = |l: JointLaw| match l {
            JointLaw::Pi => Law::Pi,
            JointLaw::PBias => Law::PBias,
        };
        Telemetry {
            firmware_time_us: self.firmware_time_us(now_ns),
            last_acked_seq: self.last_acked_seq,
            nodes: body.nodes().map(|n| NodeState {
                reference_counts: n.reference_counts,
                measured_counts: n.measured_counts,
                pwm: n.pwm,
                current_counts: n.current_counts,
            }),
            servo_pulse_us: body.servo_pulse_us(),
            watchdog: wd,
            laws: Telemetry::pack_laws(wire(self.laws[0]), wire(self.laws[1])),
        }
    }
}
