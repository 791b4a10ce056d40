//! Before anything starts: every momac process of the run loads and checks its configuration
//! with its own code — its binary, run with its command line and `--check-config` (the
//! harness flag every process binary honours: parse the arguments, load the files, exit 0, or
//! 2 with the error naming file, key and line, and nothing else) — so a bad value in a file
//! stops the run before any process was started, and launch links none of the processes'
//! libraries to know their files.

use std::io;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

use crate::launch_file::{LaunchFile, ProcessSpec};

/// The flag every momac process binary honours (`momac_harness::ProcessOptions`).
pub const CHECK_CONFIG_FLAG: &str = "--check-config";

/// What one process's check said.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Verdict {
    /// The process.
    pub name: String,
    /// `None`: its configuration loads; else what it printed when it refused (or why it
    /// could not be run).
    pub problem: Option<String>,
}

/// The command that checks `spec`'s configuration: its binary, its whole command line, the
/// check flag, the launch file's environment (launch's own `MOMAC_*` left out: no run exists
/// yet), logging at warnings so the error stands alone.
pub fn check_command(spec: &ProcessSpec, binary: &PathBuf) -> Command {
    let mut cmd = Command::new(binary);
    cmd.args(spec.command_args())
        .arg(CHECK_CONFIG_FLAG)
        .envs(spec.env.iter())
        .env("RUST_LOG", "warn")
        .env_remove("MOMAC_SESSION")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    cmd
}

/// Reads a finished check: exit 0 is a configuration that loads; anything else is a problem,
/// told by what the process printed on stderr (its `name: file:line: …` error).
pub fn verdict(name: &str, output: io::Result<Output>) -> Verdict {
    let problem = match output {
        Err(e) => Some(format!("{name}: cannot run its configuration check: {e}")),
        Ok(out) if out.status.success() => None,
        Ok(out) => {
            let said = String::from_utf8_lossy(&out.stderr);
            let said: Vec<&str> = said.lines().filter(|l| !l.trim().is_empty()).collect();
            let how = match out.status.code() {
                Some(c) => format!("exit {c}"),
                None => "killed by a signal".to_string(),
            };
            Some(if said.is_empty() {
                format!("{name}: its configuration check failed ({how}) without a word")
            } else {
                said.join("\n")
            })
        }
    };
    Verdict {
        name: name.to_string(),
        problem,
    }
}

/// Checks every momac process of `file` (those with heartbeats; another program has no
/// configuration launch knows of), all at once, and returns each one's verdict in file order.
pub fn check_all(file: &LaunchFile, binaries: &[PathBuf]) -> Vec<Verdict> {
    let running: Vec<(&ProcessSpec, io::Result<std::process::Child>)> = file
        .processes
        .iter()
        .zip(binaries)
        .filter(|(spec, _)| spec.heartbeat)
        .map(|(spec, binary)| (spec, check_command(spec, binary).spawn()))
        .collect();
    // Each child's pipes are read to the end as it is waited for; one that fills its pipe
    // meanwhile just waits for its turn.
    running
        .into_iter()
        .map(|(spec, child)| verdict(&spec.name, child.and_then(|c| c.wait_with_output())))
        .collect()
}

/// The error of a failed check: every process that refused, with what it said.
pub fn failure_message(verdicts: &[Verdict]) -> Option<String> {
    let bad: Vec<&Verdict> = verdicts.iter().filter(|v| v.problem.is_some()).collect();
    if bad.is_empty() {
        return None;
    }
    let mut msg = format!(
        "the configuration of {} cannot be used; nothing was started:",
        bad.iter()
            .map(|v| v.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    // Processes that share a file say the same thing: each problem once, with who said it.
    let mut said: Vec<(Vec<&str>, Vec<&str>)> = Vec::new();
    for v in bad {
        let prefix = format!("{}: ", v.name);
        let lines: Vec<&str> = v
            .problem
            .as_deref()
            .unwrap_or_default()
            .lines()
            .map(|l| l.strip_prefix(prefix.as_str()).unwrap_or(l))
            .collect();
        match said.iter_mut().find(|(_, l)| *l == lines) {
            Some((names, _)) => names.push(&v.name),
            None => said.push((vec![&v.name], lines)),
        }
    }
    for (names, lines) in said {
        let who = names.join(", ");
        for line in lines {
            msg.push_str(&format!("\n  {who}: {line}"));
        }
    }
    Some(msg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::ExitStatusExt;
    use std::process::ExitStatus;

    fn out(code: i32, stderr: &str) -> io::Result<Output> {
        Ok(Output {
            status: ExitStatus::from_raw(code << 8),
            stdout: Vec::new(),
            stderr: stderr.as_bytes().to_vec(),
        })
    }

    #[test]
    fn a_refusal_is_told_in_the_processes_own_words() {
        let ok = verdict("sim", out(0, "sim: configuration ok\n"));
        assert_eq!(ok.problem, None);
        let bad = verdict(
            "control",
            out(
                2,
                "\ncontrol: config/controller.toml:14: `sequencer.mode`: bad\n",
            ),
        );
        assert_eq!(
            bad.problem.as_deref(),
            Some("control: config/controller.toml:14: `sequencer.mode`: bad")
        );
        let silent = verdict("segment", out(1, ""));
        assert!(silent.problem.unwrap().contains("exit 1"));
        let missing = verdict("x", Err(io::Error::from(io::ErrorKind::NotFound)));
        assert!(missing.problem.unwrap().contains("cannot run"));
        let same = verdict(
            "sim",
            out(2, "sim: config/controller.toml:14: `sequencer.mode`: bad\n"),
        );
        let twice = failure_message(&[bad.clone(), same]).unwrap();
        assert!(
            twice.ends_with("\n  control, sim: config/controller.toml:14: `sequencer.mode`: bad"),
            "{twice}"
        );
        let msg = failure_message(&[ok.clone(), bad]).unwrap();
        assert!(
            msg.starts_with("the configuration of control cannot be used"),
            "{msg}"
        );
        assert!(
            msg.contains("\n  control: config/controller.toml:14"),
            "{msg}"
        );
        assert_eq!(failure_message(&[ok]), None);
    }

    #[test]
    fn the_check_runs_the_processes_command_line_with_the_flag() {
        let f = LaunchFile::parse(
            "t.toml",
            "[[process]]\nname = \"sim\"\nbinary = \"sh\"\nconfig = \"cfg\"\nargs = [\"--scenario\", \"s.toml\"]\nenv = { A = \"1\" }\n",
        )
        .unwrap();
        let cmd = check_command(&f.processes[0], &PathBuf::from("/bin/sh"));
        let args: Vec<_> = cmd
            .get_args()
            .map(|a| a.to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            args,
            [
                "--name",
                "sim",
                "--config",
                "cfg",
                "--scenario",
                "s.toml",
                "--check-config"
            ]
        );
        assert!(
            cmd.get_envs()
                .any(|(k, v)| k == "A" && v.is_some_and(|v| v == "1"))
        );
    }

    #[test]
    fn only_momac_processes_are_checked() {
        let f = LaunchFile::parse(
            "t.toml",
            "[[process]]\nname = \"a\"\nbinary = \"true\"\n\n[[process]]\nname = \"b\"\nbinary = \"false\"\nheartbeat = false\n",
        )
        .unwrap();
        // `true` ignores its arguments and exits 0; `false` is not a momac process: skipped.
        let v = check_all(
            &f,
            &[PathBuf::from("/bin/true"), PathBuf::from("/bin/false")],
        );
        assert_eq!(
            v,
            [Verdict {
                name: "a".into(),
                problem: None
            }]
        );
    }
}
