//! The FMI 3.0 modelDescription.xml, generated from the same variable table as the FMI 2.0 one
//! ([`crate::xml`]): Real is Float64, Integer Int32, Boolean Boolean, an Enumeration an
//! `<Enumeration declaredType>` of an `<EnumerationType>`. What FMI 3.0 adds is the export layer's:
//! the independent variable `time` (value reference [`TIME_VR`]) and, for Scheduled Execution, the
//! model's input clock ([`crate::InputClock`]), which clocks every input and output.
use crate::model::{Causality, InputClock, Model, ModelInfo, VarType, Variability, Variable};
use crate::xml::{causality, esc, start_of, variability, xsd_double};
use std::fmt::Write;

/// The value reference of `time`, FMI 3.0's independent variable (no table uses 0: [`check_table3`]).
pub const TIME_VR: u32 = 0;

/// The interface an FMI 3.0 model description declares.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interface {
    CoSimulation,
    ScheduledExecution,
}

impl Interface {
    /// The C value of the `fmi_export_model_description3` symbol's `interface` argument.
    pub fn from_c(i: i32) -> Option<Self> {
        match i {
            0 => Some(Interface::CoSimulation),
            1 => Some(Interface::ScheduledExecution),
            _ => None,
        }
    }
    /// The last line of documentation/index.html.
    pub fn title(self) -> &'static str {
        match self {
            Interface::CoSimulation => "FMI 3.0 Co-Simulation",
            Interface::ScheduledExecution => "FMI 3.0 Scheduled Execution",
        }
    }
}

/// The FMI 3.0 model description with the table's start values.
pub fn model_description3<M: Model>(interface: Interface) -> Result<String, String> {
    model_description3_with::<M>(interface, "")
}

/// The FMI 3.0 model description with start values overridden by `name = value` lines, checked as for
/// FMI 2.0 ([`crate::xml::model_description_with`]). Scheduled Execution needs [`Model::SCHEDULED`].
pub fn model_description3_with<M: Model>(interface: Interface, overrides: &str) -> Result<String, String> {
    let info = &M::INFO;
    let clock = match interface {
        Interface::CoSimulation => None,
        Interface::ScheduledExecution => Some(
            M::SCHEDULED.ok_or_else(|| format!("{} has no Scheduled Execution interface", info.model_identifier))?,
        ),
    };
    let ov = crate::xml::parse_overrides(info, overrides)?;
    if !ov.is_empty() {
        crate::xml::apply_to_fresh_model::<M>(&ov)?;
    }
    let mut x = String::new();
    let w = &mut x;
    write_header(w, info, clock.is_some());
    crate::xml::write_unit_definitions(w, info);
    write_type_definitions(w, info);
    write_log_categories(w, info);
    crate::xml::write_default_experiment(w, info);
    let _ = writeln!(w, "  <ModelVariables>");
    let _ = writeln!(
        w,
        r#"    <Float64 name="time" valueReference="{TIME_VR}" description="Simulation time" causality="independent" variability="continuous"/>"#
    );
    if let Some(k) = clock {
        let _ = writeln!(
            w,
            r#"    <Clock name="{}" valueReference="{}" description="{}" causality="input" variability="discrete" intervalVariability="constant" intervalDecimal="{}" priority="0"/>"#,
            esc(k.name),
            k.vr,
            esc(k.description),
            xsd_double(k.interval)
        );
    }
    for v in info.variables {
        write_variable(w, v, start_of(&ov, v), clock.as_ref());
    }
    let _ = writeln!(w, "  </ModelVariables>");
    write_model_structure(w, info, clock.is_some());
    let _ = writeln!(w, "</fmiModelDescription>");
    Ok(x)
}

/// The root element's opening tag and the interface element.
fn write_header(w: &mut String, info: &ModelInfo, scheduled: bool) {
    let _ = writeln!(w, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        w,
        r#"<fmiModelDescription fmiVersion="3.0" modelName="{}" instantiationToken="{}" description="{}" version="{}" generationTool="fmi-export (piezo-nanopositioning) {}" variableNamingConvention="flat">"#,
        esc(info.model_name),
        esc(info.guid),
        esc(info.description),
        esc(info.version),
        env!("CARGO_PKG_VERSION")
    );
    let id = esc(info.model_identifier);
    let common = r#"needsExecutionTool="false" canBeInstantiatedOnlyOncePerProcess="false" canGetAndSetFMUState="true" canSerializeFMUState="true" providesDirectionalDerivatives="false" providesAdjointDerivatives="false""#;
    if scheduled {
        let _ = writeln!(w, r#"  <ScheduledExecution modelIdentifier="{id}" {common}/>"#);
    } else {
        let _ = writeln!(
            w,
            r#"  <CoSimulation modelIdentifier="{id}" {common} canHandleVariableCommunicationStepSize="true" maxOutputDerivativeOrder="0" providesIntermediateUpdate="false" mightReturnEarlyFromDoStep="false" canReturnEarlyAfterIntermediateUpdate="false" hasEventMode="false"/>"#
        );
    }
}

/// TypeDefinitions: the enumeration types as FMI 3.0 EnumerationTypes.
fn write_type_definitions(w: &mut String, info: &ModelInfo) {
    if info.enumerations.is_empty() {
        return;
    }
    let _ = writeln!(w, "  <TypeDefinitions>");
    for e in info.enumerations {
        let _ = writeln!(w, r#"    <EnumerationType name="{}">"#, esc(e.name));
        for (name, value, d) in e.items {
            let _ = writeln!(w, r#"      <Item name="{}" value="{value}" description="{}"/>"#, esc(name), esc(d));
        }
        let _ = writeln!(w, "    </EnumerationType>");
    }
    let _ = writeln!(w, "  </TypeDefinitions>");
}

/// The same categories as FMI 2.0 (fmi3SetDebugLogging takes the same names), described in FMI 3.0 terms.
fn write_log_categories(w: &mut String, info: &ModelInfo) {
    let _ = writeln!(w, "  <LogCategories>");
    for (name, d) in crate::abi::LOG_CATEGORIES.iter().chain(info.log_categories) {
        let d = d.replace("fmi2", "fmi3");
        let _ = writeln!(w, r#"    <Category name="{}" description="{}"/>"#, esc(name), esc(&d));
    }
    let _ = writeln!(w, "  </LogCategories>");
}

/// In Scheduled Execution the inputs and outputs belong to the clock's model partition: discrete and
/// clocked (they change at its ticks only).
fn clocked(v: &Variable, clock: Option<&InputClock>) -> Option<u32> {
    let io = matches!(v.causality, Causality::Input | Causality::Output) && v.variability != Variability::Constant;
    clock.filter(|_| io).map(|k| k.vr)
}

/// One variable: the element of its type, with the FMI 2.0 attributes under FMI 3.0 names.
fn write_variable(w: &mut String, v: &Variable, start: Option<f64>, clock: Option<&InputClock>) {
    let (tag, declared) = match v.ty {
        VarType::Real => ("Float64", String::new()),
        VarType::Integer => ("Int32", String::new()),
        VarType::Boolean => ("Boolean", String::new()),
        VarType::Enumeration(t) => ("Enumeration", format!(r#" declaredType="{}""#, esc(t))),
    };
    let clocks = clocked(v, clock);
    let var = if clocks.is_some() { Variability::Discrete } else { v.variability };
    let mut a = format!(
        r#" name="{}" valueReference="{}" description="{}" causality="{}" variability="{}"{}{declared}"#,
        esc(v.name),
        v.vr,
        esc(v.description),
        causality(v.causality),
        variability(var),
        crate::xml::initial_attribute(v)
    );
    if let Some(k) = clocks {
        let _ = write!(a, r#" clocks="{k}""#);
    }
    if let Some(u) = v.unit {
        let _ = write!(a, r#" unit="{}""#, esc(u));
    }
    let bound = |m: f64| if v.ty == VarType::Real { xsd_double(m) } else { format!("{}", m as i64) };
    if let Some(m) = v.min {
        let _ = write!(a, r#" min="{}""#, bound(m));
    }
    if let Some(m) = v.max {
        let _ = write!(a, r#" max="{}""#, bound(m));
    }
    if let Some(s) = start {
        let s = match v.ty {
            VarType::Real => xsd_double(s),
            VarType::Boolean => (if s != 0.0 { "true" } else { "false" }).to_string(),
            _ => format!("{}", s as i64),
        };
        let _ = write!(a, r#" start="{s}""#);
    }
    let _ = writeln!(w, "    <{tag}{a}/>");
}

/// ModelStructure: Outputs, then InitialUnknowns, by value reference (FMI 3.0 has no indices). In
/// Scheduled Execution an activation computes the outputs from the inputs set before it, so every clocked
/// output depends on every input (the table's `dependencies` say what a co-simulation step's outputs
/// depend on at its end); and a clocked output has no initial value to compute, so no InitialUnknown.
fn write_model_structure(w: &mut String, info: &ModelInfo, scheduled: bool) {
    let _ = writeln!(w, "  <ModelStructure>");
    let inputs: Vec<&'static str> =
        info.variables.iter().filter(|v| v.causality == Causality::Input).map(|v| v.name).collect();
    for v in info.variables.iter().filter(|v| v.causality == Causality::Output) {
        let attrs = if scheduled && v.variability != Variability::Constant {
            unknown_on(info, v, &inputs)
        } else {
            unknown(info, v)
        };
        let _ = writeln!(w, "    <Output{attrs}/>");
    }
    let initial = info.variables.iter().filter(|v| {
        let output = v.causality == Causality::Output && v.variability != Variability::Constant;
        (output && !scheduled) || v.causality == Causality::CalculatedParameter
    });
    for v in initial {
        let _ = writeln!(w, "    <InitialUnknown{}/>", unknown(info, v));
    }
    let _ = writeln!(w, "  </ModelStructure>");
}

/// The attributes of an unknown: its value reference and, if the table lists them, those of the inputs
/// it depends on (`dependencies=""`: on none).
fn unknown(info: &ModelInfo, v: &Variable) -> String {
    match v.dependencies {
        None => format!(r#" valueReference="{}""#, v.vr),
        Some(deps) => unknown_on(info, v, deps),
    }
}

/// The attributes of an unknown that depends on the inputs named `deps`.
fn unknown_on(info: &ModelInfo, v: &Variable, deps: &[&str]) -> String {
    let vrs: Vec<String> = deps.iter().filter_map(|d| info.by_name(d)).map(|d| d.vr.to_string()).collect();
    if vrs.is_empty() {
        format!(r#" valueReference="{}" dependencies="""#, v.vr)
    } else {
        let kinds = vec!["dependent"; vrs.len()].join(" ");
        format!(r#" valueReference="{}" dependencies="{}" dependenciesKind="{kinds}""#, v.vr, vrs.join(" "))
    }
}

/// What FMI 3.0 adds to [`crate::xml::check_table`]: the layer's own variables (`time`, the input clock)
/// must not collide with the table's.
pub fn check_table3(info: &ModelInfo, clock: Option<&InputClock>) -> Vec<String> {
    let mut problems = Vec::new();
    let mut reserved = vec![("time", TIME_VR)];
    if let Some(k) = clock {
        reserved.push((k.name, k.vr));
        if !(k.interval.is_finite() && k.interval > 0.0) {
            problems.push(format!("clock '{}': interval {} is not positive", k.name, k.interval));
        }
    }
    for (name, vr) in reserved {
        for v in info.variables.iter().filter(|v| v.name == name || v.vr == vr) {
            problems.push(format!("'{}' ({}) collides with the FMI 3.0 variable '{name}' ({vr})", v.name, v.vr));
        }
    }
    problems
}

/// The drift check of the committed FMI 3.0 description `path` (as [`crate::xml::assert_committed`]).
pub fn assert_committed3<M: Model>(path: &str, interface: Interface) {
    let generated = model_description3::<M>(interface).unwrap_or_else(|e| panic!("{path}: {e}"));
    crate::xml::assert_text_committed(path, &generated, M::INFO.model_identifier);
}
