//! The shared closed loop with the plant-simulation endpoint (`--plant fmu`) and fake endpoints:
//! FMU errors, missed deadlines, limits, and the scenario/command-line configuration.
mod hil_support;

use clap::Parser;
use harness::closed_loop::run_closed_loop;
use harness::endpoint::{ClockMode, PlantEndpoint, PlantFault, SimEndpoint, StartInfo};
use harness::hil::{build_endpoint, EndpointContext, HilConfig, PlantArgs, PlantKind, PlantSpec};
use hil_support::*;

const TS: f64 = 1e-4;

#[test]
fn pure_loop_tracks_the_paper_sine() {
    let mut ep = SimEndpoint::new(nominal_plant(), "pure");
    let rep = run_closed_loop(&mut ep, &mut fosmc(TS), &sine, &loop_cfg(TS, 20_000)).unwrap();
    assert!(rep.fault.is_none());
    assert_eq!(rep.trace.len(), 20_000);
    // t_k = t0 + k ts exactly, no accumulated drift.
    assert_eq!(rep.trace.time[19_999], 19_999.0 * TS);
    let e_max = rep.trace.e[10_000..].iter().fold(0.0f64, |m, e| m.max(e.abs()));
    assert!(e_max < 0.5, "FOSMC max |e| over the second period {e_max} µm");
    assert!(!rep.timing.wall_clock);
    assert_eq!(rep.timing.controller_step.count, 20_000);
    // The end-of-run ramp brought the output to 0 V.
    assert_eq!(rep.safe_state.final_u, 0.0);
    assert!(rep.fault.is_none() && rep.stop_reason() == "completed");
}

#[test]
fn controller_fmu_error_ends_in_safe_state() {
    let mut ep = SimEndpoint::new(nominal_plant(), "pure");
    let mut c = FailingController { inner: fosmc(TS), at: 1234, k: 0 };
    let rep = run_closed_loop(&mut ep, &mut c, &sine, &loop_cfg(TS, 5000)).unwrap();
    let f = rep.fault.clone().unwrap();
    assert_eq!(f.name(), "controller_fmu_error");
    assert_eq!(f.sample(), 1234);
    assert_eq!(rep.trace.len(), 1234);
    assert!(f.to_string().contains("fmi2Error"));
    assert_eq!(rep.safe_state.final_u, 0.0);
    // The stage followed the ramp (the plant was stepped through the safe state).
    assert!(rep.safe_state.u.len() as u64 > rep.safe_state.hold_samples);
}

#[test]
fn plant_fmu_error_ends_in_safe_state() {
    let mut ep = SimEndpoint::new(FailingPlant { inner: nominal_plant(), at: 777, k: 0 }, "failing plant");
    let rep = run_closed_loop(&mut ep, &mut fosmc(TS), &sine, &loop_cfg(TS, 5000)).unwrap();
    let f = rep.fault.clone().unwrap();
    assert_eq!(f.name(), "plant_fmu_error");
    assert_eq!(f.sample(), 777);
    // Sample 777 was measured and recorded; its actuation failed.
    assert_eq!(rep.trace.len(), 778);
    assert_eq!(rep.safe_state.final_u, 0.0);
}

/// A wall-clock endpoint whose every reading takes 2.5 periods: every deadline is missed
/// whatever the machine does (a sleep never returns early), so this is deterministic.
struct SlowEndpoint {
    u: f64,
    writes: Vec<f64>,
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
        self.writes.push(u);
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
fn consecutive_missed_deadlines_end_the_run() {
    let mut ep = SlowEndpoint { u: 0.0, writes: Vec::new() };
    let mut lc = loop_cfg(1e-3, 100);
    lc.safety.max_consecutive_misses = 5;
    lc.safety.ramp_v_per_s = 1000.0;
    let mut c = Integral { u: 0.0, g: 0.1 };
    let rep = run_closed_loop(&mut ep, &mut c, &|_t: f64| (10.0, 0.0), &lc).unwrap();
    let f = rep.fault.clone().unwrap();
    assert_eq!(f, PlantFault::DeadlineMisses { k: 4, consecutive: 5 });
    assert_eq!(rep.trace.len(), 5);
    assert_eq!(rep.timing.missed_deadlines, 5);
    assert_eq!(*ep.writes.last().unwrap(), 0.0);
    assert!(rep.timing_table().contains("wake-up latency"));
}

#[test]
fn output_is_clamped_and_slew_limited() {
    let mut ep = SimEndpoint::new(nominal_plant(), "pure");
    let mut lc = loop_cfg(TS, 400);
    lc.safety.u_max = 5.0;
    lc.safety.slew_v_per_s = 1000.0; // 0.1 V per sample
    lc.safety.stuck_window = 0;
    let mut c = Integral { u: 0.0, g: 100.0 }; // wildly aggressive
    let rep = run_closed_loop(&mut ep, &mut c, &|_t: f64| (30.0, 0.0), &lc).unwrap();
    assert!(rep.trace.u.iter().all(|&u| (0.0..=5.0).contains(&u)));
    assert!(rep.trace.u.windows(2).all(|w| (w[1] - w[0]).abs() <= 0.1 + 1e-12));
    assert!(rep.trace.u_ctrl.iter().any(|&u| u > 5.0), "the controller asked for more");
    assert_eq!(rep.trace.u[399], 5.0);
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
        "--fault",
        "noise_nm=3.5",
        "--fault",
        "stall_at=42",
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
    assert_eq!(c.faults.noise_nm, 3.5);
    assert_eq!(c.faults.stall_at, Some(42));
    assert!(!c.rt.sched_fifo);

    assert!(Cli::try_parse_from(["x", "--plant", "hardware"]).is_err());
    let cli = Cli::try_parse_from(["x", "--fault", "nois_nm=1"]).unwrap();
    let e = cli.plant.apply(&HilConfig::default()).unwrap_err();
    assert!(format!("{e:#}").contains("nois_nm"), "{e:#}");
    let cli = Cli::try_parse_from(["x", "--plant", "emulated:/dev/shm/x"]).unwrap();
    assert_eq!(cli.plant.apply(&HilConfig::default()).unwrap().device.as_deref(), Some("/dev/shm/x"));
}

#[test]
fn build_endpoint_fmu_uses_the_given_plant_and_comedi_reports_missing_library() {
    let args = PlantArgs::default();
    let ep = build_endpoint(
        &args,
        &HilConfig::default(),
        EndpointContext { plant_sim: Some(Box::new(nominal_plant())), ..Default::default() },
    )
    .unwrap();
    assert_eq!(ep.clock(), ClockMode::LockStep);
    let e = build_endpoint(&args, &HilConfig::default(), EndpointContext::default()).err().unwrap();
    assert!(format!("{e:#}").contains("plant FMU"));
    let mut h = HilConfig { plant: PlantKind::Comedi, device: Some("/dev/comedi0".into()), ..Default::default() };
    h.comedi.library = Some("/nonexistent/libcomedi.so.0".into());
    let e = build_endpoint(&args, &h, EndpointContext::default()).err().unwrap();
    assert!(format!("{e:#}").contains("libcomedi0"), "{e:#}");
}
