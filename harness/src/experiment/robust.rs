//! Monte Carlo over uncertain stages (`harness robust`, `harness merge`, `harness tune --robust`, the
//! paper's robustness table): N stages drawn around a scenario's plant, each run through the closed
//! loop of `harness run`.
//!
//! **The draw.** Every `--spread NAME=PCT` perturbs the plant FMU's Real parameter NAME around the
//! scenario's value v0, **uniformly**: v = v0 (1 + PCT/100 (2 U - 1)), U uniform in [0, 1), so v lies
//! in v0 (1 +- PCT/100) (PCT below 100, so v keeps v0's sign). U comes from the seeded generator of
//! the plant's sensor noise (`piezo_models::rng`, xoshiro256++), seeded from (seed, sample index,
//! parameter name) alone: sample i is the same stage in every run, whatever the sharding, the order of
//! the spreads or the other parameters.
//!
//! **Files** (`DIR/`): `samples.csv` (one row per sample and controller: the drawn values, RMS, MAX,
//! MA and whether the run diverged), `summary.csv` (per controller: median, p90, p99 and worst RMS,
//! the share diverged), `rms_cdf.svg` (the RMS's empirical CDF per controller) and `robust.json` (the
//! study: scenario, seed, spreads, controllers, shard). A sample **diverged** when its run failed by the
//! rule of the tuning cost ([`super::metrics::failure`]): stopped early (a fault, the safety monitor),
//! a metric not finite, RMS above 10 % of the range, or a limit cycle. Its RMS then counts as +inf in
//! the percentiles and the worst (summary.csv says inf).
//!
//! **Shards.** `--shard K/N` runs the samples i with i mod N = K. `harness merge` joins shard
//! directories into the unsharded result: samples.csv, summary.csv, rms_cdf.svg and robust.json are
//! the unsharded run's byte for byte (manifest.json records each command).
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::metrics::{param_f64, quantile, ReferenceScale};
use super::prepare::Prepared;
use super::run::{run_prepared, RunOptions, RunSummary};
use super::uncertainty::{Split, UncertaintySet};
use crate::fmu::{Causality, Fmu, VarType};

/// One relative spread of a plant parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub name: String,
    /// In per cent (10 for `a1=10%`).
    pub pct: f64,
}

/// `NAME=PCT%,NAME=PCT%,...` (also accepted repeated: the lists are concatenated).
pub fn parse_spreads(text: &str) -> Result<Vec<Spread>> {
    let mut out: Vec<Spread> = Vec::new();
    for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (name, v) =
            item.split_once('=').ok_or_else(|| anyhow!("--spread `{item}`: expected NAME=PCT%, e.g. a1=10%"))?;
        let (name, v) = (name.trim(), v.trim());
        let Some(num) = v.strip_suffix('%') else {
            bail!("--spread `{item}`: write the relative spread in per cent with a % sign, e.g. {name}=10%");
        };
        let pct: f64 = num.trim().parse().map_err(|_| anyhow!("--spread `{item}`: `{num}` is not a number"))?;
        if !pct.is_finite() {
            bail!("--spread `{item}`: the spread must be finite");
        }
        if pct < 0.0 {
            bail!("--spread `{item}`: the spread must not be negative (it is a half-width: {name}={}% )", -pct);
        }
        if pct >= 100.0 {
            bail!("--spread `{item}`: the spread must be below 100 % (the drawn value keeps the parameter's sign)");
        }
        if name.is_empty() {
            bail!("--spread `{item}`: no parameter name");
        }
        if out.iter().any(|s| s.name == name) {
            bail!("--spread: `{name}` is given twice");
        }
        out.push(Spread { name: name.to_string(), pct });
    }
    if out.is_empty() {
        bail!("--spread: no NAME=PCT% given");
    }
    Ok(out)
}

/// Check the spreads name Real parameters of the plant FMU (unknown names get suggestions).
pub fn check_spreads(plant: &Fmu, spreads: &[Spread]) -> Result<()> {
    for s in spreads {
        let v = plant.variable(&s.name).map_err(|e| anyhow!("--spread {}: {e}", s.name))?;
        if v.causality != Causality::Parameter {
            bail!("--spread {}: `{}` is {:?} of the plant FMU, not a parameter", s.name, s.name, v.causality);
        }
        if v.ty != VarType::Real {
            bail!("--spread {}: `{}` is a {} parameter; only Real parameters can be spread", s.name, s.name, v.ty);
        }
    }
    Ok(())
}

fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3))
}

/// The factor 1 + PCT/100 (2 U - 1) of parameter `name` in sample `i` (module documentation).
pub fn factor(seed: u64, i: u64, s: &Spread) -> f64 {
    let key = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ i.wrapping_mul(0xD1B5_4A32_D192_ED03) ^ fnv1a(&s.name);
    let u = piezo_models::rng::Rng::new(key).uniform();
    1.0 + s.pct / 100.0 * (2.0 * u - 1.0)
}

/// A scenario's plant values to perturb: (name, value in the scenario).
pub fn base_values(p: &Prepared, spreads: &[Spread]) -> Result<Vec<f64>> {
    spreads
        .iter()
        .map(|s| {
            let v = param_f64(p, "plant", &s.name)?;
            if v == 0.0 && s.pct > 0.0 {
                bail!(
                    "--spread {}={}%: {} is 0 in the scenario, so a relative spread does nothing",
                    s.name,
                    s.pct,
                    s.name
                );
            }
            Ok(v)
        })
        .collect()
}

/// The plant values of sample `i`.
pub fn sample_values(seed: u64, i: u64, spreads: &[Spread], base: &[f64]) -> Vec<f64> {
    spreads.iter().zip(base).map(|(s, v0)| v0 * factor(seed, i, s)).collect()
}

/// `p` with the plant parameters set to `values`.
pub fn perturbed(p: &Prepared, spreads: &[Spread], values: &[f64]) -> Result<Prepared> {
    let mut q = p.clone();
    for (s, v) in spreads.iter().zip(values) {
        q.set_parameter("plant", &s.name, &toml::Value::Float(*v))?;
    }
    Ok(q)
}

/// What the stages of a study are drawn from.
#[derive(Debug, Clone, PartialEq)]
pub enum Draws {
    /// `--spread`: relative uniform spreads around each controller's scenario values.
    Spread { spreads: Vec<Spread>, seed: u64 },
    /// One split of an uncertainty set (its stages are the same for every controller).
    Set { set: UncertaintySet, split: Split },
}

impl Draws {
    /// The names of the drawn values, in column order.
    pub fn names(&self) -> Vec<String> {
        match self {
            Draws::Spread { spreads, .. } => spreads.iter().map(|s| s.name.clone()).collect(),
            Draws::Set { set, .. } => set.entries.iter().map(|e| e.name.clone()).collect(),
        }
    }

    /// Stage `i` of variant `v`: the drawn values and its run.
    pub fn stage(&self, v: &Variant, i: u64) -> Result<(Vec<f64>, Prepared)> {
        match self {
            Draws::Spread { spreads, seed } => {
                let values = sample_values(*seed, i, spreads, &base_values(&v.prepared, spreads)?);
                let q = perturbed(&v.prepared, spreads, &values)?;
                Ok((values, q))
            }
            Draws::Set { set, split } => {
                let st = set.draw(*split, i);
                let q = set.apply(&v.prepared, &st)?;
                Ok((st.values.into_iter().map(|x| x.1).collect(), q))
            }
        }
    }
}

/// One controller of a study: a label and the prepared scenario it runs.
#[derive(Clone)]
pub struct Variant {
    pub label: String,
    pub prepared: Prepared,
    pub scale: ReferenceScale,
}

/// What `robust.json` records: the study, whatever the shard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustSpec {
    pub scenario: String,
    pub samples: u64,
    pub seed: u64,
    pub distribution: String,
    pub spread: Vec<Spread>,
    pub controllers: Vec<String>,
    /// (K, N), or None for the whole study.
    pub shard: Option<(u64, u64)>,
    /// Not every sample of the shard ran (SIGINT/SIGTERM).
    pub partial: bool,
    /// The uncertainty set drawn from (its file, seed and every entry's law and unit), and the
    /// split; None with `--spread`.
    #[serde(default)]
    pub uncertainty: Option<serde_json::Value>,
    #[serde(default)]
    pub split: Option<String>,
    /// The drawn values' names (samples.csv's columns; the spreads' names with `--spread`).
    #[serde(default)]
    pub parameters: Vec<String>,
    /// The study's input files by content: (path as given, SHA-256). Shards of one study have the
    /// same; `harness merge` refuses shards whose inputs differ, naming the file.
    #[serde(default)]
    pub inputs: Vec<(String, String)>,
}

/// Most samples a study may have (shards of it: at most [`MAX_SHARD_SAMPLES`] each).
pub const MAX_SAMPLES: u64 = 1_000_000_000_000;
/// Most samples one process runs or merges: its rows are held in memory (about 150 bytes each per
/// controller), so a larger study is sharded (`--shard K/N`) and its shards summarised per shard.
pub const MAX_SHARD_SAMPLES: u64 = 1_000_000;

impl RobustSpec {
    /// The study of `samples` stages drawn by `draws`.
    pub fn new(
        scenario: String,
        samples: u64,
        draws: &Draws,
        controllers: Vec<String>,
        shard: Option<(u64, u64)>,
    ) -> RobustSpec {
        let (seed, spread, uncertainty, split) = match draws {
            Draws::Spread { spreads, seed } => (*seed, spreads.clone(), None, None),
            Draws::Set { set, split } => (set.seed, Vec::new(), Some(set.describe()), Some(split.as_str().to_string())),
        };
        RobustSpec {
            scenario,
            samples,
            seed,
            distribution: if uncertainty.is_some() { "uncertainty set" } else { "uniform" }.into(),
            spread,
            controllers,
            shard,
            partial: false,
            parameters: if uncertainty.is_some() { draws.names() } else { Vec::new() },
            uncertainty,
            split,
            inputs: Vec::new(),
        }
    }

    /// Record the content of every input file (see [`RobustSpec::inputs`]).
    pub fn with_inputs(mut self, files: &[&Path]) -> Result<RobustSpec> {
        let mut seen = std::collections::BTreeSet::new();
        for f in files {
            if seen.insert(f.to_path_buf()) {
                self.inputs.push((f.display().to_string(), crate::util::sha256_file(f)?));
            }
        }
        Ok(self)
    }

    /// The drawn values' names.
    pub fn parameter_names(&self) -> Vec<String> {
        if self.parameters.is_empty() {
            self.spread.iter().map(|s| s.name.clone()).collect()
        } else {
            self.parameters.clone()
        }
    }
}

/// One run of a study.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleRow {
    pub sample: u64,
    /// Index into the controllers.
    pub variant: usize,
    pub values: Vec<f64>,
    pub rms_um: f64,
    pub max_pct: f64,
    pub ma_um: f64,
    pub diverged: bool,
    /// The run oscillated (see [`super::metrics::Verdict`]).
    pub degraded: bool,
    pub rms_true_um: f64,
    pub max_true_pct: f64,
}

impl SampleRow {
    /// A row from a run's summary and its verdict.
    pub fn of(sample: u64, variant: usize, values: Vec<f64>, s: &RunSummary, scale: &ReferenceScale) -> SampleRow {
        let v = super::metrics::classify(s, scale);
        SampleRow {
            sample,
            variant,
            values,
            rms_um: s.metrics.rms_um,
            max_pct: s.metrics.max_pct,
            ma_um: s.metrics.ma_um,
            diverged: matches!(v, super::metrics::Verdict::Diverged(_)),
            degraded: matches!(v, super::metrics::Verdict::Degraded(_)),
            rms_true_um: s.rms_true_um,
            max_true_pct: s.max_true_pct,
        }
    }
}

/// The samples of shard (K, N) of `n` samples.
pub fn shard_samples(n: u64, shard: Option<(u64, u64)>) -> Vec<u64> {
    match shard {
        None => (0..n).collect(),
        Some((k, m)) => (k..n).step_by(m.max(1) as usize).collect(),
    }
}

/// `K/N` with 0 <= K < N.
pub fn parse_shard(s: &str) -> Result<(u64, u64)> {
    let (k, n) = s.split_once('/').ok_or_else(|| anyhow!("--shard `{s}`: expected K/N, e.g. 0/4"))?;
    let k: u64 = k.trim().parse().map_err(|_| anyhow!("--shard `{s}`: K must be a whole number"))?;
    let n: u64 = n.trim().parse().map_err(|_| anyhow!("--shard `{s}`: N must be a whole number"))?;
    if n == 0 {
        bail!("--shard `{s}`: N must be at least 1");
    }
    if k >= n {
        bail!("--shard `{s}`: K = {k} must be below N = {n} (shards are numbered 0 to {})", n - 1);
    }
    Ok((k, n))
}

/// Run the study's samples (`samples`, sorted) for every variant, in parallel on `pool` (or
/// serially), skipping what is left after SIGINT/SIGTERM (the bool: some were skipped). Rows are in
/// (variant, sample) order, whatever the threads did.
pub fn run_study(
    variants: &[Variant],
    draws: &Draws,
    samples: &[u64],
    pool: Option<&rayon::ThreadPool>,
    bar: Option<&indicatif::ProgressBar>,
) -> Result<(Vec<SampleRow>, bool)> {
    let names = draws.names();
    let jobs: Vec<(usize, u64)> = (0..variants.len()).flat_map(|j| samples.iter().map(move |&i| (j, i))).collect();
    let one = |&(j, i): &(usize, u64)| -> Result<Option<SampleRow>> {
        if crate::hil::safety::SignalGuard::pending().is_some() {
            return Ok(None);
        }
        let v = &variants[j];
        let (values, q) = draws.stage(v, i)?;
        let s = run_prepared(&q, &RunOptions::default()).map(|o| o.summary).with_context(|| {
            let drawn: Vec<String> = names.iter().zip(&values).map(|(n, x)| format!("{n} = {x}")).collect();
            format!("robust sample {i} ({}), {}", drawn.join(", "), v.label)
        })?;
        if let Some(b) = bar {
            b.inc(1);
        }
        Ok(Some(SampleRow::of(i, j, values, &s, &v.scale)))
    };
    let out: Vec<Result<Option<SampleRow>>> = match pool {
        Some(p) => p.install(|| jobs.par_iter().map(one).collect()),
        None => jobs.iter().map(one).collect(),
    };
    let mut rows = Vec::with_capacity(out.len());
    let mut skipped = false;
    for r in out {
        match r? {
            Some(row) => rows.push(row),
            None => skipped = true,
        }
    }
    Ok((rows, skipped))
}

/// One controller's summary row.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SummaryRow {
    pub controller: String,
    pub samples: usize,
    pub median_rms_um: f64,
    pub p90_rms_um: f64,
    pub p99_rms_um: f64,
    pub worst_rms_um: f64,
    pub diverged_pct: f64,
    /// Share of the runs that oscillated (degraded, not diverged).
    pub degraded_pct: f64,
    /// 95 % Clopper-Pearson intervals of the two rates (%).
    pub diverged_ci_lo_pct: f64,
    pub diverged_ci_hi_pct: f64,
    pub degraded_ci_lo_pct: f64,
    pub degraded_ci_hi_pct: f64,
    /// Median RMS of x_ref - x_true (the error without sensor noise; diverged runs +inf).
    pub median_rms_true_um: f64,
}

impl SummaryRow {
    /// The one line `harness robust` and `harness merge` print per controller.
    pub fn line(&self) -> String {
        format!(
            "{:24} median {:.4} µm, p90 {:.4}, p99 {:.4}, worst {:.4}, diverged {:.1} %, degraded {:.1} %",
            self.controller,
            self.median_rms_um,
            self.p90_rms_um,
            self.p99_rms_um,
            self.worst_rms_um,
            self.diverged_pct,
            self.degraded_pct
        )
    }
}

/// The summary of one controller's rows (diverged runs count as +inf RMS).
pub fn summarize(label: &str, rows: &[&SampleRow]) -> SummaryRow {
    let rms: Vec<f64> = rows.iter().map(|r| if r.diverged { f64::INFINITY } else { r.rms_um }).collect();
    let rms_true: Vec<f64> = rows.iter().map(|r| if r.diverged { f64::INFINITY } else { r.rms_true_um }).collect();
    let n = rows.len() as u64;
    let div = rows.iter().filter(|r| r.diverged).count() as u64;
    let deg = rows.iter().filter(|r| r.degraded).count() as u64;
    let pct = |k: u64| if n == 0 { f64::NAN } else { 100.0 * k as f64 / n as f64 };
    let (dv_lo, dv_hi) = super::stats::clopper_pearson(div, n, 0.95);
    let (dg_lo, dg_hi) = super::stats::clopper_pearson(deg, n, 0.95);
    SummaryRow {
        controller: label.to_string(),
        samples: rows.len(),
        median_rms_um: quantile(&rms, 0.5),
        p90_rms_um: quantile(&rms, 0.9),
        p99_rms_um: quantile(&rms, 0.99),
        worst_rms_um: quantile(&rms, 1.0),
        diverged_pct: pct(div),
        degraded_pct: pct(deg),
        diverged_ci_lo_pct: 100.0 * dv_lo,
        diverged_ci_hi_pct: 100.0 * dv_hi,
        degraded_ci_lo_pct: 100.0 * dg_lo,
        degraded_ci_hi_pct: 100.0 * dg_hi,
        median_rms_true_um: quantile(&rms_true, 0.5),
    }
}

/// The columns after the drawn values.
const SAMPLE_TAIL: &str = "rms_um,max_pct,ma_um,diverged,degraded,rms_true_um,max_true_pct";

fn samples_csv(spec: &RobustSpec, rows: &[SampleRow]) -> String {
    let mut s = String::from("sample,controller");
    for n in spec.parameter_names() {
        s += &format!(",{n}");
    }
    s += &format!(",{SAMPLE_TAIL}\n");
    for r in rows {
        s += &format!("{},{}", r.sample, spec.controllers[r.variant]);
        for v in &r.values {
            s += &format!(",{v:?}");
        }
        s += &format!(
            ",{:?},{:?},{:?},{},{},{:?},{:?}\n",
            r.rms_um,
            r.max_pct,
            r.ma_um,
            u8::from(r.diverged),
            u8::from(r.degraded),
            r.rms_true_um,
            r.max_true_pct
        );
    }
    s
}

/// The summary rows of a study, one per controller in order.
pub fn summary(spec: &RobustSpec, rows: &[SampleRow]) -> Vec<SummaryRow> {
    spec.controllers
        .iter()
        .enumerate()
        .map(|(j, label)| summarize(label, &rows.iter().filter(|r| r.variant == j).collect::<Vec<_>>()))
        .collect()
}

fn summary_csv(rows: &[SummaryRow]) -> String {
    let mut s = String::from(
        "controller,samples,median_rms_um,p90_rms_um,p99_rms_um,worst_rms_um,diverged_pct,degraded_pct,\
         diverged_ci_lo_pct,diverged_ci_hi_pct,degraded_ci_lo_pct,degraded_ci_hi_pct,median_rms_true_um\n",
    );
    for r in rows {
        s += &format!(
            "{},{},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?}\n",
            r.controller,
            r.samples,
            r.median_rms_um,
            r.p90_rms_um,
            r.p99_rms_um,
            r.worst_rms_um,
            r.diverged_pct,
            r.degraded_pct,
            r.diverged_ci_lo_pct,
            r.diverged_ci_hi_pct,
            r.degraded_ci_lo_pct,
            r.degraded_ci_hi_pct,
            r.median_rms_true_um
        );
    }
    s
}

/// The RMS's empirical CDF per controller (diverged samples are off the right edge; the legend
/// gives their share).
pub fn cdf_svg(path: &Path, title: &str, groups: &[(String, Vec<f64>, usize)]) -> Result<()> {
    use plotters::prelude::*;
    let series: Vec<crate::paper::plot::Series> = groups
        .iter()
        .enumerate()
        .map(|(k, (label, rms, diverged))| {
            crate::paper::plot::cdf_series(label, rms, *diverged, crate::paper::plot::palette(k))
        })
        .collect();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE)?;
        crate::paper::plot::lines(&root, title, "RMS error (µm)", "share of samples <= RMS", &series)?;
        root.present()?;
    }
    crate::util::write_atomic(path, svg.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

/// Write a study's files into `dir` (samples.csv, summary.csv, rms_cdf.svg, robust.json).
pub fn write_study(dir: &Path, spec: &RobustSpec, rows: &[SampleRow]) -> Result<Vec<SummaryRow>> {
    let sum = summary(spec, rows);
    crate::util::write_atomic(&dir.join("samples.csv"), samples_csv(spec, rows).as_bytes())?;
    crate::util::write_atomic(&dir.join("summary.csv"), summary_csv(&sum).as_bytes())?;
    crate::util::write_atomic(&dir.join("robust.json"), serde_json::to_string_pretty(spec)?.as_bytes())?;
    let title = format!("{}: RMS over {} stages", spec.scenario, spec.samples);
    cdf_svg(&dir.join("rms_cdf.svg"), &title, &cdf_groups(spec, rows))?;
    Ok(sum)
}

/// What [`cdf_svg`] draws, per controller of a study: its label, the RMS of the samples that did
/// not diverge, and how many did.
pub fn cdf_groups(spec: &RobustSpec, rows: &[SampleRow]) -> Vec<(String, Vec<f64>, usize)> {
    spec.controllers
        .iter()
        .enumerate()
        .map(|(j, l)| {
            let mine: Vec<&SampleRow> = rows.iter().filter(|r| r.variant == j).collect();
            (
                l.clone(),
                mine.iter().filter(|r| !r.diverged).map(|r| r.rms_um).collect(),
                mine.iter().filter(|r| r.diverged).count(),
            )
        })
        .collect()
}

/// Read a study directory back (robust.json and samples.csv).
pub fn read_study(dir: &Path) -> Result<(RobustSpec, Vec<SampleRow>)> {
    let jp = dir.join("robust.json");
    let spec: RobustSpec = serde_json::from_str(
        &crate::util::read_text(&jp, "study", crate::util::MAX_TEXT_BYTES)
            .with_context(|| format!("{}: not a `harness robust` result", dir.display()))?,
    )
    .with_context(|| format!("reading {}", jp.display()))?;
    let cp = dir.join("samples.csv");
    let text = crate::util::read_text(&cp, "samples", crate::record::MAX_CSV_BYTES)?;
    let mut lines = text.lines();
    let head = lines.next().unwrap_or_default();
    let want = samples_csv(&spec, &[]);
    if head != want.trim_end() {
        bail!("{}: header `{head}` does not match robust.json's study", cp.display());
    }
    let np = spec.parameter_names().len();
    let mut rows = Vec::new();
    for (n, l) in lines.enumerate() {
        let f: Vec<&str> = l.split(',').collect();
        let bad = || anyhow!("{} line {}: cannot read `{l}`", cp.display(), n + 2);
        if f.len() != 2 + np + 7 {
            return Err(bad());
        }
        let flag = |s: &str| match s {
            "0" => Ok(false),
            "1" => Ok(true),
            _ => Err(bad()),
        };
        let num = |s: &str| s.parse::<f64>().map_err(|_| bad());
        let variant = spec.controllers.iter().position(|c| c == f[1]).ok_or_else(bad)?;
        rows.push(SampleRow {
            sample: f[0].parse().map_err(|_| bad())?,
            variant,
            values: f[2..2 + np].iter().map(|s| num(s)).collect::<Result<_>>()?,
            rms_um: num(f[2 + np])?,
            max_pct: num(f[3 + np])?,
            ma_um: num(f[4 + np])?,
            diverged: flag(f[5 + np])?,
            degraded: flag(f[6 + np])?,
            rms_true_um: num(f[7 + np])?,
            max_true_pct: num(f[8 + np])?,
        });
        let r = rows.last().expect("just pushed");
        // A row a run could have written: a verdict is one of ok, degraded, diverged; an error is not
        // negative, and not finite only when the run diverged.
        let sane = |v: f64| v >= 0.0 || v.is_nan();
        if (r.diverged && r.degraded)
            || ![r.rms_um, r.max_pct, r.ma_um].iter().all(|v| sane(*v) && (v.is_finite() || r.diverged))
            || !r.values.iter().all(|v| v.is_finite())
        {
            bail!("{} line {}: not a row `harness robust` writes: `{l}`", cp.display(), n + 2);
        }
    }
    // Drawn values inside their laws (uniform entries of an uncertainty set).
    if let Some(u) = &spec.uncertainty {
        for (k, law) in u["parameters"].as_array().into_iter().flatten().map(|p| &p["law"]).enumerate() {
            if let (Some(lo), Some(hi)) = (law["lo"].as_f64(), law["hi"].as_f64()) {
                if let Some(r) = rows.iter().find(|r| r.values.get(k).is_some_and(|v| !(lo..=hi).contains(v))) {
                    bail!(
                        "{}: sample {} has {} = {}, outside its law [{lo}, {hi}]: not a row `harness robust` writes",
                        cp.display(),
                        r.sample,
                        spec.parameter_names().get(k).cloned().unwrap_or_default(),
                        r.values[k]
                    );
                }
            }
        }
    }
    Ok((spec, rows))
}

/// `harness merge`: join shard directories into the unsharded result in `out` (a ResultDir).
pub fn merge(out: &Path, shards: &[PathBuf]) -> Result<Vec<SummaryRow>> {
    if shards.is_empty() {
        bail!("merge: give the shard directories to join");
    }
    let inputs: Vec<&Path> = shards.iter().map(PathBuf::as_path).collect();
    crate::util::refuse_input_as_output(out, &inputs)?;
    let mut first: Option<RobustSpec> = None;
    let mut seen = Vec::new();
    let mut rows = Vec::new();
    for d in shards {
        let (spec, r) = read_study(d)?;
        if spec.partial {
            bail!("{}: this shard was interrupted (robust.json says partial); run it again", d.display());
        }
        let Some((k, n)) = spec.shard else {
            bail!("{}: not a shard (robust.json has no shard): nothing to merge", d.display());
        };
        let whole = RobustSpec { shard: None, ..spec.clone() };
        if whole.samples > MAX_SHARD_SAMPLES {
            bail!(
                "merge: the study has {} samples, more than the {MAX_SHARD_SAMPLES} one process holds; summarise its \
                 shards one by one",
                whole.samples
            );
        }
        if let Some(f) = &first {
            for ((a, ha), (_, hb)) in f.inputs.iter().zip(&whole.inputs) {
                if ha != hb {
                    bail!(
                        "{}: a shard of another study: its input {a} differs in content from {}'s (edited between the \
                         shards?): run the shards again from the same inputs",
                        d.display(),
                        shards[0].display()
                    );
                }
            }
        }
        match &first {
            None => first = Some(whole.clone()),
            Some(f) if *f != whole => bail!(
                "{}: a shard of another study (scenario, samples, seed, spreads or controllers differ from {})",
                d.display(),
                shards[0].display()
            ),
            _ => {}
        }
        if seen.iter().any(|(kk, _)| *kk == k) {
            bail!("{}: shard {k}/{n} is given twice", d.display());
        }
        let want = shard_samples(whole.samples, Some((k, n)));
        let mut got: Vec<u64> = r.iter().filter(|x| x.variant == 0).map(|x| x.sample).collect();
        got.sort_unstable();
        if got != want || r.len() != want.len() * whole.controllers.len() {
            bail!("{}: shard {k}/{n} does not hold exactly its samples", d.display());
        }
        seen.push((k, n));
        rows.extend(r);
    }
    let spec = first.expect("at least one shard");
    let n = seen[0].1;
    if seen.iter().any(|(_, m)| *m != n) {
        bail!("merge: the shards were cut into different numbers of parts");
    }
    if seen.len() as u64 != n {
        let mut missing: Vec<u64> = (0..n).filter(|k| !seen.iter().any(|(kk, _)| kk == k)).collect();
        missing.truncate(8);
        bail!("merge: {} of {n} shards given; missing shard(s) {:?}", seen.len(), missing);
    }
    rows.sort_by_key(|r| (r.variant, r.sample));
    let dir = crate::util::ResultDir::create(out)?;
    let sum = write_study(dir.path(), &spec, &rows)?;
    dir.commit(serde_json::json!({
        "command": crate::util::command_line(),
        "stopped": "completed",
        "merged_from": shards.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
    }))?;
    Ok(sum)
}
