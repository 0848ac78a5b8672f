//! The FMI 2.0 co-simulation state machine as data (after Reference-FMUs): each function has a mask of the
//! states in which it may be called, checked once at the top of every call.
#![allow(clippy::unusual_byte_groupings)]

pub type StateSet = u32;
pub const INSTANTIATED: StateSet = 1 << 0;
pub const INITIALIZATION_MODE: StateSet = 1 << 1;
pub const STEP_COMPLETE: StateSet = 1 << 2;
pub const STEP_IN_PROGRESS: StateSet = 1 << 3;
pub const STEP_FAILED: StateSet = 1 << 4;
pub const STEP_CANCELED: StateSet = 1 << 5;
pub const TERMINATED: StateSet = 1 << 6;
pub const ERROR: StateSet = 1 << 7;
pub const FATAL: StateSet = 1 << 8;

const ANY_BUT_FATAL: StateSet = INSTANTIATED
    | INITIALIZATION_MODE
    | STEP_COMPLETE
    | STEP_IN_PROGRESS
    | STEP_FAILED
    | STEP_CANCELED
    | TERMINATED
    | ERROR;
const GETTABLE: StateSet = INITIALIZATION_MODE | STEP_COMPLETE | STEP_FAILED | STEP_CANCELED | TERMINATED | ERROR;

/// An FMI function: its name (for messages) and the states that allow it (FMI 2.0 section 4.2.4).
// 16 bytes, so that it travels in two registers: a 24-byte Func (a `&str` inline) was copied to the
// stack at the top of every call, for the panic boundary's and the error paths' sake.
#[derive(Clone, Copy, Debug)]
pub struct Func {
    name: &'static &'static str,
    pub allowed: StateSet,
}

impl Func {
    pub fn name(&self) -> &'static str {
        self.name
    }
}

macro_rules! funcs {
    ($($id:ident = $name:literal : $mask:expr;)*) => {
        $(pub const $id: Func = Func { name: &$name, allowed: $mask };)*
    };
}

funcs! {
    SET_DEBUG_LOGGING = "fmi2SetDebugLogging": ANY_BUT_FATAL;
    FREE_INSTANCE = "fmi2FreeInstance": ANY_BUT_FATAL | FATAL;
    SETUP_EXPERIMENT = "fmi2SetupExperiment": INSTANTIATED;
    ENTER_INITIALIZATION_MODE = "fmi2EnterInitializationMode": INSTANTIATED;
    EXIT_INITIALIZATION_MODE = "fmi2ExitInitializationMode": INITIALIZATION_MODE;
    TERMINATE = "fmi2Terminate": STEP_COMPLETE | STEP_FAILED | STEP_CANCELED | ERROR;
    RESET = "fmi2Reset": ANY_BUT_FATAL;
    GET_REAL = "fmi2GetReal": GETTABLE;
    GET_INTEGER = "fmi2GetInteger": GETTABLE;
    GET_BOOLEAN = "fmi2GetBoolean": GETTABLE;
    GET_STRING = "fmi2GetString": GETTABLE;
    SET_REAL = "fmi2SetReal": INSTANTIATED | INITIALIZATION_MODE | STEP_COMPLETE;
    SET_INTEGER = "fmi2SetInteger": INSTANTIATED | INITIALIZATION_MODE | STEP_COMPLETE;
    SET_BOOLEAN = "fmi2SetBoolean": INSTANTIATED | INITIALIZATION_MODE | STEP_COMPLETE;
    SET_STRING = "fmi2SetString": INSTANTIATED | INITIALIZATION_MODE | STEP_COMPLETE;
    GET_FMU_STATE = "fmi2GetFMUstate": ANY_BUT_FATAL;
    SET_FMU_STATE = "fmi2SetFMUstate": ANY_BUT_FATAL;
    FREE_FMU_STATE = "fmi2FreeFMUstate": ANY_BUT_FATAL;
    SERIALIZED_FMU_STATE_SIZE = "fmi2SerializedFMUstateSize": ANY_BUT_FATAL;
    SERIALIZE_FMU_STATE = "fmi2SerializeFMUstate": ANY_BUT_FATAL;
    DESERIALIZE_FMU_STATE = "fmi2DeSerializeFMUstate": ANY_BUT_FATAL;
    GET_DIRECTIONAL_DERIVATIVE = "fmi2GetDirectionalDerivative": GETTABLE;
    SET_REAL_INPUT_DERIVATIVES = "fmi2SetRealInputDerivatives": INSTANTIATED | INITIALIZATION_MODE | STEP_COMPLETE;
    GET_REAL_OUTPUT_DERIVATIVES = "fmi2GetRealOutputDerivatives": STEP_COMPLETE | STEP_FAILED | STEP_CANCELED | TERMINATED | ERROR;
    DO_STEP = "fmi2DoStep": STEP_COMPLETE;
    CANCEL_STEP = "fmi2CancelStep": STEP_IN_PROGRESS;
    GET_STATUS = "fmi2GetStatus": STEP_COMPLETE | STEP_IN_PROGRESS | STEP_FAILED | TERMINATED;
    GET_REAL_STATUS = "fmi2GetRealStatus": STEP_COMPLETE | STEP_IN_PROGRESS | STEP_FAILED | TERMINATED;
    GET_INTEGER_STATUS = "fmi2GetIntegerStatus": STEP_COMPLETE | STEP_IN_PROGRESS | STEP_FAILED | TERMINATED;
    GET_BOOLEAN_STATUS = "fmi2GetBooleanStatus": STEP_COMPLETE | STEP_IN_PROGRESS | STEP_FAILED | TERMINATED;
    GET_STRING_STATUS = "fmi2GetStringStatus": STEP_COMPLETE | STEP_IN_PROGRESS | STEP_FAILED | TERMINATED;
}

/// Human-readable names of a state set, for "called in state X; allowed in Y" messages.
pub fn describe(set: StateSet) -> String {
    const NAMES: [(StateSet, &str); 9] = [
        (INSTANTIATED, "Instantiated"),
        (INITIALIZATION_MODE, "InitializationMode"),
        (STEP_COMPLETE, "StepComplete"),
        (STEP_IN_PROGRESS, "StepInProgress"),
        (STEP_FAILED, "StepFailed"),
        (STEP_CANCELED, "StepCanceled"),
        (TERMINATED, "Terminated"),
        (ERROR, "Error"),
        (FATAL, "Fatal"),
    ];
    let names: Vec<&str> = NAMES.iter().filter(|(s, _)| set & s != 0).map(|(_, n)| *n).collect();
    names.join("|")
}

/// Clock Activation Mode of FMI 3.0 Scheduled Execution (the other bits are shared with FMI 2.0).
pub const CLOCK_ACTIVATION_MODE: StateSet = 1 << 9;

/// FMI 3.0 (sections 4.2 and 5.2, eventModeUsed = false): the same bits where the meaning is the same.
/// Step Mode is FMI 2.0's stepComplete (between steps: get, set inputs, step), so both layers share the
/// hot get/set path; stepFailed holds after a discarded step. Event, Configuration and Intermediate
/// Update Mode are never entered by these FMUs, so no mask needs them.
pub mod v3 {
    use super::*;
    pub const STEP_MODE: StateSet = STEP_COMPLETE;

    const ANY_BUT_FATAL: StateSet =
        INSTANTIATED | INITIALIZATION_MODE | STEP_MODE | STEP_FAILED | CLOCK_ACTIVATION_MODE | TERMINATED | ERROR;
    const GETTABLE: StateSet =
        INITIALIZATION_MODE | STEP_MODE | STEP_FAILED | CLOCK_ACTIVATION_MODE | TERMINATED | ERROR;
    const SETTABLE: StateSet = INSTANTIATED | INITIALIZATION_MODE | STEP_MODE | CLOCK_ACTIVATION_MODE;
    /// Where the standard allows the functions of Event Mode, Model Exchange and clocks: these FMUs refuse
    /// them there with "not supported", elsewhere as an illegal call.
    const RUNNING: StateSet = INITIALIZATION_MODE | STEP_MODE | CLOCK_ACTIVATION_MODE;

    funcs! {
        SET_DEBUG_LOGGING = "fmi3SetDebugLogging": ANY_BUT_FATAL;
        ENTER_INITIALIZATION_MODE = "fmi3EnterInitializationMode": INSTANTIATED;
        EXIT_INITIALIZATION_MODE = "fmi3ExitInitializationMode": INITIALIZATION_MODE;
        ENTER_EVENT_MODE = "fmi3EnterEventMode": STEP_MODE;
        TERMINATE = "fmi3Terminate": STEP_MODE | STEP_FAILED | CLOCK_ACTIVATION_MODE | ERROR;
        RESET = "fmi3Reset": ANY_BUT_FATAL;
        GET_FLOAT64 = "fmi3GetFloat64": GETTABLE;
        GET_INT32 = "fmi3GetInt32": GETTABLE;
        GET_INT64 = "fmi3GetInt64": GETTABLE;
        GET_BOOLEAN = "fmi3GetBoolean": GETTABLE;
        SET_FLOAT64 = "fmi3SetFloat64": SETTABLE;
        SET_INT32 = "fmi3SetInt32": SETTABLE;
        SET_INT64 = "fmi3SetInt64": SETTABLE;
        SET_BOOLEAN = "fmi3SetBoolean": SETTABLE;
        GET_FLOAT32 = "fmi3GetFloat32": GETTABLE;
        GET_INT8 = "fmi3GetInt8": GETTABLE;
        GET_UINT8 = "fmi3GetUInt8": GETTABLE;
        GET_INT16 = "fmi3GetInt16": GETTABLE;
        GET_UINT16 = "fmi3GetUInt16": GETTABLE;
        GET_UINT32 = "fmi3GetUInt32": GETTABLE;
        GET_UINT64 = "fmi3GetUInt64": GETTABLE;
        GET_STRING = "fmi3GetString": GETTABLE;
        GET_BINARY = "fmi3GetBinary": GETTABLE;
        SET_FLOAT32 = "fmi3SetFloat32": SETTABLE;
        SET_INT8 = "fmi3SetInt8": SETTABLE;
        SET_UINT8 = "fmi3SetUInt8": SETTABLE;
        SET_INT16 = "fmi3SetInt16": SETTABLE;
        SET_UINT16 = "fmi3SetUInt16": SETTABLE;
        SET_UINT32 = "fmi3SetUInt32": SETTABLE;
        SET_UINT64 = "fmi3SetUInt64": SETTABLE;
        SET_STRING = "fmi3SetString": SETTABLE;
        SET_BINARY = "fmi3SetBinary": SETTABLE;
        GET_CLOCK = "fmi3GetClock": RUNNING;
        SET_CLOCK = "fmi3SetClock": RUNNING;
        GET_NUMBER_OF_VARIABLE_DEPENDENCIES = "fmi3GetNumberOfVariableDependencies": ANY_BUT_FATAL;
        GET_VARIABLE_DEPENDENCIES = "fmi3GetVariableDependencies": ANY_BUT_FATAL;
        GET_FMU_STATE = "fmi3GetFMUState": ANY_BUT_FATAL;
        SET_FMU_STATE = "fmi3SetFMUState": ANY_BUT_FATAL;
        FREE_FMU_STATE = "fmi3FreeFMUState": ANY_BUT_FATAL;
        SERIALIZED_FMU_STATE_SIZE = "fmi3SerializedFMUStateSize": ANY_BUT_FATAL;
        SERIALIZE_FMU_STATE = "fmi3SerializeFMUState": ANY_BUT_FATAL;
        DESERIALIZE_FMU_STATE = "fmi3DeserializeFMUState": ANY_BUT_FATAL;
        GET_DIRECTIONAL_DERIVATIVE = "fmi3GetDirectionalDerivative": GETTABLE;
        GET_ADJOINT_DERIVATIVE = "fmi3GetAdjointDerivative": GETTABLE;
        ENTER_CONFIGURATION_MODE = "fmi3EnterConfigurationMode": INSTANTIATED | STEP_MODE;
        EXIT_CONFIGURATION_MODE = "fmi3ExitConfigurationMode": INSTANTIATED | STEP_MODE;
        GET_INTERVAL_DECIMAL = "fmi3GetIntervalDecimal": RUNNING;
        GET_INTERVAL_FRACTION = "fmi3GetIntervalFraction": RUNNING;
        GET_SHIFT_DECIMAL = "fmi3GetShiftDecimal": RUNNING;
        GET_SHIFT_FRACTION = "fmi3GetShiftFraction": RUNNING;
        SET_INTERVAL_DECIMAL = "fmi3SetIntervalDecimal": RUNNING;
        SET_INTERVAL_FRACTION = "fmi3SetIntervalFraction": RUNNING;
        SET_SHIFT_DECIMAL = "fmi3SetShiftDecimal": RUNNING;
        SET_SHIFT_FRACTION = "fmi3SetShiftFraction": RUNNING;
        EVALUATE_DISCRETE_STATES = "fmi3EvaluateDiscreteStates": RUNNING;
        UPDATE_DISCRETE_STATES = "fmi3UpdateDiscreteStates": RUNNING;
        ENTER_CONTINUOUS_TIME_MODE = "fmi3EnterContinuousTimeMode": RUNNING;
        COMPLETED_INTEGRATOR_STEP = "fmi3CompletedIntegratorStep": RUNNING;
        SET_TIME = "fmi3SetTime": RUNNING;
        SET_CONTINUOUS_STATES = "fmi3SetContinuousStates": RUNNING;
        GET_CONTINUOUS_STATE_DERIVATIVES = "fmi3GetContinuousStateDerivatives": GETTABLE;
        GET_EVENT_INDICATORS = "fmi3GetEventIndicators": GETTABLE;
        GET_CONTINUOUS_STATES = "fmi3GetContinuousStates": GETTABLE;
        GET_NOMINALS_OF_CONTINUOUS_STATES = "fmi3GetNominalsOfContinuousStates": ANY_BUT_FATAL;
        GET_NUMBER_OF_EVENT_INDICATORS = "fmi3GetNumberOfEventIndicators": ANY_BUT_FATAL;
        GET_NUMBER_OF_CONTINUOUS_STATES = "fmi3GetNumberOfContinuousStates": ANY_BUT_FATAL;
        ENTER_STEP_MODE = "fmi3EnterStepMode": 0;
        GET_OUTPUT_DERIVATIVES = "fmi3GetOutputDerivatives": STEP_MODE | STEP_FAILED | TERMINATED | ERROR;
        DO_STEP = "fmi3DoStep": STEP_MODE;
        ACTIVATE_MODEL_PARTITION = "fmi3ActivateModelPartition": CLOCK_ACTIVATION_MODE;
    }

    /// The FMI 3.0 names of a state set.
    pub fn describe(set: StateSet) -> String {
        const NAMES: [(StateSet, &str); 8] = [
            (INSTANTIATED, "Instantiated"),
            (INITIALIZATION_MODE, "InitializationMode"),
            (STEP_MODE, "StepMode"),
            (STEP_FAILED, "StepDiscarded"),
            (CLOCK_ACTIVATION_MODE, "ClockActivationMode"),
            (TERMINATED, "Terminated"),
            (ERROR, "Error"),
            (FATAL, "Fatal"),
        ];
        let names: Vec<&str> = NAMES.iter().filter(|(s, _)| set & s != 0).map(|(_, n)| *n).collect();
        if names.is_empty() {
            // fmi3EnterStepMode: only from Event Mode, which eventModeUsed = false never enters.
            return "no state of this FMU (Event Mode is not used)".into();
        }
        names.join("|")
    }
}
