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
use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::metrics::{param_f64, ReferenceScale};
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

/// Most samples a study may have (its rows stream to disk: memory does not grow with them).
pub const MAX_SAMPLES: u64 = 1_000_000_000_000;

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

/// Jobs run per parallel chunk of a study: the rows in memory at a time, whatever the count.
const CHUNK: u64 = 4096;

/// Run the study's samples of `shard` (all `n` without one) for every variant, in parallel on
/// `pool` (or serially), handing each row to `sink` in (variant, sample) order as its chunk ends;
/// after SIGINT/SIGTERM the rest is skipped (the bool). Returns the rows handed over.
pub fn run_study(
    variants: &[Variant],
    draws: &Draws,
    (n, shard): (u64, Option<(u64, u64)>),
    pool: Option<&rayon::ThreadPool>,
    bar: Option<&indicatif::ProgressBar>,
    sink: &mut dyn FnMut(&SampleRow) -> Result<()>,
) -> Result<(u64, bool)> {
    let names = draws.names();
    let m = super::study::shard_len(n, shard);
    let one = |g: u64| -> Result<Option<SampleRow>> {
        if crate::runtime::safety::SignalGuard::pending().is_some() {
            return Ok(None);
        }
        let (j, i) = ((g / m) as usize, super::study::shard_sample(shard, g % m));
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
    let total = m * variants.len() as u64;
    let (mut rows, mut skipped) = (0, false);
    for start in (0..total).step_by(CHUNK as usize) {
        let jobs = start..(start + CHUNK).min(total);
        let out: Vec<Result<Option<SampleRow>>> = match pool {
            Some(p) => p.install(|| jobs.into_par_iter().map(one).collect()),
            None => jobs.map(one).collect(),
        };
        for r in out {
            match r? {
                Some(row) => {
                    sink(&row)?;
                    rows += 1;
                }
                None => skipped = true,
            }
        }
        if skipped {
            break;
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

/// The RMS's empirical CDF per controller (diverged samples are off the right edge; the legend
/// gives their share).
pub fn cdf_svg(path: &Path, title: &str, series: &[crate::chart::Series]) -> Result<()> {
    use plotters::prelude::*;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE)?;
        crate::chart::lines(&root, title, "RMS error (µm)", "share of samples <= RMS", series)?;
        root.present()?;
    }
    crate::util::write_atomic(path, svg.as_bytes()).with_context(|| format!("writing {}", path.display()))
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
