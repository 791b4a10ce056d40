//! `momac doctor` on launch files of its own: it passes a good simulated setup, and on a
//! broken one names each broken item — a missing port, a port this user cannot write, a
//! port another process holds, a core the machine lacks, a bad configuration file — and
//! exits 1.

mod common;

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use common::{Run, binary, config_with, launch_files, workspace};

/// `momac doctor FILE` in the run's prefix and root: exit code and stdout.
fn doctor(run: &Run, file: &Path, as_nobody: bool) -> (Option<i32>, String) {
    let mut cmd = Command::new(binary("momac"));
    cmd.current_dir(workspace())
        .arg("doctor")
        .arg(file)
        .args(["--iox-prefix", &run.prefix])
        .arg("--iox-root")
        .arg(&run.iox_root)
        .stdin(Stdio::null());
    if as_nobody {
        cmd.uid(65534).gid(65534);
    }
    let out = cmd.output().expect("running momac doctor");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    (out.status.code(), format!("{stdout}{stderr}"))
}

/// The line of check `name`.
fn line<'a>(out: &'a str, name: &str) -> &'a str {
    out.lines()
        .find(|l| l.get(6..).is_some_and(|rest| rest.starts_with(name)))
        .unwrap_or_else(|| panic!("no {name} line in:\n{out}"))
}

/// A pseudo-terminal: a real character device, held open by this test.
struct Pty {
    master: libc::c_int,
    slave: libc::c_int,
    path: PathBuf,
}

impl Pty {
    fn open() -> Pty {
        let (mut master, mut slave) = (0, 0);
        // SAFETY: openpty writes two fds; the name, termios and winsize are optional (null).
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(rc, 0, "openpty");
        let path = std::fs::read_link(format!("/proc/self/fd/{slave}")).unwrap();
        Pty {
            master,
            slave,
            path,
        }
    }
}

impl Drop for Pty {
    fn drop(&mut self) {
        // SAFETY: both fds are this test's own, closed once.
        unsafe {
            libc::close(self.slave);
            libc::close(self.master);
        }
    }
}

/// A launch file of bridge alone on `port`, more processes after it.
fn robot_file(run: &Run, name: &str, port: &Path, more: &str) -> PathBuf {
    let port = port.display().to_string();
    let bridge = launch_files::process("bridge", &["--port", &port], "");
    launch_files::launch_file(run, name, &(bridge + more))
}

#[test]
fn doctor_passes_a_good_setup_and_names_each_broken_item() {
    let run = Run::new("doctor");

    // Good: the simulated closed loop.
    let good = launch_files::launch_file(
        &run,
        "good",
        &launch_files::closed_loop(&run, &launch_files::static_scenario()),
    );
    let (code, out) = doctor(&run, &good, false);
    assert_eq!(code, Some(0), "{out}");
    assert!(!out.contains("FAIL"), "{out}");
    assert!(out.contains("all 9 checks pass"), "{out}");
    assert!(
        line(&out, "serial port").contains("simulated robot's pty"),
        "{out}"
    );

    // A port that is not there.
    let missing = run.dir.join("ttyUSB9");
    let file = robot_file(&run, "missing-port", &missing, "");
    let (code, out) = doctor(&run, &file, false);
    assert_eq!(code, Some(1), "{out}");
    let l = line(&out, "serial port");
    assert!(
        l.starts_with("FAIL") && l.contains("ttyUSB9 does not exist"),
        "{out}"
    );
    assert!(out.contains("1 of 9 checks fail"), "only the port: {out}");

    // A port another process holds (this test), through a /dev/serial/by-id-like symlink.
    let pty = Pty::open();
    let link = run.dir.join("usb-robot-if00");
    std::os::unix::fs::symlink(&pty.path, &link).unwrap();
    let file = robot_file(&run, "held-port", &link, "");
    let (code, out) = doctor(&run, &file, false);
    assert_eq!(code, Some(1), "{out}");
    let l = line(&out, "serial port");
    assert!(
        l.starts_with("FAIL") && l.contains(&format!("pid {}", std::process::id())),
        "{out}"
    );

    // A port this user may not write: as root, the doctor runs as `nobody` (a root-owned pty
    // is not theirs); otherwise the pty is made read-only.
    let root = unsafe { libc::geteuid() } == 0;
    if !root {
        let c = std::ffi::CString::new(pty.path.to_str().unwrap()).unwrap();
        // SAFETY: a valid path; this user owns its pty.
        assert_eq!(unsafe { libc::chmod(c.as_ptr(), 0o444) }, 0);
    }
    let (code, out) = doctor(&run, &file, root);
    assert_eq!(code, Some(1), "{out}");
    let l = line(&out, "serial port");
    assert!(
        l.starts_with("FAIL")
            && l.contains("cannot be read and written")
            && l.contains("Permission denied"),
        "{out}"
    );
    drop(pty);

    // A core this machine does not have.
    let core = std::thread::available_parallelism().map_or(64, |n| n.get() + 63);
    let segment = launch_files::process("segment", &[], &format!("cpu = {core}"));
    let file = launch_files::launch_file(&run, "no-core", &segment);
    let (code, out) = doctor(&run, &file, false);
    assert_eq!(code, Some(1), "{out}");
    let l = line(&out, "cores");
    assert!(
        l.starts_with("FAIL") && l.contains(&format!("segment on core {core}")),
        "{out}"
    );

    // A bad configuration file, named with its line.
    let (dir, at) = config_with(
        &run,
        "controller.toml",
        "angular_width_px = 160.0",
        "angular_width_px = -1.0",
    );
    let segment = launch_files::process(
        "triangulate",
        &[],
        &format!("config = {:?}", dir.display().to_string()),
    );
    let file = launch_files::launch_file(&run, "bad-config", &segment);
    let (code, out) = doctor(&run, &file, false);
    assert_eq!(code, Some(1), "{out}");
    let l = line(&out, "configuration");
    assert!(l.starts_with("FAIL"), "{out}");
    assert!(
        out.contains(&format!("controller.toml:{at}")) && out.contains("angular_width_px"),
        "{out}"
    );
}
