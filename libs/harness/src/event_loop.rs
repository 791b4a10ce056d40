//! The event loop: one thread sleeping in the kernel until a subscription's event, a timer, a
//! deadline, a watched file descriptor or a termination signal needs it.
//!
//! **Why `ppoll(2)` and not iceoryx2's `WaitSet`.** Both sleep in the kernel on the same fds
//! (an `ipc::Service` `Listener` is a Unix datagram socket and implements
//! `FileDescriptorBased`; the WaitSet's Linux reactor is epoll over those fds, and it can attach
//! any `SynchronousMultiplexing` object). Three things decided against the WaitSet in 0.10:
//!
//! - **timer resolution**: its timeouts go to `epoll_wait`, which takes milliseconds and iceoryx2
//!   rounds *up* (`iceoryx2-bb-linux` `Epoll::timed_wait`), so a 20 ms control tick would wake up
//!   to 1 ms late; `ppoll` takes a `timespec` and wakes within the timer slack (set to 1 µs here);
//! - **adding and removing fds while running**: a WaitSet attachment is a guard that borrows
//!   both the WaitSet and the attached object, which makes "the serial port went away, watch
//!   the new fd" a self-referential-struct problem; here an fd is an integer in a table;
//! - **signals**: its wait consumes iceoryx2's process-wide termination flag, so with several
//!   loops in one process (tests) only one would see SIGTERM; the harness's self-pipe wakes all
//!   (see `signals.rs`).
//!
//! So each iteration builds a `pollfd` array (signal pipe, every subscription's listener fd,
//! every user fd; a handful of entries), computes the nearest due time of the timers,
//! deadlines and the internal stats timer, and calls `ppoll` with that relative timeout. There
//! is no spinning: an idle process is blocked in `ppoll` between stats reports.

use std::os::fd::RawFd;
use std::time::Duration;

use anyhow::{Result, bail};
use iceoryx2::prelude::FileDescriptorBased;

use crate::Process;
use crate::ports::Watchable;
use crate::sched::monotonic_ns;
use crate::signals;
use crate::stats::Stats;

/// Names one registration of an [`EventLoop`] (a subscription, fd or timer); handed back in
/// every [`Wake`] it causes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Token(u32);

/// Why the loop woke the handler.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// A publisher notified the watched subscription: read it with `latest`/`drain`.
    Message(Token),
    /// The watched subscription received nothing for its deadline (counted in
    /// `deadline_misses`); it fires again after every further deadline of silence.
    Deadline(Token),
    /// A periodic or one-shot timer is due ([`EventLoop::due_ns`] says when it was due).
    Timer(Token),
    /// A watched fd is readable. Level-triggered: read it, or the loop wakes again at once.
    Readable(Token),
    /// A watched fd is writable (only with [`Interest::Writable`]/[`Interest::Both`]).
    Writable(Token),
    /// A watched fd hung up or failed (POLLHUP/POLLERR/POLLNVAL). The loop has already stopped
    /// watching it (poll would report it again at once, forever); close it, and watch the new
    /// fd once it is reopened.
    Hangup(Token),
}

impl Wake {
    /// The token of the registration that caused the wake.
    pub fn token(&self) -> Token {
        match *self {
            Wake::Message(t)
            | Wake::Deadline(t)
            | Wake::Timer(t)
            | Wake::Readable(t)
            | Wake::Writable(t)
            | Wake::Hangup(t) => t,
        }
    }
}

/// Which readiness of a watched fd wakes the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interest {
    /// Data to read.
    Readable,
    /// Room to write.
    Writable,
    /// Either.
    Both,
}

/// Why [`EventLoop::run`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExitReason {
    /// SIGINT or SIGTERM arrived ([`crate::termination_signal`] says which).
    Signal,
    /// The handler called [`EventLoop::stop`].
    Stopped,
}

enum Source<'a> {
    Sub {
        sub: &'a dyn Watchable,
        deadline_ns: Option<u64>,
        due_ns: u64,
    },
    Fd {
        fd: RawFd,
        interest: Interest,
    },
    Timer {
        period_ns: Option<u64>,
        due_ns: u64,
    },
}

/// The event loop of a [`Process`]. Register subscriptions, fds and timers (before or while
/// running), then [`EventLoop::run`] a handler; the handler receives the loop itself, so it
/// can add and remove registrations, arm one-shot timers and stop.
///
/// Subscriptions are borrowed (`&'a Sub`): the handler closure can borrow the same `Sub`s to
/// read them, since receiving takes `&self`.
pub struct EventLoop<'a> {
    process: &'a Process,
    sources: Vec<(Token, Source<'a>)>,
    next_token: u32,
    stop: bool,
    due_ns: u64,
    report_due_ns: u64,
    report_period_ns: u64,
    pollfds: Vec<libc::pollfd>,
    poll_tokens: Vec<Option<Token>>,
    /// Tokens the handler unwatched during the current batch: their pending wakes are dropped.
    unwatched: Vec<Token>,
}

impl std::fmt::Debug for EventLoop<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EventLoop")
            .field("process", &self.process.name())
            .field("registrations", &self.sources.len())
            .finish_non_exhaustive()
    }
}

fn ns(d: Duration) -> u64 {
    d.as_nanos().min(u64::MAX as u128) as u64
}

impl<'a> EventLoop<'a> {
    pub(crate) fn new(process: &'a Process) -> Self {
        let report_period_ns = ns(process.stats_period()).max(1);
        Self {
            process,
            sources: Vec::new(),
            next_token: 0,
            stop: false,
            due_ns: 0,
            report_due_ns: monotonic_ns() + report_period_ns,
            report_period_ns,
            pollfds: Vec::new(),
            poll_tokens: Vec::new(),
            unwatched: Vec::new(),
        }
    }

    fn add(&mut self, source: Source<'a>) -> Token {
        let t = Token(self.next_token);
        self.next_token += 1;
        self.sources.push((t, source));
        t
    }

    /// Wakes the handler with [`Wake::Message`] whenever a publisher notifies `sub`, and with
    /// [`Wake::Deadline`] after every `deadline` without one (a silent upstream).
    pub fn watch<W: Watchable>(&mut self, sub: &'a W, deadline: Option<Duration>) -> Token {
        let deadline_ns = deadline.map(|d| ns(d).max(1));
        let due_ns = deadline_ns.map_or(u64::MAX, |d| monotonic_ns().saturating_add(d));
        self.add(Source::Sub {
            sub,
            deadline_ns,
            due_ns,
        })
    }

    /// Watches a raw fd (serial port, pty master, pipe). The caller keeps it open while
    /// watched; [`EventLoop::unwatch`] before closing it.
    pub fn watch_fd(&mut self, fd: RawFd, interest: Interest) -> Token {
        self.add(Source::Fd { fd, interest })
    }

    /// A periodic timer: first due one `period` from now, then every `period` on the same
    /// phase (a late wake does not shift later ticks; ticks missed entirely are skipped).
    pub fn every(&mut self, period: Duration) -> Token {
        let period_ns = ns(period).max(1);
        self.add(Source::Timer {
            period_ns: Some(period_ns),
            due_ns: monotonic_ns().saturating_add(period_ns),
        })
    }

    /// A one-shot timer `delay` from now ("wake me in 200 ms"); it unregisters itself after
    /// firing.
    pub fn after(&mut self, delay: Duration) -> Token {
        self.add(Source::Timer {
            period_ns: None,
            due_ns: monotonic_ns().saturating_add(ns(delay)),
        })
    }

    /// Removes a registration (subscription, fd or timer); `false` if it was not registered
    /// (already removed, a fired one-shot, a hung-up fd). Wakes of it still pending in the
    /// current batch are not delivered.
    pub fn unwatch(&mut self, token: Token) -> bool {
        self.unwatched.push(token);
        self.remove(token)
    }

    fn remove(&mut self, token: Token) -> bool {
        let before = self.sources.len();
        self.sources.retain(|(t, _)| *t != token);
        self.sources.len() != before
    }

    /// Whether `token` is still registered.
    pub fn is_watched(&self, token: Token) -> bool {
        self.sources.iter().any(|(t, _)| *t == token)
    }

    /// Makes [`EventLoop::run`] return `Ok(ExitReason::Stopped)` once the current handler call
    /// returns.
    pub fn stop(&mut self) {
        self.stop = true;
    }

    /// The monotonic time now, ns.
    pub fn now_ns(&self) -> u64 {
        monotonic_ns()
    }

    /// For the wake being handled: when its timer or deadline was due (monotonic ns); for
    /// messages and fds, when the loop woke. `now_ns() - due_ns()` is the wake-up lateness.
    pub fn due_ns(&self) -> u64 {
        self.due_ns
    }

    /// The process this loop belongs to.
    pub fn process(&self) -> &'a Process {
        self.process
    }

    /// The process's figures.
    pub fn stats(&self) -> &'a Stats {
        self.process.stats()
    }

    /// Runs until SIGINT/SIGTERM (`Ok(ExitReason::Signal)`), until the handler calls
    /// [`EventLoop::stop`] (`Ok(ExitReason::Stopped)`), or until the handler returns an error
    /// (returned as is). Between wakes the thread sleeps in `ppoll`. The heartbeat and
    /// `ProcessStats` go out every stats period while the loop runs: a stuck handler stops the
    /// heartbeat, which is what launch watches for.
    pub fn run<F>(&mut self, mut handler: F) -> Result<ExitReason>
    where
        F: FnMut(&mut EventLoop<'a>, Wake) -> Result<()>,
    {
        // Wake within ~1 µs of the due time instead of the default 50 µs slack.
        // SAFETY: PR_SET_TIMERSLACK takes one unsigned long (ns) and affects this thread only.
        unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1_000 as libc::c_ulong, 0, 0, 0) };
        let start = monotonic_ns();
        for (_, s) in &mut self.sources {
            if let Source::Sub {
                deadline_ns: Some(d),
                due_ns,
                ..
            } = s
            {
                *due_ns = start.saturating_add(*d);
            }
        }
        self.stop = false;
        let mut ready: Vec<(Wake, u64)> = Vec::new();
        loop {
            if signals::termination_signal().is_some() {
                return Ok(ExitReason::Signal);
            }
            self.wait(&mut ready)?;
            if signals::termination_signal().is_some() {
                return Ok(ExitReason::Signal);
            }
            self.unwatched.clear();
            for (wake, due) in ready.drain(..) {
                if self.unwatched.contains(&wake.token()) {
                    continue;
                }
                self.due_ns = due;
                handler(self, wake)?;
                if self.stop {
                    return Ok(ExitReason::Stopped);
                }
            }
        }
    }

    /// One sleep: collects what is ready into `ready`, oldest due first within each kind.
    fn wait(&mut self, ready: &mut Vec<(Wake, u64)>) -> Result<()> {
        self.pollfds.clear();
        self.poll_tokens.clear();
        let sig_fd = signals::wake_fd();
        if sig_fd >= 0 {
            self.pollfds.push(libc::pollfd {
                fd: sig_fd,
                events: libc::POLLIN,
                revents: 0,
            });
            self.poll_tokens.push(None);
        }
        let mut next_due = self.report_due_ns;
        for (t, s) in &self.sources {
            let (fd, events) = match s {
                Source::Sub { sub, due_ns, .. } => {
                    next_due = next_due.min(*due_ns);
                    // SAFETY: the fd is owned by the listener, which outlives this call
                    // (borrowed for 'a); it is only polled, never closed here.
                    (
                        unsafe { sub.listener().file_descriptor().native_handle() },
                        libc::POLLIN,
                    )
                }
                Source::Fd { fd, interest } => (
                    *fd,
                    match interest {
                        Interest::Readable => libc::POLLIN,
                        Interest::Writable => libc::POLLOUT,
                        Interest::Both => libc::POLLIN | libc::POLLOUT,
                    },
                ),
                Source::Timer { due_ns, .. } => {
                    next_due = next_due.min(*due_ns);
                    continue;
                }
            };
            self.pollfds.push(libc::pollfd {
                fd,
                events,
                revents: 0,
            });
            self.poll_tokens.push(Some(*t));
        }

        let now = monotonic_ns();
        let timeout_ns = next_due.saturating_sub(now);
        let ts = libc::timespec {
            tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: `pollfds` is a valid array of `len` pollfd; `ts` a valid timespec; no signal
        // mask change (null).
        let rc = unsafe {
            libc::ppoll(
                self.pollfds.as_mut_ptr(),
                self.pollfds.len() as libc::nfds_t,
                &ts,
                std::ptr::null(),
            )
        };
        if rc < 0 {
            let err = std::io::Error::last_os_error();
            if err.raw_os_error() == Some(libc::EINTR) {
                return Ok(());
            }
            bail!("{}: ppoll: {err}", self.process.name());
        }
        let now = monotonic_ns();

        // Messages and fds first (a message resets its deadline before deadlines are judged).
        let mut hung_up = Vec::new();
        for (pfd, token) in self.pollfds.iter().zip(&self.poll_tokens) {
            let Some(token) = *token else { continue };
            if pfd.revents == 0 {
                continue;
            }
            let Some((_, source)) = self.sources.iter_mut().find(|(t, _)| *t == token) else {
                continue;
            };
            match source {
                Source::Sub {
                    sub,
                    deadline_ns,
                    due_ns,
                } => {
                    // Consume the notifications, or the level-triggered fd stays readable.
                    if let Err(e) = sub.listener().try_wait(|_| {}) {
                        self.process.stats().count_error();
                        tracing::warn!(
                            "{}: {} listener: {e:?}",
                            self.process.name(),
                            sub.service()
                        );
                    }
                    if let Some(d) = deadline_ns {
                        *due_ns = now.saturating_add(*d);
                    }
                    ready.push((Wake::Message(token), now));
                }
                Source::Fd { .. } => {
                    let r = pfd.revents;
                    if r & (libc::POLLIN | libc::POLLPRI) != 0 {
                        ready.push((Wake::Readable(token), now));
                    }
                    if r & libc::POLLOUT != 0 {
                        ready.push((Wake::Writable(token), now));
                    }
                    if r & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0 {
                        ready.push((Wake::Hangup(token), now));
                        hung_up.push(token);
                    }
                }
                Source::Timer { .. } => {}
            }
        }
        for t in hung_up {
            self.remove(t);
        }

        // Deadlines and timers that are due.
        let mut fired_once = Vec::new();
        for (t, s) in &mut self.sources {
            match s {
                Source::Sub {
                    sub,
                    deadline_ns: Some(d),
                    due_ns,
                } if *due_ns <= now => {
                    let due = *due_ns;
                    *due_ns = now.saturating_add(*d);
                    sub.note_deadline_miss();
                    self.process.stats().count_deadline_miss();
                    ready.push((Wake::Deadline(*t), due));
                }
                Source::Timer { period_ns, due_ns } if *due_ns <= now => {
                    let due = *due_ns;
                    match period_ns {
                        Some(p) => {
                            let missed = (now - due) / *p;
                            *due_ns = due.saturating_add((missed + 1).saturating_mul(*p));
                        }
                        None => fired_once.push(*t),
                    }
                    ready.push((Wake::Timer(*t), due));
                }
                _ => {}
            }
        }
        for t in fired_once {
            self.remove(t);
        }

        if self.report_due_ns <= now {
            self.process.report(now);
            let missed = (now - self.report_due_ns) / self.report_period_ns;
            self.report_due_ns += (missed + 1) * self.report_period_ns;
        }
        Ok(())
    }
}
