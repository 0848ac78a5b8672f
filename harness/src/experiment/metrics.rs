//! The tuning cost of one run and what it is measured against: the reference's own scale (the error
//! one sample of lag would give), the reference's own share of control variation and saturation (what
//! the controller's internal model needs to follow the reference exactly), and the rule that calls a
//! run failed (diverged, stopped by the safety monitor, or limit-cycling).
//!
//! # The cost (`harness tune`; docs/tuning.md)
//!
//! For a candidate, every training scenario s is run through the closed loop of `harness run`, and
//!
//! ```text
//! cost    = (1/S) sum_s term_s                                     (each scenario counts alike)
//! term_s  = ln(m_s / n_s) + W c_s + W_sat a_s                      (a run that did not fail)
//! term_s  = P + clamp(ln(m_s / n_s) + W c_s + W_sat a_s, 0, P)     (a failed run; 2 P if not finite)
//! ```
//!
//! - m_s: the objective over the scenario's metric window: `rms` the RMS error (eq. 41), `iae` the
//!   mean absolute error (eq. 43's MA, the IAE divided by the window's length), `max` max|e| (eq. 42).
//! - n_s: the same measure of the reference's one-sample increment x_ref(t_k) - x_ref(t_k-1) over the
//!   window: the error a controller that lags the reference by one sample would have. m_s / n_s is
//!   scale-free, and its logarithm makes a given relative improvement count the same in every scenario
//!   (a 10 % lower error at 1 Hz lowers the cost as much as 10 % at 100 Hz).
//! - c_s = max(0, TV_s / TV_ref,s - 1): the total variation of the applied u per second above the
//!   reference's own share TV_ref,s, the total variation per second of u_ff, the input the controller's
//!   internal model needs to follow x_ref exactly (a1 u + a2 h_hat(u) = dx_ref - a0 x_ref, solved per
//!   sample like the controllers' observer loop). W = `--chattering-weight` (default 0.1: u varying
//!   twice as much as the reference needs costs as much as a 10 % larger error, ln 1.1 = 0.095).
//! - a_s = max(0, sat_s - sat_ref,s): the share of the window's samples with the applied u on a limit of
//!   the loop's clamp (0-10 V), above the share of samples where u_ff itself lies outside the limits.
//!   W_sat = `--saturation-weight` (default 10: 1 % more samples saturated costs as much as a 10 %
//!   larger error).
//! - A run **fails** when it stopped early (a fault, the safety monitor), when a metric is not finite,
//!   when its RMS error exceeds 10 % of the range (3.6 µm: the stage is not tracking), or when TV_s
//!   exceeds 100 TV_ref,s (a sustained oscillation: Table 1's PID on the suite's stage limit-cycles at
//!   about 200 times the 1 Hz reference's share). Its term is P = 100 plus its ordinary term clipped to
//!   [0, P], so a failed run always costs more than any run that did not fail, and failures still grade
//!   among themselves. The cost is always finite, never NaN.
use anyhow::{anyhow, bail, Result};
use piezo_models::control::solve_observer_loop;
use piezo_models::duhem::{DuhemParams, MAX_COEFFS};
use piezo_models::metrics::{ErrorSums, Variation};
use serde::{Deserialize, Serialize};

use super::prepare::{Part, Prepared};
use super::run::RunSummary;

/// What the tuning minimises per scenario (`--objective`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Objective {
    /// RMS error over the window (eq. 41).
    #[default]
    Rms,
    /// Integral of |e| over the window divided by its length (the MA of eq. 43).
    Iae,
    /// max |e| over the window (eq. 42).
    Max,
}

impl Objective {
    pub fn as_str(self) -> &'static str {
        match self {
            Objective::Rms => "rms",
            Objective::Iae => "iae",
            Objective::Max => "max",
        }
    }
}

/// The fixed constants of the cost (module documentation).
pub const FAIL_COST: f64 = 100.0;
/// A run whose RMS error exceeds this share of the range fails.
pub const FAIL_RMS_SHARE: f64 = 0.10;
/// A run whose control variation exceeds this multiple of the reference's share fails (limit cycle).
pub const LIMIT_CYCLE_TV_RATIO: f64 = 100.0;
/// Default `--chattering-weight`.
pub const DEFAULT_CHATTERING_WEIGHT: f64 = 0.1;
/// Default `--saturation-weight`.
pub const DEFAULT_SATURATION_WEIGHT: f64 = 10.0;

/// Lowest upper edge of a reference's band (Hz): above the 100 Hz sine's third harmonic, below the
/// flexure modes (1-1.5 kHz) at which a loop with too much gain oscillates.
pub const BAND_MIN_HZ: f64 = 400.0;

/// The upper edge of a reference's band: four times a sine's frequency, at least [`BAND_MIN_HZ`]
/// (the triangle's and the tables' content lies far below it).
pub fn band_hz(reference: Option<&super::scenario::ReferenceSpec>) -> f64 {
    match reference {
        Some(super::scenario::ReferenceSpec::Sine { frequency_hz, .. }) => (4.0 * frequency_hz).max(BAND_MIN_HZ),
        _ => BAND_MIN_HZ,
    }
}

/// The weights of the cost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CostWeights {
    pub objective: Objective,
    pub chattering: f64,
    pub saturation: f64,
}

impl Default for CostWeights {
    fn default() -> Self {
        CostWeights {
            objective: Objective::Rms,
            chattering: DEFAULT_CHATTERING_WEIGHT,
            saturation: DEFAULT_SATURATION_WEIGHT,
        }
    }
}

/// What a scenario's runs are measured against: the reference alone (and the controller's model),
/// whatever the controller and its gains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReferenceScale {
    /// RMS, mean |.| and max |.| of x_ref(t_k) - x_ref(t_k-1) over the window (µm).
    pub lag_rms_um: f64,
    pub lag_ma_um: f64,
    pub lag_max_um: f64,
    /// Total variation per second of the model-inverse input u_ff over the window (V/s).
    pub tv_ref_v_per_s: f64,
    /// Share of the window's samples where u_ff lies outside the loop's clamp (0..1).
    pub sat_ref: f64,
    /// The metrics' range (MAX % = max|e| / range).
    pub range_um: f64,
}

impl ReferenceScale {
    /// n_s of the module documentation for an objective.
    pub fn norm(&self, o: Objective) -> f64 {
        match o {
            Objective::Rms => self.lag_rms_um,
            Objective::Iae => self.lag_ma_um,
            Objective::Max => self.lag_max_um,
        }
    }

    /// The scale of a prepared scenario: its reference (a native one: the scenario's
    /// `[reference]`), its metric window and the controller's internal model.
    pub fn of(p: &Prepared) -> Result<ReferenceScale> {
        let traj = p
            .parts
            .iter()
            .find(|(n, _)| *n == p.reference)
            .and_then(|(_, part)| match part {
                Part::Reference(t) => Some(t.clone()),
                Part::Fmu { .. } | Part::Inputs(_) => None,
            })
            .ok_or_else(|| {
                anyhow!(
                    "{}: tuning needs a [reference] in the scenario (an SSP's trajectory FMU cannot be used)",
                    p.name
                )
            })?;
        let model = controller_model(p)?;
        let exp = p.experiment;
        let n = exp.steps().map_err(|e| anyhow!("{}: {e}", p.name))?;
        let h = exp.step;
        let tol = 1e-3 * h;
        let (a, b) = (p.window.0 - tol, p.window.1 + tol);
        let (lo, hi) = (p.hil.safety.u_min, p.hil.safety.u_max);
        // The model inverse, walked from the observer's initial state (the stage at rest).
        let (mut u_prev, mut h_prev) = (param_f64(p, "controller", "u_init")?, param_f64(p, "controller", "h_init")?);
        // The lag is the error of a controller one sample late: x(t_k) - x(t_k-1) over the window.
        let (mut x_prev, mut first) = (f64::NAN, true);
        let (mut lag, mut tv, mut sat) = (ErrorSums::default(), Variation::default(), 0u64);
        for k in 0..=n {
            let t = exp.exact_time(k);
            let (x, dx) = traj.eval(t);
            let v = dx - model.a0 * x;
            let s = solve_observer_loop(&model, u_prev, h_prev, v, lo - 1e3, hi + 1e3);
            (u_prev, h_prev) = (s.u, s.h);
            if t >= a && t <= b {
                if !first {
                    lag.push(x - x_prev);
                }
                tv.push(s.u);
                sat += u64::from(s.u < lo || s.u > hi);
                first = false;
            }
            x_prev = x;
        }
        if lag.count() == 0 {
            bail!("{}: the metric window holds fewer than two samples", p.name);
        }
        let m = lag.metrics(p.range_um);
        let scale = ReferenceScale {
            lag_rms_um: m.rms_um,
            lag_ma_um: m.ma_um,
            lag_max_um: m.max_um,
            tv_ref_v_per_s: tv.per_s(h),
            sat_ref: sat as f64 / (lag.count() as f64 + 1.0),
            range_um: p.range_um,
        };
        if !(scale.lag_rms_um > 0.0 && scale.tv_ref_v_per_s > 0.0) {
            bail!(
                "{}: the reference does not move over the metric window, so the cost has nothing to normalise by; \
                 tune on a moving reference (sine, triangle, steps inside the window)",
                p.name
            );
        }
        Ok(scale)
    }
}

/// A controller or plant parameter's value in a prepared scenario: its set value, or the FMU's start.
pub fn param_f64(p: &Prepared, component: &str, name: &str) -> Result<f64> {
    if let Some((_, v)) = p.params(component).iter().find(|(n, _)| n == name) {
        return Ok(v.as_f64());
    }
    let fmu = p.fmu(component).ok_or_else(|| anyhow!("no FMU component `{component}`"))?;
    let var = fmu.variable(name).map_err(|e| anyhow!("{component}: {e}"))?;
    var.start.map(|s| s.as_f64()).ok_or_else(|| anyhow!("{component}.{name} has no start value"))
}

/// The controller's internal model (a0..g7 of the controller FMU as the scenario sets them).
pub fn controller_model(p: &Prepared) -> Result<DuhemParams> {
    let mut m = DuhemParams::nominal();
    m.a0 = param_f64(p, "controller", "a0")?;
    m.a1 = param_f64(p, "controller", "a1")?;
    m.a2 = param_f64(p, "controller", "a2")?;
    m.alpha = param_f64(p, "controller", "alpha")?;
    for i in 0..MAX_COEFFS {
        m.f[i] = param_f64(p, "controller", &format!("f{i}"))?;
        m.g[i] = param_f64(p, "controller", &format!("g{i}"))?;
    }
    let m = m.with_orders_from_coefficients();
    m.validate().map_err(|e| anyhow!("{}: the controller's model: {e}", p.name))?;
    Ok(m)
}

/// One scenario's share of the cost.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Term {
    /// term_s of the module documentation.
    pub value: f64,
    /// m_s / n_s.
    pub normalised: f64,
    /// c_s and a_s.
    pub chattering: f64,
    pub saturation: f64,
    /// Why the run failed (None: it did not).
    pub failed: Option<String>,
}

/// What a run's own signals say of it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "verdict", content = "why", rename_all = "lowercase")]
pub enum Verdict {
    /// Tracking.
    Ok,
    /// Still near the reference, but the loop oscillates: more than [`HF_SHARE_LIMIT`] of u's
    /// variance above the reference's band, or TV(u) above [`LIMIT_CYCLE_TV_RATIO`] times the
    /// reference's share.
    Degraded(String),
    /// Not tracking: stopped early (a fault, the safety monitor), a metric not finite, or the RMS
    /// error above [`FAIL_RMS_SHARE`] of the range.
    Diverged(String),
}

impl Verdict {
    pub fn as_str(&self) -> &'static str {
        match self {
            Verdict::Ok => "ok",
            Verdict::Degraded(_) => "degraded",
            Verdict::Diverged(_) => "diverged",
        }
    }
    /// Why it is not ok (None when ok).
    pub fn reason(&self) -> Option<String> {
        match self {
            Verdict::Ok => None,
            Verdict::Degraded(w) | Verdict::Diverged(w) => Some(w.clone()),
        }
    }
}

/// A run whose applied u has more than this share of its variance above the reference's band
/// oscillates. Derived from the paper suite's runs (`harness/tests/verdict.rs` checks both sides):
/// the limit cycles of the single-stage tuned FOSMC (400-500 g) and AFOSMC (200-500 g) and Table
/// 1's PID put 4-36 % there; tracking runs at most 0.9 % (Table 1's FOSMC at every payload: at most
/// 0.47 %, the 100 Hz sine, whose own harmonics lie above the band's edge). 2 % is 2x below the
/// weakest limit cycle and 2x above the worst clean run.
pub const HF_SHARE_LIMIT: f64 = 0.02;

/// The verdict of a run from its error and control signals (see [`Verdict`]).
pub fn classify(s: &RunSummary, scale: &ReferenceScale) -> Verdict {
    let m = &s.metrics;
    if s.partial || s.stopped != "completed" {
        return Verdict::Diverged(format!("stopped early: {}", s.stopped));
    }
    if ![m.rms_um, m.max_um, m.ma_um, s.tv_u_v_per_s].iter().all(|v| v.is_finite()) {
        return Verdict::Diverged("a metric is not finite".into());
    }
    if m.rms_um > FAIL_RMS_SHARE * scale.range_um {
        return Verdict::Diverged(format!(
            "RMS error {:.3} µm above {:.0} % of the {} µm range",
            m.rms_um,
            100.0 * FAIL_RMS_SHARE,
            scale.range_um
        ));
    }
    if s.u_hf_share > HF_SHARE_LIMIT {
        return Verdict::Degraded(format!(
            "oscillation: {:.1} % of u's variance above the reference's band (limit {:.0} %)",
            100.0 * s.u_hf_share,
            100.0 * HF_SHARE_LIMIT
        ));
    }
    if s.tv_u_v_per_s > LIMIT_CYCLE_TV_RATIO * scale.tv_ref_v_per_s {
        return Verdict::Degraded(format!(
            "limit cycle: TV(u) {:.0} V/s above {LIMIT_CYCLE_TV_RATIO} x the reference's {:.1} V/s",
            s.tv_u_v_per_s, scale.tv_ref_v_per_s
        ));
    }
    Verdict::Ok
}

/// Why a run counts as failed (degraded or diverged), or None.
pub fn failure(s: &RunSummary, scale: &ReferenceScale) -> Option<String> {
    classify(s, scale).reason()
}

/// term_s of one run.
pub fn term(s: &RunSummary, scale: &ReferenceScale, w: &CostWeights) -> Term {
    let m = &s.metrics;
    let measure = match w.objective {
        Objective::Rms => m.rms_um,
        Objective::Iae => m.ma_um,
        Objective::Max => m.max_um,
    };
    let normalised = measure / scale.norm(w.objective);
    let chattering = (s.tv_u_v_per_s / scale.tv_ref_v_per_s - 1.0).max(0.0);
    let saturation = (s.saturated_pct / 100.0 - scale.sat_ref).max(0.0);
    let ordinary = normalised.ln() + w.chattering * chattering + w.saturation * saturation;
    let failed = failure(s, scale);
    let value = match &failed {
        None => ordinary,
        Some(_) if ordinary.is_finite() => FAIL_COST + ordinary.clamp(0.0, FAIL_COST),
        Some(_) => 2.0 * FAIL_COST,
    };
    Term { value, normalised, chattering, saturation, failed }
}

/// The term of a run that could not even start (the FMU rejected the parameters).
pub fn rejected_term(why: String) -> Term {
    Term { value: 2.0 * FAIL_COST, normalised: f64::NAN, chattering: f64::NAN, saturation: f64::NAN, failed: Some(why) }
}

/// The q-quantile (0 <= q <= 1) of `v` by linear interpolation between order statistics (Hyndman and
/// Fan's type 7, numpy's default); +inf entries sort last and make any quantile that reaches them
/// infinite. NaN for an empty slice.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let h = (s.len() - 1) as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let frac = h - lo as f64;
    if frac == 0.0 || lo + 1 >= s.len() {
        return s[lo];
    }
    if s[lo + 1].is_infinite() {
        return f64::INFINITY;
    }
    s[lo] + frac * (s[lo + 1] - s[lo])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_is_numpys_linear_rule() {
        // numpy.quantile([1, 2, 3, 4], 0.9) = 3.7; the median of an even count is the mean of the middle two.
        assert_eq!(quantile(&[4.0, 1.0, 3.0, 2.0], 0.9), 3.0 + 0.7 * 1.0);
        assert_eq!(quantile(&[4.0, 1.0, 3.0, 2.0], 0.5), 2.5);
        assert_eq!(quantile(&[5.0], 0.9), 5.0);
        assert_eq!(quantile(&[1.0, f64::INFINITY], 0.0), 1.0);
        assert!(quantile(&[1.0, f64::INFINITY], 0.5).is_infinite());
        assert!(quantile(&[], 0.5).is_nan());
    }
}
