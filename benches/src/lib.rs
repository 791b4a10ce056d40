//! Benchmarks of momac live in `benches/`.
