//! The shared-memory mailbox between the harness and the emulated DAQ card: a file in /dev/shm
//! mapped by both processes, holding only atomics (a round trip costs about
//! 0.35 µs here, against 47 µs for loopback UDP).
//!
//! Lock-step: the harness writes the DAC register, then a request "sample k" (req_k, then req_seq
//! with Release); the emulator advances its plant to sample k holding the DAC register over each
//! step, converts x(t_k) and answers (resp_*, then resp_seq = req_seq with Release).
//! Wall clock: the emulator publishes each sample through a seqlock (adc_*) on its own clock and
//! reads the DAC register whenever it steps; the harness reads the newest sample without waiting.
use std::fs::{File, OpenOptions};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{fence, AtomicU32, AtomicU64, Ordering};

use anyhow::{bail, Context};

pub const MAGIC: u64 = 0x3158_4f42_4c4c_4948; // "HILLBOX1" little-endian
pub const VERSION: u32 = 1;

/// Status of a reading.
pub const ST_OK: u32 = 0;
pub const ST_DROPPED: u32 = 1;

/// Emulator states.
pub const EMU_STARTING: u32 = 0;
pub const EMU_READY: u32 = 1;
pub const EMU_RUNNING: u32 = 2;
pub const EMU_EXITED: u32 = 3;
pub const EMU_FAILED: u32 = 4;

/// Harness commands.
pub const CMD_NONE: u32 = 0;
pub const CMD_START: u32 = 1;
pub const CMD_STOP: u32 = 2;

/// The mailbox layout (`repr(C)`, atomics only, so both processes see one consistent layout).
#[repr(C, align(64))]
pub struct Mailbox {
    pub magic: AtomicU64,
    pub version: AtomicU32,
    pub emulator_state: AtomicU32,
    pub emulator_pid: AtomicU32,
    pub clock_mode: AtomicU32, // 0 lock-step, 1 wall
    // Converter tables, published by the emulator before EMU_READY (f64 bits).
    pub ai_maxdata: AtomicU32,
    pub ao_maxdata: AtomicU32,
    pub ai_min: AtomicU64,
    pub ai_max: AtomicU64,
    pub ao_min: AtomicU64,
    pub ao_max: AtomicU64,
    // Harness command and the run's grid.
    pub cmd: AtomicU32,
    pub _pad0: AtomicU32,
    pub ts_ns: AtomicU64,
    pub t0_bits: AtomicU64,
    pub grid_origin_ns: AtomicU64,
    pub n_samples: AtomicU64,
    // DAC register: what the card outputs until the next write.
    pub dac_code: AtomicU32,
    pub dac_writes: AtomicU32,
    // Lock-step request/answer.
    pub req_seq: AtomicU64,
    pub req_k: AtomicU64,
    pub resp_seq: AtomicU64,
    pub resp_k: AtomicU64,
    pub resp_code: AtomicU32,
    pub resp_status: AtomicU32,
    // Wall-clock sample, seqlock-protected.
    pub adc_seq: AtomicU64,
    pub adc_k: AtomicU64,
    pub adc_code: AtomicU32,
    pub adc_status: AtomicU32,
    /// Emulator loop counter (liveness).
    pub heartbeat: AtomicU64,
    /// Samples the emulator stepped its plant with the DAC register (for the report).
    pub plant_steps: AtomicU64,
}

pub const SIZE: usize = std::mem::size_of::<Mailbox>();

/// A mailbox layout shared by two processes: `repr(C)`, atomics only (so all-zero bytes are a valid
/// value and every access is race-free), with a magic number and a version at fixed places.
///
/// # Safety
/// Implementors must be `repr(C)` structs of atomics (or arrays of them) only, valid when zeroed.
pub unsafe trait Layout: Sized {
    const MAGIC: u64;
    const VERSION: u32;
    /// What the file is, for messages ("DAQ mailbox", "FMU host mailbox").
    const WHAT: &'static str;
    fn magic(&self) -> &AtomicU64;
    fn version(&self) -> &AtomicU32;
}

// SAFETY: Mailbox is repr(C) and holds only atomics.
unsafe impl Layout for Mailbox {
    const MAGIC: u64 = MAGIC;
    const VERSION: u32 = VERSION;
    const WHAT: &'static str = "DAQ mailbox";
    fn magic(&self) -> &AtomicU64 {
        &self.magic
    }
    fn version(&self) -> &AtomicU32 {
        &self.version
    }
}

/// A fresh mailbox path `<prefix>-<pid>-<n>-<µs>` under /dev/shm (the temp dir where /dev/shm is
/// missing).
pub fn unique_shm_path(prefix: &str) -> PathBuf {
    static N: AtomicU64 = AtomicU64::new(0);
    let dir = if Path::new("/dev/shm").is_dir() { PathBuf::from("/dev/shm") } else { std::env::temp_dir() };
    let n = N.fetch_add(1, Ordering::Relaxed);
    let nanos = super::rt::now_ns();
    dir.join(format!("{prefix}-{}-{}-{}", std::process::id(), n, nanos % 1_000_000))
}

impl Shm<Mailbox> {
    /// A fresh DAQ mailbox path.
    pub fn unique_path() -> PathBuf {
        unique_shm_path("harness-hil")
    }
}

/// The pid in the name of a mailbox [`unique_shm_path`] made (`harness-<kind>-<pid>-...`, or
/// `.harness-<kind>-<pid>-....<pid>.tmp` while it is made): its creator, which removes it.
fn mailbox_owner(name: &str) -> Option<i32> {
    let rest = name.strip_prefix('.').unwrap_or(name);
    crate::util::pid_after(rest, "harness-fmu-host-").or_else(|| crate::util::pid_after(rest, "harness-hil-"))
}

/// Allocate the mailbox's pages now. A sparse file maps fine on a full /dev/shm, and the first
/// touch of a page that cannot be allocated kills the process with SIGBUS, without a word.
fn reserve(file: &File, len: u64) -> std::io::Result<()> {
    match rustix::fs::fallocate(file, rustix::fs::FallocateFlags::empty(), 0, len) {
        Ok(()) => Ok(()),
        // A file system without fallocate (the temp dir where /dev/shm is missing): write zeros.
        Err(rustix::io::Errno::OPNOTSUPP) => std::io::Write::write_all(&mut &*file, &vec![0u8; len as usize]),
        Err(e) => Err(e.into()),
    }
}

/// A mapped mailbox. The creator removes the file when dropped.
pub struct Shm<M: Layout = Mailbox> {
    ptr: *mut M,
    path: PathBuf,
    owner: bool,
    _file: File,
}

// SAFETY: the mapping holds only atomics (Layout's contract); it is shared by design.
unsafe impl<M: Layout> Send for Shm<M> {}
// SAFETY: as for Send: every access to the mapping through `&Shm` is an atomic operation on a field
// of M, so concurrent use from several threads (or processes) is race-free.
unsafe impl<M: Layout> Sync for Shm<M> {}

impl<M: Layout> Shm<M> {
    /// Create a new zeroed mailbox file (fails if it exists). It is initialised under a temporary
    /// name and renamed into place, so the other side never maps a half-made mailbox.
    pub fn create(path: &Path) -> anyhow::Result<Shm<M>> {
        if let Some(dir) = path.parent() {
            crate::util::sweep_dead(dir, mailbox_owner);
        }
        if path.exists() {
            bail!("the {} {} exists already", M::WHAT, path.display());
        }
        let tmp = path.with_file_name(format!(
            ".{}.{}.tmp",
            path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
            std::process::id()
        ));
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&tmp)
            .with_context(|| format!("creating the {} {}", M::WHAT, tmp.display()))?;
        let made = reserve(&file, std::mem::size_of::<M>() as u64)
            .map_err(|e| {
                let dir = path.parent().unwrap_or(Path::new("/"));
                let full = if e.raw_os_error() == Some(libc::ENOSPC) {
                    format!(": {} is full (free space there or mount it larger)", dir.display())
                } else {
                    String::new()
                };
                anyhow::anyhow!(
                    "cannot reserve {} bytes for the {} {}: {e}{full}",
                    std::mem::size_of::<M>(),
                    M::WHAT,
                    tmp.display()
                )
            })
            .and_then(|()| Self::map(file, path, true));
        let shm = match made {
            Ok(s) => s,
            Err(e) => {
                let _ = std::fs::remove_file(&tmp);
                return Err(e);
            }
        };
        shm.mb().version().store(M::VERSION, Ordering::Relaxed);
        shm.mb().magic().store(M::MAGIC, Ordering::Release);
        if let Err(e) = std::fs::rename(&tmp, path) {
            let _ = std::fs::remove_file(&tmp);
            bail!("publishing the {} {}: {e}", M::WHAT, path.display());
        }
        Ok(shm)
    }

    /// Map an existing mailbox created by the other side.
    pub fn open(path: &Path) -> anyhow::Result<Shm<M>> {
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .with_context(|| format!("opening the DAQ mailbox {} (is the emulator running?)", path.display()))?;
        let len = file.metadata()?.len();
        let size = std::mem::size_of::<M>();
        if len < size as u64 {
            bail!("{} is {} bytes, not a {} ({} bytes)", path.display(), len, M::WHAT, size);
        }
        let shm = Self::map(file, path, false)?;
        let magic = shm.mb().magic().load(Ordering::Acquire);
        let version = shm.mb().version().load(Ordering::Relaxed);
        if magic != M::MAGIC || version != M::VERSION {
            bail!("{} is not a harness {} of version {}", path.display(), M::WHAT, M::VERSION);
        }
        Ok(shm)
    }

    fn map(file: File, path: &Path, owner: bool) -> anyhow::Result<Shm<M>> {
        use std::os::fd::AsRawFd;
        // SAFETY: mapping size_of::<M>() bytes of a file at least that long, shared, read/write.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                std::mem::size_of::<M>(),
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            bail!("mmap of {} failed: {}", path.display(), std::io::Error::last_os_error());
        }
        Ok(Shm { ptr: p as *mut M, path: path.to_path_buf(), owner, _file: file })
    }

    #[inline]
    pub fn mb(&self) -> &M {
        // SAFETY: ptr is a live mapping of size_of::<M>() bytes, page-aligned, all-atomic content (Layout).
        unsafe { &*self.ptr }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl<M: Layout> Drop for Shm<M> {
    fn drop(&mut self) {
        // SAFETY: unmapping the mapping made in `map`.
        unsafe { libc::munmap(self.ptr as *mut libc::c_void, std::mem::size_of::<M>()) };
        if self.owner {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

impl Mailbox {
    /// Seqlock write of one wall-clock sample (single writer: the emulator).
    #[inline]
    pub fn publish_sample(&self, k: u64, code: u32, status: u32) {
        let s = self.adc_seq.load(Ordering::Relaxed);
        self.adc_seq.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        self.adc_k.store(k, Ordering::Relaxed);
        self.adc_code.store(code, Ordering::Relaxed);
        self.adc_status.store(status, Ordering::Relaxed);
        self.adc_seq.store(s.wrapping_add(2), Ordering::Release);
    }

    /// Seqlock read of the newest sample: (k, code, status), or None before the first one.
    #[inline]
    pub fn read_sample(&self) -> Option<(u64, u32, u32)> {
        loop {
            let s1 = self.adc_seq.load(Ordering::Acquire);
            if s1 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let k = self.adc_k.load(Ordering::Relaxed);
            let code = self.adc_code.load(Ordering::Relaxed);
            let status = self.adc_status.load(Ordering::Relaxed);
            fence(Ordering::Acquire);
            if self.adc_seq.load(Ordering::Relaxed) == s1 {
                return (s1 != 0).then_some((k, code, status));
            }
        }
    }
}

/// How a side of a mailbox waits for the other: spin (a count, or a stretch of wall time), then
/// `sched_yield` a number of times, then 50 µs naps (the other side is busy or gone; the caller's
/// deadline decides).
///
/// Both users share 2 cores with everything else. The DAQ mailbox has one peer that answers
/// within microseconds, so it spins first ([`Backoff::new`]). An FMU host serves every isolated
/// instance of a run, so the master and the host each keep a core: both spin for a bounded time
/// ([`Backoff::spinning`]). Waiting for a child that starts up yields at once
/// ([`Backoff::yielding`]).
pub struct Backoff {
    n: u32,
    /// Spins by count ...
    spins: u32,
    /// ... or by time: spin until `spin_until` (set at the first wait), `spin_ns` after it.
    spin_ns: u64,
    spin_until: u64,
    spinning: bool,
    yields: u32,
}

impl Backoff {
    pub fn new() -> Self {
        Backoff { n: 0, spins: 64, spin_ns: 0, spin_until: 0, spinning: true, yields: 2000 }
    }
    pub fn yielding() -> Self {
        Backoff { n: 0, spins: 0, spin_ns: 0, spin_until: 0, spinning: false, yields: 20_000 }
    }
    /// Spin for `ns` nanoseconds, then yield 20 000 times, then nap.
    pub fn spinning(ns: u64) -> Self {
        Backoff { n: 0, spins: 0, spin_ns: ns, spin_until: 0, spinning: true, yields: 0 }
    }
    #[inline]
    pub fn wait(&mut self) {
        self.n = self.n.saturating_add(1);
        if self.spinning {
            if self.spin_ns == 0 {
                self.spinning = self.n < self.spins;
            } else if self.n % 64 == 1 {
                // The clock every 64 spins (a spin is tens of nanoseconds).
                let now = super::rt::now_ns();
                if self.spin_until == 0 {
                    self.spin_until = now + self.spin_ns;
                } else if now >= self.spin_until {
                    self.spinning = false;
                    self.yields = self.n.saturating_add(20_000);
                }
            }
            std::hint::spin_loop();
        } else if self.n < self.yields {
            std::thread::yield_now();
        } else {
            std::thread::sleep(std::time::Duration::from_micros(50));
        }
    }
}

impl Default for Backoff {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn create_open_share_and_remove() {
        let p = Shm::unique_path();
        let a = Shm::<Mailbox>::create(&p).unwrap();
        let b = Shm::<Mailbox>::open(&p).unwrap();
        assert!(b.mb().read_sample().is_none());
        a.mb().publish_sample(7, 1234, ST_OK);
        assert_eq!(b.mb().read_sample(), Some((7, 1234, ST_OK)));
        drop(b);
        drop(a);
        assert!(!p.exists(), "creator must remove the mailbox file");
    }

    #[test]
    fn open_rejects_foreign_files() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x");
        std::fs::write(&p, vec![0u8; SIZE]).unwrap();
        let e = Shm::<Mailbox>::open(&p).err().unwrap().to_string();
        assert!(e.contains("not a harness DAQ mailbox"), "{e}");
        let e = Shm::<Mailbox>::open(&dir.path().join("missing")).err().unwrap().to_string();
        assert!(e.contains("is the emulator running"), "{e}");
    }
}
