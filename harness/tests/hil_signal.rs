//! SIGTERM during a run ends it at the next step with every complete row (its own test binary:
//! signal handlers are process-wide).
mod hil_support;

use harness::cosim::End;
use harness::hil::safety::SignalGuard;
use harness::hil::SafetyConfig;
use hil_support::*;

#[test]
fn sigterm_stops_at_the_next_step() {
    let ts = 1e-4;
    let c = Failing::wrap(fosmc(ts), 3000, Some(libc::SIGTERM));
    let mut spec = loop_spec(ts, 10_000, SafetyConfig::default());
    spec.interruptible = true;
    let guard = SignalGuard::install();
    let rep = run_loop(c, nominal_plant(), sine(), &spec);
    drop(guard);
    // Raised inside step 3000: seen at the top of step 3001, after row t_3001 was formed.
    assert_eq!(rep.end, End::Interrupted { signal: libc::SIGTERM, time: 3001.0 * ts });
    assert_eq!(rep.end.describe(), "interrupted at t = 0.3001 s (SIGTERM)");
    assert_eq!(rep.end.exit_code(), 143);
    assert_eq!(col(&rep, "time").len(), 3002);
    // The previous (default) handler is back: check it without dying, through sigaction.
    // SAFETY: sigaction only reads the current action into `sa`.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        libc::sigaction(libc::SIGTERM, std::ptr::null(), &mut sa);
        assert_eq!(sa.sa_sigaction, libc::SIG_DFL);
    }
}
