//! `harness export-ssp [SCENARIO] --out DIR/closed_loop.ssp`: a scenario (default: the paper's
//! 1 Hz FOSMC run) as a self-contained SSP (controller, plant and TrajectoryGenerator FMUs; see
//! [`crate::paper::export`]).
use std::path::PathBuf;

use anyhow::Result;

use crate::experiment::prepare;
use crate::hil::PlantArgs;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file to export (default: the paper suite's 1 Hz FOSMC run)
    pub scenario: Option<PathBuf>,
    /// The .ssp file to write
    #[arg(long, default_value = "results/closed_loop.ssp")]
    pub out: PathBuf,
    /// Without a scenario: leave the plant at its FMU defaults (the ideal nominal stage, no
    /// delay) instead of the paper suite's stage (flexure, sensor noise, 16-bit converters, model
    /// mismatch, one sample of delay)
    #[arg(long)]
    pub ideal: bool,
    /// Without a scenario: the stop time written into the SSP (s)
    #[arg(long, default_value_t = 2.0)]
    pub stop_time: f64,
    /// Where the FMUs are (packaged there first when missing; default <target>/fmu)
    #[arg(long)]
    pub fmu_dir: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    anyhow::ensure!(args.stop_time > 0.0 && args.stop_time.is_finite(), "--stop-time must be > 0");
    let dir = args.fmu_dir.unwrap_or_else(crate::cli::package::default_fmu_dir);
    crate::paper::ensure_fmus(&dir)?;
    let fmus: Vec<PathBuf> = crate::cli::package::FMUS.iter().map(|(id, _, _)| dir.join(format!("{id}.fmu"))).collect();
    let mut inputs: Vec<&std::path::Path> = fmus.iter().map(PathBuf::as_path).collect();
    inputs.extend(args.scenario.as_deref());
    crate::util::refuse_input_as_output(&args.out, &inputs)?;
    let _lock = crate::util::OutputLock::acquire(&args.out)?;
    let s = match &args.scenario {
        Some(p) => crate::experiment::Scenario::load(p)?,
        None => {
            let stage = crate::paper::StageOptions::default();
            crate::paper::export::paper_fosmc_scenario(&dir, (!args.ideal).then_some(&stage), args.stop_time)
        }
    };
    let p = prepare(&s, &PlantArgs::default(), None)?;
    let out = crate::paper::export::export_prepared(&p, &dir.join("TrajectoryGenerator.fmu"), &args.out)?;
    outln!(
        "wrote {} (components {}; {} scheme, step {} s, stop {} s)",
        out.display(),
        p.parts
            .iter()
            .map(|(n, _)| if n == &p.reference { "trajectory" } else { n.as_str() })
            .collect::<Vec<_>>()
            .join(", "),
        p.scheme,
        p.experiment.step,
        p.experiment.stop_time
    );
    Ok(())
}
