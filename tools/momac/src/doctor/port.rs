//! The serial port check: the device exists, is a character device, this user may read and
//! write it, and no other process holds it open. Nothing here opens the port: opening a
//! USB-serial adapter toggles its control lines, which resets some robots' controllers.

use std::path::{Path, PathBuf};

/// Why the port cannot be used, and what fixes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum PortProblem {
    /// Nothing at the path (or a symlink to nothing).
    Missing,
    /// Something that is not a terminal device.
    NotADevice(&'static str),
    /// `access(2)` refused reading or writing.
    NotAccessible(String),
    /// Open in other processes: `(pid, command)`.
    Held(Vec<(u32, String)>),
}

impl PortProblem {
    /// The line a person reads: what is wrong with `port`, and what to do.
    pub(crate) fn explain(&self, port: &Path) -> String {
        let p = port.display();
        match self {
            PortProblem::Missing => format!(
                "{p} does not exist: plug in the robot's USB-serial adapter (`ls /dev/serial/by-id/`) and give its path to bridge's --port (or serial.toml's `port`)"
            ),
            PortProblem::NotADevice(what) => format!(
                "{p} is {what}, not a serial device: give bridge's --port the adapter's /dev path"
            ),
            PortProblem::NotAccessible(why) => format!(
                "{p} cannot be read and written by this user ({why}): add the user to the device's group (`sudo usermod -aG dialout $USER`, then log in again)"
            ),
            PortProblem::Held(by) => format!(
                "{p} is open in {}: stop it first (two writers on one line corrupt each other's frames)",
                by.iter()
                    .map(|(pid, cmd)| format!("pid {pid} ({cmd})"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }
    }
}

/// The port at `port` ready for bridge: the device it resolves to, or why not. `proc_root` is
/// `/proc` (a test may give another); this process is never counted as a holder.
pub(crate) fn check_port(port: &Path, proc_root: &Path) -> Result<PathBuf, PortProblem> {
    use std::os::unix::fs::FileTypeExt;
    let meta = std::fs::metadata(port).map_err(|_| PortProblem::Missing)?;
    let kind = meta.file_type();
    if !kind.is_char_device() {
        return Err(PortProblem::NotADevice(if kind.is_dir() {
            "a folder"
        } else if kind.is_file() {
            "a regular file"
        } else {
            "neither a file nor a device"
        }));
    }
    let device = std::fs::canonicalize(port).map_err(|_| PortProblem::Missing)?;
    accessible(&device).map_err(PortProblem::NotAccessible)?;
    let holders = holders(&device, proc_root);
    if holders.is_empty() {
        Ok(device)
    } else {
        Err(PortProblem::Held(holders))
    }
}

/// Whether this user may read and write `path`, as the kernel decides (`access(2)`: its
/// permissions, the user's groups, a read-only mount).
fn accessible(path: &Path) -> Result<(), String> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).map_err(|e| e.to_string())?;
    // SAFETY: `c` is a valid NUL-terminated path for the duration of the call.
    let rc = unsafe { libc::access(c.as_ptr(), libc::R_OK | libc::W_OK) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

/// The processes (other than this one) with `device` open: every `proc_root/PID/fd/*` whose
/// link is it. Processes this user may not look into are not seen (the kernel refuses).
pub(crate) fn holders(device: &Path, proc_root: &Path) -> Vec<(u32, String)> {
    let own = std::process::id();
    let Ok(entries) = std::fs::read_dir(proc_root) else {
        return Vec::new();
    };
    let mut out: Vec<(u32, String)> = entries
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|&pid| pid != own)
        .filter(|pid| {
            std::fs::read_dir(proc_root.join(pid.to_string()).join("fd"))
                .map(|fds| {
                    fds.flatten()
                        .any(|fd| std::fs::read_link(fd.path()).is_ok_and(|l| l == device))
                })
                .unwrap_or(false)
        })
        .map(|pid| {
            let comm = std::fs::read_to_string(proc_root.join(pid.to_string()).join("comm"))
                .map(|c| c.trim().to_string())
                .unwrap_or_else(|_| "?".to_string());
            (pid, comm)
        })
        .collect();
    out.sort();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("momac-doctor-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_missing_port_or_a_file_is_named_with_the_fix() {
        let dir = temp("port");
        let missing = dir.join("ttyUSB9");
        let e = check_port(&missing, Path::new("/proc")).unwrap_err();
        assert_eq!(e, PortProblem::Missing);
        assert!(e.explain(&missing).contains("/dev/serial/by-id/"));
        let file = dir.join("file");
        std::fs::write(&file, "").unwrap();
        let e = check_port(&file, Path::new("/proc")).unwrap_err();
        assert_eq!(e, PortProblem::NotADevice("a regular file"));
        // A dangling symlink is missing too.
        let link = dir.join("link");
        std::os::unix::fs::symlink(dir.join("gone"), &link).unwrap();
        assert_eq!(
            check_port(&link, Path::new("/proc")),
            Err(PortProblem::Missing)
        );
    }

    #[test]
    fn holders_are_read_from_each_process_s_fds() {
        // A fake /proc: pid 41 holds the device, pid 42 something else, "self" is no pid.
        let root = temp("proc");
        let device = root.join("ttyFAKE");
        std::fs::write(&device, "").unwrap();
        for (pid, target, comm) in [(41, &device, "minicom"), (42, &root, "bash")] {
            let fd = root.join(pid.to_string()).join("fd");
            std::fs::create_dir_all(&fd).unwrap();
            std::os::unix::fs::symlink(target, fd.join("3")).unwrap();
            std::fs::write(root.join(pid.to_string()).join("comm"), format!("{comm}\n")).unwrap();
        }
        std::fs::create_dir_all(root.join("self")).unwrap();
        let held = holders(&device, &root);
        assert_eq!(held, vec![(41, "minicom".to_string())]);
        let text = PortProblem::Held(held).explain(Path::new("/dev/ttyUSB0"));
        assert!(text.contains("pid 41 (minicom)"), "{text}");
    }
}
