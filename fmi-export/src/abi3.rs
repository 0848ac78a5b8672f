//! The FMI 3.0 C functions (Co-Simulation without Event Mode, and Scheduled Execution), generic over a
//! [`Model`]. `export_fmu!` emits their `#[no_mangle]` shims next to the FMI 2.0 ones: FMI 2.0 and 3.0
//! name every function differently, so one library serves both standards.
//!
//! An FMI 3.0 instance is the same [`Instance`] as an FMI 2.0 one, with its own state masks
//! ([`crate::state::v3`]) and logger; everything the two standards do alike (the guard and panic
//! boundary, get/set with their checks and hot path, FMU states, the step) is the code of [`crate::abi`].
//! Every `pub unsafe fn` here has the contract "FMI 3.0 arguments": `c` is NULL or an instance this
//! library's fmi3Instantiate* returned and fmi3FreeInstance has not freed, used by one thread at a time and
//! not re-entered from the logger; every other pointer is NULL or valid as the FMI 3.0 function of that
//! name defines it.
use crate::abi::{self, guard, Api, Instance, Request, Sink};
use crate::model::{Model, VarType};
use crate::state::{self as st, v3, Func};
use crate::types::*;
use crate::xml3::{Interface, TIME_VR};
use std::ffi::CStr;
use std::os::raw::c_char;
use std::path::PathBuf;

pub fn get_version() -> *const c_char {
    c"3.0".as_ptr()
}

/// A resourcePath (FMI 3.0: a native path ending in a separator, or NULL) as an existing directory.
///
/// # Safety
/// `path` is NULL or a NUL-terminated C string.
unsafe fn resource_path(path: fmi3String) -> Option<PathBuf> {
    if path.is_null() {
        return None;
    }
    // SAFETY: non-NULL, so a C string (this function's contract).
    let s = unsafe { CStr::from_ptr(path) }.to_str().ok()?;
    let p = PathBuf::from(s);
    p.is_dir().then_some(p)
}

/// The instantiationToken check: it is the table's GUID, as the FMI 2.0 `guid` is.
///
/// # Safety
/// `token` is NULL or a NUL-terminated C string.
unsafe fn check_token<M: Model>(token: fmi3String) -> Result<(), String> {
    // SAFETY: a non-NULL token is a C string (this function's contract).
    let given = if token.is_null() { None } else { unsafe { CStr::from_ptr(token) }.to_str().ok() };
    if given != Some(M::INFO.guid) {
        return Err(format!("instantiationToken mismatch: got {:?}, this binary is {}", given, M::INFO.guid));
    }
    Ok(())
}

fn request(api: Api, func: &'static str, logging_on: fmi3Boolean) -> Request {
    Request { api, func, standard: "FMI 3.0", logging_on: logging_on != 0 }
}

/// fmi3InstantiateCoSimulation. Event Mode is refused (eventModeUsed must be false: these FMUs have no
/// events and say hasEventMode="false"); earlyReturnAllowed is accepted and never used (no step returns
/// early); no variable has intermediate access, so requiredIntermediateVariables must be empty.
///
/// # Safety
/// FMI 3.0 arguments.
#[allow(clippy::too_many_arguments)]
pub unsafe fn instantiate_co_simulation<M: Model>(
    instance_name: fmi3String,
    token: fmi3String,
    resource: fmi3String,
    _visible: fmi3Boolean,
    logging_on: fmi3Boolean,
    event_mode_used: fmi3Boolean,
    _early_return_allowed: fmi3Boolean,
    _required: *const fmi3ValueReference,
    n_required: usize,
    env: fmi3InstanceEnvironment,
    log: fmi3LogMessageCallback,
    _intermediate_update: fmi3IntermediateUpdateCallback,
) -> fmi3Instance {
    let req = request(Api::Fmi3Cs, "fmi3InstantiateCoSimulation", logging_on);
    // SAFETY: the strings are NULL or C strings alive for this call (the caller's FMI 3.0 contract); the
    // sink holds the importer's logMessage and environment.
    unsafe {
        abi::instantiate_with::<M>(req, instance_name, Sink::Fmi3(log, env), || {
            check_token::<M>(token)?;
            if event_mode_used != 0 {
                return Err(format!(
                    "eventModeUsed = true is not supported: {} has no Event Mode (hasEventMode=\"false\")",
                    M::INFO.model_identifier
                ));
            }
            if n_required > 0 {
                return Err("requiredIntermediateVariables must be empty: this FMU has no intermediate update".into());
            }
            Ok(resource_path(resource))
        })
    }
}

/// fmi3InstantiateScheduledExecution, for a model with [`Model::SCHEDULED`]. Its one model partition
/// never preempts anything, so the preemption callbacks are not called.
///
/// # Safety
/// FMI 3.0 arguments.
#[allow(clippy::too_many_arguments)]
pub unsafe fn instantiate_scheduled_execution<M: Model>(
    instance_name: fmi3String,
    token: fmi3String,
    resource: fmi3String,
    _visible: fmi3Boolean,
    logging_on: fmi3Boolean,
    env: fmi3InstanceEnvironment,
    log: fmi3LogMessageCallback,
    _clock_update: fmi3ClockUpdateCallback,
    _lock: fmi3LockPreemptionCallback,
    _unlock: fmi3UnlockPreemptionCallback,
) -> fmi3Instance {
    let req = request(Api::Fmi3Se, "fmi3InstantiateScheduledExecution", logging_on);
    // SAFETY: as in instantiate_co_simulation.
    unsafe {
        abi::instantiate_with::<M>(req, instance_name, Sink::Fmi3(log, env), || {
            check_token::<M>(token)?;
            if M::SCHEDULED.is_none() {
                return Err(format!("{} has no Scheduled Execution interface", M::INFO.model_identifier));
            }
            Ok(resource_path(resource))
        })
    }
}

/// fmi3InstantiateModelExchange: NULL, with the reason logged.
///
/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn instantiate_model_exchange<M: Model>(
    instance_name: fmi3String,
    logging_on: fmi3Boolean,
    env: fmi3InstanceEnvironment,
    log: fmi3LogMessageCallback,
) -> fmi3Instance {
    let req = request(Api::Fmi3Cs, "fmi3InstantiateModelExchange", logging_on);
    // SAFETY: as in instantiate_co_simulation.
    unsafe {
        abi::instantiate_with::<M>(req, instance_name, Sink::Fmi3(log, env), || {
            Err(format!(
                "{} supports Co-Simulation and Scheduled Execution, not Model Exchange",
                M::INFO.model_identifier
            ))
        })
    }
}

/// Runs `body` on the instance behind `c` after the checks of `func` (the FMI 2.0 guard).
///
/// # Safety
/// `c` is NULL or a live instance of this library (FMI 3.0 arguments).
#[inline(always)]
unsafe fn with<M: Model>(c: fmi3Instance, func: Func, body: impl FnOnce(&mut Instance<M>) -> fmi2Status) -> fmi3Status {
    // SAFETY: this function's contract is guard's.
    unsafe { guard::<M>(c, func, body) }.into()
}

/// A function these FMUs do not implement: fmi3Error with a message naming it (after the state check,
/// so a call in a state the standard forbids is told so).
///
/// # Safety
/// `c` is NULL or a live instance (FMI 3.0 arguments).
pub unsafe fn unsupported<M: Model>(c: fmi3Instance, func: Func) -> fmi3Status {
    // SAFETY: as this function's contract says.
    unsafe { abi::unsupported::<M>(c, func) }.into()
}

/// A function refused with `why`.
///
/// # Safety
/// `c` is NULL or a live instance (FMI 3.0 arguments).
pub unsafe fn refuse<M: Model>(c: fmi3Instance, func: Func, why: &str) -> fmi3Status {
    // SAFETY: as this function's contract says.
    unsafe { with::<M>(c, func, |inst| inst.error(func, why)) }
}

/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn set_debug_logging<M: Model>(
    c: fmi3Instance,
    logging_on: fmi3Boolean,
    n: usize,
    categories: *const fmi3String,
) -> fmi3Status {
    // SAFETY: fmi3SetDebugLogging's arguments are those of fmi2SetDebugLogging.
    unsafe { abi::set_debug_logging_as::<M>(c, v3::SET_DEBUG_LOGGING, logging_on != 0, n, categories) }.into()
}

/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn enter_initialization_mode<M: Model>(
    c: fmi3Instance,
    _tolerance_defined: fmi3Boolean,
    _tolerance: f64,
    start_time: f64,
    stop_time_defined: fmi3Boolean,
    stop_time: f64,
) -> fmi3Status {
    let func = v3::ENTER_INITIALIZATION_MODE;
    let stop = (stop_time_defined != 0).then_some(stop_time);
    // SAFETY: `c` as with requires (FMI 3.0 arguments).
    unsafe {
        with::<M>(c, func, |inst| {
            let s = inst.setup(func, start_time, stop);
            if s == fmi2Status::OK {
                inst.set_state(st::INITIALIZATION_MODE);
            }
            s
        })
    }
}

/// Step Mode for Co-Simulation (no Event Mode), Clock Activation Mode for Scheduled Execution.
///
/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn exit_initialization_mode<M: Model>(c: fmi3Instance) -> fmi3Status {
    let func = v3::EXIT_INITIALIZATION_MODE;
    // SAFETY: `c` as with requires (FMI 3.0 arguments).
    unsafe {
        with::<M>(c, func, |inst| {
            let next = if inst.api == Api::Fmi3Se { st::CLOCK_ACTIVATION_MODE } else { v3::STEP_MODE };
            inst.exit_initialization(func, next)
        })
    }
}

/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn terminate<M: Model>(c: fmi3Instance) -> fmi3Status {
    // SAFETY: `c` as with requires (FMI 3.0 arguments).
    unsafe {
        with::<M>(c, v3::TERMINATE, |inst| {
            inst.set_state(st::TERMINATED);
            fmi2Status::OK
        })
    }
}

/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn reset<M: Model>(c: fmi3Instance) -> fmi3Status {
    // SAFETY: `c` as with requires (FMI 3.0 arguments).
    unsafe { with::<M>(c, v3::RESET, |inst| inst.reset()) }
}

/// fmi3GetFloat64: the table's Reals and `time` (value reference [`TIME_VR`]).
///
/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn get_float64<M: Model>(c: fmi3Instance, vr: *const u32, nvr: usize, v: *mut f64, nv: usize) -> fmi3Status {
    // SAFETY: fmi3GetFloat64's arguments with nValues = nvr are fmi2GetReal's.
    if nv == nvr && unsafe { abi::hot_get_real::<M>(c, vr, nvr, v) }.is_some() {
        return fmi3Status::OK;
    }
    // SAFETY: FMI 3.0 arguments of fmi3GetFloat64, as get_values requires.
    unsafe {
        abi::get_values::<M, f64>(c, v3::GET_FLOAT64, VarType::Real, (vr, nvr, nv), v, |inst, r| {
            // A table that uses TIME_VR itself wins (its FMI 3.0 description is refused by check_table3).
            if r == TIME_VR && M::INFO.variable(r, VarType::Real).is_none() {
                Ok(inst.time())
            } else {
                abi::real_of(&inst.model, r)
            }
        })
    }
    .into()
}

/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn set_float64<M: Model>(
    c: fmi3Instance,
    vr: *const u32,
    nvr: usize,
    v: *const f64,
    nv: usize,
) -> fmi3Status {
    // SAFETY: fmi3SetFloat64's arguments with nValues = nvr are fmi2SetReal's.
    if nv == nvr && unsafe { abi::hot_set_real::<M>(c, vr, nvr, v) }.is_some() {
        return fmi3Status::OK;
    }
    // SAFETY: FMI 3.0 arguments of fmi3SetFloat64, as set_values requires.
    unsafe { abi::set_values::<M, f64>(c, v3::SET_FLOAT64, VarType::Real, (vr, nvr, nv), v, |x| x) }.into()
}

/// fmi3GetInt32: the table's Integers (Enumerations travel as Int64 in FMI 3.0).
///
/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn get_int32<M: Model>(c: fmi3Instance, vr: *const u32, nvr: usize, v: *mut i32, nv: usize) -> fmi3Status {
    // SAFETY: FMI 3.0 arguments of fmi3GetInt32, as get_values requires.
    unsafe {
        abi::get_values::<M, i32>(c, v3::GET_INT32, VarType::Integer, (vr, nvr, nv), v, |inst, r| {
            Ok(inst.model.get_integer(r))
        })
    }
    .into()
}

/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn set_int32<M: Model>(c: fmi3Instance, vr: *const u32, nvr: usize, v: *const i32, nv: usize) -> fmi3Status {
    // SAFETY: FMI 3.0 arguments of fmi3SetInt32, as set_values requires.
    unsafe { abi::set_values::<M, i32>(c, v3::SET_INT32, VarType::Integer, (vr, nvr, nv), v, |x| x as f64) }.into()
}

/// Any Enumeration: the Int64 functions serve every enumeration type (FMI 3.0 section 2.4.7.4).
const ENUMERATION: VarType = VarType::Enumeration("");

/// fmi3GetInt64: the table's Enumerations.
///
/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn get_int64<M: Model>(c: fmi3Instance, vr: *const u32, nvr: usize, v: *mut i64, nv: usize) -> fmi3Status {
    // SAFETY: FMI 3.0 arguments of fmi3GetInt64, as get_values requires.
    unsafe {
        abi::get_values::<M, i64>(c, v3::GET_INT64, ENUMERATION, (vr, nvr, nv), v, |inst, r| {
            Ok(inst.model.get_integer(r) as i64)
        })
    }
    .into()
}

/// fmi3SetInt64 of an Enumeration: an item of its type (checked), which fits an i32 like every item.
///
/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn set_int64<M: Model>(c: fmi3Instance, vr: *const u32, nvr: usize, v: *const i64, nv: usize) -> fmi3Status {
    // SAFETY: FMI 3.0 arguments of fmi3SetInt64, as set_values requires.
    unsafe { abi::set_values::<M, i64>(c, v3::SET_INT64, ENUMERATION, (vr, nvr, nv), v, |x| x as f64) }.into()
}

/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn get_boolean<M: Model>(c: fmi3Instance, vr: *const u32, nvr: usize, v: *mut u8, nv: usize) -> fmi3Status {
    // SAFETY: FMI 3.0 arguments of fmi3GetBoolean (C bool, one byte), as get_values requires.
    unsafe {
        abi::get_values::<M, u8>(c, v3::GET_BOOLEAN, VarType::Boolean, (vr, nvr, nv), v, |inst, r| {
            Ok(inst.model.get_boolean(r) as u8)
        })
    }
    .into()
}

/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn set_boolean<M: Model>(
    c: fmi3Instance,
    vr: *const u32,
    nvr: usize,
    v: *const u8,
    nv: usize,
) -> fmi3Status {
    // SAFETY: FMI 3.0 arguments of fmi3SetBoolean, read as bytes (never as Rust bools), as set_values
    // requires.
    unsafe {
        abi::set_values::<M, u8>(c, v3::SET_BOOLEAN, VarType::Boolean, (vr, nvr, nv), v, |x| (x != 0) as u8 as f64)
    }
    .into()
}

/// Get or set of a type without variables in these models: only the empty call succeeds.
///
/// # Safety
/// FMI 3.0 arguments; `has_values` says whether the values pointer is non-NULL.
pub unsafe fn none_of<M: Model>(
    c: fmi3Instance,
    func: Func,
    type_name: &str,
    vr: *const u32,
    nvr: usize,
    nv: usize,
    has_values: bool,
) -> fmi3Status {
    // SAFETY: FMI 3.0 arguments, as no_variables requires.
    unsafe { abi::no_variables::<M>(c, func, type_name, (vr, nvr, nv), has_values) }.into()
}

/// fmi3DoStep: a co-simulation step as fmi2DoStep takes it, with FMI 3.0's outputs. No events, no early
/// return, no request to terminate; lastSuccessfulTime is the FMU's time after the call.
///
/// # Safety
/// FMI 3.0 arguments.
#[allow(clippy::too_many_arguments)]
pub unsafe fn do_step<M: Model>(
    c: fmi3Instance,
    t: f64,
    h: f64,
    _no_set_prior: fmi3Boolean,
    event_handling_needed: *mut fmi3Boolean,
    terminate_simulation: *mut fmi3Boolean,
    early_return: *mut fmi3Boolean,
    last_successful_time: *mut f64,
) -> fmi3Status {
    let func = v3::DO_STEP;
    // SAFETY: `c` as with requires; the four output pointers are checked non-NULL before they are
    // written, and then point to the importer's variables (fmi3DoStep's contract).
    unsafe {
        with::<M>(c, func, |inst| {
            if event_handling_needed.is_null()
                || terminate_simulation.is_null()
                || early_return.is_null()
                || last_successful_time.is_null()
            {
                return inst.error(
                    func,
                    "eventHandlingNeeded, terminateSimulation, earlyReturn or lastSuccessfulTime is NULL",
                );
            }
            let status = inst.step(func, t, h);
            *event_handling_needed = FMI3_FALSE;
            *terminate_simulation = FMI3_FALSE;
            *early_return = FMI3_FALSE;
            *last_successful_time = inst.time();
            status
        })
    }
}

/// fmi3ActivateModelPartition: the input clock ticked at `t`, one control update of the clock's
/// interval (what one fmi3DoStep of that size computes). Outputs are readable afterwards.
///
/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn activate_model_partition<M: Model>(c: fmi3Instance, clock: fmi3ValueReference, t: f64) -> fmi3Status {
    let func = v3::ACTIVATE_MODEL_PARTITION;
    // SAFETY: `c` as with requires (FMI 3.0 arguments).
    unsafe {
        with::<M>(c, func, |inst| match M::SCHEDULED {
            Some(k) if k.vr == clock => inst.activate(func, t, k.interval),
            Some(k) => {
                inst.error(func, format!("clockReference {clock} is not the input clock '{}' ({})", k.name, k.vr))
            }
            None => inst.error(func, "this model has no model partition"),
        })
    }
}

/// fmi3GetIntervalDecimal of the input clock: its constant interval, fmi3IntervalUnchanged (the value is
/// the modelDescription's intervalDecimal and never changes).
///
/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn get_interval_decimal<M: Model>(
    c: fmi3Instance,
    vr: *const u32,
    nvr: usize,
    intervals: *mut f64,
    qualifiers: *mut fmi3IntervalQualifier,
) -> fmi3Status {
    let func = v3::GET_INTERVAL_DECIMAL;
    // SAFETY: `c` as with requires; with nvr > 0 the three arrays are checked non-NULL and hold nvr
    // elements each (fmi3GetIntervalDecimal's contract), so the reads and writes at i < nvr are in bounds.
    unsafe {
        with::<M>(c, func, |inst| {
            if nvr > 0 && (vr.is_null() || intervals.is_null() || qualifiers.is_null()) {
                return inst.error(func, format!("nValueReferences = {nvr} but an array is NULL"));
            }
            for i in 0..nvr {
                let r = *vr.add(i);
                match M::SCHEDULED {
                    Some(k) if k.vr == r => {
                        *intervals.add(i) = k.interval;
                        *qualifiers.add(i) = fmi3IntervalQualifier::Unchanged;
                    }
                    _ => return inst.error(func, format!("value reference {r} is not a clock of this FMU")),
                }
            }
            fmi2Status::OK
        })
    }
}

// FMU states: FMI 2.0's functions under FMI 3.0's names and masks (the same snapshot format).

/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn get_fmu_state<M: Model>(c: fmi3Instance, s: *mut fmi3FMUState) -> fmi3Status {
    // SAFETY: fmi3GetFMUState's contract is fmi2GetFMUstate's.
    unsafe { abi::get_fmu_state_as::<M>(c, v3::GET_FMU_STATE, s) }.into()
}

/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn set_fmu_state<M: Model>(c: fmi3Instance, s: fmi3FMUState) -> fmi3Status {
    // SAFETY: fmi3SetFMUState's contract is fmi2SetFMUstate's.
    unsafe { abi::set_fmu_state_as::<M>(c, v3::SET_FMU_STATE, s) }.into()
}

/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn free_fmu_state<M: Model>(c: fmi3Instance, s: *mut fmi3FMUState) -> fmi3Status {
    // SAFETY: fmi3FreeFMUState's contract is fmi2FreeFMUstate's.
    unsafe { abi::free_fmu_state_as::<M>(c, v3::FREE_FMU_STATE, s) }.into()
}

/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn serialized_fmu_state_size<M: Model>(c: fmi3Instance, s: fmi3FMUState, size: *mut usize) -> fmi3Status {
    // SAFETY: fmi3SerializedFMUStateSize's contract is fmi2SerializedFMUstateSize's.
    unsafe { abi::serialized_fmu_state_size_as::<M>(c, v3::SERIALIZED_FMU_STATE_SIZE, s, size) }.into()
}

/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn serialize_fmu_state<M: Model>(c: fmi3Instance, s: fmi3FMUState, buf: *mut u8, size: usize) -> fmi3Status {
    // SAFETY: fmi3SerializeFMUState's contract is fmi2SerializeFMUstate's (bytes are bytes).
    unsafe { abi::serialize_fmu_state_as::<M>(c, v3::SERIALIZE_FMU_STATE, s, buf as *mut fmi2Byte, size) }.into()
}

/// # Safety
/// FMI 3.0 arguments.
pub unsafe fn deserialize_fmu_state<M: Model>(
    c: fmi3Instance,
    buf: *const u8,
    size: usize,
    s: *mut fmi3FMUState,
) -> fmi3Status {
    // SAFETY: fmi3DeserializeFMUState's contract is fmi2DeSerializeFMUstate's (bytes are bytes).
    unsafe { abi::deserialize_fmu_state_as::<M>(c, v3::DESERIALIZE_FMU_STATE, buf as *const fmi2Byte, size, s) }.into()
}

/// The FMI 3.0 model description of `interface` (0 Co-Simulation, 1 Scheduled Execution) with
/// start-value overrides, for `harness package`: the convention of [`abi::model_description_into`].
///
/// # Safety
/// `overrides` a C string or null; `buf` writable for `len` bytes or null with `len` 0.
pub unsafe fn model_description_into<M: Model>(
    interface: i32,
    overrides: *const c_char,
    buf: *mut c_char,
    len: usize,
) -> isize {
    // SAFETY: this function's contract is render_into's.
    unsafe {
        abi::render_into(overrides, buf, len, |text| {
            let i = Interface::from_c(interface).ok_or_else(|| format!("unknown FMI 3.0 interface {interface}"))?;
            crate::xml3::model_description3_with::<M>(i, text)
        })
    }
}

/// documentation/index.html of the FMI 3.0 `interface`, as [`abi::documentation_into`].
///
/// # Safety
/// `buf` writable for `len` bytes or null with `len` 0.
pub unsafe fn documentation_into<M: Model>(interface: i32, buf: *mut c_char, len: usize) -> isize {
    let title = Interface::from_c(interface).unwrap_or(Interface::CoSimulation).title();
    let out = std::panic::catch_unwind(|| crate::xml::documentation_html_for::<M>(title)).unwrap_or_default();
    // SAFETY: as this function's contract says.
    unsafe { abi::copy_out(&out, buf, len) };
    out.len() as isize
}
