//! The launch file: which processes a run starts, how, and what to do when they die.
//!
//! ```toml
//! [run]
//! name = "sim"                    # the session folder is <session_dir>/<date>-<time>-<name>
//! duration_s = 0                  # 0: until Ctrl-C (or a process announces the run is done)
//!
//! [defaults]                      # any per-process key; each [[process]] may override it
//! restart = "on-failure"
//!
//! [[process]]
//! name = "sim"
//! binary = "sim"                  # beside launch (same target dir), else on PATH
//! config = "config"               # passed as --config DIR
//! cpu = 1
//! required = true                 # given up → the run ends as a failure
//! ```
//!
//! Loading is two steps: [`LaunchFile::parse`] reads and checks the values (unknown keys, bad
//! values, with their line: nothing touches the machine), [`LaunchFile::resolve`] then finds
//! the binaries and config paths and checks the cores (a missing binary is an error naming the
//! line of its `binary` key; a core the machine lacks is a warning, the process runs unpinned).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use momac_types::config::{Checker, ConfigError, Source};
use serde::Deserialize;

use crate::policy::{Restart, RestartPolicy};

/// Longest process name: the capacity of the name in heartbeats.
const MAX_NAME_BYTES: usize = momac_harness::MAX_NAME_BYTES;

/// The `[run]` table: what applies to the whole run.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRun {
    name: Option<String>,
    duration_s: Option<f64>,
    session_dir: Option<PathBuf>,
    iox_prefix: Option<String>,
    heartbeat_period_ms: Option<u64>,
    status_period_ms: Option<u64>,
    status_lines_period_ms: Option<u64>,
    stop_grace_ms: Option<u64>,
    end_on_done: Option<bool>,
}

/// Per-process keys; every one is optional in `[defaults]`, and `name`/`binary` are required
/// in each `[[process]]` after merging.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProcess {
    name: Option<String>,
    binary: Option<String>,
    subcommand: Option<String>,
    args: Option<Vec<String>>,
    config: Option<PathBuf>,
    timing: Option<PathBuf>,
    env: Option<BTreeMap<String, String>>,
    cpu: Option<i64>,
    priority: Option<i64>,
    restart: Option<Restart>,
    restart_delay_ms: Option<u64>,
    max_restart_delay_ms: Option<u64>,
    max_restarts: Option<u32>,
    restart_window_s: Option<f64>,
    health_timeout_ms: Option<u64>,
    ready_timeout_ms: Option<u64>,
    heartbeat: Option<bool>,
    wait_ready: Option<bool>,
    required: Option<bool>,
    terminal: Option<bool>,
}

impl RawProcess {
    /// `self`, with unset keys taken from `defaults`.
    fn or(self, d: &RawProcess) -> RawProcess {
        let env = match (&d.env, self.env) {
            (Some(base), Some(own)) => {
                let mut all = base.clone();
                all.extend(own);
                Some(all)
            }
            (base, own) => own.or_else(|| base.clone()),
        };
        RawProcess {
            name: self.name.or_else(|| d.name.clone()),
            binary: self.binary.or_else(|| d.binary.clone()),
            subcommand: self.subcommand.or_else(|| d.subcommand.clone()),
            args: self.args.or_else(|| d.args.clone()),
            config: self.config.or_else(|| d.config.clone()),
            timing: self.timing.or_else(|| d.timing.clone()),
            env,
            cpu: self.cpu.or(d.cpu),
            priority: self.priority.or(d.priority),
            restart: self.restart.or(d.restart),
            restart_delay_ms: self.restart_delay_ms.or(d.restart_delay_ms),
            max_restart_delay_ms: self.max_restart_delay_ms.or(d.max_restart_delay_ms),
            max_restarts: self.max_restarts.or(d.max_restarts),
            restart_window_s: self.restart_window_s.or(d.restart_window_s),
            health_timeout_ms: self.health_timeout_ms.or(d.health_timeout_ms),
            ready_timeout_ms: self.ready_timeout_ms.or(d.ready_timeout_ms),
            heartbeat: self.heartbeat.or(d.heartbeat),
            wait_ready: self.wait_ready.or(d.wait_ready),
            required: self.required.or(d.required),
            terminal: self.terminal.or(d.terminal),
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    run: Option<RawRun>,
    defaults: Option<RawProcess>,
    #[serde(default)]
    process: Vec<RawProcess>,
}

/// What applies to the whole run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSettings {
    /// Name of the run (the session folder's suffix).
    pub name: String,
    /// Stop after this long; `None`: until Ctrl-C or a process announces the run is done.
    pub duration: Option<Duration>,
    /// Parent folder of the session folders.
    pub session_dir: PathBuf,
    /// iceoryx2 prefix of every shared-memory object of the run.
    pub iox_prefix: String,
    /// Heartbeat and stats period of every process.
    pub heartbeat_period: Duration,
    /// Live status refresh period on a terminal.
    pub status_period: Duration,
    /// Period of the plain status lines when stdout is not a terminal (a log file).
    pub status_lines_period: Duration,
    /// SIGTERM → SIGKILL grace when stopping a process.
    pub stop_grace: Duration,
    /// End the run when a process announces it is done.
    pub end_on_done: bool,
}

/// One process of the run, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessSpec {
    /// Its name (iceoryx2 node name, heartbeat name, log file name).
    pub name: String,
    /// The binary as written (`bridge`, `./x`, `/usr/bin/y`).
    pub binary: String,
    /// The binary's subcommand, first on its command line, before every flag (`momac jog`).
    pub subcommand: Option<String>,
    /// Arguments after those launch adds (`--name`, `--config`, `--timing`, core, priority).
    pub args: Vec<String>,
    /// `--config DIR`.
    pub config: Option<PathBuf>,
    /// `--timing FILE`.
    pub timing: Option<PathBuf>,
    /// Extra environment.
    pub env: BTreeMap<String, String>,
    /// Core to pin to (as written; [`LaunchFile::resolve`] drops a core the machine lacks).
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority, 1..=99.
    pub priority: Option<i32>,
    /// What to do when it dies.
    pub policy: RestartPolicy,
    /// No heartbeat for this long (once up) → killed and restarted: a hang is a crash.
    pub health_timeout: Duration,
    /// No ready heartbeat this long after the start → killed and restarted.
    pub ready_timeout: Duration,
    /// A momac process (heartbeats, harness flags); `false` for any other program: it is up
    /// once spawned and has no health check.
    pub heartbeat: bool,
    /// Start the next process only once this one is up.
    pub wait_ready: bool,
    /// The run cannot do without it: when it is given up, the run ends as a failure.
    pub required: bool,
    /// It gets launch's terminal (stdin and stdout; stderr still goes to its log) as the
    /// terminal's foreground process group, launch's status and log lines go to `launch.log`
    /// only, and its end ends the run. At most one process has it.
    pub terminal: bool,
}

impl ProcessSpec {
    /// The harness flags launch gives a momac process before its own `args` (`--name`,
    /// `--cpu`, `--priority`, `--config`, `--timing`); none for another program.
    pub fn harness_args(&self) -> Vec<String> {
        let mut args = Vec::new();
        if !self.heartbeat {
            return args;
        }
        args.extend(["--name".to_string(), self.name.clone()]);
        if let Some(c) = self.cpu {
            args.extend(["--cpu".to_string(), c.to_string()]);
        }
        if let Some(p) = self.priority {
            args.extend(["--priority".to_string(), p.to_string()]);
        }
        if let Some(d) = &self.config {
            args.extend(["--config".to_string(), d.display().to_string()]);
        }
        if let Some(f) = &self.timing {
            args.extend(["--timing".to_string(), f.display().to_string()]);
        }
        args
    }

    /// Its whole command line after the binary: the subcommand, [`ProcessSpec::harness_args`],
    /// then `args`.
    pub fn command_args(&self) -> Vec<String> {
        let mut args: Vec<String> = self.subcommand.iter().cloned().collect();
        args.extend(self.harness_args());
        args.extend(self.args.iter().cloned());
        args
    }
}

/// A validated launch file.
#[derive(Debug, Clone)]
pub struct LaunchFile {
    /// The file.
    pub path: PathBuf,
    /// Its text, as read (copied into the session folder).
    pub text: String,
    /// Run settings.
    pub run: RunSettings,
    /// Processes in start order.
    pub processes: Vec<ProcessSpec>,
}

/// A [`LaunchFile`] whose binaries were found and cores checked.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// Binary path of each process, in the order of [`LaunchFile::processes`].
    pub binaries: Vec<PathBuf>,
    /// Things that were adjusted, each saying what was done instead.
    pub warnings: Vec<String>,
}

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= MAX_NAME_BYTES
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

impl LaunchFile {
    /// Reads and validates a launch file.
    pub fn load(path: impl AsRef<Path>) -> Result<LaunchFile, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| {
            ConfigError::whole_file(path, format!("cannot read the launch file: {e}"))
        })?;
        Self::parse(path, &text)
    }

    /// Validates a launch file's text: types, unknown keys, ranges, names. Every problem names
    /// its key and line.
    pub fn parse(path: impl AsRef<Path>, text: &str) -> Result<LaunchFile, ConfigError> {
        let source = Source::from_text(path.as_ref(), text);
        let source = &source;
        let raw: RawFile = source.parse()?;
        let mut c = Checker::default();
        let run = raw.run.unwrap_or(RawRun {
            name: None,
            duration_s: None,
            session_dir: None,
            iox_prefix: None,
            heartbeat_period_ms: None,
            status_period_ms: None,
            status_lines_period_ms: None,
            stop_grace_ms: None,
            end_on_done: None,
        });
        let default_name = source
            .path()
            .file_stem()
            .map_or("run".into(), |s| s.to_string_lossy().into_owned());
        let name = run.name.unwrap_or(default_name);
        c.require(valid_name(&name), "run.name", || {
            format!("{name:?}: use 1..={MAX_NAME_BYTES} letters, digits, '-' or '_'")
        });
        let duration_s = run.duration_s.unwrap_or(0.0);
        c.require(
            duration_s.is_finite() && duration_s >= 0.0,
            "run.duration_s",
            || format!("must be a finite number ≥ 0 s, 0 meaning until Ctrl-C (got {duration_s})"),
        );
        let iox_prefix = run
            .iox_prefix
            .unwrap_or(momac_harness::DEFAULT_PREFIX.into());
        c.require(
            !iox_prefix.is_empty()
                && iox_prefix.len() <= 32
                && iox_prefix
                    .chars()
                    .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-'),
            "run.iox_prefix",
            || format!("{iox_prefix:?}: use 1..=32 letters, digits, '_' or '-'"),
        );
        let heartbeat_ms = run.heartbeat_period_ms.unwrap_or(500);
        c.require(
            (10..=10_000).contains(&heartbeat_ms),
            "run.heartbeat_period_ms",
            || format!("must be 10..=10000 ms (got {heartbeat_ms})"),
        );
        let status_ms = run.status_period_ms.unwrap_or(1000);
        c.require(
            (100..=600_000).contains(&status_ms),
            "run.status_period_ms",
            || format!("must be 100..=600000 ms (got {status_ms})"),
        );
        let lines_ms = run.status_lines_period_ms.unwrap_or(5000);
        c.require(
            (100..=600_000).contains(&lines_ms),
            "run.status_lines_period_ms",
            || format!("must be 100..=600000 ms (got {lines_ms})"),
        );
        let grace_ms = run.stop_grace_ms.unwrap_or(2000);
        c.require(
            (1..=60_000).contains(&grace_ms),
            "run.stop_grace_ms",
            || format!("must be 1..=60000 ms (got {grace_ms})"),
        );
        let run_settings = RunSettings {
            name,
            duration: (duration_s.is_finite() && duration_s > 0.0)
                .then(|| Duration::from_secs_f64(duration_s)),
            session_dir: run.session_dir.unwrap_or_else(|| "sessions".into()),
            iox_prefix,
            heartbeat_period: ms(heartbeat_ms),
            status_period: ms(status_ms),
            status_lines_period: ms(lines_ms),
            stop_grace: ms(grace_ms),
            end_on_done: run.end_on_done.unwrap_or(true),
        };

        let defaults = raw.defaults.unwrap_or_default();
        if defaults.name.is_some() {
            c.problem("defaults.name", "each process names itself; remove it here");
        }
        c.require(!raw.process.is_empty(), "process", || {
            "no [[process]]: a launch file starts at least one".into()
        });
        let mut processes = Vec::new();
        for (i, p) in raw.process.into_iter().enumerate() {
            let key = |k: &str| format!("process[{i}].{k}");
            let p = p.or(&defaults);
            let name = p.name.clone().unwrap_or_default();
            if p.name.is_none() {
                c.problem(&format!("process[{i}]"), "missing `name`");
            } else {
                c.require(valid_name(&name), &key("name"), || {
                    format!("{name:?}: use 1..={MAX_NAME_BYTES} letters, digits, '-' or '_'")
                });
            }
            if name == "launch" {
                c.problem(
                    &key("name"),
                    "\"launch\" is launch's own node name; choose another",
                );
            }
            if processes.iter().any(|q: &ProcessSpec| q.name == name) {
                c.problem(
                    &key("name"),
                    format!("{name:?} is already the name of a process"),
                );
            }
            let binary = p.binary.clone().unwrap_or_default();
            if p.binary.is_none() {
                c.problem(&format!("process[{i}]"), "missing `binary`");
            } else {
                c.require(!binary.is_empty(), &key("binary"), || "is empty".into());
            }
            if let Some(sub) = &p.subcommand {
                c.require(
                    !sub.is_empty() && !sub.starts_with('-') && !sub.contains(char::is_whitespace),
                    &key("subcommand"),
                    || format!("{sub:?}: one word, not a flag (`jog` for `momac jog`)"),
                );
            }
            let cpu = match p.cpu {
                Some(v) if v < 0 => {
                    c.problem(&key("cpu"), format!("must be a core number ≥ 0 (got {v})"));
                    None
                }
                v => v.map(|v| v as usize),
            };
            let priority = match p.priority {
                Some(v) if !(1..=99).contains(&v) => {
                    c.problem(
                        &key("priority"),
                        format!("SCHED_FIFO priorities are 1..=99 (got {v})"),
                    );
                    None
                }
                v => v.map(|v| v as i32),
            };
            let delay_ms = p.restart_delay_ms.unwrap_or(20);
            let max_delay_ms = p.max_restart_delay_ms.unwrap_or(5_000);
            c.require(
                delay_ms <= max_delay_ms,
                &key(if p.max_restart_delay_ms.is_some() { "max_restart_delay_ms" } else { "restart_delay_ms" }),
                || format!("restart_delay_ms ({delay_ms}) must not exceed max_restart_delay_ms ({max_delay_ms})"),
            );
            let window_s = p.restart_window_s.unwrap_or(60.0);
            c.above(&key("restart_window_s"), window_s, 0.0, "s");
            let heartbeat = p.heartbeat.unwrap_or(true);
            let health_ms = p.health_timeout_ms.unwrap_or(4 * heartbeat_ms);
            if heartbeat {
                c.require(health_ms > heartbeat_ms, &key("health_timeout_ms"), || {
                    format!(
                        "must exceed the heartbeat period ({heartbeat_ms} ms), or every process looks hung (got {health_ms})"
                    )
                });
            }
            let ready_ms = p.ready_timeout_ms.unwrap_or(10_000);
            c.require(ready_ms > 0, &key("ready_timeout_ms"), || {
                "must be > 0 ms".into()
            });
            let env = p.env.clone().unwrap_or_default();
            for k in env.keys() {
                c.require(
                    !k.is_empty() && !k.contains('=') && !k.contains('\0'),
                    &key("env"),
                    || format!("{k:?} is not an environment variable name"),
                );
                c.require(!k.starts_with("MOMAC_"), &key("env"), || {
                    format!("{k} is set by launch itself (use [run] or the process keys)")
                });
            }
            processes.push(ProcessSpec {
                name,
                binary,
                subcommand: p.subcommand,
                args: p.args.unwrap_or_default(),
                config: p.config,
                timing: p.timing,
                env,
                cpu,
                priority,
                policy: RestartPolicy {
                    restart: p.restart.unwrap_or(Restart::OnFailure),
                    delay: ms(delay_ms),
                    max_delay: ms(max_delay_ms),
                    max_restarts: p.max_restarts.unwrap_or(5),
                    window: Duration::from_secs_f64(if window_s.is_finite() && window_s > 0.0 {
                        window_s
                    } else {
                        1.0
                    }),
                },
                health_timeout: ms(health_ms),
                ready_timeout: ms(ready_ms),
                heartbeat,
                wait_ready: p.wait_ready.unwrap_or(true),
                required: p.required.unwrap_or(false),
                terminal: p.terminal.unwrap_or(false),
            });
        }
        let terminals: Vec<usize> = (0..processes.len())
            .filter(|&i| processes[i].terminal)
            .collect();
        if let [first, second, ..] = terminals[..] {
            c.problem(
                &format!("process[{second}].terminal"),
                format!(
                    "only one process can have the terminal, and {:?} has it already",
                    processes[first].name
                ),
            );
        }
        c.finish(source, || LaunchFile {
            path: source.path().to_path_buf(),
            text: text.to_string(),
            run: run_settings,
            processes,
        })
    }

    /// Finds every binary (a path containing `/` as is; a bare name in `beside`, else on
    /// `PATH`), checks config paths exist, and drops cores this machine does not offer (with a
    /// warning). `available_cores` are the cores this process may run on.
    pub fn resolve(
        &mut self,
        beside: Option<&Path>,
        available_cores: &[usize],
    ) -> Result<Resolved, ConfigError> {
        let source = Source::from_text(&self.path, self.text.clone());
        let source = &source;
        let mut c = Checker::default();
        let mut binaries = Vec::new();
        let mut warnings = Vec::new();
        for (i, p) in self.processes.iter_mut().enumerate() {
            let key = |k: &str| format!("process[{i}].{k}");
            match find_binary(&p.binary, beside) {
                Some(b) => binaries.push(b),
                None => {
                    let wherever = match beside {
                        Some(dir) => format!("not beside launch ({}) nor on PATH", dir.display()),
                        None => "not found on PATH".into(),
                    };
                    c.problem(
                        &key("binary"),
                        format!(
                            "{:?}: {wherever}{}",
                            p.binary,
                            if p.binary.contains('/') {
                                ""
                            } else {
                                " (build it: cargo build --release)"
                            }
                        ),
                    );
                    binaries.push(PathBuf::new());
                }
            }
            if let Some(dir) = &p.config {
                c.require(dir.is_dir(), &key("config"), || {
                    format!("{} is not a folder", dir.display())
                });
            }
            if let Some(f) = &p.timing {
                c.require(f.is_file(), &key("timing"), || {
                    format!("{} is not a file", f.display())
                });
            }
            if let Some(core) = p.cpu
                && !available_cores.contains(&core)
            {
                let line = source
                    .line_of_key(&key("cpu"))
                    .map_or(String::new(), |l| format!(":{l}"));
                warnings.push(format!(
                    "{}{line}: `{}`: core {core} is not available on this machine (cores {:?}); running {} unpinned",
                    source.path().display(),
                    key("cpu"),
                    available_cores,
                    p.name
                ));
                p.cpu = None;
            }
        }
        c.finish(source, || Resolved { binaries, warnings })
    }
}

/// A binary by the rules of [`LaunchFile::resolve`].
pub fn find_binary(binary: &str, beside: Option<&Path>) -> Option<PathBuf> {
    let is_exe = |p: &Path| {
        use std::os::unix::fs::PermissionsExt;
        p.metadata()
            .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
    };
    if binary.contains('/') {
        let p = PathBuf::from(binary);
        return is_exe(&p).then_some(p);
    }
    if let Some(dir) = beside {
        let p = dir.join(binary);
        if is_exe(&p) {
            return Some(p);
        }
    }
    std::env::var_os("PATH").and_then(|path| {
        std::env::split_paths(&path)
            .map(|d| d.join(binary))
            .find(|p| is_exe(p))
    })
}

/// The cores this process may run on (its affinity mask).
pub fn available_cores() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is a valid (empty) set for sched_getaffinity to fill.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: pid 0 is this thread; `set` is valid for the size given.
    let ok =
        unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) }
            == 0;
    if !ok {
        return (0..std::thread::available_parallelism().map_or(1, |n| n.get())).collect();
    }
    // SAFETY: CPU_ISSET reads the set within its fixed size.
    (0..libc::CPU_SETSIZE as usize)
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<LaunchFile, ConfigError> {
        LaunchFile::parse("test.toml", text)
    }

    const GOOD: &str = r#"
[run]
name = "t"
duration_s = 2.5

[defaults]
restart = "always"
env = { RUST_LOG = "info" }

[[process]]
name = "sim"
binary = "sim"
cpu = 1

[[process]]
name = "bridge"
binary = "bridge"
restart = "on-failure"
env = { EXTRA = "1" }
max_restarts = 3
"#;

    #[test]
    fn defaults_merge_into_each_process() {
        let f = parse(GOOD).unwrap();
        assert_eq!(f.run.duration, Some(Duration::from_millis(2500)));
        assert_eq!(f.processes.len(), 2);
        assert_eq!(f.processes[0].policy.restart, Restart::Always);
        assert_eq!(f.processes[1].policy.restart, Restart::OnFailure);
        assert_eq!(f.processes[1].policy.max_restarts, 3);
        assert_eq!(f.processes[1].env.len(), 2, "defaults' env and its own");
        assert_eq!(f.processes[0].cpu, Some(1));
        assert_eq!(f.processes[0].health_timeout, 4 * f.run.heartbeat_period);
    }

    #[test]
    fn an_unknown_key_names_its_line() {
        let text = GOOD.replace("cpu = 1", "cpu = 1\nrestrat = \"never\"");
        let e = parse(&text).unwrap_err();
        let p = &e.problems[0];
        assert_eq!(p.line, Some(14), "{e}");
        assert!(p.message.contains("restrat"), "{e}");
    }

    #[test]
    fn bad_values_name_key_and_line() {
        let text = GOOD.replace(
            "max_restarts = 3",
            "max_restarts = 3\npriority = 120\ncpu = -2",
        );
        let e = parse(&text).unwrap_err();
        assert!(e.mentions("process[1].priority"), "{e}");
        assert!(e.mentions("process[1].cpu"), "{e}");
        let s = e.to_string();
        assert!(s.contains("test.toml:22"), "{s}");
        let e = parse(&GOOD.replace("restart = \"on-failure\"", "restart = \"sometimes\""))
            .unwrap_err();
        assert!(e.to_string().contains("test.toml:18"), "{e}");
    }

    #[test]
    fn duplicate_names_and_a_short_health_timeout_are_errors() {
        let text = GOOD.replace(
            "name = \"bridge\"",
            "name = \"sim\"\nhealth_timeout_ms = 100",
        );
        let e = parse(&text).unwrap_err();
        assert!(e.mentions("process[1].name"), "{e}");
        assert!(e.mentions("process[1].health_timeout_ms"), "{e}");
    }

    #[test]
    fn missing_binaries_are_errors_and_missing_cores_warnings() {
        let mut f =
            parse(&GOOD.replace("\"bridge\"\nrestart", "\"no-such-binary-x\"\nrestart")).unwrap();
        let dir = std::env::temp_dir().join(format!("momac-lf-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let sim = dir.join("sim");
        std::fs::write(&sim, "#!/bin/sh\n").unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&sim, std::fs::Permissions::from_mode(0o755)).unwrap();
        let e = f.resolve(Some(&dir), &[0]).unwrap_err();
        assert!(e.mentions("process[1].binary"), "{e}");
        assert!(e.to_string().contains("no-such-binary-x"), "{e}");
        let mut f = parse(&GOOD.replace("\"bridge\"\nrestart", "\"sh\"\nrestart")).unwrap();
        let r = f.resolve(Some(&dir), &[0]).unwrap();
        assert_eq!(r.binaries[0], sim);
        assert!(r.binaries[1].ends_with("sh"));
        assert_eq!(r.warnings.len(), 1);
        assert!(
            r.warnings[0].contains("core 1") && r.warnings[0].contains("unpinned"),
            "{:?}",
            r.warnings
        );
        assert_eq!(f.processes[0].cpu, None);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn required_defaults_to_false_and_merges_from_defaults() {
        let f = parse(GOOD).unwrap();
        assert!(f.processes.iter().all(|p| !p.required));
        let f = parse(&GOOD.replace(
            "restart = \"always\"",
            "restart = \"always\"\nrequired = true",
        ))
        .unwrap();
        assert!(f.processes.iter().all(|p| p.required));
        let f = parse(&GOOD.replace("cpu = 1", "cpu = 1\nrequired = true")).unwrap();
        assert_eq!(
            f.processes.iter().map(|p| p.required).collect::<Vec<_>>(),
            [true, false]
        );
        let e = parse(&GOOD.replace("cpu = 1", "cpu = 1\nrequired = \"yes\"")).unwrap_err();
        assert!(e.to_string().contains("test.toml:14"), "{e}");
    }

    #[test]
    fn the_command_line_puts_the_harness_flags_first() {
        let mut f = parse(GOOD).unwrap();
        f.processes[0].args = vec!["--scenario".into(), "x.toml".into()];
        f.processes[0].config = Some("config".into());
        assert_eq!(
            f.processes[0].command_args(),
            [
                "--name",
                "sim",
                "--cpu",
                "1",
                "--config",
                "config",
                "--scenario",
                "x.toml"
            ]
        );
        f.processes[0].heartbeat = false;
        assert_eq!(f.processes[0].command_args(), ["--scenario", "x.toml"]);
    }

    #[test]
    fn a_subcommand_comes_before_every_flag() {
        let mut f = parse(&GOOD.replace("cpu = 1", "cpu = 1\nsubcommand = \"jog\"")).unwrap();
        f.processes[0].args = vec!["--keys".into(), "k.txt".into()];
        assert_eq!(
            f.processes[0].command_args(),
            ["jog", "--name", "sim", "--cpu", "1", "--keys", "k.txt"]
        );
        assert_eq!(f.processes[1].subcommand, None);
        for bad in ["\"\"", "\"--jog\"", "\"jog now\""] {
            let e = parse(&GOOD.replace("cpu = 1", &format!("cpu = 1\nsubcommand = {bad}")))
                .unwrap_err();
            assert!(e.to_string().contains("process[0].subcommand"), "{e}");
        }
    }

    #[test]
    fn at_most_one_process_has_the_terminal() {
        let f = parse(GOOD).unwrap();
        assert!(f.processes.iter().all(|p| !p.terminal));
        let f =
            parse(&GOOD.replace("max_restarts = 3", "max_restarts = 3\nterminal = true")).unwrap();
        assert_eq!(
            f.processes.iter().map(|p| p.terminal).collect::<Vec<_>>(),
            [false, true]
        );
        let e = parse(&GOOD.replace(
            "restart = \"always\"",
            "restart = \"always\"\nterminal = true",
        ))
        .unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("process[1].terminal")
                && text
                    .contains("only one process can have the terminal, and \"sim\" has it already"),
            "{text}"
        );
    }

    #[test]
    fn an_empty_file_says_what_is_missing() {
        let e = parse("").unwrap_err();
        assert!(e.mentions("process"), "{e}");
    }
}
