//! The recorder end to end, in a real simulated run.
//!
//! - every channel's messages in the file = the messages its publisher says it published
//!   (the final `ProcessStats.messages_published`, the heartbeat and stats sequence numbers), none
//!   missed, read back with the Rust reader and with Python's `mcap` packages;
//! - `momac report` writes the page with every figure, `momac replay --check` finds the
//!   vision stages reproduce every recorded estimate, and a live replay of the recording
//!   through capture → segment → triangulate reproduces them bit for bit;
//! - after `kill -9` of the recorder, launch restarts it into a new file and the old one is
//!   made whole with every message up to its last flush.

mod common;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use common::{Launch, Run, Watcher, binary, kill, launch_files, session, workspace};
use momac_recording_file::Session;
use momac_recording_schema::json::{
    HeartbeatJson, MissedJson, ProcessStatsJson, StereoFrameJson, TargetEstimateJson,
};
use momac_recording_schema::topics;

/// A launch file: the recorder (with `recorder_args`), then `processes` (already TOML), in
/// the run's prefix, pty and session folder.
fn launch_file(run: &Run, name: &str, recorder_args: &[&str], processes: &str) -> PathBuf {
    let recorder = launch_files::process("recorder", recorder_args, "restart = \"always\"");
    launch_files::launch_file(run, name, &(recorder + processes))
}

/// The simulated closed loop after the recorder, capture last (as launch/sim.toml).
fn closed_loop(run: &Run) -> String {
    launch_files::closed_loop(run, &launch_files::static_scenario())
}

/// Every message of a recording: per topic, the raw JSON/protobuf bytes in file order.
fn read_all(path: &Path) -> BTreeMap<String, Vec<Vec<u8>>> {
    let session = Session::open(path).unwrap();
    let mut all: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    session
        .for_each_message(|m| {
            all.entry(m.topic.to_owned())
                .or_default()
                .push(m.data.to_vec());
            Ok(())
        })
        .unwrap();
    all
}

fn decode<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> T {
    serde_json::from_slice(bytes).unwrap()
}

/// The publisher of each pipeline topic.
const PUBLISHERS: [(&str, &str); 6] = [
    ("/stereo/frame", "capture"),
    ("/vision/blobs", "segment"),
    ("/vision/estimate", "triangulate"),
    ("/control/command", "control"),
    ("/robot/telemetry", "bridge"),
    ("/sim/world", "sim"),
];

fn run_launch(run: &Run, file: &Path, extra: &[&str], timeout: Duration) -> PathBuf {
    let mut launch = Launch::start(run, file, extra);
    let code = launch.wait(timeout);
    assert_eq!(code, Some(0), "{}", launch.log());
    session(run)
}

fn momac(args: &[&str]) -> std::process::Output {
    Command::new(binary("momac"))
        .current_dir(workspace())
        .args(args)
        .output()
        .expect("running momac")
}

/// The estimates of a recording by frame, without the fields that depend on when the run
/// happened (the trace's stamps and publisher, the instant predicted to): what the vision
/// stages computed.
fn estimates_by_frame(all: &BTreeMap<String, Vec<Vec<u8>>>) -> BTreeMap<u64, TargetEstimateJson> {
    all.get(topics::ESTIMATE.name)
        .map(|v| v.as_slice())
        .unwrap_or_default()
        .iter()
        .map(|b| {
            let mut e: TargetEstimateJson = decode(b);
            let seq = e.trace.frame_seq;
            let capture = e.trace.stamps.capture_ns;
            e.predicted_to_ns = e.predicted_to_ns.saturating_sub(capture);
            e.trace = Default::default();
            (seq, e)
        })
        .collect()
}

#[test]
fn a_recorded_session_holds_every_published_message_and_replays_bit_for_bit() {
    let run = Run::new("rec-all");
    let file = launch_file(
        &run,
        "rec-all",
        &["--compression", "lz4"],
        &closed_loop(&run),
    );
    let session = run_launch(
        &run,
        &file,
        &["--no-status", "--duration", "8"],
        Duration::from_secs(60),
    );
    let recording = session.join("recording");
    let files = momac_recording_file::recording_files(&recording).unwrap();
    assert_eq!(files.len(), 1, "{files:?}");
    assert!(momac_recording_file::is_complete(&files[0]).unwrap());
    let all = read_all(&recording);
    let count = |t: &str| all.get(t).map_or(0, Vec::len) as u64;

    // The publishers' own counters: each process's last stats (sent at its shutdown, after its
    // last message) say how many messages it published.
    let stats: Vec<ProcessStatsJson> = all[topics::STATS.name].iter().map(|b| decode(b)).collect();
    let mut final_out: HashMap<String, u64> = HashMap::new();
    let mut stats_sent: HashMap<u32, u32> = HashMap::new();
    for s in &stats {
        *final_out.entry(s.process.clone()).or_default() = s.messages_published;
        let n = stats_sent.entry(s.trace.publisher_pid).or_default();
        *n = (*n).max(s.trace.publish_seq);
    }
    for (topic, process) in PUBLISHERS {
        let published = final_out.get(process).copied();
        assert_eq!(
            Some(count(topic)),
            published,
            "{topic}: recorded {} vs {process}'s own count {published:?}",
            count(topic)
        );
        assert!(count(topic) > 0, "{topic}: nothing recorded");
    }
    assert_eq!(
        count(topics::LEFT_IMAGE.name),
        count(topics::STEREO_FRAME.name)
    );
    assert_eq!(
        count(topics::RIGHT_IMAGE.name),
        count(topics::STEREO_FRAME.name)
    );
    assert!(count(topics::STEREO_FRAME.name) >= 150, "8 s at 30 fps");
    // Stats and heartbeats: the publish sequence of each pid's last one is how many it sent.
    assert_eq!(
        count(topics::STATS.name),
        stats_sent.values().map(|&n| u64::from(n)).sum::<u64>()
    );
    let beats: Vec<HeartbeatJson> = all[topics::HEARTBEAT.name]
        .iter()
        .map(|b| decode(b))
        .collect();
    // Per process: the heartbeat sequence numbers recorded have no gap, and start at 0 for
    // every process started after the recorder (its own: at 1, its first after it subscribed;
    // launch's: wherever launch was when the recorder came up).
    let mut beats_seen: BTreeMap<(String, u32), Vec<u64>> = BTreeMap::new();
    for h in &beats {
        beats_seen
            .entry((h.process.clone(), h.pid))
            .or_default()
            .push(h.sequence);
    }
    assert!(
        beats_seen.len() >= 7,
        "every process's heartbeats: {:?}",
        beats_seen.keys()
    );
    for ((process, pid), seqs) in &beats_seen {
        let first = match process.as_str() {
            "recorder" => 1,
            "launch" => seqs[0],
            _ => 0,
        };
        let expected: Vec<u64> = (first..first + seqs.len() as u64).collect();
        assert_eq!(seqs, &expected, "{process} ({pid}): heartbeats recorded");
    }
    // The recorder's own account: nothing missed on any channel.
    let missed: MissedJson = decode(all[topics::MISSED.name].last().unwrap());
    assert!(missed.missed.iter().all(|m| m.missed == 0), "{missed:?}");
    assert!(count(topics::TF.name) > 0 && count(topics::SCENE.name) > 0);
    // Metadata: the run and every config file.
    let meta = Session::open(&recording).unwrap().metadata().unwrap();
    let config = &meta
        .iter()
        .find(|(n, _)| n == topics::METADATA_CONFIG)
        .expect("config metadata")
        .1;
    assert!(
        config.keys().any(|k| k.ends_with("rig.toml")),
        "{:?}",
        config.keys()
    );
    assert!(
        config.keys().any(|k| k.ends_with("launch.toml")),
        "{:?}",
        config.keys()
    );

    // Python's readers agree.
    python_check(&files[0], &all);

    // The report.
    let out = momac(&["report", session.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let html = std::fs::read_to_string(session.join("report-recording.html")).unwrap();
    for figure in [
        "Platform trajectory",
        "End-effector trajectory",
        "error dynamics",
        "Left wheel",
        "Right wheel",
        "First link",
        "Second link",
        "Latency",
        "Vision period",
        "Control period",
    ] {
        assert!(html.contains(figure), "report lacks {figure:?}");
    }
    assert!(html.matches("<svg").count() >= 10);

    // The offline check: the vision stages reproduce every recorded estimate.
    let out = momac(&["replay", "--check", recording.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // Live replay of the recording through capture → segment → triangulate at the recorded
    // pace, recorded again: the same estimates, bit for bit. Not `--rate max`: that paces on
    // segment's answers only, so on a loaded machine a descheduled triangulate or recorder can
    // overflow its queue and lose (and count) samples: a clean-clone CI run once got 208 of
    // 227 estimates back that way. The max rate is the pipeline benchmark's job
    // (benches/benches/pipeline.rs), which reports what the recorder missed.
    let replay_run = Run::new("rec-replay");
    let source = format!("replay:{}", recording.display());
    let replay = format!(
        r#"[[process]]
name = "segment"
binary = "segment"

[[process]]
name = "triangulate"
binary = "triangulate"

[[process]]
name = "capture"
binary = "capture"
args = ["--source", "{source}", "--rate", "1", "--frames", "processed", "--stamps", "recorded"]
"#
    );
    let file = launch_file(&replay_run, "rec-replay", &[], &replay);
    let replayed_session = run_launch(
        &replay_run,
        &file,
        &["--no-status"],
        Duration::from_secs(90),
    );
    let replayed = read_all(&replayed_session.join("recording"));
    let replay_missed: MissedJson = decode(replayed[topics::MISSED.name].last().unwrap());
    eprintln!("replay: the recorder's account {replay_missed:?}");
    let (before, after) = (estimates_by_frame(&all), estimates_by_frame(&replayed));
    assert!(before.len() >= 100, "{} estimates", before.len());
    let same = before
        .iter()
        .filter(|(seq, e)| after.get(seq) == Some(e))
        .count();
    let lost: Vec<&u64> = before
        .keys()
        .filter(|seq| !after.contains_key(seq))
        .collect();
    assert_eq!(
        same,
        before.len(),
        "{same} of {} estimates reproduced ({} replayed; frames without one: {lost:?}; the recorder's account: {replay_missed:?})",
        before.len(),
        after.len()
    );
    eprintln!(
        "live replay: {same}/{} estimates bit-identical",
        before.len()
    );
    let frames: Vec<StereoFrameJson> = replayed[topics::STEREO_FRAME.name]
        .iter()
        .map(|b| decode(b))
        .collect();
    assert!(
        frames.iter().all(|f| f.source == 3),
        "replayed frames say so"
    );
}

/// Python's `mcap` + `mcap-protobuf-support` read the file: channels, schemas, encodings,
/// counts and one image (skipped outside CI when the packages are missing).
fn python_check(file: &Path, all: &BTreeMap<String, Vec<Vec<u8>>>) {
    let probe = Command::new("python3")
        .args(["-c", "import mcap, mcap_protobuf"])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        assert!(
            std::env::var_os("CI").is_none(),
            "python3 with mcap and mcap-protobuf-support is required in CI (.ci/run installs them)"
        );
        eprintln!("SKIP python check: pip install mcap==1.6.0 mcap-protobuf-support==0.6.0");
        return;
    }
    let channels: serde_json::Map<String, serde_json::Value> = topics::ALL
        .iter()
        .map(|t| {
            (
                t.name.to_owned(),
                serde_json::json!([
                    t.schema_name,
                    t.encoding.schema_encoding(),
                    t.encoding.message_encoding()
                ]),
            )
        })
        .collect();
    let counts: serde_json::Map<String, serde_json::Value> = all
        .iter()
        .map(|(t, v)| (t.clone(), serde_json::json!(v.len())))
        .collect();
    let img =
        momac_recording_schema::foxglove_msgs::decode_raw_image(&all[topics::LEFT_IMAGE.name][0])
            .unwrap();
    let expected = serde_json::json!({
        "channels": channels,
        "counts": counts,
        "image": {
            "topic": topics::LEFT_IMAGE.name,
            "width": img.width,
            "height": img.height,
            "len": img.data.len(),
            "first_bytes": img.data[..64].to_vec(),
        },
    });
    let expected_path = file.with_extension("expected.json");
    std::fs::write(&expected_path, expected.to_string()).unwrap();
    let out = Command::new("python3")
        .arg(workspace().join("tests/python/check_mcap.py"))
        .arg(file)
        .arg(&expected_path)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("python: {text}");
}

fn epoch_ns_now() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

#[test]
fn kill_9_of_the_recorder_loses_at_most_the_last_flush_and_a_new_file_continues() {
    let run = Run::new("rec-kill");
    let file = launch_file(&run, "rec-kill", &["--flush-ms", "500"], &closed_loop(&run));
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    let watcher = Watcher::new(&run, &launch);
    let old = watcher.ready_pid("recorder");
    watcher.ready_pid("capture");
    std::thread::sleep(Duration::from_secs(3));
    let killed_at = epoch_ns_now();
    kill(old, libc::SIGKILL);
    let new = watcher
        .wait("recorder", Duration::from_secs(15), |hb| {
            hb.ready != 0 && hb.pid != old
        })
        .pid;
    std::thread::sleep(Duration::from_secs(2));
    watcher.close();
    launch.stop(libc::SIGINT);
    assert_ne!(old, new);

    let recording = session(&run).join("recording");
    let files = momac_recording_file::recording_files(&recording).unwrap();
    assert_eq!(files.len(), 2, "{files:?}");
    // The new recorder made the cut file whole on its start (nothing left for `momac recover`).
    for f in &files {
        assert!(
            momac_recording_file::is_complete(f).unwrap(),
            "{}",
            f.display()
        );
    }
    let out = momac(&["recover", files[0].to_str().unwrap()]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("complete, left as it is"));

    // The old file holds everything up to its last flush: at most 500 ms (+ a wake-up) before
    // the kill.
    let last_log_ns = |f: &Path| {
        let mut last = 0;
        let mut n = 0u64;
        momac_recording_file::McapFile::open(f)
            .unwrap()
            .for_each_message(|m| {
                last = last.max(m.log_time_ns);
                n += 1;
                Ok(())
            })
            .unwrap();
        (last, n)
    };
    let (old_last, old_n) = last_log_ns(&files[0]);
    let lost_ms = (killed_at as f64 - old_last as f64) / 1e6;
    eprintln!("kill -9: {old_n} messages kept, the last {lost_ms:.0} ms before the kill lost");
    assert!(old_n > 1000, "{old_n} messages");
    assert!(lost_ms < 500.0 + 250.0, "lost {lost_ms} ms");
    // The new file continues after the kill.
    let mut first_new = u64::MAX;
    momac_recording_file::McapFile::open(&files[1])
        .unwrap()
        .for_each_message(|m| {
            first_new = first_new.min(m.log_time_ns);
            Ok(())
        })
        .unwrap();
    assert!(first_new > killed_at, "new file starts after the kill");
    eprintln!(
        "new file's first message {:.0} ms after the kill",
        (first_new - killed_at) as f64 / 1e6
    );

    // Python's reader opens the recovered file.
    let probe = Command::new("python3")
        .args([
            "-c",
            "import sys; from mcap.reader import make_reader; r = make_reader(open(sys.argv[1], 'rb')); print(sum(1 for _ in r.iter_messages()))",
        ])
        .arg(&files[0])
        .output();
    match probe {
        Ok(o) if o.status.success() => {
            let n: u64 = String::from_utf8_lossy(&o.stdout).trim().parse().unwrap();
            assert_eq!(n, old_n);
        }
        _ => assert!(
            std::env::var_os("CI").is_none(),
            "python3 with mcap is required in CI"
        ),
    }
}
