//! `momac replay --check RECORDING`: re-runs the vision stages (segment, triangulate) on the
//! recorded frames and diffs their estimates against the recorded ones, bit for bit.
//! Exit 0 when every estimate is identical, 1 when any differs.
//!
//! The configuration defaults to the one the run recorded in the file's `momac.config`
//! metadata, so "the same configuration" is the default; `--config DIR` checks what another
//! configuration would have computed. A run tuned while running (`momac set`, the live view)
//! is checked with the recorded updates applied where the stages applied them live.
//!
//! Live replay into the running pipeline is capture's `--source replay:FILE` in a launch file
//! (README, "Recordings"); this command is the offline half.

use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow};
use momac_offline::progress::Progress;
use momac_offline::replay_check::{CheckOptions, check_with_progress};
use momac_recording_file::Session;
use momac_types::config::ConfigPaths;

use momac_harness::Failure;

/// Arguments of `momac replay`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The recording: a `.mcap` file or a session folder.
    #[arg(value_name = "RECORDING")]
    recording: PathBuf,
    /// Re-run segment and triangulate on the recorded frames and diff the estimates (the
    /// only mode of this command; live replay is capture's `--source replay:FILE`).
    #[arg(long, required = true)]
    check: bool,
    /// Configuration folder to check with; default: the configuration recorded in the file.
    #[arg(long, value_name = "DIR")]
    config: Option<PathBuf>,
}

/// Writes the configuration files recorded in `recording`'s `momac.config` metadata into a
/// fresh folder (the files of the run's config folder, by name) and returns it.
fn recorded_config(recording: &Path) -> anyhow::Result<PathBuf> {
    let session = Session::open(recording)?;
    let metadata = session.metadata()?;
    let find = |name: &str| {
        metadata
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m.clone())
    };
    let run = find(momac_recording_schema::topics::METADATA_RUN).unwrap_or_default();
    let files = find(momac_recording_schema::topics::METADATA_CONFIG).ok_or_else(|| {
        anyhow!(
            "{}: no `{}` metadata (recorded without its configuration): pass --config DIR",
            recording.display(),
            momac_recording_schema::topics::METADATA_CONFIG
        )
    })?;
    let config_dir = run.get("config_dir").map(PathBuf::from);
    let dir = std::env::temp_dir().join(format!("momac-replay-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    for (path, text) in &files {
        let path = Path::new(path);
        let in_config = match &config_dir {
            Some(c) => path.parent() == Some(c.as_path()),
            None => true,
        };
        if let (true, Some(name)) = (in_config, path.file_name()) {
            std::fs::write(dir.join(name), text)
                .with_context(|| format!("writing {}", dir.join(name).display()))?;
        }
    }
    Ok(dir)
}

pub(crate) fn run(args: &Args) -> Result<(), Failure> {
    debug_assert!(args.check);
    let (dir, temporary) = match &args.config {
        Some(d) => (d.clone(), false),
        None => (
            recorded_config(&args.recording).map_err(Failure::Usage)?,
            true,
        ),
    };
    // With controller.toml's text: the updates accepted while running are applied to it.
    let opts =
        CheckOptions::load(&ConfigPaths::in_dir(&dir)).map_err(|e| Failure::Usage(anyhow!(e)));
    if temporary {
        let _ = std::fs::remove_dir_all(&dir);
    }
    let opts = opts?;
    let mut progress = Progress::on_terminal("momac replay --check");
    let report = check_with_progress(&args.recording, &opts, &mut progress)
        .map_err(|e| Failure::Usage(anyhow!(e)))?;
    progress.finish();
    println!("{report}");
    if report.is_identical() {
        Ok(())
    } else {
        Err(Failure::Runtime(anyhow!(
            "{}: the recomputed estimates differ from the recorded ones",
            args.recording.display()
        )))
    }
}
