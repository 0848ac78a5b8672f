//! The FMUs behind the loop's two interfaces: the plant FMU as a [`PlantSim`] (u in, x out) and the
//! controller FMU as a [`ControllerStep`] (x_ref, dx_ref, x_meas in; u, e, sigma, h_hat, u1, u2
//! out). Also the pure models behind the same interfaces, for the emulator without an FMU and for
//! the direct (no-FMI) comparison.
use std::path::Path;

use anyhow::Context;

use crate::closed_loop::{ControllerOutput, ControllerStep};
use crate::endpoint::PlantSim;
use crate::fmu::{Fmu, Instance, LoadOptions, Value};

fn vr(fmu: &Fmu, name: &str) -> anyhow::Result<u32> {
    Ok(fmu.variable(name).with_context(|| format!("{}: needs a variable `{name}`", fmu.path().display()))?.vr)
}

/// Load, instantiate and initialise an FMU with parameter overrides (name, value).
pub fn instantiate_initialized(path: &Path, name: &str, params: &[(String, f64)], t0: f64) -> anyhow::Result<Instance> {
    let fmu = Fmu::load(path, &LoadOptions::default()).with_context(|| format!("loading {}", path.display()))?;
    let mut inst = fmu.instantiate(name)?;
    inst.setup_experiment(None, t0, None)?;
    for (n, v) in params {
        let var = fmu.variable(n)?;
        let value = match var.ty {
            crate::fmu::VarType::Integer | crate::fmu::VarType::Enumeration => Value::Integer(*v as i32),
            crate::fmu::VarType::Boolean => Value::Boolean(*v != 0.0),
            _ => Value::Real(*v),
        };
        inst.set_value(var.vr, value).with_context(|| format!("setting {n} = {v}"))?;
    }
    inst.enter_initialization_mode()?;
    inst.exit_initialization_mode()?;
    Ok(inst)
}

/// The plant FMU (PiezoStage: input `u` V, output `x` µm) as a [`PlantSim`].
pub struct FmuPlant {
    inst: Instance,
    vr_u: [u32; 1],
    vr_x: [u32; 1],
}

impl FmuPlant {
    /// Wrap an initialised instance (after fmi2ExitInitializationMode).
    pub fn new(inst: Instance) -> anyhow::Result<FmuPlant> {
        let vr_u = vr(inst.fmu(), "u")?;
        let vr_x = vr(inst.fmu(), "x")?;
        Ok(FmuPlant { inst, vr_u: [vr_u], vr_x: [vr_x] })
    }
    pub fn instance_mut(&mut self) -> &mut Instance {
        &mut self.inst
    }
}

impl PlantSim for FmuPlant {
    fn x(&mut self) -> Result<f64, String> {
        let mut x = [0.0];
        self.inst.get_real(&self.vr_x, &mut x).map_err(|e| e.to_string())?;
        Ok(x[0])
    }
    fn step(&mut self, t: f64, h: f64, u: f64) -> Result<(), String> {
        self.inst.set_real(&self.vr_u, &[u]).map_err(|e| e.to_string())?;
        self.inst.do_step(t, h).map_err(|e| e.to_string())
    }
}

impl Drop for FmuPlant {
    fn drop(&mut self) {
        let _ = self.inst.terminate();
    }
}

/// The controller FMU (StageController) as a [`ControllerStep`]. Diagnostics the FMU does not
/// have are NaN; `u` is required.
pub struct FmuController {
    inst: Instance,
    vr_in: [u32; 3],
    vr_out: Vec<u32>,
    /// Position in ControllerOutput order (u, e, sigma, h_hat, u1, u2) of each of vr_out.
    slots: Vec<usize>,
    buf: Vec<f64>,
}

impl FmuController {
    pub fn new(inst: Instance) -> anyhow::Result<FmuController> {
        let f = inst.fmu();
        let vr_in = [vr(f, "x_ref")?, vr(f, "dx_ref")?, vr(f, "x_meas")?];
        let mut vr_out = vec![vr(f, "u")?];
        let mut slots = vec![0];
        for (i, n) in ["e", "sigma", "h_hat", "u1", "u2"].iter().enumerate() {
            if let Ok(v) = f.variable(n) {
                vr_out.push(v.vr);
                slots.push(i + 1);
            }
        }
        let buf = vec![0.0; vr_out.len()];
        Ok(FmuController { inst, vr_in, vr_out, slots, buf })
    }
    pub fn instance_mut(&mut self) -> &mut Instance {
        &mut self.inst
    }
}

impl ControllerStep for FmuController {
    fn step(&mut self, t: f64, ts: f64, x_ref: f64, dx_ref: f64, x_meas: f64) -> Result<ControllerOutput, String> {
        self.inst.set_real(&self.vr_in, &[x_ref, dx_ref, x_meas]).map_err(|e| e.to_string())?;
        self.inst.do_step(t, ts).map_err(|e| e.to_string())?;
        self.inst.get_real(&self.vr_out, &mut self.buf).map_err(|e| e.to_string())?;
        let mut o = [f64::NAN; 6];
        for (s, v) in self.slots.iter().zip(&self.buf) {
            o[*s] = *v;
        }
        Ok(ControllerOutput { u: o[0], e: o[1], sigma: o[2], h_hat: o[3], u1: o[4], u2: o[5] })
    }
}

impl Drop for FmuController {
    fn drop(&mut self) {
        let _ = self.inst.terminate();
    }
}

/// The pure controller of piezo-models as a [`ControllerStep`] (no FMI layer).
pub struct ModelController(pub piezo_models::control::Controller);

impl ControllerStep for ModelController {
    fn step(&mut self, _t: f64, _ts: f64, x_ref: f64, dx_ref: f64, x_meas: f64) -> Result<ControllerOutput, String> {
        let o = self.0.step(&piezo_models::control::ControllerInputs { x_ref, dx_ref, x_meas });
        Ok(ControllerOutput { u: o.u, e: o.e, sigma: o.sigma, h_hat: o.h_hat, u1: o.u1, u2: o.u2 })
    }
}

/// The pure plant model of piezo-models as a [`PlantSim`].
pub use super::emulator::ModelPlant;

/// Open the plant for the emulator: the plant FMU if given, else the pure nominal model.
pub fn open_plant(fmu: Option<&Path>, params: &[(String, f64)], t0: f64) -> anyhow::Result<Box<dyn PlantSim + Send>> {
    match fmu {
        Some(p) => Ok(Box::new(FmuPlant::new(instantiate_initialized(p, "plant", params, t0)?)?)),
        None if !params.is_empty() => {
            anyhow::bail!("plant parameters ({} ...) need a plant FMU; the pure model has none", params[0].0)
        }
        None => Ok(Box::new(ModelPlant(
            piezo_models::plant::Plant::new(piezo_models::plant::PlantConfig::default()).map_err(anyhow::Error::msg)?,
        ))),
    }
}
