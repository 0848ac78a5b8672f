//! `harness daq-emulator`: the emulated DAQ card (the plant behind emulated converters, served over
//! a shared-memory mailbox), and `--soak`: a wall-clock run of the closed loop against it that
//! prints the latency table.
//!
//! By hand: `harness daq-emulator --shm /dev/shm/stage --profile pci1716 --fault noise_nm=4`, then
//! `harness run SCENARIO --plant emulated:/dev/shm/stage`. Started by `--plant emulated`, it gets
//! the whole configuration as `--config-json` and exits with its parent.
use std::path::PathBuf;

use anyhow::{bail, Context};

use crate::cosim::native::{ModelController, Reference};
use crate::cosim::{ClosedLoopSpec, Component, Experiment, RunSpec, System};
use crate::endpoint::ClockMode;
use crate::hil::emulator::{open_plant, serve, EmulatedEndpoint, EmulatorConfig};
use crate::hil::{apply_overrides, HilConfig, PlantKind, ProfileSpec};
use crate::record::{Columns, RecordSpec};
use crate::runtime::shm::Shm;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Mailbox file to serve (created when it does not exist)
    #[arg(long, value_name = "PATH")]
    pub shm: Option<PathBuf>,
    /// The emulator's whole configuration as JSON (what `--plant emulated` passes)
    #[arg(long, value_name = "JSON")]
    pub config_json: Option<String>,
    /// Scenario TOML whose [hil] table gives profile, scaling, faults and clock
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Converter profile: pci1710 (12 bit) or pci1716 / 16bit
    #[arg(long)]
    pub profile: Option<String>,
    /// lock-step or wall
    #[arg(long)]
    pub clock: Option<ClockMode>,
    /// Fault or option NAME=VALUE (keys of [hil.faults]: noise_nm, latency_samples,
    /// jitter_samples, drop_probability, drop_at, drop_count, stuck_at, out_of_range_at,
    /// stall_at, seed); repeatable
    #[arg(long = "fault", value_name = "NAME=VALUE")]
    pub faults: Vec<String>,
    /// Plant FMU to run (default: target/fmu/PiezoStage.fmu if present, else the pure model)
    #[arg(long, value_name = "FMU")]
    pub plant_fmu: Option<PathBuf>,
    /// Exit when this process is no longer the parent (set by `--plant emulated`)
    #[arg(long, hide = true)]
    pub parent_pid: Option<u32>,
    /// Soak benchmark: run the closed loop for this many seconds against a child emulator on the
    /// wall clock and print the latency table
    #[arg(long, value_name = "SECONDS")]
    pub soak: Option<f64>,
    /// Sample rate of the soak, Hz
    #[arg(long, default_value_t = 10_000.0)]
    pub rate: f64,
    /// Soak without SCHED_FIFO, mlockall and affinity
    #[arg(long)]
    pub no_rt: bool,
    /// Controller FMU for the soak (default: target/fmu/StageController.fmu if present, else the
    /// pure FOSMC controller)
    #[arg(long, value_name = "FMU")]
    pub controller_fmu: Option<PathBuf>,
    /// Write the soak's trace and report into this directory
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

fn default_fmu(name: &str) -> Option<PathBuf> {
    let p = PathBuf::from("target/fmu").join(name);
    p.is_file().then_some(p)
}

fn hil_config(args: &Args) -> anyhow::Result<HilConfig> {
    let mut cfg = match &args.scenario {
        Some(p) => {
            let text = crate::util::read_text(p, "scenario", crate::util::MAX_TEXT_BYTES)?;
            HilConfig::from_toml_str(&text).with_context(|| format!("in {}", p.display()))?
        }
        None => HilConfig::default(),
    };
    if let Some(p) = &args.profile {
        cfg.profile = ProfileSpec::Name(p.clone());
    }
    if let Some(c) = args.clock {
        cfg.clock = c;
    }
    cfg.faults = apply_overrides(&cfg.faults, &args.faults).context("in --fault")?;
    if let Some(f) = &args.plant_fmu {
        cfg.emulator.plant_fmu = Some(f.clone());
    } else if cfg.emulator.plant_fmu.is_none() {
        cfg.emulator.plant_fmu = default_fmu("PiezoStage.fmu");
    }
    cfg.validate()?;
    Ok(cfg)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(seconds) = args.soak {
        return soak(&args, seconds);
    }
    let Some(path) = args.shm.clone() else {
        bail!("daq-emulator needs --shm PATH (the mailbox to serve) or --soak SECONDS");
    };
    let ecfg = match &args.config_json {
        Some(j) => serde_json::from_str::<EmulatorConfig>(j).context("parsing --config-json")?,
        None => EmulatorConfig::from_hil(&hil_config(&args)?)?,
    };
    let shm = if path.exists() { Shm::open(&path)? } else { Shm::create(&path)? };
    let mut plant = open_plant(ecfg.plant_fmu.as_deref(), &ecfg.plant_params, 0.0)?;
    let by_hand = args.parent_pid.is_none();
    if by_hand {
        eprintln!(
            "daq-emulator: serving {} ({}, {:?} clock, plant {}); connect with --plant emulated:{}",
            path.display(),
            ecfg.profile.name,
            ecfg.clock,
            ecfg.plant_fmu.as_ref().map_or("pure model".to_string(), |p| p.display().to_string()),
            path.display()
        );
    }
    let parent = args.parent_pid;
    let _signals = if parent.is_some() {
        // Started by a run: Ctrl-C is for it (it stops at a step boundary, then ends this emulator).
        crate::runtime::safety::ignore_interrupts();
        None
    } else {
        // By hand: Ctrl-C ends serving, and the mailbox this emulator created is removed.
        Some(crate::runtime::safety::SignalGuard::install())
    };
    let interrupted = crate::runtime::safety::SignalGuard::pending;
    // SAFETY: getppid has no preconditions.
    let alive = move || parent.is_none_or(|p| unsafe { libc::getppid() } as u32 == p) && interrupted().is_none();
    let served = serve(&shm, ecfg, plant.as_mut(), &alive);
    if let (Some(sig), true) = (interrupted(), by_hand) {
        drop(shm);
        return Err(crate::cli::Stopped {
            code: 128 + sig,
            message: format!(
                "daq-emulator: interrupted ({}): stopped serving {}{}",
                crate::endpoint::signal_name(sig),
                path.display(),
                if path.exists() { "" } else { " (mailbox removed)" }
            ),
        }
        .into());
    }
    let summary = served?;
    if by_hand {
        eprintln!(
            "daq-emulator: {} samples answered, {} plant steps, {} dropped{}",
            summary.samples_answered,
            summary.plant_steps,
            summary.dropped,
            summary.stalled_at.map_or(String::new(), |k| format!(", stalled at sample {k}"))
        );
    }
    Ok(())
}

/// The wall-clock soak: closed loop at `rate` Hz for `seconds` against a child emulator.
fn soak(args: &Args, seconds: f64) -> anyhow::Result<()> {
    if !(seconds.is_finite() && seconds > 0.0 && args.rate.is_finite() && args.rate > 0.0) {
        bail!("--soak and --rate must be > 0");
    }
    let mut cfg = hil_config(args)?;
    cfg.plant = PlantKind::Emulated;
    cfg.clock = ClockMode::Wall;
    cfg.device = None;
    if args.no_rt {
        cfg.rt = crate::runtime::rt::RtConfig::disabled();
    }
    let ts = 1.0 / args.rate;
    let n = (seconds * args.rate).round() as u64;
    let controller = soak_controller(args, ts)?;
    let system = soak_system(&cfg, controller)?;
    let dir = match &args.out {
        Some(d) => Some(crate::util::ResultDir::create(d)?),
        None => None,
    };
    let spec = soak_spec(&cfg, n, ts, dir.as_ref());
    let _signals = crate::runtime::safety::SignalGuard::install();
    let report = crate::cosim::run(system, &spec)?;
    outln!(
        "soak: {seconds} s at {} Hz against the emulated DAQ ({} profile)",
        args.rate,
        cfg.profile.resolve().map_err(anyhow::Error::msg)?.name
    );
    out!("{}", crate::experiment::hil_summary(&report));
    let at = match dir {
        Some(d) => Some(keep_soak(d, &report)?),
        None => None,
    };
    if !report.end.is_completed() {
        return Err(crate::cli::Stopped {
            code: report.end.exit_code(),
            message: format!(
                "the soak ended early: {}; {}",
                report.end.describe(),
                match &at {
                    Some(a) =>
                        format!("kept {} in {}/soak_trace.csv (and soak_report.json)", report.kept_rows(), a.display()),
                    None => "nothing was recorded (no --out)".into(),
                }
            ),
        }
        .into());
    }
    Ok(())
}

/// The soak's controller: the controller FMU when there is one, else the pure FOSMC model.
fn soak_controller(args: &Args, ts: f64) -> anyhow::Result<Component> {
    Ok(match args.controller_fmu.clone().or_else(|| default_fmu("StageController.fmu")) {
        Some(p) => {
            eprintln!("controller: {}", p.display());
            let fmu =
                crate::fmu::Fmu::load(&p, &Default::default()).with_context(|| format!("loading {}", p.display()))?;
            Component::fmu("controller", fmu, Vec::new())
        }
        None => {
            eprintln!("controller: pure FOSMC model (no StageController.fmu found)");
            let c = piezo_models::control::Controller::new(Default::default(), ts).map_err(anyhow::Error::msg)?;
            Component::native("controller", Box::new(ModelController::new(c)))
        }
    })
}

/// The closed loop: `controller`, the child emulator as the plant, the paper's 1 Hz sine.
fn soak_system(cfg: &HilConfig, controller: Component) -> anyhow::Result<System> {
    let ep = EmulatedEndpoint::connect(cfg, None)?;
    Ok(System {
        components: vec![
            controller,
            Component::endpoint("plant", Box::new(ep)),
            Component::native(
                "reference",
                Box::new(Reference::new(piezo_models::trajectory::Trajectory::paper_sine(1.0))),
            ),
        ],
        connections: crate::cosim::loop_connections("reference"),
    })
}

/// `n` steps of `ts` on the wall clock, the trace recorded into `dir` when there is one.
fn soak_spec(cfg: &HilConfig, n: u64, ts: f64, dir: Option<&crate::util::ResultDir>) -> RunSpec {
    let mut safety = cfg.safety.clone();
    // A soak measures the machine: a host stall must not end it.
    safety.max_consecutive_misses = u64::MAX;
    let mut cl = ClosedLoopSpec::standard(safety);
    cl.ramp_at_end = true;
    let columns = Columns::List(
        [("x_ref", "reference", "x_ref"), ("x_meas", "plant", "x"), ("u", "plant", "u"), ("e", "controller", "e")]
            .iter()
            .map(|(n, c, v)| (n.to_string(), (c.to_string(), v.to_string())))
            .collect(),
    );
    let record = match dir {
        Some(d) => RecordSpec::to_csv(columns, d.file("soak_trace.csv")),
        None => RecordSpec::none(),
    };
    let mut spec = RunSpec::new(Experiment::new(0.0, n as f64 * ts, ts), record);
    spec.closed_loop = Some(cl);
    spec.rt = cfg.rt.clone();
    spec.interruptible = true;
    spec
}

/// Write the report beside the trace and commit the directory: returns where it went (beside an
/// earlier result when the soak ended early, not over it).
fn keep_soak(d: crate::util::ResultDir, report: &crate::cosim::Report) -> anyhow::Result<PathBuf> {
    let json = serde_json::to_string_pretty(&crate::experiment::report_json(report))?;
    crate::util::write_atomic(&d.file("soak_report.json"), json.as_bytes())?;
    let extra = serde_json::json!({"command": "daq-emulator --soak", "stopped": report.end.describe()});
    Ok(if report.end.is_completed() {
        let dest = d.dest().to_path_buf();
        d.commit(extra)?;
        dest
    } else {
        d.commit_partial(extra)?
    })
}
