//! The Duhem hysteresis model of the paper (eq. 7) under a zero-order-hold input (docs/design.md, "The Duhem model under a zero-order hold").
//!
//! ```text
//! dx/dt = a0 x + a1 u + a2 h + phi
//! dh/dt = alpha |du/dt| (f(u) - h) + du/dt g(u)
//! ```
//!
//! With u held between samples, du/dt = 0 there, so h only changes across the input's jumps and the
//! model is rate-independent: across a jump u0 -> u1 (sign s), h solves the u-domain ODE
//! `dh/du = s alpha (f(u) - h) + g(u)` ([`hysteresis_jump`]). Between jumps u and h are constant and x
//! is advanced exactly ([`LinearStep`]).

use serde::{Deserialize, Serialize};

/// Maximum number of polynomial coefficients of f and g (orders p, q <= MAX_COEFFS - 1).
pub const MAX_COEFFS: usize = 8;

/// Parameters of eq. 7. `f[0..=p]` are f0..fp of f(u) = sum f_i u^i, `g[0..=q]` likewise (eq. 6);
/// coefficients above the order are ignored.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DuhemParams {
    /// 1/s
    pub a0: f64,
    /// µm/(V s)
    pub a1: f64,
    /// µm/(V s) (h is in V)
    pub a2: f64,
    /// 1/V
    pub alpha: f64,
    /// Serialised as all MAX_COEFFS entries; a shorter list (e.g. `f = [f0, f1, f2, f3]` in TOML)
    /// deserialises with the rest zero.
    #[serde(with = "coeffs")]
    pub f: [f64; MAX_COEFFS],
    #[serde(with = "coeffs")]
    pub g: [f64; MAX_COEFFS],
    pub p: usize,
    pub q: usize,
}

mod coeffs {
    use super::MAX_COEFFS;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(c: &[f64; MAX_COEFFS], s: S) -> Result<S::Ok, S::Error> {
        c.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; MAX_COEFFS], D::Error> {
        let v = Vec::<f64>::deserialize(d)?;
        if v.len() > MAX_COEFFS {
            return Err(serde::de::Error::custom(format!(
                "at most {MAX_COEFFS} polynomial coefficients, got {}",
                v.len()
            )));
        }
        let mut c = [0.0; MAX_COEFFS];
        c[..v.len()].copy_from_slice(&v);
        Ok(c)
    }
}

impl Default for DuhemParams {
    fn default() -> Self {
        Self::nominal()
    }
}

/// Horner evaluation of `c[0..=n]`.
#[inline(always)]
fn horner(c: &[f64; MAX_COEFFS], n: usize, u: f64) -> f64 {
    let mut acc = c[n];
    let mut i = n;
    while i > 0 {
        i -= 1;
        acc = acc * u + c[i];
    }
    acc
}

impl DuhemParams {
    /// The nominal 36 µm stage of docs/design.md, "The nominal stage" (p = 3, q = 2).
    pub fn nominal() -> Self {
        let mut f = [0.0; MAX_COEFFS];
        f[..4].copy_from_slice(&[-1.975, 0.92, 0.012, -0.0002]);
        let mut g = [0.0; MAX_COEFFS];
        g[..3].copy_from_slice(&[0.28, 0.010, -0.0010]);
        Self { a0: -2000.0, a1: 6140.0, a2: 3380.0, alpha: 0.30, f, g, p: 3, q: 2 }
    }

    /// The same parameters with p and q set to the highest non-zero coefficient of f and g (the FMUs
    /// carry f0..f7 and g0..g7; trailing zeros would only cost multiplications).
    pub fn with_orders_from_coefficients(mut self) -> Self {
        self.p = (0..MAX_COEFFS).rev().find(|&i| self.f[i] != 0.0).unwrap_or(0);
        self.q = (0..MAX_COEFFS).rev().find(|&i| self.g[i] != 0.0).unwrap_or(0);
        self
    }

    /// f(u) = sum_{i<=p} f_i u^i (eq. 6).
    #[inline]
    pub fn f(&self, u: f64) -> f64 {
        horner(&self.f, self.p.min(MAX_COEFFS - 1), u)
    }

    /// g(u) = sum_{j<=q} g_j u^j (eq. 6).
    #[inline]
    pub fn g(&self, u: f64) -> f64 {
        horner(&self.g, self.q.min(MAX_COEFFS - 1), u)
    }

    /// Static (DC) map of the linear part at rest: x = -(a1 u + a2 h)/a0 (None if a0 = 0).
    pub fn static_x(&self, u: f64, h: f64) -> Option<f64> {
        (self.a0 != 0.0).then(|| -(self.a1 * u + self.a2 * h) / self.a0)
    }

    /// Checks the parameters; the message names the offending one.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [("a0", self.a0), ("a1", self.a1), ("a2", self.a2), ("alpha", self.alpha)] {
            if !v.is_finite() {
                return Err(format!("Duhem parameter {name} must be finite, got {v}"));
            }
        }
        if self.a1 == 0.0 {
            // The controllers divide by a1 (eq. 19-21; docs/design.md, "Sign of a1").
            return Err("Duhem parameter a1 must be non-zero".into());
        }
        if self.alpha < 0.0 {
            return Err(format!("Duhem parameter alpha must be >= 0, got {}", self.alpha));
        }
        if self.p >= MAX_COEFFS {
            return Err(format!("Duhem order p = {} exceeds the maximum {}", self.p, MAX_COEFFS - 1));
        }
        if self.q >= MAX_COEFFS {
            return Err(format!("Duhem order q = {} exceeds the maximum {}", self.q, MAX_COEFFS - 1));
        }
        for (i, v) in self.f[..=self.p].iter().enumerate() {
            if !v.is_finite() {
                return Err(format!("Duhem coefficient f{i} must be finite, got {v}"));
            }
        }
        for (j, v) in self.g[..=self.q].iter().enumerate() {
            if !v.is_finite() {
                return Err(format!("Duhem coefficient g{j} must be finite, got {v}"));
            }
        }
        Ok(())
    }
}

/// 1/k for k < 64 (INV[0] unused).
const INV: [f64; 64] = {
    let mut t = [0.0; 64];
    let mut k = 1;
    while k < 64 {
        t[k] = 1.0 / k as f64;
        k += 1;
    }
    t
};

/// |z| up to which [`apply`] sums each Phi_k's series (k = 0..=N) with a fixed SMALL_Z_TERMS terms. The
/// first term left out, z^7 k!/(k+8)!, is at most 2^-42/40320 < 2^-54 of Phi_k's leading 1/(k+1) (worst
/// case k = 0), so the cut is below rounding.
const SMALL_Z: f64 = 1.0 / 64.0;
const SMALL_Z_TERMS: usize = 7;

/// PHI_SERIES[N][j] = N!/(j+N+1)!, the series coefficients of Phi_N(z) = sum_j z^j N!/(j+N+1)!.
const PHI_SERIES: [[f64; SMALL_Z_TERMS]; MAX_COEFFS] = {
    let mut t = [[0.0; SMALL_Z_TERMS]; MAX_COEFFS];
    let mut n = 0;
    while n < MAX_COEFFS {
        let mut c = 1.0 / (n + 1) as f64;
        let mut j = 0;
        while j < SMALL_Z_TERMS {
            t[n][j] = c;
            c /= (n + j + 2) as f64;
            j += 1;
        }
        n += 1;
    }
    t
};

/// Runs `$f::<N>($args)` with N = max(p, q), so the per-degree loops unroll (the nominal p = 3,
/// q = 2 runs N = 3).
macro_rules! by_degree {
    ($n:expr, $f:ident($($a:expr),*)) => {
        match $n {
            0 => $f::<0>($($a),*),
            1 => $f::<1>($($a),*),
            2 => $f::<2>($($a),*),
            3 => $f::<3>($($a),*),
            4 => $f::<4>($($a),*),
            5 => $f::<5>($($a),*),
            6 => $f::<6>($($a),*),
            _ => $f::<7>($($a),*),
        }
    };
}

/// The exact jump from one (u0, h0) in one direction, split so that the part that depends only on the
/// start is done once: the Taylor coefficients of r = c f + g (c = s alpha) at u0. The observer's
/// Newton solve evaluates several u1 from the same start (and its predictor needs r(u0), r'(u0)),
/// so it builds this once per sample instead of once per evaluation.
///
/// Variation of constants for h' + c h = r(u) from u0 with d = u1 - u0, z = -c d:
/// h1 = e^z h0 + d sum_k t_k d^k Phi_k(z), where t_k are the Taylor coefficients of r at u0 and
/// Phi_k(z) = int_0^1 e^{z(1-th)} th^k dth = k! phi_{k+1}(z), the exponential-integrator functions
/// (Phi_0 = (e^z - 1)/z, Phi_{k-1} = (1 + z Phi_k)/k). This equals the brief's polynomial form
/// P(u1) + (h0 - P(u0)) e^z (P' + c P = r), but stays exact as alpha -> 0 (where P's coefficients
/// ~ 1/alpha^(n+1) would cancel catastrophically) and needs no exp for the small per-sample jumps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JumpFrom {
    u0: f64,
    h0: f64,
    /// s alpha: +alpha for u1 >= u0 (`up`), -alpha below
    c: f64,
    up: bool,
    /// max(p, q)
    n: usize,
    /// t[k] = r^(k)(u0)/k!, zero above n
    t: [f64; MAX_COEFFS],
}

impl JumpFrom {
    /// The start (u0, h0) and direction: `up` serves u1 >= u0, `!up` serves u1 < u0.
    #[inline]
    pub fn new(p: &DuhemParams, u0: f64, h0: f64, up: bool) -> Self {
        let pn = p.p.min(MAX_COEFFS - 1);
        let qn = p.q.min(MAX_COEFFS - 1);
        let n = pn.max(qn);
        let c = if up { p.alpha } else { -p.alpha };
        let t = by_degree!(n, taylor_shift(p, pn, qn, c, u0));
        Self { u0, h0, c, up, n, t }
    }

    /// s alpha of this direction.
    #[inline]
    pub fn c(&self) -> f64 {
        self.c
    }

    /// Whether this serves u1 >= u0 (else u1 < u0).
    #[inline]
    pub fn up(&self) -> bool {
        self.up
    }

    /// True when u1 lies on this direction's side of u0 (the side `hysteresis_jump` would pick).
    #[inline]
    pub fn serves(&self, u1: f64) -> bool {
        (u1 >= self.u0) == self.up
    }

    /// r(u0) = c f(u0) + g(u0).
    #[inline]
    pub fn r0(&self) -> f64 {
        self.t[0]
    }

    /// r'(u0) = c f'(u0) + g'(u0).
    #[inline]
    pub fn dr0(&self) -> f64 {
        self.t[1]
    }

    /// (h1, dh1/du1) at u1, which must be on this direction's side ([`JumpFrom::serves`]); on the other
    /// side the result is the wrong branch's. dh1/du1 = c (f(u1) - h1) + g(u1), the ODE at u1.
    #[inline]
    pub fn eval(&self, u1: f64) -> (f64, f64) {
        let (h1, r1) = by_degree!(self.n, apply(&self.t, self.c, u1 - self.u0, self.h0));
        (h1, r1 - self.c * h1)
    }
}

/// BINOM[i][k] = i choose k.
const BINOM: [[f64; MAX_COEFFS]; MAX_COEFFS] = {
    let mut b = [[0.0; MAX_COEFFS]; MAX_COEFFS];
    let mut i = 0;
    while i < MAX_COEFFS {
        b[i][0] = 1.0;
        let mut k = 1;
        while k <= i {
            b[i][k] = b[i - 1][k - 1] + if k < i { b[i - 1][k] } else { 0.0 };
            k += 1;
        }
        i += 1;
    }
    b
};

/// Monomial coefficients of r = c f + g, then their Taylor shift to u0: t[k] = r^(k)(u0)/k! =
/// sum_(i>=k) (i choose k) r_i u0^(i-k). Written as independent sums over the powers of u0 rather than
/// repeated synthetic division, whose 2N-1 dependent multiply-adds sit on the observer's loop-carried
/// chain (u_prev, h_prev -> this shift -> the next u).
#[inline(always)]
fn taylor_shift<const N: usize>(p: &DuhemParams, pn: usize, qn: usize, c: f64, u0: f64) -> [f64; MAX_COEFFS] {
    let mut rc = [0.0; MAX_COEFFS];
    for (i, ri) in rc.iter_mut().enumerate().take(N + 1) {
        let fi = if i <= pn { p.f[i] } else { 0.0 };
        let gi = if i <= qn { p.g[i] } else { 0.0 };
        *ri = c * fi + gi;
    }
    let mut pw = [1.0; MAX_COEFFS];
    for j in 1..=N {
        pw[j] = pw[j - 1] * u0;
    }
    let mut t = [0.0; MAX_COEFFS];
    for (k, tk) in t.iter_mut().enumerate().take(N + 1) {
        let mut acc = rc[k];
        for i in k + 1..=N {
            acc += BINOM[i][k] * rc[i] * pw[i - k];
        }
        *tk = acc;
    }
    t
}

/// The jump by d = u1 - u0 from the shifted coefficients: (h1, r(u1)).
#[inline(always)]
fn apply<const N: usize>(t: &[f64; MAX_COEFFS], c: f64, d: f64, h0: f64) -> (f64, f64) {
    let z = -c * d;
    let mut phi = [0.0; MAX_COEFFS];
    if z.abs() <= SMALL_Z {
        // The per-sample case (|z| ~ 1e-4 at 10 kHz): each Phi_k from its own series cut after
        // SMALL_Z_TERMS terms, by Estrin's scheme. The N + 1 short polynomials run side by side, where a
        // backward recurrence from Phi_N would chain them: this jump lies on the loop-carried chain of
        // both the observer and the plant, so its depth, not its flop count, sets the step time.
        let z2 = z * z;
        let z4 = z2 * z2;
        for (k, pk) in phi.iter_mut().enumerate().take(N + 1) {
            let s = &PHI_SERIES[k];
            *pk = ((s[0] + z * s[1]) + z2 * (s[2] + z * s[3])) + z4 * ((s[4] + z * s[5]) + z2 * s[6]);
        }
    } else if z.abs() <= 2.0 {
        // Series for Phi_N = sum_j z^j N!/(j+N+1)!, then the stable backward recurrence.
        phi[N] = {
            // Multiplying by reciprocals (no divides) keeps the jump cheap; |z| <= 2 converges to
            // rounding in fewer than 40 terms.
            let mut term = INV[N + 1];
            let mut sum = term;
            for inv in &INV[N + 2..] {
                term *= z * inv;
                let next = sum + term;
                if next == sum {
                    break;
                }
                sum = next;
            }
            sum
        };
        let mut k = N;
        while k > 0 {
            phi[k - 1] = (z * phi[k] + 1.0) * INV[k];
            k -= 1;
        }
    } else {
        // |z| > 2: the forward recurrence Phi_k = (k Phi_{k-1} - 1)/z amplifies errors by k/|z| < 4.
        phi[0] = z.exp_m1() / z;
        for k in 1..=N {
            phi[k] = (k as f64 * phi[k - 1] - 1.0) / z;
        }
    }

    // h1 = h0 + d (-c h0 Phi_0 + sum_k t_k d^k Phi_k): increment form, no cancellation for small d.
    // The sum over k as two Horner chains in d^2 (even and odd k), half as deep.
    let d2 = d * d;
    let (mut even, mut odd) = (0.0, 0.0);
    let mut k = N + 1;
    while k > 0 {
        k -= 1;
        if k.is_multiple_of(2) {
            even = even * d2 + t[k] * phi[k];
        } else {
            odd = odd * d2 + t[k] * phi[k];
        }
    }
    let acc = even + d * odd;
    let mut r1 = t[N];
    let mut k = N;
    while k > 0 {
        k -= 1;
        r1 = r1 * d + t[k];
    }
    let h1 = d * (acc - c * h0 * phi[0]) + h0;
    (h1, r1)
}

/// Exact h after the input jumps from u0 to u1 with h = h0 before it (eq. 7 under a ZOH input):
/// the solution at u1 of dh/du = s alpha (f(u) - h) + g(u), s = sign(u1 - u0), h(u0) = h0.
/// alpha = 0 gives h0 + the integral of g. Exact to rounding for any jump size.
#[inline]
pub fn hysteresis_jump(p: &DuhemParams, u0: f64, u1: f64, h0: f64) -> f64 {
    if u1 == u0 {
        return h0;
    }
    jump(p, u0, u1, h0).0
}

/// [`hysteresis_jump`] and dh1/du1 = s alpha (f(u1) - h1) + g(u1) (the u-domain ODE at u1), for the
/// Newton solve of the observer loop (docs/design.md, "The observer in the control law"). At u1 == u0 the derivative is one-sided; the
/// increasing branch (s = +1) is returned.
#[inline]
pub fn hysteresis_jump_with_derivative(p: &DuhemParams, u0: f64, u1: f64, h0: f64) -> (f64, f64) {
    let (h1, r1) = jump(p, u0, u1, h0);
    let c = if u1 >= u0 { p.alpha } else { -p.alpha };
    (h1, r1 - c * h1)
}

/// One-off jump: [`JumpFrom::new`] then [`JumpFrom::eval`] with a single dispatch on the degree
/// (the plant's per-sample path). Returns (h1, r(u1)).
#[inline(always)]
fn jump(p: &DuhemParams, u0: f64, u1: f64, h0: f64) -> (f64, f64) {
    let pn = p.p.min(MAX_COEFFS - 1);
    let qn = p.q.min(MAX_COEFFS - 1);
    by_degree!(pn.max(qn), jump_n(p, pn, qn, u0, u1, h0))
}

#[inline(always)]
fn jump_n<const N: usize>(p: &DuhemParams, pn: usize, qn: usize, u0: f64, u1: f64, h0: f64) -> (f64, f64) {
    let c = if u1 >= u0 { p.alpha } else { -p.alpha };
    apply::<N>(&taylor_shift::<N>(p, pn, qn, c, u0), c, u1 - u0, h0)
}

/// Exact advance of dx/dt = a0 x + drive over a fixed step h with the drive held constant
/// (drive = a1 u + a2 h + phi, all constant under ZOH): x(t+h) = e^(a0 h) x + (e^(a0 h) - 1)/a0 drive.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinearStep {
    pub a0: f64,
    pub h: f64,
    /// e^(a0 h)
    pub decay: f64,
    /// (e^(a0 h) - 1)/a0, -> h as a0 -> 0
    pub gain: f64,
}

impl LinearStep {
    pub fn new(a0: f64, h: f64) -> Self {
        let x = a0 * h;
        let gain = if x == 0.0 {
            h
        } else {
            // expm1 keeps the gain accurate for |a0 h| << 1.
            x.exp_m1() / a0
        };
        Self { a0, h, decay: x.exp(), gain }
    }

    #[inline(always)]
    pub fn advance(&self, x: f64, drive: f64) -> f64 {
        self.decay * x + self.gain * drive
    }
}

/// State of eq. 7 between samples: x (µm), h (V), and the held input u (V) that h belongs to.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DuhemState {
    pub x: f64,
    pub h: f64,
    pub u: f64,
}

impl DuhemState {
    /// One ZOH sample: u held over [t, t+ts), phi the disturbance (µm/s).
    #[inline]
    pub fn step(&mut self, p: &DuhemParams, lin: &LinearStep, u: f64, phi: f64) {
        self.h = hysteresis_jump(p, self.u, u, self.h);
        self.u = u;
        let drive = p.a1 * u + (p.a2 * self.h + phi);
        self.x = lin.advance(self.x, drive);
    }
}

/// Simulates eq. 7 with `u[k]` held over [k ts, (k+1) ts) from `init` (init.u is the input held
/// before t = 0). Returns x(k ts) for each k, i.e. `out[0] = init.x` and `out[k]` is the response
/// to u[0..k] -- the convention of a recording where each row holds the input applied at that
/// instant and the output measured at that instant.
pub fn simulate_zoh(p: &DuhemParams, u: &[f64], ts: f64, init: DuhemState) -> Vec<f64> {
    let lin = LinearStep::new(p.a0, ts);
    let mut st = init;
    let mut out = Vec::with_capacity(u.len());
    for &uk in u {
        out.push(st.x);
        st.step(p, &lin, uk, 0.0);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Fine RK4 of dh/du = s alpha (f - h) + g in u.
    fn rk4(p: &DuhemParams, u0: f64, u1: f64, h0: f64, n: usize) -> f64 {
        let s = if u1 >= u0 { 1.0 } else { -1.0 };
        let rhs = |u: f64, h: f64| s * p.alpha * (p.f(u) - h) + p.g(u);
        let du = (u1 - u0) / n as f64;
        let mut h = h0;
        for i in 0..n {
            let u = u0 + du * i as f64;
            let k1 = rhs(u, h);
            let k2 = rhs(u + du / 2.0, h + du / 2.0 * k1);
            let k3 = rhs(u + du / 2.0, h + du / 2.0 * k2);
            let k4 = rhs(u + du, h + du * k3);
            h += du / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        h
    }

    fn with_alpha(alpha: f64) -> DuhemParams {
        DuhemParams { alpha, ..DuhemParams::nominal() }
    }

    #[test]
    fn jump_matches_rk4() {
        // Tolerance 1e-10 V: RK4 with 20000 steps over <= 10 V has a global error ~1e-13.
        let jumps = [
            (0.0, 9.0, 0.0),
            (9.0, 0.0, 4.0),
            (2.0, 2.001, 0.3),
            (5.0, 4.9999, -1.0),
            (-3.0, 8.0, 2.0),
            (7.0, 1.0, -2.0),
        ];
        for alpha in [0.0, 1e-9, 0.3, 1.0, 5.0] {
            let p = with_alpha(alpha);
            for &(u0, u1, h0) in &jumps {
                let exact = hysteresis_jump(&p, u0, u1, h0);
                let reference = rk4(&p, u0, u1, h0, 20_000);
                assert!(
                    (exact - reference).abs() < 1e-10,
                    "alpha {alpha}, {u0}->{u1}, h0 {h0}: {exact} vs rk4 {reference}"
                );
            }
        }
    }

    #[test]
    fn alpha_zero_is_integral_of_g() {
        let p = with_alpha(0.0);
        let big_g = |u: f64| 0.28 * u + 0.010 * u * u / 2.0 - 0.0010 * u * u * u / 3.0;
        for (u0, u1) in [(0.0, 9.0), (9.0, 1.0), (3.0, 3.5)] {
            let h = hysteresis_jump(&p, u0, u1, 0.5);
            assert!((h - (0.5 + big_g(u1) - big_g(u0))).abs() < 1e-13);
        }
    }

    #[test]
    fn matches_polynomial_particular_solution() {
        // The brief's form: P' + c P = c f + g, h1 = P(u1) + (h0 - P(u0)) e^{-c (u1-u0)}.
        let p = DuhemParams::nominal();
        for (u0, u1, h0) in [(0.0, 9.0, 0.0), (9.0, 2.0, 3.0)] {
            let s: f64 = if u1 > u0 { 1.0 } else { -1.0 };
            let c = s * p.alpha;
            // P = sum_k (-1)^k r^(k)/c^(k+1); derivatives by the closed-form polynomial coefficients.
            let mut coeff = [0.0; 4];
            for (i, ci) in coeff.iter_mut().enumerate() {
                *ci = c * p.f[i] + p.g[i];
            }
            let deriv = |u: f64, k: usize| -> f64 {
                (k..4)
                    .map(|i| {
                        let fall: f64 = ((i - k + 1)..=i).map(|m| m as f64).product();
                        coeff[i] * fall * u.powi((i - k) as i32)
                    })
                    .sum()
            };
            let big_p =
                |u: f64| -> f64 { (0..4).map(|k| (-1f64).powi(k as i32) * deriv(u, k) / c.powi(k as i32 + 1)).sum() };
            let closed = big_p(u1) + (h0 - big_p(u0)) * (-c * (u1 - u0)).exp();
            assert!((hysteresis_jump(&p, u0, u1, h0) - closed).abs() < 1e-11);
        }
    }

    #[test]
    fn derivative_matches_finite_difference() {
        for alpha in [0.0, 0.3, 2.0] {
            let p = with_alpha(alpha);
            for &(u0, u1, h0) in &[(0.0, 4.0, 0.0), (8.0, 3.0, 2.5), (1.0, 1.2, -0.4)] {
                let (h1, d) = hysteresis_jump_with_derivative(&p, u0, u1, h0);
                assert_eq!(h1, hysteresis_jump(&p, u0, u1, h0));
                let e = 1e-6;
                let fd = (hysteresis_jump(&p, u0, u1 + e, h0) - hysteresis_jump(&p, u0, u1 - e, h0)) / (2.0 * e);
                assert!((d - fd).abs() < 1e-7, "alpha {alpha}: {d} vs fd {fd}");
            }
        }
        // At u1 == u0: the increasing branch.
        let p = DuhemParams::nominal();
        let (h1, d) = hysteresis_jump_with_derivative(&p, 2.0, 2.0, 0.7);
        assert_eq!(h1, 0.7);
        assert!((d - (p.alpha * (p.f(2.0) - 0.7) + p.g(2.0))).abs() < 1e-14);
    }

    #[test]
    fn taylor_shift_equals_synthetic_division() {
        // The direct sums over powers of u0 against the textbook repeated synthetic division.
        fn direct<const N: usize>(p: &DuhemParams, c: f64, u0: f64) -> [f64; MAX_COEFFS] {
            taylor_shift::<N>(p, p.p, p.q, c, u0)
        }
        let mut p = DuhemParams::nominal();
        p.f = [-1.975, 0.92, 0.012, -0.0002, 3e-5, -2e-6, 1e-7, -4e-9];
        p.g = [0.28, 0.010, -0.0010, 2e-5, -1e-6, 5e-8, 0.0, 0.0];
        for n in 0..MAX_COEFFS {
            p.p = n;
            p.q = n.min(5);
            for c in [0.3, -0.3, 0.0] {
                for u0 in [-3.0, 0.0, 0.7, 4.2, 9.9] {
                    let mut t = [0.0; MAX_COEFFS];
                    for (i, ti) in t.iter_mut().enumerate().take(n + 1) {
                        *ti = c * if i <= p.p { p.f[i] } else { 0.0 } + if i <= p.q { p.g[i] } else { 0.0 };
                    }
                    for k in 0..n {
                        for i in (k..n).rev() {
                            t[i] += t[i + 1] * u0;
                        }
                    }
                    let got = by_degree!(n, direct(&p, c, u0));
                    for k in 0..=n {
                        let scale: f64 =
                            (k..=n).map(|i| (BINOM[i][k] * t[i].abs().max(1e-300)).abs()).sum::<f64>().max(1.0)
                                * (1.0 + u0.abs()).powi((n - k) as i32);
                        assert!(
                            (got[k] - t[k]).abs() <= 1e-14 * scale,
                            "N {n} c {c} u0 {u0} k {k}: {} vs {}",
                            got[k],
                            t[k]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn jump_from_reuses_the_shift_bit_for_bit() {
        // One JumpFrom per (start, direction) gives exactly the one-off jump and its derivative.
        for alpha in [0.0, 0.3, 2.0] {
            let p = with_alpha(alpha);
            for (u0, h0) in [(0.0, 0.0), (4.2, 1.3), (9.5, 3.0)] {
                for up in [true, false] {
                    let j = JumpFrom::new(&p, u0, h0, up);
                    let c = if up { alpha } else { -alpha };
                    assert!((j.r0() - (c * p.f(u0) + p.g(u0))).abs() < 1e-13);
                    let e = 1e-6;
                    let dr = (c * (p.f(u0 + e) - p.f(u0 - e)) + p.g(u0 + e) - p.g(u0 - e)) / (2.0 * e);
                    assert!((j.dr0() - dr).abs() < 1e-8, "{} vs {dr}", j.dr0());
                    for du in [0.0, 1e-6, 2.7e-3, 0.05, 3.0] {
                        let u1 = if up { u0 + du } else { u0 - du.max(1e-9) };
                        assert!(j.serves(u1));
                        let (h, d) = j.eval(u1);
                        let (he, de) = hysteresis_jump_with_derivative(&p, u0, u1, h0);
                        assert_eq!((h.to_bits(), d.to_bits()), (he.to_bits(), de.to_bits()), "{alpha} {u0} {u1}");
                    }
                }
            }
        }
    }

    #[test]
    fn fixed_series_for_small_z_equals_the_converged_series() {
        // Up to SMALL_Z the cut series must agree with the series summed to convergence (to rounding).
        for n in 0..MAX_COEFFS {
            for z in [-SMALL_Z, -1e-3, 1e-7, 2e-3, SMALL_Z] {
                let s = &PHI_SERIES[n];
                let (z2, z4) = (z * z, z * z * (z * z));
                let fixed = ((s[0] + z * s[1]) + z2 * (s[2] + z * s[3])) + z4 * ((s[4] + z * s[5]) + z2 * s[6]);
                let (mut term, mut sum) = (INV[n + 1], INV[n + 1]);
                for inv in &INV[n + 2..] {
                    term *= z * inv;
                    sum += term;
                }
                assert!((fixed - sum).abs() <= 2.0 * f64::EPSILON * sum, "N = {n}, z = {z}: {fixed} vs {sum}");
            }
        }
    }

    #[test]
    fn linear_step_matches_analytic() {
        for (a0, h) in [(-2000.0, 1e-4), (-2000.0, 0.37), (5.0, 0.01), (0.0, 0.2), (-1e-12, 1e-4)] {
            let ls = LinearStep::new(a0, h);
            let (x0, d) = (1.7, 9.3);
            // For |a0 h| << 1 the textbook form cancels; use its series instead.
            let analytic = if (a0 * h).abs() < 1e-8 {
                x0 * (a0 * h).exp() + d * h * (1.0 + a0 * h / 2.0)
            } else {
                (x0 + d / a0) * (a0 * h).exp() - d / a0
            };
            let got = ls.advance(x0, d);
            assert!((got - analytic).abs() <= 1e-12 * analytic.abs().max(1.0), "a0 {a0} h {h}: {got} vs {analytic}");
        }
        // Two half steps compose to one full step.
        let full = LinearStep::new(-2000.0, 2e-4);
        let half = LinearStep::new(-2000.0, 1e-4);
        let x2 = half.advance(half.advance(3.0, 100.0), 100.0);
        assert!((x2 - full.advance(3.0, 100.0)).abs() < 1e-12);
    }

    #[test]
    fn static_map_sanity() {
        // 1 Hz sine 0..9 V at 10 kHz: x spans about 0..36 µm (the nominal stage).
        let p = DuhemParams::nominal();
        let ts = 1e-4;
        let n = 30_000;
        let u: Vec<f64> = (0..n).map(|k| 4.5 - 4.5 * (2.0 * std::f64::consts::PI * k as f64 * ts).cos()).collect();
        let x = simulate_zoh(&p, &u, ts, DuhemState::default());
        let last = &x[20_000..];
        let max = last.iter().cloned().fold(f64::MIN, f64::max);
        let min = last.iter().cloned().fold(f64::MAX, f64::min);
        assert!((max - 36.0).abs() < 1.5, "max {max}");
        assert!(min.abs() < 1.0, "min {min}");
        assert_eq!(x[0], 0.0);
    }

    #[test]
    fn validate_rejects_bad_input() {
        assert!(DuhemParams::nominal().validate().is_ok());
        let mut p = DuhemParams::nominal();
        p.a1 = 0.0;
        assert!(p.validate().unwrap_err().contains("a1"));
        let mut p = DuhemParams::nominal();
        p.alpha = -0.1;
        assert!(p.validate().unwrap_err().contains("alpha"));
        let mut p = DuhemParams::nominal();
        p.a0 = f64::NAN;
        assert!(p.validate().unwrap_err().contains("a0"));
        let mut p = DuhemParams::nominal();
        p.p = MAX_COEFFS;
        assert!(p.validate().unwrap_err().contains("p ="));
        let mut p = DuhemParams::nominal();
        p.g[1] = f64::INFINITY;
        assert!(p.validate().unwrap_err().contains("g1"));
    }

    #[test]
    fn serde_short_coefficient_lists() {
        let p = DuhemParams::nominal();
        let json = serde_json::to_string(&p).unwrap();
        assert_eq!(serde_json::from_str::<DuhemParams>(&json).unwrap(), p);
        let short = r#"{"a0": -2000.0, "a1": 6140.0, "a2": 3380.0, "alpha": 0.3,
            "f": [-1.975, 0.92, 0.012, -0.0002], "g": [0.28, 0.010, -0.0010], "p": 3, "q": 2}"#;
        assert_eq!(serde_json::from_str::<DuhemParams>(short).unwrap(), p);
        let long = short.replace("[0.28,", "[0, 0, 0, 0, 0, 0, 0, 0, 0.28,");
        let e = serde_json::from_str::<DuhemParams>(&long).unwrap_err();
        assert!(e.to_string().contains("at most 8"), "{e}");
    }

    proptest! {
        #[test]
        fn jump_composition(u0 in -2.0f64..10.0, a in 0.0f64..1.0, b in 0.0f64..1.0,
                            h0 in -3.0f64..3.0, up in any::<bool>(), alpha in 0.0f64..3.0) {
            let p = with_alpha(alpha);
            let sgn = if up { 1.0 } else { -1.0 };
            let u1 = u0 + sgn * 6.0 * a;
            let u2 = u1 + sgn * 6.0 * b;
            let two = hysteresis_jump(&p, u1, u2, hysteresis_jump(&p, u0, u1, h0));
            let one = hysteresis_jump(&p, u0, u2, h0);
            prop_assert!((two - one).abs() < 1e-11 * (1.0 + one.abs()), "{} vs {}", two, one);
        }

        #[test]
        fn many_small_jumps_equal_one(u0 in 0.0f64..9.0, du in -9.0f64..9.0, h0 in -2.0f64..2.0) {
            let p = DuhemParams::nominal();
            let n = 1000;
            let mut h = h0;
            for i in 0..n {
                let a = u0 + du * i as f64 / n as f64;
                let b = u0 + du * (i + 1) as f64 / n as f64;
                h = hysteresis_jump(&p, a, b, h);
            }
            prop_assert!((h - hysteresis_jump(&p, u0, u0 + du, h0)).abs() < 1e-11);
        }
    }
}
