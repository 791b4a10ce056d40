//! The campaign's figures: a success rate's confidence interval and percentiles.

use serde::Serialize;

/// The standard normal quantile of 0.975: a two-sided 95 % interval.
pub const Z_95: f64 = 1.959_963_984_540_054;

/// Wilson's score interval (Wilson 1927) for `successes` out of `trials` at normal quantile
/// `z`: `(p̂ + z²/2n ± z·√(p̂(1−p̂)/n + z²/4n²)) / (1 + z²/n)`. Unlike the normal
/// approximation it stays within [0, 1] and is not empty at 0 or n successes, which is where a
/// campaign's grip rate lives. `None` for no trials.
pub fn wilson_interval(successes: u64, trials: u64, z: f64) -> Option<(f64, f64)> {
    if trials == 0 || successes > trials {
        return None;
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = z * z;
    let denom = 1.0 + z2 / n;
    let centre = p + z2 / (2.0 * n);
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    let lo = ((centre - half) / denom).max(0.0);
    let hi = ((centre + half) / denom).min(1.0);
    // At the ends the bound is exactly 0 or 1; rounding must not leave 1e-17.
    let lo = if successes == 0 { 0.0 } else { lo };
    let hi = if successes == trials { 1.0 } else { hi };
    Some((lo, hi))
}

/// Percentiles of a set of values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// Largest.
    pub max: f64,
}

/// The nearest-rank percentile `q` (0 < q ≤ 100) of sorted values: the smallest value with at
/// least q % of the values at or below it. `None` for no values.
pub fn nearest_rank(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let rank = ((q / 100.0) * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

/// p50, p90 and max of `values` (any order; non-finite values are left out); `None` if none.
pub fn percentiles(values: &[f64]) -> Option<Percentiles> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    Some(Percentiles {
        p50: nearest_rank(&v, 50.0)?,
        p90: nearest_rank(&v, 90.0)?,
        max: *v.last()?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: (f64, f64), b: (f64, f64)) -> bool {
        (a.0 - b.0).abs() < 5e-5 && (a.1 - b.1).abs() < 5e-5
    }

    #[test]
    fn wilson_matches_published_values() {
        // Newcombe (1998), "Two-sided confidence intervals for the single proportion",
        // Table I, method 3 (published to 4 decimals); the others worked by hand in double
        // precision from the closed form, 6 decimals.
        for (k, n, lo, hi, tol) in [
            (81, 263, 0.2553, 0.3662, 5e-5),
            (15, 148, 0.0624, 0.1605, 5e-5),
            (0, 20, 0.0, 0.1611, 5e-5),
            (1, 29, 0.0061, 0.1718, 5e-5),
            (8, 10, 0.490_162, 0.943_318, 1e-6),
            (0, 10, 0.0, 0.277_533, 1e-6),
            (10, 10, 0.722_467, 1.0, 1e-6),
            (50, 100, 0.403_832, 0.596_168, 1e-6),
            (95, 100, 0.888_250, 0.978_456, 1e-6),
            (1, 1, 0.206_549, 1.0, 1e-6),
        ] {
            let got = wilson_interval(k, n, Z_95).unwrap();
            assert!(
                (got.0 - lo).abs() < tol && (got.1 - hi).abs() < tol,
                "{k}/{n}: {got:?}, expected ({lo}, {hi})"
            );
        }
    }

    #[test]
    fn wilson_is_symmetric_and_inside_0_1() {
        for n in 1..60u64 {
            for k in 0..=n {
                let (lo, hi) = wilson_interval(k, n, Z_95).unwrap();
                let (lo2, hi2) = wilson_interval(n - k, n, Z_95).unwrap();
                let p = k as f64 / n as f64;
                assert!(
                    (0.0..=p).contains(&lo) && (p..=1.0).contains(&hi),
                    "{k}/{n}"
                );
                assert!(close((lo, hi), (1.0 - hi2, 1.0 - lo2)), "{k}/{n}");
            }
        }
        assert_eq!(wilson_interval(0, 0, Z_95), None);
        assert_eq!(wilson_interval(3, 2, Z_95), None);
    }

    #[test]
    fn nearest_rank_percentiles() {
        let v = [15.0, 20.0, 35.0, 40.0, 50.0];
        assert_eq!(nearest_rank(&v, 30.0), Some(20.0));
        assert_eq!(nearest_rank(&v, 40.0), Some(20.0));
        assert_eq!(nearest_rank(&v, 50.0), Some(35.0));
        assert_eq!(nearest_rank(&v, 100.0), Some(50.0));
        let p = percentiles(&[3.0, 1.0, f64::NAN, 2.0]).unwrap();
        assert_eq!((p.p50, p.p90, p.max), (2.0, 3.0, 3.0));
        assert_eq!(percentiles(&[]), None);
        let ten: Vec<f64> = (1..=10).map(f64::from).collect();
        let p = percentiles(&ten).unwrap();
        assert_eq!((p.p50, p.p90, p.max), (5.0, 9.0, 10.0));
    }
}
