//! The simulated stereo camera: what the two cameras of the rig would see of the simulator's
//! world, rendered through the full calibrated camera model (SPEC §1–§3), for everyone without
//! the robot.
//!
//! - [`SimRenderer`] draws a [`Scene`] — the LED target (a sphere, or a capsule for an
//!   elongated target) and distractor spheres, in the left camera frame `FL` — into a left
//!   and a right mono8 image, written straight into the caller's buffers: a dark noisy
//!   background (one copy from a pre-generated noise buffer per image) and the objects as
//!   saturated, anti-aliased blobs. Pixels are lit by inverse mapping through the lens model
//!   (each pixel's undistorted ray, computed once), so a blob sits where
//!   [`Camera::project`](momac_types::geometry::Camera::project) puts its centre, distortion
//!   included.
//! - [`SimSource`] is the [`StereoSource`](crate::source::StereoSource) the `capture` process
//!   runs in simulation: fed with `sim/world` truths ([`SimSource::observe`]), paced on its
//!   own frame grid ([`SimSource::next_due_ns`]), and rendering each frame at its capture
//!   instant from the last two truths ([`truth_at`]).
//!
//! Like the rest of this crate, it knows nothing of iceoryx2.
//!
//! ```
//! use momac_capture::sim_source::{BrightObject, Scene, SimOptions, SimRenderer};
//! use momac_capture::source::FrameGeometry;
//! use momac_types::geometry::StereoRig;
//! use nalgebra::Point3;
//!
//! let rig = StereoRig::thesis();
//! let renderer = SimRenderer::new(&rig, &SimOptions::default())?;
//! assert_eq!(renderer.geometry(), FrameGeometry::mono8(640, 480));
//!
//! // An LED of radius 10 mm, 800 mm in front of the left camera.
//! let led = Point3::new(40.0, -30.0, 800.0);
//! let scene = Scene::with_target(BrightObject::sphere(led, 10.0));
//! let (mut left, mut right) = (vec![0u8; 640 * 480], vec![0u8; 640 * 480]);
//! let stats = renderer.render(&scene, 1, &mut left, &mut right)?;
//! assert_eq!(stats.objects_drawn, [1, 1]);
//!
//! // Saturated where the LED is, dark elsewhere.
//! let px = rig.left.project(&led).unwrap();
//! assert_eq!(left[px.v.round() as usize * 640 + px.u.round() as usize], 255);
//! assert!(left[10 * 640 + 10] < 40);
//! # Ok::<(), momac_capture::source::SourceError>(())
//! ```

use std::time::Duration;

use crate::source::SourceError;

mod noise;
mod realism;
mod render;
mod scene;
mod simulated;
mod truth;

#[cfg(test)]
mod realism_tests;
#[cfg(test)]
mod tests;

pub use render::{RenderScratch, RenderStats, SimRenderer};
pub use scene::{BrightObject, SCENE_CAPACITY, SCENE_SLOTS, Scene, Window, left_from_world};
pub use simulated::SimSource;
pub use truth::truth_at;

/// How the simulated cameras look. The defaults give a dark sensor (grey 25 ± 6, never near
/// the segment threshold of 200) and a saturated LED (255), 4 × 4 supersampled edges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimOptions {
    /// Mean grey level of the background (the sensor's black level), 0–255.
    pub background_mean_grey: u8,
    /// Largest deviation of the background noise from its mean, grey levels (triangular
    /// noise, σ = amplitude/√6).
    pub background_noise_grey: u8,
    /// Grey level of a pixel wholly covered by a bright object (an LED saturates the sensor:
    /// 255). Must be above every background level.
    pub led_grey: u8,
    /// Sub-pixel samples per pixel side for edge pixels (1–16): coverage has `s²` levels, so
    /// the blob's edge, and with it the centroid, moves continuously with the object.
    pub supersample: u32,
    /// Seed of the background noise: same seed, same frames.
    pub seed: u64,
    /// How far past the newest world truth (or before the older one) the scene is moved
    /// linearly; beyond, the truth is used as is (see [`truth_at`]). 50 ms = 10 truth periods.
    pub max_extrapolation: Duration,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            background_mean_grey: 25,
            background_noise_grey: 6,
            led_grey: 255,
            supersample: 4,
            seed: 0x6D6F_6D61_6373_696D, // "momacsim"
            max_extrapolation: Duration::from_millis(50),
        }
    }
}

impl SimOptions {
    /// The brightest background level, `mean + noise` (saturating).
    pub fn background_max_grey(&self) -> u8 {
        self.background_mean_grey
            .saturating_add(self.background_noise_grey)
    }

    /// Checks the options on their own.
    ///
    /// # Errors
    ///
    /// [`SourceError::Config`] naming the option: an LED level not above the brightest
    /// background, a noise amplitude larger than the mean (the noise would clip at 0), or a
    /// supersampling factor outside 1–16.
    pub fn validate(&self) -> Result<(), SourceError> {
        let bad = |key: &str, message: String| {
            Err(SourceError::Config {
                key: key.into(),
                message,
            })
        };
        if self.background_noise_grey > self.background_mean_grey {
            return bad(
                "background_noise_grey",
                format!(
                    "{} is larger than background_mean_grey {}: the noise would clip at black",
                    self.background_noise_grey, self.background_mean_grey
                ),
            );
        }
        if self.led_grey <= self.background_max_grey() || self.background_max_grey() == 255 {
            return bad(
                "led_grey",
                format!(
                    "{} must be above the brightest background level {}",
                    self.led_grey,
                    self.background_max_grey()
                ),
            );
        }
        if !(1..=16).contains(&self.supersample) {
            return bad(
                "supersample",
                format!("{}: must be 1 to 16 samples a side", self.supersample),
            );
        }
        Ok(())
    }

    /// Checks the options against the segmentation threshold (`controller.toml`
    /// `segment.threshold`: pixels strictly brighter are the LED): the LED must pass it and the
    /// brightest background must not.
    ///
    /// # Errors
    ///
    /// [`SourceError::Config`] naming `led_grey` or `background_mean_grey`.
    pub fn check_threshold(&self, threshold: u8) -> Result<(), SourceError> {
        if self.led_grey <= threshold {
            return Err(SourceError::Config {
                key: "led_grey".into(),
                message: format!(
                    "{} is not above segment.threshold {threshold}: the LED would not be seen",
                    self.led_grey
                ),
            });
        }
        if self.background_max_grey() >= threshold {
            return Err(SourceError::Config {
                key: "background_mean_grey".into(),
                message: format!(
                    "the background reaches {}, not below segment.threshold {threshold}: \
                     noise would be seen as the LED",
                    self.background_max_grey()
                ),
            });
        }
        Ok(())
    }
}
