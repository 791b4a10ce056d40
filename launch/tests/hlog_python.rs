//! The `.hlog` files read in Python's hdrh with the same p99 as launch's own report (±1 %). Two synthetic processes (one restarted) write interval logs with the harness's own
//! writer, exactly as they do under launch; `report::build` merges them into
//! `latency.hlog` and `report.json`; `tests/python/check_hlog.py` reads the merged log with
//! Python `hdrh` and compares every tag's count and p99 with the report. The check must also
//! fail when the report is off by more than 1 %.
//!
//! Needs `python3` with the `hdrh` module (`pip install hdrhistogram`): without it the test
//! skips loudly, and fails when `CI` is set (`.ci/run` must install it).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use hdrhistogram::Histogram;
use momac_harness::{
    HISTOGRAM_MAX_NS, HISTOGRAM_SIGFIG, HLOG_DIR, HistogramKind, HlogWriter, hlog_tag,
};
use momac_launch::report::{self, ProcessSummary, RunInfo};

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/python/check_hlog.py")
}

/// Whether `python3` with `hdrh` is here; without it: fail under CI, else skip loudly.
fn python_with_hdrh() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import hdrh.log, hdrh.histogram"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        let msg = "python3 with the hdrh module is missing (pip install hdrhistogram==0.10.8)";
        if std::env::var_os("CI").is_some() {
            panic!("{msg}: .ci/run must `pip install hdrhistogram` before cargo test");
        }
        // Straight to the fd: the test harness captures `eprintln!`, and this must be seen.
        use std::io::Write as _;
        let _ = writeln!(
            std::io::stderr(),
            "\n******** SKIP hlog_python: {msg} ********\n"
        );
    }
    ok
}

/// A deterministic log-uniform latency stream (xorshift64*).
struct Rng(u64);
impl Rng {
    fn latency_ns(&mut self, lo: u64, hi: u64) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let u = (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64;
        (lo as f64 * (hi as f64 / lo as f64).powf(u)) as u64
    }
}

fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, HISTOGRAM_MAX_NS, HISTOGRAM_SIGFIG).unwrap()
}

/// One process's run: a log `<name>.<pid>.hlog` in `session/hlog`, `periods` stats periods of
/// 1 s from `start_s`, each with `n` values per histogram (value ranges in ns);
/// `shape` = `(periods, n)`.
fn process_log(
    session: &Path,
    name: &str,
    pid: u32,
    start_s: f64,
    hists: &[(HistogramKind<'_>, u64, u64)],
    shape: (u64, usize),
    rng: &mut Rng,
) {
    let (periods, n) = shape;
    let path = session.join(HLOG_DIR).join(format!("{name}.{pid}.hlog"));
    let wall = UNIX_EPOCH + Duration::from_secs_f64(start_s);
    let mono0 = 3_000_000_000;
    let mut w = HlogWriter::create(&path, name, wall, mono0).unwrap();
    for k in 0..periods {
        for &(kind, lo, hi) in hists {
            let mut h = histogram();
            for _ in 0..n {
                h.record(rng.latency_ns(lo, hi)).unwrap();
            }
            let start = mono0 + k * 1_000_000_000;
            w.write_interval(&hlog_tag(name, kind), &h, start, start + 1_000_000_000)
                .unwrap();
        }
        w.flush().unwrap();
    }
}

fn summary(name: &str, starts: u32) -> ProcessSummary {
    ProcessSummary {
        name: name.into(),
        starts,
        restarts: starts - 1,
        exits: vec![],
        final_state: "stopped".into(),
        gave_up: false,
        usage: Default::default(),
    }
}

/// Runs the Python check of `log` (a file or a folder of logs) against `report.json`.
fn check(session: &Path, log: &str) -> std::process::Output {
    Command::new("python3")
        .arg(script())
        .arg(session.join(log))
        .arg(session.join(report::REPORT_JSON))
        .output()
        .expect("python3 runs")
}

#[test]
fn python_hdrh_reads_the_merged_log_with_the_reports_p99() {
    if !python_with_hdrh() {
        return;
    }
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let session =
        std::env::temp_dir().join(format!("momac_hlog_python_{}_{nanos}", std::process::id()));
    std::fs::create_dir_all(session.join(HLOG_DIR)).unwrap();
    let started = 1_700_000_000.25;
    let mut rng = Rng(0x243f_6a88_85a3_08d3);
    let segment = [
        (HistogramKind::StageLatency, 3_000_000, 45_000_000),
        (HistogramKind::LoopPeriod, 175_000_000, 186_000_000),
    ];
    let bridge = [
        (HistogramKind::StageLatency, 15_000, 2_000_000),
        (HistogramKind::LoopPeriod, 58_000_000, 63_000_000),
        (HistogramKind::Named("e2e"), 30_000_000, 150_000_000),
        (HistogramKind::Named("ack_rtt"), 6_250_000, 14_000_000),
        (HistogramKind::Named("port_write"), 2_000, 90_000),
    ];
    process_log(
        &session,
        "segment",
        4001,
        started + 0.1,
        &segment,
        (8, 300),
        &mut rng,
    );
    process_log(
        &session,
        "bridge",
        4002,
        started + 0.2,
        &bridge,
        (4, 500),
        &mut rng,
    );
    // The bridge restarted (new pid, new file) after its first run died.
    process_log(
        &session,
        "bridge",
        4107,
        started + 5.7,
        &bridge,
        (3, 500),
        &mut rng,
    );

    let run = RunInfo {
        launch_file: "config/sim.launch.toml".into(),
        started_unix_s: started,
        duration: Duration::from_secs(9),
        end_reason: "run done (bridge)".into(),
        outcome: None,
        reason: None,
        reason_text: None,
        processes: vec![summary("segment", 1), summary("bridge", 2)],
    };
    let rep = report::build(&session, &run).unwrap();
    rep.write(&session).unwrap();
    println!("{}", rep.text());
    let head: String = std::fs::read_to_string(session.join(report::MERGED_HLOG))
        .unwrap()
        .lines()
        .take(6)
        .map(|l| format!("{}\n", &l[..l.len().min(110)]))
        .collect();
    println!("{head}");
    assert!(rep.warnings.is_empty(), "{:?}", rep.warnings);
    assert_eq!(rep.rows().count(), 7);
    assert_eq!(rep.row("bridge.e2e").unwrap().count, 7 * 500);

    // The merged log, and the processes' own logs (as the harness wrote them).
    for log in [report::MERGED_HLOG, HLOG_DIR] {
        let out = check(&session, log);
        let stdout = String::from_utf8_lossy(&out.stdout);
        println!("{log}:\n{stdout}{}", String::from_utf8_lossy(&out.stderr));
        assert!(
            out.status.success(),
            "{log}: check_hlog.py found mismatches:\n{stdout}"
        );
        assert!(stdout.contains("7 tag(s), 0 mismatch(es)"), "{stdout}");
        for tag in ["segment", "segment.period", "bridge.e2e", "bridge.ack_rtt"] {
            assert!(
                stdout
                    .lines()
                    .any(|l| l.starts_with(tag) && l.ends_with("ok")),
                "{log} {tag}: {stdout}"
            );
        }
    }

    // The check can fail: a report whose p99 is 5 % off is caught.
    let path = session.join(report::REPORT_JSON);
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let p99 = json["end_to_end"][0]["p99_ns"].as_u64().unwrap();
    json["end_to_end"][0]["p99_ns"] = (p99 + p99 / 20).into();
    std::fs::write(&path, serde_json::to_string(&json).unwrap()).unwrap();
    let out = check(&session, report::MERGED_HLOG);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("bridge.e2e") && l.contains("p99 differs")),
        "{stdout}"
    );
    std::fs::remove_dir_all(&session).unwrap();
}
