//! The exit-code policy of every momac program, written once: `0` after a clean
//! stop (SIGINT/SIGTERM, or the program decided it was done), `2` when its configuration,
//! arguments or input cannot be used (restarting will not help: `launch` gives up on a process
//! that exits so), `1` when it failed at run time (`launch` restarts it). Errors print as
//! `name: <error>` with their whole cause chain.

use std::fmt;
use std::process::ExitCode;

/// Exit code for a bad configuration, bad arguments or unusable input.
pub const EXIT_CONFIG: u8 = 2;

/// Exit code for a run-time failure.
pub const EXIT_FAILURE: u8 = 1;

/// Why a program stops with an error, and so which exit code it deserves.
#[derive(Debug)]
pub enum Failure {
    /// The configuration, the arguments or the input cannot be used: [`EXIT_CONFIG`].
    Usage(anyhow::Error),
    /// Something failed while running: [`EXIT_FAILURE`].
    Runtime(anyhow::Error),
}

impl Failure {
    /// The failure's exit code.
    pub fn code(&self) -> u8 {
        match self {
            Failure::Usage(_) => EXIT_CONFIG,
            Failure::Runtime(_) => EXIT_FAILURE,
        }
    }

    /// The error itself.
    pub fn error(&self) -> &anyhow::Error {
        match self {
            Failure::Usage(e) | Failure::Runtime(e) => e,
        }
    }
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:#}", self.error())
    }
}

/// Turns a program's outcome into its exit code, printing `name: <error>` on failure.
///
/// ```
/// use std::process::ExitCode;
/// use momac_harness::Failure;
///
/// let bad = Err(Failure::Usage(anyhow::anyhow!("--rate: not a number")));
/// assert_eq!(momac_harness::exit("demo", bad), ExitCode::from(2));
/// assert_eq!(momac_harness::exit("demo", Ok(())), ExitCode::SUCCESS);
/// ```
pub fn exit(name: &str, outcome: Result<(), Failure>) -> ExitCode {
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => {
            eprintln!("{name}: {failure}");
            ExitCode::from(failure.code())
        }
    }
}

/// Runs a process's `run` on its loaded settings and turns the outcome into its exit code:
/// settings that did not load are [`Failure::Usage`], an error from `run` is
/// [`Failure::Runtime`].
///
/// ```
/// use std::process::ExitCode;
/// use momac_types::config::ConfigError;
///
/// let bad: Result<(), ConfigError> = Err(ConfigError::whole_file("x.toml", "missing"));
/// assert_eq!(momac_harness::exit_code("demo", bad, |()| Ok(())), ExitCode::from(2));
/// let loaded: Result<(), ConfigError> = Ok(());
/// assert_eq!(momac_harness::exit_code("demo", loaded.clone(), |()| anyhow::bail!("port gone")), ExitCode::from(1));
/// assert_eq!(momac_harness::exit_code("demo", loaded, |()| Ok(())), ExitCode::SUCCESS);
/// ```
pub fn exit_code<S, E>(
    name: &str,
    settings: Result<S, E>,
    run: impl FnOnce(S) -> anyhow::Result<()>,
) -> ExitCode
where
    E: Into<anyhow::Error>,
{
    let outcome = settings
        .map_err(|e| Failure::Usage(e.into()))
        .and_then(|s| run(s).map_err(Failure::Runtime));
    exit(name, outcome)
}

/// A process binary's `main` after parsing: like [`exit_code`] for the process `opts` names,
/// and with `--check-config` ([`ProcessOptions::check_config`](crate::ProcessOptions::check_config)) it stops once the settings
/// loaded — `NAME: configuration ok` on stdout and exit 0, or the error and exit 2 — without
/// running anything. A name that cannot be a process name is an unusable argument (exit 2).
///
/// ```
/// use std::process::ExitCode;
/// use momac_harness::ProcessOptions;
/// use momac_types::config::ConfigError;
///
/// let mut opts = ProcessOptions::new("demo");
/// opts.check_config = true;
/// let loaded: Result<u32, ConfigError> = Ok(7);
/// let ran = std::cell::Cell::new(false);
/// assert_eq!(momac_harness::exit_code_for(opts.clone(), loaded, |_, _| { ran.set(true); Ok(()) }), ExitCode::SUCCESS);
/// assert!(!ran.get(), "--check-config runs nothing");
/// let bad: Result<u32, ConfigError> = Err(ConfigError::whole_file("x.toml", "missing"));
/// assert_eq!(momac_harness::exit_code_for(opts, bad, |_, _| Ok(())), ExitCode::from(2));
/// ```
pub fn exit_code_for<S, E>(
    opts: crate::ProcessOptions,
    settings: Result<S, E>,
    run: impl FnOnce(crate::ProcessOptions, S) -> anyhow::Result<()>,
) -> ExitCode
where
    E: Into<anyhow::Error>,
{
    let name = match opts.checked_name() {
        Ok(name) => name.to_string(),
        Err(e) => return exit("momac", Err(Failure::Usage(e))),
    };
    let outcome = settings.map_err(|e| Failure::Usage(e.into()));
    if opts.check_config {
        if outcome.is_ok() {
            println!("{name}: configuration ok");
        }
        return exit(&name, outcome.map(drop));
    }
    exit(
        &name,
        outcome.and_then(|s| run(opts, s).map_err(Failure::Runtime)),
    )
}
