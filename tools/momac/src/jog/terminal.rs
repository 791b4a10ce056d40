//! The terminal in raw mode, restored on every way out: the guard's drop (a normal end, an
//! error, a signal that ended the loop, a panic unwinding) and a panic hook (so the panic's
//! message prints on a sane terminal, and the terminal is sane even if the panic aborts).

use std::io::{self, IsTerminal, Write};
use std::os::fd::RawFd;
use std::sync::Mutex;

/// The settings to put back, for the panic hook (one raw terminal per process).
static SAVED: Mutex<Option<(RawFd, libc::termios)>> = Mutex::new(None);

/// Restores what [`RawTerminal::enter`] changed, if anything; idempotent.
fn restore() {
    let saved = SAVED.lock().unwrap_or_else(|p| p.into_inner()).take();
    if let Some((fd, termios)) = saved {
        // SAFETY: tcsetattr reads the termios struct we saved from this fd.
        unsafe { libc::tcsetattr(fd, libc::TCSANOW, &termios) };
        // Cursor shown again, on a fresh line below the status.
        let mut out = io::stdout();
        let _ = out.write_all(b"\x1b[?25h\r\n");
        let _ = out.flush();
    }
}

/// stdin in raw mode (no echo, no line editing, Ctrl-C a byte rather than SIGINT) while it
/// lives.
pub(crate) struct RawTerminal {
    fd: RawFd,
}

impl RawTerminal {
    /// Raw mode on stdin, which must be a terminal. Output processing stays on, so `\n` still
    /// starts a new line.
    pub(crate) fn enter() -> io::Result<Self> {
        if !io::stdin().is_terminal() {
            return Err(io::Error::other("stdin is not a terminal"));
        }
        Self::enter_on(libc::STDIN_FILENO)
    }

    /// Raw mode on the terminal `fd`.
    fn enter_on(fd: RawFd) -> io::Result<Self> {
        // SAFETY: an all-zero termios is a valid value for tcgetattr to overwrite.
        let mut original: libc::termios = unsafe { std::mem::zeroed() };
        // SAFETY: fd is stdin; original is a valid, writable termios.
        if unsafe { libc::tcgetattr(fd, &mut original) } != 0 {
            return Err(io::Error::last_os_error());
        }
        let mut raw = original;
        raw.c_lflag &= !(libc::ICANON | libc::ECHO | libc::ISIG | libc::IEXTEN);
        raw.c_iflag &= !(libc::IXON | libc::ICRNL);
        raw.c_cc[libc::VMIN] = 1;
        raw.c_cc[libc::VTIME] = 0;
        *SAVED.lock().unwrap_or_else(|p| p.into_inner()) = Some((fd, original));
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            restore();
            previous(info);
        }));
        // SAFETY: raw is a valid termios derived from the terminal's own.
        if unsafe { libc::tcsetattr(fd, libc::TCSANOW, &raw) } != 0 {
            let e = io::Error::last_os_error();
            SAVED.lock().unwrap_or_else(|p| p.into_inner()).take();
            return Err(e);
        }
        Ok(Self { fd })
    }

    /// The fd to watch for keys.
    pub(crate) fn fd(&self) -> RawFd {
        self.fd
    }
}

impl Drop for RawTerminal {
    fn drop(&mut self) {
        restore();
    }
}

/// Reads what is waiting on `fd` (after poll said readable): `Some(0)` at end of file, `None`
/// when a signal interrupted the read (poll will say again).
pub(crate) fn read_available(fd: RawFd, buf: &mut [u8]) -> io::Result<Option<usize>> {
    // SAFETY: buf is valid for writes of buf.len() bytes.
    let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
    if n < 0 {
        let e = io::Error::last_os_error();
        if e.kind() == io::ErrorKind::Interrupted || e.kind() == io::ErrorKind::WouldBlock {
            return Ok(None);
        }
        return Err(e);
    }
    Ok(Some(n as usize))
}

/// The terminal's width in columns on stdout (80 when it cannot say).
pub(crate) fn columns() -> usize {
    // SAFETY: an all-zero winsize is valid for TIOCGWINSZ to overwrite.
    let mut ws: libc::winsize = unsafe { std::mem::zeroed() };
    // SAFETY: TIOCGWINSZ writes one winsize through the pointer.
    let ok = unsafe { libc::ioctl(libc::STDOUT_FILENO, libc::TIOCGWINSZ, &mut ws) } == 0;
    if ok && ws.ws_col > 0 {
        usize::from(ws.ws_col)
    } else {
        80
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};

    fn lflag(fd: RawFd) -> libc::tcflag_t {
        // SAFETY: an all-zero termios is valid for tcgetattr to overwrite.
        let mut t: libc::termios = unsafe { std::mem::zeroed() };
        // SAFETY: fd is open; t is writable.
        assert_eq!(unsafe { libc::tcgetattr(fd, &mut t) }, 0);
        t.c_lflag
    }

    /// A panic while raw (unwinding through the guard, after the panic hook) leaves the
    /// terminal as it was; so does the guard's drop.
    #[test]
    fn a_panic_or_the_guard_puts_the_terminal_back() {
        let (mut m, mut s) = (-1, -1);
        // SAFETY: openpty writes two fds; the other arguments may be null.
        let rc = unsafe {
            libc::openpty(
                &mut m,
                &mut s,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(rc, 0);
        // SAFETY: fresh fds nobody else owns.
        let (_master, slave) = unsafe { (OwnedFd::from_raw_fd(m), OwnedFd::from_raw_fd(s)) };
        let fd = slave.as_raw_fd();
        let cooked = lflag(fd);
        assert_ne!(cooked & libc::ICANON, 0);

        let raw = RawTerminal::enter_on(fd).unwrap();
        assert_eq!(lflag(fd) & (libc::ICANON | libc::ECHO | libc::ISIG), 0);
        drop(raw);
        assert_eq!(lflag(fd), cooked, "the guard's drop");

        let panicked = std::panic::catch_unwind(|| {
            let _raw = RawTerminal::enter_on(fd).unwrap();
            assert_eq!(lflag(fd) & libc::ICANON, 0);
            panic!("a bug while raw");
        });
        assert!(panicked.is_err());
        assert_eq!(lflag(fd), cooked, "after the panic");
    }
}
