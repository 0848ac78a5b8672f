//! Scenario files for `harness run` (TOML) and the closed-loop run behind `run` and `paper`.
//!
//! # Scenario schema
//!
//! Every key is optional unless marked; an unknown key anywhere is an error naming the key and
//! the file. Relative paths are relative to the scenario file's directory.
//!
//! ```toml
//! name = "fosmc-1hz"          # used in reports (default: the file stem)
//! duration = 2.0              # s, REQUIRED unless an SSP gives a stop time
//! step = 1e-4                 # s: the controller's sample time = the communication step
//! start_time = 0.0            # s
//! delay_samples = 0           # computation delay: u computed at t_k is applied from t_(k+d)
//! payload_g = 0.0             # payload on the stage in grams (the plant FMU's m_load, in kg)
//! params = "PARAMS.toml"      # identified stage (`harness identify`): a0..g7 of BOTH FMUs
//! # trace.csv columns after `time`: x_ref dx_ref x_meas u_ctrl u e sigma h_hat u1 u2
//! # (u_ctrl is the controller's output, u what the plant got after the loop's clamp and
//! # slew limit), or `plant.<Real variable>` (plant FMU only, e.g. plant.x_true, plant.h).
//! record = ["x_ref", "x_meas", "u", "e", "sigma"]   # default: every loop column
//!
//! [fmu]                       # default: <target>/fmu/PiezoStage.fmu and StageController.fmu
//! plant = "../target/fmu/PiezoStage.fmu"
//! controller = "../target/fmu/StageController.fmu"
//! # ssp = "closed_loop.ssp"   # instead: components `plant` and `controller` (and optionally
//! #                           # `trajectory`, a TrajectoryGenerator whose parameters become the
//! #                           # reference) with their parameter values, step and stop time
//!
//! [reference]                 # default: the paper's 1 Hz sine
//! kind = "sine"               # sine | triangle | steps | table
//! amplitude = 18.0            # sine: amplitude sin(2 pi frequency_hz t + phase) + offset, µm
//! frequency_hz = 1.0
//! phase = -1.5707963267948966
//! offset = 18.0
//! # triangle: vertices_um = [0, 20, 8, 36, 14, 28, 4, 16], segment_s = 0.2 (the defaults)
//! # steps:    points = [[0.0, 0.0], [0.05, 10.0]]   (value from each time on)
//! # table:    file = "ref.csv" (columns time,x_ref) or points = [[t, x], ...] (linear)
//!
//! [metrics]
//! start = 1.0                 # s: window start (default: one period of a sine or triangle, else t0)
//! end = 2.0                   # s: window end (default: the end of the run)
//! range_um = 36.0             # MAX % = max|e| / range_um * 100 (NOTES.md section 1 item 10)
//!
//! [plant]                     # plant FMU parameters by variable name (checked against the FMU):
//! flexure = true              # numbers, booleans, or enumeration item names as strings
//! noise_rms = 4.0
//!
//! [controller]                # controller FMU parameters by name
//! algorithm = "FOSMC"         # PID | SMC | FOSMC (or 1 | 2 | 3)
//! lambda = 10.0
//!
//! [hil]                       # the plant endpoint: fmu (default) | emulated | comedi, with
//! plant = "fmu"               # converters, scaling, faults, safety, rt: see `harness::hil`
//! ```
//!
//! Parameter precedence, lowest first: the FMU's start values, the SSP's values, `params`,
//! `payload_g`, then the `[plant]` / `[controller]` tables. `--plant` and the other command-line
//! endpoint options override `[hil]`. The error is `e = x_ref - x_meas` (what the sensor reports);
//! metrics are RMS (eq. 41), MAX (eq. 42, in µm and % of `range_um`) and MA (eq. 43) over the window.
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use piezo_models::metrics::{metrics, total_variation_per_s, Metrics};
use piezo_models::trajectory::{ComplexTriangle, Trajectory};
use serde::{Deserialize, Serialize};

use crate::closed_loop::{run_closed_loop, ControllerOutput, ControllerStep, LoopConfig, LoopReport, Trace};
use crate::endpoint::PlantSim;
use crate::fmu::{Causality, Fmu, Instance, LoadOptions, Value, VarType};
use crate::hil::fmu_adapter::{FmuController, FmuPlant};
use crate::hil::{EndpointContext, HilConfig, PlantArgs, PlantKind};
use crate::record::{Column, ColumnKind, Recording};

fn default_step() -> f64 {
    1e-4
}

/// The loop columns a scenario may record (closed_loop::Trace without `time`).
pub const LOOP_COLUMNS: [&str; 10] = ["x_ref", "dx_ref", "x_meas", "u_ctrl", "u", "e", "sigma", "h_hat", "u1", "u2"];

/// A scenario file (see the module documentation for the schema).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub duration: Option<f64>,
    #[serde(default = "default_step")]
    pub step: f64,
    #[serde(default)]
    pub start_time: f64,
    #[serde(default)]
    pub delay_samples: u32,
    #[serde(default)]
    pub payload_g: f64,
    #[serde(default)]
    pub params: Option<PathBuf>,
    #[serde(default)]
    pub record: Option<Vec<String>>,
    #[serde(default)]
    pub fmu: FmuPaths,
    #[serde(default)]
    pub reference: Option<ReferenceSpec>,
    #[serde(default)]
    pub metrics: MetricWindow,
    #[serde(default)]
    pub plant: toml::Table,
    #[serde(default)]
    pub controller: toml::Table,
    #[serde(default)]
    pub hil: HilConfig,
    /// Directory relative paths are resolved against (the scenario file's directory).
    #[serde(skip)]
    pub base_dir: PathBuf,
    /// Where the scenario came from, for messages.
    #[serde(skip)]
    pub origin: String,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FmuPaths {
    pub plant: Option<PathBuf>,
    pub controller: Option<PathBuf>,
    pub ssp: Option<PathBuf>,
}

/// The reference signal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum ReferenceSpec {
    Sine {
        #[serde(default = "eighteen")]
        amplitude: f64,
        frequency_hz: f64,
        #[serde(default = "minus_half_pi")]
        phase: f64,
        #[serde(default = "eighteen")]
        offset: f64,
    },
    Triangle {
        #[serde(default)]
        vertices_um: Option<Vec<f64>>,
        #[serde(default)]
        segment_s: Option<f64>,
    },
    Steps {
        points: Vec<[f64; 2]>,
    },
    Table {
        #[serde(default)]
        file: Option<PathBuf>,
        #[serde(default)]
        points: Option<Vec<[f64; 2]>>,
    },
}

fn eighteen() -> f64 {
    18.0
}
fn minus_half_pi() -> f64 {
    -std::f64::consts::FRAC_PI_2
}

impl ReferenceSpec {
    /// The paper's reference 18 sin(2 pi f t - pi/2) + 18 µm.
    pub fn paper_sine(frequency_hz: f64) -> Self {
        ReferenceSpec::Sine { amplitude: 18.0, frequency_hz, phase: minus_half_pi(), offset: 18.0 }
    }

    /// The trajectory, with table files read relative to `base`.
    pub fn to_trajectory(&self, base: &Path) -> Result<Trajectory> {
        let pts = |p: &[[f64; 2]]| p.iter().map(|a| (a[0], a[1])).collect::<Vec<_>>();
        let t = match self {
            ReferenceSpec::Sine { amplitude, frequency_hz, phase, offset } => {
                Trajectory::Sine { amplitude: *amplitude, frequency_hz: *frequency_hz, phase: *phase, offset: *offset }
            }
            ReferenceSpec::Triangle { vertices_um, segment_s } => {
                let d = ComplexTriangle::default();
                Trajectory::Triangle(ComplexTriangle {
                    vertices_um: vertices_um.clone().unwrap_or(d.vertices_um),
                    segment_s: segment_s.unwrap_or(d.segment_s),
                })
            }
            ReferenceSpec::Steps { points } => Trajectory::Steps(pts(points)),
            ReferenceSpec::Table { file, points } => match (file, points) {
                (Some(f), None) => {
                    let path = base.join(f);
                    let text = std::fs::read_to_string(&path)
                        .with_context(|| format!("reference table {}", path.display()))?;
                    Trajectory::table_from_csv(&text).map_err(|e| anyhow!("reference table {}: {e}", path.display()))?
                }
                (None, Some(p)) => Trajectory::Table(pts(p)),
                _ => bail!("[reference] kind = \"table\" needs exactly one of `file` or `points`"),
            },
        };
        t.validate().map_err(|e| anyhow!("[reference]: {e}"))?;
        Ok(t)
    }

    /// The period of a periodic reference (sine, triangle).
    pub fn period(&self) -> Option<f64> {
        match self {
            ReferenceSpec::Sine { frequency_hz, .. } if *frequency_hz > 0.0 => Some(1.0 / frequency_hz),
            ReferenceSpec::Triangle { vertices_um, segment_s } => {
                let d = ComplexTriangle::default();
                let n = vertices_um.as_ref().map_or(d.vertices_um.len(), Vec::len);
                Some(n as f64 * segment_s.unwrap_or(d.segment_s))
            }
            _ => None,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricWindow {
    #[serde(default)]
    pub start: Option<f64>,
    #[serde(default)]
    pub end: Option<f64>,
    #[serde(default = "thirty_six")]
    pub range_um: f64,
}

fn thirty_six() -> f64 {
    36.0
}

impl Default for MetricWindow {
    fn default() -> Self {
        MetricWindow { start: None, end: None, range_um: 36.0 }
    }
}

impl Scenario {
    /// An empty scenario (every default) of the given duration, relative paths against `base_dir`.
    pub fn new(duration: f64, base_dir: &Path) -> Scenario {
        Scenario {
            name: None,
            duration: Some(duration),
            step: default_step(),
            start_time: 0.0,
            delay_samples: 0,
            payload_g: 0.0,
            params: None,
            record: None,
            fmu: FmuPaths::default(),
            reference: None,
            metrics: MetricWindow::default(),
            plant: toml::Table::new(),
            controller: toml::Table::new(),
            hil: HilConfig::default(),
            base_dir: base_dir.to_path_buf(),
            origin: "(built-in scenario)".into(),
        }
    }

    /// Read and parse a scenario file; errors name the file (and the key, for a typo).
    pub fn load(path: &Path) -> Result<Scenario> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read scenario {}", path.display()))?;
        let mut s = Scenario::parse(&text, &path.display().to_string())?;
        s.base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        if s.name.is_none() {
            s.name = path.file_stem().map(|n| n.to_string_lossy().into_owned());
        }
        Ok(s)
    }

    /// Parse scenario text; `origin` names it in messages.
    pub fn parse(text: &str, origin: &str) -> Result<Scenario> {
        let mut s: Scenario = toml::from_str(text).map_err(|e| anyhow!("scenario {origin}: {e}"))?;
        s.origin = origin.to_string();
        Ok(s)
    }

    pub fn display_name(&self) -> String {
        self.name.clone().unwrap_or_else(|| "scenario".into())
    }

    fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }
}

/// Enumeration item names of one variable, read from the unpacked modelDescription.xml (the fmu
/// module keeps only the integer values).
fn enumeration_items(fmu: &Fmu, var: &str) -> Vec<(String, i32)> {
    let Ok(xml) = std::fs::read_to_string(fmu.unpacked_dir().join("modelDescription.xml")) else {
        return Vec::new();
    };
    let Ok(doc) = roxmltree::Document::parse(&xml) else {
        return Vec::new();
    };
    let declared = doc
        .descendants()
        .filter(|n| n.has_tag_name("ScalarVariable") && n.attribute("name") == Some(var))
        .flat_map(|n| n.children())
        .find(|c| c.has_tag_name("Enumeration"))
        .and_then(|c| c.attribute("declaredType"));
    let Some(declared) = declared else { return Vec::new() };
    doc.descendants()
        .filter(|n| n.has_tag_name("SimpleType") && n.attribute("name") == Some(declared))
        .flat_map(|n| n.descendants())
        .filter(|n| n.has_tag_name("Item"))
        .filter_map(|n| Some((n.attribute("name")?.to_string(), n.attribute("value")?.parse().ok()?)))
        .collect()
}

/// A TOML value as the FMU variable `name` needs it. Unknown names, outputs and wrong types are
/// errors naming the variable, the table and the FMU file.
pub fn parameter_value(fmu: &Fmu, table: &str, name: &str, v: &toml::Value) -> Result<Value> {
    let var = fmu.variable(name).map_err(|e| anyhow!("[{table}] {name}: {e}"))?;
    if !matches!(var.causality, Causality::Parameter | Causality::Input) {
        bail!("[{table}] {name}: {} declares `{name}` as {:?}, not a parameter", fmu.path().display(), var.causality);
    }
    let bad = |want: &str| anyhow!("[{table}] {name}: expected {want} for this {} variable, got {v}", var.ty);
    Ok(match (var.ty, v) {
        (VarType::Real, toml::Value::Float(f)) => Value::Real(*f),
        (VarType::Real, toml::Value::Integer(i)) => Value::Real(*i as f64),
        (VarType::Integer | VarType::Enumeration, toml::Value::Integer(i)) => {
            Value::Integer(i32::try_from(*i).map_err(|_| bad("a 32-bit integer"))?)
        }
        (VarType::Enumeration, toml::Value::String(s)) => {
            let items = enumeration_items(fmu, name);
            let hit = items.iter().find(|(n, _)| n.eq_ignore_ascii_case(s));
            match hit {
                Some((_, i)) => Value::Integer(*i),
                None => bail!(
                    "[{table}] {name}: `{s}` is not an item of this enumeration (items: {})",
                    items.iter().map(|(n, i)| format!("{n} = {i}")).collect::<Vec<_>>().join(", ")
                ),
            }
        }
        (VarType::Boolean, toml::Value::Boolean(b)) => Value::Boolean(*b),
        (VarType::Real, _) => return Err(bad("a number")),
        (VarType::Integer, _) => return Err(bad("an integer")),
        (VarType::Enumeration, _) => return Err(bad("an integer or an item name")),
        (VarType::Boolean, _) => return Err(bad("true or false")),
        (VarType::String, _) => bail!("[{table}] {name}: String parameters are not supported"),
    })
}

/// Set (or replace) a parameter in a list.
fn set_param(list: &mut Vec<(String, Value)>, name: &str, v: Value) {
    match list.iter_mut().find(|(n, _)| n == name) {
        Some(slot) => slot.1 = v,
        None => list.push((name.to_string(), v)),
    }
}

/// One recorded column.
#[derive(Debug, Clone, PartialEq)]
pub enum RecordCol {
    /// Index into [`LOOP_COLUMNS`].
    Loop(usize),
    /// A Real variable of the plant FMU, read after each sample's measurement.
    Plant(String),
}

/// A scenario with its FMUs loaded and everything checked: ready to run (more than once).
pub struct Prepared {
    pub name: String,
    pub plant_fmu: Fmu,
    pub controller_fmu: Fmu,
    pub plant_params: Vec<(String, Value)>,
    pub controller_params: Vec<(String, Value)>,
    pub reference: Trajectory,
    pub t0: f64,
    pub step: f64,
    pub n_samples: u64,
    pub delay_samples: u32,
    pub window: (f64, f64),
    pub range_um: f64,
    pub record: Vec<RecordCol>,
    /// `[hil]` with the command line's overrides applied.
    pub hil: HilConfig,
}

/// FMUs already loaded, to share between runs (an [`Fmu`] can be instantiated many times, from any
/// thread).
#[derive(Clone)]
pub struct LoadedFmus {
    pub plant: Fmu,
    pub controller: Fmu,
}

impl LoadedFmus {
    pub fn load(plant: &Path, controller: &Path) -> Result<LoadedFmus> {
        let o = LoadOptions::default();
        Ok(LoadedFmus {
            plant: Fmu::load(plant, &o).with_context(|| format!("loading the plant FMU {}", plant.display()))?,
            controller: Fmu::load(controller, &o)
                .with_context(|| format!("loading the controller FMU {}", controller.display()))?,
        })
    }
}

fn parse_overrides_text(text: &str) -> Vec<(String, f64)> {
    text.lines()
        .filter_map(|l| {
            let (n, v) = l.split_once('=')?;
            Some((n.trim().to_string(), v.trim().parse().ok()?))
        })
        .collect()
}

/// Map a TrajectoryGenerator's parameters (from an SSP) onto the reference.
fn reference_from_trajectory_params(params: &[(String, Value)]) -> Result<ReferenceSpec> {
    let get = |n: &str| params.iter().find(|(k, _)| k == n).map(|(_, v)| v.as_f64());
    let kind = get("kind").unwrap_or(1.0) as i64;
    Ok(match kind {
        1 => ReferenceSpec::Sine {
            amplitude: get("amplitude").unwrap_or(18.0),
            frequency_hz: get("frequency").unwrap_or(1.0),
            phase: get("phase").unwrap_or(minus_half_pi()),
            offset: get("offset").unwrap_or(18.0),
        },
        2 => ReferenceSpec::Triangle { vertices_um: None, segment_s: get("segment") },
        3 => {
            let (lo, hi, per) =
                (get("step_low").unwrap_or(0.0), get("step_high").unwrap_or(10.0), get("step_period").unwrap_or(0.1));
            // A square wave over 200 periods is plenty for a scenario; longer ones need a table.
            let points = (0..400).map(|i| [i as f64 * per / 2.0, if i % 2 == 0 { lo } else { hi }]).collect();
            ReferenceSpec::Steps { points }
        }
        k => bail!("the SSP's trajectory component has kind = {k}, which `harness run` cannot map (use [reference])"),
    })
}

/// Check a scenario against its FMUs and the command line, loading the FMUs (or using `fmus`).
pub fn prepare(s: &Scenario, plant_args: &PlantArgs, fmus: Option<&LoadedFmus>) -> Result<Prepared> {
    let origin = &s.origin;
    let ctx = |what: &str| format!("scenario {origin}: {what}");
    let mut plant_params: Vec<(String, Value)> = Vec::new();
    let mut controller_params: Vec<(String, Value)> = Vec::new();
    let mut reference = s.reference.clone();
    let mut duration = s.duration;
    let mut step = s.step;

    let loaded = match (&s.fmu.ssp, fmus) {
        (Some(_), Some(_)) => bail!("{}", ctx("[fmu] ssp cannot be combined with preloaded FMUs")),
        (Some(ssp), None) => {
            if s.fmu.plant.is_some() || s.fmu.controller.is_some() {
                bail!("{}", ctx("[fmu] gives both `ssp` and FMU paths: use one or the other"));
            }
            let path = s.resolve(ssp);
            let pkg = crate::ssp::SspPackage::open(&path, &LoadOptions::default())
                .with_context(|| ctx(&format!("opening {}", path.display())))?;
            let find = |name: &str| {
                pkg.ssd.components.iter().find(|c| c.name == name).ok_or_else(|| {
                    anyhow!(
                        "{}: the SSP needs components named `plant` and `controller`; it has {}",
                        path.display(),
                        pkg.ssd.components.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", ")
                    )
                })
            };
            let (pc, cc) = (find("plant")?, find("controller")?);
            let o = LoadOptions::default();
            let lf = LoadedFmus {
                plant: Fmu::load(pkg.fmu_path(pc)?, &o).with_context(|| ctx("loading the SSP's plant"))?,
                controller: Fmu::load(pkg.fmu_path(cc)?, &o).with_context(|| ctx("loading the SSP's controller"))?,
            };
            plant_params = pc.parameters.clone();
            controller_params = cc.parameters.clone();
            if reference.is_none() {
                if let Some(tc) = pkg.ssd.components.iter().find(|c| c.name == "trajectory") {
                    reference = Some(reference_from_trajectory_params(&tc.parameters)?);
                }
            }
            if duration.is_none() {
                duration = pkg.ssd.stop_time.map(|t1| t1 - pkg.ssd.start_time.unwrap_or(0.0));
            }
            if let Some(h) = pkg.ssd.step_size {
                step = h;
            }
            lf
        }
        (None, Some(f)) => f.clone(),
        (None, None) => {
            let dir = crate::cli::package::default_fmu_dir();
            let p = s.fmu.plant.as_ref().map(|p| s.resolve(p)).unwrap_or_else(|| dir.join("PiezoStage.fmu"));
            let c = s.fmu.controller.as_ref().map(|p| s.resolve(p)).unwrap_or_else(|| dir.join("StageController.fmu"));
            LoadedFmus::load(&p, &c).with_context(|| ctx("loading the FMUs"))?
        }
    };

    if let Some(pf) = &s.params {
        let path = s.resolve(pf);
        let sp = crate::params::StageParams::load(&path).with_context(|| ctx("params"))?;
        for (n, v) in parse_overrides_text(&sp.duhem.overrides_text()) {
            for (fmu, list, table) in [
                (&loaded.plant, &mut plant_params, "plant"),
                (&loaded.controller, &mut controller_params, "controller"),
            ] {
                let val = parameter_value(fmu, table, &n, &toml::Value::Float(v))
                    .with_context(|| ctx(&format!("params {} sets `{n}`", path.display())))?;
                set_param(list, &n, val);
            }
        }
    }
    if s.payload_g != 0.0 {
        if !(s.payload_g.is_finite() && s.payload_g >= 0.0) {
            bail!("{}", ctx(&format!("payload_g must be >= 0, got {}", s.payload_g)));
        }
        if s.plant.contains_key("m_load") {
            bail!("{}", ctx("both payload_g and [plant] m_load are given: use one"));
        }
        let v = parameter_value(&loaded.plant, "plant", "m_load", &toml::Value::Float(s.payload_g * 1e-3))
            .with_context(|| ctx("payload_g"))?;
        set_param(&mut plant_params, "m_load", v);
    }
    for (table, fmu, list, tab) in [
        ("plant", &loaded.plant, &mut plant_params, &s.plant),
        ("controller", &loaded.controller, &mut controller_params, &s.controller),
    ] {
        for (n, v) in tab {
            let val =
                parameter_value(fmu, table, n, v).with_context(|| ctx(&format!("in {}", fmu.path().display())))?;
            set_param(list, n, val);
        }
    }

    let reference = reference.unwrap_or_else(|| ReferenceSpec::paper_sine(1.0));
    let traj = reference.to_trajectory(&s.base_dir).with_context(|| ctx("reference"))?;
    let duration = duration.ok_or_else(|| anyhow!("{}", ctx("`duration` is missing")))?;
    if !(duration.is_finite() && duration > 0.0) {
        bail!("{}", ctx(&format!("duration must be > 0 s, got {duration}")));
    }
    if !(step.is_finite() && step > 0.0 && step <= duration) {
        bail!("{}", ctx(&format!("step must be in (0, duration], got {step}")));
    }
    if !s.start_time.is_finite() {
        bail!("{}", ctx("start_time must be finite"));
    }
    let n_samples = (duration / step).round() as u64;
    if n_samples == 0 || n_samples > 200_000_000 {
        bail!("{}", ctx(&format!("{n_samples} samples (duration / step) is out of range")));
    }
    if s.delay_samples > 1000 {
        bail!("{}", ctx("delay_samples must be at most 1000"));
    }
    let t_end = s.start_time + n_samples as f64 * step;
    let start = s.metrics.start.unwrap_or_else(|| match reference.period() {
        Some(p) if p < duration => s.start_time + p,
        _ => s.start_time,
    });
    let end = s.metrics.end.unwrap_or(t_end);
    if !(start.is_finite() && end.is_finite() && start < end && start < t_end) {
        bail!(
            "{}",
            ctx(&format!("metric window [{start}, {end}] s lies outside the run [{}, {t_end}] s", s.start_time))
        );
    }
    if !(s.metrics.range_um.is_finite() && s.metrics.range_um > 0.0) {
        bail!("{}", ctx(&format!("[metrics] range_um must be > 0, got {}", s.metrics.range_um)));
    }

    let names: Vec<String> = match &s.record {
        Some(r) => r.clone(),
        None => LOOP_COLUMNS.iter().map(|c| c.to_string()).collect(),
    };
    let mut record = Vec::new();
    for n in &names {
        if let Some(i) = LOOP_COLUMNS.iter().position(|c| c == n) {
            record.push(RecordCol::Loop(i));
        } else if let Some(v) = n.strip_prefix("plant.") {
            loaded
                .plant
                .variable_of_type(v, VarType::Real)
                .map_err(|e| anyhow!("{}", ctx(&format!("record `{n}`: {e}"))))?;
            record.push(RecordCol::Plant(v.to_string()));
        } else if n == "time" {
            // Always the first column.
        } else {
            bail!(
                "{}",
                ctx(&format!(
                    "record: unknown column `{n}` (expected one of {} or plant.<variable>)",
                    LOOP_COLUMNS.join(", ")
                ))
            );
        }
    }

    let mut hil = plant_args.apply(&s.hil).with_context(|| ctx("[hil] / --plant"))?;
    if hil.plant != PlantKind::Fmu && record.iter().any(|r| matches!(r, RecordCol::Plant(_))) {
        bail!("{}", ctx("plant.<variable> columns can only be recorded with --plant fmu"));
    }
    if hil.plant == PlantKind::Emulated && hil.emulator.plant_fmu.is_none() {
        hil.emulator.plant_fmu = Some(loaded.plant.path().to_path_buf());
    }
    if hil.plant == PlantKind::Emulated && hil.emulator.plant_params.is_empty() {
        // The emulator runs the same stage: the scenario's plant parameters travel with it.
        hil.emulator.plant_params = plant_params.iter().map(|(n, v)| (n.clone(), v.as_f64())).collect();
    }

    Ok(Prepared {
        name: s.display_name(),
        plant_fmu: loaded.plant,
        controller_fmu: loaded.controller,
        plant_params,
        controller_params,
        reference: traj,
        t0: s.start_time,
        step,
        n_samples,
        delay_samples: s.delay_samples,
        window: (start, end),
        range_um: s.metrics.range_um,
        record,
        hil,
    })
}

/// Instantiate, apply parameters (before initialization, as fmpy does) and initialise.
pub fn init_instance(fmu: &Fmu, name: &str, params: &[(String, Value)], t0: f64, t1: f64) -> Result<Instance> {
    let mut inst = fmu.instantiate(name)?;
    inst.setup_experiment(None, t0, Some(t1))?;
    for (n, v) in params {
        let var = fmu.variable(n)?;
        inst.set_value(var.vr, *v).with_context(|| format!("{}: setting {n} = {v:?}", fmu.path().display()))?;
    }
    inst.enter_initialization_mode()?;
    inst.exit_initialization_mode()?;
    Ok(inst)
}

/// The plant FMU plus extra recorded variables, read with each measurement into `out`.
struct TappedPlant<'a> {
    plant: FmuPlant,
    vrs: Vec<u32>,
    tmp: Vec<f64>,
    out: &'a mut [Vec<f64>],
}

impl PlantSim for TappedPlant<'_> {
    fn x(&mut self) -> Result<f64, String> {
        let x = self.plant.x()?;
        if !self.vrs.is_empty() {
            self.plant.instance_mut().get_real(&self.vrs, &mut self.tmp).map_err(|e| e.to_string())?;
            for (col, v) in self.out.iter_mut().zip(&self.tmp) {
                col.push(*v);
            }
        }
        Ok(x)
    }
    fn step(&mut self, t: f64, h: f64, u: f64) -> Result<(), String> {
        self.plant.step(t, h, u)
    }
}

/// A computation delay of d samples between controller and plant: u computed at t_k reaches the
/// plant at t_(k+d) (0 V before the first one arrives: the DAC's output at rest). The
/// diagnostics (e, sigma, ...) are the controller's current ones.
pub struct Delayed<C> {
    pub inner: C,
    ring: Vec<f64>,
    k: usize,
}

impl<C> Delayed<C> {
    pub fn new(inner: C, delay: u32) -> Self {
        Delayed { inner, ring: vec![0.0; delay as usize], k: 0 }
    }
}

impl<C: ControllerStep> ControllerStep for Delayed<C> {
    fn step(&mut self, t: f64, ts: f64, x_ref: f64, dx_ref: f64, x_meas: f64) -> Result<ControllerOutput, String> {
        let mut o = self.inner.step(t, ts, x_ref, dx_ref, x_meas)?;
        if !self.ring.is_empty() {
            let i = self.k % self.ring.len();
            std::mem::swap(&mut self.ring[i], &mut o.u);
            self.k += 1;
        }
        Ok(o)
    }
}

/// What one run produced.
pub struct RunOutput {
    pub name: String,
    pub report: LoopReport,
    /// Recorded plant variables (`plant.<name>`), one value per trace row.
    pub plant_columns: Vec<(String, Vec<f64>)>,
    pub summary: RunSummary,
    pub record: Vec<RecordCol>,
}

/// The figures of a run (metrics.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub name: String,
    pub endpoint: String,
    pub samples: u64,
    pub step_s: f64,
    pub window_start_s: f64,
    pub window_end_s: f64,
    pub window_samples: u64,
    #[serde(flatten)]
    pub metrics: Metrics,
    /// Total variation of the applied u per second over the window (chattering, V/s).
    pub tv_u_v_per_s: f64,
    /// max |sigma| over the window (µm).
    pub sigma_max_um: f64,
    pub stopped: String,
}

/// Options of one run that are not in the scenario.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Install SIGINT/SIGTERM handlers for the run (the command line does; parallel suites do not).
    pub handle_signals: bool,
}

/// Run a prepared scenario through the shared closed loop ([`crate::closed_loop`]).
pub fn run_prepared(p: &Prepared, opts: &RunOptions) -> Result<RunOutput> {
    let t1 = p.t0 + p.n_samples as f64 * p.step;
    let ctrl_inst = init_instance(&p.controller_fmu, "controller", &p.controller_params, p.t0, t1)
        .with_context(|| format!("{}: starting the controller FMU", p.name))?;
    let mut ctrl = Delayed::new(FmuController::new(ctrl_inst)?, p.delay_samples);
    let plant_vars: Vec<String> = p
        .record
        .iter()
        .filter_map(|r| match r {
            RecordCol::Plant(n) => Some(n.clone()),
            RecordCol::Loop(_) => None,
        })
        .collect();
    let mut plant_data: Vec<Vec<f64>> = plant_vars.iter().map(|_| Vec::with_capacity(p.n_samples as usize)).collect();
    let sim = p.hil.plant == PlantKind::Fmu;
    let traj = &p.reference;
    let reference = move |t: f64| traj.eval(t);
    let mut cfg = LoopConfig::from_hil(p.t0, p.step, p.n_samples, &p.hil);
    cfg.handle_signals = opts.handle_signals;
    // A simulated plant needs no safe-state ramp after a clean run.
    cfg.ramp_at_end = !sim;
    let report = {
        let plant_sim: Option<Box<dyn PlantSim + '_>> = if sim {
            let inst = init_instance(&p.plant_fmu, "plant", &p.plant_params, p.t0, t1)
                .with_context(|| format!("{}: starting the plant FMU", p.name))?;
            let vrs = plant_vars.iter().map(|n| Ok(p.plant_fmu.variable(n)?.vr)).collect::<Result<Vec<u32>>>()?;
            Some(Box::new(TappedPlant {
                plant: FmuPlant::new(inst)?,
                tmp: vec![0.0; vrs.len()],
                vrs,
                out: &mut plant_data,
            }))
        } else {
            None
        };
        let mut ep = crate::hil::build_endpoint_from_config(
            &p.hil,
            EndpointContext { plant_sim, emulator_exe: None, n_samples: p.n_samples },
        )?;
        run_closed_loop(ep.as_mut(), &mut ctrl, &reference, &cfg)?
    };
    let summary = summarize(p, &report);
    Ok(RunOutput {
        name: p.name.clone(),
        summary,
        plant_columns: plant_vars.into_iter().zip(plant_data).collect(),
        record: p.record.clone(),
        report,
    })
}

/// Metrics of a trace over the window.
fn summarize(p: &Prepared, r: &LoopReport) -> RunSummary {
    let tr = &r.trace;
    let (a, b) = p.window;
    // A tolerance of a thousandth of a step keeps t_k = start itself in the window.
    let tol = 1e-3 * p.step;
    let idx: Vec<usize> = (0..tr.len()).filter(|&i| tr.time[i] >= a - tol && tr.time[i] <= b + tol).collect();
    let err: Vec<f64> = idx.iter().map(|&i| tr.x_ref[i] - tr.x_meas[i]).collect();
    let u: Vec<f64> = idx.iter().map(|&i| tr.u[i]).collect();
    let sigma_max = idx.iter().map(|&i| tr.sigma[i].abs()).fold(0.0, f64::max);
    RunSummary {
        name: p.name.clone(),
        endpoint: r.endpoint.clone(),
        samples: tr.len() as u64,
        step_s: p.step,
        window_start_s: a,
        window_end_s: b,
        window_samples: idx.len() as u64,
        metrics: metrics(&err, p.range_um),
        tv_u_v_per_s: total_variation_per_s(&u, p.step),
        sigma_max_um: sigma_max,
        stopped: r.stop_reason(),
    }
}

impl RunOutput {
    /// The trace as a recording: `time` first, then the recorded columns.
    pub fn recording(&self) -> Recording {
        let tr = &self.report.trace;
        let cols: Vec<&[f64]> = self
            .record
            .iter()
            .map(|r| match r {
                RecordCol::Loop(i) => loop_column(tr, *i),
                RecordCol::Plant(n) => {
                    self.plant_columns.iter().find(|(m, _)| m == n).map(|(_, v)| v.as_slice()).unwrap_or(&[])
                }
            })
            .collect();
        let names = self.record.iter().map(|r| match r {
            RecordCol::Loop(i) => LOOP_COLUMNS[*i].to_string(),
            RecordCol::Plant(n) => format!("plant.{n}"),
        });
        let mut rec = Recording::new(names.map(|name| Column { name, kind: ColumnKind::Real }).collect());
        rec.reserve_rows(tr.len());
        let mut row = vec![0.0; cols.len()];
        for i in 0..tr.len() {
            for (v, c) in row.iter_mut().zip(&cols) {
                *v = c.get(i).copied().unwrap_or(f64::NAN);
            }
            rec.push_row(tr.time[i], &row);
        }
        rec
    }

    /// Write `dir/trace.csv` and `dir/metrics.json`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        self.recording().write_csv(dir.join("trace.csv"))?;
        let json = serde_json::to_string_pretty(&self.summary)?;
        crate::util::write_atomic(&dir.join("metrics.json"), json.as_bytes())
    }
}

/// A loop column of the trace by its index in [`LOOP_COLUMNS`].
pub fn loop_column(tr: &Trace, i: usize) -> &[f64] {
    match i {
        0 => &tr.x_ref,
        1 => &tr.dx_ref,
        2 => &tr.x_meas,
        3 => &tr.u_ctrl,
        4 => &tr.u,
        5 => &tr.e,
        6 => &tr.sigma,
        7 => &tr.h_hat,
        8 => &tr.u1,
        _ => &tr.u2,
    }
}

/// Load, prepare and run a scenario file (what `harness run` does).
pub fn run_file(path: &Path, plant_args: &PlantArgs) -> Result<RunOutput> {
    let s = Scenario::load(path)?;
    let p = prepare(&s, plant_args, None)?;
    run_prepared(&p, &RunOptions { handle_signals: true })
}
