//! `harness bench [--json]`: closed-loop steps per second through the FMUs and through the Rust
//! models directly, their ratio, and the wall time of the paper suite ([`crate::bench`]).
use std::path::PathBuf;

use anyhow::Result;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Print one JSON object (fmu_steps_per_s, direct_steps_per_s, ratio, ...)
    #[arg(long)]
    pub json: bool,
    /// Closed-loop steps per measurement
    #[arg(long, default_value_t = 100_000)]
    pub steps: u64,
    /// Repetitions of each loop (the best is reported)
    #[arg(long, default_value_t = 5)]
    pub repetitions: u32,
    /// Do not time the paper suite
    #[arg(long)]
    pub no_paper: bool,
    /// Evaluations of the timed robust tune (2000: the target's whole run, a few minutes)
    #[arg(long, default_value_t = crate::bench::ROBUST_TUNE_BENCH_BUDGET)]
    pub robust_budget: usize,
    /// Where the FMUs are (default <target>/fmu)
    #[arg(long)]
    pub fmu_dir: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    anyhow::ensure!(args.steps > 0, "--steps must be at least 1");
    anyhow::ensure!(
        (1..=crate::experiment::tune::MAX_BUDGET).contains(&args.robust_budget),
        "--robust-budget must lie in 1..={}",
        crate::experiment::tune::MAX_BUDGET
    );
    let dir = args.fmu_dir.unwrap_or_else(crate::cli::package::default_fmu_dir);
    // Ctrl-C ends the measurement between repetitions (the FMUs' unpack directories removed).
    let _signals = crate::runtime::safety::SignalGuard::install();
    let r = crate::bench::bench(&dir, args.steps, args.repetitions, !args.no_paper, args.robust_budget)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    outln!(
        "closed loop, FOSMC + plant, {} steps at {} s (best of {}; the first two of {}):",
        r.steps,
        r.step_s,
        r.repetitions,
        r.repetitions * crate::bench::PAIRS
    );
    outln!(
        "  through the core and the FMUs (FMI C ABI): {:>12.0} steps/s ({:.1} ns/step)",
        r.fmu_steps_per_s,
        r.fmu_ns_per_step
    );
    outln!(
        "  Rust models directly:                       {:>12.0} steps/s ({:.1} ns/step)",
        r.direct_steps_per_s,
        r.direct_ns_per_step
    );
    outln!(
        "  core + FMUs, every row to a CSV file:       {:>12.0} steps/s (x{:.3} the loop's time without recording, \
         target <= 1.10; x{:.3} the whole run's, until the file is in place)",
        r.record_steps_per_s,
        r.record_overhead,
        r.record_whole_run_overhead
    );
    outln!(
        "  the trace writer alone (CSV text, on the other core):  {:>7.0} rows/s (x{:.2} the loop's steps/s; a recorded \
         run past the 16 k-row pool goes no faster than the writer)",
        r.record_writer_rows_per_s,
        r.record_writer_rows_per_s / r.fmu_steps_per_s
    );
    outln!(
        "  core + FMUs isolated (one child process):  {:>12.0} steps/s (target >= 1M), x{:.3} in process (target >= 0.25)",
        r.isolated_steps_per_s,
        r.isolated_ratio
    );
    outln!(
        "tune: {:.1} evaluations of the default training set per second on {} threads, speed-up x{:.2} over one thread \
         (target >= 1.8)",
        r.tune_evals_per_s, r.tune_threads, r.tune_speedup
    );
    outln!(
        "robust tune (FOSMC, nominal + 16 training stages, 4 references, budget {}): {:.1} s, {:.2} evaluations/s, \
         {:.1} runs per evaluation of 68 (racing){}",
        r.robust_tune_budget,
        r.robust_tune_s,
        r.robust_tune_evals_per_s,
        r.robust_tune_runs_per_eval,
        if r.robust_tune_budget >= 2000 {
            " (target <= 120 s)".to_string()
        } else {
            format!(
                "; budget 2000 at this rate ~ {:.0} s, a lower bound: later evaluations cost more \
                 (--robust-budget 2000 times it; target <= 120 s)",
                2000.0 / r.robust_tune_evals_per_s
            )
        }
    );
    outln!(
        "  ratio FMU / direct time: {:.3} from the best of each (target <= 1.3), median {:.3} over {} back-to-back \
         pairs; same final x: {}",
        r.ratio,
        r.ratio_median_pair,
        r.repetitions * crate::bench::PAIRS,
        if r.same_result { "yes" } else { "NO" }
    );
    outln!(
        "  floor (the same six FMI calls per step, no core): {:.0} steps/s, x{:.3} the direct loop's time; the core \
         adds x{:.3} on top",
        r.floor_steps_per_s,
        r.floor_ratio,
        r.core_over_floor
    );
    if let (Some(all), Some(runs), Some(th)) = (r.paper_suite_s, r.paper_runs_s, r.paper_threads) {
        outln!("paper suite: {all:.2} s in total ({runs:.2} s of runs on {th} thread(s))");
    }
    Ok(())
}
