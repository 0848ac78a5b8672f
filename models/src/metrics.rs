//! Error metrics of the paper (eqs. 41-43) and a chattering figure.

// Negated comparisons are deliberate: they also reject NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use serde::{Deserialize, Serialize};

/// RMS (eq. 41), MAX (eq. 42) as a percentage of the range and in µm, MA (eq. 43).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub rms_um: f64,
    /// max|e| / range * 100 (docs/design.md, "MAX % and the metric window": range = 36 µm for the paper's stage).
    pub max_pct: f64,
    pub ma_um: f64,
    pub max_um: f64,
}

/// Metrics of an error sequence (µm) over the window the caller passes (e.g. without the first period
/// of the reference). An empty slice gives NaN everywhere; a range <= 0 or not
/// finite gives max_pct = NaN.
pub fn metrics(err: &[f64], range_um: f64) -> Metrics {
    let mut s = ErrorSums::default();
    for &e in err {
        s.push(e);
    }
    s.metrics(range_um)
}

/// [`metrics`] one sample at a time, for loops that do not keep the sequence: the same sums in the
/// same order, so the same bits. The one home of eqs. 41-43.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ErrorSums {
    n: u64,
    sq: f64,
    abs: f64,
    max: f64,
}

impl ErrorSums {
    #[inline]
    pub fn push(&mut self, e: f64) {
        self.n += 1;
        self.sq += e * e;
        self.abs += e.abs();
        // NaN propagates (f64::max would drop it).
        self.max = if e.abs() > self.max || e.is_nan() { e.abs() } else { self.max };
    }

    /// Samples pushed.
    pub fn count(&self) -> u64 {
        self.n
    }

    pub fn metrics(&self, range_um: f64) -> Metrics {
        if self.n == 0 {
            return Metrics { rms_um: f64::NAN, max_pct: f64::NAN, ma_um: f64::NAN, max_um: f64::NAN };
        }
        let n = self.n as f64;
        let max_pct = if range_um.is_finite() && range_um > 0.0 { 100.0 * self.max / range_um } else { f64::NAN };
        Metrics { rms_um: (self.sq / n).sqrt(), max_pct, ma_um: self.abs / n, max_um: self.max }
    }
}

/// Total variation of u per second, sum |u[k+1] - u[k]| / ((len - 1) ts): a chattering figure
/// (V/s for u in V). Fewer than two samples or ts <= 0 give 0.
pub fn total_variation_per_s(u: &[f64], ts: f64) -> f64 {
    let mut v = Variation::default();
    for &x in u {
        v.push(x);
    }
    v.per_s(ts)
}

/// [`total_variation_per_s`] one sample at a time (the same sum in the same order).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Variation {
    n: u64,
    tv: f64,
    prev: f64,
}

impl Variation {
    #[inline]
    pub fn push(&mut self, u: f64) {
        if self.n > 0 {
            self.tv += (u - self.prev).abs();
        }
        self.prev = u;
        self.n += 1;
    }

    pub fn per_s(&self, ts: f64) -> f64 {
        if self.n < 2 || !(ts > 0.0) {
            return 0.0;
        }
        self.tv / ((self.n - 1) as f64 * ts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_running_sums_give_the_batch_figures_bit_for_bit() {
        let e: Vec<f64> = (0..997).map(|k| ((k as f64) * 0.37).sin() * 1e-3 + 1e-7 * k as f64).collect();
        let m = metrics(&e, 36.0);
        // The same sums written out in the order eqs. 41-43 read.
        let n = e.len() as f64;
        let rms = (e.iter().fold(0.0, |a, x| a + x * x) / n).sqrt();
        let ma = e.iter().fold(0.0, |a, x| a + x.abs()) / n;
        assert_eq!((m.rms_um.to_bits(), m.ma_um.to_bits()), (rms.to_bits(), ma.to_bits()));
        let tv = e.windows(2).fold(0.0, |a, w| a + (w[1] - w[0]).abs()) / ((e.len() - 1) as f64 * 1e-4);
        assert_eq!(total_variation_per_s(&e, 1e-4).to_bits(), tv.to_bits());
        let mut with_nan = e.clone();
        with_nan[500] = f64::NAN;
        assert!(metrics(&with_nan, 36.0).max_um.is_nan(), "a NaN error is not dropped from MAX");
    }

    #[test]
    fn closed_forms() {
        let m = metrics(&[3.0, -4.0, 0.0, 1.0], 36.0);
        assert!((m.rms_um - (26.0f64 / 4.0).sqrt()).abs() < 1e-15);
        assert_eq!(m.ma_um, 2.0);
        assert_eq!(m.max_um, 4.0);
        assert!((m.max_pct - 400.0 / 36.0).abs() < 1e-12);
        // A sine of amplitude A: RMS A/sqrt 2, MA 2A/pi.
        let a = 0.3;
        let e: Vec<f64> = (0..100_000).map(|k| a * (2.0 * std::f64::consts::PI * k as f64 / 100_000.0).sin()).collect();
        let m = metrics(&e, 36.0);
        assert!((m.rms_um - a / 2f64.sqrt()).abs() < 1e-9);
        assert!((m.ma_um - 2.0 * a / std::f64::consts::PI).abs() < 1e-6);
        assert!((m.max_um - a).abs() < 1e-9);
    }

    #[test]
    fn degenerate_inputs() {
        assert!(metrics(&[], 36.0).rms_um.is_nan());
        assert!(metrics(&[1.0], 0.0).max_pct.is_nan());
        assert!(metrics(&[1.0, f64::NAN], 36.0).max_um.is_nan());
        assert_eq!(total_variation_per_s(&[1.0], 1e-4), 0.0);
        assert_eq!(total_variation_per_s(&[1.0, 2.0], 0.0), 0.0);
    }

    #[test]
    fn total_variation() {
        // Alternating +-1 every sample at 1e-4 s: 2 V per 1e-4 s = 2e4 V/s.
        let u: Vec<f64> = (0..101).map(|k| if k % 2 == 0 { 1.0 } else { -1.0 }).collect();
        assert!((total_variation_per_s(&u, 1e-4) - 2e4).abs() < 1e-9);
        // A monotone ramp's TV is its rise.
        let r: Vec<f64> = (0..=1000).map(|k| k as f64 * 0.01).collect();
        assert!((total_variation_per_s(&r, 1e-3) - 10.0).abs() < 1e-9);
    }
}
