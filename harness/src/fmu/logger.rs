//! Per-instance capture of the FMU's log messages (fmi2CallbackLogger, fmi3LogMessageCallback).
//!
//! The variadic FMI 2.0 callback is `harness_fmu_logger` (logger_shim.c); it formats the message and
//! calls [`harness_fmu_log_sink`] with the instance's [`LogSink`] as the component environment. FMI 3.0's
//! callback takes the finished message, so it is [`fmi3_log_message`], a plain Rust function. The sink
//! keeps the most recent messages so that a failing call can be reported with them.
use std::collections::VecDeque;
use std::ffi::{c_char, c_int, c_void, CStr};
use std::sync::Mutex;

/// Messages kept per instance (older ones are dropped and counted).
const KEEP: usize = 64;

/// One message from the FMU.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogMessage {
    /// The fmi2Status the FMU logged with ("OK", "Warning", "Discard", "Error", "Fatal", "Pending").
    pub status: &'static str,
    pub category: String,
    pub message: String,
}

impl std::fmt::Display for LogMessage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "[{}] {}: {}", self.status, self.category, self.message)
    }
}

pub(crate) struct LogSink {
    pub label: String,
    pub echo: bool,
    inner: Mutex<(VecDeque<LogMessage>, usize)>,
}

impl LogSink {
    pub fn new(label: String, echo: bool) -> Self {
        Self { label, echo, inner: Mutex::new((VecDeque::new(), 0)) }
    }

    fn push(&self, m: LogMessage) {
        if self.echo {
            eprintln!("{}: {m}", self.label);
        }
        let mut g = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        if g.0.len() == KEEP {
            g.0.pop_front();
            g.1 += 1;
        }
        g.0.push_back(m);
    }

    /// Take every kept message (with a note when some were dropped).
    pub fn take(&self) -> Vec<LogMessage> {
        let mut g = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let dropped = std::mem::take(&mut g.1);
        let mut v: Vec<LogMessage> = g.0.drain(..).collect();
        if dropped > 0 {
            v.insert(
                0,
                LogMessage {
                    status: "OK",
                    category: "harness".into(),
                    message: format!("({dropped} earlier messages dropped)"),
                },
            );
        }
        v
    }
}

pub(crate) fn status_name(status: u32) -> &'static str {
    match status {
        0 => "OK",
        1 => "Warning",
        2 => "Discard",
        3 => "Error",
        4 => "Fatal",
        5 => "Pending",
        _ => "unknown status",
    }
}

fn lossy(p: *const c_char, default: &str) -> String {
    if p.is_null() {
        return default.to_owned();
    }
    // SAFETY: the FMU passes NUL-terminated strings (the shim guarantees `message` is one).
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}

/// Called by the C shim. Never unwinds: any panic is swallowed here.
#[no_mangle]
extern "C" fn harness_fmu_log_sink(
    env: *mut c_void,
    _instance: *const c_char,
    status: c_int,
    category: *const c_char,
    message: *const c_char,
) {
    let _ = std::panic::catch_unwind(|| {
        let m = LogMessage {
            status: status_name(status as u32),
            category: lossy(category, ""),
            message: lossy(message, "(null message)"),
        };
        if env.is_null() {
            // An FMU that lost its componentEnvironment: still show the message.
            eprintln!("FMU log: {m}");
            return;
        }
        // SAFETY: env is the `LogSink` the instance boxed and passed at fmi2Instantiate; it lives
        // until after fmi2FreeInstance.
        let sink = unsafe { &*(env as *const LogSink) };
        sink.push(m);
    });
}

/// fmi3LogMessageCallback: `env` is the instance's [`LogSink`] (its instanceEnvironment). Never unwinds.
pub(crate) extern "C" fn fmi3_log_message(
    env: *mut c_void,
    status: u32,
    category: *const c_char,
    message: *const c_char,
) {
    harness_fmu_log_sink(env, std::ptr::null(), status as c_int, category, message);
}

extern "C" {
    /// The variadic logger (logger_shim.c).
    pub(crate) fn harness_fmu_logger(
        env: *mut c_void,
        instance: *const c_char,
        status: u32,
        category: *const c_char,
        message: *const c_char,
        ...
    );
}
