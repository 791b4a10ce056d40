//! The tables a bench target writes: one JSON file per benchmark, which the generator of
//! `BENCHMARKS.md` collects. A table is what a reader compares: rows measured in
//! the same run, with a ratio column against a reference row or a physical limit.
//!
//! Where: `$MOMAC_BENCH_OUT/<benchmark>.json` when set, else `<target dir>/benchmarks/`.

use std::path::PathBuf;

use serde::Serialize;

/// Whether the bench target runs as a smoke test: `--test` (`cargo bench -- --test`), or
/// no `--bench` flag at all (`cargo test --benches`, which is how CI runs them). Criterion
/// decides the same way for its own benches.
pub fn test_mode() -> bool {
    let args: Vec<String> = std::env::args().collect();
    args.iter().any(|a| a == "--test") || !args.iter().any(|a| a == "--bench")
}

/// `value_ns` as a share of `period_ns`, for the thesis rows: "0.047 %".
pub fn share_of(value_ns: f64, period_ns: u64) -> String {
    let pct = 100.0 * value_ns / period_ns as f64;
    if pct >= 10.0 {
        format!("{pct:.0} %")
    } else if pct >= 0.01 {
        format!("{pct:.3} %")
    } else {
        format!("{pct:.2e} %")
    }
}

/// The row a table ends with: the thesis's figure in the first column's
/// label, dashes in every measured column, and `ratio` (what the table's ratio column says
/// for the thesis itself, usually "100 %") in the last.
pub fn thesis_row(label: &str, columns: usize, ratio: &str) -> Vec<String> {
    let mut row = vec![label.to_owned()];
    row.extend(std::iter::repeat_n(
        "–".to_owned(),
        columns.saturating_sub(2),
    ));
    if columns >= 2 {
        row.push(ratio.to_owned());
    }
    row
}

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

    #[test]
    fn thesis_rows_fill_every_column() {
        let r = thesis_row("thesis: vision 180 ms", 4, "100 %");
        assert_eq!(r, ["thesis: vision 180 ms", "–", "–", "100 %"]);
        assert_eq!(
            share_of(90e6, momac_types::thesis::VISION_PERIOD_NS),
            "50 %"
        );
        assert_eq!(
            share_of(180e3, momac_types::thesis::VISION_PERIOD_NS),
            "0.100 %"
        );
    }
}
