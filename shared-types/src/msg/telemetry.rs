//! `robot/telemetry`: what the main controller reports every firmware cycle (SPEC §1, §9).

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use super::channel::{Channel, STATE_QOS};
use super::trace::Trace;

/// The telemetry channel.
pub const CHANNEL: Channel = Channel {
    service: "momac/robot/telemetry",
    event: "momac/robot/telemetry/event",
    qos: STATE_QOS,
};

/// Index of each servo node in [`RobotTelemetry::nodes`].
pub mod node {
    /// Left wheel.
    pub const LEFT_WHEEL: usize = 0;
    /// Right wheel.
    pub const RIGHT_WHEEL: usize = 1;
    /// Link 1 (shoulder).
    pub const LINK1: usize = 2;
    /// Link 2 (elbow).
    pub const LINK2: usize = 3;
}

/// One servo node's loop state. Wheels: reference and measured velocity in back-EMF ADC counts;
/// links: position in potentiometer ADC counts.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("momac::NodeTelemetry")]
pub struct NodeTelemetry {
    /// Reference, counts.
    pub reference_counts: i16,
    /// Measured value, counts.
    pub measured_counts: i16,
    /// Signed PWM effort, −512..=512 (512 = +12 V).
    pub pwm: i16,
    /// Motor current, shunt ADC counts.
    pub current_counts: i16,
}

/// Bit flags of [`RobotTelemetry::watchdog`].
pub mod watchdog {
    /// The firmware watchdog fired: the PC was silent too long, wheels stopped.
    pub const FIRMWARE_TRIPPED: u8 = 1 << 0;
    /// The bridge sent Stop because control went quiet.
    pub const BRIDGE_STOP: u8 = 1 << 1;
}

/// The robot's state as the main controller reports it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("momac::RobotTelemetry")]
pub struct RobotTelemetry {
    /// Trace of the last command acknowledged (its frame and stamps), for round-trip figures.
    pub trace: Trace,
    /// The robot's own clock, µs since its reset.
    pub firmware_time_us: u64,
    /// When `bridge` received the frame's last byte, monotonic ns.
    pub received_ns: u64,
    /// How long a command takes from `control`'s stamp until its last byte has crossed the
    /// serial line (bridge stage + port write + wire time), as `bridge` measured it on recent
    /// commands, ns (0: nothing measured yet). `control` predicts the target to
    /// `now + this` — the instant its command acts (eq 7.33–7.35).
    pub command_latency_ns: u64,
    /// Sequence number of the last command the robot acknowledged.
    pub last_acked_sequence: u32,
    /// Telemetry frame counter of the robot.
    pub telemetry_sequence: u32,
    /// The four servo nodes, indexed by [`node`].
    pub nodes: [NodeTelemetry; 4],
    /// Gripper pitch, roll and finger servo pulse widths being output, µs.
    pub servo_pulse_us: [u16; 3],
    /// Bit set of [`watchdog`].
    pub watchdog: u8,
    /// Non-zero while the operator holds the robot (`operator/request` Stop): bridge sends
    /// Stop and ignores control's commands until a Resume.
    pub operator_hold: u8,
}

impl RobotTelemetry {
    /// Whether the operator holds the robot stopped.
    pub fn is_operator_hold(&self) -> bool {
        self.operator_hold != 0
    }
}
