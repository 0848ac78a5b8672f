//! The closed loop shared by `--plant fmu | emulated | comedi` (issue 3): one code path between the
//! plant endpoint and the controller.
//!
//! Per sample k (t_k = t0 + k ts, never accumulated): wait for deadline k (wall-clock endpoints
//! only; clock_nanosleep on a fixed grid), x = measure(k), reference at t_k, one controller step,
//! clamp and slew-limit u, record, actuate(k, u). Recording goes into buffers allocated before the
//! loop; nothing in the loop allocates, logs or does file I/O (a fault's message is built once,
//! when the loop ends). A sensor fault, too many consecutive missed deadlines, an FMU error or
//! SIGINT/SIGTERM ends the loop into the safe state: hold the last output, then ramp to 0 V at a
//! bounded rate. Every sample recorded up to the fault is kept.
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

use anyhow::Context;
use serde::Serialize;

use crate::endpoint::{ClockMode, PlantEndpoint, PlantFault, StartInfo};
use crate::hil::rt::{now_ns, sleep_until_ns, Percentiles, RtConfig, RtGuard};
use crate::hil::safety::{SafetyConfig, SignalGuard, StuckMonitor};

/// One controller update's outputs (the controller FMU's u and diagnostics): the same six values as the
/// control laws produce, so the pure-Rust controllers and the FMU share one type.
pub use piezo_models::control::ControllerOutputs as ControllerOutput;

/// A controller stepped once per sample: set x_ref, dx_ref, x_meas, do_step(t, ts), get u and the
/// diagnostics. Implemented by the controller FMU instance (and by pure-Rust controllers in tests).
pub trait ControllerStep {
    fn step(&mut self, t: f64, ts: f64, x_ref: f64, dx_ref: f64, x_meas: f64) -> Result<ControllerOutput, String>;
}

impl<C: ControllerStep + ?Sized> ControllerStep for Box<C> {
    fn step(&mut self, t: f64, ts: f64, x_ref: f64, dx_ref: f64, x_meas: f64) -> Result<ControllerOutput, String> {
        (**self).step(t, ts, x_ref, dx_ref, x_meas)
    }
}

/// The reference (x_ref µm, dx_ref µm/s) at time t.
pub trait Reference {
    fn at(&self, t: f64) -> (f64, f64);
}

impl<F: Fn(f64) -> (f64, f64)> Reference for F {
    fn at(&self, t: f64) -> (f64, f64) {
        self(t)
    }
}

/// The run: grid, limits and real-time options.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopConfig {
    pub t0: f64,
    pub ts: f64,
    pub n_samples: u64,
    pub safety: SafetyConfig,
    pub rt: RtConfig,
    /// Catch SIGINT/SIGTERM and end in the safe state (the previous handlers return afterwards).
    pub handle_signals: bool,
    /// Ramp the output to 0 V after a run that ended without a fault too.
    pub ramp_at_end: bool,
}

impl LoopConfig {
    pub fn new(t0: f64, ts: f64, n_samples: u64) -> Self {
        LoopConfig {
            t0,
            ts,
            n_samples,
            safety: SafetyConfig::default(),
            rt: RtConfig::default(),
            handle_signals: true,
            ramp_at_end: true,
        }
    }

    /// The grid plus the scenario's `[hil.safety]` and `[hil.rt]`.
    pub fn from_hil(t0: f64, ts: f64, n_samples: u64, hil: &crate::hil::HilConfig) -> Self {
        LoopConfig { safety: hil.safety.clone(), rt: hil.rt.clone(), ..LoopConfig::new(t0, ts, n_samples) }
    }

    pub fn validate(&self) -> Result<(), String> {
        if !(self.ts.is_finite() && self.ts > 0.0) {
            return Err(format!("sample time must be > 0, got {}", self.ts));
        }
        if !self.t0.is_finite() {
            return Err(format!("start time must be finite, got {}", self.t0));
        }
        if self.n_samples == 0 || self.n_samples > 2_000_000_000 {
            return Err(format!("number of samples must be 1..=2e9, got {}", self.n_samples));
        }
        self.safety.validate()
    }
}

/// The recorded samples (struct of arrays, preallocated).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    pub time: Vec<f64>,
    pub x_ref: Vec<f64>,
    pub dx_ref: Vec<f64>,
    pub x_meas: Vec<f64>,
    /// The controller's output before the loop's clamp and slew limit.
    pub u_ctrl: Vec<f64>,
    /// The output written to the endpoint.
    pub u: Vec<f64>,
    pub e: Vec<f64>,
    pub sigma: Vec<f64>,
    pub h_hat: Vec<f64>,
    pub u1: Vec<f64>,
    pub u2: Vec<f64>,
}

impl Trace {
    pub fn with_capacity(n: usize) -> Trace {
        let v = || Vec::with_capacity(n);
        Trace {
            time: v(),
            x_ref: v(),
            dx_ref: v(),
            x_meas: v(),
            u_ctrl: v(),
            u: v(),
            e: v(),
            sigma: v(),
            h_hat: v(),
            u1: v(),
            u2: v(),
        }
    }
    pub fn len(&self) -> usize {
        self.time.len()
    }
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }
    pub const COLUMNS: [&'static str; 11] =
        ["time", "x_ref", "dx_ref", "x_meas", "u_ctrl", "u", "e", "sigma", "h_hat", "u1", "u2"];

    fn columns(&self) -> [&Vec<f64>; 11] {
        [
            &self.time,
            &self.x_ref,
            &self.dx_ref,
            &self.x_meas,
            &self.u_ctrl,
            &self.u,
            &self.e,
            &self.sigma,
            &self.h_hat,
            &self.u1,
            &self.u2,
        ]
    }

    /// CSV with `time` first (fmpy's result layout).
    pub fn write_csv(&self, path: &Path) -> anyhow::Result<()> {
        let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let mut w = std::io::BufWriter::new(f);
        writeln!(w, "{}", Self::COLUMNS.join(","))?;
        let cols = self.columns();
        for i in 0..self.len() {
            for (j, c) in cols.iter().enumerate() {
                if j > 0 {
                    w.write_all(b",")?;
                }
                write!(w, "{}", c[i])?;
            }
            w.write_all(b"\n")?;
        }
        w.flush().with_context(|| format!("writing {}", path.display()))?;
        Ok(())
    }
}

/// The safe-state (or end-of-run) ramp.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SafeStateLog {
    /// First sample index of the ramp (the fault's sample, or n_samples after a clean run).
    pub start_k: u64,
    pub hold_samples: u64,
    /// Output written at each safe-state sample (hold, then ramp), controller volts.
    pub u: Vec<f64>,
    pub write_errors: u64,
    pub first_write_error: Option<String>,
    /// The endpoint's output after the ramp.
    pub final_u: f64,
}

/// Timing of the run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TimingReport {
    pub wall_clock: bool,
    /// Wake-up latency after each deadline (wall clock only).
    pub wake_latency: Percentiles,
    pub missed_deadlines: u64,
    pub max_consecutive_misses: u64,
    /// Duration of measure + controller step + actuate per sample.
    pub sample_work: Percentiles,
    /// Duration of the controller step alone.
    pub controller_step: Percentiles,
    pub controller_overruns: u64,
    pub rt_applied: Vec<String>,
    pub rt_warnings: Vec<String>,
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct LoopReport {
    pub endpoint: String,
    pub n_planned: u64,
    pub ts: f64,
    pub trace: Trace,
    pub fault: Option<PlantFault>,
    pub safe_state: SafeStateLog,
    pub timing: TimingReport,
    pub endpoint_stats: Vec<(String, u64)>,
    pub stop_error: Option<String>,
}

impl LoopReport {
    pub fn stop_reason(&self) -> String {
        match &self.fault {
            None => "completed".into(),
            Some(f) => format!("fault `{}` at sample {}: {f}", f.name(), f.sample()),
        }
    }

    /// The timing table: wake-up latency percentiles, missed deadlines, overruns.
    pub fn timing_table(&self) -> String {
        let t = &self.timing;
        let mut s = String::new();
        let row = |s: &mut String, name: &str, p: &Percentiles| {
            let _ = writeln!(
                s,
                "| {name} | {} | {:.1} | {:.1} | {:.1} | {:.1} |",
                p.count, p.median_us, p.p99_us, p.p999_us, p.max_us
            );
        };
        let _ = writeln!(s, "| µs | samples | median | p99 | p99.9 | max |");
        let _ = writeln!(s, "|---|---|---|---|---|---|");
        if t.wall_clock {
            row(&mut s, "wake-up latency", &t.wake_latency);
        }
        row(&mut s, "sample work", &t.sample_work);
        row(&mut s, "controller step", &t.controller_step);
        let _ = writeln!(
            s,
            "missed deadlines: {} (longest run {}); controller overruns: {}; real time: {}{}",
            t.missed_deadlines,
            t.max_consecutive_misses,
            t.controller_overruns,
            if t.rt_applied.is_empty() { "none".to_string() } else { t.rt_applied.join(", ") },
            if t.rt_warnings.is_empty() { String::new() } else { format!(" (warnings: {})", t.rt_warnings.join("; ")) }
        );
        s
    }

    /// A human-readable report.
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "plant: {}", self.endpoint);
        let _ = writeln!(s, "samples recorded: {} of {} (ts = {} s)", self.trace.len(), self.n_planned, self.ts);
        let _ = writeln!(s, "stopped: {}", self.stop_reason());
        let e: Vec<f64> = self.trace.e.iter().copied().filter(|e| e.is_finite()).collect();
        if !e.is_empty() {
            let rms = (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
            let max = e.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let _ = writeln!(s, "tracking error over the recorded samples: RMS {rms:.4} µm, max {max:.4} µm");
        }
        let ss = &self.safe_state;
        if !ss.u.is_empty() {
            let _ = writeln!(
                s,
                "safe state from sample {}: held {} V for {} samples, ramped to 0 V in {} samples; final output {} V{}",
                ss.start_k,
                ss.u.first().copied().unwrap_or(0.0),
                ss.hold_samples,
                ss.u.len() as u64 - ss.hold_samples.min(ss.u.len() as u64),
                ss.final_u,
                if ss.write_errors > 0 {
                    format!(
                        " ({} write errors, first: {})",
                        ss.write_errors,
                        ss.first_write_error.as_deref().unwrap_or("")
                    )
                } else {
                    String::new()
                }
            );
        }
        for (k, v) in &self.endpoint_stats {
            let _ = writeln!(s, "{k}: {v}");
        }
        if let Some(e) = &self.stop_error {
            let _ = writeln!(s, "stopping the endpoint: {e}");
        }
        s.push_str(&self.timing_table());
        s
    }

    /// Write `PREFIX_trace.csv`, `PREFIX_safe_state.csv` and `PREFIX_report.json` into `dir`.
    pub fn write(&self, dir: &Path, prefix: &str) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        self.trace.write_csv(&dir.join(format!("{prefix}_trace.csv")))?;
        let mut ss = String::from("k,u\n");
        for (i, u) in self.safe_state.u.iter().enumerate() {
            let _ = writeln!(ss, "{},{u}", self.safe_state.start_k + i as u64);
        }
        std::fs::write(dir.join(format!("{prefix}_safe_state.csv")), ss)?;
        let json = serde_json::json!({
            "endpoint": self.endpoint,
            "samples_planned": self.n_planned,
            "samples_recorded": self.trace.len(),
            "ts": self.ts,
            "stopped": self.stop_reason(),
            "fault": self.fault.as_ref().map(|f| serde_json::json!({
                "name": f.name(), "sample": f.sample(), "message": f.to_string()})),
            "safe_state": self.safe_state,
            "timing": self.timing,
            "endpoint_stats": self.endpoint_stats.iter().cloned().collect::<std::collections::BTreeMap<_, _>>(),
        });
        std::fs::write(dir.join(format!("{prefix}_report.json")), serde_json::to_string_pretty(&json)?)?;
        Ok(())
    }
}

/// Run the closed loop. Returns a report for every run that started, faulted or not; only bad
/// configuration is an `Err`.
pub fn run_closed_loop(
    ep: &mut dyn PlantEndpoint,
    ctrl: &mut dyn ControllerStep,
    reference: &dyn Reference,
    cfg: &LoopConfig,
) -> anyhow::Result<LoopReport> {
    cfg.validate().map_err(anyhow::Error::msg)?;
    let n = cfg.n_samples as usize;
    let ts = cfg.ts;
    let ts_ns = (ts * 1e9).round() as u64;
    let wall = ep.clock() == ClockMode::Wall;
    let sf = &cfg.safety;
    let overrun_ns = (sf.overrun_fraction * ts * 1e9) as u64;

    // Everything the loop writes is allocated here.
    let mut trace = Trace::with_capacity(n);
    let mut lat = Vec::<u64>::with_capacity(if wall { n } else { 0 });
    let mut work = Vec::<u64>::with_capacity(n);
    let mut step_ns = Vec::<u64>::with_capacity(n);
    let mut stuck = StuckMonitor::new(sf);
    let signals = cfg.handle_signals.then(SignalGuard::install);
    let rt = wall.then(|| RtGuard::apply(&cfg.rt));

    let origin = if wall { now_ns() + 2_000_000 } else { 0 };
    let info = StartInfo { t0: cfg.t0, ts, n_samples: cfg.n_samples, grid_origin_ns: origin };
    let mut fault = ep.start(&info).err();
    let mut u_prev = ep.last_output();
    let (mut missed, mut consecutive, mut max_consecutive, mut overruns) = (0u64, 0u64, 0u64, 0u64);
    let mut k_end = 0u64;

    if fault.is_none() {
        for k in 0..cfg.n_samples {
            k_end = k;
            if signals.is_some() {
                if let Some(signal) = SignalGuard::pending() {
                    fault = Some(PlantFault::Signal { k, signal });
                    break;
                }
            }
            let deadline = origin + k * ts_ns;
            let t_wake = if wall {
                sleep_until_ns(deadline);
                let w = now_ns();
                lat.push(w.saturating_sub(deadline));
                w
            } else {
                now_ns()
            };
            let x = match ep.measure(k) {
                Ok(x) => x,
                Err(f) => {
                    fault = Some(f);
                    break;
                }
            };
            if let Some((samples, du_v)) = stuck.check(k, x, u_prev) {
                fault = Some(PlantFault::StuckSensor { k, x_um: x, samples, du_v });
                break;
            }
            let t = cfg.t0 + k as f64 * ts;
            let (x_ref, dx_ref) = reference.at(t);
            let c0 = now_ns();
            let out = match ctrl.step(t, ts, x_ref, dx_ref, x) {
                Ok(o) => o,
                Err(message) => {
                    fault = Some(PlantFault::ControllerFmu { k, message });
                    break;
                }
            };
            let c1 = now_ns();
            let d = c1 - c0;
            step_ns.push(d);
            if d > overrun_ns {
                overruns += 1;
            }
            let u = sf.limit(out.u, u_prev, ts);
            trace.time.push(t);
            trace.x_ref.push(x_ref);
            trace.dx_ref.push(dx_ref);
            trace.x_meas.push(x);
            trace.u_ctrl.push(out.u);
            trace.u.push(u);
            trace.e.push(out.e);
            trace.sigma.push(out.sigma);
            trace.h_hat.push(out.h_hat);
            trace.u1.push(out.u1);
            trace.u2.push(out.u2);
            if let Err(f) = ep.actuate(k, u) {
                fault = Some(f);
                break;
            }
            u_prev = u;
            let done = now_ns();
            work.push(done - t_wake);
            if wall {
                if done > deadline + ts_ns {
                    missed += 1;
                    consecutive += 1;
                    max_consecutive = max_consecutive.max(consecutive);
                    if consecutive >= sf.max_consecutive_misses {
                        fault = Some(PlantFault::DeadlineMisses { k, consecutive });
                        break;
                    }
                } else {
                    consecutive = 0;
                }
            }
            k_end = k + 1;
        }
    }

    let safe_state = if fault.is_some() || cfg.ramp_at_end {
        safe_ramp(ep, sf, ts, wall, k_end)
    } else {
        SafeStateLog { start_k: k_end, final_u: ep.last_output(), ..Default::default() }
    };
    let stop_error = ep.stop().err().map(|e| e.to_string());
    let (rt_applied, rt_warnings) = match &rt {
        Some(g) => (g.applied.clone(), g.warnings.clone()),
        None => (Vec::new(), Vec::new()),
    };
    drop(rt);
    drop(signals);
    Ok(LoopReport {
        endpoint: ep.describe(),
        n_planned: cfg.n_samples,
        ts,
        trace,
        fault,
        safe_state,
        timing: TimingReport {
            wall_clock: wall,
            wake_latency: Percentiles::of(&lat),
            missed_deadlines: missed,
            max_consecutive_misses: max_consecutive,
            sample_work: Percentiles::of(&work),
            controller_step: Percentiles::of(&step_ns),
            controller_overruns: overruns,
            rt_applied,
            rt_warnings,
        },
        endpoint_stats: ep.stats(),
        stop_error,
    })
}

/// Hold the endpoint's last output for `hold_s`, then ramp to 0 V at `ramp_v_per_s`, one write per
/// sample period. Wall-clock endpoints get a fresh grid starting now, so a late loop cannot turn
/// the ramp into a burst of catch-up writes.
fn safe_ramp(ep: &mut dyn PlantEndpoint, sf: &SafetyConfig, ts: f64, wall: bool, start_k: u64) -> SafeStateLog {
    let hold = (sf.hold_s / ts).round() as u64;
    let du = sf.ramp_v_per_s * ts;
    let mut u = ep.last_output();
    if !u.is_finite() {
        u = 0.0;
    }
    let ramp = (u.abs() / du).ceil() as u64;
    let mut log = SafeStateLog {
        start_k,
        hold_samples: hold,
        u: Vec::with_capacity((hold + ramp + 1) as usize),
        ..Default::default()
    };
    let ts_ns = (ts * 1e9).round() as u64;
    let origin = now_ns();
    let mut i = 0u64;
    let mut write = |log: &mut SafeStateLog, u: f64| {
        if wall {
            sleep_until_ns(origin + i * ts_ns);
        }
        i += 1;
        if let Err(f) = ep.safe_write(u) {
            log.write_errors += 1;
            log.first_write_error.get_or_insert_with(|| f.to_string());
        }
        log.u.push(u);
    };
    for _ in 0..hold {
        write(&mut log, u);
    }
    loop {
        u = if u > 0.0 { (u - du).max(0.0) } else { (u + du).min(0.0) };
        write(&mut log, u);
        if u == 0.0 {
            break;
        }
    }
    log.final_u = ep.last_output();
    log
}
