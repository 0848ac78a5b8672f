//! `harness run SCENARIO --out DIR`: one scenario file (schema: [`crate::scenario`]) through the
//! shared closed loop; writes DIR/trace.csv (time first) and DIR/metrics.json, prints the metrics.
use std::path::PathBuf;

use anyhow::{bail, Result};

use crate::hil::PlantArgs;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (TOML)
    pub scenario: PathBuf,
    /// Output directory for trace.csv and metrics.json
    #[arg(long, default_value = "results/run")]
    pub out: PathBuf,
    #[command(flatten)]
    pub plant: PlantArgs,
}

pub fn run(args: Args) -> Result<()> {
    let out = crate::scenario::run_file(&args.scenario, &args.plant)?;
    out.write(&args.out)?;
    let s = &out.summary;
    let m = &s.metrics;
    println!("scenario {} on {}: {} samples at {} s", s.name, s.endpoint, s.samples, s.step_s);
    println!(
        "window {:.4}..{:.4} s: RMS {:.4} µm, MAX {:.4} µm ({:.3} %), MA {:.4} µm, max|sigma| {:.4} µm, TV(u) {:.1} V/s",
        s.window_start_s, s.window_end_s, m.rms_um, m.max_um, m.max_pct, m.ma_um, s.sigma_max_um, s.tv_u_v_per_s
    );
    println!("wrote {}/trace.csv and metrics.json", args.out.display());
    if out.report.fault.is_some() || out.report.endpoint != "plant FMU" {
        print!("{}", out.report.summary());
    }
    if out.report.fault.is_some() {
        bail!("the run stopped early: {}", out.report.stop_reason());
    }
    Ok(())
}
