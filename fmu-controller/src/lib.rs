//! StageController: PID, SMC, FOSMC (paper eqs. 19-22, 44, 45) and the adaptive FOSMC (AFOSMC,
//! `piezo_models::adaptive`) as an FMI 2.0 Co-Simulation FMU.
//!
//! Control laws: `piezo_models::control`. This file is the variable table and its mapping onto
//! `ControllerConfig`. One control update per fmi2DoStep, computed from the inputs at the step's start
//! and held over the step; the sample time is the communication step size.
#![forbid(unsafe_code)] // the C ABI is fmi_export's; only its macro's shims are unsafe
#![allow(non_snake_case)] // the library is named after its modelIdentifier, as FMI requires
use fmi_export::{
    units, EnumType, InputClock, Model, ModelError, ModelInfo, ModelResult, Unit, VarType, Variability, Variable,
};
use piezo_models::control::{
    Algorithm, Controller, ControllerConfig, ControllerInputs, ControllerOutputs, PidForm, ReachingLaw, SurfaceForm,
};
use piezo_models::oustaloup::GainConvention;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub mod vr {
    pub const X_REF: u32 = 1;
    pub const DX_REF: u32 = 2;
    pub const X_MEAS: u32 = 3;
    pub const U: u32 = 10;
    pub const E: u32 = 11;
    pub const SIGMA: u32 = 12;
    pub const H_HAT: u32 = 13;
    pub const U1: u32 = 14;
    pub const U2: u32 = 15;
    pub const PHI_HAT: u32 = 16;
    pub const ALGORITHM: u32 = 20;
    pub const U_MIN: u32 = 21;
    pub const U_MAX: u32 = 22;
    pub const KP: u32 = 30;
    pub const KI: u32 = 31;
    pub const KD: u32 = 32;
    pub const PID_FORM: u32 = 33;
    pub const PID_FEEDFORWARD: u32 = 34;
    pub const SMC_LAMBDA: u32 = 40;
    pub const SMC_ETA: u32 = 41;
    pub const SMC_BOUNDARY: u32 = 42;
    pub const LAMBDA: u32 = 50;
    pub const R: u32 = 51;
    pub const EPS1: u32 = 52;
    pub const EPS2: u32 = 53;
    pub const DELTA1: u32 = 54;
    pub const DELTA2: u32 = 55;
    pub const K1: u32 = 56;
    pub const K2: u32 = 57;
    pub const W_L: u32 = 58;
    pub const W_H: u32 = 59;
    pub const N: u32 = 60;
    pub const GAIN_CONVENTION: u32 = 61;
    pub const SURFACE: u32 = 62;
    pub const REACHING_LAW: u32 = 63;
    pub const K_LIN: u32 = 64;
    pub const A0: u32 = 70;
    pub const A1: u32 = 71;
    pub const A2: u32 = 72;
    pub const ALPHA: u32 = 73;
    pub const F0: u32 = 80; // f0..f7 = 80..87
    pub const G0: u32 = 90; // g0..g7 = 90..97
    pub const U_INIT: u32 = 100;
    pub const H_INIT: u32 = 101;
    pub const GAMMA: u32 = 110;
    pub const DELTA_A: u32 = 111;
    pub const LEAK: u32 = 112;
    pub const PHI_MIN: u32 = 113;
    pub const PHI_MAX: u32 = 114;
    pub const PHI_HAT0: u32 = 115;
    pub const KAPPA: u32 = 116;
    /// FMI 3.0 Scheduled Execution's input clock (not in the table: FMI 2.0 has no clocks).
    pub const SAMPLE_CLOCK: u32 = 200;
}

macro_rules! par {
    ($name:literal, $vr:expr, $start:expr, $unit:literal, $d:literal) => {
        Variable::parameter($name, $vr, $start).variability(Variability::Fixed).unit($unit).describe($d)
    };
}
macro_rules! enum_par {
    ($name:literal, $vr:expr, $ty:literal, $start:expr, $d:literal) => {
        Variable::fixed($name, $vr, VarType::Enumeration($ty), $start).describe($d)
    };
}

/// The variable table: the one source of truth for modelDescription.xml. Start values equal
/// `ControllerConfig::default()` (Table 1 where it works; a test checks they agree).
pub const VARIABLES: &[Variable] = &[
    Variable::input("x_ref", vr::X_REF, 0.0).unit("um").describe("Reference position x_d"),
    Variable::input("dx_ref", vr::DX_REF, 0.0).unit("um/s").describe("Reference velocity dx_d/dt"),
    Variable::input("x_meas", vr::X_MEAS, 0.0).unit("um").describe("Measured position x"),
    Variable::output("u", vr::U).unit("V").no_feedthrough().describe("Control voltage at the DAC, clamped to [u_min, u_max], held over the step"),
    Variable::output("e", vr::E).unit("um").no_feedthrough().describe("Tracking error e = x_d - x at the step's start"),
    Variable::output("sigma", vr::SIGMA).unit("um").no_feedthrough().describe("Sliding surface (SMC: e + lambda int e; FOSMC: eq. 8 or its fractional-PI form); 0 for PID"),
    Variable::output("h_hat", vr::H_HAT).unit("V").no_feedthrough().describe("Internal Duhem observer state at the applied u"),
    Variable::output("u1", vr::U1).unit("um/s").no_feedthrough().describe("FOSMC: u1 of eq. 20; SMC: the bracket of eq. 45; PID: P+I part (V)"),
    Variable::output("u2", vr::U2).unit("um/s").no_feedthrough().describe("FOSMC: reaching law u2 of eq. 21; AFOSMC: u2 + phi_hat sat(sigma/delta); SMC: a1 eta sgn(sigma); PID: D part (V)"),
    enum_par!("algorithm", vr::ALGORITHM, "Algorithm", 3.0, "Control law: PID (eq. 44), SMC (eq. 45), FOSMC (eqs. 19-22), AFOSMC (FOSMC + adaptive disturbance bound)"),
    par!("u_min", vr::U_MIN, 0.0, "V", "Lower output limit"),
    par!("u_max", vr::U_MAX, 10.0, "V", "Upper output limit"),
    par!("kp", vr::KP, 0.5030, "V/um", "PID proportional gain (Table 1)"),
    par!("ki", vr::KI, 1.1358, "V/um", "PID integral gain (Table 1; per sample in the PerSample form, 1/s x V/um in Continuous)"),
    par!("kd", vr::KD, 0.0015, "V/um", "PID derivative gain (Table 1; per sample in the PerSample form, s x V/um in Continuous)"),
    enum_par!("pid_form", vr::PID_FORM, "PidForm", 1.0, "Discretisation of eq. 44, which the paper does not state"),
    par!("smc_lambda", vr::SMC_LAMBDA, 2500.0, "1/s", "SMC lambda, sigma = e + lambda int e (Table 1)"),
    par!("smc_eta", vr::SMC_ETA, 0.225, "V", "SMC switching gain eta (Table 1): enters as a1 eta inside a1 u + a2 h_hat(u), so it moves u by a1 eta/(a1 + a2 dh/du), about 0.66 eta on the nominal loop's branches (a1 + a2 f1 = 9250, not a1 = 6140)"),
    par!("lambda", vr::LAMBDA, 10.0, "1", "FOSMC lambda. Default 10 with the fractional-PI surface; Table 1's 2000 diverges with the literal surface"),
    par!("r", vr::R, 0.6, "1", "Fractional order r, 0 <= r < 1 (Table 1: 0.6). r = 0: the integer-order surface sigma = e + lambda int e, term lambda e, no Oustaloup filter (surface = FractionalPi)"),
    par!("eps1", vr::EPS1, 2.1, "1", "Two-power reaching law exponent eps1 > 1 (Table 1)"),
    par!("eps2", vr::EPS2, 0.9, "1", "Two-power reaching law exponent 0 < eps2 < 1 (Table 1)"),
    par!("delta1", vr::DELTA1, 0.1, "um", "Fal boundary layer of the eps1 term (Table 1)"),
    par!("delta2", vr::DELTA2, 0.01, "um", "Fal boundary layer of the eps2 term (Table 1)"),
    par!("k1", vr::K1, 400.0, "um/s", "Reaching law gain k1 (Table 1)"),
    par!("k2", vr::K2, 300.0, "um/s", "Reaching law gain k2 (Table 1)"),
    par!("wL", vr::W_L, 1.0, "rad/s", "Oustaloup lower band edge (eq. 14)"),
    par!("wH", vr::W_H, 1000.0, "rad/s", "Oustaloup upper band edge (eq. 14)"),
    Variable::fixed("N", vr::N, VarType::Integer, 1.0).min(1.0).max(20.0).describe("Oustaloup order: 2N+1 pole-zero pairs (eq. 13)"),
    enum_par!("gain_convention", vr::GAIN_CONVENTION, "OustaloupGain", 2.0, "Constant of eq. 13 (as printed it is right only when wL wH = 1)"),
    enum_par!("surface", vr::SURFACE, "Surface", 2.0, "FOSMC sliding surface (the literal eq. 8 diverges at Table 1's lambda = 2000)"),
    par!("a0", vr::A0, -2000.0, "1/s", "Internal model a0 (eq. 7)"),
    par!("a1", vr::A1, 6140.0, "um/(V.s)", "Internal model a1 (eq. 7; non-zero)"),
    par!("a2", vr::A2, 3380.0, "um/(V.s)", "Internal model a2 (eq. 7)"),
    par!("alpha", vr::ALPHA, 0.30, "1/V", "Internal model alpha (eq. 7)"),
    par!("f0", vr::F0, -1.975, "V", "Internal model f0 (eq. 6)"),
    par!("f1", vr::F0 + 1, 0.92, "1", "f1"),
    par!("f2", vr::F0 + 2, 0.012, "1/V", "f2"),
    par!("f3", vr::F0 + 3, -0.0002, "1/V2", "f3"),
    par!("f4", vr::F0 + 4, 0.0, "1/V3", "f4"),
    par!("f5", vr::F0 + 5, 0.0, "1/V4", "f5"),
    par!("f6", vr::F0 + 6, 0.0, "1/V5", "f6"),
    par!("f7", vr::F0 + 7, 0.0, "1/V6", "f7"),
    par!("g0", vr::G0, 0.28, "1", "Internal model g0 (eq. 6)"),
    par!("g1", vr::G0 + 1, 0.010, "1/V", "g1"),
    par!("g2", vr::G0 + 2, -0.0010, "1/V2", "g2"),
    par!("g3", vr::G0 + 3, 0.0, "1/V3", "g3"),
    par!("g4", vr::G0 + 4, 0.0, "1/V4", "g4"),
    par!("g5", vr::G0 + 5, 0.0, "1/V5", "g5"),
    par!("g6", vr::G0 + 6, 0.0, "1/V6", "g6"),
    par!("g7", vr::G0 + 7, 0.0, "1/V7", "g7"),
    par!("u_init", vr::U_INIT, 0.0, "V", "Observer: input held before the start"),
    par!("h_init", vr::H_INIT, 0.0, "V", "Observer: initial hysteresis state"),
    // AFOSMC (piezo_models::adaptive), appended so that the indices of the variables above stay put
    Variable::output("phi_hat", vr::PHI_HAT).unit("um/s").no_feedthrough().describe("AFOSMC: estimate of the lumped-disturbance bound after the step (the value the next step uses); 0 for the other algorithms"),
    par!("gamma", vr::GAMMA, 6.4e4, "1/s2", "AFOSMC adaptation gain: d phi_hat/dt = gamma (|sigma| - delta). Default K^2/4, K = k1 delta1^(eps1-1) + k2 delta2^(eps2-1) = 507 1/s: critically damped adaptation"),
    par!("delta_a", vr::DELTA_A, 0.02, "um", "AFOSMC dead zone (floor of the layer delta = max(delta_a, phi_hat Ts/kappa)) against noise. Default 3 x 6.6 nm, the 4 nm sensor noise on sigma"),
    par!("leak", vr::LEAK, 0.0, "1/s", "AFOSMC leakage towards phi_min (sigma-modification). Default 0: projection and layer already bound and forget"),
    par!("phi_min", vr::PHI_MIN, 0.0, "um/s", "AFOSMC lower projection bound of phi_hat (>= 0). Default 0: no adaptive term without evidence"),
    par!("phi_max", vr::PHI_MAX, 6000.0, "um/s", "AFOSMC upper projection bound of phi_hat. Default 0.1 a1 u_max rounded: a 10 % error of a1 at full output"),
    par!("phi_hat0", vr::PHI_HAT0, 0.0, "um/s", "AFOSMC initial phi_hat, in [phi_min, phi_max] (default phi_min)"),
    par!("kappa", vr::KAPPA, 0.1, "1", "AFOSMC largest per-sample gain of the adaptive term inside its layer, 0 < kappa <= 1. Default: half the largest value that adds no ringing on the paper suite's stage with 500 g"),
    // Controller variants (the ablation ladder), appended likewise; their defaults change nothing
    enum_par!("reaching_law", vr::REACHING_LAW, "ReachingLaw", 1.0, "FOSMC/AFOSMC reaching law u2: TwoPower (eq. 21) or Linear (u2 = k_lin sigma)"),
    par!("k_lin", vr::K_LIN, 1000.0, "1/s", "Gain of the linear reaching law (reaching_law = Linear)"),
    par!("smc_boundary", vr::SMC_BOUNDARY, 0.0, "um", "SMC boundary layer: sgn(sigma) becomes sat(sigma/smc_boundary); 0 is the paper's sgn"),
    Variable::fixed("pid_feedforward", vr::PID_FEEDFORWARD, VarType::Boolean, 0.0).describe("PID plus the inverse-model feedforward: u = u_ff + PID(e), u_ff solving a1 u + a2 h(u) = dx_ref - a0 x_ref along the reference (u1 then carries u_ff + P + I)"),
];

const ENUMS: &[EnumType] = &[
    EnumType {
        name: "Algorithm",
        items: &[
            (Algorithm::Pid.name(), Algorithm::Pid as i32, "eq. 44"),
            (Algorithm::Smc.name(), Algorithm::Smc as i32, "eq. 45"),
            (Algorithm::Fosmc.name(), Algorithm::Fosmc as i32, "eqs. 19-22"),
            (Algorithm::Afosmc.name(), Algorithm::Afosmc as i32, "eqs. 19-22 + adaptive disturbance bound"),
        ],
    },
    EnumType {
        name: "PidForm",
        items: &[
            ("PerSample", 1, "u = kp e + ki sum e + kd (e - e_prev): Table 1 gains per sample"),
            ("Continuous", 2, "u = kp e + ki Ts sum e + kd (e - e_prev)/Ts"),
        ],
    },
    EnumType {
        name: "OustaloupGain",
        items: &[
            ("Paper", 1, "eq. 13 literally: (sqrt(wL wH)/wH)^r"),
            ("Standard", 2, "matches |jw|^r at the band centre (FOMCON)"),
        ],
    },
    EnumType {
        name: "ReachingLaw",
        items: &[
            ("TwoPower", 1, "u2 = k1 Fal(sigma, eps1, delta1) + k2 Fal(sigma, eps2, delta2) (eq. 21)"),
            ("Linear", 2, "u2 = k_lin sigma"),
        ],
    },
    EnumType {
        name: "Surface",
        items: &[
            ("Literal", 1, "sigma = e + lambda D^r e, term lambda D^(r+1) e (eq. 8, 20)"),
            ("FractionalPi", 2, "sigma = e + lambda D^(r-1) e, term lambda D^r e"),
        ],
    },
];

const DOC: &str = r#"
<h2>Control laws</h2>
<p>Inputs x_ref, dx_ref, x_meas are read at the start of each fmi2DoStep; one control update is computed and
held over the step (the sample time is the communication step size). e = x_d - x.</p>
<ul>
<li><b>FOSMC</b> (eqs. 19-22): u = (u1 + u2)/a1, u1 = dx_d - a0 x - a2 h_hat + lambda D^q e,
u2 = k1 Fal(sigma, eps1, delta1) + k2 Fal(sigma, eps2, delta2). The default surface is the fractional-PI
form sigma = e + lambda D^(r-1) e with term lambda D^r e; the literal form of eq. 8 (sigma = e + lambda D^r e,
term lambda D^(r+1) e) is available as surface = Literal. Fractional operators: Oustaloup filters
(eqs. 13-15, band [wL, wH], 2N+1 sections) discretised at the sample time.</li>
<li><b>AFOSMC</b> (algorithm 4): the FOSMC above plus an adaptive switching term, see below.</li>
<li><b>SMC</b> (eq. 45): a1 u + a2 h_hat(u) = dx_d - a0 x + lambda e + a1 eta sgn(sigma), sigma = e + lambda int e,
solved for u like the others. Because h_hat moves with u, the step eta makes in u is a1 eta / (a1 + a2 dh/du), not
eta: where u keeps its direction dh/du is about f1, so a1 + a2 f1 = 9250 (nominal set) rather than a1 = 6140 sets
the scale and the step is 0.66 eta; just after a reversal dh/du is smaller and the step up to 1.2 eta (nominal set:
0.85-0.93 eta for a switching sgn). eta is kept as it is (results unchanged); read it as a V-scale gain, not a
voltage.</li>
<li><b>PID</b> (eq. 44), per-sample or continuous discretisation, with anti-windup at the clamp.</li>
</ul>
<h3>Variants (for ablation studies; the defaults are the paper's laws, unchanged)</h3>
<ul>
<li><b>r = 0</b> (FOSMC, AFOSMC): the integer-order surface sigma = e + lambda int e (rectangle rule, as SMC's) with
the term lambda e, and no Oustaloup filter. Needs surface = FractionalPi.</li>
<li><b>reaching_law = Linear</b> (FOSMC, AFOSMC): u2 = k_lin sigma instead of the two-power law.</li>
<li><b>smc_boundary</b> &gt; 0 (SMC): sgn(sigma) becomes sat(sigma / smc_boundary), a boundary layer in um.</li>
<li><b>pid_feedforward</b> (PID): u = u_ff + PID(e), where u_ff solves the internal model
a1 u + a2 h(u) = dx_ref - a0 x_ref along the reference, with its own observer state (it does not depend on e).
u1 reports u_ff + P + I.</li>
</ul>
<p>h_hat is an internal Duhem observer (eq. 7) driven by the controller's own clamped output. Because h_hat
depends on the new u, a1 u + a2 h_hat(u) = v is solved for u by safeguarded Newton iterations.</p>
<p>Non-finite inputs are rejected: the previous output is held (outputs are never NaN). The output is clamped
to [u_min, u_max] (default 0-10 V).</p>

<h2>Adaptive FOSMC (algorithm = AFOSMC, 4)</h2>
<p>The paper's FOSMC is only ultimately bounded and its gains k1, k2 were tuned by trial and error because the
bound of the lumped disturbance phi (eq. 7) is unknown (Remark 2, section 6). AFOSMC estimates that bound online.
With Ts the sample time (the communication step):</p>
<pre>
a1 u + a2 h_hat(u) = dx_d - a0 x + lambda D^r e + u2(sigma) + u_a        (eqs. 19-21, plus u_a)
u_a   = phi_hat fal(sigma, 0, delta) = phi_hat sat(sigma/delta)          (Han's fal, eq. 22, exponent 0)
delta = max(delta_a, phi_hat Ts / kappa)
d/dt phi_hat = Proj[phi_min, phi_max]( gamma (|sigma| - delta) - leak (phi_hat - phi_min) )
</pre>
<ul>
<li>The adaptation is the dead-zone law of Plestan et al. (Int. J. Control 2010): phi_hat grows while sigma is
outside the layer and shrinks inside it, so it settles at the smallest gain that holds |sigma| at the layer's
edge. Leakage (sigma-modification) and projection onto [phi_min, phi_max] keep it bounded.</li>
<li>One layer is both the switching term's boundary layer and the adaptation's dead zone (Slotine and Coetsee):
inside it the term is linear and the estimate stops growing.</li>
<li>The layer widens with phi_hat so that the term's slope adds a per-sample loop gain of at most kappa, however
large phi_hat gets. A sampled switching gain phi_hat moves sigma by up to phi_hat Ts per sample (the quasi-sliding
band), and the layer keeps the term linear across it. So the adaptive term does not bring back the chattering the
two-power law removes. How much gain the loop tolerates depends on the stage. With one sample of computation delay
alone, g = 1/4 is critically damped (double root of z^2 - z + 1/4); a structural mode lowers the limit. On the
paper suite's stage (one sample of delay, 10 % model mismatch, 1.5 kHz flexure falling to 1.06 kHz with 500 g,
16-bit converters; 1 Hz sine, no noise) u's total variation equals FOSMC's up to kappa = 0.2 at every payload. At 500 g it is 1.7x FOSMC's at
0.225 and 2.4x at 1/4. The default kappa = 0.1 keeps a 2x margin, like the default lambda.</li>
<li>Sampling: over a sample sigma is held, and the law (a piecewise-linear scalar ODE in phi_hat) is integrated
exactly, then clamped. The result is unconditionally stable. The adaptation is frozen on samples where u is clamped
and e pushes further (no adaptive windup). u2 reports the two-power law plus u_a, so u = (u1 + u2)/a1 when not
clamped.</li>
</ul>
<h3>Lyapunov argument (bounded signals)</h3>
<p>With an exact observer and exact fractional operators, d sigma/dt = -u2(sigma) - u_a - phi(t). Assumptions:
|phi| &lt;= Phi with phi_min &lt;= Phi &lt;= phi_max (phi lumps external disturbance, model errors, observer and
Oustaloup residuals). d phi/dt is bounded: in the sampled loop phi moves by at most Ts sup|d phi/dt| per sample, and
phi_hat can follow a moving bound only as fast as it adapts. u is not clamped (the adaptation is frozen when it is).
The argument is in continuous time (delta = delta_a).</p>
<ol>
<li>Projection: phi_hat stays in [phi_min, phi_max] for any input, so |u_a| &lt;= phi_max.</li>
<li>Never worse than FOSMC: outside the layer d|sigma|/dt &lt;= -|u2(sigma)| + Phi - phi_min. This gives the paper's
region (eqs. 36-39) with Phi - phi_min in place of Phi, whatever the adaptation does, and also under noise.</li>
<li>With sigma_D = sigma - delta sat(sigma/delta) and V = sigma_D^2/2 + (Phi - phi_hat)^2/(2 gamma), outside the
layer dV/dt &lt;= -|sigma_D| u2(delta) + leak (Phi - phi_min)^2/(4 gamma). The projection only removes terms that
would increase V. Inside the layer sigma_D = 0 and phi_hat decreases, so V &lt;= max(V on entry,
(Phi - phi_min)^2/(2 gamma)). With leak = 0, V(t) &lt;= max(V(0), (Phi - phi_min)^2/(2 gamma)): V, sigma and phi_hat
are bounded (a leak adds a term of order leak/gamma). Once sigma has been in the layer with phi_hat &lt;= Phi,
|sigma| &lt;= delta + (Phi - phi_min)/sqrt(gamma) from then on. e is bounded because the surface has a stable
inverse (e = s^(1-r) sigma/(s^(1-r) + lambda)).</li>
<li>Only ultimately bounded: for a constant phi = +-Phi the equilibrium is |sigma*| = delta + leak (phi_hat* -
phi_min)/gamma with phi_hat* = Phi - u2(sigma*). phi_hat estimates the part of the bound the two-power law leaves.
At Phi = 500 um/s with the defaults, |sigma*| is 0.34 um and phi_hat* = 343 um/s, against FOSMC's 0.80 um
(u2(sigma*) = Phi, eq. 36).</li>
<li>The projection alone bounds phi_hat and caps the control a faulty sigma can claim at phi_max. The leakage bounds
it even without projection and forgets at rate leak, at the cost of the bias leak (phi_hat - phi_min)/gamma on
|sigma*|. The (|sigma| - delta) drive already forgets inside the layer, and above phi_hat = kappa delta_a/Ts the
layer's own share acts as a leak of rate gamma Ts/kappa. So the default leak is 0.</li>
<li>Noise and the dead zone: the law sees sigma_m = sigma + nu, with nu the sensor noise through the surface filter
(RMS s_n = noise x ||1 + lambda D^(r-1)||_2 = 6.6 nm for 4 nm). With no disturbance E|sigma_m| = 0.8 s_n &lt;
delta_a, so the mean drive at phi_min is negative and the projection holds phi_hat there. A sample above delta_a
lifts it by gamma Ts (|sigma_m| - delta_a) for that sample only. A noise level above delta_a lifts phi_hat to at most
about kappa E|sigma_m|/Ts, because the layer grows with it.</li>
</ol>
<h3>Defaults (nominal stage, Table 1 gains, Ts = 1e-4 s, 4 nm RMS sensor noise)</h3>
<ul>
<li>gamma = 6.4e4 1/s^2: K^2/4 with K = k1 delta1^(eps1-1) + k2 delta2^(eps2-1) = 507 1/s, the two-power law's slope
in its boundary layers. The linearised (sigma, phi_hat) loop s^2 + K s + gamma is then critically damped, and phi_hat
settles in about 20 ms.</li>
<li>delta_a = 0.02 um: 3 s_n (above). 0.27 % of the samples exceed it, each lifting phi_hat by under 0.13 um/s.</li>
<li>leak = 0 1/s (item 5). phi_min = phi_hat0 = 0: AFOSMC starts as FOSMC (with gamma = 0 it is FOSMC, bit for
bit).</li>
<li>phi_max = 6000 um/s: the lumped disturbance of a 10 % error of a1 at full output, 0.1 x 6140 x 10 = 6140 um/s,
rounded down. u_a then claims at most 1 V.</li>
<li>kappa = 0.1: half of 0.2, the largest value that adds no ringing on the paper suite's stage with 500 g (above).
A stage without a structural mode near 1 kHz may use up to 1/4.</li>
</ul>
<p>phi_hat is part of the FMU state (get/set/serialize FMU state, fmi2Reset restores phi_hat0).</p>
"#;

pub const INFO: ModelInfo = ModelInfo {
    model_name: "StageController",
    model_identifier: "StageController",
    guid: "{3f9d1c27-8a4e-4b6f-a2d5-7e0c9b1f6a38}",
    description: "Tracking controller for a piezo nanopositioning stage: PID, SMC, fractional-order SMC (Xu et al.) or adaptive FOSMC",
    version: env!("CARGO_PKG_VERSION"),
    units: &[
        units::V,
        units::UM,
        units::UM_PER_S,
        units::PER_S,
        units::UM_PER_VS,
        units::PER_V,
        units::RAD_PER_S,
        Unit::new("V/um", 1, 1, -3, -1, 1e6),
        Unit::new("1/V2", -2, -4, 6, 2, 1.0),
        Unit::new("1/V3", -3, -6, 9, 3, 1.0),
        Unit::new("1/V4", -4, -8, 12, 4, 1.0),
        Unit::new("1/V5", -5, -10, 15, 5, 1.0),
        Unit::new("1/V6", -6, -12, 18, 6, 1.0),
        Unit::new("1/V7", -7, -14, 21, 7, 1.0),
        Unit::new("1", 0, 0, 0, 0, 1.0),
        Unit::new("1/s2", 0, 0, -2, 0, 1.0),
    ],
    enumerations: ENUMS,
    log_categories: &[],
    variables: VARIABLES,
    default_experiment: (0.0, 1.0, 1e-4),
    documentation: DOC,
};

#[derive(Clone, Serialize, Deserialize)]
pub struct StageController {
    cfg: ControllerConfig,
    inp: ControllerInputs,
    ctl: Option<Controller>,
    out: ControllerOutputs,
    /// output phi_hat (the controller's estimate after the last step)
    phi_hat: f64,
}

impl StageController {
    fmi_export::real_fields! { s;
        vr::X_REF => s.inp.x_ref, vr::DX_REF => s.inp.dx_ref, vr::X_MEAS => s.inp.x_meas,
        vr::U => s.out.u, vr::E => s.out.e, vr::SIGMA => s.out.sigma, vr::H_HAT => s.out.h_hat,
        vr::U1 => s.out.u1, vr::U2 => s.out.u2, vr::PHI_HAT => s.phi_hat,
        vr::U_MIN => s.cfg.u_min, vr::U_MAX => s.cfg.u_max,
        vr::KP => s.cfg.kp, vr::KI => s.cfg.ki, vr::KD => s.cfg.kd,
        vr::SMC_LAMBDA => s.cfg.smc_lambda, vr::SMC_ETA => s.cfg.smc_eta, vr::SMC_BOUNDARY => s.cfg.smc_boundary,
        vr::K_LIN => s.cfg.k_lin,
        vr::LAMBDA => s.cfg.fosmc_lambda, vr::R => s.cfg.r, vr::EPS1 => s.cfg.eps1, vr::EPS2 => s.cfg.eps2,
        vr::DELTA1 => s.cfg.delta1, vr::DELTA2 => s.cfg.delta2, vr::K1 => s.cfg.k1, vr::K2 => s.cfg.k2,
        vr::W_L => s.cfg.w_low, vr::W_H => s.cfg.w_high,
        vr::A0 => s.cfg.model.a0, vr::A1 => s.cfg.model.a1, vr::A2 => s.cfg.model.a2, vr::ALPHA => s.cfg.model.alpha,
        vr::F0 => s.cfg.model.f[0], vr::F0 + 1 => s.cfg.model.f[1], vr::F0 + 2 => s.cfg.model.f[2], vr::F0 + 3 => s.cfg.model.f[3],
        vr::F0 + 4 => s.cfg.model.f[4], vr::F0 + 5 => s.cfg.model.f[5], vr::F0 + 6 => s.cfg.model.f[6], vr::F0 + 7 => s.cfg.model.f[7],
        vr::G0 => s.cfg.model.g[0], vr::G0 + 1 => s.cfg.model.g[1], vr::G0 + 2 => s.cfg.model.g[2], vr::G0 + 3 => s.cfg.model.g[3],
        vr::G0 + 4 => s.cfg.model.g[4], vr::G0 + 5 => s.cfg.model.g[5], vr::G0 + 6 => s.cfg.model.g[6], vr::G0 + 7 => s.cfg.model.g[7],
        vr::U_INIT => s.cfg.u_init, vr::H_INIT => s.cfg.h_init,
        vr::GAMMA => s.cfg.adaptive.gamma, vr::DELTA_A => s.cfg.adaptive.delta_a, vr::LEAK => s.cfg.adaptive.leak,
        vr::PHI_MIN => s.cfg.adaptive.phi_min, vr::PHI_MAX => s.cfg.adaptive.phi_max, vr::PHI_HAT0 => s.cfg.adaptive.phi_hat0,
        vr::KAPPA => s.cfg.adaptive.kappa,
    }

    /// The configuration the controller is built from at initialisation.
    pub fn config(&self) -> ControllerConfig {
        let mut cfg = self.cfg.clone();
        cfg.model = cfg.model.with_orders_from_coefficients();
        cfg
    }

    fn initial_outputs(&self) -> ControllerOutputs {
        ControllerOutputs {
            u: self.cfg.u_init.clamp(self.cfg.u_min, self.cfg.u_max.max(self.cfg.u_min)),
            h_hat: self.cfg.h_init,
            ..Default::default()
        }
    }

    /// phi_hat before initialisation: phi_hat0 for AFOSMC (what `Controller::phi_hat` gives after a
    /// reset), else 0.
    fn initial_phi_hat(&self) -> f64 {
        if self.cfg.algorithm == Algorithm::Afosmc {
            self.cfg.adaptive.phi_hat0
        } else {
            0.0
        }
    }
}

impl Model for StageController {
    const INFO: ModelInfo = INFO;
    fmi_export::plain_reals! { StageController;
        vr::X_REF => inp.x_ref, vr::DX_REF => inp.dx_ref, vr::X_MEAS => inp.x_meas,
        vr::U => out.u, vr::E => out.e, vr::SIGMA => out.sigma, vr::H_HAT => out.h_hat, vr::U1 => out.u1, vr::U2 => out.u2,
        vr::PHI_HAT => phi_hat,
    }

    /// One tick of the sample clock is one control update, the one fmi3DoStep of a sample computes.
    const SCHEDULED: Option<InputClock> = Some(InputClock {
        name: "sample_clock",
        vr: vr::SAMPLE_CLOCK,
        interval: INFO.default_experiment.2,
        description: "Sample clock: each tick computes one control update from the inputs at the tick",
    });

    fn instantiate(_resources: Option<&Path>) -> ModelResult<Self> {
        let mut m = StageController {
            cfg: ControllerConfig::default(),
            inp: ControllerInputs::default(),
            ctl: None,
            out: ControllerOutputs::default(),
            phi_hat: 0.0,
        };
        // Start values come from the table: the one source of truth.
        fmi_export::apply_table_starts(&mut m)?;
        m.out = m.initial_outputs();
        m.phi_hat = m.initial_phi_hat();
        Ok(m)
    }

    fn get_real(&self, r: u32) -> f64 {
        self.real_get(r).unwrap_or(f64::NAN)
    }

    fn set_real(&mut self, r: u32, value: f64) -> ModelResult {
        let slot = self.real_mut(r).ok_or_else(|| ModelError::error(format!("no Real variable {r}")))?;
        *slot = value;
        if self.ctl.is_none() {
            self.out = self.initial_outputs();
            self.phi_hat = self.initial_phi_hat();
        }
        Ok(())
    }

    fn get_integer(&self, r: u32) -> i32 {
        match r {
            vr::ALGORITHM => self.cfg.algorithm as i32,
            vr::PID_FORM => self.cfg.pid_form as i32,
            vr::N => self.cfg.oustaloup_n as i32,
            vr::GAIN_CONVENTION => self.cfg.gain_convention as i32,
            vr::SURFACE => self.cfg.surface as i32,
            vr::REACHING_LAW => self.cfg.reaching_law as i32,
            _ => 0,
        }
    }

    fn set_integer(&mut self, r: u32, v: i32) -> ModelResult {
        match r {
            vr::ALGORITHM => {
                self.cfg.algorithm = Algorithm::try_from(v)?;
                if self.ctl.is_none() {
                    self.phi_hat = self.initial_phi_hat();
                }
            }
            vr::PID_FORM => self.cfg.pid_form = PidForm::try_from(v)?,
            vr::N if (1..=20).contains(&v) => self.cfg.oustaloup_n = v as usize,
            vr::N => return Err(ModelError::error(format!("N = {v} outside 1..=20"))),
            vr::GAIN_CONVENTION => self.cfg.gain_convention = GainConvention::try_from(v)?,
            vr::SURFACE => self.cfg.surface = SurfaceForm::try_from(v)?,
            vr::REACHING_LAW => self.cfg.reaching_law = ReachingLaw::try_from(v)?,
            _ => return Err(ModelError::error(format!("no Integer variable {r}"))),
        }
        Ok(())
    }

    fn get_boolean(&self, r: u32) -> bool {
        r == vr::PID_FEEDFORWARD && self.cfg.pid_feedforward
    }

    fn set_boolean(&mut self, r: u32, v: bool) -> ModelResult {
        match r {
            vr::PID_FEEDFORWARD => self.cfg.pid_feedforward = v,
            _ => return Err(ModelError::error(format!("no Boolean variable {r}"))),
        }
        Ok(())
    }

    fn initialize(&mut self, _start_time: f64) -> ModelResult {
        // The sample time is the communication step: start from the default and follow the first step.
        let ctl = Controller::new(self.config(), INFO.default_experiment.2)
            .map_err(|e| ModelError::error(format!("invalid parameters: {e}")))?;
        self.out = ctl.last_outputs();
        self.phi_hat = ctl.phi_hat();
        self.ctl = Some(ctl);
        Ok(())
    }

    fn do_step(&mut self, _t: f64, h: f64) -> ModelResult {
        let ctl = self.ctl.as_mut().ok_or_else(|| ModelError::error("not initialised"))?;
        if h != ctl.sample_time() {
            ctl.set_sample_time(h).map_err(ModelError::error)?;
        }
        ctl.step_into(&self.inp, &mut self.out);
        self.phi_hat = ctl.phi_hat();
        Ok(())
    }
}

fmi_export::export_fmu!(StageController);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_description_is_up_to_date() {
        fmi_export::xml::assert_committed::<StageController>(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../modelDescription/StageController.xml"
        ));
    }

    #[test]
    fn fmi3_model_descriptions_are_up_to_date() {
        use fmi_export::xml3::{assert_committed3, check_table3, Interface};
        assert_eq!(check_table3(&INFO, StageController::SCHEDULED.as_ref()), Vec::<String>::new());
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../modelDescription/fmi3");
        assert_committed3::<StageController>(&format!("{dir}/StageController.xml"), Interface::CoSimulation);
        assert_committed3::<StageController>(&format!("{dir}/StageControllerSE.xml"), Interface::ScheduledExecution);
    }

    #[test]
    fn plain_reals_are_plain() {
        assert_eq!(fmi_export::check_plain_reals::<StageController>(1e-4), Vec::<String>::new());
        assert_eq!(StageController::PLAIN_REALS.len(), 10);
    }

    #[test]
    fn table_is_valid_and_starts_match_the_default_config() {
        assert_eq!(fmi_export::xml::check_table(&INFO), Vec::<String>::new());
        let m = StageController::instantiate(None).unwrap();
        assert_eq!(
            m.config(),
            ControllerConfig::default(),
            "table start values drifted from ControllerConfig::default()"
        );
    }

    #[test]
    fn steps_match_the_control_law() {
        for alg in [1, 2, 3, 4] {
            let mut m = StageController::instantiate(None).unwrap();
            m.set_integer(vr::ALGORITHM, alg).unwrap();
            m.initialize(0.0).unwrap();
            let mut c = Controller::new(m.config(), 1e-4).unwrap();
            for k in 0..300 {
                let inp = ControllerInputs {
                    x_ref: 10.0 + (k as f64 * 0.01).sin(),
                    dx_ref: 100.0 * (k as f64 * 0.01).cos(),
                    x_meas: 9.0,
                };
                m.set_real(vr::X_REF, inp.x_ref).unwrap();
                m.set_real(vr::DX_REF, inp.dx_ref).unwrap();
                m.set_real(vr::X_MEAS, inp.x_meas).unwrap();
                m.do_step(k as f64 * 1e-4, 1e-4).unwrap();
                let o = c.step(&inp);
                assert_eq!(m.get_real(vr::U).to_bits(), o.u.to_bits(), "algorithm {alg} step {k}");
                assert_eq!(m.get_real(vr::PHI_HAT).to_bits(), c.phi_hat().to_bits(), "algorithm {alg} step {k}");
            }
            // the constant 1 µm error adapts AFOSMC's estimate (and only AFOSMC's)
            assert_eq!(m.get_real(vr::PHI_HAT) > 0.0, alg == 4, "algorithm {alg}");
        }
    }

    #[test]
    fn variants_map_onto_the_config_and_step_like_the_control_law() {
        type Set = fn(&mut StageController);
        type Edit = fn(&mut ControllerConfig);
        let cases: [(&str, Set, Edit); 4] = [
            ("r = 0", |m| m.set_real(vr::R, 0.0).unwrap(), |c| c.r = 0.0),
            (
                "Linear",
                |m| {
                    m.set_integer(vr::REACHING_LAW, 2).unwrap();
                    m.set_real(vr::K_LIN, 3000.0).unwrap();
                },
                |c| (c.reaching_law, c.k_lin) = (ReachingLaw::Linear, 3000.0),
            ),
            (
                "SMC-BL",
                |m| {
                    m.set_integer(vr::ALGORITHM, 2).unwrap();
                    m.set_real(vr::SMC_BOUNDARY, 0.2).unwrap();
                },
                |c| (c.algorithm, c.smc_boundary) = (Algorithm::Smc, 0.2),
            ),
            (
                "FF-PID",
                |m| {
                    m.set_integer(vr::ALGORITHM, 1).unwrap();
                    m.set_boolean(vr::PID_FEEDFORWARD, true).unwrap();
                },
                |c| (c.algorithm, c.pid_feedforward) = (Algorithm::Pid, true),
            ),
        ];
        for (name, set, edit) in cases {
            let mut m = StageController::instantiate(None).unwrap();
            set(&mut m);
            let mut want = ControllerConfig::default();
            edit(&mut want);
            assert_eq!(m.config(), want, "{name}");
            assert_eq!(m.get_integer(vr::REACHING_LAW), want.reaching_law as i32);
            assert_eq!(m.get_boolean(vr::PID_FEEDFORWARD), want.pid_feedforward);
            m.initialize(0.0).unwrap();
            let mut c = Controller::new(want, 1e-4).unwrap();
            for k in 0..200 {
                let inp = ControllerInputs { x_ref: 10.0 + (k as f64 * 0.01).sin(), dx_ref: 100.0, x_meas: 9.9 };
                m.set_real(vr::X_REF, inp.x_ref).unwrap();
                m.set_real(vr::DX_REF, inp.dx_ref).unwrap();
                m.set_real(vr::X_MEAS, inp.x_meas).unwrap();
                m.do_step(k as f64 * 1e-4, 1e-4).unwrap();
                assert_eq!(m.get_real(vr::U).to_bits(), c.step(&inp).u.to_bits(), "{name} step {k}");
            }
        }
        let mut m = StageController::instantiate(None).unwrap();
        assert!(m.set_integer(vr::REACHING_LAW, 3).is_err());
        assert!(m.set_boolean(vr::K_LIN, true).is_err());
        m.set_real(vr::R, 0.0).unwrap();
        m.set_integer(vr::SURFACE, 1).unwrap();
        let e = m.initialize(0.0).unwrap_err();
        assert!(format!("{e:?}").contains("r = 0"), "{e:?}");
    }

    /// AFOSMC instance stepped with a reference it cannot hold exactly (a constant 0.5 µm error at
    /// 50 Hz): phi_hat adapts throughout.
    fn afosmc_step(m: &mut StageController, k: usize) {
        let t = k as f64 * 1e-4;
        let w = 2.0 * std::f64::consts::PI * 50.0;
        m.set_real(vr::X_REF, 18.0 - 18.0 * (w * t).cos()).unwrap();
        m.set_real(vr::DX_REF, 18.0 * w * (w * t).sin()).unwrap();
        m.set_real(vr::X_MEAS, 17.5 - 18.0 * (w * t - 0.05).cos()).unwrap();
        m.do_step(t, 1e-4).unwrap();
    }

    fn outputs(m: &StageController) -> Vec<u64> {
        [vr::U, vr::E, vr::SIGMA, vr::H_HAT, vr::U1, vr::U2, vr::PHI_HAT]
            .iter()
            .map(|&r| m.get_real(r).to_bits())
            .collect()
    }

    /// Instantiate as fmi2Instantiate does, set AFOSMC up and initialise.
    fn afosmc_instance() -> StageController {
        let mut m = StageController::instantiate(None).unwrap();
        m.set_integer(vr::ALGORITHM, 4).unwrap();
        m.set_real(vr::PHI_HAT0, 12.5).unwrap();
        assert_eq!(m.get_real(vr::PHI_HAT), 12.5, "before initialisation phi_hat is phi_hat0");
        m.initialize(0.0).unwrap();
        m
    }

    #[test]
    fn afosmc_state_round_trip_and_reset() {
        // fmi2Reset puts back the model as fmi2Instantiate made it (abi::reset keeps that clone):
        // this is that clone. The C ABI's reset itself is tested in fmi-export/tests/abi_state.rs and
        // through fmpy in tests/fmpy_afosmc.rs.
        let just_instantiated = StageController::instantiate(None).unwrap();
        let mut m = afosmc_instance();
        assert_eq!(m.get_real(vr::PHI_HAT), 12.5);
        let mut first_run = Vec::new();
        for k in 0..400 {
            afosmc_step(&mut m, k);
            first_run.push(outputs(&m));
        }
        let mid = m.get_real(vr::PHI_HAT);
        assert!(mid > 12.5 && mid < 6000.0, "mid-adaptation: {mid}");
        // fmi2SerializeFMUstate is serde_json of the model (fmi-export/src/abi.rs); fmi2GetFMUstate a clone
        let bytes = serde_json::to_vec(&m).unwrap();
        let mut back: StageController = serde_json::from_slice(&bytes).unwrap();
        let mut copy = m.clone();
        assert_eq!(outputs(&back), outputs(&m));
        for k in 400..800 {
            afosmc_step(&mut m, k);
            afosmc_step(&mut back, k);
            afosmc_step(&mut copy, k);
            assert_eq!(outputs(&back), outputs(&m), "serialized state, step {k}");
            assert_eq!(outputs(&copy), outputs(&m), "cloned state, step {k}");
        }
        assert_ne!(m.get_real(vr::PHI_HAT), mid, "the continuation adapted");
        // After the reset the same set-up repeats the first run bit for bit: nothing of the run
        // survives outside the model.
        m = just_instantiated.clone();
        assert_eq!(m.get_real(vr::PHI_HAT), just_instantiated.get_real(vr::PHI_HAT));
        m.set_integer(vr::ALGORITHM, 4).unwrap();
        m.set_real(vr::PHI_HAT0, 12.5).unwrap();
        m.initialize(0.0).unwrap();
        for (k, expect) in first_run.iter().enumerate() {
            afosmc_step(&mut m, k);
            assert_eq!(&outputs(&m), expect, "step {k} after the reset");
        }
    }

    #[test]
    fn afosmc_parameters_are_validated_by_name() {
        for (r, v, name) in [
            (vr::GAMMA, -1.0, "gamma"),
            (vr::DELTA_A, -0.1, "delta_a"),
            (vr::LEAK, -2.0, "leak"),
            (vr::PHI_MIN, -5.0, "phi_min"),
            (vr::PHI_MAX, 100.0, "phi_hat0"), // phi_hat0 = 200 > phi_max
            (vr::PHI_HAT0, 7000.0, "phi_hat0"),
            (vr::KAPPA, 0.0, "kappa"),
            (vr::KAPPA, 2.0, "kappa"),
        ] {
            let mut m = StageController::instantiate(None).unwrap();
            m.set_integer(vr::ALGORITHM, 4).unwrap();
            if r == vr::PHI_MAX {
                m.set_real(vr::PHI_HAT0, 200.0).unwrap();
            }
            m.set_real(r, v).unwrap();
            let e = m.initialize(0.0).unwrap_err();
            assert!(e.message.contains(name), "{name}: {}", e.message);
        }
        // phi_hat is 0 for the other algorithms, whatever phi_hat0
        let mut m = StageController::instantiate(None).unwrap();
        m.set_real(vr::PHI_HAT0, 50.0).unwrap();
        assert_eq!(m.get_real(vr::PHI_HAT), 0.0);
        m.initialize(0.0).unwrap();
        afosmc_step(&mut m, 0);
        assert_eq!(m.get_real(vr::PHI_HAT), 0.0);
    }

    #[test]
    fn bad_enumeration_values_are_rejected() {
        let mut m = StageController::instantiate(None).unwrap();
        assert!(m.set_integer(vr::ALGORITHM, 7).is_err());
        assert!(m.set_integer(vr::N, 0).is_err());
    }
}
