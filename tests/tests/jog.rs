//! `momac jog` end to end: the real `sim` and `bridge` over a real pty, jog in place of
//! control. With a key file, world truth shows the vehicle driven forward and turned, and the
//! dead man bringing the wheels to rest after the last key; through a terminal (a pty of the
//! test's own, jog in a session of its own), the screen shows the help and the status, keys
//! typed drive the wheels, and quitting puts the terminal back as it was.

mod common;

use std::io::Write as _;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::machine::alone;
use common::stopping::{at_rest, braking, platform_speed_mm_s, rim_mm_s, stop_bound};
use common::{Proc, Run, launch_files, workspace};
use momac_harness::Sub;
use momac_types::msg::command::flags;
use momac_types::msg::{ActuatorCommand, Stage, WorldTruth};

/// jog's default dead man and timing.toml's control period.
const DEAD_MAN: Duration = Duration::from_millis(300);
const PERIOD: Duration = Duration::from_millis(20);

const SCENARIO: &str = "config/scenarios/manual/jog.toml";

/// sim on the jogging scenario and a bridge.
fn robot(run: &Run) -> (Proc, Proc) {
    let sim = run.sim(&["--scenario", SCENARIO]);
    let bridge = run.bridge("bridge", &[]);
    (sim, bridge)
}

/// The test as a watcher of world truth and the commands jog publishes.
struct Watcher {
    world: Sub<WorldTruth>,
    commands: Sub<ActuatorCommand>,
    truths: Vec<WorldTruth>,
    sent: Vec<ActuatorCommand>,
    _process: momac_harness::Process,
}

impl Watcher {
    fn new(run: &Run) -> Self {
        let process = run.process("test-watch");
        Self {
            world: process.subscriber().unwrap(),
            commands: process.subscriber().unwrap(),
            _process: process,
            truths: Vec::with_capacity(20_000),
            sent: Vec::with_capacity(2_000),
        }
    }

    fn poll(&mut self) {
        self.world.drain(|w| self.truths.push(*w));
        self.commands.drain(|c| self.sent.push(*c));
    }

    /// Collects until `child` exits (its code) or `timeout` passes (a panic).
    fn until_exit(&mut self, child: &mut Child, timeout: Duration) -> Option<i32> {
        let end = Instant::now() + timeout;
        loop {
            self.poll();
            if let Some(status) = child.try_wait().unwrap() {
                std::thread::sleep(Duration::from_millis(100));
                self.poll();
                return status.code();
            }
            assert!(Instant::now() < end, "jog still running after {timeout:?}");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// The Control stamp of command `sequence`.
    fn sent_ns(&self, sequence: u32) -> u64 {
        let c = self
            .sent
            .iter()
            .find(|c| c.sequence == sequence)
            .unwrap_or_else(|| panic!("no command {sequence} seen"));
        c.trace.at(Stage::Control).expect("stamped by jog")
    }

    /// World truth nearest after `ns`.
    fn truth_at(&self, ns: u64) -> &WorldTruth {
        self.truths
            .iter()
            .find(|w| w.stamp_ns >= ns)
            .unwrap_or_else(|| panic!("no world truth after {ns}"))
    }
}

fn jog_command(run: &Run, extra: &[&str]) -> Command {
    let mut cmd = Command::new(common::binary("momac"));
    cmd.current_dir(workspace())
        .arg("jog")
        .args(["--iox-prefix", &run.prefix])
        .arg("--iox-root")
        .arg(&run.iox_root)
        .args(["--stats-period-ms", "200"])
        .args(extra)
        .env_remove("MOMAC_SESSION");
    cmd
}

/// The command a key line of jog's output (`jog: key NAME at S s, from command N`) names.
fn key_commands(out: &str, name: &str) -> Vec<u32> {
    let prefix = format!("jog: key {name} at ");
    out.lines()
        .filter(|l| l.starts_with(&prefix))
        .map(|l| {
            l.split("from command ")
                .nth(1)
                .and_then(|n| n.split_whitespace().next())
                .and_then(|n| n.parse().ok())
                .unwrap_or_else(|| panic!("{l:?}"))
        })
        .collect()
}

fn heading_deg(w: &WorldTruth) -> f64 {
    w.robot_pose[2].to_degrees()
}

fn travelled_mm(a: &WorldTruth, b: &WorldTruth) -> f64 {
    (b.robot_pose[0] - a.robot_pose[0]).hypot(b.robot_pose[1] - a.robot_pose[1])
}

/// A key file: forward for 1.6 s (the speed capped at 100 mm/s after five steps), space, a
/// left turn in place for 1 s, then nothing but the dead man, and quit.
const KEYS: &str = "\
# momac jog key file: <ms since start> <key>
0 up
100 up
200 up
300 up
400 up
500 up
600 up
700 up
800 up
900 up
1000 up
1100 up
1200 up
1300 up
1400 up
1500 up
1600 space
1700 left
1800 left
1900 left
2000 left
2100 left
2200 left
2300 left
2400 left
2500 left
2600 left
2700 left
3700 x
";

/// With a key file, jog drives the simulated robot forward, then turns it left in place (world
/// truth); nothing moves before the first key; after the last key the dead man brings the
/// wheels to rest within its 300 ms, one control period and the braking.
#[test]
fn a_key_file_drives_forward_turns_and_the_dead_man_stops_the_wheels() {
    // A figure made of timing: not beside this binary's other tests.
    let _alone = alone();
    let run = Run::new("jogkeys");
    let (_sim, _bridge) = robot(&run);
    let keys = run.dir.join("keys.txt");
    std::fs::write(&keys, KEYS).unwrap();
    let mut w = Watcher::new(&run);
    let out_path = run.dir.join("jog.stdout");
    let mut child = jog_command(&run, &["--keys", keys.to_str().unwrap()])
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out_path).unwrap())
        .stderr(std::fs::File::create(run.dir.join("jog.stderr")).unwrap())
        .spawn()
        .expect("starting momac jog");
    let code = w.until_exit(&mut child, Duration::from_secs(30));
    let out = std::fs::read_to_string(&out_path).unwrap();
    let err = std::fs::read_to_string(run.dir.join("jog.stderr")).unwrap();
    assert_eq!(code, Some(0), "{out}{err}");
    assert!(out.contains("keys — up: faster forward"), "the help: {out}");

    // Commands numbered from 1, one per period; Stops until the first key.
    let first_key = key_commands(&out, "up")[0];
    assert!(
        w.sent
            .windows(2)
            .all(|p| p[1].sequence == p[0].sequence + 1)
    );
    assert_eq!(w.sent[0].sequence, 1, "the first command seen");
    assert!(
        w.sent
            .iter()
            .take_while(|c| c.sequence < first_key)
            .all(|c| c.has(flags::STOP))
    );
    assert!(
        w.sent.last().unwrap().has(flags::STOP),
        "quitting sends a Stop"
    );

    // Forward: from the first key to the space.
    let start = *w.truth_at(w.sent_ns(first_key));
    let space = *w.truth_at(w.sent_ns(key_commands(&out, "space")[0]));
    let forward = space.robot_pose[0] - start.robot_pose[0];
    println!(
        "forward: {forward:.0} mm in {:.2} s, heading {:+.2}°",
        (space.stamp_ns - start.stamp_ns) as f64 * 1e-9,
        heading_deg(&space) - heading_deg(&start)
    );
    assert!(forward > 80.0, "drove forward {forward:.0} mm");
    assert!((heading_deg(&space) - heading_deg(&start)).abs() < 3.0);
    let peak = w
        .truths
        .iter()
        .filter(|t| t.stamp_ns <= space.stamp_ns)
        .map(platform_speed_mm_s)
        .fold(0.0, f64::max);
    assert!(
        peak > 80.0 && peak < 110.0,
        "capped at max_speed_mm_s = 100: {peak:.0} mm/s"
    );

    // Turn: from the first left to the end, left (counter-clockwise) in place.
    let lefts = key_commands(&out, "left");
    let last_key_ns = w.sent_ns(*lefts.last().unwrap());
    let end = *w.truths.last().unwrap();
    let turned = heading_deg(&end) - heading_deg(w.truth_at(w.sent_ns(lefts[0])));
    let moved = travelled_mm(w.truth_at(w.sent_ns(lefts[0])), &end);
    println!("turn: {turned:+.1}° moving {moved:.0} mm");
    assert!(turned > 15.0, "turned left {turned:.1}°");
    assert!(moved < 40.0, "in place: {moved:.0} mm");

    // The dead man: the first command without a wheel speed goes out 300 ms (to a period)
    // after the last key, and the wheels are at rest within the braking an operator's Stop
    // gets (and a period: the zero reference waits for the wheel node's next cycle).
    let trip = w
        .sent
        .iter()
        .find(|c| {
            c.trace.at(Stage::Control).unwrap() > last_key_ns && c.wheel_rim_mm_s == [0.0, 0.0]
        })
        .unwrap();
    let trip_ns = trip.trace.at(Stage::Control).unwrap();
    let tripped = Duration::from_nanos(trip_ns - last_key_ns);
    assert!(
        tripped >= DEAD_MAN && tripped <= DEAD_MAN + 2 * PERIOD,
        "wheels stopped in command {} {tripped:?} after the last key",
        trip.sequence
    );
    let rim = rim_mm_s(w.truth_at(trip_ns).wheel_rad_s[1]);
    let b = braking(&w.truths, trip_ns);
    let from_key = braking(&w.truths, last_key_ns).at_rest;
    let bound = stop_bound() + PERIOD;
    println!(
        "dead man: wheels zeroed {:.0} ms after the last key (rims at {rim:.0} mm/s, turning in place), at rest {:.1} ms later (bound {:.1} ms): {:.1} ms from the last key",
        tripped.as_secs_f64() * 1e3,
        b.at_rest.as_secs_f64() * 1e3,
        bound.as_secs_f64() * 1e3,
        from_key.as_secs_f64() * 1e3,
    );
    assert!(
        rim > 40.0,
        "turning when the dead man tripped: {rim:.0} mm/s"
    );
    assert!(
        b.at_rest <= bound,
        "at rest {:?} after the trip; bound {bound:?}",
        b.at_rest
    );
    assert!(at_rest(&end));
}

/// A pty of the test's own: the master to read the screen and type on, the slave for jog.
struct Pty {
    master: OwnedFd,
    slave: OwnedFd,
}

impl Pty {
    fn open() -> Pty {
        let (mut m, mut s) = (-1, -1);
        // A wide window: the status line is cut to the terminal's width.
        let ws = libc::winsize {
            ws_row: 40,
            ws_col: 250,
            ws_xpixel: 0,
            ws_ypixel: 0,
        };
        // SAFETY: openpty writes two fds; name and termios are null (defaults), ws is valid.
        let rc =
            unsafe { libc::openpty(&mut m, &mut s, std::ptr::null_mut(), std::ptr::null(), &ws) };
        assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
        // SAFETY: openpty returned two fresh fds nobody else owns.
        unsafe {
            Pty {
                master: OwnedFd::from_raw_fd(m),
                slave: OwnedFd::from_raw_fd(s),
            }
        }
    }

    /// The slave's local flags now.
    fn lflag(&self) -> libc::tcflag_t {
        // SAFETY: a zeroed termios for tcgetattr to fill.
        let mut t: libc::termios = unsafe { std::mem::zeroed() };
        // SAFETY: the slave fd is open; t is writable.
        assert_eq!(
            unsafe { libc::tcgetattr(self.slave.as_raw_fd(), &mut t) },
            0
        );
        t.c_lflag
    }

    fn type_keys(&self, bytes: &[u8]) {
        let mut f = std::fs::File::from(self.master.try_clone().unwrap());
        f.write_all(bytes).unwrap();
    }

    /// Reads what the screen got within `wait`.
    fn read_screen(&self, screen: &mut Vec<u8>, wait: Duration) {
        let end = Instant::now() + wait;
        let mut buf = [0u8; 4096];
        while Instant::now() < end {
            let mut p = libc::pollfd {
                fd: self.master.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one valid pollfd.
            if unsafe { libc::poll(&mut p, 1, 10) } > 0 {
                // SAFETY: buf is writable for its length.
                let n = unsafe {
                    libc::read(self.master.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len())
                };
                if n <= 0 {
                    return; // the slave side closed
                }
                screen.extend_from_slice(&buf[..n as usize]);
            }
        }
    }
}

/// jog on the pty's slave, as a session leader with it as controlling terminal.
fn jog_on(run: &Run, pty: &Pty, err: &Path) -> Child {
    let slave = pty.slave.as_raw_fd();
    let mut cmd = jog_command(run, &[]);
    // SAFETY: dup-ing an open fd; each Stdio owns its copy.
    let stdio = || unsafe { Stdio::from_raw_fd(libc::dup(slave)) };
    cmd.stdin(stdio())
        .stdout(stdio())
        .stderr(std::fs::File::create(err).unwrap());
    // SAFETY: setsid and ioctl are async-signal-safe; fd 0 is the slave after the dup2s.
    unsafe {
        cmd.pre_exec(|| {
            libc::setsid();
            libc::ioctl(0, libc::TIOCSCTTY, 0);
            Ok(())
        });
    }
    cmd.spawn().expect("starting momac jog on the pty")
}

fn text(screen: &[u8]) -> String {
    String::from_utf8_lossy(screen).into_owned()
}

/// On a terminal: the help and the status line on screen, the up arrow typed drives the wheels
/// forward (world truth), `x` quits with a Stop and the terminal is cooked again.
#[test]
fn on_a_terminal_keys_drive_the_status_shows_and_quitting_restores_the_terminal() {
    let run = Run::new("jogpty");
    let (_sim, _bridge) = robot(&run);
    let pty = Pty::open();
    let cooked = pty.lflag();
    assert_ne!(cooked & libc::ICANON, 0, "a fresh pty is cooked");
    let mut w = Watcher::new(&run);
    let err: PathBuf = run.dir.join("jog.stderr");
    let mut child = jog_on(&run, &pty, &err);
    let mut screen = Vec::new();
    let end = Instant::now() + Duration::from_secs(20);
    while !text(&screen).contains("stopped: press a key | link up") {
        assert!(
            Instant::now() < end,
            "no status on screen: {:?}\n{}",
            text(&screen),
            std::fs::read_to_string(&err).unwrap_or_default()
        );
        pty.read_screen(&mut screen, Duration::from_millis(50));
        w.poll();
    }
    let s = text(&screen);
    assert!(
        s.contains("momac jog: nothing moves until you press a key"),
        "{s}"
    );
    assert!(
        s.contains("keys — up: faster forward, down: faster backward"),
        "{s}"
    );
    assert_eq!(pty.lflag() & (libc::ICANON | libc::ECHO), 0, "raw mode");
    assert!(
        w.sent.iter().all(|c| c.has(flags::STOP)),
        "nothing moves before a key"
    );

    // Up twice: 40 mm/s forward, for the dead man's 300 ms (no key follows).
    pty.type_keys(b"\x1b[A\x1b[A");
    let typed = Instant::now();
    while typed.elapsed() < Duration::from_secs(1) {
        pty.read_screen(&mut screen, Duration::from_millis(100));
        w.poll();
    }
    let s = text(&screen);
    assert!(s.contains("fwd +40/100 turn +0/80 mm/s"), "{s}");
    assert!(s.contains("| key up"), "{s}");
    assert!(s.contains("dead man: wheels stopped"), "{s}");
    let driven = w
        .sent
        .iter()
        .filter(|c| c.wheel_rim_mm_s == [40.0, 40.0])
        .count();
    println!("two up arrows: {driven} commands at 40 mm/s, then the dead man");
    assert!(
        (10..=17).contains(&driven),
        "{driven} commands at 40 mm/s: the dead man's 300 ms of 20 ms periods"
    );
    let peak = w.truths.iter().map(platform_speed_mm_s).fold(0.0, f64::max);
    assert!(peak > 20.0, "the wheels turned: {peak:.0} mm/s");

    pty.type_keys(b"x");
    let code = w.until_exit(&mut child, Duration::from_secs(10));
    pty.read_screen(&mut screen, Duration::from_millis(100));
    assert_eq!(
        code,
        Some(0),
        "{}",
        std::fs::read_to_string(&err).unwrap_or_default()
    );
    assert!(text(&screen).contains("momac jog: stopped the robot and ended"));
    assert!(w.sent.last().unwrap().has(flags::STOP));
    assert_eq!(pty.lflag(), cooked, "the terminal is back as it was");
}

/// Ctrl-C typed (raw mode makes it a key) and SIGTERM (as launch stops it) both end jog with
/// exit 0 and the terminal back as it was; no robot needed.
#[test]
fn ctrl_c_and_sigterm_restore_the_terminal() {
    let run = Run::new("jogexit");
    for how in ["ctrl-c", "sigterm"] {
        let pty = Pty::open();
        let cooked = pty.lflag();
        let err = run.dir.join(format!("jog-{how}.stderr"));
        let mut child = jog_on(&run, &pty, &err);
        let mut screen = Vec::new();
        let end = Instant::now() + Duration::from_secs(20);
        while !text(&screen).contains("robot: no telemetry") {
            assert!(Instant::now() < end, "{how}: {:?}", text(&screen));
            pty.read_screen(&mut screen, Duration::from_millis(50));
        }
        assert_eq!(pty.lflag() & libc::ICANON, 0, "{how}: raw mode");
        assert!(text(&screen).contains("link DOWN (no bridge)"), "{how}");
        match how {
            "ctrl-c" => pty.type_keys(b"\x03"),
            // SAFETY: kill(2) on our own child.
            _ => unsafe {
                libc::kill(child.id() as i32, libc::SIGTERM);
            },
        }
        let end = Instant::now() + Duration::from_secs(10);
        let status = loop {
            pty.read_screen(&mut screen, Duration::from_millis(20));
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            assert!(Instant::now() < end, "{how}: jog still running");
        };
        assert_eq!(
            status.code(),
            Some(0),
            "{how}: {}",
            std::fs::read_to_string(&err).unwrap_or_default()
        );
        assert_eq!(pty.lflag(), cooked, "{how}: the terminal is back as it was");
        pty.read_screen(&mut screen, Duration::from_millis(50));
        let why = if how == "ctrl-c" { "quit" } else { "SIGTERM" };
        assert!(
            text(&screen).contains(&format!("momac jog: stopped the robot and ended ({why})")),
            "{how}: {:?}",
            text(&screen)
        );
    }
}

/// launch with a process that has the terminal: `momac jog` (as launch/jog.toml runs it)
/// draws its help and status on launch's terminal, which shows no status table or log line of
/// launch's (they go to launch.log); its keys drive; quitting it ends the run, and launch,
/// with the terminal back, prints its report and last line there and exits 0.
#[test]
fn launch_gives_jog_the_terminal_and_quitting_jog_ends_the_run() {
    let run = Run::new("joglaunch");
    let port = run.port().display().to_string();
    let scenario = workspace().join(SCENARIO).display().to_string();
    let processes = [
        launch_files::process("sim", &["--port", &port, "--scenario", &scenario], "required = true"),
        launch_files::process("bridge", &["--port", &port], "required = true"),
        "[[process]]\nname = \"jog\"\nbinary = \"momac\"\nsubcommand = \"jog\"\nterminal = true\nrequired = true\nrestart = \"never\"\n".to_string(),
    ]
    .concat();
    let file = launch_files::launch_file(&run, "jog", &processes);
    let pty = Pty::open();
    let cooked = pty.lflag();
    let err = run.dir.join("launch.stderr");
    let mut cmd = Command::new(common::binary("launch"));
    for (k, _) in std::env::vars_os() {
        if k.to_string_lossy().starts_with("CARGO") {
            cmd.env_remove(k); // not "under cargo run": the binaries are built
        }
    }
    let slave = pty.slave.as_raw_fd();
    // SAFETY: dup-ing an open fd; each Stdio owns its copy.
    let stdio = || unsafe { Stdio::from_raw_fd(libc::dup(slave)) };
    cmd.current_dir(workspace())
        .arg(&file)
        .arg("--iox-root")
        .arg(&run.iox_root)
        .arg("--no-build")
        .env("RUST_LOG", "info")
        .stdin(stdio())
        .stdout(stdio())
        .stderr(std::fs::File::create(&err).unwrap());
    // SAFETY: setsid and ioctl are async-signal-safe; fd 0 is the slave after the dup2s.
    unsafe {
        cmd.pre_exec(|| {
            libc::setsid();
            libc::ioctl(0, libc::TIOCSCTTY, 0);
            Ok(())
        });
    }
    let mut launch = Proc::new(cmd.spawn().expect("starting launch"), err.clone());
    let mut screen = Vec::new();
    let end = Instant::now() + Duration::from_secs(60);
    while !text(&screen).contains("stopped: press a key | link up") {
        assert!(
            Instant::now() < end,
            "no jog status on launch's terminal: {:?}\n{}",
            text(&screen),
            launch.log_text()
        );
        pty.read_screen(&mut screen, Duration::from_millis(50));
    }
    pty.type_keys(b"\x1b[A");
    while !text(&screen).contains("fwd +20/100") {
        assert!(Instant::now() < end, "{:?}", text(&screen));
        pty.read_screen(&mut screen, Duration::from_millis(50));
    }
    let during = text(&screen);
    assert!(during.contains("keys — up: faster forward"), "{during}");
    assert!(
        !during.contains("status:"),
        "launch's status on the terminal: {during}"
    );
    assert!(
        !during.contains("INFO"),
        "launch's log on the terminal: {during}"
    );
    assert!(
        launch.log_text().contains("launch: jog has the terminal"),
        "{}",
        launch.log_text()
    );

    pty.type_keys(b"x");
    let code = loop {
        pty.read_screen(&mut screen, Duration::from_millis(50));
        if !launch.is_running() {
            break launch.wait_exit(Duration::from_secs(1));
        }
        assert!(
            Instant::now() < end + Duration::from_secs(30),
            "launch did not end"
        );
    };
    pty.read_screen(&mut screen, Duration::from_millis(200));
    let after = text(&screen);
    assert_eq!(code, Some(0), "{after}\n{}", launch.log_text());
    assert!(
        after.contains("ended: stopped (jog, which had the terminal, ended)"),
        "the last line on the terminal: {after}"
    );
    assert_eq!(pty.lflag(), cooked, "the terminal is back as it was");
    let session = std::fs::read_dir(run.dir.join("sessions"))
        .unwrap()
        .flatten()
        .next()
        .unwrap()
        .path();
    let log = std::fs::read_to_string(session.join("launch.log")).unwrap();
    assert!(log.contains("jog, which had the terminal, ended"), "{log}");
}

/// Link keys move the link (world truth's joint angle) and only it, the wheels stay at rest,
/// `c` closes the fingers (robot.toml's closed pulse), and the arm holds once the keys stop.
#[test]
fn link_and_finger_keys_move_the_arm_and_the_gripper() {
    let run = Run::new("jogarm");
    let (_sim, _bridge) = robot(&run);
    let mut keys: String = (0..20).map(|i| format!("{} w\n", i * 100)).collect();
    keys.push_str("2000 c\n3500 x\n");
    let path = run.dir.join("arm.txt");
    std::fs::write(&path, keys).unwrap();
    let mut w = Watcher::new(&run);
    let out_path = run.dir.join("jog.stdout");
    let mut child = jog_command(&run, &["--keys", path.to_str().unwrap()])
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out_path).unwrap())
        .stderr(std::fs::File::create(run.dir.join("jog.stderr")).unwrap())
        .spawn()
        .expect("starting momac jog");
    let code = w.until_exit(&mut child, Duration::from_secs(30));
    let out = std::fs::read_to_string(&out_path).unwrap();
    assert_eq!(code, Some(0), "{out}");
    let ws = key_commands(&out, "w");
    let first = *w.truth_at(w.sent_ns(ws[0]));
    let close_ns = w.sent_ns(key_commands(&out, "c")[0]);
    let at_close = *w.truth_at(close_ns);
    let end = *w.truths.last().unwrap();
    let raised = at_close.joint_rad[1] - first.joint_rad[1];
    let held = end.joint_rad[1] - at_close.joint_rad[1];
    println!(
        "link 2: +{raised:.3} rad for 20 w keys, {held:+.3} rad in the 1.5 s after; link 1 {:+.3} rad; fingers {:.2} → {:.2} rad",
        end.joint_rad[0] - first.joint_rad[0],
        at_close.gripper_rad[2],
        end.gripper_rad[2]
    );
    assert!(raised > 0.3, "link 2 rose {raised:.3} rad");
    assert!(held.abs() < 0.1, "link 2 holds: moved {held:.3} rad");
    assert!(
        (end.joint_rad[0] - first.joint_rad[0]).abs() < 0.05,
        "link 1 stays"
    );
    assert!(
        at_close.gripper_rad[2] > 0.3 && end.gripper_rad[2] < 0.1,
        "the fingers closed: {:.2} → {:.2} rad",
        at_close.gripper_rad[2],
        end.gripper_rad[2]
    );
    assert!(w.truths.iter().all(at_rest), "the wheels never turned");
    let c = w.sent.iter().find(|c| c.sequence == ws[0]).unwrap();
    assert!(c.has(flags::ARM_ACTIVE), "{c:?}");
}

/// jog will not command the robot beside another publisher of commands (control, a second
/// jog): it refuses to start beside one, and when one appears while it runs it sends a Stop
/// and ends (exit 1), saying why.
#[test]
fn jog_is_the_only_commander_or_none() {
    let run = Run::new("jogtwo");
    let keys = run.dir.join("keys.txt");
    std::fs::write(&keys, "0 up\n5000 x\n").unwrap();
    let spawn = |tag: &str| {
        let err = run.dir.join(format!("jog-{tag}.stderr"));
        let child = jog_command(&run, &["--keys", keys.to_str().unwrap()])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&err).unwrap())
            .spawn()
            .expect("starting momac jog");
        (child, err)
    };
    let said = |err: &Path| std::fs::read_to_string(err).unwrap_or_default();
    let why = "another process publishes momac/control/command (control, or a second jog)";

    let other = run.process("test-control");
    let control: momac_harness::Pub<ActuatorCommand> = other.publisher().unwrap();
    let (mut child, err) = spawn("beside");
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(1), "{}", said(&err));
    assert!(said(&err).contains(why), "{}", said(&err));
    drop(control);

    let mut w = Watcher::new(&run);
    let (mut child, err) = spawn("joined");
    let started = Instant::now();
    while w.sent.len() < 20 {
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "jog sends nothing"
        );
        w.poll();
        std::thread::sleep(Duration::from_millis(5));
    }
    let control: momac_harness::Pub<ActuatorCommand> = other.publisher().unwrap();
    let joined = Instant::now();
    let code = w.until_exit(&mut child, Duration::from_secs(10));
    println!(
        "jog ended {:?} after a second commander appeared",
        joined.elapsed()
    );
    assert_eq!(code, Some(1), "{}", said(&err));
    assert!(said(&err).contains(why), "{}", said(&err));
    assert!(
        w.sent.last().unwrap().has(flags::STOP),
        "its last command is a Stop"
    );
    drop(control);
}
