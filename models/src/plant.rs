//! The whole stage as the plant FMU runs it: one [`Plant::step`] per communication step.
//!
//! Signal chain over a step [t, t+h) with the DAC input u held (zero-order hold, docs/design.md, "The Duhem model under a zero-order hold"):
//!
//! 1. DAC quantisation of u (optional).
//! 2. Amplifier: v = gain u, clamped to [v_min, v_max] (optional), slew-limited (optional). The
//!    effective input of eq. 7 is u_eff = v/gain.
//! 3. Hysteresis: h is integrated exactly across the jump of u_eff in the u-domain
//!    ([`hysteresis_jump`]); eq. 7 is rate-independent, so this is exact for a ramp too.
//! 4. The linear part (eq. 7's x, or the third-order model of [`crate::electromech`]) and the flexure
//!    mode are advanced exactly with the drive d = a1 u_eff + a2 h + phi held over the step.
//! 5. Sensor: x = ADC-quantised (x_true + noise), x_true the flexure output (or x without flexure).
//!
//! **Slew limit.** The amplifier output ramps from its previous value towards gain u at the slew
//! rate. The ramp's part of the step is split into `slew_substeps` equal sub-intervals; across each,
//! h is exact (rate independence) and the linear states are advanced exactly for a drive that is
//! linear in time between the sub-interval's end points (first-order hold, second-order accurate in
//! the sub-interval: h(u) is only nonlinear in u). The rest of the step, after the ramp ends, is
//! exact ZOH.
//!
//! **Initial state.** x0, h0 and u0 (the DAC input held before t0); the flexure and the third-order
//! model start at rest at x0.

// Negated comparisons are deliberate: they also reject NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Small dense matrix code reads best with explicit indices.
#![allow(clippy::needless_range_loop)]

use crate::duhem::{hysteresis_jump, DuhemParams, DuhemState, LinearStep};
use crate::electromech::ElectromechParams;
use crate::rng::Rng;
use serde::{Deserialize, Serialize};

/// Which linear dynamics carry the drive a1 u + a2 h + phi.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum PlantModel {
    /// Eq. 7 (first order in x).
    #[default]
    Duhem,
    /// The corrected eq. 4 (docs/design.md, "Eq. 4 (third-order model)"), see [`crate::electromech`].
    ThirdOrder,
}

/// A structural mode between the actuator and the sensed platform: unity DC gain,
/// y'' + 2 zeta w y' + w^2 y = w^2 x, w = 2 pi f_n, f_n = f_n0 / sqrt(1 + m_load/m_eff).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FlexureConfig {
    pub enabled: bool,
    /// Unloaded natural frequency, Hz.
    pub f_n0_hz: f64,
    pub zeta: f64,
    /// Effective moving mass of the unloaded stage, kg.
    pub m_eff_kg: f64,
    /// Payload, kg.
    pub m_load_kg: f64,
}

impl Default for FlexureConfig {
    fn default() -> Self {
        Self { enabled: false, f_n0_hz: 1500.0, zeta: 0.3, m_eff_kg: 0.5, m_load_kg: 0.0 }
    }
}

impl FlexureConfig {
    /// Loaded natural frequency, Hz.
    pub fn f_n_hz(&self) -> f64 {
        self.f_n0_hz / (1.0 + self.m_load_kg / self.m_eff_kg).sqrt()
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AmplifierConfig {
    /// V at the stage per V at the DAC (the paper's 15x).
    pub gain: f64,
    /// Clamp the output to [v_min, v_max].
    pub saturation: bool,
    pub v_min: f64,
    pub v_max: f64,
    /// Slew limit, V/s at the stage; 0 = off. (100 mA into 3.6 µF is 2.8e4 V/s.)
    pub slew_v_per_s: f64,
    /// Sub-intervals of a slew ramp within one step (see the module docs).
    pub slew_substeps: u32,
}

impl Default for AmplifierConfig {
    fn default() -> Self {
        Self { gain: 15.0, saturation: false, v_min: 0.0, v_max: 150.0, slew_v_per_s: 0.0, slew_substeps: 8 }
    }
}

/// Uniform quantiser of a converter: 2^bits codes, LSB = (max - min)/2^bits, code = round((v -
/// min)/LSB) clamped to [0, 2^bits - 1], value = min + code LSB (the top of the range is one LSB
/// beyond the last code, as in a real converter).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QuantizerConfig {
    pub enabled: bool,
    pub bits: u32,
    pub min: f64,
    pub max: f64,
}

impl QuantizerConfig {
    /// DAC default: 16 bits over 0-10 V (a PCI-1710's AO is 12-bit over 0-10 V).
    pub fn dac_default() -> Self {
        Self { enabled: false, bits: 16, min: 0.0, max: 10.0 }
    }

    /// ADC default, in µm: 16 bits over -40..40 µm (a +-10 V input with a 4 µm/V sensor; with 12 bits
    /// this is the PCI-1710's 19.5 nm LSB).
    pub fn adc_default() -> Self {
        Self { enabled: false, bits: 16, min: -40.0, max: 40.0 }
    }

    pub fn lsb(&self) -> f64 {
        (self.max - self.min) / (1u64 << self.bits.min(63)) as f64
    }

    /// Quantised value (identity when disabled).
    #[inline]
    pub fn apply(&self, v: f64) -> f64 {
        if !self.enabled {
            return v;
        }
        let lsb = self.lsb();
        let top = ((1u64 << self.bits.min(63)) - 1) as f64;
        let code = round_half_away((v - self.min) / lsb).clamp(0.0, top);
        self.min + code * lsb
    }

    fn validate(&self, what: &str) -> Result<(), String> {
        if !(1..=32).contains(&self.bits) {
            return Err(format!("{what} bits must be 1..=32, got {}", self.bits));
        }
        if !(self.min.is_finite() && self.max.is_finite() && self.max > self.min) {
            return Err(format!("{what} range must be finite with max > min, got [{}, {}]", self.min, self.max));
        }
        Ok(())
    }
}

impl Default for QuantizerConfig {
    fn default() -> Self {
        Self::dac_default()
    }
}

/// Sensor noise: white, Gaussian, one sample per step, deterministic per seed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoiseConfig {
    /// RMS, nm; 0 = off.
    pub rms_nm: f64,
    pub seed: u64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self { rms_nm: 0.0, seed: 1 }
    }
}

/// Initial state: x0 (µm), h0 (V), u0 (V at the DAC, held before t0).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InitialState {
    pub x0: f64,
    pub h0: f64,
    pub u0: f64,
}

/// Everything the plant FMU exposes. The default is the paper-faithful ideal stage: eq. 7 with the
/// nominal parameters and every option off.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantConfig {
    pub model: PlantModel,
    pub duhem: DuhemParams,
    /// Used by `PlantModel::ThirdOrder` only.
    pub electromech: ElectromechParams,
    pub flexure: FlexureConfig,
    pub amplifier: AmplifierConfig,
    pub dac: QuantizerConfig,
    pub adc: QuantizerConfig,
    pub noise: NoiseConfig,
    pub initial: InitialState,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            model: PlantModel::Duhem,
            duhem: DuhemParams::nominal(),
            electromech: ElectromechParams::default(),
            flexure: FlexureConfig::default(),
            amplifier: AmplifierConfig::default(),
            dac: QuantizerConfig::dac_default(),
            adc: QuantizerConfig::adc_default(),
            noise: NoiseConfig::default(),
            initial: InitialState::default(),
        }
    }
}

fn finite(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(format!("{name} must be finite, got {v}"))
    }
}

impl PlantConfig {
    pub fn validate(&self) -> Result<(), String> {
        self.duhem.validate()?;
        if self.model == PlantModel::ThirdOrder {
            self.electromech.validate()?;
            let (t2, t3) = self.electromech.taus();
            if !(t2 / t3 > -self.duhem.a0 && self.duhem.a0 < 0.0) {
                return Err(format!(
                    "third-order model is unstable: needs a0 < 0 and tau2/tau3 = {} > -a0 = {}",
                    t2 / t3,
                    -self.duhem.a0
                ));
            }
        }
        let fl = &self.flexure;
        if fl.enabled {
            if !(fl.f_n0_hz.is_finite() && fl.f_n0_hz > 0.0) {
                return Err(format!("flexure f_n0_hz must be > 0, got {}", fl.f_n0_hz));
            }
            if !(fl.zeta.is_finite() && fl.zeta >= 0.0) {
                return Err(format!("flexure zeta must be >= 0, got {}", fl.zeta));
            }
            if !(fl.m_eff_kg.is_finite() && fl.m_eff_kg > 0.0) {
                return Err(format!("flexure m_eff_kg must be > 0, got {}", fl.m_eff_kg));
            }
            if !(fl.m_load_kg.is_finite() && fl.m_load_kg >= 0.0) {
                return Err(format!("flexure m_load_kg must be >= 0, got {}", fl.m_load_kg));
            }
        }
        let am = &self.amplifier;
        if !(am.gain.is_finite() && am.gain > 0.0) {
            return Err(format!("amplifier gain must be > 0, got {}", am.gain));
        }
        if am.saturation && !(am.v_min.is_finite() && am.v_max.is_finite() && am.v_max > am.v_min) {
            return Err(format!(
                "amplifier saturation range must be finite with v_max > v_min, got [{}, {}]",
                am.v_min, am.v_max
            ));
        }
        if !(am.slew_v_per_s.is_finite() && am.slew_v_per_s >= 0.0) {
            return Err(format!("amplifier slew_v_per_s must be >= 0 (0 = off), got {}", am.slew_v_per_s));
        }
        if am.slew_substeps == 0 || am.slew_substeps > 1000 {
            return Err(format!("amplifier slew_substeps must be 1..=1000, got {}", am.slew_substeps));
        }
        if self.dac.enabled {
            self.dac.validate("DAC")?;
        }
        if self.adc.enabled {
            self.adc.validate("sensor ADC")?;
        }
        if !(self.noise.rms_nm.is_finite() && self.noise.rms_nm >= 0.0) {
            return Err(format!("sensor noise rms_nm must be >= 0, got {}", self.noise.rms_nm));
        }
        finite("initial x0", self.initial.x0)?;
        finite("initial h0", self.initial.h0)?;
        finite("initial u0", self.initial.u0)?;
        Ok(())
    }
}

/// Outputs after a step (or at the start).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlantOutputs {
    /// What the sensor reports, µm: x_true + noise, ADC-quantised.
    pub x: f64,
    /// True platform position, µm (flexure output; eq. 7's x without flexure).
    pub x_true: f64,
    /// Hysteresis state, V.
    pub h: f64,
    /// Amplifier output, V at the stage.
    pub v_amp: f64,
}

/// Largest linear state: third-order model (3) + flexure (2).
const NMAX: usize = 5;
/// Augmented matrix for the first-order-hold discretisation: n + 2.
const MMAX: usize = NMAX + 2;

type Mat = [[f64; MMAX]; MMAX];

/// e^M for the leading m x m block: Parlett-Reinsch balancing by powers of two (exact), then scaling
/// and squaring with a Taylor series. Used only when a step size changes, so cost is not critical.
/// Balancing matters: the flexure's [[0, dt], [-w^2 dt, ..]] has entries 1e-4 and 1e4 whose raw
/// norm would force ~15 squarings and lose 4 digits.
fn expm(a: &Mat, m: usize) -> Mat {
    let mut x = *a;
    let mut scale_d = [1.0f64; MMAX];
    for _ in 0..20 {
        let mut changed = false;
        for i in 0..m {
            let c: f64 = (0..m).filter(|&k| k != i).map(|k| x[k][i].abs()).sum();
            let r: f64 = (0..m).filter(|&k| k != i).map(|k| x[i][k].abs()).sum();
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let mut f = 1.0;
            while c * f < r / f / 4.0 {
                f *= 2.0;
            }
            while c * f > r / f * 4.0 {
                f /= 2.0;
            }
            if f != 1.0 {
                // B = D^-1 A D with D_ii = f: column i times f, row i over f.
                for k in 0..m {
                    x[k][i] *= f;
                    x[i][k] /= f;
                }
                scale_d[i] *= f;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let norm = (0..m).map(|i| (0..m).map(|j| x[i][j].abs()).sum::<f64>()).fold(0.0, f64::max);
    let mut squarings = 0;
    let mut scale = 1.0;
    while norm * scale > 0.25 {
        scale *= 0.5;
        squarings += 1;
    }
    for row in x.iter_mut().take(m) {
        for v in row.iter_mut().take(m) {
            *v *= scale;
        }
    }
    let mul = |p: &Mat, q: &Mat| {
        let mut r = [[0.0; MMAX]; MMAX];
        for i in 0..m {
            for k in 0..m {
                let pik = p[i][k];
                if pik != 0.0 {
                    for j in 0..m {
                        r[i][j] += pik * q[k][j];
                    }
                }
            }
        }
        r
    };
    // ||x|| <= 0.25: 20 terms leave 0.25^21/21! ~ 1e-32.
    let mut result = [[0.0; MMAX]; MMAX];
    let mut term = [[0.0; MMAX]; MMAX];
    for i in 0..m {
        result[i][i] = 1.0;
        term[i][i] = 1.0;
    }
    for k in 1..=20 {
        term = mul(&term, &x);
        for row in term.iter_mut().take(m) {
            for v in row.iter_mut().take(m) {
                *v /= k as f64;
            }
        }
        for i in 0..m {
            for j in 0..m {
                result[i][j] += term[i][j];
            }
        }
    }
    for _ in 0..squarings {
        result = mul(&result, &result);
    }
    // e^A = D e^B D^-1.
    for i in 0..m {
        for j in 0..m {
            result[i][j] *= scale_d[i] / scale_d[j];
        }
    }
    result
}

/// phi2(z) = (e^z - 1 - z)/z^2, by series near 0.
fn phi2(z: f64) -> f64 {
    if z.abs() < 0.5 {
        let (mut term, mut sum, mut k) = (0.5, 0.5, 2.0);
        loop {
            k += 1.0;
            term *= z / k;
            let next = sum + term;
            if next == sum {
                return sum;
            }
            sum = next;
        }
    } else {
        (z.exp_m1() - z) / (z * z)
    }
}

/// Exact discretisation of z' = A z + B d over a step dt, for a drive d that is constant (b0) or
/// linear in time (b1 multiplies d_end - d_start).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
struct Disc {
    dt: f64,
    ad: [[f64; NMAX]; NMAX],
    b0: [f64; NMAX],
    b1: [f64; NMAX],
}

/// Continuous-time linear part.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
struct Lti {
    n: usize,
    a: [[f64; NMAX]; NMAX],
    b: [f64; NMAX],
}

impl Lti {
    fn discretise(&self, dt: f64) -> Disc {
        let n = self.n;
        let mut d = Disc { dt, ad: [[0.0; NMAX]; NMAX], b0: [0.0; NMAX], b1: [0.0; NMAX] };
        if n == 1 {
            // Eq. 7 alone: the closed form, bit-identical to LinearStep.
            let ls = LinearStep::new(self.a[0][0], dt);
            d.ad[0][0] = ls.decay;
            d.b0[0] = ls.gain * self.b[0];
            d.b1[0] = dt * phi2(self.a[0][0] * dt) * self.b[0];
            return d;
        }
        // exp([[A dt, B dt, 0], [0, 0, 1], [0, 0, 0]]) = [[Ad, dt phi1(A dt) B, dt phi2(A dt) B], ...].
        let mut m = [[0.0; MMAX]; MMAX];
        for i in 0..n {
            for j in 0..n {
                m[i][j] = self.a[i][j] * dt;
            }
            m[i][n] = self.b[i] * dt;
        }
        m[n][n + 1] = 1.0;
        let e = expm(&m, n + 2);
        for i in 0..n {
            d.ad[i][..n].copy_from_slice(&e[i][..n]);
            d.b0[i] = e[i][n];
            d.b1[i] = e[i][n + 1];
        }
        d
    }
}

/// The stage. Clone + serde: a saved and restored plant continues bit-identically (the RNG state
/// and the discretisation caches are part of it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plant {
    cfg: PlantConfig,
    lti: Lti,
    /// Linear states: Duhem [x, y, y'] or third order [x, x', x'', y, y'] (y: flexure).
    z: [f64; NMAX],
    /// Index of the flexure's y in z, if enabled.
    flex_idx: Option<usize>,
    h: f64,
    /// u_eff = v_amp/gain that h belongs to.
    u_eff: f64,
    v_amp: f64,
    rng: Rng,
    out: PlantOutputs,
    /// Cache for the full step size.
    full: Disc,
    /// Cache for a slew sub-interval.
    sub: Disc,
}

impl Plant {
    pub fn new(cfg: PlantConfig) -> Result<Plant, String> {
        cfg.validate()?;
        let d = &cfg.duhem;
        let mut lti = Lti { n: 0, a: [[0.0; NMAX]; NMAX], b: [0.0; NMAX] };
        match cfg.model {
            PlantModel::Duhem => {
                lti.n = 1;
                lti.a[0][0] = d.a0;
                lti.b[0] = 1.0;
            }
            PlantModel::ThirdOrder => {
                let (a, b) = cfg.electromech.companion(d.a0);
                lti.n = 3;
                for i in 0..3 {
                    lti.a[i][..3].copy_from_slice(&a[i]);
                    lti.b[i] = b[i];
                }
            }
        }
        let flex_idx = if cfg.flexure.enabled {
            let i = lti.n;
            let w = 2.0 * std::f64::consts::PI * cfg.flexure.f_n_hz();
            lti.a[i][i + 1] = 1.0;
            lti.a[i + 1][0] = w * w;
            lti.a[i + 1][i] = -w * w;
            lti.a[i + 1][i + 1] = -2.0 * cfg.flexure.zeta * w;
            lti.n += 2;
            Some(i)
        } else {
            None
        };
        let init = cfg.initial;
        let mut z = [0.0; NMAX];
        z[0] = init.x0;
        if let Some(i) = flex_idx {
            z[i] = init.x0;
        }
        let mut p = Plant {
            rng: Rng::new(cfg.noise.seed),
            lti,
            z,
            flex_idx,
            h: init.h0,
            u_eff: 0.0,
            v_amp: 0.0,
            out: PlantOutputs::default(),
            full: Disc { dt: 0.0, ad: [[0.0; NMAX]; NMAX], b0: [0.0; NMAX], b1: [0.0; NMAX] },
            sub: Disc { dt: 0.0, ad: [[0.0; NMAX]; NMAX], b0: [0.0; NMAX], b1: [0.0; NMAX] },
            cfg,
        };
        let u0 = p.cfg.dac.apply(init.u0);
        let (v, u_eff) = p.amplify_static(u0);
        p.v_amp = v;
        p.u_eff = u_eff;
        p.out = p.measure();
        Ok(p)
    }

    pub fn config(&self) -> &PlantConfig {
        &self.cfg
    }

    /// Change the payload mid-run (a weight put on or taken off the stage): the flexure mode's
    /// frequency becomes f_n0 / sqrt(1 + m_load/m_eff) from the next step on. The flexure's
    /// position and velocity carry over unchanged (the model has no momentum exchange at the
    /// instant the mass changes, and no static weight term: payload enters only through f_n,
    /// docs/design.md, "The credible stage of `harness paper`"). Without the flexure the payload has no effect.
    pub fn set_payload(&mut self, m_load_kg: f64) -> Result<(), String> {
        if !(m_load_kg.is_finite() && m_load_kg >= 0.0) {
            return Err(format!("payload m_load must be finite and >= 0 kg, got {m_load_kg}"));
        }
        if m_load_kg == self.cfg.flexure.m_load_kg {
            return Ok(());
        }
        self.cfg.flexure.m_load_kg = m_load_kg;
        if let Some(i) = self.flex_idx {
            let w = 2.0 * std::f64::consts::PI * self.cfg.flexure.f_n_hz();
            self.lti.a[i + 1][0] = w * w;
            self.lti.a[i + 1][i] = -w * w;
            self.lti.a[i + 1][i + 1] = -2.0 * self.cfg.flexure.zeta * w;
            // The discretisation caches belong to the old mode.
            self.full.dt = 0.0;
            self.sub.dt = 0.0;
        }
        Ok(())
    }

    /// Eq. 7's state: x (the actuator's x before the flexure), h, and the effective input u_eff =
    /// v_amp/gain that h belongs to.
    pub fn duhem_state(&self) -> DuhemState {
        DuhemState { x: self.z[0], h: self.h, u: self.u_eff }
    }

    /// Current outputs (after the last step, or the initial ones).
    pub fn outputs(&self) -> PlantOutputs {
        self.out
    }

    /// Amplifier without slew: (v at the stage, effective u of eq. 7). Unsaturated, u_eff is u itself
    /// (not (gain u)/gain), so the ideal stage is exactly eq. 7.
    #[inline]
    fn amplify_static(&self, u: f64) -> (f64, f64) {
        let am = &self.cfg.amplifier;
        let v = am.gain * u;
        if am.saturation && !(am.v_min..=am.v_max).contains(&v) {
            let vc = v.clamp(am.v_min, am.v_max);
            (vc, vc / am.gain)
        } else {
            (v, u)
        }
    }

    #[inline]
    fn drive(&self, u_eff: f64, h: f64, phi: f64) -> f64 {
        let d = &self.cfg.duhem;
        d.a1 * u_eff + (d.a2 * h + phi)
    }

    #[inline]
    fn advance(z: &mut [f64; NMAX], n: usize, disc: &Disc, d0: f64, dd: f64) {
        if n == 1 {
            z[0] = disc.ad[0][0] * z[0] + (disc.b0[0] * d0 + disc.b1[0] * dd);
            return;
        }
        let old = *z;
        for i in 0..n {
            let mut acc = disc.b0[i] * d0 + disc.b1[i] * dd;
            for j in 0..n {
                acc += disc.ad[i][j] * old[j];
            }
            z[i] = acc;
        }
    }

    fn measure(&mut self) -> PlantOutputs {
        let x_true = match self.flex_idx {
            Some(i) => self.z[i],
            None => self.z[0],
        };
        let mut xm = x_true;
        if self.cfg.noise.rms_nm > 0.0 {
            xm += 1e-3 * self.cfg.noise.rms_nm * self.rng.normal();
        }
        PlantOutputs { x: self.cfg.adc.apply(xm), x_true, h: self.h, v_amp: self.v_amp }
    }

    /// One communication step: u (V at the DAC) and phi (µm/s) held over [t, t+h). Returns the outputs
    /// at t+h. Non-finite inputs or h <= 0 leave the state unchanged and return the current outputs;
    /// use [`Plant::try_step`] to get the error.
    pub fn step(&mut self, u: f64, phi: f64, h: f64) -> PlantOutputs {
        self.try_step(u, phi, h).unwrap_or(self.out)
    }

    /// [`Plant::step`] with a clear error for bad input.
    pub fn try_step(&mut self, u: f64, phi: f64, h: f64) -> Result<PlantOutputs, String> {
        let mut out = self.out;
        self.try_advance(u, phi, h, &mut out)?;
        Ok(out)
    }

    /// [`Plant::try_step`] with the outputs stored in `out` (and kept for [`Plant::outputs`]) instead
    /// of returned; `out` is left alone on an error. An FMU's step passes the fields its getters read:
    /// copying the outputs there after the step, or returning the 32-byte outputs by value, puts one
    /// more store-to-load forward on the closed loop's critical path (x to the next controller step).
    pub fn try_advance(&mut self, u: f64, phi: f64, h: f64, out: &mut PlantOutputs) -> Result<(), String> {
        if !u.is_finite() {
            return Err(format!("plant input u must be finite, got {u}"));
        }
        if !phi.is_finite() {
            return Err(format!("plant input phi must be finite, got {phi}"));
        }
        if !(h.is_finite() && h > 0.0) {
            return Err(format!("plant step size must be finite and > 0, got {h}"));
        }
        let uq = self.cfg.dac.apply(u);
        let (v_target, u_target) = self.amplify_static(uq);
        let slew = self.cfg.amplifier.slew_v_per_s;
        let n = self.lti.n;
        let saved = (self.z, self.h, self.u_eff, self.v_amp);
        if slew > 0.0 && v_target != self.v_amp {
            self.slew_step(v_target, u_target, phi, h, slew);
        } else {
            if self.full.dt != h {
                self.full = self.lti.discretise(h);
            }
            self.h = hysteresis_jump(&self.cfg.duhem, self.u_eff, u_target, self.h);
            self.u_eff = u_target;
            self.v_amp = v_target;
            let d = self.drive(u_target, self.h, phi);
            Self::advance(&mut self.z, n, &self.full, d, 0.0);
        }
        if !(self.h.is_finite() && self.z[..n].iter().all(|v| v.is_finite())) {
            // Absurd inputs or an unstable a0 > 0 run to overflow: keep the last finite state.
            (self.z, self.h, self.u_eff, self.v_amp) = saved;
            return Err(format!("plant state overflowed (u = {u}, phi = {phi}); the step was not taken"));
        }
        let o = self.measure();
        (self.out, *out) = (o, o);
        Ok(())
    }

    fn slew_step(&mut self, v_target: f64, u_target: f64, phi: f64, h: f64, slew: f64) {
        let gain = self.cfg.amplifier.gain;
        let n = self.lti.n;
        let dv = v_target - self.v_amp;
        let t_ramp = dv.abs() / slew;
        let (t_ramp, v_end, u_end) = if t_ramp >= h {
            let v_end = self.v_amp + dv.signum() * slew * h;
            (h, v_end, v_end / gain)
        } else {
            (t_ramp, v_target, u_target)
        };
        let m = self.cfg.amplifier.slew_substeps;
        let dt = t_ramp / m as f64;
        if self.sub.dt != dt {
            self.sub = self.lti.discretise(dt);
        }
        let (v0, u0) = (self.v_amp, self.u_eff);
        let mut d_prev = self.drive(u0, self.h, phi);
        for k in 1..=m {
            // Sub-interval end points on the ramp; the last lands exactly on u_end.
            let u_k = if k == m { u_end } else { (v0 + (v_end - v0) * k as f64 / m as f64) / gain };
            self.h = hysteresis_jump(&self.cfg.duhem, self.u_eff, u_k, self.h);
            self.u_eff = u_k;
            let d_k = self.drive(u_k, self.h, phi);
            Self::advance(&mut self.z, n, &self.sub, d_prev, d_k - d_prev);
            d_prev = d_k;
        }
        self.v_amp = v_end;
        let rest = h - t_ramp;
        if rest > 0.0 {
            let disc = if self.full.dt == rest { self.full } else { self.lti.discretise(rest) };
            Self::advance(&mut self.z, n, &disc, d_prev, 0.0);
        }
    }
}

/// `f64::round` (half away from zero) without its libm call, which baseline x86-64 does not
/// inline (two per plant step: 2 % of a tuning run). Exact below 2^52, where the truncation and the
/// fraction are exact; NaN and larger values take `f64::round`.
#[inline]
pub fn round_half_away(x: f64) -> f64 {
    if !(x.abs() < 4_503_599_627_370_496.0) {
        return x.round();
    }
    let t = (x as i64) as f64;
    let f = x - t;
    if f >= 0.5 {
        t + 1.0
    } else if f <= -0.5 {
        t - 1.0
    } else {
        t
    }
}

#[cfg(test)]
#[allow(clippy::field_reassign_with_default)]
mod tests {
    use super::*;
    use crate::duhem::simulate_zoh;

    fn sine_u(k: usize, ts: f64, f: f64) -> f64 {
        4.5 - 4.5 * (2.0 * std::f64::consts::PI * f * k as f64 * ts).cos()
    }

    /// The FMU's step (outputs stored where the caller says) is `step`, and leaves them alone when it
    /// refuses a step.
    #[test]
    fn try_advance_stores_what_step_returns() {
        let mut cfg = PlantConfig::default();
        cfg.flexure.m_load_kg = 0.2;
        let (mut a, mut b) = (Plant::new(cfg.clone()).unwrap(), Plant::new(cfg).unwrap());
        let mut out = PlantOutputs::default();
        for k in 0..2000 {
            let u = sine_u(k, 1e-4, 50.0);
            a.try_advance(u, 0.3, 1e-4, &mut out).unwrap();
            let o = b.step(u, 0.3, 1e-4);
            assert_eq!((out, a.outputs()), (o, o), "step {k}");
        }
        let kept = out;
        for (u, phi, h) in [(f64::NAN, 0.0, 1e-4), (1.0, f64::INFINITY, 1e-4), (1.0, 0.0, 0.0)] {
            assert!(a.try_advance(u, phi, h, &mut out).is_err());
            assert_eq!((out, a.outputs()), (kept, kept));
        }
    }

    #[test]
    fn ideal_plant_equals_closed_form_exactly() {
        let cfg = PlantConfig::default();
        let p = cfg.duhem;
        let mut plant = Plant::new(cfg).unwrap();
        let ts = 1e-4;
        let u: Vec<f64> = (0..5000).map(|k| sine_u(k, ts, 50.0)).collect();
        let xs = simulate_zoh(&p, &u, ts, DuhemState::default());
        // Hand-written closed form of one step as well.
        let (mut x, mut h, mut up) = (0.0f64, 0.0f64, 0.0f64);
        for (k, &uk) in u.iter().enumerate() {
            assert_eq!(plant.outputs().x, xs[k]);
            assert_eq!(plant.outputs().x_true, x);
            let o = plant.step(uk, 0.0, ts);
            h = hysteresis_jump(&p, up, uk, h);
            up = uk;
            let e = (p.a0 * ts).exp();
            let drive = p.a1 * uk + p.a2 * h;
            let closed = e * x + (e - 1.0) / p.a0 * drive;
            assert!((o.x - closed).abs() < 1e-12, "{} vs {closed}", o.x);
            x = o.x;
            assert_eq!(o.h, h);
            assert_eq!(o.v_amp, 15.0 * uk);
        }
    }

    #[test]
    fn payload_set_before_the_first_step_equals_a_plant_built_with_it() {
        let mut cfg = PlantConfig::default();
        cfg.flexure.enabled = true;
        let mut loaded = cfg.clone();
        loaded.flexure.m_load_kg = 0.3;
        let mut a = Plant::new(cfg.clone()).unwrap();
        let mut b = Plant::new(loaded).unwrap();
        a.set_payload(0.3).unwrap();
        for k in 0..2000 {
            let u = sine_u(k, 1e-4, 50.0);
            assert_eq!(a.step(u, 0.0, 1e-4), b.step(u, 0.0, 1e-4), "step {k}");
        }
        // Mid-run: the state carries over, the mode changes (the loaded one rings slower).
        let mut c = Plant::new(cfg).unwrap();
        for k in 0..1000 {
            c.step(sine_u(k, 1e-4, 50.0), 0.0, 1e-4);
        }
        let before = c.outputs();
        c.set_payload(0.5).unwrap();
        assert_eq!(c.outputs(), before);
        assert!((c.config().flexure.f_n_hz() - 1500.0 / 2f64.sqrt()).abs() < 1e-9);
        assert!(c.set_payload(-1.0).unwrap_err().contains("m_load"));
        assert!(c.set_payload(f64::NAN).is_err());
    }

    #[test]
    fn phi_enters_the_drive() {
        let mut a = Plant::new(PlantConfig::default()).unwrap();
        let o = a.step(0.0, 100.0, 1e-4);
        let ls = LinearStep::new(-2000.0, 1e-4);
        assert_eq!(o.x, ls.advance(0.0, 100.0));
    }

    #[test]
    fn flexure_dc_gain_and_frequency_shift() {
        for m_load in [0.0, 0.3] {
            let mut cfg = PlantConfig::default();
            cfg.flexure.enabled = true;
            cfg.flexure.m_load_kg = m_load;
            cfg.flexure.zeta = 0.05;
            let f_n = cfg.flexure.f_n_hz();
            assert!((f_n - 1500.0 / (1.0 + m_load / 0.5f64).sqrt()).abs() < 1e-9);
            // Step response settles with unity DC gain: y -> x -> the static map.
            let mut plant = Plant::new(cfg.clone()).unwrap();
            let ts = 1e-4;
            let mut ys = Vec::new();
            for _ in 0..2_000 {
                ys.push(plant.step(5.0, 0.0, ts).x_true);
            }
            // DC: x settles to the static map; y to x.
            let x_dc = cfg.duhem.static_x(5.0, plant.outputs().h).unwrap();
            assert!((ys.last().unwrap() - x_dc).abs() < 1e-6 * x_dc.abs());
            assert!((plant.z[0] - x_dc).abs() < 1e-6 * x_dc.abs());
            // Free ringing from y(0) = 1 with x held at 0 (u = h = 0): the closed form
            // y = e^{-zeta w t} (cos wd t + zeta w/wd sin wd t) with the loaded w.
            let mut plant = Plant::new(cfg.clone()).unwrap();
            plant.z[1] = 1.0;
            let w = 2.0 * std::f64::consts::PI * f_n;
            let wd = w * (1.0 - 0.05f64 * 0.05).sqrt();
            for k in 1..=100 {
                let t = k as f64 * 1e-4;
                let y = plant.step(0.0, 0.0, 1e-4).x_true;
                let closed = (-0.05 * w * t).exp() * ((wd * t).cos() + 0.05 * w / wd * (wd * t).sin());
                assert!((y - closed).abs() < 1e-12, "t {t}: {y} vs {closed}");
            }
        }
    }

    #[test]
    fn flexure_discretisation_matches_fine_steps() {
        // Exactness of the ZOH discretisation: one step of h equals 100 steps of h/100 for the
        // same held input (x and the flexure states).
        let mut cfg = PlantConfig::default();
        cfg.flexure.enabled = true;
        let mut a = Plant::new(cfg.clone()).unwrap();
        let mut b = Plant::new(cfg).unwrap();
        for k in 0..50 {
            let u = sine_u(k, 1e-4, 100.0);
            a.step(u, 3.0, 1e-4);
            for _ in 0..100 {
                b.step(u, 3.0, 1e-6);
            }
        }
        for i in 0..3 {
            assert!((a.z[i] - b.z[i]).abs() < 1e-9 * (1.0 + a.z[i].abs()), "state {i}");
        }
    }

    #[test]
    fn expm_matches_closed_forms() {
        // Damped oscillator [[0,1],[-w^2,-2 zeta w]] t.
        let (w, zeta, t): (f64, f64, f64) = (9000.0, 0.3, 3e-4);
        let mut m = [[0.0; MMAX]; MMAX];
        m[0][1] = t;
        m[1][0] = -w * w * t;
        m[1][1] = -2.0 * zeta * w * t;
        let e = expm(&m, 2);
        let wd = w * (1.0 - zeta * zeta).sqrt();
        let decay = (-zeta * w * t).exp();
        let e00 = decay * ((wd * t).cos() + zeta * w / wd * (wd * t).sin());
        let e01 = decay * (wd * t).sin() / wd;
        assert!((e[0][0] - e00).abs() < 1e-13);
        assert!((e[0][1] - e01).abs() < 1e-17);
    }

    #[test]
    fn round_half_away_is_f64_round() {
        let mut r = crate::rng::Rng::new(7);
        let edge = [0.5, -0.5, 1.5, 2.5, -2.5, 0.49999999999999994, -0.49999999999999994, 4503599627370495.5];
        let random = (0..100_000).map(|i| (r.uniform() - 0.5) * 10f64.powi(i % 18));
        for x in edge.into_iter().chain(random).chain([f64::NAN, 1e300, -1e17, 0.0, -0.0]) {
            let (a, b) = (round_half_away(x), x.round());
            assert!(a == b || (a.is_nan() && b.is_nan()), "{x}: {a} vs {b}");
        }
    }

    #[test]
    fn quantiser() {
        let q = QuantizerConfig { enabled: true, bits: 12, min: 0.0, max: 10.0 };
        let lsb = 10.0 / 4096.0;
        assert_eq!(q.lsb(), lsb);
        assert_eq!(q.apply(0.0), 0.0);
        assert_eq!(q.apply(-3.0), 0.0);
        assert_eq!(q.apply(10.0), 4095.0 * lsb);
        assert_eq!(q.apply(0.6 * lsb), lsb);
        assert_eq!(q.apply(0.4 * lsb), 0.0);
        for v in [0.1, 1.234_567, 5.0, 9.99] {
            let y = q.apply(v);
            assert!((y - v).abs() <= 0.5 * lsb + 1e-15);
            assert_eq!(q.apply(y), y, "idempotent");
        }
        let off = QuantizerConfig { enabled: false, ..q };
        assert_eq!(off.apply(1.234_567), 1.234_567);
    }

    #[test]
    fn dac_and_adc_quantise_the_plant() {
        let mut cfg = PlantConfig::default();
        cfg.dac.enabled = true;
        cfg.dac.bits = 12;
        cfg.adc.enabled = true;
        cfg.adc.bits = 12;
        let mut plant = Plant::new(cfg.clone()).unwrap();
        let o = plant.step(1.2345, 0.0, 1e-4);
        assert_eq!(o.v_amp, 15.0 * cfg.dac.apply(1.2345));
        let lsb = cfg.adc.lsb();
        let code = (o.x - cfg.adc.min) / lsb;
        assert!((code - code.round()).abs() < 1e-9);
        assert!((o.x - o.x_true).abs() <= 0.5 * lsb + 1e-12);
    }

    #[test]
    fn noise_rms_and_determinism() {
        let mut cfg = PlantConfig::default();
        cfg.noise.rms_nm = 4.0;
        cfg.noise.seed = 123;
        let run = |cfg: &PlantConfig| {
            let mut p = Plant::new(cfg.clone()).unwrap();
            (0..40_000)
                .map(|_| {
                    let o = p.step(2.0, 0.0, 1e-4);
                    o.x - o.x_true
                })
                .collect::<Vec<f64>>()
        };
        let a = run(&cfg);
        let b = run(&cfg);
        assert_eq!(a, b);
        let rms_nm = 1e3 * (a.iter().map(|e| e * e).sum::<f64>() / a.len() as f64).sqrt();
        // Standard error of an RMS from 40k samples is 0.35 %.
        assert!((rms_nm - 4.0).abs() < 0.08, "rms {rms_nm} nm");
        cfg.noise.seed = 124;
        assert_ne!(run(&cfg), a);
    }

    #[test]
    fn save_restore_bit_identical() {
        let mut cfg = PlantConfig::default();
        cfg.flexure.enabled = true;
        cfg.noise.rms_nm = 3.0;
        cfg.adc.enabled = true;
        cfg.amplifier.saturation = true;
        cfg.amplifier.slew_v_per_s = 2.8e4;
        let mut p = Plant::new(cfg).unwrap();
        for k in 0..777 {
            p.step(sine_u(k, 1e-4, 100.0), 0.0, 1e-4);
        }
        let json = serde_json::to_string(&p).unwrap();
        let mut q: Plant = serde_json::from_str(&json).unwrap();
        assert_eq!(p, q);
        for k in 777..2000 {
            let u = sine_u(k, 1e-4, 100.0);
            let (a, b) = (p.step(u, 0.0, 1e-4), q.step(u, 0.0, 1e-4));
            assert_eq!(a.x.to_bits(), b.x.to_bits());
            assert_eq!(a.x_true.to_bits(), b.x_true.to_bits());
            assert_eq!(a.h.to_bits(), b.h.to_bits());
        }
        // A clone continues identically too (FMU get/set state).
        let mut c = p.clone();
        assert_eq!(p.step(3.0, 0.0, 1e-4), c.step(3.0, 0.0, 1e-4));
    }

    #[test]
    fn saturation_clamps_voltage_and_effective_input() {
        let mut cfg = PlantConfig::default();
        cfg.amplifier.saturation = true;
        let mut sat = Plant::new(cfg.clone()).unwrap();
        let mut ideal = Plant::new(PlantConfig::default()).unwrap();
        let o = sat.step(12.0, 0.0, 1e-4);
        let r = ideal.step(10.0, 0.0, 1e-4);
        assert_eq!(o.v_amp, 150.0);
        assert!((o.x - r.x).abs() < 1e-12);
        assert!((o.h - r.h).abs() < 1e-15);
        let o = sat.step(-1.0, 0.0, 1e-4);
        assert_eq!(o.v_amp, 0.0);
    }

    #[test]
    fn slew_ramp_limits_voltage_and_converges() {
        let mut cfg = PlantConfig::default();
        cfg.amplifier.slew_v_per_s = 2.8e4; // 2.8 V per 100 µs step
        let mut p = Plant::new(cfg.clone()).unwrap();
        let o = p.step(9.0, 0.0, 1e-4);
        assert!((o.v_amp - 2.8).abs() < 1e-12);
        // h along a ramp equals the jump to its end (rate independence).
        let h_jump = hysteresis_jump(&cfg.duhem, 0.0, 2.8 / 15.0, 0.0);
        assert!((o.h - h_jump).abs() < 1e-14);
        for _ in 0..100 {
            p.step(9.0, 0.0, 1e-4);
        }
        assert_eq!(p.outputs().v_amp, 135.0);
        // After the ramp the stage settles where the ideal one does.
        let mut ideal = Plant::new(PlantConfig::default()).unwrap();
        for _ in 0..200 {
            ideal.step(9.0, 0.0, 1e-4);
        }
        for _ in 0..99 {
            p.step(9.0, 0.0, 1e-4);
        }
        assert!((p.outputs().x - ideal.outputs().x).abs() < 1e-9);
    }

    #[test]
    fn slew_substeps_converge() {
        // Halving the sub-interval shrinks the error about 4x (second order) towards a fine reference.
        let run = |m: u32| {
            let mut cfg = PlantConfig::default();
            cfg.amplifier.slew_v_per_s = 1e4;
            cfg.amplifier.slew_substeps = m;
            let mut p = Plant::new(cfg).unwrap();
            p.step(9.0, 0.0, 1e-4);
            p.step(9.0, 0.0, 1e-4);
            p.outputs().x
        };
        let reference = run(512);
        let e4 = (run(4) - reference).abs();
        let e8 = (run(8) - reference).abs();
        assert!(e8 < e4 / 3.0 && e8 < 1e-4, "e4 {e4} e8 {e8}");
    }

    #[test]
    fn third_order_matches_duhem_at_low_frequency() {
        let mut cfg = PlantConfig::default();
        cfg.model = PlantModel::ThirdOrder;
        let mut third = Plant::new(cfg.clone()).unwrap();
        let mut first = Plant::new(PlantConfig::default()).unwrap();
        let ts = 1e-4;
        let mut max_diff: f64 = 0.0;
        for k in 0..10_000 {
            let u = sine_u(k, ts, 1.0);
            let a = third.step(u, 0.0, ts);
            let b = first.step(u, 0.0, ts);
            max_diff = max_diff.max((a.x - b.x).abs());
        }
        // The extra terms tau2 x'' + tau3 x''' are ~ tau2 w x ~ 1e-4 x at 1 Hz; step transients more.
        assert!(max_diff < 0.05, "max diff {max_diff} µm");
        // Same DC point.
        for _ in 0..500 {
            third.step(6.0, 0.0, ts);
            first.step(6.0, 0.0, ts);
        }
        assert!((third.outputs().x - first.outputs().x).abs() < 1e-8);
    }

    #[test]
    fn bad_config_and_input_are_errors() {
        let mut cfg = PlantConfig::default();
        cfg.amplifier.gain = 0.0;
        assert!(Plant::new(cfg).unwrap_err().contains("gain"));
        let mut cfg = PlantConfig::default();
        cfg.flexure.enabled = true;
        cfg.flexure.m_eff_kg = 0.0;
        assert!(Plant::new(cfg).unwrap_err().contains("m_eff"));
        let mut cfg = PlantConfig::default();
        cfg.adc.enabled = true;
        cfg.adc.bits = 0;
        assert!(Plant::new(cfg).unwrap_err().contains("ADC"));
        let mut cfg = PlantConfig::default();
        cfg.noise.rms_nm = -1.0;
        assert!(Plant::new(cfg).unwrap_err().contains("noise"));
        let mut p = Plant::new(PlantConfig::default()).unwrap();
        let before = p.clone();
        assert!(p.try_step(f64::NAN, 0.0, 1e-4).unwrap_err().contains('u'));
        assert!(p.try_step(1.0, 0.0, 0.0).unwrap_err().contains("step size"));
        assert_eq!(p.step(1.0, f64::INFINITY, 1e-4), before.outputs());
        assert_eq!(p, before);
        // Overflow is refused, the state kept.
        let mut cfg = PlantConfig::default();
        cfg.duhem.a0 = 1e6;
        let mut p = Plant::new(cfg).unwrap();
        let mut err = None;
        for _ in 0..100 {
            if let Err(e) = p.try_step(1.0, 0.0, 1e-2) {
                err = Some(e);
                break;
            }
        }
        assert!(err.unwrap().contains("overflow"));
        assert!(p.outputs().x.is_finite());
    }

    #[test]
    fn config_serde_defaults_and_typos() {
        let cfg: PlantConfig = serde_json::from_str(r#"{"flexure": {"enabled": true, "m_load_kg": 0.1}}"#).unwrap();
        assert!(cfg.flexure.enabled);
        assert_eq!(cfg.flexure.f_n0_hz, 1500.0);
        assert_eq!(cfg.duhem, DuhemParams::nominal());
        assert!(serde_json::from_str::<PlantConfig>(r#"{"flexur": {}}"#).is_err());
    }

    #[test]
    fn initial_state_is_used() {
        let mut cfg = PlantConfig::default();
        cfg.initial = InitialState { x0: 10.0, h0: 1.0, u0: 2.0 };
        let mut p = Plant::new(cfg.clone()).unwrap();
        assert_eq!(p.outputs().x, 10.0);
        assert_eq!(p.outputs().v_amp, 30.0);
        // Holding u0 keeps h; x moves towards the static map only.
        let o = p.step(2.0, 0.0, 1e-4);
        assert_eq!(o.h, 1.0);
        let ls = LinearStep::new(-2000.0, 1e-4);
        assert_eq!(o.x, ls.advance(10.0, 6140.0 * 2.0 + 3380.0));
    }

    /// Release-mode micro-benchmark (prints, asserts nothing about time):
    /// `cargo test -p piezo-models --release --lib plant::tests::bench_step -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn bench_step() {
        let cases: [(&str, PlantConfig); 3] = [
            ("ideal", PlantConfig::default()),
            ("flexure+noise+adc+dac", {
                let mut c = PlantConfig::default();
                c.flexure.enabled = true;
                c.noise.rms_nm = 4.0;
                c.adc.enabled = true;
                c.dac.enabled = true;
                c
            }),
            ("third-order+flexure", {
                let mut c = PlantConfig::default();
                c.model = PlantModel::ThirdOrder;
                c.flexure.enabled = true;
                c
            }),
        ];
        let n = 2_000_000;
        let us: Vec<f64> = (0..1000).map(|k| sine_u(k, 1e-4, 10.0)).collect();
        for (name, cfg) in cases {
            let mut p = Plant::new(cfg).unwrap();
            let t = std::time::Instant::now();
            let mut acc = 0.0;
            for k in 0..n {
                acc += p.step(std::hint::black_box(us[k % 1000]), 0.0, 1e-4).x;
            }
            let ns = t.elapsed().as_nanos() as f64 / n as f64;
            println!("plant step [{name}]: {ns:.1} ns (checksum {acc:.3})");
        }
        let p = DuhemParams::nominal();
        let t = std::time::Instant::now();
        let mut h = 0.0;
        for k in 0..n {
            h = hysteresis_jump(&p, us[k % 1000], us[(k + 1) % 1000], std::hint::black_box(h));
        }
        let ns = t.elapsed().as_nanos() as f64 / n as f64;
        println!("hysteresis_jump: {ns:.1} ns (checksum {h:.3})");
    }
}
