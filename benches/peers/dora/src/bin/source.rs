//! `source`: the stereo frames. Renders the frame set once at start (`momac-peer-frames`: N
//! distinct pairs from momac's simulated camera), then sends them cycling on `frames`, each
//! stamped with the instant it is sent (`Trace.stamps_ns[Capture]`).
//!
//! Pace (`MOMAC_RATE`): frames per second (default 30), self-paced on `CLOCK_MONOTONIC` slots
//! while it waits on dora's event stream (`recv_timeout` until the next slot: stop events are
//! seen at once, no busy loop); or `max`: the next frame as soon as segment's blob pair for the
//! last one arrives on input `ack` (or `STALL` after it, if segment refused the frame).
//!
//! Settings from the environment: `MOMAC_RATE`, `MOMAC_FRAME_COUNT` (64),
//! `MOMAC_SCENARIO` (path), `MOMAC_CAMERA_PROFILE` (`lab`), `MOMAC_CONFIG_DIR`.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use dora_node_api::dora_core::config::DataId;
use dora_node_api::{DoraNode, Event, MetadataParameters};
use momac_dora_peer::{FRAME_HEADER_LEN, Rate, SourceReport, bytes_of, monotonic_ns};
use momac_peer_frames::{FrameSet, FrameSpec};

/// `max`: how long to wait for segment's answer before sending the next frame anyway.
const STALL: Duration = Duration::from_millis(500);

fn env_or<T: std::str::FromStr>(key: &str, default: T) -> Result<T>
where
    T::Err: std::fmt::Display,
{
    match std::env::var(key) {
        Ok(v) => v.parse().map_err(|e| anyhow::anyhow!("{key}={v:?}: {e}")),
        Err(_) => Ok(default),
    }
}

fn main() -> Result<()> {
    let rate: Rate = env_or("MOMAC_RATE", Rate::Hz(30.0))?;
    let mut spec = FrameSpec::defaults(&momac_dora_peer::config_dir());
    spec.count = env_or("MOMAC_FRAME_COUNT", spec.count)?;
    if let Ok(p) = std::env::var("MOMAC_SCENARIO") {
        spec.scenario = PathBuf::from(p);
    }
    if let Ok(p) = std::env::var("MOMAC_CAMERA_PROFILE") {
        spec.camera_profile = p;
    }
    let started = Instant::now();
    let frames = FrameSet::render(&spec).context("source: rendering the frames")?;
    let mut report = SourceReport {
        render_ms: started.elapsed().as_secs_f64() * 1e3,
        ..SourceReport::default()
    };
    eprintln!(
        "source: {} frames rendered in {:.0} ms ({}, profile {}), rate {rate}",
        frames.len(),
        report.render_ms,
        spec.scenario.display(),
        spec.camera_profile
    );

    let (mut node, mut events) = DoraNode::init_from_env()?;
    let output = DataId::from("frames".to_owned());
    let send = |node: &mut DoraNode, report: &mut SourceReport| -> Result<()> {
        let capture_ns = monotonic_ns();
        let frame = frames.frame(report.frames_emitted, capture_ns);
        let len = FRAME_HEADER_LEN + frame.payload.len();
        node.send_output_raw(output.clone(), MetadataParameters::default(), len, |out| {
            let (head, pixels) = out.split_at_mut(FRAME_HEADER_LEN);
            head.copy_from_slice(bytes_of(&frame.header));
            pixels.copy_from_slice(frame.payload);
        })
        .map_err(|e| anyhow::anyhow!("send frames: {e}"))?;
        if report.frames_emitted == 0 {
            report.first_frame_ns = capture_ns;
            report.first_send_ms = (monotonic_ns() - capture_ns) as f64 / 1e6;
        }
        report.frames_emitted += 1;
        Ok(())
    };

    match rate {
        Rate::Hz(hz) => {
            let period_ns = (1e9 / hz) as u64;
            let mut due_ns = monotonic_ns();
            loop {
                let now = monotonic_ns();
                if now >= due_ns {
                    send(&mut node, &mut report)?;
                    due_ns += period_ns;
                    let now = monotonic_ns();
                    if now >= due_ns + period_ns {
                        // Late by more than a period: skip the slots, as a camera would.
                        let behind = (now - due_ns) / period_ns;
                        report.missed_slots += behind;
                        due_ns += behind * period_ns;
                    }
                    continue;
                }
                match events.recv_timeout(Duration::from_nanos(due_ns - now)) {
                    None | Some(Event::Stop(_)) => break,
                    // A timeout (the next slot) or segment's answer: the clock decides.
                    Some(_) => {}
                }
            }
        }
        Rate::Max => {
            send(&mut node, &mut report)?;
            loop {
                match events.recv_timeout(STALL) {
                    None | Some(Event::Stop(_)) => break,
                    Some(Event::Input { id, .. }) if id.as_str() == "ack" => {}
                    Some(Event::Error(_)) => report.stalls += 1,
                    Some(_) => continue,
                }
                send(&mut node, &mut report)?;
            }
        }
    }
    eprintln!(
        "source: stopping after {} frames ({} stalls, {} missed slots)",
        report.frames_emitted, report.stalls, report.missed_slots
    );
    momac_dora_peer::write_report("source", &report)
}
