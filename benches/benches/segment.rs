//! Time per frame of threshold + moments (SPEC §4, thesis §2.4), its throughput, and how close
//! it comes to the memory bandwidth of the machine.
//!
//! The frame is what `segment` sees in operation: a dark, noisy background (grey 0–40, below
//! the default threshold 200) with one bright LED disc. At the cameras' 640×480 and at 1280×720
//! it compares
//!
//! - momac's fused single pass (`Segmenter::step`), and its worst case, every pixel bright;
//! - the naive two-pass reference (`naive::segment`: build a mask image, then sum the moments);
//! - OpenCV's `threshold` + `moments` (feature `opencv`), the thesis's own two OpenCV calls,
//!   single-threaded and with OpenCV's default thread count;
//! - the floor any pass over the frame pays: reading every byte once (the faster of a
//!   vectorised max of the bytes and a sum of the 8-byte words).
//!
//! The frames stay in cache between iterations, so "memory" for the rows is the cache the
//! frame is in; the same read over 1 GiB (more than the machine's caches) gives the DRAM read
//! bandwidth for comparison, measured in the same run.
//!
//! Criterion measures (median of its samples); after it is done the medians are read back from
//! its estimates files and written as tables (`momac_benches::results`, `segment.json`). In
//! test mode (`cargo test --benches`, `-- --test`) criterion measures nothing: the cells then
//! hold a quick timing of a few calls, meaningless but exercising the table path.
//!
//! `cargo bench -p momac-benches --bench segment [--features opencv]`

use std::hint::black_box;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result, ensure};
use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, BenchmarkId, Criterion, SamplingMode, Throughput};
use momac_benches::criterion_estimates::{BenchId, CriterionRun, criterion_home};
use momac_benches::results::{self, Results, Table};
use momac_segment::{Segmenter, Selection, naive, synthetic};
use momac_types::config::SegmentConfig;
use momac_types::msg::CameraBlob;
use momac_types::thesis::VISION_PERIOD_NS;

/// Criterion's group for the segmentation rows.
const GROUP: &str = "segment";
/// Criterion's group for the read-bandwidth rows.
const READ_GROUP: &str = "memory_read";
/// The frame sizes and LED disc radii: the cameras' 640×480, and 1280×720.
const FRAMES: [(u32, u32, f64); 2] = [(640, 480, 12.0), (1280, 720, 18.0)];
/// The DRAM buffer: well beyond the caches (server L3s reach hundreds of MiB).
const DRAM_BYTES: usize = 1 << 30;
/// The DRAM buffer in test mode (a debug build reads it: small, the figure means nothing).
const DRAM_BYTES_TEST: usize = 16 << 20;
/// Criterion settings of the frame rows.
const FRAME_SAMPLES: usize = 20;
const FRAME_WARM_UP: Duration = Duration::from_millis(500);
const FRAME_MEASUREMENT: Duration = Duration::from_millis(1500);
/// Criterion settings of the DRAM rows (≈ 0.1 s per iteration: few, flat samples).
const DRAM_SAMPLES: usize = 10;
const DRAM_WARM_UP: Duration = Duration::from_millis(800);
const DRAM_MEASUREMENT: Duration = Duration::from_secs(3);
/// Centroids of momac and OpenCV must agree this closely, px (both are exact sums of
/// integers divided once; any real difference is a different mask).
#[cfg(feature = "opencv")]
const CENTROID_TOLERANCE_PX: f64 = 1e-9;
/// What the OpenCV row says when the feature is off.
#[cfg(not(feature = "opencv"))]
const OPENCV_NOT_BUILT: &str = "not built (momac-benches feature `opencv` off; \
                                scripts/install-opencv.sh, then --features opencv)";

/// The two read-only kernels: the floor of a pass over a buffer is the faster.
#[derive(Debug, Clone, Copy)]
enum ReadKernel {
    MaxOfBytes,
    SumOfWords,
}

const READ_KERNELS: [ReadKernel; 2] = [ReadKernel::MaxOfBytes, ReadKernel::SumOfWords];

impl ReadKernel {
    fn function(self) -> &'static str {
        match self {
            Self::MaxOfBytes => "max_of_bytes",
            Self::SumOfWords => "sum_of_u64_words",
        }
    }

    fn label(self) -> &'static str {
        match self {
            Self::MaxOfBytes => "max of the bytes",
            Self::SumOfWords => "wrapping sum of the 8-byte words",
        }
    }

    /// Reads every byte of `buffer` once, vectorised; the result depends on every byte.
    fn read(self, buffer: &[u8]) -> u64 {
        match self {
            Self::MaxOfBytes => u64::from(momac_benches::max_of_bytes(buffer)),
            Self::SumOfWords => {
                let words = buffer.chunks_exact(8);
                let tail = words.remainder().iter().map(|&b| u64::from(b)).sum::<u64>();
                words
                    .map(|w| u64::from_ne_bytes(w.try_into().expect("chunks of 8 bytes")))
                    .fold(tail, u64::wrapping_add)
            }
        }
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("segment bench: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    let test_mode = results::test_mode();
    let mut run = CriterionRun::start(criterion_home(), test_mode);
    let mut c = Criterion::default()
        .sample_size(FRAME_SAMPLES)
        .warm_up_time(FRAME_WARM_UP)
        .measurement_time(FRAME_MEASUREMENT)
        .output_directory(run.home())
        .configure_from_args();
    let config = SegmentConfig::default();
    #[cfg(feature = "opencv")]
    let opencv = ocv::Setup::new()?;

    let mut frames = Vec::new();
    for (width, height, radius_px) in FRAMES {
        let frame = Frame::new(&config, width, height, radius_px)?;
        #[cfg(feature = "opencv")]
        frame.check_opencv(&config)?;
        frames.push(frame);
    }

    let mut group = c.benchmark_group(GROUP);
    for frame in &mut frames {
        group.throughput(Throughput::Bytes(frame.image.len() as u64));
        bench_frame(&mut group, &mut run, &config, frame);
        #[cfg(feature = "opencv")]
        bench_opencv(&mut group, &mut run, &config, frame, &opencv)?;
    }
    group.finish();

    let dram = dram_buffer(test_mode);
    let mut group = c.benchmark_group(READ_GROUP);
    for frame in &frames {
        group.throughput(Throughput::Bytes(frame.image.len() as u64));
        for kernel in READ_KERNELS {
            bench(
                &mut group,
                READ_GROUP,
                &mut run,
                kernel.function(),
                &frame.size,
                || kernel.read(black_box(&frame.image)),
            );
        }
    }
    group
        .throughput(Throughput::Bytes(dram.len() as u64))
        .sample_size(DRAM_SAMPLES)
        .warm_up_time(DRAM_WARM_UP)
        .measurement_time(DRAM_MEASUREMENT)
        .sampling_mode(SamplingMode::Flat);
    for kernel in READ_KERNELS {
        bench(
            &mut group,
            READ_GROUP,
            &mut run,
            kernel.function(),
            &dram_label(&dram),
            || kernel.read(black_box(&dram)),
        );
    }
    group.finish();
    c.final_summary();

    if !run.any_ran() {
        println!("segment bench: no benchmark ran (--list, or a filter): no tables written");
        return Ok(());
    }
    let bandwidth = Bandwidth::read(&run, &frames, &dram)?;
    let mut tables = Vec::new();
    for frame in &frames {
        #[cfg(feature = "opencv")]
        let opencv_rows = opencv.rows(&run, frame)?;
        #[cfg(not(feature = "opencv"))]
        let opencv_rows = Vec::new();
        let mut table = frame_table(&run, &config, frame, &bandwidth, &opencv_rows)?;
        #[cfg(feature = "opencv")]
        table.notes.push(opencv.note(config.threshold()));
        if test_mode {
            table.notes.push(TEST_MODE_NOTE.into());
        }
        tables.push(table);
    }
    tables.push(bandwidth.table(test_mode));
    results::write(&Results {
        benchmark: "segment".into(),
        test_mode,
        tables,
    })
    .context("writing the results")?;
    Ok(())
}

/// Benchmarks `routine` (one iteration per call) as `<group_name>/<function>/<parameter>`
/// in `group`, and records it in `run` if criterion ran it (a filter may skip it).
fn bench<R>(
    group: &mut BenchmarkGroup<'_, WallTime>,
    group_name: &'static str,
    run: &mut CriterionRun,
    function: &'static str,
    parameter: &str,
    mut routine: impl FnMut() -> R,
) {
    let mut ran = false;
    group.bench_function(BenchmarkId::new(function, parameter), |b| {
        ran = true;
        b.iter(&mut routine)
    });
    if ran {
        run.ran(
            &BenchId::with_parameter(group_name, function, parameter),
            routine,
        );
    }
}

/// One frame size: the LED frame, its all-bright counterpart, and momac's result on it.
struct Frame {
    width: u32,
    height: u32,
    radius_px: f64,
    /// `640x480`: criterion's parameter.
    size: String,
    image: Vec<u8>,
    bright: Vec<u8>,
    /// A cluttered room with the LED ([`synthetic::cluttered`]), same size.
    clutter: Vec<u8>,
    segmenter: Segmenter,
    /// The same segmenter with the default selection, `scored`.
    scored: Segmenter,
    /// What the fused pass finds on `image` (the reference for the other implementations).
    blob: CameraBlob,
}

impl Frame {
    /// Builds the frame and checks that the fused pass sees the LED and that the naive
    /// two-pass version finds exactly the same blob.
    fn new(config: &SegmentConfig, width: u32, height: u32, radius_px: f64) -> Result<Self> {
        let (w, h) = (width as usize, height as usize);
        let image = led_frame(w, h, radius_px);
        let mut segmenter = Segmenter::new(config, width, height, width)
            .with_context(|| format!("segmenter for {width}x{height}"))?;
        let blob = segmenter
            .step(&image)
            .context("fused pass on the LED frame")?;
        ensure!(
            blob.is_seen(),
            "{width}x{height}: the fused pass does not see the LED"
        );
        let naive = naive::segment(&image, w, h, w, config.threshold(), config.min_area_px());
        ensure!(
            naive == blob,
            "{width}x{height}: naive two-pass {naive:?} differs from the fused pass {blob:?}"
        );
        let scene = synthetic::cluttered(CLUTTER_SEED, width, height, 0.5 * radius_px);
        let mut scored = segmenter.clone();
        scored.set_selection(Selection::Scored);
        let on_clutter = scored.clone().step(&scene.image)?;
        ensure!(
            on_clutter.is_seen()
                && (on_clutter.centroid_u_px - scene.led_u_px)
                    .hypot(on_clutter.centroid_v_px - scene.led_v_px)
                    < 1.5,
            "{width}x{height}: the scored selection misses the LED of the cluttered frame"
        );
        ensure!(
            scored.clone().step(&image)? == blob,
            "{width}x{height}: scored and global differ on the one-LED frame"
        );
        Ok(Self {
            width,
            height,
            radius_px,
            size: format!("{width}x{height}"),
            bright: vec![255u8; image.len()],
            clutter: scene.image,
            image,
            segmenter,
            scored,
            blob,
        })
    }

    /// `640×480`, for titles.
    fn label(&self) -> String {
        format!("{}×{}", self.width, self.height)
    }

    fn has_bright_row(&self) -> bool {
        self.width == FRAMES[0].0
    }
}

/// The seed of the cluttered frame (a window, lamps, glints, a gradient: see
/// `momac_segment::synthetic`).
const CLUTTER_SEED: u64 = 10_003;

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

/// The momac rows of one frame size: fused, naive two-pass, fused all-bright (640×480).
fn bench_frame(
    group: &mut BenchmarkGroup<'_, WallTime>,
    run: &mut CriterionRun,
    config: &SegmentConfig,
    frame: &mut Frame,
) {
    let (w, h) = (frame.width as usize, frame.height as usize);
    let has_bright_row = frame.has_bright_row();
    let Frame {
        image,
        bright,
        clutter,
        segmenter,
        scored,
        size,
        ..
    } = frame;
    bench(group, GROUP, run, "fused", size, || {
        segmenter.step(black_box(image)).expect("frame fits")
    });
    bench(group, GROUP, run, "naive_two_pass", size, || {
        naive::segment(
            black_box(image),
            w,
            h,
            w,
            config.threshold(),
            config.min_area_px(),
        )
    });
    if has_bright_row {
        bench(group, GROUP, run, "fused_all_bright", size, || {
            segmenter.step(black_box(bright)).expect("frame fits")
        });
        bench(group, GROUP, run, "scored", size, || {
            scored.step(black_box(image)).expect("frame fits")
        });
        bench(group, GROUP, run, "fused_cluttered", size, || {
            segmenter.step(black_box(clutter)).expect("frame fits")
        });
        bench(group, GROUP, run, "scored_cluttered", size, || {
            scored.step(black_box(clutter)).expect("frame fits")
        });
    }
}

/// The OpenCV rows of one frame size: 1 thread, then OpenCV's default thread count.
#[cfg(feature = "opencv")]
fn bench_opencv(
    group: &mut BenchmarkGroup<'_, WallTime>,
    run: &mut CriterionRun,
    config: &SegmentConfig,
    frame: &Frame,
    setup: &ocv::Setup,
) -> Result<()> {
    for case in setup.cases() {
        ocv::set_threads(case.threads)?;
        let mut pass = ocv::Pass::new(
            &frame.image,
            frame.width,
            frame.height,
            config.threshold(),
            case.variant,
        )?;
        bench(group, GROUP, run, case.function(), &frame.size, || {
            pass.run().expect("OpenCV threshold + moments")
        });
    }
    ocv::set_threads(1)
}

/// The big buffer of the DRAM rows, every page written (so that reading it reads memory, not
/// the shared zero page).
fn dram_buffer(test_mode: bool) -> Vec<u8> {
    let bytes = if test_mode {
        DRAM_BYTES_TEST
    } else {
        DRAM_BYTES
    };
    vec![0x5a; bytes]
}

/// `1GiB`: criterion's parameter of the DRAM rows.
fn dram_label(dram: &[u8]) -> String {
    format!("{}MiB", dram.len() >> 20)
}

/// The read-only figures of one buffer: time per pass of each kernel, ns (`None`: not run).
struct ReadFigures {
    label: String,
    bytes: usize,
    ns: [Option<f64>; 2],
}

impl ReadFigures {
    fn read(run: &CriterionRun, label: String, parameter: &str, bytes: usize) -> Result<Self> {
        let mut ns = [None; 2];
        for (slot, kernel) in ns.iter_mut().zip(READ_KERNELS) {
            *slot = run.median_ns(&BenchId::with_parameter(
                READ_GROUP,
                kernel.function(),
                parameter,
            ))?;
        }
        Ok(Self { label, bytes, ns })
    }

    /// The faster kernel and its time, ns.
    fn floor(&self) -> Option<(ReadKernel, f64)> {
        READ_KERNELS
            .into_iter()
            .zip(self.ns)
            .filter_map(|(k, ns)| Some((k, ns?)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    fn gb_s(&self, ns: f64) -> f64 {
        self.bytes as f64 / ns
    }
}

/// Every read-bandwidth figure of the run: each frame's buffer, and DRAM.
struct Bandwidth {
    frames: Vec<ReadFigures>,
    dram: ReadFigures,
}

impl Bandwidth {
    fn read(run: &CriterionRun, frames: &[Frame], dram: &[u8]) -> Result<Self> {
        let frames = frames
            .iter()
            .map(|f| {
                let label = format!("{} frame (cache-resident)", f.label());
                ReadFigures::read(run, label, &f.size, f.image.len())
            })
            .collect::<Result<_>>()?;
        let what = if dram.len() >= DRAM_BYTES {
            "DRAM"
        } else {
            "--test stand-in for DRAM"
        };
        let label = format!("{} MiB buffer ({what})", dram.len() >> 20);
        let dram = ReadFigures::read(run, label, &dram_label(dram), dram.len())?;
        Ok(Self { frames, dram })
    }

    /// The DRAM read bandwidth, GB/s.
    fn dram_gb_s(&self) -> Option<f64> {
        self.dram.floor().map(|(_, ns)| self.dram.gb_s(ns))
    }

    fn table(&self, test_mode: bool) -> Table {
        let rows = self
            .frames
            .iter()
            .chain([&self.dram])
            .map(|f| {
                let mut row = vec![f.label.clone(), f.bytes.to_string()];
                row.extend(f.ns.map(|ns| ns.map_or_else(not_run, |ns| gb_s(f.gb_s(ns)))));
                row.push(f.floor().map_or_else(not_run, |(k, _)| k.label().into()));
                row
            })
            .collect();
        let mut notes = vec![
            format!(
                "criterion median; frame buffers: {FRAME_SAMPLES} samples after \
                 {FRAME_WARM_UP:?} warm-up over {FRAME_MEASUREMENT:?}, the same buffer read at \
                 every iteration (it stays in cache); DRAM: {DRAM_SAMPLES} flat samples over \
                 {DRAM_MEASUREMENT:?}, one buffer allocated and written once before timing"
            ),
            "GB/s = bytes read / time per pass (10⁹ bytes/s); both kernels are plain safe Rust \
             iterators that the compiler vectorises; the faster one is the floor the \
             segmentation tables compare with"
                .into(),
            machine(),
        ];
        if test_mode {
            notes.push(TEST_MODE_NOTE.into());
        }
        Table {
            title:
                "memory read bandwidth in the same run (the floor of any pass over a frame), GB/s"
                    .into(),
            columns: [
                "buffer",
                "bytes",
                "max of bytes GB/s",
                "sum of u64 words GB/s",
                "floor (faster kernel)",
            ]
            .map(String::from)
            .to_vec(),
            rows,
            notes,
        }
    }
}

/// An OpenCV row: its label, and the time per frame, ns (`None`: a filter skipped it).
type OpenCvRow = (String, Option<f64>);

/// The columns of a frame table.
const FRAME_COLUMNS: [&str; 7] = [
    "implementation",
    "ns/frame",
    "GB/s",
    "share of read bandwidth on this buffer",
    "share of DRAM read bandwidth",
    "ratio to fused",
    "frame time / thesis vision period (180 ms)",
];

const TEST_MODE_NOTE: &str = "--test run: a quick timing of a few calls (median of 5 batches \
                              of about 2 ms, often in a debug build) instead of criterion's \
                              measurement; the figures mean nothing";

fn frame_table(
    run: &CriterionRun,
    config: &SegmentConfig,
    frame: &Frame,
    bandwidth: &Bandwidth,
    opencv_rows: &[OpenCvRow],
) -> Result<Table> {
    let median =
        |function: &str| run.median_ns(&BenchId::with_parameter(GROUP, function, &frame.size));
    let bytes = frame.image.len() as f64;
    let fused_ns = median("fused")?;
    let read = bandwidth
        .frames
        .iter()
        .find(|f| f.bytes == frame.image.len())
        .and_then(ReadFigures::floor);
    let dram_gb_s = bandwidth.dram_gb_s();
    let row = |label: String, ns: Option<f64>| -> Vec<String> {
        let Some(ns) = ns else {
            return text_row(label, "not run");
        };
        let this_gb_s = bytes / ns;
        vec![
            label,
            format!("{ns:.0}"),
            gb_s(this_gb_s),
            read.map_or_else(not_run, |(_, read_ns)| percent(read_ns / ns)),
            dram_gb_s.map_or_else(not_run, |d| percent(this_gb_s / d)),
            fused_ns.map_or_else(not_run, |f| format!("{:.2}×", ns / f)),
            results::share_of(ns, VISION_PERIOD_NS),
        ]
    };

    let mut rows = vec![row(
        "momac fused single pass (Segmenter::step)".into(),
        fused_ns,
    )];
    if frame.has_bright_row() {
        rows.push(row(
            "momac fused, all-bright frame (worst case)".into(),
            median("fused_all_bright")?,
        ));
        rows.push(row(
            "momac scored selection (the default), same frame".into(),
            median("scored")?,
        ));
        rows.push(row(
            "momac fused (global, the thesis's), cluttered frame".into(),
            median("fused_cluttered")?,
        ));
        rows.push(row(
            "momac scored selection, cluttered frame".into(),
            median("scored_cluttered")?,
        ));
    }
    rows.push(row(
        "naive two-pass (naive::segment: mask image, then moments)".into(),
        median("naive_two_pass")?,
    ));
    rows.extend(
        opencv_rows
            .iter()
            .map(|(label, ns)| row(label.clone(), *ns)),
    );
    #[cfg(not(feature = "opencv"))]
    rows.push(text_row(
        "OpenCV threshold + moments (1 thread)".into(),
        OPENCV_NOT_BUILT,
    ));
    let read_label = read.map_or("read-only pass, same buffer".into(), |(k, _)| {
        format!("read-only pass, same buffer ({})", k.label())
    });
    rows.push(row(read_label, read.map(|(_, ns)| ns)));
    rows.push(results::thesis_row(
        "thesis: vision period 180 ms",
        FRAME_COLUMNS.len(),
        "100 %",
    ));

    let bright_px = frame.blob.m00;
    let mut notes = vec![
        format!(
            "criterion median of {FRAME_SAMPLES} samples ({FRAME_WARM_UP:?} warm-up, \
             {FRAME_MEASUREMENT:?} measurement) per row; every iteration processes the same \
             {} bytes again, so the frame stays cache-resident: 'share of read bandwidth on this \
             buffer' compares with reading every byte of that cached frame, 'share of DRAM read \
             bandwidth' with the same read over a buffer larger than the caches (table below)",
            frame.image.len()
        ),
        format!(
            "frame: mono8 {}, xorshift noise in 0..=40 and one LED disc of radius {} px at 255 \
             ({bright_px} bright pixels); threshold {} (pixels strictly brighter count), \
             min_area_px {}; the naive two-pass result is checked equal to the fused one",
            frame.label(),
            frame.radius_px,
            config.threshold(),
            config.min_area_px(),
        ),
        "all-bright: every pixel 255, so every 64-byte chunk pays the masked sums instead of \
         one vectorised max"
            .into(),
        "ratio to fused: time / the fused pass's time; frame time / 180 ms: the time per frame \
         as a share of the thesis's vision period"
            .into(),
    ];
    if frame.has_bright_row() {
        notes.push(format!(
            "scored: the default selection (`selection = \"scored\"`), which after the first \
             frame searches the tracking window around the previous blob first, as in operation; \
             cluttered frame: momac_segment::synthetic::cluttered(seed {CLUTTER_SEED}) — an \
             illumination gradient, a window, lamps, floor glints and an LED of radius {} px, \
             which the scored selection is checked to find",
            0.5 * frame.radius_px
        ));
    }
    Ok(Table {
        title: format!(
            "segmentation (threshold + moments), {} mono8 frame: time per frame",
            frame.label()
        ),
        columns: FRAME_COLUMNS.map(String::from).to_vec(),
        rows,
        notes,
    })
}

/// A row with `text` in the first figure column and dashes in the others.
fn text_row(label: String, text: &str) -> Vec<String> {
    let mut row = vec![label, text.to_owned()];
    row.resize(FRAME_COLUMNS.len(), "–".to_owned());
    row
}

fn not_run() -> String {
    "not run".into()
}

fn gb_s(value: f64) -> String {
    if value >= 10.0 {
        format!("{value:.1}")
    } else {
        format!("{value:.2}")
    }
}

fn percent(ratio: f64) -> String {
    format!("{:.0} %", 100.0 * ratio)
}

/// "machine: <CPU model>, N CPUs".
fn machine() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, m)| m.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("machine: {model}, {cpus} CPU(s)")
}

/// OpenCV's side: the Mat wrapping the frame, the check against momac, the thread setting.
#[cfg(feature = "opencv")]
mod ocv {
    use anyhow::{Context, Result, ensure};
    use momac_benches::criterion_estimates::{BenchId, CriterionRun};
    use momac_segment::Segmenter;
    use momac_types::config::SegmentConfig;
    use opencv::boxed_ref::BoxedRef;
    use opencv::core::{self, Mat, Moments};
    use opencv::imgproc;
    use opencv::prelude::*;

    use super::{CENTROID_TOLERANCE_PX, Frame, GROUP, OpenCvRow};

    /// How the moments are taken.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Variant {
        /// `threshold(maxval = 255)`, then `moments(binaryImage = true)`: the textbook calls
        /// (the thesis's `cvThreshold` + `cvMoments`).
        BinaryImage,
        /// `threshold(maxval = 1)`, then `moments(binaryImage = false)`: the same moments of
        /// a 0/1 mask without OpenCV's per-tile binarisation (much faster in OpenCV 4.6).
        UnitMask,
    }

    /// One OpenCV row: a variant at a thread count.
    #[derive(Debug, Clone, Copy)]
    pub struct Case {
        pub variant: Variant,
        pub threads: i32,
    }

    impl Case {
        /// Criterion's function name.
        pub fn function(self) -> &'static str {
            match (self.variant, self.threads) {
                (Variant::BinaryImage, 1) => "opencv_1_thread",
                (Variant::BinaryImage, _) => "opencv_default_threads",
                (Variant::UnitMask, 1) => "opencv_unit_mask_1_thread",
                (Variant::UnitMask, _) => "opencv_unit_mask_default_threads",
            }
        }

        pub fn label(self) -> String {
            let calls = match self.variant {
                Variant::BinaryImage => "threshold + moments(binaryImage = true)",
                Variant::UnitMask => "threshold(maxval = 1) + moments(binaryImage = false)",
            };
            let threads = if self.threads == 1 {
                "1 thread".to_owned()
            } else {
                format!("{} threads, OpenCV's default", self.threads)
            };
            format!("OpenCV {calls} ({threads})")
        }
    }

    /// OpenCV's threading, read before the bench changes it.
    pub struct Setup {
        default_threads: i32,
        parallel_framework: String,
    }

    impl Setup {
        pub fn new() -> Result<Self> {
            let default_threads = core::get_num_threads().context("cv::getNumThreads")?;
            let info = core::get_build_information().context("cv::getBuildInformation")?;
            let parallel_framework = info
                .lines()
                .find_map(|l| l.trim().strip_prefix("Parallel framework:"))
                .map_or_else(|| "unknown".to_owned(), |f| f.trim().to_owned());
            set_threads(1)?;
            Ok(Self {
                default_threads,
                parallel_framework,
            })
        }

        /// The rows: the textbook calls with 1 thread and (if more) the default, then the
        /// unit-mask variant with 1 thread.
        pub fn cases(&self) -> Vec<Case> {
            let mut cases = vec![Case {
                variant: Variant::BinaryImage,
                threads: 1,
            }];
            if self.default_threads > 1 {
                cases.push(Case {
                    variant: Variant::BinaryImage,
                    threads: self.default_threads,
                });
            }
            cases.push(Case {
                variant: Variant::UnitMask,
                threads: 1,
            });
            cases
        }

        pub fn rows(&self, run: &CriterionRun, frame: &Frame) -> Result<Vec<OpenCvRow>> {
            self.cases()
                .into_iter()
                .map(|case| {
                    let id = BenchId::with_parameter(GROUP, case.function(), &frame.size);
                    Ok((case.label(), run.median_ns(&id)?))
                })
                .collect()
        }

        /// How the OpenCV rows were measured.
        pub fn note(&self, threshold: u8) -> String {
            format!(
                "OpenCV {}: cv::threshold(THRESH_BINARY, thresh = {threshold}: dst = src > \
                 {threshold} ? maxval : 0, the same mask as momac's) into a mask Mat allocated \
                 once, then cv::moments of the mask; the source Mat wraps the frame's bytes (no \
                 copy). Checked before timing, for both variants, on this frame and on a ramp of \
                 every grey level (which tells > from >=): OpenCV's area equals momac's m00 \
                 and its centroid (m10/m00, m01/m00) is within {CENTROID_TOLERANCE_PX:e} px \
                 of momac's. cv::setNumThreads(1) for the 1-thread rows; OpenCV's default is {} \
                 threads (parallel framework: {})",
                core::CV_VERSION,
                self.default_threads,
                self.parallel_framework,
            )
        }
    }

    pub fn set_threads(threads: i32) -> Result<()> {
        core::set_num_threads(threads).with_context(|| format!("cv::setNumThreads({threads})"))
    }

    /// `cv::threshold` (THRESH_BINARY) into a mask allocated once, then `cv::moments` of the
    /// mask; the source Mat wraps the frame's bytes without a copy.
    pub struct Pass<'a> {
        source: BoxedRef<'a, Mat>,
        mask: Mat,
        /// `cv::threshold` sets `dst = src > thresh`: momac's threshold as is.
        thresh: f64,
        variant: Variant,
    }

    impl<'a> Pass<'a> {
        pub fn new(
            image: &'a [u8],
            width: u32,
            height: u32,
            threshold: u8,
            variant: Variant,
        ) -> Result<Self> {
            let (cols, rows) = (i32::try_from(width)?, i32::try_from(height)?);
            let source = Mat::new_rows_cols_with_data::<u8>(rows, cols, image)
                .with_context(|| format!("wrapping the {width}x{height} frame in a Mat"))?;
            ensure!(
                source.data() == image.as_ptr(),
                "the Mat copied the frame instead of wrapping it"
            );
            let mut pass = Self {
                source,
                mask: Mat::default(),
                thresh: f64::from(threshold),
                variant,
            };
            pass.run().context("OpenCV threshold + moments")?; // allocates the mask
            Ok(pass)
        }

        pub fn run(&mut self) -> opencv::Result<Moments> {
            let (maxval, binary_image) = match self.variant {
                Variant::BinaryImage => (255.0, true),
                Variant::UnitMask => (1.0, false),
            };
            imgproc::threshold(
                &self.source,
                &mut self.mask,
                self.thresh,
                maxval,
                imgproc::THRESH_BINARY,
            )?;
            imgproc::moments(&self.mask, binary_image)
        }
    }

    impl Frame {
        /// OpenCV's area and centroid must be momac's, for both variants, on this frame and on
        /// a ramp holding every grey level (where `>` and `>=` give different masks, which the
        /// LED frame, without a pixel at the threshold, cannot tell apart): then the rows
        /// compare implementations of the same thing.
        pub fn check_opencv(&self, config: &SegmentConfig) -> Result<()> {
            let ramp: Vec<u8> = (0..self.image.len()).map(|i| (i % 251) as u8).collect();
            let ramp_blob = Segmenter::new(config, self.width, self.height, self.width)?
                .step(&ramp)
                .context("fused pass on the ramp")?;
            for (what, image, b) in [
                ("LED frame", &self.image, &self.blob),
                ("ramp", &ramp, &ramp_blob),
            ] {
                for variant in [Variant::BinaryImage, Variant::UnitMask] {
                    let m = Pass::new(image, self.width, self.height, config.threshold(), variant)?
                        .run()
                        .context("OpenCV threshold + moments")?;
                    let at = format!("{} {what}, {variant:?}", self.size);
                    ensure!(
                        b.is_seen() && m.m00 == b.m00,
                        "{at}: OpenCV's area {} px differs from momac's {} px",
                        m.m00,
                        b.m00
                    );
                    let (u, v) = (m.m10 / m.m00, m.m01 / m.m00);
                    ensure!(
                        (u - b.centroid_u_px).abs() <= CENTROID_TOLERANCE_PX
                            && (v - b.centroid_v_px).abs() <= CENTROID_TOLERANCE_PX,
                        "{at}: OpenCV's centroid ({u}, {v}) px differs from momac's ({}, {}) px \
                         by more than {CENTROID_TOLERANCE_PX:e} px",
                        b.centroid_u_px,
                        b.centroid_v_px
                    );
                }
            }
            Ok(())
        }
    }
}
