//! `harness paper [--out DIR] [--quick] [--serial] [--jobs N] [--plant ...]`: the paper's
//! experiments (Table 2, the complex triangular wave, payloads) on the FMUs; see [`crate::paper`].
use std::path::PathBuf;

use anyhow::Result;

use crate::hil::PlantArgs;
use crate::paper::{report::paper_table2, run_paper, Group, PaperOptions, CONTROLLERS, FREQUENCIES};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output directory
    #[arg(long, default_value = "results/paper")]
    pub out: PathBuf,
    /// Shorter runs (same experiments; for CI)
    #[arg(long)]
    pub quick: bool,
    /// Run the experiments one after the other (the results are identical to a parallel run)
    #[arg(long)]
    pub serial: bool,
    /// Worker threads (default: one per core; at most 4 per core)
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Identified stage (PARAMS.toml from `harness identify`) for both FMUs
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Where the FMUs are (packaged there first when missing; default <target>/fmu)
    #[arg(long)]
    pub fmu_dir: Option<PathBuf>,
    /// Do not write per-run traces and figures
    #[arg(long)]
    pub no_traces: bool,
    #[command(flatten)]
    pub plant: PlantArgs,
    #[command(flatten)]
    pub isolation: crate::cli::IsolateArgs,
}

pub fn run(args: Args) -> Result<()> {
    args.isolation.apply()?;
    let mut o = PaperOptions::new(&args.out);
    o.quick = args.quick;
    o.serial = args.serial;
    o.jobs = args.jobs;
    o.params = args.params;
    o.plant = args.plant;
    o.traces = !args.no_traces;
    if let Some(d) = args.fmu_dir {
        o.fmu_dir = d;
    }
    if let Some(j) = o.jobs {
        let cap = crate::paper::max_jobs();
        if j > cap {
            eprintln!("warning: --jobs {j} is more than 4 per core: using {cap}");
            o.jobs = Some(cap);
        }
    }
    let _signals = crate::hil::safety::SignalGuard::install();
    let t0 = std::time::Instant::now();
    let r = run_paper(&o)?;
    println!("Table 2 (RMS µm / MAX %), ours vs the paper, plant: {}", r.endpoint);
    for c in CONTROLLERS {
        for f in FREQUENCIES {
            if let Some(x) = r.find(Group::Table2, c, Some(f), 0.0) {
                let m = &x.summary().metrics;
                let (pr, pm) = paper_table2(c, f).unwrap_or((f64::NAN, f64::NAN));
                println!("  {c:5} {f:5} Hz: {:8.4} / {:6.2}   paper {pr:.4} / {pm:.2}", m.rms_um, m.max_pct);
            }
        }
    }
    let at = r.written_to.clone().unwrap_or_else(|| o.out.clone());
    println!(
        "{} runs in {:.2} s on {} thread(s) ({:.2} s in total); wrote {}/report.md",
        r.runs.len(),
        r.wall_s,
        r.threads,
        t0.elapsed().as_secs_f64(),
        at.display()
    );
    if r.partial() {
        // Interrupted, or (hardware) a run ended on a fault.
        let (code, why) = match crate::hil::safety::SignalGuard::pending() {
            Some(sig) => (128 + sig, format!("interrupted ({})", crate::endpoint::signal_name(sig))),
            None => (1, "a run stopped early".to_string()),
        };
        let earlier = if at != o.out {
            format!("; {} holds an earlier result, left as it was", o.out.display())
        } else {
            String::new()
        };
        return Err(crate::cli::Stopped {
            code,
            message: format!(
                "paper: {why}: kept {} complete runs and {} partial ones in {} (report.md, runs.json and \
                 manifest.json say which); {} runs not started{earlier}",
                r.runs.iter().filter(|x| !x.output.summary.partial).count(),
                r.runs.iter().filter(|x| x.output.summary.partial).count(),
                at.display(),
                r.skipped.len()
            ),
        }
        .into());
    }
    Ok(())
}
