//! Empirical stability margins (`margins.csv`): for each controller and gain set, on the nominal
//! stage and on the test set's worst stage, how far the plant's gain (a1 and a2 scaled together)
//! can fall and rise, and how many extra samples of delay the loop takes, before a run fails
//! (degraded or diverged, [`crate::experiment::metrics::classify`]) at any of the test set's
//! references.
use anyhow::Result;
use rayon::prelude::*;
use serde::Serialize;

use super::{Gains, Group, SuiteResults, TEST_REFERENCES, TUNED_CONTROLLERS};
use crate::experiment::metrics::{classify, param_f64, ReferenceScale, Verdict};
use crate::experiment::{prepare, run_prepared, LoadedFmus, Prepared, RunOptions};
use crate::hil::PlantArgs;

/// The gain factors searched: [1 / GAIN_SPAN, GAIN_SPAN].
pub const GAIN_SPAN: f64 = 8.0;
/// Bisection stops when the bracket's ratio is below 1 + GAIN_TOL.
pub const GAIN_TOL: f64 = 0.01;
/// Most extra samples of delay tried.
pub const MAX_EXTRA_DELAY: u32 = 16;

/// One row of margins.csv.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Margin {
    pub controller: &'static str,
    pub gains: Gains,
    /// `nominal`, or `test N` (the test set's worst stage for this controller and gain set).
    pub stage: String,
    /// The lowest and highest plant-gain factors at which every reference still holds (the last
    /// factor before the first failure; 1/GAIN_SPAN or GAIN_SPAN when none failed up to there;
    /// NaN when the stage fails as it is).
    pub gain_down: f64,
    pub gain_up: f64,
    /// Extra samples of delay the loop holds with (MAX_EXTRA_DELAY: no failure up to there;
    /// -1: the stage fails as it is).
    pub extra_delay_samples: i64,
}

/// A stage's runs, one per reference, with the reference's scale.
struct StageRuns {
    runs: Vec<(Prepared, ReferenceScale)>,
}

impl StageRuns {
    /// Every reference holds with the plant gain scaled by k and `extra` samples of delay added.
    fn holds(&self, k: f64, extra: u32) -> Result<bool> {
        for (p, scale) in &self.runs {
            let mut q = p.clone();
            for n in ["a1", "a2"] {
                let v = param_f64(&q, "plant", n)?;
                q.set_parameter("plant", n, &toml::Value::Float(v * k))?;
            }
            q.set_delay_samples(q.delay_samples + extra)?;
            let s = run_prepared(&q, &RunOptions::default())?.summary;
            if classify(&s, scale) != Verdict::Ok {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// The factor where the loop stops holding, from 1 towards `end` (bisection in log k).
    fn gain_margin(&self, end: f64) -> Result<f64> {
        if self.holds(end, 0)? {
            return Ok(end);
        }
        let (mut good, mut bad) = (1.0f64, end);
        while (bad / good).ln().abs() > GAIN_TOL.ln_1p() {
            let mid = (good * bad).sqrt();
            if self.holds(mid, 0)? {
                good = mid;
            } else {
                bad = mid;
            }
        }
        Ok(good)
    }

    /// The extra delay the loop holds with (bisection over whole samples).
    fn delay_margin(&self) -> Result<u32> {
        if self.holds(1.0, MAX_EXTRA_DELAY)? {
            return Ok(MAX_EXTRA_DELAY);
        }
        let (mut good, mut bad) = (0u32, MAX_EXTRA_DELAY);
        while bad - good > 1 {
            let mid = (good + bad) / 2;
            if self.holds(1.0, mid)? {
                good = mid;
            } else {
                bad = mid;
            }
        }
        Ok(good)
    }
}

/// The test sample with the worst result for a controller and gain set: the largest ratio of its
/// RMS to the reference's median at any reference (a failed run ranks first; ties: lowest index).
pub fn worst_stage(r: &SuiteResults, gains: Gains, c: &str) -> Option<u64> {
    let runs = r.all(gains, Group::Robust, c);
    let mut score: std::collections::BTreeMap<u64, f64> = std::collections::BTreeMap::new();
    for f in TEST_REFERENCES {
        let mine: Vec<_> = runs.iter().filter(|x| x.spec.frequency_hz == f).collect();
        let rms: Vec<f64> = mine.iter().map(|x| x.summary().metrics.rms_um).collect();
        let med = crate::experiment::metrics::quantile(&rms, 0.5);
        for x in mine {
            let s = x.summary();
            let v = if s.partial || !s.metrics.rms_um.is_finite() { f64::INFINITY } else { s.metrics.rms_um / med };
            let e = score.entry(x.spec.sample.unwrap_or(0)).or_insert(0.0);
            *e = e.max(v);
        }
    }
    score
        .into_iter()
        .fold(None, |best: Option<(u64, f64)>, (i, v)| match best {
            Some((_, b)) if b >= v => best,
            _ => Some((i, v)),
        })
        .map(|b| b.0)
}

/// The margins of every controller and gain set on the nominal stage and on its worst test stage.
pub fn margins(r: &SuiteResults, pool: &rayon::ThreadPool) -> Result<Vec<Margin>> {
    let Some(set) = &r.set else { return Ok(Vec::new()) };
    let o = &r.options;
    let fmus = LoadedFmus::load(&o.fmu_dir.join("PiezoStage.fmu"), &o.fmu_dir.join("StageController.fmu"))?;
    // (controller, gains, stage label, runs)
    let mut cases = Vec::new();
    for gains in [Gains::Table1, Gains::Tuned] {
        for c in TUNED_CONTROLLERS {
            let mut stages: Vec<Option<u64>> = vec![None];
            stages.extend(worst_stage(r, gains, c).map(Some));
            for st in stages {
                let mut runs = Vec::new();
                for f in TEST_REFERENCES {
                    let Some(x) = r.all(gains, Group::Robust, c).into_iter().find(|x| x.spec.frequency_hz == f) else {
                        continue;
                    };
                    let p = prepare(&x.spec.scenario, &PlantArgs::default(), Some(&fmus))?;
                    let scale = ReferenceScale::of(&p)?;
                    let p = match st {
                        Some(i) => set.apply(&p, &set.draw(crate::experiment::uncertainty::Split::Test, i))?,
                        None => p,
                    };
                    runs.push((p, scale));
                }
                let label = st.map_or("nominal".to_string(), |i| format!("test {i}"));
                cases.push((c, gains, label, StageRuns { runs }));
            }
        }
    }
    let rows: Vec<Result<Margin>> = pool.install(|| {
        cases
            .par_iter()
            .map(|(c, gains, label, runs)| {
                let as_is = runs.holds(1.0, 0)?;
                let (down, up, delay) = if as_is {
                    let (down, (up, delay)) = rayon::join(
                        || runs.gain_margin(1.0 / GAIN_SPAN),
                        || rayon::join(|| runs.gain_margin(GAIN_SPAN), || runs.delay_margin()),
                    );
                    (down?, up?, i64::from(delay?))
                } else {
                    (f64::NAN, f64::NAN, -1)
                };
                Ok(Margin {
                    controller: c,
                    gains: *gains,
                    stage: label.clone(),
                    gain_down: down,
                    gain_up: up,
                    extra_delay_samples: delay,
                })
            })
            .collect()
    });
    rows.into_iter().collect()
}

/// margins.csv.
pub fn csv(rows: &[Margin]) -> String {
    let mut s = String::from("controller,gains,stage,gain_down,gain_up,extra_delay_samples\n");
    for m in rows {
        s += &format!(
            "{},{},{},{:?},{:?},{}\n",
            m.controller,
            m.gains.as_str(),
            m.stage,
            m.gain_down,
            m.gain_up,
            m.extra_delay_samples
        );
    }
    s
}
