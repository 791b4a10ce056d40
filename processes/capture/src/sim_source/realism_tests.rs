//! Each effect of a camera profile, seen in rendered frames (segmented by the real `segment`
//! library where a blob is the point).

use std::f64::consts::PI;
use std::sync::OnceLock;
use std::time::Duration;

use momac_segment::StereoSegmenter;
use momac_types::config::{CameraProfile, SegmentConfig, Source, parse_camera_profiles};
use momac_types::geometry::{ArmMount, Pose2, StereoRig};
use momac_types::msg::{BlobPair, FrameSource, WorldTruth};
use nalgebra::Point3;

use super::*;
use crate::source::{CaptureInfo, FrameGeometry, StereoSource, monotonic_now_ns};

const W: usize = 640;
const H: usize = 480;
const LEN: usize = W * H;
const MS: u64 = 1_000_000;

/// The ideal renderer, built once (building one undistorts 2 × 307 200 pixels); profiles are
/// applied to clones of it.
fn ideal() -> &'static SimRenderer {
    static RENDERER: OnceLock<SimRenderer> = OnceLock::new();
    RENDERER.get_or_init(|| SimRenderer::new(&StereoRig::thesis(), &SimOptions::default()).unwrap())
}

/// The ideal profile with some keys changed, read through the loader as a user's file is.
fn profile(overrides: &[(&str, &str)]) -> CameraProfile {
    let mut keys: Vec<(String, String)> = [
        ("seed", "1"),
        ("max_skew_ms", "0.0"),
        ("exposure_ms", "0.0"),
        ("blur_samples", "1"),
        ("led_gain", "1.0"),
        ("bloom_radius_px", "0.0"),
        ("bloom_fraction", "0.0"),
        ("gradient_grey", "0"),
        ("window_grey", "0"),
        ("window_centre_mm", "[0.0, 0.0, 0.0]"),
        ("window_size_mm", "[0.0, 0.0]"),
        ("lamp_count", "0"),
        ("lamp_radius_mm", "0.0"),
        ("lamp_height_mm", "0.0"),
        ("lamp_spread_mm", "0.0"),
        ("floor_highlight_count", "0"),
        ("floor_highlight_grey", "0"),
        ("floor_highlight_radius_px", "0.0"),
        ("frame_jitter_ms", "0.0"),
        ("drop_probability", "0.0"),
        ("vignetting", "0.0"),
        ("right_gain", "1.0"),
    ]
    .iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect();
    for (k, v) in overrides {
        let slot = keys
            .iter_mut()
            .find(|(key, _)| key == k)
            .expect("a profile key");
        slot.1 = v.to_string();
    }
    let mut text = "camera_profile = \"t\"\n[camera_profiles.t]\n".to_string();
    for (k, v) in keys {
        text += &format!("{k} = {v}\n");
    }
    let profiles = parse_camera_profiles(&Source::from_text("test.toml", text))
        .unwrap_or_else(|e| panic!("{e}"));
    *profiles.selected()
}

fn source_with(profile: &CameraProfile, period: Duration) -> SimSource {
    SimSource::from_renderer(
        ideal().reprofiled(profile),
        ArmMount::THESIS_ASSUMED,
        period,
    )
    .unwrap()
}

fn truth(stamp_ns: u64, pose: Pose2, target_world_mm: Point3<f64>, radius_mm: f64) -> WorldTruth {
    WorldTruth {
        stamp_ns,
        robot_pose: [pose.x_mm, pose.y_mm, pose.theta_rad],
        target_world_mm: target_world_mm.into(),
        target_radius_mm: radius_mm,
        ..WorldTruth::default()
    }
}

fn segment(payload: &[u8], sequence: u64, skew_ns: i64) -> BlobPair {
    let info = CaptureInfo {
        sequence,
        capture_ns: 1,
        skew_ns,
    };
    let header = info.header(&FrameGeometry::mono8(640, 480), FrameSource::Simulated);
    let mut segmenter = StereoSegmenter::for_header(&SegmentConfig::default(), &header).unwrap();
    segmenter.step(&header, payload).unwrap()
}

/// Renders `sim`'s frame `sequence` at `capture_ns` into one payload; returns it and the skew.
fn render(sim: &mut SimSource, sequence: u64, capture_ns: u64) -> (Vec<u8>, i64) {
    let mut payload = vec![0u8; 2 * LEN];
    let (left, right) = payload.split_at_mut(LEN);
    let skew = sim.render_at(sequence, capture_ns, left, right).unwrap();
    (payload, skew)
}

/// Renders one scene (left frame `FL`) through `renderer` at one instant for both cameras.
fn render_scene(renderer: &SimRenderer, scene: &Scene) -> Vec<u8> {
    let mut payload = vec![0u8; 2 * LEN];
    let (left, right) = payload.split_at_mut(LEN);
    let mut scratch = RenderScratch::new(renderer.geometry());
    let scenes = [*scene];
    renderer
        .render_exposure([&scenes, &scenes], 1, left, right, &mut scratch)
        .unwrap();
    payload
}

/// The robot at the origin heading along x, a static LED at `target`.
const HOME: Pose2 = Pose2 {
    x_mm: 0.0,
    y_mm: 0.0,
    theta_rad: 0.0,
};

#[test]
fn an_ideal_profile_renders_exactly_the_ideal_frames() {
    let named = CameraProfile::ideal();
    assert!(named.is_ideal());
    let renderer = ideal().reprofiled(&named);
    let scene = Scene::with_target(BrightObject::sphere(Point3::new(30.0, -20.0, 900.0), 9.0));
    let mut a = vec![0u8; 2 * LEN];
    let mut b = vec![0u8; 2 * LEN];
    let (al, ar) = a.split_at_mut(LEN);
    ideal().render(&scene, 7, al, ar).unwrap();
    let (bl, br) = b.split_at_mut(LEN);
    let mut scratch = RenderScratch::new(renderer.geometry());
    renderer
        .render_exposure([&[scene], &[scene]], 7, bl, br, &mut scratch)
        .unwrap();
    assert!(a == b, "an ideal profile must not change a pixel");

    // And the source: no skew, the frame grid without jitter.
    let mut sim = source_with(&named, Duration::from_millis(20));
    let t = monotonic_now_ns();
    sim.observe(&truth(t, HOME, Point3::new(1500.0, 0.0, 150.0), 10.0));
    let (frame, skew) = render(&mut sim, 3, t);
    let mut c = vec![0u8; 2 * LEN];
    let (cl, cr) = c.split_at_mut(LEN);
    ideal().render(&sim.scene_at(t), 3, cl, cr).unwrap();
    assert_eq!(skew, 0);
    assert!(frame == c);
}

#[test]
fn the_right_image_is_exposed_skew_later_and_shows_the_motion_meanwhile() {
    let p = profile(&[("max_skew_ms", "15.0"), ("seed", "11")]);
    let mut sim = source_with(&p, Duration::from_millis(30));
    // A target crossing at 1 m/s, 1.5 m ahead: 15 mm (≈ 8 px) in 15 ms.
    let speed_mm_s = 1000.0;
    let t0 = 10_000 * MS;
    let at = |t_ns: u64| {
        Point3::new(
            1500.0,
            -200.0 + speed_mm_s * (t_ns as f64 - t0 as f64) * 1e-9,
            150.0,
        )
    };
    for t in [t0, t0 + 5 * MS] {
        sim.observe(&truth(t, HOME, at(t), 10.0));
    }
    let mount = ArmMount::THESIS_ASSUMED;
    let rig = ideal().rig();
    let iso = left_from_world(rig, &mount, HOME);
    let mut skews = Vec::new();
    for seq in 1..=12 {
        let capture = t0 + 5 * MS;
        let (payload, skew) = render(&mut sim, seq, capture);
        assert!((0..=15 * MS as i64).contains(&skew), "skew {skew}");
        skews.push(skew);
        let blobs = segment(&payload, seq, skew);
        assert!(blobs.left.is_seen() && blobs.right.is_seen());
        let left_px = rig.left.project(&(iso * at(capture))).unwrap();
        let right_then = rig
            .right
            .project(&rig.to_right(&(iso * at(capture))))
            .unwrap();
        let right_now = rig
            .right
            .project(&rig.to_right(&(iso * at(capture + skew as u64))))
            .unwrap();
        let d = |b: &momac_types::msg::CameraBlob, p: momac_types::geometry::Pixel| {
            (b.centroid_u_px - p.u).hypot(b.centroid_v_px - p.v)
        };
        assert!(
            d(&blobs.left, left_px) < 0.3,
            "left {}",
            d(&blobs.left, left_px)
        );
        assert!(
            d(&blobs.right, right_now) < 0.3,
            "right at its own instant: {}",
            d(&blobs.right, right_now)
        );
        let motion_px = (right_now.u - right_then.u).hypot(right_now.v - right_then.v);
        assert!(
            (d(&blobs.right, right_then) - motion_px).abs() < 0.4,
            "the right blob is displaced by the motion during the skew ({motion_px:.2} px)"
        );
    }
    skews.sort_unstable();
    skews.dedup();
    assert!(skews.len() > 8, "the skew varies per frame: {skews:?}");
    assert!(*skews.last().unwrap() > 7 * MS as i64, "{skews:?}");
    // Through the source trait, the header carries it.
    sim.start().unwrap();
    let mut payload = vec![0u8; 2 * LEN];
    let info = sim.next_into_payload(&mut payload).unwrap().unwrap();
    let header = info.header(&FrameGeometry::mono8(640, 480), FrameSource::Simulated);
    assert_eq!(header.left_right_skew_ns, info.skew_ns);
    assert_eq!(
        info.skew_ns,
        sim.renderer().effects().unwrap().skew_ns(info.sequence)
    );
}

/// The horizontal extent of the bright blob in the left image: columns with a pixel above
/// the segment threshold.
fn blob_width_px(image: &[u8]) -> usize {
    (0..W)
        .filter(|&u| (0..H).any(|v| image[v * W + u] > 200))
        .count()
}

#[test]
fn motion_blur_grows_with_the_angular_speed_during_the_exposure() {
    let exposure_ms = 16.0;
    // A bright LED (gain 8): the streak stays saturated, as a real LED's does, instead of
    // fading below the threshold.
    let p = profile(&[
        ("exposure_ms", "16.0"),
        ("blur_samples", "8"),
        ("led_gain", "8.0"),
    ]);
    let mut widths = Vec::new();
    for rate_rad_s in [0.0, 0.5, 1.0, 2.0] {
        let mut sim = source_with(&p, Duration::from_millis(30));
        let t0 = 10_000 * MS;
        for t in [t0, t0 + 5 * MS] {
            let pose = Pose2 {
                theta_rad: rate_rad_s * (t - t0) as f64 * 1e-9,
                ..HOME
            };
            sim.observe(&truth(t, pose, Point3::new(1500.0, 0.0, 150.0), 8.0));
        }
        let (payload, _) = render(&mut sim, 1, t0 + 5 * MS);
        widths.push(blob_width_px(&payload[..LEN]) as f64);
    }
    println!("blob widths {widths:?}");
    let fx = ideal().rig().left.fx_px;
    // The sub-exposures span (K − 1)/K of the exposure.
    let streak = |rate: f64| fx * rate * exposure_ms * 1e-3 * 7.0 / 8.0;
    for (i, rate) in [0.5, 1.0, 2.0].iter().enumerate() {
        let grown = widths[i + 1] - widths[0];
        assert!(
            widths[i + 1] > widths[i],
            "blur must grow with speed: {widths:?}"
        );
        assert!(
            (grown - streak(*rate)).abs() < 0.35 * streak(*rate) + 2.0,
            "at {rate} rad/s the blob grew {grown} px, the streak is {:.1} px",
            streak(*rate)
        );
    }
}

#[test]
fn bloom_makes_leds_look_larger_and_a_far_small_one_still_saturates() {
    let p = profile(&[
        ("led_gain", "4.0"),
        ("bloom_radius_px", "3.0"),
        ("bloom_fraction", "0.3"),
    ]);
    let renderer = ideal().reprofiled(&p);
    let fx = ideal().rig().left.fx_px;
    let mut last_ratio = 0.0;
    for (depth_mm, radius_mm) in [(800.0, 10.0), (1500.0, 8.0), (2700.0, 3.0)] {
        let led = Point3::new(0.0, 0.0, depth_mm);
        let scene = Scene::with_target(BrightObject::sphere(led, radius_mm));
        let bloomed = render_scene(&renderer, &scene);
        let plain = render_scene(ideal(), &scene);
        let count = |img: &[u8], above: u8| img[..LEN].iter().filter(|&&v| v > above).count();
        let saturated = bloomed[..LEN].iter().filter(|&&v| v == 255).count();
        let r_px = fx * radius_mm / depth_mm;
        let geometric = PI * r_px * r_px;
        let apparent = count(&bloomed, 200) as f64;
        println!(
            "{depth_mm} mm r {radius_mm}: geometric {geometric:.1} px², ideal {} px, bloomed {apparent} px, saturated {saturated}",
            count(&plain, 200)
        );
        let ideal_area = count(&plain, 200) as f64;
        let ring = 0.3 * 2.0 * PI * r_px;
        assert!(
            apparent > geometric.max(ideal_area) + ring,
            "bloomed {apparent} vs geometric {geometric:.1} and ideal {ideal_area}"
        );
        assert!(
            saturated >= 3,
            "a far small LED still saturates a few pixels"
        );
        // Relatively, bloom matters more the smaller the LED looks.
        let ratio = apparent / geometric;
        assert!(ratio > last_ratio, "{ratio} after {last_ratio}");
        last_ratio = ratio;
    }
}

#[test]
fn the_lab_clutter_is_where_the_profile_puts_it() {
    let lab = CameraProfile::lab();
    let mut sim = source_with(&lab, Duration::from_millis(30));
    let effects = sim.renderer().effects().unwrap().clone();
    let rig = ideal().rig().clone();
    let mount = ArmMount::THESIS_ASSUMED;

    // Floor highlights and the gradient: an empty view (facing away from window and lamps
    // is not needed: with no truth there is no clutter in the world, only the image's own).
    let empty = render_scene(sim.renderer(), &Scene::empty());
    let (upper, lower) = (&empty[..LEN / 2], &empty[LEN / 2..LEN]);
    assert!(
        lower.iter().any(|&v| v > 120),
        "floor highlights in the lower half"
    );
    assert!(
        upper.iter().all(|&v| v < 100),
        "nothing bright above the floor"
    );
    assert!(
        lower.iter().chain(upper).all(|&v| v < 200),
        "below segment's threshold"
    );

    // A lamp: stand a few metres from it, facing it; it is drawn saturated where it projects.
    let mut seen_lamp = false;
    'lamps: for lamp in effects.lamps_world_mm() {
        for back_mm in (2000..12000).step_by(500) {
            let heading = lamp.y.atan2(lamp.x);
            let pose = Pose2 {
                x_mm: lamp.x - back_mm as f64 * heading.cos(),
                y_mm: lamp.y - back_mm as f64 * heading.sin(),
                theta_rad: heading,
            };
            let iso = left_from_world(&rig, &mount, pose);
            let Some(px) = rig.left.project(&(iso * lamp)) else {
                continue;
            };
            if !(px.u > 20.0 && px.v > 20.0 && px.u < W as f64 - 20.0 && px.v < H as f64 - 20.0) {
                continue;
            }
            let t = 10_000 * MS;
            // The target far behind: only the clutter in view.
            let behind = Point3::new(
                pose.x_mm - 3000.0 * heading.cos(),
                pose.y_mm - 3000.0 * heading.sin(),
                150.0,
            );
            sim.observe(&truth(t, pose, behind, 10.0));
            let (payload, _) = render(&mut sim, 1, t);
            let at = px.v.round() as usize * W + px.u.round() as usize;
            assert_eq!(payload[at], 255, "lamp at {px:?}");
            seen_lamp = true;
            break 'lamps;
        }
    }
    assert!(seen_lamp, "some pose sees a lamp");

    // The window: face its centre from 3 m.
    let c = Point3::from(lab.window_centre_mm());
    let heading = c.y.atan2(c.x);
    let pose = Pose2 {
        x_mm: c.x - 3000.0 * heading.cos(),
        y_mm: c.y - 3000.0 * heading.sin(),
        theta_rad: heading,
    };
    let mut sim = source_with(&lab, Duration::from_millis(30));
    let t = 10_000 * MS;
    let behind = Point3::new(
        pose.x_mm - 3000.0 * heading.cos(),
        pose.y_mm - 3000.0 * heading.sin(),
        150.0,
    );
    sim.observe(&truth(t, pose, behind, 10.0));
    let (payload, _) = render(&mut sim, 1, t);
    let iso = left_from_world(&rig, &mount, pose);
    let px = rig
        .left
        .project(&(iso * c))
        .expect("the window's centre is in view");
    let at = px.v.round() as usize * W + px.u.round() as usize;
    assert!(payload[at] >= 140, "window at {px:?}: {}", payload[at]);
    // And it moves in the image as the robot turns.
    let turned = Pose2 {
        theta_rad: heading + 0.1,
        ..pose
    };
    sim.observe(&truth(t + 5 * MS, turned, behind, 10.0));
    sim.observe(&truth(t + 10 * MS, turned, behind, 10.0));
    let iso = left_from_world(&rig, &mount, turned);
    let moved = rig.left.project(&(iso * c)).unwrap();
    assert!((moved.u - px.u).abs() > 20.0, "{px:?} → {moved:?}");
    let (payload, _) = render(&mut sim, 2, t + 10 * MS);
    let at = moved.v.round() as usize * W + moved.u.round() as usize;
    assert!(payload[at] >= 140, "window at {moved:?}: {}", payload[at]);
}

#[test]
fn vignetting_darkens_the_corners_and_the_right_camera_has_its_own_gain() {
    let p = profile(&[("vignetting", "0.4"), ("right_gain", "0.8")]);
    let frame = render_scene(&ideal().reprofiled(&p), &Scene::empty());
    let mean = |img: &[u8], us: std::ops::Range<usize>, vs: std::ops::Range<usize>| {
        let (mut s, mut n) = (0.0, 0.0);
        for v in vs {
            for u in us.clone() {
                s += f64::from(img[v * W + u]);
                n += 1.0;
            }
        }
        s / n
    };
    let (left, right) = frame.split_at(LEN);
    let centre = mean(left, 300..340, 220..260);
    let corner = mean(left, 0..40, 0..40);
    println!("centre {centre:.2}, corner {corner:.2}");
    assert!(
        corner < 0.75 * centre,
        "corners darker: {corner} vs {centre}"
    );
    let ratio = mean(right, 0..W, 0..H) / mean(left, 0..W, 0..H);
    assert!((ratio - 0.8).abs() < 0.03, "right/left {ratio}");
}

#[test]
fn jitter_and_drops_show_in_the_stamps_and_are_reproducible() {
    let p = profile(&[
        ("frame_jitter_ms", "4.0"),
        ("drop_probability", "0.2"),
        ("seed", "5"),
    ]);
    let effects = ideal().reprofiled(&p).effects().unwrap().clone();
    let jitters: Vec<u64> = (0..2000).map(|s| effects.jitter_ns(s)).collect();
    assert!(jitters.iter().all(|&j| j <= 4 * MS));
    let mean = jitters.iter().sum::<u64>() as f64 / jitters.len() as f64;
    assert!(
        (mean - 2e6).abs() < 0.15e6,
        "uniform in 0..4 ms: mean {mean}"
    );
    let drops = (0..10_000).filter(|&s| effects.dropped(s)).count();
    assert!(
        (1700..2300).contains(&drops),
        "{drops} of 10 000 at p = 0.2"
    );
    let again = ideal().reprofiled(&p).effects().unwrap().clone();
    assert!((0..100).all(|s| again.jitter_ns(s) == effects.jitter_ns(s)));

    // Live: the stamps have gaps of whole periods where slots were dropped, and jitter
    // inside them.
    let period = Duration::from_millis(20);
    let mut sim = source_with(&p, period);
    sim.start().unwrap();
    let mut payload = vec![0u8; 2 * LEN];
    let mut stamps = Vec::new();
    for _ in 0..25 {
        let info = sim.next_into_payload(&mut payload).unwrap().unwrap();
        assert_eq!(
            info.sequence,
            stamps.len() as u64 + 1,
            "frames are numbered 1, 2, 3…"
        );
        stamps.push(info.capture_ns);
    }
    let period_ns = period.as_nanos() as f64;
    let gaps = stamps
        .windows(2)
        .filter(|w| (w[1] - w[0]) as f64 > 1.6 * period_ns)
        .count() as u64;
    println!("dropped {} slots, {gaps} gaps", sim.dropped_slots());
    assert!(sim.dropped_slots() > 0, "20 % of 25+ slots");
    assert!(gaps >= 1, "a dropped slot is a gap in the stamps");
    let offsets: Vec<f64> = stamps
        .iter()
        .map(|&s| ((s - stamps[0]) as f64 % period_ns) / 1e6)
        .collect();
    assert!(
        offsets.iter().any(|&o| o > 0.5 && o < 19.5),
        "jitter moves captures off the grid: {offsets:?}"
    );
}

#[test]
fn a_jitter_of_half_the_period_is_refused() {
    let p = profile(&[("frame_jitter_ms", "10.0")]);
    let err = SimSource::from_renderer(
        ideal().reprofiled(&p),
        ArmMount::THESIS_ASSUMED,
        Duration::from_millis(20),
    )
    .unwrap_err();
    assert!(err.to_string().contains("frame_jitter_ms"), "{err}");
    assert!(
        SimSource::from_renderer(
            ideal().reprofiled(&p),
            ArmMount::THESIS_ASSUMED,
            Duration::from_millis(33)
        )
        .is_ok()
    );
}

#[test]
fn the_shipped_profiles_render_the_led_and_the_same_seed_the_same_frames() {
    for p in [CameraProfile::lab(), CameraProfile::harsh()] {
        let mut a = source_with(&p, Duration::from_millis(33));
        let mut b = source_with(&p, Duration::from_millis(33));
        let t = 10_000 * MS;
        for sim in [&mut a, &mut b] {
            sim.observe(&truth(t, HOME, Point3::new(1500.0, 100.0, 150.0), 10.0));
            sim.observe(&truth(
                t + 5 * MS,
                HOME,
                Point3::new(1500.0, 100.0, 150.0),
                10.0,
            ));
        }
        let (fa, sa) = render(&mut a, 4, t + 5 * MS);
        let (fb, sb) = render(&mut b, 4, t + 5 * MS);
        assert!(fa == fb && sa == sb);
        let led = ideal()
            .rig()
            .left
            .project(
                &(left_from_world(ideal().rig(), &ArmMount::THESIS_ASSUMED, HOME)
                    * Point3::new(1500.0, 100.0, 150.0)),
            )
            .unwrap();
        assert_eq!(fa[led.v.round() as usize * W + led.u.round() as usize], 255);
    }
    let lamps = |seed: &str| {
        let p = profile(&[
            ("seed", seed),
            ("lamp_count", "3"),
            ("lamp_radius_mm", "40.0"),
            ("lamp_spread_mm", "4000.0"),
        ]);
        ideal()
            .reprofiled(&p)
            .effects()
            .unwrap()
            .lamps_world_mm()
            .to_vec()
    };
    assert_eq!(lamps("2"), lamps("2"));
    assert_ne!(lamps("2"), lamps("3"));
}
