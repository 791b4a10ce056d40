//! The recording's metadata records: the run (versions, host, revision, clock offset, launch
//! file) and the text of every configuration and calibration file, so a recording says what
//! produced it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use momac_recording_file::MetadataRecords;
use momac_recording_schema::topics;
use tracing::warn;

/// Where the metadata comes from.
#[derive(Debug, Clone)]
pub struct MetadataSources<'a> {
    /// The configuration folder (every `.toml` below it is recorded).
    pub config_dir: &'a Path,
    /// A timing file given outside the folder.
    pub timing_file: Option<&'a Path>,
    /// The launch file given on the command line.
    pub launch_file: Option<&'a Path>,
    /// The launch session folder (its `launch.toml` is the default launch file).
    pub session: Option<&'a Path>,
    /// The run's epoch − monotonic offset, ns.
    pub epoch_minus_monotonic_ns: i128,
}

/// The launch file: the one given, else the copy launch puts in the session folder.
pub fn launch_file(given: Option<&Path>, session: Option<&Path>) -> Option<PathBuf> {
    given.map(Path::to_owned).or_else(|| {
        session
            .map(|s| s.join("launch.toml"))
            .filter(|f| f.is_file())
    })
}

/// The metadata records: `momac.run` and `momac.config` (file → text). A file that cannot be
/// read is logged and left out.
pub fn metadata(sources: &MetadataSources<'_>) -> MetadataRecords {
    let mut run = BTreeMap::new();
    run.insert("recorder_version".into(), env!("CARGO_PKG_VERSION").into());
    run.insert("git_revision".into(), git_revision());
    run.insert(
        "hostname".into(),
        std::fs::read_to_string("/proc/sys/kernel/hostname")
            .map(|s| s.trim().to_owned())
            .unwrap_or_default(),
    );
    run.insert(
        "epoch_minus_monotonic_ns".into(),
        sources.epoch_minus_monotonic_ns.to_string(),
    );
    run.insert(
        "config_dir".into(),
        sources.config_dir.display().to_string(),
    );
    let mut config = BTreeMap::new();
    if let Some(f) = launch_file(sources.launch_file, sources.session) {
        run.insert("launch_file".into(), f.display().to_string());
        match std::fs::read_to_string(&f) {
            Ok(text) => {
                config.insert(f.display().to_string(), text);
            }
            Err(e) => warn!(
                "recorder: launch file {}: {e} (not in the metadata)",
                f.display()
            ),
        }
    }
    for f in config_files(sources.config_dir, sources.timing_file) {
        match std::fs::read_to_string(&f) {
            Ok(text) => {
                config.insert(f.display().to_string(), text);
            }
            Err(e) => warn!("recorder: {}: {e} (not in the metadata)", f.display()),
        }
    }
    vec![
        (topics::METADATA_RUN.to_owned(), run),
        (topics::METADATA_CONFIG.to_owned(), config),
    ]
}

/// Every `.toml` below `dir` (configuration, calibration, scenarios) and the timing file, in
/// name order.
pub fn config_files(dir: &Path, timing_file: Option<&Path>) -> Vec<PathBuf> {
    let mut files = Vec::new();
    collect_toml(dir, &mut files);
    files.extend(timing_file.map(Path::to_owned));
    files.sort();
    files
}

fn collect_toml(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            collect_toml(&p, out);
        } else if p.extension().is_some_and(|x| x == "toml") {
            out.push(p);
        }
    }
}

/// The source's revision: `git rev-parse HEAD` where the recorder runs (empty outside a
/// checkout), `-dirty` when the work tree has changes.
fn git_revision() -> String {
    let run = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .stderr(std::process::Stdio::null())
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
    };
    match run(&["rev-parse", "HEAD"]) {
        Some(rev) if !rev.is_empty() => {
            let dirty = run(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{rev}-dirty") } else { rev }
        }
        _ => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_toml_below_the_folder_and_the_launch_file_are_recorded() {
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("config");
        std::fs::create_dir_all(config.join("scenarios")).unwrap();
        std::fs::write(config.join("rig.toml"), "a = 1").unwrap();
        std::fs::write(config.join("notes.md"), "not config").unwrap();
        std::fs::write(config.join("scenarios/s.toml"), "b = 2").unwrap();
        let timing = dir.path().join("fast-timing.toml");
        std::fs::write(&timing, "c = 3").unwrap();
        let session = dir.path().join("session");
        std::fs::create_dir_all(&session).unwrap();
        assert_eq!(launch_file(None, Some(&session)), None, "no copy yet");
        std::fs::write(session.join("launch.toml"), "[process]").unwrap();

        let records = metadata(&MetadataSources {
            config_dir: &config,
            timing_file: Some(&timing),
            launch_file: None,
            session: Some(&session),
            epoch_minus_monotonic_ns: -42,
        });
        let (run_name, run) = &records[0];
        let (config_name, files) = &records[1];
        assert_eq!(run_name, topics::METADATA_RUN);
        assert_eq!(config_name, topics::METADATA_CONFIG);
        assert_eq!(run["epoch_minus_monotonic_ns"], "-42");
        let launch = session.join("launch.toml").display().to_string();
        assert_eq!(run["launch_file"], launch);
        let texts: Vec<&str> = files.values().map(String::as_str).collect();
        assert_eq!(files.len(), 4, "{files:?}");
        assert!(texts.contains(&"[process]") && texts.contains(&"c = 3"));
        assert!(files.contains_key(&config.join("scenarios/s.toml").display().to_string()));
        let given = dir.path().join("other.toml");
        assert_eq!(
            launch_file(Some(&given), Some(&session)),
            Some(given.clone()),
            "a launch file given wins"
        );
    }
}
