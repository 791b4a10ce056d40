//! What viewers asked and wait for: parameter sets waiting for their owners' `config/status`,
//! stops and resumes waiting for bridge's telemetry to show the hold. Generic over the
//! responders (the server's one-shot reply handles), so it is tested without a server.

use momac_types::msg::ConfigStatus;

/// A parameter set waiting for its owners.
#[derive(Debug)]
struct PendingSet<P> {
    waiting: Vec<(u32, String)>,
    accepted: Vec<(String, String)>,
    problems: Vec<String>,
    responder: P,
    deadline_ns: u64,
}

/// A parameter set answered (or timed out).
#[derive(Debug)]
pub struct SetDone<P> {
    /// Where the answer goes.
    pub responder: P,
    /// Keys applied, with their TOML literals.
    pub accepted: Vec<(String, String)>,
    /// Why the others were not (refusals, timeouts, bad values), one line each.
    pub problems: Vec<String>,
}

#[derive(Debug)]
struct PendingHold<S> {
    want_hold: bool,
    request_id: u32,
    responder: S,
    asked_ns: u64,
    deadline_ns: u64,
}

/// A stop or resume confirmed by bridge (how long after the request, ns), or not.
#[derive(Debug)]
pub struct HoldDone<S> {
    /// Where the answer goes.
    pub responder: S,
    /// Whether it was a stop.
    pub want_hold: bool,
    /// The confirmation's delay, or why there was none.
    pub result: Result<u64, String>,
}

/// The open requests.
#[derive(Debug)]
pub struct Desk<P, S> {
    next_id: u32,
    sets: Vec<PendingSet<P>>,
    holds: Vec<PendingHold<S>>,
    timeout_ns: u64,
}

impl<P, S> Desk<P, S> {
    /// Requests unanswered after `timeout_ns` fail.
    pub fn new(timeout_ns: u64) -> Self {
        Self {
            next_id: 0,
            sets: Vec::new(),
            holds: Vec::new(),
            timeout_ns,
        }
    }

    /// A fresh request id (never 0).
    pub fn request_id(&mut self) -> u32 {
        self.next_id = self.next_id.wrapping_add(1).max(1);
        self.next_id
    }

    /// A set whose updates `waiting` (request id, key) were published, and whose other
    /// parameters were already refused for `problems`; done at once when nothing waits.
    pub fn expect_set(
        &mut self,
        waiting: Vec<(u32, String)>,
        problems: Vec<String>,
        responder: P,
        now_ns: u64,
    ) -> Option<SetDone<P>> {
        if waiting.is_empty() {
            return Some(SetDone {
                responder,
                accepted: Vec::new(),
                problems,
            });
        }
        self.sets.push(PendingSet {
            waiting,
            accepted: Vec::new(),
            problems,
            responder,
            deadline_ns: now_ns + self.timeout_ns,
        });
        None
    }

    /// An owner's answer; the set it completes, if any.
    pub fn on_status(&mut self, status: &ConfigStatus) -> Option<SetDone<P>> {
        let k = self
            .sets
            .iter()
            .position(|s| s.waiting.iter().any(|(id, _)| *id == status.request_id))?;
        let set = &mut self.sets[k];
        set.waiting.retain(|(id, _)| *id != status.request_id);
        if status.is_accepted() {
            set.accepted
                .push((status.key().to_owned(), status.value().to_owned()));
        } else {
            set.problems.push(format!(
                "{} refused {} = {}: {}",
                status.owner.as_str(),
                status.key(),
                status.value(),
                status.reason()
            ));
        }
        set.waiting.is_empty().then(|| {
            let s = self.sets.remove(k);
            SetDone {
                responder: s.responder,
                accepted: s.accepted,
                problems: s.problems,
            }
        })
    }

    /// A stop (`want_hold`) or resume, request `request_id`, was published at `now_ns`.
    pub fn expect_hold(&mut self, want_hold: bool, request_id: u32, responder: S, now_ns: u64) {
        self.holds.push(PendingHold {
            want_hold,
            request_id,
            responder,
            asked_ns: now_ns,
            deadline_ns: now_ns + self.timeout_ns,
        });
    }

    /// Bridge's telemetry says the robot is held (or not) at `now_ns`: the requests it
    /// confirms.
    pub fn on_hold(&mut self, hold: bool, now_ns: u64) -> Vec<HoldDone<S>> {
        let (done, open): (Vec<_>, Vec<_>) = std::mem::take(&mut self.holds)
            .into_iter()
            .partition(|h| h.want_hold == hold);
        self.holds = open;
        done.into_iter()
            .map(|h| HoldDone {
                responder: h.responder,
                want_hold: h.want_hold,
                result: Ok(now_ns.saturating_sub(h.asked_ns)),
            })
            .collect()
    }

    /// The requests whose time is up at `now_ns`, failed with the reason.
    pub fn expire(&mut self, now_ns: u64) -> (Vec<SetDone<P>>, Vec<HoldDone<S>>) {
        let timeout_ms = self.timeout_ns / 1_000_000;
        let (late, open): (Vec<_>, Vec<_>) = std::mem::take(&mut self.sets)
            .into_iter()
            .partition(|s| s.deadline_ns <= now_ns);
        self.sets = open;
        let sets = late
            .into_iter()
            .map(|mut s| {
                for (_, key) in &s.waiting {
                    s.problems.push(format!(
                        "no process answered for {key} within {timeout_ms} ms (is its owner running?)"
                    ));
                }
                SetDone {
                    responder: s.responder,
                    accepted: s.accepted,
                    problems: s.problems,
                }
            })
            .collect();
        let (late, open): (Vec<_>, Vec<_>) = std::mem::take(&mut self.holds)
            .into_iter()
            .partition(|h| h.deadline_ns <= now_ns);
        self.holds = open;
        let holds = late
            .into_iter()
            .map(|h| HoldDone {
                responder: h.responder,
                want_hold: h.want_hold,
                result: Err(format!(
                    "the {} was sent, but bridge's telemetry did not confirm it within {timeout_ms} ms \
                     (is bridge running and the robot connected?)",
                    if h.want_hold { "stop" } else { "resume" }
                )),
            })
            .collect();
        (sets, holds)
    }

    /// The stops and resumes still unconfirmed: whether each is a stop, its request id and
    /// when it was asked (to send again, unchanged: bridge ignores a repeat of what it obeyed,
    /// and obeys it if the first copy never reached it — a bridge restarting at that moment).
    pub fn unconfirmed_holds(&self) -> impl Iterator<Item = (bool, u32, u64)> + '_ {
        self.holds
            .iter()
            .map(|h| (h.want_hold, h.request_id, h.asked_ns))
    }

    /// Whether anything waits.
    pub fn is_idle(&self) -> bool {
        self.sets.is_empty() && self.holds.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::msg::ConfigUpdate;

    #[test]
    fn a_set_completes_when_every_owner_answered_and_refusals_say_why() {
        let mut desk: Desk<&str, ()> = Desk::new(3_000_000_000);
        let (a, b) = (desk.request_id(), desk.request_id());
        assert_ne!(a, b);
        let keys = vec![
            (a, "segment.threshold".into()),
            (b, "platform.max_speed_mm_s".into()),
        ];
        assert!(
            desk.expect_set(keys, vec!["x is not tunable".into()], "r", 0)
                .is_none()
        );
        let ua = ConfigUpdate::new(a, "segment.threshold", "180", 1).unwrap();
        let ub = ConfigUpdate::new(b, "platform.max_speed_mm_s", "-1.0", 1).unwrap();
        assert!(
            desk.on_status(&ConfigStatus::accepted(&ua, "segment", 40, 2))
                .is_none()
        );
        let done = desk
            .on_status(&ConfigStatus::refused(&ub, "control", "must be > 0", 3))
            .expect("both answered");
        assert_eq!(done.responder, "r");
        assert_eq!(
            done.accepted,
            vec![("segment.threshold".into(), "180".into())]
        );
        assert_eq!(done.problems.len(), 2);
        assert!(
            done.problems[1]
                .contains("control refused platform.max_speed_mm_s = -1.0: must be > 0")
        );
        assert!(desk.is_idle());
        // A status for nothing pending (another viewer's, a tool's) changes nothing.
        assert!(
            desk.on_status(&ConfigStatus::accepted(&ua, "segment", 40, 2))
                .is_none()
        );
    }

    #[test]
    fn unanswered_requests_time_out_with_a_reason_and_holds_are_confirmed_by_telemetry() {
        let mut desk: Desk<u8, u8> = Desk::new(1_000);
        let id = desk.request_id();
        assert!(
            desk.expect_set(vec![(id, "segment.threshold".into())], vec![], 1, 0)
                .is_none()
        );
        desk.expect_hold(true, 11, 2, 10);
        desk.expect_hold(false, 12, 3, 20);
        assert_eq!(
            desk.unconfirmed_holds().collect::<Vec<_>>(),
            vec![(true, 11, 10), (false, 12, 20)]
        );
        let confirmed = desk.on_hold(true, 510);
        assert_eq!(confirmed.len(), 1);
        assert_eq!(desk.unconfirmed_holds().count(), 1);
        assert_eq!(
            (confirmed[0].responder, confirmed[0].result.clone()),
            (2, Ok(500))
        );
        let (sets, holds) = desk.expire(999);
        assert!(sets.is_empty() && holds.is_empty());
        let (sets, holds) = desk.expire(1_020);
        assert_eq!(sets.len(), 1);
        assert!(sets[0].problems[0].contains("no process answered for segment.threshold"));
        assert_eq!(holds.len(), 1);
        assert!(
            holds[0]
                .result
                .as_ref()
                .unwrap_err()
                .contains("resume was sent")
        );
        assert!(desk.is_idle());
        // Nothing pending: an empty set is answered at once.
        assert!(desk.expect_set(vec![], vec!["bad".into()], 9, 0).is_some());
    }
}
