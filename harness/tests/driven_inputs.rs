//! Scenario inputs driven over time (`[plant.inputs]`): a disturbance step on `phi` and a payload
//! step on the tunable `m_load` reach the plant FMU at the right step (the FMU loop equals the
//! same loop on the pure models, bit for bit), and every malformed or impossible schedule is an
//! error naming it.
mod paper_support;

use std::process::Command;

use harness::cosim::native::{ModelController, ModelPlant, Reference, Schedule};
use harness::cosim::{Component, System};
use harness::experiment::{prepare, run_prepared, Part, Prepared, RunOptions, Scenario};
use harness::hil::PlantArgs;
use paper_support::scenario_file;
use piezo_models::control::{Algorithm, Controller, ControllerConfig};
use piezo_models::plant::{Plant, PlantConfig};

const BODY: &str = "duration = 0.3\ndelay_samples = 1\n\
    [plant]\nflexure = true\n\
    [plant.inputs]\nphi = { steps = [[0.0, 0.0], [0.1, 500.0]] }\nm_load = { steps = [[0.0, 0.0], [0.2, 0.5]] }\n\
    [controller]\nalgorithm = \"AFOSMC\"\n";
/// BODY without its [plant.inputs] table.
const UNDRIVEN: &str =
    "duration = 0.3\ndelay_samples = 1\n[plant]\nflexure = true\n[controller]\nalgorithm = \"AFOSMC\"\n";

fn prepared(dir: &std::path::Path, body: &str) -> Prepared {
    let s = Scenario::load(&scenario_file(dir, "s.toml", body)).unwrap();
    prepare(&s, &PlantArgs::default(), None).unwrap()
}

#[test]
fn phi_and_payload_steps_through_the_fmus_equal_the_model_loop_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let p = prepared(tmp.path(), BODY);
    let out = run_prepared(&p, &RunOptions { keep_trace: true, ..Default::default() }).unwrap();
    let fmu = out.recording().unwrap();
    let head: Vec<&str> = fmu.columns().iter().map(|c| c.name.as_str()).collect();
    assert!(head.contains(&"phi_hat") && head.contains(&"plant.phi") && head.contains(&"plant.m_load"), "{head:?}");

    // The same system on the models: same names, connections (with the delay) and columns.
    let ts = p.experiment.step;
    let ctl = ControllerConfig { algorithm: Algorithm::Afosmc, ..Default::default() };
    let mut plant = PlantConfig::default();
    plant.flexure.enabled = true;
    let components = p
        .parts
        .iter()
        .map(|(name, part)| match (name.as_str(), part) {
            ("controller", _) => {
                Component::native(name, Box::new(ModelController::new(Controller::new(ctl.clone(), ts).unwrap())))
            }
            ("plant", _) => Component::native(name, Box::new(ModelPlant::new(Plant::new(plant.clone()).unwrap()))),
            (_, Part::Inputs(sig)) => Component::native(name, Box::new(Schedule::new(sig.clone()))),
            (_, Part::Reference(t)) => Component::native(name, Box::new(Reference::new(t.clone()))),
            _ => panic!("unexpected part {name}"),
        })
        .collect();
    let sys = System { components, connections: p.connections.clone() };
    let spec = p.run_spec(harness::record::RecordSpec::in_memory(p.record.clone()));
    let model = harness::cosim::run(sys, &spec).unwrap();
    let model = model.record.recording.as_ref().unwrap();
    assert_eq!(fmu, model, "the FMUs with driven inputs compute what the models compute");

    // The schedule itself, row by row: plant.phi in row t_k is what the plant got over the step
    // ending at t_k (the row convention of `u`), so it changes in the row after t = 0.1 s.
    let (t, phi, m) =
        (fmu.column("time").unwrap(), fmu.column("plant.phi").unwrap(), fmu.column("plant.m_load").unwrap());
    let k = t.iter().position(|&x| x > 0.1 + ts / 2.0).unwrap();
    assert_eq!((phi[k - 1], phi[k]), (0.0, 500.0), "phi steps over the step from t = 0.1 s");
    let k = t.iter().position(|&x| x > 0.2 + ts / 2.0).unwrap();
    assert_eq!((m[k - 1], m[k]), (0.0, 0.5), "m_load steps over the step from t = 0.2 s");

    // And it matters: without the schedule the trace is the same up to the phi step, then not.
    let q = prepared(tmp.path(), UNDRIVEN);
    let plain = run_prepared(&q, &RunOptions { keep_trace: true, ..Default::default() }).unwrap();
    let (a, b) = (fmu.column("x_meas").unwrap(), plain.recording().unwrap().column("x_meas").unwrap());
    // Row t_k's x_meas is the plant's output after the step ending at t_k: the first one the
    // step from t = 0.1 s reaches is the row after t = 0.1 s.
    let k = t.iter().position(|&x| x > 0.1 + ts / 2.0).unwrap();
    assert!(a[..k] == b[..k], "the traces differ before the phi step");
    assert!(a[k] != b[k], "the phi step does not reach the plant over the step from t = 0.1 s");
}

#[test]
fn a_bad_schedule_is_an_error_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let base = "duration = 0.01\n";
    for (table, want) in [
        ("[plant.inputs]\nphy = 1.0\n", vec!["phy", "phi"]),
        ("[plant.inputs]\na1 = { steps = [[0.0, 6000.0]] }\n", vec!["a1", "Fixed", "tunable"]),
        ("[plant.inputs]\nx = 1.0\n", vec!["plant.inputs", "x", "Output"]),
        ("[plant.inputs]\nu = 1.0\n", vec!["plant.u", "already driven by controller.u"]),
        ("[plant.inputs]\nphi = { steps = [[0.0, 0.0], [0.0, 1.0]] }\n", vec!["phi", "increase strictly"]),
        ("[plant.inputs]\nphi = { steps = [[0.0]] }\n", vec!["phi.steps", "[time, value] pairs"]),
        ("[plant.inputs]\nphi = { steps = [[0.0, 1.0]], points = [[0.0, 1.0]] }\n", vec!["phi", "exactly one"]),
        ("[plant.inputs]\nphi = { step = [[0.0, 1.0]] }\n", vec!["phi", "unknown key `step`"]),
        ("[plant.inputs]\nphi = \"high\"\n", vec!["phi", "expected a number"]),
        ("[plant]\ninputs = 3\n", vec!["plant.inputs", "must be a table"]),
        ("[plant]\nm_load = 0.1\n[plant.inputs]\nm_load = 0.2\n", vec!["m_load", "use one"]),
    ] {
        let p = scenario_file(tmp.path(), "bad.toml", &format!("{base}{table}"));
        let e = match Scenario::load(&p).and_then(|s| prepare(&s, &PlantArgs::default(), None).map(|_| ())) {
            Ok(()) => panic!("accepted: {table}"),
            Err(e) => format!("{e:#}"),
        };
        for w in want {
            assert!(e.contains(w), "{table}: `{w}` not in: {e}");
        }
    }
}

#[test]
fn driven_plant_inputs_are_refused_with_a_daq_plant_and_in_an_ssp() {
    let tmp = tempfile::tempdir().unwrap();
    let p = scenario_file(tmp.path(), "s.toml", BODY);
    let s = Scenario::load(&p).unwrap();
    let args = PlantArgs { plant: Some(harness::hil::PlantSpec::Emulated(None)), ..Default::default() };
    let e = format!("{:#}", prepare(&s, &args, None).err().unwrap());
    assert!(e.contains("[plant.inputs] drives plant.") && e.contains("only u and x"), "{e}");

    let ssp = tmp.path().join("x.ssp");
    let o = Command::new(env!("CARGO_BIN_EXE_harness"))
        .args(["export-ssp", p.to_str().unwrap(), "--out", ssp.to_str().unwrap()])
        .arg("--fmu-dir")
        .arg(paper_support::fmu_dir())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && stderr.contains("plant.phi") && stderr.contains("cannot be exported"), "{stderr}");
    assert!(!ssp.exists());
}
