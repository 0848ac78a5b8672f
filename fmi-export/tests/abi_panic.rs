//! A model that panics: the export layer catches the panic at the C boundary, returns fmi2Fatal with a
//! logged message, and afterwards accepts fmi2FreeInstance only. The test process survives (no abort).
mod common;
#[path = "common/fmu.rs"]
mod fmu;
#[path = "common/models.rs"]
mod models;

use fmi_export::types::*;
use fmu::*;
use models::PANICKY_GUID;
use std::ptr::{null, null_mut};

fmi_export::export_fmu!(models::Panicky);

const P: u32 = 0;
const Y: u32 = 1;
const BOOM: u32 = 2;

/// Every call an importer might try after fmi2Fatal, each of which must be refused.
fn everything_but_free_is_refused(f: &Fmu) {
    let calls: Vec<(&str, fmi2Status)> = vec![
        ("fmi2GetReal", f.get_real(&[Y]).0),
        ("fmi2SetReal", f.set_real(&[P], &[2.0])),
        ("fmi2GetBoolean", f.get_boolean(&[BOOM]).0),
        ("fmi2DoStep", f.step(0.1, 0.1)),
        ("fmi2Terminate", f.terminate()),
        ("fmi2Reset", f.reset()),
        ("fmi2SetDebugLogging", f.debug_logging(true, &[])),
        ("fmi2GetFMUstate", f.get_state().0),
        ("fmi2SetupExperiment", f.setup(0.0, None)),
        ("fmi2GetRealStatus", f.last_successful_time().0),
        // SAFETY: `f.c` is the live component `f` owns; nvr = 0 with NULL arrays is a legal empty call.
        ("fmi2GetString", unsafe { fmi2GetString(f.c, null(), 0, null_mut()) }),
    ];
    for (name, status) in calls {
        assert_eq!(status, Error, "{name} after fmi2Fatal");
        f.log.expect(Error, &[name, "state Fatal"]);
    }
}

#[test]
fn panic_in_do_step_is_fatal_not_an_abort() {
    let f = Fmu::initialized(PANICKY_GUID, 0.0);
    assert_eq!(f.step(0.0, 0.1), OK);
    assert_eq!(f.set_boolean(&[BOOM], &[1]), OK);
    assert_eq!(f.step(0.1, 0.1), Fatal);
    let e = f.log.expect(Fatal, &["fmi2DoStep", "panic", "do_step was told to panic at t = 0.1"]);
    assert_eq!((e.category.as_str(), e.format.as_str()), ("logStatusFatal", "%s"));
    everything_but_free_is_refused(&f);
    // Drop calls fmi2FreeInstance, which is allowed in Fatal.
}

#[test]
fn panic_in_a_setter_is_fatal() {
    let f = Fmu::new(PANICKY_GUID);
    assert_eq!(f.set_real(&[P], &[13.0]), Fatal);
    f.log.expect(Fatal, &["fmi2SetReal", "set_real was told to panic"]);
    everything_but_free_is_refused(&f);
}

#[test]
fn other_instances_survive_a_panic() {
    let a = Fmu::initialized(PANICKY_GUID, 0.0);
    let b = Fmu::initialized(PANICKY_GUID, 0.0);
    assert_eq!(a.set_boolean(&[BOOM], &[1]), OK);
    assert_eq!(a.step(0.0, 0.1), Fatal);
    assert_eq!(b.step(0.0, 0.1), OK);
    assert!((b.real(Y) - 0.1).abs() < 1e-15);
    assert!(b.log.entries().is_empty());
}

#[test]
fn panic_at_instantiation_gives_null() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("panic"), "").unwrap();
    let mut o = Options::new(PANICKY_GUID);
    o.resources = Some(format!("file://{}", dir.path().display()));
    let log = try_instantiate(&o).err().expect("a panic in instantiate must give NULL");
    let e = log.expect(Fatal, &["fmi2Instantiate", "panic", "instantiate was told to panic"]);
    assert_eq!(e.format, "%s");
    // The same FMU still instantiates without the marker.
    std::fs::remove_file(dir.path().join("panic")).unwrap();
    assert!(try_instantiate(&o).is_ok());
}
