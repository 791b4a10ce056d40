//! What a peer run prints: one JSON line, the same fields for every runtime, so the
//! benchmarks generator can put them in one table. End to end is momac's own definition of
//! the chain as far as a peer goes: the frame's capture stamp (`Trace` `Capture`, stamped
//! when the source emits it) to the command's `Control` stamp, ns, both `CLOCK_MONOTONIC`.

use std::collections::BTreeMap;

use anyhow::{Context, Result};
use hdrhistogram::Histogram;
use momac_types::msg::{ActuatorCommand, Stage};
use serde::Serialize;

use momac_peer_frames::Rate;
pub use momac_peer_frames::monotonic_ns;

/// The hops of a command's trace, each one stage's stamp minus the previous one's (as
/// momac's "where the e2e time goes" table): name, from, to.
pub const HOPS: [(&str, Stage, Stage); 3] = [
    ("capture_to_segment", Stage::Capture, Stage::Segment),
    ("segment_to_triangulate", Stage::Segment, Stage::Triangulate),
    ("triangulate_to_control", Stage::Triangulate, Stage::Control),
];

/// 1 ns to 60 s at 3 significant digits (a longer one saturates at 60 s).
fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid histogram bounds")
}

/// The end-to-end latencies of the commands, their hops, and when the first came.
#[derive(Debug, Clone)]
pub struct E2eRecorder {
    histogram: Histogram<u64>,
    hops: [Histogram<u64>; 3],
    commanded: u64,
    first_command_ns: Option<u64>,
}

impl Default for E2eRecorder {
    fn default() -> Self {
        Self {
            histogram: histogram(),
            hops: [histogram(), histogram(), histogram()],
            commanded: 0,
            first_command_ns: None,
        }
    }
}

impl E2eRecorder {
    /// One command out of control: its capture → control latency is recorded (a command
    /// derived from no frame, or with stamps out of order, is counted but not recorded).
    pub fn record(&mut self, command: &ActuatorCommand) {
        self.commanded += 1;
        let trace = &command.trace;
        if self.first_command_ns.is_none() {
            self.first_command_ns = trace.at(Stage::Control);
        }
        if let Some(ns) = trace.latency_ns(Stage::Capture, Stage::Control) {
            self.histogram.saturating_record(ns.max(1));
        }
        for ((_, from, to), h) in HOPS.iter().zip(&mut self.hops) {
            if let Some(ns) = trace.latency_ns(*from, *to) {
                h.saturating_record(ns.max(1));
            }
        }
    }

    /// Commands recorded.
    pub fn commanded(&self) -> u64 {
        self.commanded
    }

    /// The control stamp of the first command, ns.
    pub fn first_command_ns(&self) -> Option<u64> {
        self.first_command_ns
    }

    /// Quantile `q` (0–1) of end to end, µs (0 without samples).
    fn quantile_us(&self, q: f64) -> f64 {
        quantile_us(&self.histogram, q)
    }
}

/// Quantile `q` (0–1) of `h`, µs (0 without samples).
fn quantile_us(h: &Histogram<u64>, q: f64) -> f64 {
    if h.is_empty() {
        return 0.0;
    }
    h.value_at_quantile(q) as f64 / 1_000.0
}

/// The one JSON line of a peer run.
#[derive(Debug, Clone, Serialize)]
pub struct PeerReport {
    /// The runtime: "copper", "dora", "momac", …
    pub runtime: String,
    /// The rate asked: frames per second, or "max".
    pub rate: String,
    /// How long the pipeline ran, s (from the first frame asked for to the stop).
    pub seconds: f64,
    /// Frames the source emitted.
    pub frames_emitted: u64,
    /// Frames that produced a command.
    pub frames_commanded: u64,
    /// `frames_emitted − frames_commanded` (frames in flight at the stop included).
    pub dropped: u64,
    /// End to end, capture stamp → control output: percentiles and maximum, µs.
    pub e2e_p50_us: f64,
    pub e2e_p99_us: f64,
    pub e2e_p999_us: f64,
    pub e2e_max_us: f64,
    /// Samples in the end-to-end histogram.
    pub e2e_samples: u64,
    /// The median of each hop of the trace ([`HOPS`]), µs: where the end to end goes.
    pub hop_p50_us: BTreeMap<String, f64>,
    /// CPU of the whole process over the run (utime + stime ÷ wall; 100 = one core).
    pub cpu_percent: f64,
    /// Peak resident set (VmHWM), KiB.
    pub peak_rss_kib: u64,
    /// Process start (/proc/self/stat `starttime`, clock-tick resolution) → first command, ms.
    pub startup_ms: f64,
    /// Of which the shared pre-rendering of the frames, ms (every peer pays the same).
    pub prerender_ms: f64,
    /// Anything a reader must know about this run (the runtime's settings).
    pub notes: Vec<String>,
}

/// What the run's window measured: the recorder, the frames emitted, CPU and wall at both ends.
#[derive(Debug, Clone)]
pub struct RunWindow {
    /// CPU seconds of the process when the run began.
    pub cpu_start_s: f64,
    /// `CLOCK_MONOTONIC` ns when the run began.
    pub start_ns: u64,
    /// CPU seconds of the process when it stopped.
    pub cpu_end_s: f64,
    /// `CLOCK_MONOTONIC` ns when it stopped.
    pub end_ns: u64,
}

impl RunWindow {
    /// Opens a window now.
    pub fn begin() -> Result<Self> {
        let cpu = process_cpu_s()?;
        let now = monotonic_ns();
        Ok(Self {
            cpu_start_s: cpu,
            start_ns: now,
            cpu_end_s: cpu,
            end_ns: now,
        })
    }

    /// Closes it now.
    pub fn end(&mut self) -> Result<()> {
        self.cpu_end_s = process_cpu_s()?;
        self.end_ns = monotonic_ns();
        Ok(())
    }

    /// Wall time of the window, s.
    pub fn seconds(&self) -> f64 {
        self.end_ns.saturating_sub(self.start_ns) as f64 / 1e9
    }
}

impl PeerReport {
    /// The report of a run of `runtime` at `rate`.
    ///
    /// # Errors
    ///
    /// /proc unreadable.
    pub fn new(
        runtime: &str,
        rate: Rate,
        window: &RunWindow,
        emitted: u64,
        e2e: &E2eRecorder,
        prerender_ms: f64,
        notes: Vec<String>,
    ) -> Result<Self> {
        let seconds = window.seconds();
        let cpu = window.cpu_end_s - window.cpu_start_s;
        let startup_ms = match e2e.first_command_ns() {
            Some(first) => first.saturating_sub(process_start_monotonic_ns()?) as f64 / 1e6,
            None => f64::NAN,
        };
        let h = &e2e.histogram;
        Ok(Self {
            runtime: runtime.into(),
            rate: rate.to_string(),
            seconds,
            frames_emitted: emitted,
            frames_commanded: e2e.commanded(),
            dropped: emitted.saturating_sub(e2e.commanded()),
            e2e_p50_us: e2e.quantile_us(0.5),
            e2e_p99_us: e2e.quantile_us(0.99),
            e2e_p999_us: e2e.quantile_us(0.999),
            e2e_max_us: if h.is_empty() {
                0.0
            } else {
                h.max() as f64 / 1e3
            },
            e2e_samples: h.len(),
            hop_p50_us: HOPS
                .iter()
                .zip(&e2e.hops)
                .map(|((name, _, _), h)| ((*name).to_owned(), quantile_us(h, 0.5)))
                .collect(),
            cpu_percent: if seconds > 0.0 {
                100.0 * cpu / seconds
            } else {
                0.0
            },
            peak_rss_kib: peak_rss_kib()?,
            startup_ms,
            prerender_ms,
            notes,
        })
    }

    /// The JSON line.
    pub fn to_json_line(&self) -> String {
        serde_json::to_string(self).expect("a report serializes")
    }
}

fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the call; both clocks exist on Linux.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn clock_ticks_per_s() -> f64 {
    // SAFETY: sysconf only reads a system constant.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if hz > 0 { hz as f64 } else { 100.0 }
}

/// The fields of /proc/self/stat after the command name (field 3 on), as text.
fn stat_fields() -> Result<Vec<String>> {
    let text = std::fs::read_to_string("/proc/self/stat").context("reading /proc/self/stat")?;
    // The command name is in parentheses and may hold spaces: split after its last ')'.
    let rest = text
        .rsplit_once(')')
        .map(|(_, r)| r)
        .context("/proc/self/stat: no command name")?;
    Ok(rest.split_whitespace().map(str::to_owned).collect())
}

/// utime + stime of the whole process so far (all its threads), s: the sum /proc/self/stat's
/// fields 14 and 15 give, read through getrusage(2), which has microseconds where /proc has
/// clock ticks (10 ms: too coarse for a pipeline idling at 30 fps).
pub fn process_cpu_s() -> Result<f64> {
    // SAFETY: an all-zero rusage is a valid value for getrusage to overwrite.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `usage` is a valid, writable rusage for the duration of the call.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    anyhow::ensure!(rc == 0, "getrusage: {}", std::io::Error::last_os_error());
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    Ok(s(usage.ru_utime) + s(usage.ru_stime))
}

/// When the process started, on `CLOCK_MONOTONIC`, ns (field 22 `starttime` is in clock ticks
/// since boot: the process's age on the boot clock, subtracted from the monotonic now).
pub fn process_start_monotonic_ns() -> Result<u64> {
    let f = stat_fields()?;
    let start_ticks: u64 = f[19].parse()?;
    let start_boot_ns = (start_ticks as f64 / clock_ticks_per_s() * 1e9) as u64;
    let (boot, mono) = (clock_ns(libc::CLOCK_BOOTTIME), monotonic_ns());
    Ok(mono.saturating_sub(boot.saturating_sub(start_boot_ns)))
}

/// Peak resident set size (VmHWM), KiB.
pub fn peak_rss_kib() -> Result<u64> {
    let text = std::fs::read_to_string("/proc/self/status").context("reading /proc/self/status")?;
    let line = text
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .context("/proc/self/status: no VmHWM")?;
    Ok(line
        .split_whitespace()
        .nth(1)
        .context("VmHWM: no value")?
        .parse()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::msg::Trace;

    #[test]
    fn commands_give_their_capture_to_control_latency() {
        let mut e2e = E2eRecorder::default();
        for (capture, control) in [(1_000, 3_000), (2_000, 12_000)] {
            let mut c = ActuatorCommand {
                trace: Trace::for_frame(1, capture),
                ..ActuatorCommand::default()
            };
            c.trace.stamp(Stage::Segment, capture + 500);
            c.trace.stamp(Stage::Triangulate, capture + 700);
            c.trace.stamp(Stage::Control, control);
            e2e.record(&c);
        }
        // A command from no frame counts, but has no latency.
        e2e.record(&ActuatorCommand::default());
        assert_eq!(e2e.commanded(), 3);
        assert_eq!(e2e.first_command_ns(), Some(3_000));
        let window = RunWindow::begin().unwrap();
        let r = PeerReport::new("test", Rate::Max, &window, 5, &e2e, 0.0, vec![]).unwrap();
        assert_eq!((r.dropped, r.e2e_samples), (2, 2));
        assert!((r.e2e_max_us - 10.0).abs() < 0.01, "{}", r.e2e_max_us);
        assert!((r.e2e_p50_us - 2.0).abs() < 0.01, "{}", r.e2e_p50_us);
        assert!(r.peak_rss_kib > 0);
        assert!((r.hop_p50_us["capture_to_segment"] - 0.5).abs() < 0.01);
        assert!((r.hop_p50_us["segment_to_triangulate"] - 0.2).abs() < 0.01);
        assert!(r.to_json_line().starts_with("{\"runtime\":\"test\""));
    }

    #[test]
    fn the_process_started_before_now() {
        let start = process_start_monotonic_ns().unwrap();
        assert!(start <= monotonic_ns());
        assert!(process_cpu_s().unwrap() >= 0.0);
    }
}
