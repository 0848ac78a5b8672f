//! One Co-Simulation instance: FMI 2.0, or FMI 3.0 Co-Simulation or Scheduled Execution.
//!
//! The version is the FMU's: every call matches on the instance's function table ([`Fns`]), one
//! predictable branch, and the core, recorder and scenarios see one API. An FMI 3.0 Scheduled Execution
//! instance steps by activating its input clock's model partition at the step's start
//! ([`Instance::do_step`]).
//!
//! Every `unsafe` block here is a call through one of the FMU's function pointers, and they share one
//! argument (called "the FFI contract" below): `fns` holds the library's fmi2* or fmi3* symbols with their
//! C signatures (checked present at load: `bind_all`, typed by the `fmi` crate's bindings, or
//! `fmi3::bind`) and the library stays loaded while any instance lives (`fmu` keeps it); `comp` is the
//! non-NULL component or instance the instantiate function returned, used through `&mut self` only (so
//! by one thread at a time) and freed exactly once, in Drop; no call follows a Fatal status
//! ([`Instance::live`]); every pointer passed is valid for what the function reads or writes. What the
//! FMU itself does with them is its side of the standard, which no importer can check.
use std::ffi::{c_void, CString};

use fmi::fmi2::binding as b;

use super::fmi3::{Fns3, Interface};
use super::guard::{self, Call, CallSlot};
use super::logger::{self, LogMessage, LogSink};
use super::{CallError, Fmu, FmuError, Fns, Status};

/// A saved FMU state (fmi2GetFMUstate); freed by [`Instance::free_fmu_state`] or when the
/// instance is dropped.
#[derive(Debug)]
pub struct FmuState {
    ptr: *mut c_void,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Instantiated,
    /// In initialization mode, or stepping: fmi2Terminate is legal and needed before freeing.
    Running,
    Terminated,
    /// After fmi2Fatal (or a status outside the enumeration) only fmi2FreeInstance is legal: every
    /// other call is refused without reaching the FMU, and Drop only frees.
    Fatal,
}

/// An instantiated Co-Simulation slave. Each call is one FFI call plus two relaxed atomic stores
/// (the crash marker); no allocation, no lookup, no lock unless the call fails. Dropping it
/// terminates (if needed) and frees the instance.
pub struct Instance {
    fns: Fns,
    comp: *mut c_void,
    slot: &'static CallSlot,
    seq: u64,
    phase: Phase,
    states: Vec<*mut c_void>,
    // Must outlive the component: the FMU holds pointers to both (FMI 3.0 has no callback struct).
    sink: Box<LogSink>,
    _callbacks: Option<Box<b::fmi2CallbackFunctions>>,
    name: String,
    fmu: Fmu,
    /// The call that put the instance in [`Phase::Fatal`] and what it returned (for the refusals).
    fatal: Option<(Call, Status)>,
    v3: V3State,
}

/// What FMI 3.0 moves between calls: fmi3EnterInitializationMode takes the experiment that FMI 2.0
/// sets up separately, and fmi3DoStep returns what FMI 2.0 asks with the status functions.
#[derive(Debug, Default, Clone, Copy)]
struct V3State {
    /// (tolerance, start time, stop time) of [`Instance::setup_experiment`].
    experiment: (Option<f64>, f64, Option<f64>),
    /// terminateSimulation of the last fmi3DoStep.
    terminate: bool,
    /// lastSuccessfulTime of the last fmi3DoStep.
    last_time: f64,
    /// Scheduled Execution: (clock value reference, interval).
    clock: Option<(u32, f64)>,
}

// SAFETY: the raw component and state pointers are only used through `&mut self` (and in Drop), so an
// Instance moved to another thread is used there alone; FMI 2.0 allows an instance to be used from any
// one thread at a time. The logger sink and callbacks it points the FMU at are boxed, so they move with
// it without changing address.
unsafe impl Send for Instance {}

impl Instance {
    pub(super) fn new(fmu: Fmu, name: &str) -> Result<Instance, FmuError> {
        let inner = &fmu.inner;
        let file = inner.path.clone();
        let Some(fns) = inner.fns else {
            return Err(FmuError::Unsupported {
                file,
                what: "loaded isolated (without its binary): its instances run in `harness fmu-host` child processes"
                    .into(),
            });
        };
        let bad_string =
            |what: &str| FmuError::Unsupported { file: file.clone(), what: format!("{what} contains a NUL byte") };
        let c_name = CString::new(name).map_err(|_| bad_string("the instance name"))?;
        let c_guid = CString::new(inner.guid.as_str()).map_err(|_| bad_string("the GUID"))?;
        let c_res = CString::new(inner.resource_uri.as_str()).map_err(|_| bad_string("the resource path"))?;
        let label = format!("'{}' (instance '{}')", inner.model_identifier, name);
        let sink = Box::new(LogSink::new(label.clone(), inner.options.echo_log));
        let env = &*sink as *const LogSink as *mut c_void;
        let slot = guard::acquire(&label, inner.options.call_timeout);
        let names = [c_name.as_ptr(), c_guid.as_ptr(), c_res.as_ptr()];
        let (comp, callbacks, call) = instantiate(fns, inner.interface, names, env, inner.options.logging_on, slot);
        slot.leave();
        if comp.is_null() {
            guard::release(slot);
            return Err(FmuError::Instantiate {
                file,
                call: call.name(),
                instance: name.to_owned(),
                guid: inner.guid.clone(),
                log: sink.take(),
            });
        }
        let v3 = V3State { clock: inner.clock.as_ref().map(|c| (c.vr, c.interval)), ..V3State::default() };
        Ok(Instance {
            fns,
            comp,
            slot,
            seq: 1,
            phase: Phase::Instantiated,
            states: Vec::new(),
            sink,
            _callbacks: callbacks,
            name: name.to_owned(),
            fmu: fmu.clone(),
            fatal: None,
            v3,
        })
    }

    /// The instance name given at instantiation.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The FMU this instance belongs to.
    pub fn fmu(&self) -> &Fmu {
        &self.fmu
    }

    /// Take the log messages kept since the last take (failed calls take them into the error).
    pub fn take_log(&self) -> Vec<LogMessage> {
        self.sink.take()
    }

    #[inline(always)]
    fn enter(&mut self, call: Call) {
        self.seq = self.seq.wrapping_add(1);
        self.slot.enter(self.seq, call);
    }

    #[inline(always)]
    fn check(&mut self, call: Call, status: b::fmi2Status) -> Result<(), FmuError> {
        self.slot.leave();
        // fmi2OK and fmi2Warning (the FMU logged the warning) let the simulation go on.
        if status <= b::fmi2Status_fmi2Warning {
            Ok(())
        } else {
            Err(self.fail(call, status))
        }
    }

    #[cold]
    #[inline(never)]
    fn fail(&mut self, call: Call, status: b::fmi2Status) -> FmuError {
        let status = match status {
            b::fmi2Status_fmi2Discard => Status::Discard,
            b::fmi2Status_fmi2Error => Status::Error,
            b::fmi2Status_fmi2Fatal => Status::Fatal,
            b::fmi2Status_fmi2Pending => Status::Pending,
            s => Status::Unknown(s),
        };
        if matches!(status, Status::Fatal | Status::Unknown(_)) {
            self.phase = Phase::Fatal;
            self.fatal = Some((call, status));
        }
        FmuError::Call(Box::new(CallError {
            label: self.sink.label.clone(),
            call: call.name(),
            status,
            log: self.sink.take(),
        }))
    }

    fn precondition(&self, call: Call, what: &str) -> FmuError {
        FmuError::Call(Box::new(CallError {
            label: self.sink.label.clone(),
            call: call.name(),
            status: Status::Error,
            log: vec![LogMessage { status: "Error", category: "harness".into(), message: what.to_owned() }],
        }))
    }

    /// Refuses `call` once the instance returned fmi2Fatal: FMI 2.0 then allows only fmi2FreeInstance
    /// (which Drop calls), and a third-party FMU may not survive anything else. One predictable branch
    /// on the hot path; the error is built out of line.
    #[inline(always)]
    fn live(&self, call: Call) -> Result<(), FmuError> {
        if self.phase == Phase::Fatal {
            Err(self.refused_after_fatal(call))
        } else {
            Ok(())
        }
    }

    #[cold]
    #[inline(never)]
    fn refused_after_fatal(&self, call: Call) -> FmuError {
        let reason = match self.fatal {
            Some((earlier, Status::Unknown(v))) => format!(
                "the instance returned an invalid status code {v} from {} earlier (treated as fmi2Fatal)",
                earlier.name()
            ),
            Some((earlier, _)) => format!("the instance returned fmi2Fatal earlier (from {})", earlier.name()),
            None => "the instance returned fmi2Fatal earlier".to_owned(),
        };
        FmuError::Refused { label: self.sink.label.clone(), call: call.name(), reason }
    }

    /// One call on arrays of `n` value references and `m` values (checked equal) that returns a status.
    #[inline(always)]
    fn array_call(
        &mut self,
        call: Call,
        n: usize,
        m: usize,
        f: impl FnOnce(*mut c_void) -> u32,
    ) -> Result<(), FmuError> {
        self.live(call)?;
        if n != m {
            return Err(self.precondition(call, "value references and values differ in length"));
        }
        self.enter(call);
        let s = f(self.comp);
        self.check(call, s)
    }

    /// A call with no argument but the instance.
    fn plain_call(&mut self, call: Call, f: unsafe extern "C" fn(*mut c_void) -> u32) -> Result<(), FmuError> {
        // SAFETY: the FFI contract (module documentation); no other argument.
        self.array_call(call, 0, 0, |c| unsafe { f(c) })
    }

    /// fmi2SetupExperiment; FMI 3.0 keeps the experiment for fmi3EnterInitializationMode, which takes it.
    pub fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start_time: f64,
        stop_time: Option<f64>,
    ) -> Result<(), FmuError> {
        let Fns::V2(f) = self.fns else {
            self.live(Call::EnterInitializationMode3)?;
            self.v3.experiment = (tolerance, start_time, stop_time);
            return Ok(());
        };
        // SAFETY: the FFI contract (module documentation); plain value arguments.
        self.array_call(Call::SetupExperiment, 0, 0, |c| unsafe {
            (f.setup_experiment)(
                c,
                tolerance.is_some() as b::fmi2Boolean,
                tolerance.unwrap_or(0.0),
                start_time,
                stop_time.is_some() as b::fmi2Boolean,
                stop_time.unwrap_or(0.0),
            )
        })
    }

    /// fmi2EnterInitializationMode, or fmi3EnterInitializationMode with the experiment of
    /// [`Self::setup_experiment`].
    pub fn enter_initialization_mode(&mut self) -> Result<(), FmuError> {
        let r = match self.fns {
            Fns::V2(f) => self.plain_call(Call::EnterInitializationMode, f.enter_initialization_mode),
            Fns::V3(f) => {
                let (tol, start, stop) = self.v3.experiment;
                // SAFETY: the FFI contract (module documentation); plain value arguments.
                self.array_call(Call::EnterInitializationMode3, 0, 0, |c| unsafe {
                    (f.enter_initialization_mode)(
                        c,
                        tol.is_some(),
                        tol.unwrap_or(0.0),
                        start,
                        stop.is_some(),
                        stop.unwrap_or(0.0),
                    )
                })
            }
        };
        // From here on terminate is due before freeing, even if this call failed.
        if self.phase != Phase::Fatal {
            self.phase = Phase::Running;
        }
        r
    }

    /// fmi2ExitInitializationMode / fmi3ExitInitializationMode (into Step Mode, or Clock Activation
    /// Mode for Scheduled Execution).
    pub fn exit_initialization_mode(&mut self) -> Result<(), FmuError> {
        match self.fns {
            Fns::V2(f) => self.plain_call(Call::ExitInitializationMode, f.exit_initialization_mode),
            Fns::V3(f) => self.plain_call(Call::ExitInitializationMode3, f.exit_initialization_mode),
        }
    }

    /// fmi2DoStep(t, h, noSetFMUStatePriorToCurrentPoint = true); FMI 3.0: fmi3DoStep, or for Scheduled
    /// Execution fmi3ActivateModelPartition(input clock, t), whose interval must be `h`.
    // The FMI 2.0 call inline and FMI 3.0 out of line: the core's hot path stays a few instructions per
    // call around the FFI call, as before FMI 3.0.
    #[inline(always)]
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), FmuError> {
        if let Fns::V2(f) = &self.fns {
            let do_step = f.do_step;
            // SAFETY: the FFI contract (module documentation); plain value arguments.
            return self.array_call(Call::DoStep, 0, 0, |c| unsafe { do_step(c, t, h, 1) });
        }
        self.do_step_v3(t, h)
    }

    #[inline(never)]
    fn do_step_v3(&mut self, t: f64, h: f64) -> Result<(), FmuError> {
        let Fns::V3(f) = self.fns else { return Err(self.precondition(Call::DoStep3, "not an FMI 3.0 instance")) };
        match self.v3.clock {
            None => self.do_step3(f, t, h),
            Some((clock, interval)) => self.activate(f, clock, interval, t, h),
        }
    }

    #[inline]
    fn do_step3(&mut self, f: Fns3, t: f64, h: f64) -> Result<(), FmuError> {
        let (mut event, mut terminate, mut early, mut last) = (0u8, 0u8, 0u8, f64::NAN);
        // SAFETY: the FFI contract; the four outputs are writable locals (bytes for the fmi3Booleans, read
        // as != 0 below).
        let r = self.array_call(Call::DoStep3, 0, 0, |c| unsafe {
            (f.do_step)(c, t, h, true, &mut event, &mut terminate, &mut early, &mut last)
        });
        self.v3.terminate = terminate != 0;
        self.v3.last_time = last;
        match r {
            Ok(()) if (event | terminate | early) == 0 => Ok(()),
            Ok(()) => Err(self.step_flags(event != 0, terminate != 0)),
            Err(e) => Err(e),
        }
    }

    /// fmi3DoStep returned OK with a flag raised: the request to terminate comes out as a Discard with
    /// [`Self::wants_to_terminate`] true (what FMI 2.0 says with fmi2Discard and fmi2Terminated), the
    /// others as errors (this importer enables neither Event Mode nor early return).
    #[cold]
    #[inline(never)]
    fn step_flags(&mut self, event: bool, terminate: bool) -> FmuError {
        let (status, message) = if terminate {
            (Status::Discard, "fmi3DoStep returned terminateSimulation = true".to_owned())
        } else if event {
            (
                Status::Error,
                "eventHandlingNeeded = true, but the instance has no Event Mode (eventModeUsed = false)".into(),
            )
        } else {
            (Status::Error, format!("earlyReturn = true at {}, but earlyReturnAllowed = false", self.v3.last_time))
        };
        let mut log = self.sink.take();
        log.push(LogMessage { status: "Error", category: "harness".into(), message });
        FmuError::Call(Box::new(CallError { label: self.sink.label.clone(), call: Call::DoStep3.name(), status, log }))
    }

    /// Scheduled Execution's step: the input clock ticks at `t`; its partition computes one interval.
    #[inline]
    fn activate(&mut self, f: Fns3, clock: u32, interval: f64, t: f64, h: f64) -> Result<(), FmuError> {
        // The clock's interval is the step the FMU computes: another communication step would run it at
        // the wrong rate. 1e-9 relative allows for the decimal rendering of the interval.
        if (h - interval).abs() > 1e-9 * interval {
            return Err(self.precondition(
                Call::ActivateModelPartition,
                &format!("the communication step {h} s is not the input clock's interval {interval} s"),
            ));
        }
        // SAFETY: the FFI contract; plain value arguments.
        let r = self
            .array_call(Call::ActivateModelPartition, 0, 0, |c| unsafe { (f.activate_model_partition)(c, clock, t) });
        self.v3.last_time = t + h;
        r
    }

    /// fmi2CancelStep (only meaningful after fmi2Pending, which FMI 3.0 does not have: a no-op there).
    pub fn cancel_step(&mut self) -> Result<(), FmuError> {
        match self.fns {
            Fns::V2(f) => self.plain_call(Call::CancelStep, f.cancel_step),
            Fns::V3(_) => self.live(Call::DoStep3),
        }
    }

    /// fmi2Terminate / fmi3Terminate.
    pub fn terminate(&mut self) -> Result<(), FmuError> {
        let r = match self.fns {
            Fns::V2(f) => self.plain_call(Call::Terminate, f.terminate),
            Fns::V3(f) => self.plain_call(Call::Terminate3, f.terminate),
        };
        if self.phase != Phase::Fatal {
            self.phase = Phase::Terminated;
        }
        r
    }

    /// fmi2Reset / fmi3Reset: back to the instantiated state with default values.
    pub fn reset(&mut self) -> Result<(), FmuError> {
        let r = match self.fns {
            Fns::V2(f) => self.plain_call(Call::Reset, f.reset),
            Fns::V3(f) => self.plain_call(Call::Reset3, f.reset),
        };
        if self.phase != Phase::Fatal {
            self.phase = Phase::Instantiated;
        }
        r
    }

    /// fmi2GetReal / fmi3GetFloat64. `vrs` and `values` must have the same length.
    #[inline(always)]
    pub fn get_real(&mut self, vrs: &[u32], values: &mut [f64]) -> Result<(), FmuError> {
        let (n, m, p, v) = (vrs.len(), values.len(), vrs.as_ptr(), values.as_mut_ptr());
        if let Fns::V2(f) = &self.fns {
            let get = f.get_real;
            // SAFETY: the FFI contract; `vrs` and `values` both hold n elements (array_call checks n == m
            // before calling), the FMU reads the one and writes the other.
            return self.array_call(Call::GetReal, n, m, |c| unsafe { get(c, p, n, v) });
        }
        self.get_float64(vrs, values)
    }

    #[inline(never)]
    fn get_float64(&mut self, vrs: &[u32], values: &mut [f64]) -> Result<(), FmuError> {
        let (n, m, p, v) = (vrs.len(), values.len(), vrs.as_ptr(), values.as_mut_ptr());
        let Fns::V3(f) = &self.fns else {
            return Err(self.precondition(Call::GetFloat64, "not an FMI 3.0 instance"));
        };
        let get = f.get_float64;
        // SAFETY: as for FMI 2.0; fmi3GetFloat64 also takes the number of values (one per scalar).
        self.array_call(Call::GetFloat64, n, m, |c| unsafe { get(c, p, n, v, n) })
    }

    /// fmi2SetReal / fmi3SetFloat64.
    #[inline(always)]
    pub fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), FmuError> {
        let (n, m, p, v) = (vrs.len(), values.len(), vrs.as_ptr(), values.as_ptr());
        if let Fns::V2(f) = &self.fns {
            let set = f.set_real;
            // SAFETY: the FFI contract; `vrs` and `values` both hold n elements (checked by array_call
            // before calling), both only read.
            return self.array_call(Call::SetReal, n, m, |c| unsafe { set(c, p, n, v) });
        }
        self.set_float64(vrs, values)
    }

    #[inline(never)]
    fn set_float64(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), FmuError> {
        let (n, m, p, v) = (vrs.len(), values.len(), vrs.as_ptr(), values.as_ptr());
        let Fns::V3(f) = &self.fns else {
            return Err(self.precondition(Call::SetFloat64, "not an FMI 3.0 instance"));
        };
        let set = f.set_float64;
        // SAFETY: as for FMI 2.0; fmi3SetFloat64 also takes the number of values (one per scalar).
        self.array_call(Call::SetFloat64, n, m, |c| unsafe { set(c, p, n, v, n) })
    }

    /// Whether any of `vrs` is an Enumeration (FMI 3.0 reads and writes those with the Int64 functions).
    fn any_enumeration(&self, vrs: &[u32]) -> bool {
        let e = &self.fmu.inner.enum_vrs;
        !e.is_empty() && vrs.iter().any(|v| e.binary_search(v).is_ok())
    }

    /// fmi2GetInteger (also for Enumeration variables); FMI 3.0: fmi3GetInt32, and fmi3GetInt64 for
    /// the Enumerations among `vrs`.
    #[inline]
    pub fn get_integer(&mut self, vrs: &[u32], values: &mut [i32]) -> Result<(), FmuError> {
        let (n, m, p, v) = (vrs.len(), values.len(), vrs.as_ptr(), values.as_mut_ptr());
        match self.fns {
            // SAFETY: the FFI contract; both arrays hold n elements (checked by array_call), the FMU reads
            // the one and writes the other.
            Fns::V2(f) => self.array_call(Call::GetInteger, n, m, |c| unsafe { (f.get_integer)(c, p, n, v) }),
            Fns::V3(f) if !self.any_enumeration(vrs) => self.array_call(Call::GetInt32, n, m, |c| {
                // SAFETY: as for FMI 2.0.
                unsafe { (f.get_int32)(c, p, n, v, n) }
            }),
            Fns::V3(f) => {
                if n != m {
                    return Err(self.precondition(Call::GetInt64, "value references and values differ in length"));
                }
                for (vr, out) in vrs.iter().zip(values.iter_mut()) {
                    if self.any_enumeration(std::slice::from_ref(vr)) {
                        let mut x = 0i64;
                        // SAFETY: the FFI contract; one value reference and one writable i64.
                        self.array_call(Call::GetInt64, 1, 1, |c| unsafe { (f.get_int64)(c, vr, 1, &mut x, 1) })?;
                        *out = i32::try_from(x).map_err(|_| {
                            self.precondition(Call::GetInt64, &format!("Enumeration value {x} does not fit an i32"))
                        })?;
                    } else {
                        // SAFETY: the FFI contract; one value reference and one writable i32.
                        self.array_call(Call::GetInt32, 1, 1, |c| unsafe { (f.get_int32)(c, vr, 1, out, 1) })?;
                    }
                }
                Ok(())
            }
        }
    }

    /// fmi2SetInteger (also for Enumeration variables); FMI 3.0: fmi3SetInt32, and fmi3SetInt64 for
    /// the Enumerations among `vrs`.
    #[inline]
    pub fn set_integer(&mut self, vrs: &[u32], values: &[i32]) -> Result<(), FmuError> {
        let (n, m, p, v) = (vrs.len(), values.len(), vrs.as_ptr(), values.as_ptr());
        match self.fns {
            // SAFETY: the FFI contract; both arrays hold n elements (checked by array_call), both only read.
            Fns::V2(f) => self.array_call(Call::SetInteger, n, m, |c| unsafe { (f.set_integer)(c, p, n, v) }),
            Fns::V3(f) if !self.any_enumeration(vrs) => self.array_call(Call::SetInt32, n, m, |c| {
                // SAFETY: as for FMI 2.0.
                unsafe { (f.set_int32)(c, p, n, v, n) }
            }),
            Fns::V3(f) => {
                if n != m {
                    return Err(self.precondition(Call::SetInt64, "value references and values differ in length"));
                }
                for (vr, x) in vrs.iter().zip(values) {
                    if self.any_enumeration(std::slice::from_ref(vr)) {
                        let wide = *x as i64;
                        // SAFETY: the FFI contract; one value reference and one i64, both only read.
                        self.array_call(Call::SetInt64, 1, 1, |c| unsafe { (f.set_int64)(c, vr, 1, &wide, 1) })?;
                    } else {
                        // SAFETY: the FFI contract; one value reference and one i32, both only read.
                        self.array_call(Call::SetInt32, 1, 1, |c| unsafe { (f.set_int32)(c, vr, 1, x, 1) })?;
                    }
                }
                Ok(())
            }
        }
    }

    /// fmi2GetBoolean / fmi3GetBoolean; values as fmi2Boolean (0 = false, 1 = true).
    #[inline]
    pub fn get_boolean(&mut self, vrs: &[u32], values: &mut [i32]) -> Result<(), FmuError> {
        let (n, m, p) = (vrs.len(), values.len(), vrs.as_ptr());
        match self.fns {
            Fns::V2(f) => {
                let v = values.as_mut_ptr();
                // SAFETY: the FFI contract; both arrays hold n elements (checked by array_call), the FMU
                // reads the one and writes the other.
                self.array_call(Call::GetBoolean, n, m, |c| unsafe { (f.get_boolean)(c, p, n, v) })
            }
            Fns::V3(f) => {
                // fmi3Boolean is one byte: read into bytes, then widen.
                let mut bytes = vec![0u8; n];
                let b = bytes.as_mut_ptr();
                // SAFETY: the FFI contract; `vrs` and `bytes` both hold n elements, `bytes` writable.
                self.array_call(Call::GetBoolean3, n, m, |c| unsafe { (f.get_boolean)(c, p, n, b, n) })?;
                for (o, x) in values.iter_mut().zip(&bytes) {
                    *o = (*x != 0) as i32;
                }
                Ok(())
            }
        }
    }

    /// fmi2SetBoolean / fmi3SetBoolean; values as fmi2Boolean (0 or 1).
    #[inline]
    pub fn set_boolean(&mut self, vrs: &[u32], values: &[i32]) -> Result<(), FmuError> {
        let (n, m, p) = (vrs.len(), values.len(), vrs.as_ptr());
        match self.fns {
            Fns::V2(f) => {
                let v = values.as_ptr();
                // SAFETY: the FFI contract; both arrays hold n elements (checked by array_call), both only
                // read.
                self.array_call(Call::SetBoolean, n, m, |c| unsafe { (f.set_boolean)(c, p, n, v) })
            }
            Fns::V3(f) => {
                let bytes: Vec<u8> = values.iter().map(|x| (*x != 0) as u8).collect();
                let b = bytes.as_ptr();
                // SAFETY: the FFI contract; `vrs` holds n elements and `bytes` m, equal (checked by
                // array_call); both only read.
                self.array_call(Call::SetBoolean3, n, m, |c| unsafe { (f.set_boolean)(c, p, n, b, n) })
            }
        }
    }

    /// Set one value of any supported type.
    pub fn set_value(&mut self, vr: u32, value: super::Value) -> Result<(), FmuError> {
        match value {
            super::Value::Real(v) => self.set_real(&[vr], &[v]),
            super::Value::Integer(v) => self.set_integer(&[vr], &[v]),
            super::Value::Boolean(v) => self.set_boolean(&[vr], &[v as i32]),
        }
    }

    /// Read one value of the given type.
    pub fn get_value(&mut self, vr: u32, ty: super::VarType) -> Result<super::Value, FmuError> {
        use super::{Value, VarType};
        match ty {
            VarType::Real => {
                let mut v = [0.0];
                self.get_real(&[vr], &mut v).map(|_| Value::Real(v[0]))
            }
            VarType::Integer | VarType::Enumeration => {
                let mut v = [0];
                self.get_integer(&[vr], &mut v).map(|_| Value::Integer(v[0]))
            }
            VarType::Boolean => {
                let mut v = [0];
                self.get_boolean(&[vr], &mut v).map(|_| Value::Boolean(v[0] != 0))
            }
            VarType::String => Err(self.precondition(Call::GetString, "String variables are not supported")),
        }
    }

    /// fmi2GetRealStatus(fmi2LastSuccessfulTime), after fmi2DoStep returned fmi2Discard; FMI 3.0: the
    /// lastSuccessfulTime of the last step.
    pub fn last_successful_time(&mut self) -> Result<f64, FmuError> {
        let Fns::V2(f) = self.fns else {
            self.live(Call::DoStep3)?;
            return Ok(self.v3.last_time);
        };
        let mut t = f64::NAN;
        // SAFETY: the FFI contract; `t` is a writable f64 for the one value.
        self.array_call(Call::GetRealStatus, 0, 0, |c| unsafe {
            (f.get_real_status)(c, b::fmi2StatusKind_fmi2LastSuccessfulTime, &mut t)
        })
        .map(|_| t)
    }

    /// fmi2GetBooleanStatus(fmi2Terminated): the slave asks to end the simulation (after Discard);
    /// FMI 3.0: the terminateSimulation of the last step.
    pub fn wants_to_terminate(&mut self) -> Result<bool, FmuError> {
        let Fns::V2(f) = self.fns else {
            return Ok(self.v3.terminate);
        };
        let mut v: b::fmi2Boolean = 0;
        // SAFETY: the FFI contract; `v` is a writable fmi2Boolean for the one value.
        self.array_call(Call::GetBooleanStatus, 0, 0, |c| unsafe {
            (f.get_boolean_status)(c, b::fmi2StatusKind_fmi2Terminated, &mut v)
        })
        .map(|_| v != 0)
    }

    fn require_state_capability(&self, call: Call) -> Result<(), FmuError> {
        self.live(call)?;
        if self.fmu.can_get_and_set_fmu_state() {
            Ok(())
        } else {
            Err(self.precondition(call, "not called: the FMU does not declare canGetAndSetFMUstate"))
        }
    }

    /// The state functions of this instance's version: (get, set, free) and their calls.
    #[allow(clippy::type_complexity)]
    fn state_fns(
        &self,
    ) -> (
        (Call, unsafe extern "C" fn(*mut c_void, *mut *mut c_void) -> u32),
        (Call, unsafe extern "C" fn(*mut c_void, *mut c_void) -> u32),
        (Call, unsafe extern "C" fn(*mut c_void, *mut *mut c_void) -> u32),
    ) {
        match self.fns {
            Fns::V2(f) => (
                (Call::GetFmuState, f.get_fmu_state),
                (Call::SetFmuState, f.set_fmu_state),
                (Call::FreeFmuState, f.free_fmu_state),
            ),
            Fns::V3(f) => (
                (Call::GetFmuState3, f.get_fmu_state),
                (Call::SetFmuState3, f.set_fmu_state),
                (Call::FreeFmuState3, f.free_fmu_state),
            ),
        }
    }

    /// fmi2GetFMUstate / fmi3GetFMUState into a new state.
    pub fn get_fmu_state(&mut self) -> Result<FmuState, FmuError> {
        let ((call, get), _, _) = self.state_fns();
        self.require_state_capability(call)?;
        let mut p: *mut c_void = std::ptr::null_mut();
        // SAFETY: the FFI contract; `p` is a writable state pointer, NULL so that the FMU allocates a new
        // state.
        self.array_call(call, 0, 0, |c| unsafe { get(c, &mut p) })?;
        if p.is_null() {
            return Err(self.precondition(call, "the FMU returned a NULL state"));
        }
        self.states.push(p);
        Ok(FmuState { ptr: p })
    }

    /// fmi2SetFMUstate / fmi3SetFMUState from a state taken from this instance.
    pub fn set_fmu_state(&mut self, state: &FmuState) -> Result<(), FmuError> {
        let (_, (call, set), _) = self.state_fns();
        self.require_state_capability(call)?;
        if !self.states.contains(&state.ptr) {
            return Err(self.precondition(call, "the state does not belong to this instance"));
        }
        let p = state.ptr;
        // SAFETY: the FFI contract; `p` is a state this instance's FMU made and has not freed (it is in
        // `self.states`, checked above).
        self.array_call(call, 0, 0, |c| unsafe { set(c, p) })
    }

    /// fmi2FreeFMUstate / fmi3FreeFMUState.
    pub fn free_fmu_state(&mut self, state: FmuState) -> Result<(), FmuError> {
        let (_, _, (call, free)) = self.state_fns();
        let Some(i) = self.states.iter().position(|p| *p == state.ptr) else {
            return Err(self.precondition(call, "the state does not belong to this instance"));
        };
        let mut p = self.states.swap_remove(i);
        // SAFETY: the FFI contract; `p` is a state of this instance, taken out of `self.states` above so
        // that it is freed once.
        self.array_call(call, 0, 0, |c| unsafe { free(c, &mut p) })
    }
}

/// The instantiate call of the FMU's version and interface, under the crash guard: (instance or NULL,
/// the FMI 2.0 callbacks it holds, the call made). `names` are the instance name, GUID or
/// instantiationToken and resource location, live C strings; `env` the instance's boxed [`LogSink`].
fn instantiate(
    fns: Fns,
    interface: Option<Interface>,
    names: [*const std::ffi::c_char; 3],
    env: *mut c_void,
    logging_on: bool,
    slot: &CallSlot,
) -> (*mut c_void, Option<Box<b::fmi2CallbackFunctions>>, Call) {
    let [c_name, c_guid, c_res] = names;
    match fns {
        Fns::V2(f) => {
            let callbacks = Box::new(b::fmi2CallbackFunctions {
                logger: Some(logger::harness_fmu_logger),
                allocateMemory: Some(libc::calloc),
                freeMemory: Some(libc::free),
                stepFinished: None,
                componentEnvironment: env,
            });
            slot.enter(1, Call::Instantiate);
            // SAFETY: the library's fmi2Instantiate (FMI 2.0 signature); live C strings, and callbacks
            // that outlive the component (boxed and owned by the Instance, or dropped here if it
            // returns NULL).
            let comp = unsafe {
                (f.instantiate)(
                    c_name,
                    b::fmi2Type_fmi2CoSimulation,
                    c_guid,
                    c_res,
                    &*callbacks,
                    0,
                    logging_on as b::fmi2Boolean,
                )
            };
            (comp, Some(callbacks), Call::Instantiate)
        }
        Fns::V3(f) if interface == Some(Interface::ScheduledExecution) => {
            let call = Call::InstantiateScheduledExecution;
            slot.enter(1, call);
            // SAFETY: the library's fmi3InstantiateScheduledExecution (FMI 3.0 signature); live C
            // strings, the boxed sink as instanceEnvironment (it outlives the instance), a logger that
            // never unwinds, and no preemption callbacks (NULL: the harness never preempts).
            let comp = unsafe {
                (f.instantiate_scheduled_execution)(
                    c_name,
                    c_guid,
                    c_res,
                    false,
                    logging_on,
                    env,
                    Some(logger::fmi3_log_message),
                    std::ptr::null(),
                    std::ptr::null(),
                    std::ptr::null(),
                )
            };
            (comp, None, call)
        }
        Fns::V3(f) => {
            let call = Call::InstantiateCoSimulation;
            slot.enter(1, call);
            // SAFETY: the library's fmi3InstantiateCoSimulation (FMI 3.0 signature); live C strings,
            // the boxed sink as instanceEnvironment, a logger that never unwinds; no Event Mode, no
            // early return, no intermediate variables (so no intermediate-update callback).
            let comp = unsafe {
                (f.instantiate_co_simulation)(
                    c_name,
                    c_guid,
                    c_res,
                    false,
                    logging_on,
                    false,
                    false,
                    std::ptr::null(),
                    0,
                    env,
                    Some(logger::fmi3_log_message),
                    std::ptr::null(),
                )
            };
            (comp, None, call)
        }
    }
}

impl std::fmt::Debug for Instance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Instance").field("label", &self.sink.label).field("phase", &self.phase).finish_non_exhaustive()
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        let (terminate, terminate_fn, free_instance, free_instance_fn) = match self.fns {
            Fns::V2(f) => (Call::Terminate, f.terminate, Call::FreeInstance, f.free_instance),
            Fns::V3(f) => (Call::Terminate3, f.terminate, Call::FreeInstance3, f.free_instance),
        };
        let (_, _, (free_state, free_state_fn)) = self.state_fns();
        if self.phase != Phase::Fatal {
            if self.phase == Phase::Running {
                self.enter(terminate);
                // SAFETY: the FFI contract (not Fatal: checked above); no other argument.
                let _ = unsafe { terminate_fn(self.comp) };
                self.slot.leave();
            }
            for mut p in std::mem::take(&mut self.states) {
                self.enter(free_state);
                // SAFETY: the FFI contract (not Fatal); `p` is a live state of this instance, each freed once
                // (taken out of `self.states`).
                let _ = unsafe { free_state_fn(self.comp, &mut p) };
                self.slot.leave();
            }
        }
        self.enter(free_instance);
        // SAFETY: the FFI contract: the component is live and freed exactly once, here (also after a Fatal
        // status, the one call the standards still allow); sink and callbacks are dropped after it.
        unsafe { free_instance_fn(self.comp) };
        self.slot.leave();
        guard::release(self.slot);
    }
}
