//! The options every process shares (flattened into each binary's `clap` arguments), and the one
//! logging set-up.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Result, bail};

/// The iceoryx2 prefix when neither `--iox-prefix` nor `MOMAC_IOX_PREFIX` is given.
pub const DEFAULT_PREFIX: &str = "momac_";

/// Longest process name: the capacity of [`momac_types::msg::ProcessName`].
pub const MAX_NAME_BYTES: usize = 24;

/// Options of the process harness. A binary flattens them into its own arguments:
///
/// ```
/// use clap::Parser;
/// #[derive(Parser)]
/// struct Args {
///     #[command(flatten)]
///     process: momac_harness::ProcessOptions,
///     /// The binary's own options follow.
///     #[arg(long)]
///     config: Option<std::path::PathBuf>,
/// }
/// let args = Args::parse_from(["segment", "--cpu", "1", "--iox-prefix", "doc_"]);
/// let opts = args.process.named("segment");
/// assert_eq!((opts.name.as_deref(), opts.cpu, opts.iox_prefix.as_str()), (Some("segment"), Some(1), "doc_"));
/// ```
///
/// Tests use the builder instead: `ProcessOptions::new("a").prefix("t_1_").root(dir)`.
#[derive(clap::Args, Debug, Clone, PartialEq, Eq)]
pub struct ProcessOptions {
    /// Process name: the iceoryx2 node name and the name in heartbeats and stats (at most 24
    /// bytes). Defaults to the binary's own name.
    #[arg(long = "name", value_name = "NAME")]
    pub name: Option<String>,
    /// iceoryx2 prefix of every shared-memory object of this run (isolates runs and tests).
    #[arg(long = "iox-prefix", env = "MOMAC_IOX_PREFIX", default_value = DEFAULT_PREFIX, value_name = "PREFIX")]
    pub iox_prefix: String,
    /// iceoryx2 root directory for node and service files (iceoryx2's default when absent).
    #[arg(long = "iox-root", env = "MOMAC_IOX_ROOT", value_name = "DIR")]
    pub iox_root: Option<PathBuf>,
    /// Pin the process to this CPU core (a core the machine lacks: warning, runs unpinned).
    #[arg(long = "cpu", value_name = "N")]
    pub cpu: Option<usize>,
    /// Run with SCHED_FIFO at this priority, 1..=99 (not permitted: warning, normal priority).
    #[arg(long = "priority", value_name = "P", value_parser = clap::value_parser!(i32).range(1..=99))]
    pub priority: Option<i32>,
    /// Period of the heartbeat and stats messages, ms.
    #[arg(long = "stats-period-ms", env = "MOMAC_STATS_PERIOD_MS", default_value_t = 1000, value_name = "MS", value_parser = clap::value_parser!(u64).range(1..))]
    pub stats_period_ms: u64,
    /// Session folder of the run (launch sets it): the process appends its latency histograms
    /// to `DIR/hlog/<name>.<pid>.hlog` every stats period. Absent: nothing is written.
    #[arg(long = "session", env = "MOMAC_SESSION", value_name = "DIR")]
    pub session: Option<PathBuf>,
    /// Only load and check the configuration and arguments: print `NAME: configuration ok`
    /// and exit 0, or the error (file, key, line) and exit 2; nothing else happens (no
    /// iceoryx2 node, no port, no file written). launch runs every process so before a run.
    #[arg(long = "check-config")]
    pub check_config: bool,
}

impl ProcessOptions {
    /// Options for process `name` with the defaults a command line without harness flags gets
    /// (prefix and root from `MOMAC_IOX_PREFIX` / `MOMAC_IOX_ROOT` when set).
    pub fn new(name: &str) -> Self {
        Self {
            name: Some(name.to_string()),
            iox_prefix: std::env::var("MOMAC_IOX_PREFIX").unwrap_or_else(|_| DEFAULT_PREFIX.into()),
            iox_root: std::env::var_os("MOMAC_IOX_ROOT").map(PathBuf::from),
            cpu: None,
            priority: None,
            stats_period_ms: 1000,
            session: std::env::var_os("MOMAC_SESSION").map(PathBuf::from),
            check_config: false,
        }
    }

    /// Sets the name to `default` unless `--name` gave one.
    pub fn named(mut self, default: &str) -> Self {
        if self.name.is_none() {
            self.name = Some(default.to_string());
        }
        self
    }

    /// Sets the iceoryx2 prefix.
    pub fn prefix(mut self, prefix: &str) -> Self {
        self.iox_prefix = prefix.to_string();
        self
    }

    /// Sets the iceoryx2 root directory.
    pub fn root(mut self, root: impl Into<PathBuf>) -> Self {
        self.iox_root = Some(root.into());
        self
    }

    /// Pins to `core`.
    pub fn cpu(mut self, core: usize) -> Self {
        self.cpu = Some(core);
        self
    }

    /// Requests SCHED_FIFO at `priority`.
    pub fn priority(mut self, priority: i32) -> Self {
        self.priority = Some(priority);
        self
    }

    /// Sets the session folder (latency histograms go to `DIR/hlog/`).
    pub fn session(mut self, dir: impl Into<PathBuf>) -> Self {
        self.session = Some(dir.into());
        self
    }

    /// Sets the heartbeat/stats period.
    pub fn stats_period(mut self, period: Duration) -> Self {
        self.stats_period_ms = period.as_millis().max(1) as u64;
        self
    }

    /// The heartbeat/stats period.
    pub fn stats_period_duration(&self) -> Duration {
        Duration::from_millis(self.stats_period_ms)
    }

    /// The process name, checked: present, non-empty, at most [`MAX_NAME_BYTES`].
    pub fn checked_name(&self) -> Result<&str> {
        let Some(name) = self.name.as_deref() else {
            bail!("process name not set: pass --name or call ProcessOptions::named");
        };
        if name.is_empty() || name.len() > MAX_NAME_BYTES {
            bail!(
                "process name {name:?} must be 1..={MAX_NAME_BYTES} bytes (it travels in heartbeats and stats)"
            );
        }
        if let Some(p) = self.priority
            && !(1..=99).contains(&p)
        {
            bail!("{name}: --priority {p} is outside SCHED_FIFO's 1..=99");
        }
        Ok(name)
    }
}

/// Logging for a process: `tracing` to stderr, filtered by `RUST_LOG` (default `info`);
/// iceoryx2's own console logger at `warn` unless `IOX2_LOG_LEVEL` says otherwise. Calling it
/// twice is harmless.
pub fn init_logging() {
    init_logging_with(None);
}

/// [`init_logging`] with one more layer first in line, which may veto events
/// (`Layer::event_enabled`): e.g. a server's per-connection errors logged once per client.
pub fn init_logging_with(
    first: Option<Box<dyn tracing_subscriber::Layer<tracing_subscriber::Registry> + Send + Sync>>,
) {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    use tracing_subscriber::{EnvFilter, fmt};
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::registry()
        .with(first)
        .with(filter)
        .with(
            fmt::layer()
                .with_writer(std::io::stderr)
                .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr())),
        )
        .try_init();
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser, Debug)]
    struct Args {
        #[command(flatten)]
        process: ProcessOptions,
    }

    fn parse(args: &[&str]) -> Result<ProcessOptions, clap::Error> {
        let mut v = vec!["test"];
        v.extend_from_slice(args);
        Args::try_parse_from(v).map(|a| a.process)
    }

    #[test]
    fn flags_parse_and_ranges_are_enforced() {
        let o = parse(&["--cpu", "1", "--priority", "80", "--stats-period-ms", "250"]).unwrap();
        assert_eq!(
            (o.cpu, o.priority, o.stats_period_ms),
            (Some(1), Some(80), 250)
        );
        assert_eq!(o.stats_period_duration(), Duration::from_millis(250));
        assert!(parse(&["--priority", "0"]).is_err());
        assert!(parse(&["--priority", "100"]).is_err());
        assert!(parse(&["--stats-period-ms", "0"]).is_err());
        assert!(parse(&["--cpu", "-1"]).is_err());
    }

    #[test]
    fn the_name_defaults_to_the_binary_and_is_checked() {
        let o = parse(&[]).unwrap();
        assert!(o.checked_name().is_err(), "no name yet");
        assert_eq!(
            o.clone().named("segment").checked_name().unwrap(),
            "segment"
        );
        let o = parse(&["--name", "segment-2"]).unwrap().named("segment");
        assert_eq!(o.checked_name().unwrap(), "segment-2");
        let long = ProcessOptions::new("a-process-name-longer-than-24");
        let err = long.checked_name().unwrap_err().to_string();
        assert!(err.contains("1..=24 bytes"), "{err}");
        let bad = ProcessOptions::new("x").priority(0);
        assert!(
            bad.checked_name()
                .unwrap_err()
                .to_string()
                .contains("--priority 0")
        );
    }
}

/// Where a process finds its configuration: the same two flags on every binary, so `launch`
/// passes them uniformly (`--config DIR`, `--timing FILE` for the thesis's 180/60 ms).
#[derive(clap::Args, Debug, Clone, PartialEq, Eq)]
pub struct ConfigArgs {
    /// Folder holding the configuration files (robot.toml, rig.toml, controller.toml,
    /// timing.toml, serial.toml, …).
    #[arg(long = "config", default_value = "config", value_name = "DIR")]
    pub dir: PathBuf,
    /// Timing file instead of DIR/timing.toml (e.g. config/timing-thesis.toml).
    #[arg(long = "timing", value_name = "FILE")]
    pub timing: Option<PathBuf>,
}

impl ConfigArgs {
    /// The four pipeline files, the timing file overridden when asked.
    pub fn paths(&self) -> momac_types::config::ConfigPaths {
        let mut paths = momac_types::config::ConfigPaths::in_dir(&self.dir);
        if let Some(t) = &self.timing {
            paths.timing = t.clone();
        }
        paths
    }

    /// Another file of the folder (`serial.toml`, `sim.toml`, …).
    pub fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// `serial.toml` with the command line's overrides applied.
    pub fn serial(
        &self,
        overrides: &SerialArgs,
    ) -> Result<momac_types::config::SerialConfig, momac_types::config::ConfigError> {
        let mut serial = momac_types::config::load_serial(self.file("serial.toml"))?;
        if let Some(port) = &overrides.port {
            serial.port = port.clone();
        }
        if let Some(baud) = overrides.baud {
            serial.baud = baud;
        }
        Ok(serial)
    }
}

/// Overrides of `serial.toml` on the command line: the two ends of the line (`bridge`, `sim`)
/// take the same flags.
#[derive(clap::Args, Debug, Clone, PartialEq, Eq)]
pub struct SerialArgs {
    /// Serial device instead of serial.toml's `port` (`sim` creates its pty symlink there).
    #[arg(long, value_name = "PATH")]
    pub port: Option<PathBuf>,
    /// Line rate instead of serial.toml's `baud`.
    #[arg(long, value_name = "BAUD")]
    pub baud: Option<u32>,
}
