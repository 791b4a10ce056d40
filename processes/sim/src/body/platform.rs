//! The differential-drive platform with wheel dynamics (eq 3.17–3.27).
//!
//! The wheels roll without slipping (no lateral or longitudinal slip: the constraint force λ
//! of eq 3.17 is whatever keeps them rolling), so the two wheel angles are the platform's
//! degrees of freedom. With the rim speeds `v_l = r·φ_l'`, `v_r = r·φ_r'`, `v = (v_l + v_r)/2`
//! and `ω = (v_r − v_l)/b` (eq 3.27 with `2L = b`), the kinetic energy
//! `½·m_v·v² + ½·I_v·ω² + ½·J_w·(φ_l'² + φ_r'²)` gives the wheel-space mass matrix
//!
//! `M = [[a + J_w, c], [c, a + J_w]]`, `a = m_v·r²/4 + I_v·r²/b²`, `c = m_v·r²/4 − I_v·r²/b²`,
//!
//! and eq 3.22–3.23 (`v' = τ_l/m_v`, `ω' = τ_a/I_v`, with the motor torques of eq 3.18) become
//! `M·φ'' = τ_motor − B·φ' + τ_friction` per wheel. The pose follows eq 3.27, integrated exactly
//! over each step with the mean wheel speeds ([`DriveGeometry::integrate`]).

use momac_types::geometry::{DriveGeometry, Pose2};

use super::params::{PlatformParams, WheelParams};
use super::stick::{Dof2, Stop, settle_velocity};

/// Wheel rates beyond this are clamped (a guard, far above any motor's reach).
const MAX_RATE_RAD_S: f64 = 200.0;

/// The platform: pose, wheel speeds, and their dynamics.
#[derive(Debug, Clone)]
pub struct Platform {
    wheels: WheelParams,
    drive: DriveGeometry,
    mass: [[f64; 2]; 2],
    pose: Pose2,
    /// Left, right wheel angular speeds, rad/s (positive rolls forward).
    omega: [f64; 2],
}

impl Platform {
    /// At rest at `pose`.
    pub fn new(
        platform: &PlatformParams,
        wheels: WheelParams,
        drive: DriveGeometry,
        pose: Pose2,
    ) -> Self {
        let r = drive.wheel_radius_mm * 1e-3;
        let b = drive.track_width_mm * 1e-3;
        let linear = platform.mass_kg * r * r / 4.0;
        let angular = platform.yaw_inertia_kg_m2 * r * r / (b * b);
        let diag = linear + angular + wheels.inertia_kg_m2;
        let off = linear - angular;
        Self {
            wheels,
            drive,
            mass: [[diag, off], [off, diag]],
            pose,
            omega: [0.0; 2],
        }
    }

    /// The pose, mm and rad.
    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Left and right wheel speeds, rad/s.
    pub fn wheel_rad_s(&self) -> [f64; 2] {
        self.omega
    }

    /// The wheel-space mass matrix, kg·m².
    #[cfg(test)]
    pub fn mass_matrix(&self) -> [[f64; 2]; 2] {
        self.mass
    }

    /// Advances by `dt_s` under the bridge voltages `volts` (left, right), held over the step.
    /// Returns the motor currents at the start of the step, A.
    pub fn step(&mut self, volts: [f64; 2], dt_s: f64) -> [f64; 2] {
        let motor = self.wheels.motor;
        let w = self.omega;
        let currents = [0, 1].map(|i| motor.current_a(volts[i], w[i]));
        let force =
            [0, 1].map(|i| motor.torque_nm(currents[i]) - motor.viscous_nm_s_per_rad * w[i]);
        let solution = Dof2 {
            mass: self.mass,
            force,
            velocity: w,
            static_friction: [self.wheels.static_nm; 2],
            kinetic_friction: [self.wheels.kinetic_nm; 2],
            stop: [Stop::Free; 2],
        }
        .solve();
        let next = [0, 1].map(|i| {
            settle_velocity(w[i], solution.acceleration[i], solution.stuck[i], dt_s)
                .clamp(-MAX_RATE_RAD_S, MAX_RATE_RAD_S)
        });
        // Eq 3.27 over the step with the mean rim speeds (exact for a linear change of the
        // heading rate only in the limit; the step is ≤ 1 ms).
        let rim = [0, 1].map(|i| self.drive.rim_speed_mm_s(0.5 * (w[i] + next[i])));
        self.pose = self.drive.integrate(self.pose, rim[0], rim[1], dt_s);
        self.omega = next;
        debug_assert!(
            self.pose.x_mm.is_finite()
                && self.pose.y_mm.is_finite()
                && self.pose.theta_rad.is_finite(),
            "pose not finite"
        );
        currents
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::params::BodyParams;

    /// The wheel-space mass matrix gives the platform's kinetic energy of eq 3.17 (mass,
    /// inertia) plus the wheels'.
    #[test]
    fn mass_matrix_is_the_kinetic_energy_of_eq_3_17() {
        let p = BodyParams::default();
        let drive = DriveGeometry::THESIS_ASSUMED;
        let plat = Platform::new(&p.platform, p.wheels, drive, Pose2::default());
        let m = plat.mass_matrix();
        let (r, b) = (0.05, 0.32);
        for w in [[1.0, 1.0], [2.0, -1.0], [0.3, 4.0]] {
            let ke =
                0.5 * (m[0][0] * w[0] * w[0] + 2.0 * m[0][1] * w[0] * w[1] + m[1][1] * w[1] * w[1]);
            let v = r * (w[0] + w[1]) / 2.0;
            let om = r * (w[1] - w[0]) / b;
            let expect = 0.5 * p.platform.mass_kg * v * v
                + 0.5 * p.platform.yaw_inertia_kg_m2 * om * om
                + 0.5 * p.wheels.inertia_kg_m2 * (w[0] * w[0] + w[1] * w[1]);
            assert!((ke - expect).abs() < 1e-12, "{ke} vs {expect}");
        }
    }
}
