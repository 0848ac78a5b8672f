//! `harness robust SCENARIO --samples N --spread NAME=PCT,... [--controller-params T.toml]
//! [--shard K/N] --out DIR`: Monte Carlo over uncertain stages ([`crate::experiment::robust`]).
use std::path::PathBuf;

use anyhow::{bail, Context, Result};

use crate::experiment::metrics::ReferenceScale;
use crate::experiment::robust::{self, RobustSpec, Variant};
use crate::experiment::{prepare, LoadedFmus, Scenario};
use crate::hil::PlantArgs;

#[derive(clap::Args, Debug)]
#[command(after_long_help = "Plant parameters are perturbed UNIFORMLY: v = v0 (1 + PCT/100 (2U - 1)) around the \
scenario's value v0, U uniform in [0, 1) from a generator seeded by (--seed, sample index, parameter name), so \
sample i is the same stage whatever the sharding. A sample diverged when its run stopped early, a metric is not \
finite, its RMS exceeds 10 % of the range or TV(u) exceeds 100 x the reference's share (the tuning cost's failure \
rule); it counts as an infinite RMS in summary.csv.")]
pub struct Args {
    /// Scenario file (TOML)
    pub scenario: PathBuf,
    /// Number of stage samples (default with --uncertainty: the set's test_stages)
    #[arg(long)]
    pub samples: Option<u64>,
    /// Relative spreads of plant FMU parameters, e.g. a1=10%,a2=10%,alpha=10%,f_n=20% (repeatable)
    #[arg(long, value_name = "NAME=PCT,...", required_unless_present = "uncertainty", conflicts_with = "uncertainty")]
    pub spread: Vec<String>,
    /// Draw the stages from an uncertainty set (e.g. scenarios/uncertainty.toml) instead of --spread
    #[arg(long, value_name = "FILE")]
    pub uncertainty: Option<PathBuf>,
    /// The set's split to draw from: test (judging, the default) or train (the tuner's stages)
    #[arg(long, value_enum, default_value = "test", requires = "uncertainty")]
    pub split: crate::experiment::uncertainty::Split,
    /// A TUNED.toml: one controller of the study with its [controller] table (repeatable)
    #[arg(long, value_name = "T.toml")]
    pub controller_params: Vec<PathBuf>,
    /// A controller at its FMU defaults (Table 1): one more controller of the study (repeatable)
    #[arg(long, value_name = "NAME")]
    pub controller: Vec<String>,
    /// Run only shard K of N (samples i with i mod N = K); join with `harness merge`
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Seed of the stage samples
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Worker threads (default: one per core); the result does not depend on it
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output directory (samples.csv, summary.csv, rms_cdf.svg, robust.json)
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let Checked { spreads, shard, jobs } = check_args(&args)?;
    let (base, fmus) = load(&args, &spreads)?;
    let variants = variants(&args, &base, &fmus)?;
    let study = plan(&args, &base, &fmus, &variants, spreads, shard)?;
    let dir = crate::util::ResultDir::create(&args.out)?;
    // Held until the report is printed: an interrupt stops the study, not the command.
    let _signals = crate::runtime::safety::SignalGuard::install();
    let ran = execute(&args, &variants, &study, jobs, dir)?;
    report(&args, variants.len(), &study, &ran)
}

/// What the arguments alone give: the spreads and the shard parsed, the worker count capped.
struct Checked {
    spreads: Vec<robust::Spread>,
    shard: Option<(u64, u64)>,
    jobs: Option<usize>,
}

/// The study as planned: what its stages are drawn from, how many, and what robust.json records.
struct Study {
    draws: robust::Draws,
    n_samples: u64,
    shard: Option<(u64, u64)>,
    in_shard: u64,
    spec: RobustSpec,
}

/// What a study run left: its rows, whether it was interrupted (and by which signal), where it went.
struct Ran {
    rows: u64,
    skipped: bool,
    summary: Vec<robust::SummaryRow>,
    signal: Option<i32>,
    at: PathBuf,
    t0: std::time::Instant,
}

/// The checks of the arguments alone, made before any file is read.
fn check_args(args: &Args) -> Result<Checked> {
    if args.samples == Some(0) {
        bail!("--samples must be at least 1");
    }
    if args.samples.is_some_and(|n| n > robust::MAX_SAMPLES) {
        bail!(
            "--samples {} is more than the {} stages a study may have",
            args.samples.unwrap_or(0),
            robust::MAX_SAMPLES
        );
    }
    if args.uncertainty.is_none() && args.samples.is_none() {
        bail!("--samples N is needed with --spread");
    }
    let spreads = if args.spread.is_empty() { Vec::new() } else { robust::parse_spreads(&args.spread.join(","))? };
    let shard = args.shard.as_deref().map(robust::parse_shard).transpose()?;
    let jobs = crate::paper::cap_jobs(args.jobs)?;
    for c in &args.controller {
        crate::experiment::tune::check_controller(c)?;
    }
    Ok(Checked { spreads, shard, jobs })
}

/// The scenario and its FMUs (an output that is one of the inputs refused first), and the spreads
/// checked against the plant FMU.
fn load(args: &Args, spreads: &[robust::Spread]) -> Result<(Scenario, LoadedFmus)> {
    let base = Scenario::load(&args.scenario)?;
    let named = base.files();
    let mut inputs = vec![args.scenario.as_path()];
    inputs.extend(args.controller_params.iter().map(PathBuf::as_path));
    inputs.extend(args.uncertainty.as_deref());
    inputs.extend(named.iter().map(PathBuf::as_path));
    crate::util::refuse_input_as_output(&args.out, &inputs)?;
    let fmus = {
        let dir = crate::cli::package::default_fmu_dir();
        let p = base.fmu.plant.as_ref().map(|p| base.resolve(p)).unwrap_or_else(|| dir.join("PiezoStage.fmu"));
        let c =
            base.fmu.controller.as_ref().map(|p| base.resolve(p)).unwrap_or_else(|| dir.join("StageController.fmu"));
        LoadedFmus::load(&p, &c)?
    };
    if base.fmu.ssp.is_some() {
        bail!("{}: `harness robust` needs a scenario with FMU paths, not an SSP", args.scenario.display());
    }
    if !spreads.is_empty() {
        robust::check_spreads(&fmus.plant, spreads)?;
    }
    Ok((base, fmus))
}

/// The study's controllers: each --controller, then each --controller-params; without either, the
/// scenario's own.
fn variants(args: &Args, base: &Scenario, fmus: &LoadedFmus) -> Result<Vec<Variant>> {
    let mut variants = Vec::new();
    let mut add = |label: String, s: &Scenario| -> Result<()> {
        if label.contains(',') {
            bail!("controller label `{label}` contains a comma");
        }
        let mut p = prepare(s, &PlantArgs::default(), Some(fmus))?;
        p.memoise_reference()?;
        let scale = ReferenceScale::of(&p)?;
        variants.push(Variant { label, prepared: p, scale });
        Ok(())
    };
    for c in &args.controller {
        let mut s = base.clone();
        crate::experiment::tune::rung(c)?.apply(&mut s.controller);
        add(c.clone(), &s)?;
    }
    for t in &args.controller_params {
        let table = crate::experiment::tune::read_controller_params(t)?;
        let alg = crate::experiment::tune::algorithm_of(&table, t)?;
        let mut s = base.clone();
        s.apply_controller_params(t)?;
        let name = t.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        add(format!("{alg} ({name})"), &s)?;
    }
    if args.controller.is_empty() && args.controller_params.is_empty() {
        let p = prepare(base, &PlantArgs::default(), Some(fmus))?;
        let alg = match p.params("controller").iter().find(|(n, _)| n == "algorithm") {
            Some((_, v)) => crate::experiment::tune::CONTROLLERS.get((v.as_f64() as usize).wrapping_sub(1)).copied(),
            None => Some("FOSMC"),
        }
        .unwrap_or("scenario");
        add(alg.to_string(), base)?;
    }
    Ok(variants)
}

/// The draws, the sample count and the spec, with the checks that need the controllers.
fn plan(
    args: &Args,
    base: &Scenario,
    fmus: &LoadedFmus,
    variants: &[Variant],
    spreads: Vec<robust::Spread>,
    shard: Option<(u64, u64)>,
) -> Result<Study> {
    if let Some(v) = variants.iter().find(|v| v.prepared.hil.plant != crate::hil::PlantKind::Fmu) {
        bail!(
            "{}: the plant is a DAQ ([hil] plant = {:?}): the drawn stages cannot reach it, every sample would be \
             the same stage; run the study on the plant FMU",
            args.scenario.display(),
            v.prepared.hil.plant
        );
    }
    let draws = match &args.uncertainty {
        Some(u) => robust::Draws::Set {
            set: crate::experiment::uncertainty::load(u, &variants[0].prepared)?,
            split: args.split,
        },
        None => robust::Draws::Spread { spreads, seed: args.seed },
    };
    let n_samples = match (&draws, args.samples) {
        (_, Some(n)) => n,
        (robust::Draws::Set { set, .. }, None) => set.test_stages,
        (robust::Draws::Spread { .. }, None) => unreachable!("checked above"),
    };
    let mut labels: Vec<String> = variants.iter().map(|v| v.label.clone()).collect();
    labels.dedup();
    if labels.len() != variants.len() {
        bail!(
            "two controllers of the study have the same label: {:?}",
            variants.iter().map(|v| &v.label).collect::<Vec<_>>()
        );
    }
    let mut files: Vec<PathBuf> = vec![args.scenario.clone()];
    files.extend(base.files());
    files.extend(args.controller_params.iter().cloned());
    files.extend(args.uncertainty.iter().cloned());
    files.extend([fmus.plant.path().to_path_buf(), fmus.controller.path().to_path_buf()]);
    let file_refs: Vec<&std::path::Path> = files.iter().map(PathBuf::as_path).collect();
    let spec = RobustSpec::new(args.scenario.display().to_string(), n_samples, &draws, labels, shard)
        .with_inputs(&file_refs)?;
    let in_shard = crate::experiment::study::shard_len(n_samples, shard);
    if let (Some((k, n)), 0) = (shard, in_shard) {
        bail!(
            "--shard {k}/{n}: a study of {n_samples} samples has none in shard {k} (sample i goes to shard i mod {n}); \
             cut it into at most {n_samples} shards"
        );
    }
    Ok(Study { draws, n_samples, shard, in_shard, spec })
}

/// Run the study into `dir` on `jobs` threads and commit it.
fn execute(
    args: &Args,
    variants: &[Variant],
    study: &Study,
    jobs: Option<usize>,
    dir: crate::util::ResultDir,
) -> Result<Ran> {
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(j) = jobs {
        b = b.num_threads(j);
    }
    let pool = b.build().context("starting the worker threads")?;
    let bar = std::io::IsTerminal::is_terminal(&std::io::stderr()).then(|| {
        let b = indicatif::ProgressBar::new(study.in_shard * variants.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template("robust [{bar:40}] {pos}/{len} runs, {elapsed} (eta {eta})")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let t0 = std::time::Instant::now();
    let mut w = crate::experiment::study::StudyWriter::create(dir.path(), &study.spec)?;
    let (rows, skipped) = robust::run_study(
        variants,
        &study.draws,
        (study.n_samples, study.shard),
        Some(&pool),
        bar.as_ref(),
        &mut |r| w.push(r),
    )?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let summary = w.finish(skipped)?;
    let signal = crate::runtime::safety::SignalGuard::pending();
    let extra = serde_json::json!({
        "command": crate::util::command_line(),
        "stopped": if skipped { format!("interrupted: {rows} of {} runs", study.in_shard * variants.len() as u64) } else { "completed".into() },
    });
    // An interrupted study does not replace an earlier one: it goes beside it.
    let at = if skipped { dir.commit_partial(extra)? } else { dir.commit(extra).map(|_| args.out.clone())? };
    Ok(Ran { rows, skipped, summary, signal, at, t0 })
}

/// The lines of the result, and for an interrupted study the exit status of its signal.
fn report(args: &Args, n_controllers: usize, study: &Study, ran: &Ran) -> Result<()> {
    let (shard, in_shard, rows, at) = (study.shard, study.in_shard, ran.rows, &ran.at);
    outln!(
        "{rows} runs ({in_shard} samples{} x {} controllers) in {:.2} s",
        shard.map(|(k, n)| format!(" of shard {k}/{n}")).unwrap_or_default(),
        n_controllers,
        ran.t0.elapsed().as_secs_f64()
    );
    for s in &ran.summary {
        outln!("  {}", s.line());
    }
    outln!("wrote {}/samples.csv, summary.csv, rms_cdf.svg, robust.json", at.display());
    if ran.skipped {
        let sig = ran.signal.unwrap_or(libc::SIGINT);
        return Err(crate::cli::Stopped {
            code: 128 + sig,
            message: format!(
                "robust: interrupted ({}): kept {} runs in {} (robust.json says partial; merge refuses it){}",
                crate::endpoint::signal_name(sig),
                rows,
                at.display(),
                if *at != args.out {
                    format!("; {} holds an earlier result, left as it was", args.out.display())
                } else {
                    String::new()
                }
            ),
        }
        .into());
    }
    Ok(())
}
