//! The paper suite's stage: the plant options around the controller's model, the run lengths,
//! and the scenario of one run on it. Shared by `harness paper` and the tuner's default training
//! set, which must see the same stage.
use std::path::Path;

use piezo_models::duhem::DuhemParams;
use serde::Serialize;

use super::scenario::Scenario;

/// The plant options of the suite (stated in the report).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageOptions {
    pub flexure: bool,
    pub f_n_hz: f64,
    pub zeta: f64,
    pub m_eff_kg: f64,
    pub noise_rms_nm: f64,
    pub seed: i32,
    pub dac_bits: i32,
    pub adc_bits: i32,
    pub delay_samples: u32,
    /// Plant value = factor x the controller's internal model value.
    pub a1_factor: f64,
    pub a2_factor: f64,
    pub alpha_factor: f64,
}

impl Default for StageOptions {
    fn default() -> Self {
        StageOptions {
            flexure: true,
            f_n_hz: 1500.0,
            zeta: 0.3,
            m_eff_kg: 0.5,
            noise_rms_nm: 4.0,
            seed: 1,
            dac_bits: 16,
            adc_bits: 16,
            delay_samples: 1,
            a1_factor: 0.90,
            a2_factor: 1.10,
            alpha_factor: 1.10,
        }
    }
}

/// Run lengths (s): the first period of the reference is dropped from the metrics (docs/design.md,
/// "MAX % and the metric window"), so a run is one period plus the window.
pub fn duration(frequency_hz: Option<f64>, quick: bool) -> f64 {
    match (frequency_hz, quick) {
        (Some(f), false) if f <= 1.0 => 2.0,
        (Some(f), true) if f <= 1.0 => 1.25,
        (Some(_), false) => 0.5,
        (Some(_), true) => 0.12,
        // The triangle's period is 1.6 s.
        (None, false) => 3.2,
        (None, true) => 2.0,
    }
}

/// The plant FMU parameters of the stage options, around the controller's model `model`.
pub fn stage_scenario_plant(st: &StageOptions, model: &DuhemParams) -> toml::Table {
    let mut p = toml::Table::new();
    p.insert("flexure".into(), st.flexure.into());
    p.insert("f_n".into(), st.f_n_hz.into());
    p.insert("zeta".into(), st.zeta.into());
    p.insert("m_eff".into(), st.m_eff_kg.into());
    p.insert("noise_rms".into(), st.noise_rms_nm.into());
    p.insert("seed".into(), i64::from(st.seed).into());
    p.insert("dac_bits".into(), i64::from(st.dac_bits).into());
    p.insert("adc_bits".into(), i64::from(st.adc_bits).into());
    p.insert("a1".into(), (model.a1 * st.a1_factor).into());
    p.insert("a2".into(), (model.a2 * st.a2_factor).into());
    p.insert("alpha".into(), (model.alpha * st.alpha_factor).into());
    p
}

/// The scenario of a run of `duration` s on the stage `st` (around `model`, carrying `payload_g`),
/// with the FMUs of `fmu_dir`, recording the paper's columns.
pub fn scenario(
    st: &StageOptions,
    fmu_dir: &Path,
    params: Option<&Path>,
    out: &Path,
    model: &DuhemParams,
    duration: f64,
    payload_g: f64,
) -> Scenario {
    let mut s = Scenario::new(duration, out);
    s.fmu.plant = Some(fmu_dir.join("PiezoStage.fmu"));
    s.fmu.controller = Some(fmu_dir.join("StageController.fmu"));
    s.params = params.map(Path::to_path_buf);
    s.delay_samples = st.delay_samples;
    s.payload_g = payload_g;
    s.record = Some(["x_ref", "x_meas", "u", "e", "sigma"].iter().map(|c| c.to_string()).collect());
    s.plant = stage_scenario_plant(st, model);
    s
}
