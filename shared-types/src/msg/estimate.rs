//! `vision/estimate`: where the target is, from `triangulate` (SPEC §4).

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use super::channel::{Channel, STATE_QOS};
use super::code_enum;
use super::trace::Trace;

/// The estimate channel.
pub const CHANNEL: Channel = Channel {
    service: "momac/vision/estimate",
    event: "momac/vision/estimate/event",
    qos: STATE_QOS,
};

code_enum! {
    /// Which triangulation produced the point.
    Triangulation {
        /// Midpoint of the closest points of the two rays (eq 4.13–4.16, 7.3–7.6).
        Midpoint = 1,
        /// The thesis's planar projection (eq 7.7–7.19, eq 7.12 corrected).
        PlanarProjection = 2,
    }
}

code_enum! {
    /// How the target's motion is predicted across latency (eq 7.33–7.36).
    Predictor {
        /// No prediction: the last measurement as it is.
        None = 0,
        /// Thesis: velocity from the last two measurements, extrapolated linearly.
        Linear = 1,
        /// Constant-velocity Kalman filter.
        Kalman = 2,
        /// Constant-velocity alpha-beta filter.
        AlphaBeta = 3,
    }
}

/// Bit flags of [`TargetEstimate::flags`].
pub mod flags {
    /// The point is valid: both cameras saw the target and triangulation had a solution.
    pub const VALID: u32 = 1 << 0;
    /// The left camera saw the target.
    pub const SEEN_LEFT: u32 = 1 << 1;
    /// The right camera saw the target.
    pub const SEEN_RIGHT: u32 = 1 << 2;
    /// Both saw it but the rays were near parallel or met behind the cameras.
    pub const NO_SOLUTION: u32 = 1 << 3;
    /// Undistortion did not converge for a centroid.
    pub const UNDISTORT_FAILED: u32 = 1 << 4;
    /// The velocity is meaningful (the predictor has at least two measurements).
    pub const VELOCITY_VALID: u32 = 1 << 5;
    /// The blob is elongated (major/minor above the configured ratio): grip vertically.
    pub const ELONGATED: u32 = 1 << 6;
    /// The points were moved forward from the capture time to `predicted_to_ns` (eq 7.34–7.36).
    pub const PREDICTED: u32 = 1 << 7;
    /// "Not seen" because the pair breaks the rig's epipolar geometry: the undistorted right
    /// centroid lies farther than `triangulation.epipolar_tolerance_px` from the epipolar line
    /// of the left one (the two cameras picked different objects).
    pub const EPIPOLAR_MISMATCH: u32 = 1 << 8;
    /// "Not seen" because the point is farther from the left camera than
    /// `triangulation.max_range_mm` (at that range a pixel of disparity is decimetres of depth).
    pub const BEYOND_RANGE: u32 = 1 << 9;
    /// "Not seen" because the point is more than `triangulation.floor_margin_mm` below the
    /// floor (the arm base's `mount.height_mm` below `Fm`'s origin): e.g. a reflection in it.
    pub const BELOW_FLOOR: u32 = 1 << 10;
    /// "Not seen" because the point is higher above the floor than `triangulation.ceiling_mm`
    /// (a ceiling lamp, not a target on the floor band).
    pub const ABOVE_CEILING: u32 = 1 << 11;
    /// The right centroid was moved to the left image's instant with its tracked image
    /// velocity (the frame's `left_right_skew_ns` is not zero).
    pub const SKEW_COMPENSATED: u32 = 1 << 12;
    /// The frame's `left_right_skew_ns` is not zero but no image velocity of the right blob
    /// was known (first frame, a lost track, a jump): triangulated without moving it.
    pub const SKEW_UNCOMPENSATED: u32 = 1 << 13;
    /// The reasons a seen pair was declared "not seen" by the rig's geometry.
    pub const IMPLAUSIBLE: u32 = EPIPOLAR_MISMATCH | BEYOND_RANGE | BELOW_FLOOR | ABOVE_CEILING;
}

/// The target's position, triangulated from one stereo frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("momac::TargetEstimate")]
pub struct TargetEstimate {
    /// The frame's trace, stamped `Stage::Triangulate`.
    pub trace: Trace,
    /// Bit set of [`flags`].
    pub flags: u32,
    /// [`Triangulation`] code.
    pub method: u8,
    /// [`Predictor`] code of the filter that produced `velocity_arm_mm_s`.
    pub predictor: u8,
    /// Reserved, zero.
    pub reserved: [u8; 2],
    /// Target in the left camera frame `FL` (x right, y down, z forward), mm.
    pub point_left_mm: [f64; 3],
    /// Target in the manipulator base frame `Fm` (x forward, y up, z right; eq 7.22), mm.
    pub point_arm_mm: [f64; 3],
    /// Filtered target velocity in `Fm`, mm/s (valid with `VELOCITY_VALID`).
    pub velocity_arm_mm_s: [f64; 3],
    /// The target centroid in the left image (`C_T` of eq 7.31 is `[0]`), px.
    pub left_centroid_px: [f64; 2],
    /// Orientation of the blob in the left image (drives the gripper roll), rad.
    pub orientation_rad: f64,
    /// Major over minor axis of the left blob (1 for a compact target).
    pub elongation: f64,
    /// With `PREDICTED`: the monotonic instant (ns) the points were predicted to; otherwise 0
    /// (the points are as measured at the frame's capture time).
    pub predicted_to_ns: u64,
}

impl TargetEstimate {
    /// Whether `flag` (one of [`flags`]) is set.
    pub fn has(&self, flag: u32) -> bool {
        self.flags & flag != 0
    }

    /// Whether the point is usable.
    pub fn is_valid(&self) -> bool {
        self.has(flags::VALID)
    }

    /// The triangulation method, if known.
    pub fn method(&self) -> Option<Triangulation> {
        Triangulation::from_code(self.method)
    }

    /// The capture time of the frame the estimate was made from, monotonic ns.
    pub fn measured_ns(&self) -> u64 {
        self.trace.stamps_ns[0]
    }
}
