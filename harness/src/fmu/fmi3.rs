//! FMI 3.0 import: the model description (read with roxmltree: the scalar subset this harness drives
//! maps onto [`Variable`] directly) and the library's fmi3* functions.
//!
//! The functions are bound with our own signatures rather than the `fmi` crate's: its bindings type
//! the arrays and flags an FMU writes (fmi3GetBoolean's values, fmi3DoStep's eventHandlingNeeded, ...)
//! as Rust `bool`, and a byte other than 0 or 1 written there would be undefined behaviour. Here they
//! are bytes, read as `!= 0`.
use std::ffi::{c_char, c_void};
use std::path::Path;

use super::{
    parse_xsd_double, Causality, DefaultExperiment, EnumerationType, FmuError, Initial, Value, VarType, Variability,
    Variable,
};

/// Which FMI 3.0 interface of an FMU to instantiate (`cs` or `se` on command lines).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interface {
    /// Co-Simulation (fmi3InstantiateCoSimulation, fmi3DoStep).
    CoSimulation,
    /// Scheduled Execution (fmi3InstantiateScheduledExecution): each communication step activates
    /// the model partition of the FMU's input clock at the step's start.
    ScheduledExecution,
}

impl std::str::FromStr for Interface {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cs" => Ok(Interface::CoSimulation),
            "se" => Ok(Interface::ScheduledExecution),
            _ => Err(format!("unknown interface '{s}' (expected cs or se)")),
        }
    }
}

impl std::fmt::Display for Interface {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Interface::CoSimulation => "Co-Simulation",
            Interface::ScheduledExecution => "Scheduled Execution",
        })
    }
}

/// The input clock of a Scheduled Execution FMU: its one model partition.
#[derive(Debug, Clone, PartialEq)]
pub struct InputClock {
    pub name: String,
    pub vr: u32,
    /// intervalDecimal (s): the communication step must equal it.
    pub interval: f64,
}

/// What [`super::Fmu::load`] needs of an FMI 3.0 description.
pub(crate) struct Description {
    pub model_name: String,
    pub model_identifier: String,
    pub token: String,
    pub interface: Interface,
    pub can_get_set_state: bool,
    pub can_handle_variable_step: bool,
    pub default_experiment: DefaultExperiment,
    pub variables: Vec<Variable>,
    pub enumeration_types: Vec<EnumerationType>,
    pub declared_types: Vec<Option<String>>,
    pub clock: Option<InputClock>,
}

fn child<'a, 'i>(n: roxmltree::Node<'a, 'i>, tag: &str) -> Option<roxmltree::Node<'a, 'i>> {
    n.children().find(|c| c.has_tag_name(tag))
}

fn flag(n: roxmltree::Node, attr: &str) -> bool {
    n.attribute(attr).map(str::trim) == Some("true")
}

/// Parse an FMI 3.0 modelDescription.xml (root and version already checked by the caller) for
/// `wanted` (None: Co-Simulation if the FMU offers it, else Scheduled Execution).
pub(crate) fn parse(file: &Path, root: roxmltree::Node, wanted: Option<Interface>) -> Result<Description, FmuError> {
    let err = |problem: String| FmuError::Description { file: file.to_owned(), problem };
    let token = root
        .attribute("instantiationToken")
        .ok_or_else(|| err("<fmiModelDescription> has no instantiationToken".into()))?
        .to_owned();
    let model_name = root.attribute("modelName").unwrap_or_default().to_owned();
    let cs = child(root, "CoSimulation");
    let se = child(root, "ScheduledExecution");
    let (interface, node) = match (wanted, cs, se) {
        (None | Some(Interface::CoSimulation), Some(n), _) => (Interface::CoSimulation, n),
        (None | Some(Interface::ScheduledExecution), _, Some(n)) => (Interface::ScheduledExecution, n),
        (Some(w), _, _) if cs.is_some() || se.is_some() => {
            return Err(FmuError::Unsupported { file: file.to_owned(), what: format!("the FMU has no {w} interface") })
        }
        _ => {
            return Err(FmuError::NotCoSimulation {
                file: file.to_owned(),
                me_only: child(root, "ModelExchange").is_some(),
            })
        }
    };
    let model_identifier = node
        .attribute("modelIdentifier")
        .ok_or_else(|| err(format!("<{}> has no modelIdentifier", node.tag_name().name())))?
        .to_owned();
    let default_experiment = child(root, "DefaultExperiment")
        .map(|d| {
            let num = |a: &str| d.attribute(a).and_then(|s| parse_xsd_double(s.trim()));
            DefaultExperiment {
                start_time: num("startTime"),
                stop_time: num("stopTime"),
                tolerance: num("tolerance"),
                step_size: num("stepSize"),
            }
        })
        .unwrap_or_default();
    let enumeration_types = enumeration_types(file, root)?;
    let mv = child(root, "ModelVariables").ok_or_else(|| err("no <ModelVariables>".into()))?;
    let (mut variables, declared_types, clock) = model_variables(file, mv, interface)?;
    output_dependencies(file, root, &mut variables)?;
    Ok(Description {
        model_name,
        model_identifier,
        token,
        interface,
        can_get_set_state: flag(node, "canGetAndSetFMUState"),
        can_handle_variable_step: flag(node, "canHandleVariableCommunicationStepSize"),
        default_experiment,
        variables,
        enumeration_types,
        declared_types,
        clock,
    })
}

fn enumeration_types(file: &Path, root: roxmltree::Node) -> Result<Vec<EnumerationType>, FmuError> {
    let mut out = Vec::new();
    let Some(td) = child(root, "TypeDefinitions") else { return Ok(out) };
    for et in td.children().filter(|c| c.has_tag_name("EnumerationType")) {
        let name = et.attribute("name").unwrap_or_default().to_owned();
        let mut items = Vec::new();
        for it in et.children().filter(|c| c.has_tag_name("Item")) {
            let item = it.attribute("name").unwrap_or_default();
            let value = it.attribute("value").and_then(|v| v.trim().parse::<i32>().ok()).ok_or_else(|| {
                FmuError::Description {
                    file: file.to_owned(),
                    problem: format!("EnumerationType '{name}', item '{item}': value is not a 32-bit integer"),
                }
            })?;
            items.push((item.to_owned(), value));
        }
        out.push(EnumerationType { name, items });
    }
    Ok(out)
}

type Variables = (Vec<Variable>, Vec<Option<String>>, Option<InputClock>);

fn model_variables(file: &Path, mv: roxmltree::Node, interface: Interface) -> Result<Variables, FmuError> {
    let mut vars: Vec<Variable> = Vec::new();
    let mut declared = Vec::new();
    let mut clock = None;
    let mut seen = std::collections::HashSet::new();
    for e in mv.children().filter(|c| c.is_element()) {
        let tag = e.tag_name().name();
        let name = e.attribute("name").unwrap_or_default();
        let bad = |problem: String| FmuError::Description {
            file: file.to_owned(),
            problem: format!("<{tag}> '{name}': {problem}"),
        };
        let unsupported =
            |what: String| FmuError::Unsupported { file: file.to_owned(), what: format!("variable '{name}': {what}") };
        if name.is_empty() {
            return Err(bad("no name".into()));
        }
        let vr = e
            .attribute("valueReference")
            .and_then(|s| s.trim().parse::<u32>().ok())
            .ok_or_else(|| bad("valueReference is missing or not an unsigned 32-bit integer".into()))?;
        if !seen.insert(vr) {
            return Err(bad(format!("valueReference {vr} is not unique (FMI 3.0 requires unique ones)")));
        }
        if child(e, "Dimension").is_some() {
            return Err(unsupported("arrays (<Dimension>) are not supported".into()));
        }
        let causality = causality(e.attribute("causality").unwrap_or("local"))
            .ok_or_else(|| bad(format!("unknown causality '{}'", e.attribute("causality").unwrap_or_default())))
            .and_then(|c| c.ok_or_else(|| unsupported("structural parameters are not supported".into())))?;
        let ty = match tag {
            "Float64" => VarType::Real,
            "Int32" => VarType::Integer,
            "Boolean" => VarType::Boolean,
            "Enumeration" => VarType::Enumeration,
            "Clock" if interface == Interface::ScheduledExecution && causality == Causality::Input => {
                if clock.is_some() {
                    return Err(unsupported("a second input clock: only one model partition is supported".into()));
                }
                clock = Some(input_clock(e, name, vr).map_err(bad)?);
                continue;
            }
            "Clock" => {
                return Err(unsupported(format!(
                    "Clock variables are supported only as the input clock of Scheduled Execution (this is a {} \
                     {interface} clock)",
                    e.attribute("causality").unwrap_or("local")
                )))
            }
            other => {
                return Err(unsupported(format!(
                    "type {other} is not supported (FMI 3.0 import supports Float64, Int32, Boolean and Enumeration)"
                )))
            }
        };
        let default_variability = if ty == VarType::Real { "continuous" } else { "discrete" };
        let variability = variability(e.attribute("variability").unwrap_or(default_variability))
            .ok_or_else(|| bad(format!("unknown variability '{}'", e.attribute("variability").unwrap_or_default())))?;
        let initial = match e.attribute("initial") {
            None => None,
            Some(s) => Some(initial(s).ok_or_else(|| bad(format!("unknown initial '{s}'")))?),
        };
        let start = match e.attribute("start") {
            None => None,
            Some(s) => Some(start_value(ty, s.trim()).ok_or_else(|| bad(format!("start '{s}' is not a {tag} value")))?),
        };
        let bound = |a: &str| e.attribute(a).and_then(|s| parse_xsd_double(s.trim()));
        let numeric = matches!(ty, VarType::Real | VarType::Integer);
        vars.push(Variable {
            name: name.to_owned(),
            vr,
            ty,
            causality,
            variability,
            initial,
            start,
            min: numeric.then(|| bound("min")).flatten(),
            max: numeric.then(|| bound("max")).flatten(),
            description: e.attribute("description").map(str::to_owned),
            index: vars.len() + 1,
            dependencies: None,
        });
        declared.push((ty == VarType::Enumeration).then(|| e.attribute("declaredType").map(str::to_owned)).flatten());
    }
    if interface == Interface::ScheduledExecution && clock.is_none() {
        return Err(FmuError::Unsupported {
            file: file.to_owned(),
            what: "Scheduled Execution without an input <Clock>: there is no model partition to activate".into(),
        });
    }
    Ok((vars, declared, clock))
}

fn input_clock(e: roxmltree::Node, name: &str, vr: u32) -> Result<InputClock, String> {
    let iv = e.attribute("intervalVariability").unwrap_or_default();
    if iv != "constant" && iv != "fixed" {
        return Err(format!(
            "intervalVariability '{iv}': only a periodic input clock (constant or fixed) can be driven by the \
             communication step"
        ));
    }
    let interval = e
        .attribute("intervalDecimal")
        .and_then(|s| parse_xsd_double(s.trim()))
        .filter(|i| i.is_finite() && *i > 0.0)
        .ok_or("no positive intervalDecimal")?;
    Ok(InputClock { name: name.to_owned(), vr, interval })
}

/// FMI 3.0 causality; `Some(None)` for a structural parameter (known, not supported).
fn causality(s: &str) -> Option<Option<Causality>> {
    Some(Some(match s {
        "parameter" => Causality::Parameter,
        "calculatedParameter" => Causality::CalculatedParameter,
        "input" => Causality::Input,
        "output" => Causality::Output,
        "local" => Causality::Local,
        "independent" => Causality::Independent,
        "structuralParameter" => return Some(None),
        _ => return None,
    }))
}

fn variability(s: &str) -> Option<Variability> {
    Some(match s {
        "constant" => Variability::Constant,
        "fixed" => Variability::Fixed,
        "tunable" => Variability::Tunable,
        "discrete" => Variability::Discrete,
        "continuous" => Variability::Continuous,
        _ => return None,
    })
}

fn initial(s: &str) -> Option<Initial> {
    Some(match s {
        "exact" => Initial::Exact,
        "approx" => Initial::Approx,
        "calculated" => Initial::Calculated,
        _ => return None,
    })
}

fn start_value(ty: VarType, s: &str) -> Option<Value> {
    match ty {
        VarType::Real => parse_xsd_double(s).map(Value::Real),
        // Enumeration values are Int64 in FMI 3.0; the harness carries them as i32 (every item is checked
        // to fit one).
        VarType::Integer | VarType::Enumeration => s.parse::<i32>().ok().map(Value::Integer),
        VarType::Boolean => match s {
            "true" | "1" => Some(Value::Boolean(true)),
            "false" | "0" => Some(Value::Boolean(false)),
            _ => None,
        },
        VarType::String => None,
    }
}

/// ModelStructure/Output: FMI 3.0 names outputs and their dependencies by value reference; the
/// harness's [`Variable::dependencies`] are 1-based indices into the variables.
fn output_dependencies(file: &Path, root: roxmltree::Node, vars: &mut [Variable]) -> Result<(), FmuError> {
    let err = |problem: String| FmuError::Description { file: file.to_owned(), problem };
    let Some(ms) = child(root, "ModelStructure") else { return Ok(()) };
    let index_of = |vr: u32| vars.iter().position(|v| v.vr == vr);
    let mut found = Vec::new();
    for o in ms.children().filter(|c| c.has_tag_name("Output")) {
        let vr = o
            .attribute("valueReference")
            .and_then(|s| s.trim().parse::<u32>().ok())
            .ok_or_else(|| err("ModelStructure/Output without a valid valueReference".into()))?;
        let at = index_of(vr).ok_or_else(|| {
            err(format!("ModelStructure/Output refers to valueReference {vr}, which no variable has"))
        })?;
        let deps = match o.attribute("dependencies") {
            None => None,
            Some(s) => Some(
                s.split_whitespace()
                    .map(|d| d.parse::<u32>().ok().and_then(index_of).map(|i| i + 1))
                    .collect::<Option<Vec<_>>>()
                    .ok_or_else(|| err(format!("Output valueReference={vr}: bad dependencies '{s}'")))?,
            ),
        };
        found.push((at, deps));
    }
    for (at, deps) in found {
        vars[at].dependencies = deps;
    }
    Ok(())
}

pub(crate) type Instance3 = *mut c_void;
pub(crate) type Status3 = u32;
pub(crate) type LogMessage3 = unsafe extern "C" fn(*mut c_void, Status3, *const c_char, *const c_char);
type GetN<T> = unsafe extern "C" fn(Instance3, *const u32, usize, *mut T, usize) -> Status3;
type SetN<T> = unsafe extern "C" fn(Instance3, *const u32, usize, *const T, usize) -> Status3;
type Fn0 = unsafe extern "C" fn(Instance3) -> Status3;

/// The FMI 3.0 functions an instance calls, with the C signatures of fmi3FunctionTypes.h (fmi3Boolean
/// is C `bool`: passed by value as `bool`, written by the FMU into `u8`).
#[derive(Clone, Copy)]
pub(crate) struct Fns3 {
    pub get_version: unsafe extern "C" fn() -> *const c_char,
    #[allow(clippy::type_complexity)]
    pub instantiate_co_simulation: unsafe extern "C" fn(
        *const c_char,
        *const c_char,
        *const c_char,
        bool,
        bool,
        bool,
        bool,
        *const u32,
        usize,
        *mut c_void,
        Option<LogMessage3>,
        *const c_void,
    ) -> Instance3,
    #[allow(clippy::type_complexity)]
    pub instantiate_scheduled_execution: unsafe extern "C" fn(
        *const c_char,
        *const c_char,
        *const c_char,
        bool,
        bool,
        *mut c_void,
        Option<LogMessage3>,
        *const c_void,
        *const c_void,
        *const c_void,
    ) -> Instance3,
    pub free_instance: unsafe extern "C" fn(Instance3),
    pub enter_initialization_mode: unsafe extern "C" fn(Instance3, bool, f64, f64, bool, f64) -> Status3,
    pub exit_initialization_mode: Fn0,
    pub terminate: Fn0,
    pub reset: Fn0,
    pub get_float64: GetN<f64>,
    pub set_float64: SetN<f64>,
    pub get_int32: GetN<i32>,
    pub set_int32: SetN<i32>,
    pub get_int64: GetN<i64>,
    pub set_int64: SetN<i64>,
    pub get_boolean: GetN<u8>,
    pub set_boolean: SetN<u8>,
    pub get_fmu_state: unsafe extern "C" fn(Instance3, *mut *mut c_void) -> Status3,
    pub set_fmu_state: unsafe extern "C" fn(Instance3, *mut c_void) -> Status3,
    pub free_fmu_state: unsafe extern "C" fn(Instance3, *mut *mut c_void) -> Status3,
    #[allow(clippy::type_complexity)]
    pub do_step: unsafe extern "C" fn(Instance3, f64, f64, bool, *mut u8, *mut u8, *mut u8, *mut f64) -> Status3,
    pub activate_model_partition: unsafe extern "C" fn(Instance3, u32, f64) -> Status3,
}

/// Look up every function of [`Fns3`] for `interface` (the other interface's instantiate may be
/// absent: it is then a function that is never called); `Err` names every missing one.
pub(crate) fn bind(lib: &libloading::Library, interface: Interface) -> Result<Fns3, Vec<&'static str>> {
    let mut missing = Vec::new();
    let se = interface == Interface::ScheduledExecution;
    macro_rules! sym {
        ($name:literal, $required:expr) => {{
            // SAFETY: the symbol is typed with the FMI 3.0 C signature of the function of that name
            // (fmi3FunctionTypes.h), which is what an FMI 3.0 library exports under it; a library that
            // exports something else under an FMI name breaks the standard, which no importer can check.
            match unsafe { lib.get(concat!($name, "\0").as_bytes()) } {
                Ok(s) => Some(*s),
                Err(_) => {
                    if $required {
                        missing.push($name);
                    }
                    None
                }
            }
        }};
    }
    let f = (
        sym!("fmi3GetVersion", true),
        sym!("fmi3InstantiateCoSimulation", !se),
        sym!("fmi3InstantiateScheduledExecution", se),
        sym!("fmi3FreeInstance", true),
        sym!("fmi3EnterInitializationMode", true),
        sym!("fmi3ExitInitializationMode", true),
        sym!("fmi3Terminate", true),
        sym!("fmi3Reset", true),
        sym!("fmi3GetFloat64", true),
        sym!("fmi3SetFloat64", true),
        sym!("fmi3GetInt32", true),
        sym!("fmi3SetInt32", true),
        sym!("fmi3GetInt64", true),
        sym!("fmi3SetInt64", true),
        sym!("fmi3GetBoolean", true),
        sym!("fmi3SetBoolean", true),
        sym!("fmi3GetFMUState", true),
        sym!("fmi3SetFMUState", true),
        sym!("fmi3FreeFMUState", true),
        sym!("fmi3DoStep", !se),
        sym!("fmi3ActivateModelPartition", se),
    );
    if !missing.is_empty() {
        return Err(missing);
    }
    let (cs_inst, se_inst, do_step, activate) = (f.1, f.2, f.19, f.20);
    let all = || -> Option<Fns3> {
        Some(Fns3 {
            get_version: f.0?,
            instantiate_co_simulation: cs_inst.unwrap_or(absent_instantiate_cs),
            instantiate_scheduled_execution: se_inst.unwrap_or(absent_instantiate_se),
            free_instance: f.3?,
            enter_initialization_mode: f.4?,
            exit_initialization_mode: f.5?,
            terminate: f.6?,
            reset: f.7?,
            get_float64: f.8?,
            set_float64: f.9?,
            get_int32: f.10?,
            set_int32: f.11?,
            get_int64: f.12?,
            set_int64: f.13?,
            get_boolean: f.14?,
            set_boolean: f.15?,
            get_fmu_state: f.16?,
            set_fmu_state: f.17?,
            free_fmu_state: f.18?,
            do_step: do_step.unwrap_or(absent_do_step),
            activate_model_partition: activate.unwrap_or(absent_activate),
        })
    };
    all().ok_or_else(Vec::new)
}

// Stand-ins for the functions of the interface not instantiated (never called: the instance calls
// only its interface's functions); each fails like an FMU refusing the call.
unsafe extern "C" fn absent_instantiate_cs(
    _: *const c_char,
    _: *const c_char,
    _: *const c_char,
    _: bool,
    _: bool,
    _: bool,
    _: bool,
    _: *const u32,
    _: usize,
    _: *mut c_void,
    _: Option<LogMessage3>,
    _: *const c_void,
) -> Instance3 {
    std::ptr::null_mut()
}

unsafe extern "C" fn absent_instantiate_se(
    _: *const c_char,
    _: *const c_char,
    _: *const c_char,
    _: bool,
    _: bool,
    _: *mut c_void,
    _: Option<LogMessage3>,
    _: *const c_void,
    _: *const c_void,
    _: *const c_void,
) -> Instance3 {
    std::ptr::null_mut()
}

unsafe extern "C" fn absent_do_step(
    _: Instance3,
    _: f64,
    _: f64,
    _: bool,
    _: *mut u8,
    _: *mut u8,
    _: *mut u8,
    _: *mut f64,
) -> Status3 {
    3
}

unsafe extern "C" fn absent_activate(_: Instance3, _: u32, _: f64) -> Status3 {
    3
}
