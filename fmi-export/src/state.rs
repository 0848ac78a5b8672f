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
#[derive(Clone, Copy, Debug)]
pub struct Func {
    pub name: &'static str,
    pub allowed: StateSet,
}

macro_rules! funcs {
    ($($id:ident = $name:literal : $mask:expr;)*) => {
        $(pub const $id: Func = Func { name: $name, allowed: $mask };)*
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
