//! `export_fmi3!`: the 79 FMI 3.0 functions of one model type (every symbol FMI 3.0 requires), emitted by
//! `export_fmu!` next to the FMI 2.0 ones, plus `fmi_export_model_description3` and
//! `fmi_export_documentation3` for `harness package`. Each shim forwards to [`crate::abi3`].

/// A function these FMUs do not implement: fmi3Error and a message (after the state check). Expands
/// inside `export_fmi3!`, where `M` is the model type.
#[doc(hidden)]
#[macro_export]
macro_rules! __fmi3_unsupported {
    ($name:ident, $func:ident, ($($arg:ident: $ty:ty),*)) => {
        #[no_mangle]
        pub unsafe extern "C" fn $name(c: $crate::types::fmi3Instance, $($arg: $ty),*) -> $crate::types::fmi3Status {
            $(let _ = $arg;)*
            // SAFETY: the caller keeps the FMI 3.0 contract, which covers abi3::unsupported's.
            unsafe { $crate::abi3::unsupported::<M>(c, $crate::state::v3::$func) }
        }
    };
}

/// Get or set of a type the models have no variables of: only the empty call succeeds (inside
/// `export_fmi3!`).
#[doc(hidden)]
#[macro_export]
macro_rules! __fmi3_none_of {
    ($name:ident, $func:ident, $ty:literal, $vt:ty) => {
        #[no_mangle]
        pub unsafe extern "C" fn $name(
            c: $crate::types::fmi3Instance,
            vr: *const u32,
            nvr: usize,
            v: $vt,
            nv: usize,
        ) -> $crate::types::fmi3Status {
            // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::none_of's.
            unsafe { $crate::abi3::none_of::<M>(c, $crate::state::v3::$func, $ty, vr, nvr, nv, !v.is_null()) }
        }
    };
}

/// Emits the FMI 3.0 functions for `$model` (called by [`crate::export_fmu!`]).
#[doc(hidden)]
#[macro_export]
macro_rules! export_fmi3 {
    ($model:ty) => {
        mod __fmi3_exports {
            #![allow(non_snake_case, clippy::missing_safety_doc, clippy::too_many_arguments)]
            use super::*;
            use std::os::raw::c_char;
            use $crate::abi3;
            use $crate::state::v3;
            use $crate::types::*;
            type M = $model;
            type Vr = *const fmi3ValueReference;

            #[no_mangle]
            pub extern "C" fn fmi3GetVersion() -> *const c_char {
                abi3::get_version()
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SetDebugLogging(
                c: fmi3Instance,
                on: fmi3Boolean,
                n: usize,
                cats: *const fmi3String,
            ) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::set_debug_logging's.
                unsafe { abi3::set_debug_logging::<M>(c, on, n, cats) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3InstantiateModelExchange(
                name: fmi3String,
                _token: fmi3String,
                _res: fmi3String,
                _visible: fmi3Boolean,
                logging: fmi3Boolean,
                env: fmi3InstanceEnvironment,
                log: fmi3LogMessageCallback,
            ) -> fmi3Instance {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::instantiate_model_exchange's.
                unsafe { abi3::instantiate_model_exchange::<M>(name, logging, env, log) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3InstantiateCoSimulation(
                name: fmi3String,
                token: fmi3String,
                res: fmi3String,
                visible: fmi3Boolean,
                logging: fmi3Boolean,
                event_mode_used: fmi3Boolean,
                early_return_allowed: fmi3Boolean,
                required: Vr,
                n_required: usize,
                env: fmi3InstanceEnvironment,
                log: fmi3LogMessageCallback,
                update: fmi3IntermediateUpdateCallback,
            ) -> fmi3Instance {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::instantiate_co_simulation's.
                unsafe {
                    abi3::instantiate_co_simulation::<M>(
                        name,
                        token,
                        res,
                        visible,
                        logging,
                        event_mode_used,
                        early_return_allowed,
                        required,
                        n_required,
                        env,
                        log,
                        update,
                    )
                }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3InstantiateScheduledExecution(
                name: fmi3String,
                token: fmi3String,
                res: fmi3String,
                visible: fmi3Boolean,
                logging: fmi3Boolean,
                env: fmi3InstanceEnvironment,
                log: fmi3LogMessageCallback,
                clock_update: fmi3ClockUpdateCallback,
                lock: fmi3LockPreemptionCallback,
                unlock: fmi3UnlockPreemptionCallback,
            ) -> fmi3Instance {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is
                // abi3::instantiate_scheduled_execution's.
                unsafe {
                    abi3::instantiate_scheduled_execution::<M>(
                        name,
                        token,
                        res,
                        visible,
                        logging,
                        env,
                        log,
                        clock_update,
                        lock,
                        unlock,
                    )
                }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3FreeInstance(c: fmi3Instance) {
                // SAFETY: an instance of this library's fmi3Instantiate* is an FMI 2.0 component of the
                // same layout (abi3's module contract), as abi::free_instance requires.
                unsafe { $crate::abi::free_instance::<M>(c) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3EnterInitializationMode(
                c: fmi3Instance,
                tol_def: fmi3Boolean,
                tol: f64,
                t0: f64,
                stop_def: fmi3Boolean,
                stop: f64,
            ) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::enter_initialization_mode's.
                unsafe { abi3::enter_initialization_mode::<M>(c, tol_def, tol, t0, stop_def, stop) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3ExitInitializationMode(c: fmi3Instance) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::exit_initialization_mode's.
                unsafe { abi3::exit_initialization_mode::<M>(c) }
            }
            $crate::__fmi3_unsupported!(fmi3EnterEventMode, ENTER_EVENT_MODE, ());
            #[no_mangle]
            pub unsafe extern "C" fn fmi3Terminate(c: fmi3Instance) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::terminate's.
                unsafe { abi3::terminate::<M>(c) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3Reset(c: fmi3Instance) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::reset's.
                unsafe { abi3::reset::<M>(c) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3GetFloat64(c: fmi3Instance, vr: Vr, nvr: usize, v: *mut f64, nv: usize) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::get_float64's.
                unsafe { abi3::get_float64::<M>(c, vr, nvr, v, nv) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SetFloat64(c: fmi3Instance, vr: Vr, nvr: usize, v: *const f64, nv: usize) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::set_float64's.
                unsafe { abi3::set_float64::<M>(c, vr, nvr, v, nv) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3GetInt32(c: fmi3Instance, vr: Vr, nvr: usize, v: *mut i32, nv: usize) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::get_int32's.
                unsafe { abi3::get_int32::<M>(c, vr, nvr, v, nv) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SetInt32(c: fmi3Instance, vr: Vr, nvr: usize, v: *const i32, nv: usize) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::set_int32's.
                unsafe { abi3::set_int32::<M>(c, vr, nvr, v, nv) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3GetInt64(c: fmi3Instance, vr: Vr, nvr: usize, v: *mut i64, nv: usize) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::get_int64's.
                unsafe { abi3::get_int64::<M>(c, vr, nvr, v, nv) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SetInt64(c: fmi3Instance, vr: Vr, nvr: usize, v: *const i64, nv: usize) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::set_int64's.
                unsafe { abi3::set_int64::<M>(c, vr, nvr, v, nv) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3GetBoolean(c: fmi3Instance, vr: Vr, nvr: usize, v: *mut fmi3Boolean, nv: usize) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::get_boolean's.
                unsafe { abi3::get_boolean::<M>(c, vr, nvr, v, nv) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SetBoolean(
                c: fmi3Instance,
                vr: Vr,
                nvr: usize,
                v: *const fmi3Boolean,
                nv: usize,
            ) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::set_boolean's.
                unsafe { abi3::set_boolean::<M>(c, vr, nvr, v, nv) }
            }
            $crate::__fmi3_none_of!(fmi3GetFloat32, GET_FLOAT32, "Float32", *mut f32);
            $crate::__fmi3_none_of!(fmi3GetInt8, GET_INT8, "Int8", *mut i8);
            $crate::__fmi3_none_of!(fmi3GetUInt8, GET_UINT8, "UInt8", *mut u8);
            $crate::__fmi3_none_of!(fmi3GetInt16, GET_INT16, "Int16", *mut i16);
            $crate::__fmi3_none_of!(fmi3GetUInt16, GET_UINT16, "UInt16", *mut u16);
            $crate::__fmi3_none_of!(fmi3GetUInt32, GET_UINT32, "UInt32", *mut u32);
            $crate::__fmi3_none_of!(fmi3GetUInt64, GET_UINT64, "UInt64", *mut u64);
            $crate::__fmi3_none_of!(fmi3GetString, GET_STRING, "String", *mut fmi3String);
            $crate::__fmi3_none_of!(fmi3SetFloat32, SET_FLOAT32, "Float32", *const f32);
            $crate::__fmi3_none_of!(fmi3SetInt8, SET_INT8, "Int8", *const i8);
            $crate::__fmi3_none_of!(fmi3SetUInt8, SET_UINT8, "UInt8", *const u8);
            $crate::__fmi3_none_of!(fmi3SetInt16, SET_INT16, "Int16", *const i16);
            $crate::__fmi3_none_of!(fmi3SetUInt16, SET_UINT16, "UInt16", *const u16);
            $crate::__fmi3_none_of!(fmi3SetUInt32, SET_UINT32, "UInt32", *const u32);
            $crate::__fmi3_none_of!(fmi3SetUInt64, SET_UINT64, "UInt64", *const u64);
            $crate::__fmi3_none_of!(fmi3SetString, SET_STRING, "String", *const fmi3String);
            #[no_mangle]
            pub unsafe extern "C" fn fmi3GetBinary(
                c: fmi3Instance,
                vr: Vr,
                nvr: usize,
                sizes: *mut usize,
                v: *mut fmi3Binary,
                nv: usize,
            ) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which covers abi3::none_of's.
                unsafe { abi3::none_of::<M>(c, v3::GET_BINARY, "Binary", vr, nvr, nv, !(v.is_null() || sizes.is_null())) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SetBinary(
                c: fmi3Instance,
                vr: Vr,
                nvr: usize,
                sizes: *const usize,
                v: *const fmi3Binary,
                nv: usize,
            ) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which covers abi3::none_of's.
                unsafe { abi3::none_of::<M>(c, v3::SET_BINARY, "Binary", vr, nvr, nv, !(v.is_null() || sizes.is_null())) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3GetClock(c: fmi3Instance, _vr: Vr, _nvr: usize, _v: *mut fmi3Clock) -> fmi3Status {
                let why = "this FMU has no output clocks";
                // SAFETY: the caller keeps the FMI 3.0 contract, which covers abi3::refuse's.
                unsafe { abi3::refuse::<M>(c, v3::GET_CLOCK, why) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SetClock(c: fmi3Instance, _vr: Vr, _nvr: usize, _v: *const fmi3Clock) -> fmi3Status {
                let why = "not used: the input clock of Scheduled Execution ticks through fmi3ActivateModelPartition";
                // SAFETY: the caller keeps the FMI 3.0 contract, which covers abi3::refuse's.
                unsafe { abi3::refuse::<M>(c, v3::SET_CLOCK, why) }
            }
            $crate::__fmi3_unsupported!(fmi3GetNumberOfVariableDependencies, GET_NUMBER_OF_VARIABLE_DEPENDENCIES, (_vr: fmi3ValueReference, _n: *mut usize));
            $crate::__fmi3_unsupported!(fmi3GetVariableDependencies, GET_VARIABLE_DEPENDENCIES, (_dep: fmi3ValueReference, _ei: *mut usize, _ind: *mut fmi3ValueReference, _eii: *mut usize, _kinds: *mut i32, _n: usize));
            #[no_mangle]
            pub unsafe extern "C" fn fmi3GetFMUState(c: fmi3Instance, s: *mut fmi3FMUState) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::get_fmu_state's.
                unsafe { abi3::get_fmu_state::<M>(c, s) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SetFMUState(c: fmi3Instance, s: fmi3FMUState) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::set_fmu_state's.
                unsafe { abi3::set_fmu_state::<M>(c, s) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3FreeFMUState(c: fmi3Instance, s: *mut fmi3FMUState) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::free_fmu_state's.
                unsafe { abi3::free_fmu_state::<M>(c, s) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SerializedFMUStateSize(c: fmi3Instance, s: fmi3FMUState, size: *mut usize) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::serialized_fmu_state_size's.
                unsafe { abi3::serialized_fmu_state_size::<M>(c, s, size) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SerializeFMUState(
                c: fmi3Instance,
                s: fmi3FMUState,
                buf: *mut fmi3Byte,
                size: usize,
            ) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::serialize_fmu_state's.
                unsafe { abi3::serialize_fmu_state::<M>(c, s, buf, size) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3DeserializeFMUState(
                c: fmi3Instance,
                buf: *const fmi3Byte,
                size: usize,
                s: *mut fmi3FMUState,
            ) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::deserialize_fmu_state's.
                unsafe { abi3::deserialize_fmu_state::<M>(c, buf, size, s) }
            }
            $crate::__fmi3_unsupported!(fmi3GetDirectionalDerivative, GET_DIRECTIONAL_DERIVATIVE, (_u: Vr, _nu: usize, _k: Vr, _nk: usize, _seed: *const f64, _ns: usize, _sens: *mut f64, _nsens: usize));
            $crate::__fmi3_unsupported!(fmi3GetAdjointDerivative, GET_ADJOINT_DERIVATIVE, (_u: Vr, _nu: usize, _k: Vr, _nk: usize, _seed: *const f64, _ns: usize, _sens: *mut f64, _nsens: usize));
            $crate::__fmi3_unsupported!(fmi3EnterConfigurationMode, ENTER_CONFIGURATION_MODE, ());
            $crate::__fmi3_unsupported!(fmi3ExitConfigurationMode, EXIT_CONFIGURATION_MODE, ());
            #[no_mangle]
            pub unsafe extern "C" fn fmi3GetIntervalDecimal(
                c: fmi3Instance,
                vr: Vr,
                nvr: usize,
                intervals: *mut f64,
                qualifiers: *mut fmi3IntervalQualifier,
            ) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::get_interval_decimal's.
                unsafe { abi3::get_interval_decimal::<M>(c, vr, nvr, intervals, qualifiers) }
            }
            $crate::__fmi3_unsupported!(fmi3GetIntervalFraction, GET_INTERVAL_FRACTION, (_vr: Vr, _n: usize, _counter: *mut u64, _r: *mut u64, _q: *mut fmi3IntervalQualifier));
            $crate::__fmi3_unsupported!(fmi3GetShiftDecimal, GET_SHIFT_DECIMAL, (_vr: Vr, _n: usize, _s: *mut f64));
            $crate::__fmi3_unsupported!(fmi3GetShiftFraction, GET_SHIFT_FRACTION, (_vr: Vr, _n: usize, _counter: *mut u64, _r: *mut u64));
            $crate::__fmi3_unsupported!(fmi3SetIntervalDecimal, SET_INTERVAL_DECIMAL, (_vr: Vr, _n: usize, _i: *const f64));
            $crate::__fmi3_unsupported!(fmi3SetIntervalFraction, SET_INTERVAL_FRACTION, (_vr: Vr, _n: usize, _counter: *const u64, _r: *const u64));
            $crate::__fmi3_unsupported!(fmi3SetShiftDecimal, SET_SHIFT_DECIMAL, (_vr: Vr, _n: usize, _s: *const f64));
            $crate::__fmi3_unsupported!(fmi3SetShiftFraction, SET_SHIFT_FRACTION, (_vr: Vr, _n: usize, _counter: *const u64, _r: *const u64));
            $crate::__fmi3_unsupported!(fmi3EvaluateDiscreteStates, EVALUATE_DISCRETE_STATES, ());
            $crate::__fmi3_unsupported!(fmi3UpdateDiscreteStates, UPDATE_DISCRETE_STATES, (_a: *mut fmi3Boolean, _b: *mut fmi3Boolean, _d: *mut fmi3Boolean, _e: *mut fmi3Boolean, _f: *mut fmi3Boolean, _t: *mut f64));
            $crate::__fmi3_unsupported!(fmi3EnterContinuousTimeMode, ENTER_CONTINUOUS_TIME_MODE, ());
            $crate::__fmi3_unsupported!(fmi3CompletedIntegratorStep, COMPLETED_INTEGRATOR_STEP, (_n: fmi3Boolean, _e: *mut fmi3Boolean, _t: *mut fmi3Boolean));
            $crate::__fmi3_unsupported!(fmi3SetTime, SET_TIME, (_t: f64));
            $crate::__fmi3_unsupported!(fmi3SetContinuousStates, SET_CONTINUOUS_STATES, (_x: *const f64, _n: usize));
            $crate::__fmi3_unsupported!(fmi3GetContinuousStateDerivatives, GET_CONTINUOUS_STATE_DERIVATIVES, (_x: *mut f64, _n: usize));
            $crate::__fmi3_unsupported!(fmi3GetEventIndicators, GET_EVENT_INDICATORS, (_x: *mut f64, _n: usize));
            $crate::__fmi3_unsupported!(fmi3GetContinuousStates, GET_CONTINUOUS_STATES, (_x: *mut f64, _n: usize));
            $crate::__fmi3_unsupported!(fmi3GetNominalsOfContinuousStates, GET_NOMINALS_OF_CONTINUOUS_STATES, (_x: *mut f64, _n: usize));
            $crate::__fmi3_unsupported!(fmi3GetNumberOfEventIndicators, GET_NUMBER_OF_EVENT_INDICATORS, (_n: *mut usize));
            $crate::__fmi3_unsupported!(fmi3GetNumberOfContinuousStates, GET_NUMBER_OF_CONTINUOUS_STATES, (_n: *mut usize));
            $crate::__fmi3_unsupported!(fmi3EnterStepMode, ENTER_STEP_MODE, ());
            $crate::__fmi3_unsupported!(fmi3GetOutputDerivatives, GET_OUTPUT_DERIVATIVES, (_vr: Vr, _n: usize, _o: *const i32, _v: *mut f64, _nv: usize));
            #[no_mangle]
            pub unsafe extern "C" fn fmi3DoStep(
                c: fmi3Instance,
                t: f64,
                h: f64,
                no_prior: fmi3Boolean,
                event: *mut fmi3Boolean,
                terminate: *mut fmi3Boolean,
                early: *mut fmi3Boolean,
                last: *mut f64,
            ) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::do_step's.
                unsafe { abi3::do_step::<M>(c, t, h, no_prior, event, terminate, early, last) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3ActivateModelPartition(c: fmi3Instance, clock: fmi3ValueReference, t: f64) -> fmi3Status {
                // SAFETY: the caller keeps the FMI 3.0 contract, which is abi3::activate_model_partition's.
                unsafe { abi3::activate_model_partition::<M>(c, clock, t) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi_export_model_description3(
                interface: i32,
                overrides: *const c_char,
                buf: *mut c_char,
                len: usize,
            ) -> isize {
                // SAFETY: the caller keeps abi3::model_description_into's contract.
                unsafe { abi3::model_description_into::<M>(interface, overrides, buf, len) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi_export_documentation3(interface: i32, buf: *mut c_char, len: usize) -> isize {
                // SAFETY: the caller keeps abi3::documentation_into's contract.
                unsafe { abi3::documentation_into::<M>(interface, buf, len) }
            }
        }
    };
}
