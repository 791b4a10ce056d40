//! `momac doctor [LAUNCH_FILE]`: before a run, checks what the run of a launch file needs on
//! this machine and says what to fix, one line each — the launch file and its binaries, every
//! process's configuration (each binary's own `--check-config`, as launch does), the
//! calibration against the cameras, the cameras themselves, the serial port, the cores, the
//! SCHED_FIFO priorities, `/dev/shm`'s room and the iceoryx2 state of the run's prefix.
//! Exit 0 only when every check passes. It starts nothing and opens neither the port nor a
//! shared-memory service; `--fix` removes dead processes' iceoryx2 leftovers.

mod port;

use std::path::{Path, PathBuf};

use anyhow::anyhow;
use momac_harness::{FIFO_NOT_PERMITTED, Failure, count_nodes, iox_config, try_fifo};
use momac_launch::launch_file::{LaunchFile, ProcessSpec, available_cores};
use momac_launch::preflight;
use momac_types::msg::{self, channel::FRAME_QOS};

/// Arguments of `momac doctor`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The launch file of the run to check (`launch/robot.toml` for the real robot).
    #[arg(default_value = "launch/sim.toml", value_name = "FILE")]
    file: PathBuf,
    /// Check this serial port instead of bridge's own (its `--port`, else serial.toml's).
    #[arg(long, value_name = "PATH")]
    port: Option<PathBuf>,
    /// The run's iceoryx2 prefix instead of the launch file's `iox_prefix`.
    #[arg(long = "iox-prefix", value_name = "PREFIX")]
    iox_prefix: Option<String>,
    /// The iceoryx2 root directory the run will be given (iceoryx2's default when absent).
    #[arg(long = "iox-root", env = "MOMAC_IOX_ROOT", value_name = "DIR")]
    iox_root: Option<PathBuf>,
    /// Remove the iceoryx2 resources dead processes left in the run's prefix.
    #[arg(long)]
    fix: bool,
}

/// One check's outcome.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Verdict {
    /// Ready, and what was found.
    Pass(String),
    /// Not ready: what is wrong and what to do.
    Fail(String),
}

/// One line of the doctor's answer.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Check {
    name: &'static str,
    verdict: Verdict,
}

fn pass(name: &'static str, detail: impl Into<String>) -> Check {
    Check {
        name,
        verdict: Verdict::Pass(detail.into()),
    }
}

fn fail(name: &'static str, detail: impl Into<String>) -> Check {
    Check {
        name,
        verdict: Verdict::Fail(detail.into()),
    }
}

/// The line a person reads for `check`.
fn line(check: &Check) -> String {
    match &check.verdict {
        Verdict::Pass(d) => format!("ok    {:<14} {d}", check.name),
        Verdict::Fail(d) => format!("FAIL  {:<14} {d}", check.name),
    }
}

/// The last line: how many failed, or that the run may start.
fn summary(checks: &[Check], file: &Path) -> String {
    let failed = checks
        .iter()
        .filter(|c| matches!(c.verdict, Verdict::Fail(_)))
        .count();
    if failed == 0 {
        format!(
            "all {} checks pass: `launch {}` has what it needs",
            checks.len(),
            file.display()
        )
    } else {
        format!(
            "{failed} of {} checks fail: fix the lines marked FAIL",
            checks.len()
        )
    }
}

pub(crate) fn run(args: &Args) -> Result<(), Failure> {
    let mut file = LaunchFile::load(&args.file).map_err(|e| Failure::Usage(anyhow!("{e}")))?;
    let mut checks = Vec::new();
    let beside = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf));
    // Cores first: resolve drops the ones this machine lacks (launch would run them unpinned).
    let cores = available_cores();
    let named: Vec<(String, usize)> = file
        .processes
        .iter()
        .filter_map(|p| p.cpu.map(|c| (p.name.clone(), c)))
        .collect();
    match file.resolve(beside.as_deref(), &cores) {
        Ok(resolved) => {
            checks.push(pass(
                "launch file",
                format!(
                    "{}: {} processes, every binary found",
                    args.file.display(),
                    file.processes.len()
                ),
            ));
            checks.push(check_configuration(&file, &resolved.binaries));
        }
        Err(e) => {
            checks.push(fail("launch file", e.to_string()));
        }
    }
    checks.push(check_cores(&named, &cores));
    checks.extend(check_calibration_and_cameras(&file.processes));
    checks.push(check_serial(&file.processes, args.port.as_deref()));
    checks.push(check_priorities(&file.processes));
    checks.push(check_shm(&file.processes));
    let prefix = args.iox_prefix.as_deref().unwrap_or(&file.run.iox_prefix);
    checks.push(check_iceoryx(prefix, args.iox_root.as_deref(), args.fix));
    for c in &checks {
        println!("{}", line(c));
    }
    let all_pass = checks.iter().all(|c| matches!(c.verdict, Verdict::Pass(_)));
    println!("{}", summary(&checks, &args.file));
    if all_pass {
        Ok(())
    } else {
        // The lines above say what; the exit code says "not ready".
        Err(Failure::Runtime(anyhow!(
            "not ready to run {}",
            args.file.display()
        )))
    }
}

/// Every momac process's configuration, checked by its own binary (`--check-config`).
fn check_configuration(file: &LaunchFile, binaries: &[PathBuf]) -> Check {
    let verdicts = preflight::check_all(file, binaries);
    let refused: Vec<String> = verdicts
        .iter()
        .filter_map(|v| v.problem.as_ref().map(|p| format!("{}: {p}", v.name)))
        .collect();
    if refused.is_empty() {
        pass(
            "configuration",
            format!(
                "every process's files validate ({})",
                verdicts
                    .iter()
                    .map(|v| v.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )
    } else {
        // Each in the words of the process's own check (file, line, key, why).
        fail("configuration", refused.join("\n                     "))
    }
}

/// The cores the launch file pins processes to exist here.
fn check_cores(named: &[(String, usize)], cores: &[usize]) -> Check {
    let missing: Vec<String> = named
        .iter()
        .filter(|(_, c)| !cores.contains(c))
        .map(|(p, c)| format!("{p} on core {c}"))
        .collect();
    if named.is_empty() {
        pass("cores", "no process is pinned")
    } else if missing.is_empty() {
        let mut used: Vec<usize> = named.iter().map(|(_, c)| *c).collect();
        used.sort_unstable();
        used.dedup();
        pass(
            "cores",
            format!("cores {used:?} named; this machine offers {cores:?}"),
        )
    } else {
        fail(
            "cores",
            format!(
                "{} named in the launch file, but this machine offers cores {cores:?} only: change those `cpu` keys (launch would run them unpinned)",
                missing.join(", ")
            ),
        )
    }
}

/// The value of `--flag` in `args` (`--flag V` or `--flag=V`).
fn arg_value<'a>(args: &'a [String], flag: &str) -> Option<&'a str> {
    let eq = format!("{flag}=");
    args.iter().enumerate().find_map(|(i, a)| {
        if a == flag {
            args.get(i + 1).map(String::as_str)
        } else {
            a.strip_prefix(&eq)
        }
    })
}

fn binary_is(spec: &ProcessSpec, name: &str) -> bool {
    Path::new(&spec.binary)
        .file_name()
        .is_some_and(|n| n == name)
}

fn config_dir(spec: &ProcessSpec) -> PathBuf {
    spec.config
        .clone()
        .unwrap_or_else(|| PathBuf::from("config"))
}

/// The serial port bridge will open, and whether it can: a simulated run's pty is sim's to
/// make; a real port must exist, be this user's to read and write, and be nobody else's.
fn check_serial(processes: &[ProcessSpec], port_override: Option<&Path>) -> Check {
    let Some(bridge) = processes.iter().find(|p| binary_is(p, "bridge")) else {
        return pass("serial port", "no bridge in this run");
    };
    let port = match port_override
        .map(Path::to_path_buf)
        .or_else(|| arg_value(&bridge.args, "--port").map(PathBuf::from))
    {
        Some(p) => p,
        None => match momac_types::config::load_serial(config_dir(bridge).join("serial.toml")) {
            Ok(s) => s.port,
            Err(e) => return fail("serial port", format!("bridge's serial.toml: {e}")),
        },
    };
    if port_override.is_none() && processes.iter().any(|p| binary_is(p, "sim")) {
        return pass(
            "serial port",
            format!(
                "{}: the simulated robot's pty, made by sim at start",
                port.display()
            ),
        );
    }
    match port::check_port(&port, Path::new("/proc")) {
        Ok(device) if device != port => pass(
            "serial port",
            format!(
                "{} ({}): readable, writable, free",
                port.display(),
                device.display()
            ),
        ),
        Ok(_) => pass(
            "serial port",
            format!("{}: readable, writable, free", port.display()),
        ),
        Err(problem) => fail("serial port", problem.explain(&port)),
    }
}

/// The calibration file, checked against the cameras when the run has them, and the cameras
/// opened at the configured size.
fn check_calibration_and_cameras(processes: &[ProcessSpec]) -> Vec<Check> {
    let cameras = processes
        .iter()
        .find(|p| binary_is(p, "capture") && arg_value(&p.args, "--source") == Some("camera"));
    let not_opened = |why: &str| match cameras {
        Some(_) => fail("cameras", format!("not opened: {why}")),
        None => pass(
            "cameras",
            "not used (capture renders or replays, or no capture)",
        ),
    };
    let Some(stage) = processes
        .iter()
        .find(|p| binary_is(p, "triangulate") || binary_is(p, "capture"))
    else {
        return vec![
            pass("calibration", "no stage of this run uses it"),
            not_opened("no stage of this run uses them"),
        ];
    };
    let rig_path = config_dir(stage).join("rig.toml");
    if !rig_path.is_file() {
        return vec![
            fail(
                "calibration",
                format!(
                    "{} is missing: calibrate the stereo pair (`momac calibrate`, README \"Bringing up a real robot\")",
                    rig_path.display()
                ),
            ),
            not_opened("no calibration to check them against"),
        ];
    }
    let rig = match momac_types::config::load_rig(&rig_path) {
        Ok(r) => r,
        Err(e) => {
            return vec![
                fail("calibration", e.to_string()),
                not_opened("no calibration to check them against"),
            ];
        }
    };
    let (w, h) = (rig.left.width_px, rig.left.height_px);
    let Some(capture) = cameras else {
        return vec![
            pass(
                "calibration",
                format!("{}: calibrated at {w}x{h}", rig_path.display()),
            ),
            not_opened(""),
        ];
    };
    let cameras_path = config_dir(capture).join("cameras.toml");
    match momac_capture::camera_file::load_cameras(&cameras_path, &rig) {
        Ok(config) => vec![
            pass(
                "calibration",
                format!(
                    "{}: calibrated at {w}x{h}, the size of {}",
                    rig_path.display(),
                    cameras_path.display()
                ),
            ),
            check_cameras(config),
        ],
        Err(e) => vec![
            fail("calibration", e.to_string()),
            not_opened("cameras.toml does not load"),
        ],
    }
}

/// Opens both cameras at the configured size and reads one frame.
fn check_cameras(config: momac_capture::camera::CameraConfig) -> Check {
    use momac_capture::camera::CameraSource;
    use momac_capture::source::StereoSource;
    let what = format!(
        "left {} and right {} at {}x{}",
        config.left, config.right, config.width_px, config.height_px
    );
    let opened = CameraSource::new(config).and_then(|mut cameras| {
        cameras.start()?;
        let g = cameras.geometry();
        let mut payload = vec![0u8; g.payload_len()];
        cameras.next_into_payload(&mut payload).map(|f| f.is_some())
    });
    match opened {
        Ok(true) => pass("cameras", format!("{what}: open, a frame from each")),
        Ok(false) => fail("cameras", format!("{what}: open, but no frame came")),
        Err(e) => fail("cameras", format!("{what}: {e}")),
    }
}

/// The SCHED_FIFO priorities the launch file asks for are permitted to this user.
fn check_priorities(processes: &[ProcessSpec]) -> Check {
    let asked: Vec<(&str, i32)> = processes
        .iter()
        .filter_map(|p| p.priority.map(|prio| (p.name.as_str(), prio)))
        .collect();
    let Some(&(_, highest)) = asked.iter().max_by_key(|(_, p)| *p) else {
        return pass("priority", "no process asks for SCHED_FIFO");
    };
    let names = asked
        .iter()
        .map(|(n, p)| format!("{n} {p}"))
        .collect::<Vec<_>>()
        .join(", ");
    match try_fifo(highest) {
        Ok(()) => pass("priority", format!("SCHED_FIFO permitted ({names})")),
        Err(e) if e.raw_os_error() == Some(libc::EPERM) => fail(
            "priority",
            format!(
                "SCHED_FIFO {highest} not permitted ({names}; {FIFO_NOT_PERMITTED}): launch would run them at normal priority"
            ),
        ),
        Err(e) => fail("priority", format!("SCHED_FIFO {highest} ({names}): {e}")),
    }
}

/// Bytes of shared memory a run preallocates, bounded above: the frame ring of one capture
/// (FRAME_QOS samples of two `width × height` mono8 images) and every state channel's samples
/// (≤ 512 B each, one publisher each; stats and heartbeats one per process).
fn shm_budget_bytes(width_px: u32, height_px: u32, processes: usize) -> u64 {
    const STATE_SAMPLE_BYTES: u64 = 512;
    let frame =
        FRAME_QOS.preallocated_samples() as u64 * 2 * u64::from(width_px) * u64::from(height_px);
    let state: u64 = msg::ALL_CHANNELS
        .iter()
        .filter(|c| c.service != msg::frame::CHANNEL.service)
        .map(|c| {
            let publishers = if [
                msg::stats::STATS_CHANNEL.service,
                msg::stats::HEARTBEAT_CHANNEL.service,
            ]
            .contains(&c.service)
            {
                processes as u64
            } else {
                1
            };
            c.qos.preallocated_samples() as u64 * STATE_SAMPLE_BYTES * publishers
        })
        .sum();
    frame + state
}

/// `/dev/shm` has room for the run, twice over (a restarted process maps its segments anew
/// before the dead one's are cleaned).
fn check_shm(processes: &[ProcessSpec]) -> Check {
    let (w, h) = processes
        .iter()
        .find(|p| binary_is(p, "triangulate") || binary_is(p, "capture"))
        .and_then(|p| momac_types::config::load_rig(config_dir(p).join("rig.toml")).ok())
        .map_or((640, 480), |r| (r.left.width_px, r.left.height_px));
    let need = 2 * shm_budget_bytes(w, h, processes.len() + 1);
    let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
    match momac_recording_file::store::free_bytes(Path::new("/dev/shm")) {
        Ok(free) if free >= need => pass(
            "shared memory",
            format!(
                "/dev/shm: {:.0} MiB free, the run needs about {:.0} MiB ({w}x{h} frames)",
                mib(free),
                mib(need)
            ),
        ),
        Ok(free) => fail(
            "shared memory",
            format!(
                "/dev/shm has {:.0} MiB free, the run needs about {:.0} MiB: remove what fills it, or enlarge it (`mount -o remount,size=512M /dev/shm`)",
                mib(free),
                mib(need)
            ),
        ),
        Err(e) => fail("shared memory", format!("/dev/shm: {e}")),
    }
}

/// Nothing of another run is in the prefix: no live node (a run going), no dead one's
/// leftovers (removed with `--fix`; launch also removes them at start).
fn check_iceoryx(prefix: &str, root: Option<&Path>, fix: bool) -> Check {
    let config = match iox_config(prefix, root) {
        Ok(c) => c,
        Err(e) => return fail("iceoryx2", format!("{e:#}")),
    };
    let (alive, mut dead) = match count_nodes(&config) {
        Ok(n) => n,
        Err(e) => return fail("iceoryx2", format!("prefix {prefix:?}: {e:#}")),
    };
    let mut fixed = String::new();
    if fix && dead > 0 {
        match momac_harness::remove_dead_nodes(&config) {
            Ok(n) => {
                fixed = format!(" (removed the leftovers of {n} dead process(es))");
                dead = dead.saturating_sub(n);
            }
            Err(e) => return fail("iceoryx2", format!("prefix {prefix:?}: --fix: {e:#}")),
        }
    }
    match (alive, dead) {
        (0, 0) => pass(
            "iceoryx2",
            format!("prefix {prefix:?}: nothing of another run{fixed}"),
        ),
        (a, _) if a > 0 => fail(
            "iceoryx2",
            format!(
                "prefix {prefix:?}: {a} live node(s): a run is going in it (`momac topic list --iox-prefix {prefix}` shows it); stop it, or give this run another iox_prefix"
            ),
        ),
        (_, d) => fail(
            "iceoryx2",
            format!(
                "prefix {prefix:?}: the leftovers of {d} dead process(es): `momac doctor --fix` removes them (launch would too, at start)"
            ),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_and_summary_say_what_to_fix() {
        let checks = vec![
            pass("cores", "no process is pinned"),
            fail("serial port", "/dev/ttyUSB0 does not exist"),
        ];
        assert_eq!(
            line(&checks[0]),
            "ok    cores          no process is pinned"
        );
        assert!(line(&checks[1]).starts_with("FAIL  serial port    /dev/ttyUSB0"));
        assert_eq!(
            summary(&checks, Path::new("launch/robot.toml")),
            "1 of 2 checks fail: fix the lines marked FAIL"
        );
        assert!(summary(&checks[..1], Path::new("x.toml")).starts_with("all 1 checks pass"));
    }

    #[test]
    fn flags_are_found_in_both_spellings() {
        let args: Vec<String> = ["--source", "camera", "--port=/dev/ttyS1", "--port"]
            .map(String::from)
            .to_vec();
        assert_eq!(arg_value(&args, "--source"), Some("camera"));
        assert_eq!(arg_value(&args, "--port"), Some("/dev/ttyS1"));
        assert_eq!(arg_value(&args, "--baud"), None);
    }

    #[test]
    fn a_missing_core_is_named_with_its_process() {
        let named = vec![("bridge".to_string(), 0), ("segment".to_string(), 7)];
        let c = check_cores(&named, &[0, 1]);
        match c.verdict {
            Verdict::Fail(d) => assert!(
                d.contains("segment on core 7") && d.contains("[0, 1]"),
                "{d}"
            ),
            Verdict::Pass(d) => panic!("passed: {d}"),
        }
        assert!(matches!(
            check_cores(&named[..1], &[0, 1]).verdict,
            Verdict::Pass(_)
        ));
    }

    #[test]
    fn the_budget_is_the_frame_ring_and_the_state_samples() {
        let vga = shm_budget_bytes(640, 480, 8);
        let ring = FRAME_QOS.preallocated_samples() as u64 * 2 * 640 * 480;
        assert!(
            vga > ring && vga < ring + 4 * 1024 * 1024,
            "{vga} vs ring {ring}"
        );
        // Four times the pixels, about four times the budget.
        let hd = shm_budget_bytes(1280, 960, 8);
        assert!(hd > 3 * vga && hd < 4 * vga, "{hd} vs {vga}");
    }

    /// Two image sequences stand in for the cameras (OpenCV's image backend): the size they
    /// deliver is checked against the configured one, as a camera's would be.
    #[cfg(feature = "opencv")]
    #[test]
    fn cameras_open_at_the_configured_size_or_say_what_they_deliver() {
        use momac_capture::camera::{CameraConfig, Device, Pacing};
        let dir = std::env::temp_dir().join(format!("momac-doctor-cams-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for side in ["left", "right"] {
            for k in 0..3 {
                let mut pgm = b"P5\n64 48\n255\n".to_vec();
                pgm.extend((0..64 * 48).map(|i| ((i + k) % 200) as u8));
                std::fs::write(dir.join(format!("{side}_{k:04}.pgm")), pgm).unwrap();
            }
        }
        let config = |w, h| CameraConfig {
            left: Device::ImageSequence(dir.join("left_%04d.pgm").display().to_string()),
            right: Device::ImageSequence(dir.join("right_%04d.pgm").display().to_string()),
            width_px: w,
            height_px: h,
            rate_hz: 30.0,
            pacing: Pacing::AsFastAsPossible,
        };
        match check_cameras(config(64, 48)).verdict {
            Verdict::Pass(d) => assert!(d.contains("a frame from each"), "{d}"),
            Verdict::Fail(d) => panic!("{d}"),
        }
        match check_cameras(config(80, 60)).verdict {
            Verdict::Fail(d) => {
                eprintln!("{d}");
                assert!(d.contains("80x60"), "{d}");
            }
            Verdict::Pass(d) => panic!("a 64x48 sequence passed as 80x60: {d}"),
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
