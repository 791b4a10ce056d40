//! SIGINT/SIGTERM → a self-pipe the event loop sleeps on.
//!
//! **What iceoryx2 0.10 does with signals, and what the harness relies on.** iceoryx2 keeps one
//! process-wide `SignalHandler` singleton (`iceoryx2_bb_posix::signal`). It is created lazily, the
//! first time anything asks it a question: a `WaitSet` wait or `Node::wait` (both call
//! `SignalHandler::termination_requested()`), or the creation of a shared-memory segment that is
//! zeroed (`SignalHandler::call_and_fetch` around the `memset`). On creation it installs a
//! capture-only handler for SIGINT, SIGTERM **and** SIGCONT, SIGABRT, SIGQUIT, SIGTSTP, SIGTTIN,
//! SIGTTOU, SIGUSR1, SIGPROF, SIGURG, SIGVTALRM: the signal is stored in an atomic and otherwise
//! swallowed (Ctrl-C no longer kills, Ctrl-Z no longer stops), and `termination_requested()`
//! *consumes* the stored signal, so only one waiter ever sees it.
//!
//! The harness does not use `WaitSet`/`Node::wait` (see `event_loop.rs` for why), so it handles
//! the two termination signals itself, and it must do so *after* iceoryx2's singleton exists, or
//! the first zeroed segment iceoryx2 creates later would silently replace its handlers. So
//! [`install`] (once per process):
//!
//! 1. creates a non-blocking, close-on-exec pipe;
//! 2. saves the current disposition of every signal iceoryx2 is about to capture;
//! 3. forces iceoryx2's singleton into existence (`SignalHandler::termination_requested()`);
//! 4. puts the saved dispositions back for all but SIGINT/SIGTERM (undoing the swallowing of
//!    Ctrl-Z, Ctrl-\ etc.; iceoryx2 never re-installs them, its singleton lives for the process);
//! 5. installs its own handler for SIGINT and SIGTERM (`SA_RESTART | SA_RESETHAND`): it records
//!    the signal number and writes one byte into the pipe. The byte is never read, so the pipe
//!    stays readable: every event loop of the process (tests run several) wakes and exits, and a
//!    loop started later exits at once — termination is sticky. `SA_RESETHAND` restores the
//!    default action, so a second Ctrl-C kills a process that hangs on its way out.
//!
//! **Supervisor mode** ([`install_supervisor`], for `launch`): the same, but without
//! `SA_RESETHAND`, and every signal is counted ([`termination_count`]). A supervisor's second
//! Ctrl-C must not kill it with the default action (its children, in their own process groups,
//! would be orphaned with their shared memory): it kills its children at once and cleans up.
//! Its stop phase drains the pipe ([`drain_termination_fd`]) and polls it
//! ([`termination_fd`]) to see the next signal.
//!
//! Nodes are created with `SignalHandlingMode::Disabled`, so nothing in iceoryx2 consumes the
//! termination request behind the harness's back.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicI32, AtomicU32, Ordering};

use anyhow::{Context, Result, bail};

/// Read end of the self-pipe (−1 until installed).
static PIPE_READ: AtomicI32 = AtomicI32::new(-1);
/// Write end of the self-pipe (−1 until installed).
static PIPE_WRITE: AtomicI32 = AtomicI32::new(-1);
/// The first termination signal received (0 = none).
static RECEIVED: AtomicI32 = AtomicI32::new(0);
/// Termination signals received so far.
static COUNT: AtomicU32 = AtomicU32::new(0);
static INSTALLED: OnceLock<Result<(), String>> = OnceLock::new();

/// The signals iceoryx2's `SignalHandler` captures on creation (`NonFatalFetchableSignal`).
const IOX_CAPTURED: [libc::c_int; 12] = [
    libc::SIGCONT,
    libc::SIGABRT,
    libc::SIGINT,
    libc::SIGQUIT,
    libc::SIGTERM,
    libc::SIGTSTP,
    libc::SIGTTIN,
    libc::SIGTTOU,
    libc::SIGUSR1,
    libc::SIGPROF,
    libc::SIGURG,
    libc::SIGVTALRM,
];

extern "C" fn on_termination(signo: libc::c_int) {
    // Only async-signal-safe operations: atomics and write(2). errno is preserved for the
    // interrupted code.
    // SAFETY: __errno_location returns the calling thread's errno slot, valid for the thread.
    let errno = unsafe { *libc::__errno_location() };
    let _ = RECEIVED.compare_exchange(0, signo, Ordering::SeqCst, Ordering::SeqCst);
    COUNT.fetch_add(1, Ordering::SeqCst);
    let fd = PIPE_WRITE.load(Ordering::SeqCst);
    if fd >= 0 {
        let byte = 1u8;
        // SAFETY: `fd` is the pipe's write end, open for the life of the process; `byte` is a
        // valid one-byte buffer. A full pipe (EAGAIN) is fine: it is readable already.
        unsafe { libc::write(fd, (&byte as *const u8).cast(), 1) };
    }
    // SAFETY: as above.
    unsafe { *libc::__errno_location() = errno };
}

/// Installs the harness's SIGINT/SIGTERM handling once per process (idempotent; a process
/// that installed [`install_supervisor`] first keeps supervisor mode).
pub fn install() -> Result<()> {
    install_mode(libc::SA_RESETHAND)
}

/// Installs supervisor-mode handling (see the module docs): call it before
/// [`Process::start`](crate::Process::start). Idempotent; fails if ordinary handling was
/// installed first.
pub fn install_supervisor() -> Result<()> {
    install_mode(0)?;
    if SUPERVISOR.load(Ordering::SeqCst) {
        Ok(())
    } else {
        bail!("signal handling was installed in process mode before install_supervisor")
    }
}

static SUPERVISOR: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

fn install_mode(reset_flag: libc::c_int) -> Result<()> {
    INSTALLED
        .get_or_init(|| {
            SUPERVISOR.store(reset_flag == 0, Ordering::SeqCst);
            install_once(reset_flag).map_err(|e| format!("{e:#}"))
        })
        .clone()
        .map_err(|e| anyhow::anyhow!(e))
}

fn install_once(reset_flag: libc::c_int) -> Result<()> {
    let mut fds = [-1; 2];
    // SAFETY: `fds` is a valid two-element array for pipe2 to fill.
    if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_NONBLOCK | libc::O_CLOEXEC) } != 0 {
        return Err(std::io::Error::last_os_error()).context("creating the signal self-pipe");
    }
    PIPE_READ.store(fds[0], Ordering::SeqCst);
    PIPE_WRITE.store(fds[1], Ordering::SeqCst);

    // SAFETY: a zeroed sigaction is a valid value for sigaction(2) to overwrite.
    let mut saved: [libc::sigaction; IOX_CAPTURED.len()] = unsafe { std::mem::zeroed() };
    for (sig, old) in IOX_CAPTURED.iter().zip(saved.iter_mut()) {
        // SAFETY: querying only (act = null); `old` is a valid out-pointer.
        if unsafe { libc::sigaction(*sig, std::ptr::null(), old) } != 0 {
            bail!(
                "sigaction({sig}) query failed: {}",
                std::io::Error::last_os_error()
            );
        }
    }
    // Create iceoryx2's singleton now (it installs its capture handlers exactly once).
    let _ = iceoryx2_bb_posix::signal::SignalHandler::termination_requested();
    for (sig, old) in IOX_CAPTURED.iter().zip(saved.iter()) {
        if *sig == libc::SIGINT || *sig == libc::SIGTERM {
            continue;
        }
        // SAFETY: `old` is the disposition sigaction returned for this very signal.
        if unsafe { libc::sigaction(*sig, old, std::ptr::null_mut()) } != 0 {
            bail!(
                "restoring signal {sig}: {}",
                std::io::Error::last_os_error()
            );
        }
    }
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction with a handler, flags and an empty mask is valid; the
        // handler only does async-signal-safe work.
        unsafe {
            let mut act: libc::sigaction = std::mem::zeroed();
            act.sa_sigaction = on_termination as *const () as libc::sighandler_t;
            act.sa_flags = libc::SA_RESTART | reset_flag;
            libc::sigemptyset(&mut act.sa_mask);
            if libc::sigaction(sig, &act, std::ptr::null_mut()) != 0 {
                bail!(
                    "installing handler for signal {sig}: {}",
                    std::io::Error::last_os_error()
                );
            }
        }
    }
    Ok(())
}

/// The fd an event loop polls for readability to notice a termination request (−1 before
/// [`install`]).
pub(crate) fn wake_fd() -> libc::c_int {
    PIPE_READ.load(Ordering::SeqCst)
}

/// How many SIGINT/SIGTERM this process received (in process mode the second one kills it).
pub fn termination_count() -> u32 {
    COUNT.load(Ordering::SeqCst)
}

/// The read end of the termination self-pipe (−1 before installation): readable while a
/// signal's byte is unread. For a supervisor's own `poll` in its stop phase.
pub fn termination_fd() -> libc::c_int {
    wake_fd()
}

/// Reads every pending byte from the termination pipe, so that polling
/// [`termination_fd`] waits for the *next* signal. Only supervisors do this: in process mode
/// the unread byte is what makes termination sticky for every event loop.
pub fn drain_termination_fd() {
    let fd = wake_fd();
    if fd < 0 {
        return;
    }
    let mut buf = [0u8; 64];
    // SAFETY: `fd` is the pipe's non-blocking read end; `buf` is a valid writable buffer.
    while unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) } > 0 {}
}

/// The first SIGINT/SIGTERM this process received, if any.
pub fn termination_signal() -> Option<i32> {
    match RECEIVED.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}
