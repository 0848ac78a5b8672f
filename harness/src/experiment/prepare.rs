//! Preparation: a scenario checked against its FMUs (or its SSP) and the command line, turned into
//! the system the co-simulation core runs and the run's settings ([`Prepared`]).
use std::path::Path;
use std::sync::Arc;

use anyhow::{anyhow, bail, Context, Result};
use piezo_models::trajectory::Trajectory;

use super::scenario::{input_schedules, ReferenceSpec, Scenario, INPUTS_KEY, LOOP_COLUMNS};
use crate::cosim::native::{Reference, ReferenceMemo, Schedule};
use crate::cosim::{ClosedLoopSpec, Component, Connection, Experiment, MetricSpec, RunSpec, Scheme, System, TimeGrid};
use crate::endpoint::PlantEndpoint;
use crate::fmu::{Causality, Fmu, LoadOptions, Value, VarType, Variability};
use crate::hil::{HilConfig, PlantArgs, PlantKind};
use crate::record::{Columns, RecordSpec};

/// Enumeration item names of one variable (from the FMU's TypeDefinitions).
pub fn enumeration_items(fmu: &Fmu, var: &str) -> Vec<(String, i32)> {
    fmu.enumeration_type(var).map(|t| t.items.clone()).unwrap_or_default()
}

/// A TOML value as the FMU parameter `name` needs it. Unknown names (with suggestions), inputs,
/// outputs and wrong types are errors naming the variable, the table and the FMU file.
pub fn parameter_value(fmu: &Fmu, table: &str, name: &str, v: &toml::Value) -> Result<Value> {
    let var = fmu.variable(name).map_err(|e| anyhow!("[{table}] {name}: {e}"))?;
    if var.causality == Causality::Input {
        bail!(
            "[{table}] {name}: `{name}` is an input of {}, driven by the loop during the run, not a parameter",
            fmu.path().display()
        );
    }
    if var.causality != Causality::Parameter {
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
            Value::Integer(fmu.enumeration_value(name, s).map_err(|e| anyhow!("[{table}] {name}: {e}"))?)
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
pub fn set_param(list: &mut Vec<(String, Value)>, name: &str, v: Value) {
    match list.iter_mut().find(|(n, _)| n == name) {
        Some(slot) => slot.1 = v,
        None => list.push((name.to_string(), v)),
    }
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

/// The TrajectoryGenerator FMU's parameters for a scenario reference, when it can express it (a
/// sine, or the complex triangle with its default vertices); `None` otherwise.
pub fn trajectory_params(r: &ReferenceSpec) -> Option<Vec<(&'static str, toml::Value)>> {
    match r {
        ReferenceSpec::Sine { amplitude, frequency_hz, phase, offset } => Some(vec![
            ("kind", "Sine".into()),
            ("amplitude", (*amplitude).into()),
            ("frequency", (*frequency_hz).into()),
            ("phase", (*phase).into()),
            ("offset", (*offset).into()),
        ]),
        ReferenceSpec::Triangle { vertices_um, segment_s } => {
            let d = piezo_models::trajectory::ComplexTriangle::default();
            if vertices_um.as_ref().is_some_and(|v| *v != d.vertices_um) {
                return None;
            }
            Some(vec![("kind", "Triangle".into()), ("segment", segment_s.unwrap_or(d.segment_s).into())])
        }
        _ => None,
    }
}

/// What a TrajectoryGenerator's parameters describe, as a scenario reference (sine and triangle;
/// used for the reference's period, the default metric window).
pub fn reference_of_trajectory_params(params: &[(String, Value)]) -> Option<ReferenceSpec> {
    let get = |n: &str| params.iter().find(|(k, _)| k == n).map(|(_, v)| v.as_f64());
    match get("kind").unwrap_or(1.0) as i64 {
        1 => Some(ReferenceSpec::Sine {
            amplitude: get("amplitude").unwrap_or(18.0),
            frequency_hz: get("frequency").unwrap_or(1.0),
            phase: get("phase").unwrap_or(-std::f64::consts::FRAC_PI_2),
            offset: get("offset").unwrap_or(18.0),
        }),
        2 => Some(ReferenceSpec::Triangle { vertices_um: None, segment_s: get("segment") }),
        _ => None,
    }
}

/// A component of a prepared system.
#[derive(Clone)]
pub enum Part {
    Fmu {
        fmu: Fmu,
        params: Vec<(String, Value)>,
    },
    /// The native reference generator ([`Reference`]).
    Reference(Trajectory),
    /// Driven inputs (`[plant.inputs]`, [`Schedule`]): outputs named `component.input`.
    Inputs(Vec<(String, Trajectory)>),
}

/// The component that drives `[plant.inputs]` and `[controller.inputs]`.
pub const SCHEDULE: &str = "schedule";

/// The longest run whose reference is memoised (24 bytes a step: 48 MB; the tuner's runs are
/// 1.2-16.5 k steps).
pub const MEMO_MAX_STEPS: u64 = 2_000_000;

/// A scenario with its FMUs loaded and everything checked: ready to run (more than once).
#[derive(Clone)]
pub struct Prepared {
    pub name: String,
    /// Components in declaration order (`controller`, `plant` and the reference at least).
    pub parts: Vec<(String, Part)>,
    pub connections: Vec<Connection>,
    /// The component whose outputs `x_ref`, `dx_ref` are the reference.
    pub reference: String,
    /// The reference as a scenario spells it (None: an FMU of an SSP generates it).
    pub reference_spec: Option<ReferenceSpec>,
    pub experiment: Experiment,
    pub scheme: Scheme,
    /// Why the scheme and grid are what they are (for the report).
    pub semantics_from: String,
    pub delay_samples: u32,
    pub window: (f64, f64),
    pub range_um: f64,
    pub record: Columns,
    pub record_every: u64,
    /// `[hil]` with the command line's overrides applied.
    pub hil: HilConfig,
    /// The native reference's samples, shared by the clones ([`Prepared::memoise_reference`]).
    pub reference_memo: Option<Arc<ReferenceMemo>>,
}

/// Put `n` samples of computation delay on the controller.u -> plant.u connection.
fn set_delay(connections: &mut [Connection], n: u32) -> Result<()> {
    if n > 1000 {
        bail!("delay_samples must be at most 1000");
    }
    let c = connections
        .iter_mut()
        .find(|c| c.from == ("controller".to_string(), "u".to_string()) && c.to.0 == "plant")
        .ok_or_else(|| anyhow!("delay_samples needs a connection controller.u -> plant.u"))?;
    c.delay = n;
    Ok(())
}

/// `component.variable` split at the first dot.
fn split_column(c: &str) -> (String, String) {
    let (a, b) = c.split_once('.').expect("component.variable");
    (a.to_string(), b.to_string())
}

/// The columns a loop alias stands for (see the scenario schema).
fn alias(name: &str, reference: &str) -> Option<(String, String)> {
    let (c, v) = match name {
        "x_ref" | "dx_ref" => (reference, name),
        "x_meas" => ("plant", "x"),
        "u_ctrl" => ("controller", "u"),
        "u" => ("plant", "u"),
        "e" | "sigma" | "h_hat" | "u1" | "u2" | "phi_hat" => ("controller", name),
        _ => return None,
    };
    Some((c.to_string(), v.to_string()))
}

impl Prepared {
    /// The FMU of a component, if it is one.
    pub fn fmu(&self, component: &str) -> Option<&Fmu> {
        self.parts.iter().find(|(n, _)| n == component).and_then(|(_, p)| match p {
            Part::Fmu { fmu, .. } => Some(fmu),
            _ => None,
        })
    }

    pub fn plant_fmu(&self) -> &Fmu {
        self.fmu("plant").expect("prepare checks the plant is an FMU")
    }
    pub fn controller_fmu(&self) -> &Fmu {
        self.fmu("controller").expect("prepare checks the controller is an FMU")
    }

    /// The parameter list of an FMU component.
    pub fn params(&self, component: &str) -> &[(String, Value)] {
        self.parts
            .iter()
            .find(|(n, _)| n == component)
            .map(|(_, p)| match p {
                Part::Fmu { params, .. } => params.as_slice(),
                _ => &[],
            })
            .unwrap_or(&[])
    }

    /// Set one parameter of an FMU component from a TOML value (checked against the FMU).
    pub fn set_parameter(&mut self, component: &str, name: &str, v: &toml::Value) -> Result<()> {
        let (_, part) =
            self.parts.iter_mut().find(|(n, _)| n == component).ok_or_else(|| anyhow!("no component `{component}`"))?;
        let Part::Fmu { fmu, params } = part else { bail!("component `{component}` is not an FMU") };
        let val = parameter_value(fmu, component, name, v)?;
        set_param(params, name, val);
        Ok(())
    }

    /// The computation delay (samples) on the controller.u -> plant.u connection.
    pub fn set_delay_samples(&mut self, n: u32) -> Result<()> {
        set_delay(&mut self.connections, n)?;
        self.delay_samples = n;
        Ok(())
    }

    /// Compute the native reference's samples once, for a scenario run many times (tuning,
    /// robust studies): the runs give the same bits (a sample is used only at its own time, and
    /// only by the trajectory it was computed for).
    pub fn memoise_reference(&mut self) -> Result<()> {
        let steps = self.experiment.steps().map_err(|e| anyhow!(e))?;
        if steps > MEMO_MAX_STEPS {
            // A long run keeps eval: its table would cost more memory than its sin/cos cost time.
            self.reference_memo = None;
            return Ok(());
        }
        self.reference_memo = self.parts.iter().find_map(|(_, part)| match part {
            Part::Reference(t) => Some(Arc::new(ReferenceMemo::new(t, &self.experiment, steps))),
            _ => None,
        });
        Ok(())
    }

    /// The system to run: the parts, with the plant replaced by `endpoint` when given (HIL).
    pub fn system(&self, endpoint: Option<Box<dyn PlantEndpoint>>) -> System {
        let mut endpoint = endpoint;
        let components = self
            .parts
            .iter()
            .map(|(name, part)| {
                if name == "plant" {
                    if let Some(ep) = endpoint.take() {
                        return Component::endpoint(name, ep);
                    }
                }
                match part {
                    Part::Fmu { fmu, params } => Component::fmu(name, fmu.clone(), params.clone()),
                    Part::Reference(t) => Component::native(
                        name,
                        Box::new(match &self.reference_memo {
                            Some(m) if m.is_for(t) => Reference::memoised(m.clone()),
                            _ => Reference::new(t.clone()),
                        }),
                    ),
                    Part::Inputs(sig) => Component::native(name, Box::new(Schedule::new(sig.clone()))),
                }
            })
            .collect();
        System { components, connections: self.connections.clone() }
    }

    /// The run's settings with this recording (the closed-loop hooks, metrics, real time).
    pub fn run_spec(&self, record: RecordSpec) -> RunSpec {
        let has_sigma = self.controller_fmu().variable("sigma").is_ok();
        let has_truth = self.hil.plant == PlantKind::Fmu
            && self.fmu("plant").is_some_and(|f| f.variable("x_true").is_ok_and(|v| v.causality == Causality::Output));
        let mut cl = ClosedLoopSpec::standard(self.hil.safety.clone());
        cl.metrics = Some(MetricSpec {
            reference: (self.reference.clone(), "x_ref".into()),
            measured: ("plant".into(), "x".into()),
            sigma: has_sigma.then(|| ("controller".into(), "sigma".into())),
            window: self.window,
            range_um: self.range_um,
            truth: has_truth.then(|| ("plant".into(), "x_true".into())),
            band_hz: super::metrics::band_hz(self.reference_spec.as_ref()),
        });
        cl.ramp_at_end = self.hil.plant != PlantKind::Fmu;
        let mut spec = RunSpec::new(self.experiment, record);
        spec.scheme = self.scheme;
        spec.closed_loop = Some(cl);
        spec.rt = self.hil.rt.clone();
        spec
    }

    /// The trace's recording settings: the scenario's columns to `csv` (and/or in memory).
    pub fn record_spec(&self, csv: Option<&Path>, memory: bool) -> RecordSpec {
        RecordSpec {
            columns: self.record.clone(),
            every: self.record_every,
            csv: csv.map(Path::to_path_buf),
            memory,
            memory_limit_bytes: crate::record::DEFAULT_MEMORY_LIMIT,
        }
    }
}

/// Check a scenario against its FMUs and the command line, loading the FMUs (or using `fmus`).
/// The phases, in the order their errors are reported: the components and their wiring, the
/// parameters, the driven inputs, the plant's stability, the reference, the time grid, the metric
/// window, the recorded columns, the plant endpoint.
pub fn prepare(s: &Scenario, plant_args: &PlantArgs, fmus: Option<&LoadedFmus>) -> Result<Prepared> {
    let ctx = |what: &str| format!("scenario {}: {what}", s.origin);
    let mut src = match (&s.fmu.ssp, fmus) {
        (Some(_), Some(_)) => bail!("{}", ctx("[fmu] ssp cannot be combined with preloaded FMUs")),
        (Some(ssp), None) => from_ssp(s, ssp)?,
        (None, f) => from_fmus(s, f)?,
    };
    if let Some(sc) = s.scheme {
        src.scheme = sc;
        src.semantics_from = "the scenario".into();
    }
    if let Some(g) = s.time_grid {
        src.grid = g;
        src.semantics_from = "the scenario".into();
    }
    if s.delay_samples > 0 {
        set_delay(&mut src.connections, s.delay_samples).map_err(|e| anyhow!("{}", ctx(&e.to_string())))?;
    }
    let part_fmu = |n: &str| -> Result<Fmu> {
        match src.parts.iter().find(|(m, _)| m == n) {
            Some((_, Part::Fmu { fmu, .. })) => Ok(fmu.clone()),
            _ => bail!("{}", ctx(&format!("component `{n}` is not an FMU"))),
        }
    };
    let (plant_fmu, controller_fmu) = (part_fmu("plant")?, part_fmu("controller")?);
    apply_parameters(s, &mut src.parts, &plant_fmu, &controller_fmu)?;
    let driven = driven_inputs(s, &mut src, &plant_fmu, &controller_fmu)?;
    check_plant_stable(s, &src.parts, &plant_fmu)?;
    let reference_spec = native_reference(s, &mut src)?;
    let (experiment, t_end, duration) = time_grid(s, &src)?;
    let step = experiment.step;
    // The reference as a scenario spells it, or what the SSP's trajectory FMU's parameters describe.
    let reference_described = reference_spec.clone().or_else(|| {
        src.parts.iter().find(|(n, _)| *n == src.reference_name).and_then(|(_, p)| match p {
            Part::Fmu { params, .. } => reference_of_trajectory_params(params),
            _ => None,
        })
    });
    if let Some(ReferenceSpec::Sine { frequency_hz, .. }) = &reference_described {
        let nyquist = 0.5 / step;
        if *frequency_hz >= nyquist {
            bail!(
                "{}",
                ctx(&format!(
                    "[reference] frequency_hz = {frequency_hz} Hz is not below the Nyquist frequency {nyquist} Hz of \
                     steps of {step} s: the sampled reference would alias"
                ))
            );
        }
    }
    let window = metric_window(s, &experiment, t_end, duration, reference_described.as_ref())?;
    let record = record_columns(s, &src, &driven)?;
    let record_every = s.record_every.unwrap_or(1);
    if record_every == 0 {
        bail!("{}", ctx("record_every must be at least 1"));
    }
    let hil = plant_endpoint(s, plant_args, &src.parts, &plant_fmu, &driven, &record)?;
    Ok(Prepared {
        name: s.display_name(),
        parts: src.parts,
        connections: src.connections,
        reference: src.reference_name,
        reference_spec,
        experiment,
        scheme: src.scheme,
        semantics_from: src.semantics_from,
        delay_samples: s.delay_samples,
        window,
        range_um: s.metrics.range_um,
        record,
        record_every,
        hil,
        reference_memo: None,
    })
}

/// What a scenario's `[fmu]` gives: the components and their wiring, and what an SSP says about
/// the run (the scenario's own settings win over it).
struct Sources {
    parts: Vec<(String, Part)>,
    connections: Vec<Connection>,
    reference_name: String,
    /// An SSP's `trajectory` component generates the reference.
    has_reference: bool,
    duration: Option<f64>,
    step: f64,
    start_time: f64,
    scheme: Scheme,
    grid: TimeGrid,
    semantics_from: String,
}

impl Sources {
    fn of_scenario(s: &Scenario, parts: Vec<(String, Part)>, connections: Vec<Connection>) -> Sources {
        Sources {
            parts,
            connections,
            reference_name: "reference".into(),
            has_reference: false,
            duration: s.duration,
            step: s.step.unwrap_or(super::scenario::DEFAULT_STEP),
            start_time: s.start_time,
            scheme: Scheme::default(),
            grid: TimeGrid::default(),
            semantics_from: "the defaults".into(),
        }
    }
}

/// `[fmu] ssp`: the SSP's components (named `plant`, `controller` and optionally `trajectory`),
/// connections, time and run semantics.
fn from_ssp(s: &Scenario, ssp: &Path) -> Result<Sources> {
    let origin = &s.origin;
    let ctx = |what: &str| format!("scenario {origin}: {what}");
    if s.fmu.plant.is_some() || s.fmu.controller.is_some() {
        bail!("{}", ctx("[fmu] gives both `ssp` and FMU paths: use one or the other"));
    }
    let path = s.resolve(ssp);
    // The SSP's errors name it: the scenario is named only when it is another file.
    let pkg = crate::ssp::SspPackage::open(&path, &LoadOptions::default()).map_err(|e| {
        let e = anyhow::Error::new(e);
        if path.display().to_string() == *origin {
            e
        } else {
            e.context(ctx("[fmu] ssp"))
        }
    })?;
    for role in ["plant", "controller"] {
        if !pkg.ssd.components.iter().any(|c| c.name == role) {
            bail!(
                "{}: the SSP needs components named `plant` and `controller`; it has {}",
                path.display(),
                pkg.ssd.components.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", ")
            );
        }
    }
    let mut parts = Vec::new();
    let o = LoadOptions::default();
    for c in &pkg.ssd.components {
        let fmu = Fmu::load(pkg.fmu_path(c)?, &o).with_context(|| ctx(&format!("loading the SSP's {}", c.name)))?;
        parts.push((c.name.clone(), Part::Fmu { fmu, params: c.parameters.clone() }));
    }
    let mut src = Sources::of_scenario(s, parts, pkg.ssd.connections.clone());
    if pkg.ssd.components.iter().any(|c| c.name == "trajectory") {
        src.reference_name = "trajectory".into();
        src.has_reference = true;
    }
    if src.duration.is_none() {
        src.duration = pkg.ssd.stop_time.map(|t1| t1 - pkg.ssd.start_time.unwrap_or(0.0));
    }
    if let Some(t0) = pkg.ssd.start_time {
        if s.start_time == 0.0 {
            src.start_time = t0;
        }
    }
    // As with duration and scheme, the scenario's own step wins over the SSP's.
    if let (None, Some(h)) = (s.step, pkg.ssd.step_size) {
        src.step = h;
    }
    let (sc, g, why) = pkg.ssd.run_semantics();
    (src.scheme, src.grid, src.semantics_from) = (sc, g, why.to_string());
    Ok(src)
}

/// The plant and controller FMUs (the scenario's, the preloaded ones, or the packaged ones) in the
/// paper's loop.
fn from_fmus(s: &Scenario, fmus: Option<&LoadedFmus>) -> Result<Sources> {
    let loaded = match fmus {
        Some(f) => f.clone(),
        None => {
            let dir = crate::util::default_fmu_dir();
            let p = s.fmu.plant.as_ref().map(|p| s.resolve(p)).unwrap_or_else(|| dir.join("PiezoStage.fmu"));
            let c = s.fmu.controller.as_ref().map(|p| s.resolve(p)).unwrap_or_else(|| dir.join("StageController.fmu"));
            LoadedFmus::load(&p, &c).with_context(|| format!("scenario {}: loading the FMUs", s.origin))?
        }
    };
    // Gauss-Seidel order controller, plant, reference: the controller samples x(t_k) and
    // x_ref(t_k) and the plant gets its u over the same step (crate::cosim).
    let parts = vec![
        ("controller".into(), Part::Fmu { fmu: loaded.controller, params: Vec::new() }),
        ("plant".into(), Part::Fmu { fmu: loaded.plant, params: Vec::new() }),
    ];
    Ok(Sources::of_scenario(s, parts, crate::cosim::loop_connections("reference")))
}

/// The parameters, in the order later ones override earlier ones: the params file, the payload,
/// the controller parameters file, the `[plant]` and `[controller]` tables.
fn apply_parameters(s: &Scenario, parts: &mut [(String, Part)], plant_fmu: &Fmu, controller_fmu: &Fmu) -> Result<()> {
    let ctx = |what: &str| format!("scenario {}: {what}", s.origin);
    let set = |parts: &mut [(String, Part)], comp: &str, n: &str, v: Value| {
        if let Some((_, Part::Fmu { params, .. })) = parts.iter_mut().find(|(m, _)| m == comp) {
            set_param(params, n, v);
        }
    };
    if let Some(pf) = &s.params {
        let path = s.resolve(pf);
        let sp = crate::params::StageParams::load(&path).with_context(|| ctx("params"))?;
        for (n, v) in parse_overrides_text(&sp.duhem.overrides_text()) {
            for (fmu, table) in [(plant_fmu, "plant"), (controller_fmu, "controller")] {
                let val = parameter_value(fmu, table, &n, &toml::Value::Float(v))
                    .with_context(|| ctx(&format!("params {} sets `{n}`", path.display())))?;
                set(parts, table, &n, val);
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
        let v = parameter_value(plant_fmu, "plant", "m_load", &toml::Value::Float(s.payload_g * 1e-3))
            .with_context(|| ctx("payload_g"))?;
        set(parts, "plant", "m_load", v);
    }
    if let Some(cp) = &s.controller_params {
        let path = s.resolve(cp);
        let t = crate::experiment::tune::read_controller_params(&path).with_context(|| ctx("controller_params"))?;
        for (n, v) in &t {
            let val = parameter_value(controller_fmu, "controller", n, v)
                .with_context(|| ctx(&format!("controller_params {}", path.display())))?;
            set(parts, "controller", n, val);
        }
    }
    for (table, fmu, tab) in [("plant", plant_fmu, &s.plant), ("controller", controller_fmu, &s.controller)] {
        for (n, v) in tab.iter().filter(|(n, _)| *n != INPUTS_KEY) {
            let val =
                parameter_value(fmu, table, n, v).with_context(|| ctx(&format!("in {}", fmu.path().display())))?;
            set(parts, table, n, val);
        }
    }
    Ok(())
}

/// Driven inputs: one schedule component feeding each named input (or tunable parameter);
/// (`component.input`, its trajectory) for each.
fn driven_inputs(
    s: &Scenario,
    src: &mut Sources,
    plant_fmu: &Fmu,
    controller_fmu: &Fmu,
) -> Result<Vec<(String, Trajectory)>> {
    let ctx = |what: &str| format!("scenario {}: {what}", s.origin);
    let mut driven = Vec::new();
    for (table, fmu, tab) in [("plant", plant_fmu, &s.plant), ("controller", controller_fmu, &s.controller)] {
        for (n, traj) in input_schedules(tab, table, &s.base_dir).map_err(|e| anyhow!("{}", ctx(&e.to_string())))? {
            let what = format!("[{table}.{INPUTS_KEY}] {n}");
            let v = fmu.variable(&n).map_err(|e| anyhow!("{}", ctx(&format!("{what}: {e}"))))?;
            let tunable = v.causality == Causality::Parameter && v.variability == Variability::Tunable;
            if v.ty != VarType::Real || !(v.causality == Causality::Input || tunable) {
                bail!(
                    "{}",
                    ctx(&format!(
                        "{what}: `{n}` of {} is a {:?} {:?} {}; only Real inputs and tunable parameters can be driven",
                        fmu.path().display(),
                        v.variability,
                        v.causality,
                        v.ty
                    ))
                );
            }
            if let Some(c) = src.connections.iter().find(|c| c.to.0 == table && c.to.1 == n) {
                bail!("{}", ctx(&format!("{what}: {table}.{n} is already driven by {}.{}", c.from.0, c.from.1)));
            }
            if table == "plant" && n == "m_load" && (s.payload_g != 0.0 || s.plant.contains_key("m_load")) {
                bail!("{}", ctx(&format!("{what}: the payload is also given by payload_g or [plant] m_load: use one")));
            }
            let name = format!("{table}.{n}");
            src.connections.push(Connection::new(SCHEDULE, &name, table, &n));
            driven.push((name, traj));
        }
    }
    if !driven.is_empty() {
        if src.parts.iter().any(|(m, _)| m == SCHEDULE) {
            bail!("{}", ctx(&format!("a component is named `{SCHEDULE}`, the name driven inputs need")));
        }
        src.parts.push((SCHEDULE.into(), Part::Inputs(driven.clone())));
    }
    Ok(driven)
}

/// The plant's a0 as it will run (the tables, params, or the FMU's default) must be stable unless
/// the scenario allows otherwise.
fn check_plant_stable(s: &Scenario, parts: &[(String, Part)], plant_fmu: &Fmu) -> Result<()> {
    let a0 = parts
        .iter()
        .find(|(n, _)| n == "plant")
        .and_then(|(_, p)| match p {
            Part::Fmu { params, .. } => params.iter().find(|(n, _)| n == "a0").map(|(_, v)| v.as_f64()),
            _ => None,
        })
        .or_else(|| plant_fmu.variable("a0").ok().and_then(|v| v.start).map(|v| v.as_f64()));
    if let (Some(a0), false) = (a0, s.allow_unstable) {
        let what = format!("scenario {}: the plant", s.origin);
        crate::params::check_stable(a0, &what, "set allow_unstable = true in the scenario")?;
    }
    Ok(())
}

/// The reference: the scenario's (native), the SSP's trajectory FMU, or the paper's 1 Hz sine;
/// the native one takes the reference component's place.
fn native_reference(s: &Scenario, src: &mut Sources) -> Result<Option<ReferenceSpec>> {
    let reference_spec = match (&s.reference, src.has_reference) {
        (Some(r), _) => Some(r.clone()),
        (None, true) => None,
        (None, false) => Some(ReferenceSpec::paper_sine(1.0)),
    };
    if let Some(r) = &reference_spec {
        let traj = r.to_trajectory(&s.base_dir).with_context(|| format!("scenario {}: reference", s.origin))?;
        match src.parts.iter_mut().find(|(n, _)| *n == src.reference_name) {
            Some(slot) => slot.1 = Part::Reference(traj),
            None => src.parts.push((src.reference_name.clone(), Part::Reference(traj))),
        }
    }
    Ok(reference_spec)
}

/// The run's time grid, checked: (the experiment, the time of its last communication point, the
/// duration).
fn time_grid(s: &Scenario, src: &Sources) -> Result<(Experiment, f64, f64)> {
    let ctx = |what: &str| format!("scenario {}: {what}", s.origin);
    let (step, start_time) = (src.step, src.start_time);
    let duration = src.duration.ok_or_else(|| anyhow!("{}", ctx("`duration` is missing")))?;
    if !(duration.is_finite() && duration > 0.0) {
        bail!("{}", ctx(&format!("duration must be > 0 s, got {duration}")));
    }
    if !(step.is_finite() && step > 0.0 && step <= duration) {
        bail!("{}", ctx(&format!("step must be in (0, duration], got {step}")));
    }
    if !start_time.is_finite() {
        bail!("{}", ctx("start_time must be finite"));
    }
    // Distinct time stamps: t0 + k h must move at every step (checked first: at such a start
    // time the duration itself rounds away).
    if start_time + step == start_time || (start_time + duration) - step == start_time + duration {
        bail!(
            "{}",
            ctx(&format!("start_time {start_time} s is too large for steps of {step} s: time stamps would repeat"))
        );
    }
    let mut experiment = Experiment::new(start_time, start_time + duration, step);
    experiment.grid = src.grid;
    let n_steps = experiment.steps().map_err(|e| anyhow!("{}", ctx(&e)))?;
    if n_steps == 0 {
        bail!("{}", ctx(&format!("duration {duration} s is shorter than one step of {step} s")));
    }
    if let Some(reached) = experiment.short_of_stop(n_steps) {
        bail!(
            "{}",
            ctx(&format!(
                "duration {duration} s is not a multiple of the step {step} s ({:.4} steps): the last whole step \
                 ends at t = {reached} s. Give a duration that is a multiple of the step, or time_grid = \"accumulate\" \
                 (a last, shorter step)",
                duration / step
            ))
        );
    }
    let t_end = match src.grid {
        TimeGrid::Exact => experiment.exact_time(n_steps),
        TimeGrid::Accumulate => experiment.stop_time,
    };
    Ok((experiment, t_end, duration))
}

/// The metric window: the scenario's, or from one period of the reference to the end.
fn metric_window(
    s: &Scenario,
    exp: &Experiment,
    t_end: f64,
    duration: f64,
    reference: Option<&ReferenceSpec>,
) -> Result<(f64, f64)> {
    let ctx = |what: &str| format!("scenario {}: {what}", s.origin);
    let (start_time, step) = (exp.start_time, exp.step);
    let period = reference.and_then(|r| r.period());
    let start = s.metrics.start.unwrap_or(match period {
        Some(p) if p < duration => start_time + p,
        _ => start_time,
    });
    let end = s.metrics.end.unwrap_or(t_end);
    let slack = 1e-9 * t_end.abs().max(step);
    if !(start.is_finite() && end.is_finite() && start < end) {
        bail!("{}", ctx(&format!("metric window [{start}, {end}] s is empty or not finite")));
    }
    if start < start_time - slack || end > t_end + slack {
        bail!(
            "{}",
            ctx(&format!("metric window [{start}, {end}] s lies partly outside the run [{start_time}, {t_end}] s"))
        );
    }
    if !(s.metrics.range_um.is_finite() && s.metrics.range_um > 0.0) {
        bail!("{}", ctx(&format!("[metrics] range_um must be > 0, got {}", s.metrics.range_um)));
    }
    Ok((start, end))
}

/// The recorded columns: the scenario's list (loop aliases, `component.variable`, or "*"), or
/// every loop column the components have and the driven inputs.
fn record_columns(s: &Scenario, src: &Sources, driven: &[(String, Trajectory)]) -> Result<Columns> {
    let ctx = |what: &str| format!("scenario {}: {what}", s.origin);
    let (parts, reference_name) = (&src.parts, &src.reference_name);
    Ok(match &s.record {
        None if s.fmu.ssp.is_some() && s.reference.is_none() && src.has_reference => Columns::InputsAndOutputs,
        // Every loop column the components have (a third-party controller may lack sigma or
        // phi_hat), then the driven inputs.
        None => Columns::List(
            LOOP_COLUMNS
                .iter()
                .map(|c| (c.to_string(), alias(c, reference_name).expect("alias")))
                .filter(|(_, (c, v))| match parts.iter().find(|(m, _)| m == c) {
                    Some((_, Part::Fmu { fmu, .. })) => fmu.variable(v).is_ok(),
                    _ => true,
                })
                .chain(driven.iter().map(|(src, _)| (src.clone(), split_column(src))))
                .collect(),
        ),
        Some(list) if list.iter().any(|c| c == "*") => {
            if list.len() > 1 {
                bail!("{}", ctx("record: \"*\" (every input and output) cannot be combined with other columns"));
            }
            Columns::InputsAndOutputs
        }
        Some(list) => {
            let mut cols = Vec::new();
            let mut seen = std::collections::HashSet::new();
            for n in list {
                if n == "time" {
                    continue; // always the first column
                }
                if !seen.insert(n.clone()) {
                    bail!("{}", ctx(&format!("record: column `{n}` is listed twice")));
                }
                let var = record_column(s, parts, reference_name, n)?;
                cols.push((n.clone(), var));
            }
            Columns::List(cols)
        }
    })
}

/// One listed column: what it reads, checked against the component's FMU.
fn record_column(s: &Scenario, parts: &[(String, Part)], reference_name: &str, n: &str) -> Result<(String, String)> {
    let ctx = |what: &str| format!("scenario {}: {what}", s.origin);
    let var = match alias(n, reference_name) {
        Some(v) => v,
        None => match n.split_once('.') {
            Some((c, v)) if parts.iter().any(|(m, _)| m == c) => (c.to_string(), v.to_string()),
            _ => bail!(
                "{}",
                ctx(&format!(
                    "record: unknown column `{n}` (expected one of {}, component.variable with a component of {}, or \"*\")",
                    LOOP_COLUMNS.join(", "),
                    parts.iter().map(|(m, _)| m.as_str()).collect::<Vec<_>>().join(", ")
                ))
            ),
        },
    };
    if let Some(fmu) = parts.iter().find(|(m, _)| *m == var.0).and_then(|(_, p)| match p {
        Part::Fmu { fmu, .. } => Some(fmu),
        _ => None,
    }) {
        let v = fmu.variable(&var.1).map_err(|e| anyhow!("{}", ctx(&format!("record `{n}`: {e}"))))?;
        let tunable = v.causality == Causality::Parameter && v.variability == Variability::Tunable;
        if !(matches!(v.causality, Causality::Input | Causality::Output) || tunable) {
            bail!(
                "{}",
                ctx(&format!(
                    "record `{n}`: `{}` is a {:?}, not an input, output or tunable parameter",
                    v.name, v.causality
                ))
            );
        }
    }
    Ok(var)
}

/// `[hil]` with the command line applied, checked against what a DAQ plant has (only u and x);
/// an emulated card runs the scenario's plant FMU with its parameters.
fn plant_endpoint(
    s: &Scenario,
    plant_args: &PlantArgs,
    parts: &[(String, Part)],
    plant_fmu: &Fmu,
    driven: &[(String, Trajectory)],
    record: &Columns,
) -> Result<HilConfig> {
    let ctx = |what: &str| format!("scenario {}: {what}", s.origin);
    let mut hil = plant_args.apply(&s.hil).with_context(|| ctx("[hil] / --plant"))?;
    if hil.plant != PlantKind::Fmu {
        if let Some((src, _)) = driven.iter().find(|(src, _)| src.starts_with("plant.")) {
            bail!(
                "{}",
                ctx(&format!(
                    "[plant.{INPUTS_KEY}] drives {src}, but with --plant {:?} the plant is a DAQ with only u and x",
                    hil.plant
                ))
            );
        }
        if let Columns::List(cols) = record {
            if let Some((n, _)) = cols.iter().find(|(_, (c, v))| c == "plant" && !matches!(v.as_str(), "u" | "x")) {
                bail!("{}", ctx(&format!("record `{n}`: only plant.u and plant.x exist with --plant {:?}", hil.plant)));
            }
        }
    }
    if hil.plant == PlantKind::Emulated && hil.emulator.plant_fmu.is_none() {
        hil.emulator.plant_fmu = Some(plant_fmu.path().to_path_buf());
    }
    if hil.plant == PlantKind::Emulated && hil.emulator.plant_params.is_empty() {
        // The emulator runs the same stage: the scenario's plant parameters travel with it.
        let params = parts.iter().find(|(n, _)| n == "plant").map(|(_, p)| match p {
            Part::Fmu { params, .. } => params.clone(),
            _ => Vec::new(),
        });
        hil.emulator.plant_params = params.unwrap_or_default().iter().map(|(n, v)| (n.clone(), v.as_f64())).collect();
    }
    Ok(hil)
}
