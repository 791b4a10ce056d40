//! What the end-to-end tests share: an isolated run (iceoryx2 prefix, root path, a folder for
//! the pty symlink and the logs), the real process binaries, and children that are killed when
//! the test ends, however it ends.

#![allow(dead_code)] // each test binary uses a different part

pub mod launch_files;
pub mod machine;
pub mod stopping;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use momac_harness::{Process, ProcessOptions, Sub};
use momac_types::msg::Heartbeat;

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Every process binary (each is also its package's name).
pub const PROCESS_BINARIES: [&str; 7] = [
    "recorder",
    "sim",
    "bridge",
    "capture",
    "segment",
    "triangulate",
    "control",
];

/// The process binaries, built once per test binary with the same cargo and profile as the
/// tests (`cargo test` builds a package's own binaries only for its own tests; these live in
/// other packages).
pub fn binary(name: &str) -> PathBuf {
    static BUILT: OnceLock<PathBuf> = OnceLock::new();
    let dir = BUILT.get_or_init(|| {
        // target/<profile>/deps/<test-binary> → target/<profile>
        let exe = std::env::current_exe().expect("test binary path");
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>")
            .to_owned();
        let release = profile_dir.file_name().is_some_and(|n| n == "release");
        let target_dir = profile_dir.parent().expect("target dir").to_owned();
        let mut cmd = Command::new(env!("CARGO"));
        cmd.current_dir(workspace())
            .args(["build", "--quiet"])
            .args(PROCESS_BINARIES.iter().flat_map(|b| ["-p", b]))
            .args(["-p", "momac-launch", "-p", "momac-cli", "-p", "momac-live"])
            .args(PROCESS_BINARIES.iter().flat_map(|b| ["--bin", b]))
            .args(["--bin", "launch", "--bin", "momac", "--bin", "live"])
            .env("CARGO_TARGET_DIR", &target_dir);
        if release {
            cmd.arg("--release");
        }
        let status = cmd
            .status()
            .expect("running cargo build for the process binaries");
        assert!(
            status.success(),
            "cargo build of {PROCESS_BINARIES:?}, launch and momac failed"
        );
        profile_dir
    });
    let path = dir.join(name);
    assert!(path.exists(), "{} was not built", path.display());
    path
}

/// One isolated run: its own iceoryx2 prefix and root, and a folder for the pty and the logs.
/// Dropping it removes them all, `/dev/shm` included.
pub struct Run {
    pub prefix: String,
    pub dir: PathBuf,
    pub iox_root: PathBuf,
}

impl Run {
    pub fn new(tag: &str) -> Self {
        let prefix = format!("t{}_{tag}_", std::process::id());
        let dir = std::env::temp_dir().join(format!("momac-e2e-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        // iceoryx2's root holds small files it writes and fsyncs at every node and service
        // creation (~20 per process start); on tmpfs that costs nothing, on an ext4 disk an
        // fsync now and then stalls for tens of ms, and a restart test would time the disk.
        let iox_root =
            Path::new("/dev/shm").join(format!("momac-iox-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&iox_root);
        std::fs::create_dir_all(&iox_root).unwrap();
        Self {
            prefix,
            dir,
            iox_root,
        }
    }

    /// The pty symlink the sim creates and the bridge opens.
    pub fn port(&self) -> PathBuf {
        self.dir.join("robot.tty")
    }

    /// A harness process of the test itself (it plays control, or watches).
    pub fn process(&self, name: &str) -> Process {
        Process::start(
            ProcessOptions::new(name)
                .prefix(&self.prefix)
                .root(&self.iox_root)
                .stats_period(Duration::from_millis(200)),
        )
        .expect("test process")
    }

    /// Starts a process binary in this run; its stderr goes to `<dir>/<log>.log`.
    pub fn spawn(&self, bin: &str, log: &str, args: &[&str]) -> Proc {
        let log_path = self.dir.join(format!("{log}.log"));
        let log_file = std::fs::File::create(&log_path).unwrap();
        let child = Command::new(binary(bin))
            .current_dir(workspace())
            .args(args)
            .args(["--iox-prefix", &self.prefix])
            .arg("--iox-root")
            .arg(&self.iox_root)
            .args(["--stats-period-ms", "200"])
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log_file)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {bin}: {e}"));
        Proc {
            child: Some(child),
            log: log_path,
        }
    }

    /// The simulator with the run's pty path and `extra` arguments.
    pub fn sim(&self, extra: &[&str]) -> Proc {
        let port = self.port();
        let mut args = vec!["--port", port.to_str().unwrap()];
        args.extend_from_slice(extra);
        let p = self.spawn("sim", "sim", &args);
        p.wait_for_log("sim: ready", Duration::from_secs(20));
        p
    }

    /// The bridge on the run's pty path.
    pub fn bridge(&self, log: &str, extra: &[&str]) -> Proc {
        let port = self.port();
        let mut args = vec!["--port", port.to_str().unwrap()];
        args.extend_from_slice(extra);
        let p = self.spawn("bridge", log, &args);
        p.wait_for_log("bridge: ready", Duration::from_secs(20));
        p
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        momac_harness::remove_prefix_files(&self.prefix);
        let _ = std::fs::remove_dir_all(&self.dir);
        let _ = std::fs::remove_dir_all(&self.iox_root);
    }
}

/// A child process, killed (SIGKILL) on drop if still running.
pub struct Proc {
    child: Option<Child>,
    pub log: PathBuf,
}

impl Proc {
    /// A child started elsewhere, its output going to `log`.
    pub fn new(child: Child, log: PathBuf) -> Proc {
        Proc {
            child: Some(child),
            log,
        }
    }

    /// Waits for the child to exit by itself: its exit code (`None` if a signal ended it);
    /// panics with the log after `timeout`.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<i32> {
        let c = self.child.as_mut().expect("running");
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if let Ok(Some(status)) = c.try_wait() {
                self.child = None;
                return status.code();
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        panic!(
            "{} still running after {timeout:?}:\n{}",
            self.log.display(),
            self.log_text()
        );
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().expect("running").id()
    }

    /// The log so far.
    pub fn log_text(&self) -> String {
        let mut s = String::new();
        if let Ok(mut f) = std::fs::File::open(&self.log) {
            let _ = f.read_to_string(&mut s);
        }
        s
    }

    /// Waits until the log contains `needle`; panics with the log after `timeout`.
    pub fn wait_for_log(&self, needle: &str, timeout: Duration) {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if self.log_text().contains(needle) {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!(
            "no {needle:?} in {} within {timeout:?}:\n{}",
            self.log.display(),
            self.log_text()
        );
    }

    pub fn is_running(&mut self) -> bool {
        self.child
            .as_mut()
            .is_some_and(|c| c.try_wait().ok().flatten().is_none())
    }

    /// SIGKILL, as a crash would.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// SIGTERM and the exit code.
    pub fn terminate(&mut self) -> Option<i32> {
        let mut c = self.child.take()?;
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
        let end = Instant::now() + Duration::from_secs(10);
        while Instant::now() < end {
            if let Ok(Some(status)) = c.try_wait() {
                return status.code();
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = c.kill();
        let _ = c.wait();
        None
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Polls `f` every 5 ms until it returns `Some`, or panics with `what` after `timeout`.
pub fn wait_until<T>(timeout: Duration, what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let end = Instant::now() + timeout;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(
            Instant::now() < end,
            "timed out after {timeout:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A running `launch`, its stdout and stderr in files; SIGKILLed (with its children, through
/// their parent-death signal) if the test fails.
pub struct Launch {
    pub proc: Proc,
    pub stdout: PathBuf,
    /// Its share of the machine, released when the launch is dropped.
    _share: machine::Share,
}

impl Launch {
    pub fn start(run: &Run, file: &Path, extra: &[&str]) -> Launch {
        let share = machine::Share::take();
        let stdout = run.dir.join("launch.stdout");
        let stderr = run.dir.join("launch.stderr");
        let mut cmd = Command::new(binary("launch"));
        // Not "started by cargo": the tests built the binaries already.
        for (k, _) in std::env::vars_os() {
            if k.to_string_lossy().starts_with("CARGO") {
                cmd.env_remove(k);
            }
        }
        let child = cmd
            .current_dir(workspace())
            .arg(file)
            .arg("--iox-root")
            .arg(&run.iox_root)
            .args(extra)
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(std::fs::File::create(&stdout).unwrap())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .expect("starting launch");
        Launch {
            proc: Proc::new(child, stderr),
            stdout,
            _share: share,
        }
    }

    pub fn pid(&self) -> u32 {
        self.proc.pid()
    }

    pub fn log(&self) -> String {
        self.proc.log_text()
    }

    pub fn out(&self) -> String {
        std::fs::read_to_string(&self.stdout).unwrap_or_default()
    }

    pub fn wait_for_log(&self, needle: &str, timeout: Duration) {
        self.proc.wait_for_log(needle, timeout);
    }

    /// Waits for launch to exit; its exit code.
    pub fn wait(&mut self, timeout: Duration) -> Option<i32> {
        self.proc.wait_exit(timeout)
    }

    /// Sends `sig` and expects launch to end cleanly: exit 0 within 20 s.
    pub fn stop(&mut self, sig: i32) {
        self.signal(sig);
        let code = self.wait(Duration::from_secs(20));
        assert_eq!(code, Some(0), "{}", self.log());
    }

    pub fn signal(&self, sig: i32) {
        kill(self.pid(), sig);
    }
}

/// The test's own view of the run's heartbeats.
pub struct Watcher {
    pub heartbeats: Sub<Heartbeat>,
    pub process: Process,
    pub launch_log: PathBuf,
}

impl Watcher {
    pub fn new(run: &Run, launch: &Launch) -> Watcher {
        let process = run.process("test-watch");
        Watcher {
            heartbeats: process.subscriber().unwrap(),
            process,
            launch_log: launch.proc.log.clone(),
        }
    }

    /// The next heartbeat of `name` matching `pred`; panics with launch's log after `timeout`.
    pub fn wait(
        &self,
        name: &str,
        timeout: Duration,
        pred: impl Fn(&Heartbeat) -> bool,
    ) -> Heartbeat {
        let end = Instant::now() + timeout;
        loop {
            let mut found = None;
            self.heartbeats.drain(|hb| {
                if found.is_none() && hb.process.as_str() == name && pred(hb) {
                    found = Some(*hb);
                }
            });
            if let Some(hb) = found {
                return hb;
            }
            if Instant::now() > end {
                panic!(
                    "no heartbeat of {name} within {timeout:?}; launch said:\n{}",
                    std::fs::read_to_string(&self.launch_log).unwrap_or_default()
                );
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// The pid of `name` once it is ready.
    pub fn ready_pid(&self, name: &str) -> u32 {
        self.wait(name, Duration::from_secs(30), |hb| hb.ready != 0)
            .pid
    }

    pub fn close(self) {
        drop(self.heartbeats);
        self.process.shutdown();
    }
}

pub fn alive(pid: u32) -> bool {
    // A zombie still "exists" for kill(0): read its state instead.
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => stat_state(&stat).is_none_or(|s| s != 'Z'),
        Err(_) => false,
    }
}

pub fn stat_state(stat: &str) -> Option<char> {
    stat.rsplit_once(')')
        .and_then(|(_, rest)| rest.trim_start().chars().next())
}

/// Children of `parent` that are zombies (exited, not reaped).
pub fn zombies_of(parent: u32) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
                return false;
            };
            let Some((_, rest)) = stat.rsplit_once(')') else {
                return false;
            };
            let mut f = rest.split_whitespace();
            let state = f.next();
            let ppid = f.next().and_then(|p| p.parse::<u32>().ok());
            state == Some("Z") && ppid == Some(parent)
        })
        .collect()
}

pub fn kill(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a pid of this test's run.
    assert_eq!(unsafe { libc::kill(pid as i32, sig) }, 0, "kill {pid}");
}

/// The one session folder of the run.
pub fn session(run: &Run) -> PathBuf {
    let dirs: Vec<PathBuf> = std::fs::read_dir(run.dir.join("sessions"))
        .expect("a sessions folder")
        .flatten()
        .map(|e| e.path())
        .collect();
    assert_eq!(dirs.len(), 1, "{dirs:?}");
    dirs[0].clone()
}

/// A copy of `config/` in the run's folder with one edit of `file`; the edited line's number.
pub fn config_with(run: &Run, file: &str, old: &str, new: &str) -> (PathBuf, usize) {
    let dir = run.dir.join("config");
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir(workspace().join("config"))
        .unwrap()
        .flatten()
    {
        if e.path().is_file() {
            std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
        }
    }
    let path = dir.join(file);
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains(old), "{file} has no {old:?}");
    let text = text.replacen(old, new, 1);
    let line = 1 + text.lines().position(|l| l.contains(new)).unwrap();
    std::fs::write(&path, text).unwrap();
    (dir, line)
}
