//! Scenario files: typos and unknown variables are errors naming them; `harness run` writes
//! trace.csv and metrics.json inside --out and nothing elsewhere; the computation delay; and a
//! scenario equals, sample for sample, the SSP that `export-ssp` writes for it.
mod paper_support;

use std::path::Path;
use std::process::Command;

use harness::cosim::{Component, Connection, End, Experiment, NativeModel, NativePort, RunSpec, System};
use harness::experiment::{prepare, run_prepared, RunOptions, Scenario};
use harness::fmu::Value;
use harness::hil::PlantArgs;
use harness::record::{Columns, RecordSpec, Recording};
use paper_support::{fmu_dir, list, scenario_file};

fn err_of(path: &Path) -> String {
    let s = match Scenario::load(path) {
        Ok(s) => s,
        Err(e) => return format!("{e:#}"),
    };
    match prepare(&s, &PlantArgs::default(), None) {
        Ok(_) => panic!("{} was accepted", path.display()),
        Err(e) => format!("{e:#}"),
    }
}

#[test]
fn a_typo_is_an_error_naming_the_key_and_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    for (name, text, key) in [
        ("top.toml", "durration = 2.0\n", "durration"),
        ("metrics.toml", "duration = 1.0\n[metrics]\nstrat = 0.5\n", "strat"),
        ("reference.toml", "duration = 1.0\n[reference]\nkind = \"sine\"\nfrequncy_hz = 1.0\n", "frequncy_hz"),
        ("kind.toml", "duration = 1.0\n[reference]\nkind = \"sawtooth\"\n", "sawtooth"),
        ("hil.toml", "duration = 1.0\n[hil]\nplnat = \"fmu\"\n", "plnat"),
    ] {
        let p = tmp.path().join(name);
        std::fs::write(&p, text).unwrap();
        let e = format!("{:#}", Scenario::load(&p).unwrap_err());
        assert!(e.contains(key) && e.contains(name), "{name}: {e}");
    }
    // Through the command line: non-zero exit, the message on stderr, nothing written.
    let out = tmp.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_harness"))
        .args(["run", tmp.path().join("top.toml").to_str().unwrap(), "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && stderr.contains("durration") && stderr.contains("top.toml"), "{stderr}");
    assert!(!out.exists());
}

#[test]
fn an_unknown_variable_is_an_error_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let cases = [
        ("p.toml", "duration = 0.01\n[plant]\nnoise_rmss = 4.0\n", vec!["noise_rmss", "PiezoStage.fmu", "noise_rms"]),
        ("c.toml", "duration = 0.01\n[controller]\nlamda = 10.0\n", vec!["lamda", "StageController.fmu"]),
        ("e.toml", "duration = 0.01\n[controller]\nalgorithm = \"FOSMD\"\n", vec!["FOSMD", "FOSMC = 3"]),
        ("o.toml", "duration = 0.01\n[plant]\nx_true = 1.0\n", vec!["x_true", "not a parameter"]),
        ("t.toml", "duration = 0.01\n[plant]\nflexure = 2.5\n", vec!["flexure", "true or false"]),
        ("r.toml", "duration = 0.01\nrecord = [\"plant.nope\"]\n", vec!["plant.nope", "nope"]),
        ("q.toml", "duration = 0.01\nrecord = [\"sigmaa\"]\n", vec!["sigmaa"]),
        ("u.toml", "duration = 0.01\n[plant]\nu = 1.0\n", vec!["[plant] u", "is an input"]),
        ("d.toml", "duration = 0.01\nrecord = [\"u\", \"e\", \"u\"]\n", vec!["`u` is listed twice"]),
        (
            "w.toml",
            "duration = 0.01\n[metrics]\nstart = 0.005\nend = 0.02\n",
            vec!["metric window [0.005, 0.02] s lies partly outside the run [0, 0.01] s"],
        ),
        ("n.toml", "duration = 0.01\nrecord_every = 0\n", vec!["record_every must be at least 1"]),
    ];
    for (name, body, needles) in cases {
        let e = err_of(&scenario_file(tmp.path(), name, body));
        for n in needles {
            assert!(e.contains(n), "{name}: `{n}` missing from: {e}");
        }
    }
}

#[test]
fn run_writes_trace_and_metrics_inside_out_only() {
    let tmp = tempfile::tempdir().unwrap();
    let work = tmp.path().join("work");
    let tmpdir = tmp.path().join("tmpdir");
    std::fs::create_dir_all(&work).unwrap();
    std::fs::create_dir_all(&tmpdir).unwrap();
    let sc = scenario_file(
        &work,
        "s.toml",
        "duration = 0.05\nrecord = [\"x_ref\", \"x_meas\", \"u\", \"plant.x_true\"]\n\
         [reference]\nkind = \"sine\"\nfrequency_hz = 50.0\n[metrics]\nstart = 0.02\n[plant]\nflexure = true\n",
    );
    let o = Command::new(env!("CARGO_BIN_EXE_harness"))
        .current_dir(&work)
        .env("TMPDIR", &tmpdir)
        .args(["run", sc.to_str().unwrap(), "--out", "out"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(list(&work), ["out/manifest.json", "out/metrics.json", "out/trace.csv", "s.toml"]);
    assert!(list(&tmpdir).is_empty(), "temporary files left: {:?}", list(&tmpdir));
    let rec = Recording::read_csv(work.join("out/trace.csv")).unwrap();
    let names: Vec<&str> = rec.columns().iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["x_ref", "x_meas", "u", "plant.x_true"]);
    // Rows t_0 .. t_500 (t = 0.05 s included).
    assert_eq!(rec.len(), 501);
    let t = rec.time();
    assert_eq!((t[0], t[500]), (0.0, 0.05));
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(work.join("out/metrics.json")).unwrap()).unwrap();
    // Rows t = 0.02 .. 0.05 s: 200..=500.
    assert_eq!(m["window_samples"], 301);
    assert_eq!((m["window_start_s"].as_f64(), m["window_end_s"].as_f64()), (Some(0.02), Some(0.05)));
    assert_eq!(m["partial"], false);
    assert_eq!(m["stopped"], "completed");
    // The metrics are the trace's: RMS and MAX of x_ref - x_meas over the window's rows, exactly.
    let (r, x) = (rec.column("x_ref").unwrap(), rec.column("x_meas").unwrap());
    let e: Vec<f64> = (200..=500).map(|i| r[i] - x[i]).collect();
    let mm = piezo_models::metrics::metrics(&e, 36.0);
    assert_eq!(m["rms_um"].as_f64().unwrap(), mm.rms_um);
    assert_eq!(m["max_um"].as_f64().unwrap(), mm.max_um);
    assert_eq!(m["ma_um"].as_f64().unwrap(), mm.ma_um);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("RMS"), "{stdout}");
}

#[test]
fn payload_params_and_overrides_reach_the_fmus() {
    let tmp = tempfile::tempdir().unwrap();
    let keep = RunOptions { keep_trace: true, ..Default::default() };
    let prepared = |body: &str| {
        let s = Scenario::load(&scenario_file(tmp.path(), "x.toml", body)).unwrap();
        prepare(&s, &PlantArgs::default(), None).unwrap()
    };
    let run = |body: &str| run_prepared(&prepared(body), &keep).unwrap();
    let base = "duration = 0.05\n[reference]\nkind = \"sine\"\nfrequency_hz = 100.0\n[plant]\nflexure = true\n";
    let a = run(base);
    // payload_g is the plant FMU's m_load in kg: the same run, bit for bit, as setting m_load.
    let payload = base.replace("duration = 0.05\n", "duration = 0.05\npayload_g = 500.0\n");
    let p = prepared(&payload);
    assert!(p.params("plant").contains(&("m_load".into(), Value::Real(0.5))), "{:?}", p.params("plant"));
    let b = run_prepared(&p, &keep).unwrap();
    let b2 = run(&format!("{base}m_load = 0.5\n"));
    assert_eq!(b.recording(), b2.recording(), "payload_g = 500 sets m_load = 0.5 kg");
    // 500 g lowers the flexure mode (f_n / sqrt(1 + m_load / m_eff)) towards the loop's band: the
    // 100 Hz error grows (the paper's Fig. 12; loads.csv of the suite).
    let (ma, mb) = (a.summary.metrics, b.summary.metrics);
    assert!(mb.rms_um > ma.rms_um, "payload: RMS {} µm, without {} µm", mb.rms_um, ma.rms_um);

    // A [plant] override reaches the plant FMU only, as a start value: the run equals, bit for bit,
    // the same loop built by hand with that start value on the plant component.
    let pc = prepared(&format!("{base}a1 = 5000.0\n"));
    assert!(pc.params("plant").contains(&("a1".into(), Value::Real(5000.0))));
    assert!(!pc.params("controller").iter().any(|(n, _)| n == "a1"), "the controller's model keeps its a1");
    let c = run_prepared(&pc, &keep).unwrap();
    let by_hand = {
        let mut q = prepared(base);
        for (name, part) in &mut q.parts {
            if let (true, harness::experiment::Part::Fmu { params, .. }) = (name == "plant", part) {
                params.push(("a1".into(), Value::Real(5000.0)));
            }
        }
        run_prepared(&q, &keep).unwrap()
    };
    assert_eq!(c.recording(), by_hand.recording());
    assert_ne!(c.recording(), a.recording(), "the weaker plant changes the run");
    // A scenario is deterministic.
    assert_eq!(a.recording(), run(base).recording());
    assert_eq!(ma, run(base).summary.metrics);
}

#[test]
fn a_params_file_reaches_both_the_plant_and_the_controllers_model() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |body: &str| {
        let s = Scenario::load(&scenario_file(tmp.path(), "y.toml", body)).unwrap();
        let p = prepare(&s, &PlantArgs::default(), None).unwrap();
        run_prepared(&p, &RunOptions::default()).unwrap().summary.metrics.rms_um
    };
    let params =
        "[duhem]\na0 = -1800.0\na1 = 6500.0\na2 = 3000.0\nalpha = 0.35\nf = [-1.9, 0.9, 0.01]\ng = [0.3, 0.01]\n";
    std::fs::write(tmp.path().join("P.toml"), params).unwrap();
    let body = "duration = 0.05\n[reference]\nkind = \"sine\"\nfrequency_hz = 100.0\n";
    let base = run(body);
    let with_file = run(&format!("params = \"P.toml\"\n{body}"));
    let lines = harness::params::StageParams::load(&tmp.path().join("P.toml")).unwrap().duhem.overrides_text();
    let explicit = run(&format!("{body}[plant]\n{lines}[controller]\n{lines}"));
    assert_ne!(base, with_file, "the identified stage changes the run");
    assert_eq!(with_file, explicit, "params = FILE sets the same values in both FMUs");
    let only_plant = run(&format!("{body}[plant]\n{lines}"));
    assert_ne!(with_file, only_plant, "the controller's internal model gets the values too");
}

#[test]
fn an_emulated_daq_runs_the_scenarios_stage_too() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |body: &str, emulated: bool| {
        let s = Scenario::load(&scenario_file(tmp.path(), "z.toml", body)).unwrap();
        let mut args = PlantArgs::default();
        if emulated {
            args.plant = Some(harness::hil::PlantSpec::Emulated(None));
            args.daq_profile = Some("16bit".into());
        }
        let p = prepare(&s, &args, None).unwrap();
        run_prepared(&p, &RunOptions::default()).unwrap().summary.metrics.rms_um
    };
    // The emulator child is the harness binary (a test's current_exe is the test itself).
    let exe = env!("CARGO_BIN_EXE_harness");
    let body = format!(
        "duration = 0.05\n[reference]\nkind = \"sine\"\nfrequency_hz = 100.0\n[hil.emulator]\nexe = \"{exe}\"\n"
    );
    let changed = format!("{body}[plant]\na1 = 4500.0\nflexure = true\n");
    let (fmu_default, fmu_changed, emu_changed) = (run(&body, false), run(&changed, false), run(&changed, true));
    // 16-bit converters: the emulated run is the FMU run within quantisation, for the changed stage.
    assert!((emu_changed - fmu_changed).abs() < 0.01, "emulated {emu_changed} vs fmu {fmu_changed}");
    assert!((fmu_changed - fmu_default).abs() > 0.05, "the override matters: {fmu_changed} vs {fmu_default}");
}

/// A controller whose output after its k-th step is k + 1 (and its error the same).
struct Count(f64);

impl NativeModel for Count {
    fn describe(&self) -> String {
        "count".into()
    }
    fn ports(&self) -> Vec<NativePort> {
        vec![NativePort::output("u")]
    }
    fn initialize(&mut self, _t0: f64) -> Result<(), String> {
        Ok(())
    }
    fn set_inputs(&mut self, _v: &[f64]) {}
    fn do_step(&mut self, _t: f64, _h: f64) -> Result<(), String> {
        self.0 += 1.0;
        Ok(())
    }
    fn outputs(&self, out: &mut [f64]) {
        out[0] = self.0;
    }
}

/// A sink with one input.
struct Sink;

impl NativeModel for Sink {
    fn describe(&self) -> String {
        "sink".into()
    }
    fn ports(&self) -> Vec<NativePort> {
        vec![NativePort::input("u", 0.0)]
    }
    fn initialize(&mut self, _t0: f64) -> Result<(), String> {
        Ok(())
    }
    fn set_inputs(&mut self, _v: &[f64]) {}
    fn do_step(&mut self, _t: f64, _h: f64) -> Result<(), String> {
        Ok(())
    }
    fn outputs(&self, _out: &mut [f64]) {}
}

#[test]
fn delay_holds_u_back_by_d_samples() {
    for d in [0u32, 1, 2] {
        let sys = System {
            components: vec![
                Component::native("controller", Box::new(Count(0.0))),
                Component::native("plant", Box::new(Sink)),
            ],
            connections: vec![Connection::new("controller", "u", "plant", "u").delayed(d)],
        };
        let cols = Columns::List(vec![
            ("u_ctrl".into(), ("controller".into(), "u".into())),
            ("u".into(), ("plant".into(), "u".into())),
        ]);
        let r = harness::cosim::run(sys, &RunSpec::new(Experiment::new(0.0, 5e-4, 1e-4), RecordSpec::in_memory(cols)))
            .unwrap();
        assert_eq!(r.end, End::Completed);
        let rec = r.record.recording.unwrap();
        // Row t_k+1: the controller's output of its step k is k + 1; the plant got, over step k,
        // the output of step k - d (its value at initialisation, 0, before that).
        assert_eq!(rec.column("u_ctrl").unwrap(), [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        let want: Vec<f64> =
            (0..6).map(|row: i64| if row == 0 { 0.0 } else { (row - d as i64).max(0) as f64 }).collect();
        assert_eq!(rec.column("u").unwrap(), want, "delay {d}");
    }
}

fn loop_record() -> Vec<String> {
    ["x_ref", "dx_ref", "x_meas", "u_ctrl", "u", "e", "sigma", "h_hat", "u1", "u2", "plant.x_true", "plant.h"]
        .iter()
        .map(|s| s.to_string())
        .collect()
}

#[test]
fn a_scenario_and_its_exported_ssp_run_alike_sample_for_sample() {
    let tmp = tempfile::tempdir().unwrap();
    // The paper suite's stage (mismatch, flexure, noise, 16-bit converters, one sample of delay).
    let stage = harness::paper::StageOptions::default();
    let mut s = harness::paper::export::paper_fosmc_scenario(fmu_dir(), Some(&stage), 0.2);
    s.record = Some(loop_record());
    let p = prepare(&s, &PlantArgs::default(), None).unwrap();
    let keep = RunOptions { keep_trace: true, ..Default::default() };
    let a = run_prepared(&p, &keep).unwrap();
    let ssp = tmp.path().join("closed_loop.ssp");
    harness::paper::export::export_prepared(&p, &fmu_dir().join("TrajectoryGenerator.fmu"), &ssp).unwrap();

    let pkg = harness::ssp::SspPackage::open(&ssp, &Default::default()).unwrap();
    let names: Vec<&str> = pkg.ssd.components.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["controller", "plant", "trajectory"]);
    assert_eq!(pkg.ssd.step_size, Some(1e-4));
    assert_eq!(pkg.ssd.run_semantics().0, harness::cosim::Scheme::GaussSeidel);
    assert_eq!(pkg.ssd.connections.iter().find(|c| c.to.0 == "plant").unwrap().delay, 1);
    drop(pkg);

    let text = format!("record = {:?}\n[fmu]\nssp = \"closed_loop.ssp\"\n", loop_record());
    std::fs::write(tmp.path().join("b.toml"), text).unwrap();
    let b_s = Scenario::load(&tmp.path().join("b.toml")).unwrap();
    let pb = prepare(&b_s, &PlantArgs::default(), None).unwrap();
    assert_eq!(pb.reference, "trajectory", "the SSP's TrajectoryGenerator FMU generates the reference");
    assert_eq!(pb.experiment.steps().unwrap(), 2000);
    let b = run_prepared(&pb, &keep).unwrap();
    let (ra, rb) = (a.recording().unwrap(), b.recording().unwrap());
    assert_eq!(ra.len(), 2001);
    assert_eq!(ra, rb, "every column of every row, bit for bit");
    assert_eq!(a.summary.metrics, b.summary.metrics);
    assert!(a.summary.metrics.rms_um.is_finite() && a.summary.metrics.rms_um > 0.0);
}

#[test]
fn the_reference_is_memoised_for_runs_up_to_its_bound_and_gives_the_same_run() {
    let tmp = tempfile::tempdir().unwrap();
    let prepared = |duration: f64| {
        let body = format!("duration = {duration}\n[reference]\nkind = \"sine\"\nfrequency_hz = 50.0\n");
        let s = Scenario::load(&scenario_file(tmp.path(), "m.toml", &body)).unwrap();
        prepare(&s, &PlantArgs::default(), None).unwrap()
    };
    let step = 1e-4;
    let bound = harness::experiment::prepare::MEMO_MAX_STEPS as f64 * step;
    let mut long = prepared(bound * 1.5);
    long.memoise_reference().unwrap();
    assert!(long.reference_memo.is_none(), "a run beyond the bound keeps eval");
    let plain = prepared(0.05);
    let mut memo = plain.clone();
    memo.memoise_reference().unwrap();
    assert!(memo.reference_memo.is_some());
    let keep = RunOptions { keep_trace: true, ..Default::default() };
    let (a, b) = (run_prepared(&plain, &keep).unwrap(), run_prepared(&memo, &keep).unwrap());
    let trace = |o: &harness::experiment::RunOutput| o.recording().unwrap().column("x_ref").unwrap();
    assert_eq!(
        trace(&a).iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        trace(&b).iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    );
    assert_eq!(a.summary.metrics.rms_um.to_bits(), b.summary.metrics.rms_um.to_bits());
}
