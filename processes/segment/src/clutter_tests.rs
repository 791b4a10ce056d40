//! The default selection against clutter: randomised synthetic rooms ([`crate::synthetic`]),
//! the LED among a window, lamps, glints and an illumination gradient.

use momac_types::config::SegmentConfig;
use momac_types::msg::CameraBlob;

use crate::synthetic::{self, Rng, Scene};
use crate::{Segmenter, Selection};

const W: u32 = 640;
const H: u32 = 480;

fn segmenter(selection: Selection) -> Segmenter {
    let mut s = Segmenter::new(&SegmentConfig::default(), W, H, W).unwrap();
    s.set_selection(selection);
    s
}

/// Whether `blob` is the scene's LED: seen, centroid within a pixel (or a quarter radius).
fn on_led(blob: &CameraBlob, scene: &Scene) -> bool {
    let tolerance = (0.25 * scene.led_radius_px).max(1.0);
    blob.is_seen()
        && (blob.centroid_u_px - scene.led_u_px).hypot(blob.centroid_v_px - scene.led_v_px)
            <= tolerance
}

#[test]
fn the_default_selection_picks_the_led_in_clutter() {
    let (mut scored_misses, mut global_misses, mut largest_misses) = (Vec::new(), 0, 0);
    let mut seen = synthetic::Clutter::default();
    // Seeds the scoring was not tuned on.
    let scenes = 200u64;
    let mut radii = Rng::new(0xc1_077e);
    for seed in 10_000..10_000 + scenes {
        let scene = synthetic::cluttered(seed, W, H, radii.range(2.5, 10.0));
        let c = scene.clutter;
        seen.window |= c.window;
        seen.panes |= c.panes;
        seen.bright_gradient |= c.bright_gradient;
        seen.lamps += c.lamps;
        seen.highlights += c.highlights;
        // A fresh segmenter: acquisition, nothing tracked yet.
        let blob = segmenter(Selection::Scored).step(&scene.image).unwrap();
        if !on_led(&blob, &scene) {
            scored_misses.push((
                seed,
                scene.led_radius_px,
                c,
                blob.centroid_u_px,
                blob.centroid_v_px,
            ));
        }
        global_misses += usize::from(!on_led(
            &segmenter(Selection::Global).step(&scene.image).unwrap(),
            &scene,
        ));
        largest_misses += usize::from(!on_led(
            &segmenter(Selection::Largest).step(&scene.image).unwrap(),
            &scene,
        ));
    }
    eprintln!(
        "{scenes} cluttered scenes: scored missed {}, largest {largest_misses}, global {global_misses}",
        scored_misses.len()
    );
    for m in &scored_misses {
        eprintln!("  missed: {m:?}");
    }
    // The generator draws every kind of clutter, and the thesis's selection falls for it.
    assert!(
        seen.window
            && seen.panes
            && seen.bright_gradient
            && seen.lamps > 40
            && seen.highlights > 200
    );
    assert!(
        global_misses > scenes as usize / 2,
        "global missed only {global_misses}"
    );
    assert!(
        largest_misses > scenes as usize / 4,
        "largest missed only {largest_misses}"
    );
    assert!(
        scored_misses.len() <= scenes as usize / 100,
        "scored missed {} of {scenes}",
        scored_misses.len()
    );
}

#[test]
fn once_acquired_the_led_is_followed_past_a_brighter_lamp() {
    // The LED drifts across a frame sequence towards a round saturated lamp that images larger
    // than it: acquisition picks the LED (the lamp is not in view yet), the track keeps it.
    let mut s = segmenter(Selection::Scored);
    for k in 0..40u32 {
        let mut image = vec![20u8; (W * H) as usize];
        let led_u = 200.0 + 4.0 * f64::from(k);
        let disc = |image: &mut [u8], cu: f64, cv: f64, r: f64| {
            for v in 0..H {
                for u in 0..W {
                    if (f64::from(u) - cu).hypot(f64::from(v) - cv) <= r {
                        image[(v * W + u) as usize] = 255;
                    }
                }
            }
        };
        disc(&mut image, led_u, 240.0, 5.0);
        if k >= 5 {
            disc(&mut image, 420.0, 200.0, 12.0);
        }
        let blob = s.step(&image).unwrap();
        assert!(
            (blob.centroid_u_px - led_u).abs() < 0.5 && (blob.centroid_v_px - 240.0).abs() < 0.5,
            "frame {k}: {blob:?}"
        );
    }
}

#[test]
fn scored_segmentation_allocates_nothing_per_frame() {
    let scene = synthetic::cluttered(7, W, H, 6.0);
    let mut s = segmenter(Selection::Scored);
    s.step(&scene.image).unwrap();
    let before = crate::tests::counting_alloc::allocations();
    for _ in 0..20 {
        std::hint::black_box(s.step(&scene.image).unwrap());
    }
    assert_eq!(crate::tests::counting_alloc::allocations() - before, 0);
}
