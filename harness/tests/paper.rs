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

// Long on purpose: one quick suite (two runs of 2771 runs each, the costliest fixture of the tests)
// serves every check of what the suite writes, so the checks share it instead of each paying for it.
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
    // seeds; the test set: 2 gain sets x 4 controllers x 4 references x 4 stages; the ablation ladder's
    // other 4 rungs x 4 references x 4 stages; the sweep: 8 rungs x 12 frequencies x 2 stages.
    assert_eq!(a.runs.len(), 12 + 3 + 36 + 5 + 12 + 3 + 36 + 72 + 128 + 64 + 192);
    assert_eq!(a.tuned.len(), 8);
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

    // The test set, sharded: `harness robust` on the written scenario with the tuned file runs what the
    // suite ran on the same stages, bit for bit (so a larger test set is one job array away).
    let side = tempfile::tempdir().unwrap();
    let sc = side.path().join("scenarios");
    let written = harness::paper::write_test_scenarios(&serial, &sc).unwrap();
    assert_eq!(written.len(), 4);
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_harness"))
        .arg("robust")
        .arg(sc.join("sine_1hz.toml"))
        .arg("--uncertainty")
        .arg(repo.join("scenarios/uncertainty.toml"))
        .args(["--samples", "4", "--shard", "1/2", "--controller-params"])
        .arg(repo.join("scenarios/tuned/fosmc.toml"))
        .arg("--out")
        .arg(side.path().join("shard"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (head, rows) = csv(&std::fs::read_to_string(side.path().join("shard/samples.csv")).unwrap());
    let col = |name: &str| head.split(',').position(|c| c == name).unwrap();
    assert_eq!(rows.iter().map(|r| r[0].as_str()).collect::<Vec<_>>(), ["1", "3"], "shard 1/2 of 4 stages");
    for r in &rows {
        let i: u64 = r[0].parse().unwrap();
        let suite = a
            .all(harness::paper::Gains::Tuned, Group::Robust, "FOSMC")
            .into_iter()
            .find(|x| x.spec.frequency_hz == Some(1.0) && x.spec.sample == Some(i))
            .unwrap();
        let rms: f64 = r[col("rms_um")].parse().unwrap();
        assert_eq!(rms.to_bits(), suite.summary().metrics.rms_um.to_bits(), "stage {i}");
    }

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
    assert_eq!(head, "controller,frequency_hz,rms_um,max_pct,ma_um,rms_true_um,max_true_pct");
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
    // The figures of the tuned gains and of the robust comparison: each file is there and names
    // its series (a legend entry may add "(N diverged)"); the Table 1 figures name no tuned one.
    let sines = ["PID tuned", "SMC tuned", "FOSMC tuned", "AFOSMC tuned", "Fig. 7(a) tracking, 1 Hz, tuned gains"];
    let cdf = ["PID", "SMC", "FOSMC", "AFOSMC", "PID tuned", "SMC tuned", "FOSMC tuned", "AFOSMC tuned"];
    let margin_rows: Vec<String> =
        CONTROLLERS.iter().flat_map(|c| [format!("{c} nominal"), format!("{c} tuned nominal")]).collect();
    let margin_rows: Vec<&str> = margin_rows.iter().map(String::as_str).collect();
    for (f, labels) in [
        ("fig7_sine_1hz_tuned", &sines[..]),
        ("fig8_sine_50hz_tuned", &sines[..4]),
        ("fig9_sine_100hz_tuned", &sines[..4]),
        ("fig10_rms_max_tuned", &sines[..4]),
        ("fig11_triangle_tuned", &sines[1..4]),
        ("fig12_loads_both", &["FOSMC", "AFOSMC", "FOSMC tuned", "AFOSMC tuned"][..]),
        ("fig14_test_cdf", &cdf[..]),
        ("fig15_margins", &margin_rows[..]),
    ] {
        let svg = std::fs::read_to_string(out.join(format!("{f}.svg"))).unwrap_or_else(|e| panic!("{f}.svg: {e}"));
        let texts: Vec<&str> = svg.lines().map(str::trim).collect();
        for l in labels {
            let named = texts.iter().any(|t| t == l || t.starts_with(&format!("{l} (")));
            assert!(named, "{f}.svg has no series {l:?}");
        }
    }
    for f in ["fig7_sine_1hz", "fig10_rms_max", "fig11_triangle", "fig12_loads"] {
        let svg = std::fs::read_to_string(out.join(format!("{f}.svg"))).unwrap();
        assert!(!svg.contains("tuned"), "{f}.svg: Table 1's gains only");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for f in ["fig7_sine_1hz_tuned", "fig11_triangle_tuned", "fig12_loads_both", "fig14_test_cdf", "fig15_margins"] {
        assert!(md.contains(&format!("`{f}.svg`")), "report.md does not list {f}.svg");
    }
    let (head, rows) = csv(&std::fs::read_to_string(out.join("table2_tuned.csv")).unwrap());
    assert_eq!(head, "controller,frequency_hz,rms_um,max_pct,ma_um,rms_true_um,max_true_pct");
    assert_eq!(rows.len(), 12);
    let (head, rows) = csv(&std::fs::read_to_string(out.join("robustness.csv")).unwrap());
    assert_eq!(
        head,
        "controller,gains,samples,median_rms_um,p90_rms_um,worst_rms_um,diverged_pct,reference,degraded_pct,\
         diverged_ci_lo_pct,diverged_ci_hi_pct,degraded_ci_lo_pct,degraded_ci_hi_pct,median_rms_true_um"
    );
    let mut want = Vec::new();
    for g in ["table1", "tuned"] {
        for c in CONTROLLERS {
            for f in ["1hz", "50hz", "100hz", "triangle"] {
                want.push(format!("{c} {g} 4 {f}"));
            }
        }
    }
    assert_eq!(rows.iter().map(|r| format!("{} {} {} {}", r[0], r[1], r[2], r[7])).collect::<Vec<_>>(), want);
    // The intervals hold the rates; a rate of 0 of 4 has the Clopper-Pearson upper bound 1 - 0.025^(1/4).
    for r in &rows {
        let v: Vec<f64> = [6, 8, 9, 10, 11, 12].iter().map(|&i| r[i].parse().unwrap()).collect();
        assert!(v[2] <= v[0] && v[0] <= v[3], "diverged {} outside [{}, {}]: {r:?}", v[0], v[2], v[3]);
        assert!(v[4] <= v[1] && v[1] <= v[5], "degraded {} outside [{}, {}]: {r:?}", v[1], v[4], v[5]);
        if v[0] == 0.0 {
            assert!((v[3] - 100.0 * (1.0 - 0.025f64.powf(0.25))).abs() < 1e-9, "{r:?}");
        }
    }
    let (head, rows) = csv(&std::fs::read_to_string(out.join("paired.csv")).unwrap());
    assert_eq!(head, "controller,versus,gains,reference,stages,median_ratio,ci_lo,ci_hi");
    assert_eq!(rows.len(), 2 * 4 * 3, "PID, SMC, AFOSMC against FOSMC, 2 gain sets, 4 references");
    let (head, rows) = csv(&std::fs::read_to_string(out.join("margins.csv")).unwrap());
    assert_eq!(head, "controller,gains,stage,gain_down,gain_up,extra_delay_samples");
    assert!(rows.len() >= 8 && rows.len() <= 16, "nominal and worst stage per controller and gain set: {rows:?}");
    for r in &rows {
        let (d, u): (f64, f64) = (r[3].parse().unwrap(), r[4].parse().unwrap());
        let x: i64 = r[5].parse().unwrap();
        // A stage that holds as it is holds over a bracket around 1; one that fails has none.
        assert!((x >= 0 && d <= 1.0 && u >= 1.0) || (x == -1 && d.is_nan() && u.is_nan()), "{r:?}");
    }
    for f in ["pid", "smc", "fosmc", "afosmc", "ff-pi", "smc-bl", "ismc-2p", "fosmc-lin"] {
        assert!(out.join("tuned").join(format!("{f}.toml")).is_file(), "the tuned file {f}.toml beside the results");
    }
    // The ablation ladder: every rung at every reference, FOSMC's ratio to itself 1, and the
    // base controllers' ratios the same pairs as paired.csv's tuned ones.
    let (head, rows) = csv(&std::fs::read_to_string(out.join("ablation.csv")).unwrap());
    assert_eq!(
        head,
        "controller,reference,stages,median_rms_um,p90_rms_um,worst_rms_um,degraded_pct,degraded_ci_lo_pct,\
         degraded_ci_hi_pct,diverged_pct,diverged_ci_lo_pct,diverged_ci_hi_pct,ratio_vs_fosmc,ratio_ci_lo,ratio_ci_hi"
    );
    assert_eq!(rows.len(), 8 * 4);
    let names: Vec<&str> = harness::experiment::tune::RUNGS.iter().map(|r| r.name).collect();
    let (_, paired) = csv(&std::fs::read_to_string(out.join("paired.csv")).unwrap());
    for r in &rows {
        assert!(names.contains(&r[0].as_str()), "{r:?}");
        assert_eq!(r[2], "4", "{r:?}");
        let ratio: Vec<f64> = r[12..15].iter().map(|v| v.parse().unwrap()).collect();
        if r[0] == "FOSMC" {
            assert_eq!(ratio, [1.0, 1.0, 1.0]);
        }
        if let Some(p) = paired.iter().find(|p| p[0] == r[0] && p[2] == "tuned" && p[3] == r[1]) {
            let want: Vec<f64> = p[5..8].iter().map(|v| v.parse().unwrap()).collect();
            assert_eq!(ratio, want, "{r:?} against paired.csv {p:?}");
        }
        assert!(ratio[1] <= ratio[0] && ratio[0] <= ratio[2], "{r:?}");
    }
    // The sweep: every rung, 12 frequencies, 2 stages. The fundamental of the error cannot carry more
    // than the error's whole RMS (Parseval: |E| / sqrt 2 <= RMS e over the same window), and
    // |E| = gain x 18 µm.
    let (head, rows) = csv(&std::fs::read_to_string(out.join("sweep.csv")).unwrap());
    assert_eq!(head, "controller,stage,frequency_hz,error_gain,error_gain_db,phase_deg,rms_um,saturated_pct");
    assert_eq!(rows.len(), 8 * 12 * 2);
    for r in &rows {
        let v: Vec<f64> = r[2..].iter().map(|v| v.parse().unwrap()).collect();
        let (gain, db, phase, rms) = (v[1], v[2], v[3], v[4]);
        assert!(gain > 0.0 && (db - 20.0 * gain.log10()).abs() < 1e-9, "{r:?}");
        assert!(phase > -180.0 && phase <= 180.0, "{r:?}");
        assert!(gain * 18.0 / 2f64.sqrt() <= rms * 1.02, "{r:?}: the fundamental exceeds the RMS");
    }
    assert!(out.join("fig16_sweep.svg").is_file());
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("### What each part of FOSMC contributes"), "the ablation section");
    // The tuned runs use the tuned gains: the committed file's 1 Hz RMS (full-length training run)
    // differs from Table 1's, and the Table 1 rows are those of a suite without tuned runs.
    let mut plain = options(&out);
    plain.tuned = false;
    let p = run_suite(&plain, None).unwrap();
    assert_eq!(p.runs.len(), 12 + 3 + 36 + 5);
    assert_eq!(harness::paper::table2_csv(&p), harness::paper::table2_csv(&a));
    // Without the tuned runs only the Table 1 figures are written (no empty tuned ones).
    let figs = tempfile::tempdir().unwrap();
    let written = harness::paper::plot::write_figures(&p, figs.path(), None).unwrap();
    let mut names: Vec<String> =
        written.iter().map(|f| f.file_name().unwrap().to_string_lossy().into_owned()).collect();
    names.sort();
    assert_eq!(
        names,
        [
            "fig10_rms_max.svg",
            "fig11_triangle.svg",
            "fig12_loads.svg",
            "fig13_disturbance.svg",
            "fig7_sine_1hz.svg",
            "fig8_sine_50hz.svg",
            "fig9_sine_100hz.svg"
        ]
    );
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
    for needle in ["## Table 2", "## Chattering", "## Payloads", "What matches"] {
        assert!(report.contains(needle), "report.md lacks {needle}");
    }
    // The report prints this run's results (not only the paper's constants): every Table 2 row and
    // every improvement of FOSMC over PID and SMC, from the suite's own metrics.
    use harness::paper::report::improvement;
    let rms = |c, f| b.find(Group::Table2, c, Some(f), 0.0).unwrap().summary().metrics;
    for c in CONTROLLERS {
        for f in FREQUENCIES {
            let m = rms(c, f);
            let row = format!("| {c} | {f} | {:.4} |", m.rms_um);
            assert!(report.contains(&row), "report.md lacks this run's Table 2 row {row}");
        }
    }
    for f in FREQUENCIES {
        let (p, sm, fo) = (rms("PID", f).rms_um, rms("SMC", f).rms_um, rms("FOSMC", f).rms_um);
        let row = format!("| {f} | {:.2} % | {:.2} % |", improvement(p, fo), improvement(sm, fo));
        assert!(report.contains(&row), "report.md lacks this run's improvements {row}");
    }

    // results.md (docs/results.md's source) is the report's body, without the header and the list
    // of figures, then the run's timings.
    let page = std::fs::read_to_string(out.join("results.md")).unwrap();
    let body = &report[report.find("\n## ").unwrap() + 1..];
    let figures = body.find("## Figures\n").unwrap();
    let after = figures + body[figures..].find("\n## ").unwrap() + 1;
    let want = format!("{}{}", &body[..figures], &body[after..]);
    let timings = page.find(harness::paper::report::TIMINGS_HEADING).unwrap();
    assert_eq!(&page[page.find("\n## ").unwrap() + 1..timings], want);
    assert!(page[timings..].contains(&format!("{} runs in", b.runs.len())), "{}", &page[timings..]);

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

#[test]
fn a_daq_plant_runs_what_a_daq_can_and_names_what_it_skips() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("paper");
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_harness"))
        .args(["paper", "--quick", "--plant", "emulated", "--fmu-dir"])
        .arg(fmu_dir())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&r.stdout), String::from_utf8_lossy(&r.stderr));
    assert!(r.status.success(), "exit {:?}\n{stdout}\n{stderr}", r.status);
    // Table 2 and the triangle with both gain sets ran on the emulated DAQ.
    let (_, rows) = csv(&std::fs::read_to_string(out.join("table2.csv")).unwrap());
    assert_eq!(rows.len(), 12);
    let (_, rows) = csv(&std::fs::read_to_string(out.join("table2_tuned.csv")).unwrap());
    assert_eq!(rows.len(), 12);
    let (_, rows) = csv(&std::fs::read_to_string(out.join("triangle_tuned.csv")).unwrap());
    assert_eq!(rows.len(), 3);
    // What needs plant parameters or inputs is skipped, by name and why, on the terminal and in the report.
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for (what, why) in [
        ("load (table1 gains)", "m_load"),
        ("heldout (tuned gains)", "noise seed"),
        ("test set (both gain sets)", "test stages"),
        ("stability margins", "a1 and a2"),
        ("phistep (table1 gains)", "[plant.inputs]"),
    ] {
        assert!(stdout.contains(&format!("skipped {what}: ")) && stdout.contains(why), "{what}: {stdout}");
        assert!(report.contains(&format!("- {what}: ")), "{what} in report.md");
    }
    let (_, rows) = csv(&std::fs::read_to_string(out.join("loads.csv")).unwrap());
    assert!(rows.is_empty(), "no payload rows on a DAQ");
    // The figures of what ran are written; those of skipped runs are neither written nor listed.
    assert!(out.join("fig7_sine_1hz_tuned.svg").is_file());
    for f in ["fig12_loads_both", "fig14_test_cdf", "fig15_margins"] {
        assert!(!out.join(format!("{f}.svg")).exists(), "{f}.svg on a DAQ");
        assert!(!report.contains(&format!("`{f}.svg`")), "report.md lists {f}.svg on a DAQ");
    }
}

/// --bench names a file that is not a bench's output: the run does not start, nothing is written.
#[test]
fn a_bad_bench_file_stops_the_paper_before_it_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bench.json");
    std::fs::write(&bad, "{\"steps\": 3}").unwrap();
    for (file, says) in [(tmp.path().join("missing.json"), "reading the bench file"), (bad, "no `ratio` figure")] {
        let out = tmp.path().join("paper");
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_harness"))
            .args(["paper", "--quick", "--bench"])
            .arg(&file)
            .arg("--docs")
            .arg(tmp.path().join("results.md"))
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(says), "{err}");
        assert!(!out.exists() && !tmp.path().join("results.md").exists());
    }
}
