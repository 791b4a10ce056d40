//! The live view end to end: the real pipeline in simulation with `live`, and an independent
//! Foxglove client (tests/python/foxglove_live.py: the protocol from its description,
//! protobuf decoded with the advertised descriptors, JSON validated against the advertised
//! schemas) watching, hostile, stalled, tuning and stopping.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use common::stopping::{assert_stopped_in_time, at_rest, platform_speed_mm_s};
use common::{Launch, Run, launch_files, workspace};
use momac_recording_schema::topics;
use momac_types::msg::{
    BlobPair, ConfigStatus, OperatorAction, OperatorRequest, RequestSource, WorldTruth,
};

/// A free TCP port on loopback (bound, read, released: another test could take it in
/// between, which would fail this one loudly, not silently).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// The closed loop with the recorder and `live` on `port` (with `live_args`), sim on the
/// shipped static scenario.
fn launch_file(run: &Run, port: u16, live_args: &[&str]) -> PathBuf {
    launch_file_with(run, port, live_args, &launch_files::static_scenario())
}

/// As [`launch_file`], sim on `scenario`.
fn launch_file_with(run: &Run, port: u16, live_args: &[&str], scenario: &Path) -> PathBuf {
    let bind = format!("127.0.0.1:{port}");
    let mut args = vec!["--bind", bind.as_str()];
    args.extend_from_slice(live_args);
    let processes = [
        launch_files::process("recorder", &[], "restart = \"always\""),
        launch_files::process("live", &args, "restart = \"always\""),
        launch_files::closed_loop(run, scenario),
    ]
    .concat();
    launch_files::launch_file(run, "live", &processes)
}

/// Whether the client's Python modules are there; in CI they must be.
fn python_client_available() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import websocket, jsonschema, google.protobuf"])
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        assert!(
            std::env::var_os("CI").is_none(),
            "python3 with websocket-client, jsonschema and protobuf is required in CI (.ci/run)"
        );
        eprintln!(
            "SKIP: python3 with websocket-client, jsonschema and protobuf is not installed \
             (pip install websocket-client jsonschema protobuf)"
        );
    }
    ok
}

/// Runs the client; its JSON answer (the test fails with its stderr if it failed).
fn client(args: &[&str]) -> serde_json::Value {
    let out = Command::new("python3")
        .arg(workspace().join("tests/python/foxglove_live.py"))
        .args(args)
        .output()
        .expect("running python3");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "client {args:?} failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

/// The session folder launch made.
fn session(run: &Run) -> PathBuf {
    std::fs::read_dir(run.dir.join("sessions"))
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.path())
        .find(|p| p.is_dir())
        .expect("a session folder")
}

fn report(session: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(session.join("report.json")).unwrap()).unwrap()
}

#[test]
fn a_viewer_sees_every_recorded_topic_and_hostile_or_stalled_ones_change_nothing() {
    if !python_client_available() {
        return;
    }
    let run = Run::new("live-watch");
    let port = free_port();
    // The target 1 m further than the shipped scenario's: the run ends at the grip, and its
    // viewers (watching, hostile, stalled) must all have had their turn before it.
    let shipped = std::fs::read_to_string(launch_files::static_scenario()).unwrap();
    let far = shipped.replace(
        "position_mm = [1650.0, 39.0, 150.0]",
        "position_mm = [2650.0, 39.0, 150.0]",
    );
    assert_ne!(far, shipped, "the shipped scenario's target line");
    let scenario = run.dir.join("static-2500-ahead.toml");
    std::fs::write(&scenario, far).unwrap();
    let file = launch_file_with(&run, port, &[], &scenario);
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    launch.wait_for_log("capture: up", Duration::from_secs(60));
    let url = format!("ws://127.0.0.1:{port}");

    // Every topic of the recording, with the recording's schema name.
    let expect: serde_json::Map<String, serde_json::Value> = topics::ALL
        .iter()
        .map(|t| (t.name.to_owned(), t.schema_name.into()))
        .collect();
    let expect_file = run.dir.join("expect.json");
    std::fs::write(&expect_file, serde_json::to_string(&expect).unwrap()).unwrap();
    let watch = client(&[
        "watch",
        "--url",
        &url,
        "--expect",
        expect_file.to_str().unwrap(),
        "--seconds",
        "3",
    ]);
    eprintln!("live view: {watch}");
    assert_eq!(
        watch["capabilities"],
        serde_json::json!([]),
        "watch only by default"
    );
    assert_eq!(watch["services"], serde_json::json!([]));
    assert!(watch["advertised"].as_u64().unwrap() >= topics::ALL.len() as u64);
    let image = &watch["image"];
    assert_eq!(
        (image["width"].as_u64(), image["height"].as_u64()),
        (Some(640), Some(480))
    );
    assert_eq!(
        image["max_px"].as_u64(),
        Some(255),
        "the LED saturates: {image}"
    );
    // 10 Hz for 3 s, give or take the edges and a loaded machine.
    let images = watch["counts"]["/camera/left/image"].as_u64().unwrap();
    assert!(
        (15..=35).contains(&images),
        "{images} images in 3 s at 10 Hz"
    );
    assert!(watch["estimates_valid"].as_u64().unwrap() > 0);
    let annotations = &watch["annotations"];
    assert!(
        annotations["texts"][0].as_str().unwrap().contains("d_T"),
        "{annotations}"
    );
    eprintln!(
        "live latency, capture stamp → client, p50 {:.1} ms, p99 {:.1} ms over {} images; JPEG {} B",
        watch["latency_ms_p50"].as_f64().unwrap(),
        watch["latency_ms_p99"].as_f64().unwrap(),
        watch["latency_samples"],
        watch["jpeg_bytes_median"]
    );

    // Hostile and stalled clients.
    let hostile = client(&["hostile", "--url", &url]);
    assert!(hostile["advertised_after"].as_u64().unwrap() >= topics::ALL.len() as u64);
    let stall = client(&["stall", "--url", &url, "--seconds", "4"]);
    assert_eq!(stall["stalled_s"].as_f64(), Some(4.0));

    let code = launch.wait(Duration::from_secs(120));
    let session = session(&run);
    let report = report(&session);
    assert_eq!(code, Some(0), "{}\n{}", launch.log(), launch.out());
    assert_eq!(report["run"]["reason"], "gripped", "{}", report["run"]);
    for p in report["processes"].as_array().unwrap() {
        assert_eq!(p["restarts"].as_u64(), Some(0), "{p}");
    }
    let recorder = report["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "recorder")
        .unwrap();
    assert_eq!(recorder["usage"]["dropped"].as_u64(), Some(0), "{recorder}");
    // The garbage client sent thousands of bad messages: its complaints are logged once.
    let live_log = std::fs::read_to_string(session.join("logs/live.log")).unwrap();
    let complaints = live_log.matches("Invalid message from").count();
    assert!(
        (1..=6).contains(&complaints),
        "{complaints} complaint lines in the live log"
    );
}

/// The test's own view of what the robot does and what the viewer asked.
struct Truth {
    world: momac_harness::Sub<WorldTruth>,
    operator: momac_harness::Sub<OperatorRequest>,
    blobs: momac_harness::Sub<BlobPair>,
    statuses: momac_harness::Sub<ConfigStatus>,
    truths: Vec<WorldTruth>,
    requests: Vec<OperatorRequest>,
    pairs: Vec<BlobPair>,
    answers: Vec<ConfigStatus>,
    _process: momac_harness::Process,
}

impl Truth {
    fn new(run: &Run) -> Self {
        let process = run.process("live-test");
        Self {
            world: process.subscriber().unwrap(),
            operator: process.subscriber().unwrap(),
            blobs: process.subscriber().unwrap(),
            statuses: process.subscriber().unwrap(),
            truths: Vec::new(),
            requests: Vec::new(),
            pairs: Vec::new(),
            answers: Vec::new(),
            _process: process,
        }
    }

    fn poll(&mut self) {
        self.world.drain(|w| self.truths.push(*w));
        self.operator.drain(|r| self.requests.push(*r));
        self.blobs.drain(|b| self.pairs.push(*b));
        self.statuses.drain(|a| self.answers.push(*a));
    }

    /// Reads for `d`.
    fn watch_for(&mut self, d: Duration) {
        let until = std::time::Instant::now() + d;
        self.until(d + Duration::from_secs(5), "time to pass", |_| {
            std::time::Instant::now() >= until
        });
    }

    /// The median left-blob area of the seen pairs of frames `from..to`, px.
    fn median_left_area(&self, from: u64, to: u64) -> f64 {
        let mut a: Vec<f64> = self
            .pairs
            .iter()
            .filter(|p| (from..to).contains(&p.trace.frame_seq) && p.left.is_seen())
            .map(|p| p.left.m00)
            .collect();
        assert!(
            a.len() >= 5,
            "{} seen pairs in frames {from}..{to}",
            a.len()
        );
        a.sort_by(f64::total_cmp);
        a[a.len() / 2]
    }

    /// Reads until `until` holds (fails after `timeout`).
    fn until(&mut self, timeout: Duration, what: &str, mut until: impl FnMut(&Self) -> bool) {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            self.poll();
            if until(self) {
                return;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "timed out after {timeout:?} waiting for {what}"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

/// Runs the client on a thread while the test keeps reading world truth.
fn client_while(truth: &mut Truth, args: Vec<String>) -> serde_json::Value {
    let handle = std::thread::spawn(move || {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        client(&args)
    });
    while !handle.is_finished() {
        truth.poll();
        std::thread::sleep(Duration::from_millis(5));
    }
    truth.poll();
    handle.join().expect("client thread")
}

#[test]
fn a_viewer_with_control_stops_the_robot_in_time_and_resumes_it_to_the_grip() {
    if !python_client_available() {
        return;
    }
    let run = Run::new("live-stop");
    let port = free_port();
    let file = launch_file(&run, port, &["--allow-control"]);
    let mut truth = Truth::new(&run);
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    let url = format!("ws://127.0.0.1:{port}");
    truth.until(Duration::from_secs(60), "the platform approaching", |t| {
        t.truths
            .last()
            .is_some_and(|w| platform_speed_mm_s(w) > 40.0)
    });
    // The client connected beforehand, so that the stop goes out the moment it is asked.
    let mut caller = Command::new("python3")
        .arg(workspace().join("tests/python/foxglove_live.py"))
        .args([
            "call",
            "--url",
            &url,
            "--service",
            "/momac/stop",
            "--on-stdin",
        ])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("python3");
    let mut out = std::io::BufReader::new(caller.stdout.take().unwrap());
    let mut line = String::new();
    std::io::BufRead::read_line(&mut out, &mut line).unwrap();
    assert_eq!(line.trim(), "ready", "the client did not connect");
    truth.until(
        Duration::from_secs(10),
        "the platform still approaching",
        |t| {
            t.truths
                .last()
                .is_some_and(|w| platform_speed_mm_s(w) > 40.0)
        },
    );
    std::io::Write::write_all(caller.stdin.as_mut().unwrap(), b"go\n").unwrap();
    while caller.try_wait().unwrap().is_none() {
        truth.poll();
        std::thread::sleep(Duration::from_millis(2));
    }
    line.clear();
    std::io::BufRead::read_line(&mut out, &mut line).unwrap();
    let stop: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
    assert_eq!(stop["advertised"], true, "{stop}");
    assert_eq!(stop["ok"], true, "{stop}");
    eprintln!("/momac/stop answered: {stop}");
    let request = *truth
        .requests
        .iter()
        .find(|r| {
            r.action() == Some(OperatorAction::Stop) && r.source() == Some(RequestSource::Live)
        })
        .expect("the viewer's stop on operator/request");
    // Held a second: at rest in time, and staying at rest while control keeps commanding.
    let held_from = truth.truths.len();
    let held_until = std::time::Instant::now() + Duration::from_secs(1);
    truth.until(Duration::from_secs(5), "a second of hold", |_| {
        std::time::Instant::now() >= held_until
    });
    assert_stopped_in_time(&truth.truths, request.stamp_ns);
    let late: Vec<&WorldTruth> = truth.truths[held_from..]
        .iter()
        .filter(|w| w.stamp_ns > request.stamp_ns + 200_000_000)
        .collect();
    assert!(
        !late.is_empty() && late.iter().all(|w| at_rest(w)),
        "the robot crept while held"
    );

    // Tuning while held (the target still in view, the platform still): segment's threshold
    // lowered, seen in the next blob pairs; an out-of-range value refused with the reason; a
    // sequencer tolerance changed for good (into the effective file).
    let set = |truth: &mut Truth, assign: &[&str]| {
        let mut args = vec!["set".to_owned(), "--url".into(), url.clone()];
        args.extend(assign.iter().map(|a| (*a).to_owned()));
        client_while(truth, args)
    };
    let before_from = truth.pairs.last().map_or(0, |p| p.trace.frame_seq);
    truth.watch_for(Duration::from_millis(600));
    let lowered = set(
        &mut truth,
        &["segment.threshold=80", "sequencer.grip_dwell_ms=400.0"],
    );
    eprintln!("set: {lowered}");
    assert_eq!(lowered["answered"], true, "{lowered}");
    let values = lowered["parameters"].as_array().unwrap();
    assert!(
        values
            .iter()
            .any(|p| p["name"] == "segment.threshold" && p["value"] == 80),
        "{lowered}"
    );
    let applied = truth
        .answers
        .iter()
        .find(|a| a.key() == "segment.threshold" && a.value() == "80" && a.is_accepted())
        .copied()
        .expect("segment's answer on config/status");
    let from = applied.applied_from_frame_seq;
    assert!(from > before_from, "applied from frame {from}");
    truth.watch_for(Duration::from_millis(600));
    let (area_before, area_after) = (
        truth.median_left_area(before_from + 1, from),
        truth.median_left_area(from, u64::MAX),
    );
    eprintln!("left blob, median area: {area_before} px at threshold 200, {area_after} px at 80");
    assert!(
        area_after > area_before * 1.1,
        "{area_before} → {area_after}"
    );
    let refused = set(&mut truth, &["segment.threshold=300"]);
    assert_eq!(refused["answered"], true, "{refused}");
    assert_eq!(refused["parameters"], serde_json::json!([]), "{refused}");
    let statuses = refused["statuses"].to_string();
    assert!(
        statuses.contains("refused segment.threshold = 300"),
        "{statuses}"
    );
    let restored = set(&mut truth, &["segment.threshold=200"]);
    assert_eq!(restored["answered"], true, "{restored}");

    let resume = client_while(
        &mut truth,
        vec![
            "call".into(),
            "--url".into(),
            url.clone(),
            "--service".into(),
            "/momac/resume".into(),
        ],
    );
    assert_eq!(resume["ok"], true, "{resume}");
    let code = launch.wait(Duration::from_secs(120));
    let session = session(&run);
    let report = report(&session);
    assert_eq!(code, Some(0), "{}\n{}", launch.log(), launch.out());
    assert_eq!(report["run"]["reason"], "gripped", "{}", report["run"]);
    // The changes are in the recording, and the session keeps the effective file.
    let effective = std::fs::read_to_string(session.join("controller.effective.toml")).unwrap();
    assert!(effective.contains("grip_dwell_ms = 400.0"), "{effective}");
    assert!(effective.contains("threshold = 200"), "{effective}");
    let recording = momac_recording_file::Session::open(&session.join("recording")).unwrap();
    let mut recorded = Vec::new();
    recording
        .for_each_message(|m| {
            if m.topic == topics::CONFIG_STATUS.name {
                let j: serde_json::Value = serde_json::from_slice(m.data).unwrap();
                recorded.push((
                    j["key"].to_string(),
                    j["value"].to_string(),
                    j["accepted"].clone(),
                ));
            }
            Ok(())
        })
        .unwrap();
    let has = |key: &str, value: &str, accepted: bool| {
        recorded
            .iter()
            .any(|(k, v, a)| k.contains(key) && v.contains(value) && *a == accepted)
    };
    assert!(
        has("segment.threshold", "80", true)
            && has("segment.threshold", "300", false)
            && has("sequencer.grip_dwell_ms", "400", true),
        "{recorded:?}"
    );
}
