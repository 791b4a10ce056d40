//! `momac experiment pots|bias|step`: the thesis's tuning experiments (Table 6.1, fig 6.3–6.5,
//! fig 7.17–7.18) played against the robot's main controller over the serial protocol.
//!
//! momac is the PC end itself here (no `bridge`, no `control`): it opens the port with the
//! bridge library's code ([`momac_bridge::port`], [`momac_bridge::link`]), does the handshake,
//! sets the laws the experiment needs, sends a command every control period and logs every
//! telemetry frame. Without `--port` it starts the `sim` binary (found next to the momac
//! executable) in its own iceoryx2 prefix, root and pty, and reads the simulated world's truth
//! where an experiment needs a known angle; with `--port` it talks to the real robot.
//!
//! Safety: every exit path — done, an error, Ctrl-C — stops the robot ([`rig::Rig`]'s drop
//! sends Stop); joint references stay inside the arm's end stops (physics.toml) less a margin;
//! a joint that does not move toward its reference aborts the experiment.
//!
//! Each run writes a session folder: `samples.csv` (every telemetry frame), the experiment's
//! points, `table.txt` (also printed), `plot.svg`, and for `pots` and `bias` the TOML lines to
//! paste (`robot-pots.toml`, `controller-p-bias.toml`), checked by the config's own parser.

mod bias;
mod fit;
mod output;
mod pots;
mod rig;
mod step;

use std::path::PathBuf;

use anyhow::{Context, Result};
use momac_harness::{ConfigArgs, Failure};
use momac_types::config::{self, ControllerConfig, RobotConfig, SerialConfig, TimingConfig};

/// `momac experiment`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    #[command(subcommand)]
    kind: Kind,
}

#[derive(Debug, clap::Subcommand)]
enum Kind {
    /// Table 6.1, eq 6.10–6.11: move each link to known angles and fit its potentiometer line
    /// θ = rad_per_count·V + offset; prints the `[pots]` lines of robot.toml.
    Pots(pots::Args),
    /// §7.4, fig 7.17–7.18, eq 7.40–7.43: at positions of each link raise a constant duty
    /// until the link moves, both ways, and fit the two bias lines; prints the `p_bias` lines
    /// of controller.toml.
    Bias(bias::Args),
    /// Fig 6.3–6.5: one node's step response under a law and gains: rise time, overshoot,
    /// settling time, steady-state error.
    Step(step::Args),
}

/// What every experiment takes.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct Common {
    /// The robot's serial device (e.g. /dev/ttyUSB0). Without it the experiment starts `sim`
    /// (next to the momac executable) on a private pty and iceoryx2 domain.
    #[arg(long, value_name = "DEVICE")]
    port: Option<PathBuf>,
    /// robot.toml, controller.toml, timing.toml, serial.toml and physics.toml (the arm's end
    /// stops) momac reads.
    #[command(flatten)]
    config: ConfigArgs,
    /// The configuration folder the started `sim` reads instead of --config (a simulated
    /// robot whose constants differ from momac's files: what the identification must find).
    #[arg(long, value_name = "DIR")]
    sim_config: Option<PathBuf>,
    /// The scenario the started `sim` runs (default: the sim configuration's
    /// scenarios/static-1500-ahead.toml).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// The session folder (default: sessions/DATE-TIME-experiment-KIND).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

impl Common {
    fn sim_config_dir(&self) -> PathBuf {
        self.sim_config
            .clone()
            .unwrap_or_else(|| self.config.dir.clone())
    }
}

/// The files an experiment runs with, read and validated once.
pub(crate) struct Files {
    pub(crate) robot: RobotConfig,
    pub(crate) controller: ControllerConfig,
    pub(crate) timing: TimingConfig,
    pub(crate) serial: SerialConfig,
    /// The arm's end stops (and, on the sim, its physics).
    pub(crate) physics: momac_sim::body::BodyParams,
    /// robot.toml's and controller.toml's text (to check the lines written against).
    pub(crate) robot_text: String,
    pub(crate) controller_text: String,
}

impl Files {
    pub(crate) fn load(dir: &ConfigArgs) -> Result<Self, config::ConfigError> {
        let paths = dir.paths();
        let read = |p: &std::path::Path| {
            std::fs::read_to_string(p)
                .map_err(|e| config::ConfigError::whole_file(p, format!("cannot read: {e}")))
        };
        Ok(Self {
            robot: config::load_robot(&paths.robot)?,
            controller: config::load_controller(&paths.controller)?,
            timing: config::load_timing(&paths.timing)?,
            serial: config::load_serial(dir.file("serial.toml"))?,
            physics: momac_sim::body::load_physics(dir.file("physics.toml"))?,
            robot_text: read(&paths.robot)?,
            controller_text: read(&paths.controller)?,
        })
    }
}

/// `momac experiment …`: bad files or flags are usage errors (exit 2), anything that goes
/// wrong with the robot a runtime failure (exit 1).
pub(crate) fn run(args: &Args) -> Result<(), Failure> {
    let common = match &args.kind {
        Kind::Pots(a) => &a.common,
        Kind::Bias(a) => &a.common,
        Kind::Step(a) => &a.common,
    };
    let files = Files::load(&common.config).map_err(|e| Failure::Usage(e.into()))?;
    let checked = match &args.kind {
        Kind::Pots(a) => a.check(),
        Kind::Bias(a) => a.check(&files),
        Kind::Step(a) => a.check(&files),
    };
    checked.map_err(Failure::Usage)?;
    match &args.kind {
        Kind::Pots(a) => pots::run(a, &files),
        Kind::Bias(a) => bias::run(a, &files),
        Kind::Step(a) => step::run(a, &files),
    }
    .map_err(Failure::Runtime)
}

/// The session folder of a run of `kind`: `--out`, or a fresh one under sessions/.
fn session_dir(common: &Common, kind: &str) -> Result<PathBuf> {
    let dir = common.out.clone().unwrap_or_else(|| {
        PathBuf::from("sessions").join(format!(
            "{}-experiment-{kind}",
            crate::campaign::utc_stamp("%Y%m%d-%H%M%S")
        ))
    });
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("creating the session folder {}", dir.display()))?;
    Ok(dir)
}

/// Ends an experiment's run on the robot, however it went: the robot stopped (first), the
/// sim ended, and every telemetry frame written to `samples.csv` — on a failure too, where
/// the record shows what happened. Then the run's own outcome.
fn finish<T>(mut rig: rig::Rig, dir: &std::path::Path, result: Result<T>) -> Result<T> {
    let stop = rig.stop();
    let samples = output::samples_csv(rig.samples());
    drop(rig);
    let written = output::write(dir, "samples.csv", &samples);
    let value = result?;
    stop?;
    written?;
    Ok(value)
}

/// One line of progress on stderr (the terminal's, and a test's log).
fn progress(kind: &str, line: &str) {
    eprintln!("experiment {kind}: {line}");
}
