//! One progress line for the long offline jobs (`momac report`, `momac replay --check`,
//! `momac recover` on a multi-GB recording): drawn on stderr only when stderr is a terminal,
//! so logs, tests and CI see nothing extra.
//!
//! The caller that owns the terminal decides whether a line is shown
//! ([`Progress::on_terminal`] or [`Progress::hidden`]); the job that knows the amount of work
//! says it ([`Progress::begin`]) and advances it ([`Progress::add`], [`Progress::set`]).

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use momac_recording_file::Session;

/// What the job counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// Bytes (shown in MB).
    Bytes,
    /// Recorded messages.
    Messages,
}

/// The least time between two redraws: often enough to look alive, rarely enough that
/// drawing costs nothing next to the job.
const REDRAW: Duration = Duration::from_millis(100);

/// A progress line (see the module docs).
pub struct Progress {
    out: Option<Box<dyn Write + Send>>,
    label: String,
    unit: Unit,
    /// 0: unknown.
    total: u64,
    done: u64,
    drawn_at: Option<Instant>,
}

impl std::fmt::Debug for Progress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Progress")
            .field("label", &self.label)
            .field("shown", &self.is_shown())
            .field("done", &self.done)
            .field("total", &self.total)
            .finish()
    }
}

impl Progress {
    /// A line labelled `label` on stderr if stderr is a terminal, else nothing at all.
    pub fn on_terminal(label: &str) -> Self {
        let stderr = std::io::stderr();
        let out: Option<Box<dyn Write + Send>> =
            stderr.is_terminal().then(|| Box::new(stderr) as _);
        Self::with_output(label, out)
    }

    /// No line (what library callers and tests get).
    pub fn hidden() -> Self {
        Self::with_output("", None)
    }

    /// A line drawn on `out` when it is `Some`.
    pub fn with_output(label: &str, out: Option<Box<dyn Write + Send>>) -> Self {
        Self {
            out,
            label: label.to_owned(),
            unit: Unit::Messages,
            total: 0,
            done: 0,
            drawn_at: None,
        }
    }

    /// Whether anything is drawn.
    pub fn is_shown(&self) -> bool {
        self.out.is_some()
    }

    /// The job has `total` of `unit` to do (0: unknown), none done yet.
    pub fn begin(&mut self, total: u64, unit: Unit) {
        (self.total, self.unit, self.done) = (total, unit, 0);
        self.drawn_at = None;
        self.draw_if_due();
    }

    /// `n` more done.
    pub fn add(&mut self, n: u64) {
        self.done = self.done.saturating_add(n);
        self.draw_if_due();
    }

    /// `done` done in all.
    pub fn set(&mut self, done: u64) {
        self.done = done;
        self.draw_if_due();
    }

    /// Clears the line (the job's own output follows on a clean line). Also on drop.
    pub fn finish(&mut self) {
        if let Some(out) = self.out.as_mut()
            && self.drawn_at.take().is_some()
        {
            let _ = write!(out, "\r\x1b[2K");
            let _ = out.flush();
        }
    }

    fn draw_if_due(&mut self) {
        let Some(out) = self.out.as_mut() else {
            return;
        };
        let now = Instant::now();
        if self
            .drawn_at
            .is_some_and(|t| now.duration_since(t) < REDRAW)
        {
            return;
        }
        self.drawn_at = Some(now);
        let _ = write!(
            out,
            "\r\x1b[2K{}",
            line(&self.label, self.done, self.total, self.unit)
        );
        let _ = out.flush();
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}

/// The text of the line: `label: 42% (1.2 of 2.9 GB)`, or without the share when the total
/// is unknown.
fn line(label: &str, done: u64, total: u64, unit: Unit) -> String {
    let amount = |n: u64| match unit {
        Unit::Bytes => format!("{:.1}", n as f64 / 1e6),
        Unit::Messages => n.to_string(),
    };
    let unit_name = match unit {
        Unit::Bytes => "MB",
        Unit::Messages => "messages",
    };
    if total == 0 {
        return format!("{label}: {} {unit_name}", amount(done));
    }
    let share = (done.min(total) as f64 / total as f64 * 100.0).floor();
    format!(
        "{label}: {share:.0}% ({} of {} {unit_name})",
        amount(done),
        amount(total)
    )
}

/// Messages in `session` by its files' summaries; 0 when a file has none (cut short: the
/// line then shows a count without a share).
pub fn message_total(session: &Session) -> u64 {
    let mut total = 0u64;
    for file in session.files() {
        match mcap::Summary::read(file.bytes()) {
            Ok(Some(s)) if s.stats.is_some() => {
                total += s.stats.map_or(0, |st| st.message_count);
            }
            _ => return 0,
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use super::*;

    /// A writer whose bytes the test reads back.
    #[derive(Clone, Default)]
    struct Shared(Arc<Mutex<Vec<u8>>>);

    impl Write for Shared {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn nothing_is_drawn_without_a_terminal() {
        // Under `cargo test` stderr is a pipe or a file in CI; on a developer's terminal it is
        // one, and then the line is the point.
        if !std::io::stderr().is_terminal() {
            assert!(!Progress::on_terminal("report").is_shown());
        }
        let mut p = Progress::hidden();
        p.begin(100, Unit::Messages);
        p.add(50);
        p.finish();
        assert!(!p.is_shown());
    }

    #[test]
    fn a_shown_line_says_the_share_and_is_cleared_at_the_end() {
        let buf = Shared::default();
        let mut p = Progress::with_output("replay check", Some(Box::new(buf.clone())));
        p.begin(2_000, Unit::Messages);
        p.add(500); // within REDRAW of the first draw: not drawn
        let text = String::from_utf8(buf.0.lock().unwrap().clone()).unwrap();
        assert_eq!(text, "\r\x1b[2Kreplay check: 0% (0 of 2000 messages)");
        std::thread::sleep(REDRAW);
        p.add(500);
        drop(p);
        let text = String::from_utf8(buf.0.lock().unwrap().clone()).unwrap();
        assert!(
            text.ends_with("replay check: 50% (1000 of 2000 messages)\r\x1b[2K"),
            "{text:?}"
        );
    }

    #[test]
    fn the_line_reads_in_mb_and_without_a_known_total() {
        assert_eq!(
            line("recover a.mcap", 1_234_000_000, 2_900_000_000, Unit::Bytes),
            "recover a.mcap: 42% (1234.0 of 2900.0 MB)"
        );
        assert_eq!(line("report", 77, 0, Unit::Messages), "report: 77 messages");
        assert_eq!(line("x", 9, 4, Unit::Messages), "x: 100% (9 of 4 messages)");
    }
}
