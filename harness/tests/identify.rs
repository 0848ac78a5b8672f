//! Identification of eq. 7: data from the plant model with known parameters, recorded
//! through the excitation recorder, are identified back.
use harness::cosim::native::ModelPlant;
use harness::cosim::Component;
use harness::excite::{self, ExciteConfig};
use harness::identify::{self, canonical, DataColumns, DataError, FitError, FitOptions, ReadOptions, Record};
use piezo_models::duhem::{simulate_zoh, DuhemParams, DuhemState};
use piezo_models::plant::{Plant, PlantConfig};

const TS: f64 = 1e-4;

/// A short identification record (2.5 s at 1e-4 s): decaying sinusoids at 2, 10, 40, 100 Hz.
fn id_excitation() -> ExciteConfig {
    ExciteConfig {
        duration_s: 2.5,
        ts: TS,
        freqs_hz: vec![2.0, 10.0, 40.0, 100.0],
        ramp_s: 0.1,
        ..ExciteConfig::default()
    }
}

/// A different excitation for the held-out run: other frequencies, centre and amplitude.
fn holdout_excitation() -> ExciteConfig {
    ExciteConfig {
        duration_s: 1.5,
        ts: TS,
        freqs_hz: vec![3.0, 25.0, 70.0],
        centre_v: 5.0,
        amplitude_v: 3.5,
        decay_to: 0.3,
        ramp_s: 0.1,
        ..ExciteConfig::default()
    }
}

/// The plant model (nominal stage, every option off) with seeded sensor noise, played through the
/// recorder in the co-simulation core.
fn generate(cfg: &ExciteConfig, noise_nm: f64, seed: u64) -> Record {
    let mut pc = PlantConfig::default();
    pc.noise.rms_nm = noise_nm;
    pc.noise.seed = seed;
    let plant = Component::native("plant", Box::new(ModelPlant::new(Plant::new(pc).unwrap())));
    let u = excite::excitation(cfg).unwrap();
    let rt = harness::hil::rt::RtConfig::disabled();
    excite::record(plant, &u, 0.0, cfg.ts, Default::default(), rt).unwrap()
}

fn rms(e: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for v in e {
        s += v * v;
        n += 1;
    }
    (s / n as f64).sqrt()
}

#[test]
fn excitation_stays_in_range_and_is_continuous() {
    let cfg = ExciteConfig::default();
    let u = excite::excitation(&cfg).unwrap();
    assert_eq!(u.len(), 80_000);
    assert!(u.iter().all(|&v| (0.0..=9.0 + 1e-12).contains(&v)));
    assert_eq!(u[0], 0.0);
    // Continuous: the largest step is that of the fastest sinusoid, 2 pi 100 Hz 4.5 V ts = 0.28 V.
    let max_step = u.windows(2).map(|w| (w[1] - w[0]).abs()).fold(0.0, f64::max);
    assert!(max_step < 0.29, "largest step {max_step} V");
    // Full stroke is used and small amplitudes are visited too.
    let hi = u.iter().cloned().fold(f64::MIN, f64::max);
    assert!(hi > 8.9, "max {hi}");
    let bad = ExciteConfig { centre_v: 8.0, ..ExciteConfig::default() };
    assert!(excite::excitation(&bad).unwrap_err().to_string().contains("outside the allowed range"));
    let short = ExciteConfig { duration_s: 0.5, ..ExciteConfig::default() };
    assert!(excite::excitation(&short).unwrap_err().to_string().contains("too short"));
}

#[test]
fn noise_free_data_recover_the_identifiable_combinations() {
    let rec = generate(&id_excitation(), 0.0, 1);
    let fit = identify::identify(&rec, &FitOptions::default()).unwrap();
    let truth = DuhemParams::nominal();
    // The record starts at rest: x = h = u = 0, so the normalised h0 is 0 too.
    let (c, h0c) = canonical(&truth, 0.0, 0.0).unwrap();
    let p = &fit.params;
    eprintln!(
        "noise-free: RMS {:.3e} µm, {} evaluations, {}, {:.2} s; a0 {} vs {}, a1 {} vs {}, alpha {} vs {}",
        fit.metrics.rms_um, fit.evaluations, fit.termination, fit.seconds, p.a0, c.a0, p.a1, c.a1, p.alpha, c.alpha
    );
    // Tolerances: relative 1e-6 on a0, a1 (= a1 + a2 f1 of the truth), alpha; 1e-6 of A * |coefficient|
    // scale on A f_i and A g_j. The fit is exact up to the optimiser's tolerance.
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    assert!(rel(p.a0, c.a0) < 1e-6, "a0 {} vs {}", p.a0, c.a0);
    assert!(rel(p.a1, c.a1) < 1e-6, "a1 {} vs {}", p.a1, c.a1);
    assert_eq!(p.a2, p.a1);
    assert!(rel(p.alpha, c.alpha) < 1e-6, "alpha {} vs {}", p.alpha, c.alpha);
    // f and g matter through A f_i u^i, A g_j u^j over u in 0..9 V: compare those contributions.
    for i in 0..=3 {
        let (got, want) = (p.f[i] * 9f64.powi(i as i32), c.f[i] * 9f64.powi(i as i32));
        assert!((got - want).abs() < 1e-6, "f{i}: {} vs {}", p.f[i], c.f[i]);
    }
    for j in 0..=2 {
        let (got, want) = (p.g[j] * 9f64.powi(j as i32), c.g[j] * 9f64.powi(j as i32));
        assert!((got - want).abs() < 1e-6, "g{j}: {} vs {}", p.g[j], c.g[j]);
    }
    assert!(fit.h0.abs() < 1e-6 && (fit.h0 - h0c).abs() < 1e-6, "h0 {}", fit.h0);
    assert!(fit.x0.abs() < 1e-6, "x0 {}", fit.x0);
    assert!(fit.metrics.rms_um < 1e-6, "rms {}", fit.metrics.rms_um);
    // The identified model and the true one agree on a different input (output equivalence).
    let u = excite::excitation(&holdout_excitation()).unwrap();
    let rest = DuhemState::default();
    let a = simulate_zoh(&truth, &u, TS, rest);
    let b = simulate_zoh(p, &u, TS, rest);
    let e = rms(a.iter().zip(&b).map(|(x, y)| x - y));
    assert!(e < 1e-6, "held-out prediction of the noise-free fit: rms {e} µm");
}

#[test]
fn noisy_data_fit_to_the_noise_level_and_predict_a_held_out_run() {
    let noise_um = 0.005; // 5 nm RMS
    let rec = generate(&id_excitation(), 5.0, 42);
    let fit = identify::identify(&rec, &FitOptions::default()).unwrap();
    let m = fit.metrics;
    eprintln!(
        "noisy: RMS {:.5} µm MAX {:.4} % MA {:.5} µm; initial RMS {:.4} µm; {} evaluations; {:.2} s",
        m.rms_um, m.max_pct, m.ma_um, fit.initial_rms_um, fit.evaluations, fit.seconds
    );
    assert!(m.rms_um < 1.5 * noise_um, "fit RMS {} µm vs noise {noise_um} µm", m.rms_um);
    // Fitting 11 parameters to 25,000 samples cannot push the error far below the noise either.
    assert!(m.rms_um > 0.9 * noise_um, "fit RMS {} µm is below the noise: overfit?", m.rms_um);
    // Held out: another excitation, another noise seed, predicted from rest (its known initial state).
    let hold = generate(&holdout_excitation(), 5.0, 43);
    let xm = simulate_zoh(&fit.params, &hold.u, TS, DuhemState::default());
    let e = rms(hold.x.iter().zip(&xm).map(|(x, y)| x - y));
    eprintln!("held-out prediction RMS {e:.5} µm");
    assert!(e < 1.5 * noise_um, "held-out RMS {e} µm vs noise {noise_um} µm");
    // The estimates lie within 5 sigma of the truth (normalised), for the nonlinear directions.
    let (c, _) = canonical(&DuhemParams::nominal(), 0.0, 0.0).unwrap();
    let s = &fit.sigma;
    let p = &fit.params;
    for (name, got, want, sig) in
        [("a0", p.a0, c.a0, s.a0), ("a1", p.a1, c.a1, s.a1), ("alpha", p.alpha, c.alpha, s.alpha)]
    {
        eprintln!("{name}: {got} vs {want} (sigma {sig:.3e})");
        assert!(sig > 0.0 && sig.is_finite(), "{name}: sigma {sig}");
        assert!((got - want).abs() < 5.0 * sig, "{name}: {got} vs true {want}, sigma {sig}");
    }
    // And the fit recovers the noise level as its residual sigma.
    assert!((fit.residual_sigma_um / noise_um - 1.0).abs() < 0.05, "residual sigma {}", fit.residual_sigma_um);
}

#[test]
fn params_toml_round_trip_and_fit_table() {
    let rec = generate(&id_excitation(), 5.0, 3);
    let fit = identify::identify(&rec, &FitOptions { p: 2, q: 1, ..FitOptions::default() }).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("PARAMS.toml");
    identify::stage_params(&fit, 36.0).save(&path).unwrap();
    let back = harness::params::StageParams::load(&path).unwrap();
    assert_eq!(back.duhem.to_params().unwrap(), fit.params);
    let t = back.extra["fit"].as_table().unwrap();
    assert_eq!(t["n_samples"].as_integer(), Some(rec.len() as i64));
    assert_eq!(t["p"].as_integer(), Some(2));
    assert!((t["rms_um"].as_float().unwrap() - fit.metrics.rms_um).abs() < 1e-15);
    assert_eq!(t["sigma"]["f"].as_array().unwrap().len(), 3);
    // A lower-order model still fits, though not to the noise (the truth is p = 3, q = 2).
    assert!(fit.metrics.rms_um < 0.5, "rms {}", fit.metrics.rms_um);
    let fig = dir.path().join("fig.svg");
    identify::write_figure(&fig, &rec, &fit).unwrap();
    let svg = std::fs::read_to_string(&fig).unwrap();
    assert!(svg.contains("<svg") && svg.contains("model error") && svg.contains("<polyline"), "figure content");
}

fn write(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// A valid CSV body of n rows (a sine input and a lagging output).
fn csv_rows(n: usize, f: impl Fn(usize) -> (f64, f64, f64)) -> String {
    let mut s = String::from("time,u,x\n");
    for k in 0..n {
        let (t, u, x) = f(k);
        s += &format!("{t},{u},{x}\n");
    }
    s
}

#[test]
fn bad_data_get_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let cols = DataColumns::default();
    let ro = ReadOptions::default();
    let good = |k: usize| {
        let t = k as f64 * 1e-3;
        (t, 4.0 + 3.0 * (20.0 * t).sin(), 12.0 + 9.0 * (20.0 * t - 0.1).sin())
    };

    // NaN in x on the 3rd data row = line 4 of the file.
    let s = csv_rows(1000, good);
    let lines: Vec<&str> = s.lines().collect();
    let mut bad: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    bad[3] = "0.002,4.0,NaN".into();
    let p = write(dir.path(), "nan.csv", &(bad.join("\n") + "\n"));
    match identify::read_csv(&p, &cols, &ro) {
        Err(DataError::NotFinite { line: 4, column, .. }) => assert_eq!(column, "x"),
        other => panic!("expected NotFinite at line 4, got {other:?}"),
    }
    let msg = identify::read_csv(&p, &cols, &ro).unwrap_err().to_string();
    assert!(msg.contains("nan.csv") && msg.contains("line 4") && msg.contains("`x`"), "{msg}");

    // Time going backwards at data row 11 (line 12).
    let mut bad: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    bad[11] = "0.005,4.0,12.0".into();
    let p = write(dir.path(), "back.csv", &(bad.join("\n") + "\n"));
    assert!(matches!(identify::read_csv(&p, &cols, &ro), Err(DataError::TimeNotIncreasing { line: 12, .. })));

    // Non-uniform sampling: one step 50 % longer; accepted with --assume-uniform.
    let p = write(
        dir.path(),
        "jitter.csv",
        &csv_rows(1000, |k| {
            let (t, u, x) = good(k);
            (if k >= 500 { t + 0.5e-3 } else { t }, u, x)
        }),
    );
    assert!(matches!(identify::read_csv(&p, &cols, &ro), Err(DataError::NonUniform { line: 502, .. })));
    assert!(identify::read_csv(&p, &cols, &ReadOptions { assume_uniform: true, ..ro.clone() }).is_ok());

    // Missing column, with the mapping option named; and the mapping works.
    let p = write(dir.path(), "names.csv", &csv_rows(1000, good).replacen("time,u,x", "t,volts,x", 1));
    let msg = identify::read_csv(&p, &cols, &ro).unwrap_err().to_string();
    assert!(msg.contains("no column `time`") && msg.contains("--time-col") && msg.contains("`volts`"), "{msg}");
    let mapped = DataColumns { time: "t".into(), u: "volts".into(), x: "x".into() };
    assert_eq!(identify::read_csv(&p, &mapped, &ro).unwrap().len(), 1000);

    // Not a number.
    let p = write(dir.path(), "text.csv", "time,u,x\n0,1,2\n0.001,one,2\n");
    assert!(matches!(identify::read_csv(&p, &cols, &ro), Err(DataError::Parse { line: 3, .. })));

    // Too short.
    let p = write(dir.path(), "short.csv", &csv_rows(50, good));
    let rec = identify::read_csv(&p, &cols, &ro).unwrap();
    let err = identify::identify(&rec, &FitOptions::default()).unwrap_err();
    assert!(matches!(err, FitError::Data(DataError::TooShort { n: 50, .. })), "{err}");

    // Constant input.
    let p = write(dir.path(), "const.csv", &csv_rows(1000, |k| (k as f64 * 1e-3, 3.0, 1.0 + 1e-3 * k as f64)));
    let rec = identify::read_csv(&p, &cols, &ro).unwrap();
    let err = identify::identify(&rec, &FitOptions::default()).unwrap_err();
    assert!(err.to_string().contains("column `u` is constant"), "{err}");

    // In-memory records: a NaN sample and a bad step.
    let mut rec = Record::new("memory", 0.0, 1e-4, vec![1.0; 500], vec![0.0; 500]);
    rec.u[7] = f64::NAN;
    let err = identify::identify(&rec, &FitOptions::default()).unwrap_err();
    assert!(err.to_string().contains("sample 7: u is NaN"), "{err}");
    let rec = Record::new("memory", 0.0, 0.0, vec![1.0; 500], vec![0.0; 500]);
    assert!(identify::identify(&rec, &FitOptions::default()).is_err());

    // Missing file.
    let err = identify::read_csv(&dir.path().join("none.csv"), &cols, &ro).unwrap_err();
    assert!(err.to_string().contains("none.csv") && err.to_string().contains("cannot read"), "{err}");
}

#[test]
fn cli_excite_then_identify() {
    let exe = env!("CARGO_BIN_EXE_harness");
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("DATA.csv");
    let params = dir.path().join("PARAMS.toml");
    let fig = dir.path().join("fig6.svg");
    let out = std::process::Command::new(exe)
        .args(["excite", "--pure-model", "--duration", "2", "--freqs", "3,20,80", "--noise-nm", "5", "--seed", "9"])
        .arg("--out")
        .arg(&data)
        .output()
        .unwrap();
    assert!(out.status.success(), "excite failed: {}", String::from_utf8_lossy(&out.stderr));
    let out = std::process::Command::new(exe)
        .arg("identify")
        .arg(&data)
        .arg("--out")
        .arg(&params)
        .arg("--figure")
        .arg(&fig)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "identify failed: {}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("RMS") && stdout.contains("alpha"), "{stdout}");
    let sp = harness::params::StageParams::load(&params).unwrap();
    let rms = sp.extra["fit"]["rms_um"].as_float().unwrap();
    assert!(rms < 0.0075, "CLI fit RMS {rms} µm");
    assert!(std::fs::read_to_string(&fig).unwrap().contains("<text"));
    // A bad file gets an error naming it, and a non-zero exit.
    let bad = write(dir.path(), "bad.csv", "time,u\n0,1\n");
    let out = std::process::Command::new(exe).arg("identify").arg(&bad).arg("--out").arg(&params).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.csv") && err.contains("no column `x`"), "{err}");
}
