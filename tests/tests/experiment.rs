//! `momac experiment pots|bias|step` against the real `sim` binary over a real pty: each run
//! starts its own sim (private iceoryx2 prefix, root and pty) and writes its own session
//! folder. The figures are checked against what the sim was built with: a *modified* robot.toml
//! for the pots (so the fit cannot echo momac's file), the body model's breakaways and the
//! in-process identification for the bias lines, the in-process step for the step figures.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{binary, workspace};
use momac_sim::body::identify::predicted_breakaway;
use momac_sim::body::{BodyParams, IdentificationPlan, identify_bias_lines};
use momac_types::config::{
    BiasLine, ControllerConfig, RobotConfig, Source, parse_controller, parse_robot,
};

/// A session folder of the test's own, removed when dropped.
struct Out(PathBuf);

impl Out {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!(
            "momac-experiment-test-{tag}-{}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    fn session(&self) -> PathBuf {
        self.0.join("session")
    }

    fn session_file(&self, name: &str) -> String {
        let p = self.session().join(name);
        std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
    }
}

impl Drop for Out {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `momac experiment <args> --out <out>/session`, to the end.
fn experiment(out: &Out, args: &[&str]) -> Output {
    let o = Command::new(binary("momac"))
        .current_dir(workspace())
        .arg("experiment")
        .args(args)
        .arg("--out")
        .arg(out.session())
        .stdin(Stdio::null())
        .output()
        .expect("running momac experiment");
    println!(
        "momac experiment {args:?}: {}\n{}{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn assert_ok(o: &Output) {
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The session holds the raw data, the points, the table (as printed) and a plot.
fn assert_session(out: &Out, stdout: &[u8]) {
    let samples = out.session_file("samples.csv");
    let mut rows = samples.lines();
    let header = rows.next().unwrap();
    assert!(header.starts_with("t_s,left_ref,left_measured,left_pwm,left_current"));
    assert!(rows.count() > 50, "telemetry logged");
    let table = out.session_file("table.txt");
    assert!(String::from_utf8_lossy(stdout).contains(table.trim()));
    let svg = out.session_file("plot.svg");
    assert!(
        svg.starts_with("<svg") && svg.contains("<polyline"),
        "{svg}"
    );
}

/// A copy of config/ in `dir` with `edit` applied to robot.toml.
fn config_copy(dir: &Path, edit: impl Fn(String) -> String) -> PathBuf {
    let to = dir.join("sim-config");
    let from = workspace().join("config");
    let status = Command::new("cp")
        .arg("-r")
        .arg(&from)
        .arg(&to)
        .status()
        .unwrap();
    assert!(status.success());
    let robot = to.join("robot.toml");
    let text = std::fs::read_to_string(&robot).unwrap();
    let edited = edit(text.clone());
    assert_ne!(edited, text, "the edit changed robot.toml");
    std::fs::write(&robot, edited).unwrap();
    to
}

/// `text` with every line starting with one of `lines`' keys replaced by that line.
fn replace_lines(text: &str, lines: &str, key_of: impl Fn(&str) -> Option<&str>) -> String {
    let mut keyed: Vec<(&str, &str)> = lines
        .lines()
        .filter_map(|l| key_of(l).map(|k| (k, l)))
        .collect();
    text.lines()
        .map(
            |l| match keyed.iter().position(|(k, _)| key_of(l) == Some(*k)) {
                Some(i) => keyed.remove(i).1.to_owned(),
                None => l.to_owned(),
            },
        )
        .collect::<Vec<_>>()
        .join("\n")
}

/// Tolerance of the pots check: rad_per_count within 1 %, offset_rad within 0.03 rad, and
/// the angle the two lines give within 8 mrad (a count of link 1) over the readings the
/// experiment visited. Readings are whole counts (±0.5 count, ≤ 4.5 mrad on link 1) and the
/// PI leaves a link resting anywhere within its count; the offset is the line extrapolated
/// to V = 0, 300 counts and more from the readings.
#[test]
fn pots_identifies_a_modified_sims_potentiometers() {
    let out = Out::new("pots");
    let modified = [(0.0090, -2.7000), (0.0042, -3.2000)];
    let sim_config = config_copy(&out.0, |t| {
        t.replace(
            "link1 = { rad_per_count = 0.0087, offset_rad = -2.6331 }",
            "link1 = { rad_per_count = 0.0090, offset_rad = -2.7000 }",
        )
        .replace(
            "link2 = { rad_per_count = 0.0044, offset_rad = -3.3175 }",
            "link2 = { rad_per_count = 0.0042, offset_rad = -3.2000 }",
        )
    });
    let o = experiment(
        &out,
        &[
            "pots",
            "--positions",
            "3",
            "--sim-config",
            sim_config.to_str().unwrap(),
        ],
    );
    assert_ok(&o);
    assert_session(&out, &o.stdout);
    let lines = out.session_file("robot-pots.toml");
    // The lines, pasted into the shipped robot.toml, pass its own validation.
    let shipped = out_of_workspace("config/robot.toml");
    let pasted = replace_lines(&shipped, &lines, |l| {
        ["link1 = {", "link2 = {"]
            .into_iter()
            .find(|k| l.starts_with(k))
    });
    let robot = parse_robot(&Source::from_text("pasted robot.toml", pasted))
        .unwrap_or_else(|e| panic!("{e}"));
    let defaults = RobotConfig::default().pots();
    let points = out.session_file("points.csv");
    for (l, (k, b)) in modified.into_iter().enumerate() {
        let got = robot.pots()[l];
        let readings: Vec<f64> = points
            .lines()
            .skip(1)
            .filter(|r| r.starts_with(&format!("{},", l + 1)))
            .map(|r| r.split(',').nth(2).unwrap().parse().unwrap())
            .collect();
        assert_eq!(readings.len(), 3, "{points}");
        let worst = readings
            .iter()
            .map(|&v| (got.angle_rad(v) - (k * v + b)).abs())
            .fold(0.0, f64::max);
        println!(
            "link {}: identified {:.7}·V {:+.5}, the sim's {k}·V {b:+}: {:+.2} %, {:+.4} rad, \
             angle within {:.2} mrad",
            l + 1,
            got.rad_per_count,
            got.offset_rad,
            100.0 * (got.rad_per_count / k - 1.0),
            got.offset_rad - b,
            1e3 * worst
        );
        assert!((got.rad_per_count / k - 1.0).abs() < 0.01, "{got:?}");
        assert!((got.offset_rad - b).abs() < 0.03, "{got:?}");
        assert!(worst < 0.008, "{got:?}: {worst} rad");
        // Not momac's own file echoed: the defaults are well outside the tolerance.
        assert!((defaults[l].rad_per_count / k - 1.0).abs() > 0.03);
    }
}

fn out_of_workspace(path: &str) -> String {
    std::fs::read_to_string(workspace().join(path)).unwrap()
}

/// Tolerance of the bias check: every breakaway found within −2..=+20 PWM counts of the
/// body model's (`predicted_breakaway`, in the duty's direction: a ramp finds it late, the
/// duty rising while the link covers the fraction of a count the reading needs, from wherever
/// in its count it rests — slowest where the breakaway duty is small, link 2 near 625 counts;
/// identify.rs in process is −1..=+8 from a count's centre), and both
/// lines within 15 PWM counts of identify.rs's in-process lines on the same plan at its
/// positions.
#[test]
fn bias_finds_the_models_breakaways_and_the_in_process_lines() {
    let out = Out::new("bias");
    let o = experiment(&out, &["bias", "--positions", "2"]);
    assert_ok(&o);
    assert_session(&out, &o.stdout);
    let params = BodyParams::default();
    let robot = RobotConfig::default();
    let mut plan = IdentificationPlan::thesis();
    for p in &mut plan.positions_counts {
        *p = vec![p[0], *p.last().unwrap()];
    }
    let points = out.session_file("points.csv");
    let mut n = 0;
    for row in points.lines().skip(1) {
        let f: Vec<&str> = row.split(',').collect();
        let link: usize = f[0].parse::<usize>().unwrap() - 1;
        let position: f64 = f[1].parse().unwrap();
        let effort: f64 = f[3].parse().unwrap();
        let mut q = plan.other_link_rad;
        q[link] = robot.pots()[link].angle_rad(position);
        let (um, up) = predicted_breakaway(&params, &robot, link, q);
        let predicted = if f[2] == "up" { up } else { um };
        let late = (effort - predicted) * effort.signum();
        assert!(
            (-2.0..=20.0).contains(&late),
            "link {} at {position}: {effort} vs the model's {predicted:.1}",
            link + 1
        );
        n += 1;
    }
    assert_eq!(n, 8, "two positions, both ways, both links:\n{points}");
    // The lines, pasted into the shipped controller.toml, pass its own validation.
    let lines = out.session_file("controller-p-bias.toml");
    // controller.toml holds two p_bias lines, link 1's then link 2's: each replaced in turn.
    let mut new = lines.lines().filter(|l| l.starts_with("p_bias = "));
    let pasted = out_of_workspace("config/controller.toml")
        .lines()
        .map(|l| match l.starts_with("p_bias = ") {
            true => new.next().expect("two p_bias lines").to_owned(),
            false => l.to_owned(),
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert!(new.next().is_none(), "{lines}");
    let c: ControllerConfig =
        parse_controller(&Source::from_text("pasted controller.toml", pasted))
            .unwrap_or_else(|e| panic!("{e}"));
    let in_process =
        identify_bias_lines(&params, &robot, &ControllerConfig::default(), &plan).unwrap();
    let at = |l: BiasLine, c: f64| l.slope * c + l.offset;
    for (link, ip) in in_process.iter().enumerate() {
        let g = c.joints.p_bias[link];
        assert_eq!(g.kp, ControllerConfig::default().joints.p_bias[link].kp);
        for &pos in &plan.positions_counts[link] {
            let pos = f64::from(pos);
            let dm = at(g.bias_minus, pos) - at(ip.minus, pos);
            let dp = at(g.bias_plus, pos) - at(ip.plus, pos);
            println!(
                "link {} at {pos}: u- {dm:+.1}, u+ {dp:+.1} PWM counts off the in-process lines",
                link + 1
            );
            assert!(
                dm.abs() <= 15.0 && dp.abs() <= 15.0,
                "link {}: {g:?}",
                link + 1
            );
        }
    }
}

/// The `metrics.csv` rows: (rise_s, overshoot_counts, settle_s) of the serial line and of
/// the in-process body.
fn metrics(out: &Out) -> [(f64, f64, f64); 2] {
    let text = out.session_file("metrics.csv");
    let row = |source: &str| {
        let r = text
            .lines()
            .find(|l| l.starts_with(source))
            .unwrap_or_else(|| panic!("no {source} row:\n{text}"));
        let f: Vec<f64> = r
            .split(',')
            .skip(1)
            .map(|x| x.parse().unwrap_or(f64::INFINITY))
            .collect();
        (f[0], f[1], f[2])
    };
    [row("serial"), row("in_process")]
}

/// Tolerance of the step check against the in-process body (same law, gains, start): rise
/// within 40 ms (two telemetry frames) + 10 %, overshoot within 3 counts, settling within
/// 0.1 s + 20 %. A PI with far too much integral gain overshoots by more than 10 % of the
/// step.
#[test]
fn step_figures_match_the_body_and_a_hot_integral_overshoots() {
    let out = Out::new("step");
    let o = experiment(
        &out,
        &[
            "step",
            "--node",
            "link2",
            "--law",
            "pi",
            "--from",
            "540",
            "--to",
            "620",
            "--duration-s",
            "3",
        ],
    );
    assert_ok(&o);
    assert_session(&out, &o.stdout);
    let [serial, body] = metrics(&out);
    println!("serial {serial:?}, in process {body:?}");
    assert!(
        serial.0.is_finite() && serial.2.is_finite(),
        "it rises and settles"
    );
    assert!((serial.0 - body.0).abs() <= 0.04 + 0.1 * body.0);
    assert!((serial.1 - body.1).abs() <= 3.0);
    assert!((serial.2 - body.2).abs() <= 0.1 + 0.2 * body.2);
    let step = out.session_file("step.csv");
    assert!(step.lines().count() > 100, "3 s of 20 ms frames");

    let hot = Out::new("step-hot");
    let o = experiment(
        &hot,
        &[
            "step",
            "--node",
            "link2",
            "--law",
            "pi",
            "--kp",
            "3000",
            "--ki",
            "200",
            "--from",
            "540",
            "--to",
            "620",
            "--duration-s",
            "2",
        ],
    );
    assert_ok(&o);
    let [serial, body] = metrics(&hot);
    println!("hot: serial {serial:?}, in process {body:?}");
    assert!(serial.1 > 8.0, "overshoot {} counts of 80", serial.1);
    assert!((serial.1 - body.1).abs() <= 4.0);
}

/// A step outside the end stops is refused before anything moves (exit 2, naming the flag);
/// a momac without a sim beside it says how to get one; Ctrl-C stops the robot, ends the sim and leaves no shared memory or pty behind (exit 1),
/// and the telemetry up to then is written.
#[test]
fn a_bad_flag_is_refused_and_ctrl_c_stops_and_cleans_up() {
    let out = Out::new("abort");
    let o = experiment(&out, &["step", "--from", "1000"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--from 1000 is outside link 1's"));

    // A momac with no sim beside it says so (and that --port is the other way).
    let alone = out.0.join("bin");
    std::fs::create_dir_all(&alone).unwrap();
    let exe = alone.join("momac");
    if std::fs::hard_link(binary("momac"), &exe).is_err() {
        std::fs::copy(binary("momac"), &exe).unwrap();
    }
    let o = Command::new(&exe)
        .current_dir(workspace())
        .args(["experiment", "step", "--out"])
        .arg(out.0.join("no-sim"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("no `sim` binary next to") && err.contains("--port"),
        "{err}"
    );

    let log = out.0.join("stderr");
    let mut child = Command::new(binary("momac"))
        .current_dir(workspace())
        .args(["experiment", "step", "--duration-s", "30", "--out"])
        .arg(out.session())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let pid = child.id();
    let end = Instant::now() + Duration::from_secs(60);
    while !std::fs::read_to_string(&log).unwrap().contains(" → ") {
        assert!(
            Instant::now() < end,
            "{}",
            std::fs::read_to_string(&log).unwrap()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < end, "momac still running after SIGINT");
        std::thread::sleep(Duration::from_millis(20));
    };
    let text = std::fs::read_to_string(&log).unwrap();
    println!("{text}");
    assert_eq!(status.code(), Some(1), "{text}");
    assert!(
        text.contains("interrupted: the robot was stopped"),
        "{text}"
    );
    assert!(!Path::new(&format!("/dev/shm/momac-experiment-{pid}")).exists());
    assert!(
        !std::env::temp_dir()
            .join(format!("momac-experiment-{pid}"))
            .exists()
    );
    let sim_log = out.session_file("sim.log");
    assert!(sim_log.contains("sim: ready"), "{sim_log}");
    assert!(out.session_file("samples.csv").lines().count() > 10);
}

/// `--port`: momac talks to a robot it did not start (here a sim the test runs, as a real
/// robot would be) and has no world truth, so it asks for each angle on stdin; the test
/// answers like the person with the protractor, reading the angle off the sim's world truth.
/// The line comes back as the sim's robot.toml has it (the pots tolerance above).
#[test]
fn pots_on_a_port_asks_for_the_angles_on_stdin() {
    use std::io::{Read, Write};
    use std::sync::{Arc, Mutex};

    let out = Out::new("pots-port");
    let run = common::Run::new("exp-port");
    let _sim = run.sim(&[]);
    let watcher = run.process("test-protractor");
    let world = watcher
        .subscriber::<momac_types::msg::WorldTruth>()
        .unwrap();
    let mut child = Command::new(binary("momac"))
        .current_dir(workspace())
        .args(["experiment", "pots", "--positions", "2", "--port"])
        .arg(run.port())
        .arg("--out")
        .arg(out.session())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = Arc::new(Mutex::new(String::new()));
    let mut pipe = child.stderr.take().unwrap();
    let sink = stderr.clone();
    let reader = std::thread::spawn(move || {
        let mut buf = [0u8; 256];
        while let Ok(n) = pipe.read(&mut buf) {
            if n == 0 {
                break;
            }
            sink.lock()
                .unwrap()
                .push_str(&String::from_utf8_lossy(&buf[..n]));
        }
    });
    let mut stdin = child.stdin.take().unwrap();
    let prompt = ": its angle in degrees";
    let mut answered = 0;
    let end = Instant::now() + Duration::from_secs(90);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < end, "{}", stderr.lock().unwrap());
        let text = stderr.lock().unwrap().clone();
        if text.matches(prompt).count() > answered && text.trim_end().ends_with('?') {
            // "… link N is at rest at C counts: its angle in degrees (…)? "
            let (before, _) = text.rsplit_once(" is at rest at").unwrap();
            let link: usize = before[before.len() - 1..].parse::<usize>().unwrap() - 1;
            // The person takes a while to read the protractor: longer than the robot's
            // 250 ms watchdog, which momac keeps fed meanwhile.
            std::thread::sleep(Duration::from_millis(600));
            let truth = world.latest().expect("world truth");
            writeln!(stdin, "{:.4}", truth.joint_rad[link].to_degrees()).unwrap();
            answered += 1;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    reader.join().unwrap();
    let mut stdout = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    let text = stderr.lock().unwrap().clone();
    println!("{stdout}\n{text}");
    assert!(status.success(), "{text}");
    assert_eq!(answered, 4, "two positions per link");
    assert_session(&out, stdout.as_bytes());
    assert!(!out.session().join("sim.log").exists(), "no sim of its own");
    let shipped = out_of_workspace("config/robot.toml");
    let lines = out.session_file("robot-pots.toml");
    let pasted = replace_lines(&shipped, &lines, |l| {
        ["link1 = {", "link2 = {"]
            .into_iter()
            .find(|k| l.starts_with(k))
    });
    let robot = parse_robot(&Source::from_text("pasted robot.toml", pasted)).unwrap();
    for (l, want) in RobotConfig::default().pots().into_iter().enumerate() {
        let got = robot.pots()[l];
        assert!(
            (got.rad_per_count / want.rad_per_count - 1.0).abs() < 0.01,
            "{got:?}"
        );
        assert!((got.offset_rad - want.offset_rad).abs() < 0.03, "{got:?}");
    }
}
