//! The operator's hold: what a person's Stop and Resume (`operator/request`, from `momac stop`
//! or the live view) decide, and the file that makes the decision outlive the bridge.
//!
//! Sans-IO like [`crate::link`] apart from [`HoldFile`]'s two small file operations: an
//! [`OperatorHold`] is told each request and the time, and answers with an [`OperatorEvent`];
//! the [`Connection`](crate::connection::Connection) carries it out on the link (the robot's
//! Stop at once, control's commands ignored until a Resume, see [`crate::link::Link::hold`]).
//!
//! **Requests apply in the order they were asked.** A request not newer than the last one
//! obeyed is stale and ignored: the channel keeps each living sender's last request as
//! history, and iceoryx2 hands it to a subscriber that connects later (a restarted bridge),
//! so a `live` process that sent Stop before a terminal's Resume would otherwise stop the
//! robot again after a bridge restart. Monotonic stamps order requests across senders (one
//! machine, one `CLOCK_MONOTONIC`); a stamp after now (a sender's bug) counts as now, so it
//! cannot shadow the requests that follow it.
//!
//! **Why a file, not only the history.** A hold must survive a bridge killed and restarted
//! (by launch, within the run): history alone does not do it — the sender may be gone
//! (`momac stop` exits once acknowledged), and iceoryx2 delivers history to a new subscriber
//! only on the publisher's next send. So bridge writes the last request it obeyed to
//! [`HOLD_FILE`] in the run's session folder (replaced atomically, written after the Stop frame
//! went out) and starts from it: held if it was a Stop. The file keeps Resumes too, so the
//! order above holds across restarts. Without a session folder (bridge started by hand) the
//! hold lives as long as the bridge. A file that cannot be read or parsed holds the robot:
//! unsure is stopped.

use std::fmt;
use std::path::{Path, PathBuf};

use momac_types::msg::{OperatorAction, OperatorRequest, RequestSource};

/// The file in the session folder that keeps the last operator request bridge obeyed.
pub const HOLD_FILE: &str = "operator-request";

/// An operator request bridge obeyed: what [`HOLD_FILE`] keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Obeyed {
    /// Stop or Resume.
    pub action: OperatorAction,
    /// When it was asked, monotonic ns (a stamp after its arrival: the arrival).
    pub stamp_ns: u64,
    /// The sender's number for it.
    pub request_id: u32,
    /// Its [`RequestSource`] code (kept as is: a source this build does not know is still a
    /// valid sender).
    pub source: u8,
}

impl Obeyed {
    /// The hold put in place when [`HOLD_FILE`] exists but cannot be read: a Stop older than
    /// any request, so the next one applies.
    pub const UNREADABLE: Obeyed = Obeyed {
        action: OperatorAction::Stop,
        stamp_ns: 0,
        request_id: 0,
        source: 0,
    };

    /// Whether it holds the robot.
    pub fn holds(&self) -> bool {
        self.action == OperatorAction::Stop
    }

    /// Its line in [`HOLD_FILE`], e.g. `stop stamp_ns=1234 request_id=3 source=terminal`.
    pub fn to_line(&self) -> String {
        format!(
            "{} stamp_ns={} request_id={} source={}\n",
            action_name(self.action),
            self.stamp_ns,
            self.request_id,
            SourceName(self.source)
        )
    }

    /// Reads [`Obeyed::to_line`] back; the error says what is wrong with it.
    pub fn parse(text: &str) -> Result<Obeyed, String> {
        let mut words = text.split_whitespace();
        let action = match words.next() {
            Some("stop") => OperatorAction::Stop,
            Some("resume") => OperatorAction::Resume,
            Some(w) => return Err(format!("action {w:?} is neither stop nor resume")),
            None => return Err("empty".into()),
        };
        let mut field = |key: &str| {
            let word = words
                .next()
                .ok_or_else(|| format!("no {key}= after {:?}", action_name(action)))?;
            word.strip_prefix(key)
                .and_then(|w| w.strip_prefix('='))
                .ok_or_else(|| format!("{word:?} where {key}= belongs"))
        };
        let stamp = field("stamp_ns")?;
        let stamp_ns = stamp
            .parse()
            .map_err(|e| format!("stamp_ns {stamp:?}: {e}"))?;
        let id = field("request_id")?;
        let request_id = id.parse().map_err(|e| format!("request_id {id:?}: {e}"))?;
        let source = field("source")?;
        let source = match RequestSource::ALL
            .iter()
            .find(|s| source_name(**s) == source)
        {
            Some(s) => s.code(),
            None => source
                .parse()
                .map_err(|_| format!("source {source:?} is not a source name or code"))?,
        };
        if let Some(extra) = words.next() {
            return Err(format!("unexpected {extra:?} after source="));
        }
        Ok(Obeyed {
            action,
            stamp_ns,
            request_id,
            source,
        })
    }
}

impl fmt::Display for Obeyed {
    /// `Stop request 3 from terminal`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let action = match self.action {
            OperatorAction::Stop => "Stop",
            OperatorAction::Resume => "Resume",
        };
        write!(
            f,
            "{action} request {} from {}",
            self.request_id,
            SourceName(self.source)
        )
    }
}

fn action_name(a: OperatorAction) -> &'static str {
    match a {
        OperatorAction::Stop => "stop",
        OperatorAction::Resume => "resume",
    }
}

fn source_name(s: RequestSource) -> &'static str {
    match s {
        RequestSource::Terminal => "terminal",
        RequestSource::Live => "live",
    }
}

/// A source code as its name (`terminal`, `live`), or the number for one this build does not
/// know.
struct SourceName(u8);

impl fmt::Display for SourceName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match RequestSource::from_code(self.0) {
            Some(s) => f.write_str(source_name(s)),
            None => write!(f, "{}", self.0),
        }
    }
}

/// What an operator request (or the restored file) decided, for the caller to carry out, log
/// and persist.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OperatorEvent {
    /// The robot is held by `by`: its Stop is queued at once (or right after the handshake
    /// when the link is not up), control's commands are ignored until a Resume.
    Held {
        /// The Stop.
        by: Obeyed,
        /// Restored from [`HOLD_FILE`] at start rather than just asked.
        restored: bool,
    },
    /// The hold was released by `by`: control's commands go through again.
    Released {
        /// The Resume.
        by: Obeyed,
        /// Since the Stop was asked, ns.
        held_ns: u64,
        /// Control's commands ignored during the hold (by this bridge).
        commands_ignored: u64,
    },
    /// A newer request that changes nothing (a Stop while held, a Resume while free).
    Repeated(Obeyed),
    /// A request not newer than the one in force (history handed over again, a sender
    /// repeating itself until acknowledged): ignored.
    Stale {
        /// The request's id.
        request_id: u32,
        /// Its stamp, monotonic ns.
        stamp_ns: u64,
        /// The request in force.
        in_force: Obeyed,
    },
    /// An action code this build does not know: ignored.
    UnknownAction {
        /// The code.
        code: u8,
        /// The request's id.
        request_id: u32,
        /// Its source code.
        source: u8,
    },
}

impl OperatorEvent {
    /// The request to write to [`HOLD_FILE`], for the events that change what is in force.
    pub fn to_persist(&self) -> Option<&Obeyed> {
        match self {
            OperatorEvent::Held {
                by,
                restored: false,
            }
            | OperatorEvent::Released { by, .. }
            | OperatorEvent::Repeated(by) => Some(by),
            _ => None,
        }
    }
}

/// The operator's decisions, in order.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct OperatorHold {
    last: Option<Obeyed>,
    /// The stamp of the Stop that began the hold in force (a repeated Stop does not move it).
    held_since_ns: Option<u64>,
}

impl OperatorHold {
    /// Starting from `last`, the request obeyed before (read from [`HOLD_FILE`]), if any.
    pub fn new(last: Option<Obeyed>) -> Self {
        Self {
            last,
            held_since_ns: last.filter(Obeyed::holds).map(|o| o.stamp_ns),
        }
    }

    /// The Stop holding the robot, if any.
    pub fn held_by(&self) -> Option<&Obeyed> {
        self.last.as_ref().filter(|o| o.holds())
    }

    /// The last request obeyed.
    pub fn last(&self) -> Option<&Obeyed> {
        self.last.as_ref()
    }

    /// A request arrived at `now_ns`. [`OperatorEvent::Released`]'s `commands_ignored` is
    /// left 0 for the caller (the link counts them).
    pub fn request(&mut self, req: &OperatorRequest, now_ns: u64) -> OperatorEvent {
        let Some(action) = req.action() else {
            return OperatorEvent::UnknownAction {
                code: req.action,
                request_id: req.request_id,
                source: req.source,
            };
        };
        let obeyed = Obeyed {
            action,
            stamp_ns: req.stamp_ns.min(now_ns),
            request_id: req.request_id,
            source: req.source,
        };
        if let Some(in_force) = self.last
            && obeyed.stamp_ns <= in_force.stamp_ns
        {
            return OperatorEvent::Stale {
                request_id: req.request_id,
                stamp_ns: req.stamp_ns,
                in_force,
            };
        }
        self.last = Some(obeyed);
        match (self.held_since_ns, action) {
            (None, OperatorAction::Stop) => {
                self.held_since_ns = Some(obeyed.stamp_ns);
                OperatorEvent::Held {
                    by: obeyed,
                    restored: false,
                }
            }
            (Some(since), OperatorAction::Resume) => {
                self.held_since_ns = None;
                OperatorEvent::Released {
                    by: obeyed,
                    held_ns: now_ns.saturating_sub(since),
                    commands_ignored: 0,
                }
            }
            _ => OperatorEvent::Repeated(obeyed),
        }
    }
}

/// Why [`HOLD_FILE`] could not be used.
#[derive(Debug, thiserror::Error)]
pub enum HoldFileError {
    /// It exists but could not be read.
    #[error("{path}: cannot read the operator's last request: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// It does not hold one request line.
    #[error("{path}: not an operator request ({why}): {text:?}")]
    Garbled {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
        /// What it holds (its first line).
        text: String,
    },
    /// It could not be written.
    #[error("{path}: cannot write the operator's last request: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
}

/// What [`HoldFile::restore`] found.
#[derive(Debug)]
pub struct Restored {
    /// The request to start from (a fail-safe [`Obeyed::UNREADABLE`] Stop when the file
    /// exists but is unusable).
    pub last: Option<Obeyed>,
    /// Why the file was unusable.
    pub problem: Option<HoldFileError>,
}

/// [`HOLD_FILE`] in a session folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HoldFile {
    path: PathBuf,
}

impl HoldFile {
    /// The file in session folder `dir`.
    pub fn in_session(dir: &Path) -> Self {
        Self {
            path: dir.join(HOLD_FILE),
        }
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Reads the request obeyed before (`None`: no file, no request yet in this session).
    pub fn load(&self) -> Result<Option<Obeyed>, HoldFileError> {
        let text = match std::fs::read_to_string(&self.path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => {
                return Err(HoldFileError::Read {
                    path: self.path.clone(),
                    source,
                });
            }
        };
        Obeyed::parse(&text)
            .map(Some)
            .map_err(|why| HoldFileError::Garbled {
                path: self.path.clone(),
                why,
                text: text.lines().next().unwrap_or_default().to_string(),
            })
    }

    /// [`HoldFile::load`], with an unusable file read as a hold: what to start from.
    pub fn restore(&self) -> Restored {
        match self.load() {
            Ok(last) => Restored {
                last,
                problem: None,
            },
            Err(e) => Restored {
                last: Some(Obeyed::UNREADABLE),
                problem: Some(e),
            },
        }
    }

    /// Replaces the file with `obeyed` (a new file renamed over the old: a kill mid-write
    /// leaves the old request or the new one, never half a line). Not synced to disk: it must
    /// outlive the bridge, not the machine.
    pub fn save(&self, obeyed: &Obeyed) -> Result<(), HoldFileError> {
        let tmp = self.path.with_extension("new");
        let write = |source| HoldFileError::Write {
            path: self.path.clone(),
            source,
        };
        std::fs::write(&tmp, obeyed.to_line()).map_err(write)?;
        std::fs::rename(&tmp, &self.path).map_err(write)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(action: OperatorAction, id: u32, stamp_ns: u64) -> OperatorRequest {
        OperatorRequest::new(action, RequestSource::Terminal, id, stamp_ns)
    }

    #[test]
    fn stop_holds_resume_releases_and_repeats_change_nothing() {
        let mut h = OperatorHold::default();
        let e = h.request(&req(OperatorAction::Stop, 1, 100), 110);
        assert!(matches!(e, OperatorEvent::Held { by, restored: false } if by.request_id == 1));
        assert_eq!(h.held_by().map(|o| o.stamp_ns), Some(100));
        let e = h.request(&req(OperatorAction::Stop, 2, 200), 210);
        assert!(matches!(e, OperatorEvent::Repeated(o) if o.request_id == 2));
        assert!(h.held_by().is_some());
        let e = h.request(&req(OperatorAction::Resume, 3, 300), 350);
        // Held since the first Stop, not the repeated one.
        assert!(
            matches!(e, OperatorEvent::Released { by, held_ns: 250, .. } if by.request_id == 3)
        );
        assert!(h.held_by().is_none());
        let e = h.request(&req(OperatorAction::Resume, 4, 400), 410);
        assert!(matches!(e, OperatorEvent::Repeated(_)));
    }

    #[test]
    fn a_request_not_newer_than_the_one_in_force_is_stale() {
        // A live view's Stop, then a terminal's Resume; the live view's Stop again (history
        // handed to a restarted bridge) must not hold the robot.
        let mut h = OperatorHold::default();
        h.request(&req(OperatorAction::Stop, 1, 100), 100);
        h.request(&req(OperatorAction::Resume, 7, 200), 200);
        let e = h.request(&req(OperatorAction::Stop, 1, 100), 300);
        assert!(
            matches!(e, OperatorEvent::Stale { request_id: 1, in_force, .. } if in_force.request_id == 7)
        );
        assert!(h.held_by().is_none());
        // The same request again (a sender repeating until acknowledged) is stale too.
        assert!(matches!(
            h.request(&req(OperatorAction::Resume, 7, 200), 310),
            OperatorEvent::Stale { .. }
        ));
        assert_eq!(h.last().unwrap().request_id, 7);
    }

    #[test]
    fn a_stamp_from_the_future_counts_as_now() {
        let mut h = OperatorHold::default();
        let e = h.request(&req(OperatorAction::Stop, 1, u64::MAX), 1_000);
        assert!(matches!(e, OperatorEvent::Held { by, .. } if by.stamp_ns == 1_000));
        // So the Resume that follows still applies.
        assert!(matches!(
            h.request(&req(OperatorAction::Resume, 2, 2_000), 2_000),
            OperatorEvent::Released { .. }
        ));
    }

    #[test]
    fn unknown_action_codes_are_ignored() {
        let mut h = OperatorHold::default();
        let mut r = req(OperatorAction::Stop, 9, 100);
        for code in [0, 3, 255] {
            r.action = code;
            assert_eq!(
                h.request(&r, 100),
                OperatorEvent::UnknownAction {
                    code,
                    request_id: 9,
                    source: RequestSource::Terminal.code()
                }
            );
        }
        assert_eq!(h.last(), None);
    }

    #[test]
    fn what_changes_the_request_in_force_is_persisted() {
        let o = Obeyed {
            action: OperatorAction::Stop,
            stamp_ns: 1,
            request_id: 1,
            source: 1,
        };
        let restored = OperatorEvent::Held {
            by: o,
            restored: true,
        };
        assert_eq!(restored.to_persist(), None, "already in the file");
        assert_eq!(OperatorEvent::Repeated(o).to_persist(), Some(&o));
        let stale = OperatorEvent::Stale {
            request_id: 1,
            stamp_ns: 1,
            in_force: o,
        };
        assert_eq!(stale.to_persist(), None);
    }

    #[test]
    fn the_file_line_reads_back_and_garbage_says_why() {
        for o in [
            Obeyed {
                action: OperatorAction::Stop,
                stamp_ns: 123_456_789_012,
                request_id: 3,
                source: RequestSource::Terminal.code(),
            },
            Obeyed {
                action: OperatorAction::Resume,
                stamp_ns: 5,
                request_id: u32::MAX,
                source: 77,
            },
        ] {
            assert_eq!(Obeyed::parse(&o.to_line()), Ok(o), "{}", o.to_line());
        }
        assert_eq!(
            Obeyed::parse("stop stamp_ns=5 request_id=3 source=live").map(|o| o.to_string()),
            Ok("Stop request 3 from live".to_string())
        );
        for (text, why) in [
            ("", "empty"),
            ("halt stamp_ns=1", "neither stop nor resume"),
            ("stop stamp_ns=x request_id=1 source=live", "stamp_ns \"x\""),
            ("stop request_id=1", "where stamp_ns= belongs"),
            ("stop stamp_ns=1 request_id=1", "no source="),
            ("stop stamp_ns=1 request_id=1 source=moon", "not a source"),
            ("stop stamp_ns=1 request_id=1 source=live x", "unexpected"),
        ] {
            let e = Obeyed::parse(text).unwrap_err();
            assert!(e.contains(why), "{text:?}: {e}");
        }
    }

    #[test]
    fn the_file_is_replaced_and_an_unreadable_one_holds() {
        let dir = tempfile::tempdir().unwrap();
        let f = HoldFile::in_session(dir.path());
        assert_eq!(f.load().unwrap(), None);
        let r = f.restore();
        assert!(r.last.is_none() && r.problem.is_none());
        let stop = Obeyed {
            action: OperatorAction::Stop,
            stamp_ns: 10,
            request_id: 1,
            source: 2,
        };
        f.save(&stop).unwrap();
        assert_eq!(f.load().unwrap(), Some(stop));
        let resume = Obeyed {
            action: OperatorAction::Resume,
            stamp_ns: 20,
            ..stop
        };
        f.save(&resume).unwrap();
        assert_eq!(f.load().unwrap(), Some(resume));
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "no temporary left"
        );
        std::fs::write(f.path(), "stop stamp_ns=").unwrap();
        let r = f.restore();
        assert_eq!(r.last, Some(Obeyed::UNREADABLE));
        let msg = r.problem.unwrap().to_string();
        assert!(msg.contains(HOLD_FILE) && msg.contains("stamp_ns"), "{msg}");
    }
}
