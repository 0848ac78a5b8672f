//! Identification excitation (as in the paper's Fig. 6): decaying sinusoids of several frequencies
//! about the middle of the voltage range, so that one record holds nested minor loops of every
//! amplitude from full stroke down to a tenth of it, at rates from quasi-static to well into the
//! pole of eq. 7. [`record`] plays a signal through a plant (FMU, model or endpoint) in the
//! co-simulation core and records time, u, x.
//!
//! Shape: a half-cosine ramp from `u_start` to the centre, then for each frequency f_i a whole
//! number of cycles (at least two) of centre + A(t) sin(2 pi f_i t), A decaying exponentially from `amplitude` to
//! `amplitude * decay_to` over the segment (each segment starts and ends at the centre, so u is
//! continuous), then a ramp back to `u_start` and a hold until `duration_s`.
// Negated comparisons are deliberate: they also reject NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::f64::consts::PI;

use anyhow::{bail, Result};

use crate::cosim::{ClosedLoopSpec, Component, Connection, Experiment, NativeModel, NativePort, RunSpec, System};
use crate::hil::safety::SafetyConfig;
use crate::identify::Record;
use crate::record::{Columns, RecordSpec};

/// Each sinusoid gets at least this many whole cycles.
const MIN_CYCLES: f64 = 2.0;

#[derive(Clone, Debug, PartialEq)]
pub struct ExciteConfig {
    /// Total length, s.
    pub duration_s: f64,
    /// Sample time, s.
    pub ts: f64,
    /// Frequencies of the decaying sinusoids, Hz, played in this order.
    pub freqs_hz: Vec<f64>,
    /// Centre of the sinusoids, V.
    pub centre_v: f64,
    /// Initial amplitude of each sinusoid, V.
    pub amplitude_v: f64,
    /// Envelope at the end of a segment relative to its start (0 < decay_to <= 1).
    pub decay_to: f64,
    /// Input before and after the sinusoids (the stage at rest), V.
    pub u_start_v: f64,
    /// Ramp time to and from the centre, s.
    pub ramp_s: f64,
    /// Allowed input range, V (the stage's 0-10 V at the DAC, NOTES.md item 1).
    pub u_min_v: f64,
    pub u_max_v: f64,
}

impl Default for ExciteConfig {
    fn default() -> Self {
        // 0..9 V: the nominal stage's 36 µm range with 1 V of headroom (NOTES.md section 2).
        ExciteConfig {
            duration_s: 8.0,
            ts: 1e-4,
            freqs_hz: vec![1.0, 5.0, 20.0, 50.0, 100.0],
            centre_v: 4.5,
            amplitude_v: 4.5,
            decay_to: 0.1,
            u_start_v: 0.0,
            ramp_s: 0.2,
            u_min_v: 0.0,
            u_max_v: 10.0,
        }
    }
}

impl ExciteConfig {
    pub fn validate(&self) -> Result<()> {
        let pos = |name: &str, v: f64| -> Result<()> {
            if !(v.is_finite() && v > 0.0) {
                bail!("excitation {name} must be a positive number, got {v}");
            }
            Ok(())
        };
        pos("duration", self.duration_s)?;
        pos("sample time", self.ts)?;
        pos("amplitude", self.amplitude_v)?;
        if !(self.ramp_s.is_finite() && self.ramp_s >= 0.0) {
            bail!("excitation ramp time must be >= 0, got {}", self.ramp_s);
        }
        if !(self.decay_to > 0.0 && self.decay_to <= 1.0) {
            bail!("excitation decay_to must be in (0, 1], got {}", self.decay_to);
        }
        if self.freqs_hz.is_empty() {
            bail!("excitation needs at least one frequency");
        }
        for &f in &self.freqs_hz {
            pos("frequency", f)?;
            if f * self.ts > 0.1 {
                bail!("excitation frequency {f} Hz has fewer than 10 samples per period at ts = {} s", self.ts);
            }
        }
        let (lo, hi) = (self.centre_v - self.amplitude_v, self.centre_v + self.amplitude_v);
        for (what, v) in [("lowest input", lo), ("highest input", hi), ("start input", self.u_start_v)] {
            if !(v >= self.u_min_v - 1e-12 && v <= self.u_max_v + 1e-12) {
                bail!(
                    "excitation {what} {v} V is outside the allowed range {}..{} V (centre {} V, amplitude {} V)",
                    self.u_min_v,
                    self.u_max_v,
                    self.centre_v,
                    self.amplitude_v
                );
            }
        }
        self.segments()?;
        Ok(())
    }

    /// (start, length, frequency) of each sinusoid: at least MIN_CYCLES whole cycles each, the
    /// remaining time shared equally.
    fn segments(&self) -> Result<Vec<(f64, f64, f64)>> {
        let body = self.duration_s - 2.0 * self.ramp_s;
        let min_total: f64 = self.freqs_hz.iter().map(|f| MIN_CYCLES / f).sum();
        if !(body >= min_total) {
            bail!(
                "excitation too short: {} s (with {} s ramps) cannot hold {MIN_CYCLES} cycles of each of {:?} Hz, \
                 which needs {:.3} s",
                self.duration_s,
                self.ramp_s,
                self.freqs_hz,
                min_total + 2.0 * self.ramp_s
            );
        }
        let extra = (body - min_total) / self.freqs_hz.len() as f64;
        let mut t = self.ramp_s;
        let mut segs = Vec::new();
        for &f in &self.freqs_hz {
            let len = ((MIN_CYCLES / f + extra) * f + 1e-9).floor() / f;
            segs.push((t, len, f));
            t += len;
        }
        Ok(segs)
    }

    /// Number of samples.
    pub fn n_samples(&self) -> usize {
        (self.duration_s / self.ts).round() as usize
    }
}

/// The excitation sampled at k ts, k = 0..n_samples (each value held over its sample).
pub fn excitation(cfg: &ExciteConfig) -> Result<Vec<f64>> {
    cfg.validate()?;
    let n = cfg.n_samples();
    let segs = cfg.segments()?;
    let t_end = segs.last().map_or(cfg.ramp_s, |(t0, len, _)| t0 + len);
    let ramp = |from: f64, to: f64, s: f64| from + (to - from) * 0.5 * (1.0 - (PI * s.clamp(0.0, 1.0)).cos());
    let mut u = Vec::with_capacity(n);
    for k in 0..n {
        let t = k as f64 * cfg.ts;
        let v = if t < cfg.ramp_s {
            ramp(cfg.u_start_v, cfg.centre_v, t / cfg.ramp_s.max(f64::MIN_POSITIVE))
        } else if t >= t_end {
            if cfg.ramp_s > 0.0 {
                ramp(cfg.centre_v, cfg.u_start_v, (t - t_end) / cfg.ramp_s)
            } else {
                cfg.u_start_v
            }
        } else {
            let &(t0, len, f) = segs.iter().rev().find(|(t0, _, _)| t >= *t0).unwrap_or(&segs[0]);
            let tau = t - t0;
            // A(t) = amplitude * decay_to^(tau/len).
            let env = cfg.amplitude_v * cfg.decay_to.powf(tau / len);
            cfg.centre_v + env * (2.0 * PI * f * tau).sin()
        };
        u.push(v.clamp(cfg.u_min_v, cfg.u_max_v));
    }
    Ok(u)
}

/// A fixed input sequence as a component: output `u` at t_k is `u[k]` (held after the end).
struct Sequence {
    u: Vec<f64>,
    k: usize,
}

impl NativeModel for Sequence {
    fn describe(&self) -> String {
        "identification excitation".into()
    }
    fn ports(&self) -> Vec<NativePort> {
        vec![NativePort::output("u")]
    }
    fn initialize(&mut self, _t0: f64) -> std::result::Result<(), String> {
        self.k = 0;
        Ok(())
    }
    fn set_inputs(&mut self, _values: &[f64]) {}
    fn do_step(&mut self, _t: f64, _h: f64) -> std::result::Result<(), String> {
        self.k += 1;
        Ok(())
    }
    fn outputs(&self, out: &mut [f64]) {
        out[0] = self.u[self.k.min(self.u.len() - 1)];
    }
}

/// Play `u` (one value per sample from t0, step ts) through `plant` (a component named `plant`
/// with input u and output x) in the one loop, with the safety limits `safety`, and record x. Row
/// k of the result holds the u actually applied from t0 + k ts (after the clamp and slew limit)
/// and the x measured at that instant, before u[k] acts. A fault ends the run in the safe state and
/// is an error.
pub fn record(
    plant: Component,
    u: &[f64],
    t0: f64,
    ts: f64,
    safety: SafetyConfig,
    rt: crate::hil::rt::RtConfig,
) -> Result<Record> {
    if u.is_empty() {
        bail!("the excitation has no samples");
    }
    let n = u.len();
    let system = System {
        // The plant first: the sequence, read at the start of each step, hands it u[k] over step k.
        components: vec![plant, Component::native("excitation", Box::new(Sequence { u: u.to_vec(), k: 0 }))],
        connections: vec![Connection::new("excitation", "u", "plant", "u")],
    };
    let cols =
        Columns::List(vec![("u".into(), ("plant".into(), "u".into())), ("x".into(), ("plant".into(), "x".into()))]);
    let mut spec = RunSpec::new(Experiment::new(t0, t0 + n as f64 * ts, ts), RecordSpec::in_memory(cols));
    let mut cl = ClosedLoopSpec::standard(safety);
    cl.controller = "excitation".into();
    spec.closed_loop = Some(cl);
    spec.rt = rt;
    spec.interruptible = true;
    let report = crate::cosim::run(system, &spec)?;
    if !report.end.is_completed() {
        bail!("{}: recording stopped at step {} of {n}: {}", report.endpoint, report.steps, report.end.describe());
    }
    let rec = report.record.recording.as_ref().ok_or_else(|| anyhow::anyhow!("no recording"))?;
    let (uc, xc) = (rec.column("u").unwrap_or_default(), rec.column("x").unwrap_or_default());
    if uc.len() != n + 1 || xc.len() != n + 1 {
        bail!("internal: {} rows recorded for {n} samples", uc.len());
    }
    // Row k+1's u is what was applied over step k; row k's x was measured at t_k.
    Ok(Record::new(report.endpoint.clone(), t0, ts, uc[1..].to_vec(), xc[..n].to_vec()))
}
