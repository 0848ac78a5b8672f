//! fmi2Instantiate's instanceName (FMI 2.0 section 2.1.5): NULL, empty or white space only gives NULL,
//! and the importer's logger is told why; a real name still works, and a NULL name with no usable
//! callbacks gives NULL without touching anything.
mod common;
#[path = "common/fmu.rs"]
mod fmu;
#[path = "common/models.rs"]
mod models;

use common::{fmi_test_logger, Log};
use fmi_export::types::*;
use fmu::*;
use models::BASIC_GUID;
use std::ffi::CString;
use std::ptr::{null, null_mut};

fmi_export::export_fmu!(models::Basic);

/// fmi2Instantiate with `name` as given (possibly NULL) and a recording logger: the component and the log.
fn instantiate_named(name: fmi2String) -> (fmi2Component, Box<Log>) {
    let log = Box::<Log>::default();
    let callbacks = fmi2CallbackFunctions {
        logger: Some(fmi_test_logger),
        allocate_memory: None,
        free_memory: None,
        step_finished: None,
        component_environment: &*log as *const Log as *mut _,
    };
    let guid = CString::new(BASIC_GUID).unwrap();
    // SAFETY: `name` is NULL or a live C string; guid and callbacks outlive the call; the logger records
    // into `log`, which lives as long as the component (returned together).
    let c = unsafe { fmi2Instantiate(name, fmi2Type::CoSimulation, guid.as_ptr(), null(), &callbacks, 0, 0) };
    (c, log)
}

#[track_caller]
fn expect_refused(name: fmi2String, why: &str) {
    let (c, log) = instantiate_named(name);
    if !c.is_null() {
        // SAFETY: a component this FMU just returned, freed once.
        unsafe { fmi2FreeInstance(c) };
        panic!("fmi2Instantiate accepted an invalid instanceName ({why})");
    }
    let e = log.expect(Error, &["fmi2Instantiate", why, "Basic"]);
    assert_eq!(e.format, "%s", "{e:?}");
    assert_eq!(e.category, "logStatusError", "{e:?}");
    assert_eq!(log.entries().len(), 1, "one message: {:?}", log.entries());
}

#[test]
fn null_instance_name_is_refused_with_a_message() {
    expect_refused(null(), "instanceName is NULL");
    // The logger got a valid (empty) instance name, not NULL: a C logger may print it with %s.
    let (c, log) = instantiate_named(null());
    assert!(c.is_null());
    assert_eq!(log.entries()[0].instance, "");
}

#[test]
fn empty_and_blank_instance_names_are_refused_with_a_message() {
    for name in ["", " ", "\t \n"] {
        let n = CString::new(name).unwrap();
        expect_refused(n.as_ptr(), "instanceName is empty or only white space");
    }
}

#[test]
fn a_real_name_is_accepted_and_used_in_messages() {
    for name in ["x", " padded "] {
        let n = CString::new(name).unwrap();
        let (c, log) = instantiate_named(n.as_ptr());
        assert!(!c.is_null(), "'{name}' refused: {:?}", log.entries());
        // An illegal call logs under the instance's own name.
        // SAFETY: a live component of this FMU, freed once below.
        assert_eq!(unsafe { fmi2DoStep(c, 0.0, 0.1, FMI2_TRUE) }, Error);
        let e = log.expect(Error, &["fmi2DoStep", "illegal call"]);
        assert_eq!(e.instance, name);
        // SAFETY: as above; not used afterwards.
        unsafe { fmi2FreeInstance(c) };
    }
}

#[test]
fn null_name_without_usable_callbacks_gives_null() {
    let guid = CString::new(BASIC_GUID).unwrap();
    let no_logger = fmi2CallbackFunctions {
        logger: None,
        allocate_memory: None,
        free_memory: None,
        step_finished: None,
        component_environment: null_mut(),
    };
    // SAFETY: NULL name and callbacks are what is under test; guid and no_logger outlive the calls.
    let (a, b) = unsafe {
        (
            fmi2Instantiate(null(), fmi2Type::CoSimulation, guid.as_ptr(), null(), null(), 0, 0),
            fmi2Instantiate(null(), fmi2Type::CoSimulation, guid.as_ptr(), null(), &no_logger, 0, 0),
        )
    };
    assert!(a.is_null() && b.is_null());
}
