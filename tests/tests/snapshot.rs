//! Black-box snapshots, from outside the recorder: `momac snapshot` against nobody and against
//! a stand-in recorder (the test, writing a real MCAP file the way the recorder does), and —
//! once the recorder's `--snapshot-s` lands — a `kill -9` of segment under launch leaving a
//! snapshot of the seconds before it.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use common::{Launch, Run, Watcher, binary, kill, launch_files, session, wait_until, workspace};
use momac_recording_file::{ChannelSpec, Recording, WriterOptions};
use momac_recording_schema::topics;
use momac_types::msg::recorder::{SNAPSHOT_FILE_PREFIX, is_complete_mcap, snapshot_files};
use momac_types::msg::{SnapshotRequest, SnapshotTrigger};

/// `momac snapshot ARGS` in the run's prefix and root; its output once it ended.
fn momac_snapshot(run: &Run, args: &[&str]) -> std::process::Child {
    Command::new(binary("momac"))
        .current_dir(workspace())
        .arg("snapshot")
        .args(["--iox-prefix", &run.prefix])
        .arg("--iox-root")
        .arg(&run.iox_root)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting momac")
}

#[test]
fn momac_snapshot_says_so_when_no_recorder_listens() {
    let run = Run::new("snap-nobody");
    let out = momac_snapshot(&run, &["--reason", "nobody"])
        .wait_with_output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("no recorder listens for snapshots") && stderr.contains(&run.prefix),
        "{stderr}"
    );
}

/// Writes a small complete MCAP file named as a snapshot into `dir`, the way the recorder's
/// writer does; returns its path (checked to be incomplete until the writer finished).
fn write_snapshot(dir: &Path) -> PathBuf {
    let opts = WriterOptions {
        file_stem: SNAPSHOT_FILE_PREFIX.trim_end_matches('-').to_owned(),
        ..WriterOptions::new(dir)
    };
    let channel = ChannelSpec {
        topic: "/test".to_owned(),
        schema_name: String::new(),
        schema_encoding: String::new(),
        schema_data: Vec::new(),
        message_encoding: "json".to_owned(),
    };
    let mut rec = Recording::create(opts, vec![channel], Vec::new()).unwrap();
    rec.write(momac_recording_file::ChannelId(0), 1, 1, 1, b"{}")
        .unwrap();
    rec.flush().unwrap();
    let path = rec.current_path().to_owned();
    assert!(!is_complete_mcap(&path), "open: no footer yet");
    rec.finish().unwrap();
    assert!(
        is_complete_mcap(&path),
        "the writer's footer ends in MCAP's magic"
    );
    assert!(momac_recording_file::is_complete(&path).unwrap());
    path
}

#[test]
fn momac_snapshot_waits_for_the_file_and_prints_its_path() {
    let run = Run::new("snap-stand-in");
    let session = run.dir.join("session");
    let recording = session.join("recording");
    std::fs::create_dir_all(&recording).unwrap();
    // An earlier snapshot is not the answer.
    let earlier = write_snapshot(&recording);
    let recorder = run.process("recorder");
    let requests = recorder.subscriber::<SnapshotRequest>().unwrap();
    let child = momac_snapshot(
        &run,
        &[
            "--reason",
            "the arm shook",
            "--session",
            session.to_str().unwrap(),
            "--timeout-s",
            "20",
        ],
    );
    let request = wait_until(Duration::from_secs(20), "the snapshot request", || {
        requests.latest()
    });
    assert_eq!(request.trigger(), Some(SnapshotTrigger::Terminal));
    assert_eq!(request.reason(), "the arm shook");
    let written = write_snapshot(&recording);
    assert_ne!(written, earlier);
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        written.display().to_string()
    );
}

fn epoch_ns_now() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

/// The closed loop under launch with a black-box recorder; `kill -9` of segment: launch asks
/// for a snapshot (a crash), and the recorder writes the seconds before the kill.
#[test]
fn a_kill_9_of_segment_leaves_a_snapshot_of_the_seconds_before_it() {
    let run = Run::new("snap-crash");
    let recorder =
        launch_files::process("recorder", &["--snapshot-s", "3"], "restart = \"always\"");
    let closed = launch_files::closed_loop(&run, &launch_files::static_scenario());
    let file = launch_files::launch_file(&run, "snap-crash", &(recorder + &closed));
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    let watcher = Watcher::new(&run, &launch);
    let segment = watcher.ready_pid("segment");
    watcher.ready_pid("capture");
    std::thread::sleep(Duration::from_secs(4));
    let recording = session(&run).join("recording");
    let before = snapshot_files(&recording);
    let killed_at = epoch_ns_now();
    kill(segment, libc::SIGKILL);
    let path = wait_until(Duration::from_secs(20), "a complete snapshot", || {
        momac_types::msg::recorder::new_complete_snapshot(&recording, &before)
    });
    watcher.close();
    launch.stop(libc::SIGINT);
    assert!(
        launch
            .log()
            .contains("asked the recorder for a snapshot (crash: segment killed by signal 9"),
        "{}",
        launch.log()
    );
    // The seconds before the kill: frames from about 3 s before it up to it.
    let (mut first, mut last, mut frames, mut lefts, mut rights) = (u64::MAX, 0, 0u64, 0u64, 0u64);
    momac_recording_file::McapFile::open(&path)
        .unwrap()
        .for_each_message(|m| {
            first = first.min(m.log_time_ns);
            last = last.max(m.log_time_ns);
            frames += u64::from(m.topic == topics::STEREO_FRAME.name);
            lefts += u64::from(m.topic == topics::LEFT_IMAGE.name);
            rights += u64::from(m.topic == topics::RIGHT_IMAGE.name);
            Ok(())
        })
        .unwrap();
    assert!(frames > 30, "{frames} stereo frames in {}", path.display());
    assert_eq!(
        (lefts, rights),
        (frames, frames),
        "whole stereo frames only"
    );
    assert!(
        first < killed_at - 2_000_000_000 && last + 500_000_000 > killed_at,
        "window {first}..{last} vs the kill at {killed_at}"
    );
}

/// SIGUSR1 to a black-box recorder writes a snapshot that says what asked for it, and the
/// recorder (and the run) go on.
#[test]
fn sigusr1_writes_a_snapshot_and_the_recorder_goes_on() {
    let run = Run::new("snap-usr1");
    let recorder =
        launch_files::process("recorder", &["--snapshot-s", "2"], "restart = \"always\"");
    let closed = launch_files::closed_loop(&run, &launch_files::static_scenario());
    let file = launch_files::launch_file(&run, "snap-usr1", &(recorder + &closed));
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    let watcher = Watcher::new(&run, &launch);
    let pid = watcher.ready_pid("recorder");
    watcher.ready_pid("capture");
    std::thread::sleep(Duration::from_secs(3));
    let recording = session(&run).join("recording");
    let before = snapshot_files(&recording);
    assert!(
        momac_recording_file::recording_files(&recording).is_err()
            || momac_recording_file::recording_files(&recording)
                .unwrap()
                .iter()
                .all(|f| f
                    .file_name()
                    .unwrap()
                    .to_string_lossy()
                    .starts_with(SNAPSHOT_FILE_PREFIX)),
        "a black box writes no recording-NNN.mcap"
    );
    kill(pid, libc::SIGUSR1);
    let path = wait_until(Duration::from_secs(20), "a complete snapshot", || {
        momac_types::msg::recorder::new_complete_snapshot(&recording, &before)
    });
    assert!(common::alive(pid), "the recorder goes on");
    watcher.close();
    launch.stop(libc::SIGINT);
    let meta = momac_recording_file::Session::open(&path)
        .unwrap()
        .metadata()
        .unwrap();
    let snap = &meta
        .iter()
        .find(|(name, _)| name == momac_recording_file::store::SNAPSHOT_METADATA)
        .expect("the snapshot's metadata")
        .1;
    assert_eq!(snap["trigger"], "signal");
    let span_ns: u64 = snap["last_log_time_ns"].parse::<u64>().unwrap()
        - snap["first_log_time_ns"].parse::<u64>().unwrap();
    assert!(
        (1_500_000_000..=2_100_000_000).contains(&span_ns),
        "the last 2 s: {span_ns} ns"
    );
}
