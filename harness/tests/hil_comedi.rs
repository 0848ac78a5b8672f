//! The Comedi backend against a fake libcomedi built from tests/fixtures/stub_comedi.c: the
//! binding's calls, the device's own conversions, and the error paths.
mod hil_support;

use std::path::Path;

use harness::cosim::{Component, End};
use harness::endpoint::{PlantEndpoint, PlantFault, Scaling};
use harness::hil::comedi::ComediEndpoint;
use harness::hil::{HilConfig, PlantKind};
use hil_support::*;

struct Stub {
    lib: libloading::Library,
}

impl Stub {
    fn load(path: &Path) -> Stub {
        // SAFETY: our own test library.
        Stub { lib: unsafe { libloading::Library::new(path) }.unwrap() }
    }
    fn count(&self, which: i32) -> i32 {
        // SAFETY: `stub_count` in stub_comedi.c has exactly this C signature; `lib` stays loaded
        // for the call.
        unsafe { self.lib.get::<unsafe extern "C" fn(i32) -> i32>(b"stub_count\0").unwrap()(which) }
    }
    fn ao_code(&self) -> u32 {
        // SAFETY: `stub_ao_code` in stub_comedi.c has exactly this C signature; `lib` stays loaded
        // for the call.
        unsafe { self.lib.get::<unsafe extern "C" fn(u32) -> u32>(b"stub_ao_code\0").unwrap()(0) }
    }
    fn force_ai_code(&self, c: i64) {
        // SAFETY: `stub_force_ai_code` in stub_comedi.c has exactly this C signature; `lib` stays loaded
        // for the call.
        unsafe { self.lib.get::<unsafe extern "C" fn(i64)>(b"stub_force_ai_code\0").unwrap()(c) }
    }
    fn fail_read_after(&self, n: i64) {
        // SAFETY: `stub_fail_read_after` in stub_comedi.c has exactly this C signature; `lib` stays loaded
        // for the call.
        unsafe { self.lib.get::<unsafe extern "C" fn(i64)>(b"stub_fail_read_after\0").unwrap()(n) }
    }
    fn fail_write(&self, on: i32) {
        // SAFETY: `stub_fail_write` in stub_comedi.c has exactly this C signature; `lib` stays loaded
        // for the call.
        unsafe { self.lib.get::<unsafe extern "C" fn(i32)>(b"stub_fail_write\0").unwrap()(on) }
    }
}

fn cfg(lib: &Path) -> HilConfig {
    let mut c = HilConfig { plant: PlantKind::Comedi, device: Some("/dev/comedi_stub0".into()), ..Default::default() };
    c.comedi.library = Some(lib.to_path_buf());
    c
}

fn err_text<T>(r: anyhow::Result<T>) -> String {
    match r {
        Ok(_) => panic!("expected an error"),
        Err(e) => format!("{e:#}"),
    }
}

#[test]
fn missing_library_says_what_to_install() {
    let e = err_text(ComediEndpoint::open(&cfg(Path::new("/nonexistent/libcomedi.so.0"))));
    assert!(e.contains("needs comedilib"), "{e}");
    assert!(e.contains("libcomedi0"), "{e}");
    assert!(e.contains("/nonexistent/libcomedi.so.0"), "{e}");
}

#[test]
fn library_without_a_symbol_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let lib = build_stub(dir.path(), &["-DOMIT_TO_PHYS"]);
    let e = err_text(ComediEndpoint::open(&cfg(&lib)));
    assert!(e.contains("lacks comedi_to_phys"), "{e}");
}

#[test]
fn nonexistent_device_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let lib = build_stub(dir.path(), &[]);
    let mut c = cfg(&lib);
    c.device = Some("/dev/comedi_missing7".into());
    let e = err_text(ComediEndpoint::open(&c));
    assert!(e.contains("cannot open Comedi device /dev/comedi_missing7"), "{e}");
    assert!(e.contains("No such file or directory"), "{e}");
    assert!(e.contains("does not exist"), "{e}");
}

#[test]
fn bad_subdevice_channel_and_range_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let lib = build_stub(dir.path(), &[]);
    let mut c = cfg(&lib);
    c.comedi.ai_subdevice = Some(1);
    assert!(err_text(ComediEndpoint::open(&c)).contains("subdevice 1 is not an analog-input subdevice"));
    let mut c = cfg(&lib);
    c.comedi.ai_channel = 20;
    assert!(err_text(ComediEndpoint::open(&c)).contains("channel 20 does not exist"));
    let mut c = cfg(&lib);
    c.comedi.ao_range = 5;
    assert!(err_text(ComediEndpoint::open(&c)).contains("range 5 does not exist"));
}

#[test]
fn subdevices_by_type_ranges_and_conversions() {
    let dir = tempfile::tempdir().unwrap();
    let lib = build_stub(dir.path(), &[]);
    let stub = Stub::load(&lib);
    let mut c = cfg(&lib);
    c.scaling = Scaling { sensor_gain_um_per_v: 2.0, sensor_offset_um: 1.0, ..Default::default() };
    {
        let mut ep = ComediEndpoint::open(&c).unwrap();
        // PCI-1710 profile: AI found on subdevice 0 with range 4 = +-10 V, AO on 1 with range 1 = 0-10 V.
        assert_eq!((ep.ai().subdevice, ep.ai().range, ep.ai().maxdata), (0, 4, 4095));
        assert_eq!((ep.ai().table.min, ep.ai().table.max), (-10.0, 10.0));
        assert_eq!((ep.ao().subdevice, ep.ao().range), (1, 1));
        assert_eq!((ep.ao().table.min, ep.ao().table.max), (0.0, 10.0));
        assert_eq!(stub.count(4), 1, "OOR behaviour must be set to COMEDI_OOR_NAN");
        assert_eq!(stub.count(0), 1);
        // Opening wrote 0 V.
        assert_eq!(stub.ao_code(), 0);
        assert_eq!(ep.last_output(), 0.0);

        ep.actuate(0, 5.0).unwrap();
        // comedi_from_phys(5 V on 0-10 V, 12 bit) = floor(5/10 * 4095 + 0.5).
        assert_eq!(stub.ao_code(), 2048);
        assert_eq!(stub.count(6), 1, "written with the configured AO range");
        let v_ao = 2048.0 * 10.0 / 4095.0;
        assert!((ep.last_output() - v_ao).abs() < 1e-12);
        // Loopback: AI reads the AO volts through the +-10 V range.
        let x = ep.measure(0).unwrap();
        let ai_code = ((v_ao + 10.0) / 20.0 * 4095.0 + 0.5).floor();
        let expect = 2.0 * (-10.0 + 20.0 * ai_code / 4095.0) + 1.0;
        assert!((x - expect).abs() < 1e-12, "x {x} expected {expect}");
        assert!((x - (2.0 * 5.0 + 1.0)).abs() < 2.0 * 2.0 * 20.0 / 4095.0);
        assert_eq!(stub.count(5), 4, "read with the configured AI range");
        assert_eq!(stub.count(7), 0, "ground reference");
        // Out of the AO range: clamped to 10 V, not wrapped.
        ep.actuate(1, 50.0).unwrap();
        assert_eq!(stub.ao_code(), 4095);
        ep.actuate(2, -3.0).unwrap();
        assert_eq!(stub.ao_code(), 0);
    }
    assert_eq!(stub.count(1), 1, "the device is closed when the endpoint drops");
}

#[test]
fn out_of_range_codes_and_daq_errors_are_faults() {
    let dir = tempfile::tempdir().unwrap();
    let lib = build_stub(dir.path(), &[]);
    let stub = Stub::load(&lib);
    let mut ep = ComediEndpoint::open(&cfg(&lib)).unwrap();
    stub.force_ai_code(4095);
    assert!(matches!(ep.measure(3), Err(PlantFault::OutOfRange { k: 3, code: 4095, maxdata: 4095 })));
    stub.force_ai_code(0);
    assert!(matches!(ep.measure(4), Err(PlantFault::OutOfRange { k: 4, code: 0, .. })));
    stub.force_ai_code(2047);
    assert!(ep.measure(5).unwrap().abs() < 0.01);
    stub.fail_read_after(0);
    match ep.measure(6) {
        Err(PlantFault::Daq { k: 6, call: "comedi_data_read", errno, message }) => {
            assert_eq!(errno, libc::EIO);
            assert_eq!(message, "Input/output error");
        }
        other => panic!("expected a DAQ error, got {other:?}"),
    }
    stub.fail_write(1);
    match ep.actuate(7, 1.0) {
        Err(f @ PlantFault::Daq { .. }) => {
            assert_eq!(f.name(), "daq_error");
            assert!(f.to_string().contains("comedi_data_write"), "{f}");
        }
        other => panic!("expected a DAQ error, got {other:?}"),
    }
}

/// The closed loop through the stub (a static loopback stage), with the read failing at sample
/// 300: the fault is named, the 300 complete rows are kept, and the DAC ends at 0 V after the ramp.
#[test]
fn closed_loop_through_stub_ends_safe_on_daq_error() {
    let dir = tempfile::tempdir().unwrap();
    let lib = build_stub(dir.path(), &[]);
    let stub = Stub::load(&lib);
    stub.fail_read_after(300);
    let ep = ComediEndpoint::open(&cfg(&lib)).unwrap();
    let mut sf = harness::hil::SafetyConfig { max_consecutive_misses: u64::MAX, ..Default::default() }; // this machine stalls; no timing is asserted
    sf.stuck_window = 0; // a static stage at its set point reads a constant code
    let ramp = sf.ramp_v_per_s;
    // x = 4 µm/V * u through the loopback; g = 0.05 V/µm converges in a few tens of samples.
    let spec = loop_spec(5e-4, 1000, sf);
    let rep = run_loop(Integral::component(0.05), Component::endpoint("plant", Box::new(ep)), constant(20.0), &spec);
    let End::Fault { fault: f, .. } = &rep.end else { panic!("the read error must end the run: {:?}", rep.end) };
    assert_eq!(f.name(), "daq_error");
    assert_eq!(f.sample(), 300);
    let x = col(&rep, "x_meas");
    assert_eq!(x.len(), 300);
    let last_x = *x.last().unwrap();
    assert!((last_x - 20.0).abs() < 0.05, "loop did not track: {last_x}");
    let ss = rep.safe_state.as_ref().unwrap();
    assert_eq!(*ss.u.last().unwrap(), 0.0);
    assert_eq!(ss.final_u, 0.0);
    assert_eq!(stub.ao_code(), 0, "the DAC must end at 0 V");
    // The ramp is bounded: no step larger than ramp_v_per_s * ts.
    let du = ramp * 5e-4 + 1e-12;
    let mut prev = *col(&rep, "u").last().unwrap();
    for &u in &ss.u {
        assert!((u - prev).abs() <= du, "ramp step {prev} -> {u}");
        prev = u;
    }
    assert!(harness::experiment::hil_summary(&rep).contains("daq_error"));
    assert!(rep.timing.wall_clock);
    assert_eq!(rep.timing.wake_latency.count, 301, "samples 0..=300 woke up; 300 failed to read");
}
