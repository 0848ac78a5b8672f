//! Crash and hang reporting for FMI calls.
//!
//! Every instance owns a [`CallSlot`] from a process-wide registry. Around each FMI call the
//! instance writes one relaxed atomic store ("in call N of kind K") and one after it ("idle"):
//! nothing else, so the hot path stays at a few nanoseconds. When the process receives SIGSEGV,
//! SIGBUS, SIGILL, SIGFPE or SIGABRT, the handler scans the registry and writes (with write(2)
//! only, async-signal-safe) `FMU '<label>' crashed in <fmi2Call> (<signal>)` for every instance
//! that is inside a call, then restores the previous handler so the process dies as it would
//! have (or Rust's own stack-overflow report runs). A watchdog thread, started only when some
//! instance has a per-call timeout, sees a call whose marker has not changed for longer than the
//! timeout, prints the same kind of message and ends the process with exit code
//! [`TIMEOUT_EXIT_CODE`].
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, AtomicU8, AtomicUsize, Ordering};
use std::sync::Once;
use std::time::{Duration, Instant};

/// Exit status of the process when an FMI call exceeds its timeout (as timeout(1) uses).
pub const TIMEOUT_EXIT_CODE: i32 = 124;

const LABEL_MAX: usize = 200;
const REGISTRY_SIZE: usize = 512;

macro_rules! calls {
    ($($variant:ident = $name:literal),* $(,)?) => {
        /// The FMI function an instance is in (for crash and timeout messages).
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        #[repr(u8)]
        pub enum Call { Idle = 0, $($variant),* }
        impl Call {
            pub fn name(self) -> &'static str {
                match self { Call::Idle => "(no call)", $(Call::$variant => $name),* }
            }
            fn from_u8(v: u8) -> Call {
                const ALL: &[Call] = &[Call::Idle, $(Call::$variant),*];
                ALL.get(v as usize).copied().unwrap_or(Call::Idle)
            }
        }
    };
}

calls! {
    Load = "dlopen (loading the FMU's binary)",
    GetTypesPlatform = "fmi2GetTypesPlatform",
    GetVersion = "fmi2GetVersion",
    SetDebugLogging = "fmi2SetDebugLogging",
    Instantiate = "fmi2Instantiate",
    FreeInstance = "fmi2FreeInstance",
    SetupExperiment = "fmi2SetupExperiment",
    EnterInitializationMode = "fmi2EnterInitializationMode",
    ExitInitializationMode = "fmi2ExitInitializationMode",
    Terminate = "fmi2Terminate",
    Reset = "fmi2Reset",
    GetReal = "fmi2GetReal",
    GetInteger = "fmi2GetInteger",
    GetBoolean = "fmi2GetBoolean",
    GetString = "fmi2GetString",
    SetReal = "fmi2SetReal",
    SetInteger = "fmi2SetInteger",
    SetBoolean = "fmi2SetBoolean",
    SetString = "fmi2SetString",
    GetFmuState = "fmi2GetFMUstate",
    SetFmuState = "fmi2SetFMUstate",
    FreeFmuState = "fmi2FreeFMUstate",
    DoStep = "fmi2DoStep",
    CancelStep = "fmi2CancelStep",
    GetStatus = "fmi2GetStatus",
    GetRealStatus = "fmi2GetRealStatus",
    GetBooleanStatus = "fmi2GetBooleanStatus",
    GetVersion3 = "fmi3GetVersion",
    InstantiateCoSimulation = "fmi3InstantiateCoSimulation",
    InstantiateScheduledExecution = "fmi3InstantiateScheduledExecution",
    FreeInstance3 = "fmi3FreeInstance",
    EnterInitializationMode3 = "fmi3EnterInitializationMode",
    ExitInitializationMode3 = "fmi3ExitInitializationMode",
    Terminate3 = "fmi3Terminate",
    Reset3 = "fmi3Reset",
    GetFloat64 = "fmi3GetFloat64",
    SetFloat64 = "fmi3SetFloat64",
    GetInt32 = "fmi3GetInt32",
    SetInt32 = "fmi3SetInt32",
    GetInt64 = "fmi3GetInt64",
    SetInt64 = "fmi3SetInt64",
    GetBoolean3 = "fmi3GetBoolean",
    SetBoolean3 = "fmi3SetBoolean",
    GetFmuState3 = "fmi3GetFMUState",
    SetFmuState3 = "fmi3SetFMUState",
    FreeFmuState3 = "fmi3FreeFMUState",
    DoStep3 = "fmi3DoStep",
    ActivateModelPartition = "fmi3ActivateModelPartition",
}

/// One instance's call marker. Slots are never freed (they are recycled), so the signal handler
/// and the watchdog can read any registered slot at any time.
pub struct CallSlot {
    /// 0 when idle, else `(sequence << 8) | call`.
    state: AtomicU64,
    timeout_ns: AtomicU64,
    in_use: AtomicBool,
    label_len: AtomicUsize,
    /// Atomic bytes: the signal handler and the watchdog may read a label while a new owner of a
    /// recycled slot writes it (a garbled message at worst, never a data race).
    label: [AtomicU8; LABEL_MAX],
}

impl CallSlot {
    #[inline(always)]
    pub fn enter(&self, seq: u64, call: Call) {
        self.state.store((seq << 8) | call as u64, Ordering::Relaxed);
    }
    #[inline(always)]
    pub fn leave(&self) {
        self.state.store(0, Ordering::Relaxed);
    }
    /// A copy of the label and its length (loads only: async-signal-safe).
    fn label(&self) -> ([u8; LABEL_MAX], usize) {
        let n = self.label_len.load(Ordering::Acquire).min(LABEL_MAX);
        let mut out = [0u8; LABEL_MAX];
        for (o, b) in out.iter_mut().zip(&self.label[..n]) {
            *o = b.load(Ordering::Relaxed);
        }
        (out, n)
    }
}

static REGISTRY: [AtomicPtr<CallSlot>; REGISTRY_SIZE] = [const { AtomicPtr::new(std::ptr::null_mut()) }; REGISTRY_SIZE];

/// Take a slot for a new instance. `label` names the FMU and instance in messages.
pub fn acquire(label: &str, timeout: Option<Duration>) -> &'static CallSlot {
    install_signal_handlers();
    let slot = find_free_slot();
    slot.state.store(0, Ordering::Relaxed);
    let bytes = label.as_bytes();
    let n = bytes.len().min(LABEL_MAX);
    for (dst, &b) in slot.label.iter().zip(&bytes[..n]) {
        dst.store(b, Ordering::Relaxed);
    }
    slot.label_len.store(n, Ordering::Release);
    let ns = timeout.map(|t| t.as_nanos().clamp(1, u64::MAX as u128) as u64).unwrap_or(0);
    slot.timeout_ns.store(ns, Ordering::Relaxed);
    if ns > 0 {
        start_watchdog();
    }
    slot
}

/// Give a slot back (the instance is freed).
pub fn release(slot: &'static CallSlot) {
    slot.state.store(0, Ordering::Relaxed);
    slot.timeout_ns.store(0, Ordering::Relaxed);
    slot.in_use.store(false, Ordering::Release);
}

fn new_slot() -> &'static CallSlot {
    Box::leak(Box::new(CallSlot {
        state: AtomicU64::new(0),
        timeout_ns: AtomicU64::new(0),
        in_use: AtomicBool::new(true),
        label_len: AtomicUsize::new(0),
        label: [const { AtomicU8::new(0) }; LABEL_MAX],
    }))
}

fn find_free_slot() -> &'static CallSlot {
    for entry in REGISTRY.iter() {
        let p = entry.load(Ordering::Acquire);
        if p.is_null() {
            break;
        }
        // SAFETY: registered slots are leaked, so valid forever.
        let s = unsafe { &*p };
        if s.in_use.compare_exchange(false, true, Ordering::AcqRel, Ordering::Relaxed).is_ok() {
            return s;
        }
    }
    let s = new_slot();
    let p = s as *const CallSlot as *mut CallSlot;
    for entry in REGISTRY.iter() {
        if entry.compare_exchange(std::ptr::null_mut(), p, Ordering::AcqRel, Ordering::Acquire).is_ok() {
            return s;
        }
    }
    // Registry full (hundreds of live instances): the instance works, without crash reports.
    s
}

fn registered() -> impl Iterator<Item = &'static CallSlot> {
    REGISTRY.iter().map_while(|e| {
        let p = e.load(Ordering::Acquire);
        // SAFETY: as in `find_free_slot`.
        (!p.is_null()).then(|| unsafe { &*p })
    })
}

// ---- signal handlers -------------------------------------------------------------------------

const SIGNALS: [libc::c_int; 5] = [libc::SIGSEGV, libc::SIGBUS, libc::SIGILL, libc::SIGFPE, libc::SIGABRT];

struct OldActions(UnsafeCell<[std::mem::MaybeUninit<libc::sigaction>; SIGNALS.len()]>);
// SAFETY: entry i is written once, inside install_signal_handlers' Once, by the very sigaction call that
// installs the handler for SIGNALS[i] (the first `acquire` runs it, before this process makes any FMU
// call through the harness); after that it is only read, by that handler. No `&mut` to it outlives the
// Once closure.
unsafe impl Sync for OldActions {}
static OLD_ACTIONS: OldActions =
    OldActions(UnsafeCell::new([const { std::mem::MaybeUninit::uninit() }; SIGNALS.len()]));

fn install_signal_handlers() {
    static ONCE: Once = Once::new();
    // SAFETY: the only `&mut` to OLD_ACTIONS, made once (Once) and before any handler that reads it is
    // installed; a zeroed sigaction is a valid C struct, and sigemptyset and sigaction get valid pointers
    // (sigaction fills old[i], a MaybeUninit slot of the right type). The handler only calls
    // async-signal-safe functions (write(2), sigaction(2)) and atomic loads.
    ONCE.call_once(|| unsafe {
        let old = &mut *OLD_ACTIONS.0.get();
        for (i, &sig) in SIGNALS.iter().enumerate() {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_fatal_signal as *const () as usize;
            action.sa_flags = libc::SA_SIGINFO | libc::SA_ONSTACK;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(sig, &action, old[i].as_mut_ptr());
        }
    });
}

fn write_stderr(bytes: &[u8]) {
    // SAFETY: write(2) is async-signal-safe; a short or failed write only loses the message.
    unsafe {
        libc::write(2, bytes.as_ptr().cast(), bytes.len());
    }
}

fn signal_name(sig: libc::c_int) -> &'static str {
    match sig {
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGBUS => "SIGBUS",
        libc::SIGILL => "SIGILL",
        libc::SIGFPE => "SIGFPE",
        libc::SIGABRT => "SIGABRT",
        _ => "signal",
    }
}

extern "C" fn on_fatal_signal(sig: libc::c_int, _info: *mut libc::siginfo_t, _ctx: *mut libc::c_void) {
    for slot in registered() {
        let state = slot.state.load(Ordering::Relaxed);
        if state == 0 || !slot.in_use.load(Ordering::Relaxed) {
            continue;
        }
        let call = Call::from_u8((state & 0xff) as u8);
        write_stderr(b"harness: FMU ");
        let (label, n) = slot.label();
        write_stderr(&label[..n]);
        write_stderr(b" crashed in ");
        write_stderr(call.name().as_bytes());
        write_stderr(b" (");
        write_stderr(signal_name(sig).as_bytes());
        write_stderr(b")\n");
    }
    // Hand the signal back to whoever handled it before us (Rust's stack-overflow reporter, or
    // the default action): a fault re-executes and a raised SIGABRT is raised again by abort().
    if let Some(i) = SIGNALS.iter().position(|&s| s == sig) {
        // SAFETY: OLD_ACTIONS[i] was filled by sigaction before this handler was installed.
        unsafe {
            let old = &*OLD_ACTIONS.0.get();
            libc::sigaction(sig, old[i].as_ptr(), std::ptr::null_mut());
        }
    }
}

// ---- watchdog --------------------------------------------------------------------------------

fn start_watchdog() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let spawned = std::thread::Builder::new().name("fmi-call-watchdog".into()).spawn(watchdog_loop);
        if let Err(e) = spawned {
            eprintln!("harness: warning: cannot start the FMI call watchdog ({e}); call timeouts are off");
        }
    });
}

fn watchdog_loop() {
    let mut seen: Vec<(u64, Instant)> = vec![(0, Instant::now()); REGISTRY_SIZE];
    loop {
        let mut min_timeout = u64::MAX;
        let now = Instant::now();
        for (i, slot) in registered().enumerate() {
            let timeout = slot.timeout_ns.load(Ordering::Relaxed);
            let state = slot.state.load(Ordering::Relaxed);
            if timeout == 0 || state == 0 {
                seen[i].0 = 0;
                continue;
            }
            min_timeout = min_timeout.min(timeout);
            if seen[i].0 != state {
                seen[i] = (state, now);
            } else if now.duration_since(seen[i].1) >= Duration::from_nanos(timeout) {
                let call = Call::from_u8((state & 0xff) as u8);
                let (label, n) = slot.label();
                eprintln!(
                    "harness: FMU {} timed out in {} (no return after {:.3} s; per-call timeout)",
                    String::from_utf8_lossy(&label[..n]),
                    call.name(),
                    Duration::from_nanos(timeout).as_secs_f64()
                );
                // _exit: a thread is stuck inside foreign code, so no destructors or atexit; the
                // unpacked FMUs are removed first (a mapped library may be unlinked).
                super::remove_live_dirs();
                // SAFETY: _exit takes no pointer and does not return; skipping destructors and atexit
                // handlers is the point (a thread is stuck in foreign code).
                unsafe { libc::_exit(TIMEOUT_EXIT_CODE) };
            }
        }
        let poll = if min_timeout == u64::MAX {
            Duration::from_millis(50)
        } else {
            Duration::from_nanos(min_timeout / 8).clamp(Duration::from_millis(1), Duration::from_millis(250))
        };
        std::thread::sleep(poll);
    }
}
