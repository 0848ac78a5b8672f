//! SSP 1.0 system descriptions (`SystemStructure.ssd` in a `.ssp` zip with `resources/*.fmu`).
//!
//! The writer emits what OMSimulator runs (docs/design.md, "SSP and OMSimulator"): the literal prefixes `ssd:`,
//! `ssc:`, `ssv:` and `oms:`, the `org.openmodelica` annotation with `FixedStepMaster stepSize` as
//! the first annotation of the system, a typed connector for every connected or bound variable,
//! inline `ssv:ParameterSet`s, names matching `[a-zA-Z][a-zA-Z0-9_]*`, Reals written with full
//! precision as xsd:double (`INF`, `-INF`, `NaN`: [`fmi_export::xml::xsd_double`]). It is valid
//! against the SSP 1.0 schema: an Enumeration connector names its type (`ssc:Enumeration name`), which
//! the root's `ssd:Enumerations` declares with the items of the FMU's modelDescription.xml (OMSimulator
//! reads that section too). The reader is namespace-aware (any prefix), accepts version 1.0 and 2.0
//! (what OMSimulator exports), ignores unknown annotations and String connectors, accepts Enumeration
//! connectors with or without a type name, and reads parameter values inline or from `.ssv` files in
//! the archive.
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::cosim::{Component, Connection, Experiment, Scheme, System, TimeGrid};
use crate::fmu::{unpack, Causality, EnumerationType, Fmu, FmuError, LoadOptions, Value, VarType};

const NS_SSD: &str = "http://ssp-standard.org/SSP1/SystemStructureDescription";
const NS_SSC: &str = "http://ssp-standard.org/SSP1/SystemStructureCommon";
const NS_SSV: &str = "http://ssp-standard.org/SSP1/SystemStructureParameterValues";
const NS_OMS: &str = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd";
/// The harness's own annotation: the co-simulation scheme, the time grid and connection delays,
/// which SSP 1.0 has no place for. OMSimulator ignores it (it reads its own, the first one).
pub const HARNESS_ANNOTATION: &str = "org.piezo-nanopositioning.harness";
const NS_PN: &str = "urn:piezo-nanopositioning:harness:1";
/// The description file inside an .ssp archive.
pub const SSD_NAME: &str = "SystemStructure.ssd";

#[derive(Debug, thiserror::Error)]
pub enum SspError {
    #[error("{}: {problem}", file.display())]
    Invalid { file: PathBuf, problem: String },
    #[error("{}: {source}", file.display())]
    Io { file: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Fmu(#[from] FmuError),
}

/// Connector kind (SSP `kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConnectorKind {
    Input,
    Output,
    Parameter,
    CalculatedParameter,
    Inout,
    Unspecified,
}

impl ConnectorKind {
    fn as_str(self) -> &'static str {
        match self {
            ConnectorKind::Input => "input",
            ConnectorKind::Output => "output",
            ConnectorKind::Parameter => "parameter",
            ConnectorKind::CalculatedParameter => "calculatedParameter",
            ConnectorKind::Inout => "inout",
            ConnectorKind::Unspecified => "unspecified",
        }
    }
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "input" => ConnectorKind::Input,
            "output" => ConnectorKind::Output,
            "parameter" => ConnectorKind::Parameter,
            "calculatedParameter" => ConnectorKind::CalculatedParameter,
            "inout" => ConnectorKind::Inout,
            "unspecified" => ConnectorKind::Unspecified,
            _ => return None,
        })
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Connector {
    pub name: String,
    pub kind: ConnectorKind,
    /// Real, Integer, Boolean or Enumeration (String connectors are skipped when reading).
    pub ty: VarType,
    /// For an Enumeration connector: the name of its type in [`Ssd::enumerations`] (SSP 1.0 requires
    /// it; a file read may lack it).
    pub enumeration: Option<String>,
}

/// An enumeration type of the SSD (`ssd:Enumerations/ssc:Enumeration`), named by Enumeration
/// connectors.
#[derive(Debug, Clone, PartialEq)]
pub struct SspEnumeration {
    pub name: String,
    /// (item name, value)
    pub items: Vec<(String, i32)>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SspComponent {
    pub name: String,
    /// Path of the FMU inside the archive, e.g. `resources/PiezoStage.fmu`.
    pub source: String,
    pub connectors: Vec<Connector>,
    /// Parameter (and start) values bound to this component.
    pub parameters: Vec<(String, Value)>,
}

/// The content of a SystemStructure.ssd.
#[derive(Debug, Clone, PartialEq)]
pub struct Ssd {
    /// SystemStructureDescription name.
    pub name: String,
    /// The `version` attribute ("1.0" when written here).
    pub version: String,
    /// The system element's name.
    pub system_name: String,
    pub components: Vec<SspComponent>,
    pub connections: Vec<Connection>,
    /// The enumeration types the connectors name (the root's `ssd:Enumerations`).
    pub enumerations: Vec<SspEnumeration>,
    pub start_time: Option<f64>,
    pub stop_time: Option<f64>,
    /// FixedStepMaster stepSize of the org.openmodelica annotation.
    pub step_size: Option<f64>,
    /// The file has OMSimulator's fixed-step master annotation (`oms-ma`).
    pub oms_master: bool,
    /// The harness annotation's scheme and time grid, when present.
    pub scheme: Option<Scheme>,
    pub time_grid: Option<TimeGrid>,
}

impl Ssd {
    /// How to run this system: the harness annotation's scheme and grid; else, for a file with
    /// OMSimulator's fixed-step master and no harness annotation, OMSimulator's own semantics
    /// (Jacobi, accumulated time); else the defaults. Returns why, for reports.
    pub fn run_semantics(&self) -> (Scheme, TimeGrid, &'static str) {
        match (self.scheme, self.time_grid, self.oms_master) {
            (Some(s), g, _) => (s, g.unwrap_or_default(), "the SSP's harness annotation"),
            (None, Some(g), _) => (Scheme::default(), g, "the SSP's harness annotation"),
            (None, None, true) => {
                (Scheme::Jacobi, TimeGrid::Accumulate, "OMSimulator's fixed-step master (the SSP's oms-ma annotation)")
            }
            (None, None, false) => (Scheme::default(), TimeGrid::default(), "the defaults"),
        }
    }
}

fn valid_name(s: &str) -> bool {
    let mut c = s.chars();
    matches!(c.next(), Some(f) if f.is_ascii_alphabetic()) && c.all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;").replace('\'', "&apos;")
}

fn type_tag(ty: VarType) -> &'static str {
    match ty {
        VarType::Real => "Real",
        VarType::Integer => "Integer",
        VarType::Boolean => "Boolean",
        VarType::Enumeration => "Enumeration",
        VarType::String => "String",
    }
}

/// Reals in xsd:double form, the same spelling as the FMUs' modelDescription.xml.
use fmi_export::xml::xsd_double as fmt_real;

impl Ssd {
    /// Serialize to OMSimulator-compatible SSD text. Errors on names OMSimulator would reject,
    /// on String connectors, and on a missing step size (OMSimulator hangs without one).
    pub fn to_xml(&self) -> Result<String, String> {
        let step = self.check_writable()?;
        let mut x = String::new();
        x.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
        x.push_str(&format!(
            "<ssd:SystemStructureDescription xmlns:ssc=\"{NS_SSC}\" xmlns:ssd=\"{NS_SSD}\" xmlns:ssv=\"{NS_SSV}\" xmlns:oms=\"{NS_OMS}\" name=\"{}\" version=\"1.0\">\n",
            esc(&self.name)
        ));
        x.push_str(&format!("  <ssd:System name=\"{}\">\n", esc(&self.system_name)));
        x.push_str("    <ssd:Elements>\n");
        for c in &self.components {
            self.write_component(&mut x, c)?;
        }
        x.push_str("    </ssd:Elements>\n");
        self.write_connections(&mut x);
        self.write_system_annotations(&mut x, step);
        x.push_str("  </ssd:System>\n");
        // After the system, before DefaultExperiment (the schema's sequence).
        self.write_enumerations(&mut x);
        self.write_default_experiment(&mut x);
        x.push_str("</ssd:SystemStructureDescription>\n");
        Ok(x)
    }

    /// The checks of the whole description, made before any component's: returns the step size.
    fn check_writable(&self) -> Result<f64, String> {
        let step = self.step_size.ok_or("the SSD needs a step size (OMSimulator's FixedStepMaster stepSize)")?;
        if !(step.is_finite() && step > 0.0) {
            return Err(format!("step size must be positive, got {step}"));
        }
        for n in [&self.name, &self.system_name] {
            if !valid_name(n) {
                return Err(format!("name '{n}' does not match [a-zA-Z][a-zA-Z0-9_]*"));
            }
        }
        for (i, e) in self.enumerations.iter().enumerate() {
            if self.enumerations[..i].iter().any(|f| f.name == e.name) {
                return Err(format!("enumeration '{}' is declared twice (SSP 1.0: names are unique)", e.name));
            }
            if e.items.is_empty() {
                return Err(format!("enumeration '{}' has no items (SSP 1.0 requires at least one)", e.name));
            }
        }
        Ok(step)
    }

    /// One ssd:Component: its connectors, then its parameter values inline.
    fn write_component(&self, x: &mut String, c: &SspComponent) -> Result<(), String> {
        if !valid_name(&c.name) {
            return Err(format!("component name '{}' does not match [a-zA-Z][a-zA-Z0-9_]*", c.name));
        }
        x.push_str(&format!(
            "      <ssd:Component name=\"{}\" type=\"application/x-fmu-sharedlibrary\" source=\"{}\">\n",
            esc(&c.name),
            esc(&c.source)
        ));
        x.push_str("        <ssd:Connectors>\n");
        for k in &c.connectors {
            x.push_str(&self.connector_xml(c, k)?);
        }
        x.push_str("        </ssd:Connectors>\n");
        if !c.parameters.is_empty() {
            write_parameter_set(x, c);
        }
        x.push_str("      </ssd:Component>\n");
        Ok(())
    }

    /// The line of connector `k` of component `c`, or why SSP 1.0 or OMSimulator refuses it.
    fn connector_xml(&self, c: &SspComponent, k: &Connector) -> Result<String, String> {
        if k.ty == VarType::String {
            return Err(format!("{}.{}: OMSimulator rejects String connectors", c.name, k.name));
        }
        if k.kind == ConnectorKind::Unspecified {
            return Err(format!(
                "{}.{}: connector kind 'unspecified' is not SSP 1.0 (input, output, parameter, \
                 calculatedParameter or inout)",
                c.name, k.name
            ));
        }
        // SSP 1.0: ssc:Enumeration's required `name` refers to an enumeration of the root's
        // ssd:Enumerations.
        let type_name = match (k.ty, &k.enumeration) {
            (VarType::Enumeration, Some(t)) if self.enumerations.iter().any(|e| &e.name == t) => {
                format!(" name=\"{}\"", esc(t))
            }
            (VarType::Enumeration, Some(t)) => {
                return Err(format!(
                    "{}.{}: enumeration '{t}' is not declared in the SSD's enumerations",
                    c.name, k.name
                ))
            }
            (VarType::Enumeration, None) => {
                return Err(format!(
                    "{}.{}: an Enumeration connector needs the name of its enumeration type (SSP 1.0)",
                    c.name, k.name
                ))
            }
            _ => String::new(),
        };
        Ok(format!(
            "          <ssd:Connector name=\"{}\" kind=\"{}\"><ssc:{}{type_name}/></ssd:Connector>\n",
            esc(&k.name),
            k.kind.as_str(),
            type_tag(k.ty)
        ))
    }

    fn write_connections(&self, x: &mut String) {
        // The schema wants at least one ssd:Connection inside ssd:Connections: none, no element.
        if !self.connections.is_empty() {
            x.push_str("    <ssd:Connections>\n");
        }
        for c in &self.connections {
            x.push_str(&format!(
                "      <ssd:Connection startElement=\"{}\" startConnector=\"{}\" endElement=\"{}\" endConnector=\"{}\"/>\n",
                esc(&c.from.0),
                esc(&c.from.1),
                esc(&c.to.0),
                esc(&c.to.1)
            ));
        }
        if !self.connections.is_empty() {
            x.push_str("    </ssd:Connections>\n");
        }
    }

    /// The system's annotations: OMSimulator's fixed-step master, then ours when there is
    /// anything SSP 1.0 cannot say (scheme, time grid, delays).
    fn write_system_annotations(&self, x: &mut String, step: f64) {
        // OMSimulator needs this as the first annotation of the system (docs/design.md, "SSP and OMSimulator").
        x.push_str("    <ssd:Annotations>\n      <ssc:Annotation type=\"org.openmodelica\">\n        <oms:Annotations>\n          <oms:SimulationInformation>\n");
        x.push_str(&format!(
            "            <oms:FixedStepMaster description=\"oms-ma\" stepSize=\"{}\"/>\n",
            fmt_real(step)
        ));
        x.push_str("          </oms:SimulationInformation>\n        </oms:Annotations>\n      </ssc:Annotation>\n");
        let delays: Vec<&Connection> = self.connections.iter().filter(|c| c.delay > 0).collect();
        if self.scheme.is_some() || self.time_grid.is_some() || !delays.is_empty() {
            x.push_str(&format!("      <ssc:Annotation type=\"{HARNESS_ANNOTATION}\">\n"));
            x.push_str(&format!(
                "        <pn:CoSimulation xmlns:pn=\"{NS_PN}\" scheme=\"{}\" timeGrid=\"{}\">\n",
                self.scheme.unwrap_or_default().as_str(),
                self.time_grid.unwrap_or_default().as_str()
            ));
            for c in delays {
                x.push_str(&format!(
                    "          <pn:Delay startElement=\"{}\" startConnector=\"{}\" endElement=\"{}\" endConnector=\"{}\" samples=\"{}\"/>\n",
                    esc(&c.from.0),
                    esc(&c.from.1),
                    esc(&c.to.0),
                    esc(&c.to.1),
                    c.delay
                ));
            }
            x.push_str("        </pn:CoSimulation>\n      </ssc:Annotation>\n");
        }
        x.push_str("    </ssd:Annotations>\n");
    }

    fn write_enumerations(&self, x: &mut String) {
        if !self.enumerations.is_empty() {
            x.push_str("  <ssd:Enumerations>\n");
            for e in &self.enumerations {
                x.push_str(&format!("    <ssc:Enumeration name=\"{}\">\n", esc(&e.name)));
                for (item, value) in &e.items {
                    x.push_str(&format!("      <ssc:Item name=\"{}\" value=\"{value}\"/>\n", esc(item)));
                }
                x.push_str("    </ssc:Enumeration>\n");
            }
            x.push_str("  </ssd:Enumerations>\n");
        }
    }

    fn write_default_experiment(&self, x: &mut String) {
        if self.start_time.is_some() || self.stop_time.is_some() {
            x.push_str("  <ssd:DefaultExperiment");
            if let Some(t) = self.start_time {
                x.push_str(&format!(" startTime=\"{}\"", fmt_real(t)));
            }
            if let Some(t) = self.stop_time {
                x.push_str(&format!(" stopTime=\"{}\"", fmt_real(t)));
            }
            // OMSimulator 3 warns ("Wrong/deprecated content detected") about a DefaultExperiment
            // without its result-file settings, which it writes itself; readers skip them.
            x.push_str(">\n    <ssd:Annotations>\n      <ssc:Annotation type=\"org.openmodelica\">\n        <oms:Annotations>\n");
            x.push_str(&format!(
                "          <oms:SimulationInformation resultFile=\"{}_res.mat\" loggingInterval=\"0\" bufferSize=\"10\" signalFilter=\".*\"/>\n",
                esc(&self.name)
            ));
            x.push_str("        </oms:Annotations>\n      </ssc:Annotation>\n    </ssd:Annotations>\n  </ssd:DefaultExperiment>\n");
        }
    }

    /// Parse SSD text. `file` names the source in errors; `read_resource` returns the text of a
    /// referenced `.ssv` file (relative path inside the archive).
    pub fn from_xml(
        xml: &str,
        file: &Path,
        read_resource: &dyn Fn(&str) -> Result<String, SspError>,
    ) -> Result<Ssd, SspError> {
        let bad = |problem: String| SspError::Invalid { file: file.to_owned(), problem };
        let doc = roxmltree::Document::parse(xml).map_err(|e| bad(format!("malformed XML ({e})")))?;
        let root = doc.root_element();
        let version = read_version(root, file)?;
        let system = kid(root, NS_SSD, "System").ok_or_else(|| bad("no ssd:System element".into()))?;
        let mut system_params: Vec<(String, Value)> = Vec::new();
        if let Some(pb) = kid(system, NS_SSD, "ParameterBindings") {
            system_params = read_bindings(pb, file, read_resource)?;
        }
        let mut components = read_elements(system, file, read_resource)?;
        bind_system_parameters(&mut components, system_params, file)?;
        let mut connections = read_connections(system, file)?;
        let enumerations = read_enumerations(root);
        let de = kid(root, NS_SSD, "DefaultExperiment");
        let (start_time, stop_time) = (read_number(de, "startTime", file)?, read_number(de, "stopTime", file)?);
        let (step_size, oms_master) = read_fixed_step_master(system, file)?;
        let (scheme, time_grid) = read_harness_annotation(system, &mut connections, file)?;
        Ok(Ssd {
            name: root.attribute("name").unwrap_or_default().to_owned(),
            version,
            system_name: system.attribute("name").unwrap_or_default().to_owned(),
            components,
            connections,
            enumerations,
            start_time,
            stop_time,
            step_size,
            oms_master,
            scheme,
            time_grid,
        })
    }
}

/// The inline ssv:ParameterSet of a component with parameter values.
fn write_parameter_set(x: &mut String, c: &SspComponent) {
    x.push_str(
        "        <ssd:ParameterBindings>\n          <ssd:ParameterBinding>\n            <ssd:ParameterValues>\n",
    );
    x.push_str(&format!(
        "              <ssv:ParameterSet version=\"1.0\" name=\"{}_parameters\">\n                <ssv:Parameters>\n",
        esc(&c.name)
    ));
    for (n, v) in &c.parameters {
        let value = match v {
            Value::Real(r) => format!("<ssv:Real value=\"{}\"/>", fmt_real(*r)),
            Value::Integer(i) => format!("<ssv:Integer value=\"{i}\"/>"),
            Value::Boolean(b) => format!("<ssv:Boolean value=\"{b}\"/>"),
        };
        x.push_str(&format!("                  <ssv:Parameter name=\"{}\">{value}</ssv:Parameter>\n", esc(n)));
    }
    x.push_str("                </ssv:Parameters>\n              </ssv:ParameterSet>\n");
    x.push_str(
        "            </ssd:ParameterValues>\n          </ssd:ParameterBinding>\n        </ssd:ParameterBindings>\n",
    );
}

/// The root must be an ssd:SystemStructureDescription of version 1.0 or 2.0: returns the version.
fn read_version(root: roxmltree::Node<'_, '_>, file: &Path) -> Result<String, SspError> {
    let bad = |problem: String| SspError::Invalid { file: file.to_owned(), problem };
    if !is(root, NS_SSD, "SystemStructureDescription") {
        return Err(bad(format!("root element is <{}>, not ssd:SystemStructureDescription", root.tag_name().name())));
    }
    let version = root.attribute("version").unwrap_or("").to_owned();
    if !matches!(version.as_str(), "1.0" | "2.0") {
        return Err(bad(format!("SSP version \"{version}\" is not supported (1.0 or 2.0)")));
    }
    Ok(version)
}

/// The components of the system's ssd:Elements, in their order.
fn read_elements(
    system: roxmltree::Node<'_, '_>,
    file: &Path,
    read_resource: &dyn Fn(&str) -> Result<String, SspError>,
) -> Result<Vec<SspComponent>, SspError> {
    let bad = |problem: String| SspError::Invalid { file: file.to_owned(), problem };
    let mut components = Vec::new();
    let Some(elements) = kid(system, NS_SSD, "Elements") else {
        return Ok(components);
    };
    for el in elements.children().filter(|n| n.is_element()) {
        if is(el, NS_SSD, "System") {
            return Err(bad(format!("nested system '{}' is not supported", el.attribute("name").unwrap_or("?"))));
        }
        if !is(el, NS_SSD, "Component") {
            continue; // ssd:SignalDictionaryReference and the like carry no FMU
        }
        components.push(read_component(el, file, read_resource)?);
    }
    Ok(components)
}

fn read_component(
    el: roxmltree::Node<'_, '_>,
    file: &Path,
    read_resource: &dyn Fn(&str) -> Result<String, SspError>,
) -> Result<SspComponent, SspError> {
    let bad = |problem: String| SspError::Invalid { file: file.to_owned(), problem };
    let name = el.attribute("name").ok_or_else(|| bad("a component without a name".into()))?.to_owned();
    if let Some(t) = el.attribute("type") {
        if t != "application/x-fmu-sharedlibrary" {
            return Err(bad(format!("component '{name}': type '{t}' is not an FMU")));
        }
    }
    let source = el.attribute("source").ok_or_else(|| bad(format!("component '{name}' has no source")))?.to_owned();
    let mut connectors = Vec::new();
    if let Some(cs) = kid(el, NS_SSD, "Connectors") {
        for c in cs.children().filter(|n| is(*n, NS_SSD, "Connector")) {
            connectors.extend(read_connector(c, &name, file)?);
        }
    }
    let mut parameters = Vec::new();
    if let Some(pb) = kid(el, NS_SSD, "ParameterBindings") {
        parameters = read_bindings(pb, file, read_resource)?;
    }
    Ok(SspComponent { name, source, connectors, parameters })
}

/// A connector of component `component`; None for a String connector.
fn read_connector(c: roxmltree::Node<'_, '_>, component: &str, file: &Path) -> Result<Option<Connector>, SspError> {
    let bad = |problem: String| SspError::Invalid { file: file.to_owned(), problem };
    let cname = c.attribute("name").unwrap_or_default().to_owned();
    let kind = c
        .attribute("kind")
        .and_then(ConnectorKind::parse)
        .ok_or_else(|| bad(format!("connector {component}.{cname}: missing or unknown kind")))?;
    let ty = c.children().filter(|n| n.is_element()).find_map(|t| {
        let ty = match t.tag_name().name() {
            "Real" => VarType::Real,
            "Integer" => VarType::Integer,
            "Boolean" => VarType::Boolean,
            "Enumeration" => VarType::Enumeration,
            "String" => VarType::String,
            _ => return None,
        };
        let enumeration = (ty == VarType::Enumeration).then(|| t.attribute("name").map(str::to_owned)).flatten();
        Some((ty, enumeration))
    });
    Ok(match ty {
        Some((VarType::String, _)) => None, // OMSimulator exports these; we do not use them
        Some((ty, enumeration)) => Some(Connector { name: cname, kind, ty, enumeration }),
        None => Some(Connector { name: cname, kind, ty: VarType::Real, enumeration: None }),
    })
}

/// System-level bindings name "component.variable": each goes to its component's parameters.
fn bind_system_parameters(
    components: &mut [SspComponent],
    system_params: Vec<(String, Value)>,
    file: &Path,
) -> Result<(), SspError> {
    let bad = |problem: String| SspError::Invalid { file: file.to_owned(), problem };
    for (n, v) in system_params {
        let (c, var) = n
            .split_once('.')
            .ok_or_else(|| bad(format!("system parameter '{n}' does not name a component ('component.variable')")))?;
        let comp = components
            .iter_mut()
            .find(|x| x.name == c)
            .ok_or_else(|| bad(format!("system parameter '{n}': no component '{c}'")))?;
        comp.parameters.push((var.to_owned(), v));
    }
    Ok(())
}

/// The system's connections, all without delay (the harness annotation sets delays).
fn read_connections(system: roxmltree::Node<'_, '_>, file: &Path) -> Result<Vec<Connection>, SspError> {
    let bad = |problem: String| SspError::Invalid { file: file.to_owned(), problem };
    let mut connections = Vec::new();
    if let Some(cs) = kid(system, NS_SSD, "Connections") {
        for c in cs.children().filter(|n| is(*n, NS_SSD, "Connection")) {
            let get = |a: &str| c.attribute(a).map(str::to_owned);
            let (Some(sc), Some(ec)) = (get("startConnector"), get("endConnector")) else {
                return Err(bad("a connection without startConnector/endConnector".into()));
            };
            let (Some(se), Some(ee)) = (get("startElement"), get("endElement")) else {
                return Err(bad(format!(
                    "connection {sc} -> {ec}: connections to the system's own connectors are not supported"
                )));
            };
            connections.push(Connection { from: (se, sc), to: (ee, ec), delay: 0 });
        }
    }
    Ok(connections)
}

/// The root's ssd:Enumerations. Read leniently (before this section existed the reader ignored it):
/// an enumeration without a name, or an item without a name or an integer value, is left out.
fn read_enumerations(root: roxmltree::Node<'_, '_>) -> Vec<SspEnumeration> {
    kid(root, NS_SSD, "Enumerations")
        .map(|es| {
            es.children()
                .filter(|n| is(*n, NS_SSC, "Enumeration"))
                .filter_map(|e| {
                    let items = e
                        .children()
                        .filter(|n| is(*n, NS_SSC, "Item"))
                        .filter_map(|it| {
                            Some((it.attribute("name")?.to_owned(), it.attribute("value")?.trim().parse().ok()?))
                        })
                        .collect();
                    Some(SspEnumeration { name: e.attribute("name")?.to_owned(), items })
                })
                .collect()
        })
        .unwrap_or_default()
}

/// Attribute `a` of `n` as a number, None when either is absent.
fn read_number(n: Option<roxmltree::Node<'_, '_>>, a: &str, file: &Path) -> Result<Option<f64>, SspError> {
    let bad = |problem: String| SspError::Invalid { file: file.to_owned(), problem };
    match n.and_then(|n| n.attribute(a)) {
        None => Ok(None),
        Some(s) => s.trim().parse::<f64>().map(Some).map_err(|_| bad(format!("{a}=\"{s}\" is not a number"))),
    }
}

/// The step size and whether the master is OMSimulator's: its annotation, wherever in the
/// system's annotations it is.
fn read_fixed_step_master(system: roxmltree::Node<'_, '_>, file: &Path) -> Result<(Option<f64>, bool), SspError> {
    let fixed = kid(system, NS_SSD, "Annotations").and_then(|a| {
        a.children()
            .filter(|n| is(*n, NS_SSC, "Annotation") && n.attribute("type") == Some("org.openmodelica"))
            .flat_map(|n| n.descendants())
            .find(|n| n.tag_name().name() == "FixedStepMaster")
    });
    let step_size = read_number(fixed, "stepSize", file)?;
    let oms_master = fixed.is_some_and(|f| f.attribute("description").is_none_or(|d| d == "oms-ma"));
    Ok((step_size, oms_master))
}

/// Ours: the scheme and the time grid, returned, and the delays, set on `connections`.
fn read_harness_annotation(
    system: roxmltree::Node<'_, '_>,
    connections: &mut [Connection],
    file: &Path,
) -> Result<(Option<Scheme>, Option<TimeGrid>), SspError> {
    let bad = |problem: String| SspError::Invalid { file: file.to_owned(), problem };
    let ours = kid(system, NS_SSD, "Annotations").and_then(|a| {
        a.children()
            .filter(|n| is(*n, NS_SSC, "Annotation") && n.attribute("type") == Some(HARNESS_ANNOTATION))
            .flat_map(|n| n.descendants())
            .find(|n| n.is_element() && n.tag_name().name() == "CoSimulation")
    });
    let (mut scheme, mut time_grid) = (None, None);
    let Some(cs) = ours else {
        return Ok((scheme, time_grid));
    };
    if let Some(v) = cs.attribute("scheme") {
        scheme = Some(v.parse::<Scheme>().map_err(|e| bad(format!("harness annotation: {e}")))?);
    }
    if let Some(v) = cs.attribute("timeGrid") {
        time_grid = Some(v.parse::<TimeGrid>().map_err(|e| bad(format!("harness annotation: {e}")))?);
    }
    for d in cs.children().filter(|n| n.is_element() && n.tag_name().name() == "Delay") {
        let get = |a: &str| d.attribute(a).unwrap_or_default();
        let samples: u32 = get("samples")
            .trim()
            .parse()
            .map_err(|_| bad(format!("harness annotation: delay samples=\"{}\" is not a count", get("samples"))))?;
        let c = connections
            .iter_mut()
            .find(|c| {
                c.from.0 == get("startElement")
                    && c.from.1 == get("startConnector")
                    && c.to.0 == get("endElement")
                    && c.to.1 == get("endConnector")
            })
            .ok_or_else(|| {
                bad(format!(
                    "harness annotation: a delay on {}.{} -> {}.{}, which is not a connection",
                    get("startElement"),
                    get("startConnector"),
                    get("endElement"),
                    get("endConnector")
                ))
            })?;
        c.delay = samples;
    }
    Ok((scheme, time_grid))
}

fn is(n: roxmltree::Node<'_, '_>, ns: &str, local: &str) -> bool {
    n.is_element() && n.tag_name().name() == local && n.tag_name().namespace().is_none_or(|u| u == ns)
}

fn kid<'a, 'i>(n: roxmltree::Node<'a, 'i>, ns: &str, local: &str) -> Option<roxmltree::Node<'a, 'i>> {
    n.children().find(|c| is(*c, ns, local))
}

fn read_bindings(
    pb: roxmltree::Node<'_, '_>,
    file: &Path,
    read_resource: &dyn Fn(&str) -> Result<String, SspError>,
) -> Result<Vec<(String, Value)>, SspError> {
    let bad = |problem: String| SspError::Invalid { file: file.to_owned(), problem };
    let mut out = Vec::new();
    for b in pb.children().filter(|n| is(*n, NS_SSD, "ParameterBinding")) {
        let prefix = b.attribute("prefix").unwrap_or("");
        let sets: Vec<(String, Vec<(String, Value)>)> = if let Some(src) = b.attribute("source") {
            let text = read_resource(src)?;
            let doc = roxmltree::Document::parse(&text).map_err(|e| bad(format!("{src}: malformed XML ({e})")))?;
            vec![(src.to_owned(), read_parameter_set(doc.root_element(), file)?)]
        } else if let Some(vals) = kid(b, NS_SSD, "ParameterValues") {
            vals.children()
                .filter(|n| is(*n, NS_SSV, "ParameterSet"))
                .map(|s| read_parameter_set(s, file).map(|p| (String::new(), p)))
                .collect::<Result<_, _>>()?
        } else {
            Vec::new()
        };
        for (_, params) in sets {
            out.extend(params.into_iter().map(|(n, v)| (format!("{prefix}{n}"), v)));
        }
    }
    Ok(out)
}

fn read_parameter_set(set: roxmltree::Node<'_, '_>, file: &Path) -> Result<Vec<(String, Value)>, SspError> {
    let bad = |problem: String| SspError::Invalid { file: file.to_owned(), problem };
    if !is(set, NS_SSV, "ParameterSet") {
        return Err(bad(format!("<{}> is not an ssv:ParameterSet", set.tag_name().name())));
    }
    let mut out = Vec::new();
    let Some(params) = kid(set, NS_SSV, "Parameters") else {
        return Ok(out);
    };
    for p in params.children().filter(|n| is(*n, NS_SSV, "Parameter")) {
        let name = p.attribute("name").ok_or_else(|| bad("a parameter without a name".into()))?.to_owned();
        let Some(v) = p.children().find(|n| n.is_element()) else {
            return Err(bad(format!("parameter '{name}' has no value")));
        };
        let text = v.attribute("value").ok_or_else(|| bad(format!("parameter '{name}' has no value attribute")))?;
        let value = match v.tag_name().name() {
            "Real" => text.trim().parse::<f64>().map(Value::Real).ok(),
            "Integer" => text.trim().parse::<i32>().map(Value::Integer).ok(),
            "Boolean" => match text.trim() {
                "true" | "1" => Some(Value::Boolean(true)),
                "false" | "0" => Some(Value::Boolean(false)),
                _ => None,
            },
            "Enumeration" => match text.trim().parse::<i32>() {
                Ok(i) => Some(Value::Integer(i)),
                Err(_) => {
                    return Err(bad(format!(
                    "parameter '{name}': Enumeration by item name ('{text}') is not supported; give its integer value"
                )))
                }
            },
            "String" => continue,
            other => return Err(bad(format!("parameter '{name}': unknown value type ssv:{other}"))),
        }
        .ok_or_else(|| bad(format!("parameter '{name}': '{text}' is not a valid {}", v.tag_name().name())))?;
        out.push((name, value));
    }
    Ok(out)
}

/// A component of a system to write: a name, the FMU file and parameter values.
#[derive(Debug, Clone)]
pub struct WriteComponent {
    pub name: String,
    pub fmu: Fmu,
    pub parameters: Vec<(String, Value)>,
}

/// The name under which `ty` (an enumeration type of FMU `model_identifier`) is declared in `list`:
/// its own name, unless another FMU declared a different type of that name (then
/// `<modelIdentifier>.<name>`, numbered if even that is taken). Identical types are declared once.
fn declare_enumeration(list: &mut Vec<SspEnumeration>, model_identifier: &str, ty: &EnumerationType) -> String {
    let qualified = format!("{model_identifier}.{}", ty.name);
    let candidates = [ty.name.clone(), qualified.clone()].into_iter().chain((2..).map(|n| format!("{qualified}_{n}")));
    for name in candidates {
        match list.iter().find(|e| e.name == name) {
            Some(e) if e.items == ty.items => return name,
            Some(_) => continue,
            None => {
                list.push(SspEnumeration { name: name.clone(), items: ty.items.clone() });
                return name;
            }
        }
    }
    unreachable!("the candidate names are endless")
}

/// Build the SSD for a system: connectors for every connected variable and every bound
/// parameter, typed from the FMUs (an Enumeration connector names its type, declared in the SSD's
/// enumerations with the FMU's items); each FMU stored as `resources/<modelIdentifier>.fmu`.
pub fn describe(
    name: &str,
    components: &[WriteComponent],
    connections: &[Connection],
    exp: &Experiment,
    scheme: Scheme,
) -> Result<Ssd, SspError> {
    let bad = |problem: String| SspError::Invalid { file: PathBuf::from(name), problem };
    let mut out = Vec::new();
    let mut enumerations: Vec<SspEnumeration> = Vec::new();
    for c in components {
        let mut connectors: Vec<Connector> = Vec::new();
        let mut add = |var: &str| -> Result<(), SspError> {
            if connectors.iter().any(|k| k.name == var) {
                return Ok(());
            }
            let v = c.fmu.variable(var)?;
            let kind = match v.causality {
                Causality::Input => ConnectorKind::Input,
                Causality::Output => ConnectorKind::Output,
                Causality::Parameter => ConnectorKind::Parameter,
                Causality::CalculatedParameter => ConnectorKind::CalculatedParameter,
                Causality::Local | Causality::Independent => {
                    return Err(bad(format!(
                        "{}: variable '{}' is {:?}: an SSP 1.0 connector is an input, output, parameter or \
                         calculated parameter of the FMU",
                        c.name, v.name, v.causality
                    )))
                }
            };
            let enumeration = match v.ty {
                VarType::Enumeration => {
                    let ty = c.fmu.enumeration_type(&v.name).ok_or_else(|| {
                        bad(format!(
                            "{}: Enumeration variable '{}' has no type in TypeDefinitions of {}",
                            c.name,
                            v.name,
                            c.fmu.path().display()
                        ))
                    })?;
                    Some(declare_enumeration(&mut enumerations, c.fmu.model_identifier(), ty))
                }
                _ => None,
            };
            connectors.push(Connector { name: v.name.clone(), kind, ty: v.ty, enumeration });
            Ok(())
        };
        for k in connections {
            if k.from.0 == c.name {
                add(&k.from.1)?;
            }
            if k.to.0 == c.name {
                add(&k.to.1)?;
            }
        }
        for (p, _) in &c.parameters {
            add(p)?;
        }
        out.push(SspComponent {
            name: c.name.clone(),
            source: format!("resources/{}.fmu", c.fmu.model_identifier()),
            connectors,
            parameters: c.parameters.clone(),
        });
    }
    for k in connections {
        for e in [&k.from.0, &k.to.0] {
            if !components.iter().any(|c| &c.name == e) {
                return Err(bad(format!("connection refers to unknown component '{e}'")));
            }
        }
    }
    Ok(Ssd {
        name: name.to_owned(),
        version: "1.0".into(),
        system_name: "root".into(),
        components: out,
        connections: connections.to_vec(),
        enumerations,
        start_time: Some(exp.start_time),
        stop_time: Some(exp.stop_time),
        step_size: Some(exp.step),
        oms_master: true,
        scheme: Some(scheme),
        time_grid: Some(exp.grid),
    })
}

/// Write a self-contained .ssp: the SSD and every component's FMU file under resources/.
pub fn write_ssp(path: &Path, ssd: &Ssd, fmus: &[(&str, &Path)]) -> Result<(), SspError> {
    let invalid = |problem: String| SspError::Invalid { file: path.to_owned(), problem };
    let io = |source: std::io::Error| SspError::Io { file: path.to_owned(), source };
    let xml = ssd.to_xml().map_err(invalid)?;
    for c in &ssd.components {
        if !fmus.iter().any(|(s, _)| *s == c.source) {
            return Err(invalid(format!("no FMU file given for {}", c.source)));
        }
    }
    let f = std::fs::File::create(path).map_err(io)?;
    let mut z = zip::ZipWriter::new(f);
    let deflate = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    let stored = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    let zerr = |e: zip::result::ZipError| invalid(format!("cannot write the archive ({e})"));
    z.start_file(SSD_NAME, deflate).map_err(zerr)?;
    z.write_all(xml.as_bytes()).map_err(io)?;
    let mut written: Vec<&str> = Vec::new();
    for (source, file) in fmus {
        if written.contains(source) {
            continue;
        }
        unpack::safe_relative_path(source)
            .ok()
            .flatten()
            .ok_or_else(|| invalid(format!("resource path '{source}' is not a safe relative path")))?;
        let bytes = std::fs::read(file).map_err(|source| SspError::Io { file: file.to_path_buf(), source })?;
        z.start_file(*source, stored).map_err(zerr)?;
        z.write_all(&bytes).map_err(io)?;
        written.push(source);
    }
    z.finish().map_err(zerr)?;
    Ok(())
}

/// An unpacked .ssp: its description and its files (removed on drop).
pub struct SspPackage {
    pub ssd: Ssd,
    path: PathBuf,
    dir: tempfile::TempDir,
}

impl SspPackage {
    /// Unpack safely (same rules as FMUs) and parse SystemStructure.ssd.
    pub fn open(path: impl AsRef<Path>, options: &LoadOptions) -> Result<SspPackage, SspError> {
        let path = path.as_ref();
        let dir = unpack::unpack(path, options.temp_parent.as_deref(), &options.limits, SSD_NAME)?;
        let ssd_path = dir.path().join(SSD_NAME);
        let xml = std::fs::read_to_string(&ssd_path).map_err(|e| SspError::Invalid {
            file: path.to_owned(),
            problem: format!("cannot read {SSD_NAME} from the archive ({e})"),
        })?;
        let root = dir.path().to_path_buf();
        let read = |rel: &str| -> Result<String, SspError> {
            let p = resolve(&root, rel, path)?;
            std::fs::read_to_string(&p).map_err(|source| SspError::Io { file: path.join(rel), source })
        };
        let ssd = Ssd::from_xml(&xml, path, &read)?;
        Ok(SspPackage { ssd, path: path.to_owned(), dir })
    }

    /// The unpacked location of a component's FMU.
    pub fn fmu_path(&self, component: &SspComponent) -> Result<PathBuf, SspError> {
        resolve(self.dir.path(), &component.source, &self.path)
    }

    /// Load every FMU and build the system (parameters become start values).
    pub fn system(&self, options: &LoadOptions) -> Result<System, SspError> {
        let mut components = Vec::new();
        for c in &self.ssd.components {
            let fmu = Fmu::load(self.fmu_path(c)?, options)?;
            components.push(Component::fmu(&c.name, fmu, c.parameters.clone()));
        }
        Ok(System { components, connections: self.ssd.connections.clone() })
    }

    /// The experiment the SSD describes (start 0 and stop 1 when absent), if it has a step size,
    /// on the time grid of [`Ssd::run_semantics`].
    pub fn experiment(&self) -> Option<Experiment> {
        let step = self.ssd.step_size?;
        let mut e = Experiment::new(self.ssd.start_time.unwrap_or(0.0), self.ssd.stop_time.unwrap_or(1.0), step);
        e.grid = self.ssd.run_semantics().1;
        Some(e)
    }
}

/// A source path relative to the archive root (`resources/x.fmu`, `./resources/x.fmu`, or a
/// `file:` URI relative to it), refusing escapes.
fn resolve(root: &Path, source: &str, archive: &Path) -> Result<PathBuf, SspError> {
    let s = source.strip_prefix("file:").unwrap_or(source);
    match unpack::safe_relative_path(s) {
        Ok(Some(rel)) => {
            let p = root.join(rel);
            if p.is_file() {
                Ok(p)
            } else {
                Err(SspError::Invalid {
                    file: archive.to_owned(),
                    problem: format!("'{source}' is not in the archive"),
                })
            }
        }
        Ok(None) | Err(_) => Err(SspError::Invalid {
            file: archive.to_owned(),
            problem: format!("source '{source}' is not a relative path inside the archive"),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn real(name: &str, kind: ConnectorKind) -> Connector {
        Connector { name: name.into(), kind, ty: VarType::Real, enumeration: None }
    }

    fn sample() -> Ssd {
        Ssd {
            name: "closed_loop".into(),
            version: "1.0".into(),
            system_name: "root".into(),
            components: vec![
                SspComponent {
                    name: "controller".into(),
                    source: "resources/StageController.fmu".into(),
                    connectors: vec![
                        real("x_meas", ConnectorKind::Input),
                        real("u", ConnectorKind::Output),
                        Connector {
                            name: "algorithm".into(),
                            kind: ConnectorKind::Parameter,
                            ty: VarType::Enumeration,
                            enumeration: Some("Algorithm".into()),
                        },
                    ],
                    parameters: vec![
                        ("algorithm".into(), Value::Integer(3)),
                        ("lambda".into(), Value::Real(0.1 + 0.2)),
                    ],
                },
                SspComponent {
                    name: "plant".into(),
                    source: "resources/PiezoStage.fmu".into(),
                    connectors: vec![
                        real("u", ConnectorKind::Input),
                        real("x", ConnectorKind::Output),
                        Connector {
                            name: "noise_on".into(),
                            kind: ConnectorKind::Parameter,
                            ty: VarType::Boolean,
                            enumeration: None,
                        },
                    ],
                    parameters: vec![("noise_on".into(), Value::Boolean(false)), ("a0".into(), Value::Real(-2000.0))],
                },
            ],
            connections: vec![
                Connection::new("controller", "u", "plant", "u").delayed(1),
                Connection::new("plant", "x", "controller", "x_meas"),
            ],
            enumerations: vec![SspEnumeration {
                name: "Algorithm".into(),
                items: vec![("PID".into(), 1), ("SMC".into(), 2), ("FOSMC".into(), 3)],
            }],
            start_time: Some(0.0),
            stop_time: Some(2.0),
            step_size: Some(1e-4),
            oms_master: true,
            scheme: Some(Scheme::GaussSeidel),
            time_grid: Some(TimeGrid::Exact),
        }
    }

    fn no_resources(_: &str) -> Result<String, SspError> {
        Err(SspError::Invalid { file: "x".into(), problem: "no resources".into() })
    }

    #[test]
    fn write_read_round_trip() {
        let s = sample();
        let xml = s.to_xml().unwrap();
        assert!(xml.contains("<ssd:SystemStructureDescription xmlns:ssc="));
        assert!(xml.contains("<oms:FixedStepMaster description=\"oms-ma\" stepSize=\"0.0001\"/>"));
        assert!(xml.contains("<ssv:Real value=\"0.30000000000000004\"/>"));
        // The result-file settings OMSimulator expects in DefaultExperiment (read back as nothing).
        let de = &xml[xml.find("<ssd:DefaultExperiment").unwrap()..];
        assert!(
            de.contains("<oms:SimulationInformation resultFile=\"") && de.contains("signalFilter=\".*\"/>"),
            "{de}"
        );
        let back = Ssd::from_xml(&xml, Path::new("t.ssd"), &no_resources).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn enumerations_are_declared_and_named_as_ssp_1_0_requires() {
        let xml = sample().to_xml().unwrap();
        assert!(
            xml.contains(r#"<ssd:Connector name="algorithm" kind="parameter"><ssc:Enumeration name="Algorithm"/>"#),
            "{xml}"
        );
        let decl = "  <ssd:Enumerations>\n    <ssc:Enumeration name=\"Algorithm\">\n      <ssc:Item name=\"PID\" \
                    value=\"1\"/>\n      <ssc:Item name=\"SMC\" value=\"2\"/>\n      <ssc:Item name=\"FOSMC\" \
                    value=\"3\"/>\n    </ssc:Enumeration>\n  </ssd:Enumerations>\n";
        assert!(xml.contains(decl), "{xml}");
        // The schema's order: System, Enumerations, DefaultExperiment.
        let at = |s: &str| xml.find(s).unwrap_or_else(|| panic!("{s} missing"));
        assert!(at("</ssd:System>") < at("<ssd:Enumerations>"));
        assert!(at("</ssd:Enumerations>") < at("<ssd:DefaultExperiment"));
        // OMSimulator's annotation is still the system's first annotation.
        assert!(xml.contains("<ssd:Annotations>\n      <ssc:Annotation type=\"org.openmodelica\">"), "{xml}");
    }

    #[test]
    fn writer_refuses_unnamed_undeclared_duplicate_and_empty_enumerations() {
        let mut s = sample();
        s.components[0].connectors[2].enumeration = None;
        let e = s.to_xml().unwrap_err();
        assert!(e.contains("controller.algorithm") && e.contains("needs the name of its enumeration"), "{e}");
        let mut s = sample();
        s.components[0].connectors[2].enumeration = Some("Other".into());
        let e = s.to_xml().unwrap_err();
        assert!(e.contains("controller.algorithm") && e.contains("'Other' is not declared"), "{e}");
        let mut s = sample();
        s.enumerations.push(s.enumerations[0].clone());
        assert!(s.to_xml().unwrap_err().contains("'Algorithm' is declared twice"));
        let mut s = sample();
        s.enumerations[0].items.clear();
        assert!(s.to_xml().unwrap_err().contains("'Algorithm' has no items"));
    }

    #[test]
    fn same_enumeration_name_with_other_items_gets_a_qualified_name() {
        let ty = |name: &str, items: &[(&str, i32)]| EnumerationType {
            name: name.into(),
            items: items.iter().map(|(n, v)| (n.to_string(), *v)).collect(),
        };
        let mut list = Vec::new();
        let a = ty("Mode", &[("on", 1), ("off", 2)]);
        let b = ty("Mode", &[("fast", 1)]);
        assert_eq!(declare_enumeration(&mut list, "A", &a), "Mode");
        assert_eq!(declare_enumeration(&mut list, "A2", &a), "Mode", "identical types are declared once");
        assert_eq!(declare_enumeration(&mut list, "B", &b), "B.Mode");
        assert_eq!(declare_enumeration(&mut list, "B", &ty("Mode", &[("slow", 1)])), "B.Mode_2");
        assert_eq!(declare_enumeration(&mut list, "B", &b), "B.Mode");
        let names: Vec<&str> = list.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, ["Mode", "B.Mode", "B.Mode_2"]);
    }

    #[test]
    fn infinity_and_nan_are_written_as_xsd_doubles_and_read_back() {
        let mut s = sample();
        s.components[1].parameters = vec![
            ("a".into(), Value::Real(f64::INFINITY)),
            ("b".into(), Value::Real(f64::NEG_INFINITY)),
            ("c".into(), Value::Real(f64::NAN)),
            ("d".into(), Value::Real(-0.0)),
            ("e".into(), Value::Real(1e-300)),
        ];
        let xml = s.to_xml().unwrap();
        for v in [r#"value="INF""#, r#"value="-INF""#, r#"value="NaN""#, r#"value="-0.0""#, r#"value="1e-300""#] {
            assert!(xml.contains(&format!("<ssv:Real {v}/>")), "{v}: {xml}");
        }
        assert!(!xml.contains("inf\""), "{xml}");
        let back = Ssd::from_xml(&xml, Path::new("t.ssd"), &no_resources).unwrap();
        let p = &back.components[1].parameters;
        assert_eq!(p[0].1, Value::Real(f64::INFINITY));
        assert_eq!(p[1].1, Value::Real(f64::NEG_INFINITY));
        assert!(matches!(p[2].1, Value::Real(v) if v.is_nan()));
        assert!(matches!(p[3].1, Value::Real(v) if v == 0.0 && v.is_sign_negative()));
        assert_eq!(p[4].1, Value::Real(1e-300));
        // Files from before (Rust's `inf`) still read.
        let old = xml.replace(r#"value="INF""#, r#"value="inf""#).replace(r#"value="-INF""#, r#"value="-inf""#);
        let back = Ssd::from_xml(&old, Path::new("t.ssd"), &no_resources).unwrap();
        assert_eq!(back.components[1].parameters[..2], p[..2]);
    }

    #[test]
    fn reader_tolerates_other_prefixes_versions_annotations_and_string_connectors() {
        let xml = r#"<?xml version="1.0"?>
<a:SystemStructureDescription xmlns:a="http://ssp-standard.org/SSP1/SystemStructureDescription"
   xmlns:c="http://ssp-standard.org/SSP1/SystemStructureCommon"
   xmlns:v="http://ssp-standard.org/SSP1/SystemStructureParameterValues" name="m" version="2.0">
  <a:System name="sys">
    <a:Annotations>
      <c:Annotation type="com.example.other"><anything xmlns="urn:x"><FixedStepMaster stepSize="9"/></anything></c:Annotation>
      <c:Annotation type="org.openmodelica"><oms:Annotations xmlns:oms="urn:oms"><oms:SimulationInformation>
        <oms:FixedStepMaster description="oms-ma" stepSize="0.001"/></oms:SimulationInformation></oms:Annotations></c:Annotation>
    </a:Annotations>
    <a:ParameterBindings><a:ParameterBinding><a:ParameterValues>
      <v:ParameterSet version="1.0" name="top"><v:Parameters>
        <v:Parameter name="p.k"><v:Real value="2.5"/></v:Parameter>
      </v:Parameters></v:ParameterSet></a:ParameterValues></a:ParameterBinding></a:ParameterBindings>
    <a:Elements>
      <a:Component name="p" source="resources/P.fmu">
        <a:Connectors>
          <a:Connector name="y" kind="output"><c:Real/></a:Connector>
          <a:Connector name="label" kind="output"><c:String/></a:Connector>
          <a:Connector name="mode" kind="parameter"><c:Enumeration/></a:Connector>
          <a:Connector name="mode2" kind="parameter"><c:Enumeration name="M"/></a:Connector>
        </a:Connectors>
        <a:ParameterBindings><a:ParameterBinding prefix="" source="resources/p.ssv"/></a:ParameterBindings>
      </a:Component>
    </a:Elements>
  </a:System>
  <a:Enumerations><c:Enumeration name="M"><c:Item name="x" value="1"/><c:Item name="y" value=" 7 "/></c:Enumeration>
    <c:Enumeration><c:Item name="nameless" value="1"/></c:Enumeration></a:Enumerations>
  <a:DefaultExperiment startTime="0.5"/>
</a:SystemStructureDescription>"#;
        let ssv = r#"<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="p">
  <ssv:Parameters><ssv:Parameter name="n"><ssv:Integer value="4"/></ssv:Parameter>
  <ssv:Parameter name="mode"><ssv:Enumeration value="2"/></ssv:Parameter></ssv:Parameters></ssv:ParameterSet>"#;
        let read = |rel: &str| -> Result<String, SspError> {
            assert_eq!(rel, "resources/p.ssv");
            Ok(ssv.to_owned())
        };
        let s = Ssd::from_xml(xml, Path::new("m.ssd"), &read).unwrap();
        assert_eq!(s.version, "2.0");
        assert_eq!(s.step_size, Some(0.001));
        assert_eq!(s.start_time, Some(0.5));
        assert_eq!(s.stop_time, None);
        let p = &s.components[0];
        assert_eq!(p.connectors.len(), 3, "String connector skipped");
        // An Enumeration connector without the (SSP 1.0 required) type name is still read, and one with.
        assert_eq!((p.connectors[1].ty, p.connectors[1].enumeration.as_deref()), (VarType::Enumeration, None));
        assert_eq!(p.connectors[2].enumeration.as_deref(), Some("M"));
        assert_eq!(
            s.enumerations,
            vec![SspEnumeration { name: "M".into(), items: vec![("x".into(), 1), ("y".into(), 7)] }],
            "the nameless enumeration is left out"
        );
        assert_eq!(
            p.parameters,
            vec![("n".into(), Value::Integer(4)), ("mode".into(), Value::Integer(2)), ("k".into(), Value::Real(2.5))]
        );
    }

    #[test]
    fn reader_errors_name_the_problem() {
        let f = Path::new("bad.ssd");
        let e = Ssd::from_xml("<x/>", f, &no_resources).unwrap_err().to_string();
        assert!(e.contains("bad.ssd") && e.contains("not ssd:SystemStructureDescription"), "{e}");
        let mut s = sample().to_xml().unwrap();
        s = s.replace("version=\"1.0\">\n  <ssd:System", "version=\"3.1\">\n  <ssd:System");
        let e = Ssd::from_xml(&s, f, &no_resources).unwrap_err().to_string();
        assert!(e.contains("\"3.1\""), "{e}");
        let e = Ssd::from_xml("<ssd:Sys", f, &no_resources).unwrap_err().to_string();
        assert!(e.contains("malformed XML"), "{e}");
    }

    #[test]
    fn writer_refuses_what_omsimulator_rejects() {
        let mut s = sample();
        s.components[0].name = "bad name".into();
        assert!(s.to_xml().unwrap_err().contains("bad name"));
        let mut s = sample();
        s.step_size = None;
        assert!(s.to_xml().unwrap_err().contains("step size"));
        let mut s = sample();
        s.components[1].connectors[0].ty = VarType::String;
        assert!(s.to_xml().unwrap_err().contains("String"));
    }

    #[test]
    fn writer_leaves_out_what_the_ssp_1_0_schema_forbids() {
        // No kind "unspecified" in SSP 1.0.
        let mut s = sample();
        s.components[1].connectors[0].kind = ConnectorKind::Unspecified;
        let e = s.to_xml().unwrap_err();
        assert!(e.contains("plant.u") && e.contains("'unspecified' is not SSP 1.0"), "{e}");
        // An empty ssd:Connections is invalid: no connections, no element (and it reads back).
        let mut s = sample();
        s.connections.clear();
        let xml = s.to_xml().unwrap();
        assert!(!xml.contains("Connections"), "{xml}");
        assert_eq!(Ssd::from_xml(&xml, Path::new("t.ssd"), &no_resources).unwrap(), s);
    }
}
