//! What the live view pays per camera image it sends a viewer: the raw `foxglove.RawImage`
//! (a copy into protobuf), the box downscale, and the JPEG (`jpeg-encoder`, quality 75) at full,
//! half and quarter size — on a simulated `lab`-profile image (noise, vignetting, the LED, a
//! window and lamps), since JPEG's cost and size depend on content. Prints bytes per image
//! beside the times: the link's share.
//!
//! `cargo bench -p momac-benches --bench live_images`

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use momac_capture::sim_source::{SimOptions, SimRenderer, SimSource};
use momac_live::images::{Mono8, downscale_into, jpeg_into};
use momac_recording_schema::foxglove_msgs::{self, Side};
use momac_types::config::{Source, parse_camera_profiles};
use momac_types::geometry::{ArmMount, StereoRig};
use momac_types::msg::{StereoFrameHeader, WorldTruth};

const W: usize = 640;
const H: usize = 480;
const MS: u64 = 1_000_000;
const QUALITY: u8 = 75;

fn lab_image() -> Vec<u8> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml");
    let text = std::fs::read_to_string(&path).expect("config/sim.toml");
    let profiles =
        parse_camera_profiles(&Source::from_text(&path, text)).unwrap_or_else(|e| panic!("{e}"));
    let renderer = SimRenderer::new(&StereoRig::thesis(), &SimOptions::default())
        .unwrap()
        .reprofiled(profiles.get("lab").expect("the lab profile"));
    let mut sim = SimSource::from_renderer(
        renderer,
        ArmMount::THESIS_ASSUMED,
        Duration::from_millis(33),
    )
    .unwrap();
    let truth = |stamp_ns| WorldTruth {
        stamp_ns,
        target_world_mm: [1200.0, 60.0, 150.0],
        target_radius_mm: 10.0,
        ..WorldTruth::default()
    };
    let t0 = 10_000 * MS;
    sim.observe(&truth(t0));
    sim.observe(&truth(t0 + 5 * MS));
    let mut payload = vec![0u8; 2 * W * H];
    let (left, right) = payload.split_at_mut(W * H);
    sim.render_at(1, t0 + 5 * MS, left, right).unwrap();
    payload.truncate(W * H);
    payload
}

fn live_images(c: &mut Criterion) {
    let pixels = lab_image();
    let header = StereoFrameHeader::mono8(1, 0, W as u32, H as u32);
    let mut group = c.benchmark_group("live/image_640x480");
    group
        .sample_size(30)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    let raw = foxglove_msgs::encode(&foxglove_msgs::raw_image(&header, Side::Left, &pixels, 0));
    println!("live/image_640x480: raw RawImage {} bytes", raw.len());
    group.bench_function("raw", |b| {
        b.iter(|| {
            black_box(foxglove_msgs::encode(&foxglove_msgs::raw_image(
                &header,
                Side::Left,
                &pixels,
                0,
            )))
        })
    });
    let mut small = Mono8::default();
    let mut jpeg = Vec::new();
    for scale in [1u32, 2, 4] {
        downscale_into(&pixels, W as u32, H as u32, W as u32, scale, &mut small);
        jpeg_into(&small, QUALITY, &mut jpeg).unwrap();
        println!(
            "live/image_640x480: JPEG q{QUALITY} at 1/{scale}: {} bytes ({:.1} % of raw)",
            jpeg.len(),
            100.0 * jpeg.len() as f64 / raw.len() as f64
        );
        group.bench_function(BenchmarkId::new("downscale_jpeg", scale), |b| {
            b.iter(|| {
                downscale_into(&pixels, W as u32, H as u32, W as u32, scale, &mut small);
                jpeg_into(&small, QUALITY, &mut jpeg).unwrap();
                black_box(jpeg.len())
            })
        });
    }
    group.finish();
}

criterion_group!(benches, live_images);
criterion_main!(benches);
