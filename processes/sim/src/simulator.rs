//! The simulated robot as the `sim` process runs it: the [`Body`], the [`World`] around it, the
//! [`MainController`] firmware and the [`Line`] between it and the PC, advanced together in the
//! simulator's real time; the run's outcome decided from world truth, its reason from world
//! truth and what the pipeline saw ([`Diagnosis`]).
//!
//! Sans-IO like the parts it joins: the caller feeds it the bytes the PC wrote and the time —
//! a physics tick ([`PHYSICS_TICK`]), any wake for the line — and carries out what comes back:
//! the bytes that have crossed the line to the PC ([`Simulator::to_pc`]), the world truth
//! to publish ([`Simulator::truth`]), when to wake next for the line
//! ([`Simulator::next_line_wake_ns`]), and the [`SimEvent`]s to log or announce. The caller
//! also hands it what the pipeline published ([`Simulator::observe_blobs`] and the others),
//! for the reason of the outcome.

use std::collections::VecDeque;
use std::time::Duration;

use momac_types::config::{ControllerConfig, RobotConfig};
use momac_types::msg::{
    ActuatorCommand, BlobPair, RunOutcome, RunReason, TargetEstimate, WorldTruth,
};

use crate::body::{Body, BodyError, BodyParams, BodyStart, BodyState};
use crate::diagnosis::{Diagnosis, Scene};
use crate::line::Line;
use crate::main_controller::{FirmwareConfig, FirmwareCounters, MainController};
use crate::scenario::{GraspEvent, RobotTruth, Scenario, World};

/// How often the physics and the firmware are advanced (the nodes' own periods are inside
/// [`Body`]; this is how often the simulator catches up with the wall clock).
pub const PHYSICS_TICK: Duration = Duration::from_millis(1);

/// How long the fingers must hold the target before the run counts as a grip: a grasp that
/// slips at once is not one.
pub const GRIP_HOLD: Duration = Duration::from_millis(300);

/// Something the caller should log or announce.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SimEvent {
    /// The fingers closed on the target.
    Grasped {
        /// Sim time, s.
        time_s: f64,
        /// Target centre to gripping point, mm.
        distance_mm: f64,
    },
    /// The fingers closed on nothing.
    Missed {
        /// Target centre to gripping point, mm.
        distance_mm: f64,
        /// Gripper pitch off the required one, rad.
        pitch_error_rad: f64,
    },
    /// The fingers let go of the target.
    Released,
    /// The grip held for [`GRIP_HOLD`]: the run succeeded (reported once).
    Gripped {
        /// How long it held, s.
        held_s: f64,
        /// Sim time, s.
        time_s: f64,
        /// Why, for the announcement.
        reason: RunReason,
    },
    /// The scenario's time limit passed without a grip: the run failed (reported once).
    TimedOut {
        /// The scenario's limit, s.
        time_limit_s: f64,
        /// Target centre to gripping point at the limit, mm.
        distance_mm: f64,
        /// Why the grip did not happen: never seen, missed, lost, or just the time.
        reason: RunReason,
    },
    /// The firmware's watchdog stopped the wheels: the PC has been silent too long. Whatever
    /// the PC wrote before is stale: discard it.
    WatchdogTripped {
        /// The firmware's watchdog.
        watchdog: Duration,
    },
}

impl SimEvent {
    /// The run's outcome, for the events that decide it.
    pub fn outcome(&self) -> Option<RunOutcome> {
        match self {
            SimEvent::Gripped { .. } => Some(RunOutcome::Success),
            SimEvent::TimedOut { .. } => Some(RunOutcome::Failure),
            _ => None,
        }
    }

    /// Why, for the events that decide the outcome.
    pub fn reason(&self) -> Option<RunReason> {
        match self {
            SimEvent::Gripped { reason, .. } | SimEvent::TimedOut { reason, .. } => Some(*reason),
            _ => None,
        }
    }
}

/// The robot and its world, as one thing the `sim` process advances.
pub struct Simulator {
    body: Body,
    world: World,
    firmware: FirmwareConfig,
    mc: MainController,
    line: Line,
    last_ns: u64,
    was_open: bool,
    grasped_at_s: Option<f64>,
    decided: bool,
    time_limit_s: f64,
    min_area_px: u32,
    diagnosis: Diagnosis,
    rx: Vec<u8>,
    tx: Vec<u8>,
    events: VecDeque<SimEvent>,
}

impl Simulator {
    /// The robot at the scenario's start, its firmware not yet booted ([`Simulator::start`]);
    /// fails if the physics, the robot and the start do not make a body.
    pub fn new(
        physics: &BodyParams,
        robot: &RobotConfig,
        controller: &ControllerConfig,
        scenario: &Scenario,
        firmware: FirmwareConfig,
        baud: u32,
    ) -> Result<Self, BodyError> {
        let start = BodyStart {
            pose: scenario.robot_start,
            joint_rad: scenario.arm_start_rad,
        };
        let body = Body::new(physics, robot, controller, start)?;
        let mc = MainController::new(firmware, body.joint_laws(), 0);
        Ok(Self {
            world: World::new(scenario, robot),
            firmware,
            mc,
            body,
            line: Line::new(baud),
            last_ns: 0,
            was_open: false,
            grasped_at_s: None,
            decided: false,
            time_limit_s: scenario.time_limit.as_secs_f64(),
            min_area_px: controller.segment.min_area_px(),
            diagnosis: Diagnosis::new(0),
            rx: Vec::with_capacity(256),
            tx: Vec::with_capacity(256),
            events: VecDeque::with_capacity(8),
        })
    }

    /// Boots the firmware at `now_ns`: its clock and the physics start there.
    pub fn start(&mut self, now_ns: u64) {
        self.mc = MainController::new(self.firmware, self.body.joint_laws(), now_ns);
        self.last_ns = now_ns;
        self.diagnosis = Diagnosis::new(now_ns);
    }

    /// A blob pair segment published (for the outcome's reason).
    pub fn observe_blobs(&mut self, pair: &BlobPair) {
        self.diagnosis.observe_blobs(pair);
    }

    /// An estimate triangulate published, read at `now_ns` (for the outcome's reason).
    pub fn observe_estimate(&mut self, estimate: &TargetEstimate, now_ns: u64) {
        self.diagnosis.observe_estimate(estimate, now_ns);
    }

    /// A command control published (for the outcome's reason).
    pub fn observe_command(&mut self, command: &ActuatorCommand) {
        self.diagnosis.observe_command(command);
    }

    /// What the pipeline was seen to do so far.
    pub fn diagnosis(&self) -> &Diagnosis {
        &self.diagnosis
    }

    /// The body.
    pub fn body(&self) -> &Body {
        &self.body
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The main controller's counters.
    pub fn counters(&self) -> FirmwareCounters {
        self.mc.counters()
    }

    /// The main controller's decoder counts (bad frames from the PC).
    pub fn decode_counts(&self) -> momac_protocol::DecodeCounts {
        self.mc.decode_counts()
    }

    /// The next thing to log or announce.
    pub fn poll_event(&mut self) -> Option<SimEvent> {
        self.events.pop_front()
    }

    /// Bytes the PC wrote at `now_ns`: they reach the firmware at line rate.
    pub fn from_pc(&mut self, bytes: &[u8], now_ns: u64) {
        self.line.to_robot.offer(bytes, now_ns);
    }

    /// Physics to `now_ns` in the simulator's real time (every [`PHYSICS_TICK`]), the grasp,
    /// and the run's outcome: the grip held for [`GRIP_HOLD`], or the scenario's time limit
    /// passed without it.
    pub fn step_physics(&mut self, now_ns: u64) {
        let dt_s = now_ns.saturating_sub(self.last_ns) as f64 * 1e-9;
        self.last_ns = now_ns;
        self.body.step(dt_s);
        let state = self.body.state();
        let time_s = state.time_s;
        match self.world.step(time_s, &truth_of(&state)) {
            Some(GraspEvent::Grasped { distance_mm }) => {
                self.grasped_at_s = Some(time_s);
                self.events.push_back(SimEvent::Grasped {
                    time_s,
                    distance_mm,
                });
            }
            Some(GraspEvent::Missed {
                distance_mm,
                pitch_error_rad,
            }) => {
                self.diagnosis.observe_miss();
                self.events.push_back(SimEvent::Missed {
                    distance_mm,
                    pitch_error_rad,
                })
            }
            Some(GraspEvent::Released) => {
                self.grasped_at_s = None;
                self.events.push_back(SimEvent::Released);
            }
            None => {}
        }
        if self.decided {
            return;
        }
        if let Some(t) = self.grasped_at_s
            && time_s - t >= GRIP_HOLD.as_secs_f64()
        {
            self.decided = true;
            self.events.push_back(SimEvent::Gripped {
                held_s: GRIP_HOLD.as_secs_f64(),
                time_s,
                reason: self.diagnosis.gripped(time_s),
            });
        } else if time_s >= self.time_limit_s {
            self.decided = true;
            let robot = truth_of(&state);
            let distance_mm = self.world.target_distance_mm(&robot);
            let target = self.world.target_world_mm();
            let scene = Scene {
                led_radius_mm: self.world.target_shape().radius_mm(),
                range_mm: (target[0] - robot.pose.x_mm).hypot(target[1] - robot.pose.y_mm),
                gripper_distance_mm: distance_mm,
                min_area_px: self.min_area_px,
                time_limit_s: self.time_limit_s,
            };
            self.events.push_back(SimEvent::TimedOut {
                time_limit_s: self.time_limit_s,
                distance_mm,
                reason: self.diagnosis.at_time_limit(now_ns, &scene),
            });
        }
    }

    /// World truth as it is now (`now_ns` is its monotonic stamp).
    pub fn truth(&self, now_ns: u64) -> WorldTruth {
        let state = self.body.state();
        self.world.truth(
            &truth_of(&state),
            (state.time_s * 1e9) as u64,
            now_ns,
            state.wheel_rad_s,
        )
    }

    /// The line at `now_ns` (call after every wake): bytes that have finished crossing it
    /// reach the firmware, the firmware runs, and its bytes that have crossed to the PC are
    /// ready to write ([`Simulator::to_pc`]) — after handling the events, as a watchdog trip
    /// discards what the PC has not read before these bytes go.
    pub fn serve_line(&mut self, now_ns: u64) {
        let line = &mut self.line;
        self.rx.clear();
        if line.to_robot.deliver(now_ns, &mut self.rx) > 0 {
            self.mc
                .received(&self.rx, &mut self.body, now_ns, &mut |frame| {
                    line.to_pc.offer(frame, now_ns)
                });
        }
        self.mc.tick(&mut self.body, now_ns, &mut |frame| {
            line.to_pc.offer(frame, now_ns)
        });
        if self.was_open && !self.mc.session_open() {
            self.events.push_back(SimEvent::WatchdogTripped {
                watchdog: self.firmware.watchdog,
            });
        }
        self.was_open = self.mc.session_open();
        self.tx.clear();
        line.to_pc.deliver(now_ns, &mut self.tx);
    }

    /// The bytes that crossed the line to the PC in the last [`Simulator::serve_line`].
    pub fn to_pc(&self) -> &[u8] {
        &self.tx
    }

    /// When the next frame on the line has finished crossing it: wake then, so no frame
    /// waits for the next physics tick (which would add up to a millisecond to each).
    pub fn next_line_wake_ns(&self) -> Option<u64> {
        self.line.next_chunk_end_ns()
    }
}

fn truth_of(state: &BodyState) -> RobotTruth {
    RobotTruth {
        pose: state.pose,
        joint_rad: state.joint_rad,
        gripper_rad: state.gripper_rad,
    }
}
