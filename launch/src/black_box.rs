//! Asking the recorder's black box for a snapshot (`recorder/snapshot`): when a supervised
//! process crashes, when launch gives up on one, and when the run ends failed — then before the
//! recorder is stopped, waiting (bounded) for the snapshot file to be complete.
//!
//! A recorder started with `--snapshot-s N` keeps the last N s in RAM and writes them to
//! `snapshot-NNN.mcap` in its output folder on a request. Without one, nobody subscribes and
//! a request reaches nobody: the run goes on exactly as before.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use momac_types::msg::recorder::new_complete_snapshot;
use momac_types::msg::{RunOutcome, RunReason, SnapshotTrigger};

use crate::policy::{Death, Decision};

/// How long launch waits, at the end of a failed run, for the recorder to finish its snapshot
/// before stopping it: a window of seconds of stereo images takes a while to compress and
/// write, and stopping the recorder meanwhile would cut it short.
pub const SNAPSHOT_WAIT: Duration = Duration::from_secs(10);

/// How often, meanwhile, it looks for the file.
pub const SNAPSHOT_POLL: Duration = Duration::from_millis(100);

/// The recorder's output folder by default: `SESSION/recording`.
pub fn recording_dir(session: &Path) -> PathBuf {
    session.join("recording")
}

/// The snapshot a death of process `name` asks for, given what launch decided about it:
/// giving up (or a configuration that cannot work) is [`SnapshotTrigger::GaveUp`]; any other
/// failure — a signal, a non-zero exit, launch's own kill of a hung or never-ready process — is
/// a [`SnapshotTrigger::Crash`]; a clean exit 0 asks for none.
pub fn on_death(
    name: &str,
    death: Death,
    decision: Decision,
    note: &str,
) -> Option<(SnapshotTrigger, String)> {
    match decision {
        Decision::GiveUp { .. } | Decision::BadConfig => Some((
            SnapshotTrigger::GaveUp,
            format!("gave up on {name} ({note}); last {death}"),
        )),
        _ if death.is_failure() => Some((SnapshotTrigger::Crash, format!("{name} {death}"))),
        _ => None,
    }
}

/// The snapshot the end of a run asks for: one for a failed outcome, none otherwise (a
/// success, or a run stopped from outside).
pub fn on_run_end(
    outcome: Option<RunOutcome>,
    reason: &RunReason,
) -> Option<(SnapshotTrigger, String)> {
    (outcome == Some(RunOutcome::Failure))
        .then(|| (SnapshotTrigger::FailedRun, format!("run failed: {reason}")))
}

/// How waiting for a snapshot ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Waited {
    /// The new file, complete, and how long it took.
    Written(PathBuf, Duration),
    /// None appeared within the wait.
    TimedOut(Duration),
    /// A termination signal cut the wait short.
    Interrupted,
}

/// Waits up to `timeout` for a complete snapshot file in `dir` that was not in `before`,
/// looking every [`SNAPSHOT_POLL`]; `interrupted` sleeps at most its argument and says whether
/// to stop waiting (a second Ctrl-C).
pub fn wait_for_snapshot(
    dir: &Path,
    before: &BTreeSet<PathBuf>,
    timeout: Duration,
    mut interrupted: impl FnMut(Duration) -> bool,
) -> Waited {
    let start = Instant::now();
    loop {
        if let Some(path) = new_complete_snapshot(dir, before) {
            return Waited::Written(path, start.elapsed());
        }
        let left = timeout.saturating_sub(start.elapsed());
        if left.is_zero() {
            return Waited::TimedOut(timeout);
        }
        if interrupted(left.min(SNAPSHOT_POLL)) {
            return Waited::Interrupted;
        }
    }
}

/// What the terminal says about a snapshot asked at the end of a failed run.
pub fn waited_message(waited: &Waited, dir: &Path) -> String {
    match waited {
        Waited::Written(path, took) => format!(
            "launch: the recorder wrote the snapshot {} ({} ms after the request)",
            path.display(),
            took.as_millis()
        ),
        Waited::TimedOut(t) => format!(
            "launch: no complete snapshot in {} within {} s: stopping the recorder anyway (it finishes the file as it stops, or `momac recover` does)",
            dir.display(),
            t.as_secs_f64()
        ),
        Waited::Interrupted => {
            "launch: stopped waiting for the recorder's snapshot (termination signal)".to_string()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::msg::OutcomeReason;
    use momac_types::msg::recorder::snapshot_files;

    const RESTART: Decision = Decision::Restart {
        delay: Duration::from_millis(100),
        attempt: 1,
    };

    #[test]
    fn which_deaths_ask_for_which_snapshot() {
        let crash = |death, decision| on_death("segment", death, decision, "5 restarts in 10 s");
        assert_eq!(
            crash(Death::Signaled(libc::SIGKILL), RESTART),
            Some((
                SnapshotTrigger::Crash,
                "segment killed by signal 9 (SIGKILL)".to_string()
            ))
        );
        assert_eq!(
            crash(Death::Exited(1), Decision::Done),
            Some((SnapshotTrigger::Crash, "segment exited 1".to_string()))
        );
        assert_eq!(
            crash(Death::Hung, RESTART).map(|t| t.0),
            Some(SnapshotTrigger::Crash),
            "launch's kill of a hung process is a crash"
        );
        assert_eq!(crash(Death::Exited(0), Decision::Done), None);
        assert_eq!(crash(Death::Exited(0), RESTART), None, "restart = always");
        let (trigger, reason) = crash(
            Death::Signaled(libc::SIGSEGV),
            Decision::GiveUp { restarts: 5 },
        )
        .unwrap();
        assert_eq!(
            trigger,
            SnapshotTrigger::GaveUp,
            "one request, not a crash too"
        );
        assert_eq!(
            reason,
            "gave up on segment (5 restarts in 10 s); last killed by signal 11 (SIGSEGV)"
        );
        assert_eq!(
            crash(Death::Exited(2), Decision::BadConfig).map(|t| t.0),
            Some(SnapshotTrigger::GaveUp)
        );
    }

    #[test]
    fn only_a_failed_run_asks_at_its_end() {
        let lost = RunReason::new(OutcomeReason::Lost);
        let (trigger, reason) = on_run_end(Some(RunOutcome::Failure), &lost).unwrap();
        assert_eq!(trigger, SnapshotTrigger::FailedRun);
        assert!(reason.starts_with("run failed: "), "{reason}");
        assert_eq!(on_run_end(Some(RunOutcome::Success), &lost), None);
        assert_eq!(on_run_end(None, &lost), None, "stopped from outside");
    }

    #[test]
    fn the_wait_ends_on_the_file_the_timeout_or_a_signal() {
        let dir =
            std::env::temp_dir().join(format!("momac-launch-snapshot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let before = snapshot_files(&dir);
        let timeout = Duration::from_millis(300);
        let mut naps = 0;
        let waited = wait_for_snapshot(&dir, &before, timeout, |d| {
            assert!(d <= SNAPSHOT_POLL);
            naps += 1;
            std::thread::sleep(d);
            false
        });
        assert_eq!(waited, Waited::TimedOut(timeout));
        assert!((3..=5).contains(&naps), "{naps} naps of ≤ 100 ms in 300 ms");
        assert!(waited_message(&waited, &dir).contains("within 0.3 s"));
        assert_eq!(
            wait_for_snapshot(&dir, &before, timeout, |_| true),
            Waited::Interrupted
        );
        // Written on the second look.
        let path = dir.join("snapshot-000.mcap");
        let magic = momac_types::msg::recorder::MCAP_MAGIC.as_slice();
        let waited = wait_for_snapshot(&dir, &before, timeout, |_| {
            std::fs::write(&path, [magic, magic].concat()).unwrap();
            false
        });
        assert!(
            matches!(&waited, Waited::Written(p, _) if *p == path),
            "{waited:?}"
        );
        assert!(waited_message(&waited, &dir).contains("snapshot-000.mcap"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
