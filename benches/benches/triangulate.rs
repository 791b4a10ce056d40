//! Time per point of the two triangulation methods (SPEC §4).
//!
//! The thesis (§7.2.3) says its planar-projection method takes fewer steps than the standard
//! midpoint solution of eq 7.6; this measures whether that makes it faster, both for the whole
//! per-frame job (undistort both centroids, triangulate, eq 7.22 to the arm frame) and for the
//! triangulation core alone on already-undistorted normalised coordinates, where the difference
//! is not drowned by the two Newton undistortions.
//!
//! Each iteration triangulates one point, cycling through a fixed set spread over both fields
//! of view at 0.3–3 m, so criterion's time per iteration is the time per point.
//!
//! `cargo bench -p momac-benches --bench triangulate -- --quick`

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use momac_triangulate::Triangulator;
use momac_types::geometry::{Pixel, StereoRig};
use momac_types::msg::Triangulation;
use nalgebra::{Point3, Vector2};

/// Number of test points (a power of two, so the index wraps with a mask).
const POINTS: usize = 256;

/// A point seen by both cameras: its pixels and its undistorted normalised coordinates.
struct Sample {
    left_px: Pixel,
    right_px: Pixel,
    left_n: Vector2<f64>,
    right_n: Vector2<f64>,
}

/// `POINTS` samples on a deterministic spiral through both views at 0.3–3 m.
fn samples(rig: &StereoRig) -> Vec<Sample> {
    let mut out = Vec::with_capacity(POINTS);
    let mut k = 0u32;
    while out.len() < POINTS {
        k += 1;
        let f = k as f64;
        let z = 300.0 + (f * 0.618_034).fract() * 2700.0;
        let u = 20.0 + (f * 0.414_214).fract() * 600.0;
        let v = 20.0 + (f * 0.732_051).fract() * 440.0;
        let Some(n) = rig.left.undistort(Pixel::new(u, v)) else {
            continue;
        };
        let p = Point3::new(n.x * z, n.y * z, z);
        let q = rig.to_right(&p);
        let Some(right_px) = rig.right.project(&q).filter(|px| rig.right.contains(*px)) else {
            continue;
        };
        let Some(right_n) = rig.right.undistort(right_px) else {
            continue;
        };
        out.push(Sample {
            left_px: Pixel::new(u, v),
            right_px,
            left_n: n,
            right_n,
        });
    }
    out
}

fn name(method: Triangulation) -> &'static str {
    match method {
        Triangulation::Midpoint => "midpoint",
        Triangulation::PlanarProjection => "planar_projection",
    }
}

/// Both methods over the same points; `per_point` is what one iteration measures (generic, so
/// it is inlined: an indirect call would cost as much as the triangulation core itself).
fn compare<R>(
    c: &mut Criterion,
    group: &str,
    rig: &StereoRig,
    set: &[Sample],
    per_point: impl Fn(&Triangulator, &Sample) -> R,
) {
    let mut group = c.benchmark_group(group);
    for method in [Triangulation::Midpoint, Triangulation::PlanarProjection] {
        let t = Triangulator::new(rig.clone(), method);
        group.bench_function(name(method), |b| {
            let mut i = 0;
            b.iter(|| {
                i = (i + 1) & (POINTS - 1);
                per_point(&t, black_box(&set[i]))
            })
        });
    }
    group.finish();
}

fn bench_triangulation(c: &mut Criterion) {
    let rig = StereoRig::thesis();
    let set = samples(&rig);

    compare(c, "triangulate/with_undistortion", &rig, &set, |t, s| {
        t.triangulate_px(black_box(s.left_px), black_box(s.right_px))
    });
    compare(c, "triangulate/core", &rig, &set, |t, s| {
        t.triangulate_normalized(black_box(s.left_n), black_box(s.right_n))
    });

    // For scale: what the two undistortions alone cost per point.
    let mut group = c.benchmark_group("triangulate/undistort_pair");
    group.bench_function("newton", |b| {
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) & (POINTS - 1);
            let s = &set[i];
            (
                rig.left.undistort(black_box(s.left_px)),
                rig.right.undistort(black_box(s.right_px)),
            )
        })
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
        .sample_size(30);
    targets = bench_triangulation
}
criterion_main!(benches);
