//! The uncertainty set: the family of stages a controller must hold on, and the stages drawn from
//! it (`scenarios/uncertainty.toml`, read by `harness tune`, `harness robust` and `harness paper`).
//!
//! **The file.** A list of `[[parameter]]` entries, each a plant FMU parameter (`a1`, `zeta`,
//! `noise_rms`, `seed`, ...) or one of the scenario keys `payload_g` and `delay_samples`, with its
//! distribution and unit:
//! - `distribution = "uniform"` with `relative_pct = P`: uniform in c (1 +- P/100) around the centre
//!   c, the controller's internal-model value when the controller FMU has a parameter of that name
//!   (a1, a2, alpha, f1, g0: so both signs of model mismatch are covered), else the plant's value in
//!   the base scenario (amp_gain);
//! - `distribution = "uniform"` with `range = [LO, HI]`: uniform in [LO, HI] in the entry's unit;
//! - `distribution = "choice"` with `values = [...]`: one of the values, each as likely;
//! - `distribution = "seed"`: a fresh noise seed per stage (an integer in [1, 2^31 - 1]).
//!
//! **Stages.** A stage is drawn from (seed, split, index) alone: each entry's U in [0, 1) comes
//! from the plant's noise generator (xoshiro256++) seeded by a hash of the four, so stage i of a
//! split is the same stage whatever else is drawn, sharded or reordered, and the splits `train`
//! (tuning) and `test` (judging) never share a stage (tested). The nominal stage is the base
//! scenario itself (the paper suite's stage).
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Result};
use serde::{Deserialize, Serialize};

use super::metrics::param_f64;
use super::prepare::Prepared;
use crate::fmu::{Causality, VarType};

/// Training and test stages never coincide: they are drawn from different splits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Stages for tuning.
    Train,
    /// Stages for judging.
    Test,
}

impl Split {
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
        }
    }
    fn salt(self) -> u64 {
        match self {
            Split::Train => 0x7472_6169_6e00_0001,
            Split::Test => 0x7465_7374_0000_0002,
        }
    }
}

/// One `[[parameter]]` entry as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EntrySpec {
    pub name: String,
    pub distribution: String,
    #[serde(default)]
    pub relative_pct: Option<f64>,
    #[serde(default)]
    pub range: Option<[f64; 2]>,
    #[serde(default)]
    pub values: Option<Vec<f64>>,
    pub unit: String,
    #[serde(default)]
    pub description: String,
}

/// The file (`scenarios/uncertainty.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UncertaintyFile {
    #[serde(default)]
    pub description: String,
    /// Seed of the stage draws.
    pub seed: u64,
    /// Default number of training stages (beside the nominal one) and of test stages.
    pub train_stages: u64,
    pub test_stages: u64,
    pub parameter: Vec<EntrySpec>,
}

/// Where a drawn value goes.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// A plant FMU parameter (an Integer one, such as `seed`, gets the value rounded).
    Plant { name: String, integer: bool },
    /// The payload in g (the plant's m_load in kg).
    PayloadG,
    /// The computation delay in samples (the controller.u -> plant.u connection).
    DelaySamples,
}

/// An entry's distribution, resolved to absolute values.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "distribution", rename_all = "lowercase")]
pub enum Dist {
    Uniform { lo: f64, hi: f64 },
    Choice { values: Vec<f64> },
    Seed,
}

/// An entry resolved against a base scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    pub name: String,
    pub target: Target,
    pub dist: Dist,
    pub unit: String,
}

/// The uncertainty set, resolved against a base scenario (its centres known).
#[derive(Debug, Clone, PartialEq)]
pub struct UncertaintySet {
    /// The file it came from, as given.
    pub source: String,
    pub seed: u64,
    pub train_stages: u64,
    pub test_stages: u64,
    pub entries: Vec<Entry>,
}

/// The committed uncertainty set.
pub fn default_path() -> PathBuf {
    crate::util::workspace_root().join("scenarios").join("uncertainty.toml")
}

impl UncertaintyFile {
    pub fn load(path: &Path) -> Result<UncertaintyFile> {
        let text = crate::util::read_text(path, "the uncertainty set", crate::util::MAX_TEXT_BYTES)?;
        let f: UncertaintyFile =
            toml::from_str(&text).map_err(|e| anyhow!("{}: not an uncertainty set: {e}", path.display()))?;
        if f.parameter.is_empty() {
            bail!("{}: no [[parameter]] entry", path.display());
        }
        Ok(f)
    }

    /// Resolve every entry against `base` (a prepared scenario: its plant and controller FMUs and
    /// values). Every problem is reported, not the first.
    pub fn resolve(&self, source: &str, base: &Prepared) -> Result<UncertaintySet> {
        let mut entries = Vec::new();
        let mut problems = Vec::new();
        for (k, e) in self.parameter.iter().enumerate() {
            match resolve_entry(e, base) {
                Ok(r) if entries.iter().any(|x: &Entry| x.name == r.name) => {
                    problems.push(format!("parameter `{}` is given twice", r.name))
                }
                Ok(r) => entries.push(r),
                Err(err) => problems.push(format!("[[parameter]] {} (`{}`): {err:#}", k + 1, e.name)),
            }
        }
        if !problems.is_empty() {
            bail!("{source}: {}", problems.join("; "));
        }
        Ok(UncertaintySet {
            source: source.to_string(),
            seed: self.seed,
            train_stages: self.train_stages,
            test_stages: self.test_stages,
            entries,
        })
    }
}

fn resolve_entry(e: &EntrySpec, base: &Prepared) -> Result<Entry> {
    let plant = base.fmu("plant").ok_or_else(|| anyhow!("the scenario has no plant FMU"))?;
    let target = match e.name.as_str() {
        "payload_g" => Target::PayloadG,
        "delay_samples" => Target::DelaySamples,
        "m_load" => bail!("give the payload as `payload_g` (in g)"),
        n => {
            let v = plant.variable(n).map_err(|err| anyhow!("{err}"))?;
            if v.causality != Causality::Parameter {
                bail!("`{n}` is {:?} of the plant FMU, not a parameter", v.causality);
            }
            if !matches!(v.ty, VarType::Real | VarType::Integer) {
                bail!("`{n}` is a {} parameter; only Real and Integer parameters can vary", v.ty);
            }
            Target::Plant { name: n.into(), integer: v.ty == VarType::Integer }
        }
    };
    let finite = |v: f64, what: &str| -> Result<f64> {
        if v.is_finite() {
            Ok(v)
        } else {
            bail!("{what} must be finite, got {v}")
        }
    };
    let dist = match (e.distribution.as_str(), e.relative_pct, e.range, &e.values) {
        ("uniform", Some(p), None, None) => {
            let p = finite(p, "relative_pct")?;
            if !(0.0..100.0).contains(&p) {
                bail!("relative_pct must lie in [0, 100), got {p}");
            }
            let c = centre(&e.name, &target, base)?;
            if c == 0.0 {
                bail!("a relative spread of a parameter whose centre is 0 does nothing: give a range");
            }
            let (a, b) = (c * (1.0 - p / 100.0), c * (1.0 + p / 100.0));
            Dist::Uniform { lo: a.min(b), hi: a.max(b) }
        }
        ("uniform", None, Some([lo, hi]), None) => {
            let (lo, hi) = (finite(lo, "range LO")?, finite(hi, "range HI")?);
            if lo > hi {
                bail!("range [{lo}, {hi}]: LO above HI");
            }
            Dist::Uniform { lo, hi }
        }
        ("uniform", ..) => bail!("a uniform entry needs exactly one of relative_pct = P or range = [LO, HI]"),
        ("choice", None, None, Some(v)) if !v.is_empty() => {
            for x in v {
                finite(*x, "a value")?;
            }
            Dist::Choice { values: v.clone() }
        }
        ("choice", ..) => bail!("a choice entry needs values = [...] (at least one) and nothing else"),
        ("seed", None, None, None) if matches!(target, Target::Plant { integer: true, .. }) => Dist::Seed,
        ("seed", ..) => bail!("a seed entry names an Integer plant parameter and has no range or values"),
        (d, ..) => bail!("distribution `{d}` is not uniform, choice or seed"),
    };
    if let (Target::DelaySamples, Dist::Uniform { .. }) = (&target, &dist) {
        bail!("delay_samples is a whole number of samples: use distribution = \"choice\"");
    }
    let check = |v: f64| -> Result<()> {
        match &target {
            Target::PayloadG if v < 0.0 => bail!("a payload below 0 g ({v})"),
            Target::DelaySamples if !((0.0..=1000.0).contains(&v) && v.fract() == 0.0) => {
                bail!("delay_samples {v} is not a whole number in 0..=1000")
            }
            _ => Ok(()),
        }
    };
    match &dist {
        Dist::Uniform { lo, hi } => {
            check(*lo)?;
            check(*hi)?;
        }
        Dist::Choice { values } => values.iter().try_for_each(|v| check(*v))?,
        Dist::Seed => {}
    }
    Ok(Entry { name: e.name.clone(), target, dist, unit: e.unit.clone() })
}

/// The centre of a relative entry: the controller's internal-model value of that name, else the
/// base scenario's plant value.
fn centre(name: &str, target: &Target, base: &Prepared) -> Result<f64> {
    match target {
        Target::Plant { .. } => {
            let ctrl_has = base.fmu("controller").is_some_and(|c| {
                c.variable(name).is_ok_and(|v| v.causality == Causality::Parameter && v.ty == VarType::Real)
            });
            param_f64(base, if ctrl_has { "controller" } else { "plant" }, name)
        }
        Target::PayloadG => Ok(param_f64(base, "plant", "m_load")? * 1e3),
        Target::DelaySamples => Ok(f64::from(base.delay_samples)),
    }
}

fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3))
}

/// U in [0, 1) of entry `name` in stage `index` of `split`, from (seed, split, index, name) alone.
pub fn unit_draw(seed: u64, split: Split, index: u64, name: &str) -> f64 {
    let key = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03)
        ^ fnv1a(name)
        ^ split.salt().wrapping_mul(0xA24B_AED4_963E_E407);
    piezo_models::rng::Rng::new(key).uniform()
}

/// One stage: where it was drawn and what was drawn (in the set's entry order).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stage {
    /// "nominal", "train" or "test".
    pub split: String,
    pub index: u64,
    pub seed: u64,
    pub values: Vec<(String, f64)>,
}

impl Stage {
    /// The base scenario itself.
    pub fn nominal() -> Stage {
        Stage { split: "nominal".into(), index: 0, seed: 0, values: Vec::new() }
    }

    /// A short label: `nominal`, `train 3`, `test 17`.
    pub fn label(&self) -> String {
        if self.split == "nominal" {
            "nominal".into()
        } else {
            format!("{} {}", self.split, self.index)
        }
    }

    /// The drawn value of an entry (None on the nominal stage).
    pub fn value(&self, name: &str) -> Option<f64> {
        self.values.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
    }
}

impl UncertaintySet {
    /// Stage `index` of `split`.
    pub fn draw(&self, split: Split, index: u64) -> Stage {
        let values = self
            .entries
            .iter()
            .map(|e| {
                let u = unit_draw(self.seed, split, index, &e.name);
                let v = match &e.dist {
                    Dist::Uniform { lo, hi } => lo + (hi - lo) * u,
                    Dist::Choice { values } => values[((u * values.len() as f64) as usize).min(values.len() - 1)],
                    Dist::Seed => 1.0 + (u * 2_147_483_646.0).floor(),
                };
                (e.name.clone(), v)
            })
            .collect();
        Stage { split: split.as_str().into(), index, seed: self.seed, values }
    }

    /// The stages 0..n of a split.
    pub fn stages(&self, split: Split, n: u64) -> Vec<Stage> {
        (0..n).map(|i| self.draw(split, i)).collect()
    }

    /// `p` on `stage`: every drawn value applied (the nominal stage is `p` itself).
    pub fn apply(&self, p: &Prepared, stage: &Stage) -> Result<Prepared> {
        let mut q = p.clone();
        for (e, (_, v)) in self.entries.iter().zip(&stage.values) {
            match &e.target {
                Target::Plant { name, integer: true } => {
                    q.set_parameter("plant", name, &toml::Value::Integer(v.round() as i64))?
                }
                Target::Plant { name, integer: false } => q.set_parameter("plant", name, &toml::Value::Float(*v))?,
                Target::PayloadG => q.set_parameter("plant", "m_load", &toml::Value::Float(v * 1e-3))?,
                Target::DelaySamples => q.set_delay_samples(*v as u32)?,
            }
        }
        Ok(q)
    }

    /// The set as a study records it: each entry's distribution and unit.
    pub fn describe(&self) -> serde_json::Value {
        serde_json::json!({
            "source": self.source,
            "seed": self.seed,
            "parameters": self.entries.iter().map(|e| serde_json::json!({
                "name": e.name, "unit": e.unit, "law": e.dist,
            })).collect::<Vec<_>>(),
        })
    }
}

/// Load and resolve a set against a base scenario.
pub fn load(path: &Path, base: &Prepared) -> Result<UncertaintySet> {
    UncertaintyFile::load(path)?.resolve(&path.display().to_string(), base)
}
