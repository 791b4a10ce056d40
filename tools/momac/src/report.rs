//! `momac report SESSION`: the session's HTML report, with the thesis's figures.

use std::path::PathBuf;

use anyhow::anyhow;
use momac_offline::progress::Progress;
use momac_offline::report::{ReportError, write_report_with_progress};

use momac_harness::Failure;

/// Arguments of `momac report`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// A session folder (its recording is in SESSION/recording/) or one `.mcap` file.
    #[arg(value_name = "SESSION")]
    session: PathBuf,
    /// Where to write the page; default SESSION/report-recording.html (beside a file:
    /// FILE's name with .html).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

pub(crate) fn run(args: &Args) -> Result<(), Failure> {
    let mut progress = Progress::on_terminal("momac report: reading");
    let s = write_report_with_progress(&args.session, args.out.as_deref(), &mut progress).map_err(
        |e| match e {
            e @ ReportError::Read { .. } => Failure::Usage(anyhow!(e)),
            e => Failure::Runtime(anyhow!(e)),
        },
    )?;
    progress.finish();
    println!(
        "{}: {} figures ({} without data), {} messages over {:.1} s; outcome {}{}{}",
        s.path.display(),
        s.figures.len() - s.skipped.len(),
        s.skipped.len(),
        s.messages,
        s.duration_s,
        s.outcome,
        s.reason
            .as_deref()
            .map(|r| format!(": {r}"))
            .unwrap_or_default(),
        s.time_to_grip_s
            .map(|t| format!(", gripped after {t:.1} s"))
            .unwrap_or_default()
    );
    Ok(())
}
