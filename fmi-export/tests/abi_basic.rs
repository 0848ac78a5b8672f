//! The exported C ABI of a model with Real, Integer, Boolean and Enumeration variables: the state machine,
//! argument checks, logging, FMU state, reset, several instances, start values from resources.
mod common;
#[path = "common/fmu.rs"]
mod fmu;
#[path = "common/models.rs"]
mod models;

use fmi_export::types::*;
use fmu::*;
use models::{vr, BASIC_GUID};
use std::ffi::CString;
use std::ptr::{null, null_mut};

fmi_export::export_fmu!(models::Basic);

fn stepped(n: usize, h: f64) -> Fmu {
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    assert_eq!(f.set_real(&[vr::U], &[1.5]), OK);
    for k in 0..n {
        assert_eq!(f.step(k as f64 * h, h), OK);
    }
    f
}

/// Every message the layer sent went through a "%s" format.
fn all_through_percent_s(f: &Fmu) {
    for e in f.log.entries() {
        assert_eq!(e.format, "%s", "{e:?}");
        assert_eq!(e.instance, "inst");
    }
}

#[test]
fn version_platform_and_all_34_functions() {
    // SAFETY: no arguments; the FMU returns a static C string.
    assert_eq!(c_str(unsafe { fmi2GetVersion() }), "2.0");
    // SAFETY: no arguments; the FMU returns a static C string.
    assert_eq!(c_str(unsafe { fmi2GetTypesPlatform() }), "default");
    let fns = all_functions();
    assert_eq!(fns.len(), 34);
    assert!(fns.iter().all(|(_, p)| !p.is_null()));
}

// ----- fmi2Instantiate ------------------------------------------------------------------------------------

#[test]
fn instantiate_rejects_wrong_guid_model_exchange_and_missing_callbacks() {
    let mut o = Options::new("{00000000-0000-0000-0000-000000000000}");
    let log = try_instantiate(&o).err().expect("wrong GUID must give NULL");
    log.expect(Error, &["fmi2Instantiate", "GUID"]);

    o.guid = BASIC_GUID;
    o.ty = fmi2Type::ModelExchange;
    let log = try_instantiate(&o).err().expect("ModelExchange must give NULL");
    log.expect(Error, &["fmi2Instantiate", "Model Exchange"]);

    // A null GUID, a null callbacks struct and a struct without a logger.
    let name = CString::new("x").unwrap();
    let guid = CString::new(BASIC_GUID).unwrap();
    // SAFETY: live C strings, and NULLs where the test means them (the FMU must refuse those calls).
    let c = unsafe {
        fmi2Instantiate(name.as_ptr(), fmi2Type::CoSimulation, null(), null(), null(), FMI2_FALSE, FMI2_FALSE)
    };
    assert!(c.is_null());
    // SAFETY: live C strings, and NULLs where the test means them (the FMU must refuse those calls).
    let c = unsafe {
        fmi2Instantiate(name.as_ptr(), fmi2Type::CoSimulation, guid.as_ptr(), null(), null(), FMI2_FALSE, FMI2_FALSE)
    };
    assert!(c.is_null());
    let no_logger = fmi2CallbackFunctions {
        logger: None,
        allocate_memory: None,
        free_memory: None,
        step_finished: None,
        component_environment: null_mut(),
    };
    // SAFETY: live C strings, and callbacks without a logger (which the FMU must refuse).
    let c = unsafe { fmi2Instantiate(name.as_ptr(), fmi2Type::CoSimulation, guid.as_ptr(), null(), &no_logger, 0, 0) };
    assert!(c.is_null());
    // The right GUID works, and a null resource location is fine.
    let f = Fmu::new(BASIC_GUID);
    assert!(!f.c.is_null());
}

#[test]
fn null_component_is_an_error_not_a_crash() {
    let n = null_mut();
    let vr = [vr::U];
    let mut v = [0.0];
    let mut i = [0];
    // SAFETY: a NULL component is what is under test (each call must refuse it); the arrays hold the one element
    // passed.
    unsafe {
        assert_eq!(fmi2SetupExperiment(n, 0, 0.0, 0.0, 0, 0.0), Error);
        assert_eq!(fmi2EnterInitializationMode(n), Error);
        assert_eq!(fmi2ExitInitializationMode(n), Error);
        assert_eq!(fmi2DoStep(n, 0.0, 0.1, 1), Error);
        assert_eq!(fmi2GetReal(n, vr.as_ptr(), 1, v.as_mut_ptr()), Error);
        assert_eq!(fmi2SetReal(n, vr.as_ptr(), 1, v.as_ptr()), Error);
        assert_eq!(fmi2GetInteger(n, vr.as_ptr(), 1, i.as_mut_ptr()), Error);
        assert_eq!(fmi2SetBoolean(n, vr.as_ptr(), 1, i.as_ptr()), Error);
        assert_eq!(fmi2Terminate(n), Error);
        assert_eq!(fmi2Reset(n), Error);
        assert_eq!(fmi2SetDebugLogging(n, 1, 0, null()), Error);
        assert_eq!(fmi2CancelStep(n), Error);
        let mut s = null_mut();
        assert_eq!(fmi2GetFMUstate(n, &mut s), Error);
        fmi2FreeInstance(n); // no-op
    }
}

// ----- the state machine ----------------------------------------------------------------------------------

#[test]
fn do_step_before_initialization_is_illegal() {
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.step(0.0, 0.1), Error);
    f.log.expect(Error, &["fmi2DoStep", "illegal call", "state Instantiated"]);
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.enter(), OK);
    assert_eq!(f.step(0.0, 0.1), Error);
    f.log.expect(Error, &["fmi2DoStep", "state InitializationMode"]);
    all_through_percent_s(&f);
}

#[test]
fn setup_experiment_after_initialization_is_illegal() {
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.enter(), OK);
    assert_eq!(f.setup(0.0, None), Error);
    f.log.expect(Error, &["fmi2SetupExperiment", "state InitializationMode"]);
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    assert_eq!(f.setup(0.0, None), Error);
    f.log.expect(Error, &["fmi2SetupExperiment", "state StepComplete"]);
}

#[test]
fn exit_without_enter_and_double_enter_are_illegal() {
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.exit(), Error);
    f.log.expect(Error, &["fmi2ExitInitializationMode", "state Instantiated"]);
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.enter(), OK);
    assert_eq!(f.enter(), Error);
    f.log.expect(Error, &["fmi2EnterInitializationMode", "state InitializationMode"]);
}

#[test]
fn get_real_in_instantiated_is_illegal() {
    let f = Fmu::new(BASIC_GUID);
    let (s, _) = f.get_real(&[vr::Y]);
    assert_eq!(s, Error);
    f.log.expect(Error, &["fmi2GetReal", "state Instantiated"]);
    // ... but legal from InitializationMode on, with the start values.
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.enter(), OK);
    assert_eq!(f.get_real(&[vr::GAIN, vr::OFFSET, vr::Y]), (OK, vec![2.0, 0.5, 0.5]));
}

#[test]
fn after_terminate_only_get_reset_and_free() {
    let f = stepped(3, 0.1);
    assert_eq!(f.terminate(), OK);
    let x = f.real(vr::X);
    assert!((x - 3.0 * 0.1 * 1.5).abs() < 1e-12, "{x}");
    assert_eq!(f.step(0.3, 0.1), Error);
    f.log.expect(Error, &["fmi2DoStep", "state Terminated"]);

    let f = stepped(1, 0.1);
    assert_eq!(f.terminate(), OK);
    assert_eq!(f.set_real(&[vr::U], &[1.0]), Error);
    f.log.expect(Error, &["fmi2SetReal", "state Terminated"]);

    let f = stepped(1, 0.1);
    assert_eq!(f.terminate(), OK);
    assert_eq!(f.terminate(), Error);
    f.log.expect(Error, &["fmi2Terminate", "state Terminated"]);

    let f = stepped(1, 0.1);
    assert_eq!(f.terminate(), OK);
    assert_eq!(f.reset(), OK);
    assert_eq!(f.enter(), OK);
}

#[test]
fn after_an_error_only_get_reset_terminate_and_free() {
    let make = || {
        let f = stepped(2, 0.1);
        assert_eq!(f.step(5.0, 0.1), Error); // wrong communication point
        f.log.expect(Error, &["fmi2DoStep", "currentCommunicationPoint"]);
        f
    };
    let f = make();
    assert_eq!(f.step(0.2, 0.1), Error);
    f.log.expect(Error, &["fmi2DoStep", "state Error"]);
    let f = make();
    assert_eq!(f.set_real(&[vr::U], &[0.0]), Error);
    f.log.expect(Error, &["fmi2SetReal", "state Error"]);
    let f = make();
    assert_eq!(f.setup(0.0, None), Error);
    assert_eq!(f.enter(), Error);
    f.log.expect(Error, &["fmi2EnterInitializationMode", "state Error"]);
    // Legal: get (the values of the last good step), terminate, reset.
    let f = make();
    let (s, v) = f.get_real(&[vr::X, vr::Y]);
    assert_eq!(s, OK);
    assert!((v[0] - 0.3).abs() < 1e-12 && v[1] == 2.0 * 1.5 + 0.5, "{v:?}");
    assert_eq!(f.get_integer(&[vr::COUNT]), (OK, vec![2]));
    assert_eq!(f.terminate(), OK);
    let f = make();
    assert_eq!(f.reset(), OK);
    assert_eq!(f.enter(), OK);
    assert_eq!(f.exit(), OK);
    assert_eq!(f.step(0.0, 0.1), OK);
}

#[test]
fn unsupported_functions_return_error_naming_the_function() {
    let f = stepped(1, 0.1);
    let vrs = [vr::U];
    let order = [1];
    let v = [0.0];
    // SAFETY: `f.c` is the live component `f` owns; the arrays hold the lengths passed and the out-pointers are
    // writable locals.
    assert_eq!(unsafe { fmi2SetRealInputDerivatives(f.c, vrs.as_ptr(), 1, order.as_ptr(), v.as_ptr()) }, Error);
    f.log.expect(Error, &["fmi2SetRealInputDerivatives", "not supported"]);
    type Call = Box<dyn Fn(fmi2Component) -> fmi2Status>;
    let calls: Vec<(&str, Call)> = vec![
        (
            "fmi2GetDirectionalDerivative",
            // SAFETY: called with the live component of a test's Fmu; the arrays hold the lengths passed and the
            // out-pointers are writable locals.
            Box::new(|c| unsafe {
                let mut dz = [0.0];
                fmi2GetDirectionalDerivative(
                    c,
                    [vr::U].as_ptr(),
                    1,
                    [vr::Y].as_ptr(),
                    1,
                    [1.0].as_ptr(),
                    dz.as_mut_ptr(),
                )
            }),
        ),
        (
            "fmi2GetRealOutputDerivatives",
            // SAFETY: called with the live component of a test's Fmu; the arrays hold the lengths passed and the
            // out-pointers are writable locals.
            Box::new(|c| unsafe {
                let mut out = [0.0];
                fmi2GetRealOutputDerivatives(c, [vr::Y].as_ptr(), 1, [1].as_ptr(), out.as_mut_ptr())
            }),
        ),
        (
            "fmi2GetStatus",
            // SAFETY: called with the live component of a test's Fmu; the arrays hold the lengths passed and the
            // out-pointers are writable locals.
            Box::new(|c| unsafe {
                let mut s = OK;
                fmi2GetStatus(c, fmi2StatusKind::DoStepStatus, &mut s)
            }),
        ),
        (
            "fmi2GetIntegerStatus",
            // SAFETY: called with the live component of a test's Fmu; the arrays hold the lengths passed and the
            // out-pointers are writable locals.
            Box::new(|c| unsafe {
                let mut i = 0;
                fmi2GetIntegerStatus(c, fmi2StatusKind::DoStepStatus, &mut i)
            }),
        ),
        (
            "fmi2GetStringStatus",
            // SAFETY: called with the live component of a test's Fmu; the arrays hold the lengths passed and the
            // out-pointers are writable locals.
            Box::new(|c| unsafe {
                let mut s = null();
                fmi2GetStringStatus(c, fmi2StatusKind::PendingStatus, &mut s)
            }),
        ),
    ];
    for (name, call) in calls {
        let f = stepped(1, 0.1);
        assert_eq!(call(f.c), Error, "{name}");
        f.log.expect(Error, &[name, "not supported"]);
    }
    // CancelStep is only legal while a step is in progress, which never happens here (synchronous steps).
    let f = stepped(1, 0.1);
    // SAFETY: `f.c` is the live component `f` owns; the arrays hold the lengths passed and the out-pointers are
    // writable locals.
    assert_eq!(unsafe { fmi2CancelStep(f.c) }, Error);
    f.log.expect(Error, &["fmi2CancelStep", "state StepComplete"]);
}

#[test]
fn status_functions() {
    let f = stepped(4, 0.25);
    let (s, t) = f.last_successful_time();
    assert_eq!(s, OK);
    assert!((t - 1.0).abs() < 1e-15, "{t}");
    let mut b = -1;
    // SAFETY: `f.c` is the live component `f` owns; the arrays hold the lengths passed and the out-pointers are
    // writable locals.
    assert_eq!(unsafe { fmi2GetBooleanStatus(f.c, fmi2StatusKind::Terminated, &mut b) }, OK);
    assert_eq!(b, FMI2_FALSE);
    // SAFETY: `f.c` is the live component `f` owns; the NULL arrays are what is under test (refused before any read
    // or write), the others hold the lengths passed.
    assert_eq!(unsafe { fmi2GetRealStatus(f.c, fmi2StatusKind::LastSuccessfulTime, null_mut()) }, Error);
    f.log.expect(Error, &["fmi2GetRealStatus", "NULL"]);
    let f = stepped(1, 0.25);
    let mut t = 0.0;
    // SAFETY: `f.c` is the live component `f` owns; the arrays hold the lengths passed and the out-pointers are
    // writable locals.
    assert_eq!(unsafe { fmi2GetRealStatus(f.c, fmi2StatusKind::PendingStatus, &mut t) }, Error);
    f.log.expect(Error, &["fmi2GetRealStatus", "LastSuccessfulTime"]);
}

// ----- bad arguments --------------------------------------------------------------------------------------

#[test]
fn nvr_with_null_arrays() {
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    let vrs = [vr::U];
    let mut v = [0.0];
    // SAFETY: `f.c` is the live component `f` owns; the NULL arrays are what is under test (refused before any read
    // or write), the others hold the lengths passed.
    assert_eq!(unsafe { fmi2GetReal(f.c, null(), 1, v.as_mut_ptr()) }, Error);
    f.log.expect(Error, &["fmi2GetReal", "nvr = 1", "NULL"]);
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    // SAFETY: `f.c` is the live component `f` owns; the NULL arrays are what is under test (refused before any read
    // or write), the others hold the lengths passed.
    assert_eq!(unsafe { fmi2SetReal(f.c, vrs.as_ptr(), 1, null()) }, Error);
    f.log.expect(Error, &["fmi2SetReal", "NULL"]);
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    // SAFETY: `f.c` is the live component `f` owns; the NULL arrays are what is under test (refused before any read
    // or write), the others hold the lengths passed.
    assert_eq!(unsafe { fmi2GetInteger(f.c, vrs.as_ptr(), 1, null_mut()) }, Error);
    f.log.expect(Error, &["fmi2GetInteger", "NULL"]);
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    // SAFETY: `f.c` is the live component `f` owns; the NULL arrays are what is under test (refused before any read
    // or write), the others hold the lengths passed.
    assert_eq!(unsafe { fmi2SetBoolean(f.c, null(), 2, null()) }, Error);
    f.log.expect(Error, &["fmi2SetBoolean", "nvr = 2"]);
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    // SAFETY: `f.c` is the live component `f` owns; the NULL arrays are what is under test (refused before any read
    // or write), the others hold the lengths passed.
    assert_eq!(unsafe { fmi2GetString(f.c, null(), 1, null_mut()) }, Error);
    f.log.expect(Error, &["fmi2GetString", "NULL"]);
    // nvr = 0 with null arrays is a legal no-op.
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    // SAFETY: `f.c` is the live component `f` owns; nvr = 0 with NULL arrays is a legal empty call.
    unsafe {
        assert_eq!(fmi2GetReal(f.c, null(), 0, null_mut()), OK);
        assert_eq!(fmi2SetInteger(f.c, null(), 0, null()), OK);
        assert_eq!(fmi2GetBoolean(f.c, null(), 0, null_mut()), OK);
        assert_eq!(fmi2SetString(f.c, null(), 0, null()), OK);
    }
    assert!(f.log.entries().is_empty());
}

#[test]
fn unknown_value_references_and_wrong_types() {
    type Call = Box<dyn Fn(&Fmu) -> fmi2Status>;
    let calls: Vec<(&str, Call)> = vec![
        ("unknown value reference 11", Box::new(|f| f.get_real(&[vr::Y, 11]).0)),
        ("unknown value reference 4000000000", Box::new(|f| f.set_real(&[4_000_000_000], &[1.0]))),
        ("unknown value reference 2", Box::new(|f| f.get_integer(&[vr::U]).0)), // a Real via GetInteger
        ("unknown value reference 5", Box::new(|f| f.get_real(&[vr::COUNT]).0)), // an Integer via GetReal
        ("unknown value reference 6", Box::new(|f| f.set_integer(&[vr::ENABLED], &[1]))), // a Boolean
        ("unknown value reference 8", Box::new(|f| f.get_boolean(&[vr::N_SUB]).0)),
        ("unknown value reference 7", Box::new(|f| f.set_real(&[vr::MODE], &[1.0]))), // an Enumeration
        (
            "unknown value reference 3",
            // SAFETY: called with the live component of a test's Fmu; the arrays hold the lengths passed and the
            // out-pointers are writable locals.
            Box::new(|f| unsafe {
                let mut s = [null()];
                fmi2GetString(f.c, [vr::Y].as_ptr(), 1, s.as_mut_ptr())
            }),
        ),
    ];
    for (what, call) in calls {
        let f = Fmu::initialized(BASIC_GUID, 0.0);
        assert_eq!(call(&f), Error, "{what}");
        f.log.expect(Error, &[what]);
        all_through_percent_s(&f);
    }
    // An Enumeration travels through the Integer functions.
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    assert_eq!(f.get_integer(&[vr::MODE, vr::N_SUB, vr::COUNT]), (OK, vec![1, 1, 0]));
}

#[test]
fn what_may_be_set_when() {
    // Instantiated: parameters (fixed and tunable) and inputs.
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.set_real(&[vr::OFFSET, vr::GAIN, vr::U], &[1.0, 3.0, 2.0]), OK);
    assert_eq!(f.set_integer(&[vr::MODE, vr::N_SUB], &[2, 5]), OK);
    assert_eq!(f.set_boolean(&[vr::ENABLED, vr::FLAG], &[0, 1]), OK);
    assert_eq!(f.enter(), OK);
    // InitializationMode: still the fixed parameter.
    assert_eq!(f.set_real(&[vr::OFFSET], &[1.5]), OK);
    assert_eq!(f.exit(), OK);
    assert_eq!(f.get_real(&[vr::Y, vr::GAIN, vr::OFFSET]), (OK, vec![3.0 * 2.0 + 1.5, 3.0, 1.5]));
    assert_eq!(f.get_integer(&[vr::MODE, vr::N_SUB]), (OK, vec![2, 5]));
    assert_eq!(f.get_boolean(&[vr::ENABLED, vr::FLAG]), (OK, vec![0, 1]));
    // StepComplete: tunable parameters and inputs, not the fixed one.
    assert_eq!(f.set_real(&[vr::GAIN, vr::U], &[4.0, 1.0]), OK);
    assert_eq!(f.set_integer(&[vr::N_SUB], &[7]), OK);
    assert_eq!(f.set_boolean(&[vr::FLAG, vr::ENABLED], &[0, 1]), OK);
    assert_eq!(f.set_real(&[vr::OFFSET], &[2.0]), Error);
    f.log.expect(Error, &["fmi2SetReal", "'offset'", "StepComplete"]);

    let f = Fmu::initialized(BASIC_GUID, 0.0);
    assert_eq!(f.set_integer(&[vr::MODE], &[2]), Error);
    f.log.expect(Error, &["fmi2SetInteger", "'mode'"]);

    // Never: outputs and constants.
    for (what, vrs) in [("'y'", vr::Y), ("'c'", vr::C), ("'x'", vr::X)] {
        let f = Fmu::new(BASIC_GUID);
        assert_eq!(f.set_real(&[vrs], &[1.0]), Error, "{what}");
        f.log.expect(Error, &["fmi2SetReal", what, "cannot be set"]);
    }
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    assert_eq!(f.set_integer(&[vr::COUNT], &[3]), Error);
    f.log.expect(Error, &["fmi2SetInteger", "'count'", "cannot be set"]);
    // The constant can be read.
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    assert_eq!(f.real(vr::C), 42.0);
}

#[test]
fn non_finite_inputs_and_parameters_are_rejected() {
    for (r, v) in [(vr::U, f64::NAN), (vr::U, f64::INFINITY), (vr::GAIN, f64::NEG_INFINITY), (vr::OFFSET, f64::NAN)] {
        let f = Fmu::new(BASIC_GUID);
        assert_eq!(f.enter(), OK);
        assert_eq!(f.set_real(&[r], &[v]), Error, "vr {r} = {v}");
        f.log.expect(Error, &["fmi2SetReal", "not finite"]);
        // The value did not reach the model.
        let (_, got) = f.get_real(&[r]);
        assert!(got[0].is_finite(), "{got:?}");
    }
}

#[test]
fn out_of_range_and_non_items_are_rejected() {
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.set_integer(&[vr::MODE], &[3]), Error); // items are 1, 2, 4
    f.log.expect(Error, &["fmi2SetInteger", "not an item of Mode"]);
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.set_integer(&[vr::MODE], &[4]), OK);
    assert_eq!(f.set_integer(&[vr::N_SUB], &[0]), Error);
    f.log.expect(Error, &["fmi2SetInteger", "'n_sub'", "outside"]);
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.set_real(&[vr::OFFSET], &[100.5]), Error);
    f.log.expect(Error, &["'offset'", "outside"]);
}

#[test]
fn outputs_are_never_nan() {
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    assert_eq!(f.set_real(&[vr::U], &[-1.0]), OK);
    let (s, _) = f.get_real(&[vr::SQRT_U]);
    assert_eq!(s, Error);
    f.log.expect(Error, &["fmi2GetReal", "value reference 20", "NaN"]);
}

#[test]
fn bad_step_sizes() {
    for h in [0.0, -0.1, f64::NAN, f64::INFINITY, -0.0] {
        let f = Fmu::initialized(BASIC_GUID, 0.0);
        assert_eq!(f.step(0.0, h), Error, "h = {h}");
        f.log.expect(Error, &["fmi2DoStep", "communicationStepSize"]);
        all_through_percent_s(&f);
    }
}

#[test]
fn communication_point_must_match_within_rounding() {
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    assert_eq!(f.step(0.0, 0.1), OK);
    assert_eq!(f.step(0.1, 0.2), OK); // the FMU is now at 0.1 + 0.2 = 0.30000000000000004
    assert_eq!(f.step(0.3, 0.1), OK); // a master that counts t_k = k*h passes 0.3: accepted
                                      // fmpy-style t = k * h with h = 0.1: 0.1 * 7 = 0.7000000000000001, while the FMU accumulated 0.4 + 0.3.
    assert_eq!(f.step(0.4, 0.3), OK);
    assert_eq!(f.step(0.1 * 7.0, 0.1), OK);
    assert!(f.log.entries().is_empty(), "{:?}", f.log.entries());
    // A real mismatch is refused: ahead, behind, repeated, NaN.
    for t in [0.9, 0.7, 0.8 + 1e-6, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let f = stepped(8, 0.1);
        assert_eq!(f.step(t, 0.1), Error, "t = {t}");
        f.log.expect(Error, &["fmi2DoStep", "currentCommunicationPoint", "does not match"]);
    }
    // Over 10^5 steps of 1e-4 with t = k*h, no drift makes a step fail.
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    for k in 0..100_000 {
        assert_eq!(f.step(k as f64 * 1e-4, 1e-4), OK, "step {k}");
    }
}

#[test]
fn start_time_and_stop_time() {
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.setup(2.0, Some(2.5)), OK);
    assert_eq!(f.enter(), OK);
    assert_eq!(f.exit(), OK);
    assert_eq!(f.step(0.0, 0.1), Error); // the FMU starts at 2
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.setup(2.0, Some(2.5)), OK);
    assert_eq!(f.enter(), OK);
    assert_eq!(f.exit(), OK);
    assert_eq!(f.step(2.0, 0.25), OK);
    assert_eq!(f.step(2.25, 0.25), OK);
    assert_eq!(f.step(2.5, 0.25), Error);
    f.log.expect(Error, &["fmi2DoStep", "stopTime"]);
    // The last step may pass stopTime by rounding (0.2 + 0.1 > 0.3), not by a step.
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.setup(0.0, Some(0.3)), OK);
    assert_eq!(f.enter(), OK);
    assert_eq!(f.exit(), OK);
    for k in 0..3 {
        assert_eq!(f.step(k as f64 * 0.1, 0.1), OK, "step {k}");
    }
    assert!(f.log.entries().is_empty(), "{:?}", f.log.entries());
    assert_eq!(f.step(0.3, 1e-3), Error);
    f.log.expect(Error, &["fmi2DoStep", "goes past stopTime 0.3"]);
    for (t0, stop) in [(f64::NAN, None), (1.0, Some(0.5)), (0.0, Some(f64::INFINITY))] {
        let f = Fmu::new(BASIC_GUID);
        assert_eq!(f.setup(t0, stop), Error, "{t0} {stop:?}");
        f.log.expect(Error, &["fmi2SetupExperiment"]);
    }
}

#[test]
fn variable_step_sizes() {
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    assert_eq!(f.set_real(&[vr::U], &[2.0]), OK);
    let mut t = 0.0;
    for h in [1e-3, 0.5, 1e-6, 0.25, 0.123456789, 3.0] {
        assert_eq!(f.step(t, h), OK);
        t += h;
    }
    // x' = u: x = u * t exactly up to rounding.
    assert!((f.real(vr::X) - 2.0 * t).abs() < 1e-12);
    assert_eq!(f.last_successful_time(), (OK, t));
}

#[test]
fn step_semantics_of_the_test_model() {
    // Through every variable type: mode Fast multiplies by 10, enabled = false holds x, n_sub counts.
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.set_integer(&[vr::MODE, vr::N_SUB], &[2, 3]), OK);
    assert_eq!(f.enter(), OK);
    assert_eq!(f.exit(), OK);
    assert_eq!(f.set_real(&[vr::U], &[0.5]), OK);
    assert_eq!(f.step(0.0, 0.1), OK);
    assert_eq!(f.set_boolean(&[vr::ENABLED], &[0]), OK);
    assert_eq!(f.step(0.1, 0.1), OK);
    assert!((f.real(vr::X) - 10.0 * 0.5 * 0.1).abs() < 1e-15);
    assert_eq!(f.get_integer(&[vr::COUNT]), (OK, vec![6]));
}

#[test]
fn initialize_errors_reach_the_importer() {
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.set_real(&[vr::GAIN], &[13.0]), OK);
    assert_eq!(f.enter(), OK);
    assert_eq!(f.exit(), Error);
    f.log.expect(Error, &["fmi2ExitInitializationMode", "gain 13"]);
    assert_eq!(f.step(0.0, 0.1), Error);
}

// ----- logging --------------------------------------------------------------------------------------------

#[test]
fn percent_in_a_message_arrives_intact() {
    let f = Fmu::new(BASIC_GUID);
    // The category name is echoed in the error: a "%s%n%d" reaching the format would be mangled (or crash).
    assert_eq!(f.debug_logging(true, &["100% %s%n%d"]), Error);
    let e = f.log.expect(Error, &["fmi2SetDebugLogging", "unknown log category '100% %s%n%d'"]);
    assert_eq!(e.format, "%s");
    assert_eq!(e.category, "logStatusError");
    assert!(e.message.contains("logCalls"), "{}", e.message);
}

#[test]
fn debug_logging_categories() {
    let f = Fmu::new(BASIC_GUID);
    // Default (loggingOn false): no call trace, but errors are reported.
    assert_eq!(f.setup(0.0, None), OK);
    assert!(f.log.entries().is_empty());
    assert_eq!(f.debug_logging(true, &["logCalls"]), OK);
    assert_eq!(f.enter(), OK);
    let e = f.log.expect(OK, &["fmi2EnterInitializationMode"]);
    assert_eq!((e.category.as_str(), e.format.as_str()), ("logCalls", "%s"));
    assert_eq!(f.debug_logging(false, &["logCalls"]), OK);
    f.log.clear();
    assert_eq!(f.exit(), OK);
    assert!(f.log.entries().is_empty(), "{:?}", f.log.entries());
    // Errors still on; turning logStatusError off silences them while the status still says Error.
    assert_eq!(f.debug_logging(false, &["logStatusError"]), OK);
    assert_eq!(f.step(0.0, -1.0), Error);
    assert!(f.log.entries().is_empty(), "{:?}", f.log.entries());

    // A model's declared category (LogCategories in the XML) is accepted.
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.debug_logging(true, &["logModel"]), OK, "{:?}", f.log.entries());
    // Unknown category: error naming it; a null category list with n > 0 too.
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.debug_logging(true, &["logNonsense"]), Error);
    f.log.expect(Error, &["fmi2SetDebugLogging", "logNonsense"]);
    let f = Fmu::new(BASIC_GUID);
    // SAFETY: `f.c` is the live component `f` owns; the NULL arrays are what is under test (refused before any read
    // or write), the others hold the lengths passed.
    assert_eq!(unsafe { fmi2SetDebugLogging(f.c, 1, 2, null()) }, Error);
    f.log.expect(Error, &["fmi2SetDebugLogging", "NULL"]);

    // loggingOn at instantiation traces every call; SetDebugLogging(false, 0) silences everything.
    let mut o = Options::new(BASIC_GUID);
    o.logging_on = true;
    let f = try_instantiate(&o).ok().unwrap();
    assert_eq!(f.setup(0.0, None), OK);
    f.log.expect(OK, &["fmi2SetupExperiment"]);
    assert_eq!(f.debug_logging(false, &[]), OK);
    f.log.clear();
    assert_eq!(f.enter(), OK);
    assert_eq!(f.exit(), OK);
    assert_eq!(f.exit(), Error); // illegal, and nobody is told
    assert!(f.log.entries().is_empty(), "{:?}", f.log.entries());
}
