//! The thesis's reference figures: the numbers the reports and benchmark tables compare a run
//! against, defined once. The timing comes from MOMAC's measured loops (thesis ch. 7: §7.3 and
//! fig 7.11 give one stereo pair processed every 180 ms and one controller routine every
//! 60 ms); `config/timing-thesis.toml` reproduces them.
//!
//! ```
//! use momac_types::thesis;
//!
//! assert_eq!(thesis::VISION_PERIOD_NS, 3 * thesis::CONTROL_PERIOD_NS);
//! assert_eq!(thesis::VISION_PERIOD_MS, 180.0);
//! ```

/// The vision period: MOMAC's image processing handled one stereo pair every 180 ms (thesis
/// ch. 7, §7.3, fig 7.11), ns. Capture, segment and triangulate belong to this loop, and so
/// does the end-to-end feedback path.
pub const VISION_PERIOD_NS: u64 = 180_000_000;

/// The control period: MOMAC's controller routine ran every 60 ms (thesis ch. 7, §7.3, fig
/// 7.11), ns. Control and bridge belong to this loop.
pub const CONTROL_PERIOD_NS: u64 = 60_000_000;

/// [`VISION_PERIOD_NS`] in ms.
pub const VISION_PERIOD_MS: f64 = VISION_PERIOD_NS as f64 / 1e6;

/// [`CONTROL_PERIOD_NS`] in ms.
pub const CONTROL_PERIOD_MS: f64 = CONTROL_PERIOD_NS as f64 / 1e6;
