//! # momac-offline
//!
//! Studying a recorded session after the run:
//!
//! - [`report`]: `momac report SESSION` — a self-contained HTML page with the thesis's figures
//!   (trajectories, error dynamics, wheel and joint reference/actual/effort, latency and
//!   period histograms) and a summary table;
//! - [`replay_check`]: `momac replay --check FILE` — re-runs the vision stages (segment,
//!   triangulate) on the recorded frames and diffs their estimates against the recorded ones;
//! - [`progress`]: the progress line these (and `momac recover`) draw on a terminal.
#![warn(missing_docs)]

pub mod progress;
pub mod replay_check;
pub mod report;
