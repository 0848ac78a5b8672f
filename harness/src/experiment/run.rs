//! Running a prepared scenario through the co-simulation core, and what a run writes
//! (`trace.csv`, `metrics.json` and, for hardware, the safe state and timing).
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use piezo_models::metrics::Metrics;
use serde::{Deserialize, Serialize};

use super::prepare::Prepared;
use crate::cosim::{End, Report};
use crate::hil::{EndpointContext, PlantKind};
use crate::record::Recording;

/// Options of one run that are not in the scenario.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stop at the next step on SIGINT/SIGTERM (the command line installs the handlers).
    pub handle_signals: bool,
    /// Stream the trace to this file.
    pub trace: Option<PathBuf>,
    /// Keep the trace in memory too (figures, tests).
    pub keep_trace: bool,
    /// Show a progress bar on a terminal.
    pub progress: bool,
}

/// The figures of a run (metrics.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub name: String,
    pub endpoint: String,
    /// Steps completed.
    pub samples: u64,
    pub step_s: f64,
    pub scheme: String,
    pub time_grid: String,
    /// The rows the metrics cover: the first and last in the window (the true end of the data
    /// when a run stopped early).
    pub window_start_s: f64,
    pub window_end_s: f64,
    pub window_samples: u64,
    #[serde(flatten)]
    pub metrics: Metrics,
    /// Total variation of the applied u per second over the window (chattering, V/s).
    pub tv_u_v_per_s: f64,
    /// max |sigma| over the window (µm).
    pub sigma_max_um: f64,
    /// Share of the window's rows whose applied u sits on a limit of the loop's clamp (%).
    pub saturated_pct: f64,
    /// `completed`, or how the run ended (`interrupted at t = ...`, a fault).
    pub stopped: String,
    /// The run did not reach its stop time: the figures cover what was done.
    pub partial: bool,
    /// Time of the last complete row.
    pub t_end_s: f64,
    /// RMS of x_ref - x_true over the window (µm): the error without sensor noise and
    /// quantisation (NaN on a DAQ plant).
    #[serde(default = "nan")]
    pub rms_true_um: f64,
    /// max |x_ref - x_true| over the window, in % of the range.
    #[serde(default = "nan")]
    pub max_true_pct: f64,
    /// Share of the applied u's variance above the reference's band (0..1).
    #[serde(default = "nan")]
    pub u_hf_share: f64,
    /// Share of the measured error's variance above the reference's band (0..1).
    #[serde(default = "nan")]
    pub e_hf_share: f64,
}

fn nan() -> f64 {
    f64::NAN
}

/// What one run produced.
pub struct RunOutput {
    pub name: String,
    pub summary: RunSummary,
    pub report: Report,
}

impl RunOutput {
    /// The trace kept in memory (with [`RunOptions::keep_trace`]).
    pub fn recording(&self) -> Option<&Recording> {
        self.report.record.recording.as_ref()
    }
}

/// Run a prepared scenario: build the endpoint (`--plant`), the system and the run's hooks, and
/// go through the one loop.
pub fn run_prepared(p: &Prepared, opts: &RunOptions) -> Result<RunOutput> {
    let endpoint = match p.hil.plant {
        PlantKind::Fmu => None,
        _ => Some(crate::hil::build_endpoint_from_config(
            &p.hil,
            EndpointContext { emulator_exe: None, n_samples: p.experiment.steps().unwrap_or(0) },
        )?),
    };
    let system = p.system(endpoint);
    let mut spec = p.run_spec(p.record_spec(opts.trace.as_deref(), opts.keep_trace));
    spec.interruptible = opts.handle_signals;
    if opts.progress && std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        let pb = indicatif::ProgressBar::new(p.experiment.steps().unwrap_or(0));
        pb.set_style(
            indicatif::ProgressStyle::with_template("{prefix} [{bar:40}] {percent}% {elapsed}/{duration}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        pb.set_prefix(p.name.clone());
        spec.progress = Some(pb);
    }
    let report = crate::cosim::run(system, &spec).with_context(|| format!("{}: running", p.name))?;
    if let Some(pb) = &spec.progress {
        pb.finish_and_clear();
    }
    let summary = summarize(p, &report);
    Ok(RunOutput { name: p.name.clone(), summary, report })
}

fn summarize(p: &Prepared, r: &Report) -> RunSummary {
    let m = r.metrics.expect("scenario runs have the metrics hook");
    let partial = !r.end.is_completed();
    RunSummary {
        name: p.name.clone(),
        endpoint: r.endpoint.clone(),
        samples: r.steps,
        step_s: p.experiment.step,
        scheme: p.scheme.as_str().into(),
        time_grid: p.experiment.grid.as_str().into(),
        window_start_s: if m.window_samples > 0 { m.first_s } else { p.window.0 },
        // What the metrics cover: the window's rows up to the true end of the data.
        window_end_s: if m.window_samples > 0 {
            m.last_s
        } else if partial {
            r.t_last.min(p.window.1)
        } else {
            p.window.1
        },
        window_samples: m.window_samples,
        metrics: m.metrics,
        tv_u_v_per_s: m.tv_u_v_per_s,
        sigma_max_um: m.sigma_max_um,
        saturated_pct: if m.window_samples > 0 {
            100.0 * m.saturated_samples as f64 / m.window_samples as f64
        } else {
            f64::NAN
        },
        stopped: r.end.describe(),
        partial,
        t_end_s: r.t_last,
        rms_true_um: m.rms_true_um,
        max_true_pct: if p.range_um > 0.0 { 100.0 * m.max_true_um / p.range_um } else { f64::NAN },
        u_hf_share: m.u_hf_share,
        e_hf_share: m.e_hf_share,
    }
}

/// A human-readable account of a hardware run: endpoint, faults, safe state, timing.
pub fn hil_summary(r: &Report) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(s, "plant: {}", r.endpoint);
    let _ = writeln!(s, "steps: {} of {}", r.steps, r.planned_steps);
    let _ = writeln!(s, "stopped: {}", r.end.describe());
    if let Some(ss) = &r.safe_state {
        let _ = writeln!(
            s,
            "safe state from sample {}: held {} V for {} samples, ramped to 0 V in {} samples; final output {} V{}",
            ss.start_k,
            ss.u.first().copied().unwrap_or(0.0),
            ss.hold_samples,
            ss.u.len() as u64 - ss.hold_samples.min(ss.u.len() as u64),
            ss.final_u,
            if ss.write_errors > 0 {
                format!(" ({} write errors, first: {})", ss.write_errors, ss.first_write_error.as_deref().unwrap_or(""))
            } else {
                String::new()
            }
        );
    }
    for (k, v) in &r.endpoint_stats {
        let _ = writeln!(s, "{k}: {v}");
    }
    if r.timing.wall_clock {
        s.push_str(&r.timing.table());
    }
    s
}

/// The run's report as JSON (metrics.json for scenario runs carries the summary; this adds the
/// endpoint's side for hardware runs).
pub fn report_json(r: &Report) -> serde_json::Value {
    let fault = match &r.end {
        End::Fault { fault, time } => {
            serde_json::json!({"name": fault.name(), "sample": fault.sample(), "time_s": time, "message": fault.to_string()})
        }
        _ => serde_json::Value::Null,
    };
    serde_json::json!({
        "endpoint": r.endpoint,
        "steps_planned": r.planned_steps,
        "steps": r.steps,
        "stopped": r.end.describe(),
        "fault": fault,
        "safe_state": r.safe_state,
        "timing": r.timing,
        "endpoint_stats": r.endpoint_stats.iter().cloned().collect::<std::collections::BTreeMap<_, _>>(),
        "order": r.order,
        "warnings": r.warnings,
    })
}

/// Write metrics.json (and, for an endpoint run, report.json and safe_state.csv) into `dir`.
pub fn write_run_files(out: &RunOutput, dir: &Path) -> Result<()> {
    let json = serde_json::to_string_pretty(&out.summary)?;
    crate::util::write_atomic(&dir.join("metrics.json"), json.as_bytes())?;
    if out.report.hardware_plant || out.report.safe_state.is_some() {
        let rep = serde_json::to_string_pretty(&report_json(&out.report))?;
        crate::util::write_atomic(&dir.join("report.json"), rep.as_bytes())?;
        if let Some(ss) = &out.report.safe_state {
            let mut t = String::from("k,u\n");
            for (i, u) in ss.u.iter().enumerate() {
                t += &format!("{},{u}\n", ss.start_k + i as u64);
            }
            crate::util::write_atomic(&dir.join("safe_state.csv"), t.as_bytes())?;
        }
    }
    Ok(())
}
