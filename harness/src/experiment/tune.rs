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
//! **Default free parameters and bounds** ([`default_free`]): see `harness tune --help` (and
//! `harness tune --help`).
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

use anyhow::{anyhow, bail, Context, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::metrics::{quantile, rejected_term, term, CostWeights, ReferenceScale, Term, FAIL_COST};
use super::prepare::{prepare, LoadedFmus, Prepared};
use super::robust::{base_values, check_spreads, perturbed, sample_values, Spread};
use super::run::{run_prepared, RunOptions, RunSummary};
use super::scenario::{ReferenceSpec, Scenario};
use super::uncertainty::{Split, Stage, UncertaintySet};
use crate::fmu::{Causality, Fmu, VarType};
use crate::hil::PlantArgs;

/// The StageController's `algorithm` items (the controllers of Table 2 and AFOSMC).
pub const CONTROLLERS: [&str; 4] = piezo_models::control::Algorithm::NAMES;

/// A controller `--controller` takes: an `algorithm` of the StageController with some of its
/// variant parameters fixed (the rungs of the ablation ladder, docs/tuning.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rung {
    pub name: &'static str,
    pub algorithm: &'static str,
    /// Parameters the rung fixes (written into TUNED.toml's [controller] with the tuned ones).
    pub fixed: &'static [(&'static str, Fixed)],
    pub what: &'static str,
}

/// A fixed parameter value of a [`Rung`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fixed {
    Real(f64),
    Bool(bool),
    Item(&'static str),
}

impl Fixed {
    pub fn toml(self) -> toml::Value {
        match self {
            Fixed::Real(v) => toml::Value::Float(v),
            Fixed::Bool(b) => toml::Value::Boolean(b),
            Fixed::Item(s) => toml::Value::String(s.into()),
        }
    }
}

/// Every controller `harness tune --controller` takes, from the simplest rung to the paper's.
pub const RUNGS: [Rung; 8] = [
    Rung { name: "PID", algorithm: "PID", fixed: &[], what: "eq. 44 (Table 2's PID)" },
    Rung {
        name: "FF-PI",
        algorithm: "PID",
        fixed: &[("pid_feedforward", Fixed::Bool(true)), ("kd", Fixed::Real(0.0))],
        what: "the inverse-model feedforward plus PI",
    },
    Rung { name: "SMC", algorithm: "SMC", fixed: &[], what: "eq. 45 with sgn (Table 2's SMC)" },
    Rung { name: "SMC-BL", algorithm: "SMC", fixed: &[], what: "eq. 45 with a boundary layer (smc_boundary tuned)" },
    Rung {
        name: "ISMC-2P",
        algorithm: "FOSMC",
        fixed: &[("r", Fixed::Real(0.0))],
        what: "the integer-order surface (r = 0) with the two-power reaching law",
    },
    Rung {
        name: "FOSMC-LIN",
        algorithm: "FOSMC",
        fixed: &[("reaching_law", Fixed::Item("Linear"))],
        what: "the fractional surface with the linear reaching law u2 = k_lin sigma",
    },
    Rung { name: "FOSMC", algorithm: "FOSMC", fixed: &[], what: "eqs. 19-22 (Table 2's FOSMC)" },
    Rung { name: "AFOSMC", algorithm: "AFOSMC", fixed: &[], what: "FOSMC plus the adaptive disturbance bound" },
];

impl Rung {
    /// Set the rung's algorithm and fixed parameters in a `[controller]` table.
    pub fn apply(&self, table: &mut toml::Table) {
        table.insert("algorithm".into(), self.algorithm.into());
        for (n, v) in self.fixed {
            table.insert((*n).into(), v.toml());
        }
    }
}

/// The rung named `name` (exactly as listed).
pub fn rung(name: &str) -> Result<&'static Rung> {
    RUNGS.iter().find(|r| r.name == name).ok_or_else(|| anyhow!("--controller: {}", unknown_controller(name)))
}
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
        "FF-PI" => vec![FreeParam::new("kp", 1e-3, 10.0, Log), FreeParam::new("ki", 1e-5, 10.0, Log)],
        "SMC" => vec![FreeParam::new("smc_lambda", 10.0, 1e5, Log), FreeParam::new("smc_eta", 1e-4, 10.0, Log)],
        "SMC-BL" => vec![
            FreeParam::new("smc_lambda", 10.0, 1e5, Log),
            FreeParam::new("smc_eta", 1e-4, 10.0, Log),
            FreeParam::new("smc_boundary", 1e-3, 10.0, Log),
        ],
        "FOSMC" => fosmc(),
        "ISMC-2P" => fosmc().into_iter().filter(|f| f.name != "r").collect(),
        "FOSMC-LIN" => vec![
            FreeParam::new("lambda", 0.1, 1e5, Log),
            FreeParam::new("r", 0.01, 0.99, Lin),
            FreeParam::new("k_lin", 1.0, 1e6, Log),
        ],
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
    let names: Vec<&str> = RUNGS.iter().map(|r| r.name).collect();
    let close = crate::fmu::close_names(name, names.iter().copied()).into_iter().next();
    format!(
        "unknown controller `{name}` (expected one of {}){}",
        names.join(", "),
        close.map(|c| format!("; did you mean {c}?")).unwrap_or_default()
    )
}

/// Check a `--controller` name (a rung of [`RUNGS`]).
pub fn check_controller(name: &str) -> Result<()> {
    rung(name).map(|_| ())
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
    let fixed = rung(controller)?.fixed;
    for (k, s) in specs.iter().enumerate() {
        if let Some(d) = specs[..k].iter().find(|d| d.name == s.name) {
            bail!("--free {} and --free {}: `{}` is given twice", d.text, s.text, s.name);
        }
        if fixed.iter().any(|(n, _)| *n == s.name) {
            bail!("--free {}: `{}` is fixed by --controller {controller} (tune its own rung instead)", s.text, s.name);
        }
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
        let (min, max) = (var.min.unwrap_or(f64::NEG_INFINITY), var.max.unwrap_or(f64::INFINITY));
        if f.lo < min || f.hi > max {
            bail!(
                "--free {}={}:{}: the bounds leave the controller FMU's declared range of `{}` [{}, {}]",
                f.name,
                f.lo,
                f.hi,
                f.name,
                var.min.map_or("-inf".into(), |v| v.to_string()),
                var.max.map_or("inf".into(), |v| v.to_string())
            );
        }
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

/// The run and metric window of each default training scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TrainingWindows {
    /// One period of every reference after a short settling time ([`TrainingWindows::span`]):
    /// the training costs of the full windows at half the steps (`harness/tests/tune.rs` measures
    /// the agreement).
    #[default]
    Short,
    /// The paper suite's runs: the first period dropped, then the suite's window.
    Full,
}

impl TrainingWindows {
    /// (settling time, metric window) in s for a sine of `f` Hz (None: the triangle); None for
    /// the paper suite's run.
    pub fn span(self, f: Option<f64>) -> Option<(f64, f64)> {
        match (self, f) {
            (TrainingWindows::Full, _) => None,
            // The sine starts at rest at its minimum and the loop settles in a few ms; the
            // hysteresis' first rise from u = 0 is the loop's own rising branch. (Half a period
            // is not enough: the rise and the fall differ.)
            (TrainingWindows::Short, Some(f)) if f <= 1.0 => Some((0.05, 1.0)),
            // Five and ten periods after one period (the suite: 24 and 48).
            (TrainingWindows::Short, Some(_)) => Some((0.02, 0.1)),
            // One 1.6 s period of the triangle.
            (TrainingWindows::Short, None) => Some((0.05, 1.6)),
        }
    }
}

/// The default training set: the paper's sines at 1, 50 and 100 Hz and the complex triangle on the
/// paper suite's stage ([`super::stage::StageOptions`]), over `windows`.
pub fn default_training(fmu_dir: &Path, windows: TrainingWindows) -> Vec<(String, Scenario)> {
    let stage = super::stage::StageOptions::default();
    let model = piezo_models::duhem::DuhemParams::nominal();
    let mut out = Vec::new();
    for f in [Some(1.0), Some(50.0), Some(100.0), None] {
        let span = windows.span(f);
        let duration = span.map_or(super::stage::duration(f, false), |(settle, w)| settle + w);
        let mut s = super::stage::scenario(&stage, fmu_dir, None, Path::new("."), &model, duration, 0.0);
        if let Some((settle, _)) = span {
            s.metrics.start = Some(settle);
        }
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

/// How a candidate's runs become its cost.
#[derive(Debug, Clone, PartialEq)]
pub enum Scoring {
    /// The mean term over the training scenarios on the nominal stage alone (`--nominal`).
    Nominal,
    /// A percentile over the stages (`percentile` 100 is the worst stage); a candidate that fails
    /// on any stage at any reference is infeasible ([`infeasible_cost`]).
    Robust(RobustScoring),
}

/// Robust scoring: the stages a candidate is scored on and how.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustScoring {
    /// The stages besides the nominal one (training stages of the uncertainty set, or `--spread`
    /// samples).
    pub samples: usize,
    /// `--spread` (legacy shorthand; empty with an uncertainty set).
    pub spreads: Vec<Spread>,
    pub percentile: f64,
    /// Seed of the stage draws.
    pub seed: u64,
    /// The uncertainty set's file (None: `--spread`).
    pub uncertainty: Option<String>,
    /// The nominal stage counts in the percentile (with an uncertainty set).
    pub include_nominal: bool,
}

/// One stage of the training set: its draw and its prepared runs, one per training scenario.
#[derive(Clone)]
pub struct TrainStage {
    pub stage: Stage,
    pub runs: Vec<Prepared>,
}

/// The tuning problem: training set, free parameters, cost.
pub struct Problem {
    pub controller: String,
    pub free: Vec<FreeParam>,
    /// The training scenarios on the nominal stage.
    pub items: Vec<TrainItem>,
    pub weights: CostWeights,
    pub scoring: Scoring,
    /// The robust stages (empty with [`Scoring::Nominal`]).
    pub stages: Vec<TrainStage>,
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
    /// What the optimiser minimises: the nominal cost, or the percentile of the stage costs.
    pub cost: f64,
    /// NaN when racing stopped the candidate before the nominal stage.
    pub nominal_cost: f64,
    /// The nominal stage's runs (a summary of None: not run, or rejected).
    pub outcomes: Vec<Outcome>,
    /// The cost on each robust stage (NaN: not run, racing stopped the candidate first).
    pub sample_costs: Vec<f64>,
    /// The first failed run of an infeasible candidate: "stage, scenario: why".
    pub infeasible: Option<String>,
    /// Racing stopped the candidate: its cost is a lower bound above the race's cut.
    pub raced: bool,
    /// Runs done.
    pub runs: usize,
}

impl Evaluation {
    pub fn failed_runs(&self) -> usize {
        self.outcomes.iter().filter(|o| o.term.failed.is_some()).count()
    }

    /// Fully evaluated and no run failed.
    pub fn feasible(&self) -> bool {
        self.infeasible.is_none() && !self.raced
    }
}

/// How one generation is raced: the stages in this order (hardest first), and a candidate stops
/// once the lower bound of its percentile exceeds `cut` (the previous generation's median).
#[derive(Debug, Clone, PartialEq)]
pub struct RacePlan {
    /// Indices into the scored stages (0 = the nominal stage with an uncertainty set).
    pub order: Vec<usize>,
    pub cut: f64,
}

/// The cost of an infeasible candidate: above every feasible cost (a feasible cost is a mean of
/// logarithms and penalties, far below [`FAIL_COST`]), graded so the search can climb out: by the
/// share of the runs it survived before the first failure and by how badly that run failed.
pub fn infeasible_cost(survived: usize, total: usize, failed: &Term) -> f64 {
    let how_bad = if failed.value.is_finite() { (failed.value - FAIL_COST).clamp(0.0, FAIL_COST) } else { FAIL_COST };
    let left = (total - survived.min(total)) as f64 / total.max(1) as f64;
    FAIL_COST + 0.5 * FAIL_COST * left + 0.5 * how_bad
}

/// The lower bound of the type-7 `q`-quantile of `n` values from the `known` ones. The quantile
/// interpolates between the order statistics s[lo] and s[lo+1] with non-negative weights; each is
/// at least the same-ranked-from-the-top value of any subset, so the same interpolation of those
/// is a bound, and the exact quantile once the unknown values are all below the known ones (None
/// while too few are known).
pub fn quantile_lower_bound(known: &[f64], n: usize, q: f64) -> Option<f64> {
    let h = (n - 1) as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let frac = h - lo as f64;
    let from_top = n - lo; // s[lo] is the from_top-th largest of all n
    if known.len() < from_top {
        return None;
    }
    let mut s = known.to_vec();
    s.sort_by(|a, b| b.total_cmp(a));
    let below = s[from_top - 1];
    if frac == 0.0 || from_top < 2 {
        return Some(below);
    }
    let above = s[from_top - 2];
    Some(if above.is_infinite() { above } else { below + frac * (above - below) })
}

impl Problem {
    /// Build the problem: prepare every scenario (FMUs loaded once), set the algorithm, compute
    /// the reference scales, resolve the free parameters and the robust stages.
    pub fn build(
        controller: &str,
        scenarios: Vec<(String, Scenario)>,
        free: &[FreeSpec],
        weights: CostWeights,
        robust: Option<(RobustScoring, Option<UncertaintySet>)>,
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
        let r = rung(controller)?;
        for (label, mut s) in scenarios {
            r.apply(&mut s.controller);
            let mut p =
                prepare(&s, &PlantArgs::default(), Some(fmus)).with_context(|| format!("tuning scenario {label}"))?;
            p.memoise_reference()?;
            if p.hil.plant != crate::hil::PlantKind::Fmu {
                bail!(
                    "tuning scenario {label}: the plant is a DAQ ([hil] plant = {:?}): tuning runs the plant FMU",
                    p.hil.plant
                );
            }
            let scale = ReferenceScale::of(&p)?;
            items.push(TrainItem { label, prepared: p, scale });
        }
        if items.is_empty() {
            bail!("no training scenario");
        }
        let mut stages = Vec::new();
        let scoring = match robust {
            None => Scoring::Nominal,
            Some((r, set)) => {
                if r.samples == 0 {
                    bail!("--robust must be at least 1 sample");
                }
                if !(r.percentile > 0.0 && r.percentile <= 100.0) {
                    bail!("--percentile must lie in (0, 100] (or max), got {}", r.percentile);
                }
                match &set {
                    Some(set) => {
                        for stage in set.stages(Split::Train, r.samples as u64) {
                            let runs = items.iter().map(|it| set.apply(&it.prepared, &stage)).collect::<Result<_>>()?;
                            stages.push(TrainStage { stage, runs });
                        }
                    }
                    None => {
                        check_spreads(&fmus.plant, &r.spreads)?;
                        let bases: Vec<Vec<f64>> =
                            items.iter().map(|it| base_values(&it.prepared, &r.spreads)).collect::<Result<_>>()?;
                        for i in 0..r.samples as u64 {
                            let mut runs = Vec::new();
                            let mut values = Vec::new();
                            for (it, base) in items.iter().zip(&bases) {
                                let v = sample_values(r.seed, i, &r.spreads, base);
                                runs.push(perturbed(&it.prepared, &r.spreads, &v)?);
                                values = r.spreads.iter().map(|s| s.name.clone()).zip(v).collect();
                            }
                            let stage = Stage { split: "spread".into(), index: i, seed: r.seed, values };
                            stages.push(TrainStage { stage, runs });
                        }
                    }
                }
                Scoring::Robust(r)
            }
        };
        Ok(Problem { controller: controller.into(), free, items, weights, scoring, stages })
    }

    /// The robust settings (None with [`Scoring::Nominal`]).
    pub fn robust(&self) -> Option<&RobustScoring> {
        match &self.scoring {
            Scoring::Robust(r) => Some(r),
            Scoring::Nominal => None,
        }
    }

    /// The stages that count in the percentile: (index into the nominal-first list, runs).
    fn scored(&self) -> Vec<&[Prepared]> {
        let nominal: Vec<&[Prepared]> = match self.robust() {
            Some(r) if r.include_nominal => vec![&[]],
            _ => Vec::new(),
        };
        nominal.into_iter().chain(self.stages.iter().map(|s| s.runs.as_slice())).collect()
    }

    /// The number of scored stages.
    pub fn scored_len(&self) -> usize {
        self.scored().len()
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

    fn outcomes(&self, results: Vec<(Option<RunSummary>, Term)>) -> Vec<Outcome> {
        results
            .into_iter()
            .zip(&self.items)
            .map(|((summary, term), it)| Outcome { label: it.label.clone(), summary, term })
            .collect()
    }

    /// Evaluate one candidate (values in the order of [`Problem::free`]) with the natural stage
    /// order and no cut.
    pub fn evaluate(&self, values: &[f64]) -> Evaluation {
        let plan = RacePlan { order: (0..self.scored_len()).collect(), cut: f64::INFINITY };
        self.evaluate_raced(values, &plan)
    }

    /// Nominal scoring: the scenarios in parallel on the current rayon pool, the mean term.
    fn evaluate_nominal(&self, values: &[f64]) -> Evaluation {
        let n = self.items.len();
        let results: Vec<(Option<RunSummary>, Term)> = (0..n)
            .into_par_iter()
            .map(|j| self.run_one(&self.items[j].prepared, &self.items[j].scale, values))
            .collect();
        let cost = results.iter().map(|t| t.1.value).sum::<f64>() / n as f64;
        Evaluation {
            cost,
            nominal_cost: cost,
            outcomes: self.outcomes(results),
            sample_costs: Vec::new(),
            infeasible: None,
            raced: false,
            runs: n,
        }
    }

    /// Evaluate one candidate. Nominal scoring: the scenarios in parallel on the current rayon
    /// pool, the mean term. Robust scoring: the nominal stage, then the stages in the plan's
    /// order, a stage's runs in order, stopping at the first failed run (infeasible) or once the
    /// percentile's lower bound is above the plan's cut (raced); the outcome depends on the
    /// candidate and the plan alone, never on the threads.
    pub fn evaluate_raced(&self, values: &[f64], plan: &RacePlan) -> Evaluation {
        let n = self.items.len();
        let Some(r) = self.robust() else {
            return self.evaluate_nominal(values);
        };
        let scored = self.scored();
        let total = n * (scored.len() + usize::from(!r.include_nominal));
        let mut runs = 0;
        let mut sample_costs = vec![f64::NAN; scored.len()];
        let mut eval = Evaluation {
            cost: f64::NAN,
            nominal_cost: f64::NAN,
            outcomes: Vec::new(),
            sample_costs: Vec::new(),
            infeasible: None,
            raced: false,
            runs: 0,
        };
        // The stage list: the nominal one first (always run: its outcomes are the record's), then
        // the scored ones in the plan's order.
        let nominal_slot = r.include_nominal.then_some(0);
        let mut sequence: Vec<Option<usize>> = vec![None];
        sequence.extend(plan.order.iter().filter(|&&k| Some(k) != nominal_slot).map(|&k| Some(k)));
        let prepared = |p: usize, j: usize| match sequence[p] {
            Some(k) if Some(k) != nominal_slot => &scored[k][j],
            _ => &self.items[j].prepared,
        };
        let mut terms = Vec::with_capacity(n);
        let mut results: Vec<Option<(Option<RunSummary>, Term)>> = vec![None; n];
        // Taken in order as if run one after another: what follows a failed run is dropped.
        let take = |p: usize, j: usize, (summary, t): (Option<RunSummary>, Term)| -> bool {
            let slot = sequence[p];
            runs += 1;
            if let Some(why) = &t.failed {
                let stage = match slot {
                    Some(k) if Some(k) != nominal_slot => self.stages[k - usize::from(r.include_nominal)].stage.label(),
                    _ => "nominal".into(),
                };
                eval.infeasible = Some(format!("{stage}, {}: {why}", self.items[j].label));
                eval.cost = infeasible_cost(runs - 1, total, &t);
            }
            terms.push(t.value);
            results[j] = Some((summary, t));
            if eval.infeasible.is_none() && j + 1 < n {
                return true;
            }
            let stage_cost = terms.iter().sum::<f64>() / n as f64;
            if slot.is_none() {
                eval.nominal_cost = if terms.len() == n { stage_cost } else { f64::NAN };
                // Not run (the candidate failed before): no term, no failure of its own.
                let done = std::mem::replace(&mut results, vec![None; n])
                    .into_iter()
                    .map(|r| {
                        r.unwrap_or_else(|| {
                            (None, Term { value: f64::NAN, failed: None, ..rejected_term(String::new()) })
                        })
                    })
                    .collect();
                eval.outcomes = self.outcomes(done);
                if let Some(k) = nominal_slot {
                    sample_costs[k] = eval.nominal_cost;
                }
            } else if let Some(k) = slot {
                if terms.len() == n {
                    sample_costs[k] = stage_cost;
                }
            }
            terms.clear();
            if eval.infeasible.is_some() {
                return false;
            }
            let known: Vec<f64> = sample_costs.iter().copied().filter(|c| !c.is_nan()).collect();
            if let Some(lb) = quantile_lower_bound(&known, scored.len(), r.percentile / 100.0) {
                if lb > plan.cut && known.len() < scored.len() {
                    eval.raced = true;
                    eval.cost = lb;
                    return false;
                }
            }
            true
        };
        staged_runs(sequence.len(), n, |p, j| self.run_one(prepared(p, j), &self.items[j].scale, values), take);
        if eval.infeasible.is_none() && !eval.raced {
            eval.cost = quantile(&sample_costs, r.percentile / 100.0);
        }
        eval.sample_costs = sample_costs;
        eval.runs = runs;
        eval
    }
}

/// A run of [`staged_runs`]: not started, started by some thread, or done.
enum Cell<T> {
    Free,
    Running,
    Done(T),
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Start run `i` unless a thread already did.
fn claim<T>(cells: &[Mutex<Cell<T>>], i: usize) -> bool {
    let mut c = lock(&cells[i]);
    let free = matches!(*c, Cell::Free);
    if free {
        *c = Cell::Running;
    }
    free
}

/// Runs (stage p, run j) of `stages` stages of `n` runs, handed to `take` in order (stage by
/// stage, each in run order) until it returns false: the outcome of a loop on one thread, on any
/// number of threads. Idle threads run ahead: the runs of the current and the next stage are
/// offered to them (the last run of a stage first), and a run one of them started is waited for,
/// never repeated. A thread with work of its own never takes an offer, so a candidate stopped
/// early (raced, infeasible) costs extra runs only where a thread had nothing else to do.
fn staged_runs<T: Send>(
    stages: usize,
    n: usize,
    run: impl Fn(usize, usize) -> T + Sync,
    mut take: impl FnMut(usize, usize, T) -> bool + Send,
) {
    let cells: Vec<Mutex<Cell<T>>> = (0..stages * n).map(|_| Mutex::new(Cell::Free)).collect();
    let stop = AtomicBool::new(false);
    rayon::scope(|sc| {
        let (cells, stop, run) = (&cells, &stop, &run);
        // Spawned tasks are stolen oldest first: the last run of a stage first.
        let offer = |p: usize| {
            for j in (0..n).rev().filter(|_| p < stages) {
                sc.spawn(move |_| {
                    if !stop.load(Ordering::Relaxed) && claim(cells, p * n + j) {
                        let r = run(p, j);
                        *lock(&cells[p * n + j]) = Cell::Done(r);
                    }
                });
            }
        };
        offer(0);
        'stages: for p in 0..stages {
            offer(p + 1);
            for j in 0..n {
                let i = p * n + j;
                let r = if claim(cells, i) {
                    run(p, j)
                } else {
                    loop {
                        if let Cell::Done(r) = std::mem::replace(&mut *lock(&cells[i]), Cell::Running) {
                            break r;
                        }
                        // Meanwhile, whatever else there is to do (often the next run).
                        if rayon::yield_now() != Some(rayon::Yield::Executed) {
                            std::thread::yield_now();
                        }
                    }
                };
                if !take(p, j, r) {
                    break 'stages;
                }
            }
        }
        stop.store(true, Ordering::Relaxed);
    });
}

/// What a candidate is trained on.
#[derive(Debug, Clone, PartialEq)]
pub enum Training {
    /// The nominal stage and training stages of an uncertainty set (the default:
    /// `scenarios/uncertainty.toml`).
    Uncertainty(PathBuf),
    /// `--robust N --spread ...`: N samples of relative spreads around the training scenarios.
    Spread(Vec<Spread>),
    /// `--nominal`: the training scenarios alone.
    Nominal,
}

/// Everything `harness tune` needs.
#[derive(Debug, Clone)]
pub struct TuneOptions {
    pub controller: String,
    /// Training scenario files (empty: the default training set).
    pub scenarios: Vec<PathBuf>,
    /// The default training set's windows (`--full-windows`: the paper suite's).
    pub windows: TrainingWindows,
    pub free: Vec<FreeSpec>,
    /// Evaluations per seed.
    pub budget: usize,
    pub weights: CostWeights,
    pub training: Training,
    /// Robust stages besides the nominal one (None: the uncertainty set's `train_stages`).
    pub stages: Option<usize>,
    pub percentile: f64,
    /// Seeds of the optimiser: one run each, the best by training cost kept.
    pub seeds: Vec<u64>,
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

/// Default `--seeds` of robust tuning.
pub const DEFAULT_SEEDS: [u64; 3] = [1, 2, 3];

impl TuneOptions {
    /// Robust tuning on the committed uncertainty set, three seeds.
    pub fn new(controller: &str, out: &Path) -> Self {
        TuneOptions {
            controller: controller.into(),
            scenarios: Vec::new(),
            windows: TrainingWindows::default(),
            free: Vec::new(),
            budget: DEFAULT_BUDGET,
            weights: CostWeights::default(),
            training: Training::Uncertainty(super::uncertainty::default_path()),
            stages: None,
            percentile: DEFAULT_PERCENTILE,
            seeds: DEFAULT_SEEDS.to_vec(),
            jobs: None,
            out: out.to_path_buf(),
            fmu_dir: crate::util::default_fmu_dir(),
            progress: false,
            recorded_out: None,
            spread_text: None,
            fmu_dir_given: false,
        }
    }

    /// Today's single-stage tuning (`--nominal`, one seed).
    pub fn nominal(controller: &str, out: &Path) -> Self {
        TuneOptions { training: Training::Nominal, seeds: vec![DEFAULT_SEED], ..TuneOptions::new(controller, out) }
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
        if self.scenarios.is_empty() && self.windows == TrainingWindows::Full {
            c += " --full-windows";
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
        let root = crate::util::workspace_root();
        match &self.training {
            Training::Nominal => c += " --nominal",
            Training::Uncertainty(p) => {
                let shown = p.strip_prefix(&root).unwrap_or(p);
                c += &format!(" --uncertainty {}", q(&shown.display().to_string()));
                if let Some(n) = self.stages {
                    c += &format!(" --robust {n}");
                }
            }
            Training::Spread(_) => {
                c += &format!(
                    " --robust {} --spread {}",
                    self.stages.unwrap_or(0),
                    q(self.spread_text.as_deref().unwrap_or(""))
                )
            }
        }
        if self.training != Training::Nominal {
            c += &format!(" --percentile {}", self.percentile);
        }
        let seeds: Vec<String> = self.seeds.iter().map(u64::to_string).collect();
        c += &format!(" --seeds {}", seeds.join(","));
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
        if self.budget > MAX_BUDGET {
            bail!("--budget {} is more than the {MAX_BUDGET} evaluations a run may have", self.budget);
        }
        if self.stages == Some(0) {
            bail!("--robust must be at least 1 stage, got 0");
        }
        if self.stages.is_some_and(|n| n > MAX_STAGES) {
            bail!(
                "--robust {} is more than the {MAX_STAGES} stages a candidate may be run on",
                self.stages.unwrap_or(0)
            );
        }
        if let Training::Spread(spreads) = &self.training {
            if spreads.is_empty() {
                bail!("--spread: no NAME=PCT% given");
            }
            if self.stages.is_none() {
                bail!("--spread needs --robust N (the number of stage samples)");
            }
        }
        if self.training != Training::Nominal && !(self.percentile > 0.0 && self.percentile <= 100.0) {
            bail!("--percentile must lie in (0, 100] (or max), got {}", self.percentile);
        }
        if self.seeds.is_empty() {
            bail!("--seeds: no seed given");
        }
        if let Some(s) = self.seeds.iter().find(|s| **s > i64::MAX as u64) {
            bail!("--seed {s} is above {} (TUNED.toml records seeds as TOML integers)", i64::MAX);
        }
        if let Some(d) = self.seeds.iter().enumerate().find(|(i, s)| self.seeds[..*i].contains(s)) {
            bail!("--seeds: seed {} is given twice", d.1);
        }
        if self.jobs == Some(0) {
            bail!("--jobs must be at least 1");
        }
        Ok(())
    }

    /// Every file a tuning run reads (its output must be none of them): the scenario files, the
    /// files they name (FMUs, controller parameters, PARAMS.toml, tables), the uncertainty set and
    /// the FMU directory's FMUs.
    pub fn inputs(&self) -> Result<Vec<PathBuf>> {
        let mut v = vec![self.fmu_dir.join("PiezoStage.fmu"), self.fmu_dir.join("StageController.fmu")];
        if let Training::Uncertainty(p) = &self.training {
            v.push(p.clone());
        }
        for p in &self.scenarios {
            v.push(p.clone());
            v.extend(Scenario::load(p)?.files());
        }
        Ok(v)
    }

    /// The problem these options describe.
    pub fn problem(&self) -> Result<Problem> {
        self.check()?;
        let fmus = LoadedFmus::load(&self.fmu_dir.join("PiezoStage.fmu"), &self.fmu_dir.join("StageController.fmu"))?;
        let scenarios = if self.scenarios.is_empty() {
            default_training(&self.fmu_dir, self.windows)
        } else {
            self.scenarios
                .iter()
                .map(|p| {
                    let s = Scenario::load(p)?;
                    Ok((s.display_name(), s))
                })
                .collect::<Result<Vec<_>>>()?
        };
        let robust = match &self.training {
            Training::Nominal => None,
            Training::Spread(sp) => Some((
                RobustScoring {
                    samples: self.stages.unwrap_or(0),
                    spreads: sp.clone(),
                    percentile: self.percentile,
                    seed: self.seeds[0],
                    uncertainty: None,
                    include_nominal: false,
                },
                None,
            )),
            Training::Uncertainty(path) => {
                // Resolved against the first training scenario on the nominal stage.
                let first = scenarios.first().context("no training scenario")?;
                let base = prepare(&first.1, &PlantArgs::default(), Some(&fmus))
                    .with_context(|| format!("tuning scenario {}", first.0))?;
                let file = super::uncertainty::UncertaintyFile::load(path)?;
                let root = crate::util::workspace_root();
                let shown = path.strip_prefix(&root).unwrap_or(path).display().to_string();
                let set = file.resolve(&shown, &base)?;
                let n = self.stages.unwrap_or(set.train_stages as usize);
                if n == 0 || n > MAX_STAGES {
                    bail!("{shown}: train_stages must lie in 1..={MAX_STAGES}, got {n}");
                }
                Some((
                    RobustScoring {
                        samples: n,
                        spreads: Vec::new(),
                        percentile: self.percentile,
                        seed: set.seed,
                        uncertainty: Some(shown),
                        include_nominal: true,
                    },
                    Some(set),
                ))
            }
        };
        Problem::build(&self.controller, scenarios, &self.free, self.weights, robust, &fmus)
    }
}

/// Most `--budget` (evaluations per seed): far beyond what CMA-ES needs for these problems.
pub const MAX_BUDGET: usize = 1_000_000;
/// Most robust stages per candidate.
pub const MAX_STAGES: usize = 10_000;

/// One evaluation of the run, as the history lists it.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalRecord {
    pub generation: usize,
    /// The optimiser's seed and its restart (0: the first CMA-ES run).
    pub seed: u64,
    pub restart: usize,
    pub values: Vec<f64>,
    pub evaluation: Evaluation,
}

/// One seed's run of the optimiser (with its IPOP restarts).
pub struct SeedRun {
    pub seed: u64,
    pub records: Vec<EvalRecord>,
    /// Index of the best record (the first of equal costs; never a raced one).
    pub best: usize,
    pub generations: usize,
    /// The first run's population (each restart doubles it).
    pub population: usize,
    pub restarts: usize,
    pub stopped: String,
}

/// What a tuning run produced.
pub struct TuneResult {
    pub problem: Problem,
    /// One per seed, in the order given.
    pub runs: Vec<SeedRun>,
    /// The run kept: the lowest training cost of the seeds' results.
    pub chosen: usize,
    /// SIGINT/SIGTERM stopped the run.
    pub interrupted: Option<i32>,
    pub command: String,
}

impl TuneResult {
    pub fn chosen_run(&self) -> &SeedRun {
        &self.runs[self.chosen]
    }
    pub fn best_record(&self) -> &EvalRecord {
        let r = self.chosen_run();
        &r.records[r.best]
    }
    pub fn initial(&self) -> &EvalRecord {
        &self.runs[0].records[0]
    }
    /// Evaluations of every seed.
    pub fn evaluations(&self) -> usize {
        self.runs.iter().map(|r| r.records.len()).sum()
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
    /// The race of the running generation (set before it starts).
    plan: Mutex<RacePlan>,
    stop: AtomicBool,
    bar: Option<&'a indicatif::ProgressBar>,
    best: Mutex<f64>,
}

impl Objective<'_> {
    fn eval(&self, values: Vec<f64>) -> f64 {
        let plan = self.plan.lock().unwrap_or_else(|p| p.into_inner()).clone();
        let e = self.problem.evaluate_raced(&values, &plan);
        let c = e.cost;
        if let Some(b) = self.bar {
            let mut best = self.best.lock().unwrap_or_else(|p| p.into_inner());
            if c < *best && e.feasible() {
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
        if self.stop.load(Ordering::Relaxed) || crate::runtime::safety::SignalGuard::pending().is_some() {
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

/// The best record: the lowest cost of the fully evaluated ones (the first of equal costs).
fn best_of(records: &[EvalRecord]) -> usize {
    records
        .iter()
        .enumerate()
        .filter(|(_, r)| !r.evaluation.raced)
        .min_by(|a, b| a.1.evaluation.cost.total_cmp(&b.1.evaluation.cost).then(a.0.cmp(&b.0)))
        .map(|(i, _)| i)
        .unwrap_or(0)
}

/// The next generation's race: the scored stages hardest first for the best so far, cut at the
/// median cost of the generation just done (the candidates above it are the worse half, whose
/// exact costs CMA-ES weighs least).
fn race_plan(problem: &Problem, records: &[EvalRecord], last_generation: &[f64]) -> RacePlan {
    let k = problem.scored_len();
    let mut order: Vec<usize> = (0..k).collect();
    if let Some(best) = records.get(best_of(records)) {
        let c = &best.evaluation.sample_costs;
        order.sort_by(|&a, &b| {
            let (x, y) = (c.get(a).copied().unwrap_or(f64::NAN), c.get(b).copied().unwrap_or(f64::NAN));
            y.total_cmp(&x).then(a.cmp(&b))
        });
    }
    let cut = if last_generation.is_empty() { f64::INFINITY } else { quantile(last_generation, 0.5) };
    RacePlan { order, cut }
}

/// Seed of restart `r` of a seed's run (restart 0 is the seed itself).
fn restart_seed(seed: u64, r: usize) -> u64 {
    seed ^ (r as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// One seed's run: CMA-ES from the starting point, then IPOP restarts (population doubled, mean
/// drawn uniformly in the normalised box) while the budget allows another generation.
fn run_seed(obj: &Objective<'_>, pool: &rayon::ThreadPool, x0: &[f64], seed: u64, budget: usize) -> Result<SeedRun> {
    let problem = obj.problem;
    let z0: Vec<f64> = problem.free.iter().zip(x0).map(|(f, v)| f.z(*v)).collect();
    *obj.plan.lock().unwrap_or_else(|p| p.into_inner()) =
        RacePlan { order: (0..problem.scored_len()).collect(), cut: f64::INFINITY };
    // Evaluation 0: the starting point.
    let first = pool.install(|| problem.evaluate(x0));
    if let Some(b) = obj.bar {
        b.inc(1);
    }
    let mut records = vec![EvalRecord { generation: 0, seed, restart: 0, values: x0.to_vec(), evaluation: first }];
    let mut stopped = String::new();
    let (mut generations, mut population, mut restarts) = (0, 0, 0);
    let mut last_gen: Vec<f64> = Vec::new();
    'restarts: for r in 0.. {
        if crate::runtime::safety::SignalGuard::pending().is_some() || budget <= 1 {
            break;
        }
        let mean = if r == 0 {
            z0.clone()
        } else {
            let mut g = piezo_models::rng::Rng::new(restart_seed(seed, r));
            (0..z0.len()).map(|_| g.uniform()).collect()
        };
        let mut opts = cmaes::CMAESOptions::new(mean, SIGMA0)
            .seed(restart_seed(seed, r))
            .tol_fun(1e-7)
            .tol_fun_hist(1e-9)
            .tol_x(1e-7);
        if r > 0 {
            opts.population_size = population << r;
        }
        let mut cm = opts.build(obj).map_err(|e| anyhow!("CMA-ES options: {e:?}"))?;
        let lambda = cm.parameters().lambda();
        if r == 0 {
            population = lambda;
        }
        loop {
            if records.len() + lambda > budget {
                stopped = format!(
                    "budget: {} evaluations, the next generation of {lambda} would exceed {budget}",
                    records.len()
                );
                break 'restarts;
            }
            *obj.plan.lock().unwrap_or_else(|p| p.into_inner()) = race_plan(problem, &records, &last_gen);
            let end = pool.install(|| cm.next_parallel());
            let mut gen: Vec<(Vec<f64>, Evaluation)> =
                std::mem::take(&mut *obj.log.lock().unwrap_or_else(|p| p.into_inner()));
            if obj.stop.load(Ordering::Relaxed) {
                break 'restarts; // an interrupted generation is dropped whole
            }
            generations += 1;
            order_generation(&mut gen);
            last_gen = gen.iter().map(|g| g.1.cost).collect();
            records.extend(gen.into_iter().map(|(values, evaluation)| EvalRecord {
                generation: generations,
                seed,
                restart: r,
                values,
                evaluation,
            }));
            if let Some(t) = end {
                let why: Vec<String> = t.reasons.iter().map(|x| format!("{x:?}")).collect();
                stopped = format!("converged ({}) after {} evaluations", why.join(", "), records.len());
                restarts = r + 1;
                last_gen.clear();
                continue 'restarts; // IPOP: a new run with twice the population
            }
        }
    }
    if budget == 1 {
        stopped = "budget: 1 evaluation (the starting point)".into();
    }
    if restarts > 0 {
        stopped = format!("{stopped} ({restarts} IPOP restart(s) before)");
    }
    let best = best_of(&records);
    Ok(SeedRun { seed, records, best, generations, population, restarts, stopped })
}

/// Run the tuning (nothing is written: see [`write_outputs`]).
pub fn tune(o: &TuneOptions) -> Result<TuneResult> {
    o.check()?;
    let problem = o.problem()?;
    let x0: Vec<f64> = problem.initial_values()?;
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(j) = o.jobs {
        b = b.num_threads(j.clamp(1, crate::util::max_jobs()));
    }
    let pool = b.build().context("starting the worker threads")?;
    let bar = if o.progress && std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        let b = indicatif::ProgressBar::new((o.budget * o.seeds.len()) as u64);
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
        plan: Mutex::new(RacePlan { order: Vec::new(), cut: f64::INFINITY }),
        stop: AtomicBool::new(false),
        bar: bar.as_ref(),
        best: Mutex::new(f64::INFINITY),
    };
    let mut runs = Vec::new();
    for &seed in &o.seeds {
        if !runs.is_empty() && crate::runtime::safety::SignalGuard::pending().is_some() {
            break;
        }
        runs.push(run_seed(&obj, &pool, &x0, seed, o.budget)?);
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let interrupted = crate::runtime::safety::SignalGuard::pending();
    if let (Some(sig), Some(last)) = (interrupted, runs.last_mut()) {
        last.stopped = format!(
            "interrupted ({}) after {} evaluations: the best so far",
            crate::endpoint::signal_name(sig),
            last.records.len()
        );
    }
    let chosen = (0..runs.len())
        .min_by(|&a, &b| {
            let c = |i: usize| runs[i].records[runs[i].best].evaluation.cost;
            c(a).total_cmp(&c(b)).then(a.cmp(&b))
        })
        .unwrap_or(0);
    Ok(TuneResult { problem, runs, chosen, interrupted, command: o.command() })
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
    /// The default training set's windows: "short" (one period after a settling time) or "full"
    /// (the paper suite's runs); absent for training scenario files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training_windows: Option<String>,
    pub initial_cost: f64,
    pub final_cost: f64,
    /// The nominal-stage cost of the result (equal to final_cost without --robust).
    pub final_nominal_cost: f64,
    pub best_evaluation: usize,
    pub history: String,
    pub figure: String,
    pub free: Vec<FreeRecord>,
    pub scenario: Vec<ScenarioRecord>,
    /// `uncertainty`, `spread` or `nominal`.
    #[serde(default)]
    pub training_mode: String,
    /// The uncertainty set's file ("" without one).
    #[serde(default)]
    pub uncertainty: String,
    /// The seeds of the optimiser (one run each) and what each found.
    #[serde(default)]
    pub seeds: Vec<u64>,
    #[serde(default)]
    pub seed_run: Vec<SeedRecord>,
    /// The stages the result was scored on, with every drawn value and the result's cost there.
    #[serde(default)]
    pub stage: Vec<StageRecord>,
    /// Free parameters whose result lies on (within 1 % of the range of) a bound.
    #[serde(default)]
    pub at_bound: Vec<String>,
}

/// One seed's run in TUNED.toml.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedRecord {
    pub seed: u64,
    pub evaluations: usize,
    pub restarts: usize,
    pub final_cost: f64,
    pub stopped: String,
    pub values: Vec<f64>,
}

/// One training stage in TUNED.toml: split, index, seed and drawn values (names in the set's
/// order), and the result's cost on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageRecord {
    pub split: String,
    pub index: u64,
    pub seed: u64,
    pub cost: f64,
    pub names: Vec<String>,
    pub values: Vec<f64>,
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
    /// "lower" or "upper" when the result lies within 1 % of the range of that bound, else "".
    #[serde(default)]
    pub at_bound: String,
}

impl FreeParam {
    /// "lower", "upper" or "" (module documentation of [`FreeRecord::at_bound`]).
    pub fn at_bound(&self, v: f64) -> &'static str {
        let z = self.z(v);
        if z <= AT_BOUND {
            "lower"
        } else if z >= 1.0 - AT_BOUND {
            "upper"
        } else {
            ""
        }
    }
}

/// A result within this share of the (normalised) range of a bound is flagged as on the bound.
pub const AT_BOUND: f64 = 0.01;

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
        rung(&self.problem.controller).expect("a problem's controller is a rung").apply(&mut t);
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
                    "CMA-ES (cmaes crate 0.2) with IPOP restarts (population doubled), first population {}, \
                     initial step {SIGMA0} in normalised coordinates, mirror boundaries, racing",
                    self.chosen_run().population
                ),
                seed: self.chosen_run().seed,
                budget: o.budget,
                evaluations: self.evaluations(),
                generations: self.chosen_run().generations,
                population: self.chosen_run().population,
                stopped: self.chosen_run().stopped.clone(),
                objective: p.weights.objective.as_str().into(),
                chattering_weight: p.weights.chattering,
                saturation_weight: p.weights.saturation,
                robust_samples: p.robust().map_or(0, |r| r.samples),
                robust_percentile: p.robust().map(|r| r.percentile),
                spread: p.robust().map(|r| r.spreads.clone()).unwrap_or_default(),
                training: p.items.iter().map(|i| i.label.clone()).collect(),
                training_windows: o.scenarios.is_empty().then(|| {
                    match o.windows {
                        TrainingWindows::Short => "short",
                        TrainingWindows::Full => "full",
                    }
                    .to_string()
                }),
                initial_cost: init.evaluation.cost,
                final_cost: best.evaluation.cost,
                final_nominal_cost: best.evaluation.nominal_cost,
                best_evaluation: self.chosen_run().best,
                history: name(&h),
                figure: name(&fig),
                free: self.free_records(),
                scenario: self.scenario_records(),
                training_mode: match p.robust() {
                    None => "nominal",
                    Some(r) if r.uncertainty.is_some() => "uncertainty",
                    Some(_) => "spread",
                }
                .into(),
                uncertainty: p.robust().and_then(|r| r.uncertainty.clone()).unwrap_or_default(),
                seeds: self.runs.iter().map(|r| r.seed).collect(),
                seed_run: self.seed_records(),
                stage: self.stage_records(),
                at_bound: self.at_bound(),
            },
        }
    }

    /// Each free parameter: its range, Table 1's value and the tuned one.
    fn free_records(&self) -> Vec<FreeRecord> {
        let (p, best, init) = (&self.problem, self.best_record(), self.initial());
        p.free
            .iter()
            .enumerate()
            .map(|(k, f)| FreeRecord {
                name: f.name.clone(),
                lo: f.lo,
                hi: f.hi,
                scale: f.scale,
                initial: init.values[k],
                tuned: best.values[k],
                at_bound: f.at_bound(best.values[k]).into(),
            })
            .collect()
    }

    /// Each training scenario at the tuned and at Table 1's values.
    fn scenario_records(&self) -> Vec<ScenarioRecord> {
        let (best, init) = (self.best_record(), self.initial());
        best.evaluation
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
            .collect()
    }

    /// How each seed's run ended.
    fn seed_records(&self) -> Vec<SeedRecord> {
        self.runs
            .iter()
            .map(|r| SeedRecord {
                seed: r.seed,
                evaluations: r.records.len(),
                restarts: r.restarts,
                final_cost: r.records[r.best].evaluation.cost,
                stopped: r.stopped.clone(),
                values: r.records[r.best].values.clone(),
            })
            .collect()
    }

    /// The tuned values on a bound of their range, with the bound.
    fn at_bound(&self) -> Vec<String> {
        let (p, best) = (&self.problem, self.best_record());
        p.free
            .iter()
            .zip(&best.values)
            .filter(|(f, v)| !f.at_bound(**v).is_empty())
            .map(|(f, v)| {
                format!(
                    "{} = {v} ({} bound {})",
                    f.name,
                    f.at_bound(*v),
                    if f.at_bound(*v) == "lower" { f.lo } else { f.hi }
                )
            })
            .collect()
    }

    /// The scored stages with the result's cost on each.
    fn stage_records(&self) -> Vec<StageRecord> {
        let p = &self.problem;
        let Some(r) = p.robust() else { return Vec::new() };
        let costs = &self.best_record().evaluation.sample_costs;
        let nominal = r.include_nominal.then(Stage::nominal);
        nominal
            .into_iter()
            .chain(p.stages.iter().map(|s| s.stage.clone()))
            .zip(costs)
            .map(|(st, c)| StageRecord {
                split: st.split.clone(),
                index: st.index,
                seed: st.seed,
                cost: *c,
                names: st.values.iter().map(|v| v.0.clone()).collect(),
                values: st.values.iter().map(|v| v.1).collect(),
            })
            .collect()
    }

    /// The cost history: one row per evaluation of every seed (evaluation numbered per seed).
    pub fn history_csv(&self) -> String {
        let mut s = String::from("evaluation,generation,cost,nominal_cost,failed_runs,best_cost");
        for f in &self.problem.free {
            s += &format!(",{}", f.name);
        }
        s += ",seed,restart,raced,feasible,runs\n";
        for run in &self.runs {
            let mut best = f64::INFINITY;
            for (i, r) in run.records.iter().enumerate() {
                let e = &r.evaluation;
                if !e.raced {
                    best = best.min(e.cost);
                }
                s += &format!("{i},{},{:?},{:?},{},{best:?}", r.generation, e.cost, e.nominal_cost, e.failed_runs());
                for v in &r.values {
                    s += &format!(",{v:?}");
                }
                s +=
                    &format!(",{},{},{},{},{}\n", r.seed, r.restart, u8::from(e.raced), u8::from(e.feasible()), e.runs);
            }
        }
        s
    }

    /// The convergence figure: each seed's best cost so far, and the kept seed's best of each
    /// generation, against evaluations.
    pub fn convergence_svg(&self) -> Result<String> {
        use plotters::prelude::*;
        let mut series = Vec::new();
        let mut top = f64::NEG_INFINITY;
        for (k, run) in self.runs.iter().enumerate() {
            let mut best = f64::INFINITY;
            let mut so_far = Vec::new();
            let mut gen_best: Vec<(f64, f64)> = Vec::new();
            for (i, r) in run.records.iter().enumerate() {
                let c = r.evaluation.cost;
                if !r.evaluation.raced {
                    best = best.min(c);
                }
                so_far.push((i as f64, best));
                match gen_best.last_mut() {
                    Some(last) if i > 0 && run.records[i - 1].generation == r.generation => last.1 = last.1.min(c),
                    _ => gen_best.push((i as f64, c)),
                }
            }
            top = gen_best.iter().skip(1).map(|p| p.1).fold(so_far.first().map_or(top, |p| p.1.max(top)), f64::max);
            if k == self.chosen {
                series.push(("best cost of each generation".to_string(), gen_best));
            }
            series.push((format!("best cost so far, seed {}", run.seed), so_far));
        }
        // Failures (cost >= 100) would flatten the picture: clip them to the top of the range.
        let top = top.min(super::metrics::FAIL_COST);
        let series: Vec<crate::chart::Series> = series
            .into_iter()
            .enumerate()
            .map(|(k, (label, pts))| crate::chart::Series {
                label,
                color: crate::chart::palette(k),
                points: pts.into_iter().map(|(x, y)| (x, y.min(top))).collect(),
            })
            .collect();
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, (900, 520)).into_drawing_area();
            root.fill(&WHITE)?;
            let title = format!(
                "harness tune --controller {}: {} evaluations (costs above {top:.2} drawn at the top)",
                self.problem.controller,
                self.evaluations()
            );
            crate::chart::lines(&root, &title, "evaluation", "cost", &series)?;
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
         # `harness tune --help` (docs/tuning.md). [controller] is what `harness run --controller-params`,\n\
         # a scenario's `controller_params`, `harness paper --controller-params` and `harness package\n\
         # --controller-params` read; [tune] records how it was found ([tune] command reproduces it).\n\n{body}",
        c = r.problem.controller
    );
    let history = r.history_csv();
    let svg = r.convergence_svg()?;
    // An interrupted tuning does not replace an earlier result: it goes beside it.
    let out = if r.interrupted.is_some() { crate::util::partial_path(&o.out) } else { o.out.clone() };
    let (h, f) = beside(&out);
    // The three files are one result: replaced together or not at all.
    crate::util::write_atomic_all(&[(&out, text.as_bytes()), (&h, history.as_bytes()), (&f, svg.as_bytes())])?;
    Ok(vec![out, h, f])
}

/// Read TUNED.toml (or any file with a `[controller]` table and optionally `[tune]`): the
/// `[controller]` table.
pub fn read_controller_params(path: &Path) -> Result<toml::Table> {
    let text = crate::util::read_text(path, "controller parameters", crate::util::MAX_TEXT_BYTES)?;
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
    let text = crate::util::read_text(path, "tuned parameters", crate::util::MAX_TEXT_BYTES)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn staged_runs_are_taken_as_one_loop_would_take_them() {
        let steps = [10_500u64, 1_200, 1_200, 16_500];
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            // Stop at every (stage, run) of 5 stages, and never.
            for stop_at in (0..20).map(Some).chain([None]) {
                let ran = Mutex::new(Vec::new());
                let mut taken = Vec::new();
                pool.install(|| {
                    staged_runs(
                        5,
                        4,
                        |p, j| {
                            lock(&ran).push(p * 4 + j);
                            std::thread::sleep(std::time::Duration::from_micros(steps[j] / 50));
                            p * 4 + j
                        },
                        |p, j, r| {
                            assert_eq!(r, p * 4 + j, "a run's own result");
                            taken.push(r);
                            Some(r) != stop_at
                        },
                    )
                });
                let want: Vec<usize> = (0..=stop_at.unwrap_or(19)).collect();
                assert_eq!(taken, want, "{threads} threads, stop at {stop_at:?}");
                let mut ran = ran.into_inner().unwrap();
                ran.sort_unstable();
                let n = ran.len();
                ran.dedup();
                assert_eq!(ran.len(), n, "a run ran twice");
                assert!(want.iter().all(|i| ran.contains(i)));
                // Ahead by at most the rest of the stage and the next one.
                let last = *want.last().unwrap();
                assert!(ran.iter().all(|&i| i < (last / 4 + 2) * 4), "{ran:?} beyond {last}");
                if threads == 1 {
                    assert_eq!(ran, want, "one thread never runs ahead");
                }
            }
        }
    }
}
