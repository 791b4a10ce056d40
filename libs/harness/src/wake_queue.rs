//! What a process's own threads hand to its loop. The iceoryx2 ports are `!Send` and live on
//! the main thread, so another thread (the live view's WebSocket server, the recorder's
//! writer) puts what the loop must act on in a queue, and an eventfd wakes the loop: it
//! sleeps in `ppoll` with the fd among its own (`EventLoop::watch_fd`) — no polling.

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, channel};

/// The sending side, cloned into every handler.
#[derive(Debug)]
pub struct Outbox<T> {
    tx: Sender<T>,
    wake: Arc<OwnedFd>,
}

impl<T> Clone for Outbox<T> {
    fn clone(&self) -> Self {
        Self {
            tx: self.tx.clone(),
            wake: Arc::clone(&self.wake),
        }
    }
}

/// The receiving side, in the loop.
#[derive(Debug)]
pub struct Inbox<T> {
    rx: Receiver<T>,
    wake: Arc<OwnedFd>,
}

/// A queue and the eventfd that says it is not empty.
///
/// # Errors
///
/// The eventfd cannot be created.
pub fn queue<T>() -> io::Result<(Outbox<T>, Inbox<T>)> {
    // SAFETY: eventfd(2) takes no pointers; a non-negative return is a new fd we own.
    let fd = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC) };
    if fd < 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: `fd` was just returned by eventfd and is owned by nobody else.
    let wake = Arc::new(unsafe { OwnedFd::from_raw_fd(fd) });
    let (tx, rx) = channel();
    Ok((
        Outbox {
            tx,
            wake: Arc::clone(&wake),
        },
        Inbox { rx, wake },
    ))
}

impl<T> Outbox<T> {
    /// Queues `request` and wakes the loop; `false` when the loop is gone.
    pub fn send(&self, request: T) -> bool {
        if self.tx.send(request).is_err() {
            return false;
        }
        let one: u64 = 1;
        // SAFETY: writes 8 bytes from a live u64 to an eventfd we hold open.
        let n = unsafe {
            libc::write(
                self.wake.as_raw_fd(),
                (&raw const one).cast::<libc::c_void>(),
                8,
            )
        };
        // EAGAIN: the counter is saturated, the loop is already woken.
        n == 8 || io::Error::last_os_error().kind() == io::ErrorKind::WouldBlock
    }
}

impl<T> Inbox<T> {
    /// The fd to watch for readability.
    pub fn fd(&self) -> RawFd {
        self.wake.as_raw_fd()
    }

    /// Everything queued (and the wake-up cleared).
    pub fn drain(&self) -> Vec<T> {
        let mut count: u64 = 0;
        // SAFETY: reads 8 bytes into a live u64 from an eventfd we hold open; EAGAIN when
        // nothing was signalled is fine.
        let _ = unsafe {
            libc::read(
                self.wake.as_raw_fd(),
                (&raw mut count).cast::<libc::c_void>(),
                8,
            )
        };
        self.rx.try_iter().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn readable(fd: RawFd) -> bool {
        let mut p = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd, no timeout.
        unsafe { libc::poll(&raw mut p, 1, 0) == 1 }
    }

    #[test]
    fn a_request_from_another_thread_wakes_the_fd_and_is_drained_once() {
        let (out, inbox) = queue::<u32>().unwrap();
        assert!(!readable(inbox.fd()));
        let o = out.clone();
        std::thread::spawn(move || {
            assert!(o.send(7));
            assert!(o.send(8));
        })
        .join()
        .unwrap();
        assert!(readable(inbox.fd()));
        assert_eq!(inbox.drain(), vec![7, 8]);
        assert!(!readable(inbox.fd()));
        assert!(inbox.drain().is_empty());
        drop(inbox);
        assert!(!out.send(9), "the loop is gone");
    }
}
