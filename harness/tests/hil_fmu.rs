//! With the packaged FMUs: the lock-step emulated HIL (the plant FMU inside the emulator process)
//! reproduces the pure FMU co-simulation (`--plant fmu`: the same plant FMU as a component), with
//! the same controller FMU, within the 16-bit converters' quantisation; and a fault through the
//! FMUs ends safe. The FMUs are taken from where `harness package` writes them, and packaged
//! there first when they are missing (never skipped).
mod hil_support;

use std::path::{Path, PathBuf};

use harness::cosim::{Component, End, Report};
use harness::fmu::{Fmu, LoadOptions};
use harness::hil::emulator::EmulatedEndpoint;
use harness::hil::{ConverterProfile, FaultConfig, HilConfig, PlantKind, ProfileSpec};
use hil_support::*;

const TS: f64 = 1e-4;
const N: u64 = 5000;

fn fmus() -> (PathBuf, PathBuf) {
    let dir = packaged_fmus();
    (dir.join("PiezoStage.fmu"), dir.join("StageController.fmu"))
}

fn fmu(path: &Path, name: &str) -> Component {
    Component::fmu(name, Fmu::load(path, &LoadOptions::default()).unwrap(), Vec::new())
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

fn run_emulated(c: &HilConfig, ctrl_fmu: &Path) -> Report {
    let ep = EmulatedEndpoint::connect(c, Some(Path::new(env!("CARGO_BIN_EXE_harness")))).unwrap();
    let mut spec = loop_spec(TS, N, c.safety.clone());
    spec.closed_loop.as_mut().unwrap().ramp_at_end = true;
    run_loop(fmu(ctrl_fmu, "controller"), Component::endpoint("plant", Box::new(ep)), sine(), &spec)
}

#[test]
fn lockstep_emulated_fmu_reproduces_fmu_cosimulation() {
    let (plant, ctrl) = fmus();
    let pure = run_loop(fmu(&ctrl, "controller"), fmu(&plant, "plant"), sine(), &loop_spec(TS, N, Default::default()));
    assert_eq!(pure.end, End::Completed);
    let hil = run_emulated(&cfg(&plant, "16bit", FaultConfig::default()), &ctrl);
    assert_eq!(hil.end, End::Completed, "{}", harness::experiment::hil_summary(&hil));
    assert_eq!(hil.safe_state.as_ref().unwrap().final_u, 0.0);
    let p = ConverterProfile::pci1716();
    let q = p.ai().lsb() * 4.0 + p.ao().lsb() * 3.07;
    let diff = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let dx = diff(&col(&hil, "x_meas"), &col(&pure, "x_meas"));
    let du = diff(&col(&hil, "u"), &col(&pure, "u"));
    println!(
        "FMUs, lock-step 16-bit vs --plant fmu: max |dx| = {:.3} nm ({:.2} steps of {:.3} nm), max |du| = {:.3} mV",
        dx * 1e3,
        dx / q,
        q * 1e3,
        du * 1e3,
    );
    assert!(dx < 2.0 * q, "max |dx| {dx} µm");
    // The controller FMU really ran: its error output is the error it saw.
    let (e, r, x) = (col(&hil, "e"), col(&hil, "x_ref"), col(&hil, "x_meas"));
    assert!(e.iter().all(|v| v.is_finite()));
    // Row k+1's e is the controller's sample of row k's x_ref - x_meas.
    for k in [100, 2500, 4999] {
        assert_eq!(e[k + 1], r[k] - x[k], "row {k}");
    }
}

#[test]
fn stall_through_the_fmus_ends_safe() {
    let (plant, ctrl) = fmus();
    let mut c = cfg(&plant, "pci1710", FaultConfig { stall_at: Some(1200), ..Default::default() });
    // Fires at the stall and nowhere before it: 2 s (the default) against microseconds per answer.
    c.emulator.answer_timeout_s = 2.0;
    let rep = run_emulated(&c, &ctrl);
    let End::Fault { fault, .. } = &rep.end else { panic!("{:?}", rep.end) };
    assert_eq!((fault.name(), fault.sample()), ("no_answer", 1200));
    assert_eq!(col(&rep, "time").len(), 1200);
    assert_eq!(rep.safe_state.as_ref().unwrap().final_u, 0.0);
}
