//! The three control laws of the paper as pure state machines of (state, measurement): PID (eq. 44),
//! SMC (eq. 45) and FOSMC (eqs. 19-22), plus the adaptive FOSMC of the paper's section 6 (AFOSMC, see
//! [`crate::adaptive`]), one control update per sample, output clamped to [u_min, u_max]. Units
//! (docs/design.md, "Units"): x, e, sigma in µm, u in V at the DAC, time in s.
//!
//! **The observer loop (docs/design.md, "The observer in the control law").** SMC and FOSMC use h_hat, an internal Duhem observer (the
//! controller's own copy of eq. 7's hysteresis, parameters [`ControllerConfig::model`]) driven by the
//! controller's own clamped output. Under a zero-order hold h changes only at the input's jump, so
//! h_hat after this sample depends on this sample's u: `u = (v - a2 h_hat(u)) / a1` is algebraic in
//! u. [`solve_observer_loop`] solves `a1 u + a2 h(u_prev -> u) = v` by safeguarded Newton (exact jump
//! and its derivative from [`crate::duhem`]), clamps to [u_min, u_max] and returns h at the applied u,
//! so the observer advances with exactly what the plant receives. PID runs the same observer for its
//! h_hat diagnostic only.
//!
//! **Non-finite inputs.** Outputs are never NaN. A sample with a NaN or infinite input, or one of
//! magnitude above [`INPUT_LIMIT`], is rejected: the controller keeps its state, returns its previous
//! outputs (u held) and counts the sample ([`Controller::rejected_inputs`]).
//!
//! **Initial conditions.** Zero history, as eq. 12 assumes: e = 0 and all filter/integrator states 0
//! before the first sample; the observer starts at (u_init, h_init), the plant's state at rest.

use crate::adaptive::{AdaptiveGain, AdaptiveParams};
use crate::duhem::{hysteresis_jump, DuhemParams, JumpFrom};
use crate::fal::Fal;
use crate::oustaloup::{GainConvention, Oustaloup, OustaloupFilter, MAX_N};
use serde::{Deserialize, Serialize};

/// Inputs with a magnitude above this (µm, µm/s) are rejected like NaN: nothing physical on a
/// nanopositioning stage is 1 km, and it keeps every intermediate finite.
pub const INPUT_LIMIT: f64 = 1e9;

/// `algorithm` parameter (the FMU's Enumeration items).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Algorithm {
    Pid = 1,
    Smc = 2,
    #[default]
    Fosmc = 3,
    /// FOSMC plus an adaptive estimate of the lumped-disturbance bound ([`crate::adaptive`]).
    Afosmc = 4,
}

/// How eq. 44's integral and derivative are discretised (docs/design.md, "PID form").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum PidForm {
    /// The gains are per-sample coefficients (docs/design.md, "Eq. 40 (identification)"):
    /// `u_k = kp e_k + ki sum_{j<=k} e_j + kd (e_k - e_{k-1})`. The default, with Table 1's gains.
    /// The closed loop therefore changes with the sample time (ki/Ts and kd*Ts are the equivalent
    /// continuous gains; see [`ControllerConfig::pid_continuous_equivalent`]).
    #[default]
    PerSample = 1,
    /// Eq. 44 with Ts: `u_k = kp e_k + ki Ts sum_{j<=k} e_j + kd (e_k - e_{k-1})/Ts`. Table 1's kd then
    /// destabilises the loop at Ts = 1e-4 s (kd/Ts = 15 V/µm).
    Continuous = 2,
}

/// The FOSMC sliding surface (docs/design.md, "FOSMC surface").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum SurfaceForm {
    /// Eq. 8/20 as printed: sigma = e + lambda D^r e, control-law term lambda D^(r+1) e (the
    /// backward difference of the Oustaloup output). Unstable at Table 1's lambda = 2000;
    /// it works only for lambda below about 0.01 at Ts = 1e-4 s.
    Literal = 1,
    /// sigma = e + lambda D^(r-1) e, control-law term lambda D^r e: the fractional generalisation of
    /// the SMC surface (r = 0 gives e + lambda int e). The default.
    #[default]
    FractionalPi = 2,
}

/// FOSMC's reaching law u2(sigma) (docs/fmus.md, "Controller variants").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum ReachingLaw {
    /// Eq. 21: u2 = k1 Fal(sigma, eps1, delta1) + k2 Fal(sigma, eps2, delta2). The default.
    #[default]
    TwoPower = 1,
    /// u2 = k_lin sigma: the ablation's linear law (what the fractional surface does without the
    /// two-power law).
    Linear = 2,
}

macro_rules! enum_from_i32 {
    ($t:ty, $what:literal, $($v:literal => $name:ident),+) => {
        impl TryFrom<i32> for $t {
            type Error = String;
            fn try_from(v: i32) -> Result<Self, String> {
                match v {
                    $($v => Ok(<$t>::$name),)+
                    _ => Err(format!(concat!($what, " {} is not one of ", $(stringify!($v), " (", stringify!($name), ") "),+), v)),
                }
            }
        }
    };
}
enum_from_i32!(Algorithm, "algorithm", 1 => Pid, 2 => Smc, 3 => Fosmc, 4 => Afosmc);

impl Algorithm {
    /// Every algorithm, by item number.
    pub const ALL: [Algorithm; 4] = [Algorithm::Pid, Algorithm::Smc, Algorithm::Fosmc, Algorithm::Afosmc];
    /// The item names (the StageController's `Algorithm` enumeration, the harness's controller names).
    pub const NAMES: [&'static str; 4] =
        [Self::ALL[0].name(), Self::ALL[1].name(), Self::ALL[2].name(), Self::ALL[3].name()];

    pub const fn name(self) -> &'static str {
        match self {
            Algorithm::Pid => "PID",
            Algorithm::Smc => "SMC",
            Algorithm::Fosmc => "FOSMC",
            Algorithm::Afosmc => "AFOSMC",
        }
    }
}
enum_from_i32!(PidForm, "PID form", 1 => PerSample, 2 => Continuous);
enum_from_i32!(SurfaceForm, "surface form", 1 => Literal, 2 => FractionalPi);
enum_from_i32!(ReachingLaw, "reaching law", 1 => TwoPower, 2 => Linear);

/// One sample's measurements and reference.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ControllerInputs {
    /// reference position x_d (µm)
    pub x_ref: f64,
    /// reference velocity dx_d/dt (µm/s)
    pub dx_ref: f64,
    /// measured position x (µm)
    pub x_meas: f64,
}

/// One sample's output and diagnostics. Never NaN.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ControllerOutputs {
    /// applied (clamped) control voltage (V)
    pub u: f64,
    /// tracking error e = x_d - x (µm)
    pub e: f64,
    /// sliding surface (µm); 0 for PID
    pub sigma: f64,
    /// observer's hysteresis state at the applied u (V)
    pub h_hat: f64,
    /// FOSMC: u1 of eq. 20 (µm/s), with h_hat at the applied u. SMC: the bracket of eq. 45 (µm/s).
    /// PID: the proportional + integral part (V).
    pub u1: f64,
    /// FOSMC: u2 of eq. 21 (µm/s). AFOSMC: u2 of eq. 21 plus the adaptive term phi_hat sat(sigma /
    /// delta) ([`crate::adaptive`]). SMC: a1 eta sgn(sigma) (µm/s), so that u = (u1 + u2)/a1 when not
    /// clamped. PID: the derivative part (V).
    pub u2: f64,
}

/// Every parameter of the three controllers. Defaults are Table 1's values where they work.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerConfig {
    pub algorithm: Algorithm,
    /// output range (V at the DAC; default 0-10 V)
    pub u_min: f64,
    pub u_max: f64,

    /// PID (eq. 44), Table 1: kp 0.5030, ki 1.1358, kd 0.0015, in the [`PidForm::PerSample`] sense.
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    pub pid_form: PidForm,
    /// PID plus the inverse-model feedforward: u = u_ff(x_ref, dx_ref) + PID(e), u_ff solving the
    /// internal model a1 u + a2 h(u) = dx_ref - a0 x_ref along the reference (default false).
    pub pid_feedforward: bool,

    /// SMC (eq. 45), Table 1: lambda 2500 (1/s), eta 0.225 (V).
    pub smc_lambda: f64,
    pub smc_eta: f64,
    /// SMC boundary layer (µm): sgn(sigma) becomes sat(sigma / smc_boundary). 0 (the default) is
    /// the paper's sgn.
    pub smc_boundary: f64,

    /// FOSMC lambda. Default 10 with the fractional-PI surface; Table 1's value is 2000, which only
    /// the literal surface would use and which diverges there (docs/design.md, "FOSMC surface"). Larger lambda tracks
    /// better on an ideal plant (30: 0.29 µm RMS at 100 Hz against 0.51), but on the nominal stage with
    /// a 1.5 kHz flexure mode, one sample of delay and a 10-20 % model mismatch together, 30 diverges
    /// while 10 and 20 hold: 10 keeps a margin of about 2x.
    pub fosmc_lambda: f64,
    /// fractional order r, 0 <= r < 1 (Table 1: 0.6). r = 0 is the integer-order surface
    /// sigma = e + lambda int e with term lambda e, without Oustaloup filters (fractional-PI surface).
    pub r: f64,
    /// The reaching law u2 (default the two-power law of eq. 21) and the linear law's gain (1/s).
    pub reaching_law: ReachingLaw,
    pub k_lin: f64,
    /// two-power reaching law (eq. 21): eps1 > 1, 0 < eps2 < 1, boundary layers (µm), gains (µm/s)
    pub eps1: f64,
    pub eps2: f64,
    pub delta1: f64,
    pub delta2: f64,
    pub k1: f64,
    pub k2: f64,
    /// Oustaloup band (rad/s) and N (paper: 1, 1000, 1) and gain convention (docs/design.md, "Oustaloup gain")
    pub w_low: f64,
    pub w_high: f64,
    pub oustaloup_n: usize,
    pub gain_convention: GainConvention,
    pub surface: SurfaceForm,

    /// The controller's internal model (h_hat observer and the a0, a1, a2 of eqs. 20 and 45).
    pub model: DuhemParams,
    /// Observer state before the first sample: the input held so far (V) and h (V). Default (0, 0),
    /// the nominal stage at rest.
    pub u_init: f64,
    pub h_init: f64,

    /// AFOSMC only: the adaptive law of the disturbance-bound estimate (gamma, delta_a, leak, phi_min,
    /// phi_max, phi_hat0; [`crate::adaptive`], where the defaults are derived).
    pub adaptive: AdaptiveParams,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            algorithm: Algorithm::Fosmc,
            u_min: 0.0,
            u_max: 10.0,
            kp: 0.5030,
            ki: 1.1358,
            kd: 0.0015,
            pid_form: PidForm::PerSample,
            pid_feedforward: false,
            smc_lambda: 2500.0,
            smc_eta: 0.225,
            smc_boundary: 0.0,
            fosmc_lambda: 10.0,
            r: 0.6,
            reaching_law: ReachingLaw::TwoPower,
            k_lin: 1000.0,
            eps1: 2.1,
            eps2: 0.9,
            delta1: 0.1,
            delta2: 0.01,
            k1: 400.0,
            k2: 300.0,
            w_low: 1.0,
            w_high: 1000.0,
            oustaloup_n: 1,
            gain_convention: GainConvention::Standard,
            surface: SurfaceForm::FractionalPi,
            model: DuhemParams::nominal(),
            u_init: 0.0,
            h_init: 0.0,
            adaptive: AdaptiveParams::default(),
        }
    }
}

impl ControllerConfig {
    /// Checks every parameter; the message names the offending one.
    pub fn validate(&self) -> Result<(), String> {
        let finite = [
            ("u_min", self.u_min),
            ("u_max", self.u_max),
            ("kp", self.kp),
            ("ki", self.ki),
            ("kd", self.kd),
            ("smc_lambda", self.smc_lambda),
            ("smc_eta", self.smc_eta),
            ("smc_boundary", self.smc_boundary),
            ("fosmc_lambda", self.fosmc_lambda),
            ("r", self.r),
            ("k_lin", self.k_lin),
            ("eps1", self.eps1),
            ("eps2", self.eps2),
            ("delta1", self.delta1),
            ("delta2", self.delta2),
            ("k1", self.k1),
            ("k2", self.k2),
            ("w_low", self.w_low),
            ("w_high", self.w_high),
            ("u_init", self.u_init),
            ("h_init", self.h_init),
        ];
        for (name, v) in finite {
            if !v.is_finite() {
                return Err(format!("controller parameter {name} must be finite, got {v}"));
            }
        }
        if self.u_min >= self.u_max {
            return Err(format!("controller output range: u_min = {} must be < u_max = {}", self.u_min, self.u_max));
        }
        for (name, v) in [
            ("smc_lambda", self.smc_lambda),
            ("smc_eta", self.smc_eta),
            ("smc_boundary", self.smc_boundary),
            ("fosmc_lambda", self.fosmc_lambda),
            ("k_lin", self.k_lin),
            ("k1", self.k1),
            ("k2", self.k2),
        ] {
            if v < 0.0 {
                return Err(format!("controller parameter {name} must be >= 0, got {v}"));
            }
        }
        if !(self.r >= 0.0 && self.r < 1.0) {
            return Err(format!("fractional order r = {} must lie in [0, 1) (0: the integer-order surface)", self.r));
        }
        if self.r == 0.0 && self.surface == SurfaceForm::Literal {
            return Err("r = 0 (the integer-order surface) needs surface = FractionalPi".into());
        }
        if self.eps1 <= 1.0 {
            return Err(format!("eps1 = {} must be > 1 (eq. 21)", self.eps1));
        }
        if !(self.eps2 > 0.0 && self.eps2 < 1.0) {
            return Err(format!("eps2 = {} must lie in (0, 1) (eq. 21)", self.eps2));
        }
        if self.delta1 <= 0.0 {
            return Err(format!("delta1 = {} must be > 0 (eq. 22)", self.delta1));
        }
        if self.delta2 <= 0.0 {
            return Err(format!("delta2 = {} must be > 0 (eq. 22)", self.delta2));
        }
        if self.w_low <= 0.0 || self.w_high <= self.w_low {
            return Err(format!(
                "Oustaloup band: need 0 < w_low < w_high, got w_low = {}, w_high = {}",
                self.w_low, self.w_high
            ));
        }
        if self.oustaloup_n > MAX_N {
            return Err(format!("oustaloup_n = {} exceeds the maximum {MAX_N}", self.oustaloup_n));
        }
        self.adaptive.validate()?;
        self.model.validate().map_err(|e| format!("controller model: {e}"))
    }

    /// The [`PidForm::Continuous`] gains that reproduce the per-sample PID with (kp, ki, kd) at sample
    /// time `ts`: (kp, ki/ts, kd*ts). At Ts = 1e-4 s Table 1 gives ki = 11358 V/(µm s),
    /// kd = 1.5e-7 V s/µm.
    pub fn pid_continuous_equivalent(&self, ts: f64) -> Self {
        Self { ki: self.ki / ts, kd: self.kd * ts, pid_form: PidForm::Continuous, ..self.clone() }
    }
}

/// Convergence tolerance of [`solve_observer_loop`], relative to u_max - u_min: 1e-8 V on the 0-10 V
/// range, which moves x by a1 Ts 1e-8 V = 6e-9 µm per sample at 10 kHz.
pub const SOLVE_TOL: f64 = 1e-9;

/// Result of [`solve_observer_loop`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObserverSolution {
    /// the applied u, in [u_min, u_max]
    pub u: f64,
    /// h at the applied u: hysteresis_jump(u_prev, u, h_prev)
    pub h: f64,
    /// number of evaluations of the hysteresis jump
    pub evaluations: u32,
}

/// Solves `a1 u + a2 h(u) = v`, h(u) = hysteresis_jump(p, u_prev, u, h_prev), for u clamped to
/// [u_min, u_max] (docs/design.md, "The observer in the control law").
///
/// With G(u) = u + (a2/a1) h(u) - v/a1, increasing for sane parameters (G' = 1 + (a2/a1) dh/du > 0),
/// the clamped root is u_min if G(u_min) >= 0, u_max if G(u_max) <= 0, else the root. Newton from a
/// first step taken at u_prev (where h is known, with the one-sided slope of the jump's direction),
/// safeguarded by a bracket [lo, hi] (each evaluation narrows it); a Newton step that leaves the
/// bracket, or a non-positive slope, falls back to the untried bound or to bisection. Converged when
/// the Newton correction at the last evaluated point is below [`SOLVE_TOL`] `(u_max - u_min)`. The
/// returned h is always evaluated at the returned u, so the observer stays exactly the plant's
/// hysteresis for the applied u. If G is not monotone (only from states the stage cannot reach, where
/// 1 + (a2/a1) dh/du < 0) the root need not be unique; the solver then returns one root or a bound.
pub fn solve_observer_loop(
    p: &DuhemParams,
    u_prev: f64,
    h_prev: f64,
    v: f64,
    u_min: f64,
    u_max: f64,
) -> ObserverSolution {
    const MAX_EVAL: u32 = 60;
    let c = p.a2 / p.a1;
    // Divisions by constants or by the state are taken off the v -> u chain (the closed loop waits for
    // it every sample): 1/a1 and 1/G'(u_prev) do not depend on v, so they overlap with the control law.
    let w = v * (1.0 / p.a1);
    let tol = SOLVE_TOL * (u_max - u_min);

    // First step from u_prev, free of charge: h(u_prev) = h_prev, and on the side the residual points
    // to the jump's slope is h' = s alpha (f - h) + g and its curvature h'' = s alpha (f' - h') + g'.
    // A Chebyshev step (Newton plus the curvature correction) leaves an error of third order in the
    // jump, so that one evaluation usually suffices (the 10 kHz closed loop: always one).
    // r = s alpha f + g and r' at u_prev come with the jump's Taylor shift to u_prev, which the
    // evaluations on that side then reuse (`first`); the other side is shifted only if Newton goes there.
    let r0 = w - u_prev - c * h_prev; // = -G(u_prev)
    let first = JumpFrom::new(p, u_prev, h_prev, r0 >= 0.0);
    let s = first.c();
    let dh0 = first.r0() - s * h_prev;
    let dg0 = 1.0 + c * dh0;
    let guess = if dg0 > 0.0 {
        let inv = 1.0 / dg0;
        let dn = r0 * inv;
        let half_d2g = 0.5 * c * (first.dr0() - s * dh0) * inv;
        let dc = dn - half_d2g * (dn * dn);
        // keep the Chebyshev correction only while it is a correction
        u_prev + if dc * dn > 0.0 && dc.abs() < 2.0 * dn.abs() { dc } else { dn }
    } else {
        u_prev + r0
    };
    let mut u = if guess.is_finite() { guess.clamp(u_min, u_max) } else { 0.5 * (u_min + u_max) };
    let mut other: Option<JumpFrom> = None;

    // Bracket: G(u_prev) = -r0 is known, so u_prev bounds the root on one side.
    let (mut lo, mut hi) = (u_min, u_max);
    let (mut lo_tried, mut hi_tried) = (false, false);
    if u_prev > u_min && u_prev < u_max {
        if r0 > 0.0 {
            (lo, lo_tried) = (u_prev, true);
        } else if r0 < 0.0 {
            (hi, hi_tried) = (u_prev, true);
        }
    }
    let mut n = 0;
    loop {
        // = hysteresis_jump_with_derivative(p, u_prev, u, h_prev), bit for bit
        let (h, dh) = if first.serves(u) {
            first.eval(u)
        } else {
            other.get_or_insert_with(|| JumpFrom::new(p, u_prev, h_prev, !first.up())).eval(u)
        };
        n += 1;
        let g = u + c * h - w;
        let dg = 1.0 + c * dh;
        let newton = u - g / dg;
        if g == 0.0 || n >= MAX_EVAL || (dg > 0.0 && (newton - u).abs() <= tol) {
            return ObserverSolution { u, h, evaluations: n };
        }
        if g > 0.0 {
            if u <= u_min {
                return ObserverSolution { u, h, evaluations: n }; // root at or below u_min
            }
            hi = u;
            hi_tried = true;
        } else {
            if u >= u_max {
                return ObserverSolution { u, h, evaluations: n }; // root at or above u_max
            }
            lo = u;
            lo_tried = true;
        }
        let next = if dg > 0.0 && newton > lo && newton < hi {
            newton
        } else if dg > 0.0 && newton <= lo && !lo_tried {
            lo
        } else if dg > 0.0 && newton >= hi && !hi_tried {
            hi
        } else {
            0.5 * (lo + hi)
        };
        if (next - u).abs() <= tol {
            // the bracket has collapsed onto u
            return ObserverSolution { u, h, evaluations: n };
        }
        u = next;
    }
}

/// Per-algorithm dynamic state (separate from the filters so that reset is one assignment).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
struct DynState {
    /// observer: last applied u and h there
    u_prev: f64,
    h_prev: f64,
    /// PID: sum of e (per-sample) or Ts-weighted sum; SMC: integral of e
    integ: f64,
    /// PID: previous error; Literal FOSMC: previous Oustaloup output D^r e
    prev: f64,
    last: ControllerOutputs,
    rejected: u64,
    evaluations: u64,
    /// AFOSMC: the disturbance-bound estimate phi_hat (µm/s) for the next sample
    phi_hat: f64,
    /// PID with feedforward: the model inverse's own observer state (u_ff, h there), walked along
    /// the reference alone
    ff_u: f64,
    ff_h: f64,
}

/// The controller: [`ControllerConfig`] + sample time + state. `Clone` and serde give bit-identical
/// save/restore (with a format that round-trips f64, e.g. serde_json with `float_roundtrip`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Controller {
    cfg: ControllerConfig,
    ts: f64,
    fal1: Fal,
    fal2: Fal,
    /// FOSMC only: D^r (Literal) or D^(r-1) (FractionalPi) of e, for sigma
    surf: Option<OustaloupFilter>,
    /// FOSMC FractionalPi only: D^r e, for the control-law term
    term: Option<OustaloupFilter>,
    /// AFOSMC: the adaptive law discretised at ts
    adapt: AdaptiveGain,
    st: DynState,
}

impl Controller {
    /// A controller at sample time `ts` (s): validates the configuration and discretises the Oustaloup
    /// filters (FOSMC only; they need sqrt(w_low w_high) below 0.9x the Nyquist frequency).
    pub fn new(cfg: ControllerConfig, ts: f64) -> Result<Self, String> {
        cfg.validate()?;
        check_ts(ts)?;
        let (surf, term) = if matches!(cfg.algorithm, Algorithm::Fosmc | Algorithm::Afosmc) && cfg.r > 0.0 {
            let design = |r| Oustaloup::new(r, cfg.w_low, cfg.w_high, cfg.oustaloup_n, cfg.gain_convention);
            match cfg.surface {
                SurfaceForm::Literal => (Some(design(cfg.r)?.discretize(ts)?), None),
                SurfaceForm::FractionalPi => {
                    (Some(design(cfg.r - 1.0)?.discretize(ts)?), Some(design(cfg.r)?.discretize(ts)?))
                }
            }
        } else {
            (None, None)
        };
        let mut c = Self {
            fal1: Fal::new(cfg.eps1, cfg.delta1),
            fal2: Fal::new(cfg.eps2, cfg.delta2),
            ts,
            surf,
            term,
            adapt: AdaptiveGain::new(&cfg.adaptive, ts),
            st: DynState {
                u_prev: 0.0,
                h_prev: 0.0,
                integ: 0.0,
                prev: 0.0,
                last: ControllerOutputs::default(),
                rejected: 0,
                evaluations: 0,
                phi_hat: 0.0,
                ff_u: 0.0,
                ff_h: 0.0,
            },
            cfg,
        };
        c.reset();
        Ok(c)
    }

    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    pub fn sample_time(&self) -> f64 {
        self.ts
    }

    /// Changes the sample time (the FMU's communication step). Re-discretises the Oustaloup filters,
    /// keeping their state, only when `ts` differs from the current one by more than 1e-12 relative
    /// (fmpy passes steps such as 0.10000000000000003). On error nothing changes.
    pub fn set_sample_time(&mut self, ts: f64) -> Result<(), String> {
        check_ts(ts)?;
        if (ts - self.ts).abs() <= 1e-12 * self.ts {
            return Ok(());
        }
        let mut surf = self.surf.clone();
        let mut term = self.term.clone();
        for f in surf.iter_mut().chain(term.iter_mut()) {
            f.set_sample_time(ts)?;
        }
        self.surf = surf;
        self.term = term;
        self.adapt = AdaptiveGain::new(&self.cfg.adaptive, ts);
        self.ts = ts;
        Ok(())
    }

    /// Back to the state just after [`Controller::new`] (same sample time).
    pub fn reset(&mut self) {
        for f in self.surf.iter_mut().chain(self.term.iter_mut()) {
            f.reset();
        }
        let (u0, h0) = (self.cfg.u_init, self.cfg.h_init);
        self.st = DynState {
            u_prev: u0,
            h_prev: h0,
            integ: 0.0,
            prev: 0.0,
            last: ControllerOutputs { u: u0.clamp(self.cfg.u_min, self.cfg.u_max), h_hat: h0, ..Default::default() },
            rejected: 0,
            evaluations: 0,
            phi_hat: self.cfg.adaptive.phi_hat0,
            ff_u: u0,
            ff_h: h0,
        };
    }

    /// The outputs of the last step (before the first one: u = clamp(u_init), h_hat = h_init).
    pub fn last_outputs(&self) -> ControllerOutputs {
        self.st.last
    }

    /// Samples rejected for non-finite or out-of-range inputs since the last reset.
    pub fn rejected_inputs(&self) -> u64 {
        self.st.rejected
    }

    /// Hysteresis-jump evaluations spent in the observer loop since the last reset.
    pub fn observer_evaluations(&self) -> u64 {
        self.st.evaluations
    }

    /// The observer state: (last applied u, h_hat there).
    pub fn observer(&self) -> (f64, f64) {
        (self.st.u_prev, self.st.h_prev)
    }

    /// AFOSMC: the disturbance-bound estimate phi_hat (µm/s) the next sample will use (phi_hat0 after
    /// a reset). 0 for the other algorithms, which have no adaptive term.
    pub fn phi_hat(&self) -> f64 {
        if self.cfg.algorithm == Algorithm::Afosmc {
            self.st.phi_hat
        } else {
            0.0
        }
    }

    /// AFOSMC: the adaptive law as discretised at the current sample time.
    pub fn adaptive_gain(&self) -> &AdaptiveGain {
        &self.adapt
    }

    /// One control update from the inputs at the sample's start; the output is held over the sample.
    pub fn step(&mut self, inp: &ControllerInputs) -> ControllerOutputs {
        let mut out = self.st.last;
        self.step_into(inp, &mut out);
        out
    }

    /// [`Controller::step`] with the outputs stored in `out` instead of returned. An FMU's step passes
    /// the fields its getters read, so that u goes from the control law to the getter through one
    /// store (copying a returned value there is one more store-to-load forward on the closed loop's
    /// critical path). The control laws are `#[inline(always)]` for that: called, each returns through a
    /// temporary, which the compiler may not write to `out` directly because the law could unwind.
    pub fn step_into(&mut self, inp: &ControllerInputs, out: &mut ControllerOutputs) {
        let ok = |v: f64| v.is_finite() && v.abs() <= INPUT_LIMIT;
        if !(ok(inp.x_ref) && ok(inp.dx_ref) && ok(inp.x_meas)) {
            self.st.rejected += 1;
            *out = self.st.last;
            return;
        }
        *out = match self.cfg.algorithm {
            Algorithm::Pid => self.step_pid(inp),
            Algorithm::Smc => self.step_smc(inp),
            Algorithm::Fosmc => self.step_fosmc(inp, false),
            Algorithm::Afosmc => self.step_fosmc(inp, true),
        };
        self.st.last = *out;
    }

    fn solve(&mut self, v: f64) -> (f64, f64) {
        let c = &self.cfg;
        let sol = solve_observer_loop(&c.model, self.st.u_prev, self.st.h_prev, v, c.u_min, c.u_max);
        self.st.evaluations += sol.evaluations as u64;
        self.st.u_prev = sol.u;
        self.st.h_prev = sol.h;
        (sol.u, sol.h)
    }

    /// Eq. 44 with conditional-integration anti-windup: the integrator does not accumulate on a
    /// sample whose unclamped output lies beyond a limit and whose error pushes further out.
    #[inline(always)]
    fn step_pid(&mut self, inp: &ControllerInputs) -> ControllerOutputs {
        let c = &self.cfg;
        let e = inp.x_ref - inp.x_meas;
        let (wi, wd) = match c.pid_form {
            PidForm::PerSample => (1.0, 1.0),
            PidForm::Continuous => (self.ts, 1.0 / self.ts),
        };
        let d = c.kd * (e - self.st.prev) * wd;
        // The feedforward walks its own observer along the reference: u_ff does not depend on e.
        let u_ff = if c.pid_feedforward {
            let v = inp.dx_ref - c.model.a0 * inp.x_ref;
            let s = solve_observer_loop(&c.model, self.st.ff_u, self.st.ff_h, v, c.u_min - 1e3, c.u_max + 1e3);
            self.st.evaluations += s.evaluations as u64;
            (self.st.ff_u, self.st.ff_h) = (s.u, s.h);
            Some(s.u)
        } else {
            None
        };
        let with_ff = |pi: f64| u_ff.map_or(pi, |f| f + pi);
        let mut integ = self.st.integ + wi * e;
        let mut pi = with_ff(c.kp * e + c.ki * integ);
        let raw = pi + d;
        if (raw > c.u_max && c.ki * e > 0.0) || (raw < c.u_min && c.ki * e < 0.0) {
            integ = self.st.integ;
            pi = with_ff(c.kp * e + c.ki * integ);
        }
        let u = (pi + d).clamp(c.u_min, c.u_max);
        self.st.integ = integ;
        self.st.prev = e;
        let h = hysteresis_jump(&c.model, self.st.u_prev, u, self.st.h_prev);
        self.st.evaluations += 1;
        self.st.u_prev = u;
        self.st.h_prev = h;
        ControllerOutputs { u, e, sigma: 0.0, h_hat: h, u1: pi, u2: d }
    }

    /// Eq. 45 with sigma = e + lambda int e (docs/design.md, "SMC's surface and eta"): a1 u + a2 h_hat(u) =
    /// dx_d - a0 x + lambda e + a1 eta sgn(sigma), sgn(0) = 0. The integral (rectangle rule) is frozen
    /// while the output is clamped and e pushes further into the limit.
    #[inline(always)]
    fn step_smc(&mut self, inp: &ControllerInputs) -> ControllerOutputs {
        let e = inp.x_ref - inp.x_meas;
        let integ = self.st.integ + self.ts * e;
        let (m, lambda, eta) = (self.cfg.model, self.cfg.smc_lambda, self.cfg.smc_eta);
        let sigma = e + lambda * integ;
        let phi = self.cfg.smc_boundary;
        let sgn = if phi > 0.0 {
            (sigma / phi).clamp(-1.0, 1.0)
        } else if sigma > 0.0 {
            1.0
        } else if sigma < 0.0 {
            -1.0
        } else {
            0.0
        };
        let base = inp.dx_ref - m.a0 * inp.x_meas + lambda * e;
        let u2 = m.a1 * eta * sgn;
        let (u, h) = self.solve(base + u2);
        if !self.pushes_into_limit(u, e) {
            self.st.integ = integ;
        }
        ControllerOutputs { u, e, sigma, h_hat: h, u1: base - m.a2 * h, u2 }
    }

    /// Eqs. 19-22: a1 u + a2 h_hat(u) = dx_d - a0 x + lambda (fractional term) + u2,
    /// u2 = k1 Fal(sigma, eps1, delta1) + k2 Fal(sigma, eps2, delta2); x = x_meas.
    /// Anti-windup as SMC's: the fractional operators (whose D^(r-1) is an integral down to w_low) do
    /// not advance on a sample where the output is clamped and e pushes further into the limit.
    ///
    /// `adaptive` (AFOSMC): u2 also carries phi_hat sat(sigma/delta) ([`AdaptiveGain::term`]), and
    /// phi_hat then advances by the exact sampled adaptive law ([`AdaptiveGain::advance`]), frozen
    /// like the fractional operators while the output is clamped and e pushes further (adaptive
    /// windup: the estimate must not grow for want of authority). With phi_hat = 0 nothing is added,
    /// so the arithmetic is FOSMC's bit for bit.
    #[inline(always)]
    fn step_fosmc(&mut self, inp: &ControllerInputs, adaptive: bool) -> ControllerOutputs {
        let e = inp.x_ref - inp.x_meas;
        let lambda = self.cfg.fosmc_lambda;
        let (sigma, term, y) = match (&self.surf, &self.term) {
            // FractionalPi: sigma = e + lambda D^(r-1) e, term lambda D^r e
            (Some(s), Some(t)) => (e + lambda * s.peek(e), lambda * t.peek(e), 0.0),
            // Literal: sigma = e + lambda D^r e, term lambda D^(r+1) e = lambda d/dt (D^r e)
            (Some(s), None) => {
                let y = s.peek(e);
                (e + lambda * y, lambda * (y - self.st.prev) / self.ts, y)
            }
            // r = 0: sigma = e + lambda int e (rectangle rule, as SMC's), term lambda e
            _ => (e + lambda * (self.st.integ + self.ts * e), lambda * e, 0.0),
        };
        let mut u2 = self.reaching_law(sigma);
        let phi_hat = self.st.phi_hat;
        if adaptive && phi_hat > 0.0 {
            u2 += self.adapt.term(phi_hat, sigma);
        }
        let m = self.cfg.model;
        let base = inp.dx_ref - m.a0 * inp.x_meas + term;
        let (u, h) = self.solve(base + u2);
        if !self.pushes_into_limit(u, e) {
            // (two plain `if let`s: a chained iterator over the two Options cost more than a section)
            if let Some(f) = &mut self.surf {
                f.step(e);
            }
            if let Some(f) = &mut self.term {
                f.step(e);
            }
            if self.surf.is_none() {
                self.st.integ += self.ts * e;
            }
            self.st.prev = y;
            if adaptive {
                self.st.phi_hat = self.adapt.advance(phi_hat, sigma);
            }
        }
        ControllerOutputs { u, e, sigma, h_hat: h, u1: base - m.a2 * h, u2 }
    }

    /// u2 of eq. 21. Outside both boundary layers the two powers share one logarithm (one ln and two
    /// exp instead of two pow: this runs every sample).
    #[inline]
    fn reaching_law(&self, sigma: f64) -> f64 {
        if self.cfg.reaching_law == ReachingLaw::Linear {
            return self.cfg.k_lin * sigma;
        }
        let (k1, k2) = (self.cfg.k1, self.cfg.k2);
        let a = sigma.abs();
        if a > self.fal1.delta && a > self.fal2.delta {
            let l = a.ln();
            (k1 * (self.fal1.eps * l).exp() + k2 * (self.fal2.eps * l).exp()).copysign(sigma)
        } else {
            k1 * self.fal1.eval(sigma) + k2 * self.fal2.eval(sigma)
        }
    }

    /// True when u sits on a limit and a positive e (which asks for more u when a1 > 0) pushes beyond it.
    fn pushes_into_limit(&self, u: f64, e: f64) -> bool {
        let push = e * self.cfg.model.a1.signum();
        (u >= self.cfg.u_max && push > 0.0) || (u <= self.cfg.u_min && push < 0.0)
    }
}

fn check_ts(ts: f64) -> Result<(), String> {
    if ts.is_finite() && ts > 0.0 {
        Ok(())
    } else {
        Err(format!("controller sample time {ts} must be finite and > 0"))
    }
}

/// The tracking error FOSMC settles to on the ideal stage (a0 < 0, no flexure, no noise) following
/// the paper's sine 18 sin(2 pi f t - pi/2) + 18 µm at sample time `ts`: (max |e|, RMS e) over
/// whole periods, in µm. The one derivation the tests bound FOSMC's tracking by:
///
/// - Under the zero-order hold the stage advances x at gamma = (1 - e^(a0 Ts)) / (-a0 Ts) of the
///   rate the controller's continuous model asks for, a deficit (1 - gamma)/gamma |dx_d| that the
///   reaching law must balance. Outside its inner layer the law is about k2 |sigma|^eps2, so
///   |sigma| = ((1 - gamma)/gamma |dx_d| / k2)^(1/eps2): largest where |dx_d| is, 36 pi f µm/s, and
///   over a period its RMS is that peak times sqrt(mean |cos|^(2/eps2)).
/// - e follows from sigma through the surface's inverse, e = sigma / (1 + lambda D^(r-1)); at the
///   reference frequency w = 2 pi f that divides by |1 + lambda (j w)^(r-1)|.
///
/// It leaves out the k1 term (which helps) and the harmonics of sigma (odd ones, which the surface
/// passes a little more); measured, it is within 10 % of the runs. Needs the power branch of Fal:
/// the peak |sigma| above delta2 ([`fosmc_zoh_sigma_peak`]).
pub fn fosmc_zoh_tracking(c: &ControllerConfig, a0: f64, ts: f64, f_hz: f64) -> (f64, f64) {
    let sigma_max = fosmc_zoh_sigma_peak(c, a0, ts, f_hz);
    // mean of |cos|^p over a period, by the midpoint rule (smooth: 1e5 points are exact to 1e-9).
    let p = 2.0 / c.eps2;
    let n = 100_000;
    let mean = (0..n).map(|i| ((i as f64 + 0.5) / n as f64 * std::f64::consts::PI).cos().abs().powf(p)).sum::<f64>()
        / n as f64;
    let w = 2.0 * std::f64::consts::PI * f_hz;
    let m = w.powf(c.r - 1.0);
    let phase = (c.r - 1.0) * std::f64::consts::FRAC_PI_2;
    let gain = ((1.0 + c.fosmc_lambda * m * phase.cos()).powi(2) + (c.fosmc_lambda * m * phase.sin()).powi(2)).sqrt();
    (sigma_max / gain, sigma_max * mean.sqrt() / gain)
}

/// The peak |sigma| of [`fosmc_zoh_tracking`]: ((1 - gamma)/gamma 36 pi f / k2)^(1/eps2).
pub fn fosmc_zoh_sigma_peak(c: &ControllerConfig, a0: f64, ts: f64, f_hz: f64) -> f64 {
    let gamma = -(a0 * ts).exp_m1() / (-a0 * ts);
    let dx_max = 36.0 * std::f64::consts::PI * f_hz;
    ((1.0 - gamma) / gamma * dx_max / c.k2).powf(1.0 / c.eps2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::duhem::{DuhemState, LinearStep};
    use std::f64::consts::PI;

    const TS: f64 = 1e-4;

    /// `step_into` (the FMU's step) is `step` for every algorithm, a rejected input included.
    #[test]
    fn step_into_is_step() {
        for algorithm in [Algorithm::Pid, Algorithm::Smc, Algorithm::Fosmc, Algorithm::Afosmc] {
            let cfg = ControllerConfig { algorithm, ..Default::default() };
            let (mut a, mut b) = (Controller::new(cfg.clone(), TS).unwrap(), Controller::new(cfg, TS).unwrap());
            let mut out = ControllerOutputs::default();
            for k in 0..3000 {
                let t = k as f64 * TS;
                let x_meas = if k == 1500 { f64::NAN } else { 9.0 * (1.0 - (2.0 * PI * t).cos()) };
                let inp = ControllerInputs { x_ref: 10.0 * (1.0 - (2.0 * PI * t).cos()), dx_ref: 0.0, x_meas };
                a.step_into(&inp, &mut out);
                assert_eq!(out, b.step(&inp), "{algorithm:?} step {k}");
            }
            assert_eq!(a, b);
        }
    }

    /// Brute-force clamped root of a1 u + a2 h(u) = v by bisection on [u_min, u_max].
    fn bisect(p: &DuhemParams, u_prev: f64, h_prev: f64, v: f64, lo: f64, hi: f64) -> (f64, f64) {
        let g = |u: f64| p.a1 * u + p.a2 * hysteresis_jump(p, u_prev, u, h_prev) - v;
        let (mut a, mut b) = (lo, hi);
        if g(a) >= 0.0 {
            return (a, hysteresis_jump(p, u_prev, a, h_prev));
        }
        if g(b) <= 0.0 {
            return (b, hysteresis_jump(p, u_prev, b, h_prev));
        }
        for _ in 0..200 {
            let m = 0.5 * (a + b);
            if g(m) > 0.0 {
                b = m
            } else {
                a = m
            }
        }
        (a, hysteresis_jump(p, u_prev, a, h_prev))
    }

    #[test]
    fn newton_solve_matches_bisection() {
        // Observer states the stage can reach: (u, h) along a pseudo-random walk of the input through
        // the exact jump. (From unreachable states, e.g. h far below the loop at high u, G can fold
        // over, 1 + (a2/a1) dh/du < 0, and the root need not be unique.)
        let p = DuhemParams::nominal();
        let (mut u_prev, mut h_prev) = (0.0, 0.0);
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut worst: f64 = 0.0;
        let (mut evals, mut cases, mut clamped) = (0u32, 0u32, 0u32);
        for k in 0..400 {
            let u_next = 10.0 * rnd();
            h_prev = hysteresis_jump(&p, u_prev, u_next, h_prev);
            u_prev = u_next;
            // targets: small moves (the 10 kHz case), large moves, and beyond the rails
            let scale = [1.0, 100.0, 1e4, 1e5][k % 4];
            let v = p.a1 * u_prev + p.a2 * h_prev + scale * (2.0 * rnd() - 1.0);
            let sol = solve_observer_loop(&p, u_prev, h_prev, v, 0.0, 10.0);
            let (ub, hb) = bisect(&p, u_prev, h_prev, v, 0.0, 10.0);
            // accepted when the next Newton correction is below tol: the error is at most about tol
            let tol = SOLVE_TOL * 10.0;
            assert!((sol.u - ub).abs() < 2.0 * tol, "case {k}: {} vs {ub}", sol.u);
            assert!((sol.h - hb).abs() < 4.0 * tol, "case {k}");
            // h belongs to the returned u exactly
            assert_eq!(sol.h, hysteresis_jump(&p, u_prev, sol.u, h_prev));
            assert!((0.0..=10.0).contains(&sol.u));
            if sol.u == 0.0 || sol.u == 10.0 {
                clamped += 1;
            } else {
                // the residual of the algebraic loop is at rounding level
                let res = p.a1 * sol.u + p.a2 * sol.h - v;
                assert!(res.abs() < 1e-7 * p.a1, "case {k}: residual {res}");
            }
            worst = worst.max((sol.u - ub).abs());
            evals += sol.evaluations;
            cases += 1;
        }
        assert!(clamped > 20 && clamped < cases / 2, "{clamped}");
        println!(
            "observer loop: Newton vs bisection, {cases} cases ({clamped} clamped), max |du| = \
             {worst:.2e} V, mean {:.2} jump evaluations",
            evals as f64 / cases as f64
        );
    }

    #[test]
    fn solve_survives_a_non_monotone_model() {
        // a2/a1 dh/du < -1: G is not monotone; the safeguard still returns a point in range with a
        // small residual or a bound.
        let mut p = DuhemParams::nominal();
        p.a2 = -3.0 * p.a1;
        for dv in [-5e4, -10.0, 0.0, 10.0, 5e4] {
            let v = dv;
            let sol = solve_observer_loop(&p, 2.0, 0.3, v, 0.0, 10.0);
            assert!(sol.u.is_finite() && sol.h.is_finite() && (0.0..=10.0).contains(&sol.u));
            assert!(sol.evaluations <= 60);
        }
    }

    /// The ideal plant: the controller's own model, exact ZOH (duhem::DuhemState).
    struct Run {
        rms: f64,
        max_abs: f64,
        ma: f64,
        u_min_seen: f64,
        u_max_seen: f64,
        evals_per_step: f64,
        observer_mismatch: f64,
        /// share of the samples after the first period with u on a rail
        rail_fraction: f64,
    }

    fn closed_loop(cfg: &ControllerConfig, f_hz: f64, ts: f64, periods_after_first: f64) -> Run {
        let p = cfg.model;
        let mut ctrl = Controller::new(cfg.clone(), ts).unwrap();
        let lin = LinearStep::new(p.a0, ts);
        let mut plant = DuhemState::default();
        let t_end = (1.0 + periods_after_first) / f_hz;
        let n = (t_end / ts).round() as usize;
        let skip = (1.0 / f_hz / ts).round() as usize;
        let w = 2.0 * PI * f_hz;
        let (mut s2, mut sa, mut mx, mut cnt) = (0.0, 0.0, 0.0f64, 0usize);
        let (mut umin, mut umax) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut mismatch: f64 = 0.0;
        let mut rails = 0usize;
        for k in 0..n {
            let t = k as f64 * ts;
            let x_ref = 18.0 * (w * t - PI / 2.0).sin() + 18.0;
            let dx_ref = 18.0 * w * (w * t - PI / 2.0).cos();
            let out = ctrl.step(&ControllerInputs { x_ref, dx_ref, x_meas: plant.x });
            if k >= skip {
                let e = x_ref - plant.x;
                s2 += e * e;
                sa += e.abs();
                mx = mx.max(e.abs());
                cnt += 1;
                if out.u <= cfg.u_min || out.u >= cfg.u_max {
                    rails += 1;
                }
            }
            umin = umin.min(out.u);
            umax = umax.max(out.u);
            plant.step(&p, &lin, out.u, 0.0);
            mismatch = mismatch.max((plant.h - out.h_hat).abs());
        }
        Run {
            rms: (s2 / cnt as f64).sqrt(),
            max_abs: mx,
            ma: sa / cnt as f64,
            u_min_seen: umin,
            u_max_seen: umax,
            evals_per_step: ctrl.observer_evaluations() as f64 / n as f64,
            observer_mismatch: mismatch,
            rail_fraction: rails as f64 / cnt as f64,
        }
    }

    fn cfg(alg: Algorithm) -> ControllerConfig {
        ControllerConfig { algorithm: alg, ..Default::default() }
    }

    /// RMS bounds for the ideal plant, from the one error source left when the plant is the
    /// controller's own model: the zero-order hold. Held over a sample, u realises only gamma =
    /// (1 - e^(a0 Ts))/(-a0 Ts) = 0.906 of the commanded rate (docs/design.md, "Zero-order hold") and uses dx_d at the
    /// sample's start instead of its mean, a disturbance on de/dt of amplitude
    /// d = 18 w sqrt((1 - gamma)^2 + (w Ts/2)^2) (1121 µm/s at 100 Hz).
    /// - SMC: while a1 eta > d (1381 > 1121 µm/s up to 100 Hz) the switching term holds sigma at 0 and
    ///   only its chattering remains, one sample's swing a1 eta gamma Ts = 0.125 µm.
    /// - FOSMC: sigma settles where u2(sigma) = k1 Fal + k2 Fal = d; on the surface
    ///   e = sigma / |1 + lambda (jw)^(r-1)| (amplitude; RMS = amplitude / sqrt 2).
    /// - AFOSMC: its switching part u2 + u_a >= u2 (phi_hat >= 0), so sigma settles no farther out
    ///   than FOSMC's: FOSMC's bound holds (item 2 of the Lyapunov argument in `crate::adaptive`).
    /// - PID (per-sample, a linear loop dominated by its integrator): |e| = 18 w / (ki/Ts * G0) with
    ///   G0 = a1/(-a0) = 3.07 µm/V, the stage's gain without the hysteresis' share (a lower bound).
    ///
    /// Each estimate times 1.5.
    fn bound(c: &ControllerConfig, f_hz: f64, ts: f64) -> f64 {
        let p = c.model;
        let w = 2.0 * PI * f_hz;
        let gamma = (p.a0 * ts).exp_m1() / (p.a0 * ts);
        let d = 18.0 * w * ((1.0 - gamma).powi(2) + (w * ts / 2.0).powi(2)).sqrt();
        1.5 * match c.algorithm {
            Algorithm::Smc => {
                assert!(p.a1 * c.smc_eta > d, "SMC cannot reject the ZOH deficit at {f_hz} Hz");
                p.a1 * c.smc_eta * gamma * ts
            }
            Algorithm::Fosmc | Algorithm::Afosmc => {
                let u2 =
                    |s: f64| c.k1 * crate::fal::fal(s, c.eps1, c.delta1) + c.k2 * crate::fal::fal(s, c.eps2, c.delta2);
                let (mut a, mut b) = (0.0, 100.0);
                for _ in 0..100 {
                    let m = 0.5 * (a + b);
                    if u2(m) > d {
                        b = m
                    } else {
                        a = m
                    }
                }
                let ph = (c.r - 1.0) * PI / 2.0;
                let l = c.fosmc_lambda * w.powf(c.r - 1.0);
                let mag = ((1.0 + l * ph.cos()).powi(2) + (l * ph.sin()).powi(2)).sqrt();
                a / mag / 2f64.sqrt()
            }
            Algorithm::Pid => 18.0 * w * ts / (c.ki * p.a1 / -p.a0),
        }
    }

    #[test]
    fn closed_loop_tracking_on_ideal_plant() {
        println!("closed loop on the ideal plant (exact ZOH, controller's own model), Ts = 1e-4 s,");
        println!("x_d = 18 sin(2 pi f t - pi/2) + 18 µm, metrics after the first period:");
        println!(
            "{:<6} {:>5} {:>10} {:>10} {:>8} {:>10} {:>8} {:>9} {:>7}",
            "alg", "f/Hz", "RMS/µm", "MAX/µm", "MAX/%", "MA/µm", "bound", "evals/st", "rail%"
        );
        for alg in [Algorithm::Pid, Algorithm::Smc, Algorithm::Fosmc, Algorithm::Afosmc] {
            for f in [1.0, 50.0, 100.0] {
                let periods = if f < 2.0 { 1.0 } else { 10.0 };
                let r = closed_loop(&cfg(alg), f, TS, periods);
                let b = bound(&cfg(alg), f, TS);
                println!(
                    "{:<6} {:>5} {:>10.4} {:>10.4} {:>8.3} {:>10.4} {:>8.3} {:>9.2} {:>7.2}",
                    format!("{alg:?}"),
                    f,
                    r.rms,
                    r.max_abs,
                    100.0 * r.max_abs / 36.0,
                    r.ma,
                    b,
                    r.evals_per_step,
                    100.0 * r.rail_fraction
                );
                assert!(r.rms.is_finite() && r.rms < b, "{alg:?} at {f} Hz: RMS {} >= {b}", r.rms);
                assert!(r.u_min_seen >= 0.0 && r.u_max_seen <= 10.0);
                // the reference's troughs (0 µm) need u = 0 V: touching that rail there is expected
                assert!(r.rail_fraction < 0.2, "{alg:?} at {f} Hz rides a rail: {}", r.rail_fraction);
                // the observer is the plant's hysteresis, driven by the same u
                assert_eq!(r.observer_mismatch, 0.0);
            }
        }
    }

    #[test]
    fn reaching_law_is_eq_21() {
        let c = Controller::new(ControllerConfig::default(), TS).unwrap();
        let cf = c.config();
        for s in [-40.0, -1.3, -0.1, -0.05, -0.01, -0.004, 0.0, 1e-5, 0.01, 0.0100001, 0.07, 0.1, 0.2, 2.0, 35.0] {
            let expect =
                cf.k1 * crate::fal::fal(s, cf.eps1, cf.delta1) + cf.k2 * crate::fal::fal(s, cf.eps2, cf.delta2);
            let got = c.reaching_law(s);
            assert!((got - expect).abs() <= 1e-13 * expect.abs(), "{s}: {got} vs {expect}");
        }
    }

    #[test]
    fn literal_surface_at_table1_lambda_diverges_and_works_with_tiny_lambda() {
        let lit = ControllerConfig { surface: SurfaceForm::Literal, fosmc_lambda: 2000.0, ..Default::default() };
        let bad = closed_loop(&lit, 1.0, TS, 1.0);
        println!(
            "literal surface, lambda = 2000: RMS {:.3} µm, u on a rail in {:.0} % of the samples",
            bad.rms,
            100.0 * bad.rail_fraction
        );
        // the clamp keeps it bounded, but it bangs between the rails
        assert!(bad.rms > 1.0, "{}", bad.rms);
        assert!(bad.rail_fraction > 0.5, "{}", bad.rail_fraction);
        let ok = closed_loop(&ControllerConfig { fosmc_lambda: 0.005, ..lit }, 1.0, TS, 1.0);
        println!("literal surface, lambda = 0.005: RMS {:.4} µm", ok.rms);
        assert!(ok.rms < 0.05, "{}", ok.rms);
        assert!(ok.rail_fraction < 0.01);
    }

    #[test]
    fn pid_forms() {
        // the continuous form with equivalent gains is the per-sample form
        let ps = cfg(Algorithm::Pid);
        let a = closed_loop(&ps, 50.0, TS, 2.0);
        let b = closed_loop(&ps.pid_continuous_equivalent(TS), 50.0, TS, 2.0);
        assert!((a.rms - b.rms).abs() < 1e-6 * a.rms, "{} {}", a.rms, b.rms);
        // Table 1's gains read as continuous ones: kd/Ts = 15 V/µm, ki tiny
        let c = closed_loop(&ControllerConfig { pid_form: PidForm::Continuous, ..ps }, 1.0, TS, 1.0);
        println!(
            "PID continuous form with Table 1 gains at 1 Hz: RMS {:.3} µm, u on a rail in {:.0} % of the samples",
            c.rms,
            100.0 * c.rail_fraction
        );
        assert!(c.rms > 10.0 * a.rms && c.rail_fraction > 0.5);
    }

    #[test]
    fn clamp_is_respected_and_anti_windup_recovers() {
        for alg in [Algorithm::Pid, Algorithm::Smc, Algorithm::Fosmc] {
            let c = ControllerConfig { u_min: 1.0, u_max: 6.0, ..cfg(alg) };
            let p = c.model;
            let mut ctrl = Controller::new(c, TS).unwrap();
            let lin = LinearStep::new(p.a0, TS);
            let mut plant = DuhemState::default();
            let mut tail_abs = 0.0;
            // 0.3 s far above reach (u = 6 V gives about 20 µm), then a reachable 10 µm
            for k in 0..8000 {
                let x_ref = if k < 3000 { 50.0 } else { 10.0 };
                let out = ctrl.step(&ControllerInputs { x_ref, dx_ref: 0.0, x_meas: plant.x });
                assert!((1.0..=6.0).contains(&out.u), "{alg:?}: {}", out.u);
                if k == 2999 {
                    assert_eq!(out.u, 6.0, "{alg:?} should saturate");
                }
                plant.step(&p, &lin, out.u, 0.0);
                if k >= 7000 {
                    tail_abs += (10.0 - plant.x).abs() / 1000.0;
                }
            }
            // recovered within 0.4 s after leaving saturation (SMC's chattering is about 0.1 µm)
            assert!(tail_abs < 0.12, "{alg:?}: mean |e| = {tail_abs}");
        }
    }

    #[test]
    fn non_finite_inputs_hold_the_output() {
        for alg in [Algorithm::Pid, Algorithm::Smc, Algorithm::Fosmc] {
            let mut c = Controller::new(cfg(alg), TS).unwrap();
            let good = ControllerInputs { x_ref: 5.0, dx_ref: 10.0, x_meas: 4.0 };
            let o1 = c.step(&good);
            let snapshot = c.clone();
            for bad in [
                ControllerInputs { x_ref: f64::NAN, ..good },
                ControllerInputs { dx_ref: f64::INFINITY, ..good },
                ControllerInputs { x_meas: f64::NEG_INFINITY, ..good },
                ControllerInputs { x_meas: 2.0 * INPUT_LIMIT, ..good },
            ] {
                let o = c.step(&bad);
                assert_eq!(o, o1, "{alg:?}: held outputs");
            }
            assert_eq!(c.rejected_inputs(), 4);
            // state untouched: continues like the snapshot
            let mut s = snapshot;
            assert_eq!(c.step(&good), s.step(&good));
            // extreme but accepted inputs still give finite outputs
            let o = c.step(&ControllerInputs { x_ref: INPUT_LIMIT, dx_ref: -INPUT_LIMIT, x_meas: -INPUT_LIMIT });
            for v in [o.u, o.e, o.sigma, o.h_hat, o.u1, o.u2] {
                assert!(v.is_finite(), "{alg:?}: {o:?}");
            }
        }
        // before any step: the initial held output
        let c = Controller::new(ControllerConfig { u_init: -3.0, ..Default::default() }, TS).unwrap();
        assert_eq!(c.last_outputs().u, 0.0);
    }

    fn drive(c: &mut Controller, k0: usize, n: usize) -> Vec<ControllerOutputs> {
        (k0..k0 + n)
            .map(|k| {
                let t = k as f64 * 1e-4;
                c.step(&ControllerInputs {
                    x_ref: 18.0 - 18.0 * (2.0 * PI * 50.0 * t).cos(),
                    dx_ref: 18.0 * 2.0 * PI * 50.0 * (2.0 * PI * 50.0 * t).sin(),
                    x_meas: 17.0 - 17.5 * (2.0 * PI * 50.0 * t - 0.1).cos(),
                })
            })
            .collect()
    }

    #[test]
    fn serde_and_clone_restore_bit_identically_and_reset_is_fresh() {
        for alg in [Algorithm::Pid, Algorithm::Smc, Algorithm::Fosmc, Algorithm::Afosmc] {
            for surface in [SurfaceForm::Literal, SurfaceForm::FractionalPi] {
                let cfg = ControllerConfig { algorithm: alg, surface, fosmc_lambda: 0.005, ..Default::default() };
                let mut c = Controller::new(cfg.clone(), TS).unwrap();
                let fresh = c.clone();
                drive(&mut c, 0, 300);
                if alg == Algorithm::Afosmc {
                    // mid-adaptation: the estimate is moving, not on a bound
                    let p = c.config().adaptive;
                    assert!(c.phi_hat() > p.phi_min && c.phi_hat() < p.phi_max, "{}", c.phi_hat());
                    let before = c.phi_hat();
                    let mut probe = c.clone();
                    drive(&mut probe, 300, 1);
                    assert_ne!(probe.phi_hat(), before, "phi_hat is not adapting");
                }
                let json = serde_json::to_string(&c).unwrap();
                let mut back: Controller = serde_json::from_str(&json).unwrap();
                assert_eq!(back, c);
                let mut cl = c.clone();
                let mut a = vec![];
                let mut b = vec![];
                let mut d = vec![];
                for k in 300..600 {
                    a.push((drive(&mut c, k, 1)[0], c.phi_hat()));
                    b.push((drive(&mut back, k, 1)[0], back.phi_hat()));
                    d.push((drive(&mut cl, k, 1)[0], cl.phi_hat()));
                }
                for ((x, y), z) in a.iter().zip(&b).zip(&d) {
                    for (p, q, r) in [
                        (x.0.u, y.0.u, z.0.u),
                        (x.0.sigma, y.0.sigma, z.0.sigma),
                        (x.0.h_hat, y.0.h_hat, z.0.h_hat),
                        (x.0.u2, y.0.u2, z.0.u2),
                        (x.1, y.1, z.1),
                    ] {
                        assert_eq!(p.to_bits(), q.to_bits());
                        assert_eq!(p.to_bits(), r.to_bits());
                    }
                }
                c.reset();
                assert_eq!(c, fresh);
                // the config round-trips too
                let cj: ControllerConfig = serde_json::from_str(&serde_json::to_string(&cfg).unwrap()).unwrap();
                assert_eq!(cj, cfg);
            }
        }
    }

    #[test]
    fn sample_time_change_keeps_tracking() {
        let mut c = Controller::new(ControllerConfig::default(), 1e-4).unwrap();
        let p = c.config().model;
        let mut plant = DuhemState::default();
        let mut t = 0.0;
        let mut worst_after: f64 = 0.0;
        for (ts, n) in [(1e-4, 10_000), (2.5e-4, 4_000), (1.0000000000000002e-4, 10_000)] {
            c.set_sample_time(ts).unwrap();
            let lin = LinearStep::new(p.a0, ts);
            for _ in 0..n {
                let x_ref = 18.0 - 18.0 * (2.0 * PI * t).cos();
                let dx_ref = 18.0 * 2.0 * PI * (2.0 * PI * t).sin();
                let out = c.step(&ControllerInputs { x_ref, dx_ref, x_meas: plant.x });
                plant.step(&p, &lin, out.u, 0.0);
                t += ts;
                if t > 1.0 {
                    worst_after = worst_after.max((18.0 - 18.0 * (2.0 * PI * t).cos() - plant.x).abs());
                }
            }
        }
        assert!((c.sample_time() - 1e-4).abs() < 1e-15);
        assert!(worst_after < 0.1, "{worst_after}");
        assert!(c.set_sample_time(0.0).is_err());
        assert!(c.set_sample_time(f64::NAN).is_err());
        // the Oustaloup band must stay below Nyquist
        let err = c.set_sample_time(0.1).unwrap_err();
        assert!(err.contains("Nyquist"), "{err}");
        assert!((c.sample_time() - 1e-4).abs() < 1e-15);
    }

    // ---- AFOSMC (crate::adaptive) ----

    /// A rest state of the nominal stage: u0 = 5 V held, h0 = f(u0), x0 = (a1 u0 + a2 h0)/(-a0).
    /// With x_ref = x0, dx_ref = 0 and the observer started there, e = sigma = 0 and every controller
    /// holds u0: the disturbance tests start from equilibrium, with no approach transient.
    fn rest() -> (f64, f64, f64) {
        let p = DuhemParams::nominal();
        let (u0, h0) = (5.0, p.f(5.0));
        ((p.a1 * u0 + p.a2 * h0) / -p.a0, u0, h0)
    }

    struct Trace {
        e: Vec<f64>,
        sigma: Vec<f64>,
        u: Vec<f64>,
        u1: Vec<f64>,
        phi_hat: Vec<f64>,
        x_meas: Vec<f64>,
    }

    /// Closed loop on `crate::plant::Plant`: reference `r(t)` = (x_d, dx_d), disturbance `phi(t)`
    /// (µm/s, eq. 7), `delay` samples of computation delay, n samples at TS.
    fn plant_loop(
        cfg: &ControllerConfig,
        plant: crate::plant::PlantConfig,
        r: impl Fn(f64) -> (f64, f64),
        phi: impl Fn(f64) -> f64,
        delay: usize,
        n: usize,
    ) -> Trace {
        let mut p = crate::plant::Plant::new(plant).unwrap();
        let mut c = Controller::new(cfg.clone(), TS).unwrap();
        let mut queue = std::collections::VecDeque::from(vec![p.duhem_state().u; delay]);
        let mut x = p.outputs().x;
        let mut tr = Trace { e: vec![], sigma: vec![], u: vec![], u1: vec![], phi_hat: vec![], x_meas: vec![] };
        for k in 0..n {
            let t = k as f64 * TS;
            let (x_ref, dx_ref) = r(t);
            let o = c.step(&ControllerInputs { x_ref, dx_ref, x_meas: x });
            queue.push_back(o.u);
            let u = queue.pop_front().unwrap();
            tr.e.push(o.e);
            tr.sigma.push(o.sigma);
            tr.u.push(o.u);
            tr.u1.push(o.u1);
            tr.phi_hat.push(c.phi_hat());
            tr.x_meas.push(x);
            x = p.step(u, phi(t), TS).x;
        }
        tr
    }

    fn rms(v: &[f64]) -> f64 {
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    }

    fn at_rest(cfg: ControllerConfig) -> (ControllerConfig, crate::plant::PlantConfig, f64) {
        let (x0, u0, h0) = rest();
        let pc = crate::plant::PlantConfig { initial: crate::plant::InitialState { x0, h0, u0 }, ..Default::default() };
        (ControllerConfig { u_init: u0, h_init: h0, ..cfg }, pc, x0)
    }

    #[test]
    fn afosmc_with_zero_gain_is_fosmc_bit_for_bit() {
        // gamma = 0 and phi_hat0 = phi_min = 0: phi_hat stays 0 and nothing is added, on every path
        // (both surfaces, the clamp and its anti-windup, a sample-time change, noise, a disturbance).
        let frozen = AdaptiveParams { gamma: 0.0, phi_min: 0.0, phi_hat0: 0.0, ..AdaptiveParams::default() };
        for base in [
            ControllerConfig::default(),
            ControllerConfig { surface: SurfaceForm::Literal, fosmc_lambda: 0.005, ..Default::default() },
            ControllerConfig { u_min: 1.0, u_max: 6.0, ..Default::default() },
        ] {
            let fos = ControllerConfig { algorithm: Algorithm::Fosmc, ..base.clone() };
            let afo = ControllerConfig { algorithm: Algorithm::Afosmc, adaptive: frozen, ..base };
            let mut plant = crate::plant::PlantConfig::default();
            plant.noise.rms_nm = 4.0;
            let r = |t: f64| {
                (18.0 - 18.0 * (2.0 * PI * 50.0 * t).cos(), 18.0 * 2.0 * PI * 50.0 * (2.0 * PI * 50.0 * t).sin())
            };
            let phi = |t: f64| if t > 0.1 { 800.0 } else { 0.0 };
            let a = plant_loop(&fos, plant.clone(), r, phi, 0, 3000);
            let b = plant_loop(&afo, plant, r, phi, 0, 3000);
            for (x, y) in [(&a.u, &b.u), (&a.sigma, &b.sigma), (&a.e, &b.e), (&a.u1, &b.u1)] {
                assert!(
                    x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()),
                    "AFOSMC with gamma = 0 differs from FOSMC"
                );
            }
            assert!(b.phi_hat.iter().all(|&p| p == 0.0));
        }
        // and a sample-time change on the controller alone
        let mut f = Controller::new(ControllerConfig::default(), TS).unwrap();
        let mut g = Controller::new(
            ControllerConfig { algorithm: Algorithm::Afosmc, adaptive: frozen, ..Default::default() },
            TS,
        )
        .unwrap();
        for (k0, ts) in [(0, TS), (300, 2.5e-4), (600, TS)] {
            f.set_sample_time(ts).unwrap();
            g.set_sample_time(ts).unwrap();
            for (x, y) in drive(&mut f, k0, 300).iter().zip(&drive(&mut g, k0, 300)) {
                assert_eq!(x.u.to_bits(), y.u.to_bits());
                assert_eq!(x.u2.to_bits(), y.u2.to_bits());
            }
        }
    }

    /// The reaching law u2 of eq. 21 at the defaults, as a function of |sigma|.
    fn u2_of(c: &ControllerConfig) -> impl Fn(f64) -> f64 {
        let (k1, k2, e1, e2, d1, d2) = (c.k1, c.k2, c.eps1, c.eps2, c.delta1, c.delta2);
        move |s: f64| k1 * crate::fal::fal(s, e1, d1) + k2 * crate::fal::fal(s, e2, d2)
    }

    /// |sigma| where FOSMC alone holds a constant disturbance: u2(sigma) = phi (eq. 36).
    fn fosmc_equilibrium(c: &ControllerConfig, phi: f64) -> f64 {
        let u2 = u2_of(c);
        let (mut a, mut b) = (0.0, 100.0);
        for _ in 0..200 {
            let m = 0.5 * (a + b);
            if u2(m) > phi {
                b = m
            } else {
                a = m
            }
        }
        a
    }

    #[test]
    fn afosmc_rejects_a_disturbance_step_better_than_fosmc() {
        // The ideal plant (the controller's own model, exact ZOH) at rest, then phi steps to 500 µm/s
        // at t_s = 0.2 s: FOSMC's reaching law holds it only at u2(sigma) = 500 µm/s, |sigma| = 0.80 µm.
        const PHI: f64 = 500.0;
        let (fos, plant, x0) = at_rest(ControllerConfig::default());
        let afo = ControllerConfig { algorithm: Algorithm::Afosmc, ..fos.clone() };
        let ks = 2000;
        let n = ks + 10_000;
        let r = |_t: f64| (x0, 0.0);
        let phi = |t: f64| if t >= ks as f64 * TS - 1e-12 { PHI } else { 0.0 };
        let f = plant_loop(&fos, plant.clone(), r, phi, 0, n);
        let a = plant_loop(&afo, plant, r, phi, 0, n);
        assert!(a.phi_hat[..=ks].iter().all(|&p| p == 0.0), "no adaptation before the step");

        // The equilibria, from the laws (crate::adaptive item 4): FOSMC at u2(sigma_F) = PHI; AFOSMC at
        // u2(sigma_A) + phi_hat* = PHI with |sigma_A| = layer(phi_hat*).
        let gain = AdaptiveGain::new(&afo.adaptive, TS);
        let sigma_f = fosmc_equilibrium(&fos, PHI);
        let (phi_star, sigma_a) = gain.equilibrium(PHI, u2_of(&afo));
        assert!(phi_star > gain.kink() && phi_star < afo.adaptive.phi_max);

        // On the surface e is the same linear filter of sigma for both (e + lambda D^(r-1) e = sigma), so
        // once both sigmas sit at their equilibria the errors are in the ratio sigma_A/sigma_F. What is
        // left of the transients (phi_hat settles in t_A = 8/K ~ 16 ms, the double pole at K/2 of the
        // gamma = K^2/4 design; FOSMC reaches in t_F = 4/K) fades in the fractional memory like
        // (1 - r) t_tr / tau (a power-law step response t^-(1-r) has g/S = (1 - r)/t): from tau0 = 0.2 s
        // after the step the ratio is within (1 - r)(t_A + t_F)/tau0 of sigma_A/sigma_F.
        let k_lin = fos.k1 * fos.delta1.powf(fos.eps1 - 1.0) + fos.k2 * fos.delta2.powf(fos.eps2 - 1.0);
        let tau0 = 0.2;
        let tol = (1.0 - fos.r) * (8.0 / k_lin + 4.0 / k_lin) / tau0;
        let late = ks + (tau0 / TS) as usize..n;
        let (rf, ra) = (rms(&f.e[late.clone()]), rms(&a.e[late.clone()]));
        let ratio = ra / rf;
        let predicted = sigma_a / sigma_f;
        let (wf, wa) = (rms(&f.e[ks..]), rms(&a.e[ks..]));
        println!(
            "phi step {PHI} µm/s: RMS e over the 1 s after the step FOSMC {wf:.4} µm, AFOSMC {wa:.4} µm; \
             from {tau0} s after it {rf:.4} / {ra:.4} (ratio {ratio:.4}, predicted sigma_A/sigma_F = \
             {sigma_a:.4}/{sigma_f:.4} = {predicted:.4} +- {:.1} %)",
            100.0 * tol
        );
        assert!(wa < wf, "AFOSMC {wa} not below FOSMC {wf} over the window after the step");
        assert!((ratio / predicted - 1.0).abs() <= tol, "error ratio {ratio}, predicted {predicted} +- {tol}");
        // both sigmas at the predicted equilibria (phi > 0 pushes x up: e, sigma < 0)
        let sig = |t: &Trace| t.sigma[n - 1];
        assert!((sig(&f) + sigma_f).abs() <= 0.01 * sigma_f, "FOSMC sigma {} vs -{sigma_f}", sig(&f));
        assert!((sig(&a) + sigma_a).abs() <= 0.01 * sigma_a, "AFOSMC sigma {} vs -{sigma_a}", sig(&a));

        // phi_hat settles at phi_hat* = PHI - u2(sigma_A): the part of the bound the two-power law leaves
        // at the layer's edge. The equilibrium neglects the control law's lambda D^r e term (and dx/dt,
        // which decays with e); with |e| <= |sigma_A| on the surface that term is at most
        // lambda |G_r(0)| sigma_A, G_r(0) the DC gain of the D^r filter: the band.
        let dr = Oustaloup::new(fos.r, fos.w_low, fos.w_high, fos.oustaloup_n, fos.gain_convention)
            .unwrap()
            .discretize(TS)
            .unwrap();
        let g0 = dr.freq_response(0.0).0.abs();
        let band = fos.fosmc_lambda * g0 * sigma_a;
        let end = a.phi_hat[n - 1];
        // settling: the last sample outside +-5 % of phi_hat*
        let settle = a.phi_hat.iter().rposition(|p| (p - phi_star).abs() > 0.05 * phi_star).unwrap() - ks;
        println!(
            "phi_hat: {end:.3} µm/s at the end, predicted {phi_star:.3} +- {band:.3} ({:.1} % of |phi|), within 5 % \
             from {:.1} ms after the step",
            100.0 * phi_star / PHI,
            settle as f64 * TS * 1e3
        );
        assert!((end - phi_star).abs() <= band, "phi_hat {end} vs {phi_star} +- {band}");
        assert!(phi_star < PHI && phi_star > 0.5 * PHI);
    }

    #[test]
    fn afosmc_noise_alone_keeps_phi_hat_at_its_floor() {
        // 60 s of 4 nm RMS sensor noise (seeded), no disturbance, the stage at rest.
        let (cfg, mut plant, x0) = at_rest(ControllerConfig { algorithm: Algorithm::Afosmc, ..Default::default() });
        plant.noise = crate::plant::NoiseConfig { rms_nm: 4.0, seed: 11 };
        let n = 600_000;
        let tr = plant_loop(&cfg, plant, |_| (x0, 0.0), |_| 0.0, 0, n);
        // The noise on the measured sigma: s_n = 4 nm x ||1 + lambda D^(r-1)||_2 (the discrete filter's H2
        // norm: the sum of its squared impulse response; its slowest pole is at about w_L = 1 rad/s, so
        // 40 s of response hold all but e^-80 of it).
        let mut surf = Oustaloup::new(cfg.r - 1.0, cfg.w_low, cfg.w_high, cfg.oustaloup_n, cfg.gain_convention)
            .unwrap()
            .discretize(TS)
            .unwrap();
        let h2 = (0..400_000)
            .map(|k| {
                let x = if k == 0 { 1.0 } else { 0.0 };
                let y = x + cfg.fosmc_lambda * surf.step(x);
                y * y
            })
            .sum::<f64>()
            .sqrt();
        let s_n = 4e-3 * h2;
        let p = cfg.adaptive;
        // The law's premise: the mean drive at phi_min is negative, E|sigma_m| = sqrt(2/pi) s_n < delta_a.
        assert!((2.0 / PI).sqrt() * s_n < p.delta_a, "delta_a {} below the noise's mean |sigma| ({s_n})", p.delta_a);
        // Then the projection holds phi_hat at phi_min, and a sample with |sigma_m| > delta_a lifts it by
        // gamma Ts (|sigma_m| - delta_a) for that sample only. Over N = 6e5 samples |sigma_m| < S = 6 s_n
        // except with probability N P(|Z| > 6) = 1.2e-3 (two neighbours above 4.5 s_n, whose lifts could
        // add up to as much: N P(|Z| > 4.5)^2 < 1e-4), so phi_hat <= phi_min + gamma Ts (6 s_n - delta_a).
        let margin = p.gamma * TS * (6.0 * s_n - p.delta_a);
        let max = tr.phi_hat.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let lifted = tr.phi_hat.iter().filter(|&&v| v > p.phi_min).count();
        println!(
            "noise alone, 60 s: s_n = {:.3} nm (measured sigma RMS {:.3} nm), phi_hat <= {max:.4} µm/s \
             (margin {margin:.4}), above phi_min in {lifted} of {n} samples",
            s_n * 1e3,
            rms(&tr.sigma) * 1e3
        );
        assert!(tr.phi_hat.iter().all(|&v| v >= p.phi_min));
        assert!(max <= p.phi_min + margin, "phi_hat reached {max}, margin {margin}");
        // the noise did reach the law (the test is not vacuous)
        assert!(lifted > 0);
    }

    #[test]
    fn afosmc_adds_no_chattering_on_the_suite_stage() {
        // The paper suite's stage at its worst, without noise and converters (so that u's total
        // variation measures the loop alone): one sample of computation delay, plant a1 -10 %, a2 +10 %,
        // alpha +10 %, the 1.5 kHz flexure (zeta 0.3) loaded with 500 g (f_n = 1.06 kHz); the paper's
        // 1 Hz sine and a 500 µm/s phi step at 1 s.
        let mut plant = crate::plant::PlantConfig::default();
        plant.flexure.enabled = true;
        plant.flexure.m_load_kg = 0.5;
        plant.duhem.a1 *= 0.9;
        plant.duhem.a2 *= 1.1;
        plant.duhem.alpha *= 1.1;
        let r = |t: f64| {
            let w = 2.0 * PI;
            (18.0 * (w * t - PI / 2.0).sin() + 18.0, 18.0 * w * (w * t - PI / 2.0).cos())
        };
        let phi = |t: f64| if t >= 1.0 { 500.0 } else { 0.0 };
        let fos = ControllerConfig::default();
        let afo = ControllerConfig { algorithm: Algorithm::Afosmc, ..Default::default() };
        let n = 20_000;
        let f = plant_loop(&fos, plant.clone(), r, phi, 1, n);
        let a = plant_loop(&afo, plant, r, phi, 1, n);
        let w = 10_000..n;
        let tv = |u: &[f64]| u.windows(2).map(|p| (p[1] - p[0]).abs()).sum::<f64>();
        let (tf, ta) = (tv(&f.u[w.clone()]), tv(&a.u[w.clone()]));
        let (ef, ea) = (rms(&f.e[w.clone()]), rms(&a.e[w.clone()]));
        println!(
            "suite stage, 500 g, 1 Hz, phi step 500 µm/s at 1 s, window 1-2 s: total variation of u FOSMC {tf:.2} V, \
             AFOSMC {ta:.2} V; RMS e {ef:.4} / {ea:.4} µm; phi_hat at the end {:.1} µm/s",
            a.phi_hat[n - 1]
        );
        // A smooth u that tracks the same reference on the same plant has the same total variation, up
        // to the adaptive correction's own (about 1 % here). Chattering of amplitude A (V) at f_c adds
        // 4 A f_c per second; allowing 25 % of the smooth 18 V/s means A f_c <= 1.1 V/s, e.g. at most
        // 1 mV at the 1.06 kHz flexure mode: a1 A/(2 pi f_c) = 0.9 nm of displacement ripple, below a
        // strain gauge's 4 nm noise. (kappa = 1/4 gives 1.6x FOSMC's variation here: it fails.)
        assert!(ta <= 1.25 * tf, "AFOSMC's u varies {ta} V against FOSMC's {tf} V: chattering");
        assert!(ea < ef, "AFOSMC {ea} µm not better than FOSMC {ef} µm after the step");
    }

    #[test]
    fn validate_names_the_bad_parameter() {
        assert_eq!(ControllerConfig::default().validate(), Ok(()));
        let d = ControllerConfig::default;
        let cases: Vec<(ControllerConfig, &str)> = vec![
            (ControllerConfig { kp: f64::NAN, ..d() }, "kp"),
            (ControllerConfig { u_min: 10.0, ..d() }, "u_min"),
            (ControllerConfig { eps1: 1.0, ..d() }, "eps1"),
            (ControllerConfig { eps2: 1.0, ..d() }, "eps2"),
            (ControllerConfig { eps2: 0.0, ..d() }, "eps2"),
            (ControllerConfig { delta1: 0.0, ..d() }, "delta1"),
            (ControllerConfig { delta2: -1.0, ..d() }, "delta2"),
            (ControllerConfig { r: 1.0, ..d() }, "r ="),
            (ControllerConfig { r: -0.1, ..d() }, "r ="),
            (ControllerConfig { r: 0.0, surface: SurfaceForm::Literal, ..d() }, "r = 0"),
            (ControllerConfig { smc_boundary: -1.0, ..d() }, "smc_boundary"),
            (ControllerConfig { k_lin: f64::NAN, ..d() }, "k_lin"),
            (ControllerConfig { k1: -1.0, ..d() }, "k1"),
            (ControllerConfig { smc_eta: -0.1, ..d() }, "smc_eta"),
            (ControllerConfig { w_high: 1.0, ..d() }, "w_high"),
            (ControllerConfig { oustaloup_n: 99, ..d() }, "oustaloup_n"),
            (ControllerConfig { h_init: f64::INFINITY, ..d() }, "h_init"),
            (ControllerConfig { model: DuhemParams { a1: 0.0, ..DuhemParams::nominal() }, ..d() }, "a1"),
        ];
        for (c, name) in cases {
            let e = c.validate().unwrap_err();
            assert!(e.contains(name), "{name}: {e}");
            assert!(Controller::new(c, TS).is_err());
        }
        assert!(Controller::new(d(), 0.0).unwrap_err().contains("sample time"));
        assert!(Controller::new(d(), -1e-4).is_err());
        assert_eq!(Algorithm::try_from(3), Ok(Algorithm::Fosmc));
        assert_eq!(PidForm::try_from(2), Ok(PidForm::Continuous));
        assert_eq!(SurfaceForm::try_from(1), Ok(SurfaceForm::Literal));
        let e = Algorithm::try_from(0).unwrap_err();
        assert!(e.contains("1 (Pid)"), "{e}");
    }

    /// Inputs that keep every variant's output inside the 0-10 V range: a 5 Hz sine between 5
    /// and 41 µm, measured with an error of 0.05 sin(2 pi 25 t) µm (sigma changes sign).
    fn variant_inputs(k: usize) -> ControllerInputs {
        let t = k as f64 * TS;
        let w = 2.0 * PI * 5.0;
        let x_ref = 23.0 - 18.0 * (w * t).cos();
        ControllerInputs { x_ref, dx_ref: 18.0 * w * (w * t).sin(), x_meas: x_ref - 0.05 * (5.0 * w * t).sin() }
    }

    #[test]
    fn integer_surface_at_r_zero_is_e_plus_lambda_int_e_without_filters() {
        for alg in [Algorithm::Fosmc, Algorithm::Afosmc] {
            let cfg = ControllerConfig { algorithm: alg, r: 0.0, fosmc_lambda: 300.0, ..Default::default() };
            let mut c = Controller::new(cfg.clone(), TS).unwrap();
            assert!(c.surf.is_none() && c.term.is_none(), "no Oustaloup filter at r = 0");
            let m = cfg.model;
            let mut integ = 0.0;
            for k in 0..400 {
                let inp = variant_inputs(k);
                let o = c.step(&inp);
                assert!(o.u > cfg.u_min && o.u < cfg.u_max, "unclamped at {k}: {}", o.u);
                let e = inp.x_ref - inp.x_meas;
                integ += TS * e;
                assert_eq!(o.sigma, e + 300.0 * integ, "{alg:?} sample {k}");
                // u1 = dx_d - a0 x + lambda e - a2 h_hat
                let u1 = inp.dx_ref - m.a0 * inp.x_meas + 300.0 * e - m.a2 * o.h_hat;
                assert!((o.u1 - u1).abs() <= 1e-9 * u1.abs().max(1.0), "{alg:?} sample {k}: {} vs {u1}", o.u1);
            }
        }
        // Near r = 0 the fractional surface approaches the integer one (D^(r-1) -> the integral
        // within the Oustaloup band): the two sigma traces agree to a few per cent.
        let run = |r: f64| {
            let mut c = Controller::new(ControllerConfig { r, ..Default::default() }, TS).unwrap();
            (0..400).map(|k| c.step(&variant_inputs(k)).sigma).collect::<Vec<_>>()
        };
        let (a, b) = (run(0.0), run(0.02));
        let rel = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
            / a.iter().fold(0.0, |m, x| x.abs().max(m));
        assert!(rel < 0.1, "r = 0.02 vs r = 0: {rel}");
    }

    #[test]
    fn linear_reaching_law_is_k_lin_sigma() {
        let cfg = ControllerConfig { reaching_law: ReachingLaw::Linear, k_lin: 2500.0, ..Default::default() };
        let mut c = Controller::new(cfg, TS).unwrap();
        let mut d = Controller::new(ControllerConfig::default(), TS).unwrap();
        for k in 0..400 {
            let (o, od) = (c.step(&variant_inputs(k)), d.step(&variant_inputs(k)));
            assert_eq!(o.u2, 2500.0 * o.sigma, "sample {k}");
            if k == 10 {
                // the same surface; only the law differs
                assert_eq!(o.sigma, od.sigma);
                assert_ne!(o.u2, od.u2);
            }
        }
        assert_eq!(ReachingLaw::try_from(2), Ok(ReachingLaw::Linear));
        assert!(ReachingLaw::try_from(3).is_err());
    }

    #[test]
    fn smc_boundary_layer_saturates_sigma_and_zero_is_sgn() {
        let base = ControllerConfig { algorithm: Algorithm::Smc, ..Default::default() };
        let phi = 0.5;
        let mut c = Controller::new(ControllerConfig { smc_boundary: phi, ..base.clone() }, TS).unwrap();
        let mut d = Controller::new(base.clone(), TS).unwrap();
        let (mut inside, mut outside) = (0, 0);
        for k in 0..400 {
            let inp = variant_inputs(k);
            let (o, od) = (c.step(&inp), d.step(&inp));
            let a1_eta = base.model.a1 * base.smc_eta;
            let want = a1_eta * (o.sigma / phi).clamp(-1.0, 1.0);
            assert_eq!(o.u2, want, "sample {k}");
            if o.sigma.abs() < phi {
                inside += 1;
            } else {
                outside += 1;
            }
            let sgn = if od.sigma == 0.0 { 0.0 } else { od.sigma.signum() };
            assert_eq!(od.u2, a1_eta * sgn, "sgn at sample {k}");
        }
        assert!(inside > 0 && outside > 0, "both sides of the layer seen: {inside} / {outside}");
    }

    #[test]
    fn pid_feedforward_adds_the_model_inverse_along_the_reference() {
        // (a small ki keeps the output off the clamp, so that anti-windup does not act)
        let cfg = ControllerConfig { algorithm: Algorithm::Pid, pid_feedforward: true, ki: 1e-3, ..Default::default() };
        let mut c = Controller::new(cfg.clone(), TS).unwrap();
        let m = cfg.model;
        let (mut uf, mut hf) = (cfg.u_init, cfg.h_init);
        let (mut sum, mut e_prev) = (0.0, 0.0);
        for k in 0..400 {
            let inp = variant_inputs(k);
            let s = solve_observer_loop(&m, uf, hf, inp.dx_ref - m.a0 * inp.x_ref, cfg.u_min - 1e3, cfg.u_max + 1e3);
            (uf, hf) = (s.u, s.h);
            let o = c.step(&inp);
            // u1 carries u_ff + P + I (eq. 44 per sample), u2 the D part
            let e = inp.x_ref - inp.x_meas;
            sum += e;
            let pi = cfg.kp * e + cfg.ki * sum;
            assert!((o.u1 - (s.u + pi)).abs() < 1e-12, "sample {k}: {} vs {} + {pi}", o.u1, s.u);
            assert_eq!(o.u2, cfg.kd * (e - e_prev));
            e_prev = e;
            assert_eq!(o.u, o.u1 + o.u2, "unclamped at sample {k}");
            // the model inverse solves the internal model along the reference
            let g = m.a1 * s.u + m.a2 * s.h - (inp.dx_ref - m.a0 * inp.x_ref);
            assert!(g.abs() < 1e-6 * m.a1, "sample {k}: residual {g}");
        }
        // The feedforward carries most of the output: on the model itself it tracks alone.
        let mut ff_only = Controller::new(ControllerConfig { kp: 0.0, ki: 0.0, kd: 0.0, ..cfg }, TS).unwrap();
        let u: Vec<f64> = (0..400).map(|k| ff_only.step(&variant_inputs(k)).u).collect();
        assert!(u.iter().any(|&v| v > 1.0), "u_ff drives the stage: {:?}", &u[..4]);
    }
}
