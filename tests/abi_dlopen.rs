//! The C ABI of the built cdylibs as an importer sees it: dlopen target/release/lib<id>.so (libloading),
//! look the FMI 2.0 functions up by name and call a few. The logger handed to fmi2Instantiate is a real
//! C variadic function (tests/common/logger.c, compiled by build.rs), as in fmpy or OMSimulator.
mod common;

use common::{cdylib, root};
use libloading::Library;
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::ptr::{null, null_mut};

const LIBS: [&str; 3] = ["PiezoStage", "StageController", "TrajectoryGenerator"];

/// A Real output of each: x, u, x_ref.
fn output_vr(name: &str) -> u32 {
    if name == "TrajectoryGenerator" {
        1
    } else {
        10
    }
}

/// The 25 common and 9 co-simulation functions of FMI 2.0 (fmi2Functions.h).
const FMI2_FUNCTIONS: [&str; 34] = [
    "fmi2GetTypesPlatform",
    "fmi2GetVersion",
    "fmi2SetDebugLogging",
    "fmi2Instantiate",
    "fmi2FreeInstance",
    "fmi2SetupExperiment",
    "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode",
    "fmi2Terminate",
    "fmi2Reset",
    "fmi2GetReal",
    "fmi2GetInteger",
    "fmi2GetBoolean",
    "fmi2GetString",
    "fmi2SetReal",
    "fmi2SetInteger",
    "fmi2SetBoolean",
    "fmi2SetString",
    "fmi2GetFMUstate",
    "fmi2SetFMUstate",
    "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize",
    "fmi2SerializeFMUstate",
    "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative",
    // co-simulation
    "fmi2SetRealInputDerivatives",
    "fmi2GetRealOutputDerivatives",
    "fmi2DoStep",
    "fmi2CancelStep",
    "fmi2GetStatus",
    "fmi2GetRealStatus",
    "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus",
    "fmi2GetStringStatus",
];

const MODEL_EXCHANGE: c_int = 0;
const CO_SIMULATION: c_int = 1;
const FMI2_OK: c_int = 0;

type Logger = unsafe extern "C" fn(*mut c_void, *const c_char, c_int, *const c_char, *const c_char, ...);

#[repr(C)]
struct Callbacks {
    logger: Option<Logger>,
    allocate_memory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    free_memory: Option<unsafe extern "C" fn(*mut c_void)>,
    step_finished: Option<unsafe extern "C" fn(*mut c_void, c_int)>,
    component_environment: *mut c_void,
}

/// Mirrors fmi_test_log of logger.c.
#[repr(C)]
struct TestLog {
    text: [u8; 16384],
    len: usize,
    count: c_int,
}

impl TestLog {
    fn new() -> Box<TestLog> {
        Box::new(TestLog { text: [0; 16384], len: 0, count: 0 })
    }
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.text[..self.len]).into_owned()
    }
}

extern "C" {
    fn fmi_test_logger(
        env: *mut c_void,
        instance: *const c_char,
        status: c_int,
        category: *const c_char,
        format: *const c_char,
        ...
    );
}

unsafe extern "C" fn alloc(n: usize, size: usize) -> *mut c_void {
    // SAFETY: calloc takes any sizes (NULL on failure), as FMI 2.0's allocateMemory does.
    unsafe { libc::calloc(n, size) }
}
unsafe extern "C" fn free(p: *mut c_void) {
    // SAFETY: FMI 2.0's freeMemory gets NULL or a pointer from allocateMemory (calloc above), freed once.
    unsafe { libc::free(p) }
}

fn callbacks(log: &mut TestLog) -> Callbacks {
    Callbacks {
        logger: Some(fmi_test_logger),
        allocate_memory: Some(alloc),
        free_memory: Some(free),
        step_finished: None,
        component_environment: log as *mut TestLog as *mut c_void,
    }
}

type Instantiate = unsafe extern "C" fn(
    *const c_char,
    c_int,
    *const c_char,
    *const c_char,
    *const Callbacks,
    c_int,
    c_int,
) -> *mut c_void;

struct Lib {
    name: &'static str,
    lib: Library,
}

impl Lib {
    fn open(name: &'static str) -> Lib {
        let path = cdylib(name);
        // SAFETY: this workspace's own FMU library, whose initialisers only set up Rust statics.
        let lib = unsafe { Library::new(&path) }.unwrap_or_else(|e| panic!("dlopen {}: {e}", path.display()));
        Lib { name, lib }
    }

    fn func<T: Copy>(&self, sym: &str) -> T {
        // SAFETY: every caller names an FMI 2.0 function and gives its C signature as T; the copied pointer
        // is only called while `self.lib` is loaded (the tests keep the Lib to the end).
        *unsafe { self.lib.get::<T>(sym.as_bytes()) }.unwrap_or_else(|e| panic!("{}: no {sym}: {e}", self.name))
    }

    fn string(&self, sym: &str) -> String {
        let f: unsafe extern "C" fn() -> *const c_char = self.func(sym);
        // SAFETY: fmi2GetVersion / fmi2GetTypesPlatform take no argument and return a static C string.
        let p = unsafe { f() };
        assert!(!p.is_null(), "{}: {sym} returned NULL", self.name);
        // SAFETY: non-NULL (asserted above): the static C string FMI 2.0 says these functions return.
        unsafe { CStr::from_ptr(p) }.to_str().expect("UTF-8").to_owned()
    }

    /// The GUID in the committed modelDescription/<id>.xml (what an importer passes).
    fn guid(&self) -> CString {
        let path = root().join("modelDescription").join(format!("{}.xml", self.name));
        let xml = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let start = xml.find("guid=\"").expect("guid attribute") + 6;
        let len = xml[start..].find('"').expect("closing quote");
        CString::new(&xml[start..start + len]).unwrap()
    }

    fn instantiate(&self, ty: c_int, guid: &CStr, cb: *const Callbacks) -> *mut c_void {
        let name = CString::new(format!("{}-test", self.name)).unwrap();
        self.instantiate_named(name.as_ptr(), ty, guid, cb)
    }

    /// fmi2Instantiate with `name` as given: NULL or a C string that outlives the call.
    fn instantiate_named(&self, name: *const c_char, ty: c_int, guid: &CStr, cb: *const Callbacks) -> *mut c_void {
        let f: Instantiate = self.func("fmi2Instantiate");
        // SAFETY: `name` is NULL or a live C string (this method's contract), `guid` a live C string, and
        // `cb` NULL or callbacks the caller keeps alive as long as the component (the tests free it first).
        unsafe { f(name, ty, guid.as_ptr(), null(), cb, 0, 0) }
    }
}

#[test]
fn version_and_types_platform() {
    for name in LIBS {
        let lib = Lib::open(name);
        assert_eq!(lib.string("fmi2GetVersion"), "2.0", "{name}");
        assert_eq!(lib.string("fmi2GetTypesPlatform"), "default", "{name}");
    }
}

#[test]
fn all_34_fmi2_functions_are_exported() {
    for name in LIBS {
        let lib = Lib::open(name);
        let missing: Vec<&str> = FMI2_FUNCTIONS
            .iter()
            .copied()
            // SAFETY: only the symbol's address is looked at, never dereferenced or called.
            .filter(|f| unsafe { lib.lib.get::<*const c_void>(f.as_bytes()) }.map_or(true, |s| s.is_null()))
            .collect();
        assert!(missing.is_empty(), "{name} does not export {missing:?}");
    }
}

/// The right GUID gives an instance that runs one step: the NULLs below are the checks' doing.
#[test]
fn right_guid_instantiates_and_steps() {
    for name in LIBS {
        let lib = Lib::open(name);
        let mut log = TestLog::new();
        let cb = callbacks(&mut log);
        let c = lib.instantiate(CO_SIMULATION, &lib.guid(), &cb);
        assert!(!c.is_null(), "{name}: fmi2Instantiate with the right GUID returned NULL; log:\n{}", log.text());
        type Setup = unsafe extern "C" fn(*mut c_void, c_int, f64, f64, c_int, f64) -> c_int;
        type OneArg = unsafe extern "C" fn(*mut c_void) -> c_int;
        type DoStep = unsafe extern "C" fn(*mut c_void, f64, f64, c_int) -> c_int;
        type GetReal = unsafe extern "C" fn(*mut c_void, *const u32, usize, *mut f64) -> c_int;
        let setup: Setup = lib.func("fmi2SetupExperiment");
        let enter: OneArg = lib.func("fmi2EnterInitializationMode");
        let exit: OneArg = lib.func("fmi2ExitInitializationMode");
        let do_step: DoStep = lib.func("fmi2DoStep");
        let get_real: GetReal = lib.func("fmi2GetReal");
        let terminate: OneArg = lib.func("fmi2Terminate");
        let free_instance: unsafe extern "C" fn(*mut c_void) = lib.func("fmi2FreeInstance");
        let vr = [output_vr(name)];
        let mut v = [f64::NAN];
        // SAFETY: the library's FMI 2.0 functions with their C signatures; `c` is the live component made
        // above (freed last, once), `vr` and `v` hold the one element passed.
        unsafe {
            assert_eq!(setup(c, 0, 0.0, 0.0, 0, 0.0), FMI2_OK, "{name}: fmi2SetupExperiment\n{}", log.text());
            assert_eq!(enter(c), FMI2_OK, "{name}: fmi2EnterInitializationMode\n{}", log.text());
            assert_eq!(exit(c), FMI2_OK, "{name}: fmi2ExitInitializationMode\n{}", log.text());
            assert_eq!(do_step(c, 0.0, 1e-4, 1), FMI2_OK, "{name}: fmi2DoStep\n{}", log.text());
            assert_eq!(get_real(c, vr.as_ptr(), 1, v.as_mut_ptr()), FMI2_OK, "{name}: fmi2GetReal\n{}", log.text());
            assert!(v[0].is_finite(), "{name}: output vr {} = {}", vr[0], v[0]);
            assert_eq!(terminate(c), FMI2_OK, "{name}: fmi2Terminate\n{}", log.text());
            free_instance(c);
        }
    }
}

#[test]
fn wrong_guid_returns_null_and_logs_why() {
    for name in LIBS {
        let lib = Lib::open(name);
        let mut log = TestLog::new();
        let cb = callbacks(&mut log);
        let c = lib.instantiate(CO_SIMULATION, c"{00000000-0000-0000-0000-000000000000}", &cb);
        assert!(c.is_null(), "{name}: fmi2Instantiate accepted a wrong GUID");
        let text = log.text();
        assert!(log.count >= 1 && text.contains("GUID"), "{name}: no log message naming the GUID:\n{text}");
    }
}

#[test]
fn model_exchange_returns_null_and_logs_why() {
    for name in LIBS {
        let lib = Lib::open(name);
        let mut log = TestLog::new();
        let cb = callbacks(&mut log);
        let c = lib.instantiate(MODEL_EXCHANGE, &lib.guid(), &cb);
        assert!(c.is_null(), "{name}: fmi2Instantiate accepted fmi2ModelExchange on a Co-Simulation-only FMU");
        let text = log.text();
        assert!(text.contains("Model Exchange"), "{name}: no log message naming Model Exchange:\n{text}");
    }
}

#[test]
fn null_callbacks_or_logger_return_null() {
    for name in LIBS {
        let lib = Lib::open(name);
        assert!(lib.instantiate(CO_SIMULATION, &lib.guid(), null()).is_null(), "{name}: NULL callbacks accepted");
        let cb = Callbacks {
            logger: None,
            allocate_memory: Some(alloc),
            free_memory: Some(free),
            step_finished: None,
            component_environment: null_mut(),
        };
        assert!(lib.instantiate(CO_SIMULATION, &lib.guid(), &cb).is_null(), "{name}: NULL logger accepted");
    }
}

/// FMI 2.0: instanceName is not NULL and has a character that is not white space.
#[test]
fn null_or_blank_instance_name_returns_null_and_logs_why() {
    for name in LIBS {
        let lib = Lib::open(name);
        for (given, why) in [
            (None, "instanceName is NULL"),
            (Some(c""), "instanceName is empty or only white space"),
            (Some(c" \t"), "instanceName is empty or only white space"),
        ] {
            let mut log = TestLog::new();
            let cb = callbacks(&mut log);
            let c = lib.instantiate_named(given.map_or(null(), CStr::as_ptr), CO_SIMULATION, &lib.guid(), &cb);
            assert!(c.is_null(), "{name}: fmi2Instantiate accepted {given:?} as instanceName");
            let text = log.text();
            assert!(log.count == 1 && text.contains(why), "{name}, {given:?}: expected one message '{why}':\n{text}");
        }
    }
}

/// A library older than its sources is refused, not tested: `cargo test` rebuilds neither the
/// cdylibs nor the FMUs.
#[test]
#[should_panic(expected = "is older than")]
fn a_stale_artifact_is_refused() {
    let f = tempfile::NamedTempFile::new().unwrap();
    f.as_file().set_modified(std::time::UNIX_EPOCH + std::time::Duration::from_secs(1)).unwrap();
    common::assert_current(f.path(), &["models"]);
}
