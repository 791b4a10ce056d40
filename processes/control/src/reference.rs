//! The reference column `C_r` of the angular law (SPEC §5, thesis fig 7.7) and the target
//! column `C_T` it is compared with (eq 7.36).
//!
//! The thesis learned one column: the gripper holding the target, seen by the left camera
//! (fig 7.7). But the left camera sits 107 mm beside the arm plane (eq 7.22), so the column at
//! which a target *in the arm plane* appears depends on its depth: a fixed `C_r` is right only
//! at the depth it was learned at. [`ReferenceColumn::Depth`] therefore projects the point of
//! the arm plane (`z = d2` in `Fm`) at the target's current depth and height into the left
//! image, with the full camera model (distortion included, as the centroid it is compared
//! with is a distorted pixel).

use momac_types::config::ReferenceColumn;
use momac_types::geometry::StereoRig;
use nalgebra::Point3;

/// Computes `C_r` for a target, from the configured [`ReferenceColumn`].
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceColumnModel {
    kind: ReferenceColumn,
    plane_offset_mm: f64,
    rig: StereoRig,
}

impl ReferenceColumnModel {
    /// A model for `kind`, on a robot whose arm plane is `z = plane_offset_mm` in `Fm`
    /// (`ArmMount::plane_offset_mm`, the thesis's `d2`), seen through `rig`.
    pub fn new(kind: ReferenceColumn, plane_offset_mm: f64, rig: &StereoRig) -> Self {
        Self {
            kind,
            plane_offset_mm,
            rig: rig.clone(),
        }
    }

    /// Which reference this model computes.
    pub fn kind(&self) -> ReferenceColumn {
        self.kind
    }

    /// `C_r` for a target at `target_arm_mm` (in `Fm`), px.
    ///
    /// `Fixed`: the configured column, whatever the target. `Depth`: the left-image column of
    /// `(x_T, y_T, d2)`, the point of the arm plane at the target's depth and height; `None`
    /// when that point does not project (it is behind the left camera, which a triangulated
    /// target never is).
    pub fn column_px(&self, target_arm_mm: &Point3<f64>) -> Option<f64> {
        match self.kind {
            ReferenceColumn::Fixed { column_px } => Some(column_px),
            ReferenceColumn::Depth => {
                let in_plane = Point3::new(target_arm_mm.x, target_arm_mm.y, self.plane_offset_mm);
                let px = self.rig.left.project(&self.rig.arm_to_left(&in_plane))?;
                px.u.is_finite().then_some(px.u)
            }
        }
    }
}

/// `C_T` re-projected from a target point in `Fm` (eq 7.36 with the full camera model, SPEC §4),
/// px; `None` when it does not project.
///
/// The controller uses this rather than the measured centroid so that the orientation law, the
/// linear law and the arm all act on the same (possibly predicted) point: when `triangulate`
/// predicts the point to the time the command acts, the column is predicted with it. For an
/// unpredicted planar-projection estimate the point lies on the left ray, so this *is* the
/// measured centroid (to the undistortion round trip, < 0.01 px).
pub fn target_column_px(rig: &StereoRig, target_arm_mm: &Point3<f64>) -> Option<f64> {
    let px = rig.left.project(&rig.arm_to_left(target_arm_mm))?;
    px.u.is_finite().then_some(px.u)
}

/// Whether a point of `Fm` falls inside both cameras' images (the common field of view of
/// fig 7.16), by the rig's model.
pub fn in_common_field_of_view(rig: &StereoRig, target_arm_mm: &Point3<f64>) -> bool {
    let p_left = rig.arm_to_left(target_arm_mm);
    let seen_left = rig
        .left
        .project(&p_left)
        .is_some_and(|px| rig.left.contains(px));
    let seen_right = rig
        .right
        .project(&rig.to_right(&p_left))
        .is_some_and(|px| rig.right.contains(px));
    seen_left && seen_right
}

#[cfg(test)]
mod tests {
    use super::*;

    fn depth_model() -> ReferenceColumnModel {
        ReferenceColumnModel::new(ReferenceColumn::Depth, 0.0, &StereoRig::thesis())
    }

    /// SPEC §5's figures (≈ 513 px at the 500 mm stopping distance, ≈ 380 px at 1.5 m) are
    /// pinhole estimates at the camera's height; the model includes the lens's barrel
    /// distortion (k1 = −0.43 pulls columns toward the centre, a few px at 500 mm) and the
    /// target's height. The band is ±12 px around them for targets between the floor stand
    /// (150 mm) and the camera height.
    #[test]
    fn depth_reference_matches_spec_figures() {
        let m = depth_model();
        for y_mm in [-100.0, -70.0, 0.0] {
            let near = m.column_px(&Point3::new(500.0, y_mm, 40.0)).unwrap();
            assert!((near - 513.0).abs() < 12.0, "500 mm, y {y_mm}: {near}");
            let far = m.column_px(&Point3::new(1500.0, y_mm, -80.0)).unwrap();
            assert!((far - 380.0).abs() < 12.0, "1500 mm, y {y_mm}: {far}");
        }
    }

    #[test]
    fn pinhole_depth_reference_is_the_spec_value() {
        // Without distortion, at the camera's height: u = cx + fx·107/(x − 82).
        let mut rig = StereoRig::thesis();
        rig.left.distortion = Default::default();
        let m = ReferenceColumnModel::new(ReferenceColumn::Depth, 0.0, &rig);
        let near = m.column_px(&Point3::new(500.0, -70.0, 0.0)).unwrap();
        assert!((near - 513.2).abs() < 0.5, "{near}");
        let far = m.column_px(&Point3::new(1500.0, -70.0, 0.0)).unwrap();
        assert!((far - 382.1).abs() < 0.5, "{far}");
    }

    #[test]
    fn depth_reference_ignores_the_lateral_offset_of_the_target() {
        let m = depth_model();
        let a = m.column_px(&Point3::new(800.0, -100.0, -200.0)).unwrap();
        let b = m.column_px(&Point3::new(800.0, -100.0, 300.0)).unwrap();
        assert_eq!(a, b);
        // A target in the arm plane sits exactly on its reference column.
        let rig = StereoRig::thesis();
        let p = Point3::new(800.0, -100.0, 0.0);
        assert!((target_column_px(&rig, &p).unwrap() - m.column_px(&p).unwrap()).abs() < 1e-9);
    }

    #[test]
    fn depth_reference_moves_toward_the_centre_with_depth() {
        let m = depth_model();
        let mut last = f64::INFINITY;
        for x in [400.0, 600.0, 1000.0, 2000.0, 4000.0] {
            let c = m.column_px(&Point3::new(x, -70.0, 0.0)).unwrap();
            assert!(c < last && c > 327.0);
            last = c;
        }
    }

    #[test]
    fn fixed_reference_is_the_configured_column() {
        let m = ReferenceColumnModel::new(
            ReferenceColumn::Fixed { column_px: 470.0 },
            0.0,
            &StereoRig::thesis(),
        );
        assert_eq!(m.column_px(&Point3::new(2000.0, 0.0, 0.0)), Some(470.0));
    }

    #[test]
    fn points_behind_the_camera_have_no_depth_reference() {
        assert_eq!(depth_model().column_px(&Point3::new(50.0, 0.0, 0.0)), None);
        assert_eq!(
            depth_model().column_px(&Point3::new(f64::NAN, 0.0, 0.0)),
            None
        );
    }

    #[test]
    fn common_field_of_view() {
        let rig = StereoRig::thesis();
        assert!(in_common_field_of_view(
            &rig,
            &Point3::new(500.0, -100.0, 0.0)
        ));
        // Far to the side: outside both.
        assert!(!in_common_field_of_view(
            &rig,
            &Point3::new(500.0, -100.0, 800.0)
        ));
        // On the floor right in front: below the vertical field of view.
        assert!(!in_common_field_of_view(
            &rig,
            &Point3::new(300.0, -250.0, 0.0)
        ));
        // Behind the cameras.
        assert!(!in_common_field_of_view(&rig, &Point3::new(0.0, 0.0, 0.0)));
    }
}
