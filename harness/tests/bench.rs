//! `harness bench`: the FMU loop and the direct loop compute the same closed loop (bit for bit),
//! and the JSON report has the documented keys. No assertion on timing.
mod paper_support;

use harness::bench::{bench, direct_loop, fmu_loop};
use harness::scenario::LoadedFmus;
use paper_support::fmu_dir;

#[test]
fn fmu_and_direct_loops_agree_bit_for_bit() {
    let d = fmu_dir();
    let f = LoadedFmus::load(&d.join("PiezoStage.fmu"), &d.join("StageController.fmu")).unwrap();
    let (_, xf) = fmu_loop(&f.plant, &f.controller, 3000, 1e-4).unwrap();
    let (_, xd) = direct_loop(3000, 1e-4).unwrap();
    assert_eq!(xf.to_bits(), xd.to_bits(), "{xf} vs {xd}");
    // 0.3 s into the 1 Hz sine from 0: the stage has moved and tracks (18 - 18 cos(0.6 pi) = 23.6 µm).
    assert!((xf - 23.56).abs() < 0.5, "{xf}");
}

#[test]
fn json_report_has_the_documented_keys() {
    let r = bench(fmu_dir(), 2000, 1, false).unwrap();
    let v = serde_json::to_value(&r).unwrap();
    for k in ["fmu_steps_per_s", "direct_steps_per_s", "ratio"] {
        assert!(v[k].as_f64().unwrap() > 0.0, "{k}: {v}");
    }
    assert!((r.ratio - r.direct_steps_per_s / r.fmu_steps_per_s).abs() < 1e-12);
    assert!(r.same_result);
}
