//! What a recording keeps by choice, and what happens when the disk runs out: the selection
//! (`--exclude`, `--max-hz`) is visible in the file and counted apart from misses; a full
//! disk (a small tmpfs) or one below `--min-free-mb` stops the writing without crashing the
//! recorder or disturbing the pipeline, and leaves files that read back (after `momac recover`
//! for the one the full disk cut).

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use common::{Launch, Run, binary, launch_files, session, workspace};
use momac_recording_file::Session;
use momac_recording_schema::json::MissedJson;
use momac_recording_schema::topics;

fn launch_file(run: &Run, name: &str, recorder_args: &[&str]) -> std::path::PathBuf {
    let recorder = launch_files::process("recorder", recorder_args, "restart = \"always\"");
    let closed = launch_files::closed_loop(run, &launch_files::static_scenario());
    launch_files::launch_file(run, name, &(recorder + &closed))
}

fn counts_and_last_missed(dir: &Path) -> (BTreeMap<String, u64>, Option<MissedJson>) {
    let session = Session::open(dir).unwrap();
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut missed = None;
    session
        .for_each_message(|m| {
            *counts.entry(m.topic.to_owned()).or_default() += 1;
            if m.topic == topics::MISSED.name {
                missed = Some(serde_json::from_slice(m.data).unwrap());
            }
            Ok(())
        })
        .unwrap();
    (counts, missed)
}

#[test]
fn excluded_and_rate_limited_topics_show_in_the_file_and_are_not_missed() {
    let run = Run::new("rec-select");
    let file = launch_file(
        &run,
        "rec-select",
        &[
            "--exclude",
            "/camera/right/*",
            "--max-hz",
            "/camera/left/image=5",
        ],
    );
    let mut launch = Launch::start(&run, &file, &["--no-status", "--duration", "6"]);
    assert_eq!(
        launch.wait(Duration::from_secs(90)),
        Some(0),
        "{}",
        launch.log()
    );
    let dir = session(&run).join("recording");
    let (counts, missed) = counts_and_last_missed(&dir);
    let frames = counts[topics::STEREO_FRAME.name];
    let lefts = counts.get(topics::LEFT_IMAGE.name).copied().unwrap_or(0);
    assert!(frames > 60, "{frames} frames at 30 fps");
    assert_eq!(counts.get(topics::RIGHT_IMAGE.name), None, "excluded");
    // 5 of 30 a second: a sixth of the frames, give or take the first and last.
    let expected = frames as f64 / 6.0;
    assert!(
        (lefts as f64 - expected).abs() <= expected * 0.15 + 2.0,
        "{lefts} left images for {frames} frames at --max-hz 5"
    );
    let missed = missed.expect("a final /recorder/missed");
    let of = |topic: &str| {
        missed
            .missed
            .iter()
            .find(|m| m.topic == topic)
            .cloned()
            .unwrap()
    };
    assert_eq!(of(topics::RIGHT_IMAGE.name).filtered, frames);
    assert_eq!(of(topics::LEFT_IMAGE.name).filtered, frames - lefts);
    assert!(missed.missed.iter().all(|m| m.missed == 0), "{missed:?}");
    let meta = Session::open(&dir).unwrap().metadata().unwrap();
    let selection = &meta
        .iter()
        .find(|(name, _)| name == topics::METADATA_SELECTION)
        .expect("the selection's metadata")
        .1;
    assert_eq!(
        selection["left_out"],
        format!(
            "{} {}",
            topics::RIGHT_IMAGE.name,
            topics::RIGHT_ANNOTATIONS.name
        ),
        "the glob takes the right camera's overlays too"
    );
    assert_eq!(selection["max_hz"], "/camera/left/image=5");
}

#[test]
fn a_bad_glob_is_refused_before_the_run_with_the_flag_named() {
    let out = Command::new(binary("recorder"))
        .current_dir(workspace())
        .args(["--check-config", "--topics", "/camra/*"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--topics `/camra/*`: matches no topic"),
        "{err}"
    );
}

/// A tmpfs of `mb` MB, unmounted on drop; `None` where mounting is not allowed (not root).
struct Tmpfs(std::path::PathBuf);

impl Tmpfs {
    fn mount(dir: &Path, mb: u32) -> Option<Tmpfs> {
        std::fs::create_dir_all(dir).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={mb}m"), "tmpfs"])
            .arg(dir)
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Tmpfs(dir.to_owned()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_stops_the_recording_not_the_recorder_and_leaves_files_that_read_back() {
    let run = Run::new("rec-full");
    let base = run.dir.clone();
    let low = base.join("tmpfs-low");
    let full = base.join("tmpfs-full");
    let (Some(_low_fs), Some(_full_fs)) = (Tmpfs::mount(&low, 40), Tmpfs::mount(&full, 24)) else {
        eprintln!("skipped: mounting a tmpfs needs root (CI runs as root)");
        return;
    };
    // Two recorders: one guarded (stops cleanly 24 MB short of full), one unguarded (writes
    // until the disk refuses). Both keep every pixel, so that seconds fill the disks.
    let exact = ["--flatten-grey", "0"];
    let guarded = launch_files::process(
        "recorder",
        &[
            &["--out", low.to_str().unwrap(), "--min-free-mb", "24"][..],
            &exact,
        ]
        .concat(),
        "restart = \"always\"",
    );
    let unguarded = launch_files::process(
        "recorder",
        &[
            &["--out", full.to_str().unwrap(), "--min-free-mb", "0"][..],
            &exact,
        ]
        .concat(),
        "restart = \"always\"",
    )
    .replace("name = \"recorder\"", "name = \"recorder2\"");
    let closed = launch_files::closed_loop(&run, &launch_files::static_scenario());
    let file = launch_files::launch_file(&run, "rec-full", &(guarded + &unguarded + &closed));
    let mut launch = Launch::start(&run, &file, &["--no-status", "--duration", "8"]);
    let code = launch.wait(Duration::from_secs(90));
    let log = launch.log();
    assert_eq!(code, Some(0), "the run is unaffected: {log}");
    assert!(!log.contains("recorder: restart"), "no restart: {log}");
    assert!(!log.contains("recorder2: restart"), "no restart: {log}");
    let logs = session(&run).join("logs");
    let guarded_log = std::fs::read_to_string(logs.join("recorder.log")).unwrap();
    let unguarded_log = std::fs::read_to_string(logs.join("recorder2.log")).unwrap();
    assert!(guarded_log.contains("below --min-free-mb"), "{guarded_log}");
    assert!(
        unguarded_log.contains("stopped writing: the disk is full"),
        "{unguarded_log}"
    );

    // Guarded: closed cleanly, and its last word says why.
    let files = momac_recording_file::recording_files(&low).unwrap();
    assert!(momac_recording_file::is_complete(&files[0]).unwrap());
    let (counts, missed) = counts_and_last_missed(&low);
    assert!(counts[topics::STEREO_FRAME.name] > 10, "{counts:?}");
    let stopped = missed
        .and_then(|m| m.stopped)
        .expect("the reason on /recorder/missed");
    assert!(stopped.contains("below --min-free-mb"), "{stopped}");

    // Unguarded: cut where the disk filled, readable after `momac recover`.
    let files = momac_recording_file::recording_files(&full).unwrap();
    let cut = &files[0];
    assert!(!momac_recording_file::is_complete(cut).unwrap());
    let copy = base.join("cut.mcap");
    std::fs::copy(cut, &copy).unwrap();
    let out = Command::new(binary("momac"))
        .current_dir(workspace())
        .args(["recover"])
        .arg(&copy)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut frames = 0;
    momac_recording_file::McapFile::open(&copy)
        .unwrap()
        .for_each_message(|m| {
            frames += u64::from(m.topic == topics::STEREO_FRAME.name);
            Ok(())
        })
        .unwrap();
    assert!(frames > 10, "{frames} frames before the disk filled");
}

#[test]
fn a_max_rate_replay_is_recorded_with_nothing_missed() {
    // A live session to replay.
    let live = Run::new("rec-maxsrc");
    let file = launch_file(&live, "rec-maxsrc", &[]);
    let mut launch = Launch::start(&live, &file, &["--no-status", "--duration", "5"]);
    assert_eq!(
        launch.wait(Duration::from_secs(90)),
        Some(0),
        "{}",
        launch.log()
    );
    let source = session(&live).join("recording");

    // Replayed as fast as the frame consumers take it, with a recorder, segment and
    // triangulate: capture waits for the slowest.
    let run = Run::new("rec-max");
    let processes = [
        launch_files::process("recorder", &[], "required = true"),
        launch_files::process("segment", &[], "required = true"),
        launch_files::process("triangulate", &[], "required = true"),
        launch_files::process(
            "capture",
            &[
                "--source",
                &format!("replay:{}", source.display()),
                "--rate",
                "max",
                "--frames",
                "all",
                "--stamps",
                "replay",
            ],
            "required = true",
        ),
    ]
    .concat();
    let file = launch_files::launch_file(&run, "rec-max", &processes);
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    assert_eq!(
        launch.wait(Duration::from_secs(120)),
        Some(0),
        "{}",
        launch.log()
    );
    let (source_counts, _) = counts_and_last_missed(&source);
    let (counts, missed) = counts_and_last_missed(&session(&run).join("recording"));
    let frames = source_counts[topics::STEREO_FRAME.name];
    assert!(frames > 100, "{frames} frames to replay");
    for t in [
        topics::STEREO_FRAME,
        topics::LEFT_IMAGE,
        topics::RIGHT_IMAGE,
        topics::BLOBS,
        topics::ESTIMATE,
    ] {
        assert_eq!(
            counts.get(t.name).copied(),
            Some(frames),
            "{}: every frame's",
            t.name
        );
    }
    let missed = missed.expect("a final /recorder/missed");
    assert!(
        missed.missed.iter().all(|m| m.missed == 0),
        "nothing missed at max rate: {missed:?}"
    );
}
