//! Time per point of the two triangulation methods (SPEC §4).
//!
//! The thesis (§7.2.3) says its planar-projection method takes fewer steps than the standard
//! midpoint solution of eq 7.6; this measures whether that makes it faster, both for the whole
//! per-frame job (undistort both centroids, triangulate, eq 7.22 to the arm frame) and for the
//! triangulation core alone on already-undistorted normalised coordinates, where the difference
//! is not drowned by the two Newton undistortions (measured alone too, for scale).
//!
//! Each iteration triangulates one point, cycling through a fixed set spread over both fields
//! of view at 0.3–3 m, so criterion's time per iteration is the time per point. Before timing,
//! both methods are checked to give the same points (and the true ones) on that set.
//!
//! Criterion measures; its medians are then read back and written as a table
//! (`momac_benches::results`, `triangulate.json`). In test mode (`cargo test --benches`,
//! `-- --test`) the cells hold a quick timing instead, meaningless but exercising the table
//! path.
//!
//! `cargo bench -p momac-benches --bench triangulate`

use std::hint::black_box;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result, bail, ensure};
use criterion::Criterion;
use momac_benches::criterion_estimates::{BenchId, CriterionRun, criterion_home};
use momac_benches::results::{self, Results, Table};
use momac_triangulate::Triangulator;
use momac_types::geometry::{Pixel, StereoRig};
use momac_types::msg::Triangulation;
use momac_types::thesis::VISION_PERIOD_NS;
use nalgebra::{Point3, Vector2};

/// Number of test points (a power of two, so the index wraps with a mask).
const POINTS: usize = 256;
/// Both methods must give the same point to within this, mm (and each the true point): the
/// rays of the test set meet exactly, so only rounding (and the Newton undistortion's
/// convergence) separates them.
const AGREEMENT_MM: f64 = 1e-6;
const WITH_UNDISTORTION: &str = "triangulate/with_undistortion";
const CORE: &str = "triangulate/core";
const UNDISTORT: &str = "triangulate/undistort_pair";
const NEWTON: &str = "newton";
const METHODS: [Triangulation; 2] = [Triangulation::Midpoint, Triangulation::PlanarProjection];
/// Criterion settings.
const SAMPLES: usize = 30;
const WARM_UP: Duration = Duration::from_millis(300);
const MEASUREMENT: Duration = Duration::from_secs(1);
const COLUMNS: [&str; 5] = [
    "method",
    "ns/point (with undistortion)",
    "ns/point (core only)",
    "core ratio to midpoint",
    "per-point time / thesis vision period (180 ms)",
];

/// A point seen by both cameras: its pixels, its undistorted normalised coordinates, and where
/// it really is.
struct Sample {
    left_px: Pixel,
    right_px: Pixel,
    left_n: Vector2<f64>,
    right_n: Vector2<f64>,
    truth_left_mm: Point3<f64>,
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
            truth_left_mm: p,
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

fn label(method: Triangulation) -> &'static str {
    match method {
        Triangulation::Midpoint => "midpoint (standard, eq 7.6)",
        Triangulation::PlanarProjection => "planar projection (thesis, eq 7.7–7.19)",
    }
}

/// How far apart the methods' points are on the test set, mm: the largest distance between
/// them, and the largest distance of either from the true point.
struct Agreement {
    between_mm: f64,
    to_truth_mm: f64,
}

/// Triangulates every sample with both methods, from pixels and from normalised coordinates;
/// fails unless all are valid and agree to within [`AGREEMENT_MM`].
fn check_agreement(rig: &StereoRig, set: &[Sample]) -> Result<Agreement> {
    let [mid, planar] = METHODS.map(|m| Triangulator::new(rig.clone(), m));
    let mut agreement = Agreement {
        between_mm: 0.0,
        to_truth_mm: 0.0,
    };
    for (i, s) in set.iter().enumerate() {
        let px = |t: &Triangulator| {
            t.triangulate_px(s.left_px, s.right_px)
                .map(|p| p.left_mm)
                .map_err(|e| anyhow::anyhow!("{e:?}"))
                .with_context(|| format!("point {i}: {} from pixels", name(t.method())))
        };
        let core = |t: &Triangulator| {
            t.triangulate_normalized(s.left_n, s.right_n)
                .map_err(|e| anyhow::anyhow!("{e:?}"))
                .with_context(|| format!("point {i}: {} core", name(t.method())))
        };
        let (a, b) = (px(&mid)?, px(&planar)?);
        let (ca, cb) = (core(&mid)?, core(&planar)?);
        for (x, y) in [(a, ca), (b, cb)] {
            ensure!(
                (x - y).norm() <= AGREEMENT_MM,
                "point {i}: from pixels {x:?} but from normalised coordinates {y:?}"
            );
        }
        agreement.between_mm = agreement.between_mm.max((a - b).norm());
        agreement.to_truth_mm = agreement
            .to_truth_mm
            .max((a - s.truth_left_mm).norm())
            .max((b - s.truth_left_mm).norm());
    }
    if !(agreement.between_mm <= AGREEMENT_MM && agreement.to_truth_mm <= AGREEMENT_MM) {
        bail!(
            "midpoint and planar projection disagree: {:.3e} mm apart, {:.3e} mm from the true \
             point (tolerance {AGREEMENT_MM:e} mm)",
            agreement.between_mm,
            agreement.to_truth_mm
        );
    }
    Ok(agreement)
}

/// Both methods over the same points; `per_point` is what one iteration measures (generic, so
/// it is inlined: an indirect call would cost as much as the triangulation core itself).
fn compare<R>(
    c: &mut Criterion,
    run: &mut CriterionRun,
    group_name: &'static str,
    rig: &StereoRig,
    set: &[Sample],
    per_point: impl Fn(&Triangulator, &Sample) -> R,
) {
    let mut group = c.benchmark_group(group_name);
    for method in METHODS {
        let t = Triangulator::new(rig.clone(), method);
        let mut i = 0;
        let mut routine = || {
            i = (i + 1) & (POINTS - 1);
            per_point(&t, black_box(&set[i]))
        };
        let mut ran = false;
        group.bench_function(name(method), |b| {
            ran = true;
            b.iter(&mut routine)
        });
        if ran {
            run.ran(&BenchId::new(group_name, name(method)), routine);
        }
    }
    group.finish();
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("triangulate bench: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    let test_mode = results::test_mode();
    let mut run = CriterionRun::start(criterion_home(), test_mode);
    let mut c = Criterion::default()
        .warm_up_time(WARM_UP)
        .measurement_time(MEASUREMENT)
        .sample_size(SAMPLES)
        .output_directory(run.home())
        .configure_from_args();
    let rig = StereoRig::thesis();
    let set = samples(&rig);
    let agreement = check_agreement(&rig, &set)?;

    compare(&mut c, &mut run, WITH_UNDISTORTION, &rig, &set, |t, s| {
        t.triangulate_px(black_box(s.left_px), black_box(s.right_px))
    });
    compare(&mut c, &mut run, CORE, &rig, &set, |t, s| {
        t.triangulate_normalized(black_box(s.left_n), black_box(s.right_n))
    });

    // For scale: what the two undistortions alone cost per point.
    let mut group = c.benchmark_group(UNDISTORT);
    let mut i = 0;
    let mut undistort = || {
        i = (i + 1) & (POINTS - 1);
        let s = &set[i];
        (
            rig.left.undistort(black_box(s.left_px)),
            rig.right.undistort(black_box(s.right_px)),
        )
    };
    let mut ran = false;
    group.bench_function(NEWTON, |b| {
        ran = true;
        b.iter(&mut undistort)
    });
    if ran {
        run.ran(&BenchId::new(UNDISTORT, NEWTON), undistort);
    }
    group.finish();
    c.final_summary();

    if !run.any_ran() {
        println!("triangulate bench: no benchmark ran (--list, or a filter): no table written");
        return Ok(());
    }
    let table = table(&run, &agreement, test_mode)?;
    results::write(&Results {
        benchmark: "triangulate".into(),
        test_mode,
        tables: vec![table],
    })
    .context("writing the results")?;
    Ok(())
}

fn table(run: &CriterionRun, agreement: &Agreement, test_mode: bool) -> Result<Table> {
    let median = |group: &str, function: &str| run.median_ns(&BenchId::new(group, function));
    let ns = |v: Option<f64>| v.map_or_else(|| "not run".to_owned(), |v| format!("{v:.1}"));
    let share = |v: Option<f64>| {
        v.map_or_else(
            || "not run".to_owned(),
            |v| results::share_of(v, VISION_PERIOD_NS),
        )
    };
    let midpoint_core_ns = median(CORE, name(Triangulation::Midpoint))?;
    let midpoint_full_ns = median(WITH_UNDISTORTION, name(Triangulation::Midpoint))?;
    let (mut core_ratio, mut full_ratio) = (None, None);
    let mut rows = Vec::new();
    for method in METHODS {
        let full_ns = median(WITH_UNDISTORTION, name(method))?;
        let core_ns = median(CORE, name(method))?;
        let ratio = core_ns.zip(midpoint_core_ns).map(|(c, m)| c / m);
        if method == Triangulation::PlanarProjection {
            core_ratio = ratio;
            full_ratio = full_ns.zip(midpoint_full_ns).map(|(f, m)| f / m);
        }
        rows.push(vec![
            label(method).to_owned(),
            ns(full_ns),
            ns(core_ns),
            ratio.map_or_else(|| "not run".to_owned(), |r| format!("{r:.2}×")),
            share(full_ns),
        ]);
    }
    let undistort_ns = median(UNDISTORT, NEWTON)?;
    rows.push(vec![
        "undistortion of both centroids (Newton), for scale".to_owned(),
        ns(undistort_ns),
        "–".to_owned(),
        "–".to_owned(),
        share(undistort_ns),
    ]);
    rows.push(results::thesis_row(
        "thesis: vision period 180 ms",
        COLUMNS.len(),
        "100 %",
    ));

    let core_verdict = match core_ratio {
        _ if test_mode => "not judged in a --test run".to_owned(),
        None => "not judged: a row did not run".to_owned(),
        Some(r) if r < 0.95 => format!(
            "measured: the planar core takes {r:.2}× the midpoint's time, which supports the claim"
        ),
        Some(r) if r > 1.05 => format!(
            "measured: the planar core takes {r:.2}× the midpoint's time, so fewer steps do not \
             make it faster here; the claim is not supported"
        ),
        Some(r) => format!(
            "measured: the planar core takes {r:.2}× the midpoint's time, within 5 %: no \
             measurable difference"
        ),
    };
    let verdict = match full_ratio {
        Some(f) if !test_mode => format!(
            "{core_verdict}; with undistortion it takes {f:.2}× the midpoint's: the two Newton \
             undistortions dominate the per-frame job"
        ),
        _ => core_verdict,
    };
    let mut notes = vec![
        format!(
            "criterion median of {SAMPLES} samples ({WARM_UP:?} warm-up, {MEASUREMENT:?} \
             measurement); one point per iteration, cycling through {POINTS} points spread over \
             both fields of view at 0.3–3 m (StereoRig::thesis)"
        ),
        "with undistortion: Triangulator::triangulate_px (Newton undistortion of both \
         centroids, the method, eq 7.22 to the arm frame): the per-frame job; core only: \
         triangulate_normalized on undistorted normalised coordinates"
            .into(),
        format!(
            "checked before timing, on all {POINTS} points: both methods valid, at most \
             {:.1e} mm apart and {:.1e} mm from the true point (tolerance {AGREEMENT_MM:e} mm)",
            agreement.between_mm, agreement.to_truth_mm
        ),
        format!(
            "the thesis (§7.2.3) says planar projection takes fewer steps than the standard \
             solution; {verdict}"
        ),
        "core ratio: core time / the midpoint core's; per-point time / 180 ms: the time with \
         undistortion as a share of the thesis's vision period"
            .into(),
    ];
    if test_mode {
        notes.push(
            "--test run: a quick timing of a few calls (median of 5 batches of about 2 ms, \
             often in a debug build) instead of criterion's measurement; the figures mean \
             nothing"
                .into(),
        );
    }
    Ok(Table {
        title: "triangulation: time per point, ns".into(),
        columns: COLUMNS.map(String::from).to_vec(),
        rows,
        notes,
    })
}
