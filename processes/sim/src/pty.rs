//! The pseudo-terminal the simulated main controller speaks through: `bridge` opens its slave
//! side exactly as it opens `/dev/ttyUSB0` on the robot (through a symlink at the configured
//! port path), so its code path is the same in simulation and on the robot.

use std::ffi::CStr;
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::path::{Path, PathBuf};

/// Why the pty could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum PtyError {
    /// A libc call failed.
    #[error("{call}: {source}")]
    Os {
        /// Which call.
        call: &'static str,
        /// errno.
        #[source]
        source: io::Error,
    },
    /// Something that is not our symlink is in the way.
    #[error("{path} exists and is not a symlink: refusing to replace it (is a real port there?)")]
    PathTaken {
        /// The configured port path.
        path: PathBuf,
    },
    /// Creating the symlink or its folder failed.
    #[error("cannot create the symlink {path} → {target}: {source}")]
    Link {
        /// The configured port path.
        path: PathBuf,
        /// The pty slave.
        target: PathBuf,
        /// What the OS said.
        #[source]
        source: io::Error,
    },
}

fn os(call: &'static str) -> PtyError {
    PtyError::Os {
        call,
        source: io::Error::last_os_error(),
    }
}

/// A pty master with a symlink to its slave at the port path; both removed on drop.
#[derive(Debug)]
pub struct Pty {
    master: OwnedFd,
    /// Held open so the slave side exists while `bridge` is away (reconnecting): writes then
    /// go to the tty's buffer, reads see no hang-up.
    _slave: OwnedFd,
    slave_path: PathBuf,
    link: PathBuf,
}

impl Pty {
    /// Opens a pty pair, puts the slave in raw mode (8N1, no echo, no line editing: the
    /// protocol is binary) and symlinks `link` to the slave. An existing symlink at `link` (a
    /// previous `sim` that was killed) is replaced; anything else there is an error.
    pub fn open(link: &Path) -> Result<Self, PtyError> {
        // SAFETY: plain libc calls on a descriptor we own; every return value is checked.
        let master = unsafe { libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC) };
        if master < 0 {
            return Err(os("posix_openpt"));
        }
        // SAFETY: `master` is a fresh descriptor nobody else owns.
        let master = unsafe { OwnedFd::from_raw_fd(master) };
        // SAFETY: `master` is a valid pty master descriptor.
        if unsafe { libc::grantpt(master.as_raw_fd()) } != 0 {
            return Err(os("grantpt"));
        }
        // SAFETY: as above.
        if unsafe { libc::unlockpt(master.as_raw_fd()) } != 0 {
            return Err(os("unlockpt"));
        }
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: `name` is a writable buffer of the length passed.
        if unsafe { libc::ptsname_r(master.as_raw_fd(), name.as_mut_ptr(), name.len()) } != 0 {
            return Err(os("ptsname_r"));
        }
        // SAFETY: ptsname_r wrote a NUL-terminated string into `name`.
        let slave_cstr = unsafe { CStr::from_ptr(name.as_ptr()) };
        let slave_path = PathBuf::from(slave_cstr.to_string_lossy().into_owned());
        // SAFETY: `slave_cstr` is a valid C string naming the slave device.
        let slave = unsafe {
            libc::open(
                slave_cstr.as_ptr(),
                libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC,
            )
        };
        if slave < 0 {
            return Err(os("open(pty slave)"));
        }
        // SAFETY: `slave` is a fresh descriptor nobody else owns.
        let slave = unsafe { OwnedFd::from_raw_fd(slave) };
        make_raw(slave.as_raw_fd())?;
        set_nonblocking(master.as_raw_fd())?;
        replace_symlink(link, &slave_path)?;
        Ok(Self {
            master,
            _slave: slave,
            slave_path,
            link: link.to_owned(),
        })
    }

    /// The master descriptor: wait on it for bytes from `bridge`.
    pub fn raw_fd(&self) -> RawFd {
        self.master.as_raw_fd()
    }

    /// The slave device (`/dev/pts/N`).
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// The symlink `bridge` opens.
    pub fn link_path(&self) -> &Path {
        &self.link
    }

    /// Reads what `bridge` wrote (0 when nothing is there). Never blocks.
    pub fn read(&self, buf: &mut [u8]) -> io::Result<usize> {
        // SAFETY: `buf` is valid for `buf.len()` writable bytes; the fd is ours and open.
        let n = unsafe { libc::read(self.raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
        if n >= 0 {
            return Ok(n as usize);
        }
        let e = io::Error::last_os_error();
        match e.kind() {
            io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => Ok(0),
            // EIO on a master: no slave open (cannot happen while we hold one; harmless).
            _ if e.raw_os_error() == Some(libc::EIO) => Ok(0),
            _ => Err(e),
        }
    }

    /// Writes bytes towards `bridge`; returns how many the tty took (it may take fewer when
    /// its buffer is full because nobody reads: the caller keeps the rest).
    pub fn write(&self, bytes: &[u8]) -> io::Result<usize> {
        // SAFETY: `bytes` is valid for `bytes.len()` readable bytes; the fd is ours and open.
        let n = unsafe { libc::write(self.raw_fd(), bytes.as_ptr().cast(), bytes.len()) };
        if n >= 0 {
            return Ok(n as usize);
        }
        let e = io::Error::last_os_error();
        match e.kind() {
            io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => Ok(0),
            _ => Err(e),
        }
    }
}

impl Pty {
    /// Discards what was written towards `bridge` but never read (nobody had the port open):
    /// a PC that opens the port later must not read a past session's telemetry.
    pub fn discard_unread(&self) {
        // SAFETY: tcflush on the slave descriptor we own; TCIFLUSH drops its input queue,
        // which holds what the master wrote.
        unsafe { libc::tcflush(self._slave.as_raw_fd(), libc::TCIFLUSH) };
    }
}

impl Drop for Pty {
    fn drop(&mut self) {
        // Remove the symlink only if it is still ours (a newer sim may have replaced it).
        if std::fs::read_link(&self.link).is_ok_and(|t| t == self.slave_path) {
            let _ = std::fs::remove_file(&self.link);
        }
    }
}

fn make_raw(fd: RawFd) -> Result<(), PtyError> {
    // SAFETY: an all-zero termios is a valid value to be filled by tcgetattr.
    let mut t: libc::termios = unsafe { std::mem::zeroed() };
    // SAFETY: `fd` is an open tty; `t` is a valid out-pointer.
    if unsafe { libc::tcgetattr(fd, &mut t) } != 0 {
        return Err(os("tcgetattr"));
    }
    // SAFETY: `t` is a valid termios.
    unsafe { libc::cfmakeraw(&mut t) };
    // SAFETY: `fd` is an open tty; `t` is a valid termios.
    if unsafe { libc::tcsetattr(fd, libc::TCSANOW, &t) } != 0 {
        return Err(os("tcsetattr"));
    }
    Ok(())
}

fn set_nonblocking(fd: RawFd) -> Result<(), PtyError> {
    // SAFETY: fcntl on an fd we own.
    let flags = unsafe { libc::fcntl(fd, libc::F_GETFL) };
    // SAFETY: as above.
    if flags < 0 || unsafe { libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) } != 0 {
        return Err(os("fcntl(O_NONBLOCK)"));
    }
    Ok(())
}

fn replace_symlink(link: &Path, target: &Path) -> Result<(), PtyError> {
    let err = |source| PtyError::Link {
        path: link.to_owned(),
        target: target.to_owned(),
        source,
    };
    match std::fs::symlink_metadata(link) {
        Ok(m) if m.file_type().is_symlink() => std::fs::remove_file(link).map_err(err)?,
        Ok(_) => {
            return Err(PtyError::PathTaken {
                path: link.to_owned(),
            });
        }
        Err(_) => {}
    }
    if let Some(dir) = link.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(err)?;
    }
    std::os::unix::fs::symlink(target, link).map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("momac-pty-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn bytes_cross_the_pty_unchanged_both_ways() {
        let dir = temp_dir("bytes");
        let link = dir.join("robot.tty");
        let pty = Pty::open(&link).unwrap();
        assert_eq!(std::fs::read_link(&link).unwrap(), pty.slave_path());
        let mut slave = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&link)
            .unwrap();
        // Binary, including what a cooked tty would eat: NUL, CR, ^C, ^D, XON/XOFF.
        let all: Vec<u8> = (0..=255u8).collect();
        slave.write_all(&all).unwrap();
        let mut got = Vec::new();
        let mut buf = [0u8; 512];
        for _ in 0..100 {
            let n = pty.read(&mut buf).unwrap();
            got.extend_from_slice(&buf[..n]);
            if got.len() >= all.len() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        assert_eq!(got, all);
        assert_eq!(pty.write(&all).unwrap(), all.len());
        let mut back = vec![0u8; all.len()];
        slave.read_exact(&mut back).unwrap();
        assert_eq!(back, all);
        drop(slave);
        drop(pty);
        assert!(std::fs::symlink_metadata(&link).is_err(), "symlink removed");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_stale_symlink_is_replaced_but_a_file_is_not() {
        let dir = temp_dir("stale");
        let link = dir.join("robot.tty");
        std::os::unix::fs::symlink("/dev/pts/does-not-exist", &link).unwrap();
        let pty = Pty::open(&link).unwrap();
        assert_eq!(std::fs::read_link(&link).unwrap(), pty.slave_path());
        drop(pty);
        std::fs::write(&link, b"not a tty").unwrap();
        assert!(matches!(Pty::open(&link), Err(PtyError::PathTaken { .. })));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
