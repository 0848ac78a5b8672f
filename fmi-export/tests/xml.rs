//! modelDescription.xml generated from a variable table: well-formed, what importers check
//! (docs/design.md, "FMI pitfalls"), start-value overrides, and `check_table` on a deliberately broken table.
mod common; // every test binary links the C logger, which needs its Rust half
#[path = "common/models.rs"]
mod models;

use fmi_export::xml::{check_table, model_description, model_description_with};
use fmi_export::{Causality, EnumType, ModelInfo, Unit, VarType, Variability, Variable};
use models::Basic;
use roxmltree::{Document, Node};
use std::collections::HashMap;

fn child<'a, 'i>(n: Node<'a, 'i>, tag: &str) -> Node<'a, 'i> {
    n.children().find(|c| c.has_tag_name(tag)).unwrap_or_else(|| panic!("no <{tag}> in <{}>", n.tag_name().name()))
}

fn elements<'a, 'i>(n: Node<'a, 'i>, tag: &str) -> Vec<Node<'a, 'i>> {
    n.children().filter(|c| c.has_tag_name(tag)).collect()
}

/// name -> (1-based index, the ScalarVariable node)
type Vars<'a, 'i> = HashMap<String, (usize, Node<'a, 'i>)>;

fn variables<'a, 'i>(root: Node<'a, 'i>) -> Vars<'a, 'i> {
    elements(child(root, "ModelVariables"), "ScalarVariable")
        .into_iter()
        .enumerate()
        .map(|(i, v)| (v.attribute("name").unwrap().to_string(), (i + 1, v)))
        .collect()
}

/// The typed element (Real, Integer, ...) of a ScalarVariable.
fn typed<'a, 'i>(v: Node<'a, 'i>) -> Node<'a, 'i> {
    v.children().find(|c| c.is_element()).unwrap()
}

#[test]
fn generated_xml_is_well_formed_and_complete() {
    let xml = model_description::<Basic>();
    let doc = Document::parse(&xml).unwrap_or_else(|e| panic!("not well-formed: {e}\n{xml}"));
    let root = doc.root_element();
    assert_root_and_co_simulation(root);

    let vars = variables(root);
    assert_eq!(vars.len(), models::BASIC_VARIABLES.len());
    // The description with markup and '%' survives escaping.
    assert_eq!(vars["u"].1.attribute("description"), Some("input <with> \"markup\" & 100%"));

    assert_units(root, &vars);
    assert_enumerations(root, &vars);
    assert_types_starts_and_initial(&vars);
    assert_model_structure(root, &vars);
    assert_log_categories_and_default_experiment(root);
    assert!(check_table(&<Basic as fmi_export::Model>::INFO).is_empty());
}

fn assert_root_and_co_simulation(root: Node) {
    assert_eq!(root.tag_name().name(), "fmiModelDescription");
    assert_eq!(root.attribute("fmiVersion"), Some("2.0"));
    assert_eq!(root.attribute("guid"), Some(models::BASIC_GUID));
    let cs = child(root, "CoSimulation");
    assert_eq!(cs.attribute("modelIdentifier"), Some("Basic"));
    for flag in ["canHandleVariableCommunicationStepSize", "canGetAndSetFMUstate", "canSerializeFMUstate"] {
        assert_eq!(cs.attribute(flag), Some("true"), "{flag}");
    }
    assert!(root.children().all(|c| !c.has_tag_name("ModelExchange")));
}

/// Every unit used is defined, with its base units and factor.
fn assert_units(root: Node, vars: &Vars) {
    let units: Vec<&str> =
        elements(child(root, "UnitDefinitions"), "Unit").iter().map(|u| u.attribute("name").unwrap()).collect();
    for (name, (_, v)) in vars {
        if let Some(u) = typed(*v).attribute("unit") {
            assert!(units.contains(&u), "{name} uses undefined unit {u}");
        }
    }
    let um = elements(child(root, "UnitDefinitions"), "Unit")
        .into_iter()
        .find(|u| u.attribute("name") == Some("um"))
        .unwrap();
    let base = child(um, "BaseUnit");
    assert_eq!(
        (base.attribute("m"), base.attribute("factor").map(|f| f.parse::<f64>().unwrap())),
        (Some("1"), Some(1e-6))
    );
}

/// The declared enumeration type exists, with its items.
fn assert_enumerations(root: Node, vars: &Vars) {
    let types = elements(child(root, "TypeDefinitions"), "SimpleType");
    let mode = types.iter().find(|t| t.attribute("name") == Some("Mode")).expect("SimpleType Mode");
    let items: Vec<(&str, i32)> = elements(child(*mode, "Enumeration"), "Item")
        .iter()
        .map(|i| (i.attribute("name").unwrap(), i.attribute("value").unwrap().parse().unwrap()))
        .collect();
    assert_eq!(items, vec![("Slow", 1), ("Fast", 2), ("Frozen", 4)]);
    let m = typed(vars["mode"].1);
    assert_eq!(
        (m.tag_name().name(), m.attribute("declaredType"), m.attribute("start")),
        ("Enumeration", Some("Mode"), Some("1"))
    );
}

fn assert_types_starts_and_initial(vars: &Vars) {
    assert_eq!(typed(vars["count"].1).tag_name().name(), "Integer");
    assert_eq!(typed(vars["enabled"].1).tag_name().name(), "Boolean");
    assert_eq!(typed(vars["enabled"].1).attribute("start"), Some("true"));
    assert_eq!(typed(vars["flag"].1).attribute("start"), Some("false"));
    assert_eq!(typed(vars["n_sub"].1).attribute("start"), Some("1"));
    assert_eq!(typed(vars["gain"].1).attribute("start").map(|s| s.parse::<f64>().unwrap()), Some(2.0));
    for (name, (_, v)) in vars {
        let start = typed(*v).attribute("start");
        match v.attribute("causality") {
            Some("output") => {
                assert_eq!(v.attribute("initial"), Some("calculated"), "{name}");
                assert_eq!(start, None, "calculated output {name} must not have a start");
            }
            Some("input") | Some("parameter") => assert!(start.is_some(), "{name} needs a start"),
            _ => {}
        }
        if v.attribute("initial") == Some("calculated") {
            assert_eq!(start, None, "{name}");
        }
    }
    assert_eq!(vars["c"].1.attribute("variability"), Some("constant"));
    assert!(typed(vars["c"].1).attribute("start").is_some());
    assert_eq!(vars["offset"].1.attribute("variability"), Some("fixed"));
    assert_eq!(vars["gain"].1.attribute("variability"), Some("tunable"));
}

/// Every output in Outputs (in index order) and InitialUnknowns; dependencies.
fn assert_model_structure(root: Node, vars: &Vars) {
    let ms = child(root, "ModelStructure");
    let outputs: Vec<usize> = {
        let mut o: Vec<usize> =
            vars.values().filter(|(_, v)| v.attribute("causality") == Some("output")).map(|(i, _)| *i).collect();
        o.sort();
        o
    };
    for section in ["Outputs", "InitialUnknowns"] {
        let unknowns = elements(child(ms, section), "Unknown");
        let idx: Vec<usize> = unknowns.iter().map(|u| u.attribute("index").unwrap().parse().unwrap()).collect();
        assert_eq!(idx, outputs, "{section}");
    }
    let deps = |section: &str, name: &str| {
        let i = vars[name].0.to_string();
        elements(child(ms, section), "Unknown")
            .into_iter()
            .find(|u| u.attribute("index") == Some(i.as_str()))
            .map(|u| {
                (u.attribute("dependencies").map(str::to_string), u.attribute("dependenciesKind").map(str::to_string))
            })
            .unwrap()
    };
    let u_index = vars["u"].0.to_string();
    assert_eq!(deps("Outputs", "y"), (Some(u_index.clone()), Some("dependent".into())));
    assert_eq!(deps("Outputs", "x"), (Some(String::new()), None));
    assert_eq!(deps("Outputs", "count"), (Some(String::new()), None));
    assert_eq!(deps("InitialUnknowns", "x").0, Some(String::new()));
}

/// LogCategories: the layer's own and the model's; the DefaultExperiment's step.
fn assert_log_categories_and_default_experiment(root: Node) {
    let cats: Vec<&str> =
        elements(child(root, "LogCategories"), "Category").iter().map(|c| c.attribute("name").unwrap()).collect();
    for c in ["logStatusWarning", "logStatusError", "logStatusFatal", "logCalls", "logModel"] {
        assert!(cats.contains(&c), "{c} missing from {cats:?}");
    }
    let de = child(root, "DefaultExperiment");
    assert_eq!(de.attribute("stepSize").map(|s| s.parse::<f64>().unwrap()), Some(1e-3));
}

#[test]
fn start_value_overrides() {
    let xml =
        model_description_with::<Basic>("# comment\ngain = 3.25\n mode = 4 \nflag = true\nn_sub=7\noffset = -1e-3")
            .unwrap();
    let doc = Document::parse(&xml).unwrap();
    let vars = variables(doc.root_element());
    let start = |n: &str| typed(vars[n].1).attribute("start").unwrap().to_string();
    assert_eq!(start("gain").parse::<f64>().unwrap(), 3.25);
    assert_eq!(start("offset").parse::<f64>().unwrap(), -1e-3);
    assert_eq!(start("mode"), "4");
    assert_eq!(start("flag"), "true");
    assert_eq!(start("n_sub"), "7");
    assert_eq!(start("u").parse::<f64>().unwrap(), 0.0); // untouched
                                                         // The last of repeated overrides wins.
    let xml = model_description_with::<Basic>("gain = 1\ngain = 5").unwrap();
    assert!(xml.contains(r#"start="5.0""#), "{xml}");
    // Empty overrides are the plain description.
    assert_eq!(model_description_with::<Basic>("").unwrap(), model_description::<Basic>());
}

#[test]
fn bad_overrides_are_rejected_with_the_reason() {
    for (text, part) in [
        ("nope = 1", "'nope'"),
        ("y = 1", "'y' is not a parameter"),
        ("u = 1", "'u' is not a parameter"),
        ("c = 1", "'c' is not a parameter"),
        ("gain = nan", "not finite"),
        ("gain = inf", "not finite"),
        ("gain = abc", "'abc' is not a number"),
        ("gain 2", "expected `name = value`"),
        ("n_sub = 0", "outside"),
        ("offset = 1000", "outside"),
        ("gain = 13", "gain 13"), // the model refuses it at initialisation
        ("mode = 3", "mode"),     // not an item of Mode
        ("n_sub = 2.5", "n_sub"), // not an integer
        ("flag = 2", "flag"),     // not a Boolean
    ] {
        let r = model_description_with::<Basic>(&format!("gain = 2\n{text}"));
        let e = r.err().unwrap_or_else(|| panic!("{text:?} accepted"));
        assert!(e.contains(part), "{text:?}: {e}");
        if !text.starts_with("gain = 13") {
            assert!(e.contains("line 2"), "{text:?}: {e}");
        }
    }
}

const BROKEN_UNITS: &[Unit] = &[Unit::new("V", 1, 2, -3, -1, 1.0)];
const BROKEN_ENUMS: &[EnumType] = &[EnumType { name: "E", items: &[("A", 1, ""), ("B", 2, "")] }];
const BROKEN: ModelInfo = ModelInfo {
    model_name: "Broken",
    model_identifier: "Broken",
    guid: "{broken}",
    description: "",
    version: "0",
    units: BROKEN_UNITS,
    enumerations: BROKEN_ENUMS,
    log_categories: &[],
    variables: &[
        Variable::parameter("a", 0, 1.0),
        Variable::parameter("a", 1, 1.0),   // duplicate name
        Variable::input("b", 0, 0.0),       // duplicate vr
        Variable::input("2bad", 2, 0.0),    // not an identifier
        Variable::input("has.dot", 3, 0.0), // not flat
        Variable { start: None, ..Variable::parameter("p_nostart", 4, 0.0) }, // parameter without start
        Variable { start: Some(1.0), ..Variable::output("out_start", 5) }, // output with start
        Variable::output("out_unit", 6).unit("furlong"), // undefined unit
        Variable::fixed("en", 7, VarType::Enumeration("Nope"), 1.0), // undefined enumeration
        Variable::output("out_dep", 8).depends_on(&["a", "ghost"]), // not inputs
        Variable::parameter("lo", 9, -1.0).min(0.0), // start below min
        Variable::parameter("hi", 10, 5.0).max(1.0), // start above max
        Variable::fixed("en_item", 11, VarType::Enumeration("E"), 3.0), // start not an item
        Variable::input("int_cont", 12, 0.0).ty(VarType::Integer), // Integer cannot be continuous
        Variable::parameter("par_cont", 13, 0.0).variability(Variability::Continuous), // parameter must be fixed/tunable
        Variable::input("in_fixed", 14, 0.0).variability(Variability::Fixed),          // input cannot be fixed
        Variable::parameter("int_unit", 15, 1.0).ty(VarType::Integer).unit("V"),       // only Real has a unit
        Variable::parameter("minmax", 16, 1.0).min(2.0).max(0.0),                      // min > max
        Variable {
            causality: Causality::Parameter,
            ..Variable::parameter("par_const", 17, 0.0).variability(Variability::Constant)
        }, // parameter cannot be constant
    ],
    default_experiment: (0.0, 1.0, 0.1),
    documentation: "",
};

#[test]
fn check_table_reports_every_problem() {
    let problems = check_table(&BROKEN);
    let expect = [
        "duplicate variable name 'a'",
        "duplicate value reference 0 ('b')",
        "'2bad' is not a plain identifier",
        "'has.dot' is not a plain identifier",
        "'p_nostart' is a parameter or input without a start value",
        "output 'out_start'",
        "'out_unit' uses unit 'furlong'",
        "'en' uses undefined enumeration type 'Nope'",
        "'out_dep' depends on 'a', which is not an input",
        "'out_dep' depends on 'ghost'",
        "'lo' start -1 below min 0",
        "'hi' start 5 above max 1",
        "'en_item'",
        "'int_cont'",
        "'par_cont'",
        "'in_fixed'",
        "'int_unit'",
        "'minmax': min 2 above max 0",
        "'minmax' start 1 below min 2",
        "'minmax' start 1 above max 0",
        "'par_const'",
    ];
    for e in expect {
        assert!(problems.iter().any(|p| p.contains(e)), "missing problem {e:?} in {problems:#?}");
    }
    // One problem per entry of the list above: nothing else is flagged (e.g. the good 'a').
    assert_eq!(problems.len(), expect.len(), "{problems:#?}");
}

/// The rarer rows: a local with a start, a calculated parameter, a constant output.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
struct Rare;

impl fmi_export::Model for Rare {
    const INFO: ModelInfo = ModelInfo {
        model_name: "Rare",
        model_identifier: "Rare",
        guid: "{rare}",
        description: "",
        version: "0",
        units: &[],
        enumerations: &[],
        log_categories: &[],
        variables: &[
            Variable::input("u", 0, 0.0),
            Variable { causality: Causality::Local, start: Some(1.0), ..Variable::output("l", 1) },
            Variable {
                causality: Causality::CalculatedParameter,
                ..Variable::output("cp", 2).variability(Variability::Fixed)
            },
            Variable { start: Some(3.0), ..Variable::output("k", 3).variability(Variability::Constant) },
            Variable::output("y", 4).depends_on(&["u"]),
            Variable {
                causality: Causality::Local,
                start: Some(2.0),
                ..Variable::output("lt", 5).variability(Variability::Tunable)
            },
        ],
        default_experiment: (0.0, 1.0, 0.1),
        documentation: "",
    };
    fn instantiate(_: Option<&std::path::Path>) -> fmi_export::ModelResult<Self> {
        Ok(Rare)
    }
    fn get_real(&self, _: u32) -> f64 {
        0.0
    }
    fn set_real(&mut self, _: u32, _: f64) -> fmi_export::ModelResult {
        Ok(())
    }
    fn initialize(&mut self, _: f64) -> fmi_export::ModelResult {
        Ok(())
    }
    fn do_step(&mut self, _: f64, _: f64) -> fmi_export::ModelResult {
        Ok(())
    }
}

#[test]
fn initial_attributes_and_initial_unknowns_of_rarer_rows() {
    assert!(
        check_table(&<Rare as fmi_export::Model>::INFO).is_empty(),
        "{:?}",
        check_table(&<Rare as fmi_export::Model>::INFO)
    );
    let xml = model_description::<Rare>();
    let doc = Document::parse(&xml).unwrap();
    let root = doc.root_element();
    let vars = variables(root);
    let initial = |n: &str| vars[n].1.attribute("initial");
    // Default initial of a local continuous is calculated, which forbids a start: it must say exact; a
    // tunable local only allows approx; a constant's default (exact) needs nothing.
    assert_eq!(initial("l"), Some("exact"));
    assert_eq!(initial("lt"), Some("approx"));
    assert_eq!(initial("k"), None);
    assert_eq!(initial("y"), Some("calculated"));
    let ms = child(root, "ModelStructure");
    let idx = |section: &str| -> Vec<usize> {
        elements(child(ms, section), "Unknown").iter().map(|u| u.attribute("index").unwrap().parse().unwrap()).collect()
    };
    // Outputs: every output, the constant too. InitialUnknowns: calculated outputs and calculated parameters.
    assert_eq!(idx("Outputs"), vec![vars["k"].0, vars["y"].0]);
    assert_eq!(idx("InitialUnknowns"), vec![vars["cp"].0, vars["y"].0]);
}

#[test]
fn reals_are_written_as_xsd_doubles_that_read_back() {
    use fmi_export::xml::xsd_double;
    assert_eq!(xsd_double(f64::INFINITY), "INF");
    assert_eq!(xsd_double(f64::NEG_INFINITY), "-INF");
    assert_eq!(xsd_double(f64::NAN), "NaN");
    assert_eq!(xsd_double(-f64::NAN), "NaN");
    for (v, text) in [(0.1, "0.1"), (-0.0, "-0.0"), (1e-300, "1e-300"), (2.5e20, "2.5e20"), (-2000.0, "-2000.0")] {
        assert_eq!(xsd_double(v), text);
    }
    for v in [f64::INFINITY, f64::NEG_INFINITY, 0.1 + 0.2, f64::MIN_POSITIVE, 5e-324, f64::MAX, -7.25] {
        let back: f64 = xsd_double(v).parse().unwrap();
        assert_eq!(back.to_bits(), v.to_bits(), "{v}");
    }
    assert!(xsd_double(f64::NAN).parse::<f64>().unwrap().is_nan());
}
