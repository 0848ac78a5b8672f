//! Planning (names to buffer slots, the order, the hooks) and the loop of [`super`]: the one place
//! a run is initialised and stepped.
use std::collections::HashMap;

use crate::endpoint::{PlantFault, StartInfo};
use crate::fmu::{Causality, FmuError, VarType, Variable};
use crate::record::{Column, ColumnKind, Columns, RecordError, RecordOutput, Recorder};
use crate::runtime::rt::RtGuard;
use crate::runtime::safety::{SafetyConfig, SignalGuard, StuckMonitor};

use super::hooks::{safe_ramp, LoopMetrics, MetricsAcc, Pacer, SafeStateLog, TimingReport};
use super::slave::{CallFailure, EndpointSlave, FmuIo, FmuSlave, HostSlave, NativeSlave, Slave};
use super::{Component, End, RunSpec, Scheme, System, Unit, VarRef};

/// Why a run could not start (a run that started ends in a [`Report`], faults included).
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    #[error("{0}")]
    Config(String),
    #[error("component '{component}': {source}")]
    Setup { component: String, source: Box<FmuError> },
    #[error("component '{component}': {call} failed during initialisation: {message}")]
    Init { component: String, call: &'static str, message: String },
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// Everything a run produced.
#[derive(Debug)]
pub struct Report {
    pub end: End,
    /// Steps completed, of `planned_steps`.
    pub steps: u64,
    pub planned_steps: u64,
    /// Time of the last complete communication point.
    pub t_last: f64,
    /// The recorded columns (without time) and where the rows went.
    pub columns: Vec<Column>,
    pub record: RecordOutput,
    pub metrics: Option<LoopMetrics>,
    pub timing: TimingReport,
    /// The plant endpoint's safe-state ramp, when one ran.
    pub safe_state: Option<SafeStateLog>,
    /// The plant endpoint ("plant FMU" when the plant is a simulation).
    pub endpoint: String,
    /// The plant is an endpoint (a DAQ card, emulated or real), not a simulation.
    pub hardware_plant: bool,
    pub endpoint_stats: Vec<(String, u64)>,
    /// Component names in execution order.
    pub order: Vec<String>,
    /// Planning notes (an algebraic loop broken by declaration order) and terminate problems.
    pub warnings: Vec<String>,
    /// Seconds spent stepping (from the first step to the last row).
    pub loop_s: f64,
    /// The last value of every Real output the loop read, by (component, variable).
    pub final_outputs: Vec<((String, String), f64)>,
}

impl Report {
    /// What a run that stopped early kept, for the one line a command prints: the complete rows
    /// and the file they are in.
    pub fn kept(&self) -> String {
        match &self.record.file {
            Some(f) if self.record.rows == 0 => {
                format!("no complete row was recorded ({} holds the header only)", f.display())
            }
            Some(f) => format!("kept {} in {}", self.kept_rows(), f.display()),
            None if self.record.rows == 0 => "no complete row was recorded".into(),
            None => format!("kept {}", self.kept_rows()),
        }
    }

    /// `N complete rows up to t = T s` (`no complete row`).
    pub fn kept_rows(&self) -> String {
        match self.record.rows {
            0 => "no complete row".into(),
            1 => format!("1 complete row (t = {} s)", super::fmt_time(self.t_last)),
            n => format!("{n} complete rows up to t = {} s", super::fmt_time(self.t_last)),
        }
    }

    /// The last value of a Real output the loop read.
    pub fn final_value(&self, component: &str, variable: &str) -> Option<f64> {
        self.final_outputs.iter().find(|((c, v), _)| c == component && v == variable).map(|(_, x)| *x)
    }
}

/// A port of a component, as the planner sees it.
#[derive(Debug, Clone)]
struct Port {
    name: String,
    /// FMU value reference, or the port's index for natives and endpoints.
    key: u32,
    ty: VarType,
    causality: Causality,
    /// An output without direct feedthrough (`dependencies=""`); natives and endpoints have none.
    no_feedthrough: bool,
    /// FMU variable (start values, constants).
    var: Option<Variable>,
    /// Native input start.
    start: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Buf {
    Real,
    Int,
    Bool,
}

fn buf_of(ty: VarType) -> Option<Buf> {
    match ty {
        VarType::Real => Some(Buf::Real),
        VarType::Integer | VarType::Enumeration => Some(Buf::Int),
        VarType::Boolean => Some(Buf::Bool),
        VarType::String => None,
    }
}

/// Where a recorded or monitored value is read from.
#[derive(Debug, Clone, Copy)]
enum Src {
    OutReal(usize),
    OutInt(usize),
    OutBool(usize),
    InReal(usize, usize),
    InInt(usize, usize),
    InBool(usize, usize),
    Const(f64),
}

/// A delay line of d samples (a ring; no allocation in the loop).
#[derive(Debug, Clone)]
struct DelayLine {
    ring: Vec<f64>,
    i: usize,
}

impl DelayLine {
    #[inline]
    fn push(&mut self, v: f64) -> f64 {
        let out = std::mem::replace(&mut self.ring[self.i], v);
        self.i += 1;
        if self.i == self.ring.len() {
            self.i = 0;
        }
        out
    }
}

/// A hook on a Real input: delay, then the actuation limit (clamp and slew around the last value).
#[derive(Debug, Clone)]
struct Hook {
    j: usize,
    delay: Option<DelayLine>,
    limit: bool,
    prev: f64,
}

/// One component's exchange plan and buffers.
#[derive(Debug, Default)]
struct Io {
    in_real: Vec<f64>,
    /// Index into the shared output buffer, or `KEEP` (an unconnected native input).
    in_real_src: Vec<usize>,
    in_int: Vec<i32>,
    in_int_src: Vec<usize>,
    in_bool: Vec<i32>,
    in_bool_src: Vec<usize>,
    out_real: (usize, usize),
    out_int: (usize, usize),
    out_bool: (usize, usize),
    hooks: Vec<Hook>,
    /// Gauss-Seidel: a later component reads an output in the same step.
    read_after: bool,
    /// Anything to set at all.
    has_inputs: bool,
    /// Only Real inputs and outputs, every input connected, no hooks: the fast path.
    plain: bool,
    /// The plain path's inputs are the output slots s, s+1, ... in order: set straight from the
    /// buffer, with no gather (a single input always is).
    in_real_run: Option<usize>,
}

const KEEP: usize = usize::MAX;

struct Plan {
    names: Vec<String>,
    slaves: Vec<Slave>,
    io: Vec<Io>,
    order: Vec<usize>,
    real: Vec<f64>,
    int: Vec<i32>,
    boolean: Vec<i32>,
    columns: Vec<Column>,
    col_src: Vec<Src>,
    /// Unconnected FMU inputs that are recorded: read once after initialisation.
    constants: Vec<(usize, usize, Variable)>,
    /// (component, variable) of each Real output slot.
    real_names: Vec<(String, String)>,
    warnings: Vec<String>,
    /// Closed loop: the plant component, its measurement slot and actuation input.
    plant: Option<usize>,
    controller: Option<usize>,
    measurement: Option<usize>,
    actuation: Option<(usize, usize)>,
    metric_src: Option<MetricSrc>,
}

/// Where the metrics hook reads its values (the closed loop's metric spec, resolved).
#[derive(Debug, Clone, Copy)]
struct MetricSrc {
    reference: Src,
    measured: Src,
    u: Src,
    sigma: Option<Src>,
    truth: Option<Src>,
}

fn config_error(msg: String) -> CoreError {
    CoreError::Config(msg)
}

/// A tunable parameter: it may change between steps (FMI 2.0 section 2.2.7), so it can be driven
/// and recorded like an input.
fn is_tunable(p: &Port) -> bool {
    p.causality == Causality::Parameter
        && p.var.as_ref().is_some_and(|v| v.variability == crate::fmu::Variability::Tunable)
}

fn ports_of(unit: &Unit) -> Vec<Port> {
    match unit {
        Unit::Fmu { fmu, .. } => fmu
            .variables()
            .iter()
            .map(|v| Port {
                name: v.name.clone(),
                key: v.vr,
                ty: v.ty,
                causality: v.causality,
                no_feedthrough: v.has_no_feedthrough(),
                var: Some(v.clone()),
                start: 0.0,
            })
            .collect(),
        Unit::Native(m) => m
            .ports()
            .into_iter()
            .enumerate()
            .map(|(i, p)| Port {
                name: p.name.to_string(),
                key: i as u32,
                ty: VarType::Real,
                causality: if p.input { Causality::Input } else { Causality::Output },
                no_feedthrough: true,
                var: None,
                start: p.start,
            })
            .collect(),
        Unit::Endpoint(_) => vec![
            Port {
                name: "u".into(),
                key: 0,
                ty: VarType::Real,
                causality: Causality::Input,
                no_feedthrough: true,
                var: None,
                start: 0.0,
            },
            Port {
                name: "x".into(),
                key: 1,
                ty: VarType::Real,
                causality: Causality::Output,
                no_feedthrough: true,
                var: None,
                start: 0.0,
            },
        ],
    }
}

fn suggest(name: &str, options: &[&str]) -> String {
    match crate::fmu::close_names(name, options.iter().copied()).first() {
        Some(o) => format!(" (did you mean '{o}'?)"),
        None => String::new(),
    }
}

/// The components' names and ports: the lookups of every planning phase, with the error each
/// gives for a name it does not know.
struct Lookup {
    index: HashMap<String, usize>,
    names: Vec<String>,
    ports: Vec<Vec<Port>>,
    /// " (path.fmu)" for FMUs (in error messages), else empty.
    what: Vec<String>,
    is_fmu: Vec<bool>,
    is_endpoint: Vec<bool>,
}

impl Lookup {
    fn new(system: &System) -> Result<Lookup, CoreError> {
        if system.components.is_empty() {
            return Err(config_error("the system has no components".into()));
        }
        let mut index = HashMap::new();
        for (i, c) in system.components.iter().enumerate() {
            if index.insert(c.name.clone(), i).is_some() {
                return Err(config_error(format!("two components are named '{}'", c.name)));
            }
        }
        let units = || system.components.iter().map(|c| &c.unit);
        Ok(Lookup {
            index,
            names: system.components.iter().map(|c| c.name.clone()).collect(),
            ports: units().map(ports_of).collect(),
            what: units()
                .map(|u| match u {
                    Unit::Fmu { fmu, .. } => format!(" ({})", fmu.path().display()),
                    _ => String::new(),
                })
                .collect(),
            is_fmu: units().map(|u| matches!(u, Unit::Fmu { .. })).collect(),
            is_endpoint: units().map(|u| matches!(u, Unit::Endpoint(_))).collect(),
        })
    }

    fn comp(&self, name: &str) -> Result<usize, CoreError> {
        self.index.get(name).copied().ok_or_else(|| {
            let opts: Vec<&str> = self.names.iter().map(String::as_str).collect();
            config_error(format!(
                "no component named '{name}'{} (components: {})",
                suggest(name, &opts),
                opts.join(", ")
            ))
        })
    }

    fn port(&self, i: usize, name: &str) -> Result<&Port, CoreError> {
        self.ports[i].iter().find(|p| p.name == name).ok_or_else(|| {
            let opts: Vec<&str> = self.ports[i].iter().map(|p| p.name.as_str()).collect();
            config_error(format!(
                "component '{}'{}: no variable named '{name}'{}",
                self.names[i],
                self.what[i],
                suggest(name, &opts)
            ))
        })
    }

    /// (component, port) of `component.variable`.
    fn var(&self, v: &VarRef) -> Result<(usize, Port), CoreError> {
        let i = self.comp(&v.0)?;
        Ok((i, self.port(i, &v.1)?.clone()))
    }
}

/// A checked connection: source component and port, target component and port.
struct Conn {
    from: usize,
    from_port: Port,
    to: usize,
    to_port: Port,
    delay: u32,
}

/// The checked connections, and the direct-feedthrough edges with each component's in-degree.
type Connections = (Vec<Conn>, Vec<Vec<usize>>, Vec<usize>);

/// The connections, checked, and the direct-feedthrough edges that order the components.
fn connections(lk: &Lookup, system: &System) -> Result<Connections, CoreError> {
    let n = lk.names.len();
    let mut conns = Vec::new();
    let mut fed: HashMap<(usize, String), String> = HashMap::new();
    let mut edges = vec![Vec::new(); n];
    let mut indeg = vec![0usize; n];
    for c in &system.connections {
        let label = format!("connection {}.{} -> {}.{}", c.from.0, c.from.1, c.to.0, c.to.1);
        let (a, b) = (lk.comp(&c.from.0)?, lk.comp(&c.to.0)?);
        let (pa, pb) = (lk.port(a, &c.from.1)?.clone(), lk.port(b, &c.to.1)?.clone());
        let (ba, bb) = (buf_of(pa.ty), buf_of(pb.ty));
        if ba.is_none() || ba != bb {
            return Err(config_error(format!("{label}: cannot connect a {} to a {}", pa.ty, pb.ty)));
        }
        if !matches!(pa.causality, Causality::Output) {
            return Err(config_error(format!("{label}: the source is not an output (causality {:?})", pa.causality)));
        }
        // A tunable parameter may be driven too (FMI 2.0 lets it change between steps: a payload step).
        if pb.causality != Causality::Input && !is_tunable(&pb) {
            return Err(config_error(format!(
                "{label}: the target is neither an input nor a tunable parameter (causality {:?})",
                pb.causality
            )));
        }
        if c.delay > 0 && bb != Some(Buf::Real) {
            return Err(config_error(format!("{label}: only Real connections can be delayed")));
        }
        if c.delay > 100_000 {
            return Err(config_error(format!("{label}: a delay of {} steps is more than 100000", c.delay)));
        }
        if let Some(prev) = fed.insert((b, pb.name.clone()), format!("{}.{}", c.from.0, c.from.1)) {
            return Err(config_error(format!(
                "input {}.{} is connected twice (from {prev} and {}.{})",
                c.to.0, c.to.1, c.from.0, c.from.1
            )));
        }
        // A source with direct feedthrough must run (and be read) before its target.
        if a != b && !pa.no_feedthrough && !edges[a].contains(&b) {
            edges[a].push(b);
            indeg[b] += 1;
        }
        conns.push(Conn { from: a, from_port: pa, to: b, to_port: pb, delay: c.delay });
    }
    Ok((conns, edges, indeg))
}

/// The closed loop's components and ports (all None without a closed loop).
#[derive(Default)]
struct Roles {
    plant: Option<usize>,
    controller: Option<usize>,
    measurement: Option<(usize, Port)>,
    actuation: Option<(usize, Port)>,
    /// The metrics' reference, measured, sigma and truth variables.
    metrics: Option<MetricRefs>,
}

type MetricRefs = ((usize, Port), (usize, Port), Option<(usize, Port)>, Option<(usize, Port)>);

fn roles(lk: &Lookup, spec: &RunSpec) -> Result<Roles, CoreError> {
    let Some(cl) = spec.closed_loop.as_ref() else {
        return Ok(Roles::default());
    };
    let (p, a) = lk.var(&cl.actuation)?;
    if a.causality != Causality::Input || a.ty != VarType::Real {
        return Err(config_error(format!("the actuation {}.{} must be a Real input", cl.actuation.0, cl.actuation.1)));
    }
    let (m, x) = lk.var(&cl.measurement)?;
    if x.causality != Causality::Output || x.ty != VarType::Real {
        return Err(config_error(format!(
            "the measurement {}.{} must be a Real output",
            cl.measurement.0, cl.measurement.1
        )));
    }
    let metrics = match &cl.metrics {
        Some(mt) => Some((
            lk.var(&mt.reference)?,
            lk.var(&mt.measured)?,
            mt.sigma.as_ref().map(|v| lk.var(v)).transpose()?,
            mt.truth.as_ref().map(|v| lk.var(v)).transpose()?,
        )),
        None => None,
    };
    Ok(Roles {
        plant: Some(p),
        controller: Some(lk.comp(&cl.controller)?),
        measurement: Some((m, x)),
        actuation: Some((p, a)),
        metrics,
    })
}

/// The recorded columns: (column name, component, port).
fn requested_columns(lk: &Lookup, spec: &RunSpec) -> Result<Vec<(String, usize, Port)>, CoreError> {
    let single = lk.names.len() == 1;
    let col_name = |i: usize, v: &str| if single { v.to_owned() } else { format!("{}.{}", lk.names[i], v) };
    let mut want_cols: Vec<(String, usize, Port)> = Vec::new();
    match &spec.record.columns {
        _ if !spec.record.records() => {}
        Columns::None => {}
        Columns::Outputs | Columns::InputsAndOutputs => {
            let with_inputs = spec.record.columns == Columns::InputsAndOutputs;
            for (i, ps) in lk.ports.iter().enumerate() {
                for p in ps {
                    let take = p.causality == Causality::Output || (with_inputs && p.causality == Causality::Input);
                    if take && p.ty != VarType::String {
                        want_cols.push((col_name(i, &p.name), i, p.clone()));
                    }
                }
            }
        }
        Columns::List(list) => {
            let mut seen = std::collections::HashSet::new();
            for (name, (cn, vn)) in list {
                if !seen.insert(name.clone()) {
                    return Err(config_error(format!("column '{name}' is recorded twice")));
                }
                let i = lk.comp(cn)?;
                let p = lk.port(i, vn)?.clone();
                if p.ty == VarType::String {
                    return Err(config_error(format!("cannot record String variable {cn}.{vn}")));
                }
                if !(matches!(p.causality, Causality::Input | Causality::Output) || is_tunable(&p)) {
                    return Err(config_error(format!(
                        "{cn}.{vn} is a {:?}, not an input, output or tunable parameter: only those change during a run",
                        p.causality
                    )));
                }
                want_cols.push((name.clone(), i, p));
            }
        }
    }
    Ok(want_cols)
}

/// The buffers' layout: per component its slice of the output buffers, its inputs and their
/// sources, and what the FMU slaves get and set.
#[derive(Default)]
struct Layout {
    io: Vec<Io>,
    fmu_io: Vec<FmuIo>,
    /// (component, buffer, key) -> index in the output buffer.
    slot: HashMap<(usize, Buf, u32), usize>,
    /// (component, buffer, key) -> index in the component's inputs.
    in_slot: HashMap<(usize, Buf, u32), usize>,
    sizes: (usize, usize, usize),
    real_names: Vec<(String, String)>,
}

/// The outputs to read per component (connection sources, recorded outputs, monitored ones; all
/// outputs of natives and endpoints), each given its slot.
fn output_slots(lk: &Lookup, conns: &[Conn], want_cols: &[(String, usize, Port)], roles: &Roles) -> Layout {
    let n = lk.names.len();
    let mut fetch: Vec<Vec<Port>> = vec![Vec::new(); n];
    let want = |fetch: &mut Vec<Vec<Port>>, i: usize, p: &Port| {
        if p.causality == Causality::Output && !fetch[i].iter().any(|f| f.key == p.key && buf_of(f.ty) == buf_of(p.ty))
        {
            fetch[i].push(p.clone());
        }
    };
    for i in (0..n).filter(|&i| !lk.is_fmu[i]) {
        for p in lk.ports[i].iter().filter(|p| p.causality == Causality::Output) {
            want(&mut fetch, i, p);
        }
    }
    for c in conns {
        want(&mut fetch, c.from, &c.from_port);
    }
    for (_, i, p) in want_cols {
        want(&mut fetch, *i, p);
    }
    if let Some((m, x)) = &roles.measurement {
        want(&mut fetch, *m, x);
    }
    if let Some((_, _, sigma, truth)) = &roles.metrics {
        for (i, p) in sigma.iter().chain(truth) {
            want(&mut fetch, *i, p);
        }
    }
    let mut l =
        Layout { io: (0..n).map(|_| Io::default()).collect(), fmu_io: vec![FmuIo::default(); n], ..Layout::default() };
    let (mut nr, mut ni, mut nb) = (0usize, 0usize, 0usize);
    for (i, vars) in fetch.iter().enumerate() {
        let (r0, i0, b0) = (nr, ni, nb);
        // Natives fill all outputs in port order: keep that order.
        for p in vars {
            let b = buf_of(p.ty).expect("String ports are not fetched");
            let at = match b {
                Buf::Real => {
                    l.fmu_io[i].out_real.push(p.key);
                    l.real_names.push((lk.names[i].clone(), p.name.clone()));
                    nr += 1;
                    nr - 1
                }
                Buf::Int => {
                    l.fmu_io[i].out_int.push(p.key);
                    ni += 1;
                    ni - 1
                }
                Buf::Bool => {
                    l.fmu_io[i].out_bool.push(p.key);
                    nb += 1;
                    nb - 1
                }
            };
            l.slot.insert((i, b, p.key), at);
        }
        l.io[i].out_real = (r0, nr);
        l.io[i].out_int = (i0, ni);
        l.io[i].out_bool = (b0, nb);
    }
    l.sizes = (nr, ni, nb);
    l
}

/// Inputs per component: FMUs set their connected inputs, natives all inputs in port order; the
/// delay and actuation hooks; which components are read right after their step. Returns the
/// actuation (component, input index).
fn input_slots(
    lk: &Lookup,
    conns: &[Conn],
    spec: &RunSpec,
    pos: &[usize],
    roles: &Roles,
    l: &mut Layout,
) -> Result<Option<(usize, usize)>, CoreError> {
    for i in (0..lk.names.len()).filter(|&i| !lk.is_fmu[i]) {
        for p in lk.ports[i].iter().filter(|p| p.causality == Causality::Input) {
            l.in_slot.insert((i, Buf::Real, p.key), l.io[i].in_real.len());
            l.io[i].in_real.push(p.start);
            l.io[i].in_real_src.push(KEEP);
        }
    }
    for c in conns {
        let bt = buf_of(c.from_port.ty).expect("checked");
        let src = l.slot[&(c.from, bt, c.from_port.key)];
        let d = &mut l.io[c.to];
        let f = &mut l.fmu_io[c.to];
        let key = (c.to, bt, c.to_port.key);
        let j = match (bt, l.in_slot.get(&key)) {
            (Buf::Real, Some(&j)) => {
                d.in_real_src[j] = src;
                j
            }
            (Buf::Real, None) => {
                f.in_real.push(c.to_port.key);
                d.in_real.push(0.0);
                d.in_real_src.push(src);
                d.in_real.len() - 1
            }
            (Buf::Int, _) => {
                f.in_int.push(c.to_port.key);
                d.in_int.push(0);
                d.in_int_src.push(src);
                d.in_int.len() - 1
            }
            (Buf::Bool, _) => {
                f.in_bool.push(c.to_port.key);
                d.in_bool.push(0);
                d.in_bool_src.push(src);
                d.in_bool.len() - 1
            }
        };
        l.in_slot.insert(key, j);
        if c.delay > 0 {
            d.hooks.push(Hook {
                j,
                delay: Some(DelayLine { ring: vec![0.0; c.delay as usize], i: 0 }),
                limit: false,
                prev: 0.0,
            });
        }
        // Gauss-Seidel: a component read by a later one in the same step is read after its step
        // (endpoints always at the sample instant).
        if spec.scheme == Scheme::GaussSeidel && pos[c.to] > pos[c.from] && !lk.is_endpoint[c.from] {
            l.io[c.from].read_after = true;
        }
    }
    let mut actuation = None;
    if let (Some(cl), Some((p, a))) = (spec.closed_loop.as_ref(), &roles.actuation) {
        let j = match l.in_slot.get(&(*p, Buf::Real, a.key)) {
            Some(&j) => j,
            None => {
                return Err(config_error(format!(
                    "the actuation {}.{} is not connected",
                    cl.actuation.0, cl.actuation.1
                )))
            }
        };
        if cl.limit_actuation {
            match l.io[*p].hooks.iter_mut().find(|h| h.j == j) {
                Some(h) => h.limit = true,
                None => l.io[*p].hooks.push(Hook { j, delay: None, limit: true, prev: 0.0 }),
            }
        }
        actuation = Some((*p, j));
    }
    for d in &mut l.io {
        d.has_inputs = !d.in_real.is_empty() || !d.in_int.is_empty() || !d.in_bool.is_empty();
        d.plain = d.in_int.is_empty()
            && d.in_bool.is_empty()
            && d.out_int.0 == d.out_int.1
            && d.out_bool.0 == d.out_bool.1
            && d.hooks.is_empty()
            && d.in_real_src.iter().all(|&s| s != KEEP);
        let first = d.in_real_src.first().copied();
        d.in_real_run = first.filter(|&s| d.plain && d.in_real_src.iter().enumerate().all(|(j, &x)| x == s + j));
    }
    Ok(actuation)
}

/// Where a value is read from: an output slot, a component's input, or a constant (an
/// unconnected parameter: pushed on `constants` with the column index `k`).
fn source_of(l: &Layout, i: usize, p: &Port, constants: &mut Vec<(usize, usize, Variable)>, k: usize) -> Src {
    let b = buf_of(p.ty).expect("no String");
    if p.causality == Causality::Output {
        let s = l.slot[&(i, b, p.key)];
        return match b {
            Buf::Real => Src::OutReal(s),
            Buf::Int => Src::OutInt(s),
            Buf::Bool => Src::OutBool(s),
        };
    }
    match l.in_slot.get(&(i, b, p.key)) {
        Some(&j) => match b {
            Buf::Real => Src::InReal(i, j),
            Buf::Int => Src::InInt(i, j),
            Buf::Bool => Src::InBool(i, j),
        },
        None => {
            if let Some(v) = &p.var {
                constants.push((k, i, v.clone()));
            }
            Src::Const(p.start)
        }
    }
}

/// The recorded columns with their sources and the constants to read once.
type ColumnPlan = (Vec<Column>, Vec<Src>, Vec<(usize, usize, Variable)>);

fn column_sources(l: &Layout, want_cols: &[(String, usize, Port)]) -> ColumnPlan {
    let (mut columns, mut col_src, mut constants) = (Vec::new(), Vec::new(), Vec::new());
    for (k, (name, i, p)) in want_cols.iter().enumerate() {
        col_src.push(source_of(l, *i, p, &mut constants, k));
        columns.push(Column {
            name: name.clone(),
            kind: match p.ty {
                VarType::Boolean => ColumnKind::Boolean,
                VarType::Integer | VarType::Enumeration => ColumnKind::Integer,
                _ => ColumnKind::Real,
            },
        });
    }
    (columns, col_src, constants)
}

/// The metrics' sources (None without metrics or an actuation).
fn metric_sources(
    l: &Layout,
    roles: &Roles,
    actuation: Option<(usize, usize)>,
) -> Result<Option<MetricSrc>, CoreError> {
    let (Some((r, m, s, x)), Some((p, j))) = (&roles.metrics, actuation) else {
        return Ok(None);
    };
    let mut scratch = Vec::new();
    let mut src = |v: &(usize, Port)| source_of(l, v.0, &v.1, &mut scratch, 0);
    let (reference, measured) = (src(r), src(m));
    let (sigma, truth) = (s.as_ref().map(&mut src), x.as_ref().map(&mut src));
    if !scratch.is_empty() {
        return Err(config_error("the metrics' reference and measurement must be connected inputs or outputs".into()));
    }
    Ok(Some(MetricSrc { reference, measured, u: Src::InReal(p, j), sigma, truth }))
}

/// Instantiate every component (on an error the ones made so far are dropped: terminated and
/// freed). The run's isolated instances share one host process.
fn instantiate(components: Vec<Component>, names: &[String], fmu_io: &mut [FmuIo]) -> Result<Vec<Slave>, CoreError> {
    let mut slaves = Vec::with_capacity(components.len());
    let mut hosts = crate::fmu::host::HostGroup::default();
    for (i, c) in components.into_iter().enumerate() {
        slaves.push(match c.unit {
            Unit::Fmu { fmu, start_values } => {
                let list = resolve_start_values(&fmu, &names[i], &start_values)?;
                if fmu.isolation().is_some() {
                    let setup = |e: FmuError| CoreError::Setup { component: names[i].clone(), source: Box::new(e) };
                    let mut h = crate::fmu::host::HostedInstance::spawn(&fmu, &names[i], &mut hosts).map_err(setup)?;
                    h.configure(std::mem::take(&mut fmu_io[i])).map_err(|e| CoreError::Init {
                        component: names[i].clone(),
                        call: "configure",
                        message: e.message,
                    })?;
                    slaves.push(Slave::Hosted(Box::new(HostSlave { h, start_values: list })));
                    continue;
                }
                let inst = fmu
                    .instantiate(&names[i])
                    .map_err(|e| CoreError::Setup { component: names[i].clone(), source: Box::new(e) })?;
                Slave::Fmu(FmuSlave { inst, io: std::mem::take(&mut fmu_io[i]), start_values: list })
            }
            Unit::Native(model) => Slave::Native(NativeSlave { model }),
            Unit::Endpoint(ep) => Slave::Endpoint(EndpointSlave { ep, u: 0.0, started: false }),
        });
    }
    Ok(slaves)
}

/// Resolve names, order the components, lay out the buffers and instantiate: the phases above,
/// then the components stored in execution order, so the loop walks them in sequence without
/// indexing (component indices are positions in that order from here on).
fn plan(system: System, spec: &RunSpec) -> Result<Plan, CoreError> {
    let lk = Lookup::new(&system)?;
    let n = lk.names.len();
    let (conns, edges, mut indeg) = connections(&lk, &system)?;
    let mut warnings = Vec::new();
    let order = topological_order(&lk.names, &edges, &mut indeg, &mut warnings);
    let mut pos = vec![0; n];
    for (k, &c) in order.iter().enumerate() {
        pos[c] = k;
    }
    let roles = roles(&lk, spec)?;
    let want_cols = requested_columns(&lk, spec)?;
    let mut l = output_slots(&lk, &conns, &want_cols, &roles);
    let actuation = input_slots(&lk, &conns, spec, &pos, &roles, &mut l)?;
    let (columns, col_src, constants) = column_sources(&l, &want_cols);
    let measurement = roles.measurement.as_ref().map(|(m, x)| l.slot[&(*m, Buf::Real, x.key)]);
    let metric_src = metric_sources(&l, &roles, actuation)?;
    let slaves = instantiate(system.components, &lk.names, &mut l.fmu_io)?;

    let pos_of = |c: usize| pos[c];
    let mut slots: Vec<Option<(String, Slave, Io)>> =
        lk.names.into_iter().zip(slaves).zip(l.io).map(|((n, s), i)| Some((n, s, i))).collect();
    let (mut names, mut slaves, mut io) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
    for &c in &order {
        let (nm, sl, i) = slots[c].take().expect("each component once");
        names.push(nm);
        slaves.push(sl);
        io.push(i);
    }
    let remap = |s: Src| match s {
        Src::InReal(c, j) => Src::InReal(pos_of(c), j),
        Src::InInt(c, j) => Src::InInt(pos_of(c), j),
        Src::InBool(c, j) => Src::InBool(pos_of(c), j),
        other => other,
    };
    let (nr, ni, nb) = l.sizes;
    Ok(Plan {
        names,
        slaves,
        io,
        order: (0..n).collect(),
        real: vec![0.0; nr],
        int: vec![0; ni],
        boolean: vec![0; nb],
        columns,
        col_src: col_src.into_iter().map(remap).collect(),
        constants: constants.into_iter().map(|(k, c, v)| (k, pos_of(c), v)).collect(),
        real_names: l.real_names,
        warnings,
        plant: roles.plant.map(pos_of),
        controller: roles.controller.map(pos_of),
        measurement,
        actuation: actuation.map(|(c, j)| (pos_of(c), j)),
        metric_src: metric_src.map(|m| MetricSrc {
            reference: remap(m.reference),
            measured: remap(m.measured),
            u: remap(m.u),
            sigma: m.sigma.map(remap),
            truth: m.truth.map(remap),
        }),
    })
}

/// Start values by name, checked against the description (type, and settable before
/// initialisation).
fn resolve_start_values(
    fmu: &crate::fmu::Fmu,
    component: &str,
    start_values: &[(String, crate::fmu::Value)],
) -> Result<Vec<(Variable, crate::fmu::Value)>, CoreError> {
    let mut list = Vec::new();
    for (name, value) in start_values {
        let v =
            fmu.variable(name).map_err(|e| CoreError::Setup { component: component.into(), source: Box::new(e) })?;
        let value = v.coerce(*value).ok_or_else(|| {
            config_error(format!("{component}.{name}: a {} variable cannot take the value {value:?}", v.ty))
        })?;
        if !v.settable_before_init() {
            return Err(config_error(format!(
                "{component}.{name} cannot be given a start value (causality {:?}, initial {:?})",
                v.causality,
                v.effective_initial()
            )));
        }
        list.push((v.clone(), value));
    }
    Ok(list)
}

/// One FMU instance initialised alone by the core's sequence for a component (setup, start
/// values, enter and exit initialisation), planned to set and read `io`: for code that steps an
/// FMU itself through the core's calls ([`FmuSlave`]), the emulated DAQ card's plant.
pub(crate) fn initialized_slave(
    fmu: &crate::fmu::Fmu,
    name: &str,
    start_values: &[(String, crate::fmu::Value)],
    t0: f64,
    io: FmuIo,
) -> Result<FmuSlave, CoreError> {
    let list = resolve_start_values(fmu, name, start_values)?;
    let inst = fmu.instantiate(name).map_err(|e| CoreError::Setup { component: name.into(), source: Box::new(e) })?;
    let mut s = Slave::Fmu(FmuSlave { inst, io, start_values: list });
    let init = |f: Box<CallFailure>| CoreError::Init { component: name.into(), call: f.call, message: f.message };
    s.setup(t0, None).map_err(init)?;
    s.enter_init().map_err(init)?;
    s.exit_init(t0).map_err(init)?;
    let Slave::Fmu(f) = s else { return Err(config_error(format!("{name}: not an FMU component"))) };
    Ok(f)
}

/// Kahn's algorithm over the feedthrough edges; ready components in declaration order. A cycle
/// left over (an algebraic loop with feedthrough both ways) is broken in declaration order.
fn topological_order(
    names: &[String],
    edges: &[Vec<usize>],
    indeg: &mut [usize],
    warnings: &mut Vec<String>,
) -> Vec<usize> {
    let n = names.len();
    let mut done = vec![false; n];
    let mut order = Vec::with_capacity(n);
    while order.len() < n {
        let i = match (0..n).find(|&i| !done[i] && indeg[i] == 0) {
            Some(i) => i,
            None => {
                let rest: Vec<&str> = (0..n).filter(|&i| !done[i]).map(|i| names[i].as_str()).collect();
                warnings.push(format!(
                    "algebraic loop among {}: every output in the loop depends on its inputs; \
                     broken in declaration order (the later components' values lag one step)",
                    rest.join(", ")
                ));
                (0..n).find(|&i| !done[i]).expect("some component is left")
            }
        };
        done[i] = true;
        order.push(i);
        for &j in &edges[i] {
            indeg[j] = indeg[j].saturating_sub(1);
        }
    }
    order
}

/// One component's step on the fast path: Real inputs only, all connected, no hooks.
#[inline(always)]
fn step_plain(sl: &mut Slave, io: &mut Io, real: &mut [f64], k: u64, t: f64, h: f64) -> Result<(), Box<CallFailure>> {
    let (a, b) = io.out_real;
    if let Slave::Fmu(f) = sl {
        match io.in_real_run {
            Some(s) => f.set_real_inputs(&real[s..s + io.in_real.len()])?,
            None => {
                gather_plain(io, real);
                f.set_real_inputs(&io.in_real)?;
            }
        }
        f.do_step(t, h)?;
        if io.read_after {
            f.get_real_outputs(&mut real[a..b])?;
        }
        return Ok(());
    }
    gather_plain(io, real);
    if let Slave::Native(n) = sl {
        if io.has_inputs {
            n.model.set_inputs(&io.in_real);
        }
        if let Err(m) = n.model.do_step(t, h) {
            return Err(super::slave::fail_native(m));
        }
        if io.read_after {
            n.model.outputs(&mut real[a..b]);
        }
        return Ok(());
    }
    if io.has_inputs {
        sl.set_real_inputs(&io.in_real)?;
    }
    sl.do_step(k, t, h)?;
    if io.read_after {
        sl.get_real_outputs(k + 1, &mut real[a..b])?;
    }
    Ok(())
}

/// The plain path's inputs from the buffer.
#[inline(always)]
fn gather_plain(io: &mut Io, real: &[f64]) {
    let n = io.in_real.len().min(io.in_real_src.len());
    for j in 0..n {
        io.in_real[j] = real[io.in_real_src[j]];
    }
}

/// One component's step in general: Integer and Boolean values, unconnected native inputs, hooks.
#[allow(clippy::too_many_arguments)]
fn step_general(
    sl: &mut Slave,
    io: &mut Io,
    real: &mut [f64],
    int: &mut [i32],
    boolean: &mut [i32],
    safety: &SafetyConfig,
    k: u64,
    t: f64,
    h: f64,
    ts: f64,
    hooks: bool,
) -> Result<(), Box<CallFailure>> {
    if io.has_inputs {
        gather(io, real, int, boolean, safety, ts, hooks);
        sl.set_inputs(&io.in_real, &io.in_int, &io.in_bool)?;
    }
    sl.do_step(k, t, h)?;
    if io.read_after {
        let (r, i, b) = (io.out_real, io.out_int, io.out_bool);
        sl.get_outputs(k + 1, &mut real[r.0..r.1], &mut int[i.0..i.1], &mut boolean[b.0..b.1])?;
    }
    Ok(())
}

/// Copy a component's inputs from the buffers, through its hooks (delay, then the actuation
/// limit: clamp and slew around the last value, per nominal sample `ts`).
fn gather(io: &mut Io, real: &[f64], int: &[i32], boolean: &[i32], safety: &SafetyConfig, ts: f64, hooks: bool) {
    for (d, &s) in io.in_real.iter_mut().zip(&io.in_real_src) {
        if s != KEEP {
            *d = real[s];
        }
    }
    for (d, &s) in io.in_int.iter_mut().zip(&io.in_int_src) {
        *d = int[s];
    }
    for (d, &s) in io.in_bool.iter_mut().zip(&io.in_bool_src) {
        *d = boolean[s];
    }
    if hooks {
        for hk in &mut io.hooks {
            let mut v = io.in_real[hk.j];
            if let Some(dl) = &mut hk.delay {
                v = dl.push(v);
            }
            if hk.limit {
                v = safety.limit(v, hk.prev, ts);
                hk.prev = v;
            }
            io.in_real[hk.j] = v;
        }
    }
}

/// A row's sources as plain copies, grouped by buffer (built from `col_src` once the constants
/// are read): the recorder's per-row cost is one copy per column, not a `Src` match and a call.
/// Positions count the time column (0).
#[derive(Debug, Default)]
struct RowGather {
    out_real: Vec<(usize, usize)>,
    in_real: Vec<(usize, usize, usize)>,
    /// Integer, Boolean and constant columns (rare): through [`Core::value`].
    other: Vec<(usize, Src)>,
}

impl RowGather {
    fn new(col_src: &[Src]) -> Self {
        let mut g = RowGather::default();
        for (k, s) in col_src.iter().enumerate() {
            match *s {
                Src::OutReal(i) => g.out_real.push((k + 1, i)),
                Src::InReal(c, j) => g.in_real.push((k + 1, c, j)),
                other => g.other.push((k + 1, other)),
            }
        }
        g
    }
}

/// The running system.
struct Core {
    p: Plan,
    safety: SafetyConfig,
    row: Vec<f64>,
    gather: RowGather,
}

impl Core {
    /// Read component c's planned outputs at sample k.
    #[inline(always)]
    fn read(&mut self, c: usize, k: u64) -> Result<(), Box<CallFailure>> {
        let io = &self.p.io[c];
        let (r, i, b) = (io.out_real, io.out_int, io.out_bool);
        if io.plain {
            return self.p.slaves[c].get_real_outputs(k, &mut self.p.real[r.0..r.1]);
        }
        self.p.slaves[c].get_outputs(
            k,
            &mut self.p.real[r.0..r.1],
            &mut self.p.int[i.0..i.1],
            &mut self.p.boolean[b.0..b.1],
        )
    }

    /// Copy c's inputs from the buffers (through its hooks when `hooks`) and set them. `ts` is the
    /// nominal step: the slew limit is per sample (a last step clipped to the stop time is not a
    /// shorter sample).
    #[inline(always)]
    fn set_inputs(&mut self, c: usize, ts: f64, hooks: bool) -> Result<(), Box<CallFailure>> {
        let Plan { slaves, io, real, int, boolean, .. } = &mut self.p;
        let io = &mut io[c];
        if !io.has_inputs {
            return Ok(());
        }
        gather(io, real, int, boolean, &self.safety, ts, hooks);
        slaves[c].set_inputs(&io.in_real, &io.in_int, &io.in_bool)
    }

    /// The outputs at t_k of every component not read after its step (see the module
    /// documentation), in order.
    #[inline(always)]
    fn read_deferred(&mut self, k: u64) -> Result<(), (usize, Box<CallFailure>)> {
        let Plan { slaves, io, real, int, boolean, .. } = &mut self.p;
        for (c, (sl, io)) in slaves.iter_mut().zip(io.iter()).enumerate() {
            if io.read_after {
                continue;
            }
            let (r, i, b) = (io.out_real, io.out_int, io.out_bool);
            let res = if io.plain {
                if let Slave::Native(n) = sl {
                    n.model.outputs(&mut real[r.0..r.1]);
                    continue;
                }
                sl.get_real_outputs(k, &mut real[r.0..r.1])
            } else {
                sl.get_outputs(k, &mut real[r.0..r.1], &mut int[i.0..i.1], &mut boolean[b.0..b.1])
            };
            res.map_err(|f| (c, f))?;
        }
        Ok(())
    }

    /// Step k of every component, in order: inputs through the hooks, do_step, and the outputs a
    /// later component reads in this step (Gauss-Seidel). One pass, one dispatch per component.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn step_all(
        &mut self,
        k: u64,
        t: f64,
        h: f64,
        ts: f64,
        hooks: bool,
        timed: Option<usize>,
        mut pacer: Option<&mut Pacer>,
    ) -> Result<(), (usize, Box<CallFailure>)> {
        let Plan { slaves, io, real, int, boolean, .. } = &mut self.p;
        for (c, (sl, io)) in slaves.iter_mut().zip(io.iter_mut()).enumerate() {
            if timed == Some(c) {
                // Wall clock only: time the controller's step (overruns).
                if let Some(p) = pacer.as_deref_mut() {
                    p.controller_begin();
                }
                let r = step_general(sl, io, real, int, boolean, &self.safety, k, t, h, ts, hooks);
                if let Some(p) = pacer.as_deref_mut() {
                    p.controller_end();
                }
                r.map_err(|f| (c, f))?;
                continue;
            }
            let r = if io.plain {
                step_plain(sl, io, real, k, t, h)
            } else {
                step_general(sl, io, real, int, boolean, &self.safety, k, t, h, ts, hooks)
            };
            r.map_err(|f| (c, f))?;
        }
        Ok(())
    }

    #[inline(always)]
    fn value(&self, s: Src) -> f64 {
        match s {
            Src::OutReal(i) => self.p.real[i],
            Src::OutInt(i) => self.p.int[i] as f64,
            Src::OutBool(i) => (self.p.boolean[i] != 0) as u8 as f64,
            Src::InReal(c, j) => self.p.io[c].in_real[j],
            Src::InInt(c, j) => self.p.io[c].in_int[j] as f64,
            Src::InBool(c, j) => (self.p.io[c].in_bool[j] != 0) as u8 as f64,
            Src::Const(v) => v,
        }
    }

    fn fill_row(&mut self, t: f64) {
        let mut row = std::mem::take(&mut self.row);
        self.fill_into(&mut row, t);
        self.row = row;
    }

    /// A row (time, then the columns) into `dst`.
    #[inline(always)]
    fn fill_into(&self, dst: &mut [f64], t: f64) {
        dst[0] = t;
        let g = &self.gather;
        for &(d, i) in &g.out_real {
            dst[d] = self.p.real[i];
        }
        for &(d, c, j) in &g.in_real {
            dst[d] = self.p.io[c].in_real[j];
        }
        for &(d, s) in &g.other {
            dst[d] = self.value(s);
        }
    }

    // The loop's failures come boxed (a small `Result` on the hot path); here they end.
    #[allow(clippy::boxed_local)]
    fn fail_init(&self, c: usize, f: Box<CallFailure>) -> CoreError {
        CoreError::Init { component: self.p.names[c].clone(), call: f.call, message: f.message }
    }

    /// The initialisation sequence of the module documentation.
    fn initialize(&mut self, spec: &RunSpec) -> Result<(), CoreError> {
        let t0 = spec.experiment.start_time;
        let n = self.p.slaves.len();
        for c in 0..n {
            self.p.slaves[c].setup(t0, spec.experiment.tolerance).map_err(|f| self.fail_init(c, f))?;
        }
        for c in 0..n {
            self.p.slaves[c].enter_init().map_err(|f| self.fail_init(c, f))?;
        }
        for c in 0..n {
            self.read(c, 0).map_err(|f| self.fail_init(c, f))?;
        }
        let gs = spec.scheme == Scheme::GaussSeidel;
        for k in 0..self.p.order.len() {
            let c = self.p.order[k];
            self.set_inputs(c, spec.experiment.step, false).map_err(|f| self.fail_init(c, f))?;
            if gs {
                self.read(c, 0).map_err(|f| self.fail_init(c, f))?;
            }
        }
        for c in 0..n {
            self.p.slaves[c].exit_init(t0).map_err(|f| self.fail_init(c, f))?;
        }
        for c in 0..n {
            self.read(c, 0).map_err(|f| self.fail_init(c, f))?;
        }
        // Delay lines and the actuation limit start from the value set at initialisation.
        for io in &mut self.p.io {
            for hk in &mut io.hooks {
                let v = io.in_real[hk.j];
                if let Some(d) = &mut hk.delay {
                    d.ring.fill(v);
                }
                hk.prev = v;
            }
        }
        for i in 0..self.p.constants.len() {
            let (k, c, v) = self.p.constants[i].clone();
            let val = self.p.slaves[c].get_value(&v).map_err(|f| self.fail_init(c, f))?;
            self.p.col_src[k] = Src::Const(val);
        }
        self.gather = RowGather::new(&self.p.col_src);
        Ok(())
    }
}

/// Run a system (see the module documentation). `Err` only when the run could not start; once
/// it started, every ending (faults, interrupts) is a [`Report`] with the rows recorded so far
/// written out.
pub fn run(system: System, spec: &RunSpec) -> Result<Report, CoreError> {
    let exp = spec.experiment;
    let planned = exp.steps().map_err(config_error)?;
    let safety = spec.closed_loop.as_ref().map(|c| c.safety.clone()).unwrap_or_default();
    safety.validate().map_err(config_error)?;
    let plan = plan(system, spec)?;
    let width = plan.columns.len() + 1;
    let mut core = Core { p: plan, safety, row: vec![0.0; width], gather: RowGather::default() };
    core.initialize(spec)?;
    let mut watch = Watch::new(&core, spec, planned)?;

    let wall = core.p.slaves.iter().any(Slave::is_wall_clock);
    let mut pacer = wall.then(|| Pacer::new(exp.step, core.safety.overrun_fraction));
    let rt = wall.then(|| RtGuard::apply(&spec.rt));
    let refused = core.start(&exp, planned, pacer.as_ref());
    // loop_s is the stepping loop's time alone (the endpoints' start is not in it).
    let clock = std::time::Instant::now();
    let (end, steps, t_last) = match refused {
        Some(end) => (end, 0, f64::NAN),
        None => core.step_loop_for(&mut watch, &exp, pacer.as_mut(), spec.progress.as_ref()),
    };
    let loop_s = clock.elapsed().as_secs_f64();
    watch.keep_pending_row(&core.row);
    let hardware_plant = core.p.plant.is_some_and(|p| core.p.slaves[p].endpoint_mut().is_some());
    let Teardown { safe_state, endpoint, endpoint_stats, warnings } = core.stop(spec, &end, wall, steps);
    let timing = match (&pacer, &rt) {
        (Some(p), Some(g)) => p.report(g.applied.clone(), g.warnings.clone()),
        _ => TimingReport::default(),
    };
    drop(rt);
    let has_sigma = watch.metric_src.is_some_and(|m| m.sigma.is_some());
    let metrics = watch.metrics.take().map(|m| m.finish(has_sigma));
    let record = watch.finish_record(&end)?;
    Ok(Report {
        end,
        steps,
        planned_steps: planned,
        t_last,
        columns: core.p.columns.clone(),
        record,
        metrics,
        timing,
        safe_state,
        endpoint,
        hardware_plant,
        endpoint_stats,
        order: core.p.order.iter().map(|&c| core.p.names[c].clone()).collect(),
        warnings,
        loop_s,
        final_outputs: core.p.real_names.iter().cloned().zip(core.p.real.iter().copied()).collect(),
    })
}

/// What a run watches at each communication point: the closed loop's sensor checks and metrics,
/// the recorder and the signals. The bench's and the tuner's runs watch none of it.
struct Watch {
    stuck: Option<StuckMonitor>,
    measurement: Option<usize>,
    actuation: Option<(usize, usize)>,
    metrics: Option<MetricsAcc>,
    metric_src: Option<MetricSrc>,
    rec: Option<Recorder>,
    rec_err: Option<RecordError>,
    /// Record every n-th row (and the last one).
    every: u64,
    planned: u64,
    /// The last row was decimated away (kept in `Core::row`).
    pending: bool,
    signals: bool,
}

impl Watch {
    fn new(core: &Core, spec: &RunSpec, planned: u64) -> Result<Watch, CoreError> {
        let every = spec.record.every.max(1);
        let rec = if spec.record.records() {
            Some(Recorder::start(core.p.columns.clone(), &spec.record, planned / every + 2)?)
        } else {
            None
        };
        let cl = spec.closed_loop.as_ref();
        let metrics = match (&core.p.metric_src, cl.and_then(|c| c.metrics.as_ref())) {
            (Some(_), Some(m)) => {
                let clamp = cl.is_some_and(|c| c.limit_actuation);
                let limits =
                    if clamp { (core.safety.u_min, core.safety.u_max) } else { (f64::NEG_INFINITY, f64::INFINITY) };
                Some(MetricsAcc::new(m.window, m.range_um, spec.experiment.step, limits, m.band_hz))
            }
            _ => None,
        };
        Ok(Watch {
            stuck: cl.map(|_| StuckMonitor::new(&core.safety)),
            measurement: core.p.measurement,
            actuation: core.p.actuation,
            metrics,
            metric_src: core.p.metric_src,
            rec,
            rec_err: None,
            every,
            planned,
            pending: false,
            signals: spec.interruptible,
        })
    }

    fn any(&self) -> bool {
        self.stuck.is_some() || self.metrics.is_some() || self.rec.is_some() || self.signals
    }

    /// The checks, metrics and row at t_k: `Err` ends the run, `Ok(Some(signal))` interrupts it
    /// once the row is recorded. Out of line: the loop of a run that watches nothing stays small.
    #[inline(never)]
    fn at(&mut self, core: &mut Core, k: u64, t: f64) -> Result<Option<i32>, End> {
        if let (Some(m), Some(st)) = (self.measurement, self.stuck.as_mut()) {
            let x = core.p.real[m];
            if x.is_nan() {
                return Err(End::Fault { fault: PlantFault::SensorNan { k }, time: t });
            }
            if let Some((a, j)) = self.actuation {
                let u_prev = core.p.io[a].in_real[j];
                if let Some((samples, du_v)) = st.check(k, x, u_prev) {
                    return Err(End::Fault { fault: PlantFault::StuckSensor { k, x_um: x, samples, du_v }, time: t });
                }
            }
        }
        if let (Some(acc), Some(ms)) = (self.metrics.as_mut(), self.metric_src) {
            let r = core.value(ms.reference);
            let e = r - core.value(ms.measured);
            let e_true = ms.truth.map_or(f64::NAN, |x| r - core.value(x));
            let sg = ms.sigma.map_or(0.0, |s| core.value(s));
            acc.push(t, e, e_true, core.value(ms.u), sg);
        }
        let interrupted = self.signals.then(SignalGuard::pending).flatten();
        if let Some(r) = self.rec.as_mut() {
            let due = self.every == 1 || k.is_multiple_of(self.every) || k == self.planned || interrupted.is_some();
            let res = if due {
                self.pending = false;
                core.fill_into(r.row_slot(), t);
                r.commit_row()
            } else {
                // Decimated away: kept aside, so that a run ending before the next recorded
                // row can still write its last complete one.
                core.fill_row(t);
                self.pending = true;
                Ok(())
            };
            if let Err(e) = res {
                self.rec_err = Some(e);
                return Err(End::Fault {
                    fault: PlantFault::Harness { k, message: "the recorder failed".into() },
                    time: t,
                });
            }
        }
        Ok(interrupted)
    }

    /// A run that ended early writes its last complete row even when decimation skipped it.
    fn keep_pending_row(&mut self, row: &[f64]) {
        if let (Some(r), true) = (self.rec.as_mut(), self.pending && self.rec_err.is_none()) {
            if let Err(e) = r.push(row) {
                self.rec_err = Some(e);
            }
        }
    }

    /// The recording, complete; a run that stopped early (interrupted, a fault) does not replace
    /// an earlier result.
    fn finish_record(&mut self, end: &End) -> Result<RecordOutput, CoreError> {
        let Some(r) = self.rec.take() else { return Ok(RecordOutput::default()) };
        if let Some(e) = self.rec_err.take() {
            drop(r);
            return Err(CoreError::Record(e));
        }
        Ok(if matches!(end, End::Interrupted { .. } | End::Fault { .. }) { r.finish_partial()? } else { r.finish()? })
    }
}

impl Core {
    /// Every component's start (endpoints arm their clocks); the fault of the first that fails.
    fn start(&mut self, exp: &super::Experiment, planned: u64, pacer: Option<&Pacer>) -> Option<End> {
        let info = StartInfo {
            t0: exp.start_time,
            ts: exp.step,
            n_samples: planned,
            grid_origin_ns: pacer.map_or(0, |p| p.origin),
        };
        for sl in &mut self.p.slaves {
            if let Err(f) = sl.start(&info) {
                let fault = f.plant_fault.unwrap_or(PlantFault::Harness { k: 0, message: f.message });
                return Some(End::Fault { fault, time: exp.start_time });
            }
        }
        None
    }

    /// [`Self::step_loop`] instantiated for the run's kind: with or without a wall clock, with or
    /// without anything to watch at a communication point. The checks a run never needs are not in
    /// its loop at all, so a plain simulation pays for neither (nor for the registers they hold).
    fn step_loop_for(
        &mut self,
        w: &mut Watch,
        exp: &super::Experiment,
        pacer: Option<&mut Pacer>,
        progress: Option<&indicatif::ProgressBar>,
    ) -> (End, u64, f64) {
        match (pacer.is_some(), w.any()) {
            (false, false) => self.step_loop::<false, false>(w, exp, None, progress),
            (false, true) => self.step_loop::<false, true>(w, exp, None, progress),
            (true, false) => self.step_loop::<true, false>(w, exp, pacer, progress),
            (true, true) => self.step_loop::<true, true>(w, exp, pacer, progress),
        }
    }

    /// The loop of the module documentation: communication point t_k, then step k, until the
    /// stop time or an ending; (the ending, steps taken, t of the last communication point).
    /// `PACED`: a wall-clock run (`pacer` is Some); `WATCH`: something to do at a communication
    /// point ([`Watch::any`]).
    fn step_loop<const PACED: bool, const WATCH: bool>(
        &mut self,
        w: &mut Watch,
        exp: &super::Experiment,
        mut pacer: Option<&mut Pacer>,
        progress: Option<&indicatif::ProgressBar>,
    ) -> (End, u64, f64) {
        let planned = w.planned;
        // The controller's step is timed on wall-clock runs (overruns).
        let timed = if PACED { self.p.controller } else { None };
        let has_hooks = self.p.io.iter().any(|io| !io.hooks.is_empty());
        let max_misses = self.safety.max_consecutive_misses;
        let (mut k, mut t, mut t_last) = (0u64, exp.start_time, f64::NAN);
        loop {
            // ---- communication point t_k ----
            if PACED {
                if let Some(p) = pacer.as_deref_mut() {
                    p.wait(k);
                }
            }
            if let Err((c, f)) = self.read_deferred(k) {
                return (self.fault_end(c, f, k, t), k, t_last);
            }
            if PACED && k == 0 {
                if let Some(p) = pacer.as_deref_mut() {
                    p.first_sample_read();
                }
            }
            t_last = t;
            let mut interrupted = None;
            if WATCH {
                match w.at(self, k, t) {
                    Ok(s) => interrupted = s,
                    Err(end) => return (end, k, t_last),
                }
            }
            if k == planned {
                return (End::Completed, k, t_last);
            }
            if let Some(signal) = interrupted {
                return (End::Interrupted { signal, time: t }, k, t_last);
            }
            // ---- step k: t_k -> t_k+1 ----
            let (t_next, h) = exp.next(k, t);
            let paced = if PACED { pacer.as_deref_mut() } else { None };
            if let Err((c, f)) = self.step_all(k, t, h, exp.step, has_hooks, timed, paced) {
                let end = if f.terminate {
                    End::TerminatedByFmu { component: self.p.names[c].clone(), time: t, log: f.log }
                } else {
                    self.fault_end(c, f, k, t)
                };
                return (end, k, t_last);
            }
            if PACED {
                if let Some(p) = pacer.as_deref_mut() {
                    let run = p.done(k);
                    if run >= max_misses {
                        return (
                            End::Fault { fault: PlantFault::DeadlineMisses { k, consecutive: run }, time: t },
                            k + 1,
                            t_last,
                        );
                    }
                }
            }
            k += 1;
            t = t_next;
            if k & 0x3fff == 0 {
                if let Some(pb) = progress {
                    pb.set_position(k);
                }
            }
        }
    }

    #[allow(clippy::boxed_local)] // see `fail_init`
    fn fault_end(&self, c: usize, f: Box<CallFailure>, k: u64, t: f64) -> End {
        fault_end(&self.p.names[c], c, self.p.plant, self.p.controller, f, k, t)
    }

    /// The end of a run that started: a plant endpoint's safe state (after a fault or an
    /// interrupt, or always when asked), then every component's terminate.
    fn stop(&mut self, spec: &RunSpec, end: &End, wall: bool, steps: u64) -> Teardown {
        let mut safe_state = None;
        let mut endpoint = "plant FMU".to_string();
        let mut endpoint_stats = Vec::new();
        if let Some(p) = self.p.plant {
            if let Some(ep) = self.p.slaves[p].endpoint_mut() {
                endpoint = ep.describe();
                let ramp = !end.is_completed() || spec.closed_loop.as_ref().is_some_and(|c| c.ramp_at_end);
                if ramp {
                    safe_state = Some(safe_ramp(ep, &self.safety, spec.experiment.step, wall, steps));
                }
            }
        }
        let mut warnings = std::mem::take(&mut self.p.warnings);
        for c in 0..self.p.slaves.len() {
            if let Err(f) = self.p.slaves[c].terminate() {
                if end.is_completed() {
                    warnings
                        .push(format!("component '{}': {} failed at the end: {}", self.p.names[c], f.call, f.message));
                }
            }
            if let Some(ep) = self.p.slaves[c].endpoint_mut() {
                endpoint_stats.extend(ep.stats());
            }
        }
        Teardown { safe_state, endpoint, endpoint_stats, warnings }
    }
}

/// What [`Core::stop`] leaves for the report.
struct Teardown {
    safe_state: Option<SafeStateLog>,
    /// The plant endpoint's description ("plant FMU" when the plant is an FMU).
    endpoint: String,
    endpoint_stats: Vec<(String, u64)>,
    warnings: Vec<String>,
}

/// The fault for a failed call of component `c` at step k.
#[allow(clippy::boxed_local)] // see `fail_init`
fn fault_end(
    name: &str,
    c: usize,
    plant: Option<usize>,
    controller: Option<usize>,
    f: Box<CallFailure>,
    k: u64,
    t: f64,
) -> End {
    let f = *f;
    let fault = match f.plant_fault {
        Some(pf) => pf,
        None => {
            let message = format!("{} failed: {}", f.call, f.message);
            if Some(c) == plant {
                PlantFault::PlantFmu { k, message }
            } else if Some(c) == controller {
                PlantFault::ControllerFmu { k, message }
            } else {
                PlantFault::Component { k, component: name.to_string(), message }
            }
        }
    };
    End::Fault { fault, time: t }
}
