//! The harness against real iceoryx2 shared memory: event wake-ups across threads, deadlines,
//! timers, runtime fds, stats and heartbeats, frames, `/dev/shm` use.

mod common;

use std::cell::Cell;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use common::Domain;
use momac_harness::{Deadline, ExitReason, Interest, Process, Wake, monotonic_ns, shm_bytes};
use momac_types::msg::{
    BlobPair, Heartbeat, ProcessStats, Stage, StereoFrameHeader, TargetEstimate, Trace, WorldTruth,
    estimate,
};

const GUARD: Duration = Duration::from_secs(5);

#[test]
fn a_publisher_in_another_thread_wakes_the_subscriber_with_the_exact_message() {
    let domain = Domain::new("wake");
    let (sub_opts, pub_opts) = (domain.opts("subscriber"), domain.opts("publisher"));
    let (ready_tx, ready_rx) = mpsc::channel::<()>();
    let (got_tx, got_rx) = mpsc::channel::<(TargetEstimate, u64)>();
    let (done_tx, done_rx) = mpsc::channel::<()>();

    let subscriber = std::thread::spawn(move || -> anyhow::Result<ExitReason> {
        let process = Process::start(sub_opts)?;
        let sub = process.subscriber::<TargetEstimate>()?;
        let mut lp = process.event_loop();
        let token = lp.watch(&sub, None);
        let guard = lp.after(GUARD);
        ready_tx.send(()).unwrap();
        let mut wakes = 0;
        lp.run(|ctx, wake| {
            match wake {
                Wake::Message(t) if t == token => {
                    wakes += 1;
                    if let Some(m) = sub.latest() {
                        got_tx.send((m, ctx.now_ns())).unwrap();
                        done_tx.send(()).unwrap();
                        ctx.stop();
                    }
                }
                Wake::Timer(t) if t == guard => anyhow::bail!(
                    "no message within {GUARD:?}: wakes {wakes}, counters {:?}",
                    ctx.stats().counters()
                ),
                _ => {}
            }
            Ok(())
        })
    });

    let publisher = std::thread::spawn(move || -> anyhow::Result<u64> {
        let process = Process::start(pub_opts)?;
        let publisher = process.publisher::<TargetEstimate>()?;
        ready_rx.recv_timeout(GUARD)?;
        let mut m = TargetEstimate {
            flags: estimate::flags::VALID,
            point_arm_mm: [512.5, -10.25, 3.0],
            ..TargetEstimate::default()
        };
        m.trace = Trace::for_frame(7, 1_000);
        m.trace.stamp(Stage::Triangulate, monotonic_ns());
        assert_eq!(publisher.publish(&m)?, 1, "one subscriber connected");
        assert_eq!(process.stats().counters().messages_out, 1);
        // Stay alive until it was read: a subscriber connects to a publisher lazily (on its
        // first receive), and a publisher that is gone by then takes its samples with it.
        done_rx.recv_timeout(GUARD)?;
        Ok(m.trace.at(Stage::Triangulate).unwrap())
    });

    let sent_ns = publisher.join().unwrap().unwrap();
    assert_eq!(subscriber.join().unwrap().unwrap(), ExitReason::Stopped);
    let (got, woke_ns) = got_rx.recv().unwrap();
    assert_eq!(got.point_arm_mm, [512.5, -10.25, 3.0]);
    assert_eq!(got.trace.frame_seq, 7);
    assert_eq!(got.trace.at(Stage::Triangulate), Some(sent_ns));
    let wake_us = (woke_ns - sent_ns) as f64 / 1e3;
    println!("publish → subscriber handler: {wake_us:.1} µs");
    assert!(woke_ns > sent_ns);
}

#[test]
fn a_deadline_fires_when_the_publisher_goes_silent() {
    let domain = Domain::new("deadline");
    let process = Process::start(domain.opts("deadline")).unwrap();
    let publisher = process.publisher::<WorldTruth>().unwrap();
    let sub = process.subscriber::<WorldTruth>().unwrap();
    let deadline = Duration::from_millis(60);
    let mut lp = process.event_loop();
    let watch = lp.watch(&sub, Some(deadline));
    let tick = lp.every(Duration::from_millis(10));
    let guard = lp.after(GUARD);
    let (mut sent, mut received, mut misses_while_publishing) = (0u32, 0u32, 0u32);
    let mut last_msg_ns = 0u64;
    let mut miss_after_ns = None;
    let exit = lp
        .run(|ctx, wake| {
            match wake {
                Wake::Timer(t) if t == tick => {
                    if sent < 10 {
                        sent += 1;
                        publisher.publish(&WorldTruth {
                            sim_time_ns: sent as u64,
                            ..WorldTruth::default()
                        })?;
                    } else {
                        ctx.unwatch(tick); // the publisher falls silent
                    }
                }
                Wake::Message(t) if t == watch => {
                    received += sub.drain(|_| ()) as u32;
                    last_msg_ns = ctx.now_ns();
                }
                Wake::Deadline(t) if t == watch => {
                    if sent < 10 {
                        misses_while_publishing += 1;
                    } else {
                        miss_after_ns = Some(ctx.now_ns() - last_msg_ns);
                        ctx.stop();
                    }
                }
                Wake::Timer(t) if t == guard => anyhow::bail!("no deadline within {GUARD:?}"),
                _ => {}
            }
            Ok(())
        })
        .unwrap();
    assert_eq!(exit, ExitReason::Stopped);
    assert_eq!((sent, received), (10, 10));
    assert_eq!(
        misses_while_publishing, 0,
        "10 ms traffic against a 60 ms deadline"
    );
    let silent_ns = miss_after_ns.expect("a deadline after the publisher fell silent");
    assert!(
        (59_000_000..200_000_000).contains(&silent_ns),
        "deadline fired {silent_ns} ns after the last message"
    );
    assert_eq!(sub.deadline_misses(), 1);
    assert_eq!(process.stats().counters().deadline_misses, 1);
    drop(lp);
}

#[test]
fn a_deadline_wakes_once_at_the_earliest_instant_asked_for() {
    let domain = Domain::new("deadline");
    let process = Process::start(domain.opts("deadline")).unwrap();
    let mut lp = process.event_loop();
    let start_ns = lp.now_ns();
    let mut deadline = Deadline::default();
    deadline.set(&mut lp, Some(start_ns + 200_000_000));
    // Asking again for the same instant keeps the timer; a later one never delays it.
    deadline.set(&mut lp, Some(start_ns + 200_000_000));
    deadline.bring_forward(&mut lp, Some(start_ns + 400_000_000));
    deadline.bring_forward(&mut lp, None);
    assert_eq!(deadline.due_ns(), Some(start_ns + 200_000_000));
    deadline.bring_forward(&mut lp, Some(start_ns + 30_000_000));
    assert_eq!(deadline.due_ns(), Some(start_ns + 30_000_000));
    let end = lp.after(Duration::from_millis(300));
    let mut woke_ns = Vec::new();
    lp.run(|ctx, wake| {
        match wake {
            Wake::Timer(t) if deadline.is(t) => {
                deadline.fired();
                woke_ns.push(ctx.now_ns() - start_ns);
            }
            Wake::Timer(t) if t == end => ctx.stop(),
            _ => {}
        }
        Ok(())
    })
    .unwrap();
    assert_eq!(
        woke_ns.len(),
        1,
        "one wake, at the earliest instant: {woke_ns:?}"
    );
    assert!(
        woke_ns[0] >= 30_000_000 && woke_ns[0] < 200_000_000,
        "{woke_ns:?}"
    );
    assert_eq!(deadline.due_ns(), None);
    // `set(None)` disarms.
    let soon_ns = lp.now_ns() + 1_000_000;
    deadline.set(&mut lp, Some(soon_ns));
    deadline.set(&mut lp, None);
    assert_eq!(deadline.due_ns(), None);
}

#[test]
fn a_periodic_timer_fires_at_its_period() {
    let domain = Domain::new("timer");
    let process = Process::start(domain.opts("timer")).unwrap();
    let mut lp = process.event_loop();
    let period = Duration::from_millis(20);
    let tick = lp.every(period);
    let end = lp.after(Duration::from_millis(205));
    let mut ticks = 0u32;
    let mut max_late_ns = 0u64;
    let start = Instant::now();
    lp.run(|ctx, wake| {
        if wake == Wake::Timer(tick) {
            ticks += 1;
            max_late_ns = max_late_ns.max(ctx.now_ns() - ctx.due_ns());
            ctx.stats().loop_tick(ctx.now_ns());
        } else if wake == Wake::Timer(end) {
            ctx.stop();
        }
        Ok(())
    })
    .unwrap();
    let elapsed = start.elapsed();
    println!("{ticks} ticks of 20 ms in {elapsed:?}, worst lateness {max_late_ns} ns");
    // 10 expected; loose bounds for a noisy shared VM.
    assert!((8..=11).contains(&ticks), "{ticks} ticks in {elapsed:?}");
    let period_stats = process.stats().loop_period_whole_run();
    assert_eq!(period_stats.count, ticks as u64 - 1);
    assert!(
        period_stats.p50_ns > 15_000_000 && period_stats.p50_ns < 25_000_000,
        "{period_stats:?}"
    );
}

fn pipe() -> (i32, i32) {
    let mut fds = [0; 2];
    // SAFETY: `fds` is a valid out-array for pipe(2).
    assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
    (fds[0], fds[1])
}

fn write_byte(fd: i32) {
    // SAFETY: one byte from a valid buffer to an open pipe.
    assert_eq!(unsafe { libc::write(fd, [7u8].as_ptr().cast(), 1) }, 1);
}

fn read_byte(fd: i32) -> u8 {
    let mut b = [0u8];
    // SAFETY: one byte into a valid buffer from an open pipe.
    assert_eq!(unsafe { libc::read(fd, b.as_mut_ptr().cast(), 1) }, 1);
    b[0]
}

fn close(fd: i32) {
    // SAFETY: closing an fd this test opened and no longer uses.
    unsafe { libc::close(fd) };
}

#[test]
fn fds_added_at_run_time_wake_the_loop_and_removed_ones_do_not() {
    let domain = Domain::new("fd");
    let process = Process::start(domain.opts("fd")).unwrap();
    let (r1, w1) = pipe();
    let (r2, w2) = pipe();
    let mut lp = process.event_loop();
    let start = lp.after(Duration::from_millis(10));
    let guard = lp.after(GUARD);
    let (fd1, fd2, quiet) = (Cell::new(None), Cell::new(None), Cell::new(None));
    let mut readable = Vec::new();
    let mut hangups = Vec::new();
    let exit = lp
        .run(|ctx, wake| {
            match wake {
                Wake::Timer(t) if t == start => {
                    // Watch a new fd while running, then make it readable.
                    fd1.set(Some(ctx.watch_fd(r1, Interest::Readable)));
                    write_byte(w1);
                }
                Wake::Readable(t) if Some(t) == fd1.get() => {
                    readable.push(read_byte(r1));
                    assert!(ctx.unwatch(t));
                    write_byte(w1); // no longer watched: must not wake the loop
                    // Second pipe: its writer hangs up while watched.
                    fd2.set(Some(ctx.watch_fd(r2, Interest::Readable)));
                    close(w2);
                }
                Wake::Hangup(t) if Some(t) == fd2.get() => {
                    hangups.push(t);
                    assert!(!ctx.is_watched(t), "a hung-up fd is no longer watched");
                    quiet.set(Some(ctx.after(Duration::from_millis(100))));
                }
                Wake::Timer(t) if Some(t) == quiet.get() => ctx.stop(),
                Wake::Timer(t) if t == guard => anyhow::bail!("stuck: {wake:?}"),
                other => anyhow::bail!("unexpected wake {other:?}"),
            }
            Ok(())
        })
        .unwrap();
    assert_eq!(exit, ExitReason::Stopped);
    assert_eq!(readable, vec![7], "exactly one wake from the watched fd");
    assert_eq!(hangups.len(), 1);
    for fd in [r1, w1, r2] {
        close(fd);
    }
}

#[test]
fn stats_and_heartbeats_arrive_with_name_pid_and_counters() {
    let domain = Domain::new("stats");
    let process = Process::start(domain.opts("stats-proc")).unwrap();
    let stats_sub = process.subscriber::<ProcessStats>().unwrap();
    let hb_sub = process.subscriber::<Heartbeat>().unwrap();
    let publisher = process.publisher::<WorldTruth>().unwrap();
    for _ in 0..5 {
        publisher.publish(&WorldTruth::default()).unwrap();
    }
    for ns in [1_000, 2_000, 4_000] {
        process.stats().record_stage_latency_ns(ns);
    }
    process.stats().count_error();
    process.stats().histogram("ack_rtt").record(12_345);
    process.ready().unwrap();

    let mut lp = process.event_loop();
    let stats_token = lp.watch(&stats_sub, None);
    let guard = lp.after(Duration::from_millis(2500));
    let mut got = None;
    let started = Instant::now();
    lp.run(|ctx, wake| {
        if wake == Wake::Message(stats_token) {
            got = stats_sub.latest();
            ctx.stop();
        } else if wake == Wake::Timer(guard) {
            ctx.stop();
        }
        Ok(())
    })
    .unwrap();
    let waited = started.elapsed();
    let s = got.expect("ProcessStats within 2.5 s");
    assert!(
        waited > Duration::from_millis(900),
        "first stats after {waited:?}"
    );
    assert_eq!(s.process.as_str(), "stats-proc");
    assert_eq!(s.pid, std::process::id());
    assert_eq!(s.cpu_core, -1);
    assert_eq!(s.messages_out, 5, "only the process's own messages count");
    assert_eq!(s.errors, 1);
    assert_eq!(s.stage_latency.count, 3);
    assert!(
        (3_990..=4_010).contains(&s.stage_latency.max_ns),
        "{:?}",
        s.stage_latency
    );
    assert!(s.uptime_ns >= 900_000_000 && s.uptime_ns < 3_000_000_000);
    assert!(s.cpu_permille <= 2_000, "{}", s.cpu_permille);
    assert_eq!(process.last_stats(), Some(s));
    // The interval histogram was reset; the whole-run one kept everything.
    assert_eq!(process.stats().stage_latency_whole_run().count, 3);
    assert_eq!(process.stats().named_whole_run()[0].1.count, 1);

    let mut beats = Vec::new();
    hb_sub.drain(|h| beats.push(*h));
    assert!(
        beats.len() >= 2,
        "ready heartbeat and the periodic one: {beats:?}"
    );
    for h in &beats {
        assert_eq!(h.process.as_str(), "stats-proc");
        assert_eq!(h.pid, std::process::id());
        assert_eq!(h.ready, 1);
    }
    assert!(beats.windows(2).all(|w| w[1].sequence == w[0].sequence + 1));
    assert!(
        beats[0].sequence >= 1,
        "sequence 0 was the ready = 0 heartbeat at start"
    );
}

#[test]
fn a_stereo_frame_is_written_in_place_and_latest_skips_stale_frames() {
    let domain = Domain::new("frame");
    let process = Process::start(domain.opts("frames")).unwrap();
    let frame_sub = process.frame_subscriber().unwrap();
    let frame_pub = process.frame_publisher().unwrap();
    for seq in 1..=3u64 {
        let header = StereoFrameHeader::mono8(seq, 0, 640, 480);
        let filled = frame_pub
            .publish_with(header, |h, left, right| {
                h.trace.stamp(Stage::Capture, 1_000 * seq);
                for (i, px) in left.iter_mut().enumerate() {
                    *px = (i % 640) as u8;
                }
                for (i, px) in right.iter_mut().enumerate() {
                    *px = (i / 640) as u8 ^ seq as u8;
                }
                left.len() + right.len()
            })
            .unwrap();
        assert_eq!(filled, 2 * 640 * 480);
    }
    let frame = frame_sub.latest().expect("a frame");
    assert_eq!(frame.header().sequence(), 3);
    assert_eq!(frame.header().capture_ns(), 3_000);
    assert_eq!(frame.left()[639], (639 % 256) as u8);
    assert_eq!(frame.right()[640 * 479], 479u32 as u8 ^ 3);
    assert_eq!(frame.left().len(), 640 * 480);
    drop(frame);
    // FRAME_QOS queues 2: frame 1 was overwritten by safe overflow, frame 2 skipped as stale.
    assert_eq!(frame_sub.dropped(), 1);
    assert!(frame_sub.latest().is_none());

    // A frame larger than the publisher's slice is refused, not truncated.
    let too_big = StereoFrameHeader::mono8(4, 0, 1280, 720);
    assert!(frame_pub.publish_with(too_big, |_, _, _| ()).is_err());
    // Changing the size inside `fill` is refused.
    let header = StereoFrameHeader::mono8(5, 0, 64, 48);
    let err = frame_pub
        .publish_with(header, |h, _, _| h.width_px = 32)
        .unwrap_err();
    assert!(
        format!("{err:#}").contains("changed the frame size"),
        "{err:#}"
    );
    assert!(frame_sub.latest().is_none());
}

#[test]
fn typed_ports_refuse_the_frame_channel() {
    let domain = Domain::new("refuse");
    let process = Process::start(domain.opts("refuse")).unwrap();
    let err = process.publisher::<StereoFrameHeader>().unwrap_err();
    assert!(format!("{err:#}").contains("frame_publisher"), "{err:#}");
}

#[test]
fn shared_memory_of_heartbeat_stats_and_one_state_channel_is_small() {
    let domain = Domain::new("shm");
    let process = Process::start(domain.opts("shm")).unwrap();
    let publisher = process.publisher::<WorldTruth>().unwrap();
    let sub = process.subscriber::<WorldTruth>().unwrap();
    publisher.publish(&WorldTruth::default()).unwrap();
    assert!(sub.latest().is_some());
    let (size, allocated) = shm_bytes(&domain.prefix);
    let mut files: Vec<(String, u64)> = momac_harness::prefix_files(&domain.prefix)
        .iter()
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::metadata(p).map(|m| m.len()).unwrap_or(0),
            )
        })
        .collect();
    files.sort_by_key(|f| std::cmp::Reverse(f.1));
    for (name, len) in &files {
        println!("{len:>10} B  {name}");
    }
    println!(
        "/dev/shm for heartbeat + stats + one state channel (1 pub, 1 sub): {} files, {size} B apparent, {allocated} B allocated",
        files.len()
    );
    assert!(size > 0);
    assert!(size < 1 << 20, "{size} B");

    // The frame publisher's ring: FRAME_QOS preallocates 3·(2+1)+0+1 = 10 samples of 600 KiB.
    let frames = process.frame_publisher().unwrap();
    let (with_frames, with_frames_alloc) = shm_bytes(&domain.prefix);
    let ring = with_frames - size;
    println!(
        "+ frame publisher: {ring} B apparent ({:.2} MiB), {} B allocated before any frame",
        ring as f64 / (1 << 20) as f64,
        with_frames_alloc - allocated
    );
    assert!(ring >= 10 * 2 * 640 * 480, "{ring} B");
    assert!(ring < 8 << 20, "{ring} B");
    drop(frames);
    drop((publisher, sub));
    drop(process);
    assert_eq!(
        momac_harness::remove_prefix_files(&domain.prefix),
        1,
        "only global_mgmt stays"
    );
    assert!(momac_harness::prefix_files(&domain.prefix).is_empty());
}

#[test]
fn start_order_does_not_matter_and_a_late_subscriber_gets_the_history() {
    let domain = Domain::new("order");
    let publisher_process = Process::start(domain.opts("early-pub")).unwrap();
    let publisher = publisher_process.publisher::<WorldTruth>().unwrap();
    // Nobody listens yet: STATE_QOS keeps one sample of history.
    assert_eq!(
        publisher
            .publish(&WorldTruth {
                sim_time_ns: 41,
                ..WorldTruth::default()
            })
            .unwrap(),
        0
    );
    let subscriber_process = Process::start(domain.opts("late-sub")).unwrap();
    let sub = subscriber_process.subscriber::<WorldTruth>().unwrap();
    // iceoryx2 hands the history to a new subscriber when the publisher notices it, i.e. on
    // the publisher's next send: then the history sample arrives first.
    assert!(sub.latest().is_none());
    publisher
        .publish(&WorldTruth {
            sim_time_ns: 42,
            ..WorldTruth::default()
        })
        .unwrap();
    let mut seen = Vec::new();
    sub.drain(|m| seen.push(m.sim_time_ns));
    assert_eq!(seen, vec![41, 42], "history, then the new sample");
    for t in 43..=45 {
        publisher
            .publish(&WorldTruth {
                sim_time_ns: t,
                ..WorldTruth::default()
            })
            .unwrap();
    }
    assert_eq!(sub.latest().map(|m| m.sim_time_ns), Some(45), "the newest");
    assert_eq!(sub.dropped(), 2, "43 and 44 skipped as stale");
    let c = subscriber_process.stats().counters();
    assert_eq!((c.messages_in, c.dropped), (5, 2));
    assert!(sub.latest().is_none());
}

#[test]
fn a_stage_publisher_stamps_its_stage_publishes_and_records_latency_and_ticks() {
    let domain = Domain::new("stage");
    let process = Process::start(domain.opts("segment")).unwrap();
    let sub = process.subscriber::<BlobPair>().unwrap();
    let blobs = process.stage_publisher::<BlobPair>().unwrap();
    assert_eq!(blobs.stage(), Stage::Segment);
    let sent: Vec<BlobPair> = [(1, 10_000), (2, 30_000)]
        .into_iter()
        .map(|(frame, capture_ns)| {
            let mut pair = BlobPair {
                trace: Trace::for_frame(frame, capture_ns),
                ..BlobPair::default()
            };
            assert_eq!(blobs.publish(&mut pair, capture_ns + 2_000).unwrap(), 1);
            pair
        })
        .collect();
    // The caller keeps the stamp it published.
    assert_eq!(sent[1].trace.at(Stage::Segment), Some(32_000));
    let mut got = Vec::new();
    sub.drain(|m| got.push(m.trace));
    assert_eq!(got.len(), 2);
    assert_eq!(got[0].at(Stage::Segment), Some(12_000));
    assert_eq!(got[1].frame_seq, 2);
    assert_eq!(got[1].publish_seq, 2, "published through the harness");
    let stats = process.stats();
    let latency = stats.stage_latency_whole_run();
    assert_eq!((latency.count, latency.max_ns), (2, 2_000));
    // Two outputs are two loop ticks: one period, 20 µs (HDR rounding allowed).
    let period = stats.loop_period_whole_run();
    assert_eq!(period.count, 1);
    assert!(period.max_ns.abs_diff(20_000) <= 20, "{period:?}");
    assert_eq!(stats.counters().published, 2);
}

#[test]
fn a_handler_error_ends_the_loop_with_that_error() {
    let domain = Domain::new("error");
    let process = Process::start(domain.opts("error")).unwrap();
    let mut lp = process.event_loop();
    let t = lp.after(Duration::from_millis(1));
    let err = lp
        .run(|_, wake| {
            anyhow::ensure!(wake != Wake::Timer(t), "handler failed on {wake:?}");
            Ok(())
        })
        .unwrap_err();
    assert!(
        err.to_string().contains("handler failed on Timer"),
        "{err:#}"
    );
}
