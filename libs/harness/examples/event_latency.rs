//! Measures publish → subscriber-handler latency through the harness (shared memory + event
//! notification + `ppoll` wake-up), between two processes' threads.
//!
//! `cargo run --release -p momac-harness --example event_latency -- [MESSAGES] [GAP_MS]`
//! (default 500 messages, 2 ms apart). The publisher stamps `Trace` stage `Control` just
//! before publishing; the subscriber's handler records `now − stamp`.

use std::sync::mpsc;
use std::time::Duration;

use hdrhistogram::Histogram;
use momac_harness::{Process, ProcessOptions, Wake, monotonic_ns, remove_prefix_files};
use momac_types::msg::{ActuatorCommand, Stage};

fn main() -> anyhow::Result<()> {
    momac_harness::init_logging();
    let mut args = std::env::args().skip(1);
    let count: u64 = args.next().map_or(Ok(500), |a| a.parse())?;
    let gap_ms: u64 = args.next().map_or(Ok(2), |a| a.parse())?;
    let prefix = format!("mh_latency_{}_", std::process::id());
    let root = std::env::temp_dir().join(format!("momac-harness-latency-{}", std::process::id()));
    let opts = |name: &str| ProcessOptions::new(name).prefix(&prefix).root(&root);
    let (sub_opts, pub_opts) = (opts("lat-sub"), opts("lat-pub"));
    let (ready_tx, ready_rx) = mpsc::channel();

    let subscriber = std::thread::spawn(move || -> anyhow::Result<Histogram<u64>> {
        let process = Process::start(sub_opts)?;
        let sub = process.subscriber::<ActuatorCommand>()?;
        let mut lp = process.event_loop();
        let token = lp.watch(&sub, Some(Duration::from_secs(2)));
        let mut h = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3)?;
        ready_tx.send(())?;
        lp.run(|ctx, wake| {
            match wake {
                Wake::Message(t) if t == token => {
                    let now = ctx.now_ns();
                    sub.drain(|m| {
                        let sent = m.trace.at(Stage::Control).unwrap_or(now);
                        h.saturating_record(now.saturating_sub(sent).max(1));
                    });
                    if h.len() >= count {
                        ctx.stop();
                    }
                }
                Wake::Deadline(_) => ctx.stop(),
                _ => {}
            }
            Ok(())
        })?;
        Ok(h)
    });

    let process = Process::start(pub_opts)?;
    let publisher = process.publisher::<ActuatorCommand>()?;
    ready_rx.recv_timeout(Duration::from_secs(5))?;
    let mut lp = process.event_loop();
    let tick = lp.every(Duration::from_millis(gap_ms));
    let mut sent = 0;
    lp.run(|ctx, wake| {
        if wake == Wake::Timer(tick) {
            let mut m = ActuatorCommand::default();
            m.trace.stamp(Stage::Control, monotonic_ns());
            publisher.publish(&m)?;
            sent += 1;
            if sent == count {
                ctx.stop();
            }
        }
        Ok(())
    })?;
    let h = subscriber.join().expect("subscriber thread")?;
    drop(lp);
    let us = |q: f64| h.value_at_quantile(q) as f64 / 1e3;
    println!(
        "{} messages {gap_ms} ms apart: publish → handler p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs",
        h.len(),
        us(0.5),
        us(0.99),
        us(0.999),
        h.max() as f64 / 1e3
    );
    drop(publisher);
    process.shutdown();
    std::fs::remove_dir_all(&root).ok();
    remove_prefix_files(&prefix);
    Ok(())
}
