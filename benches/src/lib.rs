//! Benchmarks of momac live in `benches/`. This library holds what the bench targets share:
//! the result tables each one writes for `BENCHMARKS.md` ([`results`]), and running the real
//! pipeline under `launch` ([`launch_run`]).
#![warn(missing_docs)]

pub mod criterion_estimates;
pub mod launch_run;
pub mod results;
