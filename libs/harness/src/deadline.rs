//! One timer at a sans-IO state machine's next deadline: the binary asks the machine when it
//! next needs a wake (`next_deadline_ns`) and keeps exactly one one-shot timer there, so the
//! loop sleeps until the earliest thing due and never polls.

use std::time::Duration;

use crate::event_loop::{EventLoop, Token};

/// A one-shot [`EventLoop`] timer at an absolute `CLOCK_MONOTONIC` instant, re-armed only when
/// the instant moves.
#[derive(Debug, Default)]
pub struct Deadline(Option<(Token, u64)>);

impl Deadline {
    /// Whether `token` is this timer's wake.
    pub fn is(&self, token: Token) -> bool {
        self.0.is_some_and(|(t, _)| t == token)
    }

    /// When it is due, if armed.
    pub fn due_ns(&self) -> Option<u64> {
        self.0.map(|(_, d)| d)
    }

    /// Records that its wake was delivered (the loop unregisters a fired one-shot itself).
    pub fn fired(&mut self) {
        self.0 = None;
    }

    /// Due exactly at `due_ns`; `None` disarms it. Unchanged when already due then.
    pub fn set(&mut self, lp: &mut EventLoop<'_>, due_ns: Option<u64>) {
        if due_ns.is_some() && self.due_ns() == due_ns {
            return;
        }
        self.disarm(lp);
        if let Some(due) = due_ns {
            self.arm(lp, due);
        }
    }

    /// Due at `due_ns` unless already due as soon or sooner; `None` leaves it as it is (for a
    /// machine that only ever asks to be woken earlier).
    pub fn bring_forward(&mut self, lp: &mut EventLoop<'_>, due_ns: Option<u64>) {
        let Some(due) = due_ns else { return };
        if self.due_ns().is_some_and(|d| d <= due) {
            return;
        }
        self.disarm(lp);
        self.arm(lp, due);
    }

    fn disarm(&mut self, lp: &mut EventLoop<'_>) {
        if let Some((t, _)) = self.0.take() {
            lp.unwatch(t);
        }
    }

    fn arm(&mut self, lp: &mut EventLoop<'_>, due_ns: u64) {
        let delay = Duration::from_nanos(due_ns.saturating_sub(lp.now_ns()));
        self.0 = Some((lp.after(delay), due_ns));
    }
}
