//! The optional region of interest: a tracking window around where the target is expected.

use crate::kernel::Window;

/// A rectangle of pixels: columns `u0 .. u0 + width`, rows `v0 .. v0 + height`, px, in the
/// coordinates of the full image (origin at the top-left pixel centre).
///
/// With a window set, [`crate::Segmenter`] computes the moments of the bright pixels inside it
/// only — a tracking window around the predicted centroid ignores reflections elsewhere in the
/// image. The moments stay in full-image coordinates. A window reaching past the image is
/// clipped to it; one wholly outside is empty, and the target is then "not seen" (not an
/// error).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Roi {
    /// First column, px.
    pub u0: u32,
    /// First row, px.
    pub v0: u32,
    /// Number of columns, px.
    pub width: u32,
    /// Number of rows, px.
    pub height: u32,
}

impl Roi {
    /// The window of `width × height` pixels whose top-left pixel is `(u0, v0)`.
    pub const fn new(u0: u32, v0: u32, width: u32, height: u32) -> Self {
        Self {
            u0,
            v0,
            width,
            height,
        }
    }

    /// The window of `(2·half_width_px + 1) × (2·half_height_px + 1)` pixels centred on the
    /// pixel nearest `(centre_u_px, centre_v_px)` — e.g. the centroid predicted for the next
    /// frame. Parts left of column 0 or above row 0 are cut off (clip the far sides with
    /// [`Roi::clip`] or let the segmenter do it); a centre far outside gives an empty window.
    /// A non-finite centre gives an empty window.
    pub fn centred(
        centre_u_px: f64,
        centre_v_px: f64,
        half_width_px: u32,
        half_height_px: u32,
    ) -> Self {
        if !(centre_u_px.is_finite() && centre_v_px.is_finite()) {
            return Self::default();
        }
        // Inclusive pixel ranges in i64 (the `as` conversion saturates, so huge centres are safe).
        let span = |c: f64, half: u32| -> (u32, u32) {
            let c = c.round() as i64;
            let lo = c.saturating_sub(i64::from(half));
            let hi = c.saturating_add(i64::from(half));
            if hi < 0 || lo > i64::from(u32::MAX) {
                return (0, 0);
            }
            let lo = lo.max(0);
            let hi = hi.min(i64::from(u32::MAX) - 1);
            (lo as u32, (hi - lo + 1) as u32)
        };
        let (u0, width) = span(centre_u_px, half_width_px);
        let (v0, height) = span(centre_v_px, half_height_px);
        if width == 0 || height == 0 {
            return Self::default();
        }
        Self {
            u0,
            v0,
            width,
            height,
        }
    }

    /// The part of this window inside a `width_px × height_px` image (possibly empty, then
    /// all zero).
    pub fn clip(self, width_px: u32, height_px: u32) -> Self {
        let u1 = self.u0.saturating_add(self.width).min(width_px);
        let v1 = self.v0.saturating_add(self.height).min(height_px);
        if self.u0 >= u1 || self.v0 >= v1 {
            return Self::default();
        }
        Self {
            u0: self.u0,
            v0: self.v0,
            width: u1 - self.u0,
            height: v1 - self.v0,
        }
    }

    /// The pixels both windows hold (possibly empty, then all zero).
    pub fn intersect(self, other: Roi) -> Self {
        let end = |a: u32, n: u32| u64::from(a) + u64::from(n);
        let (u0, v0) = (self.u0.max(other.u0), self.v0.max(other.v0));
        let u1 = end(self.u0, self.width).min(end(other.u0, other.width));
        let v1 = end(self.v0, self.height).min(end(other.v0, other.height));
        if u64::from(u0) >= u1 || u64::from(v0) >= v1 {
            return Self::default();
        }
        Self {
            u0,
            v0,
            width: (u1 - u64::from(u0)) as u32,
            height: (v1 - u64::from(v0)) as u32,
        }
    }

    /// `[u0, v0, u1, v1]` (ends exclusive) as [`momac_types::msg::CameraBlob::window_px`]
    /// carries them, saturated to `u16` (images are far smaller).
    pub fn corners_px(&self) -> [u16; 4] {
        let px = |x: u64| u16::try_from(x).unwrap_or(u16::MAX);
        let (u0, v0) = (u64::from(self.u0), u64::from(self.v0));
        [
            px(u0),
            px(v0),
            px(u0 + u64::from(self.width)),
            px(v0 + u64::from(self.height)),
        ]
    }

    /// Whether the window holds no pixel.
    pub fn is_empty(&self) -> bool {
        self.width == 0 || self.height == 0
    }

    /// Whether pixel `(u, v)` is inside.
    pub fn contains(&self, u: u32, v: u32) -> bool {
        u >= self.u0
            && v >= self.v0
            && u64::from(u) < u64::from(self.u0) + u64::from(self.width)
            && u64::from(v) < u64::from(self.v0) + u64::from(self.height)
    }

    /// The kernel's half-open window; `self` must already be clipped.
    pub(crate) fn window(self) -> Window {
        let (u0, v0) = (self.u0 as usize, self.v0 as usize);
        Window {
            u0,
            u1: u0 + self.width as usize,
            v0,
            v1: v0 + self.height as usize,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_cuts_the_far_sides_and_empties_outside_windows() {
        assert_eq!(
            Roi::new(600, 400, 100, 100).clip(640, 480),
            Roi::new(600, 400, 40, 80)
        );
        assert_eq!(
            Roi::new(10, 20, 30, 40).clip(640, 480),
            Roi::new(10, 20, 30, 40)
        );
        assert!(Roi::new(640, 0, 10, 10).clip(640, 480).is_empty());
        assert!(Roi::new(0, 480, 10, 10).clip(640, 480).is_empty());
        assert_eq!(
            Roi::new(u32::MAX, u32::MAX, u32::MAX, u32::MAX).clip(640, 480),
            Roi::default()
        );
        assert_eq!(
            Roi::new(5, 5, u32::MAX, u32::MAX).clip(640, 480),
            Roi::new(5, 5, 635, 475)
        );
    }

    #[test]
    fn centred_windows_are_cut_at_the_top_left() {
        assert_eq!(Roi::centred(100.4, 50.6, 10, 5), Roi::new(90, 46, 21, 11));
        assert_eq!(Roi::centred(3.0, 2.0, 10, 5), Roi::new(0, 0, 14, 8));
        assert!(Roi::centred(-30.0, 50.0, 10, 5).is_empty());
        assert!(Roi::centred(f64::NAN, 50.0, 10, 5).is_empty());
        assert!(Roi::centred(1e30, 50.0, 10, 5).is_empty());
    }

    #[test]
    fn intersections_are_the_common_pixels() {
        let a = Roi::new(10, 20, 30, 40);
        assert_eq!(
            a.intersect(Roi::new(30, 0, 100, 30)),
            Roi::new(30, 20, 10, 10)
        );
        assert_eq!(a.intersect(a), a);
        assert!(a.intersect(Roi::new(40, 20, 5, 5)).is_empty());
        assert_eq!(
            Roi::new(5, 5, u32::MAX, u32::MAX).intersect(Roi::new(0, 0, 640, 480)),
            Roi::new(5, 5, 635, 475)
        );
    }

    #[test]
    fn contains_is_half_open() {
        let r = Roi::new(10, 20, 3, 2);
        assert!(r.contains(10, 20) && r.contains(12, 21));
        assert!(!r.contains(13, 20) && !r.contains(10, 22) && !r.contains(9, 20));
    }
}
