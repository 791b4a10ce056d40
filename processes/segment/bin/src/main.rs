//! `segment`: the LED in each camera image. Wakes on each `stereo/frames` sample, reads both
//! images in place in shared memory (no copy), runs the fused threshold + moments pass of
//! `momac-segment` (eq 3.46–3.47) and publishes a `vision/blobs` pair carrying the frame's
//! trace, `Stage::Segment` stamped.
//!
//! A frame that arrives while an older one waits makes the older one stale: segment always
//! works on the newest (the skipped ones are counted as dropped in its stats).
//!
//! Exit codes: 0 clean stop (SIGINT/SIGTERM), 2 bad configuration or arguments, 1 runtime failure.

use std::process::ExitCode;

use anyhow::Result;
use clap::Parser;
use momac_harness::{ConfigArgs, Process, ProcessOptions, Wake};
use momac_segment::{Roi, StereoSegmenter};
use momac_types::config::{self, ConfigError, SegmentConfig};
use momac_types::msg::{BlobPair, CameraBlob, Stage, StereoFrameHeader};
use tracing::{info, warn};

/// Threshold + moments on every stereo frame.
#[derive(Parser, Debug)]
#[command(name = "segment", version, about)]
struct Args {
    #[command(flatten)]
    process: ProcessOptions,
    /// Reads controller.toml (`[segment]`).
    #[command(flatten)]
    config: ConfigArgs,
}

fn load(args: &Args) -> Result<SegmentConfig, ConfigError> {
    Ok(config::load_controller(args.config.paths().controller)?.segment)
}

fn main() -> ExitCode {
    momac_harness::init_logging();
    let args = Args::parse();
    let opts = args.process.clone().named("segment");
    momac_harness::exit_code("segment", load(&args), |s| run(opts, s))
}

/// The segmenter for frames shaped like `header`; rebuilt when the shape changes (a capture
/// restarted with another camera size), which is logged.
fn segmenter_for(
    cfg: &SegmentConfig,
    header: &StereoFrameHeader,
) -> Result<StereoSegmenter, momac_segment::CreateError> {
    let s = StereoSegmenter::configured(cfg, header)?;
    info!(
        "segment: frames {}x{} (stride {}), threshold {}, min area {} px, selection {} (tracking gate {} px)",
        header.width_px,
        header.height_px,
        header.stride_bytes,
        cfg.threshold(),
        cfg.min_area_px(),
        s.selection(),
        cfg.tracking_gate_px(),
    );
    Ok(s)
}

/// Both cameras' tracking windows, for the log.
fn tracking_windows(s: &StereoSegmenter) -> (Option<Roi>, Option<Roi>) {
    (s.left().tracking_window(), s.right().tracking_window())
}

/// A blob's centroid and area for the log (`None` when not seen).
fn centre(blob: &CameraBlob) -> Option<(i64, i64, u64)> {
    blob.is_seen().then(|| {
        (
            blob.centroid_u_px.round() as i64,
            blob.centroid_v_px.round() as i64,
            blob.m00 as u64,
        )
    })
}

/// Whether `s` was built for frames of `header`'s size.
fn fits(s: &StereoSegmenter, header: &StereoFrameHeader) -> bool {
    let l = s.left();
    (l.width_px(), l.height_px(), l.stride_bytes())
        == (header.width_px, header.height_px, header.stride_bytes)
}

fn run(opts: ProcessOptions, cfg: SegmentConfig) -> Result<()> {
    let process = Process::start(opts)?;
    let frames = process.frame_subscriber()?;
    let blobs = process.publisher::<BlobPair>()?;
    let stats = process.stats();
    let mut lp = process.event_loop();
    let frames_token = lp.watch(&frames, None);
    let mut segmenter: Option<StereoSegmenter> = None;
    process.ready()?;

    let exit = lp.run(|lp, wake| {
        if !matches!(wake, Wake::Message(t) if t == frames_token) {
            return Ok(());
        }
        while let Some(frame) = frames.latest() {
            let header = *frame.header();
            if !segmenter.as_ref().is_some_and(|s| fits(s, &header)) {
                match segmenter_for(&cfg, &header) {
                    Ok(s) => segmenter = Some(s),
                    Err(e) => {
                        warn!("segment: frame {}: {e}; skipped", header.sequence());
                        stats.count_error();
                        continue;
                    }
                }
            }
            let Some(s) = segmenter.as_mut() else {
                continue;
            };
            let overflows = s.run_overflows();
            let (losses, windows) = (s.track_losses(), tracking_windows(s));
            let result = s.step(&header, frame.payload());
            let brightest = if s.track_losses() > losses {
                frame.payload().iter().copied().max().unwrap_or(0)
            } else {
                0
            };
            drop(frame);
            if s.track_losses() > losses {
                info!(
                    "segment: frame {}: the tracked blob left its window (left {:?}, right {:?}); searched the whole image: {:?}, brightest pixel {} (losses so far {})",
                    header.sequence(),
                    windows.0,
                    windows.1,
                    result.as_ref().map(|p| [centre(&p.left), centre(&p.right)]),
                    brightest,
                    s.track_losses()
                );
            }
            if s.run_overflows() > overflows && overflows == 0 {
                warn!(
                    "segment: frame {} has more bright runs than the region table holds: its moments are global (counted; logged once)",
                    header.sequence()
                );
            }
            let mut pair = match result {
                Ok(p) => p,
                Err(e) => {
                    warn!("segment: frame {}: {e}; skipped", header.sequence());
                    stats.count_error();
                    continue;
                }
            };
            let now = lp.now_ns();
            pair.trace.stamp(Stage::Segment, now);
            blobs.publish(&pair)?;
            if let Some(ns) = pair.trace.stage_latency_ns(Stage::Segment) {
                stats.record_stage_latency_ns(ns);
            }
            stats.loop_tick(now);
        }
        Ok(())
    })?;
    info!("segment: stopping ({exit:?})");
    drop(lp);
    drop((frames, blobs));
    process.shutdown();
    Ok(())
}
