//! `harness bench`: the closed loop (FOSMC controller + plant, 1 Hz paper sine, h = 1e-4 s) through
//! the FMI C ABI and the same loop calling the Rust models directly, in one run, plus the wall
//! time of the paper suite.
//!
//! Both loops do the same work per step: evaluate the reference, one controller update, one plant
//! step. The FMU loop is six FMI calls per step (set x_ref/dx_ref/x_meas, doStep, get u on the
//! controller; set u, doStep, get x on the plant) on value references looked up before the loop,
//! with fixed-size buffers: no allocation or lookup inside. Both use the FMUs' defaults (the
//! nominal ideal stage and the default FOSMC), so they compute the same numbers, which is checked.
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use piezo_models::control::{Controller, ControllerConfig, ControllerInputs};
use piezo_models::plant::{Plant, PlantConfig};
use piezo_models::trajectory::Trajectory;
use serde::Serialize;

use crate::fmu::{Fmu, Instance};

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

fn vr(f: &Fmu, n: &str) -> Result<u32> {
    Ok(f.variable(n)?.vr)
}

fn init(f: &Fmu, name: &str, t1: f64) -> Result<Instance> {
    crate::scenario::init_instance(f, name, &[], 0.0, t1)
}

/// One run of the FMU loop: (seconds, final x).
pub fn fmu_loop(plant: &Fmu, ctrl: &Fmu, steps: u64, ts: f64) -> Result<(f64, f64)> {
    let t1 = steps as f64 * ts;
    let mut c = init(ctrl, "controller", t1)?;
    let mut p = init(plant, "plant", t1)?;
    let c_in = [vr(ctrl, "x_ref")?, vr(ctrl, "dx_ref")?, vr(ctrl, "x_meas")?];
    let c_out = [vr(ctrl, "u")?];
    let p_in = [vr(plant, "u")?];
    let p_out = [vr(plant, "x")?];
    let traj = Trajectory::paper_sine(1.0);
    let mut xb = [0.0];
    p.get_real(&p_out, &mut xb)?;
    let mut ub = [0.0];
    let start = Instant::now();
    for k in 0..steps {
        let t = k as f64 * ts;
        let (r, dr) = traj.eval(t);
        c.set_real(&c_in, &[r, dr, xb[0]])?;
        c.do_step(t, ts)?;
        c.get_real(&c_out, &mut ub)?;
        p.set_real(&p_in, &ub)?;
        p.do_step(t, ts)?;
        p.get_real(&p_out, &mut xb)?;
    }
    let dt = start.elapsed().as_secs_f64();
    c.terminate()?;
    p.terminate()?;
    Ok((dt, xb[0]))
}

/// One run of the direct loop (piezo_models, no FMI): (seconds, final x).
pub fn direct_loop(steps: u64, ts: f64) -> Result<(f64, f64)> {
    let mut c = Controller::new(ControllerConfig::default(), ts).map_err(anyhow::Error::msg)?;
    let mut p = Plant::new(PlantConfig::default()).map_err(anyhow::Error::msg)?;
    let traj = Trajectory::paper_sine(1.0);
    let mut x = p.outputs().x;
    let start = Instant::now();
    for k in 0..steps {
        let t = k as f64 * ts;
        let (x_ref, dx_ref) = traj.eval(t);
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
    pub fmu_steps_per_s: f64,
    pub direct_steps_per_s: f64,
    /// direct / FMU: how many times faster the direct loop is (target: at most 1.5).
    pub ratio: f64,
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

/// Measure both loops (interleaved repetitions) and optionally the paper suite.
pub fn bench(fmu_dir: &Path, steps: u64, reps: u32, paper: bool) -> Result<BenchReport> {
    let ts = 1e-4;
    crate::paper::ensure_fmus(fmu_dir)?;
    let fmus =
        crate::scenario::LoadedFmus::load(&fmu_dir.join("PiezoStage.fmu"), &fmu_dir.join("StageController.fmu"))?;
    // Warm up both (page faults, caches), then alternate so drifts of the machine hit both alike.
    fmu_loop(&fmus.plant, &fmus.controller, steps.min(10_000), ts)?;
    direct_loop(steps.min(10_000), ts)?;
    let (mut f, mut d) = (None::<LoopTiming>, None::<LoopTiming>);
    for _ in 0..reps.max(1) {
        let a = best(|| fmu_loop(&fmus.plant, &fmus.controller, steps, ts), 1, steps)?;
        let b = best(|| direct_loop(steps, ts), 1, steps)?;
        f = Some(match f {
            Some(p) if p.best_s <= a.best_s => p,
            _ => a,
        });
        d = Some(match d {
            Some(p) if p.best_s <= b.best_s => p,
            _ => b,
        });
    }
    let (f, d) = (f.context("no FMU timing")?, d.context("no direct timing")?);
    let (mut paper_suite_s, mut paper_runs_s, mut paper_threads) = (None, None, None);
    if paper {
        let tmp = tempfile::tempdir().context("temporary directory for the paper suite")?;
        let mut o = crate::paper::PaperOptions::new(tmp.path());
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
        steps,
        step_s: ts,
        repetitions: reps.max(1),
        fmu_ns_per_step: 1e9 * f.best_s / steps as f64,
        direct_ns_per_step: 1e9 * d.best_s / steps as f64,
        same_result: f.final_x.to_bits() == d.final_x.to_bits(),
        paper_suite_s,
        paper_runs_s,
        paper_threads,
    })
}
