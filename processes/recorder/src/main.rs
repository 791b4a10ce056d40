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
//! Crash safety: the writer flushes at least every `--flush-ms`, so a `kill -9` loses at most
//! that much; on its next start the recorder writes a new file at once and, on a thread,
//! makes the files a crash cut short whole again (`momac recover` does the same by hand).
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM), 2 bad configuration or arguments, 1 runtime
//! failure (the disk failed: launch restarts it into a new file).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use momac_harness::{ConfigArgs, Process, ProcessOptions, Wake, monotonic_ns};
use momac_recording_file::sink::Sink;
use momac_recording_file::writer::{Compression, Recording, WriterOptions};
use momac_recording_schema::clock::EpochClock;
use momac_recording_schema::tap::{self, Tap};
use momac_types::config::{Config, ConfigError};
use tracing::{info, warn};

mod metadata;
mod recorder;
mod settings;

use metadata::MetadataSources;
use momac_recorder::channels::Channels;
use recorder::Recorder;
use settings::Rotation;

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
    /// Chunk compression: zstd (the default), lz4 or none. Measured on camera images in
    /// BENCHMARKS.md ("recorder compression").
    #[arg(long, default_value_t = Compression::Zstd)]
    compression: Compression,
    /// The codec's level: zstd 1–22 (1: the fastest, the default), lz4 0–12; 0: the codec's
    /// own default.
    #[arg(long, default_value_t = WriterOptions::DEFAULT_COMPRESSION_LEVEL,
          value_parser = clap::value_parser!(u32).range(0..=22))]
    compression_level: u32,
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
    /// The launch file of the run, recorded in the metadata. Default: the copy launch puts
    /// in the session folder (`SESSION/launch.toml`).
    #[arg(long, value_name = "FILE")]
    launch_file: Option<PathBuf>,
}

fn main() -> ExitCode {
    momac_harness::init_logging();
    let args = Args::parse();
    let opts = args.process.clone().named("recorder");
    let load = || -> Result<Config, ConfigError> { Config::load(&args.config.paths()) };
    momac_harness::exit_code_for(opts, load(), |opts, c| run(&args, opts, c))
}

fn run(args: &Args, opts: ProcessOptions, config: Config) -> Result<()> {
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
    let metadata = metadata::metadata(&MetadataSources {
        config_dir: &args.config.dir,
        timing_file: args.config.timing.as_deref(),
        launch_file: args.launch_file.as_deref(),
        session: opts.session.as_deref(),
        epoch_minus_monotonic_ns: clock.offset_ns(),
    });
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
    let recovery = spawn_recovery(&out, recording.current_path())?;

    let process = Process::start(opts)?;
    let channels = Channels::open(&process)?;
    let stats = process.stats();
    let mut lp = process.event_loop();
    let watched = channels.watch(&mut lp);
    let flush = lp.every(Duration::from_millis(args.flush_ms));
    let report = lp.every(process.stats_period());
    let mut rec = Recorder::new(
        Tap::new(clock, &config, args.tf_period_ms * 1_000_000),
        Sink::start(recording, args.queue_mb << 20),
    );
    process.ready()?;
    let exit = lp.run(|lp, wake| {
        let before = monotonic_ns();
        match wake {
            Wake::Message(t) if channels.deliver_woken(&watched, t, &mut rec)? => {}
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
    drop(lp);
    drop(channels);
    let done = rec
        .finish(monotonic_ns())
        .context("recorder: finishing the recording")?;
    stats.count_dropped(done.unreported_missed);
    for m in &done.missed.missed {
        info!(
            "recorder: {}: {} recorded, {} missed",
            m.topic, m.recorded, m.missed
        );
    }
    let summary = &done.summary;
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
    if recovery.join().is_err() {
        warn!("recorder: the recovery thread panicked");
    }
    process.shutdown();
    Ok(())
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
