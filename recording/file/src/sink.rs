//! The writer thread: the recorder's reading loop hands encoded messages to it and goes back
//! to sleep on its subscriptions; compression, chunking and the disk happen here, on another
//! core when there is one.
//!
//! The queue is bounded in bytes, not messages (a frame is 600 KiB, a command 500 B): when the
//! disk cannot keep up, [`Sink::try_write`] refuses and the recorder counts the message as
//! missed — it never blocks, so it never falls behind its subscriptions for long, and the
//! pipeline never waits for it.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Condvar;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crate::RecordingError;
use crate::store::{Record, SinkEvent, SnapshotAsk, Store};
use crate::writer::ChannelId;

#[derive(Debug)]
enum Job {
    /// The messages of one wake of the reading loop: one hand-over (one wake of the writer)
    /// however many there are.
    Write(Vec<Record>),
    Flush,
    /// Finish the open file: free space is low (the recorder has said so on the file).
    Suspend(String),
    /// Write the black box's window.
    Snapshot(SnapshotAsk),
}

/// The writer's inbox. The writer is woken only for what is worth a wake — a batch with an
/// image, [`WAKE_AFTER_RECORDS`] small messages, a flush, the end — not for each of the
/// hundreds of small state messages a second: each wake of a thread costs more than writing
/// a small message.
#[derive(Debug, Default)]
struct Mailbox {
    state: Mutex<Inbox>,
    ready: Condvar,
}

#[derive(Debug, Default)]
struct Inbox {
    jobs: Vec<Job>,
    closed: bool,
}

/// Small messages that may wait for the writer's next wake before they wake it themselves.
const WAKE_AFTER_RECORDS: usize = 64;

impl Mailbox {
    fn lock(&self) -> std::sync::MutexGuard<'_, Inbox> {
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn post(&self, job: Job, wake: bool) {
        self.lock().jobs.push(job);
        if wake {
            self.ready.notify_one();
        }
    }

    /// Whether jobs wait for the writer (tests).
    #[cfg(test)]
    fn waiting(&self) -> usize {
        self.lock().jobs.len()
    }

    fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_one();
    }

    /// Everything posted, once there is something (or the box is closed: then empty).
    fn take(&self) -> Vec<Job> {
        let mut inbox = self.lock();
        while inbox.jobs.is_empty() && !inbox.closed {
            inbox = self
                .ready
                .wait(inbox)
                .unwrap_or_else(std::sync::PoisonError::into_inner);
        }
        std::mem::take(&mut inbox.jobs)
    }
}

/// Buffers at least this large go back to the reading side once written (images), so a
/// recorder does not allocate and fault in 2 × 300 KiB a frame.
const RECYCLED_MIN_BYTES: usize = 64 * 1024;
/// Buffers kept for reuse: a few frames' images.
const RECYCLED_MAX: usize = 8;

/// Written buffers waiting to be filled again.
#[derive(Debug, Default)]
struct Pool(Mutex<Vec<Vec<u8>>>);

impl Pool {
    fn give(&self, mut buf: Vec<u8>) {
        if buf.capacity() < RECYCLED_MIN_BYTES {
            return;
        }
        buf.clear();
        let mut pool = self
            .0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if pool.len() < RECYCLED_MAX {
            pool.push(buf);
        }
    }

    fn take(&self) -> Vec<u8> {
        self.0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .pop()
            .unwrap_or_default()
    }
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
    /// No file is open (the disk is full or nearly): the writer waits for space.
    #[error("no file open: waiting for disk space")]
    Stopped,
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

/// A [`Store`] on its own thread behind a byte-bounded queue.
pub struct Sink {
    mailbox: Arc<Mailbox>,
    /// Taken since the last [`Sink::send`].
    pending: Vec<Record>,
    /// Small messages posted since the writer was last woken.
    unwoken_records: usize,
    pool: Arc<Pool>,
    queued_bytes: Arc<AtomicU64>,
    max_queue_bytes: u64,
    failed: Arc<AtomicBool>,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<Result<SinkSummary, RecordingError>>>,
}

impl std::fmt::Debug for Sink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sink")
            .field("queued_bytes", &self.queued_bytes())
            .field("max_queue_bytes", &self.max_queue_bytes)
            .finish_non_exhaustive()
    }
}

/// What the writer thread tells the reading side without a message.
#[derive(Debug, Default)]
struct Shared {
    /// `frame_seq` of the last stereo frame taken in whole (written or held).
    last_frame_seq: AtomicU64,
    /// Records the writer could not write, per channel (no file open).
    lost: Mutex<BTreeMap<usize, u64>>,
    /// Whether nothing is written now (the try_write side refuses at once).
    stopped: AtomicBool,
}

impl Sink {
    /// Starts the thread writing into `store`, with at most `max_queue_bytes` of messages
    /// waiting; `events` is called on the writer thread for what the reading side must act
    /// on ([`SinkEvent`]) and after each stereo frame taken in ([`Sink::last_frame_seq`]).
    /// `frame_header` is the channel of a stereo frame's header, the last of its records.
    pub fn start(
        store: Store,
        max_queue_bytes: u64,
        frame_header: ChannelId,
        events: Box<dyn FnMut(Option<SinkEvent>) + Send>,
    ) -> Self {
        let mailbox = Arc::new(Mailbox::default());
        let queued_bytes = Arc::new(AtomicU64::new(0));
        let failed = Arc::new(AtomicBool::new(false));
        let pool = Arc::new(Pool::default());
        let shared = Arc::new(Shared::default());
        let thread = {
            let queued = queued_bytes.clone();
            let failed = failed.clone();
            let pool = pool.clone();
            let mailbox = mailbox.clone();
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("recorder-writer".into())
                .spawn(move || {
                    let ctx = Context {
                        mailbox: &mailbox,
                        queued: &queued,
                        pool: &pool,
                        shared: &shared,
                        frame_header,
                    };
                    let r = write_loop(store, &ctx, events);
                    if r.is_err() {
                        failed.store(true, Ordering::Release);
                    }
                    r
                })
                .expect("spawning the writer thread")
        };
        Self {
            mailbox,
            pending: Vec::new(),
            unwoken_records: 0,
            pool,
            queued_bytes,
            max_queue_bytes,
            failed,
            shared,
            thread: Some(thread),
        }
    }

    /// `frame_seq` of the last stereo frame the writer has taken in whole (its images and
    /// header written, or held in the black box); 0 before the first.
    pub fn last_frame_seq(&self) -> u64 {
        self.shared.last_frame_seq.load(Ordering::Acquire)
    }

    /// Records the writer dropped since the last call because no file was open, per channel
    /// index.
    pub fn take_lost(&self) -> BTreeMap<usize, u64> {
        std::mem::take(
            &mut self
                .shared
                .lost
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner),
        )
    }

    /// Finishes the open file: free space is low ([`SinkEvent::LowSpace`]); `why` is said in
    /// the [`SinkEvent::Stopped`] that follows.
    pub fn suspend(&mut self, why: String) {
        self.send();
        self.unwoken_records = 0;
        self.mailbox.post(Job::Suspend(why), true);
    }

    /// Asks the black box for a snapshot ([`SinkEvent::SnapshotWritten`] follows).
    pub fn snapshot(&mut self, ask: SnapshotAsk) {
        self.send();
        self.unwoken_records = 0;
        self.mailbox.post(Job::Snapshot(ask), true);
    }

    /// Takes one message for the writer, or refuses at once (never blocks). It is handed
    /// over with the others taken since at the next [`Sink::send`]. `frame_seq`: the stereo
    /// frame it belongs to (its images and header, the header last), 0 for any other.
    #[allow(clippy::too_many_arguments)]
    pub fn try_write(
        &mut self,
        channel: ChannelId,
        sequence: u32,
        log_time_ns: u64,
        publish_time_ns: u64,
        frame_seq: u64,
        data: Vec<u8>,
    ) -> Result<(), SinkRefused> {
        if self.failed.load(Ordering::Acquire) {
            return Err(SinkRefused::Failed);
        }
        if self.shared.stopped.load(Ordering::Acquire) {
            self.pool.give(data);
            return Err(SinkRefused::Stopped);
        }
        let len = data.len() as u64;
        if self.queued_bytes.load(Ordering::Acquire) + len > self.max_queue_bytes {
            self.pool.give(data);
            // Whatever waits for a wake is what fills the queue: the writer must take it.
            self.hand_over(true);
            return Err(SinkRefused::Full);
        }
        self.queued_bytes.fetch_add(len, Ordering::AcqRel);
        self.pending.push(Record {
            channel,
            sequence,
            log_time_ns,
            publish_time_ns,
            frame_seq,
            data,
        });
        Ok(())
    }

    /// Hands the messages taken since the last call to the writer thread, in one go.
    pub fn send(&mut self) {
        self.hand_over(false);
    }

    /// Posts what is pending, and wakes the writer if `wake` or if it is worth a wake.
    fn hand_over(&mut self, wake: bool) {
        let batch = std::mem::take(&mut self.pending);
        self.unwoken_records += batch.len();
        let wake = wake
            || self.unwoken_records >= WAKE_AFTER_RECORDS
            || batch.iter().any(|r| r.data.len() >= RECYCLED_MIN_BYTES);
        if !batch.is_empty() {
            self.mailbox.post(Job::Write(batch), false);
        }
        if wake && self.unwoken_records > 0 {
            self.unwoken_records = 0;
            self.mailbox.ready.notify_one();
        }
    }

    /// An empty buffer to encode a large message into (an image): one the writer is done
    /// with when there is one.
    pub fn buffer(&self) -> Vec<u8> {
        self.pool.take()
    }

    /// Asks the thread to flush what it has (a timer calls this when no message arrives).
    pub fn flush(&mut self) {
        self.send();
        self.unwoken_records = 0;
        self.mailbox.post(Job::Flush, true);
    }

    /// Bytes waiting in the queue.
    pub fn queued_bytes(&self) -> u64 {
        self.queued_bytes.load(Ordering::Acquire)
    }

    /// Writes what is queued, finishes the file and returns what was written (or the error
    /// that stopped the thread).
    pub fn finish(mut self) -> Result<SinkSummary, RecordingError> {
        self.send();
        self.mailbox.close();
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
        self.send();
        self.mailbox.close();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

struct Context<'a> {
    mailbox: &'a Mailbox,
    queued: &'a AtomicU64,
    pool: &'a Pool,
    shared: &'a Shared,
    frame_header: ChannelId,
}

fn write_loop(
    mut store: Store,
    ctx: &Context<'_>,
    mut events: Box<dyn FnMut(Option<SinkEvent>) + Send>,
) -> Result<SinkSummary, RecordingError> {
    let mut emit = |e: Option<SinkEvent>| {
        match e {
            Some(SinkEvent::Stopped { .. }) => ctx.shared.stopped.store(true, Ordering::Release),
            Some(SinkEvent::Resumed { .. }) => ctx.shared.stopped.store(false, Ordering::Release),
            _ => {}
        }
        events(e);
    };
    loop {
        let jobs = ctx.mailbox.take();
        if jobs.is_empty() {
            break; // closed, and everything written
        }
        let mut frames = false;
        let mut event = |e: SinkEvent| emit(Some(e));
        for job in jobs {
            match job {
                Job::Write(batch) => {
                    for r in batch {
                        let len = r.data.len() as u64;
                        let (channel, frame_seq) = (r.channel, r.frame_seq);
                        let header = frame_seq != 0 && channel == ctx.frame_header;
                        match &mut store {
                            Store::Continuous(c) => {
                                let written = c.write(&r, &mut event);
                                ctx.queued.fetch_sub(len, Ordering::AcqRel);
                                ctx.pool.give(r.data);
                                if !written? {
                                    *ctx.shared
                                        .lost
                                        .lock()
                                        .unwrap_or_else(std::sync::PoisonError::into_inner)
                                        .entry(channel.0)
                                        .or_default() += 1;
                                }
                            }
                            Store::BlackBox(b) => {
                                ctx.queued.fetch_sub(len, Ordering::AcqRel);
                                for old in b.push(r) {
                                    ctx.pool.give(old);
                                }
                            }
                        }
                        if header {
                            ctx.shared.last_frame_seq.store(frame_seq, Ordering::Release);
                            frames = true;
                        }
                    }
                }
                Job::Flush => {
                    if let Store::Continuous(c) = &mut store {
                        c.flush(&mut event)?;
                    }
                }
                Job::Suspend(why) => {
                    if let Store::Continuous(c) = &mut store {
                        c.suspend(why, &mut event)?;
                    }
                }
                Job::Snapshot(ask) => match &store {
                    Store::BlackBox(b) => event(match b.snapshot(&ask) {
                        Ok(written) => written,
                        Err(e) => SinkEvent::SnapshotFailed { why: e.to_string() },
                    }),
                    Store::Continuous(_) => event(SinkEvent::SnapshotFailed {
                        why: "this recorder writes every message to its files (no --snapshot-s): there is no black box to snapshot".into(),
                    }),
                },
            }
        }
        if frames {
            emit(None);
        }
    }
    let (files, bytes_written) = match store {
        Store::Continuous(c) => c.finish()?,
        Store::BlackBox(_) => (Vec::new(), 0),
    };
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
    use crate::store::Continuous;
    use crate::writer::{ChannelSpec, Recording, WriterOptions};

    fn start(rec: Recording, budget: u64) -> Sink {
        Sink::start(
            Store::Continuous(Box::new(Continuous::new(rec, 0))),
            budget,
            ChannelId(99),
            Box::new(|_| {}),
        )
    }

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
        let mut sink = start(rec, 10);
        assert_eq!(
            sink.try_write(ChannelId(0), 1, 1, 1, 0, vec![0; 11]),
            Err(SinkRefused::Full)
        );
        for i in 0..100 {
            // Small messages: the thread drains faster than we can fill 10 bytes … mostly.
            while sink.try_write(ChannelId(0), i, 1, 1, 0, vec![b'1'; 4]) == Err(SinkRefused::Full)
            {
                sink.send();
                std::thread::yield_now();
            }
        }
        sink.flush();
        let summary = sink.finish().unwrap();
        assert_eq!(summary.bytes_written, 400);
        let counts = crate::Session::open(dir.path()).unwrap().counts().unwrap();
        assert_eq!(counts["/t"], 100);
    }

    #[test]
    fn small_messages_wait_for_an_image_or_a_flush_to_wake_the_writer() {
        let dir = tempfile::tempdir().unwrap();
        let spec = |topic: &str| ChannelSpec {
            topic: topic.into(),
            schema_name: String::new(),
            schema_encoding: String::new(),
            schema_data: Vec::new(),
            message_encoding: "json".into(),
        };
        let rec = Recording::create(
            WriterOptions::new(dir.path()),
            vec![spec("/state"), spec("/image")],
            Vec::new(),
        )
        .unwrap();
        let mut sink = start(rec, 64 << 20);
        let drained = |sink: &Sink| {
            (0..200).any(|_| {
                std::thread::sleep(std::time::Duration::from_millis(5));
                sink.mailbox.waiting() == 0
            })
        };
        // Once the writer has taken a flush it sleeps until woken.
        sink.flush();
        assert!(drained(&sink));
        std::thread::sleep(std::time::Duration::from_millis(20));
        for i in 0..10 {
            sink.try_write(ChannelId(0), i, 1, 1, 0, vec![b'1'; 8])
                .unwrap();
            sink.send();
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
        assert_eq!(
            sink.mailbox.waiting(),
            10,
            "ten small batches wait, unwoken"
        );
        sink.try_write(ChannelId(1), 0, 2, 2, 0, vec![0; RECYCLED_MIN_BYTES])
            .unwrap();
        sink.send();
        assert!(drained(&sink), "an image wakes the writer");
        // The image's buffer comes back for the next image.
        assert!(
            (0..200).any(|_| {
                std::thread::sleep(std::time::Duration::from_millis(5));
                !sink.pool.0.lock().unwrap().is_empty()
            }),
            "the written image's buffer is recycled"
        );
        assert!(sink.buffer().capacity() >= RECYCLED_MIN_BYTES);
        sink.try_write(ChannelId(0), 10, 3, 3, 0, vec![b'1'; 8])
            .unwrap();
        sink.flush();
        assert!(drained(&sink), "a flush wakes the writer");
        let counts = {
            let summary = sink.finish().unwrap();
            assert_eq!(summary.bytes_written, 11 * 8 + RECYCLED_MIN_BYTES as u64);
            crate::Session::open(dir.path()).unwrap().counts().unwrap()
        };
        assert_eq!((counts["/state"], counts["/image"]), (11, 1));
    }
}
