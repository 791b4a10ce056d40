//! Synthetic cluttered camera images with one LED, randomised from a seed: what a room looks
//! like to the segmenter (for its tests and the benchmark; no renderer needed).
//!
//! A scene is a mono8 image with, each drawn or not at random:
//!
//! - a dark background with a **smooth illumination gradient** (a linear ramp and a broad
//!   light pool), whose crest sometimes clears the threshold over a large, dull region;
//! - a **window**: a bright rectangle (often saturated, sometimes divided into panes by
//!   mullions), possibly cut by the image edge;
//! - **ceiling lamps** in the top of the image: saturated tubes or panels (rectangles);
//! - **specular highlights** in the bottom of the image: small saturated glints;
//! - the **LED**: a saturated disc with a bloom halo that falls off smoothly, placed clear of
//!   the other objects and in front of a background below the threshold;
//! - Gaussian pixel noise over everything.
//!
//! [`Scene::led_u_px`], [`Scene::led_v_px`] are where the LED is: the truth a selection is
//! checked against.

/// A reproducible xorshift stream (no dependency).
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A stream from `seed` (any value; 0 is replaced).
    pub fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [a, b).
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }

    /// Standard normal (Box–Muller).
    pub fn gaussian(&mut self) -> f64 {
        let (a, b) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

/// An axis-aligned rectangle, px (columns `u0..u1`, rows `v0..v1`).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rect {
    u0: f64,
    v0: f64,
    u1: f64,
    v1: f64,
}

impl Rect {
    fn contains(&self, u: f64, v: f64) -> bool {
        u >= self.u0 && u < self.u1 && v >= self.v0 && v < self.v1
    }

    fn grown(&self, by: f64) -> Self {
        Self {
            u0: self.u0 - by,
            v0: self.v0 - by,
            u1: self.u1 + by,
            v1: self.v1 + by,
        }
    }
}

/// One generated image and where its LED is.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Width, px.
    pub width_px: u32,
    /// Height, px.
    pub height_px: u32,
    /// The pixels, row after row, tightly packed.
    pub image: Vec<u8>,
    /// The LED's centre column, px.
    pub led_u_px: f64,
    /// The LED's centre row, px.
    pub led_v_px: f64,
    /// The LED core's radius, px (its bloom reaches further).
    pub led_radius_px: f64,
    /// What was drawn besides the LED: window, panes, lamps, highlights, a gradient crest
    /// above the threshold.
    pub clutter: Clutter,
}

/// What a [`Scene`] holds besides the LED.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Clutter {
    /// A window was drawn.
    pub window: bool,
    /// …divided into panes.
    pub panes: bool,
    /// Ceiling lamps drawn.
    pub lamps: u32,
    /// Specular highlights drawn.
    pub highlights: u32,
    /// The illumination gradient's crest rises above grey 200.
    pub bright_gradient: bool,
}

/// Generates the cluttered scene of `seed`, `width × height` px, with an LED core of radius
/// `led_radius_px` (bloom extra).
pub fn cluttered(seed: u64, width_px: u32, height_px: u32, led_radius_px: f64) -> Scene {
    let mut rng = Rng::new(seed);
    let (w, h) = (f64::from(width_px), f64::from(height_px));
    let mut clutter = Clutter::default();

    // Background: base + linear ramp + a broad light pool.
    let base = rng.range(5.0, 35.0);
    let ramp = rng.range(0.0, 90.0);
    let ramp_dir = rng.range(0.0, std::f64::consts::TAU);
    let (rc, rs) = (ramp_dir.cos(), ramp_dir.sin());
    let pool_u = rng.range(0.0, w);
    let pool_v = rng.range(0.0, h);
    let pool_sigma = rng.range(0.15, 0.4) * w;
    clutter.bright_gradient = rng.chance(0.3);
    let pool_peak = if clutter.bright_gradient {
        rng.range(205.0, 225.0)
    } else {
        rng.range(60.0, 170.0)
    };
    let background = |u: f64, v: f64| {
        let ramp_here = ramp * (0.5 + 0.5 * ((u / w - 0.5) * rc + (v / h - 0.5) * rs));
        let d2 = (u - pool_u).powi(2) + (v - pool_v).powi(2);
        let pool = (pool_peak - base) * (-d2 / (2.0 * pool_sigma * pool_sigma)).exp();
        (base + pool)
            .max(base + ramp_here)
            .min(pool_peak.max(base + ramp))
    };

    let mut keep_out: Vec<Rect> = Vec::new();
    // A window, perhaps cut by the edge, perhaps in panes.
    let mut window = None;
    if rng.chance(0.7) {
        clutter.window = true;
        let (ww, wh) = (rng.range(110.0, 240.0), rng.range(90.0, 200.0));
        let u0 = rng.range(-0.3 * ww, w - 0.7 * ww);
        let v0 = rng.range(-0.3 * wh, 0.6 * h);
        let rect = Rect {
            u0,
            v0,
            u1: u0 + ww,
            v1: v0 + wh,
        };
        clutter.panes = rng.chance(0.5);
        let level = if rng.chance(0.7) {
            255.0
        } else {
            rng.range(225.0, 250.0)
        };
        window = Some((rect, level));
        keep_out.push(rect);
    }
    // Ceiling lamps: tubes or panels in the top 30 %.
    let mut lamps = Vec::new();
    for _ in 0..rng.range(0.0, 3.0) as u32 {
        let tube = rng.chance(0.5);
        let (lw, lh) = if tube {
            (rng.range(50.0, 140.0), rng.range(5.0, 10.0))
        } else {
            (rng.range(30.0, 70.0), rng.range(20.0, 45.0))
        };
        let u0 = rng.range(-10.0, w - lw + 10.0);
        let v0 = rng.range(0.0, 0.3 * h - lh);
        let rect = Rect {
            u0,
            v0,
            u1: u0 + lw,
            v1: v0 + lh,
        };
        lamps.push(rect);
        keep_out.push(rect);
    }
    clutter.lamps = lamps.len() as u32;
    // Specular highlights: small glints in the bottom 40 %.
    let mut glints = Vec::new();
    for _ in 0..rng.range(0.0, 9.0) as u32 {
        let (u, v) = (rng.range(0.0, w), rng.range(0.6 * h, h));
        let sigma = rng.range(0.6, 1.6);
        glints.push((u, v, sigma));
        keep_out.push(
            Rect {
                u0: u,
                v0: v,
                u1: u,
                v1: v,
            }
            .grown(4.0 * sigma),
        );
    }
    clutter.highlights = glints.len() as u32;

    // The LED, clear of everything else by its bloom and a margin.
    let bloom_px = 0.6 * led_radius_px + 1.0;
    let reach = led_radius_px + 3.0 * bloom_px + 4.0;
    let (mut led_u, mut led_v) = (0.5 * w, 0.5 * h);
    for _ in 0..1000 {
        led_u = rng.range(reach, w - reach);
        led_v = rng.range(reach, h - reach);
        // Not in front of a background that clears the threshold itself: the LED would merge
        // with it (a limit of any one-threshold selection, documented in the crate).
        let dim = background(led_u, led_v) < 170.0;
        if dim
            && !keep_out
                .iter()
                .any(|r| r.grown(reach).contains(led_u, led_v))
        {
            break;
        }
    }

    let mut image = vec![0u8; (width_px * height_px) as usize];
    for v in 0..height_px {
        for u in 0..width_px {
            let (uf, vf) = (f64::from(u), f64::from(v));
            let mut g = background(uf, vf);
            if let Some((rect, level)) = window
                && rect.contains(uf, vf)
            {
                let mullion = clutter.panes && {
                    let (mu, mv) = (0.5 * (rect.u0 + rect.u1), 0.5 * (rect.v0 + rect.v1));
                    (uf - mu).abs() < 4.0 || (vf - mv).abs() < 4.0
                };
                if !mullion {
                    g = level;
                }
            }
            if lamps.iter().any(|r| r.contains(uf, vf)) {
                g = 255.0;
            }
            for &(gu, gv, sigma) in &glints {
                let d2 = (uf - gu).powi(2) + (vf - gv).powi(2);
                g = g.max(300.0 * (-d2 / (2.0 * sigma * sigma)).exp());
            }
            let d = (uf - led_u).hypot(vf - led_v);
            let led = if d <= led_radius_px {
                255.0
            } else {
                255.0 * (-(d - led_radius_px).powi(2) / (2.0 * bloom_px * bloom_px)).exp()
            };
            g = g.max(led) + 2.0 * rng.gaussian();
            image[(v * width_px + u) as usize] = g.round().clamp(0.0, 255.0) as u8;
        }
    }
    Scene {
        width_px,
        height_px,
        image,
        led_u_px: led_u,
        led_v_px: led_v,
        led_radius_px,
        clutter,
    }
}
