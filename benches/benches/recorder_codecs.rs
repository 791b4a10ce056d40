//! The recorder's compression, chosen by measurement: every codec and level the writer offers,
//! and chunk sizes, on two kinds of 640 × 480 stereo frames written through the recorder's own
//! writer (`Recording`: MCAP chunks, CRCs, the page cache) exactly as the recorder encodes them
//! (`foxglove.RawImage`).
//!
//! - **simulated**: the sim renderer's frames (the `lab` profile). Its background is one
//!   pre-generated noise buffer copied from a frame-dependent offset (a memcpy per image), so
//!   consecutive frames are shifted copies of each other, which an LZ codec with a window of a
//!   few frames finds.
//! - **camera-like**: the same scene with fresh sensor noise drawn for every pixel of every
//!   frame (triangular, ±6 grey levels around 25, the sim's statistics), as a real camera's
//!   images and a replay of a real recording are. No codec can find a repeat here; the
//!   noise's entropy (3.4 bits/pixel) bounds any lossless codec to ≈ 2.35×.
//!
//! Each row: 300 stereo pairs (10 s at 30 fps); CPU = the writer thread's user + system time
//! (`CLOCK_PROCESS_CPUTIME_ID`: compression, CRC, the copy into the page cache), per stereo
//! pair and as % of one core at 30 fps; MB/s on disk at 30 fps. Medians of 3 runs.
//!
//! `cargo bench -p momac-benches --bench recorder_codecs`

use std::path::Path;
use std::time::Duration;

use momac_benches::results::{self, Results, Table};
use momac_capture::sim_source::{SimOptions, SimRenderer, SimSource};
use momac_recording_file::writer::{ChannelId, Compression, Recording, WriterOptions};
use momac_recording_schema::foxglove_msgs::{self, Side};
use momac_recording_schema::tap;
use momac_recording_schema::topics;
use momac_types::config::{Source, parse_camera_profiles};
use momac_types::geometry::{ArmMount, StereoRig};
use momac_types::msg::{StereoFrameHeader, WorldTruth};
use momac_types::thesis::VISION_PERIOD_NS;

const W: usize = 640;
const H: usize = 480;
const MS: u64 = 1_000_000;
const PAIRS: usize = 300;
const RUNS: usize = 3;
const FPS: f64 = 30.0;

fn truth(stamp_ns: u64) -> WorldTruth {
    let mut t = WorldTruth {
        stamp_ns,
        robot_pose: [0.0, 0.0, 0.0],
        target_world_mm: [1200.0, 60.0, 150.0],
        target_radius_mm: 10.0,
        distractor_count: 2,
        ..WorldTruth::default()
    };
    t.distractors_mm[0] = [1500.0, 400.0, 300.0, 8.0];
    t.distractors_mm[1] = [1800.0, -500.0, 200.0, 12.0];
    t
}

/// `PAIRS` stereo pairs of the sim's `lab` profile; `fresh_noise`: the background redrawn for
/// every pixel of every frame.
fn frames(fresh_noise: bool) -> Vec<Vec<u8>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml");
    let text = std::fs::read_to_string(&path).expect("config/sim.toml");
    let profiles =
        parse_camera_profiles(&Source::from_text(&path, text)).unwrap_or_else(|e| panic!("{e}"));
    let defaults = SimOptions::default();
    let opts = SimOptions {
        background_noise_grey: if fresh_noise {
            0
        } else {
            defaults.background_noise_grey
        },
        ..defaults
    };
    let renderer = SimRenderer::new(&StereoRig::thesis(), &opts).unwrap();
    let profile = profiles.get("lab").expect("a shipped profile");
    let mut sim = SimSource::from_renderer(
        renderer.reprofiled(profile),
        ArmMount::THESIS_ASSUMED,
        Duration::from_millis(33),
    )
    .unwrap();
    let t0 = 10_000 * MS;
    sim.observe(&truth(t0));
    sim.observe(&truth(t0 + 5 * MS));
    let amplitude = i32::from(defaults.background_noise_grey);
    let mut rng = 0x9E37_79B9_7F4A_7C15u64;
    (0..PAIRS as u64)
        .map(|n| {
            let mut pair = vec![0u8; 2 * W * H];
            let (left, right) = pair.split_at_mut(W * H);
            sim.render_at(n + 1, t0 + 5 * MS, left, right).unwrap();
            if fresh_noise {
                for px in &mut pair {
                    // xorshift64: two uniform draws in 0..=2a, their mean minus a (the sim's
                    // triangular noise, drawn anew).
                    rng ^= rng << 13;
                    rng ^= rng >> 7;
                    rng ^= rng << 17;
                    let span = 2 * amplitude as u64 + 1;
                    let a = (rng & 0xFFFF_FFFF) % span;
                    let b = (rng >> 32) % span;
                    let centred = (a + b) as i32 / 2 - amplitude;
                    *px = (i32::from(*px) + centred).clamp(0, 255) as u8;
                }
            }
            pair
        })
        .collect()
}

fn process_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec it is given.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The encoded images of every pair, as the recorder hands them to its writer.
fn encoded(pairs: &[Vec<u8>]) -> Vec<[Vec<u8>; 2]> {
    let header = StereoFrameHeader::mono8(1, 10, W as u32, H as u32);
    pairs
        .iter()
        .map(|p| {
            let (l, r) = p.split_at(W * H);
            [
                foxglove_msgs::encode(&foxglove_msgs::raw_image(&header, Side::Left, l, 0)),
                foxglove_msgs::encode(&foxglove_msgs::raw_image(&header, Side::Right, r, 0)),
            ]
        })
        .collect()
}

struct Row {
    cpu_per_pair_ms: f64,
    disk_bytes_per_pair: f64,
}

fn measure(images: &[[Vec<u8>; 2]], opts: &WriterOptions) -> Row {
    let left = ChannelId(tap::channel_index(&topics::LEFT_IMAGE));
    let right = ChannelId(tap::channel_index(&topics::RIGHT_IMAGE));
    let mut cpu = Vec::new();
    let mut disk = Vec::new();
    for _ in 0..RUNS {
        let dir = tempfile::tempdir().unwrap();
        let o = WriterOptions {
            dir: dir.path().to_owned(),
            ..opts.clone()
        };
        let mut rec = Recording::create(o, tap::channel_specs(), Vec::new()).unwrap();
        let start = process_cpu_ns();
        for (i, [l, r]) in images.iter().enumerate() {
            let t = (i as u64 + 1) * 33 * MS;
            rec.write(left, i as u32, t, t, l).unwrap();
            rec.write(right, i as u32, t, t, r).unwrap();
        }
        let files = rec.finish().unwrap();
        cpu.push((process_cpu_ns() - start) as f64 / 1e6 / images.len() as f64);
        let bytes: u64 = files
            .iter()
            .map(|f| std::fs::metadata(f).unwrap().len())
            .sum();
        disk.push(bytes as f64 / images.len() as f64);
    }
    Row {
        cpu_per_pair_ms: median(cpu),
        disk_bytes_per_pair: median(disk),
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    // `cargo test --benches` runs bench targets without `--bench`: nothing to measure.
    if results::test_mode() {
        return;
    }
    let mib = 1024 * 1024;
    let options: Vec<(String, WriterOptions)> = {
        let base = WriterOptions::new("/unused");
        let mut v = Vec::new();
        let mut add = |name: String, f: &dyn Fn(&mut WriterOptions)| {
            let mut o = base.clone();
            f(&mut o);
            v.push((name, o));
        };
        add("none".into(), &|o| o.compression = Compression::None);
        add("lz4 (the old default), 4 MiB chunks".into(), &|o| {
            o.compression = Compression::Lz4;
            o.compression_level = 0;
        });
        for chunk_mib in [1u64, 4, 16] {
            let chosen = if chunk_mib == 4 { " (the default)" } else { "" };
            add(format!("zstd 1, {chunk_mib} MiB chunks{chosen}"), &|o| {
                o.compression = Compression::Zstd;
                o.compression_level = 1;
                o.chunk_bytes = chunk_mib * mib;
            });
        }
        for level in [3u32, 6] {
            add(format!("zstd {level}, 4 MiB chunks"), &|o| {
                o.compression = Compression::Zstd;
                o.compression_level = level;
            });
        }
        add("zstd 1, 4 MiB chunks, 1 compression thread".into(), &|o| {
            o.compression = Compression::Zstd;
            o.compression_level = 1;
            o.compression_threads = 1;
        });
        v
    };
    let raw_pair = (2 * W * H) as f64;
    let mut tables = Vec::new();
    for (kind, fresh) in [("simulated", false), ("camera-like", true)] {
        let images = encoded(&frames(fresh));
        let mut rows = Vec::new();
        for (name, o) in &options {
            let r = measure(&images, o);
            rows.push(vec![
                name.clone(),
                format!("{:.2}", raw_pair / r.disk_bytes_per_pair),
                format!("{:.1}", r.disk_bytes_per_pair * FPS / 1e6),
                format!("{:.3}", r.cpu_per_pair_ms),
                format!("{:.1}", r.cpu_per_pair_ms * FPS / 10.0),
                results::share_of(r.cpu_per_pair_ms * 1e6, VISION_PERIOD_NS),
            ]);
        }
        rows.push(results::thesis_row(
            "thesis: vision period 180 ms",
            6,
            "100 %",
        ));
        tables.push(Table {
            title: format!("recorder compression on {kind} frames: 2 × 640×480 mono8 images a pair, written as the recorder writes them"),
            columns: [
                "option",
                "ratio to raw",
                "on disk MB/s at 30 fps",
                "CPU per stereo pair ms",
                "% of a core at 30 fps",
                "CPU per pair / 180 ms",
            ]
            .map(str::to_owned)
            .to_vec(),
            rows,
            notes: vec![
                format!("{PAIRS} stereo pairs through momac_recording_file::Recording (MCAP chunks, CRCs, the page cache), medians of {RUNS} runs; CPU: the process's user + system time (CLOCK_PROCESS_CPUTIME_ID, the compression threads included)"),
                if fresh {
                    "camera-like: the lab profile's scene with fresh triangular noise (±6 grey levels) drawn for every pixel of every frame, as a real sensor's; its entropy bounds any lossless codec to about 2.35×".to_owned()
                } else {
                    "simulated: the sim renderer's lab profile (config/sim.toml)".to_owned()
                },
            ],
        });
    }
    results::write(&Results {
        benchmark: "recorder_codecs".into(),
        test_mode: false,
        tables,
    })
    .expect("writing the results");
}
