//! Recovering recordings a crash cut short: after `kill -9` of the recorder its open
//! file has no summary or footer and may end in half a chunk. [`recover`] rewrites it whole with
//! every record that reached the disk intact, and [`recover_incomplete_in`] does that for a
//! folder when the recorder restarts.
//!
//! The writer only appends whole chunks (see [`crate::writer`]), so a cut file is a run of whole
//! records and at most one cut record at its end: reading stops cleanly there. A chunk whose
//! length is intact but whose contents do not decompress is dropped and reading goes on.

use std::collections::BTreeSet;
use std::fs::{File, OpenOptions};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use memmap2::Mmap;

use crate::error::RecordingError;
use crate::writer::{Compression, try_lock, write_options};

/// What [`recover`] did to a file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecoverReport {
    /// The file.
    pub path: PathBuf,
    /// Messages in the recovered file.
    pub messages: u64,
    /// Channels in the recovered file.
    pub channels: usize,
    /// Metadata records in the recovered file.
    pub metadata: usize,
    /// Chunks dropped because their contents did not read (their length was intact).
    pub dropped_chunks: u64,
    /// The file's size before.
    pub bytes_before: u64,
    /// The file's size after.
    pub bytes_after: u64,
    /// The file was complete already and left untouched.
    pub already_complete: bool,
}

/// Maps `path` read-only; `None` for an empty file (which cannot be mapped).
fn map(file: &File, path: &Path) -> Result<Option<Mmap>, RecordingError> {
    let len = file
        .metadata()
        .map_err(|e| RecordingError::io(path, "reading the size of", e))?
        .len();
    if len == 0 {
        return Ok(None);
    }
    // SAFETY: read-only, private mapping. Recovery runs only on files no writer holds (it takes
    // the writer's lock first), and writers only append, so the mapped bytes do not change.
    let map = unsafe { Mmap::map(file) }.map_err(|e| RecordingError::io(path, "mapping", e))?;
    Ok(Some(map))
}

fn complete_bytes(buf: &[u8]) -> bool {
    buf.starts_with(mcap::MAGIC)
        && mcap::read::footer(buf).is_ok()
        && mcap::Summary::read(buf).is_ok()
}

/// Whether `path` is a whole MCAP file: it starts with the magic, ends with a footer and the
/// end magic, and its summary reads.
pub fn is_complete(path: &Path) -> Result<bool, RecordingError> {
    let file = File::open(path).map_err(|e| RecordingError::io(path, "opening", e))?;
    Ok(map(&file, path)?.is_some_and(|m| complete_bytes(&m)))
}

/// Whether another open file holds the writer's lock on `path` (a live recorder writing it).
pub fn is_locked(path: &Path) -> Result<bool, RecordingError> {
    let file = File::open(path).map_err(|e| RecordingError::io(path, "opening", e))?;
    // Closing `file` releases the lock if we got it.
    Ok(!try_lock(&file, path)?)
}

/// The path a recovery of `path` writes before renaming it over: `<name>.recovering`.
pub fn recovering_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".recovering");
    path.with_file_name(name)
}

/// Makes `path` a whole MCAP file again with every intact record: same schemas, channels,
/// metadata and messages (log and publish times, sequences), compressed as the file's first
/// chunk was (the default, zstd, if it has none). Written to [`recovering_path`], synced and renamed over
/// `path`. A complete file is left untouched; a file a live writer holds is refused
/// ([`RecordingError::Locked`]).
pub fn recover(path: &Path) -> Result<RecoverReport, RecordingError> {
    let file = File::open(path).map_err(|e| RecordingError::io(path, "opening", e))?;
    // Held until we return, so no recorder or second recovery touches the file meanwhile.
    if !try_lock(&file, path)? {
        return Err(RecordingError::Locked {
            path: path.to_owned(),
        });
    }
    let map = map(&file, path)?;
    let buf: &[u8] = map.as_deref().unwrap_or_default();
    let bytes_before = buf.len() as u64;
    if complete_bytes(buf) {
        let summary = mcap::Summary::read(buf).ok().flatten();
        let stats = summary.as_ref().and_then(|s| s.stats.as_ref());
        return Ok(RecoverReport {
            path: path.to_owned(),
            messages: stats.map_or(0, |s| s.message_count),
            channels: summary.as_ref().map_or(0, |s| s.channels.len()),
            metadata: stats.map_or(0, |s| s.metadata_count as usize),
            dropped_chunks: 0,
            bytes_before,
            bytes_after: bytes_before,
            already_complete: true,
        });
    }
    let bad = |source| RecordingError::Mcap {
        path: path.to_owned(),
        source,
    };
    let mut records =
        mcap::read::LinearReader::new_with_options(buf, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(bad)?;
    // Without a readable header there are no schemas or channels to rebuild a file from.
    let profile = match records.next() {
        Some(Ok(Record::Header(h))) => h.profile,
        Some(Ok(_)) => return Err(bad(mcap::McapError::BadMagic)),
        Some(Err(e)) => return Err(bad(e)),
        None => return Err(bad(mcap::McapError::UnexpectedEof)),
    };
    let compression = first_chunk_compression(buf).unwrap_or_default();

    let tmp = recovering_path(path);
    let out = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .open(&tmp)
        .map_err(|e| RecordingError::io(&tmp, "creating", e))?;
    let wrap = |source| RecordingError::Write {
        path: tmp.clone(),
        source,
    };
    let mut writer = write_options(compression, &profile)
        .compression_level(crate::writer::WriterOptions::DEFAULT_COMPRESSION_LEVEL)
        .chunk_size(Some(crate::writer::WriterOptions::DEFAULT_CHUNK_BYTES))
        .create(BufWriter::new(out))
        .map_err(wrap)?;
    let mut copy = Copier {
        writer: &mut writer,
        schemas: BTreeSet::new(),
        channels: BTreeSet::new(),
        messages: 0,
        metadata: 0,
    };
    let mut dropped_chunks = 0;
    for record in records {
        // The first record that does not read is where the crash cut the file.
        let Ok(record) = record else { break };
        match record {
            Record::Chunk { header, data } => match chunk_records(header, &data) {
                Some(inner) => {
                    for r in inner {
                        copy.record(r).map_err(wrap)?;
                    }
                }
                None => dropped_chunks += 1,
            },
            Record::DataEnd(_) | Record::Footer(_) => break,
            other => copy.record(other).map_err(wrap)?,
        }
    }
    let (messages, metadata, channels) = (copy.messages, copy.metadata, copy.channels.len());
    writer.finish().map_err(wrap)?;
    let out = writer
        .into_inner()
        .into_inner()
        .map_err(|e| RecordingError::io(&tmp, "writing", e.into_error()))?;
    out.sync_all()
        .map_err(|e| RecordingError::io(&tmp, "syncing", e))?;
    let bytes_after = out
        .metadata()
        .map_err(|e| RecordingError::io(&tmp, "reading the size of", e))?
        .len();
    drop(out);
    std::fs::rename(&tmp, path).map_err(|e| RecordingError::io(path, "replacing", e))?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        // The rename is durable once the folder is synced; failing that is not worth an error.
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(RecoverReport {
        path: path.to_owned(),
        messages,
        channels,
        metadata,
        dropped_chunks,
        bytes_before,
        bytes_after,
        already_complete: false,
    })
}

/// Recovers every `*.mcap` file in `dir` that is incomplete and not held by a live writer (the
/// recorder does this on start, before it opens its new file). One result per file it tried,
/// in name order; an error listing `dir` is the only result.
pub fn recover_incomplete_in(dir: &Path) -> Vec<Result<RecoverReport, RecordingError>> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) => return vec![Err(RecordingError::io(dir, "listing", e))],
    };
    let mut files = Vec::new();
    for e in entries {
        match e {
            Ok(e) => {
                let p = e.path();
                if p.extension().is_some_and(|x| x == "mcap") && p.is_file() {
                    files.push(p);
                }
            }
            Err(e) => return vec![Err(RecordingError::io(dir, "listing", e))],
        }
    }
    files.sort();
    let mut out = Vec::new();
    for p in files {
        match is_locked(&p).and_then(|locked| Ok(locked || is_complete(&p)?)) {
            Ok(true) => {}
            Ok(false) => out.push(recover(&p)),
            Err(e) => out.push(Err(e)),
        }
    }
    out
}

/// The compression of the first chunk in `buf` that names a known one.
fn first_chunk_compression(buf: &[u8]) -> Option<Compression> {
    let records =
        mcap::read::LinearReader::new_with_options(buf, mcap::read::Options::IgnoreEndMagic.into())
            .ok()?;
    for r in records {
        match r {
            Ok(Record::Chunk { header, .. }) => {
                if let Some(c) = Compression::from_chunk_header(&header.compression) {
                    return Some(c);
                }
            }
            Ok(Record::DataEnd(_)) | Err(_) => return None,
            Ok(_) => {}
        }
    }
    None
}

/// A chunk's records, all of them, or `None` if any does not read.
fn chunk_records(header: mcap::records::ChunkHeader, data: &[u8]) -> Option<Vec<Record<'static>>> {
    mcap::read::ChunkReader::new(header, data)
        .ok()?
        .map(|r| r.ok().map(Record::into_owned))
        .collect()
}

/// Writes the records that make up a recording into the new file, keeping their ids.
struct Copier<'w, W: std::io::Write + std::io::Seek> {
    writer: &'w mut mcap::Writer<W>,
    schemas: BTreeSet<u16>,
    channels: BTreeSet<u16>,
    messages: u64,
    metadata: usize,
}

impl<W: std::io::Write + std::io::Seek> Copier<'_, W> {
    /// Copies schemas, channels, messages and metadata; drops the rest (indexes and statistics
    /// are rebuilt, momac writes no attachments) and what refers to an unknown schema or
    /// channel.
    fn record(&mut self, record: Record<'_>) -> Result<(), mcap::McapError> {
        match record {
            Record::Schema { header, data } if header.id != 0 && self.schemas.insert(header.id) => {
                self.writer
                    .add_schema_with_id(header.id, &header.name, &header.encoding, &data)?;
            }
            Record::Channel(ch) => {
                let schema_known = ch.schema_id == 0 || self.schemas.contains(&ch.schema_id);
                if schema_known && !self.channels.contains(&ch.id) {
                    self.writer.add_channel_with_id(
                        ch.id,
                        ch.schema_id,
                        &ch.topic,
                        &ch.message_encoding,
                        &ch.metadata,
                    )?;
                    self.channels.insert(ch.id);
                }
            }
            Record::Message { header, data } if self.channels.contains(&header.channel_id) => {
                self.writer.write_to_known_channel(&header, &data)?;
                self.messages += 1;
            }
            Record::Metadata(m) => {
                self.writer.write_metadata(&m)?;
                self.metadata += 1;
            }
            _ => {}
        }
        Ok(())
    }
}
