//! SIGTERM during a run ends it in the safe state (its own test binary: signal handlers are
//! process-wide).
mod hil_support;

use harness::closed_loop::{run_closed_loop, ControllerOutput, ControllerStep};
use harness::endpoint::SimEndpoint;
use hil_support::*;

/// Raises SIGTERM at its sample `at`, as `kill` from another shell would.
struct Raiser<C> {
    inner: C,
    k: u64,
    at: u64,
}

impl<C: ControllerStep> ControllerStep for Raiser<C> {
    fn step(&mut self, t: f64, ts: f64, r: f64, dr: f64, x: f64) -> Result<ControllerOutput, String> {
        if self.k == self.at {
            // SAFETY: raise has no preconditions; the loop installed a flag-setting handler.
            unsafe { libc::raise(libc::SIGTERM) };
        }
        self.k += 1;
        self.inner.step(t, ts, r, dr, x)
    }
}

#[test]
fn sigterm_ends_in_safe_state() {
    let ts = 1e-4;
    let mut ep = SimEndpoint::new(nominal_plant(), "pure");
    let mut c = Raiser { inner: fosmc(ts), k: 0, at: 3000 };
    let mut lc = loop_cfg(ts, 10_000);
    lc.handle_signals = true;
    let rep = run_closed_loop(&mut ep, &mut c, &sine, &lc).unwrap();
    let f = rep.fault.clone().unwrap();
    assert_eq!(f.name(), "signal");
    assert_eq!(f.sample(), 3001, "seen at the top of the next sample");
    assert!(f.to_string().contains("SIGTERM"));
    assert_eq!(rep.trace.len(), 3001);
    assert_eq!(rep.safe_state.final_u, 0.0);
    // The previous (default) handler is back: check it without dying, through sigaction.
    // SAFETY: a zeroed sigaction is a valid C struct; sigaction with a NULL new action only writes the
    // current one into `sa`.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        libc::sigaction(libc::SIGTERM, std::ptr::null(), &mut sa);
        assert_eq!(sa.sa_sigaction, libc::SIG_DFL);
    }
}
