//! `harness paper`: the paper's experimental section (section 5) on the FMUs, with no hardware.
//!
//! The suite: Table 2 (PID, SMC, FOSMC at 1, 50 and 100 Hz on 18 sin(2 pi f t - pi/2) + 18 µm),
//! the complex triangular wave (SMC and FOSMC, with the sliding-surface bounds; Fig. 11) and
//! payloads 0-500 g at 1, 50 and 100 Hz (FOSMC; Fig. 12). Every run is a [`Scenario`] through the
//! shared closed loop with its own FMU instances, so runs are independent: they run in parallel
//! (rayon) and give bit-identical results to a serial run.
//!
//! Beside Table 1's gains, every controller runs with gains tuned by `harness tune` (the same
//! optimiser, budget, training set and cost for all; the committed `scenarios/tuned/*.toml`, or
//! retuned with `--retune`): tuned Table 2, triangle and payloads, held-out noise seeds and a Monte
//! Carlo of stages ([`crate::experiment::robust`]) for both gain sets.
//!
//! The plant is a "credible stage" ([`StageOptions`], docs/design.md, "The credible stage of `harness paper`"), not the controller's own
//! model: a 1.5 kHz flexure mode whose frequency falls with the payload, seeded sensor noise,
//! 16-bit converters, one sample of computation delay and a plant whose a1, a2, alpha differ from
//! the controller's internal model.
pub mod ablation;
pub mod disturbance;
pub mod export;
pub mod margins;
pub mod plot;
pub mod report;
pub mod robust_plot;
pub mod sweep;

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use piezo_models::duhem::DuhemParams;
use rayon::prelude::*;
use serde::Serialize;

use crate::experiment::uncertainty::{Split, UncertaintySet};
use crate::experiment::{
    prepare, run_prepared, LoadedFmus, ReferenceSpec, RunOptions, RunOutput, RunSummary, Scenario,
};
use crate::hil::{PlantArgs, PlantKind};

/// The controllers of Table 2, as the controller FMU's `algorithm` items: the paper's three and
/// the adaptive FOSMC its section 6 announces.
pub const CONTROLLERS: [&str; 4] = crate::experiment::tune::CONTROLLERS;
/// The paper's own comparison (its Table 2, rankings and improvements).
pub const PAPER_CONTROLLERS: [&str; 3] = ["PID", "SMC", "FOSMC"];
/// The triangle runs: the sliding-mode controllers.
pub const TRIANGLE_CONTROLLERS: [&str; 3] = ["SMC", "FOSMC", "AFOSMC"];
/// The payload runs: the paper's FOSMC and the adaptive one.
pub const LOAD_CONTROLLERS: [&str; 2] = ["FOSMC", "AFOSMC"];
pub const FREQUENCIES: [f64; 3] = [1.0, 50.0, 100.0];
pub const PAYLOADS_G: [f64; 6] = [0.0, 100.0, 200.0, 300.0, 400.0, 500.0];
/// The controllers with tuned gains (AFOSMC, the paper's future item, beside the three of Table 2).
pub const TUNED_CONTROLLERS: [&str; 4] = CONTROLLERS;
/// Noise seeds of the held-out runs (the suite and the tuning use seed 1).
pub const HELDOUT_SEEDS: [i32; 3] = [2, 3, 4];
/// Test stages of the uncertainty set the comparison is judged on (`--robust-samples`; `--quick`:
/// [`ROBUST_SAMPLES_QUICK`]).
pub const ROBUST_SAMPLES: usize = 200;
pub const ROBUST_SAMPLES_QUICK: usize = 50;
/// The references of the test set: Table 2's sines and the triangle (None).
pub const TEST_REFERENCES: [Option<f64>; 4] = [Some(1.0), Some(50.0), Some(100.0), None];

pub use crate::experiment::stage::{duration, stage_scenario_plant, StageOptions};
pub use crate::util::{cap_jobs, max_jobs};

/// A reference's short label (`1hz`, `50hz`, `100hz`, `triangle`).
pub fn reference_label(f: Option<f64>) -> String {
    match f {
        Some(f) => format!("{f}hz"),
        None => "triangle".into(),
    }
}

/// Which experiment a run belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    Table2,
    Triangle,
    Load,
    /// The disturbance experiments ([`disturbance`]).
    PhiStep,
    PayloadStep,
    Noise,
    /// Table 2's sines with other noise seeds.
    HeldOut,
    /// The Monte Carlo of stages.
    Robust,
    /// The ablation ladder's rungs beyond [`TUNED_CONTROLLERS`] on the test stages ([`ablation`]).
    Ablation,
    /// The frequency sweep of every tuned rung ([`sweep`]).
    Sweep,
}

/// Which gains a run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Gains {
    /// The FMU defaults (Table 1's gains, FOSMC with lambda = 10).
    Table1,
    /// The tuned file of the controller.
    Tuned,
}

impl Gains {
    pub fn as_str(self) -> &'static str {
        match self {
            Gains::Table1 => "table1",
            Gains::Tuned => "tuned",
        }
    }
}

/// One run of the suite.
#[derive(Debug, Clone)]
pub struct SuiteRunSpec {
    /// File stem of its trace (traces/<id>.csv).
    pub id: String,
    pub group: Group,
    pub controller: &'static str,
    /// None for the triangle.
    pub frequency_hz: Option<f64>,
    pub payload_g: f64,
    pub gains: Gains,
    /// The plant's noise seed.
    pub seed: i32,
    /// The test-set sample (Group::Robust).
    pub sample: Option<u64>,
    /// The test stage it runs on (Group::Robust): applied to the prepared scenario.
    pub stage: Option<crate::experiment::uncertainty::Stage>,
    /// Record its trace (traces/<id>.csv) when the suite writes traces.
    pub trace: bool,
    pub scenario: Scenario,
}

/// Options of a suite run.
#[derive(Debug, Clone)]
pub struct PaperOptions {
    pub out: PathBuf,
    /// Shorter runs (CI): same experiments, fewer periods.
    pub quick: bool,
    pub serial: bool,
    pub jobs: Option<usize>,
    pub plant: PlantArgs,
    /// PARAMS.toml: the identified stage for both FMUs (the plant then gets the stated mismatch).
    pub params: Option<PathBuf>,
    pub fmu_dir: PathBuf,
    pub stage: StageOptions,
    /// Show a progress bar (only drawn when stderr is a terminal).
    pub progress: bool,
    /// Write per-run traces and figures (the tables and report are always written).
    pub traces: bool,
    /// Run the tuned columns (held-out seeds and the Monte Carlo too).
    pub tuned: bool,
    /// Where the tuned parameter files are (`<controller in lower case>.toml`).
    pub tuned_dir: PathBuf,
    /// TUNED.toml files that replace the tuned file of their algorithm.
    pub controller_params: Vec<PathBuf>,
    /// Tune every controller afresh (into DIR/tuned/) instead of reading the committed files.
    pub retune: bool,
    /// The budget of `--retune` (the committed files use the default).
    pub tune_budget: usize,
    /// Test stages (None: 200, 50 with quick).
    pub robust_samples: Option<usize>,
    /// The uncertainty set of the test stages.
    pub uncertainty: PathBuf,
    /// A `harness bench --json` file whose figures go into results.md.
    pub bench: Option<PathBuf>,
    /// Also write results.md here (the repository's docs/results.md), once the run completed.
    pub docs: Option<PathBuf>,
}

impl PaperOptions {
    pub fn new(out: &Path) -> Self {
        PaperOptions {
            out: out.to_path_buf(),
            quick: false,
            serial: false,
            jobs: None,
            plant: PlantArgs::default(),
            params: None,
            fmu_dir: crate::util::default_fmu_dir(),
            stage: StageOptions::default(),
            progress: true,
            traces: true,
            tuned: true,
            tuned_dir: crate::util::workspace_root().join("scenarios").join("tuned"),
            controller_params: Vec::new(),
            retune: false,
            tune_budget: crate::experiment::tune::DEFAULT_BUDGET,
            robust_samples: None,
            uncertainty: crate::experiment::uncertainty::default_path(),
            bench: None,
            docs: None,
        }
    }

    pub fn robust_samples(&self) -> usize {
        self.robust_samples.unwrap_or(if self.quick { ROBUST_SAMPLES_QUICK } else { ROBUST_SAMPLES })
    }
}

/// The tuned gains of one controller, as the suite uses them.
#[derive(Debug, Clone)]
pub struct TunedEntry {
    pub controller: &'static str,
    /// The file (absolute; the suite's scenarios name it in `controller_params`).
    pub path: PathBuf,
    /// As shown in the report.
    pub shown: String,
    pub table: toml::Table,
    /// The whole file when `harness tune` wrote it.
    pub file: Option<crate::experiment::tune::TunedFile>,
}

/// The tuned file of every tuned controller: `--controller-params` files by their algorithm, else
/// `<tuned_dir>/<controller>.toml`; with `--retune`, tuned now into `retune_dir/tuned/`.
pub fn tuned_entries(o: &PaperOptions, retune_dir: Option<&Path>) -> Result<Vec<TunedEntry>> {
    use crate::experiment::tune;
    // A given file replaces the rung it was tuned as ([tune] controller), else its algorithm's.
    let rung_of = |t: &toml::Table, p: &Path| -> Result<String> {
        let tuned_as = tune::read_tuned(p).ok().map(|f| f.tune.controller).filter(|c| tune::rung(c).is_ok());
        tuned_as.map_or_else(|| tune::algorithm_of(t, p), Ok)
    };
    let mut given: Vec<(String, PathBuf)> = Vec::new();
    for p in &o.controller_params {
        let t = tune::read_controller_params(p)?;
        let alg = rung_of(&t, p)?;
        if let Some((_, q)) = given.iter().find(|(a, _)| *a == alg) {
            bail!("--controller-params: {} and {} are both {alg}", q.display(), p.display());
        }
        given.push((alg, p.clone()));
    }
    let mut out = Vec::new();
    for rung in ladder_order() {
        let c = rung.name;
        let stem = format!("{}.toml", c.to_lowercase());
        let path = if let Some((_, p)) = given.iter().find(|(a, _)| a == c) {
            p.clone()
        } else if o.retune {
            let dir = retune_dir.context("--retune needs a directory for the tuned files")?.join("tuned");
            let mut to = tune::TuneOptions::new(c, &dir.join(&stem));
            to.fmu_dir = o.fmu_dir.clone();
            to.budget = o.tune_budget;
            to.jobs = if o.serial { Some(1) } else { o.jobs };
            to.progress = o.progress;
            to.recorded_out = Some(o.out.join("tuned").join(&stem));
            let r = tune::tune(&to).with_context(|| format!("--retune {c}"))?;
            if r.interrupted.is_some() {
                bail!("--retune {c}: interrupted");
            }
            tune::write_outputs(&r, &to)?;
            dir.join(&stem)
        } else {
            o.tuned_dir.join(&stem)
        };
        if !path.is_file() {
            bail!(
                "no tuned parameters for {c}: {} is missing (run `harness paper --retune`, or `harness tune --controller {c} \
                 --out {}`, or give --controller-params)",
                path.display(),
                path.display()
            );
        }
        let table = tune::read_controller_params(&path)?;
        let alg = tune::algorithm_of(&table, &path)?;
        if alg != rung.algorithm {
            bail!("{}: its [controller] algorithm is {alg}, expected {} ({c})", path.display(), rung.algorithm);
        }
        let file = tune::read_tuned(&path).ok();
        if let Some(f) = file.as_ref().filter(|f| f.tune.controller != c && tune::rung(&f.tune.controller).is_ok()) {
            bail!("{}: tuned as {}, expected {c}", path.display(), f.tune.controller);
        }
        let abs = path.canonicalize().with_context(|| format!("cannot resolve {}", path.display()))?;
        // The committed files by their path in the repository, others as given.
        let root = crate::util::workspace_root();
        let shown = abs.strip_prefix(&root).unwrap_or(&path).display().to_string();
        out.push(TunedEntry { controller: c, path: abs, shown, table, file });
    }
    Ok(out)
}

/// Every rung of the ablation ladder, the [`TUNED_CONTROLLERS`] first.
pub fn ladder_order() -> Vec<&'static crate::experiment::tune::Rung> {
    let rungs = &crate::experiment::tune::RUNGS;
    let base = rungs.iter().filter(|r| TUNED_CONTROLLERS.contains(&r.name));
    base.chain(rungs.iter().filter(|r| !TUNED_CONTROLLERS.contains(&r.name))).collect()
}

fn base_model(params: Option<&Path>) -> Result<DuhemParams> {
    match params {
        Some(p) => crate::params::StageParams::load(p)?.duhem.to_params(),
        None => Ok(DuhemParams::nominal()),
    }
}

pub fn stage_scenario(o: &PaperOptions, model: &DuhemParams, duration: f64, payload_g: f64) -> Scenario {
    crate::experiment::stage::scenario(&o.stage, &o.fmu_dir, o.params.as_deref(), &o.out, model, duration, payload_g)
}

/// The runs of the suite, in report order (the tuned ones when `tuned` is given).
pub fn suite(
    o: &PaperOptions,
    tuned: Option<&[TunedEntry]>,
    set: Option<&UncertaintySet>,
) -> Result<Vec<SuiteRunSpec>> {
    let model = base_model(o.params.as_deref())?;
    let mut b = SuiteBuilder { o, model: &model, tuned, runs: Vec::new() };
    b.paper_runs(Gains::Table1, "")?;
    if tuned.is_some() {
        b.paper_runs(Gains::Tuned, "tuned_")?;
        b.heldout_runs()?;
        if let Some(set) = set {
            b.test_set_runs(set)?;
        }
    }
    let mut runs = b.runs;
    runs.extend(disturbance_runs(o, &model));
    Ok(runs)
}

/// One run of the suite before its scenario is built.
struct Run {
    id: String,
    group: Group,
    controller: &'static str,
    f: Option<f64>,
    payload_g: f64,
    gains: Gains,
    seed: i32,
    sample: Option<u64>,
    stage: Option<crate::experiment::uncertainty::Stage>,
}

/// The suite's runs as they are added, each with its scenario.
struct SuiteBuilder<'a> {
    o: &'a PaperOptions,
    model: &'a DuhemParams,
    tuned: Option<&'a [TunedEntry]>,
    runs: Vec<SuiteRunSpec>,
}

impl SuiteBuilder<'_> {
    /// A run on the suite's stage and noise seed.
    fn on_stage(
        &self,
        id: String,
        group: Group,
        controller: &'static str,
        f: Option<f64>,
        payload_g: f64,
        gains: Gains,
    ) -> Run {
        Run { id, group, controller, f, payload_g, gains, seed: self.o.stage.seed, sample: None, stage: None }
    }

    fn add(&mut self, r: Run) -> Result<()> {
        let s = run_scenario(
            self.o,
            self.model,
            &r.id,
            r.group,
            r.controller,
            r.f,
            r.payload_g,
            r.gains,
            r.seed,
            self.tuned,
        )?;
        let trace = matches!(r.group, Group::Table2 | Group::Triangle | Group::Load);
        self.runs.push(SuiteRunSpec {
            id: r.id,
            group: r.group,
            controller: r.controller,
            frequency_hz: r.f,
            payload_g: r.payload_g,
            gains: r.gains,
            seed: r.seed,
            sample: r.sample,
            stage: r.stage,
            trace,
            scenario: s,
        });
        Ok(())
    }

    /// The paper's experiments with one gain set: Table 2, the triangle, the payloads (the tuned set
    /// runs the tuned controllers at Table 2).
    fn paper_runs(&mut self, gains: Gains, prefix: &str) -> Result<()> {
        let table2: &[&'static str] = if gains == Gains::Tuned { &TUNED_CONTROLLERS } else { &CONTROLLERS };
        for f in FREQUENCIES {
            for &c in table2 {
                self.add(self.on_stage(format!("{prefix}table2_{c}_{f}hz"), Group::Table2, c, Some(f), 0.0, gains))?;
            }
        }
        for c in TRIANGLE_CONTROLLERS {
            self.add(self.on_stage(format!("{prefix}triangle_{c}"), Group::Triangle, c, None, 0.0, gains))?;
        }
        for c in LOAD_CONTROLLERS {
            for f in FREQUENCIES {
                for m in PAYLOADS_G {
                    self.add(self.on_stage(format!("{prefix}load_{c}_{f}hz_{m}g"), Group::Load, c, Some(f), m, gains))?;
                }
            }
        }
        Ok(())
    }

    /// Table 2 with both gain sets on noise seeds the tuning never saw.
    fn heldout_runs(&mut self) -> Result<()> {
        for gains in [Gains::Table1, Gains::Tuned] {
            for c in TUNED_CONTROLLERS {
                for f in FREQUENCIES {
                    for sd in HELDOUT_SEEDS {
                        let id = format!("heldout_{}_{c}_{f}hz_seed{sd}", gains.as_str());
                        let mut r = self.on_stage(id, Group::HeldOut, c, Some(f), 0.0, gains);
                        r.seed = sd;
                        self.add(r)?;
                    }
                }
            }
        }
        Ok(())
    }

    /// The test set: every controller with both gain sets at every reference on the same test
    /// stages of the uncertainty set (drawn as `harness robust --uncertainty` draws them); the
    /// ladder's other rungs, tuned, on the same stages; the frequency sweep.
    fn test_set_runs(&mut self, set: &UncertaintySet) -> Result<()> {
        let n = self.o.robust_samples() as u64;
        for gains in [Gains::Table1, Gains::Tuned] {
            for c in TUNED_CONTROLLERS {
                for f in TEST_REFERENCES {
                    for st in set.stages(Split::Test, n) {
                        let id = format!("robust_{}_{c}_{}_{}", gains.as_str(), reference_label(f), st.index);
                        self.add(self.on_test_stage(id, Group::Robust, c, f, gains, st))?;
                    }
                }
            }
        }
        for rung in ladder_order().into_iter().filter(|r| !TUNED_CONTROLLERS.contains(&r.name)) {
            let c = rung.name;
            for f in TEST_REFERENCES {
                for st in set.stages(Split::Test, n) {
                    let id = format!("ablation_{c}_{}_{}", reference_label(f), st.index);
                    self.add(self.on_test_stage(id, Group::Ablation, c, f, Gains::Tuned, st))?;
                }
            }
        }
        self.sweep_runs(set)
    }

    fn on_test_stage(
        &self,
        id: String,
        group: Group,
        controller: &'static str,
        f: Option<f64>,
        gains: Gains,
        st: crate::experiment::uncertainty::Stage,
    ) -> Run {
        let mut r = self.on_stage(id, group, controller, f, 0.0, gains);
        r.sample = Some(st.index);
        r.stage = Some(st);
        r
    }

    /// The sweep: every tuned rung, on the nominal stage and on the test set's central one.
    fn sweep_runs(&mut self, set: &UncertaintySet) -> Result<()> {
        let central = sweep::central_stage(set, self.o.robust_samples() as u64);
        for rung in ladder_order() {
            let c = rung.name;
            for f in sweep::frequencies() {
                for st in [None, central.clone()] {
                    let which = if st.is_some() { "central" } else { "nominal" };
                    let mut r =
                        self.on_stage(format!("sweep_{c}_{which}_{f}hz"), Group::Sweep, c, Some(f), 0.0, Gains::Tuned);
                    r.sample = st.as_ref().map(|s| s.index);
                    r.stage = st;
                    self.add(r)?;
                }
            }
        }
        Ok(())
    }
}

/// The scenario of one suite run (its stage, if any, is applied to the prepared scenario).
#[allow(clippy::too_many_arguments)]
fn run_scenario(
    o: &PaperOptions,
    model: &DuhemParams,
    id: &str,
    group: Group,
    controller: &str,
    f: Option<f64>,
    payload_g: f64,
    gains: Gains,
    seed: i32,
    tuned: Option<&[TunedEntry]>,
) -> Result<Scenario> {
    let d = match (group, f) {
        (Group::Sweep, Some(f)) => sweep::duration(f),
        _ => duration(f, o.quick),
    };
    let mut s = stage_scenario(o, model, d, payload_g);
    s.name = Some(id.to_string());
    s.origin = format!("paper suite run {id}");
    crate::experiment::tune::rung(controller)?.apply(&mut s.controller);
    if controller == "AFOSMC" {
        s.record.get_or_insert_with(Vec::new).push("phi_hat".into());
    }
    if gains == Gains::Tuned {
        let e = tuned
            .and_then(|t| t.iter().find(|e| e.controller == controller))
            .with_context(|| format!("no tuned gains for {controller}"))?;
        s.controller_params = Some(e.path.clone());
    }
    s.plant.insert("seed".into(), i64::from(seed).into());
    s.reference = Some(match f {
        Some(f) => ReferenceSpec::paper_sine(f),
        None => ReferenceSpec::Triangle { vertices_um: None, segment_s: None },
    });
    Ok(s)
}

/// The test set's scenarios, one per reference (`sine_1hz.toml`, ..., `triangle.toml`), as the suite
/// runs them with Table 1's FOSMC: `harness robust FILE --uncertainty U --controller-params T.toml
/// [--shard K/N]` on one of them runs what the suite's test set runs for that tuned file (the same
/// stages, bit for bit), so a test set of any size is one job array away. The FMUs are left to
/// their defaults (`target/fmu`), so that the files travel with the repository.
pub fn write_test_scenarios(o: &PaperOptions, dir: &Path) -> Result<Vec<PathBuf>> {
    let model = base_model(o.params.as_deref())?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut out = Vec::new();
    for f in TEST_REFERENCES {
        let name = match f {
            Some(f) => format!("sine_{f}hz"),
            None => "triangle".into(),
        };
        let mut s = run_scenario(o, &model, &name, Group::Robust, "FOSMC", f, 0.0, Gains::Table1, o.stage.seed, None)?;
        s.fmu = crate::experiment::scenario::FmuPaths::default();
        let mut table = toml::Table::try_from(&s).with_context(|| format!("writing the scenario {name}"))?;
        // What is the default is left out ([hil], the empty [fmu]): the file says what differs.
        let hil_default = toml::Value::try_from(crate::hil::HilConfig::default())?;
        if table.get("hil") == Some(&hil_default) {
            table.remove("hil");
        }
        table.remove("fmu");
        let text = toml::to_string(&table).with_context(|| format!("writing the scenario {name}"))?;
        let header = format!(
            "# The test set's {name} run of `harness paper` (Table 1's FOSMC), written by `harness paper \
             --write-scenarios`.\n# `harness robust` on it with --uncertainty and --controller-params runs the \
             suite's test set (docs/tuning.md).\n\n"
        );
        let path = dir.join(format!("{name}.toml"));
        crate::util::write_atomic(&path, (header + &text).as_bytes())?;
        out.push(path);
    }
    Ok(out)
}

/// The disturbance experiments ([`disturbance`]), with Table 1's gains.
fn disturbance_runs(o: &PaperOptions, model: &DuhemParams) -> Vec<SuiteRunSpec> {
    let mut runs = Vec::new();
    let seed = o.stage.seed;
    for g in disturbance::GROUPS {
        for c in disturbance::controllers(g) {
            let id = disturbance::id(g, c);
            let mut s = stage_scenario(o, model, disturbance::duration(g), 0.0);
            // Without the parameter mismatch: the step is then the lumped disturbance (disturbance.rs).
            let matched = StageOptions { a1_factor: 1.0, a2_factor: 1.0, alpha_factor: 1.0, ..o.stage.clone() };
            s.plant = stage_scenario_plant(&matched, model);
            s.name = Some(id.clone());
            s.origin = format!("paper suite run {id}");
            s.controller.insert("algorithm".into(), (*c).into());
            s.reference = Some(ReferenceSpec::paper_sine(1.0));
            disturbance::configure(&mut s, g);
            runs.push(SuiteRunSpec {
                id,
                group: g,
                controller: c,
                frequency_hz: Some(1.0),
                payload_g: 0.0,
                gains: Gains::Table1,
                seed,
                sample: None,
                stage: None,
                trace: true,
                scenario: s,
            });
        }
    }
    runs
}

/// The uncertainty set of the test stages, resolved against the suite's nominal stage.
pub fn test_set(o: &PaperOptions, fmus: &LoadedFmus) -> Result<UncertaintySet> {
    let model = base_model(o.params.as_deref())?;
    let mut s = stage_scenario(o, &model, duration(Some(1.0), o.quick), 0.0);
    s.reference = Some(ReferenceSpec::paper_sine(1.0));
    let base = prepare(&s, &PlantArgs::default(), Some(fmus))?;
    let root = crate::util::workspace_root();
    let shown = o.uncertainty.strip_prefix(&root).unwrap_or(&o.uncertainty).display().to_string();
    crate::experiment::uncertainty::UncertaintyFile::load(&o.uncertainty)?.resolve(&shown, &base)
}

/// A finished run of the suite.
pub struct SuiteRun {
    pub spec: SuiteRunSpec,
    pub output: RunOutput,
}

impl SuiteRun {
    pub fn summary(&self) -> &RunSummary {
        &self.output.summary
    }
}

/// Everything the suite produced.
pub struct SuiteResults {
    pub runs: Vec<SuiteRun>,
    /// Runs not started because of SIGINT/SIGTERM.
    pub skipped: Vec<String>,
    pub options: PaperOptions,
    pub endpoint: String,
    pub wall_s: f64,
    pub threads: usize,
    /// The tuned gains the suite used (empty without them).
    pub tuned: Vec<TunedEntry>,
    /// Where `run_paper` put the results: the output directory, or beside it
    /// ([`crate::util::partial_path`]) for an interrupted suite when an earlier result is there.
    pub written_to: Option<PathBuf>,
    /// The uncertainty set of the test stages (None without the tuned comparison or on a DAQ).
    pub set: Option<UncertaintySet>,
    /// Experiments not run, and why (a DAQ plant).
    pub skipped_experiments: Vec<(String, String)>,
    /// The empirical stability margins ([`margins`]; empty without the test set).
    pub margins: Vec<margins::Margin>,
}

impl SuiteResults {
    /// A run with Table 1's gains.
    pub fn find(&self, group: Group, controller: &str, f: Option<f64>, payload_g: f64) -> Option<&SuiteRun> {
        self.find_gains(Gains::Table1, group, controller, f, payload_g)
    }

    pub fn find_gains(
        &self,
        gains: Gains,
        group: Group,
        controller: &str,
        f: Option<f64>,
        payload_g: f64,
    ) -> Option<&SuiteRun> {
        self.runs.iter().find(|r| {
            r.spec.gains == gains
                && r.spec.group == group
                && r.spec.controller == controller
                && r.spec.frequency_hz == f
                && r.spec.payload_g == payload_g
        })
    }

    /// The runs of a group with these gains and controller (held-out seeds, Monte Carlo samples).
    pub fn all(&self, gains: Gains, group: Group, controller: &str) -> Vec<&SuiteRun> {
        self.runs
            .iter()
            .filter(|r| r.spec.gains == gains && r.spec.group == group && r.spec.controller == controller)
            .collect()
    }
}

/// Package the FMUs into `dir` when any is missing (a fresh machine runs only `harness paper`).
pub fn ensure_fmus(dir: &Path) -> Result<()> {
    let fmus: Vec<PathBuf> = crate::util::FMUS.iter().map(|(id, _, _)| dir.join(format!("{id}.fmu"))).collect();
    let why = if fmus.iter().any(|f| !f.is_file()) {
        Some(format!("FMUs missing in {}", dir.display()))
    } else if crate::util::same_file(dir, &crate::util::default_fmu_dir()) {
        // The workspace's own FMUs: packaged again when a source changed since (a user's --fmu-dir
        // is theirs and never rewritten).
        let oldest = fmus.iter().filter_map(|f| f.metadata().and_then(|m| m.modified()).ok()).min();
        match (oldest, newest_fmu_source()) {
            (Some(fmu), Some((src, path))) if src > fmu => {
                Some(format!("the FMUs in {} are older than {}", dir.display(), path.display()))
            }
            _ => None,
        }
    } else {
        None
    };
    if let Some(why) = why {
        eprintln!("{why}: building and packaging them (harness package)");
        let args = crate::package::Options { out_dir: Some(dir.to_path_buf()), ..Default::default() };
        crate::package::package(&args).context("packaging the FMUs")?;
    }
    Ok(())
}

/// The newest source file of the FMUs in this workspace and its time (None outside a workspace):
/// the sources, build scripts, resources and manifests of the FMU crates, the export layer and the
/// models (what a change of makes `cargo build` relink the FMU libraries).
pub fn newest_fmu_source() -> Option<(std::time::SystemTime, PathBuf)> {
    fn walk(p: &Path, best: &mut Option<(std::time::SystemTime, PathBuf)>) {
        let Ok(m) = std::fs::metadata(p) else { return };
        if m.is_dir() {
            for e in std::fs::read_dir(p).into_iter().flatten().flatten() {
                walk(&e.path(), best);
            }
        } else if let Ok(t) = m.modified() {
            if best.as_ref().is_none_or(|(b, _)| t > *b) {
                *best = Some((t, p.to_path_buf()));
            }
        }
    }
    let root = crate::util::workspace_root();
    let mut best = None;
    for c in ["fmi-export", "models", "fmu-plant", "fmu-controller", "fmu-trajectory"] {
        for part in ["src", "build.rs", "resources", "Cargo.toml"] {
            walk(&root.join(c).join(part), &mut best);
        }
    }
    best
}

/// Run the suite; with `traces`, each run's trace streams to `traces/<id>.csv` under it.
pub fn run_suite(o: &PaperOptions, traces: Option<&Path>) -> Result<SuiteResults> {
    let retune_tmp;
    let retune_dir = match traces {
        Some(t) => Some(t),
        None if o.retune => {
            retune_tmp = tempfile::tempdir().context("a directory for --retune")?;
            Some(retune_tmp.path())
        }
        None => None,
    };
    let tuned = if o.tuned { tuned_entries(o, retune_dir)? } else { Vec::new() };
    // Resolve the endpoint once: hardware runs one experiment at a time.
    let model = base_model(o.params.as_deref())?;
    let hil = o.plant.apply(&stage_scenario(o, &model, 1.0, 0.0).hil)?;
    let sim = hil.plant == PlantKind::Fmu;
    let fmus = LoadedFmus::load(&o.fmu_dir.join("PiezoStage.fmu"), &o.fmu_dir.join("StageController.fmu"))?;
    let set = if o.tuned && sim { Some(test_set(o, &fmus)?) } else { None };
    let specs = suite(o, o.tuned.then_some(tuned.as_slice()), set.as_ref())?;
    let (specs, mut skipped_experiments) = if sim { (specs, Vec::new()) } else { daq_runs(specs, hil.plant) };
    if o.tuned && !sim {
        skipped_experiments.extend(skipped_on_a_daq(hil.plant));
    }
    if specs.is_empty() {
        bail!("empty suite");
    }
    let serial = o.serial || !sim || o.jobs == Some(1);
    let bar = (o.progress && std::io::stderr().is_terminal()).then(|| progress_bar(specs.len()));
    if let Some(t) = traces.filter(|_| o.traces) {
        std::fs::create_dir_all(t.join("traces")).with_context(|| format!("creating {}/traces", t.display()))?;
    }
    let one = |spec: &SuiteRunSpec| -> Result<Option<RunOutput>> {
        // After SIGINT/SIGTERM the runs not started yet are skipped; the running ones stop.
        if crate::runtime::safety::SignalGuard::pending().is_some() {
            return Ok(None);
        }
        let p = prepare(&spec.scenario, &o.plant, Some(&fmus))?;
        let p = match (&spec.stage, &set) {
            (Some(st), Some(set)) => set.apply(&p, st)?,
            _ => p,
        };
        let keep = o.traces && spec.trace;
        let opts = RunOptions {
            handle_signals: true,
            trace: traces.filter(|_| keep).map(|t| t.join("traces").join(format!("{}.csv", spec.id))),
            // The disturbance figures and the sweep's fits are computed from the trace.
            keep_trace: keep || disturbance::GROUPS.contains(&spec.group) || spec.group == Group::Sweep,
            progress: false,
        };
        let out = run_prepared(&p, &opts).with_context(|| format!("paper run {}", spec.id))?;
        if let Some(b) = &bar {
            b.inc(1);
        }
        Ok(Some(out))
    };
    let t0 = Instant::now();
    let (outputs, threads) = execute(&specs, &one, serial, o.jobs)?;
    let wall_s = t0.elapsed().as_secs_f64();
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let mut runs = Vec::with_capacity(specs.len());
    let mut skipped = Vec::new();
    for (spec, out) in specs.into_iter().zip(outputs) {
        match out? {
            Some(output) => runs.push(SuiteRun { spec, output }),
            None => skipped.push(spec.id),
        }
    }
    let endpoint = runs.first().map(|r| r.output.summary.endpoint.clone()).unwrap_or_default();
    let mut r = SuiteResults {
        runs,
        skipped,
        options: o.clone(),
        endpoint,
        wall_s,
        threads,
        tuned,
        written_to: None,
        set,
        skipped_experiments,
        margins: Vec::new(),
    };
    if r.set.is_some() && !r.partial() {
        let mut b = rayon::ThreadPoolBuilder::new();
        b = b.num_threads(if serial { 1 } else { o.jobs.unwrap_or(0).min(max_jobs()) });
        let pool = b.build().context("starting the worker threads")?;
        r.margins = margins::margins(&r, &pool)?;
        r.wall_s = t0.elapsed().as_secs_f64();
    }
    Ok(r)
}

/// The experiments a DAQ plant cannot run, and why.
fn skipped_on_a_daq(plant: PlantKind) -> Vec<(String, String)> {
    let daq = format!("(--plant {plant:?})");
    vec![
        (
            "test set (both gain sets)".into(),
            format!("the test stages set plant parameters, which a DAQ plant does not take {daq}"),
        ),
        (
            "stability margins".into(),
            format!("they scale the plant's a1 and a2 and its delay, which a DAQ plant does not take {daq}"),
        ),
    ]
}

fn progress_bar(runs: usize) -> indicatif::ProgressBar {
    let b = indicatif::ProgressBar::new(runs as u64);
    b.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} runs, {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    b.set_prefix("paper suite");
    b
}

/// Every run, in order on this thread or on a pool of `jobs` threads (results in the specs'
/// order either way); (the outputs, the threads used).
fn execute<F>(
    specs: &[SuiteRunSpec],
    one: &F,
    serial: bool,
    jobs: Option<usize>,
) -> Result<(Vec<Result<Option<RunOutput>>>, usize)>
where
    F: Fn(&SuiteRunSpec) -> Result<Option<RunOutput>> + Sync,
{
    if serial {
        return Ok((specs.iter().map(one).collect(), 1));
    }
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(j) = jobs {
        b = b.num_threads(j.clamp(1, max_jobs()));
    }
    let pool = b.build().context("starting the worker threads")?;
    let n = pool.current_num_threads();
    Ok((pool.install(|| specs.par_iter().map(one).collect()), n))
}

/// The runs a DAQ plant can run (Table 2 and the triangle, with both gain sets), and each
/// experiment it cannot with the reason: a DAQ has only u and x, so nothing reaches the stage's
/// parameters (payloads, noise seeds, the test stages) or its other inputs (phi, the payload step).
pub fn daq_runs(specs: Vec<SuiteRunSpec>, plant: PlantKind) -> (Vec<SuiteRunSpec>, Vec<(String, String)>) {
    let why = |g: Group| -> Option<&'static str> {
        match g {
            Group::Table2 | Group::Triangle => None,
            Group::Load => Some("the payload is a plant parameter (m_load), which a DAQ plant does not take"),
            Group::HeldOut => Some("the noise seed is a plant parameter, which a DAQ plant does not take"),
            Group::Robust | Group::Ablation | Group::Sweep => {
                Some("the test stages set plant parameters, which a DAQ plant does not take")
            }
            Group::PhiStep | Group::PayloadStep => {
                Some("it drives plant inputs over time ([plant.inputs]), and a DAQ plant has only u and x")
            }
            Group::Noise => Some("it sets the sensor noise, a plant parameter a DAQ plant does not take"),
        }
    };
    let mut skipped: Vec<(String, String)> = Vec::new();
    let mut kept = Vec::new();
    for spec in specs {
        match why(spec.group) {
            None => kept.push(spec),
            Some(w) => {
                let name = format!("{:?} ({} gains)", spec.group, spec.gains.as_str()).to_lowercase();
                if !skipped.iter().any(|(n, _)| *n == name) {
                    skipped.push((name, format!("{w} (--plant {plant:?})")));
                }
            }
        }
    }
    (kept, skipped)
}

impl SuiteResults {
    /// Some run was interrupted or skipped.
    pub fn partial(&self) -> bool {
        !self.skipped.is_empty() || self.runs.iter().any(|r| r.output.summary.partial)
    }
}

/// The columns of table2.csv and table2_tuned.csv: the measured metrics, then those of the true
/// error x_ref - x_true (at 1 Hz the measured RMS is mostly sensor noise).
pub const TABLE2_HEADER: &str = "controller,frequency_hz,rms_um,max_pct,ma_um,rms_true_um,max_true_pct\n";

/// table2.csv (Table 1's gains) or table2_tuned.csv.
fn table2_rows(r: &SuiteResults, gains: Gains, controllers: &[&str]) -> String {
    let mut s = String::from(TABLE2_HEADER);
    for f in FREQUENCIES {
        for c in controllers {
            if let Some(run) = r.find_gains(gains, Group::Table2, c, Some(f), 0.0) {
                let x = run.summary();
                let m = &x.metrics;
                s += &format!(
                    "{c},{f},{:?},{:?},{:?},{:?},{:?}\n",
                    m.rms_um, m.max_pct, m.ma_um, x.rms_true_um, x.max_true_pct
                );
            }
        }
    }
    s
}

/// table2.csv: Table 1's gains.
pub fn table2_csv(r: &SuiteResults) -> String {
    table2_rows(r, Gains::Table1, &CONTROLLERS)
}

pub fn triangle_csv(r: &SuiteResults) -> String {
    let mut s = String::from("controller,rms_um,max_pct,ma_um,sigma_bound_um\n");
    for c in TRIANGLE_CONTROLLERS {
        if let Some(run) = r.find(Group::Triangle, c, None, 0.0) {
            let x = run.summary();
            let m = &x.metrics;
            s += &format!("{c},{:?},{:?},{:?},{:?}\n", m.rms_um, m.max_pct, m.ma_um, x.sigma_max_um);
        }
    }
    s
}

/// Loaded natural frequency of the flexure mode, f_n / sqrt(1 + m_load / m_eff).
pub fn loaded_f_n(st: &StageOptions, payload_g: f64) -> f64 {
    st.f_n_hz / (1.0 + payload_g * 1e-3 / st.m_eff_kg).sqrt()
}

pub fn loads_csv(r: &SuiteResults) -> String {
    let mut s = String::from("controller,frequency_hz,payload_g,f_n_hz,rms_um,max_pct,ma_um\n");
    for c in LOAD_CONTROLLERS {
        for f in FREQUENCIES {
            for m in PAYLOADS_G {
                if let Some(run) = r.find(Group::Load, c, Some(f), m) {
                    let x = &run.summary().metrics;
                    let fn_hz = loaded_f_n(&r.options.stage, m);
                    s += &format!("{c},{f},{m},{fn_hz:.1},{:?},{:?},{:?}\n", x.rms_um, x.max_pct, x.ma_um);
                }
            }
        }
    }
    s
}

/// Chattering figure of every Table 2 run: total variation of the applied u per second.
pub fn chattering_csv(r: &SuiteResults) -> String {
    let mut s = String::from("controller,frequency_hz,tv_u_v_per_s\n");
    for f in FREQUENCIES {
        for c in CONTROLLERS {
            if let Some(run) = r.find(Group::Table2, c, Some(f), 0.0) {
                s += &format!("{c},{f},{:?}\n", run.summary().tv_u_v_per_s);
            }
        }
    }
    for c in TRIANGLE_CONTROLLERS {
        if let Some(run) = r.find(Group::Triangle, c, None, 0.0) {
            s += &format!("{c},triangle,{:?}\n", run.summary().tv_u_v_per_s);
        }
    }
    s
}

/// table2_tuned.csv: the columns of table2.csv, the tuned gains' rows.
pub fn table2_tuned_csv(r: &SuiteResults) -> String {
    table2_rows(r, Gains::Tuned, &TUNED_CONTROLLERS)
}

/// triangle_tuned.csv: the columns of triangle.csv, the tuned gains' rows.
pub fn triangle_tuned_csv(r: &SuiteResults) -> String {
    let mut s = String::from("controller,rms_um,max_pct,ma_um,sigma_bound_um\n");
    for c in TRIANGLE_CONTROLLERS {
        if let Some(run) = r.find_gains(Gains::Tuned, Group::Triangle, c, None, 0.0) {
            let x = run.summary();
            let m = &x.metrics;
            s += &format!("{c},{:?},{:?},{:?},{:?}\n", m.rms_um, m.max_pct, m.ma_um, x.sigma_max_um);
        }
    }
    s
}

/// loads_tuned.csv: the columns of loads.csv, the tuned gains' rows.
pub fn loads_tuned_csv(r: &SuiteResults) -> String {
    let mut s = String::from("controller,frequency_hz,payload_g,f_n_hz,rms_um,max_pct,ma_um\n");
    for c in LOAD_CONTROLLERS {
        for f in FREQUENCIES {
            for m in PAYLOADS_G {
                if let Some(run) = r.find_gains(Gains::Tuned, Group::Load, c, Some(f), m) {
                    let x = &run.summary().metrics;
                    let fn_hz = loaded_f_n(&r.options.stage, m);
                    s += &format!("{c},{f},{m},{fn_hz:.1},{:?},{:?},{:?}\n", x.rms_um, x.max_pct, x.ma_um);
                }
            }
        }
    }
    s
}

/// heldout.csv: Table 2's sines with other noise seeds, both gain sets.
pub fn heldout_csv(r: &SuiteResults) -> String {
    let mut s = String::from("controller,gains,frequency_hz,seed,rms_um,max_pct,ma_um\n");
    for gains in [Gains::Table1, Gains::Tuned] {
        for c in TUNED_CONTROLLERS {
            for x in r.all(gains, Group::HeldOut, c) {
                let m = &x.summary().metrics;
                s += &format!(
                    "{c},{},{},{},{:?},{:?},{:?}\n",
                    gains.as_str(),
                    x.spec.frequency_hz.unwrap_or(f64::NAN),
                    x.spec.seed,
                    m.rms_um,
                    m.max_pct,
                    m.ma_um
                );
            }
        }
    }
    s
}

/// Mean RMS of the held-out seeds at one frequency.
pub fn heldout_mean_rms(r: &SuiteResults, gains: Gains, c: &str, f: f64) -> f64 {
    let v: Vec<f64> = r
        .all(gains, Group::HeldOut, c)
        .iter()
        .filter(|x| x.spec.frequency_hz == Some(f))
        .map(|x| x.summary().metrics.rms_um)
        .collect();
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// A controller's label in the test-set study ([`robust_study`]): `<controller> <gains> <reference>`
/// (robustness.csv and the figures split it back).
pub fn study_label(c: &str, gains: Gains, f: Option<f64>) -> String {
    format!("{c} {} {}", gains.as_str(), reference_label(f))
}

/// The test set as a `harness robust` study: one controller per (controller, gains, reference).
pub fn robust_study(
    r: &SuiteResults,
) -> Result<Option<(crate::experiment::robust::RobustSpec, Vec<crate::experiment::robust::SampleRow>)>> {
    use crate::experiment::robust::{Draws, RobustSpec, SampleRow};
    let Some(set) = &r.set else { return Ok(None) };
    let mut labels = Vec::new();
    let mut rows = Vec::new();
    let fmus =
        LoadedFmus::load(&r.options.fmu_dir.join("PiezoStage.fmu"), &r.options.fmu_dir.join("StageController.fmu"))?;
    for gains in [Gains::Table1, Gains::Tuned] {
        for c in TUNED_CONTROLLERS {
            for f in TEST_REFERENCES {
                let runs: Vec<&SuiteRun> =
                    r.all(gains, Group::Robust, c).into_iter().filter(|x| x.spec.frequency_hz == f).collect();
                let Some(first) = runs.first() else { continue };
                let p = prepare(&first.spec.scenario, &PlantArgs::default(), Some(&fmus))?;
                let scale = crate::experiment::metrics::ReferenceScale::of(&p)?;
                let j = labels.len();
                labels.push(study_label(c, gains, f));
                for x in runs {
                    let values =
                        x.spec.stage.as_ref().map(|st| st.values.iter().map(|v| v.1).collect()).unwrap_or_default();
                    rows.push(SampleRow::of(x.spec.sample.unwrap_or(0), j, values, x.summary(), &scale));
                }
            }
        }
    }
    let draws = Draws::Set { set: set.clone(), split: Split::Test };
    let mut spec = RobustSpec::new(
        "paper suite: the test stages at 1, 50, 100 Hz and the triangle".into(),
        r.options.robust_samples() as u64,
        &draws,
        labels,
        None,
    );
    spec.partial = r.partial();
    Ok(Some((spec, rows)))
}

/// robustness.csv: columns `controller,gains,samples,median_rms_um,p90_rms_um,worst_rms_um,diverged_pct`,
/// then `reference,degraded_pct`, the 95 % Clopper-Pearson intervals of both rates and the median
/// true RMS.
pub fn robustness_csv(sum: &[crate::experiment::robust::SummaryRow]) -> String {
    let mut s = String::from(
        "controller,gains,samples,median_rms_um,p90_rms_um,worst_rms_um,diverged_pct,reference,degraded_pct,\
         diverged_ci_lo_pct,diverged_ci_hi_pct,degraded_ci_lo_pct,degraded_ci_hi_pct,median_rms_true_um\n",
    );
    for x in sum {
        let mut it = x.controller.split(' ');
        let (c, g, f) = (it.next().unwrap_or(""), it.next().unwrap_or(""), it.next().unwrap_or(""));
        s += &format!(
            "{c},{g},{},{:?},{:?},{:?},{:?},{f},{:?},{:?},{:?},{:?},{:?},{:?}\n",
            x.samples,
            x.median_rms_um,
            x.p90_rms_um,
            x.worst_rms_um,
            x.diverged_pct,
            x.degraded_pct,
            x.diverged_ci_lo_pct,
            x.diverged_ci_hi_pct,
            x.degraded_ci_lo_pct,
            x.degraded_ci_hi_pct,
            x.median_rms_true_um
        );
    }
    s
}

/// One paired comparison on the test set: a controller's RMS over FOSMC's (same gains, same
/// reference, same stages).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Paired {
    pub controller: &'static str,
    pub gains: Gains,
    pub reference: String,
    pub stages: usize,
    pub median_ratio: f64,
    pub ci_lo: f64,
    pub ci_hi: f64,
}

/// Every controller against FOSMC on the test set, per gain set and reference (bootstrap seed 1).
pub fn paired(r: &SuiteResults) -> Vec<Paired> {
    let rms = |gains, c, f| -> Vec<(u64, f64)> {
        let mut v: Vec<(u64, f64)> = r
            .all(gains, Group::Robust, c)
            .into_iter()
            .filter(|x| x.spec.frequency_hz == f)
            .map(|x| (x.spec.sample.unwrap_or(0), x.summary().metrics.rms_um))
            .collect();
        v.sort_by_key(|x| x.0);
        v
    };
    let mut out = Vec::new();
    for gains in [Gains::Table1, Gains::Tuned] {
        for f in TEST_REFERENCES {
            let base = rms(gains, "FOSMC", f);
            for c in TUNED_CONTROLLERS.into_iter().filter(|c| *c != "FOSMC") {
                let other = rms(gains, c, f);
                if other.is_empty() || other.iter().map(|x| x.0).ne(base.iter().map(|x| x.0)) {
                    continue;
                }
                let a: Vec<f64> = other.iter().map(|x| x.1).collect();
                let b: Vec<f64> = base.iter().map(|x| x.1).collect();
                let (m, lo, hi) = crate::experiment::stats::paired_median_ratio(&a, &b, 0.95, 1);
                out.push(Paired {
                    controller: c,
                    gains,
                    reference: reference_label(f),
                    stages: a.len(),
                    median_ratio: m,
                    ci_lo: lo,
                    ci_hi: hi,
                });
            }
        }
    }
    out
}

/// paired.csv.
pub fn paired_csv(rows: &[Paired]) -> String {
    let mut s = String::from("controller,versus,gains,reference,stages,median_ratio,ci_lo,ci_hi\n");
    for p in rows {
        s += &format!(
            "{},FOSMC,{},{},{},{:?},{:?},{:?}\n",
            p.controller,
            p.gains.as_str(),
            p.reference,
            p.stages,
            p.median_ratio,
            p.ci_lo,
            p.ci_hi
        );
    }
    s
}

/// Write every output file (tables, runs.json, figures, report) into `dir` (the traces were
/// streamed there by the runs); returns the files written.
pub fn write_outputs(r: &SuiteResults, dir: &Path, bench: Option<&serde_json::Value>) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut written = Vec::new();
    let put = |written: &mut Vec<PathBuf>, name: &str, text: &str| -> Result<()> {
        let p = dir.join(name);
        crate::util::write_atomic(&p, text.as_bytes())?;
        written.push(p);
        Ok(())
    };
    put(&mut written, "table2.csv", &table2_csv(r))?;
    put(&mut written, "triangle.csv", &triangle_csv(r))?;
    put(&mut written, "loads.csv", &loads_csv(r))?;
    put(&mut written, "chattering.csv", &chattering_csv(r))?;
    put(&mut written, "disturbance.csv", &disturbance::csv(r))?;
    let mut robustness = Vec::new();
    let mut abl = Vec::new();
    // Kept for the figures (the test set's CDF needs each run's verdict, which needs the FMUs).
    let study = if r.tuned.is_empty() { None } else { robust_study(r)? };
    if !r.tuned.is_empty() {
        put(&mut written, "table2_tuned.csv", &table2_tuned_csv(r))?;
        put(&mut written, "triangle_tuned.csv", &triangle_tuned_csv(r))?;
        put(&mut written, "loads_tuned.csv", &loads_tuned_csv(r))?;
        put(&mut written, "heldout.csv", &heldout_csv(r))?;
        if let Some((spec, rows)) = &study {
            let rd = dir.join("robustness");
            std::fs::create_dir_all(&rd).with_context(|| format!("creating {}", rd.display()))?;
            robustness = crate::experiment::study::write_study(&rd, spec, rows)?;
            for f in ["samples.csv", "summary.csv", "robust.json", "rms_cdf.svg"] {
                written.push(rd.join(f));
            }
            put(&mut written, "robustness.csv", &robustness_csv(&robustness))?;
            put(&mut written, "paired.csv", &paired_csv(&paired(r)))?;
            abl = ablation::ablation(r)?;
            if !abl.is_empty() {
                put(&mut written, "ablation.csv", &ablation::csv(&abl))?;
            }
            let sw = sweep::rows(r);
            if !sw.is_empty() {
                put(&mut written, "sweep.csv", &sweep::csv(&sw))?;
                if r.options.traces {
                    written.extend(sweep::figure(&sw, &dir.join("fig16_sweep.svg"))?);
                }
            }
        }
        if !r.margins.is_empty() {
            put(&mut written, "margins.csv", &margins::csv(&r.margins))?;
        }
        // The tuned files used, beside the results (with --retune they were written there).
        for e in &r.tuned {
            let to = dir.join("tuned").join(format!("{}.toml", e.controller.to_lowercase()));
            if to != e.path && !to.exists() {
                let text = std::fs::read(&e.path).with_context(|| format!("reading {}", e.path.display()))?;
                crate::util::write_atomic(&to, &text)?;
            }
            written.push(to);
        }
    }
    let runs: Vec<serde_json::Value> = r
        .runs
        .iter()
        .filter(|x| !matches!(x.spec.group, Group::Robust | Group::Ablation | Group::Sweep))
        .map(|x| {
            serde_json::json!({
                "id": x.spec.id, "group": x.spec.group, "controller": x.spec.controller,
                "frequency_hz": x.spec.frequency_hz, "payload_g": x.spec.payload_g,
                "gains": x.spec.gains, "seed": x.spec.seed,
                "summary": x.output.summary,
            })
        })
        .collect();
    let json = serde_json::json!({ "stage": r.options.stage, "quick": r.options.quick,
        "endpoint": r.endpoint, "partial": r.partial(), "skipped": r.skipped, "runs": runs });
    put(&mut written, "runs.json", &serde_json::to_string_pretty(&json)?)?;
    if r.options.traces {
        for x in r.runs.iter().filter(|x| x.spec.trace) {
            written.push(dir.join("traces").join(format!("{}.csv", x.spec.id)));
        }
        written.extend(plot::write_figures(r, dir, study.as_ref())?);
    }
    put(&mut written, "report.md", &report::report(r, &robustness, &abl))?;
    put(&mut written, "results.md", &report::results_page(r, &robustness, &abl, bench))?;
    Ok(written)
}

/// The whole job of `harness paper`: FMUs, suite, files (built aside and swapped into
/// `o.out`). Returns the results.
pub fn run_paper(o: &PaperOptions) -> Result<SuiteResults> {
    if o.jobs == Some(0) {
        bail!("--jobs must be at least 1");
    }
    let bench = o.bench.as_deref().map(read_bench).transpose()?;
    ensure_fmus(&o.fmu_dir)?;
    let dir = crate::util::ResultDir::create(&o.out)?;
    let mut r = run_suite(o, Some(dir.path()))?;
    write_outputs(&r, dir.path(), bench.as_ref())?;
    let extra = |stopped: String| {
        serde_json::json!({
            "command": crate::util::command_line(),
            "stopped": stopped,
        })
    };
    r.written_to = Some(if r.partial() {
        let stopped = format!(
            "interrupted: {} of {} runs complete, {} skipped",
            r.runs.iter().filter(|x| !x.output.summary.partial).count(),
            r.runs.len() + r.skipped.len(),
            r.skipped.len()
        );
        // An interrupted suite does not replace an earlier result: it goes beside it.
        dir.commit_partial(extra(stopped))?
    } else {
        dir.commit(extra("completed".into()))?;
        o.out.clone()
    });
    if let Some(docs) = &o.docs {
        // Only a complete run describes the project: an interrupted one leaves the page as it was.
        if r.partial() {
            eprintln!("warning: the run is partial, so {} is left as it was", docs.display());
        } else {
            let page = o.out.join("results.md");
            let text = std::fs::read(&page).with_context(|| format!("reading {}", page.display()))?;
            crate::util::write_atomic(docs, &text)?;
        }
    }
    Ok(r)
}

/// A `harness bench --json` file (for results.md): an object with at least `ratio`.
fn read_bench(path: &Path) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading the bench file {}", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not JSON (`harness bench --json` writes this file)", path.display()))?;
    if v.get("ratio").and_then(serde_json::Value::as_f64).is_none() {
        bail!("{}: no `ratio` figure: not the output of `harness bench --json`", path.display());
    }
    Ok(v)
}
