//! The emulated DAQ card: a plant (the plant FMU, or the pure model) behind emulated converters,
//! served over the shared-memory mailbox ([`super::shm`]), with injectable faults; and the
//! harness-side endpoint that talks to it ([`EmulatedEndpoint`]).
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};

use super::convert::{ConverterProfile, Range};
use super::rt::{now_ns, sleep_until_ns};
use super::shm::{self, Backoff, Shm};
use super::{FaultConfig, HilConfig};
use crate::endpoint::{ClockMode, PlantEndpoint, PlantFault, PlantSim, Scaling, StartInfo};

/// What the emulator process runs with (`harness daq-emulator --config-json ...`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmulatorConfig {
    pub profile: ConverterProfile,
    /// The stage's true sensor scaling (the harness calibrates with its own copy).
    pub scaling: Scaling,
    pub faults: FaultConfig,
    pub clock: ClockMode,
    /// Plant FMU to run; None = the pure model (piezo_models::plant::Plant, nominal stage).
    pub plant_fmu: Option<std::path::PathBuf>,
    /// Plant FMU parameters (name, value) set before its initialisation: the scenario's stage options
    /// and payload, so an emulated run uses the same stage as `--plant fmu`.
    #[serde(default)]
    pub plant_params: Vec<(String, f64)>,
    /// Real-time options of the emulator's wall-clock loop (the harness passes its own).
    #[serde(default)]
    pub rt: Option<super::rt::RtConfig>,
}

impl EmulatorConfig {
    pub fn from_hil(cfg: &HilConfig) -> anyhow::Result<EmulatorConfig> {
        Ok(EmulatorConfig {
            profile: cfg.profile.resolve().map_err(anyhow::Error::msg)?,
            scaling: cfg.scaling,
            faults: cfg.faults.clone(),
            clock: cfg.clock,
            plant_fmu: cfg.emulator.plant_fmu.clone(),
            plant_params: cfg.emulator.plant_params.clone(),
            rt: (cfg.clock == ClockMode::Wall).then(|| cfg.rt.clone()),
        })
    }
}

/// The pure plant model as the card's stage (used until/unless a plant FMU is given).
pub struct NominalPlant(pub piezo_models::plant::Plant);

impl PlantSim for NominalPlant {
    fn x(&mut self) -> Result<f64, String> {
        Ok(self.0.outputs().x)
    }
    fn step(&mut self, _t: f64, h: f64, u: f64) -> Result<(), String> {
        self.0.try_step(u, 0.0, h).map(|_| ())
    }
}

/// The plant FMU (PiezoStage: input `u` V, output `x` µm) as the card's stage, initialised by the
/// co-simulation core's sequence and stepped through its calls ([`crate::cosim::initialized_slave`]).
pub struct FmuPlant {
    slave: crate::cosim::FmuSlave,
}

impl FmuPlant {
    pub fn open(path: &Path, params: &[(String, f64)], t0: f64) -> anyhow::Result<FmuPlant> {
        use crate::fmu::{Fmu, LoadOptions, Value};
        let fmu = Fmu::load(path, &LoadOptions::default()).with_context(|| format!("loading {}", path.display()))?;
        // Real values, coerced to each variable's type as every start value is.
        let start: Vec<(String, Value)> = params.iter().map(|(n, v)| (n.clone(), Value::Real(*v))).collect();
        let vr = |n: &str| -> anyhow::Result<u32> {
            Ok(fmu.variable(n).with_context(|| format!("{}: needs a variable `{n}`", path.display()))?.vr)
        };
        let io = crate::cosim::FmuIo { in_real: vec![vr("u")?], out_real: vec![vr("x")?], ..Default::default() };
        Ok(FmuPlant { slave: crate::cosim::initialized_slave(&fmu, "plant", &start, t0, io)? })
    }
}

impl PlantSim for FmuPlant {
    fn x(&mut self) -> Result<f64, String> {
        let mut x = [0.0];
        self.slave.get_real_outputs(&mut x).map_err(|f| f.describe())?;
        Ok(x[0])
    }
    fn step(&mut self, t: f64, h: f64, u: f64) -> Result<(), String> {
        self.slave.set_real_inputs(&[u]).map_err(|f| f.describe())?;
        self.slave.do_step(t, h).map_err(|f| f.describe())
    }
}

/// The card's stage: the plant FMU if given, else the pure nominal model.
pub fn open_plant(fmu: Option<&Path>, params: &[(String, f64)], t0: f64) -> anyhow::Result<Box<dyn PlantSim + Send>> {
    match fmu {
        Some(p) => Ok(Box::new(FmuPlant::open(p, params, t0)?)),
        None if !params.is_empty() => {
            anyhow::bail!("plant parameters ({} ...) need a plant FMU; the pure model has none", params[0].0)
        }
        None => Ok(Box::new(NominalPlant(
            piezo_models::plant::Plant::new(piezo_models::plant::PlantConfig::default()).map_err(anyhow::Error::msg)?,
        ))),
    }
}

/// splitmix64 + Box-Muller: repeatable noise, jitter and drops per seed (test emulation only).
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(f64::MIN_POSITIVE);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// What the emulator did, for its own report.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EmulatorSummary {
    pub samples_answered: u64,
    pub plant_steps: u64,
    pub dropped: u64,
    pub stalled_at: Option<u64>,
    pub last_dac_volts: f64,
}

/// The converters and faults between the plant and the mailbox.
struct Card<'p> {
    plant: &'p mut dyn PlantSim,
    cfg: EmulatorConfig,
    ai: Range,
    ao: Range,
    t0: f64,
    ts: f64,
    /// Samples the plant has advanced; hist[j % len] = x at sample j.
    k_plant: u64,
    hist: Vec<f64>,
    rng: Rng,
    last_code: u32,
    stuck_code: Option<u32>,
    summary: EmulatorSummary,
}

enum Reading {
    Code(u32),
    Dropped,
    Stalled,
}

impl<'p> Card<'p> {
    fn new(plant: &'p mut dyn PlantSim, cfg: EmulatorConfig) -> anyhow::Result<Card<'p>> {
        cfg.profile.validate().map_err(anyhow::Error::msg)?;
        cfg.faults.validate().map_err(anyhow::Error::msg)?;
        let len = (cfg.faults.latency_samples + cfg.faults.jitter_samples + 1) as usize;
        Ok(Card {
            ai: cfg.profile.ai(),
            ao: cfg.profile.ao(),
            rng: Rng(cfg.faults.seed ^ 0x5EED),
            plant,
            t0: 0.0,
            ts: 0.0,
            k_plant: 0,
            hist: vec![0.0; len],
            last_code: 0,
            stuck_code: None,
            summary: EmulatorSummary::default(),
            cfg,
        })
    }

    fn start(&mut self, t0: f64, ts: f64) -> Result<(), String> {
        self.t0 = t0;
        self.ts = ts;
        self.k_plant = 0;
        let x0 = self.plant.x()?;
        self.hist.iter_mut().for_each(|h| *h = x0);
        Ok(())
    }

    /// Advance the plant by one sample with the DAC register held.
    fn step_plant(&mut self, dac_code: u32) -> Result<(), String> {
        let u = self.ao.code_volts(dac_code);
        self.summary.last_dac_volts = u;
        let t = self.t0 + self.k_plant as f64 * self.ts;
        self.plant.step(t, self.ts, u)?;
        self.k_plant += 1;
        let x = self.plant.x()?;
        let n = self.hist.len() as u64;
        self.hist[(self.k_plant % n) as usize] = x;
        self.summary.plant_steps += 1;
        Ok(())
    }

    /// The ADC's answer for sample k (the plant must be at sample k).
    fn read(&mut self, k: u64) -> Reading {
        let f = &self.cfg.faults;
        if f.stall_at.is_some_and(|s| k >= s) {
            self.summary.stalled_at.get_or_insert(k);
            return Reading::Stalled;
        }
        // Draw every random number every sample, so one fault's setting does not shift another's.
        let jitter = if f.jitter_samples > 0 { self.rng.next_u64() % (f.jitter_samples as u64 + 1) } else { 0 };
        let noise = self.rng.normal();
        let drop_draw = self.rng.uniform();
        let dropped = drop_draw < f.drop_probability || f.drop_at.is_some_and(|d| k >= d && k < d + f.drop_count);
        if dropped {
            self.summary.dropped += 1;
            return Reading::Dropped;
        }
        let delay = f.latency_samples as u64 + jitter;
        let j = k.saturating_sub(delay);
        let n = self.hist.len() as u64;
        let x = self.hist[(j % n) as usize] + 1e-3 * f.noise_nm * noise;
        let mut code = self.ai.from_phys(self.cfg.scaling.um_to_adc_volts(x));
        if f.stuck_at.is_some_and(|s| k >= s) {
            code = *self.stuck_code.get_or_insert(self.last_code);
        }
        if f.out_of_range_at == Some(k) {
            code = self.ai.maxdata;
        }
        self.last_code = code;
        self.summary.samples_answered += 1;
        Reading::Code(code)
    }
}

/// Serve the mailbox until the harness says stop (or `alive` turns false). Publishes the
/// converter tables, waits for CMD_START, then runs lock-step or wall clock.
pub fn serve(
    shm: &Shm,
    cfg: EmulatorConfig,
    plant: &mut dyn PlantSim,
    alive: &dyn Fn() -> bool,
) -> anyhow::Result<EmulatorSummary> {
    let mb = shm.mb();
    let mut card = match Card::new(plant, cfg.clone()) {
        Ok(c) => c,
        Err(e) => {
            mb.emulator_state.store(shm::EMU_FAILED, Ordering::Release);
            return Err(e);
        }
    };
    let (ai, ao) = (card.ai, card.ao);
    mb.ai_maxdata.store(ai.maxdata, Ordering::Relaxed);
    mb.ao_maxdata.store(ao.maxdata, Ordering::Relaxed);
    mb.ai_min.store(ai.min.to_bits(), Ordering::Relaxed);
    mb.ai_max.store(ai.max.to_bits(), Ordering::Relaxed);
    mb.ao_min.store(ao.min.to_bits(), Ordering::Relaxed);
    mb.ao_max.store(ao.max.to_bits(), Ordering::Relaxed);
    mb.clock_mode.store((cfg.clock == ClockMode::Wall) as u32, Ordering::Relaxed);
    mb.emulator_pid.store(std::process::id(), Ordering::Relaxed);
    mb.emulator_state.store(shm::EMU_READY, Ordering::Release);

    // Wait for the harness' start (or stop).
    let mut b = Backoff::new();
    let mut polls = 0u64;
    loop {
        match mb.cmd.load(Ordering::Acquire) {
            shm::CMD_START => break,
            shm::CMD_STOP => {
                mb.emulator_state.store(shm::EMU_EXITED, Ordering::Release);
                return Ok(card.summary);
            }
            _ => {}
        }
        polls += 1;
        if polls.is_multiple_of(1024) && !alive() {
            bail!("the harness went away before starting the run");
        }
        b.wait();
    }
    let ts = mb.ts_ns.load(Ordering::Relaxed) as f64 * 1e-9;
    let t0 = f64::from_bits(mb.t0_bits.load(Ordering::Relaxed));
    let result = card.start(t0, ts).map_err(anyhow::Error::msg).and_then(|()| {
        mb.emulator_state.store(shm::EMU_RUNNING, Ordering::Release);
        match cfg.clock {
            ClockMode::LockStep => serve_lockstep(mb, &mut card, alive),
            ClockMode::Wall => serve_wall(mb, &mut card, alive),
        }
    });
    mb.plant_steps.store(card.summary.plant_steps, Ordering::Relaxed);
    let state = if result.is_ok() { shm::EMU_EXITED } else { shm::EMU_FAILED };
    mb.emulator_state.store(state, Ordering::Release);
    result.map(|()| card.summary)
}

fn stop_requested(mb: &shm::Mailbox) -> bool {
    mb.cmd.load(Ordering::Acquire) == shm::CMD_STOP
}

fn serve_lockstep(mb: &shm::Mailbox, card: &mut Card, alive: &dyn Fn() -> bool) -> anyhow::Result<()> {
    // The harness numbers its requests from 1 in a fresh mailbox; one posted before this loop
    // started must still be answered.
    let mut seen = 0u64;
    let mut stalled = false;
    let mut b = Backoff::new();
    let mut polls = 0u64;
    loop {
        let seq = mb.req_seq.load(Ordering::Acquire);
        if seq == seen {
            if stop_requested(mb) {
                return Ok(());
            }
            polls += 1;
            if polls.is_multiple_of(4096) && !alive() {
                bail!("the harness went away");
            }
            b.wait();
            continue;
        }
        b = Backoff::new();
        seen = seq;
        mb.heartbeat.fetch_add(1, Ordering::Relaxed);
        if stalled {
            continue; // a stalled card never answers again
        }
        let k = mb.req_k.load(Ordering::Relaxed);
        while card.k_plant < k {
            let code = mb.dac_code.load(Ordering::Acquire);
            card.step_plant(code).map_err(|e| anyhow::anyhow!("plant failed at sample {}: {e}", card.k_plant))?;
        }
        let (code, status) = match card.read(k) {
            Reading::Code(c) => (c, shm::ST_OK),
            Reading::Dropped => (0, shm::ST_DROPPED),
            Reading::Stalled => {
                stalled = true;
                continue;
            }
        };
        mb.resp_k.store(k, Ordering::Relaxed);
        mb.resp_code.store(code, Ordering::Relaxed);
        mb.resp_status.store(status, Ordering::Relaxed);
        mb.resp_seq.store(seq, Ordering::Release);
    }
}

fn serve_wall(mb: &shm::Mailbox, card: &mut Card, alive: &dyn Fn() -> bool) -> anyhow::Result<()> {
    let _rt = card.cfg.rt.as_ref().map(super::rt::RtGuard::apply);
    let origin = mb.grid_origin_ns.load(Ordering::Relaxed);
    let ts_ns = mb.ts_ns.load(Ordering::Relaxed);
    let jitter_ns = card.cfg.faults.jitter_samples as u64 * ts_ns;
    if let Reading::Code(c) = card.read(0) {
        mb.publish_sample(0, c, shm::ST_OK);
    }
    let mut j = 1u64;
    loop {
        // Sample j is ready half a period before the harness reads it at origin + j ts.
        let mut due = (origin + j * ts_ns).saturating_sub(ts_ns / 2);
        if jitter_ns > 0 {
            due += card.rng.next_u64() % jitter_ns.max(1);
        }
        sleep_until_ns(due);
        if stop_requested(mb) {
            return Ok(());
        }
        if j.is_multiple_of(1024) && !alive() {
            bail!("the harness went away");
        }
        mb.heartbeat.fetch_add(1, Ordering::Relaxed);
        let code = mb.dac_code.load(Ordering::Acquire);
        card.step_plant(code).map_err(|e| anyhow::anyhow!("plant failed at sample {}: {e}", card.k_plant))?;
        match card.read(j) {
            Reading::Code(c) => mb.publish_sample(j, c, shm::ST_OK),
            Reading::Dropped => mb.publish_sample(j, 0, shm::ST_DROPPED),
            Reading::Stalled => {
                while !stop_requested(mb) {
                    std::thread::sleep(std::time::Duration::from_millis(1));
                }
                return Ok(());
            }
        }
        j += 1;
    }
}

/// Who runs the emulator for an [`EmulatedEndpoint`].
enum Host {
    Process(Child),
    Thread(JoinHandle<anyhow::Result<EmulatorSummary>>),
    External,
}

/// The harness side of the emulated card (`--plant emulated`).
pub struct EmulatedEndpoint {
    shm: Shm,
    host: Option<Host>,
    clock: ClockMode,
    ai: Range,
    ao: Range,
    scaling: Scaling,
    answer_timeout_ns: u64,
    max_drops: u64,
    profile: String,
    seq: u64,
    k_next: u64,
    last_x: f64,
    last_fresh_ns: u64,
    last_k_seen: Option<u64>,
    consecutive_drops: u64,
    last_u: f64,
    dead: bool,
    // counters
    drops_bridged: u64,
    stale_reads: u64,
    started: bool,
    stopped: bool,
    thread_summary: Option<EmulatorSummary>,
}

/// Why a mailbox no emulator serves any more is stale: its emulator exited, failed, or was killed
/// (its pid is gone), or it never started one. None while an emulator may still serve it.
fn stale(shm: &Shm) -> Option<String> {
    let mb = shm.mb();
    let pid = mb.emulator_pid.load(Ordering::Relaxed);
    match mb.emulator_state.load(Ordering::Acquire) {
        shm::EMU_EXITED => Some(format!("its emulator (pid {pid}) has exited")),
        shm::EMU_FAILED => Some(format!("its emulator (pid {pid}) failed")),
        // pid 0: an emulator is starting on it (it publishes its pid first thing).
        _ if pid != 0 && crate::fmu::unpack::process_gone(pid as i32) => {
            Some(format!("its emulator (pid {pid}) is gone, killed without removing it"))
        }
        _ => None,
    }
}

impl EmulatedEndpoint {
    /// Attach to `cfg.device` (an emulator started by hand) or start one as a child process of
    /// `exe` (default: the running executable) with `cfg`'s profile, faults and clock.
    pub fn connect(cfg: &HilConfig, exe: Option<&Path>) -> anyhow::Result<EmulatedEndpoint> {
        if let Some(dev) = &cfg.device {
            let shm = Shm::open(Path::new(dev))?;
            if let Some(why) = stale(&shm) {
                bail!(
                    "{dev} is a stale DAQ mailbox: {why}. Start an emulator on it (harness daq-emulator --shm {dev}), \
                     or remove the file"
                );
            }
            return Self::attach(shm, Host::External, cfg);
        }
        let ecfg = EmulatorConfig::from_hil(cfg)?;
        let exe = match exe.map(Path::to_path_buf).or_else(|| cfg.emulator.exe.clone()) {
            Some(e) => e,
            None => std::env::current_exe().context("finding the harness executable to start the emulator")?,
        };
        let path = Shm::unique_path();
        let shm = Shm::create(&path)?;
        let json = serde_json::to_string(&ecfg)?;
        let child = Command::new(&exe)
            .arg("daq-emulator")
            .arg("--shm")
            .arg(&path)
            .arg("--config-json")
            .arg(&json)
            .arg("--parent-pid")
            .arg(std::process::id().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting the DAQ emulator `{} daq-emulator`", exe.display()))?;
        Self::attach(shm, Host::Process(child), cfg)
    }

    /// Run the emulator in a thread of this process on `plant` (tests, and `harness excite`).
    pub fn spawn_thread(cfg: &HilConfig, mut plant: Box<dyn PlantSim + Send>) -> anyhow::Result<EmulatedEndpoint> {
        let ecfg = EmulatorConfig::from_hil(cfg)?;
        let path = Shm::unique_path();
        let shm = Shm::create(&path)?;
        let theirs = Shm::open(&path)?;
        let h = std::thread::Builder::new()
            .name("daq-emulator".into())
            .spawn(move || serve(&theirs, ecfg, plant.as_mut(), &|| true))
            .context("starting the emulator thread")?;
        Self::attach(shm, Host::Thread(h), cfg)
    }

    fn attach(shm: Shm, mut host: Host, cfg: &HilConfig) -> anyhow::Result<EmulatedEndpoint> {
        // Wait for the emulator to publish its converter tables.
        let t_end = now_ns() + 30_000_000_000;
        let mut b = Backoff::new();
        loop {
            match shm.mb().emulator_state.load(Ordering::Acquire) {
                shm::EMU_READY => break,
                shm::EMU_STARTING => {}
                s => {
                    kill_host(&mut host);
                    bail!("the DAQ emulator failed before it was ready (state {s}); see its messages above");
                }
            }
            if let Host::Process(c) = &mut host {
                if let Ok(Some(st)) = c.try_wait() {
                    bail!("the DAQ emulator exited before it was ready ({st}); see its messages above");
                }
            }
            if now_ns() > t_end {
                kill_host(&mut host);
                bail!("the DAQ emulator did not get ready within 30 s");
            }
            b.wait();
        }
        let mb = shm.mb();
        let ai = Range {
            min: f64::from_bits(mb.ai_min.load(Ordering::Relaxed)),
            max: f64::from_bits(mb.ai_max.load(Ordering::Relaxed)),
            maxdata: mb.ai_maxdata.load(Ordering::Relaxed),
        };
        let ao = Range {
            min: f64::from_bits(mb.ao_min.load(Ordering::Relaxed)),
            max: f64::from_bits(mb.ao_max.load(Ordering::Relaxed)),
            maxdata: mb.ao_maxdata.load(Ordering::Relaxed),
        };
        let clock = if mb.clock_mode.load(Ordering::Relaxed) == 1 { ClockMode::Wall } else { ClockMode::LockStep };
        let bits = 32 - ai.maxdata.leading_zeros();
        let mut ep = EmulatedEndpoint {
            shm,
            host: Some(host),
            clock,
            ai,
            ao,
            scaling: cfg.scaling,
            answer_timeout_ns: (cfg.emulator.answer_timeout_s * 1e9) as u64,
            max_drops: cfg.safety.max_consecutive_drops,
            profile: format!("{bits}-bit"),
            seq: 0,
            k_next: 0,
            last_x: f64::NAN,
            last_fresh_ns: 0,
            last_k_seen: None,
            consecutive_drops: 0,
            last_u: 0.0,
            dead: false,
            drops_bridged: 0,
            stale_reads: 0,
            started: false,
            stopped: false,
            thread_summary: None,
        };
        // The card powers up at 0 V out.
        let code0 = ep.ao.from_phys(ep.scaling.controller_to_dac_volts(0.0));
        ep.shm.mb().dac_code.store(code0, Ordering::Release);
        ep.last_u = ep.scaling.dac_volts_to_controller(ep.ao.code_volts(code0));
        Ok(ep)
    }

    /// The DAC register, in DAC volts (what the card outputs now).
    pub fn dac_volts(&self) -> f64 {
        self.ao.code_volts(self.shm.mb().dac_code.load(Ordering::Acquire))
    }

    pub fn mailbox_path(&self) -> &Path {
        self.shm.path()
    }

    /// The AI and AO ranges the emulator published.
    pub fn ranges(&self) -> (Range, Range) {
        (self.ai, self.ao)
    }

    /// The emulator thread's summary (thread host only, after `stop`).
    pub fn thread_summary(&self) -> Option<&EmulatorSummary> {
        self.thread_summary.as_ref()
    }

    fn write_dac(&mut self, u: f64) {
        let code = self.ao.from_phys(self.scaling.controller_to_dac_volts(u));
        let mb = self.shm.mb();
        mb.dac_code.store(code, Ordering::Release);
        mb.dac_writes.fetch_add(1, Ordering::Relaxed);
        self.last_u = self.scaling.dac_volts_to_controller(self.ao.code_volts(code));
    }

    /// The newest sample, or the last one held when none is fresh. Before the first sample the
    /// master waits for it (up to the answer timeout): the emulator is a process that may not be
    /// scheduled within the grid's lead on a loaded machine, and there is nothing to hold yet.
    fn measure_wall(&mut self, k: u64) -> Result<f64, PlantFault> {
        let mut b = Backoff::new();
        loop {
            let now = now_ns();
            if let Some((j, code, status)) = self.shm.mb().read_sample() {
                if Some(j) != self.last_k_seen {
                    self.last_k_seen = Some(j);
                    self.last_fresh_ns = now;
                    return self.decode(k, code, status);
                }
            }
            if let Some(why) = self.emulator_gone() {
                return Err(PlantFault::NoAnswer { k, what: why });
            }
            let silent = now.saturating_sub(self.last_fresh_ns);
            if silent > self.answer_timeout_ns {
                let what = if self.last_x.is_nan() {
                    format!("no first sample within {:.1} ms of the start", silent as f64 * 1e-6)
                } else {
                    format!("no fresh sample for {:.1} ms", silent as f64 * 1e-6)
                };
                return Err(PlantFault::NoAnswer { k, what });
            }
            if !self.last_x.is_nan() {
                self.stale_reads += 1;
                return Ok(self.last_x);
            }
            b.wait();
        }
    }

    fn emulator_gone(&self) -> Option<String> {
        match self.shm.mb().emulator_state.load(Ordering::Acquire) {
            shm::EMU_FAILED => Some("the emulator failed (see its messages)".into()),
            shm::EMU_EXITED => Some("the emulator exited".into()),
            // Started by hand: nothing tells its death but its pid.
            _ if matches!(self.host, Some(Host::External)) => stale(&self.shm),
            _ => None,
        }
    }

    /// One lock-step request: (code, status), or the fault.
    fn request(&mut self, k: u64) -> Result<(u32, u32), PlantFault> {
        if self.dead {
            return Err(PlantFault::NoAnswer { k, what: "the emulator stopped answering earlier".into() });
        }
        let mb = self.shm.mb();
        self.seq += 1;
        mb.req_k.store(k, Ordering::Relaxed);
        mb.req_seq.store(self.seq, Ordering::Release);
        self.k_next = k + 1;
        let mut b = Backoff::new();
        let mut t_start = 0u64;
        let mut polls = 0u32;
        loop {
            if mb.resp_seq.load(Ordering::Acquire) == self.seq {
                return Ok((mb.resp_code.load(Ordering::Relaxed), mb.resp_status.load(Ordering::Relaxed)));
            }
            polls = polls.wrapping_add(1);
            if polls.is_multiple_of(256) {
                let now = now_ns();
                if t_start == 0 {
                    t_start = now;
                }
                if let Some(why) = self.emulator_gone() {
                    self.dead = true;
                    return Err(PlantFault::NoAnswer { k, what: why });
                }
                if now - t_start > self.answer_timeout_ns {
                    self.dead = true;
                    return Err(PlantFault::NoAnswer {
                        k,
                        what: format!(
                            "the emulator did not answer within {:.0} ms",
                            self.answer_timeout_ns as f64 * 1e-6
                        ),
                    });
                }
            }
            b.wait();
        }
    }

    /// Codes to µm, with the sensor-fault checks shared by every DAQ endpoint.
    fn decode(&mut self, k: u64, code: u32, status: u32) -> Result<f64, PlantFault> {
        if status == shm::ST_DROPPED {
            self.consecutive_drops += 1;
            self.drops_bridged += 1;
            if self.consecutive_drops > self.max_drops || self.last_x.is_nan() {
                return Err(PlantFault::NoAnswer {
                    k,
                    what: format!("{} consecutive dropped samples", self.consecutive_drops),
                });
            }
            return Ok(self.last_x);
        }
        self.consecutive_drops = 0;
        let x = code_to_um(&self.ai, &self.scaling, k, code)?;
        self.last_x = x;
        Ok(x)
    }
}

/// ADC code to µm: codes 0 and maxdata are out of range (comedi_to_phys gives NaN there).
#[inline]
pub fn code_to_um(ai: &Range, scaling: &Scaling, k: u64, code: u32) -> Result<f64, PlantFault> {
    if code == 0 || code >= ai.maxdata {
        return Err(PlantFault::OutOfRange { k, code, maxdata: ai.maxdata });
    }
    let v = ai.to_phys(code);
    if v.is_nan() {
        return Err(PlantFault::SensorNan { k });
    }
    Ok(scaling.adc_volts_to_um(v))
}

fn kill_host(host: &mut Host) {
    if let Host::Process(c) = host {
        let _ = c.kill();
        let _ = c.wait();
    }
}

impl PlantEndpoint for EmulatedEndpoint {
    fn describe(&self) -> String {
        format!("emulated DAQ ({}, {:?}, mailbox {})", self.profile, self.clock, self.shm.path().display())
    }
    fn clock(&self) -> ClockMode {
        self.clock
    }
    fn start(&mut self, info: &StartInfo) -> Result<(), PlantFault> {
        let mb = self.shm.mb();
        mb.ts_ns.store((info.ts * 1e9).round() as u64, Ordering::Relaxed);
        mb.t0_bits.store(info.t0.to_bits(), Ordering::Relaxed);
        mb.grid_origin_ns.store(info.grid_origin_ns, Ordering::Relaxed);
        mb.n_samples.store(info.n_samples, Ordering::Relaxed);
        mb.cmd.store(shm::CMD_START, Ordering::Release);
        self.started = true;
        self.last_fresh_ns = now_ns();
        Ok(())
    }
    fn measure(&mut self, k: u64) -> Result<f64, PlantFault> {
        match self.clock {
            ClockMode::LockStep => {
                let (code, status) = self.request(k)?;
                self.decode(k, code, status)
            }
            ClockMode::Wall => self.measure_wall(k),
        }
    }
    fn actuate(&mut self, _k: u64, u: f64) -> Result<(), PlantFault> {
        self.write_dac(u);
        Ok(())
    }
    fn safe_write(&mut self, u: f64) -> Result<(), PlantFault> {
        self.write_dac(u);
        if self.clock == ClockMode::LockStep && !self.dead {
            // Let the emulated stage follow the ramp; its reading is not needed.
            let k = self.k_next;
            self.request(k)?;
        }
        Ok(())
    }
    fn last_output(&self) -> f64 {
        self.last_u
    }
    fn stop(&mut self) -> Result<(), PlantFault> {
        if self.stopped {
            return Ok(());
        }
        self.stopped = true;
        self.shm.mb().cmd.store(shm::CMD_STOP, Ordering::Release);
        match self.host.take() {
            Some(Host::Process(mut c)) => {
                let t_end = now_ns() + 3_000_000_000;
                loop {
                    match c.try_wait() {
                        Ok(Some(_)) => break,
                        Ok(None) if now_ns() < t_end => std::thread::sleep(std::time::Duration::from_millis(2)),
                        _ => {
                            let _ = c.kill();
                            let _ = c.wait();
                            break;
                        }
                    }
                }
            }
            Some(Host::Thread(h)) => {
                // A stalled thread host still sees CMD_STOP.
                if let Ok(Ok(s)) = h.join() {
                    self.thread_summary = Some(s);
                }
            }
            Some(Host::External) | None => {}
        }
        Ok(())
    }
    fn stats(&self) -> Vec<(String, u64)> {
        let mb = self.shm.mb();
        vec![
            ("dropped_samples_bridged".into(), self.drops_bridged),
            ("stale_reads".into(), self.stale_reads),
            ("dac_writes".into(), mb.dac_writes.load(Ordering::Relaxed) as u64),
            ("emulator_plant_steps".into(), mb.plant_steps.load(Ordering::Relaxed)),
        ]
    }
}

impl Drop for EmulatedEndpoint {
    fn drop(&mut self) {
        // Kill and reap the child on every path (errors, panics unwinding through the caller).
        let _ = self.stop();
    }
}
