//! The check on synthetic recordings: a bright disc moving in front of the thesis rig, its
//! blobs and estimates recorded by running the real stages on the frames the way the live
//! processes do (segment skipping some frames), written in the recorder's layout.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions, Writer};
use momac_recording_schema::foxglove_msgs::{self, Side};
use momac_recording_schema::json::{self, BlobPairJson, StereoFrameJson, TargetEstimateJson};
use momac_recording_schema::topics::{self, Topic};
use momac_types::config::{
    BlobSelection, Config, ControllerConfig, RobotConfig, SegmentConfig, TimingConfig,
};
use momac_types::geometry::StereoRig;
use momac_types::msg::{Predictor, Stage, StereoFrameHeader};

use super::*;

const MS: u64 = 1_000_000;
const W: u32 = 640;
const H: u32 = 480;
const FRAMES: u64 = 14;
/// Frames segment "skipped" live (a newer frame arrived first).
const SKIPPED: [u64; 2] = [4, 9];

fn config() -> Config {
    let mut controller = ControllerConfig {
        segment: SegmentConfig::default().with_selection(BlobSelection::Tracking),
        ..ControllerConfig::default()
    };
    controller.prediction = controller.prediction.with_method(Predictor::Kalman);
    Config {
        robot: RobotConfig::default(),
        rig: StereoRig::thesis(),
        controller,
        timing: TimingConfig::default(),
    }
}

/// A dark image with a bright disc of radius 5 px centred at (`u`, `v`).
fn disc(u: f64, v: f64) -> Vec<u8> {
    let mut img = vec![20u8; (W * H) as usize];
    for row in 0..H as usize {
        for col in 0..W as usize {
            let (du, dv) = (col as f64 - u, row as f64 - v);
            if du * du + dv * dv <= 25.0 {
                img[row * W as usize + col] = 250;
            }
        }
    }
    img
}

/// What a recording holds, message by message.
#[derive(Debug, Clone)]
enum Item {
    Image(Side, StereoFrameHeader, Vec<u8>),
    Header(StereoFrameHeader),
    Blobs(BlobPairJson),
    Estimate(TargetEstimateJson),
    Raw(Topic, Vec<u8>),
}

/// The live run: frames 1..=FRAMES, each segmented and triangulated unless skipped; a frame's
/// blobs and estimate are written after the next frame's images, as the recorder receives them.
fn live_run(config: &Config) -> Vec<Item> {
    let rig = &config.rig;
    let mut segmenter = None;
    let mut triangulate =
        Triangulate::new(rig.clone(), &config.controller, config.robot.mount()).unwrap();
    let mut items = Vec::new();
    let mut late = Vec::new();
    let mut t = 5_000_000_000u64;
    for seq in 1..=FRAMES {
        t += 33 * MS + seq * 211_003; // irregular intervals
        let k = seq as f64;
        // A nalgebra point, by inference (nalgebra is not a dependency of this crate).
        let p = [-60.0 + 9.0 * k, 20.0 - 3.0 * k, 900.0 + 10.0 * k].into();
        let l = rig.left.project(&p).unwrap();
        let r = rig.right.project(&rig.to_right(&p)).unwrap();
        let (left, right) = (disc(l.u, l.v), disc(r.u, r.v));
        let mut header = StereoFrameHeader::mono8(seq, t, W, H);
        header.trace.publish_seq = seq as u32;
        items.push(Item::Image(Side::Left, header, left.clone()));
        items.push(Item::Image(Side::Right, header, right.clone()));
        items.push(Item::Header(header));
        items.append(&mut late);
        items.push(Item::Raw(topics::STATS, br#"{"process":"x"}"#.to_vec()));
        if SKIPPED.contains(&seq) {
            continue;
        }
        let s = segmenter.get_or_insert_with(|| {
            StereoSegmenter::configured(&config.controller.segment, &header).unwrap()
        });
        let payload = [left, right].concat();
        let mut pair = s.step(&header, &payload).unwrap();
        assert!(pair.left.is_seen() && pair.right.is_seen(), "frame {seq}");
        pair.trace.stamp(Stage::Segment, t + 4 * MS);
        let mut estimate = triangulate.step(&pair);
        estimate.trace.stamp(Stage::Triangulate, t + 5 * MS);
        assert!(estimate.is_valid(), "frame {seq}");
        late.push(Item::Blobs(BlobPairJson::from(&pair)));
        late.push(Item::Estimate(TargetEstimateJson::from(&estimate)));
    }
    items.append(&mut late);
    items
}

fn write(path: &Path, items: &[Item]) {
    let file = BufWriter::new(File::create(path).unwrap());
    let mut writer: Writer<_> = WriteOptions::new()
        .compression(Some(Compression::Lz4))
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
    for (n, item) in items.iter().enumerate() {
        let (topic, data) = match item {
            Item::Image(side, h, px) => (
                if *side == Side::Left {
                    topics::LEFT_IMAGE
                } else {
                    topics::RIGHT_IMAGE
                },
                foxglove_msgs::encode(&foxglove_msgs::raw_image(
                    h,
                    *side,
                    px,
                    1_700_000_000 * 1_000_000_000,
                )),
            ),
            Item::Header(h) => (
                topics::STEREO_FRAME,
                json::to_bytes(&StereoFrameJson::from(h)),
            ),
            Item::Blobs(b) => (topics::BLOBS, json::to_bytes(b)),
            Item::Estimate(e) => (topics::ESTIMATE, json::to_bytes(e)),
            Item::Raw(t, bytes) => (*t, bytes.clone()),
        };
        let header = MessageHeader {
            channel_id: channels[topic.name],
            sequence: n as u32,
            log_time: n as u64,
            publish_time: n as u64,
        };
        writer.write_to_known_channel(&header, &data).unwrap();
    }
    writer.finish().unwrap();
}

fn check_items(items: &[Item], config: &Config) -> CheckReport {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    write(&path, items);
    check(
        &path,
        &CheckOptions {
            config: config.clone(),
        },
    )
    .unwrap()
}

fn processed() -> u64 {
    FRAMES - SKIPPED.len() as u64
}

fn next_up(v: f64) -> f64 {
    f64::from_bits(v.to_bits() + 1)
}

#[test]
fn the_recorded_run_is_reproduced_bit_for_bit() {
    let config = config();
    let report = check_items(&live_run(&config), &config);
    assert!(report.is_identical(), "{report}");
    assert_eq!(report.recorded_frames, FRAMES);
    assert_eq!(report.frames, processed());
    assert_eq!(
        (report.compared, report.identical),
        (processed(), processed())
    );
    assert_eq!(
        (report.blobs_compared, report.blobs_identical),
        (processed(), processed())
    );
    assert_eq!((report.missing, report.frames_without_images), (0, 0));
    assert_eq!(report.max_abs_diff_mm, 0.0);
    assert!(report.to_string().contains("IDENTICAL"), "{report}");
}

#[test]
fn one_ulp_in_one_recorded_estimate_is_found_at_that_frame() {
    let config = config();
    let mut items = live_run(&config);
    for item in &mut items {
        if let Item::Estimate(e) = item
            && e.trace.frame_seq == 6
        {
            e.point_arm_mm.y = next_up(e.point_arm_mm.y);
        }
    }
    let report = check_items(&items, &config);
    assert!(!report.is_identical());
    assert_eq!(
        (report.compared, report.identical),
        (processed(), processed() - 1)
    );
    assert_eq!(report.blobs_identical, processed());
    assert_eq!(report.differing_total, 1);
    let d = &report.differing[0];
    assert_eq!((d.frame_seq, d.topic), (6, topics::ESTIMATE.name));
    assert_eq!(d.fields.len(), 1, "{:?}", d.fields);
    assert_eq!(d.fields[0].field, "point_arm_mm.y");
    assert!(report.max_abs_diff_mm > 0.0 && report.max_abs_diff_mm < 1e-9);
    let text = report.to_string();
    assert!(
        text.contains("DIFFERENT")
            && text.contains("frame 6 /vision/estimate")
            && text.contains("point_arm_mm.y"),
        "{text}"
    );
}

#[test]
fn blobs_are_recomputed_and_compared_not_trusted() {
    let config = config();
    let mut items = live_run(&config);
    for item in &mut items {
        if let Item::Blobs(b) = item
            && b.trace.frame_seq == 3
        {
            b.right.m00 += 1.0;
        }
    }
    let report = check_items(&items, &config);
    assert_eq!(report.blobs_identical, processed() - 1);
    assert_eq!(
        report.identical,
        processed(),
        "triangulate had the recomputed blobs"
    );
    assert_eq!(report.differing.len(), 1);
    assert_eq!(
        (report.differing[0].frame_seq, report.differing[0].topic),
        (3, topics::BLOBS.name)
    );
    assert_eq!(report.differing[0].fields[0].field, "right.m00");
}

#[test]
fn another_configuration_gives_other_estimates() {
    let config = config();
    let items = live_run(&config);
    let mut other = config.clone();
    other.controller.prediction = other
        .controller
        .prediction
        .with_method(Predictor::AlphaBeta);
    let report = check_items(&items, &other);
    assert!(!report.is_identical());
    assert_eq!(
        report.blobs_identical,
        processed(),
        "segment's settings are the same"
    );
    assert_eq!(report.identical, 0, "every estimate names its predictor");
    assert!(
        report.differing[0]
            .fields
            .iter()
            .any(|f| f.field == "predictor"),
        "{report}"
    );
}

#[test]
fn missing_estimates_and_images_are_counted() {
    let config = config();
    let mut items = live_run(&config);
    // The recorder missed the estimate of frame 8 and both images of frame 5.
    items.retain(|i| match i {
        Item::Estimate(e) => e.trace.frame_seq != 8,
        Item::Image(_, h, _) => h.sequence() != 5,
        _ => true,
    });
    let report = check_items(&items, &config);
    assert_eq!(report.missing, 1);
    assert_eq!(report.frames_without_images, 1);
    assert_eq!(report.recorded_frames, FRAMES - 1);
    assert_eq!(report.frames, processed() - 1);
    // Frame 5's recorded blobs went to triangulate: the filter saw the live sequence.
    assert_eq!(
        (report.compared, report.identical),
        (processed() - 1, processed() - 1)
    );
    assert!(
        !report.is_identical(),
        "a missing estimate is not a reproduction"
    );
}

#[test]
fn unusable_recordings_are_errors_naming_the_message() {
    let config = config();
    let dir = tempfile::tempdir().unwrap();
    let opts = CheckOptions {
        config: config.clone(),
    };

    let mut items = live_run(&config);
    let at = items
        .iter()
        .position(|i| matches!(i, Item::Estimate(_)))
        .unwrap();
    items[at] = Item::Raw(topics::ESTIMATE, b"{\"trace\":1}".to_vec());
    let path = dir.path().join("json.mcap");
    write(&path, &items);
    let err = check(&path, &opts).unwrap_err();
    assert!(
        matches!(&err, CheckError::BadMessage { topic, index, .. } if *topic == topics::ESTIMATE.name && *index == at as u64),
        "{err}"
    );
    assert!(err.to_string().contains("json.mcap"), "{err}");

    let path = dir.path().join("no-blobs.mcap");
    let items: Vec<_> = live_run(&config)
        .into_iter()
        .filter(|i| !matches!(i, Item::Blobs(_)))
        .collect();
    write(&path, &items);
    let err = check(&path, &opts).unwrap_err();
    assert!(matches!(err, CheckError::Nothing { .. }), "{err}");

    let err = check(&dir.path().join("nope"), &opts).unwrap_err();
    assert!(matches!(err, CheckError::Recording(_)), "{err}");
}
