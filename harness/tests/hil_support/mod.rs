//! Shared helpers of the hil_*.rs tests.
#![allow(dead_code)]
use std::path::{Path, PathBuf};

use harness::closed_loop::{ControllerOutput, ControllerStep, LoopConfig};
use harness::endpoint::PlantSim;
use harness::hil::fmu_adapter::{ModelController, ModelPlant};
use harness::hil::rt::RtConfig;

/// The paper's 1 Hz reference, 18 sin(2 pi t - pi/2) + 18 µm.
pub fn sine(t: f64) -> (f64, f64) {
    piezo_models::trajectory::Trajectory::paper_sine(1.0).eval(t)
}

pub fn nominal_plant() -> ModelPlant {
    ModelPlant(piezo_models::plant::Plant::new(Default::default()).unwrap())
}

pub fn fosmc(ts: f64) -> ModelController {
    ModelController(piezo_models::control::Controller::new(Default::default(), ts).unwrap())
}

/// A loop config for tests: no real-time requests, no signal handlers (tests share a process).
pub fn loop_cfg(ts: f64, n: u64) -> LoopConfig {
    let mut c = LoopConfig::new(0.0, ts, n);
    c.rt = RtConfig::disabled();
    c.handle_signals = false;
    c
}

/// u_{k+1} = u_k + g (x_ref - x): an integral controller for static test plants.
pub struct Integral {
    pub u: f64,
    pub g: f64,
}

impl ControllerStep for Integral {
    fn step(&mut self, _t: f64, _ts: f64, x_ref: f64, _dx: f64, x: f64) -> Result<ControllerOutput, String> {
        let e = x_ref - x;
        self.u += self.g * e;
        Ok(ControllerOutput { u: self.u, e, ..Default::default() })
    }
}

/// Wraps a controller and fails (like an FMU returning fmi2Error) at sample `at`.
pub struct FailingController<C> {
    pub inner: C,
    pub at: u64,
    pub k: u64,
}

impl<C: ControllerStep> ControllerStep for FailingController<C> {
    fn step(&mut self, t: f64, ts: f64, r: f64, dr: f64, x: f64) -> Result<ControllerOutput, String> {
        let k = self.k;
        self.k += 1;
        if k == self.at {
            return Err("fmi2DoStep returned fmi2Error (test)".into());
        }
        self.inner.step(t, ts, r, dr, x)
    }
}

/// Wraps a plant and fails its step number `at`.
pub struct FailingPlant<P> {
    pub inner: P,
    pub at: u64,
    pub k: u64,
}

impl<P: PlantSim> PlantSim for FailingPlant<P> {
    fn x(&mut self) -> Result<f64, String> {
        self.inner.x()
    }
    fn step(&mut self, t: f64, h: f64, u: f64) -> Result<(), String> {
        let k = self.k;
        self.k += 1;
        if k == self.at {
            return Err("fmi2DoStep returned fmi2Error (test plant)".into());
        }
        self.inner.step(t, h, u)
    }
}

/// Build the stub libcomedi from tests/fixtures into `dir` (one copy per test: separate state).
pub fn build_stub(dir: &Path, extra: &[&str]) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/stub_comedi.c");
    let out = dir.join("libcomedi_stub.so");
    let st = std::process::Command::new(std::env::var("CC").unwrap_or_else(|_| "cc".into()))
        .args(["-shared", "-fPIC", "-O1", "-o"])
        .arg(&out)
        .arg(&src)
        .args(extra)
        .arg("-lm")
        .status()
        .expect("running cc to build the stub libcomedi");
    assert!(st.success(), "cc failed building {}", src.display());
    out
}

/// Read a CSV the loop wrote: (header, rows).
pub fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(str::to_string).collect();
    let rows = lines.map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect()).collect();
    (header, rows)
}
