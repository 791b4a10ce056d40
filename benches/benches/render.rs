//! Time to render one simulated stereo pair (640 × 480, the thesis rig) through each shipped
//! camera profile of `config/sim.toml`: the renderer bounds the fastest runs, so a pair must
//! stay well inside a frame period (the budget: 2 ms with `harsh`).
//!
//! The scene is a closed-loop moment at its costliest: the robot turning at 0.5 rad/s, the LED
//! (10 mm) 1.2 m ahead and three distractors, with the profile's clutter (window, lamps) where
//! the profile puts it; for the profiles that blur, every sub-exposure is rendered. Each
//! iteration renders the next frame number (the background noise moves).
//!
//! `cargo bench -p momac-benches --bench render`

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use momac_capture::sim_source::{SimOptions, SimRenderer, SimSource};
use momac_types::config::{Source, parse_camera_profiles};
use momac_types::geometry::{ArmMount, StereoRig};
use momac_types::msg::WorldTruth;

const W: usize = 640;
const H: usize = 480;
const MS: u64 = 1_000_000;

fn truth(stamp_ns: u64, heading_rad: f64) -> WorldTruth {
    let mut t = WorldTruth {
        stamp_ns,
        robot_pose: [0.0, 0.0, heading_rad],
        target_world_mm: [1200.0, 60.0, 150.0],
        target_radius_mm: 10.0,
        distractor_count: 3,
        ..WorldTruth::default()
    };
    t.distractors_mm[0] = [1500.0, 400.0, 300.0, 8.0];
    t.distractors_mm[1] = [1800.0, -500.0, 200.0, 12.0];
    t.distractors_mm[2] = [2500.0, 200.0, 600.0, 15.0];
    t
}

fn render(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml");
    let text = std::fs::read_to_string(&path).expect("config/sim.toml");
    let profiles =
        parse_camera_profiles(&Source::from_text(&path, text)).unwrap_or_else(|e| panic!("{e}"));
    let ideal = SimRenderer::new(&StereoRig::thesis(), &SimOptions::default()).unwrap();
    let mut group = c.benchmark_group("sim_render/stereo_pair_640x480");
    group
        .sample_size(40)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    for name in ["ideal", "lab", "harsh"] {
        let profile = profiles.get(name).expect("a shipped profile");
        let mut sim = SimSource::from_renderer(
            ideal.reprofiled(profile),
            ArmMount::THESIS_ASSUMED,
            Duration::from_millis(33),
        )
        .unwrap();
        let t0 = 10_000 * MS;
        sim.observe(&truth(t0, 0.0));
        sim.observe(&truth(t0 + 5 * MS, 0.0025));
        let mut payload = vec![0u8; 2 * W * H];
        let mut frame = 0u64;
        group.bench_function(BenchmarkId::from_parameter(name), |b| {
            b.iter(|| {
                frame += 1;
                let (left, right) = payload.split_at_mut(W * H);
                black_box(sim.render_at(frame, t0 + 5 * MS, left, right).unwrap());
            })
        });
    }
    group.finish();
}

criterion_group!(benches, render);
criterion_main!(benches);
