//! `Process`: one iceoryx2 node, its heartbeat and stats, and the factory of its ports.

use std::cell::{Cell, RefCell};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow};
use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use momac_types::msg::{Heartbeat, Message, ProcessName, ProcessStats, RunOutcome, RunReason};

use crate::event_loop::EventLoop;
use crate::hlog::{HlogWriter, hlog_tag};
use crate::iox::{iox_config, remove_dead_nodes};
use crate::options::ProcessOptions;
use crate::ports::{FRAME_MAX_PAYLOAD_BYTES, FramePub, FrameSub, Pub, Sub};
use crate::sched::{monotonic_ns, pin_to, set_fifo};
use crate::signals;
use crate::stage::{StageOutput, StagePub};
use crate::stats::{CpuMeter, Stats};

/// A running momac process: its iceoryx2 node, heartbeat and stats publishers, and its figures.
///
/// Single-threaded like the iceoryx2 ports it makes (`!Send`). Dropping it drops its own ports,
/// then the node (fields drop in declaration order); ports the process made must be dropped
/// first, which Rust's borrow rules already enforce for an [`EventLoop`] and for values
/// declared after the process.
pub struct Process {
    heartbeat: Pub<Heartbeat>,
    stats_pub: Pub<ProcessStats>,
    node: Node<ipc::Service>,
    config: Config,
    name: String,
    prefix: String,
    process_name: ProcessName,
    pid: u32,
    core: Option<usize>,
    fifo: bool,
    stats_period: Duration,
    start_ns: u64,
    stats: Stats,
    ready: Cell<bool>,
    run_done: Cell<bool>,
    run_outcome: Cell<u8>,
    run_reason: Cell<RunReason>,
    heartbeat_seq: Cell<u64>,
    cpu: RefCell<CpuMeter>,
    last_stats: Cell<Option<ProcessStats>>,
    /// The interval log in the session folder (`None`: no session, or it could not be written).
    hlog: RefCell<Option<HlogWriter>>,
    /// Start of the current stats interval, monotonic ns.
    interval_start_ns: Cell<u64>,
}

impl std::fmt::Debug for Process {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Process")
            .field("name", &self.name)
            .field("prefix", &self.prefix)
            .field("pid", &self.pid)
            .field("core", &self.core)
            .finish_non_exhaustive()
    }
}

impl Process {
    /// Starts the process: installs SIGINT/SIGTERM handling, removes the stale resources of
    /// dead nodes in the domain, creates the node (named after the process), pins it to
    /// `--cpu`, applies `--priority`, opens the heartbeat and stats publishers and sends the
    /// first heartbeat with `ready = 0`. Call [`Process::ready`] once set up.
    pub fn start(opts: ProcessOptions) -> Result<Process> {
        let name = opts.checked_name()?.to_string();
        signals::install().map_err(|e| anyhow!("{name}: signal handling: {e:#}"))?;
        let config = iox_config(&opts.iox_prefix, opts.iox_root.as_deref())
            .map_err(|e| anyhow!("{name}: {e:#}"))?;
        let removed = remove_dead_nodes(&config).map_err(|e| anyhow!("{name}: {e:#}"))?;
        if removed > 0 {
            tracing::info!("{name}: removed the stale resources of {removed} dead node(s)");
        }
        let node_name = NodeName::new(&name)
            .map_err(|e| anyhow!("{name}: not a valid iceoryx2 node name ({e:?})"))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| {
                anyhow!(
                    "{name}: creating iceoryx2 node (prefix {:?}): {e:?}",
                    opts.iox_prefix
                )
            })?;
        let core = opts.cpu.and_then(|c| pin_to(&name, c));
        let fifo = opts.priority.is_some_and(|p| set_fifo(&name, p));
        let stats = Stats::default();
        let heartbeat =
            Pub::open(&node, stats.clone(), false).map_err(|e| anyhow!("{name}: {e:#}"))?;
        let stats_pub =
            Pub::open(&node, stats.clone(), false).map_err(|e| anyhow!("{name}: {e:#}"))?;
        let start_ns = monotonic_ns();
        let hlog = opts
            .session
            .as_deref()
            .and_then(|dir| open_hlog(&name, dir, start_ns, &stats));
        let process = Process {
            heartbeat,
            stats_pub,
            node,
            config,
            prefix: opts.iox_prefix.clone(),
            process_name: ProcessName::new(&name),
            pid: std::process::id(),
            core,
            fifo,
            stats_period: opts.stats_period_duration(),
            start_ns,
            stats,
            ready: Cell::new(false),
            run_done: Cell::new(false),
            run_outcome: Cell::new(0),
            run_reason: Cell::new(RunReason::default()),
            heartbeat_seq: Cell::new(0),
            cpu: RefCell::new(CpuMeter::new(start_ns)),
            last_stats: Cell::new(None),
            hlog: RefCell::new(hlog),
            interval_start_ns: Cell::new(start_ns),
            name,
        };
        process.send_heartbeat(start_ns)?;
        tracing::info!(
            "{}: started (pid {}, iceoryx2 prefix {:?}, core {}, {})",
            process.name,
            process.pid,
            process.prefix,
            core.map_or("unpinned".to_string(), |c| c.to_string()),
            if fifo {
                format!("SCHED_FIFO {}", opts.priority.unwrap_or_default())
            } else {
                "normal priority".to_string()
            }
        );
        Ok(process)
    }

    /// Declares the process ready (set up, processing): sends a heartbeat with `ready = 1` at
    /// once; launch takes the first such heartbeat as the readiness signal.
    pub fn ready(&self) -> Result<()> {
        if !self.ready.replace(true) {
            tracing::info!("{}: ready", self.name);
        }
        self.send_heartbeat(monotonic_ns())
    }

    /// Announces that the run is done and how (the grasp succeeded, a time limit passed, a
    /// replay reached its end): every heartbeat from now on carries `run_done = 1` and the
    /// outcome, starting with one sent at once. Under launch this ends the run for every
    /// process and produces the latency report (a failure makes launch exit 1); the process
    /// itself keeps running until it is told to stop. The first announcement's outcome stays.
    /// Without a reason; [`Process::announce_done_because`] says why.
    pub fn announce_done(&self, outcome: RunOutcome) -> Result<()> {
        self.announce_done_because(outcome, RunReason::default())
    }

    /// [`Process::announce_done`] with the reason launch prints at the end and the reports
    /// show (`never_seen`, `lost` for so many seconds, …). The first announcement's outcome
    /// and reason stay.
    pub fn announce_done_because(&self, outcome: RunOutcome, reason: RunReason) -> Result<()> {
        if !self.run_done.replace(true) {
            self.run_outcome.set(outcome.code());
            self.run_reason.set(reason);
            tracing::info!(
                "{}: announces the run is done ({outcome:?}: {reason})",
                self.name
            );
        }
        self.send_heartbeat(monotonic_ns())
    }

    /// Whether [`Process::ready`] was called.
    pub fn is_ready(&self) -> bool {
        self.ready.get()
    }

    /// A publisher of `M` on `M::CHANNEL` (QoS from `M::CHANNEL.qos`).
    pub fn publisher<M: Message + 'static>(&self) -> Result<Pub<M>> {
        Pub::open(&self.node, self.stats.clone(), true).map_err(|e| anyhow!("{}: {e:#}", self.name))
    }

    /// The output port of a pipeline stage: a publisher of `M` that stamps `M::STAGE`, records
    /// the stage latency and ticks the loop on every publish ([`StagePub::publish`]).
    pub fn stage_publisher<M: StageOutput + 'static>(&self) -> Result<StagePub<M>> {
        Ok(StagePub::new(self.publisher::<M>()?, self.stats.clone()))
    }

    /// A subscription to `M::CHANNEL`.
    pub fn subscriber<M: Message + 'static>(&self) -> Result<Sub<M>> {
        Sub::open(&self.node, self.stats.clone()).map_err(|e| anyhow!("{}: {e:#}", self.name))
    }

    /// The stereo frame publisher, for frames up to [`FRAME_MAX_PAYLOAD_BYTES`].
    pub fn frame_publisher(&self) -> Result<FramePub> {
        self.frame_publisher_with_max(FRAME_MAX_PAYLOAD_BYTES)
    }

    /// The stereo frame publisher for payloads up to `max_payload_bytes` (both images).
    pub fn frame_publisher_with_max(&self, max_payload_bytes: usize) -> Result<FramePub> {
        FramePub::open(&self.node, self.stats.clone(), max_payload_bytes)
            .map_err(|e| anyhow!("{}: {e:#}", self.name))
    }

    /// The stereo frame subscription.
    pub fn frame_subscriber(&self) -> Result<FrameSub> {
        FrameSub::open(&self.node, self.stats.clone()).map_err(|e| anyhow!("{}: {e:#}", self.name))
    }

    /// An event loop for this process (it also sends the heartbeat and stats every period).
    pub fn event_loop(&self) -> EventLoop<'_> {
        EventLoop::new(self)
    }

    /// The process's figures: record stage latency, loop ticks, errors, named histograms.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// The last `ProcessStats` this process published.
    pub fn last_stats(&self) -> Option<ProcessStats> {
        self.last_stats.get()
    }

    /// The process name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The iceoryx2 prefix of the domain.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The OS process id.
    pub fn pid(&self) -> u32 {
        self.pid
    }

    /// The core the process is pinned to.
    pub fn core(&self) -> Option<usize> {
        self.core
    }

    /// Whether SCHED_FIFO was applied.
    pub fn is_fifo(&self) -> bool {
        self.fifo
    }

    /// The heartbeat/stats period.
    pub fn stats_period(&self) -> Duration {
        self.stats_period
    }

    /// The iceoryx2 configuration of the domain.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The iceoryx2 node, for services the harness does not wrap.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Ends the last, partial stats period (its histograms to the interval log, a final
    /// `ProcessStats` and heartbeat out: nothing recorded is lost on a clean stop), drops the
    /// process (its ports, then the node) and returns how long the drop took.
    pub fn shutdown(self) -> Duration {
        // A last stats period: the interval log gets the tail, and the final `ProcessStats`
        // (counters since start, so `messages_out` is the process's whole count) goes out for
        // launch and the recorder. The publishers linger on drop so it is read.
        self.report(monotonic_ns());
        if let Some(w) = self.hlog.borrow_mut().take() {
            tracing::info!("{}: interval log {} closed", self.name, w.path().display());
        }
        let Process {
            heartbeat,
            stats_pub,
            node,
            name,
            ..
        } = self;
        let t = Instant::now();
        drop((heartbeat, stats_pub));
        let ports = t.elapsed();
        drop(node);
        let took = t.elapsed();
        tracing::info!(
            "{name}: stopped (ports released in {ports:?}, node in {:?})",
            took - ports
        );
        took
    }

    fn send_heartbeat(&self, now_ns: u64) -> Result<()> {
        let seq = self.heartbeat_seq.get();
        self.heartbeat_seq.set(seq + 1);
        let hb = Heartbeat {
            process: self.process_name,
            pid: self.pid,
            ready: self.ready.get() as u8,
            run_done: self.run_done.get() as u8,
            run_outcome: self.run_outcome.get(),
            run_reason: self.run_reason.get(),
            sequence: seq,
            stamp_ns: now_ns,
            ..Heartbeat::default()
        };
        self.heartbeat.publish(&hb)?;
        Ok(())
    }

    /// One stats period is over: publishes `ProcessStats` (interval percentiles, counters since
    /// start, CPU over the interval) and a heartbeat. Failures are logged and counted, never
    /// fatal: a process whose stats cannot go out still does its job.
    ///
    /// Before the reset, every non-empty interval histogram goes to the interval log (one line
    /// each, tagged per [`hlog_tag`]), flushed at once: a SIGKILL loses at most this period.
    pub(crate) fn report(&self, now_ns: u64) {
        let (stage_latency, loop_period) = self.stats.take_interval_with(&mut |kind, h| {
            self.log_interval(&hlog_tag(&self.name, kind), h, now_ns)
        });
        self.flush_hlog();
        self.interval_start_ns.set(now_ns);
        let c = self.stats.counters();
        let mut s = ProcessStats {
            process: self.process_name,
            pid: self.pid,
            cpu_core: self.core.map_or(-1, |c| c as i32),
            stamp_ns: now_ns,
            uptime_ns: now_ns.saturating_sub(self.start_ns),
            messages_in: c.messages_in,
            messages_out: c.messages_out,
            messages_published: c.published,
            dropped: c.dropped,
            deadline_misses: c.deadline_misses,
            errors: c.errors,
            stage_latency,
            loop_period,
            cpu_permille: self.cpu.borrow_mut().permille(now_ns),
            ..ProcessStats::default()
        };
        if let Err(e) = self.stats_pub.publish_stamped(&mut s) {
            self.stats.count_error();
            tracing::warn!("{}: stats: {e:#}", self.name);
        }
        self.last_stats.set(Some(s));
        if let Err(e) = self.send_heartbeat(now_ns) {
            self.stats.count_error();
            tracing::warn!("{}: heartbeat: {e:#}", self.name);
        }
    }

    /// Appends one interval histogram (from the interval's start to `now_ns`) to the log; on a
    /// failure warns, counts an error and stops logging (a full disk would fail every period).
    fn log_interval(&self, tag: &str, h: &hdrhistogram::Histogram<u64>, now_ns: u64) {
        let mut slot = self.hlog.borrow_mut();
        let Some(w) = slot.as_mut() else { return };
        if let Err(e) = w.write_interval(tag, h, self.interval_start_ns.get(), now_ns) {
            self.stats.count_error();
            tracing::warn!("{}: interval log: {e}; no more interval logging", self.name);
            *slot = None;
        }
    }

    fn flush_hlog(&self) {
        let mut slot = self.hlog.borrow_mut();
        let Some(w) = slot.as_mut() else { return };
        if let Err(e) = w.flush() {
            self.stats.count_error();
            tracing::warn!(
                "{}: interval log {}: {e}; no more interval logging",
                self.name,
                w.path().display()
            );
            *slot = None;
        }
    }
}

/// Opens the process's interval log in the session folder `dir`; a failure is warned about and
/// counted, and the process runs without it (it still does its job).
fn open_hlog(
    name: &str,
    dir: &std::path::Path,
    start_ns: u64,
    stats: &Stats,
) -> Option<HlogWriter> {
    match HlogWriter::for_process(dir, name, std::process::id(), start_ns) {
        Ok(w) => {
            tracing::info!("{name}: interval log {}", w.path().display());
            Some(w)
        }
        Err(e) => {
            stats.count_error();
            tracing::warn!("{name}: no interval log in session {}: {e}", dir.display());
            None
        }
    }
}
