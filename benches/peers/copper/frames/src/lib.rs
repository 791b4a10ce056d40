//! # momac-peer-frames
//!
//! What every benchmark peer of momac (the same vision → control pipeline on another
//! runtime: copper, dora, …) shares, so that their figures compare:
//!
//! - [`frames`]: the same stereo frames — rendered once, at start, by momac's own simulated
//!   cameras — cycled through and stamped when emitted, at a [`frames::Rate`];
//! - [`report`]: the end-to-end recorder (capture stamp → control stamp) and the one JSON
//!   line a peer run prints (latency percentiles, CPU and peak RSS from /proc, start-up).

pub mod frames;
pub mod report;

pub use frames::{FrameCycle, FrameSpec, Frames, Rate};
pub use report::{E2eRecorder, PeerReport, RunWindow};
