//! The closed loop in the co-simulation core with simulated plants and fake endpoints: FMU
//! errors, missed deadlines, limits, and the scenario/command-line configuration.
mod hil_support;

use clap::Parser;
use harness::cosim::{Component, End};
use harness::endpoint::{ClockMode, PlantEndpoint, PlantFault, StartInfo};
use harness::hil::{build_endpoint, EndpointContext, HilConfig, PlantArgs, PlantKind, PlantSpec, SafetyConfig};
use hil_support::*;

const TS: f64 = 1e-4;

#[test]
fn pure_loop_tracks_the_paper_sine() {
    let rep = run_loop(fosmc(TS), nominal_plant(), sine(), &loop_spec(TS, 20_000, SafetyConfig::default()));
    assert_eq!(rep.end, End::Completed);
    let t = col(&rep, "time");
    // Rows t_0 .. t_N; t_k = t0 + k ts exactly, no accumulated drift.
    assert_eq!(t.len(), 20_001);
    assert_eq!(t[19_999], 19_999.0 * TS);
    assert_eq!(t[20_000], 2.0);
    let (r, x) = (col(&rep, "x_ref"), col(&rep, "x_meas"));
    // The reaching law's balance point against the ZOH rate deficit, through the surface's inverse
    // (hil_support::fosmc_tracking_prediction), over the second period; the 1.5 covers what that
    // figure leaves out (sigma's harmonics), so twice the error fails.
    let e: Vec<f64> = (10_000..t.len() - 1).map(|i| r[i] - x[i]).collect();
    let e_max = e.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let rms = (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
    let (p_max, p_rms) = fosmc_tracking_prediction(TS, 1.0);
    println!("FOSMC max |e| {e_max:.5} µm (predicted {p_max:.5}), RMS {rms:.5} µm (predicted {p_rms:.5})");
    assert!(e_max < 1.5 * p_max, "FOSMC max |e| over the second period {e_max} µm, predicted {p_max} µm");
    assert!(rms < 1.5 * p_rms, "FOSMC RMS e over the second period {rms} µm, predicted {p_rms} µm");
    // And the loop does track: an open or miswired loop errs by the reference's 12.7 µm RMS.
    assert!(rms > 0.25 * p_rms, "RMS e {rms} µm: far below what the sampled loop can do");
    assert!(!rep.timing.wall_clock);
    // A simulated plant has no safe state to ramp to.
    assert!(rep.safe_state.is_none());
}

#[test]
fn controller_error_ends_the_run_with_every_complete_row() {
    let c = Failing::wrap(fosmc(TS), 1234, None);
    let rep = run_loop(c, nominal_plant(), sine(), &loop_spec(TS, 5000, SafetyConfig::default()));
    let End::Fault { fault, time } = &rep.end else { panic!("{:?}", rep.end) };
    assert_eq!(fault.name(), "controller_fmu_error");
    assert_eq!(fault.sample(), 1234);
    assert_eq!(*time, 1234.0 * TS);
    assert!(fault.to_string().contains("fmi2Error"));
    // Rows t_0 .. t_1234: the last complete communication point.
    assert_eq!(col(&rep, "time").len(), 1235);
    assert_eq!(rep.t_last, 1234.0 * TS);
}

#[test]
fn plant_error_ends_the_run() {
    let p = Failing::wrap(nominal_plant(), 777, None);
    let rep = run_loop(fosmc(TS), p, sine(), &loop_spec(TS, 5000, SafetyConfig::default()));
    let End::Fault { fault, .. } = &rep.end else { panic!("{:?}", rep.end) };
    assert_eq!(fault.name(), "plant_fmu_error");
    assert_eq!(fault.sample(), 777);
    // The controller stepped at 777, the plant failed: row t_777 is the last complete one.
    assert_eq!(col(&rep, "time").len(), 778);
}

/// A wall-clock endpoint whose every reading takes 2.5 periods: every deadline is missed
/// whatever the machine does (a sleep never returns early), so this is deterministic.
struct SlowEndpoint {
    u: f64,
    writes: std::sync::Arc<std::sync::Mutex<Vec<f64>>>,
}

impl PlantEndpoint for SlowEndpoint {
    fn describe(&self) -> String {
        "slow".into()
    }
    fn clock(&self) -> ClockMode {
        ClockMode::Wall
    }
    fn start(&mut self, _: &StartInfo) -> Result<(), PlantFault> {
        Ok(())
    }
    fn measure(&mut self, _k: u64) -> Result<f64, PlantFault> {
        std::thread::sleep(std::time::Duration::from_micros(2500));
        Ok(4.0 * self.u)
    }
    fn actuate(&mut self, _k: u64, u: f64) -> Result<(), PlantFault> {
        self.u = u;
        Ok(())
    }
    fn safe_write(&mut self, u: f64) -> Result<(), PlantFault> {
        self.u = u;
        self.writes.lock().unwrap().push(u);
        Ok(())
    }
    fn last_output(&self) -> f64 {
        self.u
    }
    fn stop(&mut self) -> Result<(), PlantFault> {
        Ok(())
    }
}

#[test]
fn consecutive_missed_deadlines_end_the_run_in_the_safe_state() {
    let writes = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let ep = SlowEndpoint { u: 0.0, writes: writes.clone() };
    let mut sf = SafetyConfig { max_consecutive_misses: 5, ramp_v_per_s: 1000.0, ..Default::default() };
    sf.stuck_window = 0;
    let spec = loop_spec(1e-3, 100, sf);
    let rep = run_loop(Integral::component(0.1), Component::endpoint("plant", Box::new(ep)), constant(10.0), &spec);
    let End::Fault { fault, .. } = &rep.end else { panic!("{:?}", rep.end) };
    // Sample 0 is late too (2.5 ms and the wake-up), but the grid starts from it (moved by at
    // least 3 periods): the misses are those of samples 1 to 5.
    assert!(rep.timing.start_shift_samples >= 3, "{}", rep.timing.start_shift_samples);
    assert_eq!(*fault, PlantFault::DeadlineMisses { k: 5, consecutive: 5 });
    assert_eq!(col(&rep, "time").len(), 6);
    assert_eq!(rep.timing.missed_deadlines, 5);
    assert_eq!(*writes.lock().unwrap().last().unwrap(), 0.0);
    let ss = rep.safe_state.as_ref().expect("an endpoint is put in the safe state");
    assert_eq!(ss.final_u, 0.0);
    assert!(rep.timing.table().contains("wake-up latency"));
}

#[test]
fn output_is_clamped_and_slew_limited() {
    let mut sf = SafetyConfig { u_max: 5.0, slew_v_per_s: 1000.0, ..Default::default() }; // 0.1 V per sample
    sf.stuck_window = 0;
    let rep = run_loop(Integral::component(100.0), nominal_plant(), constant(30.0), &loop_spec(TS, 400, sf));
    let (u, uc) = (col(&rep, "u"), col(&rep, "u_ctrl"));
    assert!(u.iter().all(|&u| (0.0..=5.0).contains(&u)));
    assert!(u.windows(2).all(|w| (w[1] - w[0]).abs() <= 0.1 + 1e-12));
    assert!(u.windows(2).any(|w| (w[1] - w[0]).abs() >= 0.1 - 1e-12), "the slew limit was reached");
    assert!(uc.iter().any(|&u| u > 5.0), "the controller asked for more");
    assert_eq!(u[400], 5.0);
}

#[test]
fn hil_table_parses_and_typos_are_named() {
    let cfg = HilConfig::from_toml_str(
        r#"
        duration = 1.0
        [hil]
        plant = "emulated"
        clock = "wall"
        profile = "16bit"
        [hil.scaling]
        sensor_gain_um_per_v = 3.6
        [hil.faults]
        stall_at = 100
        "#,
    )
    .unwrap();
    assert_eq!(cfg.plant, PlantKind::Emulated);
    assert_eq!(cfg.clock, ClockMode::Wall);
    assert_eq!(cfg.scaling.sensor_gain_um_per_v, 3.6);
    assert_eq!(cfg.faults.stall_at, Some(100));
    assert_eq!(cfg.profile.resolve().unwrap().ai_bits, 16);

    let e = HilConfig::from_toml_str("[hil.faults]\nstal_at = 3\n").unwrap_err();
    assert!(format!("{e:#}").contains("stal_at"), "{e:#}");
    let e = HilConfig::from_toml_str("[hil]\nprofile = \"pci9999\"\n").unwrap_err();
    assert!(format!("{e:#}").contains("pci9999"), "{e:#}");
    let e = HilConfig::from_toml_str("[hil.scaling]\nsensor_gain_um_per_v = 0.0\n").unwrap_err();
    assert!(format!("{e:#}").contains("sensor_gain_um_per_v"), "{e:#}");
    let e = HilConfig::from_toml_str("[hil]\nplant = \"comedi\"\n").unwrap_err();
    assert!(format!("{e:#}").contains("hil.device"), "{e:#}");
}

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    plant: PlantArgs,
}

#[test]
fn plant_args_override_the_scenario() {
    let cli = Cli::try_parse_from([
        "x",
        "--plant",
        "comedi:/dev/comedi3",
        "--ai-range",
        "2",
        "--sensor-gain",
        "5",
        "--no-rt",
    ])
    .unwrap();
    assert_eq!(cli.plant.plant, Some(PlantSpec::Comedi("/dev/comedi3".into())));
    let c = cli.plant.apply(&HilConfig::default()).unwrap();
    assert_eq!(c.plant, PlantKind::Comedi);
    assert_eq!(c.device.as_deref(), Some("/dev/comedi3"));
    assert_eq!(c.comedi.ai_range, 2);
    assert_eq!(c.comedi.ao_range, 1);
    assert_eq!(c.scaling.sensor_gain_um_per_v, 5.0);
    assert!(!c.rt.sched_fifo);
    // Emulator faults override the scenario's [hil.faults] (and apply to the emulated DAQ only).
    let cli =
        Cli::try_parse_from(["x", "--plant", "emulated", "--fault", "noise_nm=3.5", "--fault", "stall_at=42"]).unwrap();
    let base = HilConfig::from_toml_str("[hil.faults]\nnoise_nm = 1.0\nseed = 9\n").unwrap();
    let c = cli.plant.apply(&base).unwrap();
    assert_eq!(c.plant, PlantKind::Emulated);
    assert_eq!(c.faults.noise_nm, 3.5);
    assert_eq!(c.faults.stall_at, Some(42));
    assert_eq!(c.faults.seed, 9, "what the command line does not set stays as the scenario has it");

    assert!(Cli::try_parse_from(["x", "--plant", "hardware"]).is_err());
    let cli = Cli::try_parse_from(["x", "--plant", "emulated", "--fault", "nois_nm=1"]).unwrap();
    let e = cli.plant.apply(&HilConfig::default()).unwrap_err();
    assert!(format!("{e:#}").contains("nois_nm"), "{e:#}");
    let cli = Cli::try_parse_from(["x", "--plant", "emulated:/dev/shm/x"]).unwrap();
    assert_eq!(cli.plant.apply(&HilConfig::default()).unwrap().device.as_deref(), Some("/dev/shm/x"));
}

#[test]
fn plant_options_that_do_not_apply_are_errors() {
    for (args, option, plant) in [
        (&["--fault", "noise_nm=1"][..], "--fault", "--plant fmu"),
        (&["--plant", "comedi:/dev/comedi0", "--fault", "noise_nm=1"][..], "--fault", "--plant comedi"),
        (&["--daq-profile", "16bit"][..], "--daq-profile", "--plant fmu"),
        (&["--clock", "wall"][..], "--clock", "--plant fmu"),
        (&["--plant", "emulated", "--ai-channel", "3"][..], "--ai-channel", "--plant emulated"),
        (&["--ao-range", "0"][..], "--ao-range", "--plant fmu"),
        (&["--comedi-lib", "/x.so"][..], "--comedi-lib", "--plant fmu"),
        (&["--sensor-gain", "4"][..], "--sensor-gain", "--plant fmu"),
    ] {
        let cli = Cli::try_parse_from(std::iter::once("x").chain(args.iter().copied())).unwrap();
        let e = format!("{:#}", cli.plant.apply(&HilConfig::default()).unwrap_err());
        assert!(e.contains(option) && e.contains(plant) && e.contains("only"), "{args:?}: {e}");
    }
}

#[test]
fn build_endpoint_fmu_has_none_and_comedi_reports_missing_library() {
    let args = PlantArgs::default();
    let e = build_endpoint(&args, &HilConfig::default(), EndpointContext::default()).err().unwrap();
    assert!(format!("{e:#}").contains("component of the system"), "{e:#}");
    let mut h = HilConfig { plant: PlantKind::Comedi, device: Some("/dev/comedi0".into()), ..Default::default() };
    h.comedi.library = Some("/nonexistent/libcomedi.so.0".into());
    let e = build_endpoint(&args, &h, EndpointContext::default()).err().unwrap();
    assert!(format!("{e:#}").contains("libcomedi0"), "{e:#}");
}
