//! fmpy (the reference importer, in .venv) against the packaged FMUs: `fmpy validate`, and each FMU
//! alone in fmpy's co-simulation master, PiezoStage against the exact zero-order-hold solution of eq. 7
//! computed independently in Python (tests/python/simulate_alone.py, fmutest.Duhem).
mod common;

use common::{fmu, num, run_python, short, venv_bin, FMUS};
use std::process::Command;
use std::sync::OnceLock;

/// `fmpy validate X.fmu` prints exactly "No problems found." and exits 0 for each FMU.
#[test]
fn fmpy_validate_reports_no_problem() {
    let fmpy = venv_bin("fmpy");
    for name in FMUS {
        let path = fmu(name);
        let out = Command::new(&fmpy).arg("validate").arg(&path).output().expect("run fmpy validate");
        let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        assert!(out.status.success(), "fmpy validate {name}.fmu failed ({}):\n{text}", out.status);
        assert_eq!(text.trim(), "No problems found.", "fmpy validate {name}.fmu:\n{text}");
    }
}

fn alone() -> &'static serde_json::Value {
    static V: OnceLock<serde_json::Value> = OnceLock::new();
    V.get_or_init(|| run_python("simulate_alone.py", &[]))
}

/// The standard says importers do not warn for these FMUs: fmpy printed nothing while simulating.
#[test]
fn fmpy_simulate_prints_no_warning() {
    let msgs = alone()["fmpy_messages"].as_str().expect("fmpy_messages");
    assert!(msgs.is_empty(), "fmpy printed while simulating:\n{msgs}");
}

/// PiezoStage under fmpy.simulate_fmu at h = 1e-4 s, u given as an input signal, equals the exact ZOH
/// solution (u-domain RK4 jump of h, closed-form linear step) to better than 1e-6 um.
#[test]
fn piezo_stage_in_fmpy_matches_the_exact_zoh_solution() {
    let v = alone();
    for case in ["staircase", "sine"] {
        let c = &v["PiezoStage"][case];
        let steps = num(c, &["steps"]);
        assert!(steps >= 1000.0, "{case}: only {steps} steps: {}", short(c));
        assert_eq!(num(c, &["grid_max_dev_s"]), 0.0, "{case}: fmpy's time grid left k*h: {}", short(c));
        assert_eq!(c["finite"], true, "{case}: non-finite output: {}", short(c));
        // The u the plant held over each step (v_amp / amp_gain) is the intended staircase/sample: fmpy's
        // input interpolation did not blend neighbouring values.
        let du = num(c, &["max_du_applied"]);
        assert!(du < 1e-12, "{case}: the FMU held a u differing from the intended ZOH input by {du} V");
        let dx = num(c, &["max_dx_um"]);
        assert!(dx < 1e-6, "{case}: x differs from the exact ZOH solution by {dx} um (limit 1e-6 um): {}", short(c));
        let dh = num(c, &["max_dh"]);
        assert!(dh < 1e-7, "{case}: h differs from the u-domain RK4 jump by {dh} V: {}", short(c));
        assert_eq!(c["x_true_equals_x"], true, "{case}: x != x_true with every sensor option off");
        // The case really exercised the stroke (not a trivial zero run).
        let hi = num(&c["x_range_um"], &["1"]);
        assert!(hi > 30.0, "{case}: x only reached {hi} um");
    }
}

/// StageController alone, each algorithm, fed a sinusoidal reference and a measurement 5 % short:
/// finite outputs, u within its default 0-10 V, e = x_ref - x_meas of the inputs set at the step's start.
#[test]
fn stage_controller_alone_in_fmpy() {
    let v = alone();
    for alg in ["PID", "SMC", "FOSMC"] {
        let c = &v["StageController"][alg];
        assert!(num(c, &["steps"]) >= 500.0, "{alg}: {}", short(c));
        assert_eq!(c["finite"], true, "{alg}: non-finite output: {}", short(c));
        let (lo, hi) = (num(&c["u_range"], &["0"]), num(&c["u_range"], &["1"]));
        assert!((0.0..=10.0).contains(&lo) && (0.0..=10.0).contains(&hi) && hi > lo, "{alg}: u range {lo}..{hi}");
        assert_eq!(num(c, &["max_de_um"]), 0.0, "{alg}: e is not x_ref - x_meas at the step's start");
    }
}

/// TrajectoryGenerator alone: its default output is the paper's 18 sin(2 pi t - pi/2) + 18 um at the
/// communication point (not one step ahead).
#[test]
fn trajectory_generator_alone_in_fmpy() {
    let c = &alone()["TrajectoryGenerator"];
    assert_eq!(c["finite"], true, "{}", short(c));
    assert!(num(c, &["steps"]) >= 500.0);
    let d = num(c, &["max_dev_at_t_um"]);
    assert!(d < 1e-9, "x_ref deviates from 18 sin(2 pi t - pi/2) + 18 by {d} um: {}", short(c));
    let dd = num(c, &["max_dev_dx_at_t"]);
    assert!(dd < 1e-7, "dx_ref deviates from its closed form by {dd} um/s");
}
