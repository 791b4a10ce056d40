//! Benchmarks of momac live in `benches/`. This library holds what the bench targets share:
//! the result tables each one writes for `BENCHMARKS.md` ([`results`]), and running the real
//! pipeline under `launch` ([`launch_run`]).
#![warn(missing_docs)]

pub mod criterion_estimates;
pub mod launch_run;
pub mod results;

/// Reads every byte of `buffer` once (their maximum, vectorised): the floor of any pass over
/// a frame, at the memory's read bandwidth.
pub fn max_of_bytes(buffer: &[u8]) -> u8 {
    buffer.iter().fold(0u8, |m, &p| m.max(p))
}
