//! Identification excitation (as in the paper's Fig. 6): decaying sinusoids of several frequencies
//! about the middle of the voltage range, so that one record holds nested minor loops of every
//! amplitude from full stroke down to a tenth of it, at rates from quasi-static to well into the
//! pole of eq. 7. [`stream`] plays it through a plant (FMU, model or endpoint) in the
//! co-simulation core and streams time, u, x to a CSV (memory does not grow with the record's
//! length); [`record`] plays a given sequence and keeps the record in memory.
//!
//! Shape: a half-cosine ramp from `u_start` to the centre, then for each frequency f_i a whole
//! number of cycles (at least two) of centre + A(t) sin(2 pi f_i t), A decaying exponentially from `amplitude` to
//! `amplitude * decay_to` over the segment (each segment starts and ends at the centre, so u is
//! continuous), then a ramp back to `u_start` and a hold until `duration_s`.
// Negated comparisons are deliberate: they also reject NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::f64::consts::PI;

use anyhow::{bail, Result};

use crate::cosim::{
    ClosedLoopSpec, Component, Connection, Experiment, NativeModel, NativePort, Report, RunSpec, System,
};
use crate::identify::Record;
use crate::record::{Columns, RecordSpec};
use crate::runtime::safety::SafetyConfig;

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
    /// Allowed input range, V (the stage's 0-10 V at the DAC, docs/design.md, "Units").
    pub u_min_v: f64,
    pub u_max_v: f64,
}

impl Default for ExciteConfig {
    fn default() -> Self {
        // 0..9 V: the nominal stage's 36 µm range with 1 V of headroom (docs/design.md, "The nominal stage").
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
        let n = self.n_samples();
        if n < 2 {
            bail!("excitation of {} s at ts = {} s has fewer than 2 samples", self.duration_s, self.ts);
        }
        if n > crate::cosim::MAX_STEPS {
            bail!(
                "excitation of {} s at ts = {} s is {n:e} samples, more than {:e}",
                self.duration_s,
                self.ts,
                crate::cosim::MAX_STEPS as f64
            );
        }
        Ok(())
    }

    /// An upper bound of |du/dt| over the whole excitation, V/s: A (2 pi f + |ln decay_to| / len) on
    /// each sinusoid (the envelope's and the carrier's slopes at their largest), pi |centre - start|
    /// / (2 ramp_s) on the half-cosine ramps (a jump of one sample when there is no ramp).
    pub fn max_slope_v_per_s(&self) -> Result<f64> {
        let mut m: f64 = 0.0;
        for (_, len, f) in self.segments()? {
            m = m.max(self.amplitude_v * (2.0 * PI * f + self.decay_to.ln().abs() / len));
        }
        let jump = (self.centre_v - self.u_start_v).abs();
        m = m.max(if self.ramp_s > 0.0 { PI * jump / (2.0 * self.ramp_s) } else { jump / self.ts });
        Ok(m)
    }

    /// The excitation must reach the stage as it is: within the loop's output range and below its
    /// slew limit (`[hil.safety]`), so the u recorded is the u applied.
    pub fn check_limits(&self, safety: &SafetyConfig) -> Result<()> {
        let (lo, hi) = (
            (self.centre_v - self.amplitude_v).min(self.u_start_v).max(self.u_min_v),
            (self.centre_v + self.amplitude_v).max(self.u_start_v).min(self.u_max_v),
        );
        if lo < safety.u_min || hi > safety.u_max {
            bail!(
                "the excitation spans {lo}..{hi} V, outside the loop's output range {}..{} V ([hil.safety] u_min, \
                 u_max): it would be clipped, and the record would not hold the input the stage got",
                safety.u_min,
                safety.u_max
            );
        }
        let slope = self.max_slope_v_per_s()?;
        if slope > safety.slew_v_per_s {
            bail!(
                "the excitation slews at up to {slope:.0} V/s, above the loop's slew limit of {} V/s ([hil.safety] \
                 slew_v_per_s): lower --amplitude or the highest of --freqs, or lengthen the ramps",
                safety.slew_v_per_s
            );
        }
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
    pub fn n_samples(&self) -> u64 {
        let n = (self.duration_s / self.ts).round();
        if n.is_finite() && n >= 0.0 {
            n.min(u64::MAX as f64) as u64
        } else {
            0
        }
    }
}

/// The excitation as a function of the sample index (computed on the fly: no table of samples).
#[derive(Clone, Debug)]
struct Shape {
    cfg: ExciteConfig,
    segs: Vec<(f64, f64, f64)>,
    t_end: f64,
}

impl Shape {
    fn new(cfg: &ExciteConfig) -> Result<Shape> {
        cfg.validate()?;
        let segs = cfg.segments()?;
        let t_end = segs.last().map_or(cfg.ramp_s, |(t0, len, _)| t0 + len);
        Ok(Shape { cfg: cfg.clone(), segs, t_end })
    }

    /// u at sample k (held over the sample).
    #[inline]
    fn value(&self, k: u64) -> f64 {
        let cfg = &self.cfg;
        let t = k as f64 * cfg.ts;
        let ramp = |from: f64, to: f64, s: f64| from + (to - from) * 0.5 * (1.0 - (PI * s.clamp(0.0, 1.0)).cos());
        let v = if t < cfg.ramp_s {
            ramp(cfg.u_start_v, cfg.centre_v, t / cfg.ramp_s.max(f64::MIN_POSITIVE))
        } else if t >= self.t_end {
            if cfg.ramp_s > 0.0 {
                ramp(cfg.centre_v, cfg.u_start_v, (t - self.t_end) / cfg.ramp_s)
            } else {
                cfg.u_start_v
            }
        } else {
            let &(t0, len, f) = self.segs.iter().rev().find(|(t0, _, _)| t >= *t0).unwrap_or(&self.segs[0]);
            let tau = t - t0;
            // A(t) = amplitude * decay_to^(tau/len).
            let env = cfg.amplitude_v * cfg.decay_to.powf(tau / len);
            cfg.centre_v + env * (2.0 * PI * f * tau).sin()
        };
        v.clamp(cfg.u_min_v, cfg.u_max_v)
    }
}

/// The excitation sampled at k ts, k = 0..n_samples (each value held over its sample), in memory:
/// at most [`crate::record::DEFAULT_MEMORY_LIMIT`] of it ([`stream`] has no such limit).
pub fn excitation(cfg: &ExciteConfig) -> Result<Vec<f64>> {
    let shape = Shape::new(cfg)?;
    let n = cfg.n_samples();
    let bytes = n.saturating_mul(8);
    if bytes > crate::record::DEFAULT_MEMORY_LIMIT {
        bail!(
            "an excitation of {n} samples needs {} in memory, more than the {} allowed here",
            crate::record::human_bytes(bytes),
            crate::record::human_bytes(crate::record::DEFAULT_MEMORY_LIMIT)
        );
    }
    Ok((0..n).map(|k| shape.value(k)).collect())
}

/// The excitation as a component: output `u` at t_k is `sample(k)` (a shape, or a fixed
/// sequence held after its end).
struct Source<F: Fn(u64) -> f64> {
    sample: F,
    k: u64,
}

impl<F: Fn(u64) -> f64 + Send> NativeModel for Source<F> {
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
        out[0] = (self.sample)(self.k);
    }
}

/// Play `n` samples of `source` (output `u`) through `plant` (a component named `plant` with input
/// u and output x) in the one loop, with the safety limits `safety`, recording time, u, x as
/// `record` says. Row k holds the u applied from t0 + k ts and the x measured at that instant,
/// before u[k] acts: the layout `harness identify` reads. The source must respect the limits
/// (the callers check), so that the u recorded is the u the stage got. A fault ends the run in the
/// safe state, an interrupt at the next sample; either way the rows so far are kept.
#[allow(clippy::too_many_arguments)]
fn play(
    plant: Component,
    source: Box<dyn NativeModel>,
    n: u64,
    t0: f64,
    ts: f64,
    safety: SafetyConfig,
    rt: crate::runtime::rt::RtConfig,
    mut record: RecordSpec,
) -> Result<Report> {
    if n < 2 {
        bail!("an excitation needs at least 2 samples, got {n}");
    }
    let system = System {
        // The plant first: the source, read at the start of each step, hands it u[k] over step k.
        components: vec![plant, Component::native("excitation", source)],
        connections: vec![Connection::new("excitation", "u", "plant", "u")],
    };
    record.columns = Columns::List(vec![
        ("u".into(), ("excitation".into(), "u".into())),
        ("x".into(), ("plant".into(), "x".into())),
    ]);
    // Rows t_0 .. t_(n-1): n samples.
    let mut spec = RunSpec::new(Experiment::new(t0, t0 + (n - 1) as f64 * ts, ts), record);
    let mut cl = ClosedLoopSpec::standard(safety);
    cl.controller = "excitation".into();
    spec.closed_loop = Some(cl);
    spec.rt = rt;
    spec.interruptible = true;
    Ok(crate::cosim::run(system, &spec)?)
}

/// Play the excitation `cfg` through `plant`, streaming time, u, x to the CSV `out` (written
/// through a temporary file; a record that stopped early goes beside an earlier file of that name,
/// see [`crate::util::partial_path`]). Returns the run's report: how it ended, the rows kept.
pub fn stream(
    plant: Component,
    cfg: &ExciteConfig,
    safety: SafetyConfig,
    rt: crate::runtime::rt::RtConfig,
    out: &std::path::Path,
) -> Result<Report> {
    let shape = Shape::new(cfg)?;
    cfg.check_limits(&safety)?;
    let source = Box::new(Source { sample: move |k| shape.value(k), k: 0 });
    play(plant, source, cfg.n_samples(), 0.0, cfg.ts, safety, rt, RecordSpec::to_csv(Columns::None, out))
}

/// Play `u` (one value per sample from t0, step ts) through `plant` as [`stream`] does, and return
/// the record in memory. `u` must stay within the limits of `safety` (range, and slew per sample).
/// A run that did not complete is an error.
pub fn record(
    plant: Component,
    u: &[f64],
    t0: f64,
    ts: f64,
    safety: SafetyConfig,
    rt: crate::runtime::rt::RtConfig,
) -> Result<Record> {
    if u.is_empty() {
        bail!("the excitation has no samples");
    }
    let du = safety.slew_v_per_s * ts * (1.0 + 1e-12);
    if let Some(k) = u.iter().position(|v| !(*v >= safety.u_min && *v <= safety.u_max)) {
        bail!("input sample {k} ({} V) is outside the loop's output range {}..{} V", u[k], safety.u_min, safety.u_max);
    }
    if let Some(k) = u.windows(2).position(|w| (w[1] - w[0]).abs() > du) {
        bail!(
            "input samples {k} -> {}: a step of {} V, more than the slew limit allows in one sample ({} V)",
            k + 1,
            u[k + 1] - u[k],
            safety.slew_v_per_s * ts
        );
    }
    let n = u.len();
    let u = u.to_vec();
    let source = Box::new(Source { sample: move |k| u[(k as usize).min(u.len() - 1)], k: 0 });
    let report = play(plant, source, n as u64, t0, ts, safety, rt, RecordSpec::in_memory(Columns::None))?;
    if !report.end.is_completed() {
        bail!("{}: recording stopped at step {} of {n}: {}", report.endpoint, report.steps, report.end.describe());
    }
    let rec = report.record.recording.as_ref().ok_or_else(|| anyhow::anyhow!("no recording"))?;
    let (uc, xc) = (rec.column("u").unwrap_or_default(), rec.column("x").unwrap_or_default());
    if uc.len() != n || xc.len() != n {
        bail!("internal: {} rows recorded for {n} samples", uc.len());
    }
    Ok(Record::new(report.endpoint.clone(), t0, ts, uc, xc))
}
