//! `harness bench`: the closed loop (FOSMC controller + plant, 1 Hz paper sine, h = 1e-4 s) through
//! the co-simulation core and the FMI C ABI of the packaged FMUs, and the same loop calling the Rust
//! models directly, in one run; the same core loop recording every sample to a CSV file; the
//! tuner's evaluations of the default training set per second, on one thread and on all (the
//! speed-up), measured in the same run; plus the wall time of the paper suite.
//!
//! Both loops do the same work per step: evaluate the reference ([`SineSamples`]), one controller
//! update, one plant step. Through the core that is six FMI calls per step (set x_ref/dx_ref/x_meas,
//! doStep, get u on the controller; set u, doStep, get x on the plant) and the core's exchange. Both
//! use the FMUs' defaults (the nominal ideal stage and the default FOSMC), so they compute the same
//! numbers, which is checked.
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use piezo_models::control::{Controller, ControllerConfig, ControllerInputs};
use piezo_models::plant::{Plant, PlantConfig};
use piezo_models::trajectory::Trajectory;
use serde::Serialize;

use crate::cosim::{Component, Experiment, NativeModel, NativePort, RunSpec, System};
use crate::fmu::Fmu;
use crate::record::{Columns, RecordSpec, Recorder, Recording};

/// One loop's measurement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopTiming {
    pub steps: u64,
    /// Best of the repetitions (the machine is noisy; the minimum time is the least disturbed).
    pub best_s: f64,
    pub steps_per_s: f64,
    /// x at the end of the run (µm): both loops must agree.
    pub final_x: f64,
}

/// The paper sine's (x_d, dx_d) at t = k ts, k = 0, 1, ...: the same values as [`Trajectory::eval`]
/// to about 1e-14 of the amplitude, without libm's sin_cos in most steps (it cost as much as a third
/// of a model). Each sample rotates the previous (sin, cos) by the fixed angle w ts; every
/// [`Self::RESYNC`] samples it restarts from the exact `eval`, so the rotation's rounding (about one ulp
/// per step) never accumulates beyond RESYNC ulps. Both loops use it, so they still agree bit for bit.
struct SineSamples {
    amplitude: f64,
    w: f64,
    phase: f64,
    offset: f64,
    ts: f64,
    k: u64,
    /// sin and cos of the phase at sample k
    s: f64,
    c: f64,
    /// sin and cos of w ts
    sd: f64,
    cd: f64,
}

impl SineSamples {
    const RESYNC: u64 = 16;

    fn new(traj: &Trajectory, ts: f64) -> Result<Self> {
        let &Trajectory::Sine { amplitude, frequency_hz, phase, offset } = traj else {
            anyhow::bail!("the bench reference must be a sine");
        };
        let w = 2.0 * std::f64::consts::PI * frequency_hz;
        let (sd, cd) = (w * ts).sin_cos();
        Ok(Self { amplitude, w, phase, offset, ts, k: 0, s: 0.0, c: 0.0, sd, cd })
    }

    /// (x_d, dx_d) at the next sample.
    #[inline]
    fn next(&mut self) -> (f64, f64) {
        if self.k.is_multiple_of(Self::RESYNC) {
            // exactly Trajectory::eval's arithmetic
            (self.s, self.c) = (self.w * (self.k as f64 * self.ts) + self.phase).sin_cos();
        } else {
            (self.s, self.c) = (self.s * self.cd + self.c * self.sd, self.c * self.cd - self.s * self.sd);
        }
        self.k += 1;
        (self.amplitude * self.s + self.offset, self.amplitude * self.w * self.c)
    }
}

/// The bench's reference as a component of the core (the same samples as the direct loop's).
struct SineComponent(SineSamples, (f64, f64));

impl NativeModel for SineComponent {
    fn describe(&self) -> String {
        "bench sine (rotation)".into()
    }
    fn ports(&self) -> Vec<NativePort> {
        vec![NativePort::output("x_ref"), NativePort::output("dx_ref")]
    }
    fn initialize(&mut self, _t0: f64) -> std::result::Result<(), String> {
        self.1 = self.0.next();
        Ok(())
    }
    fn set_inputs(&mut self, _values: &[f64]) {}
    #[inline]
    fn do_step(&mut self, _t: f64, _h: f64) -> std::result::Result<(), String> {
        self.1 = self.0.next();
        Ok(())
    }
    #[inline]
    fn outputs(&self, out: &mut [f64]) {
        out[0] = self.1 .0;
        out[1] = self.1 .1;
    }
}

/// The bench's closed loop as a system of the core: controller and plant FMUs, the sine.
fn system(plant: &Fmu, ctrl: &Fmu, ts: f64) -> Result<System> {
    Ok(System {
        components: vec![
            Component::fmu("controller", ctrl.clone(), Vec::new()),
            Component::fmu("plant", plant.clone(), Vec::new()),
            Component::native(
                "reference",
                Box::new(SineComponent(SineSamples::new(&Trajectory::paper_sine(1.0), ts)?, (0.0, 0.0))),
            ),
        ],
        connections: crate::cosim::loop_connections("reference"),
    })
}

/// The columns the paper suite records (x_ref, x_meas, u, e, sigma).
fn paper_columns() -> Columns {
    Columns::List(
        [
            ("x_ref", "reference", "x_ref"),
            ("x_meas", "plant", "x"),
            ("u", "plant", "u"),
            ("e", "controller", "e"),
            ("sigma", "controller", "sigma"),
        ]
        .iter()
        .map(|(n, c, v)| (n.to_string(), (c.to_string(), v.to_string())))
        .collect(),
    )
}

/// One run of the closed loop through the core: (seconds in the stepping loop, final x). With
/// `record`, every row streams to that CSV file (the paper suite's columns).
pub fn fmu_loop(plant: &Fmu, ctrl: &Fmu, steps: u64, ts: f64, record: Option<&Path>) -> Result<(f64, f64)> {
    let rs = match record {
        Some(p) => RecordSpec::to_csv(paper_columns(), p),
        None => RecordSpec::none(),
    };
    let exp = Experiment::new(0.0, steps as f64 * ts, ts);
    let report = crate::cosim::run(system(plant, ctrl, ts)?, &RunSpec::new(exp, rs))?;
    anyhow::ensure!(report.end.is_completed(), "bench loop: {}", report.end.describe());
    anyhow::ensure!(report.steps == steps, "bench loop: {} of {steps} steps", report.steps);
    Ok((report.loop_s, report.final_value("plant", "x").unwrap_or(f64::NAN)))
}

/// The rows of a bench run (the paper's columns), kept in memory.
fn recorded_rows(plant: &Fmu, ctrl: &Fmu, steps: u64, ts: f64) -> Result<Recording> {
    let exp = Experiment::new(0.0, steps as f64 * ts, ts);
    let report =
        crate::cosim::run(system(plant, ctrl, ts)?, &RunSpec::new(exp, RecordSpec::in_memory(paper_columns())))?;
    anyhow::ensure!(report.end.is_completed(), "bench loop: {}", report.end.describe());
    report.record.recording.context("bench loop: no rows kept")
}

/// The recorder's CSV path alone: `rows` pushed as fast as it takes them into a new file `csv`,
/// timed until the file is complete and in place; (seconds, NaN). The file is removed afterwards
/// (untimed), so no run pays for freeing an earlier one.
fn writer_only(rows: &Recording, csv: &Path) -> Result<(f64, f64)> {
    let _ = std::fs::remove_file(csv);
    let t0 = Instant::now();
    let spec = RecordSpec::to_csv(Columns::Outputs, csv);
    let mut r = Recorder::start(rows.columns().to_vec(), &spec, rows.len() as u64)?;
    for k in 0..rows.len() {
        r.push(rows.row(k))?;
    }
    r.finish()?;
    let dt = t0.elapsed().as_secs_f64();
    std::fs::remove_file(csv).with_context(|| format!("removing {}", csv.display()))?;
    Ok((dt, f64::NAN))
}

/// [`fmu_loop`] timed as a whole (setup, the writer's last chunks, teardown included).
/// A recording goes to a new file: the earlier one is removed first, untimed (freeing its
/// blocks is the file system's cost of replacing a file, several ms here, not the recorder's).
fn whole_run(plant: &Fmu, ctrl: &Fmu, steps: u64, ts: f64, record: Option<&Path>) -> Result<(f64, f64)> {
    if let Some(p) = record {
        let _ = std::fs::remove_file(p);
    }
    let t0 = Instant::now();
    let (_, x) = fmu_loop(plant, ctrl, steps, ts, record)?;
    Ok((t0.elapsed().as_secs_f64(), x))
}

/// The floor of [`fmu_loop`]: the same six FMI calls per step on the same FMUs, straight through
/// [`crate::fmu::Instance`] with no core (no plan, no exchange, no watch, no dispatch); (seconds in
/// the stepping loop, final x). What any master that loads our FMUs pays for the FMI calls alone, so
/// `fmu_loop` over this is the core's own share.
pub fn floor_loop(plant: &Fmu, ctrl: &Fmu, steps: u64, ts: f64) -> Result<(f64, f64)> {
    let vr = |f: &Fmu, n: &str| f.variable(n).map(|v| v.vr);
    let c_in = [vr(ctrl, "x_ref")?, vr(ctrl, "dx_ref")?, vr(ctrl, "x_meas")?];
    let (c_u, p_u, p_x) = ([vr(ctrl, "u")?], [vr(plant, "u")?], [vr(plant, "x")?]);
    let (mut c, mut p) = (ctrl.instantiate("controller")?, plant.instantiate("plant")?);
    for i in [&mut c, &mut p] {
        i.setup_experiment(None, 0.0, Some(steps as f64 * ts))?;
        i.enter_initialization_mode()?;
        i.exit_initialization_mode()?;
    }
    let mut reference = SineSamples::new(&Trajectory::paper_sine(1.0), ts)?;
    let (mut u, mut x) = ([0.0], [0.0]);
    p.get_real(&p_x, &mut x)?;
    let start = Instant::now();
    for k in 0..steps {
        let t = k as i64 as f64 * ts;
        let (x_ref, dx_ref) = reference.next();
        c.set_real(&c_in, &[x_ref, dx_ref, x[0]])?;
        c.do_step(t, ts)?;
        c.get_real(&c_u, &mut u)?;
        p.set_real(&p_u, &u)?;
        p.do_step(t, ts)?;
        p.get_real(&p_x, &mut x)?;
    }
    let dt = start.elapsed().as_secs_f64();
    Ok((std::hint::black_box(dt), x[0]))
}

/// One run of the direct loop (piezo_models, no FMI): (seconds, final x).
pub fn direct_loop(steps: u64, ts: f64) -> Result<(f64, f64)> {
    let mut c = Controller::new(ControllerConfig::default(), ts).map_err(anyhow::Error::msg)?;
    let mut p = Plant::new(PlantConfig::default()).map_err(anyhow::Error::msg)?;
    let mut reference = SineSamples::new(&Trajectory::paper_sine(1.0), ts)?;
    let mut x = p.outputs().x;
    let start = Instant::now();
    for _ in 0..steps {
        let (x_ref, dx_ref) = reference.next();
        let o = c.step(&ControllerInputs { x_ref, dx_ref, x_meas: x });
        x = p.step(o.u, 0.0, ts).x;
    }
    let dt = start.elapsed().as_secs_f64();
    Ok((std::hint::black_box(dt), x))
}

fn best(mut f: impl FnMut() -> Result<(f64, f64)>, reps: u32, steps: u64) -> Result<LoopTiming> {
    let mut best_s = f64::INFINITY;
    let mut final_x = f64::NAN;
    for _ in 0..reps.max(1) {
        let (dt, x) = f()?;
        best_s = best_s.min(dt);
        final_x = x;
    }
    Ok(LoopTiming { steps, best_s, steps_per_s: steps as f64 / best_s, final_x })
}

/// What `harness bench --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// The closed loop through the co-simulation core and the FMUs' C ABI, recording nothing.
    pub fmu_steps_per_s: f64,
    pub direct_steps_per_s: f64,
    /// direct / FMU: how many times faster the direct loop is, from the best of each (target: at most 1.3).
    pub ratio: f64,
    /// The median over the pairs (an FMU loop and a direct loop back to back) of their time ratio:
    /// what a typical stretch of the host gives, where `ratio` is its quietest.
    pub ratio_median_pair: f64,
    /// The floor of the FMU loop: the same six FMI calls per step on the same FMUs with no core
    /// ([`floor_loop`]), timed in the same repetitions.
    pub floor_steps_per_s: f64,
    /// direct / floor: what the FMI calls into our FMUs cost by themselves (the part of `ratio` no
    /// master can remove).
    pub floor_ratio: f64,
    /// The FMU loop's time over the floor's: the core's own share of `ratio`.
    pub core_over_floor: f64,
    /// The same core loop streaming every row (the paper's 5 columns) to a CSV file.
    pub record_steps_per_s: f64,
    /// Time per step of the loop recording every row over the same loop recording nothing (the
    /// writer formats on the other core; target: at most 1.10).
    pub record_overhead: f64,
    /// The same for the whole run: from the start until the file is complete and renamed into
    /// place (the writer's last chunks included).
    pub record_whole_run_overhead: f64,
    /// The trace writer alone: the rows of a recorded bench run pushed into the recorder as fast
    /// as it takes them, until the file is in place. A recorded run longer than the chunk pool
    /// (16 k rows) cannot go faster than this.
    pub record_writer_rows_per_s: f64,
    /// The same core loop with both FMUs isolated (`--isolate`: one child process serving both,
    /// one shared-memory round trip per FMU per step).
    pub isolated_steps_per_s: f64,
    /// `isolated_steps_per_s` over `fmu_steps_per_s` (target >= 0.25).
    pub isolated_ratio: f64,
    /// `harness tune`: evaluations of the default training set (FOSMC candidates) per second on all
    /// worker threads.
    pub tune_evals_per_s: f64,
    /// The same on all threads over one thread (target >= 1.8 on 2 cores).
    pub tune_speedup: f64,
    pub tune_threads: usize,
    /// A robust tune (FOSMC, nominal + 16 training stages, four references, one seed, the default
    /// training windows) of `robust_tune_budget` evaluations: evaluations per second on all
    /// threads, the runs one evaluation took on average (68 without racing) and its wall time.
    /// Early generations are cheaper than late ones (their infeasible candidates stop at their first
    /// failed run), so only `--robust-budget 2000` measures the 2000-evaluation target itself.
    pub robust_tune_evals_per_s: f64,
    pub robust_tune_runs_per_eval: f64,
    pub robust_tune_budget: usize,
    pub robust_tune_s: f64,
    pub steps: u64,
    pub step_s: f64,
    pub repetitions: u32,
    pub fmu_ns_per_step: f64,
    pub direct_ns_per_step: f64,
    /// Both loops end at the same x, bit for bit.
    pub same_result: bool,
    /// Wall time of the whole `harness paper` suite (runs and files), if measured.
    pub paper_suite_s: Option<f64>,
    /// Of which running the experiments.
    pub paper_runs_s: Option<f64>,
    pub paper_threads: Option<usize>,
}

fn keep_best(best: &mut Option<LoopTiming>, t: LoopTiming) {
    if best.is_none_or(|b| t.best_s < b.best_s) {
        *best = Some(t);
    }
}

/// Measure the loops (interleaved repetitions) and optionally the paper suite.
pub fn bench(fmu_dir: &Path, steps: u64, reps: u32, paper: bool, robust_budget: usize) -> Result<BenchReport> {
    bench_with(fmu_dir, steps, reps, paper, robust_budget, crate::fmu::host::harness_exe())
}

/// Pairs of the FMU and the direct loop timed per repetition (the `ratio`'s samples).
pub const PAIRS: u32 = 3;

/// [`bench`] with the `harness` executable that hosts the isolated FMUs (a test binary is not one).
pub fn bench_with(
    fmu_dir: &Path,
    steps: u64,
    reps: u32,
    paper: bool,
    robust_budget: usize,
    host_exe: std::path::PathBuf,
) -> Result<BenchReport> {
    let ts = 1e-4;
    crate::paper::ensure_fmus(fmu_dir)?;
    let fmus =
        crate::experiment::LoadedFmus::load(&fmu_dir.join("PiezoStage.fmu"), &fmu_dir.join("StageController.fmu"))?;
    let tmp = tempfile::tempdir().context("temporary directory for the bench")?;
    let csv = tmp.path().join("trace.csv");
    let iso_opts = crate::fmu::LoadOptions {
        isolate: Some(crate::fmu::Isolation { call_timeout: crate::fmu::ISOLATED_CALL_TIMEOUT, exe: host_exe }),
        ..Default::default()
    };
    let load_iso =
        |n: &str| crate::fmu::Fmu::load(fmu_dir.join(n), &iso_opts).with_context(|| format!("loading {n} isolated"));
    let (iso_plant, iso_ctrl) = (load_iso("PiezoStage.fmu")?, load_iso("StageController.fmu")?);
    // Warm up (page faults, caches), then alternate so drifts of the machine hit all alike.
    fmu_loop(&fmus.plant, &fmus.controller, steps.min(10_000), ts, None)?;
    fmu_loop(&fmus.plant, &fmus.controller, steps.min(10_000), ts, Some(&csv))?;
    direct_loop(steps.min(10_000), ts)?;
    floor_loop(&fmus.plant, &fmus.controller, steps.min(10_000), ts)?;
    let iso_steps = steps.min(100_000);
    fmu_loop(&iso_plant, &iso_ctrl, iso_steps.min(10_000), ts, None)?;
    let (mut f, mut d, mut r, mut i, mut fl) = (None::<LoopTiming>, None, None, None, None);
    let (mut w, mut wr, mut wr_only) = (None::<LoopTiming>, None::<LoopTiming>, None::<LoopTiming>);
    let rows = recorded_rows(&fmus.plant, &fmus.controller, steps, ts)?;
    let mut pair_ratios = Vec::new();
    for _ in 0..reps.max(1) {
        stop_if_interrupted()?;
        // The ratio's two loops, back to back PAIRS times a repetition: the best of each comes from
        // the same quiet stretches of a shared host, where one stretch per repetition often misses.
        for _ in 0..PAIRS {
            let fp = best(|| fmu_loop(&fmus.plant, &fmus.controller, steps, ts, None), 1, steps)?;
            let dp = best(|| direct_loop(steps, ts), 1, steps)?;
            pair_ratios.push(fp.best_s / dp.best_s);
            keep_best(&mut f, fp);
            keep_best(&mut d, dp);
            keep_best(&mut fl, best(|| floor_loop(&fmus.plant, &fmus.controller, steps, ts), 1, steps)?);
        }
        keep_best(&mut r, best(|| fmu_loop(&fmus.plant, &fmus.controller, steps, ts, Some(&csv)), 1, steps)?);
        keep_best(&mut w, best(|| whole_run(&fmus.plant, &fmus.controller, steps, ts, None), 1, steps)?);
        keep_best(&mut wr, best(|| whole_run(&fmus.plant, &fmus.controller, steps, ts, Some(&csv)), 1, steps)?);
        keep_best(&mut i, best(|| fmu_loop(&iso_plant, &iso_ctrl, iso_steps, ts, None), 1, iso_steps)?);
        keep_best(&mut wr_only, best(|| writer_only(&rows, &tmp.path().join("writer.csv")), 1, rows.len() as u64)?);
    }
    let (f, d, r) = (f.context("no FMU timing")?, d.context("no direct timing")?, r.context("no record timing")?);
    let i = i.context("no isolated timing")?;
    let fl = fl.context("no floor timing")?;
    // The verdict on equality from a short run (the timed runs record nothing).
    let (_, xf) = fmu_loop(&fmus.plant, &fmus.controller, steps.min(5000), ts, None)?;
    let (_, xd) = direct_loop(steps.min(5000), ts)?;
    let (tune_evals_per_s, tune_speedup, tune_threads) = tune_rate(fmu_dir, reps)?;
    let (robust_tune_evals_per_s, robust_tune_runs_per_eval, robust_tune_s) = robust_tune_rate(fmu_dir, robust_budget)?;
    let (mut paper_suite_s, mut paper_runs_s, mut paper_threads) = (None, None, None);
    if paper {
        let out = tmp.path().join("paper");
        let mut o = crate::paper::PaperOptions::new(&out);
        o.fmu_dir = fmu_dir.to_path_buf();
        o.progress = false;
        let t0 = Instant::now();
        let r = crate::paper::run_paper(&o)?;
        paper_suite_s = Some(t0.elapsed().as_secs_f64());
        paper_runs_s = Some(r.wall_s);
        paper_threads = Some(r.threads);
    }
    Ok(BenchReport {
        fmu_steps_per_s: f.steps_per_s,
        direct_steps_per_s: d.steps_per_s,
        ratio: d.steps_per_s / f.steps_per_s,
        ratio_median_pair: crate::experiment::metrics::quantile(&pair_ratios, 0.5),
        floor_steps_per_s: fl.steps_per_s,
        floor_ratio: d.steps_per_s / fl.steps_per_s,
        core_over_floor: f.best_s / fl.best_s,
        record_steps_per_s: r.steps_per_s,
        record_overhead: r.best_s / f.best_s,
        record_whole_run_overhead: wr.context("no whole-run timing")?.best_s / w.context("no whole-run timing")?.best_s,
        record_writer_rows_per_s: wr_only.context("no writer timing")?.steps_per_s,
        isolated_steps_per_s: i.steps_per_s,
        isolated_ratio: i.steps_per_s / f.steps_per_s,
        tune_evals_per_s,
        robust_tune_evals_per_s,
        robust_tune_runs_per_eval,
        robust_tune_budget: robust_budget,
        robust_tune_s,
        tune_speedup,
        tune_threads,
        steps,
        step_s: ts,
        repetitions: reps.max(1),
        fmu_ns_per_step: 1e9 * f.best_s / steps as f64,
        direct_ns_per_step: 1e9 * d.best_s / steps as f64,
        same_result: xf.to_bits() == xd.to_bits()
            && f.final_x.to_bits() == d.final_x.to_bits()
            && fl.final_x.to_bits() == d.final_x.to_bits()
            && (steps != iso_steps || i.final_x.to_bits() == f.final_x.to_bits()),
        paper_suite_s,
        paper_runs_s,
        paper_threads,
    })
}

/// Ctrl-C between repetitions ends the bench with nothing reported (a partial figure would mislead).
fn stop_if_interrupted() -> Result<()> {
    match crate::runtime::safety::SignalGuard::pending() {
        Some(sig) => Err(crate::util::Stopped {
            code: 128 + sig,
            message: format!(
                "bench: interrupted ({}) between repetitions: nothing measured is reported",
                crate::endpoint::signal_name(sig)
            ),
        }
        .into()),
        None => Ok(()),
    }
}

/// The tuner's evaluation rate: 16 fixed FOSMC candidates of the default training set evaluated on
/// one thread and on all threads (best of `reps` each, alternating); (evaluations/s on all threads,
/// speed-up, threads). The two must give the same costs, bit for bit.
pub fn tune_rate(fmu_dir: &Path, reps: u32) -> Result<(f64, f64, usize)> {
    use rayon::prelude::*;
    let o = crate::experiment::tune::TuneOptions {
        fmu_dir: fmu_dir.to_path_buf(),
        ..crate::experiment::tune::TuneOptions::nominal("FOSMC", Path::new("unused.toml"))
    };
    let problem = o.problem()?;
    let cands: Vec<Vec<f64>> = (0..16)
        .map(|k| {
            problem
                .free
                .iter()
                .enumerate()
                .map(|(j, f)| f.value(((k * 7 + j * 3) % 16) as f64 / 15.0 * 0.5 + 0.25))
                .collect()
        })
        .collect();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().context("one worker thread")?;
    let all = rayon::ThreadPoolBuilder::new().build().context("worker threads")?;
    let time = |pool: &rayon::ThreadPool| -> (f64, Vec<u64>) {
        let t0 = Instant::now();
        let c: Vec<u64> = pool.install(|| cands.par_iter().map(|x| problem.evaluate(x).cost.to_bits()).collect());
        (t0.elapsed().as_secs_f64(), c)
    };
    let (mut t1, mut tn) = (f64::INFINITY, f64::INFINITY);
    let mut costs = None;
    for _ in 0..reps.max(1) {
        let (a, ca) = time(&one);
        let (b, cb) = time(&all);
        anyhow::ensure!(ca == cb, "tune_rate: one thread and all threads gave different costs");
        costs.get_or_insert(ca);
        t1 = t1.min(a);
        tn = tn.min(b);
    }
    let n = cands.len() as f64;
    Ok((n / tn, t1 / tn, all.current_num_threads()))
}

/// A robust tune's rate: FOSMC on the nominal stage and the 16 training stages of the committed
/// uncertainty set at the four references, one seed, `budget` evaluations (the start and whole
/// generations), on all threads, racing as `harness tune` does; (evaluations/s, runs per
/// evaluation: 68 without racing, wall time in s, the training set's preparation included).
pub fn robust_tune_rate(fmu_dir: &Path, budget: usize) -> Result<(f64, f64, f64)> {
    let mut o = crate::experiment::tune::TuneOptions::new("FOSMC", Path::new("unused.toml"));
    o.fmu_dir = fmu_dir.to_path_buf();
    o.seeds = vec![crate::experiment::tune::DEFAULT_SEED];
    o.budget = budget;
    let t0 = Instant::now();
    let r = crate::experiment::tune::tune(&o)?;
    let dt = t0.elapsed().as_secs_f64();
    let recs = &r.chosen_run().records;
    let runs: usize = recs.iter().map(|x| x.evaluation.runs).sum();
    Ok((recs.len() as f64 / dt, runs as f64 / recs.len() as f64, dt))
}

/// Default evaluations of [`robust_tune_rate`] in `harness bench` (the start and six generations
/// of 10; `--robust-budget 2000` times the target's whole run).
pub const ROBUST_TUNE_BENCH_BUDGET: usize = 61;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_samples_match_the_trajectory() {
        let ts = 1e-4;
        // The bench's 1 Hz over 20 s, and 50 Hz over 1 s. (Far beyond, e.g. 50 Hz at 20 s where w t is
        // 6283 rad, eval's own rounding of the angle, 1 ulp = 9e-13, dominates the difference.)
        for (f, n) in [(1.0, 200_000u64), (50.0, 10_000)] {
            let traj = Trajectory::paper_sine(f);
            let mut r = SineSamples::new(&traj, ts).unwrap();
            let w = 2.0 * std::f64::consts::PI * f;
            let (mut ex, mut edx) = (0.0f64, 0.0f64);
            for k in 0..n {
                let (x, dx) = r.next();
                let (xe, dxe) = traj.eval(k as f64 * ts);
                if k.is_multiple_of(SineSamples::RESYNC) {
                    assert_eq!((x.to_bits(), dx.to_bits()), (xe.to_bits(), dxe.to_bits()), "k = {k}");
                }
                ex = ex.max((x - xe).abs() / 18.0);
                edx = edx.max((dx - dxe).abs() / (18.0 * w));
            }
            // relative to the amplitudes 18 µm and 18 w µm/s
            assert!(ex < 1e-13 && edx < 1e-13, "{f} Hz: {ex:e} {edx:e}");
        }
        assert!(SineSamples::new(&Trajectory::paper_triangle(), ts).is_err());
    }
}
