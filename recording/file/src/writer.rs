//! Writing recordings: chunked MCAP, zstd level 1 by default (lz4 or none selectable),
//! flushed at least every [`WriterOptions::flush_every`] so a crash loses at most that much,
//! rotated into a new file by size or duration, and locked (`flock`) while written so that
//! recovery never touches a file a live recorder holds.
//!
//! Files are only ever appended to: chunks are built in memory and written whole when they end
//! (the MCAP writer's `disable_seeking` mode), so what a crash leaves on disk is a run of whole
//! records followed by at most one cut one, which [`crate::recover()`] drops.

use std::collections::BTreeMap;
use std::fmt;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crate::error::RecordingError;
use crate::read::MetadataRecords;

/// The header profile of the files momac writes.
pub const PROFILE: &str = "momac";

/// How chunks are compressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Compression {
    /// Not compressed.
    None,
    /// LZ4, the default: the cheapest and, on the recorder's images (their featureless
    /// blocks flattened), the smallest; it finds almost nothing to take out of exact camera
    /// images (their sensor noise).
    #[default]
    Lz4,
    /// Zstandard: at level 1 it halves exact camera images (the entropy of their noise bounds
    /// any lossless codec), for more CPU than LZ4 on flattened ones (BENCHMARKS.md, "recorder
    /// compression").
    Zstd,
}

impl Compression {
    /// Every choice, in the order the error message lists them.
    pub const ALL: [Compression; 3] = [Compression::None, Compression::Lz4, Compression::Zstd];

    /// Its name on the command line and in the MCAP chunk header ("" there for none).
    pub fn name(self) -> &'static str {
        match self {
            Compression::None => "none",
            Compression::Lz4 => "lz4",
            Compression::Zstd => "zstd",
        }
    }

    /// The compression an MCAP chunk header names (`""` is none); `None` if unknown.
    pub fn from_chunk_header(name: &str) -> Option<Self> {
        match name {
            "" => Some(Compression::None),
            "lz4" => Some(Compression::Lz4),
            "zstd" => Some(Compression::Zstd),
            _ => None,
        }
    }

    pub(crate) fn to_mcap(self) -> Option<mcap::Compression> {
        match self {
            Compression::None => None,
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::Zstd => Some(mcap::Compression::Zstd),
        }
    }
}

impl fmt::Display for Compression {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A compression name that is none of `none`, `lz4`, `zstd`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown compression `{0}`: choose one of none, lz4, zstd")]
pub struct UnknownCompression(pub String);

impl FromStr for Compression {
    type Err = UnknownCompression;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Compression::ALL
            .into_iter()
            .find(|c| c.name() == s)
            .ok_or_else(|| UnknownCompression(s.to_owned()))
    }
}

/// One channel of a recording: a topic and how its messages are encoded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelSpec {
    /// The topic.
    pub topic: String,
    /// The schema's name (e.g. the message type); with an empty encoding and data, no schema.
    pub schema_name: String,
    /// The schema's encoding (e.g. `jsonschema`, `protobuf`); empty for no schema.
    pub schema_encoding: String,
    /// The schema itself.
    pub schema_data: Vec<u8>,
    /// The messages' encoding (e.g. `json`, `protobuf`).
    pub message_encoding: String,
}

/// How a [`Recording`] writes, names and rotates its files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriterOptions {
    /// The folder the files go in (created if missing).
    pub dir: PathBuf,
    /// Files are named `<file_stem>-000.mcap`, `-001`, …
    pub file_stem: String,
    /// How chunks are compressed.
    pub compression: Compression,
    /// The codec's level (zstd 1–22, lz4 0–12); 0: the codec's default.
    pub compression_level: u32,
    /// Threads that compress chunks beside the writer's own (zstd only; 0: the writer's
    /// thread compresses, one chunk at a time).
    pub compression_threads: u32,
    /// A chunk ends once this many payload bytes are in it (it is held in memory until then).
    pub chunk_bytes: u64,
    /// The longest a written message waits before reaching the OS: a crash loses at most this.
    pub flush_every: Duration,
    /// Start a new file before one would grow past this many bytes (roughly: the open chunk
    /// counts its payload uncompressed; a file always holds at least one message).
    pub rotate_bytes: Option<u64>,
    /// Start a new file once one has been open this long (checked on each write).
    pub rotate_after: Option<Duration>,
}

impl WriterOptions {
    /// The default level: 1, LZ4's fast mode and zstd's fastest. Higher zstd levels cost
    /// 5–15× the CPU for 1–6 % smaller files on camera images (BENCHMARKS.md, "recorder
    /// compression").
    pub const DEFAULT_COMPRESSION_LEVEL: u32 = 1;
    /// The default chunk size, 4 MiB.
    pub const DEFAULT_CHUNK_BYTES: u64 = 4 * 1024 * 1024;
    /// The default flush period, 1 s.
    pub const DEFAULT_FLUSH_EVERY: Duration = Duration::from_secs(1);

    /// Defaults for writing into `dir`: `recording-NNN.mcap`, zstd level 1, 4 MiB chunks,
    /// flushed every second, no rotation.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self {
            dir: dir.into(),
            file_stem: "recording".to_owned(),
            compression: Compression::default(),
            compression_level: Self::DEFAULT_COMPRESSION_LEVEL,
            compression_threads: 0,
            chunk_bytes: Self::DEFAULT_CHUNK_BYTES,
            flush_every: Self::DEFAULT_FLUSH_EVERY,
            rotate_bytes: None,
            rotate_after: None,
        }
    }
}

/// A channel of a [`Recording`]: the index into the channels given to [`Recording::create`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ChannelId(pub usize);

/// A file under the MCAP writer: counts the bytes handed to the OS (shared with the
/// [`Recording`], which cannot reach through the writer) and answers position queries without
/// a system call.
struct TrackedFile {
    file: File,
    pos_bytes: u64,
    len_bytes: Arc<AtomicU64>,
}

impl Write for TrackedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        self.pos_bytes += n as u64;
        self.len_bytes.fetch_max(self.pos_bytes, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Seek for TrackedFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        if pos == SeekFrom::Current(0) {
            return Ok(self.pos_bytes);
        }
        self.pos_bytes = self.file.seek(pos)?;
        Ok(self.pos_bytes)
    }
}

type McapWriter = mcap::Writer<BufWriter<TrackedFile>>;

/// The file being written.
struct OpenFile {
    path: PathBuf,
    index: u32,
    writer: McapWriter,
    /// The MCAP channel id of each [`ChannelId`].
    channel_ids: Vec<u16>,
    /// Bytes handed to the OS so far.
    len_bytes: Arc<AtomicU64>,
    opened: Instant,
    messages: u64,
    /// Payload bytes in the open chunk (not yet on disk).
    chunk_payload_bytes: u64,
}

impl OpenFile {
    fn disk_bytes(&self) -> u64 {
        self.len_bytes.load(Ordering::Relaxed)
    }

    fn mcap_err(&self, source: mcap::McapError) -> RecordingError {
        RecordingError::Write {
            path: self.path.clone(),
            source,
        }
    }

    fn flush(&mut self) -> Result<(), RecordingError> {
        self.writer.flush().map_err(|e| self.mcap_err(e))?;
        self.chunk_payload_bytes = 0;
        Ok(())
    }

    /// Writes the summary and footer, syncs, and closes the file (which releases its lock).
    /// Returns the file's size.
    fn finish(mut self) -> Result<u64, RecordingError> {
        self.writer.finish().map_err(|e| self.mcap_err(e))?;
        let path = self.path;
        let tracked = self
            .writer
            .into_inner()
            .into_inner()
            .map_err(|e| RecordingError::io(&path, "flushing", e.into_error()))?;
        tracked
            .file
            .sync_data()
            .map_err(|e| RecordingError::io(&path, "syncing", e))?;
        Ok(tracked.len_bytes.load(Ordering::Relaxed))
    }
}

/// Takes `file`'s exclusive `flock(2)` without waiting; `Ok(false)` if another open file holds
/// it. The lock lasts until the file is closed.
pub(crate) fn try_lock(file: &File, path: &Path) -> Result<bool, RecordingError> {
    // SAFETY: flock on a file descriptor this `File` owns and keeps open for the call.
    let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if rc == 0 {
        return Ok(true);
    }
    let err = std::io::Error::last_os_error();
    if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
        Ok(false)
    } else {
        Err(RecordingError::io(path, "locking", err))
    }
}

/// A recording being written: one file at a time, rotated as [`WriterOptions`] says.
///
/// Dropping it finishes the open file as [`Recording::finish`] would (ignoring errors), so a
/// clean stop loses nothing.
pub struct Recording {
    opts: WriterOptions,
    channels: Vec<ChannelSpec>,
    metadata: MetadataRecords,
    open: Option<OpenFile>,
    files: Vec<PathBuf>,
    finished_file_bytes: u64,
    payload_bytes: u64,
    last_flush: Instant,
}

impl fmt::Debug for Recording {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Recording")
            .field("opts", &self.opts)
            .field("files", &self.files)
            .field("payload_bytes", &self.payload_bytes)
            .finish_non_exhaustive()
    }
}

impl Recording {
    /// Starts a recording in `opts.dir` (created if missing), in the first file whose index is
    /// past every existing `<stem>-NNN.mcap` (a restarted recorder never overwrites a file; it
    /// continues in a new one). The header, every schema and channel, and the `metadata`
    /// records (name → key/value map) are written and flushed right away, so even a file that
    /// never gets a message is recoverable.
    pub fn create(
        opts: WriterOptions,
        channels: Vec<ChannelSpec>,
        metadata: MetadataRecords,
    ) -> Result<Self, RecordingError> {
        std::fs::create_dir_all(&opts.dir)
            .map_err(|e| RecordingError::io(&opts.dir, "creating the folder", e))?;
        let first = next_free_index(&opts.dir, &opts.file_stem)?;
        let mut rec = Self {
            opts,
            channels,
            metadata,
            open: None,
            files: Vec::new(),
            finished_file_bytes: 0,
            payload_bytes: 0,
            last_flush: Instant::now(),
        };
        rec.open_file(first)?;
        Ok(rec)
    }

    /// Writes one message on `ch`: its MCAP `sequence`, log time (when the recorder got it) and
    /// publish time (when its publisher stamped it), ns since the Unix epoch. Rotates first if
    /// the file is due, and flushes if [`WriterOptions::flush_every`] has passed since the last
    /// flush.
    pub fn write(
        &mut self,
        ch: ChannelId,
        sequence: u32,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordingError> {
        if ch.0 >= self.channels.len() {
            return Err(RecordingError::UnknownChannel {
                path: self.current_path().to_owned(),
                channel: ch.0,
                channels: self.channels.len(),
            });
        }
        if self.rotation_due(data.len() as u64) {
            self.rotate()?;
        }
        let file = self.open_mut()?;
        let header = mcap::records::MessageHeader {
            channel_id: file.channel_ids[ch.0],
            sequence,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        file.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| file.mcap_err(e))?;
        file.messages += 1;
        file.chunk_payload_bytes += data.len() as u64;
        let chunk_full = file.chunk_payload_bytes >= self.opts.chunk_bytes;
        self.payload_bytes += data.len() as u64;
        if chunk_full || self.last_flush.elapsed() >= self.opts.flush_every {
            self.flush()?;
        }
        Ok(())
    }

    /// Ends the open chunk and hands everything written so far to the OS (a crash of the
    /// process then loses none of it). [`Recording::write`] calls it every
    /// [`WriterOptions::flush_every`]; call it from a timer too, for when no messages arrive.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        self.open_mut()?.flush()?;
        self.last_flush = Instant::now();
        Ok(())
    }

    /// Finishes the open file (summary, footer, synced to disk) and returns every file written,
    /// in order.
    pub fn finish(mut self) -> Result<Vec<PathBuf>, RecordingError> {
        if let Some(file) = self.open.take() {
            self.finished_file_bytes += file.finish()?;
        }
        Ok(std::mem::take(&mut self.files))
    }

    /// Finishes the open file (the disk is nearly full) and writes none until
    /// [`Recording::resume`]; returns the file finished, if one was open.
    pub fn suspend(&mut self) -> Result<Option<PathBuf>, RecordingError> {
        match self.open.take() {
            Some(file) => {
                let path = file.path.clone();
                self.finished_file_bytes += file.finish()?;
                Ok(Some(path))
            }
            None => Ok(None),
        }
    }

    /// Closes the open file without finishing it (a write to it failed: the disk is full).
    /// It stays readable up to its last whole record; [`crate::recover()`] finishes it.
    pub fn abandon(&mut self) -> Option<PathBuf> {
        let file = self.open.take()?;
        self.finished_file_bytes += file.disk_bytes();
        // Dropped without its summary: closing the file releases its lock.
        Some(file.path)
    }

    /// Continues in a new file after [`Recording::suspend`] or [`Recording::abandon`];
    /// returns its path.
    pub fn resume(&mut self) -> Result<&Path, RecordingError> {
        if self.open.is_none() {
            self.rotate()?;
        }
        Ok(self.current_path())
    }

    /// Whether a file is open for writing.
    pub fn is_open(&self) -> bool {
        self.open.is_some()
    }

    /// The file being written.
    pub fn current_path(&self) -> &Path {
        match &self.open {
            Some(f) => &f.path,
            None => self.files.last().map_or(self.opts.dir.as_path(), |p| p),
        }
    }

    /// Every file written so far, the open one last.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// Payload bytes handed to [`Recording::write`], over all files.
    pub fn bytes_written(&self) -> u64 {
        self.payload_bytes
    }

    /// Bytes handed to the OS so far, over all files (compressed, with MCAP's records).
    pub fn file_bytes(&self) -> u64 {
        self.finished_file_bytes + self.open.as_ref().map_or(0, OpenFile::disk_bytes)
    }

    /// The options it writes with.
    pub fn options(&self) -> &WriterOptions {
        &self.opts
    }

    fn open_mut(&mut self) -> Result<&mut OpenFile, RecordingError> {
        match &mut self.open {
            Some(f) => Ok(f),
            // Only after a failed rotation: the old file was finished, the new one not opened.
            None => Err(RecordingError::io(
                &self.opts.dir,
                "writing",
                std::io::Error::other("no open recording file (a rotation failed)"),
            )),
        }
    }

    fn rotation_due(&self, next_payload_bytes: u64) -> bool {
        let Some(file) = &self.open else {
            return true;
        };
        if file.messages == 0 {
            return false;
        }
        let too_big = self.opts.rotate_bytes.is_some_and(|max| {
            file.disk_bytes() + file.chunk_payload_bytes + next_payload_bytes > max
        });
        let too_old = self
            .opts
            .rotate_after
            .is_some_and(|max| file.opened.elapsed() >= max);
        too_big || too_old
    }

    /// Finishes the open file and opens the next free one.
    fn rotate(&mut self) -> Result<(), RecordingError> {
        let next = match self.open.take() {
            Some(file) => {
                let index = file.index + 1;
                self.finished_file_bytes += file.finish()?;
                index
            }
            None => 0,
        };
        let next = next.max(next_free_index(&self.opts.dir, &self.opts.file_stem)?);
        self.open_file(next)
    }

    /// Creates `<stem>-<index>.mcap` (or the next index that does not exist yet), locks it and
    /// writes its header, schemas, channels and metadata, flushed.
    fn open_file(&mut self, mut index: u32) -> Result<(), RecordingError> {
        let (path, file) = loop {
            let path = file_path(&self.opts.dir, &self.opts.file_stem, index);
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(f) => break (path, f),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => index += 1,
                Err(e) => return Err(RecordingError::io(&path, "creating", e)),
            }
        };
        if !try_lock(&file, &path)? {
            return Err(RecordingError::Locked { path });
        }
        match self.start_file(path.clone(), index, file) {
            Ok(()) => Ok(()),
            Err(e) => {
                // A header the disk had no room for: no half-made file is left behind (a
                // recorder waiting for space tries again and again).
                let _ = std::fs::remove_file(&path);
                Err(e)
            }
        }
    }

    /// Writes a new file's header, schemas, channels and metadata, flushed, and makes it the
    /// open one.
    fn start_file(&mut self, path: PathBuf, index: u32, file: File) -> Result<(), RecordingError> {
        let len_bytes = Arc::new(AtomicU64::new(0));
        let tracked = TrackedFile {
            file,
            pos_bytes: 0,
            len_bytes: len_bytes.clone(),
        };
        let wrap = |e| RecordingError::Write {
            path: path.clone(),
            source: e,
        };
        let mut writer = write_options(self.opts.compression, PROFILE)
            .compression_level(self.opts.compression_level)
            .compression_threads(self.opts.compression_threads)
            .create(BufWriter::new(tracked))
            .map_err(wrap)?;
        let mut channel_ids = Vec::with_capacity(self.channels.len());
        for ch in &self.channels {
            let schema_id = if ch.schema_encoding.is_empty() && ch.schema_data.is_empty() {
                0
            } else {
                writer
                    .add_schema(&ch.schema_name, &ch.schema_encoding, &ch.schema_data)
                    .map_err(wrap)?
            };
            let id = writer
                .add_channel(schema_id, &ch.topic, &ch.message_encoding, &BTreeMap::new())
                .map_err(wrap)?;
            channel_ids.push(id);
        }
        for (name, map) in &self.metadata {
            writer
                .write_metadata(&mcap::records::Metadata {
                    name: name.clone(),
                    metadata: map.clone(),
                })
                .map_err(wrap)?;
        }
        writer.flush().map_err(wrap)?;
        self.files.push(path.clone());
        self.open = Some(OpenFile {
            path,
            index,
            writer,
            channel_ids,
            len_bytes,
            opened: Instant::now(),
            messages: 0,
            chunk_payload_bytes: 0,
        });
        self.last_flush = Instant::now();
        Ok(())
    }
}

impl Drop for Recording {
    fn drop(&mut self) {
        if let Some(file) = self.open.take() {
            let _ = file.finish();
        }
    }
}

/// The MCAP writer options momac writes (and recovers) files with: append-only (chunks built in
/// memory), chunks ended by [`Recording`] itself rather than by the MCAP writer, single-threaded
/// compression (the recorder has its own threads to feed).
pub(crate) fn write_options(compression: Compression, profile: &str) -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .compression(compression.to_mcap())
        .profile(profile)
        .chunk_size(None)
        .disable_seeking(true)
        .compression_threads(0)
}

/// `<dir>/<stem>-<index>.mcap`, the index at least 3 digits.
pub fn file_path(dir: &Path, stem: &str, index: u32) -> PathBuf {
    dir.join(format!("{stem}-{index:03}.mcap"))
}

/// One past the highest index of the `<stem>-NNN.mcap` files (and their `.recovering`
/// leftovers) in `dir`, or 0.
fn next_free_index(dir: &Path, stem: &str) -> Result<u32, RecordingError> {
    let entries = std::fs::read_dir(dir).map_err(|e| RecordingError::io(dir, "listing", e))?;
    let mut next = 0;
    for e in entries {
        let e = e.map_err(|e| RecordingError::io(dir, "listing", e))?;
        let name = e.file_name();
        let Some(name) = name.to_str() else { continue };
        let Some(rest) = name.strip_prefix(stem).and_then(|r| r.strip_prefix('-')) else {
            continue;
        };
        let digits = rest
            .strip_suffix(".mcap")
            .or_else(|| rest.strip_suffix(".mcap.recovering"));
        if let Some(index) = digits
            .filter(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
            .and_then(|d| d.parse::<u32>().ok())
        {
            next = next.max(index.saturating_add(1));
        }
    }
    Ok(next)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recording_can_move_to_a_writer_thread() {
        fn send<T: Send>() {}
        send::<Recording>();
    }

    #[test]
    fn compression_parses_its_names_and_lists_them_on_error() {
        for c in Compression::ALL {
            assert_eq!(c.name().parse::<Compression>(), Ok(c));
            assert_eq!(c.to_string(), c.name());
        }
        let err = "gzip".parse::<Compression>().unwrap_err().to_string();
        for c in Compression::ALL {
            assert!(err.contains(c.name()), "{err}");
        }
        assert!(err.contains("gzip"));
        assert_eq!(Compression::default(), Compression::Lz4);
    }

    #[test]
    fn next_free_index_skips_existing_files_and_ignores_others() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(next_free_index(dir.path(), "recording").unwrap(), 0);
        for name in [
            "recording-000.mcap",
            "recording-004.mcap.recovering",
            "recording-x.mcap",
            "other-009.mcap",
            "recording-002.txt",
        ] {
            std::fs::write(dir.path().join(name), b"").unwrap();
        }
        assert_eq!(next_free_index(dir.path(), "recording").unwrap(), 5);
        assert_eq!(next_free_index(dir.path(), "other").unwrap(), 10);
    }
}
