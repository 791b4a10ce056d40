//! `momac recover FILE|DIR`: makes recordings a crash cut short whole again. A file
//! a live recorder holds is refused; a complete file is left as it is.

use std::path::PathBuf;

use anyhow::anyhow;
use std::path::Path;
use std::sync::mpsc;
use std::time::Duration;

use momac_offline::progress::{Progress, Unit};
use momac_recording_file::recover::recovering_path;
use momac_recording_file::{RecordingError, RecoverReport, recording_files, recover};

use momac_harness::Failure;

/// Arguments of `momac recover`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Recording files (`.mcap`), or session folders whose recordings to check.
    #[arg(required = true, value_name = "FILE|DIR")]
    paths: Vec<PathBuf>,
}

pub(crate) fn run(args: &Args) -> Result<(), Failure> {
    let mut failed = 0;
    for path in &args.paths {
        let files = recording_files(path).map_err(|e| Failure::Usage(anyhow!(e)))?;
        for file in files {
            match recover_showing_progress(&file) {
                Ok(r) if r.already_complete => {
                    println!("{}: complete, left as it is", file.display());
                }
                Ok(r) => println!(
                    "{}: recovered {} messages on {} channels ({} metadata records; {} → {} bytes{})",
                    file.display(),
                    r.messages,
                    r.channels,
                    r.metadata,
                    r.bytes_before,
                    r.bytes_after,
                    if r.dropped_chunks > 0 {
                        format!("; {} damaged chunk(s) dropped", r.dropped_chunks)
                    } else {
                        String::new()
                    }
                ),
                Err(e @ RecordingError::Locked { .. }) => {
                    eprintln!("momac: {e}");
                    failed += 1;
                }
                Err(e) => {
                    eprintln!("momac: {e}");
                    failed += 1;
                }
            }
        }
    }
    if failed > 0 {
        return Err(Failure::Runtime(anyhow!("{failed} file(s) not recovered")));
    }
    Ok(())
}

/// How often the progress line looks at the recovered file's size.
const PROGRESS_POLL: Duration = Duration::from_millis(200);

/// [`recover()`], with a progress line on a terminal: the recovered copy's size against the
/// damaged file's (the copy keeps every intact record with the same compression, so it grows
/// to about that size). A thread sleeps between looks and ends when the recovery does.
fn recover_showing_progress(file: &Path) -> Result<RecoverReport, RecordingError> {
    let mut progress = Progress::on_terminal(&format!("momac recover {}", file.display()));
    if !progress.is_shown() {
        return recover(file);
    }
    let total = std::fs::metadata(file).map_or(0, |m| m.len());
    let copy = recovering_path(file);
    let (done, finished) = mpsc::channel::<()>();
    let watcher = std::thread::spawn(move || {
        progress.begin(total, Unit::Bytes);
        while let Err(mpsc::RecvTimeoutError::Timeout) = finished.recv_timeout(PROGRESS_POLL) {
            if let Ok(m) = std::fs::metadata(&copy) {
                progress.set(m.len());
            }
        }
        progress.finish();
    });
    let result = recover(file);
    drop(done);
    let _ = watcher.join();
    result
}
