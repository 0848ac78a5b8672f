//! The fit of eq. 7 to a record: an equation-error linear least-squares initial guess (the exact
//! ZOH form of eq. 40) over a grid of alpha, then Levenberg-Marquardt on the simulation error.
//!
//! **Normalisation.** Only a1 u + a2 h reaches x, and the map u -> h is linear in (f, g, h0) for a
//! fixed alpha. Two transformations h' = c h + b u therefore leave every output unchanged:
//! f' = c f + b u, g' = c g + b, a2' = a2 / c, a1' = a1 - a2 b / c, h0' = c h0 + b u_init.
//! (Check: a1' u + a2' h' = a1 u + a2 h, and h' obeys eq. 7 with f', g'.) The fit fixes both:
//! * **a2 = a1**: h is an input-referred voltage, x_static = (a1 / -a0) (u + h), as H(q)/kv in eq. 4;
//! * **f1 = 0** (when p >= 1): the linear part of the anhysteretic curve sits in a1, so h carries only
//!   the hysteresis. This also makes |a2 dh/du| small against a1, which helps the controller's
//!   observer loop (docs/design.md, "The observer in the control law").
//!
//! What is identifiable, in terms of any parameter set (see [`canonical`]): a0, alpha,
//! a1 + a2 f1, a2 f_i (i != 1), a2 (g0 - f1), a2 g_j (j >= 1). For p = 0 there is no b-freedom and
//! only a2 = a1 is imposed: a1, a2 f0, a2 g_j.
//!
//! Internally the optimiser works on the products A = a1 = a2, F_i = A f_i, G_j = A g_j, H0 = A h0,
//! in which x is linear for fixed (a0, alpha): the model then has only two nonlinear directions.
// Small dense index loops read best with explicit indices.
#![allow(clippy::needless_range_loop)]
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::time::Instant;

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{storage::Owned, DMatrix, DVector, Dyn};
use piezo_models::duhem::{hysteresis_jump, simulate_zoh, DuhemParams, DuhemState, LinearStep, MAX_COEFFS};
use piezo_models::metrics::{metrics, Metrics};

use super::data::{check_record, DataError, Record};

/// What to fit.
#[derive(Clone, Debug, PartialEq)]
pub struct FitOptions {
    /// Order of f (eq. 6).
    pub p: usize,
    /// Order of g (eq. 6).
    pub q: usize,
    /// Range for MAX % (eq. 42; docs/design.md, "MAX % and the metric window": 36 µm).
    pub range_um: f64,
    /// Values of alpha (1/V) tried for the initial guess.
    pub alpha_grid: Vec<f64>,
    /// Upper bound on LM residual evaluations.
    pub max_evaluations: usize,
    /// Stop at the next stage or Jacobian on SIGINT/SIGTERM (the flag of
    /// [`crate::runtime::safety::SignalGuard`], which the command line installs): [`FitError::Interrupted`].
    pub interruptible: bool,
}

/// Most samples a fit takes: the Jacobian (n x parameters), the equation-error matrix and its SVD
/// hold at most [`fit_bytes_per_sample`] bytes per sample (368 at p = 3, q = 2), so this is under
/// 0.8 GB (measured: 263 MB peak for 1.5 M samples). An hour at 10 kHz is 36 M samples: decimate
/// such a record first.
pub const MAX_FIT_SAMPLES: usize = 2_000_000;

/// Bytes of memory a fit needs per sample (the matrices that grow with the record): the Jacobian
/// (n_params columns), the equation-error matrix and the SVD's copy and U factor (3 x its columns),
/// the model output, residual and input/output copies (about 8 vectors).
pub fn fit_bytes_per_sample(p: usize, q: usize) -> usize {
    let lay = Layout::new(p.min(MAX_COEFFS - 1), q.min(MAX_COEFFS - 1));
    8 * (lay.n() + 3 * (2 + lay.nb() + 1) + 8)
}

impl Default for FitOptions {
    fn default() -> Self {
        // Log-spaced 0.01 .. 10 1/V: memory lengths 1/alpha from 100 V down to 0.1 V.
        let alpha_grid = (0..13).map(|i| 0.01 * 10f64.powf(i as f64 / 4.0)).collect();
        FitOptions { p: 3, q: 2, range_um: 36.0, alpha_grid, max_evaluations: 400, interruptible: false }
    }
}

/// Standard deviations (1 sigma) of the fitted parameters, in the normalisation of [`FitResult::params`].
/// Fixed coefficients (f1, and a2 which equals a1) have sigma 0.
#[derive(Clone, Debug, PartialEq)]
pub struct Sigmas {
    pub a0: f64,
    pub a1: f64,
    pub alpha: f64,
    pub f: Vec<f64>,
    pub g: Vec<f64>,
    pub x0: f64,
    pub h0: f64,
}

/// The result of [`identify`].
#[derive(Clone, Debug)]
pub struct FitResult {
    /// Normalised (a2 = a1, f1 = 0 for p >= 1): write these to PARAMS.toml.
    pub params: DuhemParams,
    /// The record's initial state (µm, and V in the normalised h).
    pub x0: f64,
    pub h0: f64,
    pub sigma: Sigmas,
    /// Model output over the record.
    pub model_x: Vec<f64>,
    /// Of x_meas - model_x (eqs. 41-43).
    pub metrics: Metrics,
    /// RMS of the initial guess, µm.
    pub initial_rms_um: f64,
    /// Alpha of the best initial guess.
    pub initial_alpha: f64,
    /// Residual standard deviation sqrt(SSE / (N - n)), µm: the noise level if the model fits.
    pub residual_sigma_um: f64,
    pub n_samples: usize,
    pub n_params: usize,
    pub evaluations: usize,
    pub termination: String,
    pub seconds: f64,
    pub seconds_initial: f64,
}

/// Number of fitted values (including the record's x0 and h0) for orders p, q.
pub fn n_fit_params(p: usize, q: usize) -> usize {
    Layout::new(p, q).n()
}

/// Parameter layout of the optimiser's vector:
/// [a0, A, alpha, F (free f indices), G (0..=q), H0, x0].
#[derive(Clone, Debug)]
struct Layout {
    p: usize,
    q: usize,
    f_idx: Vec<usize>,
}

impl Layout {
    fn new(p: usize, q: usize) -> Layout {
        let f_idx = (0..=p).filter(|&i| p == 0 || i != 1).collect();
        Layout { p, q, f_idx }
    }
    fn nb(&self) -> usize {
        self.f_idx.len() + self.q + 1
    }
    fn n(&self) -> usize {
        3 + self.nb() + 2
    }
    /// Unit basis parameter sets: h-response to F_i = 1 (f = u^i) and G_j = 1 (g = u^j).
    fn bases(&self, alpha: f64) -> Vec<DuhemParams> {
        let zero =
            DuhemParams { a0: 0.0, a1: 1.0, a2: 1.0, alpha, f: [0.0; MAX_COEFFS], g: [0.0; MAX_COEFFS], p: 0, q: 0 };
        let mut out = Vec::new();
        for &i in &self.f_idx {
            let mut b = zero;
            b.f[i] = 1.0;
            b.p = i;
            out.push(b);
        }
        for j in 0..=self.q {
            let mut b = zero;
            b.g[j] = 1.0;
            b.q = j;
            out.push(b);
        }
        out
    }
    /// The products-form H dynamics (dH/du = s alpha (F - H) + G) as a DuhemParams.
    fn h_params(&self, th: &[f64]) -> DuhemParams {
        let mut hp = DuhemParams {
            a0: th[0],
            a1: th[1],
            a2: th[1],
            alpha: th[2],
            f: [0.0; MAX_COEFFS],
            g: [0.0; MAX_COEFFS],
            p: self.p,
            q: self.q,
        };
        let nf = self.f_idx.len();
        for (k, &i) in self.f_idx.iter().enumerate() {
            hp.f[i] = th[3 + k];
        }
        for j in 0..=self.q {
            hp.g[j] = th[3 + nf + j];
        }
        hp
    }
    /// Normalised DuhemParams and (x0, h0) from the optimiser's vector.
    fn to_params(&self, th: &[f64]) -> (DuhemParams, f64, f64) {
        let hp = self.h_params(th);
        let a = th[1];
        let mut p = hp;
        for i in 0..=self.p {
            p.f[i] = hp.f[i] / a;
        }
        for j in 0..=self.q {
            p.g[j] = hp.g[j] / a;
        }
        let nb = self.nb();
        (p, th[3 + nb + 1], th[3 + nb] / a)
    }
}

/// Model output over `u` for the optimiser's vector, and optionally d x / d theta (row k = sample k).
fn simulate(lay: &Layout, th: &[f64], u: &[f64], ts: f64, jac: bool) -> (Vec<f64>, Option<DMatrix<f64>>) {
    let n = u.len();
    let np = lay.n();
    let nb = lay.nb();
    let (a0, a, alpha) = (th[0], th[1], th[2]);
    let hp = lay.h_params(th);
    let lin = LinearStep::new(a0, ts);
    let (d, gam) = (lin.decay, lin.gain);
    // d gain / d a0 = (ts d - gain) / a0, whose limit at a0 -> 0 is ts^2 / 2.
    let dgam = if (a0 * ts).abs() < 1e-6 { ts * ts / 2.0 * (1.0 + a0 * ts / 1.5) } else { (ts * d - gam) / a0 };
    let dd = ts * d;
    let mut xs = th[3 + nb + 1];
    let mut h = th[3 + nb];
    let mut out = Vec::with_capacity(n);
    let mut j = if jac { Some(DMatrix::<f64>::zeros(n, np)) } else { None };
    let bases = if jac { lay.bases(alpha) } else { Vec::new() };
    // Sensitivities: of H (to alpha, the nb basis coefficients, H0) and of x (to all np).
    let mut sh = vec![0.0; nb + 2]; // [alpha, bases..., H0]
    sh[nb + 1] = 1.0;
    let mut sx = vec![0.0; np];
    sx[np - 1] = 1.0;
    let da = 1e-6 * (1.0 + alpha.abs());
    let (mut hp_plus, mut hp_minus) = (hp, hp);
    hp_plus.alpha = alpha + da;
    hp_minus.alpha = alpha - da;
    let mut u_prev = u.first().copied().unwrap_or(0.0);
    for (k, &uk) in u.iter().enumerate() {
        out.push(xs);
        if let Some(j) = j.as_mut() {
            for c in 0..np {
                j[(k, c)] = sx[c];
            }
            if uk != u_prev {
                // Across the jump H is linear in H_prev with slope e^(-alpha |du|); the alpha
                // partial at fixed H_prev is a central difference of the exact jump.
                let e = (-alpha * (uk - u_prev).abs()).exp();
                let dh_da =
                    (hysteresis_jump(&hp_plus, u_prev, uk, h) - hysteresis_jump(&hp_minus, u_prev, uk, h)) / (2.0 * da);
                sh[0] = e * sh[0] + dh_da;
                for (b, bp) in bases.iter().enumerate() {
                    sh[1 + b] = e * sh[1 + b] + hysteresis_jump(bp, u_prev, uk, 0.0);
                }
                sh[nb + 1] *= e;
            }
        }
        h = hysteresis_jump(&hp, u_prev, uk, h);
        let drive = a.mul_add(uk, h);
        if j.is_some() {
            sx[0] = d * sx[0] + dd * xs + dgam * drive;
            sx[1] = d * sx[1] + gam * uk;
            sx[2] = d * sx[2] + gam * sh[0];
            for b in 0..nb {
                sx[3 + b] = d * sx[3 + b] + gam * sh[1 + b];
            }
            sx[3 + nb] = d * sx[3 + nb] + gam * sh[nb + 1];
            sx[3 + nb + 1] *= d;
        }
        xs = lin.advance(xs, drive);
        u_prev = uk;
    }
    (out, j)
}

/// Simulation-error least squares for the `levenberg-marquardt` crate.
struct Problem<'a> {
    lay: &'a Layout,
    u: &'a [f64],
    x: &'a [f64],
    ts: f64,
    th: DVector<f64>,
    res: DVector<f64>,
    interruptible: bool,
}

impl Problem<'_> {
    fn eval(&mut self) {
        let (xm, _) = simulate(self.lay, self.th.as_slice(), self.u, self.ts, false);
        for k in 0..xm.len() {
            let r = self.x[k] - xm[k];
            // An unstable trial point (a0 > 0) overflows: a large finite residual makes LM shrink its step.
            self.res[k] = if r.is_finite() { r } else { 1e12 };
        }
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, p: &DVector<f64>) {
        self.th.copy_from(p);
        self.eval();
    }
    fn params(&self) -> DVector<f64> {
        self.th.clone()
    }
    fn residuals(&self) -> Option<DVector<f64>> {
        Some(self.res.clone())
    }
    fn jacobian(&self) -> Option<DMatrix<f64>> {
        if self.interruptible && crate::runtime::safety::SignalGuard::pending().is_some() {
            // LM ends with TerminationReason::User; `identify` reports the interrupt.
            return None;
        }
        let (_, j) = simulate(self.lay, self.th.as_slice(), self.u, self.ts, true);
        let mut j = j?;
        j.neg_mut();
        if j.iter().all(|v| v.is_finite()) {
            Some(j)
        } else {
            None
        }
    }
}

/// Why a fit failed.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error(transparent)]
    Data(#[from] DataError),
    #[error("orders p = {p}, q = {q} are not supported (each at most {max})")]
    Orders { p: usize, q: usize, max: usize },
    #[error("no stable initial guess found: for every alpha tried the equation-error fit gave a pole outside (0, 1) per sample ({0})")]
    NoInitialGuess(String),
    #[error("the fit ended at an invalid model ({0}): the record does not determine the model; use a richer excitation or lower orders")]
    Invalid(String),
    #[error(
        "{n} samples is more than the {max} a fit takes here (it needs about {} per sample, {} in all): \
         decimate the record or fit a part of it",
        crate::record::human_bytes(*bytes_per_sample as u64),
        crate::record::human_bytes((*n as u64).saturating_mul(*bytes_per_sample as u64))
    )]
    TooLong { n: usize, max: usize, bytes_per_sample: usize },
    #[error("interrupted ({}) during the fit {stage}", crate::endpoint::signal_name(*signal))]
    Interrupted { signal: i32, stage: &'static str },
}

/// Equation-error initial guess at a fixed alpha: the exact ZOH form of eq. 40,
/// x[k+1] = d x[k] + gain (A u[k] + sum_b c_b Hb[k] + H0 E[k]), linear in (d, gain A, gain c, gain H0).
/// Returns the optimiser's vector (x0 = first measured x) or None if the pole is not stable.
fn equation_error_guess(lay: &Layout, alpha: f64, rec: &Record) -> Option<Vec<f64>> {
    let n = rec.len();
    let nb = lay.nb();
    let bases = lay.bases(alpha);
    let ncol = 2 + nb + 1;
    let mut m = DMatrix::<f64>::zeros(n - 1, ncol);
    let mut hb = vec![0.0; nb];
    let mut e_h0 = 1.0;
    let mut u_prev = rec.u[0];
    for k in 0..n - 1 {
        let uk = rec.u[k];
        if uk != u_prev {
            let e = (-alpha * (uk - u_prev).abs()).exp();
            for (b, bp) in bases.iter().enumerate() {
                hb[b] = e * hb[b] + hysteresis_jump(bp, u_prev, uk, 0.0);
            }
            e_h0 *= e;
        }
        m[(k, 0)] = rec.x[k];
        m[(k, 1)] = uk;
        for b in 0..nb {
            m[(k, 2 + b)] = hb[b];
        }
        m[(k, 2 + nb)] = e_h0;
        u_prev = uk;
    }
    // Column scaling keeps the SVD's rank decision independent of units (u^3 vs 1).
    let mut scale = vec![1.0; ncol];
    for c in 0..ncol {
        let s = m.column(c).norm();
        if s > 0.0 {
            scale[c] = s;
            m.column_mut(c).unscale_mut(s);
        }
    }
    let y = DVector::from_iterator(n - 1, rec.x[1..].iter().copied());
    let sol = m.svd(true, true).solve(&y, 1e-12).ok()?;
    let c: Vec<f64> = (0..ncol).map(|i| sol[i] / scale[i]).collect();
    let d = c[0];
    if !(d > 0.0 && d < 1.0) {
        return None;
    }
    let a0 = d.ln() / rec.ts;
    let gain = LinearStep::new(a0, rec.ts).gain;
    let a = c[1] / gain;
    if !(a.is_finite() && a != 0.0) {
        return None;
    }
    let mut th = vec![a0, a, alpha];
    th.extend(c[2..2 + nb].iter().map(|v| v / gain));
    th.push(c[2 + nb] / gain);
    th.push(rec.x[0]);
    Some(th)
}

fn sse(lay: &Layout, th: &[f64], rec: &Record) -> f64 {
    let (xm, _) = simulate(lay, th, &rec.u, rec.ts, false);
    let s: f64 = xm.iter().zip(&rec.x).map(|(m, x)| (x - m) * (x - m)).sum();
    if s.is_finite() {
        s
    } else {
        f64::INFINITY
    }
}

/// Identify eq. 7 (orders p, q) from a record. See the module docs for the normalisation.
pub fn identify(rec: &Record, opts: &FitOptions) -> Result<FitResult, FitError> {
    if opts.p >= MAX_COEFFS || opts.q >= MAX_COEFFS {
        return Err(FitError::Orders { p: opts.p, q: opts.q, max: MAX_COEFFS - 1 });
    }
    let lay = Layout::new(opts.p, opts.q);
    let np = lay.n();
    check_record(rec, np)?;
    if rec.len() > MAX_FIT_SAMPLES {
        return Err(FitError::TooLong {
            n: rec.len(),
            max: MAX_FIT_SAMPLES,
            bytes_per_sample: fit_bytes_per_sample(opts.p, opts.q),
        });
    }
    let interrupted = |stage: &'static str| -> Result<(), FitError> {
        match crate::runtime::safety::SignalGuard::pending().filter(|_| opts.interruptible) {
            Some(signal) => Err(FitError::Interrupted { signal, stage }),
            None => Ok(()),
        }
    };
    let t_start = Instant::now();

    // 1. Initial guess: the best simulation error over the alpha grid of equation-error fits.
    let mut best: Option<(f64, Vec<f64>)> = None;
    for &alpha in &opts.alpha_grid {
        interrupted("(initial guess)")?;
        if let Some(th) = equation_error_guess(&lay, alpha, rec) {
            let s = sse(&lay, &th, rec);
            if best.as_ref().is_none_or(|(b, _)| s < *b) {
                best = Some((s, th));
            }
        }
    }
    let Some((sse0, th0)) = best else {
        return Err(FitError::NoInitialGuess(format!("alpha in {:?}", opts.alpha_grid)));
    };
    let seconds_initial = t_start.elapsed().as_secs_f64();
    let initial_alpha = th0[2];

    // 2. Levenberg-Marquardt on the simulation error.
    let n = rec.len();
    let mut problem = Problem {
        lay: &lay,
        u: &rec.u,
        x: &rec.x,
        ts: rec.ts,
        th: DVector::from_vec(th0.clone()),
        res: DVector::zeros(n),
        interruptible: opts.interruptible,
    };
    problem.eval();
    let patience = opts.max_evaluations.div_ceil(np + 1).max(1);
    let (problem, report) = LevenbergMarquardt::new()
        .with_ftol(1e-14)
        .with_xtol(1e-13)
        .with_gtol(1e-14)
        .with_patience(patience)
        .minimize(problem);
    interrupted("(Levenberg-Marquardt)")?;
    let mut th: Vec<f64> = problem.th.as_slice().to_vec();
    let mut termination = format!("{:?}", report.termination);
    if sse(&lay, &th, rec) > sse0 {
        // LM never ends worse than it started; if its final point is, keep the start (and say so).
        th = th0.clone();
        termination += " (kept the initial guess)";
    }

    let (params, x0, h0) = lay.to_params(&th);
    params.validate().map_err(FitError::Invalid)?;
    if !(params.a0 < 0.0) {
        return Err(FitError::Invalid(format!("a0 = {} is not a stable pole", params.a0)));
    }
    let (model_x, jac) = simulate(&lay, &th, &rec.u, rec.ts, true);
    let err: Vec<f64> = rec.x.iter().zip(&model_x).map(|(x, m)| x - m).collect();
    let sse_final: f64 = err.iter().map(|e| e * e).sum();
    let dof = (n - np).max(1) as f64;
    let s2 = sse_final / dof;
    let sigma = sigmas(&lay, &th, jac.as_ref(), s2);
    Ok(FitResult {
        params,
        x0,
        h0,
        sigma,
        metrics: metrics(&err, opts.range_um),
        model_x,
        initial_rms_um: (sse0 / n as f64).sqrt(),
        initial_alpha,
        residual_sigma_um: s2.sqrt(),
        n_samples: n,
        n_params: np,
        evaluations: report.number_of_evaluations,
        termination,
        seconds: t_start.elapsed().as_secs_f64(),
        seconds_initial,
    })
}

/// 1-sigma uncertainties: cov = s2 (J^T J)^-1 in the optimiser's coordinates (pseudo-inverse if
/// singular), propagated to the normalised parameters (f_i = F_i / A etc.) to first order.
fn sigmas(lay: &Layout, th: &[f64], jac: Option<&DMatrix<f64>>, s2: f64) -> Sigmas {
    let np = lay.n();
    let nb = lay.nb();
    let nf = lay.f_idx.len();
    let nan = Sigmas {
        a0: f64::NAN,
        a1: f64::NAN,
        alpha: f64::NAN,
        f: vec![f64::NAN; lay.p + 1],
        g: vec![f64::NAN; lay.q + 1],
        x0: f64::NAN,
        h0: f64::NAN,
    };
    let Some(j) = jac else { return nan };
    let jtj = j.tr_mul(j);
    // Scale to unit diagonal before inverting: the columns differ by many orders of magnitude.
    let dg: Vec<f64> = (0..np).map(|i| jtj[(i, i)].sqrt().max(f64::MIN_POSITIVE)).collect();
    let scaled = DMatrix::from_fn(np, np, |r, c| jtj[(r, c)] / (dg[r] * dg[c]));
    let Ok(inv) = scaled.pseudo_inverse(1e-14) else { return nan };
    let cov = DMatrix::from_fn(np, np, |r, c| s2 * inv[(r, c)] / (dg[r] * dg[c]));
    let a = th[1];
    // sigma of v / A for a coefficient at index i: grad = [-v/A^2 at A, 1/A at i].
    let ratio_sigma = |i: usize| {
        let v = th[i];
        let (ga, gi) = (-v / (a * a), 1.0 / a);
        (ga * ga * cov[(1, 1)] + 2.0 * ga * gi * cov[(1, i)] + gi * gi * cov[(i, i)]).max(0.0).sqrt()
    };
    let mut f = vec![0.0; lay.p + 1];
    for (k, &i) in lay.f_idx.iter().enumerate() {
        f[i] = ratio_sigma(3 + k);
    }
    let g = (0..=lay.q).map(|jj| ratio_sigma(3 + nf + jj)).collect();
    Sigmas {
        a0: cov[(0, 0)].max(0.0).sqrt(),
        a1: cov[(1, 1)].max(0.0).sqrt(),
        alpha: cov[(2, 2)].max(0.0).sqrt(),
        f,
        g,
        x0: cov[(3 + nb + 1, 3 + nb + 1)].max(0.0).sqrt(),
        h0: ratio_sigma(3 + nb),
    }
}

/// The equivalent parameter set in the fit's normalisation (a2 = a1, f1 = 0 for p >= 1), and the
/// transformed initial h for a record that starts with h = h0 at input u_init. None if a2 = 0 or
/// a1 + a2 f1 = 0 (no such representative). Both sets give identical x for every input.
pub fn canonical(p: &DuhemParams, u_init: f64, h0: f64) -> Option<(DuhemParams, f64)> {
    let f1 = if p.p >= 1 { p.f[1] } else { 0.0 };
    let a = p.a1 + p.a2 * f1;
    if p.a2 == 0.0 || a == 0.0 || !a.is_finite() {
        return None;
    }
    // h' = c h + b u with c = a2 / A, b = -c f1.
    let c = p.a2 / a;
    let b = -c * f1;
    let mut q = *p;
    q.a1 = a;
    q.a2 = a;
    q.f = [0.0; MAX_COEFFS];
    q.g = [0.0; MAX_COEFFS];
    for i in 0..=p.p {
        q.f[i] = c * p.f[i];
    }
    if p.p >= 1 {
        q.f[1] = 0.0;
    }
    for j in 0..=p.q {
        q.g[j] = c * p.g[j];
    }
    q.g[0] += b;
    Some((q, c * h0 + b * u_init))
}

/// Model output over `u` from a given state (the record convention of [`simulate_zoh`]).
pub fn predict(p: &DuhemParams, u: &[f64], ts: f64, init: DuhemState) -> Vec<f64> {
    simulate_zoh(p, u, ts, init)
}

/// The initial state (x0, h0, with u_init = u[0]) of a record for given parameters, by least
/// squares: x is affine in (x0, h0) for a fixed input, so three simulations and a 2 x 2 solve give
/// it exactly. For predicting a held-out record whose initial state was not measured.
pub fn initial_state(p: &DuhemParams, u: &[f64], x: &[f64], ts: f64) -> DuhemState {
    let u0 = u.first().copied().unwrap_or(0.0);
    let base = simulate_zoh(p, u, ts, DuhemState { x: 0.0, h: 0.0, u: u0 });
    let sx = simulate_zoh(p, u, ts, DuhemState { x: 1.0, h: 0.0, u: u0 });
    let sh = simulate_zoh(p, u, ts, DuhemState { x: 0.0, h: 1.0, u: u0 });
    let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for k in 0..u.len().min(x.len()) {
        let (c1, c2, r) = (sx[k] - base[k], sh[k] - base[k], x[k] - base[k]);
        a11 += c1 * c1;
        a12 += c1 * c2;
        a22 += c2 * c2;
        b1 += c1 * r;
        b2 += c2 * r;
    }
    let det = a11 * a22 - a12 * a12;
    if det.abs() > 1e-12 * (a11 * a22).max(f64::MIN_POSITIVE) {
        DuhemState { x: (a22 * b1 - a12 * b2) / det, h: (a11 * b2 - a12 * b1) / det, u: u0 }
    } else {
        // h0 does not show in the output (no hysteresis in the record): fit x0 alone.
        DuhemState { x: if a11 > 0.0 { b1 / a11 } else { x.first().copied().unwrap_or(0.0) }, h: 0.0, u: u0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn excite(n: usize, ts: f64) -> Vec<f64> {
        (0..n)
            .map(|k| {
                let t = k as f64 * ts;
                4.5 - 4.5 * (-t / 0.6).exp() * (2.0 * std::f64::consts::PI * 3.0 * t).cos()
                    + 1.5 * (2.0 * std::f64::consts::PI * 40.0 * t).sin() * (-t).exp()
            })
            .collect()
    }

    #[test]
    fn simulate_matches_simulate_zoh_and_jacobian_matches_differences() {
        let truth = DuhemParams::nominal();
        let (cp, h0c) = canonical(&truth, 0.3, 0.1).unwrap();
        let lay = Layout::new(3, 2);
        let a = cp.a1;
        let mut th = vec![cp.a0, a, cp.alpha];
        th.extend(lay.f_idx.iter().map(|&i| a * cp.f[i]));
        th.extend((0..=2).map(|j| a * cp.g[j]));
        th.push(a * h0c);
        th.push(0.7);
        let ts = 1e-4;
        let mut u = excite(3000, ts);
        u[0] = 0.3;
        let (xm, j) = simulate(&lay, &th, &u, ts, true);
        // The products form reproduces the model with the raw (un-normalised) parameters.
        let raw = simulate_zoh(&truth, &u, ts, DuhemState { x: 0.7, h: 0.1, u: 0.3 });
        for k in 0..u.len() {
            assert!((xm[k] - raw[k]).abs() < 1e-9, "k {k}: {} vs {}", xm[k], raw[k]);
        }
        // Forward sensitivities agree with central differences (relative 1e-5 of the column scale).
        let j = j.unwrap();
        for c in 0..lay.n() {
            let h = 1e-6 * (1.0 + th[c].abs());
            let (mut tp, mut tm) = (th.clone(), th.clone());
            tp[c] += h;
            tm[c] -= h;
            let (xp, _) = simulate(&lay, &tp, &u, ts, false);
            let (xn, _) = simulate(&lay, &tm, &u, ts, false);
            let col_scale = (0..u.len()).map(|k| j[(k, c)].abs()).fold(0.0, f64::max).max(1e-300);
            for k in (0..u.len()).step_by(37) {
                let fd = (xp[k] - xn[k]) / (2.0 * h);
                assert!((fd - j[(k, c)]).abs() <= 1e-5 * col_scale, "param {c} sample {k}: fd {fd} vs {}", j[(k, c)]);
            }
        }
    }

    #[test]
    fn canonical_is_output_equivalent() {
        let p = DuhemParams::nominal();
        let ts = 1e-4;
        let u = excite(5000, ts);
        for (u_init, h0) in [(0.0, 0.0), (2.0, -0.5)] {
            let (c, hc) = canonical(&p, u_init, h0).unwrap();
            assert_eq!(c.f[1], 0.0);
            assert_eq!(c.a1, c.a2);
            let x1 = simulate_zoh(&p, &u, ts, DuhemState { x: 1.0, h: h0, u: u_init });
            let x2 = simulate_zoh(&c, &u, ts, DuhemState { x: 1.0, h: hc, u: u_init });
            for k in 0..u.len() {
                assert!((x1[k] - x2[k]).abs() < 1e-9);
            }
        }
        // p = 0: only the scale is fixed.
        let mut p0 = p;
        p0.p = 0;
        let (c, _) = canonical(&p0, 0.0, 0.0).unwrap();
        assert_eq!(c.a1, p0.a1);
        assert!((c.g[0] - p0.a2 * p0.g[0] / p0.a1).abs() < 1e-15);
    }
}
