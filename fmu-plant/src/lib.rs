//! PiezoStage: the piezo nanopositioning stage as an FMI 2.0 Co-Simulation FMU.
//!
//! Physics: `piezo_models::plant` (the Duhem model of eq. 7 with p = 3, q = 2 under a zero-order-hold
//! input, plus optional flexure mode, amplifier, converters and sensor noise). This file is only the
//! variable table and its mapping onto `PlantConfig`; `fmi_export` does the rest.
#![forbid(unsafe_code)] // the C ABI is fmi_export's; only its macro's shims are unsafe
#![allow(non_snake_case)] // the library is named after its modelIdentifier, as FMI requires
use fmi_export::{units, EnumType, Model, ModelError, ModelInfo, ModelResult, VarType, Variable};
use piezo_models::plant::{Plant, PlantConfig, PlantModel, PlantOutputs};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub mod vr {
    pub const U: u32 = 1;
    pub const PHI: u32 = 2;
    pub const X: u32 = 10;
    pub const H: u32 = 11;
    pub const V_AMP: u32 = 12;
    pub const X_TRUE: u32 = 13;
    pub const A0: u32 = 20;
    pub const A1: u32 = 21;
    pub const A2: u32 = 22;
    pub const ALPHA: u32 = 23;
    pub const F0: u32 = 30; // f0..f7 = 30..37
    pub const G0: u32 = 40; // g0..g7 = 40..47
    pub const FLEXURE: u32 = 50;
    pub const F_N: u32 = 51;
    pub const ZETA: u32 = 52;
    pub const M_LOAD: u32 = 53;
    pub const M_EFF: u32 = 54;
    pub const AMP_GAIN: u32 = 60;
    pub const AMP_SATURATION: u32 = 61;
    pub const V_MIN: u32 = 62;
    pub const V_MAX: u32 = 63;
    pub const SLEW_RATE: u32 = 64;
    pub const DAC_BITS: u32 = 70;
    pub const DAC_MIN: u32 = 71;
    pub const DAC_MAX: u32 = 72;
    pub const ADC_BITS: u32 = 73;
    pub const ADC_MIN: u32 = 74;
    pub const ADC_MAX: u32 = 75;
    pub const NOISE_RMS: u32 = 80;
    pub const SEED: u32 = 81;
    pub const X0: u32 = 90;
    pub const H0: u32 = 91;
    pub const U0: u32 = 92;
    pub const MODEL: u32 = 95;
}

macro_rules! coeff {
    ($name:literal, $vr:expr, $start:expr, $unit:literal, $d:literal) => {
        Variable::parameter($name, $vr, $start).variability(fmi_export::Variability::Fixed).unit($unit).describe($d)
    };
}

const PLANT_MODEL: EnumType = EnumType {
    name: "PlantModel",
    items: &[
        ("Duhem", 1, "eq. 7: first-order linear part driven by the Duhem hysteresis"),
        ("ThirdOrder", 2, "corrected eq. 4: third-order electromechanical model (the printed eq. 4 lacks one derivative order in each of its first three terms)"),
    ],
};

/// The variable table: the one source of truth for modelDescription.xml. Start values are the nominal
/// stage of docs/design.md, "The nominal stage" (a test checks they equal `PlantConfig::default()`).
pub const VARIABLES: &[Variable] = &[
    Variable::input("u", vr::U, 0.0)
        .unit("V")
        .describe("Control voltage at the DAC (before the 15x amplifier), held over the step"),
    Variable::input("phi", vr::PHI, 0.0).unit("um/s").describe("Lumped disturbance phi of eq. 7"),
    Variable::output("x", vr::X)
        .unit("um")
        .no_feedthrough()
        .describe("Measured displacement (flexure, ADC and sensor noise applied)"),
    Variable::output("h", vr::H).unit("V").no_feedthrough().describe("Duhem hysteresis state h (eq. 7)"),
    Variable::output("v_amp", vr::V_AMP).unit("V").no_feedthrough().describe("Amplifier output voltage at the stage"),
    Variable::output("x_true", vr::X_TRUE)
        .unit("um")
        .no_feedthrough()
        .describe("True displacement of the platform (before sensor effects)"),
    coeff!("a0", vr::A0, -2000.0, "1/s", "a0 of eq. 7"),
    coeff!("a1", vr::A1, 6140.0, "um/(V.s)", "a1 of eq. 7 (must be non-zero)"),
    coeff!("a2", vr::A2, 3380.0, "um/(V.s)", "a2 of eq. 7"),
    coeff!("alpha", vr::ALPHA, 0.30, "1/V", "alpha of eq. 7"),
    coeff!("f0", vr::F0, -1.975, "V", "f(u) = f0 + f1 u + ... + f7 u^7 (eq. 6)"),
    coeff!("f1", vr::F0 + 1, 0.92, "1", "f1 (eq. 6)"),
    coeff!("f2", vr::F0 + 2, 0.012, "1/V", "f2 (eq. 6)"),
    coeff!("f3", vr::F0 + 3, -0.0002, "1/V2", "f3 (eq. 6)"),
    coeff!("f4", vr::F0 + 4, 0.0, "1/V3", "f4 (eq. 6; 0 for the paper's p = 3)"),
    coeff!("f5", vr::F0 + 5, 0.0, "1/V4", "f5"),
    coeff!("f6", vr::F0 + 6, 0.0, "1/V5", "f6"),
    coeff!("f7", vr::F0 + 7, 0.0, "1/V6", "f7"),
    coeff!("g0", vr::G0, 0.28, "1", "g(u) = g0 + g1 u + ... + g7 u^7 (eq. 6)"),
    coeff!("g1", vr::G0 + 1, 0.010, "1/V", "g1 (eq. 6)"),
    coeff!("g2", vr::G0 + 2, -0.0010, "1/V2", "g2 (eq. 6)"),
    coeff!("g3", vr::G0 + 3, 0.0, "1/V3", "g3 (0 for the paper's q = 2)"),
    coeff!("g4", vr::G0 + 4, 0.0, "1/V4", "g4"),
    coeff!("g5", vr::G0 + 5, 0.0, "1/V5", "g5"),
    coeff!("g6", vr::G0 + 6, 0.0, "1/V6", "g6"),
    coeff!("g7", vr::G0 + 7, 0.0, "1/V7", "g7"),
    Variable::fixed("flexure", vr::FLEXURE, VarType::Boolean, 0.0)
        .describe("Enable the flexure mode (unity DC gain second-order)"),
    coeff!("f_n", vr::F_N, 1500.0, "Hz", "Unloaded natural frequency; loaded: f_n / sqrt(1 + m_load/m_eff)").min(1e-3),
    coeff!("zeta", vr::ZETA, 0.3, "1", "Damping ratio of the flexure mode").min(0.0),
    // Tunable: a weight put on mid-run (a payload step) takes effect from the next step.
    Variable::parameter("m_load", vr::M_LOAD, 0.0)
        .unit("kg")
        .describe("Payload on the stage (tunable: a change mid-run applies from the next step)")
        .min(0.0),
    coeff!("m_eff", vr::M_EFF, 0.5, "kg", "Effective moving mass of the unloaded stage").min(1e-9),
    coeff!("amp_gain", vr::AMP_GAIN, 15.0, "1", "Amplifier gain (stage V per DAC V)"),
    Variable::fixed("amp_saturation", vr::AMP_SATURATION, VarType::Boolean, 0.0)
        .describe("Clamp the amplifier output to [v_min, v_max]"),
    coeff!("v_min", vr::V_MIN, 0.0, "V", "Amplifier output lower limit"),
    coeff!("v_max", vr::V_MAX, 150.0, "V", "Amplifier output upper limit"),
    coeff!(
        "slew_rate",
        vr::SLEW_RATE,
        0.0,
        "V/s",
        "Amplifier slew limit at the stage (0 = off; 100 mA into 3.6 uF is 2.8e4 V/s)"
    )
    .min(0.0),
    Variable::fixed("dac_bits", vr::DAC_BITS, VarType::Integer, 0.0)
        .min(0.0)
        .max(32.0)
        .describe("DAC resolution in bits applied to u (0 = ideal)"),
    coeff!("dac_min", vr::DAC_MIN, 0.0, "V", "DAC range lower end"),
    coeff!("dac_max", vr::DAC_MAX, 10.0, "V", "DAC range upper end"),
    Variable::fixed("adc_bits", vr::ADC_BITS, VarType::Integer, 0.0)
        .min(0.0)
        .max(32.0)
        .describe("Sensor ADC resolution in bits applied to x (0 = ideal)"),
    coeff!("adc_min", vr::ADC_MIN, -40.0, "um", "ADC range lower end, in um"),
    coeff!("adc_max", vr::ADC_MAX, 40.0, "um", "ADC range upper end, in um"),
    coeff!("noise_rms", vr::NOISE_RMS, 0.0, "nm", "Sensor noise, RMS (white Gaussian, one sample per step)").min(0.0),
    Variable::fixed("seed", vr::SEED, VarType::Integer, 1.0).describe("Noise seed: same seed, same noise"),
    coeff!("x0", vr::X0, 0.0, "um", "Initial displacement"),
    coeff!("h0", vr::H0, 0.0, "V", "Initial hysteresis state"),
    coeff!("u0", vr::U0, 0.0, "V", "Input held before the start time"),
    Variable::fixed("model", vr::MODEL, VarType::Enumeration("PlantModel"), 1.0)
        .describe("Linear dynamics: Duhem (eq. 7) or ThirdOrder (eq. 4)"),
];

const DOC: &str = r#"
<h2>Model</h2>
<p>The Duhem model of the paper's eq. 7 (p = 3, q = 2 by default):</p>
<pre>dx/dt = a0 x + a1 u + a2 h + phi
dh/dt = alpha |du/dt| (f(u) - h) + du/dt g(u),   f(u) = sum f_i u^i,  g(u) = sum g_j u^j</pre>
<p><b>Zero-order hold.</b> u is held over each communication step, so du/dt = 0 between communication
points and h changes only across the input's jumps: the FMU integrates dh/du = s alpha (f(u) - h) + g(u)
(s the sign of the jump) exactly across each jump in the u-domain (closed form for polynomial f and g),
then advances x exactly over the step: x(t+h) = e^(a0 h) x + (e^(a0 h) - 1)/a0 (a1 u + a2 h + phi).
The result is exact for a staircase input at any step size.</p>
<p><b>Options</b> (all off by default): a flexure mode with unity DC gain whose natural frequency falls with
payload, f_n / sqrt(1 + m_load/m_eff); the amplifier (gain 15, 0-150 V saturation, slew limit); DAC
quantisation of u and ADC quantisation of x; seeded white sensor noise; initial state; the third-order
electromechanical model of eq. 4, corrected (as printed, each of its first three terms lacks one derivative
order).</p>
<p>Units: x in um, u in V at the DAC (0-10 V before the 15x amplifier), h in V.</p>
"#;

pub const INFO: ModelInfo = ModelInfo {
    model_name: "PiezoStage",
    model_identifier: "PiezoStage",
    guid: "{8c2f6a3e-5d1b-4e7a-9f0c-3b6d2e1a7c45}",
    description: "Piezoelectric nanopositioning stage: Duhem hysteresis model (Xu et al., eq. 7) with optional flexure, amplifier, converters and sensor noise",
    version: env!("CARGO_PKG_VERSION"),
    units: &[
        units::V,
        units::UM,
        units::UM_PER_S,
        units::PER_S,
        units::UM_PER_VS,
        units::PER_V,
        fmi_export::Unit::new("1/V2", -2, -4, 6, 2, 1.0),
        fmi_export::Unit::new("1/V3", -3, -6, 9, 3, 1.0),
        fmi_export::Unit::new("1/V4", -4, -8, 12, 4, 1.0),
        fmi_export::Unit::new("1/V5", -5, -10, 15, 5, 1.0),
        fmi_export::Unit::new("1/V6", -6, -12, 18, 6, 1.0),
        fmi_export::Unit::new("1/V7", -7, -14, 21, 7, 1.0),
        fmi_export::Unit::new("1", 0, 0, 0, 0, 1.0),
        units::HZ,
        units::KG,
        units::V_PER_S,
        units::NM,
    ],
    enumerations: &[PLANT_MODEL],
    log_categories: &[],
    variables: VARIABLES,
    default_experiment: (0.0, 1.0, 1e-4),
    documentation: DOC,
};

#[derive(Clone, Serialize, Deserialize)]
pub struct PiezoStage {
    cfg: PlantConfig,
    dac_bits: u32,
    adc_bits: u32,
    u: f64,
    phi: f64,
    plant: Option<Plant>,
    out: PlantOutputs,
}

impl PiezoStage {
    fmi_export::real_fields! { s;
        vr::U => s.u, vr::PHI => s.phi,
        vr::X => s.out.x, vr::H => s.out.h, vr::V_AMP => s.out.v_amp, vr::X_TRUE => s.out.x_true,
        vr::A0 => s.cfg.duhem.a0, vr::A1 => s.cfg.duhem.a1, vr::A2 => s.cfg.duhem.a2, vr::ALPHA => s.cfg.duhem.alpha,
        vr::F0 => s.cfg.duhem.f[0], vr::F0 + 1 => s.cfg.duhem.f[1], vr::F0 + 2 => s.cfg.duhem.f[2], vr::F0 + 3 => s.cfg.duhem.f[3],
        vr::F0 + 4 => s.cfg.duhem.f[4], vr::F0 + 5 => s.cfg.duhem.f[5], vr::F0 + 6 => s.cfg.duhem.f[6], vr::F0 + 7 => s.cfg.duhem.f[7],
        vr::G0 => s.cfg.duhem.g[0], vr::G0 + 1 => s.cfg.duhem.g[1], vr::G0 + 2 => s.cfg.duhem.g[2], vr::G0 + 3 => s.cfg.duhem.g[3],
        vr::G0 + 4 => s.cfg.duhem.g[4], vr::G0 + 5 => s.cfg.duhem.g[5], vr::G0 + 6 => s.cfg.duhem.g[6], vr::G0 + 7 => s.cfg.duhem.g[7],
        vr::F_N => s.cfg.flexure.f_n0_hz, vr::ZETA => s.cfg.flexure.zeta, vr::M_LOAD => s.cfg.flexure.m_load_kg, vr::M_EFF => s.cfg.flexure.m_eff_kg,
        vr::AMP_GAIN => s.cfg.amplifier.gain, vr::V_MIN => s.cfg.amplifier.v_min, vr::V_MAX => s.cfg.amplifier.v_max,
        vr::SLEW_RATE => s.cfg.amplifier.slew_v_per_s,
        vr::DAC_MIN => s.cfg.dac.min, vr::DAC_MAX => s.cfg.dac.max, vr::ADC_MIN => s.cfg.adc.min, vr::ADC_MAX => s.cfg.adc.max,
        vr::NOISE_RMS => s.cfg.noise.rms_nm,
        vr::X0 => s.cfg.initial.x0, vr::H0 => s.cfg.initial.h0, vr::U0 => s.cfg.initial.u0,
    }

    /// The configuration the plant is built from at initialisation.
    pub fn config(&self) -> PlantConfig {
        let mut cfg = self.cfg.clone();
        cfg.duhem = cfg.duhem.with_orders_from_coefficients();
        // 0 bits means an ideal converter (the config keeps its default resolution, disabled).
        cfg.dac.enabled = self.dac_bits > 0;
        if self.dac_bits > 0 {
            cfg.dac.bits = self.dac_bits;
        }
        cfg.adc.enabled = self.adc_bits > 0;
        if self.adc_bits > 0 {
            cfg.adc.bits = self.adc_bits;
        }
        cfg
    }

    fn initial_outputs(&self) -> PlantOutputs {
        let i = self.cfg.initial;
        PlantOutputs { x: i.x0, x_true: i.x0, h: i.h0, v_amp: i.u0 * self.cfg.amplifier.gain }
    }
}

impl Model for PiezoStage {
    const INFO: ModelInfo = INFO;
    fmi_export::plain_reals! { PiezoStage;
        vr::U => u, vr::PHI => phi, vr::X => out.x, vr::H => out.h, vr::V_AMP => out.v_amp, vr::X_TRUE => out.x_true,
    }

    fn instantiate(_resources: Option<&Path>) -> ModelResult<Self> {
        let mut m = PiezoStage {
            cfg: PlantConfig::default(),
            dac_bits: 0,
            adc_bits: 0,
            u: 0.0,
            phi: 0.0,
            plant: None,
            out: PlantOutputs { x: 0.0, x_true: 0.0, h: 0.0, v_amp: 0.0 },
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
        if let (vr::M_LOAD, Some(p)) = (r, self.plant.as_mut()) {
            p.set_payload(value).map_err(ModelError::error)?;
        }
        let slot = self.real_mut(r).ok_or_else(|| ModelError::error(format!("no Real variable {r}")))?;
        *slot = value;
        if self.plant.is_none() {
            self.out = self.initial_outputs();
        }
        Ok(())
    }

    fn get_integer(&self, r: u32) -> i32 {
        match r {
            vr::DAC_BITS => self.dac_bits as i32,
            vr::ADC_BITS => self.adc_bits as i32,
            vr::SEED => self.cfg.noise.seed as i32,
            vr::MODEL => match self.cfg.model {
                PlantModel::Duhem => 1,
                PlantModel::ThirdOrder => 2,
            },
            _ => 0,
        }
    }

    fn set_integer(&mut self, r: u32, v: i32) -> ModelResult {
        match r {
            vr::DAC_BITS => self.dac_bits = v as u32,
            vr::ADC_BITS => self.adc_bits = v as u32,
            vr::SEED => self.cfg.noise.seed = v as u32 as u64,
            vr::MODEL => self.cfg.model = if v == 2 { PlantModel::ThirdOrder } else { PlantModel::Duhem },
            _ => return Err(ModelError::error(format!("no Integer variable {r}"))),
        }
        Ok(())
    }

    fn get_boolean(&self, r: u32) -> bool {
        match r {
            vr::FLEXURE => self.cfg.flexure.enabled,
            vr::AMP_SATURATION => self.cfg.amplifier.saturation,
            _ => false,
        }
    }

    fn set_boolean(&mut self, r: u32, v: bool) -> ModelResult {
        match r {
            vr::FLEXURE => self.cfg.flexure.enabled = v,
            vr::AMP_SATURATION => self.cfg.amplifier.saturation = v,
            _ => return Err(ModelError::error(format!("no Boolean variable {r}"))),
        }
        Ok(())
    }

    fn initialize(&mut self, _start_time: f64) -> ModelResult {
        let plant = Plant::new(self.config()).map_err(|e| ModelError::error(format!("invalid parameters: {e}")))?;
        self.out = plant.outputs();
        self.plant = Some(plant);
        Ok(())
    }

    fn do_step(&mut self, _t: f64, h: f64) -> ModelResult {
        let plant = self.plant.as_mut().ok_or_else(|| ModelError::error("not initialised"))?;
        plant.try_advance(self.u, self.phi, h, &mut self.out).map_err(ModelError::error)
    }
}

fmi_export::export_fmu!(PiezoStage);

#[cfg(test)]
mod tests {
    use super::*;

    /// The committed modelDescription/PiezoStage.xml must be what the code generates.
    #[test]
    fn model_description_is_up_to_date() {
        fmi_export::xml::assert_committed::<PiezoStage>(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../modelDescription/PiezoStage.xml"
        ));
    }

    #[test]
    fn fmi3_model_description_is_up_to_date() {
        use fmi_export::xml3::{assert_committed3, check_table3, Interface};
        assert_eq!(check_table3(&INFO, None), Vec::<String>::new());
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../modelDescription/fmi3/PiezoStage.xml");
        assert_committed3::<PiezoStage>(path, Interface::CoSimulation);
    }

    #[test]
    fn plain_reals_are_plain() {
        assert_eq!(fmi_export::check_plain_reals::<PiezoStage>(1e-4), Vec::<String>::new());
        assert_eq!(PiezoStage::PLAIN_REALS.len(), 6);
    }

    #[test]
    fn table_is_valid_and_starts_match_the_nominal_stage() {
        assert_eq!(fmi_export::xml::check_table(&INFO), Vec::<String>::new());
        let m = PiezoStage::instantiate(None).unwrap();
        assert_eq!(m.config(), PlantConfig::default(), "table start values drifted from PlantConfig::default()");
    }

    #[test]
    fn steps_match_the_plant_model() {
        let mut m = PiezoStage::instantiate(None).unwrap();
        m.initialize(0.0).unwrap();
        let mut p = Plant::new(PlantConfig::default()).unwrap();
        for k in 0..200 {
            let u = 4.0 + 3.0 * (k as f64 * 0.05).sin();
            m.set_real(vr::U, u).unwrap();
            m.do_step(k as f64 * 1e-4, 1e-4).unwrap();
            let o = p.step(u, 0.0, 1e-4);
            assert_eq!(m.get_real(vr::X).to_bits(), o.x.to_bits());
        }
    }

    #[test]
    fn a_payload_step_mid_run_is_the_plant_models_set_payload() {
        let mut m = PiezoStage::instantiate(None).unwrap();
        m.set_boolean(vr::FLEXURE, true).unwrap();
        m.initialize(0.0).unwrap();
        let mut cfg = PlantConfig::default();
        cfg.flexure.enabled = true;
        let mut p = Plant::new(cfg).unwrap();
        for k in 0..400 {
            if k == 200 {
                m.set_real(vr::M_LOAD, 0.5).unwrap();
                p.set_payload(0.5).unwrap();
            }
            let u = 4.0 + 3.0 * (k as f64 * 0.05).sin();
            m.set_real(vr::U, u).unwrap();
            m.do_step(k as f64 * 1e-4, 1e-4).unwrap();
            let o = p.step(u, 0.0, 1e-4);
            assert_eq!(m.get_real(vr::X).to_bits(), o.x.to_bits(), "step {k}");
        }
        assert_eq!(m.get_real(vr::M_LOAD), 0.5);
        // A negative payload mid-run is refused and changes nothing.
        assert!(m.set_real(vr::M_LOAD, -0.1).unwrap_err().message.contains("m_load"));
        assert_eq!(m.get_real(vr::M_LOAD), 0.5);
    }

    #[test]
    fn invalid_parameters_fail_initialisation_with_a_message() {
        let mut m = PiezoStage::instantiate(None).unwrap();
        m.set_real(vr::A1, 0.0).unwrap();
        let e = m.initialize(0.0).unwrap_err();
        assert!(e.message.contains("a1"), "{}", e.message);
    }
}
