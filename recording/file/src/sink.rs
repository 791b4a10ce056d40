//! The writer thread: the recorder's reading loop hands encoded messages to it and goes back
//! to sleep on its subscriptions; compression, chunking and the disk happen here, on another
//! core when there is one.
//!
//! The queue is bounded in bytes, not messages (a frame is 600 KiB, a command 500 B): when the
//! disk cannot keep up, [`Sink::try_write`] refuses and the recorder counts the message as
//! missed — it never blocks, so it never falls behind its subscriptions for long, and the
//! pipeline never waits for it.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;

use crate::RecordingError;
use crate::writer::{ChannelId, Recording};

enum Job {
    Write {
        channel: ChannelId,
        sequence: u32,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: Vec<u8>,
    },
    Flush,
}

/// Why [`Sink::try_write`] did not take a message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SinkRefused {
    /// The queue holds its byte budget already: the disk is behind.
    #[error("writer queue full")]
    Full,
    /// The writer thread stopped on an error ([`Sink::finish`] returns it).
    #[error("writer stopped on an error")]
    Failed,
}

/// What the writer thread wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SinkSummary {
    /// Every file written, in order.
    pub files: Vec<PathBuf>,
    /// Message bytes written.
    pub bytes_written: u64,
    /// Bytes on disk.
    pub file_bytes: u64,
}

/// A [`Recording`] on its own thread behind a byte-bounded queue.
#[derive(Debug)]
pub struct Sink {
    tx: Option<Sender<Job>>,
    queued_bytes: Arc<AtomicU64>,
    max_queue_bytes: u64,
    failed: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<SinkSummary, RecordingError>>>,
}

impl Sink {
    /// Starts the thread writing into `recording`, with at most `max_queue_bytes` of messages
    /// waiting.
    pub fn start(recording: Recording, max_queue_bytes: u64) -> Self {
        let (tx, rx) = channel();
        let queued_bytes = Arc::new(AtomicU64::new(0));
        let failed = Arc::new(AtomicBool::new(false));
        let thread = {
            let queued = queued_bytes.clone();
            let failed = failed.clone();
            std::thread::Builder::new()
                .name("recorder-writer".into())
                .spawn(move || {
                    let r = write_loop(recording, rx, &queued);
                    if r.is_err() {
                        failed.store(true, Ordering::Release);
                    }
                    r
                })
                .expect("spawning the writer thread")
        };
        Self {
            tx: Some(tx),
            queued_bytes,
            max_queue_bytes,
            failed,
            thread: Some(thread),
        }
    }

    /// Queues one message, or refuses at once (never blocks).
    pub fn try_write(
        &self,
        channel: ChannelId,
        sequence: u32,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: Vec<u8>,
    ) -> Result<(), SinkRefused> {
        if self.failed.load(Ordering::Acquire) {
            return Err(SinkRefused::Failed);
        }
        let len = data.len() as u64;
        if self.queued_bytes.load(Ordering::Acquire) + len > self.max_queue_bytes {
            return Err(SinkRefused::Full);
        }
        self.queued_bytes.fetch_add(len, Ordering::AcqRel);
        let job = Job::Write {
            channel,
            sequence,
            log_time_ns,
            publish_time_ns,
            data,
        };
        match self.tx.as_ref().map(|tx| tx.send(job)) {
            Some(Ok(())) => Ok(()),
            _ => Err(SinkRefused::Failed),
        }
    }

    /// Asks the thread to flush what it has (a timer calls this when no message arrives).
    pub fn flush(&self) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(Job::Flush);
        }
    }

    /// Bytes waiting in the queue.
    pub fn queued_bytes(&self) -> u64 {
        self.queued_bytes.load(Ordering::Acquire)
    }

    /// Writes what is queued, finishes the file and returns what was written (or the error
    /// that stopped the thread).
    pub fn finish(mut self) -> Result<SinkSummary, RecordingError> {
        self.tx.take();
        let thread = self.thread.take().expect("finish runs once");
        thread.join().unwrap_or_else(|_| {
            Err(RecordingError::io(
                std::path::Path::new("recorder-writer"),
                "writer thread panicked",
                std::io::Error::other("panic"),
            ))
        })
    }
}

impl Drop for Sink {
    fn drop(&mut self) {
        self.tx.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn write_loop(
    mut recording: Recording,
    rx: Receiver<Job>,
    queued: &AtomicU64,
) -> Result<SinkSummary, RecordingError> {
    for job in rx {
        match job {
            Job::Write {
                channel,
                sequence,
                log_time_ns,
                publish_time_ns,
                data,
            } => {
                let r = recording.write(channel, sequence, log_time_ns, publish_time_ns, &data);
                queued.fetch_sub(data.len() as u64, Ordering::AcqRel);
                r?;
            }
            Job::Flush => recording.flush()?,
        }
    }
    let bytes_written = recording.bytes_written();
    let files = recording.finish()?;
    let file_bytes = files
        .iter()
        .filter_map(|p| std::fs::metadata(p).ok())
        .map(|m| m.len())
        .sum();
    Ok(SinkSummary {
        files,
        bytes_written,
        file_bytes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::writer::{ChannelSpec, WriterOptions};

    #[test]
    fn queued_messages_are_written_and_a_full_queue_refuses() {
        let dir = tempfile::tempdir().unwrap();
        let spec = ChannelSpec {
            topic: "/t".into(),
            schema_name: String::new(),
            schema_encoding: String::new(),
            schema_data: Vec::new(),
            message_encoding: "json".into(),
        };
        let rec =
            Recording::create(WriterOptions::new(dir.path()), vec![spec], Vec::new()).unwrap();
        let sink = Sink::start(rec, 10);
        assert_eq!(
            sink.try_write(ChannelId(0), 1, 1, 1, vec![0; 11]),
            Err(SinkRefused::Full)
        );
        for i in 0..100 {
            // Small messages: the thread drains faster than we can fill 10 bytes … mostly.
            while sink.try_write(ChannelId(0), i, 1, 1, vec![b'1'; 4]) == Err(SinkRefused::Full) {
                std::thread::yield_now();
            }
        }
        sink.flush();
        let summary = sink.finish().unwrap();
        assert_eq!(summary.bytes_written, 400);
        let counts = crate::Session::open(dir.path()).unwrap().counts().unwrap();
        assert_eq!(counts["/t"], 100);
    }
}
