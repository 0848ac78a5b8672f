//! `harness bench`: the closed loop (FOSMC controller + plant, 1 Hz paper sine, h = 1e-4 s) through
//! the FMI C ABI and the same loop calling the Rust models directly, in one run, plus the wall
//! time of the paper suite.
//!
//! Both loops do the same work per step: evaluate the reference ([`SineSamples`]), one controller
//! update, one plant step. The FMU loop is six FMI calls per step (set x_ref/dx_ref/x_meas, doStep, get u on the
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
    let mut reference = SineSamples::new(&Trajectory::paper_sine(1.0), ts)?;
    let mut xb = [0.0];
    p.get_real(&p_out, &mut xb)?;
    let mut ub = [0.0];
    let start = Instant::now();
    for k in 0..steps {
        let t = k as f64 * ts;
        let (r, dr) = reference.next();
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
