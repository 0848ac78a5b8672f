//! The robust protocol's pieces: the committed uncertainty set (centred on the controller's model,
//! both signs of mismatch), stages drawn from (seed, split, index) with disjoint training and test
//! sets, stages reaching the plant, bad sets refused with every problem named, and the run verdicts
//! on known cases (limit cycles caught, clean runs ok).
mod paper_support;

use std::path::Path;

use harness::experiment::metrics::{classify, ReferenceScale, Verdict, HF_SHARE_LIMIT};
use harness::experiment::uncertainty::{self, Dist, Split, UncertaintyFile};
use harness::experiment::{prepare, run_prepared, LoadedFmus, Prepared, ReferenceSpec, RunOptions, RunSummary};
use harness::hil::PlantArgs;
use harness::paper::{stage_scenario, PaperOptions};
use paper_support::fmu_dir;

fn fmus() -> LoadedFmus {
    LoadedFmus::load(&fmu_dir().join("PiezoStage.fmu"), &fmu_dir().join("StageController.fmu")).unwrap()
}

/// The paper suite's stage (its plant mismatched against the controller's model), with a reference,
/// an algorithm and optionally a [controller] table and a payload.
fn suite_run(f: Option<f64>, algorithm: &str, params: Option<&Path>, payload_g: f64) -> Prepared {
    let mut o = PaperOptions::new(Path::new("."));
    o.fmu_dir = fmu_dir().to_path_buf();
    let model = piezo_models::duhem::DuhemParams::nominal();
    let mut s = stage_scenario(&o, &model, harness::paper::duration(f, false), payload_g);
    s.record = Some(Vec::new());
    s.reference = Some(match f {
        Some(f) => ReferenceSpec::paper_sine(f),
        None => ReferenceSpec::Triangle { vertices_um: None, segment_s: None },
    });
    s.controller.insert("algorithm".into(), algorithm.into());
    if let Some(p) = params {
        s.apply_controller_params(p).unwrap();
    }
    prepare(&s, &PlantArgs::default(), Some(&fmus())).unwrap()
}

fn run(p: &Prepared) -> (RunSummary, Verdict) {
    let s = run_prepared(p, &RunOptions::default()).unwrap().summary;
    let v = classify(&s, &ReferenceScale::of(p).unwrap());
    (s, v)
}

fn committed_set(base: &Prepared) -> uncertainty::UncertaintySet {
    uncertainty::load(&harness::experiment::uncertainty::default_path(), base).unwrap()
}

#[test]
fn the_committed_set_is_centred_on_the_controllers_model_and_its_stages_reach_the_plant() {
    let base = suite_run(Some(1.0), "FOSMC", None, 0.0);
    let set = committed_set(&base);
    let m = piezo_models::duhem::DuhemParams::nominal();
    let range = |n: &str| match &set.entries.iter().find(|e| e.name == n).unwrap().dist {
        Dist::Uniform { lo, hi } => (*lo, *hi),
        d => panic!("{n}: {d:?}"),
    };
    // Relative entries around the controller's model, not the suite's mismatched plant (a1 0.9 x).
    for (n, c, pct) in
        [("a1", m.a1, 10.0), ("a2", m.a2, 10.0), ("alpha", m.alpha, 10.0), ("f1", m.f[1], 10.0), ("g0", m.g[0], 10.0)]
    {
        let (lo, hi) = range(n);
        assert!(
            (lo - c * (1.0 - pct / 100.0)).abs() < 1e-9 * c.abs()
                && (hi - c * (1.0 + pct / 100.0)).abs() < 1e-9 * c.abs(),
            "{n}: [{lo}, {hi}] around {c}"
        );
    }
    assert_eq!(range("payload_g"), (0.0, 500.0));
    assert_eq!(range("zeta"), (0.2, 0.5));
    assert_eq!(range("noise_rms"), (2.0, 6.0));
    let (lo, hi) = range("amp_gain");
    assert!((lo - 15.0 * 0.95).abs() < 1e-12 && (hi - 15.0 * 1.05).abs() < 1e-12);
    assert_eq!((set.seed, set.train_stages, set.test_stages), (1, 16, 200));

    // Disjoint splits: no test stage equals a training stage, in any drawn value; draws are
    // reproducible and do not depend on what else is drawn.
    let train = set.stages(Split::Train, 16);
    let test = set.stages(Split::Test, 200);
    for a in &test {
        for b in &train {
            assert!(
                a.values.iter().zip(&b.values).any(|(x, y)| x.1 != y.1),
                "test {} equals train {}",
                a.index,
                b.index
            );
        }
        assert_eq!(a.split, "test");
    }
    assert_eq!(set.draw(Split::Test, 117), test[117]);
    assert_ne!(set.draw(Split::Test, 0), set.draw(Split::Train, 0));
    // Both signs of mismatch and both delays occur; every value inside its law.
    let a1: Vec<f64> = test.iter().map(|s| s.value("a1").unwrap()).collect();
    assert!(a1.iter().any(|v| *v < m.a1) && a1.iter().any(|v| *v > m.a1));
    let delays: Vec<f64> = test.iter().map(|s| s.value("delay_samples").unwrap()).collect();
    assert!(delays.contains(&1.0) && delays.contains(&2.0) && delays.iter().all(|d| *d == 1.0 || *d == 2.0));
    let seeds: Vec<f64> = test.iter().map(|s| s.value("seed").unwrap()).collect();
    assert!(seeds.iter().all(|s| *s >= 1.0 && s.fract() == 0.0) && seeds.windows(2).any(|w| w[0] != w[1]));

    // A stage reaches the plant: its values are the prepared run's, and the run differs.
    let st = &test[3];
    let q = set.apply(&base, st).unwrap();
    let p = |n: &str| harness::experiment::metrics::param_f64(&q, "plant", n).unwrap();
    assert_eq!(p("a1"), st.value("a1").unwrap());
    assert_eq!(p("m_load"), st.value("payload_g").unwrap() * 1e-3);
    assert_eq!(p("seed"), st.value("seed").unwrap());
    assert_eq!(q.delay_samples, st.value("delay_samples").unwrap() as u32);
    assert_ne!(run(&q).0.metrics, run(&base).0.metrics);
}

#[test]
fn a_bad_set_is_refused_with_every_problem_named() {
    let base = suite_run(Some(1.0), "FOSMC", None, 0.0);
    let text = r#"
seed = 1
train_stages = 4
test_stages = 4
[[parameter]]
name = "a11"
distribution = "uniform"
relative_pct = 10
unit = "um/(V.s)"
[[parameter]]
name = "zeta"
distribution = "uniform"
unit = "1"
[[parameter]]
name = "delay_samples"
distribution = "uniform"
range = [1, 2]
unit = "samples"
[[parameter]]
name = "phi"
distribution = "uniform"
relative_pct = 5
unit = "um/s"
"#;
    let f: UncertaintyFile = toml::from_str(text).unwrap();
    let e = f.resolve("bad.toml", &base).unwrap_err().to_string();
    for needle in [
        "a11",
        "did you mean",
        "zeta",
        "exactly one of relative_pct",
        "delay_samples",
        "choice",
        "phi",
        "not a parameter",
    ] {
        assert!(e.contains(needle), "`{e}` lacks `{needle}`");
    }
}

#[test]
fn verdicts_catch_the_known_limit_cycles_and_pass_clean_runs() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/single_stage_tuned");
    // Limit cycles that must be caught: the single-stage tuned FOSMC from 400 g and AFOSMC from
    // 200 g on the 1 Hz sine, and Table 1's PID on the suite's stage. Each is caught by the
    // oscillation rule itself, with at least twice the limit (so a 2x weaker detector still
    // catches it).
    let mut caught = vec![
        ("single-stage FOSMC 400 g", suite_run(Some(1.0), "FOSMC", Some(&fixtures.join("fosmc.toml")), 400.0)),
        ("single-stage AFOSMC 200 g", suite_run(Some(1.0), "AFOSMC", Some(&fixtures.join("afosmc.toml")), 200.0)),
    ];
    for f in [1.0, 50.0, 100.0] {
        caught.push(("Table 1 PID", suite_run(Some(f), "PID", None, 0.0)));
    }
    for (what, p) in &caught {
        let (s, v) = run(p);
        assert!(v != Verdict::Ok, "{what}: {v:?}");
        assert!(
            s.u_hf_share >= 2.0 * HF_SHARE_LIMIT,
            "{what}: u's share above the band {} < 2 x {HF_SHARE_LIMIT}",
            s.u_hf_share
        );
    }
    // Clean runs that must stay ok: Table 1's FOSMC at every payload and reference, with at least
    // a factor 2 of room below the limit (so a 2x more sensitive detector would still pass them).
    for f in [Some(1.0), Some(50.0), Some(100.0), None] {
        for m in [0.0, 100.0, 200.0, 300.0, 400.0, 500.0] {
            let (s, v) = run(&suite_run(f, "FOSMC", None, m));
            assert_eq!(v, Verdict::Ok, "Table 1 FOSMC {f:?} Hz {m} g");
            assert!(s.u_hf_share <= HF_SHARE_LIMIT / 2.0, "Table 1 FOSMC {f:?} Hz {m} g: {}", s.u_hf_share);
        }
    }
    // The same single-stage tuned FOSMC without the payload tracks: the verdict is the loop's, not
    // the file's.
    let (_, v) = run(&suite_run(Some(1.0), "FOSMC", Some(&fixtures.join("fosmc.toml")), 0.0));
    assert_eq!(v, Verdict::Ok);
}

#[test]
fn the_true_error_leaves_out_the_sensor_noise() {
    // At 1 Hz the measured error of a tight loop is mostly the 4 nm sensor noise: the true error
    // is smaller; without noise and quantisation the two are the same run's, equal.
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/single_stage_tuned");
    let p = suite_run(Some(1.0), "FOSMC", Some(&fixtures.join("fosmc.toml")), 0.0);
    let (s, _) = run(&p);
    assert!(s.rms_true_um < s.metrics.rms_um, "{} vs {}", s.rms_true_um, s.metrics.rms_um);
    // RMS of the sum of independent errors: measured^2 ~ true^2 + noise^2, noise 4 nm (+- 50 %).
    let noise = (s.metrics.rms_um.powi(2) - s.rms_true_um.powi(2)).sqrt();
    assert!((0.002..0.006).contains(&noise), "noise part {noise} µm");
    let mut q = p.clone();
    for (n, v) in [("noise_rms", toml::Value::Float(0.0)), ("adc_bits", toml::Value::Integer(0))] {
        q.set_parameter("plant", n, &v).unwrap();
    }
    let (s, _) = run(&q);
    assert_eq!(s.rms_true_um, s.metrics.rms_um);
    assert_eq!(s.max_true_pct, s.metrics.max_pct);
}
