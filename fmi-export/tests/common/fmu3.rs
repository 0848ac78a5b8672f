//! The FMI 3.0 functions the tests call, declared by their C names (linking proves the test binary's
//! `export_fmu!` emits them), an FMI 3.0 logger, and an instance wrapper like fmu.rs's. Include only in
//! a test binary that calls `fmi_export::export_fmu!` once.
#![allow(dead_code, clippy::too_many_arguments)]
use crate::common::{Entry, Log};
use fmi_export::types::*;
use std::ffi::{CStr, CString};
use std::os::raw::c_char;
use std::ptr::{null, null_mut};

type Vr = *const u32;

extern "C" {
    pub fn fmi3GetVersion() -> *const c_char;
    pub fn fmi3SetDebugLogging(c: fmi3Instance, on: fmi3Boolean, n: usize, cats: *const fmi3String) -> fmi3Status;
    pub fn fmi3InstantiateModelExchange(
        name: fmi3String,
        token: fmi3String,
        res: fmi3String,
        visible: fmi3Boolean,
        logging: fmi3Boolean,
        env: fmi3InstanceEnvironment,
        log: fmi3LogMessageCallback,
    ) -> fmi3Instance;
    pub fn fmi3InstantiateCoSimulation(
        name: fmi3String,
        token: fmi3String,
        res: fmi3String,
        visible: fmi3Boolean,
        logging: fmi3Boolean,
        event_mode_used: fmi3Boolean,
        early_return_allowed: fmi3Boolean,
        required: Vr,
        n_required: usize,
        env: fmi3InstanceEnvironment,
        log: fmi3LogMessageCallback,
        update: fmi3IntermediateUpdateCallback,
    ) -> fmi3Instance;
    pub fn fmi3InstantiateScheduledExecution(
        name: fmi3String,
        token: fmi3String,
        res: fmi3String,
        visible: fmi3Boolean,
        logging: fmi3Boolean,
        env: fmi3InstanceEnvironment,
        log: fmi3LogMessageCallback,
        clock_update: fmi3ClockUpdateCallback,
        lock: fmi3LockPreemptionCallback,
        unlock: fmi3UnlockPreemptionCallback,
    ) -> fmi3Instance;
    pub fn fmi3FreeInstance(c: fmi3Instance);
    pub fn fmi3EnterInitializationMode(
        c: fmi3Instance,
        tol_def: fmi3Boolean,
        tol: f64,
        t0: f64,
        stop_def: fmi3Boolean,
        stop: f64,
    ) -> fmi3Status;
    pub fn fmi3ExitInitializationMode(c: fmi3Instance) -> fmi3Status;
    pub fn fmi3EnterEventMode(c: fmi3Instance) -> fmi3Status;
    pub fn fmi3EnterStepMode(c: fmi3Instance) -> fmi3Status;
    pub fn fmi3Terminate(c: fmi3Instance) -> fmi3Status;
    pub fn fmi3Reset(c: fmi3Instance) -> fmi3Status;
    pub fn fmi3GetFloat64(c: fmi3Instance, vr: Vr, n: usize, v: *mut f64, nv: usize) -> fmi3Status;
    pub fn fmi3SetFloat64(c: fmi3Instance, vr: Vr, n: usize, v: *const f64, nv: usize) -> fmi3Status;
    pub fn fmi3GetInt32(c: fmi3Instance, vr: Vr, n: usize, v: *mut i32, nv: usize) -> fmi3Status;
    pub fn fmi3SetInt32(c: fmi3Instance, vr: Vr, n: usize, v: *const i32, nv: usize) -> fmi3Status;
    pub fn fmi3GetInt64(c: fmi3Instance, vr: Vr, n: usize, v: *mut i64, nv: usize) -> fmi3Status;
    pub fn fmi3SetInt64(c: fmi3Instance, vr: Vr, n: usize, v: *const i64, nv: usize) -> fmi3Status;
    pub fn fmi3GetBoolean(c: fmi3Instance, vr: Vr, n: usize, v: *mut fmi3Boolean, nv: usize) -> fmi3Status;
    pub fn fmi3SetBoolean(c: fmi3Instance, vr: Vr, n: usize, v: *const fmi3Boolean, nv: usize) -> fmi3Status;
    pub fn fmi3GetFloat32(c: fmi3Instance, vr: Vr, n: usize, v: *mut f32, nv: usize) -> fmi3Status;
    pub fn fmi3SetUInt16(c: fmi3Instance, vr: Vr, n: usize, v: *const u16, nv: usize) -> fmi3Status;
    pub fn fmi3GetString(c: fmi3Instance, vr: Vr, n: usize, v: *mut fmi3String, nv: usize) -> fmi3Status;
    pub fn fmi3GetBinary(
        c: fmi3Instance,
        vr: Vr,
        n: usize,
        sizes: *mut usize,
        v: *mut fmi3Binary,
        nv: usize,
    ) -> fmi3Status;
    pub fn fmi3GetClock(c: fmi3Instance, vr: Vr, n: usize, v: *mut fmi3Clock) -> fmi3Status;
    pub fn fmi3SetClock(c: fmi3Instance, vr: Vr, n: usize, v: *const fmi3Clock) -> fmi3Status;
    pub fn fmi3GetFMUState(c: fmi3Instance, s: *mut fmi3FMUState) -> fmi3Status;
    pub fn fmi3SetFMUState(c: fmi3Instance, s: fmi3FMUState) -> fmi3Status;
    pub fn fmi3FreeFMUState(c: fmi3Instance, s: *mut fmi3FMUState) -> fmi3Status;
    pub fn fmi3SerializedFMUStateSize(c: fmi3Instance, s: fmi3FMUState, size: *mut usize) -> fmi3Status;
    pub fn fmi3SerializeFMUState(c: fmi3Instance, s: fmi3FMUState, buf: *mut u8, size: usize) -> fmi3Status;
    pub fn fmi3DeserializeFMUState(c: fmi3Instance, buf: *const u8, size: usize, s: *mut fmi3FMUState) -> fmi3Status;
    pub fn fmi3GetDirectionalDerivative(
        c: fmi3Instance,
        u: Vr,
        nu: usize,
        k: Vr,
        nk: usize,
        seed: *const f64,
        ns: usize,
        sens: *mut f64,
        nsens: usize,
    ) -> fmi3Status;
    pub fn fmi3UpdateDiscreteStates(
        c: fmi3Instance,
        a: *mut fmi3Boolean,
        b: *mut fmi3Boolean,
        d: *mut fmi3Boolean,
        e: *mut fmi3Boolean,
        f: *mut fmi3Boolean,
        t: *mut f64,
    ) -> fmi3Status;
    pub fn fmi3SetTime(c: fmi3Instance, t: f64) -> fmi3Status;
    pub fn fmi3GetNumberOfContinuousStates(c: fmi3Instance, n: *mut usize) -> fmi3Status;
    pub fn fmi3EnterConfigurationMode(c: fmi3Instance) -> fmi3Status;
    pub fn fmi3GetIntervalDecimal(
        c: fmi3Instance,
        vr: Vr,
        n: usize,
        intervals: *mut f64,
        qualifiers: *mut fmi3IntervalQualifier,
    ) -> fmi3Status;
    pub fn fmi3SetIntervalDecimal(c: fmi3Instance, vr: Vr, n: usize, intervals: *const f64) -> fmi3Status;
    pub fn fmi3GetOutputDerivatives(
        c: fmi3Instance,
        vr: Vr,
        n: usize,
        o: *const i32,
        v: *mut f64,
        nv: usize,
    ) -> fmi3Status;
    pub fn fmi3DoStep(
        c: fmi3Instance,
        t: f64,
        h: f64,
        no_prior: fmi3Boolean,
        event: *mut fmi3Boolean,
        terminate: *mut fmi3Boolean,
        early: *mut fmi3Boolean,
        last: *mut f64,
    ) -> fmi3Status;
    pub fn fmi3ActivateModelPartition(c: fmi3Instance, clock: u32, t: f64) -> fmi3Status;
    pub fn fmi_export_model_description3(interface: i32, ov: *const c_char, buf: *mut c_char, len: usize) -> isize;
}

#[allow(unused_imports)]
pub use fmi3Status::{Discard, Error, Fatal, Warning, OK};

/// The FMI 3.0 logMessage: records into the `Log` whose address is the instance environment.
///
/// # Safety
/// `env` is a `*const Log` (or NULL); the strings are C strings or NULL.
pub unsafe extern "C" fn fmi3_test_log(
    env: fmi3InstanceEnvironment,
    status: fmi3Status,
    cat: fmi3String,
    msg: fmi3String,
) {
    let text = |p: *const c_char| {
        if p.is_null() {
            "<NULL>".into()
        } else {
            // SAFETY: a non-NULL string is a C string (this function's contract).
            unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
        }
    };
    let e = Entry {
        instance: String::new(),
        status: status as i32,
        category: text(cat),
        format: String::new(),
        message: text(msg),
    };
    if env.is_null() {
        eprintln!("log without environment: {e:?}");
        return;
    }
    // SAFETY: the `Log` the test gave as instanceEnvironment, alive until the instance is freed.
    unsafe { &*(env as *const Log) }.push(e);
}

/// Which instantiate function.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    CoSimulation,
    ScheduledExecution,
}

pub struct Options3<'a> {
    pub name: &'a str,
    pub kind: Kind,
    pub token: &'a str,
    pub resources: Option<String>,
    pub logging_on: bool,
    pub event_mode_used: bool,
    pub early_return_allowed: bool,
    pub required: Vec<u32>,
}

impl<'a> Options3<'a> {
    pub fn new(token: &'a str) -> Self {
        Options3 {
            name: "inst",
            kind: Kind::CoSimulation,
            token,
            resources: None,
            logging_on: false,
            event_mode_used: false,
            early_return_allowed: false,
            required: Vec::new(),
        }
    }
}

/// One FMI 3.0 instance with its own log; freed on drop.
pub struct Fmu3 {
    pub c: fmi3Instance,
    pub log: Box<Log>,
}

/// Instantiates; on NULL returns the log so that the test can check the reason given.
pub fn try_instantiate3(o: &Options3) -> Result<Fmu3, Box<Log>> {
    let log = Box::<Log>::default();
    let env = &*log as *const Log as *mut _;
    let name = CString::new(o.name).unwrap();
    let token = CString::new(o.token).unwrap();
    let res = o.resources.as_ref().map(|r| CString::new(r.as_str()).unwrap());
    let res = res.as_ref().map_or(null(), |r| r.as_ptr());
    let on = o.logging_on as u8;
    // SAFETY: live C strings (or NULL resources), a logger and an environment (the boxed Log) that outlive
    // the instance: the Log moves into the returned Fmu3 with it.
    let c = unsafe {
        match o.kind {
            Kind::CoSimulation => fmi3InstantiateCoSimulation(
                name.as_ptr(),
                token.as_ptr(),
                res,
                0,
                on,
                o.event_mode_used as u8,
                o.early_return_allowed as u8,
                o.required.as_ptr(),
                o.required.len(),
                env,
                Some(fmi3_test_log),
                None,
            ),
            Kind::ScheduledExecution => fmi3InstantiateScheduledExecution(
                name.as_ptr(),
                token.as_ptr(),
                res,
                0,
                on,
                env,
                Some(fmi3_test_log),
                None,
                None,
                None,
            ),
        }
    };
    if c.is_null() {
        Err(log)
    } else {
        Ok(Fmu3 { c, log })
    }
}

/// What fmi3DoStep returned besides its status.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOut {
    pub event_handling_needed: u8,
    pub terminate_simulation: u8,
    pub early_return: u8,
    pub last_successful_time: f64,
}

impl Fmu3 {
    pub fn new(token: &str) -> Fmu3 {
        Self::of(&Options3::new(token))
    }
    pub fn of(o: &Options3) -> Fmu3 {
        try_instantiate3(o).unwrap_or_else(|log| panic!("instantiate failed: {:?}", log.entries()))
    }
    /// Instantiated -> InitializationMode(t0) -> Step Mode (or Clock Activation Mode).
    pub fn initialized(token: &str, kind: Kind, t0: f64) -> Fmu3 {
        let f = Self::of(&Options3 { kind, ..Options3::new(token) });
        assert_eq!(f.enter(t0, None), OK);
        assert_eq!(f.exit(), OK, "{:?}", f.log.entries());
        f
    }
    pub fn enter(&self, t0: f64, stop: Option<f64>) -> fmi3Status {
        // SAFETY: `self.c` is the live instance this Fmu3 owns (freed only by Drop); plain values.
        unsafe { fmi3EnterInitializationMode(self.c, 0, 0.0, t0, stop.is_some() as u8, stop.unwrap_or(0.0)) }
    }
    pub fn exit(&self) -> fmi3Status {
        // SAFETY: as in enter.
        unsafe { fmi3ExitInitializationMode(self.c) }
    }
    pub fn step_out(&self, t: f64, h: f64) -> (fmi3Status, StepOut) {
        let mut o = StepOut {
            event_handling_needed: 9,
            terminate_simulation: 9,
            early_return: 9,
            last_successful_time: f64::NAN,
        };
        // SAFETY: `self.c` as in enter; the four out-pointers are fields of a live local.
        let s = unsafe {
            fmi3DoStep(
                self.c,
                t,
                h,
                1,
                &mut o.event_handling_needed,
                &mut o.terminate_simulation,
                &mut o.early_return,
                &mut o.last_successful_time,
            )
        };
        (s, o)
    }
    pub fn step(&self, t: f64, h: f64) -> fmi3Status {
        self.step_out(t, h).0
    }
    pub fn activate(&self, clock: u32, t: f64) -> fmi3Status {
        // SAFETY: as in enter.
        unsafe { fmi3ActivateModelPartition(self.c, clock, t) }
    }
    pub fn terminate(&self) -> fmi3Status {
        // SAFETY: as in enter.
        unsafe { fmi3Terminate(self.c) }
    }
    pub fn reset(&self) -> fmi3Status {
        // SAFETY: as in enter.
        unsafe { fmi3Reset(self.c) }
    }
    pub fn get_float64(&self, vrs: &[u32]) -> (fmi3Status, Vec<f64>) {
        let mut v = vec![f64::NAN; vrs.len()];
        // SAFETY: `self.c` as in enter; `vrs` and `v` both hold `vrs.len()` elements.
        let s = unsafe { fmi3GetFloat64(self.c, vrs.as_ptr(), vrs.len(), v.as_mut_ptr(), v.len()) };
        (s, v)
    }
    #[track_caller]
    pub fn float64(&self, vr: u32) -> f64 {
        let (s, v) = self.get_float64(&[vr]);
        assert_eq!(s, OK, "fmi3GetFloat64({vr}): {:?}", self.log.entries());
        v[0]
    }
    pub fn set_float64(&self, vrs: &[u32], v: &[f64]) -> fmi3Status {
        // SAFETY: `self.c` as in enter; the arrays hold the lengths passed.
        unsafe { fmi3SetFloat64(self.c, vrs.as_ptr(), vrs.len(), v.as_ptr(), v.len()) }
    }
    pub fn get_int32(&self, vrs: &[u32]) -> (fmi3Status, Vec<i32>) {
        let mut v = vec![i32::MIN; vrs.len()];
        // SAFETY: `self.c` as in enter; the arrays hold the lengths passed.
        let s = unsafe { fmi3GetInt32(self.c, vrs.as_ptr(), vrs.len(), v.as_mut_ptr(), v.len()) };
        (s, v)
    }
    pub fn set_int32(&self, vrs: &[u32], v: &[i32]) -> fmi3Status {
        // SAFETY: `self.c` as in enter; the arrays hold the lengths passed.
        unsafe { fmi3SetInt32(self.c, vrs.as_ptr(), vrs.len(), v.as_ptr(), v.len()) }
    }
    pub fn get_int64(&self, vrs: &[u32]) -> (fmi3Status, Vec<i64>) {
        let mut v = vec![i64::MIN; vrs.len()];
        // SAFETY: `self.c` as in enter; the arrays hold the lengths passed.
        let s = unsafe { fmi3GetInt64(self.c, vrs.as_ptr(), vrs.len(), v.as_mut_ptr(), v.len()) };
        (s, v)
    }
    pub fn set_int64(&self, vrs: &[u32], v: &[i64]) -> fmi3Status {
        // SAFETY: `self.c` as in enter; the arrays hold the lengths passed.
        unsafe { fmi3SetInt64(self.c, vrs.as_ptr(), vrs.len(), v.as_ptr(), v.len()) }
    }
    pub fn get_boolean(&self, vrs: &[u32]) -> (fmi3Status, Vec<u8>) {
        let mut v = vec![7u8; vrs.len()];
        // SAFETY: `self.c` as in enter; the arrays hold the lengths passed.
        let s = unsafe { fmi3GetBoolean(self.c, vrs.as_ptr(), vrs.len(), v.as_mut_ptr(), v.len()) };
        (s, v)
    }
    pub fn set_boolean(&self, vrs: &[u32], v: &[u8]) -> fmi3Status {
        // SAFETY: `self.c` as in enter; the arrays hold the lengths passed.
        unsafe { fmi3SetBoolean(self.c, vrs.as_ptr(), vrs.len(), v.as_ptr(), v.len()) }
    }
    pub fn debug_logging(&self, on: bool, cats: &[&str]) -> fmi3Status {
        let owned: Vec<CString> = cats.iter().map(|c| CString::new(*c).unwrap()).collect();
        let ptrs: Vec<fmi3String> = owned.iter().map(|c| c.as_ptr()).collect();
        let p = if ptrs.is_empty() { null() } else { ptrs.as_ptr() };
        // SAFETY: `self.c` as in enter; `p` is NULL with n = 0 or points to `ptrs.len()` live C strings.
        unsafe { fmi3SetDebugLogging(self.c, on as u8, ptrs.len(), p) }
    }
    pub fn get_state(&self) -> (fmi3Status, fmi3FMUState) {
        let mut s: fmi3FMUState = null_mut();
        // SAFETY: `self.c` as in enter; `s` a writable local.
        let st = unsafe { fmi3GetFMUState(self.c, &mut s) };
        (st, s)
    }
    pub fn set_state(&self, s: fmi3FMUState) -> fmi3Status {
        // SAFETY: `self.c` as in enter; the tests pass only NULL or states this FMU made and has not freed.
        unsafe { fmi3SetFMUState(self.c, s) }
    }
    pub fn free_state(&self, s: &mut fmi3FMUState) -> fmi3Status {
        // SAFETY: as in set_state.
        unsafe { fmi3FreeFMUState(self.c, s) }
    }
    pub fn serialize(&self, s: fmi3FMUState) -> (fmi3Status, Vec<u8>) {
        let mut size = 0usize;
        // SAFETY: as in set_state; `size` a writable local.
        let st = unsafe { fmi3SerializedFMUStateSize(self.c, s, &mut size) };
        if st != OK {
            return (st, vec![]);
        }
        let mut buf = vec![0u8; size];
        // SAFETY: as in set_state; `buf` holds `size` bytes.
        let st = unsafe { fmi3SerializeFMUState(self.c, s, buf.as_mut_ptr(), size) };
        (st, buf)
    }
    pub fn deserialize(&self, bytes: &[u8]) -> (fmi3Status, fmi3FMUState) {
        let mut s: fmi3FMUState = null_mut();
        // SAFETY: as in set_state; `bytes` holds the length passed.
        let st = unsafe { fmi3DeserializeFMUState(self.c, bytes.as_ptr(), bytes.len(), &mut s) };
        (st, s)
    }
}

impl Drop for Fmu3 {
    fn drop(&mut self) {
        // SAFETY: the instance this Fmu3 owns, freed once, here; nothing uses it afterwards.
        unsafe { fmi3FreeInstance(self.c) };
    }
}

pub fn c_str(p: *const c_char) -> String {
    // SAFETY: the FMU's static NUL-terminated version string (the only caller).
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}
