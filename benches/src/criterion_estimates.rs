//! Reading criterion's own result back, so that a criterion bench target can write its result
//! tables ([`crate::results`]) from the figures criterion measured instead of timing twice.
//!
//! Criterion saves, for each benchmark it measures, the point estimates and confidence
//! intervals of the per-iteration time in
//! `<criterion home>/<group>/<function>[/<parameter>]/new/estimates.json`, each path component
//! made file-name safe (`/`, `:`, `*`, … become `_`, cut at 64 bytes). The tables use the
//! median (`median.point_estimate`, ns): robust to the outliers a shared VM produces.
//!
//! The file survives from one run to the next, and criterion writes none when it does not
//! measure (`--test`, `--list`, a filter that excludes the benchmark, `--discard-baseline`), so
//! a run reads only files written after it started ([`CriterionRun::start`]): an old figure is
//! an error ([`EstimateError::Stale`]), never a silent cell.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

use serde::Deserialize;

/// Criterion cuts each component of a benchmark's directory name at this many bytes.
const MAX_DIRECTORY_NAME_BYTES: usize = 64;

/// What went wrong reading one benchmark's estimate; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum EstimateError {
    /// No `estimates.json`: criterion did not measure this benchmark (or the layout differs).
    #[error("{}: no criterion estimate (was the benchmark measured?)", path.display())]
    Missing {
        /// The file looked for.
        path: PathBuf,
    },
    /// The file is older than this run: criterion did not measure the benchmark this time.
    #[error("{}: criterion estimate is from an earlier run", path.display())]
    Stale {
        /// The file.
        path: PathBuf,
    },
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not criterion's estimates JSON.
    #[error("{}: not a criterion estimates file: {source}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// Why.
        source: serde_json::Error,
    },
    /// The median is not a finite, positive time.
    #[error("{}: median.point_estimate = {median_ns} is not a positive time", path.display())]
    NotATime {
        /// The file.
        path: PathBuf,
        /// The value read, ns.
        median_ns: f64,
    },
}

/// A benchmark as it was named to criterion: `benchmark_group(group)`, then
/// `bench_function(function)` or `bench_function(BenchmarkId::new(function, parameter))`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BenchId<'a> {
    /// The group's name.
    pub group: &'a str,
    /// The function's name.
    pub function: &'a str,
    /// The parameter of `BenchmarkId::new`, if any.
    pub parameter: Option<&'a str>,
}

impl<'a> BenchId<'a> {
    /// `group/function`.
    pub fn new(group: &'a str, function: &'a str) -> Self {
        Self {
            group,
            function,
            parameter: None,
        }
    }

    /// `group/function/parameter`.
    pub fn with_parameter(group: &'a str, function: &'a str, parameter: &'a str) -> Self {
        Self {
            group,
            function,
            parameter: Some(parameter),
        }
    }

    /// The directory criterion keeps this benchmark's data in, relative to its home.
    pub fn directory(&self) -> PathBuf {
        let mut dir = PathBuf::from(file_name_safe(self.group));
        dir.push(file_name_safe(self.function));
        if let Some(p) = self.parameter {
            dir.push(file_name_safe(p));
        }
        dir
    }
}

/// One component of a benchmark id as criterion 0.8 names its directory
/// (`criterion::report::make_filename_safe`, Unix): the characters that are not safe in a file
/// name become `_`, and the result is cut at 64 bytes on a character boundary.
pub fn file_name_safe(component: &str) -> String {
    const UNSAFE: [char; 10] = ['?', '"', '/', '\\', '*', '<', '>', ':', '|', '^'];
    let mut safe = component.replace(&UNSAFE[..], "_");
    let mut end = safe.len().min(MAX_DIRECTORY_NAME_BYTES);
    while !safe.is_char_boundary(end) {
        end -= 1;
    }
    safe.truncate(end);
    safe
}

/// Where criterion writes its data: `$CRITERION_HOME` if set (as criterion itself decides),
/// else `<cargo target dir>/criterion`, the target dir found from this executable's path
/// (`target/<profile>/deps/<bench>`, like [`crate::results::out_dir`]).
pub fn criterion_home() -> PathBuf {
    if let Some(home) = std::env::var_os("CRITERION_HOME") {
        return PathBuf::from(home);
    }
    std::env::current_exe()
        .ok()
        .and_then(|e| Some(e.parent()?.parent()?.parent()?.join("criterion")))
        .unwrap_or_else(|| PathBuf::from("target/criterion"))
}

/// The part of `estimates.json` the tables use.
#[derive(Debug, Deserialize)]
struct Estimates {
    median: Estimate,
}

#[derive(Debug, Deserialize)]
struct Estimate {
    point_estimate: f64,
}

/// One run of criterion benchmarks: where criterion writes, since when (so that only estimates
/// measured by this run are read), and which benchmarks ran.
///
/// A bench target records each benchmark whose routine criterion actually called
/// ([`CriterionRun::ran`]; a filter skips the others), then, after criterion is done, asks for
/// the medians ([`CriterionRun::median_ns`]). In test mode criterion measures nothing and
/// writes no estimates; `ran` then times the routine itself ([`quick_median_ns`]), so that the
/// tables are still filled (with figures that mean nothing, see [`crate::results::Results`]).
#[derive(Debug, Clone)]
pub struct CriterionRun {
    home: PathBuf,
    started: SystemTime,
    test_mode: bool,
    /// Per benchmark directory: `Some(quick median)` in test mode, `None` (read criterion's
    /// file) otherwise.
    ran: BTreeMap<PathBuf, Option<f64>>,
}

impl CriterionRun {
    /// A run starting now, with criterion writing to `home` (give criterion the same folder:
    /// `Criterion::default().output_directory(run.home())`); `test_mode` as
    /// [`crate::results::test_mode`].
    pub fn start(home: PathBuf, test_mode: bool) -> Self {
        Self {
            home,
            started: SystemTime::now(),
            test_mode,
            ran: BTreeMap::new(),
        }
    }

    /// The folder criterion writes to.
    pub fn home(&self) -> &Path {
        &self.home
    }

    /// Whether this is a test-mode run (quick own timings instead of criterion's).
    pub fn test_mode(&self) -> bool {
        self.test_mode
    }

    /// Records that criterion ran the benchmark `id` with `routine` (one iteration per call).
    /// In test mode this times `routine` now ([`quick_median_ns`]).
    pub fn ran<R>(&mut self, id: &BenchId<'_>, routine: impl FnMut() -> R) {
        let quick = self.test_mode.then(|| quick_median_ns(routine));
        self.ran.insert(id.directory(), quick);
    }

    /// Whether any benchmark was recorded (none: `--list`, or a filter that matched nothing).
    pub fn any_ran(&self) -> bool {
        !self.ran.is_empty()
    }

    /// Where criterion saves the estimates of `id`.
    pub fn estimates_path(&self, id: &BenchId<'_>) -> PathBuf {
        self.home
            .join(id.directory())
            .join("new")
            .join("estimates.json")
    }

    /// The median time per iteration of `id`, ns: criterion's, as measured in this run (in
    /// test mode the quick own timing); `None` when `id` did not run ([`CriterionRun::ran`]
    /// was not called for it).
    ///
    /// # Errors
    ///
    /// [`EstimateError`] (naming the file) when `id` ran but criterion's file is missing,
    /// older than this run, unreadable, not criterion's format, or its median is not a
    /// positive finite time.
    pub fn median_ns(&self, id: &BenchId<'_>) -> Result<Option<f64>, EstimateError> {
        match self.ran.get(&id.directory()) {
            None => Ok(None),
            Some(Some(quick_ns)) => Ok(Some(*quick_ns)),
            Some(None) => read_median_ns(&self.estimates_path(id), Some(self.started)).map(Some),
        }
    }
}

/// A quick stand-in for criterion's median, for test-mode runs: the median over 5 batches of
/// the time per call of `routine`, each batch about 2 ms long (at least one call). Cheap
/// enough for a debug build; not a measurement.
pub fn quick_median_ns<R>(mut routine: impl FnMut() -> R) -> f64 {
    const BATCHES: usize = 5;
    const BATCH: Duration = Duration::from_millis(2);
    let first = Instant::now();
    std::hint::black_box(routine());
    let once_ns = first.elapsed().as_nanos().max(1);
    let calls = u32::try_from(BATCH.as_nanos() / once_ns)
        .unwrap_or(u32::MAX)
        .clamp(1, 100_000);
    let mut per_call_ns: Vec<f64> = (0..BATCHES)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..calls {
                std::hint::black_box(routine());
            }
            t.elapsed().as_nanos() as f64 / f64::from(calls)
        })
        .collect();
    per_call_ns.sort_by(f64::total_cmp);
    per_call_ns[BATCHES / 2]
}

/// The median (`median.point_estimate`, ns) of the criterion estimates file at `path`; with
/// `not_before`, a file last modified before it is [`EstimateError::Stale`].
///
/// # Errors
///
/// As [`CriterionRun::median_ns`].
pub fn read_median_ns(path: &Path, not_before: Option<SystemTime>) -> Result<f64, EstimateError> {
    let io = |source: std::io::Error| {
        if source.kind() == std::io::ErrorKind::NotFound {
            EstimateError::Missing {
                path: path.to_owned(),
            }
        } else {
            EstimateError::Io {
                path: path.to_owned(),
                source,
            }
        }
    };
    if let Some(not_before) = not_before {
        let modified = std::fs::metadata(path)
            .and_then(|m| m.modified())
            .map_err(io)?;
        if modified < not_before {
            return Err(EstimateError::Stale {
                path: path.to_owned(),
            });
        }
    }
    let bytes = std::fs::read(path).map_err(io)?;
    let estimates: Estimates =
        serde_json::from_slice(&bytes).map_err(|source| EstimateError::Parse {
            path: path.to_owned(),
            source,
        })?;
    let median_ns = estimates.median.point_estimate;
    if !(median_ns.is_finite() && median_ns > 0.0) {
        return Err(EstimateError::NotATime {
            path: path.to_owned(),
            median_ns,
        });
    }
    Ok(median_ns)
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;

    /// A fresh, empty folder under the system's temp dir.
    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "momac-criterion-estimates-{name}-{}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir is writable");
        dir
    }

    /// Runs real criterion benchmarks into a scratch home and reads their medians back: the
    /// layout, the sanitising of ids and the JSON field are criterion's, not assumed.
    #[test]
    fn reads_what_criterion_wrote() {
        let home = scratch("real");
        let mut run = CriterionRun::start(home.clone(), false);
        let mut c = criterion::Criterion::default()
            .output_directory(run.home())
            .without_plots()
            .sample_size(10)
            .warm_up_time(Duration::from_millis(20))
            .measurement_time(Duration::from_millis(50))
            .nresamples(1000);
        let mut group = c.benchmark_group("a/group: odd*name");
        let add = || std::hint::black_box(1u64) + 1;
        let sleep = || std::thread::sleep(Duration::from_micros(200));
        group.bench_function("plain", |b| b.iter(add));
        group.bench_function(criterion::BenchmarkId::new("sized", "640x480"), |b| {
            b.iter(sleep)
        });
        group.finish();
        let (plain, sized) = (
            BenchId::new("a/group: odd*name", "plain"),
            BenchId::with_parameter("a/group: odd*name", "sized", "640x480"),
        );
        run.ran(&plain, add);
        run.ran(&sized, sleep);

        let plain = run.median_ns(&plain).expect("plain was measured");
        let sized = run.median_ns(&sized).expect("sized was measured");
        let (plain, sized) = (plain.expect("plain ran"), sized.expect("sized ran"));
        assert!(plain < 1_000.0, "an add takes {plain} ns?");
        assert!(sized >= 200_000.0, "a 200 µs sleep took {sized} ns");
        assert!(
            home.join("a_group_ odd_name/sized/640x480/new/estimates.json")
                .is_file()
        );

        // Not run: no figure. Recorded as run but not measured: missing; an old file: stale.
        let other = BenchId::new("a/group: odd*name", "other");
        assert!(matches!(run.median_ns(&other), Ok(None)));
        run.ran(&other, add);
        let missing = run.median_ns(&other);
        assert!(
            matches!(missing, Err(EstimateError::Missing { .. })),
            "{missing:?}"
        );
        let mut later = CriterionRun::start(home.clone(), false);
        later.ran(&BenchId::new("a/group: odd*name", "plain"), add);
        let stale = later.median_ns(&BenchId::new("a/group: odd*name", "plain"));
        assert!(
            matches!(stale, Err(EstimateError::Stale { ref path }) if path.ends_with("plain/new/estimates.json")),
            "{stale:?}"
        );
        let _ = std::fs::remove_dir_all(&home);
    }

    /// In test mode nothing is read from disk: `ran` times the routine.
    #[test]
    fn test_mode_times_the_routine_itself() {
        let mut run = CriterionRun::start(scratch("quick"), true);
        let id = BenchId::new("g", "sleep");
        assert!(!run.any_ran());
        run.ran(&id, || std::thread::sleep(Duration::from_micros(300)));
        assert!(run.any_ran());
        let ns = run.median_ns(&id).expect("no file read").expect("ran");
        assert!((300_000.0..50_000_000.0).contains(&ns), "{ns} ns");
        let _ = std::fs::remove_dir_all(run.home());
    }

    #[test]
    fn bad_files_are_errors_naming_the_file() {
        let dir = scratch("bad");
        let garbage = dir.join("garbage.json");
        std::fs::write(&garbage, b"{\"mean\": 3}").expect("writable");
        let e = read_median_ns(&garbage, None).expect_err("no median");
        assert!(matches!(e, EstimateError::Parse { .. }));
        assert!(e.to_string().contains("garbage.json"), "{e}");

        let negative = dir.join("negative.json");
        std::fs::write(&negative, b"{\"median\": {\"point_estimate\": -1.0}}").expect("writable");
        assert!(matches!(
            read_median_ns(&negative, None),
            Err(EstimateError::NotATime { .. })
        ));

        let good = dir.join("good.json");
        std::fs::write(&good, b"{\"median\": {\"point_estimate\": 12.5}}").expect("writable");
        assert_eq!(read_median_ns(&good, None).expect("valid"), 12.5);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn ids_are_sanitised_like_criterion() {
        assert_eq!(file_name_safe("triangulate/core"), "triangulate_core");
        assert_eq!(file_name_safe("a:b|c?"), "a_b_c_");
        let long = "é".repeat(40); // 80 bytes: cut at 64 on a character boundary
        assert_eq!(file_name_safe(&long), "é".repeat(32));
        assert_eq!(
            BenchId::with_parameter("segment", "fused", "640x480").directory(),
            PathBuf::from("segment/fused/640x480")
        );
    }
}
