//! What a model provides: its variable table (the one source of truth from which modelDescription.xml is
//! generated) and the [`Model`] trait of plain, safe Rust that the C shims in [`crate::abi`] call.
use serde::{de::DeserializeOwned, Serialize};
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VarType {
    Real,
    Integer,
    Boolean,
    /// An Enumeration of the named type in [`ModelInfo::enumerations`]; values travel as fmi2Integer.
    Enumeration(&'static str),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Causality {
    Parameter,
    CalculatedParameter,
    Input,
    Output,
    Local,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variability {
    Constant,
    Fixed,
    Tunable,
    Discrete,
    Continuous,
}

/// One row of a model's variable table.
#[derive(Clone, Copy, Debug)]
pub struct Variable {
    pub name: &'static str,
    pub vr: u32,
    pub ty: VarType,
    pub causality: Causality,
    pub variability: Variability,
    /// Start value (Booleans as 0/1, Integers and Enumerations as whole numbers). None for calculated
    /// variables: the standard forbids a start on `initial="calculated"`.
    pub start: Option<f64>,
    pub min: Option<f64>,
    pub max: Option<f64>,
    pub unit: Option<&'static str>,
    pub description: &'static str,
    /// For outputs: the inputs this output depends on directly. `Some(&[])` declares `dependencies=""`
    /// (no direct feedthrough), which keeps importers from seeing a false algebraic loop (docs/design.md, "FMI pitfalls").
    pub dependencies: Option<&'static [&'static str]>,
}

impl Variable {
    const fn base(name: &'static str, vr: u32, ty: VarType, causality: Causality, variability: Variability) -> Self {
        Variable {
            name,
            vr,
            ty,
            causality,
            variability,
            start: None,
            min: None,
            max: None,
            unit: None,
            description: "",
            dependencies: None,
        }
    }
    /// A tunable Real parameter.
    pub const fn parameter(name: &'static str, vr: u32, start: f64) -> Self {
        let mut v = Self::base(name, vr, VarType::Real, Causality::Parameter, Variability::Tunable);
        v.start = Some(start);
        v
    }
    /// A fixed (set before initialisation only) parameter of any type.
    pub const fn fixed(name: &'static str, vr: u32, ty: VarType, start: f64) -> Self {
        let mut v = Self::base(name, vr, ty, Causality::Parameter, Variability::Fixed);
        v.start = Some(start);
        v
    }
    pub const fn input(name: &'static str, vr: u32, start: f64) -> Self {
        let mut v = Self::base(name, vr, VarType::Real, Causality::Input, Variability::Continuous);
        v.start = Some(start);
        v
    }
    /// A continuous Real output, `initial="calculated"` (no start).
    pub const fn output(name: &'static str, vr: u32) -> Self {
        Self::base(name, vr, VarType::Real, Causality::Output, Variability::Continuous)
    }
    pub const fn ty(mut self, ty: VarType) -> Self {
        self.ty = ty;
        self
    }
    pub const fn variability(mut self, v: Variability) -> Self {
        self.variability = v;
        self
    }
    pub const fn unit(mut self, unit: &'static str) -> Self {
        self.unit = Some(unit);
        self
    }
    pub const fn describe(mut self, d: &'static str) -> Self {
        self.description = d;
        self
    }
    pub const fn min(mut self, m: f64) -> Self {
        self.min = Some(m);
        self
    }
    pub const fn max(mut self, m: f64) -> Self {
        self.max = Some(m);
        self
    }
    pub const fn depends_on(mut self, inputs: &'static [&'static str]) -> Self {
        self.dependencies = Some(inputs);
        self
    }
    /// Output with no direct feedthrough: `dependencies=""`.
    pub const fn no_feedthrough(self) -> Self {
        self.depends_on(&[])
    }
    pub fn is_settable(&self) -> bool {
        matches!(self.causality, Causality::Parameter | Causality::Input) && self.variability != Variability::Constant
    }
}

#[derive(Clone, Copy, Debug)]
pub struct Unit {
    pub name: &'static str,
    /// SI base-unit exponents (kg, m, s, A, K, mol, cd, rad) and factor, as in `<BaseUnit>`.
    pub kg: i32,
    pub m: i32,
    pub s: i32,
    pub a: i32,
    pub factor: f64,
}

impl Unit {
    pub const fn new(name: &'static str, kg: i32, m: i32, s: i32, a: i32, factor: f64) -> Self {
        Unit { name, kg, m, s, a, factor }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct EnumType {
    pub name: &'static str,
    /// (item name, value, description)
    pub items: &'static [(&'static str, i32, &'static str)],
}

/// Everything modelDescription.xml says about a model, as data.
#[derive(Clone, Copy, Debug)]
pub struct ModelInfo {
    pub model_name: &'static str,
    pub model_identifier: &'static str,
    pub guid: &'static str,
    pub description: &'static str,
    pub version: &'static str,
    pub units: &'static [Unit],
    pub enumerations: &'static [EnumType],
    /// (name, description); the export layer adds its own `logStatusError`, `logStatusWarning`, `logCalls`.
    pub log_categories: &'static [(&'static str, &'static str)],
    pub variables: &'static [Variable],
    /// (startTime, stopTime, stepSize) for `<DefaultExperiment>`.
    pub default_experiment: (f64, f64, f64),
    /// HTML fragment (equations, conventions) for documentation/index.html; the variable table is added.
    pub documentation: &'static str,
}

impl ModelInfo {
    pub fn variable(&self, vr: u32, ty: VarType) -> Option<&'static Variable> {
        let vars: &'static [Variable] = self.variables;
        vars.iter().find(|v| v.vr == vr && same_kind(v.ty, ty))
    }
    pub fn by_name(&self, name: &str) -> Option<&'static Variable> {
        let vars: &'static [Variable] = self.variables;
        vars.iter().find(|v| v.name == name)
    }
}

/// Enumerations travel through the Integer functions.
pub fn same_kind(a: VarType, b: VarType) -> bool {
    let int_like = |t| matches!(t, VarType::Integer | VarType::Enumeration(_));
    a == b || (int_like(a) && int_like(b))
}

/// An error a model reports; the export layer logs `message` and returns `status`.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelError {
    pub status: crate::Status,
    pub message: String,
}

impl ModelError {
    pub fn error(message: impl Into<String>) -> Self {
        ModelError { status: crate::Status::Error, message: message.into() }
    }
    pub fn discard(message: impl Into<String>) -> Self {
        ModelError { status: crate::Status::Discard, message: message.into() }
    }
}

impl From<String> for ModelError {
    fn from(message: String) -> Self {
        ModelError::error(message)
    }
}

pub type ModelResult<T = ()> = Result<T, ModelError>;

/// A co-simulation model: physics behind a variable table. Every method is ordinary safe Rust; the
/// export layer has already checked the FMI state, the value reference, its type and causality, and that a
/// Real is finite, before it calls `set_*`.
///
/// `Clone` gives fmi2GetFMUstate, serde gives fmi2SerializeFMUstate: keep every bit of state in the struct.
pub trait Model: Clone + Serialize + DeserializeOwned + 'static {
    const INFO: ModelInfo;

    /// A model with every variable at its start value. `resources` is the unpacked FMU's resources folder.
    fn instantiate(resources: Option<&Path>) -> ModelResult<Self>;

    fn get_real(&self, vr: u32) -> f64;
    fn set_real(&mut self, vr: u32, value: f64) -> ModelResult;
    fn get_integer(&self, _vr: u32) -> i32 {
        0
    }
    fn set_integer(&mut self, vr: u32, _value: i32) -> ModelResult {
        Err(ModelError::error(format!("no Integer variable with value reference {vr}")))
    }
    fn get_boolean(&self, _vr: u32) -> bool {
        false
    }
    fn set_boolean(&mut self, vr: u32, _value: bool) -> ModelResult {
        Err(ModelError::error(format!("no Boolean variable with value reference {vr}")))
    }

    /// fmi2ExitInitializationMode: check the parameters together and compute initial outputs.
    fn initialize(&mut self, start_time: f64) -> ModelResult;

    /// Advance from `t` to `t + h`. Inputs were set for this step; outputs must be valid afterwards.
    fn do_step(&mut self, t: f64, h: f64) -> ModelResult;

    /// Real inputs and outputs that are plain `f64` fields of the model, as (value reference, byte
    /// offset in `Self`), written with [`plain_reals!`]. Between steps (state stepComplete) the
    /// export layer reads and writes these fields directly, without calling `get_real`/`set_real`:
    /// the per-step traffic of a co-simulation then costs a few loads and stores. The model promises
    /// that in that state `set_real` of such a variable is exactly a store to the field and `get_real`
    /// a load from it ([`crate::check_plain_reals`] tests this). Default: none.
    ///
    /// The offsets are memory-safety critical, so safe code cannot make a [`PlainReals`] with a wrong
    /// one: [`plain_reals!`] builds it after checking every field, and the only other way is the
    /// `unsafe` [`PlainReals::new_unchecked`].
    const PLAIN_REALS: PlainReals<Self> = PlainReals::NONE;

    /// FMI 3.0 Scheduled Execution: the periodic input clock whose every tick is one model partition, a
    /// `do_step(t, interval)` (so one activation computes what one co-simulation step of that length
    /// does). None: the model is exported for Co-Simulation only.
    const SCHEDULED: Option<InputClock> = None;
}

/// The input clock of a Scheduled Execution FMU (FMI 3.0 section 5): constant interval, one model
/// partition. It is an interface variable of the export layer, not of the table (FMI 2.0 has no clocks).
#[derive(Clone, Copy, Debug)]
pub struct InputClock {
    pub name: &'static str,
    pub vr: u32,
    /// The clock's interval (`intervalDecimal`), in seconds.
    pub interval: f64,
    pub description: &'static str,
}

/// The table of [`Model::PLAIN_REALS`]: (value reference, byte offset of an `f64` field in `M`).
///
/// The export layer loads and stores raw `f64`s at these offsets with no check per call, so a wrong
/// offset would corrupt memory. Safe code can only get an empty table ([`PlainReals::NONE`]) or one
/// from [`plain_reals!`], which proves at compile time that each path names an `f64` field of `M` and
/// takes its offset from `offset_of!`. The type parameter ties a table to its model: a table built
/// for one model type cannot be handed to another.
///
/// None of these compiles:
/// ```compile_fail,E0133
/// # use fmi_export::model::PlainReals;
/// struct M { x: f64 }
/// const T: PlainReals<M> = PlainReals::new_unchecked(&[(0, 0)]); // unsafe fn: needs `unsafe`
/// ```
/// ```compile_fail,E0451
/// # use fmi_export::model::PlainReals;
/// struct M { x: f64 }
/// const T: PlainReals<M> = PlainReals { entries: &[(0, 0)], model: std::marker::PhantomData }; // private
/// ```
/// ```compile_fail,E0308
/// # use fmi_export::model::PlainReals;
/// struct A { x: f64 }
/// struct B { v: Vec<u8> }
/// const TA: PlainReals<A> = PlainReals::NONE;
/// const TB: PlainReals<B> = TA; // another model's table: a type error
/// ```
pub struct PlainReals<M> {
    entries: &'static [(u32, usize)],
    model: std::marker::PhantomData<fn() -> M>,
}

impl<M> PlainReals<M> {
    /// No plain reals: every get and set goes the checked way.
    pub const NONE: Self = PlainReals { entries: &[], model: std::marker::PhantomData };

    /// A table from raw (value reference, byte offset) pairs. Use [`plain_reals!`], which calls this
    /// after checking every entry.
    ///
    /// # Safety
    /// Every offset must be the byte offset, from the start of `M`, of a field of type `f64` that is
    /// stored inline in `M` (in `M` itself or in a struct or tuple field of `M`, never behind a
    /// pointer, a `Box`, an enum or a union), so that an `f64` load or store at `(m as *const M as
    /// *const u8).add(offset)` is in bounds, aligned and touches exactly that field of `m`. The value
    /// references are not a safety matter: [`crate::check_plain_reals`] checks what they mean.
    #[doc(hidden)]
    pub const unsafe fn new_unchecked(entries: &'static [(u32, usize)]) -> Self {
        PlainReals { entries, model: std::marker::PhantomData }
    }

    /// The (value reference, byte offset) pairs.
    pub const fn entries(&self) -> &'static [(u32, usize)] {
        self.entries
    }

    pub const fn len(&self) -> usize {
        self.entries.len()
    }

    pub const fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

// By hand: derives would require `M: Clone` / `M: Debug`, which the table does not need.
impl<M> Clone for PlainReals<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M> Copy for PlainReals<M> {}
impl<M> std::fmt::Debug for PlainReals<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("PlainReals").field(&self.entries).finish()
    }
}

/// Sets every parameter and input of `m` to its start value in `M::INFO`: the table is the one source of
/// truth for defaults, so a model's `instantiate` starts from a zeroed struct and calls this.
pub fn apply_table_starts<M: Model>(m: &mut M) -> ModelResult {
    for v in M::INFO.variables.iter().filter(|v| v.is_settable()) {
        let s = v.start.unwrap_or(0.0);
        match v.ty {
            VarType::Real => m.set_real(v.vr, s)?,
            VarType::Boolean => m.set_boolean(v.vr, s != 0.0)?,
            VarType::Integer | VarType::Enumeration(_) => m.set_integer(v.vr, s as i32)?,
        }
    }
    Ok(())
}

/// Declares [`Model::PLAIN_REALS`] inside `impl Model for T`: `plain_reals! { T; vr::U => inp.u,
/// vr::X => out.x }`. Each path must name an `f64` field of `T` (checked at compile time); offsets come
/// from `core::mem::offset_of!`, so they cannot be wrong. The table is a `PlainReals<T>`, so `T` must be
/// the implementing type (anything else is a type error).
#[macro_export]
macro_rules! plain_reals {
    ($t:ty; $($vr:expr => $($f:tt).+),* $(,)?) => {
        const PLAIN_REALS: $crate::model::PlainReals<$t> = {
            const ENTRIES: &[(u32, usize)] = &[$(($vr, {
                // The path is a field of type f64 reached without a deref: `&m.path` type-checks as
                // `&f64` only for an f64 (a Box or a reference would auto-deref here, but offset_of!
                // below refuses to go through them), and offset_of! refuses enum and union fields.
                const _: fn(&$t) -> &f64 = |m: &$t| &m.$($f).+;
                ::core::mem::offset_of!($t, $($f).+)
            })),*];
            // SAFETY: each offset is offset_of! of a path the line above proved to be an inline f64
            // field of $t (new_unchecked's contract).
            unsafe { $crate::model::PlainReals::<$t>::new_unchecked(ENTRIES) }
        };
    };
}

/// Maps each Real value reference to its place in a model struct, once, for both get and set:
/// `real_fields! { s; vr::U => s.u, vr::A0 => s.cfg.a0 }` defines `real_get(&self, vr) -> Option<f64>`
/// and `real_mut(&mut self, vr) -> Option<&mut f64>`.
#[macro_export]
macro_rules! real_fields {
    ($s:ident; $($vr:expr => $e:expr),* $(,)?) => {
        fn real_get(&self, r: u32) -> Option<f64> {
            let $s = self;
            $(if r == $vr { return Some($e); })*
            None
        }
        fn real_mut(&mut self, r: u32) -> Option<&mut f64> {
            let $s = self;
            $(if r == $vr { return Some(&mut $e); })*
            None
        }
    };
}
