//! The components at run time, behind one interface the loop calls: setup and initialisation,
//! set the planned inputs, step, read the planned outputs, terminate. An enum rather than a trait
//! object so each call in the loop is a predictable branch, not an indirect call.
use crate::endpoint::{ClockMode, PlantEndpoint, PlantFault, StartInfo};
use crate::fmu::host::{HostFailure, HostedInstance};
use crate::fmu::{FmuError, Instance, Status, Value, Variable};

/// A port of a native model (Real).
#[derive(Debug, Clone, PartialEq)]
pub struct NativePort {
    pub name: std::borrow::Cow<'static, str>,
    pub input: bool,
    /// The input's value until something is connected (inputs only).
    pub start: f64,
}

impl NativePort {
    pub const fn input(name: &'static str, start: f64) -> Self {
        NativePort { name: std::borrow::Cow::Borrowed(name), input: true, start }
    }
    pub const fn output(name: &'static str) -> Self {
        NativePort { name: std::borrow::Cow::Borrowed(name), input: false, start: 0.0 }
    }
    /// An output whose name is made at run time (a driven input's source, `plant.phi`).
    pub fn output_named(name: String) -> Self {
        NativePort { name: std::borrow::Cow::Owned(name), input: false, start: 0.0 }
    }
}

/// A model written in Rust that takes part in the loop like an FMU: the reference generator, the
/// pure plant and controller models (emulator, soak, direct comparisons), an excitation signal.
/// Outputs after `do_step(t, h)` are the values at t + h, as for an FMU; none has direct
/// feedthrough.
pub trait NativeModel {
    fn describe(&self) -> String;
    fn ports(&self) -> Vec<NativePort>;
    /// After the inputs' start values are in; outputs are then the values at `t0`.
    fn initialize(&mut self, t0: f64) -> Result<(), String>;
    /// All inputs, in port order.
    fn set_inputs(&mut self, values: &[f64]);
    fn do_step(&mut self, t: f64, h: f64) -> Result<(), String>;
    /// All outputs, in port order.
    fn outputs(&self, out: &mut [f64]);
}

/// Why a component call failed: the call, the message and, for FMUs, whether it was a
/// fmi2Discard with the request to terminate.
#[derive(Debug)]
pub(crate) struct CallFailure {
    pub call: &'static str,
    pub message: String,
    /// fmi2Discard and fmi2GetBooleanStatus(fmi2Terminated) said true: end the run cleanly.
    pub terminate: bool,
    /// The log lines of that FMU call (for the TerminatedByFmu report).
    pub log: Vec<String>,
    /// A plant endpoint's own fault (sensor, DAQ, no answer).
    pub plant_fault: Option<PlantFault>,
    /// The FMI status of a failed FMU call.
    pub status: Option<Status>,
}

impl CallFailure {
    /// The failure in one line, for code outside the core's loop (the core reports `terminate`
    /// as an ending of its own).
    pub fn describe(&self) -> String {
        if self.terminate {
            format!("{} (the FMU asked to terminate: fmi2Terminated after fmi2Discard, or fmi3DoStep's terminateSimulation)", self.message)
        } else {
            self.message.clone()
        }
    }

    fn fmu(call: &'static str, e: FmuError) -> Box<Self> {
        // The call the instance made (an fmi3 function for an FMI 3.0 FMU), else the one planned.
        let (call, log) = match &e {
            FmuError::Call(c) => (c.call, c.log.iter().map(|m| m.to_string()).collect()),
            _ => (call, Vec::new()),
        };
        Box::new(CallFailure {
            call,
            message: e.to_string(),
            terminate: false,
            log,
            plant_fault: None,
            status: e.status(),
        })
    }
    fn hosted(call: &'static str, f: HostFailure) -> Box<Self> {
        Box::new(CallFailure {
            call,
            message: f.message,
            terminate: f.terminate,
            log: Vec::new(),
            plant_fault: None,
            status: f.status,
        })
    }
    fn native(call: &'static str, message: String) -> Box<Self> {
        Box::new(CallFailure { call, message, terminate: false, log: Vec::new(), plant_fault: None, status: None })
    }
    fn plant(call: &'static str, f: PlantFault) -> Box<Self> {
        Box::new(CallFailure {
            call,
            message: f.to_string(),
            terminate: false,
            log: Vec::new(),
            plant_fault: Some(f),
            status: None,
        })
    }
}

/// Cold paths of the core's fast step: the failure of each FMU call.
#[cold]
#[inline(never)]
pub(crate) fn fail_set(e: FmuError) -> Box<CallFailure> {
    CallFailure::fmu("fmi2SetReal", e)
}

#[cold]
#[inline(never)]
pub(crate) fn fail_get(e: FmuError) -> Box<CallFailure> {
    CallFailure::fmu("fmi2GetReal", e)
}

#[cold]
#[inline(never)]
pub(crate) fn fail_native(m: String) -> Box<CallFailure> {
    CallFailure::native("do_step", m)
}

/// A failed fmi2DoStep; after fmi2Discard, whether the FMU asks to terminate.
#[cold]
#[inline(never)]
pub(crate) fn fail_step(inst: &mut Instance, e: FmuError) -> Box<CallFailure> {
    let mut c = CallFailure::fmu("fmi2DoStep", e);
    if c.status == Some(Status::Discard) {
        c.terminate = inst.wants_to_terminate().unwrap_or(false);
    }
    c
}

/// The planned value references of an FMU component: the same plan whether it runs in this
/// process or in a `harness fmu-host` child.
pub(crate) use crate::fmu::host::HostIo as FmuIo;

pub(crate) struct FmuSlave {
    pub inst: Instance,
    pub io: FmuIo,
    pub start_values: Vec<(Variable, Value)>,
}

/// The calls of a step, for the core's loop and for whatever else steps an FMU (the DAQ emulator's
/// plant): their failures come out as the core reports them (fmi2Discard with its request to
/// terminate included).
impl FmuSlave {
    #[inline(always)]
    pub fn set_real_inputs(&mut self, real: &[f64]) -> R {
        if self.io.in_real.is_empty() {
            return Ok(());
        }
        match self.inst.set_real(&self.io.in_real, real) {
            Ok(()) => Ok(()),
            Err(e) => Err(fail_set(e)),
        }
    }

    #[inline(always)]
    pub fn do_step(&mut self, t: f64, h: f64) -> R {
        match self.inst.do_step(t, h) {
            Ok(()) => Ok(()),
            Err(e) => Err(fail_step(&mut self.inst, e)),
        }
    }

    #[inline(always)]
    pub fn get_real_outputs(&mut self, real: &mut [f64]) -> R {
        if self.io.out_real.is_empty() {
            return Ok(());
        }
        match self.inst.get_real(&self.io.out_real, real) {
            Ok(()) => Ok(()),
            Err(e) => Err(fail_get(e)),
        }
    }
}

/// An FMU instance in a child process (`--isolate`).
pub(crate) struct HostSlave {
    pub h: HostedInstance,
    pub start_values: Vec<(Variable, Value)>,
}

pub(crate) struct NativeSlave {
    pub model: Box<dyn NativeModel>,
}

pub(crate) struct EndpointSlave {
    pub ep: Box<dyn PlantEndpoint>,
    pub u: f64,
    pub started: bool,
}

#[allow(clippy::large_enum_variant)] // one per component; the FMU case is the hot one
pub(crate) enum Slave {
    Fmu(FmuSlave),
    Hosted(Box<HostSlave>),
    Native(NativeSlave),
    Endpoint(EndpointSlave),
}

/// Boxed: the error path is cold, and a small `Result` keeps the loop's calls cheap.
type R = Result<(), Box<CallFailure>>;

impl Slave {
    /// fmi2SetupExperiment and the start values (FMUs); natives take their inputs' starts.
    pub fn setup(&mut self, t0: f64, tolerance: Option<f64>) -> R {
        match self {
            Slave::Fmu(f) => {
                f.inst.setup_experiment(tolerance, t0, None).map_err(|e| CallFailure::fmu("fmi2SetupExperiment", e))?;
                for (v, value) in &f.start_values {
                    let call = match value {
                        Value::Real(_) => "fmi2SetReal",
                        Value::Integer(_) => "fmi2SetInteger",
                        Value::Boolean(_) => "fmi2SetBoolean",
                    };
                    f.inst.set_value(v.vr, *value).map_err(|e| {
                        let mut c = CallFailure::fmu(call, e);
                        c.message = format!("setting {} = {}: {}", v.name, value.as_f64(), c.message);
                        c
                    })?;
                }
                Ok(())
            }
            Slave::Hosted(h) => {
                h.h.setup_experiment(tolerance, t0).map_err(|e| CallFailure::hosted("fmi2SetupExperiment", e))?;
                for (v, value) in &h.start_values {
                    h.h.set_value(v.vr, *value).map_err(|e| {
                        let mut c = CallFailure::hosted("fmi2Set", e);
                        c.message = format!("setting {} = {}: {}", v.name, value.as_f64(), c.message);
                        c
                    })?;
                }
                Ok(())
            }
            Slave::Native(_) | Slave::Endpoint(_) => Ok(()),
        }
    }

    pub fn enter_init(&mut self) -> R {
        match self {
            Slave::Fmu(f) => {
                f.inst.enter_initialization_mode().map_err(|e| CallFailure::fmu("fmi2EnterInitializationMode", e))
            }
            Slave::Hosted(h) => {
                h.h.enter_initialization_mode().map_err(|e| CallFailure::hosted("fmi2EnterInitializationMode", e))
            }
            _ => Ok(()),
        }
    }

    pub fn exit_init(&mut self, t0: f64) -> R {
        match self {
            Slave::Fmu(f) => {
                f.inst.exit_initialization_mode().map_err(|e| CallFailure::fmu("fmi2ExitInitializationMode", e))
            }
            Slave::Hosted(h) => {
                h.h.exit_initialization_mode().map_err(|e| CallFailure::hosted("fmi2ExitInitializationMode", e))
            }
            Slave::Native(n) => n.model.initialize(t0).map_err(|m| CallFailure::native("initialize", m)),
            Slave::Endpoint(_) => Ok(()),
        }
    }

    /// Start an endpoint on the grid (after every FMU is initialised).
    pub fn start(&mut self, info: &StartInfo) -> R {
        if let Slave::Endpoint(e) = self {
            e.ep.start(info).map_err(|f| CallFailure::plant("start", f))?;
            e.started = true;
        }
        Ok(())
    }

    pub fn is_wall_clock(&self) -> bool {
        matches!(self, Slave::Endpoint(e) if e.ep.clock() == ClockMode::Wall)
    }

    #[inline]
    pub fn set_inputs(&mut self, real: &[f64], int: &[i32], boolean: &[i32]) -> R {
        match self {
            Slave::Fmu(f) => {
                f.set_real_inputs(real)?;
                if !f.io.in_int.is_empty() {
                    f.inst.set_integer(&f.io.in_int, int).map_err(|e| CallFailure::fmu("fmi2SetInteger", e))?;
                }
                if !f.io.in_bool.is_empty() {
                    f.inst.set_boolean(&f.io.in_bool, boolean).map_err(|e| CallFailure::fmu("fmi2SetBoolean", e))?;
                }
                Ok(())
            }
            Slave::Hosted(h) => {
                h.h.stage_inputs(real, int, boolean);
                Ok(())
            }
            Slave::Native(n) => {
                n.model.set_inputs(real);
                Ok(())
            }
            Slave::Endpoint(e) => {
                e.u = real[0];
                Ok(())
            }
        }
    }

    /// [`Self::set_inputs`] for a component with Real inputs only.
    #[inline(always)]
    pub fn set_real_inputs(&mut self, real: &[f64]) -> R {
        match self {
            Slave::Fmu(f) => f.set_real_inputs(real),
            _ => self.set_inputs(real, &[], &[]),
        }
    }

    /// [`Self::get_outputs`] for a component with Real outputs only.
    #[inline(always)]
    pub fn get_real_outputs(&mut self, k: u64, real: &mut [f64]) -> R {
        match self {
            Slave::Fmu(f) => f.get_real_outputs(real),
            Slave::Native(n) => {
                n.model.outputs(real);
                Ok(())
            }
            _ => self.get_outputs(k, real, &mut [], &mut []),
        }
    }

    /// One step from t to t + h (step index k for endpoints: actuate sample k).
    #[inline]
    pub fn do_step(&mut self, k: u64, t: f64, h: f64) -> R {
        match self {
            Slave::Fmu(f) => f.do_step(t, h),
            Slave::Hosted(s) => s.h.step(t, h).map_err(|e| CallFailure::hosted("fmi2DoStep", e)),
            Slave::Native(n) => n.model.do_step(t, h).map_err(|m| CallFailure::native("do_step", m)),
            Slave::Endpoint(e) => e.ep.actuate(k, e.u).map_err(|f| CallFailure::plant("actuate", f)),
        }
    }

    /// The planned outputs at the current communication point (sample k for endpoints).
    #[inline]
    pub fn get_outputs(&mut self, k: u64, real: &mut [f64], int: &mut [i32], boolean: &mut [i32]) -> R {
        match self {
            Slave::Fmu(f) => {
                f.get_real_outputs(real)?;
                if !f.io.out_int.is_empty() {
                    f.inst.get_integer(&f.io.out_int, int).map_err(|e| CallFailure::fmu("fmi2GetInteger", e))?;
                }
                if !f.io.out_bool.is_empty() {
                    f.inst.get_boolean(&f.io.out_bool, boolean).map_err(|e| CallFailure::fmu("fmi2GetBoolean", e))?;
                }
                Ok(())
            }
            Slave::Hosted(h) => h.h.read_outputs(real, int, boolean).map_err(|e| CallFailure::hosted("fmi2GetReal", e)),
            Slave::Native(n) => {
                n.model.outputs(real);
                Ok(())
            }
            Slave::Endpoint(e) => {
                if !e.started {
                    // Before the first sample (initialisation) an endpoint reads 0 µm.
                    real[0] = 0.0;
                    return Ok(());
                }
                match e.ep.measure(k) {
                    Ok(x) => {
                        real[0] = x;
                        Ok(())
                    }
                    Err(f) => Err(CallFailure::plant("measure", f)),
                }
            }
        }
    }

    /// One value of an FMU variable (unconnected inputs recorded as constants).
    pub fn get_value(&mut self, v: &Variable) -> Result<f64, Box<CallFailure>> {
        match self {
            Slave::Fmu(f) => {
                f.inst.get_value(v.vr, v.ty).map(Value::as_f64).map_err(|e| CallFailure::fmu("fmi2Get", e))
            }
            _ => Ok(f64::NAN),
        }
    }

    pub fn terminate(&mut self) -> R {
        match self {
            Slave::Fmu(f) => f.inst.terminate().map_err(|e| CallFailure::fmu("fmi2Terminate", e)),
            Slave::Hosted(h) => h.h.terminate().map_err(|e| CallFailure::hosted("fmi2Terminate", e)),
            Slave::Endpoint(e) => e.ep.stop().map_err(|f| CallFailure::native("stop", f.to_string())),
            Slave::Native(_) => Ok(()),
        }
    }

    pub fn endpoint_mut(&mut self) -> Option<&mut dyn PlantEndpoint> {
        match self {
            Slave::Endpoint(e) => Some(e.ep.as_mut()),
            _ => None,
        }
    }
}
