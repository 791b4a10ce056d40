//! `momac recover FILE|DIR`: makes recordings a crash cut short whole again. A file
//! a live recorder holds is refused; a complete file is left as it is.

use std::path::PathBuf;

use anyhow::anyhow;
use momac_recording_file::{RecordingError, recording_files, recover};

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
            match recover(&file) {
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
