//! The FMI 3.0 C ABI of the test model of abi_basic.rs (Real, Integer, Boolean and Enumeration variables),
//! the FMI 2.0 abuse tests ported: the state machine (Co-Simulation without Event Mode, and Scheduled
//! Execution), argument checks, the types FMI 3.0 maps the table's onto, unsupported functions, FMU states,
//! reset, and one activation equal to one step.
mod common;
#[path = "common/fmu3.rs"]
mod fmu3;
#[path = "common/models.rs"]
mod models;

use fmi_export::types::*;
use fmu3::*;
use models::{vr, BASIC_GUID};
use std::ptr::{null, null_mut};

fmi_export::export_fmu!(models::Basic);

fn stepped(n: usize, h: f64) -> Fmu3 {
    let f = Fmu3::initialized(BASIC_GUID, Kind::CoSimulation, 0.0);
    assert_eq!(f.set_float64(&[vr::U], &[1.5]), OK);
    for k in 0..n {
        assert_eq!(f.step(k as f64 * h, h), OK);
    }
    f
}

fn scheduled() -> Fmu3 {
    Fmu3::initialized(BASIC_GUID, Kind::ScheduledExecution, 0.0)
}

#[test]
fn version_is_3_0() {
    // SAFETY: no arguments; the FMU returns a static C string.
    assert_eq!(c_str(unsafe { fmi3GetVersion() }), "3.0");
}

// ----- instantiation --------------------------------------------------------------------------------------

#[test]
fn instantiate_rejects_wrong_token_event_mode_and_intermediate_variables() {
    let log = try_instantiate3(&Options3::new("{00000000-0000-0000-0000-000000000000}")).err().expect("wrong token");
    log.expect(Error, &["fmi3InstantiateCoSimulation", "instantiationToken mismatch"]);
    let log = try_instantiate3(&Options3 { event_mode_used: true, ..Options3::new(BASIC_GUID) }).err().expect("event");
    log.expect(Error, &["fmi3InstantiateCoSimulation", "eventModeUsed", "no Event Mode"]);
    let o = Options3 { required: vec![vr::Y], ..Options3::new(BASIC_GUID) };
    let log = try_instantiate3(&o).err().expect("intermediate variables");
    log.expect(Error, &["requiredIntermediateVariables"]);
    let log = try_instantiate3(&Options3 { name: " \t", ..Options3::new(BASIC_GUID) }).err().expect("blank name");
    log.expect(Error, &["fmi3InstantiateCoSimulation", "instanceName", "FMI 3.0 requires"]);
    // earlyReturnAllowed is accepted (and never used), as is a NULL resourcePath.
    let f = Fmu3::of(&Options3 { early_return_allowed: true, ..Options3::new(BASIC_GUID) });
    assert_eq!(f.enter(0.0, None), OK);
    assert_eq!(f.exit(), OK);
    let (s, out) = f.step_out(0.0, 0.1);
    assert_eq!((s, out.early_return), (OK, FMI3_FALSE));
}

#[test]
fn model_exchange_is_refused_with_a_message() {
    let log = Box::<common::Log>::default();
    let name = c"me";
    // SAFETY: live C strings, NULL where allowed, and a logger with its Log alive for the call.
    let c = unsafe {
        fmi3InstantiateModelExchange(
            name.as_ptr(),
            null(),
            null(),
            0,
            0,
            &*log as *const common::Log as *mut _,
            Some(fmi3_test_log),
        )
    };
    assert!(c.is_null());
    log.expect(Error, &["fmi3InstantiateModelExchange", "not Model Exchange"]);
}

#[test]
fn null_instance_is_an_error_not_a_crash() {
    let vrs = [vr::U];
    let mut v = [0.0];
    // SAFETY: a NULL instance is what is under test (each call must refuse it); the arrays hold one element.
    unsafe {
        assert_eq!(fmi3GetFloat64(null_mut(), vrs.as_ptr(), 1, v.as_mut_ptr(), 1), Error);
        assert_eq!(fmi3SetFloat64(null_mut(), vrs.as_ptr(), 1, v.as_ptr(), 1), Error);
        assert_eq!(fmi3EnterInitializationMode(null_mut(), 0, 0.0, 0.0, 0, 0.0), Error);
        assert_eq!(fmi3ActivateModelPartition(null_mut(), vr::TICK, 0.0), Error);
        assert_eq!(fmi3Terminate(null_mut()), Error);
        fmi3FreeInstance(null_mut());
    }
}

// ----- the state machine ----------------------------------------------------------------------------------

#[test]
fn do_step_before_step_mode_is_illegal() {
    let f = Fmu3::new(BASIC_GUID);
    assert_eq!(f.step(0.0, 0.1), Error);
    f.log.expect(Error, &["fmi3DoStep", "illegal call", "state Instantiated", "allowed in StepMode"]);
    let f = Fmu3::new(BASIC_GUID);
    assert_eq!(f.enter(0.0, None), OK);
    assert_eq!(f.step(0.0, 0.1), Error);
    f.log.expect(Error, &["fmi3DoStep", "state InitializationMode"]);
}

#[test]
fn enter_and_exit_initialization_in_order_only() {
    let f = Fmu3::new(BASIC_GUID);
    assert_eq!(f.exit(), Error);
    f.log.expect(Error, &["fmi3ExitInitializationMode", "state Instantiated"]);
    let f = Fmu3::new(BASIC_GUID);
    assert_eq!(f.enter(0.0, None), OK);
    assert_eq!(f.enter(0.0, None), Error);
    f.log.expect(Error, &["fmi3EnterInitializationMode", "state InitializationMode"]);
    let f = stepped(1, 0.1);
    assert_eq!(f.enter(0.0, None), Error);
    f.log.expect(Error, &["fmi3EnterInitializationMode", "state StepMode"]);
    // The experiment's arguments are checked as fmi2SetupExperiment's.
    let f = Fmu3::new(BASIC_GUID);
    assert_eq!(f.enter(1.0, Some(0.5)), Error);
    f.log.expect(Error, &["fmi3EnterInitializationMode", "stopTime 0.5"]);
}

#[test]
fn enter_step_mode_is_never_legal_without_event_mode() {
    for f in [Fmu3::new(BASIC_GUID), stepped(1, 0.1)] {
        // SAFETY: `f.c` is the live instance `f` owns.
        assert_eq!(unsafe { fmi3EnterStepMode(f.c) }, Error);
        f.log.expect(Error, &["fmi3EnterStepMode", "Event Mode is not used"]);
    }
    let f = stepped(1, 0.1);
    // SAFETY: as above.
    assert_eq!(unsafe { fmi3EnterEventMode(f.c) }, Error);
    f.log.expect(Error, &["fmi3EnterEventMode", "not supported"]);
}

#[test]
fn get_in_instantiated_is_illegal() {
    let f = Fmu3::new(BASIC_GUID);
    assert_eq!(f.get_float64(&[vr::Y]).0, Error);
    f.log.expect(Error, &["fmi3GetFloat64", "state Instantiated"]);
    let f = Fmu3::new(BASIC_GUID);
    assert_eq!(f.enter(0.0, None), OK);
    assert_eq!(f.get_float64(&[vr::GAIN, vr::OFFSET, vr::Y]), (OK, vec![2.0, 0.5, 0.5]));
}

#[test]
fn after_terminate_only_get_reset_and_free() {
    let f = stepped(3, 0.1);
    assert_eq!(f.terminate(), OK);
    assert!((f.float64(vr::X) - 3.0 * 0.1 * 1.5).abs() < 1e-12);
    assert_eq!(f.step(0.3, 0.1), Error);
    f.log.expect(Error, &["fmi3DoStep", "state Terminated"]);
    assert_eq!(f.set_float64(&[vr::U], &[1.0]), Error);
    f.log.expect(Error, &["fmi3SetFloat64", "state Error"]);
    let f = stepped(1, 0.1);
    assert_eq!(f.terminate(), OK);
    assert_eq!(f.terminate(), Error);
    f.log.expect(Error, &["fmi3Terminate", "state Terminated"]);
    let f = stepped(1, 0.1);
    assert_eq!(f.terminate(), OK);
    assert_eq!(f.reset(), OK);
    assert_eq!(f.enter(0.0, None), OK);
}

#[test]
fn after_an_error_only_get_reset_terminate_and_free() {
    let make = || {
        let f = stepped(2, 0.1);
        assert_eq!(f.step(5.0, 0.1), Error);
        f.log.expect(Error, &["fmi3DoStep", "currentCommunicationPoint"]);
        f
    };
    let f = make();
    assert_eq!(f.step(0.2, 0.1), Error);
    f.log.expect(Error, &["fmi3DoStep", "state Error"]);
    let f = make();
    assert_eq!(f.set_float64(&[vr::U], &[0.0]), Error);
    f.log.expect(Error, &["fmi3SetFloat64", "state Error"]);
    let f = make();
    let (s, v) = f.get_float64(&[vr::X, vr::Y]);
    assert_eq!(s, OK);
    assert!((v[0] - 0.3).abs() < 1e-12 && v[1] == 2.0 * 1.5 + 0.5, "{v:?}");
    assert_eq!(f.get_int32(&[vr::COUNT]), (OK, vec![2]));
    assert_eq!(f.terminate(), OK);
    let f = make();
    assert_eq!(f.reset(), OK);
    assert_eq!(f.enter(0.0, None), OK);
    assert_eq!(f.exit(), OK);
    assert_eq!(f.step(0.0, 0.1), OK);
}

#[test]
fn do_step_outputs() {
    let f = stepped(2, 0.25);
    let (s, out) = f.step_out(0.5, 0.25);
    assert_eq!(s, OK);
    let want =
        StepOut { event_handling_needed: 0, terminate_simulation: 0, early_return: 0, last_successful_time: 0.75 };
    assert_eq!(out, want);
    // A refused step still reports where the FMU is.
    let (s, out) = f.step_out(0.75, -1.0);
    assert_eq!((s, out.last_successful_time), (Error, 0.75));
    f.log.expect(Error, &["fmi3DoStep", "communicationStepSize -1"]);
    // NULL outputs are refused before the step.
    let f = stepped(1, 0.1);
    let mut b = 0u8;
    // SAFETY: `f.c` is the live instance `f` owns; the NULL is what is under test, `b` a writable local.
    let s = unsafe { fmi3DoStep(f.c, 0.1, 0.1, 1, &mut b, &mut b, &mut b, null_mut()) };
    assert_eq!(s, Error);
    f.log.expect(Error, &["fmi3DoStep", "lastSuccessfulTime is NULL"]);
}

#[test]
fn unsupported_functions_return_error_naming_the_function() {
    type Call = Box<dyn Fn(fmi3Instance) -> fmi3Status>;
    let mut b = [0u8; 6];
    let bp = b.as_mut_ptr();
    let calls: Vec<(&str, &str, Call)> = vec![
        (
            "fmi3GetDirectionalDerivative",
            "not supported",
            // SAFETY: called with a live instance; the arrays hold the lengths passed.
            Box::new(|c| unsafe {
                let mut out = [0.0];
                fmi3GetDirectionalDerivative(
                    c,
                    [vr::Y].as_ptr(),
                    1,
                    [vr::U].as_ptr(),
                    1,
                    [1.0].as_ptr(),
                    1,
                    out.as_mut_ptr(),
                    1,
                )
            }),
        ),
        (
            "fmi3GetOutputDerivatives",
            "not supported",
            // SAFETY: called with a live instance; the arrays hold the lengths passed.
            Box::new(|c| unsafe {
                let mut out = [0.0];
                fmi3GetOutputDerivatives(c, [vr::Y].as_ptr(), 1, [1].as_ptr(), out.as_mut_ptr(), 1)
            }),
        ),
        (
            "fmi3UpdateDiscreteStates",
            "not supported",
            Box::new(move |c| {
                // SAFETY: called with a live instance; every out-pointer is an element of a live local array.
                unsafe { fmi3UpdateDiscreteStates(c, bp, bp.add(1), bp.add(2), bp.add(3), bp.add(4), &mut 0.0) }
            }),
        ),
        // SAFETY: called with a live instance.
        ("fmi3SetTime", "not supported", Box::new(|c| unsafe { fmi3SetTime(c, 0.0) })),
        (
            "fmi3GetNumberOfContinuousStates",
            "not supported",
            Box::new(|c| {
                // SAFETY: called with a live instance; `n` a writable local.
                unsafe { fmi3GetNumberOfContinuousStates(c, &mut 0) }
            }),
        ),
        // SAFETY: called with a live instance.
        ("fmi3EnterConfigurationMode", "not supported", Box::new(|c| unsafe { fmi3EnterConfigurationMode(c) })),
        (
            "fmi3SetIntervalDecimal",
            "not supported",
            Box::new(|c| {
                // SAFETY: called with a live instance; the arrays hold the lengths passed.
                unsafe { fmi3SetIntervalDecimal(c, [vr::TICK].as_ptr(), 1, [0.2].as_ptr()) }
            }),
        ),
        (
            "fmi3GetClock",
            "no output clocks",
            Box::new(|c| {
                // SAFETY: called with a live instance; the arrays hold the lengths passed.
                unsafe { fmi3GetClock(c, [vr::TICK].as_ptr(), 1, [0u8].as_mut_ptr()) }
            }),
        ),
        (
            "fmi3SetClock",
            "fmi3ActivateModelPartition",
            Box::new(|c| {
                // SAFETY: called with a live instance; the arrays hold the lengths passed.
                unsafe { fmi3SetClock(c, [vr::TICK].as_ptr(), 1, [1u8].as_ptr()) }
            }),
        ),
    ];
    for (name, why, call) in calls {
        let f = stepped(1, 0.1);
        assert_eq!(call(f.c), Error, "{name}");
        f.log.expect(Error, &[name, why]);
    }
}

// ----- arguments and types --------------------------------------------------------------------------------

#[test]
fn null_arrays_and_n_values_mismatch() {
    let f = stepped(1, 0.1);
    let mut v = [0.0];
    // SAFETY: `f.c` is the live instance `f` owns; the NULL arrays are what is under test (refused before any
    // read or write), the others hold the lengths passed.
    unsafe {
        assert_eq!(fmi3GetFloat64(f.c, null(), 1, v.as_mut_ptr(), 1), Error);
        assert_eq!(fmi3SetFloat64(f.c, [vr::U].as_ptr(), 1, null(), 1), Error);
        // nValues must equal nValueReferences: every variable is a scalar.
        assert_eq!(fmi3GetFloat64(f.c, [vr::U].as_ptr(), 1, v.as_mut_ptr(), 0), Error);
    }
    f.log.expect(Error, &["fmi3GetFloat64", "nValues = 0 but nValueReferences = 1"]);
    let f = stepped(1, 0.1);
    // SAFETY: as above; nvr = 0 with NULL arrays is a legal empty call.
    assert_eq!(unsafe { fmi3GetFloat64(f.c, null(), 0, null_mut(), 0) }, OK);
}

#[test]
fn each_table_type_has_its_fmi3_functions() {
    let f = stepped(2, 0.1);
    // Integer -> Int32, Enumeration -> Int64, Boolean -> Boolean (C bool).
    assert_eq!(f.get_int32(&[vr::COUNT, vr::N_SUB]), (OK, vec![2, 1]));
    assert_eq!(f.get_int64(&[vr::MODE]), (OK, vec![1]));
    assert_eq!(f.get_boolean(&[vr::ENABLED, vr::FLAG]), (OK, vec![1, 0]));
    // The other function of the pair refuses the variable.
    assert_eq!(f.get_int32(&[vr::MODE]).0, Error);
    f.log.expect(Error, &["fmi3GetInt32", "unknown value reference 7"]);
    let f = stepped(1, 0.1);
    assert_eq!(f.get_int64(&[vr::COUNT]).0, Error);
    f.log.expect(Error, &["fmi3GetInt64", "unknown value reference 5"]);
    // A Boolean set with any non-zero byte is true.
    let f = stepped(1, 0.1);
    assert_eq!(f.set_boolean(&[vr::ENABLED, vr::FLAG], &[0, 0x80]), OK);
    assert_eq!(f.get_boolean(&[vr::ENABLED, vr::FLAG]), (OK, vec![0, 1]));
}

#[test]
fn types_without_variables_accept_only_the_empty_call() {
    let f = stepped(1, 0.1);
    // SAFETY: `f.c` is the live instance `f` owns; nvr = 0 with NULL arrays is a legal empty call.
    unsafe {
        assert_eq!(fmi3GetFloat32(f.c, null(), 0, null_mut(), 0), OK);
        assert_eq!(fmi3GetString(f.c, null(), 0, null_mut(), 0), OK);
    }
    type Call = Box<dyn Fn(fmi3Instance) -> fmi3Status>;
    let calls: [(&str, Call); 3] = [
        (
            "no Float32 variables",
            Box::new(|c| {
                // SAFETY: called with a live instance; the arrays hold the lengths passed.
                unsafe { fmi3GetFloat32(c, [vr::U].as_ptr(), 1, [0f32].as_mut_ptr(), 1) }
            }),
        ),
        // SAFETY: as above.
        ("no UInt16 variables", Box::new(|c| unsafe { fmi3SetUInt16(c, [vr::COUNT].as_ptr(), 1, [3u16].as_ptr(), 1) })),
        (
            "no Binary variables",
            Box::new(|c| {
                // SAFETY: called with a live instance; the arrays hold the lengths passed.
                unsafe { fmi3GetBinary(c, [vr::U].as_ptr(), 1, [0usize].as_mut_ptr(), [null::<u8>()].as_mut_ptr(), 1) }
            }),
        ),
    ];
    for (why, call) in calls {
        let f = stepped(1, 0.1);
        assert_eq!(call(f.c), Error, "{why}");
        f.log.expect(Error, &[why]);
    }
}

#[test]
fn what_may_be_set_when() {
    let f = Fmu3::new(BASIC_GUID);
    assert_eq!(f.set_float64(&[vr::GAIN, vr::OFFSET, vr::U], &[3.0, 1.0, 2.0]), OK);
    assert_eq!(f.set_int64(&[vr::MODE], &[2]), OK);
    assert_eq!(f.enter(0.0, None), OK);
    assert_eq!(f.set_float64(&[vr::OFFSET], &[1.5]), OK);
    assert_eq!(f.exit(), OK);
    assert_eq!(f.set_float64(&[vr::GAIN, vr::U], &[4.0, 1.0]), OK);
    assert_eq!(f.set_int32(&[vr::N_SUB], &[3]), OK);
    assert_eq!(f.set_float64(&[vr::OFFSET], &[2.0]), Error);
    f.log.expect(Error, &["fmi3SetFloat64", "'offset'", "cannot be set in state StepMode"]);
    let f = stepped(1, 0.1);
    assert_eq!(f.set_float64(&[vr::Y], &[1.0]), Error);
    f.log.expect(Error, &["'y'", "cannot be set"]);
}

#[test]
fn out_of_range_non_items_and_non_finite_are_rejected() {
    type Set = Box<dyn Fn(&Fmu3) -> fmi3Status>;
    let cases: [(&str, Set); 4] = [
        ("outside [-100, 100]", Box::new(|f| f.set_float64(&[vr::OFFSET], &[101.0]))),
        ("not finite", Box::new(|f| f.set_float64(&[vr::U], &[f64::NAN]))),
        ("is not an item of Mode", Box::new(|f| f.set_int64(&[vr::MODE], &[3]))),
        ("is not a 32-bit integer", Box::new(|f| f.set_int64(&[vr::MODE], &[1 << 40]))),
    ];
    for (why, set) in cases {
        let f = Fmu3::new(BASIC_GUID);
        assert_eq!(set(&f), Error, "{why}");
        f.log.expect(Error, &[why]);
    }
}

// ----- FMU state and reset --------------------------------------------------------------------------------

#[test]
fn fmu_state_round_trip_and_serialization() {
    let f = stepped(2, 0.1);
    let (s, mut state) = f.get_state();
    assert_eq!(s, OK);
    let (s, bytes) = f.serialize(state);
    assert_eq!(s, OK);
    assert_eq!(f.step(0.2, 0.1), OK);
    let x3 = f.float64(vr::X);
    assert_eq!(f.set_state(state), OK);
    assert_eq!(f.step(0.2, 0.1), OK);
    assert_eq!(f.float64(vr::X).to_bits(), x3.to_bits());
    let (s, mut back) = f.deserialize(&bytes);
    assert_eq!(s, OK);
    assert_eq!(f.set_state(back), OK);
    assert_eq!(f.step(0.2, 0.1), OK);
    assert_eq!(f.float64(vr::X).to_bits(), x3.to_bits());
    assert_eq!(f.free_state(&mut state), OK);
    assert_eq!(f.free_state(&mut back), OK);
    assert!(state.is_null() && back.is_null());
    // A Co-Simulation state (Step Mode) is no state of a Scheduled Execution instance.
    let se = scheduled();
    let (s, _) = se.deserialize(&bytes);
    assert_eq!(s, Error);
    se.log.expect(Error, &["fmi3DeserializeFMUState", "impossible clock"]);
    // Corrupt bytes are refused.
    let f = stepped(1, 0.1);
    let mut bad = bytes.clone();
    let last = bad.len() - 2;
    bad[last] ^= 1;
    assert_eq!(f.deserialize(&bad).0, Error);
    f.log.expect(Error, &["fmi3DeserializeFMUState", "checksum"]);
}

#[test]
fn reset_restores_the_instantiated_model() {
    let f = stepped(3, 0.1);
    assert_eq!(f.reset(), OK);
    assert_eq!(f.enter(0.0, None), OK);
    assert_eq!(f.get_float64(&[vr::X, vr::U]), (OK, vec![0.0, 0.0]));
}

#[test]
fn debug_logging_traces_calls_with_fmi3_names() {
    let f = stepped(0, 0.1);
    assert_eq!(f.debug_logging(true, &["logCalls"]), OK);
    assert_eq!(f.step(0.0, 0.1), OK);
    assert_eq!(f.log.count("fmi3DoStep"), 1);
    assert_eq!(f.debug_logging(true, &["noSuchCategory"]), Error);
    f.log.expect(Error, &["fmi3SetDebugLogging", "unknown log category 'noSuchCategory'"]);
}

// ----- Scheduled Execution ------------------------------------------------------------------------------

#[test]
fn scheduled_execution_state_machine() {
    // Clock Activation Mode after initialisation: activations, not steps.
    let se = scheduled();
    assert_eq!(se.step(0.0, 0.1), Error);
    se.log.expect(Error, &["fmi3DoStep", "state ClockActivationMode"]);
    let f = stepped(1, 0.1);
    assert_eq!(f.activate(vr::TICK, 0.1), Error);
    f.log.expect(Error, &["fmi3ActivateModelPartition", "state StepMode", "allowed in ClockActivationMode"]);
    let se = Fmu3::of(&Options3 { kind: Kind::ScheduledExecution, ..Options3::new(BASIC_GUID) });
    assert_eq!(se.activate(vr::TICK, 0.0), Error);
    se.log.expect(Error, &["fmi3ActivateModelPartition", "state Instantiated"]);
    // A clock reference that is not the input clock, and activation times that do not increase.
    let se = scheduled();
    assert_eq!(se.activate(vr::U, 0.0), Error);
    se.log.expect(Error, &["clockReference 2 is not the input clock 'tick' (100)"]);
    let se = scheduled();
    assert_eq!(se.activate(vr::TICK, 0.0), OK);
    assert_eq!(se.activate(vr::TICK, 0.0), Error);
    se.log.expect(Error, &["activationTime 0", "after the last activation at 0"]);
    let se = Fmu3::of(&Options3 { kind: Kind::ScheduledExecution, ..Options3::new(BASIC_GUID) });
    assert_eq!(se.enter(1.0, None), OK);
    assert_eq!(se.exit(), OK);
    assert_eq!(se.activate(vr::TICK, 0.5), Error);
    se.log.expect(Error, &["activationTime 0.5", "at or after the start time 1"]);
    // Terminate and reset as in Co-Simulation.
    let se = scheduled();
    assert_eq!(se.terminate(), OK);
    assert_eq!(se.activate(vr::TICK, 0.0), Error);
    se.log.expect(Error, &["state Terminated"]);
    assert_eq!(se.reset(), OK);
}

#[test]
fn the_clock_interval_is_constant() {
    let se = scheduled();
    let mut iv = [0.0];
    let mut q = [fmi3IntervalQualifier::NotYetKnown];
    // SAFETY: `se.c` is the live instance `se` owns; the arrays hold one element each.
    assert_eq!(unsafe { fmi3GetIntervalDecimal(se.c, [vr::TICK].as_ptr(), 1, iv.as_mut_ptr(), q.as_mut_ptr()) }, OK);
    assert_eq!((iv[0], q[0]), (0.1, fmi3IntervalQualifier::Unchanged));
    // SAFETY: as above.
    assert_eq!(unsafe { fmi3GetIntervalDecimal(se.c, [vr::U].as_ptr(), 1, iv.as_mut_ptr(), q.as_mut_ptr()) }, Error);
    se.log.expect(Error, &["value reference 2 is not a clock"]);
}

#[test]
fn an_activation_computes_what_a_step_of_the_interval_does() {
    let cs = Fmu3::initialized(BASIC_GUID, Kind::CoSimulation, 0.0);
    let se = scheduled();
    let outs = [vr::X, vr::Y, vr::SQRT_U];
    for k in 0..50 {
        let t = k as f64 * 0.1;
        let u = 1.0 + (k as f64 * 0.3).sin();
        for f in [&cs, &se] {
            assert_eq!(f.set_float64(&[vr::U], &[u]), OK);
        }
        assert_eq!(cs.step(t, 0.1), OK);
        assert_eq!(se.activate(vr::TICK, t), OK);
        let (a, b) = (cs.get_float64(&outs), se.get_float64(&outs));
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!((a.0, bits(&a.1)), (b.0, bits(&b.1)), "tick {k}");
        assert_eq!(cs.get_int32(&[vr::COUNT]), se.get_int32(&[vr::COUNT]));
    }
    assert!(se.log.entries().is_empty(), "{:?}", se.log.entries());
}
