//! The live status of a run: one row per process (state, pid, uptime, restarts, message rate,
//! p50/p99 of its stage latency and loop period, CPU %), redrawn in place when stdout is a
//! terminal and printed as plain `status:` lines when it is not (a log file, a pipe, a test).
//!
//! The supervisor keeps the latest `ProcessStats` of each process and computes the rates; this
//! module only renders. [`render_table`] and [`render_line`] are pure so that the layout is
//! unit-tested; [`Console`] owns the terminal: it draws the block, and its
//! [`log_writer`](Console::log_writer) lets `tracing` events (start, exit, restart) scroll
//! *above* the block instead of being overwritten by the next redraw.
//!
//! ```
//! use std::path::PathBuf;
//! use std::time::Duration;
//! use momac_launch::status::{Header, Row, render_line};
//!
//! let header = Header {
//!     run_name: "demo".into(),
//!     elapsed: Duration::from_millis(12_300),
//!     duration: None,
//!     session_dir: PathBuf::from("runs/demo"),
//! };
//! let row = Row { name: "bridge".into(), state: "up".into(), pid: Some(1234), ..Row::default() };
//! let text = render_line(&header, &[row]);
//! assert!(text.lines().any(|l| l.starts_with("status: bridge up pid 1234 ")));
//! ```

use std::fmt::Write as _;
use std::io::{self, IsTerminal, Write};
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

pub use momac_types::display::ABSENT;
use momac_types::display::{ms_3sig_or_absent, secs_1dp};

/// One process's line of the status.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Row {
    /// Process name from the launch file.
    pub name: String,
    /// Supervisor state: "starting", "up", "backoff 400 ms", "gave up", "stopped", "exited 0"…
    pub state: String,
    /// OS process id while a child exists.
    pub pid: Option<u32>,
    /// Time since the current instance started.
    pub uptime: Option<Duration>,
    /// Restarts so far in this run.
    pub restarts: u32,
    /// Messages received plus published per second over the last stats interval.
    pub msgs_per_s: Option<f64>,
    /// Median stage latency (input trace stamp → output) over the last interval, ns.
    pub stage_p50_ns: Option<u64>,
    /// 99th percentile stage latency over the last interval, ns.
    pub stage_p99_ns: Option<u64>,
    /// Median loop period over the last interval, ns.
    pub loop_p50_ns: Option<u64>,
    /// 99th percentile loop period over the last interval, ns.
    pub loop_p99_ns: Option<u64>,
    /// CPU use over the last interval, % of one core (above 100 with several threads).
    pub cpu_percent: Option<f64>,
    /// Core the process is pinned to.
    pub core: Option<usize>,
}

/// The run the rows belong to, shown above the table.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Header {
    /// Run name (launch file or `--name`).
    pub run_name: String,
    /// Time since launch started the run.
    pub elapsed: Duration,
    /// Planned length of the run; `None` runs until stopped.
    pub duration: Option<Duration>,
    /// Session folder (logs, histograms, recording).
    pub session_dir: PathBuf,
}

/// Gap between table columns.
const GAP: &str = "  ";

/// How a column's cells are aligned: text left, numbers right (so digits line up).
#[derive(Clone, Copy, PartialEq)]
enum Align {
    Left,
    Right,
}

/// The table's columns: (group label, title, alignment). The group label (with its unit) is
/// printed once above the columns sharing it, which keeps the table near 100 columns wide
/// instead of repeating "stage p50 ms" style titles.
const COLUMNS: [(&str, &str, Align); 12] = [
    ("", "process", Align::Left),
    ("", "state", Align::Left),
    ("", "pid", Align::Right),
    ("", "uptime s", Align::Right),
    ("", "restarts", Align::Right),
    ("", "msg/s", Align::Right),
    ("stage ms", "p50", Align::Right),
    ("stage ms", "p99", Align::Right),
    ("loop ms", "p50", Align::Right),
    ("loop ms", "p99", Align::Right),
    ("", "cpu %", Align::Right),
    ("", "core", Align::Right),
];

/// The status as a table: a run line, then a group header, a column header and one line per
/// process, all table lines the same width (cells padded to the widest of their column).
/// Units are in the headers; absent and non-finite figures are [`ABSENT`].
pub fn render_table(header: &Header, rows: &[Row]) -> String {
    let cells: Vec<[String; 12]> = rows.iter().map(table_cells).collect();
    let mut widths = COLUMNS.map(|(_, title, _)| width(title));
    for row in &cells {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(width(cell));
        }
    }
    // A group label wider than its columns widens the last of them.
    for (start, end, label) in groups() {
        let span: usize = widths[start..end].iter().sum::<usize>() + GAP.len() * (end - start - 1);
        if width(label) > span {
            widths[end - 1] += width(label) - span;
        }
    }

    let mut out = String::new();
    let _ = writeln!(out, "{}", run_line(header));

    // Group header: each label centred over its span, blanks elsewhere.
    let mut line = String::new();
    let mut col = 0;
    for (start, end, label) in groups() {
        while col < start {
            push_cell(&mut line, col, "", widths[col], Align::Left);
            col += 1;
        }
        let span: usize = widths[start..end].iter().sum::<usize>() + GAP.len() * (end - start - 1);
        let left = (span - width(label)) / 2;
        let centred = format!("{}{label}", " ".repeat(left));
        push_cell(&mut line, start, &centred, span, Align::Left);
        col = end;
    }
    while col < COLUMNS.len() {
        push_cell(&mut line, col, "", widths[col], Align::Left);
        col += 1;
    }
    let _ = writeln!(out, "{line}");

    let mut line = String::new();
    for (i, (_, title, align)) in COLUMNS.iter().enumerate() {
        push_cell(&mut line, i, title, widths[i], *align);
    }
    let _ = writeln!(out, "{line}");

    for row in &cells {
        let mut line = String::new();
        for (i, cell) in row.iter().enumerate() {
            push_cell(&mut line, i, cell, widths[i], COLUMNS[i].2);
        }
        let _ = writeln!(out, "{line}");
    }
    out
}

/// The status as plain lines, for a stdout that is not a terminal (log file, pipe, test
/// harness): a `status: run …` line, then one `status: <name> …` line per process. Every field
/// is always present (absent ones as [`ABSENT`]) so that a reader or a `grep` finds them at
/// stable keywords. No wall-clock timestamp: the elapsed time of the run is on the run line,
/// and whatever captures the output can stamp lines itself.
///
/// `status: bridge up pid 1234 up 12.3 s restarts 0 52.0 msg/s stage p50/p99 0.210/0.800 ms
/// loop 20.0/20.4 ms cpu 1.4 % core 0`
pub fn render_line(header: &Header, rows: &[Row]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "status: run {} elapsed {}",
        clean(&header.run_name),
        elapsed_text(header)
    );
    for r in rows {
        let [
            name,
            state,
            pid,
            up,
            restarts,
            rate,
            sp50,
            sp99,
            lp50,
            lp99,
            cpu,
            core,
        ] = table_cells(r);
        let _ = writeln!(
            out,
            "status: {name} {state} pid {pid} up {up} s restarts {restarts} {rate} msg/s stage p50/p99 {sp50}/{sp99} ms loop {lp50}/{lp99} ms cpu {cpu} % core {core}",
        );
    }
    out
}

/// Column groups as (first column, one past the last, label), from [`COLUMNS`].
fn groups() -> Vec<(usize, usize, &'static str)> {
    let mut out: Vec<(usize, usize, &'static str)> = Vec::new();
    for (i, (group, _, _)) in COLUMNS.iter().enumerate() {
        if group.is_empty() {
            continue;
        }
        match out.last_mut() {
            Some(last) if last.2 == *group && last.1 == i => last.1 = i + 1,
            _ => out.push((i, i + 1, group)),
        }
    }
    out
}

/// The run line above the table.
fn run_line(header: &Header) -> String {
    format!(
        "run {}  elapsed {}  session {}",
        clean(&header.run_name),
        elapsed_text(header),
        clean(&header.session_dir.display().to_string())
    )
}

/// "12.3 s of 60.0 s", or "12.3 s (until stopped)".
fn elapsed_text(header: &Header) -> String {
    match header.duration {
        Some(d) => format!("{} s of {} s", secs_1dp(header.elapsed), secs_1dp(d)),
        None => format!("{} s (until stopped)", secs_1dp(header.elapsed)),
    }
}

/// The twelve cells of a row, in [`COLUMNS`] order.
fn table_cells(r: &Row) -> [String; 12] {
    [
        clean(&r.name),
        clean(&r.state),
        opt(r.pid),
        r.uptime.map_or_else(|| ABSENT.to_string(), secs_1dp),
        r.restarts.to_string(),
        r.msgs_per_s.map_or_else(|| ABSENT.to_string(), rate),
        ms_3sig_or_absent(r.stage_p50_ns),
        ms_3sig_or_absent(r.stage_p99_ns),
        ms_3sig_or_absent(r.loop_p50_ns),
        ms_3sig_or_absent(r.loop_p99_ns),
        r.cpu_percent.map_or_else(|| ABSENT.to_string(), percent),
        opt(r.core),
    ]
}

/// Appends one padded cell (with the gap before it unless it is the first column).
fn push_cell(line: &mut String, col: usize, text: &str, w: usize, align: Align) {
    if col > 0 {
        line.push_str(GAP);
    }
    let pad = " ".repeat(w.saturating_sub(width(text)));
    match align {
        Align::Left => {
            line.push_str(text);
            line.push_str(&pad);
        }
        Align::Right => {
            line.push_str(&pad);
            line.push_str(text);
        }
    }
}

/// Display width, counted in chars: every char this module emits ("—", "µ", ASCII) is one
/// terminal column; names with wide (CJK) characters would misalign, which launch files do
/// not have.
fn width(s: &str) -> usize {
    s.chars().count()
}

/// Control characters (a newline or an escape in a state or a name) replaced by `?`: they
/// would break the line count the in-place redraw relies on, or drive the terminal.
fn clean(s: &str) -> String {
    s.chars()
        .map(|c| if c.is_control() { '?' } else { c })
        .collect()
}

fn opt<T: ToString>(v: Option<T>) -> String {
    v.map_or_else(|| ABSENT.to_string(), |v| v.to_string())
}

/// A message rate: one decimal below 100 msg/s, whole numbers above.
fn rate(v: f64) -> String {
    real(v, if v.abs() >= 99.95 { 0 } else { 1 })
}

/// CPU %, one decimal.
fn percent(v: f64) -> String {
    real(v, 1)
}

/// A float with `decimals`, or [`ABSENT`] when not finite (`NaN` never reaches the screen);
/// beyond 1e9 in exponent form so a runaway value cannot print hundreds of digits; `-0.0`
/// as `0.0`.
fn real(v: f64, decimals: usize) -> String {
    if !v.is_finite() {
        return ABSENT.into();
    }
    if v.abs() >= 1e9 {
        return format!("{v:.2e}");
    }
    let s = format!("{v:.decimals$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => s,
    }
}

/// Terminal rows a block occupies on a terminal `columns` wide: a line longer than the
/// terminal wraps onto several rows, and the in-place redraw must move the cursor up over all
/// of them (or it leaves the top of the old block behind). `None`: width unknown, no wrap
/// assumed.
pub fn physical_rows(block: &str, columns: Option<usize>) -> usize {
    block
        .lines()
        .map(|line| match columns {
            Some(c) if c > 0 => width(line).div_ceil(c).max(1),
            _ => 1,
        })
        .sum()
}

/// The width of the terminal on stdout, in columns (`None` when it cannot be read).
fn stdout_columns() -> Option<usize> {
    let mut ws = libc::winsize {
        ws_row: 0,
        ws_col: 0,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    // SAFETY: TIOCGWINSZ writes one `winsize` through the pointer, which points at a live,
    // properly aligned local; on a descriptor that is not a terminal it fails and writes
    // nothing.
    let rc = unsafe { libc::ioctl(libc::STDOUT_FILENO, libc::TIOCGWINSZ, &mut ws) };
    (rc == 0 && ws.ws_col > 0).then_some(usize::from(ws.ws_col))
}

/// Where the block goes and how wide it is.
enum Columns {
    /// Ask the terminal on stdout at every draw (it can be resized).
    Stdout,
    /// Fixed (an injected sink), `None` meaning no wrapping.
    Fixed(Option<usize>),
}

/// The terminal state shared by [`Console`] and every [`LogWriter`]: one lock, so a log line
/// and a redraw never interleave.
struct State {
    /// Where the status goes (stdout).
    out: Box<dyn Write + Send>,
    /// Where log lines go (stderr); `None`: into `out` as well (an injected sink).
    log: Option<Box<dyn Write + Send>>,
    /// Status drawn in place (stdout is a terminal), else printed as lines.
    in_place: bool,
    /// Log lines land on the same terminal as the block (stdout and stderr both terminals),
    /// so the block must be erased before each one.
    logs_share_terminal: bool,
    /// Log lines may carry ANSI colours (stderr is a terminal).
    log_ansi: bool,
    columns: Columns,
    /// Terminal rows of the block currently on screen; 0 when none is.
    drawn_rows: usize,
    /// The last block drawn, kept to redraw it after a log line erased it.
    last_block: Option<String>,
    /// The last block was erased by a log line and awaits a redraw.
    stale: bool,
    /// Writing the status failed (stdout closed): stop trying. The supervisor keeps
    /// supervising; the status is advisory.
    broken: bool,
}

/// Moves the cursor to the start of the line `rows` above and clears to the end of the
/// screen. CR + CUU + ED are understood by every terminal launch will meet (VT100 subset).
fn erase_sequence(rows: usize) -> String {
    if rows == 0 {
        "\r\x1b[J".into()
    } else {
        format!("\r\x1b[{rows}A\x1b[J")
    }
}

impl State {
    fn columns(&self) -> Option<usize> {
        match self.columns {
            Columns::Stdout => stdout_columns(),
            Columns::Fixed(c) => c,
        }
    }

    /// Writes `text` to the status output and flushes; a failure disables the status.
    fn emit(&mut self, text: &str) {
        if self.broken {
            return;
        }
        if self
            .out
            .write_all(text.as_bytes())
            .and_then(|()| self.out.flush())
            .is_err()
        {
            self.broken = true;
        }
    }

    /// Replaces the block on screen (if any) by `block`, in one write so the terminal never
    /// shows a half-erased state.
    fn draw(&mut self, block: String) {
        let mut text = if self.drawn_rows > 0 {
            erase_sequence(self.drawn_rows)
        } else {
            String::new()
        };
        text.push_str(&block);
        self.emit(&text);
        self.drawn_rows = if self.broken {
            0
        } else {
            physical_rows(&block, self.columns())
        };
        self.last_block = Some(block);
        self.stale = false;
    }

    /// Before a log line: takes the block off the screen so the line scrolls above where the
    /// block will be redrawn.
    fn erase_for_log(&mut self) {
        if self.in_place && self.logs_share_terminal && self.drawn_rows > 0 {
            let seq = erase_sequence(self.drawn_rows);
            self.emit(&seq);
            self.drawn_rows = 0;
            self.stale = true;
        }
    }

    fn log_out(&mut self) -> &mut (dyn Write + Send) {
        match self.log.as_mut() {
            Some(log) => log.as_mut(),
            None => self.out.as_mut(),
        }
    }
}

/// Locks the state; a panic elsewhere while it was held does not silence the console.
fn lock(shared: &Mutex<State>) -> MutexGuard<'_, State> {
    shared
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Owns launch's terminal output: the status block on stdout and, through
/// [`log_writer`](Console::log_writer), the log lines on stderr.
///
/// On a terminal the block is redrawn in place by moving the cursor up over the previous one
/// (`physical_rows`, so wrapped lines count) and clearing to the end of the screen; a log line
/// first erases the block, so it scrolls above, and the next [`show`](Console::show) or
/// [`redraw`](Console::redraw) puts the block back. Not on a terminal, `show` prints
/// [`render_line`] lines and logs go straight through. Write errors on the status (a closed
/// stdout) are deliberately swallowed: the supervisor must keep supervising the robot.
pub struct Console {
    shared: Arc<Mutex<State>>,
}

impl Console {
    /// Status on stdout, logs on stderr; in place when stdout is a terminal, with erasing
    /// before log lines when stderr is one too (the same terminal, in practice).
    pub fn new() -> Self {
        let stdout_tty = io::stdout().is_terminal();
        let stderr_tty = io::stderr().is_terminal();
        Self::from_state(State {
            out: Box::new(io::stdout()),
            log: Some(Box::new(io::stderr())),
            in_place: stdout_tty,
            logs_share_terminal: stdout_tty && stderr_tty,
            log_ansi: stderr_tty,
            columns: Columns::Stdout,
            drawn_rows: 0,
            last_block: None,
            stale: false,
            broken: false,
        })
    }

    /// Status and logs both into `sink`, behaving as a terminal when `tty` (in place, erase
    /// before log lines, ANSI logs) — for tests, and for a caller that owns another output.
    /// The width is unknown (no wrapping) unless [`with_columns`](Console::with_columns) sets it.
    pub fn with_sink(tty: bool, sink: Box<dyn Write + Send>) -> Self {
        Self::from_state(State {
            out: sink,
            log: None,
            in_place: tty,
            logs_share_terminal: tty,
            log_ansi: tty,
            columns: Columns::Fixed(None),
            drawn_rows: 0,
            last_block: None,
            stale: false,
            broken: false,
        })
    }

    /// Fixes the terminal width used to count wrapped rows (an injected sink has none).
    pub fn with_columns(self, columns: usize) -> Self {
        lock(&self.shared).columns = Columns::Fixed(Some(columns));
        self
    }

    fn from_state(state: State) -> Self {
        Self {
            shared: Arc::new(Mutex::new(state)),
        }
    }

    /// Whether the status is drawn in place (stdout is a terminal).
    pub fn is_tty(&self) -> bool {
        lock(&self.shared).in_place
    }

    /// Whether log lines may carry ANSI colours (stderr is a terminal).
    pub fn log_ansi(&self) -> bool {
        lock(&self.shared).log_ansi
    }

    /// Shows the current status: redraws the block in place on a terminal, prints
    /// [`render_line`] lines otherwise.
    pub fn show(&self, header: &Header, rows: &[Row]) {
        let mut state = lock(&self.shared);
        if state.in_place {
            state.draw(render_table(header, rows));
        } else {
            state.emit(&render_line(header, rows));
        }
    }

    /// Puts the last block back if a log line erased it (no-op otherwise): lets launch restore
    /// the block right after a burst of events instead of waiting for the next `show`.
    pub fn redraw(&self) {
        let mut state = lock(&self.shared);
        if state.in_place
            && state.stale
            && let Some(block) = state.last_block.take()
        {
            state.draw(block);
        }
    }

    /// Ends the live display: the last block stays on screen (redrawn if a log line had erased
    /// it) with the cursor below it, and later log lines no longer erase it. Idempotent.
    pub fn finish(&self) {
        let mut state = lock(&self.shared);
        if state.in_place
            && state.stale
            && let Some(block) = state.last_block.take()
        {
            state.draw(block);
        }
        state.drawn_rows = 0;
        state.last_block = None;
        state.stale = false;
    }

    /// From now on the status goes to `out` as plain lines and log lines go nowhere through
    /// the console (launch's session log has them): for a run one of whose processes has the
    /// terminal, which launch must not draw over.
    pub fn divert(&self, out: Box<dyn Write + Send>) {
        let mut state = lock(&self.shared);
        state.out = out;
        state.log = Some(Box::new(io::sink()));
        state.in_place = false;
        state.logs_share_terminal = false;
        state.drawn_rows = 0;
        state.last_block = None;
        state.stale = false;
        state.broken = false;
    }

    /// The `tracing` writer for launch's own logs: cheap to clone (one `Arc`), erases the block
    /// before a log line when both share the terminal.
    pub fn log_writer(&self) -> LogWriter {
        LogWriter {
            shared: Arc::clone(&self.shared),
        }
    }
}

impl Default for Console {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for Console {
    /// An error return or a panic in launch still leaves the last status readable.
    fn drop(&mut self) {
        self.finish();
    }
}

/// `tracing_subscriber::fmt::MakeWriter` for [`Console`]: see [`Console::log_writer`].
#[derive(Clone)]
pub struct LogWriter {
    shared: Arc<Mutex<State>>,
}

/// One log event's writer: holds the console lock for the event, so the erase, the line and
/// any redraw are never interleaved.
pub struct LogLine<'a> {
    state: MutexGuard<'a, State>,
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for LogWriter {
    type Writer = LogLine<'a>;

    fn make_writer(&'a self) -> Self::Writer {
        LogLine {
            state: lock(&self.shared),
        }
    }
}

impl Write for LogLine<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if !buf.is_empty() {
            self.state.erase_for_log();
        }
        self.state.log_out().write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.state.log_out().flush()
    }
}

/// Logging for launch: `tracing` through `console`'s [`LogWriter`] (so lines scroll above the
/// status block), filtered by `RUST_LOG` (default `info`), ANSI colours only when stderr is a
/// terminal — as `momac_harness::init_logging` does for the processes. Calling it twice is
/// harmless (the first subscriber stays).
pub fn init_logging(console: &Console) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(console.log_writer())
        .with_ansi(console.log_ansi())
        .try_init();
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An in-memory terminal: everything written, in order.
    #[derive(Clone, Default)]
    struct Sink(Arc<Mutex<Vec<u8>>>);

    impl Write for Sink {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    impl Sink {
        /// Everything written since the last call.
        fn take(&self) -> String {
            String::from_utf8(std::mem::take(&mut *self.0.lock().unwrap())).unwrap()
        }
    }

    fn header() -> Header {
        Header {
            run_name: "demo".into(),
            elapsed: Duration::from_millis(12_345),
            duration: Some(Duration::from_secs(60)),
            session_dir: PathBuf::from("/tmp/runs/demo-1"),
        }
    }

    fn full_row() -> Row {
        Row {
            name: "bridge".into(),
            state: "up".into(),
            pid: Some(1234),
            uptime: Some(Duration::from_millis(12_300)),
            restarts: 3,
            msgs_per_s: Some(52.0),
            stage_p50_ns: Some(210_000),
            stage_p99_ns: Some(800_000),
            loop_p50_ns: Some(20_000_000),
            loop_p99_ns: Some(20_400_000),
            cpu_percent: Some(1.44),
            core: Some(1),
        }
    }

    fn empty_row(name: &str, state: &str) -> Row {
        Row {
            name: name.into(),
            state: state.into(),
            ..Row::default()
        }
    }

    /// The table lines (without the run line).
    fn table_lines(text: &str) -> Vec<&str> {
        text.lines().skip(1).collect()
    }

    fn assert_aligned(text: &str) {
        let lines = table_lines(text);
        let w = width(lines[0]);
        for l in &lines {
            assert_eq!(width(l), w, "ragged table line {l:?} in\n{text}");
        }
        // Right-aligned columns end where their title ends: check "pid" and "core".
        let titles = lines[1];
        let pid_end = width(&titles[..titles.find("pid").unwrap()]) + 3;
        for end_col in [pid_end, w] {
            for l in &lines[2..] {
                let chars: Vec<char> = l.chars().collect();
                assert!(
                    chars[end_col - 1] != ' ' && chars.get(end_col).is_none_or(|&c| c == ' '),
                    "cell does not end at column {end_col} in {l:?}"
                );
            }
        }
    }

    #[test]
    fn the_table_shows_every_field_with_units() {
        let text = render_table(&header(), &[full_row()]);
        let run = text.lines().next().unwrap();
        assert!(run.contains("demo"), "{run}");
        assert!(run.contains("12.3 s of 60.0 s"), "{run}");
        assert!(run.contains("/tmp/runs/demo-1"), "{run}");
        let heads = format!(
            "{}\n{}",
            text.lines().nth(1).unwrap(),
            text.lines().nth(2).unwrap()
        );
        for unit in [
            "stage ms", "loop ms", "cpu %", "msg/s", "uptime s", "p50", "p99",
        ] {
            assert!(heads.contains(unit), "{unit} missing from\n{heads}");
        }
        let row = text.lines().nth(3).unwrap();
        let cells: Vec<&str> = row.split_whitespace().collect();
        assert_eq!(
            cells,
            [
                "bridge", "up", "1234", "12.3", "3", "52.0", "0.210", "0.800", "20.0", "20.4",
                "1.4", "1"
            ],
            "{text}"
        );
        assert_eq!(text.lines().count(), 4);
        assert!(text.ends_with('\n'));
    }

    #[test]
    fn columns_are_aligned_whatever_the_cell_widths() {
        let mut long = full_row();
        long.name = "triangulate".into();
        long.state = "backoff 400 ms".into();
        long.pid = Some(4_194_304);
        long.restarts = 12;
        long.msgs_per_s = Some(12_345.0);
        let rows = [
            full_row(),
            long,
            empty_row("sim", "starting"),
            empty_row("x", "gave up"),
        ];
        let text = render_table(&header(), &rows);
        assert_aligned(&text);
        assert_eq!(table_lines(&text).len(), 2 + rows.len());
    }

    #[test]
    fn absent_figures_are_dashes_not_zeros() {
        let rows = [empty_row("capture", "backoff 400 ms")];
        let text = render_table(&header(), &rows);
        let row = text.lines().nth(3).unwrap();
        // pid, uptime, msg/s, four latencies, cpu, core.
        assert_eq!(row.matches(ABSENT).count(), 9, "{row}");
        assert!(row.contains("backoff 400 ms"));
        assert_aligned(&text);

        let line = render_line(&header(), &rows);
        let line = line.lines().nth(1).unwrap();
        assert_eq!(line.matches(ABSENT).count(), 9, "{line}");
        assert_eq!(
            line,
            "status: capture backoff 400 ms pid — up — s restarts 0 — msg/s stage p50/p99 —/— ms loop —/— ms cpu — % core —"
        );
    }

    #[test]
    fn huge_and_zero_values_render_finitely_and_aligned() {
        let huge = Row {
            name: "h".into(),
            state: "up".into(),
            pid: Some(u32::MAX),
            uptime: Some(Duration::MAX),
            restarts: u32::MAX,
            msgs_per_s: Some(f64::MAX),
            stage_p50_ns: Some(u64::MAX),
            stage_p99_ns: Some(u64::MAX),
            loop_p50_ns: Some(u64::MAX),
            loop_p99_ns: Some(u64::MAX),
            cpu_percent: Some(1e300),
            core: Some(usize::MAX),
        };
        let zero = Row {
            name: "z".into(),
            state: "up".into(),
            pid: Some(0),
            uptime: Some(Duration::ZERO),
            restarts: 0,
            msgs_per_s: Some(0.0),
            stage_p50_ns: Some(0),
            stage_p99_ns: Some(1),
            loop_p50_ns: Some(0),
            loop_p99_ns: Some(0),
            cpu_percent: Some(-0.0),
            core: Some(0),
        };
        let text = render_table(&header(), &[huge.clone(), zero.clone()]);
        assert_aligned(&text);
        let h: Vec<&str> = text.lines().nth(3).unwrap().split_whitespace().collect();
        assert_eq!(h[6], "18446744073710", "u64::MAX ns in ms");
        assert_eq!(h[5], "1.80e308");
        assert_eq!(h[10], "1.00e300");
        let z: Vec<&str> = text.lines().nth(4).unwrap().split_whitespace().collect();
        assert_eq!(
            &z[2..],
            ["0", "0.0", "0", "0.0", "0", "<0.001", "0", "0", "0.0", "0"]
        );
        let lines = render_line(&header(), &[huge, zero]);
        for t in [&text, &lines] {
            assert!(!t.contains("NaN") && !t.contains("inf"), "{t}");
            assert!(t.lines().all(|l| width(l) < 400), "runaway width in\n{t}");
        }
    }

    #[test]
    fn non_finite_floats_are_dashes() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut row = full_row();
            row.msgs_per_s = Some(bad);
            row.cpu_percent = Some(bad);
            let text = render_table(&header(), &[row.clone()]);
            let line = render_line(&header(), &[row]);
            for t in [&text, &line] {
                assert!(!t.contains("NaN") && !t.contains("inf"), "{t}");
            }
            let cells: Vec<&str> = text.lines().nth(3).unwrap().split_whitespace().collect();
            assert_eq!((cells[5], cells[10]), (ABSENT, ABSENT), "{text}");
            assert!(
                line.contains("— msg/s") && line.contains("cpu — %"),
                "{line}"
            );
            assert_aligned(&text);
        }
    }

    #[test]
    fn the_line_form_has_the_documented_shape() {
        let mut row = full_row();
        row.restarts = 0;
        row.core = None;
        let text = render_line(&header(), &[row, empty_row("sim", "exited 0")]);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines,
            [
                "status: run demo elapsed 12.3 s of 60.0 s",
                "status: bridge up pid 1234 up 12.3 s restarts 0 52.0 msg/s stage p50/p99 0.210/0.800 ms loop 20.0/20.4 ms cpu 1.4 % core —",
                "status: sim exited 0 pid — up — s restarts 0 — msg/s stage p50/p99 —/— ms loop —/— ms cpu — % core —",
            ]
        );
        let open = Header {
            duration: None,
            ..header()
        };
        assert!(
            render_line(&open, &[])
                .starts_with("status: run demo elapsed 12.3 s (until stopped)\n")
        );
    }

    #[test]
    fn rates_and_reals_round_to_their_digits() {
        assert_eq!(rate(99.94), "99.9");
        assert_eq!(rate(99.96), "100");
        assert_eq!(real(-0.04, 1), "0.0");
        assert_eq!(real(-1.5, 1), "-1.5");
    }

    #[test]
    fn control_characters_cannot_break_the_block() {
        let row = empty_row("evil\nname", "exited\x1b[2J 1");
        let text = render_table(&header(), &[row]);
        assert_eq!(text.lines().count(), 4);
        assert!(!text.contains('\x1b'));
        assert!(text.contains("evil?name") && text.contains("exited?[2J 1"));
    }

    #[test]
    fn wrapped_lines_count_as_several_rows() {
        let block = "abcd\nabcdefgh\nabcdefghi\n\n";
        assert_eq!(physical_rows(block, None), 4);
        assert_eq!(physical_rows(block, Some(4)), 1 + 2 + 3 + 1);
        assert_eq!(physical_rows(block, Some(80)), 4);
        assert_eq!(physical_rows("— µ\n", Some(3)), 1, "chars, not bytes");
    }

    #[test]
    fn not_a_tty_prints_lines_and_logs_pass_through() {
        let sink = Sink::default();
        let console = Console::with_sink(false, Box::new(sink.clone()));
        assert!(!console.is_tty());
        console.show(&header(), &[full_row()]);
        let out = sink.take();
        assert_eq!(out, render_line(&header(), &[full_row()]));
        let writer = console.log_writer();
        let mut log = tracing_subscriber::fmt::MakeWriter::make_writer(&writer);
        log.write_all(b"restart bridge\n").unwrap();
        drop(log);
        assert_eq!(sink.take(), "restart bridge\n");
        console.show(&header(), &[full_row()]);
        assert!(!sink.take().contains('\x1b'));
    }

    #[test]
    fn diverted_the_terminal_gets_nothing_and_the_status_is_plain_lines() {
        use tracing_subscriber::fmt::MakeWriter;
        let terminal = Sink::default();
        let console = Console::with_sink(true, Box::new(terminal.clone()));
        console.show(&header(), &[full_row()]);
        terminal.take();
        let log = Sink::default();
        console.divert(Box::new(log.clone()));
        assert!(!console.is_tty());
        console.show(&header(), &[full_row()]);
        console
            .log_writer()
            .make_writer()
            .write_all(b"restart bridge\n")
            .unwrap();
        console.redraw();
        console.finish();
        assert_eq!(terminal.take(), "", "the terminal is the child's");
        assert_eq!(log.take(), render_line(&header(), &[full_row()]));
    }

    #[test]
    fn on_a_tty_a_log_line_erases_the_block_only_when_one_is_drawn() {
        use tracing_subscriber::fmt::MakeWriter;
        let sink = Sink::default();
        let console = Console::with_sink(true, Box::new(sink.clone()));
        let writer = console.log_writer();
        let rows = [full_row(), empty_row("sim", "starting")];
        let block = render_table(&header(), &rows);
        let n = block.lines().count();
        assert_eq!(n, 5);

        // Nothing drawn yet: a log line goes out untouched.
        writer
            .make_writer()
            .write_all(b"starting bridge\n")
            .unwrap();
        assert_eq!(sink.take(), "starting bridge\n");

        // First draw: no erase, just the block.
        console.show(&header(), &rows);
        assert_eq!(sink.take(), block);

        // Second draw: erase the previous block's rows, then the block, in one write.
        console.show(&header(), &rows);
        assert_eq!(sink.take(), format!("\r\x1b[{n}A\x1b[J{block}"));

        // A log line with the block on screen: erase first, then the line.
        writer
            .make_writer()
            .write_all(b"bridge exited 1\n")
            .unwrap();
        assert_eq!(sink.take(), format!("\r\x1b[{n}A\x1b[Jbridge exited 1\n"));

        // The block is gone: a second log line needs no erase.
        writer
            .make_writer()
            .write_all(b"restarting bridge\n")
            .unwrap();
        assert_eq!(sink.take(), "restarting bridge\n");

        // An empty write erases nothing.
        console.redraw();
        assert_eq!(sink.take(), block, "redraw puts the erased block back");
        writer.make_writer().write_all(b"").unwrap();
        assert_eq!(sink.take(), "");

        // Nothing stale: redraw does nothing.
        console.redraw();
        assert_eq!(sink.take(), "");

        // After a log line, show draws below it without erasing the log line.
        writer.make_writer().write_all(b"x\n").unwrap();
        sink.take();
        console.show(&header(), &rows);
        assert_eq!(sink.take(), block);
    }

    #[test]
    fn finish_leaves_the_last_block_and_stops_erasing() {
        use tracing_subscriber::fmt::MakeWriter;
        let sink = Sink::default();
        let console = Console::with_sink(true, Box::new(sink.clone()));
        let writer = console.log_writer();
        let rows = [full_row()];
        let block = render_table(&header(), &rows);
        console.show(&header(), &rows);
        writer.make_writer().write_all(b"stopping\n").unwrap();
        sink.take();
        console.finish();
        assert_eq!(sink.take(), block, "an erased block is redrawn by finish");
        writer.make_writer().write_all(b"report written\n").unwrap();
        assert_eq!(sink.take(), "report written\n", "no erase after finish");
        console.finish();
        drop(console);
        assert_eq!(sink.take(), "", "finish and drop are idempotent");
    }

    #[test]
    fn the_erase_covers_wrapped_rows() {
        let sink = Sink::default();
        let console = Console::with_sink(true, Box::new(sink.clone())).with_columns(40);
        let rows = [full_row()];
        let block = render_table(&header(), &rows);
        let rows_on_screen = physical_rows(&block, Some(40));
        assert!(
            rows_on_screen > block.lines().count(),
            "the table is wider than 40"
        );
        console.show(&header(), &rows);
        console.show(&header(), &rows);
        let out = sink.take();
        assert!(
            out.contains(&format!("\r\x1b[{rows_on_screen}A\x1b[J")),
            "{out:?}"
        );
    }

    #[test]
    fn tracing_events_scroll_above_the_block() {
        let sink = Sink::default();
        let console = Console::with_sink(true, Box::new(sink.clone()));
        let rows = [full_row()];
        let n = render_table(&header(), &rows).lines().count();
        console.show(&header(), &rows);
        sink.take();
        let subscriber = tracing_subscriber::fmt()
            .with_writer(console.log_writer())
            .with_ansi(false)
            .without_time()
            .finish();
        tracing::subscriber::with_default(subscriber, || {
            tracing::info!("bridge restarted");
            tracing::warn!("sim slow");
        });
        let out = sink.take();
        let erase = format!("\r\x1b[{n}A\x1b[J");
        assert!(out.starts_with(&erase), "{out:?}");
        assert_eq!(out.matches("\x1b[").count(), 2, "one erase only: {out:?}");
        let first = out.find("bridge restarted").unwrap();
        let second = out.find("sim slow").unwrap();
        assert!(erase.len() <= first && first < second, "{out:?}");
    }

    #[test]
    fn a_broken_output_disables_the_status_quietly() {
        struct Closed;
        impl Write for Closed {
            fn write(&mut self, _: &[u8]) -> io::Result<usize> {
                Err(io::Error::from(io::ErrorKind::BrokenPipe))
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        let console = Console::with_sink(true, Box::new(Closed));
        console.show(&header(), &[full_row()]);
        console.show(&header(), &[full_row()]);
        let state = lock(&console.shared);
        assert!(state.broken);
        assert_eq!(state.drawn_rows, 0, "nothing on screen to erase");
    }
}
