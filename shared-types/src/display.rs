//! How durations are printed: one function per format the tables, logs and pages use, so that
//! the same figure reads the same wherever it shows. The formats differ on purpose (a status
//! table cell has its unit in the header, an HTML caption carries it); a caller picks the one
//! its output has always had.
//!
//! ```
//! use std::time::Duration;
//! use momac_types::display;
//!
//! assert_eq!(display::ms_3sig(213_400), "0.213");
//! assert_eq!(display::ms_3sig_or_absent(None), display::ABSENT);
//! assert_eq!(display::ms_1dp_unit_or_dash(Some(12.34)), "12.3 ms");
//! assert_eq!(display::ms_or_secs(Duration::from_millis(950)), "950 ms");
//! ```

use std::time::Duration;

use crate::msg::LatencySummary;

/// An absent figure in launch's status table: a process in backoff has no pid, one that has
/// not yet reported has no rates. An em dash, never `0` (which would claim a measurement) nor
/// `NaN`.
pub const ABSENT: &str = "—";

/// An absent figure in the HTML report and the benchmark tables: an en dash.
pub const DASH: &str = "–";

/// `ns` in ms, as a float (`1_500_000` → `1.5`).
pub fn ns_as_ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

/// A latency in ms with about three significant digits, µs resolution below 1 ms, no unit (a
/// stage taking 0.21 ms and a loop of 20 ms both read at a glance; the unit is in the header):
/// `0`, `<0.001`, `0.213`, `1.23`, `20.4`, `123`, `18446744073710`.
pub fn ms_3sig(ns: u64) -> String {
    if ns == 0 {
        return "0".into();
    }
    if ns < 500 {
        // Would round to 0.000, which reads as "nothing" though something was measured.
        return "<0.001".into();
    }
    let v = ns_as_ms(ns);
    let decimals = if v >= 99.95 {
        0
    } else if v >= 9.995 {
        1
    } else if v >= 0.9995 {
        2
    } else {
        3
    };
    format!("{v:.decimals$}")
}

/// [`ms_3sig`], or [`ABSENT`] when there is no figure.
pub fn ms_3sig_or_absent(ns: Option<u64>) -> String {
    ns.map_or_else(|| ABSENT.to_string(), ms_3sig)
}

/// A value already in ms with one decimal and the unit, `12.3 ms`, or [`DASH`] when there is
/// none (the HTML report's figures and tables).
pub fn ms_1dp_unit_or_dash(v_ms: Option<f64>) -> String {
    v_ms.map_or_else(|| DASH.to_owned(), |v| format!("{v:.1} ms"))
}

/// `ns` in ms with two decimals, no unit: `12.35`.
pub fn ms_2dp(ns: f64) -> String {
    format!("{:.2}", ns / 1e6)
}

/// [`ms_2dp`], or [`DASH`] when there is no figure (the benchmark tables).
pub fn ms_2dp_or_dash(ns: Option<u64>) -> String {
    ns.map_or_else(|| DASH.to_owned(), |ns| ms_2dp(ns as f64))
}

/// `ns` in µs with one decimal, no unit: `12.3`.
pub fn us_1dp(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

/// Seconds with one decimal, no unit (uptime, elapsed): `0.0`, `12.3`, `3600.0`.
pub fn secs_1dp(d: Duration) -> String {
    format!("{:.1}", d.as_secs_f64())
}

/// Whole ms with the unit below 10 s, else seconds with one decimal: `950 ms`, `12.3 s`
/// (launch's log of timeouts, restarts and run times).
pub fn ms_or_secs(d: Duration) -> String {
    if d < Duration::from_secs(10) {
        format!("{} ms", d.as_millis())
    } else {
        format!("{:.1} s", d.as_secs_f64())
    }
}

/// [`ms_or_secs`] of `ns`.
pub fn ns_ms_or_secs(ns: u64) -> String {
    ms_or_secs(Duration::from_nanos(ns))
}

/// A whole-run latency summary on one line, ms with two decimals:
/// `n 12, p50 0.21 ms, p99 0.40 ms, p99.9 0.52 ms, max 0.61 ms`, or `no samples`.
pub fn latency_summary_ms(s: &LatencySummary) -> String {
    if s.count == 0 {
        return "no samples".into();
    }
    let ms = |ns: u64| ns_as_ms(ns);
    format!(
        "n {}, p50 {:.2} ms, p99 {:.2} ms, p99.9 {:.2} ms, max {:.2} ms",
        s.count,
        ms(s.p50_ns),
        ms(s.p99_ns),
        ms(s.p999_ns),
        ms(s.max_ns)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ms_3sig_keeps_about_three_digits_and_never_rounds_to_nothing() {
        let cases = [
            (0, "0"),
            (1, "<0.001"),
            (499, "<0.001"),
            (500, "0.001"),
            (5_000, "0.005"),
            (213_400, "0.213"),
            (999_400, "0.999"),
            (999_600, "1.00"),
            (1_234_000, "1.23"),
            (9_996_000, "10.0"),
            (20_400_000, "20.4"),
            (99_960_000, "100"),
            (123_456_789, "123"),
            (u64::MAX, "18446744073710"),
        ];
        for (ns, want) in cases {
            assert_eq!(ms_3sig(ns), want, "{ns} ns");
        }
        assert_eq!(ms_3sig_or_absent(Some(1_234_000)), "1.23");
        assert_eq!(ms_3sig_or_absent(None), "—");
    }

    #[test]
    fn fixed_decimal_formats() {
        assert_eq!(ns_as_ms(1_500_000), 1.5);
        assert_eq!(ms_1dp_unit_or_dash(Some(179.96)), "180.0 ms");
        assert_eq!(ms_1dp_unit_or_dash(None), "–");
        assert_eq!(ms_2dp(12_345_678.0), "12.35");
        assert_eq!(ms_2dp_or_dash(Some(60_000_000)), "60.00");
        assert_eq!(ms_2dp_or_dash(None), "–");
        assert_eq!(us_1dp(12_345), "12.3");
        assert_eq!(us_1dp(0), "0.0");
        assert_eq!(secs_1dp(Duration::from_millis(12_345)), "12.3");
        assert_eq!(secs_1dp(Duration::ZERO), "0.0");
    }

    #[test]
    fn ms_or_secs_switches_to_seconds_at_ten() {
        assert_eq!(ms_or_secs(Duration::from_micros(950_900)), "950 ms");
        assert_eq!(ms_or_secs(Duration::from_millis(9_999)), "9999 ms");
        assert_eq!(ms_or_secs(Duration::from_secs(10)), "10.0 s");
        assert_eq!(ns_ms_or_secs(12_340_000_000), "12.3 s");
    }

    #[test]
    fn a_latency_summary_reads_on_one_line() {
        let s = LatencySummary {
            count: 12,
            p50_ns: 210_000,
            p99_ns: 400_000,
            p999_ns: 520_000,
            max_ns: 614_000,
        };
        assert_eq!(
            latency_summary_ms(&s),
            "n 12, p50 0.21 ms, p99 0.40 ms, p99.9 0.52 ms, max 0.61 ms"
        );
        assert_eq!(latency_summary_ms(&LatencySummary::default()), "no samples");
    }
}
