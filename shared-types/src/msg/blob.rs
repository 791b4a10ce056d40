//! `vision/blobs`: what `segment` saw of the target in each image (thesis §2.4, eq 3.46–3.47).

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use super::channel::{Channel, STATE_QOS};
use super::trace::Trace;

/// The blob channel.
pub const CHANNEL: Channel = Channel {
    service: "momac/vision/blobs",
    event: "momac/vision/blobs/event",
    qos: STATE_QOS,
};

/// The target as one camera saw it: raw image moments of the bright pixels and what follows
/// from them. Image coordinates: px, origin at the top-left pixel centre, v down.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("momac::CameraBlob")]
pub struct CameraBlob {
    /// Non-zero when at least `min_area` pixels were above the threshold. When zero, every
    /// field but the moments is zero: "not seen" is this flag, never a NaN.
    pub seen: u8,
    /// Reserved, zero.
    pub reserved: [u8; 7],
    /// `m00`: number of bright pixels (exact integer).
    pub m00: f64,
    /// `m10 = Σu`, px.
    pub m10: f64,
    /// `m01 = Σv`, px.
    pub m01: f64,
    /// `m20 = Σu²`, px².
    pub m20: f64,
    /// `m11 = Σuv`, px².
    pub m11: f64,
    /// `m02 = Σv²`, px².
    pub m02: f64,
    /// Centroid column `m10/m00`, px.
    pub centroid_u_px: f64,
    /// Centroid row `m01/m00`, px.
    pub centroid_v_px: f64,
    /// Orientation of the major axis, `½·atan2(2μ11, μ20 − μ02)` (eq 3.47 with atan2), rad,
    /// in (−π/2, π/2], measured from +u towards +v (clockwise on screen).
    pub orientation_rad: f64,
    /// Semi-major axis of the equivalent ellipse `2√λ1`, px.
    pub major_axis_px: f64,
    /// Semi-minor axis of the equivalent ellipse `2√λ2`, px.
    pub minor_axis_px: f64,
    /// The tracking window this image was searched in first: first column, first row, one
    /// past the last column, one past the last row, px; all zero when the whole image was
    /// (nothing tracked yet). Set whether or not the target was seen: what a viewer draws.
    pub window_px: [u16; 4],
}

impl CameraBlob {
    /// Whether the target was seen.
    pub fn is_seen(&self) -> bool {
        self.seen != 0
    }

    /// The tracking window searched first (columns `u0..u1`, rows `v0..v1`), `None` when the
    /// whole image was.
    pub fn window(&self) -> Option<[u16; 4]> {
        let [u0, v0, u1, v1] = self.window_px;
        (u1 > u0 && v1 > v0).then_some(self.window_px)
    }

    /// Major over minor axis (1 for a disc; large for an elongated target); `None` when not
    /// seen or degenerate (a one-pixel-wide line has minor axis 0).
    pub fn elongation(&self) -> Option<f64> {
        (self.is_seen() && self.minor_axis_px > 0.0)
            .then(|| self.major_axis_px / self.minor_axis_px)
    }

    /// Major over minor axis of a seen blob, always finite: [`CameraBlob::elongation`], or for
    /// a blob whose minor axis is exactly zero the major axis over [`PIXEL_MINOR_AXIS_PX`] (a
    /// one-pixel-wide line: long) or 1 (a single pixel: compact); a non-finite ratio gives 0.
    /// What the estimate carries as `elongation`; `None` when not seen.
    pub fn shape_elongation(&self) -> Option<f64> {
        if !self.is_seen() {
            return None;
        }
        let ratio = match self.elongation() {
            Some(e) => e,
            None if self.major_axis_px > 0.0 => self.major_axis_px / PIXEL_MINOR_AXIS_PX,
            None => 1.0,
        };
        Some(if ratio.is_finite() { ratio } else { 0.0 })
    }
}

/// Minor axis assumed for a blob whose moments give exactly zero (a one-pixel-wide line), px:
/// the `2√λ` of a unit square pixel's own spread, `λ = 1/12`. It keeps a line-shaped target's
/// elongation finite (and large) instead of dividing by zero.
pub const PIXEL_MINOR_AXIS_PX: f64 = 0.577_350_269_189_625_8; // 2·√(1/12) = 1/√3

/// Both cameras' view of one stereo frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("momac::BlobPair")]
pub struct BlobPair {
    /// The frame's trace, stamped `Stage::Segment`.
    pub trace: Trace,
    /// The left image.
    pub left: CameraBlob,
    /// The right image.
    pub right: CameraBlob,
    /// Right capture time minus left capture time, ns: the frame header's
    /// `left_right_skew_ns`, carried so that `triangulate` can move the right blob to the
    /// left's instant (unsynchronised cameras; 0 for a synchronised pair). The capture stamp
    /// of the trace is the left image's instant.
    pub left_right_skew_ns: i64,
}

impl BlobPair {
    /// Whether both cameras saw the target (triangulation needs both).
    pub fn both_seen(&self) -> bool {
        self.left.is_seen() && self.right.is_seen()
    }
}
