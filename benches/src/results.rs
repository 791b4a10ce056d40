//! The tables a bench target writes: one JSON file per benchmark, which the generator of
//! `BENCHMARKS.md` (issue #8) collects. A table is what a reader compares: rows measured in
//! the same run, with a ratio column against a reference row or a physical limit.
//!
//! Where: `$MOMAC_BENCH_OUT/<benchmark>.json` when set, else `<target dir>/benchmarks/`.

use std::path::PathBuf;

use serde::Serialize;

/// One table of a benchmark.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Table {
    /// What is measured, with its unit ("frame transport, 1 MB: latency, µs").
    pub title: String,
    /// Column headers; the first names the row.
    pub columns: Vec<String>,
    /// The rows, already formatted (numbers with their precision, "not built", …).
    pub rows: Vec<Vec<String>>,
    /// How it was measured and what the ratio is against: printed under the table.
    pub notes: Vec<String>,
}

/// What one bench target measured.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Results {
    /// The benchmark's name (the bench target: `transport`, `control_jitter`, …).
    pub benchmark: String,
    /// Whether this was a `--test` run (a few iterations: the figures mean nothing).
    pub test_mode: bool,
    /// Its tables, in order.
    pub tables: Vec<Table>,
}

/// The folder results go to.
pub fn out_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("MOMAC_BENCH_OUT") {
        return PathBuf::from(d);
    }
    // target/<profile>/deps/<bench> → target/benchmarks
    std::env::current_exe()
        .ok()
        .and_then(|e| Some(e.parent()?.parent()?.parent()?.join("benchmarks")))
        .unwrap_or_else(|| PathBuf::from("target/benchmarks"))
}

/// Writes `results` as `<out_dir>/<benchmark>.json` and prints each table; returns the path.
pub fn write(results: &Results) -> std::io::Result<PathBuf> {
    for t in &results.tables {
        println!("\n{}", t.title);
        println!("  {}", t.columns.join(" | "));
        for r in &t.rows {
            println!("  {}", r.join(" | "));
        }
        for n in &t.notes {
            println!("  ({n})");
        }
    }
    let dir = out_dir();
    std::fs::create_dir_all(&dir)?;
    let path = dir.join(format!("{}.json", results.benchmark));
    std::fs::write(
        &path,
        serde_json::to_vec_pretty(results).expect("tables serialize"),
    )?;
    println!("\nresults: {}", path.display());
    Ok(path)
}

/// Percentile `q` (0–1) of sorted `ns`, nearest rank.
pub fn percentile(sorted_ns: &[u64], q: f64) -> u64 {
    if sorted_ns.is_empty() {
        return 0;
    }
    let rank = ((q * sorted_ns.len() as f64).ceil() as usize).clamp(1, sorted_ns.len());
    sorted_ns[rank - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<u64> = (1..=100).collect();
        assert_eq!(percentile(&v, 0.5), 50);
        assert_eq!(percentile(&v, 0.99), 99);
        assert_eq!(percentile(&v, 1.0), 100);
        assert_eq!(percentile(&[], 0.5), 0);
    }
}
