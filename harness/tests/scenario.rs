//! Scenario files: typos and unknown variables are errors naming them; `harness run` writes
//! trace.csv and metrics.json inside --out and nothing elsewhere; the SSP route and the
//! computation delay.
mod paper_support;

use std::path::Path;
use std::process::Command;

use harness::closed_loop::{ControllerOutput, ControllerStep};
use harness::hil::PlantArgs;
use harness::record::Recording;
use harness::scenario::{prepare, run_prepared, Delayed, RunOptions, Scenario};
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
    assert_eq!(list(&work), ["out/metrics.json", "out/trace.csv", "s.toml"]);
    assert!(list(&tmpdir).is_empty(), "temporary files left: {:?}", list(&tmpdir));
    let rec = Recording::read_csv(work.join("out/trace.csv")).unwrap();
    let names: Vec<&str> = rec.columns().iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["x_ref", "x_meas", "u", "plant.x_true"]);
    assert_eq!(rec.len(), 500);
    let t = rec.time();
    assert_eq!((t[0], t[499]), (0.0, 499.0 * 1e-4));
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(work.join("out/metrics.json")).unwrap()).unwrap();
    // t_k = 0.02 .. 0.0499 s: samples 200..=499 (the run ends before t = 0.05).
    assert_eq!(m["window_samples"], 300);
    let rms = m["rms_um"].as_f64().unwrap();
    assert!(rms > 0.0 && rms < 5.0, "{m}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("RMS"), "{stdout}");
}

#[test]
fn payload_params_and_overrides_reach_the_fmus() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |body: &str| {
        let s = Scenario::load(&scenario_file(tmp.path(), "x.toml", body)).unwrap();
        let p = prepare(&s, &PlantArgs::default(), None).unwrap();
        run_prepared(&p, &RunOptions::default()).unwrap().summary.metrics.rms_um
    };
    let base = "duration = 0.05\n[reference]\nkind = \"sine\"\nfrequency_hz = 100.0\n[plant]\nflexure = true\n";
    let a = run(base);
    let b = run(&base.replace("duration = 0.05\n", "duration = 0.05\npayload_g = 500.0\n"));
    assert_ne!(a, b, "a 500 g payload lowers the flexure mode and changes the error");
    let c = run(&format!("{base}a1 = 5000.0\n"));
    assert_ne!(a, c, "a plant override changes the run");
    // A scenario is deterministic.
    assert_eq!(a, run(base));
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

struct Count(f64);
impl ControllerStep for Count {
    fn step(&mut self, _: f64, _: f64, _: f64, _: f64, _: f64) -> Result<ControllerOutput, String> {
        self.0 += 1.0;
        Ok(ControllerOutput { u: self.0, e: self.0, ..Default::default() })
    }
}

#[test]
fn delay_holds_u_back_by_d_samples_and_keeps_the_diagnostics_current() {
    let mut d = Delayed::new(Count(0.0), 2);
    let got: Vec<(f64, f64)> = (0..5).map(|_| d.step(0.0, 1e-4, 0.0, 0.0, 0.0).map(|o| (o.u, o.e)).unwrap()).collect();
    assert_eq!(got, [(0.0, 1.0), (0.0, 2.0), (1.0, 3.0), (2.0, 4.0), (3.0, 5.0)]);
    let mut d0 = Delayed::new(Count(0.0), 0);
    assert_eq!(d0.step(0.0, 1e-4, 0.0, 0.0, 0.0).unwrap().u, 1.0);
}

#[test]
fn the_exported_ssp_runs_like_the_same_scenario() {
    let tmp = tempfile::tempdir().unwrap();
    let ssp = tmp.path().join("closed_loop.ssp");
    let stage = harness::paper::StageOptions::default();
    harness::paper::export::export_ssp(&ssp, fmu_dir(), Some(&stage), 0.2).unwrap();
    let pkg = harness::ssp::SspPackage::open(&ssp, &Default::default()).unwrap();
    let names: Vec<&str> = pkg.ssd.components.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["controller", "plant", "trajectory"]);
    assert_eq!(pkg.ssd.step_size, Some(1e-4));
    drop(pkg);
    std::fs::write(tmp.path().join("a.toml"), "[fmu]\nssp = \"closed_loop.ssp\"\n").unwrap();
    let a = Scenario::load(&tmp.path().join("a.toml")).unwrap();
    let pa = prepare(&a, &PlantArgs::default(), None).unwrap();
    assert_eq!(pa.n_samples, 2000);
    let ra = run_prepared(&pa, &RunOptions::default()).unwrap().summary;
    // The same run spelled out: the stage's plant table, FOSMC, the 1 Hz paper sine.
    let mut b = Scenario::new(0.2, tmp.path());
    b.fmu.plant = Some(fmu_dir().join("PiezoStage.fmu"));
    b.fmu.controller = Some(fmu_dir().join("StageController.fmu"));
    b.plant = harness::paper::stage_scenario_plant(&stage, &piezo_models::duhem::DuhemParams::nominal());
    b.controller.insert("algorithm".into(), "FOSMC".into());
    let rb = run_prepared(&prepare(&b, &PlantArgs::default(), None).unwrap(), &RunOptions::default()).unwrap().summary;
    assert_eq!(ra.metrics, rb.metrics);
    assert!(ra.metrics.rms_um.is_finite() && ra.metrics.rms_um < 5.0);
}
