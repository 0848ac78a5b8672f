//! Small test models for the export layer: every variable type, causality and variability the layer
//! handles, and models that panic, discard, fail or warn on demand.
#![allow(dead_code)]
use fmi_export::{
    units, Causality, EnumType, InputClock, Model, ModelError, ModelInfo, ModelResult, Status, Unit, VarType,
    Variability, Variable,
};
use serde::{Deserialize, Serialize};
use std::path::Path;

// ---------------------------------------------------------------------------------------------------------
// Basic: y = gain*u + offset (direct feedthrough), x' = factor(mode) * u while enabled (no feedthrough),
// count += n_sub per step, sqrt_u = sqrt(u) (NaN for u < 0: the layer must refuse to hand that out).

pub mod vr {
    pub const GAIN: u32 = 0; // Real tunable parameter
    pub const OFFSET: u32 = 1; // Real fixed parameter
    pub const U: u32 = 2; // Real input
    pub const Y: u32 = 3; // Real output, depends on u
    pub const X: u32 = 4; // Real output, no feedthrough
    pub const COUNT: u32 = 5; // Integer output
    pub const ENABLED: u32 = 6; // Boolean input
    pub const MODE: u32 = 7; // Enumeration fixed parameter
    pub const N_SUB: u32 = 8; // Integer tunable parameter, [1, 1000]
    pub const C: u32 = 9; // Real constant (local)
    pub const SQRT_U: u32 = 20; // Real output, after a gap in the value references
    pub const FLAG: u32 = 21; // Boolean tunable parameter
    pub const TICK: u32 = 100; // FMI 3.0 Scheduled Execution's input clock (not in the table)
}

pub const BASIC_GUID: &str = "{8c4e810f-3df3-4a00-8276-176fa3c9f000}";

const CONSTANT_C: Variable = {
    let mut v = Variable::output("c", vr::C).unit("um").describe("a constant");
    v.causality = Causality::Local;
    v.variability = Variability::Constant;
    v.start = Some(42.0);
    v
};

pub const MODE_TYPE: EnumType =
    EnumType { name: "Mode", items: &[("Slow", 1, "factor 1"), ("Fast", 2, "factor 10"), ("Frozen", 4, "factor 0")] };

pub const BASIC_VARIABLES: &[Variable] = &[
    Variable::parameter("gain", vr::GAIN, 2.0).describe("gain of y"),
    Variable::fixed("offset", vr::OFFSET, VarType::Real, 0.5).unit("um").min(-100.0).max(100.0),
    Variable::input("u", vr::U, 0.0).unit("V").describe("input <with> \"markup\" & 100%"),
    Variable::output("y", vr::Y).unit("um").depends_on(&["u"]),
    Variable::output("x", vr::X).unit("um").no_feedthrough(),
    Variable::output("count", vr::COUNT).ty(VarType::Integer).variability(Variability::Discrete).no_feedthrough(),
    Variable::input("enabled", vr::ENABLED, 1.0).ty(VarType::Boolean).variability(Variability::Discrete),
    Variable::fixed("mode", vr::MODE, VarType::Enumeration("Mode"), 1.0),
    Variable::parameter("n_sub", vr::N_SUB, 1.0).ty(VarType::Integer).min(1.0).max(1000.0),
    CONSTANT_C,
    Variable::output("sqrt_u", vr::SQRT_U).depends_on(&["u"]),
    Variable::parameter("flag", vr::FLAG, 0.0).ty(VarType::Boolean),
];

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Basic {
    pub gain: f64,
    pub offset: f64,
    pub u: f64,
    pub x: f64,
    pub count: i32,
    pub enabled: bool,
    pub mode: i32,
    pub n_sub: i32,
    pub flag: bool,
    pub t: f64,
}

impl Model for Basic {
    const INFO: ModelInfo = ModelInfo {
        model_name: "Basic",
        model_identifier: "Basic",
        guid: BASIC_GUID,
        description: "test model of the export layer",
        version: "1.0",
        units: &[units::V, units::UM, units::S],
        enumerations: &[MODE_TYPE],
        log_categories: &[("logModel", "messages of the model itself")],
        variables: BASIC_VARIABLES,
        default_experiment: (0.0, 1.0, 1e-3),
        documentation: "<p>test model</p>",
    };
    // u and x are plain fields; y and sqrt_u are computed, so they stay on the checked path.
    fmi_export::plain_reals! { Basic; vr::U => u, vr::X => x }
    // FMI 3.0 Scheduled Execution: each tick of `tick` is one step of 0.1.
    const SCHEDULED: Option<InputClock> =
        Some(InputClock { name: "tick", vr: vr::TICK, interval: 0.1, description: "test clock" });

    fn instantiate(_resources: Option<&Path>) -> ModelResult<Self> {
        Ok(Basic {
            gain: 2.0,
            offset: 0.5,
            u: 0.0,
            x: 0.0,
            count: 0,
            enabled: true,
            mode: 1,
            n_sub: 1,
            flag: false,
            t: 0.0,
        })
    }
    fn get_real(&self, r: u32) -> f64 {
        match r {
            vr::GAIN => self.gain,
            vr::OFFSET => self.offset,
            vr::U => self.u,
            vr::Y => self.gain * self.u + self.offset,
            vr::X => self.x,
            vr::C => 42.0,
            vr::SQRT_U => self.u.sqrt(),
            _ => f64::NAN,
        }
    }
    fn set_real(&mut self, r: u32, v: f64) -> ModelResult {
        match r {
            vr::GAIN => self.gain = v,
            vr::OFFSET => self.offset = v,
            vr::U => self.u = v,
            _ => return Err(ModelError::error(format!("Basic::set_real: vr {r}"))),
        }
        Ok(())
    }
    fn get_integer(&self, r: u32) -> i32 {
        match r {
            vr::COUNT => self.count,
            vr::MODE => self.mode,
            vr::N_SUB => self.n_sub,
            _ => i32::MIN,
        }
    }
    fn set_integer(&mut self, r: u32, v: i32) -> ModelResult {
        match r {
            vr::MODE => self.mode = v,
            vr::N_SUB => self.n_sub = v,
            _ => return Err(ModelError::error(format!("Basic::set_integer: vr {r}"))),
        }
        Ok(())
    }
    fn get_boolean(&self, r: u32) -> bool {
        match r {
            vr::ENABLED => self.enabled,
            vr::FLAG => self.flag,
            _ => false,
        }
    }
    fn set_boolean(&mut self, r: u32, v: bool) -> ModelResult {
        match r {
            vr::ENABLED => self.enabled = v,
            vr::FLAG => self.flag = v,
            _ => return Err(ModelError::error(format!("Basic::set_boolean: vr {r}"))),
        }
        Ok(())
    }
    fn initialize(&mut self, start_time: f64) -> ModelResult {
        if self.gain == 13.0 {
            return Err(ModelError::error("gain 13 is refused at initialisation"));
        }
        self.t = start_time;
        Ok(())
    }
    fn do_step(&mut self, t: f64, h: f64) -> ModelResult {
        let factor = match self.mode {
            1 => 1.0,
            2 => 10.0,
            _ => 0.0,
        };
        if self.enabled {
            self.x += factor * self.u * h;
        }
        self.count += self.n_sub;
        self.t = t + h;
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------------------
// Panicky: panics in do_step while `boom`, in set_real for p = 13, and at instantiation when the resources
// folder holds a file named `panic`.

pub const PANICKY_GUID: &str = "{8c4e810f-3df3-4a00-8276-176fa3c9f001}";

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Panicky {
    pub p: f64,
    pub y: f64,
    pub boom: bool,
}

impl Model for Panicky {
    const INFO: ModelInfo = ModelInfo {
        model_name: "Panicky",
        model_identifier: "Panicky",
        guid: PANICKY_GUID,
        description: "panics on demand",
        version: "1.0",
        units: &[],
        enumerations: &[],
        log_categories: &[],
        variables: &[
            Variable::parameter("p", 0, 1.0),
            Variable::output("y", 1),
            Variable::input("boom", 2, 0.0).ty(VarType::Boolean).variability(Variability::Discrete),
        ],
        default_experiment: (0.0, 1.0, 0.1),
        documentation: "<p>test model</p>",
    };
    fn instantiate(resources: Option<&Path>) -> ModelResult<Self> {
        if resources.is_some_and(|r| r.join("panic").exists()) {
            panic!("instantiate was told to panic");
        }
        Ok(Panicky { p: 1.0, y: 0.0, boom: false })
    }
    fn get_real(&self, r: u32) -> f64 {
        if r == 0 {
            self.p
        } else {
            self.y
        }
    }
    fn set_real(&mut self, _r: u32, v: f64) -> ModelResult {
        if v == 13.0 {
            panic!("set_real was told to panic");
        }
        self.p = v;
        Ok(())
    }
    fn get_boolean(&self, _r: u32) -> bool {
        self.boom
    }
    fn set_boolean(&mut self, _r: u32, v: bool) -> ModelResult {
        self.boom = v;
        Ok(())
    }
    fn initialize(&mut self, _t: f64) -> ModelResult {
        Ok(())
    }
    fn do_step(&mut self, t: f64, h: f64) -> ModelResult {
        if self.boom {
            let why = format!("do_step was told to panic at t = {t}");
            panic!("{why}");
        }
        self.y += self.p * h;
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------------------
// Failing: do_step discards a step longer than h_max, and fails with the status in `fail_with`
// (0 none, 1 warning, 3 error, 4 fatal): the paths of a model's own ModelError.

pub const FAILING_GUID: &str = "{8c4e810f-3df3-4a00-8276-176fa3c9f002}";

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Failing {
    /// The smallest y seen so far: +inf before the first step, a value JSON cannot carry.
    pub y_min: f64,
    pub h_max: f64,
    pub fail_with: i32,
    pub u: f64,
    pub y: f64,
}

impl Model for Failing {
    const INFO: ModelInfo = ModelInfo {
        model_name: "Failing",
        model_identifier: "Failing",
        guid: FAILING_GUID,
        description: "discards and fails on demand",
        version: "1.0",
        units: &[Unit::new("s", 0, 0, 1, 0, 1.0)],
        enumerations: &[],
        log_categories: &[],
        variables: &[
            Variable::parameter("h_max", 0, 0.1).unit("s"),
            Variable::parameter("fail_with", 1, 0.0).ty(VarType::Integer),
            Variable::input("u", 2, 1.0),
            Variable::output("y", 3).no_feedthrough(),
        ],
        default_experiment: (0.0, 1.0, 0.1),
        documentation: "<p>test model</p>",
    };
    fn instantiate(_resources: Option<&Path>) -> ModelResult<Self> {
        Ok(Failing { y_min: f64::INFINITY, h_max: 0.1, fail_with: 0, u: 1.0, y: 0.0 })
    }
    fn get_real(&self, r: u32) -> f64 {
        match r {
            0 => self.h_max,
            2 => self.u,
            _ => self.y,
        }
    }
    fn set_real(&mut self, r: u32, v: f64) -> ModelResult {
        match r {
            0 => self.h_max = v,
            _ => self.u = v,
        }
        Ok(())
    }
    fn get_integer(&self, _r: u32) -> i32 {
        self.fail_with
    }
    fn set_integer(&mut self, _r: u32, v: i32) -> ModelResult {
        self.fail_with = v;
        Ok(())
    }
    fn initialize(&mut self, _t: f64) -> ModelResult {
        Ok(())
    }
    fn do_step(&mut self, t: f64, h: f64) -> ModelResult {
        if h > self.h_max {
            return Err(ModelError::discard(format!("step {h} at t = {t} is longer than h_max {}", self.h_max)));
        }
        self.y += self.u * h;
        self.y_min = self.y_min.min(self.y);
        let status = match self.fail_with {
            1 => Status::Warning,
            3 => Status::Error,
            4 => Status::Fatal,
            _ => return Ok(()),
        };
        Err(ModelError { status, message: format!("asked to fail with {status:?}") })
    }
}
