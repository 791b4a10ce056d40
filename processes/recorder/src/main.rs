//! `recorder`: taps every channel of the pipeline into MCAP session files (issue #6).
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

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use momac_harness::{ConfigArgs, FrameSub, Process, ProcessOptions, Sub, Wake, monotonic_ns};
use momac_recording_file::sink::{Sink, SinkRefused};
use momac_recording_file::writer::{ChannelId, Compression, Recording, WriterOptions};
use momac_recording_schema::clock::EpochClock;
use momac_recording_schema::tap::{self, Encoded, Recordable, Tap};
use momac_recording_schema::topics;
use momac_types::config::{Config, ConfigError};
use momac_types::msg::{
    ActuatorCommand, BlobPair, Heartbeat, ProcessStats, RobotTelemetry, TargetEstimate, WorldTruth,
};
use tracing::{info, warn};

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
    /// Chunk compression: lz4 (fast, the default), zstd (smaller, slower) or none.
    #[arg(long, default_value_t = Compression::Lz4)]
    compression: Compression,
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
    momac_harness::exit_code("recorder", load(), |c| run(&args, opts, c))
}

/// The metadata records: the run (launch file, host, revision, clock offset) and every
/// configuration/calibration file's text.
fn metadata(
    args: &Args,
    session: Option<&Path>,
    clock: &EpochClock,
) -> Vec<(String, BTreeMap<String, String>)> {
    let mut run = BTreeMap::new();
    run.insert("recorder_version".into(), env!("CARGO_PKG_VERSION").into());
    run.insert("git_revision".into(), git_revision());
    run.insert(
        "hostname".into(),
        std::fs::read_to_string("/proc/sys/kernel/hostname")
            .map(|s| s.trim().to_owned())
            .unwrap_or_default(),
    );
    run.insert(
        "epoch_minus_monotonic_ns".into(),
        clock.offset_ns().to_string(),
    );
    run.insert("config_dir".into(), args.config.dir.display().to_string());
    let mut config = BTreeMap::new();
    let launch_file = args.launch_file.clone().or_else(|| {
        session
            .map(|s| s.join("launch.toml"))
            .filter(|f| f.is_file())
    });
    if let Some(f) = &launch_file {
        run.insert("launch_file".into(), f.display().to_string());
        match std::fs::read_to_string(f) {
            Ok(text) => {
                config.insert(f.display().to_string(), text);
            }
            Err(e) => warn!(
                "recorder: launch file {}: {e} (not in the metadata)",
                f.display()
            ),
        }
    }
    let mut files = Vec::new();
    collect_toml(&args.config.dir, &mut files);
    if let Some(t) = &args.config.timing {
        files.push(t.clone());
    }
    files.sort();
    for f in files {
        match std::fs::read_to_string(&f) {
            Ok(text) => {
                config.insert(f.display().to_string(), text);
            }
            Err(e) => warn!("recorder: {}: {e} (not in the metadata)", f.display()),
        }
    }
    vec![
        (topics::METADATA_RUN.to_owned(), run),
        (topics::METADATA_CONFIG.to_owned(), config),
    ]
}

/// Every `.toml` below `dir` (configuration, calibration, scenarios).
fn collect_toml(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            collect_toml(&p, out);
        } else if p.extension().is_some_and(|x| x == "toml") {
            out.push(p);
        }
    }
}

/// The source's revision: `git rev-parse HEAD` where the recorder runs (empty outside a
/// checkout), `-dirty` when the work tree has changes.
fn git_revision() -> String {
    let run = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .stderr(std::process::Stdio::null())
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
    };
    match run(&["rev-parse", "HEAD"]) {
        Some(rev) if !rev.is_empty() => {
            let dirty = run(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{rev}-dirty") } else { rev }
        }
        _ => String::new(),
    }
}

/// The reading side: the tap, the writer thread, and the record batch being handed over.
struct Recorder {
    tap: Tap,
    sink: Sink,
    batch: Vec<Encoded>,
    warned_full: bool,
}

impl Recorder {
    fn write(&mut self, e: Encoded) -> Result<()> {
        let ch = ChannelId(tap::channel_index(&e.topic));
        match self
            .sink
            .try_write(ch, e.sequence, e.log_time_ns, e.publish_time_ns, e.data)
        {
            Ok(()) => Ok(()),
            Err(SinkRefused::Full) => {
                self.tap.not_written(e.topic.name, 1);
                if !self.warned_full {
                    self.warned_full = true;
                    warn!(
                        "recorder: the disk is behind ({} MB queued): messages are counted as missed until it catches up (logged once)",
                        self.sink.queued_bytes() >> 20
                    );
                }
                Ok(())
            }
            Err(SinkRefused::Failed) => {
                anyhow::bail!("recorder: the writer thread stopped on an error")
            }
        }
    }

    fn record<M: Recordable + momac_types::msg::Message + 'static>(
        &mut self,
        sub: &Sub<M>,
    ) -> Result<()> {
        let mut batch = std::mem::take(&mut self.batch);
        sub.drain(|m| self.tap.message(m, monotonic_ns(), &mut batch));
        let result = batch.drain(..).try_for_each(|e| self.write(e));
        self.batch = batch;
        result
    }

    fn frames(&mut self, sub: &FrameSub) -> Result<()> {
        while let Some(sample) = sub.next() {
            let records = self.tap.frame(
                sample.header(),
                sample.left(),
                sample.right(),
                monotonic_ns(),
            );
            drop(sample);
            for e in records {
                self.write(e)?;
            }
        }
        Ok(())
    }
}

fn run(args: &Args, opts: ProcessOptions, config: Config) -> Result<()> {
    let out = args.out.clone().unwrap_or_else(|| match &opts.session {
        Some(s) => s.join(momac_recording_file::SESSION_SUBDIR),
        None => PathBuf::from(momac_recording_file::SESSION_SUBDIR),
    });
    let clock = EpochClock::read(monotonic_ns());
    let mut writer = WriterOptions::new(&out);
    writer.compression = args.compression;
    writer.flush_every = Duration::from_millis(args.flush_ms);
    writer.rotate_bytes = (args.rotate_mb > 0).then_some(args.rotate_mb << 20);
    writer.rotate_after = (args.rotate_s > 0).then(|| Duration::from_secs(args.rotate_s));
    let recording = Recording::create(
        writer,
        tap::channel_specs(),
        metadata(args, opts.session.as_deref(), &clock),
    )
    .with_context(|| format!("recorder: creating a recording in {}", out.display()))?;
    info!(
        "recorder: writing {} ({}, flush every {} ms)",
        recording.current_path().display(),
        args.compression,
        args.flush_ms
    );
    let first = recording.current_path().to_owned();
    // Files an earlier recorder left cut short (kill -9, power loss): made whole on a thread,
    // so recording starts at once. The new file is locked, so it is never touched.
    let recovery = {
        let out = out.clone();
        std::thread::Builder::new()
            .name("recorder-recover".into())
            .spawn(move || {
                for r in momac_recording_file::recover_incomplete_in(&out) {
                    match r {
                        Ok(r) if r.path != first => info!(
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
            .context("recorder: spawning the recovery thread")?
    };

    let process = Process::start(opts)?;
    let frames = process.frame_subscriber()?;
    let blobs = process.subscriber::<BlobPair>()?;
    let estimates = process.subscriber::<TargetEstimate>()?;
    let commands = process.subscriber::<ActuatorCommand>()?;
    let telemetry = process.subscriber::<RobotTelemetry>()?;
    let world = process.subscriber::<WorldTruth>()?;
    let stats_sub = process.subscriber::<ProcessStats>()?;
    let heartbeats = process.subscriber::<Heartbeat>()?;
    let stats = process.stats();
    let mut lp = process.event_loop();
    let t_frames = lp.watch(&frames, None);
    let t_blobs = lp.watch(&blobs, None);
    let t_estimates = lp.watch(&estimates, None);
    let t_commands = lp.watch(&commands, None);
    let t_telemetry = lp.watch(&telemetry, None);
    let t_world = lp.watch(&world, None);
    let t_stats = lp.watch(&stats_sub, None);
    let t_heartbeats = lp.watch(&heartbeats, None);
    let flush = lp.every(Duration::from_millis(args.flush_ms));
    let report = lp.every(process.stats_period());

    let mut rec = Recorder {
        tap: Tap::new(clock, &config, args.tf_period_ms * 1_000_000),
        sink: Sink::start(recording, args.queue_mb << 20),
        batch: Vec::new(),
        warned_full: false,
    };
    let mut last_missed = 0;
    process.ready()?;
    let exit = lp.run(|lp, wake| {
        let before = monotonic_ns();
        match wake {
            Wake::Message(t) if t == t_frames => rec.frames(&frames)?,
            Wake::Message(t) if t == t_blobs => rec.record(&blobs)?,
            Wake::Message(t) if t == t_estimates => rec.record(&estimates)?,
            Wake::Message(t) if t == t_commands => rec.record(&commands)?,
            Wake::Message(t) if t == t_telemetry => rec.record(&telemetry)?,
            Wake::Message(t) if t == t_world => rec.record(&world)?,
            Wake::Message(t) if t == t_stats => rec.record(&stats_sub)?,
            Wake::Message(t) if t == t_heartbeats => rec.record(&heartbeats)?,
            Wake::Timer(t) if t == flush => rec.sink.flush(),
            Wake::Timer(t) if t == report => {
                let missed = rec.tap.missed().total_missed();
                if missed != last_missed {
                    warn!(
                        "recorder: missed {} messages so far ({} this period)",
                        missed,
                        missed - last_missed
                    );
                    // Its stats' `dropped` is what it missed: launch's status and report
                    // show it beside every other process's losses.
                    stats.count_dropped(missed - last_missed);
                    last_missed = missed;
                    let e = rec.tap.missed_report(lp.now_ns());
                    rec.write(e)?;
                }
                return Ok(());
            }
            _ => return Ok(()),
        }
        let now = monotonic_ns();
        stats.record_stage_latency_ns(now.saturating_sub(before));
        stats.loop_tick(now);
        Ok(())
    })?;
    info!("recorder: stopping ({exit:?})");
    // What arrived while stopping (the other processes' final stats) is recorded too.
    rec.frames(&frames)?;
    rec.record(&blobs)?;
    rec.record(&estimates)?;
    rec.record(&commands)?;
    rec.record(&telemetry)?;
    rec.record(&world)?;
    rec.record(&stats_sub)?;
    rec.record(&heartbeats)?;
    let e = rec.tap.missed_report(monotonic_ns());
    rec.write(e)?;
    stats.count_dropped(rec.tap.missed().total_missed() - last_missed);
    drop(lp);
    drop((
        frames, blobs, estimates, commands, telemetry, world, stats_sub, heartbeats,
    ));
    let missed = rec.tap.missed().report(0);
    let summary = rec
        .sink
        .finish()
        .context("recorder: finishing the recording")?;
    for m in &missed.missed {
        info!(
            "recorder: {}: {} recorded, {} missed",
            m.topic, m.recorded, m.missed
        );
    }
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
