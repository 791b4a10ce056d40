//! `momac stop` / `momac resume`: the operator's request from a terminal. Publishes an
//! `operator/request` in the run's iceoryx2 prefix, then waits until bridge's telemetry shows
//! the hold set (stop) or cleared (resume), and says how long that took.
//!
//! The request's publisher lives until then and sends the same request again every
//! [`REPEAT`]: iceoryx2 hands a publisher's history (the channel keeps one request) to a
//! subscriber that connected since only when the publisher sends, so a bridge that
//! (re)starts meanwhile gets it too. bridge ignores the repeats of a request it obeyed (not
//! newer than the one in force).

use std::time::Duration;

use anyhow::anyhow;
use momac_harness::{Failure, Process, Wake, monotonic_ns};
use momac_types::display::ns_ms_or_secs;
use momac_types::msg::{OperatorAction, OperatorRequest, RequestSource, RobotTelemetry};

/// How often the request is sent again while unacknowledged.
pub(crate) const REPEAT: Duration = Duration::from_millis(100);

/// Arguments of `momac stop` and `momac resume`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    #[command(flatten)]
    domain: crate::domain::Domain,
    /// How long to wait for bridge's telemetry to show the request obeyed, s.
    #[arg(long, default_value = "2", value_name = "S", value_parser = positive_seconds)]
    timeout: Duration,
}

/// A positive, finite number of seconds.
pub(crate) fn positive_seconds(s: &str) -> Result<Duration, String> {
    let v: f64 = s.parse().map_err(|e| format!("{s:?}: {e}"))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(format!("{s:?}: must be a positive number of seconds"));
    }
    Duration::try_from_secs_f64(v).map_err(|e| format!("{s:?}: {e}"))
}

/// Whether telemetry `t` shows `action` obeyed, for a request asked at `stamp_ns`: a frame
/// bridge received after the request, with the hold set (Stop) or clear (Resume).
pub(crate) fn acknowledges(action: OperatorAction, stamp_ns: u64, t: &RobotTelemetry) -> bool {
    t.received_ns >= stamp_ns && t.is_operator_hold() == (action == OperatorAction::Stop)
}

/// What the terminal says once bridge's telemetry shows the request obeyed `after_ns` after it
/// was asked.
pub(crate) fn acknowledged(action: OperatorAction, after_ns: u64) -> String {
    let what = match action {
        OperatorAction::Stop => "bridge holds the robot stopped",
        OperatorAction::Resume => "bridge lets control drive the robot again",
    };
    format!(
        "{what} (telemetry {} after the request)",
        ns_ms_or_secs(after_ns)
    )
}

/// Why waiting for the acknowledgement failed: `telemetry_seen` messages arrived after the
/// request within `timeout`, none showing it obeyed.
pub(crate) fn unacknowledged(
    action: OperatorAction,
    telemetry_seen: u64,
    timeout: Duration,
    prefix: &str,
) -> String {
    let within = format!("{} s", timeout.as_secs_f64());
    if telemetry_seen == 0 {
        return format!(
            "no telemetry from bridge within {within}: is a run going with --iox-prefix {prefix}?"
        );
    }
    let shows = match action {
        OperatorAction::Stop => "the robot free",
        OperatorAction::Resume => "the robot held",
    };
    format!(
        "bridge did not obey within {within}: its telemetry ({telemetry_seen} messages) still shows {shows}"
    )
}

pub(crate) fn run(action: OperatorAction, args: &Args) -> Result<(), Failure> {
    let name = match action {
        OperatorAction::Stop => "momac-stop",
        OperatorAction::Resume => "momac-resume",
    };
    let mut opts = args.domain.process_options(name);
    opts.session = None; // a tool's latency is no part of the run's
    let process = Process::start(opts).map_err(Failure::Runtime)?;
    let telemetry = process
        .subscriber::<RobotTelemetry>()
        .map_err(Failure::Runtime)?;
    let requests = process
        .publisher::<OperatorRequest>()
        .map_err(Failure::Runtime)?;
    let stamp_ns = monotonic_ns();
    let request = OperatorRequest::new(
        action,
        RequestSource::Terminal,
        std::process::id(),
        stamp_ns,
    );
    let mut lp = process.event_loop();
    let telemetry_token = lp.watch(&telemetry, None);
    let repeat = lp.every(REPEAT);
    let timeout = lp.after(args.timeout);
    requests.publish(&request).map_err(Failure::Runtime)?;
    let mut seen = 0u64;
    let mut acked = None;
    lp.run(|lp, wake| {
        match wake {
            Wake::Message(t) if t == telemetry_token => {
                telemetry.drain(|t| {
                    if t.received_ns < stamp_ns || acked.is_some() {
                        return;
                    }
                    seen += 1;
                    if acknowledges(action, stamp_ns, t) {
                        acked = Some(t.received_ns - stamp_ns);
                    }
                });
            }
            Wake::Timer(t) if t == repeat => {
                requests.publish(&request)?;
            }
            Wake::Timer(t) if t == timeout => lp.stop(),
            _ => {}
        }
        if acked.is_some() {
            lp.stop();
        }
        Ok(())
    })
    .map_err(Failure::Runtime)?;
    drop(lp);
    drop((telemetry, requests));
    process.shutdown();
    match acked {
        Some(after_ns) => {
            println!("{}", acknowledged(action, after_ns));
            Ok(())
        }
        None => Err(Failure::Runtime(anyhow!(unacknowledged(
            action,
            seen,
            args.timeout,
            &args.domain.iox_prefix
        )))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn telemetry(received_ns: u64, hold: bool) -> RobotTelemetry {
        RobotTelemetry {
            received_ns,
            operator_hold: u8::from(hold),
            ..Default::default()
        }
    }

    #[test]
    fn only_telemetry_after_the_request_with_the_hold_as_asked_acknowledges() {
        let stop = OperatorAction::Stop;
        let resume = OperatorAction::Resume;
        assert!(acknowledges(stop, 100, &telemetry(100, true)));
        assert!(
            !acknowledges(stop, 100, &telemetry(99, true)),
            "before the request"
        );
        assert!(!acknowledges(stop, 100, &telemetry(200, false)));
        assert!(acknowledges(resume, 100, &telemetry(150, false)));
        assert!(!acknowledges(resume, 100, &telemetry(150, true)));
    }

    #[test]
    fn the_terminal_says_what_happened() {
        assert_eq!(
            acknowledged(OperatorAction::Stop, 12_300_000),
            "bridge holds the robot stopped (telemetry 12 ms after the request)"
        );
        let t = Duration::from_secs(2);
        assert_eq!(
            unacknowledged(OperatorAction::Stop, 0, t, "momac_"),
            "no telemetry from bridge within 2 s: is a run going with --iox-prefix momac_?"
        );
        assert!(
            unacknowledged(OperatorAction::Resume, 3, Duration::from_millis(500), "x_")
                .contains("within 0.5 s: its telemetry (3 messages) still shows the robot held")
        );
    }

    #[test]
    fn the_timeout_is_a_positive_number_of_seconds() {
        assert_eq!(positive_seconds("2"), Ok(Duration::from_secs(2)));
        assert_eq!(positive_seconds("0.25"), Ok(Duration::from_millis(250)));
        for bad in ["0", "-1", "nan", "inf", "two"] {
            assert!(positive_seconds(bad).is_err(), "{bad}");
        }
    }
}
