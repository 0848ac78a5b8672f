//! `harness simulate FMU`: one FMU alone in co-simulation, like
//! `fmpy simulate FMU --interface-type CoSimulation --output-interval H --output-file out.csv`:
//! inputs stay at their start values, every output is recorded at every communication point
//! (t0 and each t0 + k*H), and the result is written in fmpy's CSV layout. fmpy writes no file
//! unless asked (it plots); we default to `<modelIdentifier>_out.csv` in the current directory.
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context};

use crate::fmu::{Fmu, LoadOptions};
use crate::master::{Experiment, Master, Outcome, System};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The FMI 2.0 Co-Simulation FMU
    pub fmu: PathBuf,
    /// Stop time in s (default: the FMU's DefaultExperiment stopTime, else 1)
    #[arg(long)]
    pub stop_time: Option<f64>,
    /// Start time in s (default: DefaultExperiment startTime, else 0)
    #[arg(long)]
    pub start_time: Option<f64>,
    /// Communication step (= output interval) in s (default: DefaultExperiment stepSize)
    #[arg(long)]
    pub step: Option<f64>,
    /// Start value or parameter, NAME=VALUE (repeatable)
    #[arg(long = "start", value_name = "NAME=VALUE")]
    pub start: Vec<String>,
    /// Variables to record (repeatable; default: every output)
    #[arg(long = "record", value_name = "NAME")]
    pub record: Vec<String>,
    /// Result file (default: <modelIdentifier>_out.csv in the current directory)
    #[arg(long)]
    pub output: Option<PathBuf>,
    /// End the process when one FMI call takes longer than this many seconds
    #[arg(long, value_name = "SECONDS")]
    pub call_timeout: Option<f64>,
    /// Relative tolerance passed to fmi2SetupExperiment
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
    let call_timeout = match args.call_timeout {
        None => None,
        Some(s) if s.is_finite() && s > 0.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => bail!("--call-timeout must be a positive number of seconds, got {s}"),
    };
    let options = LoadOptions {
        temp_parent: args.temp_dir.clone(),
        call_timeout,
        logging_on: args.debug_logging,
        echo_log: args.log,
        ..Default::default()
    };
    let fmu = Fmu::load(&args.fmu, &options)?;
    let de = fmu.default_experiment();
    let start_time = args.start_time.or(de.start_time).unwrap_or(0.0);
    let stop_time = args.stop_time.or(de.stop_time).unwrap_or(1.0);
    let Some(step) = args.step.or(de.step_size) else {
        bail!("{}: no --step given and the FMU's DefaultExperiment has no stepSize", args.fmu.display());
    };

    let mut start_values = Vec::new();
    for s in &args.start {
        let Some((name, value)) = s.split_once('=') else {
            bail!("--start {s:?}: expected NAME=VALUE");
        };
        let name = name.trim();
        start_values.push((name.to_owned(), fmu.parse_value(name, value)?));
    }
    let component = fmu.model_identifier().to_owned();
    let record: Vec<(String, String)> = args.record.iter().map(|v| (component.clone(), v.clone())).collect();
    let output = args.output.clone().unwrap_or_else(|| PathBuf::from(format!("{component}_out.csv")));

    let system = System::single(&component, fmu.clone(), start_values);
    let mut exp = Experiment::new(start_time, stop_time, step);
    exp.tolerance = args.tolerance;
    let mut master = Master::new(&system, &record).with_context(|| format!("setting up {}", args.fmu.display()))?;
    let (rec, outcome) = master.run(&exp).with_context(|| format!("simulating {}", args.fmu.display()))?;
    drop(master);

    rec.write_csv(&output)?;
    if let Outcome::TerminatedByFmu { component, time, log } = &outcome {
        eprintln!("warning: {component} asked to terminate at t = {time} (fmi2Discard); results end there");
        for l in log {
            eprintln!("  {l}");
        }
    }
    eprintln!("{}: {} rows x {} variables -> {}", args.fmu.display(), rec.len(), rec.columns().len(), output.display());
    Ok(())
}
