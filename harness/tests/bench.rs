//! `harness bench`: the loop through the core and the FMUs and the direct loop compute the same
//! closed loop (bit for bit), recording does not change it, and the JSON report has the
//! documented keys. No assertion on timing.
mod paper_support;

use harness::bench::{bench_with, direct_loop, fmu_loop};
use harness::experiment::LoadedFmus;
use paper_support::fmu_dir;

#[test]
fn fmu_and_direct_loops_agree_bit_for_bit_and_recording_changes_nothing() {
    let d = fmu_dir();
    let f = LoadedFmus::load(&d.join("PiezoStage.fmu"), &d.join("StageController.fmu")).unwrap();
    let (_, xf) = fmu_loop(&f.plant, &f.controller, 3000, 1e-4, None).unwrap();
    let (_, xd) = direct_loop(3000, 1e-4).unwrap();
    assert_eq!(xf.to_bits(), xd.to_bits(), "{xf} vs {xd}");
    // 0.3 s into the 1 Hz sine from 0: the stage has moved and tracks (18 - 18 cos(0.6 pi) = 23.6 µm).
    assert!((xf - 23.56).abs() < 0.5, "{xf}");
    // The recording variant streams every row (t_0 .. t_3000) and computes the same run.
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("t.csv");
    let (_, xr) = fmu_loop(&f.plant, &f.controller, 3000, 1e-4, Some(&csv)).unwrap();
    assert_eq!(xr.to_bits(), xf.to_bits());
    let rec = harness::record::Recording::read_csv(&csv).unwrap();
    assert_eq!(rec.len(), 3001);
    let names: Vec<&str> = rec.columns().iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["x_ref", "x_meas", "u", "e", "sigma"]);
    assert_eq!(rec.column("x_meas").unwrap()[3000].to_bits(), xf.to_bits());
}

#[test]
fn the_floor_loop_computes_the_same_closed_loop() {
    // The floor is the same six FMI calls per step without the core: the same numbers, bit for bit,
    // or its time would not be the floor of the same work.
    let d = fmu_dir();
    let f = LoadedFmus::load(&d.join("PiezoStage.fmu"), &d.join("StageController.fmu")).unwrap();
    let (_, xl) = harness::bench::floor_loop(&f.plant, &f.controller, 3000, 1e-4).unwrap();
    let (_, xd) = direct_loop(3000, 1e-4).unwrap();
    assert_eq!(xl.to_bits(), xd.to_bits(), "{xl} vs {xd}");
}

#[test]
fn json_report_has_the_documented_keys() {
    // The isolated loop's FMU hosts are the harness binary (this test binary cannot serve them).
    let r = bench_with(fmu_dir(), 2000, 1, false, 21, env!("CARGO_BIN_EXE_harness").into()).unwrap();
    let v = serde_json::to_value(&r).unwrap();
    for k in [
        "fmu_steps_per_s",
        "direct_steps_per_s",
        "ratio",
        "floor_steps_per_s",
        "floor_ratio",
        "core_over_floor",
        "record_steps_per_s",
        "record_overhead",
        "record_whole_run_overhead",
        "record_writer_rows_per_s",
        "isolated_steps_per_s",
        "isolated_ratio",
        "tune_evals_per_s",
        "tune_speedup",
        "robust_tune_evals_per_s",
        "robust_tune_runs_per_eval",
        "robust_tune_s",
    ] {
        let x = v[k].as_f64().unwrap_or_else(|| panic!("{k} missing: {v}"));
        assert!(x.is_finite() && x > 0.0, "{k}: {v}");
    }
    assert!(r.same_result);
    assert_eq!(v["robust_tune_budget"], 21);
    // The rate is the evaluations over the wall time: the start and two generations of 10.
    let evals = r.robust_tune_evals_per_s * r.robust_tune_s;
    assert!((evals - 21.0).abs() < 1e-6, "{evals}");
}
