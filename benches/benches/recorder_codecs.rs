//! The recorder's compression, chosen by measurement: every codec and level the writer offers,
//! chunk sizes, and the image filter (`--flatten-grey`: featureless dark blocks stored as their
//! mean), on two kinds of 640 × 480 stereo frames encoded and written as the recorder does
//! (`foxglove.RawImage` through its own writer, `Recording`: MCAP chunks, CRCs, the page cache).
//!
//! - **simulated**: the sim renderer's frames (the `lab` profile). Its background is one
//!   pre-generated noise buffer copied from a frame-dependent offset (a memcpy per image), so
//!   consecutive frames are shifted copies of each other, which an LZ codec with a window of a
//!   few frames finds.
//! - **camera-like**: the same scene with fresh sensor noise drawn for every pixel of every
//!   frame (triangular, ±6 grey levels around 25, the sim's statistics), as a real camera's
//!   images and a replay of a real recording are. No codec can find a repeat here; the
//!   noise's entropy (3.4 bits/pixel) bounds any lossless codec to ≈ 2.35×: exact images
//!   cannot go below ≈ 8 MB/s at 2 × 30 fps, and only the filter gets under that.
//!
//! Each row: 300 stereo pairs (10 s at 30 fps); CPU = the process's user + system time
//! (`CLOCK_PROCESS_CPUTIME_ID`: encoding and filter, compression, CRC, the copy into the page
//! cache), per stereo pair and as % of one core at 30 fps; MB/s on disk at 30 fps; the largest
//! change of any pixel. Medians of 3 runs.
//!
//! `cargo bench -p momac-benches --bench recorder_codecs`

use std::path::Path;
use std::time::Duration;

use momac_benches::results::{self, Results, Table};
use momac_capture::sim_source::{SimOptions, SimRenderer, SimSource};
use momac_recording_file::writer::{ChannelId, Compression, Recording, WriterOptions};
use momac_recording_schema::flatten::{self, Flatten};
use momac_recording_schema::foxglove_msgs::{self, Side};
use momac_recording_schema::tap;
use momac_recording_schema::topics;
use momac_types::config::{Config, ConfigPaths, Source, parse_camera_profiles};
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

/// How one row encodes and writes: the writer's options, and the images' filter.
struct Choice {
    name: String,
    writer: WriterOptions,
    flatten_grey: u8,
}

struct Row {
    cpu_per_pair_ms: f64,
    disk_bytes_per_pair: f64,
}

/// Every pair encoded as the recorder encodes it (`foxglove.RawImage`, the filter applied, into
/// reused buffers) and written, inside the CPU window: the encoding is the recorder's work too.
fn measure(pairs: &[Vec<u8>], choice: &Choice, threshold: u8) -> Row {
    let left = ChannelId(tap::channel_index(&topics::LEFT_IMAGE));
    let right = ChannelId(tap::channel_index(&topics::RIGHT_IMAGE));
    let header = StereoFrameHeader::mono8(1, 10, W as u32, H as u32);
    let flatten = Flatten {
        max_range_grey: choice.flatten_grey,
        at_most_grey: threshold,
    };
    let mut cpu = Vec::new();
    let mut disk = Vec::new();
    let (mut l_buf, mut r_buf) = (Vec::new(), Vec::new());
    for _ in 0..RUNS {
        let dir = tempfile::tempdir().unwrap();
        let o = WriterOptions {
            dir: dir.path().to_owned(),
            ..choice.writer.clone()
        };
        let mut rec = Recording::create(o, tap::channel_specs(), Vec::new()).unwrap();
        let start = process_cpu_ns();
        for (i, pair) in pairs.iter().enumerate() {
            let (l, r) = pair.split_at(W * H);
            let t = (i as u64 + 1) * 33 * MS;
            foxglove_msgs::encode_raw_image_into(&header, Side::Left, l, t, flatten, &mut l_buf);
            foxglove_msgs::encode_raw_image_into(&header, Side::Right, r, t, flatten, &mut r_buf);
            rec.write(left, i as u32, t, t, &l_buf).unwrap();
            rec.write(right, i as u32, t, t, &r_buf).unwrap();
        }
        let files = rec.finish().unwrap();
        cpu.push((process_cpu_ns() - start) as f64 / 1e6 / pairs.len() as f64);
        let bytes: u64 = files
            .iter()
            .map(|f| std::fs::metadata(f).unwrap().len())
            .sum();
        disk.push(bytes as f64 / pairs.len() as f64);
    }
    Row {
        cpu_per_pair_ms: median(cpu),
        disk_bytes_per_pair: median(disk),
    }
}

/// The largest change of any pixel under `flatten_grey`, over every pair (0: exact).
fn max_error_grey(pairs: &[Vec<u8>], flatten_grey: u8, threshold: u8) -> u8 {
    let f = Flatten {
        max_range_grey: flatten_grey,
        at_most_grey: threshold,
    };
    let mut out = Vec::new();
    pairs
        .iter()
        .map(|p| {
            out.clear();
            flatten::flatten_into(p, W, 2 * H, W, f, &mut out);
            p.iter()
                .zip(&out)
                .map(|(a, b)| a.abs_diff(*b))
                .max()
                .unwrap_or(0)
        })
        .max()
        .unwrap_or(0)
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
    let options: Vec<Choice> = {
        let base = WriterOptions::new("/unused");
        let mut v = Vec::new();
        let mut add = |name: String, flatten_grey: u8, f: &dyn Fn(&mut WriterOptions)| {
            let mut writer = base.clone();
            f(&mut writer);
            v.push(Choice {
                name,
                writer,
                flatten_grey,
            });
        };
        add("none".into(), 0, &|o| o.compression = Compression::None);
        add("lz4, 4 MiB chunks".into(), 0, &|o| {
            o.compression = Compression::Lz4;
            o.compression_level = 0;
        });
        for chunk_mib in [1u64, 4, 16] {
            let old = if chunk_mib == 4 {
                " (the old default)"
            } else {
                ""
            };
            add(format!("zstd 1, {chunk_mib} MiB chunks{old}"), 0, &|o| {
                o.compression = Compression::Zstd;
                o.compression_level = 1;
                o.chunk_bytes = chunk_mib * mib;
            });
        }
        for level in [3u32, 6] {
            add(format!("zstd {level}, 4 MiB chunks"), 0, &|o| {
                o.compression = Compression::Zstd;
                o.compression_level = level;
            });
        }
        add(
            "zstd 1, 4 MiB chunks, 1 compression thread".into(),
            0,
            &|o| {
                o.compression = Compression::Zstd;
                o.compression_level = 1;
                o.compression_threads = 1;
            },
        );
        for grey in [8u8, 12, 16, 24] {
            let chosen = if grey == 16 { " (the default)" } else { "" };
            add(
                format!("lz4, 4 MiB chunks, flatten {grey} grey{chosen}"),
                grey,
                &|o| {
                    o.compression = Compression::Lz4;
                    o.compression_level = 1;
                },
            );
        }
        add("zstd 1, 4 MiB chunks, flatten 16 grey".into(), 16, &|o| {
            o.compression = Compression::Zstd;
            o.compression_level = 1;
        });
        add("none, flatten 16 grey".into(), 16, &|o| {
            o.compression = Compression::None;
        });
        v
    };
    let config_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
    let threshold = Config::load(&ConfigPaths::in_dir(&config_dir))
        .unwrap_or_else(|e| panic!("{e}"))
        .controller
        .segment
        .threshold();
    let raw_pair = (2 * W * H) as f64;
    let mut tables = Vec::new();
    for (kind, fresh) in [("simulated", false), ("camera-like", true)] {
        let pairs = frames(fresh);
        let mut rows = Vec::new();
        for choice in &options {
            let r = measure(&pairs, choice, threshold);
            rows.push(vec![
                choice.name.clone(),
                match max_error_grey(&pairs, choice.flatten_grey, threshold) {
                    0 => "exact".to_owned(),
                    e => format!("≤ {e} grey"),
                },
                format!("{:.2}", raw_pair / r.disk_bytes_per_pair),
                format!("{:.1}", r.disk_bytes_per_pair * FPS / 1e6),
                format!("{:.3}", r.cpu_per_pair_ms),
                format!("{:.1}", r.cpu_per_pair_ms * FPS / 10.0),
                results::share_of(r.cpu_per_pair_ms * 1e6, VISION_PERIOD_NS),
            ]);
        }
        rows.push(results::thesis_row(
            "thesis: vision period 180 ms",
            7,
            "100 %",
        ));
        tables.push(Table {
            title: format!("recorder compression on {kind} frames: 2 × 640×480 mono8 images a pair, written as the recorder writes them"),
            columns: [
                "option",
                "pixels",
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
                format!("{PAIRS} stereo pairs encoded as foxglove.RawImage (the filter applied) and written through momac_recording_file::Recording (MCAP chunks, CRCs, the page cache), medians of {RUNS} runs; CPU: the process's user + system time (CLOCK_PROCESS_CPUTIME_ID, the compression threads included)"),
                format!("flatten N grey: every 8×8 block spanning at most N grey levels with no pixel above the segmentation threshold ({threshold}, config/controller.toml) stored as its mean (the recorder's --flatten-grey); pixels: the largest change of any pixel over every pair, exact: none changed"),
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
