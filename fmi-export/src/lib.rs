//! FMI 2.0 Co-Simulation export layer shared by every FMU of this workspace (after Reference-FMUs: one
//! wrapper for all models, the state machine as data, a model is physics plus its variable table).
//!
//! A model implements [`Model`] in plain safe Rust and calls [`export_fmu!`] once in its cdylib crate.
//! Unsafe code lives in [`abi`] and the macro's shims, plus [`model::PlainReals::new_unchecked`] (called
//! by [`plain_reals!`] only) and [`check_plain_reals`]'s field reads: a model needs none.
pub mod abi;
pub mod abi3;
mod exports3;
pub mod model;
pub mod state;
pub mod types;
pub mod xml;
pub mod xml3;

pub use model::{
    apply_table_starts, Causality, EnumType, InputClock, Model, ModelError, ModelInfo, ModelResult, PlainReals, Unit,
    VarType, Variability, Variable,
};

/// The status a model returns with an error (subset of fmi2Status a model may choose).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Status {
    Ok,
    Warning,
    Discard,
    Error,
    Fatal,
}

/// The unit definitions most models here use.
pub mod units {
    use crate::Unit;
    pub const S: Unit = Unit::new("s", 0, 0, 1, 0, 1.0);
    pub const HZ: Unit = Unit::new("Hz", 0, 0, -1, 0, 1.0);
    pub const PER_S: Unit = Unit::new("1/s", 0, 0, -1, 0, 1.0);
    pub const V: Unit = Unit::new("V", 1, 2, -3, -1, 1.0);
    pub const PER_V: Unit = Unit::new("1/V", -1, -2, 3, 1, 1.0);
    pub const V_PER_S: Unit = Unit::new("V/s", 1, 2, -4, -1, 1.0);
    pub const UM: Unit = Unit::new("um", 0, 1, 0, 0, 1e-6);
    pub const NM: Unit = Unit::new("nm", 0, 1, 0, 0, 1e-9);
    pub const UM_PER_S: Unit = Unit::new("um/s", 0, 1, -1, 0, 1e-6);
    pub const UM_PER_VS: Unit = Unit::new("um/(V.s)", -1, -1, 2, 1, 1e-6);
    pub const KG: Unit = Unit::new("kg", 1, 0, 0, 0, 1.0);
    pub const RAD_PER_S: Unit = Unit::new("rad/s", 0, 0, -1, 0, 1.0);
}

/// Checks a model's [`Model::PLAIN_REALS`] against its `get_real`/`set_real`, as the hot path relies
/// on: every entry is accepted (a plain input or output of the table), and after initialisation and
/// after a step, for each of them the field holds exactly what `get_real` returns, and for each input
/// `set_real` changes exactly that field (the whole model, serialised, equals a plain store). Returns
/// every problem found; an FMU crate's tests assert it is empty.
pub fn check_plain_reals<M: Model>(step: f64) -> Vec<String> {
    let (set, get, mut problems) = abi::plain_tables::<M>();
    let mut m = match M::instantiate(None) {
        Ok(m) => m,
        Err(e) => return vec![format!("instantiate: {}", e.message)],
    };
    if let Err(e) = m.initialize(0.0) {
        return vec![format!("initialize: {}", e.message)];
    }
    let json = |m: &M| serde_json::to_string(m).unwrap_or_default();
    for phase in ["after initialisation", "after a step"] {
        for (vr, &off) in get.iter().enumerate().filter(|(_, &o)| o != abi::NO_SLOT) {
            let vr = vr as u32;
            // SAFETY: `off` is an entry of plain_tables (filtered for NO_SLOT above), i.e. of M::PLAIN_REALS.
            let (field, value) = (unsafe { abi::plain_read(&m, off) }, m.get_real(vr));
            if field.to_bits() != value.to_bits() {
                problems.push(format!("{phase}: vr {vr}: field {field} but get_real {value}"));
            }
            if set.get(vr as usize) == Some(&off) {
                let v = value + 0.125;
                let mut by_call = m.clone();
                let mut by_store = m.clone();
                if let Err(e) = by_call.set_real(vr, v) {
                    problems.push(format!("{phase}: vr {vr}: set_real failed: {}", e.message));
                }
                // SAFETY: as above, `off` is an offset of M::PLAIN_REALS.
                unsafe { abi::plain_write(&mut by_store, off, v) };
                if json(&by_call) != json(&by_store) {
                    problems.push(format!("{phase}: vr {vr}: set_real is not a plain store"));
                }
            }
        }
        if let Err(e) = m.do_step(0.0, step) {
            problems.push(format!("do_step: {}", e.message));
            break;
        }
    }
    problems
}

/// Emits the 34 FMI 2.0 functions (25 common, 9 co-simulation) for one model type, plus
/// `fmi_export_model_description` and `fmi_export_documentation` used by `harness package`, and the 75
/// FMI 3.0 functions ([`export_fmi3!`]): FMI 2.0 and 3.0 name every function differently, so one library
/// is the binary of both FMUs.
#[macro_export]
macro_rules! export_fmu {
    ($model:ty) => {
        mod __fmi2_exports {
            #![allow(non_snake_case, clippy::missing_safety_doc)]
            use super::*;
            use std::os::raw::c_char;
            use $crate::abi;
            use $crate::state as st;
            use $crate::types::*;
            type M = $model;

            #[no_mangle]
            pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
                abi::get_types_platform()
            }
            #[no_mangle]
            pub extern "C" fn fmi2GetVersion() -> *const c_char {
                abi::get_version()
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetDebugLogging(
                c: fmi2Component,
                on: fmi2Boolean,
                n: usize,
                cats: *const fmi2String,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::set_debug_logging's (see its # Safety).
                unsafe { abi::set_debug_logging::<M>(c, on, n, cats) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2Instantiate(
                name: fmi2String,
                ty: std::os::raw::c_int,
                guid: fmi2String,
                res: fmi2String,
                f: *const fmi2CallbackFunctions,
                visible: fmi2Boolean,
                logging: fmi2Boolean,
            ) -> fmi2Component {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::instantiate's (see its # Safety).
                unsafe { abi::instantiate::<M>(name, ty, guid, res, f, visible, logging) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2FreeInstance(c: fmi2Component) {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::free_instance's (see its # Safety).
                unsafe { abi::free_instance::<M>(c) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetupExperiment(
                c: fmi2Component,
                tol_def: fmi2Boolean,
                tol: fmi2Real,
                t0: fmi2Real,
                stop_def: fmi2Boolean,
                stop: fmi2Real,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::setup_experiment's (see its # Safety).
                unsafe { abi::setup_experiment::<M>(c, tol_def, tol, t0, stop_def, stop) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2EnterInitializationMode(c: fmi2Component) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::enter_initialization_mode's (see its # Safety).
                unsafe { abi::enter_initialization_mode::<M>(c) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2ExitInitializationMode(c: fmi2Component) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::exit_initialization_mode's (see its # Safety).
                unsafe { abi::exit_initialization_mode::<M>(c) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2Terminate(c: fmi2Component) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::terminate's (see its # Safety).
                unsafe { abi::terminate::<M>(c) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2Reset(c: fmi2Component) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::reset's (see its # Safety).
                unsafe { abi::reset::<M>(c) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetReal(
                c: fmi2Component,
                vr: *const u32,
                n: usize,
                v: *mut f64,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::get_real's (see its # Safety).
                unsafe { abi::get_real::<M>(c, vr, n, v) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetInteger(
                c: fmi2Component,
                vr: *const u32,
                n: usize,
                v: *mut i32,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::get_integer's (see its # Safety).
                unsafe { abi::get_integer::<M>(c, vr, n, v) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetBoolean(
                c: fmi2Component,
                vr: *const u32,
                n: usize,
                v: *mut i32,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::get_boolean's (see its # Safety).
                unsafe { abi::get_boolean::<M>(c, vr, n, v) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetString(
                c: fmi2Component,
                vr: *const u32,
                n: usize,
                v: *mut fmi2String,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::get_string's (see its # Safety).
                unsafe { abi::get_string::<M>(c, vr, n, v) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetReal(
                c: fmi2Component,
                vr: *const u32,
                n: usize,
                v: *const f64,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::set_real's (see its # Safety).
                unsafe { abi::set_real::<M>(c, vr, n, v) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetInteger(
                c: fmi2Component,
                vr: *const u32,
                n: usize,
                v: *const i32,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::set_integer's (see its # Safety).
                unsafe { abi::set_integer::<M>(c, vr, n, v) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetBoolean(
                c: fmi2Component,
                vr: *const u32,
                n: usize,
                v: *const i32,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::set_boolean's (see its # Safety).
                unsafe { abi::set_boolean::<M>(c, vr, n, v) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetString(
                c: fmi2Component,
                vr: *const u32,
                n: usize,
                v: *const fmi2String,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::set_string's (see its # Safety).
                unsafe { abi::set_string::<M>(c, vr, n, v) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetFMUstate(c: fmi2Component, s: *mut fmi2FMUstate) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::get_fmu_state's (see its # Safety).
                unsafe { abi::get_fmu_state::<M>(c, s) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetFMUstate(c: fmi2Component, s: fmi2FMUstate) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::set_fmu_state's (see its # Safety).
                unsafe { abi::set_fmu_state::<M>(c, s) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2FreeFMUstate(c: fmi2Component, s: *mut fmi2FMUstate) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::free_fmu_state's (see its # Safety).
                unsafe { abi::free_fmu_state::<M>(c, s) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
                c: fmi2Component,
                s: fmi2FMUstate,
                size: *mut usize,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::serialized_fmu_state_size's (see its # Safety).
                unsafe { abi::serialized_fmu_state_size::<M>(c, s, size) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SerializeFMUstate(
                c: fmi2Component,
                s: fmi2FMUstate,
                buf: *mut fmi2Byte,
                size: usize,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::serialize_fmu_state's (see its # Safety).
                unsafe { abi::serialize_fmu_state::<M>(c, s, buf, size) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
                c: fmi2Component,
                buf: *const fmi2Byte,
                size: usize,
                s: *mut fmi2FMUstate,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::deserialize_fmu_state's (see its # Safety).
                unsafe { abi::deserialize_fmu_state::<M>(c, buf, size, s) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
                c: fmi2Component,
                _u: *const u32,
                _nu: usize,
                _z: *const u32,
                _nz: usize,
                _dv: *const f64,
                _dz: *mut f64,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::unsupported's (see its # Safety).
                unsafe { abi::unsupported::<M>(c, st::GET_DIRECTIONAL_DERIVATIVE) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
                c: fmi2Component,
                _vr: *const u32,
                _n: usize,
                _order: *const i32,
                _v: *const f64,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::unsupported's (see its # Safety).
                unsafe { abi::unsupported::<M>(c, st::SET_REAL_INPUT_DERIVATIVES) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
                c: fmi2Component,
                _vr: *const u32,
                _n: usize,
                _order: *const i32,
                _v: *mut f64,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::unsupported's (see its # Safety).
                unsafe { abi::unsupported::<M>(c, st::GET_REAL_OUTPUT_DERIVATIVES) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2DoStep(
                c: fmi2Component,
                t: fmi2Real,
                h: fmi2Real,
                no_prior: fmi2Boolean,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::do_step's (see its # Safety).
                unsafe { abi::do_step::<M>(c, t, h, no_prior) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2CancelStep(c: fmi2Component) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::unsupported's (see its # Safety).
                unsafe { abi::unsupported::<M>(c, st::CANCEL_STEP) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetStatus(
                c: fmi2Component,
                k: std::os::raw::c_int,
                v: *mut fmi2Status,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::get_status's (see its # Safety).
                unsafe { abi::get_status::<M>(c, k, v) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetRealStatus(
                c: fmi2Component,
                k: std::os::raw::c_int,
                v: *mut f64,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::get_real_status's (see its # Safety).
                unsafe { abi::get_real_status::<M>(c, k, v) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetIntegerStatus(
                c: fmi2Component,
                _k: std::os::raw::c_int,
                _v: *mut i32,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::unsupported's (see its # Safety).
                unsafe { abi::unsupported::<M>(c, st::GET_INTEGER_STATUS) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetBooleanStatus(
                c: fmi2Component,
                k: std::os::raw::c_int,
                v: *mut i32,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::get_boolean_status's (see its # Safety).
                unsafe { abi::get_boolean_status::<M>(c, k, v) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetStringStatus(
                c: fmi2Component,
                _k: std::os::raw::c_int,
                _v: *mut fmi2String,
            ) -> fmi2Status {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::unsupported's (see its # Safety).
                unsafe { abi::unsupported::<M>(c, st::GET_STRING_STATUS) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi_export_model_description(
                overrides: *const c_char,
                buf: *mut c_char,
                len: usize,
            ) -> isize {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::model_description_into's (see its # Safety).
                unsafe { abi::model_description_into::<M>(overrides, buf, len) }
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi_export_documentation(buf: *mut c_char, len: usize) -> isize {
                // SAFETY: this function's caller keeps the FMI 2.0 contract, which is exactly
                // abi::documentation_into's (see its # Safety).
                unsafe { abi::documentation_into::<M>(buf, len) }
            }
        }
        $crate::export_fmi3!($model);
    };
}
