//! Coulomb friction with sticking for two coupled degrees of freedom (Karnopp's model), and
//! end stops as one-sided sticking.
//!
//! A joint at rest stays at rest while the torque it would take to keep it there is within
//! its breakaway friction; only then does it slide, against the (smaller) kinetic friction.
//! With two coupled joints (`M` not diagonal) the torque a stuck joint must resist depends on
//! the other's acceleration, so the stuck set is found by solving the constrained system and
//! releasing the joints whose required holding torque exceeds their breakaway. An end stop is
//! the same constraint with an unlimited holding torque on one side.

/// Velocities below this count as rest, rad/s. Joints that come to rest are set to exactly 0
/// (see [`settle_velocity`]), so this only catches round-off.
pub const REST_RAD_S: f64 = 1e-9;

/// Where a joint is against its end stops.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// Between the stops.
    Free,
    /// On the lower stop (it can push the joint up with any torque).
    Lower,
    /// On the upper stop.
    Upper,
}

/// One instant of a two-degree-of-freedom system `M·a = force + friction`.
#[derive(Debug, Clone, Copy)]
pub struct Dof2 {
    /// Mass matrix (symmetric, positive definite).
    pub mass: [[f64; 2]; 2],
    /// Every generalised force except Coulomb friction and stop reactions.
    pub force: [f64; 2],
    /// Velocities.
    pub velocity: [f64; 2],
    /// Breakaway friction magnitudes.
    pub static_friction: [f64; 2],
    /// Sliding friction magnitudes (≤ breakaway).
    pub kinetic_friction: [f64; 2],
    /// End-stop contact.
    pub stop: [Stop; 2],
}

/// What [`Dof2::solve`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solution {
    /// Accelerations (zero for stuck joints).
    pub acceleration: [f64; 2],
    /// Which joints are held (by friction or a stop) this instant.
    pub stuck: [bool; 2],
}

impl Dof2 {
    /// The accelerations, with the stuck set resolved.
    pub fn solve(&self) -> Solution {
        let mut stuck = [
            self.velocity[0].abs() < REST_RAD_S,
            self.velocity[1].abs() < REST_RAD_S,
        ];
        // Direction a released joint starts sliding in (its friction opposes it).
        let mut start_dir = [0.0f64; 2];
        let mut acc = [0.0; 2];
        // Each pass can only release joints; two joints settle in at most three passes.
        for _ in 0..3 {
            acc = self.accelerations(stuck, start_dir);
            let mut changed = false;
            for i in 0..2 {
                if !stuck[i] {
                    continue;
                }
                let j = 1 - i;
                // Torque friction (or the stop) must supply to keep joint i still.
                let required = self.mass[i][j] * acc[j] - self.force[i];
                let (lo, hi) = self.holding_range(i);
                if required < lo || required > hi {
                    stuck[i] = false;
                    // It slides the way the net torque pushes it.
                    start_dir[i] = -required.signum();
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        Solution {
            acceleration: acc,
            stuck,
        }
    }

    /// The holding torque friction and stops can supply to joint `i`.
    fn holding_range(&self, i: usize) -> (f64, f64) {
        let s = self.static_friction[i];
        match self.stop[i] {
            Stop::Free => (-s, s),
            Stop::Lower => (-s, f64::INFINITY),
            Stop::Upper => (f64::NEG_INFINITY, s),
        }
    }

    /// Sliding friction on a free joint: against its velocity, or against the direction it
    /// breaks away in when it starts from rest.
    fn sliding_friction(&self, i: usize, start_dir: f64) -> f64 {
        let v = self.velocity[i];
        let dir = if v.abs() >= REST_RAD_S {
            v.signum()
        } else {
            start_dir
        };
        -self.kinetic_friction[i] * dir
    }

    /// Accelerations with the joints in `stuck` held still.
    fn accelerations(&self, stuck: [bool; 2], start_dir: [f64; 2]) -> [f64; 2] {
        let rhs = [
            self.force[0] + self.sliding_friction(0, start_dir[0]),
            self.force[1] + self.sliding_friction(1, start_dir[1]),
        ];
        let m = &self.mass;
        match stuck {
            [true, true] => [0.0, 0.0],
            [false, true] => [rhs[0] / m[0][0], 0.0],
            [true, false] => [0.0, rhs[1] / m[1][1]],
            [false, false] => {
                let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
                [
                    (m[1][1] * rhs[0] - m[0][1] * rhs[1]) / det,
                    (m[0][0] * rhs[1] - m[1][0] * rhs[0]) / det,
                ]
            }
        }
    }
}

/// The velocity after one semi-implicit Euler step of a joint: held joints stay at exactly 0,
/// and a sliding joint whose velocity would change sign stops instead (Coulomb friction cannot
/// reverse a motion; whether it then sticks or slides back is decided next step).
pub fn settle_velocity(velocity: f64, acceleration: f64, stuck: bool, dt_s: f64) -> f64 {
    if stuck {
        return 0.0;
    }
    let next = velocity + acceleration * dt_s;
    if velocity.abs() >= REST_RAD_S && next.signum() != velocity.signum() {
        0.0
    } else {
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sys(force: [f64; 2], velocity: [f64; 2]) -> Dof2 {
        Dof2 {
            mass: [[2.0, 0.5], [0.5, 1.0]],
            force,
            velocity,
            static_friction: [1.0, 1.0],
            kinetic_friction: [0.8, 0.8],
            stop: [Stop::Free; 2],
        }
    }

    #[test]
    fn at_rest_below_breakaway_stays_at_rest() {
        let s = sys([0.9, -0.9], [0.0, 0.0]).solve();
        assert_eq!(s.stuck, [true, true]);
        assert_eq!(s.acceleration, [0.0, 0.0]);
    }

    #[test]
    fn above_breakaway_slides_against_kinetic_friction() {
        // Joint 0 breaks away (1.2 > 1.0); joint 1 is pushed by the coupling but holds.
        let s = sys([1.2, 0.0], [0.0, 0.0]).solve();
        assert_eq!(s.stuck, [false, true]);
        assert!((s.acceleration[0] - (1.2 - 0.8) / 2.0).abs() < 1e-12);
        // Negative direction too.
        let s = sys([-1.2, 0.0], [0.0, 0.0]).solve();
        assert!((s.acceleration[0] + 0.2).abs() < 1e-12);
    }

    #[test]
    fn coupling_can_break_the_other_joint_loose() {
        // Joint 0 accelerates hard; holding joint 1 still would need 0.5·a0 > 1.0.
        let s = sys([10.8, 0.0], [0.0, 0.0]).solve();
        assert_eq!(s.stuck, [false, false]);
        // Both free: M·a = force + friction with friction opposing each start direction.
        let a = s.acceleration;
        let f1 = 0.8 * -(a[1].signum());
        assert!((2.0 * a[0] + 0.5 * a[1] - (10.8 - 0.8)).abs() < 1e-9);
        assert!((0.5 * a[0] + a[1] - f1).abs() < 1e-9);
        assert!(a[1] < 0.0);
    }

    #[test]
    fn moving_joints_feel_kinetic_friction_against_their_velocity() {
        let s = sys([0.0, 0.0], [1.0, -1.0]).solve();
        assert_eq!(s.stuck, [false, false]);
        // M·a = [−0.8, +0.8].
        let a = s.acceleration;
        assert!((2.0 * a[0] + 0.5 * a[1] + 0.8).abs() < 1e-12);
        assert!((0.5 * a[0] + a[1] - 0.8).abs() < 1e-12);
    }

    #[test]
    fn stops_hold_one_way_only() {
        let mut d = sys([-50.0, 0.0], [0.0, 0.0]);
        d.stop[0] = Stop::Lower;
        assert!(d.solve().stuck[0], "pushed into the lower stop: held");
        d.force[0] = 50.0;
        assert!(!d.solve().stuck[0], "pulled off the lower stop: free");
        d.stop[0] = Stop::Upper;
        assert!(d.solve().stuck[0]);
    }

    #[test]
    fn friction_stops_a_motion_without_reversing_it() {
        assert_eq!(settle_velocity(0.001, -1.0, false, 0.01), 0.0);
        assert_eq!(settle_velocity(-0.001, 1.0, false, 0.01), 0.0);
        assert!((settle_velocity(1.0, -1.0, false, 0.01) - 0.99).abs() < 1e-12);
        assert_eq!(settle_velocity(1.0, 5.0, true, 0.01), 0.0);
        // From rest it may start either way.
        assert!(settle_velocity(0.0, -1.0, false, 0.01) < 0.0);
    }
}
