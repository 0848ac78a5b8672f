//! Lock-step emulated HIL: the emulator process (`harness daq-emulator`, started by the endpoint
//! as `--plant emulated` does) reproduces the pure co-simulation within the converters'
//! quantisation, and every injected fault ends in the safe state with the fault named, every
//! recorded sample kept and the DAC at 0 V.
mod hil_support;

use std::path::Path;

use harness::closed_loop::{run_closed_loop, LoopConfig, LoopReport};
use harness::endpoint::{PlantEndpoint, SimEndpoint};
use harness::hil::emulator::EmulatedEndpoint;
use harness::hil::{ConverterProfile, FaultConfig, HilConfig, PlantKind, ProfileSpec};
use hil_support::*;

const TS: f64 = 1e-4;
const N: u64 = 6000;

fn emu_cfg(profile: &str, faults: FaultConfig) -> HilConfig {
    let mut c = HilConfig {
        plant: PlantKind::Emulated,
        profile: ProfileSpec::Name(profile.into()),
        faults,
        ..Default::default()
    };
    c.emulator.answer_timeout_s = 0.5;
    c.safety.stuck_window = 200;
    c
}

/// The loop with the scenario's safety settings (no real-time requests, no signal handlers).
fn hil_loop_cfg(cfg: &HilConfig) -> LoopConfig {
    LoopConfig { safety: cfg.safety.clone(), ..loop_cfg(TS, N) }
}

fn exe() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_harness"))
}

fn run_pure() -> LoopReport {
    let mut ep = SimEndpoint::new(nominal_plant(), "pure model");
    let mut c = fosmc(TS);
    run_closed_loop(&mut ep, &mut c, &sine, &loop_cfg(TS, N)).unwrap()
}

fn run_emulated(cfg: &HilConfig) -> (LoopReport, f64) {
    let mut ep = EmulatedEndpoint::connect(cfg, Some(exe())).unwrap();
    let mut c = fosmc(TS);
    let rep = run_closed_loop(&mut ep, &mut c, &sine, &hil_loop_cfg(cfg)).unwrap();
    (rep, ep.dac_volts())
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn lockstep_16bit_reproduces_pure_cosimulation() {
    let pure = run_pure();
    assert!(pure.fault.is_none(), "{}", pure.summary());
    let (hil, dac) = run_emulated(&emu_cfg("16bit", FaultConfig::default()));
    assert!(hil.fault.is_none(), "{}", hil.summary());
    assert_eq!(hil.trace.len(), pure.trace.len());
    assert_eq!(dac, 0.0, "ramp at the end leaves the DAC at 0 V");

    let p = ConverterProfile::pci1716();
    let s = harness::endpoint::Scaling::default();
    let adc_lsb_um = p.ai().lsb() * s.sensor_gain_um_per_v; // 1.22 nm
    let dac_lsb_um = p.ao().lsb() * 3.07; // static gain of the nominal stage, NOTES.md section 2
    let q = adc_lsb_um + dac_lsb_um;
    let dx = max_abs_diff(&hil.trace.x_meas, &pure.trace.x_meas);
    let du = max_abs_diff(&hil.trace.u, &pure.trace.u);
    let e_rms = |r: &LoopReport| (r.trace.e.iter().map(|e| e * e).sum::<f64>() / r.trace.len() as f64).sqrt();
    println!(
        "lock-step 16-bit vs pure: max |dx| = {:.3} nm ({:.2} quantisation steps of {:.3} nm), max |du| = {:.3} mV, \
         RMS e pure {:.4} µm, HIL {:.4} µm",
        dx * 1e3,
        dx / q,
        q * 1e3,
        du * 1e3,
        e_rms(&pure),
        e_rms(&hil)
    );
    // The loop's response to quantisation: within two steps of ADC + DAC, no drift.
    assert!(dx < 2.0 * q, "max |dx| {dx} µm exceeds 2 quantisation steps ({q} µm)");
    assert!((e_rms(&hil) - e_rms(&pure)).abs() < 2.0 * q);
    // And the converters are really there: the readings are on the ADC's grid.
    let x0 = hil.trace.x_meas[1000];
    let code = (s.um_to_adc_volts(x0) - p.ai_min_v) / p.ai().lsb();
    assert!((code - code.round()).abs() < 1e-6, "reading {x0} is not on the ADC grid");
}

#[test]
fn lockstep_12bit_is_worse_than_16bit_but_close() {
    let pure = run_pure();
    let (h12, _) = run_emulated(&emu_cfg("pci1710", FaultConfig::default()));
    assert!(h12.fault.is_none(), "{}", h12.summary());
    let dx12 = max_abs_diff(&h12.trace.x_meas, &pure.trace.x_meas);
    let p = ConverterProfile::pci1710();
    let q = p.ai().lsb() * 4.0 + p.ao().lsb() * 3.07;
    println!("lock-step 12-bit vs pure: max |dx| = {:.1} nm ({:.2} steps of {:.1} nm)", dx12 * 1e3, dx12 / q, q * 1e3);
    assert!(dx12 < 2.0 * q);
    assert!(dx12 > 0.1 * q, "12-bit readings cannot equal the unquantised ones");
}

/// One fault: the run ends in the safe state, the fault is named with its sample, every sample
/// before it is kept (and written), and the DAC is at 0 V.
fn check_fault(faults: FaultConfig, name: &str, k: std::ops::RangeInclusive<u64>) -> LoopReport {
    let cfg = emu_cfg("pci1710", faults);
    let (rep, dac) = run_emulated(&cfg);
    let f = rep.fault.clone().unwrap_or_else(|| panic!("no fault; expected {name}\n{}", rep.summary()));
    assert_eq!(f.name(), name, "{}", rep.summary());
    assert!(k.contains(&f.sample()), "fault at {} not in {k:?}: {f}", f.sample());
    assert_eq!(rep.trace.len() as u64, f.sample(), "every sample before the fault is kept");
    assert!(rep.summary().contains(name));
    assert!(rep.summary().contains(&format!("at sample {}", f.sample())));
    let ss = &rep.safe_state;
    assert_eq!(ss.start_k, f.sample());
    assert_eq!(*ss.u.last().unwrap(), 0.0);
    assert_eq!(ss.final_u, 0.0);
    assert_eq!(dac, 0.0, "the DAC must end at 0 V");
    // Hold first, then a bounded ramp.
    let hold = ss.hold_samples as usize;
    assert!(ss.u[..hold].iter().all(|&u| u == ss.u[0]));
    let step = cfg.safety.ramp_v_per_s * TS + 1e-9;
    assert!(ss.u.windows(2).all(|w| (w[1] - w[0]).abs() <= step));
    let dir = tempfile::tempdir().unwrap();
    rep.write(dir.path(), "hil").unwrap();
    let (_, rows) = read_csv(&dir.path().join("hil_trace.csv"));
    assert_eq!(rows.len(), rep.trace.len());
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("hil_report.json")).unwrap()).unwrap();
    assert_eq!(json["fault"]["name"], name);
    assert_eq!(json["fault"]["sample"], f.sample());
    rep
}

#[test]
fn stalled_emulator_is_no_answer() {
    let rep = check_fault(FaultConfig { stall_at: Some(2500), ..Default::default() }, "no_answer", 2500..=2500);
    assert!(rep.fault.unwrap().to_string().contains("did not answer"));
}

#[test]
fn stuck_sensor_is_detected() {
    // Window 200 samples; the output moves on a 1 Hz sine, so the reading must move too.
    check_fault(FaultConfig { stuck_at: Some(2000), ..Default::default() }, "stuck_sensor", 2000..=2400);
}

#[test]
fn out_of_range_reading_is_a_sensor_fault() {
    check_fault(FaultConfig { out_of_range_at: Some(3000), ..Default::default() }, "out_of_range", 3000..=3000);
}

#[test]
fn burst_of_dropped_samples_is_no_answer() {
    // Three consecutive drops are bridged (max_consecutive_drops = 3), the fourth is a fault.
    let rep = check_fault(
        FaultConfig { drop_at: Some(1500), drop_count: 10, ..Default::default() },
        "no_answer",
        1503..=1503,
    );
    assert!(rep.fault.unwrap().to_string().contains("4 consecutive dropped samples"));
}

#[test]
fn isolated_drops_latency_and_noise_are_bridged_not_faults() {
    let cfg = emu_cfg(
        "pci1710",
        FaultConfig {
            drop_probability: 0.01,
            latency_samples: 1,
            jitter_samples: 1,
            noise_nm: 4.0,
            ..Default::default()
        },
    );
    let (rep, _) = run_emulated(&cfg);
    assert!(rep.fault.is_none(), "{}", rep.summary());
    let bridged = rep.endpoint_stats.iter().find(|(k, _)| k == "dropped_samples_bridged").unwrap().1;
    // About 1 % of 6000 samples.
    assert!((20..=120).contains(&bridged), "bridged {bridged}");
    // Still tracking: the delay and noise degrade it, they do not break it.
    let e_max = rep.trace.e.iter().skip(2000).fold(0.0f64, |m, e| m.max(e.abs()));
    assert!(e_max < 1.0, "max |e| {e_max} µm");
}

#[test]
fn noise_is_seeded_and_repeatable() {
    let f = FaultConfig { noise_nm: 5.0, seed: 7, ..Default::default() };
    let (a, _) = run_emulated(&emu_cfg("16bit", f.clone()));
    let (b, _) = run_emulated(&emu_cfg("16bit", f.clone()));
    assert_eq!(a.trace.x_meas, b.trace.x_meas, "same seed, same run");
    let (c, _) = run_emulated(&emu_cfg("16bit", FaultConfig { seed: 8, ..f }));
    assert_ne!(a.trace.x_meas, c.trace.x_meas);
    // The reading's noise: the difference to a noise-free run in the first samples (stage at rest,
    // u = 0 until the controller reacts) has about the injected RMS.
    let (clean, _) = run_emulated(&emu_cfg("16bit", FaultConfig::default()));
    let d: Vec<f64> = a.trace.x_meas.iter().zip(&clean.trace.x_meas).map(|(x, y)| x - y).collect();
    let rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt() * 1e3;
    println!("noise 5 nm RMS injected: reading differs from the noise-free run by {rms:.2} nm RMS");
    assert!((2.5..15.0).contains(&rms), "rms {rms} nm");
}

#[test]
fn thread_host_gives_the_same_run_as_the_process() {
    let cfg = emu_cfg("16bit", FaultConfig::default());
    let (proc_rep, _) = run_emulated(&cfg);
    let mut ep = EmulatedEndpoint::spawn_thread(&cfg, Box::new(nominal_plant())).unwrap();
    let mut c = fosmc(TS);
    let thr = run_closed_loop(&mut ep, &mut c, &sine, &hil_loop_cfg(&cfg)).unwrap();
    assert_eq!(thr.trace.x_meas, proc_rep.trace.x_meas);
    assert!(ep.thread_summary().is_some());
    assert!(ep.describe().contains("16-bit"));
}

#[test]
fn emulator_child_is_reaped_when_the_endpoint_drops_early() {
    let cfg = emu_cfg("pci1710", FaultConfig::default());
    let ep = EmulatedEndpoint::connect(&cfg, Some(exe())).unwrap();
    let path = ep.mailbox_path().to_path_buf();
    assert!(path.exists());
    drop(ep); // never started: the drop must stop, reap and clean up
    assert!(!path.exists(), "mailbox file left behind");
}

#[test]
fn missing_emulator_executable_is_a_clear_error() {
    let cfg = emu_cfg("pci1710", FaultConfig::default());
    let e = EmulatedEndpoint::connect(&cfg, Some(Path::new("/nonexistent/harness"))).err().unwrap();
    assert!(format!("{e:#}").contains("starting the DAQ emulator"), "{e:#}");
}

#[test]
fn attaching_to_a_missing_mailbox_is_a_clear_error() {
    let mut cfg = emu_cfg("pci1710", FaultConfig::default());
    cfg.device = Some("/dev/shm/harness-no-such-mailbox".into());
    let e = EmulatedEndpoint::connect(&cfg, None).err().unwrap();
    assert!(format!("{e:#}").contains("is the emulator running"), "{e:#}");
}

#[test]
fn emulator_started_by_hand_is_attached_by_mailbox_path() {
    let path = harness::hil::shm::Shm::unique_path();
    let mut child = std::process::Command::new(exe())
        .args(["daq-emulator", "--profile", "16bit", "--shm"])
        .arg(&path)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait for the emulator to create its mailbox.
    for _ in 0..500 {
        if path.exists() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let mut cfg = emu_cfg("pci1710", FaultConfig::default()); // the emulator's own profile wins
    cfg.device = Some(path.to_string_lossy().into_owned());
    let mut ep = EmulatedEndpoint::connect(&cfg, None).unwrap();
    assert_eq!(ep.ranges().0.maxdata, 65535);
    let rep = run_closed_loop(&mut ep, &mut fosmc(TS), &sine, &LoopConfig { ..loop_cfg(TS, 2000) }).unwrap();
    assert!(rep.fault.is_none(), "{}", rep.summary());
    assert_eq!(rep.trace.len(), 2000);
    let st = child.wait().unwrap();
    assert!(st.success(), "the emulator exits cleanly after the run: {st}");
    assert!(!path.exists(), "the emulator removes the mailbox it created");
}
