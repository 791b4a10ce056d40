//! Restart decisions: what launch does when a process dies. Pure (time is a parameter), so the
//! backoff and the give-up rule are unit-tested without processes.
//!
//! The anchors are dora-rs (restart policy, backoff, restart window) and ROS 2 launch
//! (`respawn`, `respawn_delay`): a process that dies is restarted after `restart_delay`,
//! doubled for each restart already made within `restart_window` (so the delay falls back on
//! its own once the process has run a window without dying), capped at `max_restart_delay`;
//! the `max_restarts + 1`-th death within a window gives up on it, loudly.

use std::collections::VecDeque;
use std::time::Duration;

use serde::Deserialize;

/// When a process that ended is started again (`restart` in the launch file).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Restart {
    /// Never: an ended process stays ended.
    Never,
    /// After a failure: a non-zero exit, a death by signal, a hang. Exit 0 means done.
    OnFailure,
    /// After any end, exit 0 included.
    Always,
}

/// A process's restart settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RestartPolicy {
    /// When to restart.
    pub restart: Restart,
    /// Delay before the first restart within a window.
    pub delay: Duration,
    /// Cap of the doubling delay.
    pub max_delay: Duration,
    /// Restarts allowed within `window`; one more death gives up.
    pub max_restarts: u32,
    /// The sliding window restarts are counted in.
    pub window: Duration,
}

/// How a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Death {
    /// It exited with this code.
    Exited(i32),
    /// A signal killed it (not launch's own health kill).
    Signaled(i32),
    /// Launch killed it: no heartbeat for `health_timeout`.
    Hung,
    /// Launch killed it: not ready within `ready_timeout`.
    NotReady,
}

/// The exit code of a process whose configuration or arguments cannot be used
/// (`momac_harness::EXIT_CONFIG`): restarting will not fix it.
pub const EXIT_CONFIG: i32 = momac_harness::EXIT_CONFIG as i32;

impl Death {
    /// A failure (as opposed to a clean exit 0).
    pub fn is_failure(self) -> bool {
        !matches!(self, Death::Exited(0))
    }
}

impl std::fmt::Display for Death {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Death::Exited(0) => write!(f, "exited 0"),
            Death::Exited(EXIT_CONFIG) => write!(f, "exited {EXIT_CONFIG} (bad configuration)"),
            Death::Exited(c) => write!(f, "exited {c}"),
            Death::Signaled(s) => write!(f, "killed by signal {s} ({})", signal_name(s)),
            Death::Hung => write!(f, "killed: stopped heartbeating (hung)"),
            Death::NotReady => write!(f, "killed: never became ready"),
        }
    }
}

/// The usual name of a signal number.
pub fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGHUP => "SIGHUP",
        libc::SIGINT => "SIGINT",
        libc::SIGQUIT => "SIGQUIT",
        libc::SIGILL => "SIGILL",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGKILL => "SIGKILL",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGPIPE => "SIGPIPE",
        libc::SIGTERM => "SIGTERM",
        _ => "signal",
    }
}

/// What to do after a death.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Start it again after `delay`; this is restart number `attempt` within the window.
    Restart {
        /// Wait this long first.
        delay: Duration,
        /// Restarts within the window, this one included.
        attempt: u32,
    },
    /// Leave it ended: the policy says so (`never`, or exit 0 under `on-failure`).
    Done,
    /// Exit code 2: its configuration is unusable; restarting cannot help.
    BadConfig,
    /// Too many restarts within the window: give up on it.
    GiveUp {
        /// Restarts made within the window.
        restarts: u32,
    },
}

/// The restarts of one process within the sliding window.
#[derive(Debug, Clone, Default)]
pub struct RestartHistory {
    restarts_ns: VecDeque<u64>,
}

impl RestartHistory {
    /// Restarts still inside the window ending at `now_ns`.
    pub fn in_window(&mut self, window: Duration, now_ns: u64) -> u32 {
        let window_ns = window.as_nanos().min(u64::MAX as u128) as u64;
        while self
            .restarts_ns
            .front()
            .is_some_and(|&t| now_ns.saturating_sub(t) >= window_ns)
        {
            self.restarts_ns.pop_front();
        }
        self.restarts_ns.len() as u32
    }
}

impl RestartPolicy {
    /// Decides what follows `death` at `now_ns`, recording the restart in `history` when it
    /// is one.
    pub fn decide(&self, history: &mut RestartHistory, death: Death, now_ns: u64) -> Decision {
        if death == Death::Exited(EXIT_CONFIG) {
            return Decision::BadConfig;
        }
        match self.restart {
            Restart::Never => return Decision::Done,
            Restart::OnFailure if !death.is_failure() => return Decision::Done,
            _ => {}
        }
        let made = history.in_window(self.window, now_ns);
        if made >= self.max_restarts {
            return Decision::GiveUp { restarts: made };
        }
        history.restarts_ns.push_back(now_ns);
        Decision::Restart {
            delay: self.delay_after(made),
            attempt: made + 1,
        }
    }

    /// `delay × 2^made`, capped at `max_delay`.
    pub fn delay_after(&self, made: u32) -> Duration {
        let factor = 1u32.checked_shl(made.min(31)).unwrap_or(u32::MAX);
        self.delay
            .checked_mul(factor)
            .unwrap_or(self.max_delay)
            .min(self.max_delay)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn policy(restart: Restart) -> RestartPolicy {
        RestartPolicy {
            restart,
            delay: Duration::from_millis(100),
            max_delay: Duration::from_millis(500),
            max_restarts: 4,
            window: Duration::from_secs(10),
        }
    }

    #[test]
    fn the_delay_doubles_up_to_the_cap_then_it_gives_up() {
        let p = policy(Restart::OnFailure);
        let mut h = RestartHistory::default();
        let delays: Vec<Decision> = (0..5)
            .map(|i| p.decide(&mut h, Death::Exited(1), i * S / 10))
            .collect();
        let ms = |m| Duration::from_millis(m);
        assert_eq!(
            delays,
            vec![
                Decision::Restart {
                    delay: ms(100),
                    attempt: 1
                },
                Decision::Restart {
                    delay: ms(200),
                    attempt: 2
                },
                Decision::Restart {
                    delay: ms(400),
                    attempt: 3
                },
                Decision::Restart {
                    delay: ms(500),
                    attempt: 4
                },
                Decision::GiveUp { restarts: 4 },
            ]
        );
    }

    #[test]
    fn restarts_leave_the_window_and_the_delay_falls_back() {
        let p = policy(Restart::Always);
        let mut h = RestartHistory::default();
        for i in 0..4 {
            assert!(matches!(
                p.decide(&mut h, Death::Hung, i * S),
                Decision::Restart { .. }
            ));
        }
        // 10 s after the first restart it has left the window: one slot free again.
        assert_eq!(
            p.decide(&mut h, Death::Signaled(9), 10 * S),
            Decision::Restart {
                delay: Duration::from_millis(500),
                attempt: 4
            }
        );
        // Long after everything: back to the first delay.
        assert_eq!(
            p.decide(&mut h, Death::Exited(0), 100 * S),
            Decision::Restart {
                delay: Duration::from_millis(100),
                attempt: 1
            }
        );
    }

    #[test]
    fn policies_and_bad_configuration() {
        let mut h = RestartHistory::default();
        assert_eq!(
            policy(Restart::Never).decide(&mut h, Death::Exited(1), 0),
            Decision::Done
        );
        assert_eq!(
            policy(Restart::OnFailure).decide(&mut h, Death::Exited(0), 0),
            Decision::Done
        );
        assert!(matches!(
            policy(Restart::OnFailure).decide(&mut h, Death::NotReady, 0),
            Decision::Restart { .. }
        ));
        assert_eq!(
            policy(Restart::Always).decide(&mut h, Death::Exited(2), 0),
            Decision::BadConfig
        );
        let zero = RestartPolicy {
            max_restarts: 0,
            ..policy(Restart::Always)
        };
        assert_eq!(
            zero.decide(&mut RestartHistory::default(), Death::Exited(1), 0),
            Decision::GiveUp { restarts: 0 }
        );
    }

    #[test]
    fn deaths_read_well() {
        assert_eq!(
            Death::Signaled(9).to_string(),
            "killed by signal 9 (SIGKILL)"
        );
        assert_eq!(Death::Exited(2).to_string(), "exited 2 (bad configuration)");
    }
}
