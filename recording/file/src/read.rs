//! Reading recordings back: a session folder's files in order, each memory-mapped, their
//! messages and metadata. Used by replay, the report, the checks and the tests.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use memmap2::Mmap;

use crate::error::RecordingError;

/// A file's metadata records: each one's name and key/value map, in file order.
pub type MetadataRecords = Vec<(String, BTreeMap<String, String>)>;

/// A recording file, memory-mapped.
#[derive(Debug)]
pub struct McapFile {
    path: PathBuf,
    map: Mmap,
}

/// One recorded message.
#[derive(Debug, Clone)]
pub struct RecordedMessage<'a> {
    /// Its topic.
    pub topic: &'a str,
    /// Log time: when the recorder received it, ns since the Unix epoch.
    pub log_time_ns: u64,
    /// Publish time: when its publisher stamped it, ns since the Unix epoch.
    pub publish_time_ns: u64,
    /// The MCAP message sequence (the publisher's `publish_seq`).
    pub sequence: u32,
    /// The encoded message.
    pub data: &'a [u8],
}

impl McapFile {
    /// Maps `path`.
    pub fn open(path: &Path) -> Result<Self, RecordingError> {
        let file = File::open(path).map_err(|e| RecordingError::io(path, "opening", e))?;
        // SAFETY: the mapping is read-only and private to this reader. A recording being
        // written is appended to, never rewritten in place (recovery writes a new file and
        // renames it over), so the mapped bytes do not change under us.
        let map =
            unsafe { Mmap::map(&file) }.map_err(|e| RecordingError::io(path, "mapping", e))?;
        Ok(Self {
            path: path.to_owned(),
            map,
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The file's bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.map
    }

    /// Calls `f` with every message, in file order (the order the recorder wrote them). A
    /// damaged or truncated file is an error naming it (run `momac recover` on it first).
    pub fn for_each_message(
        &self,
        mut f: impl FnMut(RecordedMessage<'_>) -> Result<(), RecordingError>,
    ) -> Result<(), RecordingError> {
        let stream = mcap::MessageStream::new(&self.map).map_err(|e| self.bad(e))?;
        for m in stream {
            let m = m.map_err(|e| self.bad(e))?;
            f(RecordedMessage {
                topic: &m.channel.topic,
                log_time_ns: m.log_time,
                publish_time_ns: m.publish_time,
                sequence: m.sequence,
                data: &m.data,
            })?;
        }
        Ok(())
    }

    /// The metadata records (name → key/value map), in file order.
    pub fn metadata(&self) -> Result<MetadataRecords, RecordingError> {
        let mut out = Vec::new();
        let reader = mcap::read::LinearReader::new(&self.map).map_err(|e| self.bad(e))?;
        for record in reader {
            if let mcap::records::Record::Metadata(m) = record.map_err(|e| self.bad(e))? {
                out.push((m.name, m.metadata));
            }
        }
        Ok(out)
    }

    /// Messages per topic, from the file's summary statistics when it has them, else counted.
    pub fn counts(&self) -> Result<BTreeMap<String, u64>, RecordingError> {
        let mut counts = BTreeMap::new();
        self.for_each_message(|m| {
            *counts.entry(m.topic.to_owned()).or_insert(0) += 1;
            Ok(())
        })?;
        Ok(counts)
    }

    fn bad(&self, e: mcap::McapError) -> RecordingError {
        RecordingError::Mcap {
            path: self.path.clone(),
            source: e,
        }
    }
}

/// The recording files of `path`: the file itself, or a folder's `*.mcap` files (looked for
/// in the folder and in its `recording/` subfolder, where launch's session puts them), in
/// name order (`recording-000.mcap`, `recording-001.mcap`, …: the order they were written).
pub fn recording_files(path: &Path) -> Result<Vec<PathBuf>, RecordingError> {
    if path.is_file() {
        return Ok(vec![path.to_owned()]);
    }
    let mut files = Vec::new();
    for dir in [path.to_owned(), path.join(crate::SESSION_SUBDIR)] {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries {
            let e = e.map_err(|e| RecordingError::io(&dir, "listing", e))?;
            let p = e.path();
            if p.extension().is_some_and(|x| x == "mcap") && p.is_file() {
                files.push(p);
            }
        }
    }
    if files.is_empty() {
        return Err(RecordingError::NoRecording {
            path: path.to_owned(),
        });
    }
    files.sort();
    Ok(files)
}

/// A whole recorded session: its files, mapped, in the order they were written.
#[derive(Debug)]
pub struct Session {
    files: Vec<McapFile>,
}

impl Session {
    /// Opens the recording at `path` (a file, or a session folder).
    pub fn open(path: &Path) -> Result<Self, RecordingError> {
        let files = recording_files(path)?
            .iter()
            .map(|p| McapFile::open(p))
            .collect::<Result<_, _>>()?;
        Ok(Self { files })
    }

    /// Its files.
    pub fn files(&self) -> &[McapFile] {
        &self.files
    }

    /// Every message of every file, file after file.
    pub fn for_each_message(
        &self,
        mut f: impl FnMut(RecordedMessage<'_>) -> Result<(), RecordingError>,
    ) -> Result<(), RecordingError> {
        for file in &self.files {
            file.for_each_message(&mut f)?;
        }
        Ok(())
    }

    /// The first file's metadata (every file of a session carries the same records).
    pub fn metadata(&self) -> Result<MetadataRecords, RecordingError> {
        match self.files.first() {
            Some(f) => f.metadata(),
            None => Ok(Vec::new()),
        }
    }

    /// Messages per topic over all files.
    pub fn counts(&self) -> Result<BTreeMap<String, u64>, RecordingError> {
        let mut all = BTreeMap::new();
        for f in &self.files {
            for (topic, n) in f.counts()? {
                *all.entry(topic).or_insert(0) += n;
            }
        }
        Ok(all)
    }
}
