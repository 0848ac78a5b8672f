//! `harness paper`: the paper's experimental section (section 5) on the FMUs, with no hardware.
//!
//! The suite: Table 2 (PID, SMC, FOSMC at 1, 50 and 100 Hz on 18 sin(2 pi f t - pi/2) + 18 µm),
//! the complex triangular wave (SMC and FOSMC, with the sliding-surface bounds; Fig. 11) and
//! payloads 0-500 g at 1, 50 and 100 Hz (FOSMC; Fig. 12). Every run is a [`Scenario`] through the
//! shared closed loop with its own FMU instances, so runs are independent: they run in parallel
//! (rayon) and give bit-identical results to a serial run.
//!
//! The plant is a "credible stage" ([`StageOptions`], NOTES.md section 2), not the controller's own
//! model: a 1.5 kHz flexure mode whose frequency falls with the payload, seeded sensor noise,
//! 16-bit converters, one sample of computation delay and a plant whose a1, a2, alpha differ from
//! the controller's internal model.
pub mod export;
pub mod plot;
pub mod report;

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use piezo_models::duhem::DuhemParams;
use rayon::prelude::*;
use serde::Serialize;

use crate::experiment::{
    prepare, run_prepared, LoadedFmus, ReferenceSpec, RunOptions, RunOutput, RunSummary, Scenario,
};
use crate::hil::{PlantArgs, PlantKind};

/// The three controllers of Table 2, as the controller FMU's `algorithm` items.
pub const CONTROLLERS: [&str; 3] = ["PID", "SMC", "FOSMC"];
pub const FREQUENCIES: [f64; 3] = [1.0, 50.0, 100.0];
pub const PAYLOADS_G: [f64; 6] = [0.0, 100.0, 200.0, 300.0, 400.0, 500.0];

/// The plant options of the suite (stated in the report).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageOptions {
    pub flexure: bool,
    pub f_n_hz: f64,
    pub zeta: f64,
    pub m_eff_kg: f64,
    pub noise_rms_nm: f64,
    pub seed: i32,
    pub dac_bits: i32,
    pub adc_bits: i32,
    pub delay_samples: u32,
    /// Plant value = factor x the controller's internal model value.
    pub a1_factor: f64,
    pub a2_factor: f64,
    pub alpha_factor: f64,
}

impl Default for StageOptions {
    fn default() -> Self {
        StageOptions {
            flexure: true,
            f_n_hz: 1500.0,
            zeta: 0.3,
            m_eff_kg: 0.5,
            noise_rms_nm: 4.0,
            seed: 1,
            dac_bits: 16,
            adc_bits: 16,
            delay_samples: 1,
            a1_factor: 0.90,
            a2_factor: 1.10,
            alpha_factor: 1.10,
        }
    }
}

/// Which experiment a run belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Group {
    Table2,
    Triangle,
    Load,
}

/// One run of the suite.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// File stem of its trace (traces/<id>.csv).
    pub id: String,
    pub group: Group,
    pub controller: &'static str,
    /// None for the triangle.
    pub frequency_hz: Option<f64>,
    pub payload_g: f64,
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
            fmu_dir: crate::cli::package::default_fmu_dir(),
            stage: StageOptions::default(),
            progress: true,
            traces: true,
        }
    }
}

/// Run lengths (s): the first period of the reference is dropped from the metrics (NOTES.md
/// section 1 item 10), so a run is one period plus the window.
pub fn duration(frequency_hz: Option<f64>, quick: bool) -> f64 {
    match (frequency_hz, quick) {
        (Some(f), false) if f <= 1.0 => 2.0,
        (Some(f), true) if f <= 1.0 => 1.25,
        (Some(_), false) => 0.5,
        (Some(_), true) => 0.12,
        // The triangle's period is 1.6 s.
        (None, false) => 3.2,
        (None, true) => 2.0,
    }
}

fn base_model(params: Option<&Path>) -> Result<DuhemParams> {
    match params {
        Some(p) => crate::params::StageParams::load(p)?.duhem.to_params(),
        None => Ok(DuhemParams::nominal()),
    }
}

pub(crate) fn stage_scenario(o: &PaperOptions, model: &DuhemParams, duration: f64, payload_g: f64) -> Scenario {
    let st = &o.stage;
    let mut s = Scenario::new(duration, &o.out);
    s.fmu.plant = Some(o.fmu_dir.join("PiezoStage.fmu"));
    s.fmu.controller = Some(o.fmu_dir.join("StageController.fmu"));
    s.params = o.params.clone();
    s.delay_samples = st.delay_samples;
    s.payload_g = payload_g;
    s.record = Some(["x_ref", "x_meas", "u", "e", "sigma"].iter().map(|c| c.to_string()).collect());
    s.plant = stage_scenario_plant(st, model);
    s
}

/// The plant FMU parameters of the stage options, around the controller's model `model`.
pub fn stage_scenario_plant(st: &StageOptions, model: &DuhemParams) -> toml::Table {
    let mut p = toml::Table::new();
    p.insert("flexure".into(), st.flexure.into());
    p.insert("f_n".into(), st.f_n_hz.into());
    p.insert("zeta".into(), st.zeta.into());
    p.insert("m_eff".into(), st.m_eff_kg.into());
    p.insert("noise_rms".into(), st.noise_rms_nm.into());
    p.insert("seed".into(), i64::from(st.seed).into());
    p.insert("dac_bits".into(), i64::from(st.dac_bits).into());
    p.insert("adc_bits".into(), i64::from(st.adc_bits).into());
    p.insert("a1".into(), (model.a1 * st.a1_factor).into());
    p.insert("a2".into(), (model.a2 * st.a2_factor).into());
    p.insert("alpha".into(), (model.alpha * st.alpha_factor).into());
    p
}

/// The runs of the suite, in report order.
pub fn suite(o: &PaperOptions) -> Result<Vec<RunSpec>> {
    let model = base_model(o.params.as_deref())?;
    let mut runs = Vec::new();
    let mut add = |id: String, group, controller: &'static str, f: Option<f64>, payload_g: f64| {
        let mut s = stage_scenario(o, &model, duration(f, o.quick), payload_g);
        s.name = Some(id.clone());
        s.origin = format!("paper suite run {id}");
        s.controller.insert("algorithm".into(), controller.into());
        s.reference = Some(match f {
            Some(f) => ReferenceSpec::paper_sine(f),
            None => ReferenceSpec::Triangle { vertices_um: None, segment_s: None },
        });
        runs.push(RunSpec { id, group, controller, frequency_hz: f, payload_g, scenario: s });
    };
    for f in FREQUENCIES {
        for c in CONTROLLERS {
            add(format!("table2_{c}_{f}hz"), Group::Table2, c, Some(f), 0.0);
        }
    }
    for c in ["SMC", "FOSMC"] {
        add(format!("triangle_{c}"), Group::Triangle, c, None, 0.0);
    }
    for f in FREQUENCIES {
        for m in PAYLOADS_G {
            add(format!("load_FOSMC_{f}hz_{m}g"), Group::Load, "FOSMC", Some(f), m);
        }
    }
    Ok(runs)
}

/// A finished run of the suite.
pub struct SuiteRun {
    pub spec: RunSpec,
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
    /// Where `run_paper` put the results: the output directory, or beside it
    /// ([`crate::util::partial_path`]) for an interrupted suite when an earlier result is there.
    pub written_to: Option<PathBuf>,
}

impl SuiteResults {
    pub fn find(&self, group: Group, controller: &str, f: Option<f64>, payload_g: f64) -> Option<&SuiteRun> {
        self.runs.iter().find(|r| {
            r.spec.group == group
                && r.spec.controller == controller
                && r.spec.frequency_hz == f
                && r.spec.payload_g == payload_g
        })
    }
}

/// Package the FMUs into `dir` when any is missing (a fresh machine runs only `harness paper`).
pub fn ensure_fmus(dir: &Path) -> Result<()> {
    let missing = crate::cli::package::FMUS.iter().any(|(id, _, _)| !dir.join(format!("{id}.fmu")).is_file());
    if missing {
        eprintln!("FMUs missing in {}: building and packaging them (harness package)", dir.display());
        let args = crate::cli::package::Args { out_dir: Some(dir.to_path_buf()), ..Default::default() };
        crate::cli::package::package(&args).context("packaging the FMUs for the paper suite")?;
    }
    Ok(())
}

/// Most worker threads `--jobs` may ask for: 4 per core (more only adds overhead).
pub fn max_jobs() -> usize {
    4 * std::thread::available_parallelism().map_or(2, |n| n.get())
}

/// Run the suite; with `traces`, each run's trace streams to `traces/<id>.csv` under it.
pub fn run_suite(o: &PaperOptions, traces: Option<&Path>) -> Result<SuiteResults> {
    let specs = suite(o)?;
    let first = specs.first().context("empty suite")?;
    // Resolve the endpoint once: hardware runs one experiment at a time.
    let hil = o.plant.apply(&first.scenario.hil)?;
    let sim = hil.plant == PlantKind::Fmu;
    let fmus = LoadedFmus::load(&o.fmu_dir.join("PiezoStage.fmu"), &o.fmu_dir.join("StageController.fmu"))?;
    let serial = o.serial || !sim || o.jobs == Some(1);
    let bar = if o.progress && std::io::stderr().is_terminal() {
        let b = indicatif::ProgressBar::new(specs.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} runs, {elapsed}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_prefix("paper suite");
        Some(b)
    } else {
        None
    };
    if let Some(t) = traces.filter(|_| o.traces) {
        std::fs::create_dir_all(t.join("traces")).with_context(|| format!("creating {}/traces", t.display()))?;
    }
    let one = |spec: &RunSpec| -> Result<Option<RunOutput>> {
        // After SIGINT/SIGTERM the runs not started yet are skipped; the running ones stop.
        if crate::hil::safety::SignalGuard::pending().is_some() {
            return Ok(None);
        }
        let p = prepare(&spec.scenario, &o.plant, Some(&fmus))?;
        let opts = RunOptions {
            handle_signals: true,
            trace: traces.filter(|_| o.traces).map(|t| t.join("traces").join(format!("{}.csv", spec.id))),
            keep_trace: o.traces,
            progress: false,
        };
        let out = run_prepared(&p, &opts).with_context(|| format!("paper run {}", spec.id))?;
        if let Some(b) = &bar {
            b.inc(1);
        }
        Ok(Some(out))
    };
    let t0 = Instant::now();
    let (outputs, threads): (Vec<Result<Option<RunOutput>>>, usize) = if serial {
        (specs.iter().map(one).collect(), 1)
    } else {
        let mut b = rayon::ThreadPoolBuilder::new();
        if let Some(j) = o.jobs {
            b = b.num_threads(j.clamp(1, max_jobs()));
        }
        let pool = b.build().context("starting the worker threads")?;
        let n = pool.current_num_threads();
        (pool.install(|| specs.par_iter().map(one).collect()), n)
    };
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
    Ok(SuiteResults { runs, skipped, options: o.clone(), endpoint, wall_s, threads, written_to: None })
}

impl SuiteResults {
    /// Some run was interrupted or skipped.
    pub fn partial(&self) -> bool {
        !self.skipped.is_empty() || self.runs.iter().any(|r| r.output.summary.partial)
    }
}

/// One row of table2.csv (exact columns `controller,frequency_hz,rms_um,max_pct,ma_um`).
pub fn table2_csv(r: &SuiteResults) -> String {
    let mut s = String::from("controller,frequency_hz,rms_um,max_pct,ma_um\n");
    for f in FREQUENCIES {
        for c in CONTROLLERS {
            if let Some(run) = r.find(Group::Table2, c, Some(f), 0.0) {
                let m = &run.summary().metrics;
                s += &format!("{c},{f},{:?},{:?},{:?}\n", m.rms_um, m.max_pct, m.ma_um);
            }
        }
    }
    s
}

pub fn triangle_csv(r: &SuiteResults) -> String {
    let mut s = String::from("controller,rms_um,max_pct,ma_um,sigma_bound_um\n");
    for c in ["SMC", "FOSMC"] {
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
    for f in FREQUENCIES {
        for m in PAYLOADS_G {
            if let Some(run) = r.find(Group::Load, "FOSMC", Some(f), m) {
                let x = &run.summary().metrics;
                let fn_hz = loaded_f_n(&r.options.stage, m);
                s += &format!("FOSMC,{f},{m},{fn_hz:.1},{:?},{:?},{:?}\n", x.rms_um, x.max_pct, x.ma_um);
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
    for c in ["SMC", "FOSMC"] {
        if let Some(run) = r.find(Group::Triangle, c, None, 0.0) {
            s += &format!("{c},triangle,{:?}\n", run.summary().tv_u_v_per_s);
        }
    }
    s
}

/// Write every output file (tables, runs.json, figures, report) into `dir` (the traces were
/// streamed there by the runs); returns the files written.
pub fn write_outputs(r: &SuiteResults, dir: &Path) -> Result<Vec<PathBuf>> {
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
    let runs: Vec<serde_json::Value> = r
        .runs
        .iter()
        .map(|x| {
            serde_json::json!({
                "id": x.spec.id, "group": x.spec.group, "controller": x.spec.controller,
                "frequency_hz": x.spec.frequency_hz, "payload_g": x.spec.payload_g,
                "summary": x.output.summary,
            })
        })
        .collect();
    let json = serde_json::json!({ "stage": r.options.stage, "quick": r.options.quick,
        "endpoint": r.endpoint, "partial": r.partial(), "skipped": r.skipped, "runs": runs });
    put(&mut written, "runs.json", &serde_json::to_string_pretty(&json)?)?;
    if r.options.traces {
        for x in &r.runs {
            written.push(dir.join("traces").join(format!("{}.csv", x.spec.id)));
        }
        written.extend(plot::write_figures(r, dir)?);
    }
    put(&mut written, "report.md", &report::report(r))?;
    Ok(written)
}

/// The whole job of `harness paper`: FMUs, suite, files (built aside and swapped into
/// `o.out`). Returns the results.
pub fn run_paper(o: &PaperOptions) -> Result<SuiteResults> {
    if o.jobs == Some(0) {
        bail!("--jobs must be at least 1");
    }
    ensure_fmus(&o.fmu_dir)?;
    let dir = crate::util::ResultDir::create(&o.out)?;
    let mut r = run_suite(o, Some(dir.path()))?;
    write_outputs(&r, dir.path())?;
    let extra = |stopped: String| {
        serde_json::json!({
            "command": std::env::args().collect::<Vec<_>>().join(" "),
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
    Ok(r)
}
