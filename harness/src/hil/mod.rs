//! Hardware in the loop (docs/design.md, "DAQ and real time"): the emulated DAQ card and its shared-memory
//! mailbox, the Comedi backend, the real-time helpers and the safety monitor, plus the scenario's
//! `[hil]` table ([`HilConfig`]) and the `--plant` command-line options ([`PlantArgs`]) that
//! `harness run` and `harness paper` flatten into their arguments.
//!
//! Scenario example (every key optional; these are the defaults unless noted):
//! ```toml
//! [hil]
//! plant = "emulated"        # fmu | emulated | comedi   (default fmu)
//! device = "/dev/comedi0"   # comedi device, or the mailbox of a running emulator for `emulated`
//! clock = "lock-step"       # lock-step | wall (comedi is always wall)
//! profile = "pci1710"       # emulated converters: pci1710 (12 bit) | pci1716 (alias 16bit)
//! [hil.scaling]
//! sensor_gain_um_per_v = 4.0
//! sensor_offset_um = 0.0
//! dac_gain = 1.0
//! dac_offset_v = 0.0
//! [hil.comedi]
//! ai_range = 4              # PCI-1710: +-10 V
//! ao_range = 1              # PCI-1710: 0-10 V
//! [hil.faults]              # emulator only
//! noise_nm = 0.0
//! stall_at = 5000
//! [hil.safety]
//! u_max = 10.0
//! [hil.rt]
//! sched_fifo = true
//! ```
pub mod comedi;
pub mod convert;
pub mod emulator;
// The runtime pieces the HIL endpoints share with the core, at their old paths.
pub use crate::runtime::{rt, safety, shm};

use std::path::PathBuf;

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};

use crate::endpoint::{ClockMode, PlantEndpoint, Scaling};
pub use convert::ConverterProfile;
pub use safety::SafetyConfig;

/// Which plant the loop talks to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum PlantKind {
    #[default]
    Fmu,
    Emulated,
    Comedi,
}

/// Comedi subdevices, channels and ranges. `None` subdevice = the first of its type
/// (comedi_find_subdevice_by_type). Defaults are the PCI-1710 profile: AI
/// subdevice 0 range 4 (+-10 V), AO subdevice 1 range 1 (0-10 V), ground reference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ComediConfig {
    /// Library to load (default `libcomedi.so.0`; env `HARNESS_COMEDI_LIB` overrides it).
    pub library: Option<PathBuf>,
    pub ai_subdevice: Option<u32>,
    pub ai_channel: u32,
    pub ai_range: u32,
    pub ao_subdevice: Option<u32>,
    pub ao_channel: u32,
    pub ao_range: u32,
    /// Analog reference: 0 ground, 1 common, 2 differential, 3 other (comedi AREF_*).
    pub aref: u32,
}

impl Default for ComediConfig {
    fn default() -> Self {
        ComediConfig {
            library: None,
            ai_subdevice: None,
            ai_channel: 0,
            ai_range: 4,
            ao_subdevice: None,
            ao_channel: 0,
            ao_range: 1,
            aref: 0,
        }
    }
}

/// Faults the emulator injects (sample indices are controller samples).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultConfig {
    /// Seed of the noise, jitter and drop generators (runs are repeatable per seed).
    pub seed: u64,
    /// Gaussian sensor noise, nm RMS, added before the ADC.
    pub noise_nm: f64,
    /// Fixed latency of the reading, in samples (the ADC returns x at k - latency).
    pub latency_samples: u32,
    /// Extra random latency, uniform in 0..=jitter_samples per sample.
    pub jitter_samples: u32,
    /// Probability that a sample is dropped (no conversion delivered).
    pub drop_probability: f64,
    /// A burst of `drop_count` dropped samples starting at this sample.
    pub drop_at: Option<u64>,
    pub drop_count: u64,
    /// From this sample on the ADC keeps returning the same code.
    pub stuck_at: Option<u64>,
    /// At this sample the ADC returns its full-scale code (out of range).
    pub out_of_range_at: Option<u64>,
    /// From this sample on the emulator stops answering.
    pub stall_at: Option<u64>,
}

impl Default for FaultConfig {
    fn default() -> Self {
        FaultConfig {
            seed: 1,
            noise_nm: 0.0,
            latency_samples: 0,
            jitter_samples: 0,
            drop_probability: 0.0,
            drop_at: None,
            drop_count: 0,
            stuck_at: None,
            out_of_range_at: None,
            stall_at: None,
        }
    }
}

impl FaultConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.noise_nm.is_finite() && self.noise_nm >= 0.0) {
            return Err(format!("faults.noise_nm must be >= 0, got {}", self.noise_nm));
        }
        if !(0.0..=1.0).contains(&self.drop_probability) {
            return Err(format!("faults.drop_probability must be in [0, 1], got {}", self.drop_probability));
        }
        if self.latency_samples + self.jitter_samples > 10_000 {
            return Err("faults.latency_samples + jitter_samples must be at most 10000".into());
        }
        Ok(())
    }
}

/// Converter profile by name, or spelled out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ProfileSpec {
    Name(String),
    Custom(ConverterProfile),
}

impl Default for ProfileSpec {
    fn default() -> Self {
        ProfileSpec::Name("pci1710".into())
    }
}

impl ProfileSpec {
    pub fn resolve(&self) -> Result<ConverterProfile, String> {
        match self {
            ProfileSpec::Name(n) => ConverterProfile::by_name(n),
            ProfileSpec::Custom(p) => p.validate().map(|_| p.clone()),
        }
    }
}

/// The emulator process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmulatorOptions {
    /// Executable to start as `EXE daq-emulator ...` (default: the running harness).
    pub exe: Option<PathBuf>,
    /// Plant FMU the emulator runs (default: target/fmu/PiezoStage.fmu if it exists, else the
    /// pure model from piezo-models).
    pub plant_fmu: Option<PathBuf>,
    /// Plant FMU parameters `[[name, value], ...]` set before initialisation (`harness run` fills them
    /// from the scenario's `[plant]` table, `params` and `payload_g`).
    pub plant_params: Vec<(String, f64)>,
    /// Time the harness waits for one lock-step answer, or for a fresh wall-clock sample, before
    /// it declares a `no_answer` fault.
    pub answer_timeout_s: f64,
}

// Written out so that a partial `[hil.emulator]` table keeps the 2 s answer timeout.
impl Default for EmulatorOptions {
    fn default() -> Self {
        EmulatorOptions { exe: None, plant_fmu: None, plant_params: Vec::new(), answer_timeout_s: 2.0 }
    }
}

/// The scenario's `[hil]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HilConfig {
    pub plant: PlantKind,
    /// Comedi device file (`comedi`), or the mailbox of an emulator started by hand (`emulated`).
    pub device: Option<String>,
    pub clock: ClockMode,
    pub profile: ProfileSpec,
    pub scaling: Scaling,
    pub comedi: ComediConfig,
    pub faults: FaultConfig,
    pub safety: SafetyConfig,
    pub rt: rt::RtConfig,
    pub emulator: EmulatorOptions,
}

impl Default for HilConfig {
    fn default() -> Self {
        HilConfig {
            plant: PlantKind::Fmu,
            device: None,
            clock: ClockMode::LockStep,
            profile: ProfileSpec::default(),
            scaling: Scaling::default(),
            comedi: ComediConfig::default(),
            faults: FaultConfig::default(),
            safety: SafetyConfig::default(),
            rt: rt::RtConfig::default(),
            emulator: EmulatorOptions::default(),
        }
    }
}

impl HilConfig {
    /// Check every field; the message names the field.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.scaling.validate().map_err(anyhow::Error::msg)?;
        self.faults.validate().map_err(anyhow::Error::msg)?;
        self.safety.validate().map_err(anyhow::Error::msg)?;
        self.profile.resolve().map_err(anyhow::Error::msg)?;
        if !(self.emulator.answer_timeout_s.is_finite() && self.emulator.answer_timeout_s > 0.0) {
            bail!("hil.emulator.answer_timeout_s must be > 0, got {}", self.emulator.answer_timeout_s);
        }
        if self.plant == PlantKind::Comedi && self.device.is_none() {
            bail!("hil.plant = \"comedi\" needs hil.device (for example \"/dev/comedi0\")");
        }
        Ok(())
    }

    /// Parse a scenario's `[hil]` table from TOML text (the whole scenario or just the table).
    pub fn from_toml_str(text: &str) -> anyhow::Result<HilConfig> {
        #[derive(Deserialize)]
        struct Wrapper {
            hil: Option<toml::Value>,
        }
        let w: Wrapper = toml::from_str(text).context("parsing the scenario TOML")?;
        let cfg = match w.hil {
            Some(v) => v.try_into::<HilConfig>().context("in the scenario's [hil] table")?,
            None => HilConfig::default(),
        };
        cfg.validate()?;
        Ok(cfg)
    }
}

/// `--plant` as given on the command line.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantSpec {
    Fmu,
    /// Start an emulator child (`None`) or attach to the mailbox of one started by hand.
    Emulated(Option<String>),
    Comedi(String),
}

impl std::str::FromStr for PlantSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (kind, rest) = match s.split_once(':') {
            Some((k, r)) => (k, Some(r)),
            None => (s, None),
        };
        match (kind, rest) {
            ("fmu", None) => Ok(PlantSpec::Fmu),
            ("emulated", r) => Ok(PlantSpec::Emulated(r.map(str::to_string))),
            ("comedi", Some(dev)) if !dev.is_empty() => Ok(PlantSpec::Comedi(dev.to_string())),
            ("comedi", _) => Ok(PlantSpec::Comedi("/dev/comedi0".into())),
            _ => Err(format!(
                "unknown plant `{s}` (expected fmu, emulated, emulated:/dev/shm/NAME or comedi:/dev/comediN)"
            )),
        }
    }
}

/// The plant options of `harness run` and `harness paper` (their command-line form is in
/// `cli::plant_args`).
/// Each overrides the scenario's `[hil]` table.
#[derive(Debug, Clone, Default)]
pub struct PlantArgs {
    /// Plant endpoint: fmu (default), emulated, emulated:/dev/shm/NAME, comedi:/dev/comedi0
    pub plant: Option<PlantSpec>,
    /// Clock of the emulated DAQ: lock-step or wall
    pub clock: Option<ClockMode>,
    /// Converter profile of the emulated DAQ: pci1710 (12 bit) or pci1716 / 16bit
    pub daq_profile: Option<String>,
    /// Comedi analog-input subdevice (default: first AI subdevice)
    pub ai_subdevice: Option<u32>,
    pub ai_channel: Option<u32>,
    /// Comedi AI range index (PCI-1710: 4 = +-10 V)
    pub ai_range: Option<u32>,
    pub ao_subdevice: Option<u32>,
    pub ao_channel: Option<u32>,
    /// Comedi AO range index (PCI-1710: 1 = 0-10 V)
    pub ao_range: Option<u32>,
    /// Sensor gain, µm per ADC volt
    pub sensor_gain: Option<f64>,
    /// Sensor offset, µm at 0 V
    pub sensor_offset: Option<f64>,
    /// DAC volts per controller volt
    pub dac_gain: Option<f64>,
    /// DAC volts at controller 0 V
    pub dac_offset: Option<f64>,
    /// Path of libcomedi (default libcomedi.so.0, env HARNESS_COMEDI_LIB)
    pub comedi_lib: Option<PathBuf>,
    /// Emulator fault or option, NAME=VALUE (keys of [hil.faults]; repeatable)
    pub faults: Vec<String>,
    /// Do not ask for SCHED_FIFO, mlockall or CPU affinity
    pub no_rt: bool,
}

impl PlantArgs {
    /// The scenario's `[hil]` with the command line's overrides applied, validated.
    pub fn apply(&self, base: &HilConfig) -> anyhow::Result<HilConfig> {
        let mut c = base.clone();
        match &self.plant {
            None => {}
            Some(PlantSpec::Fmu) => c.plant = PlantKind::Fmu,
            Some(PlantSpec::Emulated(dev)) => {
                c.plant = PlantKind::Emulated;
                c.device = dev.clone();
            }
            Some(PlantSpec::Comedi(dev)) => {
                c.plant = PlantKind::Comedi;
                c.device = Some(dev.clone());
            }
        }
        if let Some(m) = self.clock {
            c.clock = m;
        }
        if let Some(p) = &self.daq_profile {
            c.profile = ProfileSpec::Name(p.clone());
        }
        let cc = &mut c.comedi;
        if self.ai_subdevice.is_some() {
            cc.ai_subdevice = self.ai_subdevice;
        }
        if self.ao_subdevice.is_some() {
            cc.ao_subdevice = self.ao_subdevice;
        }
        cc.ai_channel = self.ai_channel.unwrap_or(cc.ai_channel);
        cc.ai_range = self.ai_range.unwrap_or(cc.ai_range);
        cc.ao_channel = self.ao_channel.unwrap_or(cc.ao_channel);
        cc.ao_range = self.ao_range.unwrap_or(cc.ao_range);
        if self.comedi_lib.is_some() {
            cc.library = self.comedi_lib.clone();
        }
        let s = &mut c.scaling;
        s.sensor_gain_um_per_v = self.sensor_gain.unwrap_or(s.sensor_gain_um_per_v);
        s.sensor_offset_um = self.sensor_offset.unwrap_or(s.sensor_offset_um);
        s.dac_gain = self.dac_gain.unwrap_or(s.dac_gain);
        s.dac_offset_v = self.dac_offset.unwrap_or(s.dac_offset_v);
        if self.no_rt {
            c.rt = rt::RtConfig::disabled();
        }
        c.faults = apply_overrides(&c.faults, &self.faults).context("in --fault")?;
        self.check_applicable(c.plant)?;
        c.validate()?;
        Ok(c)
    }

    /// Options that do not apply to the chosen plant are errors (rather than silently nothing).
    fn check_applicable(&self, kind: PlantKind) -> anyhow::Result<()> {
        let plant = match kind {
            PlantKind::Fmu => "--plant fmu (the simulated plant FMU)",
            PlantKind::Emulated => "--plant emulated",
            PlantKind::Comedi => "--plant comedi",
        };
        let comedi = [
            ("--ai-subdevice", self.ai_subdevice.is_some()),
            ("--ai-channel", self.ai_channel.is_some()),
            ("--ai-range", self.ai_range.is_some()),
            ("--ao-subdevice", self.ao_subdevice.is_some()),
            ("--ao-channel", self.ao_channel.is_some()),
            ("--ao-range", self.ao_range.is_some()),
            ("--comedi-lib", self.comedi_lib.is_some()),
        ];
        let emulator = [
            ("--fault", !self.faults.is_empty()),
            ("--daq-profile", self.daq_profile.is_some()),
            ("--clock", self.clock.is_some()),
        ];
        let daq = [
            ("--sensor-gain", self.sensor_gain.is_some()),
            ("--sensor-offset", self.sensor_offset.is_some()),
            ("--dac-gain", self.dac_gain.is_some()),
            ("--dac-offset", self.dac_offset.is_some()),
        ];
        let given = |opts: &[(&'static str, bool)]| opts.iter().find(|(_, on)| *on).map(|(n, _)| *n);
        if kind != PlantKind::Comedi {
            if let Some(o) = given(&comedi) {
                bail!("{o} applies to a Comedi card (--plant comedi:/dev/comediN) only, not to {plant}");
            }
        }
        if kind != PlantKind::Emulated {
            if let Some(o) = given(&emulator) {
                bail!("{o} applies to the emulated DAQ (--plant emulated) only, not to {plant}");
            }
        }
        if kind == PlantKind::Fmu {
            if let Some(o) = given(&daq) {
                bail!("{o} applies to a DAQ plant (--plant emulated or comedi:DEVICE) only, not to {plant}");
            }
        }
        Ok(())
    }
}

/// Apply `NAME=VALUE` overrides to a serde struct through TOML, so unknown names and wrong types
/// get serde's message naming the key.
pub fn apply_overrides<T: Serialize + serde::de::DeserializeOwned>(
    base: &T,
    overrides: &[String],
) -> anyhow::Result<T> {
    if overrides.is_empty() {
        return Ok(toml::Value::try_from(base)?.try_into()?);
    }
    let mut table = match toml::Value::try_from(base)? {
        toml::Value::Table(t) => t,
        _ => bail!("internal: not a table"),
    };
    for o in overrides {
        let Some((name, value)) = o.split_once('=') else {
            bail!("`{o}` is not NAME=VALUE");
        };
        let name = name.trim();
        let parsed: toml::Table = toml::from_str(&format!("v = {}", value.trim()))
            .with_context(|| format!("value of `{name}` (`{value}`) is not a number, boolean or quoted string"))?;
        table.insert(name.to_string(), parsed["v"].clone());
    }
    toml::Value::Table(table).try_into().map_err(|e: toml::de::Error| anyhow::anyhow!("{}", e.message()))
}

/// What the endpoint builder needs besides the configuration.
#[derive(Default)]
pub struct EndpointContext {
    /// For `emulated`: executable to start as the emulator (overrides hil.emulator.exe).
    pub emulator_exe: Option<PathBuf>,
    /// Number of samples of the run (sizes the emulator's buffers).
    pub n_samples: u64,
}

/// Build the hardware endpoint that `--plant` and the scenario ask for (`emulated` or `comedi`;
/// `fmu` has none: the plant FMU is a component of the system itself).
pub fn build_endpoint(
    args: &PlantArgs,
    hil: &HilConfig,
    ctx: EndpointContext,
) -> anyhow::Result<Box<dyn PlantEndpoint>> {
    let cfg = args.apply(hil)?;
    build_endpoint_from_config(&cfg, ctx)
}

/// Build the endpoint of an already merged and validated configuration.
pub fn build_endpoint_from_config(cfg: &HilConfig, ctx: EndpointContext) -> anyhow::Result<Box<dyn PlantEndpoint>> {
    cfg.validate()?;
    Ok(match cfg.plant {
        PlantKind::Fmu => bail!("--plant fmu has no endpoint: the plant FMU is a component of the system"),
        PlantKind::Emulated => Box::new(emulator::EmulatedEndpoint::connect(cfg, ctx.emulator_exe.as_deref())?),
        PlantKind::Comedi => Box::new(comedi::ComediEndpoint::open(cfg)?),
    })
}
