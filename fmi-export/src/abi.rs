//! The FMI 2.0 C functions, generic over a [`Model`]. The `export_fmu!` macro emits one thin
//! `#[no_mangle] extern "C"` shim per function that forwards here. Every function:
//! 1. checks its arguments and the state machine ([`crate::state`]) before touching the model,
//! 2. runs inside `catch_unwind`: a panic becomes fmi2Fatal with a log message, never an abort,
//! 3. logs every error through the importer's logger with a "%s" format.
//!
//! The one exception is the per-step traffic of a co-simulation: fmi2GetReal/fmi2SetReal of the model's
//! plain Real inputs and outputs ([`Model::PLAIN_REALS`]) between steps (stepComplete, no call
//! tracing) are loads and stores of those fields after the same pointer, state and finiteness checks,
//! calling no model code (so nothing can panic). Anything the hot path does not accept -- an unknown
//! value reference, a NaN, a parameter, another state -- falls through to the checked path, which
//! refuses it with its message; tests/abi_hot.rs holds the two paths to the same results.
//!
//! The [`Instance`] and the `pub(crate)` functions here serve FMI 3.0 too ([`crate::abi3`]): an instance
//! knows its `Api` (for state names, type mapping and the logger), and the work both standards do alike
//! takes the calling function's [`Func`] (its name and allowed states).
//!
//! This module, [`crate::abi3`] and `export_fmu!` hold the `unsafe` code of an FMU (besides the one `unsafe` constructor
//! of [`crate::model::PlainReals`], which only `plain_reals!` calls). Every `pub unsafe fn` here has the
//! same contract, "FMI 2.0 arguments": `c` is NULL or a component this library's fmi2Instantiate returned
//! and fmi2FreeInstance has not freed, used by one thread at a time and not re-entered from the logger;
//! every other pointer is NULL or valid as the FMI 2.0 function of that name defines it (arrays of the
//! given length, C strings, an FMU state this library made). An instance of this library's
//! fmi3Instantiate* is such a component too, and FMI 3.0 arguments of the same meaning keep the contract.
use crate::model::{Causality, Model, ModelError, VarType, Variability, Variable};
use crate::state::{self as st, Func, StateSet};
use crate::types::*;
use crate::Status;
use std::ffi::{CStr, CString};
use std::os::raw::{c_char, c_void};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

const MAGIC: u64 = 0x5a45_5046_4d55_3230; // "ZEPFMU20": catches a stale or foreign pointer
const SNAPSHOT_MAGIC: &[u8; 8] = b"PZFMUST1";

/// Log categories every FMU declares (LogCategories in modelDescription.xml).
pub const LOG_CATEGORIES: [(&str, &str); 4] = [
    ("logStatusWarning", "Log messages with status fmi2Warning"),
    ("logStatusError", "Log messages with status fmi2Error (and fmi2Discard)"),
    ("logStatusFatal", "Log messages with status fmi2Fatal"),
    ("logCalls", "Log every FMI function call"),
];
const CAT_WARNING: u32 = 1 << 0;
const CAT_ERROR: u32 = 1 << 1;
const CAT_FATAL: u32 = 1 << 2;
const CAT_CALLS: u32 = 1 << 3;
const CAT_ALL: u32 = (1 << LOG_CATEGORIES.len()) - 1;
/// Without fmi2SetDebugLogging, problems are still reported (an fmi2Error without a message is a known
/// import failure); only the per-call trace waits for loggingOn.
const CAT_DEFAULT: u32 = CAT_WARNING | CAT_ERROR | CAT_FATAL;

type Logger = unsafe extern "C" fn(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);

/// Which API an instance was made through: the same Instance serves FMI 2.0 and FMI 3.0 (crate::abi3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Api {
    Fmi2,
    /// FMI 3.0 Co-Simulation (eventModeUsed = false).
    Fmi3Cs,
    /// FMI 3.0 Scheduled Execution.
    Fmi3Se,
}

impl Api {
    pub(crate) fn is_fmi3(self) -> bool {
        self != Api::Fmi2
    }
    fn describe(self, set: StateSet) -> String {
        match self {
            Api::Fmi2 => st::describe(set),
            _ => st::v3::describe(set),
        }
    }
    /// Every state an instance of this API can be in, but Fatal (which no saved state can hold).
    fn live_states(self) -> StateSet {
        match self {
            Api::Fmi2 => st::FATAL - 1,
            Api::Fmi3Cs => st::FATAL - 1 - st::STEP_IN_PROGRESS - st::STEP_CANCELED,
            Api::Fmi3Se => {
                st::INSTANTIATED | st::INITIALIZATION_MODE | st::CLOCK_ACTIVATION_MODE | st::TERMINATED | st::ERROR
            }
        }
    }
    /// May a variable of type `has` be read or written by a call for `asked`? FMI 2.0 passes
    /// Enumerations through the Integer functions; FMI 3.0 has Int32 for Integer and Int64 for
    /// Enumeration (asked as any Enumeration).
    fn kind_matches(self, has: VarType, asked: VarType) -> bool {
        match self {
            Api::Fmi2 => crate::model::same_kind(has, asked),
            _ => matches!((has, asked), (VarType::Enumeration(_), VarType::Enumeration(_))) || has == asked,
        }
    }
}

/// Where an instance's log messages go: the importer's FMI 2.0 logger (variadic, never NULL) or its
/// FMI 3.0 logMessage (NULL: no logging).
#[derive(Clone, Copy)]
pub(crate) enum Sink {
    Fmi2(Logger, fmi2ComponentEnvironment),
    Fmi3(fmi3LogMessageCallback, fmi3InstanceEnvironment),
}

impl Sink {
    /// # Safety
    /// The callback and environment are the importer's, as it passed them to the instantiate function.
    pub(crate) unsafe fn emit(&self, name: &CStr, status: fmi2Status, category: &CStr, msg: &str) {
        let msg = c_string(msg);
        match *self {
            // SAFETY: the importer's logger and env (this function's contract), called as FMI 2.0
            // specifies; "%s" consumes exactly the one C string passed after it, and every pointer is a
            // live NUL-terminated string.
            Sink::Fmi2(logger, env) => unsafe {
                logger(env, name.as_ptr(), status, category.as_ptr(), c"%s".as_ptr(), msg.as_ptr())
            },
            // SAFETY: the importer's logMessage and environment (this function's contract), called with
            // live NUL-terminated strings as FMI 3.0 specifies.
            Sink::Fmi3(Some(log), env) => unsafe { log(env, status.into(), category.as_ptr(), msg.as_ptr()) },
            Sink::Fmi3(None, _) => {}
        }
    }
}

/// Everything the FMU keeps between calls besides the model itself.
#[derive(Clone, Copy, serde::Serialize, serde::Deserialize)]
struct Clock {
    state: StateSet,
    time: f64,
    start_time: f64,
    stop_time: Option<f64>,
    /// FMI 3.0 Scheduled Execution: the time of the last fmi3ActivateModelPartition. Absent from FMI 2.0
    /// states, whose serialized form is unchanged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    last_activation: Option<f64>,
}

impl Clock {
    fn new() -> Self {
        Clock { state: st::INSTANTIATED, time: 0.0, start_time: 0.0, stop_time: None, last_activation: None }
    }
}

pub struct Instance<M: Model> {
    magic: u64,
    pub(crate) model: M,
    /// The just-instantiated model (start values applied): fmi2Reset restores it.
    pristine: M,
    clock: Clock,
    name: CString,
    sink: Sink,
    pub(crate) api: Api,
    categories: u32,
    /// value reference -> index into `M::INFO.variables` (vrs are small, dense integers).
    index: Vec<u32>,
    /// The hot path ([`Model::PLAIN_REALS`]): value reference -> byte offset of the f64 field in `M`,
    /// NO_SLOT if none. `plain_set` holds only the plain inputs (unbounded Real inputs), which may be
    /// set in stepComplete; `plain_get` the inputs and the outputs.
    plain_set: Vec<u32>,
    plain_get: Vec<u32>,
}

pub(crate) const NO_SLOT: u32 = u32::MAX;

/// The slot tables of [`Instance`] from `M::PLAIN_REALS`, and every entry that had to be left out
/// (which [`crate::check_plain_reals`] reports): unknown or non-Real value references, duplicates,
/// and offsets outside `M` or misaligned (impossible with `plain_reals!`, checked all the same since
/// the hot path stores through them).
pub(crate) fn plain_tables<M: Model>() -> (Vec<u32>, Vec<u32>, Vec<String>) {
    let entries = M::PLAIN_REALS.entries();
    let max = entries.iter().map(|&(vr, _)| vr as usize + 1).max().unwrap_or(0);
    let (mut set, mut get) = (vec![NO_SLOT; max], vec![NO_SLOT; max]);
    let mut problems = Vec::new();
    for &(vr, off) in entries {
        let Some(v) = M::INFO.variable(vr, VarType::Real) else {
            problems.push(format!("plain real {vr}: no Real variable with this value reference"));
            continue;
        };
        if off + std::mem::size_of::<f64>() > std::mem::size_of::<M>()
            || !off.is_multiple_of(std::mem::align_of::<f64>())
        {
            problems.push(format!("plain real '{}': offset {off} is not an f64 inside the model", v.name));
            continue;
        }
        if get[vr as usize] != NO_SLOT {
            problems.push(format!("plain real '{}' listed twice", v.name));
            continue;
        }
        match v.causality {
            Causality::Input if v.min.is_none() && v.max.is_none() => {
                set[vr as usize] = off as u32;
                get[vr as usize] = off as u32;
            }
            Causality::Output => get[vr as usize] = off as u32,
            _ => problems.push(format!(
                "plain real '{}' must be an unbounded input or an output, not {:?}",
                v.name, v.causality
            )),
        }
    }
    (set, get, problems)
}

/// The f64 at byte offset `off` of `m` (no check here, this is the hot path).
///
/// # Safety
/// `off` is an offset of `M::PLAIN_REALS` (an entry of [`plain_tables`], not `NO_SLOT`): by the
/// contract of [`crate::model::PlainReals::new_unchecked`] an inline `f64` field of `M`.
#[inline(always)]
pub(crate) unsafe fn plain_read<M: Model>(m: &M, off: u32) -> f64 {
    debug_assert!(
        off as usize + 8 <= std::mem::size_of::<M>() && (off as usize).is_multiple_of(std::mem::align_of::<f64>())
    );
    // SAFETY: by this function's contract `off` is the offset of an f64 field of `M`, so the pointer is
    // in bounds of `*m`, aligned, and points to an initialised f64 that `&M` lets us read.
    unsafe { *((m as *const M as *const u8).add(off as usize) as *const f64) }
}

/// Stores `value` at byte offset `off` of `m`.
///
/// # Safety
/// As [`plain_read`].
#[inline(always)]
pub(crate) unsafe fn plain_write<M: Model>(m: &mut M, off: u32, value: f64) {
    debug_assert!(
        off as usize + 8 <= std::mem::size_of::<M>() && (off as usize).is_multiple_of(std::mem::align_of::<f64>())
    );
    // SAFETY: as in plain_read the target is an f64 field of `*m`; `&mut M` is the only reference to it,
    // and any bit pattern is a valid f64, so the store keeps `*m` valid.
    unsafe { *((m as *mut M as *mut u8).add(off as usize) as *mut f64) = value };
}

/// A saved FMU state (fmi2GetFMUstate): the model and the clock.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
struct Snapshot<M> {
    guid: String,
    clock: Clock,
    model: M,
}

fn status_of(s: Status) -> fmi2Status {
    match s {
        Status::Ok => fmi2Status::OK,
        Status::Warning => fmi2Status::Warning,
        Status::Discard => fmi2Status::Discard,
        Status::Error => fmi2Status::Error,
        Status::Fatal => fmi2Status::Fatal,
    }
}

fn c_string(s: &str) -> CString {
    CString::new(s.replace('\0', " ")).unwrap_or_default()
}

impl<M: Model> Instance<M> {
    fn log(&self, status: fmi2Status, category: usize, msg: &str) {
        if self.categories & (1 << category) == 0 {
            return;
        }
        let cat = c_string(LOG_CATEGORIES[category].0);
        // SAFETY: the sink holds the importer's callbacks from instantiation (Instance's invariant).
        unsafe { self.sink.emit(&self.name, status, &cat, msg) };
    }

    fn fail(&mut self, status: fmi2Status, msg: &str) -> fmi2Status {
        match status {
            fmi2Status::Fatal => {
                self.clock.state = st::FATAL;
                self.log(status, 2, msg);
            }
            fmi2Status::Error => {
                self.clock.state = st::ERROR;
                self.log(status, 1, msg);
            }
            fmi2Status::Discard => self.log(status, 1, msg),
            _ => self.log(status, 0, msg),
        }
        status
    }

    #[cold]
    #[inline(never)]
    pub(crate) fn error(&mut self, func: Func, msg: impl AsRef<str>) -> fmi2Status {
        let msg = format!("{}: {}", func.name(), msg.as_ref());
        self.fail(fmi2Status::Error, &msg)
    }

    #[cold]
    #[inline(never)]
    pub(crate) fn model_error(&mut self, func: Func, e: ModelError) -> fmi2Status {
        let msg = format!("{}: {}", func.name(), e.message);
        self.fail(status_of(e.status), &msg)
    }

    fn lookup(&self, vr: fmi2ValueReference, ty: VarType) -> Option<&'static Variable> {
        let i = *self.index.get(vr as usize)?;
        let vars: &'static [Variable] = M::INFO.variables;
        let v = vars.get(i as usize)?;
        self.api.kind_matches(v.ty, ty).then_some(v)
    }

    /// A variable a get call may read: one of the table, or FMI 3.0's independent variable `time`.
    fn readable(&self, vr: fmi2ValueReference, ty: VarType) -> bool {
        self.lookup(vr, ty).is_some() || (self.api.is_fmi3() && vr == crate::xml3::TIME_VR && ty == VarType::Real)
    }

    /// May `v` be set in the current state? (FMI 2.0 section 2.2.7, the variability/causality table.)
    fn check_settable(&self, v: &Variable) -> Result<(), String> {
        let state = self.clock.state;
        let ok = match (v.causality, v.variability) {
            (_, Variability::Constant) => false,
            (Causality::Input, _) => true,
            (Causality::Parameter, Variability::Tunable) => true,
            (Causality::Parameter, _) => state & (st::INSTANTIATED | st::INITIALIZATION_MODE) != 0,
            _ => false,
        };
        if ok {
            Ok(())
        } else if v.is_settable() {
            Err(format!(
                "variable '{}' ({:?} {:?}) cannot be set in state {}",
                v.name,
                v.variability,
                v.causality,
                self.api.describe(state)
            ))
        } else {
            Err(format!("variable '{}' is {:?} {:?}: it cannot be set", v.name, v.variability, v.causality))
        }
    }

    fn set_value(&mut self, v: &'static Variable, value: f64) -> Result<(), ModelError> {
        self.check_settable(v).map_err(ModelError::error)?;
        if !value.is_finite() {
            return Err(ModelError::error(format!("value {value} for '{}' rejected: not finite", v.name)));
        }
        if v.min.is_some_and(|m| value < m) || v.max.is_some_and(|m| value > m) {
            return Err(ModelError::error(format!(
                "value {value} for '{}' outside [{}, {}]",
                v.name,
                v.min.unwrap_or(f64::NEG_INFINITY),
                v.max.unwrap_or(f64::INFINITY)
            )));
        }
        // start_values.txt reaches here with any f64: an Integer must not be truncated silently.
        let int_like = matches!(v.ty, VarType::Integer | VarType::Enumeration(_));
        if int_like && (value.fract() != 0.0 || value < i32::MIN as f64 || value > i32::MAX as f64) {
            return Err(ModelError::error(format!("value {value} for '{}' is not a 32-bit integer", v.name)));
        }
        match v.ty {
            VarType::Real => self.model.set_real(v.vr, value),
            VarType::Integer => self.model.set_integer(v.vr, value as i32),
            VarType::Enumeration(name) => {
                let ok = M::INFO
                    .enumerations
                    .iter()
                    .find(|e| e.name == name)
                    .is_some_and(|e| e.items.iter().any(|it| it.1 as f64 == value));
                if !ok {
                    return Err(ModelError::error(format!("{value} is not an item of {name} ('{}')", v.name)));
                }
                self.model.set_integer(v.vr, value as i32)
            }
            VarType::Boolean => self.model.set_boolean(v.vr, value != 0.0),
        }
    }

    /// Apply `name = value` lines from `resources/start_values.txt` (written by `harness package
    /// --params`): so a packaged FMU carries identified parameters as its defaults.
    fn apply_start_values(&mut self, text: &str) -> Result<(), ModelError> {
        for (n, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let bad = || ModelError::error(format!("start_values.txt line {}: cannot read '{line}'", n + 1));
            let (name, value) = line.split_once('=').ok_or_else(bad)?;
            let value: f64 = match value.trim() {
                "true" => 1.0,
                "false" => 0.0,
                s => s.parse().map_err(|_| bad())?,
            };
            let v = M::INFO.by_name(name.trim()).ok_or_else(|| {
                ModelError::error(format!("start_values.txt line {}: unknown variable '{}'", n + 1, name.trim()))
            })?;
            self.set_value(v, value)?;
        }
        Ok(())
    }
}

fn build_index(vars: &[Variable]) -> Vec<u32> {
    let max = vars.iter().map(|v| v.vr).max().unwrap_or(0) as usize;
    let mut index = vec![u32::MAX; max + 1];
    for (i, v) in vars.iter().enumerate() {
        index[v.vr as usize] = i as u32;
    }
    index
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// The common prologue: pointer and state checks, the call trace, and the panic boundary.
///
/// # Safety
/// `c` is NULL or a live component of this library (the module's contract), so non-NULL it points to
/// the `Instance<M>` that fmi2Instantiate boxed (each library exports one model type `M`).
#[inline(always)]
pub(crate) unsafe fn guard<M: Model>(
    c: fmi2Component,
    func: Func,
    body: impl FnOnce(&mut Instance<M>) -> fmi2Status,
) -> fmi2Status {
    if c.is_null() {
        return fmi2Status::Error;
    }
    let p = c as *mut Instance<M>;
    // SAFETY: non-NULL, so by this function's contract a live Instance<M>. (The magic number is a
    // diagnosis for a stale or foreign pointer, not what makes the read sound.)
    if unsafe { (*p).magic } != MAGIC {
        return fmi2Status::Error;
    }
    // SAFETY: a live Instance<M>, and no other reference to it exists during this call (one thread at a
    // time, no re-entry: the module's contract).
    let inst = unsafe { &mut *p };
    if inst.clock.state & func.allowed == 0 {
        return illegal_state(inst, func);
    }
    if inst.categories & CAT_CALLS != 0 {
        log_call(inst, func);
    }
    // `inst` is not used below: each branch makes the only live reference afresh.
    // SAFETY: as for `inst`; the closure's reference ends with the closure.
    match catch_unwind(AssertUnwindSafe(|| body(unsafe { &mut *p }))) {
        Ok(s) => s,
        // SAFETY: as for `inst`; the body's reference ended when its panic unwound out of it.
        Err(payload) => panicked(unsafe { &mut *p }, func, payload),
    }
}

// The call trace and the failure paths stay out of line, so the hot path of every call is a few compares.

/// The call trace (category logCalls), out of line: inlined, its calls made every FMI function save
/// its arguments on the stack.
#[cold]
#[inline(never)]
fn log_call<M: Model>(inst: &Instance<M>, func: Func) {
    inst.log(fmi2Status::OK, 3, func.name());
}

#[cold]
#[inline(never)]
fn illegal_state<M: Model>(inst: &mut Instance<M>, func: Func) -> fmi2Status {
    let msg = format!(
        "{}: illegal call in state {} (allowed in {})",
        func.name(),
        inst.api.describe(inst.clock.state),
        inst.api.describe(func.allowed)
    );
    if inst.clock.state == st::FATAL {
        inst.log(fmi2Status::Error, 1, &msg);
        return fmi2Status::Error;
    }
    inst.fail(fmi2Status::Error, &msg)
}

#[cold]
#[inline(never)]
fn panicked<M: Model>(inst: &mut Instance<M>, func: Func, payload: Box<dyn std::any::Any + Send>) -> fmi2Status {
    let msg = format!("{}: internal error (panic: {})", func.name(), panic_message(&*payload));
    inst.fail(fmi2Status::Fatal, &msg)
}

/// Checks the `(vr, nvr, values)` triple of a get/set call.
fn arrays_ok<T>(vr: *const fmi2ValueReference, nvr: usize, values: *const T) -> bool {
    nvr == 0 || (!vr.is_null() && !values.is_null())
}

/// The value references of a get/set call as a slice (and the values pointer, unchanged).
///
/// # Safety
/// [`arrays_ok`] holds, and `vr` points to `nvr` value references that stay valid and unchanged for
/// `'a` (the FMI 2.0 contract of the call, for its duration).
unsafe fn slices<'a, T>(vr: *const fmi2ValueReference, nvr: usize, values: *const T) -> (&'a [u32], *const T) {
    if nvr == 0 {
        (&[], values)
    } else {
        // SAFETY: non-NULL (arrays_ok with nvr > 0) and nvr initialised u32s by this function's contract;
        // u32 has no invalid bit patterns and the alignment of the C array.
        (unsafe { std::slice::from_raw_parts(vr, nvr) }, values)
    }
}

/// The resources directory of a `file:` fmuResourceLocation, if it exists.
///
/// # Safety
/// `location` is NULL or a NUL-terminated C string (fmi2Instantiate's contract).
pub(crate) unsafe fn resource_dir(location: fmi2String) -> Option<PathBuf> {
    if location.is_null() {
        return None;
    }
    // SAFETY: non-NULL, so a C string by this function's contract.
    let s = unsafe { CStr::from_ptr(location) }.to_str().ok()?;
    let rest = s.strip_prefix("file://").or_else(|| s.strip_prefix("file:"))?;
    let rest = rest.strip_prefix("localhost").unwrap_or(rest);
    let path = percent_decode(rest);
    let path = PathBuf::from(path);
    path.is_dir().then_some(path)
}

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            // On bytes: slicing the &str could split a multi-byte character ("%aé") and panic.
            let hex = std::str::from_utf8(&b[i + 1..i + 3]).unwrap_or("");
            if let Ok(v) = u8::from_str_radix(hex, 16) {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

// ---------------------------------------------------------------------------------------------------------
// Common functions

pub fn get_types_platform() -> *const c_char {
    c"default".as_ptr()
}

pub fn get_version() -> *const c_char {
    c"2.0".as_ptr()
}

/// # Safety
/// Arguments as in the FMI 2.0 standard.
pub unsafe fn instantiate<M: Model>(
    instance_name: fmi2String,
    fmu_type: std::os::raw::c_int,
    guid: fmi2String,
    resource_location: fmi2String,
    functions: *const fmi2CallbackFunctions,
    _visible: fmi2Boolean,
    logging_on: fmi2Boolean,
) -> fmi2Component {
    if functions.is_null() {
        return std::ptr::null_mut();
    }
    // SAFETY: non-NULL, so it points to the importer's fmi2CallbackFunctions (FMI 2.0), a plain
    // repr(C) struct of function pointers and a pointer, copied here.
    let functions = unsafe { *functions };
    let Some(logger) = functions.logger else {
        return std::ptr::null_mut();
    };
    let sink = Sink::Fmi2(logger, functions.component_environment);
    let request = Request { api: Api::Fmi2, func: "fmi2Instantiate", standard: "FMI 2.0", logging_on: logging_on != 0 };
    // SAFETY: instanceName, guid and fmuResourceLocation are NULL or C strings alive for this call (the
    // caller's FMI 2.0 contract); the sink holds the importer's callbacks.
    unsafe {
        instantiate_with::<M>(request, instance_name, sink, || {
            check_identity::<M>(fmu_type, guid)?;
            Ok(resource_dir(resource_location))
        })
    }
}

/// What an instantiate function asks for, besides the importer's strings.
pub(crate) struct Request {
    pub api: Api,
    /// Its C name, for messages.
    pub func: &'static str,
    /// "FMI 2.0" or "FMI 3.0", for messages.
    pub standard: &'static str,
    pub logging_on: bool,
}

/// The common part of fmi2Instantiate and the fmi3Instantiate* functions, inside the panic boundary:
/// the instance name, then `check` (the importer's identity token and arguments, giving the resources
/// directory), the model, resources/start_values.txt. NULL with a message on any failure.
///
/// # Safety
/// `instance_name` is NULL or a C string alive for this call; `sink` holds the importer's callbacks;
/// `check` is safe to call given the caller's FMI arguments.
pub(crate) unsafe fn instantiate_with<M: Model>(
    req: Request,
    instance_name: fmi2String,
    sink: Sink,
    check: impl FnOnce() -> Result<Option<PathBuf>, String>,
) -> *mut c_void {
    let result = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: instanceName is NULL or a C string alive for this call, the sink the importer's (this
        // function's contract).
        let Some(name) = (unsafe { checked_instance_name::<M>(&req, instance_name, sink) }) else {
            return std::ptr::null_mut();
        };
        let report = |msg: String| {
            let msg = format!("{}: {msg}", req.func);
            // SAFETY: the importer's callbacks (this function's contract).
            unsafe { sink.emit(&name, fmi2Status::Error, c"logStatusError", &msg) };
            std::ptr::null_mut()
        };
        let resources = match check() {
            Ok(r) => r,
            Err(msg) => return report(msg),
        };
        let mut inst = match new_instance::<M>(resources.as_deref(), name.clone(), sink, req.api, req.logging_on) {
            Ok(inst) => inst,
            Err(e) => return report(e.message),
        };
        if let Some(text) = resources.and_then(|r| std::fs::read_to_string(r.join("start_values.txt")).ok()) {
            if let Err(e) = inst.apply_start_values(&text) {
                return report(e.message);
            }
            inst.pristine = inst.model.clone();
        }
        Box::into_raw(inst) as *mut c_void
    }));
    result.unwrap_or_else(|payload| {
        // A panic in the model's instantiate: NULL, and the importer is told why (never a silent NULL).
        // SAFETY: a non-NULL instanceName is a C string (this function's contract).
        let name = if instance_name.is_null() { c"?" } else { unsafe { CStr::from_ptr(instance_name) } };
        let msg = format!("{}: internal error (panic: {})", req.func, panic_message(&*payload));
        // SAFETY: the importer's callbacks (this function's contract).
        unsafe { sink.emit(name, fmi2Status::Fatal, c"logStatusFatal", &msg) };
        std::ptr::null_mut()
    })
}

/// instanceName, if the standard (FMI 2.0 section 2.1.5, FMI 3.0 section 2.3.1) accepts it: not NULL,
/// and at least one character that is not white space. Otherwise the importer is told why, and None.
///
/// # Safety
/// `instance_name` is NULL or a NUL-terminated C string; `sink` holds the importer's callbacks.
unsafe fn checked_instance_name<M: Model>(req: &Request, instance_name: fmi2String, sink: Sink) -> Option<CString> {
    // SAFETY: a non-NULL instanceName is a NUL-terminated C string (this function's contract).
    let given = (!instance_name.is_null()).then(|| unsafe { CStr::from_ptr(instance_name) });
    let problem = match given {
        None => Some("instanceName is NULL"),
        Some(n) if n.to_bytes().iter().all(|b| b.is_ascii_whitespace()) => {
            Some("instanceName is empty or only white space")
        }
        Some(_) => None,
    };
    let (Some(given), None) = (given, problem) else {
        let msg = format!(
            "{}: {}; {} requires a non-empty name for each instance of {}",
            req.func,
            problem.unwrap_or_default(),
            req.standard,
            M::INFO.model_identifier
        );
        // SAFETY: the importer's callbacks (this function's contract).
        unsafe { sink.emit(given.unwrap_or(c""), fmi2Status::Error, c"logStatusError", &msg) };
        return None;
    };
    Some(given.to_owned())
}

/// Is this binary the FMU asked for? Co-Simulation (the only interface it implements), and its GUID.
///
/// # Safety
/// `guid` is NULL or a NUL-terminated C string.
unsafe fn check_identity<M: Model>(fmu_type: std::os::raw::c_int, guid: fmi2String) -> Result<(), String> {
    if fmu_type != fmi2Type::CoSimulation as i32 {
        return Err(format!("{} supports Co-Simulation only, not Model Exchange", M::INFO.model_identifier));
    }
    // SAFETY: a non-NULL GUID is a C string (this function's contract).
    let given = if guid.is_null() { None } else { unsafe { CStr::from_ptr(guid) }.to_str().ok() };
    if given != Some(M::INFO.guid) {
        return Err(format!("GUID mismatch: got {:?}, this binary is {}", given, M::INFO.guid));
    }
    Ok(())
}

/// The model, instantiated with the FMU's resources directory, in its new Instance (the table's start
/// values; start_values.txt is the caller's next phase). The Instance logs through `sink` until it is
/// freed.
fn new_instance<M: Model>(
    resources: Option<&std::path::Path>,
    name: CString,
    sink: Sink,
    api: Api,
    logging_on: bool,
) -> Result<Box<Instance<M>>, ModelError> {
    let model = M::instantiate(resources)?;
    let (plain_set, plain_get, _) = plain_tables::<M>();
    Ok(Box::new(Instance {
        magic: MAGIC,
        pristine: model.clone(),
        model,
        clock: Clock::new(),
        name,
        sink,
        api,
        categories: if logging_on { CAT_ALL } else { CAT_DEFAULT },
        index: build_index(M::INFO.variables),
        plain_set,
        plain_get,
    }))
}

/// # Safety
/// `c` from fmi2Instantiate (or null).
pub unsafe fn free_instance<M: Model>(c: fmi2Component) {
    // SAFETY: non-NULL, `c` is a live Instance<M> that fmi2Instantiate boxed (the module's contract).
    if c.is_null() || unsafe { (*(c as *mut Instance<M>)).magic } != MAGIC {
        return;
    }
    let _ = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: the Box that fmi2Instantiate leaked with Box::into_raw, reclaimed once: after
        // fmi2FreeInstance the importer does not use `c` again (FMI 2.0).
        let mut inst = unsafe { Box::from_raw(c as *mut Instance<M>) };
        inst.magic = 0;
        drop(inst);
    }));
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn set_debug_logging<M: Model>(
    c: fmi2Component,
    logging_on: fmi2Boolean,
    n: usize,
    categories: *const fmi2String,
) -> fmi2Status {
    // SAFETY: the arguments of fmi2SetDebugLogging, as set_debug_logging_as requires.
    unsafe { set_debug_logging_as::<M>(c, st::SET_DEBUG_LOGGING, logging_on != 0, n, categories) }
}

/// fmi2SetDebugLogging and fmi3SetDebugLogging (`func`).
///
/// # Safety
/// The arguments of fmi2SetDebugLogging or fmi3SetDebugLogging (the same contract).
pub(crate) unsafe fn set_debug_logging_as<M: Model>(
    c: fmi2Component,
    func: Func,
    logging_on: bool,
    n: usize,
    categories: *const fmi2String,
) -> fmi2Status {
    // SAFETY: `c` is NULL or a live component (this function's contract), as guard requires;
    // `categories` is non-NULL where it is read and then points to `n` pointers, each NULL (refused) or a
    // C string (fmi2SetDebugLogging's contract).
    unsafe {
        guard::<M>(c, func, |inst| {
            if n == 0 {
                inst.categories = if logging_on { CAT_ALL } else { 0 };
                return fmi2Status::OK;
            }
            if categories.is_null() {
                return inst.error(func, format!("nCategories = {n} but categories is NULL"));
            }
            let cats = std::slice::from_raw_parts(categories, n);
            for &cat in cats {
                if cat.is_null() {
                    return inst.error(func, "a category is NULL");
                }
                let name = CStr::from_ptr(cat).to_string_lossy();
                // The layer's own categories, then the model's (both are in LogCategories of the XML).
                let mut all = LOG_CATEGORIES.iter().chain(M::INFO.log_categories);
                let Some(i) = all.position(|(c, _)| *c == name) else {
                    let known: Vec<&str> = LOG_CATEGORIES.iter().chain(M::INFO.log_categories).map(|c| c.0).collect();
                    return inst.error(func, format!("unknown log category '{name}' (known: {})", known.join(", ")));
                };
                let bit = 1u32.checked_shl(i as u32).unwrap_or(0);
                if logging_on {
                    inst.categories |= bit;
                } else {
                    inst.categories &= !bit;
                }
            }
            fmi2Status::OK
        })
    }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn setup_experiment<M: Model>(
    c: fmi2Component,
    _tolerance_defined: fmi2Boolean,
    _tolerance: fmi2Real,
    start_time: fmi2Real,
    stop_time_defined: fmi2Boolean,
    stop_time: fmi2Real,
) -> fmi2Status {
    let stop = (stop_time_defined != 0).then_some(stop_time);
    // SAFETY: `c` is NULL or a live component (this function's FMI 2.0 contract), as guard requires.
    unsafe { guard::<M>(c, st::SETUP_EXPERIMENT, |inst| inst.setup(st::SETUP_EXPERIMENT, start_time, stop)) }
}

impl<M: Model> Instance<M> {
    /// The experiment (fmi2SetupExperiment, the arguments of fmi3EnterInitializationMode).
    pub(crate) fn setup(&mut self, func: Func, start_time: f64, stop_time: Option<f64>) -> fmi2Status {
        if !start_time.is_finite() {
            return self.error(func, format!("startTime {start_time} is not finite"));
        }
        if let Some(stop) = stop_time.filter(|s| !(s.is_finite() && *s >= start_time)) {
            return self.error(func, format!("stopTime {stop} must be finite and >= startTime {start_time}"));
        }
        self.clock.start_time = start_time;
        self.clock.time = start_time;
        self.clock.stop_time = stop_time;
        fmi2Status::OK
    }

    /// fmi2ExitInitializationMode and fmi3ExitInitializationMode: initialise the model, then `next`.
    pub(crate) fn exit_initialization(&mut self, func: Func, next: StateSet) -> fmi2Status {
        match self.model.initialize(self.clock.start_time) {
            Ok(()) => {
                self.clock.state = next;
                fmi2Status::OK
            }
            Err(e) => {
                // A warning: initialised, with a remark.
                if matches!(e.status, Status::Ok | Status::Warning) {
                    self.clock.state = next;
                }
                self.model_error(func, e)
            }
        }
    }

    /// fmi2Reset and fmi3Reset: the model as instantiated, the clock as new.
    pub(crate) fn reset(&mut self) -> fmi2Status {
        self.model = self.pristine.clone();
        self.clock = Clock::new();
        fmi2Status::OK
    }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn enter_initialization_mode<M: Model>(c: fmi2Component) -> fmi2Status {
    // SAFETY: `c` is NULL or a live component (this function's FMI 2.0 contract), as guard requires.
    unsafe {
        guard::<M>(c, st::ENTER_INITIALIZATION_MODE, |inst| {
            inst.clock.state = st::INITIALIZATION_MODE;
            fmi2Status::OK
        })
    }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn exit_initialization_mode<M: Model>(c: fmi2Component) -> fmi2Status {
    // SAFETY: `c` is NULL or a live component (this function's FMI 2.0 contract), as guard requires.
    unsafe {
        guard::<M>(c, st::EXIT_INITIALIZATION_MODE, |inst| {
            inst.exit_initialization(st::EXIT_INITIALIZATION_MODE, st::STEP_COMPLETE)
        })
    }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn terminate<M: Model>(c: fmi2Component) -> fmi2Status {
    // SAFETY: `c` is NULL or a live component (this function's FMI 2.0 contract), as guard requires.
    unsafe {
        guard::<M>(c, st::TERMINATE, |inst| {
            inst.clock.state = st::TERMINATED;
            fmi2Status::OK
        })
    }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn reset<M: Model>(c: fmi2Component) -> fmi2Status {
    // SAFETY: `c` is NULL or a live component (this function's FMI 2.0 contract), as guard requires.
    unsafe { guard::<M>(c, st::RESET, |inst| inst.reset()) }
}

/// Get values of one type: `read` maps a variable to the C value. `n_values` is FMI 3.0's nValues
/// (FMI 2.0 passes `nvr`): with scalar variables only, it must equal `nvr`.
///
/// # Safety
/// FMI 2.0 arguments of an fmi2Get* call, or FMI 3.0 ones of an fmi3Get* call (the module's contract).
pub(crate) unsafe fn get_values<M: Model, T>(
    c: fmi2Component,
    func: Func,
    ty: VarType,
    (vr, nvr, n_values): (*const fmi2ValueReference, usize, usize),
    values: *mut T,
    read: impl Fn(&Instance<M>, u32) -> Result<T, String>,
) -> fmi2Status {
    // SAFETY: `c` is NULL or a live component (the caller's FMI contract), as guard requires; once
    // arrays_ok holds, `vr` and `values` point to `nvr` elements each (the contract of fmi2Get*, and of
    // fmi3Get* with nValues = nvr, checked), so the slice and the writes `values.add(i)`, i < nvr, are in
    // bounds.
    unsafe {
        guard::<M>(c, func, |inst| {
            if !arrays_ok(vr, nvr, values) {
                return inst.error(func, format!("nvr = {nvr} but vr or value is NULL"));
            }
            if n_values != nvr {
                return inst.error(func, scalar_message(nvr, n_values));
            }
            let (vrs, _) = slices(vr, nvr, values as *const T);
            for (i, &r) in vrs.iter().enumerate() {
                if !inst.readable(r, ty) {
                    return inst.error(func, format!("unknown value reference {r} (no {ty:?} variable)"));
                }
                match read(inst, r) {
                    Ok(v) => *values.add(i) = v,
                    Err(msg) => return inst.error(func, msg),
                }
            }
            fmi2Status::OK
        })
    }
}

/// The message for an FMI 3.0 get/set whose nValues is not nValueReferences.
fn scalar_message(nvr: usize, n_values: usize) -> String {
    format!("nValues = {n_values} but nValueReferences = {nvr}: every variable of this FMU is a scalar")
}

/// Set values of one type, converted to f64 for the common checks; `n_values` as in [`get_values`].
///
/// # Safety
/// FMI 2.0 arguments of an fmi2Set* call, or FMI 3.0 ones of an fmi3Set* call (the module's contract).
pub(crate) unsafe fn set_values<M: Model, T: Copy>(
    c: fmi2Component,
    func: Func,
    ty: VarType,
    (vr, nvr, n_values): (*const fmi2ValueReference, usize, usize),
    values: *const T,
    to_f64: impl Fn(T) -> f64,
) -> fmi2Status {
    // SAFETY: `c` is NULL or a live component (the caller's FMI contract), as guard requires; once
    // arrays_ok holds, `vr` and `values` point to `nvr` elements each (the contract of fmi2Set*, and of
    // fmi3Set* with nValues = nvr, checked), so the slice and the reads `values.add(i)`, i < nvr, are in
    // bounds.
    unsafe {
        guard::<M>(c, func, |inst| {
            if !arrays_ok(vr, nvr, values) {
                return inst.error(func, format!("nvr = {nvr} but vr or value is NULL"));
            }
            if n_values != nvr {
                return inst.error(func, scalar_message(nvr, n_values));
            }
            let (vrs, values) = slices(vr, nvr, values);
            for (i, &r) in vrs.iter().enumerate() {
                let Some(v) = inst.lookup(r, ty) else {
                    return inst.error(func, format!("unknown value reference {r} (no {ty:?} variable)"));
                };
                let value = to_f64(*values.add(i));
                // Fast path for the per-step traffic: an unbounded Real input with a finite value is
                // settable in every state that allows this call, so only the model has a say.
                let plain_input = v.causality == Causality::Input
                    && v.ty == VarType::Real
                    && v.min.is_none()
                    && v.max.is_none()
                    && value.is_finite();
                let r = if plain_input { inst.model.set_real(v.vr, value) } else { inst.set_value(v, value) };
                if let Err(e) = r {
                    return inst.model_error(func, e);
                }
            }
            fmi2Status::OK
        })
    }
}

/// The instance behind `c` when a get/set may take the hot path: a live instance between steps
/// (stepComplete) that is not tracing calls. Anything else goes the checked way.
///
/// # Safety
/// As [`guard`]; the reference must not outlive the FMI call.
#[inline(always)]
unsafe fn hot<'a, M: Model>(c: fmi2Component) -> Option<&'a mut Instance<M>> {
    if c.is_null() {
        return None;
    }
    // SAFETY: as in guard: non-NULL, so a live Instance<M> with no other reference during this call.
    let inst = unsafe { &mut *(c as *mut Instance<M>) };
    (inst.magic == MAGIC && inst.clock.state == st::STEP_COMPLETE && inst.categories & CAT_CALLS == 0).then_some(inst)
}

/// fmi2GetReal's hot path: every vr a plain real with a finite value, or None (then the checked path
/// runs and reports the problem). Reads only, so a partial pass leaves nothing behind.
///
/// # Safety
/// FMI 2.0 arguments of fmi2GetReal (the module's contract).
#[inline(always)]
pub(crate) unsafe fn hot_get_real<M: Model>(
    c: fmi2Component,
    vr: *const u32,
    nvr: usize,
    value: *mut f64,
) -> Option<()> {
    // SAFETY: this function's contract is hot's; the reference lives for this call only.
    let inst = unsafe { hot::<M>(c)? };
    if vr.is_null() || value.is_null() {
        return None;
    }
    for i in 0..nvr {
        // SAFETY: i < nvr, and fmi2GetReal's caller promises nvr elements behind the non-NULL `vr`.
        let r = unsafe { *vr.add(i) };
        let off = *inst.plain_get.get(r as usize)?;
        if off == NO_SLOT {
            return None;
        }
        // SAFETY: a slot of plain_get other than NO_SLOT is an offset of M::PLAIN_REALS (plain_tables).
        let v = unsafe { plain_read(&inst.model, off) };
        if !v.is_finite() {
            return None;
        }
        // SAFETY: i < nvr, and the caller promises nvr writable f64s behind the non-NULL `value`.
        unsafe { *value.add(i) = v };
    }
    Some(())
}

/// fmi2SetReal's hot path: every vr a plain input and every value finite (checked for all before the
/// first store, so a call the checked path must refuse changes nothing), or None.
///
/// # Safety
/// FMI 2.0 arguments of fmi2SetReal (the module's contract).
#[inline(always)]
pub(crate) unsafe fn hot_set_real<M: Model>(
    c: fmi2Component,
    vr: *const u32,
    nvr: usize,
    value: *const f64,
) -> Option<()> {
    // SAFETY: this function's contract is hot's; the reference lives for this call only.
    let inst = unsafe { hot::<M>(c)? };
    if vr.is_null() || value.is_null() {
        return None;
    }
    for i in 0..nvr {
        // SAFETY: i < nvr, and fmi2SetReal's caller promises nvr elements behind both non-NULL pointers.
        let (r, v) = unsafe { (*vr.add(i), *value.add(i)) };
        if *inst.plain_set.get(r as usize)? == NO_SLOT || !v.is_finite() {
            return None;
        }
    }
    for i in 0..nvr {
        // SAFETY: as in the loop above.
        let (r, v) = unsafe { (*vr.add(i), *value.add(i)) };
        // (checked above: never NO_SLOT here; `get` keeps a panic path out of the C ABI)
        if let Some(&off) = inst.plain_set.get(r as usize) {
            // SAFETY: a slot of plain_set other than NO_SLOT is an offset of M::PLAIN_REALS (plain_tables).
            unsafe { plain_write(&mut inst.model, off, v) };
        }
    }
    Some(())
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn get_real<M: Model>(c: fmi2Component, vr: *const u32, nvr: usize, value: *mut f64) -> fmi2Status {
    // SAFETY: the arguments of fmi2GetReal, as this function's contract says.
    if unsafe { hot_get_real::<M>(c, vr, nvr, value) }.is_some() {
        return fmi2Status::OK;
    }
    // SAFETY: as above.
    unsafe { checked_get_real::<M>(c, vr, nvr, value) }
}

/// fmi2GetReal with every check and message, out of line so that the hot path stays a leaf.
///
/// # Safety
/// FMI 2.0 arguments of fmi2GetReal (the module's contract).
#[inline(never)]
unsafe fn checked_get_real<M: Model>(c: fmi2Component, vr: *const u32, nvr: usize, value: *mut f64) -> fmi2Status {
    // SAFETY: the arguments of fmi2GetReal, as get_values requires.
    unsafe {
        get_values::<M, f64>(c, st::GET_REAL, VarType::Real, (vr, nvr, nvr), value, |inst, r| real_of(&inst.model, r))
    }
}

/// A Real of the model for a get call. Outputs are never NaN: a non-finite value is a model bug,
/// reported rather than passed on.
pub(crate) fn real_of<M: Model>(m: &M, r: u32) -> Result<f64, String> {
    let v = m.get_real(r);
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("value reference {r} evaluates to {v}"))
    }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn get_integer<M: Model>(c: fmi2Component, vr: *const u32, nvr: usize, value: *mut i32) -> fmi2Status {
    // SAFETY: the arguments of fmi2GetInteger, as get_values requires.
    unsafe {
        get_values::<M, i32>(c, st::GET_INTEGER, VarType::Integer, (vr, nvr, nvr), value, |inst, r| {
            Ok(inst.model.get_integer(r))
        })
    }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn get_boolean<M: Model>(c: fmi2Component, vr: *const u32, nvr: usize, value: *mut i32) -> fmi2Status {
    // SAFETY: the arguments of fmi2GetBoolean, as get_values requires.
    unsafe {
        get_values::<M, i32>(c, st::GET_BOOLEAN, VarType::Boolean, (vr, nvr, nvr), value, |inst, r| {
            Ok(inst.model.get_boolean(r) as i32)
        })
    }
}

/// No String variables: only the empty call succeeds.
///
/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn get_string<M: Model>(c: fmi2Component, vr: *const u32, nvr: usize, value: *mut fmi2String) -> fmi2Status {
    // SAFETY: the arguments of fmi2GetString, as strings requires (it only reads the vr array).
    unsafe { no_variables::<M>(c, st::GET_STRING, "String", (vr, nvr, nvr), !value.is_null()) }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn set_string<M: Model>(
    c: fmi2Component,
    vr: *const u32,
    nvr: usize,
    value: *const fmi2String,
) -> fmi2Status {
    // SAFETY: the arguments of fmi2SetString, as strings requires.
    unsafe { no_variables::<M>(c, st::SET_STRING, "String", (vr, nvr, nvr), !value.is_null()) }
}

/// A get or set of a type the model has no variables of (FMI 2.0 String; FMI 3.0 String, Float32,
/// the small and unsigned integers, Binary): only the empty call succeeds. `has_values`: the values
/// pointer is not NULL (it is not read).
///
/// # Safety
/// `c` NULL or a live component; `vr` NULL or `nvr` value references (the module's contract).
pub(crate) unsafe fn no_variables<M: Model>(
    c: fmi2Component,
    func: Func,
    type_name: &str,
    (vr, nvr, n_values): (*const u32, usize, usize),
    has_values: bool,
) -> fmi2Status {
    // SAFETY: `c` as guard requires; once arrays_ok holds, `vr` points to `nvr` value references, as
    // slices requires (this function's contract).
    unsafe {
        guard::<M>(c, func, |inst| {
            let values: *const u8 = if has_values { std::ptr::NonNull::dangling().as_ptr() } else { std::ptr::null() };
            if !arrays_ok(vr, nvr, values) {
                return inst.error(func, format!("nvr = {nvr} but vr or value is NULL"));
            }
            if n_values != nvr {
                return inst.error(func, scalar_message(nvr, n_values));
            }
            match slices(vr, nvr, values).0.first() {
                None => fmi2Status::OK,
                Some(r) => {
                    inst.error(func, format!("unknown value reference {r} (this model has no {type_name} variables)"))
                }
            }
        })
    }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn set_real<M: Model>(c: fmi2Component, vr: *const u32, nvr: usize, value: *const f64) -> fmi2Status {
    // SAFETY: the arguments of fmi2SetReal, as this function's contract says.
    if unsafe { hot_set_real::<M>(c, vr, nvr, value) }.is_some() {
        return fmi2Status::OK;
    }
    // SAFETY: as above.
    unsafe { checked_set_real::<M>(c, vr, nvr, value) }
}

/// fmi2SetReal with every check and message, out of line so that the hot path stays a leaf.
///
/// # Safety
/// FMI 2.0 arguments of fmi2SetReal (the module's contract).
#[inline(never)]
unsafe fn checked_set_real<M: Model>(c: fmi2Component, vr: *const u32, nvr: usize, value: *const f64) -> fmi2Status {
    // SAFETY: the arguments of fmi2SetReal, as set_values requires.
    unsafe { set_values::<M, f64>(c, st::SET_REAL, VarType::Real, (vr, nvr, nvr), value, |v| v) }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn set_integer<M: Model>(c: fmi2Component, vr: *const u32, nvr: usize, value: *const i32) -> fmi2Status {
    // SAFETY: the arguments of fmi2SetInteger, as set_values requires.
    unsafe { set_values::<M, i32>(c, st::SET_INTEGER, VarType::Integer, (vr, nvr, nvr), value, |v| v as f64) }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn set_boolean<M: Model>(c: fmi2Component, vr: *const u32, nvr: usize, value: *const i32) -> fmi2Status {
    // SAFETY: the arguments of fmi2SetBoolean, as set_values requires.
    unsafe {
        set_values::<M, i32>(c, st::SET_BOOLEAN, VarType::Boolean, (vr, nvr, nvr), value, |v| (v != 0) as i32 as f64)
    }
}

// ---------------------------------------------------------------------------------------------------------
// FMU state

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn get_fmu_state<M: Model>(c: fmi2Component, state: *mut fmi2FMUstate) -> fmi2Status {
    // SAFETY: the arguments of fmi2GetFMUstate, as get_fmu_state_as requires.
    unsafe { get_fmu_state_as::<M>(c, st::GET_FMU_STATE, state) }
}

/// fmi2GetFMUstate and its FMI 3.0 twin (`func`).
///
/// # Safety
/// The arguments of fmi2GetFMUstate (FMI 3.0's twin has the same contract).
pub(crate) unsafe fn get_fmu_state_as<M: Model>(c: fmi2Component, func: Func, state: *mut fmi2FMUstate) -> fmi2Status {
    // SAFETY: `c` as guard requires. `state` is non-NULL where it is used, so it points to the caller's
    // fmi2FMUstate, which is NULL or a Box<Snapshot<M>> this library handed out and has not freed
    // (fmi2GetFMUstate's contract): overwriting that snapshot in place drops the old one and keeps it valid.
    unsafe {
        guard::<M>(c, func, |inst| {
            if state.is_null() {
                return inst.error(func, "FMUstate pointer is NULL");
            }
            let snap = Snapshot { guid: M::INFO.guid.to_string(), clock: inst.clock, model: inst.model.clone() };
            if (*state).is_null() {
                *state = Box::into_raw(Box::new(snap)) as fmi2FMUstate;
            } else {
                // Overwrite the caller's earlier snapshot in place, as the standard allows.
                *((*state) as *mut Snapshot<M>) = snap;
            }
            fmi2Status::OK
        })
    }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn set_fmu_state<M: Model>(c: fmi2Component, state: fmi2FMUstate) -> fmi2Status {
    // SAFETY: the arguments of fmi2SetFMUstate, as set_fmu_state_as requires.
    unsafe { set_fmu_state_as::<M>(c, st::SET_FMU_STATE, state) }
}

/// fmi2SetFMUstate and its FMI 3.0 twin (`func`).
///
/// # Safety
/// The arguments of fmi2SetFMUstate (FMI 3.0's twin has the same contract).
pub(crate) unsafe fn set_fmu_state_as<M: Model>(c: fmi2Component, func: Func, state: fmi2FMUstate) -> fmi2Status {
    // SAFETY: `c` as guard requires; a non-NULL `state` is a live Snapshot<M> this library made
    // (fmi2SetFMUstate's contract), only read here.
    unsafe {
        guard::<M>(c, func, |inst| {
            if state.is_null() {
                return inst.error(func, "FMUstate is NULL");
            }
            let snap = &*(state as *const Snapshot<M>);
            inst.model = snap.model.clone();
            inst.clock = snap.clock;
            fmi2Status::OK
        })
    }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn free_fmu_state<M: Model>(c: fmi2Component, state: *mut fmi2FMUstate) -> fmi2Status {
    // SAFETY: the arguments of fmi2FreeFMUstate, as free_fmu_state_as requires.
    unsafe { free_fmu_state_as::<M>(c, st::FREE_FMU_STATE, state) }
}

/// fmi2FreeFMUstate and its FMI 3.0 twin (`func`).
///
/// # Safety
/// The arguments of fmi2FreeFMUstate (FMI 3.0's twin has the same contract).
pub(crate) unsafe fn free_fmu_state_as<M: Model>(c: fmi2Component, func: Func, state: *mut fmi2FMUstate) -> fmi2Status {
    // SAFETY: `c` as guard requires; a non-NULL `state` points to the caller's fmi2FMUstate, NULL or a
    // Box<Snapshot<M>> from fmi2GetFMUstate/fmi2DeSerializeFMUstate not yet freed: reclaimed once, and
    // the caller's pointer set to NULL so that it cannot be freed twice.
    unsafe {
        guard::<M>(c, func, |inst| {
            if state.is_null() {
                return inst.error(func, "FMUstate pointer is NULL");
            }
            if !(*state).is_null() {
                drop(Box::from_raw(*state as *mut Snapshot<M>));
                *state = std::ptr::null_mut();
            }
            fmi2Status::OK
        })
    }
}

/// Layout: magic (8) | payload length (u64 LE) | FNV-1a 64 of payload (u64 LE) | JSON payload.
fn serialize_snapshot<M: Model>(snap: &Snapshot<M>) -> Result<Vec<u8>, String> {
    let payload = serde_json::to_vec(snap).map_err(|e| format!("cannot serialize state: {e}"))?;
    // JSON writes a NaN or infinite f64 as null, which does not read back: refuse now rather than hand
    // out a state that fmi2DeSerializeFMUstate will reject later.
    if let Err(e) = serde_json::from_slice::<Snapshot<M>>(&payload) {
        return Err(format!("cannot serialize state: it does not read back ({e}); a NaN or infinite value?"));
    }
    let mut out = Vec::with_capacity(payload.len() + 24);
    out.extend_from_slice(SNAPSHOT_MAGIC);
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&fnv1a(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    Ok(out)
}

/// `live`: the states an instance of the deserializing API can be in (the snapshot must hold one).
fn deserialize_snapshot<M: Model>(bytes: &[u8], live: StateSet) -> Result<Snapshot<M>, String> {
    if bytes.len() < 24 || &bytes[..8] != SNAPSHOT_MAGIC {
        return Err("not a serialized state of this FMU (bad header)".into());
    }
    let len = u64::from_le_bytes(bytes[8..16].try_into().unwrap_or_default()) as usize;
    let sum = u64::from_le_bytes(bytes[16..24].try_into().unwrap_or_default());
    let payload = &bytes[24..];
    if payload.len() != len {
        return Err(format!(
            "serialized state truncated or padded: {} payload bytes, header says {len}",
            payload.len()
        ));
    }
    if fnv1a(payload) != sum {
        return Err("serialized state corrupt (checksum mismatch)".into());
    }
    let snap: Snapshot<M> = serde_json::from_slice(payload).map_err(|e| format!("serialized state unreadable: {e}"))?;
    if snap.guid != M::INFO.guid {
        return Err(format!("serialized state belongs to GUID {}, not {}", snap.guid, M::INFO.guid));
    }
    // One state of the machine, and not Fatal (which no fmi2GetFMUstate can have recorded).
    if !snap.clock.state.is_power_of_two() || snap.clock.state & live == 0 || !snap.clock.time.is_finite() {
        return Err(format!("serialized state has an impossible clock (state {:#x})", snap.clock.state));
    }
    Ok(snap)
}

fn fnv1a(data: &[u8]) -> u64 {
    data.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn serialized_fmu_state_size<M: Model>(
    c: fmi2Component,
    state: fmi2FMUstate,
    size: *mut usize,
) -> fmi2Status {
    // SAFETY: the arguments of fmi2SerializedFMUstateSize, as serialized_fmu_state_size_as requires.
    unsafe { serialized_fmu_state_size_as::<M>(c, st::SERIALIZED_FMU_STATE_SIZE, state, size) }
}

/// fmi2SerializedFMUstateSize and its FMI 3.0 twin (`func`).
///
/// # Safety
/// The arguments of fmi2SerializedFMUstateSize (FMI 3.0's twin has the same contract).
pub(crate) unsafe fn serialized_fmu_state_size_as<M: Model>(
    c: fmi2Component,
    func: Func,
    state: fmi2FMUstate,
    size: *mut usize,
) -> fmi2Status {
    // SAFETY: `c` as guard requires; non-NULL, `state` is a live Snapshot<M> of this library and `size`
    // a writable usize (fmi2SerializedFMUstateSize's contract).
    unsafe {
        guard::<M>(c, func, |inst| {
            if state.is_null() || size.is_null() {
                return inst.error(func, "FMUstate or size is NULL");
            }
            match serialize_snapshot(&*(state as *const Snapshot<M>)) {
                Ok(b) => {
                    *size = b.len();
                    fmi2Status::OK
                }
                Err(e) => inst.error(func, e),
            }
        })
    }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn serialize_fmu_state<M: Model>(
    c: fmi2Component,
    state: fmi2FMUstate,
    buf: *mut fmi2Byte,
    size: usize,
) -> fmi2Status {
    // SAFETY: the arguments of fmi2SerializeFMUstate, as serialize_fmu_state_as requires.
    unsafe { serialize_fmu_state_as::<M>(c, st::SERIALIZE_FMU_STATE, state, buf, size) }
}

/// fmi2SerializeFMUstate and its FMI 3.0 twin (`func`).
///
/// # Safety
/// The arguments of fmi2SerializeFMUstate (FMI 3.0's twin has the same contract).
pub(crate) unsafe fn serialize_fmu_state_as<M: Model>(
    c: fmi2Component,
    func: Func,
    state: fmi2FMUstate,
    buf: *mut fmi2Byte,
    size: usize,
) -> fmi2Status {
    // SAFETY: `c` as guard requires; non-NULL, `state` is a live Snapshot<M> of this library, and `buf`
    // has `size` writable bytes (fmi2SerializeFMUstate's contract), of which b.len() <= size are copied
    // from a Vec that cannot overlap them.
    unsafe {
        guard::<M>(c, func, |inst| {
            if state.is_null() || (buf.is_null() && size > 0) {
                return inst.error(func, "FMUstate or buffer is NULL");
            }
            match serialize_snapshot(&*(state as *const Snapshot<M>)) {
                Ok(b) if b.len() <= size => {
                    std::ptr::copy_nonoverlapping(b.as_ptr(), buf as *mut u8, b.len());
                    fmi2Status::OK
                }
                Ok(b) => inst.error(func, format!("buffer of {size} bytes too small, {} needed", b.len())),
                Err(e) => inst.error(func, e),
            }
        })
    }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn deserialize_fmu_state<M: Model>(
    c: fmi2Component,
    buf: *const fmi2Byte,
    size: usize,
    state: *mut fmi2FMUstate,
) -> fmi2Status {
    // SAFETY: the arguments of fmi2DeSerializeFMUstate, as deserialize_fmu_state_as requires.
    unsafe { deserialize_fmu_state_as::<M>(c, st::DESERIALIZE_FMU_STATE, buf, size, state) }
}

/// fmi2DeSerializeFMUstate and its FMI 3.0 twin (`func`).
///
/// # Safety
/// The arguments of fmi2DeSerializeFMUstate (FMI 3.0's twin has the same contract).
pub(crate) unsafe fn deserialize_fmu_state_as<M: Model>(
    c: fmi2Component,
    func: Func,
    buf: *const fmi2Byte,
    size: usize,
    state: *mut fmi2FMUstate,
) -> fmi2Status {
    // SAFETY: `c` as guard requires; `buf` has `size` readable bytes when size > 0 (then non-NULL,
    // checked), and a non-NULL `state` points to the caller's fmi2FMUstate, NULL or a live
    // Box<Snapshot<M>> of this library (fmi2DeSerializeFMUstate's contract), overwritten in place.
    unsafe {
        guard::<M>(c, func, |inst| {
            if state.is_null() || (buf.is_null() && size > 0) {
                return inst.error(func, "buffer or FMUstate pointer is NULL");
            }
            let bytes = if size == 0 { &[][..] } else { std::slice::from_raw_parts(buf as *const u8, size) };
            match deserialize_snapshot::<M>(bytes, inst.api.live_states()) {
                Ok(snap) => {
                    if (*state).is_null() {
                        *state = Box::into_raw(Box::new(snap)) as fmi2FMUstate;
                    } else {
                        *((*state) as *mut Snapshot<M>) = snap;
                    }
                    fmi2Status::OK
                }
                Err(e) => inst.error(func, e),
            }
        })
    }
}

// ---------------------------------------------------------------------------------------------------------
// What these FMUs do not support: fmi2Error with a message naming the function.

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn unsupported<M: Model>(c: fmi2Component, func: Func) -> fmi2Status {
    // SAFETY: `c` is NULL or a live component (this function's FMI 2.0 contract), as guard requires.
    unsafe { guard::<M>(c, func, |inst| inst.error(func, "not supported by this FMU (see modelDescription.xml)")) }
}

// ---------------------------------------------------------------------------------------------------------
// Co-simulation

/// 0 < h < infinity in two float compares. LLVM rewrites `h > 0.0 && h.is_finite()` (and the same
/// test on the bits) into a class test that it expands into a dozen integer instructions; the
/// subtraction keeps it float: h - MAX is <= 0 for every finite h and +inf or NaN otherwise.
#[inline(always)]
fn positive_finite(h: f64) -> bool {
    h > 0.0 && h - f64::MAX <= 0.0
}

/// max(a, b) for operands that are not NaN: one instruction, where `f64::max` adds NaN handling.
#[inline(always)]
fn max_finite(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn do_step<M: Model>(c: fmi2Component, t: fmi2Real, h: fmi2Real, _no_set_prior: fmi2Boolean) -> fmi2Status {
    // SAFETY: `c` is NULL or a live component (this function's FMI 2.0 contract), as guard requires.
    unsafe { guard::<M>(c, st::DO_STEP, |inst| inst.step(st::DO_STEP, t, h)) }
}

impl<M: Model> Instance<M> {
    /// fmi2DoStep and fmi3DoStep: check the communication point and step size, then step the model.
    // Inlined into each DoStep: the hot path of both standards stays one call deep, as it was for FMI 2.0.
    #[inline(always)]
    pub(crate) fn step(&mut self, func: Func, t: f64, h: f64) -> fmi2Status {
        // The three checks as plain compares, so that a step that passes them pays a few instructions
        // (the FMU's time and stopTime are finite by construction, and a NaN fails every `<=`); a step
        // that fails one is diagnosed out of line, in the checks' order.
        let now = self.clock.time;
        let h_ok = positive_finite(h);
        // Masters compute t_k = t0 + k*h and pass e.g. 0.10000000000000003: compare with a tolerance.
        let t_ok = (t - now).abs() <= 1e-9 * max_finite(now.abs(), h);
        let stop_ok = match self.clock.stop_time {
            Some(stop) => t + h <= stop + 1e-9 * max_finite(stop.abs(), h),
            None => true,
        };
        if !(h_ok && t_ok && stop_ok) {
            return self.refuse_step(func, t, h);
        }
        match self.model.do_step(t, h) {
            Ok(()) => {
                self.clock.time = t + h;
                fmi2Status::OK
            }
            Err(e) => {
                match e.status {
                    Status::Discard => self.clock.state = st::STEP_FAILED,
                    // A warning (or OK) means the step was taken: the model has advanced.
                    Status::Ok | Status::Warning => self.clock.time = t + h,
                    Status::Error | Status::Fatal => {}
                }
                self.model_error(func, e)
            }
        }
    }

    /// Why [`Self::step`] refuses a step: the first of its checks that fails, with its message.
    #[cold]
    #[inline(never)]
    fn refuse_step(&mut self, func: Func, t: f64, h: f64) -> fmi2Status {
        let now = self.clock.time;
        if !(h.is_finite() && h > 0.0) {
            return self.error(func, format!("communicationStepSize {h} must be positive and finite"));
        }
        if !t.is_finite() || (t - now).abs() > 1e-9 * now.abs().max(h) {
            return self.error(func, format!("currentCommunicationPoint {t} does not match the FMU's time {now}"));
        }
        let stop = self.clock.stop_time.unwrap_or(f64::INFINITY);
        self.error(func, format!("step to {} goes past stopTime {stop}", t + h))
    }

    /// The FMU's time: the end of the last step (FMI 3.0's lastSuccessfulTime), or the last activation.
    pub(crate) fn time(&self) -> f64 {
        self.clock.time
    }

    /// One model partition at `t` of length `interval` (fmi3ActivateModelPartition): activation times
    /// must increase; the first may be the start time.
    pub(crate) fn activate(&mut self, func: Func, t: f64, interval: f64) -> fmi2Status {
        let last = self.clock.last_activation;
        let ok = t.is_finite() && last.map_or(t >= self.clock.start_time, |l| t > l);
        if !ok {
            let after = match last {
                Some(l) => format!("after the last activation at {l}"),
                None => format!("at or after the start time {}", self.clock.start_time),
            };
            return self.error(func, format!("activationTime {t} must be finite and {after}"));
        }
        let r = self.model.do_step(t, interval);
        if r.as_ref().map_or_else(|e| matches!(e.status, Status::Ok | Status::Warning), |_| true) {
            self.clock.time = t;
            self.clock.last_activation = Some(t);
        }
        match r {
            Ok(()) => fmi2Status::OK,
            Err(e) => self.model_error(func, e),
        }
    }

    pub(crate) fn set_state(&mut self, state: StateSet) {
        self.clock.state = state;
    }
}

/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn get_status<M: Model>(c: fmi2Component, kind: std::os::raw::c_int, value: *mut fmi2Status) -> fmi2Status {
    let _ = (kind, value);
    // SAFETY: `c` as this function's contract says, all unsupported needs.
    unsafe { unsupported::<M>(c, st::GET_STATUS) }
}

/// fmi2LastSuccessfulTime is the time reached by the last completed step.
///
/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn get_real_status<M: Model>(c: fmi2Component, kind: std::os::raw::c_int, value: *mut f64) -> fmi2Status {
    // SAFETY: `c` as guard requires; a non-NULL `value` is a writable f64 (fmi2GetRealStatus's contract).
    unsafe {
        guard::<M>(c, st::GET_REAL_STATUS, |inst| {
            if value.is_null() {
                return inst.error(st::GET_REAL_STATUS, "value is NULL");
            }
            if kind != fmi2StatusKind::LastSuccessfulTime as i32 {
                return inst.error(st::GET_REAL_STATUS, "only fmi2LastSuccessfulTime is available");
            }
            *value = inst.clock.time;
            fmi2Status::OK
        })
    }
}

/// fmi2Terminated: these FMUs never ask to stop early.
///
/// # Safety
/// FMI 2.0 arguments.
pub unsafe fn get_boolean_status<M: Model>(c: fmi2Component, kind: std::os::raw::c_int, value: *mut i32) -> fmi2Status {
    // SAFETY: `c` as guard requires; a non-NULL `value` is a writable fmi2Boolean (fmi2GetBooleanStatus's
    // contract).
    unsafe {
        guard::<M>(c, st::GET_BOOLEAN_STATUS, |inst| {
            if value.is_null() {
                return inst.error(st::GET_BOOLEAN_STATUS, "value is NULL");
            }
            if kind != fmi2StatusKind::Terminated as i32 {
                return inst.error(st::GET_BOOLEAN_STATUS, "only fmi2Terminated is available");
            }
            *value = FMI2_FALSE;
            fmi2Status::OK
        })
    }
}

/// The model description generated from the variable table, with start-value overrides: the non-standard
/// symbol `fmi_export_model_description` lets `harness package` write modelDescription.xml from the very
/// binary it packages. Writes at most `len` bytes to `buf` and returns the full length, or -(length of an
/// error message written to `buf`) when an override is rejected.
///
/// # Safety
/// `overrides` a C string or null; `buf` writable for `len` bytes or null with `len` 0.
pub unsafe fn model_description_into<M: Model>(overrides: *const c_char, buf: *mut c_char, len: usize) -> isize {
    // SAFETY: this function's contract is render_into's.
    unsafe { render_into(overrides, buf, len, |text| crate::xml::model_description_with::<M>(text)) }
}

/// Renders a model description with `render(overrides)` inside the panic boundary and copies it out
/// (the convention of [`model_description_into`]).
///
/// # Safety
/// `overrides` a C string or null; `buf` writable for `len` bytes or null with `len` 0.
pub(crate) unsafe fn render_into(
    overrides: *const c_char,
    buf: *mut c_char,
    len: usize,
    render: impl FnOnce(&str) -> Result<String, String>,
) -> isize {
    let result = catch_unwind(AssertUnwindSafe(|| {
        let text = if overrides.is_null() {
            String::new()
        } else {
            // SAFETY: non-NULL, so a C string (this function's contract).
            unsafe { CStr::from_ptr(overrides) }.to_string_lossy().into_owned()
        };
        render(&text)
    }));
    let (out, ok) = match result {
        Ok(Ok(xml)) => (xml, true),
        Ok(Err(e)) => (e, false),
        Err(_) => ("panic while generating modelDescription.xml".to_string(), false),
    };
    // SAFETY: `buf` and `len` as this function's contract says.
    unsafe { copy_out(&out, buf, len) };
    if ok {
        out.len() as isize
    } else {
        -(out.len() as isize)
    }
}

/// Copies at most `len` bytes of `out` to `buf` (if not NULL).
///
/// # Safety
/// `buf` writable for `len` bytes or null.
pub(crate) unsafe fn copy_out(out: &str, buf: *mut c_char, len: usize) {
    if !buf.is_null() {
        let n = out.len().min(len);
        // SAFETY: n <= len writable bytes at the non-NULL `buf` (this function's contract), copied from
        // a String, which cannot overlap them.
        unsafe { std::ptr::copy_nonoverlapping(out.as_ptr(), buf as *mut u8, n) };
    }
}

/// documentation/index.html, same calling convention as [`model_description_into`].
///
/// # Safety
/// `buf` writable for `len` bytes or null with `len` 0.
pub unsafe fn documentation_into<M: Model>(buf: *mut c_char, len: usize) -> isize {
    let out = catch_unwind(crate::xml::documentation_html::<M>).unwrap_or_default();
    // SAFETY: as this function's contract says.
    unsafe { copy_out(&out, buf, len) };
    out.len() as isize
}

#[doc(hidden)]
pub fn _unused(_: *mut c_void) {}

#[cfg(test)]
mod tests {
    use super::{max_finite, positive_finite};
    use proptest::prelude::*;

    /// The one-compare form against its definition, at the edges and over all bit patterns.
    #[test]
    fn positive_finite_at_the_edges() {
        let yes = [f64::MIN_POSITIVE, 5e-324, 1e-4, 1.0, f64::MAX];
        let no = [0.0, -0.0, -5e-324, -1.0, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, -f64::NAN, f64::MIN];
        for h in yes {
            assert!(positive_finite(h), "{h:e}");
        }
        for h in no {
            assert!(!positive_finite(h), "{h:e}");
        }
    }

    proptest! {
        #[test]
        fn positive_finite_is_its_definition(bits in any::<u64>()) {
            let h = f64::from_bits(bits);
            prop_assert_eq!(positive_finite(h), h > 0.0 && h.is_finite());
        }

        #[test]
        fn max_finite_is_max_without_nan(a in -1e300f64..1e300, b in -1e300f64..1e300) {
            prop_assert_eq!(max_finite(a, b), a.max(b));
        }
    }
}
