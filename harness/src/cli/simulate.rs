//! `harness simulate FMU`: one FMU alone in co-simulation, like
//! `fmpy simulate FMU --interface-type CoSimulation --output-interval H --output-file out.csv`:
//! inputs stay at their start values, every output is recorded at every communication point
//! (t0 and each t0 + k*H), and the result is written in fmpy's CSV layout, streamed to the file
//! as the run goes (memory does not grow with the run). fmpy writes no file unless asked (it
//! plots); we default to `<modelIdentifier>_out.csv` in the current directory. The step must
//! divide the run (an error names the last whole step otherwise); `--time-grid accumulate`
//! goes to the stop time with a last, shorter step.
use std::path::PathBuf;

use anyhow::{bail, Context};

use crate::cosim::{End, Experiment, RunSpec, Scheme, System, TimeGrid};
use crate::fmu::{Fmu, LoadOptions};
use crate::record::{Columns, RecordSpec};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The FMI 2.0 Co-Simulation or FMI 3.0 Co-Simulation / Scheduled Execution FMU
    pub fmu: PathBuf,
    /// FMI 3.0 interface: cs (Co-Simulation) or se (Scheduled Execution: each step activates the input
    /// clock's model partition; the step must be the clock's interval). Default: cs when the FMU has
    /// it, else se
    #[arg(long, value_name = "INTERFACE")]
    pub interface: Option<crate::fmu::Interface>,
    /// Stop time in s (default: the FMU's DefaultExperiment stopTime, else 1)
    #[arg(long)]
    pub stop_time: Option<f64>,
    /// Start time in s (default: DefaultExperiment startTime, else 0)
    #[arg(long)]
    pub start_time: Option<f64>,
    /// Communication step (= output interval) in s (default: DefaultExperiment stepSize). It must
    /// divide the run into whole steps (an error otherwise), and be no longer than the run; with
    /// --time-grid accumulate the run goes to the stop time with a last, shorter step instead
    #[arg(long)]
    pub step: Option<f64>,
    /// Start value or parameter, NAME=VALUE (repeatable)
    #[arg(long = "start", value_name = "NAME=VALUE")]
    pub start: Vec<String>,
    /// Variables to record (repeatable; default: every output)
    #[arg(long = "record", value_name = "NAME")]
    pub record: Vec<String>,
    /// Result file (default: <modelIdentifier>_out.csv in the current directory; parent
    /// directories are created)
    #[arg(long)]
    pub output: Option<PathBuf>,
    /// Write every n-th communication point (and the last)
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub record_every: u64,
    /// Time grid: exact (t0 + k h, fmpy) or accumulate (t += h, OMSimulator)
    #[arg(long, value_name = "GRID", default_value = "exact")]
    pub time_grid: TimeGrid,
    /// Co-simulation scheme (one FMU: no difference; accepted for symmetry with `run`)
    #[arg(long, value_name = "SCHEME", default_value = "gauss-seidel")]
    pub scheme: Scheme,
    /// A call that does not return within this many seconds is a hang. In process: the harness
    /// reports it and exits with status 124. With --isolate: the FMU's host process is killed, what
    /// was recorded is kept (default 10 s)
    #[arg(long, value_name = "SECONDS")]
    pub call_timeout: Option<f64>,
    /// Run the FMU in a child process (`harness fmu-host`): a crash or a hang in it is reported and
    /// the rows recorded so far are kept
    #[arg(long)]
    pub isolate: bool,
    /// Relative tolerance passed to fmi2SetupExperiment / fmi3EnterInitializationMode
    #[arg(long)]
    pub tolerance: Option<f64>,
    /// Show the FMU's log messages as they arrive
    #[arg(long)]
    pub log: bool,
    /// Instantiate with loggingOn = true
    #[arg(long)]
    pub debug_logging: bool,
    /// Where the FMU is unpacked (a private directory inside it, removed afterwards)
    #[arg(long)]
    pub temp_dir: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let fmu = load(&args)?;
    let (start_time, stop_time, step) = times(&args, &fmu)?;
    let start_values = start_values(&args, &fmu)?;
    let component = fmu.model_identifier().to_owned();
    let record: Vec<(String, String)> = args.record.iter().map(|v| (component.clone(), v.clone())).collect();
    let output = args.output.clone().unwrap_or_else(|| PathBuf::from(format!("{component}_out.csv")));

    if args.record_every == 0 {
        bail!("--record-every must be at least 1");
    }
    crate::util::refuse_input_as_output(&output, &[&args.fmu])?;
    let _lock = crate::util::OutputLock::acquire(&output)?;
    let system = System::single(&component, fmu.clone(), start_values);
    let exp = experiment(&args, start_time, stop_time, step)?;
    let columns = if record.is_empty() {
        Columns::Outputs
    } else {
        Columns::List(record.iter().map(|(c, v)| (v.clone(), (c.clone(), v.clone()))).collect())
    };
    let mut rs = RecordSpec::to_csv(columns, &output);
    rs.every = args.record_every;
    let mut spec = RunSpec::new(exp, rs);
    spec.scheme = args.scheme;
    spec.interruptible = true;
    let _signals = crate::runtime::safety::SignalGuard::install();
    let report = crate::cosim::run(system, &spec).with_context(|| format!("simulating {}", args.fmu.display()))?;
    finish(&args, &report, &output)
}

/// The FMU, loaded in process or (with --isolate) for a host process.
fn load(args: &Args) -> anyhow::Result<Fmu> {
    let call_timeout = args.call_timeout.map(crate::cli::call_timeout_of).transpose()?;
    crate::cli::IsolateArgs { isolate: args.isolate, call_timeout: args.call_timeout }.apply()?;
    let options = LoadOptions {
        temp_parent: args.temp_dir.clone(),
        call_timeout: if args.isolate { None } else { call_timeout },
        logging_on: args.debug_logging,
        echo_log: args.log,
        interface: args.interface,
        ..Default::default()
    };
    Ok(Fmu::load(&args.fmu, &options)?)
}

/// (start, stop, step): the options, else the FMU's DefaultExperiment, else 0 and 1 (no default step).
fn times(args: &Args, fmu: &Fmu) -> anyhow::Result<(f64, f64, f64)> {
    let de = fmu.default_experiment();
    let start_time = args.start_time.or(de.start_time).unwrap_or(0.0);
    let stop_time = args.stop_time.or(de.stop_time).unwrap_or(1.0);
    let Some(step) = args.step.or(de.step_size) else {
        bail!("{}: no --step given and the FMU's DefaultExperiment has no stepSize", args.fmu.display());
    };
    Ok((start_time, stop_time, step))
}

/// The --start values, each parsed as its variable's type.
fn start_values(args: &Args, fmu: &Fmu) -> anyhow::Result<Vec<(String, crate::fmu::Value)>> {
    let mut start_values = Vec::new();
    for s in &args.start {
        let Some((name, value)) = s.split_once('=') else {
            bail!("--start {s:?}: expected NAME=VALUE");
        };
        let name = name.trim();
        start_values.push((name.to_owned(), fmu.parse_value(name, value)?));
    }
    Ok(start_values)
}

/// The experiment, refused unless its steps reach the stop time (or the grid accumulates).
fn experiment(args: &Args, start_time: f64, stop_time: f64, step: f64) -> anyhow::Result<Experiment> {
    let mut exp = Experiment::new(start_time, stop_time, step);
    exp.tolerance = args.tolerance;
    exp.grid = args.time_grid;
    let n = exp.steps().map_err(anyhow::Error::msg).with_context(|| format!("simulating {}", args.fmu.display()))?;
    if n == 0 {
        bail!("--step {step} s is longer than the run ({start_time} .. {stop_time} s): no step to take");
    }
    if let Some(reached) = exp.short_of_stop(n) {
        bail!(
            "--step {step} s does not divide the run {start_time} .. {stop_time} s ({:.4} steps): the last whole \
             step ends at t = {reached} s. Choose a step that divides the run, --stop-time {reached}, or \
             --time-grid accumulate (a last, shorter step to the stop time)",
            (stop_time - start_time) / step
        );
    }
    Ok(exp)
}

/// The warnings and how the run ended: a run that stopped early exits with its status.
fn finish(args: &Args, report: &crate::cosim::Report, output: &std::path::Path) -> anyhow::Result<()> {
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    match &report.end {
        End::TerminatedByFmu { component, time, log } => {
            eprintln!("warning: {component} asked to terminate at t = {time} (fmi2Discard, or fmi3 terminateSimulation); results end there");
            for l in log {
                eprintln!("  {l}");
            }
        }
        End::Completed => {}
        other => {
            return Err(crate::cli::Stopped {
                code: other.exit_code(),
                message: format!(
                    "{}: stopped: {}; {}{}",
                    args.fmu.display(),
                    other.describe(),
                    report.kept(),
                    match &report.record.file {
                        Some(f) if f != output =>
                            format!(" ({} holds an earlier result, left as it was)", output.display()),
                        _ => String::new(),
                    }
                ),
            }
            .into());
        }
    }
    eprintln!(
        "{}: {} rows x {} variables -> {}",
        args.fmu.display(),
        report.record.rows,
        report.columns.len(),
        output.display()
    );
    Ok(())
}
