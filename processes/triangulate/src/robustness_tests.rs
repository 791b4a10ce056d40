//! The stage against what real cameras do: pairs the rig's geometry rules out, and stereo skew
//! while the platform turns (measured: the 3-D error with and without compensation).

use momac_types::config::{ControllerConfig, TriangulationConfig};
use momac_types::geometry::{ArmMount, Pixel, StereoRig};
use momac_types::msg::estimate::flags;
use momac_types::msg::{BlobPair, CameraBlob, Trace};
use nalgebra::{Point3, UnitQuaternion, Vector3};

use crate::Triangulate;
use crate::test_noise::Noise;

const MS: u64 = 1_000_000;

fn blob(px: Pixel) -> CameraBlob {
    CameraBlob {
        seen: 1,
        m00: 30.0,
        centroid_u_px: px.u,
        centroid_v_px: px.v,
        major_axis_px: 3.0,
        minor_axis_px: 3.0,
        ..CameraBlob::default()
    }
}

fn stage_with(triangulation: TriangulationConfig) -> Triangulate {
    let cfg = ControllerConfig {
        triangulation,
        ..ControllerConfig::default()
    };
    Triangulate::new(StereoRig::thesis(), &cfg, ArmMount::THESIS_ASSUMED).unwrap()
}

/// Both pixels of a point given in the arm frame, if both cameras see it.
fn pixels_of_arm(rig: &StereoRig, p_arm: &Point3<f64>) -> Option<(Pixel, Pixel)> {
    let p = rig.arm_to_left(p_arm);
    let l = rig.left.project(&p).filter(|&px| rig.left.contains(px))?;
    let r = rig
        .right
        .project(&rig.to_right(&p))
        .filter(|&px| rig.right.contains(px))?;
    Some((l, r))
}

fn pair(seq: u64, t_ns: u64, l: Pixel, r: Pixel, skew_ns: i64) -> BlobPair {
    BlobPair {
        trace: Trace::for_frame(seq, t_ns),
        left: blob(l),
        right: blob(r),
        left_right_skew_ns: skew_ns,
    }
}

/// A point in the arm frame at `height_mm` above the floor, `range_mm` ahead of the arm base
/// at `bearing_rad` (positive to the right, `Fm` z).
fn arm_point(range_mm: f64, bearing_rad: f64, height_mm: f64) -> Point3<f64> {
    let floor_y = -ArmMount::THESIS_ASSUMED.height_mm;
    Point3::new(
        range_mm * bearing_rad.cos(),
        floor_y + height_mm,
        range_mm * bearing_rad.sin(),
    )
}

#[test]
fn plausible_targets_with_pixel_noise_are_never_rejected() {
    let rig = StereoRig::thesis();
    let mut s = stage_with(TriangulationConfig::default());
    let mut noise = Noise(0x5eed_1234_abcd_0001);
    let mut tried = 0;
    for k in 0..3000u64 {
        let p = arm_point(
            500.0 + 3000.0 * noise.uniform(),
            (noise.uniform() - 0.5) * 0.8,
            800.0 * noise.uniform(),
        );
        let Some((l, r)) = pixels_of_arm(&rig, &p) else {
            continue;
        };
        tried += 1;
        let jitter = noise.vector(0.3);
        let l = Pixel::new(l.u + jitter.x, l.v + jitter.y);
        let r = Pixel::new(r.u + jitter.z, r.v - jitter.x);
        // Frames far apart: no skew state in play.
        let e = s.step(&pair(k + 1, (k + 1) * 1_000 * MS, l, r, 0));
        assert!(e.is_valid(), "{p} rejected: flags {:#x}", e.flags);
        assert_eq!(e.flags & flags::IMPLAUSIBLE, 0);
    }
    assert!(tried > 1000, "only {tried} points in view");
}

#[test]
fn pairs_the_geometry_rules_out_are_not_seen_with_their_reason() {
    let rig = StereoRig::thesis();
    let config = TriangulationConfig::default()
        .with_bounds(3.0, 6000.0, 100.0, 1000.0)
        .unwrap();
    let mut noise = Noise(0x0dd_ba11);
    let mut checked = [0usize; 4];
    for k in 0..4000u64 {
        let mut s = stage_with(config);
        let case = (k % 4) as usize;
        let (p, shift_v) = match case {
            // Two objects: the right blob well off the left one's epipolar line.
            0 => {
                let p = arm_point(
                    800.0 + 2000.0 * noise.uniform(),
                    0.3 * (noise.uniform() - 0.5),
                    400.0,
                );
                let sign = if noise.uniform() < 0.5 { -1.0 } else { 1.0 };
                (p, sign * (4.0 + 60.0 * noise.uniform()))
            }
            // Far beyond the range (a lamp across a hall).
            1 => (
                arm_point(
                    6500.0 + 8000.0 * noise.uniform(),
                    0.3 * (noise.uniform() - 0.5),
                    300.0,
                ),
                0.0,
            ),
            // A reflection in the floor: below it by more than the margin.
            2 => (
                arm_point(
                    2500.0 + 1500.0 * noise.uniform(),
                    0.3 * (noise.uniform() - 0.5),
                    -150.0 - 400.0 * noise.uniform(),
                ),
                0.0,
            ),
            // A lamp above the (lowered) ceiling.
            _ => (
                arm_point(
                    2500.0 + 1500.0 * noise.uniform(),
                    0.3 * (noise.uniform() - 0.5),
                    1050.0 + 300.0 * noise.uniform(),
                ),
                0.0,
            ),
        };
        let Some((l, r)) = pixels_of_arm(&rig, &p) else {
            continue;
        };
        let r = Pixel::new(r.u, r.v + shift_v);
        if !rig.right.contains(r) {
            continue;
        }
        let e = s.step(&pair(1, 1_000 * MS, l, r, 0));
        let reason = [
            flags::EPIPOLAR_MISMATCH,
            flags::BEYOND_RANGE,
            flags::BELOW_FLOOR,
            flags::ABOVE_CEILING,
        ][case];
        assert_eq!(
            e.flags,
            flags::SEEN_LEFT | flags::SEEN_RIGHT | reason,
            "case {case}: {p}, shift {shift_v:.1} px"
        );
        assert_eq!((e.point_left_mm, e.point_arm_mm), ([0.0; 3], [0.0; 3]));
        assert_eq!(s.predictor().last_update_ns(), None, "never fed the filter");
        checked[case] += 1;
    }
    assert!(
        checked.iter().all(|&n| n > 100),
        "cases checked: {checked:?}"
    );
}

/// The 3-D error of the triangulated point at the left image's instant, mm, while the
/// platform turns at `rate_deg_s` about the mid-axle with the right image `skew_ns` late.
#[derive(Debug, Default, Clone, Copy)]
struct ErrorStats {
    sum_mm: f64,
    max_mm: f64,
    n: usize,
}

impl ErrorStats {
    fn add(&mut self, e: f64) {
        self.sum_mm += e;
        self.max_mm = self.max_mm.max(e);
        self.n += 1;
    }
    fn mean_mm(&self) -> f64 {
        self.sum_mm / self.n.max(1) as f64
    }
}

/// Turns a static target through the rig: frames at 30 fps, left at `t`, right at
/// `t + skew_ns`, σ = `noise_px` on each centroid; errors of frames 1.. (frame 0 has no image
/// velocity yet) with compensation `on` and `off`.
fn turning_errors(rate_deg_s: f64, skew_ns: i64, noise_px: f64, seed: u64) -> [ErrorStats; 2] {
    let rig = StereoRig::thesis();
    let mount = ArmMount::THESIS_ASSUMED;
    let axle = Vector3::new(-mount.forward_mm, 0.0, 0.0);
    let frame_ns = 33_333_333u64;
    let frames = 8u64;
    let mut out = [ErrorStats::default(); 2];
    let mut noise = Noise(seed);
    for trial in 0..200 {
        let omega = rate_deg_s.to_radians() * if trial % 2 == 0 { 1.0 } else { -1.0 };
        // The sweep is centred on the view: start half a sweep to the other side.
        let sweep = omega * (frames * frame_ns) as f64 * 1e-9;
        let bearing = 0.5 * sweep + 0.1 * (noise.uniform() - 0.5);
        let target = arm_point(
            800.0 + 2200.0 * noise.uniform(),
            bearing,
            50.0 + 650.0 * noise.uniform(),
        );
        // The target in Fm at time t: the robot has yawed by ω·t about the mid-axle.
        let at = |t_ns: f64| {
            let yaw = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -omega * t_ns * 1e-9);
            Point3::from(yaw * (target.coords - axle) + axle)
        };
        let mut stages = [true, false]
            .map(|on| stage_with(TriangulationConfig::default().with_skew_compensation(on)));
        let jitters: Vec<[f64; 4]> = (0..frames)
            .map(|_| [0; 4].map(|_| noise.gaussian()))
            .collect();
        for k in 0..frames {
            let t = (k * frame_ns) as f64;
            let (Some((l, _)), Some((_, r))) = (
                pixels_of_arm(&rig, &at(t)),
                pixels_of_arm(&rig, &at(t + skew_ns as f64)),
            ) else {
                continue;
            };
            let j = jitters[k as usize].map(|g| g * noise_px);
            let l = Pixel::new(l.u + j[0], l.v + j[1]);
            let r = Pixel::new(r.u + j[2], r.v + j[3]);
            let blobs = pair(k + 1, 1_000 * MS + k * frame_ns, l, r, skew_ns);
            for (stage, stats) in stages.iter_mut().zip(out.iter_mut()) {
                let e = stage.step(&blobs);
                if k == 0 {
                    continue;
                }
                assert!(e.is_valid(), "rate {rate_deg_s}: flags {:#x}", e.flags);
                stats.add((Point3::from(e.point_arm_mm) - at(t)).norm());
            }
        }
    }
    out
}

/// Prints the table (`cargo test -p momac-triangulate skew_compensation -- --nocapture`).
#[test]
fn skew_compensation_error_while_turning() {
    let skew_ns = 15 * MS as i64;
    eprintln!("3-D error at the left instant, 15 ms skew, σ = 0.2 px, targets 0.8–3 m:");
    eprintln!(
        "rate °/s | compensated mean / max mm | uncompensated mean / max mm | synchronised mean mm"
    );
    for (i, rate) in [20.0, 40.0, 60.0].into_iter().enumerate() {
        let seed = 0x5e_ed00 + i as u64;
        let [on, off] = turning_errors(rate, skew_ns, 0.2, seed);
        let [sync, _] = turning_errors(rate, 0, 0.2, seed);
        eprintln!(
            "{rate:8.0} | {:10.1} / {:6.1} | {:12.1} / {:6.1} | {:8.1}",
            on.mean_mm(),
            on.max_mm,
            off.mean_mm(),
            off.max_mm,
            sync.mean_mm()
        );
        assert!(on.n > 500 && on.n == off.n, "{} frames measured", on.n);
        assert!(
            on.mean_mm() < 0.25 * off.mean_mm(),
            "{rate} °/s: compensated {:.1} mm vs {:.1} mm",
            on.mean_mm(),
            off.mean_mm()
        );
        // Compensated, the error is close to the synchronised pair's.
        assert!(
            on.mean_mm() < 2.0 * sync.mean_mm() + 1.0,
            "{on:?} vs {sync:?}"
        );
    }
}

#[test]
fn a_skewed_frame_says_whether_it_was_compensated() {
    let rig = StereoRig::thesis();
    let mut s = stage_with(TriangulationConfig::default());
    let p = arm_point(1500.0, 0.0, 300.0);
    let (l, r) = pixels_of_arm(&rig, &p).unwrap();
    let skew = 15 * MS as i64;
    let first = s.step(&pair(1, 1_000 * MS, l, r, skew));
    assert!(first.is_valid() && first.has(flags::SKEW_UNCOMPENSATED));
    assert!(!first.has(flags::SKEW_COMPENSATED));
    let second = s.step(&pair(2, 1_033 * MS, l, r, skew));
    assert!(second.is_valid() && second.has(flags::SKEW_COMPENSATED));
    // A still target: nothing moved, the point is the same.
    assert_eq!(first.point_arm_mm, second.point_arm_mm);
    // Unskewed frames carry neither flag.
    let third = s.step(&pair(3, 1_066 * MS, l, r, 0));
    assert_eq!(
        third.flags & (flags::SKEW_COMPENSATED | flags::SKEW_UNCOMPENSATED),
        0
    );
}
