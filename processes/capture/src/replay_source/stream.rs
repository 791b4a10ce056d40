//! One recording file read message by message without a copy per message: MCAP's sans-io
//! reader decompresses each chunk into a buffer it reuses, and each message is handed out as a
//! slice of that buffer, so an image goes from there straight into the caller's buffer.
//!
//! `mcap::MessageStream` (what `momac_recording_file::Session::for_each_message` uses) copies every
//! message into a fresh `Vec` first: fine for JSON, 300 kB per image for a replay.

use std::collections::HashMap;

use mcap::records::{Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::{McapError, parse_record};
use momac_recording_schema::topics;

/// What a message is, for replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Kind {
    /// `/camera/left/image`.
    Left,
    /// `/camera/right/image`.
    Right,
    /// `/stereo/frame`.
    Header,
    /// `/vision/blobs`.
    Blobs,
    /// Anything else.
    Other,
}

impl Kind {
    fn of(topic: &str) -> Self {
        if topic == topics::LEFT_IMAGE.name {
            Kind::Left
        } else if topic == topics::RIGHT_IMAGE.name {
            Kind::Right
        } else if topic == topics::STEREO_FRAME.name {
            Kind::Header
        } else if topic == topics::BLOBS.name {
            Kind::Blobs
        } else {
            Kind::Other
        }
    }

    /// The MCAP topic (for messages).
    pub(super) fn topic(self) -> &'static str {
        match self {
            Kind::Left => topics::LEFT_IMAGE.name,
            Kind::Right => topics::RIGHT_IMAGE.name,
            Kind::Header => topics::STEREO_FRAME.name,
            Kind::Blobs => topics::BLOBS.name,
            Kind::Other => "(other)",
        }
    }
}

/// One message, borrowed from the reader's buffer.
#[derive(Debug)]
pub(super) struct Message<'a> {
    /// Its topic, as replay sees it.
    pub kind: Kind,
    /// Its position among the file's messages, from 0.
    pub index: u64,
    /// The encoded message.
    pub data: &'a [u8],
}

/// A cursor over the messages of one mapped file, in file order.
pub(super) struct FileStream {
    reader: LinearReader,
    fed: usize,
    next_index: u64,
    kinds: HashMap<u16, Kind>,
    done: bool,
}

impl FileStream {
    /// A cursor at the file's start.
    pub(super) fn new() -> Self {
        Self {
            reader: LinearReader::new_with_options(LinearReaderOptions::default()),
            fed: 0,
            next_index: 0,
            kinds: HashMap::new(),
            done: false,
        }
    }

    /// The index the next message will have.
    pub(super) fn next_index(&self) -> u64 {
        self.next_index
    }

    /// Calls `f` with the next message of `bytes` (the file this cursor reads: always the
    /// same one) and returns its result; `Ok(None)` after the last message.
    pub(super) fn next<R>(
        &mut self,
        bytes: &[u8],
        f: impl FnOnce(Message<'_>) -> R,
    ) -> Result<Option<R>, McapError> {
        if self.done {
            return Ok(None);
        }
        loop {
            let Some(event) = self.reader.next_event() else {
                self.done = true;
                return Ok(None);
            };
            match event? {
                LinearReadEvent::ReadRequest(need) => {
                    let n = need.min(bytes.len() - self.fed);
                    self.reader
                        .insert(n)
                        .copy_from_slice(&bytes[self.fed..self.fed + n]);
                    self.reader.notify_read(n);
                    self.fed += n;
                }
                LinearReadEvent::Record { data, opcode } => match opcode {
                    op::CHANNEL => {
                        if let Record::Channel(c) = parse_record(opcode, data)? {
                            self.kinds.insert(c.id, Kind::of(&c.topic));
                        }
                    }
                    op::MESSAGE => {
                        let Record::Message { header, data } = parse_record(opcode, data)? else {
                            continue;
                        };
                        let kind = *self.kinds.get(&header.channel_id).ok_or(
                            McapError::UnknownChannel(header.sequence, header.channel_id),
                        )?;
                        let index = self.next_index;
                        self.next_index += 1;
                        return Ok(Some(f(Message {
                            kind,
                            index,
                            data: &data,
                        })));
                    }
                    // The summary after it repeats channels and holds no messages.
                    op::DATA_END => {
                        self.done = true;
                        return Ok(None);
                    }
                    _ => {}
                },
            }
        }
    }
}
