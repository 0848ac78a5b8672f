//! `harness export-ssp --out DIR/closed_loop.ssp`: the paper's 1 Hz FOSMC run as a self-contained
//! SSP (controller, plant and TrajectoryGenerator FMUs; see [`crate::paper::export`]).
use std::path::PathBuf;

use anyhow::Result;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The .ssp file to write
    #[arg(long, default_value = "results/closed_loop.ssp")]
    pub out: PathBuf,
    /// Leave the plant at its FMU defaults (the ideal nominal stage) instead of the paper suite's
    /// stage (flexure, sensor noise, 16-bit converters, model mismatch)
    #[arg(long)]
    pub ideal: bool,
    /// Stop time written into the SSP (s)
    #[arg(long, default_value_t = 2.0)]
    pub stop_time: f64,
    /// Where the FMUs are (packaged there first when missing; default <target>/fmu)
    #[arg(long)]
    pub fmu_dir: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    anyhow::ensure!(args.stop_time > 0.0 && args.stop_time.is_finite(), "--stop-time must be > 0");
    let dir = args.fmu_dir.unwrap_or_else(crate::cli::package::default_fmu_dir);
    let stage = crate::paper::StageOptions::default();
    let p = crate::paper::export::export_ssp(&args.out, &dir, (!args.ideal).then_some(&stage), args.stop_time)?;
    println!("wrote {} (components controller, plant, trajectory; 1 Hz FOSMC, step 1e-4 s)", p.display());
    Ok(())
}
