//! The robot an experiment drives: the serial port and the protocol's PC end (the bridge
//! library's [`Port`] and [`Link`]), the command sent every control period, every telemetry
//! frame logged — and, without `--port`, the `sim` process it started and the world truth it
//! publishes. Dropping the rig stops the robot and ends the sim, whatever ended the
//! experiment.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command as ProcessCommand, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use momac_bridge::convert::law_configs;
use momac_bridge::link::{FrameKind, Link, LinkConfig, LinkEvent, LinkState};
use momac_bridge::port::Port;
use momac_harness::{Process, ProcessOptions, Sub, monotonic_ns};
use momac_protocol::{Command, LawConfig, command_flags};
use momac_types::config::ControllerConfig;
use momac_types::msg::{JointLaw, NodeTelemetry, WorldTruth};

use super::{Common, Files};

/// Servo pulses sent with every command: pitch and roll centred, fingers open (the gripper
/// takes no part in these experiments).
const SERVOS_AT_REST_US: [u16; 3] = [1500, 1500, 1000];

/// A joint reference stays this far inside the arm's end stops (physics.toml), rad.
const END_STOP_MARGIN_RAD: f64 = 0.1;

/// No telemetry for this long while the link is up: the robot is gone.
const TELEMETRY_SILENCE: Duration = Duration::from_millis(500);

/// A joint asked to move that has not come this many counts closer to its reference after
/// [`MOTION_CHECK_AFTER`] is not moving as it should: the experiment stops.
const MOTION_CHECK_COUNTS: i32 = 3;
const MOTION_CHECK_AFTER: Duration = Duration::from_secs(4);
/// A link asked to move fewer counts than this is not motion-checked.
const MOTION_CHECK_MIN_COUNTS: i32 = 10;

/// One telemetry frame as logged.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sample {
    /// Firmware time since the first frame, s.
    pub(crate) t_s: f64,
    /// Left wheel, right wheel, link 1, link 2.
    pub(crate) nodes: [NodeTelemetry; 4],
    /// The simulated joints' true angles when the frame arrived (sim only), rad.
    pub(crate) joint_rad: Option<[f64; 2]>,
}

/// The `sim` this rig started.
struct Sim {
    child: Child,
    pty_dir: PathBuf,
}

/// The robot, up and agreed.
pub(crate) struct Rig {
    port: Port,
    link: Link,
    sim: Option<Sim>,
    world: Option<Sub<WorldTruth>>,
    /// Kept for the signal handling it installed and as the world subscription's node
    /// (`None` only while dropping).
    process: Option<Process>,
    period_ns: u64,
    next_command_ns: u64,
    command: Command,
    samples: Vec<Sample>,
    first_fw_us: Option<u64>,
    last_telemetry_ns: u64,
    joint_range: [(u16, u16); 2],
    controller: ControllerConfig,
    stopped: bool,
    /// Dropped last: the domain's files go once nothing uses them.
    _domain: Domain,
}

/// The rig's own iceoryx2 domain (prefix and root): removed when dropped, on every path.
struct Domain {
    prefix: String,
    root: PathBuf,
}

impl Drop for Domain {
    fn drop(&mut self) {
        momac_harness::remove_prefix_files(&self.prefix);
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

impl Rig {
    /// Opens the robot of `common` (`--port`, or a `sim` of its own logging to
    /// `<session>/sim.log`) and does the handshake.
    pub(crate) fn open(common: &Common, files: &Files, session: &Path) -> Result<Self> {
        let pid = std::process::id();
        let domain = Domain {
            prefix: format!("exp{pid}_"),
            root: Path::new("/dev/shm").join(format!("momac-experiment-{pid}")),
        };
        std::fs::create_dir_all(&domain.root)
            .with_context(|| format!("creating {}", domain.root.display()))?;
        let process = Process::start(
            ProcessOptions::new("experiment")
                .prefix(&domain.prefix)
                .root(&domain.root),
        )?;
        let (sim, port_path, world) = match &common.port {
            Some(p) => (None, p.clone(), None),
            None => {
                let sim = start_sim(common, &domain.prefix, &domain.root, session)?;
                let port = sim.pty_dir.join("robot.tty");
                let world = process.subscriber::<WorldTruth>()?;
                (Some(sim), port, Some(world))
            }
        };
        let port = Port::open(&port_path, files.serial.baud)?;
        let link = Link::new(
            LinkConfig {
                command_timeout: files.timing.command_timeout(),
                handshake_timeout: files.serial.handshake_timeout,
            },
            &files.robot,
            &files.controller,
        );
        let mut rig = Self {
            port,
            link,
            sim,
            world,
            process: Some(process),
            period_ns: files.timing.control_period().as_nanos() as u64,
            next_command_ns: 0,
            command: Command {
                wheel_ref_counts: [0, 0],
                joint_ref_counts: [0, 0],
                servo_pulse_us: SERVOS_AT_REST_US,
                flags: 0,
            },
            samples: Vec::new(),
            first_fw_us: None,
            last_telemetry_ns: 0,
            joint_range: joint_range(files),
            controller: files.controller.clone(),
            stopped: false,
            _domain: domain,
        };
        rig.handshake()?;
        Ok(rig)
    }

    fn handshake(&mut self) -> Result<()> {
        let start = monotonic_ns();
        self.link.port_opened(start);
        let deadline = start + 10_000_000_000;
        while self.link.state() != LinkState::Up {
            if monotonic_ns() > deadline {
                bail!(
                    "{}: no answer to Hello within 10 s (is the robot on, and at serial.toml's \
                     baud?)",
                    self.port.path().display()
                );
            }
            self.pump_until(monotonic_ns() + self.period_ns)?;
        }
        self.last_telemetry_ns = monotonic_ns();
        self.next_sample()?;
        Ok(())
    }

    /// Whether world truth is available (the sim).
    pub(crate) fn has_world(&self) -> bool {
        self.world.is_some()
    }

    /// The links' references the arm's end stops allow, counts (inclusive).
    pub(crate) fn joint_range(&self) -> [(u16, u16); 2] {
        self.joint_range
    }

    /// Every telemetry frame so far.
    pub(crate) fn samples(&self) -> &[Sample] {
        &self.samples
    }

    /// The last telemetry frame (after the handshake there is one within a period).
    pub(crate) fn latest(&self) -> Option<Sample> {
        self.samples.last().copied()
    }

    /// A node's law and gains of the experiment's choosing.
    pub(crate) fn set_law(&mut self, cfg: LawConfig) -> Result<()> {
        if !self.link.set_law(cfg) {
            bail!("the link to the robot is down");
        }
        self.flush()
    }

    /// Both links on their PI (eq 6.9) with the gains of momac's controller.toml.
    pub(crate) fn set_links_pi(&mut self) -> Result<()> {
        for cfg in &law_configs(&self.controller, JointLaw::Pi)[2..] {
            self.set_law(*cfg)?;
        }
        Ok(())
    }

    /// The command sent every period from now: wheel references (back-EMF counts) and, with
    /// `joints`, the links' references (pot counts, inside [`Rig::joint_range`]); without, the
    /// arm holds where it is.
    pub(crate) fn set_command(&mut self, wheels: [i16; 2], joints: Option<[u16; 2]>) -> Result<()> {
        if let Some(j) = joints {
            for (i, (&c, &(lo, hi))) in j.iter().zip(&self.joint_range).enumerate() {
                if !(lo..=hi).contains(&c) {
                    bail!(
                        "link {} reference {c} counts is outside {lo}..={hi} (the end stops of \
                         physics.toml less {END_STOP_MARGIN_RAD} rad)",
                        i + 1
                    );
                }
            }
        }
        self.command = Command {
            wheel_ref_counts: wheels,
            joint_ref_counts: joints.unwrap_or([0, 0]),
            servo_pulse_us: SERVOS_AT_REST_US,
            flags: if joints.is_some() {
                command_flags::ARM_ACTIVE
            } else {
                0
            },
        };
        // At once, not at the next period.
        self.next_command_ns = 0;
        Ok(())
    }

    /// Runs the loop (commands out, telemetry in) for `d`.
    pub(crate) fn run_for(&mut self, d: Duration) -> Result<()> {
        self.pump_until(monotonic_ns() + d.as_nanos() as u64)
    }

    /// Runs until the next telemetry frame: it is returned.
    pub(crate) fn next_sample(&mut self) -> Result<Sample> {
        let n = self.samples.len();
        while self.samples.len() == n {
            self.pump_until(monotonic_ns() + self.period_ns / 4)?;
        }
        Ok(self.samples[n])
    }

    /// Moves the links to `refs` and waits until both are at rest within `band` counts of
    /// them: every reading of the last `still` inside the band and none more than a count from
    /// another (the PI's integral may take long for the last counts; an experiment needs the
    /// link at rest, and reads where). Fails if a link does not come closer as it should (the
    /// motion check), or is not at rest after `timeout`.
    pub(crate) fn move_links(
        &mut self,
        refs: [u16; 2],
        band: i32,
        still: Duration,
        timeout: Duration,
    ) -> Result<()> {
        self.set_command([0, 0], Some(refs))?;
        let start = Instant::now();
        let distance = |s: &Sample, i: usize| {
            (i32::from(refs[i]) - i32::from(s.nodes[2 + i].measured_counts)).abs()
        };
        let first = self.next_sample()?;
        let d0 = [distance(&first, 0), distance(&first, 1)];
        let mut checked = false;
        let mut window: std::collections::VecDeque<(Instant, [i16; 2])> = Default::default();
        loop {
            let s = self.next_sample()?;
            let d = [distance(&s, 0), distance(&s, 1)];
            let now = Instant::now();
            if d.iter().all(|&e| e <= band) {
                window.push_back((
                    now,
                    [s.nodes[2].measured_counts, s.nodes[3].measured_counts],
                ));
                while window.len() > 1 && now - window[1].0 >= still {
                    window.pop_front();
                }
                let spread_ok = (0..2).all(|i| {
                    let (lo, hi) = window.iter().fold((i16::MAX, i16::MIN), |(lo, hi), w| {
                        (lo.min(w.1[i]), hi.max(w.1[i]))
                    });
                    hi - lo <= 1
                });
                if !spread_ok {
                    // Still moving: wait for a quiet window from here.
                    window.retain(|w| w.0 == now);
                } else if now - window[0].0 >= still {
                    return Ok(());
                }
            } else {
                window.clear();
            }
            if !checked && start.elapsed() >= MOTION_CHECK_AFTER {
                checked = true;
                for i in 0..2 {
                    // Only a link asked to move: one held where it was may sag a little
                    // while its PI's integral builds up.
                    // The last counts the integral does slowly: the timeout's business.
                    if d0[i] >= MOTION_CHECK_MIN_COUNTS
                        && d[i] > band
                        && d0[i] - d[i] < MOTION_CHECK_COUNTS
                    {
                        bail!(
                            "motion check: link {} was {} counts from its reference {} and is \
                             still {} after {:.1} s (at {} counts, PWM {}): it does not move as \
                             commanded (wiring, polarity, a jammed joint?)",
                            i + 1,
                            d0[i],
                            refs[i],
                            d[i],
                            start.elapsed().as_secs_f64(),
                            s.nodes[2 + i].measured_counts,
                            s.nodes[2 + i].pwm
                        );
                    }
                }
            }
            if start.elapsed() > timeout {
                bail!(
                    "the links did not come to rest within {band} counts of {refs:?} in {:.1} s \
                     (at {:?})",
                    timeout.as_secs_f64(),
                    [s.nodes[2].measured_counts, s.nodes[3].measured_counts]
                );
            }
        }
    }

    /// Stops the robot (Stop, references zero, the arm holding) and waits for the
    /// acknowledgement. Called on every exit path (also by drop).
    pub(crate) fn stop(&mut self) -> Result<()> {
        if self.stopped {
            return Ok(());
        }
        self.stopped = true;
        self.command = Command {
            wheel_ref_counts: [0, 0],
            joint_ref_counts: [0, 0],
            servo_pulse_us: SERVOS_AT_REST_US,
            flags: 0,
        };
        if !self.link.stop_now() {
            return Ok(());
        }
        self.flush()?;
        let deadline = monotonic_ns() + 500_000_000;
        let mut acked = false;
        while !acked && monotonic_ns() < deadline {
            wait_readable(self.port.raw_fd(), Duration::from_millis(20));
            let mut buf = [0u8; 512];
            let n = self.port.read_available(&mut buf)?;
            self.link.received(&buf[..n], monotonic_ns(), &mut |e| {
                if let LinkEvent::Acked {
                    kind: FrameKind::Stop,
                    ..
                } = e
                {
                    acked = true;
                }
            });
        }
        if !acked {
            bail!("the robot did not acknowledge the Stop within 0.5 s");
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        while let Some(f) = self.link.next_frame() {
            self.port.write_frame(f.bytes())?;
            self.link.written(f.seq, monotonic_ns());
        }
        Ok(())
    }

    /// The loop until `until_ns`: the period's command, the link's timers, bytes both ways.
    fn pump_until(&mut self, until_ns: u64) -> Result<()> {
        loop {
            if momac_harness::termination_count() > 0 {
                bail!("interrupted: the robot was stopped");
            }
            if let Some(sim) = &mut self.sim
                && let Ok(Some(status)) = sim.child.try_wait()
            {
                bail!("sim exited ({status}): see sim.log in the session folder");
            }
            let now = monotonic_ns();
            let up = self.link.state() == LinkState::Up;
            if up && now >= self.next_command_ns {
                self.link.command_counts(self.command, now);
                self.next_command_ns = now + self.period_ns;
            }
            if up
                && now.saturating_sub(self.last_telemetry_ns) > TELEMETRY_SILENCE.as_nanos() as u64
            {
                bail!(
                    "no telemetry from the robot for {} ms",
                    TELEMETRY_SILENCE.as_millis()
                );
            }
            let mut events = Vec::new();
            self.link.tick(now, &mut |e| events.push(e));
            self.flush()?;
            self.handle(events)?;
            if now >= until_ns {
                return Ok(());
            }
            let wake = if up {
                until_ns.min(self.next_command_ns)
            } else {
                until_ns
            };
            wait_readable(
                self.port.raw_fd(),
                Duration::from_nanos(wake.saturating_sub(now)),
            );
            let mut buf = [0u8; 512];
            let n = self.port.read_available(&mut buf)?;
            if n > 0 {
                let mut events = Vec::new();
                self.link
                    .received(&buf[..n], monotonic_ns(), &mut |e| events.push(e));
                self.handle(events)?;
                self.flush()?;
            }
        }
    }

    fn handle(&mut self, events: Vec<LinkEvent>) -> Result<()> {
        for e in events {
            match e {
                LinkEvent::Telemetry(t) => {
                    self.last_telemetry_ns = monotonic_ns();
                    let first = *self.first_fw_us.get_or_insert(t.firmware_time_us);
                    let joint_rad = self.world.as_ref().map(|w| {
                        if let Some(truth) = w.latest() {
                            truth.joint_rad
                        } else {
                            [f64::NAN; 2]
                        }
                    });
                    // No truth yet: not a sample to fit on (never NaN downstream).
                    let joint_rad = joint_rad.filter(|q| q.iter().all(|a| a.is_finite()));
                    if self.world.is_some() && joint_rad.is_none() {
                        continue;
                    }
                    self.samples.push(Sample {
                        t_s: (t.firmware_time_us - first) as f64 * 1e-6,
                        nodes: t.nodes,
                        joint_rad,
                    });
                }
                LinkEvent::Up { .. } => self.last_telemetry_ns = monotonic_ns(),
                LinkEvent::VersionRefused { robot_version } => {
                    bail!("the robot speaks protocol version {robot_version}, momac another")
                }
                LinkEvent::RobotReset => {
                    bail!("the robot reset during the experiment (its laws are lost)")
                }
                LinkEvent::Nacked { seq, reason } => {
                    bail!("the robot refused frame {seq}: {reason:?}")
                }
                LinkEvent::WatchdogStop { silent_ns } => bail!(
                    "no command went out for {} ms: the robot stopped",
                    silent_ns / 1_000_000
                ),
                _ => {}
            }
        }
        Ok(())
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        if let Err(e) = self.stop() {
            eprintln!("experiment: stopping the robot: {e:#}");
        }
        // The sim and our own node before the domain's files (the `_domain` field, dropped
        // after this).
        drop(self.sim.take());
        self.world = None;
        drop(self.process.take());
    }
}

impl Drop for Sim {
    /// SIGTERM (its clean stop), SIGKILL if it is still there after 3 s.
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            // SAFETY: kill(2) on the pid of a child we spawned and have not reaped.
            unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
            let end = Instant::now() + Duration::from_secs(3);
            while Instant::now() < end && matches!(self.child.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.pty_dir);
    }
}

/// Sleeps until `fd` is readable, a termination signal arrives, or `timeout` passes.
fn wait_readable(fd: i32, timeout: Duration) {
    let mut fds = [
        libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        },
        libc::pollfd {
            fd: momac_harness::termination_fd(),
            events: libc::POLLIN,
            revents: 0,
        },
    ];
    let ms = timeout.as_micros().div_ceil(1000).min(1000) as i32;
    // SAFETY: `fds` is a valid array of two initialised pollfds on our stack (a negative fd
    // is ignored by poll).
    unsafe { libc::poll(fds.as_mut_ptr(), 2, ms) };
}

/// The links' references inside the end stops, counts: physics.toml's `min_rad`..`max_rad`
/// less [`END_STOP_MARGIN_RAD`], through robot.toml's pot lines.
pub(crate) fn joint_range(files: &Files) -> [(u16, u16); 2] {
    let pots = files.robot.pots();
    std::array::from_fn(|i| {
        let l = &files.physics.links[i];
        let a = pots[i].counts_exact(l.min_rad + END_STOP_MARGIN_RAD);
        let b = pots[i].counts_exact(l.max_rad - END_STOP_MARGIN_RAD);
        let (lo, hi) = (a.min(b).ceil(), a.max(b).floor());
        (lo.clamp(0.0, 1023.0) as u16, hi.clamp(0.0, 1023.0) as u16)
    })
}

/// Starts `sim` on a pty of its own in the rig's iceoryx2 domain and waits until it is ready.
fn start_sim(common: &Common, prefix: &str, iox_root: &Path, session: &Path) -> Result<Sim> {
    let exe = std::env::current_exe().context("the momac executable's path")?;
    let bin = exe.with_file_name("sim");
    if !bin.exists() {
        bail!(
            "no `sim` binary next to {} (build it: cargo build -p sim), or give --port for a \
             real robot",
            exe.display()
        );
    }
    let config = common.sim_config_dir();
    let scenario = common
        .scenario
        .clone()
        .unwrap_or_else(|| config.join("scenarios/static-1500-ahead.toml"));
    let pty_dir = std::env::temp_dir().join(format!("momac-experiment-{}", std::process::id()));
    std::fs::create_dir_all(&pty_dir).with_context(|| format!("creating {}", pty_dir.display()))?;
    let log_path = session.join("sim.log");
    let log = std::fs::File::create(&log_path)
        .with_context(|| format!("creating {}", log_path.display()))?;
    let mut cmd = ProcessCommand::new(&bin);
    cmd.arg("--port")
        .arg(pty_dir.join("robot.tty"))
        .arg("--config")
        .arg(&config)
        .arg("--scenario")
        .arg(&scenario)
        .args(["--iox-prefix", prefix])
        .arg("--iox-root")
        .arg(iox_root)
        .env("RUST_LOG", "info")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log)
        // Its own process group: a Ctrl-C at the terminal reaches momac only, which stops
        // the robot through the sim before ending it.
        .process_group(0);
    // SAFETY: prctl(2) is async-signal-safe; between fork and exec it only sets the child's
    // parent-death signal (a momac killed outright takes its sim with it).
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let child = cmd
        .spawn()
        .with_context(|| format!("starting {}", bin.display()))?;
    let mut sim = Sim { child, pty_dir };
    let end = Instant::now() + Duration::from_secs(30);
    loop {
        let text = std::fs::read_to_string(&log_path).unwrap_or_default();
        if text.contains("sim: ready") {
            return Ok(sim);
        }
        if let Ok(Some(status)) = sim.child.try_wait() {
            bail!("sim exited ({status}) before it was ready:\n{text}");
        }
        if Instant::now() > end || momac_harness::termination_count() > 0 {
            bail!("sim was not ready within 30 s:\n{text}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}
