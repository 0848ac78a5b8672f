//! abi_failing.rs through FMI 3.0: a discarded step leaves the FMU where it was (lastSuccessfulTime says
//! so), from which the master may read, restore a state, terminate or reset; a model's Error and Fatal put
//! the FMU in those states; a Warning is a completed step.
mod common;
#[path = "common/fmu3.rs"]
mod fmu3;
#[path = "common/models.rs"]
mod models;

use fmu3::*;
use models::FAILING_GUID;

fmi_export::export_fmu!(models::Failing);

const H_MAX: u32 = 0;
const FAIL_WITH: u32 = 1;
const Y: u32 = 3;

fn initialized() -> Fmu3 {
    Fmu3::initialized(FAILING_GUID, Kind::CoSimulation, 0.0)
}

#[test]
fn discard_keeps_the_last_successful_time() {
    let f = initialized();
    assert_eq!(f.step(0.0, 0.1), OK);
    let (_, mut state) = f.get_state();
    let (s, out) = f.step_out(0.1, 0.5);
    assert_eq!((s, out.last_successful_time, out.early_return), (Discard, 0.1, 0));
    f.log.expect(Discard, &["fmi3DoStep", "longer than h_max"]);
    assert_eq!(f.float64(Y), 0.1);
    assert_eq!(f.step(0.1, 0.05), Error);
    f.log.expect(Error, &["fmi3DoStep", "state StepDiscarded"]);
    assert_eq!(f.set_state(state), OK);
    assert_eq!(f.step(0.1, 0.05), OK);
    assert!((f.float64(Y) - 0.15).abs() < 1e-15);
    f.free_state(&mut state);

    let f = initialized();
    assert_eq!(f.step(0.0, 0.5), Discard);
    assert_eq!(f.set_float64(&[H_MAX], &[1.0]), Error);
    f.log.expect(Error, &["fmi3SetFloat64", "state StepDiscarded"]);
    let f = initialized();
    assert_eq!(f.step(0.0, 0.5), Discard);
    assert_eq!(f.terminate(), OK);
    let f = initialized();
    assert_eq!(f.step(0.0, 0.5), Discard);
    assert_eq!(f.reset(), OK);
}

#[test]
fn model_error_and_fatal() {
    let f = initialized();
    assert_eq!(f.set_int32(&[FAIL_WITH], &[3]), OK);
    assert_eq!(f.step(0.0, 0.1), Error);
    f.log.expect(Error, &["fmi3DoStep", "asked to fail with Error"]);
    assert_eq!(f.step(0.0, 0.1), Error);
    f.log.expect(Error, &["fmi3DoStep", "state Error"]);
    assert_eq!(f.get_int32(&[FAIL_WITH]), (OK, vec![3]));
    assert_eq!(f.reset(), OK);

    let f = initialized();
    assert_eq!(f.set_int32(&[FAIL_WITH], &[4]), OK);
    assert_eq!(f.step(0.0, 0.1), Fatal);
    f.log.expect(Fatal, &["fmi3DoStep", "asked to fail with Fatal"]);
    assert_eq!(f.reset(), Error);
    f.log.expect(Error, &["fmi3Reset", "state Fatal"]);
}

#[test]
fn warning_is_a_completed_step() {
    let f = initialized();
    assert_eq!(f.set_int32(&[FAIL_WITH], &[1]), OK);
    let (s, out) = f.step_out(0.0, 0.1);
    assert_eq!((s, out.last_successful_time), (Warning, 0.1));
    let e = f.log.expect(Warning, &["fmi3DoStep", "asked to fail with Warning"]);
    assert_eq!(e.category, "logStatusWarning");
    assert_eq!(f.set_int32(&[FAIL_WITH], &[0]), OK);
    assert_eq!(f.step(0.1, 0.1), OK, "{:?}", f.log.entries());
    assert!((f.float64(Y) - 0.2).abs() < 1e-15);
}

#[test]
fn a_state_json_cannot_carry_is_refused_at_serialization() {
    let f = initialized();
    let (_, mut state) = f.get_state();
    assert_eq!(f.serialize(state).0, Error);
    f.log.expect(Error, &["fmi3SerializedFMUStateSize", "NaN or infinite"]);
    f.free_state(&mut state);
}
