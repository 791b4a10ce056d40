//! What a viewer draws over each camera image (`foxglove.ImageAnnotations`): the blob segment
//! found — its centroid and the ellipse of its second moments (axes and orientation, eq 3.47)
//! — the tracking window it was searched in first, on the left image the reference column
//! `C_r` the angular law steers the target's column to (eq 7.30), and a line with the
//! sequencer's phase and the floor distance `d_T` (eq 7.32).
//!
//! One model, used by the recorder (full resolution, into the MCAP) and by the live view
//! (scaled with its downscaled images), so the two always draw the same thing.

use foxglove::messages::{
    Color, ImageAnnotations, Point2, PointsAnnotation, TextAnnotation, points_annotation,
};
use momac_control::platform::floor_distance_mm;
use momac_control::reference::ReferenceColumnModel;
use momac_types::config::Config;
use momac_types::msg::{ActuatorCommand, CameraBlob, Phase, TargetEstimate};
use nalgebra::Point3;

use crate::foxglove_msgs::{Side, timestamp};

/// Points on the drawn moments ellipse.
const ELLIPSE_POINTS: usize = 32;

const BLOB: Color = rgba(0.2, 1.0, 0.3, 1.0);
const WINDOW: Color = rgba(1.0, 0.8, 0.1, 0.9);
const REFERENCE: Color = rgba(0.3, 0.7, 1.0, 0.9);
const TEXT: Color = rgba(1.0, 1.0, 1.0, 1.0);
const TEXT_BACKGROUND: Color = rgba(0.0, 0.0, 0.0, 0.6);

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// The state the overlay needs beyond the blobs: the last phase and estimate, and the rule
/// for `C_r`.
#[derive(Debug, Clone)]
pub struct OverlayModel {
    reference: ReferenceColumnModel,
    height_px: f64,
    phase: Option<Phase>,
    target_arm_mm: Option<Point3<f64>>,
}

impl OverlayModel {
    /// The overlay of a run configured by `config`.
    pub fn new(config: &Config) -> Self {
        Self {
            reference: ReferenceColumnModel::new(
                config.controller.platform.reference_column(),
                config.robot.mount().plane_offset_mm,
                &config.rig,
            ),
            height_px: f64::from(config.rig.left.height_px),
            phase: None,
            target_arm_mm: None,
        }
    }

    /// The phase control is in, from its last command.
    pub fn observe_command(&mut self, command: &ActuatorCommand) {
        self.phase = command.phase();
    }

    /// The target, from the last estimate (forgotten when it is not valid).
    pub fn observe_estimate(&mut self, estimate: &TargetEstimate) {
        self.target_arm_mm = estimate
            .is_valid()
            .then(|| Point3::from(estimate.point_arm_mm))
            .filter(|p| p.coords.iter().all(|c| c.is_finite()));
    }

    /// The annotations of one camera's image: `blob` as segment found it in the image stamped
    /// `stamp_epoch_ns` (the image's own timestamp, so a viewer pairs them), drawn on an image
    /// shown `downscale` times smaller than the camera's (1 for full resolution).
    pub fn annotations(
        &self,
        blob: &CameraBlob,
        side: Side,
        stamp_epoch_ns: u64,
        downscale: u32,
    ) -> ImageAnnotations {
        let stamp = Some(timestamp(stamp_epoch_ns));
        let k = 1.0 / f64::from(downscale.max(1));
        // Foxglove's image coordinates put (0, 0) at the top-left corner of the top-left
        // pixel; momac's at that pixel's centre.
        let at = |u: f64, v: f64| Point2 {
            x: (u + 0.5) * k,
            y: (v + 0.5) * k,
        };
        let corner = |u: u16, v: u16| Point2 {
            x: f64::from(u) * k,
            y: f64::from(v) * k,
        };
        let shape =
            |kind: points_annotation::Type, points: Vec<Point2>, color: Color| PointsAnnotation {
                timestamp: stamp,
                r#type: kind as i32,
                points,
                outline_color: Some(color),
                thickness: 2.0,
                ..PointsAnnotation::default()
            };
        let mut points = Vec::with_capacity(4);
        if let Some([u0, v0, u1, v1]) = blob.window() {
            let rect = vec![
                corner(u0, v0),
                corner(u1, v0),
                corner(u1, v1),
                corner(u0, v1),
            ];
            points.push(shape(points_annotation::Type::LineLoop, rect, WINDOW));
        }
        if blob.is_seen() {
            let (cu, cv) = (blob.centroid_u_px, blob.centroid_v_px);
            points.push(PointsAnnotation {
                thickness: 6.0,
                ..shape(points_annotation::Type::Points, vec![at(cu, cv)], BLOB)
            });
            let (sin, cos) = blob.orientation_rad.sin_cos();
            let (a, b) = (blob.major_axis_px, blob.minor_axis_px);
            let ellipse: Vec<Point2> = (0..ELLIPSE_POINTS)
                .map(|i| {
                    let t = std::f64::consts::TAU * i as f64 / ELLIPSE_POINTS as f64;
                    let (x, y) = (a * t.cos(), b * t.sin());
                    at(cu + x * cos - y * sin, cv + x * sin + y * cos)
                })
                .collect();
            if ellipse.iter().all(|p| p.x.is_finite() && p.y.is_finite()) {
                points.push(shape(points_annotation::Type::LineLoop, ellipse, BLOB));
            }
        }
        let reference = self
            .target_arm_mm
            .and_then(|p| self.reference.column_px(&p));
        if let (Side::Left, Some(c_r)) = (side, reference) {
            let line = vec![at(c_r, -0.5), at(c_r, self.height_px - 0.5)];
            points.push(shape(points_annotation::Type::LineList, line, REFERENCE));
        }
        ImageAnnotations {
            timestamp: stamp,
            points,
            texts: vec![TextAnnotation {
                timestamp: stamp,
                position: Some(Point2 {
                    x: 8.0 * k,
                    y: 24.0 * k,
                }),
                text: self.caption(blob),
                font_size: 16.0 * k.max(0.5),
                text_color: Some(TEXT),
                background_color: Some(TEXT_BACKGROUND),
                ..TextAnnotation::default()
            }],
            ..ImageAnnotations::default()
        }
    }

    /// `approach · d_T 1.42 m · seen 35 px²`.
    fn caption(&self, blob: &CameraBlob) -> String {
        let phase = self.phase.map_or("no command yet".to_owned(), |p| {
            format!("{p:?}").to_lowercase()
        });
        let distance = self.target_arm_mm.map_or("no target".to_owned(), |p| {
            format!("d_T {:.2} m", floor_distance_mm(&p) / 1e3)
        });
        let seen = if blob.is_seen() {
            format!("blob {:.0} px", blob.m00)
        } else {
            "not seen".to_owned()
        };
        format!("{phase} · {distance} · {seen}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> Config {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config");
        Config::load(&momac_types::config::ConfigPaths::in_dir(dir)).expect("config/ loads")
    }

    fn blob() -> CameraBlob {
        CameraBlob {
            seen: 1,
            m00: 40.0,
            centroid_u_px: 100.0,
            centroid_v_px: 50.0,
            orientation_rad: std::f64::consts::FRAC_PI_2,
            major_axis_px: 6.0,
            minor_axis_px: 3.0,
            window_px: [60, 10, 140, 90],
            ..CameraBlob::default()
        }
    }

    #[test]
    fn the_overlay_draws_the_window_the_centroid_the_ellipse_and_the_reference_column() {
        let mut model = OverlayModel::new(&config());
        let a = model.annotations(&blob(), Side::Left, 5, 1);
        // Window, centroid, ellipse; no C_r before an estimate.
        assert_eq!(a.points.len(), 3);
        assert_eq!(a.points[0].points[0], Point2 { x: 60.0, y: 10.0 });
        assert_eq!(a.points[1].points[0], Point2 { x: 100.5, y: 50.5 });
        // Orientation π/2: the major axis runs along v.
        let ellipse = &a.points[2].points;
        let top = ellipse.iter().map(|p| p.y).fold(f64::MAX, f64::min);
        let left = ellipse.iter().map(|p| p.x).fold(f64::MAX, f64::min);
        assert!((top - (50.5 - 6.0)).abs() < 1e-9 && (left - (100.5 - 3.0)).abs() < 1e-9);
        assert!(a.texts[0].text.contains("no command yet"));

        model.observe_estimate(&TargetEstimate {
            flags: momac_types::msg::estimate::flags::VALID,
            point_arm_mm: [1200.0, -100.0, 40.0],
            ..TargetEstimate::default()
        });
        model.observe_command(&ActuatorCommand {
            phase: Phase::Approach.code(),
            ..ActuatorCommand::default()
        });
        let left = model.annotations(&blob(), Side::Left, 5, 2);
        assert_eq!(left.points.len(), 4, "C_r on the left image");
        let c_r = &left.points[3].points;
        assert_eq!(c_r[0].x, c_r[1].x);
        assert!(c_r[0].x > 0.0 && c_r[0].x < 320.0, "halved: {}", c_r[0].x);
        assert_eq!(left.points[0].points[0], Point2 { x: 30.0, y: 5.0 });
        assert!(left.texts[0].text.starts_with("approach · d_T 1.20 m"));
        let right = model.annotations(&CameraBlob::default(), Side::Right, 5, 1);
        assert!(right.points.is_empty(), "nothing seen, nothing tracked");
        assert!(right.texts[0].text.ends_with("not seen"));
    }
}
