//! The FMI 3.0 modelDescription.xml from a variable table: the FMI 2.0 table's types under FMI 3.0 names,
//! the independent variable, ModelStructure by value reference, the Scheduled Execution clock and its
//! clocked variables, overrides, and `check_table3` on tables that collide with the layer's variables.
mod common; // every test binary links the C logger, which needs its Rust half
#[path = "common/models.rs"]
mod models;

use fmi_export::xml3::{check_table3, model_description3, model_description3_with, Interface, TIME_VR};
use fmi_export::{InputClock, Model, ModelInfo, Variable};
use models::{vr, Basic, Panicky};
use roxmltree::{Document, Node};

fn var<'a, 'i>(root: Node<'a, 'i>, name: &str) -> Node<'a, 'i> {
    root.descendants()
        .find(|n| n.parent().is_some_and(|p| p.has_tag_name("ModelVariables")) && n.attribute("name") == Some(name))
        .unwrap_or_else(|| panic!("no variable {name}"))
}

fn structure<'a, 'i>(root: Node<'a, 'i>, tag: &str) -> Vec<Node<'a, 'i>> {
    root.descendants().filter(|n| n.has_tag_name(tag)).collect()
}

#[test]
fn co_simulation_description_maps_the_table() {
    let xml = model_description3::<Basic>(Interface::CoSimulation).unwrap();
    let doc = Document::parse(&xml).unwrap_or_else(|e| panic!("not well-formed: {e}\n{xml}"));
    let root = doc.root_element();
    assert_eq!(root.attribute("fmiVersion"), Some("3.0"));
    assert_eq!(root.attribute("instantiationToken"), Some(models::BASIC_GUID));
    let cs = root.children().find(|c| c.has_tag_name("CoSimulation")).expect("CoSimulation");
    assert_eq!(cs.attribute("hasEventMode"), Some("false"));
    assert_eq!(cs.attribute("canSerializeFMUState"), Some("true"));
    assert!(root.children().all(|c| !c.has_tag_name("ScheduledExecution")));
    // The table's types under their FMI 3.0 names, with the same attributes.
    let (u, count, enabled, mode) = (var(root, "u"), var(root, "count"), var(root, "enabled"), var(root, "mode"));
    assert_eq!((u.tag_name().name(), u.attribute("unit"), u.attribute("start")), ("Float64", Some("V"), Some("0.0")));
    assert_eq!((count.tag_name().name(), count.attribute("initial")), ("Int32", Some("calculated")));
    assert_eq!((enabled.tag_name().name(), enabled.attribute("start")), ("Boolean", Some("true")));
    assert_eq!((mode.tag_name().name(), mode.attribute("declaredType")), ("Enumeration", Some("Mode")));
    let items: Vec<_> = structure(root, "EnumerationType")[0].children().filter(|c| c.is_element()).collect();
    assert_eq!(items.iter().map(|i| i.attribute("value").unwrap()).collect::<Vec<_>>(), ["1", "2", "4"]);
    // time: the one independent variable.
    let time = var(root, "time");
    assert_eq!(time.attribute("causality"), Some("independent"));
    assert_eq!(time.attribute("valueReference"), Some(TIME_VR.to_string().as_str()));
    // Outputs by value reference: y depends on u (vr 2), x on nothing.
    let outputs = structure(root, "Output");
    let y = outputs.iter().find(|o| o.attribute("valueReference") == Some(&vr::Y.to_string())).unwrap();
    assert_eq!((y.attribute("dependencies"), y.attribute("dependenciesKind")), (Some("2"), Some("dependent")));
    let x = outputs.iter().find(|o| o.attribute("valueReference") == Some(&vr::X.to_string())).unwrap();
    assert_eq!(x.attribute("dependencies"), Some(""));
    assert_eq!(structure(root, "InitialUnknown").len(), outputs.len());
    assert!(structure(root, "Clock").is_empty());
}

#[test]
fn scheduled_execution_description_has_the_clock_and_clocked_io() {
    let xml = model_description3::<Basic>(Interface::ScheduledExecution).unwrap();
    let doc = Document::parse(&xml).unwrap();
    let root = doc.root_element();
    assert!(root.children().any(|c| c.has_tag_name("ScheduledExecution")));
    assert!(root.children().all(|c| !c.has_tag_name("CoSimulation")));
    let tick = var(root, "tick");
    assert_eq!(tick.tag_name().name(), "Clock");
    assert_eq!(
        (tick.attribute("causality"), tick.attribute("intervalVariability"), tick.attribute("intervalDecimal")),
        (Some("input"), Some("constant"), Some("0.1"))
    );
    // Inputs and outputs tick with the clock; parameters do not.
    for name in ["u", "y", "x", "count", "enabled"] {
        let v = var(root, name);
        assert_eq!((v.attribute("clocks"), v.attribute("variability")), (Some("100"), Some("discrete")), "{name}");
    }
    assert_eq!(var(root, "gain").attribute("clocks"), None);
    // A clocked output has no initial value to compute; within a tick, every output depends on every
    // input (u = 2, enabled = 6), whatever the table says of a co-simulation step.
    assert!(structure(root, "InitialUnknown").is_empty());
    let outputs = structure(root, "Output");
    assert_eq!(outputs.len(), 4);
    for o in outputs {
        let deps = (o.attribute("dependencies"), o.attribute("dependenciesKind"));
        assert_eq!(deps, (Some("2 6"), Some("dependent dependent")), "{:?}", o.attribute("valueReference"));
    }
}

#[test]
fn overrides_and_a_model_without_a_clock() {
    let xml = model_description3_with::<Basic>(Interface::CoSimulation, "gain = 3.5\nmode = 4").unwrap();
    let doc = Document::parse(&xml).unwrap();
    assert_eq!(var(doc.root_element(), "gain").attribute("start"), Some("3.5"));
    assert_eq!(var(doc.root_element(), "mode").attribute("start"), Some("4"));
    let e = model_description3_with::<Basic>(Interface::CoSimulation, "mode = 3").unwrap_err();
    assert!(e.contains("not an item of Mode"), "{e}");
    let e = model_description3::<Panicky>(Interface::ScheduledExecution).unwrap_err();
    assert!(e.contains("no Scheduled Execution interface"), "{e}");
}

#[test]
fn check_table3_finds_collisions_with_the_layers_variables() {
    // Basic's gain has value reference 0, time's: its FMI 3.0 description would be invalid.
    let problems = check_table3(&Basic::INFO, Basic::SCHEDULED.as_ref());
    assert_eq!(problems.len(), 1, "{problems:?}");
    assert!(problems[0].contains("'gain' (0) collides with the FMI 3.0 variable 'time'"), "{problems:?}");
    const VARS: &[Variable] = &[Variable::parameter("time", 5, 1.0), Variable::input("u", 7, 0.0)];
    let info = ModelInfo { variables: VARS, ..Basic::INFO };
    let clock = InputClock { name: "clk", vr: 7, interval: 0.0, description: "" };
    let problems = check_table3(&info, Some(&clock));
    assert_eq!(problems.len(), 3, "{problems:?}");
    assert!(problems.iter().any(|p| p.contains("'time' (5) collides")), "{problems:?}");
    assert!(problems.iter().any(|p| p.contains("'u' (7) collides with the FMI 3.0 variable 'clk'")), "{problems:?}");
    assert!(problems.iter().any(|p| p.contains("interval 0 is not positive")), "{problems:?}");
}
