//! `harness tune --controller NAME [--scenario S.toml]... [--free NAME=LO:HI]...
//! [--budget N] [--objective rms|iae|max] [--chattering-weight W] [--robust N --spread NAME=PCT,...]
//! [--seed S] [--jobs N] --out TUNED.toml`: see [`crate::experiment::tune`] and the cost in
//! [`crate::experiment::metrics`].
use std::path::PathBuf;

use anyhow::Result;

use crate::experiment::metrics::{CostWeights, Objective, DEFAULT_CHATTERING_WEIGHT, DEFAULT_SATURATION_WEIGHT};
use crate::experiment::tune::{self, TuneOptions, DEFAULT_BUDGET, DEFAULT_SEED};

const AFTER: &str = "\
TRAINING (docs/tuning.md): by default a candidate runs the training scenarios (the paper's sines at 1, 50 and
100 Hz and the complex triangle) on the nominal stage (the paper suite's: 10 % model mismatch, 1.5 kHz flexure,
4 nm noise, 16-bit converters, one sample of delay) and on the 16 training stages of the uncertainty set
scenarios/uncertainty.toml (split `train`: model +-10 % around the controller's, hysteresis shape +-10 %,
payload 0-500 g, flexure damping 0.2-0.5, amplifier gain +-5 %, 1-2 samples of delay, 2-6 nm noise); the test
stages that `harness paper` judges on are another split and never tuned on. --robust N changes the number of
stages, --uncertainty FILE the set; --robust N --spread NAME=PCT,... draws N stages by relative spreads instead;
--nominal tunes on the nominal stage alone. Each default training run covers one period of its reference after
a short settling time (2.94 s of stage time per stage instead of the paper suite's 6.2 s; near the optimum the costs
agree within 0.0065); --full-windows runs the suite's windows.

COST per run s:
    term_s = ln(m_s / n_s) + W c_s + W_sat a_s
    m_s    = the objective over the metric window: rms = RMS error (eq. 41), iae = mean |e| (IAE / window
             length, eq. 43), max = max |e| (eq. 42)
    n_s    = the same measure of the reference's one-sample increment x_ref(t_k) - x_ref(t_k-1): the error of a
             controller one sample late; the log makes a relative improvement count alike in every scenario
    c_s    = max(0, TV(u)_s / TV_ref,s - 1): total variation of the applied u per second above the reference's
             own share, that of u_ff solving the controller's model a1 u + a2 h(u) = dx_ref - a0 x_ref
    a_s    = max(0, saturated share of samples - u_ff's share outside 0-10 V)
    W      = --chattering-weight (default 0.1), W_sat = --saturation-weight (default 10)
A stage's cost is the mean term over the scenarios; a candidate's cost is the --percentile (default 90, or max)
of its stage costs. A run FAILS when it diverges (stops early, a metric not finite, RMS above 10 % of the 36 µm
range) or degrades (more than 2 % of u's variance above the reference's band: an oscillation; or TV(u) above
100 x TV_ref). A candidate with a failed run on any stage is INFEASIBLE: it costs 100-200 (above every feasible
cost), graded by how many runs it survived and how badly it failed, and its evaluation stops there (racing; a
candidate whose percentile can no longer reach the previous generation's median stops too). --nominal: the mean
term over the scenarios, a failed run adding 100 + clamp(term, 0, 100).

CONTROLLERS (--controller; the rungs of the ablation ladder, docs/tuning.md) and their FREE PARAMETERS
(defaults; --free NAME=LO:HI[:log|lin] changes a bound or adds a controller parameter):
    PID        eq. 44: kp 1e-3:10 log, ki 1e-5:10 log, kd 1e-5:10 log   (per-sample form, Table 1 start)
    FF-PI      PID with pid_feedforward = true and kd = 0 (the inverse-model feedforward plus PI): kp, ki as PID's
    SMC        eq. 45 with sgn: smc_lambda 10:1e5 log, smc_eta 1e-4:10 log
    SMC-BL     SMC with a boundary layer: SMC's, plus smc_boundary 1e-3:10 log (µm)
    ISMC-2P    FOSMC with r = 0 (integer-order surface e + lambda int e) and the two-power law: FOSMC's but r
    FOSMC-LIN  FOSMC with reaching_law = Linear (u2 = k_lin sigma): lambda, r as FOSMC's, k_lin 1:1e6 log
    FOSMC      eqs. 19-22: lambda 0.1:1e5 log, r 0.01:0.99 lin, k1 1:1e5 log, k2 1:1e5 log, eps1 1.01:3 lin,
               eps2 0.01:0.99 lin, delta1 1e-3:10 log, delta2 1e-4:1 log
    AFOSMC     FOSMC's, plus gamma 1e2:1e8 log, delta_a 1e-3:1 log
A rung's fixed parameters are written into TUNED.toml's [controller] beside the tuned ones ([controller]
algorithm is the StageController's: PID, SMC, FOSMC or AFOSMC; [tune] controller names the rung). Everything
else stays at its FMU default or the scenario's value. A result within 1 % of a bound is flagged.

OPTIMISER: CMA-ES (cmaes crate) in normalised coordinates, starting from the scenario's values (Table 1), step
0.2, with IPOP restarts (population doubled, a random start) while the budget allows; one run per seed of
--seeds (default 1,2,3; --seed S for one), the lowest training cost kept, every seed's result recorded. The same
seeds give the same TUNED.toml for any --jobs. --budget is per seed. Writes TUNED.toml ([controller] + [tune]:
command, seeds, stages with every drawn value, costs, bounds, metrics per scenario), and beside it
<stem>.history.csv (every seed's evaluations) and <stem>.convergence.svg.";

#[derive(clap::Args, Debug)]
#[command(after_long_help = AFTER)]
pub struct Args {
    /// The controller to tune: PID, FF-PI, SMC, SMC-BL, ISMC-2P, FOSMC-LIN, FOSMC or AFOSMC (see
    /// CONTROLLERS below)
    #[arg(long, value_name = "NAME")]
    pub controller: String,
    /// Training scenario (repeatable; default: the paper's sines at 1, 50, 100 Hz and the triangle)
    #[arg(long, value_name = "S.toml")]
    pub scenario: Vec<PathBuf>,
    /// Run the default training scenarios over the paper suite's full windows (about twice the
    /// steps) instead of one period of each reference after a short settling time
    #[arg(long, conflicts_with = "scenario")]
    pub full_windows: bool,
    /// A free parameter NAME=LO:HI[:log|lin] (repeatable; changes a default bound or adds one)
    #[arg(long, value_name = "NAME=LO:HI")]
    pub free: Vec<String>,
    /// Most evaluations of the training set (the starting point included)
    #[arg(long, default_value_t = DEFAULT_BUDGET)]
    pub budget: usize,
    /// Per-scenario measure: rms, iae or max
    #[arg(long, value_enum, default_value_t = Objective::Rms)]
    pub objective: Objective,
    /// Weight W of the chattering penalty (see the cost below)
    #[arg(long, default_value_t = DEFAULT_CHATTERING_WEIGHT)]
    pub chattering_weight: f64,
    /// Weight W_sat of the saturation penalty
    #[arg(long, default_value_t = DEFAULT_SATURATION_WEIGHT)]
    pub saturation_weight: f64,
    /// Tune on the training scenarios alone, on the nominal stage (the single-stage tuning)
    #[arg(long, conflicts_with_all = ["robust", "spread", "uncertainty", "percentile"])]
    pub nominal: bool,
    /// The uncertainty set whose training stages score a candidate (default scenarios/uncertainty.toml)
    #[arg(long, value_name = "FILE", conflicts_with = "spread")]
    pub uncertainty: Option<PathBuf>,
    /// Number of robust stages besides the nominal one (default: the set's train_stages, 16)
    #[arg(long, value_name = "N")]
    pub robust: Option<usize>,
    /// Instead of an uncertainty set: relative spreads of plant parameters, e.g. a1=10%,a2=10%,f_n=20%
    #[arg(long, value_name = "NAME=PCT,...", requires = "robust")]
    pub spread: Option<String>,
    /// The percentile of the stage costs that scores a candidate (a number in (0, 100], or max)
    #[arg(long, value_name = "P|max")]
    pub percentile: Option<String>,
    /// Seed of the optimiser, one run (and of --spread's samples)
    #[arg(long, conflicts_with = "seeds")]
    pub seed: Option<u64>,
    /// Seeds of the optimiser, one run each, the best by training cost kept (default 1,2,3)
    #[arg(long, value_name = "S,S,...", value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// Worker threads (default: one per core); the result does not depend on it
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Where the FMUs are (packaged there first when missing; default <target>/fmu)
    #[arg(long)]
    pub fmu_dir: Option<PathBuf>,
    /// Output: TUNED.toml (the history CSV and the convergence SVG go beside it)
    #[arg(long, value_name = "TUNED.toml")]
    pub out: PathBuf,
}

impl Args {
    /// The options these arguments describe (checked: bad input is an error before anything runs).
    pub fn options(&self) -> Result<TuneOptions> {
        let mut o = TuneOptions::new(&self.controller, &self.out);
        o.scenarios = self.scenario.clone();
        if self.full_windows {
            o.windows = tune::TrainingWindows::Full;
        }
        o.free = self.free.iter().map(|f| tune::parse_free(f)).collect::<Result<_>>()?;
        o.budget = self.budget;
        o.weights = CostWeights {
            objective: self.objective,
            chattering: self.chattering_weight,
            saturation: self.saturation_weight,
        };
        o.training = match (&self.spread, &self.uncertainty, self.nominal) {
            (_, _, true) => tune::Training::Nominal,
            (Some(sp), _, _) => tune::Training::Spread(crate::experiment::robust::parse_spreads(sp)?),
            (None, Some(u), _) => tune::Training::Uncertainty(u.clone()),
            (None, None, _) => o.training.clone(),
        };
        o.stages = self.robust;
        o.spread_text = self.spread.clone();
        if let Some(p) = &self.percentile {
            o.percentile = parse_percentile(p)?;
        }
        o.seeds = match (self.seed, self.seeds.is_empty(), self.nominal) {
            (Some(s), _, _) => vec![s],
            (None, false, _) => self.seeds.clone(),
            (None, true, true) => vec![DEFAULT_SEED],
            (None, true, false) => tune::DEFAULT_SEEDS.to_vec(),
        };
        o.jobs = crate::paper::cap_jobs(self.jobs)?;
        if let Some(d) = &self.fmu_dir {
            o.fmu_dir = d.clone();
            o.fmu_dir_given = true;
        }
        o.progress = true;
        o.check()?;
        for (w, n) in [(o.weights.chattering, "--chattering-weight"), (o.weights.saturation, "--saturation-weight")] {
            anyhow::ensure!(w.is_finite() && w >= 0.0, "{n} must be a finite number >= 0, got {w}");
        }
        Ok(o)
    }
}

/// `--percentile P` (0 < P <= 100) or `max` (= 100).
pub fn parse_percentile(p: &str) -> Result<f64> {
    if p.eq_ignore_ascii_case("max") {
        return Ok(100.0);
    }
    let v: f64 =
        p.trim().parse().map_err(|_| anyhow::anyhow!("--percentile `{p}`: expected a number in (0, 100] or max"))?;
    anyhow::ensure!(v > 0.0 && v <= 100.0, "--percentile must lie in (0, 100] (or max), got {p}");
    Ok(v)
}

pub fn run(args: Args) -> Result<()> {
    let o = args.options()?;
    let inputs = o.inputs()?;
    let inputs: Vec<&std::path::Path> = inputs.iter().map(PathBuf::as_path).collect();
    let (h, f) = tune::beside(&o.out);
    for out in [&o.out, &h, &f] {
        crate::util::refuse_input_as_output(out, &inputs)?;
    }
    crate::paper::ensure_fmus(&o.fmu_dir)?;
    // One lock for the three outputs: they are written together.
    let _lock = crate::util::OutputLock::acquire(&o.out)?;
    let _signals = crate::runtime::safety::SignalGuard::install();
    let t0 = std::time::Instant::now();
    let r = tune::tune(&o)?;
    let written = tune::write_outputs(&r, &o)?;
    let best = r.best_record();
    let kept = r.chosen_run();
    outln!(
        "{}: cost {:.4} -> {:.4} in {} evaluations over {} seed(s), {:.1} s; kept seed {} ({} generations, first population {}): {}",
        o.controller,
        r.initial().evaluation.cost,
        best.evaluation.cost,
        r.evaluations(),
        r.runs.len(),
        t0.elapsed().as_secs_f64(),
        kept.seed,
        kept.generations,
        kept.population,
        kept.stopped
    );
    for run in &r.runs {
        outln!(
            "  seed {}: cost {:.4} after {} evaluations",
            run.seed,
            run.records[run.best].evaluation.cost,
            run.records.len()
        );
    }
    if let Some(why) = &best.evaluation.infeasible {
        outln!("  warning: no candidate held on every training stage; the best fails at {why}");
    }
    for (f, v) in r.problem.free.iter().zip(&best.values) {
        if !f.at_bound(*v).is_empty() {
            outln!("  note: {} = {v} ends on its {} bound", f.name, f.at_bound(*v));
        }
    }
    for (f, v) in r.problem.free.iter().zip(&best.values) {
        outln!("  {} = {v}", f.name);
    }
    for oc in &best.evaluation.outcomes {
        let m = oc.summary.as_ref().map(|s| s.metrics.rms_um).unwrap_or(f64::NAN);
        outln!(
            "  {:12} RMS {m:.4} µm, term {:.4}{}",
            oc.label,
            oc.term.value,
            oc.term.failed.as_ref().map(|w| format!(" (failed: {w})")).unwrap_or_default()
        );
    }
    for w in &written {
        outln!("wrote {}", w.display());
    }
    if let Some(sig) = r.interrupted {
        return Err(crate::cli::Stopped {
            code: 128 + sig,
            message: format!(
                "tune: interrupted ({}): {} holds the best of {} evaluations, marked as interrupted in [tune] stopped{}",
                crate::endpoint::signal_name(sig),
                written[0].display(),
                r.evaluations(),
                if written[0] != o.out {
                    format!("; {} holds an earlier result, left as it was", o.out.display())
                } else {
                    String::new()
                }
            ),
        }
        .into());
    }
    Ok(())
}
