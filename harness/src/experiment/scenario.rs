//! Scenario files for `harness run` (TOML): the schema and its parsing.
//!
//! # Scenario schema
//!
//! Every key is optional unless marked; an unknown key anywhere is an error naming the key and
//! the file. Relative paths are relative to the scenario file's directory.
//!
//! ```toml
//! name = "fosmc-1hz"          # used in reports (default: the file stem)
//! duration = 2.0              # s, REQUIRED unless an SSP gives a stop time
//! step = 1e-4                 # s: the controller's sample time = the communication step (default 1e-4, or the SSP's)
//! start_time = 0.0            # s
//! scheme = "gauss-seidel"     # gauss-seidel | jacobi (crate::cosim documents both)
//! time_grid = "exact"         # exact (t0 + k h) | accumulate (t += h, OMSimulator's)
//! delay_samples = 0           # computation delay: u computed at t_k is applied from t_(k+d)
//! payload_g = 0.0             # payload on the stage in grams (the plant FMU's m_load, in kg)
//! params = "PARAMS.toml"      # identified stage (`harness identify`): a0..g7 of BOTH FMUs
//! controller_params = "tuned/fosmc.toml"   # a TUNED.toml (`harness tune`): its [controller] table
//! # trace.csv columns after `time`: x_ref dx_ref x_meas u_ctrl u e sigma h_hat u1 u2 phi_hat, or
//! # `component.variable` (any input or output: plant.x_true, controller.u1, reference.x_ref),
//! # or "*" for every input and output of every component. In row t: x_ref, dx_ref and x_meas
//! # (the reference's and the plant's outputs) are the values at t; u is what the plant got over
//! # the step ending at t (after the loop's clamp and slew limit and the delay), u_ctrl and
//! # e sigma h_hat u1 u2 phi_hat the controller's outputs of its last update (at t - step).
//! record = ["x_ref", "x_meas", "u", "e", "sigma"]   # default: every loop column
//! record_every = 1            # write every n-th row (metrics always use every row)
//! allow_unstable = false      # a plant with a0 >= 0 (unstable) is an error unless this is true
//!
//! [fmu]                       # default: <target>/fmu/PiezoStage.fmu and StageController.fmu
//! plant = "../target/fmu/PiezoStage.fmu"
//! controller = "../target/fmu/StageController.fmu"
//! # ssp = "closed_loop.ssp"   # instead: the SSP's components (`plant` and `controller`, and
//! #                           # optionally `trajectory`, a TrajectoryGenerator that is then the
//! #                           # reference) with their parameters, connections, step, stop time and
//! #                           # scheme (an SSP from OMSimulator runs as OMSimulator does: jacobi,
//! #                           # accumulate); `duration`, `step`, `start_time`, `scheme` and
//! #                           # `time_grid` given here override the SSP's
//!
//! [reference]                 # default: the paper's 1 Hz sine
//! kind = "sine"               # sine | triangle | steps | table
//! amplitude = 18.0            # sine: amplitude sin(2 pi frequency_hz t + phase) + offset, µm
//! frequency_hz = 1.0          # (default 1 Hz; below the Nyquist frequency 1 / (2 step))
//! phase = -1.5707963267948966
//! offset = 18.0
//! # triangle: vertices_um = [0, 20, 8, 36, 14, 28, 4, 16], segment_s = 0.2 (the defaults)
//! # steps:    points = [[0.0, 0.0], [0.05, 10.0]]   (value from each time on)
//! # table:    file = "ref.csv" (columns `time` and `x_ref` by name) or points = [[t, x], ...] (linear)
//!
//! [metrics]
//! start = 1.0                 # s: window start (default: one period of a sine or triangle, else t0)
//! end = 2.0                   # s: window end (default: the end of the run)
//! range_um = 36.0             # MAX % = max|e| / range_um * 100 (docs/design.md, "MAX % and the metric window")
//!
//! [plant]                     # plant FMU parameters by variable name (checked against the FMU):
//! flexure = true              # numbers, booleans, or enumeration item names as strings
//! noise_rms = 4.0
//!
//! [plant.inputs]              # plant inputs (or tunable parameters) driven over time, by name:
//! phi = { steps = [[0.0, 0.0], [1.0, 500.0]] }   # value from each time on (a disturbance step)
//! m_load = { steps = [[0.0, 0.0], [1.0, 0.5]] }  # a payload put on at 1 s (kg)
//! # or { points = [[t, v], ...] } (linear between the points, held outside), or a number
//! # (constant), or { points = "sched.csv" } / { steps = "sched.csv" } (a CSV file with columns
//! # `time` and the input's name: a long schedule). The value at t_k is what the plant gets over
//! # the step from t_k; the trace records each driven input as `plant.<name>`.
//! # ([controller.inputs] works the same way.)
//!
//! [controller]                # controller FMU parameters by name
//! algorithm = "FOSMC"         # PID | SMC | FOSMC | AFOSMC (or 1 | 2 | 3 | 4)
//! lambda = 10.0
//!
//! [hil]                       # the plant endpoint: fmu (default) | emulated | comedi, with
//! plant = "fmu"               # converters, scaling, faults, safety, rt: see `harness::hil`
//! ```
//!
//! Parameter precedence, lowest first: the FMU's start values, the SSP's values, `params`,
//! `payload_g`, `controller_params`, then the `[plant]` / `[controller]` tables, then
//! `--controller-params` of the command line. `--plant` and the other command-line
//! endpoint options override `[hil]`. The error is `e = x_ref - x_meas` (what the sensor reports,
//! against the reference at the same instant); metrics are RMS (eq. 41), MAX (eq. 42, in µm and %
//! of `range_um`) and MA (eq. 43) over the rows of the window.
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Result};
use piezo_models::trajectory::{ComplexTriangle, Trajectory};
use serde::{Deserialize, Serialize};

use crate::cosim::{Scheme, TimeGrid};
use crate::hil::HilConfig;

/// The step of a scenario that gives none (and of an SSP that gives none).
pub const DEFAULT_STEP: f64 = 1e-4;

/// The loop columns a scenario may record by their short names (see the schema for what each
/// holds in a row).
pub const LOOP_COLUMNS: [&str; 11] =
    ["x_ref", "dx_ref", "x_meas", "u_ctrl", "u", "e", "sigma", "h_hat", "u1", "u2", "phi_hat"];

/// A schedule from a CSV file: columns `time` and the input's `name` (read streaming, so a long
/// schedule costs its values' memory and no more).
fn schedule_file(path: &Path, name: &str) -> Result<Vec<(f64, f64)>> {
    let t = crate::record::read_table(path)?;
    let col = |n: &str| {
        t.column(n).ok_or_else(|| {
            anyhow!(
                "{}: no column named `{n}` (it has {}); a schedule needs columns `time` and `{name}`",
                path.display(),
                t.names.iter().map(|c| format!("`{c}`")).collect::<Vec<_>>().join(", ")
            )
        })
    };
    let (time, v) = (col("time")?, col(name)?);
    Ok(time.into_iter().zip(v).collect())
}

/// Largest scenario file: a TOML document costs about 60 times its size in memory while it is
/// parsed, so long schedules and reference tables go in CSV files (`file = ...`, `points = "F.csv"`).
pub const MAX_SCENARIO_BYTES: u64 = 1 << 20;

/// The key of a component table that holds its driven inputs (`[plant.inputs]`).
pub const INPUTS_KEY: &str = "inputs";

/// The driven inputs of a `[plant]` or `[controller]` table (`[plant.inputs]`), as signals of
/// time, by name; `table` names the table for messages, `base` is where a schedule's CSV file
/// (`{ points = "FILE.csv" }`) is read relative to.
pub fn input_schedules(tab: &toml::Table, table: &str, base: &Path) -> Result<Vec<(String, Trajectory)>> {
    let Some(v) = tab.get(INPUTS_KEY) else { return Ok(Vec::new()) };
    let inputs = v
        .as_table()
        .ok_or_else(|| anyhow!("[{table}.{INPUTS_KEY}] must be a table of input = signal, got a {}", v.type_str()))?;
    let points = |name: &str, key: &str, v: &toml::Value| -> Result<Vec<(f64, f64)>> {
        if let Some(file) = v.as_str() {
            return schedule_file(&base.join(file), name)
                .map_err(|e| anyhow!("[{table}.{INPUTS_KEY}] {name}.{key}: {e}"));
        }
        let bad = || {
            anyhow!(
                "[{table}.{INPUTS_KEY}] {name}.{key} must be a list of [time, value] pairs of numbers, or a CSV \
                 file's name"
            )
        };
        let num = |x: &toml::Value| x.as_float().or_else(|| x.as_integer().map(|i| i as f64));
        v.as_array()
            .ok_or_else(bad)?
            .iter()
            .map(|p| match p.as_array().map(|a| a.as_slice()) {
                Some([t, x]) => Ok((num(t).ok_or_else(bad)?, num(x).ok_or_else(bad)?)),
                _ => Err(bad()),
            })
            .collect()
    };
    let mut out = Vec::new();
    for (name, v) in inputs {
        let traj = match v {
            toml::Value::Float(_) | toml::Value::Integer(_) => {
                let x = v.as_float().or_else(|| v.as_integer().map(|i| i as f64)).expect("a number");
                Trajectory::Steps(vec![(0.0, x)])
            }
            toml::Value::Table(t) => {
                if let Some(k) = t.keys().find(|k| !matches!(k.as_str(), "steps" | "points")) {
                    bail!("[{table}.{INPUTS_KEY}] {name}: unknown key `{k}` (expected `steps` or `points`)");
                }
                match (t.get("steps"), t.get("points")) {
                    (Some(p), None) => Trajectory::Steps(points(name, "steps", p)?),
                    (None, Some(p)) => Trajectory::Table(points(name, "points", p)?),
                    _ => bail!("[{table}.{INPUTS_KEY}] {name}: give exactly one of `steps` or `points`"),
                }
            }
            _ => bail!(
                "[{table}.{INPUTS_KEY}] {name}: expected a number, {{ steps = [[t, v], ...] }} or {{ points = [[t, v], ...] }}, got a {}",
                v.type_str()
            ),
        };
        traj.validate().map_err(|e| anyhow!("[{table}.{INPUTS_KEY}] {name}: {e}"))?;
        out.push((name.clone(), traj));
    }
    Ok(out)
}

/// A scenario file (see the module documentation for the schema).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub duration: Option<f64>,
    /// The communication step; None: the SSP's, else [`DEFAULT_STEP`].
    #[serde(default)]
    pub step: Option<f64>,
    #[serde(default)]
    pub start_time: f64,
    #[serde(default)]
    pub scheme: Option<Scheme>,
    #[serde(default)]
    pub time_grid: Option<TimeGrid>,
    #[serde(default)]
    pub delay_samples: u32,
    #[serde(default)]
    pub payload_g: f64,
    #[serde(default)]
    pub params: Option<PathBuf>,
    /// A TUNED.toml whose `[controller]` table sets controller parameters.
    #[serde(default)]
    pub controller_params: Option<PathBuf>,
    #[serde(default)]
    pub record: Option<Vec<String>>,
    #[serde(default)]
    pub record_every: Option<u64>,
    /// Run a plant whose a0 >= 0 (an unstable stage), otherwise an error.
    #[serde(default)]
    pub allow_unstable: bool,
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
        #[serde(default = "one")]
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
fn one() -> f64 {
    1.0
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
                    let t = crate::record::read_table(&path).map_err(|e| anyhow!("reference table: {e}"))?;
                    let col = |n: &str| {
                        t.column(n).ok_or_else(|| {
                            anyhow!(
                                "reference table {}: no column named `{n}` (it has {}); the table needs columns `time` and `x_ref`",
                                path.display(),
                                t.names.iter().map(|c| format!("`{c}`")).collect::<Vec<_>>().join(", ")
                            )
                        })
                    };
                    let (time, x) = (col("time")?, col("x_ref")?);
                    Trajectory::Table(time.into_iter().zip(x).collect())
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
            step: None,
            start_time: 0.0,
            scheme: None,
            time_grid: None,
            delay_samples: 0,
            payload_g: 0.0,
            params: None,
            controller_params: None,
            record: None,
            record_every: None,
            allow_unstable: false,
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
        if path.is_file() && super::is_ssp(path) {
            bail!(
                "{} is an SSP, not a scenario file (TOML): `harness run` runs an SSP as it is; elsewhere give a \
                 scenario that names it ([fmu] ssp = \"{}\")",
                path.display(),
                path.file_name().map(|n| n.to_string_lossy()).unwrap_or_default()
            );
        }
        let len = std::fs::metadata(path).map(|m| if m.is_file() { m.len() } else { 0 }).unwrap_or(0);
        if len > MAX_SCENARIO_BYTES {
            bail!(
                "scenario {}: {len} bytes is more than the {} MiB a scenario file may have: put long schedules and \
                 reference tables in CSV files ([plant.inputs] NAME = {{ points = \"FILE.csv\" }} with columns \
                 `time` and NAME; [reference] kind = \"table\", file = \"FILE.csv\")",
                path.display(),
                MAX_SCENARIO_BYTES >> 20
            );
        }
        let text = crate::util::read_text(path, "scenario", MAX_SCENARIO_BYTES)?;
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

    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }
}

impl Scenario {
    /// The files this scenario names (resolved): FMUs, SSP, PARAMS.toml, controller parameters and a
    /// reference table. A command's output must be none of them.
    pub fn files(&self) -> Vec<PathBuf> {
        let mut v: Vec<&PathBuf> =
            [&self.fmu.plant, &self.fmu.controller, &self.fmu.ssp, &self.params, &self.controller_params]
                .into_iter()
                .flatten()
                .collect();
        if let Some(ReferenceSpec::Table { file: Some(f), .. }) = &self.reference {
            v.push(f);
        }
        v.into_iter().map(|p| self.resolve(p)).collect()
    }

    /// Apply a TUNED.toml given on the command line (`--controller-params`): its `[controller]`
    /// entries override the scenario's.
    pub fn apply_controller_params(&mut self, path: &Path) -> Result<()> {
        let t = crate::experiment::tune::read_controller_params(path)?;
        for (k, v) in t {
            self.controller.insert(k, v);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    /// The schema's ```toml block: in this module's documentation and in docs/harness.md, the same.
    fn toml_block(text: &str) -> String {
        let a = text.find("```toml\n").expect("a ```toml block") + "```toml\n".len();
        let b = a + text[a..].find("\n```").expect("the block's end");
        text[a..b].to_string()
    }

    #[test]
    fn the_readme_shows_the_schema_of_this_module() {
        let src = include_str!("scenario.rs");
        let doc: Vec<&str> = src
            .lines()
            .take_while(|l| l.starts_with("//!"))
            .map(|l| l.strip_prefix("//! ").unwrap_or(l.trim_start_matches("//!")))
            .collect();
        let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/harness.md")).unwrap();
        let at = readme.find("## Scenario files").expect("the scenario section of docs/harness.md");
        assert_eq!(
            toml_block(&readme[at..]),
            toml_block(&doc.join("\n")),
            "docs/harness.md's scenario schema drifted from harness/src/experiment/scenario.rs: copy the module's block"
        );
    }
}
