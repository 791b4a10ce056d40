//! Replay of small recordings written here with the `mcap` crate, in the recorder's layout.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Duration;

use foxglove::messages::{RawImage, Timestamp};
use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions, Writer};
use momac_recording_schema::json::{self, BlobPairJson, StereoFrameJson};
use momac_recording_schema::topics::{self, Topic};
use momac_types::geometry::ArmMount;
use momac_types::msg::{BlobPair, StereoFrameHeader};
use prost::Message as _;

use super::index::scan_raw_image;
use super::*;

const MS: u64 = 1_000_000;

/// One frame to record.
#[derive(Debug, Clone)]
struct TestFrame {
    header: StereoFrameHeader,
    left: Vec<u8>,
    right: Vec<u8>,
}

fn frame(seq: u64, capture_ns: u64, width: u32, height: u32) -> TestFrame {
    let mut header = StereoFrameHeader::mono8(seq, capture_ns, width, height);
    header.trace.publish_seq = seq as u32;
    header.trace.publisher_pid = 4242;
    header.left_right_skew_ns = seq as i64 * 7 - 20;
    let n = (width * height) as usize;
    let px = |salt: u64| -> Vec<u8> {
        (0..n)
            .map(|i| ((i as u64 * 31 + seq * 17 + salt) % 251) as u8)
            .collect()
    };
    TestFrame {
        header,
        left: px(0),
        right: px(100),
    }
}

fn raw_image(f: &TestFrame, pixels: &[u8], frame_id: &str) -> Vec<u8> {
    RawImage {
        timestamp: Some(Timestamp::new(12, 345)),
        frame_id: frame_id.into(),
        width: f.header.width_px,
        height: f.header.height_px,
        encoding: "mono8".into(),
        step: f.header.stride_bytes,
        data: pixels.to_vec().into(),
    }
    .encode_to_vec()
}

/// What to write into a recording, message by message.
#[derive(Debug, Clone)]
enum Item {
    Frame(TestFrame),
    Left(TestFrame),
    /// Right image then header.
    RightAndHeader(TestFrame),
    HeaderOnly(TestFrame),
    Blobs(u64),
    Raw(Topic, Vec<u8>),
}

struct Rec {
    writer: Writer<BufWriter<File>>,
    channels: BTreeMap<&'static str, u16>,
    sequence: u32,
}

impl Rec {
    fn create(path: &Path, compression: Option<Compression>) -> Self {
        let file = BufWriter::new(File::create(path).unwrap());
        let mut writer = WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(4096))
            .create(file)
            .unwrap();
        let mut channels = BTreeMap::new();
        for t in topics::ALL {
            let schema = writer
                .add_schema(t.schema_name, t.encoding.schema_encoding(), b"{}")
                .unwrap();
            let id = writer
                .add_channel(
                    schema,
                    t.name,
                    t.encoding.message_encoding(),
                    &BTreeMap::new(),
                )
                .unwrap();
            channels.insert(t.name, id);
        }
        Self {
            writer,
            channels,
            sequence: 0,
        }
    }

    fn put(&mut self, topic: Topic, data: &[u8]) {
        self.sequence += 1;
        let header = MessageHeader {
            channel_id: self.channels[topic.name],
            sequence: self.sequence,
            log_time: u64::from(self.sequence) * 1000,
            publish_time: u64::from(self.sequence) * 1000,
        };
        self.writer.write_to_known_channel(&header, data).unwrap();
    }

    fn item(&mut self, item: &Item) {
        match item {
            Item::Frame(f) => {
                self.item(&Item::Left(f.clone()));
                self.item(&Item::RightAndHeader(f.clone()));
            }
            Item::Left(f) => self.put(topics::LEFT_IMAGE, &raw_image(f, &f.left, "left")),
            Item::RightAndHeader(f) => {
                self.put(topics::RIGHT_IMAGE, &raw_image(f, &f.right, "right"));
                self.item(&Item::HeaderOnly(f.clone()));
            }
            Item::HeaderOnly(f) => self.put(
                topics::STEREO_FRAME,
                &json::to_bytes(&StereoFrameJson::from(&f.header)),
            ),
            Item::Blobs(seq) => {
                let mut b = BlobPair::default();
                b.trace.frame_seq = *seq;
                b.left.m00 = 0.1 + 0.2;
                self.put(topics::BLOBS, &json::to_bytes(&BlobPairJson::from(&b)));
            }
            Item::Raw(t, bytes) => self.put(*t, bytes),
        }
    }

    fn finish(mut self) {
        self.writer.finish().unwrap();
    }
}

fn write(path: &Path, items: &[Item], compression: Option<Compression>) {
    let mut rec = Rec::create(path, compression);
    for item in items {
        rec.item(item);
    }
    rec.finish();
}

/// Frames 1..=n, `width × height`, captured at irregular instants far from 0.
fn frames(n: u64, width: u32, height: u32) -> Vec<TestFrame> {
    let mut t = 987_654_321_012_345u64;
    (1..=n)
        .map(|seq| {
            t += 3 * MS + seq * 123_457;
            frame(seq, t, width, height)
        })
        .collect()
}

fn stats() -> Item {
    Item::Raw(topics::STATS, br#"{"process":"segment"}"#.to_vec())
}

fn fast() -> ReplayOptions {
    ReplayOptions {
        rate: Rate::Factor(1e6),
        ..ReplayOptions::default()
    }
}

fn open(path: &Path, options: &ReplayOptions) -> ReplaySource {
    let mut s = ReplaySource::open(path, options).unwrap();
    s.start().unwrap();
    s
}

/// Every frame `s` gives, with its images.
fn drain(s: &mut ReplaySource) -> Vec<(CaptureInfo, Vec<u8>, Vec<u8>)> {
    let n = s.geometry().image_len();
    let mut out = Vec::new();
    loop {
        let (mut l, mut r) = (vec![0u8; n], vec![0u8; n]);
        match s.next_into(&mut l, &mut r).unwrap() {
            Some(info) => out.push((info, l, r)),
            None => return out,
        }
    }
}

fn recorded(f: &TestFrame) -> StereoFrameHeader {
    StereoFrameHeader::from(&StereoFrameJson::from(&f.header))
}

#[test]
fn frames_come_back_with_identical_pixels_and_headers() {
    let dir = tempfile::tempdir().unwrap();
    let fs = frames(9, 40, 30); // 1200 B images, chunks of 4 kB: frames span chunks
    for compression in [Some(Compression::Lz4), Some(Compression::Zstd), None] {
        let path = dir.path().join(format!("{compression:?}.mcap"));
        let mut items = vec![stats()];
        for f in &fs {
            items.push(Item::Frame(f.clone()));
            items.push(stats());
        }
        write(&path, &items, compression);
        let mut s = open(&path, &fast());
        assert_eq!(s.kind(), FrameSource::Replay);
        assert_eq!(s.geometry(), FrameGeometry::mono8(40, 30));
        assert_eq!((s.frame_count(), s.recorded_frame_count()), (9, 9));
        let headers: Vec<_> = s.recorded_headers().copied().collect();
        let expected: Vec<_> = fs.iter().map(recorded).collect();
        assert_eq!(headers, expected);
        let got = drain(&mut s);
        assert_eq!(got.len(), fs.len(), "{compression:?}");
        for ((info, l, r), f) in got.iter().zip(&fs) {
            assert_eq!(info.sequence, f.header.sequence());
            assert_eq!(info.skew_ns, f.header.left_right_skew_ns);
            assert!(
                l == &f.left && r == &f.right,
                "{compression:?} frame {}",
                info.sequence
            );
        }
        assert!(s.is_finished() && s.next_due_ns().is_none());
        // Restarting rewinds.
        s.start().unwrap();
        assert_eq!(drain(&mut s).len(), 9);
        s.stop();
        let (mut l, mut r) = (vec![0u8; 1200], vec![0u8; 1200]);
        assert_eq!(s.next_into(&mut l, &mut r), Err(SourceError::NotStarted));
    }
}

#[test]
fn a_session_folder_is_replayed_across_its_files() {
    let dir = tempfile::tempdir().unwrap();
    let fs = frames(5, 16, 8);
    // Rotation between the left and right image of frame 3.
    write(
        &dir.path().join("recording-000.mcap"),
        &[
            Item::Frame(fs[0].clone()),
            Item::Frame(fs[1].clone()),
            Item::Left(fs[2].clone()),
        ],
        Some(Compression::Lz4),
    );
    write(
        &dir.path().join("recording-001.mcap"),
        &[
            Item::RightAndHeader(fs[2].clone()),
            Item::Frame(fs[3].clone()),
            Item::Frame(fs[4].clone()),
        ],
        None,
    );
    let mut s = open(dir.path(), &fast());
    let got = drain(&mut s);
    let seqs: Vec<u64> = got.iter().map(|g| g.0.sequence).collect();
    assert_eq!(seqs, [1, 2, 3, 4, 5]);
    assert!(got[2].1 == fs[2].left && got[2].2 == fs[2].right);
    assert!(got[4].1 == fs[4].left && got[4].2 == fs[4].right);
}

#[test]
fn processed_keeps_only_the_frames_segment_answered_and_incomplete_ones_are_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.mcap");
    let fs = frames(6, 8, 4);
    write(
        &path,
        &[
            Item::Frame(fs[0].clone()),
            Item::Frame(fs[1].clone()),
            Item::Blobs(2),
            Item::Frame(fs[2].clone()),
            Item::HeaderOnly(fs[3].clone()), // the recorder missed its images
            Item::Frame(fs[4].clone()),
            Item::Blobs(4),
            Item::Blobs(5),
            Item::Frame(fs[5].clone()),
        ],
        Some(Compression::Lz4),
    );
    let all = open(&path, &fast());
    assert_eq!((all.frame_count(), all.incomplete_frame_count()), (5, 1));
    let mut processed = open(
        &path,
        &ReplayOptions {
            frames: FrameSelection::Processed,
            ..fast()
        },
    );
    // Frame 4 has blobs but no images: nothing to replay of it.
    assert_eq!(processed.frame_count(), 2);
    assert_eq!(processed.recorded_frame_count(), 5);
    let got = drain(&mut processed);
    assert_eq!(got.iter().map(|g| g.0.sequence).collect::<Vec<_>>(), [2, 5]);
    assert!(got[1].1 == fs[4].left && got[1].2 == fs[4].right);

    // Without /vision/blobs, `processed` has nothing to go by.
    let bare = dir.path().join("bare.mcap");
    write(&bare, &[Item::Frame(fs[0].clone())], None);
    let err = ReplaySource::open(
        &bare,
        &ReplayOptions {
            frames: FrameSelection::Processed,
            ..fast()
        },
    )
    .unwrap_err();
    assert!(
        matches!(err, ReplayError::MissingTopic { topic, .. } if topic == topics::BLOBS.name),
        "{err}"
    );
}

#[test]
fn recorded_stamps_keep_every_difference_and_replay_stamps_are_now() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.mcap");
    let fs = frames(6, 8, 4);
    write(
        &path,
        &fs.iter().cloned().map(Item::Frame).collect::<Vec<_>>(),
        None,
    );
    let before = monotonic_now_ns();
    let mut s = open(&path, &fast());
    let got = drain(&mut s);
    let after = monotonic_now_ns();
    assert!(
        (before..=after).contains(&got[0].0.capture_ns),
        "first is now"
    );
    for k in 1..fs.len() {
        assert_eq!(
            got[k].0.capture_ns - got[0].0.capture_ns,
            fs[k].header.capture_ns() - fs[0].header.capture_ns(),
            "frame {k}"
        );
    }

    let mut s = open(
        &path,
        &ReplayOptions {
            stamps: Stamps::Replay,
            ..fast()
        },
    );
    let mut last = 0;
    for f in &fs {
        let (mut l, mut r) = (vec![0u8; 32], vec![0u8; 32]);
        let t0 = monotonic_now_ns();
        let info = s.next_into(&mut l, &mut r).unwrap().unwrap();
        let t1 = monotonic_now_ns();
        assert!((t0..=t1).contains(&info.capture_ns) && info.capture_ns >= last);
        assert_eq!(
            info.sequence,
            f.header.sequence(),
            "the frame keeps its seq"
        );
        last = info.capture_ns;
    }
}

#[test]
fn a_rate_scales_the_recorded_intervals() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.mcap");
    let mut fs = frames(3, 8, 4);
    let t0 = fs[0].header.capture_ns();
    fs[1].header.trace.stamps_ns[0] = t0 + 20 * MS;
    fs[2].header.trace.stamps_ns[0] = t0 + 50 * MS;
    write(
        &path,
        &fs.iter().cloned().map(Item::Frame).collect::<Vec<_>>(),
        None,
    );
    for rate in [1.0, 2.0, 0.5] {
        let mut s = open(
            &path,
            &ReplayOptions {
                rate: Rate::Factor(rate),
                ..ReplayOptions::default()
            },
        );
        assert_eq!(s.next_due_ns(), Some(0), "the first frame is due at once");
        let (mut l, mut r) = (vec![0u8; 32], vec![0u8; 32]);
        // Recorded stamps: the first frame's stamp is the replay's start.
        let start = s.next_into(&mut l, &mut r).unwrap().unwrap().capture_ns;
        for (k, dt_ms) in [(1usize, 20.0), (2, 50.0)] {
            let due = s.next_due_ns().unwrap();
            assert_eq!(
                due,
                start + (dt_ms * MS as f64 / rate).round() as u64,
                "rate {rate} frame {k}"
            );
            let info = s.next_into(&mut l, &mut r).unwrap().unwrap();
            assert!(monotonic_now_ns() >= due, "not sent before it was due");
            assert_eq!(info.capture_ns - start, fs[k].header.capture_ns() - t0);
        }
    }
}

#[test]
fn max_rate_waits_for_the_blob_pair_or_the_stall_timeout() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.mcap");
    let fs = frames(3, 8, 4);
    write(
        &path,
        &fs.iter().cloned().map(Item::Frame).collect::<Vec<_>>(),
        None,
    );
    let stall = Duration::from_millis(30);
    let mut s = open(
        &path,
        &ReplayOptions {
            rate: Rate::Max,
            stall,
            stamps: Stamps::Replay,
            ..ReplayOptions::default()
        },
    );
    let (mut l, mut r) = (vec![0u8; 32], vec![0u8; 32]);
    let first = s.next_into(&mut l, &mut r).unwrap().unwrap();
    assert_eq!(
        s.next_due_ns(),
        Some(first.capture_ns + stall.as_nanos() as u64),
        "waits for segment"
    );
    assert!(
        !s.progress(FrameConsumer::Segment, first.sequence + 1),
        "not the frame awaited"
    );
    assert!(s.progress(FrameConsumer::Segment, first.sequence));
    assert_eq!(s.next_due_ns(), Some(0), "answered: due now");
    let second = s.next_into(&mut l, &mut r).unwrap().unwrap();
    assert_eq!(s.stalls(), 0);
    // No answer: the third goes after the stall timeout, counted.
    let third = s.next_into(&mut l, &mut r).unwrap().unwrap();
    assert!(third.capture_ns >= second.capture_ns + stall.as_nanos() as u64);
    assert_eq!((s.stalls(), third.sequence), (1, 3));
    assert!(
        !s.progress(FrameConsumer::Segment, 3),
        "nothing left to send"
    );
    assert_eq!(s.next_into(&mut l, &mut r).unwrap(), None);
}

#[test]
fn bad_recordings_are_named_by_file_topic_and_message() {
    let dir = tempfile::tempdir().unwrap();
    let fs = frames(3, 8, 4);
    let case = |name: &str, items: &[Item]| -> ReplayError {
        let path = dir.path().join(name);
        write(&path, items, Some(Compression::Lz4));
        ReplaySource::open(&path, &fast()).unwrap_err()
    };

    let mut bigger = frame(3, fs[2].header.capture_ns(), 10, 4);
    bigger.header.trace.frame_seq = 3;
    let err = case(
        "size.mcap",
        &[Item::Frame(fs[0].clone()), stats(), Item::Frame(bigger)],
    );
    assert!(
        matches!(
            &err,
            ReplayError::SizeChanged { frame_seq: 3, index: 6, size: (10, 4, 10), first_size: (8, 4, 8), file, .. }
                if file.ends_with("size.mcap")
        ),
        "{err}"
    );
    assert!(err.to_string().contains("size.mcap: frame 3"), "{err}");

    let err = case(
        "garbage.mcap",
        &[
            Item::Frame(fs[0].clone()),
            Item::Raw(topics::LEFT_IMAGE, vec![0x0A, 0xFF, 0x01]),
        ],
    );
    assert!(
        matches!(&err, ReplayError::BadMessage { topic, index: 3, .. } if *topic == topics::LEFT_IMAGE.name),
        "{err}"
    );
    assert!(
        err.to_string().contains("/camera/left/image message 3"),
        "{err}"
    );

    let err = case(
        "json.mcap",
        &[
            Item::Left(fs[0].clone()),
            Item::Raw(
                topics::RIGHT_IMAGE,
                raw_image(&fs[0], &fs[0].right, "right"),
            ),
            Item::Raw(topics::STEREO_FRAME, b"{\"trace\":".to_vec()),
        ],
    );
    assert!(
        matches!(&err, ReplayError::BadMessage { topic, index: 2, message, .. }
            if *topic == topics::STEREO_FRAME.name && message.starts_with("JSON")),
        "{err}"
    );

    let mut short = fs[0].clone();
    short.right.pop();
    let err = case("short.mcap", &[Item::Frame(short)]);
    assert!(
        matches!(&err, ReplayError::BadMessage { topic, index: 1, .. } if *topic == topics::RIGHT_IMAGE.name),
        "{err}"
    );
    assert!(err.to_string().contains("31 bytes"), "{err}");

    let err = case("empty.mcap", &[stats()]);
    assert!(
        matches!(&err, ReplayError::MissingTopic { topic, .. } if *topic == topics::STEREO_FRAME.name),
        "{err}"
    );
    let err = case("headers.mcap", &[Item::HeaderOnly(fs[0].clone())]);
    assert!(
        matches!(&err, ReplayError::MissingTopic { topic, .. } if *topic == topics::LEFT_IMAGE.name),
        "{err}"
    );

    let missing: PathBuf = dir.path().join("nope.mcap");
    let err = ReplaySource::open(&missing, &fast()).unwrap_err();
    assert!(matches!(err, ReplayError::Open { .. }), "{err}");

    // A file cut short mid-way is damaged, named.
    let path = dir.path().join("cut.mcap");
    write(
        &path,
        &fs.iter().cloned().map(Item::Frame).collect::<Vec<_>>(),
        None,
    );
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let err = ReplaySource::open(&path, &fast()).unwrap_err();
    assert!(
        matches!(&err, ReplayError::Damaged { file, .. } if file.ends_with("cut.mcap")),
        "{err}"
    );
}

#[test]
fn the_raw_image_reader_agrees_with_prost() {
    let f = frame(1, 5, 7, 3);
    let bytes = raw_image(&f, &f.left, "left_camera");
    let decoded = RawImage::decode(bytes.as_slice()).unwrap();
    let fields = scan_raw_image(&bytes).unwrap();
    assert_eq!(
        (fields.width, fields.height, fields.step),
        (decoded.width, decoded.height, decoded.step)
    );
    assert_eq!(fields.encoding, decoded.encoding.as_bytes());
    assert_eq!(&bytes[fields.data.clone()], &decoded.data[..]);
    assert!(scan_raw_image(&bytes[..bytes.len() - 1]).is_err());
}

#[test]
fn options_parse_and_are_checked() {
    assert_eq!("max".parse::<Rate>(), Ok(Rate::Max));
    assert_eq!("0.5".parse::<Rate>(), Ok(Rate::Factor(0.5)));
    for bad in ["0", "-1", "inf", "NaN", "fast"] {
        assert!(bad.parse::<Rate>().is_err(), "{bad}");
    }
    assert_eq!("processed".parse(), Ok(FrameSelection::Processed));
    assert_eq!("replay".parse(), Ok(Stamps::Replay));
    assert!("now".parse::<Stamps>().is_err());
    assert_eq!(Rate::Max.to_string(), "max");
    let bad = ReplayOptions {
        stall: Duration::ZERO,
        ..ReplayOptions::default()
    };
    assert!(matches!(
        bad.validate(),
        Err(ReplayError::Option {
            key: "stall-ms",
            ..
        })
    ));
}

/// The recorded estimate of a frame without its trace (whose stamps move with the run), as the
/// bytes that compare floats by their bits.
fn estimate_bytes(mut e: json::TargetEstimateJson) -> Vec<u8> {
    e.trace = json::TraceJson::default();
    json::to_bytes(&e)
}

#[test]
fn replaying_the_processed_frames_reproduces_the_recorded_estimates() {
    use crate::sim_source::{BrightObject, Scene, SimOptions, SimRenderer};
    use momac_segment::StereoSegmenter;
    use momac_triangulate::Triangulate;
    use momac_types::config::{ControllerConfig, SegmentConfig};
    use momac_types::geometry::StereoRig;
    use momac_types::msg::{Predictor, Stage};
    use nalgebra::Point3;

    let rig = StereoRig::thesis();
    let mut controller = ControllerConfig::default();
    controller.prediction = controller.prediction.with_method(Predictor::Kalman);
    let segment = SegmentConfig::default();
    let renderer = SimRenderer::new(&rig, &SimOptions::default()).unwrap();
    let geometry = renderer.geometry();
    let n = geometry.image_len();
    let skipped = [3u64, 8];

    // The live run: segment skips frames 3 and 8; the recorder gets each frame's blobs and
    // estimate after the next frame's images.
    let mut live_segment = StereoSegmenter::new(&segment, 640, 480, 640).unwrap();
    let mut live_triangulate =
        Triangulate::new(rig.clone(), &controller, ArmMount::THESIS_ASSUMED).unwrap();
    let mut items = Vec::new();
    let mut late = Vec::new();
    let mut recorded_estimates = BTreeMap::new();
    let mut t = 7_777_000_000_123u64;
    for seq in 1..=12u64 {
        t += 33 * MS + seq * 97_003;
        let k = seq as f64;
        let led = Point3::new(-80.0 + 11.0 * k, 25.0 - 4.0 * k, 850.0 + 15.0 * k);
        let scene = Scene::with_target(BrightObject::sphere(led, 10.0));
        let (mut left, mut right) = (vec![0u8; n], vec![0u8; n]);
        renderer.render(&scene, seq, &mut left, &mut right).unwrap();
        let f = TestFrame {
            header: StereoFrameHeader::mono8(seq, t, 640, 480),
            left,
            right,
        };
        items.push(Item::Frame(f.clone()));
        items.append(&mut late);
        if skipped.contains(&seq) {
            continue;
        }
        let payload = [f.left, f.right].concat();
        let mut pair = live_segment.step(&f.header, &payload).unwrap();
        pair.trace.stamp(Stage::Segment, t + 3 * MS);
        let mut e = live_triangulate.step(&pair);
        e.trace.stamp(Stage::Triangulate, t + 4 * MS);
        assert!(
            e.is_valid() && e.has(momac_types::msg::estimate::flags::VELOCITY_VALID) == (seq > 1)
        );
        let e = json::TargetEstimateJson::from(&e);
        late.push(Item::Raw(
            topics::BLOBS,
            json::to_bytes(&BlobPairJson::from(&pair)),
        ));
        late.push(Item::Raw(topics::ESTIMATE, json::to_bytes(&e)));
        recorded_estimates.insert(seq, e);
    }
    items.append(&mut late);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    write(&path, &items, Some(Compression::Lz4));

    // The replay run, as capture → segment → triangulate, paced by segment's answers.
    let replay = |frames: FrameSelection| {
        let mut source = open(
            &path,
            &ReplayOptions {
                rate: Rate::Max,
                frames,
                stamps: Stamps::Recorded,
                ..ReplayOptions::default()
            },
        );
        let mut segmenter = StereoSegmenter::new(&segment, 640, 480, 640).unwrap();
        let mut triangulate =
            Triangulate::new(rig.clone(), &controller, ArmMount::THESIS_ASSUMED).unwrap();
        let mut payload = vec![0u8; geometry.payload_len()];
        let mut out = BTreeMap::new();
        while let Some(info) = source.next_into_payload(&mut payload).unwrap() {
            let header = info.header(&source.geometry(), source.kind());
            let pair = segmenter.step(&header, &payload).unwrap();
            assert!(source.progress(FrameConsumer::Segment, info.sequence) != source.is_finished());
            let e = json::TargetEstimateJson::from(&triangulate.step(&pair));
            out.insert(info.sequence, e);
        }
        assert_eq!(source.stalls(), 0);
        out
    };

    let replayed = replay(FrameSelection::Processed);
    assert_eq!(
        replayed.keys().collect::<Vec<_>>(),
        recorded_estimates.keys().collect::<Vec<_>>()
    );
    let first = |m: &BTreeMap<u64, json::TargetEstimateJson>| m[&1].trace.stamps.capture_ns;
    for (seq, recorded) in &recorded_estimates {
        let r = &replayed[seq];
        assert_eq!(
            estimate_bytes(r.clone()),
            estimate_bytes(recorded.clone()),
            "frame {seq}: bit for bit"
        );
        assert_eq!(
            r.trace.stamps.capture_ns - first(&replayed),
            recorded.trace.stamps.capture_ns - first(&recorded_estimates),
            "frame {seq}: the recorded capture intervals"
        );
    }

    // Every frame, skipped ones included: the filter sees other measurements after frame 3.
    let all = replay(FrameSelection::All);
    assert_eq!(all.len(), 12);
    assert_eq!(
        estimate_bytes(all[&2].clone()),
        estimate_bytes(recorded_estimates[&2].clone())
    );
    assert_ne!(
        estimate_bytes(all[&4].clone()),
        estimate_bytes(recorded_estimates[&4].clone())
    );
}

fn span(start_s: f64, end_s: Option<f64>, looped: bool) -> ReplayOptions {
    ReplayOptions {
        start_s,
        end_s,
        looped,
        ..fast()
    }
}

#[test]
fn start_and_end_keep_the_frames_captured_between_them() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.mcap");
    let fs = frames(9, 8, 4);
    write(
        &path,
        &fs.iter().cloned().map(Item::Frame).collect::<Vec<_>>(),
        None,
    );
    let t0 = fs[0].header.capture_ns();
    let offset_s = |k: usize| (fs[k].header.capture_ns() - t0) as f64 * 1e-9;
    // From just after frame 3's instant to exactly frame 7's (inclusive).
    let (start_s, end_s) = (offset_s(2) + 1e-6, offset_s(6));
    let mut s = open(&path, &span(start_s, Some(end_s), false));
    let got: Vec<u64> = drain(&mut s).iter().map(|(i, ..)| i.sequence).collect();
    assert_eq!(got, vec![4, 5, 6, 7], "by capture instants, both ends kept");
    // Only a start: to the last frame; a frame exactly at the start is kept.
    let mut s = open(&path, &span(offset_s(7), None, false));
    let got: Vec<u64> = drain(&mut s).iter().map(|(i, ..)| i.sequence).collect();
    assert_eq!(got, vec![8, 9]);
    // The first replayed frame is stamped now (recorded stamps): the span moves nothing else.
    let mut s = open(&path, &span(offset_s(4), Some(offset_s(5)), false));
    let out = drain(&mut s);
    assert_eq!(out[0].1, fs[4].left, "the pixels of frame 5");
    assert_eq!(
        out[1].0.capture_ns - out[0].0.capture_ns,
        fs[5].header.capture_ns() - fs[4].header.capture_ns()
    );
}

#[test]
fn a_loop_repeats_with_increasing_sequence_numbers_and_stamps() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.mcap");
    let fs = frames(5, 8, 4);
    write(
        &path,
        &fs.iter().cloned().map(Item::Frame).collect::<Vec<_>>(),
        None,
    );
    let t0 = fs[0].header.capture_ns();
    let offset_s = |k: usize| (fs[k].header.capture_ns() - t0) as f64 * 1e-9;
    for stamps in [Stamps::Recorded, Stamps::Replay] {
        // Frames 2..=4, looped.
        let mut s = open(
            &path,
            &ReplayOptions {
                stamps,
                ..span(offset_s(1), Some(offset_s(3)), true)
            },
        );
        let n = s.geometry().image_len();
        let mut out = Vec::new();
        for _ in 0..10 {
            let (mut l, mut r) = (vec![0u8; n], vec![0u8; n]);
            let info = s
                .next_into(&mut l, &mut r)
                .unwrap()
                .expect("a loop never ends");
            out.push((info, l));
        }
        assert!(!s.is_finished());
        assert_eq!((s.frames_sent(), s.passes()), (10, 3));
        let seqs: Vec<u64> = out.iter().map(|(i, _)| i.sequence).collect();
        assert_eq!(
            seqs,
            vec![2, 3, 4, 5, 6, 7, 8, 9, 10, 11],
            "each pass goes on where the last ended"
        );
        for (k, w) in out.windows(2).enumerate() {
            assert!(
                w[1].0.capture_ns > w[0].0.capture_ns,
                "{stamps:?}: time goes back at frame {k}"
            );
        }
        for (k, (_, left)) in out.iter().enumerate() {
            assert_eq!(
                left,
                &fs[1 + k % 3].left,
                "frame {k} is recorded frame {}",
                2 + k % 3
            );
        }
        if stamps == Stamps::Recorded {
            // One pass later is the pass's span plus one mean frame interval later.
            let span_ns = fs[3].header.capture_ns() - fs[1].header.capture_ns();
            assert_eq!(
                out[3].0.capture_ns - out[0].0.capture_ns,
                span_ns + span_ns / 2
            );
            assert_eq!(
                out[4].0.capture_ns - out[3].0.capture_ns,
                fs[2].header.capture_ns() - fs[1].header.capture_ns(),
                "within a pass, the recorded differences"
            );
        }
    }
}

#[test]
fn bad_starts_and_ends_are_named_with_the_recordings_span() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.mcap");
    let fs = frames(4, 8, 4);
    write(
        &path,
        &fs.iter().cloned().map(Item::Frame).collect::<Vec<_>>(),
        None,
    );
    let span_s = (fs[3].header.capture_ns() - fs[0].header.capture_ns()) as f64 * 1e-9;
    let err = |o: ReplayOptions| ReplaySource::open(&path, &o).unwrap_err();
    let key = |e: &ReplayError| match e {
        ReplayError::Option { key, .. } => *key,
        other => panic!("{other}"),
    };
    for (o, want) in [
        (span(-1.0, None, false), "start"),
        (span(f64::NAN, None, false), "start"),
        (span(0.0, Some(f64::INFINITY), false), "end"),
        (span(0.0, Some(-0.5), false), "end"),
        (span(0.002, Some(0.002), false), "end"),
        (span(0.003, Some(0.001), false), "end"),
    ] {
        let e = err(o);
        assert_eq!(key(&e), want, "{e}");
        assert!(
            e.to_string().starts_with(&format!("replay: --{want}: ")),
            "{e}"
        );
    }
    let e = err(span(span_s + 0.5, None, false));
    assert_eq!(key(&e), "start");
    let text = e.to_string();
    assert!(
        text.contains("beyond the recording's span")
            && text.contains(&format!("{span_s:.3} s"))
            && text.contains("r.mcap"),
        "{text}"
    );
    // Between two frames: nothing to replay, said with the span.
    let gap_s = (fs[1].header.capture_ns() - fs[0].header.capture_ns()) as f64 * 1e-9;
    let e = err(span(gap_s * 0.25, Some(gap_s * 0.75), false));
    assert!(
        matches!(&e, ReplayError::NoFrames { why, .. } if why.contains("--start")),
        "{e}"
    );
    let e = err(span(span_s, None, true));
    assert_eq!(key(&e), "loop", "one frame cannot be looped: {e}");
}
