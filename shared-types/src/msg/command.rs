//! `control/command`: what `control` asks of the robot, every control period (SPEC §5–§7).

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use super::channel::{Channel, STATE_QOS};
use super::code_enum;
use super::trace::Trace;

/// The command channel.
pub const CHANNEL: Channel = Channel {
    service: "momac/control/command",
    event: "momac/control/command/event",
    qos: STATE_QOS,
};

code_enum! {
    /// The task sequencer's phase (SPEC §7).
    Phase {
        /// No target seen yet: platform still, arm stowed.
        Search = 0,
        /// Platform laws turn and drive towards the target.
        Approach = 1,
        /// Platform stopped (sequential) or sharing (cooperative); the arm tracks the target.
        Reach = 2,
        /// The wrist is within tolerance: fingers closing, dwell running.
        Grip = 3,
        /// The target is held.
        Gripped = 4,
        /// The target was lost: platform stopped, arm holding; resumes when seen again.
        Lost = 5,
    }
}

code_enum! {
    /// The embedded joint law (SPEC §6).
    JointLaw {
        /// PI on potentiometer counts (eq 6.9).
        Pi = 1,
        /// Proportional with gravity/spring bias (eq 7.47–7.48).
        PBias = 2,
    }
}

/// Bit flags of [`ActuatorCommand::flags`].
pub mod flags {
    /// Stop: wheels to zero, arm holds where it is. Everything else is ignored.
    pub const STOP: u32 = 1 << 0;
    /// The joint references are to be followed (otherwise the arm holds).
    pub const ARM_ACTIVE: u32 = 1 << 1;
    /// The target is outside the arm's reach: joint references hold the last reachable pose.
    pub const OUT_OF_REACH: u32 = 1 << 2;
    /// The estimate used was predicted (not the raw measurement).
    pub const PREDICTED: u32 = 1 << 3;
    /// No fresh estimate: the command was made without a target.
    pub const TARGET_LOST: u32 = 1 << 4;
}

/// One actuator command.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("momac::ActuatorCommand")]
pub struct ActuatorCommand {
    /// The trace of the estimate this was computed from, stamped `Stage::Control` (and by
    /// `bridge` with `Stage::Bridge` when it is on the wire).
    pub trace: Trace,
    /// Command sequence number, from 1, one per control tick.
    pub sequence: u32,
    /// Bit set of [`flags`].
    pub flags: u32,
    /// Left and right wheel rim speed references, mm/s (eq 7.30).
    pub wheel_rim_mm_s: [f64; 2],
    /// Link 1 and link 2 position references, potentiometer ADC counts (eq 6.10–6.11).
    pub joint_ref_counts: [u16; 2],
    /// Gripper pitch, roll and finger servo pulse widths, µs (1000–2000).
    pub servo_pulse_us: [u16; 3],
    /// [`JointLaw`] code.
    pub joint_law: u8,
    /// [`Phase`] code.
    pub phase: u8,
    /// Reserved, zero.
    pub reserved: [u8; 4],
}

impl ActuatorCommand {
    /// Whether `flag` (one of [`flags`]) is set.
    pub fn has(&self, flag: u32) -> bool {
        self.flags & flag != 0
    }

    /// The sequencer phase, if known.
    pub fn phase(&self) -> Option<Phase> {
        Phase::from_code(self.phase)
    }

    /// The joint law, if known.
    pub fn joint_law(&self) -> Option<JointLaw> {
        JointLaw::from_code(self.joint_law)
    }
}
