//! The plant as an endpoint of the closed loop: the plant FMU, the emulated DAQ card, or Comedi
//! hardware, all behind one sample protocol (docs/design.md, "DAQ and real time").
//!
//! Protocol for a run of N samples at period `ts` starting at `t0`: `start` once, then for each
//! k in 0..N: `measure(k)` (x at t_k = t0 + k ts, in µm), then `actuate(k, u)` (u in controller
//! volts, held over [t_k, t_k+1)), and a last `measure(N)` for the final communication point. On
//! a fault the loop calls `safe_write(u)` once per sample period (hold, then a bounded ramp to
//! 0 V), then `stop`.
//! In the co-simulation core an endpoint is a component with input `u` and output `x`
//! ([`crate::cosim`]): everything between it and the controller FMU is the same code for every
//! endpoint, and the FMU plant.
use serde::{Deserialize, Serialize};

/// How the endpoint's time advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ClockMode {
    /// The plant advances exactly one sample per controller sample (deterministic; tests use it).
    #[default]
    #[serde(alias = "lockstep")]
    LockStep,
    /// The plant runs in real time: the loop must pace itself on a fixed deadline grid.
    #[serde(alias = "wallclock", alias = "wall-clock")]
    Wall,
}

impl std::str::FromStr for ClockMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "lock-step" | "lockstep" => Ok(ClockMode::LockStep),
            "wall" | "wall-clock" | "wallclock" => Ok(ClockMode::Wall),
            other => Err(format!("unknown clock mode `{other}` (expected lock-step or wall)")),
        }
    }
}

/// Why the loop stopped early. Every variant names the sample index where it happened.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantFault {
    #[error("sensor fault at sample {k}: the reading is NaN")]
    SensorNan { k: u64 },
    #[error("sensor fault at sample {k}: out-of-range ADC code {code} (valid 1..{maxdata})")]
    OutOfRange { k: u64, code: u32, maxdata: u32 },
    #[error(
        "sensor fault at sample {k}: reading stuck at {x_um} µm for {samples} samples while the \
         output moved {du_v:.3} V"
    )]
    StuckSensor { k: u64, x_um: f64, samples: u64, du_v: f64 },
    #[error("sensor fault at sample {k}: no answer ({what})")]
    NoAnswer { k: u64, what: String },
    #[error("DAQ error at sample {k} in {call}: {message} (comedi errno {errno})")]
    Daq { k: u64, call: &'static str, errno: i32, message: String },
    #[error("plant FMU error at sample {k}: {message}")]
    PlantFmu { k: u64, message: String },
    #[error("controller FMU error at sample {k}: {message}")]
    ControllerFmu { k: u64, message: String },
    #[error("component '{component}' failed at sample {k}: {message}")]
    Component { k: u64, component: String, message: String },
    #[error("at sample {k}: {message}")]
    Harness { k: u64, message: String },
    #[error("{consecutive} consecutive missed deadlines at sample {k}")]
    DeadlineMisses { k: u64, consecutive: u64 },
    #[error("signal {signal} ({name}) received at sample {k}", name = signal_name(*signal))]
    Signal { k: u64, signal: i32 },
}

/// SIGINT, SIGTERM, SIGHUP by name.
pub fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGINT => "SIGINT",
        libc::SIGTERM => "SIGTERM",
        libc::SIGHUP => "SIGHUP",
        _ => "signal",
    }
}

impl PlantFault {
    /// A short machine-readable name for reports and tests.
    pub fn name(&self) -> &'static str {
        match self {
            PlantFault::SensorNan { .. } => "sensor_nan",
            PlantFault::OutOfRange { .. } => "out_of_range",
            PlantFault::StuckSensor { .. } => "stuck_sensor",
            PlantFault::NoAnswer { .. } => "no_answer",
            PlantFault::Daq { .. } => "daq_error",
            PlantFault::PlantFmu { .. } => "plant_fmu_error",
            PlantFault::ControllerFmu { .. } => "controller_fmu_error",
            PlantFault::Component { .. } => "component_error",
            PlantFault::Harness { .. } => "harness_error",
            PlantFault::DeadlineMisses { .. } => "deadline_misses",
            PlantFault::Signal { .. } => "signal",
        }
    }

    /// The sample index at which the fault was detected.
    pub fn sample(&self) -> u64 {
        match self {
            PlantFault::SensorNan { k }
            | PlantFault::OutOfRange { k, .. }
            | PlantFault::StuckSensor { k, .. }
            | PlantFault::NoAnswer { k, .. }
            | PlantFault::Daq { k, .. }
            | PlantFault::PlantFmu { k, .. }
            | PlantFault::ControllerFmu { k, .. }
            | PlantFault::Component { k, .. }
            | PlantFault::Harness { k, .. }
            | PlantFault::DeadlineMisses { k, .. }
            | PlantFault::Signal { k, .. } => *k,
        }
    }
}

/// What `start` gets: the sample grid. `grid_origin_ns` is the CLOCK_MONOTONIC time of sample 0
/// for wall-clock runs (0 in lock-step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartInfo {
    pub t0: f64,
    pub ts: f64,
    pub n_samples: u64,
    pub grid_origin_ns: u64,
}

/// The plant seen from the controller: one sample protocol for the FMU, the emulator and Comedi.
pub trait PlantEndpoint {
    /// A short description for reports ("plant FMU", "emulated DAQ pci1710", "comedi /dev/comedi0").
    fn describe(&self) -> String;
    /// Lock-step endpoints are driven as fast as they answer; wall-clock ones need deadline pacing.
    fn clock(&self) -> ClockMode;
    fn start(&mut self, info: &StartInfo) -> Result<(), PlantFault>;
    /// Position x (µm) at sample k.
    fn measure(&mut self, k: u64) -> Result<f64, PlantFault>;
    /// Hold u (controller volts) over sample k.
    fn actuate(&mut self, k: u64, u: f64) -> Result<(), PlantFault>;
    /// Write u without measuring (safe-state ramp, one call per sample period); best effort.
    fn safe_write(&mut self, u: f64) -> Result<(), PlantFault>;
    /// The last output actually written (controller volts), as the endpoint knows it.
    fn last_output(&self) -> f64;
    fn stop(&mut self) -> Result<(), PlantFault>;
    /// Counters the endpoint kept (dropped samples it bridged, stale reads ...), for the report.
    fn stats(&self) -> Vec<(String, u64)> {
        Vec::new()
    }
}

/// Calibration between the converters' volts and the controller's units.
///
/// x_um = sensor_gain_um_per_v * v_adc + sensor_offset_um (the stage's sensor conditioner);
/// v_dac = dac_gain * u + dac_offset_v (u is the controller's output in V, before the 15x
/// amplifier, docs/design.md, "Units"). Defaults: 4 µm/V, so a 0-40 µm stroke is 0-10 V at the
/// ADC and one 12-bit LSB of a +-10 V range is 19.5 nm (docs/design.md, "Smaller slips"); DAC 1:1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scaling {
    pub sensor_gain_um_per_v: f64,
    pub sensor_offset_um: f64,
    pub dac_gain: f64,
    pub dac_offset_v: f64,
}

impl Default for Scaling {
    fn default() -> Self {
        Scaling { sensor_gain_um_per_v: 4.0, sensor_offset_um: 0.0, dac_gain: 1.0, dac_offset_v: 0.0 }
    }
}

impl Scaling {
    pub fn validate(&self) -> Result<(), String> {
        let ok = |v: f64| v.is_finite();
        if !ok(self.sensor_gain_um_per_v) || self.sensor_gain_um_per_v == 0.0 {
            return Err(format!(
                "scaling.sensor_gain_um_per_v must be finite and non-zero, got {}",
                self.sensor_gain_um_per_v
            ));
        }
        if !ok(self.dac_gain) || self.dac_gain == 0.0 {
            return Err(format!("scaling.dac_gain must be finite and non-zero, got {}", self.dac_gain));
        }
        if !ok(self.sensor_offset_um) || !ok(self.dac_offset_v) {
            return Err("scaling offsets must be finite".into());
        }
        Ok(())
    }
    #[inline]
    pub fn adc_volts_to_um(&self, v: f64) -> f64 {
        self.sensor_gain_um_per_v * v + self.sensor_offset_um
    }
    #[inline]
    pub fn um_to_adc_volts(&self, x: f64) -> f64 {
        (x - self.sensor_offset_um) / self.sensor_gain_um_per_v
    }
    #[inline]
    pub fn controller_to_dac_volts(&self, u: f64) -> f64 {
        self.dac_gain * u + self.dac_offset_v
    }
    #[inline]
    pub fn dac_volts_to_controller(&self, v: f64) -> f64 {
        (v - self.dac_offset_v) / self.dac_gain
    }
}

/// A simulated plant with zero-order-hold input: what the plant FMU instance (and the pure model)
/// offer. Implemented by the fmu module's instance wrapper and by `piezo_models::plant::Plant`.
pub trait PlantSim {
    /// Output x (µm) at the current time.
    fn x(&mut self) -> Result<f64, String>;
    /// Set u (V at the DAC) and advance from t to t + h.
    fn step(&mut self, t: f64, h: f64, u: f64) -> Result<(), String>;
}

impl<P: PlantSim + ?Sized> PlantSim for Box<P> {
    fn x(&mut self) -> Result<f64, String> {
        (**self).x()
    }
    fn step(&mut self, t: f64, h: f64, u: f64) -> Result<(), String> {
        (**self).step(t, h, u)
    }
}
