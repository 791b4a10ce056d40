//! `momac`: the project's command-line tool. Subcommands:
//!
//! - `momac calibrate`: stereo calibration from checkerboard pairs, written as the rig file
//!   (needs the `opencv` feature; see `scripts/install-opencv.sh`);
//! - `momac campaign`: randomized scenarios (or given ones) through `launch`, with the grip
//!   rate, its confidence interval and the failures' reasons;
//! - `momac doctor [LAUNCH_FILE]`: checks what a run needs on this machine and says what to
//!   fix, one line each (exit 0 only when all pass);
//! - `momac experiment pots|bias|step`: the thesis's tuning experiments through the serial
//!   line, against the sim or the robot, with the config lines they identify;
//! - `momac jog`: drives the robot from the keyboard in place of control (a dead man stops the
//!   wheels 300 ms after the last key);
//! - `momac recover`: makes recordings a crash cut short whole again;
//! - `momac report`: a recorded session's HTML report;
//! - `momac replay --check`: re-runs the vision stages on a recording and diffs their
//!   estimates against the recorded ones;
//! - `momac stop` / `momac resume`: the operator's stop and resume of a running robot, through
//!   bridge (acknowledged by its telemetry).
//! - `momac snapshot`: asks the recorder's black box to write the seconds it holds (with
//!   `--session`: waits for the file and prints its path).
//! - `momac topic list | echo NAME | hz NAME`: a running pipeline's channels (type,
//!   publishers, subscribers, rate), one channel's messages as the recording's JSON, its
//!   rate and period jitter;
//! - `momac set KEY=VALUE …`: changes keys of controller.toml in a running pipeline (the
//!   owning process checks and applies each, and says so).
//!
//! Exit codes (the harness's policy): 0 done, 2 bad arguments or input that cannot be used (too
//! few usable calibration pairs, no images, a build without OpenCV), 1 a failure while running.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use momac_types::msg::OperatorAction;

mod calibrate;
mod campaign;
mod doctor;
mod domain;
mod experiment;
mod jog;
mod operator;
mod recover;
mod replay;
mod report;
mod set;
mod snapshot;
mod topic;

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
    /// Run randomized scenarios (or the files of a folder) through `launch` and write
    /// campaign.json and campaign.html: grip rate with its 95 % interval, time to grip,
    /// failures by reason.
    Campaign(campaign::Args),
    /// Check what a run of a launch file needs on this machine — binaries, configuration,
    /// calibration, cameras, serial port, cores, priorities, /dev/shm, iceoryx2 — one line
    /// each, with what to fix; exit 0 only when all pass.
    Doctor(doctor::Args),
    /// Make recordings a crash cut short (no summary, half a chunk) whole again.
    Recover(recover::Args),
    /// Write a recorded session's HTML report (trajectories, errors, wheels and joints,
    /// latency and period histograms).
    Report(report::Args),
    /// Check a recording: re-run segment and triangulate on its frames and diff the
    /// estimates against the recorded ones.
    Replay(replay::Args),
    /// Stop the robot now and hold it stopped (control's commands ignored) until
    /// `momac resume`; waits for bridge's telemetry to show the hold.
    Stop(operator::Args),
    /// Let control drive the robot again after `momac stop` (or the live view's stop).
    Resume(operator::Args),
    /// Change keys of controller.toml in a running pipeline (`--list`: which): the owning
    /// process checks each as loading the file would, applies it between two steps and
    /// answers; the file is not written.
    Set(set::Args),
    /// Ask the recorder's black box (`--snapshot-s`) to write the last seconds it holds to
    /// snapshot-NNN.mcap; with --session, wait for the file and print its path.
    Snapshot(snapshot::Args),
    /// Look at a running pipeline's channels: `list` (type, publishers, subscribers, rate),
    /// `echo NAME` (each message, as the recording's JSON), `hz NAME` (rate and jitter).
    Topic(topic::Args),
    /// Drive the robot from the keyboard in place of control (arrows: wheels; q/a, w/s: links;
    /// o/c: fingers; space: stop): nothing moves until a key, the wheels stop 300 ms after the
    /// last one.
    Jog(jog::Args),
    /// The thesis's tuning experiments against the sim (default) or the robot (--port):
    /// `pots` (Table 6.1), `bias` (fig 7.17–7.18), `step` (fig 6.3–6.5); each writes a
    /// session folder with its data, table, plot and the config lines it identified.
    Experiment(experiment::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse(); // clap prints usage errors itself and exits with 2
    let outcome = match cli.command {
        Command::Calibrate(args) => calibrate::run(&args),
        Command::Campaign(args) => campaign::run(&args),
        Command::Doctor(args) => doctor::run(&args),
        Command::Recover(args) => recover::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Replay(args) => replay::run(&args),
        Command::Stop(args) => operator::run(OperatorAction::Stop, &args),
        Command::Resume(args) => operator::run(OperatorAction::Resume, &args),
        Command::Set(args) => set::run(&args),
        Command::Snapshot(args) => snapshot::run(&args),
        Command::Topic(args) => topic::run(&args),
        Command::Jog(args) => jog::run(&args),
        Command::Experiment(args) => experiment::run(&args),
    };
    momac_harness::exit("momac", outcome)
}
