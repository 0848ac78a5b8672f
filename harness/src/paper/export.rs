//! `harness export-ssp`: a scenario as a self-contained SSP 1.0 file (its FMUs in resources/,
//! parameter values inline, the reference as a TrajectoryGenerator FMU), for the harness and for
//! OMSimulator (docs/design.md, "SSP and OMSimulator"). The harness's own annotation carries the scheme, the time
//! grid and the computation delay, so `harness run` of the SSP is the scenario's run sample for
//! sample; OMSimulator ignores it and runs its own master (Jacobi), which for the paper suite's
//! one sample of delay is the same loop.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::experiment::prepare::trajectory_params;
use crate::experiment::{parameter_value, Part, Prepared};
use crate::fmu::{Fmu, LoadOptions};
use crate::ssp::{describe, write_ssp, WriteComponent};

/// Write `out` (a .ssp) for a prepared scenario. The reference becomes a TrajectoryGenerator
/// (`trajectory_fmu`) when the scenario's is native; one it cannot express is an error.
pub fn export_prepared(p: &Prepared, trajectory_fmu: &Path, out: &Path) -> Result<PathBuf> {
    let mut comps = Vec::new();
    let mut connections = p.connections.clone();
    for (name, part) in &p.parts {
        match part {
            Part::Fmu { fmu, params } => {
                comps.push(WriteComponent { name: name.clone(), fmu: fmu.clone(), parameters: params.clone() })
            }
            Part::Reference(_) => {
                let spec = p.reference_spec.as_ref().context("a native reference without its scenario spec")?;
                let Some(tp) = trajectory_params(spec) else {
                    bail!(
                        "the reference {spec:?} has no TrajectoryGenerator equivalent (a sine, or the complex triangle \
                         with its default vertices): it cannot go into an SSP"
                    );
                };
                let fmu = Fmu::load(trajectory_fmu, &LoadOptions::default())
                    .with_context(|| format!("loading {}", trajectory_fmu.display()))?;
                let mut parameters = Vec::new();
                for (n, v) in tp {
                    parameters.push((n.to_string(), parameter_value(&fmu, name, n, &v)?));
                }
                // SSP names the reference component `trajectory`.
                for c in &mut connections {
                    for end in [&mut c.from, &mut c.to] {
                        if end.0 == *name {
                            end.0 = "trajectory".into();
                        }
                    }
                }
                comps.push(WriteComponent { name: "trajectory".into(), fmu, parameters });
            }
            Part::Inputs(sig) => {
                let names: Vec<&str> = sig.iter().map(|(n, _)| n.as_str()).collect();
                bail!(
                    "the scenario drives {} over time ([plant.inputs]); an SSP has no component for that, so it \
                     cannot be exported",
                    names.join(", ")
                );
            }
        }
    }
    if p.hil.safety != crate::hil::SafetyConfig::default() {
        eprintln!("warning: the scenario's [hil.safety] limits have no place in an SSP; `harness run` of it uses the defaults");
    }
    let ssd = describe("closed_loop", &comps, &connections, &p.experiment, p.scheme)?;
    let files: Vec<(String, PathBuf)> = comps
        .iter()
        .map(|c| (format!("resources/{}.fmu", c.fmu.model_identifier()), c.fmu.path().to_path_buf()))
        .collect();
    let refs: Vec<(&str, &Path)> = files.iter().map(|(s, p)| (s.as_str(), p.as_path())).collect();
    // Through a temporary file and a rename: an existing .ssp is replaced only by a complete one.
    let dir = out.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let tmp = tempfile::Builder::new().prefix(".export-").suffix(".ssp").tempfile_in(dir)?;
    write_ssp(tmp.path(), &ssd, &refs)?;
    crate::util::persist(tmp, out)?;
    Ok(out.to_path_buf())
}

/// The paper suite's 1 Hz FOSMC run as a scenario (with the suite's stage, or the ideal nominal
/// one), the default of `harness export-ssp`.
pub fn paper_fosmc_scenario(
    fmu_dir: &Path,
    stage: Option<&super::StageOptions>,
    stop_time: f64,
) -> crate::experiment::Scenario {
    let mut o = super::PaperOptions::new(Path::new("."));
    o.fmu_dir = fmu_dir.to_path_buf();
    if let Some(st) = stage {
        o.stage = st.clone();
    }
    let mut s = super::stage_scenario(&o, &piezo_models::duhem::DuhemParams::nominal(), stop_time, 0.0);
    if stage.is_none() {
        s.plant = toml::Table::new();
        s.delay_samples = 0;
    }
    s.name = Some("closed_loop".into());
    s.origin = "the paper suite's 1 Hz FOSMC run".into();
    s.controller.insert("algorithm".into(), "FOSMC".into());
    s.reference = Some(crate::experiment::ReferenceSpec::paper_sine(1.0));
    s
}
