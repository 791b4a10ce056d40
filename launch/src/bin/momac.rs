//! `momac`: the project's command-line tool. Subcommands:
//!
//! - `momac calibrate`: stereo calibration from checkerboard pairs, written as the rig file
//!   (needs the `opencv` feature; see `scripts/install-opencv.sh`).
//!
//! Exit codes (STYLE.md §4): 0 done, 2 bad arguments or input that cannot calibrate (too few
//! usable pairs, no images, a build without OpenCV), 1 a failure while running.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[path = "momac/calibrate.rs"]
mod calibrate;

/// momac — the supervisory computer of a vision-guided mobile manipulator.
#[derive(Debug, Parser)]
#[command(name = "momac", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Calibrate the stereo rig from checkerboard image pairs and write the rig file
    /// (Bouguet's convention, as config/rig.toml).
    Calibrate(calibrate::Args),
}

/// A failure and the exit code it deserves.
pub(crate) enum Failure {
    /// Bad arguments or unusable input: exit 2.
    Usage(anyhow::Error),
    /// Something failed while running: exit 1.
    Runtime(anyhow::Error),
}

fn main() -> ExitCode {
    let cli = Cli::parse(); // clap prints usage errors itself and exits with 2
    let result = match cli.command {
        Command::Calibrate(args) => calibrate::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Usage(e)) => {
            eprintln!("momac: {e:#}");
            ExitCode::from(2)
        }
        Err(Failure::Runtime(e)) => {
            eprintln!("momac: {e:#}");
            ExitCode::from(1)
        }
    }
}
