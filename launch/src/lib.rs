//! # momac-launch
//!
//! The supervisor of a momac run, as a library the thin `launch` binary wires up:
//!
//! - [`launch_file`]: the launch file (TOML) — processes, their binaries, arguments, cores,
//!   priorities, restart policies and health checks — validated with errors that name the line;
//! - [`preflight`]: every process's configuration checked by its own binary
//!   (`--check-config`) before anything starts;
//! - [`policy`]: restart decisions (backoff doubling, at most `max_restarts` per window), pure;
//! - [`child`]: one child process (own process group, pidfd, group signals, its log);
//! - [`supervisor`]: the run itself — start order, heartbeats, health checks, restarts, stop;
//! - [`black_box`]: the snapshots launch asks the recorder for (a crash, a give-up, a failed
//!   run);
//! - [`status`]: the live status table (in place on a TTY, plain lines otherwise);
//! - [`report`]: the latency report at the end, from the processes' HDR interval logs.
#![warn(missing_docs)]

pub mod black_box;
pub mod child;
pub mod launch_file;
pub mod policy;
pub mod preflight;
pub mod report;
pub mod status;
pub mod supervisor;
