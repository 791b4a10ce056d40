//! `momac snapshot`: asks the recorder's black box (a recorder started with `--snapshot-s N`)
//! to write the seconds it holds, from a terminal. Publishes one `recorder/snapshot` request
//! (trigger `terminal`) in the run's iceoryx2 prefix; with `--session DIR`, waits until a new,
//! complete `snapshot-NNN.mcap` is in `DIR/recording` and prints its path.
//!
//! Sent once, not repeated as `momac stop` is: every request the recorder gets is a snapshot,
//! and the channel keeps no history, so "no subscriber" means no black box is listening.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::anyhow;
use momac_harness::{Failure, Process, Wake, monotonic_ns};
use momac_types::msg::recorder::{new_complete_snapshot, snapshot_files};
use momac_types::msg::{SnapshotRequest, SnapshotTrigger};

use crate::operator::positive_seconds;

/// How often the session's recording folder is looked at while waiting for the file.
const LOOK_EVERY: Duration = Duration::from_millis(100);

/// Arguments of `momac snapshot`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    #[command(flatten)]
    domain: crate::domain::Domain,
    /// Why, kept in the snapshot's metadata and the recorder's log.
    #[arg(long, default_value = "asked from a terminal", value_name = "TEXT")]
    reason: String,
    /// The run's session folder: wait for the snapshot in its `recording/` folder and print
    /// its path (without it, the request is sent and the recorder's log names the file).
    #[arg(long, value_name = "DIR")]
    session: Option<PathBuf>,
    /// How long to wait for the snapshot file with `--session`, s.
    #[arg(long = "timeout-s", default_value = "10", value_name = "S", value_parser = positive_seconds)]
    timeout: Duration,
}

/// Why nothing can come of the request: no recorder subscribed to the snapshot channel.
pub(crate) fn nobody_listens(prefix: &str) -> String {
    format!(
        "no recorder listens for snapshots in iceoryx2 prefix {prefix:?}: is a run going with a recorder started with --snapshot-s (and --iox-prefix {prefix})?"
    )
}

/// Why waiting for the file failed: `recorders` got the request, none wrote a complete
/// snapshot in `dir` within `timeout`.
pub(crate) fn not_written(recorders: usize, dir: &std::path::Path, timeout: Duration) -> String {
    format!(
        "{recorders} recorder(s) got the request, but no new complete snapshot-*.mcap is in {} after {} s (a recorder writing elsewhere: see its --out and its log)",
        dir.display(),
        timeout.as_secs_f64()
    )
}

pub(crate) fn run(args: &Args) -> Result<(), Failure> {
    let mut opts = args.domain.process_options("momac-snapshot");
    opts.session = None; // a tool's latency is no part of the run's
    let process = Process::start(opts).map_err(Failure::Runtime)?;
    let requests = process
        .publisher::<SnapshotRequest>()
        .map_err(Failure::Runtime)?;
    let dir = args.session.as_ref().map(|s| s.join("recording"));
    let before = dir.as_deref().map(snapshot_files).unwrap_or_default();
    let request = SnapshotRequest::new(
        SnapshotTrigger::Terminal,
        std::process::id(),
        monotonic_ns(),
        &args.reason,
    );
    let recorders = requests.publish(&request).map_err(Failure::Runtime)?;
    let outcome = match (recorders, &dir) {
        (0, _) => Err(anyhow!(nobody_listens(&args.domain.iox_prefix))),
        (n, None) => {
            println!(
                "asked {n} recorder(s) for a snapshot (request {}); the recorder's log names the file",
                request.request_id
            );
            Ok(())
        }
        (n, Some(dir)) => {
            let mut written = None;
            let mut lp = process.event_loop();
            let look = lp.every(LOOK_EVERY);
            let timeout = lp.after(args.timeout);
            lp.run(|lp, wake| {
                match wake {
                    Wake::Timer(t) if t == look => {
                        written = new_complete_snapshot(dir, &before);
                        if written.is_some() {
                            lp.stop();
                        }
                    }
                    Wake::Timer(t) if t == timeout => lp.stop(),
                    _ => {}
                }
                Ok(())
            })
            .map_err(Failure::Runtime)?;
            match written {
                Some(path) => {
                    println!("{}", path.display());
                    Ok(())
                }
                None => Err(anyhow!(not_written(n, dir, args.timeout))),
            }
        }
    };
    drop(requests);
    process.shutdown();
    outcome.map_err(Failure::Runtime)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_terminal_says_what_went_wrong() {
        let none = nobody_listens("run7_");
        assert!(
            none.contains("\"run7_\"") && none.contains("--snapshot-s"),
            "{none}"
        );
        let late = not_written(
            1,
            std::path::Path::new("/s/recording"),
            Duration::from_millis(2500),
        );
        assert!(
            late.contains("/s/recording") && late.contains("after 2.5 s"),
            "{late}"
        );
    }
}
