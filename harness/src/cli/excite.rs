//! `harness excite --out DATA.csv`: play an identification excitation (decaying sinusoids, as in
//! the paper's Fig. 6) through a plant endpoint and record time,u,x for `harness identify`.
use std::path::PathBuf;

use anyhow::{Context, Result};

use crate::cosim::native::ModelPlant;
use crate::cosim::Component;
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
    /// For --plant fmu: sensor noise of the simulated plant, nm RMS
    #[arg(long, default_value_t = 0.0)]
    pub noise_nm: f64,
    /// For --plant fmu: noise seed
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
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
        ov.push(("noise_rms".into(), Value::Real(args.noise_nm)));
        ov.push(("seed".into(), Value::Integer(i32::try_from(args.seed).context("--seed must fit an FMU Integer")?)));
        let fmu = Fmu::load(&path, &Default::default()).with_context(|| format!("loading {}", path.display()))?;
        Ok((Component::fmu("plant", fmu, ov), format!("plant FMU {}", path.display())))
    } else {
        let mut cfg = piezo_models::plant::PlantConfig::default();
        if let Some(s) = &stage {
            cfg.duhem = s.duhem.to_params()?;
        }
        cfg.noise.rms_nm = args.noise_nm;
        cfg.noise.seed = args.seed;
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
    let u = excite::excitation(&cfg)?;
    let base = match &args.scenario {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            HilConfig::from_toml_str(&text).with_context(|| format!("in {}", p.display()))?
        }
        None => HilConfig::default(),
    };
    let hil_cfg = args.plant.apply(&base)?;
    let (plant, what) = if hil_cfg.plant == hil::PlantKind::Fmu {
        plant_sim(&args)?
    } else {
        let ctx = EndpointContext { n_samples: u.len() as u64, ..Default::default() };
        let ep = hil::build_endpoint_from_config(&hil_cfg, ctx)?;
        let what = ep.describe();
        (Component::endpoint("plant", ep), what)
    };
    let _signals = crate::hil::safety::SignalGuard::install();
    let mut rec = excite::record(plant, &u, 0.0, cfg.ts, hil_cfg.safety.clone(), hil_cfg.rt.clone())?;
    rec.source = what;
    crate::identify::write_csv(&args.out, &rec)?;
    let (lo, hi) = rec.x.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    println!(
        "excite: {} samples ({} s at {} s) through {}: u {}..{} V, x {:.3}..{:.3} µm; wrote {}",
        rec.len(),
        cfg.duration_s,
        cfg.ts,
        rec.source,
        cfg.centre_v - cfg.amplitude_v,
        cfg.centre_v + cfg.amplitude_v,
        lo,
        hi,
        args.out.display()
    );
    Ok(())
}
