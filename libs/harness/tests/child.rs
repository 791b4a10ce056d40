//! The harness in a real child process (this test executable re-run with an env switch):
//! SIGTERM exits cleanly with code 0 and leaves no node; an idle process uses ~0 CPU; a
//! SIGKILLed process's node is found dead and removed; `--cpu` for a missing core warns.

mod common;

use std::io::{BufRead, BufReader, Read};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use common::Domain;
use momac_harness::{ExitReason, Process, ProcessOptions, Wake, count_nodes, remove_dead_nodes};
use momac_types::msg::{ProcessStats, WorldTruth};

const CHILD_ENV: &str = "MOMAC_HARNESS_TEST_CHILD";

/// Not a test of its own: the body of the child process. Does nothing unless the env switch is
/// set (then it never returns: it exits with the loop's verdict).
#[test]
fn child_entry() {
    let Ok(spec) = std::env::var(CHILD_ENV) else {
        return;
    };
    let mut parts = spec.splitn(3, '|');
    let (prefix, root, name) = (
        parts.next().unwrap(),
        parts.next().unwrap(),
        parts.next().unwrap(),
    );
    momac_harness::init_logging();
    let opts = ProcessOptions::new(name)
        .prefix(prefix)
        .root(root)
        .cpu(999)
        .priority(5)
        .stats_period(Duration::from_millis(500));
    let process = Process::start(opts).unwrap();
    let sub = process.subscriber::<WorldTruth>().unwrap();
    let mut lp = process.event_loop();
    lp.watch(&sub, None);
    process.ready().unwrap();
    let (policy, prio) = momac_harness::current_policy();
    println!(
        "CHILD_READY pid={} policy={policy} prio={prio}",
        std::process::id()
    );
    let exit = lp.run(|_, _| Ok(())).unwrap();
    drop(lp);
    drop(sub);
    let took = process.shutdown();
    println!(
        "CHILD_EXIT reason={exit:?} signal={:?} shutdown_us={}",
        momac_harness::termination_signal(),
        took.as_micros()
    );
    std::process::exit(if exit == ExitReason::Signal { 0 } else { 3 });
}

struct Spawned {
    child: Child,
    pid: i32,
    stdout: mpsc::Receiver<String>,
    ready_line: String,
}

fn spawn_child(domain: &Domain, name: &str) -> Spawned {
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_entry", "--nocapture", "--test-threads=1"])
        .env(
            CHILD_ENV,
            format!("{}|{}|{name}", domain.prefix, domain.root.display()),
        )
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id() as i32;
    let (tx, rx) = mpsc::channel();
    let out = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let deadline = Instant::now() + Duration::from_secs(20);
    let ready_line = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            // libtest's "test child_entry ... " has no newline: the marker may follow it.
            Ok(line) if line.contains("CHILD_READY") => {
                break line[line.find("CHILD_READY").unwrap()..].to_string();
            }
            Ok(_) => continue,
            Err(e) => panic!("child {pid} never became ready: {e}"),
        }
    };
    Spawned {
        child,
        pid,
        stdout: rx,
        ready_line,
    }
}

/// utime + stime of a process, seconds (from /proc/<pid>/stat).
fn cpu_seconds(pid: i32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let after = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: u64 = f[11].parse::<u64>().unwrap() + f[12].parse::<u64>().unwrap();
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    ticks as f64 / hz
}

fn wait_with_timeout(child: &mut Child, timeout: Duration) -> std::process::ExitStatus {
    let until = Instant::now() + timeout;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(
            Instant::now() < until,
            "child did not exit within {timeout:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn sigterm_exits_cleanly_an_idle_process_uses_no_cpu_and_no_node_is_left() {
    let domain = Domain::new("term");
    let mut c = spawn_child(&domain, "idle-child");
    println!("{}", c.ready_line);

    // An observer in the same domain reads the child's own CPU figure (getrusage, µs).
    let observer = Process::start(domain.opts("observer")).unwrap();
    let stats = observer.subscriber::<ProcessStats>().unwrap();
    let mut lp = observer.event_loop();
    let token = lp.watch(&stats, None);
    // Idle means the steady state: let the child finish starting up (its first stats report),
    // then measure over 4 s — /proc/<pid>/stat counts in 10 ms clock ticks, so a short window
    // would make one tick look like a percent.
    std::thread::sleep(Duration::from_millis(600));
    let end = lp.after(Duration::from_millis(4000));
    let cpu_before = cpu_seconds(c.pid);
    let t0 = Instant::now();
    let mut child_stats = Vec::new();
    lp.run(|ctx, wake| {
        if wake == Wake::Message(token) {
            stats.drain(|s| {
                if s.process.as_str() == "idle-child" {
                    child_stats.push(*s);
                }
            });
        } else if wake == Wake::Timer(end) {
            ctx.stop();
        }
        Ok(())
    })
    .unwrap();
    let window = t0.elapsed().as_secs_f64();
    let cpu = cpu_seconds(c.pid) - cpu_before;
    let percent = 100.0 * cpu / window;
    println!("idle child: {cpu:.3} s CPU over {window:.2} s = {percent:.2} % (/proc/<pid>/stat)");
    assert!(percent < 1.0, "idle child used {percent:.2} % CPU");
    assert!(
        child_stats.len() >= 2,
        "stats every 500 ms: {}",
        child_stats.len()
    );
    let last = child_stats.last().unwrap();
    println!(
        "idle child's own cpu_permille: {:?}",
        child_stats
            .iter()
            .map(|s| s.cpu_permille)
            .collect::<Vec<_>>()
    );
    assert_eq!(last.pid, c.pid as u32);
    assert!(last.cpu_permille < 10, "{} ‰", last.cpu_permille);
    assert_eq!(last.cpu_core, -1, "--cpu 999 does not exist: unpinned");
    drop(lp);
    drop(stats);

    let t_kill = Instant::now();
    // SAFETY: signalling our own child.
    assert_eq!(unsafe { libc::kill(c.pid, libc::SIGTERM) }, 0);
    let status = wait_with_timeout(&mut c.child, Duration::from_secs(5));
    let exit_took = t_kill.elapsed();
    let exit_line = std::iter::from_fn(|| c.stdout.recv_timeout(Duration::from_secs(1)).ok())
        .find(|l| l.contains("CHILD_EXIT"))
        .expect("child printed its exit line");
    println!("{exit_line}; SIGTERM → exit in {exit_took:?}");
    assert_eq!(status.code(), Some(0), "{exit_line}");
    assert!(
        exit_line.contains("reason=Signal signal=Some(15)"),
        "{exit_line}"
    );

    let mut stderr = String::new();
    c.child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    assert!(
        stderr.contains("--cpu 999: this machine has"),
        "warning naming the core and count: {stderr}"
    );
    // SCHED_FIFO either took (root with CAP_SYS_NICE) or was one clear warning.
    let fifo = c
        .ready_line
        .contains(&format!("policy={}", libc::SCHED_FIFO));
    assert!(
        fifo || stderr.contains("--priority 5"),
        "{} / {stderr}",
        c.ready_line
    );
    if fifo {
        assert!(c.ready_line.contains("prio=5"), "{}", c.ready_line);
    }

    drop(observer);
    assert_eq!(
        count_nodes(&domain.config()).unwrap(),
        (0, 0),
        "no node left behind"
    );
}

#[test]
fn a_killed_process_leaves_a_dead_node_that_start_removes() {
    let domain = Domain::new("kill");
    let mut c = spawn_child(&domain, "doomed");
    // SAFETY: signalling our own child.
    assert_eq!(unsafe { libc::kill(c.pid, libc::SIGKILL) }, 0);
    let status = wait_with_timeout(&mut c.child, Duration::from_secs(5));
    assert_eq!(status.code(), None, "killed by a signal");
    let config = domain.config();
    assert_eq!(
        count_nodes(&config).unwrap(),
        (0, 1),
        "the dead child's node"
    );
    let before = momac_harness::prefix_files(&domain.prefix).len();
    assert_eq!(remove_dead_nodes(&config).unwrap(), 1);
    assert_eq!(count_nodes(&config).unwrap(), (0, 0));
    let after = momac_harness::prefix_files(&domain.prefix).len();
    println!("/dev/shm objects of the prefix: {before} with the dead node, {after} after cleanup");
    assert!(after < before);
}

#[test]
fn process_start_removes_the_nodes_of_dead_processes() {
    let domain = Domain::new("restart");
    let mut c = spawn_child(&domain, "crashes");
    // SAFETY: signalling our own child.
    assert_eq!(unsafe { libc::kill(c.pid, libc::SIGKILL) }, 0);
    wait_with_timeout(&mut c.child, Duration::from_secs(5));
    assert_eq!(count_nodes(&domain.config()).unwrap(), (0, 1));
    let p = Process::start(domain.opts("crashes")).unwrap();
    assert_eq!(
        count_nodes(&domain.config()).unwrap(),
        (1, 0),
        "only the new node"
    );
    drop(p);
}

#[test]
fn sigint_also_exits_cleanly_and_signals_iceoryx2_would_swallow_keep_their_action() {
    let domain = Domain::new("sigint");
    let mut c = spawn_child(&domain, "interrupted");
    // SAFETY: signalling our own child.
    assert_eq!(unsafe { libc::kill(c.pid, libc::SIGINT) }, 0);
    let status = wait_with_timeout(&mut c.child, Duration::from_secs(5));
    assert_eq!(status.code(), Some(0));
    let exit_line = std::iter::from_fn(|| c.stdout.recv_timeout(Duration::from_secs(1)).ok())
        .find(|l| l.contains("CHILD_EXIT"))
        .expect("child printed its exit line");
    assert!(exit_line.contains("signal=Some(2)"), "{exit_line}");
    assert_eq!(count_nodes(&domain.config()).unwrap(), (0, 0));

    // iceoryx2's SignalHandler would capture (and swallow) SIGUSR1, SIGTSTP, SIGQUIT...; the
    // harness restores what the process had, so SIGUSR1 still terminates.
    let mut c = spawn_child(&domain, "usr1");
    // SAFETY: signalling our own child.
    assert_eq!(unsafe { libc::kill(c.pid, libc::SIGUSR1) }, 0);
    let status = wait_with_timeout(&mut c.child, Duration::from_secs(5));
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(status.signal(), Some(libc::SIGUSR1), "{status:?}");
    assert_eq!(remove_dead_nodes(&domain.config()).unwrap(), 1);
}
