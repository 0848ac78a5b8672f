//! TrajectoryGenerator: the reference signals of the paper's experiments as an FMI 2.0 CS FMU, so the
//! closed loop can run as an SSP in OMSimulator. Outputs x_ref (µm) and dx_ref (µm/s); after
//! fmi2DoStep(t, h) they hold the reference at t + h (standard CS semantics), so a master that steps
//! this FMU after its consumers hands them the value at the consumers' step start.
#![forbid(unsafe_code)] // the C ABI is fmi_export's; only its macro's shims are unsafe
#![allow(non_snake_case)] // the library is named after its modelIdentifier, as FMI requires
use fmi_export::{units, EnumType, Model, ModelError, ModelInfo, ModelResult, VarType, Variability, Variable};
use piezo_models::trajectory::{ComplexTriangle, Trajectory};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub mod vr {
    pub const X_REF: u32 = 1;
    pub const DX_REF: u32 = 2;
    pub const KIND: u32 = 10;
    pub const AMPLITUDE: u32 = 11;
    pub const FREQUENCY: u32 = 12;
    pub const PHASE: u32 = 13;
    pub const OFFSET: u32 = 14;
    pub const SEGMENT: u32 = 20;
    pub const STEP_LOW: u32 = 30;
    pub const STEP_HIGH: u32 = 31;
    pub const STEP_PERIOD: u32 = 32;
}

macro_rules! par {
    ($name:literal, $vr:expr, $start:expr, $unit:literal, $d:literal) => {
        Variable::parameter($name, $vr, $start).variability(Variability::Fixed).unit($unit).describe($d)
    };
}

pub const VARIABLES: &[Variable] = &[
    Variable::output("x_ref", vr::X_REF).unit("um").no_feedthrough().describe("Reference position"),
    Variable::output("dx_ref", vr::DX_REF).unit("um/s").no_feedthrough().describe("Reference velocity"),
    Variable::fixed("kind", vr::KIND, VarType::Enumeration("TrajectoryKind"), 1.0).describe("Which signal"),
    par!("amplitude", vr::AMPLITUDE, 18.0, "um", "Sine amplitude (paper: 18)"),
    par!("frequency", vr::FREQUENCY, 1.0, "Hz", "Sine frequency (paper: 1, 50, 100)"),
    par!("phase", vr::PHASE, -std::f64::consts::FRAC_PI_2, "rad", "Sine phase (paper: -pi/2)"),
    par!("offset", vr::OFFSET, 18.0, "um", "Sine offset (paper: 18)"),
    par!("segment", vr::SEGMENT, 0.2, "s", "Complex triangle: time between vertices 0, 20, 8, 36, 14, 28, 4, 16 um")
        .min(1e-9),
    par!("step_low", vr::STEP_LOW, 0.0, "um", "Steps: low level"),
    par!("step_high", vr::STEP_HIGH, 18.0, "um", "Steps: high level"),
    par!("step_period", vr::STEP_PERIOD, 0.5, "s", "Steps: period of the low/high square wave").min(1e-9),
];

const KINDS: EnumType = EnumType {
    name: "TrajectoryKind",
    items: &[
        ("Sine", 1, "amplitude sin(2 pi frequency t + phase) + offset"),
        ("Triangle", 2, "the complex triangular wave (README)"),
        ("Steps", 3, "square wave between step_low and step_high"),
        ("Table", 4, "linear interpolation of resources/table.csv (columns time,x_ref)"),
    ],
};

const DOC: &str = r#"
<h2>Signals</h2>
<ul><li>Sine: amplitude sin(2 pi f t + phase) + offset; the paper's is 18 sin(2 pi f t - pi/2) + 18 um.</li>
<li>Triangle: periodic piecewise-linear wave through 0, 20, 8, 36, 14, 28, 4, 16 um, one vertex per `segment` s.</li>
<li>Steps: square wave, step_low for the first half of each step_period, step_high for the second.</li>
<li>Table: resources/table.csv, two columns time (s), x_ref (um), linear interpolation, held outside.</li></ul>
<p>After fmi2DoStep(t, h) the outputs are the reference at t + h.</p>
"#;

pub const INFO: ModelInfo = ModelInfo {
    model_name: "TrajectoryGenerator",
    model_identifier: "TrajectoryGenerator",
    guid: "{b7e4a912-2c6d-4f3e-8a1b-5d9c0e7f2a64}",
    description: "Reference trajectories for the piezo stage experiments (sine, complex triangle, steps, table)",
    version: env!("CARGO_PKG_VERSION"),
    units: &[units::UM, units::UM_PER_S, units::HZ, units::S, fmi_export::Unit::new("rad", 0, 0, 0, 0, 1.0)],
    enumerations: &[KINDS],
    log_categories: &[],
    variables: VARIABLES,
    default_experiment: (0.0, 1.0, 1e-4),
    documentation: DOC,
};

#[derive(Clone, Serialize, Deserialize)]
pub struct TrajectoryGenerator {
    kind: i32,
    amplitude: f64,
    frequency: f64,
    phase: f64,
    offset: f64,
    segment: f64,
    step_low: f64,
    step_high: f64,
    step_period: f64,
    /// resources/table.csv, read at instantiation.
    table: Option<Trajectory>,
    traj: Option<Trajectory>,
    out: (f64, f64),
}

impl TrajectoryGenerator {
    fn build(&self) -> Result<Trajectory, String> {
        let t = match self.kind {
            1 => Trajectory::Sine {
                amplitude: self.amplitude,
                frequency_hz: self.frequency,
                phase: self.phase,
                offset: self.offset,
            },
            2 => Trajectory::Triangle(ComplexTriangle { segment_s: self.segment, ..ComplexTriangle::default() }),
            3 => {
                let half = self.step_period / 2.0;
                // Enough square-wave periods for any run this FMU is used in; held after the last.
                let n = 20_000usize;
                let pts =
                    (0..2 * n).map(|i| (i as f64 * half, if i % 2 == 0 { self.step_low } else { self.step_high }));
                Trajectory::Steps(pts.collect())
            }
            4 => self.table.clone().ok_or("kind = Table but the FMU has no resources/table.csv")?,
            k => return Err(format!("kind {k} is not a TrajectoryKind")),
        };
        t.validate()?;
        Ok(t)
    }
}

impl Model for TrajectoryGenerator {
    const INFO: ModelInfo = INFO;
    fmi_export::plain_reals! { TrajectoryGenerator; vr::X_REF => out.0, vr::DX_REF => out.1 }

    fn instantiate(resources: Option<&Path>) -> ModelResult<Self> {
        let table = match resources.map(|r| r.join("table.csv")).filter(|p| p.is_file()) {
            Some(p) => {
                let text =
                    std::fs::read_to_string(&p).map_err(|e| ModelError::error(format!("{}: {e}", p.display())))?;
                Some(
                    Trajectory::table_from_csv(&text)
                        .map_err(|e| ModelError::error(format!("{}: {e}", p.display())))?,
                )
            }
            None => None,
        };
        let mut m = TrajectoryGenerator {
            kind: 1,
            amplitude: 0.0,
            frequency: 0.0,
            phase: 0.0,
            offset: 0.0,
            segment: 0.0,
            step_low: 0.0,
            step_high: 0.0,
            step_period: 0.0,
            table,
            traj: None,
            out: (0.0, 0.0),
        };
        // Start values come from the table: the one source of truth.
        fmi_export::apply_table_starts(&mut m)?;
        Ok(m)
    }

    fn get_real(&self, r: u32) -> f64 {
        match r {
            vr::X_REF => self.out.0,
            vr::DX_REF => self.out.1,
            vr::AMPLITUDE => self.amplitude,
            vr::FREQUENCY => self.frequency,
            vr::PHASE => self.phase,
            vr::OFFSET => self.offset,
            vr::SEGMENT => self.segment,
            vr::STEP_LOW => self.step_low,
            vr::STEP_HIGH => self.step_high,
            vr::STEP_PERIOD => self.step_period,
            _ => f64::NAN,
        }
    }

    fn set_real(&mut self, r: u32, v: f64) -> ModelResult {
        let slot = match r {
            vr::AMPLITUDE => &mut self.amplitude,
            vr::FREQUENCY => &mut self.frequency,
            vr::PHASE => &mut self.phase,
            vr::OFFSET => &mut self.offset,
            vr::SEGMENT => &mut self.segment,
            vr::STEP_LOW => &mut self.step_low,
            vr::STEP_HIGH => &mut self.step_high,
            vr::STEP_PERIOD => &mut self.step_period,
            _ => return Err(ModelError::error(format!("no settable Real variable {r}"))),
        };
        *slot = v;
        Ok(())
    }

    fn get_integer(&self, r: u32) -> i32 {
        if r == vr::KIND {
            self.kind
        } else {
            0
        }
    }

    fn set_integer(&mut self, r: u32, v: i32) -> ModelResult {
        if r != vr::KIND {
            return Err(ModelError::error(format!("no Integer variable {r}")));
        }
        self.kind = v;
        Ok(())
    }

    fn initialize(&mut self, start_time: f64) -> ModelResult {
        let t = self.build().map_err(|e| ModelError::error(format!("invalid parameters: {e}")))?;
        self.out = t.eval(start_time);
        self.traj = Some(t);
        Ok(())
    }

    fn do_step(&mut self, t: f64, h: f64) -> ModelResult {
        let traj = self.traj.as_ref().ok_or_else(|| ModelError::error("not initialised"))?;
        self.out = traj.eval(t + h);
        Ok(())
    }
}

fmi_export::export_fmu!(TrajectoryGenerator);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_reals_are_plain() {
        assert_eq!(fmi_export::check_plain_reals::<TrajectoryGenerator>(1e-4), Vec::<String>::new());
        assert_eq!(TrajectoryGenerator::PLAIN_REALS.len(), 2);
    }

    #[test]
    fn model_description_is_up_to_date() {
        fmi_export::xml::assert_committed::<TrajectoryGenerator>(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../modelDescription/TrajectoryGenerator.xml"
        ));
    }

    #[test]
    fn fmi3_model_description_is_up_to_date() {
        use fmi_export::xml3::{assert_committed3, check_table3, Interface};
        assert_eq!(check_table3(&INFO, None), Vec::<String>::new());
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../modelDescription/fmi3/TrajectoryGenerator.xml");
        assert_committed3::<TrajectoryGenerator>(path, Interface::CoSimulation);
    }

    #[test]
    fn table_is_valid() {
        assert_eq!(fmi_export::xml::check_table(&INFO), Vec::<String>::new());
    }

    #[test]
    fn outputs_after_a_step_are_the_reference_at_its_end() {
        let mut m = TrajectoryGenerator::instantiate(None).unwrap();
        m.initialize(0.0).unwrap();
        assert!((m.get_real(vr::X_REF) - 0.0).abs() < 1e-12, "paper sine starts at 0 um");
        m.do_step(0.0, 0.25).unwrap();
        let expect = Trajectory::paper_sine(1.0).eval(0.25);
        assert_eq!(m.get_real(vr::X_REF), expect.0);
        assert_eq!(m.get_real(vr::DX_REF), expect.1);
    }

    #[test]
    fn table_kind_reads_the_resource_and_fails_without_it() {
        let mut m = TrajectoryGenerator::instantiate(None).unwrap();
        m.set_integer(vr::KIND, 4).unwrap();
        assert!(m.initialize(0.0).unwrap_err().message.contains("table.csv"));
        let res = concat!(env!("CARGO_MANIFEST_DIR"), "/resources");
        let mut m = TrajectoryGenerator::instantiate(Some(Path::new(res))).unwrap();
        m.set_integer(vr::KIND, 4).unwrap();
        m.initialize(0.0).unwrap();
        m.do_step(0.0, 0.05).unwrap();
        assert!((m.get_real(vr::X_REF) - 5.0).abs() < 1e-12);
        assert!((m.get_real(vr::DX_REF) - 100.0).abs() < 1e-9);
    }
}
