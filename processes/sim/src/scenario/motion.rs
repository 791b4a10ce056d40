//! Scripted target motion: where a target that nobody holds is at sim time `t`, in closed form.
//!
//! Every motion starts at the target's t = 0 position (`[target] position_mm` of the file), so
//! the file states one start point and the motion says only how it goes on from there. Closed
//! form rather than integrated: a camera frame rendered at `t` and a recording read back later
//! agree to the last bit on where the LED was, whatever the step size of the simulation.
//!
//! Times before 0 are taken as 0 (the target waits at its start).

use std::f64::consts::TAU;

use nalgebra::{Point3, Vector3};
use serde::Deserialize;

/// The sense of a circular motion, seen from above (`F0` z up).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// Counter-clockwise (the heading grows).
    Ccw,
    /// Clockwise.
    Cw,
}

/// How the target moves while it is not held. Positions in `F0`, mm.
#[derive(Debug, Clone, PartialEq)]
pub enum Motion {
    /// Stays at its start.
    Static,
    /// From the start straight to `to_mm` at constant speed; there it stops, or with `repeat`
    /// goes back to the start and on, back and forth.
    Line {
        /// The far end of the line, `F0` mm.
        to_mm: [f64; 3],
        /// Speed along the line, mm/s.
        speed_mm_s: f64,
        /// Back and forth forever (`true`) or stop at `to_mm`.
        repeat: bool,
    },
    /// A horizontal circle through the start around a vertical axis through `centre_xy_mm`, at
    /// the start's height; the radius is the start's horizontal distance from the centre.
    Circle {
        /// The centre's x, y in `F0`, mm.
        centre_xy_mm: [f64; 2],
        /// Speed along the circle, mm/s.
        speed_mm_s: f64,
        /// Sense of rotation.
        direction: Direction,
    },
    /// Through `points_mm` in order at constant speed along straight segments; at the last it
    /// stops, or with `repeat` goes straight back to the start and round again (a closed loop).
    Waypoints {
        /// The points after the start, `F0` mm.
        points_mm: Vec<[f64; 3]>,
        /// Speed along the path, mm/s.
        speed_mm_s: f64,
        /// Loop forever (`true`) or stop at the last point.
        repeat: bool,
    },
}

impl Motion {
    /// The speed along the path, mm/s (0 for a static target).
    pub fn speed_mm_s(&self) -> f64 {
        match self {
            Motion::Static => 0.0,
            Motion::Line { speed_mm_s, .. }
            | Motion::Circle { speed_mm_s, .. }
            | Motion::Waypoints { speed_mm_s, .. } => *speed_mm_s,
        }
    }

    /// The circle's radius for a target starting at `start_mm`, mm (`None` unless a circle).
    pub fn circle_radius_mm(&self, start_mm: [f64; 3]) -> Option<f64> {
        match self {
            Motion::Circle { centre_xy_mm, .. } => {
                Some((start_mm[0] - centre_xy_mm[0]).hypot(start_mm[1] - centre_xy_mm[1]))
            }
            _ => None,
        }
    }
}

/// A [`Motion`] compiled for one start point: what [`crate::scenario::World`] evaluates every
/// step, without allocating.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    kind: Kind,
}

#[derive(Debug, Clone, PartialEq)]
enum Kind {
    Fixed(Point3<f64>),
    Polyline {
        /// Vertices, start first; a closed path repeats the start at the end.
        points: Vec<Point3<f64>>,
        /// Path length from the start to each vertex, mm (`cumulative[0] = 0`).
        cumulative_mm: Vec<f64>,
        closed: bool,
        speed_mm_s: f64,
    },
    Circle {
        centre: Point3<f64>,
        radius_mm: f64,
        phase0_rad: f64,
        /// Signed angular rate, rad/s (positive counter-clockwise).
        omega_rad_s: f64,
    },
}

impl Trajectory {
    /// `motion` starting from `start_mm` at t = 0.
    ///
    /// A path of zero length (or a circle of zero radius) is a static target: the scenario
    /// parser refuses those, this only keeps hand-built motions from dividing by zero.
    pub fn new(start_mm: [f64; 3], motion: &Motion) -> Self {
        let start = Point3::from(start_mm);
        let kind = match motion {
            Motion::Static => Kind::Fixed(start),
            Motion::Line {
                to_mm,
                speed_mm_s,
                repeat,
            } => polyline(start, std::slice::from_ref(to_mm), *speed_mm_s, *repeat),
            Motion::Waypoints {
                points_mm,
                speed_mm_s,
                repeat,
            } => polyline(start, points_mm, *speed_mm_s, *repeat),
            Motion::Circle {
                centre_xy_mm,
                speed_mm_s,
                direction,
            } => {
                let centre = Point3::new(centre_xy_mm[0], centre_xy_mm[1], start.z);
                let radius_mm = (start - centre).norm();
                if radius_mm > 0.0 && radius_mm.is_finite() {
                    let sign = match direction {
                        Direction::Ccw => 1.0,
                        Direction::Cw => -1.0,
                    };
                    Kind::Circle {
                        centre,
                        radius_mm,
                        phase0_rad: (start.y - centre.y).atan2(start.x - centre.x),
                        omega_rad_s: sign * speed_mm_s / radius_mm,
                    }
                } else {
                    Kind::Fixed(start)
                }
            }
        };
        Self { kind }
    }

    /// Where the target is at `t_s`, `F0` mm.
    pub fn position_at(&self, t_s: f64) -> Point3<f64> {
        let t = clamp_time(t_s);
        match &self.kind {
            Kind::Fixed(p) => *p,
            Kind::Polyline {
                points,
                cumulative_mm,
                closed,
                speed_mm_s,
            } => {
                let (i, frac) = locate(cumulative_mm, *closed, speed_mm_s * t);
                points[i] + (points[i + 1] - points[i]) * frac
            }
            Kind::Circle {
                centre,
                radius_mm,
                phase0_rad,
                omega_rad_s,
            } => {
                let phase = phase_at(*phase0_rad, *omega_rad_s, t);
                centre + Vector3::new(radius_mm * phase.cos(), radius_mm * phase.sin(), 0.0)
            }
        }
    }

    /// The target's velocity at `t_s`, `F0` mm/s: zero while static or stopped at the end of
    /// an open path; at a vertex, the velocity of the segment it is leaving.
    pub fn velocity_at(&self, t_s: f64) -> Vector3<f64> {
        let t = clamp_time(t_s);
        match &self.kind {
            Kind::Fixed(_) => Vector3::zeros(),
            Kind::Polyline {
                points,
                cumulative_mm,
                closed,
                speed_mm_s,
            } => {
                let s = speed_mm_s * t;
                let total = cumulative_mm[cumulative_mm.len() - 1];
                if !closed && s >= total {
                    return Vector3::zeros();
                }
                let (i, _) = locate(cumulative_mm, *closed, s);
                let d = points[i + 1] - points[i];
                let n = d.norm();
                if n > 0.0 {
                    d * (speed_mm_s / n)
                } else {
                    Vector3::zeros()
                }
            }
            Kind::Circle {
                radius_mm,
                phase0_rad,
                omega_rad_s,
                ..
            } => {
                let phase = phase_at(*phase0_rad, *omega_rad_s, t);
                let v = omega_rad_s * radius_mm;
                Vector3::new(-v * phase.sin(), v * phase.cos(), 0.0)
            }
        }
    }
}

/// Non-finite or negative times are the start (a NaN clock never moves the target to NaN).
fn clamp_time(t_s: f64) -> f64 {
    if t_s.is_finite() { t_s.max(0.0) } else { 0.0 }
}

/// The angle at `t`, reduced modulo 2π before the trigonometry so that hours of simulated
/// time lose no precision.
fn phase_at(phase0_rad: f64, omega_rad_s: f64, t_s: f64) -> f64 {
    phase0_rad + (omega_rad_s * t_s).rem_euclid(TAU)
}

fn polyline(start: Point3<f64>, rest: &[[f64; 3]], speed_mm_s: f64, repeat: bool) -> Kind {
    let mut points = Vec::with_capacity(rest.len() + 2);
    points.push(start);
    points.extend(rest.iter().map(|p| Point3::from(*p)));
    if repeat {
        points.push(start);
    }
    let mut cumulative_mm = Vec::with_capacity(points.len());
    let mut s = 0.0;
    cumulative_mm.push(0.0);
    for w in points.windows(2) {
        s += (w[1] - w[0]).norm();
        cumulative_mm.push(s);
    }
    if !(s > 0.0 && s.is_finite() && speed_mm_s.is_finite()) {
        return Kind::Fixed(start);
    }
    Kind::Polyline {
        points,
        cumulative_mm,
        closed: repeat,
        speed_mm_s,
    }
}

/// The segment `i` (from vertex `i` to `i + 1`) and the fraction along it at path length `s`.
fn locate(cumulative_mm: &[f64], closed: bool, s: f64) -> (usize, f64) {
    let segments = cumulative_mm.len() - 1;
    let total = cumulative_mm[segments];
    let s = if closed {
        s.rem_euclid(total)
    } else {
        s.clamp(0.0, total)
    };
    // The last vertex at or before s, never the final one (it starts no segment).
    let i = (cumulative_mm.partition_point(|&c| c <= s).max(1) - 1).min(segments - 1);
    let len = cumulative_mm[i + 1] - cumulative_mm[i];
    let frac = if len > 0.0 {
        ((s - cumulative_mm[i]) / len).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (i, frac)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn close(a: Point3<f64>, b: [f64; 3], tol: f64) -> bool {
        (a - Point3::from(b)).norm() <= tol
    }

    #[test]
    fn static_stays_put() {
        let t = Trajectory::new([1.0, 2.0, 3.0], &Motion::Static);
        for s in [0.0, 1.0, 1e6, -5.0, f64::NAN] {
            assert_eq!(t.position_at(s), Point3::new(1.0, 2.0, 3.0));
            assert_eq!(t.velocity_at(s), Vector3::zeros());
        }
    }

    #[test]
    fn line_positions_are_exact_and_it_stops_at_the_end() {
        // 3-4-5: 500 mm long at 25 mm/s, 20 s to the end.
        let m = Motion::Line {
            to_mm: [1300.0, 400.0, 150.0],
            speed_mm_s: 25.0,
            repeat: false,
        };
        let t = Trajectory::new([1000.0, 0.0, 150.0], &m);
        assert!(close(t.position_at(0.0), [1000.0, 0.0, 150.0], 1e-12));
        assert!(close(t.position_at(4.0), [1060.0, 80.0, 150.0], 1e-9));
        assert!(close(t.position_at(10.0), [1150.0, 200.0, 150.0], 1e-9));
        assert!(close(t.position_at(20.0), [1300.0, 400.0, 150.0], 1e-9));
        assert!(close(t.position_at(35.0), [1300.0, 400.0, 150.0], 1e-9));
        assert!((t.velocity_at(3.0) - Vector3::new(15.0, 20.0, 0.0)).norm() < 1e-12);
        assert_eq!(t.velocity_at(21.0), Vector3::zeros());
        // Before the start: at the start.
        assert!(close(t.position_at(-3.0), [1000.0, 0.0, 150.0], 1e-12));
    }

    #[test]
    fn repeated_line_goes_back_and_forth() {
        let m = Motion::Line {
            to_mm: [0.0, 400.0, 0.0],
            speed_mm_s: 20.0,
            repeat: true,
        };
        let t = Trajectory::new([0.0, 0.0, 0.0], &m);
        // 20 s out, 20 s back, period 40 s.
        assert!(close(t.position_at(5.0), [0.0, 100.0, 0.0], 1e-9));
        assert!(close(t.position_at(20.0), [0.0, 400.0, 0.0], 1e-9));
        assert!(close(t.position_at(25.0), [0.0, 300.0, 0.0], 1e-9));
        assert!(close(t.position_at(40.0), [0.0, 0.0, 0.0], 1e-9));
        assert!(close(t.position_at(45.0), [0.0, 100.0, 0.0], 1e-9));
        assert!(close(
            t.position_at(40.0 * 1000.0 + 30.0),
            [0.0, 200.0, 0.0],
            1e-6
        ));
        assert!((t.velocity_at(25.0) - Vector3::new(0.0, -20.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn circle_positions_are_exact() {
        // Start due south of the centre, radius 150 mm, counter-clockwise at 25 mm/s.
        let m = Motion::Circle {
            centre_xy_mm: [1500.0, 150.0],
            speed_mm_s: 25.0,
            direction: Direction::Ccw,
        };
        let start = [1500.0, 0.0, 150.0];
        assert_eq!(m.circle_radius_mm(start), Some(150.0));
        let t = Trajectory::new(start, &m);
        let quarter_s = TAU * 150.0 / 4.0 / 25.0;
        // A quarter turn ccw from south is east (+x).
        assert!(close(
            t.position_at(quarter_s),
            [1650.0, 150.0, 150.0],
            1e-9
        ));
        assert!(close(
            t.position_at(2.0 * quarter_s),
            [1500.0, 300.0, 150.0],
            1e-9
        ));
        assert!(close(t.position_at(4.0 * quarter_s), start, 1e-9));
        // Starting out due east, at exactly 25 mm/s.
        let v = t.velocity_at(0.0);
        assert!((v - Vector3::new(25.0, 0.0, 0.0)).norm() < 1e-12);
        // Clockwise goes west first.
        let cw = Trajectory::new(
            start,
            &Motion::Circle {
                centre_xy_mm: [1500.0, 150.0],
                speed_mm_s: 25.0,
                direction: Direction::Cw,
            },
        );
        assert!(close(
            cw.position_at(quarter_s),
            [1350.0, 150.0, 150.0],
            1e-9
        ));
    }

    #[test]
    fn waypoints_visit_in_order_and_loop() {
        // A 100 mm square, 10 mm/s: a side each 10 s.
        let m = Motion::Waypoints {
            points_mm: vec![[100.0, 0.0, 50.0], [100.0, 100.0, 50.0], [0.0, 100.0, 50.0]],
            speed_mm_s: 10.0,
            repeat: true,
        };
        let t = Trajectory::new([0.0, 0.0, 50.0], &m);
        assert!(close(t.position_at(5.0), [50.0, 0.0, 50.0], 1e-9));
        assert!(close(t.position_at(10.0), [100.0, 0.0, 50.0], 1e-9));
        assert!(close(t.position_at(15.0), [100.0, 50.0, 50.0], 1e-9));
        assert!(close(t.position_at(25.0), [50.0, 100.0, 50.0], 1e-9));
        assert!(close(t.position_at(35.0), [0.0, 50.0, 50.0], 1e-9));
        assert!(close(t.position_at(40.0), [0.0, 0.0, 50.0], 1e-9));
        assert!(close(t.position_at(45.0), [50.0, 0.0, 50.0], 1e-9));
        // Not repeated: stops at the last point.
        let open = Trajectory::new(
            [0.0, 0.0, 50.0],
            &Motion::Waypoints {
                points_mm: vec![[100.0, 0.0, 50.0], [100.0, 100.0, 50.0]],
                speed_mm_s: 10.0,
                repeat: false,
            },
        );
        assert!(close(open.position_at(100.0), [100.0, 100.0, 50.0], 1e-9));
        assert_eq!(open.velocity_at(100.0), Vector3::zeros());
    }

    #[test]
    fn repeated_points_do_not_divide_by_zero() {
        let m = Motion::Waypoints {
            points_mm: vec![[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 0.0, 0.0]],
            speed_mm_s: 10.0,
            repeat: false,
        };
        let t = Trajectory::new([0.0, 0.0, 0.0], &m);
        for s in [0.0, 0.5, 1.0, 1.5, 3.0] {
            let p = t.position_at(s);
            assert!(p.iter().all(|c| c.is_finite()));
            assert!(t.velocity_at(s).iter().all(|c| c.is_finite()));
        }
        assert!(close(t.position_at(0.5), [5.0, 0.0, 0.0], 1e-12));
    }

    fn arb_motion() -> impl Strategy<Value = Motion> {
        let p = || (-2000.0f64..2000.0, -2000.0f64..2000.0, 0.0f64..500.0);
        prop_oneof![
            (p(), 1.0f64..50.0, any::<bool>()).prop_map(|((x, y, z), v, repeat)| Motion::Line {
                to_mm: [x, y, z],
                speed_mm_s: v,
                repeat
            }),
            (
                -2000.0f64..2000.0,
                -2000.0f64..2000.0,
                1.0f64..50.0,
                any::<bool>()
            )
                .prop_map(|(x, y, v, ccw)| Motion::Circle {
                    centre_xy_mm: [x, y],
                    speed_mm_s: v,
                    direction: if ccw { Direction::Ccw } else { Direction::Cw },
                }),
            (
                prop::collection::vec(p(), 1..6),
                1.0f64..50.0,
                any::<bool>()
            )
                .prop_map(|(pts, v, repeat)| Motion::Waypoints {
                    points_mm: pts.into_iter().map(|(x, y, z)| [x, y, z]).collect(),
                    speed_mm_s: v,
                    repeat
                }),
        ]
    }

    proptest! {
        /// Over any interval the target travels at most `speed · dt` (the chord never exceeds
        /// the path), and the velocity's magnitude is the speed or zero.
        #[test]
        fn never_faster_than_its_speed(m in arb_motion(), t0 in 0.0f64..500.0, dt in 1e-3f64..5.0) {
            let traj = Trajectory::new([100.0, -50.0, 150.0], &m);
            let v = m.speed_mm_s();
            let d = (traj.position_at(t0 + dt) - traj.position_at(t0)).norm();
            prop_assert!(d <= v * dt * (1.0 + 1e-9) + 1e-9, "moved {d} mm in {dt} s at {v} mm/s");
            let speed = traj.velocity_at(t0).norm();
            prop_assert!(speed <= v * (1.0 + 1e-12) + 1e-12);
        }

        /// The velocity is the derivative of the position (away from vertices).
        #[test]
        fn velocity_is_the_derivative(m in arb_motion(), t0 in 0.0f64..200.0) {
            let traj = Trajectory::new([100.0, -50.0, 150.0], &m);
            let h = 1e-4;
            let fd = (traj.position_at(t0 + h) - traj.position_at(t0)) / h;
            let fd_before = (traj.position_at(t0 + 2.0 * h) - traj.position_at(t0 + h)) / h;
            // Skip samples that straddle a vertex (the derivative jumps there).
            prop_assume!((fd - fd_before).norm() < 1e-3);
            let v = traj.velocity_at(t0 + 0.5 * h);
            prop_assert!((fd - v).norm() < 1e-3 * (1.0 + v.norm()), "fd {fd:?} v {v:?}");
        }
    }
}
