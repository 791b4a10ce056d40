//! HDR interval logs (`.hlog`): every stats period a process appends its interval histograms to
//! `SESSION/hlog/<name>.<pid>.hlog`, so launch can merge all processes (and every restart of
//! each) into the run's latency report, and any HdrHistogram tool (Python `hdrh`, Java's
//! `HistogramLogProcessor`) can read them. SPEC §8 asks for per-stage, end-to-end and
//! loop-period HDR figures; the thesis's reference is vision every 180 ms and control every
//! 60 ms (fig 7.11).
//!
//! The format, tags and timestamps are documented on [`HlogWriter`].

use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use hdrhistogram::Histogram;
use hdrhistogram::serialization::interval_log::{
    IntervalLogIterator, IntervalLogWriterBuilder, LogEntry, Tag,
};
use hdrhistogram::serialization::{Deserializer, V2DeflateSerializer};

/// The folder of the interval logs inside a session folder.
pub const HLOG_DIR: &str = "hlog";

/// Suffix of a histogram's tag for the process's loop period.
pub const PERIOD_SUFFIX: &str = "period";

/// Which of a process's histograms an interval belongs to (it decides the tag).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HistogramKind<'a> {
    /// The process's stage latency, input trace stamp → its output.
    StageLatency,
    /// The period of the process's main loop.
    LoopPeriod,
    /// A named histogram ([`crate::Stats::histogram`]).
    Named(&'a str),
}

/// `s` with every character outside `[A-Za-z0-9_.-]` replaced by `_` (an empty `s` is `_`):
/// tags and file names never hold `,`, spaces or line breaks, which the log format reserves.
pub fn sanitize_tag(s: &str) -> String {
    if s.is_empty() {
        return "_".to_string();
    }
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '-') {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The tag of `kind` of process `process`: `<process>`, `<process>.period` or
/// `<process>.<name>`, sanitized.
pub fn hlog_tag(process: &str, kind: HistogramKind<'_>) -> String {
    let p = sanitize_tag(process);
    match kind {
        HistogramKind::StageLatency => p,
        HistogramKind::LoopPeriod => format!("{p}.{PERIOD_SUFFIX}"),
        HistogramKind::Named(n) => format!("{p}.{}", sanitize_tag(n)),
    }
}

/// Appends interval histograms to one `.hlog` file. Each call writes whole lines;
/// [`HlogWriter::flush`] after each period bounds what a SIGKILL can lose to that period.
///
/// # Format
///
/// The HdrHistogram interval log format (the `hdrhistogram` crate's
/// [`interval_log`](hdrhistogram::serialization::interval_log) writer), each histogram V2
/// deflate, base64, one line per interval: `Tag=<tag>,<start s>,<length s>,<max>,<histogram>`.
/// Values are nanoseconds, 1 ns..60 s, 3 significant digits (as [`crate::Stats`] records them).
///
/// # Tags
///
/// One tag per histogram ([`hlog_tag`]): `<name>` for the process's stage latency (input trace
/// stamp → its output), `<name>.period` for its loop period, `<name>.<histogram>` for a named
/// histogram (the bridge's `bridge.e2e`, `bridge.ack_rtt`, …). Every character outside
/// `[A-Za-z0-9_.-]` becomes `_` ([`sanitize_tag`]), so a tag never holds the format's
/// separators. A named histogram called `period` would share the loop period's tag: don't.
///
/// # Timestamps
///
/// The header carries `#[StartTime: S (seconds since epoch)]` and `#[BaseTime: S …]`, both the
/// wall clock when the log was opened (at process start), truncated to the millisecond; every
/// interval's start is in seconds *since BaseTime* (3 decimals, the writer's precision). The
/// monotonic clock the process measures with is mapped to the wall clock once, when the log is
/// opened ([`HlogWriter::create`]): a wall-clock step during the run does not bend the intervals.
/// A reader gets the absolute start as BaseTime + timestamp ([`read_hlog`] does that, and so
/// does Python's `hdrh.log.HistogramLogReader`), which puts the logs of many processes and
/// restarts on one time base.
pub struct HlogWriter {
    path: PathBuf,
    out: BufWriter<File>,
    serializer: V2DeflateSerializer,
    /// BaseTime of the log, ms since the epoch.
    base_unix_ms: u64,
    /// The monotonic clock's reading at BaseTime, ns (may be "before" the process started by
    /// up to 1 ms: BaseTime is truncated to the millisecond).
    base_mono_ns: u64,
}

impl std::fmt::Debug for HlogWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HlogWriter")
            .field("path", &self.path)
            .field("base_unix_ms", &self.base_unix_ms)
            .finish_non_exhaustive()
    }
}

fn unix_ns(t: SystemTime) -> u128 {
    t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos())
}

impl HlogWriter {
    /// Creates the log of process `name` (pid `pid`) in `session/hlog/` (created if needed):
    /// `<name>.<pid>.hlog`, or `<name>.<pid>.<n>.hlog` should that exist already (a reused
    /// pid). `start_mono_ns` is the process's start on [`crate::monotonic_ns`]; the wall clock
    /// is read now and becomes the log's StartTime/BaseTime.
    pub fn for_process(
        session: &Path,
        name: &str,
        pid: u32,
        start_mono_ns: u64,
    ) -> io::Result<Self> {
        let dir = session.join(HLOG_DIR);
        fs::create_dir_all(&dir)
            .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", dir.display())))?;
        let wall = SystemTime::now();
        let stem = format!("{}.{pid}", sanitize_tag(name));
        let header = format!(
            "momac {name} (pid {pid}): interval histograms in ns; tags: {stage} = stage latency, \
             {period} = loop period, {stage}.<name> = named histograms; interval start in s since BaseTime",
            stage = hlog_tag(name, HistogramKind::StageLatency),
            period = hlog_tag(name, HistogramKind::LoopPeriod),
        );
        let mut n = 0u32;
        loop {
            let file = if n == 0 {
                format!("{stem}.hlog")
            } else {
                format!("{stem}.{n}.hlog")
            };
            match Self::create(&dir.join(file), &header, wall, start_mono_ns) {
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists && n < 100 => n += 1,
                r => return r,
            }
        }
    }

    /// Creates a new log at `path` (fails if it exists) with `comment` as header comment and
    /// `wall` (truncated to the ms) as StartTime and BaseTime; `mono_ns` is the monotonic clock
    /// at `wall`, the one mapping of the two clocks this log uses.
    pub fn create(path: &Path, comment: &str, wall: SystemTime, mono_ns: u64) -> io::Result<Self> {
        let wall_ns = unix_ns(wall);
        let base_unix_ms = (wall_ns / 1_000_000) as u64;
        let base_mono_ns = mono_ns.saturating_sub((wall_ns % 1_000_000) as u64);
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", path.display())))?;
        let mut out = BufWriter::new(file);
        let mut serializer = V2DeflateSerializer::new();
        let base = UNIX_EPOCH + Duration::from_millis(base_unix_ms);
        let mut builder = IntervalLogWriterBuilder::new();
        builder.with_start_time(base).with_base_time(base);
        for line in comment.lines() {
            builder.add_comment(line);
        }
        builder.begin_log_with(&mut out, &mut serializer)?;
        out.flush()?;
        Ok(Self {
            path: path.to_path_buf(),
            out,
            serializer,
            base_unix_ms,
            base_mono_ns,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The log's BaseTime (= StartTime), seconds since the epoch.
    pub fn base_unix_s(&self) -> f64 {
        self.base_unix_ms as f64 / 1e3
    }

    /// Appends `h` as the interval `[start_mono_ns, end_mono_ns]` (monotonic clock) tagged
    /// `tag`. Buffered: call [`HlogWriter::flush`] at the end of the period.
    pub fn write_interval(
        &mut self,
        tag: &str,
        h: &Histogram<u64>,
        start_mono_ns: u64,
        end_mono_ns: u64,
    ) -> io::Result<()> {
        let start = Duration::from_nanos(start_mono_ns.saturating_sub(self.base_mono_ns));
        let length = Duration::from_nanos(end_mono_ns.saturating_sub(start_mono_ns));
        self.write_at(tag, h, start, length)
    }

    /// Appends `h` as the interval starting `start_unix_s` (seconds since the epoch; one before
    /// BaseTime is written at BaseTime) and lasting `length_s`, tagged `tag` — for logs merged
    /// from other logs.
    pub fn write_interval_unix(
        &mut self,
        tag: &str,
        h: &Histogram<u64>,
        start_unix_s: f64,
        length_s: f64,
    ) -> io::Result<()> {
        let secs = |s: f64| Duration::try_from_secs_f64(s.max(0.0)).unwrap_or_default();
        let start = secs(start_unix_s - self.base_unix_s());
        self.write_at(tag, h, start, secs(length_s))
    }

    /// Appends an interval whose histogram is already serialized and base64-encoded
    /// (`encoded`, as [`HlogInterval::encoded`] holds it) with `max` its largest value — how a
    /// merged log copies intervals from other logs without decoding them again.
    pub fn write_encoded_unix(
        &mut self,
        tag: &str,
        start_unix_s: f64,
        length_s: f64,
        max: u64,
        encoded: &str,
    ) -> io::Result<()> {
        if encoded.is_empty()
            || !encoded
                .bytes()
                .all(|c| c.is_ascii_alphanumeric() || b"+/=".contains(&c))
        {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "{}: interval histogram for {tag} is not base64",
                    self.path.display()
                ),
            ));
        }
        let secs = |s: f64| s.max(0.0);
        // The crate writer's own line layout (interval_log::InternalLogWriter).
        writeln!(
            self.out,
            "Tag={},{:.3},{:.3},{:.3},{encoded}",
            sanitize_tag(tag),
            secs(start_unix_s - self.base_unix_s()),
            secs(length_s),
            max as f64,
        )
    }

    fn write_at(
        &mut self,
        tag: &str,
        h: &Histogram<u64>,
        start: Duration,
        length: Duration,
    ) -> io::Result<()> {
        let clean = sanitize_tag(tag);
        let tag = Tag::new(&clean).expect("a sanitized tag has no reserved character");
        // An empty builder writes no header: it only wraps our file and serializer for one line.
        IntervalLogWriterBuilder::new()
            .begin_log_with(&mut self.out, &mut self.serializer)?
            .write_histogram(h, start, length, Some(tag))
            .map_err(|e| io::Error::other(format!("{}: {e}", self.path.display())))
    }

    /// Writes the buffered lines to the file.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}

/// One interval read back from a log.
#[derive(Debug, Clone)]
pub struct HlogInterval {
    /// Its tag (`None`: an untagged line).
    pub tag: Option<String>,
    /// Start, seconds since the epoch (BaseTime applied).
    pub start_unix_s: f64,
    /// Length, s.
    pub length_s: f64,
    /// The histogram, ns.
    pub histogram: Histogram<u64>,
    /// The histogram as the line held it (base64 of the serialized histogram): a merged log
    /// copies it instead of keeping every decoded histogram (≈ 200 kB each) in memory.
    pub encoded: String,
    /// Its line in the file, 1-based.
    pub line: usize,
}

/// A line of a log that could not be read (skipped).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HlogBadLine {
    /// 1-based line number.
    pub line: usize,
    /// What was wrong with it.
    pub reason: String,
}

/// Reads an interval log line by line, one interval at a time (decoded histograms are large:
/// a caller merging many keeps only what it needs). A corrupt line (a truncated last line after
/// a SIGKILL, a bad histogram) comes out as an [`HlogBadLine`] and reading goes on — the
/// crate's own iterator stops at the first bad line.
///
/// Absolute start times follow the reference readers (Java's `HistogramLogReader`, Python
/// `hdrh`): BaseTime + timestamp when a BaseTime header came first; without one, timestamps
/// more than a year before StartTime are taken as relative to StartTime, others as absolute.
pub struct HlogReader<'a> {
    /// What is left to read, and the number of the line it starts with (1-based).
    rest: Option<&'a [u8]>,
    line: usize,
    start_unix_s: Option<f64>,
    base_unix_s: Option<f64>,
    deserializer: Deserializer,
    buf: Vec<u8>,
}

impl std::fmt::Debug for HlogReader<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HlogReader")
            .field("start_unix_s", &self.start_unix_s)
            .field("base_unix_s", &self.base_unix_s)
            .finish_non_exhaustive()
    }
}

impl<'a> HlogReader<'a> {
    /// A reader of the log `bytes` (a whole file).
    pub fn new(bytes: &'a [u8]) -> Self {
        Self {
            rest: Some(bytes),
            line: 0,
            start_unix_s: None,
            base_unix_s: None,
            deserializer: Deserializer::new(),
            buf: Vec::new(),
        }
    }

    /// The last StartTime header read so far, seconds since the epoch.
    pub fn start_unix_s(&self) -> Option<f64> {
        self.start_unix_s
    }

    /// The last BaseTime header read so far, seconds since the epoch.
    pub fn base_unix_s(&self) -> Option<f64> {
        self.base_unix_s
    }

    fn interval(
        &mut self,
        line: usize,
        iv: &hdrhistogram::serialization::interval_log::IntervalLogHistogram<'_>,
    ) -> Result<HlogInterval, HlogBadLine> {
        const YEAR_S: f64 = 365.0 * 24.0 * 3600.0;
        let bad = |reason: String| HlogBadLine { line, reason };
        let encoded = iv.encoded_histogram();
        let bytes =
            base64_decode(encoded).map_err(|e| bad(format!("histogram is not base64: {e}")))?;
        let histogram: Histogram<u64> = self
            .deserializer
            .deserialize(&mut &bytes[..])
            .map_err(|e| bad(format!("histogram does not decode: {e}")))?;
        let ts = iv.start_timestamp().as_secs_f64();
        let base = match (self.base_unix_s, self.start_unix_s) {
            (Some(b), _) => b,
            (None, Some(s)) if ts < s - YEAR_S => s,
            _ => 0.0,
        };
        Ok(HlogInterval {
            tag: iv.tag().map(|t| t.as_str().to_string()),
            start_unix_s: base + ts,
            length_s: iv.duration().as_secs_f64(),
            histogram,
            encoded: encoded.to_string(),
            line,
        })
    }
}

impl Iterator for HlogReader<'_> {
    type Item = Result<HlogInterval, HlogBadLine>;

    fn next(&mut self) -> Option<Self::Item> {
        while let Some(rest) = self.rest {
            let raw = match rest.iter().position(|&b| b == b'\n') {
                Some(end) => {
                    self.rest = Some(&rest[end + 1..]);
                    &rest[..end]
                }
                None => {
                    self.rest = None;
                    rest
                }
            };
            self.line += 1;
            let line = self.line;
            if raw.iter().all(u8::is_ascii_whitespace) {
                continue;
            }
            let mut buf = std::mem::take(&mut self.buf);
            buf.clear();
            buf.extend_from_slice(raw);
            buf.push(b'\n');
            let item = match IntervalLogIterator::new(&buf).next() {
                None => None, // a comment or the legend
                Some(Err(_)) => Some(Err(HlogBadLine {
                    line,
                    reason: "not an interval, comment or header line".to_string(),
                })),
                Some(Ok(LogEntry::StartTime(t))) => {
                    self.start_unix_s = Some(t.as_secs_f64());
                    None
                }
                Some(Ok(LogEntry::BaseTime(t))) => {
                    self.base_unix_s = Some(t.as_secs_f64());
                    None
                }
                Some(Ok(LogEntry::Interval(iv))) => Some(self.interval(line, &iv)),
            };
            self.buf = buf;
            if item.is_some() {
                return item;
            }
        }
        None
    }
}

/// A log read whole with [`read_hlog`].
#[derive(Debug, Clone, Default)]
pub struct HlogContents {
    /// The last StartTime header, seconds since the epoch.
    pub start_unix_s: Option<f64>,
    /// The last BaseTime header, seconds since the epoch.
    pub base_unix_s: Option<f64>,
    /// Intervals in file order.
    pub intervals: Vec<HlogInterval>,
    /// Lines skipped, in file order.
    pub bad_lines: Vec<HlogBadLine>,
}

/// Reads a whole (small) log with [`HlogReader`], keeping every interval.
pub fn read_hlog(bytes: &[u8]) -> HlogContents {
    let mut reader = HlogReader::new(bytes);
    let mut out = HlogContents::default();
    for item in reader.by_ref() {
        match item {
            Ok(iv) => out.intervals.push(iv),
            Err(b) => out.bad_lines.push(b),
        }
    }
    out.start_unix_s = reader.start_unix_s();
    out.base_unix_s = reader.base_unix_s();
    out
}

/// Standard base64 (RFC 4648, `+/`, `=` padding) to bytes. The harness has no base64 crate of
/// its own (hdrhistogram's is private to it); 30 lines do not justify one more dependency.
fn base64_decode(s: &str) -> Result<Vec<u8>, String> {
    fn sextet(c: u8) -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        } as u32)
    }
    let s = s.trim_end().as_bytes();
    if !s.len().is_multiple_of(4) {
        return Err(format!(
            "length {} is not a multiple of 4 (truncated?)",
            s.len()
        ));
    }
    let mut out = Vec::with_capacity(s.len() / 4 * 3);
    for (k, chunk) in s.chunks(4).enumerate() {
        let last = k == s.len() / 4 - 1;
        let pad = chunk.iter().rev().take_while(|&&c| c == b'=').count();
        if pad > 2 || (pad > 0 && !last) {
            return Err(format!("misplaced padding in group {k}"));
        }
        let mut acc = 0u32;
        for &c in &chunk[..4 - pad] {
            acc = (acc << 6)
                | sextet(c).ok_or_else(|| format!("character {:?} in group {k}", c as char))?;
        }
        acc <<= 6 * pad as u32;
        let bytes = acc.to_be_bytes();
        out.extend_from_slice(&bytes[1..4 - pad]);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::{HISTOGRAM_MAX_NS, HISTOGRAM_SIGFIG};

    fn hist(values: impl IntoIterator<Item = u64>) -> Histogram<u64> {
        let mut h = Histogram::new_with_bounds(1, HISTOGRAM_MAX_NS, HISTOGRAM_SIGFIG).unwrap();
        for v in values {
            h.record(v).unwrap();
        }
        h
    }

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "momac_hlog_{name}_{}_{}",
            std::process::id(),
            unix_ns(SystemTime::now())
        ));
        fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn tags_follow_the_scheme_and_are_sanitized() {
        assert_eq!(hlog_tag("segment", HistogramKind::StageLatency), "segment");
        assert_eq!(
            hlog_tag("control", HistogramKind::LoopPeriod),
            "control.period"
        );
        assert_eq!(
            hlog_tag("bridge", HistogramKind::Named("ack_rtt")),
            "bridge.ack_rtt"
        );
        assert_eq!(
            hlog_tag("my cam", HistogramKind::Named("a,b/c")),
            "my_cam.a_b_c"
        );
        assert_eq!(sanitize_tag(""), "_");
        assert_eq!(sanitize_tag("ok-1.x_Y"), "ok-1.x_Y");
    }

    #[test]
    fn base64_decodes_what_hdrhistogram_encodes() {
        assert_eq!(base64_decode("").unwrap(), b"");
        assert_eq!(base64_decode("Zg==").unwrap(), b"f");
        assert_eq!(base64_decode("Zm8=").unwrap(), b"fo");
        assert_eq!(base64_decode("Zm9v").unwrap(), b"foo");
        assert_eq!(base64_decode("+/+/").unwrap(), [0xfb, 0xff, 0xbf]);
        assert!(base64_decode("Zm9").is_err());
        assert!(base64_decode("Zg==Zm9v").is_err());
        assert!(base64_decode("Zm9*").is_err());
    }

    /// A log written with known values reads back with the same tags, counts, quantiles and
    /// times (relative to BaseTime = wall clock at creation, truncated to the ms).
    #[test]
    fn a_written_log_reads_back_the_same() {
        let dir = temp_dir("roundtrip");
        let wall = UNIX_EPOCH + Duration::from_nanos(1_700_000_000_123_456_789);
        let mono0 = 5_000_000_000u64;
        let path = dir.join("t.hlog");
        let mut w = HlogWriter::create(&path, "test\nsecond line", wall, mono0).unwrap();
        assert_eq!(w.base_unix_s(), 1_700_000_000.123);
        let stage = hist((1..=1000).map(|i| i * 1_000)); // 1 µs .. 1 ms
        let period = hist((0..50).map(|i| 60_000_000 + i * 10_000)); // ≈ 60 ms
        let tag_s = hlog_tag("control", HistogramKind::StageLatency);
        let tag_p = hlog_tag("control", HistogramKind::LoopPeriod);
        // 1st period: [start, start + 1 s]; 2nd: the next second.
        w.write_interval(&tag_s, &stage, mono0, mono0 + 1_000_000_000)
            .unwrap();
        w.write_interval(&tag_p, &period, mono0, mono0 + 1_000_000_000)
            .unwrap();
        w.write_interval(&tag_s, &stage, mono0 + 1_000_000_000, mono0 + 2_000_000_000)
            .unwrap();
        w.flush().unwrap();
        drop(w);

        let bytes = fs::read(&path).unwrap();
        let text = String::from_utf8(bytes.clone()).unwrap();
        assert!(
            text.starts_with("#test\n#second line\n#[StartTime: 1700000000.123 "),
            "{text}"
        );
        assert!(text.contains("#[BaseTime: 1700000000.123 "), "{text}");

        // The crate's own iterator sees the same lines.
        let tags: Vec<_> = IntervalLogIterator::new(&bytes)
            .filter_map(|e| match e.unwrap() {
                LogEntry::Interval(iv) => Some(iv.tag().unwrap().as_str().to_string()),
                _ => None,
            })
            .collect();
        assert_eq!(tags, ["control", "control.period", "control"]);

        let log = read_hlog(&bytes);
        assert!(log.bad_lines.is_empty(), "{:?}", log.bad_lines);
        assert_eq!(log.base_unix_s, Some(1_700_000_000.123));
        assert_eq!(log.intervals.len(), 3);
        for (iv, want) in log.intervals.iter().zip([&stage, &period, &stage]) {
            assert_eq!(iv.histogram.len(), want.len());
            for q in [0.5, 0.99, 0.999, 1.0] {
                assert_eq!(
                    iv.histogram.value_at_quantile(q),
                    want.value_at_quantile(q),
                    "q {q}"
                );
            }
            assert_eq!(iv.histogram.max(), want.max());
        }
        // BaseTime was truncated by 456 789 ns, so the first interval starts that much after it.
        let t0 = log.intervals[0].start_unix_s;
        assert!((t0 - 1_700_000_000.123).abs() < 1.5e-3, "{t0}");
        assert!((log.intervals[2].start_unix_s - t0 - 1.0).abs() < 1.5e-3);
        assert!((log.intervals[0].length_s - 1.0).abs() < 1e-3);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_truncated_or_corrupt_line_is_skipped_and_named() {
        let dir = temp_dir("corrupt");
        let path = dir.join("t.hlog");
        let mut w = HlogWriter::create(&path, "c", SystemTime::now(), 0).unwrap();
        let h = hist([1_000, 2_000, 3_000]);
        for k in 0..3u64 {
            w.write_interval("a", &h, k * 1_000_000_000, (k + 1) * 1_000_000_000)
                .unwrap();
        }
        w.flush().unwrap();
        drop(w);
        let text = fs::read_to_string(&path).unwrap();
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        let first = lines.iter().position(|l| l.starts_with("Tag=")).unwrap();
        let payload_at = |l: &str| l.rfind(',').unwrap() + 1;
        // Line `first`: a character that is not base64. Line `first + 1`: kept. Then a line
        // that is no log line at all. Last: the interval cut in its histogram, at a multiple
        // of 4 base64 characters and without its newline (a SIGKILL mid-write).
        let p = payload_at(&lines[first]);
        lines[first].replace_range(p + 8..p + 9, "!");
        let last = lines.len() - 1;
        let p = payload_at(&lines[last]);
        let keep = (lines[last].len() - p) / 2 / 4 * 4;
        lines[last].truncate(p + keep);
        lines.insert(last, "garbage, not a line".to_string());
        let text = lines.join("\n");
        let log = read_hlog(text.as_bytes());
        assert_eq!(log.intervals.len(), 1, "{:?}", log.bad_lines);
        assert_eq!(log.intervals[0].histogram.len(), 3);
        assert_eq!(log.intervals[0].line, first + 2);
        let bad: Vec<usize> = log.bad_lines.iter().map(|b| b.line).collect();
        assert_eq!(
            bad,
            [first + 1, first + 3, first + 4],
            "{:?}",
            log.bad_lines
        );
        assert!(
            log.bad_lines[0].reason.contains("base64"),
            "{:?}",
            log.bad_lines
        );
        assert!(
            log.bad_lines[2].reason.contains("decode"),
            "{:?}",
            log.bad_lines
        );
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn for_process_creates_the_folder_and_never_overwrites() {
        let dir = temp_dir("session");
        let a = HlogWriter::for_process(&dir, "seg ment", 42, 0).unwrap();
        let b = HlogWriter::for_process(&dir, "seg ment", 42, 0).unwrap();
        assert_eq!(a.path(), dir.join("hlog/seg_ment.42.hlog"));
        assert_eq!(b.path(), dir.join("hlog/seg_ment.42.1.hlog"));
        let text = fs::read_to_string(a.path()).unwrap();
        assert!(text.contains("seg_ment.period = loop period"), "{text}");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn write_interval_unix_places_intervals_after_base_time() {
        let dir = temp_dir("unix");
        let path = dir.join("m.hlog");
        let wall = UNIX_EPOCH + Duration::from_secs(1_700_000_000);
        let mut w = HlogWriter::create(&path, "merged", wall, 0).unwrap();
        let h = hist([5]);
        w.write_interval_unix("x", &h, 1_700_000_012.5, 1.0)
            .unwrap();
        w.write_interval_unix("x", &h, 1_600_000_000.0, 1.0)
            .unwrap(); // before BaseTime
        w.flush().unwrap();
        let log = read_hlog(&fs::read(&path).unwrap());
        let starts: Vec<f64> = log.intervals.iter().map(|i| i.start_unix_s).collect();
        assert_eq!(starts, [1_700_000_012.5, 1_700_000_000.0]);
        fs::remove_dir_all(&dir).unwrap();
    }

    /// Copying an interval's encoded histogram into another log (how launch merges) keeps the
    /// histogram and moves the interval onto the new log's time base.
    #[test]
    fn an_encoded_interval_copies_onto_another_time_base() {
        let dir = temp_dir("copy");
        let h = hist((1..=500).map(|i| i * 7_919));
        let mut a = HlogWriter::create(
            &dir.join("a.hlog"),
            "a",
            UNIX_EPOCH + Duration::from_secs(1_700_000_100),
            1_000,
        )
        .unwrap();
        a.write_interval("seg", &h, 1_000 + 2_500_000_000, 1_000 + 3_500_000_000)
            .unwrap();
        a.flush().unwrap();
        let src = read_hlog(&fs::read(a.path()).unwrap());
        let iv = &src.intervals[0];
        assert_eq!(iv.start_unix_s, 1_700_000_102.5);
        let mut m = HlogWriter::create(
            &dir.join("m.hlog"),
            "merged",
            UNIX_EPOCH + Duration::from_secs(1_700_000_000),
            0,
        )
        .unwrap();
        m.write_encoded_unix(
            "seg",
            iv.start_unix_s,
            iv.length_s,
            iv.histogram.max(),
            &iv.encoded,
        )
        .unwrap();
        assert!(
            m.write_encoded_unix("seg", 0.0, 1.0, 1, "no base64!")
                .is_err()
        );
        m.flush().unwrap();
        let text = fs::read_to_string(m.path()).unwrap();
        assert!(text.contains("\nTag=seg,102.500,1.000,"), "{text}");
        let out = read_hlog(text.as_bytes());
        assert!(out.bad_lines.is_empty());
        let back = &out.intervals[0];
        assert_eq!(back.start_unix_s, 1_700_000_102.5);
        assert_eq!(back.histogram, h);
        fs::remove_dir_all(&dir).unwrap();
    }

    /// Unique iceoryx2 prefix and root for a test that starts a real [`crate::Process`].
    fn domain(tag: &str) -> (String, PathBuf) {
        let prefix = format!("mhl_{tag}_{}_", std::process::id());
        (prefix, temp_dir(&format!("iox_{tag}")))
    }

    /// The process writes one line per non-empty histogram per stats period and the partial
    /// last interval on shutdown: the counts in the log add up to everything recorded, under
    /// the scheme's tags, on the session's time base.
    #[test]
    fn a_process_logs_every_recorded_value_to_its_session() {
        use crate::{ExitReason, Process, ProcessOptions, Wake, remove_prefix_files};
        let (prefix, root) = domain("proc");
        let session = temp_dir("proc_session");
        let before_s = unix_ns(SystemTime::now()) as f64 / 1e9;
        let opts = ProcessOptions::new("hlog-proc")
            .prefix(&prefix)
            .root(&root)
            .session(&session)
            .stats_period(Duration::from_millis(30));
        let process = Process::start(opts).unwrap();
        let stats = process.stats().clone();
        let rtt = stats.histogram("ack rtt");
        let mut lp = process.event_loop();
        let tick = lp.every(Duration::from_millis(5));
        let end = lp.after(Duration::from_millis(200));
        let mut recorded = 0u64;
        let exit = lp
            .run(|ctx, wake| {
                match wake {
                    Wake::Timer(t) if t == tick => {
                        ctx.stats().loop_tick(ctx.now_ns());
                        recorded += 1;
                        ctx.stats().record_stage_latency_ns(recorded * 1_000);
                        rtt.record(2_000_000);
                    }
                    Wake::Timer(t) if t == end => ctx.stop(),
                    _ => {}
                }
                Ok(())
            })
            .unwrap();
        assert_eq!(exit, ExitReason::Stopped);
        drop(lp);
        // Recorded after the last period: only shutdown's final interval has these.
        stats.record_stage_latency_ns(7);
        recorded += 1;
        let path = session
            .join(HLOG_DIR)
            .join(format!("hlog-proc.{}.hlog", process.pid()));
        assert_eq!(stats.counters().errors, 0);
        process.shutdown();
        let log = read_hlog(&fs::read(&path).unwrap());
        assert!(log.bad_lines.is_empty(), "{:?}", log.bad_lines);
        let count = |tag: &str| -> u64 {
            log.intervals
                .iter()
                .filter(|i| i.tag.as_deref() == Some(tag))
                .map(|i| i.histogram.len())
                .sum()
        };
        assert_eq!(count("hlog-proc"), recorded);
        assert_eq!(count("hlog-proc.period"), recorded - 2); // the 1st tick sets the reference
        assert_eq!(count("hlog-proc.ack_rtt"), recorded - 1);
        let stage: Vec<&HlogInterval> = log
            .intervals
            .iter()
            .filter(|i| i.tag.as_deref() == Some("hlog-proc"))
            .collect();
        // ≈ 6 periods in 200 ms; a starved machine coalesces missed periods, so ask for 2.
        assert!(
            stage.len() >= 2,
            "{} stage intervals in 200 ms at 30 ms",
            stage.len()
        );
        assert_eq!(
            stage.last().unwrap().histogram.min(),
            7,
            "the value recorded after the last period"
        );
        // On the wall clock of the run, in order, each ≈ one period long (the last is partial).
        let after_s = unix_ns(SystemTime::now()) as f64 / 1e9;
        for w in stage.windows(2) {
            assert!(w[1].start_unix_s >= w[0].start_unix_s);
            assert!((w[1].start_unix_s - w[0].start_unix_s - w[0].length_s).abs() < 2e-3);
        }
        for i in &log.intervals {
            assert!(
                i.start_unix_s >= before_s - 2e-3 && i.start_unix_s <= after_s,
                "{i:?}"
            );
            assert!(i.length_s <= after_s - before_s + 2e-3, "{i:?}");
        }
        remove_prefix_files(&prefix);
        fs::remove_dir_all(&root).ok();
        fs::remove_dir_all(&session).unwrap();
    }

    /// A session folder that cannot be created costs the interval log, not the process.
    #[test]
    fn a_process_without_a_writable_session_runs_and_counts_an_error() {
        use crate::{Process, ProcessOptions, remove_prefix_files};
        let (prefix, root) = domain("nosession");
        let blocker = temp_dir("blocker").join("a-file");
        fs::write(&blocker, b"not a folder").unwrap();
        let opts = ProcessOptions::new("hlog-nosess")
            .prefix(&prefix)
            .root(&root)
            .session(&blocker);
        let process = Process::start(opts).unwrap();
        assert_eq!(process.stats().counters().errors, 1);
        process.stats().record_stage_latency_ns(5);
        process.shutdown();
        remove_prefix_files(&prefix);
        fs::remove_dir_all(&root).ok();
        fs::remove_dir_all(blocker.parent().unwrap()).unwrap();
    }
}
