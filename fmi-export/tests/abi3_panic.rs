//! abi_panic.rs through FMI 3.0: a panic in the model becomes fmi3Fatal with a logged message, after which
//! only fmi3FreeInstance is accepted; the test process survives.
mod common;
#[path = "common/fmu3.rs"]
mod fmu3;
#[path = "common/models.rs"]
mod models;

use fmu3::*;
use models::PANICKY_GUID;

fmi_export::export_fmu!(models::Panicky);

const P: u32 = 0;
const Y: u32 = 1;
const BOOM: u32 = 2;

fn everything_but_free_is_refused(f: &Fmu3) {
    let calls = [
        ("fmi3GetFloat64", f.get_float64(&[Y]).0),
        ("fmi3SetFloat64", f.set_float64(&[P], &[2.0])),
        ("fmi3GetBoolean", f.get_boolean(&[BOOM]).0),
        ("fmi3DoStep", f.step(0.1, 0.1)),
        ("fmi3Terminate", f.terminate()),
        ("fmi3Reset", f.reset()),
        ("fmi3SetDebugLogging", f.debug_logging(true, &[])),
        ("fmi3GetFMUState", f.get_state().0),
        ("fmi3EnterInitializationMode", f.enter(0.0, None)),
    ];
    for (name, status) in calls {
        assert_eq!(status, Error, "{name} after fmi3Fatal");
        f.log.expect(Error, &[name, "state Fatal"]);
    }
}

#[test]
fn panic_in_do_step_is_fatal_not_an_abort() {
    let f = Fmu3::initialized(PANICKY_GUID, Kind::CoSimulation, 0.0);
    assert_eq!(f.step(0.0, 0.1), OK);
    assert_eq!(f.set_boolean(&[BOOM], &[1]), OK);
    assert_eq!(f.step(0.1, 0.1), Fatal);
    let e = f.log.expect(Fatal, &["fmi3DoStep", "panic", "do_step was told to panic at t = 0.1"]);
    assert_eq!(e.category, "logStatusFatal");
    everything_but_free_is_refused(&f);
}

#[test]
fn panic_in_a_setter_is_fatal() {
    let f = Fmu3::new(PANICKY_GUID);
    assert_eq!(f.set_float64(&[P], &[13.0]), Fatal);
    f.log.expect(Fatal, &["fmi3SetFloat64", "set_real was told to panic"]);
    everything_but_free_is_refused(&f);
}

#[test]
fn panic_at_instantiation_gives_null() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("panic"), "").unwrap();
    // FMI 3.0's resourcePath is a native path with a trailing separator, not a URI.
    let o = Options3 { resources: Some(format!("{}/", dir.path().display())), ..Options3::new(PANICKY_GUID) };
    let log = try_instantiate3(&o).err().expect("a panic in instantiate must give NULL");
    log.expect(Fatal, &["fmi3InstantiateCoSimulation", "panic", "instantiate was told to panic"]);
    std::fs::remove_file(dir.path().join("panic")).unwrap();
    assert!(try_instantiate3(&o).is_ok());
}

#[test]
fn scheduled_execution_is_refused_for_a_model_without_a_clock() {
    let o = Options3 { kind: Kind::ScheduledExecution, ..Options3::new(PANICKY_GUID) };
    let log = try_instantiate3(&o).err().expect("no clock, no Scheduled Execution");
    log.expect(Error, &["fmi3InstantiateScheduledExecution", "no Scheduled Execution interface"]);
}
