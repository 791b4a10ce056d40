//! # momac-harness
//!
//! The one process harness every momac process runs on. A process binary parses its
//! [`ProcessOptions`], calls [`Process::start`] (iceoryx2 node in an isolated domain, stale
//! nodes of dead processes removed, core pinning, SCHED_FIFO, heartbeat and stats publishers),
//! opens typed ports ([`Process::publisher`], [`Process::subscriber`], the zero-copy
//! [`Process::frame_publisher`]/[`Process::frame_subscriber`], and a pipeline stage's output
//! [`Process::stage_publisher`], which stamps the stage, publishes, records the stage latency
//! and ticks the loop in one call), declares itself
//! [`Process::ready`], and hands a handler to an [`EventLoop`]: woken by messages, deadlines
//! (a silent upstream), periodic and one-shot timers, raw fds (serial port, pty), and
//! SIGINT/SIGTERM, sleeping in `ppoll(2)` in between. Every stats period the loop publishes a
//! `Heartbeat` and a `ProcessStats` (HDR percentiles of the stage latency and loop period,
//! counters, CPU); with a session folder (`--session`, set by launch) it also appends the
//! interval histograms to an HDR interval log, `SESSION/hlog/<name>.<pid>.hlog` ([`HlogWriter`]).
//! A process that owns keys of `controller.toml` tunable while running watches a [`Tuner`]:
//! it answers `config/update` on `config/status` and hands the new configuration over
//! between two steps.
//!
//! ```no_run
//! use std::time::Duration;
//! use momac_harness::{ExitReason, Process, ProcessOptions, Wake};
//! use momac_types::msg::{ActuatorCommand, TargetEstimate};
//!
//! fn main() -> anyhow::Result<()> {
//!     momac_harness::init_logging();
//!     let process = Process::start(ProcessOptions::new("control"))?;
//!     let estimates = process.subscriber::<TargetEstimate>()?;
//!     let commands = process.stage_publisher::<ActuatorCommand>()?;
//!     let mut lp = process.event_loop();
//!     let tick = lp.every(Duration::from_millis(20));
//!     let est = lp.watch(&estimates, Some(Duration::from_millis(200)));
//!     process.ready()?;
//!     let mut latest = None;
//!     let exit = lp.run(|ctx, wake| {
//!         match wake {
//!             Wake::Message(t) if t == est => latest = estimates.latest().or(latest),
//!             Wake::Deadline(t) if t == est => latest = None, // upstream silent
//!             Wake::Timer(t) if t == tick => {
//!                 // Stamps Stage::Control, publishes, records the latency, ticks the loop.
//!                 commands.publish(&mut ActuatorCommand::default(), ctx.now_ns())?;
//!             }
//!             _ => {}
//!         }
//!         Ok(())
//!     })?;
//!     assert!(matches!(exit, ExitReason::Signal | ExitReason::Stopped));
//!     drop(lp);
//!     drop((estimates, commands));
//!     process.shutdown();
//!     Ok(())
//! }
//! ```
//!
//! Isolation: each run (and each test) uses its own iceoryx2 prefix and root path
//! ([`iox_config`]); [`remove_dead_nodes`] and [`remove_prefix_files`] clean up after crashed
//! processes and finished runs.
#![warn(missing_docs)]

mod deadline;
mod event_loop;
mod exit;
mod hlog;
mod iox;
mod options;
mod ports;
mod process;
mod sched;
mod signals;
mod stage;
mod stats;
mod tuner;
pub mod wake_queue;

pub use deadline::Deadline;
pub use event_loop::{EventLoop, ExitReason, Interest, Token, Wake};
pub use exit::{EXIT_CONFIG, EXIT_FAILURE, Failure, exit, exit_code, exit_code_for};
pub use hlog::{
    HLOG_DIR, HistogramKind, HlogBadLine, HlogContents, HlogInterval, HlogReader, HlogWriter,
    PERIOD_SUFFIX, hlog_tag, read_hlog, sanitize_tag,
};
pub use iox::{
    ServiceInfo, ServicePattern, count_nodes, iox_config, list_services, prefix_files,
    remove_dead_nodes, remove_prefix_files, shm_bytes,
};
pub use options::{
    ConfigArgs, DEFAULT_PREFIX, MAX_NAME_BYTES, ProcessOptions, SerialArgs, init_logging,
    init_logging_with,
};
pub use ports::{
    FRAME_MAX_PAYLOAD_BYTES, FramePub, FrameSample, FrameSub, PUBLISHER_LINGER, Pub, Sub, Watchable,
};
pub use process::Process;
pub use sched::{FIFO_NOT_PERMITTED, current_policy, monotonic_ns, try_fifo};
pub use signals::{
    drain_termination_fd, install_supervisor, termination_count, termination_fd, termination_signal,
};
pub use stage::{StageOutput, StagePub};
pub use stats::{
    Counters, HISTOGRAM_MAX_NS, HISTOGRAM_SIGFIG, HistogramPair, NamedHistogram, Stats, summarize,
};
pub use tuner::{Decision, Tuner, Tuning, applies_from};
