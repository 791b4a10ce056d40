//! The gripper's hobby servos (thesis §2.3, §6.4): open loop from the PC's point of view, each
//! tracking the angle its pulse width commands with its own internal loop, modelled as a
//! first-order approach with a slew-rate limit. The pulse is output every servo frame (40 ms):
//! a new width takes effect at the next frame.

use momac_types::config::{FingerPulses, ServoRange};

use super::params::{HobbyServoParams, ServoParams};

/// Index of the pitch, roll and finger servos in pulse and angle arrays.
pub mod servo {
    /// Wrist pitch.
    pub const PITCH: usize = 0;
    /// Wrist roll.
    pub const ROLL: usize = 1;
    /// Fingers.
    pub const FINGERS: usize = 2;
}

/// One servo's tracker.
#[derive(Debug, Clone, Copy)]
struct Tracker {
    params: HobbyServoParams,
    angle_rad: f64,
    target_rad: f64,
}

impl Tracker {
    fn advance(&mut self, dt_s: f64) {
        let approach = (self.target_rad - self.angle_rad)
            * (1.0 - (-dt_s / self.params.time_constant_s).exp());
        let limit = self.params.max_rate_rad_s * dt_s;
        self.angle_rad += approach.clamp(-limit, limit);
    }
}

/// The three servos, their pulses and angles.
#[derive(Debug, Clone)]
pub struct Gripper {
    pitch_range: ServoRange,
    roll_range: ServoRange,
    fingers: FingerPulses,
    finger_open_rad: f64,
    trackers: [Tracker; 3],
    /// The latest pulses the main controller was given.
    commanded_us: [u16; 3],
    /// The pulses being output (latched at the last frame).
    output_us: [u16; 3],
}

impl Gripper {
    /// At rest at `pulses_us` (already output).
    pub fn new(
        params: &ServoParams,
        pitch_range: ServoRange,
        roll_range: ServoRange,
        fingers: FingerPulses,
        pulses_us: [u16; 3],
    ) -> Self {
        let tracker = |params| Tracker {
            params,
            angle_rad: 0.0,
            target_rad: 0.0,
        };
        let mut g = Self {
            pitch_range,
            roll_range,
            fingers,
            finger_open_rad: params.finger_open_rad,
            trackers: [
                tracker(params.pitch),
                tracker(params.roll),
                tracker(params.fingers),
            ],
            commanded_us: [0; 3],
            output_us: [0; 3],
        };
        g.command(pulses_us);
        g.frame();
        for t in &mut g.trackers {
            t.angle_rad = t.target_rad;
        }
        g
    }

    /// The centre pulses of pitch and roll and the open fingers: the gripper at power-up.
    pub fn rest_pulses(pitch: &ServoRange, roll: &ServoRange, fingers: &FingerPulses) -> [u16; 3] {
        let mid =
            |r: &ServoRange| ((u32::from(r.min_pulse_us) + u32::from(r.max_pulse_us)) / 2) as u16;
        [mid(pitch), mid(roll), fingers.open_us]
    }

    /// New pulse widths, µs, clamped to each servo's range; output from the next frame on.
    pub fn command(&mut self, pulses_us: [u16; 3]) {
        let (lo, hi) = (
            self.fingers.open_us.min(self.fingers.closed_us),
            self.fingers.open_us.max(self.fingers.closed_us),
        );
        self.commanded_us = [
            pulses_us[0].clamp(self.pitch_range.min_pulse_us, self.pitch_range.max_pulse_us),
            pulses_us[1].clamp(self.roll_range.min_pulse_us, self.roll_range.max_pulse_us),
            pulses_us[2].clamp(lo, hi),
        ];
    }

    /// A servo frame starts: the commanded pulses are output and become the servos' targets.
    pub fn frame(&mut self) {
        self.output_us = self.commanded_us;
        self.trackers[servo::PITCH].target_rad = self.pitch_range.angle_rad(self.output_us[0]);
        self.trackers[servo::ROLL].target_rad = self.roll_range.angle_rad(self.output_us[1]);
        self.trackers[servo::FINGERS].target_rad = self.finger_opening_rad(self.output_us[2]);
    }

    /// The finger opening a pulse commands: `finger_open_rad` at the open pulse, 0 at the
    /// closed one, linear between.
    fn finger_opening_rad(&self, pulse_us: u16) -> f64 {
        let (open, closed) = (
            f64::from(self.fingers.open_us),
            f64::from(self.fingers.closed_us),
        );
        if open == closed {
            // robot.toml rejects it; a config built in code gets open fingers, not a NaN.
            return self.finger_open_rad;
        }
        let t = (f64::from(pulse_us) - closed) / (open - closed);
        self.finger_open_rad * t.clamp(0.0, 1.0)
    }

    /// Advances the servos by `dt_s`.
    pub fn advance(&mut self, dt_s: f64) {
        for t in &mut self.trackers {
            t.advance(dt_s);
        }
    }

    /// The pulses being output, µs.
    pub fn output_us(&self) -> [u16; 3] {
        self.output_us
    }

    /// Pitch and roll angles and the finger opening, rad.
    pub fn angles_rad(&self) -> [f64; 3] {
        self.trackers.map(|t| t.angle_rad)
    }
}
