//! The message types cross a real iceoryx2 shared-memory service intact: a stereo frame as user
//! header + pixel slice written in place into the loaned sample, and a state message.

use iceoryx2::prelude::*;
use momac_types::msg::{self, ChannelQos, Stage, StereoFrameHeader, TargetEstimate};

/// An iceoryx2 domain of its own: a prefix and root path no other test (or running pipeline)
/// uses, removed on drop — including the persistent per-prefix node-counter segment iceoryx2
/// leaves in `/dev/shm` by design (`<prefix>node.<version>.global_mgmt`).
struct Domain {
    config: Config,
    prefix: String,
    root: std::path::PathBuf,
}

impl Domain {
    fn new(tag: &str) -> Self {
        let prefix = format!("momac_{tag}_{}_", std::process::id());
        let root = std::env::temp_dir().join(format!("momac-test-{tag}-{}/", std::process::id()));
        std::fs::create_dir_all(&root).unwrap();
        let mut config = Config::default();
        config.global.prefix = FileName::new(prefix.as_bytes()).expect("valid prefix");
        config
            .global
            .set_root_path(&Path::new(root.to_str().unwrap().as_bytes()).unwrap());
        Self {
            config,
            prefix,
            root,
        }
    }

    fn node(&self) -> Node<ipc::Service> {
        NodeBuilder::new()
            .config(&self.config)
            .create::<ipc::Service>()
            .unwrap()
    }
}

impl Drop for Domain {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.root).ok();
        if let Ok(entries) = std::fs::read_dir("/dev/shm") {
            for e in entries.flatten() {
                if e.file_name().to_string_lossy().starts_with(&self.prefix) {
                    std::fs::remove_file(e.path()).ok();
                }
            }
        }
    }
}

fn apply_qos<P: std::fmt::Debug + IceoryxSend + ?Sized, H: std::fmt::Debug + ZeroCopySend>(
    b: iceoryx2::service::builder::publish_subscribe::Builder<P, H, ipc::Service>,
    q: &ChannelQos,
) -> iceoryx2::service::builder::publish_subscribe::Builder<P, H, ipc::Service> {
    b.history_size(q.history_size)
        .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(q.subscriber_max_borrowed_samples)
        .max_subscribers(q.max_subscribers)
        .max_publishers(q.max_publishers)
        .enable_safe_overflow(q.enable_safe_overflow)
}

#[test]
fn stereo_frame_travels_as_header_and_in_place_pixels() {
    let domain = Domain::new("frame");
    let node = domain.node();
    let ch = msg::frame::CHANNEL;
    let service = apply_qos(
        node.service_builder(&ch.service.try_into().unwrap())
            .publish_subscribe::<[u8]>()
            .user_header::<StereoFrameHeader>(),
        &ch.qos,
    )
    .open_or_create()
    .unwrap();
    let header = StereoFrameHeader::mono8(42, 123_456_789, 640, 480);
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(header.payload_len())
        .max_loaned_samples(ch.qos.publisher_max_loaned_samples)
        .create()
        .unwrap();
    let subscriber = service.subscriber_builder().create().unwrap();

    let mut sample = publisher.loan_slice_uninit(header.payload_len()).unwrap();
    *sample.user_header_mut() = header;
    // Pixels are written straight into shared memory: left image ramps by column, right by row.
    let sample = sample.write_from_fn(|i| {
        let (img, px) = (i / header.image_len(), i % header.image_len());
        if img == 0 {
            (px % 640) as u8
        } else {
            (px / 640) as u8
        }
    });
    sample.send().unwrap();

    let received = subscriber.receive().unwrap().expect("a frame");
    let h = received.user_header();
    assert_eq!(h.sequence(), 42);
    assert_eq!(h.trace.at(Stage::Capture), Some(123_456_789));
    let (left, right) = h.split(received.payload()).expect("payload matches header");
    assert_eq!(left[639], (639 % 256) as u8);
    assert_eq!(right[640 * 479], 479u32 as u8);
    drop(received);
    drop((publisher, subscriber, service, node));
}

#[test]
fn target_estimate_round_trips_bit_for_bit() {
    let domain = Domain::new("estimate");
    let node = domain.node();
    let ch = msg::estimate::CHANNEL;
    let service = apply_qos(
        node.service_builder(&ch.service.try_into().unwrap())
            .publish_subscribe::<TargetEstimate>(),
        &ch.qos,
    )
    .open_or_create()
    .unwrap();
    let publisher = service.publisher_builder().create().unwrap();
    let subscriber = service.subscriber_builder().create().unwrap();

    let mut estimate = TargetEstimate {
        flags: msg::estimate::flags::VALID,
        point_arm_mm: [512.5, -10.25, 3.0],
        ..TargetEstimate::default()
    };
    estimate.trace = momac_types::msg::Trace::for_frame(7, 1_000);
    estimate.trace.stamp(Stage::Segment, 2_000);
    estimate.trace.stamp(Stage::Triangulate, 3_000);
    publisher.send_copy(estimate).unwrap();
    let got = subscriber.receive().unwrap().expect("an estimate");
    assert_eq!(*got.payload(), estimate);
    assert_eq!(
        got.payload().trace.stage_latency_ns(Stage::Triangulate),
        Some(1_000)
    );
    drop(got);
    drop((publisher, subscriber, service, node));
}

#[test]
fn a_mismatched_type_cannot_open_the_channel() {
    // The stable type names are what iceoryx2 compares across processes.
    let domain = Domain::new("mismatch");
    let node = domain.node();
    let name: ServiceName = msg::command::CHANNEL.service.try_into().unwrap();
    let _svc = node
        .service_builder(&name)
        .publish_subscribe::<msg::ActuatorCommand>()
        .open_or_create()
        .unwrap();
    let wrong = node
        .service_builder(&name)
        .publish_subscribe::<msg::RobotTelemetry>()
        .open();
    assert!(wrong.is_err());
    drop((_svc, node));
}

#[test]
fn an_isolated_domain_leaves_nothing_in_dev_shm() {
    let domain = Domain::new("cleanup");
    let prefix = domain.prefix.clone();
    let node = domain.node();
    let service = node
        .service_builder(&msg::world::CHANNEL.service.try_into().unwrap())
        .publish_subscribe::<msg::WorldTruth>()
        .open_or_create()
        .unwrap();
    let publisher = service.publisher_builder().create().unwrap();
    publisher.send_copy(msg::WorldTruth::default()).unwrap();
    let in_shm = || {
        std::fs::read_dir("/dev/shm")
            .map(|d| {
                d.flatten()
                    .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                    .count()
            })
            .unwrap_or(0)
    };
    assert!(
        in_shm() > 0,
        "the service should live in /dev/shm while open"
    );
    drop((publisher, service, node, domain));
    assert_eq!(in_shm(), 0, "files of prefix {prefix} left in /dev/shm");
}
