//! `recorder`: taps every channel of the pipeline into MCAP session files.
//!
//! Subscribes to the stereo frames and every state channel with the channels' own QoS (safe
//! overflow: a publisher never waits for the recorder), turns each sample into MCAP records
//! (`momac_recording_schema::tap`: images as `foxglove.RawImage`, state as JSON-schema messages, the
//! frame tree and scene for Foxglove's 3D panel) and hands them to a writer thread
//! (`momac_recording_file::sink`) that compresses and writes them. What it could not record — gaps
//! in a publisher's `publish_seq`, its own queue full — is counted per channel, logged, and
//! written to `/recorder/missed`.
//!
//! Selection (`--topics`, `--exclude`, `--max-hz`) leaves topics or messages out by choice:
//! counted apart from what was missed, and named in the `momac.selection` metadata record.
//! The black box (`--snapshot-s`) keeps the last seconds in RAM instead of writing
//! continuously, and writes `snapshot-NNN.mcap` when asked (`recorder/snapshot`: launch on a
//! crash, a give-up or a failed run; `momac snapshot`; the live view) or sent SIGUSR1. Below
//! `--min-free-mb` of free space, or on a full disk, the recorder stops writing (the file
//! closed cleanly, or left readable to its last chunk), keeps counting what it misses, and
//! writes again in a new file once the space is back.
//!
//! Crash safety: the writer flushes at least every `--flush-ms`, so a `kill -9` loses at most
//! that much; on its next start the recorder writes a new file at once and, on a thread,
//! makes the files a crash cut short whole again (`momac recover` does the same by hand).
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM), 2 bad configuration or arguments, 1 runtime
//! failure (the disk failed: launch restarts it into a new file).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use momac_harness::wake_queue;
use momac_harness::{ConfigArgs, Interest, Process, ProcessOptions, Wake, monotonic_ns};
use momac_recording_file::sink::Sink;
use momac_recording_file::store::{BlackBox, Continuous, SinkEvent, SnapshotAsk, Store};
use momac_recording_file::writer::{ChannelId, Compression, Recording, WriterOptions};
use momac_recording_schema::clock::EpochClock;
use momac_recording_schema::tap::{self, Tap};
use momac_recording_schema::topics;
use momac_types::config::Config;
use momac_types::msg::{RecorderProgress, SnapshotRequest, SnapshotTrigger};
use tracing::{info, warn};

mod metadata;
mod recorder;
mod selection;
mod settings;
mod usr1;

use metadata::MetadataSources;
use momac_recorder::channels::Channels;
use recorder::Recorder;
use selection::Selection;
use settings::Rotation;

/// `--flatten-grey`'s default: the span of the sim's sensor noise (±6 grey levels) with
/// room for a gradient, a real camera's σ ≈ 3 (8×8 samples span ≈ 4.7σ).
const DEFAULT_FLATTEN_GREY: u8 = 16;

/// Records every channel into MCAP files.
#[derive(Parser, Debug)]
#[command(name = "recorder", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessOptions,
    /// Reads every file of the folder into the recording's metadata, and robot.toml / rig.toml
    /// for the 3D scene.
    #[command(flatten)]
    config: ConfigArgs,
    /// Folder of the recording files (`recording-000.mcap`, …). Default: `SESSION/recording`
    /// with `--session`, else `./recording`.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Chunk compression: lz4 (the default), zstd or none. Measured on camera images in
    /// BENCHMARKS.md ("recorder compression"): lz4 on flattened images (--flatten-grey) is
    /// the cheapest and smallest; zstd halves exact ones (--flatten-grey 0).
    #[arg(long, default_value_t = Compression::default())]
    compression: Compression,
    /// The codec's level: zstd 1–22 (1: the fastest, the default), lz4 0–12; 0: the codec's
    /// own default.
    #[arg(long, default_value_t = WriterOptions::DEFAULT_COMPRESSION_LEVEL,
          value_parser = clap::value_parser!(u32).range(0..=22))]
    compression_level: u32,
    /// Store every 8×8 image block that spans at most this many grey levels and holds no
    /// pixel above the segmentation threshold as its mean: a dark background's sensor noise,
    /// which no lossless codec compresses (BENCHMARKS.md, "recorder compression"). A pixel
    /// moves by at most this; every pixel segment can see stays exact, so a replay finds what
    /// the live run found. 0: every pixel exact.
    #[arg(long, default_value_t = DEFAULT_FLATTEN_GREY)]
    flatten_grey: u8,
    /// Threads that compress chunks beside the writer thread (zstd; 0: the writer compresses).
    /// They move the work to another core; they do not make it less.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=8))]
    compression_threads: u32,
    /// A chunk ends once it holds this many MB of messages (what a reader decompresses to
    /// reach one message; what a crash can cut short is bounded by --flush-ms instead).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(1..=256))]
    chunk_mb: u64,
    /// Flush to the OS at least this often: what a crash can lose, ms.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(10..=10_000))]
    flush_ms: u64,
    /// Start a new file when the current one reaches this many MB (0: never).
    #[arg(long, default_value_t = 0)]
    rotate_mb: u64,
    /// Start a new file after this many seconds (0: never).
    #[arg(long, default_value_t = 0)]
    rotate_s: u64,
    /// Bytes of encoded messages that may wait for the disk, MB; beyond it messages are
    /// counted as missed instead of queued.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..=4096))]
    queue_mb: u64,
    /// The frame tree and scene (`/tf`, `/scene`) at most this often, ms.
    #[arg(long, default_value_t = 50)]
    tf_period_ms: u64,
    /// Record only the topics matching these globs (repeat, or separate with commas;
    /// default: every topic), e.g. `--topics '/camera/*,/control/*'`.
    #[arg(long, value_name = "GLOB", value_delimiter = ',')]
    topics: Vec<String>,
    /// Leave out the topics matching these globs (repeat, or separate with commas), e.g.
    /// `--exclude '/camera/right/*'`.
    #[arg(long, value_name = "GLOB", value_delimiter = ',')]
    exclude: Vec<String>,
    /// At most HZ messages a second on the topics matching GLOB (repeat; the first match
    /// counts), e.g. `--max-hz '/camera/*=5'`. Give both cameras the same rate (one glob
    /// does): a replay needs both images of a frame.
    #[arg(long, value_name = "GLOB=HZ")]
    max_hz: Vec<String>,
    /// Black box: keep the last this many seconds of every channel in RAM instead of writing
    /// continuously, and write them to `snapshot-NNN.mcap` when asked (a crash, a failed run,
    /// `momac snapshot`, the live view, SIGUSR1).
    #[arg(long, value_name = "S", value_parser = clap::value_parser!(u64).range(1..=3600))]
    snapshot_s: Option<u64>,
    /// The black box's RAM, MB (its messages uncompressed: 2 × 30 fps of 640×480 is 18 MB/s);
    /// beyond it the oldest go first, whatever --snapshot-s says.
    #[arg(long, default_value_t = 512, value_parser = clap::value_parser!(u64).range(1..=65536))]
    snapshot_mb: u64,
    /// Stop writing (closing the file cleanly) when the recording's file system has less
    /// than this many MB free, and write again in a new file once it has this much plus a
    /// tenth (at least 16 MB) more; 0: no guard.
    #[arg(long, default_value_t = 1024)]
    min_free_mb: u64,
    /// The launch file of the run, recorded in the metadata. Default: the copy launch puts
    /// in the session folder (`SESSION/launch.toml`).
    #[arg(long, value_name = "FILE")]
    launch_file: Option<PathBuf>,
}

fn main() -> ExitCode {
    // Before any thread starts, so that every thread inherits SIGUSR1 blocked and the signal
    // only ever reaches the loop's signalfd.
    let usr1 = usr1::block();
    momac_harness::init_logging();
    let args = Args::parse();
    let opts = args.process.clone().named("recorder");
    // The selection is checked with the configuration: a bad glob exits 2 (and
    // --check-config says so) instead of being restarted.
    let load = || -> Result<(Config, Selection)> {
        let config = Config::load(&args.config.paths()).map_err(anyhow::Error::from)?;
        let selection = Selection::parse(&args.topics, &args.exclude, &args.max_hz)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok((config, selection))
    };
    momac_harness::exit_code_for(opts, load(), |opts, (c, s)| run(&args, opts, c, s, usr1))
}

fn run(
    args: &Args,
    opts: ProcessOptions,
    config: Config,
    mut selection: Selection,
    usr1: std::io::Result<usr1::Usr1>,
) -> Result<()> {
    let out = settings::out_dir(args.out.as_deref(), opts.session.as_deref());
    let clock = EpochClock::read(monotonic_ns());
    let mut writer = settings::writer_options(
        &out,
        args.compression,
        Duration::from_millis(args.flush_ms),
        Rotation {
            after_mb: args.rotate_mb,
            after_s: args.rotate_s,
        },
    );
    writer.compression_level = args.compression_level;
    writer.compression_threads = args.compression_threads;
    writer.chunk_bytes = args.chunk_mb << 20;
    let mut metadata = metadata::metadata(&MetadataSources {
        config_dir: &args.config.dir,
        timing_file: args.config.timing.as_deref(),
        launch_file: args.launch_file.as_deref(),
        session: opts.session.as_deref(),
        epoch_minus_monotonic_ns: clock.offset_ns(),
    });
    metadata.push((topics::METADATA_SELECTION.to_owned(), selection.metadata()));
    let tap = Tap::new(clock, &config, args.tf_period_ms * 1_000_000)
        .with_flatten(args.flatten_grey, &config);
    metadata.push((topics::METADATA_IMAGES.to_owned(), tap.flatten().metadata()));
    info!("recorder: images: {}", tap.flatten().metadata()["rule"]);
    let left_out = selection.left_out(&topics::ALL);
    if !left_out.is_empty() {
        info!("recorder: leaving out by choice: {}", left_out.join(", "));
    }
    let frame_header = ChannelId(tap::channel_index(&topics::STEREO_FRAME));
    let (store, current) = match args.snapshot_s {
        None => {
            let recording = Recording::create(writer, tap::channel_specs(), metadata)
                .with_context(|| format!("recorder: creating a recording in {}", out.display()))?;
            info!(
                "recorder: writing {} ({} level {}, {} MB chunks, flush every {} ms)",
                recording.current_path().display(),
                args.compression,
                args.compression_level,
                args.chunk_mb,
                args.flush_ms
            );
            let current = recording.current_path().to_owned();
            let store =
                Store::Continuous(Box::new(Continuous::new(recording, args.min_free_mb << 20)));
            (store, current)
        }
        Some(s) => {
            std::fs::create_dir_all(&out)
                .with_context(|| format!("recorder: creating {}", out.display()))?;
            info!(
                "recorder: black box: the last {s} s (at most {} MB) in RAM; snapshots go to {}/snapshot-NNN.mcap",
                args.snapshot_mb,
                out.display()
            );
            let store = Store::BlackBox(Box::new(BlackBox::new(
                Duration::from_secs(s),
                args.snapshot_mb << 20,
                writer,
                tap::channel_specs(),
                metadata,
                frame_header,
            )));
            (store, out.join("snapshot-in-progress"))
        }
    };
    let recovery = spawn_recovery(&out, &current)?;

    let process = Process::start(opts)?;
    let channels = Channels::open(&process)?;
    let progress = process.publisher::<RecorderProgress>()?;
    // Only a black box listens for snapshot requests: launch waits for the file a request
    // asks for, and a recorder that writes continuously writes none.
    let snapshots = match args.snapshot_s {
        Some(_) => Some(process.subscriber::<SnapshotRequest>()?),
        None => None,
    };
    let (outbox, inbox) = wake_queue::queue::<Option<SinkEvent>>()
        .context("recorder: creating the writer's event queue")?;
    let usr1 = match usr1 {
        Ok(u) => Some(u),
        Err(e) => {
            warn!("recorder: SIGUSR1 cannot ask for a snapshot: {e}");
            None
        }
    };
    let stats = process.stats();
    let mut lp = process.event_loop();
    let watched = channels.watch(&mut lp);
    let snapshot_token = snapshots.as_ref().map(|s| lp.watch(s, None));
    let events_token = lp.watch_fd(inbox.fd(), Interest::Readable);
    let usr1_token = usr1
        .as_ref()
        .map(|u| lp.watch_fd(u.fd(), Interest::Readable));
    let flush = lp.every(Duration::from_millis(args.flush_ms));
    let report = lp.every(process.stats_period());
    // The writer says each frame it took in only while someone reads the progress (a replay
    // at --rate max): otherwise that would be a wake of this loop per frame for nothing.
    let want_progress = Arc::new(AtomicBool::new(false));
    let sink = Sink::start(store, args.queue_mb << 20, frame_header, {
        let want_progress = want_progress.clone();
        Box::new(move |e| {
            if e.is_some() || want_progress.load(Ordering::Relaxed) {
                outbox.send(e);
            }
        })
    });
    let mut rec = Recorder::new(tap, sink, selection);
    let mut last_progress = 0;
    let black_box = args.snapshot_s.is_some();
    process.ready()?;
    let exit = lp.run(|lp, wake| {
        let before = monotonic_ns();
        // Before the frame is handed on, so the writer reports it to a reader that has just
        // come (a shared-memory read, no system call).
        want_progress.store(progress.subscriber_count() > 0, Ordering::Relaxed);
        match wake {
            Wake::Message(t) if channels.deliver_woken(&watched, t, &mut rec)? => {}
            Wake::Message(t) if Some(t) == snapshot_token => {
                if let Some(s) = &snapshots {
                    s.drain(|r| ask_snapshot(&mut rec, r));
                }
                return Ok(());
            }
            Wake::Readable(t) if t == events_token => {
                for e in inbox.drain() {
                    on_sink_event(&mut rec, e, lp.now_ns())?;
                }
                let seq = rec.sink().last_frame_seq();
                if seq != last_progress {
                    last_progress = seq;
                    let mut p = rec.progress(lp.now_ns());
                    p.last_frame_seq = seq;
                    progress.publish(&p)?;
                }
                return Ok(());
            }
            Wake::Readable(t) if Some(t) == usr1_token => {
                if let Some(u) = &usr1 {
                    u.drain();
                }
                if black_box {
                    info!("recorder: SIGUSR1: writing a snapshot");
                    rec.sink().snapshot(SnapshotAsk {
                        trigger: SnapshotTrigger::Signal.name().to_owned(),
                        reason: "SIGUSR1".to_owned(),
                    });
                } else {
                    warn!("recorder: SIGUSR1 asks for a snapshot, but this recorder has no black box (--snapshot-s): it writes every message already");
                }
                return Ok(());
            }
            Wake::Timer(t) if t == flush => rec.flush(),
            Wake::Timer(t) if t == report => {
                // What it missed is its stats' `dropped`: launch's status and report show it
                // beside every other process's losses.
                if let Some(missed) = rec.report_period(lp.now_ns())? {
                    stats.count_dropped(missed);
                }
                return Ok(());
            }
            _ => return Ok(()),
        }
        stats.wake_handled(before);
        Ok(())
    })?;
    info!("recorder: stopping ({exit:?})");
    channels.deliver_all(&mut rec)?;
    // A request sent just before the stop (launch, on a failed run) is still honoured.
    if let Some(s) = &snapshots {
        s.drain(|r| ask_snapshot(&mut rec, r));
    }
    drop(lp);
    drop(channels);
    let done = rec
        .finish(monotonic_ns())
        .context("recorder: finishing the recording")?;
    for e in inbox.drain().into_iter().flatten() {
        log_sink_event(&e);
    }
    stats.count_dropped(done.unreported_missed);
    for m in &done.missed.missed {
        info!(
            "recorder: {}: {} recorded, {} missed, {} left out by choice",
            m.topic, m.recorded, m.missed, m.filtered
        );
    }
    let summary = &done.summary;
    if !black_box {
        info!(
            "recorder: {} file(s), {:.1} MB of messages, {:.1} MB on disk: {}",
            summary.files.len(),
            summary.bytes_written as f64 / 1e6,
            summary.file_bytes as f64 / 1e6,
            summary
                .files
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if recovery.join().is_err() {
        warn!("recorder: the recovery thread panicked");
    }
    process.shutdown();
    Ok(())
}

/// A request on `recorder/snapshot` handed to the black box.
fn ask_snapshot(rec: &mut Recorder, r: &SnapshotRequest) {
    let trigger = r.trigger().map_or("unknown", SnapshotTrigger::name);
    info!(
        "recorder: snapshot asked ({trigger}, request {}): {}",
        r.request_id,
        r.reason()
    );
    rec.sink().snapshot(SnapshotAsk {
        trigger: trigger.to_owned(),
        reason: r.reason().to_owned(),
    });
}

/// What the writer thread said, acted on at monotonic `now_ns`.
fn on_sink_event(rec: &mut Recorder, e: Option<SinkEvent>, now_ns: u64) -> Result<()> {
    let Some(e) = e else {
        return Ok(()); // a frame taken in: the progress is published by the caller
    };
    log_sink_event(&e);
    match e {
        SinkEvent::LowSpace { free_bytes } => {
            // Said on the file before it is closed.
            let why = format!(
                "{} MB free on the recording's file system, below --min-free-mb: stopped writing until there is more",
                free_bytes >> 20
            );
            rec.set_stopped(Some(why.clone()));
            rec.write_missed(now_ns)?;
            rec.sink().suspend(why);
        }
        SinkEvent::Stopped { why } => rec.set_stopped(Some(why)),
        SinkEvent::Resumed { .. } => {
            rec.set_stopped(None);
            rec.write_missed(now_ns)?;
        }
        SinkEvent::SnapshotWritten { .. } | SinkEvent::SnapshotFailed { .. } => {}
    }
    Ok(())
}

/// The terminal's line for a writer event.
fn log_sink_event(e: &SinkEvent) {
    match e {
        SinkEvent::LowSpace { free_bytes } => warn!(
            "recorder: only {} MB free on the recording's file system (below --min-free-mb): closing the file; messages are counted as missed until there is space",
            free_bytes >> 20
        ),
        SinkEvent::Stopped { why } => warn!("recorder: stopped writing: {why}"),
        SinkEvent::Resumed { path } => {
            info!(
                "recorder: space is back: writing again, into {}",
                path.display()
            );
        }
        SinkEvent::SnapshotWritten {
            path,
            messages,
            frames,
            span_ns,
        } => info!(
            "recorder: snapshot written: {} ({frames} stereo frames, {messages} messages, {:.1} s)",
            path.display(),
            span_ns.1.saturating_sub(span_ns.0) as f64 / 1e9
        ),
        SinkEvent::SnapshotFailed { why } => warn!("recorder: snapshot failed: {why}"),
    }
}

/// Files an earlier recorder left cut short (kill -9, power loss) made whole on a thread, so
/// recording starts at once. The new file `current` is locked, so it is never touched.
fn spawn_recovery(out: &Path, current: &Path) -> Result<std::thread::JoinHandle<()>> {
    let (out, current) = (out.to_owned(), current.to_owned());
    std::thread::Builder::new()
        .name("recorder-recover".into())
        .spawn(move || {
            for r in momac_recording_file::recover_incomplete_in(&out) {
                match r {
                    Ok(r) if r.path != current => info!(
                        "recorder: recovered {}: {} messages, {} → {} bytes",
                        r.path.display(),
                        r.messages,
                        r.bytes_before,
                        r.bytes_after
                    ),
                    Ok(_) => {}
                    Err(e) => warn!("recorder: recovery: {e}"),
                }
            }
        })
        .context("recorder: spawning the recovery thread")
}
