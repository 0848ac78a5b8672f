//! The co-simulation core: one initialisation sequence, one stepping loop and one recorder for
//! every run of the harness (`simulate`, SSP runs, scenario runs, `paper`, `bench`, HIL, tuning
//! and Monte Carlo).
//!
//! A [`System`] is components and connections `component.output -> component.input`. A
//! component is an FMU instance (in this process, or in a child process with `--isolate`), a
//! native Rust model (the reference generator, the pure models), or a plant endpoint (the
//! emulated DAQ card, a Comedi card): the loop does not tell them apart. Pacing (wall-clock
//! endpoints), the actuation limits (clamp and slew), computation delays, the safety monitor,
//! the metrics and the recorder are hooks of the same loop ([`RunSpec`]).
//!
//! # Co-simulation schemes (the one place they are defined)
//!
//! Communication points t_0 < t_1 < ... < t_N, step k goes from t_k to t_k+1 with
//! h_k = t_k+1 - t_k. Every component's outputs at t_k are "the outputs after its step k-1" (after
//! initialisation for k = 0). Per step k:
//!
//! ```text
//! pace(k)                                  wall-clock endpoints only: sleep until deadline k
//! read outputs(t_k) of every component not read yet (see "read after step" below)
//! record row t_k                           inputs as set for step k-1, outputs at t_k
//! for c in order:
//!     set c's connected inputs from the values in the buffers, through the connection's
//!     hooks (delay, clamp and slew)
//!     c.do_step(t_k, h_k)
//!     if read after step: read c's outputs(t_k+1) now
//! ```
//!
//! and after the last step the same reads and the row t_N. What the buffers hold when c's inputs
//! are set is the whole difference between the schemes:
//!
//! - **Jacobi** (`--scheme jacobi`): no component is read after its step, so every input over
//!   step k is its source's output at t_k, whatever the order. This is OMSimulator's fixed-step
//!   master (docs/design.md, "SSP and OMSimulator"): a controller's u, computed from x(t_k) during step k, reaches
//!   the plant over step k+1 (one sample of delay).
//! - **Gauss-Seidel** (`--scheme gauss-seidel`, the default): components run in order, and a
//!   component whose outputs a later component in the order reads is read right after its step,
//!   so that later component gets the output at t_k+1. With the order controller, plant,
//!   reference: the controller computes u_k from x(t_k) and x_ref(t_k) and the plant gets u_k over
//!   the same step (a DAQ loop with no added delay). Putting the reference first would hand the
//!   controller x_ref(t_k+1).
//!
//! The order is the declaration order, except that a component whose output has direct
//! feedthrough (no `dependencies=""`) into another one runs first (a loop of feedthrough edges
//! is broken in declaration order, with a warning). Endpoints are always read at the start of a
//! step, after pacing: a DAQ card measures at the sample instant.
//!
//! **Time grid.** `exact` (default, fmpy's): t_k = t_0 + k h, N the largest k with t_k <= stop
//! (within 1e-9 relative), h_k = h. `accumulate` (OMSimulator's): t_k+1 = min(t_k + h, stop)
//! while t_k < stop, h_k = t_k+1 - t_k, so rounding can leave a last step of a few ulps.
//!
//! **Initialisation.** Every component: fmi2SetupExperiment (start time, tolerance, no stop
//! time), start values and parameters, fmi2EnterInitializationMode. Then all outputs are read
//! and the connected inputs set in order (a Gauss-Seidel run re-reads each component after
//! setting its inputs, so a feedthrough chain propagates), fmi2ExitInitializationMode for all,
//! and the outputs are read again for row t_0. A delayed connection starts out holding the
//! value its input got here.
//!
//! **Recording.** A row at t_k holds, for an input, the value it was given for step k-1 (at
//! initialisation for row t_0), and for an output its value at t_k: OMSimulator's and fmpy's
//! layout. For a sampled controller this means: in row t_k+1 its inputs are the samples it
//! took at t_k and its outputs the u it computed from them.
//!
//! **How a run ends** ([`End`]): at the stop time; when an FMU returns fmi2Discard and asks to
//! terminate (fmpy's rule: the run ends at the last completed point); on a fault (an FMU error,
//! a sensor fault, missed deadlines); or on SIGINT/SIGTERM at the next step boundary. In every
//! case the rows recorded so far are written out completely, and plant endpoints are put in the
//! safe state (hold, then a bounded ramp to 0 V). The trace of a run that stopped early (a fault,
//! an interrupt) does not replace an earlier file of its name: it goes beside it
//! ([`crate::util::partial_path`]); [`Report::kept`] says where.
mod core;
mod hooks;
pub mod native;
mod slave;

pub(crate) use self::core::initialized_slave;
pub use self::core::{run, CoreError, Report};
pub use hooks::{ClosedLoopSpec, LoopMetrics, MetricSpec, SafeStateLog, TimingReport};
pub(crate) use slave::{FmuIo, FmuSlave};
pub use slave::{NativeModel, NativePort};

use crate::endpoint::PlantEndpoint;
use crate::fmu::{Fmu, Value};
use crate::record::RecordSpec;

/// How the components exchange values within a step (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scheme {
    #[default]
    GaussSeidel,
    Jacobi,
}

impl Scheme {
    pub fn as_str(self) -> &'static str {
        match self {
            Scheme::GaussSeidel => "gauss-seidel",
            Scheme::Jacobi => "jacobi",
        }
    }
}

impl std::str::FromStr for Scheme {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().replace('_', "-").as_str() {
            "gauss-seidel" | "gaussseidel" | "gs" => Ok(Scheme::GaussSeidel),
            "jacobi" => Ok(Scheme::Jacobi),
            other => Err(format!("unknown co-simulation scheme `{other}` (expected jacobi or gauss-seidel)")),
        }
    }
}

impl std::fmt::Display for Scheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How communication points are computed (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TimeGrid {
    /// t_k = t0 + k h (fmpy).
    #[default]
    Exact,
    /// t_k+1 = min(t_k + h, stop) (OMSimulator).
    Accumulate,
}

impl TimeGrid {
    pub fn as_str(self) -> &'static str {
        match self {
            TimeGrid::Exact => "exact",
            TimeGrid::Accumulate => "accumulate",
        }
    }
}

impl std::str::FromStr for TimeGrid {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "exact" => Ok(TimeGrid::Exact),
            "accumulate" | "accumulated" => Ok(TimeGrid::Accumulate),
            other => Err(format!("unknown time grid `{other}` (expected exact or accumulate)")),
        }
    }
}

/// Time grid of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Experiment {
    pub start_time: f64,
    pub stop_time: f64,
    /// Communication step h.
    pub step: f64,
    /// Passed to fmi2SetupExperiment when set.
    pub tolerance: Option<f64>,
    pub grid: TimeGrid,
}

/// Most steps a run may have (a bound on the grid, not on memory: recording is streamed).
pub const MAX_STEPS: u64 = 1_000_000_000_000;

impl Experiment {
    pub fn new(start_time: f64, stop_time: f64, step: f64) -> Self {
        Self { start_time, stop_time, step, tolerance: None, grid: TimeGrid::Exact }
    }

    /// Number of steps. Exact grid: the largest n with t0 + n h <= stop (within 1e-9 relative, as
    /// fmpy's `isclose`), so 0..1 with h = 0.1 is 10 steps although 10 * 0.1 != 1 in floating
    /// point. Accumulated grid: the steps t += h takes to reach stop, the last one clipped.
    pub fn steps(&self) -> Result<u64, String> {
        let (t0, t1, h) = (self.start_time, self.stop_time, self.step);
        if !(h.is_finite() && h > 0.0) {
            return Err(format!("step size must be positive and finite, got {h}"));
        }
        if !(t0.is_finite() && t1.is_finite() && t1 >= t0) {
            return Err(format!("need finite start <= stop time, got {t0} .. {t1}"));
        }
        let n = ((t1 - t0) / h).round();
        if n > MAX_STEPS as f64 {
            return Err(format!("{n:e} steps (from {t0} to {t1} s in steps of {h} s) is more than {MAX_STEPS:e}"));
        }
        match self.grid {
            TimeGrid::Exact => {
                let mut n = n as u64;
                let tol = 1e-9 * t1.abs().max(h);
                if n > 0 && t0 + n as f64 * h > t1 + tol {
                    n -= 1;
                }
                Ok(n)
            }
            TimeGrid::Accumulate => {
                // Count exactly as the loop will step (cheap next to the run itself).
                let (mut t, mut k) = (t0, 0u64);
                while t < t1 {
                    let next = t + h;
                    t = if next > t1 { t1 } else { next };
                    k += 1;
                }
                Ok(k)
            }
        }
    }

    /// t_k on the exact grid.
    #[inline]
    pub fn exact_time(&self, k: u64) -> f64 {
        // Through i64: one instruction on x86-64 (u64 to f64 is a sequence), the same value for any
        // k a run can reach (k < 2^63).
        self.start_time + (k as i64) as f64 * self.step
    }

    /// Step k from t_k: (t_k+1, h_k). The one rule of the grid, for the core's loop and for
    /// whatever precomputes what a run will see (the memoised reference).
    #[inline(always)]
    pub fn next(&self, k: u64, t: f64) -> (f64, f64) {
        match self.grid {
            TimeGrid::Accumulate => {
                let next = t + self.step;
                let next = if next > self.stop_time { self.stop_time } else { next };
                (next, next - t)
            }
            TimeGrid::Exact => (self.exact_time(k + 1), self.step),
        }
    }

    /// Where the `n` steps of an exact grid end when that is short of the stop time (the step does
    /// not divide the run): a run must not silently stop before the time it was asked to reach.
    pub fn short_of_stop(&self, n: u64) -> Option<f64> {
        let reached = match self.grid {
            TimeGrid::Exact => self.exact_time(n),
            TimeGrid::Accumulate => self.stop_time,
        };
        ((reached - self.stop_time).abs() > 1e-9 * self.stop_time.abs().max(self.step)).then_some(reached)
    }
}

/// What a component is.
pub enum Unit {
    /// An FMI 2.0 Co-Simulation FMU, with start values and parameters by variable name (applied
    /// before fmi2EnterInitializationMode).
    Fmu { fmu: Fmu, start_values: Vec<(String, Value)> },
    /// A native model (Real ports only).
    Native(Box<dyn NativeModel>),
    /// A plant endpoint: input `u` (controller volts), output `x` (µm).
    Endpoint(Box<dyn PlantEndpoint>),
}

impl std::fmt::Debug for Unit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Unit::Fmu { fmu, .. } => write!(f, "Fmu({})", fmu.path().display()),
            Unit::Native(n) => write!(f, "Native({})", n.describe()),
            Unit::Endpoint(e) => write!(f, "Endpoint({})", e.describe()),
        }
    }
}

/// One component of a system.
#[derive(Debug)]
pub struct Component {
    /// Unique in the system (`[A-Za-z][A-Za-z0-9_]*` keeps SSP happy).
    pub name: String,
    pub unit: Unit,
}

impl Component {
    pub fn fmu(name: &str, fmu: Fmu, start_values: Vec<(String, Value)>) -> Self {
        Component { name: name.into(), unit: Unit::Fmu { fmu, start_values } }
    }
    pub fn native(name: &str, model: Box<dyn NativeModel>) -> Self {
        Component { name: name.into(), unit: Unit::Native(model) }
    }
    pub fn endpoint(name: &str, ep: Box<dyn PlantEndpoint>) -> Self {
        Component { name: name.into(), unit: Unit::Endpoint(ep) }
    }
}

/// `from.0 . from.1 -> to.0 . to.1` (component name, variable name), optionally delayed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Connection {
    pub from: (String, String),
    pub to: (String, String),
    /// The target gets the source's value of `delay` steps before (Real connections only): a
    /// computation delay. Until then it keeps the value it got at initialisation.
    pub delay: u32,
}

impl Connection {
    pub fn new(from_comp: &str, from_var: &str, to_comp: &str, to_var: &str) -> Self {
        Self { from: (from_comp.into(), from_var.into()), to: (to_comp.into(), to_var.into()), delay: 0 }
    }
    pub fn delayed(mut self, samples: u32) -> Self {
        self.delay = samples;
        self
    }
}

/// The paper's closed loop: the controller's u drives the plant, the plant's x is the controller's
/// measurement, and `reference`'s x_ref and dx_ref are its set point. The one wiring of every
/// closed loop the harness builds (scenarios, the bench, the DAQ emulator's soak).
pub fn loop_connections(reference: &str) -> Vec<Connection> {
    vec![
        Connection::new("controller", "u", "plant", "u"),
        Connection::new("plant", "x", "controller", "x_meas"),
        Connection::new(reference, "x_ref", "controller", "x_ref"),
        Connection::new(reference, "dx_ref", "controller", "dx_ref"),
    ]
}

/// Components and connections.
#[derive(Debug, Default)]
pub struct System {
    pub components: Vec<Component>,
    pub connections: Vec<Connection>,
}

impl System {
    /// One FMU alone (as `harness simulate` runs it).
    pub fn single(name: &str, fmu: Fmu, start_values: Vec<(String, Value)>) -> Self {
        System { components: vec![Component::fmu(name, fmu, start_values)], connections: vec![] }
    }
}

/// A variable of a component: `(component, variable)`.
pub type VarRef = (String, String);

/// Everything about a run besides the system.
#[derive(Debug, Clone)]
pub struct RunSpec {
    pub experiment: Experiment,
    pub scheme: Scheme,
    /// Columns, decimation and where rows go.
    pub record: RecordSpec,
    /// The closed-loop hooks (actuation limits, safety monitor, metrics, safe state), when the
    /// system is a plant and its controller.
    pub closed_loop: Option<ClosedLoopSpec>,
    /// Real-time settings for wall-clock runs.
    pub rt: crate::runtime::rt::RtConfig,
    /// Poll the SIGINT/SIGTERM flag ([`crate::runtime::safety::SignalGuard`]) at every step.
    pub interruptible: bool,
    /// Drawn every few thousand steps when set (and stderr is a terminal).
    pub progress: Option<indicatif::ProgressBar>,
}

impl RunSpec {
    pub fn new(experiment: Experiment, record: RecordSpec) -> Self {
        RunSpec {
            experiment,
            scheme: Scheme::default(),
            record,
            closed_loop: None,
            rt: crate::runtime::rt::RtConfig::default(),
            interruptible: false,
            progress: None,
        }
    }
}

pub use crate::util::fmt_time;

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum End {
    /// Reached the stop time.
    Completed,
    /// A component returned fmi2Discard and asked to terminate: the run ends at the last
    /// completed communication point (fmpy's rule).
    TerminatedByFmu { component: String, time: f64, log: Vec<String> },
    /// A fault stopped the run at step `k` (t = `time`).
    Fault { fault: crate::endpoint::PlantFault, time: f64 },
    /// SIGINT or SIGTERM, seen at the start of step k (t = `time`).
    Interrupted { signal: i32, time: f64 },
}

impl End {
    pub fn is_completed(&self) -> bool {
        matches!(self, End::Completed)
    }

    /// One line for reports and metrics.json's `stopped`.
    pub fn describe(&self) -> String {
        match self {
            End::Completed => "completed".into(),
            End::TerminatedByFmu { component, time, .. } => {
                // Either standard's request: fmi2Discard then fmi2Terminated, or fmi3DoStep's terminateSimulation.
                format!("terminated by {component} at t = {} s (the FMU asked to end the simulation)", fmt_time(*time))
            }
            End::Fault { fault, time } => {
                format!("fault `{}` at sample {} (t = {} s): {fault}", fault.name(), fault.sample(), fmt_time(*time))
            }
            End::Interrupted { signal, time } => {
                format!("interrupted at t = {} s ({})", fmt_time(*time), crate::endpoint::signal_name(*signal))
            }
        }
    }

    /// The process exit status a command should end with: 0, 130 (SIGINT), 143 (SIGTERM), 1.
    pub fn exit_code(&self) -> i32 {
        match self {
            End::Completed | End::TerminatedByFmu { .. } => 0,
            End::Interrupted { signal, .. } => 128 + signal,
            End::Fault { .. } => 1,
        }
    }
}
