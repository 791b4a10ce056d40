//! What a camera profile (`sim.toml`, [`CameraProfile`]) adds to the ideal rendering, prepared
//! once so that a frame stays cheap.
//!
//! - **Per image, fixed** (the cameras ride on the robot, so what moves with the robot stays
//!   put in the image): a smooth illumination gradient and the floor's specular highlights,
//!   added to the background; vignetting times the camera's gain, multiplying it. Both are
//!   tables of one entry a pixel, applied in one pass over each image.
//! - **Fixed in the world** (so they sweep through the image as the robot turns): the ceiling
//!   lamps, bright spheres drawn like the LED, and the window, a bright rectangle; their
//!   positions come from the profile and its seed.
//! - **Per frame**: the right camera's skew, the capture instant's jitter and whether a frame
//!   slot is dropped, each a pure function of the seed and the frame or slot number — a run
//!   is reproducible, and a test can ask what any frame will be.
//!
//! The light model of bright objects (LED, distractors, lamps) lives in the renderer
//! ([`SimRenderer::render_exposure`](super::SimRenderer::render_exposure)): coverage integrated
//! over the sub-exposures, times the profile's `led_gain`, plus a Gaussian halo, saturating.

use std::time::Duration;

use momac_types::config::CameraProfile;
use nalgebra::{Isometry3, Point3, Vector3};

use super::noise::{SplitMix64, mix};
use super::scene::{BrightObject, Scene, Window};
use crate::source::FrameGeometry;

/// Salts of the per-frame draws, so the skew, jitter and drop of one frame are independent.
const SALT_SKEW: u64 = 0x736B_6577; // "skew"
const SALT_JITTER: u64 = 0x6A69_7474; // "jitt"
const SALT_DROP: u64 = 0x6472_6F70; // "drop"

/// Unit of the multiplicative tables: 256 is a gain of 1.
pub(crate) const GAIN_ONE: u32 = 256;

/// A uniform draw in `[0, 1)` from the seed, a salt and a number.
fn uniform(seed: u64, salt: u64, n: u64) -> f64 {
    (mix(seed ^ mix(salt ^ mix(n))) >> 11) as f64 / (1u64 << 53) as f64
}

/// A camera profile made ready for rendering one frame geometry.
#[derive(Debug, Clone)]
pub(crate) struct Effects {
    profile: CameraProfile,
    /// Per camera: light added to the background (gradient and floor highlights), grey levels.
    pub(crate) add: [Vec<u8>; 2],
    /// Per camera: vignetting × the camera's gain, in units of [`GAIN_ONE`].
    pub(crate) mul: [Vec<u16>; 2],
    /// The lamps' centres, world frame `F0` mm.
    lamps_world_mm: Vec<Point3<f64>>,
    /// The window in the world frame `F0`.
    window_world: Option<Window>,
    /// The halo's 1-D Gaussian weights from the centre out (`kernel[0]` the centre; the 2-D
    /// kernel, their outer product, sums to 1); empty without bloom.
    pub(crate) kernel: Vec<f32>,
}

impl Effects {
    /// Prepares `profile` for images of `geometry`.
    pub(crate) fn new(profile: &CameraProfile, geometry: FrameGeometry) -> Self {
        let (w, h) = (geometry.width_px as usize, geometry.height_px as usize);
        let mut rng = SplitMix64::new(profile.seed() ^ 0x636C_7574); // "clut"
        let mut unit = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;

        // One gradient direction for the room, the same in both images.
        let phi = unit() * std::f64::consts::TAU;
        let (cx, cy) = (0.5 * (w as f64 - 1.0), 0.5 * (h as f64 - 1.0));
        let half_diagonal = cx.hypot(cy).max(1.0);
        let (dx, dy) = (phi.cos(), phi.sin());
        let gradient = f64::from(profile.gradient_grey());
        let mut add = [vec![0u8; w * h], vec![0u8; w * h]];
        let mut mul = [vec![0u16; w * h], vec![0u16; w * h]];
        let gains = [1.0, profile.right_gain()];
        for k in 0..2 {
            for v in 0..h {
                for u in 0..w {
                    let (x, y) = (
                        (u as f64 - cx) / half_diagonal,
                        (v as f64 - cy) / half_diagonal,
                    );
                    let g = gradient * 0.5 * (1.0 + x * dx + y * dy);
                    add[k][v * w + u] = g.round().clamp(0.0, 255.0) as u8;
                    let m = gains[k] * (1.0 - profile.vignetting() * (x * x + y * y));
                    mul[k][v * w + u] =
                        (m * f64::from(GAIN_ONE)).round().clamp(0.0, 65535.0) as u16;
                }
            }
            // Specular glints on the floor: the lower part of the image, each camera its own
            // (a reflection is seen at different places by the two cameras, as a real one).
            let r = profile.floor_highlight_radius_px();
            let peak = f64::from(profile.floor_highlight_grey());
            for _ in 0..profile.floor_highlight_count() {
                let (hu, hv) = (unit() * w as f64, (0.62 + 0.38 * unit()) * h as f64);
                let sigma2 = (0.5 * r).max(0.25).powi(2);
                let reach = (2.0 * r).ceil() as i64;
                for v in (hv as i64 - reach)..=(hv as i64 + reach) {
                    for u in (hu as i64 - reach)..=(hu as i64 + reach) {
                        if !(0..w as i64).contains(&u) || !(0..h as i64).contains(&v) {
                            continue;
                        }
                        let d2 = (u as f64 + 0.5 - hu).powi(2) + (v as f64 + 0.5 - hv).powi(2);
                        let g = peak * (-d2 / (2.0 * sigma2)).exp();
                        let px = &mut add[k][v as usize * w + u as usize];
                        *px = (f64::from(*px) + g).round().min(255.0) as u8;
                    }
                }
            }
        }

        let spread = profile.lamp_spread_mm();
        let lamps_world_mm = (0..profile.lamp_count())
            .map(|_| {
                Point3::new(
                    (2.0 * unit() - 1.0) * spread,
                    (2.0 * unit() - 1.0) * spread,
                    profile.lamp_height_mm(),
                )
            })
            .collect();

        let window_world = (profile.window_grey() > 0).then(|| {
            let c = Point3::from(profile.window_centre_mm());
            // Vertical, facing the world's vertical axis: its width runs horizontally,
            // perpendicular to the direction to the axis.
            let across = Vector3::new(-c.y, c.x, 0.0).normalize();
            let [width_mm, height_mm] = profile.window_size_mm();
            Window {
                centre_mm: c,
                half_u_mm: across * (0.5 * width_mm),
                half_v_mm: Vector3::z() * (0.5 * height_mm),
            }
        });

        let kernel = if profile.bloom_radius_px() > 0.0 && profile.bloom_fraction() > 0.0 {
            let sigma = 0.5 * profile.bloom_radius_px();
            let taps = profile.bloom_radius_px().ceil() as usize;
            let raw: Vec<f64> = (0..=taps)
                .map(|i| (-(i as f64).powi(2) / (2.0 * sigma * sigma)).exp())
                .collect();
            let sum = raw[0] + 2.0 * raw[1..].iter().sum::<f64>();
            raw.iter().map(|&x| (x / sum) as f32).collect()
        } else {
            Vec::new()
        };

        Self {
            profile: *profile,
            add,
            mul,
            lamps_world_mm,
            window_world,
            kernel,
        }
    }

    /// The profile.
    pub(crate) fn profile(&self) -> &CameraProfile {
        &self.profile
    }

    /// Right capture minus left capture of frame `sequence`, ns: uniform in `[0, max_skew]`.
    pub(crate) fn skew_ns(&self, sequence: u64) -> i64 {
        let max = self.profile.max_skew().as_nanos() as f64;
        (uniform(self.profile.seed(), SALT_SKEW, sequence) * max).round() as i64
    }

    /// How long after its grid slot frame slot `slot` is captured, ns.
    pub(crate) fn jitter_ns(&self, slot: u64) -> u64 {
        let max = self.profile.frame_jitter().as_nanos() as f64;
        (uniform(self.profile.seed(), SALT_JITTER, slot) * max).round() as u64
    }

    /// Whether grid slot `slot` gives no frame.
    pub(crate) fn dropped(&self, slot: u64) -> bool {
        uniform(self.profile.seed(), SALT_DROP, slot) < self.profile.drop_probability()
    }

    /// The offsets of the sub-exposures from a camera's capture instant, ns: `blur_samples`
    /// instants spread evenly over the exposure, centred on the capture instant (so a blurred
    /// blob's centroid stays where the stamp says).
    pub(crate) fn sub_exposure_offsets_ns(&self) -> impl Iterator<Item = i64> + '_ {
        let n = self.profile.blur_samples();
        let exposure = self.profile.exposure().as_nanos() as f64;
        (0..n).map(move |j| (exposure * ((j as f64 + 0.5) / n as f64 - 0.5)).round() as i64)
    }

    /// Adds the world-fixed clutter to `scene` (in the left camera frame, `left_from_world`
    /// mapping the world into it).
    pub(crate) fn add_clutter(&self, scene: &mut Scene, left_from_world: &Isometry3<f64>) {
        for lamp in &self.lamps_world_mm {
            let object = BrightObject::sphere(*lamp, self.profile.lamp_radius_mm());
            scene.push_lamp(object.transformed(left_from_world));
        }
        scene.set_window(self.window_world.map(|w| w.transformed(left_from_world)));
    }

    /// The lamps' centres, world frame mm.
    #[cfg(test)]
    pub(crate) fn lamps_world_mm(&self) -> &[Point3<f64>] {
        &self.lamps_world_mm
    }
}

/// The longest frame jitter a frame period allows: below half a period, so frames keep their
/// order and the grid its meaning.
pub(crate) fn max_jitter_for(period: Duration) -> Duration {
    period / 2
}
