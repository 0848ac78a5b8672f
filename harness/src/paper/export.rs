//! `harness export-ssp`: the paper's 1 Hz FOSMC run as a self-contained SSP 1.0 file (the three
//! FMUs in resources/, parameter values inline), for the harness and for OMSimulator (NOTES.md
//! section 7).
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::fmu::{Fmu, LoadOptions, Value};
use crate::master::{Connection, Experiment};
use crate::ssp::{describe, write_ssp, WriteComponent};

/// Component order of the system: controller, plant, trajectory. In Gauss-Seidel order the
/// trajectory goes last: its outputs after doStep(t, h) are the reference at t + h, so stepping it
/// last hands the controller x_ref(t_k) at step k (first, it would hand it x_ref(t_k+1)).
pub const COMPONENTS: [(&str, &str); 3] =
    [("controller", "StageController"), ("plant", "PiezoStage"), ("trajectory", "TrajectoryGenerator")];

/// The connections of the closed loop.
pub fn connections() -> Vec<Connection> {
    vec![
        Connection::new("controller", "u", "plant", "u"),
        Connection::new("plant", "x", "controller", "x_meas"),
        Connection::new("trajectory", "x_ref", "controller", "x_ref"),
        Connection::new("trajectory", "dx_ref", "controller", "dx_ref"),
    ]
}

/// Write `out` (a .ssp). With `stage`, the plant gets the paper suite's stage options (flexure,
/// noise, converters, mismatch; the computation delay has no place in an SSP and is left out);
/// without, the plant FMU's defaults (the ideal nominal stage).
pub fn export_ssp(out: &Path, fmu_dir: &Path, stage: Option<&super::StageOptions>, stop_time: f64) -> Result<PathBuf> {
    super::ensure_fmus(fmu_dir)?;
    let o = LoadOptions::default();
    let mut comps = Vec::new();
    for (name, id) in COMPONENTS {
        let path = fmu_dir.join(format!("{id}.fmu"));
        let fmu = Fmu::load(&path, &o).with_context(|| format!("loading {}", path.display()))?;
        let mut parameters: Vec<(String, Value)> = Vec::new();
        let mut set = |fmu: &Fmu, n: &str, v: toml::Value| -> Result<()> {
            parameters.push((n.to_string(), crate::scenario::parameter_value(fmu, name, n, &v)?));
            Ok(())
        };
        match name {
            "controller" => set(&fmu, "algorithm", "FOSMC".into())?,
            "trajectory" => {
                set(&fmu, "kind", "Sine".into())?;
                set(&fmu, "amplitude", 18.0.into())?;
                set(&fmu, "frequency", 1.0.into())?;
                set(&fmu, "phase", (-std::f64::consts::FRAC_PI_2).into())?;
                set(&fmu, "offset", 18.0.into())?;
            }
            _ => {
                if let Some(st) = stage {
                    let mut sc = super::stage_scenario_plant(st, &piezo_models::duhem::DuhemParams::nominal());
                    for (n, v) in std::mem::take(&mut sc) {
                        set(&fmu, &n, v)?;
                    }
                }
            }
        }
        comps.push(WriteComponent { name: name.to_string(), fmu, parameters });
    }
    let exp = Experiment::new(0.0, stop_time, 1e-4);
    let ssd = describe("closed_loop", &comps, &connections(), &exp)?;
    let files: Vec<(String, PathBuf)> = comps
        .iter()
        .map(|c| (format!("resources/{}.fmu", c.fmu.model_identifier()), c.fmu.path().to_path_buf()))
        .collect();
    let refs: Vec<(&str, &Path)> = files.iter().map(|(s, p)| (s.as_str(), p.as_path())).collect();
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    write_ssp(out, &ssd, &refs)?;
    Ok(out.to_path_buf())
}
