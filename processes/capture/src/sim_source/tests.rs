//! The simulated camera end to end: rendered images segmented by the real `segment` library
//! and compared with the rig model's projections.

use std::f64::consts::PI;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use momac_segment::{Roi, Segmenter, StereoSegmenter};
use momac_types::config::{RobotConfig, SegmentConfig};
use momac_types::geometry::frames::world_from_arm_point;
use momac_types::geometry::{ArmMount, Camera, Pixel, Pose2, StereoRig};
use momac_types::msg::{BlobPair, CameraBlob, FrameSource, WorldTruth};
use nalgebra::{Point3, Vector3};

use super::*;
use crate::source::{
    CaptureInfo, FrameGeometry, Side, SourceError, StereoSource, monotonic_now_ns,
};

const W: usize = 640;
const H: usize = 480;
const LEN: usize = W * H;

/// One renderer for the whole test binary: building one undistorts 2 × 307 200 pixels.
fn shared() -> &'static SimRenderer {
    static RENDERER: OnceLock<SimRenderer> = OnceLock::new();
    RENDERER.get_or_init(|| SimRenderer::new(&StereoRig::thesis(), &SimOptions::default()).unwrap())
}

fn source(period: Duration) -> SimSource {
    SimSource::from_renderer(shared().clone(), ArmMount::THESIS_ASSUMED, period).unwrap()
}

fn rig() -> &'static StereoRig {
    shared().rig()
}

/// The `segment` stage on a whole stereo payload, as the pipeline runs it.
fn segment(payload: &[u8], info: &CaptureInfo) -> BlobPair {
    let header = info.header(&FrameGeometry::mono8(640, 480), FrameSource::Simulated);
    let mut segmenter = StereoSegmenter::for_header(&SegmentConfig::default(), &header).unwrap();
    segmenter.step(&header, payload).unwrap()
}

/// Renders `scene` and segments both images.
fn render_and_segment(scene: &Scene, frame: u64) -> (Vec<u8>, BlobPair) {
    let mut payload = vec![0u8; 2 * LEN];
    let (left, right) = payload.split_at_mut(LEN);
    shared().render(scene, frame, left, right).unwrap();
    let info = CaptureInfo {
        sequence: frame,
        capture_ns: 1,
        skew_ns: 0,
    };
    let blobs = segment(&payload, &info);
    (payload, blobs)
}

/// A world truth with the robot at `pose` and a spherical target at `target_world_mm`.
fn truth(stamp_ns: u64, pose: Pose2, target_world_mm: Point3<f64>, radius_mm: f64) -> WorldTruth {
    WorldTruth {
        stamp_ns,
        robot_pose: [pose.x_mm, pose.y_mm, pose.theta_rad],
        target_world_mm: target_world_mm.into(),
        target_radius_mm: radius_mm,
        ..WorldTruth::default()
    }
}

/// The left-camera point that `side`'s camera sees at `pixel` at depth `depth_mm` (along
/// that camera's optical axis).
fn left_point_seen_at(side: Side, pixel: Pixel, depth_mm: f64) -> Point3<f64> {
    let rig = rig();
    let camera = if side == Side::Left {
        rig.left
    } else {
        rig.right
    };
    let n = camera.undistort(pixel).unwrap();
    let p = Point3::new(n.x * depth_mm, n.y * depth_mm, depth_mm);
    match side {
        Side::Left => p,
        Side::Right => rig.left_from_right() * p,
    }
}

/// Where each camera projects a left-frame point, `[left, right]`.
fn projections(p_left: &Point3<f64>) -> [Option<Pixel>; 2] {
    let rig = rig();
    [
        rig.left.project(p_left),
        rig.right.project(&rig.to_right(p_left)),
    ]
}

/// Whether a disc of `radius_px` around `px` lies inside the image with 3 px to spare (a
/// blob cut by the border has a shifted centroid).
fn well_inside(px: Option<Pixel>, radius_px: f64) -> bool {
    px.is_some_and(|p| {
        let m = radius_px + 3.0;
        p.u > m && p.v > m && p.u < W as f64 - 1.0 - m && p.v < H as f64 - 1.0 - m
    })
}

fn pinhole(camera: &Camera, p: &Point3<f64>) -> Pixel {
    Pixel::new(
        camera.fx_px * p.x / p.z + camera.cx_px,
        camera.fy_px * p.y / p.z + camera.cy_px,
    )
}

/// Grey-level-weighted centroid (weight `v − 25` over pixels above 40) in a window: uses the
/// anti-aliased edge the threshold throws away.
fn weighted_centroid(image: &[u8], around: Pixel, half_px: f64) -> (f64, f64) {
    let (mut s, mut su, mut sv) = (0.0, 0.0, 0.0);
    let u0 = (around.u - half_px).max(0.0) as usize;
    let v0 = (around.v - half_px).max(0.0) as usize;
    let u1 = ((around.u + half_px) as usize).min(W - 1);
    let v1 = ((around.v + half_px) as usize).min(H - 1);
    for v in v0..=v1 {
        for u in u0..=u1 {
            let g = f64::from(image[v * W + u]);
            if g > 40.0 {
                let w = g - 25.0;
                s += w;
                su += w * u as f64;
                sv += w * v as f64;
            }
        }
    }
    (su / s, sv / s)
}

fn distance(blob: &CameraBlob, px: Pixel) -> f64 {
    (blob.centroid_u_px - px.u).hypot(blob.centroid_v_px - px.v)
}

#[test]
fn blobs_land_on_the_projection_of_arm_frame_points_through_the_whole_frame_chain() {
    let rig = rig();
    let mount = ArmMount::THESIS_ASSUMED;
    let pose = Pose2 {
        x_mm: 250.0,
        y_mm: -120.0,
        theta_rad: 0.4,
    };
    let radius_mm = 10.0;
    // (camera, pixel it should appear at, depth): the centre, then points near the corners of
    // each image, where the thesis lenses' barrel distortion moves a point by 10–40 px.
    let cases = [
        (Side::Left, Pixel::new(320.37, 250.81), 600.0),
        (Side::Left, Pixel::new(410.62, 300.18), 1500.0),
        (Side::Left, Pixel::new(600.25, 40.55), 700.0),
        (Side::Left, Pixel::new(35.71, 445.42), 800.0),
        (Side::Left, Pixel::new(30.13, 30.92), 900.0),
        (Side::Right, Pixel::new(605.48, 440.09), 700.0),
        (Side::Right, Pixel::new(35.86, 35.33), 750.0),
    ];
    let mut checked = [0usize; 2];
    let mut corner_distortion_px: f64 = 0.0;
    for (side, pixel, depth_mm) in cases {
        let p_left = left_point_seen_at(side, pixel, depth_mm);
        let p_arm = rig.to_arm(&p_left);
        let mut sim = source(Duration::from_millis(1));
        sim.observe(&truth(
            monotonic_now_ns(),
            pose,
            world_from_arm_point(pose, &mount, &p_arm),
            radius_mm,
        ));
        sim.start().unwrap();
        let mut payload = vec![0u8; 2 * LEN];
        let info = sim.next_into_payload(&mut payload).unwrap().unwrap();
        let blobs = segment(&payload, &info);
        let p_right = rig.to_right(&p_left);
        for (k, (camera, blob, p_cam)) in [
            (rig.left, blobs.left, p_left),
            (rig.right, blobs.right, p_right),
        ]
        .into_iter()
        .enumerate()
        {
            let expected = camera.project(&p_cam);
            let radius_px = camera.fx_px * radius_mm / p_cam.z;
            if !well_inside(expected, radius_px) {
                continue;
            }
            let expected = expected.unwrap();
            checked[k] += 1;
            assert!(blob.is_seen(), "arm {p_arm:?} camera {k}: not seen");
            let err = distance(&blob, expected);
            let image = &payload[k * LEN..(k + 1) * LEN];
            let (wu, wv) = weighted_centroid(image, expected, radius_px + 4.0);
            let weighted_err = (wu - expected.u).hypot(wv - expected.v);
            let pinhole_off = {
                let p = pinhole(&camera, &p_cam);
                (blob.centroid_u_px - p.u).hypot(blob.centroid_v_px - p.v)
            };
            println!(
                "arm ({:7.1} {:6.1} {:6.1}) cam {k} at ({:5.1} {:5.1}): thresholded {err:.3} px, \
                 weighted {weighted_err:.3} px, pinhole off by {pinhole_off:.1} px",
                p_arm.x, p_arm.y, p_arm.z, expected.u, expected.v
            );
            assert!(err < 0.3, "arm {p_arm:?} camera {k}: centroid {err} px off");
            assert!(
                weighted_err < 0.15,
                "arm {p_arm:?} camera {k}: weighted {weighted_err}"
            );
            let near_corner = (expected.u < 80.0 || expected.u > 560.0)
                && (expected.v < 80.0 || expected.v > 400.0);
            if near_corner {
                corner_distortion_px = corner_distortion_px.max(pinhole_off);
                assert!(
                    pinhole_off > 5.0,
                    "distortion should matter at {expected:?}"
                );
            }
        }
    }
    assert!(checked[0] >= 5 && checked[1] >= 3, "checked {checked:?}");
    assert!(corner_distortion_px > 20.0, "{corner_distortion_px}");
}

#[test]
fn blob_area_falls_with_the_square_of_distance() {
    let rig = rig();
    let radius_mm = 10.0;
    let area = |z_mm: f64| {
        let scene =
            Scene::with_target(BrightObject::sphere(Point3::new(0.0, 0.0, z_mm), radius_mm));
        let (_, blobs) = render_and_segment(&scene, 3);
        assert!(blobs.left.is_seen());
        blobs.left.m00
    };
    let areas = [400.0, 800.0, 1600.0].map(|z| (z, area(z)));
    for (z, a) in areas {
        // The disc of radius f·r/Z, less the rim whose coverage stays under the threshold.
        let disc = PI * (rig.left.fx_px * radius_mm / z).powi(2);
        assert!(
            (a / disc - 0.93).abs() < 0.08,
            "Z {z}: area {a} vs disc {disc}"
        );
    }
    for pair in areas.windows(2) {
        let ratio = pair[0].1 / pair[1].1;
        assert!((ratio - 4.0).abs() < 0.4, "{:?} → {ratio}", pair);
    }
}

#[test]
fn a_vertical_capsule_gives_a_tall_blob_and_a_sphere_a_round_one() {
    let pose = Pose2::default();
    let centre = Point3::new(1350.0, 0.0, 150.0);
    let mut capsule = truth(0, pose, centre, 6.0);
    capsule.target_axis = [0.0, 0.0, 1.0];
    capsule.target_length_mm = 60.0;
    let sphere = truth(0, pose, centre, 10.0);
    let segmenter = Segmenter::new(&SegmentConfig::default(), 640, 480, 640).unwrap();
    for (name, truth) in [("capsule", capsule), ("sphere", sphere)] {
        let mut sim = source(Duration::from_millis(1));
        sim.observe(&truth);
        sim.start().unwrap();
        let (mut left, mut right) = (vec![0u8; LEN], vec![0u8; LEN]);
        let info = sim.next_into(&mut left, &mut right).unwrap().unwrap();
        let blobs = segment(&[left, right].concat(), &info);
        for (k, blob) in [blobs.left, blobs.right].iter().enumerate() {
            let ratio = blob.major_axis_px / blob.minor_axis_px;
            println!(
                "{name} cam {k}: ratio {ratio:.3}, orientation {:.4}",
                blob.orientation_rad
            );
            if name == "capsule" {
                assert!(ratio > 3.0, "{name} cam {k}: ratio {ratio}");
                assert!(
                    blob.orientation_rad.cos().abs() < 0.05,
                    "{}",
                    blob.orientation_rad
                );
                assert!(segmenter.config().is_elongated(blob));
            } else {
                assert!(ratio < 1.1, "{name} cam {k}: ratio {ratio}");
                assert!(!segmenter.config().is_elongated(blob));
            }
        }
    }
}

#[test]
fn background_is_dark_noisy_deterministic_and_moves() {
    let (a, blobs) = render_and_segment(&Scene::empty(), 1);
    let (b, _) = render_and_segment(&Scene::empty(), 2);
    let (a_again, _) = render_and_segment(&Scene::empty(), 1);
    assert!(!blobs.left.is_seen() && !blobs.right.is_seen());
    assert_eq!(blobs.left.m00 + blobs.right.m00, 0.0);
    let max = *a.iter().chain(&b).max().unwrap();
    assert!(max < 100, "max {max}");
    let mean = a.iter().map(|&v| f64::from(v)).sum::<f64>() / a.len() as f64;
    assert!((20.0..30.0).contains(&mean), "mean {mean}");
    assert_eq!(a, a_again, "one frame number, one image");
    let differ = |x: &[u8], y: &[u8]| x.iter().zip(y).filter(|(p, q)| p != q).count();
    assert!(
        differ(&a, &b) > a.len() * 3 / 4,
        "frames 1 and 2 barely differ"
    );
    assert!(
        differ(&a[..LEN], &a[LEN..]) > LEN * 3 / 4,
        "left and right identical"
    );
}

#[test]
fn distractors_are_separate_blobs_where_they_project() {
    // The LED 1.5 m ahead and two distractors as large, one farther up-left, one nearer
    // down-right.
    let pose = Pose2::default();
    let mut t = truth(0, pose, Point3::new(1650.0, 39.0, 150.0), 10.0);
    t.distractor_count = 2;
    t.distractors_mm[0] = [1850.0, 450.0, 420.0, 12.0];
    t.distractors_mm[1] = [1350.0, -330.0, 40.0, 10.0];
    let iso = left_from_world(rig(), &ArmMount::THESIS_ASSUMED, pose);
    let scene = Scene::from_truth(&t, &iso);
    assert_eq!(scene.objects().count(), 3);
    let (payload, blobs) = render_and_segment(&scene, 9);
    for (k, global) in [blobs.left, blobs.right].into_iter().enumerate() {
        let image = &payload[k * LEN..(k + 1) * LEN];
        let mut segmenter = Segmenter::new(&SegmentConfig::default(), 640, 480, 640).unwrap();
        let mut windows: Vec<Roi> = Vec::new();
        let mut area_sum = 0.0;
        for object in scene.objects() {
            let centre = object.centre_mm();
            let expected = projections(&centre)[k].unwrap();
            let radius_px = 760.0 * object.radius_mm / centre.coords.norm();
            assert!(
                well_inside(Some(expected), radius_px),
                "cam {k}: {expected:?}"
            );
            let roi = Roi::new(expected.u as u32 - 20, expected.v as u32 - 20, 40, 40);
            assert!(
                windows.iter().all(|w| roi.u0 >= w.u0 + w.width
                    || w.u0 >= roi.u0 + roi.width
                    || roi.v0 >= w.v0 + w.height
                    || w.v0 >= roi.v0 + roi.height),
                "objects too close to tell apart"
            );
            windows.push(roi);
            segmenter.set_roi(Some(roi));
            let blob = segmenter.step(image).unwrap();
            assert!(blob.is_seen(), "cam {k}: object at {centre:?} not seen");
            assert!(
                distance(&blob, expected) < 0.3,
                "cam {k}: {}",
                distance(&blob, expected)
            );
            area_sum += blob.m00;
        }
        // Nothing bright outside the three windows, and the thesis's global moments fall
        // between the objects, on none of them.
        assert_eq!(global.m00, area_sum, "cam {k}");
        let target = projections(&scene.target().unwrap().centre_mm())[k].unwrap();
        assert!(distance(&global, target) > 20.0);
    }
}

#[test]
fn a_frame_shows_the_truth_moved_to_its_capture_instant() {
    // The robot turns on the spot at 1 rad/s with its heading crossing ±π, while the LED
    // moves sideways at 100 mm/s; the truths are 15 and 10 ms old when the frame is taken.
    let rate_rad_s = 1.0;
    let at = |t_ns: u64, t0_ns: u64| {
        let dt_s = (t_ns as f64 - t0_ns as f64) * 1e-9;
        let heading = PI - 0.005 + rate_rad_s * dt_s;
        let pose = Pose2 {
            x_mm: 1000.0,
            y_mm: 500.0,
            theta_rad: heading,
        };
        let target = Point3::new(1000.0 - 1400.0, 500.0 + 100.0 * dt_s, 150.0);
        (pose, target)
    };
    let wrapped = |mut p: Pose2| {
        if p.theta_rad > PI {
            p.theta_rad -= 2.0 * PI;
        }
        p
    };
    let mut sim = source(Duration::from_millis(1));
    let now = monotonic_now_ns();
    let t0 = now - 15_000_000;
    let t1 = now - 10_000_000;
    for t in [t0, t1] {
        let (pose, target) = at(t, t0);
        sim.observe(&truth(t, wrapped(pose), target, 10.0));
    }
    sim.start().unwrap();
    let mut payload = vec![0u8; 2 * LEN];
    let info = sim.next_into_payload(&mut payload).unwrap().unwrap();
    assert!(info.capture_ns >= now);
    let blobs = segment(&payload, &info);

    let mount = ArmMount::THESIS_ASSUMED;
    let seen_from =
        |(pose, target): (Pose2, Point3<f64>)| left_from_world(rig(), &mount, pose) * target;
    let expected = projections(&seen_from(at(info.capture_ns, t0)));
    let stale = projections(&seen_from(at(t1, t0)));
    for (k, blob) in [blobs.left, blobs.right].iter().enumerate() {
        let (e, s) = (expected[k].unwrap(), stale[k].unwrap());
        assert!(blob.is_seen());
        println!(
            "cam {k}: {:.3} px from the truth at capture, {:.1} px from the newest truth",
            distance(blob, e),
            distance(blob, s)
        );
        assert!(distance(blob, e) < 0.3, "cam {k}: {}", distance(blob, e));
        assert!(distance(blob, s) > 3.0, "cam {k}: the motion should show");
    }
}

#[test]
fn hidden_or_broken_objects_draw_nothing_and_never_panic() {
    let cases = [
        (
            "behind",
            BrightObject::sphere(Point3::new(0.0, 0.0, -500.0), 10.0),
        ),
        (
            "far beside",
            BrightObject::sphere(Point3::new(2000.0, 0.0, 500.0), 10.0),
        ),
        (
            "just outside the image",
            BrightObject::sphere(Point3::new(-700.0, 0.0, 900.0), 10.0),
        ),
        (
            "around the lens",
            BrightObject::sphere(Point3::new(0.0, 0.0, 5.0), 10.0),
        ),
        (
            "touching the lens",
            BrightObject::sphere(Point3::new(0.0, 10.5, 0.0), 10.0),
        ),
        (
            "in the lens plane",
            BrightObject::sphere(Point3::new(300.0, 0.0, 0.0), 10.0),
        ),
        (
            "nan",
            BrightObject::sphere(Point3::new(f64::NAN, 0.0, 500.0), 10.0),
        ),
        (
            "infinite",
            BrightObject::sphere(Point3::new(0.0, 0.0, f64::INFINITY), 10.0),
        ),
        (
            "zero radius",
            BrightObject::sphere(Point3::new(0.0, 0.0, 500.0), 0.0),
        ),
        (
            "negative radius",
            BrightObject::sphere(Point3::new(0.0, 0.0, 500.0), -5.0),
        ),
        (
            "capsule behind",
            BrightObject::capsule(Point3::new(0.0, 0.0, -300.0), Vector3::x(), 400.0, 10.0),
        ),
        (
            "capsule through the lens",
            BrightObject::capsule(Point3::new(0.0, 0.0, 0.0), Vector3::z(), 400.0, 10.0),
        ),
    ];
    for (name, object) in cases {
        let mut payload = vec![0u8; 2 * LEN];
        let (left, right) = payload.split_at_mut(LEN);
        let stats = shared()
            .render(&Scene::with_target(object), 4, left, right)
            .unwrap();
        assert_eq!(stats.objects_drawn, [0, 0], "{name}");
        let max = *payload.iter().max().unwrap();
        assert!(max < 100, "{name}: max {max}");
    }
    // A whole truth out of view: the LED behind the robot.
    let pose = Pose2::default();
    let mut sim = source(Duration::from_millis(1));
    sim.observe(&truth(0, pose, Point3::new(-800.0, 0.0, 150.0), 10.0));
    sim.start().unwrap();
    let mut payload = vec![0u8; 2 * LEN];
    let info = sim.next_into_payload(&mut payload).unwrap().unwrap();
    let blobs = segment(&payload, &info);
    assert!(!blobs.left.is_seen() && !blobs.right.is_seen());
}

#[test]
fn the_fast_path_draws_exactly_what_supersampling_every_pixel_draws() {
    let mut brute = shared().clone();
    brute.brute_force = true;
    let mut scene = Scene::with_target(BrightObject::capsule(
        Point3::new(-150.0, -100.0, 450.0),
        Vector3::new(1.0, 0.6, 0.3),
        140.0,
        7.0,
    ));
    // Near a corner, cut by the image border, and a big one close to the field's edge.
    scene.push_distractor(BrightObject::sphere(
        left_point_seen_at(Side::Left, Pixel::new(25.0, 20.0), 600.0),
        9.0,
    ));
    scene.push_distractor(BrightObject::sphere(
        left_point_seen_at(Side::Left, Pixel::new(645.0, 300.0), 500.0),
        12.0,
    ));
    // Centred beyond the bottom-right corner, outside the field of view, reaching into it.
    let corner = left_point_seen_at(Side::Left, Pixel::new(639.0, 479.0), 1.0);
    let beyond = Vector3::new(1.35 * corner.x, 1.35 * corner.y, 1.0).normalize();
    assert!(
        projections(&Point3::from(beyond))
            .iter()
            .all(|p| !well_inside(*p, 0.0))
    );
    scene.push_distractor(BrightObject::sphere(Point3::from(1500.0 * beyond), 300.0));
    let mut fast = vec![0u8; 2 * LEN];
    let mut reference = vec![0u8; 2 * LEN];
    let (l, r) = fast.split_at_mut(LEN);
    let stats = shared().render(&scene, 5, l, r).unwrap();
    let (l, r) = reference.split_at_mut(LEN);
    let brute_stats = brute.render(&scene, 5, l, r).unwrap();
    println!("fast {stats:?}\nbrute {brute_stats:?}");
    assert_eq!(stats.objects_drawn, brute_stats.objects_drawn);
    assert_eq!(stats.lit_px, brute_stats.lit_px);
    assert!(stats.objects_drawn[0] == 4 && stats.lit_px[0] > 2000);
    let differing = fast.iter().zip(&reference).filter(|(a, b)| a != b).count();
    assert_eq!(differing, 0);
    assert!(stats.tested_px[0] < brute_stats.tested_px[0] / 4);
}

/// CPU time of the calling thread, ns.
fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the thread CPU clock exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[test]
fn frames_follow_the_period_grid_sleeping_not_spinning() {
    let period = Duration::from_millis(20);
    let period_ns = period.as_nanos() as u64;
    let mut sim = source(period);
    let (mut left, mut right) = (vec![0u8; LEN], vec![0u8; LEN]);
    assert_eq!(sim.next_due_ns(), None);
    assert_eq!(
        sim.next_into(&mut left, &mut right),
        Err(SourceError::NotStarted)
    );
    sim.start().unwrap();
    let first_due = sim.next_due_ns().unwrap();
    let mut cpu_waiting_ns = 0;
    for sequence in 1..=4 {
        let due = sim.next_due_ns().unwrap();
        assert_eq!(due, first_due + (sequence - 1) * period_ns);
        let cpu = thread_cpu_ns();
        let info = sim.next_into(&mut left, &mut right).unwrap().unwrap();
        cpu_waiting_ns += thread_cpu_ns() - cpu;
        assert_eq!(info.sequence, sequence);
        assert_eq!(info.skew_ns, 0);
        assert!(info.capture_ns >= due);
        assert!(
            info.capture_ns < due + period_ns,
            "woke {} ns late",
            info.capture_ns - due
        );
        assert_eq!(sim.next_due_ns(), Some(due + period_ns));
    }
    // Three frames waited a whole period each: a spinning wait would burn 60 ms of CPU.
    assert!(
        cpu_waiting_ns < 20_000_000,
        "{cpu_waiting_ns} ns of CPU for 60 ms of waiting"
    );

    // A call 3.5 periods late takes its frame at once and skips the slots it missed.
    let due = sim.next_due_ns().unwrap();
    std::thread::sleep(Duration::from_nanos(
        (due + 7 * period_ns / 2).saturating_sub(monotonic_now_ns()),
    ));
    let info = sim.next_into(&mut left, &mut right).unwrap().unwrap();
    assert!(info.capture_ns >= due + 7 * period_ns / 2);
    let next = sim.next_due_ns().unwrap();
    assert!(next > info.capture_ns);
    assert_eq!(
        (next - first_due) % period_ns,
        0,
        "the grid keeps its phase"
    );
    assert_eq!(sim.missed_slots(), (next - due) / period_ns - 1);
    assert!(sim.missed_slots() >= 3);

    sim.stop();
    assert_eq!(sim.next_due_ns(), None);
    assert_eq!(
        sim.next_into(&mut left, &mut right),
        Err(SourceError::NotStarted)
    );
}

#[test]
fn wrong_buffer_sizes_are_refused() {
    let mut sim = source(Duration::from_millis(1));
    sim.start().unwrap();
    let (mut short, mut good) = (vec![0u8; LEN - 1], vec![0u8; LEN]);
    let err = sim.next_into(&mut short, &mut good).unwrap_err();
    assert!(matches!(
        err,
        SourceError::BufferLength {
            which: Side::Left,
            expected: LEN,
            ..
        }
    ));
    let mut long = vec![0u8; LEN + 640];
    let err = sim.next_into(&mut good.clone(), &mut long).unwrap_err();
    assert!(
        matches!(err, SourceError::BufferLength { which: Side::Right, actual, .. } if actual == LEN + 640)
    );
    let err = shared()
        .render(&Scene::empty(), 1, &mut good, &mut short)
        .unwrap_err();
    assert!(matches!(
        err,
        SourceError::BufferLength {
            which: Side::Right,
            ..
        }
    ));
    let mut payload = vec![0u8; 2 * LEN + 1];
    assert_eq!(
        sim.next_into_payload(&mut payload),
        Err(SourceError::PayloadLength {
            expected: 2 * LEN,
            actual: 2 * LEN + 1
        })
    );
}

#[test]
fn without_truth_the_frames_are_background_only() {
    let mut sim = source(Duration::from_millis(1));
    assert_eq!(sim.kind(), FrameSource::Simulated);
    assert_eq!(sim.geometry(), FrameGeometry::mono8(640, 480));
    sim.start().unwrap();
    assert!(!sim.has_truth());
    let mut payload = vec![0u8; 2 * LEN];
    let info = sim.next_into_payload(&mut payload).unwrap().unwrap();
    assert!(payload.iter().all(|&v| v < 100));
    assert!(!segment(&payload, &info).left.is_seen());
    assert!(sim.observe(&truth(
        monotonic_now_ns(),
        Pose2::default(),
        Point3::new(1000.0, 0.0, 150.0),
        10.0
    )));
    assert!(sim.has_truth());
    let info = sim.next_into_payload(&mut payload).unwrap().unwrap();
    assert_eq!(info.sequence, 2);
    let blobs = segment(&payload, &info);
    assert!(blobs.left.is_seen() && blobs.right.is_seen());
}

#[test]
fn options_and_rigs_are_validated() {
    let ok = SimOptions::default();
    assert_eq!(ok.validate(), Ok(()));
    assert_eq!(
        ok.check_threshold(SegmentConfig::default().threshold()),
        Ok(())
    );
    let key = |r: Result<(), SourceError>| match r {
        Err(SourceError::Config { key, .. }) => key,
        other => panic!("{other:?}"),
    };
    assert_eq!(
        key(SimOptions { led_grey: 31, ..ok }.validate()),
        "led_grey"
    );
    assert_eq!(
        key(SimOptions {
            background_noise_grey: 30,
            ..ok
        }
        .validate()),
        "background_noise_grey"
    );
    assert_eq!(
        key(SimOptions {
            supersample: 0,
            ..ok
        }
        .validate()),
        "supersample"
    );
    assert_eq!(
        key(SimOptions {
            supersample: 17,
            ..ok
        }
        .validate()),
        "supersample"
    );
    assert_eq!(
        key(SimOptions {
            led_grey: 200,
            ..ok
        }
        .check_threshold(200)),
        "led_grey"
    );
    assert_eq!(
        key(SimOptions {
            background_mean_grey: 198,
            ..ok
        }
        .check_threshold(200)),
        "background_mean_grey"
    );
    let mut rig = StereoRig::thesis();
    rig.right.width_px = 320;
    let err = SimRenderer::new(&rig, &ok).unwrap_err();
    assert!(
        err.to_string()
            .contains("left camera is 640x480 but the right 320x480"),
        "{err}"
    );
    let err = SimSource::from_renderer(shared().clone(), ArmMount::THESIS_ASSUMED, Duration::ZERO)
        .unwrap_err();
    assert!(err.to_string().contains("frame_period_ms"), "{err}");
    // A small camera builds quickly through the public constructor.
    let mut rig = StereoRig::thesis();
    for c in [&mut rig.left, &mut rig.right] {
        (c.width_px, c.height_px, c.cx_px, c.cy_px) = (64, 48, 32.0, 24.0);
    }
    let sim = SimSource::new(
        &rig,
        &RobotConfig::default(),
        Duration::from_millis(33),
        &ok,
    )
    .unwrap();
    assert_eq!(sim.geometry(), FrameGeometry::mono8(64, 48));
    assert_eq!(sim.period_ns(), 33_000_000);
}

#[test]
fn the_field_bounds_are_sane() {
    let (field, pixel) = shared().angles(Side::Left);
    // The left image's corner rays are ≈ 33° off axis (undistorted), a pixel ≈ 1/726 rad.
    assert!((0.5..0.75).contains(&field), "{field}");
    assert!((0.5 / 726.0..1.5 / 726.0).contains(&pixel), "{pixel}");
}

/// Render time of a stereo frame. Run in release:
/// `cargo test --release -p momac-capture render_time -- --ignored --nocapture`.
#[test]
#[ignore = "timing: run in release"]
fn render_time() {
    let pose = Pose2::default();
    let iso = left_from_world(rig(), &ArmMount::THESIS_ASSUMED, pose);
    let mut distractor = truth(0, pose, Point3::new(1650.0, 39.0, 150.0), 10.0);
    distractor.distractor_count = 2;
    distractor.distractors_mm[0] = [1850.0, 450.0, 420.0, 12.0];
    distractor.distractors_mm[1] = [1350.0, -330.0, 40.0, 10.0];
    let near = truth(0, pose, Point3::new(750.0, 0.0, 150.0), 10.0);
    let mut elongated = truth(0, pose, Point3::new(1350.0, 0.0, 150.0), 6.0);
    elongated.target_axis = [0.0, 0.0, 1.0];
    elongated.target_length_mm = 60.0;
    let (mut left, mut right) = (vec![0u8; LEN], vec![0u8; LEN]);
    for (name, t) in [
        ("background only", None),
        ("LED 1.5 m + 2 distractors", Some(distractor)),
        ("LED 0.6 m from the camera", Some(near)),
        ("capsule 1.2 m", Some(elongated)),
    ] {
        let scene = t.map_or(Scene::empty(), |t| Scene::from_truth(&t, &iso));
        let mut times: Vec<u64> = (0..3000u64)
            .map(|frame| {
                let start = Instant::now();
                shared()
                    .render(&scene, frame, &mut left, &mut right)
                    .unwrap();
                start.elapsed().as_nanos() as u64
            })
            .collect();
        times.sort_unstable();
        let mean = times.iter().sum::<u64>() as f64 / times.len() as f64;
        println!(
            "{name:28}: mean {:.1} µs, median {:.1} µs, p99 {:.1} µs per stereo frame",
            mean / 1e3,
            times[times.len() / 2] as f64 / 1e3,
            times[times.len() * 99 / 100] as f64 / 1e3
        );
    }
    let start = Instant::now();
    let _ = SimRenderer::new(&StereoRig::thesis(), &SimOptions::default()).unwrap();
    println!(
        "construction (both ray tables): {:.1} ms",
        start.elapsed().as_secs_f64() * 1e3
    );
}

/// The distractor-1500 scenario's geometry along a straight approach: a small lamp on the
/// floor ahead-right starts smaller than the LED and, nearer, outgrows it mid-approach — so
/// `Selection::Largest` jumps to it — while `Selection::Tracking` stays on the LED in both
/// cameras all the way (the closed-loop test grips in this scenario).
#[test]
fn tracking_stays_on_the_led_where_the_nearer_lamp_outgrows_it() {
    let led = Point3::new(1650.0, 39.0, 150.0);
    let mut t = truth(0, Pose2::default(), led, 10.0);
    t.distractor_count = 2;
    t.distractors_mm[0] = [1850.0, 450.0, 420.0, 8.0];
    t.distractors_mm[1] = [1300.0, -100.0, 40.0, 7.0];
    let config =
        SegmentConfig::default().with_selection(momac_types::config::BlobSelection::Tracking);
    let mut tracking = StereoSegmenter::new(&config, 640, 480, 640).unwrap();
    tracking.set_selection(momac_segment::Selection::Tracking);
    let mut largest = StereoSegmenter::new(&config, 640, 480, 640).unwrap();
    largest.set_selection(momac_segment::Selection::Largest);
    let header = CaptureInfo {
        sequence: 1,
        capture_ns: 1,
        skew_ns: 0,
    }
    .header(&FrameGeometry::mono8(640, 480), FrameSource::Simulated);
    let mut largest_on_the_lamp = 0;
    // The robot drives from 1.5 m to the stop (arm base 500 mm short of the LED), 10 mm a
    // frame (100 mm/s at 10 fps: coarser than the pipeline's 3 mm at 30 fps).
    for (k, x_mm) in (0..=1000).step_by(10).enumerate() {
        let pose = Pose2 {
            x_mm: f64::from(x_mm),
            y_mm: 0.0,
            theta_rad: 0.0,
        };
        t.robot_pose = [pose.x_mm, 0.0, 0.0];
        let iso = left_from_world(rig(), &ArmMount::THESIS_ASSUMED, pose);
        let scene = Scene::from_truth(&t, &iso);
        let target = projections(&scene.target().unwrap().centre_mm());
        let mut payload = vec![0u8; 2 * LEN];
        let (left, right) = payload.split_at_mut(LEN);
        shared().render(&scene, k as u64, left, right).unwrap();
        let tracked = tracking.step(&header, &payload).unwrap();
        let big = largest.step(&header, &payload).unwrap();
        for (side, blob, other) in [
            (0, &tracked.left, &big.left),
            (1, &tracked.right, &big.right),
        ] {
            let expected = target[side].unwrap();
            assert!(
                blob.is_seen() && distance(blob, expected) < 1.0,
                "x {x_mm} mm, camera {side}: tracking took {blob:?}, the LED is at {expected:?}"
            );
            if distance(other, expected) > 50.0 {
                largest_on_the_lamp += 1;
            }
        }
    }
    assert_eq!(tracking.track_losses(), 0);
    // The scenario does what it is for: the largest region is the lamp for a good part of
    // the approach (about robot x 300–650 mm, both cameras).
    assert!(
        largest_on_the_lamp > 40,
        "`largest` left the LED in only {largest_on_the_lamp} images"
    );
}
