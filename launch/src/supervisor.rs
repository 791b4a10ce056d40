//! The supervisor: starts the processes in order, watches their heartbeats and exits, restarts
//! the one that died (and only it), shows the live status, and stops everything in reverse
//! order at the end.
//!
//! It runs on the same harness as the processes it supervises (an iceoryx2 node named `launch`
//! in the run's domain, the harness [`EventLoop`] sleeping in `ppoll`): children's pidfds,
//! heartbeats, stats and timers all wake the one thread. Nothing polls.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use momac_harness::{
    EventLoop, ExitReason, Interest, Process, ProcessOptions, Pub, Sub, Token, Wake,
};
use momac_types::display::{ms_or_secs, ns_ms_or_secs};
use momac_types::msg::{
    Heartbeat, OutcomeReason, ProcessStats, RunOutcome, RunReason, SnapshotRequest, SnapshotTrigger,
};
use tracing::{error, info, warn};

use crate::black_box::{self, Waited};
use crate::child::{Child, SpawnSpec, last_line, mark_log, wait_readable};
use crate::launch_file::{LaunchFile, ProcessSpec};
use crate::policy::{Death, Decision, RestartHistory, signal_name};
use crate::report::{ProcessSummary, ProcessUsage, RunInfo};
use crate::status::{Console, Header, Row};

/// What [`run`] needs beyond the launch file.
#[derive(Debug)]
pub struct Options {
    /// The validated launch file (cores already checked).
    pub file: LaunchFile,
    /// Binary of each process, in file order.
    pub binaries: Vec<PathBuf>,
    /// This run's session folder (exists).
    pub session: PathBuf,
    /// iceoryx2 root directory, when not iceoryx2's default.
    pub iox_root: Option<PathBuf>,
    /// Show the live status.
    pub status: bool,
}

/// Where a process is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// Not started yet (waits for the one before it).
    Waiting,
    /// Spawned, not ready yet.
    Starting,
    /// Ready (or spawned, for a program without heartbeats).
    Up,
    /// Dead, to be restarted when the timer fires.
    Backoff,
    /// Ended and left ended (policy, exit 0, bad configuration).
    Ended,
    /// Given up after too many restarts.
    GaveUp,
    /// Stopped by launch at the end of the run.
    Stopped,
}

struct Slot {
    spec: ProcessSpec,
    binary: PathBuf,
    log: PathBuf,
    state: State,
    child: Option<Child>,
    pid_token: Option<Token>,
    health_timer: Option<Token>,
    ready_timer: Option<Token>,
    restart_timer: Option<Token>,
    killed_for: Option<Death>,
    history: RestartHistory,
    started_ns: u64,
    died_ns: Option<u64>,
    first_heartbeat: bool,
    starts: u32,
    restarts: u32,
    exits: Vec<String>,
    last_stats: Option<ProcessStats>,
    /// The first stats report of the incarnation `last_stats` is from (its pid).
    first_stats: Option<ProcessStats>,
    msgs_per_s: Option<f64>,
    note: String,
    /// The pid of its latest incarnation, alive or not (its final stats arrive after it ended).
    last_pid: Option<u32>,
    /// CPU used by its ended incarnations.
    cpu: Duration,
    /// Wall time its ended incarnations were alive.
    alive: Duration,
    /// The highest peak resident memory of its ended incarnations, KiB.
    peak_rss_kib: Option<u64>,
}

impl Slot {
    /// Its usage for the report.
    fn usage(&self) -> ProcessUsage {
        let alive_s = self.alive.as_secs_f64();
        let last = self.last_stats;
        let published_per_s = match (self.first_stats, last) {
            (Some(a), Some(b)) if a.pid == b.pid && b.stamp_ns > a.stamp_ns => Some(
                b.messages_published.saturating_sub(a.messages_published) as f64
                    / ((b.stamp_ns - a.stamp_ns) as f64 / 1e9),
            ),
            _ => None,
        };
        ProcessUsage {
            cpu_s: self.cpu.as_secs_f64(),
            alive_s,
            cpu_percent: (alive_s > 0.0).then(|| 100.0 * self.cpu.as_secs_f64() / alive_s),
            peak_rss_kib: self.peak_rss_kib,
            messages_published: last.map(|s| s.messages_published),
            messages_in: last.map(|s| s.messages_in),
            dropped: last.map(|s| s.dropped),
            published_per_s,
        }
    }

    /// Counts an ended incarnation's CPU and lifetime.
    fn count_ended(&mut self, child: &Child, now_ns: u64) {
        let usage = child.usage_at_exit().unwrap_or_default();
        self.cpu += usage.cpu;
        self.peak_rss_kib = self.peak_rss_kib.max(Some(usage.peak_rss_kib));
        self.alive += Duration::from_nanos(now_ns.saturating_sub(self.started_ns));
    }

    fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::pid)
    }

    /// The next process may start: this one is up, or will not come up.
    fn settled(&self) -> bool {
        !self.spec.wait_ready
            || matches!(
                self.state,
                State::Up | State::Ended | State::GaveUp | State::Stopped
            )
    }
}

/// `success` / `failure`, as the report spells a [`RunOutcome`].
pub fn outcome_name(outcome: RunOutcome) -> String {
    match outcome {
        RunOutcome::Success => "success",
        RunOutcome::Failure => "failure",
    }
    .to_string()
}

/// How a run ended.
#[derive(Debug)]
pub struct Outcome {
    /// Why it ended ("SIGINT", "duration 10 s reached", "sim announced the run is done").
    pub end_reason: String,
    /// How the run went: as the process that ended it said, or a failure when a required
    /// process was given up (`None`: it was stopped from outside, or nothing was left).
    pub run_outcome: Option<RunOutcome>,
    /// Why: as announced, or launch's own (a process given up, stopped from outside).
    pub reason: RunReason,
    /// What happened to each process.
    pub processes: Vec<ProcessSummary>,
    /// Run information for the report.
    pub run: RunInfo,
}

struct Supervisor<'a> {
    opts: &'a Options,
    config: iceoryx2::config::Config,
    slots: Vec<Slot>,
    next_start: usize,
    end_reason: Option<String>,
    run_outcome: Option<RunOutcome>,
    reason: Option<RunReason>,
    console: &'a Console,
    run_start_ns: u64,
    /// Snapshot requests to the recorder's black box (nobody listens without one).
    snapshots: Pub<SnapshotRequest>,
    /// The last request's number.
    snapshot_id: u32,
}

/// Runs the launch file until Ctrl-C/SIGTERM, its duration, or a process announcing the run is
/// done; then stops every process (reverse start order, SIGTERM then SIGKILL after the grace),
/// removes the run's shared memory and returns what happened. A second Ctrl-C while stopping
/// kills every child at once.
pub fn run(opts: Options, console: &Console) -> Result<Outcome> {
    let run = &opts.file.run;
    momac_harness::install_supervisor()?;
    let mut popts = ProcessOptions::new("launch")
        .prefix(&run.iox_prefix)
        .stats_period(run.heartbeat_period);
    popts.iox_root = opts.iox_root.clone();
    popts.session = None;
    let config = check_domain(&run.iox_prefix, opts.iox_root.as_deref())?;
    let started_unix_s = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    let process = Process::start(popts)?;
    let heartbeats = process.subscriber::<Heartbeat>()?;
    let stats = process.subscriber::<ProcessStats>()?;
    let snapshots = process.publisher::<SnapshotRequest>()?;
    let logs = opts.session.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let slots = opts
        .file
        .processes
        .iter()
        .zip(&opts.binaries)
        .map(|(spec, binary)| Slot {
            log: logs.join(format!("{}.log", spec.name)),
            spec: spec.clone(),
            binary: binary.clone(),
            state: State::Waiting,
            child: None,
            pid_token: None,
            health_timer: None,
            ready_timer: None,
            restart_timer: None,
            killed_for: None,
            history: RestartHistory::default(),
            started_ns: 0,
            died_ns: None,
            first_heartbeat: false,
            starts: 0,
            restarts: 0,
            exits: Vec::new(),
            last_stats: None,
            first_stats: None,
            msgs_per_s: None,
            last_pid: None,
            cpu: Duration::ZERO,
            alive: Duration::ZERO,
            peak_rss_kib: None,
            note: String::new(),
        })
        .collect();
    let mut sup = Supervisor {
        opts: &opts,
        config: config.clone(),
        slots,
        next_start: 0,
        end_reason: None,
        run_outcome: None,
        reason: None,
        console,
        run_start_ns: momac_harness::monotonic_ns(),
        snapshots,
        snapshot_id: 0,
    };

    let mut lp = process.event_loop();
    let hb_token = lp.watch(&heartbeats, None);
    let stats_token = lp.watch(&stats, None);
    let status_period = if console.is_tty() {
        run.status_period
    } else {
        run.status_lines_period
    };
    let status_token = opts.status.then(|| lp.every(status_period));
    let duration_token = run.duration.map(|d| lp.after(d));
    process.ready()?;
    info!(
        "launch: {} process(es) from {}, session {}, iceoryx2 prefix {:?}{}",
        sup.slots.len(),
        opts.file.path.display(),
        opts.session.display(),
        run.iox_prefix,
        run.duration
            .map_or(String::new(), |d| format!(", for {}", ms_or_secs(d)))
    );
    sup.advance(&mut lp);

    let exit = lp.run(|lp, wake| {
        match wake {
            Wake::Message(t) if t == hb_token => {
                heartbeats.drain(|hb| sup.on_heartbeat(lp, hb));
            }
            Wake::Message(t) if t == stats_token => {
                stats.drain(|s| sup.on_stats(s));
            }
            Wake::Timer(t) if Some(t) == status_token => sup.show_status(lp.now_ns()),
            Wake::Timer(t) if Some(t) == duration_token => {
                sup.end(
                    lp,
                    format!(
                        "duration {} reached",
                        ms_or_secs(run.duration.unwrap_or_default())
                    ),
                );
            }
            Wake::Readable(t) | Wake::Hangup(t) => sup.on_pidfd(lp, t),
            Wake::Timer(t) => sup.on_timer(lp, t),
            _ => {}
        }
        // Log lines erase the status block on a terminal; put it back now, not a second later.
        if sup.opts.status {
            console.redraw();
        }
        Ok(())
    })?;
    let end_reason = match exit {
        ExitReason::Signal => {
            let sig = momac_harness::termination_signal().unwrap_or(libc::SIGINT);
            format!("{} received", signal_name(sig))
        }
        ExitReason::Stopped => sup.end_reason.clone().unwrap_or_else(|| "stopped".into()),
    };
    // Ended from outside (a signal, the duration): that is the reason, unless a process had
    // already said how the run went.
    let reason = sup
        .reason
        .unwrap_or_else(|| RunReason::new(OutcomeReason::Stopped).with_detail(&end_reason));
    drop(lp);
    // A failed run's snapshot is written before the recorder is stopped.
    if let Some((trigger, why)) = black_box::on_run_end(sup.run_outcome, &reason) {
        sup.snapshot_before_stopping(trigger, &why);
    }
    info!("launch: stopping ({end_reason})");
    sup.stop_all(&stats);
    // On a terminal the block ends showing how each process ended; plain lines already said
    // everything the last time they were printed.
    if opts.status && console.is_tty() {
        sup.show_status(momac_harness::monotonic_ns());
    }
    let duration = Duration::from_nanos(momac_harness::monotonic_ns() - sup.run_start_ns);
    // Every port before the node: a publisher dropped after its node leaves its shared
    // memory behind.
    drop((heartbeats, stats, sup.snapshots));
    process.shutdown();
    let removed = momac_harness::remove_dead_nodes(&config).unwrap_or(0);
    if removed > 0 {
        info!("launch: removed the resources of {removed} dead node(s)");
    }
    match momac_harness::count_nodes(&config) {
        Ok((0, _)) => {
            let n = momac_harness::remove_prefix_files(&run.iox_prefix);
            info!(
                "launch: removed {n} shared-memory object(s) of prefix {:?}",
                run.iox_prefix
            );
        }
        Ok((alive, _)) => warn!(
            "launch: {alive} node(s) outside launch are still live in prefix {:?}: leaving its shared memory",
            run.iox_prefix
        ),
        Err(e) => warn!("launch: {e:#}"),
    }
    let processes: Vec<ProcessSummary> = sup
        .slots
        .iter()
        .map(|s| ProcessSummary {
            name: s.spec.name.clone(),
            starts: s.starts,
            restarts: s.restarts,
            exits: s.exits.clone(),
            final_state: format!("{:?}", s.state).to_lowercase(),
            gave_up: s.state == State::GaveUp,
            usage: s.usage(),
        })
        .collect();
    Ok(Outcome {
        run: RunInfo {
            launch_file: opts.file.path.clone(),
            started_unix_s,
            duration,
            end_reason: end_reason.clone(),
            outcome: sup.run_outcome.map(outcome_name),
            reason: (!reason.name().is_empty()).then(|| reason.name().to_string()),
            reason_text: Some(reason.to_string()),
            processes: processes.clone(),
        },
        end_reason,
        run_outcome: sup.run_outcome,
        reason,
        processes,
    })
}

impl Supervisor<'_> {
    fn end(&mut self, lp: &mut EventLoop<'_>, reason: String) {
        if self.end_reason.is_none() {
            self.end_reason = Some(reason);
        }
        lp.stop();
    }

    /// Ends the run with `outcome` and `reason`, unless it has already ended: the first
    /// outcome stays.
    fn end_with(
        &mut self,
        lp: &mut EventLoop<'_>,
        outcome: Option<RunOutcome>,
        reason: RunReason,
        end_reason: String,
    ) {
        if self.end_reason.is_none() {
            self.run_outcome = outcome;
            self.reason = Some(reason);
        }
        self.end(lp, end_reason);
    }

    /// Starts processes in file order, each once the one before it is up.
    fn advance(&mut self, lp: &mut EventLoop<'_>) {
        while self.next_start < self.slots.len() {
            if self.next_start > 0 && !self.slots[self.next_start - 1].settled() {
                return;
            }
            let i = self.next_start;
            self.next_start += 1;
            self.start(lp, i);
        }
    }

    fn start(&mut self, lp: &mut EventLoop<'_>, i: usize) {
        let run = &self.opts.file.run;
        let slot = &mut self.slots[i];
        let spec = &slot.spec;
        let args = spec.command_args();
        let mut env = vec![
            ("MOMAC_IOX_PREFIX".to_string(), run.iox_prefix.clone()),
            (
                "MOMAC_STATS_PERIOD_MS".to_string(),
                run.heartbeat_period.as_millis().to_string(),
            ),
            (
                "MOMAC_SESSION".to_string(),
                self.opts.session.display().to_string(),
            ),
        ];
        if let Some(root) = &self.opts.iox_root {
            env.push(("MOMAC_IOX_ROOT".to_string(), root.display().to_string()));
        }
        env.extend(spec.env.iter().map(|(k, v)| (k.clone(), v.clone())));
        let spawn = SpawnSpec {
            binary: slot.binary.clone(),
            args,
            env,
            log: slot.log.clone(),
            pin_core: if spec.heartbeat { None } else { spec.cpu },
            terminal: spec.terminal,
        };
        slot.starts += 1;
        let now = lp.now_ns();
        let _ = mark_log(
            &slot.log,
            &format!(
                "launch: start {} of {} at {:.3} s: {} {}",
                slot.starts,
                spec.name,
                (now - self.run_start_ns) as f64 / 1e9,
                spawn.binary.display(),
                spawn.args.join(" ")
            ),
        );
        slot.started_ns = now;
        slot.first_heartbeat = false;
        match Child::spawn(&spawn) {
            Ok(child) => {
                let since_death = slot.died_ns.take().map_or(String::new(), |d| {
                    format!(", {} after the death", ns_ms_or_secs(now - d))
                });
                info!(
                    "{}: started (pid {}{}{since_death}), log {}",
                    spec.name,
                    child.pid(),
                    if slot.starts > 1 {
                        format!(", restart {}", slot.restarts)
                    } else {
                        String::new()
                    },
                    slot.log.display()
                );
                slot.pid_token = Some(lp.watch_fd(child.pidfd(), Interest::Readable));
                slot.last_pid = Some(child.pid());
                slot.child = Some(child);
                if spec.heartbeat {
                    slot.state = State::Starting;
                    slot.ready_timer = Some(lp.after(spec.ready_timeout));
                } else {
                    slot.state = State::Up;
                }
            }
            Err(e) => {
                error!(
                    "{}: cannot start {}: {e}",
                    spec.name,
                    spawn.binary.display()
                );
                self.after_death(lp, i, Death::Exited(127));
            }
        }
        self.advance(lp);
    }

    fn slot_of_pid(&mut self, pid: u32) -> Option<usize> {
        self.slots.iter().position(|s| s.pid() == Some(pid))
    }

    fn on_heartbeat(&mut self, lp: &mut EventLoop<'_>, hb: &Heartbeat) {
        let Some(i) = self.slot_of_pid(hb.pid) else {
            return; // launch's own, a previous incarnation's, or a tool's
        };
        let now = lp.now_ns();
        let slot = &mut self.slots[i];
        if slot.spec.name != hb.process.as_str() {
            warn!(
                "{}: heartbeat from pid {} names itself {:?}",
                slot.spec.name,
                hb.pid,
                hb.process.as_str()
            );
        }
        if !slot.first_heartbeat {
            slot.first_heartbeat = true;
            tracing::debug!(
                "{}: first heartbeat {} after the start",
                slot.spec.name,
                ns_ms_or_secs(now - slot.started_ns)
            );
        }
        if let Some(t) = slot.health_timer.take() {
            lp.unwatch(t);
        }
        slot.health_timer = Some(lp.after(slot.spec.health_timeout));
        if hb.ready != 0 && slot.state == State::Starting {
            slot.state = State::Up;
            if let Some(t) = slot.ready_timer.take() {
                lp.unwatch(t);
            }
            info!(
                "{}: up (pid {}, ready {} after the start)",
                slot.spec.name,
                hb.pid,
                ns_ms_or_secs(now - slot.started_ns)
            );
            self.advance(lp);
        }
        if hb.run_done != 0 && self.opts.file.run.end_on_done {
            let name = self.slots[i].spec.name.clone();
            let outcome = RunOutcome::from_code(hb.run_outcome);
            let how = match outcome {
                Some(RunOutcome::Success) => "success",
                Some(RunOutcome::Failure) => "failure",
                None => "no outcome given",
            };
            let reason = hb.run_reason;
            self.end_with(
                lp,
                outcome,
                reason,
                format!("{name} announced the run is done: {how}"),
            );
        }
    }

    fn on_stats(&mut self, s: &ProcessStats) {
        // Its latest incarnation's, also once it ended: the final report comes at its shutdown.
        let Some(i) = self.slots.iter().position(|x| x.last_pid == Some(s.pid)) else {
            return;
        };
        let slot = &mut self.slots[i];
        if let Some(prev) = slot.last_stats
            && s.stamp_ns > prev.stamp_ns
        {
            let msgs = (s.messages_in + s.messages_out)
                .saturating_sub(prev.messages_in + prev.messages_out);
            slot.msgs_per_s = Some(msgs as f64 / ((s.stamp_ns - prev.stamp_ns) as f64 / 1e9));
        }
        if slot.first_stats.is_none_or(|f| f.pid != s.pid) {
            slot.first_stats = Some(*s);
        }
        slot.last_stats = Some(*s);
    }

    fn on_pidfd(&mut self, lp: &mut EventLoop<'_>, t: Token) {
        let Some(i) = self.slots.iter().position(|s| s.pid_token == Some(t)) else {
            return;
        };
        let slot = &mut self.slots[i];
        let death = match slot.child.as_mut().map(Child::try_reap) {
            Some(Ok(Some(death))) => death,
            Some(Ok(None)) => return, // spurious
            Some(Err(e)) => {
                error!("{}: waiting for pid {:?}: {e}", slot.spec.name, slot.pid());
                Death::Exited(-1)
            }
            None => return,
        };
        lp.unwatch(t);
        slot.pid_token = None;
        let pid = slot.pid().unwrap_or(0);
        if let Some(c) = slot.child.take() {
            slot.count_ended(&c, lp.now_ns());
        } // dropping it closes the pidfd
        let death = slot.killed_for.take().unwrap_or(death);
        if slot.spec.terminal {
            // Launch's Ctrl-C again, until (if) it is restarted.
            crate::child::reclaim_terminal();
        }
        let name = slot.spec.name.clone();
        let slot = &mut self.slots[i];
        let ran = Duration::from_nanos(lp.now_ns() - slot.started_ns);
        // What a process said last explains an exit it chose (a config error, a failure);
        // after a signal it is only whatever it happened to log before.
        let why = if matches!(death, Death::Exited(c) if c != 0) {
            last_line(&slot.log).map_or(String::new(), |l| format!("; its last words: {l:?}"))
        } else {
            String::new()
        };
        slot.exits
            .push(format!("{death} after {}", ms_or_secs(ran)));
        let msg = format!(
            "{} (pid {pid}) {death} after {}{why}",
            slot.spec.name,
            ms_or_secs(ran)
        );
        if death.is_failure() {
            warn!("{msg}");
        } else {
            info!("{msg}");
        }
        self.after_death(lp, i, death);
        // Its node died with it: remove the node's iceoryx2 resources now (its peers' ports
        // stop counting a dead subscriber, the restarted process starts clean). After the
        // restart timer is armed, so the cleanup (tens of ms in a debug build) runs during the
        // restart delay instead of adding to it; the loop is single-threaded, so the new process
        // still starts only after it.
        let t = std::time::Instant::now();
        match momac_harness::remove_dead_nodes(&self.config) {
            Ok(0) => {}
            Ok(n) => info!(
                "{name}: removed the resources of {n} dead iceoryx2 node(s) in {:?}",
                t.elapsed()
            ),
            Err(e) => warn!("{name}: removing dead iceoryx2 nodes: {e:#}"),
        }
    }

    fn after_death(&mut self, lp: &mut EventLoop<'_>, i: usize, death: Death) {
        let now = lp.now_ns();
        let slot = &mut self.slots[i];
        for t in [slot.health_timer.take(), slot.ready_timer.take()]
            .into_iter()
            .flatten()
        {
            lp.unwatch(t);
        }
        slot.died_ns = Some(now);
        let p = slot.spec.policy;
        let decision = p.decide(&mut slot.history, death, now);
        match decision {
            Decision::Restart { delay, attempt } => {
                slot.state = State::Backoff;
                slot.note = format!("restart in {}", ms_or_secs(delay));
                info!(
                    "{}: restart {attempt} of at most {} within {} in {}",
                    slot.spec.name,
                    p.max_restarts,
                    ms_or_secs(p.window),
                    ms_or_secs(delay)
                );
                slot.restart_timer = Some(lp.after(delay));
            }
            Decision::Done => {
                slot.state = State::Ended;
                slot.note = death.to_string();
                info!(
                    "{}: not restarted (restart = {:?})",
                    slot.spec.name, p.restart
                );
            }
            Decision::BadConfig => {
                slot.state = State::GaveUp;
                slot.note = "bad configuration".into();
                error!(
                    "{}: GIVING UP: its configuration or arguments are unusable (exit 2; the reason is in {}); fix them and start the run again — {}",
                    slot.spec.name,
                    slot.log.display(),
                    if slot.spec.required {
                        "the run cannot do without it: ending it"
                    } else {
                        "the others keep running"
                    }
                );
            }
            Decision::GiveUp { restarts } => {
                slot.state = State::GaveUp;
                slot.note = format!("{restarts} restarts in {}", ms_or_secs(p.window));
                error!(
                    "{}: GIVING UP after {restarts} restarts within {} (max_restarts = {}); last: {death}; log {} — {}",
                    slot.spec.name,
                    ms_or_secs(p.window),
                    p.max_restarts,
                    slot.log.display(),
                    if slot.spec.required {
                        "the run cannot do without it: ending it"
                    } else {
                        "the others keep running"
                    }
                );
            }
        }
        let slot = &self.slots[i];
        if let Some((trigger, why)) =
            black_box::on_death(&slot.spec.name, death, decision, &slot.note)
        {
            self.ask_snapshot(trigger, &why);
        }
        let slot = &self.slots[i];
        if slot.spec.terminal && matches!(slot.state, State::Ended | State::GaveUp) {
            // The operator's terminal program is gone (quit, or it will not come back): the
            // run was theirs, so it ends, as a Ctrl-C would.
            let name = slot.spec.name.clone();
            if !(slot.state == State::GaveUp && slot.spec.required) {
                self.end(lp, format!("{name}, which had the terminal, ended"));
                return;
            }
        }
        if slot.state == State::GaveUp && slot.spec.required {
            let reason = gave_up_reason(&slot.spec.name, &slot.note, death, last_line(&slot.log));
            let name = slot.spec.name.clone();
            self.end_with(
                lp,
                Some(RunOutcome::Failure),
                reason,
                format!("{name} was given up, and it is required"),
            );
            return;
        }
        self.advance(lp);
        if self.next_start == self.slots.len()
            && self
                .slots
                .iter()
                .all(|s| matches!(s.state, State::Ended | State::GaveUp))
        {
            // Nothing runs any more; if it came to that by giving up on processes, the run
            // failed (a run of processes that each finished is merely over).
            match self.slots.iter().find(|s| s.state == State::GaveUp) {
                Some(s) => {
                    let reason = gave_up_reason(&s.spec.name, &s.note, death, last_line(&s.log));
                    self.end_with(
                        lp,
                        Some(RunOutcome::Failure),
                        reason,
                        "no process is left running".into(),
                    );
                }
                None => self.end(lp, "no process is left running".into()),
            }
        }
    }

    fn on_timer(&mut self, lp: &mut EventLoop<'_>, t: Token) {
        let Some(i) = self
            .slots
            .iter()
            .position(|s| [s.restart_timer, s.health_timer, s.ready_timer].contains(&Some(t)))
        else {
            return;
        };
        let slot = &mut self.slots[i];
        if slot.restart_timer == Some(t) {
            slot.restart_timer = None;
            slot.restarts += 1;
            self.start(lp, i);
        } else if slot.health_timer == Some(t) {
            slot.health_timer = None;
            if let Some(c) = &slot.child {
                warn!(
                    "{} (pid {}): no heartbeat for {}: killing it (a hang is a crash)",
                    slot.spec.name,
                    c.pid(),
                    ms_or_secs(slot.spec.health_timeout)
                );
                slot.killed_for = Some(Death::Hung);
                c.signal(libc::SIGKILL);
            }
        } else if slot.ready_timer == Some(t) {
            slot.ready_timer = None;
            if let Some(c) = &slot.child {
                warn!(
                    "{} (pid {}): not ready after {}: killing it",
                    slot.spec.name,
                    c.pid(),
                    ms_or_secs(slot.spec.ready_timeout)
                );
                slot.killed_for = Some(Death::NotReady);
                c.signal(libc::SIGKILL);
            }
        }
    }

    fn rows(&self, now_ns: u64) -> Vec<Row> {
        self.slots
            .iter()
            .map(|s| {
                let stats = s.last_stats.filter(|_| s.child.is_some());
                let opt = |v: u64| (v > 0).then_some(v);
                Row {
                    name: s.spec.name.clone(),
                    state: match s.state {
                        State::Waiting => "waiting".into(),
                        State::Starting => "starting".into(),
                        State::Up => "up".into(),
                        State::Backoff => format!("backoff ({})", s.note),
                        State::Ended => format!("ended ({})", s.note),
                        State::GaveUp => format!("GAVE UP ({})", s.note),
                        State::Stopped => "stopped".into(),
                    },
                    pid: s.pid(),
                    uptime: s
                        .child
                        .as_ref()
                        .map(|_| Duration::from_nanos(now_ns.saturating_sub(s.started_ns))),
                    restarts: s.restarts,
                    msgs_per_s: s.msgs_per_s.filter(|_| stats.is_some()),
                    stage_p50_ns: stats.and_then(|x| opt(x.stage_latency.p50_ns)),
                    stage_p99_ns: stats.and_then(|x| opt(x.stage_latency.p99_ns)),
                    loop_p50_ns: stats.and_then(|x| opt(x.loop_period.p50_ns)),
                    loop_p99_ns: stats.and_then(|x| opt(x.loop_period.p99_ns)),
                    cpu_percent: stats.map(|x| x.cpu_permille as f64 / 10.0),
                    core: stats
                        .and_then(|x| usize::try_from(x.cpu_core).ok())
                        .or(s.spec.cpu),
                }
            })
            .collect()
    }

    fn show_status(&self, now_ns: u64) {
        let run = &self.opts.file.run;
        let header = Header {
            run_name: run.name.clone(),
            elapsed: Duration::from_nanos(now_ns.saturating_sub(self.run_start_ns)),
            duration: run.duration,
            session_dir: self.opts.session.clone(),
        };
        self.console.show(&header, &self.rows(now_ns));
    }

    /// Asks the recorder's black box for a snapshot; returns how many recorders got the
    /// request (0: none runs with a black box, which is fine).
    fn ask_snapshot(&mut self, trigger: SnapshotTrigger, why: &str) -> usize {
        self.snapshot_id = self.snapshot_id.wrapping_add(1);
        let request = SnapshotRequest::new(
            trigger,
            self.snapshot_id,
            momac_harness::monotonic_ns(),
            why,
        );
        match self.snapshots.publish(&request) {
            Ok(0) => {
                tracing::debug!("launch: no recorder listens for snapshots ({why})");
                0
            }
            Ok(n) => {
                info!(
                    "launch: asked the recorder for a snapshot ({}: {why})",
                    trigger.name()
                );
                n
            }
            Err(e) => {
                warn!("launch: asking for a snapshot: {e:#}");
                0
            }
        }
    }

    /// Asks for a snapshot and waits (at most [`black_box::SNAPSHOT_WAIT`]) for the recorder
    /// to have written it, so that stopping the recorder does not cut it short. A second
    /// Ctrl-C/SIGTERM ends the wait.
    fn snapshot_before_stopping(&mut self, trigger: SnapshotTrigger, why: &str) {
        let dir = black_box::recording_dir(&self.opts.session);
        let before = momac_types::msg::recorder::snapshot_files(&dir);
        if self.ask_snapshot(trigger, why) == 0 {
            info!("launch: no recorder with a black box (--snapshot-s) runs: no snapshot");
            return;
        }
        info!(
            "launch: waiting up to {} for the snapshot in {}",
            ms_or_secs(black_box::SNAPSHOT_WAIT),
            dir.display()
        );
        momac_harness::drain_termination_fd();
        let signals_before = momac_harness::termination_count();
        let waited = black_box::wait_for_snapshot(&dir, &before, black_box::SNAPSHOT_WAIT, |nap| {
            // Sleeps on the signal fd, so a Ctrl-C ends the nap at once.
            let _ = wait_readable(&[momac_harness::termination_fd()], nap);
            momac_harness::drain_termination_fd();
            momac_harness::termination_count() > signals_before
        });
        let message = black_box::waited_message(&waited, &dir);
        match waited {
            Waited::Written(..) => info!("{message}"),
            Waited::TimedOut(_) | Waited::Interrupted => warn!("{message}"),
        }
    }

    /// Stops every running child in reverse start order: SIGTERM to its group, SIGKILL after
    /// the grace period. A second Ctrl-C/SIGTERM meanwhile SIGKILLs all of them at once.
    fn stop_all(&mut self, stats: &Sub<ProcessStats>) {
        let grace = self.opts.file.run.stop_grace;
        momac_harness::drain_termination_fd();
        let signals_before = momac_harness::termination_count();
        let mut kill_all = false;
        for i in (0..self.slots.len()).rev() {
            let slot = &mut self.slots[i];
            if slot.state == State::Backoff {
                slot.state = State::Stopped;
            }
            let Some(child) = slot.child.as_mut() else {
                continue;
            };
            let pid = child.pid();
            let t = std::time::Instant::now();
            if !kill_all {
                child.signal(libc::SIGTERM);
            }
            let mut sent_kill = kill_all;
            if kill_all {
                child.signal(libc::SIGKILL);
            }
            let death = loop {
                match child.try_reap() {
                    Ok(Some(d)) => break Some(d),
                    Ok(None) => {}
                    Err(e) => {
                        error!("{}: waiting for pid {pid}: {e}", slot.spec.name);
                        break None;
                    }
                }
                let budget = if sent_kill {
                    Duration::from_secs(5)
                } else {
                    grace
                };
                let left = budget.saturating_sub(t.elapsed());
                if left.is_zero() {
                    if sent_kill {
                        error!(
                            "{} (pid {pid}): still alive 5 s after SIGKILL",
                            slot.spec.name
                        );
                        break None;
                    }
                    warn!(
                        "{} (pid {pid}): still running {} after SIGTERM: SIGKILL",
                        slot.spec.name,
                        ms_or_secs(grace)
                    );
                    child.signal(libc::SIGKILL);
                    sent_kill = true;
                    continue;
                }
                let fds = [child.pidfd(), momac_harness::termination_fd()];
                match wait_readable(&fds, left) {
                    Ok(ready) if ready.contains(&1) => {
                        momac_harness::drain_termination_fd();
                        if momac_harness::termination_count() > signals_before && !kill_all {
                            warn!("launch: second termination signal: killing every process now");
                            kill_all = true;
                            child.signal(libc::SIGKILL);
                            sent_kill = true;
                        }
                    }
                    Ok(_) => {}
                    Err(e) => {
                        error!("launch: poll: {e}");
                        break None;
                    }
                }
            };
            if let Some(d) = death {
                info!(
                    "{} (pid {pid}) stopped: {d}, {} after {}",
                    slot.spec.name,
                    ms_or_secs(t.elapsed()),
                    if kill_all { "SIGKILL" } else { "SIGTERM" }
                );
                slot.exits.push(format!("stopped by launch: {d}"));
            }
            if let Some(c) = slot.child.take() {
                slot.count_ended(&c, momac_harness::monotonic_ns());
            }
            slot.pid_token = None;
            slot.state = State::Stopped;
            // Its final stats (sent as it shut down) are in: the report's counters are then
            // the process's own totals, not those of its last periodic report.
            stats.drain(|s| self.on_stats(s));
        }
    }
}

/// The reason of a run that lost process `name` (`note`: why it was given up, its last death
/// and the last line it logged).
fn gave_up_reason(name: &str, note: &str, death: Death, last_words: Option<String>) -> RunReason {
    let mut detail = if death == Death::Exited(crate::policy::EXIT_CONFIG) {
        death.to_string()
    } else {
        format!("{note}; last {death}")
    };
    // What a process said last explains an exit it chose; after a signal it is noise.
    if matches!(death, Death::Exited(c) if c != 0)
        && let Some(l) = last_words
    {
        detail.push_str(": ");
        detail.push_str(l.trim());
    }
    RunReason::process_gave_up(name).with_detail(&detail)
}

/// Checks that the run's iceoryx2 domain is free: removes what dead processes of an earlier run
/// left, and refuses a domain another launch is running in. Returns the domain's config.
pub fn check_domain(prefix: &str, root: Option<&Path>) -> Result<iceoryx2::config::Config> {
    let config = momac_harness::iox_config(prefix, root)?;
    let removed = momac_harness::remove_dead_nodes(&config)?;
    if removed > 0 {
        info!(
            "launch: removed the resources of {removed} dead node(s) an earlier run left in prefix {prefix:?}"
        );
    }
    if let Some(pid) = live_launch(&config)? {
        bail!(
            "another launch (pid {pid}) is running in iceoryx2 prefix {prefix:?}: stop it, or give this run its own `iox_prefix` / --iox-prefix"
        );
    }
    Ok(config)
}

/// The pid of a live node named `launch` in the domain: another run owns it. (Other live nodes
/// — a tool watching, a recorder started by hand — may stay.)
fn live_launch(config: &iceoryx2::config::Config) -> Result<Option<u32>> {
    use iceoryx2::node::NodeView;
    use iceoryx2::prelude::*;
    let mut found = None;
    Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Alive(view) = state
            && let Some(d) = view.details()
            && d.name().as_str() == "launch"
        {
            found = Some(
                view.id()
                    .pid::<ipc::Service>()
                    .map_or(0, |p| p.value() as u32),
            );
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow::anyhow!("listing iceoryx2 nodes: {e:?}"))?;
    Ok(found)
}

/// Creates `<parent>/<YYYYmmdd-HHMMSS>-<name>` (with `-2`, `-3` … if taken) and returns it.
pub fn create_session_dir(parent: &Path, name: &str) -> Result<PathBuf> {
    std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    let stamp = local_stamp();
    for n in 1..1000 {
        let leaf = if n == 1 {
            format!("{stamp}-{name}")
        } else {
            format!("{stamp}-{name}-{n}")
        };
        let dir = parent.join(leaf);
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e).with_context(|| format!("creating {}", dir.display())),
        }
    }
    bail!(
        "{}: no free session folder name for {stamp}-{name}",
        parent.display()
    )
}

/// Local time as `YYYYmmdd-HHMMSS`.
fn local_stamp() -> String {
    // SAFETY: time(NULL) and localtime_r on a valid, zeroed tm are safe.
    unsafe {
        let t = libc::time(std::ptr::null_mut());
        let mut tm: libc::tm = std::mem::zeroed();
        libc::localtime_r(&t, &mut tm);
        format!(
            "{:04}{:02}{:02}-{:02}{:02}{:02}",
            tm.tm_year + 1900,
            tm.tm_mon + 1,
            tm.tm_mday,
            tm.tm_hour,
            tm.tm_min,
            tm.tm_sec
        )
    }
}

/// Copies what a run was started with into the session folder: the launch file and every
/// configuration file the processes read (`config/` folders' top-level `.toml`, `timing`
/// files), so a session can be studied, and repeated, later.
pub fn snapshot_inputs(file: &LaunchFile, session: &Path) -> Result<()> {
    std::fs::write(session.join("launch.toml"), &file.text)
        .with_context(|| format!("writing {}", session.join("launch.toml").display()))?;
    let dest = session.join("config");
    let mut copied = std::collections::BTreeSet::new();
    for p in &file.processes {
        let mut files = Vec::new();
        if let Some(dir) = &p.config
            && let Ok(entries) = std::fs::read_dir(dir)
        {
            files.extend(
                entries
                    .flatten()
                    .map(|e| e.path())
                    .filter(|f| f.extension().is_some_and(|x| x == "toml")),
            );
        }
        files.extend(p.timing.iter().cloned());
        for f in files {
            let Some(name) = f.file_name() else { continue };
            if copied.insert(name.to_owned()) {
                std::fs::create_dir_all(&dest)?;
                std::fs::copy(&f, dest.join(name))
                    .with_context(|| format!("copying {} into the session", f.display()))?;
            }
        }
    }
    Ok(())
}
