//! The camera source driven from two video files and from two image sequences: frames written with OpenCV's `VideoWriter`/`imwrite`, each with a bright LED
//! blob where the test drew it, read back by `CameraSource`, stamped into a
//! `StereoFrameHeader` and segmented by `momac_segment::StereoSegmenter` as the `segment`
//! process would.
#![cfg(feature = "opencv")]

use std::path::{Path, PathBuf};

use momac_capture::camera::{CameraConfig, CameraSource, Device, Pacing};
use momac_capture::source::{SourceError, StereoSource};
use momac_segment::StereoSegmenter;
use momac_types::config::SegmentConfig;
use momac_types::msg::{Encoding, FrameSource};
use opencv::core::{Mat, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, videoio};

const WIDTH: u32 = 640;
const HEIGHT: u32 = 480;
const FRAMES: u32 = 12;
const LED_RADIUS_PX: i64 = 6;

/// A fresh directory for one test (tests run in parallel, with others' tests too).
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("momac-capture-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Where the LED is in frame `k` (from 0) of each camera: integer centres, so the disc is
/// symmetric and its centroid is exactly the centre.
fn led_centre(k: u32, right: bool) -> (i64, i64) {
    let k = k as i64;
    if right {
        (90 + 25 * k, 300 - 8 * k)
    } else {
        (130 + 25 * k, 296 - 8 * k)
    }
}

/// A dark, slightly textured image with a bright disc (the LED).
fn render(k: u32, right: bool) -> Vec<u8> {
    let (cu, cv) = led_centre(k, right);
    let mut image = vec![0u8; (WIDTH * HEIGHT) as usize];
    for v in 0..HEIGHT as i64 {
        for u in 0..WIDTH as i64 {
            let (du, dv) = (u - cu, v - cv);
            image[(v * WIDTH as i64 + u) as usize] =
                if du * du + dv * dv <= LED_RADIUS_PX * LED_RADIUS_PX {
                    250
                } else {
                    // Background texture well below the threshold: 20..=59.
                    (20 + (u * 7 + v * 13 + k as i64 * 3) % 40) as u8
                };
        }
    }
    image
}

fn as_bgr(grey: &[u8]) -> Mat {
    let grey = Mat::new_rows_cols_with_data::<u8>(HEIGHT as i32, WIDTH as i32, grey).unwrap();
    let mut bgr = Mat::default();
    opencv::imgproc::cvt_color_def(&grey, &mut bgr, opencv::imgproc::COLOR_GRAY2BGR).unwrap();
    bgr
}

/// Writes a lossless FFV1 video of `FRAMES` frames (`frames` of them, to make one shorter).
fn write_video(path: &Path, right: bool, frames: u32) {
    let fourcc = videoio::VideoWriter::fourcc('F', 'F', 'V', '1').unwrap();
    let mut writer = videoio::VideoWriter::new(
        path,
        fourcc,
        30.0,
        Size::new(WIDTH as i32, HEIGHT as i32),
        true,
    )
    .unwrap();
    assert!(
        writer.is_opened().unwrap(),
        "this OpenCV cannot write FFV1 to {}",
        path.display()
    );
    for k in 0..frames {
        writer.write(&as_bgr(&render(k, right))).unwrap();
    }
    writer.release().unwrap();
}

fn write_sequence(dir: &Path, prefix: &str, right: bool) -> String {
    for k in 0..FRAMES {
        let path = dir.join(format!("{prefix}_{k:04}.png"));
        let grey = render(k, right);
        let mat = Mat::new_rows_cols_with_data::<u8>(HEIGHT as i32, WIDTH as i32, &grey).unwrap();
        assert!(imgcodecs::imwrite(path.to_str().unwrap(), &mat, &Vector::new()).unwrap());
    }
    dir.join(format!("{prefix}_%04d.png"))
        .to_string_lossy()
        .into_owned()
}

/// Reads every frame of `source` into one payload buffer, as the capture process would into
/// its loaned sample, and runs segmentation on it; checks each frame's header and blobs.
/// Returns the number of frames and whether every image was bit-exact.
fn drive_through_segment(mut source: CameraSource, expected_frames: u32) -> (u32, bool) {
    source.start().unwrap();
    let geometry = source.geometry();
    assert_eq!(source.kind(), FrameSource::Replay);
    let config = SegmentConfig::default()
        .with_threshold(200)
        .and_then(|c| c.with_min_area_px(20))
        .unwrap();
    let mut payload = vec![0u8; geometry.payload_len()];
    let mut segmenter = None;
    let mut count = 0u32;
    let mut exact = true;
    let mut last_capture_ns = 0u64;
    while let Some(info) = source.next_into_payload(&mut payload).unwrap() {
        let header = info.header(&geometry, source.kind());
        // Header: geometry, encoding, source, sequence from 1, capture time, skew.
        assert_eq!((header.width_px, header.height_px), (WIDTH, HEIGHT));
        assert_eq!(header.stride_bytes, WIDTH);
        assert_eq!(header.encoding(), Some(Encoding::Mono8));
        assert_eq!(header.source, FrameSource::Replay.code());
        assert_eq!(header.sequence(), u64::from(count) + 1);
        assert!(
            header.capture_ns() > last_capture_ns,
            "capture time must grow"
        );
        last_capture_ns = header.capture_ns();
        // The right grab completes after the left one: the skew is measured, positive, and
        // for two files decoded on one thread well under a frame period.
        assert!(
            header.left_right_skew_ns > 0 && header.left_right_skew_ns < 33_000_000,
            "skew {} ns",
            header.left_right_skew_ns
        );
        let segmenter =
            segmenter.get_or_insert_with(|| StereoSegmenter::for_header(&config, &header).unwrap());
        let pair = segmenter.step(&header, &payload).unwrap();
        assert_eq!(pair.trace, header.trace);
        for (blob, right, image) in [
            (pair.left, false, header.split(&payload).unwrap().0),
            (pair.right, true, header.split(&payload).unwrap().1),
        ] {
            let (cu, cv) = led_centre(count, right);
            assert!(blob.is_seen(), "frame {count} right={right}: LED not found");
            let error = (blob.centroid_u_px - cu as f64).hypot(blob.centroid_v_px - cv as f64);
            assert!(
                error < 0.05,
                "frame {count} right={right}: centroid ({}, {}) vs drawn ({cu}, {cv})",
                blob.centroid_u_px,
                blob.centroid_v_px
            );
            // 113 pixels lie within radius 6 of an integer centre.
            assert_eq!(blob.m00, 113.0, "frame {count} right={right}");
            exact &= image == render(count, right).as_slice();
        }
        count += 1;
    }
    assert_eq!(count, expected_frames);
    // After the end the source keeps saying "ended", it does not fail or hang.
    assert_eq!(source.next_into_payload(&mut payload), Ok(None));
    (count, exact)
}

#[test]
fn two_video_files_reach_segment_with_correct_headers() {
    let dir = temp_dir("video");
    let (left, right) = (dir.join("left.mkv"), dir.join("right.mkv"));
    write_video(&left, false, FRAMES);
    write_video(&right, true, FRAMES);
    let source = CameraSource::new(CameraConfig::thesis(
        Device::VideoFile(left),
        Device::VideoFile(right),
    ))
    .unwrap();
    let (frames, exact) = drive_through_segment(source, FRAMES);
    assert_eq!(frames, FRAMES);
    // FFV1 is lossless and Debian's FFmpeg writer stores OpenCV's BGR frames as an RGB pixel
    // format, so the grey that comes back is the grey that was drawn, to the bit.
    assert!(exact, "FFV1 frames differ from what was drawn");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn two_image_sequences_are_read_bit_exact() {
    let dir = temp_dir("sequence");
    let left = write_sequence(&dir, "left", false);
    let right = write_sequence(&dir, "right", true);
    let source = CameraSource::new(CameraConfig::thesis(
        Device::parse("left", &left).unwrap(),
        Device::parse("right", &right).unwrap(),
    ))
    .unwrap();
    let (frames, exact) = drive_through_segment(source, FRAMES);
    assert_eq!(frames, FRAMES);
    // PNG is lossless and a grey PNG decodes to BGR with equal channels: the grey that
    // cvtColor writes into the buffer is the drawn image, to the bit.
    assert!(exact, "image sequence frames differ from what was drawn");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_pair_ends_with_the_shorter_file() {
    let dir = temp_dir("short");
    let (left, right) = (dir.join("left.mkv"), dir.join("right.mkv"));
    write_video(&left, false, FRAMES);
    write_video(&right, true, 5);
    let source = CameraSource::new(CameraConfig::thesis(
        Device::VideoFile(left),
        Device::VideoFile(right),
    ))
    .unwrap();
    drive_through_segment(source, 5);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_file_of_another_size_is_a_size_mismatch_at_start() {
    let dir = temp_dir("size");
    let (left, right) = (dir.join("left.mkv"), dir.join("right.mkv"));
    write_video(&left, false, 2);
    write_video(&right, true, 2);
    let mut source = CameraSource::new(CameraConfig {
        width_px: 320,
        height_px: 240,
        ..CameraConfig::thesis(Device::VideoFile(left), Device::VideoFile(right))
    })
    .unwrap();
    let err = source.start().unwrap_err();
    assert!(
        matches!(
            err,
            SourceError::SizeMismatch {
                width_px: 320,
                height_px: 240,
                actual_width_px: 640,
                actual_height_px: 480,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(
        err.to_string()
            .contains("delivers 640x480, configured 320x240")
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn realtime_pacing_spaces_frames_by_the_period() {
    let dir = temp_dir("pacing");
    let left = write_sequence(&dir, "left", false);
    let right = write_sequence(&dir, "right", true);
    let mut source = CameraSource::new(CameraConfig {
        rate_hz: 50.0,
        pacing: Pacing::Realtime,
        ..CameraConfig::thesis(Device::ImageSequence(left), Device::ImageSequence(right))
    })
    .unwrap();
    source.start().unwrap();
    let mut payload = vec![0u8; source.geometry().payload_len()];
    let mut stamps = Vec::new();
    while let Some(info) = source.next_into_payload(&mut payload).unwrap() {
        stamps.push(info.capture_ns);
    }
    assert_eq!(stamps.len(), FRAMES as usize);
    // 11 periods of 20 ms: at least 220 ms from first to last (sleeping, never early).
    let span_ms = (stamps[stamps.len() - 1] - stamps[0]) as f64 / 1e6;
    assert!(span_ms >= 219.0, "span {span_ms} ms");
    std::fs::remove_dir_all(&dir).unwrap();
}
