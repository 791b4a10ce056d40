//! The experiments' arithmetic, free of the robot: the potentiometer line (eq 6.10–6.11) by
//! least squares — the same fit as the in-process bias identification
//! ([`momac_sim::body::identify::fit_line`]) — and which positions to visit. A step
//! response's figures are the body's own ([`momac_sim::body::step_response`]).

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
}
