//! How fast the robot stops, judged on world truth: the operator's Stop must bring the wheels
//! to rest within 100 ms plus the Stop frame's time on the line, whoever sends it (a terminal,
//! a viewer of the live process).

use std::time::Duration;

use momac_protocol::{MAX_FRAME_BYTES, Packet, ToRobot, encode};
use momac_types::config::{RobotConfig, SerialConfig};
use momac_types::msg::WorldTruth;

/// A wheel turning slower than this is at rest (as the watchdog tests of serial_loop.rs).
pub const REST_RAD_S: f64 = 0.05;

/// The rim speed of a wheel turning at `rad_s`, mm/s (robot.toml's wheel radius).
pub fn rim_mm_s(rad_s: f64) -> f64 {
    rad_s * RobotConfig::default().drive().wheel_radius_mm
}

pub fn at_rest(w: &WorldTruth) -> bool {
    w.wheel_rad_s.iter().all(|v| v.abs() < REST_RAD_S)
}

/// How long the robot may take from the operator's request to wheels at rest: 100 ms, plus
/// the Stop frame's time on the line.
pub fn stop_bound() -> Duration {
    let mut buf = [0u8; MAX_FRAME_BYTES];
    let bytes = encode(
        &Packet {
            seq: 1,
            msg: ToRobot::Stop,
        },
        &mut buf,
    );
    Duration::from_millis(100) + SerialConfig::default().byte_time() * bytes as u32
}

/// How the wheels came to rest after the operator's request, in world truth.
#[derive(Debug)]
pub struct Braking {
    /// Rim speed at the request (the mean of both wheels), mm/s.
    pub speed_mm_s: f64,
    /// Both wheels below [`REST_RAD_S`] for the first time.
    pub first_below: Duration,
    /// Both wheels below it from then on (through `truths`, which must end at rest).
    pub at_rest: Duration,
    /// The fastest a wheel turned the other way meanwhile (the velocity PI's overshoot), mm/s.
    pub reverse_mm_s: f64,
}

pub fn braking(truths: &[WorldTruth], request_ns: u64) -> Braking {
    let after: Vec<&WorldTruth> = truths.iter().filter(|w| w.stamp_ns >= request_ns).collect();
    let first = after.first().expect("world truth after the request");
    let since = |w: &WorldTruth| Duration::from_nanos(w.stamp_ns - request_ns);
    let moving = after
        .iter()
        .rposition(|w| !at_rest(w))
        .expect("the wheels turned at the request");
    let rest = after.get(moving + 1).unwrap_or_else(|| {
        panic!(
            "the wheels never came to rest: {:?}",
            after.last().unwrap().wheel_rad_s
        )
    });
    let sign = first.wheel_rad_s[0].signum();
    Braking {
        speed_mm_s: platform_speed_mm_s(first),
        first_below: since(after.iter().find(|w| at_rest(w)).unwrap()),
        at_rest: since(rest),
        reverse_mm_s: after
            .iter()
            .flat_map(|w| w.wheel_rad_s)
            .map(|v| rim_mm_s(-sign * v))
            .fold(0.0, f64::max),
    }
}

/// Prints the braking and asserts the bound.
pub fn assert_stopped_in_time(truths: &[WorldTruth], request_ns: u64) -> Braking {
    let b = braking(truths, request_ns);
    let bound = stop_bound();
    println!(
        "operator Stop at {:.0} mm/s → wheels below {REST_RAD_S} rad/s after {:.1} ms, at rest for good after {:.1} ms (bound {:.1} ms); reverse overshoot {:.1} mm/s",
        b.speed_mm_s,
        b.first_below.as_secs_f64() * 1e3,
        b.at_rest.as_secs_f64() * 1e3,
        bound.as_secs_f64() * 1e3,
        b.reverse_mm_s,
    );
    assert!(
        b.at_rest <= bound,
        "at rest {:?} after the request; bound {bound:?}",
        b.at_rest
    );
    b
}

/// The platform's speed (the mean of both wheels' rims), mm/s.
pub fn platform_speed_mm_s(w: &WorldTruth) -> f64 {
    rim_mm_s(0.5 * (w.wheel_rad_s[0] + w.wheel_rad_s[1]))
}
