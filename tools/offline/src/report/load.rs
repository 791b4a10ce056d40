//! Reading a session for the report: every JSON topic decoded into its mirror, each message
//! with the recorder's log time and the monotonic instant it stands for, and the one clock
//! that puts both on the page's time axis.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use momac_recording_file::{RecordingError, Session};
use momac_recording_schema::json::{
    ActuatorCommandJson, HeartbeatJson, MissedJson, ProcessStatsJson, RobotTelemetryJson,
    TargetEstimateJson, WorldTruthJson,
};
use momac_recording_schema::topics;
use serde::de::DeserializeOwned;

use crate::progress::{Progress, Unit, message_total};

/// One decoded message.
#[derive(Debug, Clone)]
pub(crate) struct Stamped<T> {
    /// When the recorder received it, ns since the Unix epoch.
    pub log_ns: u64,
    /// The monotonic instant the message stands for (0 = it carries none).
    pub mono_ns: u64,
    /// The message.
    pub msg: T,
}

/// Everything the report reads from a session.
#[derive(Debug, Default)]
pub(crate) struct Recording {
    /// The recording files, in the order they were written.
    pub files: Vec<PathBuf>,
    /// Messages read, all topics.
    pub messages: u64,
    /// Messages per topic.
    pub per_topic: BTreeMap<String, u64>,
    /// Messages of a JSON topic that did not decode into their mirror, per topic.
    pub undecodable: BTreeMap<String, u64>,
    /// `/sim/world`, by time.
    pub world: Vec<Stamped<WorldTruthJson>>,
    /// `/vision/estimate` (stamped at capture), by time.
    pub estimates: Vec<Stamped<TargetEstimateJson>>,
    /// `/control/command` (stamped at control), by time.
    pub commands: Vec<Stamped<ActuatorCommandJson>>,
    /// `/robot/telemetry` (stamped at reception), by time.
    pub telemetry: Vec<Stamped<RobotTelemetryJson>>,
    /// `/process/stats`.
    pub stats: Vec<Stamped<ProcessStatsJson>>,
    /// `/process/heartbeat`.
    pub heartbeats: Vec<Stamped<HeartbeatJson>>,
    /// `/recorder/missed`.
    pub missed: Vec<Stamped<MissedJson>>,
    /// The configuration files the recorder stored (`momac.config`): path → text.
    pub config_files: BTreeMap<String, String>,
    /// Seconds from the first to the last message's log time.
    pub duration_s: f64,
    /// The page's clock.
    pub clock: Clock,
}

/// The page's time axis: seconds since the first recorded message. Log times (epoch) map
/// directly; monotonic stamps map through the smallest observed `log − mono` (the delivery
/// delay of the fastest message), so a message sits where its publisher stamped it rather
/// than where the recorder happened to drain it.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Clock {
    /// The first message's log time, ns since the epoch (0 for an empty recording).
    pub t0_log_ns: u64,
    /// Epoch minus monotonic, ns (`None`: no message carried a monotonic stamp).
    pub offset_ns: Option<i128>,
}

impl Clock {
    /// Seconds since the first message of a log time.
    pub fn log_s(&self, log_ns: u64) -> f64 {
        (i128::from(log_ns) - i128::from(self.t0_log_ns)) as f64 * 1e-9
    }

    /// Seconds since the first message of a message: its monotonic stamp when it has one and
    /// the clock can map it, else its log time.
    pub fn of<T>(&self, m: &Stamped<T>) -> f64 {
        match (m.mono_ns, self.offset_ns) {
            (0, _) | (_, None) => self.log_s(m.log_ns),
            (mono, Some(off)) => {
                (i128::from(mono) + off - i128::from(self.t0_log_ns)) as f64 * 1e-9
            }
        }
    }
}

/// Reads the session at `path` (a folder or one `.mcap`), advancing `progress` by message.
pub(crate) fn load(path: &Path, progress: &mut Progress) -> Result<Recording, RecordingError> {
    let session = Session::open(path)?;
    progress.begin(message_total(&session), Unit::Messages);
    let mut rec = Recording {
        files: session
            .files()
            .iter()
            .map(|f| f.path().to_owned())
            .collect(),
        ..Recording::default()
    };
    for (name, map) in session.metadata()? {
        if name == topics::METADATA_CONFIG {
            rec.config_files.extend(map);
        }
    }
    let mut first_log: Option<u64> = None;
    let mut last_log: u64 = 0;
    let mut offset: Option<i128> = None;
    session.for_each_message(|m| {
        progress.add(1);
        rec.messages += 1;
        *rec.per_topic.entry(m.topic.to_owned()).or_insert(0) += 1;
        first_log = Some(first_log.map_or(m.log_time_ns, |f| f.min(m.log_time_ns)));
        last_log = last_log.max(m.log_time_ns);
        let mono = rec.decode(m.topic, m.log_time_ns, m.data);
        if mono != 0 {
            let d = i128::from(m.log_time_ns) - i128::from(mono);
            offset = Some(offset.map_or(d, |o| o.min(d)));
        }
        Ok(())
    })?;
    rec.clock = Clock {
        t0_log_ns: first_log.unwrap_or(0),
        offset_ns: offset,
    };
    let clock = rec.clock;
    rec.duration_s = clock.log_s(last_log).max(0.0);
    let by_time = |a: f64, b: f64| a.total_cmp(&b);
    rec.world.sort_by(|a, b| by_time(clock.of(a), clock.of(b)));
    rec.estimates
        .sort_by(|a, b| by_time(clock.of(a), clock.of(b)));
    rec.commands
        .sort_by(|a, b| by_time(clock.of(a), clock.of(b)));
    rec.telemetry
        .sort_by(|a, b| by_time(clock.of(a), clock.of(b)));
    Ok(rec)
}

impl Recording {
    /// Decodes one message into its list; returns the monotonic instant its publisher stamped
    /// it at (0 = none, or not a topic the report reads), for the clock.
    fn decode(&mut self, topic: &str, log_ns: u64, data: &[u8]) -> u64 {
        fn push<T: DeserializeOwned>(
            list: &mut Vec<Stamped<T>>,
            bad: &mut BTreeMap<String, u64>,
            topic: &str,
            log_ns: u64,
            data: &[u8],
            stamps: impl Fn(&T) -> (u64, u64),
        ) -> u64 {
            match serde_json::from_slice::<T>(data) {
                Ok(msg) => {
                    let (mono_ns, published_ns) = stamps(&msg);
                    list.push(Stamped {
                        log_ns,
                        mono_ns,
                        msg,
                    });
                    published_ns
                }
                Err(_) => {
                    *bad.entry(topic.to_owned()).or_insert(0) += 1;
                    0
                }
            }
        }
        let bad = &mut self.undecodable;
        // (the instant plotted, the instant published): an estimate is plotted at its frame's
        // capture (where the truth was what it measured) but was published at triangulate.
        match topic {
            t if t == topics::WORLD.name => push(
                &mut self.world,
                bad,
                t,
                log_ns,
                data,
                |w: &WorldTruthJson| (w.stamp_ns, w.stamp_ns),
            ),
            t if t == topics::ESTIMATE.name => push(
                &mut self.estimates,
                bad,
                t,
                log_ns,
                data,
                |e: &TargetEstimateJson| (e.trace.stamps.capture_ns, e.trace.stamps.triangulate_ns),
            ),
            t if t == topics::COMMAND.name => push(
                &mut self.commands,
                bad,
                t,
                log_ns,
                data,
                |c: &ActuatorCommandJson| (c.trace.stamps.control_ns, c.trace.stamps.control_ns),
            ),
            t if t == topics::TELEMETRY.name => push(
                &mut self.telemetry,
                bad,
                t,
                log_ns,
                data,
                |r: &RobotTelemetryJson| (r.received_ns, r.received_ns),
            ),
            t if t == topics::STATS.name => push(
                &mut self.stats,
                bad,
                t,
                log_ns,
                data,
                |s: &ProcessStatsJson| (s.stamp_ns, s.stamp_ns),
            ),
            t if t == topics::HEARTBEAT.name => push(
                &mut self.heartbeats,
                bad,
                t,
                log_ns,
                data,
                |h: &HeartbeatJson| (h.stamp_ns, h.stamp_ns),
            ),
            // At its log time: the recorder writes it the moment it stamps it, and recordings
            // made before its stamp was monotonic carry an epoch one there (which, taken for a
            // monotonic stamp, would shift the page's clock by the epoch).
            t if t == topics::MISSED.name => {
                push(&mut self.missed, bad, t, log_ns, data, |_: &MissedJson| {
                    (0, 0)
                })
            }
            _ => 0,
        }
    }

    /// The text of the stored configuration file named `file_name` (`robot.toml`, …).
    pub fn config_file(&self, file_name: &str) -> Option<(&str, &str)> {
        self.config_files
            .iter()
            .find(|(path, _)| Path::new(path).file_name().is_some_and(|n| n == file_name))
            .map(|(p, t)| (p.as_str(), t.as_str()))
    }
}
