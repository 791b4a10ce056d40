//! What jog asks of the robot, without the terminal or the ports: keys move a speed and turn
//! setpoint within the platform's limits, the links' references within the pots' range and
//! near where the links are, the fingers between robot.toml's pulses; the dead man stops the
//! wheels when keys stop coming; every control period [`Jog::command`] says what to send.
//!
//! Safety, in this order: nothing moves before the first key (every command until then is a
//! Stop), nor before bridge's telemetry says where the arm and the servos are (a command must
//! carry servo pulses, and jog sends the ones the robot already outputs rather than make one
//! up); after the dead man's time ([`Steps::dead_man`]) without a key the wheels stop and
//! their setpoint returns to zero (the next key starts from rest), the arm holds its
//! references; space stops everything.

use std::time::Duration;

use momac_bridge::convert::Units;
use momac_control::platform::WheelSpeeds;
use momac_types::config::{ControllerConfig, FingerPulses, RobotConfig};
use momac_types::geometry::arm::ADC_MAX_COUNTS;
use momac_types::msg::command::flags;
use momac_types::msg::telemetry::node;
use momac_types::msg::{ActuatorCommand, JointLaw, RobotTelemetry, Trace};

use super::keys::Action;

/// How long after bridge's last telemetry the link counts as down (ten of the robot's 20 ms
/// telemetry periods).
pub(crate) const LINK_DOWN_AFTER: Duration = Duration::from_millis(200);

/// How long after bridge's last heartbeat it counts as gone (three heartbeats at the harness's
/// default stats period of 1 s): the link is down because no bridge runs, not because the
/// robot is silent.
pub(crate) const BRIDGE_GONE_AFTER: Duration = Duration::from_secs(3);

/// The name bridge's heartbeats carry (its node name in every shipped launch file).
pub(crate) const BRIDGE_NAME: &str = "bridge";

/// The steps a key makes, from the command line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Steps {
    /// Forward speed per up/down key, mm/s.
    pub(crate) speed_mm_s: f64,
    /// Turn (rim speed difference Δw) per left/right key, mm/s.
    pub(crate) turn_mm_s: f64,
    /// Link reference per link key, pot counts.
    pub(crate) joint_counts: u16,
    /// How far a link's reference may lead the link's measured position, pot counts: a link
    /// held back (an end stop, an obstacle) does not wind its reference up further and
    /// further, and the arm stops near where it is when the keys stop. It must exceed the
    /// error a link's law needs to break its gear's static friction, or the link never moves.
    pub(crate) joint_lead_counts: u16,
    /// No key this long: the wheels stop.
    pub(crate) dead_man: Duration,
}

/// What jog may ask of the robot: the configuration's limits and the steps.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Limits {
    /// `platform.max_speed_mm_s` (w_max).
    pub(crate) max_speed_mm_s: f64,
    /// `platform.max_turn_mm_s` (Δw_max).
    pub(crate) max_turn_mm_s: f64,
    pub(crate) steps: Steps,
    /// robot.toml's finger pulses.
    pub(crate) fingers: FingerPulses,
    /// controller.toml's joint law, as control would send it.
    pub(crate) joint_law: JointLaw,
    /// Rim speed ↔ wheel counts (bridge's conversion), for the status.
    pub(crate) units: Units,
}

impl Limits {
    /// From the validated configuration; a step that is not positive, or larger than the limit
    /// it steps towards, is refused (naming the flag).
    pub(crate) fn new(
        robot: &RobotConfig,
        controller: &ControllerConfig,
        steps: Steps,
    ) -> Result<Self, String> {
        let max_speed_mm_s = controller.platform.max_speed_mm_s();
        let max_turn_mm_s = controller.platform.max_turn_mm_s();
        let check = |flag: &str, step: f64, max: f64, key: &str| {
            if step.is_finite() && step > 0.0 && step <= max {
                Ok(())
            } else {
                Err(format!(
                    "--{flag} {step}: must be above 0 and at most controller.toml's {key} ({max} mm/s)"
                ))
            }
        };
        check(
            "speed-step-mm-s",
            steps.speed_mm_s,
            max_speed_mm_s,
            "platform.max_speed_mm_s",
        )?;
        check(
            "turn-step-mm-s",
            steps.turn_mm_s,
            max_turn_mm_s,
            "platform.max_turn_mm_s",
        )?;
        if !(1..=ADC_MAX_COUNTS).contains(&steps.joint_lead_counts) {
            return Err(format!(
                "--joint-lead-counts {}: must be 1..={ADC_MAX_COUNTS} pot counts",
                steps.joint_lead_counts
            ));
        }
        if !(1..=steps.joint_lead_counts).contains(&steps.joint_counts) {
            return Err(format!(
                "--joint-step-counts {}: must be 1..={} pot counts (at most --joint-lead-counts)",
                steps.joint_counts, steps.joint_lead_counts
            ));
        }
        if steps.dead_man.is_zero() {
            return Err("--dead-man-ms: must be above 0".into());
        }
        Ok(Self {
            max_speed_mm_s,
            max_turn_mm_s,
            steps,
            fingers: robot.fingers(),
            joint_law: controller.joints.law,
            units: Units::new(robot),
        })
    }
}

/// The arm's and gripper's references once a key engaged the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Hold {
    joint_ref_counts: [u16; 2],
    servo_pulse_us: [u16; 3],
    /// A link key was pressed: the links follow `joint_ref_counts` (else they hold).
    arm_active: bool,
}

/// The dead man's state, for the status line and the tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum DeadMan {
    /// Stopped: no key yet, or space; every command is a Stop.
    Stopped,
    /// Keys are coming: the wheels follow the setpoint for this much longer without one.
    Armed(Duration),
    /// No key for the dead man's time: wheels at zero, the arm holding.
    Tripped,
}

/// What a key did, for the screen.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Effect {
    /// Applied.
    Done,
    /// Ignored, and why.
    Ignored(&'static str),
    /// Quit: jog sends a Stop and ends.
    Quit,
}

/// jog's state between two commands.
#[derive(Debug)]
pub(crate) struct Jog {
    limits: Limits,
    forward_mm_s: f64,
    turn_mm_s: f64,
    /// `None` until a key engaged the robot, and again after space.
    hold: Option<Hold>,
    last_key_ns: u64,
    telemetry: Option<RobotTelemetry>,
    /// When bridge's last heartbeat was sent, monotonic ns.
    bridge_heartbeat_ns: Option<u64>,
    sequence: u32,
}

impl Jog {
    pub(crate) fn new(limits: Limits) -> Self {
        Self {
            limits,
            forward_mm_s: 0.0,
            turn_mm_s: 0.0,
            hold: None,
            last_key_ns: 0,
            telemetry: None,
            bridge_heartbeat_ns: None,
            sequence: 0,
        }
    }

    /// The limits and steps it keeps to.
    pub(crate) fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The sequence number of the next command: the first a key pressed now acts in.
    pub(crate) fn next_sequence(&self) -> u32 {
        self.sequence.wrapping_add(1).max(1)
    }

    /// bridge's latest telemetry: where the links are, what the servos output, the link's life.
    pub(crate) fn observe(&mut self, t: &RobotTelemetry) {
        self.telemetry = Some(*t);
    }

    /// A heartbeat of bridge's, sent at `stamp_ns`.
    pub(crate) fn observe_bridge(&mut self, stamp_ns: u64) {
        self.bridge_heartbeat_ns = Some(stamp_ns);
    }

    /// Whether bridge's telemetry arrived within [`LINK_DOWN_AFTER`] of `now_ns`.
    pub(crate) fn link_up(&self, now_ns: u64) -> bool {
        self.telemetry.is_some_and(|t| {
            now_ns.saturating_sub(t.received_ns) <= LINK_DOWN_AFTER.as_nanos() as u64
        })
    }

    /// The links' measured pot counts (a negative reading is no pot position).
    fn measured_joints(&self) -> Option<[u16; 2]> {
        let t = self.telemetry.as_ref()?;
        let c = |i: usize| u16::try_from(t.nodes[i].measured_counts).ok();
        Some([c(node::LINK1)?, c(node::LINK2)?])
    }

    /// The references that hold the robot where bridge last saw it.
    fn hold_here(&self) -> Option<Hold> {
        let t = self.telemetry.as_ref()?;
        Some(Hold {
            joint_ref_counts: self.measured_joints()?,
            servo_pulse_us: t.servo_pulse_us,
            arm_active: false,
        })
    }

    /// The dead man at `now_ns`.
    pub(crate) fn dead_man(&self, now_ns: u64) -> DeadMan {
        if self.hold.is_none() {
            return DeadMan::Stopped;
        }
        let since = Duration::from_nanos(now_ns.saturating_sub(self.last_key_ns));
        match self.limits.steps.dead_man.checked_sub(since) {
            Some(left) if !left.is_zero() => DeadMan::Armed(left),
            _ => DeadMan::Tripped,
        }
    }

    /// A key's action at `now_ns`.
    pub(crate) fn key(&mut self, action: Action, now_ns: u64) -> Effect {
        match action {
            Action::Quit => {
                self.stop();
                return Effect::Quit;
            }
            Action::StopAll => {
                self.stop();
                return Effect::Done;
            }
            _ => {}
        }
        if self.hold.is_none() {
            match self.hold_here() {
                Some(h) if self.link_up(now_ns) => self.hold = Some(h),
                _ => return Effect::Ignored("no telemetry from bridge: nothing moves"),
            }
        }
        if self.dead_man(now_ns) == DeadMan::Tripped {
            // The next key starts from rest, not from the speed the dead man took away.
            self.forward_mm_s = 0.0;
            self.turn_mm_s = 0.0;
        }
        self.last_key_ns = now_ns;
        let l = &self.limits;
        let step = |v: f64, by: f64, max: f64| (v + by).clamp(-max, max);
        match action {
            Action::Faster => {
                self.forward_mm_s = step(self.forward_mm_s, l.steps.speed_mm_s, l.max_speed_mm_s)
            }
            Action::Slower => {
                self.forward_mm_s = step(self.forward_mm_s, -l.steps.speed_mm_s, l.max_speed_mm_s)
            }
            Action::TurnLeft => {
                self.turn_mm_s = step(self.turn_mm_s, l.steps.turn_mm_s, l.max_turn_mm_s)
            }
            Action::TurnRight => {
                self.turn_mm_s = step(self.turn_mm_s, -l.steps.turn_mm_s, l.max_turn_mm_s)
            }
            Action::Link { link, up } => return self.step_link(link, up),
            Action::Fingers { closed } => {
                let f = self.limits.fingers;
                if let Some(h) = &mut self.hold {
                    h.servo_pulse_us[2] = if closed { f.closed_us } else { f.open_us };
                }
            }
            Action::Quit | Action::StopAll => unreachable!("handled above"),
        }
        Effect::Done
    }

    /// One step of a link's reference: within the pots' range, and at most
    /// [`Steps::joint_lead_counts`] ahead of where the link is.
    fn step_link(&mut self, link: usize, up: bool) -> Effect {
        let Some(measured) = self.measured_joints() else {
            return Effect::Ignored("no joint position in the telemetry");
        };
        let step = self.limits.steps.joint_counts;
        let Some(h) = &mut self.hold else {
            return Effect::Ignored("not engaged");
        };
        let lead = self.limits.steps.joint_lead_counts;
        let low = measured[link].saturating_sub(lead);
        let high = measured[link].saturating_add(lead).min(ADC_MAX_COUNTS);
        let from = if h.arm_active {
            h.joint_ref_counts[link]
        } else {
            measured[link]
        };
        let to = if up {
            from.saturating_add(step)
        } else {
            from.saturating_sub(step)
        };
        if !h.arm_active {
            // The other link holds where it is, too.
            h.joint_ref_counts = measured;
            h.arm_active = true;
        }
        let clamped = to.clamp(low, high);
        h.joint_ref_counts[link] = clamped;
        if clamped != to {
            return Effect::Ignored("the link lags its reference (or is at the pot's end)");
        }
        Effect::Done
    }

    /// Space: wheels to zero and Stops until the next key (the arm holds where it is then).
    fn stop(&mut self) {
        self.forward_mm_s = 0.0;
        self.turn_mm_s = 0.0;
        self.hold = None;
    }

    /// The command for this control period at `now_ns` (numbered from 1, one per call; the
    /// trace of a command made without a frame, as control's without a target).
    pub(crate) fn command(&mut self, now_ns: u64) -> ActuatorCommand {
        self.sequence = self.sequence.wrapping_add(1).max(1);
        let mut cmd = ActuatorCommand {
            trace: Trace::default(),
            sequence: self.sequence,
            joint_law: self.limits.joint_law.code(),
            ..ActuatorCommand::default()
        };
        let dead_man = self.dead_man(now_ns);
        let Some(h) = self.hold.filter(|_| self.link_up(now_ns)) else {
            cmd.flags = flags::STOP;
            if let Some(h) = self.hold_here() {
                cmd.joint_ref_counts = h.joint_ref_counts;
                cmd.servo_pulse_us = h.servo_pulse_us;
            }
            return cmd;
        };
        let wheels = match dead_man {
            DeadMan::Armed(_) => WheelSpeeds::mix(self.forward_mm_s, self.turn_mm_s),
            DeadMan::Tripped | DeadMan::Stopped => WheelSpeeds::STOPPED,
        };
        cmd.wheel_rim_mm_s = wheels.as_array();
        cmd.joint_ref_counts = h.joint_ref_counts;
        cmd.servo_pulse_us = h.servo_pulse_us;
        if h.arm_active {
            cmd.flags |= flags::ARM_ACTIVE;
        }
        cmd
    }

    /// The one-line status at `now_ns`: the dead man, the link, the setpoint, the measured
    /// wheels, links and fingers.
    pub(crate) fn status(&self, now_ns: u64) -> String {
        let l = &self.limits;
        let setpoint = format!(
            "fwd {:+.0}/{:.0} turn {:+.0}/{:.0} mm/s",
            self.forward_mm_s, l.max_speed_mm_s, self.turn_mm_s, l.max_turn_mm_s
        );
        let robot = match &self.telemetry {
            None => "robot: no telemetry".to_string(),
            Some(t) => {
                let rim = |i: usize| l.units.rim_mm_s(t.nodes[i].measured_counts);
                let fingers = match t.servo_pulse_us[2] {
                    p if p == l.fingers.closed_us => "closed".to_string(),
                    p if p == l.fingers.open_us => "open".to_string(),
                    p => format!("{p} us"),
                };
                let link = |i: usize| {
                    let n = &t.nodes[i];
                    format!("{} (ref {})", n.measured_counts, n.reference_counts)
                };
                format!(
                    "wheels L {:+.0} R {:+.0} mm/s | link1 {} link2 {} | fingers {fingers}",
                    rim(node::LEFT_WHEEL),
                    rim(node::RIGHT_WHEEL),
                    link(node::LINK1),
                    link(node::LINK2),
                )
            }
        };
        let bridge_runs = self
            .bridge_heartbeat_ns
            .is_some_and(|t| now_ns.saturating_sub(t) <= BRIDGE_GONE_AFTER.as_nanos() as u64);
        let link = if self.link_up(now_ns) {
            "link up"
        } else if bridge_runs {
            "link DOWN (bridge runs, the robot is silent)"
        } else {
            "link DOWN (no bridge)"
        };
        let hold = match &self.telemetry {
            Some(t) if t.is_operator_hold() => " | operator hold (momac resume)",
            _ => "",
        };
        let dead_man = match self.dead_man(now_ns) {
            DeadMan::Stopped => "stopped: press a key".to_string(),
            DeadMan::Armed(left) => format!("dead man {} ms", left.as_millis()),
            DeadMan::Tripped => "dead man: wheels stopped".to_string(),
        };
        // What matters for safety first: a narrow terminal cuts the end of the line.
        format!("{dead_man} | {link}{hold} | {setpoint} | {robot}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::msg::NodeTelemetry;

    const MS: u64 = 1_000_000;

    fn steps() -> Steps {
        Steps {
            speed_mm_s: 20.0,
            turn_mm_s: 30.0,
            joint_counts: 10,
            joint_lead_counts: 40,
            dead_man: Duration::from_millis(300),
        }
    }

    fn jog() -> Jog {
        Jog::new(
            Limits::new(
                &RobotConfig::default(),
                &ControllerConfig::default(),
                steps(),
            )
            .unwrap(),
        )
    }

    fn telemetry(received_ns: u64, links: [i16; 2]) -> RobotTelemetry {
        let mut t = RobotTelemetry {
            received_ns,
            servo_pulse_us: [1500, 1400, 1000],
            ..Default::default()
        };
        t.nodes[node::LINK1] = NodeTelemetry {
            measured_counts: links[0],
            ..Default::default()
        };
        t.nodes[node::LINK2].measured_counts = links[1];
        t
    }

    /// A jog that has seen telemetry at `t_ms` with the links at 500 and 400 counts.
    fn seen(t_ms: u64) -> Jog {
        let mut j = jog();
        j.observe(&telemetry(t_ms * MS, [500, 400]));
        j
    }

    #[test]
    fn nothing_moves_before_the_first_key() {
        let mut j = seen(0);
        for (i, t) in [0, 20, 40, 5000].into_iter().enumerate() {
            let c = j.command(t * MS);
            assert!(c.has(flags::STOP), "{c:?}");
            assert_eq!(c.wheel_rim_mm_s, [0.0, 0.0]);
            assert_eq!(c.sequence, i as u32 + 1, "numbered from 1");
        }
        assert_eq!(j.dead_man(0), DeadMan::Stopped);
    }

    #[test]
    fn without_telemetry_a_key_moves_nothing() {
        let mut j = jog();
        assert!(matches!(j.key(Action::Faster, 0), Effect::Ignored(_)));
        assert!(j.command(0).has(flags::STOP));
        // Telemetry that stopped coming is no better.
        let mut j = seen(0);
        assert!(matches!(
            j.key(Action::Faster, 500 * MS),
            Effect::Ignored(_)
        ));
        assert!(!j.link_up(500 * MS));
    }

    #[test]
    fn arrows_step_the_speed_and_turn_within_the_platform_limits() {
        let mut j = seen(0);
        let l = ControllerConfig::default().platform;
        assert_eq!(j.key(Action::Faster, 0), Effect::Done);
        let c = j.command(MS);
        assert!(!c.has(flags::STOP) && !c.has(flags::ARM_ACTIVE), "{c:?}");
        assert_eq!(c.wheel_rim_mm_s, [20.0, 20.0]);
        for _ in 0..20 {
            j.key(Action::Faster, MS);
        }
        assert_eq!(j.command(MS).wheel_rim_mm_s, [l.max_speed_mm_s(); 2]);
        // Left turns counter-clockwise: the right wheel faster (eq 7.30's Δw).
        j.key(Action::TurnLeft, MS);
        let [left, right] = j.command(MS).wheel_rim_mm_s;
        assert_eq!(
            (left, right),
            (l.max_speed_mm_s() - 30.0, l.max_speed_mm_s() + 30.0)
        );
        for _ in 0..10 {
            j.key(Action::TurnRight, MS);
        }
        let [left, right] = j.command(MS).wheel_rim_mm_s;
        assert_eq!(right - left, -2.0 * l.max_turn_mm_s());
        for _ in 0..40 {
            j.key(Action::Slower, MS);
        }
        let [left, right] = j.command(MS).wheel_rim_mm_s;
        assert_eq!(
            left + right,
            -2.0 * l.max_speed_mm_s(),
            "backward, capped too"
        );
        // The servos keep what the robot outputs; the arm is not commanded.
        assert_eq!(j.command(MS).servo_pulse_us, [1500, 1400, 1000]);
    }

    #[test]
    fn the_dead_man_stops_the_wheels_and_the_next_key_starts_from_rest() {
        let mut j = seen(0);
        j.key(Action::Faster, 0);
        j.key(Action::Faster, 100 * MS);
        j.observe(&telemetry(350 * MS, [500, 400]));
        assert_eq!(
            j.dead_man(399 * MS),
            DeadMan::Armed(Duration::from_millis(1))
        );
        assert_eq!(j.command(399 * MS).wheel_rim_mm_s, [40.0, 40.0]);
        assert_eq!(j.dead_man(400 * MS), DeadMan::Tripped);
        let c = j.command(400 * MS);
        assert_eq!(c.wheel_rim_mm_s, [0.0, 0.0]);
        assert!(!c.has(flags::STOP), "the arm keeps its references");
        assert!(j.status(400 * MS).contains("dead man: wheels stopped"));
        j.key(Action::Faster, 420 * MS);
        assert_eq!(j.command(420 * MS).wheel_rim_mm_s, [20.0, 20.0]);
    }

    #[test]
    fn space_stops_everything_until_the_next_key() {
        let mut j = seen(0);
        j.key(Action::Faster, 0);
        j.key(Action::Link { link: 0, up: true }, 0);
        assert_eq!(j.key(Action::StopAll, 10 * MS), Effect::Done);
        let c = j.command(20 * MS);
        assert!(c.has(flags::STOP), "{c:?}");
        assert_eq!(j.dead_man(20 * MS), DeadMan::Stopped);
        j.key(Action::TurnLeft, 30 * MS);
        let c = j.command(30 * MS);
        assert_eq!(c.wheel_rim_mm_s, [-30.0, 30.0], "the speed was not kept");
        assert!(!c.has(flags::ARM_ACTIVE), "nor the arm's references");
    }

    #[test]
    fn link_keys_step_from_where_the_link_is_and_never_run_far_ahead() {
        let mut j = seen(0);
        assert_eq!(j.key(Action::Link { link: 1, up: false }, 0), Effect::Done);
        let c = j.command(0);
        assert!(c.has(flags::ARM_ACTIVE));
        assert_eq!(c.joint_ref_counts, [500, 390], "link 1 holds where it is");
        assert_eq!(c.joint_law, ControllerConfig::default().joints.law.code());
        for _ in 0..3 {
            assert_eq!(j.key(Action::Link { link: 1, up: false }, 0), Effect::Done);
        }
        assert_eq!(j.command(0).joint_ref_counts[1], 360);
        // The link has not moved: the fifth step would lead it by more than 40 counts.
        assert!(matches!(
            j.key(Action::Link { link: 1, up: false }, 0),
            Effect::Ignored(_)
        ));
        assert_eq!(j.command(0).joint_ref_counts[1], 360);
        // It follows: stepping resumes from the reference.
        j.observe(&telemetry(10 * MS, [500, 362]));
        j.key(Action::Link { link: 1, up: false }, 10 * MS);
        assert_eq!(j.command(10 * MS).joint_ref_counts, [500, 350]);
        // The dead man leaves the arm where it was sent.
        j.observe(&telemetry(390 * MS, [500, 352]));
        let c = j.command(400 * MS);
        assert_eq!(j.dead_man(400 * MS), DeadMan::Tripped);
        assert!(c.has(flags::ARM_ACTIVE), "{c:?}");
        assert_eq!(c.joint_ref_counts, [500, 350]);
    }

    #[test]
    fn link_references_stay_in_the_pots_range() {
        let mut j = jog();
        j.observe(&telemetry(0, [1020, 3]));
        j.key(Action::Link { link: 0, up: true }, 0);
        j.key(Action::Link { link: 1, up: false }, 0);
        assert_eq!(j.command(0).joint_ref_counts, [ADC_MAX_COUNTS, 0]);
    }

    #[test]
    fn fingers_take_the_robot_files_pulses() {
        let mut j = seen(0);
        let f = RobotConfig::default().fingers();
        j.key(Action::Fingers { closed: true }, 0);
        assert_eq!(j.command(0).servo_pulse_us, [1500, 1400, f.closed_us]);
        j.key(Action::Fingers { closed: false }, 0);
        assert_eq!(j.command(0).servo_pulse_us[2], f.open_us);
    }

    #[test]
    fn quit_stops() {
        let mut j = seen(0);
        j.key(Action::Faster, 0);
        assert_eq!(j.key(Action::Quit, 0), Effect::Quit);
        assert!(j.command(0).has(flags::STOP));
    }

    #[test]
    fn a_link_gone_quiet_is_a_stop() {
        let mut j = seen(0);
        j.key(Action::Faster, 0);
        j.key(Action::Faster, 150 * MS);
        assert!(j.command(150 * MS).wheel_rim_mm_s[0] > 0.0);
        assert!(j.command(250 * MS).has(flags::STOP));
        assert!(j.status(250 * MS).contains("link DOWN"));
    }

    #[test]
    fn the_status_says_speeds_joints_fingers_link_and_dead_man() {
        let mut j = seen(0);
        assert_eq!(
            j.status(0),
            "stopped: press a key | link up | fwd +0/100 turn +0/80 mm/s | wheels L +0 R +0 mm/s | link1 500 (ref 0) link2 400 (ref 0) | fingers open"
        );
        j.key(Action::Faster, 0);
        assert!(
            j.status(100 * MS)
                .starts_with("dead man 200 ms | link up | fwd +20/100"),
            "{}",
            j.status(100 * MS)
        );
        let mut j = jog();
        let s = j.status(0);
        assert!(
            s.starts_with("stopped: press a key | link DOWN (no bridge) |"),
            "{s}"
        );
        assert!(s.ends_with("| robot: no telemetry"), "{s}");
        j.observe_bridge(0);
        assert!(
            j.status(BRIDGE_GONE_AFTER.as_nanos() as u64)
                .contains("| link DOWN (bridge runs, the robot is silent) |")
        );
        assert!(
            j.status(BRIDGE_GONE_AFTER.as_nanos() as u64 + 1)
                .contains("| link DOWN (no bridge) |")
        );
    }

    #[test]
    fn steps_are_checked_against_the_limits() {
        let r = RobotConfig::default();
        let c = ControllerConfig::default();
        let with = |f: fn(&mut Steps)| {
            let mut s = steps();
            f(&mut s);
            Limits::new(&r, &c, s)
        };
        assert!(with(|_| {}).is_ok());
        let e = with(|s| s.speed_mm_s = 500.0).unwrap_err();
        assert_eq!(
            e,
            "--speed-step-mm-s 500: must be above 0 and at most controller.toml's platform.max_speed_mm_s (100 mm/s)"
        );
        assert!(
            with(|s| s.turn_mm_s = f64::NAN)
                .unwrap_err()
                .starts_with("--turn-step-mm-s")
        );
        assert!(with(|s| s.turn_mm_s = 0.0).is_err());
        assert!(
            with(|s| s.joint_counts = 0)
                .unwrap_err()
                .starts_with("--joint-step-counts")
        );
        assert!(
            with(|s| s.joint_counts = 41)
                .unwrap_err()
                .contains("at most --joint-lead-counts")
        );
        assert!(
            with(|s| s.joint_lead_counts = 2000)
                .unwrap_err()
                .starts_with("--joint-lead-counts 2000: must be 1..=1023")
        );
        assert!(with(|s| s.dead_man = Duration::ZERO).is_err());
    }
}
