//! `harness excite --out DATA.csv`: play an identification excitation (decaying sinusoids, as in
//! the paper's Fig. 6) through a plant endpoint and record time,u,x for `harness identify`.
use std::path::PathBuf;

use anyhow::{bail, Context, Result};

use crate::cosim::native::ModelPlant;
use crate::cosim::{Component, End};
use crate::excite::{self, ExciteConfig};
use crate::fmu::{Fmu, Value};
use crate::hil::{self, EndpointContext, HilConfig, PlantArgs};
use crate::params::StageParams;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// CSV to write (columns time, u, x)
    #[arg(long, value_name = "DATA.csv")]
    pub out: PathBuf,
    /// Length of the record, s
    #[arg(long, default_value_t = 8.0)]
    pub duration: f64,
    /// Sample time, s
    #[arg(long, default_value_t = 1e-4)]
    pub ts: f64,
    /// Frequencies of the decaying sinusoids, Hz
    #[arg(long, value_delimiter = ',', default_values_t = [1.0, 5.0, 20.0, 50.0, 100.0])]
    pub freqs: Vec<f64>,
    /// Centre of the sinusoids, V
    #[arg(long, default_value_t = 4.5)]
    pub centre: f64,
    /// Initial amplitude of each sinusoid, V
    #[arg(long, default_value_t = 4.5)]
    pub amplitude: f64,
    /// Envelope at the end of each sinusoid relative to its start
    #[arg(long, default_value_t = 0.1)]
    pub decay_to: f64,
    /// Input at rest, before and after the sinusoids, V
    #[arg(long, default_value_t = 0.0)]
    pub u_start: f64,
    #[command(flatten)]
    pub plant: PlantArgs,
    #[command(flatten)]
    pub isolation: crate::cli::IsolateArgs,
    /// Scenario TOML whose [hil] table configures the endpoint (the --plant options override it)
    #[arg(long, value_name = "SCENARIO.toml")]
    pub scenario: Option<PathBuf>,
    /// For --plant fmu: the plant FMU (default: target/fmu/PiezoStage.fmu if present, else the pure
    /// model of piezo-models)
    #[arg(long, value_name = "FMU")]
    pub plant_fmu: Option<PathBuf>,
    /// For --plant fmu: use the pure model of piezo-models even if a plant FMU exists
    #[arg(long, conflicts_with = "plant_fmu")]
    pub pure_model: bool,
    /// For --plant fmu: stage parameters of the simulated plant (default: the nominal stage)
    #[arg(long, value_name = "PARAMS.toml")]
    pub params: Option<PathBuf>,
    /// For --plant fmu: sensor noise of the simulated plant, nm RMS (default 0)
    #[arg(long)]
    pub noise_nm: Option<f64>,
    /// For --plant fmu: noise seed (default 1)
    #[arg(long)]
    pub seed: Option<u64>,
}

/// The simulated plant behind `--plant fmu`: the plant FMU if there is one, else the pure model.
fn plant_sim(args: &Args) -> Result<(Component, String)> {
    let stage = args.params.as_deref().map(StageParams::load).transpose()?;
    let fmu = args.plant_fmu.clone().filter(|_| !args.pure_model).or_else(|| {
        if args.pure_model {
            return None;
        }
        let p = crate::cli::package::default_fmu_dir().join("PiezoStage.fmu");
        p.is_file().then_some(p)
    });
    if let Some(path) = fmu {
        let mut ov: Vec<(String, Value)> = Vec::new();
        if let Some(s) = &stage {
            for line in s.duhem.overrides_text().lines() {
                if let Some((n, v)) = line.split_once(" = ") {
                    ov.push((n.to_string(), Value::Real(v.parse().with_context(|| format!("override `{line}`"))?)));
                }
            }
        }
        ov.push(("noise_rms".into(), Value::Real(args.noise_nm.unwrap_or(0.0))));
        let seed = args.seed.unwrap_or(1);
        ov.push(("seed".into(), Value::Integer(i32::try_from(seed).context("--seed must fit an FMU Integer")?)));
        let fmu = Fmu::load(&path, &Default::default()).with_context(|| format!("loading {}", path.display()))?;
        Ok((Component::fmu("plant", fmu, ov), format!("plant FMU {}", path.display())))
    } else {
        let mut cfg = piezo_models::plant::PlantConfig::default();
        if let Some(s) = &stage {
            cfg.duhem = s.duhem.to_params()?;
        }
        cfg.noise.rms_nm = args.noise_nm.unwrap_or(0.0);
        cfg.noise.seed = args.seed.unwrap_or(1);
        let plant = piezo_models::plant::Plant::new(cfg).map_err(anyhow::Error::msg)?;
        Ok((
            Component::native("plant", Box::new(ModelPlant::new(plant))),
            if args.pure_model { "pure plant model".into() } else { "pure plant model (no plant FMU found)".into() },
        ))
    }
}

pub fn run(args: Args) -> Result<()> {
    args.isolation.apply()?;
    let cfg = ExciteConfig {
        duration_s: args.duration,
        ts: args.ts,
        freqs_hz: args.freqs.clone(),
        centre_v: args.centre,
        amplitude_v: args.amplitude,
        decay_to: args.decay_to,
        u_start_v: args.u_start,
        ..ExciteConfig::default()
    };
    cfg.validate()?;
    let mut inputs: Vec<&std::path::Path> = Vec::new();
    inputs.extend(args.scenario.as_deref());
    inputs.extend(args.params.as_deref());
    inputs.extend(args.plant_fmu.as_deref());
    crate::util::refuse_input_as_output(&args.out, &inputs)?;
    let _lock = crate::util::OutputLock::acquire(&args.out)?;
    let base = match &args.scenario {
        Some(p) => {
            let text = crate::util::read_text(p, "scenario", crate::util::MAX_TEXT_BYTES)?;
            HilConfig::from_toml_str(&text).with_context(|| format!("in {}", p.display()))?
        }
        None => HilConfig::default(),
    };
    let hil_cfg = args.plant.apply(&base)?;
    cfg.check_limits(&hil_cfg.safety)?;
    if hil_cfg.plant != hil::PlantKind::Fmu {
        let sim_only = [
            ("--plant-fmu", args.plant_fmu.is_some()),
            ("--pure-model", args.pure_model),
            ("--params", args.params.is_some()),
            ("--noise-nm", args.noise_nm.is_some()),
            ("--seed", args.seed.is_some()),
        ];
        if let Some((o, _)) = sim_only.iter().find(|(_, on)| *on) {
            bail!("{o} applies to the simulated plant (--plant fmu) only: the stage behind a DAQ is the real one");
        }
    }
    let (plant, what) = if hil_cfg.plant == hil::PlantKind::Fmu {
        plant_sim(&args)?
    } else {
        let ctx = EndpointContext { n_samples: cfg.n_samples(), ..Default::default() };
        let ep = hil::build_endpoint_from_config(&hil_cfg, ctx)?;
        let what = ep.describe();
        (Component::endpoint("plant", ep), what)
    };
    let _signals = crate::runtime::safety::SignalGuard::install();
    let report = excite::stream(plant, &cfg, hil_cfg.safety.clone(), hil_cfg.rt.clone(), &args.out)?;
    let file = report.record.file.clone().unwrap_or_else(|| args.out.clone());
    match &report.end {
        End::Completed => {}
        End::TerminatedByFmu { component, time, .. } => {
            bail!(
                "excite: {component} asked to terminate at t = {} s; the record is incomplete ({})",
                crate::util::fmt_time(*time),
                report.kept()
            )
        }
        other => {
            let earlier = if file != args.out {
                format!(" ({} holds an earlier record, left as it was)", args.out.display())
            } else {
                String::new()
            };
            return Err(crate::cli::Stopped {
                code: other.exit_code(),
                message: format!(
                    "excite: stopped through {what}: {}; {}, of {} planned{earlier}",
                    other.describe(),
                    report.kept(),
                    cfg.n_samples()
                ),
            }
            .into());
        }
    }
    outln!(
        "excite: {} samples ({} s at {} s) through {what}: u {}..{} V; wrote {}",
        report.record.rows,
        cfg.duration_s,
        cfg.ts,
        cfg.centre_v - cfg.amplitude_v,
        cfg.centre_v + cfg.amplitude_v,
        file.display()
    );
    Ok(())
}
