//! modelDescription.xml, generated from a model's variable table: the table is the one source of truth
//! (each FMU crate has a test that fails when the committed `modelDescription/<id>.xml` drifts from it).
use crate::model::{Causality, Model, ModelInfo, VarType, Variability, Variable};
use std::fmt::Write;

pub(crate) fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// An f64 as an xsd:double literal (XML Schema 1.0 part 2, section 3.2.5): the shortest text that reads
/// back as the same f64, infinities as `INF` and `-INF`, NaN as `NaN` (Rust's own `inf` is not an
/// xsd:double). FMI 2.0 and SSP 1.0 type their Real attributes as xsd:double: every XML writer of the
/// workspace (this module, the harness's SSP writer) spells numbers with this function. Rust's
/// `str::parse::<f64>` reads all three special spellings back.
pub fn xsd_double(v: f64) -> String {
    if v.is_nan() {
        "NaN".to_owned()
    } else if v.is_infinite() {
        (if v > 0.0 { "INF" } else { "-INF" }).to_owned()
    } else {
        format!("{v:?}")
    }
}

pub(crate) fn causality(c: Causality) -> &'static str {
    match c {
        Causality::Parameter => "parameter",
        Causality::CalculatedParameter => "calculatedParameter",
        Causality::Input => "input",
        Causality::Output => "output",
        Causality::Local => "local",
    }
}

pub(crate) fn variability(v: Variability) -> &'static str {
    match v {
        Variability::Constant => "constant",
        Variability::Fixed => "fixed",
        Variability::Tunable => "tunable",
        Variability::Discrete => "discrete",
        Variability::Continuous => "continuous",
    }
}

/// Parse `name = value` lines (start-value overrides) and check each against the variable table.
pub fn parse_overrides(info: &ModelInfo, text: &str) -> Result<Vec<(&'static Variable, f64)>, String> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let (name, value) =
            line.split_once('=').ok_or_else(|| format!("line {}: expected `name = value`, got '{line}'", n + 1))?;
        let (name, value) = (name.trim(), value.trim());
        let var = info
            .by_name(name)
            .ok_or_else(|| format!("line {}: {} has no variable '{name}'", n + 1, info.model_identifier))?;
        if var.causality != Causality::Parameter || var.variability == Variability::Constant {
            return Err(format!("line {}: '{name}' is not a parameter", n + 1));
        }
        let v: f64 = match value {
            "true" => 1.0,
            "false" => 0.0,
            s => s.parse().map_err(|_| format!("line {}: '{s}' is not a number (for '{name}')", n + 1))?,
        };
        if !v.is_finite() {
            return Err(format!("line {}: value for '{name}' is not finite", n + 1));
        }
        if var.min.is_some_and(|m| v < m) || var.max.is_some_and(|m| v > m) {
            return Err(format!("line {}: {v} for '{name}' is outside its declared range", n + 1));
        }
        // The start attribute is written in the variable's own type: never truncate or invent a value.
        match var.ty {
            VarType::Real => {}
            VarType::Boolean if v == 0.0 || v == 1.0 => {}
            VarType::Boolean => return Err(format!("line {}: '{value}' is not a Boolean (for '{name}')", n + 1)),
            VarType::Integer | VarType::Enumeration(_) if v.fract() != 0.0 || v.abs() > i32::MAX as f64 => {
                return Err(format!("line {}: '{value}' is not an integer (for '{name}')", n + 1))
            }
            VarType::Enumeration(t) if !is_item(info, t, v) => {
                return Err(format!("line {}: {v} is not an item of {t} (for '{name}')", n + 1))
            }
            _ => {}
        }
        out.push((var, v));
    }
    Ok(out)
}

pub(crate) fn is_item(info: &ModelInfo, ty: &str, v: f64) -> bool {
    info.enumerations.iter().any(|e| e.name == ty && e.items.iter().any(|it| it.1 as f64 == v))
}

/// The model description with the table's start values.
pub fn model_description<M: Model>() -> String {
    model_description_with::<M>("").expect("no overrides cannot fail")
}

/// The model description with start values overridden by `name = value` lines; the overrides are also
/// applied to a fresh model (and its initialisation), so values the model rejects are caught here.
pub fn model_description_with<M: Model>(overrides: &str) -> Result<String, String> {
    let info = &M::INFO;
    let ov = parse_overrides(info, overrides)?;
    if !ov.is_empty() {
        apply_to_fresh_model::<M>(&ov)?;
    }
    let mut x = String::new();
    let w = &mut x;
    write_header(w, info);
    write_unit_definitions(w, info);
    write_type_definitions(w, info);
    write_log_categories(w, info);
    write_default_experiment(w, info);
    write_model_variables(w, info, &ov);
    write_model_structure(w, info);
    let _ = writeln!(w, "</fmiModelDescription>");
    Ok(x)
}

/// Sets the overrides on a fresh model and initialises it: the table's ranges are checked already, this
/// catches what only the model knows (its own checks, combinations of values).
pub(crate) fn apply_to_fresh_model<M: Model>(ov: &[(&'static Variable, f64)]) -> Result<(), String> {
    let mut m = M::instantiate(None).map_err(|e| e.message)?;
    for (var, v) in ov {
        let r = match var.ty {
            VarType::Real => m.set_real(var.vr, *v),
            VarType::Integer | VarType::Enumeration(_) => m.set_integer(var.vr, *v as i32),
            VarType::Boolean => m.set_boolean(var.vr, *v != 0.0),
        };
        r.map_err(|e| format!("'{}' = {v}: {}", var.name, e.message))?;
    }
    m.initialize(M::INFO.default_experiment.0).map_err(|e| format!("with these values: {}", e.message))
}

/// The XML declaration, the opening tag of the root element, and the CoSimulation capabilities.
fn write_header(w: &mut String, info: &ModelInfo) {
    let _ = writeln!(w, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        w,
        r#"<fmiModelDescription fmiVersion="2.0" modelName="{}" guid="{}" description="{}" version="{}" generationTool="fmi-export (piezo-nanopositioning) {}" variableNamingConvention="flat" numberOfEventIndicators="0">"#,
        esc(info.model_name),
        esc(info.guid),
        esc(info.description),
        esc(info.version),
        env!("CARGO_PKG_VERSION")
    );
    let _ = writeln!(
        w,
        r#"  <CoSimulation modelIdentifier="{}" needsExecutionTool="false" canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="true" canSerializeFMUstate="true" providesDirectionalDerivative="false"/>"#,
        esc(info.model_identifier)
    );
}

pub(crate) fn write_unit_definitions(w: &mut String, info: &ModelInfo) {
    if info.units.is_empty() {
        return;
    }
    let _ = writeln!(w, "  <UnitDefinitions>");
    for u in info.units {
        let mut base = String::new();
        for (k, e) in [("kg", u.kg), ("m", u.m), ("s", u.s), ("A", u.a)] {
            if e != 0 {
                let _ = write!(base, r#" {k}="{e}""#);
            }
        }
        if u.factor != 1.0 {
            let _ = write!(base, r#" factor="{}""#, xsd_double(u.factor));
        }
        let _ = writeln!(w, r#"    <Unit name="{}"><BaseUnit{base}/></Unit>"#, esc(u.name));
    }
    let _ = writeln!(w, "  </UnitDefinitions>");
}

/// TypeDefinitions: the enumeration types.
fn write_type_definitions(w: &mut String, info: &ModelInfo) {
    if info.enumerations.is_empty() {
        return;
    }
    let _ = writeln!(w, "  <TypeDefinitions>");
    for e in info.enumerations {
        let _ = writeln!(w, r#"    <SimpleType name="{}">"#, esc(e.name));
        let _ = writeln!(w, "      <Enumeration>");
        for (name, value, d) in e.items {
            let _ = writeln!(w, r#"        <Item name="{}" value="{value}" description="{}"/>"#, esc(name), esc(d));
        }
        let _ = writeln!(w, "      </Enumeration>");
        let _ = writeln!(w, "    </SimpleType>");
    }
    let _ = writeln!(w, "  </TypeDefinitions>");
}

/// The layer's own log categories, then the model's.
fn write_log_categories(w: &mut String, info: &ModelInfo) {
    let _ = writeln!(w, "  <LogCategories>");
    for (name, d) in crate::abi::LOG_CATEGORIES.iter().chain(info.log_categories) {
        let _ = writeln!(w, r#"    <Category name="{}" description="{}"/>"#, esc(name), esc(d));
    }
    let _ = writeln!(w, "  </LogCategories>");
}

pub(crate) fn write_default_experiment(w: &mut String, info: &ModelInfo) {
    let (t0, t1, h) = info.default_experiment;
    let _ = writeln!(
        w,
        r#"  <DefaultExperiment startTime="{}" stopTime="{}" stepSize="{}"/>"#,
        xsd_double(t0),
        xsd_double(t1),
        xsd_double(h)
    );
}

/// ModelVariables in table order, each after a comment with its 1-based index (ModelStructure's numbering).
fn write_model_variables(w: &mut String, info: &ModelInfo, ov: &[(&'static Variable, f64)]) {
    let _ = writeln!(w, "  <ModelVariables>");
    for (i, v) in info.variables.iter().enumerate() {
        let _ = writeln!(w, "    <!-- index {} -->", i + 1);
        write_scalar_variable(w, v, start_of(ov, v));
    }
    let _ = writeln!(w, "  </ModelVariables>");
}

/// The start value written for `var`: its last override, else the table's.
pub(crate) fn start_of(ov: &[(&'static Variable, f64)], var: &Variable) -> Option<f64> {
    ov.iter().rev().find(|(o, _)| o.vr == var.vr).map(|(_, v)| *v).or(var.start)
}

/// The `initial` attribute of `v`, decided by the table's start (an override only changes its value).
pub(crate) fn initial_attribute(v: &Variable) -> &'static str {
    // A start on a variable whose default initial is "calculated" needs an explicit initial (FMI 2.0
    // section 2.2.7, the table of allowed combinations): exact where allowed, else approx.
    match (v.causality, v.variability, v.start) {
        (Causality::Output | Causality::Local, _, None) => r#" initial="calculated""#,
        (Causality::Output | Causality::Local, Variability::Discrete | Variability::Continuous, Some(_)) => {
            r#" initial="exact""#
        }
        (Causality::Local | Causality::CalculatedParameter, Variability::Fixed | Variability::Tunable, Some(_)) => {
            r#" initial="approx""#
        }
        _ => "",
    }
}

/// One ScalarVariable with its typed element (Real, Integer, Boolean or Enumeration) and `start`.
fn write_scalar_variable(w: &mut String, v: &Variable, start: Option<f64>) {
    let initial = initial_attribute(v);
    let _ = writeln!(
        w,
        r#"    <ScalarVariable name="{}" valueReference="{}" description="{}" causality="{}" variability="{}"{initial}>"#,
        esc(v.name),
        v.vr,
        esc(v.description),
        causality(v.causality),
        variability(v.variability)
    );
    let mut attrs = String::new();
    if let VarType::Enumeration(t) = v.ty {
        let _ = write!(attrs, r#" declaredType="{}""#, esc(t));
    }
    if let Some(u) = v.unit {
        let _ = write!(attrs, r#" unit="{}""#, esc(u));
    }
    // Integer and Enumeration bounds are xs:int: no decimal point.
    let bound = |m: f64| if v.ty == VarType::Real { xsd_double(m) } else { format!("{}", m as i64) };
    if let Some(m) = v.min {
        let _ = write!(attrs, r#" min="{}""#, bound(m));
    }
    if let Some(m) = v.max {
        let _ = write!(attrs, r#" max="{}""#, bound(m));
    }
    if let Some(s) = start {
        let s = match v.ty {
            VarType::Real => xsd_double(s),
            VarType::Boolean => (if s != 0.0 { "true" } else { "false" }).to_string(),
            _ => format!("{}", s as i64),
        };
        let _ = write!(attrs, r#" start="{s}""#);
    }
    let tag = match v.ty {
        VarType::Real => "Real",
        VarType::Integer => "Integer",
        VarType::Boolean => "Boolean",
        VarType::Enumeration(_) => "Enumeration",
    };
    let _ = writeln!(w, "      <{tag}{attrs}/>");
    let _ = writeln!(w, "    </ScalarVariable>");
}

/// ModelStructure: Outputs, then InitialUnknowns.
fn write_model_structure(w: &mut String, info: &ModelInfo) {
    let _ = writeln!(w, "  <ModelStructure>");
    let outputs: Vec<&Variable> = info.variables.iter().filter(|v| v.causality == Causality::Output).collect();
    if !outputs.is_empty() {
        let _ = writeln!(w, "    <Outputs>");
        for v in &outputs {
            let _ = writeln!(w, "      {}", unknown(info, v));
        }
        let _ = writeln!(w, "    </Outputs>");
    }
    // InitialUnknowns: outputs (initial="calculated"; a constant is exact) and calculated parameters, in
    // index order. Outputs' initial values follow from parameters only, never from inputs, hence the same
    // (empty) input dependencies.
    let initial_unknowns: Vec<&Variable> = info
        .variables
        .iter()
        .filter(|v| {
            (v.causality == Causality::Output && v.variability != Variability::Constant)
                || v.causality == Causality::CalculatedParameter
        })
        .collect();
    if !initial_unknowns.is_empty() {
        let _ = writeln!(w, "    <InitialUnknowns>");
        for v in &initial_unknowns {
            let _ = writeln!(w, "      {}", unknown(info, v).replace(r#" dependenciesKind="dependent""#, ""));
        }
        let _ = writeln!(w, "    </InitialUnknowns>");
    }
    let _ = writeln!(w, "  </ModelStructure>");
}

/// The Unknown element of `v`: its index and, if the table lists them, the indices of the variables it
/// depends on (`dependencies=""`: on none).
fn unknown(info: &ModelInfo, v: &Variable) -> String {
    let index_of = |name: &str| info.variables.iter().position(|v| v.name == name).map(|i| i + 1);
    let i = index_of(v.name).unwrap_or(0);
    match v.dependencies {
        None => format!(r#"<Unknown index="{i}"/>"#),
        Some(deps) => {
            let idx: Vec<String> = deps.iter().filter_map(|d| index_of(d)).map(|d| d.to_string()).collect();
            let kinds = vec!["dependent"; idx.len()].join(" ");
            if idx.is_empty() {
                format!(r#"<Unknown index="{i}" dependencies=""/>"#)
            } else {
                format!(r#"<Unknown index="{i}" dependencies="{}" dependenciesKind="{kinds}"/>"#, idx.join(" "))
            }
        }
    }
}

/// Checks the table for mistakes the standard forbids; returns every problem, not the first.
pub fn check_table(info: &ModelInfo) -> Vec<String> {
    let mut problems = Vec::new();
    let vars = info.variables;
    for (i, v) in vars.iter().enumerate() {
        if vars[..i].iter().any(|w| w.name == v.name) {
            problems.push(format!("duplicate variable name '{}'", v.name));
        }
        if vars[..i].iter().any(|w| w.vr == v.vr) {
            problems.push(format!("duplicate value reference {} ('{}')", v.vr, v.name));
        }
        if !v.name.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
            || !v.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        {
            problems.push(format!("variable name '{}' is not a plain identifier", v.name));
        }
        let needs_start = matches!(v.causality, Causality::Parameter | Causality::Input);
        if needs_start && v.start.is_none() {
            problems.push(format!("'{}' is a parameter or input without a start value", v.name));
        }
        if v.causality == Causality::Output && v.start.is_some() && v.variability != Variability::Constant {
            problems.push(format!("output '{}' is calculated and must not have a start value", v.name));
        }
        if v.variability == Variability::Constant && v.start.is_none() {
            problems.push(format!("constant '{}' without a start value", v.name));
        }
        // The causality/variability combinations FMI 2.0 (section 2.2.7) allows, and type restrictions.
        let bad_combination = match v.causality {
            Causality::Parameter | Causality::CalculatedParameter => {
                !matches!(v.variability, Variability::Fixed | Variability::Tunable)
            }
            Causality::Input => !matches!(v.variability, Variability::Discrete | Variability::Continuous),
            _ => false,
        };
        if bad_combination {
            problems
                .push(format!("'{}': causality {:?} cannot have variability {:?}", v.name, v.causality, v.variability));
        }
        if v.ty != VarType::Real && v.variability == Variability::Continuous {
            problems.push(format!("'{}': only Real variables can be continuous", v.name));
        }
        if v.ty != VarType::Real && v.unit.is_some() {
            problems.push(format!("'{}': only Real variables have a unit", v.name));
        }
        if let (Some(lo), Some(hi)) = (v.min, v.max) {
            if lo > hi {
                problems.push(format!("'{}': min {lo} above max {hi}", v.name));
            }
        }
        if let (VarType::Enumeration(t), Some(s)) = (v.ty, v.start) {
            if info.enumerations.iter().any(|e| e.name == t) && !is_item(info, t, s) {
                problems.push(format!("'{}': start {s} is not an item of {t}", v.name));
            }
        }
        if let Some(u) = v.unit {
            if !info.units.iter().any(|d| d.name == u) {
                problems.push(format!("'{}' uses unit '{u}' that UnitDefinitions does not define", v.name));
            }
        }
        if let VarType::Enumeration(t) = v.ty {
            if !info.enumerations.iter().any(|e| e.name == t) {
                problems.push(format!("'{}' uses undefined enumeration type '{t}'", v.name));
            }
        }
        if let Some(deps) = v.dependencies {
            for d in deps {
                if !vars.iter().any(|w| w.name == *d && w.causality == Causality::Input) {
                    problems.push(format!("'{}' depends on '{d}', which is not an input", v.name));
                }
            }
        }
        if let (Some(s), Some(lo)) = (v.start, v.min) {
            if s < lo {
                problems.push(format!("'{}' start {s} below min {lo}", v.name));
            }
        }
        if let (Some(s), Some(hi)) = (v.start, v.max) {
            if s > hi {
                problems.push(format!("'{}' start {s} above max {hi}", v.name));
            }
        }
    }
    problems
}

/// documentation/index.html: the model's own text, then every variable with its unit, start and meaning.
pub fn documentation_html<M: Model>() -> String {
    documentation_html_for::<M>("FMI 2.0 Co-Simulation")
}

/// documentation/index.html for the interface named `interface` (in its last line).
pub fn documentation_html_for<M: Model>(interface: &str) -> String {
    let info = &M::INFO;
    let mut h = String::new();
    let _ = writeln!(
        h,
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{0}</title>\n<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}table{{border-collapse:collapse}}td,th{{border:1px solid #bbb;padding:2px 6px;text-align:left}}</style></head><body>\n<h1>{0}</h1>\n<p>{1}</p>",
        esc(info.model_name),
        esc(info.description)
    );
    h += info.documentation;
    let _ = writeln!(h, "\n<h2>Variables</h2>\n<table><tr><th>name</th><th>vr</th><th>causality</th><th>variability</th><th>type</th><th>unit</th><th>start</th><th>description</th></tr>");
    for v in info.variables {
        let ty = match v.ty {
            VarType::Real => "Real".to_string(),
            VarType::Integer => "Integer".to_string(),
            VarType::Boolean => "Boolean".to_string(),
            VarType::Enumeration(t) => format!("Enumeration {t}"),
        };
        let start = v.start.map(xsd_double).unwrap_or_else(|| "(calculated)".into());
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(v.name),
            v.vr,
            causality(v.causality),
            variability(v.variability),
            esc(&ty),
            esc(v.unit.unwrap_or("")),
            esc(&start),
            esc(v.description)
        );
    }
    let _ = writeln!(h, "</table>");
    for e in info.enumerations {
        let _ = writeln!(h, "<h3>{}</h3><ul>", esc(e.name));
        for (n, val, d) in e.items {
            let _ = writeln!(h, "<li>{val} = {}: {}</li>", esc(n), esc(d));
        }
        let _ = writeln!(h, "</ul>");
    }
    let _ = writeln!(h, "<p>{interface}, generated by fmi-export {}.</p></body></html>", env!("CARGO_PKG_VERSION"));
    h
}

/// The drift check behind each FMU's `model_description_is_up_to_date` test: the committed file must be
/// what the variable table generates. `UPDATE_MODEL_DESCRIPTION=1 cargo test` rewrites it.
pub fn assert_committed<M: Model>(path: &str) {
    assert_text_committed(path, &model_description::<M>(), M::INFO.model_identifier);
}

/// The committed file `path` must be `generated` (a description of the model `id`).
pub fn assert_text_committed(path: &str, generated: &str, id: &str) {
    if std::env::var_os("UPDATE_MODEL_DESCRIPTION").is_some() {
        std::fs::write(path, generated).unwrap_or_else(|e| panic!("cannot write {path}: {e}"));
        return;
    }
    let committed = std::fs::read_to_string(path).unwrap_or_default();
    if committed != generated {
        let line = committed
            .lines()
            .zip(generated.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(committed.lines().count().min(generated.lines().count()));
        panic!(
            "{path} differs from the variable table of {} (first at line {}).\n  committed: {}\n  generated: {}\n\
             Regenerate it with: UPDATE_MODEL_DESCRIPTION=1 cargo test -p <fmu crate> model_description",
            id,
            line + 1,
            committed.lines().nth(line).unwrap_or("<end of file>"),
            generated.lines().nth(line).unwrap_or("<end of file>")
        );
    }
}
