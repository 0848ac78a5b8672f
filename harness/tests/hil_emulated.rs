//! Lock-step emulated HIL: the emulator process (`harness daq-emulator`, started by the endpoint
//! as `--plant emulated` does) reproduces the pure co-simulation within the converters'
//! quantisation, and every injected fault ends in the safe state with the fault named, every
//! recorded sample kept and the DAC at 0 V.
mod hil_support;

use std::path::Path;

use harness::cosim::native::Signal;
use harness::cosim::{ClosedLoopSpec, Component, Connection, End, Experiment, Report, RunSpec, System};
use harness::endpoint::PlantEndpoint;
use harness::hil::emulator::EmulatedEndpoint;
use harness::hil::rt::RtConfig;
use harness::hil::{ConverterProfile, FaultConfig, HilConfig, PlantKind, ProfileSpec};
use harness::record::{Columns, RecordSpec};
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
    // A sample's answer takes microseconds; 10 s is a margin no shared machine eats. The stall
    // test, which waits for the timeout to fire, sets its own.
    c.emulator.answer_timeout_s = 10.0;
    c.safety.stuck_window = 200;
    c
}

fn exe() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_harness"))
}

fn run_pure() -> Report {
    run_loop(fosmc(TS), nominal_plant(), sine(), &loop_spec(TS, N, Default::default()))
}

fn emulated(cfg: &HilConfig) -> Component {
    Component::endpoint("plant", Box::new(EmulatedEndpoint::connect(cfg, Some(exe())).unwrap()))
}

/// The loop against the emulator child, with the scenario's safety settings; the safe state ramps
/// the DAC to 0 V at the end as `--plant emulated` does.
fn run_emulated(cfg: &HilConfig) -> Report {
    let mut spec = loop_spec(TS, N, cfg.safety.clone());
    spec.closed_loop.as_mut().unwrap().ramp_at_end = true;
    run_loop(fosmc(TS), emulated(cfg), sine(), &spec)
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

fn rms_e(r: &Report) -> f64 {
    let (x, y) = (col(r, "x_ref"), col(r, "x_meas"));
    (x.iter().zip(&y).map(|(a, b)| (a - b) * (a - b)).sum::<f64>() / x.len() as f64).sqrt()
}

#[test]
fn lockstep_16bit_reproduces_pure_cosimulation() {
    let pure = run_pure();
    assert_eq!(pure.end, End::Completed);
    let hil = run_emulated(&emu_cfg("16bit", FaultConfig::default()));
    assert_eq!(hil.end, End::Completed, "{}", harness::experiment::hil_summary(&hil));
    assert!(hil.endpoint.contains("16-bit"), "the emulator runs the 16-bit profile: {}", hil.endpoint);
    assert_eq!(col(&hil, "time").len(), col(&pure, "time").len());
    assert_eq!(hil.safe_state.as_ref().unwrap().final_u, 0.0, "ramp at the end leaves the DAC at 0 V");

    let p = ConverterProfile::pci1716();
    let s = harness::endpoint::Scaling::default();
    let adc_lsb_um = p.ai().lsb() * s.sensor_gain_um_per_v; // 1.22 nm
    let dac_lsb_um = p.ao().lsb() * 3.07; // static gain of the nominal stage, docs/design.md
    let q = adc_lsb_um + dac_lsb_um;
    let (xh, xp) = (col(&hil, "x_meas"), col(&pure, "x_meas"));
    let dx = max_abs_diff(&xh, &xp);
    let du = max_abs_diff(&col(&hil, "u"), &col(&pure, "u"));
    println!(
        "lock-step 16-bit vs pure: max |dx| = {:.3} nm ({:.2} quantisation steps of {:.3} nm), max |du| = {:.3} mV, \
         RMS e pure {:.4} µm, HIL {:.4} µm",
        dx * 1e3,
        dx / q,
        q * 1e3,
        du * 1e3,
        rms_e(&pure),
        rms_e(&hil)
    );
    // The loop's response to quantisation: within two steps of ADC + DAC, no drift.
    assert!(dx < 2.0 * q, "max |dx| {dx} µm exceeds 2 quantisation steps ({q} µm)");
    assert!((rms_e(&hil) - rms_e(&pure)).abs() < 2.0 * q);
    // The readings are on the 16-bit grid, and not all on the 12-bit one (1 in 16 codes would
    // be if the emulator ran the 12-bit profile): the 16-bit case really runs.
    let codes: Vec<f64> = xh[1..].iter().map(|x| (s.um_to_adc_volts(*x) - p.ai_min_v) / p.ai().lsb()).collect();
    assert!(codes.iter().all(|c| (c - c.round()).abs() < 1e-6), "a reading is not on the 16-bit ADC grid");
    let off12 = codes.iter().filter(|c| (c.round() as i64) % 16 != 0).count();
    assert!(off12 > codes.len() / 2, "{off12} of {} codes off the 12-bit grid", codes.len());
}

#[test]
fn lockstep_12bit_is_worse_than_16bit_but_close() {
    let pure = run_pure();
    let h12 = run_emulated(&emu_cfg("pci1710", FaultConfig::default()));
    assert_eq!(h12.end, End::Completed, "{}", harness::experiment::hil_summary(&h12));
    let dx12 = max_abs_diff(&col(&h12, "x_meas"), &col(&pure, "x_meas"));
    let p = ConverterProfile::pci1710();
    let q = p.ai().lsb() * 4.0 + p.ao().lsb() * 3.07;
    println!("lock-step 12-bit vs pure: max |dx| = {:.1} nm ({:.2} steps of {:.1} nm)", dx12 * 1e3, dx12 / q, q * 1e3);
    assert!(dx12 < 2.0 * q);
    assert!(dx12 > 0.1 * q, "12-bit readings cannot equal the unquantised ones");
}

/// One fault: the run ends in the safe state, the fault is named with its sample, every row
/// before it is kept, and the DAC is at 0 V.
fn check_fault(faults: FaultConfig, name: &str, k: std::ops::RangeInclusive<u64>) -> Report {
    check_fault_with(emu_cfg("pci1710", faults), name, k)
}

fn check_fault_with(cfg: HilConfig, name: &str, k: std::ops::RangeInclusive<u64>) -> Report {
    let rep = run_emulated(&cfg);
    let summary = harness::experiment::hil_summary(&rep);
    let End::Fault { fault: f, .. } = &rep.end else { panic!("no fault; expected {name}\n{summary}") };
    assert_eq!(f.name(), name, "{summary}");
    assert!(k.contains(&f.sample()), "fault at {} not in {k:?}: {f}", f.sample());
    assert_eq!(col(&rep, "time").len() as u64, f.sample(), "every complete row before the fault is kept");
    assert!(summary.contains(name));
    assert!(summary.contains(&format!("at sample {}", f.sample())), "{summary}");
    let ss = rep.safe_state.as_ref().expect("safe state");
    assert_eq!(ss.start_k, f.sample());
    assert_eq!(*ss.u.last().unwrap(), 0.0);
    assert_eq!(ss.final_u, 0.0, "the DAC must end at 0 V");
    // Hold first, then a bounded ramp.
    let hold = ss.hold_samples as usize;
    assert!(ss.u[..hold].iter().all(|&u| u == ss.u[0]));
    let step = cfg.safety.ramp_v_per_s * TS + 1e-9;
    assert!(ss.u.windows(2).all(|w| (w[1] - w[0]).abs() <= step));
    let json = harness::experiment::report_json(&rep);
    assert_eq!(json["fault"]["name"], name);
    assert_eq!(json["fault"]["sample"], f.sample());
    rep
}

fn fault_text(r: &Report) -> String {
    r.end.describe()
}

#[test]
fn stalled_emulator_is_no_answer() {
    // The timeout must fire at the stall and nowhere before it: 2 s (the default) against
    // microseconds per answer.
    let mut cfg = emu_cfg("pci1710", FaultConfig { stall_at: Some(2500), ..Default::default() });
    cfg.emulator.answer_timeout_s = 2.0;
    let rep = check_fault_with(cfg, "no_answer", 2500..=2500);
    assert!(fault_text(&rep).contains("did not answer"));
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
    assert!(fault_text(&rep).contains("4 consecutive dropped samples"));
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
    let rep = run_emulated(&cfg);
    assert_eq!(rep.end, End::Completed, "{}", harness::experiment::hil_summary(&rep));
    let bridged = rep.endpoint_stats.iter().find(|(k, _)| k == "dropped_samples_bridged").unwrap().1;
    // About 1 % of 6000 samples: binomial, mean 60, sd 7.7; 20..=120 is beyond 5 sd either way.
    assert!((20..=120).contains(&bridged), "bridged {bridged}");
    // Still tracking: the delay and noise degrade it, they do not break it.
    let (x, y) = (col(&rep, "x_ref"), col(&rep, "x_meas"));
    let e_max = (2000..x.len()).map(|i| (x[i] - y[i]).abs()).fold(0.0, f64::max);
    assert!(e_max < 1.0, "max |e| {e_max} µm");
}

/// The emulator's plant held at a constant 4.5 V (open loop), its readings recorded.
fn open_loop_readings(cfg: &HilConfig, n: u64) -> Vec<f64> {
    let system = System {
        components: vec![emulated(cfg), Component::native("hold", Box::new(Signal::new("4.5 V", |_t| 4.5)))],
        connections: vec![Connection::new("hold", "u", "plant", "u")],
    };
    let cols = Columns::List(vec![("x".into(), ("plant".into(), "x".into()))]);
    let mut spec = RunSpec::new(Experiment::new(0.0, n as f64 * TS, TS), RecordSpec::in_memory(cols));
    let mut cl = ClosedLoopSpec::standard(cfg.safety.clone());
    cl.controller = "hold".into();
    spec.closed_loop = Some(cl);
    spec.rt = RtConfig::disabled();
    let rep = harness::cosim::run(system, &spec).unwrap();
    assert_eq!(rep.end, End::Completed);
    col(&rep, "x")
}

#[test]
fn noise_is_seeded_and_has_the_injected_rms() {
    let f = FaultConfig { noise_nm: 5.0, seed: 7, ..Default::default() };
    let a = run_emulated(&emu_cfg("16bit", f.clone()));
    let b = run_emulated(&emu_cfg("16bit", f.clone()));
    assert_eq!(col(&a, "x_meas"), col(&b, "x_meas"), "same seed, same run");
    let c = run_emulated(&emu_cfg("16bit", FaultConfig { seed: 8, ..f.clone() }));
    assert_ne!(col(&a, "x_meas"), col(&c, "x_meas"));
    // Open loop, the stage's motion is the same with and without noise: the readings differ by
    // the noise, quantised. Expected RMS: sqrt(5^2 + 2 q^2/12) with q = 1.22 nm (16-bit over
    // +-10 V at 4 µm/V), 5.02 nm; over 6000 samples the estimate's relative standard error is
    // 1/sqrt(2 n) = 0.9 %, so +-5 % is beyond 5 standard errors (a 2x error in the noise fails).
    let n = 6000;
    let noisy = open_loop_readings(&emu_cfg("16bit", f), n);
    let clean = open_loop_readings(&emu_cfg("16bit", FaultConfig::default()), n);
    let d: Vec<f64> = noisy.iter().zip(&clean).skip(1).map(|(x, y)| x - y).collect();
    let rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt() * 1e3;
    let q = ConverterProfile::pci1716().ai().lsb() * 4.0 * 1e3;
    let expect = (25.0 + 2.0 * q * q / 12.0).sqrt();
    println!("noise 5 nm RMS injected: readings differ by {rms:.3} nm RMS (expected {expect:.3})");
    assert!((rms / expect - 1.0).abs() < 0.05, "rms {rms} nm, expected {expect} nm");
}

#[test]
fn thread_host_gives_the_same_run_as_the_process() {
    let cfg = emu_cfg("16bit", FaultConfig::default());
    let proc_rep = run_emulated(&cfg);
    let plant = harness::hil::emulator::NominalPlant(piezo_models::plant::Plant::new(Default::default()).unwrap());
    let ep = EmulatedEndpoint::spawn_thread(&cfg, Box::new(plant)).unwrap();
    assert!(ep.describe().contains("16-bit"));
    let mut spec = loop_spec(TS, N, cfg.safety.clone());
    spec.closed_loop.as_mut().unwrap().ramp_at_end = true;
    let thr = run_loop(fosmc(TS), Component::endpoint("plant", Box::new(ep)), sine(), &spec);
    assert_eq!(col(&thr, "x_meas"), col(&proc_rep, "x_meas"));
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
    let ep = EmulatedEndpoint::connect(&cfg, None).unwrap();
    assert_eq!(ep.ranges().0.maxdata, 65535);
    let mut spec = loop_spec(TS, 2000, cfg.safety.clone());
    spec.closed_loop.as_mut().unwrap().ramp_at_end = true;
    let rep = run_loop(fosmc(TS), Component::endpoint("plant", Box::new(ep)), sine(), &spec);
    assert_eq!(rep.end, End::Completed, "{}", harness::experiment::hil_summary(&rep));
    assert_eq!(col(&rep, "time").len(), 2001);
    let st = child.wait().unwrap();
    assert!(st.success(), "the emulator exits cleanly after the run: {st}");
    assert!(!path.exists(), "the emulator removes the mailbox it created");
}

/// On the wall clock the master reads sample 0 at the grid's origin, a few ms after the start
/// command. An emulator that is not scheduled by then (a loaded machine) must not be a fault: the
/// master waits for the first sample up to the answer timeout. Here the emulator is frozen
/// (SIGSTOP) from before the start until 50 ms after it, 25 times the grid's 2 ms lead.
#[test]
fn wall_clock_emulator_that_answers_late_at_the_start_is_waited_for() {
    let path = harness::hil::shm::Shm::unique_path();
    let mut child = std::process::Command::new(exe())
        .args(["daq-emulator", "--profile", "16bit", "--clock", "wall", "--shm"])
        .arg(&path)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut cfg = emu_cfg("16bit", FaultConfig::default());
    cfg.device = Some(path.to_string_lossy().into_owned());
    // Only the start is under test: a loaded machine's later stalls (this VM misses 10 kHz
    // deadlines by milliseconds) must end neither as a run of misses nor as a stuck sensor.
    cfg.safety.max_consecutive_misses = 1_000_000;
    cfg.safety.stuck_window = 0;
    let mut ep = None;
    for _ in 0..500 {
        if let Ok(e) = EmulatedEndpoint::connect(&cfg, None) {
            ep = Some(e);
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let ep = ep.expect("the emulator publishes its mailbox");
    let pid = child.id() as i32;
    // SAFETY: signalling our own child.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGSTOP) }, 0);
    let resume = std::thread::spawn(move || {
        std::thread::sleep(std::time::Duration::from_millis(50));
        // SAFETY: as above.
        unsafe { libc::kill(pid, libc::SIGCONT) };
    });
    let mut spec = loop_spec(TS, 500, cfg.safety.clone());
    spec.closed_loop.as_mut().unwrap().ramp_at_end = true;
    let rep = run_loop(fosmc(TS), Component::endpoint("plant", Box::new(ep)), sine(), &spec);
    resume.join().unwrap();
    assert_eq!(rep.end, End::Completed, "{}", harness::experiment::hil_summary(&rep));
    assert_eq!(col(&rep, "time").len(), 501);
    let shift = rep.timing.start_shift_samples;
    // The grid's lead is 2 ms, the freeze 50 ms: at least 48 ms of 0.1 ms periods.
    assert!(shift >= 480, "the grid starts from the late first sample: moved by {shift} samples");
    assert!(child.wait().unwrap().success());
}
