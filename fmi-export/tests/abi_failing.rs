//! A model that reports its own failures (ModelError): fmi2Discard leaves the FMU in StepFailed, from which
//! the master may read, restore a state, terminate or reset; fmi2Error and fmi2Fatal from the model put the
//! FMU in the Error and Fatal states; fmi2Warning is a completed step.
mod common;
#[path = "common/fmu.rs"]
mod fmu;
#[path = "common/models.rs"]
mod models;

use fmi_export::types::*;
use fmu::*;
use models::FAILING_GUID;

fmi_export::export_fmu!(models::Failing);

const H_MAX: u32 = 0;
const FAIL_WITH: u32 = 1;
const Y: u32 = 3;

#[test]
fn discard_leaves_the_fmu_in_step_failed() {
    let f = Fmu::initialized(FAILING_GUID, 0.0);
    assert_eq!(f.step(0.0, 0.1), OK);
    let (_, mut state) = f.get_state();
    assert_eq!(f.step(0.1, 0.5), Discard);
    let e = f.log.expect(Discard, &["fmi2DoStep", "longer than h_max"]);
    assert_eq!(e.format, "%s");
    // StepFailed: outputs of the last good step, time not advanced.
    assert_eq!(f.real(Y), 0.1);
    assert_eq!(f.last_successful_time(), (OK, 0.1));
    let mut b = -1;
    // SAFETY: `f.c` is the live component `f` owns; `b` is a writable fmi2Boolean.
    assert_eq!(unsafe { fmi2GetBooleanStatus(f.c, fmi2StatusKind::Terminated, &mut b) }, OK);
    assert_eq!(b, FMI2_FALSE);
    // No more steps and no inputs in StepFailed ...
    assert_eq!(f.step(0.1, 0.05), Error);
    f.log.expect(Error, &["fmi2DoStep", "state StepFailed"]);
    // ... but a saved state brings the master back, where a shorter step works.
    assert_eq!(f.set_state(state), OK);
    assert_eq!(f.step(0.1, 0.05), OK);
    assert!((f.real(Y) - 0.15).abs() < 1e-15);
    f.free_state(&mut state);

    let f = Fmu::initialized(FAILING_GUID, 0.0);
    assert_eq!(f.step(0.0, 0.5), Discard);
    assert_eq!(f.set_real(&[H_MAX], &[1.0]), Error);
    f.log.expect(Error, &["fmi2SetReal", "state StepFailed"]);
    let f = Fmu::initialized(FAILING_GUID, 0.0);
    assert_eq!(f.step(0.0, 0.5), Discard);
    assert_eq!(f.terminate(), OK);
    let f = Fmu::initialized(FAILING_GUID, 0.0);
    assert_eq!(f.step(0.0, 0.5), Discard);
    assert_eq!(f.reset(), OK);
}

#[test]
fn model_error_and_fatal() {
    let f = Fmu::initialized(FAILING_GUID, 0.0);
    assert_eq!(f.set_integer(&[FAIL_WITH], &[3]), OK);
    assert_eq!(f.step(0.0, 0.1), Error);
    f.log.expect(Error, &["fmi2DoStep", "asked to fail with Error"]);
    assert_eq!(f.step(0.0, 0.1), Error);
    f.log.expect(Error, &["fmi2DoStep", "state Error"]);
    assert_eq!(f.get_integer(&[FAIL_WITH]), (OK, vec![3]));
    assert_eq!(f.reset(), OK);

    let f = Fmu::initialized(FAILING_GUID, 0.0);
    assert_eq!(f.set_integer(&[FAIL_WITH], &[4]), OK);
    assert_eq!(f.step(0.0, 0.1), Fatal);
    f.log.expect(Fatal, &["fmi2DoStep", "asked to fail with Fatal"]);
    assert_eq!(f.reset(), Error);
    f.log.expect(Error, &["fmi2Reset", "state Fatal"]);
}

#[test]
fn warning_is_a_completed_step() {
    let f = Fmu::initialized(FAILING_GUID, 0.0);
    assert_eq!(f.set_integer(&[FAIL_WITH], &[1]), OK);
    assert_eq!(f.step(0.0, 0.1), Warning);
    let e = f.log.expect(Warning, &["fmi2DoStep", "asked to fail with Warning"]);
    assert_eq!(e.category, "logStatusWarning");
    // The model advanced, so the FMU's time did too: the next step starts at 0.1.
    assert_eq!(f.last_successful_time(), (OK, 0.1));
    assert_eq!(f.set_integer(&[FAIL_WITH], &[0]), OK);
    assert_eq!(f.step(0.1, 0.1), OK, "{:?}", f.log.entries());
    assert!((f.real(Y) - 0.2).abs() < 1e-15);
}

#[test]
fn a_state_json_cannot_carry_is_refused_at_serialization() {
    let f = Fmu::initialized(FAILING_GUID, 0.0);
    let (_, mut state) = f.get_state(); // in memory: fine
    let (s, _) = f.serialize(state);
    assert_eq!(s, Error);
    f.log.expect(Error, &["fmi2SerializedFMUstateSize", "NaN or infinite"]);
    f.free_state(&mut state);
    // Once the model holds finite values only, the round trip works, and the restored state is
    // the saved one: from it the same step gives the same output and time as from the original.
    let f = Fmu::initialized(FAILING_GUID, 0.0);
    assert_eq!(f.step(0.0, 0.1), OK);
    let (_, mut state) = f.get_state();
    let (s, bytes) = f.serialize(state);
    assert_eq!(s, OK);
    let (s, mut back) = f.deserialize(&bytes);
    assert_eq!(s, OK);
    assert_eq!(f.step(0.1, 0.05), OK);
    let (y_on, t_on) = (f.real(Y), f.last_successful_time());
    assert_eq!(f.step(0.15, 0.05), OK);
    assert_ne!(f.real(Y).to_bits(), y_on.to_bits(), "the model moved on");
    assert_eq!(f.set_state(back), OK);
    assert_eq!(f.last_successful_time(), (OK, 0.1), "back at the saved time");
    assert_eq!(f.step(0.1, 0.05), OK);
    assert_eq!((f.real(Y).to_bits(), f.last_successful_time()), (y_on.to_bits(), t_on));
    f.free_state(&mut state);
    f.free_state(&mut back);
}
