//! `momac campaign` end to end: a small campaign of easy generated scenarios through the real
//! `launch` and pipeline, and the files it writes; a bad distribution file refused up front.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use common::{binary, machine, workspace};

/// Easy scenarios: static LEDs 0.8–1.2 m ahead, near the middle of the image, on a stand;
/// the robot anywhere on a 1 m square, facing anywhere.
const EASY: &str = r#"
time_limit_s = 40.0

[start]
x_mm = [-500.0, 500.0]
y_mm = [-500.0, 500.0]
heading_deg = [-180.0, 180.0]

[target]
distance_mm = [800.0, 1200.0]
bearing_deg = [-5.0, 5.0]
height_mm = [130.0, 170.0]
radius_mm = [9.0, 12.0]

[motion]
weights = { static = 1.0, line = 0.0, circle = 0.0, waypoints = 0.0 }
speed_mm_s = [5.0, 50.0]
size_mm = [100.0, 200.0]
waypoints = [2, 4]

[camera]
profiles = { default = 1.0 }
"#;

/// A scratch folder of this test, removed at the end.
struct Scratch(PathBuf);

impl Scratch {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("momac-e2e-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn momac(args: &[&str], dir: &Path) -> (Option<i32>, String, String) {
    let mut cmd = Command::new(binary("momac"));
    for (k, _) in std::env::vars_os() {
        if k.to_string_lossy().starts_with("CARGO") {
            cmd.env_remove(k);
        }
    }
    let o = cmd
        .current_dir(workspace())
        .arg("campaign")
        .args(args)
        .env("RUST_LOG", "info")
        .output()
        .expect("running momac");
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    std::fs::write(dir.join("momac.stdout"), &out).unwrap();
    (o.status.code(), out, err)
}

#[test]
fn a_six_scenario_campaign_runs_and_writes_its_page() {
    let _share = machine::Share::take();
    let scratch = Scratch::new("campaign");
    let dist = scratch.0.join("easy.toml");
    std::fs::write(&dist, EASY).unwrap();
    let out = scratch.0.join("out");
    let t0 = Instant::now();
    let (code, stdout, stderr) = momac(
        &[
            "--count",
            "6",
            // Two runs side by side (each its own prefix, pty and session): what --jobs is
            // for, and half the wall time.
            "--jobs",
            "2",
            "--seed",
            "2026",
            "--distribution",
            dist.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        &scratch.0,
    );
    let wall = t0.elapsed();
    println!("{stdout}\n{stderr}\ncampaign wall time {wall:?}");
    assert_eq!(code, Some(0), "{stdout}\n{stderr}");

    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("campaign.json")).unwrap()).unwrap();
    let entries = json["scenarios"].as_array().expect("scenarios");
    assert_eq!(entries.len(), 6, "{json:#}");
    let mut gripped = 0;
    for (i, e) in entries.iter().enumerate() {
        assert_eq!(e["index"].as_u64(), Some(i as u64));
        let outcome = e["outcome"].as_str().expect("an outcome");
        assert!(
            ["gripped", "failed", "error"].contains(&outcome),
            "{outcome}"
        );
        assert!(!e["reason"].as_str().unwrap_or_default().is_empty(), "{e}");
        assert!(e["seed"].is_u64(), "{e}");
        let file = PathBuf::from(e["file"].as_str().unwrap());
        assert!(file.is_file(), "{}", file.display());
        let p = &e["parameters"];
        let d = p["distance_mm"].as_f64().unwrap();
        assert!((800.0..=1200.0).contains(&d), "{p}");
        assert_eq!(p["motion"]["kind"], "static");
        if outcome == "gripped" {
            gripped += 1;
            let t = e["time_to_grip_s"].as_f64().expect("a time to grip");
            assert!(t > 0.0 && t < 40.0, "{e}");
            // Gripped sessions are removed (no --keep-all).
            assert!(e["session"].is_null(), "{e}");
        } else {
            // Failed sessions are kept for whoever looks into them.
            let s = PathBuf::from(e["session"].as_str().expect("a kept session"));
            assert!(s.join("report.json").is_file(), "{}", s.display());
        }
        // One progress line per scenario.
        assert!(
            stdout.contains(&format!("] #{i:03} ")),
            "no progress line for {i}:\n{stdout}"
        );
    }
    let summary = &json["summary"];
    assert_eq!(summary["scenarios"], 6);
    assert_eq!(summary["gripped"].as_u64(), Some(gripped));
    let ci = summary["grip_rate_95"].as_array().expect("an interval");
    let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
    let rate = summary["grip_rate"].as_f64().unwrap();
    assert!(lo <= rate && rate <= hi, "{summary}");
    // Easy scenarios: the loop grips them today; most must be gripped.
    assert!(gripped >= 4, "only {gripped} of 6 gripped:\n{stdout}");
    let page = std::fs::read_to_string(out.join("campaign.html")).unwrap();
    assert!(
        page.contains("Wilson") && page.contains("Time to grip"),
        "{page}"
    );
    // Nothing of the runs is left in shared memory.
    let leftovers: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("momac-iox-mc"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn a_bad_distribution_is_refused_before_anything_runs() {
    let scratch = Scratch::new("campaign-bad");
    let dist = scratch.0.join("bad.toml");
    let text = EASY.replace("height_mm = [130.0, 170.0]", "height_mm = [130.0, 900.0]");
    std::fs::write(&dist, &text).unwrap();
    let out = scratch.0.join("out");
    let (code, stdout, stderr) = momac(
        &[
            "--distribution",
            dist.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        &scratch.0,
    );
    assert_eq!(code, Some(2), "{stdout}\n{stderr}");
    let line = 1 + text[..text.find("height_mm").unwrap()]
        .matches('\n')
        .count();
    assert!(
        stderr.contains(&format!("bad.toml:{line}: `target.height_mm`")),
        "{stderr}"
    );
    assert!(!out.join("runs").exists());
}
