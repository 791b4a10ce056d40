//! The renderer: bright objects drawn into both cameras' images through the full rig model.
//!
//! Rendering is *inverse*: a pixel is lit by the rays that leave the camera through it, and a
//! pixel's ray is its undistorted normalised coordinate `(x, y, 1)` — [`Camera::undistort`],
//! the exact inverse of the Bouguet projection (SPEC §3) — computed once per pixel at
//! construction. An object then covers a pixel where those rays pass within its radius of its
//! axis segment. So a blob lands exactly where [`Camera::project`] says, including at the
//! strongly distorted corners, and the renderer never evaluates the distortion polynomial
//! where it is not the lens (the right camera's `k1 = −0.355, k2 = 0` folds back 44° off axis:
//! projecting an object outside the field can land it inside the image; no pixel's ray goes
//! there, so nothing is drawn).
//!
//! Per frame and camera: one copy of the background, then per object only the pixels that can
//! see it. Which those are is decided with a Lipschitz bound instead of a projected box: the
//! distance from a point `p` to a ray through the origin changes by at most `|p|·δ` when the
//! ray turns by `δ`, so an object (segment `a–b`, radius `r`) is missed by every ray within
//! `δ` of a ray that passes farther than `r + max(|a|, |b|)·δ` from it. With 16×16-pixel tiles
//! (each with its centre ray and the largest angle to any ray inside it) that culls the image
//! in 1 200 tests per object, and inside a tile the same bound with a pixel's half-diagonal
//! classifies each pixel as surely covered, surely empty, or on the edge; only edge pixels are
//! supersampled (`s × s` sub-pixel rays, extrapolated from the pixel's ray and its neighbours'
//! — the undistortion map is smooth, so this is exact to far below a thousandth of a pixel).
//! Coverage `c` then blends the pixel towards the LED level, `v ← v + c·(led − v)`: the edge
//! carries the sub-pixel position, and overlapping objects compose like alpha layers.

use momac_types::geometry::{Camera, Pixel, StereoRig};
use nalgebra::{Isometry3, Vector3};

use momac_types::config::CameraProfile;

use super::SimOptions;
use super::noise;
use super::realism::{Effects, GAIN_ONE};
use super::scene::{BrightObject, SCENE_SLOTS, Scene, Window};
use crate::source::{FrameGeometry, Side, SourceError};

/// Side of a culling tile, px.
const TILE_PX: usize = 16;

/// An object nearer the camera's optical centre than its radius plus this is not drawn: the
/// camera would be inside it or touching it, which no real LED scene does.
const NEAR_MM: f64 = 1.0;

/// Largest image side accepted, px (the ray table is 8 bytes a pixel per camera).
const MAX_SIDE_PX: u32 = 4096;

/// The angle between two directions, rad (robust for tiny angles, unlike `acos`).
fn angle_between(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

/// A culling tile: a rectangle of pixels and a cone holding every ray through any point of it.
#[derive(Debug, Clone, Copy)]
struct Tile {
    u0: usize,
    v0: usize,
    u1: usize,
    v1: usize,
    /// Unit axis of the cone.
    axis: Vector3<f64>,
    /// Half-angle of the cone, rad.
    half_angle_rad: f64,
}

/// One camera's precomputed rays.
#[derive(Debug, Clone)]
struct CameraRays {
    width: usize,
    height: usize,
    /// Undistorted normalised `(x, y)` of every pixel centre, row-major: the ray `(x, y, 1)`.
    rays: Vec<[f32; 2]>,
    tiles: Vec<Tile>,
    /// Upper bound of the angle between a pixel centre's ray and the ray through any point of
    /// that pixel, rad.
    pixel_half_angle_rad: f64,
    /// Upper bound of the angle between the optical axis and any ray of the image, rad.
    field_half_angle_rad: f64,
}

impl CameraRays {
    /// Undistorts every pixel centre of `camera` and builds the culling tiles.
    fn new(camera: &Camera, side: Side) -> Result<Self, SourceError> {
        let (width, height) = (camera.width_px as usize, camera.height_px as usize);
        let mut rays = Vec::with_capacity(width * height);
        for v in 0..height {
            for u in 0..width {
                let n = camera
                    .undistort(Pixel::new(u as f64, v as f64))
                    .ok_or_else(|| SourceError::Config {
                        key: format!("rig.{side}"),
                        message: format!(
                            "the lens model has no inverse at pixel ({u}, {v}): the simulated \
                             camera cannot render through this calibration"
                        ),
                    })?;
                rays.push([n.x as f32, n.y as f32]);
            }
        }
        let mut this = Self {
            width,
            height,
            rays,
            tiles: Vec::new(),
            pixel_half_angle_rad: 0.0,
            field_half_angle_rad: 0.0,
        };

        // A pixel's points lie within half a step right/left plus half a step down/up of its
        // centre: bound the half-diagonal angle by half the sum of the two neighbour angles,
        // with 10 % to spare for the variation across the pixel.
        let mut worst: f64 = 0.0;
        let mut field: f64 = 0.0;
        for v in 0..height {
            for u in 0..width {
                let here = this.ray(u, v);
                let step = |du: usize, dv: usize| angle_between(&here, &this.ray(du, dv));
                let along_u = match (u + 1 < width, u > 0) {
                    (true, _) => step(u + 1, v),
                    (false, true) => step(u - 1, v),
                    _ => 0.0,
                };
                let along_v = match (v + 1 < height, v > 0) {
                    (true, _) => step(u, v + 1),
                    (false, true) => step(u, v - 1),
                    _ => 0.0,
                };
                worst = worst.max(0.5 * (along_u + along_v));
                field = field.max(angle_between(&here, &Vector3::z()));
            }
        }
        this.pixel_half_angle_rad = 1.1 * worst + 1e-9;
        this.field_half_angle_rad = field + this.pixel_half_angle_rad;

        for v0 in (0..height).step_by(TILE_PX) {
            for u0 in (0..width).step_by(TILE_PX) {
                let (u1, v1) = ((u0 + TILE_PX).min(width), (v0 + TILE_PX).min(height));
                let axis = this.ray((u0 + u1) / 2, (v0 + v1) / 2).normalize();
                let mut half: f64 = 0.0;
                for v in v0..v1 {
                    for u in u0..u1 {
                        half = half.max(angle_between(&axis, &this.ray(u, v)));
                    }
                }
                this.tiles.push(Tile {
                    u0,
                    v0,
                    u1,
                    v1,
                    axis,
                    half_angle_rad: 1.02 * (half + this.pixel_half_angle_rad),
                });
            }
        }
        Ok(this)
    }

    /// The (unnormalised) ray of pixel `(u, v)`.
    #[inline]
    fn ray(&self, u: usize, v: usize) -> Vector3<f64> {
        let [x, y] = self.rays[v * self.width + u];
        Vector3::new(f64::from(x), f64::from(y), 1.0)
    }

    /// The change of the ray `(x, y)` per pixel along `u` and along `v` at pixel `(u, v)`:
    /// central differences inside the image, one-sided at its border.
    #[inline]
    fn ray_steps(&self, u: usize, v: usize) -> ([f64; 2], [f64; 2]) {
        let at = |u: usize, v: usize| {
            let [x, y] = self.rays[v * self.width + u];
            [f64::from(x), f64::from(y)]
        };
        let diff = |a: [f64; 2], b: [f64; 2], n: f64| [(a[0] - b[0]) / n, (a[1] - b[1]) / n];
        let along = |lo: [f64; 2], hi: [f64; 2], span: f64| diff(hi, lo, span);
        let du = match (u > 0, u + 1 < self.width) {
            (true, true) => along(at(u - 1, v), at(u + 1, v), 2.0),
            (false, true) => along(at(u, v), at(u + 1, v), 1.0),
            (true, false) => along(at(u - 1, v), at(u, v), 1.0),
            (false, false) => [0.0; 2],
        };
        let dv = match (v > 0, v + 1 < self.height) {
            (true, true) => along(at(u, v - 1), at(u, v + 1), 2.0),
            (false, true) => along(at(u, v), at(u, v + 1), 1.0),
            (true, false) => along(at(u, v - 1), at(u, v), 1.0),
            (false, false) => [0.0; 2],
        };
        (du, dv)
    }
}

/// An object ready for the per-ray test in one camera's frame.
#[derive(Debug, Clone, Copy)]
struct Prepared {
    a: Vector3<f64>,
    e: Vector3<f64>,
    aa: f64,
    ae: f64,
    ee: f64,
    radius_mm: f64,
    /// `max(|a|, |b|)`: how fast the ray–object distance can change with the ray's angle, mm/rad.
    lipschitz_mm: f64,
}

impl Prepared {
    /// The object in the camera's frame, or `None` when it cannot be seen: not drawable,
    /// containing (or within [`NEAR_MM`] of) the optical centre, or wholly outside the cone
    /// of the image's rays (which takes out everything behind the camera).
    fn new(object: &BrightObject, field_half_angle_rad: f64) -> Option<Self> {
        if !object.is_drawable() {
            return None;
        }
        let (a, b) = (object.a_mm.coords, object.b_mm.coords);
        let e = b - a;
        let (aa, ae, ee) = (a.dot(&a), a.dot(&e), e.dot(&e));
        let s = if ee > 0.0 {
            (-ae / ee).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let r = object.radius_mm;
        if (a + e * s).norm() <= r + NEAR_MM {
            return None;
        }
        // The bounding sphere of the capsule subtends at most asin(R/|m|) around its centre m.
        let m = a + 0.5 * e;
        let bound = 0.5 * ee.sqrt() + r;
        if m.norm() > bound {
            let off_axis = angle_between(&m, &Vector3::z());
            if off_axis - (bound / m.norm()).asin() > field_half_angle_rad {
                return None;
            }
        }
        Some(Self {
            a,
            e,
            aa,
            ae,
            ee,
            radius_mm: r,
            lipschitz_mm: a.norm().max(b.norm()),
        })
    }

    /// For a ray through the origin along `d` (any length): the squared distance from the
    /// object's axis segment to the ray's line, and whether the nearest segment point lies in
    /// front of the camera along the ray. The squared distance from `a + s·e` to the line is
    /// a convex quadratic in `s`, minimised in closed form and clamped to the segment.
    #[inline]
    fn distance2(&self, d: &Vector3<f64>) -> (f64, bool) {
        let inv = 1.0 / d.dot(d);
        let (pa, pe) = (self.a.dot(d), self.e.dot(d));
        let c0 = self.aa - pa * pa * inv;
        let c1 = self.ae - pa * pe * inv;
        let c2 = self.ee - pe * pe * inv;
        let s = if c2 > 1e-12 * self.ee {
            (-c1 / c2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        ((c0 + s * (2.0 * c1 + s * c2)).max(0.0), pa + s * pe > 0.0)
    }

    /// Whether the ray along `d` hits the object. With the optical centre outside the
    /// capsule, a ray whose line passes within the radius hits it in front exactly when the
    /// nearest segment point is in front (the rays' hit interval cannot straddle the centre).
    #[inline]
    fn hits(&self, d: &Vector3<f64>) -> bool {
        let (q, front) = self.distance2(d);
        front && q < self.radius_mm * self.radius_mm
    }
}

/// A pixel rectangle `[u0, u1) × [v0, v1)`.
#[derive(Debug, Clone, Copy)]
struct Rect {
    u0: usize,
    v0: usize,
    u1: usize,
    v1: usize,
}

impl Rect {
    const EMPTY: Self = Self {
        u0: usize::MAX,
        v0: usize::MAX,
        u1: 0,
        v1: 0,
    };

    #[inline]
    fn include(&mut self, u: usize, v: usize) {
        self.u0 = self.u0.min(u);
        self.v0 = self.v0.min(v);
        self.u1 = self.u1.max(u + 1);
        self.v1 = self.v1.max(v + 1);
    }

    /// Grown by `by` on every side, clipped to a `w × h` image.
    fn grown(self, by: usize, w: usize, h: usize) -> Self {
        Self {
            u0: self.u0.saturating_sub(by),
            v0: self.v0.saturating_sub(by),
            u1: (self.u1 + by).min(w),
            v1: (self.v1 + by).min(h),
        }
    }
}

/// The renderer's per-frame working memory for [`SimRenderer::render_exposure`], allocated
/// once: an object's coverage and the halo's horizontal pass, one value a pixel, kept zero
/// between objects.
#[derive(Debug, Clone)]
pub struct RenderScratch {
    coverage: Vec<f32>,
    rows: Vec<f32>,
}

impl RenderScratch {
    /// Scratch for images of `geometry`.
    pub fn new(geometry: FrameGeometry) -> Self {
        let len = geometry.image_len();
        Self {
            coverage: vec![0.0; len],
            rows: vec![0.0; len],
        }
    }
}

/// What one [`SimRenderer::render`] call drew, per camera (`[left, right]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RenderStats {
    /// Objects that lit at least one pixel.
    pub objects_drawn: [u32; 2],
    /// Pixels any object covered, even partly.
    pub lit_px: [u32; 2],
    /// Pixels whose rays were tested against an object (the renderer's work).
    pub tested_px: [u32; 2],
}

/// Renders a [`Scene`] into a left and a right mono8 image through the full rig model
/// (distortion included), on a moving, seeded noise background. Construction does the
/// expensive part once (undistorting every pixel of both cameras); a frame then costs one
/// background copy per image plus the pixels near the objects (the ignored `render_time`
/// test measures it).
#[derive(Debug, Clone)]
pub struct SimRenderer {
    rig: StereoRig,
    options: SimOptions,
    geometry: FrameGeometry,
    cameras: [CameraRays; 2],
    noise: Vec<u8>,
    /// Sub-pixel sample offsets in pixels, `(du, dv)` in `(−½, ½)`.
    subsamples: Vec<(f64, f64)>,
    /// The camera profile's effects; `None` for an ideal profile.
    effects: Option<Effects>,
    /// Tests only: supersample every pixel of the image (no culling, no shortcuts), the
    /// reference the fast path must equal.
    #[cfg(test)]
    pub(crate) brute_force: bool,
}

impl SimRenderer {
    /// A renderer for `rig`'s two cameras (both must have the same image size: one frame
    /// geometry).
    ///
    /// # Errors
    ///
    /// [`SourceError::Config`] for unusable options ([`SimOptions::validate`]), cameras of
    /// different or unsupported sizes, or a calibration whose lens model cannot be inverted
    /// somewhere in the image.
    pub fn new(rig: &StereoRig, options: &SimOptions) -> Result<Self, SourceError> {
        Self::with_profile(rig, options, &CameraProfile::ideal())
    }

    /// A renderer for `rig`'s two cameras that draws through the camera `profile`
    /// (`sim.toml`): an ideal profile renders exactly as [`SimRenderer::new`].
    ///
    /// # Errors
    ///
    /// As [`SimRenderer::new`].
    pub fn with_profile(
        rig: &StereoRig,
        options: &SimOptions,
        profile: &CameraProfile,
    ) -> Result<Self, SourceError> {
        options.validate()?;
        let (l, r) = (&rig.left, &rig.right);
        if (l.width_px, l.height_px) != (r.width_px, r.height_px) {
            return Err(SourceError::Config {
                key: "rig".into(),
                message: format!(
                    "the left camera is {}x{} but the right {}x{}: a stereo frame has one size",
                    l.width_px, l.height_px, r.width_px, r.height_px
                ),
            });
        }
        if l.width_px == 0 || l.height_px == 0 || l.width_px.max(l.height_px) > MAX_SIDE_PX {
            return Err(SourceError::Config {
                key: "rig.left".into(),
                message: format!(
                    "image {}x{}: the simulated camera renders 1 to {MAX_SIDE_PX} px a side",
                    l.width_px, l.height_px
                ),
            });
        }
        let geometry = FrameGeometry::mono8(l.width_px, l.height_px);
        let cameras = [
            CameraRays::new(l, Side::Left)?,
            CameraRays::new(r, Side::Right)?,
        ];
        let extra = noise::EXTRA_ROWS * geometry.width_px as usize;
        let noise = noise::background(
            geometry.image_len() + extra,
            options.background_mean_grey,
            options.background_noise_grey,
            options.seed,
        );
        let s = options.supersample as usize;
        let at = |i: usize| (i as f64 + 0.5) / s as f64 - 0.5;
        let subsamples = (0..s * s).map(|k| (at(k % s), at(k / s))).collect();
        Ok(Self {
            rig: rig.clone(),
            options: *options,
            geometry,
            cameras,
            noise,
            subsamples,
            effects: (!profile.is_ideal()).then(|| Effects::new(profile, geometry)),
            #[cfg(test)]
            brute_force: false,
        })
    }

    /// The same renderer (rig, options, rays) through another camera profile: cheap, where
    /// [`SimRenderer::with_profile`] undistorts every pixel again.
    pub fn reprofiled(&self, profile: &CameraProfile) -> Self {
        let mut other = self.clone();
        other.effects = (!profile.is_ideal()).then(|| Effects::new(profile, self.geometry));
        other
    }

    /// The shape of both images.
    pub fn geometry(&self) -> FrameGeometry {
        self.geometry
    }

    /// The rig the renderer draws through.
    pub fn rig(&self) -> &StereoRig {
        &self.rig
    }

    /// The options it was built with.
    pub fn options(&self) -> &SimOptions {
        &self.options
    }

    /// The camera profile's effects (`None`: ideal).
    pub(crate) fn effects(&self) -> Option<&Effects> {
        self.effects.as_ref()
    }

    /// The camera profile it draws through.
    pub fn profile(&self) -> CameraProfile {
        self.effects
            .as_ref()
            .map_or_else(CameraProfile::ideal, |e| *e.profile())
    }

    /// Draws one exposure of the camera profile: `scenes[k]` are camera `k`'s (0 left,
    /// 1 right) scenes at its sub-exposure instants, all in the left camera frame `FL` (the
    /// right camera's taken at its own, skewed instants). Per image:
    ///
    /// 1. the moving noise background, plus the fixed illumination (gradient, floor
    ///    highlights), times vignetting and the camera's gain, saturating;
    /// 2. the window of the middle sub-exposure (light added, saturating);
    /// 3. object by object (target, distractors, lamps): its coverage averaged over the
    ///    sub-exposures (the motion blur), spread by the Gaussian halo, and composited as
    ///    light `led · led_gain · (coverage + bloom_fraction · halo)` over the background it
    ///    hides, times the vignetting and gain — so partly covered pixels saturate too and the
    ///    blob grows past the geometric disc.
    ///
    /// With an ideal profile (or empty scene lists) it draws `scenes[0]`'s middle scene as
    /// [`SimRenderer::render`] does. No allocation: `scratch` holds the coverage.
    ///
    /// # Errors
    ///
    /// [`SourceError::BufferLength`] unless both buffers hold exactly one image (or the
    /// scratch is for another geometry).
    pub fn render_exposure(
        &self,
        scenes: [&[Scene]; 2],
        frame: u64,
        left: &mut [u8],
        right: &mut [u8],
        scratch: &mut RenderScratch,
    ) -> Result<RenderStats, SourceError> {
        let Some(effects) = &self.effects else {
            let scene = scenes[0]
                .get(scenes[0].len() / 2)
                .copied()
                .unwrap_or_default();
            return self.render(&scene, frame, left, right);
        };
        self.geometry.check_buffers(left, right)?;
        let len = self.geometry.image_len();
        if scratch.coverage.len() != len || scratch.rows.len() != len {
            return Err(SourceError::BufferLength {
                which: Side::Left,
                expected: len,
                actual: scratch.coverage.len(),
                width_px: self.geometry.width_px,
                height_px: self.geometry.height_px,
            });
        }
        let extra = self.noise.len() - len;
        let mut stats = RenderStats::default();
        let frames: [(&mut [u8], Isometry3<f64>); 2] = [
            (left, Isometry3::identity()),
            (right, self.rig.right_from_left),
        ];
        for (k, (image, camera_from_left)) in frames.into_iter().enumerate() {
            let offset = noise::offset(self.options.seed, frame, k as u64, extra);
            let (add, mul) = (&effects.add[k], &effects.mul[k]);
            for (((px, &n), &a), &m) in image
                .iter_mut()
                .zip(&self.noise[offset..offset + len])
                .zip(add.iter())
                .zip(mul.iter())
            {
                let v = ((u32::from(n) + u32::from(a)) * u32::from(m)) / GAIN_ONE;
                *px = v.min(255) as u8;
            }
            let rays = &self.cameras[k];
            let subs = scenes[k];
            if let Some(window) = subs.get(subs.len() / 2).and_then(Scene::window) {
                let grey = effects.profile().window_grey();
                self.draw_window(
                    rays,
                    &window.transformed(&camera_from_left),
                    grey,
                    mul,
                    image,
                );
            }
            let weight = 1.0 / (subs.len().max(1) * self.subsamples.len()) as f32;
            for slot in 0..SCENE_SLOTS {
                let mut rect = Rect::EMPTY;
                let mut lit_any = false;
                for scene in subs {
                    let Some(object) = scene.slot(slot) else {
                        continue;
                    };
                    let object = object.transformed(&camera_from_left);
                    let Some(prepared) = Prepared::new(&object, rays.field_half_angle_rad) else {
                        continue;
                    };
                    let coverage = &mut scratch.coverage;
                    let (lit, tested) = self.cover(rays, &prepared, |u, v, index, hits| {
                        coverage[index] += hits as f32 * weight;
                        rect.include(u, v);
                    });
                    lit_any |= lit > 0;
                    stats.tested_px[k] += tested;
                }
                if !lit_any {
                    continue;
                }
                stats.objects_drawn[k] += 1;
                stats.lit_px[k] += self.composite(effects, rect, mul, image, scratch);
            }
        }
        Ok(stats)
    }

    /// Composites the coverage of one object inside `rect` (grown by the halo) into `image`
    /// and clears the scratch there; returns the pixels the object itself covered.
    fn composite(
        &self,
        effects: &Effects,
        rect: Rect,
        mul: &[u16],
        image: &mut [u8],
        scratch: &mut RenderScratch,
    ) -> u32 {
        let (w, h) = (
            self.geometry.width_px as usize,
            self.geometry.height_px as usize,
        );
        let kernel = &effects.kernel;
        let reach = kernel.len().saturating_sub(1);
        let rect = rect.grown(reach, w, h);
        let profile = effects.profile();
        let level = f32::from(self.options.led_grey);
        let gain = profile.led_gain() as f32;
        let fraction = profile.bloom_fraction() as f32;
        let RenderScratch { coverage, rows } = scratch;
        // Horizontal pass of the separable halo into `rows`.
        if reach > 0 {
            for v in rect.v0..rect.v1 {
                let row = v * w;
                for u in rect.u0..rect.u1 {
                    let mut sum = kernel[0] * coverage[row + u];
                    for (t, &k) in kernel.iter().enumerate().skip(1) {
                        if u >= rect.u0 + t {
                            sum += k * coverage[row + u - t];
                        }
                        if u + t < rect.u1 {
                            sum += k * coverage[row + u + t];
                        }
                    }
                    rows[row + u] = sum;
                }
            }
        }
        let mut lit = 0;
        for v in rect.v0..rect.v1 {
            for u in rect.u0..rect.u1 {
                let index = v * w + u;
                let c = coverage[index];
                let mut halo = 0.0;
                if reach > 0 {
                    halo = kernel[0] * rows[index];
                    for (t, &k) in kernel.iter().enumerate().skip(1) {
                        if v >= rect.v0 + t {
                            halo += k * rows[index - t * w];
                        }
                        if v + t < rect.v1 {
                            halo += k * rows[index + t * w];
                        }
                    }
                }
                if c <= 0.0 && halo <= 0.0 {
                    continue;
                }
                lit += u32::from(c > 0.0);
                let light =
                    level * gain * (c + fraction * halo) * f32::from(mul[index]) / GAIN_ONE as f32;
                let hidden = c.min(1.0);
                let out = f32::from(image[index]) * (1.0 - hidden) + light;
                image[index] = out.round().clamp(0.0, 255.0) as u8;
            }
        }
        for v in rect.v0..rect.v1 {
            let span = v * w + rect.u0..v * w + rect.u1;
            coverage[span.clone()].fill(0.0);
            if reach > 0 {
                rows[span].fill(0.0);
            }
        }
        lit
    }

    /// Adds the window's light (`grey` × vignetting × gain, saturating) to every pixel whose
    /// ray meets it in front of the camera. Tiles whose cone misses the window's bounding
    /// sphere are skipped.
    fn draw_window(
        &self,
        rays: &CameraRays,
        window: &Window,
        grey: u8,
        mul: &[u16],
        image: &mut [u8],
    ) {
        let c = window.centre_mm.coords;
        let (a, b) = (window.half_u_mm, window.half_v_mm);
        let n = a.cross(&b);
        let (aa, bb) = (a.norm_squared(), b.norm_squared());
        if !(aa > 0.0 && bb > 0.0 && n.norm() > 0.0 && c.iter().all(|x| x.is_finite())) {
            return;
        }
        let radius = (aa + bb).sqrt();
        let distance = c.norm();
        let spread = if distance > radius {
            (radius / distance).asin()
        } else {
            std::f64::consts::PI
        };
        if distance > radius
            && angle_between(&c, &Vector3::z()) - spread > rays.field_half_angle_rad
        {
            return;
        }
        let cn = c.dot(&n);
        let grey = u32::from(grey);
        for tile in &rays.tiles {
            if angle_between(&tile.axis, &c) > tile.half_angle_rad + spread {
                continue;
            }
            for v in tile.v0..tile.v1 {
                for u in tile.u0..tile.u1 {
                    let d = rays.ray(u, v);
                    let dn = d.dot(&n);
                    if dn.abs() < 1e-12 {
                        continue;
                    }
                    let t = cn / dn;
                    if t <= 0.0 {
                        continue;
                    }
                    let p = d * t - c;
                    if p.dot(&a).abs() > aa || p.dot(&b).abs() > bb {
                        continue;
                    }
                    let index = v * rays.width + u;
                    let add = grey * u32::from(mul[index]) / GAIN_ONE;
                    image[index] = (u32::from(image[index]) + add).min(255) as u8;
                }
            }
        }
    }

    /// Draws `scene` (objects in the left camera frame `FL`) into `left` and `right`: first
    /// each image's background (frame `frame`'s offset into the noise buffer, so the noise
    /// moves from frame to frame yet a frame number always gives the same image), then every
    /// object the camera can see. The right camera sees the scene through the rig's
    /// extrinsics, `X_R = R·X_L + T` (SPEC §3). Objects behind a camera, outside its field or
    /// around its optical centre are simply not drawn in it. No allocation.
    ///
    /// # Errors
    ///
    /// [`SourceError::BufferLength`] unless both buffers hold exactly one image.
    pub fn render(
        &self,
        scene: &Scene,
        frame: u64,
        left: &mut [u8],
        right: &mut [u8],
    ) -> Result<RenderStats, SourceError> {
        self.geometry.check_buffers(left, right)?;
        let len = self.geometry.image_len();
        let extra = self.noise.len() - len;
        let mut stats = RenderStats::default();
        let frames: [(&mut [u8], Isometry3<f64>); 2] = [
            (left, Isometry3::identity()),
            (right, self.rig.right_from_left),
        ];
        for (k, (image, camera_from_left)) in frames.into_iter().enumerate() {
            let offset = noise::offset(self.options.seed, frame, k as u64, extra);
            image.copy_from_slice(&self.noise[offset..offset + len]);
            let rays = &self.cameras[k];
            for object in scene.objects() {
                let object = object.transformed(&camera_from_left);
                let Some(prepared) = Prepared::new(&object, rays.field_half_angle_rad) else {
                    continue;
                };
                let (lit, tested) = self.draw(rays, &prepared, image);
                stats.objects_drawn[k] += u32::from(lit > 0);
                stats.lit_px[k] += lit;
                stats.tested_px[k] += tested;
            }
        }
        Ok(stats)
    }

    /// Blends one object into one image; returns (pixels lit, pixels tested).
    fn draw(&self, rays: &CameraRays, object: &Prepared, image: &mut [u8]) -> (u32, u32) {
        #[cfg(test)]
        if self.brute_force {
            return self.draw_brute_force(rays, object, image);
        }
        self.cover(rays, object, |_, _, index, hits| {
            self.blend(&mut image[index], hits)
        })
    }

    /// Calls `hit(u, v, index, hits)` for every pixel the object covers at least partly, with
    /// how many of its `s²` sub-pixel rays hit it; returns (pixels lit, pixels tested).
    #[inline]
    fn cover(
        &self,
        rays: &CameraRays,
        object: &Prepared,
        mut hit: impl FnMut(usize, usize, usize, usize),
    ) -> (u32, u32) {
        let r = object.radius_mm;
        let margin = object.lipschitz_mm * rays.pixel_half_angle_rad;
        let (inside2, outside2) = ((r - margin).max(0.0).powi(2), (r + margin).powi(2));
        let (mut lit, mut tested) = (0u32, 0u32);
        for tile in &rays.tiles {
            let (q, _) = object.distance2(&tile.axis);
            let reach = r + object.lipschitz_mm * tile.half_angle_rad;
            if q > reach * reach {
                continue;
            }
            for v in tile.v0..tile.v1 {
                for u in tile.u0..tile.u1 {
                    tested += 1;
                    let (q, front) = object.distance2(&rays.ray(u, v));
                    let index = v * rays.width + u;
                    if q > outside2 {
                        continue;
                    }
                    let hits = if front && q < inside2 {
                        self.subsamples.len()
                    } else {
                        self.count_hits(rays, object, u, v)
                    };
                    if hits > 0 {
                        lit += 1;
                        hit(u, v, index, hits);
                    }
                }
            }
        }
        (lit, tested)
    }

    /// How many of pixel `(u, v)`'s sub-pixel rays hit the object.
    #[inline]
    fn count_hits(&self, rays: &CameraRays, object: &Prepared, u: usize, v: usize) -> usize {
        let centre = rays.ray(u, v);
        let (du, dv) = rays.ray_steps(u, v);
        self.subsamples
            .iter()
            .filter(|&&(su, sv)| {
                let d = Vector3::new(
                    centre.x + su * du[0] + sv * dv[0],
                    centre.y + su * du[1] + sv * dv[1],
                    1.0,
                );
                object.hits(&d)
            })
            .count()
    }

    /// `v ← v + c·(led − v)` with coverage `c = hits / s²`, rounded to the nearest level.
    #[inline]
    fn blend(&self, pixel: &mut u8, hits: usize) {
        let n = self.subsamples.len();
        let led = self.options.led_grey;
        if hits >= n {
            *pixel = led;
            return;
        }
        let (v, led) = (f64::from(*pixel), f64::from(led));
        *pixel = (v + hits as f64 / n as f64 * (led - v))
            .round()
            .clamp(0.0, 255.0) as u8;
    }

    /// The reference: every pixel of the image supersampled, no culling.
    #[cfg(test)]
    fn draw_brute_force(
        &self,
        rays: &CameraRays,
        object: &Prepared,
        image: &mut [u8],
    ) -> (u32, u32) {
        let mut lit = 0;
        for v in 0..rays.height {
            for u in 0..rays.width {
                let hits = self.count_hits(rays, object, u, v);
                if hits > 0 {
                    lit += 1;
                    self.blend(&mut image[v * rays.width + u], hits);
                }
            }
        }
        (lit, (rays.width * rays.height) as u32)
    }

    /// Tests only: the field half-angle and the pixel half-angle of a camera, rad.
    #[cfg(test)]
    pub(crate) fn angles(&self, side: Side) -> (f64, f64) {
        let c = &self.cameras[usize::from(side == Side::Right)];
        (c.field_half_angle_rad, c.pixel_half_angle_rad)
    }
}
