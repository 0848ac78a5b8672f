//! Shared helpers of the hil_*.rs tests: the closed loop of a controller, a plant and the
//! reference through the co-simulation core, native test components, the stub libcomedi.
#![allow(dead_code)]
use std::path::{Path, PathBuf};

use harness::cosim::native::{ModelController, ModelPlant, Reference};
use harness::cosim::{
    ClosedLoopSpec, Component, Connection, Experiment, NativeModel, NativePort, Report, RunSpec, System,
};
use harness::hil::rt::RtConfig;
use harness::hil::SafetyConfig;
use harness::record::{Columns, RecordSpec};
use piezo_models::trajectory::Trajectory;

/// The paper's 1 Hz reference, 18 sin(2 pi t - pi/2) + 18 µm.
pub fn sine() -> Trajectory {
    Trajectory::paper_sine(1.0)
}

/// A constant reference.
pub fn constant(x: f64) -> Trajectory {
    Trajectory::Steps(vec![(0.0, x)])
}

pub fn nominal_plant() -> Component {
    Component::native("plant", Box::new(ModelPlant::new(piezo_models::plant::Plant::new(Default::default()).unwrap())))
}

pub fn fosmc(ts: f64) -> Component {
    Component::native(
        "controller",
        Box::new(ModelController::new(piezo_models::control::Controller::new(Default::default(), ts).unwrap())),
    )
}

/// The loop's columns, as the scenario names them.
pub fn loop_columns() -> Columns {
    Columns::List(
        [
            ("x_ref", "reference", "x_ref"),
            ("x_meas", "plant", "x"),
            ("u_ctrl", "controller", "u"),
            ("u", "plant", "u"),
            ("e", "controller", "e"),
        ]
        .iter()
        .map(|(n, c, v)| (n.to_string(), (c.to_string(), v.to_string())))
        .collect(),
    )
}

/// Controller, plant and reference wired as the scenario does (Gauss-Seidel order controller,
/// plant, reference).
pub fn loop_system(controller: Component, plant: Component, reference: Trajectory) -> System {
    System {
        components: vec![controller, plant, Component::native("reference", Box::new(Reference::new(reference)))],
        connections: vec![
            Connection::new("controller", "u", "plant", "u"),
            Connection::new("plant", "x", "controller", "x_meas"),
            Connection::new("reference", "x_ref", "controller", "x_ref"),
            Connection::new("reference", "dx_ref", "controller", "dx_ref"),
        ],
    }
}

/// A run spec for tests: n steps of ts, the loop columns in memory, the closed-loop hooks with
/// `safety`, no real-time requests, no signal polling (tests share a process).
pub fn loop_spec(ts: f64, n: u64, safety: SafetyConfig) -> RunSpec {
    let mut s = RunSpec::new(Experiment::new(0.0, n as f64 * ts, ts), RecordSpec::in_memory(loop_columns()));
    s.closed_loop = Some(ClosedLoopSpec::standard(safety));
    s.rt = RtConfig::disabled();
    s
}

pub fn run_loop(controller: Component, plant: Component, reference: Trajectory, spec: &RunSpec) -> Report {
    harness::cosim::run(loop_system(controller, plant, reference), spec).unwrap()
}

/// A recorded column (`time` included).
pub fn col(r: &Report, name: &str) -> Vec<f64> {
    r.record.recording.as_ref().expect("recorded in memory").column(name).unwrap_or_else(|| panic!("no column {name}"))
}

/// u_{k+1} = u_k + g (x_ref - x): an integral controller for static test plants.
pub struct Integral {
    pub u: f64,
    pub g: f64,
    inp: [f64; 3],
    e: f64,
}

impl Integral {
    pub fn component(g: f64) -> Component {
        Component::native("controller", Box::new(Integral { u: 0.0, g, inp: [0.0; 3], e: 0.0 }))
    }
}

impl NativeModel for Integral {
    fn describe(&self) -> String {
        "integral test controller".into()
    }
    fn ports(&self) -> Vec<NativePort> {
        vec![
            NativePort::input("x_ref", 0.0),
            NativePort::input("dx_ref", 0.0),
            NativePort::input("x_meas", 0.0),
            NativePort::output("u"),
            NativePort::output("e"),
        ]
    }
    fn initialize(&mut self, _t0: f64) -> Result<(), String> {
        Ok(())
    }
    fn set_inputs(&mut self, v: &[f64]) {
        self.inp.copy_from_slice(&v[..3]);
    }
    fn do_step(&mut self, _t: f64, _h: f64) -> Result<(), String> {
        self.e = self.inp[0] - self.inp[2];
        self.u += self.g * self.e;
        Ok(())
    }
    fn outputs(&self, out: &mut [f64]) {
        out[0] = self.u;
        out[1] = self.e;
    }
}

/// Wraps a native model and fails its step number `at` (like an FMU returning fmi2Error); with
/// `raise`, raises that signal at that step instead (as `kill` from another shell would).
pub struct Failing {
    pub inner: Box<dyn NativeModel>,
    pub at: u64,
    pub k: u64,
    pub raise: Option<i32>,
}

impl Failing {
    pub fn wrap(c: Component, at: u64, raise: Option<i32>) -> Component {
        let harness::cosim::Unit::Native(inner) = c.unit else { panic!("native components only") };
        Component::native(&c.name, Box::new(Failing { inner, at, k: 0, raise }))
    }
}

impl NativeModel for Failing {
    fn describe(&self) -> String {
        self.inner.describe()
    }
    fn ports(&self) -> Vec<NativePort> {
        self.inner.ports()
    }
    fn initialize(&mut self, t0: f64) -> Result<(), String> {
        self.inner.initialize(t0)
    }
    fn set_inputs(&mut self, v: &[f64]) {
        self.inner.set_inputs(v)
    }
    fn do_step(&mut self, t: f64, h: f64) -> Result<(), String> {
        let k = self.k;
        self.k += 1;
        if k == self.at {
            match self.raise {
                // SAFETY: raise has no preconditions; the run installed a flag-setting handler.
                Some(sig) => unsafe {
                    libc::raise(sig);
                },
                None => return Err("fmi2DoStep returned fmi2Error (test)".into()),
            }
        }
        self.inner.do_step(t, h)
    }
    fn outputs(&self, out: &mut [f64]) {
        self.inner.outputs(out)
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

/// Read a CSV the harness wrote: (header, rows).
pub fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let t = harness::record::read_table(path).unwrap();
    let w = t.names.len();
    let rows = t.data.chunks(w).map(|r| r.to_vec()).collect();
    (t.names, rows)
}

/// The packaged FMUs (PiezoStage, StageController, TrajectoryGenerator): where `harness package`
/// writes them (`<target>/fmu`, CARGO_TARGET_DIR respected), packaged there first when missing.
pub fn packaged_fmus() -> PathBuf {
    static ONCE: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _g = ONCE.lock().unwrap_or_else(|p| p.into_inner());
    let dir = harness::cli::package::default_fmu_dir();
    harness::paper::ensure_fmus(&dir).expect("harness package builds the FMUs");
    dir
}

/// FMUs packaged from this build into a private directory of the test binary (`subdir` under
/// CARGO_TARGET_TMPDIR), once per binary: for tests whose results must come from the current
/// code, which `packaged_fmus` (packaged only when missing) does not promise.
pub fn fresh_fmus(subdir: &str) -> &'static Path {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join(subdir);
        let args = harness::cli::package::Args {
            out_dir: Some(out.clone()),
            debug: cfg!(debug_assertions),
            ..Default::default()
        };
        harness::cli::package::package(&args).expect("harness package builds the FMUs");
        out
    })
}

/// The tracking error FOSMC (default gains) settles to on the ideal nominal stage following the
/// paper's sine at sample time `ts`: [`piezo_models::control::fosmc_zoh_tracking`], where it is
/// derived.
pub fn fosmc_tracking_prediction(ts: f64, f_hz: f64) -> (f64, f64) {
    let c = piezo_models::control::ControllerConfig::default();
    piezo_models::control::fosmc_zoh_tracking(&c, piezo_models::duhem::DuhemParams::nominal().a0, ts, f_hz)
}
