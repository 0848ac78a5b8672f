//! Generic FMI 2.0 and FMI 3.0 Co-Simulation import (FMI 3.0 Scheduled Execution too).
//!
//! [`Fmu::load`] unpacks the archive into a private temporary directory (see [`unpack`]: no path
//! escapes, no links, bounded size) and reads `fmiVersion`. FMI 2.0: checks the model description
//! (CoSimulation, a `binaries/linux64/<modelIdentifier>.so`), parses it with the `fmi` crate's schema,
//! loads the library through the `fmi` crate's bindings and checks that all 25 common and 9
//! co-simulation functions are exported, naming every missing one. FMI 3.0 (`fmi3.rs`): the
//! description's scalar subset, `binaries/x86_64-linux/<modelIdentifier>.so` and the fmi3* functions
//! of the chosen interface. [`Fmu::instantiate`] gives an [`Instance`] whose calls cost one FFI call
//! plus two relaxed atomic stores (the crash marker, [`guard`]), whichever the version.
//!
//! The `fmi` crate's own `Instance` is not used: its logger shim panics on an unknown status and
//! cannot be replaced, and its status conversion panics on an out-of-range return value. We use
//! its FMI 2.0 import (`Fmi2Import`: schema parse, library path, `Fmi2Binding`) and call the bound
//! function pointers directly with our own logger (docs/design.md, "FMI pitfalls"); docs/fmi3.md has
//! how FMI 3.0 maps onto the same API.
mod fmi3;
pub mod guard;
pub mod host;
mod instance;
mod logger;
pub mod unpack;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use fmi::fmi2::binding as b;
use fmi::fmi2::import::Fmi2Import;
use fmi::schema::fmi2 as schema;
use fmi::traits::FmiImport;

pub use fmi3::{InputClock, Interface};
pub use guard::{Call, TIMEOUT_EXIT_CODE};
pub use instance::{FmuState, Instance};
pub use logger::LogMessage;
pub use unpack::UnpackLimits;

/// How `--isolate` runs FMUs: each instance in a child process (`harness fmu-host`), the FMU's
/// binary never loaded into this process.
#[derive(Debug, Clone, PartialEq)]
pub struct Isolation {
    /// A call that does not return within this time is a hang: the child is killed.
    pub call_timeout: Duration,
    /// The executable to start as `EXE fmu-host ...` (the running harness by default).
    pub exe: PathBuf,
}

/// The default timeout of one FMI call in an isolated FMU.
pub const ISOLATED_CALL_TIMEOUT: Duration = Duration::from_secs(10);

static PROCESS_ISOLATION: std::sync::RwLock<Option<Isolation>> = std::sync::RwLock::new(None);

/// Make every later [`LoadOptions::default`] isolated (`--isolate`), or not.
pub fn set_process_isolation(iso: Option<Isolation>) {
    *PROCESS_ISOLATION.write().unwrap_or_else(|p| p.into_inner()) = iso;
}

/// The process-wide isolation setting.
pub fn process_isolation() -> Option<Isolation> {
    PROCESS_ISOLATION.read().unwrap_or_else(|p| p.into_inner()).clone()
}

/// How to load an FMU.
#[derive(Debug, Clone)]
pub struct LoadOptions {
    /// Directory in which the private unpack directory is created (default: the system temp dir).
    pub temp_parent: Option<PathBuf>,
    /// Bounds on the unpacked archive.
    pub limits: UnpackLimits,
    /// End the process (exit code [`TIMEOUT_EXIT_CODE`]) when one FMI call takes longer.
    pub call_timeout: Option<Duration>,
    /// Pass loggingOn = true at fmi2Instantiate (debug logging in the FMU).
    pub logging_on: bool,
    /// Echo every FMU log message to stderr as it arrives (they are always kept per instance).
    pub echo_log: bool,
    /// Isolated: only the description is read here; instances run in child processes.
    pub isolate: Option<Isolation>,
    /// The FMI 3.0 interface to instantiate (None: Co-Simulation when offered, else Scheduled
    /// Execution). FMI 2.0 FMUs are Co-Simulation only.
    pub interface: Option<Interface>,
}

impl Default for LoadOptions {
    /// The defaults, isolated when the process is (`--isolate`, [`set_process_isolation`]).
    fn default() -> Self {
        LoadOptions {
            temp_parent: None,
            limits: UnpackLimits::default(),
            call_timeout: None,
            logging_on: false,
            echo_log: false,
            isolate: process_isolation(),
            interface: None,
        }
    }
}

/// Why an FMU could not be loaded or a call failed. Every message names the file and the problem.
#[derive(Debug, thiserror::Error)]
pub enum FmuError {
    #[error("{}: cannot {action} the file: {source}", file.display())]
    Io { file: PathBuf, action: &'static str, source: std::io::Error },
    #[error("{}: rejected archive: {problem}", file.display())]
    Archive { file: PathBuf, problem: String },
    #[error("{}: modelDescription.xml: {problem}", file.display())]
    Description { file: PathBuf, problem: String },
    #[error("{}: FMI version \"{version}\" is not supported (only FMI 2.0 Co-Simulation and FMI 3.0 Co-Simulation or Scheduled Execution)", file.display())]
    UnsupportedVersion { file: PathBuf, version: String },
    #[error("{}: not a Co-Simulation FMU (modelDescription.xml has no <CoSimulation> element{})", file.display(), if *me_only { "; it is Model Exchange only" } else { "" })]
    NotCoSimulation { file: PathBuf, me_only: bool },
    #[error("{}: no binary for this platform: {} is missing from the archive", file.display(), expected.display())]
    MissingBinary { file: PathBuf, expected: PathBuf },
    #[error("{}: cannot load {}: {message}", file.display(), library.display())]
    Dlopen { file: PathBuf, library: PathBuf, message: String },
    #[error("{}: {} does not export {} required FMI {version} function(s): {}", file.display(), library.display(), missing.len(), missing.join(", "))]
    MissingFunctions { file: PathBuf, library: PathBuf, version: &'static str, missing: Vec<&'static str> },
    #[error("{}: {call} returned \"{got}\", expected \"{expected}\"", file.display())]
    BadPlatform { file: PathBuf, call: &'static str, got: String, expected: &'static str },
    /// `guid` is the FMI 2.0 GUID or the FMI 3.0 instantiationToken (an fmi3 `call`).
    #[error("{}: {call} returned NULL for instance '{instance}' ({} {guid} not accepted, or the FMU failed to start){}", file.display(), if call.starts_with("fmi3") { "instantiationToken" } else { "GUID" }, fmt_log(log))]
    Instantiate { file: PathBuf, call: &'static str, instance: String, guid: String, log: Vec<LogMessage> },
    #[error("{}: no variable named '{name}'{}", file.display(), fmt_suggestions(suggestions))]
    UnknownVariable { file: PathBuf, name: String, suggestions: Vec<String> },
    #[error("{}: variable '{name}' is {actual}, not {expected}", file.display())]
    TypeMismatch { file: PathBuf, name: String, expected: String, actual: String },
    #[error("{}: {what}", file.display())]
    Unsupported { file: PathBuf, what: String },
    #[error(transparent)]
    Call(Box<CallError>),
    /// A call the harness did not make because the instance can no longer take it (after fmi2Fatal,
    /// FMI 2.0 allows only fmi2FreeInstance). `label` is "'<modelIdentifier>' (instance '<name>')".
    #[error("FMU {label}: {call} not called: {reason}")]
    Refused { label: String, call: &'static str, reason: String },
}

/// A failed FMI call: the status and the messages the FMU logged.
#[derive(Debug, Clone, thiserror::Error)]
#[error("FMU {label}: {call} returned {}{}", status_of(call, *status), fmt_log(log))]
pub struct CallError {
    /// "'<modelIdentifier>' (instance '<name>')"
    pub label: String,
    pub call: &'static str,
    pub status: Status,
    pub log: Vec<LogMessage>,
}

impl FmuError {
    /// The FMI status of a failed call, if this is one.
    pub fn status(&self) -> Option<Status> {
        match self {
            FmuError::Call(c) => Some(c.status),
            _ => None,
        }
    }
}

/// The non-OK statuses an FMI call can fail with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    Discard,
    Error,
    Fatal,
    /// Asynchronous fmi2DoStep, which this master does not drive.
    Pending,
    Unknown(u32),
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Status::Discard => f.write_str("fmi2Discard"),
            Status::Error => f.write_str("fmi2Error"),
            Status::Fatal => f.write_str("fmi2Fatal"),
            Status::Pending => f.write_str("fmi2Pending (asynchronous doStep is not supported)"),
            Status::Unknown(v) => write!(f, "an invalid status code {v}"),
        }
    }
}

/// The status in the words of the call's standard (fmi3Discard for an fmi3 call).
fn status_of(call: &str, status: Status) -> String {
    let s = status.to_string();
    if call.starts_with("fmi3") {
        s.replacen("fmi2", "fmi3", 1)
    } else {
        s
    }
}

fn fmt_log(log: &[LogMessage]) -> String {
    if log.is_empty() {
        " (the FMU logged no message)".to_owned()
    } else {
        let lines: Vec<String> = log.iter().map(|m| format!("\n  {m}")).collect();
        format!("; FMU log:{}", lines.concat())
    }
}

fn fmt_suggestions(s: &[String]) -> String {
    if s.is_empty() {
        String::new()
    } else {
        format!(" (did you mean {}?)", s.iter().map(|x| format!("'{x}'")).collect::<Vec<_>>().join(" or "))
    }
}

/// Data type of a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VarType {
    Real,
    Integer,
    Boolean,
    /// Set and read with the Integer functions.
    Enumeration,
    String,
}

impl std::fmt::Display for VarType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            VarType::Real => "Real",
            VarType::Integer => "Integer",
            VarType::Boolean => "Boolean",
            VarType::Enumeration => "Enumeration",
            VarType::String => "String",
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    Parameter,
    CalculatedParameter,
    Input,
    Output,
    Local,
    Independent,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variability {
    Constant,
    Fixed,
    Tunable,
    Discrete,
    Continuous,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Initial {
    Exact,
    Approx,
    Calculated,
}

/// A scalar value of a Real, Integer/Enumeration or Boolean variable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    Real(f64),
    Integer(i32),
    Boolean(bool),
}

impl Value {
    /// As f64 (Boolean as 0/1), for recording.
    pub fn as_f64(self) -> f64 {
        match self {
            Value::Real(v) => v,
            Value::Integer(v) => v as f64,
            Value::Boolean(v) => v as u8 as f64,
        }
    }
}

/// One ScalarVariable of the model description.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    pub name: String,
    pub vr: u32,
    pub ty: VarType,
    pub causality: Causality,
    pub variability: Variability,
    /// As declared; `None` when the attribute is absent.
    pub initial: Option<Initial>,
    pub start: Option<Value>,
    /// The declared min and max of a Real or Integer (None: not declared).
    pub min: Option<f64>,
    pub max: Option<f64>,
    pub description: Option<String>,
    /// 1-based position in ModelVariables (what ModelStructure refers to).
    pub index: usize,
    /// For outputs: the declared `dependencies` in ModelStructure/Outputs (indices), `None` when
    /// the attribute is absent, which means "depends on every input" (FMI 2.0 section 2.2.8).
    pub dependencies: Option<Vec<usize>>,
}

impl Variable {
    /// `value` as this variable's type, where it says the same: an Integer as a Real, an integral
    /// Real as an Integer or Enumeration, 0/1 as a Boolean; None otherwise. The one rule for start
    /// values, whether they come from a scenario, a command line or the emulator's parameters.
    pub fn coerce(&self, value: Value) -> Option<Value> {
        match (self.ty, value) {
            (VarType::Real, Value::Real(_)) => Some(value),
            (VarType::Real, Value::Integer(i)) => Some(Value::Real(i as f64)),
            (VarType::Integer | VarType::Enumeration, Value::Integer(_)) => Some(value),
            (VarType::Integer | VarType::Enumeration, Value::Real(r)) if r.fract() == 0.0 && r.abs() < 2.2e9 => {
                Some(Value::Integer(r as i32))
            }
            (VarType::Boolean, Value::Boolean(_)) => Some(value),
            (VarType::Boolean, Value::Integer(i @ (0 | 1))) => Some(Value::Boolean(i == 1)),
            (VarType::Boolean, Value::Real(r)) if r == 0.0 || r == 1.0 => Some(Value::Boolean(r == 1.0)),
            _ => None,
        }
    }

    /// An output that declares no direct feedthrough (`dependencies=""`).
    pub fn has_no_feedthrough(&self) -> bool {
        matches!(&self.dependencies, Some(d) if d.is_empty())
    }

    /// Whether a start value may be set before fmi2EnterInitializationMode (FMI 2.0 table in
    /// section 3.2.3: variables with initial exact or approx, and inputs; not constants).
    pub fn settable_before_init(&self) -> bool {
        self.variability != Variability::Constant
            && (self.causality == Causality::Input
                || (self.start.is_some() && self.effective_initial() != Some(Initial::Calculated)))
    }

    /// Whether it may be set during initialization mode (the same, FMI 2.0 allows "exact"
    /// variables and inputs there too).
    pub fn settable_in_init(&self) -> bool {
        self.variability != Variability::Constant
            && (self.causality == Causality::Input || self.effective_initial() == Some(Initial::Exact))
    }

    /// Whether it may be set between steps: inputs, and tunable parameters.
    pub fn settable_in_step(&self) -> bool {
        self.causality == Causality::Input
            || (self.causality == Causality::Parameter && self.variability == Variability::Tunable)
    }

    /// `initial` with the standard's defaults for absent attributes (FMI 2.0 table 2.2.7).
    pub fn effective_initial(&self) -> Option<Initial> {
        if self.initial.is_some() {
            return self.initial;
        }
        match (self.causality, self.variability) {
            (Causality::Parameter, _) | (_, Variability::Constant) => Some(Initial::Exact),
            (Causality::CalculatedParameter, _) => Some(Initial::Calculated),
            (Causality::Output | Causality::Local, _) => Some(Initial::Calculated),
            (Causality::Input | Causality::Independent, _) => None,
        }
    }
}

/// An enumeration type of the model description (`TypeDefinitions/SimpleType` with an `Enumeration`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EnumerationType {
    /// The SimpleType name, which Enumeration variables give as `declaredType`.
    pub name: String,
    /// (item name, value), in declaration order.
    pub items: Vec<(String, i32)>,
}

/// The default experiment of the description (all optional).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DefaultExperiment {
    pub start_time: Option<f64>,
    pub stop_time: Option<f64>,
    pub tolerance: Option<f64>,
    pub step_size: Option<f64>,
}

type Fn0 = unsafe extern "C" fn(b::fmi2Component) -> b::fmi2Status;
type FnGetReal = unsafe extern "C" fn(b::fmi2Component, *const u32, usize, *mut f64) -> b::fmi2Status;
type FnSetReal = unsafe extern "C" fn(b::fmi2Component, *const u32, usize, *const f64) -> b::fmi2Status;
type FnGetInt = unsafe extern "C" fn(b::fmi2Component, *const u32, usize, *mut i32) -> b::fmi2Status;
type FnSetInt = unsafe extern "C" fn(b::fmi2Component, *const u32, usize, *const i32) -> b::fmi2Status;

/// The functions an instance calls: one table per FMI version, chosen once at load.
#[derive(Clone, Copy)]
pub(crate) enum Fns {
    V2(Fns2),
    V3(fmi3::Fns3),
}

/// The raw FMI 2.0 function pointers an instance calls (copied out of the `fmi` crate's binding, whose
/// accessors would check a `Result` and panic on a missing symbol).
#[derive(Clone, Copy)]
pub(crate) struct Fns2 {
    pub get_types_platform: unsafe extern "C" fn() -> *const std::ffi::c_char,
    pub get_version: unsafe extern "C" fn() -> *const std::ffi::c_char,
    pub instantiate: unsafe extern "C" fn(
        b::fmi2String,
        b::fmi2Type,
        b::fmi2String,
        b::fmi2String,
        *const b::fmi2CallbackFunctions,
        b::fmi2Boolean,
        b::fmi2Boolean,
    ) -> b::fmi2Component,
    pub free_instance: unsafe extern "C" fn(b::fmi2Component),
    pub setup_experiment:
        unsafe extern "C" fn(b::fmi2Component, b::fmi2Boolean, f64, f64, b::fmi2Boolean, f64) -> b::fmi2Status,
    pub enter_initialization_mode: Fn0,
    pub exit_initialization_mode: Fn0,
    pub terminate: Fn0,
    pub reset: Fn0,
    pub get_real: FnGetReal,
    pub get_integer: FnGetInt,
    pub get_boolean: FnGetInt,
    pub set_real: FnSetReal,
    pub set_integer: FnSetInt,
    pub set_boolean: FnSetInt,
    pub get_fmu_state: unsafe extern "C" fn(b::fmi2Component, *mut b::fmi2FMUstate) -> b::fmi2Status,
    pub set_fmu_state: unsafe extern "C" fn(b::fmi2Component, b::fmi2FMUstate) -> b::fmi2Status,
    pub free_fmu_state: unsafe extern "C" fn(b::fmi2Component, *mut b::fmi2FMUstate) -> b::fmi2Status,
    pub do_step: unsafe extern "C" fn(b::fmi2Component, f64, f64, b::fmi2Boolean) -> b::fmi2Status,
    pub cancel_step: Fn0,
    pub get_real_status: unsafe extern "C" fn(b::fmi2Component, b::fmi2StatusKind, *mut f64) -> b::fmi2Status,
    pub get_boolean_status:
        unsafe extern "C" fn(b::fmi2Component, b::fmi2StatusKind, *mut b::fmi2Boolean) -> b::fmi2Status,
}

pub(crate) struct FmuInner {
    /// None when isolated (the binary is not loaded here).
    pub fns: Option<Fns>,
    pub path: PathBuf,
    pub model_name: String,
    pub model_identifier: String,
    /// The FMI 2.0 GUID or the FMI 3.0 instantiationToken.
    pub guid: String,
    /// fmuResourceLocation (FMI 2.0: a file:// URI) or resourcePath (FMI 3.0: a native path ending in
    /// a separator).
    pub resource_uri: String,
    /// None for FMI 2.0.
    pub interface: Option<Interface>,
    /// The input clock of a Scheduled Execution FMU.
    pub clock: Option<InputClock>,
    /// The value references of Enumeration variables, sorted: FMI 3.0 gets and sets them with the Int64
    /// functions, Integers with Int32.
    pub enum_vrs: Vec<u32>,
    pub variables: Vec<Variable>,
    /// TypeDefinitions' enumeration types, and per variable (0-based ModelVariables index) the
    /// `declaredType` of an Enumeration variable.
    pub enumeration_types: Vec<EnumerationType>,
    pub declared_types: Vec<Option<String>>,
    pub can_get_set_state: bool,
    pub can_handle_variable_step: bool,
    pub default_experiment: DefaultExperiment,
    pub options: LoadOptions,
    // Field order is drop order: the library is closed before the directory is removed.
    _binding: Option<Library>,
    _import: Archive,
}

/// The loaded library, kept open while the FMU lives.
#[allow(clippy::large_enum_variant)] // one per loaded FMU, never moved after load
enum Library {
    V2(#[allow(dead_code)] b::Fmi2Binding),
    V3(#[allow(dead_code)] libloading::Library),
}

/// The unpacked archive (its directory is removed on drop).
#[allow(clippy::large_enum_variant)] // one per loaded FMU, never moved after load
enum Archive {
    V2(Fmi2Import),
    V3(tempfile::TempDir),
}

impl Archive {
    fn path(&self) -> &Path {
        match self {
            Archive::V2(i) => i.archive_path(),
            Archive::V3(d) => d.path(),
        }
    }
}

/// Unpack directories of live FMUs, removed by the call watchdog before it ends the process.
static LIVE_DIRS: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

pub(crate) fn remove_live_dirs() {
    if let Ok(mut dirs) = LIVE_DIRS.try_lock() {
        for d in dirs.drain(..) {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

impl Drop for FmuInner {
    fn drop(&mut self) {
        let mut dirs = LIVE_DIRS.lock().unwrap_or_else(|p| p.into_inner());
        let me = self._import.path();
        dirs.retain(|d| d != me);
    }
}

/// A loaded FMU: the unpacked archive, its description and the loaded library. Cheap to clone
/// (shared); the temporary directory is removed when the last clone and instance are dropped.
#[derive(Clone)]
pub struct Fmu {
    pub(crate) inner: Arc<FmuInner>,
}

impl std::fmt::Debug for Fmu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Fmu")
            .field("path", &self.inner.path)
            .field("model_identifier", &self.inner.model_identifier)
            .finish_non_exhaustive()
    }
}

fn catch<T>(file: &Path, what: &str, f: impl FnOnce() -> Result<T, FmuError>) -> Result<T, FmuError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|p| {
        let msg = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        Err(FmuError::Description { file: file.to_owned(), problem: format!("{what} failed ({msg})") })
    })
}

impl Fmu {
    /// Load an FMI 2.0 Co-Simulation or FMI 3.0 Co-Simulation / Scheduled Execution FMU (see the
    /// module documentation for what is checked).
    pub fn load(path: impl AsRef<Path>, options: &LoadOptions) -> Result<Fmu, FmuError> {
        let path = path.as_ref();
        let file = path.to_path_buf();
        let dir = unpack::unpack(path, options.temp_parent.as_deref(), &options.limits, "modelDescription.xml")?;
        let desc_err = |problem: String| FmuError::Description { file: file.clone(), problem };

        let xml_path = dir.path().join("modelDescription.xml");
        if !xml_path.is_file() {
            return Err(desc_err("missing: the archive has no modelDescription.xml at its root".into()));
        }
        let xml =
            std::fs::read_to_string(&xml_path).map_err(|e| desc_err(format!("cannot be read as UTF-8 text ({e})")))?;
        let inner = if fmi_version(&file, &xml)?.starts_with("3.") {
            catch(path, "parsing", || load3(&file, dir, &xml, options))?
        } else {
            if let Some(i @ Interface::ScheduledExecution) = options.interface {
                return Err(FmuError::Unsupported { file, what: format!("FMI 2.0 has no {i} interface") });
            }
            load2(&file, dir, &xml, options)?
        };
        let fmu = Fmu { inner: Arc::new(inner) };
        LIVE_DIRS.lock().unwrap_or_else(|p| p.into_inner()).push(fmu.unpacked_dir().to_path_buf());
        if fmu.inner.fns.is_some() {
            fmu.check_platform()?;
        }
        Ok(fmu)
    }

    /// Isolated: loaded without its binary; instances run in child processes.
    pub fn isolation(&self) -> Option<&Isolation> {
        self.inner.options.isolate.as_ref()
    }

    /// The options it was loaded with.
    pub fn load_options(&self) -> &LoadOptions {
        &self.inner.options
    }

    fn check_platform(&self) -> Result<(), FmuError> {
        let Some(fns) = self.inner.fns else { return Ok(()) };
        let label = format!("'{}' (loading)", self.inner.model_identifier);
        let slot = guard::acquire(&label, self.inner.options.call_timeout);
        let read = |call: Call, f: unsafe extern "C" fn() -> *const std::ffi::c_char| {
            slot.enter(1, call);
            // SAFETY: a symbol of the right name from an FMI library of its version; it returns a static
            // string.
            let p = unsafe { f() };
            slot.leave();
            if p.is_null() {
                "(null)".to_owned()
            } else {
                // SAFETY: non-NULL, so the NUL-terminated string FMI says these functions return (static
                // in the library, which stays loaded while `self` lives).
                unsafe { std::ffi::CStr::from_ptr(p) }.to_string_lossy().into_owned()
            }
        };
        let fns = match fns {
            Fns::V2(f) => f,
            Fns::V3(f) => {
                let version = read(Call::GetVersion3, f.get_version);
                guard::release(slot);
                if !version.starts_with("3.") {
                    let file = self.inner.path.clone();
                    return Err(FmuError::BadPlatform { file, call: "fmi3GetVersion", got: version, expected: "3.x" });
                }
                return Ok(());
            }
        };
        let version = read(Call::GetVersion, fns.get_version);
        let platform = read(Call::GetTypesPlatform, fns.get_types_platform);
        guard::release(slot);
        let file = self.inner.path.clone();
        if version != "2.0" {
            return Err(FmuError::BadPlatform { file, call: "fmi2GetVersion", got: version, expected: "2.0" });
        }
        if platform != "default" {
            return Err(FmuError::BadPlatform {
                file,
                call: "fmi2GetTypesPlatform",
                got: platform,
                expected: "default",
            });
        }
        Ok(())
    }

    /// The FMI 3.0 interface it was loaded for (None: an FMI 2.0 FMU, Co-Simulation).
    pub fn interface(&self) -> Option<Interface> {
        self.inner.interface
    }

    /// "2.0" or "3.0".
    pub fn fmi_version(&self) -> &'static str {
        if self.inner.interface.is_some() {
            "3.0"
        } else {
            "2.0"
        }
    }

    /// The input clock a Scheduled Execution instance activates at each communication step.
    pub fn input_clock(&self) -> Option<&InputClock> {
        self.inner.clock.as_ref()
    }

    /// Create an instance: FMI 2.0 Co-Simulation (fmi2Instantiate with the description's GUID) or
    /// FMI 3.0 Co-Simulation / Scheduled Execution, as loaded (with its instantiationToken).
    pub fn instantiate(&self, instance_name: &str) -> Result<Instance, FmuError> {
        Instance::new(self.clone(), instance_name)
    }

    /// The .fmu file this was loaded from.
    pub fn path(&self) -> &Path {
        &self.inner.path
    }
    pub fn model_name(&self) -> &str {
        &self.inner.model_name
    }
    pub fn model_identifier(&self) -> &str {
        &self.inner.model_identifier
    }
    pub fn guid(&self) -> &str {
        &self.inner.guid
    }
    /// The private directory the archive was unpacked into.
    pub fn unpacked_dir(&self) -> &Path {
        self.inner._import.path()
    }
    /// All variables, in ModelVariables order.
    pub fn variables(&self) -> &[Variable] {
        &self.inner.variables
    }
    /// The enumeration types of TypeDefinitions.
    pub fn enumeration_types(&self) -> &[EnumerationType] {
        &self.inner.enumeration_types
    }

    /// The type of an Enumeration variable (its `declaredType`), None for other variables and for a
    /// declared type that TypeDefinitions does not define.
    pub fn enumeration_type(&self, variable: &str) -> Option<&EnumerationType> {
        let v = self.inner.variables.iter().find(|v| v.name == variable)?;
        let declared = self.inner.declared_types.get(v.index - 1)?.as_deref()?;
        self.inner.enumeration_types.iter().find(|t| t.name == declared)
    }

    /// The outputs, in ModelVariables order.
    pub fn outputs(&self) -> impl Iterator<Item = &Variable> {
        self.inner.variables.iter().filter(|v| v.causality == Causality::Output)
    }
    pub fn default_experiment(&self) -> DefaultExperiment {
        self.inner.default_experiment
    }
    pub fn can_get_and_set_fmu_state(&self) -> bool {
        self.inner.can_get_set_state
    }
    pub fn can_handle_variable_step_size(&self) -> bool {
        self.inner.can_handle_variable_step
    }

    /// Look a variable up by name (an error naming the FMU file and close names when unknown).
    pub fn variable(&self, name: &str) -> Result<&Variable, FmuError> {
        self.inner.variables.iter().find(|v| v.name == name).ok_or_else(|| {
            let close = close_names(name, self.inner.variables.iter().map(|v| v.name.as_str()));
            FmuError::UnknownVariable {
                file: self.inner.path.clone(),
                name: name.to_owned(),
                suggestions: close.into_iter().take(3).map(str::to_owned).collect(),
            }
        })
    }

    /// A variable by name that must have the given type class (Enumeration counts as Integer).
    pub fn variable_of_type(&self, name: &str, ty: VarType) -> Result<&Variable, FmuError> {
        let v = self.variable(name)?;
        let same = v.ty == ty
            || matches!(
                (v.ty, ty),
                (VarType::Enumeration, VarType::Integer) | (VarType::Integer, VarType::Enumeration)
            );
        if !same {
            return Err(FmuError::TypeMismatch {
                file: self.inner.path.clone(),
                name: name.to_owned(),
                expected: ty.to_string(),
                actual: v.ty.to_string(),
            });
        }
        Ok(v)
    }

    /// The value of an Enumeration variable's item, by name (case-insensitive); the error lists
    /// the items.
    pub fn enumeration_value(&self, variable: &str, item: &str) -> Result<i32, FmuError> {
        let items = self.enumeration_type(variable).map(|t| t.items.as_slice()).unwrap_or(&[]);
        match items.iter().find(|(n, _)| n.eq_ignore_ascii_case(item.trim())) {
            Some((_, v)) => Ok(*v),
            None => Err(FmuError::TypeMismatch {
                file: self.inner.path.clone(),
                name: variable.to_owned(),
                expected: if items.is_empty() {
                    "an integer (its enumeration type lists no items)".into()
                } else {
                    format!(
                        "one of its items: {}",
                        items.iter().map(|(n, i)| format!("{n} = {i}")).collect::<Vec<_>>().join(", ")
                    )
                },
                actual: format!("an Enumeration given '{}'", item.trim()),
            }),
        }
    }

    /// Parse a textual value for a variable (`1.5`, `3`, `true`/`false`/`1`/`0`, an Enumeration's
    /// item name or value).
    pub fn parse_value(&self, name: &str, text: &str) -> Result<Value, FmuError> {
        let v = self.variable(name)?;
        let bad = |expected: &str| FmuError::TypeMismatch {
            file: self.inner.path.clone(),
            name: name.to_owned(),
            expected: format!("a {expected} value"),
            actual: format!("'{text}' given for a {} variable", v.ty),
        };
        let t = text.trim();
        let expected = match v.ty {
            VarType::Real => "Real",
            VarType::Integer => "Integer",
            VarType::Enumeration => "Enumeration",
            VarType::Boolean => "Boolean (true/false)",
            VarType::String => {
                return Err(FmuError::Unsupported {
                    file: self.inner.path.clone(),
                    what: format!("variable '{name}' is a String; String variables are not supported"),
                })
            }
        };
        // The text as a value, then the one coercion rule to the variable's type.
        let literal = match t {
            "true" => Some(Value::Boolean(true)),
            "false" => Some(Value::Boolean(false)),
            _ => t.parse::<i32>().map(Value::Integer).ok().or_else(|| t.parse::<f64>().map(Value::Real).ok()),
        };
        match literal.and_then(|l| v.coerce(l)) {
            Some(value) => Ok(value),
            None if v.ty == VarType::Enumeration => self.enumeration_value(name, t).map(Value::Integer),
            None => Err(bad(expected)),
        }
    }
}

/// The fmiVersion of a description (root element checked), before any version's parse.
fn fmi_version(file: &Path, xml: &str) -> Result<String, FmuError> {
    let err = |problem: String| FmuError::Description { file: file.to_owned(), problem };
    let doc = roxmltree::Document::parse(xml).map_err(|e| err(format!("malformed XML ({e})")))?;
    let root = doc.root_element();
    if root.tag_name().name() != "fmiModelDescription" {
        return Err(err(format!("root element is <{}>, not <fmiModelDescription>", root.tag_name().name())));
    }
    let version = root.attribute("fmiVersion").unwrap_or("").to_owned();
    let known = version == "2.0" || version.starts_with("2.0.") || version == "3.0" || version.starts_with("3.0.");
    if !known {
        return Err(FmuError::UnsupportedVersion { file: file.to_owned(), version });
    }
    Ok(version)
}

fn check_model_identifier(file: &Path, id: &str) -> Result<(), FmuError> {
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return Err(FmuError::Description {
            file: file.to_owned(),
            problem: format!("modelIdentifier '{id}' is not a valid C identifier"),
        });
    }
    Ok(())
}

/// dlopen `rel` under the crash guard, armed before the library's constructors run: a library that
/// aborts while it loads is named like one that crashes in a call.
fn open_guarded<T>(id: &str, rel: &Path, options: &LoadOptions, open: impl FnOnce() -> T) -> T {
    let label = format!("'{id}' (loading {})", rel.display());
    let slot = guard::acquire(&label, options.call_timeout);
    slot.enter(1, Call::Load);
    let r = open();
    slot.leave();
    guard::release(slot);
    r
}

fn load2(file: &Path, dir: tempfile::TempDir, xml: &str, options: &LoadOptions) -> Result<FmuInner, FmuError> {
    let desc_err = |problem: String| FmuError::Description { file: file.to_owned(), problem };
    // Our own pre-check gives clear messages for what the schema parse would only call a
    // mismatch, and reads what fmi-schema drops (absent vs. empty `dependencies`,
    // Enumeration start values).
    let extra = catch(file, "parsing", || description_extras(file, xml))?;

    let import: Fmi2Import = catch(file, "parsing", || {
        Fmi2Import::new(dir, xml).map_err(|e| desc_err(format!("does not match the FMI 2.0 schema: {e}")))
    })?;
    let md = import.model_description();
    let cs = md
        .co_simulation
        .as_ref()
        .ok_or_else(|| FmuError::NotCoSimulation { file: file.to_owned(), me_only: md.model_exchange.is_some() })?;
    let model_identifier = cs.model_identifier.clone();
    check_model_identifier(file, &model_identifier)?;

    let rel = import.shared_lib_path(&model_identifier).map_err(|e| FmuError::Unsupported {
        file: file.to_owned(),
        what: format!("this platform has no FMI 2.0 binary folder ({e})"),
    })?;
    if !import.archive_path().join(&rel).is_file() {
        return Err(FmuError::MissingBinary { file: file.to_owned(), expected: rel });
    }

    let variables = build_variables(file, md, &extra)?;
    let resource_uri = file_uri(&import.archive_path().join("resources"));

    // Isolated, the binary is loaded by the child process only (an ELF constructor that
    // aborts kills the child, not this process).
    let (binding, fns) = if options.isolate.is_some() {
        (None, None)
    } else {
        let binding = open_guarded(&model_identifier, &rel, options, || import.binding(&model_identifier));
        let binding = binding.map_err(|e| FmuError::Dlopen {
            file: file.to_owned(),
            library: rel.clone(),
            // With its sources: the dlerror text is one (libloading says only "dlopen failed").
            message: crate::util::error_text(&e),
        })?;
        let fns = bind_all(&binding).map_err(|missing| FmuError::MissingFunctions {
            file: file.to_owned(),
            library: rel.clone(),
            version: "2.0",
            missing,
        })?;
        (Some(Library::V2(binding)), Some(Fns::V2(fns)))
    };

    let de = md.default_experiment.as_ref();
    Ok(FmuInner {
        fns,
        path: file.to_owned(),
        model_name: md.model_name.clone(),
        guid: md.guid.clone(),
        can_get_set_state: cs.can_get_and_set_fmu_state.unwrap_or(false),
        can_handle_variable_step: cs.can_handle_variable_communication_step_size.unwrap_or(false),
        default_experiment: DefaultExperiment {
            start_time: de.and_then(|d| d.start_time),
            stop_time: de.and_then(|d| d.stop_time),
            tolerance: de.and_then(|d| d.tolerance),
            step_size: de.and_then(|d| d.step_size),
        },
        model_identifier,
        resource_uri,
        interface: None,
        clock: None,
        enum_vrs: Vec::new(),
        variables,
        enumeration_types: extra.enumeration_types,
        declared_types: extra.declared_types,
        options: options.clone(),
        _binding: binding,
        _import: Archive::V2(import),
    })
}

fn load3(file: &Path, dir: tempfile::TempDir, xml: &str, options: &LoadOptions) -> Result<FmuInner, FmuError> {
    let doc = roxmltree::Document::parse(xml)
        .map_err(|e| FmuError::Description { file: file.to_owned(), problem: format!("malformed XML ({e})") })?;
    let d = fmi3::parse(file, doc.root_element(), options.interface)?;
    check_model_identifier(file, &d.model_identifier)?;
    // FMI 3.0 platform tuple (section 2.5.1.1): <arch>-<os>.
    let rel = PathBuf::from(format!("binaries/x86_64-linux/{}.so", d.model_identifier));
    let library = dir.path().join(&rel);
    if !library.is_file() {
        return Err(FmuError::MissingBinary { file: file.to_owned(), expected: rel });
    }
    // FMI 3.0 resourcePath: an absolute native path with a trailing separator.
    let resource_uri = format!("{}/", dir.path().join("resources").display());
    let (binding, fns) = if options.isolate.is_some() {
        (None, None)
    } else {
        // SAFETY: loading runs the library's initialisers: an FMU's binary is trusted to be an FMI 3.0
        // library (that is what importing it means); a crash in them is caught by the guard.
        let lib = open_guarded(&d.model_identifier, &rel, options, || unsafe { libloading::Library::new(&library) })
            .map_err(|e| FmuError::Dlopen {
                file: file.to_owned(),
                library: rel.clone(),
                message: crate::util::error_text(&e),
            })?;
        let fns = fmi3::bind(&lib, d.interface).map_err(|missing| FmuError::MissingFunctions {
            file: file.to_owned(),
            library: rel.clone(),
            version: "3.0",
            missing,
        })?;
        (Some(Library::V3(lib)), Some(Fns::V3(fns)))
    };
    let mut enum_vrs: Vec<u32> = d.variables.iter().filter(|v| v.ty == VarType::Enumeration).map(|v| v.vr).collect();
    enum_vrs.sort_unstable();
    Ok(FmuInner {
        fns,
        path: file.to_owned(),
        model_name: d.model_name,
        model_identifier: d.model_identifier,
        guid: d.token,
        resource_uri,
        interface: Some(d.interface),
        clock: d.clock,
        enum_vrs,
        variables: d.variables,
        enumeration_types: d.enumeration_types,
        declared_types: d.declared_types,
        can_get_set_state: d.can_get_set_state,
        can_handle_variable_step: d.can_handle_variable_step,
        default_experiment: d.default_experiment,
        options: options.clone(),
        _binding: binding,
        _import: Archive::V3(dir),
    })
}

/// The names among `options` close to `name`, nearest first: a case-insensitive edit distance of at
/// most max(2, len / 3). The one rule behind every "did you mean" of the harness.
pub fn close_names<'a>(name: &str, options: impl IntoIterator<Item = &'a str>) -> Vec<&'a str> {
    let lower = name.to_lowercase();
    let mut close: Vec<(usize, &str)> = options
        .into_iter()
        .map(|o| (edit_distance(&o.to_lowercase(), &lower), o))
        .filter(|(d, _)| *d <= 2.max(name.chars().count() / 3))
        .collect();
    close.sort();
    close.into_iter().map(|(_, o)| o).collect()
}

pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + (ca != *cb) as usize).min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// file:// URI of a directory, percent-encoding what is not unreserved (fmi2Instantiate's
/// fmuResourceLocation).
fn file_uri(p: &Path) -> String {
    use std::os::unix::ffi::OsStrExt;
    let mut s = String::from("file://");
    for &c in p.as_os_str().as_bytes() {
        if c.is_ascii_alphanumeric() || b"/-._~".contains(&c) {
            s.push(c as char);
        } else {
            s.push_str(&format!("%{c:02X}"));
        }
    }
    s.push('/');
    s
}

struct Extras {
    /// Per ModelVariables index (0-based): Enumeration start.
    enum_start: Vec<Option<i32>>,
    /// Per ModelVariables index (0-based): a Real's start as Rust parses it (correctly rounded; the
    /// schema crate's parse can be one ulp off: it reads 0.503 as 0.5029999999999999).
    real_start: Vec<Option<f64>>,
    /// Per ModelVariables index (0-based): Enumeration declaredType.
    declared_types: Vec<Option<String>>,
    /// Per ModelVariables index (0-based): the declared (min, max) of a Real or Integer.
    ranges: Vec<(Option<f64>, Option<f64>)>,
    enumeration_types: Vec<EnumerationType>,
    /// (1-based index, dependencies) for ModelStructure/Outputs.
    output_deps: Vec<(usize, Option<Vec<usize>>)>,
}

fn child<'a, 'i>(n: roxmltree::Node<'a, 'i>, tag: &str) -> Option<roxmltree::Node<'a, 'i>> {
    n.children().find(|c| c.has_tag_name(tag))
}

fn description_extras(file: &Path, xml: &str) -> Result<Extras, FmuError> {
    let err = |problem: String| FmuError::Description { file: file.to_owned(), problem };
    let doc = roxmltree::Document::parse(xml).map_err(|e| err(format!("malformed XML ({e})")))?;
    let root = doc.root_element();
    if root.tag_name().name() != "fmiModelDescription" {
        return Err(err(format!("root element is <{}>, not <fmiModelDescription>", root.tag_name().name())));
    }
    let version = root.attribute("fmiVersion").unwrap_or("");
    if version != "2.0" && !version.starts_with("2.0.") {
        return Err(FmuError::UnsupportedVersion { file: file.to_owned(), version: version.to_owned() });
    }
    if child(root, "CoSimulation").is_none() {
        return Err(FmuError::NotCoSimulation {
            file: file.to_owned(),
            me_only: child(root, "ModelExchange").is_some(),
        });
    }
    // Read leniently: an Item without a name or an integer value is left out (the schema parse below
    // judges the file; this only collects what the SSP writer needs).
    let mut enumeration_types = Vec::new();
    if let Some(td) = child(root, "TypeDefinitions") {
        for st in td.children().filter(|c| c.has_tag_name("SimpleType")) {
            let (Some(name), Some(e)) = (st.attribute("name"), child(st, "Enumeration")) else { continue };
            let items = e
                .children()
                .filter(|c| c.has_tag_name("Item"))
                .filter_map(|it| Some((it.attribute("name")?.to_owned(), it.attribute("value")?.trim().parse().ok()?)))
                .collect();
            enumeration_types.push(EnumerationType { name: name.to_owned(), items });
        }
    }
    let mut enum_start = Vec::new();
    let mut real_start = Vec::new();
    let mut declared_types = Vec::new();
    let mut ranges = Vec::new();
    if let Some(mv) = child(root, "ModelVariables") {
        for sv in mv.children().filter(|c| c.has_tag_name("ScalarVariable")) {
            let num = child(sv, "Real").or_else(|| child(sv, "Integer"));
            let bound = |a: &str| num.and_then(|e| e.attribute(a)).and_then(|s| parse_xsd_double(s.trim()));
            ranges.push((bound("min"), bound("max")));
            real_start
                .push(child(sv, "Real").and_then(|e| e.attribute("start")).and_then(|s| parse_xsd_double(s.trim())));
            declared_types.push(child(sv, "Enumeration").and_then(|e| e.attribute("declaredType")).map(str::to_owned));
            let start = child(sv, "Enumeration").and_then(|e| e.attribute("start")).map(|s| {
                s.trim().parse::<i32>().map_err(|_| {
                    err(format!(
                        "variable '{}': Enumeration start '{s}' is not an integer",
                        sv.attribute("name").unwrap_or("?")
                    ))
                })
            });
            enum_start.push(start.transpose()?);
        }
    }
    let mut output_deps = Vec::new();
    if let Some(outs) = child(root, "ModelStructure").and_then(|ms| child(ms, "Outputs")) {
        for u in outs.children().filter(|c| c.has_tag_name("Unknown")) {
            let idx = u
                .attribute("index")
                .and_then(|s| s.trim().parse::<usize>().ok())
                .ok_or_else(|| err("ModelStructure/Outputs/Unknown without a valid index".into()))?;
            let deps = match u.attribute("dependencies") {
                None => None,
                Some(s) => Some(
                    s.split_whitespace()
                        .map(|d| d.parse::<usize>())
                        .collect::<Result<Vec<_>, _>>()
                        .map_err(|_| err(format!("Outputs/Unknown index={idx}: bad dependencies '{s}'")))?,
                ),
            };
            output_deps.push((idx, deps));
        }
    }
    Ok(Extras { enum_start, real_start, declared_types, ranges, enumeration_types, output_deps })
}

/// An xsd:double as Rust reads it (NaN, INF, -INF included).
fn parse_xsd_double(s: &str) -> Option<f64> {
    match s {
        "NaN" => Some(f64::NAN),
        "INF" => Some(f64::INFINITY),
        "-INF" => Some(f64::NEG_INFINITY),
        _ => s.parse().ok(),
    }
}

fn build_variables(file: &Path, md: &schema::Fmi2ModelDescription, extra: &Extras) -> Result<Vec<Variable>, FmuError> {
    let mut vars = Vec::with_capacity(md.model_variables.variables.len());
    for (i, sv) in md.model_variables.variables.iter().enumerate() {
        let (ty, start) = match &sv.elem {
            schema::ScalarVariableElement::Real(r) => {
                (VarType::Real, r.start.map(|v| Value::Real(extra.real_start.get(i).copied().flatten().unwrap_or(v))))
            }
            schema::ScalarVariableElement::Integer(r) => (VarType::Integer, r.start.map(Value::Integer)),
            schema::ScalarVariableElement::Boolean(r) => (VarType::Boolean, r.start.map(Value::Boolean)),
            schema::ScalarVariableElement::Enumeration => {
                (VarType::Enumeration, extra.enum_start.get(i).copied().flatten().map(Value::Integer))
            }
            schema::ScalarVariableElement::String => (VarType::String, None),
        };
        vars.push(Variable {
            name: sv.name.clone(),
            vr: sv.value_reference,
            ty,
            causality: match sv.causality {
                schema::Causality::Parameter => Causality::Parameter,
                schema::Causality::CalculatedParameter => Causality::CalculatedParameter,
                schema::Causality::Input => Causality::Input,
                schema::Causality::Output => Causality::Output,
                schema::Causality::Local => Causality::Local,
                schema::Causality::Independent => Causality::Independent,
            },
            variability: match sv.variability.unwrap_or_default() {
                schema::Variability::Constant => Variability::Constant,
                schema::Variability::Fixed => Variability::Fixed,
                schema::Variability::Tunable => Variability::Tunable,
                schema::Variability::Discrete => Variability::Discrete,
                schema::Variability::Continuous => Variability::Continuous,
            },
            initial: sv.initial.as_ref().map(|i| match i {
                schema::Initial::Exact => Initial::Exact,
                schema::Initial::Approx => Initial::Approx,
                schema::Initial::Calculated => Initial::Calculated,
            }),
            start,
            min: extra.ranges.get(i).and_then(|r| r.0),
            max: extra.ranges.get(i).and_then(|r| r.1),
            description: sv.description.clone(),
            index: i + 1,
            dependencies: None,
        });
    }
    for (idx, deps) in &extra.output_deps {
        let v = vars.get_mut(idx.wrapping_sub(1)).ok_or_else(|| FmuError::Description {
            file: file.to_owned(),
            problem: format!("ModelStructure/Outputs refers to variable index {idx}, which does not exist"),
        })?;
        v.dependencies = deps.clone();
    }
    Ok(vars)
}

/// Check every FMI 2.0 CS function and copy the ones we call; `Err` lists every missing name.
fn bind_all(bd: &b::Fmi2Binding) -> Result<Fns2, Vec<&'static str>> {
    let mut missing = Vec::new();
    macro_rules! check {
        ($($f:ident),* $(,)?) => { $( if bd.$f.is_err() { missing.push(stringify!($f)); } )* };
    }
    // The 25 common functions, then the 9 co-simulation functions (FMI 2.0 sections 2.1, 4.2).
    check!(
        fmi2GetTypesPlatform,
        fmi2GetVersion,
        fmi2SetDebugLogging,
        fmi2Instantiate,
        fmi2FreeInstance,
        fmi2SetupExperiment,
        fmi2EnterInitializationMode,
        fmi2ExitInitializationMode,
        fmi2Terminate,
        fmi2Reset,
        fmi2GetReal,
        fmi2GetInteger,
        fmi2GetBoolean,
        fmi2GetString,
        fmi2SetReal,
        fmi2SetInteger,
        fmi2SetBoolean,
        fmi2SetString,
        fmi2GetFMUstate,
        fmi2SetFMUstate,
        fmi2FreeFMUstate,
        fmi2SerializedFMUstateSize,
        fmi2SerializeFMUstate,
        fmi2DeSerializeFMUstate,
        fmi2GetDirectionalDerivative,
        fmi2SetRealInputDerivatives,
        fmi2GetRealOutputDerivatives,
        fmi2DoStep,
        fmi2CancelStep,
        fmi2GetStatus,
        fmi2GetRealStatus,
        fmi2GetIntegerStatus,
        fmi2GetBooleanStatus,
        fmi2GetStringStatus,
    );
    if !missing.is_empty() {
        return Err(missing);
    }
    macro_rules! get {
        ($f:ident) => {
            match &bd.$f {
                Ok(f) => *f,
                Err(_) => return Err(vec![stringify!($f)]),
            }
        };
    }
    Ok(Fns2 {
        get_types_platform: get!(fmi2GetTypesPlatform),
        get_version: get!(fmi2GetVersion),
        instantiate: get!(fmi2Instantiate),
        free_instance: get!(fmi2FreeInstance),
        setup_experiment: get!(fmi2SetupExperiment),
        enter_initialization_mode: get!(fmi2EnterInitializationMode),
        exit_initialization_mode: get!(fmi2ExitInitializationMode),
        terminate: get!(fmi2Terminate),
        reset: get!(fmi2Reset),
        get_real: get!(fmi2GetReal),
        get_integer: get!(fmi2GetInteger),
        get_boolean: get!(fmi2GetBoolean),
        set_real: get!(fmi2SetReal),
        set_integer: get!(fmi2SetInteger),
        set_boolean: get!(fmi2SetBoolean),
        get_fmu_state: get!(fmi2GetFMUstate),
        set_fmu_state: get!(fmi2SetFMUstate),
        free_fmu_state: get!(fmi2FreeFMUstate),
        do_step: get!(fmi2DoStep),
        cancel_step: get!(fmi2CancelStep),
        get_real_status: get!(fmi2GetRealStatus),
        get_boolean_status: get!(fmi2GetBooleanStatus),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uri_escapes() {
        assert_eq!(file_uri(Path::new("/tmp/a b/r")), "file:///tmp/a%20b/r/");
    }

    #[test]
    fn distance() {
        assert_eq!(edit_distance("x_ref", "x_rfe"), 2);
        // One rule for every "did you mean": case-insensitive, nearest first, within max(2, len / 3).
        assert_eq!(close_names("foscm", ["PID", "FOSMC", "AFOSMC", "SMC"]), ["FOSMC"]);
        assert_eq!(close_names("fosmc", ["AFOSMC", "FOSMC"]), ["FOSMC", "AFOSMC"]);
        assert_eq!(close_names("smc-bl", ["SMC-BL", "SMC"]), ["SMC-BL"]);
        assert_eq!(close_names("x_ref", ["x_rfe", "dx_ref", "u"]), ["dx_ref", "x_rfe"]);
        assert!(close_names("completely_other", ["x_ref", "u"]).is_empty());
        assert_eq!(edit_distance("", "ab"), 2);
    }
}
