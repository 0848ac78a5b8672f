//! `--isolate`: an FMU instance in a child process (`harness fmu-host`), so that whatever the FMU
//! does (a signal, an abort in an ELF constructor, a hang) the master survives, names what
//! happened, keeps what it recorded and cleans up.
//!
//! The two processes share a mailbox in /dev/shm ([`HostBox`], atomics only, through
//! [`crate::hil::shm::Shm`] as the emulated DAQ does). The master writes a command and its data,
//! then `req_seq`; the host executes it on its own in-process [`Instance`] and answers with
//! `resp_seq`. A co-simulation step is one round trip ([`CMD_STEP`]): the planned inputs go in,
//! the host sets them, calls fmi2DoStep and reads the planned outputs, which come back. Waiting is
//! `sched_yield`, then short naps ([`Backoff::yielding`]); while it waits the master checks the
//! child every few hundred polls (`waitpid(WNOHANG)`) and the call's deadline.
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

use super::{Fmu, FmuError, Instance, LoadOptions, Status, Value, VarType};
use crate::hil::rt::now_ns;
use crate::hil::shm::{unique_shm_path, Backoff, Layout, Shm};

const MAGIC: u64 = 0x3154_534f_4855_4d46; // "FMUHOST1" little-endian
const VERSION: u32 = 1;
/// Words of the data area: values and value references of one command (64 KiB).
pub const DATA: usize = 8192;
const MSG: usize = 1024;

// 0: the host is starting (a zeroed mailbox).
const ST_READY: u32 = 1;
const ST_FAILED: u32 = 2;

/// Commands.
const CMD_SETUP: u32 = 1;
const CMD_SET: u32 = 2;
const CMD_CONFIGURE: u32 = 3;
const CMD_ENTER: u32 = 4;
const CMD_EXIT: u32 = 5;
const CMD_SET_INPUTS: u32 = 6;
const CMD_GET_OUTPUTS: u32 = 7;
pub const CMD_STEP: u32 = 8;
const CMD_GET_VALUE: u32 = 9;
const CMD_TERMINATE: u32 = 10;
const CMD_QUIT: u32 = 11;

/// Answers.
const R_OK: u32 = 0;
const R_FMI: u32 = 1;
const R_BAD: u32 = 2;

/// The shared mailbox (see the module documentation).
#[repr(C, align(64))]
pub struct HostBox {
    magic: AtomicU64,
    version: AtomicU32,
    state: AtomicU32,
    host_pid: AtomicU32,
    _p0: AtomicU32,
    _p1: [AtomicU64; 5],
    req_seq: AtomicU64,
    _p2: [AtomicU64; 7],
    resp_seq: AtomicU64,
    _p3: [AtomicU64; 7],
    cmd: AtomicU32,
    answer: AtomicU32,
    /// The FMI status of a failed call (0 Discard, 1 Error, 2 Fatal, 3 Pending, else unknown).
    fmi_status: AtomicU32,
    /// Bit 0: tolerance given (setup) / the FMU asks to terminate (after a Discard in a step).
    flags: AtomicU32,
    n: [AtomicU32; 6],
    t: AtomicU64,
    h: AtomicU64,
    msg_len: AtomicU32,
    _p4: AtomicU32,
    data: [AtomicU64; DATA],
    msg: [AtomicU64; MSG],
}

// SAFETY: HostBox is repr(C) and holds only atomics and arrays of atomics (valid when zeroed).
unsafe impl Layout for HostBox {
    const MAGIC: u64 = MAGIC;
    const VERSION: u32 = VERSION;
    const WHAT: &'static str = "FMU host mailbox";
    fn magic(&self) -> &AtomicU64 {
        &self.magic
    }
    fn version(&self) -> &AtomicU32 {
        &self.version
    }
}

impl HostBox {
    fn put_msg(&self, text: &str) {
        let b = text.as_bytes();
        let n = b.len().min(MSG * 8);
        for (i, chunk) in b[..n].chunks(8).enumerate() {
            let mut w = [0u8; 8];
            w[..chunk.len()].copy_from_slice(chunk);
            self.msg[i].store(u64::from_le_bytes(w), Ordering::Relaxed);
        }
        self.msg_len.store(n as u32, Ordering::Relaxed);
    }

    fn get_msg(&self) -> String {
        let n = (self.msg_len.load(Ordering::Relaxed) as usize).min(MSG * 8);
        let mut b = Vec::with_capacity(n);
        for i in 0..n.div_ceil(8) {
            b.extend_from_slice(&self.msg[i].load(Ordering::Relaxed).to_le_bytes());
        }
        b.truncate(n);
        String::from_utf8_lossy(&b).into_owned()
    }

    #[inline]
    fn put_f64(&self, i: usize, v: f64) {
        self.data[i].store(v.to_bits(), Ordering::Relaxed);
    }
    #[inline]
    fn f64_at(&self, i: usize) -> f64 {
        f64::from_bits(self.data[i].load(Ordering::Relaxed))
    }
    #[inline]
    fn put_i32(&self, i: usize, v: i32) {
        self.data[i].store(v as i64 as u64, Ordering::Relaxed);
    }
    #[inline]
    fn i32_at(&self, i: usize) -> i32 {
        self.data[i].load(Ordering::Relaxed) as i64 as i32
    }
}

/// The planned value references of a hosted instance (what a step sets and reads).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HostIo {
    pub in_real: Vec<u32>,
    pub in_int: Vec<u32>,
    pub in_bool: Vec<u32>,
    pub out_real: Vec<u32>,
    pub out_int: Vec<u32>,
    pub out_bool: Vec<u32>,
}

impl HostIo {
    fn lists(&self) -> [&Vec<u32>; 6] {
        [&self.in_real, &self.in_int, &self.in_bool, &self.out_real, &self.out_int, &self.out_bool]
    }
    fn inputs(&self) -> usize {
        self.in_real.len() + self.in_int.len() + self.in_bool.len()
    }
}

/// Why a call to a hosted instance failed.
#[derive(Debug, Clone)]
pub struct HostFailure {
    pub message: String,
    /// The FMI status when the FMU returned one (not for a crash or a hang).
    pub status: Option<Status>,
    /// After a Discard: the FMU asks to terminate.
    pub terminate: bool,
}

fn signal_name(sig: i32) -> String {
    match sig {
        libc::SIGSEGV => "SIGSEGV".into(),
        libc::SIGABRT => "SIGABRT".into(),
        libc::SIGBUS => "SIGBUS".into(),
        libc::SIGFPE => "SIGFPE".into(),
        libc::SIGILL => "SIGILL".into(),
        libc::SIGKILL => "SIGKILL".into(),
        libc::SIGTERM => "SIGTERM".into(),
        libc::SIGINT => "SIGINT".into(),
        s => format!("signal {s}"),
    }
}

/// The master's side: one FMU instance in a child process.
pub struct HostedInstance {
    shm: Shm<HostBox>,
    child: Option<Child>,
    /// The child's private temporary directory (its unpacked copy of the FMU), removed on drop.
    _dir: tempfile::TempDir,
    label: String,
    seq: u64,
    timeout_ns: u64,
    io: HostIo,
    /// The child died or hung: every further call fails at once with this.
    dead: Option<String>,
    /// The data area holds inputs not sent yet ([`Self::stage_inputs`]).
    staged: bool,
    /// The data area holds the planned outputs of the last answer.
    fresh: bool,
}

impl HostedInstance {
    /// Start `harness fmu-host` for an instance `name` of `fmu` and wait until it has loaded the
    /// binary and instantiated (or died trying).
    pub fn spawn(fmu: &Fmu, name: &str) -> Result<HostedInstance, FmuError> {
        let iso = fmu.isolation().cloned().ok_or_else(|| FmuError::Unsupported {
            file: fmu.path().to_path_buf(),
            what: "not loaded isolated".into(),
        })?;
        let opts = fmu.load_options();
        let io_err = |action, source| FmuError::Io { file: fmu.path().to_path_buf(), action, source };
        let parent = opts.temp_parent.clone().unwrap_or_else(std::env::temp_dir);
        let dir = tempfile::Builder::new()
            .prefix(&format!("harness-fmu-{}-host-", std::process::id()))
            .tempdir_in(&parent)
            .map_err(|e| io_err("create a host directory for", e))?;
        let path = unique_shm_path("harness-fmu-host");
        let shm = Shm::<HostBox>::create(&path).map_err(|e| FmuError::Unsupported {
            file: fmu.path().to_path_buf(),
            what: format!("cannot create the host mailbox: {e:#}"),
        })?;
        let label = format!("'{}' (instance '{}')", fmu.model_identifier(), name);
        let mut cmd = Command::new(&iso.exe);
        cmd.arg("fmu-host")
            .arg("--shm")
            .arg(&path)
            .arg("--fmu")
            .arg(fmu.path())
            .arg("--instance")
            .arg(name)
            .arg("--temp-dir")
            .arg(dir.path())
            .arg("--parent-pid")
            .arg(std::process::id().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit());
        if opts.logging_on {
            cmd.arg("--logging-on");
        }
        if opts.echo_log {
            cmd.arg("--echo-log");
        }
        let child = cmd.spawn().map_err(|e| FmuError::Unsupported {
            file: fmu.path().to_path_buf(),
            what: format!("cannot start the FMU host `{} fmu-host`: {e}", iso.exe.display()),
        })?;
        let mut h = HostedInstance {
            shm,
            child: Some(child),
            _dir: dir,
            label,
            seq: 0,
            timeout_ns: iso.call_timeout.as_nanos().min(u64::MAX as u128) as u64,
            io: HostIo::default(),
            dead: None,
            staged: false,
            fresh: false,
        };
        // Loading (dlopen, the library's constructors) and fmi2Instantiate happen in the child now.
        let t0 = now_ns();
        let mut b = Backoff::yielding();
        let mut polls = 0u64;
        loop {
            match h.shm.mb().state.load(Ordering::Acquire) {
                ST_READY => return Ok(h),
                ST_FAILED => {
                    let msg = h.shm.mb().get_msg();
                    return Err(FmuError::Unsupported { file: fmu.path().to_path_buf(), what: msg });
                }
                _ => {}
            }
            polls += 1;
            if polls.is_multiple_of(64) {
                if let Some(why) = h.check_alive("while loading its binary and in fmi2Instantiate", None) {
                    return Err(FmuError::Unsupported { file: fmu.path().to_path_buf(), what: why });
                }
                if now_ns().saturating_sub(t0) > h.timeout_ns {
                    let why = h.hung("while loading its binary and in fmi2Instantiate", None);
                    return Err(FmuError::Unsupported { file: fmu.path().to_path_buf(), what: why });
                }
            }
            b.wait();
        }
    }

    pub fn label(&self) -> &str {
        &self.label
    }

    /// The child exited: the message, with its signal or status.
    fn check_alive(&mut self, call: &str, t: Option<f64>) -> Option<String> {
        let child = self.child.as_mut()?;
        match child.try_wait() {
            Ok(Some(st)) => {
                use std::os::unix::process::ExitStatusExt;
                let at = t.map(|t| format!(" at t = {} s", crate::cosim::fmt_time(t))).unwrap_or_default();
                let how = match st.signal() {
                    Some(sig) => signal_name(sig),
                    None => format!("exit status {}", st.code().unwrap_or(-1)),
                };
                let m = if call.starts_with("while") {
                    format!("FMU {} crashed {call}{at} ({how})", self.label)
                } else {
                    format!("FMU {} crashed in {call}{at} ({how})", self.label)
                };
                self.child = None;
                self.dead = Some(m.clone());
                Some(m)
            }
            _ => None,
        }
    }

    /// The call did not return in time: kill the child, say so.
    fn hung(&mut self, call: &str, t: Option<f64>) -> String {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        let at = t.map(|t| format!(" at t = {} s", crate::cosim::fmt_time(t))).unwrap_or_default();
        let m = format!(
            "FMU {} hung in {call}{at}: no return within {} s (--call-timeout); its host process was killed",
            self.label,
            crate::cosim::fmt_time(self.timeout_ns as f64 * 1e-9)
        );
        self.dead = Some(m.clone());
        m
    }

    /// One round trip: the command and its data are in the mailbox.
    #[inline]
    fn call(&mut self, cmd: u32, call: &'static str, t: Option<f64>) -> Result<(), HostFailure> {
        if let Some(d) = &self.dead {
            return Err(HostFailure { message: format!("not called: {d}"), status: None, terminate: false });
        }
        let mb = self.shm.mb();
        self.seq += 1;
        mb.cmd.store(cmd, Ordering::Relaxed);
        mb.req_seq.store(self.seq, Ordering::Release);
        let mut b = Backoff::yielding();
        let mut polls = 0u32;
        let mut t_start = 0u64;
        loop {
            if self.shm.mb().resp_seq.load(Ordering::Acquire) == self.seq {
                break;
            }
            polls = polls.wrapping_add(1);
            if polls.is_multiple_of(256) {
                let now = now_ns();
                if t_start == 0 {
                    t_start = now;
                }
                if let Some(m) = self.check_alive(call, t) {
                    return Err(HostFailure { message: m, status: None, terminate: false });
                }
                if now - t_start > self.timeout_ns {
                    let m = self.hung(call, t);
                    return Err(HostFailure { message: m, status: None, terminate: false });
                }
            }
            b.wait();
        }
        let mb = self.shm.mb();
        match mb.answer.load(Ordering::Relaxed) {
            R_OK => Ok(()),
            a => {
                let status = (a == R_FMI).then(|| match mb.fmi_status.load(Ordering::Relaxed) {
                    0 => Status::Discard,
                    1 => Status::Error,
                    2 => Status::Fatal,
                    3 => Status::Pending,
                    s => Status::Unknown(s),
                });
                let terminate = mb.flags.load(Ordering::Relaxed) & 1 == 1;
                Err(HostFailure { message: mb.get_msg(), status, terminate })
            }
        }
    }

    /// Send staged inputs before a command that does not carry them.
    fn flush(&mut self) -> Result<(), HostFailure> {
        if self.staged {
            self.staged = false;
            self.call(CMD_SET_INPUTS, "fmi2SetReal", None)?;
        }
        self.fresh = false;
        Ok(())
    }

    pub fn setup_experiment(&mut self, tolerance: Option<f64>, t0: f64) -> Result<(), HostFailure> {
        self.flush()?;
        let mb = self.shm.mb();
        mb.t.store(t0.to_bits(), Ordering::Relaxed);
        mb.h.store(tolerance.unwrap_or(0.0).to_bits(), Ordering::Relaxed);
        mb.flags.store(tolerance.is_some() as u32, Ordering::Relaxed);
        self.call(CMD_SETUP, "fmi2SetupExperiment", None)
    }

    /// Set one start value or parameter.
    pub fn set_value(&mut self, vr: u32, value: Value) -> Result<(), HostFailure> {
        self.flush()?;
        let mb = self.shm.mb();
        let (counts, call) = match value {
            Value::Real(_) => ([1, 0, 0], "fmi2SetReal"),
            Value::Integer(_) => ([0, 1, 0], "fmi2SetInteger"),
            Value::Boolean(_) => ([0, 0, 1], "fmi2SetBoolean"),
        };
        for (i, c) in counts.iter().enumerate() {
            mb.n[i].store(*c, Ordering::Relaxed);
        }
        mb.data[0].store(vr as u64, Ordering::Relaxed);
        match value {
            Value::Real(v) => mb.put_f64(1, v),
            Value::Integer(v) => mb.put_i32(1, v),
            Value::Boolean(v) => mb.put_i32(1, v as i32),
        }
        self.call(CMD_SET, call, None)
    }

    /// The value references every later step sets and reads.
    pub fn configure(&mut self, io: HostIo) -> Result<(), HostFailure> {
        self.flush()?;
        let total: usize = io.lists().iter().map(|l| l.len()).sum();
        if total > DATA {
            return Err(HostFailure {
                message: format!("{total} inputs and outputs exchanged at once: at most {DATA}"),
                status: None,
                terminate: false,
            });
        }
        let mb = self.shm.mb();
        let mut k = 0;
        for (i, l) in io.lists().iter().enumerate() {
            mb.n[i].store(l.len() as u32, Ordering::Relaxed);
            for vr in l.iter() {
                mb.data[k].store(*vr as u64, Ordering::Relaxed);
                k += 1;
            }
        }
        self.io = io;
        self.call(CMD_CONFIGURE, "configure", None)
    }

    pub fn enter_initialization_mode(&mut self) -> Result<(), HostFailure> {
        self.flush()?;
        self.call(CMD_ENTER, "fmi2EnterInitializationMode", None)
    }

    pub fn exit_initialization_mode(&mut self) -> Result<(), HostFailure> {
        self.flush()?;
        self.call(CMD_EXIT, "fmi2ExitInitializationMode", None)
    }

    /// Put the planned inputs into the mailbox: the next step carries them (or they are sent
    /// before the next other command).
    #[inline]
    pub fn stage_inputs(&mut self, real: &[f64], int: &[i32], boolean: &[i32]) {
        let mb = self.shm.mb();
        let mut k = 0;
        for v in real {
            mb.put_f64(k, *v);
            k += 1;
        }
        for v in int.iter().chain(boolean) {
            mb.put_i32(k, *v);
            k += 1;
        }
        self.staged = true;
        self.fresh = false;
    }

    /// The planned outputs at the current communication point: those the last step brought back,
    /// or read now (a round trip).
    #[inline]
    pub fn read_outputs(&mut self, real: &mut [f64], int: &mut [i32], boolean: &mut [i32]) -> Result<(), HostFailure> {
        if !self.fresh {
            self.flush()?;
            self.call(CMD_GET_OUTPUTS, "fmi2GetReal", None)?;
            self.fresh = true;
        }
        let mb = self.shm.mb();
        let mut k = 0;
        for v in real.iter_mut() {
            *v = mb.f64_at(k);
            k += 1;
        }
        for v in int.iter_mut().chain(boolean.iter_mut()) {
            *v = mb.i32_at(k);
            k += 1;
        }
        Ok(())
    }

    /// One step with the staged inputs: set them, fmi2DoStep(t, h), read the planned outputs (one
    /// round trip).
    #[inline]
    pub fn step(&mut self, t: f64, h: f64) -> Result<(), HostFailure> {
        debug_assert!(self.staged || self.io.inputs() == 0, "a step must carry its inputs");
        let mb = self.shm.mb();
        mb.t.store(t.to_bits(), Ordering::Relaxed);
        mb.h.store(h.to_bits(), Ordering::Relaxed);
        self.staged = false;
        self.fresh = false;
        self.call(CMD_STEP, "fmi2DoStep", Some(t))?;
        self.fresh = true;
        Ok(())
    }

    pub fn get_value(&mut self, vr: u32, ty: VarType) -> Result<f64, HostFailure> {
        self.flush()?;
        let mb = self.shm.mb();
        mb.n[0].store(vr, Ordering::Relaxed);
        mb.n[1].store(
            match ty {
                VarType::Real => 0,
                VarType::Integer | VarType::Enumeration => 1,
                _ => 2,
            },
            Ordering::Relaxed,
        );
        self.call(CMD_GET_VALUE, "fmi2Get", None)?;
        Ok(self.shm.mb().f64_at(0))
    }

    pub fn terminate(&mut self) -> Result<(), HostFailure> {
        self.flush()?;
        self.call(CMD_TERMINATE, "fmi2Terminate", None)
    }
}

impl Drop for HostedInstance {
    fn drop(&mut self) {
        // Ask the host to free the instance and exit; a dead or stuck one is killed. The child's
        // directory (its unpacked FMU) goes with `_dir`, the mailbox with `shm`.
        if self.dead.is_none() {
            let mb = self.shm.mb();
            self.seq += 1;
            mb.cmd.store(CMD_QUIT, Ordering::Relaxed);
            mb.req_seq.store(self.seq, Ordering::Release);
        }
        if let Some(mut c) = self.child.take() {
            let t_end = now_ns() + 2_000_000_000;
            loop {
                match c.try_wait() {
                    Ok(Some(_)) => break,
                    Ok(None) if now_ns() < t_end && self.dead.is_none() => std::thread::sleep(Duration::from_millis(1)),
                    _ => {
                        let _ = c.kill();
                        let _ = c.wait();
                        break;
                    }
                }
            }
        }
    }
}

/// What `harness fmu-host` runs with.
#[derive(Debug, Clone)]
pub struct HostArgs {
    pub shm: PathBuf,
    pub fmu: PathBuf,
    pub instance: String,
    pub temp_dir: PathBuf,
    pub logging_on: bool,
    pub echo_log: bool,
    pub parent_pid: Option<u32>,
}

/// The child's side: load the FMU (its own unpacked copy, in process), instantiate, and serve
/// the master's commands until it says quit or goes away.
pub fn serve(a: &HostArgs) -> anyhow::Result<()> {
    let shm = Shm::<HostBox>::open(&a.shm)?;
    let mb = shm.mb();
    mb.host_pid.store(std::process::id(), Ordering::Relaxed);
    let opts = LoadOptions {
        temp_parent: Some(a.temp_dir.clone()),
        logging_on: a.logging_on,
        echo_log: a.echo_log,
        isolate: None,
        ..LoadOptions::default()
    };
    let loaded = Fmu::load(&a.fmu, &opts).and_then(|f| f.instantiate(&a.instance).map(|i| (f, i)));
    let (_fmu, mut inst) = match loaded {
        Ok(x) => x,
        Err(e) => {
            mb.put_msg(&e.to_string());
            mb.state.store(ST_FAILED, Ordering::Release);
            return Ok(());
        }
    };
    mb.state.store(ST_READY, Ordering::Release);
    let parent = a.parent_pid;
    // SAFETY: getppid has no preconditions.
    let alive = || parent.is_none_or(|p| unsafe { libc::getppid() } as u32 == p);
    let mut io = HostIo::default();
    let (mut in_r, mut in_i, mut in_b) = (Vec::new(), Vec::new(), Vec::new());
    let (mut out_r, mut out_i, mut out_b) = (Vec::new(), Vec::new(), Vec::new());
    let mut seen = 0u64;
    loop {
        let mut b = Backoff::yielding();
        let mut polls = 0u64;
        let seq = loop {
            let s = mb.req_seq.load(Ordering::Acquire);
            if s != seen {
                break s;
            }
            polls += 1;
            if polls.is_multiple_of(4096) && !alive() {
                return Ok(()); // the master went away: the instance is freed on the way out
            }
            b.wait();
        };
        seen = seq;
        let cmd = mb.cmd.load(Ordering::Relaxed);
        let req_flags = mb.flags.load(Ordering::Relaxed);
        mb.flags.store(0, Ordering::Relaxed);
        let r: Result<(), FmuError> = match cmd {
            CMD_SETUP => {
                let tol = (req_flags & 1 == 1).then(|| f64::from_bits(mb.h.load(Ordering::Relaxed)));
                inst.setup_experiment(tol, f64::from_bits(mb.t.load(Ordering::Relaxed)), None)
            }
            CMD_SET => {
                let vr = mb.data[0].load(Ordering::Relaxed) as u32;
                if mb.n[0].load(Ordering::Relaxed) == 1 {
                    inst.set_real(&[vr], &[mb.f64_at(1)])
                } else if mb.n[1].load(Ordering::Relaxed) == 1 {
                    inst.set_integer(&[vr], &[mb.i32_at(1)])
                } else {
                    inst.set_boolean(&[vr], &[mb.i32_at(1)])
                }
            }
            CMD_CONFIGURE => {
                let mut k = 0;
                let mut lists: [Vec<u32>; 6] = Default::default();
                for (i, l) in lists.iter_mut().enumerate() {
                    for _ in 0..mb.n[i].load(Ordering::Relaxed) {
                        l.push(mb.data[k].load(Ordering::Relaxed) as u32);
                        k += 1;
                    }
                }
                let [a0, a1, a2, a3, a4, a5] = lists;
                io = HostIo { in_real: a0, in_int: a1, in_bool: a2, out_real: a3, out_int: a4, out_bool: a5 };
                in_r = vec![0.0; io.in_real.len()];
                in_i = vec![0; io.in_int.len()];
                in_b = vec![0; io.in_bool.len()];
                out_r = vec![0.0; io.out_real.len()];
                out_i = vec![0; io.out_int.len()];
                out_b = vec![0; io.out_bool.len()];
                Ok(())
            }
            CMD_ENTER => inst.enter_initialization_mode(),
            CMD_EXIT => inst.exit_initialization_mode(),
            CMD_SET_INPUTS | CMD_STEP => {
                let mut k = 0;
                for v in in_r.iter_mut() {
                    *v = mb.f64_at(k);
                    k += 1;
                }
                for v in in_i.iter_mut().chain(in_b.iter_mut()) {
                    *v = mb.i32_at(k);
                    k += 1;
                }
                let mut r = set_planned(&mut inst, &io, &in_r, &in_i, &in_b);
                if r.is_ok() && cmd == CMD_STEP {
                    let (t, h) =
                        (f64::from_bits(mb.t.load(Ordering::Relaxed)), f64::from_bits(mb.h.load(Ordering::Relaxed)));
                    r = inst.do_step(t, h);
                    if let Err(e) = &r {
                        if e.status() == Some(Status::Discard) && inst.wants_to_terminate().unwrap_or(false) {
                            mb.flags.store(1, Ordering::Relaxed);
                        }
                    }
                    if r.is_ok() {
                        r = get_planned(&mut inst, &io, &mut out_r, &mut out_i, &mut out_b);
                        put_outputs(mb, &out_r, &out_i, &out_b);
                    }
                }
                r
            }
            CMD_GET_OUTPUTS => {
                let r = get_planned(&mut inst, &io, &mut out_r, &mut out_i, &mut out_b);
                put_outputs(mb, &out_r, &out_i, &out_b);
                r
            }
            CMD_GET_VALUE => {
                let vr = mb.n[0].load(Ordering::Relaxed);
                let ty = match mb.n[1].load(Ordering::Relaxed) {
                    0 => VarType::Real,
                    1 => VarType::Integer,
                    _ => VarType::Boolean,
                };
                inst.get_value(vr, ty).map(|v| mb.put_f64(0, v.as_f64()))
            }
            CMD_TERMINATE => inst.terminate(),
            CMD_QUIT => {
                drop(inst);
                return Ok(());
            }
            other => {
                mb.put_msg(&format!("unknown host command {other}"));
                mb.answer.store(R_BAD, Ordering::Relaxed);
                mb.resp_seq.store(seq, Ordering::Release);
                continue;
            }
        };
        match r {
            Ok(()) => mb.answer.store(R_OK, Ordering::Relaxed),
            Err(e) => {
                let st = match e.status() {
                    Some(Status::Discard) => 0,
                    Some(Status::Error) => 1,
                    Some(Status::Fatal) => 2,
                    Some(Status::Pending) => 3,
                    Some(Status::Unknown(v)) => v.max(4),
                    None => 1,
                };
                mb.fmi_status.store(st, Ordering::Relaxed);
                mb.put_msg(&e.to_string());
                mb.answer.store(R_FMI, Ordering::Relaxed);
            }
        }
        mb.resp_seq.store(seq, Ordering::Release);
    }
}

fn set_planned(inst: &mut Instance, io: &HostIo, r: &[f64], i: &[i32], b: &[i32]) -> Result<(), FmuError> {
    if !io.in_real.is_empty() {
        inst.set_real(&io.in_real, r)?;
    }
    if !io.in_int.is_empty() {
        inst.set_integer(&io.in_int, i)?;
    }
    if !io.in_bool.is_empty() {
        inst.set_boolean(&io.in_bool, b)?;
    }
    Ok(())
}

fn get_planned(inst: &mut Instance, io: &HostIo, r: &mut [f64], i: &mut [i32], b: &mut [i32]) -> Result<(), FmuError> {
    if !io.out_real.is_empty() {
        inst.get_real(&io.out_real, r)?;
    }
    if !io.out_int.is_empty() {
        inst.get_integer(&io.out_int, i)?;
    }
    if !io.out_bool.is_empty() {
        inst.get_boolean(&io.out_bool, b)?;
    }
    Ok(())
}

fn put_outputs(mb: &HostBox, r: &[f64], i: &[i32], b: &[i32]) {
    let mut k = 0;
    for v in r {
        mb.put_f64(k, *v);
        k += 1;
    }
    for v in i.iter().chain(b) {
        mb.put_i32(k, *v);
        k += 1;
    }
}

/// The harness binary to start as the FMU host: `HARNESS_EXE` if set, the running program if it
/// is the harness, else the `harness` binary next to the running program (test binaries).
pub fn harness_exe() -> PathBuf {
    if let Some(p) = std::env::var_os("HARNESS_EXE") {
        return PathBuf::from(p);
    }
    if let Ok(me) = std::env::current_exe() {
        if me.file_stem().is_some_and(|s| s == "harness") {
            return me;
        }
        // Another program linking the harness library (a test binary in target/<profile>/deps/):
        // the `harness` binary beside it or one directory up.
        if let Some(c) = me.ancestors().skip(1).take(2).map(|d| d.join("harness")).find(|c| c.is_file()) {
            return c;
        }
    }
    Path::new("harness").to_path_buf()
}
