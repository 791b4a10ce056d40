//! The experiments' arithmetic, free of the robot: the potentiometer line (eq 6.10–6.11) by
//! least squares — the same fit as the in-process bias identification
//! ([`momac_sim::body::identify::fit_line`]) — and a step response's figures (fig 6.3–6.5).

use anyhow::{Result, bail};
use momac_sim::body::identify::fit_line;
use momac_types::geometry::PotCalibration;

/// A potentiometer line fitted on `(counts, true angle rad)` points, with its RMS residual.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PotFit {
    pub(crate) line: PotCalibration,
    pub(crate) rms_rad: f64,
}

/// Least-squares `θ = rad_per_count·V + offset_rad` through `points` (V counts, θ rad). Needs
/// two distinct finite readings.
pub(crate) fn fit_pot(link: usize, points: &[(f64, f64)]) -> Result<PotFit> {
    let n = distinct(points);
    if n < 2 || points.iter().any(|p| !(p.0.is_finite() && p.1.is_finite())) {
        bail!(
            "link {}: a potentiometer line needs two distinct finite readings ({n} given)",
            link + 1
        );
    }
    let (l, rms_rad) = fit_line(points);
    Ok(PotFit {
        line: PotCalibration {
            rad_per_count: l.slope,
            offset_rad: l.offset,
        },
        rms_rad,
    })
}

/// How many distinct `x` the points have: a line through them needs two.
pub(crate) fn distinct(points: &[(f64, f64)]) -> usize {
    let mut xs: Vec<f64> = points.iter().map(|p| p.0).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    xs.len()
}

/// Positions spread evenly over `lo..=hi` (both ends included), `n ≥ 2` of them, counts.
pub(crate) fn spread(lo: u16, hi: u16, n: usize) -> Vec<u16> {
    let n = n.max(2);
    (0..n)
        .map(|k| {
            let f = k as f64 / (n - 1) as f64;
            (f64::from(lo) + f * f64::from(hi - lo)).round() as u16
        })
        .collect()
}

/// `n` of `all` picked evenly (the first and the last included); all of them if `n` is 0 or
/// not smaller.
pub(crate) fn pick<T: Copy>(all: &[T], n: usize) -> Vec<T> {
    if n == 0 || n >= all.len() || all.len() < 2 {
        return all.to_vec();
    }
    let n = n.max(2);
    (0..n)
        .map(|k| all[((k * (all.len() - 1)) as f64 / (n - 1) as f64).round() as usize])
        .collect()
}

/// The figures of one step response (fig 6.3–6.5), measured from the instant the reference
/// changed. The same definitions as the sim's in-process step tests: rise from the first
/// sample at or beyond 10 % of the step to the first at or beyond 90 %; overshoot the largest
/// excursion beyond the target; settled at the last sample outside ±`band` counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StepMetrics {
    /// 10 % → 90 % of the step, s (`None`: 90 % never reached).
    pub(crate) rise_s: Option<f64>,
    /// Beyond the target, counts (≥ 0).
    pub(crate) overshoot_counts: f64,
    /// The overshoot as a percentage of the step.
    pub(crate) overshoot_pct: f64,
    /// From the step until the error stays within ±band, s (`None`: outside at the end).
    pub(crate) settle_s: Option<f64>,
    /// The band used, counts.
    pub(crate) band_counts: f64,
    /// `to − mean(measured)` over the last quarter of the record, counts.
    pub(crate) steady_error_counts: f64,
}

/// The figures of `trace` (`(t_s, measured counts)` from the step at `t0_s` on) for a step
/// `from → to`. The settling band is `band_counts`, or 2 % of the step when `None` (at least
/// one count: the readings are integers).
pub(crate) fn step_metrics(
    trace: &[(f64, f64)],
    t0_s: f64,
    from: f64,
    to: f64,
    band_counts: Option<f64>,
) -> Result<StepMetrics> {
    let span = to - from;
    if trace.len() < 4 || span == 0.0 {
        bail!("a step response needs a non-zero step and at least four samples");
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

    #[test]
    fn the_pot_line_comes_back_from_exact_points() {
        let truth = PotCalibration::THESIS_LINK1;
        let pts: Vec<(f64, f64)> = [250.0, 330.0, 410.0, 520.0]
            .iter()
            .map(|&c| (c, truth.angle_rad(c)))
            .collect();
        let f = fit_pot(0, &pts).unwrap();
        assert!((f.line.rad_per_count - 0.0087).abs() < 1e-12, "{f:?}");
        assert!((f.line.offset_rad + 2.6331).abs() < 1e-9, "{f:?}");
        assert!(f.rms_rad < 1e-9);
    }

    #[test]
    fn the_pot_fit_averages_quantisation_out() {
        // Readings rounded to whole counts, as the ADC gives them: the slope within 0.5 %.
        let truth = PotCalibration::THESIS_LINK2;
        let pts: Vec<(f64, f64)> = (0..8)
            .map(|k| {
                let a = -2.4 + 0.3 * f64::from(k);
                (truth.counts_exact(a).round(), a)
            })
            .collect();
        let f = fit_pot(1, &pts).unwrap();
        assert!(
            (f.line.rad_per_count / truth.rad_per_count - 1.0).abs() < 0.005,
            "{f:?}"
        );
        assert!((f.line.offset_rad - truth.offset_rad).abs() < 0.01, "{f:?}");
        assert!(f.rms_rad > 0.0 && f.rms_rad < 0.5 * truth.rad_per_count);
    }

    #[test]
    fn one_reading_is_no_line() {
        let err = fit_pot(1, &[(300.0, 0.1), (300.0, 0.1)]).unwrap_err();
        assert!(err.to_string().starts_with("link 2: "), "{err}");
        assert!(fit_pot(0, &[(300.0, 0.1), (310.0, f64::NAN)]).is_err());
    }

    #[test]
    fn spread_and_pick_keep_both_ends() {
        assert_eq!(spread(200, 600, 5), vec![200, 300, 400, 500, 600]);
        assert_eq!(spread(10, 20, 1), vec![10, 20]);
        let all: Vec<u16> = (290..=390).step_by(10).collect();
        assert_eq!(pick(&all, 3), vec![290, 340, 390]);
        assert_eq!(pick(&all, 0), all);
        assert_eq!(pick(&all, 50), all);
    }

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
