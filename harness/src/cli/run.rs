//! `harness run SCENARIO --out DIR`: one scenario file (schema: [`crate::experiment::scenario`]) or
//! an `.ssp` through the co-simulation core; writes DIR/trace.csv (time first, streamed during
//! the run) and DIR/metrics.json (plus report.json and safe_state.csv for a hardware plant), built
//! aside and swapped in, and prints the metrics.
use std::path::PathBuf;

use anyhow::{Context, Result};

use crate::cosim::{End, Scheme, TimeGrid};
use crate::experiment::{load_scenario_or_ssp, prepare, run_prepared, write_run_files, RunOptions};
use crate::hil::PlantArgs;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (TOML), or an SSP (.ssp) to run as it is
    pub scenario: PathBuf,
    /// Output directory for trace.csv and metrics.json
    #[arg(long, default_value = "results/run")]
    pub out: PathBuf,
    /// Co-simulation scheme: gauss-seidel or jacobi (overrides the scenario and the SSP)
    #[arg(long, value_name = "SCHEME")]
    pub scheme: Option<Scheme>,
    /// Time grid: exact (t0 + k h) or accumulate (t += h, OMSimulator's)
    #[arg(long, value_name = "GRID")]
    pub time_grid: Option<TimeGrid>,
    /// Write every n-th row of the trace (the metrics use every row)
    #[arg(long, value_name = "N")]
    pub record_every: Option<u64>,
    /// A TUNED.toml (`harness tune`): its [controller] table overrides the scenario's controller parameters
    #[arg(long, value_name = "TUNED.toml")]
    pub controller_params: Option<PathBuf>,
    #[command(flatten)]
    pub plant: PlantArgs,
    #[command(flatten)]
    pub isolation: crate::cli::IsolateArgs,
}

pub fn run(args: Args) -> Result<()> {
    args.isolation.apply()?;
    let mut s = load_scenario_or_ssp(&args.scenario)?;
    if args.scheme.is_some() {
        s.scheme = args.scheme;
    }
    if args.time_grid.is_some() {
        s.time_grid = args.time_grid;
    }
    if args.record_every.is_some() {
        s.record_every = args.record_every;
    }
    if let Some(cp) = &args.controller_params {
        s.apply_controller_params(cp)?;
    }
    let p = prepare(&s, &args.plant, None)?;
    // Every input the run reads stays out of the directory it replaces.
    let mut files: Vec<std::path::PathBuf> = vec![args.scenario.clone()];
    files.extend(s.fmu.ssp.as_ref().map(|f| s.resolve(f)));
    files.extend(s.params.as_ref().map(|f| s.resolve(f)));
    if let Some(crate::experiment::ReferenceSpec::Table { file: Some(f), .. }) = &s.reference {
        files.push(s.resolve(f));
    }
    files.extend(args.controller_params.clone());
    if let Some(f) = &s.controller_params {
        files.push(s.resolve(f));
    }
    files.extend(p.parts.iter().filter_map(|(_, part)| match part {
        crate::experiment::Part::Fmu { fmu, .. } => Some(fmu.path().to_path_buf()),
        _ => None,
    }));
    let inputs: Vec<&std::path::Path> = files.iter().map(|f| f.as_path()).collect();
    crate::util::refuse_input_as_output(&args.out, &inputs)?;
    let dir = crate::util::ResultDir::create(&args.out)?;
    let _signals = crate::runtime::safety::SignalGuard::install();
    let opts =
        RunOptions { handle_signals: true, trace: Some(dir.file("trace.csv")), keep_trace: false, progress: true };
    let out = run_prepared(&p, &opts)?;
    write_run_files(&out, dir.path())?;
    let early = matches!(out.report.end, End::Interrupted { .. } | End::Fault { .. });
    let extra = serde_json::json!({
        "command": crate::util::command_line(),
        "scenario": args.scenario.display().to_string(),
        "stopped": out.summary.stopped,
    });
    // A run that stopped early does not replace an earlier result: it goes beside it.
    let at = if early { dir.commit_partial(extra) } else { dir.commit(extra).map(|_| args.out.clone()) }
        .with_context(|| format!("writing {}", args.out.display()))?;
    let sm = &out.summary;
    let m = &sm.metrics;
    outln!(
        "scenario {} on {}: {} steps of {} s ({}, {} grid, from {})",
        sm.name,
        sm.endpoint,
        sm.samples,
        sm.step_s,
        sm.scheme,
        sm.time_grid,
        p.semantics_from
    );
    outln!(
        "window {:.4}..{:.4} s: RMS {:.4} µm, MAX {:.4} µm ({:.3} %), MA {:.4} µm, max|sigma| {:.4} µm, TV(u) {:.1} V/s",
        sm.window_start_s, sm.window_end_s, m.rms_um, m.max_um, m.max_pct, m.ma_um, sm.sigma_max_um, sm.tv_u_v_per_s
    );
    outln!("wrote {}/trace.csv and metrics.json", at.display());
    for w in &out.report.warnings {
        eprintln!("warning: {w}");
    }
    if out.report.hardware_plant || early {
        out!("{}", crate::experiment::hil_summary(&out.report));
    }
    if early {
        let r = &out.report;
        let rows = r.kept_rows();
        let earlier = if at != args.out {
            format!("; {} holds an earlier result, left as it was", args.out.display())
        } else {
            String::new()
        };
        return Err(crate::cli::Stopped {
            code: r.end.exit_code(),
            message: format!(
                "the run stopped early: {}; kept {rows} in {}/trace.csv, metrics over the data up to its end \
                 (metrics.json: \"partial\": true){earlier}",
                r.end.describe(),
                at.display(),
            ),
        }
        .into());
    }
    Ok(())
}
