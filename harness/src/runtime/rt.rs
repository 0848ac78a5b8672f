//! Real-time helpers: the monotonic clock, absolute sleeps on a fixed grid, SCHED_FIFO, mlockall
//! and CPU affinity (docs/design.md, "DAQ and real time"). Each is applied when permitted; otherwise a warning is
//! recorded and the loop runs as a plain loop.
use serde::{Deserialize, Serialize};

/// Real-time options of a wall-clock run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtConfig {
    pub sched_fifo: bool,
    /// SCHED_FIFO priority (1-99; about 80 is usual for a control loop).
    pub priority: i32,
    pub mlockall: bool,
    /// Pin the loop's thread to this CPU.
    pub cpu: Option<usize>,
}

impl Default for RtConfig {
    fn default() -> Self {
        RtConfig { sched_fifo: true, priority: 80, mlockall: true, cpu: None }
    }
}

impl RtConfig {
    pub fn disabled() -> Self {
        RtConfig { sched_fifo: false, priority: 0, mlockall: false, cpu: None }
    }
}

/// CLOCK_MONOTONIC in ns.
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleep until an absolute CLOCK_MONOTONIC time (clock_nanosleep with TIMER_ABSTIME, so the grid
/// does not drift with the work done in each period); returns at once if it is past.
#[inline]
pub fn sleep_until_ns(t: u64) {
    let ts =
        libc::timespec { tv_sec: (t / 1_000_000_000) as libc::time_t, tv_nsec: (t % 1_000_000_000) as libc::c_long };
    loop {
        // SAFETY: plain syscall with a valid timespec; the remainder pointer may be null.
        let r = unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if r != libc::EINTR {
            break;
        }
    }
}

/// What [`RtGuard::apply`] managed to set; restores the previous state when dropped.
pub struct RtGuard {
    pub applied: Vec<String>,
    pub warnings: Vec<String>,
    prev_policy: Option<(i32, libc::sched_param)>,
    prev_affinity: Option<libc::cpu_set_t>,
    locked: bool,
}

impl RtGuard {
    /// Apply the options to the calling thread (Linux: pid 0 = the calling thread).
    pub fn apply(cfg: &RtConfig) -> RtGuard {
        let mut g = RtGuard {
            applied: Vec::new(),
            warnings: Vec::new(),
            prev_policy: None,
            prev_affinity: None,
            locked: false,
        };
        if cfg.mlockall {
            // SAFETY: mlockall has no memory-safety preconditions.
            if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
                g.locked = true;
                g.applied.push("mlockall".into());
            } else {
                g.warnings.push(format!("mlockall not permitted ({}); memory may page", errno_text()));
            }
        }
        if let Some(cpu) = cfg.cpu {
            // SAFETY: cpu_set_t is plain data; the calls get valid pointers and sizes.
            unsafe {
                let mut old: libc::cpu_set_t = std::mem::zeroed();
                let have_old = libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut old) == 0;
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
                    if have_old {
                        g.prev_affinity = Some(old);
                    }
                    g.applied.push(format!("affinity cpu {cpu}"));
                } else {
                    g.warnings.push(format!("CPU affinity to cpu {cpu} not permitted ({})", errno_text()));
                }
            }
        }
        if cfg.sched_fifo {
            // SAFETY: sched_* calls with valid pointers to sched_param values we own.
            unsafe {
                let old_policy = libc::sched_getscheduler(0);
                let mut old_param: libc::sched_param = std::mem::zeroed();
                libc::sched_getparam(0, &mut old_param);
                let prio = cfg.priority.clamp(
                    libc::sched_get_priority_min(libc::SCHED_FIFO),
                    libc::sched_get_priority_max(libc::SCHED_FIFO),
                );
                let param = libc::sched_param { sched_priority: prio };
                if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 {
                    g.prev_policy = Some((old_policy, old_param));
                    g.applied.push(format!("SCHED_FIFO {prio}"));
                } else {
                    g.warnings.push(format!("SCHED_FIFO not permitted ({}); running as a plain loop", errno_text()));
                }
            }
        }
        g
    }

    pub fn fifo(&self) -> bool {
        self.prev_policy.is_some()
    }
}

impl Drop for RtGuard {
    fn drop(&mut self) {
        // SAFETY: restoring values read earlier with the matching getters.
        unsafe {
            if let Some((policy, param)) = self.prev_policy.take() {
                libc::sched_setscheduler(0, policy, &param);
            }
            if let Some(set) = self.prev_affinity.take() {
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
            }
            if self.locked {
                libc::munlockall();
            }
        }
    }
}

fn errno_text() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Percentiles of a set of durations (ns), reported in µs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Percentiles {
    pub count: u64,
    pub median_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

impl Percentiles {
    /// Nearest-rank percentiles (sorts a copy; call after the loop).
    pub fn of(samples_ns: &[u64]) -> Percentiles {
        if samples_ns.is_empty() {
            return Percentiles::default();
        }
        let mut v = samples_ns.to_vec();
        v.sort_unstable();
        let q = |p: f64| {
            let i = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
            v[i] as f64 / 1e3
        };
        Percentiles {
            count: v.len() as u64,
            median_us: q(0.5),
            p99_us: q(0.99),
            p999_us: q(0.999),
            max_us: *v.last().unwrap() as f64 / 1e3,
        }
    }
}

/// Durations in a fixed-size log-linear histogram (64 sub-buckets per power of two: better than
/// 1.6 % resolution), so a run of any length keeps its latency statistics in 30 KiB. Percentiles
/// are the upper edge of the bucket they fall in; the maximum is exact.
#[derive(Clone)]
pub struct LatencyHist {
    counts: Box<[u64; Self::BUCKETS]>,
    n: u64,
    max: u64,
}

impl LatencyHist {
    const SUB: u32 = 6;
    // Exponents SUB..=63 after the exact first 2^SUB values.
    const BUCKETS: usize = (64 - Self::SUB as usize + 1) << Self::SUB;

    pub fn new() -> Self {
        LatencyHist { counts: Box::new([0; Self::BUCKETS]), n: 0, max: 0 }
    }

    #[inline]
    fn bucket(v: u64) -> usize {
        if v < (1 << Self::SUB) {
            return v as usize;
        }
        let e = 63 - v.leading_zeros(); // v in [2^e, 2^(e+1))
        let sub = (v >> (e - Self::SUB)) & ((1 << Self::SUB) - 1);
        (((e - Self::SUB + 1) << Self::SUB) as u64 + sub) as usize
    }

    /// The largest value of bucket `b`.
    fn upper(b: usize) -> u64 {
        let sub_n = 1usize << Self::SUB;
        if b < sub_n {
            return b as u64;
        }
        let e = (b >> Self::SUB) as u32 + Self::SUB - 1;
        let sub = (b & (sub_n - 1)) as u64;
        let lo = (1u64 << e) + (sub << (e - Self::SUB));
        lo + (1u64 << (e - Self::SUB)) - 1
    }

    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.counts[Self::bucket(ns)] += 1;
        self.n += 1;
        self.max = self.max.max(ns);
    }

    pub fn count(&self) -> u64 {
        self.n
    }

    /// Nearest-rank percentiles, as [`Percentiles::of`], to the bucket resolution.
    pub fn percentiles(&self) -> Percentiles {
        if self.n == 0 {
            return Percentiles::default();
        }
        let q = |p: f64| {
            let rank = ((p * self.n as f64).ceil() as u64).clamp(1, self.n);
            let mut seen = 0u64;
            for (b, &c) in self.counts.iter().enumerate() {
                seen += c;
                if seen >= rank {
                    return Self::upper(b).min(self.max) as f64 / 1e3;
                }
            }
            self.max as f64 / 1e3
        };
        Percentiles {
            count: self.n,
            median_us: q(0.5),
            p99_us: q(0.99),
            p999_us: q(0.999),
            max_us: self.max as f64 / 1e3,
        }
    }
}

impl Default for LatencyHist {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for LatencyHist {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LatencyHist").field("n", &self.n).field("max", &self.max).finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_nearest_rank() {
        let v: Vec<u64> = (1..=1000).map(|i| i * 1000).collect();
        let p = Percentiles::of(&v);
        assert_eq!(p.count, 1000);
        assert_eq!(p.median_us, 500.0);
        assert_eq!(p.p99_us, 990.0);
        assert_eq!(p.p999_us, 999.0);
        assert_eq!(p.max_us, 1000.0);
        assert_eq!(Percentiles::of(&[]).count, 0);
    }

    #[test]
    fn histogram_percentiles_match_the_sorted_ones_to_the_bucket_width() {
        // Exact below 64 ns; above, within one bucket (1/64 of the power of two).
        let v: Vec<u64> = (1..=100_000u64).map(|i| (i * 7919) % 250_000 + 1).collect();
        let mut h = LatencyHist::new();
        for &x in &v {
            h.record(x);
        }
        let (a, b) = (Percentiles::of(&v), h.percentiles());
        assert_eq!(a.count, b.count);
        assert_eq!(a.max_us, b.max_us);
        for (x, y) in [(a.median_us, b.median_us), (a.p99_us, b.p99_us), (a.p999_us, b.p999_us)] {
            assert!(y >= x && y <= x * (1.0 + 1.0 / 64.0) + 1e-3, "{x} vs {y}");
        }
        let mut s = LatencyHist::new();
        for x in 0..64u64 {
            s.record(x);
        }
        assert_eq!(s.percentiles().median_us, Percentiles::of(&(0..64).collect::<Vec<_>>()).median_us);
        for b in 0..LatencyHist::BUCKETS - 1 {
            assert_eq!(LatencyHist::bucket(LatencyHist::upper(b)), b, "bucket {b}");
            assert_eq!(LatencyHist::bucket(LatencyHist::upper(b) + 1), b + 1, "bucket {b}");
        }
    }

    #[test]
    fn sleep_until_past_returns() {
        let t = now_ns();
        sleep_until_ns(t.saturating_sub(1_000_000));
        assert!(now_ns() >= t);
    }
}
