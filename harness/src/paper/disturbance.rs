//! What the adaptive FOSMC is for: a lumped-disturbance step, a payload step and a long
//! run with sensor noise only, FOSMC against AFOSMC with the same base gains. `disturbance.csv`, a
//! section of report.md and `fig13_disturbance.svg`.
//!
//! The stage is the suite's (flexure, noise, converters, delay) **without** its parameter mismatch:
//! a 10 % error of a1 at mid-stroke is itself a lumped disturbance of about 0.1 a1 u = 2500 µm/s
//! that moves with the sine, so on the mismatched stage phi_hat estimates that (and a step of phi
//! can even lower it, when the step cancels part of the mismatch). Without the mismatch the step is
//! the disturbance, and what phi_hat settles at can be read against the law
//! (`models::adaptive` item 4: phi_hat* = |phi| - u2(sigma*), 343 µm/s for 500 µm/s).
//!
//! - **phi step**: the plant's `phi` input (eq. 7, µm/s) steps from 0 to [`PHI_STEP_UM_S`] at
//!   [`STEP_AT_S`] during the paper's 1 Hz sine: an open-loop offset of phi/|a0| = 0.25 µm that the
//!   fixed two-power law holds only at u2(sigma) = phi, |sigma| = 0.80 µm (eq. 36).
//! - **payload step**: [`PAYLOAD_STEP_KG`] put on the stage at [`STEP_AT_S`] (the plant FMU's tunable
//!   `m_load`): the flexure mode falls from 1.5 kHz to 1.06 kHz mid-run. That is all a payload does
//!   in this model (docs/design.md, "The nominal stage"); the paper's Fig. 12 shows little effect either.
//! - **noise only**: 60 s holding 18 µm (reached by a 1 s ramp) with the suite's 4 nm RMS sensor
//!   noise and no disturbance: phi_hat must not drift up (the dead zone delta_a, models::adaptive
//!   item 6).
//!
//! Windows: the first period (1 s) is the start-up transient; "before" is [1 s, step), "after" is
//! [step, end]. phi_hat's final value is its mean over the last period ([`FINAL_S`]; it ripples
//! with the sine); its rise time is from the step until it first covers [`RISE`] of the way from its
//! mean before the step to that final value.
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Result;
use plotters::prelude::*;

use super::{Group, SuiteResults, SuiteRun};
use crate::experiment::{ReferenceSpec, Scenario};

pub const CONTROLLERS: [&str; 2] = ["FOSMC", "AFOSMC"];
pub const PHI_STEP_UM_S: f64 = 500.0;
pub const PAYLOAD_STEP_KG: f64 = 0.5;
pub const STEP_AT_S: f64 = 2.0;
pub const RUN_S: f64 = 6.0;
pub const NOISE_RUN_S: f64 = 60.0;
/// The share of its change that phi_hat's rise time measures.
pub const RISE: f64 = 0.9;
/// The final value of phi_hat is its mean over the last FINAL_S of the run (one period of the sine).
pub const FINAL_S: f64 = 1.0;

/// The disturbance experiments' groups, in report order.
pub const GROUPS: [Group; 3] = [Group::PhiStep, Group::PayloadStep, Group::Noise];

/// Turn a suite scenario (1 Hz sine, stage options) into one of the disturbance experiments.
pub fn configure(s: &mut Scenario, group: Group) {
    let mut inputs = toml::Table::new();
    let steps = |v: f64| {
        let mut t = toml::Table::new();
        t.insert("steps".into(), toml::Value::try_from(vec![[0.0, 0.0], [STEP_AT_S, v]]).expect("numbers"));
        toml::Value::Table(t)
    };
    let mut record: Vec<String> = s.record.clone().unwrap_or_default();
    record.push("phi_hat".into());
    match group {
        Group::PhiStep => {
            inputs.insert("phi".into(), steps(PHI_STEP_UM_S));
            record.push("plant.phi".into());
            s.metrics.start = Some(STEP_AT_S);
        }
        Group::PayloadStep => {
            inputs.insert("m_load".into(), steps(PAYLOAD_STEP_KG));
            record.push("plant.m_load".into());
            s.metrics.start = Some(STEP_AT_S);
        }
        Group::Noise => {
            s.reference = Some(ReferenceSpec::Table { file: None, points: Some(vec![[0.0, 0.0], [1.0, 18.0]]) });
            s.metrics.start = Some(1.0);
            // phi_hat moves slowly: every 10th row (1 ms) draws it, and keeps 60 s of trace small.
            s.record_every = Some(10);
        }
        _ => unreachable!("not a disturbance group"),
    }
    if !inputs.is_empty() {
        s.plant.insert(crate::experiment::scenario::INPUTS_KEY.into(), toml::Value::Table(inputs));
    }
    s.record = Some(record);
}

pub fn duration(group: Group) -> f64 {
    if group == Group::Noise {
        NOISE_RUN_S
    } else {
        RUN_S
    }
}

pub fn id(group: Group, controller: &str) -> String {
    match group {
        Group::PhiStep => format!("phi_step_{controller}"),
        Group::PayloadStep => format!("payload_step_{controller}"),
        _ => format!("noise_{controller}"),
    }
}

/// The controllers each experiment runs (the noise run is about AFOSMC's estimate only).
pub fn controllers(group: Group) -> &'static [&'static str] {
    if group == Group::Noise {
        &CONTROLLERS[1..]
    } else {
        &CONTROLLERS
    }
}

/// The figures of one disturbance run, from its trace.
#[derive(Debug, Clone, PartialEq)]
pub struct Figures {
    /// RMS error over [1 s, step) (NaN for the noise run).
    pub rms_before_um: f64,
    /// RMS and max |e| over [step, end] (for the noise run: [1 s, end]).
    pub rms_after_um: f64,
    pub max_after_um: f64,
    /// Mean over [1 s, step) (NaN for the noise run), over the last period, and the maximum after
    /// the step (µm/s).
    pub phi_hat_before: f64,
    pub phi_hat_final: f64,
    pub phi_hat_max: f64,
    /// Seconds from the step until phi_hat first covers RISE of its change (NaN: it did not move by
    /// more than 10 % of its final value).
    pub phi_hat_rise_s: f64,
}

fn col(r: &SuiteRun, name: &str) -> Vec<f64> {
    r.output.recording().and_then(|rec| rec.column(name)).unwrap_or_default()
}

/// [`Figures`] of a run (its trace is kept in memory).
pub fn figures(r: &SuiteRun) -> Figures {
    let (t, xr, xm, ph) = (col(r, "time"), col(r, "x_ref"), col(r, "x_meas"), col(r, "phi_hat"));
    let range = r.spec.scenario.metrics.range_um;
    let step = if r.spec.group == Group::Noise { 1.0 } else { STEP_AT_S };
    let e = |a: f64, b: f64| -> Vec<f64> {
        (0..t.len().min(xr.len()).min(xm.len())).filter(|&i| t[i] >= a && t[i] < b).map(|i| xr[i] - xm[i]).collect()
    };
    let t_end = t.last().copied().unwrap_or(f64::NAN);
    let before = if r.spec.group == Group::Noise { Vec::new() } else { e(1.0, step) };
    let after = piezo_models::metrics::metrics(&e(step, f64::INFINITY), range);
    let mean = |a: f64, b: f64| {
        let v: Vec<f64> = t.iter().zip(&ph).filter(|(ti, _)| **ti >= a && **ti < b).map(|(_, p)| *p).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let phi_hat_before = if r.spec.group == Group::Noise { f64::NAN } else { mean(1.0, step) };
    let phi_hat_final = mean(t_end - FINAL_S, f64::INFINITY);
    let phi_hat_max =
        t.iter().zip(&ph).filter(|(ti, _)| **ti >= step).map(|(_, p)| *p).fold(f64::NEG_INFINITY, f64::max);
    let change = phi_hat_final - phi_hat_before;
    let phi_hat_rise_s = if change.abs() > 0.1 * phi_hat_final.abs() {
        let target = phi_hat_before + RISE * change;
        t.iter()
            .zip(&ph)
            .find(|(ti, p)| **ti >= step && (**p - target) * change.signum() >= 0.0)
            .map_or(f64::NAN, |(ti, _)| ti - step)
    } else {
        f64::NAN
    };
    Figures {
        rms_before_um: piezo_models::metrics::metrics(&before, range).rms_um,
        rms_after_um: after.rms_um,
        max_after_um: after.max_um,
        phi_hat_before,
        phi_hat_final,
        phi_hat_max,
        phi_hat_rise_s,
    }
}

fn experiment(g: Group) -> &'static str {
    match g {
        Group::PhiStep => "phi_step",
        Group::PayloadStep => "payload_step",
        _ => "noise",
    }
}

/// disturbance.csv: one row per run.
pub fn csv(r: &SuiteResults) -> String {
    let mut s = String::from(
        "experiment,controller,rms_before_um,rms_after_um,max_after_um,phi_hat_before_um_s,phi_hat_final_um_s,phi_hat_max_um_s,phi_hat_rise_s\n",
    );
    for g in GROUPS {
        for c in controllers(g) {
            if let Some(x) = r.find(g, c, Some(1.0), 0.0) {
                let f = figures(x);
                s += &format!(
                    "{},{c},{:?},{:?},{:?},{:?},{:?},{:?},{:?}\n",
                    experiment(g),
                    f.rms_before_um,
                    f.rms_after_um,
                    f.max_after_um,
                    f.phi_hat_before,
                    f.phi_hat_final,
                    f.phi_hat_max,
                    f.phi_hat_rise_s
                );
            }
        }
    }
    s
}

/// The report's section.
pub fn section(r: &SuiteResults) -> String {
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(w, "## Adaptive FOSMC under disturbances (`disturbance.csv`, Fig. 13)\n");
    let _ = writeln!(
        w,
        "AFOSMC is FOSMC with an online estimate phi_hat of the lumped-disturbance bound (docs/fmus.md, \"Adaptive FOSMC\"), at \
         the same base gains and FMU defaults. On the paper's 1 Hz sine and the stage above **without its parameter \
         mismatch** (which is itself a lumped disturbance of about 0.1 a1 u = 2500 µm/s moving with the sine, and would \
         be what phi_hat estimates): the plant's phi input steps to {PHI_STEP_UM_S} µm/s at {STEP_AT_S} s (an open-loop \
         offset of phi/|a0| = 0.25 µm); a {} g payload is put on at {STEP_AT_S} s; and {NOISE_RUN_S} s holding 18 µm \
         with sensor noise only. Before = [1 s, {STEP_AT_S} s), after = [{STEP_AT_S} s, end]. phi_hat final = its mean \
         over the last {FINAL_S} s (it ripples with the sine); rise = time from the step until it first covers {:.0} % of \
         its change. The law predicts phi_hat* = |phi| - u2(sigma*) = 343 µm/s for a 500 µm/s step (docs/fmus.md).\n",
        PAYLOAD_STEP_KG * 1e3,
        100.0 * RISE
    );
    let _ = writeln!(
        w,
        "| experiment | controller | RMS before (µm) | RMS after (µm) | MAX after (µm) | phi_hat before (µm/s) | phi_hat final (µm/s) | phi_hat max (µm/s) | rise (ms) |"
    );
    let _ = writeln!(w, "|---|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for g in GROUPS {
        for c in controllers(g) {
            if let Some(x) = r.find(g, c, Some(1.0), 0.0) {
                let f = figures(x);
                let adaptive = *c == "AFOSMC";
                let opt = |v: f64, p: usize| if adaptive && v.is_finite() { format!("{v:.p$}") } else { "-".into() };
                let _ = writeln!(
                    w,
                    "| {} | {c} | {} | {:.4} | {:.4} | {} | {} | {} | {} |",
                    experiment(g),
                    if f.rms_before_um.is_finite() { format!("{:.4}", f.rms_before_um) } else { "-".into() },
                    f.rms_after_um,
                    f.max_after_um,
                    opt(f.phi_hat_before, 1),
                    opt(f.phi_hat_final, 1),
                    opt(f.phi_hat_max, 1),
                    opt(f.phi_hat_rise_s * 1e3, 1),
                );
                rows.push((g, *c, f));
            }
        }
    }
    let get = |g: Group, c: &str| rows.iter().find(|(a, b, _)| *a == g && *b == c).map(|x| &x.2);
    if let (Some(f), Some(a)) = (get(Group::PhiStep, "FOSMC"), get(Group::PhiStep, "AFOSMC")) {
        let _ = writeln!(
            w,
            "\n- phi step: RMS after the step {:.4} µm (FOSMC) against {:.4} µm (AFOSMC), {:.1} % {}; phi_hat \
             went from {:.1} to {:.1} µm/s ({:.0} % of the step) in {:.1} ms.",
            f.rms_after_um,
            a.rms_after_um,
            super::report::improvement(f.rms_after_um, a.rms_after_um).abs(),
            if a.rms_after_um < f.rms_after_um {
                "lower with the adaptive term"
            } else {
                "higher with the adaptive term"
            },
            a.phi_hat_before,
            a.phi_hat_final,
            100.0 * (a.phi_hat_final - a.phi_hat_before) / PHI_STEP_UM_S,
            a.phi_hat_rise_s * 1e3
        );
    }
    if let (Some(f), Some(a)) = (get(Group::PayloadStep, "FOSMC"), get(Group::PayloadStep, "AFOSMC")) {
        let _ = writeln!(
            w,
            "- payload step: RMS after {:.4} µm (FOSMC) against {:.4} µm (AFOSMC); before {:.4} against {:.4} µm. The \
             payload only lowers the flexure mode here, which neither controller's model knows.",
            f.rms_after_um, a.rms_after_um, f.rms_before_um, a.rms_before_um
        );
    }
    if let Some(a) = get(Group::Noise, "AFOSMC") {
        let _ = writeln!(
            w,
            "- noise only: over {NOISE_RUN_S} s phi_hat reaches at most {:.2} µm/s (phi_min = 0 by default), RMS error {:.4} µm.",
            a.phi_hat_max, a.rms_after_um
        );
    }
    let _ = writeln!(w);
    s
}

/// Fig. 13: error and phi_hat over time for the phi and payload steps; phi_hat over the noise run.
pub fn figure(r: &SuiteResults, path: &Path) -> Result<Option<PathBuf>> {
    if !GROUPS.iter().any(|g| r.runs.iter().any(|x| x.spec.group == *g)) {
        return Ok(None);
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 1200)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((5, 1));
        let mut k = 0;
        for g in [Group::PhiStep, Group::PayloadStep] {
            let mut errs = Vec::new();
            let mut phis = Vec::new();
            for c in controllers(g) {
                let Some(x) = r.find(g, c, Some(1.0), 0.0) else { continue };
                let (t, xr, xm, ph) = (col(x, "time"), col(x, "x_ref"), col(x, "x_meas"), col(x, "phi_hat"));
                let pts = |v: Vec<f64>| t.iter().copied().zip(v).filter(|p| p.0 >= 1.0).collect::<Vec<_>>();
                let e: Vec<f64> = xr.iter().zip(&xm).map(|(a, b)| a - b).collect();
                errs.push(super::plot::Series { label: c.to_string(), color: super::plot::color(c), points: pts(e) });
                if *c == "AFOSMC" {
                    phis.push(super::plot::Series {
                        label: "phi_hat".into(),
                        color: super::plot::color(c),
                        points: pts(ph),
                    });
                }
            }
            let what = experiment(g).replace('_', " ");
            super::plot::lines(&panels[k], &format!("Fig. 13 {what}: error e = x_d - x"), "time (s)", "e (µm)", &errs)?;
            super::plot::lines(
                &panels[k + 1],
                &format!("Fig. 13 {what}: AFOSMC's phi_hat"),
                "time (s)",
                "phi_hat (µm/s)",
                &phis,
            )?;
            k += 2;
        }
        if let Some(x) = r.find(Group::Noise, "AFOSMC", Some(1.0), 0.0) {
            let (t, ph) = (col(x, "time"), col(x, "phi_hat"));
            let s = super::plot::Series {
                label: "phi_hat".into(),
                color: super::plot::color("AFOSMC"),
                points: t.into_iter().zip(ph).collect(),
            };
            super::plot::lines(&panels[4], "Fig. 13 noise only: AFOSMC's phi_hat", "time (s)", "phi_hat (µm/s)", &[s])?;
        }
        root.present()?;
    }
    super::plot::finish(path, svg).map(Some)
}
