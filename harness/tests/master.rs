//! The co-simulation core on third-party-like FMUs built by the test (Integer, Boolean and
//! Enumeration variables, one that returns fmi2Discard, one with a fixed internal step), the
//! schemes, the `simulate` command, and crash / hang reports from a child process.
mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::*;
use harness::cosim::{Component, Connection, End, Experiment, Report, RunSpec, Scheme, System};
use harness::fmu::{Fmu, LoadOptions, Value};
use harness::record::{Columns, RecordSpec, Recording};

struct Env {
    _dir: tempfile::TempDir,
    root: PathBuf,
    tmp: PathBuf,
}

fn env() -> Env {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let tmp = root.join("tmp");
    std::fs::create_dir(&tmp).unwrap();
    Env { _dir: dir, root, tmp }
}

fn load(e: &Env, f: &Path) -> Fmu {
    Fmu::load(f, &LoadOptions { temp_parent: Some(e.tmp.clone()), ..Default::default() }).unwrap()
}

fn comp(name: &str, fmu: &Fmu, starts: &[(&str, Value)]) -> Component {
    Component::fmu(name, fmu.clone(), starts.iter().map(|(n, v)| (n.to_string(), *v)).collect())
}

/// Run a system, recording `record` (every output when empty) in memory.
fn run_with(sys: System, exp: &Experiment, scheme: Scheme, record: &[(&str, &str)]) -> Result<Report, String> {
    let cols = if record.is_empty() {
        Columns::Outputs
    } else {
        Columns::List(record.iter().map(|(c, v)| (format!("{c}.{v}"), (c.to_string(), v.to_string()))).collect())
    };
    let mut spec = RunSpec::new(*exp, RecordSpec::in_memory(cols));
    spec.scheme = scheme;
    harness::cosim::run(sys, &spec).map_err(|e| e.to_string())
}

fn simulate(sys: System, exp: &Experiment, record: &[(&str, &str)]) -> Result<(Recording, End), String> {
    let r = run_with(sys, exp, Scheme::GaussSeidel, record)?;
    Ok((r.record.recording.unwrap(), r.end))
}

#[test]
fn single_fmu_integrates_with_start_values() {
    let e = env();
    let fmu = load(&e, &build_test_fmu(&e.root, "Int", &[]));
    let sys = System::single(
        "Int",
        fmu,
        vec![("u".into(), Value::Real(2.0)), ("k".into(), Value::Real(0.5)), ("offset".into(), Value::Integer(100))],
    );
    let exp = Experiment::new(0.0, 1.0, 0.1);
    let (rec, outcome) = simulate(sys, &exp, &[]).unwrap();
    assert_eq!(outcome, End::Completed);
    let names: Vec<&str> = rec.columns().iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["y", "ku", "count", "positive"]);
    assert_eq!(rec.len(), 11);
    let t = rec.time();
    for (k, tk) in t.iter().enumerate() {
        assert_eq!(*tk, k as f64 * 0.1, "t_k = t0 + k*h exactly");
    }
    let y = rec.column("y").unwrap();
    for (k, yk) in y.iter().enumerate() {
        assert!((yk - 0.5 * 2.0 * 0.1 * k as f64).abs() < 1e-12, "y[{k}] = {yk}");
    }
    assert_eq!(rec.column("count").unwrap(), (100..=110).map(|c| c as f64).collect::<Vec<_>>());
    let pos = rec.column("positive").unwrap();
    assert_eq!(pos[0], 0.0);
    assert!(pos[1..].iter().all(|&p| p == 1.0));
    assert!(rec.column("ku").unwrap().iter().all(|&v| v == 1.0));
}

#[test]
fn closed_loop_runs_controller_before_plant() {
    let e = env();
    let fmu = load(&e, &build_test_fmu(&e.root, "Loop", &[]));
    // Declared plant first: the order must come from the connections. The "controller" is a gain
    // (ku = k*u, feedthrough); the plant integrates (y has dependencies="").
    let sys = System {
        components: vec![
            comp("plant", &fmu, &[("x0", Value::Real(1.0))]),
            comp("ctrl", &fmu, &[("k", Value::Real(-1.0))]),
        ],
        connections: vec![Connection::new("plant", "y", "ctrl", "u"), Connection::new("ctrl", "ku", "plant", "u")],
    };
    let r = run_with(sys, &Experiment::new(0.0, 1.0, 0.01), Scheme::GaussSeidel, &[("plant", "y"), ("ctrl", "ku")])
        .unwrap();
    assert_eq!(r.order, ["ctrl", "plant"]);
    assert!(r.warnings.is_empty());
    let h = 0.01;
    let rec = r.record.recording.unwrap();
    assert_eq!(rec.columns()[0].name, "plant.y");
    // Gauss-Seidel with the controller first: x_{k+1} = x_k + h * (-x_k), exactly.
    let y = rec.column("plant.y").unwrap();
    let mut x = 1.0f64;
    for (k, yk) in y.iter().enumerate() {
        assert_eq!(*yk, x, "step {k}");
        x += h * -x;
    }
    assert!((y[100] - (1.0f64 - h).powi(100)).abs() < 1e-12);

    // Jacobi: both read the other's output at t_k, so the plant integrates the gain's output at
    // t_k, ku(t_k) = -y(t_k-1): a one-step lag, y_k+1 = y_k + h ku_k with ku_k = -y_k-1.
    let sys = System {
        components: vec![
            comp("plant", &fmu, &[("x0", Value::Real(1.0))]),
            comp("ctrl", &fmu, &[("k", Value::Real(-1.0))]),
        ],
        connections: vec![Connection::new("plant", "y", "ctrl", "u"), Connection::new("ctrl", "ku", "plant", "u")],
    };
    let r = run_with(sys, &Experiment::new(0.0, 1.0, h), Scheme::Jacobi, &[("plant", "y"), ("ctrl", "ku")]).unwrap();
    let rec = r.record.recording.unwrap();
    let (y, ku) = (rec.column("plant.y").unwrap(), rec.column("ctrl.ku").unwrap());
    for k in 0..100 {
        assert_eq!(y[k + 1], y[k] + h * ku[k], "Jacobi step {k}");
        if k >= 1 {
            assert_eq!(ku[k], -y[k - 1], "the gain's output at t_{k} is of y(t_{})", k - 1);
        }
    }
    assert_ne!(y, (0..=100).map(|k| (1.0f64 - h).powi(k)).collect::<Vec<_>>(), "differs from Gauss-Seidel");
}

#[test]
fn boolean_connection_order_and_algebraic_loop_warning() {
    let e = env();
    let fmu = load(&e, &build_test_fmu(&e.root, "Bool", &[]));
    // a.positive (Boolean, no feedthrough) gates b's integration. Nothing forces an order, so
    // the declaration order is the Gauss-Seidel order.
    let mk = |b_first: bool| {
        let b = comp("b", &fmu, &[("u", Value::Real(1.0)), ("enable", Value::Boolean(false))]);
        let a = comp("a", &fmu, &[("u", Value::Real(1.0))]);
        System {
            components: if b_first { vec![b, a] } else { vec![a, b] },
            connections: vec![Connection::new("a", "positive", "b", "enable")],
        }
    };
    let exp = Experiment::new(0.0, 0.3, 0.1);
    let rec = [("b", "y"), ("a", "positive")];
    // a first: b sees a's positive of the same step (after a's first step).
    let r = run_with(mk(false), &exp, Scheme::GaussSeidel, &rec).unwrap();
    assert_eq!(r.order, ["a", "b"]);
    let rr = r.record.recording.unwrap();
    assert_eq!(rr.column("a.positive").unwrap(), [0.0, 1.0, 1.0, 1.0]);
    let by = rr.column("b.y").unwrap();
    assert!(by[0] == 0.0 && (by[1] - 0.1).abs() < 1e-15 && (by[3] - 0.3).abs() < 1e-12, "{by:?}");
    // b first: b reads a's value at the start of the step, one step later.
    let r = run_with(mk(true), &exp, Scheme::GaussSeidel, &rec).unwrap();
    assert_eq!(r.order, ["b", "a"]);
    let by = r.record.recording.unwrap().column("b.y").unwrap();
    assert!(by[0] == 0.0 && by[1] == 0.0 && (by[2] - 0.1).abs() < 1e-15 && (by[3] - 0.2).abs() < 1e-12, "{by:?}");

    // Feedthrough both ways: a loop, broken in declaration order with a warning.
    let sys = System {
        components: vec![comp("p", &fmu, &[]), comp("q", &fmu, &[])],
        connections: vec![Connection::new("p", "ku", "q", "u"), Connection::new("q", "ku", "p", "u")],
    };
    let r = run_with(sys, &exp, Scheme::GaussSeidel, &[]).unwrap();
    assert_eq!(r.order, ["p", "q"]);
    assert!(r.warnings[0].contains("algebraic loop among p, q"), "{:?}", r.warnings);
}

#[test]
fn configuration_errors_are_clear() {
    let e = env();
    let fmu = load(&e, &build_test_fmu(&e.root, "Cfg", &[]));
    let err = |sys: System| run_with(sys, &Experiment::new(0.0, 0.1, 0.1), Scheme::GaussSeidel, &[]).unwrap_err();
    let two = |conns: Vec<Connection>| System {
        components: vec![comp("a", &fmu, &[]), comp("b", &fmu, &[])],
        connections: conns,
    };
    let m = err(two(vec![Connection::new("a", "count", "b", "u")]));
    assert!(m.contains("cannot connect a Integer to a Real"), "{m}");
    let m = err(two(vec![Connection::new("a", "y", "b", "k")]));
    assert!(m.contains("neither an input nor a tunable parameter"), "{m}");
    let m = err(two(vec![Connection::new("a", "y", "c", "u")]));
    assert!(m.contains("no component named 'c'"), "{m}");
    let m = err(two(vec![Connection::new("a", "yy", "b", "u")]));
    assert!(m.contains("no variable named 'yy'") && m.contains("Cfg.fmu") && m.contains("did you mean 'y'"), "{m}");
    let m = err(two(vec![Connection::new("a", "y", "b", "u"), Connection::new("a", "ku", "b", "u")]));
    assert!(m.contains("input b.u is connected twice"), "{m}");
    let m = err(System::single("a", fmu.clone(), vec![("y".into(), Value::Real(1.0))]));
    assert!(m.contains("a.y cannot be given a start value"), "{m}");
    let m = err(System::single("a", fmu.clone(), vec![("enable".into(), Value::Real(1.5))]));
    assert!(m.contains("Boolean variable cannot take"), "{m}");
}

#[test]
fn discard_with_terminate_ends_the_run_early() {
    let e = env();
    let fmu = load(&e, &build_test_fmu(&e.root, "Disc", &["DISCARD_AT_STEP=4"]));
    let (rec, outcome) = simulate(System::single("d", fmu, vec![]), &Experiment::new(0.0, 1.0, 0.1), &[]).unwrap();
    let said = outcome.describe();
    assert!(said.starts_with("terminated by d at t = 0.3 s (the FMU asked to end the simulation)"), "{said}");
    match outcome {
        End::TerminatedByFmu { component, time, log } => {
            assert_eq!(component, "d");
            assert!((time - 0.3).abs() < 1e-12);
            assert!(log.iter().any(|l| l.contains("cannot go on")), "{log:?}");
        }
        o => panic!("expected early termination, got {o:?}"),
    }
    assert_eq!(rec.len(), 4, "t = 0, 0.1, 0.2, 0.3");
}

/// The emulated DAQ card's plant FMU steps through the core's calls, so an FMU that returns
/// fmi2Discard and then reports fmi2Terminated is named as asking to terminate there too.
#[test]
fn the_emulators_plant_fmu_reports_discard_with_terminate_as_the_core_does() {
    use harness::endpoint::PlantSim;
    let e = env();
    // The test FMU as a stage: its output y renamed x (the emulator reads `u` in and `x` out).
    let built = build_test_fmu(&e.root, "DiscX", &["DISCARD_AT_STEP=4"]);
    let so = std::fs::read(e.root.join("DiscX.so")).unwrap();
    let md = test_model_description("DiscX", GUID).replace(r#"name="y""#, r#"name="x""#);
    std::fs::remove_file(&built).unwrap();
    write_zip(
        &built,
        &[Entry::File("modelDescription.xml", md.into_bytes()), Entry::File("binaries/linux64/DiscX.so", so)],
    );
    let mut plant = harness::hil::emulator::FmuPlant::open(&built, &[("k".into(), 2.0)], 0.0).unwrap();
    for k in 0..3 {
        plant.step(0.1 * k as f64, 0.1, 1.0).unwrap();
        // x' = k u with k = 2 (a start value through the core's coercion), u = 1.
        let x = plant.x().unwrap();
        assert!((x - 0.2 * (k + 1) as f64).abs() < 1e-12, "step {k}: x = {x}");
    }
    let m = plant.step(0.3, 0.1, 1.0).unwrap_err();
    assert!(m.contains("fmi2Discard") && m.contains("asked to terminate"), "{m}");
}

#[test]
fn error_names_component_time_and_log() {
    let e = env();
    let fmu = load(&e, &build_test_fmu(&e.root, "Boom", &["ERROR_AT_STEP=3"]));
    let (rec, end) = simulate(System::single("boom", fmu, vec![]), &Experiment::new(0.0, 1.0, 0.25), &[]).unwrap();
    let m = end.describe();
    assert!(
        m.contains("component 'boom'")
            && m.contains("t = 0.5 s")
            && m.contains("fmi2DoStep returned fmi2Error")
            && m.contains("model exploded at t=0.5"),
        "{m}"
    );
    assert_eq!(end.exit_code(), 1);
    // Rows t = 0, 0.25, 0.5: every complete communication point before the failed step.
    assert_eq!(rec.time(), [0.0, 0.25, 0.5]);
    assert!(list_dir(&e.tmp).is_empty(), "instance freed and FMU unloaded after the error");
}

#[test]
fn fixed_internal_step_fmu() {
    let e = env();
    let fmu = load(&e, &build_test_fmu(&e.root, "Fixed", &["FIXED_DT=0.001"]));
    let sys = System::single("f", fmu.clone(), vec![("u".into(), Value::Real(1.0))]);
    let (rec, _) = simulate(sys, &Experiment::new(0.0, 0.1, 0.01), &[]).unwrap();
    assert!((rec.column("y").unwrap()[10] - 0.1).abs() < 1e-12);
    let sys = System::single("f", fmu, vec![("u".into(), Value::Real(1.0))]);
    let (_, end) = simulate(sys, &Experiment::new(0.0, 0.1, 0.0015), &[]).unwrap();
    let m = end.describe();
    assert!(m.contains("not a multiple of the internal step"), "{m}");
}

fn harness_bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_harness"))
}

#[test]
fn simulate_command_writes_fmpy_layout_csv() {
    let e = env();
    let f = build_test_fmu(&e.root, "Cli", &[]);
    let out = e.root.join("out.csv");
    let o = harness_bin()
        .args(["simulate"])
        .arg(&f)
        .args([
            "--stop-time",
            "0.5",
            "--step",
            "0.1",
            "--start",
            "u=3",
            "--start",
            "mode=1",
            "--start",
            "enable=true",
            "--output",
        ])
        .arg(&out)
        .arg("--temp-dir")
        .arg(&e.tmp)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(text.lines().next().unwrap(), r#""time","y","ku","count","positive""#);
    let rec = Recording::read_csv(&out).unwrap();
    assert_eq!(rec.len(), 6);
    assert!((rec.column("y").unwrap()[5] - 1.5).abs() < 1e-12);
    assert!(list_dir(&e.tmp).is_empty());

    // Default output name in the working directory; a bad start value is a clear error.
    let o = harness_bin().current_dir(&e.root).arg("simulate").arg(&f).args(["--step", "0.5"]).output().unwrap();
    assert!(o.status.success());
    assert!(e.root.join("Cli_out.csv").is_file());
    let o = harness_bin().arg("simulate").arg(&f).args(["--step", "0.5", "--start", "enable=maybe"]).output().unwrap();
    assert!(!o.status.success());
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(msg.contains("'maybe' given for a Boolean variable") && msg.contains("Cli.fmu"), "{msg}");
}

#[test]
fn a_crashing_fmu_is_named_with_its_call() {
    let e = env();
    for (name, def, sig) in [("Segv", "CRASH_AT_STEP=2", "SIGSEGV"), ("Abrt", "ABORT_AT_STEP=3", "SIGABRT")] {
        let f = build_test_fmu(&e.root, name, &[def]);
        let o = harness_bin()
            .arg("simulate")
            .arg(&f)
            .args(["--step", "0.1", "--temp-dir"])
            .arg(&e.tmp)
            .current_dir(&e.root)
            .output()
            .unwrap();
        assert!(!o.status.success());
        let msg = String::from_utf8_lossy(&o.stderr);
        let want = format!("FMU '{name}' (instance '{name}') crashed in fmi2DoStep ({sig})");
        assert!(msg.contains(&want), "stderr: {msg}");
    }
    // The crashed processes could not remove their unpack directories; the next load sweeps them.
    assert!(!list_dir(&e.tmp).is_empty(), "a crash leaves its unpack directory");
    let ok = build_test_fmu(&e.root, "Fine", &[]);
    let o = harness_bin()
        .arg("simulate")
        .arg(&ok)
        .args(["--step", "0.1", "--temp-dir"])
        .arg(&e.tmp)
        .current_dir(&e.root)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(list_dir(&e.tmp).is_empty(), "stale directories of dead processes are removed: {:?}", list_dir(&e.tmp));
}

#[test]
fn a_hanging_call_is_ended_by_the_timeout() {
    let e = env();
    let f = build_test_fmu(&e.root, "Hang", &["HANG_AT_STEP=2"]);
    let o = harness_bin()
        .arg("simulate")
        .arg(&f)
        // 3 s: the calls before the hang take milliseconds, even on a loaded machine.
        .args(["--step", "0.1", "--call-timeout", "3", "--temp-dir"])
        .arg(&e.tmp)
        .current_dir(&e.root)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(harness::fmu::TIMEOUT_EXIT_CODE));
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(msg.contains("FMU 'Hang' (instance 'Hang') timed out in fmi2DoStep"), "stderr: {msg}");
    assert!(list_dir(&e.tmp).is_empty(), "the unpack directory is removed before exiting");
}

#[test]
fn ssp_write_read_runs_the_same_closed_loop() {
    use harness::ssp::{describe, write_ssp, SspPackage, WriteComponent};
    let e = env();
    let fpath = build_test_fmu(&e.root, "Loop", &[]);
    let fmu = load(&e, &fpath);
    let comps = vec![
        WriteComponent { name: "ctrl".into(), fmu: fmu.clone(), parameters: vec![("k".into(), Value::Real(-1.0))] },
        WriteComponent {
            name: "plant".into(),
            fmu: fmu.clone(),
            parameters: vec![("x0".into(), Value::Real(1.0)), ("mode".into(), Value::Integer(1))],
        },
    ];
    let conns = vec![Connection::new("plant", "y", "ctrl", "u"), Connection::new("ctrl", "ku", "plant", "u")];
    let exp = Experiment::new(0.0, 0.5, 0.01);
    let ssd = describe("closed_loop", &comps, &conns, &exp, Scheme::GaussSeidel).unwrap();
    let ssp = e.root.join("closed_loop.ssp");
    write_ssp(&ssp, &ssd, &[("resources/Loop.fmu", fpath.as_path())]).unwrap();

    let opts = LoadOptions { temp_parent: Some(e.tmp.clone()), ..Default::default() };
    let pkg = SspPackage::open(&ssp, &opts).unwrap();
    assert_eq!(pkg.ssd, ssd);
    let sys = pkg.system(&opts).unwrap();
    let exp2 = pkg.experiment().unwrap();
    assert_eq!(exp2, exp);
    assert_eq!(pkg.ssd.run_semantics().0, Scheme::GaussSeidel);
    let rec_ssp = simulate(sys, &exp2, &[("plant", "y")]).unwrap().0;
    let direct = System {
        components: comps.iter().map(|c| Component::fmu(&c.name, c.fmu.clone(), c.parameters.clone())).collect(),
        connections: conns,
    };
    let rec_direct = simulate(direct, &exp, &[("plant", "y")]).unwrap().0;
    assert_eq!(rec_ssp, rec_direct);
    drop((pkg, comps, fmu));
    assert!(list_dir(&e.tmp).is_empty());

    // A hostile .ssp gets the FMU archive checks too.
    let bad = e.root.join("slip.ssp");
    write_zip(&bad, &[Entry::File("SystemStructure.ssd", b"<x/>".to_vec()), Entry::File("../up.txt", b"x".to_vec())]);
    let err = SspPackage::open(&bad, &opts).err().unwrap().to_string();
    assert!(err.contains("'..'") && err.contains("slip.ssp"), "{err}");
    assert!(list_dir(&e.tmp).is_empty());
}
