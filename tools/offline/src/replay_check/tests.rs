//! The check on synthetic recordings: a bright disc moving in front of the thesis rig, its
//! blobs and estimates recorded by running the real stages on the frames the way the live
//! processes do (segment skipping some frames), written in the recorder's layout.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions, Writer};
use momac_recording_schema::foxglove_msgs::{self, Side};
use momac_recording_schema::json::{self, BlobPairJson, StereoFrameJson, TargetEstimateJson};
use momac_recording_schema::topics::{self, Topic};
use momac_types::config::{
    BlobSelection, Config, ConfigPaths, ControllerConfig, RobotConfig, SegmentConfig, TimingConfig,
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

/// A dark image with a bright disc of radius 5 px centred at (`u`, `v`): grey 250 within
/// 3 px of the centre, 220 beyond (a bloomed LED: a threshold between the two shrinks it).
fn disc(u: f64, v: f64) -> Vec<u8> {
    let mut img = vec![20u8; (W * H) as usize];
    for row in 0..H as usize {
        for col in 0..W as usize {
            let (du, dv) = (col as f64 - u, row as f64 - v);
            let r2 = du * du + dv * dv;
            if r2 <= 25.0 {
                img[row * W as usize + col] = if r2 <= 9.0 { 250 } else { 220 };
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
    live_run_tuned(config, "", &[])
}

/// An update made while running: accepted by its owner from this frame on (the first it had
/// not processed yet), `key = value`.
type Update = (u64, &'static str, &'static str);

/// [`live_run`] with `updates` applied as the owning processes apply them: each to its
/// owner's own copy of `controller_text`, between two steps, before the first frame (or blob
/// pair) at or after its frame; their accepted statuses are recorded.
fn live_run_tuned(config: &Config, controller_text: &str, updates: &[Update]) -> Vec<Item> {
    let rig = &config.rig;
    let mut segmenter: Option<StereoSegmenter> = None;
    let mut segment_config = config.controller.segment;
    let mut texts: HashMap<Owner, String> = [Owner::Segment, Owner::Triangulate]
        .into_iter()
        .map(|o| (o, controller_text.to_string()))
        .collect();
    let mut pending: Vec<Update> = updates.to_vec();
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
        // Segment and triangulate are stepped one after the other here, so both apply what
        // is due before this frame's step.
        for (from, key, value) in pending.iter().filter(|u| u.0 <= seq) {
            let owner = tunable(key).unwrap().owner;
            let text = texts.get_mut(&owner).unwrap();
            let (edited, c) = apply_update(config, text, key, value).unwrap();
            *text = edited;
            match owner {
                Owner::Segment => {
                    segment_config = c.segment;
                    if let Some(s) = segmenter.as_mut() {
                        s.retune(&c.segment);
                    }
                }
                _ => triangulate.retune(&c),
            }
            let status = ConfigStatusJson {
                owner: owner.process_name().into(),
                key: (*key).into(),
                value: (*value).into(),
                accepted: true,
                applied_from_frame_seq: *from,
                ..ConfigStatusJson::default()
            };
            items.push(Item::Raw(topics::CONFIG_STATUS, json::to_bytes(&status)));
        }
        pending.retain(|u| u.0 > seq);
        let s = segmenter
            .get_or_insert_with(|| StereoSegmenter::configured(&segment_config, &header).unwrap());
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
    write_with_metadata(path, items, &[]);
}

fn write_with_metadata(path: &Path, items: &[Item], metadata: &[(&str, BTreeMap<String, String>)]) {
    let file = BufWriter::new(File::create(path).unwrap());
    let mut writer: Writer<_> = WriteOptions::new()
        .compression(Some(Compression::Lz4))
        .create(file)
        .unwrap();
    for (name, m) in metadata {
        writer
            .write_metadata(&mcap::records::Metadata {
                name: (*name).to_owned(),
                metadata: m.clone(),
            })
            .unwrap();
    }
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
    check_with(
        items,
        &CheckOptions {
            config: config.clone(),
            controller_text: None,
        },
    )
    .unwrap()
}

fn check_with(items: &[Item], opts: &CheckOptions) -> Result<CheckReport, CheckError> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    write(&path, items);
    check(&path, opts)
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
fn a_check_below_the_recorders_flattening_floor_says_why_it_differs() {
    let config = config();
    let items = live_run(&config);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let floor = config.controller.segment.threshold();
    let images: BTreeMap<String, String> = [
        ("flatten_max_range_grey", "16".to_owned()),
        ("flatten_at_most_grey", floor.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    write_with_metadata(&path, &items, &[(topics::METADATA_IMAGES, images)]);
    let opts = |c: &Config| CheckOptions {
        config: c.clone(),
        controller_text: None,
    };
    // At the run's threshold: identical, nothing to say.
    let same = check(&path, &opts(&config)).unwrap();
    assert!(same.is_identical(), "{same}");
    assert_eq!(same.images_flattened_at_most_grey, Some(floor));
    assert_eq!(same.flattened_above_the_threshold(), None);
    assert!(!same.to_string().contains("note:"), "{same}");
    // Below the background (grey 20): everything differs, and the report says why it may.
    let mut low = config.clone();
    low.controller.segment = low.controller.segment.with_threshold(10).unwrap();
    let lower = check(&path, &opts(&low)).unwrap();
    assert!(!lower.is_identical());
    assert_eq!(lower.flattened_above_the_threshold(), Some(floor));
    assert!(
        lower
            .to_string()
            .contains(&format!("at or below grey {floor} as their mean")),
        "{lower}"
    );
    // A recording that does not say (exact, or older): nothing either.
    let exact = check_items(&items, &low);
    assert_eq!(exact.images_flattened_at_most_grey, None);
    assert!(!exact.to_string().contains("note:"), "{exact}");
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
        controller_text: None,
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

/// [`config`] as the run's files give it: the shipped files, controller.toml with the
/// tracking selection and the Kalman filter; and that controller.toml's text.
fn shipped_config() -> CheckOptions {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let mut opts = CheckOptions::load(&ConfigPaths::in_dir(dir)).unwrap();
    let mut text = opts.controller_text.take().unwrap();
    for (key, value) in [
        ("segment.selection", "\"tracking\""),
        ("prediction.method", "\"kalman\""),
    ] {
        let (edited, controller) = apply_update(&opts.config, &text, key, value).unwrap();
        text = edited;
        opts.config.controller = controller;
    }
    assert_eq!(opts.config.controller, config().controller);
    opts.controller_text = Some(text);
    opts
}

/// segment raised its threshold above the disc's ring after frame 6; triangulate switched
/// to alpha-beta after the pair of frame 8 (its next pair is frame 10: segment skipped 9).
const TUNED: [Update; 2] = [
    (7, "segment.threshold", "240"),
    (9, "prediction.method", "\"alpha_beta\""),
];

fn without(items: &[Item], key: &str) -> Vec<Item> {
    items
        .iter()
        .filter(|i| match i {
            Item::Raw(t, bytes) if t.name == topics::CONFIG_STATUS.name => {
                serde_json::from_slice::<ConfigStatusJson>(bytes)
                    .unwrap()
                    .key
                    != key
            }
            _ => true,
        })
        .cloned()
        .collect()
}

#[test]
fn a_run_tuned_while_running_is_checked_with_its_updates_where_they_were_applied() {
    let opts = shipped_config();
    let text = opts.controller_text.clone().unwrap();
    let items = live_run_tuned(&opts.config, &text, &TUNED);
    // The updates changed what was recorded: a smaller blob from frame 7, another filter
    // from frame 10.
    let area = |seq: u64| {
        items.iter().find_map(|i| match i {
            Item::Blobs(b) if b.trace.frame_seq == seq => Some(b.left.m00),
            _ => None,
        })
    };
    assert!(
        area(7).unwrap() < area(6).unwrap() / 2.0,
        "{:?} {:?}",
        area(6),
        area(7)
    );
    let predictors: Vec<(u64, String)> = items
        .iter()
        .filter_map(|i| match i {
            Item::Estimate(e) => Some((e.trace.frame_seq, format!("{:?}", e.predictor))),
            _ => None,
        })
        .collect();
    assert_ne!(predictors[6].1, predictors[7].1, "{predictors:?}");
    assert_eq!(predictors[7].0, 10);

    let report = check_with(&items, &opts).unwrap();
    assert!(report.is_identical(), "{report}");
    assert_eq!(report.compared, processed());
    let applied: Vec<_> = report
        .applied_updates
        .iter()
        .map(|u| (u.applied_from_frame_seq, u.key.as_str()))
        .collect();
    assert_eq!(
        applied,
        [(7, "segment.threshold"), (9, "prediction.method")]
    );
    assert!(
        report
            .to_string()
            .contains("tuned while running, applied as live: segment.threshold = 240 from frame 7"),
        "{report}"
    );

    // Without segment's status the check segments frame 7 on with the file's threshold.
    let report = check_with(&without(&items, "segment.threshold"), &opts).unwrap();
    assert!(!report.is_identical());
    let first = &report.differing[0];
    assert_eq!(
        (first.frame_seq, first.topic),
        (7, topics::BLOBS.name),
        "{report}"
    );
    assert!(
        first.fields.iter().any(|f| f.field == "left.m00"),
        "{report}"
    );
    // Without triangulate's, the estimates from frame 10 on name the other filter.
    let report = check_with(&without(&items, "prediction.method"), &opts).unwrap();
    assert_eq!(report.blobs_identical, processed(), "{report}");
    let first = &report.differing[0];
    assert_eq!(
        (first.frame_seq, first.topic),
        (10, topics::ESTIMATE.name),
        "{report}"
    );
    assert!(
        first.fields.iter().any(|f| f.field == "predictor"),
        "{report}"
    );
}

#[test]
fn updates_the_check_cannot_apply_are_errors() {
    let opts = shipped_config();
    let text = opts.controller_text.clone().unwrap();
    let items = live_run_tuned(&opts.config, &text, &TUNED);
    let no_text = CheckOptions {
        controller_text: None,
        ..opts.clone()
    };
    let err = check_with(&items, &no_text).unwrap_err();
    assert!(
        matches!(&err, CheckError::Tuning(m) if m.contains("accepted `segment.threshold = 240` while running")),
        "{err}"
    );
    // A recorded value this configuration refuses (above its max_area_px): another
    // controller.toml than the run's.
    let mut stricter = items.clone();
    stricter.push(Item::Raw(
        topics::CONFIG_STATUS,
        json::to_bytes(&ConfigStatusJson {
            owner: "segment".into(),
            key: "segment.min_area_px".into(),
            value: "90000".into(),
            accepted: true,
            applied_from_frame_seq: 12,
            ..ConfigStatusJson::default()
        }),
    ));
    let err = check_with(&stricter, &opts).unwrap_err();
    assert!(
        matches!(&err, CheckError::Tuning(m) if m.contains("`segment.min_area_px = 90000`, accepted by segment from frame 12, is refused")),
        "{err}"
    );
}
