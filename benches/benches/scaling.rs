//! How cost grows with the work: momac's pipeline at 320×240, 640×480, 1280×720 and
//! 1920×1080, at 30, 60, 120 and 240 stereo frames/s.
//!
//! For each size, the simulated rig is scaled to it (focal lengths and principal point times
//! `width / 640`, the height cropped about the middle, so the scene is the same and only the
//! pixels grow), 3 s of the default scenario are rendered and recorded at 30 fps (sim and
//! capture only), and that recording is replayed, looped, at 1×, 2×, 4× and 8× its rate
//! (`capture --source replay:… --rate K --loop --stamps replay`) through segment, triangulate
//! and control (`--trigger estimate`) with sim and bridge, pinned as `launch/sim.toml` pins.
//! A recorder keeps only `/control/command`, whose traces give capture instant → command
//! published for the first command of every frame (e2e per frame at control, the figure the
//! peers' runtimes are compared on; the first second left out). CPU per stereo pair per
//! stage is the difference of two runs' CPU time (4 s and 10 s) over the difference of their
//! frames, so start-up drops out. Beside each size, two floors measured in the same run: the
//! time to read a stereo pair of that size once from cache (every byte, vectorised, median of
//! many: the frame as it reaches segment, just written by capture on the same core), and the
//! same bytes at the read bandwidth of a buffer larger than the caches (from DRAM).
//!
//! Writes `scaling.json` (the table) and `scaling.svg` (the plot) in the results folder.
//! `cargo bench -p momac-benches --bench scaling` (about 8 minutes); `cargo test -p
//! momac-benches --benches` runs one size at two rates, shortly, to check that it works.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use momac_benches::launch_run::{
    FrameCommand, REPLAY_PROCESSES, Report, build_binaries, frame_commands, record_frames,
    replay_pipeline, run_in, scratch_dir, strings, workspace,
};
use momac_benches::results::{self, Results, Table, percentile, share_of};
use momac_offline::report::chart::{Mark, Panel, Series, palette, render};
use momac_types::thesis::VISION_PERIOD_NS;

/// The image sizes, px.
const SIZES: [(u32, u32); 4] = [(320, 240), (640, 480), (1280, 720), (1920, 1080)];
/// The replay rates, stereo frames/s (multiples of the recorded 30).
const RATES_HZ: [u32; 4] = [30, 60, 120, 240];
/// The recording's own rate (timing.toml's frame rate).
const RECORDED_HZ: u32 = 30;
/// The stages whose CPU per pair is tabled and plotted.
const STAGES: [&str; 4] = ["capture", "segment", "triangulate", "control"];

/// `config/rig.toml` scaled to `width × height`: the same cameras with `width / 640` times the
/// pixels, cropped to `height` about the middle.
fn scaled_rig(text: &str, width: u32, height: u32) -> Result<String> {
    let s = f64::from(width) / 640.0;
    let crop_v = (480.0 * s - f64::from(height)) / 2.0;
    let pair = |line: &str| -> Result<(f64, f64)> {
        let inside = line
            .split_once('[')
            .and_then(|(_, r)| r.split_once(']'))
            .map(|(v, _)| v)
            .with_context(|| format!("rig.toml: no [a, b] in {line:?}"))?;
        let mut it = inside.split(',').map(|v| v.trim().parse::<f64>());
        match (it.next(), it.next()) {
            (Some(Ok(a)), Some(Ok(b))) => Ok((a, b)),
            _ => bail!("rig.toml: not two numbers in {line:?}"),
        }
    };
    let mut out = String::new();
    for line in text.lines() {
        let key = line.split('=').next().unwrap_or_default().trim();
        let new = match key {
            "width_px" => format!("width_px = {width}"),
            "height_px" => format!("height_px = {height}"),
            "fc_px" => {
                let (fx, fy) = pair(line)?;
                format!("fc_px = [{:.5}, {:.5}]", fx * s, fy * s)
            }
            "cc_px" => {
                let (cx, cy) = pair(line)?;
                format!("cc_px = [{:.5}, {:.5}]", cx * s, cy * s - crop_v)
            }
            _ => line.to_owned(),
        };
        out.push_str(&new);
        out.push('\n');
    }
    Ok(out)
}

/// The workspace's `config/` files in `dir`, with the rig scaled to `width × height`.
fn config_for(dir: &Path, width: u32, height: u32) -> Result<PathBuf> {
    let config = dir.join("config");
    std::fs::create_dir_all(&config)?;
    for e in std::fs::read_dir(workspace().join("config"))?.flatten() {
        if e.path().is_file() {
            std::fs::copy(e.path(), config.join(e.file_name()))?;
        }
    }
    let rig = std::fs::read_to_string(config.join("rig.toml"))?;
    std::fs::write(config.join("rig.toml"), scaled_rig(&rig, width, height)?)?;
    Ok(config)
}

/// One size at one rate.
struct Point {
    size: (u32, u32),
    rate_hz: u32,
    fps: Option<f64>,
    frames: u64,
    /// Capture instant → command published, ns, sorted.
    e2e_ns: Vec<u64>,
    /// CPU time per stereo pair sent, ns, per stage.
    cpu_per_pair_ns: BTreeMap<&'static str, f64>,
    /// The stereo pair read once, ns.
    floor: Floor,
}

/// The time to read a stereo pair once, ns.
#[derive(Debug, Clone, Copy)]
struct Floor {
    /// The pair in cache.
    cached_ns: f64,
    /// The pair's bytes at the read bandwidth of a buffer larger than the caches.
    dram_ns: f64,
}

/// Commands from the first frames are left out of e2e.
const WARM_UP_NS: u64 = 1_000_000_000;

/// Capture instant → command published per frame (the first command of each frame) in the
/// recording in `dir`, after the first [`WARM_UP_NS`] of frames, sorted.
fn command_e2e(dir: &Path) -> Result<Vec<u64>> {
    let commands = frame_commands(dir)?;
    let first = commands.first().map_or(0, |c| c.capture_ns);
    // The first second is the pipeline warming up (caches, the first allocations), not its
    // steady state.
    let mut out: Vec<u64> = commands
        .iter()
        .filter(|c| c.capture_ns >= first + WARM_UP_NS)
        .map(FrameCommand::e2e_ns)
        .collect();
    out.sort_unstable();
    Ok(out)
}

/// Replays `recording` at `rate_hz` for `seconds` through the pipeline.
fn replay_once(
    bin: &Path,
    dir: &Path,
    config: &Path,
    recording: &Path,
    rate_hz: u32,
    seconds: u32,
) -> Result<(Report, PathBuf)> {
    let factor = (rate_hz / RECORDED_HZ).to_string();
    let text = replay_pipeline(dir, config, recording, &factor, seconds);
    run_in(bin, dir, &text)
}

/// The run lengths each point is measured at: CPU per pair is the difference of the two
/// runs' CPU time over the difference of their frames, so what a process spends once (start
/// up, the replay's indexing pass, shutdown) drops out.
struct Lengths {
    short_s: u32,
    long_s: u32,
}

/// One size at one rate: two replays of `recording`, `lengths` apart.
fn replay(
    bin: &Path,
    dir: &Path,
    config: &Path,
    recording: &Path,
    (size, rate_hz): ((u32, u32), u32),
    lengths: &Lengths,
    floor: Floor,
) -> Result<Point> {
    eprintln!("scaling: {}x{} at {rate_hz} fps", size.0, size.1);
    let (short, _) = replay_once(
        bin,
        &dir.join("short"),
        config,
        recording,
        rate_hz,
        lengths.short_s,
    )?;
    let (long, session) = replay_once(
        bin,
        &dir.join("long"),
        config,
        recording,
        rate_hz,
        lengths.long_s,
    )?;
    let frames = |r: &Report| r.count("capture", "messages_published").unwrap_or(0);
    let extra_frames = frames(&long).saturating_sub(frames(&short));
    let cpu_per_pair_ns = STAGES
        .iter()
        .filter_map(|p| {
            let cpu = |r: &Report| r.usage(p)?["cpu_s"].as_f64();
            let extra_s = cpu(&long)? - cpu(&short)?;
            (extra_frames > 0).then(|| (*p, extra_s.max(0.0) / extra_frames as f64 * 1e9))
        })
        .collect();
    Ok(Point {
        size,
        rate_hz,
        fps: long.fps(),
        frames: frames(&long),
        e2e_ns: command_e2e(&session.join("recording"))?,
        cpu_per_pair_ns,
        floor,
    })
}

/// The time to read a `width × height` stereo pair once (every byte, vectorised: the
/// segmentation bench's read floor), the median of many, ns.
fn read_floor_ns(width: u32, height: u32) -> f64 {
    let pair: Vec<u8> = (0..2 * width as usize * height as usize)
        .map(|i| (i % 251) as u8)
        .collect();
    median_read_ns(&pair, 41)
}

/// The median of `times` reads of every byte of `buffer`, ns.
fn median_read_ns(buffer: &[u8], times: usize) -> f64 {
    let mut ns: Vec<f64> = (0..times)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(momac_benches::max_of_bytes(std::hint::black_box(buffer)));
            t.elapsed().as_nanos() as f64
        })
        .collect();
    ns.sort_by(f64::total_cmp);
    ns[ns.len() / 2]
}

/// Read bandwidth from DRAM, bytes/ns: a buffer of `mib` MiB (larger than any cache here),
/// written once, read whole 5 times, the median.
fn dram_read_bytes_per_ns(mib: usize) -> f64 {
    let buffer: Vec<u8> = (0..mib << 20).map(|i| (i % 251) as u8).collect();
    buffer.len() as f64 / median_read_ns(&buffer, 5)
}

fn us(ns: f64) -> String {
    format!("{:.0}", ns / 1e3)
}

fn table(points: &[Point]) -> Table {
    let mut columns = strings(&[
        "size",
        "rate asked, fps",
        "fps sustained",
        "frames",
        "e2e per frame p50 ms",
        "e2e per frame p99 ms",
    ]);
    columns.extend(STAGES.iter().map(|s| format!("{s} CPU µs / pair")));
    columns.push("floor: one read of the pair in cache, µs".into());
    columns.push("floor: from DRAM, µs".into());
    columns.push("segment / floor in cache".into());
    columns.push("e2e p99 / 180 ms".into());
    let rows = points
        .iter()
        .map(|p| {
            let mut row = vec![
                format!("{}×{}", p.size.0, p.size.1),
                p.rate_hz.to_string(),
                p.fps.map_or("–".into(), |f| format!("{f:.1}")),
                p.frames.to_string(),
                format!("{:.2}", percentile(&p.e2e_ns, 0.5) as f64 / 1e6),
                format!("{:.2}", percentile(&p.e2e_ns, 0.99) as f64 / 1e6),
            ];
            row.extend(
                STAGES
                    .iter()
                    .map(|s| p.cpu_per_pair_ns.get(s).map_or("–".into(), |ns| us(*ns))),
            );
            row.push(us(p.floor.cached_ns));
            row.push(us(p.floor.dram_ns));
            row.push(
                p.cpu_per_pair_ns
                    .get("segment")
                    .map_or("–".into(), |ns| format!("{:.1}×", ns / p.floor.cached_ns)),
            );
            row.push(share_of(
                percentile(&p.e2e_ns, 0.99) as f64,
                VISION_PERIOD_NS,
            ));
            row
        })
        .collect();
    Table {
        title: "how cost grows with the work: image size × frame rate".into(),
        columns,
        rows,
        notes: vec![
            "each row: the size's 3 s recording (sim and capture at 30 fps, the rig scaled to the size) replayed looped at the rate through segment, triangulate and control (--trigger estimate) with sim and bridge, pinned as launch/sim.toml; e2e per frame: capture instant → the first command derived from the frame published (control's stamp), from the recorded /control/command traces".into(),
            "CPU µs / pair: the difference of two runs' CPU time (user + system, 4 s and 10 s of replay; what a process spends once drops out) ÷ the difference of the stereo pairs capture sent (capture's includes reading the uncompressed recording and copying each pair into shared memory); e2e leaves out the first second of frames; floors: one read of both images (every byte, vectorised, as the segmentation bench's read floor) in cache, median of 41, in this process, and the pair's bytes at the read bandwidth of a 256 MiB buffer (from DRAM, median of 5); segment below 1× the cache floor reads less than the whole pair (its tracking window)".into(),
            "ratio: e2e p99 against the thesis's vision period (180 ms)".into(),
        ]
        .into_iter()
        .chain(growth(points))
        .collect(),
    }
}

/// What the table says about where cost grows, in this run's figures: each stage's CPU per
/// pair and e2e p99 from the smallest size to the largest at the lowest rate (against the
/// growth of the pixels), and from the lowest rate to the highest at 640×480.
fn growth(points: &[Point]) -> Vec<String> {
    let at =
        |size: (u32, u32), rate: u32| points.iter().find(|p| p.size == size && p.rate_hz == rate);
    let (Some(&small), Some(&large)) = (
        points.iter().map(|p| p.size).min().as_ref(),
        points.iter().map(|p| p.size).max().as_ref(),
    ) else {
        return vec![];
    };
    let (Some(low), Some(high)) = (
        points.iter().map(|p| p.rate_hz).min(),
        points.iter().map(|p| p.rate_hz).max(),
    ) else {
        return vec![];
    };
    let factor = |a: &Point, b: &Point| -> String {
        let mut parts: Vec<String> = STAGES
            .iter()
            .filter_map(|s| {
                let (x, y) = (a.cpu_per_pair_ns.get(s)?, b.cpu_per_pair_ns.get(s)?);
                (*x > 0.0).then(|| format!("{s} ×{:.1}", y / x))
            })
            .collect();
        let p99 = |p: &Point| percentile(&p.e2e_ns, 0.99) as f64;
        if p99(a) > 0.0 {
            parts.push(format!("e2e p99 ×{:.1}", p99(b) / p99(a)));
        }
        parts.join(", ")
    };
    let mut out = Vec::new();
    if let (Some(a), Some(b)) = (at(small, low), at(large, low))
        && small != large
    {
        let pixels = f64::from(large.0 * large.1) / f64::from(small.0 * small.1);
        out.push(format!(
            "from {}×{} to {}×{} at {low} fps ({pixels:.0}× the pixels): CPU per pair {}; a stage whose factor stays far below the pixels' is paying per frame (waking, its messages, its statistics), not per pixel",
            small.0,
            small.1,
            large.0,
            large.1,
            factor(a, b)
        ));
    }
    let mid = (640, 480);
    if let (Some(a), Some(b)) = (at(mid, low), at(mid, high))
        && low != high
    {
        out.push(format!(
            "from {low} to {high} fps at 640×480: CPU per pair {}; a factor below 1 is what a stage spends per second (timers, heartbeats, statistics) spread over more frames, and caches kept warm",
            factor(a, b)
        ));
    }
    out
}

/// The plot: CPU per pair of each stage against the pixels of a pair at 30 fps, with the
/// floors; e2e p99 against the rate, one line per size.
fn plot(points: &[Point]) -> Result<String> {
    let at30: Vec<&Point> = points.iter().filter(|p| p.rate_hz == 30).collect();
    let mpx = |p: &Point| 2.0 * f64::from(p.size.0) * f64::from(p.size.1) / 1e6;
    let colours = [palette::BLUE, palette::RED, palette::GREEN, palette::ORANGE];
    let mut cpu = Panel::new("megapixels per stereo pair", "CPU per pair, µs (at 30 fps)");
    cpu.title = Some("cost per stereo pair against its size".into());
    cpu.y_from_zero = true;
    for (s, colour) in STAGES.iter().zip(colours) {
        let pts = at30
            .iter()
            .filter_map(|p| Some((mpx(p), p.cpu_per_pair_ns.get(s)? / 1e3)))
            .collect();
        cpu = cpu.with(Series::new(*s, Mark::Line, colour, pts));
    }
    let floor = |f: fn(&Floor) -> f64| at30.iter().map(|p| (mpx(p), f(&p.floor) / 1e3)).collect();
    cpu = cpu.with(Series::new(
        "floor: one read of the pair in cache",
        Mark::Dashed,
        palette::INK,
        floor(|f| f.cached_ns),
    ));
    cpu = cpu.with(Series::new(
        "floor: one read from DRAM",
        Mark::Dashed,
        palette::PURPLE,
        floor(|f| f.dram_ns),
    ));
    let mut e2e = Panel::new(
        "frames per second asked",
        "e2e per frame p99, ms (capture → command)",
    );
    e2e.title = Some("end to end against the rate".into());
    e2e.y_from_zero = true;
    for (size, colour) in SIZES.iter().zip(colours) {
        let pts = points
            .iter()
            .filter(|p| p.size == *size)
            .map(|p| {
                (
                    f64::from(p.rate_hz),
                    percentile(&p.e2e_ns, 0.99) as f64 / 1e6,
                )
            })
            .collect();
        e2e = e2e.with(Series::new(
            format!("{}×{}", size.0, size.1),
            Mark::Line,
            colour,
            pts,
        ));
    }
    render(&[cpu, e2e], 2, (1400, 560)).map_err(|e| anyhow::anyhow!("the plot: {e}"))
}

fn main() -> Result<()> {
    let test_mode = results::test_mode();
    let bin = build_binaries(&REPLAY_PROCESSES)?;
    let root = scratch_dir("mbs")?;
    let (sizes, rates, record_s, lengths): (&[(u32, u32)], &[u32], u32, Lengths) = if test_mode {
        (
            &SIZES[..1],
            &RATES_HZ[..2],
            2,
            Lengths {
                short_s: 2,
                long_s: 3,
            },
        )
    } else {
        (
            &SIZES,
            &RATES_HZ,
            3,
            Lengths {
                short_s: 4,
                long_s: 10,
            },
        )
    };
    let outcome = (|| -> Result<()> {
        let dram_bytes_per_ns = dram_read_bytes_per_ns(if test_mode { 64 } else { 256 });
        let mut points = Vec::new();
        for &(w, h) in sizes {
            let dir = root.join(format!("{w}x{h}"));
            let config = config_for(&dir, w, h)?;
            let recording = record_frames(&bin, &dir.join("record"), &config, record_s)?;
            let floor = Floor {
                cached_ns: read_floor_ns(w, h),
                dram_ns: 2.0 * f64::from(w) * f64::from(h) / dram_bytes_per_ns,
            };
            for &rate in rates {
                points.push(replay(
                    &bin,
                    &dir.join(format!("{rate}fps")),
                    &config,
                    &recording,
                    ((w, h), rate),
                    &lengths,
                    floor,
                )?);
            }
        }
        if points.iter().any(|p| p.e2e_ns.is_empty()) {
            bail!("a run recorded no command with a capture instant");
        }
        let svg = plot(&points)?;
        let path = results::write(&Results {
            benchmark: "scaling".into(),
            test_mode,
            tables: vec![table(&points)],
        })?;
        let svg_path = path.with_file_name("scaling.svg");
        std::fs::write(&svg_path, svg).with_context(|| format!("{}", svg_path.display()))?;
        eprintln!("scaling: plot {}", svg_path.display());
        Ok(())
    })();
    if outcome.is_ok() {
        let _ = std::fs::remove_dir_all(&root);
    } else {
        eprintln!("scaling: sessions kept in {}", root.display());
    }
    outcome
}
