//! Units between the pipeline and the wire: rim speeds in mm/s become back-EMF velocity counts
//! (eq 2.1–2.2 through the robot file's calibration), the controller file's gains become the
//! firmware's Q8/Q16 integers, and the robot's telemetry becomes the `robot/telemetry` message.

use momac_protocol::{BiasQ16, Command, Law, LawConfig, Telemetry, command_flags, watchdog_bits};
use momac_types::config::{BiasLine, ControllerConfig, RobotConfig};
use momac_types::msg::command::flags;
use momac_types::msg::telemetry::watchdog;
use momac_types::msg::{ActuatorCommand, JointLaw, NodeTelemetry, RobotTelemetry, Trace};

/// The largest velocity reference sent, counts: the EMF estimate's ADC span either side of its
/// 2.5 V zero (a wheel at 12 V no-load reads ≈ 385).
pub const WHEEL_REF_LIMIT_COUNTS: i16 = 511;

/// Converts between the pipeline's units and the firmware's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Units {
    wheel_radius_mm: f64,
    emf_counts_per_rad_s: f64,
}

impl Units {
    /// From the robot file.
    pub fn new(robot: &RobotConfig) -> Self {
        Self {
            wheel_radius_mm: robot.drive().wheel_radius_mm,
            emf_counts_per_rad_s: robot.wheel_emf_counts_per_rad_s(),
        }
    }

    /// A rim speed reference (mm/s, eq 7.30) as a wheel node's velocity reference: rad/s of the
    /// wheel times the EMF calibration, rounded, saturated at ±[`WHEEL_REF_LIMIT_COUNTS`].
    /// A non-finite speed (a bug upstream) gives 0: the wheel stops rather than runs away.
    pub fn wheel_counts(&self, rim_mm_s: f64) -> i16 {
        if !rim_mm_s.is_finite() {
            return 0;
        }
        let counts = rim_mm_s / self.wheel_radius_mm * self.emf_counts_per_rad_s;
        let limit = f64::from(WHEEL_REF_LIMIT_COUNTS);
        counts.round().clamp(-limit, limit) as i16
    }

    /// A wheel node's velocity counts back as a rim speed, mm/s.
    pub fn rim_mm_s(&self, counts: i16) -> f64 {
        f64::from(counts) / self.emf_counts_per_rad_s * self.wheel_radius_mm
    }

    /// The wire form of an actuator command (not a Stop: see [`ActuatorCommand::has`]).
    pub fn command(&self, cmd: &ActuatorCommand) -> Command {
        let mut wire_flags = 0;
        if cmd.has(flags::ARM_ACTIVE) {
            wire_flags |= command_flags::ARM_ACTIVE;
        }
        Command {
            wheel_ref_counts: [
                self.wheel_counts(cmd.wheel_rim_mm_s[0]),
                self.wheel_counts(cmd.wheel_rim_mm_s[1]),
            ],
            joint_ref_counts: cmd.joint_ref_counts.map(|c| c.min(1023)),
            servo_pulse_us: cmd.servo_pulse_us,
            flags: wire_flags,
        }
    }
}

/// A bias line in the firmware's Q16.
fn bias_q16(line: &BiasLine) -> BiasQ16 {
    let q = |v: f64| {
        (v * 65536.0)
            .round()
            .clamp(i32::MIN as f64, i32::MAX as f64) as i32
    };
    BiasQ16 {
        slope_q16: q(line.slope),
        offset_q16: q(line.offset),
    }
}

/// The wire code of a joint law.
pub fn wire_law(law: JointLaw) -> Law {
    match law {
        JointLaw::Pi => Law::Pi,
        JointLaw::PBias => Law::PBias,
    }
}

/// The four nodes' laws and gains from the controller file, with the links running `law`:
/// what `bridge` sends after every handshake and whenever control switches the links' law.
pub fn law_configs(controller: &ControllerConfig, law: JointLaw) -> [LawConfig; 4] {
    let zero = BiasQ16 {
        slope_q16: 0,
        offset_q16: 0,
    };
    let wheel = |node| LawConfig {
        node,
        law: Law::Pi,
        kp: controller.wheel_pi.kp as u32,
        ki: controller.wheel_pi.ki as u32,
        bias_minus: zero,
        bias_plus: zero,
    };
    let link = |i: usize| {
        let j = &controller.joints;
        match law {
            JointLaw::Pi => LawConfig {
                node: 2 + i as u8,
                law: Law::Pi,
                kp: j.pi[i].kp as u32,
                ki: j.pi[i].ki as u32,
                bias_minus: zero,
                bias_plus: zero,
            },
            JointLaw::PBias => LawConfig {
                node: 2 + i as u8,
                law: Law::PBias,
                kp: j.p_bias[i].kp as u32,
                ki: 0,
                bias_minus: bias_q16(&j.p_bias[i].bias_minus),
                bias_plus: bias_q16(&j.p_bias[i].bias_plus),
            },
        }
    };
    [wheel(0), wheel(1), link(0), link(1)]
}

/// The `robot/telemetry` message for a telemetry frame received at `received_ns`, carrying
/// the trace of the last command the robot acknowledged, the bridge's watchdog Stop and the
/// operator's hold.
pub fn telemetry(
    t: &Telemetry,
    telemetry_seq: u16,
    received_ns: u64,
    firmware_time_us: u64,
    acked_trace: Trace,
    bridge_stop: bool,
    operator_hold: bool,
) -> RobotTelemetry {
    let mut wd = 0;
    if t.watchdog & watchdog_bits::FIRMWARE_TRIPPED != 0 {
        wd |= watchdog::FIRMWARE_TRIPPED;
    }
    if bridge_stop {
        wd |= watchdog::BRIDGE_STOP;
    }
    RobotTelemetry {
        trace: acked_trace,
        firmware_time_us,
        received_ns,
        command_latency_ns: 0, // the bridge process fills in what it measured
        last_acked_sequence: u32::from(t.last_acked_seq),
        telemetry_sequence: u32::from(telemetry_seq),
        nodes: t.nodes.map(|n| NodeTelemetry {
            reference_counts: n.reference_counts,
            measured_counts: n.measured_counts,
            pwm: n.pwm,
            current_counts: n.current_counts,
        }),
        servo_pulse_us: t.servo_pulse_us,
        watchdog: wd,
        operator_hold: u8::from(operator_hold),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rim_speed_to_counts_and_back() {
        let u = Units::new(&RobotConfig::default());
        // 100 mm/s on a 50 mm wheel is 2 rad/s: 2 · 61.44 = 122.88 counts.
        assert_eq!(u.wheel_counts(100.0), 123);
        assert_eq!(u.wheel_counts(-100.0), -123);
        assert!((u.rim_mm_s(123) - 100.10).abs() < 0.01);
        assert_eq!(u.wheel_counts(1e6), WHEEL_REF_LIMIT_COUNTS);
        assert_eq!(u.wheel_counts(f64::NAN), 0);
    }

    #[test]
    fn controller_gains_become_firmware_integers() {
        let c = ControllerConfig::default();
        let laws = law_configs(&c, JointLaw::PBias);
        assert_eq!(laws.map(|l| l.node), [0, 1, 2, 3]);
        assert_eq!(laws[0].law, Law::Pi);
        assert_eq!((laws[0].kp, laws[0].ki), (400, 10));
        assert_eq!(laws[2].law, Law::PBias);
        assert_eq!(laws[2].kp, 1200);
        // u1− = −0.4374θ1 + 285.1043 in Q16.
        assert_eq!(
            laws[2].bias_minus.slope_q16,
            (-0.4374f64 * 65536.0).round() as i32
        );
        assert_eq!(
            laws[2].bias_minus.offset_q16,
            (285.1043f64 * 65536.0).round() as i32
        );
        let pi = law_configs(&c, JointLaw::Pi);
        assert_eq!((pi[3].law, pi[3].kp, pi[3].ki), (Law::Pi, 1400, 6));
    }
}
