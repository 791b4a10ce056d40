//! The decoder takes a megabyte of hostile bytes without panicking and without allocating.
//!
//! A counting global allocator (per thread, so tests running in parallel do not disturb each
//! other) counts every allocation made while the decoders run; the streams are built before.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Instant;

use momac_protocol::{
    Command, DELIMITER, Decoder, FromRobot, Law, MAX_FRAME_BYTES, Message, Packet, Telemetry,
    ToRobot, encode,
};

struct Counting;

thread_local! {
    // `const` and no destructor: reading it inside the allocator cannot allocate.
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        // SAFETY: the caller's contract for `alloc` is passed through.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract for `dealloc` is passed through.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        // SAFETY: the caller's contract for `realloc` is passed through.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

const MIB: usize = 1 << 20;

/// xorshift64*: a deterministic stream, the same on every run.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
}

/// Uniform random bytes: zeros are rare (1/256), so most frames are overlong.
fn uniform(rng: &mut Rng) -> Vec<u8> {
    (0..MIB).map(|_| rng.next() as u8).collect()
}

/// One zero in 16: short frames that reach the CRC check.
fn zero_rich(rng: &mut Rng) -> Vec<u8> {
    (0..MIB)
        .map(|_| {
            let x = rng.next();
            if x.is_multiple_of(16) {
                0
            } else {
                (x >> 8) as u8
            }
        })
        .collect()
}

/// Valid frames of both directions, one byte in 500 corrupted: mostly good frames.
fn corrupted_frames(rng: &mut Rng) -> Vec<u8> {
    let mut out = Vec::with_capacity(MIB + MAX_FRAME_BYTES);
    let mut buf = [0u8; MAX_FRAME_BYTES];
    let mut seq = 0u16;
    while out.len() < MIB {
        seq = seq.wrapping_add(1);
        let x = rng.next();
        let n = if x & 1 == 0 {
            let msg = ToRobot::Command(Command {
                wheel_ref_counts: [(x >> 8) as i16, (x >> 24) as i16],
                joint_ref_counts: [(x >> 40) as u16 & 1023, 512],
                servo_pulse_us: [1500, 1000 + (x >> 50) as u16 % 1000, 2000],
                flags: (x >> 60) as u8,
            });
            encode(&Packet { seq, msg }, &mut buf)
        } else {
            let msg = FromRobot::Telemetry(Telemetry {
                firmware_time_us: x as u32,
                last_acked_seq: seq,
                laws: Telemetry::pack_laws(Law::Pi, Law::PBias),
                ..Telemetry::default()
            });
            encode(&Packet { seq, msg }, &mut buf)
        };
        out.extend_from_slice(&buf[..n]);
    }
    for b in out.iter_mut() {
        if rng.next().is_multiple_of(500) {
            *b = rng.next() as u8;
        }
    }
    out
}

/// Feeds `stream` to a decoder of `M`, counting results without storing them; returns
/// (results, ok packets, allocations made, seconds).
fn run<M: Message>(stream: &[u8]) -> (u64, u64, u64, f64, Decoder<M>) {
    let mut decoder = Decoder::<M>::new();
    let (mut results, mut ok) = (0u64, 0u64);
    let before = allocations();
    let start = Instant::now();
    decoder.feed(stream, |r| {
        results += 1;
        ok += u64::from(r.is_ok());
    });
    let secs = start.elapsed().as_secs_f64();
    (results, ok, allocations() - before, secs, decoder)
}

fn check(name: &str, stream: &[u8]) -> [u64; 2] {
    // Results expected: the non-empty segments that a delimiter ends.
    let mut segs: Vec<&[u8]> = stream.split(|&b| b == DELIMITER).collect();
    segs.pop();
    let frames = segs.iter().filter(|s| !s.is_empty()).count() as u64;

    let (results, ok_to, allocs, secs, d) = run::<ToRobot>(stream);
    assert_eq!(allocs, 0, "{name}: ToRobot decoder allocated");
    assert_eq!(results, frames, "{name}: one result per frame");
    assert_eq!(d.counts().frames_ok + d.counts().bad_frames(), frames);
    eprintln!(
        "{name}: ToRobot decoder {:.1} MB/s, {frames} frames, {ok_to} ok, {:?}",
        stream.len() as f64 / secs / 1e6,
        d.counts()
    );

    let (results, ok_from, allocs, _, d) = run::<FromRobot>(stream);
    assert_eq!(allocs, 0, "{name}: FromRobot decoder allocated");
    assert_eq!(results, frames, "{name}: one result per frame");
    assert_eq!(d.counts().frames_ok + d.counts().bad_frames(), frames);
    [ok_to, ok_from]
}

#[test]
fn the_allocation_counter_counts() {
    // The harness itself: an allocation on this thread is seen.
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 100]);
    assert!(allocations() > before);
    drop(v);
}

#[test]
fn one_mebibyte_of_uniform_noise() {
    let stream = uniform(&mut Rng(0x9E37_79B9_7F4A_7C15));
    check("uniform", &stream);
}

#[test]
fn one_mebibyte_of_zero_rich_noise() {
    let stream = zero_rich(&mut Rng(0xD1B5_4A32_D192_ED03));
    check("zero-rich", &stream);
}

#[test]
fn one_mebibyte_of_corrupted_frames() {
    let stream = corrupted_frames(&mut Rng(0x94D0_49BB_1331_11EB));
    let [ok_to, ok_from] = check("corrupted frames", &stream);
    // ≈ 27 000 frames of 22 and 53 bytes, 1 byte in 500 hit: most survive.
    let total = (ok_to + ok_from) as f64;
    assert!(total > 20_000.0, "only {total} frames decoded");
    assert!(ok_to > 8_000 && ok_from > 8_000, "{ok_to} / {ok_from}");
}
