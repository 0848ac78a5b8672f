//! The closed loop's hooks in the one loop: actuation limits, the safety monitor, the metrics,
//! the timing statistics and the safe-state ramp. Each is plain data updated from the loop; none
//! allocates after the run started.
use serde::Serialize;

use crate::endpoint::PlantEndpoint;
use crate::runtime::rt::{now_ns, sleep_until_ns, LatencyHist, Percentiles};
use crate::runtime::safety::SafetyConfig;
use piezo_models::metrics::{ErrorSums, Metrics, Variation};

use super::VarRef;

/// A plant and its controller in the system: what the loop's safety hooks and metrics need.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopSpec {
    /// The controller component (its do_step is timed on wall-clock runs).
    pub controller: String,
    /// The plant input the controller drives (`plant.u`): clamped and slew-limited when
    /// `limit_actuation`, and watched with the measurement by the stuck-sensor monitor.
    pub actuation: VarRef,
    /// The plant output the controller measures (`plant.x`): NaN is a sensor fault.
    pub measurement: VarRef,
    pub safety: SafetyConfig,
    pub limit_actuation: bool,
    pub metrics: Option<MetricSpec>,
    /// Put a plant endpoint in the safe state after a clean run too (hardware).
    pub ramp_at_end: bool,
}

impl ClosedLoopSpec {
    /// The closed loop of components `controller` and `plant` with the usual port names.
    pub fn standard(safety: SafetyConfig) -> Self {
        ClosedLoopSpec {
            controller: "controller".into(),
            actuation: ("plant".into(), "u".into()),
            measurement: ("plant".into(), "x".into()),
            safety,
            limit_actuation: true,
            metrics: None,
            ramp_at_end: false,
        }
    }
}

/// The tracking metrics of eqs. 41-43 over a window of rows, computed as the rows are formed (so
/// they cover every row, whatever is recorded).
#[derive(Debug, Clone, PartialEq)]
pub struct MetricSpec {
    /// x_ref as the controller got it (an input: `controller.x_ref`).
    pub reference: VarRef,
    /// x as the controller got it (`controller.x_meas`).
    pub measured: VarRef,
    /// The sliding variable (`controller.sigma`), for max|sigma|.
    pub sigma: Option<VarRef>,
    /// Rows with start <= t <= end (a thousandth of a step of slack) count.
    pub window: (f64, f64),
    /// MAX % = max|e| / range_um * 100.
    pub range_um: f64,
    /// The plant's true position (`plant.x_true`), for the error without sensor noise and
    /// quantisation (None: a DAQ plant, or a plant FMU without it).
    pub truth: Option<VarRef>,
    /// Upper edge of the reference's band (Hz): the share of u's and e's power above it tells an
    /// oscillation of the loop from tracking (see [`LoopMetrics::u_hf_share`]).
    pub band_hz: f64,
}

/// What the metrics hook measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopMetrics {
    pub metrics: Metrics,
    /// Total variation of the plant's u per second over the window (chattering, V/s).
    pub tv_u_v_per_s: f64,
    /// max |sigma| over the window (µm), NaN without a sigma.
    pub sigma_max_um: f64,
    pub window_samples: u64,
    /// Rows of the window whose applied u sits on a limit of the actuation clamp (u <= u_min or
    /// u >= u_max of the safety settings; 0 without a clamp).
    pub saturated_samples: u64,
    /// The window's first and last row times (NaN when empty).
    pub first_s: f64,
    pub last_s: f64,
    /// RMS and max of x_ref - x_true over the window (µm; NaN without a truth).
    pub rms_true_um: f64,
    pub max_true_um: f64,
    /// Share of the applied u's variance above the reference's band (0..1): the power a
    /// second-order Butterworth high-pass at `band_hz` lets through over u's variance.
    pub u_hf_share: f64,
    /// The same share of the measured error e.
    pub e_hf_share: f64,
}

/// A second-order Butterworth high-pass (bilinear transform), started at rest on its first input.
#[derive(Debug, Clone, Copy)]
pub(crate) struct HighPass {
    b0: f64,
    a1: f64,
    a2: f64,
    x1: f64,
    x2: f64,
    y1: f64,
    y2: f64,
    started: bool,
}

impl HighPass {
    pub fn new(cutoff_hz: f64, h: f64) -> Self {
        // Above Nyquist nothing passes: a cutoff just below it keeps the filter stable.
        let k = (std::f64::consts::PI * (cutoff_hz * h).min(0.499)).tan();
        let r2 = std::f64::consts::SQRT_2;
        let norm = 1.0 / (1.0 + r2 * k + k * k);
        HighPass {
            b0: norm,
            a1: 2.0 * (k * k - 1.0) * norm,
            a2: (1.0 - r2 * k + k * k) * norm,
            x1: 0.0,
            x2: 0.0,
            y1: 0.0,
            y2: 0.0,
            started: false,
        }
    }

    /// The filtered value of the next sample (b1 = -2 b0, b2 = b0).
    #[inline]
    pub fn push(&mut self, x: f64) -> f64 {
        if !self.started {
            (self.x1, self.x2, self.started) = (x, x, true);
        }
        let y = self.b0 * (x - 2.0 * self.x1 + self.x2) - self.a1 * self.y1 - self.a2 * self.y2;
        (self.x2, self.x1, self.y2, self.y1) = (self.x1, x, self.y1, y);
        y
    }
}

/// Variance and high-passed power of a signal over the window.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BandShare {
    hp: HighPass,
    n: u64,
    sum: f64,
    sq: f64,
    hp_sq: f64,
}

impl BandShare {
    fn new(cutoff_hz: f64, h: f64) -> Self {
        BandShare { hp: HighPass::new(cutoff_hz, h), n: 0, sum: 0.0, sq: 0.0, hp_sq: 0.0 }
    }

    #[inline]
    fn push(&mut self, x: f64) {
        let y = self.hp.push(x);
        self.n += 1;
        self.sum += x;
        self.sq += x * x;
        self.hp_sq += y * y;
    }

    /// High-passed power over the variance (0 for a constant signal, NaN when empty).
    fn share(&self) -> f64 {
        if self.n == 0 {
            return f64::NAN;
        }
        let n = self.n as f64;
        let var = (self.sq / n - (self.sum / n).powi(2)).max(0.0);
        if var > 0.0 {
            (self.hp_sq / n / var).min(1.0)
        } else {
            0.0
        }
    }
}

/// The closed loop's figures over the metric window, row by row: the error's and the true error's
/// metrics and u's total variation through the models' running sums (the batch functions' figures,
/// bit for bit), with the surface bound, saturation and the band shares beside them.
#[derive(Debug, Clone)]
pub(crate) struct MetricsAcc {
    pub a: f64,
    pub b: f64,
    pub range: f64,
    pub h: f64,
    /// The actuation clamp [u_min, u_max] (infinite without one): saturated rows.
    lim: (f64, f64),
    sat: u64,
    err: ErrorSums,
    truth: ErrorSums,
    tv: Variation,
    sigma_max: f64,
    first: f64,
    last: f64,
    u_band: BandShare,
    e_band: BandShare,
}

impl MetricsAcc {
    pub fn new(window: (f64, f64), range: f64, h: f64, limits: (f64, f64), band_hz: f64) -> Self {
        let tol = 1e-3 * h;
        MetricsAcc {
            a: window.0 - tol,
            b: window.1 + tol,
            range,
            h,
            lim: limits,
            sat: 0,
            err: ErrorSums::default(),
            truth: ErrorSums::default(),
            tv: Variation::default(),
            sigma_max: 0.0,
            first: f64::NAN,
            last: f64::NAN,
            u_band: BandShare::new(band_hz, h),
            e_band: BandShare::new(band_hz, h),
        }
    }

    /// One row: the measured error e, the true error (x_ref - x_true; NaN without a truth), the
    /// applied u and sigma.
    #[inline]
    pub fn push(&mut self, t: f64, e: f64, e_true: f64, u: f64, sigma: f64) {
        if !(t >= self.a && t <= self.b) {
            return;
        }
        if self.err.count() == 0 {
            self.first = t;
        }
        self.last = t;
        self.err.push(e);
        self.truth.push(e_true);
        self.tv.push(u);
        self.sigma_max = self.sigma_max.max(sigma.abs());
        self.sat += u64::from(u <= self.lim.0 || u >= self.lim.1);
        self.u_band.push(u);
        self.e_band.push(e);
    }

    pub fn finish(&self, has_sigma: bool) -> LoopMetrics {
        let truth = self.truth.metrics(self.range);
        LoopMetrics {
            metrics: self.err.metrics(self.range),
            tv_u_v_per_s: self.tv.per_s(self.h),
            sigma_max_um: if has_sigma { self.sigma_max } else { f64::NAN },
            window_samples: self.err.count(),
            saturated_samples: self.sat,
            first_s: self.first,
            last_s: self.last,
            rms_true_um: truth.rms_um,
            max_true_um: truth.max_um,
            u_hf_share: self.u_band.share(),
            e_hf_share: self.e_band.share(),
        }
    }
}

/// The safe-state (or end-of-run) ramp of a plant endpoint.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SafeStateLog {
    /// Step index at which the ramp started.
    pub start_k: u64,
    pub hold_samples: u64,
    /// Output written at each safe-state sample (hold, then ramp), controller volts.
    pub u: Vec<f64>,
    pub write_errors: u64,
    pub first_write_error: Option<String>,
    /// The endpoint's output after the ramp.
    pub final_u: f64,
}

/// Hold the endpoint's last output for `hold_s`, then ramp to 0 V at `ramp_v_per_s`, one write per
/// sample period. Wall-clock endpoints get a fresh grid starting now, so a late loop cannot turn
/// the ramp into a burst of catch-up writes.
pub(crate) fn safe_ramp(
    ep: &mut dyn PlantEndpoint,
    sf: &SafetyConfig,
    ts: f64,
    wall: bool,
    start_k: u64,
) -> SafeStateLog {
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
        u: Vec::with_capacity(((hold + ramp + 1) as usize).min(1 << 20)),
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

/// Timing of a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TimingReport {
    pub wall_clock: bool,
    /// Wake-up latency after each deadline (wall clock only).
    pub wake_latency: Percentiles,
    pub missed_deadlines: u64,
    pub max_consecutive_misses: u64,
    /// Duration of one sample's work: reads, steps, actuation (wall clock only).
    pub sample_work: Percentiles,
    /// Duration of the controller's step alone (wall clock only).
    pub controller_step: Percentiles,
    pub controller_overruns: u64,
    /// Whole periods the grid was moved back because sample 0 came after its deadline (an
    /// emulator or card slow to start); 0 on a start that kept the grid.
    pub start_shift_samples: u64,
    pub rt_applied: Vec<String>,
    pub rt_warnings: Vec<String>,
}

impl TimingReport {
    /// The timing table: wake-up latency percentiles, missed deadlines, overruns.
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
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
        row(&mut s, "wake-up latency", &self.wake_latency);
        row(&mut s, "sample work", &self.sample_work);
        row(&mut s, "controller step", &self.controller_step);
        let _ = writeln!(
            s,
            "missed deadlines: {} (longest run {}); controller overruns: {}; grid moved at the start: {} samples; \
             real time: {}{}",
            self.missed_deadlines,
            self.max_consecutive_misses,
            self.controller_overruns,
            self.start_shift_samples,
            if self.rt_applied.is_empty() { "none".to_string() } else { self.rt_applied.join(", ") },
            if self.rt_warnings.is_empty() {
                String::new()
            } else {
                format!(" (warnings: {})", self.rt_warnings.join("; "))
            }
        );
        s
    }
}

/// The wall-clock side of the loop: the deadline grid and its statistics (fixed memory).
pub(crate) struct Pacer {
    pub origin: u64,
    pub ts_ns: u64,
    pub overrun_ns: u64,
    pub lat: LatencyHist,
    pub work: LatencyHist,
    pub ctrl: LatencyHist,
    pub missed: u64,
    pub consecutive: u64,
    pub max_consecutive: u64,
    pub overruns: u64,
    pub t_wake: u64,
    pub c0: u64,
    pub start_shift: u64,
}

impl Pacer {
    pub fn new(ts: f64, overrun_fraction: f64) -> Self {
        Pacer {
            origin: now_ns() + 2_000_000,
            ts_ns: (ts * 1e9).round() as u64,
            overrun_ns: (overrun_fraction * ts * 1e9) as u64,
            lat: LatencyHist::new(),
            work: LatencyHist::new(),
            ctrl: LatencyHist::new(),
            missed: 0,
            consecutive: 0,
            max_consecutive: 0,
            overruns: 0,
            t_wake: 0,
            c0: 0,
            start_shift: 0,
        }
    }

    /// Sleep until deadline k and note the wake-up latency.
    #[inline]
    pub fn wait(&mut self, k: u64) {
        let deadline = self.origin + k * self.ts_ns;
        sleep_until_ns(deadline);
        let w = now_ns();
        self.lat.record(w.saturating_sub(deadline));
        self.t_wake = w;
    }

    /// Sample 0 has been read. If it came after its deadline (the other side was not scheduled
    /// within the grid's lead), the grid starts from it: the origin moves back by whole periods,
    /// so that the wait is not counted as a run of missed deadlines (which would end the run).
    pub fn first_sample_read(&mut self) {
        let late = now_ns().saturating_sub(self.origin);
        if late > self.ts_ns / 2 {
            let m = late.div_ceil(self.ts_ns);
            self.origin += m * self.ts_ns;
            self.start_shift = m;
        }
    }

    /// The sample's work is done: was deadline k + 1 missed? Returns the run of misses.
    #[inline]
    pub fn done(&mut self, k: u64) -> u64 {
        let done = now_ns();
        self.work.record(done.saturating_sub(self.t_wake));
        if done > self.origin + (k + 1) * self.ts_ns {
            self.missed += 1;
            self.consecutive += 1;
            self.max_consecutive = self.max_consecutive.max(self.consecutive);
        } else {
            self.consecutive = 0;
        }
        self.consecutive
    }

    #[inline]
    pub fn controller_begin(&mut self) {
        self.c0 = now_ns();
    }

    #[inline]
    pub fn controller_end(&mut self) {
        let d = now_ns().saturating_sub(self.c0);
        self.ctrl.record(d);
        if d > self.overrun_ns {
            self.overruns += 1;
        }
    }

    pub fn report(&self, applied: Vec<String>, warnings: Vec<String>) -> TimingReport {
        TimingReport {
            wall_clock: true,
            wake_latency: self.lat.percentiles(),
            missed_deadlines: self.missed,
            max_consecutive_misses: self.max_consecutive,
            sample_work: self.work.percentiles(),
            controller_step: self.ctrl.percentiles(),
            controller_overruns: self.overruns,
            start_shift_samples: self.start_shift,
            rt_applied: applied,
            rt_warnings: warnings,
        }
    }
}
