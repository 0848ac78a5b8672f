//! StageController's adaptive FOSMC (algorithm 4) through the packaged FMU in fmpy
//! (tests/python/afosmc_state.py): closed loop with PiezoStage and a 500 µm/s step on the plant's `phi`,
//! the FMU state (fmi2GetFMUstate, fmi2SerializeFMUstate, fmi2DeSerializeFMUstate into fresh instances,
//! fmi2SetFMUstate) taken mid-adaptation, and fmi2Reset.
mod common;

use common::{num, run_python, short};

/// A restored state continues bit for bit (every controller output, phi_hat included, and the plant's x),
/// and a reset instance repeats the whole run bit for bit.
#[test]
fn afosmc_state_round_trip_in_fmpy_is_bit_identical() {
    let v = run_python("afosmc_state.py", &[]);
    assert_eq!(v["finite"], true, "{}", short(&v));
    let (mid, end) = (num(&v, &["phi_hat_mid"]), num(&v, &["phi_hat_end"]));
    // the state was taken while the estimate was moving (defaults: phi_min 0, phi_max 6000 µm/s)
    assert!(mid > 0.0 && mid < 6000.0 && end != mid, "not mid-adaptation: {}", short(&v));
    assert_eq!(num(&v, &["phi_hat_restored"]), mid, "{}", short(&v));
    assert!(v["restored_first_difference"].is_null(), "restored state diverges: {}", short(&v));
    assert_eq!(num(&v, &["phi_hat_after_reset"]), 0.0, "fmi2Reset must restore phi_hat0: {}", short(&v));
    assert!(v["rerun_first_difference"].is_null(), "the reset instance does not repeat the run: {}", short(&v));
}
