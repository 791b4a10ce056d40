//! Recorded stereo frames read back: each frame header paired with the left and the right image
//! the recorder wrote just before it, in that order.
//!
//! The recorder writes a frame as three messages — left image, right image, header — and
//! nothing between them, so a header whose two images are not the two messages just before it
//! is a frame whose image the recorder missed (its queue was full): [`RecordedFrame::Incomplete`].
//! The rule is here once, for replay and for the replay check; the topics are parameters
//! ([`FrameTopics`]), so this crate stays free of momac's schema.
//!
//! Reading is zero-copy per message: [`MessageCursor`] drives MCAP's sans-io reader over the
//! mapped file, which decompresses each chunk into a buffer it reuses, and hands each message
//! out as a slice of it. What an image becomes (its pixels copied, or only where they are) is
//! the caller's [`FrameRead`].
//!
//! ```
//! use momac_recording_file::frames::{FramePairing, ImageSide, RecordedFrame};
//!
//! let mut pairing = FramePairing::default();
//! pairing.image(ImageSide::Left, "L1");
//! pairing.image(ImageSide::Right, "R1");
//! assert_eq!(pairing.header(1), RecordedFrame::Complete { header: 1, left: "L1", right: "R1" });
//! pairing.image(ImageSide::Right, "R2"); // its left image was missed
//! assert_eq!(pairing.header(2), RecordedFrame::Incomplete { header: 2 });
//! ```

use std::collections::HashMap;
use std::path::Path;

use mcap::records::{Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::{McapError, parse_record};

use crate::error::RecordingError;
use crate::read::{McapFile, Session};

/// One message, borrowed from the reader's buffer.
#[derive(Debug, Clone, Copy)]
pub struct MessageRef<'a> {
    /// Which file of the session (from 0).
    pub file: usize,
    /// That file's path.
    pub path: &'a Path,
    /// The message's position among the file's messages, from 0.
    pub index: u64,
    /// Its topic.
    pub topic: &'a str,
    /// The encoded message.
    pub data: &'a [u8],
}

/// A cursor over the messages of one mapped file, in file order, without a copy per message.
///
/// `McapFile::for_each_message` copies every message into a fresh buffer first: fine for JSON,
/// a whole image per message for a replay.
pub struct MessageCursor {
    file: usize,
    reader: LinearReader,
    fed: usize,
    next_index: u64,
    topics: HashMap<u16, String>,
    done: bool,
}

impl std::fmt::Debug for MessageCursor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MessageCursor")
            .field("file", &self.file)
            .field("next_index", &self.next_index)
            .field("done", &self.done)
            .finish_non_exhaustive()
    }
}

impl MessageCursor {
    /// A cursor at the start of file `file` of a session (the number goes into each
    /// [`MessageRef`]).
    pub fn new(file: usize) -> Self {
        Self {
            file,
            reader: LinearReader::new_with_options(LinearReaderOptions::default()),
            fed: 0,
            next_index: 0,
            topics: HashMap::new(),
            done: false,
        }
    }

    /// Which file of the session this cursor reads.
    pub fn file(&self) -> usize {
        self.file
    }

    /// The index the next message will have.
    pub fn next_index(&self) -> u64 {
        self.next_index
    }

    /// Calls `f` with the next message of `file` (the file this cursor reads: always the same
    /// one) and returns its result; `Ok(None)` after the last message.
    ///
    /// # Errors
    ///
    /// [`RecordingError::Damaged`] for a file that is not valid MCAP or is cut short, naming it
    /// and how many messages were read before.
    pub fn next<R>(
        &mut self,
        file: &McapFile,
        f: impl FnOnce(MessageRef<'_>) -> R,
    ) -> Result<Option<R>, RecordingError> {
        let after = self.next_index;
        self.step(file, f)
            .map_err(|source| RecordingError::Damaged {
                path: file.path().to_owned(),
                after_messages: after,
                source,
            })
    }

    fn step<R>(
        &mut self,
        file: &McapFile,
        f: impl FnOnce(MessageRef<'_>) -> R,
    ) -> Result<Option<R>, McapError> {
        if self.done {
            return Ok(None);
        }
        let bytes = file.bytes();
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
                            self.topics.insert(c.id, c.topic.clone());
                        }
                    }
                    op::MESSAGE => {
                        let Record::Message { header, data } = parse_record(opcode, data)? else {
                            continue;
                        };
                        let topic = self.topics.get(&header.channel_id).ok_or(
                            McapError::UnknownChannel(header.sequence, header.channel_id),
                        )?;
                        let index = self.next_index;
                        self.next_index += 1;
                        return Ok(Some(f(MessageRef {
                            file: self.file,
                            path: file.path(),
                            index,
                            topic,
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

/// The three topics of a recorded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameTopics<'a> {
    /// The left image's topic.
    pub left: &'a str,
    /// The right image's topic.
    pub right: &'a str,
    /// The header's topic.
    pub header: &'a str,
}

/// Which image of the pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageSide {
    /// The left image (written first).
    Left,
    /// The right image (written second).
    Right,
}

/// A frame header, and its two images if they were the two messages just before it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RecordedFrame<I, H> {
    /// Both images, left then right, just before the header.
    Complete {
        /// The header as the caller read it.
        header: H,
        /// The left image as the caller read it.
        left: I,
        /// The right image as the caller read it.
        right: I,
    },
    /// A header without its two images just before it (the recorder missed one).
    Incomplete {
        /// The header as the caller read it.
        header: H,
    },
}

/// The pairing rule alone, fed message by message (no I/O): left, right, header in that order
/// and nothing between them make a frame.
#[derive(Debug, Clone)]
pub struct FramePairing<I> {
    left: Option<I>,
    right: Option<I>,
}

impl<I> Default for FramePairing<I> {
    fn default() -> Self {
        Self {
            left: None,
            right: None,
        }
    }
}

impl<I> FramePairing<I> {
    /// An image: a left one starts a frame; a right one completes a started frame's pair, or
    /// (without a left one just before it) breaks it.
    pub fn image(&mut self, side: ImageSide, image: I) {
        match side {
            ImageSide::Left => (self.left, self.right) = (Some(image), None),
            ImageSide::Right if self.left.is_some() && self.right.is_none() => {
                self.right = Some(image);
            }
            ImageSide::Right => self.other(),
        }
    }

    /// A header: the frame it ends.
    pub fn header<H>(&mut self, header: H) -> RecordedFrame<I, H> {
        match (self.left.take(), self.right.take()) {
            (Some(left), Some(right)) => RecordedFrame::Complete {
                header,
                left,
                right,
            },
            _ => RecordedFrame::Incomplete { header },
        }
    }

    /// Any other message: the images before it belong to no header.
    pub fn other(&mut self) {
        (self.left, self.right) = (None, None);
    }
}

/// What a frame's messages become, for [`Session::frames`].
pub trait FrameRead {
    /// What is kept of an image until its header arrives.
    type Image;
    /// What a header becomes.
    type Header;
    /// Why a message cannot be read.
    type Error: From<RecordingError>;

    /// Reads an image message.
    ///
    /// # Errors
    ///
    /// An image that cannot be read ends the iteration with this error.
    fn image(&mut self, side: ImageSide, m: &MessageRef<'_>) -> Result<Self::Image, Self::Error>;

    /// Reads a header message.
    ///
    /// # Errors
    ///
    /// A header that cannot be read ends the iteration with this error.
    fn header(&mut self, m: &MessageRef<'_>) -> Result<Self::Header, Self::Error>;

    /// Sees any other message (nothing by default).
    ///
    /// # Errors
    ///
    /// Ends the iteration with this error.
    fn other(&mut self, m: &MessageRef<'_>) -> Result<(), Self::Error> {
        let _ = m;
        Ok(())
    }
}

/// The recorded frames of a session, file after file (a frame may span a rotation): one item
/// per header. An error ends the iteration.
#[derive(Debug)]
pub struct Frames<'s, R: FrameRead> {
    session: &'s Session,
    topics: FrameTopics<'s>,
    read: R,
    cursor: Option<MessageCursor>,
    pairing: FramePairing<R::Image>,
    failed: bool,
}

impl<'s, R: FrameRead> Frames<'s, R> {
    /// The reader, with whatever it gathered on the way.
    pub fn into_reader(self) -> R {
        self.read
    }

    /// The reader.
    pub fn reader(&self) -> &R {
        &self.read
    }
}

impl<R: FrameRead> Iterator for Frames<'_, R> {
    type Item = Result<RecordedFrame<R::Image, R::Header>, R::Error>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let files = self.session.files();
        loop {
            let cursor = self.cursor.get_or_insert_with(|| MessageCursor::new(0));
            let file = files.get(cursor.file())?;
            let (topics, read, pairing) = (&self.topics, &mut self.read, &mut self.pairing);
            let step = cursor.next(file, |m| -> Result<_, R::Error> {
                let side = if m.topic == topics.left {
                    Some(ImageSide::Left)
                } else if m.topic == topics.right {
                    Some(ImageSide::Right)
                } else {
                    None
                };
                if let Some(side) = side {
                    pairing.image(side, read.image(side, &m)?);
                    Ok(None)
                } else if m.topic == topics.header {
                    Ok(Some(pairing.header(read.header(&m)?)))
                } else {
                    pairing.other();
                    read.other(&m)?;
                    Ok(None)
                }
            });
            match step {
                Ok(Some(Ok(Some(frame)))) => return Some(Ok(frame)),
                Ok(Some(Ok(None))) => {}
                Ok(None) => *cursor = MessageCursor::new(cursor.file() + 1),
                Ok(Some(Err(e))) => {
                    self.failed = true;
                    return Some(Err(e));
                }
                Err(e) => {
                    self.failed = true;
                    return Some(Err(e.into()));
                }
            }
        }
    }
}

impl Session {
    /// The recorded frames on `topics` (see the module docs), each message read by `read`.
    pub fn frames<'s, R: FrameRead>(&'s self, topics: FrameTopics<'s>, read: R) -> Frames<'s, R> {
        Frames {
            session: self,
            topics,
            read,
            cursor: None,
            pairing: FramePairing::default(),
            failed: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::writer::{ChannelId, ChannelSpec, Recording, WriterOptions};

    const TOPICS: FrameTopics<'static> = FrameTopics {
        left: "/l",
        right: "/r",
        header: "/h",
    };

    /// A frame as [`Bytes`] reads it: images as (index, bytes), the header as bytes.
    type Frame = RecordedFrame<(u64, Vec<u8>), Vec<u8>>;

    /// Reads each message as its bytes, counting the others.
    #[derive(Default)]
    struct Bytes {
        others: u64,
    }

    impl FrameRead for Bytes {
        type Image = (u64, Vec<u8>);
        type Header = Vec<u8>;
        type Error = RecordingError;
        fn image(&mut self, _: ImageSide, m: &MessageRef<'_>) -> Result<Self::Image, Self::Error> {
            Ok((m.index, m.data.to_vec()))
        }
        fn header(&mut self, m: &MessageRef<'_>) -> Result<Self::Header, Self::Error> {
            if m.data == b"bad" {
                return Err(RecordingError::BadMessage {
                    path: m.path.to_owned(),
                    topic: m.topic.to_owned(),
                    index: m.index,
                    reason: "bad header".into(),
                });
            }
            Ok(m.data.to_vec())
        }
        fn other(&mut self, _: &MessageRef<'_>) -> Result<(), Self::Error> {
            self.others += 1;
            Ok(())
        }
    }

    /// Writes `messages` (topic, bytes) into a recording in `dir`, rotated after `rotate_at`
    /// messages when given.
    fn write(dir: &Path, messages: &[(&str, &[u8])], rotate_at: Option<usize>) {
        let channels = ["/l", "/r", "/h", "/other"]
            .iter()
            .map(|t| ChannelSpec {
                topic: (*t).into(),
                schema_name: String::new(),
                schema_encoding: String::new(),
                schema_data: Vec::new(),
                message_encoding: "raw".into(),
            })
            .collect::<Vec<_>>();
        let options = || {
            let mut o = WriterOptions::new(dir);
            o.compression = crate::Compression::None;
            o.chunk_bytes = 1024;
            o
        };
        let mut rec = Recording::create(options(), channels.clone(), Vec::new()).unwrap();
        for (k, (topic, data)) in messages.iter().enumerate() {
            if rotate_at == Some(k) {
                rec.finish().unwrap();
                rec = Recording::create(options(), channels.clone(), Vec::new()).unwrap();
            }
            let ch = ["/l", "/r", "/h", "/other"]
                .iter()
                .position(|t| t == topic)
                .unwrap();
            rec.write(ChannelId(ch), k as u32, k as u64 + 1, k as u64 + 1, data)
                .unwrap();
        }
        rec.finish().unwrap();
    }

    fn read_all(dir: &Path) -> (Vec<Result<Frame, RecordingError>>, u64) {
        let session = Session::open(dir).unwrap();
        let mut frames = session.frames(TOPICS, Bytes::default());
        let items: Vec<_> = frames.by_ref().collect();
        (items, frames.into_reader().others)
    }

    fn complete(header: &[u8], left: (u64, &[u8]), right: (u64, &[u8])) -> Frame {
        RecordedFrame::Complete {
            header: header.to_vec(),
            left: (left.0, left.1.to_vec()),
            right: (right.0, right.1.to_vec()),
        }
    }

    #[test]
    fn each_header_gets_the_two_images_just_before_it() {
        let dir = tempfile::tempdir().unwrap();
        write(
            dir.path(),
            &[
                ("/l", b"L1"),
                ("/r", b"R1"),
                ("/h", b"H1"),
                ("/other", b"x"),
                ("/l", b"L2"),
                ("/r", b"R2"),
                ("/h", b"H2"),
            ],
            None,
        );
        let (items, others) = read_all(dir.path());
        let items: Vec<_> = items.into_iter().map(Result::unwrap).collect();
        assert_eq!(
            items,
            vec![
                complete(b"H1", (0, b"L1"), (1, b"R1")),
                complete(b"H2", (4, b"L2"), (5, b"R2")),
            ]
        );
        assert_eq!(others, 1);
    }

    #[test]
    fn a_frame_missing_an_image_is_incomplete() {
        let dir = tempfile::tempdir().unwrap();
        write(
            dir.path(),
            &[
                ("/r", b"R1"), // its left image was missed
                ("/h", b"H1"),
                ("/l", b"L2"), // its right image was missed
                ("/h", b"H2"),
                ("/h", b"H3"), // both missed
                ("/l", b"L4"),
                ("/r", b"R4"),
                ("/other", b"x"), // something between the images and the header
                ("/h", b"H4"),
                ("/l", b"L5"),
                ("/r", b"R5"),
                ("/h", b"H5"),
            ],
            None,
        );
        let (items, _) = read_all(dir.path());
        let items: Vec<_> = items.into_iter().map(Result::unwrap).collect();
        let incomplete = |h: &[u8]| RecordedFrame::Incomplete { header: h.to_vec() };
        assert_eq!(
            items,
            vec![
                incomplete(b"H1"),
                incomplete(b"H2"),
                incomplete(b"H3"),
                incomplete(b"H4"),
                complete(b"H5", (9, b"L5"), (10, b"R5")),
            ]
        );
    }

    #[test]
    fn images_out_of_order_make_no_frame() {
        let dir = tempfile::tempdir().unwrap();
        write(
            dir.path(),
            &[
                ("/r", b"R1"),
                ("/l", b"L1"),
                ("/h", b"H1"), // right before left: a left alone
                ("/l", b"L2"),
                ("/r", b"R2"),
                ("/r", b"R2b"), // a second right breaks the pair
                ("/h", b"H2"),
                ("/l", b"L3"),
                ("/l", b"L3b"), // a second left starts over
                ("/r", b"R3"),
                ("/h", b"H3"),
            ],
            None,
        );
        let (items, _) = read_all(dir.path());
        let items: Vec<_> = items.into_iter().map(Result::unwrap).collect();
        assert_eq!(
            items,
            vec![
                RecordedFrame::Incomplete {
                    header: b"H1".to_vec()
                },
                RecordedFrame::Incomplete {
                    header: b"H2".to_vec()
                },
                complete(b"H3", (8, b"L3b"), (9, b"R3")),
            ]
        );
    }

    #[test]
    fn a_frame_spans_a_rotation_and_indices_are_per_file() {
        let dir = tempfile::tempdir().unwrap();
        write(
            dir.path(),
            &[("/l", b"L1"), ("/r", b"R1"), ("/h", b"H1")],
            Some(2),
        );
        let (items, _) = read_all(dir.path());
        let items: Vec<_> = items.into_iter().map(Result::unwrap).collect();
        assert_eq!(items, vec![complete(b"H1", (0, b"L1"), (1, b"R1"))]);
        let session = Session::open(dir.path()).unwrap();
        assert_eq!(session.files().len(), 2);
    }

    #[test]
    fn a_truncated_file_or_a_bad_message_ends_with_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let frames: Vec<(&str, &[u8])> = (0..50)
            .flat_map(|_| {
                [
                    ("/l", &[7u8; 256][..]),
                    ("/r", &[8u8; 256][..]),
                    ("/h", b"H"),
                ]
            })
            .collect();
        write(dir.path(), &frames, None);
        let path = crate::recording_files(dir.path()).unwrap().remove(0);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let (items, _) = read_all(dir.path());
        let (last, first) = items.split_last().unwrap();
        assert!(!first.is_empty() && first.iter().all(Result::is_ok));
        match last {
            Err(RecordingError::Damaged {
                path: p,
                after_messages,
                ..
            }) => {
                assert_eq!(p, &path);
                assert!(*after_messages >= 3 * first.len() as u64);
            }
            other => panic!("{other:?}"),
        }

        let dir = tempfile::tempdir().unwrap();
        write(
            dir.path(),
            &[("/l", b"L1"), ("/r", b"R1"), ("/h", b"bad"), ("/h", b"H2")],
            None,
        );
        let (items, _) = read_all(dir.path());
        assert_eq!(items.len(), 1, "an error ends the iteration");
        assert!(matches!(
            &items[0],
            Err(RecordingError::BadMessage { index: 2, .. })
        ));
    }
}
