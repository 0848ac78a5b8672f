//! The statistics of a comparison on a test set: exact binomial intervals of failure rates and
//! bootstrap intervals of paired ratios.
use statrs::distribution::{Beta, ContinuousCDF};

/// Two-sided Clopper-Pearson interval of a rate with `k` events in `n` trials at confidence `conf`
/// (0.95: the 95 % interval), in [0, 1]; (NaN, NaN) for n = 0.
pub fn clopper_pearson(k: u64, n: u64, conf: f64) -> (f64, f64) {
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let a = (1.0 - conf) / 2.0;
    let (k, n) = (k as f64, n as f64);
    let lo = if k == 0.0 { 0.0 } else { Beta::new(k, n - k + 1.0).map_or(f64::NAN, |b| b.inverse_cdf(a)) };
    let hi = if k == n { 1.0 } else { Beta::new(k + 1.0, n - k).map_or(f64::NAN, |b| b.inverse_cdf(1.0 - a)) };
    (lo, hi)
}

/// Resamples of [`paired_median_ratio`].
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// The median of the per-stage ratios a_i / b_i (paired on the same stages) and its percentile
/// bootstrap interval at confidence `conf` ([`BOOTSTRAP_RESAMPLES`] resamples, seeded: the same
/// data give the same interval). A diverged run's RMS is +inf, so a ratio may be +inf (a fails
/// where b holds), 0 (the reverse) or NaN (both fail; dropped). Returns (median, lo, hi).
pub fn paired_median_ratio(a: &[f64], b: &[f64], conf: f64, seed: u64) -> (f64, f64, f64) {
    let r: Vec<f64> = a.iter().zip(b).map(|(x, y)| x / y).filter(|v| !v.is_nan()).collect();
    if r.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let med = super::metrics::quantile(&r, 0.5);
    let mut g = piezo_models::rng::Rng::new(seed ^ 0x0B00_7572_A900_0001);
    let mut meds = Vec::with_capacity(BOOTSTRAP_RESAMPLES);
    let mut buf = vec![0.0; r.len()];
    for _ in 0..BOOTSTRAP_RESAMPLES {
        for x in buf.iter_mut() {
            *x = r[((g.uniform() * r.len() as f64) as usize).min(r.len() - 1)];
        }
        meds.push(super::metrics::quantile(&buf, 0.5));
    }
    let a = (1.0 - conf) / 2.0;
    (med, super::metrics::quantile(&meds, a), super::metrics::quantile(&meds, 1.0 - a))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clopper_pearson_matches_closed_forms() {
        // k = 0: the upper bound is 1 - (a)^(1/n) (a = 0.025); k = n: the lower bound is a^(1/n).
        let (lo, hi) = clopper_pearson(0, 200, 0.95);
        assert_eq!(lo, 0.0);
        assert!((hi - (1.0 - 0.025f64.powf(1.0 / 200.0))).abs() < 1e-9, "{hi}");
        let (lo, hi) = clopper_pearson(10, 10, 0.95);
        assert!((lo - 0.025f64.powf(0.1)).abs() < 1e-9, "{lo}");
        assert_eq!(hi, 1.0);
        // A published value: k = 5 of n = 20, 95 %: [0.0866, 0.4910] (e.g. R's binom.test).
        let (lo, hi) = clopper_pearson(5, 20, 0.95);
        assert!((lo - 0.08657).abs() < 1e-4 && (hi - 0.49105).abs() < 1e-4, "{lo} {hi}");
        assert!(clopper_pearson(0, 0, 0.95).0.is_nan());
    }

    #[test]
    fn paired_ratio_of_a_constant_factor_is_that_factor() {
        let b: Vec<f64> = (1..=50).map(|i| i as f64).collect();
        let a: Vec<f64> = b.iter().map(|x| 0.5 * x).collect();
        let (m, lo, hi) = paired_median_ratio(&a, &b, 0.95, 1);
        assert_eq!((m, lo, hi), (0.5, 0.5, 0.5));
        // Spread ratios: the interval holds the median and is seeded.
        let a: Vec<f64> = b.iter().enumerate().map(|(i, x)| x * (0.5 + (i % 7) as f64 * 0.1)).collect();
        let (m, lo, hi) = paired_median_ratio(&a, &b, 0.95, 1);
        assert!(lo <= m && m <= hi && lo < hi, "{lo} {m} {hi}");
        assert_eq!(paired_median_ratio(&a, &b, 0.95, 1), (m, lo, hi));
        // A diverged run (inf) of a counts as a ratio of +inf, of both as nothing.
        let (m, ..) = paired_median_ratio(&[f64::INFINITY, 1.0, 1.0], &[1.0, 2.0, 2.0], 0.95, 1);
        assert_eq!(m, 0.5);
        assert!(paired_median_ratio(&[f64::INFINITY], &[f64::INFINITY], 0.95, 1).0.is_nan());
    }
}
