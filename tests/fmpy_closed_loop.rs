//! The closed loop StageController -> PiezoStage in a short fmpy master (tests/python/closed_loop.py:
//! two fmpy.fmi2.FMU2Slave, controller then plant each step, h = 1e-4 s), tracking the paper's
//! x_ref = 18 sin(2 pi f t - pi/2) + 18 um at 1, 50 and 100 Hz with each algorithm. Metrics over
//! t in [1/f, 1/f + W) (the first period dropped; W = 1 s at 1 Hz, 5 and 10 periods at 50 and 100 Hz).
//!
//! The RMS bounds are derived from the loop, not fitted to a run. On the ideal plant (the nominal stage,
//! every option off, the controller's model = the plant's, so h_hat = h) with u held over each sample,
//! x_{k+1} = x_k + gamma Ts (a0 x_k + a1 u_k + a2 h_k), gamma = (1 - e^(a0 Ts)) / (-a0 Ts) = 0.906
//! (docs/design.md, "Zero-order hold"): the plant realises only gamma of the rate the controller commands, so a rate
//! deficit (1 - gamma) dx_d remains for the feedback to absorb.
//! - PID (per-sample form): quasi-static, the integrator must add du = Ts dx_d / G per sample, G the
//!   slope of the static map (a1 + a2 dh/du)/|a0|, so |e| = Ts |dx_d| / (ki G) <= Ts max|dx_d| / (ki G_lo),
//!   G_lo the least slope on the 0-9 V major loop (dh/du < 0 right after each turning point: 2.45 um/V).
//!   RMS <= MAX. Valid while f is far below the loop's bandwidth: asserted at 1 Hz only.
//! - SMC (sigma = e + lambda int e): each sample moves sigma by at most
//!   (1 + lambda Ts) Ts [gamma a1 eta + (1 - gamma)(|dx_d| + lambda |e|)], so once sigma has crossed zero
//!   it chatters within |sigma| <= B, B = (1+lambda Ts) Ts [gamma a1 eta + (1-gamma) max|dx_d|] /
//!   (1 - (1+lambda Ts) Ts (1-gamma) lambda) (0.163 um at 1 Hz), and e = sigma (1 - z^-1)/(1 - z^-1 + lambda Ts)
//!   has |E| <= |Sigma| at every frequency: RMS e <= RMS sigma <= B. A per-sample argument: any f.
//! - FOSMC (fractional-PI surface): sigma' = (1 - gamma)(dx_d + lambda D^r e) - gamma u2(sigma), so
//!   sigma settles where the reaching law absorbs the deficit; counting only the k2 term (k1's term has
//!   sigma's sign and only helps; lambda D^r e adds about 1 % to the deficit at 1 Hz),
//!   |sigma| <= s* = ((1-gamma)/gamma max|dx_d| / k2)^(1/eps2)
//!   (0.027 um at 1 Hz, beyond delta2 so the power branch of Fal applies), and e = sigma / (1 + lambda D^(r-1))
//!   with Re(lambda (jw)^(r-1)) > 0 gives |E| <= |Sigma|: RMS e <= s*. Any f.
//!
//! The controller engineer measured (ideal plant) PID 0.0017, SMC 0.072, FOSMC 0.0031 um at 1 Hz.
mod common;

use common::{num, run_python, short};
use piezo_models::control::{Algorithm, Controller, ControllerConfig, ControllerInputs};
use piezo_models::duhem::{hysteresis_jump, DuhemParams};
use piezo_models::metrics::metrics;
use piezo_models::plant::{Plant, PlantConfig};
use serde_json::Value;
use std::f64::consts::PI;
use std::sync::OnceLock;

const TS: f64 = 1e-4;
const FREQS: [f64; 3] = [1.0, 50.0, 100.0];
const ALGS: [&str; 3] = ["PID", "SMC", "FOSMC"];

fn loops() -> &'static Value {
    static V: OnceLock<Value> = OnceLock::new();
    V.get_or_init(|| run_python("closed_loop.py", &["--freq", "1", "50", "100", "--json", "--series"]))
}

fn find(alg: &str, f: f64) -> &'static Value {
    let runs = loops()["runs"].as_array().expect("runs");
    runs.iter()
        .find(|r| r["algorithm"] == alg && r["freq_hz"].as_f64() == Some(f))
        .unwrap_or_else(|| panic!("closed_loop.py gave no run for {alg} at {f} Hz"))
}

fn p(who: &str, name: &str) -> f64 {
    num(loops(), &["params", who, name])
}

/// The ZOH rate ratio gamma = (1 - e^(a0 Ts)) / (-a0 Ts).
fn gamma() -> f64 {
    let a0 = p("plant", "a0");
    -(a0 * TS).exp_m1() / (-a0 * TS)
}

fn dxd_max(f: f64) -> f64 {
    18.0 * 2.0 * PI * f
}

/// Least slope dx/du = (a1 + a2 dh/du)/|a0| of the static map along the 0-9 V major loop (three cycles,
/// 10 mV steps, dh/du = s alpha (f(u) - h) + g(u) at each point of the walk).
fn static_slope_min() -> f64 {
    let pl = PlantConfig::default().duhem;
    let (mut u, mut h, mut lo) = (0.0f64, 0.0f64, f64::INFINITY);
    for _ in 0..3 {
        for dir in [1.0, -1.0] {
            for _ in 0..900 {
                let u1 = u + dir * 0.01;
                let dhdu = dir * pl.alpha * (pl.f(u) - h) + pl.g(u);
                lo = lo.min((pl.a1 + pl.a2 * dhdu) / -pl.a0);
                h = hysteresis_jump(&pl, u, u1, h);
                u = u1;
            }
        }
    }
    lo
}

fn bound(alg: &str, f: f64) -> f64 {
    let g = gamma();
    match alg {
        "PID" => dxd_max(f) * TS / (p("controller", "ki") * static_slope_min()),
        "SMC" => {
            let (l, eta, a1) = (p("controller", "smc_lambda"), p("controller", "smc_eta"), p("controller", "a1"));
            let c = (1.0 + l * TS) * TS;
            c * (g * a1 * eta + (1.0 - g) * dxd_max(f)) / (1.0 - c * (1.0 - g) * l)
        }
        "FOSMC" => {
            let s = ((1.0 - g) / g * dxd_max(f) / p("controller", "k2")).powf(1.0 / p("controller", "eps2"));
            assert!(s > p("controller", "delta2"), "FOSMC bound {s} lies inside Fal's boundary layer: re-derive");
            s
        }
        _ => unreachable!(),
    }
}

fn check_run(r: &Value, alg: &str, f: f64) {
    assert_eq!(r["finite"], true, "{alg} {f} Hz: non-finite u, x or h_hat: {}", short(r));
    let (lo, hi) = (num(r, &["u_range_v", "0"]), num(r, &["u_range_v", "1"]));
    assert!(lo >= 0.0 && hi <= 10.0, "{alg} {f} Hz: u left the default 0-10 V: {lo}..{hi}");
    let w = (num(r, &["window_s", "0"]), num(r, &["window_s", "1"]));
    assert!((w.0 - 1.0 / f).abs() < 1e-12, "{alg} {f} Hz: window starts at {} s, not after one period", w.0);
    assert!(num(r, &["window_samples"]) >= 999.0, "{alg} {f} Hz: window {w:?} too short");
    // The controller's observer runs the plant's own model on the same u: h_hat = h every step.
    let dh = num(r, &["max_h_hat_minus_h"]);
    assert!(dh < 1e-12, "{alg} {f} Hz: observer h_hat differs from the plant's h by {dh} V");
}

#[test]
fn rms_at_1_hz_within_the_zoh_bounds() {
    assert!((gamma() - 0.906).abs() < 1e-3, "gamma = {} for the nominal a0", gamma());
    let mut table = String::new();
    for alg in ALGS {
        let r = find(alg, 1.0);
        check_run(r, alg, 1.0);
        let (rms, b) = (num(r, &["rms_um"]), bound(alg, 1.0));
        table += &format!("{alg:>6} 1 Hz: RMS {rms:.4} um, bound {b:.4} um\n");
        assert!(rms > 0.0 && rms <= b, "{alg} at 1 Hz: RMS {rms} um exceeds the derived bound {b} um: {}", short(r));
        if alg == "FOSMC" {
            // The strict bound above ignores the surface's gain; the one derivation with it
            // (piezo_models::control::fosmc_zoh_tracking, within 10 % of the runs), with the
            // FMU's parameters: 1.5 times it covers the harmonics it leaves out, so twice the
            // error fails.
            let c = ControllerConfig {
                fosmc_lambda: p("controller", "lambda"),
                r: p("controller", "r"),
                k2: p("controller", "k2"),
                eps2: p("controller", "eps2"),
                ..ControllerConfig::default()
            };
            let (_, predicted) = piezo_models::control::fosmc_zoh_tracking(&c, p("plant", "a0"), TS, 1.0);
            table += &format!("        predicted {predicted:.4} um\n");
            assert!(
                rms < 1.5 * predicted && rms > 0.25 * predicted,
                "FOSMC at 1 Hz: RMS {rms} um, predicted {predicted}"
            );
        }
    }
    println!("{table}");
}

/// At 50 and 100 Hz: finite, within the limits, SMC and FOSMC within their bounds (derived per sample,
/// valid at any f), and every run below a loose 3 % of the range RMS (1.08 um; the worst, FOSMC at
/// 100 Hz, measures 0.51 um).
#[test]
fn runs_at_50_and_100_hz_are_sane_and_the_smc_bounds_hold() {
    for f in [50.0, 100.0] {
        for alg in ALGS {
            let r = find(alg, f);
            check_run(r, alg, f);
            let rms = num(r, &["rms_um"]);
            assert!(rms < 0.03 * 36.0, "{alg} at {f} Hz: RMS {rms} um, more than 3 % of the range");
            if alg != "PID" {
                let b = bound(alg, f);
                assert!(rms <= b, "{alg} at {f} Hz: RMS {rms} um exceeds the derived bound {b} um");
            }
        }
    }
}

/// The fmpy loop equals the same loop written in Rust on piezo-models (the code the FMUs wrap): every
/// e_k and u_k bit for bit, and the metrics.
#[test]
fn fmpy_loop_equals_the_rust_loop() {
    assert_eq!(p("plant", "a1"), DuhemParams::nominal().a1, "FMU defaults are not the nominal stage");
    for f in FREQS {
        for alg in ALGS {
            let r = find(alg, f);
            let e_py: Vec<f64> = r["e"].as_array().expect("e series").iter().map(|v| v.as_f64().unwrap()).collect();
            let u_py: Vec<f64> = r["u"].as_array().expect("u series").iter().map(|v| v.as_f64().unwrap()).collect();
            let n = num(r, &["steps"]) as usize;
            assert_eq!((e_py.len(), u_py.len()), (n, n), "{alg} {f} Hz: series length");
            let algorithm = match alg {
                "PID" => Algorithm::Pid,
                "SMC" => Algorithm::Smc,
                _ => Algorithm::Fosmc,
            };
            let mut ctl = Controller::new(ControllerConfig { algorithm, ..Default::default() }, TS).unwrap();
            let mut plant = Plant::new(PlantConfig::default()).unwrap();
            let mut x = plant.outputs().x;
            let w = 2.0 * PI * f;
            for k in 0..n {
                let t = k as f64 * TS;
                let inp = ControllerInputs {
                    x_ref: 18.0 * (w * t - PI / 2.0).sin() + 18.0,
                    dx_ref: 18.0 * w * (w * t - PI / 2.0).cos(),
                    x_meas: x,
                };
                let u = ctl.step(&inp).u;
                let e = inp.x_ref - x;
                assert_eq!(
                    (e.to_bits(), u.to_bits()),
                    (e_py[k].to_bits(), u_py[k].to_bits()),
                    "{alg} {f} Hz, step {k}: Rust (e, u) = ({e}, {u}), fmpy ({}, {})",
                    e_py[k],
                    u_py[k]
                );
                x = plant.step(u, 0.0, TS).x;
            }
            let k0 = (num(r, &["window_s", "0"]) / TS).round() as usize;
            let m = metrics(&e_py[k0..], 36.0);
            for (name, rust) in [("rms_um", m.rms_um), ("max_um", m.max_um), ("max_pct", m.max_pct), ("ma_um", m.ma_um)]
            {
                let py = num(r, &[name]);
                assert!((py - rust).abs() <= 1e-12 * rust.abs(), "{alg} {f} Hz: {name} fmpy {py}, Rust {rust}");
            }
        }
    }
}
