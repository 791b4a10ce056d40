//! `sink`: where the commands end. Records each frame's end-to-end latency — its first
//! command's `Control` stamp minus the frame's `Capture` stamp (momac's `FirstOfFrame`) — in
//! an HDR histogram, and the longest silence between two commands; writes its report when it
//! stops.

use anyhow::Result;
use dora_node_api::{DoraNode, Event};
use hdrhistogram::Histogram;
use momac_dora_peer::{
    Percentiles, SinkReport, SinkTimeline, StageReport, input_message, monotonic_ns,
};
use momac_types::msg::{ActuatorCommand, FirstOfFrame, Stage};

fn main() -> Result<()> {
    // 1 µs to 60 s, 3 significant digits: momac's stage histograms' range.
    let mut e2e = Histogram::<u64>::new_with_bounds(1_000, 60_000_000_000, 3)?;
    let mut hops: [Histogram<u64>; 3] = std::array::from_fn(|_| e2e.clone());
    const HOPS: [(Stage, Stage); 3] = [
        (Stage::Capture, Stage::Segment),
        (Stage::Segment, Stage::Triangulate),
        (Stage::Triangulate, Stage::Control),
    ];
    let mut first = FirstOfFrame::default();
    let mut report = SinkReport::default();
    let mut timeline = SinkTimeline::default();
    let mut stage = StageReport::default();
    let (_node, mut events) = DoraNode::init_from_env()?;
    while let Some(event) = events.recv() {
        let data = match event {
            Event::Input { id, data, .. } if id.as_str() == "command" => data,
            Event::Stop(_) => break,
            _ => continue,
        };
        let command: ActuatorCommand = input_message(&data)?;
        stage.observe(command.trace.frame_seq);
        let now = monotonic_ns();
        if report.commands == 0 {
            report.first_command_ns = now;
        } else if now - report.last_command_ns > report.longest_gap_ns {
            report.longest_gap_ns = now - report.last_command_ns;
            report.longest_gap_end_ns = now;
        }
        report.last_command_ns = now;
        report.commands += 1;
        timeline.received_ns.push(now);
        timeline
            .capture_ns
            .push(command.trace.at(Stage::Capture).unwrap_or(0));
        timeline.frame_seq.push(command.trace.frame_seq);
        let (Some(capture), Some(control)) = (
            command.trace.at(Stage::Capture),
            command.trace.at(Stage::Control),
        ) else {
            continue;
        };
        if first.is_first(capture) {
            report.frames_with_command += 1;
            report.last_frame_seq = report.last_frame_seq.max(command.trace.frame_seq);
            e2e.saturating_record(control.saturating_sub(capture));
            for (h, (from, to)) in hops.iter_mut().zip(HOPS) {
                if let Some(ns) = command.trace.latency_ns(from, to) {
                    h.saturating_record(ns);
                }
            }
        }
        if report.commands == 1 || report.commands % 30 == 0 {
            report.e2e_us = Percentiles::of_ns(&e2e);
            report.hops_us = hops.each_ref().map(Percentiles::of_ns);
            momac_dora_peer::write_report("sink", &report)?;
        }
    }
    report.e2e_us = Percentiles::of_ns(&e2e);
    report.hops_us = hops.each_ref().map(Percentiles::of_ns);
    momac_dora_peer::write_report("sink-timeline", &timeline)?;
    momac_dora_peer::write_report("sink-input", &stage)?;
    momac_dora_peer::write_report("sink", &report)
}
