//! Safety: output limits, the stuck-sensor monitor, the SIGINT/SIGTERM/SIGHUP flag and the safe-state
//! ramp parameters. The same monitor runs for every endpoint.
use std::sync::atomic::{AtomicI32, Ordering};

use serde::{Deserialize, Serialize};

/// Longest hold, and longest ramp to 0 V, of the safe state (s).
pub const MAX_SAFE_STATE_S: f64 = 600.0;

/// Limits and fault thresholds of the closed loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Output range (controller volts; the DAC's 0-10 V before the 15x amplifier).
    pub u_min: f64,
    pub u_max: f64,
    /// Slew limit of the output, V/s. Default 10000 V/s = 1 V per sample at 10 kHz: above the
    /// 2.8 V/ms a full-stroke 100 Hz sine needs at the DAC (docs/design.md, "The credible stage of `harness paper`"), so it only stops
    /// wild jumps.
    pub slew_v_per_s: f64,
    /// Safe state: hold the last output this long, then ramp to 0 V at `ramp_v_per_s`.
    pub hold_s: f64,
    pub ramp_v_per_s: f64,
    /// Consecutive missed deadlines (wall clock) that end the run.
    pub max_consecutive_misses: u64,
    /// Consecutive dropped samples the endpoint bridges by holding the last reading.
    pub max_consecutive_drops: u64,
    /// A reading bit-identical for this many samples while the output spans at least
    /// `stuck_min_du_v` is a stuck sensor (0 disables the check). A moving stage changes its
    /// reading by many LSBs per 0.05 V (3 µm/V static gain, docs/design.md, "The nominal stage").
    pub stuck_window: u64,
    pub stuck_min_du_v: f64,
    /// A controller step longer than this fraction of the period counts as an overrun.
    pub overrun_fraction: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            u_min: 0.0,
            u_max: 10.0,
            slew_v_per_s: 10_000.0,
            hold_s: 0.005,
            ramp_v_per_s: 20.0,
            max_consecutive_misses: 100,
            max_consecutive_drops: 3,
            stuck_window: 1000,
            stuck_min_du_v: 0.05,
            overrun_fraction: 0.5,
        }
    }
}

impl SafetyConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.u_min.is_finite() && self.u_max.is_finite() && self.u_min < self.u_max) {
            return Err(format!("safety: u_min {} must be below u_max {}", self.u_min, self.u_max));
        }
        if !(self.u_min <= 0.0 && 0.0 <= self.u_max) {
            return Err(format!(
                "safety: the safe state ramps to 0 V, which must lie in [u_min, u_max] = [{}, {}]",
                self.u_min, self.u_max
            ));
        }
        for (name, v) in [("slew_v_per_s", self.slew_v_per_s), ("ramp_v_per_s", self.ramp_v_per_s)] {
            if v.is_nan() || v <= 0.0 {
                return Err(format!("safety.{name} must be > 0, got {v}"));
            }
        }
        if !(self.hold_s >= 0.0 && self.hold_s <= MAX_SAFE_STATE_S) {
            return Err(format!("safety.hold_s must be in [0, {MAX_SAFE_STATE_S}] s, got {}", self.hold_s));
        }
        // The safe-state ramp from either end of the range to 0 V is logged sample by sample.
        let ramp_s = self.u_min.abs().max(self.u_max.abs()) / self.ramp_v_per_s;
        if ramp_s > MAX_SAFE_STATE_S {
            return Err(format!(
                "safety.ramp_v_per_s = {} V/s would take {ramp_s:.0} s to ramp from the output range's end to 0 V, \
                 more than {MAX_SAFE_STATE_S} s",
                self.ramp_v_per_s
            ));
        }
        if !(self.overrun_fraction > 0.0 && self.overrun_fraction.is_finite()) {
            return Err(format!("safety.overrun_fraction must be > 0, got {}", self.overrun_fraction));
        }
        if self.max_consecutive_misses == 0 {
            return Err("safety.max_consecutive_misses must be >= 1".into());
        }
        Ok(())
    }

    /// Clamp to the range, then to the slew limit around the previous output.
    #[inline]
    pub fn limit(&self, u: f64, prev: f64, ts: f64) -> f64 {
        let du = self.slew_v_per_s * ts;
        let u = if u.is_nan() { prev } else { u };
        u.clamp(self.u_min, self.u_max).clamp(prev - du, prev + du)
    }
}

/// Detects a reading that does not change while the output does.
#[derive(Debug, Clone)]
pub struct StuckMonitor {
    window: u64,
    min_du: f64,
    last_bits: u64,
    since: u64,
    u_lo: f64,
    u_hi: f64,
}

impl StuckMonitor {
    pub fn new(cfg: &SafetyConfig) -> Self {
        StuckMonitor {
            window: cfg.stuck_window,
            min_du: cfg.stuck_min_du_v,
            last_bits: u64::MAX,
            since: 0,
            u_lo: 0.0,
            u_hi: 0.0,
        }
    }

    /// Feed sample k's reading and the output applied before it; returns the fault data
    /// (run length, output span) when the reading is stuck.
    #[inline]
    pub fn check(&mut self, k: u64, x: f64, u_prev: f64) -> Option<(u64, f64)> {
        if self.window == 0 {
            return None;
        }
        let bits = x.to_bits();
        if bits != self.last_bits {
            self.last_bits = bits;
            self.since = k;
            self.u_lo = u_prev;
            self.u_hi = u_prev;
            return None;
        }
        self.u_lo = self.u_lo.min(u_prev);
        self.u_hi = self.u_hi.max(u_prev);
        let n = k - self.since + 1;
        let span = self.u_hi - self.u_lo;
        (n >= self.window && span >= self.min_du).then_some((n, span))
    }
}

static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    // Async-signal-safe: one atomic store.
    SIGNAL.store(sig, Ordering::SeqCst);
}

/// SIGINT/SIGTERM/SIGHUP handlers that set a flag the loop polls; the previous handlers come back on drop.
pub struct SignalGuard {
    old: Vec<(libc::c_int, libc::sigaction)>,
}

impl SignalGuard {
    pub fn install() -> SignalGuard {
        SIGNAL.store(0, Ordering::SeqCst);
        let mut old = Vec::new();
        // SIGHUP too: a closed terminal or ssh session is a request to stop, like SIGTERM.
        for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            // SAFETY: sigaction with zeroed, then filled, structs we own; the handler only does an
            // atomic store.
            unsafe {
                let mut sa: libc::sigaction = std::mem::zeroed();
                sa.sa_sigaction = on_signal as *const () as usize;
                libc::sigemptyset(&mut sa.sa_mask);
                let mut prev: libc::sigaction = std::mem::zeroed();
                if libc::sigaction(sig, &sa, &mut prev) == 0 {
                    old.push((sig, prev));
                }
            }
        }
        SignalGuard { old }
    }

    /// The signal received since install, if any.
    #[inline]
    pub fn pending() -> Option<i32> {
        match SIGNAL.load(Ordering::Relaxed) {
            0 => None,
            s => Some(s),
        }
    }
}

/// Ignore SIGINT and SIGHUP for the rest of the process: for the children a master starts
/// (`fmu-host`, the DAQ emulator), which share the terminal's process group and session. Ctrl-C
/// or a closed terminal then reaches the master, which stops at the next step boundary and ends
/// them, instead of killing them under it mid-step.
pub fn ignore_interrupts() {
    // SAFETY: SIG_IGN is a valid disposition for SIGINT and SIGHUP; no handler code runs.
    unsafe {
        libc::signal(libc::SIGINT, libc::SIG_IGN);
        libc::signal(libc::SIGHUP, libc::SIG_IGN);
    }
}

impl Drop for SignalGuard {
    fn drop(&mut self) {
        for (sig, prev) in self.old.drain(..) {
            // SAFETY: restoring the action read at install.
            unsafe { libc::sigaction(sig, &prev, std::ptr::null_mut()) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limit_clamps_and_slews() {
        let c = SafetyConfig { slew_v_per_s: 1000.0, ..Default::default() };
        assert_eq!(c.limit(20.0, 9.95, 1e-4), 10.0);
        assert_eq!(c.limit(5.0, 0.0, 1e-4), 0.1);
        assert_eq!(c.limit(-5.0, 0.05, 1e-4), 0.0);
        assert_eq!(c.limit(f64::NAN, 3.0, 1e-4), 3.0);
    }

    #[test]
    fn stuck_needs_window_and_output_motion() {
        let c = SafetyConfig { stuck_window: 10, stuck_min_du_v: 0.05, ..Default::default() };
        let mut m = StuckMonitor::new(&c);
        // Constant reading with a constant output is a stage at rest, not a fault.
        for k in 0..50 {
            assert!(m.check(k, 1.0, 2.0).is_none());
        }
        let mut m = StuckMonitor::new(&c);
        let mut hit = None;
        for k in 0..50 {
            if let Some(r) = m.check(k, 1.0, 2.0 + 0.01 * k as f64) {
                hit = Some((k, r));
                break;
            }
        }
        let (k, (n, du)) = hit.expect("stuck reading not detected");
        assert_eq!(k, 9);
        assert_eq!(n, 10);
        assert!(du >= 0.05 - 1e-12);
    }

    #[test]
    fn bad_safety_config_is_named() {
        let c = SafetyConfig { u_min: 1.0, ..Default::default() };
        assert!(c.validate().unwrap_err().contains("0 V"));
        let c = SafetyConfig { ramp_v_per_s: 0.0, ..Default::default() };
        assert!(c.validate().unwrap_err().contains("ramp_v_per_s"));
    }
}
