//! `control`: one actuator command per estimate (momac's `control --trigger estimate`). The
//! estimate is predicted to the instant the command acts (`momac-control`'s `extrapolate`,
//! eq 7.33–7.36; with no bridge in this dataflow the command latency is 0, so that instant is
//! now), the `Controller` (sequencer, platform laws, arm IK; robot, rig and controller files)
//! steps, `Stage::Control` is stamped and the `ActuatorCommand` sent on `command`.
//!
//! Unlike momac's control it does not fill a silence with a command from the held estimate:
//! every command here answers one estimate, so the sink's figures are per frame.

use anyhow::Result;
use dora_node_api::dora_core::config::DataId;
use dora_node_api::{DoraNode, Event};
use momac_control::Controller;
use momac_control::prediction::extrapolate;
use momac_dora_peer::{StageReport, input_message, load_config, monotonic_ns, send_message};
use momac_types::msg::{Stage, TargetEstimate};

fn main() -> Result<()> {
    let cfg = load_config()?;
    let mut controller = Controller::new(&cfg.robot, &cfg.rig, &cfg.controller);
    let max_extrapolation = cfg.controller.prediction.max_extrapolation();
    let mut report = StageReport::default();
    let (mut node, mut events) = DoraNode::init_from_env()?;
    let output = DataId::from("command".to_owned());
    while let Some(event) = events.recv() {
        let data = match event {
            Event::Input { id, data, .. } if id.as_str() == "estimate" => data,
            Event::Stop(_) => break,
            _ => continue,
        };
        let estimate: TargetEstimate = input_message(&data)?;
        report.observe(estimate.trace.frame_seq);
        let now_ns = monotonic_ns();
        let predicted = extrapolate(&estimate, &cfg.rig, now_ns, max_extrapolation);
        let mut command = controller.step(now_ns, Some(&predicted));
        command.trace.stamp(Stage::Control, monotonic_ns());
        send_message(&mut node, &output, &command)?;
    }
    momac_dora_peer::write_report("control", &report)
}
