//! The 2-link arm in its vertical plane: Euler–Lagrange dynamics (eq 3.76, 3.84–3.92 as
//! corrected by SPEC §6), springs, gear friction with sticking, end stops, and the two link
//! motors (eq 6.1–6.4 with the inductance neglected, as eq 6.7 does).
//!
//! `M(q)q'' + C(q,q')q' + G(q) = τ_motor + τ_spring − B·q' + τ_friction`, with
//!
//! - `M11 = m1·lc1² + m2·(l1² + lc2² + 2·l1·lc2·cos θ2) + I1 + I2 + J1`,
//!   `M12 = m2·(lc2² + l1·lc2·cos θ2) + I2`, `M22 = m2·lc2² + I2 + J2` (J: the rotors
//!   reflected through their gears; the thesis's M11 lacks the 2);
//! - `C·q' = m2·l1·lc2·sin θ2 · [−(2·θ1'·θ2' + θ2'²), θ1'²]`;
//! - `G = g·[(m1·lc1 + m2·l1)·cos θ1 + m2·lc2·cos θ12, m2·lc2·cos θ12]` (the thesis has
//!   `l2` for `lc2` in G2);
//! - spring `τ_k = −k·(θ − θ_rest)` per joint;
//! - breakaway friction `f0 + μ·|G − τ_k|` per joint, sliding friction a fixed fraction of it.
//!
//! Angles in rad (the thesis's θ1 from the forward axis, θ2 relative, positive
//! counter-clockwise seen from +z of Fm, which is the direction the potentiometer count grows);
//! SI units inside.

use super::params::{GRAVITY_M_S2, LinkParams};
use super::stick::{Dof2, Stop, settle_velocity};

/// Rates beyond this are clamped (no motor here gets near it: a guard against a bad parameter
/// set turning into infinities).
const MAX_RATE_RAD_S: f64 = 200.0;

/// The arm's parameters in SI, with the robot's link lengths.
#[derive(Debug, Clone)]
pub struct Arm {
    links: [LinkParams; 2],
    /// Link lengths, m.
    length_m: [f64; 2],
    /// Centres of mass, m.
    com_m: [f64; 2],
    /// Joint angles, rad.
    q: [f64; 2],
    /// Joint rates, rad/s.
    v: [f64; 2],
}

impl Arm {
    /// The arm at rest at `q` (which must be within the stops; the caller checks).
    pub fn new(links: [LinkParams; 2], length_mm: [f64; 2], q: [f64; 2]) -> Self {
        Self {
            links,
            length_m: length_mm.map(|l| l * 1e-3),
            com_m: [links[0].com_mm * 1e-3, links[1].com_mm * 1e-3],
            q,
            v: [0.0; 2],
        }
    }

    /// Joint angles, rad.
    pub fn angles(&self) -> [f64; 2] {
        self.q
    }

    /// Joint rates, rad/s.
    pub fn rates(&self) -> [f64; 2] {
        self.v
    }

    /// `M(q)`.
    pub fn mass_matrix(&self, q: [f64; 2]) -> [[f64; 2]; 2] {
        let [p1, p2] = &self.links;
        let (l1, lc1, lc2) = (self.length_m[0], self.com_m[0], self.com_m[1]);
        let c2 = q[1].cos();
        let m11 = p1.mass_kg * lc1 * lc1
            + p2.mass_kg * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2)
            + p1.inertia_kg_m2
            + p2.inertia_kg_m2
            + p1.rotor_inertia_kg_m2;
        let m12 = p2.mass_kg * (lc2 * lc2 + l1 * lc2 * c2) + p2.inertia_kg_m2;
        let m22 = p2.mass_kg * lc2 * lc2 + p2.inertia_kg_m2 + p2.rotor_inertia_kg_m2;
        [[m11, m12], [m12, m22]]
    }

    /// `C(q, q')·q'`, N·m.
    pub fn coriolis(&self, q: [f64; 2], v: [f64; 2]) -> [f64; 2] {
        let h = self.links[1].mass_kg * self.length_m[0] * self.com_m[1] * q[1].sin();
        [-h * (2.0 * v[0] * v[1] + v[1] * v[1]), h * v[0] * v[0]]
    }

    /// `G(q)`: the torques that hold the links against gravity, N·m.
    pub fn gravity(&self, q: [f64; 2]) -> [f64; 2] {
        let [p1, p2] = &self.links;
        let c1 = q[0].cos();
        let c12 = (q[0] + q[1]).cos();
        let g2 = p2.mass_kg * GRAVITY_M_S2 * self.com_m[1] * c12;
        [
            (p1.mass_kg * self.com_m[0] + p2.mass_kg * self.length_m[0]) * GRAVITY_M_S2 * c1 + g2,
            g2,
        ]
    }

    /// The springs' torques on the joints, N·m.
    pub fn spring(&self, q: [f64; 2]) -> [f64; 2] {
        [0, 1].map(|i| -self.links[i].spring_nm_per_rad * (q[i] - self.links[i].spring_rest_rad))
    }

    /// The static load each gear holds at `q`, N·m: what the motor must supply to hold the
    /// link still without friction, `G − τ_spring`.
    pub fn static_load(&self, q: [f64; 2]) -> [f64; 2] {
        let (g, k) = (self.gravity(q), self.spring(q));
        [g[0] - k[0], g[1] - k[1]]
    }

    /// Breakaway friction at `q`, N·m: `f0 + μ·|static load|`.
    pub fn breakaway(&self, q: [f64; 2]) -> [f64; 2] {
        let load = self.static_load(q);
        [0, 1]
            .map(|i| self.links[i].breakaway_nm + self.links[i].breakaway_per_load * load[i].abs())
    }

    #[cfg(test)]
    /// Potential energy (gravity and springs) relative to the links horizontal and the
    /// springs at rest, J.
    pub fn potential_energy(&self, q: [f64; 2]) -> f64 {
        let [p1, p2] = &self.links;
        let y1 = self.com_m[0] * q[0].sin();
        let y2 = self.length_m[0] * q[0].sin() + self.com_m[1] * (q[0] + q[1]).sin();
        let springs: f64 = self
            .links
            .iter()
            .zip(q)
            .map(|(l, qi)| 0.5 * l.spring_nm_per_rad * (qi - l.spring_rest_rad).powi(2))
            .sum();
        GRAVITY_M_S2 * (p1.mass_kg * y1 + p2.mass_kg * y2) + springs
    }

    #[cfg(test)]
    /// Kinetic energy `½·q'ᵀ·M·q'`, J.
    pub fn kinetic_energy(&self) -> f64 {
        let m = self.mass_matrix(self.q);
        let v = self.v;
        0.5 * (m[0][0] * v[0] * v[0] + 2.0 * m[0][1] * v[0] * v[1] + m[1][1] * v[1] * v[1])
    }

    /// The current each motor draws from its bridge (bridge sign), A, at the bridge voltages
    /// `volts` (a reversed motor turns the joint the other way, and its back-EMF is seen the
    /// other way round by the bridge).
    pub fn currents(&self, volts: [f64; 2]) -> [f64; 2] {
        [0, 1].map(|i| {
            let p = self.links[i].polarity.sign() as f64;
            self.links[i].motor.current_a(volts[i], p * self.v[i])
        })
    }

    /// Advances the arm by `dt_s` under bridge voltages `volts` (held over the step):
    /// semi-implicit Euler with the stuck set resolved at the start of the step, end stops as
    /// inelastic contacts. Returns the bridge currents at the start of the step, A.
    pub fn step(&mut self, volts: [f64; 2], dt_s: f64) -> [f64; 2] {
        let currents = self.currents(volts);
        let (q, v) = (self.q, self.v);
        let c = self.coriolis(q, v);
        let g = self.gravity(q);
        let k = self.spring(q);
        let breakaway = self.breakaway(q);
        let force = [0, 1].map(|i| {
            let link = &self.links[i];
            let p = link.polarity.sign() as f64;
            p * link.motor.torque_nm(currents[i]) + k[i]
                - g[i]
                - c[i]
                - link.motor.viscous_nm_s_per_rad * v[i]
        });
        let stop = [0, 1].map(|i| {
            let link = &self.links[i];
            if q[i] <= link.min_rad && v[i] <= 0.0 {
                Stop::Lower
            } else if q[i] >= link.max_rad && v[i] >= 0.0 {
                Stop::Upper
            } else {
                Stop::Free
            }
        });
        let solution = Dof2 {
            mass: self.mass_matrix(q),
            force,
            velocity: v,
            static_friction: breakaway,
            kinetic_friction: [0, 1].map(|i| self.links[i].kinetic_ratio * breakaway[i]),
            stop,
        }
        .solve();
        for i in 0..2 {
            let link = &self.links[i];
            let next = settle_velocity(v[i], solution.acceleration[i], solution.stuck[i], dt_s)
                .clamp(-MAX_RATE_RAD_S, MAX_RATE_RAD_S);
            let mut angle = q[i] + next * dt_s;
            let mut rate = next;
            // Inelastic stops: the link stays on the stop, its rate into it is lost.
            if angle <= link.min_rad {
                angle = link.min_rad;
                rate = rate.max(0.0);
            } else if angle >= link.max_rad {
                angle = link.max_rad;
                rate = rate.min(0.0);
            }
            debug_assert!(
                angle.is_finite() && rate.is_finite(),
                "arm state not finite"
            );
            self.q[i] = angle;
            self.v[i] = rate;
        }
        currents
    }

    /// Sets the state (tests).
    #[cfg(test)]
    pub fn set_state(&mut self, q: [f64; 2], v: [f64; 2]) {
        self.q = q;
        self.v = v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::params::BodyParams;

    fn arm() -> Arm {
        Arm::new(BodyParams::default().links, [300.0, 250.0], [0.0, 0.0])
    }

    /// `G = ∂P/∂q` (SPEC §6's corrected G2 is the derivative of the potential energy) and the
    /// springs' torque is `−∂P_spring/∂q`: checked by central differences.
    #[test]
    fn gravity_and_springs_are_the_gradient_of_the_potential() {
        let a = arm();
        for q in [[0.0, 0.0], [0.7, -1.2], [-0.5, 0.1], [2.0, -2.5]] {
            let (g, k) = (a.gravity(q), a.spring(q));
            for i in 0..2 {
                let h = 1e-6;
                let (mut qp, mut qm) = (q, q);
                qp[i] += h;
                qm[i] -= h;
                let dp = (a.potential_energy(qp) - a.potential_energy(qm)) / (2.0 * h);
                assert!(
                    (dp - (g[i] - k[i])).abs() < 1e-6,
                    "q {q:?} joint {i}: {dp} vs {}",
                    g[i] - k[i]
                );
            }
        }
    }

    /// `C·q'` from the Christoffel symbols of `M` (eq 3.73): `(C q')_k = Σ_ij c_ijk q'_i q'_j`
    /// with `c_ijk = ½(∂M_kj/∂q_i + ∂M_ki/∂q_j − ∂M_ij/∂q_k)`, by differences of `M`.
    #[test]
    fn coriolis_matches_the_christoffel_symbols_of_m() {
        let a = arm();
        let q = [0.4, -0.9];
        let v = [0.7, -1.3];
        let h = 1e-6;
        let dm = |k: usize| {
            let (mut qp, mut qm) = (q, q);
            qp[k] += h;
            qm[k] -= h;
            let (p, m) = (a.mass_matrix(qp), a.mass_matrix(qm));
            [0, 1].map(|r| [0, 1].map(|c| (p[r][c] - m[r][c]) / (2.0 * h)))
        };
        let d = [dm(0), dm(1)];
        let c = a.coriolis(q, v);
        for k in 0..2 {
            let mut sum = 0.0;
            for i in 0..2 {
                for j in 0..2 {
                    let cijk = 0.5 * (d[i][k][j] + d[j][k][i] - d[k][i][j]);
                    sum += cijk * v[i] * v[j];
                }
            }
            assert!((sum - c[k]).abs() < 1e-6, "k {k}: {sum} vs {}", c[k]);
        }
    }

    #[test]
    fn the_mass_matrix_is_symmetric_positive_definite() {
        let a = arm();
        for t2 in [-2.8, -1.0, 0.0, 0.2] {
            let m = a.mass_matrix([0.3, t2]);
            assert_eq!(m[0][1], m[1][0]);
            assert!(m[0][0] > 0.0 && m[0][0] * m[1][1] - m[0][1] * m[1][0] > 0.0);
        }
    }
}
