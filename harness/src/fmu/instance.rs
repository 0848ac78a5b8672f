//! One FMI 2.0 Co-Simulation instance.
//!
//! Every `unsafe` block here is a call through one of the FMU's function pointers, and they share one
//! argument (called "the FFI contract" below): `fns` holds the library's fmi2* symbols with their FMI 2.0
//! C signatures (checked present by `bind_all`, typed by the `fmi` crate's bindings) and the library stays
//! loaded while any instance lives (`fmu` keeps it); `comp` is the non-NULL component fmi2Instantiate
//! returned, used through `&mut self` only (so by one thread at a time) and freed exactly once, in Drop;
//! no call follows an fmi2Fatal ([`Instance::live`]); every pointer passed is valid for what the function
//! reads or writes. What the FMU itself does with them is its side of FMI 2.0, which no importer can check.
use std::ffi::CString;

use fmi::fmi2::binding as b;

use super::guard::{self, Call, CallSlot};
use super::logger::{self, LogMessage, LogSink};
use super::{CallError, Fmu, FmuError, Status};

/// A saved FMU state (fmi2GetFMUstate); freed by [`Instance::free_fmu_state`] or when the
/// instance is dropped.
#[derive(Debug)]
pub struct FmuState {
    ptr: b::fmi2FMUstate,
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
    fns: super::Fns,
    comp: b::fmi2Component,
    slot: &'static CallSlot,
    seq: u64,
    phase: Phase,
    states: Vec<b::fmi2FMUstate>,
    // Must outlive the component: the FMU holds pointers to both.
    sink: Box<LogSink>,
    _callbacks: Box<b::fmi2CallbackFunctions>,
    name: String,
    fmu: Fmu,
    /// The call that put the instance in [`Phase::Fatal`] and what it returned (for the refusals).
    fatal: Option<(Call, Status)>,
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
        let callbacks = Box::new(b::fmi2CallbackFunctions {
            logger: Some(logger::harness_fmu_logger),
            allocateMemory: Some(libc::calloc),
            freeMemory: Some(libc::free),
            stepFinished: None,
            componentEnvironment: &*sink as *const LogSink as *mut std::ffi::c_void,
        });
        let slot = guard::acquire(&label, inner.options.call_timeout);
        slot.enter(1, Call::Instantiate);
        // SAFETY: the library's fmi2Instantiate (FMI 2.0 signature); live C strings, and callbacks that
        // outlive the component (boxed and owned by the Instance, or dropped here if it returns NULL).
        let comp = unsafe {
            (fns.instantiate)(
                c_name.as_ptr(),
                b::fmi2Type_fmi2CoSimulation,
                c_guid.as_ptr(),
                c_res.as_ptr(),
                &*callbacks,
                0,
                inner.options.logging_on as b::fmi2Boolean,
            )
        };
        slot.leave();
        if comp.is_null() {
            guard::release(slot);
            return Err(FmuError::Instantiate {
                file,
                instance: name.to_owned(),
                guid: inner.guid.clone(),
                log: sink.take(),
            });
        }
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

    /// fmi2SetupExperiment.
    pub fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start_time: f64,
        stop_time: Option<f64>,
    ) -> Result<(), FmuError> {
        self.live(Call::SetupExperiment)?;
        self.enter(Call::SetupExperiment);
        // SAFETY: the FFI contract (module documentation); plain value arguments.
        let s = unsafe {
            (self.fns.setup_experiment)(
                self.comp,
                tolerance.is_some() as b::fmi2Boolean,
                tolerance.unwrap_or(0.0),
                start_time,
                stop_time.is_some() as b::fmi2Boolean,
                stop_time.unwrap_or(0.0),
            )
        };
        self.check(Call::SetupExperiment, s)
    }

    /// fmi2EnterInitializationMode.
    pub fn enter_initialization_mode(&mut self) -> Result<(), FmuError> {
        self.live(Call::EnterInitializationMode)?;
        self.enter(Call::EnterInitializationMode);
        // SAFETY: the FFI contract (module documentation); no other argument.
        let s = unsafe { (self.fns.enter_initialization_mode)(self.comp) };
        // From here on fmi2Terminate is due before freeing, even if this call failed.
        self.phase = Phase::Running;
        self.check(Call::EnterInitializationMode, s)
    }

    /// fmi2ExitInitializationMode.
    pub fn exit_initialization_mode(&mut self) -> Result<(), FmuError> {
        self.live(Call::ExitInitializationMode)?;
        self.enter(Call::ExitInitializationMode);
        // SAFETY: the FFI contract (module documentation); no other argument.
        let s = unsafe { (self.fns.exit_initialization_mode)(self.comp) };
        self.check(Call::ExitInitializationMode, s)
    }

    /// fmi2DoStep(t, h, noSetFMUStatePriorToCurrentPoint = true).
    #[inline]
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), FmuError> {
        self.live(Call::DoStep)?;
        self.enter(Call::DoStep);
        // SAFETY: the FFI contract (module documentation); plain value arguments.
        let s = unsafe { (self.fns.do_step)(self.comp, t, h, 1) };
        self.check(Call::DoStep, s)
    }

    /// fmi2CancelStep (only meaningful after fmi2Pending).
    pub fn cancel_step(&mut self) -> Result<(), FmuError> {
        self.live(Call::CancelStep)?;
        self.enter(Call::CancelStep);
        // SAFETY: the FFI contract (module documentation); no other argument.
        let s = unsafe { (self.fns.cancel_step)(self.comp) };
        self.check(Call::CancelStep, s)
    }

    /// fmi2Terminate.
    pub fn terminate(&mut self) -> Result<(), FmuError> {
        self.live(Call::Terminate)?;
        self.enter(Call::Terminate);
        // SAFETY: the FFI contract (module documentation); no other argument.
        let s = unsafe { (self.fns.terminate)(self.comp) };
        self.phase = Phase::Terminated;
        self.check(Call::Terminate, s)
    }

    /// fmi2Reset: back to the instantiated state with default values.
    pub fn reset(&mut self) -> Result<(), FmuError> {
        self.live(Call::Reset)?;
        self.enter(Call::Reset);
        // SAFETY: the FFI contract (module documentation); no other argument.
        let s = unsafe { (self.fns.reset)(self.comp) };
        self.phase = Phase::Instantiated;
        self.check(Call::Reset, s)
    }

    /// fmi2GetReal. `vrs` and `values` must have the same length.
    #[inline]
    pub fn get_real(&mut self, vrs: &[u32], values: &mut [f64]) -> Result<(), FmuError> {
        self.live(Call::GetReal)?;
        if vrs.len() != values.len() {
            return Err(self.precondition(Call::GetReal, "value references and values differ in length"));
        }
        self.enter(Call::GetReal);
        // SAFETY: the FFI contract; `vrs` and `values` both hold vrs.len() elements (checked above), the
        // FMU reads the one and writes the other.
        let s = unsafe { (self.fns.get_real)(self.comp, vrs.as_ptr(), vrs.len(), values.as_mut_ptr()) };
        self.check(Call::GetReal, s)
    }

    /// fmi2SetReal.
    #[inline]
    pub fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), FmuError> {
        self.live(Call::SetReal)?;
        if vrs.len() != values.len() {
            return Err(self.precondition(Call::SetReal, "value references and values differ in length"));
        }
        self.enter(Call::SetReal);
        // SAFETY: the FFI contract; `vrs` and `values` both hold vrs.len() elements (checked above), both
        // only read.
        let s = unsafe { (self.fns.set_real)(self.comp, vrs.as_ptr(), vrs.len(), values.as_ptr()) };
        self.check(Call::SetReal, s)
    }

    /// fmi2GetInteger (also for Enumeration variables).
    #[inline]
    pub fn get_integer(&mut self, vrs: &[u32], values: &mut [i32]) -> Result<(), FmuError> {
        self.live(Call::GetInteger)?;
        if vrs.len() != values.len() {
            return Err(self.precondition(Call::GetInteger, "value references and values differ in length"));
        }
        self.enter(Call::GetInteger);
        // SAFETY: the FFI contract; `vrs` and `values` both hold vrs.len() elements (checked above), the
        // FMU reads the one and writes the other.
        let s = unsafe { (self.fns.get_integer)(self.comp, vrs.as_ptr(), vrs.len(), values.as_mut_ptr()) };
        self.check(Call::GetInteger, s)
    }

    /// fmi2SetInteger (also for Enumeration variables).
    #[inline]
    pub fn set_integer(&mut self, vrs: &[u32], values: &[i32]) -> Result<(), FmuError> {
        self.live(Call::SetInteger)?;
        if vrs.len() != values.len() {
            return Err(self.precondition(Call::SetInteger, "value references and values differ in length"));
        }
        self.enter(Call::SetInteger);
        // SAFETY: the FFI contract; `vrs` and `values` both hold vrs.len() elements (checked above), both
        // only read.
        let s = unsafe { (self.fns.set_integer)(self.comp, vrs.as_ptr(), vrs.len(), values.as_ptr()) };
        self.check(Call::SetInteger, s)
    }

    /// fmi2GetBoolean; values are fmi2Boolean (0 = false, anything else = true).
    #[inline]
    pub fn get_boolean(&mut self, vrs: &[u32], values: &mut [i32]) -> Result<(), FmuError> {
        self.live(Call::GetBoolean)?;
        if vrs.len() != values.len() {
            return Err(self.precondition(Call::GetBoolean, "value references and values differ in length"));
        }
        self.enter(Call::GetBoolean);
        // SAFETY: the FFI contract; `vrs` and `values` both hold vrs.len() elements (checked above), the
        // FMU reads the one and writes the other.
        let s = unsafe { (self.fns.get_boolean)(self.comp, vrs.as_ptr(), vrs.len(), values.as_mut_ptr()) };
        self.check(Call::GetBoolean, s)
    }

    /// fmi2SetBoolean; values are fmi2Boolean (0 or 1).
    #[inline]
    pub fn set_boolean(&mut self, vrs: &[u32], values: &[i32]) -> Result<(), FmuError> {
        self.live(Call::SetBoolean)?;
        if vrs.len() != values.len() {
            return Err(self.precondition(Call::SetBoolean, "value references and values differ in length"));
        }
        self.enter(Call::SetBoolean);
        // SAFETY: the FFI contract; `vrs` and `values` both hold vrs.len() elements (checked above), both
        // only read.
        let s = unsafe { (self.fns.set_boolean)(self.comp, vrs.as_ptr(), vrs.len(), values.as_ptr()) };
        self.check(Call::SetBoolean, s)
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

    /// fmi2GetRealStatus(fmi2LastSuccessfulTime), after fmi2DoStep returned fmi2Discard.
    pub fn last_successful_time(&mut self) -> Result<f64, FmuError> {
        self.live(Call::GetRealStatus)?;
        let mut t = f64::NAN;
        self.enter(Call::GetRealStatus);
        // SAFETY: the FFI contract; `t` is a writable f64 for the one value.
        let s = unsafe { (self.fns.get_real_status)(self.comp, b::fmi2StatusKind_fmi2LastSuccessfulTime, &mut t) };
        self.check(Call::GetRealStatus, s).map(|_| t)
    }

    /// fmi2GetBooleanStatus(fmi2Terminated): the slave asks to end the simulation (after Discard).
    pub fn wants_to_terminate(&mut self) -> Result<bool, FmuError> {
        self.live(Call::GetBooleanStatus)?;
        let mut v: b::fmi2Boolean = 0;
        self.enter(Call::GetBooleanStatus);
        // SAFETY: the FFI contract; `v` is a writable fmi2Boolean for the one value.
        let s = unsafe { (self.fns.get_boolean_status)(self.comp, b::fmi2StatusKind_fmi2Terminated, &mut v) };
        self.check(Call::GetBooleanStatus, s).map(|_| v != 0)
    }

    fn require_state_capability(&self, call: Call) -> Result<(), FmuError> {
        self.live(call)?;
        if self.fmu.can_get_and_set_fmu_state() {
            Ok(())
        } else {
            Err(self.precondition(call, "not called: the FMU does not declare canGetAndSetFMUstate"))
        }
    }

    /// fmi2GetFMUstate into a new state.
    pub fn get_fmu_state(&mut self) -> Result<FmuState, FmuError> {
        self.require_state_capability(Call::GetFmuState)?;
        let mut p: b::fmi2FMUstate = std::ptr::null_mut();
        self.enter(Call::GetFmuState);
        // SAFETY: the FFI contract; `p` is a writable fmi2FMUstate, NULL so that the FMU allocates a new state.
        let s = unsafe { (self.fns.get_fmu_state)(self.comp, &mut p) };
        self.check(Call::GetFmuState, s)?;
        if p.is_null() {
            return Err(self.precondition(Call::GetFmuState, "the FMU returned a NULL state"));
        }
        self.states.push(p);
        Ok(FmuState { ptr: p })
    }

    /// fmi2SetFMUstate from a state taken from this instance.
    pub fn set_fmu_state(&mut self, state: &FmuState) -> Result<(), FmuError> {
        self.require_state_capability(Call::SetFmuState)?;
        if !self.states.contains(&state.ptr) {
            return Err(self.precondition(Call::SetFmuState, "the state does not belong to this instance"));
        }
        self.enter(Call::SetFmuState);
        // SAFETY: the FFI contract; `state.ptr` is a state this instance's FMU made and has not freed
        // (it is in `self.states`, checked above).
        let s = unsafe { (self.fns.set_fmu_state)(self.comp, state.ptr) };
        self.check(Call::SetFmuState, s)
    }

    /// fmi2FreeFMUstate.
    pub fn free_fmu_state(&mut self, state: FmuState) -> Result<(), FmuError> {
        let Some(i) = self.states.iter().position(|p| *p == state.ptr) else {
            return Err(self.precondition(Call::FreeFmuState, "the state does not belong to this instance"));
        };
        let mut p = self.states.swap_remove(i);
        self.live(Call::FreeFmuState)?;
        self.enter(Call::FreeFmuState);
        // SAFETY: the FFI contract; `p` is a state of this instance, taken out of `self.states` above so
        // that it is freed once.
        let s = unsafe { (self.fns.free_fmu_state)(self.comp, &mut p) };
        self.check(Call::FreeFmuState, s)
    }
}

impl std::fmt::Debug for Instance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Instance").field("label", &self.sink.label).field("phase", &self.phase).finish_non_exhaustive()
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        if self.phase != Phase::Fatal {
            if self.phase == Phase::Running {
                self.enter(Call::Terminate);
                // SAFETY: the FFI contract (not Fatal: checked above); no other argument.
                let _ = unsafe { (self.fns.terminate)(self.comp) };
                self.slot.leave();
            }
            for mut p in std::mem::take(&mut self.states) {
                self.enter(Call::FreeFmuState);
                // SAFETY: the FFI contract (not Fatal); `p` is a live state of this instance, each freed once
                // (taken out of `self.states`).
                let _ = unsafe { (self.fns.free_fmu_state)(self.comp, &mut p) };
                self.slot.leave();
            }
        }
        self.enter(Call::FreeInstance);
        // SAFETY: the FFI contract: the component is live and freed exactly once, here (also after
        // fmi2Fatal, the one call FMI 2.0 still allows); sink and callbacks are dropped after it.
        unsafe { (self.fns.free_instance)(self.comp) };
        self.slot.leave();
        guard::release(self.slot);
    }
}
