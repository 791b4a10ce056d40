//! Measures the wake-up accuracy of a periodic harness timer.
//!
//! `cargo run --release -p momac-harness --example timer_jitter -- [TICKS] [PERIOD_MS] [FIFO_PRIORITY]`
//! (default 500 ticks of 20 ms). Prints the lateness of each wake (now − due) and the spread of
//! the tick-to-tick interval, as HDR percentiles. Runs in its own iceoryx2 prefix and cleans up.

use std::time::Duration;

use hdrhistogram::Histogram;
use momac_harness::{Process, ProcessOptions, Wake, remove_prefix_files};

fn main() -> anyhow::Result<()> {
    momac_harness::init_logging();
    let mut args = std::env::args().skip(1);
    let ticks: u64 = args.next().map_or(Ok(500), |a| a.parse())?;
    let period_ms: u64 = args.next().map_or(Ok(20), |a| a.parse())?;
    let priority: Option<i32> = args.next().map(|a| a.parse()).transpose()?;
    let prefix = format!("mh_jitter_{}_", std::process::id());
    let root = std::env::temp_dir().join(format!("momac-harness-jitter-{}", std::process::id()));

    let mut opts = ProcessOptions::new("jitter").prefix(&prefix).root(&root);
    if let Some(p) = priority {
        opts = opts.priority(p);
    }
    let process = Process::start(opts)?;
    let mut late = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3)?;
    let mut interval_dev = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3)?;
    let period_ns = period_ms * 1_000_000;
    let mut lp = process.event_loop();
    let tick = lp.every(Duration::from_millis(period_ms));
    let (mut n, mut prev) = (0u64, None::<u64>);
    lp.run(|ctx, wake| {
        if wake == Wake::Timer(tick) {
            let now = ctx.now_ns();
            late.saturating_record((now - ctx.due_ns()).max(1));
            if let Some(p) = prev {
                interval_dev.saturating_record((now - p).abs_diff(period_ns).max(1));
            }
            prev = Some(now);
            n += 1;
            if n == ticks {
                ctx.stop();
            }
        }
        Ok(())
    })?;
    drop(lp);
    let q = |h: &Histogram<u64>, q: f64| h.value_at_quantile(q) as f64 / 1e3;
    println!(
        "{ticks} ticks of {period_ms} ms: lateness p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs",
        q(&late, 0.5),
        q(&late, 0.99),
        q(&late, 0.999),
        late.max() as f64 / 1e3
    );
    println!(
        "interval − period: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
        q(&interval_dev, 0.5),
        q(&interval_dev, 0.99),
        interval_dev.max() as f64 / 1e3
    );
    let took = process.shutdown();
    println!("shutdown (ports + node) took {took:?}");
    std::fs::remove_dir_all(&root).ok();
    remove_prefix_files(&prefix);
    Ok(())
}
