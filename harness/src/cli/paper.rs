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
    /// Table 1's gains only: no tuned columns, held-out seeds or Monte Carlo
    #[arg(long)]
    pub no_tuned: bool,
    /// Tune every controller afresh (`harness tune`, written to DIR/tuned/) instead of reading the committed files
    #[arg(long, conflicts_with = "no_tuned")]
    pub retune: bool,
    /// The budget of --retune (evaluations per controller; the committed files use 2000)
    #[arg(long, requires = "retune", default_value_t = crate::experiment::tune::DEFAULT_BUDGET)]
    pub tune_budget: usize,
    /// Where the tuned files are (<controller>.toml; default: the repository's scenarios/tuned)
    #[arg(long, value_name = "DIR")]
    pub tuned_dir: Option<PathBuf>,
    /// A TUNED.toml that replaces the tuned file of its algorithm (repeatable)
    #[arg(long, value_name = "TUNED.toml")]
    pub controller_params: Vec<PathBuf>,
    /// Test stages the comparison is judged on (default 200; 50 with --quick)
    #[arg(long, value_name = "N")]
    pub robust_samples: Option<usize>,
    /// The uncertainty set the test stages are drawn from (default scenarios/uncertainty.toml)
    #[arg(long, value_name = "FILE")]
    pub uncertainty: Option<PathBuf>,
    /// Also write the run's results.md to FILE (the repository's page: `--docs docs/results.md`); only a
    /// complete run writes it
    #[arg(long, value_name = "FILE")]
    pub docs: Option<PathBuf>,
    /// A `harness bench --json` file whose figures results.md lists under its timings
    #[arg(long, value_name = "FILE")]
    pub bench: Option<PathBuf>,
    /// Write the test set's scenarios (sine_1hz.toml, sine_50hz.toml, sine_100hz.toml, triangle.toml) into
    /// DIR and exit: `harness robust` on them with --uncertainty and --controller-params shards the suite's
    /// test set to any size (docs/tuning.md)
    #[arg(long, value_name = "DIR")]
    pub write_scenarios: Option<PathBuf>,
    #[command(flatten)]
    pub plant: PlantArgs,
    #[command(flatten)]
    pub isolation: crate::cli::IsolateArgs,
}

/// Most `--robust-samples`: the suite holds its runs in memory (about 3 kB each, 32 runs a stage).
pub const MAX_TEST_STAGES: usize = 10_000;

pub fn run(args: Args) -> Result<()> {
    args.isolation.apply()?;
    let mut o = PaperOptions::new(&args.out);
    o.quick = args.quick;
    o.serial = args.serial;
    o.jobs = args.jobs;
    o.params = args.params;
    o.plant = args.plant;
    o.traces = !args.no_traces;
    o.tuned = !args.no_tuned;
    o.retune = args.retune;
    o.tune_budget = args.tune_budget;
    o.controller_params = args.controller_params;
    o.robust_samples = args.robust_samples;
    o.bench = args.bench;
    o.docs = args.docs;
    if let Some(d) = args.tuned_dir {
        o.tuned_dir = d;
    }
    anyhow::ensure!(o.tune_budget >= 1, "--tune-budget must be at least 1 evaluation, got 0");
    anyhow::ensure!(o.robust_samples != Some(0), "--robust-samples must be at least 1");
    anyhow::ensure!(
        o.robust_samples.is_none_or(|n| n <= MAX_TEST_STAGES),
        "--robust-samples {} is more than the {MAX_TEST_STAGES} test stages one suite runs (shard a larger test set \
         with `harness robust --uncertainty ... --shard K/N`)",
        o.robust_samples.unwrap_or(0)
    );
    if let Some(u) = args.uncertainty {
        o.uncertainty = u;
    }
    if let Some(d) = args.fmu_dir {
        o.fmu_dir = d;
    }
    o.jobs = crate::paper::cap_jobs(o.jobs)?;
    if let Some(dir) = &args.write_scenarios {
        for p in crate::paper::write_test_scenarios(&o, dir)? {
            outln!("wrote {}", p.display());
        }
        return Ok(());
    }
    let _signals = crate::runtime::safety::SignalGuard::install();
    let t0 = std::time::Instant::now();
    let r = run_paper(&o)?;
    outln!("Table 2 (RMS µm / MAX %), ours vs the paper, plant: {}", r.endpoint);
    for c in CONTROLLERS {
        for f in FREQUENCIES {
            if let Some(x) = r.find(Group::Table2, c, Some(f), 0.0) {
                let m = &x.summary().metrics;
                let paper = paper_table2(c, f).map_or("-".to_string(), |(pr, pm)| format!("{pr:.4} / {pm:.2}"));
                let tuned = r
                    .find_gains(crate::paper::Gains::Tuned, Group::Table2, c, Some(f), 0.0)
                    .map(|t| {
                        format!("   tuned {:8.4} / {:6.2}", t.summary().metrics.rms_um, t.summary().metrics.max_pct)
                    })
                    .unwrap_or_default();
                outln!("  {c:6} {f:5} Hz: {:8.4} / {:6.2}   paper {paper}{tuned}", m.rms_um, m.max_pct);
            }
        }
    }
    for (name, why) in &r.skipped_experiments {
        outln!("skipped {name}: {why}");
    }
    let at = r.written_to.clone().unwrap_or_else(|| o.out.clone());
    outln!(
        "{} runs in {:.2} s on {} thread(s) ({:.2} s in total); wrote {}/report.md",
        r.runs.len(),
        r.wall_s,
        r.threads,
        t0.elapsed().as_secs_f64(),
        at.display()
    );
    if r.partial() {
        // Interrupted, or (hardware) a run ended on a fault.
        let (code, why) = match crate::runtime::safety::SignalGuard::pending() {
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
