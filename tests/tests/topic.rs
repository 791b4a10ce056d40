//! `momac topic list | echo | hz` on a running pipeline (sim, bridge, capture, segment,
//! triangulate and the recorder, under launch): what they print is what the channels carry,
//! a channel nobody here wrote is listed for what it is, and a reader that never reads its
//! pipe disturbs nothing — the recorder, which sees every publisher's own count, misses
//! nothing while it hangs.

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use common::{Launch, Run, Watcher, binary, launch_files, session, workspace};
use iceoryx2::prelude::*;
use momac_recording_file::Session;
use momac_recording_schema::json::{MissedJson, TargetEstimateJson};
use momac_recording_schema::topics;

fn momac_topic(run: &Run, args: &[&str]) -> Command {
    let mut cmd = Command::new(binary("momac"));
    cmd.current_dir(workspace())
        .arg("topic")
        .args(args)
        .args(["--iox-prefix", &run.prefix])
        .arg("--iox-root")
        .arg(&run.iox_root)
        .stdin(Stdio::null());
    cmd
}

fn run_ok(run: &Run, args: &[&str]) -> String {
    let Output {
        status,
        stdout,
        stderr,
    } = momac_topic(run, args)
        .output()
        .expect("running momac topic");
    let (out, err) = (
        String::from_utf8_lossy(&stdout).into_owned(),
        String::from_utf8_lossy(&stderr).into_owned(),
    );
    assert!(
        status.success(),
        "momac topic {args:?}: {status}\n{out}\n{err}"
    );
    out
}

fn last_missed(dir: &Path) -> Option<MissedJson> {
    let mut missed = None;
    Session::open(dir)
        .unwrap()
        .for_each_message(|m| {
            if m.topic == topics::MISSED.name {
                missed = Some(serde_json::from_slice(m.data).unwrap());
            }
            Ok(())
        })
        .unwrap();
    missed
}

/// The pipeline up to the estimate, with the recorder: no control, so no grip ends the run.
fn launch_file(run: &Run) -> std::path::PathBuf {
    let port = run.port().display().to_string();
    let scenario = launch_files::static_scenario().display().to_string();
    let required = "required = true";
    let processes = [
        launch_files::process("recorder", &[], required),
        launch_files::process("sim", &["--port", &port, "--scenario", &scenario], required),
        launch_files::process("bridge", &["--port", &port], required),
        launch_files::process("segment", &[], required),
        launch_files::process("triangulate", &[], required),
        launch_files::process(
            "capture",
            &["--source", "sim", "--scenario", &scenario],
            required,
        ),
    ]
    .concat();
    launch_files::launch_file(run, "topic", &processes)
}

#[test]
fn topic_list_echo_and_hz_show_a_running_pipeline_without_disturbing_it() {
    let run = Run::new("topic");
    let file = launch_file(&run);
    let mut launch = Launch::start(&run, &file, &["--no-status", "--duration", "14"]);
    let watcher = Watcher::new(&run, &launch);
    watcher.ready_pid("capture");

    // A service of somebody else's, with a type momac does not know.
    let node = NodeBuilder::new()
        .config(&momac_harness::iox_config(&run.prefix, Some(&run.iox_root)).unwrap())
        .create::<ipc::Service>()
        .unwrap();
    let theirs = node
        .service_builder(&"theirs/counter".try_into().unwrap())
        .publish_subscribe::<u64>()
        .open_or_create()
        .unwrap();
    let their_publisher = theirs.publisher_builder().create().unwrap();

    // list: every channel with its type, its ports and its rate.
    let list: Vec<serde_json::Value> =
        serde_json::from_str(&run_ok(&run, &["list", "--json", "--window-s", "1.5"])).unwrap();
    let row = |service: &str| -> &serde_json::Value {
        list.iter()
            .find(|r| r["service"] == service)
            .unwrap_or_else(|| panic!("{service} not listed: {list:#?}"))
    };
    let estimate = row("momac/vision/estimate");
    assert_eq!(estimate["type"], "momac::TargetEstimate");
    assert_eq!(estimate["publishers"], 1);
    assert!(
        estimate["subscribers"].as_u64().unwrap() >= 1,
        "the recorder: {estimate}"
    );
    let rate = estimate["rate_hz"].as_f64().unwrap();
    assert!(
        (20.0..40.0).contains(&rate),
        "estimates at ~30 Hz: {estimate}"
    );
    let frames = row("momac/stereo/frames");
    assert_eq!(frames["type"], "momac::StereoFrameHeader + [u8]");
    assert!(
        frames["topics"]
            .as_array()
            .unwrap()
            .contains(&serde_json::json!("/camera/left/image"))
    );
    let heartbeat = row("momac/process/heartbeat");
    assert_eq!(
        heartbeat["publishers"], 8,
        "the six processes, launch and this test's watcher, not the tool: {heartbeat}"
    );
    let foreign = row("theirs/counter");
    assert_eq!(foreign["type"], "u64");
    assert!(
        foreign["note"]
            .as_str()
            .unwrap()
            .contains("not a momac channel"),
        "{foreign}"
    );
    assert!(
        !list
            .iter()
            .any(|r| r["service"] == "momac/vision/estimate/event"),
        "a channel's wake-ups are part of its row"
    );
    drop(their_publisher);

    // echo --json: the recording's mirror, one message per line, in publish order.
    let out = run_ok(
        &run,
        &["echo", "/vision/estimate", "--json", "--count", "3"],
    );
    let estimates: Vec<TargetEstimateJson> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert_eq!(estimates.len(), 3, "{out}");
    assert!(
        estimates
            .windows(2)
            .all(|w| w[1].trace.publish_seq > w[0].trace.publish_seq),
        "{out}"
    );
    // The human form: a header per message, then the same fields, indented.
    let out = run_ok(&run, &["echo", "vision/blobs", "--count", "1"]);
    assert!(out.starts_with("--- /vision/blobs #"), "{out}");
    assert!(out.contains("\n  \"trace\": {"), "{out}");

    // A channel without a JSON mirror says so, and bad names list the good ones (exit 2).
    let bad = momac_topic(&run, &["echo", "/vision/estimat"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("vision/estimate (/vision/estimate)"));
    let bad = momac_topic(&run, &["echo", "recorder/progress", "--json"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));

    // A reader that never reads: its pipe fills, it blocks in write, its subscription
    // overflows. The pipeline is not held back: hz, meanwhile, sees the estimates at rate.
    let mut stuck = momac_topic(&run, &["echo", "/sim/world", "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(1));
    let out = run_ok(&run, &["hz", "/vision/estimate", "--reports", "3"]);
    let last = out.lines().last().unwrap_or_default().to_string();
    let hz: f64 = last
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no rate in {out:?}"));
    assert!((25.0..35.0).contains(&hz), "{out}");
    assert!(last.contains("jitter (std dev)"), "{last}");
    assert!(
        stuck.try_wait().unwrap().is_none(),
        "the stuck reader still hangs"
    );

    assert_eq!(
        launch.wait(Duration::from_secs(60)),
        Some(0),
        "{}",
        launch.log()
    );
    let _ = stuck.kill();
    let _ = stuck.wait();
    watcher.close();
    let missed = last_missed(&session(&run).join("recording")).expect("/recorder/missed");
    let by_topic: BTreeMap<_, _> = missed
        .missed
        .iter()
        .map(|m| (m.topic.clone(), m.missed))
        .collect();
    assert!(
        by_topic.values().all(|&n| n == 0),
        "the recorder missed nothing while a reader hung: {by_topic:?}"
    );
    assert!(by_topic.contains_key(topics::WORLD.name), "{by_topic:?}");
}
