//! A step response's figures (fig 6.3–6.5, 7.15, 7.20): the one definition of rise time,
//! overshoot, settling and steady-state error, for the body's own step tests and for
//! `momac experiment step`, which measures the same step through the serial line and tables
//! both.

use thiserror::Error;

/// A trace that has no step to measure.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("a step response needs a non-zero step and at least four samples")]
pub struct NoStep;

/// The figures of one step response (fig 6.3–6.5), measured from the instant the reference
/// changed: rise from the first sample at or beyond 10 % of the step to the first at or
/// beyond 90 %; overshoot the largest excursion beyond the target; settled at the last sample
/// outside ±`band` counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMetrics {
    /// 10 % → 90 % of the step, s (`None`: 90 % never reached).
    pub rise_s: Option<f64>,
    /// Beyond the target, counts (≥ 0).
    pub overshoot_counts: f64,
    /// The overshoot as a percentage of the step.
    pub overshoot_pct: f64,
    /// From the step until the error stays within ±band, s (`None`: outside at the end).
    pub settle_s: Option<f64>,
    /// The band used, counts.
    pub band_counts: f64,
    /// `to − mean(measured)` over the last quarter of the record, counts.
    pub steady_error_counts: f64,
}

/// The figures of `trace` (`(t_s, measured counts)` from the step at `t0_s` on) for a step
/// `from → to`. The settling band is `band_counts`, or 2 % of the step when `None` (at least
/// one count: the readings are integers).
pub fn step_metrics(
    trace: &[(f64, f64)],
    t0_s: f64,
    from: f64,
    to: f64,
    band_counts: Option<f64>,
) -> Result<StepMetrics, NoStep> {
    let span = to - from;
    if trace.len() < 4 || span == 0.0 {
        return Err(NoStep);
    }
    let band = band_counts.unwrap_or((0.02 * span.abs()).max(1.0));
    let frac = |m: f64| (m - from) / span;
    let t10 = trace.iter().find(|s| frac(s.1) >= 0.1).map(|s| s.0);
    let t90 = trace.iter().find(|s| frac(s.1) >= 0.9).map(|s| s.0);
    let overshoot = trace
        .iter()
        .map(|s| ((s.1 - to) * span.signum()).max(0.0))
        .fold(0.0, f64::max);
    let last = trace[trace.len() - 1];
    let settle_s = match trace.iter().rposition(|s| (to - s.1).abs() > band) {
        None => Some(0.0),
        Some(i) if i == trace.len() - 1 => None,
        Some(i) => Some(trace[i].0 - t0_s),
    };
    let tail = &trace[trace.len() - (trace.len() / 4).max(1)..];
    let mean_tail = tail.iter().map(|s| s.1).sum::<f64>() / tail.len() as f64;
    debug_assert!(last.0 >= t0_s);
    Ok(StepMetrics {
        rise_s: t10.zip(t90).map(|(a, b)| b - a),
        overshoot_counts: overshoot,
        overshoot_pct: 100.0 * overshoot / span.abs(),
        settle_s,
        band_counts: band,
        steady_error_counts: to - mean_tail,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A first-order-plus-overshoot trace whose figures are known by construction.
    #[test]
    fn step_figures_of_a_known_trace() {
        // 300 → 400 counts, sampled every 10 ms: linear 0.1 s → 0.5 s (10 % at 0.14, 90 % at
        // 0.46), up to 410 at 0.6 s, back inside 2 % (±2) from 0.8 s on.
        let trace: Vec<(f64, f64)> = (0..200)
            .map(|k| {
                let t = f64::from(k) * 0.01;
                let m = if t < 0.1 {
                    300.0
                } else if t < 0.5 {
                    300.0 + 250.0 * (t - 0.1)
                } else if t < 0.6 {
                    400.0 + 100.0 * (t - 0.5)
                } else if t < 0.8 {
                    410.0 - 50.0 * (t - 0.6)
                } else {
                    399.0
                };
                (t, m)
            })
            .collect();
        let m = step_metrics(&trace, 0.0, 300.0, 400.0, None).unwrap();
        let rise = m.rise_s.unwrap();
        assert!((rise - 0.32).abs() < 0.015, "{m:?}");
        assert!((m.overshoot_counts - 10.0).abs() < 0.2, "{m:?}");
        assert!((m.overshoot_pct - 10.0).abs() < 0.2, "{m:?}");
        assert_eq!(m.band_counts, 2.0);
        let settle = m.settle_s.unwrap();
        assert!((settle - 0.75).abs() < 0.015, "{m:?}");
        assert!((m.steady_error_counts - 1.0).abs() < 1e-9, "{m:?}");
        // A downward step is measured the same way.
        let down: Vec<(f64, f64)> = trace.iter().map(|&(t, v)| (t, 700.0 - v)).collect();
        let d = step_metrics(&down, 0.0, 400.0, 300.0, Some(2.0)).unwrap();
        assert_eq!(d.rise_s, m.rise_s);
        assert!((d.overshoot_counts - m.overshoot_counts).abs() < 1e-9);
        assert!((d.steady_error_counts + 1.0).abs() < 1e-9);
    }

    #[test]
    fn a_step_that_never_arrives_has_no_rise_and_no_settling() {
        let trace: Vec<(f64, f64)> = (0..50).map(|k| (f64::from(k) * 0.02, 300.0)).collect();
        let m = step_metrics(&trace, 0.0, 300.0, 400.0, Some(3.0)).unwrap();
        assert_eq!((m.rise_s, m.settle_s), (None, None));
        assert_eq!(m.steady_error_counts, 100.0);
        assert!(step_metrics(&trace, 0.0, 300.0, 300.0, None).is_err());
    }
}
