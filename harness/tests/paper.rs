//! The paper suite at reduced length (`--quick`): serial and parallel runs give identical
//! results; every file is written, parseable and has the exact columns; the properties the report
//! states hold; nothing is written outside --out.
mod paper_support;

use harness::paper::report::ranking;
use harness::paper::{run_paper, run_suite, Group, PaperOptions, CONTROLLERS, FREQUENCIES};
use harness::record::Recording;
use paper_support::{fmu_dir, list};

fn options(out: &std::path::Path) -> PaperOptions {
    let mut o = PaperOptions::new(out);
    o.quick = true;
    o.fmu_dir = fmu_dir().to_path_buf();
    o.progress = false;
    // A small Monte Carlo: the suite's structure, not its statistics, is under test here.
    o.robust_samples = Some(4);
    o
}

fn csv(text: &str) -> (String, Vec<Vec<String>>) {
    let mut lines = text.lines();
    let head = lines.next().unwrap().to_string();
    (head, lines.map(|l| l.split(',').map(str::to_string).collect()).collect())
}

#[test]
fn quick_suite_serial_equals_parallel_and_writes_every_file() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("paper");
    let mut serial = options(&out);
    serial.serial = true;
    let mut parallel = options(&out);
    parallel.jobs = Some(2);
    // Serial, traces kept in memory only; parallel, the whole job into --out.
    let a = run_suite(&serial, None).unwrap();
    let b = run_paper(&parallel).unwrap();
    assert_eq!((a.threads, b.threads), (1, 2));
    // Table 1: 12 Table 2 (4 controllers x 3 sines), 3 triangle, 36 loads (2 x 3 x 6), 5 disturbance runs;
    // tuned: 12 Table 2, 3 triangle, 36 loads; held out: 2 gain sets x 4 controllers x 3 frequencies x 3
    // seeds; Monte Carlo: 2 x 4 x 4 samples.
    assert_eq!(a.runs.len(), 12 + 3 + 36 + 5 + 12 + 3 + 36 + 72 + 32);
    assert_eq!(a.tuned.len(), 4);
    // Traces for Table 2, the triangle, the loads (both gain sets) and the disturbance runs; none for
    // held-out seeds and samples.
    assert_eq!(b.runs.iter().filter(|x| x.spec.trace).count(), 56 + 12 + 3 + 36);
    assert!(!a.partial() && !b.partial());
    for (x, y) in a.runs.iter().zip(&b.runs) {
        assert_eq!(x.spec.id, y.spec.id);
        assert_eq!(x.output.summary, y.output.summary, "{}", x.spec.id);
        assert_eq!(x.output.recording(), y.output.recording(), "{}", x.spec.id);
    }
    assert_eq!(harness::paper::table2_csv(&a), harness::paper::table2_csv(&b));

    // Nothing outside --out, and the result directory lists what it holds.
    assert!(list(tmp.path()).iter().all(|p| p.starts_with("paper/")), "{:?}", list(tmp.path()));
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["stopped"], "completed");
    let listed: Vec<String> =
        manifest["files"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect();
    let mut on_disk: Vec<String> = list(&out).into_iter().filter(|f| f != "manifest.json").collect();
    on_disk.sort();
    assert_eq!(listed, on_disk);

    let (head, rows) = csv(&std::fs::read_to_string(out.join("table2.csv")).unwrap());
    assert_eq!(head, "controller,frequency_hz,rms_um,max_pct,ma_um");
    assert_eq!(rows.len(), 12);
    for r in &rows {
        assert!(CONTROLLERS.contains(&r[0].as_str()), "{r:?}");
        assert!(FREQUENCIES.contains(&r[1].parse::<f64>().unwrap()));
        for v in &r[2..] {
            let v: f64 = v.parse().unwrap();
            assert!(v.is_finite() && v > 0.0, "{r:?}");
        }
    }
    let (head, rows) = csv(&std::fs::read_to_string(out.join("triangle.csv")).unwrap());
    assert_eq!(head, "controller,rms_um,max_pct,ma_um,sigma_bound_um");
    assert_eq!(rows.iter().map(|r| r[0].as_str()).collect::<Vec<_>>(), ["SMC", "FOSMC", "AFOSMC"]);
    let (head, rows) = csv(&std::fs::read_to_string(out.join("loads.csv")).unwrap());
    assert_eq!(head, "controller,frequency_hz,payload_g,f_n_hz,rms_um,max_pct,ma_um");
    assert_eq!(rows.len(), 36);
    // The flexure mode falls with the payload: f_n / sqrt(1 + m / 0.5 kg).
    let fnz: Vec<f64> = rows[..6].iter().map(|r| r[3].parse().unwrap()).collect();
    assert!(fnz.windows(2).all(|w| w[1] < w[0]) && (fnz[5] - 1500.0 / 2f64.sqrt()).abs() < 0.1, "{fnz:?}");
    for x in b.runs.iter().filter(|x| x.spec.trace) {
        let rec = Recording::read_csv(out.join("traces").join(format!("{}.csv", x.spec.id))).unwrap();
        assert_eq!(&rec, x.output.recording().unwrap(), "{}: the file holds the run's rows, bit for bit", x.spec.id);
        let names: Vec<&str> = rec.columns().iter().map(|c| c.name.as_str()).collect();
        let mut want = vec!["x_ref", "x_meas", "u", "e", "sigma"];
        match x.spec.group {
            Group::PhiStep => want.extend(["phi_hat", "plant.phi"]),
            Group::PayloadStep => want.extend(["phi_hat", "plant.m_load"]),
            Group::Noise => want.push("phi_hat"),
            _ if x.spec.controller == "AFOSMC" => want.push("phi_hat"),
            _ => {}
        }
        assert_eq!(names, want, "{}", x.spec.id);
    }
    // The disturbance table: one row per run, AFOSMC rejecting the phi step better than FOSMC.
    let (head, rows) = csv(&std::fs::read_to_string(out.join("disturbance.csv")).unwrap());
    assert_eq!(
        head,
        "experiment,controller,rms_before_um,rms_after_um,max_after_um,phi_hat_before_um_s,phi_hat_final_um_s,\
         phi_hat_max_um_s,phi_hat_rise_s"
    );
    assert_eq!(rows.len(), 5);
    let after = |e: &str, c: &str| -> f64 {
        rows.iter().find(|r| r[0] == e && r[1] == c).unwrap_or_else(|| panic!("{e} {c}"))[3].parse().unwrap()
    };
    assert!(after("phi_step", "AFOSMC") < after("phi_step", "FOSMC"));
    for f in [
        "fig7_sine_1hz",
        "fig8_sine_50hz",
        "fig9_sine_100hz",
        "fig10_rms_max",
        "fig11_triangle",
        "fig12_loads",
        "fig13_disturbance",
    ] {
        let svg = std::fs::read_to_string(out.join(format!("{f}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("</svg>"), "{f}");
    }
    let (head, rows) = csv(&std::fs::read_to_string(out.join("table2_tuned.csv")).unwrap());
    assert_eq!(head, "controller,frequency_hz,rms_um,max_pct,ma_um");
    assert_eq!(rows.len(), 12);
    let (head, rows) = csv(&std::fs::read_to_string(out.join("robustness.csv")).unwrap());
    assert_eq!(head, "controller,gains,samples,median_rms_um,p90_rms_um,worst_rms_um,diverged_pct");
    assert_eq!(
        rows.iter().map(|r| format!("{} {} {}", r[0], r[1], r[2])).collect::<Vec<_>>(),
        [
            "PID table1 4",
            "SMC table1 4",
            "FOSMC table1 4",
            "AFOSMC table1 4",
            "PID tuned 4",
            "SMC tuned 4",
            "FOSMC tuned 4",
            "AFOSMC tuned 4"
        ]
    );
    for f in ["pid", "smc", "fosmc", "afosmc"] {
        assert!(out.join("tuned").join(format!("{f}.toml")).is_file(), "the tuned file {f}.toml beside the results");
    }
    // The tuned runs use the tuned gains: the committed file's 1 Hz RMS (full-length training run)
    // differs from Table 1's, and the Table 1 rows are those of a suite without tuned runs.
    let mut plain = options(&out);
    plain.tuned = false;
    let p = run_suite(&plain, None).unwrap();
    assert_eq!(p.runs.len(), 12 + 3 + 36 + 5);
    assert_eq!(harness::paper::table2_csv(&p), harness::paper::table2_csv(&a));
    for c in CONTROLLERS {
        for f in FREQUENCIES {
            let g = |gains| a.find_gains(gains, Group::Table2, c, Some(f), 0.0).unwrap().summary().metrics.rms_um;
            assert_ne!(
                g(harness::paper::Gains::Tuned),
                g(harness::paper::Gains::Table1),
                "{c} {f} Hz: the tuned gains were applied"
            );
        }
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "## Tuned gains",
        "### Improvement of FOSMC in RMS error, tuned",
        "### The tuned gains",
        "sigma",
        "Monte Carlo",
        "## Held-out",
    ] {
        assert!(report.contains(needle), "report.md lacks {needle}");
    }
    for needle in ["## Table 2", "0.4704", "59.17", "## Chattering", "+-0.8446", "## Payloads", "What matches"] {
        assert!(report.contains(needle), "report.md lacks {needle}");
    }

    // The properties the report states, as this suite obtains them: at every frequency FOSMC
    // tracks best and PID worst (the paper's ranking), and the report says so.
    for f in FREQUENCIES {
        let order: Vec<&str> = ranking(&b, f).iter().map(|x| x.0).collect();
        assert_eq!(order, ["FOSMC", "SMC", "PID"], "{f} Hz");
    }
    assert!(report.contains("holds at every frequency"));
    let tri = |c| b.find(Group::Triangle, c, None, 0.0).unwrap().summary().metrics.rms_um;
    assert!(tri("FOSMC") < tri("SMC"));
    assert!(report.contains("FOSMC better, as in the paper"));
}
