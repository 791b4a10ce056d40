//! What the writer thread does with the messages it is handed: write them to the session's
//! files, guarding the disk ([`Continuous`]), or keep the last seconds of them in RAM and write
//! those on request ([`BlackBox`]).
//!
//! The disk guard: below `min_free_bytes` of free space the open file is finished cleanly
//! (the recorder says so first, on `/recorder/missed`) and nothing is written until the space
//! is back; a write that fails because the disk is full leaves the file as it is — readable
//! up to its last whole chunk, `momac recover` finishes it — and waits the same way. Either
//! way the recorder keeps running and counts what it could not write.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::RecordingError;
use crate::read::MetadataRecords;
use crate::writer::{ChannelId, ChannelSpec, Recording, WriterOptions};

/// One message for the writer.
#[derive(Debug)]
pub(crate) struct Record {
    pub(crate) channel: ChannelId,
    pub(crate) sequence: u32,
    pub(crate) log_time_ns: u64,
    pub(crate) publish_time_ns: u64,
    /// The stereo frame the record belongs to (its images and header), 0 for any other.
    pub(crate) frame_seq: u64,
    pub(crate) data: Vec<u8>,
}

/// What the writer thread tells the recorder's loop.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SinkEvent {
    /// Free space fell below the minimum: the recorder should say so on `/recorder/missed`,
    /// then [`crate::sink::Sink::suspend`].
    LowSpace {
        /// Free bytes on the recording's file system.
        free_bytes: u64,
    },
    /// No file is written from now on (why, and the file closed or left for recovery).
    Stopped {
        /// Why, for the log and `/recorder/missed`.
        why: String,
    },
    /// Writing again, into `path`.
    Resumed {
        /// The new file.
        path: PathBuf,
    },
    /// A black-box snapshot was written.
    SnapshotWritten {
        /// The file.
        path: PathBuf,
        /// Messages in it.
        messages: u64,
        /// Stereo frames in it (whole ones: both images and the header).
        frames: u64,
        /// Log time of its first and last message, ns since the epoch.
        span_ns: (u64, u64),
    },
    /// A snapshot could not be written.
    SnapshotFailed {
        /// Why.
        why: String,
    },
}

/// A black-box snapshot asked for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SnapshotAsk {
    /// What asked (`crash`, `terminal`, `signal`, …).
    pub trigger: String,
    /// Why, as the asker said.
    pub reason: String,
}

/// Free bytes for an unprivileged writer on the file system holding `dir`.
pub fn free_bytes(dir: &Path) -> std::io::Result<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes())
        .map_err(|_| std::io::Error::other("a path with a NUL byte"))?;
    // SAFETY: statvfs writes into the zeroed struct it is given; `c` is a valid C string.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(st.f_bavail as u64 * st.f_frsize as u64)
}

/// How often the free space is looked at while writing.
const SPACE_CHECK_EVERY: Duration = Duration::from_millis(250);

/// The session's files, with the disk guard.
#[derive(Debug)]
pub struct Continuous {
    recording: Recording,
    min_free_bytes: u64,
    last_check: Option<Instant>,
    /// Said [`SinkEvent::LowSpace`], waiting for the recorder's suspend.
    warned_low: bool,
    /// Why nothing is written (`None`: writing).
    stopped: Option<String>,
}

impl Continuous {
    /// Writes into `recording`; below `min_free_bytes` free (0: no guard) it stops.
    pub fn new(recording: Recording, min_free_bytes: u64) -> Self {
        Self {
            recording,
            min_free_bytes,
            last_check: None,
            warned_low: false,
            stopped: None,
        }
    }

    fn dir(&self) -> PathBuf {
        self.recording.options().dir.clone()
    }

    /// Looks at the free space when due: says LowSpace once while writing; resumes when it is
    /// back with a margin (a tenth of the minimum, at least 16 MiB) while stopped.
    fn check_space(&mut self, force: bool, events: &mut dyn FnMut(SinkEvent)) {
        if self.min_free_bytes == 0 {
            return;
        }
        if !force
            && self
                .last_check
                .is_some_and(|t| t.elapsed() < SPACE_CHECK_EVERY)
        {
            return;
        }
        self.last_check = Some(Instant::now());
        let Ok(free) = free_bytes(&self.dir()) else {
            return;
        };
        if self.stopped.is_none() {
            if free < self.min_free_bytes && !self.warned_low {
                self.warned_low = true;
                events(SinkEvent::LowSpace { free_bytes: free });
            }
            return;
        }
        let margin = (self.min_free_bytes / 10).max(16 << 20);
        if free >= self.min_free_bytes + margin {
            match self.recording.resume() {
                Ok(path) => {
                    let path = path.to_owned();
                    self.stopped = None;
                    self.warned_low = false;
                    events(SinkEvent::Resumed { path });
                }
                // Still no room for a file's header: try at the next look.
                Err(e) if e.is_out_of_space() => {}
                Err(e) => {
                    self.stopped = Some(format!("cannot start a new file: {e}"));
                }
            }
        }
    }

    /// Writes `r`, or counts it lost while stopped (`false`).
    pub(crate) fn write(
        &mut self,
        r: &Record,
        events: &mut dyn FnMut(SinkEvent),
    ) -> Result<bool, RecordingError> {
        self.check_space(false, events);
        if self.stopped.is_some() {
            return Ok(false);
        }
        match self.recording.write(
            r.channel,
            r.sequence,
            r.log_time_ns,
            r.publish_time_ns,
            &r.data,
        ) {
            Ok(()) => Ok(true),
            Err(e) if e.is_out_of_space() => {
                self.stop_on_full_disk(&e, events);
                Ok(false)
            }
            Err(e) => Err(e),
        }
    }

    /// A write or flush found the disk full: the file is left as it is (readable up to its
    /// last whole chunk) and nothing is written until there is space.
    fn stop_on_full_disk(&mut self, e: &RecordingError, events: &mut dyn FnMut(SinkEvent)) {
        let file = self.recording.abandon();
        let why = format!(
            "the disk is full ({e}); {} is readable up to its last whole chunk (`momac recover` finishes it); waiting for free space",
            file.map_or_else(|| "no file".to_owned(), |p| p.display().to_string())
        );
        self.stopped = Some(why.clone());
        events(SinkEvent::Stopped { why });
    }

    /// Flushes (and looks at the free space: a stopped recorder resumes here).
    pub(crate) fn flush(
        &mut self,
        events: &mut dyn FnMut(SinkEvent),
    ) -> Result<(), RecordingError> {
        self.check_space(true, events);
        if self.stopped.is_some() {
            return Ok(());
        }
        match self.recording.flush() {
            Err(e) if e.is_out_of_space() => {
                self.stop_on_full_disk(&e, events);
                Ok(())
            }
            r => r,
        }
    }

    /// Finishes the open file cleanly (free space is low) and writes nothing until it is back.
    pub(crate) fn suspend(
        &mut self,
        why: String,
        events: &mut dyn FnMut(SinkEvent),
    ) -> Result<(), RecordingError> {
        if self.stopped.is_some() {
            return Ok(());
        }
        let closed = match self.recording.suspend() {
            Ok(p) => p,
            Err(e) if e.is_out_of_space() => self.recording.abandon(),
            Err(e) => return Err(e),
        };
        let why = match closed {
            Some(p) => format!("{why}; {} closed", p.display()),
            None => why,
        };
        self.stopped = Some(why.clone());
        events(SinkEvent::Stopped { why });
        Ok(())
    }

    pub(crate) fn finish(self) -> Result<(Vec<PathBuf>, u64), RecordingError> {
        let bytes = self.recording.bytes_written();
        let recording = self.recording;
        let files = if recording.is_open() {
            recording.finish()?
        } else {
            recording.files().to_vec()
        };
        Ok((files, bytes))
    }
}

/// The black box: the last `window` of every channel in RAM (at most `max_bytes`), written to
/// `snapshot-NNN.mcap` on request.
#[derive(Debug)]
pub struct BlackBox {
    window_ns: u64,
    max_bytes: u64,
    snapshot: WriterOptions,
    channels: Vec<ChannelSpec>,
    metadata: MetadataRecords,
    /// The channel of a stereo frame's header (its last record), to count whole frames.
    frame_header: ChannelId,
    ring: VecDeque<Record>,
    bytes: u64,
    /// A frame whose first records were evicted: its remaining records are left out of a
    /// snapshot, which holds whole frames only.
    cut_frame: u64,
    /// Said that the bytes bound holds less than the window (once).
    warned_short: bool,
}

impl BlackBox {
    /// Keeps `window` (and at most `max_bytes`) of messages; snapshots are written with
    /// `snapshot`'s options (its folder, compression; file stem `snapshot`), `channels` and
    /// `metadata` (a `momac.snapshot` record is added). `frame_header` is the channel of a
    /// frame's header record.
    pub fn new(
        window: Duration,
        max_bytes: u64,
        mut snapshot: WriterOptions,
        channels: Vec<ChannelSpec>,
        metadata: MetadataRecords,
        frame_header: ChannelId,
    ) -> Self {
        snapshot.file_stem = "snapshot".to_owned();
        snapshot.rotate_bytes = None;
        snapshot.rotate_after = None;
        Self {
            window_ns: window.as_nanos() as u64,
            max_bytes,
            snapshot,
            channels,
            metadata,
            frame_header,
            ring: VecDeque::new(),
            bytes: 0,
            cut_frame: 0,
            warned_short: false,
        }
    }

    /// Bytes held.
    pub fn held_bytes(&self) -> u64 {
        self.bytes
    }

    /// Keeps `r`; drops what is older than the window or over the bytes bound. Returns the
    /// record's buffer when one fell out (for reuse).
    pub(crate) fn push(&mut self, r: Record) -> Vec<Vec<u8>> {
        let newest = r.log_time_ns;
        self.bytes += r.data.len() as u64;
        self.ring.push_back(r);
        let mut dropped = Vec::new();
        while let Some(front) = self.ring.front() {
            let too_old = newest.saturating_sub(front.log_time_ns) > self.window_ns;
            let too_big = self.bytes > self.max_bytes;
            if !(too_old || too_big) || self.ring.len() == 1 {
                break;
            }
            if too_big && !too_old && !self.warned_short {
                self.warned_short = true;
                let span_s = newest.saturating_sub(front.log_time_ns) as f64 / 1e9;
                tracing::warn!(
                    "recorder: the black box's {} MB hold only {span_s:.1} s of the {:.1} s asked (raise --snapshot-mb or lower --snapshot-s)",
                    self.max_bytes >> 20,
                    self.window_ns as f64 / 1e9
                );
            }
            let Some(old) = self.ring.pop_front() else {
                break;
            };
            self.bytes -= old.data.len() as u64;
            if old.frame_seq != 0 {
                self.cut_frame = old.frame_seq;
            }
            dropped.push(old.data);
        }
        dropped
    }

    /// Writes what it holds to the next `snapshot-NNN.mcap`.
    pub(crate) fn snapshot(&self, ask: &SnapshotAsk) -> Result<SinkEvent, RecordingError> {
        let mut metadata = self.metadata.clone();
        let records: Vec<&Record> = self
            .ring
            .iter()
            .filter(|r| r.frame_seq == 0 || r.frame_seq != self.cut_frame)
            .collect();
        let first = records.first().map_or(0, |r| r.log_time_ns);
        let last = records.last().map_or(0, |r| r.log_time_ns);
        let mut info = BTreeMap::new();
        info.insert("trigger".to_owned(), ask.trigger.clone());
        info.insert("reason".to_owned(), ask.reason.clone());
        info.insert(
            "window_s".to_owned(),
            format!("{:.3}", self.window_ns as f64 / 1e9),
        );
        info.insert("first_log_time_ns".to_owned(), first.to_string());
        info.insert("last_log_time_ns".to_owned(), last.to_string());
        metadata.push((SNAPSHOT_METADATA.to_owned(), info));
        let mut rec = Recording::create(self.snapshot.clone(), self.channels.clone(), metadata)?;
        let path = rec.current_path().to_owned();
        let mut frames = 0;
        for r in &records {
            rec.write(
                r.channel,
                r.sequence,
                r.log_time_ns,
                r.publish_time_ns,
                &r.data,
            )?;
            frames += u64::from(r.channel == self.frame_header);
        }
        rec.finish()?;
        Ok(SinkEvent::SnapshotWritten {
            path,
            messages: records.len() as u64,
            frames,
            span_ns: (first, last),
        })
    }
}

/// The metadata record a snapshot adds: what asked for it and the window it holds.
pub const SNAPSHOT_METADATA: &str = "momac.snapshot";

/// Where the writer thread puts what it is handed.
#[derive(Debug)]
pub enum Store {
    /// Every message to the session's files.
    Continuous(Box<Continuous>),
    /// The last seconds in RAM, to snapshot files on request.
    BlackBox(Box<BlackBox>),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Session;

    const MS: u64 = 1_000_000;

    fn spec(topic: &str) -> ChannelSpec {
        ChannelSpec {
            topic: topic.into(),
            schema_name: String::new(),
            schema_encoding: String::new(),
            schema_data: Vec::new(),
            message_encoding: "json".into(),
        }
    }

    /// Channels: 0 left image, 1 right image, 2 frame header, 3 state.
    fn channels() -> Vec<ChannelSpec> {
        ["/left", "/right", "/frame", "/state"].map(spec).to_vec()
    }

    fn record(channel: usize, t_ms: u64, frame_seq: u64, len: usize) -> Record {
        Record {
            channel: ChannelId(channel),
            sequence: t_ms as u32,
            log_time_ns: t_ms * MS,
            publish_time_ns: t_ms * MS,
            frame_seq,
            data: vec![channel as u8; len],
        }
    }

    /// Frame `n` at `n × 33` ms (left, right, header) and a state message beside it.
    fn frame(b: &mut BlackBox, n: u64, image_bytes: usize) {
        let t = n * 33;
        for r in [
            record(0, t, n, image_bytes),
            record(1, t, n, image_bytes),
            record(2, t, n, 16),
            record(3, t + 1, 0, 16),
        ] {
            b.push(r);
        }
    }

    fn counts(path: &Path) -> BTreeMap<String, u64> {
        let mut c = BTreeMap::new();
        Session::open(path)
            .unwrap()
            .for_each_message(|m| {
                *c.entry(m.topic.to_owned()).or_default() += 1;
                Ok(())
            })
            .unwrap();
        c
    }

    fn ask() -> SnapshotAsk {
        SnapshotAsk {
            trigger: "terminal".into(),
            reason: "test".into(),
        }
    }

    #[test]
    fn the_black_box_keeps_its_window_of_whole_frames() {
        let dir = tempfile::tempdir().unwrap();
        let mut b = BlackBox::new(
            Duration::from_millis(500),
            64 << 20,
            WriterOptions::new(dir.path()),
            channels(),
            Vec::new(),
            ChannelId(2),
        );
        for n in 1..=100 {
            frame(&mut b, n, 1000);
        }
        let SinkEvent::SnapshotWritten {
            path,
            frames,
            span_ns,
            ..
        } = b.snapshot(&ask()).unwrap()
        else {
            panic!("written");
        };
        assert!(
            path.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .starts_with("snapshot-")
        );
        // 500 ms of 33 ms frames: 15 or 16 whole ones, all three records of each.
        let c = counts(&path);
        assert!((15..=16).contains(&frames), "{frames}");
        assert_eq!(
            (c["/left"], c["/right"], c["/frame"]),
            (frames, frames, frames)
        );
        assert!(span_ns.1 - span_ns.0 <= 500 * MS);
        assert_eq!(span_ns.1, 100 * 33 * MS + MS, "up to the newest message");
        let meta = Session::open(&path).unwrap().metadata().unwrap();
        let snap = &meta.iter().find(|(n, _)| n == SNAPSHOT_METADATA).unwrap().1;
        assert_eq!(
            (snap["trigger"].as_str(), snap["reason"].as_str()),
            ("terminal", "test")
        );
        // A second snapshot is a new file.
        let SinkEvent::SnapshotWritten { path: second, .. } = b.snapshot(&ask()).unwrap() else {
            panic!("written");
        };
        assert_ne!(second, path);
    }

    #[test]
    fn the_bytes_bound_shortens_the_window_and_cuts_no_frame_in_half() {
        let dir = tempfile::tempdir().unwrap();
        // Room for about 10.5 frames of 2 × 10 kB: the oldest frame is cut part-way.
        let mut b = BlackBox::new(
            Duration::from_secs(60),
            210_000,
            WriterOptions::new(dir.path()),
            channels(),
            Vec::new(),
            ChannelId(2),
        );
        for n in 1..=50 {
            frame(&mut b, n, 10_000);
            assert!(b.held_bytes() <= 210_000);
        }
        let SinkEvent::SnapshotWritten { path, frames, .. } = b.snapshot(&ask()).unwrap() else {
            panic!("written");
        };
        let c = counts(&path);
        assert!((9..=10).contains(&frames), "{frames}");
        assert_eq!(
            (c["/left"], c["/right"], c["/frame"]),
            (frames, frames, frames)
        );
    }

    #[test]
    fn a_stopped_recording_resumes_in_a_new_file_and_rotation_goes_on() {
        let dir = tempfile::tempdir().unwrap();
        let mut opts = WriterOptions::new(dir.path());
        opts.rotate_bytes = Some(20_000);
        let rec = Recording::create(opts, channels(), Vec::new()).unwrap();
        let mut c = Continuous::new(rec, 0);
        let mut events = Vec::new();
        let mut ev = |e: SinkEvent| events.push(e);
        for n in 0..10 {
            assert!(c.write(&record(3, n, 0, 5000), &mut ev).unwrap());
        }
        c.suspend("low".into(), &mut ev).unwrap();
        assert!(
            !c.write(&record(3, 11, 0, 10), &mut ev).unwrap(),
            "lost while stopped"
        );
        // Space back: the guard's own path, without a full disk.
        let path = c.recording.resume().unwrap().to_owned();
        c.stopped = None;
        for n in 12..20 {
            assert!(c.write(&record(3, n, 0, 5000), &mut ev).unwrap());
        }
        let (files, _) = c.finish().unwrap();
        assert!(files.len() >= 4, "rotated before and after: {files:?}");
        assert!(files.contains(&path));
        for f in &files {
            assert!(crate::is_complete(f).unwrap(), "{}", f.display());
        }
        let total: u64 = files
            .iter()
            .map(|f| counts(f).get("/state").copied().unwrap_or(0))
            .sum();
        assert_eq!(total, 18);
        assert!(matches!(&events[0], SinkEvent::Stopped { why } if why.starts_with("low; ")));
    }

    #[test]
    fn low_space_is_said_once_and_the_file_closed_only_when_the_recorder_suspends() {
        let dir = tempfile::tempdir().unwrap();
        let rec =
            Recording::create(WriterOptions::new(dir.path()), channels(), Vec::new()).unwrap();
        // A minimum no disk has: low at once.
        let mut c = Continuous::new(rec, u64::MAX / 4);
        let mut events = Vec::new();
        let mut ev = |e: SinkEvent| events.push(e);
        assert!(
            c.write(&record(3, 1, 0, 10), &mut ev).unwrap(),
            "still written"
        );
        c.last_check = None;
        assert!(c.write(&record(3, 2, 0, 10), &mut ev).unwrap());
        c.suspend("low".into(), &mut ev).unwrap();
        c.flush(&mut ev).unwrap(); // looks again: no space to resume into
        let (files, _) = c.finish().unwrap();
        assert!(crate::is_complete(&files[0]).unwrap(), "closed cleanly");
        assert_eq!(files.len(), 1, "not resumed");
        assert!(matches!(events[0], SinkEvent::LowSpace { .. }));
        assert!(matches!(events[1], SinkEvent::Stopped { .. }));
        assert_eq!(events.len(), 2, "{events:?}");
    }

    #[test]
    fn free_space_is_read_for_a_folder() {
        let dir = tempfile::tempdir().unwrap();
        assert!(free_bytes(dir.path()).unwrap() > 0);
        assert!(free_bytes(&dir.path().join("missing")).is_err());
    }
}
