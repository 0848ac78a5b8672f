//! `harness tune`: the StageController's gains found by a derivative-free, bounded optimiser against
//! the cost of [`super::metrics`], each candidate run through the closed loop of `harness run`
//! ([`super::prepare`] + [`super::run::run_prepared`]) with its own FMU instances, and the
//! TUNED.toml it writes (read back by `harness run`, `harness paper` and `harness package`).
//!
//! **Optimiser.** CMA-ES (the `cmaes` crate) in normalised coordinates: each free parameter maps
//! [0, 1] onto [LO, HI], logarithmically for positive gains and linearly otherwise; a sample outside
//! [0, 1] is reflected back in (the mirror boundary handling of CMA-ES), so every evaluated candidate
//! respects the bounds. The search starts from the scenario's values (the FMU's defaults: Table 1's
//! gains), with step size 0.2 (a fifth of every range) and the default population 4 + 3 ln n. The
//! starting point is evaluation 0; the result is the best evaluation of all. The run is deterministic
//! for a seed: the population's candidates are drawn from the seeded generator before they are
//! evaluated, each evaluation is a pure function of its candidate, and the history lists each
//! generation in the order of its costs; so any number of threads gives the same TUNED.toml, bit for
//! bit. It stops when the next generation would exceed the budget, or when CMA-ES has converged (its
//! TolFun, TolFunHist, TolX, stagnation and conditioning criteria).
//!
//! **Default free parameters and bounds** ([`default_free`]): see the table in the README (and
//! `harness tune --help`).
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

use anyhow::{anyhow, bail, Context, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::metrics::{quantile, rejected_term, term, CostWeights, ReferenceScale, Term};
use super::prepare::{prepare, LoadedFmus, Prepared};
use super::robust::{base_values, check_spreads, perturbed, sample_values, Spread};
use super::run::{run_prepared, RunOptions, RunSummary};
use super::scenario::{ReferenceSpec, Scenario};
use crate::fmu::{Causality, Fmu, VarType};
use crate::hil::PlantArgs;

/// The controllers `--controller` takes (the StageController's `algorithm` items).
pub const CONTROLLERS: [&str; 4] = ["PID", "SMC", "FOSMC", "AFOSMC"];
/// CMA-ES's initial step size in normalised coordinates.
pub const SIGMA0: f64 = 0.2;
/// Default `--budget` (evaluations of the training set).
pub const DEFAULT_BUDGET: usize = 2000;
/// Default `--seed`.
pub const DEFAULT_SEED: u64 = 1;
/// Default `--percentile` of `--robust`.
pub const DEFAULT_PERCENTILE: f64 = 90.0;

/// How a free parameter's range is searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    Log,
    Lin,
}

/// A free parameter: a controller FMU parameter searched over [lo, hi].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FreeParam {
    pub name: String,
    pub lo: f64,
    pub hi: f64,
    pub scale: Scale,
    /// An Integer parameter (values rounded).
    #[serde(skip)]
    pub integer: bool,
}

impl FreeParam {
    fn new(name: &str, lo: f64, hi: f64, scale: Scale) -> Self {
        FreeParam { name: name.into(), lo, hi, scale, integer: false }
    }

    /// The value at normalised coordinate z in [0, 1].
    pub fn value(&self, z: f64) -> f64 {
        let z = z.clamp(0.0, 1.0);
        let v = match self.scale {
            Scale::Log => self.lo * (self.hi / self.lo).powf(z),
            Scale::Lin => self.lo + (self.hi - self.lo) * z,
        };
        let v = v.clamp(self.lo, self.hi);
        if self.integer {
            v.round().clamp(self.lo.ceil(), self.hi.floor())
        } else {
            v
        }
    }

    /// The normalised coordinate of a value (clamped into the bounds).
    pub fn z(&self, v: f64) -> f64 {
        let v = v.clamp(self.lo, self.hi);
        match self.scale {
            Scale::Log => (v / self.lo).ln() / (self.hi / self.lo).ln(),
            Scale::Lin => (v - self.lo) / (self.hi - self.lo),
        }
    }
}

/// The free parameters and bounds of each controller when `--free` adds or changes none.
pub fn default_free(controller: &str) -> Result<Vec<FreeParam>> {
    use Scale::{Lin, Log};
    let fosmc = || {
        vec![
            FreeParam::new("lambda", 0.1, 1e5, Log),
            FreeParam::new("r", 0.01, 0.99, Lin),
            FreeParam::new("k1", 1.0, 1e5, Log),
            FreeParam::new("k2", 1.0, 1e5, Log),
            FreeParam::new("eps1", 1.01, 3.0, Lin),
            FreeParam::new("eps2", 0.01, 0.99, Lin),
            FreeParam::new("delta1", 1e-3, 10.0, Log),
            FreeParam::new("delta2", 1e-4, 1.0, Log),
        ]
    };
    Ok(match controller {
        "PID" => vec![
            FreeParam::new("kp", 1e-3, 10.0, Log),
            FreeParam::new("ki", 1e-5, 10.0, Log),
            FreeParam::new("kd", 1e-5, 10.0, Log),
        ],
        "SMC" => vec![FreeParam::new("smc_lambda", 10.0, 1e5, Log), FreeParam::new("smc_eta", 1e-4, 10.0, Log)],
        "FOSMC" => fosmc(),
        "AFOSMC" => {
            let mut v = fosmc();
            v.push(FreeParam::new("gamma", 1e2, 1e8, Log));
            v.push(FreeParam::new("delta_a", 1e-3, 1.0, Log));
            v
        }
        other => bail!("{}", unknown_controller(other)),
    })
}

fn unknown_controller(name: &str) -> String {
    let close = CONTROLLERS.iter().find(|c| {
        c.eq_ignore_ascii_case(name) || crate::fmu::edit_distance(&c.to_lowercase(), &name.to_lowercase()) <= 2
    });
    format!(
        "unknown controller `{name}` (expected one of {}){}",
        CONTROLLERS.join(", "),
        close.map(|c| format!("; did you mean {c}?")).unwrap_or_default()
    )
}

/// Check a `--controller` name.
pub fn check_controller(name: &str) -> Result<()> {
    if CONTROLLERS.contains(&name) {
        Ok(())
    } else {
        bail!("--controller: {}", unknown_controller(name))
    }
}

/// `--free NAME=LO:HI[:log|lin]` as given.
#[derive(Debug, Clone, PartialEq)]
pub struct FreeSpec {
    pub name: String,
    pub lo: f64,
    pub hi: f64,
    pub scale: Option<Scale>,
    /// The text given, for the recorded command.
    pub text: String,
}

/// Parse `NAME=LO:HI` or `NAME=LO:HI:log` / `:lin`, checking the bounds.
pub fn parse_free(text: &str) -> Result<FreeSpec> {
    let ctx = || format!("--free {text}");
    let (name, range) =
        text.split_once('=').ok_or_else(|| anyhow!("{}: expected NAME=LO:HI, e.g. kp=0.01:1", ctx()))?;
    let name = name.trim();
    if name.is_empty() {
        bail!("{}: no parameter name", ctx());
    }
    let parts: Vec<&str> = range.split(':').map(str::trim).collect();
    if !(2..=3).contains(&parts.len()) {
        bail!("{}: expected NAME=LO:HI or NAME=LO:HI:log|lin", ctx());
    }
    let num = |s: &str, which: &str| -> Result<f64> {
        let v: f64 = s.parse().map_err(|_| anyhow!("{}: {which} `{s}` is not a number", ctx()))?;
        if !v.is_finite() {
            bail!("{}: {which} must be finite, got {s}", ctx());
        }
        Ok(v)
    };
    let (lo, hi) = (num(parts[0], "LO")?, num(parts[1], "HI")?);
    if lo >= hi {
        bail!("{}: LO = {lo} must be below HI = {hi}", ctx());
    }
    let scale = match parts.get(2) {
        None => None,
        Some(&"log") => Some(Scale::Log),
        Some(&"lin") => Some(Scale::Lin),
        Some(other) => bail!("{}: scale `{other}` is not log or lin", ctx()),
    };
    if scale == Some(Scale::Log) && lo <= 0.0 {
        bail!("{}: a log scale needs LO > 0, got {lo}", ctx());
    }
    Ok(FreeSpec { name: name.to_string(), lo, hi, scale, text: text.to_string() })
}

/// The free parameters: the controller's defaults with `--free` applied (a changed bound keeps the
/// default's scale; an added parameter is log-scaled when 0 < LO and HI >= 10 LO, else linear).
pub fn resolve_free(controller: &str, specs: &[FreeSpec], ctrl_fmu: &Fmu) -> Result<Vec<FreeParam>> {
    let mut free = default_free(controller)?;
    for s in specs {
        let var = ctrl_fmu.variable(&s.name).map_err(|e| anyhow!("--free {}: {e}", s.text))?;
        if var.causality != Causality::Parameter {
            bail!("--free {}: `{}` is {:?} of the controller FMU, not a parameter", s.text, s.name, var.causality);
        }
        if s.name == "algorithm" {
            bail!("--free {}: the algorithm is chosen with --controller", s.text);
        }
        if !matches!(var.ty, VarType::Real | VarType::Integer) {
            bail!(
                "--free {}: `{}` is a {} parameter; only Real and Integer parameters can be tuned",
                s.text,
                s.name,
                var.ty
            );
        }
        let scale = match (s.scale, free.iter().find(|f| f.name == s.name)) {
            (Some(sc), _) => sc,
            (None, Some(f)) if f.scale == Scale::Log && s.lo <= 0.0 => Scale::Lin,
            (None, Some(f)) => f.scale,
            (None, None) if s.lo > 0.0 && s.hi >= 10.0 * s.lo => Scale::Log,
            (None, None) => Scale::Lin,
        };
        let p = FreeParam::new(&s.name, s.lo, s.hi, scale);
        match free.iter_mut().find(|f| f.name == s.name) {
            Some(slot) => *slot = p,
            None => free.push(p),
        }
    }
    for f in &mut free {
        let var = ctrl_fmu.variable(&f.name).map_err(|e| anyhow!("free parameter {}: {e}", f.name))?;
        f.integer = var.ty == VarType::Integer;
        if f.integer && f.hi.floor() < f.lo.ceil() {
            bail!("--free {}: the Integer parameter has no whole number in [{}, {}]", f.name, f.lo, f.hi);
        }
    }
    Ok(free)
}

/// One scenario of the training set, ready to run.
#[derive(Clone)]
pub struct TrainItem {
    pub label: String,
    pub prepared: Prepared,
    pub scale: ReferenceScale,
}

/// The default training set: the paper's sines at 1, 50 and 100 Hz and the complex triangle on the
/// paper suite's stage ([`crate::paper::StageOptions`]), at the suite's full durations.
pub fn default_training(fmu_dir: &Path) -> Vec<(String, Scenario)> {
    let mut o = crate::paper::PaperOptions::new(Path::new("."));
    o.fmu_dir = fmu_dir.to_path_buf();
    let model = piezo_models::duhem::DuhemParams::nominal();
    let mut out = Vec::new();
    for f in [Some(1.0), Some(50.0), Some(100.0), None] {
        let mut s = crate::paper::stage_scenario(&o, &model, crate::paper::duration(f, false), 0.0);
        let label = match f {
            Some(f) => format!("sine_{f}hz"),
            None => "triangle".into(),
        };
        s.record = Some(Vec::new());
        s.reference = Some(match f {
            Some(f) => ReferenceSpec::paper_sine(f),
            None => ReferenceSpec::Triangle { vertices_um: None, segment_s: None },
        });
        s.name = Some(label.clone());
        s.origin = format!("tuning scenario {label} (the paper suite's stage)");
        out.push((label, s));
    }
    out
}

/// Robust scoring: N stage samples per candidate, scored by a percentile of their costs.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustScoring {
    pub samples: usize,
    pub spreads: Vec<Spread>,
    pub percentile: f64,
    pub seed: u64,
}

/// The tuning problem: training set, free parameters, cost.
pub struct Problem {
    pub controller: String,
    pub free: Vec<FreeParam>,
    pub items: Vec<TrainItem>,
    pub weights: CostWeights,
    pub robust: Option<RobustScoring>,
    /// Per item, per robust sample: the perturbed scenario.
    robust_items: Vec<Vec<Prepared>>,
}

/// One scenario's outcome in an evaluation (on the nominal stage).
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub label: String,
    pub summary: Option<RunSummary>,
    pub term: Term,
}

/// The result of evaluating one candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// What the optimiser minimises: the nominal cost, or the percentile of the sample costs.
    pub cost: f64,
    pub nominal_cost: f64,
    pub outcomes: Vec<Outcome>,
    /// The cost on each robust stage sample (empty without --robust).
    pub sample_costs: Vec<f64>,
}

impl Evaluation {
    pub fn failed_runs(&self) -> usize {
        self.outcomes.iter().filter(|o| o.term.failed.is_some()).count()
    }
}

impl Problem {
    /// Build the problem: prepare every scenario (FMUs loaded once), set the algorithm, compute
    /// the reference scales, resolve the free parameters and the robust samples.
    pub fn build(
        controller: &str,
        scenarios: Vec<(String, Scenario)>,
        free: &[FreeSpec],
        weights: CostWeights,
        robust: Option<RobustScoring>,
        fmus: &LoadedFmus,
    ) -> Result<Problem> {
        check_controller(controller)?;
        for (w, n) in [(weights.chattering, "--chattering-weight"), (weights.saturation, "--saturation-weight")] {
            if !(w.is_finite() && w >= 0.0) {
                bail!("{n} must be a finite number >= 0, got {w}");
            }
        }
        let free = resolve_free(controller, free, &fmus.controller)?;
        let mut items = Vec::new();
        for (label, mut s) in scenarios {
            s.controller.insert("algorithm".into(), controller.into());
            let p =
                prepare(&s, &PlantArgs::default(), Some(fmus)).with_context(|| format!("tuning scenario {label}"))?;
            let scale = ReferenceScale::of(&p)?;
            items.push(TrainItem { label, prepared: p, scale });
        }
        if items.is_empty() {
            bail!("no training scenario");
        }
        let mut robust_items = Vec::new();
        if let Some(r) = &robust {
            if r.samples == 0 {
                bail!("--robust must be at least 1 sample");
            }
            if !(r.percentile > 0.0 && r.percentile <= 100.0) {
                bail!("--percentile must lie in (0, 100], got {}", r.percentile);
            }
            check_spreads(&fmus.plant, &r.spreads)?;
            for it in &items {
                let base = base_values(&it.prepared, &r.spreads)?;
                let mut v = Vec::with_capacity(r.samples);
                for i in 0..r.samples as u64 {
                    v.push(perturbed(&it.prepared, &r.spreads, &sample_values(r.seed, i, &r.spreads, &base))?);
                }
                robust_items.push(v);
            }
        }
        Ok(Problem { controller: controller.into(), free, items, weights, robust, robust_items })
    }

    /// The starting values: the first scenario's (its value, or the FMU's start), inside the bounds.
    pub fn initial_values(&self) -> Result<Vec<f64>> {
        let p = &self.items[0].prepared;
        self.free
            .iter()
            .map(|f| {
                let v = super::metrics::param_f64(p, "controller", &f.name)?.clamp(f.lo, f.hi);
                Ok(if f.integer { v.round() } else { v })
            })
            .collect()
    }

    fn candidate(&self, p: &Prepared, values: &[f64]) -> Result<Prepared> {
        let mut q = p.clone();
        for (f, v) in self.free.iter().zip(values) {
            let tv = if f.integer { toml::Value::Integer(*v as i64) } else { toml::Value::Float(*v) };
            q.set_parameter("controller", &f.name, &tv)?;
        }
        Ok(q)
    }

    fn run_one(&self, p: &Prepared, scale: &ReferenceScale, values: &[f64]) -> (Option<RunSummary>, Term) {
        let out = self.candidate(p, values).and_then(|q| run_prepared(&q, &RunOptions::default()));
        match out {
            Ok(o) => {
                let t = term(&o.summary, scale, &self.weights);
                (Some(o.summary), t)
            }
            Err(e) => (None, rejected_term(format!("{e:#}"))),
        }
    }

    /// Evaluate one candidate (values in the order of [`Problem::free`]); its runs go through the
    /// current rayon pool.
    pub fn evaluate(&self, values: &[f64]) -> Evaluation {
        let n = self.items.len();
        let samples = self.robust.as_ref().map_or(0, |r| r.samples);
        // Job j < n: the nominal stage of item j; then sample i of item j at n + i n + j.
        let results: Vec<(Option<RunSummary>, Term)> = (0..n * (1 + samples))
            .into_par_iter()
            .map(|job| {
                let (j, i) = (job % n, job / n);
                let it = &self.items[j];
                let p = if i == 0 { &it.prepared } else { &self.robust_items[j][i - 1] };
                self.run_one(p, &it.scale, values)
            })
            .collect();
        let mean = |terms: &[(Option<RunSummary>, Term)]| terms.iter().map(|t| t.1.value).sum::<f64>() / n as f64;
        let nominal_cost = mean(&results[..n]);
        let sample_costs: Vec<f64> = (0..samples).map(|i| mean(&results[(i + 1) * n..(i + 2) * n])).collect();
        let cost = match &self.robust {
            Some(r) => quantile(&sample_costs, r.percentile / 100.0),
            None => nominal_cost,
        };
        let outcomes = results
            .into_iter()
            .take(n)
            .zip(&self.items)
            .map(|((summary, term), it)| Outcome { label: it.label.clone(), summary, term })
            .collect();
        Evaluation { cost, nominal_cost, outcomes, sample_costs }
    }
}

/// Everything `harness tune` needs.
#[derive(Debug, Clone)]
pub struct TuneOptions {
    pub controller: String,
    /// Training scenario files (empty: the default training set).
    pub scenarios: Vec<PathBuf>,
    pub free: Vec<FreeSpec>,
    pub budget: usize,
    pub weights: CostWeights,
    pub robust: Option<(usize, Vec<Spread>)>,
    pub percentile: f64,
    pub seed: u64,
    pub jobs: Option<usize>,
    /// Where TUNED.toml goes (the history and figure beside it).
    pub out: PathBuf,
    pub fmu_dir: PathBuf,
    pub progress: bool,
    /// The command recorded in TUNED.toml (None: [`TuneOptions::command`]).
    pub recorded_out: Option<PathBuf>,
    /// `--spread` as given (for the recorded command).
    pub spread_text: Option<String>,
    /// The FMU directory was given on the command line (then it is recorded).
    pub fmu_dir_given: bool,
}

impl TuneOptions {
    pub fn new(controller: &str, out: &Path) -> Self {
        TuneOptions {
            controller: controller.into(),
            scenarios: Vec::new(),
            free: Vec::new(),
            budget: DEFAULT_BUDGET,
            weights: CostWeights::default(),
            robust: None,
            percentile: DEFAULT_PERCENTILE,
            seed: DEFAULT_SEED,
            jobs: None,
            out: out.to_path_buf(),
            fmu_dir: crate::cli::package::default_fmu_dir(),
            progress: false,
            recorded_out: None,
            spread_text: None,
            fmu_dir_given: false,
        }
    }

    /// The command that reproduces this run, every setting explicit (the thread count is left out:
    /// it does not change the result).
    pub fn command(&self) -> String {
        let q = |s: &str| {
            if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=:,%+".contains(c)) {
                s.to_string()
            } else {
                format!("'{}'", s.replace('\'', "'\\''"))
            }
        };
        let mut c = format!("harness tune --controller {}", self.controller);
        for s in &self.scenarios {
            c += &format!(" --scenario {}", q(&s.display().to_string()));
        }
        for f in &self.free {
            c += &format!(" --free {}", q(&f.text));
        }
        c += &format!(
            " --budget {} --objective {} --chattering-weight {} --saturation-weight {}",
            self.budget,
            self.weights.objective.as_str(),
            self.weights.chattering,
            self.weights.saturation
        );
        if let Some((n, _)) = &self.robust {
            c += &format!(
                " --robust {n} --spread {} --percentile {}",
                q(self.spread_text.as_deref().unwrap_or("")),
                self.percentile
            );
        }
        c += &format!(" --seed {}", self.seed);
        if self.fmu_dir_given {
            c += &format!(" --fmu-dir {}", q(&self.fmu_dir.display().to_string()));
        }
        let out = self.recorded_out.as_ref().unwrap_or(&self.out);
        c += &format!(" --out {}", q(&out.display().to_string()));
        c
    }

    /// Check the options that need no FMU (before anything is loaded or written).
    pub fn check(&self) -> Result<()> {
        check_controller(&self.controller)?;
        if self.budget == 0 {
            bail!("--budget must be at least 1 evaluation, got 0");
        }
        if let Some((n, spreads)) = &self.robust {
            if *n == 0 {
                bail!("--robust must be at least 1 sample, got 0");
            }
            if spreads.is_empty() {
                bail!("--robust {n} needs --spread NAME=PCT%,...");
            }
        }
        if self.jobs == Some(0) {
            bail!("--jobs must be at least 1");
        }
        Ok(())
    }

    /// The problem these options describe.
    pub fn problem(&self) -> Result<Problem> {
        self.check()?;
        let fmus = LoadedFmus::load(&self.fmu_dir.join("PiezoStage.fmu"), &self.fmu_dir.join("StageController.fmu"))?;
        let scenarios = if self.scenarios.is_empty() {
            default_training(&self.fmu_dir)
        } else {
            self.scenarios
                .iter()
                .map(|p| {
                    let s = Scenario::load(p)?;
                    Ok((s.display_name(), s))
                })
                .collect::<Result<Vec<_>>>()?
        };
        let robust = self.robust.as_ref().map(|(n, sp)| RobustScoring {
            samples: *n,
            spreads: sp.clone(),
            percentile: self.percentile,
            seed: self.seed,
        });
        Problem::build(&self.controller, scenarios, &self.free, self.weights, robust, &fmus)
    }
}

/// One evaluation of the run, as the history lists it.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalRecord {
    pub generation: usize,
    pub values: Vec<f64>,
    pub evaluation: Evaluation,
}

/// What a tuning run produced.
pub struct TuneResult {
    pub problem: Problem,
    pub records: Vec<EvalRecord>,
    /// Index of the best record (the first of equal costs).
    pub best: usize,
    pub generations: usize,
    pub population: usize,
    pub stopped: String,
    /// SIGINT/SIGTERM stopped the run.
    pub interrupted: Option<i32>,
    pub command: String,
}

impl TuneResult {
    pub fn best_record(&self) -> &EvalRecord {
        &self.records[self.best]
    }
    pub fn initial(&self) -> &EvalRecord {
        &self.records[0]
    }
}

/// Reflect x into [0, 1] (period 2).
fn mirror(x: f64) -> f64 {
    let t = x.rem_euclid(2.0);
    if t <= 1.0 {
        t
    } else {
        2.0 - t
    }
}

struct Objective<'a> {
    problem: &'a Problem,
    log: Mutex<Vec<(Vec<f64>, Evaluation)>>,
    stop: AtomicBool,
    bar: Option<&'a indicatif::ProgressBar>,
    best: Mutex<f64>,
}

impl Objective<'_> {
    fn eval(&self, values: Vec<f64>) -> f64 {
        let e = self.problem.evaluate(&values);
        let c = e.cost;
        if let Some(b) = self.bar {
            let mut best = self.best.lock().unwrap_or_else(|p| p.into_inner());
            if c < *best {
                *best = c;
                b.set_message(format!("{c:.4}"));
            }
            b.inc(1);
        }
        self.log.lock().unwrap_or_else(|p| p.into_inner()).push((values, e));
        c
    }
}

impl cmaes::ParallelObjectiveFunction for &Objective<'_> {
    fn evaluate_parallel(&self, x: &cmaes::DVector<f64>) -> f64 {
        if self.stop.load(Ordering::Relaxed) || crate::hil::safety::SignalGuard::pending().is_some() {
            self.stop.store(true, Ordering::Relaxed);
            return f64::NAN; // ends the generation: CMA-ES stops on an invalid value
        }
        let values: Vec<f64> = self.problem.free.iter().zip(x.iter()).map(|(f, &z)| f.value(mirror(z))).collect();
        self.eval(values)
    }
}

/// Sort one generation's evaluations into a thread-independent order: by cost, then by the values.
fn order_generation(v: &mut [(Vec<f64>, Evaluation)]) {
    v.sort_by(|a, b| {
        a.1.cost.total_cmp(&b.1.cost).then_with(|| {
            a.0.iter().zip(&b.0).map(|(x, y)| x.total_cmp(y)).find(|o| o.is_ne()).unwrap_or(std::cmp::Ordering::Equal)
        })
    });
}

/// Run the tuning (nothing is written: see [`write_outputs`]).
pub fn tune(o: &TuneOptions) -> Result<TuneResult> {
    o.check()?;
    let problem = o.problem()?;
    let x0: Vec<f64> = problem.initial_values()?;
    let z0: Vec<f64> = problem.free.iter().zip(&x0).map(|(f, v)| f.z(*v)).collect();
    let dim = problem.free.len();
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(j) = o.jobs {
        b = b.num_threads(j.clamp(1, crate::paper::max_jobs()));
    }
    let pool = b.build().context("starting the worker threads")?;
    let bar = if o.progress && std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        let b = indicatif::ProgressBar::new(o.budget as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:40}] {pos}/{len} evaluations, best cost {msg}, {elapsed} (eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_prefix(format!("tune {}", o.controller));
        Some(b)
    } else {
        None
    };
    let obj = Objective {
        problem: &problem,
        log: Mutex::new(Vec::new()),
        stop: AtomicBool::new(false),
        bar: bar.as_ref(),
        best: Mutex::new(f64::INFINITY),
    };
    // Evaluation 0: the starting point.
    let first = pool.install(|| obj.problem.evaluate(&x0));
    if let Some(b) = &bar {
        b.set_message(format!("{:.4}", first.cost));
        b.inc(1);
    }
    *obj.best.lock().unwrap_or_else(|p| p.into_inner()) = first.cost;
    let mut records = vec![EvalRecord { generation: 0, values: x0.clone(), evaluation: first }];
    let mut stopped = String::new();
    let mut generations = 0;
    let mut population = 0;
    if crate::hil::safety::SignalGuard::pending().is_none() && o.budget > 1 {
        let opts = cmaes::CMAESOptions::new(z0, SIGMA0).seed(o.seed).tol_fun(1e-7).tol_fun_hist(1e-9).tol_x(1e-7);
        let mut cm = opts.build(&obj).map_err(|e| anyhow!("CMA-ES options: {e:?}"))?;
        population = cm.parameters().lambda();
        loop {
            if records.len() + population > o.budget {
                stopped = format!(
                    "budget: {} evaluations, the next generation of {population} would exceed {}",
                    records.len(),
                    o.budget
                );
                break;
            }
            let end = pool.install(|| cm.next_parallel());
            let mut gen: Vec<(Vec<f64>, Evaluation)> =
                std::mem::take(&mut *obj.log.lock().unwrap_or_else(|p| p.into_inner()));
            if obj.stop.load(Ordering::Relaxed) {
                break; // an interrupted generation is dropped whole
            }
            generations += 1;
            order_generation(&mut gen);
            records.extend(gen.into_iter().map(|(values, evaluation)| EvalRecord {
                generation: generations,
                values,
                evaluation,
            }));
            if let Some(t) = end {
                let why: Vec<String> = t.reasons.iter().map(|r| format!("{r:?}")).collect();
                stopped = format!("converged ({}) after {} evaluations", why.join(", "), records.len());
                break;
            }
        }
    } else if o.budget == 1 {
        stopped = "budget: 1 evaluation (the starting point)".into();
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let interrupted = crate::hil::safety::SignalGuard::pending();
    if let Some(sig) = interrupted {
        stopped = format!(
            "interrupted ({}) after {} evaluations: the best so far",
            crate::endpoint::signal_name(sig),
            records.len()
        );
    }
    let _ = dim;
    let best = records
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.evaluation.cost.total_cmp(&b.1.evaluation.cost).then(a.0.cmp(&b.0)))
        .map(|(i, _)| i)
        .unwrap_or(0);
    Ok(TuneResult { problem, records, best, generations, population, stopped, interrupted, command: o.command() })
}

/// The `[tune]` table of TUNED.toml.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TuneRecord {
    pub command: String,
    pub controller: String,
    pub optimiser: String,
    pub seed: u64,
    pub budget: usize,
    pub evaluations: usize,
    pub generations: usize,
    pub population: usize,
    pub stopped: String,
    pub objective: String,
    pub chattering_weight: f64,
    pub saturation_weight: f64,
    pub robust_samples: usize,
    #[serde(default)]
    pub robust_percentile: Option<f64>,
    #[serde(default)]
    pub spread: Vec<Spread>,
    pub training: Vec<String>,
    pub initial_cost: f64,
    pub final_cost: f64,
    /// The nominal-stage cost of the result (equal to final_cost without --robust).
    pub final_nominal_cost: f64,
    pub best_evaluation: usize,
    pub history: String,
    pub figure: String,
    pub free: Vec<FreeRecord>,
    pub scenario: Vec<ScenarioRecord>,
}

/// A free parameter's bounds, start and result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FreeRecord {
    pub name: String,
    pub lo: f64,
    pub hi: f64,
    pub scale: Scale,
    pub initial: f64,
    pub tuned: f64,
}

/// A training scenario's figures for the tuned gains (and the starting point's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioRecord {
    pub name: String,
    pub cost_term: f64,
    pub rms_um: f64,
    pub max_pct: f64,
    pub ma_um: f64,
    pub tv_u_v_per_s: f64,
    pub saturated_pct: f64,
    pub sigma_max_um: f64,
    /// Why the run failed ("" when it did not).
    pub failed: String,
    pub initial_cost_term: f64,
    pub initial_rms_um: f64,
}

/// TUNED.toml.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TunedFile {
    pub controller: toml::Table,
    pub tune: TuneRecord,
}

fn metric(o: &Outcome, f: impl Fn(&RunSummary) -> f64) -> f64 {
    o.summary.as_ref().map_or(f64::NAN, f)
}

/// The paths of the history CSV and the figure beside TUNED.toml.
pub fn beside(out: &Path) -> (PathBuf, PathBuf) {
    let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "tuned".into());
    let dir = out.parent().map(Path::to_path_buf).unwrap_or_default();
    (dir.join(format!("{stem}.history.csv")), dir.join(format!("{stem}.convergence.svg")))
}

impl TuneResult {
    /// The `[controller]` table: the algorithm and the tuned values.
    pub fn controller_table(&self) -> toml::Table {
        let mut t = toml::Table::new();
        t.insert("algorithm".into(), self.problem.controller.clone().into());
        for (f, v) in self.problem.free.iter().zip(&self.best_record().values) {
            t.insert(f.name.clone(), if f.integer { toml::Value::Integer(*v as i64) } else { toml::Value::Float(*v) });
        }
        t
    }

    pub fn file(&self, o: &TuneOptions) -> TunedFile {
        let (h, fig) = beside(o.recorded_out.as_ref().unwrap_or(&o.out));
        let name = |p: &Path| p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let best = self.best_record();
        let init = self.initial();
        let p = &self.problem;
        TunedFile {
            controller: self.controller_table(),
            tune: TuneRecord {
                command: self.command.clone(),
                controller: p.controller.clone(),
                optimiser: format!(
                    "CMA-ES (cmaes crate 0.2), population {}, initial step {SIGMA0} in normalised coordinates, \
                     mirror boundaries",
                    self.population
                ),
                seed: o.seed,
                budget: o.budget,
                evaluations: self.records.len(),
                generations: self.generations,
                population: self.population,
                stopped: self.stopped.clone(),
                objective: p.weights.objective.as_str().into(),
                chattering_weight: p.weights.chattering,
                saturation_weight: p.weights.saturation,
                robust_samples: p.robust.as_ref().map_or(0, |r| r.samples),
                robust_percentile: p.robust.as_ref().map(|r| r.percentile),
                spread: p.robust.as_ref().map(|r| r.spreads.clone()).unwrap_or_default(),
                training: p.items.iter().map(|i| i.label.clone()).collect(),
                initial_cost: init.evaluation.cost,
                final_cost: best.evaluation.cost,
                final_nominal_cost: best.evaluation.nominal_cost,
                best_evaluation: self.best,
                history: name(&h),
                figure: name(&fig),
                free: p
                    .free
                    .iter()
                    .enumerate()
                    .map(|(k, f)| FreeRecord {
                        name: f.name.clone(),
                        lo: f.lo,
                        hi: f.hi,
                        scale: f.scale,
                        initial: init.values[k],
                        tuned: best.values[k],
                    })
                    .collect(),
                scenario: best
                    .evaluation
                    .outcomes
                    .iter()
                    .zip(&init.evaluation.outcomes)
                    .map(|(b, i)| ScenarioRecord {
                        name: b.label.clone(),
                        cost_term: b.term.value,
                        rms_um: metric(b, |s| s.metrics.rms_um),
                        max_pct: metric(b, |s| s.metrics.max_pct),
                        ma_um: metric(b, |s| s.metrics.ma_um),
                        tv_u_v_per_s: metric(b, |s| s.tv_u_v_per_s),
                        saturated_pct: metric(b, |s| s.saturated_pct),
                        sigma_max_um: metric(b, |s| s.sigma_max_um),
                        failed: b.term.failed.clone().unwrap_or_default(),
                        initial_cost_term: i.term.value,
                        initial_rms_um: metric(i, |s| s.metrics.rms_um),
                    })
                    .collect(),
            },
        }
    }

    /// The cost history: one row per evaluation.
    pub fn history_csv(&self) -> String {
        let mut s = String::from("evaluation,generation,cost,nominal_cost,failed_runs,best_cost");
        for f in &self.problem.free {
            s += &format!(",{}", f.name);
        }
        s.push('\n');
        let mut best = f64::INFINITY;
        for (i, r) in self.records.iter().enumerate() {
            best = best.min(r.evaluation.cost);
            s += &format!(
                "{i},{},{:?},{:?},{},{best:?}",
                r.generation,
                r.evaluation.cost,
                r.evaluation.nominal_cost,
                r.evaluation.failed_runs()
            );
            for v in &r.values {
                s += &format!(",{v:?}");
            }
            s.push('\n');
        }
        s
    }

    /// The convergence figure: best cost so far and each generation's best against evaluations.
    pub fn convergence_svg(&self) -> Result<String> {
        use plotters::prelude::*;
        let mut best = f64::INFINITY;
        let mut so_far = Vec::new();
        let mut gen_best: Vec<(f64, f64)> = Vec::new();
        for (i, r) in self.records.iter().enumerate() {
            best = best.min(r.evaluation.cost);
            so_far.push((i as f64, best));
            let c = r.evaluation.cost;
            match gen_best.last_mut() {
                Some(last) if self.records[i - 1].generation == r.generation => last.1 = last.1.min(c),
                _ => gen_best.push((i as f64, c)),
            }
        }
        // Failures (cost >= 100) would flatten the picture: clip them to the top of the range.
        let top = gen_best.iter().skip(1).map(|p| p.1).fold(so_far.first().map_or(1.0, |p| p.1), f64::max);
        let top = top.min(super::metrics::FAIL_COST);
        let clip = |v: Vec<(f64, f64)>| v.into_iter().map(|(x, y)| (x, y.min(top))).collect();
        let series = vec![
            crate::paper::plot::Series {
                label: "best cost of each generation".into(),
                color: crate::paper::plot::palette(0),
                points: clip(gen_best),
            },
            crate::paper::plot::Series {
                label: "best cost so far".into(),
                color: crate::paper::plot::palette(1),
                points: clip(so_far),
            },
        ];
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, (900, 520)).into_drawing_area();
            root.fill(&WHITE)?;
            let title = format!(
                "harness tune --controller {}: {} evaluations (costs above {top:.2} drawn at the top)",
                self.problem.controller,
                self.records.len()
            );
            crate::paper::plot::lines(&root, &title, "evaluation", "cost", &series)?;
            root.present()?;
        }
        Ok(svg)
    }
}

/// Write TUNED.toml, the history CSV and the figure (each atomically; the files are all rendered
/// first, so an error writes none).
pub fn write_outputs(r: &TuneResult, o: &TuneOptions) -> Result<Vec<PathBuf>> {
    let file = r.file(o);
    let body = toml::to_string(&file).context("TUNED.toml")?;
    let text = format!(
        "# Written by `harness tune`: StageController parameters for {c}, found by CMA-ES against the cost of\n\
         # `harness tune --help` (README \"Tuning\"). [controller] is what `harness run --controller-params`,\n\
         # a scenario's `controller_params`, `harness paper --controller-params` and `harness package\n\
         # --controller-params` read; [tune] records how it was found ([tune] command reproduces it).\n\n{body}",
        c = r.problem.controller
    );
    let history = r.history_csv();
    let svg = r.convergence_svg()?;
    // An interrupted tuning does not replace an earlier result: it goes beside it.
    let out = if r.interrupted.is_some() { crate::util::partial_path(&o.out) } else { o.out.clone() };
    let (h, f) = beside(&out);
    crate::util::write_atomic(&out, text.as_bytes())?;
    crate::util::write_atomic(&h, history.as_bytes())?;
    crate::util::write_atomic(&f, svg.as_bytes())?;
    Ok(vec![out, h, f])
}

/// Read TUNED.toml (or any file with a `[controller]` table and optionally `[tune]`): the
/// `[controller]` table.
pub fn read_controller_params(path: &Path) -> Result<toml::Table> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read controller parameters {}", path.display()))?;
    let v: toml::Table = toml::from_str(&text).map_err(|e| anyhow!("{}: not valid TOML: {e}", path.display()))?;
    for k in v.keys() {
        if k != "controller" && k != "tune" {
            bail!("{}: unknown table or key `{k}` (a TUNED.toml has [controller] and [tune])", path.display());
        }
    }
    match v.get("controller") {
        Some(toml::Value::Table(t)) => Ok(t.clone()),
        Some(_) => bail!("{}: `controller` must be a table", path.display()),
        None => bail!("{}: no [controller] table (write one, or produce the file with `harness tune`)", path.display()),
    }
}

/// Read a whole TUNED.toml written by `harness tune`.
pub fn read_tuned(path: &Path) -> Result<TunedFile> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    toml::from_str(&text).map_err(|e| anyhow!("{}: not a TUNED.toml written by `harness tune`: {e}", path.display()))
}

/// The controller's algorithm in a `[controller]` table (an item name or its number).
pub fn algorithm_of(table: &toml::Table, path: &Path) -> Result<String> {
    match table.get("algorithm") {
        Some(toml::Value::String(s)) => {
            let up = s.to_ascii_uppercase();
            if CONTROLLERS.contains(&up.as_str()) {
                Ok(up)
            } else {
                bail!("{}: [controller] algorithm: {}", path.display(), unknown_controller(s))
            }
        }
        Some(toml::Value::Integer(i)) if (1..=4).contains(i) => Ok(CONTROLLERS[*i as usize - 1].to_string()),
        Some(v) => bail!("{}: [controller] algorithm = {v} is not one of {}", path.display(), CONTROLLERS.join(", ")),
        None => bail!("{}: [controller] has no `algorithm`", path.display()),
    }
}
