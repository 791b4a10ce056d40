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

/// Draws a saturated disc of `radius_px` at `(u, v)` into a mono8 image `w` wide.
fn disc(image: &mut [u8], w: usize, u: f64, v: f64, radius_px: f64) {
    let h = image.len() / w;
    for y in 0..h {
        for x in 0..w {
            if (x as f64 + 0.5 - u).hypot(y as f64 + 0.5 - v) <= radius_px {
                image[y * w + x] = 255;
            }
        }
    }
}

/// A lamp that outshines the LED in both images is tracked until the pair is judged: the
/// stereo check replaces the implausible pair by the LED's, which is then tracked; a frame
/// with the lamp alone keeps the lamp (triangulation flags it); any placement, any order.
#[test]
fn the_stereo_check_takes_the_led_from_a_brighter_lamp() {
    use crate::StereoSegmenter;
    use momac_types::msg::StereoFrameHeader;

    let mut rng = Rng::new(0x57e7e0);
    let config = SegmentConfig::default();
    for _ in 0..50 {
        let header = StereoFrameHeader::mono8(1, 0, W, H);
        // The lamp high in the image (it measures above the ceiling), larger than the LED;
        // the LED low. "Plausible" stands for the rig's check: both centroids low.
        let lamp = (
            rng.range(40.0, 600.0),
            rng.range(20.0, 120.0),
            rng.range(6.0, 9.0),
        );
        let led = (
            rng.range(40.0, 600.0),
            rng.range(260.0, 440.0),
            rng.range(2.0, 5.0),
        );
        let disparity = rng.range(10.0, 40.0);
        let plausible =
            |l: &CameraBlob, r: &CameraBlob| l.centroid_v_px > 200.0 && r.centroid_v_px > 200.0;
        let frame = |with_led: bool| {
            let mut payload = vec![0u8; header.payload_len()];
            let (left, right) = header.split_mut(&mut payload).unwrap();
            for (img, shift) in [(left, 0.0), (right, disparity)] {
                disc(img, W as usize, lamp.0 - shift, lamp.1, lamp.2);
                if with_led {
                    disc(img, W as usize, led.0 - shift, led.1, led.2);
                }
            }
            payload
        };
        let mut seg = StereoSegmenter::for_header(&config, &header).unwrap();
        seg.set_selection(Selection::Scored);
        // The lamp alone: selected and tracked; nothing better to take.
        let alone = seg.step_checked(&header, &frame(false), plausible).unwrap();
        assert!(alone.both_seen() && alone.left.centroid_v_px < 200.0);
        assert_eq!(seg.pairs_replaced(), 0);
        // The LED comes into view: the plain step keeps the tracked lamp...
        let with_led = frame(true);
        let plain = seg.clone().step(&header, &with_led).unwrap();
        assert!(plain.left.centroid_v_px < 200.0, "{plain:?}");
        // ...the checked one takes the LED, and keeps it.
        for k in 0..3 {
            let pair = seg.step_checked(&header, &with_led, plausible).unwrap();
            assert!(
                (pair.left.centroid_u_px - led.0).abs() < 1.0
                    && (pair.right.centroid_u_px - (led.0 - disparity)).abs() < 1.0,
                "frame {k}: {pair:?} (LED at {led:?})"
            );
        }
        assert_eq!(
            seg.pairs_replaced(),
            1,
            "tracked after the first replacement"
        );
    }
}
