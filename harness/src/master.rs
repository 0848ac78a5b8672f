//! Fixed-step Gauss-Seidel co-simulation master.
//!
//! A [`System`] is FMU components and connections `component.output -> component.input`.
//! [`Master::new`] instantiates every component, orders them from the connections (a component
//! must go before the components it feeds when that output has direct feedthrough; an output
//! declaring `dependencies=""` only makes running its source first preferable, so it breaks a
//! loop; what no connection decides, the declaration order does: our plant and controller both
//! declare `dependencies=""`, so a system lists the controller first to run it first) and lays
//! every exchanged or recorded value out in flat buffers, so a step is only FMI calls and slice
//! copies. Per communication step k, with t_k = t0 + k*h computed from k (no
//! accumulated drift):
//!
//! ```text
//! for c in order:  set c's connected inputs from the latest values of their sources
//!                  c.do_step(t_k, h)
//!                  get c's connected and recorded outputs
//! record (t_{k+1}, values)
//! ```
//!
//! Initialization follows fmpy's sequence: instantiate, setup_experiment, start values and
//! parameters (before fmi2EnterInitializationMode), enter, connected inputs in order, exit.
//! Every instance is terminated and freed on every path (by `Drop` of [`crate::fmu::Instance`]).
use std::collections::HashMap;

use crate::fmu::{Causality, Fmu, FmuError, Instance, Status, Value, VarType, Variable};
use crate::record::{Column, ColumnKind, Recording};

/// One FMU in a system.
#[derive(Debug, Clone)]
pub struct Component {
    /// Instance name, unique in the system (`[A-Za-z][A-Za-z0-9_]*` keeps SSP happy).
    pub name: String,
    pub fmu: Fmu,
    /// Start values and parameters by variable name, applied before initialization.
    pub start_values: Vec<(String, Value)>,
}

/// `from.0 . from.1 -> to.0 . to.1` (component name, variable name).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Connection {
    pub from: (String, String),
    pub to: (String, String),
}

impl Connection {
    pub fn new(from_comp: &str, from_var: &str, to_comp: &str, to_var: &str) -> Self {
        Self { from: (from_comp.into(), from_var.into()), to: (to_comp.into(), to_var.into()) }
    }
}

#[derive(Debug, Clone, Default)]
pub struct System {
    pub components: Vec<Component>,
    pub connections: Vec<Connection>,
}

impl System {
    /// A system of one FMU alone (as `harness simulate` runs it).
    pub fn single(name: &str, fmu: Fmu, start_values: Vec<(String, Value)>) -> Self {
        Self { components: vec![Component { name: name.into(), fmu, start_values }], connections: vec![] }
    }
}

/// Time grid of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Experiment {
    pub start_time: f64,
    pub stop_time: f64,
    /// Communication step h.
    pub step: f64,
    /// Passed to fmi2SetupExperiment when set.
    pub tolerance: Option<f64>,
    /// Record every n-th communication point (1 = every step).
    pub record_every: usize,
}

impl Experiment {
    pub fn new(start_time: f64, stop_time: f64, step: f64) -> Self {
        Self { start_time, stop_time, step, tolerance: None, record_every: 1 }
    }

    /// Number of steps: the largest n with t0 + n*h <= stop (within 1e-9 relative, as fmpy's
    /// `isclose`), so 0..1 with h = 0.1 is 10 steps even though 10*0.1 != 1 in floating point.
    pub fn steps(&self) -> Result<u64, MasterError> {
        let (t0, t1, h) = (self.start_time, self.stop_time, self.step);
        if !(h.is_finite() && h > 0.0) {
            return Err(MasterError::Config(format!("step size must be positive and finite, got {h}")));
        }
        if !(t0.is_finite() && t1.is_finite() && t1 >= t0) {
            return Err(MasterError::Config(format!("need finite start <= stop time, got {t0} .. {t1}")));
        }
        let n = ((t1 - t0) / h).round();
        if n > 1e15 {
            return Err(MasterError::Config(format!("{n} steps is too many")));
        }
        let mut n = n as u64;
        let tol = 1e-9 * t1.abs().max(h);
        if t0 + n as f64 * h > t1 + tol {
            n -= 1;
        }
        Ok(n)
    }

    /// t_k = t0 + k*h.
    #[inline]
    pub fn time(&self, k: u64) -> f64 {
        self.start_time + k as f64 * self.step
    }
}

#[derive(Debug, thiserror::Error)]
pub enum MasterError {
    #[error("{0}")]
    Config(String),
    #[error("component '{component}': {source}")]
    Setup { component: String, source: Box<FmuError> },
    #[error("component '{component}' at t = {time}: {source}")]
    Step { component: String, time: f64, source: Box<FmuError> },
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Reached the stop time.
    Completed,
    /// A component returned fmi2Discard and asked to terminate (fmi2Terminated status): the run
    /// ends at the last completed communication point, as fmpy does.
    TerminatedByFmu { component: String, time: f64, log: Vec<String> },
}

/// Which variable to record: `(component, variable)`; the CSV column is `component.variable`, or
/// just `variable` for a single-component system.
pub type VarRef = (String, String);

#[derive(Debug, Clone, Copy)]
struct Slot {
    buf: Buf,
    at: usize,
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

/// Per component: what to set before its step (from which buffer slots) and what to get after.
#[derive(Default)]
struct Io {
    in_real_vrs: Vec<u32>,
    in_real_src: Vec<usize>,
    in_real_tmp: Vec<f64>,
    in_int_vrs: Vec<u32>,
    in_int_src: Vec<usize>,
    in_int_tmp: Vec<i32>,
    in_bool_vrs: Vec<u32>,
    in_bool_src: Vec<usize>,
    in_bool_tmp: Vec<i32>,
    // Outputs land in contiguous ranges of the shared buffers.
    out_real_vrs: Vec<u32>,
    out_real_at: usize,
    out_int_vrs: Vec<u32>,
    out_int_at: usize,
    out_bool_vrs: Vec<u32>,
    out_bool_at: usize,
}

/// An instantiated system, ready to initialize and step.
pub struct Master {
    names: Vec<String>,
    instances: Vec<Instance>,
    io: Vec<Io>,
    /// Execution order (indices into `instances`).
    order: Vec<usize>,
    real: Vec<f64>,
    int: Vec<i32>,
    boolean: Vec<i32>,
    record_slots: Vec<Slot>,
    columns: Vec<Column>,
    row: Vec<f64>,
    warnings: Vec<String>,
    start_values: Vec<Vec<(Variable, Value)>>,
}

impl Master {
    /// Instantiate every component, resolve names and plan the exchange. `record` lists the
    /// variables to record (empty: every output of every component).
    pub fn new(system: &System, record: &[VarRef]) -> Result<Master, MasterError> {
        let record_request = record;
        let n = system.components.len();
        if n == 0 {
            return Err(MasterError::Config("the system has no components".into()));
        }
        let mut index = HashMap::new();
        for (i, c) in system.components.iter().enumerate() {
            if index.insert(c.name.as_str(), i).is_some() {
                return Err(MasterError::Config(format!("two components are named '{}'", c.name)));
            }
        }
        let comp = |name: &str| {
            index.get(name).copied().ok_or_else(|| {
                MasterError::Config(format!(
                    "no component named '{name}' (components: {})",
                    system.components.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", ")
                ))
            })
        };
        let setup = |i: usize, source: FmuError| MasterError::Setup {
            component: system.components[i].name.clone(),
            source: Box::new(source),
        };
        let var = |i: usize, name: &str| -> Result<Variable, MasterError> {
            system.components[i].fmu.variable(name).cloned().map_err(|e| setup(i, e))
        };

        // Resolve connections and the dependency graph.
        let mut edges = vec![Vec::new(); n];
        let mut indeg = vec![0usize; n];
        // Connections from outputs without feedthrough: only a preference (see topological_order).
        let mut soft: Vec<(usize, usize)> = Vec::new();
        let mut resolved = Vec::new();
        let mut fed = HashMap::new();
        for c in &system.connections {
            let (a, b) = (comp(&c.from.0)?, comp(&c.to.0)?);
            let (va, vb) = (var(a, &c.from.1)?, var(b, &c.to.1)?);
            let (ba, bb) = (buf_of(va.ty), buf_of(vb.ty));
            if ba.is_none() || ba != bb {
                return Err(MasterError::Config(format!(
                    "connection {}.{} -> {}.{}: cannot connect a {} to a {}",
                    c.from.0, c.from.1, c.to.0, c.to.1, va.ty, vb.ty
                )));
            }
            if vb.causality != Causality::Input {
                return Err(MasterError::Config(format!(
                    "connection {}.{} -> {}.{}: the target is not an input",
                    c.from.0, c.from.1, c.to.0, c.to.1
                )));
            }
            if let Some(prev) = fed.insert((b, vb.vr, bb), c) {
                return Err(MasterError::Config(format!(
                    "input {}.{} is connected twice (from {}.{} and {}.{})",
                    c.to.0, c.to.1, prev.from.0, prev.from.1, c.from.0, c.from.1
                )));
            }
            // A source with direct feedthrough must be stepped (and read) before its target.
            if a != b && !va.has_no_feedthrough() && !edges[a].contains(&b) {
                edges[a].push(b);
                indeg[b] += 1;
            } else if a != b {
                soft.push((a, b));
            }
            resolved.push((a, va, b, vb));
        }
        let (order, warnings) = topological_order(&system.components, &edges, &mut indeg, &soft);

        // What to record: the request, or every output of every component.
        let single = n == 1;
        let col_name = |i: usize, v: &str| {
            if single {
                v.to_owned()
            } else {
                format!("{}.{}", system.components[i].name, v)
            }
        };
        let mut recorded: Vec<(usize, Variable)> = Vec::new();
        if record_request.is_empty() {
            for (i, c) in system.components.iter().enumerate() {
                recorded.extend(c.fmu.outputs().filter(|v| v.ty != VarType::String).map(|v| (i, v.clone())));
            }
        } else {
            for (cn, vn) in record_request {
                let i = comp(cn)?;
                let v = var(i, vn)?;
                if v.ty == VarType::String {
                    return Err(MasterError::Config(format!("cannot record String variable {cn}.{vn}")));
                }
                recorded.push((i, v));
            }
        }

        // Each component's fetched values (connection sources and recorded variables) get a
        // contiguous range of the shared buffer of their type, so one get call fills them.
        let mut fetch: Vec<Vec<Variable>> = vec![Vec::new(); n];
        let mut want = |i: usize, v: &Variable| {
            let b = buf_of(v.ty);
            if !fetch[i].iter().any(|f| f.vr == v.vr && buf_of(f.ty) == b) {
                fetch[i].push(v.clone());
            }
        };
        for (a, va, _, _) in &resolved {
            want(*a, va);
        }
        for (i, v) in &recorded {
            want(*i, v);
        }
        let mut io: Vec<Io> = (0..n).map(|_| Io::default()).collect();
        let mut slot_of = HashMap::new();
        let (mut nr, mut ni, mut nb) = (0usize, 0usize, 0usize);
        for (i, vars) in fetch.iter().enumerate() {
            io[i].out_real_at = nr;
            io[i].out_int_at = ni;
            io[i].out_bool_at = nb;
            for v in vars {
                let b = buf_of(v.ty).expect("String variables are filtered out above");
                let at = match b {
                    Buf::Real => {
                        io[i].out_real_vrs.push(v.vr);
                        nr += 1;
                        nr - 1
                    }
                    Buf::Int => {
                        io[i].out_int_vrs.push(v.vr);
                        ni += 1;
                        ni - 1
                    }
                    Buf::Bool => {
                        io[i].out_bool_vrs.push(v.vr);
                        nb += 1;
                        nb - 1
                    }
                };
                slot_of.insert((i, b, v.vr), Slot { buf: b, at });
            }
        }
        for (a, va, b, vb) in &resolved {
            let bt = buf_of(va.ty).expect("checked above");
            let src = slot_of[&(*a, bt, va.vr)].at;
            let d = &mut io[*b];
            match bt {
                Buf::Real => {
                    d.in_real_vrs.push(vb.vr);
                    d.in_real_src.push(src);
                    d.in_real_tmp.push(0.0);
                }
                Buf::Int => {
                    d.in_int_vrs.push(vb.vr);
                    d.in_int_src.push(src);
                    d.in_int_tmp.push(0);
                }
                Buf::Bool => {
                    d.in_bool_vrs.push(vb.vr);
                    d.in_bool_src.push(src);
                    d.in_bool_tmp.push(0);
                }
            }
        }
        let record_slots: Vec<Slot> =
            recorded.iter().map(|(i, v)| slot_of[&(*i, buf_of(v.ty).expect("checked"), v.vr)]).collect();
        let columns: Vec<Column> = recorded
            .iter()
            .map(|(i, v)| Column {
                name: col_name(*i, &v.name),
                kind: match v.ty {
                    VarType::Boolean => ColumnKind::Boolean,
                    VarType::Integer | VarType::Enumeration => ColumnKind::Integer,
                    _ => ColumnKind::Real,
                },
            })
            .collect();

        // Start values: resolved and checked now, applied in `initialize`.
        let mut start_values = Vec::with_capacity(n);
        for (i, c) in system.components.iter().enumerate() {
            let mut list = Vec::new();
            for (name, value) in &c.start_values {
                let v = var(i, name)?;
                let value = coerce(&v, *value).ok_or_else(|| {
                    MasterError::Config(format!(
                        "{}.{name}: a {} variable cannot take the value {value:?}",
                        c.name, v.ty
                    ))
                })?;
                if !v.settable_before_init() {
                    return Err(MasterError::Config(format!(
                        "{}.{name} cannot be given a start value (causality {:?}, initial {:?})",
                        c.name,
                        v.causality,
                        v.effective_initial()
                    )));
                }
                list.push((v, value));
            }
            start_values.push(list);
        }

        let mut instances = Vec::with_capacity(n);
        for (i, c) in system.components.iter().enumerate() {
            // On an error here the instances created so far are dropped: terminated and freed.
            instances.push(c.fmu.instantiate(&c.name).map_err(|e| setup(i, e))?);
        }
        let row = vec![0.0; columns.len()];
        Ok(Master {
            names: system.components.iter().map(|c| c.name.clone()).collect(),
            instances,
            io,
            order,
            real: vec![0.0; nr],
            int: vec![0; ni],
            boolean: vec![0; nb],
            record_slots,
            columns,
            row,
            warnings,
            start_values,
        })
    }

    /// Component names in execution order.
    pub fn order(&self) -> Vec<&str> {
        self.order.iter().map(|&i| self.names[i].as_str()).collect()
    }

    /// Notes from planning (an algebraic loop broken by declaration order, for example).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The recorded columns (without time).
    pub fn columns(&self) -> &[Column] {
        &self.columns
    }

    /// Direct access to one instance (a custom loop may set or read more variables).
    pub fn instance_mut(&mut self, component: &str) -> Option<&mut Instance> {
        let i = self.names.iter().position(|n| n == component)?;
        Some(&mut self.instances[i])
    }

    /// fmi2SetupExperiment, start values, initialization mode with the connected inputs
    /// propagated in execution order, exit initialization mode.
    pub fn initialize(&mut self, exp: &Experiment) -> Result<(), MasterError> {
        let t0 = exp.start_time;
        for i in 0..self.instances.len() {
            let inst = &mut self.instances[i];
            let err =
                |source| MasterError::Step { component: self.names[i].clone(), time: t0, source: Box::new(source) };
            // No stop time, as fmpy: an FMU must not depend on it.
            inst.setup_experiment(exp.tolerance, t0, None).map_err(err)?;
            for (v, value) in &self.start_values[i] {
                inst.set_value(v.vr, *value).map_err(err)?;
            }
        }
        for i in 0..self.instances.len() {
            let inst = &mut self.instances[i];
            inst.enter_initialization_mode().map_err(|source| MasterError::Step {
                component: self.names[i].clone(),
                time: t0,
                source: Box::new(source),
            })?;
        }
        // Initial values of every source first, then inputs in execution order.
        for i in 0..self.instances.len() {
            self.fetch(i).map_err(|source| MasterError::Step {
                component: self.names[i].clone(),
                time: t0,
                source: Box::new(source),
            })?;
        }
        for k in 0..self.order.len() {
            let c = self.order[k];
            self.set_inputs(c).and_then(|_| self.fetch(c)).map_err(|source| MasterError::Step {
                component: self.names[c].clone(),
                time: t0,
                source: Box::new(source),
            })?;
        }
        for i in 0..self.instances.len() {
            self.instances[i].exit_initialization_mode().and_then(|_| self.fetch(i)).map_err(|source| {
                MasterError::Step { component: self.names[i].clone(), time: t0, source: Box::new(source) }
            })?;
        }
        Ok(())
    }

    #[inline]
    fn set_inputs(&mut self, c: usize) -> Result<(), FmuError> {
        let io = &mut self.io[c];
        let inst = &mut self.instances[c];
        if !io.in_real_vrs.is_empty() {
            for (d, &s) in io.in_real_tmp.iter_mut().zip(&io.in_real_src) {
                *d = self.real[s];
            }
            inst.set_real(&io.in_real_vrs, &io.in_real_tmp)?;
        }
        if !io.in_int_vrs.is_empty() {
            for (d, &s) in io.in_int_tmp.iter_mut().zip(&io.in_int_src) {
                *d = self.int[s];
            }
            inst.set_integer(&io.in_int_vrs, &io.in_int_tmp)?;
        }
        if !io.in_bool_vrs.is_empty() {
            for (d, &s) in io.in_bool_tmp.iter_mut().zip(&io.in_bool_src) {
                *d = self.boolean[s];
            }
            inst.set_boolean(&io.in_bool_vrs, &io.in_bool_tmp)?;
        }
        Ok(())
    }

    #[inline]
    fn fetch(&mut self, c: usize) -> Result<(), FmuError> {
        let io = &self.io[c];
        let inst = &mut self.instances[c];
        if !io.out_real_vrs.is_empty() {
            let r = io.out_real_at..io.out_real_at + io.out_real_vrs.len();
            inst.get_real(&io.out_real_vrs, &mut self.real[r])?;
        }
        if !io.out_int_vrs.is_empty() {
            let r = io.out_int_at..io.out_int_at + io.out_int_vrs.len();
            inst.get_integer(&io.out_int_vrs, &mut self.int[r])?;
        }
        if !io.out_bool_vrs.is_empty() {
            let r = io.out_bool_at..io.out_bool_at + io.out_bool_vrs.len();
            inst.get_boolean(&io.out_bool_vrs, &mut self.boolean[r])?;
        }
        Ok(())
    }

    /// One Gauss-Seidel communication step from t to t + h. On error: the failing component's
    /// index and the FMU's error.
    #[inline]
    fn step_raw(&mut self, t: f64, h: f64) -> Result<(), (usize, FmuError)> {
        for k in 0..self.order.len() {
            let c = self.order[k];
            self.set_inputs(c).map_err(|e| (c, e))?;
            self.instances[c].do_step(t, h).map_err(|e| (c, e))?;
            self.fetch(c).map_err(|e| (c, e))?;
        }
        Ok(())
    }

    /// One communication step from t to t + h.
    pub fn step(&mut self, t: f64, h: f64) -> Result<(), MasterError> {
        self.step_raw(t, h).map_err(|(c, source)| MasterError::Step {
            component: self.names[c].clone(),
            time: t,
            source: Box::new(source),
        })
    }

    /// The recorded values as of the last step, in column order.
    pub fn current_row(&mut self) -> &[f64] {
        for (d, s) in self.row.iter_mut().zip(&self.record_slots) {
            *d = match s.buf {
                Buf::Real => self.real[s.at],
                Buf::Int => self.int[s.at] as f64,
                Buf::Bool => (self.boolean[s.at] != 0) as u8 as f64,
            };
        }
        &self.row
    }

    /// Initialize, step from start to stop, record, terminate. The instances are freed when the
    /// master is dropped (also on error).
    pub fn run(&mut self, exp: &Experiment) -> Result<(Recording, Outcome), MasterError> {
        let n = exp.steps()?;
        let every = exp.record_every.max(1) as u64;
        let mut rec = Recording::new(self.columns.clone());
        rec.reserve_rows((n / every + 2) as usize);
        self.initialize(exp)?;
        let t0 = exp.time(0);
        rec.push_row(t0, self.current_row());
        let mut outcome = Outcome::Completed;
        for k in 0..n {
            let t = exp.time(k);
            if let Err((c, e)) = self.step_raw(t, exp.step) {
                if e.status() == Some(Status::Discard) && self.instances[c].wants_to_terminate().unwrap_or(false) {
                    let log = match &e {
                        FmuError::Call(ce) => ce.log.iter().map(|m| m.to_string()).collect(),
                        _ => Vec::new(),
                    };
                    outcome = Outcome::TerminatedByFmu { component: self.names[c].clone(), time: t, log };
                    break;
                }
                return Err(MasterError::Step { component: self.names[c].clone(), time: t, source: Box::new(e) });
            }
            if (k + 1) % every == 0 || k + 1 == n {
                let t1 = exp.time(k + 1);
                rec.push_row(t1, self.current_row());
            }
        }
        self.terminate()?;
        Ok((rec, outcome))
    }

    /// fmi2Terminate every instance (reporting the first failure; all are attempted).
    pub fn terminate(&mut self) -> Result<(), MasterError> {
        let mut first = None;
        for i in 0..self.instances.len() {
            if let Err(source) = self.instances[i].terminate() {
                first.get_or_insert(MasterError::Step {
                    component: self.names[i].clone(),
                    time: f64::NAN,
                    source: Box::new(source),
                });
            }
        }
        first.map_or(Ok(()), Err)
    }
}

/// Build, run and drop a master: the whole simulation in one call.
pub fn simulate(system: &System, exp: &Experiment, record: &[VarRef]) -> Result<(Recording, Outcome), MasterError> {
    let mut m = Master::new(system, record)?;
    m.run(exp)
}

fn coerce(v: &Variable, value: Value) -> Option<Value> {
    match (v.ty, value) {
        (VarType::Real, Value::Real(_)) => Some(value),
        (VarType::Real, Value::Integer(i)) => Some(Value::Real(i as f64)),
        (VarType::Integer | VarType::Enumeration, Value::Integer(_)) => Some(value),
        (VarType::Integer | VarType::Enumeration, Value::Real(r)) if r.fract() == 0.0 && r.abs() < 2.2e9 => {
            Some(Value::Integer(r as i32))
        }
        (VarType::Boolean, Value::Boolean(_)) => Some(value),
        _ => None,
    }
}

/// Kahn's algorithm over the feedthrough edges. Among the ready components it prefers the one with
/// the fewest inputs still waiting on a component not yet run (connections from outputs without
/// feedthrough: running the source first still hands over a fresher value), then the one declared
/// first. A cycle left over (an algebraic loop with feedthrough both ways) is broken in
/// declaration order, with a warning.
fn topological_order(
    components: &[Component],
    edges: &[Vec<usize>],
    indeg: &mut [usize],
    soft: &[(usize, usize)],
) -> (Vec<usize>, Vec<String>) {
    let n = components.len();
    let mut done = vec![false; n];
    let mut order = Vec::with_capacity(n);
    let mut warnings = Vec::new();
    while order.len() < n {
        let waiting = |i: usize| soft.iter().filter(|&&(a, b)| b == i && !done[a]).count();
        let next = (0..n).filter(|&i| !done[i] && indeg[i] == 0).min_by_key(|&i| (waiting(i), i));
        let i = match next {
            Some(i) => i,
            None => {
                let rest: Vec<&str> = (0..n).filter(|&i| !done[i]).map(|i| components[i].name.as_str()).collect();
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
    (order, warnings)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_count_is_robust_to_rounding() {
        assert_eq!(Experiment::new(0.0, 1.0, 0.1).steps().unwrap(), 10);
        assert_eq!(Experiment::new(0.0, 1.0, 1e-4).steps().unwrap(), 10_000);
        assert_eq!(Experiment::new(0.0, 0.25, 0.1).steps().unwrap(), 2);
        assert_eq!(Experiment::new(0.0, 0.0, 0.1).steps().unwrap(), 0);
        assert!(Experiment::new(0.0, 1.0, 0.0).steps().is_err());
        assert!(Experiment::new(1.0, 0.0, 0.1).steps().is_err());
        assert!(Experiment::new(0.0, 1.0, f64::NAN).steps().is_err());
    }

    #[test]
    fn grid_has_no_drift() {
        let e = Experiment::new(0.0, 1000.0, 1e-4);
        let n = e.steps().unwrap();
        assert_eq!(e.time(n), 1000.0);
        // Accumulating h instead drifts (the reason for t_k = t0 + k*h).
        let mut t = 0.0;
        for _ in 0..n {
            t += e.step;
        }
        assert_ne!(t, 1000.0);
    }
}
