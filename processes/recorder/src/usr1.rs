//! SIGUSR1 asks a black-box recorder for a snapshot. The signal is blocked in every thread and
//! read from a signalfd the loop watches, so it never interrupts anything (and never kills the
//! process, SIGUSR1's default).

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};

/// SIGUSR1's signalfd.
#[derive(Debug)]
pub struct Usr1(OwnedFd);

/// Blocks SIGUSR1 in the calling thread (and so in every thread it starts from now on) and
/// opens its signalfd.
///
/// # Errors
///
/// The mask or the fd cannot be set up.
pub fn block() -> io::Result<Usr1> {
    // SAFETY: sigset operations on a zeroed local set; pthread_sigmask and signalfd take
    // pointers to it that live across the calls.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGUSR1);
        let rc = libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
        if rc != 0 {
            return Err(io::Error::from_raw_os_error(rc));
        }
        let fd = libc::signalfd(-1, &set, libc::SFD_NONBLOCK | libc::SFD_CLOEXEC);
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(Usr1(OwnedFd::from_raw_fd(fd)))
    }
}

impl Usr1 {
    /// The fd to watch for readability.
    pub fn fd(&self) -> RawFd {
        self.0.as_raw_fd()
    }

    /// Reads every pending signal; how many there were.
    pub fn drain(&self) -> usize {
        let mut n = 0;
        loop {
            // SAFETY: reads one signalfd_siginfo into a zeroed local of that type.
            let mut info: libc::signalfd_siginfo = unsafe { std::mem::zeroed() };
            let size = std::mem::size_of::<libc::signalfd_siginfo>();
            let got = unsafe {
                libc::read(
                    self.0.as_raw_fd(),
                    (&raw mut info).cast::<libc::c_void>(),
                    size,
                )
            };
            if got != size as isize {
                return n;
            }
            n += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_blocked_sigusr1_is_read_from_the_fd_not_delivered() {
        // On a thread of its own: the mask is per thread.
        std::thread::spawn(|| {
            let u = block().unwrap();
            assert_eq!(u.drain(), 0);
            // SAFETY: sends SIGUSR1 to this thread only.
            unsafe { libc::pthread_kill(libc::pthread_self(), libc::SIGUSR1) };
            assert_eq!(u.drain(), 1, "read, and the process still runs");
            assert_eq!(u.drain(), 0);
        })
        .join()
        .unwrap();
    }
}
