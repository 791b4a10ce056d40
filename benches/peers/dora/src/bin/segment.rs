//! `segment`: the LED in each camera image. On each frame (input `frames`, whose queue holds
//! one: when a frame arrives while an older one waits, dora drops the older, so segment works
//! on the newest, as momac's segment does), reads both images in place in dora's shared
//! memory, runs `momac-segment`'s `StereoSegmenter` (configured from controller.toml's
//! `[segment]`, built for the first frame's shape), with the stereo check of
//! `momac-triangulate` on the same rig and bounds, stamps `Stage::Segment` and sends the
//! `BlobPair` on `blobs`.

use anyhow::{Context, Result};
use dora_node_api::dora_core::config::DataId;
use dora_node_api::{DoraNode, Event};
use momac_dora_peer::{
    StageReport, input_bytes, load_config, monotonic_ns, send_message, split_frame,
};
use momac_segment::StereoSegmenter;
use momac_triangulate::Triangulate;
use momac_types::msg::Stage;

fn main() -> Result<()> {
    let cfg = load_config()?;
    let check = Triangulate::new(cfg.rig.clone(), &cfg.controller, cfg.robot.mount())
        .context("segment: rig.toml / controller.toml")?;
    let seg_cfg = cfg.controller.segment;
    let mut segmenter: Option<StereoSegmenter> = None;
    let mut report = StageReport::default();

    let (mut node, mut events) = DoraNode::init_from_env()?;
    let output = DataId::from("blobs".to_owned());
    while let Some(event) = events.recv() {
        let data = match event {
            Event::Input { id, data, .. } if id.as_str() == "frames" => data,
            Event::Stop(_) => break,
            _ => continue,
        };
        let (header, payload) = split_frame(input_bytes(&data)?)?;
        let seq = header.sequence();
        report.observe(seq);
        if segmenter.is_none() {
            segmenter = Some(
                StereoSegmenter::configured(&seg_cfg, &header)
                    .with_context(|| format!("segment: frame {seq}"))?,
            );
        }
        let s = segmenter.as_mut().expect("built above");
        match s.step_checked(&header, payload, |l, r| check.pair_is_plausible(l, r)) {
            Ok(mut pair) => {
                drop(data);
                pair.trace.stamp(Stage::Segment, monotonic_ns());
                send_message(&mut node, &output, &pair)?;
            }
            Err(e) => {
                eprintln!("segment: frame {seq}: {e}; skipped");
                report.errors += 1;
            }
        }
    }
    momac_dora_peer::write_report("segment", &report)
}
