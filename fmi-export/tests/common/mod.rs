//! Shared by every integration test binary: the recording side of the C logger (tests/common/logger.c,
//! linked into each test binary by build.rs, so each binary must define `fmi_test_record`).
#![allow(dead_code)]
use fmi_export::types::*;
use std::ffi::CStr;
use std::os::raw::{c_char, c_int, c_void};
use std::sync::Mutex;

extern "C" {
    /// The C-variadic logger handed to fmi2Instantiate.
    pub fn fmi_test_logger(
        env: fmi2ComponentEnvironment,
        instance: fmi2String,
        status: fmi2Status,
        category: fmi2String,
        format: fmi2String,
        ...
    );
}

/// A status of either standard (the same codes).
pub trait Code: std::fmt::Debug + Copy {
    fn code(self) -> i32;
}
impl Code for fmi2Status {
    fn code(self) -> i32 {
        self as i32
    }
}
impl Code for fmi3Status {
    fn code(self) -> i32 {
        self as i32
    }
}

#[derive(Clone, Debug)]
pub struct Entry {
    pub instance: String,
    pub status: i32,
    pub category: String,
    pub format: String,
    pub message: String,
}

/// What one instance logged; its address is the componentEnvironment, so parallel tests do not mix.
#[derive(Default)]
pub struct Log {
    entries: Mutex<Vec<Entry>>,
}

impl Log {
    pub fn entries(&self) -> Vec<Entry> {
        self.entries.lock().unwrap().clone()
    }
    pub fn clear(&self) {
        self.entries.lock().unwrap().clear();
    }
    pub fn take(&self) -> Vec<Entry> {
        std::mem::take(&mut *self.entries.lock().unwrap())
    }
    /// Asserts that one message with `status` contains every one of `parts`, and returns it.
    #[track_caller]
    pub fn expect(&self, status: impl Code, parts: &[&str]) -> Entry {
        let entries = self.entries();
        entries
            .iter()
            .find(|e| e.status == status.code() && parts.iter().all(|p| e.message.contains(p)))
            .cloned()
            .unwrap_or_else(|| panic!("no {status:?} message containing {parts:?}; log: {entries:#?}"))
    }
    /// Records one message (the FMI 3.0 logger is not variadic: tests/common/fmu3.rs defines it in Rust).
    pub fn push(&self, e: Entry) {
        self.entries.lock().unwrap().push(e);
    }
    /// The number of messages containing `part`.
    pub fn count(&self, part: &str) -> usize {
        self.entries().iter().filter(|e| e.message.contains(part)).count()
    }
}

/// # Safety
/// `p` is NULL or a NUL-terminated C string.
unsafe fn text(p: *const c_char) -> String {
    if p.is_null() {
        "<NULL>".into()
    } else {
        // SAFETY: non-NULL, so a C string (this function's contract).
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }
}

/// Called by the C logger with the message already formatted by vsnprintf.
///
/// # Safety
/// `env` is a `*const Log` or null; the strings are C strings or null.
#[no_mangle]
pub unsafe extern "C" fn fmi_test_record(
    env: *mut c_void,
    instance: *const c_char,
    status: c_int,
    category: *const c_char,
    format: *const c_char,
    message: *const c_char,
) {
    // SAFETY: the strings are NULL or C strings (this function's contract), as text requires.
    let e = unsafe {
        Entry {
            instance: text(instance),
            status,
            category: text(category),
            format: text(format),
            message: text(message),
        }
    };
    if env.is_null() {
        eprintln!("log without environment: {e:?}");
        return;
    }
    // SAFETY: non-NULL, so the `Log` whose address the test gave as componentEnvironment; the tests keep
    // it alive (boxed next to the component) until the component is freed, and it is only read here.
    let log = unsafe { &*(env as *const Log) };
    log.entries.lock().unwrap().push(e);
}
