//! Time per frame of threshold + moments (SPEC §4, thesis §2.4), and its throughput.
//!
//! The frame is what `segment` sees in operation: a dark, noisy background (grey 0–40, below
//! the default threshold 200) with one bright LED disc. The fused single pass
//! (`Segmenter::step`) is compared with the naive two-pass reference (`naive::segment`: build a
//! mask image, then sum the moments) at the cameras' 640×480 and at 1280×720. The worst case of
//! the fused pass — every pixel bright — is measured too, and so is the floor of any pass over
//! the frame: reading every byte once (a vectorised max reduction, `read_only_max`).
//!
//! Throughput is in bytes of image read per second (`Throughput::Bytes`): on a mostly dark frame
//! the fused pass should be limited by memory bandwidth, i.e. run about as fast as
//! `read_only_max`. (The frames here stay in cache between iterations, so "memory" is the cache
//! the frame is in.)
//!
//! `cargo bench -p momac-benches --bench segment -- --quick`

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use momac_segment::{Segmenter, naive};
use momac_types::config::SegmentConfig;

/// A `width × height` mono8 frame: xorshift noise in 0..=40 and an LED disc of `radius_px`
/// at grey 255, centred off the pixel grid.
fn led_frame(width: usize, height: usize, radius_px: f64) -> Vec<u8> {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let (cu, cv) = (0.61 * width as f64 + 0.37, 0.42 * height as f64 + 0.81);
    let mut image = Vec::with_capacity(width * height);
    for v in 0..height {
        for u in 0..width {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let inside = (u as f64 - cu).hypot(v as f64 - cv) <= radius_px;
            image.push(if inside { 255 } else { (state % 41) as u8 });
        }
    }
    image
}

fn bench_segment(c: &mut Criterion) {
    let config = SegmentConfig::default();
    let mut group = c.benchmark_group("segment");
    for (width, height, radius_px) in [(640u32, 480u32, 12.0), (1280, 720, 18.0)] {
        let (w, h) = (width as usize, height as usize);
        let size = format!("{width}x{height}");
        let frame = led_frame(w, h, radius_px);
        let mut segmenter = Segmenter::new(&config, width, height, width).expect("valid geometry");
        assert!(segmenter.step(&frame).expect("frame fits").is_seen());
        group.throughput(Throughput::Bytes(frame.len() as u64));

        group.bench_function(BenchmarkId::new("fused", &size), |b| {
            b.iter(|| segmenter.step(black_box(&frame)).expect("frame fits"))
        });
        group.bench_function(BenchmarkId::new("naive_two_pass", &size), |b| {
            b.iter(|| {
                naive::segment(
                    black_box(&frame),
                    w,
                    h,
                    w,
                    config.threshold,
                    config.min_area_px,
                )
            })
        });
        // The floor any pass over the frame pays: read every byte once (vectorised max).
        group.bench_function(BenchmarkId::new("read_only_max", &size), |b| {
            b.iter(|| black_box(&frame).iter().fold(0u8, |m, &p| m.max(p)))
        });
        if width == 640 {
            let bright = vec![255u8; frame.len()];
            group.bench_function(BenchmarkId::new("fused_all_bright", &size), |b| {
                b.iter(|| segmenter.step(black_box(&bright)).expect("frame fits"))
            });
        }
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    targets = bench_segment
}
criterion_main!(benches);
