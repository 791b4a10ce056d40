//! One child process: spawned in its own process group, watched through a pidfd (readable the
//! moment it dies, so launch reaps it at once and never leaves a zombie), signalled as a group.

use std::fs::File;
use std::io::{self, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::policy::Death;

/// What to run.
#[derive(Debug, Clone)]
pub struct SpawnSpec {
    /// The binary.
    pub binary: PathBuf,
    /// Its arguments.
    pub args: Vec<String>,
    /// Environment added to launch's own.
    pub env: Vec<(String, String)>,
    /// stdout and stderr are appended here.
    pub log: PathBuf,
    /// Pin before exec (for programs that are not momac processes; momac processes pin
    /// themselves from `--cpu` and report it).
    pub pin_core: Option<usize>,
    /// Give it launch's terminal: stdin and stdout inherited (stderr still to the log), and
    /// its process group made the terminal's foreground (so it may read keys and set the
    /// terminal's modes, and the terminal's Ctrl-C reaches it rather than launch).
    pub terminal: bool,
}

/// Makes launch's own process group the foreground of its terminal again, after the child
/// that had it ended (so the terminal's Ctrl-C reaches launch). Does nothing when stdin is no
/// terminal. SIGTTOU is ignored meanwhile: launch is a background group until the call.
pub fn reclaim_terminal() {
    // SAFETY: isatty, signal, getpgrp and tcsetpgrp take plain values; the previous SIGTTOU
    // disposition is put back.
    unsafe {
        if libc::isatty(libc::STDIN_FILENO) != 1 {
            return;
        }
        let previous = libc::signal(libc::SIGTTOU, libc::SIG_IGN);
        libc::tcsetpgrp(libc::STDIN_FILENO, libc::getpgrp());
        libc::signal(libc::SIGTTOU, previous);
    }
}

/// A running (or just ended, not yet reaped) child.
#[derive(Debug)]
pub struct Child {
    child: std::process::Child,
    pidfd: OwnedFd,
    usage_at_exit: Option<ExitUsage>,
    /// How it ended, once reaped (std's `Child` never sees the reaping `wait4` did).
    death: Option<Death>,
}

/// What a reaped child used over its life, from `wait4`'s resource usage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ExitUsage {
    /// User + system CPU time, every thread (µs resolution).
    pub cpu: Duration,
    /// Peak resident set size, KiB (`ru_maxrss`).
    pub peak_rss_kib: u64,
}

fn pidfd_open(pid: u32) -> io::Result<OwnedFd> {
    // SAFETY: pidfd_open takes a pid and flags and returns a new fd or −1.
    let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid as libc::pid_t, 0) };
    if fd < 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: the syscall returned a fresh fd that nothing else owns.
    Ok(unsafe { OwnedFd::from_raw_fd(fd as RawFd) })
}

impl Child {
    /// Spawns `spec`: its own process group (Ctrl-C on the terminal reaches launch only,
    /// which stops the children in order), `PR_SET_PDEATHSIG = SIGTERM` (if launch itself is
    /// killed, its children stop instead of running on unsupervised), stdin from /dev/null,
    /// stdout and stderr appended to the log file (or, with [`SpawnSpec::terminal`], launch's
    /// terminal as stdin and stdout).
    pub fn spawn(spec: &SpawnSpec) -> io::Result<Child> {
        let log = File::options().create(true).append(true).open(&spec.log)?;
        let log_err = log.try_clone()?;
        let mut cmd = Command::new(&spec.binary);
        cmd.args(&spec.args)
            .envs(spec.env.iter().map(|(k, v)| (k, v)))
            .stderr(log_err)
            .process_group(0);
        if spec.terminal {
            cmd.stdin(Stdio::inherit()).stdout(Stdio::inherit());
        } else {
            cmd.stdin(Stdio::null()).stdout(log);
        }
        let terminal = spec.terminal;
        // SAFETY: getpid is async-signal-safe; read in the parent before fork.
        let parent = unsafe { libc::getpid() };
        let core = spec.pin_core;
        // SAFETY: the closure runs between fork and exec and only makes async-signal-safe
        // system calls (prctl, getppid, sched_setaffinity, sigprocmask; isatty, signal,
        // tcsetpgrp for the terminal's child) on stack data.
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(
                    libc::PR_SET_PDEATHSIG,
                    libc::SIGTERM as libc::c_ulong,
                    0,
                    0,
                    0,
                ) != 0
                {
                    return Err(io::Error::last_os_error());
                }
                // Launch died between fork and prctl: the signal will never come; stop now.
                if libc::getppid() != parent {
                    return Err(io::Error::other("launch exited during spawn"));
                }
                let mut empty: libc::sigset_t = std::mem::zeroed();
                libc::sigemptyset(&mut empty);
                libc::sigprocmask(libc::SIG_SETMASK, &empty, std::ptr::null_mut());
                if let Some(c) = core {
                    let mut set: libc::cpu_set_t = std::mem::zeroed();
                    libc::CPU_SET(c, &mut set);
                    libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
                }
                // Its own group (set before this closure runs) becomes the terminal's
                // foreground; from a background group that takes SIGTTOU ignored.
                if terminal && libc::isatty(libc::STDIN_FILENO) == 1 {
                    let previous = libc::signal(libc::SIGTTOU, libc::SIG_IGN);
                    libc::tcsetpgrp(libc::STDIN_FILENO, libc::getpid());
                    libc::signal(libc::SIGTTOU, previous);
                }
                Ok(())
            });
        }
        let child = cmd.spawn()?;
        let pidfd = match pidfd_open(child.id()) {
            Ok(fd) => fd,
            Err(e) => {
                let mut child = child;
                let _ = child.kill();
                let _ = child.wait();
                return Err(e);
            }
        };
        Ok(Child {
            child,
            pidfd,
            usage_at_exit: None,
            death: None,
        })
    }

    /// Its pid (also its process group id).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The pidfd: readable once the child has ended.
    pub fn pidfd(&self) -> RawFd {
        self.pidfd.as_raw_fd()
    }

    /// Reaps the child if it ended: how it ended, or `None` while it runs. Reaped with
    /// `wait4`, whose resource usage holds the CPU time it used and its peak resident memory
    /// ([`Child::usage_at_exit`]), figures that are gone once it is reaped.
    pub fn try_reap(&mut self) -> io::Result<Option<Death>> {
        if let Some(death) = self.death {
            return Ok(Some(death));
        }
        let mut status: libc::c_int = 0;
        // SAFETY: rusage is plain data for wait4 to fill.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: wait4 on our own child's pid with WNOHANG; both pointers are to locals.
        let r = unsafe {
            libc::wait4(
                self.pid() as libc::pid_t,
                &mut status,
                libc::WNOHANG,
                &mut usage,
            )
        };
        if r == 0 {
            return Ok(None);
        }
        if r < 0 {
            return Err(io::Error::last_os_error());
        }
        let time = |t: libc::timeval| {
            Duration::from_secs(t.tv_sec.max(0) as u64)
                + Duration::from_micros(t.tv_usec.max(0) as u64)
        };
        self.usage_at_exit = Some(ExitUsage {
            cpu: time(usage.ru_utime) + time(usage.ru_stime),
            // Linux gives ru_maxrss in KiB.
            peak_rss_kib: usage.ru_maxrss.max(0) as u64,
        });
        let status = std::process::ExitStatus::from_raw(status);
        let death = match (status.code(), status.signal()) {
            (Some(code), _) => Death::Exited(code),
            (None, Some(sig)) => Death::Signaled(sig),
            (None, None) => Death::Exited(-1),
        };
        self.death = Some(death);
        Ok(Some(death))
    }

    /// What it used over its life, once [`Child::try_reap`] has reaped it; `None` before.
    pub fn usage_at_exit(&self) -> Option<ExitUsage> {
        self.usage_at_exit
    }

    /// Sends `sig` to the child's whole process group (helpers it started go too). A group
    /// already gone is not an error.
    pub fn signal(&self, sig: i32) {
        // SAFETY: kill with a negative pid signals that process group; no memory involved.
        unsafe { libc::kill(-(self.pid() as libc::pid_t), sig) };
    }
}

/// Appends a marker line to a child's log before each start, so one file tells every
/// incarnation apart.
pub fn mark_log(log: &Path, line: &str) -> io::Result<()> {
    let mut f = File::options().create(true).append(true).open(log)?;
    writeln!(f, "===== {line} =====")
}

/// The last non-empty line of a log (the reason a process gave when it died), at most 300
/// bytes of it.
pub fn last_line(log: &Path) -> Option<String> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = File::open(log).ok()?;
    let len = f.metadata().ok()?.len();
    let start = len.saturating_sub(4096);
    f.seek(SeekFrom::Start(start)).ok()?;
    let mut buf = Vec::new();
    f.read_to_end(&mut buf).ok()?;
    let text = String::from_utf8_lossy(&buf);
    let line = text
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with("====="))?;
    let mut end = line.len().min(300);
    while !line.is_char_boundary(end) {
        end -= 1;
    }
    Some(line[..end].to_string())
}

/// Waits up to `timeout` for any of `fds` to become readable; the indices of those that are.
pub fn wait_readable(fds: &[RawFd], timeout: std::time::Duration) -> io::Result<Vec<usize>> {
    let mut pfds: Vec<libc::pollfd> = fds
        .iter()
        .map(|&fd| libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: `pfds` is a valid array of its length; `ts` is a valid timespec; no sigmask.
    let n = unsafe {
        libc::ppoll(
            pfds.as_mut_ptr(),
            pfds.len() as libc::nfds_t,
            &ts,
            std::ptr::null(),
        )
    };
    if n < 0 {
        let e = io::Error::last_os_error();
        if e.kind() == io::ErrorKind::Interrupted {
            return Ok(Vec::new());
        }
        return Err(e);
    }
    Ok(pfds
        .iter()
        .enumerate()
        .filter(|(_, p)| p.revents != 0)
        .map(|(i, _)| i)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    fn spec(dir: &Path, script: &str) -> SpawnSpec {
        SpawnSpec {
            binary: "/bin/sh".into(),
            args: vec!["-c".into(), script.into()],
            env: vec![("MOMAC_TEST_X".into(), "42".into())],
            log: dir.join("child.log"),
            pin_core: Some(0),
            terminal: false,
        }
    }

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("momac-child-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn exit_codes_reach_us_through_the_pidfd_and_the_log_keeps_output() {
        let d = dir("exit");
        let s = spec(&d, "echo hello $MOMAC_TEST_X; echo 'it broke' >&2; exit 3");
        mark_log(&s.log, "start 1").unwrap();
        let mut c = Child::spawn(&s).unwrap();
        let t = Instant::now();
        let ready = wait_readable(&[c.pidfd()], Duration::from_secs(5)).unwrap();
        assert_eq!(ready, vec![0]);
        assert!(t.elapsed() < Duration::from_secs(5));
        assert_eq!(c.try_reap().unwrap(), Some(Death::Exited(3)));
        let log = std::fs::read_to_string(&s.log).unwrap();
        assert!(log.contains("hello 42"), "{log}");
        assert_eq!(last_line(&s.log).as_deref(), Some("it broke"));
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn the_cpu_and_memory_a_child_used_come_with_its_reaping() {
        let d = dir("cpu");
        // A shell loop of builtins only (no `date` to fork, whose CPU would be its children's)
        // burns its own CPU for a few hundred ms, then exits.
        let s = spec(&d, "i=0; while [ $i -lt 200000 ]; do i=$((i + 1)); done");
        let t = std::time::Instant::now();
        let mut c = Child::spawn(&s).unwrap();
        assert_eq!(c.usage_at_exit(), None);
        wait_readable(&[c.pidfd()], Duration::from_secs(10)).unwrap();
        assert_eq!(c.try_reap().unwrap(), Some(Death::Exited(0)));
        let usage = c.usage_at_exit().expect("read when reaped");
        let cpu = usage.cpu;
        // A shell's resident memory: more than a page table's worth, less than 100 MB.
        assert!(
            (500..100_000).contains(&usage.peak_rss_kib),
            "{} KiB",
            usage.peak_rss_kib
        );
        // Reaping again answers the same and keeps the figures.
        assert_eq!(c.try_reap().unwrap(), Some(Death::Exited(0)));
        assert_eq!(c.usage_at_exit(), Some(usage));
        // All of it the shell's own: at least some tens of ms, never more than the wall time.
        assert!(
            cpu >= Duration::from_millis(20) && cpu <= t.elapsed(),
            "{cpu:?} of {:?}",
            t.elapsed()
        );
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn group_signals_kill_the_child_and_its_own_children() {
        let d = dir("group");
        let s = spec(&d, "sleep 30 & sleep 30; wait");
        let mut c = Child::spawn(&s).unwrap();
        assert_eq!(c.try_reap().unwrap(), None);
        std::thread::sleep(Duration::from_millis(50));
        c.signal(libc::SIGKILL);
        wait_readable(&[c.pidfd()], Duration::from_secs(5)).unwrap();
        assert_eq!(c.try_reap().unwrap(), Some(Death::Signaled(libc::SIGKILL)));
        // The grandchildren were in the group: none runs on (zombies waiting for init to
        // reap them are dead).
        std::thread::sleep(Duration::from_millis(50));
        let running: Vec<String> = std::fs::read_dir("/proc")
            .unwrap()
            .flatten()
            .filter_map(|e| std::fs::read_to_string(e.path().join("stat")).ok())
            .filter(|stat| {
                let Some((_, rest)) = stat.rsplit_once(')') else {
                    return false;
                };
                let f: Vec<&str> = rest.split_whitespace().collect();
                f.len() > 2 && f[0] != "Z" && f[2] == c.pid().to_string()
            })
            .collect();
        assert!(
            running.is_empty(),
            "the process group survived: {running:?}"
        );
        std::fs::remove_dir_all(d).unwrap();
    }
}
