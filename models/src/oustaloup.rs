//! Oustaloup's recursive approximation of the fractional operator s^r (paper eqs. 13-15), and its
//! discrete-time realisation at the controller's sample time.
//!
//! Continuous form (eq. 13), written with normalised sections so that every section has unit DC gain:
//!
//! ```text
//! O(s) = K * prod_{k=-N..N} (1 + s/w'_k) / (1 + s/w_k)
//! w_k  = wL (wH/wL)^((k + N + 1/2 + r/2) / (2N + 1))    poles, eq. 14
//! w'_k = wL (wH/wL)^((k + N + 1/2 - r/2) / (2N + 1))    zeros, eq. 15
//! ```
//!
//! The poles and zeros sit symmetrically (in log frequency) about the band centre wc = sqrt(wL wH),
//! which makes |O(j wc)| = K (wH/wL)^(r/2) exactly. The gain K:
//! - [`GainConvention::Standard`] (default, as FOMCON's `oustapp`): K = wL^r, so |O(j wc)| = wc^r and
//!   the filter matches |jw|^r across the band;
//! - [`GainConvention::Paper`]: eq. 13 literally, K = (sqrt(wL wH)/wH)^r. That equals wL^r only when
//!   wL wH = 1; with wL = 1, wH = 1000 it approximates (s/31.6)^r, 31.6^r = 7.94x too small at r = 0.6
//!   (docs/design.md, "Oustaloup gain").
//!
//! Any r in (-1, 1) works: r < 0 gives a band-limited fractional integral (the fractional-PI surface
//! uses D^(r-1), docs/design.md, "FOSMC surface"). Outside [wL, wH] the approximation flattens out: O(0) = K and
//! O(inf) = K (wH/wL)^r.
//!
//! **Discretisation.** Each of the 2N+1 first-order sections is mapped with the bilinear (Tustin)
//! transform, prewarped at the band centre wc: `s = c (1 - z^-1)/(1 + z^-1)`, `c = wc / tan(wc Ts/2)`.
//! Why Tustin: it maps the whole jw axis onto the unit circle (no aliasing of the sections above
//! Nyquist, which happens when the FMU runs at a coarse communication step), keeps every section stable
//! and its DC gain exactly 1, and the prewarp makes the response exact at wc, where the Standard gain
//! is pinned. Matched pole-zero would also be stable but distorts the response near Nyquist and has no
//! natural place to pin the gain. At Ts = 1e-4 s the frequency warping over the band (up to 1000
//! rad/s, wTs = 0.1) is below 0.1 %. Sections are stored in direct form I, whose state (each section's
//! previous input and output) is a physical signal, so a change of sample time re-discretises the
//! coefficients and keeps the state: a filter in DC steady state stays there.

use serde::{Deserialize, Serialize};

/// Largest N accepted (2N+1 = 41 sections): far beyond what is useful, it bounds the work per step.
pub const MAX_N: usize = 20;

/// Which constant gain eq. 13 uses (docs/design.md, "Oustaloup gain").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum GainConvention {
    /// Eq. 13 literally: K = (sqrt(wL wH)/wH)^r.
    Paper = 1,
    /// K = wL^r, so that |O(j sqrt(wL wH))| = (wL wH)^(r/2), as the FOMCON toolbox. The default.
    #[default]
    Standard = 2,
}

impl TryFrom<i32> for GainConvention {
    type Error = String;
    fn try_from(v: i32) -> Result<Self, String> {
        match v {
            1 => Ok(Self::Paper),
            2 => Ok(Self::Standard),
            _ => Err(format!("Oustaloup gain convention {v} is not one of 1 (Paper), 2 (Standard)")),
        }
    }
}

/// The continuous Oustaloup approximation of s^r over [wl, wh] rad/s with 2n+1 pole-zero pairs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Oustaloup {
    pub r: f64,
    pub wl: f64,
    pub wh: f64,
    pub n: usize,
    pub gain: GainConvention,
}

impl Oustaloup {
    /// A validated design.
    pub fn new(r: f64, wl: f64, wh: f64, n: usize, gain: GainConvention) -> Result<Self, String> {
        let o = Self { r, wl, wh, n, gain };
        o.validate()?;
        Ok(o)
    }

    pub fn validate(&self) -> Result<(), String> {
        if !self.r.is_finite() || self.r <= -1.0 || self.r >= 1.0 {
            return Err(format!("Oustaloup order r = {} must lie in (-1, 1)", self.r));
        }
        if !(self.wl.is_finite() && self.wl > 0.0) {
            return Err(format!("Oustaloup wL = {} must be finite and > 0", self.wl));
        }
        if !(self.wh.is_finite() && self.wh > self.wl) {
            return Err(format!("Oustaloup wH = {} must be finite and > wL = {}", self.wh, self.wl));
        }
        if self.n > MAX_N {
            return Err(format!("Oustaloup N = {} exceeds {MAX_N}", self.n));
        }
        Ok(())
    }

    /// Number of first-order sections, 2N+1.
    pub fn sections(&self) -> usize {
        2 * self.n + 1
    }

    fn corner(&self, i: usize, sign: f64) -> f64 {
        // i = k + N runs over 0..2N+1
        let m = self.sections() as f64;
        self.wl * (self.wh / self.wl).powf((i as f64 + 0.5 + sign * self.r / 2.0) / m)
    }

    /// Pole frequencies w_k (rad/s; the poles are at s = -w_k), k = -N..N, eq. 14.
    pub fn poles(&self) -> Vec<f64> {
        (0..self.sections()).map(|i| self.corner(i, 1.0)).collect()
    }

    /// Zero frequencies w'_k (rad/s; the zeros are at s = -w'_k), k = -N..N, eq. 15.
    pub fn zeros(&self) -> Vec<f64> {
        (0..self.sections()).map(|i| self.corner(i, -1.0)).collect()
    }

    /// The constant K of eq. 13 in the normalised-section form above.
    pub fn gain(&self) -> f64 {
        match self.gain {
            GainConvention::Paper => ((self.wl * self.wh).sqrt() / self.wh).powf(self.r),
            GainConvention::Standard => self.wl.powf(self.r),
        }
    }

    /// Band centre sqrt(wL wH) (rad/s).
    pub fn centre(&self) -> f64 {
        (self.wl * self.wh).sqrt()
    }

    /// O(jw) as (magnitude, phase in rad).
    pub fn mag_phase(&self, w: f64) -> (f64, f64) {
        let mut mag = self.gain();
        let mut ph = 0.0;
        for i in 0..self.sections() {
            let z = self.corner(i, -1.0);
            let p = self.corner(i, 1.0);
            mag *= (1.0 + (w / z).powi(2)).sqrt() / (1.0 + (w / p).powi(2)).sqrt();
            ph += (w / z).atan() - (w / p).atan();
        }
        (mag, ph)
    }

    /// O(jw) as (re, im).
    pub fn freq_response(&self, w: f64) -> (f64, f64) {
        let (m, p) = self.mag_phase(w);
        (m * p.cos(), m * p.sin())
    }

    /// The discrete realisation at sample time `ts` (s), zero initial state.
    pub fn discretize(&self, ts: f64) -> Result<OustaloupFilter, String> {
        self.validate()?;
        let mut f = OustaloupFilter {
            design: self.clone(),
            ts: 0.0,
            gain: self.gain(),
            sections: vec![Section::default(); self.sections()],
            ff: 0.0,
            free: 0.0,
        };
        f.set_sample_time(ts)?;
        Ok(f)
    }
}

/// One first-order section in direct form I: y = b0 x + b1 x1 - a1 y1.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
struct Section {
    b0: f64,
    b1: f64,
    a1: f64,
    /// previous input
    x1: f64,
    /// previous output
    y1: f64,
}

/// The discretised Oustaloup filter (Tustin prewarped at the band centre; see the module doc).
/// Stepping does no allocation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OustaloupFilter {
    design: Oustaloup,
    ts: f64,
    gain: f64,
    sections: Vec<Section>,
    /// gain * prod b0: how much of this sample's input appears in this sample's output
    ff: f64,
    /// this sample's output for a zero input (the free response of the state): the filter is linear, so
    /// its next output is `ff x + free` ([`OustaloupFilter::peek`]), two flops in the control law
    free: f64,
}

impl OustaloupFilter {
    /// The continuous design this filter realises.
    pub fn design(&self) -> &Oustaloup {
        &self.design
    }

    pub fn sample_time(&self) -> f64 {
        self.ts
    }

    /// Re-discretise for a new sample time, keeping the state (each section's last input and output).
    /// Fails, leaving the filter unchanged, when `ts` is not finite and > 0 or when the band centre is
    /// not below 0.9x the Nyquist frequency (the prewarp needs wc Ts/2 < pi/2).
    pub fn set_sample_time(&mut self, ts: f64) -> Result<(), String> {
        if !(ts.is_finite() && ts > 0.0) {
            return Err(format!("Oustaloup filter: sample time {ts} must be finite and > 0"));
        }
        let wc = self.design.centre();
        if wc * ts >= 0.9 * std::f64::consts::PI {
            return Err(format!(
                "Oustaloup filter: band centre sqrt(wL wH) = {wc} rad/s must lie below 0.9x the \
                 Nyquist frequency pi/Ts = {} rad/s (Ts = {ts} s)",
                std::f64::consts::PI / ts
            ));
        }
        let c = wc / (0.5 * wc * ts).tan();
        for (i, s) in self.sections.iter_mut().enumerate() {
            let z = self.design.corner(i, -1.0);
            let p = self.design.corner(i, 1.0);
            // (1 + s/z)/(1 + s/p) = (p/z)(s + z)/(s + p), s = c (1 - q)/(1 + q), q = z^-1
            let k = p / z / (c + p);
            s.b0 = k * (c + z);
            s.b1 = k * (z - c);
            s.a1 = (p - c) / (c + p);
        }
        self.ts = ts;
        self.ff = self.gain * self.sections.iter().map(|s| s.b0).product::<f64>();
        self.free = self.free_response();
        Ok(())
    }

    /// The output for a zero input from the current state.
    fn free_response(&self) -> f64 {
        let mut v = 0.0;
        for s in &self.sections {
            v = s.b0 * v + (s.b1 * s.x1 - s.a1 * s.y1);
        }
        self.gain * v
    }

    /// One sample: input x, output the approximation of D^r x (the value [`OustaloupFilter::peek`]
    /// gave). One pass over the sections advances their state and, from the new state, builds the free
    /// response of the next sample.
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        let out = self.peek(x);
        let (mut v, mut w) = (x, 0.0);
        for s in self.sections.iter_mut() {
            let y = s.b0 * v + (s.b1 * s.x1 - s.a1 * s.y1);
            s.x1 = v;
            s.y1 = y;
            w = s.b0 * w + (s.b1 * v - s.a1 * y);
            v = y;
        }
        self.free = self.gain * w;
        out
    }

    /// The output [`OustaloupFilter::step`] would give for input x, without advancing the state (for
    /// the controller's conditional update under saturation). Equals the cascade's output to rounding.
    #[inline]
    pub fn peek(&self, x: f64) -> f64 {
        self.ff * x + self.free
    }

    /// Zero state (zero initial conditions, as eq. 12 assumes).
    pub fn reset(&mut self) {
        for s in self.sections.iter_mut() {
            s.x1 = 0.0;
            s.y1 = 0.0;
        }
        self.free = 0.0;
    }

    /// The direct feedthrough: how much of this sample's input appears in this sample's output.
    pub fn feedthrough(&self) -> f64 {
        self.ff
    }

    /// H(e^{jwTs}) as (re, im), for w in rad/s.
    pub fn freq_response(&self, w: f64) -> (f64, f64) {
        let (c, s) = ((w * self.ts).cos(), -(w * self.ts).sin()); // q = e^{-jwTs}
        let mut re = self.gain;
        let mut im = 0.0;
        for sec in &self.sections {
            let (nr, ni) = (sec.b0 + sec.b1 * c, sec.b1 * s);
            let (dr, di) = (1.0 + sec.a1 * c, sec.a1 * s);
            let d2 = dr * dr + di * di;
            let (hr, hi) = ((nr * dr + ni * di) / d2, (ni * dr - nr * di) / d2);
            (re, im) = (re * hr - im * hi, re * hi + im * hr);
        }
        (re, im)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn db(x: f64) -> f64 {
        20.0 * x.log10()
    }

    fn logspace(a: f64, b: f64, n: usize) -> impl Iterator<Item = f64> {
        (0..n).map(move |i| a * (b / a).powf(i as f64 / (n - 1) as f64))
    }

    /// Largest |20 log10 |O(jw)| - 20 r log10 w| over [a, b] (dB).
    fn max_mag_err_db(o: &Oustaloup, a: f64, b: f64) -> f64 {
        logspace(a, b, 2001).map(|w| (db(o.mag_phase(w).0) - db(w.powf(o.r))).abs()).fold(0.0, f64::max)
    }

    #[test]
    fn magnitude_tracks_jw_pow_r_across_band() {
        // Standard gain, wL = 1, wH = 1000. Over the whole band the error is set by the band edges,
        // where any Oustaloup filter is about halfway between its flat asymptote and |w|^r (about
        // 3 dB * |r| for large N); one decade inside the edges it is the ripple, which N reduces.
        for r in [0.6, -0.4, 0.3, -0.9, 0.95] {
            let o1 = Oustaloup::new(r, 1.0, 1000.0, 1, GainConvention::Standard).unwrap();
            let o4 = Oustaloup { n: 4, ..o1.clone() };
            let (f1, f4) = (max_mag_err_db(&o1, 1.0, 1000.0), max_mag_err_db(&o4, 1.0, 1000.0));
            let (i1, i4) = (max_mag_err_db(&o1, 10.0, 100.0), max_mag_err_db(&o4, 10.0, 100.0));
            println!(
                "Oustaloup r = {r:5}: max |dB error| vs |w|^r: over [1, 1000] rad/s N=1 {f1:.3}, N=4 {f4:.3}; \
                 over [10, 100] N=1 {i1:.3}, N=4 {i4:.4}"
            );
            let a = r.abs();
            assert!(f1 <= 3.1 * a && f4 <= 3.1 * a, "full band, r={r}: {f1} {f4}");
            assert!(i1 <= 1.5 * a, "inner band, N=1, r={r}: {i1}");
            assert!(i4 <= 0.05 * a, "inner band, N=4, r={r}: {i4}");
        }
    }

    #[test]
    fn standard_gain_exact_at_band_centre_and_paper_gain_off_by_7_94() {
        let s = Oustaloup::new(0.6, 1.0, 1000.0, 1, GainConvention::Standard).unwrap();
        let p = Oustaloup { gain: GainConvention::Paper, ..s.clone() };
        let wc = s.centre();
        let ms = s.mag_phase(wc).0;
        assert!((ms / wc.powf(0.6) - 1.0).abs() < 1e-12, "{ms}");
        let ratio = ms / p.mag_phase(wc).0;
        println!("Standard/Paper gain ratio at r = 0.6, wL = 1, wH = 1000: {ratio:.4}");
        assert!((ratio - 1000f64.sqrt().powf(0.6)).abs() < 1e-9);
        assert!((ratio - 7.943).abs() < 1e-3);
        // the Paper convention matches (s/31.6)^r instead
        for w in [3.0, 31.6, 300.0] {
            let m = p.mag_phase(w).0;
            assert!((db(m) - db((w / wc).powf(0.6))).abs() < 1.5, "{w}");
        }
        // they agree when wL wH = 1
        let a = Oustaloup::new(0.6, 0.01, 100.0, 2, GainConvention::Standard).unwrap();
        let b = Oustaloup { gain: GainConvention::Paper, ..a.clone() };
        assert!((a.gain() - b.gain()).abs() < 1e-12);
    }

    #[test]
    fn poles_and_zeros_follow_eqs_14_15() {
        let o = Oustaloup::new(0.6, 1.0, 1000.0, 1, GainConvention::Standard).unwrap();
        let (p, z) = (o.poles(), o.zeros());
        assert_eq!(p.len(), 3);
        for (i, k) in (-1i32..=1).enumerate() {
            let wp = 1000f64.powf((k as f64 + 1.0 + 0.5 + 0.3) / 3.0);
            let wz = 1000f64.powf((k as f64 + 1.0 + 0.5 - 0.3) / 3.0);
            assert!((p[i] / wp - 1.0).abs() < 1e-14 && (z[i] / wz - 1.0).abs() < 1e-14);
            assert!(z[i] < p[i]); // r > 0: zero first, a lead section
        }
        // DC and high-frequency limits
        let (m0, _) = o.mag_phase(0.0);
        let (minf, _) = o.mag_phase(1e12);
        assert!((m0 - 1.0).abs() < 1e-12);
        assert!((minf / 1000f64.powf(0.6) - 1.0).abs() < 1e-6);
        // phase near r*90 deg at the centre
        let ph = o.mag_phase(o.centre()).1.to_degrees();
        assert!((ph - 54.0).abs() < 6.0, "{ph}");
        let o4 = Oustaloup { n: 4, ..o.clone() };
        let ph4 = o4.mag_phase(o4.centre()).1.to_degrees();
        assert!((ph4 - 54.0).abs() < 3.0, "{ph4}");
    }

    #[test]
    fn discrete_matches_continuous_below_nyquist() {
        for (r, n, ts) in [(0.6, 1, 1e-4), (-0.4, 1, 1e-4), (0.6, 4, 1e-4), (0.6, 1, 1e-3)] {
            let o = Oustaloup::new(r, 1.0, 1000.0, n, GainConvention::Standard).unwrap();
            let f = o.discretize(ts).unwrap();
            let nyq = std::f64::consts::PI / ts;
            let mut worst_band: f64 = 0.0;
            let mut worst_all: f64 = 0.0;
            for w in logspace(0.01, 0.5 * nyq, 400) {
                let (cr, ci) = o.freq_response(w);
                let (dr, di) = f.freq_response(w);
                // relative complex error
                let err = ((cr - dr).hypot(ci - di)) / cr.hypot(ci);
                worst_all = worst_all.max(err);
                if w <= o.wh {
                    worst_band = worst_band.max(err);
                }
            }
            println!(
                "discrete (Tustin, prewarp at wc) vs continuous, r = {r}, N = {n}, Ts = {ts}: \
                 max relative error {worst_band:.2e} over [0.01, wH], {worst_all:.2e} up to Nyquist/2"
            );
            // bilinear warping: the error grows as (w Ts)^2 / 12
            let bound_band = 0.05 * (o.wh * ts).powi(2) + 1e-9;
            assert!(worst_band < bound_band, "{worst_band} vs {bound_band}");
            assert!(worst_all < 0.2, "{worst_all}");
            // exact at the prewarp frequency
            let (cr, ci) = o.freq_response(o.centre());
            let (dr, di) = f.freq_response(o.centre());
            assert!((cr - dr).hypot(ci - di) < 1e-10 * cr.hypot(ci));
        }
    }

    #[test]
    fn affine_peek_equals_the_cascade() {
        // peek = ff x + free must be the cascade's output for x, from any state, to rounding.
        for (r, n) in [(0.6, 1), (-0.4, 3), (0.95, 7)] {
            let o = Oustaloup::new(r, 1.0, 1000.0, n, GainConvention::Standard).unwrap();
            let mut f = o.discretize(1e-4).unwrap();
            let cascade = |f: &OustaloupFilter, x: f64| {
                let mut v = x;
                for s in &f.sections {
                    v = s.b0 * v + s.b1 * s.x1 - s.a1 * s.y1;
                }
                f.gain * v
            };
            for k in 0..2000 {
                let x = (k as f64 * 0.013).sin() * 3.0 + if k % 97 == 0 { 5.0 } else { 0.0 };
                let expect = cascade(&f, x);
                let got = f.peek(x);
                assert!((got - expect).abs() <= 1e-12 * (1.0 + expect.abs()), "r {r} N {n} k {k}: {got} vs {expect}");
                assert_eq!(f.step(x), got);
                if k == 1000 {
                    f.set_sample_time(2e-4).unwrap();
                }
            }
        }
    }

    #[test]
    fn time_domain_matches_its_frequency_response() {
        let o = Oustaloup::new(0.6, 1.0, 1000.0, 1, GainConvention::Standard).unwrap();
        let ts = 1e-4;
        let mut f = o.discretize(ts).unwrap();
        // step: final value = DC gain K = 1, first sample = feedthrough; peek does not advance
        // (step's output is peek's by construction; affine_peek_equals_the_cascade checks peek
        // against the cascade itself)
        let p0 = f.peek(1.0);
        assert_eq!(p0, f.peek(1.0));
        let y0 = f.step(1.0);
        assert!((y0 - f.feedthrough()).abs() < 1e-12);
        let mut y = y0;
        for _ in 0..200_000 {
            y = f.step(1.0);
        }
        assert!((y - 1.0).abs() < 1e-6, "{y}");
        // a sinusoid at 200 rad/s: steady-state amplitude and phase from the discrete response
        f.reset();
        let w = 200.0;
        let (hr, hi) = f.freq_response(w);
        let mut maxerr: f64 = 0.0;
        for k in 0..100_000 {
            let t = k as f64 * ts;
            let y = f.step((w * t).sin());
            if k > 80_000 {
                let expect = hr * (w * t).sin() + hi * (w * t).cos();
                maxerr = maxerr.max((y - expect).abs());
            }
        }
        assert!(maxerr < 1e-6, "{maxerr}");
    }

    #[test]
    fn negative_order_is_a_fractional_integral() {
        let o = Oustaloup::new(-0.4, 1.0, 1000.0, 1, GainConvention::Standard).unwrap();
        // decreasing magnitude across the band, lagging phase
        let (m1, p1) = o.mag_phase(10.0);
        let (m2, _) = o.mag_phase(100.0);
        assert!(m2 < m1 && p1 < 0.0);
        assert!((m1 / m2 - 10f64.powf(0.4)).abs() < 0.2);
        // D^-0.4 followed by D^0.6 approximates D^0.2 within the band
        let a = Oustaloup::new(0.6, 1.0, 1000.0, 4, GainConvention::Standard).unwrap();
        let b = Oustaloup { r: -0.4, ..a.clone() };
        let w = 31.6;
        let m = a.mag_phase(w).0 * b.mag_phase(w).0;
        assert!((db(m) - db(w.powf(0.2))).abs() < 0.1);
    }

    #[test]
    fn sample_time_change_keeps_dc_steady_state_and_clone_continues_identically() {
        let o = Oustaloup::new(0.6, 1.0, 1000.0, 1, GainConvention::Standard).unwrap();
        let mut f = o.discretize(1e-4).unwrap();
        for _ in 0..300_000 {
            f.step(2.0);
        }
        let y_before = f.step(2.0);
        f.set_sample_time(1e-3).unwrap();
        assert_eq!(f.sample_time(), 1e-3);
        let y_after = f.step(2.0);
        assert!((y_after - y_before).abs() < 1e-9, "{y_before} {y_after}");
        let mut g = f.clone();
        for k in 0..100 {
            let x = (k as f64 * 0.37).sin();
            assert_eq!(f.step(x).to_bits(), g.step(x).to_bits());
        }
    }

    #[test]
    fn bad_designs_and_sample_times_are_rejected() {
        let g = GainConvention::Standard;
        assert!(Oustaloup::new(1.0, 1.0, 1000.0, 1, g).unwrap_err().contains("r = 1"));
        assert!(Oustaloup::new(-1.0, 1.0, 1000.0, 1, g).is_err());
        assert!(Oustaloup::new(f64::NAN, 1.0, 1000.0, 1, g).is_err());
        assert!(Oustaloup::new(0.5, 0.0, 1000.0, 1, g).unwrap_err().contains("wL"));
        assert!(Oustaloup::new(0.5, 10.0, 10.0, 1, g).unwrap_err().contains("wH"));
        assert!(Oustaloup::new(0.5, 1.0, f64::INFINITY, 1, g).is_err());
        assert!(Oustaloup::new(0.5, 1.0, 1000.0, MAX_N + 1, g).unwrap_err().contains("N ="));
        let o = Oustaloup::new(0.5, 1.0, 1000.0, 1, g).unwrap();
        assert!(o.discretize(0.0).unwrap_err().contains("sample time"));
        assert!(o.discretize(f64::NAN).is_err());
        assert!(o.discretize(0.1).unwrap_err().contains("Nyquist"));
        let mut f = o.discretize(1e-4).unwrap();
        let before = f.clone();
        assert!(f.set_sample_time(-1.0).is_err());
        assert_eq!(f, before);
        assert_eq!(GainConvention::try_from(2), Ok(GainConvention::Standard));
        assert!(GainConvention::try_from(3).is_err());
    }
}
