//! Tuning while running, end to end:
//!
//! - an owner's `Tuner` answers over real shared memory, its own keys only;
//! - `momac set` in a running pipeline (recorder, sim, capture, segment, triangulate, control
//!   under launch) changes segment's threshold — the next blob pairs take in the LED's bloom —
//!   and its minimum area — the LED is no longer seen —, triangulate's filter and control's
//!   speed, each owner saying from when; a value out of range is refused with the loader's
//!   reason; the recording holds the updates and the answers, and `momac replay --check`
//!   reproduces the tuned run bit for bit;
//! - with no run in the prefix, `momac set` says so after its timeout;
//! - the README's list of tunable keys is the table in the code.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use common::{Launch, Run, Watcher, binary, launch_files, session, wait_until, workspace};
use momac_harness::{Sub, Tuner, monotonic_ns};
use momac_recording_file::Session;
use momac_recording_schema::json::{ConfigStatusJson, ConfigUpdateJson};
use momac_recording_schema::topics;
use momac_types::config::tunable::{Owner, TUNABLE};
use momac_types::config::{Config, ConfigPaths};
use momac_types::msg::{BlobPair, ConfigStatus, ConfigUpdate, Predictor, TargetEstimate};

fn momac(run: &Run, args: &[&str]) -> Output {
    Command::new(binary("momac"))
        .current_dir(workspace())
        .args(args)
        .args(["--iox-prefix", &run.prefix])
        .arg("--iox-root")
        .arg(&run.iox_root)
        .output()
        .expect("running momac")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[test]
fn a_tuner_answers_its_own_keys_over_shared_memory() {
    let run = Run::new("tuner");
    let paths = ConfigPaths::in_dir(workspace().join("config"));
    let config = Config::load(&paths).unwrap();
    let owner = run.process("segment");
    let tuner = Tuner::open(&owner, Owner::Segment, &config, &paths.controller).unwrap();
    let client = run.process("test-client");
    let statuses: Sub<ConfigStatus> = client.subscriber().unwrap();
    let updates = client.publisher::<ConfigUpdate>().unwrap();

    for (id, key, value) in [
        (1, "prediction.method", "\"kalman\""), // triangulate's: not answered here
        (2, "segment.threshold", "300"),
        (3, "segment.threshold", "180"),
    ] {
        updates
            .publish(&ConfigUpdate::new(id, key, value, monotonic_ns()).unwrap())
            .unwrap();
    }
    let applied = wait_until(Duration::from_secs(5), "the updates", || {
        tuner.poll(41, monotonic_ns()).unwrap()
    });
    assert_eq!(applied.segment.threshold(), 180);
    let mut answers = Vec::new();
    wait_until(Duration::from_secs(5), "two statuses", || {
        statuses.drain(|s| answers.push(*s));
        (answers.len() >= 2).then_some(())
    });
    assert_eq!(answers.len(), 2, "{answers:?}");
    assert_eq!(
        (answers[0].request_id, answers[0].is_accepted()),
        (2, false)
    );
    assert!(
        answers[0]
            .reason()
            .starts_with("`segment.threshold`: must be 0..=254")
    );
    assert_eq!((answers[1].request_id, answers[1].is_accepted()), (3, true));
    assert_eq!(
        (answers[1].owner.as_str(), answers[1].applied_from_frame_seq),
        ("segment", 41)
    );
    assert!(tuner.tuning().controller_text().contains("threshold = 180"));
    drop((tuner, statuses, updates));
    owner.shutdown();
    client.shutdown();
}

/// recorder, sim, capture, segment, triangulate and control in the run's prefix: no bridge,
/// so the robot stays where it starts and the LED's image stays the same.
fn launch_file(run: &Run) -> PathBuf {
    let scenario = launch_files::static_scenario();
    let (port, scenario) = (
        run.port().display().to_string(),
        scenario.display().to_string(),
    );
    let processes = [
        launch_files::process("recorder", &[], ""),
        launch_files::process("sim", &["--port", &port, "--scenario", &scenario], ""),
        launch_files::process("segment", &[], ""),
        launch_files::process("triangulate", &[], ""),
        launch_files::process("control", &[], ""),
        launch_files::process("capture", &["--source", "sim", "--scenario", &scenario], ""),
    ]
    .concat();
    launch_files::launch_file(run, "tuning", &processes)
}

/// The frame in an answer line: `segment: segment.threshold = 250 (from frame 1234)`.
fn from_frame(stdout: &str, prefix: &str) -> u64 {
    let line = stdout
        .lines()
        .find(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("no {prefix:?} in:\n{stdout}"));
    line.rsplit_once("(from frame ")
        .and_then(|(_, n)| n.trim_end_matches(')').parse().ok())
        .unwrap_or_else(|| panic!("no frame in {line:?}"))
}

/// `n` blob pairs with a frame at or after `from_seq` that pass `keep`.
fn pairs_from(
    blobs: &Sub<BlobPair>,
    from_seq: u64,
    n: usize,
    keep: impl Fn(&BlobPair) -> bool,
) -> Vec<BlobPair> {
    let mut pairs = Vec::new();
    let end = Instant::now() + Duration::from_secs(20);
    while pairs.len() < n {
        assert!(Instant::now() < end, "{} blob pairs of {n}", pairs.len());
        blobs.drain(|p| {
            if p.trace.frame_seq >= from_seq && keep(p) {
                pairs.push(*p);
            }
        });
        std::thread::sleep(Duration::from_millis(10));
    }
    pairs
}

/// The median left-blob area of `n` seen blob pairs from frame `from_seq` on (the first
/// frames, rendered before the simulator's first world truth, show no LED).
fn median_area(blobs: &Sub<BlobPair>, from_seq: u64, n: usize) -> f64 {
    let pairs = pairs_from(blobs, from_seq, n, |p| p.left.is_seen());
    let mut areas: Vec<f64> = pairs.iter().map(|p| p.left.m00).collect();
    areas.sort_by(f64::total_cmp);
    areas[areas.len() / 2]
}

/// Every message of `topic` in the session's recording, decoded.
fn recorded<T: serde::de::DeserializeOwned>(session: &Path, topic: &str) -> Vec<T> {
    let mut out = Vec::new();
    Session::open(&session.join("recording"))
        .unwrap()
        .for_each_message(|m| {
            if m.topic == topic {
                out.push(serde_json::from_slice(m.data).unwrap());
            }
            Ok(())
        })
        .unwrap();
    out
}

#[test]
fn momac_set_retunes_a_running_pipeline_and_the_recording_replays_it() {
    let run = Run::new("tune");
    let file = launch_file(&run);
    let mut launch = Launch::start(&run, &file, &["--no-status"]);
    let watcher = Watcher::new(&run, &launch);
    watcher.ready_pid("capture");
    let probe = run.process("test-tune");
    let blobs: Sub<BlobPair> = probe.subscriber().unwrap();
    let estimates: Sub<TargetEstimate> = probe.subscriber().unwrap();
    let before = median_area(&blobs, 0, 15);

    let out = momac(
        &run,
        &[
            "set",
            "segment.threshold=80",
            "prediction.method=kalman",
            "platform.max_speed_mm_s=150",
        ],
    );
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", text(&out.stderr));
    let segment_from = from_frame(&stdout, "segment: segment.threshold = 80 (from frame ");
    let filter_from = from_frame(
        &stdout,
        "triangulate: prediction.method = \"kalman\" (from frame ",
    );
    assert!(
        stdout.contains("control: platform.max_speed_mm_s = 150 (from the next command)"),
        "{stdout}"
    );

    // The next blob pairs: more pixels above the lowered threshold (the simulated lab
    // camera saturates the LED itself, so a higher threshold would change little: its bloom
    // and blurred edge come in below); the estimates from that frame on come from the Kalman
    // filter.
    let after = median_area(&blobs, segment_from, 15);
    eprintln!("left blob area: median {before} px above threshold 200, {after} px above 80");
    assert!(after > 1.1 * before, "{before} px → {after} px");
    let predictor = wait_until(
        Duration::from_secs(10),
        "an estimate after the change",
        || {
            let mut found = None;
            estimates.drain(|e| {
                if e.trace.frame_seq >= filter_from {
                    found.get_or_insert(e.predictor);
                }
            });
            found
        },
    );
    assert_eq!(predictor, Predictor::Kalman.code());

    // A minimum area above the LED's: not seen from the next frame on.
    let out = momac(&run, &["set", "segment.min_area_px=1000"]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", text(&out.stderr));
    let unseen_from = from_frame(&stdout, "segment: segment.min_area_px = 1000 (from frame ");
    let pairs = pairs_from(&blobs, unseen_from, 10, |_| true);
    assert!(
        pairs
            .iter()
            .all(|p| !p.left.is_seen() && !p.right.is_seen()),
        "{pairs:?}"
    );

    // Out of range: refused with the loader's rule, nothing changes.
    let out = momac(&run, &["set", "segment.threshold=300"]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(2), "{stdout}{}", text(&out.stderr));
    assert!(
        stdout.starts_with("refused: `segment.threshold`: must be 0..=254 grey levels"),
        "{stdout}"
    );
    assert!(text(&out.stderr).contains("1 of 1 update(s) refused"));
    // A key no process can change while running is refused before anything is sent.
    let out = momac(&run, &["set", "segment.tracking_gate_px=32"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("not tunable while running"));

    drop((blobs, estimates));
    probe.shutdown();
    watcher.close();
    launch.stop(libc::SIGINT);
    let log = std::fs::read_to_string(session(&run).join("logs/segment.log")).unwrap();
    assert!(
        log.contains(&format!(
            "segment: tuned segment.threshold = 80 (from frame {segment_from})"
        )) && log.contains("segment: refused segment.threshold = 300: `segment.threshold`"),
        "{log}"
    );

    // The recording holds the five updates and the owners' answers ...
    let session = session(&run);
    let updates: Vec<ConfigUpdateJson> = recorded(&session, topics::CONFIG_UPDATE.name);
    assert_eq!(updates.len(), 5, "{updates:?}");
    let statuses: Vec<ConfigStatusJson> = recorded(&session, topics::CONFIG_STATUS.name);
    let threshold: Vec<_> = statuses
        .iter()
        .filter(|s| s.key == "segment.threshold")
        .map(|s| {
            (
                s.owner.as_str(),
                s.value.as_str(),
                s.accepted,
                s.applied_from_frame_seq,
            )
        })
        .collect();
    assert_eq!(
        threshold,
        [
            ("segment", "80", true, segment_from),
            ("segment", "300", false, 0)
        ]
    );
    assert_eq!(statuses.len(), 5, "{statuses:?}");
    // ... and the replay check applies them where they were applied live.
    let out = Command::new(binary("momac"))
        .current_dir(workspace())
        .args(["replay", "--check"])
        .arg(&session)
        .output()
        .unwrap();
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", text(&out.stderr));
    assert!(stdout.contains("IDENTICAL"), "{stdout}");
    assert!(
        stdout.contains(&format!("segment.threshold = 80 from frame {segment_from}")),
        "{stdout}"
    );
}

#[test]
fn momac_set_says_when_no_process_answers() {
    let run = Run::new("tune-none");
    let started = Instant::now();
    let out = momac(&run, &["set", "segment.threshold=180"]);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(
        text(&out.stderr).trim(),
        format!(
            "momac: no segment answered within 3 s: is a run going with --iox-prefix {}?",
            run.prefix
        )
    );
    assert!(started.elapsed() >= Duration::from_secs(3));
}

/// The README's table of tunable keys: its rows as `[key, owner, kind, what]`.
fn readme_rows() -> Vec<[String; 4]> {
    let readme = std::fs::read_to_string(workspace().join("README.md")).unwrap();
    let section = readme
        .split("\n## Tuning while running")
        .nth(1)
        .expect("README has a `## Tuning while running`");
    let section = section.split("\n## ").next().unwrap();
    section
        .lines()
        .filter(|l| l.starts_with("| `"))
        .map(|l| {
            let cells: Vec<&str> = l.trim_matches('|').split(" | ").map(str::trim).collect();
            [
                cells[0].trim_matches('`').to_string(),
                cells[1].to_string(),
                cells[2].replace("\\|", "|"),
                cells[3..].join(" | "),
            ]
        })
        .collect()
}

#[test]
fn the_readme_lists_the_tunable_keys() {
    let expected: Vec<[String; 4]> = TUNABLE
        .iter()
        .map(|t| {
            [
                t.key.to_string(),
                t.owner.to_string(),
                t.kind.to_string(),
                t.doc.to_string(),
            ]
        })
        .collect();
    let rows = readme_rows();
    let table: String = TUNABLE
        .iter()
        .map(|t| {
            format!(
                "| `{}` | {} | {} | {} |\n",
                t.key,
                t.owner,
                t.kind.to_string().replace('|', "\\|"),
                t.doc
            )
        })
        .collect();
    assert_eq!(rows, expected, "README.md's table should be:\n{table}");
}
