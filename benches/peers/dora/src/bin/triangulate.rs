//! `triangulate`: where the LED is. Every blob pair (input `blobs`, in arrival order: the
//! velocity filter needs each measurement) goes through `momac-triangulate`'s `Triangulate`
//! (method, bounds and predictor from controller.toml), `Stage::Triangulate` is stamped and
//! the `TargetEstimate` sent on `estimate`.

use anyhow::{Context, Result};
use dora_node_api::dora_core::config::DataId;
use dora_node_api::{DoraNode, Event};
use momac_dora_peer::{StageReport, input_message, load_config, monotonic_ns, send_message};
use momac_triangulate::Triangulate;
use momac_types::msg::{BlobPair, Stage};

fn main() -> Result<()> {
    let cfg = load_config()?;
    let mut stage = Triangulate::new(cfg.rig.clone(), &cfg.controller, cfg.robot.mount())
        .context("triangulate: rig.toml / controller.toml")?;
    let mut report = StageReport::default();
    let (mut node, mut events) = DoraNode::init_from_env()?;
    let output = DataId::from("estimate".to_owned());
    while let Some(event) = events.recv() {
        let data = match event {
            Event::Input { id, data, .. } if id.as_str() == "blobs" => data,
            Event::Stop(_) => break,
            _ => continue,
        };
        let pair: BlobPair = input_message(&data)?;
        report.observe(pair.trace.frame_seq);
        let mut estimate = stage.step(&pair);
        estimate.trace.stamp(Stage::Triangulate, monotonic_ns());
        send_message(&mut node, &output, &estimate)?;
    }
    momac_dora_peer::write_report("triangulate", &report)
}
