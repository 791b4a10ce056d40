//! Period jitter of a 1 kHz control loop on the harness's periodic timer (`lp.every`, the
//! code path `control` ticks on), in three configurations measured in the same run:
//! (a) unpinned at normal priority, (b) pinned to one core, (c) pinned and SCHED_FIFO 70.
//!
//! Jitter is |interval − 1 ms| between consecutive ticks; lateness is now − due at each wake.
//! The configurations run in interleaved blocks (a, b, c, a, b, c, …) so that the machine's
//! noise falls on all three alike. Each block is a fresh harness [`Process`] started on a fresh
//! thread with `ProcessOptions::cpu` / `priority`: pinning and priority apply to the calling
//! thread only, so they end with the block's thread and the main thread never changes.
//! SCHED_FIFO that is not permitted (EPERM) gives a row saying so, never numbers measured at
//! normal priority.
//!
//! `cargo bench -p momac-benches --bench control_jitter` (5000 ticks per
//! configuration); with `-- --test` 300 ticks each, to check that it works.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail, ensure};
use momac_benches::results::{self, Results, Table};
use momac_harness::{ExitReason, Process, ProcessOptions, Wake, current_policy};
use momac_types::display::us_1dp;
use momac_types::thesis::{CONTROL_PERIOD_MS, CONTROL_PERIOD_NS};

/// The control period measured.
const PERIOD: Duration = Duration::from_millis(1);
/// SCHED_FIFO priority of configuration (c).
const FIFO_PRIORITY: i32 = 70;
/// Blocks each configuration's ticks are split into (interleaved with the others').
const BLOCKS: u64 = 5;
/// The row text when SCHED_FIFO is refused.
const NOT_PERMITTED: &str = "not permitted (needs CAP_SYS_NICE / root)";

/// One configuration of the measuring thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Config {
    /// (a) unpinned, normal priority.
    Unpinned,
    /// (b) pinned to the core, normal priority.
    Pinned,
    /// (c) pinned to the core, SCHED_FIFO at [`FIFO_PRIORITY`].
    PinnedFifo,
}

impl Config {
    const ALL: [Config; 3] = [Config::Unpinned, Config::Pinned, Config::PinnedFifo];

    fn label(self, core: usize) -> String {
        match self {
            Config::Unpinned => "(a) unpinned, normal priority".into(),
            Config::Pinned => format!("(b) pinned to core {core}, normal priority"),
            Config::PinnedFifo => {
                format!("(c) pinned to core {core}, SCHED_FIFO {FIFO_PRIORITY}")
            }
        }
    }

    fn options(self, iox: &Iox, core: usize) -> ProcessOptions {
        let opts = ProcessOptions::new("control_jitter")
            .prefix(&iox.prefix)
            .root(&iox.root);
        match self {
            Config::Unpinned => opts,
            Config::Pinned => opts.cpu(core),
            Config::PinnedFifo => opts.cpu(core).priority(FIFO_PRIORITY),
        }
    }
}

/// The iceoryx2 prefix and root of this run, removed on drop.
struct Iox {
    prefix: String,
    root: PathBuf,
}

impl Iox {
    fn new() -> Self {
        let pid = std::process::id();
        Self {
            prefix: format!("mb_jitter_{pid}_"),
            root: std::env::temp_dir().join(format!("momac-bench-jitter-{pid}")),
        }
    }
}

impl Drop for Iox {
    fn drop(&mut self) {
        momac_harness::remove_prefix_files(&self.prefix);
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

/// What the ticks of one configuration measured, ns.
#[derive(Debug, Default)]
struct Samples {
    /// |interval − period| between consecutive ticks of a block.
    jitter_ns: Vec<u64>,
    /// now − due at each tick.
    late_ns: Vec<u64>,
}

/// The last core this process may run on (core 1 on a 2-core machine): the one least likely to
/// take the machine's interrupts and housekeeping.
fn last_core() -> Result<usize> {
    core_affinity::get_core_ids()
        .and_then(|ids| ids.iter().map(|c| c.id).max())
        .context("cannot read this machine's cores (sched_getaffinity)")
}

/// Whether this process may switch a thread to SCHED_FIFO at [`FIFO_PRIORITY`]: tried on a
/// throwaway thread, which ends with the policy it took.
fn fifo_permitted() -> Result<std::result::Result<(), std::io::Error>> {
    std::thread::spawn(|| {
        let param = libc::sched_param {
            sched_priority: FIFO_PRIORITY,
        };
        // SAFETY: `param` is a valid sched_param; pid 0 is this (throwaway) thread.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    })
    .join()
    .map_err(|_| anyhow::anyhow!("the SCHED_FIFO probe thread panicked"))
}

/// The cores the calling thread may run on.
fn allowed_cores() -> Result<Vec<usize>> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; pid 0 is the calling thread and the
    // size is the set's own.
    let set = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            bail!("sched_getaffinity: {}", std::io::Error::last_os_error());
        }
        set
    };
    // SAFETY: `set` is an initialized cpu_set_t; `c` is below CPU_SETSIZE.
    Ok((0..libc::CPU_SETSIZE as usize)
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect())
}

/// Checks that the harness put the calling thread where `config` asks: a pin or a priority
/// that did not take would otherwise be measured under the wrong label.
fn check_applied(config: Config, core: usize) -> Result<()> {
    let cores = allowed_cores()?;
    let policy = current_policy();
    let (want_pinned, want_policy) = match config {
        Config::Unpinned => (false, (libc::SCHED_OTHER, 0)),
        Config::Pinned => (true, (libc::SCHED_OTHER, 0)),
        Config::PinnedFifo => (true, (libc::SCHED_FIFO, FIFO_PRIORITY)),
    };
    if want_pinned {
        ensure!(
            cores == [core],
            "{config:?}: thread may run on cores {cores:?}, not only on core {core}"
        );
    } else {
        ensure!(
            cores.len() > 1,
            "{config:?}: thread is confined to cores {cores:?}"
        );
    }
    ensure!(
        policy == want_policy,
        "{config:?}: thread runs with policy/priority {policy:?}, not {want_policy:?}"
    );
    Ok(())
}

/// One block: a fresh process on a fresh thread in `config`, `ticks` ticks of [`PERIOD`].
fn run_block(config: Config, iox: &Iox, core: usize, ticks: u64) -> Result<Samples> {
    let opts = config.options(iox, core);
    let run = move || -> Result<Samples> {
        let process = Process::start(opts)?;
        check_applied(config, core)?;
        let period_ns = PERIOD.as_nanos() as u64;
        let mut s = Samples::default();
        let mut lp = process.event_loop();
        let tick = lp.every(PERIOD);
        let (mut n, mut prev) = (0u64, None::<u64>);
        let exit = lp.run(|ctx, wake| {
            if wake == Wake::Timer(tick) {
                let now = ctx.now_ns();
                ctx.stats().loop_tick(now);
                s.late_ns.push(now.saturating_sub(ctx.due_ns()));
                if let Some(p) = prev {
                    s.jitter_ns.push(now.saturating_sub(p).abs_diff(period_ns));
                }
                prev = Some(now);
                n += 1;
                if n == ticks {
                    ctx.stop();
                }
            }
            Ok(())
        })?;
        drop(lp);
        process.shutdown();
        ensure!(
            exit == ExitReason::Stopped,
            "{config:?}: the loop ended with {exit:?} after {n} of {ticks} ticks"
        );
        Ok(s)
    };
    std::thread::Builder::new()
        .name("jitter".into())
        .spawn(run)
        .context("spawning the measuring thread")?
        .join()
        .map_err(|_| anyhow::anyhow!("{config:?}: the measuring thread panicked"))?
}

/// The 1-minute load average (`/proc/loadavg`): other work sharing the cores shows in the
/// figures, so the table says how much there was.
fn load_1min() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|t| t.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "unknown".into())
}

/// The row of one measured configuration; `reference_p99_ns` is the unpinned row's p99 jitter.
fn row(label: String, s: &mut Samples, reference_p99_ns: u64) -> Vec<String> {
    s.jitter_ns.sort_unstable();
    s.late_ns.sort_unstable();
    let (j, l) = (&s.jitter_ns, &s.late_ns);
    let j99 = results::percentile(j, 0.99);
    let vs_unpinned = if reference_p99_ns == 0 {
        "–".to_string()
    } else {
        format!("{:.2}×", j99 as f64 / reference_p99_ns as f64)
    };
    let vs_thesis = j99 as f64 / CONTROL_PERIOD_NS as f64;
    vec![
        label,
        us_1dp(results::percentile(j, 0.5)),
        us_1dp(j99),
        us_1dp(j.last().copied().unwrap_or(0)),
        us_1dp(results::percentile(l, 0.5)),
        us_1dp(results::percentile(l, 0.99)),
        us_1dp(l.last().copied().unwrap_or(0)),
        vs_unpinned,
        format!("{:.3} %", vs_thesis * 100.0),
    ]
}

/// A row with `text` instead of figures.
fn text_row(label: String, text: &str, columns: usize) -> Vec<String> {
    let mut r = vec![label, text.to_string()];
    r.resize(columns, "–".to_string());
    r
}

fn main() -> Result<()> {
    momac_harness::init_logging();
    let test_mode = momac_benches::results::test_mode();
    let ticks_per_config: u64 = if test_mode { 300 } else { 5000 };
    let ticks_per_block = ticks_per_config / BLOCKS;
    let core = last_core()?;
    let load_start = load_1min();
    let fifo = fifo_permitted()?;
    let main_policy = current_policy();
    let iox = Iox::new();
    std::fs::create_dir_all(&iox.root)
        .with_context(|| format!("creating {}", iox.root.display()))?;

    let configs: Vec<Config> = Config::ALL
        .into_iter()
        .filter(|&c| c != Config::PinnedFifo || fifo.is_ok())
        .collect();
    let mut samples: Vec<Samples> = configs.iter().map(|_| Samples::default()).collect();
    for block in 0..BLOCKS {
        for (config, acc) in configs.iter().zip(&mut samples) {
            eprintln!("block {}/{BLOCKS}: {config:?}", block + 1);
            let s = run_block(*config, &iox, core, ticks_per_block)?;
            acc.jitter_ns.extend(s.jitter_ns);
            acc.late_ns.extend(s.late_ns);
        }
    }
    ensure!(
        current_policy() == main_policy && allowed_cores()?.len() > 1,
        "the main thread's scheduling changed during the run"
    );

    let columns: Vec<String> = [
        "configuration",
        "jitter p50 µs",
        "jitter p99 µs",
        "jitter max µs",
        "lateness p50 µs",
        "lateness p99 µs",
        "lateness max µs",
        "p99 jitter / unpinned",
        "p99 jitter / 60 ms",
    ]
    .map(String::from)
    .into();
    let reference_p99_ns = {
        let mut j = samples[0].jitter_ns.clone();
        j.sort_unstable();
        results::percentile(&j, 0.99)
    };
    let mut rows = Vec::new();
    for (config, s) in configs.iter().zip(&mut samples) {
        rows.push(row(config.label(core), s, reference_p99_ns));
    }
    if let Err(e) = &fifo {
        let text = if e.raw_os_error() == Some(libc::EPERM) {
            NOT_PERMITTED.to_string()
        } else {
            format!("sched_setscheduler failed: {e}")
        };
        rows.push(text_row(
            Config::PinnedFifo.label(core),
            &text,
            columns.len(),
        ));
    }
    let mut thesis = text_row(
        format!("thesis: control period {CONTROL_PERIOD_MS} ms (for scale)"),
        "–",
        columns.len(),
    );
    if let Some(last) = thesis.last_mut() {
        *last = "100 %".into();
    }
    rows.push(thesis);

    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    let table = Table {
        title: format!(
            "control loop at {} Hz (harness EventLoop::every): period jitter and wake lateness, µs",
            1_000_000_000 / PERIOD.as_nanos()
        ),
        columns,
        rows,
        notes: vec![
            format!(
                "{ticks_per_config} ticks of {PERIOD:?} per configuration, in {BLOCKS} interleaved blocks \
                 of {ticks_per_block} (a, b, c, a, …); each block a fresh harness Process on a fresh thread \
                 (ProcessOptions::cpu / priority), verified with sched_getaffinity / sched_getscheduler"
            ),
            "jitter = |interval − 1 ms| between consecutive ticks of a block; lateness = now − due at \
             each wake (CLOCK_MONOTONIC); percentiles nearest rank over all ticks"
                .into(),
            format!(
                "machine: {cpus} CPU(s), 1-min load average {load_start} at the start and {} at the end; \
                 pinned configurations use core {core} (the last)",
                load_1min()
            ),
            format!(
                "ratios: p99 jitter against row (a)'s, and against the thesis's control period \
                 ({CONTROL_PERIOD_MS} ms)"
            ),
        ],
    };
    results::write(&Results {
        benchmark: "control_jitter".into(),
        test_mode,
        tables: vec![table],
    })?;
    drop(iox);
    Ok(())
}
