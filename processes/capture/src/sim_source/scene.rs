//! What the simulated cameras look at: bright spheres and capsules, placed from the world truth
//! through the rig's frame chain (SPEC §2).

use momac_types::config::MAX_LAMPS;
use momac_types::geometry::frames::world_from_vehicle;
use momac_types::geometry::{ArmMount, Pose2, StereoRig};
use momac_types::msg::{MAX_DISTRACTORS, WorldTruth};
use nalgebra::{Isometry3, Point3, Vector3};

/// A bright object: every point within `radius_mm` of the segment `a_mm`–`b_mm` (a capsule: a
/// cylinder with hemispherical ends); a sphere when the two ends coincide. One shape for both
/// keeps one intersection test in the renderer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrightObject {
    /// One end of the axis segment, mm (the centre for a sphere).
    pub a_mm: Point3<f64>,
    /// The other end of the axis segment, mm (equal to `a_mm` for a sphere).
    pub b_mm: Point3<f64>,
    /// Radius around the segment, mm.
    pub radius_mm: f64,
}

impl BrightObject {
    /// A sphere (the LED, a distractor).
    pub fn sphere(centre_mm: Point3<f64>, radius_mm: f64) -> Self {
        Self {
            a_mm: centre_mm,
            b_mm: centre_mm,
            radius_mm,
        }
    }

    /// A capsule centred at `centre_mm` along `axis` (any length, normalised here),
    /// `length_mm` tip to tip (as `WorldTruth::target_length_mm`): the axis segment is
    /// `length − 2·radius` long. A capsule shorter than its diameter, or without a usable
    /// axis, is the sphere of that radius.
    pub fn capsule(
        centre_mm: Point3<f64>,
        axis: Vector3<f64>,
        length_mm: f64,
        radius_mm: f64,
    ) -> Self {
        let half_mm = 0.5 * length_mm - radius_mm;
        let norm = axis.norm();
        if !(half_mm > 0.0 && norm > 1e-9 && norm.is_finite()) {
            return Self::sphere(centre_mm, radius_mm);
        }
        let offset = axis * (half_mm / norm);
        Self {
            a_mm: centre_mm - offset,
            b_mm: centre_mm + offset,
            radius_mm,
        }
    }

    /// The midpoint of the axis segment, mm.
    pub fn centre_mm(&self) -> Point3<f64> {
        nalgebra::center(&self.a_mm, &self.b_mm)
    }

    /// The object in another frame: `iso` maps this object's frame into that one.
    pub fn transformed(&self, iso: &Isometry3<f64>) -> Self {
        Self {
            a_mm: iso * self.a_mm,
            b_mm: iso * self.b_mm,
            radius_mm: self.radius_mm,
        }
    }

    /// Whether the object can be drawn at all: finite coordinates and a positive, finite
    /// radius. Anything else is simply not drawn (never a NaN in an image computation).
    pub fn is_drawable(&self) -> bool {
        self.a_mm
            .iter()
            .chain(self.b_mm.iter())
            .all(|c| c.is_finite())
            && self.radius_mm.is_finite()
            && self.radius_mm > 0.0
    }
}

/// How many objects a scene holds: the target and [`MAX_DISTRACTORS`] distractors (what one
/// `WorldTruth` carries).
pub const SCENE_CAPACITY: usize = 1 + MAX_DISTRACTORS;

/// How many object slots a scene has with a camera profile's lamps: [`SCENE_CAPACITY`] then
/// [`MAX_LAMPS`] lamps ([`Scene::slot`]).
pub const SCENE_SLOTS: usize = SCENE_CAPACITY + MAX_LAMPS;

/// A flat bright rectangle (a window): every point `centre + s·half_u + t·half_v` with
/// `|s|, |t| ≤ 1`. The two half-axes are perpendicular.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Centre, mm.
    pub centre_mm: Point3<f64>,
    /// Half the width along the rectangle, mm.
    pub half_u_mm: Vector3<f64>,
    /// Half the height along the rectangle, mm.
    pub half_v_mm: Vector3<f64>,
}

impl Window {
    /// The window in another frame: `iso` maps this window's frame into that one.
    pub fn transformed(&self, iso: &Isometry3<f64>) -> Self {
        Self {
            centre_mm: iso * self.centre_mm,
            half_u_mm: iso * self.half_u_mm,
            half_v_mm: iso * self.half_v_mm,
        }
    }
}

/// The bright objects in front of the cameras, in one frame (the renderer takes them in the
/// left camera frame `FL`). Fixed capacity: building a scene per frame allocates nothing.
/// Besides the world truth's objects, a camera profile adds world-fixed clutter: lamps (drawn
/// like any bright object) and a window.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Scene {
    target: Option<BrightObject>,
    distractors: [Option<BrightObject>; MAX_DISTRACTORS],
    lamps: [Option<BrightObject>; MAX_LAMPS],
    window: Option<Window>,
}

impl Scene {
    /// Nothing to see: the renderer draws the background only.
    pub fn empty() -> Self {
        Self::default()
    }

    /// A scene holding only `target`.
    pub fn with_target(target: BrightObject) -> Self {
        Self {
            target: Some(target),
            ..Self::default()
        }
    }

    /// The target, if there is one.
    pub fn target(&self) -> Option<&BrightObject> {
        self.target.as_ref()
    }

    /// Sets (or with `None` removes) the target.
    pub fn set_target(&mut self, target: Option<BrightObject>) {
        self.target = target;
    }

    /// Adds a distractor; `false` (and nothing added) when [`MAX_DISTRACTORS`] are already in.
    pub fn push_distractor(&mut self, distractor: BrightObject) -> bool {
        match self.distractors.iter_mut().find(|d| d.is_none()) {
            Some(slot) => {
                *slot = Some(distractor);
                true
            }
            None => false,
        }
    }

    /// The distractors, in the order they were added.
    pub fn distractors(&self) -> impl Iterator<Item = &BrightObject> {
        self.distractors.iter().flatten()
    }

    /// The truth's objects, the target first (not the profile's lamps).
    pub fn objects(&self) -> impl Iterator<Item = &BrightObject> {
        self.target.iter().chain(self.distractors())
    }

    /// Adds a lamp; `false` (and nothing added) when [`MAX_LAMPS`] are already in.
    pub fn push_lamp(&mut self, lamp: BrightObject) -> bool {
        match self.lamps.iter_mut().find(|d| d.is_none()) {
            Some(slot) => {
                *slot = Some(lamp);
                true
            }
            None => false,
        }
    }

    /// The lamps, in the order they were added.
    pub fn lamps(&self) -> impl Iterator<Item = &BrightObject> {
        self.lamps.iter().flatten()
    }

    /// Sets (or with `None` removes) the window.
    pub fn set_window(&mut self, window: Option<Window>) {
        self.window = window;
    }

    /// The window, if there is one.
    pub fn window(&self) -> Option<&Window> {
        self.window.as_ref()
    }

    /// Object slot `i` of [`SCENE_SLOTS`]: 0 the target, then the distractors, then the
    /// lamps. A slot holds the same object in every scene built the same way, so the scenes of
    /// one exposure can be integrated object by object.
    pub fn slot(&self, i: usize) -> Option<&BrightObject> {
        match i {
            0 => self.target.as_ref(),
            i if i < SCENE_CAPACITY => self.distractors[i - 1].as_ref(),
            i => self.lamps.get(i - SCENE_CAPACITY)?.as_ref(),
        }
    }

    /// The same scene in another frame (`iso` maps this scene's frame into it).
    pub fn transformed(&self, iso: &Isometry3<f64>) -> Self {
        Self {
            target: self.target.map(|o| o.transformed(iso)),
            distractors: self.distractors.map(|d| d.map(|o| o.transformed(iso))),
            lamps: self.lamps.map(|d| d.map(|o| o.transformed(iso))),
            window: self.window.map(|w| w.transformed(iso)),
        }
    }

    /// What the world truth puts in front of the cameras, in the left camera frame `FL`:
    /// the target (a capsule along `target_axis` when `target_length_mm` says it is
    /// elongated, else a sphere) and the distractor spheres, each mapped by
    /// `left_from_world` (see [`left_from_world`]). Objects with non-finite numbers or a
    /// non-positive radius are left out, so a broken truth renders as "not seen".
    pub fn from_truth(truth: &WorldTruth, left_from_world: &Isometry3<f64>) -> Self {
        let keep = |o: BrightObject| {
            let o = o.transformed(left_from_world);
            o.is_drawable().then_some(o)
        };
        let target = BrightObject::capsule(
            Point3::from(truth.target_world_mm),
            Vector3::from(truth.target_axis),
            truth.target_length_mm,
            truth.target_radius_mm,
        );
        let mut scene = Self {
            target: keep(target),
            ..Self::default()
        };
        for (centre_mm, radius_mm) in truth.distractors() {
            if let Some(d) = keep(BrightObject::sphere(Point3::from(centre_mm), radius_mm)) {
                scene.push_distractor(d);
            }
        }
        scene
    }
}

/// The world frame `F0` seen from the left camera `FL` of a robot at `pose`: the inverse of
/// the chain `F0 ← Fv` (the pose) `← Fm` (the arm mount) `← FL` (eq 7.22, `rig.arm_from_left`).
pub fn left_from_world(rig: &StereoRig, mount: &ArmMount, pose: Pose2) -> Isometry3<f64> {
    (world_from_vehicle(pose) * mount.vehicle_from_arm() * rig.arm_from_left).inverse()
}

#[cfg(test)]
mod tests {
    use super::*;
    use momac_types::geometry::frames::world_from_arm_point;

    #[test]
    fn left_from_world_inverts_the_frame_chain() {
        let rig = StereoRig::thesis();
        let mount = ArmMount::THESIS_ASSUMED;
        let pose = Pose2 {
            x_mm: 300.0,
            y_mm: -200.0,
            theta_rad: 0.7,
        };
        let p_arm = Point3::new(640.0, -35.0, 20.0);
        let p_world = world_from_arm_point(pose, &mount, &p_arm);
        let p_left = left_from_world(&rig, &mount, pose) * p_world;
        assert!((p_left - rig.arm_to_left(&p_arm)).norm() < 1e-9);
    }

    #[test]
    fn capsule_axis_is_length_minus_the_caps_and_short_ones_are_spheres() {
        let c = BrightObject::capsule(
            Point3::new(0.0, 0.0, 100.0),
            Vector3::new(0.0, 0.0, 3.0),
            60.0,
            6.0,
        );
        assert!((c.a_mm - Point3::new(0.0, 0.0, 76.0)).norm() < 1e-12);
        assert!((c.b_mm - Point3::new(0.0, 0.0, 124.0)).norm() < 1e-12);
        let s = BrightObject::capsule(Point3::new(1.0, 2.0, 3.0), Vector3::z(), 10.0, 6.0);
        assert_eq!(s, BrightObject::sphere(Point3::new(1.0, 2.0, 3.0), 6.0));
        let s = BrightObject::capsule(Point3::new(1.0, 2.0, 3.0), Vector3::zeros(), 60.0, 6.0);
        assert_eq!(s.a_mm, s.b_mm);
    }

    #[test]
    fn broken_truth_objects_are_left_out_and_capacity_is_fixed() {
        let mut truth = WorldTruth {
            target_world_mm: [f64::NAN, 0.0, 100.0],
            target_radius_mm: 10.0,
            distractor_count: 2,
            ..WorldTruth::default()
        };
        truth.distractors_mm[0] = [1000.0, 0.0, 100.0, 10.0];
        truth.distractors_mm[1] = [1000.0, 0.0, 100.0, 0.0];
        let scene = Scene::from_truth(&truth, &Isometry3::identity());
        assert!(scene.target().is_none());
        assert_eq!(scene.distractors().count(), 1);
        let mut full = Scene::empty();
        let d = BrightObject::sphere(Point3::origin(), 1.0);
        assert!((0..MAX_DISTRACTORS).all(|_| full.push_distractor(d)));
        assert!(!full.push_distractor(d));
        assert_eq!(full.objects().count(), MAX_DISTRACTORS);
    }
}
