//! StageController: PID, SMC and FOSMC (paper eqs. 19-22, 44, 45) as an FMI 2.0 Co-Simulation FMU.
//!
//! Control laws: `piezo_models::control`. This file is the variable table and its mapping onto
//! `ControllerConfig`. One control update per fmi2DoStep, computed from the inputs at the step's start
//! and held over the step; the sample time is the communication step size.
#![allow(non_snake_case)] // the library is named after its modelIdentifier, as FMI requires
use fmi_export::{units, EnumType, Model, ModelError, ModelInfo, ModelResult, Unit, VarType, Variability, Variable};
use piezo_models::control::{
    Algorithm, Controller, ControllerConfig, ControllerInputs, ControllerOutputs, PidForm, SurfaceForm,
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
    pub const ALGORITHM: u32 = 20;
    pub const U_MIN: u32 = 21;
    pub const U_MAX: u32 = 22;
    pub const KP: u32 = 30;
    pub const KI: u32 = 31;
    pub const KD: u32 = 32;
    pub const PID_FORM: u32 = 33;
    pub const SMC_LAMBDA: u32 = 40;
    pub const SMC_ETA: u32 = 41;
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
    pub const A0: u32 = 70;
    pub const A1: u32 = 71;
    pub const A2: u32 = 72;
    pub const ALPHA: u32 = 73;
    pub const F0: u32 = 80; // f0..f7 = 80..87
    pub const G0: u32 = 90; // g0..g7 = 90..97
    pub const U_INIT: u32 = 100;
    pub const H_INIT: u32 = 101;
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
    Variable::output("u2", vr::U2).unit("um/s").no_feedthrough().describe("FOSMC: reaching law u2 of eq. 21; SMC: a1 eta sgn(sigma); PID: D part (V)"),
    enum_par!("algorithm", vr::ALGORITHM, "Algorithm", 3.0, "Control law: PID (eq. 44), SMC (eq. 45), FOSMC (eqs. 19-22)"),
    par!("u_min", vr::U_MIN, 0.0, "V", "Lower output limit"),
    par!("u_max", vr::U_MAX, 10.0, "V", "Upper output limit"),
    par!("kp", vr::KP, 0.5030, "V/um", "PID proportional gain (Table 1)"),
    par!("ki", vr::KI, 1.1358, "V/um", "PID integral gain (Table 1; per sample in the PerSample form, 1/s x V/um in Continuous)"),
    par!("kd", vr::KD, 0.0015, "V/um", "PID derivative gain (Table 1; per sample in the PerSample form, s x V/um in Continuous)"),
    enum_par!("pid_form", vr::PID_FORM, "PidForm", 1.0, "Discretisation of eq. 44 (NOTES.md item 11)"),
    par!("smc_lambda", vr::SMC_LAMBDA, 2500.0, "1/s", "SMC lambda, sigma = e + lambda int e (Table 1)"),
    par!("smc_eta", vr::SMC_ETA, 0.225, "V", "SMC switching gain eta (Table 1)"),
    par!("lambda", vr::LAMBDA, 10.0, "1", "FOSMC lambda. Default 10 with the fractional-PI surface; Table 1's 2000 diverges with the literal surface (NOTES.md item 8)"),
    par!("r", vr::R, 0.6, "1", "Fractional order r, 0 < r < 1 (Table 1)"),
    par!("eps1", vr::EPS1, 2.1, "1", "Two-power reaching law exponent eps1 > 1 (Table 1)"),
    par!("eps2", vr::EPS2, 0.9, "1", "Two-power reaching law exponent 0 < eps2 < 1 (Table 1)"),
    par!("delta1", vr::DELTA1, 0.1, "um", "Fal boundary layer of the eps1 term (Table 1)"),
    par!("delta2", vr::DELTA2, 0.01, "um", "Fal boundary layer of the eps2 term (Table 1)"),
    par!("k1", vr::K1, 400.0, "um/s", "Reaching law gain k1 (Table 1)"),
    par!("k2", vr::K2, 300.0, "um/s", "Reaching law gain k2 (Table 1)"),
    par!("wL", vr::W_L, 1.0, "rad/s", "Oustaloup lower band edge (eq. 14)"),
    par!("wH", vr::W_H, 1000.0, "rad/s", "Oustaloup upper band edge (eq. 14)"),
    Variable::fixed("N", vr::N, VarType::Integer, 1.0).min(1.0).max(20.0).describe("Oustaloup order: 2N+1 pole-zero pairs (eq. 13)"),
    enum_par!("gain_convention", vr::GAIN_CONVENTION, "OustaloupGain", 2.0, "Constant of eq. 13 (NOTES.md item 7)"),
    enum_par!("surface", vr::SURFACE, "Surface", 2.0, "FOSMC sliding surface (NOTES.md item 8)"),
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
];

const ENUMS: &[EnumType] = &[
    EnumType { name: "Algorithm", items: &[("PID", 1, "eq. 44"), ("SMC", 2, "eq. 45"), ("FOSMC", 3, "eqs. 19-22")] },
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
<li><b>SMC</b> (eq. 45): u = (dx_d - a0 x - a2 h_hat + lambda e)/a1 + eta sgn(sigma), sigma = e + lambda int e.</li>
<li><b>PID</b> (eq. 44), per-sample or continuous discretisation, with anti-windup at the clamp.</li>
</ul>
<p>h_hat is an internal Duhem observer (eq. 7) driven by the controller's own clamped output. Because h_hat
depends on the new u, a1 u + a2 h_hat(u) = v is solved for u by safeguarded Newton iterations.</p>
<p>Non-finite inputs are rejected: the previous output is held (outputs are never NaN). The output is clamped
to [u_min, u_max] (default 0-10 V).</p>
"#;

pub const INFO: ModelInfo = ModelInfo {
    model_name: "StageController",
    model_identifier: "StageController",
    guid: "{3f9d1c27-8a4e-4b6f-a2d5-7e0c9b1f6a38}",
    description: "Tracking controller for a piezo nanopositioning stage: PID, SMC or fractional-order SMC (Xu et al.)",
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
}

impl StageController {
    fmi_export::real_fields! { s;
        vr::X_REF => s.inp.x_ref, vr::DX_REF => s.inp.dx_ref, vr::X_MEAS => s.inp.x_meas,
        vr::U => s.out.u, vr::E => s.out.e, vr::SIGMA => s.out.sigma, vr::H_HAT => s.out.h_hat,
        vr::U1 => s.out.u1, vr::U2 => s.out.u2,
        vr::U_MIN => s.cfg.u_min, vr::U_MAX => s.cfg.u_max,
        vr::KP => s.cfg.kp, vr::KI => s.cfg.ki, vr::KD => s.cfg.kd,
        vr::SMC_LAMBDA => s.cfg.smc_lambda, vr::SMC_ETA => s.cfg.smc_eta,
        vr::LAMBDA => s.cfg.fosmc_lambda, vr::R => s.cfg.r, vr::EPS1 => s.cfg.eps1, vr::EPS2 => s.cfg.eps2,
        vr::DELTA1 => s.cfg.delta1, vr::DELTA2 => s.cfg.delta2, vr::K1 => s.cfg.k1, vr::K2 => s.cfg.k2,
        vr::W_L => s.cfg.w_low, vr::W_H => s.cfg.w_high,
        vr::A0 => s.cfg.model.a0, vr::A1 => s.cfg.model.a1, vr::A2 => s.cfg.model.a2, vr::ALPHA => s.cfg.model.alpha,
        vr::F0 => s.cfg.model.f[0], vr::F0 + 1 => s.cfg.model.f[1], vr::F0 + 2 => s.cfg.model.f[2], vr::F0 + 3 => s.cfg.model.f[3],
        vr::F0 + 4 => s.cfg.model.f[4], vr::F0 + 5 => s.cfg.model.f[5], vr::F0 + 6 => s.cfg.model.f[6], vr::F0 + 7 => s.cfg.model.f[7],
        vr::G0 => s.cfg.model.g[0], vr::G0 + 1 => s.cfg.model.g[1], vr::G0 + 2 => s.cfg.model.g[2], vr::G0 + 3 => s.cfg.model.g[3],
        vr::G0 + 4 => s.cfg.model.g[4], vr::G0 + 5 => s.cfg.model.g[5], vr::G0 + 6 => s.cfg.model.g[6], vr::G0 + 7 => s.cfg.model.g[7],
        vr::U_INIT => s.cfg.u_init, vr::H_INIT => s.cfg.h_init,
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
}

impl Model for StageController {
    const INFO: ModelInfo = INFO;
    fmi_export::plain_reals! { StageController;
        vr::X_REF => inp.x_ref, vr::DX_REF => inp.dx_ref, vr::X_MEAS => inp.x_meas,
        vr::U => out.u, vr::E => out.e, vr::SIGMA => out.sigma, vr::H_HAT => out.h_hat, vr::U1 => out.u1, vr::U2 => out.u2,
    }

    fn instantiate(_resources: Option<&Path>) -> ModelResult<Self> {
        let mut m = StageController {
            cfg: ControllerConfig::default(),
            inp: ControllerInputs::default(),
            ctl: None,
            out: ControllerOutputs::default(),
        };
        // Start values come from the table: the one source of truth.
        fmi_export::apply_table_starts(&mut m)?;
        m.out = m.initial_outputs();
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
            _ => 0,
        }
    }

    fn set_integer(&mut self, r: u32, v: i32) -> ModelResult {
        match r {
            vr::ALGORITHM => self.cfg.algorithm = Algorithm::try_from(v)?,
            vr::PID_FORM => self.cfg.pid_form = PidForm::try_from(v)?,
            vr::N if (1..=20).contains(&v) => self.cfg.oustaloup_n = v as usize,
            vr::N => return Err(ModelError::error(format!("N = {v} outside 1..=20"))),
            vr::GAIN_CONVENTION => self.cfg.gain_convention = GainConvention::try_from(v)?,
            vr::SURFACE => self.cfg.surface = SurfaceForm::try_from(v)?,
            _ => return Err(ModelError::error(format!("no Integer variable {r}"))),
        }
        Ok(())
    }

    fn initialize(&mut self, _start_time: f64) -> ModelResult {
        // The sample time is the communication step: start from the default and follow the first step.
        let ctl = Controller::new(self.config(), INFO.default_experiment.2)
            .map_err(|e| ModelError::error(format!("invalid parameters: {e}")))?;
        self.out = ctl.last_outputs();
        self.ctl = Some(ctl);
        Ok(())
    }

    fn do_step(&mut self, _t: f64, h: f64) -> ModelResult {
        let ctl = self.ctl.as_mut().ok_or_else(|| ModelError::error("not initialised"))?;
        if h != ctl.sample_time() {
            ctl.set_sample_time(h).map_err(ModelError::error)?;
        }
        self.out = ctl.step(&self.inp);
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
    fn plain_reals_are_plain() {
        assert_eq!(fmi_export::check_plain_reals::<StageController>(1e-4), Vec::<String>::new());
        assert_eq!(StageController::PLAIN_REALS.len(), 9);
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
        for alg in [1, 2, 3] {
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
            }
        }
    }

    #[test]
    fn bad_enumeration_values_are_rejected() {
        let mut m = StageController::instantiate(None).unwrap();
        assert!(m.set_integer(vr::ALGORITHM, 7).is_err());
        assert!(m.set_integer(vr::N, 0).is_err());
    }
}
