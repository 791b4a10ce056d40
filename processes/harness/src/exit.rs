//! The exit-code policy every process binary follows (STYLE.md §4), written once: `0` after a
//! clean stop (SIGINT/SIGTERM, or the process decided it was done), `2` when its configuration
//! or arguments cannot be used (restarting will not help: `launch` gives up on it), `1` when it
//! failed at run time (`launch` restarts it). Errors print with their whole cause chain.

use std::process::ExitCode;

use momac_types::config::ConfigError;

/// Exit code for a bad configuration.
pub const EXIT_CONFIG: u8 = 2;

/// Exit code for a run-time failure.
pub const EXIT_FAILURE: u8 = 1;

/// Runs a process's `run` on its loaded settings and turns the outcome into its exit code,
/// printing `name: <error>` on failure.
///
/// ```
/// use std::process::ExitCode;
/// use momac_types::config::ConfigError;
///
/// let bad: Result<(), ConfigError> = Err(ConfigError::whole_file("x.toml", "missing"));
/// assert_eq!(momac_harness::exit_code("demo", bad, |()| Ok(())), ExitCode::from(2));
/// assert_eq!(momac_harness::exit_code("demo", Ok(()), |()| anyhow::bail!("port gone")), ExitCode::from(1));
/// assert_eq!(momac_harness::exit_code("demo", Ok(()), |()| Ok(())), ExitCode::SUCCESS);
/// ```
pub fn exit_code<S>(
    name: &str,
    settings: Result<S, ConfigError>,
    run: impl FnOnce(S) -> anyhow::Result<()>,
) -> ExitCode {
    let settings = match settings {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{name}: {e}");
            return ExitCode::from(EXIT_CONFIG);
        }
    };
    match run(settings) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}
