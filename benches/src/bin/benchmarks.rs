//! `benchmarks`: runs momac's benchmarks and writes `BENCHMARKS.md` from what they measured
//! (generated, never typed).
//!
//! `cargo run --release -p momac-benches --bin benchmarks [-- --quick] [--only NAME,…] [--out FILE]`
//! (`-- --help` says what each does; `--only` repeats, or takes a comma-separated list)
//!
//! The segmentation benchmark is built with `--features opencv` when OpenCV 4 and libclang
//! are installed (scripts/install-opencv.sh); without them its OpenCV row says "not built".
//!
//! Each bench target of `momac-benches` that writes result tables (`momac_benches::results`)
//! is run with `cargo bench`, its JSON collected from a fresh folder, and the page written:
//! the machine first (CPU, cores, memory, kernel: what the figures are figures of), then one
//! section per benchmark with its tables. `--quick` runs each in its `--test` mode (a smoke
//! run: the page says so on every table; the `peers` bench then measures momac's rows only and
//! builds no peer).
//!
//! Each section's results are also kept in `docs/benchmarks/results/<name>.json` beside the
//! page (not by `--quick` or `--out`): `--only NAME` runs those benchmarks and takes every
//! other section from its kept results, so rerunning one section leaves the others on the page
//! as they were measured, and the run notes say which sections ran when.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;

/// A bench target of `momac-benches` and the result files it writes (name, page section),
/// in run order.
struct Bench {
    target: &'static str,
    results: &'static [(&'static str, &'static str)],
    /// Built with `--features opencv` when OpenCV can be built here.
    opencv: bool,
}

const BENCHES: &[Bench] = &[
    Bench {
        target: "segment",
        results: &[(
            "segment",
            "1. Segmentation: threshold + moments, momac vs OpenCV vs naive",
        )],
        opencv: true,
    },
    Bench {
        target: "transport",
        results: &[("transport", "2. Frame transport between two processes")],
        opencv: false,
    },
    Bench {
        target: "pipeline",
        results: &[
            ("pipeline", "3. The pipeline end to end"),
            ("recorder", "5. Recorder"),
        ],
        opencv: false,
    },
    Bench {
        target: "control_jitter",
        results: &[("control_jitter", "4. Control loop at 1 kHz: period jitter")],
        opencv: false,
    },
    Bench {
        target: "recorder_codecs",
        results: &[("recorder_codecs", "5b. Recorder compression")],
        opencv: false,
    },
    Bench {
        target: "triangulate",
        results: &[(
            "triangulate",
            "6. Triangulation: standard vs planar projection",
        )],
        opencv: false,
    },
    Bench {
        target: "peers",
        results: &[(
            "peers",
            "8. momac beside dora-rs and copper-rs: the same pipeline on each",
        )],
        opencv: false,
    },
    Bench {
        target: "scaling",
        results: &[(
            "scaling",
            "7. How cost grows with the work: image size × frame rate",
        )],
        opencv: false,
    },
];

/// Where each section's results are kept, under the workspace (beside the plots).
const RESULTS_DIR: &str = "docs/benchmarks/results";

/// Keeps `value`, the results `name` gave, in `store`.
fn keep(store: &Path, name: &str, value: &serde_json::Value) -> Result<()> {
    std::fs::create_dir_all(store).with_context(|| format!("creating {}", store.display()))?;
    let path = store.join(format!("{name}.json"));
    let text = serde_json::to_string_pretty(value).expect("JSON values serialize");
    std::fs::write(&path, text + "\n").with_context(|| format!("writing {}", path.display()))
}

/// The results `name` gave when last kept, if they were.
fn kept(store: &Path, name: &str) -> Result<Option<serde_json::Value>> {
    let path = store.join(format!("{name}.json"));
    match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .with_context(|| format!("{}: not valid JSON", path.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// The sections in page order (they run in [`BENCHES`] order).
const PAGE_ORDER: &[&str] = &[
    "segment",
    "transport",
    "pipeline",
    "control_jitter",
    "recorder",
    "recorder_codecs",
    "triangulate",
    "scaling",
    "peers",
];

/// Whether the `opencv` feature can be built here: OpenCV 4 found by pkg-config and a
/// libclang for the binding generator (scripts/install-opencv.sh installs both). `None` when
/// it can, else why not.
fn opencv_missing() -> Option<String> {
    let pkg = Command::new("pkg-config")
        .args(["--exists", "opencv4"])
        .status();
    if !pkg.is_ok_and(|s| s.success()) {
        return Some("OpenCV 4 not found by pkg-config".into());
    }
    let ldconfig = Command::new("ldconfig").arg("-p").output();
    let has_clang = ldconfig
        .map(|o| String::from_utf8_lossy(&o.stdout).contains("libclang"))
        .unwrap_or(false);
    if !has_clang {
        return Some("no libclang for the opencv crate's binding generator".into());
    }
    None
}

/// What the page says about the machine, read from the OS.
fn machine() -> Vec<(String, String)> {
    let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
    let cpuinfo = read("/proc/cpuinfo");
    let model = cpuinfo
        .lines()
        .find_map(|l| l.strip_prefix("model name"))
        .and_then(|l| l.split_once(':'))
        .map_or("unknown".to_owned(), |(_, m)| m.trim().to_owned());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let mem_kib: u64 = read("/proc/meminfo")
        .lines()
        .find_map(|l| l.strip_prefix("MemTotal:"))
        .and_then(|l| l.split_whitespace().next()?.parse().ok())
        .unwrap_or(0);
    let kernel = read("/proc/sys/kernel/osrelease").trim().to_owned();
    let rustc = Command::new("rustc")
        .arg("--version")
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_default();
    vec![
        ("CPU".into(), model),
        ("cores available".into(), cores.to_string()),
        (
            "memory".into(),
            format!("{:.1} GiB", mem_kib as f64 / 1024.0 / 1024.0),
        ),
        ("kernel".into(), kernel),
        ("compiler".into(), rustc),
    ]
}

fn run_bench(workspace: &Path, name: &str, out: &Path, quick: bool, opencv: bool) -> Result<()> {
    let mut cmd = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    cmd.current_dir(workspace)
        .args(["bench", "-p", "momac-benches", "--bench", name])
        .env("MOMAC_BENCH_OUT", out);
    if opencv {
        cmd.args(["--features", "opencv"]);
    }
    if quick {
        cmd.args(["--", "--test"]);
    }
    let status = cmd
        .status()
        .with_context(|| format!("running cargo bench {name}"))?;
    if !status.success() {
        bail!("cargo bench --bench {name} failed: {status}");
    }
    Ok(())
}

/// A cell as Markdown: a `|` inside it would end the cell.
fn cell(text: &str) -> String {
    text.replace('|', "\\|")
}

/// The page: machine, run notes, then each benchmark's tables. A row whose cell count differs
/// from its table's columns is an error naming the benchmark, table and row (it would render
/// as a broken table).
fn markdown(results: &[(String, serde_json::Value)], run_notes: &[String]) -> Result<String> {
    let mut md = String::from(
        "# momac benchmarks\n\n\
         Generated by `cargo run --release -p momac-benches --bin benchmarks`; do not edit by \
         hand. Every comparison is a ratio of figures measured in the same run.\n\n## Machine\n\n\
         | | |\n|---|---|\n",
    );
    for (k, v) in machine() {
        md += &format!("| {k} | {} |\n", cell(&v));
    }
    md += "\n";
    for n in run_notes {
        md += &format!("- {n}\n");
    }
    let strings = |v: &serde_json::Value| -> Vec<String> {
        v.as_array()
            .into_iter()
            .flatten()
            .map(|c| cell(c.as_str().unwrap_or("")))
            .collect()
    };
    for (title, r) in results {
        md += &format!("\n## {title}\n");
        if let Some(plot) = r["plot"].as_str() {
            md += &format!("\n![{title}]({plot})\n");
        }
        let test_mode = r["test_mode"].as_bool().unwrap_or(false);
        for t in r["tables"].as_array().into_iter().flatten() {
            let table = t["title"].as_str().unwrap_or("");
            md += &format!("\n### {table}\n\n");
            let cols = strings(&t["columns"]);
            md += &format!("| {} |\n|{}\n", cols.join(" | "), "---|".repeat(cols.len()));
            for (k, row) in t["rows"].as_array().into_iter().flatten().enumerate() {
                let cells = strings(row);
                if cells.len() != cols.len() {
                    bail!(
                        "{title}: table {table:?}, row {}: {} cells for {} columns",
                        k + 1,
                        cells.len(),
                        cols.len()
                    );
                }
                md += &format!("| {} |\n", cells.join(" | "));
            }
            for n in t["notes"].as_array().into_iter().flatten() {
                md += &format!("\n{}\n", n.as_str().unwrap_or(""));
            }
            if test_mode {
                md += "\n*Smoke run (`--quick`): a few iterations, not a measurement.*\n";
            }
        }
    }
    Ok(md)
}

/// Runs momac's benchmarks and writes BENCHMARKS.md from what they measured.
#[derive(Parser, Debug)]
#[command(
    name = "benchmarks",
    about = "Runs momac's benchmarks and writes BENCHMARKS.md from what they measured"
)]
struct Args {
    /// Each benchmark in its `--test` mode: a smoke run, whose page says the figures mean
    /// nothing (and no kept results are written).
    #[arg(long)]
    quick: bool,
    /// Run only these benchmarks (repeat, or separate with commas); every other section of
    /// the page is taken from its kept results (docs/benchmarks/results/).
    #[arg(long, value_name = "NAME", value_delimiter = ',')]
    only: Vec<String>,
    /// Write the page here instead of BENCHMARKS.md (and keep no results).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

fn main() -> Result<()> {
    let started = Instant::now();
    let args = Args::parse();
    let quick = args.quick;
    let only: Option<Vec<String>> = (!args.only.is_empty()).then(|| args.only.clone());
    if let Some(o) = &only
        && let Some(bad) = o
            .iter()
            .find(|n| !BENCHES.iter().any(|b| b.target == n.as_str()))
    {
        bail!(
            "--only {bad}: no such benchmark (there are: {})",
            BENCHES
                .iter()
                .map(|b| b.target)
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out_file = args
        .out
        .clone()
        .unwrap_or_else(|| workspace.join("BENCHMARKS.md"));
    let dir = std::env::temp_dir().join(format!("momac-benchmarks-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let opencv_missing = opencv_missing();
    let mut run_notes = Vec::new();
    let mut results = BTreeMap::new();
    // The kept results: only for the page itself, from full measurements.
    let store = (args.out.is_none() && !quick).then(|| workspace.join(RESULTS_DIR));
    for bench in BENCHES {
        if only
            .as_ref()
            .is_some_and(|o| !o.iter().any(|x| x == bench.target))
        {
            continue;
        }
        let opencv = bench.opencv && opencv_missing.is_none();
        eprintln!(
            "benchmarks: running {}{}{}",
            bench.target,
            if opencv { " (with OpenCV)" } else { "" },
            if quick { " (quick)" } else { "" }
        );
        let t = Instant::now();
        run_bench(&workspace, bench.target, &dir, quick, opencv)?;
        let run_note = format!(
            "`{}`: {:.0} s (build and run){}",
            bench.target,
            t.elapsed().as_secs_f64(),
            match (&opencv_missing, bench.opencv) {
                (Some(why), true) =>
                    format!("; OpenCV row not built: {why} (scripts/install-opencv.sh installs it)"),
                (None, true) => "; with OpenCV (feature `opencv`)".to_owned(),
                _ => String::new(),
            }
        );
        run_notes.push(run_note.clone());
        for (name, title) in bench.results {
            let path = dir.join(format!("{name}.json"));
            let text = std::fs::read_to_string(&path).with_context(|| {
                format!("{} wrote no results ({})", bench.target, path.display())
            })?;
            let mut value: serde_json::Value = serde_json::from_str(&text)
                .with_context(|| format!("{}: not valid JSON", path.display()))?;
            // A bench's plot (`<name>.svg` beside its tables) goes to docs/benchmarks/, and
            // the page shows it above the tables.
            let svg = dir.join(format!("{name}.svg"));
            if svg.is_file() {
                let rel = format!("docs/benchmarks/{name}.svg");
                let dest = out_file.parent().unwrap_or(Path::new(".")).join(&rel);
                if let Some(parent) = dest.parent() {
                    std::fs::create_dir_all(parent)
                        .with_context(|| format!("creating {}", parent.display()))?;
                }
                std::fs::copy(&svg, &dest)
                    .with_context(|| format!("copying {} to {}", svg.display(), dest.display()))?;
                value["plot"] = serde_json::Value::String(rel);
            }
            if let Some(store) = &store {
                value["run_note"] = serde_json::Value::String(run_note.clone());
                keep(store, name, &value)?;
            }
            results.insert(*name, ((*title).to_owned(), value));
        }
    }
    // With --only, every other section as it was last measured in full.
    if only.is_some()
        && let Some(store) = &store
    {
        for bench in BENCHES {
            // One run note per benchmark, naming every file its sections came from.
            let mut note = None;
            let mut files = Vec::new();
            for (name, title) in bench.results {
                if results.contains_key(name) {
                    continue;
                }
                if let Some(value) = kept(store, name)? {
                    note.get_or_insert_with(|| {
                        value["run_note"]
                            .as_str()
                            .unwrap_or(bench.target)
                            .to_owned()
                    });
                    files.push(format!("{RESULTS_DIR}/{name}.json"));
                    results.insert(*name, ((*title).to_owned(), value));
                }
            }
            if let Some(note) = note {
                run_notes.push(format!(
                    "{note}; kept from an earlier run ({})",
                    files.join(", ")
                ));
            }
        }
    }
    run_notes.insert(
        0,
        format!(
            "this page: {:.1} min for {}{}",
            started.elapsed().as_secs_f64() / 60.0,
            if only.is_some() {
                "some of the benchmarks (--only); the other sections are kept results"
            } else {
                "every benchmark"
            },
            if quick {
                ", smoke run (--quick): the figures mean nothing"
            } else {
                ""
            }
        ),
    );
    let ordered: Vec<(String, serde_json::Value)> = PAGE_ORDER
        .iter()
        .filter_map(|n| results.remove(n))
        .collect();
    if let Some(parent) = out_file.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    std::fs::write(&out_file, markdown(&ordered, &run_notes)?)
        .with_context(|| format!("writing {}", out_file.display()))?;
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!(
        "benchmarks: wrote {} in {:.1} min",
        out_file.display(),
        started.elapsed().as_secs_f64() / 60.0
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn results(rows: serde_json::Value, test_mode: bool) -> Vec<(String, serde_json::Value)> {
        vec![(
            "6. Triangulation".to_owned(),
            serde_json::json!({
                "benchmark": "triangulate",
                "test_mode": test_mode,
                "tables": [{
                    "title": "time per point",
                    "columns": ["method", "ns", "ratio"],
                    "rows": rows,
                    "notes": ["criterion median"],
                }],
            }),
        )]
    }

    #[test]
    fn the_page_has_the_machine_the_notes_and_every_row() {
        let rows = serde_json::json!([["midpoint", "14.1", "1.00×"], ["a|b", "–", "100 %"]]);
        let md = markdown(&results(rows, false), &["this page: 1 min".into()]).unwrap();
        assert!(
            md.contains("## Machine") && md.contains("| cores available |"),
            "{md}"
        );
        assert!(md.contains("- this page: 1 min"), "{md}");
        assert!(
            md.contains("## 6. Triangulation\n\n### time per point"),
            "{md}"
        );
        assert!(
            md.contains("| method | ns | ratio |\n|---|---|---|\n"),
            "{md}"
        );
        assert!(md.contains("| midpoint | 14.1 | 1.00× |"), "{md}");
        // A '|' in a cell is escaped, not a new column.
        assert!(md.contains("| a\\|b | – | 100 % |"), "{md}");
        assert!(!md.contains("Smoke run"), "{md}");
        let md = markdown(&results(serde_json::json!([]), true), &[]).unwrap();
        assert!(md.contains("Smoke run"), "{md}");
    }

    #[test]
    fn kept_results_read_back_as_written_and_a_bad_file_is_named() {
        let store = std::env::temp_dir().join(format!("momac-kept-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&store);
        assert!(kept(&store, "peers").unwrap().is_none());
        let value = serde_json::json!({"benchmark": "peers", "run_note": "`peers`: 132 s"});
        keep(&store, "peers", &value).unwrap();
        assert_eq!(kept(&store, "peers").unwrap(), Some(value));
        std::fs::write(store.join("scaling.json"), "{ not json").unwrap();
        let e = format!("{:#}", kept(&store, "scaling").unwrap_err());
        assert!(e.contains("scaling.json: not valid JSON"), "{e}");
        std::fs::remove_dir_all(&store).unwrap();
    }

    #[test]
    fn a_row_of_the_wrong_width_is_an_error_naming_it() {
        let rows = serde_json::json!([["midpoint", "14.1", "1.00×"], ["planar", "12.8"]]);
        let e = markdown(&results(rows, false), &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("time per point") && e.contains("row 2: 2 cells for 3 columns"),
            "{e}"
        );
    }
}
