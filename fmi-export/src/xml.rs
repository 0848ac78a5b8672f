//! modelDescription.xml, generated from a model's variable table: the table is the one source of truth
//! (each FMU crate has a test that fails when the committed `modelDescription/<id>.xml` drifts from it).
use crate::model::{Causality, Model, ModelInfo, VarType, Variability, Variable};
use std::fmt::Write;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// Shortest text that reads back as the same f64.
fn num(v: f64) -> String {
    format!("{v:?}").replace("inf", "INF")
}

fn causality(c: Causality) -> &'static str {
    match c {
        Causality::Parameter => "parameter",
        Causality::CalculatedParameter => "calculatedParameter",
        Causality::Input => "input",
        Causality::Output => "output",
        Causality::Local => "local",
    }
}

fn variability(v: Variability) -> &'static str {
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
        out.push((var, v));
    }
    Ok(out)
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
        let mut m = M::instantiate(None).map_err(|e| e.message)?;
        for (var, v) in &ov {
            let r = match var.ty {
                VarType::Real => m.set_real(var.vr, *v),
                VarType::Integer | VarType::Enumeration(_) => m.set_integer(var.vr, *v as i32),
                VarType::Boolean => m.set_boolean(var.vr, *v != 0.0),
            };
            r.map_err(|e| format!("'{}' = {v}: {}", var.name, e.message))?;
        }
        m.initialize(info.default_experiment.0).map_err(|e| format!("with these values: {}", e.message))?;
    }
    let start_of = |var: &Variable| ov.iter().rev().find(|(o, _)| o.vr == var.vr).map(|(_, v)| *v).or(var.start);

    let mut x = String::new();
    let w = &mut x;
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
    if !info.units.is_empty() {
        let _ = writeln!(w, "  <UnitDefinitions>");
        for u in info.units {
            let mut base = String::new();
            for (k, e) in [("kg", u.kg), ("m", u.m), ("s", u.s), ("A", u.a)] {
                if e != 0 {
                    let _ = write!(base, r#" {k}="{e}""#);
                }
            }
            if u.factor != 1.0 {
                let _ = write!(base, r#" factor="{}""#, num(u.factor));
            }
            let _ = writeln!(w, r#"    <Unit name="{}"><BaseUnit{base}/></Unit>"#, esc(u.name));
        }
        let _ = writeln!(w, "  </UnitDefinitions>");
    }
    if !info.enumerations.is_empty() {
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
    let _ = writeln!(w, "  <LogCategories>");
    for (name, d) in crate::abi::LOG_CATEGORIES.iter().chain(info.log_categories) {
        let _ = writeln!(w, r#"    <Category name="{}" description="{}"/>"#, esc(name), esc(d));
    }
    let _ = writeln!(w, "  </LogCategories>");
    let (t0, t1, h) = info.default_experiment;
    let _ = writeln!(
        w,
        r#"  <DefaultExperiment startTime="{}" stopTime="{}" stepSize="{}"/>"#,
        num(t0),
        num(t1),
        num(h)
    );
    let _ = writeln!(w, "  <ModelVariables>");
    for (i, v) in info.variables.iter().enumerate() {
        let _ = writeln!(w, "    <!-- index {} -->", i + 1);
        let initial = match (v.causality, v.start) {
            (Causality::Output | Causality::Local, None) => r#" initial="calculated""#,
            _ => "",
        };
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
        if let Some(m) = v.min {
            let _ = write!(attrs, r#" min="{}""#, num(m));
        }
        if let Some(m) = v.max {
            let _ = write!(attrs, r#" max="{}""#, num(m));
        }
        if let Some(s) = start_of(v) {
            let s = match v.ty {
                VarType::Real => num(s),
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
    let _ = writeln!(w, "  </ModelVariables>");
    let _ = writeln!(w, "  <ModelStructure>");
    let index_of = |name: &str| info.variables.iter().position(|v| v.name == name).map(|i| i + 1);
    let unknown = |v: &Variable| -> String {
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
    };
    let outputs: Vec<&Variable> = info.variables.iter().filter(|v| v.causality == Causality::Output).collect();
    if !outputs.is_empty() {
        let _ = writeln!(w, "    <Outputs>");
        for v in &outputs {
            let _ = writeln!(w, "      {}", unknown(v));
        }
        let _ = writeln!(w, "    </Outputs>");
        // Outputs are initial="calculated": each is an InitialUnknown. Their initial values follow from
        // parameters only, never from inputs, hence the same (empty) input dependencies.
        let _ = writeln!(w, "    <InitialUnknowns>");
        for v in &outputs {
            let _ = writeln!(w, "      {}", unknown(v).replace(r#" dependenciesKind="dependent""#, ""));
        }
        let _ = writeln!(w, "    </InitialUnknowns>");
    }
    let _ = writeln!(w, "  </ModelStructure>");
    let _ = writeln!(w, "</fmiModelDescription>");
    Ok(x)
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
        if v.causality == Causality::Output && v.start.is_some() {
            problems.push(format!("output '{}' is calculated and must not have a start value", v.name));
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
