//! FMI 3.0 import: the packaged FMUs of this build as FMI 3.0 Co-Simulation and Scheduled Execution
//! FMUs in the paper's closed loop (FOSMC, 1 Hz sine, h = 1e-4 s), against the same loop of FMI 2.0
//! FMUs. Both versions of an FMU carry the same binary and the FMI 3.0 functions run the same code, so
//! every recorded sample must be the same double, bit for bit.
mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use harness::cosim::{loop_connections, Component, Experiment, RunSpec, System};
use harness::fmu::{Fmu, FmuError, Interface, LoadOptions};
use harness::record::{Columns, RecordSpec, Recording};

/// FMI 2.0 and FMI 3.0 FMUs packaged from this build, once per test binary: (fmu, fmu3).
fn packaged() -> &'static (PathBuf, PathBuf) {
    static DIRS: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    DIRS.get_or_init(|| {
        let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fmi3-import");
        let (v2, v3) = (root.join("fmu"), root.join("fmu3"));
        let args = harness::cli::package::Args {
            out_dir: Some(v2.clone()),
            fmi3_out_dir: Some(v3.clone()),
            debug: cfg!(debug_assertions),
            ..Default::default()
        };
        harness::cli::package::package(&args).expect("harness package builds the FMUs");
        (v2, v3)
    })
}

fn load(dir: &Path, file: &str) -> Fmu {
    Fmu::load(dir.join(format!("{file}.fmu")), &LoadOptions::default()).expect("the packaged FMU loads")
}

fn fmi2(file: &str) -> Fmu {
    load(&packaged().0, file)
}

fn fmi3(file: &str) -> Fmu {
    load(&packaged().1, file)
}

const TS: f64 = 1e-4;

/// One second of the closed loop (one period of the 1 Hz reference), every input and output of every
/// FMU recorded at every communication point.
fn closed_loop(controller: Fmu, plant: Fmu, reference: Fmu) -> Recording {
    let system = System {
        components: vec![
            Component::fmu("controller", controller, Vec::new()),
            Component::fmu("plant", plant, Vec::new()),
            Component::fmu("reference", reference, Vec::new()),
        ],
        connections: loop_connections("reference"),
    };
    let spec = RunSpec::new(Experiment::new(0.0, 1.0, TS), RecordSpec::in_memory(Columns::InputsAndOutputs));
    let report = harness::cosim::run(system, &spec).expect("the loop runs");
    assert!(report.end.is_completed(), "{}", report.end.describe());
    assert_eq!(report.steps, 10_000);
    report.record.recording.expect("rows kept in memory")
}

fn fmi2_loop() -> &'static Recording {
    static R: OnceLock<Recording> = OnceLock::new();
    R.get_or_init(|| closed_loop(fmi2("StageController"), fmi2("PiezoStage"), fmi2("TrajectoryGenerator")))
}

/// Every sample of `got` is the FMI 2.0 loop's, bit for bit (the largest difference in the message).
fn assert_same_trace(what: &str, got: &Recording) {
    assert_same(what, fmi2_loop(), got);
}

fn assert_same(what: &str, want: &Recording, got: &Recording) {
    let names = |r: &Recording| r.columns().iter().map(|c| c.name.clone()).collect::<Vec<_>>();
    assert_eq!(names(got), names(want), "{what}: the recorded columns");
    assert_eq!(got.len(), want.len(), "{what}: rows");
    assert_eq!(got.len(), 10_001);
    let (mut differing, mut largest) = (0usize, 0.0f64);
    let (t_got, t_want) = (got.time(), want.time());
    for k in 0..want.len() {
        assert_eq!(t_got[k].to_bits(), t_want[k].to_bits(), "{what}: time of row {k}");
        for (a, b) in got.row(k).iter().zip(want.row(k)) {
            if a.to_bits() != b.to_bits() {
                differing += 1;
                largest = largest.max((a - b).abs());
            }
        }
    }
    assert_eq!(differing, 0, "{what}: {differing} samples differ from the FMI 2.0 loop's, by up to {largest}");
    // The trace is the closed loop tracking the sine, not a trivial run: x reaches the top of the stroke.
    let x = want.column("plant.x").expect("plant.x recorded");
    assert!(x.iter().cloned().fold(f64::MIN, f64::max) > 30.0, "x stays below 30 um");
}

#[test]
fn fmi3_controller_with_fmi2_plant_gives_the_fmi2_trace() {
    let got = closed_loop(fmi3("StageController"), fmi2("PiezoStage"), fmi2("TrajectoryGenerator"));
    assert_same_trace("FMI 3.0 controller, FMI 2.0 plant", &got);
}

#[test]
fn all_fmi3_gives_the_fmi2_trace() {
    let got = closed_loop(fmi3("StageController"), fmi3("PiezoStage"), fmi3("TrajectoryGenerator"));
    assert_same_trace("all FMI 3.0", &got);
}

#[test]
fn scheduled_execution_controller_gives_the_fmi2_trace() {
    let se = fmi3("StageControllerSE");
    assert_eq!(se.interface(), Some(Interface::ScheduledExecution), "SE is loaded when CS is absent");
    let clock = se.input_clock().expect("the input clock");
    assert_eq!((clock.name.as_str(), clock.interval), ("sample_clock", TS));
    let got = closed_loop(se, fmi2("PiezoStage"), fmi2("TrajectoryGenerator"));
    assert_same_trace("FMI 3.0 Scheduled Execution controller", &got);
}

#[test]
fn fmi3_fmu_maps_onto_the_fmi2_variables() {
    for id in ["PiezoStage", "StageController", "TrajectoryGenerator"] {
        let (a, b) = (fmi2(id), fmi3(id));
        assert_eq!((a.fmi_version(), b.fmi_version()), ("2.0", "3.0"));
        assert_eq!(b.interface(), Some(Interface::CoSimulation));
        assert_eq!(a.guid(), b.guid(), "{id}: the instantiationToken is the GUID");
        assert_eq!(a.default_experiment(), b.default_experiment(), "{id}");
        // FMI 3.0 adds the independent variable `time`; everything else is the same table. FMI 3.0
        // declares the StageController's sampled signals discrete, FMI 2.0 continuous.
        let strip = |f: &Fmu| {
            f.variables()
                .iter()
                .filter(|v| v.name != "time")
                .map(|v| (v.name.clone(), v.vr, v.ty, v.causality, v.start, v.min, v.max, v.has_no_feedthrough()))
                .collect::<Vec<_>>()
        };
        assert_eq!(strip(&a), strip(&b), "{id}");
        assert_eq!(a.enumeration_types(), b.enumeration_types(), "{id}");
        assert_eq!(a.can_get_and_set_fmu_state(), b.can_get_and_set_fmu_state(), "{id}");
    }
    let c = fmi3("StageController");
    assert_eq!(c.enumeration_value("algorithm", "FOSMC").unwrap(), 3);
}

/// Enumerations go through fmi3SetInt64/GetInt64, Integers through Int32, Booleans through one-byte
/// fmi3Booleans; FMU states round-trip; a start value set on the FMI 3.0 controller changes its law.
#[test]
fn fmi3_get_set_of_every_type_and_fmu_state() {
    let fmu = fmi3("StageController");
    let mut inst = fmu.instantiate("c").unwrap();
    let vr = |n: &str| fmu.variable(n).unwrap().vr;
    let (alg, n, ff) = (vr("algorithm"), vr("N"), vr("pid_feedforward"));
    inst.set_integer(&[alg, n], &[1, 3]).unwrap();
    inst.set_boolean(&[ff], &[1]).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    let (mut ints, mut bools) = ([0; 2], [0; 1]);
    inst.get_integer(&[n, alg], &mut ints).unwrap();
    inst.get_boolean(&[ff], &mut bools).unwrap();
    assert_eq!((ints, bools), ([3, 1], [1]));

    let (x_ref, u) = (vr("x_ref"), vr("u"));
    inst.set_real(&[x_ref], &[5.0]).unwrap();
    let s = inst.get_fmu_state().unwrap();
    let mut first = [0.0];
    inst.do_step(0.0, TS).unwrap();
    inst.get_real(&[u], &mut first).unwrap();
    inst.do_step(TS, TS).unwrap();
    inst.set_fmu_state(&s).unwrap();
    inst.do_step(0.0, TS).unwrap();
    let mut again = [0.0];
    inst.get_real(&[u], &mut again).unwrap();
    assert_eq!(first[0].to_bits(), again[0].to_bits(), "the restored state steps to the same u");
    assert!(first[0] > 0.0, "PID with e = 5 um gives a positive u");
    inst.free_fmu_state(s).unwrap();
    // An Enumeration item outside its type is refused by the FMU: it went to fmi3SetInt64, which checks
    // (an Error status: the instance is done).
    let e = inst.set_integer(&[alg], &[9]).unwrap_err();
    assert!(e.to_string().contains("fmi3SetInt64"), "{e}");
}

#[test]
fn scheduled_execution_refuses_a_step_other_than_the_clock_interval() {
    let fmu = fmi3("StageControllerSE");
    let mut inst = fmu.instantiate("se").unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    let e = inst.do_step(0.0, 2.0 * TS).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("fmi3ActivateModelPartition") && msg.contains("interval 0.0001"), "{msg}");
    inst.do_step(0.0, TS).unwrap();
}

#[test]
fn interface_choice_is_checked() {
    let dir = &packaged().1;
    let se = LoadOptions { interface: Some(Interface::ScheduledExecution), ..Default::default() };
    let e = Fmu::load(dir.join("PiezoStage.fmu"), &se).unwrap_err();
    assert!(matches!(e, FmuError::Unsupported { .. }) && e.to_string().contains("no Scheduled Execution"), "{e}");
    let e = Fmu::load(packaged().0.join("PiezoStage.fmu"), &se).unwrap_err();
    assert!(e.to_string().contains("FMI 2.0 has no Scheduled Execution"), "{e}");
    let cs = LoadOptions { interface: Some(Interface::CoSimulation), ..Default::default() };
    let e = Fmu::load(dir.join("StageControllerSE.fmu"), &cs).unwrap_err();
    assert!(e.to_string().contains("no Co-Simulation interface"), "{e}");
}

/// `harness simulate` on the FMI 3.0 Co-Simulation FMUs and fmpy 0.3.32's simulate_fmu on the same files
/// give the same doubles. fmpy steps from t_k = t0 + k h by (t0 + (k+1) h) - t_k, which is h only when
/// that subtraction is exact: with h = 2^-13 s every k h is exact, so both importers make the same
/// fmi3DoStep(k h, h) calls into the same binary from the same start values, and no tolerance is
/// needed (fmpy's result is written with 17 significant digits, which round-trips every double).
#[test]
fn simulate_agrees_with_fmpy_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    // h = 2^-13 s, 512 steps.
    let grid = ("0.0625", "0.0001220703125");
    for (name, starts) in common::SIMULATE_CASES {
        let fmu = packaged().1.join(format!("{name}.fmu"));
        let (a, b) = common::simulate_with_harness_and_fmpy(&fmu, tmp.path(), "3.0", grid, starts);
        assert_eq!(a.len(), 513, "{name}: t0 and 512 steps");
        let names: Vec<String> = a.columns().iter().map(|c| c.name.clone()).collect();
        for col in std::iter::once("time".to_string()).chain(names.iter().cloned()) {
            let (x, y) = (a.column(&col).unwrap(), b.column(&col).unwrap());
            let differing = x.iter().zip(&y).filter(|(p, q)| p.to_bits() != q.to_bits()).count();
            let worst = x.iter().zip(&y).fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
            assert_eq!(differing, 0, "{name}.{col}: {differing} samples differ from fmpy's, by up to {worst}");
        }
        // Not a constant run: the first output moves.
        let first = a.column(&names[0]).unwrap();
        assert!(first.iter().any(|v| *v != first[0]), "{name}: {} is constant", names[0]);
    }
}

/// The scenario machinery (`harness run`: native reference, actuation limit, the paper's columns) with the
/// FMI 3.0 plant and the Scheduled Execution controller writes the FMI 2.0 run's trace.csv byte for byte
/// (the CSV holds every double's shortest round-trip text, so equal bytes are equal bits).
#[test]
fn scenario_run_with_fmi3_fmus_writes_the_fmi2_trace() {
    let tmp = tempfile::tempdir().unwrap();
    let (v2, v3) = packaged();
    let run = |name: &str, plant: PathBuf, controller: PathBuf| {
        let scenario = tmp.path().join(format!("{name}.toml"));
        let text = format!(
            "name = \"{name}\"\nduration = 0.5\n[controller]\nalgorithm = \"FOSMC\"\n[fmu]\nplant = {:?}\ncontroller = {:?}\n",
            plant.display().to_string(),
            controller.display().to_string()
        );
        std::fs::write(&scenario, text).unwrap();
        let out = tmp.path().join(name);
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_harness"))
            .arg("run")
            .arg(&scenario)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "harness run {name}: {stderr}");
        assert!(!stderr.contains("warning"), "{name}: {stderr}");
        std::fs::read(out.join("trace.csv")).unwrap()
    };
    let want = run("fmi2", v2.join("PiezoStage.fmu"), v2.join("StageController.fmu"));
    let got = run("fmi3", v3.join("PiezoStage.fmu"), v3.join("StageControllerSE.fmu"));
    assert!(want.len() > 100_000, "a 0.5 s trace at 1e-4 s");
    assert!(got == want, "trace.csv of the FMI 3.0 run differs from the FMI 2.0 run's");
}

/// `--isolate`: the FMI 3.0 plant and the Scheduled Execution controller each in a `harness fmu-host`
/// child process (which instantiates the interface this process loaded) give the trace of the FMI 2.0
/// FMUs isolated the same way (an isolated FMU's unconnected inputs are recorded as NaN, so the
/// in-process trace is not the reference here).
#[test]
fn isolated_fmi3_fmus_give_the_isolated_fmi2_trace() {
    let iso = harness::fmu::Isolation {
        call_timeout: harness::fmu::ISOLATED_CALL_TIMEOUT,
        exe: PathBuf::from(env!("CARGO_BIN_EXE_harness")),
    };
    let opts = LoadOptions { isolate: Some(iso), ..Default::default() };
    let load = |dir: &Path, file: &str| Fmu::load(dir.join(format!("{file}.fmu")), &opts).unwrap();
    let (v2, v3) = packaged();
    let (controller, plant) = (load(v3, "StageControllerSE"), load(v3, "PiezoStage"));
    assert!(controller.isolation().is_some() && controller.interface() == Some(Interface::ScheduledExecution));
    let got = closed_loop(controller, plant, fmi2("TrajectoryGenerator"));
    let want = closed_loop(load(v2, "StageController"), load(v2, "PiezoStage"), fmi2("TrajectoryGenerator"));
    assert_same("isolated FMI 3.0 plant and SE controller", &want, &got);
}
