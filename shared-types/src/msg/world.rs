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
    /// Target radius, mm (the capsule's radius for an elongated target).
    pub target_radius_mm: f64,
    /// An elongated target's tip-to-tip length along `target_axis`, mm (0 for a sphere).
    pub target_length_mm: f64,
    /// Bright spots that are not the target: centre x, y, z in `F0` and radius, mm. The first
    /// `distractor_count` are used; the rest are zero.
    pub distractors_mm: [[f64; 4]; MAX_DISTRACTORS],
    /// Non-zero while the fingers hold the target.
    pub grasped: u8,
    /// How many of `distractors_mm` are in the scene.
    pub distractor_count: u8,
    /// Reserved, zero.
    pub reserved: [u8; 6],
}

/// How many distractors a world-truth message carries (a scenario with more is refused).
pub const MAX_DISTRACTORS: usize = 4;

impl WorldTruth {
    /// Whether the target is held.
    pub fn is_grasped(&self) -> bool {
        self.grasped != 0
    }

    /// The distractors in the scene: centre (mm, `F0`) and radius (mm).
    pub fn distractors(&self) -> impl Iterator<Item = ([f64; 3], f64)> + '_ {
        let n = usize::from(self.distractor_count).min(MAX_DISTRACTORS);
        self.distractors_mm[..n]
            .iter()
            .map(|d| ([d[0], d[1], d[2]], d[3]))
    }
}
