//! `--isolate`: an FMU instance in a child process (`harness fmu-host`), so that whatever the FMU
//! does (a signal, an abort in an ELF constructor, a hang) the master survives, names what
//! happened, keeps what it recorded and cleans up.
//!
//! The two processes share a mailbox in /dev/shm ([`HostBox`], atomics only, through
//! [`crate::runtime::shm::Shm`] as the emulated DAQ does). The master writes a command and its data,
//! then `req_seq`; the host executes it on its own in-process [`Instance`] and answers with
//! `resp_seq`. A co-simulation step is one round trip ([`CMD_STEP`]): the planned inputs go in,
//! the host sets them, calls fmi2DoStep and reads the planned outputs, which come back. Waiting is
//! `sched_yield`, then short naps ([`Backoff::yielding`]); while it waits the master checks the
//! child every few hundred polls (`waitpid(WNOHANG)`) and the call's deadline.
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::{Fmu, FmuError, Instance, Interface, LoadOptions, Status, Value, VarType};
use crate::runtime::rt::now_ns;
use crate::runtime::shm::{unique_shm_path, Backoff, Layout, Shm};

const MAGIC: u64 = 0x3154_534f_4855_4d46; // "FMUHOST1" little-endian
const VERSION: u32 = 3;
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
/// Serve one more instance (its mailbox, FMU and name in the message; sent through the door).
const CMD_ADD: u32 = 12;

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
    /// The command the host is executing (0: none): a crash is named by it.
    busy: AtomicU32,
    _p1: [AtomicU64; 5],
    // One cache line for a round trip's control words: the two sides take turns on it, so the
    // request and the answer each move one line (besides the values).
    req_seq: AtomicU64,
    resp_seq: AtomicU64,
    t: AtomicU64,
    h: AtomicU64,
    cmd: AtomicU32,
    answer: AtomicU32,
    /// The FMI status of a failed call (0 Discard, 1 Error, 2 Fatal, 3 Pending, else unknown).
    fmi_status: AtomicU32,
    /// Bit 0: tolerance given (setup) / the FMU asks to terminate (after a Discard in a step).
    flags: AtomicU32,
    msg_len: AtomicU32,
    _p2: [AtomicU32; 3],
    n: [AtomicU32; 6],
    _p3: [AtomicU32; 10],
    data: [AtomicU64; DATA],
    msg: [AtomicU64; MSG],
}

// The control words of a round trip share one cache line.
const _: () = assert!(
    std::mem::offset_of!(HostBox, req_seq) % 64 == 0
        && std::mem::offset_of!(HostBox, msg_len) / 64 == std::mem::offset_of!(HostBox, req_seq) / 64
);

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

/// Where a join waits for the host to load its FMU (the crash and hang messages name it).
const LOADING: &str = "while loading its binary and in fmi2Instantiate";

/// How long a waiting side spins before it yields its core. The master and one host keep a core
/// each, so the answer usually comes within a spin (a step of the paper's FMUs takes about
/// 0.1 µs); the budget bounds what a wait costs a machine with more work than cores.
const SPIN_NS: u64 = 20_000;

/// The wait of both sides: spin for [`SPIN_NS`], then yield, then nap (a host idle between runs
/// or a master waiting for a long call costs no core).
fn host_backoff() -> Backoff {
    Backoff::spinning(SPIN_NS)
}

/// The FMI call a host command stands for (what a crash during it is named by).
fn call_of(cmd: u32) -> &'static str {
    match cmd {
        CMD_SETUP => "fmi2SetupExperiment",
        CMD_SET => "fmi2Set",
        CMD_CONFIGURE => "configure",
        CMD_ENTER => "fmi2EnterInitializationMode",
        CMD_EXIT => "fmi2ExitInitializationMode",
        CMD_SET_INPUTS => "fmi2SetReal",
        CMD_GET_OUTPUTS => "fmi2GetReal",
        CMD_STEP => "fmi2DoStep",
        CMD_GET_VALUE => "fmi2Get",
        CMD_TERMINATE => "fmi2Terminate",
        CMD_QUIT => "fmi2FreeInstance",
        CMD_ADD => LOADING,
        _ => "an unknown command",
    }
}

/// One `harness fmu-host` process and the instances it serves (each with its own mailbox).
struct HostProcess {
    child: Option<Child>,
    /// Its private temporary directory (the unpacked FMUs), removed on drop.
    _dir: tempfile::TempDir,
    exe: PathBuf,
    /// The mailbox of the first instance: joins are asked for through it.
    door: Arc<Shm<HostBox>>,
    /// Every instance's label and mailbox: a crash is named by the one whose call was in flight.
    members: Vec<(String, Arc<Shm<HostBox>>)>,
    /// Why the process is gone (a crash, a hang): every later call fails with it.
    dead: Option<String>,
}

/// A host process shared by the instances of one run.
struct SharedHost {
    /// Set with `inner.dead`: read on every call without the lock.
    gone: AtomicBool,
    inner: Mutex<HostProcess>,
}

impl SharedHost {
    fn lock(&self) -> std::sync::MutexGuard<'_, HostProcess> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl SharedHost {
    /// The host process has exited (or was found dead).
    fn exited(&self) -> bool {
        let mut p = self.lock();
        p.dead.is_some() || p.child.as_mut().is_none_or(|c| matches!(c.try_wait(), Ok(Some(_))))
    }
}

/// Why a round trip has no answer.
enum Stall {
    Exited,
    Hung,
}

/// The host's answer in mailbox `mb`: OK, or the FMU's status and message.
#[inline]
fn read_answer(mb: &HostBox) -> Result<(), HostFailure> {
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

/// Post command `cmd` (its data is in the mailbox) and wait for the answer, watching the host
/// (at most every millisecond: a spinning wait polls far more often) and the deadline.
#[inline]
fn post_and_wait(shm: &Shm<HostBox>, cmd: u32, timeout_ns: u64, host: &SharedHost) -> Result<(), Stall> {
    let mb = shm.mb();
    // The master is the mailbox's only writer: the next number follows the last one posted.
    let seq = mb.req_seq.load(Ordering::Relaxed) + 1;
    mb.cmd.store(cmd, Ordering::Relaxed);
    mb.req_seq.store(seq, Ordering::Release);
    let mut b = host_backoff();
    let mut polls = 0u32;
    let (mut t_start, mut t_alive) = (0u64, 0u64);
    while mb.resp_seq.load(Ordering::Acquire) != seq {
        polls = polls.wrapping_add(1);
        if polls.is_multiple_of(256) {
            let now = now_ns();
            if t_start == 0 {
                (t_start, t_alive) = (now, now);
            }
            if now - t_alive > 1_000_000 {
                t_alive = now;
                if host.exited() {
                    return Err(Stall::Exited);
                }
            }
            if now - t_start > timeout_ns {
                return Err(Stall::Hung);
            }
        }
        b.wait();
    }
    Ok(())
}

impl Drop for HostProcess {
    fn drop(&mut self) {
        // Every instance has asked to quit (its drop): the host exits once it has freed them all.
        // A dead or stuck one is killed. The directory goes with `_dir`.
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

/// The host processes of one run: its isolated instances share one (per harness executable), so
/// that the master and the host each keep a core and a step is one spinning round trip per FMU.
#[derive(Default)]
pub struct HostGroup {
    hosts: Vec<Arc<SharedHost>>,
}

/// The master's side: one FMU instance served by a `harness fmu-host` child.
pub struct HostedInstance {
    shm: Arc<Shm<HostBox>>,
    host: Arc<SharedHost>,
    label: String,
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
    /// An instance `name` of `fmu` in the group's host process (started for the first instance):
    /// returns once the host has loaded the binary and instantiated (or died trying).
    pub fn spawn(fmu: &Fmu, name: &str, group: &mut HostGroup) -> Result<HostedInstance, FmuError> {
        let h = Self::spawn_in(fmu, name, group)?;
        // A host joins the group once its first instance is up (a failed start serves no one).
        if !group.hosts.iter().any(|g| Arc::ptr_eq(g, &h.host)) {
            group.hosts.push(h.host.clone());
        }
        Ok(h)
    }

    fn spawn_in(fmu: &Fmu, name: &str, group: &HostGroup) -> Result<HostedInstance, FmuError> {
        let iso = fmu.isolation().cloned().ok_or_else(|| FmuError::Unsupported {
            file: fmu.path().to_path_buf(),
            what: "not loaded isolated".into(),
        })?;
        let unsupported = |what: String| FmuError::Unsupported { file: fmu.path().to_path_buf(), what };
        let path = unique_shm_path("harness-fmu-host");
        let shm = Arc::new(
            Shm::<HostBox>::create(&path).map_err(|e| unsupported(format!("cannot create the host mailbox: {e:#}")))?,
        );
        let label = format!("'{}' (instance '{}')", fmu.model_identifier(), name);
        let live = group.hosts.iter().find(|h| !h.gone.load(Ordering::Relaxed) && h.lock().exe == iso.exe);
        let host = match live {
            Some(h) => h.clone(),
            None => start_host(fmu, &iso, &path, name, shm.clone())?,
        };
        let mut h = HostedInstance {
            shm,
            host,
            label,
            timeout_ns: iso.call_timeout.as_nanos().min(u64::MAX as u128) as u64,
            io: HostIo::default(),
            dead: None,
            staged: false,
            fresh: false,
        };
        let joined = {
            let mut p = h.host.lock();
            p.members.push((h.label.clone(), h.shm.clone()));
            (!Arc::ptr_eq(&p.door, &h.shm)).then(|| p.door.clone())
        };
        if let Some(door) = joined {
            // The host loads the FMU in its own process, with the options this one was loaded with.
            let opts = fmu.load_options();
            door.mb().put_msg(&format!("{}\n{}\n{}", path.display(), fmu.path().display(), name));
            let flags = opts.logging_on as u32 | (opts.echo_log as u32) << 1 | interface_bits(fmu.interface());
            door.mb().flags.store(flags, Ordering::Relaxed);
            h.call_via(&door, CMD_ADD, LOADING).map_err(|f| unsupported(f.message))?;
        }
        match h.shm.mb().state.load(Ordering::Acquire) {
            ST_READY => Ok(h),
            ST_FAILED => Err(unsupported(h.shm.mb().get_msg())),
            _ => {
                // The first instance: loading (dlopen, the library's constructors) and
                // fmi2Instantiate happen in the child now.
                let t0 = now_ns();
                let mut b = Backoff::yielding();
                let mut polls = 0u64;
                loop {
                    match h.shm.mb().state.load(Ordering::Acquire) {
                        ST_READY => return Ok(h),
                        ST_FAILED => return Err(unsupported(h.shm.mb().get_msg())),
                        _ => {}
                    }
                    polls += 1;
                    if polls.is_multiple_of(64) {
                        if let Some(why) = h.check_alive(LOADING, None) {
                            return Err(unsupported(why));
                        }
                        if now_ns().saturating_sub(t0) > h.timeout_ns {
                            return Err(unsupported(h.hung(LOADING, None)));
                        }
                    }
                    b.wait();
                }
            }
        }
    }

    pub fn label(&self) -> &str {
        &self.label
    }

    /// The process that serves this instance (shared by the instances of one [`HostGroup`]).
    pub fn host_pid(&self) -> u32 {
        self.shm.mb().host_pid.load(Ordering::Relaxed)
    }

    /// The host exited: the message, naming the instance and call in flight, with the signal or
    /// status. Every member of the host fails with it from then on.
    fn check_alive(&mut self, call: &str, t: Option<f64>) -> Option<String> {
        let mut p = self.host.lock();
        if let Some(d) = &p.dead {
            self.dead = Some(d.clone());
            return Some(d.clone());
        }
        let st = match p.child.as_mut()?.try_wait() {
            Ok(Some(st)) => st,
            _ => return None,
        };
        use std::os::unix::process::ExitStatusExt;
        let how = match st.signal() {
            Some(sig) => signal_name(sig),
            None => format!("exit status {}", st.code().unwrap_or(-1)),
        };
        // The host marks the command it is executing in its mailbox (a join in the door's).
        let busy = p.members.iter().find_map(|(l, m)| match m.mb().busy.load(Ordering::Acquire) {
            0 => None,
            CMD_ADD => Some((self.label.clone(), LOADING, true)),
            _ if Arc::ptr_eq(m, &self.shm) => Some((l.clone(), call, true)),
            cmd => Some((l.clone(), call_of(cmd), false)),
        });
        let (label, call, own) = busy.unwrap_or_else(|| (self.label.clone(), call, true));
        let at = match t {
            Some(t) if own => format!(" at t = {} s", crate::util::fmt_time(t)),
            _ => String::new(),
        };
        let m = if call.starts_with("while") {
            format!("FMU {label} crashed {call}{at} ({how})")
        } else {
            format!("FMU {label} crashed in {call}{at} ({how})")
        };
        p.child = None;
        p.dead = Some(m.clone());
        self.host.gone.store(true, Ordering::Relaxed);
        self.dead = Some(m.clone());
        Some(m)
    }

    /// The call did not return in time: kill the host, say so.
    fn hung(&mut self, call: &str, t: Option<f64>) -> String {
        let mut p = self.host.lock();
        if let Some(mut c) = p.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        let at = t.map(|t| format!(" at t = {} s", crate::util::fmt_time(t))).unwrap_or_default();
        let m = format!(
            "FMU {} hung in {call}{at}: no return within {} s (--call-timeout); its host process was killed",
            self.label,
            crate::util::fmt_time(self.timeout_ns as f64 * 1e-9)
        );
        p.dead.get_or_insert_with(|| m.clone());
        self.host.gone.store(true, Ordering::Relaxed);
        self.dead = Some(m.clone());
        m
    }

    /// One round trip: the command and its data are in the mailbox.
    #[inline]
    fn call(&mut self, cmd: u32, call: &'static str, t: Option<f64>) -> Result<(), HostFailure> {
        self.not_dead()?;
        match post_and_wait(&self.shm, cmd, self.timeout_ns, &self.host) {
            Ok(()) => read_answer(self.shm.mb()),
            Err(stall) => Err(self.stalled(stall, call, t)),
        }
    }

    /// A command through the door's mailbox (a join), named by this instance.
    fn call_via(&mut self, door: &Shm<HostBox>, cmd: u32, call: &'static str) -> Result<(), HostFailure> {
        self.not_dead()?;
        match post_and_wait(door, cmd, self.timeout_ns, &self.host) {
            Ok(()) => read_answer(door.mb()),
            Err(stall) => Err(self.stalled(stall, call, None)),
        }
    }

    #[inline]
    fn not_dead(&mut self) -> Result<(), HostFailure> {
        if self.dead.is_none() && self.host.gone.load(Ordering::Relaxed) {
            self.dead = self.host.lock().dead.clone();
        }
        match &self.dead {
            None => Ok(()),
            Some(d) => Err(HostFailure { message: format!("not called: {d}"), status: None, terminate: false }),
        }
    }

    /// Why a round trip has no answer: the host crashed (named by the call in flight) or hung.
    fn stalled(&mut self, stall: Stall, call: &'static str, t: Option<f64>) -> HostFailure {
        // A crash just before the deadline is still a crash.
        let message = match stall {
            Stall::Hung if !self.host.exited() => self.hung(call, t),
            _ => self.check_alive(call, t).unwrap_or_else(|| format!("FMU {} vanished in {call}", self.label)),
        };
        HostFailure { message, status: None, terminate: false }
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
        // Ask the host to free the instance (it exits with its last one); the process is reaped
        // with the last member ([`HostProcess`]'s drop), the mailbox goes with the last `shm`.
        if self.dead.is_none() && !self.host.gone.load(Ordering::Relaxed) {
            let mb = self.shm.mb();
            let seq = mb.req_seq.load(Ordering::Relaxed) + 1;
            mb.cmd.store(CMD_QUIT, Ordering::Relaxed);
            mb.req_seq.store(seq, Ordering::Release);
        }
        // The process's member list holds the mailbox too: a crash while freeing is named by it.
    }
}

/// Start `harness fmu-host` for the first instance of a group (its mailbox is the door).
fn start_host(
    fmu: &Fmu,
    iso: &super::Isolation,
    shm_path: &Path,
    name: &str,
    door: Arc<Shm<HostBox>>,
) -> Result<Arc<SharedHost>, FmuError> {
    let opts = fmu.load_options();
    let io_err = |action, source| FmuError::Io { file: fmu.path().to_path_buf(), action, source };
    let parent = opts.temp_parent.clone().unwrap_or_else(std::env::temp_dir);
    let dir = tempfile::Builder::new()
        .prefix(&format!("harness-fmu-{}-host-", std::process::id()))
        .tempdir_in(&parent)
        .map_err(|e| io_err("create a host directory for", e))?;
    let mut cmd = Command::new(&iso.exe);
    cmd.arg("fmu-host")
        .arg("--shm")
        .arg(shm_path)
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
    // The host instantiates the interface this process loaded.
    match fmu.interface() {
        Some(Interface::CoSimulation) => cmd.args(["--interface", "cs"]),
        Some(Interface::ScheduledExecution) => cmd.args(["--interface", "se"]),
        None => &mut cmd,
    };
    let child = cmd.spawn().map_err(|e| FmuError::Unsupported {
        file: fmu.path().to_path_buf(),
        what: format!("cannot start the FMU host `{} fmu-host`: {e}", iso.exe.display()),
    })?;
    let p = HostProcess { child: Some(child), _dir: dir, exe: iso.exe.clone(), door, members: Vec::new(), dead: None };
    Ok(Arc::new(SharedHost { gone: AtomicBool::new(false), inner: Mutex::new(p) }))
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
    /// The FMI 3.0 interface to instantiate (None: FMI 2.0, or the FMU's default).
    pub interface: Option<Interface>,
}

/// The FMI 3.0 interface in a load request's flags (bits 2 and 3; neither: the default).
fn interface_bits(i: Option<Interface>) -> u32 {
    match i {
        None => 0,
        Some(Interface::CoSimulation) => 4,
        Some(Interface::ScheduledExecution) => 8,
    }
}

fn interface_of(flags: u32) -> Option<Interface> {
    match flags & 12 {
        4 => Some(Interface::CoSimulation),
        8 => Some(Interface::ScheduledExecution),
        _ => None,
    }
}

/// One instance the host serves: its mailbox, its FMU, its plan and buffers.
struct Served {
    // Dropped in this order: the instance is freed while its library is loaded.
    inst: Instance,
    _fmu: Fmu,
    shm: Shm<HostBox>,
    io: HostIo,
    bufs: Buffers,
    seen: u64,
}

/// A step's planned inputs and outputs, by type.
#[derive(Default)]
struct Buffers {
    in_r: Vec<f64>,
    in_i: Vec<i32>,
    in_b: Vec<i32>,
    out_r: Vec<f64>,
    out_i: Vec<i32>,
    out_b: Vec<i32>,
}

/// Load and instantiate an FMU for mailbox `shm`, and say so in it (ready, or failed with why).
fn load_served(shm: Shm<HostBox>, fmu: &Path, instance: &str, a: &HostArgs, flags: u32) -> Option<Served> {
    let mb = shm.mb();
    mb.host_pid.store(std::process::id(), Ordering::Relaxed);
    let opts = LoadOptions {
        temp_parent: Some(a.temp_dir.clone()),
        logging_on: flags & 1 == 1,
        echo_log: flags & 2 == 2,
        isolate: None,
        interface: interface_of(flags),
        ..LoadOptions::default()
    };
    match Fmu::load(fmu, &opts).and_then(|f| f.instantiate(instance).map(|i| (f, i))) {
        Ok((f, inst)) => {
            mb.state.store(ST_READY, Ordering::Release);
            Some(Served { inst, _fmu: f, shm, io: HostIo::default(), bufs: Buffers::default(), seen: 0 })
        }
        Err(e) => {
            mb.put_msg(&e.to_string());
            mb.state.store(ST_FAILED, Ordering::Release);
            None
        }
    }
}

/// The child's side: load the first FMU (its own unpacked copy, in process), instantiate, and
/// serve the master's commands to it and to the instances that join, until each has quit or the
/// master goes away.
pub fn serve(a: &HostArgs) -> anyhow::Result<()> {
    let flags = a.logging_on as u32 | (a.echo_log as u32) << 1 | interface_bits(a.interface);
    let Some(first) = load_served(Shm::<HostBox>::open(&a.shm)?, &a.fmu, &a.instance, a, flags) else {
        return Ok(());
    };
    let mut served = vec![first];
    let parent = a.parent_pid;
    // SAFETY: getppid has no preconditions.
    let alive = || parent.is_none_or(|p| unsafe { libc::getppid() } as u32 == p);
    while !served.is_empty() {
        let mut b = host_backoff();
        let mut polls = 0u64;
        let (i, seq) = 'wait: loop {
            for (i, s) in served.iter().enumerate() {
                let q = s.shm.mb().req_seq.load(Ordering::Acquire);
                if q != s.seen {
                    break 'wait (i, q);
                }
            }
            polls += 1;
            if polls.is_multiple_of(4096) && !alive() {
                return Ok(()); // the master went away: the instances are freed on the way out
            }
            b.wait();
        };
        served[i].seen = seq;
        let cmd = served[i].shm.mb().cmd.load(Ordering::Relaxed);
        served[i].shm.mb().busy.store(cmd, Ordering::Release);
        match cmd {
            CMD_QUIT => {
                let Served { inst, _fmu, shm, .. } = served.swap_remove(i);
                drop(inst); // fmi2FreeInstance, named by `busy` if it crashes
                shm.mb().busy.store(0, Ordering::Release);
                continue;
            }
            CMD_ADD => {
                let (text, f) = (served[i].shm.mb().get_msg(), served[i].shm.mb().flags.load(Ordering::Relaxed));
                let mut parts = text.splitn(3, '\n');
                let (shm, fmu, name) = (parts.next(), parts.next(), parts.next());
                let r = match (shm, fmu, name) {
                    (Some(shm), Some(fmu), Some(name)) => {
                        Shm::<HostBox>::open(Path::new(shm)).map(|m| load_served(m, Path::new(fmu), name, a, f))
                    }
                    _ => Err(anyhow::anyhow!("a join without mailbox, FMU and instance")),
                };
                let door = served[i].shm.mb();
                match &r {
                    Ok(_) => door.answer.store(R_OK, Ordering::Relaxed),
                    Err(e) => {
                        door.put_msg(&format!("{e:#}"));
                        door.answer.store(R_BAD, Ordering::Relaxed);
                    }
                }
                served.extend(r.ok().flatten());
                let mb = served[i].shm.mb();
                mb.busy.store(0, Ordering::Relaxed);
                mb.resp_seq.store(seq, Ordering::Release);
            }
            _ => {
                execute(&mut served[i], cmd);
                let mb = served[i].shm.mb();
                mb.busy.store(0, Ordering::Relaxed);
                mb.resp_seq.store(seq, Ordering::Release);
            }
        }
    }
    Ok(())
}

/// One command of an instance's mailbox, answered in it (all but the sequence number).
fn execute(s: &mut Served, cmd: u32) {
    let Served { shm, inst, io, bufs, .. } = s;
    let mb = shm.mb();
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
            configure(mb, io, bufs);
            Ok(())
        }
        CMD_ENTER => inst.enter_initialization_mode(),
        CMD_EXIT => inst.exit_initialization_mode(),
        CMD_SET_INPUTS | CMD_STEP => set_inputs_and_step(mb, inst, io, bufs, cmd == CMD_STEP),
        CMD_GET_OUTPUTS => {
            let r = get_planned(inst, io, &mut bufs.out_r, &mut bufs.out_i, &mut bufs.out_b);
            put_outputs(mb, &bufs.out_r, &bufs.out_i, &bufs.out_b);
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
        other => {
            mb.put_msg(&format!("unknown host command {other}"));
            mb.answer.store(R_BAD, Ordering::Relaxed);
            return;
        }
    };
    answer(mb, r);
}

/// CMD_CONFIGURE: the planned value references (six lists, their lengths in `n`) and buffers for them.
fn configure(mb: &HostBox, io: &mut HostIo, bufs: &mut Buffers) {
    let mut k = 0;
    let mut lists: [Vec<u32>; 6] = Default::default();
    for (i, l) in lists.iter_mut().enumerate() {
        for _ in 0..mb.n[i].load(Ordering::Relaxed) {
            l.push(mb.data[k].load(Ordering::Relaxed) as u32);
            k += 1;
        }
    }
    let [a0, a1, a2, a3, a4, a5] = lists;
    *io = HostIo { in_real: a0, in_int: a1, in_bool: a2, out_real: a3, out_int: a4, out_bool: a5 };
    *bufs = Buffers {
        in_r: vec![0.0; io.in_real.len()],
        in_i: vec![0; io.in_int.len()],
        in_b: vec![0; io.in_bool.len()],
        out_r: vec![0.0; io.out_real.len()],
        out_i: vec![0; io.out_int.len()],
        out_b: vec![0; io.out_bool.len()],
    };
}

/// CMD_SET_INPUTS and CMD_STEP: the planned inputs from the mailbox, then (`step`) the step and its
/// planned outputs into the mailbox; after fmi2Discard, flag 1 says the FMU asks to terminate.
fn set_inputs_and_step(
    mb: &HostBox,
    inst: &mut Instance,
    io: &HostIo,
    bufs: &mut Buffers,
    step: bool,
) -> Result<(), FmuError> {
    let mut k = 0;
    for v in bufs.in_r.iter_mut() {
        *v = mb.f64_at(k);
        k += 1;
    }
    for v in bufs.in_i.iter_mut().chain(bufs.in_b.iter_mut()) {
        *v = mb.i32_at(k);
        k += 1;
    }
    let mut r = set_planned(inst, io, &bufs.in_r, &bufs.in_i, &bufs.in_b);
    if r.is_ok() && step {
        let (t, h) = (f64::from_bits(mb.t.load(Ordering::Relaxed)), f64::from_bits(mb.h.load(Ordering::Relaxed)));
        r = inst.do_step(t, h);
        if let Err(e) = &r {
            if e.status() == Some(Status::Discard) && inst.wants_to_terminate().unwrap_or(false) {
                mb.flags.store(1, Ordering::Relaxed);
            }
        }
        if r.is_ok() {
            r = get_planned(inst, io, &mut bufs.out_r, &mut bufs.out_i, &mut bufs.out_b);
            put_outputs(mb, &bufs.out_r, &bufs.out_i, &bufs.out_b);
        }
    }
    r
}

/// The answer of a command: OK, or the FMI status and message of its failure.
fn answer(mb: &HostBox, r: Result<(), FmuError>) {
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
