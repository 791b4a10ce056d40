//! `sim/world`: the simulator's ground truth, for the camera renderer, tests and the recorder.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use super::channel::{Channel, STATE_QOS};
use super::trace::Trace;

/// The world-truth channel.
pub const CHANNEL: Channel = Channel {
    service: "momac/sim/world",
    event: "momac/sim/world/event",
    qos: STATE_QOS,
};

/// The simulated world at one instant. World frame `F0`: floor, z up.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("momac::WorldTruth")]
pub struct WorldTruth {
    /// No frame and no stage (`frame_seq` 0): world truth is the cause of frames, not derived
    /// from one. Carried so every channel has the same header.
    pub trace: Trace,
    /// Simulation time since start, ns.
    pub sim_time_ns: u64,
    /// Monotonic time of this state, ns (what a camera exposed now would see).
    pub stamp_ns: u64,
    /// Robot mid-axle position x, y in `F0` (mm) and heading (rad).
    pub robot_pose: [f64; 3],
    /// Left and right wheel angular speeds, rad/s.
    pub wheel_rad_s: [f64; 2],
    /// Link 1 and link 2 joint angles, rad.
    pub joint_rad: [f64; 2],
    /// Gripper pitch, roll and finger opening as the servos hold them, rad.
    pub gripper_rad: [f64; 3],
    /// Gripper centre in `F0`, mm.
    pub gripper_world_mm: [f64; 3],
    /// Target (LED) centre in `F0`, mm.
    pub target_world_mm: [f64; 3],
    /// Unit vector of an elongated target's long axis in `F0` (zero for a sphere).
    pub target_axis: [f64; 3],
    /// Non-zero while the fingers hold the target.
    pub grasped: u8,
    /// Reserved, zero.
    pub reserved: [u8; 7],
}

impl WorldTruth {
    /// Whether the target is held.
    pub fn is_grasped(&self) -> bool {
        self.grasped != 0
    }
}
