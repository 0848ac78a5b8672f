//! With the packaged FMUs (`cargo run --release -p harness -- package` writes target/fmu): the
//! lock-step emulated HIL (the plant FMU inside the emulator process) reproduces the pure FMU
//! co-simulation (`--plant fmu`: the same plant FMU stepped directly), with the same controller
//! FMU, within the 16-bit converters' quantisation; and a fault through the FMUs ends safe.
//!
//! Where the FMUs have not been packaged the tests fail under CI (CI=true) and only say so
//! otherwise, so that `cargo test -p harness` stays usable before the first `package`.
mod hil_support;

use std::path::{Path, PathBuf};

use harness::closed_loop::{run_closed_loop, LoopConfig, LoopReport};
use harness::endpoint::SimEndpoint;
use harness::hil::emulator::EmulatedEndpoint;
use harness::hil::fmu_adapter::{instantiate_initialized, FmuController, FmuPlant};
use harness::hil::{ConverterProfile, FaultConfig, HilConfig, PlantKind, ProfileSpec};
use hil_support::*;

const TS: f64 = 1e-4;
const N: u64 = 5000;

fn fmus() -> Option<(PathBuf, PathBuf)> {
    let dir = std::env::var_os("HARNESS_FMU_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/fmu"));
    let (p, c) = (dir.join("PiezoStage.fmu"), dir.join("StageController.fmu"));
    if p.is_file() && c.is_file() {
        return Some((p, c));
    }
    let msg = format!(
        "{} has no PiezoStage.fmu / StageController.fmu: run `cargo run --release -p harness -- package` first",
        dir.display()
    );
    assert!(std::env::var_os("CI").is_none(), "{msg}");
    eprintln!("NOT RUN: {msg}");
    None
}

fn controller(path: &Path) -> FmuController {
    FmuController::new(instantiate_initialized(path, "controller", &[], 0.0).unwrap()).unwrap()
}

fn cfg(plant_fmu: &Path, profile: &str, faults: FaultConfig) -> HilConfig {
    let mut c = HilConfig {
        plant: PlantKind::Emulated,
        profile: ProfileSpec::Name(profile.into()),
        faults,
        ..Default::default()
    };
    c.emulator.plant_fmu = Some(plant_fmu.to_path_buf());
    c.emulator.answer_timeout_s = 5.0;
    c
}

fn run_emulated(c: &HilConfig, ctrl_fmu: &Path) -> (LoopReport, f64) {
    let mut ep = EmulatedEndpoint::connect(c, Some(Path::new(env!("CARGO_BIN_EXE_harness")))).unwrap();
    let mut ctrl = controller(ctrl_fmu);
    let lc = LoopConfig { safety: c.safety.clone(), ..loop_cfg(TS, N) };
    let rep = run_closed_loop(&mut ep, &mut ctrl, &sine, &lc).unwrap();
    (rep, ep.dac_volts())
}

#[test]
fn lockstep_emulated_fmu_reproduces_fmu_cosimulation() {
    let Some((plant, ctrl)) = fmus() else { return };
    let mut ep = SimEndpoint::new(
        FmuPlant::new(instantiate_initialized(&plant, "plant", &[], 0.0).unwrap()).unwrap(),
        "plant FMU",
    );
    let pure = run_closed_loop(&mut ep, &mut controller(&ctrl), &sine, &loop_cfg(TS, N)).unwrap();
    assert!(pure.fault.is_none(), "{}", pure.summary());
    let (hil, dac) = run_emulated(&cfg(&plant, "16bit", FaultConfig::default()), &ctrl);
    assert!(hil.fault.is_none(), "{}", hil.summary());
    assert_eq!(dac, 0.0);
    let p = ConverterProfile::pci1716();
    let q = p.ai().lsb() * 4.0 + p.ao().lsb() * 3.07;
    let dx = hil.trace.x_meas.iter().zip(&pure.trace.x_meas).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let du = hil.trace.u.iter().zip(&pure.trace.u).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let rms = |r: &LoopReport| (r.trace.e.iter().map(|e| e * e).sum::<f64>() / r.trace.len() as f64).sqrt();
    println!(
        "FMUs, lock-step 16-bit vs --plant fmu: max |dx| = {:.3} nm ({:.2} steps of {:.3} nm), max |du| = {:.3} mV, \
         RMS e {:.4} vs {:.4} µm",
        dx * 1e3,
        dx / q,
        q * 1e3,
        du * 1e3,
        rms(&hil),
        rms(&pure)
    );
    assert!(dx < 2.0 * q, "max |dx| {dx} µm");
    // The controller FMU really ran: its diagnostics are there.
    assert!(hil.trace.sigma.iter().all(|s| s.is_finite()));
}

#[test]
fn stall_through_the_fmus_ends_safe() {
    let Some((plant, ctrl)) = fmus() else { return };
    let mut c = cfg(&plant, "pci1710", FaultConfig { stall_at: Some(1200), ..Default::default() });
    c.emulator.answer_timeout_s = 0.5;
    let (rep, dac) = run_emulated(&c, &ctrl);
    let f = rep.fault.clone().unwrap();
    assert_eq!((f.name(), f.sample()), ("no_answer", 1200));
    assert_eq!(rep.trace.len(), 1200);
    assert_eq!(dac, 0.0);
}
