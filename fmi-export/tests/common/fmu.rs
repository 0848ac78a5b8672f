//! The 34 FMI 2.0 functions, declared as an importer sees them (by their C names, so linking proves the
//! `export_fmu!` of the test binary emits each), and a small instance wrapper. Include only in a test binary
//! that calls `fmi_export::export_fmu!` once.
#![allow(dead_code, clippy::too_many_arguments)]
use crate::common::{fmi_test_logger, Log};
use fmi_export::types::*;
use std::ffi::{CStr, CString};
use std::os::raw::c_char;
use std::ptr::{null, null_mut};

extern "C" {
    pub fn fmi2GetTypesPlatform() -> *const c_char;
    pub fn fmi2GetVersion() -> *const c_char;
    pub fn fmi2SetDebugLogging(c: fmi2Component, on: fmi2Boolean, n: usize, cats: *const fmi2String) -> fmi2Status;
    pub fn fmi2Instantiate(
        name: fmi2String,
        ty: fmi2Type,
        guid: fmi2String,
        res: fmi2String,
        f: *const fmi2CallbackFunctions,
        visible: fmi2Boolean,
        logging: fmi2Boolean,
    ) -> fmi2Component;
    pub fn fmi2FreeInstance(c: fmi2Component);
    pub fn fmi2SetupExperiment(
        c: fmi2Component,
        tol_def: fmi2Boolean,
        tol: fmi2Real,
        t0: fmi2Real,
        stop_def: fmi2Boolean,
        stop: fmi2Real,
    ) -> fmi2Status;
    pub fn fmi2EnterInitializationMode(c: fmi2Component) -> fmi2Status;
    pub fn fmi2ExitInitializationMode(c: fmi2Component) -> fmi2Status;
    pub fn fmi2Terminate(c: fmi2Component) -> fmi2Status;
    pub fn fmi2Reset(c: fmi2Component) -> fmi2Status;
    pub fn fmi2GetReal(c: fmi2Component, vr: *const u32, n: usize, v: *mut f64) -> fmi2Status;
    pub fn fmi2GetInteger(c: fmi2Component, vr: *const u32, n: usize, v: *mut i32) -> fmi2Status;
    pub fn fmi2GetBoolean(c: fmi2Component, vr: *const u32, n: usize, v: *mut i32) -> fmi2Status;
    pub fn fmi2GetString(c: fmi2Component, vr: *const u32, n: usize, v: *mut fmi2String) -> fmi2Status;
    pub fn fmi2SetReal(c: fmi2Component, vr: *const u32, n: usize, v: *const f64) -> fmi2Status;
    pub fn fmi2SetInteger(c: fmi2Component, vr: *const u32, n: usize, v: *const i32) -> fmi2Status;
    pub fn fmi2SetBoolean(c: fmi2Component, vr: *const u32, n: usize, v: *const i32) -> fmi2Status;
    pub fn fmi2SetString(c: fmi2Component, vr: *const u32, n: usize, v: *const fmi2String) -> fmi2Status;
    pub fn fmi2GetFMUstate(c: fmi2Component, s: *mut fmi2FMUstate) -> fmi2Status;
    pub fn fmi2SetFMUstate(c: fmi2Component, s: fmi2FMUstate) -> fmi2Status;
    pub fn fmi2FreeFMUstate(c: fmi2Component, s: *mut fmi2FMUstate) -> fmi2Status;
    pub fn fmi2SerializedFMUstateSize(c: fmi2Component, s: fmi2FMUstate, size: *mut usize) -> fmi2Status;
    pub fn fmi2SerializeFMUstate(c: fmi2Component, s: fmi2FMUstate, buf: *mut fmi2Byte, size: usize) -> fmi2Status;
    pub fn fmi2DeSerializeFMUstate(
        c: fmi2Component,
        buf: *const fmi2Byte,
        size: usize,
        s: *mut fmi2FMUstate,
    ) -> fmi2Status;
    pub fn fmi2GetDirectionalDerivative(
        c: fmi2Component,
        u: *const u32,
        nu: usize,
        z: *const u32,
        nz: usize,
        dv: *const f64,
        dz: *mut f64,
    ) -> fmi2Status;
    pub fn fmi2SetRealInputDerivatives(
        c: fmi2Component,
        vr: *const u32,
        n: usize,
        order: *const i32,
        v: *const f64,
    ) -> fmi2Status;
    pub fn fmi2GetRealOutputDerivatives(
        c: fmi2Component,
        vr: *const u32,
        n: usize,
        order: *const i32,
        v: *mut f64,
    ) -> fmi2Status;
    pub fn fmi2DoStep(c: fmi2Component, t: fmi2Real, h: fmi2Real, no_prior: fmi2Boolean) -> fmi2Status;
    pub fn fmi2CancelStep(c: fmi2Component) -> fmi2Status;
    pub fn fmi2GetStatus(c: fmi2Component, k: fmi2StatusKind, v: *mut fmi2Status) -> fmi2Status;
    pub fn fmi2GetRealStatus(c: fmi2Component, k: fmi2StatusKind, v: *mut f64) -> fmi2Status;
    pub fn fmi2GetIntegerStatus(c: fmi2Component, k: fmi2StatusKind, v: *mut i32) -> fmi2Status;
    pub fn fmi2GetBooleanStatus(c: fmi2Component, k: fmi2StatusKind, v: *mut i32) -> fmi2Status;
    pub fn fmi2GetStringStatus(c: fmi2Component, k: fmi2StatusKind, v: *mut fmi2String) -> fmi2Status;
    pub fn fmi_export_model_description(overrides: *const c_char, buf: *mut c_char, len: usize) -> isize;
    pub fn fmi_export_documentation(buf: *mut c_char, len: usize) -> isize;
}

/// The address of every FMI 2.0 function by name: referencing them all makes the link fail if one is missing.
pub fn all_functions() -> Vec<(&'static str, *const ())> {
    vec![
        ("fmi2GetTypesPlatform", fmi2GetTypesPlatform as *const ()),
        ("fmi2GetVersion", fmi2GetVersion as *const ()),
        ("fmi2SetDebugLogging", fmi2SetDebugLogging as *const ()),
        ("fmi2Instantiate", fmi2Instantiate as *const ()),
        ("fmi2FreeInstance", fmi2FreeInstance as *const ()),
        ("fmi2SetupExperiment", fmi2SetupExperiment as *const ()),
        ("fmi2EnterInitializationMode", fmi2EnterInitializationMode as *const ()),
        ("fmi2ExitInitializationMode", fmi2ExitInitializationMode as *const ()),
        ("fmi2Terminate", fmi2Terminate as *const ()),
        ("fmi2Reset", fmi2Reset as *const ()),
        ("fmi2GetReal", fmi2GetReal as *const ()),
        ("fmi2GetInteger", fmi2GetInteger as *const ()),
        ("fmi2GetBoolean", fmi2GetBoolean as *const ()),
        ("fmi2GetString", fmi2GetString as *const ()),
        ("fmi2SetReal", fmi2SetReal as *const ()),
        ("fmi2SetInteger", fmi2SetInteger as *const ()),
        ("fmi2SetBoolean", fmi2SetBoolean as *const ()),
        ("fmi2SetString", fmi2SetString as *const ()),
        ("fmi2GetFMUstate", fmi2GetFMUstate as *const ()),
        ("fmi2SetFMUstate", fmi2SetFMUstate as *const ()),
        ("fmi2FreeFMUstate", fmi2FreeFMUstate as *const ()),
        ("fmi2SerializedFMUstateSize", fmi2SerializedFMUstateSize as *const ()),
        ("fmi2SerializeFMUstate", fmi2SerializeFMUstate as *const ()),
        ("fmi2DeSerializeFMUstate", fmi2DeSerializeFMUstate as *const ()),
        ("fmi2GetDirectionalDerivative", fmi2GetDirectionalDerivative as *const ()),
        ("fmi2SetRealInputDerivatives", fmi2SetRealInputDerivatives as *const ()),
        ("fmi2GetRealOutputDerivatives", fmi2GetRealOutputDerivatives as *const ()),
        ("fmi2DoStep", fmi2DoStep as *const ()),
        ("fmi2CancelStep", fmi2CancelStep as *const ()),
        ("fmi2GetStatus", fmi2GetStatus as *const ()),
        ("fmi2GetRealStatus", fmi2GetRealStatus as *const ()),
        ("fmi2GetIntegerStatus", fmi2GetIntegerStatus as *const ()),
        ("fmi2GetBooleanStatus", fmi2GetBooleanStatus as *const ()),
        ("fmi2GetStringStatus", fmi2GetStringStatus as *const ()),
    ]
}

#[allow(unused_imports)]
pub use fmi2Status::{Discard, Error, Fatal, Warning, OK};

/// One instance with its own log; freed on drop.
pub struct Fmu {
    pub c: fmi2Component,
    pub log: Box<Log>,
    callbacks: Box<fmi2CallbackFunctions>,
}

pub struct Options<'a> {
    pub name: &'a str,
    pub ty: fmi2Type,
    pub guid: &'a str,
    pub resources: Option<String>,
    pub logging_on: bool,
}

impl<'a> Options<'a> {
    pub fn new(guid: &'a str) -> Self {
        Options { name: "inst", ty: fmi2Type::CoSimulation, guid, resources: None, logging_on: false }
    }
}

/// Instantiates; on NULL returns the log so that the test can check the reason given.
pub fn try_instantiate(o: &Options) -> Result<Fmu, Box<Log>> {
    let log = Box::<Log>::default();
    let callbacks = Box::new(fmi2CallbackFunctions {
        logger: Some(fmi_test_logger),
        allocate_memory: None,
        free_memory: None,
        step_finished: None,
        component_environment: &*log as *const Log as *mut _,
    });
    let name = CString::new(o.name).unwrap();
    let guid = CString::new(o.guid).unwrap();
    let res = o.resources.as_ref().map(|r| CString::new(r.as_str()).unwrap());
    // SAFETY: valid C strings (or NULL resources) and callbacks that outlive the component: they move into the
    // returned Fmu with it.
    let c = unsafe {
        fmi2Instantiate(
            name.as_ptr(),
            o.ty,
            guid.as_ptr(),
            res.as_ref().map_or(null(), |r| r.as_ptr()),
            &*callbacks,
            FMI2_FALSE,
            o.logging_on as fmi2Boolean,
        )
    };
    if c.is_null() {
        Err(log)
    } else {
        Ok(Fmu { c, log, callbacks })
    }
}

impl Fmu {
    pub fn new(guid: &str) -> Fmu {
        try_instantiate(&Options::new(guid)).unwrap_or_else(|log| panic!("instantiate failed: {:?}", log.entries()))
    }
    /// Instantiated -> SetupExperiment(t0) -> InitializationMode -> StepComplete.
    pub fn initialized(guid: &str, t0: f64) -> Fmu {
        let f = Fmu::new(guid);
        assert_eq!(f.setup(t0, None), OK);
        assert_eq!(f.enter(), OK);
        assert_eq!(f.exit(), OK);
        f
    }
    pub fn setup(&self, t0: f64, stop: Option<f64>) -> fmi2Status {
        // SAFETY: `self.c` is the live component this Fmu owns (freed only by Drop); the other arguments are plain
        // values or valid out-pointers.
        unsafe { fmi2SetupExperiment(self.c, FMI2_FALSE, 0.0, t0, stop.is_some() as i32, stop.unwrap_or(0.0)) }
    }
    pub fn enter(&self) -> fmi2Status {
        // SAFETY: `self.c` is the live component this Fmu owns (freed only by Drop); the other arguments are plain
        // values or valid out-pointers.
        unsafe { fmi2EnterInitializationMode(self.c) }
    }
    pub fn exit(&self) -> fmi2Status {
        // SAFETY: `self.c` is the live component this Fmu owns (freed only by Drop); the other arguments are plain
        // values or valid out-pointers.
        unsafe { fmi2ExitInitializationMode(self.c) }
    }
    pub fn step(&self, t: f64, h: f64) -> fmi2Status {
        // SAFETY: `self.c` is the live component this Fmu owns (freed only by Drop); the other arguments are plain
        // values or valid out-pointers.
        unsafe { fmi2DoStep(self.c, t, h, FMI2_TRUE) }
    }
    pub fn terminate(&self) -> fmi2Status {
        // SAFETY: `self.c` is the live component this Fmu owns (freed only by Drop); the other arguments are plain
        // values or valid out-pointers.
        unsafe { fmi2Terminate(self.c) }
    }
    pub fn reset(&self) -> fmi2Status {
        // SAFETY: `self.c` is the live component this Fmu owns (freed only by Drop); the other arguments are plain
        // values or valid out-pointers.
        unsafe { fmi2Reset(self.c) }
    }
    pub fn get_real(&self, vrs: &[u32]) -> (fmi2Status, Vec<f64>) {
        let mut v = vec![f64::NAN; vrs.len()];
        // SAFETY: `self.c` is the live component this Fmu owns (freed only by Drop); `vrs` and `v` both hold
        // `vrs.len()` elements.
        let s = unsafe { fmi2GetReal(self.c, vrs.as_ptr(), vrs.len(), v.as_mut_ptr()) };
        (s, v)
    }
    /// One Real that must read OK.
    #[track_caller]
    pub fn real(&self, vr: u32) -> f64 {
        let (s, v) = self.get_real(&[vr]);
        assert_eq!(s, OK, "fmi2GetReal({vr}): {:?}", self.log.entries());
        v[0]
    }
    pub fn get_integer(&self, vrs: &[u32]) -> (fmi2Status, Vec<i32>) {
        let mut v = vec![i32::MIN; vrs.len()];
        // SAFETY: `self.c` is the live component this Fmu owns (freed only by Drop); `vrs` and `v` both hold
        // `vrs.len()` elements.
        let s = unsafe { fmi2GetInteger(self.c, vrs.as_ptr(), vrs.len(), v.as_mut_ptr()) };
        (s, v)
    }
    pub fn get_boolean(&self, vrs: &[u32]) -> (fmi2Status, Vec<i32>) {
        let mut v = vec![-1; vrs.len()];
        // SAFETY: `self.c` is the live component this Fmu owns (freed only by Drop); `vrs` and `v` both hold
        // `vrs.len()` elements.
        let s = unsafe { fmi2GetBoolean(self.c, vrs.as_ptr(), vrs.len(), v.as_mut_ptr()) };
        (s, v)
    }
    pub fn set_real(&self, vrs: &[u32], v: &[f64]) -> fmi2Status {
        assert_eq!(vrs.len(), v.len());
        // SAFETY: `self.c` is the live component this Fmu owns (freed only by Drop); `vrs` and `v` both hold
        // `vrs.len()` elements.
        unsafe { fmi2SetReal(self.c, vrs.as_ptr(), vrs.len(), v.as_ptr()) }
    }
    pub fn set_integer(&self, vrs: &[u32], v: &[i32]) -> fmi2Status {
        assert_eq!(vrs.len(), v.len());
        // SAFETY: `self.c` is the live component this Fmu owns (freed only by Drop); `vrs` and `v` both hold
        // `vrs.len()` elements.
        unsafe { fmi2SetInteger(self.c, vrs.as_ptr(), vrs.len(), v.as_ptr()) }
    }
    pub fn set_boolean(&self, vrs: &[u32], v: &[i32]) -> fmi2Status {
        assert_eq!(vrs.len(), v.len());
        // SAFETY: `self.c` is the live component this Fmu owns (freed only by Drop); `vrs` and `v` both hold
        // `vrs.len()` elements.
        unsafe { fmi2SetBoolean(self.c, vrs.as_ptr(), vrs.len(), v.as_ptr()) }
    }
    pub fn debug_logging(&self, on: bool, cats: &[&str]) -> fmi2Status {
        let owned: Vec<CString> = cats.iter().map(|c| CString::new(*c).unwrap()).collect();
        let ptrs: Vec<fmi2String> = owned.iter().map(|c| c.as_ptr()).collect();
        let p = if ptrs.is_empty() { null() } else { ptrs.as_ptr() };
        // SAFETY: `self.c` as the other calls; `p` is NULL with n = 0 or points to `ptrs.len()` live C strings.
        unsafe { fmi2SetDebugLogging(self.c, on as i32, ptrs.len(), p) }
    }
    pub fn get_state(&self) -> (fmi2Status, fmi2FMUstate) {
        let mut s: fmi2FMUstate = null_mut();
        // SAFETY: `self.c` is the live component this Fmu owns; the tests pass only NULL or states this FMU made
        // and has not freed, and the buffers hold the sizes passed.
        let st = unsafe { fmi2GetFMUstate(self.c, &mut s) };
        (st, s)
    }
    pub fn set_state(&self, s: fmi2FMUstate) -> fmi2Status {
        // SAFETY: `self.c` is the live component this Fmu owns; the tests pass only NULL or states this FMU made
        // and has not freed, and the buffers hold the sizes passed.
        unsafe { fmi2SetFMUstate(self.c, s) }
    }
    pub fn free_state(&self, s: &mut fmi2FMUstate) -> fmi2Status {
        // SAFETY: `self.c` is the live component this Fmu owns; the tests pass only NULL or states this FMU made
        // and has not freed, and the buffers hold the sizes passed.
        unsafe { fmi2FreeFMUstate(self.c, s) }
    }
    pub fn serialize(&self, s: fmi2FMUstate) -> (fmi2Status, Vec<u8>) {
        let mut size = 0usize;
        // SAFETY: `self.c` is the live component this Fmu owns; the tests pass only NULL or states this FMU made
        // and has not freed, and the buffers hold the sizes passed.
        let st = unsafe { fmi2SerializedFMUstateSize(self.c, s, &mut size) };
        if st != OK {
            return (st, vec![]);
        }
        let mut buf = vec![0u8; size];
        // SAFETY: `self.c` is the live component this Fmu owns; the tests pass only NULL or states this FMU made
        // and has not freed, and the buffers hold the sizes passed.
        let st = unsafe { fmi2SerializeFMUstate(self.c, s, buf.as_mut_ptr() as *mut fmi2Byte, size) };
        (st, buf)
    }
    pub fn deserialize(&self, bytes: &[u8]) -> (fmi2Status, fmi2FMUstate) {
        let mut s: fmi2FMUstate = null_mut();
        // SAFETY: `self.c` is the live component this Fmu owns; the tests pass only NULL or states this FMU made
        // and has not freed, and the buffers hold the sizes passed.
        let st = unsafe { fmi2DeSerializeFMUstate(self.c, bytes.as_ptr() as *const fmi2Byte, bytes.len(), &mut s) };
        (st, s)
    }
    pub fn last_successful_time(&self) -> (fmi2Status, f64) {
        let mut t = f64::NAN;
        // SAFETY: `self.c` is the live component this Fmu owns (freed only by Drop); the other arguments are plain
        // values or valid out-pointers.
        let s = unsafe { fmi2GetRealStatus(self.c, fmi2StatusKind::LastSuccessfulTime, &mut t) };
        (s, t)
    }
}

impl Drop for Fmu {
    fn drop(&mut self) {
        // SAFETY: the component this Fmu owns, freed once, here; nothing uses it afterwards.
        unsafe { fmi2FreeInstance(self.c) };
        let _ = &self.callbacks;
    }
}

pub fn c_str(p: *const c_char) -> String {
    // SAFETY: the FMU's static NUL-terminated version and platform strings (the only callers).
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}
