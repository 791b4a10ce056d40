//! The frame list of a recording: one pass over every file, the frames paired by
//! [`Session::frames`] (each `/stereo/frame` header with the left and right images the
//! recorder wrote just before it), checking that every image is the mono8 image of the
//! header's size.
//!
//! The list holds headers and positions only (file, message index, pixel byte range inside
//! the message), not pixels: a recording can be far larger than memory.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use momac_recording_file::frames::{FrameRead, ImageSide, MessageRef, RecordedFrame};
use momac_recording_file::{RecordingError, Session};
use momac_recording_schema::json::StereoFrameJson;
use momac_recording_schema::topics;
use momac_types::msg::{Encoding, StereoFrameHeader};
use serde::Deserialize;

use super::{FrameSelection, ReplayError};
use crate::source::FrameGeometry;

/// Where one image's pixels are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct ImageRef {
    /// Which file of the session.
    pub file: usize,
    /// The message's index in that file.
    pub index: u64,
    /// First pixel byte, within the message.
    pub start: usize,
    /// One past the last pixel byte, within the message.
    pub end: usize,
}

/// One recorded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Frame {
    /// Its header as recorded.
    pub header: StereoFrameHeader,
    /// The left image.
    pub left: ImageRef,
    /// The right image.
    pub right: ImageRef,
}

/// The frames of a recording.
#[derive(Debug)]
pub(super) struct Index {
    /// The frames to replay, in recorded order.
    pub frames: Vec<Frame>,
    /// Their shape (the first frame's).
    pub geometry: FrameGeometry,
    /// Frames in the recording with both images.
    pub recorded: u64,
    /// Headers whose images were not just before them (the recorder missed one): skipped.
    pub incomplete: u64,
    /// The capture instants of the first and the last frame with both images (before
    /// [`FrameSelection::Processed`]), ns: what `--start` and `--end` count from.
    pub recorded_span_ns: (u64, u64),
}

/// Only the frame sequence of a `/vision/blobs` message.
#[derive(Deserialize)]
struct BlobSeq {
    trace: TraceSeq,
}

#[derive(Deserialize)]
struct TraceSeq {
    frame_seq: u64,
}

/// The fields of a `foxglove.RawImage` replay needs, read from its protobuf wire form without
/// copying `data`.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub(super) struct RawImageFields<'a> {
    /// `width` (field 2).
    pub width: u32,
    /// `height` (field 3).
    pub height: u32,
    /// `step` (field 5).
    pub step: u32,
    /// `encoding` (field 4).
    pub encoding: &'a [u8],
    /// `data` (field 6): its byte range within the message.
    pub data: std::ops::Range<usize>,
}

fn varint(buf: &mut &[u8]) -> Result<u64, String> {
    let mut value = 0u64;
    for shift in (0..64).step_by(7) {
        let (&byte, rest) = buf
            .split_first()
            .ok_or("protobuf: the message ends inside a varint")?;
        *buf = rest;
        value |= u64::from(byte & 0x7F) << shift;
        if byte & 0x80 == 0 {
            return Ok(value);
        }
    }
    Err("protobuf: varint longer than 10 bytes".into())
}

fn take<'a>(buf: &mut &'a [u8], n: u64) -> Result<&'a [u8], String> {
    let n = usize::try_from(n).map_err(|_| "protobuf: field length overflows")?;
    if buf.len() < n {
        return Err(format!(
            "protobuf: a field of {n} bytes, {} left in the message",
            buf.len()
        ));
    }
    let (head, rest) = buf.split_at(n);
    *buf = rest;
    Ok(head)
}

/// Reads a `foxglove.RawImage` (the last value of a repeated field wins, as in protobuf).
pub(super) fn scan_raw_image(msg: &[u8]) -> Result<RawImageFields<'_>, String> {
    let mut out = RawImageFields::default();
    let mut buf = msg;
    while !buf.is_empty() {
        let key = varint(&mut buf)?;
        let tag = key >> 3;
        match key & 7 {
            0 => {
                varint(&mut buf)?;
            }
            1 => {
                take(&mut buf, 8)?;
            }
            2 => {
                let len = varint(&mut buf)?;
                let start = msg.len() - buf.len();
                let bytes = take(&mut buf, len)?;
                match tag {
                    4 => out.encoding = bytes,
                    6 => out.data = start..start + bytes.len(),
                    _ => {}
                }
            }
            5 => {
                let bytes = take(&mut buf, 4)?;
                let v = u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]);
                match tag {
                    2 => out.width = v,
                    3 => out.height = v,
                    5 => out.step = v,
                    _ => {}
                }
            }
            w => return Err(format!("protobuf: field {tag} has wire type {w} (groups?)")),
        }
    }
    Ok(out)
}

/// An image read but not yet paired with its header.
#[derive(Debug, Clone)]
struct Pending {
    at: ImageRef,
    width: u32,
    height: u32,
    step: u32,
}

/// The topic of an image side.
fn image_topic(side: ImageSide) -> &'static str {
    match side {
        ImageSide::Left => topics::LEFT_IMAGE.name,
        ImageSide::Right => topics::RIGHT_IMAGE.name,
    }
}

fn bad(m: &MessageRef<'_>, topic: &'static str, message: String) -> ReplayError {
    ReplayError::BadMessage {
        file: m.path.to_owned(),
        topic,
        index: m.index,
        message,
    }
}

/// What the frame list reads of each message: image positions and sizes, headers, and the
/// frames segment answered; with the counts of what it saw.
struct Reader {
    selection: FrameSelection,
    processed: HashSet<u64>,
    saw_blobs: bool,
    images: u64,
}

impl FrameRead for Reader {
    type Image = Pending;
    /// The header, and the file and index of its message.
    type Header = (StereoFrameHeader, usize, u64);
    type Error = ReplayError;

    fn image(&mut self, side: ImageSide, m: &MessageRef<'_>) -> Result<Pending, ReplayError> {
        self.images += 1;
        let topic = image_topic(side);
        let f = scan_raw_image(m.data).map_err(|e| bad(m, topic, e))?;
        if f.encoding != b"mono8" {
            return Err(bad(
                m,
                topic,
                format!(
                    "encoding `{}`: replay needs mono8",
                    String::from_utf8_lossy(f.encoding)
                ),
            ));
        }
        Ok(Pending {
            at: ImageRef {
                file: m.file,
                index: m.index,
                start: f.data.start,
                end: f.data.end,
            },
            width: f.width,
            height: f.height,
            step: f.step,
        })
    }

    fn header(
        &mut self,
        m: &MessageRef<'_>,
    ) -> Result<(StereoFrameHeader, usize, u64), ReplayError> {
        let j: StereoFrameJson = serde_json::from_slice(m.data)
            .map_err(|e| bad(m, topics::STEREO_FRAME.name, format!("JSON: {e}")))?;
        Ok((StereoFrameHeader::from(&j), m.file, m.index))
    }

    fn other(&mut self, m: &MessageRef<'_>) -> Result<(), ReplayError> {
        if m.topic != topics::BLOBS.name {
            return Ok(());
        }
        self.saw_blobs = true;
        if self.selection == FrameSelection::Processed {
            let b: BlobSeq = serde_json::from_slice(m.data)
                .map_err(|e| bad(m, topics::BLOBS.name, format!("JSON: {e}")))?;
            self.processed.insert(b.trace.frame_seq);
        }
        Ok(())
    }
}

impl From<RecordingError> for ReplayError {
    fn from(e: RecordingError) -> Self {
        match e {
            RecordingError::Damaged {
                path,
                after_messages,
                source,
            } => ReplayError::Damaged {
                file: path,
                message: format!("after message {after_messages}: {source}"),
            },
            RecordingError::Mcap { path, source } => ReplayError::Damaged {
                file: path,
                message: source.to_string(),
            },
            // The frame iterator reports only damage; anything else names its own file.
            other => ReplayError::Damaged {
                file: PathBuf::new(),
                message: other.to_string(),
            },
        }
    }
}

/// Builds the frame list of `session` (opened from `path`).
pub(super) fn build(
    session: &Session,
    path: &Path,
    selection: FrameSelection,
) -> Result<Index, ReplayError> {
    let mut frames: Vec<Frame> = Vec::new();
    let (mut headers, mut incomplete) = (0u64, 0u64);
    let mut first: Option<StereoFrameHeader> = None;
    let reader = Reader {
        selection,
        processed: HashSet::new(),
        saw_blobs: false,
        images: 0,
    };
    let mut recorded_frames = session.frames(topics::FRAME, reader);
    for frame in recorded_frames.by_ref() {
        headers += 1;
        let ((header, file, index), l, r) = match frame? {
            RecordedFrame::Complete {
                header,
                left,
                right,
            } => (header, left, right),
            RecordedFrame::Incomplete { .. } => {
                incomplete += 1;
                continue;
            }
        };
        let header_file = session.files()[file].path();
        check_frame(&header, &[&l, &r], header_file, index)?;
        match &first {
            None => first = Some(header),
            Some(f) => check_same_size(f, &header, header_file, index)?,
        }
        frames.push(Frame {
            header,
            left: l.at,
            right: r.at,
        });
    }
    let Reader {
        processed,
        saw_blobs,
        images,
        ..
    } = recorded_frames.into_reader();

    let missing = |topic: &'static str, why: &'static str| ReplayError::MissingTopic {
        path: path.to_owned(),
        topic,
        why,
    };
    if headers == 0 {
        return Err(missing(
            topics::STEREO_FRAME.name,
            "the recording holds no frame headers",
        ));
    }
    if images == 0 {
        return Err(missing(
            topics::LEFT_IMAGE.name,
            "the recording holds no images (was it recorded without them?)",
        ));
    }
    let recorded = frames.len() as u64;
    let recorded_span_ns = frames.first().map_or((0, 0), |f| {
        let first = f.header.capture_ns();
        let last = frames.iter().map(|f| f.header.capture_ns()).max();
        (first, last.unwrap_or(first))
    });
    if selection == FrameSelection::Processed {
        if !saw_blobs {
            return Err(missing(
                topics::BLOBS.name,
                "`--frames processed` replays the frames segment processed; use `--frames all`",
            ));
        }
        frames.retain(|f| processed.contains(&f.header.sequence()));
    }
    let Some(first) = frames.first() else {
        return Err(ReplayError::NoFrames {
            path: path.to_owned(),
            why: format!(
                "{headers} headers, {recorded} with both images{}",
                if selection == FrameSelection::Processed {
                    ", none of them on /vision/blobs"
                } else {
                    ""
                }
            ),
        });
    };
    let h = first.header;
    Ok(Index {
        geometry: FrameGeometry {
            width_px: h.width_px,
            height_px: h.height_px,
            stride_bytes: h.stride_bytes,
            encoding: Encoding::Mono8,
        },
        frames,
        recorded,
        incomplete,
        recorded_span_ns,
    })
}

/// The header says mono8 and both images are of its size.
fn check_frame(
    header: &StereoFrameHeader,
    images: &[&Pending; 2],
    file: &Path,
    index: u64,
) -> Result<(), ReplayError> {
    let bad = |topic: &'static str, index: u64, message: String| ReplayError::BadMessage {
        file: file.to_owned(),
        topic,
        index,
        message,
    };
    if header.encoding() != Some(Encoding::Mono8) {
        return Err(bad(
            topics::STEREO_FRAME.name,
            index,
            format!(
                "frame {}: encoding code {}, replay needs mono8 (1)",
                header.sequence(),
                header.encoding
            ),
        ));
    }
    if header.stride_bytes < header.width_px || header.image_len() == 0 {
        return Err(bad(
            topics::STEREO_FRAME.name,
            index,
            format!(
                "frame {}: {}x{} stride {} is not an image",
                header.sequence(),
                header.width_px,
                header.height_px,
                header.stride_bytes
            ),
        ));
    }
    for (topic, p) in [topics::LEFT_IMAGE.name, topics::RIGHT_IMAGE.name]
        .into_iter()
        .zip(images)
    {
        let len = p.at.end - p.at.start;
        if (p.width, p.height, p.step) != (header.width_px, header.height_px, header.stride_bytes)
            || len != header.image_len()
        {
            return Err(bad(
                topic,
                p.at.index,
                format!(
                    "frame {}: image {}x{} step {} with {len} bytes, its header says {}x{} stride {} ({} bytes)",
                    header.sequence(),
                    p.width,
                    p.height,
                    p.step,
                    header.width_px,
                    header.height_px,
                    header.stride_bytes,
                    header.image_len()
                ),
            ));
        }
    }
    Ok(())
}

fn check_same_size(
    first: &StereoFrameHeader,
    h: &StereoFrameHeader,
    file: &Path,
    index: u64,
) -> Result<(), ReplayError> {
    let size = |h: &StereoFrameHeader| (h.width_px, h.height_px, h.stride_bytes);
    if size(first) == size(h) {
        return Ok(());
    }
    Err(ReplayError::SizeChanged {
        file: file.to_owned(),
        index,
        frame_seq: h.sequence(),
        size: size(h),
        first_seq: first.sequence(),
        first_size: size(first),
    })
}
