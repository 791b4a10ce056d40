//! What `control` does on one tick, without the ports: the freshest estimate predicted to the
//! instant the command acts, the controller's step, joint feedback from the telemetry.

use std::time::Duration;

use momac_control::prediction::extrapolate;
use momac_control::{Controller, Verdict};
use momac_types::config::{Config, ControllerConfig};
use momac_types::geometry::StereoRig;
use momac_types::msg::telemetry::node;
use momac_types::msg::{
    ActuatorCommand, OutcomeReason, Phase, RobotTelemetry, RunReason, TargetEstimate,
};
use tracing::{info, warn};

/// What control knows between ticks.
pub struct ControlTick {
    controller: Controller,
    rig: StereoRig,
    max_extrapolation: Duration,
    /// The newest estimate received (moved forward anew on every tick).
    estimate: Option<TargetEstimate>,
    /// bridge's measured control → wire latency, ns (0 before the first telemetry says).
    command_latency_ns: u64,
    /// The sequencer's phase as last logged.
    phase: Phase,
    /// The verdict has been logged.
    verdict_logged: bool,
}

impl ControlTick {
    /// The controller for `config` (robot, rig, controller files); no I/O.
    pub fn new(config: &Config) -> Self {
        Self {
            controller: Controller::new(&config.robot, &config.rig, &config.controller),
            rig: config.rig.clone(),
            max_extrapolation: config.controller.prediction.max_extrapolation(),
            estimate: None,
            command_latency_ns: 0,
            phase: Phase::Search,
            verdict_logged: false,
        }
    }

    /// Computes the next commands with `controller` (a change made while running;
    /// [`Controller::retune`]).
    pub fn retune(&mut self, controller: &ControllerConfig) {
        self.controller.retune(controller);
    }

    /// One telemetry sample: the joints' measured positions and bridge's command latency.
    pub fn observe_telemetry(&mut self, t: &RobotTelemetry) {
        if let Some(counts) = joint_counts(t) {
            self.controller.observe_joints(t.received_ns, counts);
        }
        self.command_latency_ns = t.command_latency_ns;
    }

    /// A new estimate (the freshest one is used on the next command).
    pub fn observe_estimate(&mut self, estimate: TargetEstimate) {
        self.estimate = Some(estimate);
    }

    /// The command for `now_ns`: the target predicted to the instant the command acts on the
    /// robot, now plus the command latency (eq 7.33–7.36).
    pub fn command(&mut self, now_ns: u64) -> ActuatorCommand {
        let act_ns = now_ns + self.command_latency_ns;
        let predicted = self
            .estimate
            .map(|e| extrapolate(&e, &self.rig, act_ns, self.max_extrapolation));
        self.controller.step(now_ns, predicted.as_ref())
    }

    /// Logs a change of the sequencer's phase since the last call, naming the command that
    /// made it (called once the command is out).
    pub fn log_phase_change(&mut self, command: &ActuatorCommand) {
        let phase = self.controller.phase();
        if phase != self.phase {
            info!(
                "control: {:?} → {:?} (command {})",
                self.phase, phase, command.sequence
            );
            self.phase = phase;
        }
    }

    /// The controller's verdict, logged and returned once, when it is first made: the run's
    /// outcome when the target can never be gripped.
    pub fn new_verdict(&mut self) -> Option<RunReason> {
        let v = self.controller.verdict()?;
        if self.verdict_logged {
            return None;
        }
        self.verdict_logged = true;
        match v {
            Verdict::Unreachable { why } => {
                warn!("control: verdict: the target is unreachable ({why}); ending the run");
                Some(RunReason::unreachable(why))
            }
            Verdict::NotFound {
                turns,
                since_seen_s,
            } => {
                let searched = format!("{turns} search turns found nothing");
                let reason = match since_seen_s {
                    None => RunReason::new(OutcomeReason::NeverSeen).with_detail(&searched),
                    Some(s) => RunReason::lost(s).with_detail(&searched),
                };
                warn!("control: verdict: {reason}; ending the run");
                Some(reason)
            }
        }
    }

    /// The sequencer's phase as last logged.
    pub fn phase(&self) -> Phase {
        self.phase
    }
}

/// Joint feedback: the potentiometer counts of link 1 and link 2 (the nodes' measured value;
/// a negative reading is not a pot position and is not used).
fn joint_counts(t: &RobotTelemetry) -> Option<[u16; 2]> {
    let c = |i: usize| u16::try_from(t.nodes[i].measured_counts).ok();
    Some([c(node::LINK1)?, c(node::LINK2)?])
}
