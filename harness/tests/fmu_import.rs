//! FMU import: hostile and unacceptable archives (each a clear error, nothing left behind) and
//! the generic call paths on a third-party-like FMU compiled from C by the test.
mod common;

use std::path::Path;

use common::*;
use harness::fmu::{Causality, Fmu, FmuError, LoadOptions, Status, UnpackLimits, Value, VarType};

fn opts(tmp: &Path) -> LoadOptions {
    LoadOptions { temp_parent: Some(tmp.to_path_buf()), ..Default::default() }
}

fn isolated(tmp: &Path) -> LoadOptions {
    let iso = harness::fmu::Isolation {
        call_timeout: std::time::Duration::from_secs(10),
        exe: env!("CARGO_BIN_EXE_harness").into(),
    };
    LoadOptions { temp_parent: Some(tmp.to_path_buf()), isolate: Some(iso), ..Default::default() }
}

/// Load `fmu` with the temp parent `tmp`, expect an error containing every `needles`, and
/// check that the unpack directory is gone. The same isolated (`--isolate`): the archive is
/// refused by the master, or what only the binary tells by the child, with the same message.
fn expect_error(fmu: &Path, tmp: &Path, needles: &[&str]) -> FmuError {
    let before = list_dir(tmp);
    let err = Fmu::load(fmu, &opts(tmp)).expect_err("load must fail");
    let msg = err.to_string();
    assert!(msg.contains(&fmu.display().to_string()), "message names the file: {msg}");
    for n in needles {
        assert!(msg.contains(n), "message {msg:?} should contain {n:?}");
    }
    assert_eq!(list_dir(tmp), before, "temporary files left behind");
    let iso = match Fmu::load(fmu, &isolated(tmp)) {
        Err(e) => e.to_string(),
        Ok(f) => {
            let e = harness::fmu::host::HostedInstance::spawn(&f, "i", &mut Default::default())
                .err()
                .expect("the host must refuse it")
                .to_string();
            drop(f);
            e
        }
    };
    for n in needles {
        assert!(iso.contains(n), "isolated: message {iso:?} should contain {n:?}");
    }
    assert_eq!(list_dir(tmp), before, "isolated: temporary files left behind");
    err
}

struct Setup {
    _dir: tempfile::TempDir,
    root: std::path::PathBuf,
    tmp: std::path::PathBuf,
}

fn setup() -> Setup {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let tmp = root.join("tmp");
    std::fs::create_dir(&tmp).unwrap();
    Setup { _dir: dir, root, tmp }
}

fn md() -> Vec<u8> {
    test_model_description("M", GUID).into_bytes()
}

#[test]
fn zip_slip_entry_is_rejected() {
    let s = setup();
    let f = s.root.join("slip.fmu");
    write_zip(&f, &[Entry::File("modelDescription.xml", md()), Entry::File("resources/../../evil.txt", b"x".to_vec())]);
    expect_error(&f, &s.tmp, &["'..'", "resources/../../evil.txt"]);
    assert!(!s.root.join("evil.txt").exists() && !s.tmp.join("evil.txt").exists());
}

#[test]
fn absolute_path_entry_is_rejected() {
    let s = setup();
    let f = s.root.join("abs.fmu");
    let target = s.root.join("absolute-evil.txt");
    let name = target.display().to_string();
    write_zip(&f, &[Entry::File("modelDescription.xml", md()), Entry::File(&name, b"x".to_vec())]);
    expect_error(&f, &s.tmp, &["absolute path"]);
    assert!(!target.exists());
}

#[test]
fn symlink_entry_is_rejected() {
    let s = setup();
    let f = s.root.join("link.fmu");
    write_zip(&f, &[Entry::File("modelDescription.xml", md()), Entry::Symlink("resources/passwd", "/etc/passwd")]);
    expect_error(&f, &s.tmp, &["symbolic link", "resources/passwd"]);
}

#[test]
fn truncated_zip_is_rejected() {
    let s = setup();
    let good = build_test_fmu(&s.root, "Trunc", &[]);
    let bytes = std::fs::read(&good).unwrap();
    let f = s.root.join("truncated.fmu");
    std::fs::write(&f, &bytes[..bytes.len() / 2]).unwrap();
    expect_error(&f, &s.tmp, &["zip"]);
}

#[test]
fn non_zip_is_rejected() {
    let s = setup();
    let f = s.root.join("text.fmu");
    std::fs::write(&f, "this is not an archive\n").unwrap();
    expect_error(&f, &s.tmp, &["not a readable zip archive"]);
    let missing = s.root.join("does-not-exist.fmu");
    let err = Fmu::load(&missing, &opts(&s.tmp)).unwrap_err();
    assert!(matches!(err, FmuError::Io { .. }), "{err}");
}

#[test]
fn missing_model_description_is_rejected() {
    let s = setup();
    let f = s.root.join("nomd.fmu");
    write_zip(&f, &[Entry::File("resources/x.txt", b"x".to_vec())]);
    expect_error(&f, &s.tmp, &["modelDescription.xml", "missing"]);
}

#[test]
fn malformed_xml_is_rejected() {
    let s = setup();
    let f = s.root.join("badxml.fmu");
    write_zip(&f, &[Entry::File("modelDescription.xml", b"<fmiModelDescription fmiVersion=\"2.0\"><CoSim".to_vec())]);
    expect_error(&f, &s.tmp, &["malformed XML"]);
}

#[test]
fn unknown_fmi_version_is_rejected() {
    let s = setup();
    let f = s.root.join("fmi4.fmu");
    let xml = r#"<?xml version="1.0"?><fmiModelDescription fmiVersion="4.0" modelName="M" instantiationToken="{x}"><CoSimulation modelIdentifier="M"/><ModelVariables/><ModelStructure/></fmiModelDescription>"#;
    write_zip(&f, &[Entry::File("modelDescription.xml", xml.as_bytes().to_vec())]);
    let e = expect_error(&f, &s.tmp, &["\"4.0\"", "not supported"]);
    assert!(matches!(e, FmuError::UnsupportedVersion { .. }));
}

#[test]
fn model_exchange_only_is_rejected() {
    let s = setup();
    let f = s.root.join("me.fmu");
    let xml = test_model_description("M", GUID).replace("<CoSimulation modelIdentifier=\"M\" canHandleVariableCommunicationStepSize=\"true\" canGetAndSetFMUstate=\"true\"/>", "<ModelExchange modelIdentifier=\"M\"/>");
    write_zip(&f, &[Entry::File("modelDescription.xml", xml.into_bytes())]);
    expect_error(&f, &s.tmp, &["not a Co-Simulation FMU", "Model Exchange only"]);
}

#[test]
fn missing_linux64_binary_is_rejected() {
    let s = setup();
    let f = s.root.join("nobin.fmu");
    write_zip(&f, &[Entry::File("modelDescription.xml", md()), Entry::File("binaries/win64/M.dll", b"MZ".to_vec())]);
    expect_error(&f, &s.tmp, &["binaries/linux64/M.so", "no binary for this platform"]);
}

#[test]
fn decompression_bomb_is_stopped_at_the_limit() {
    let s = setup();
    let limits = UnpackLimits {
        max_entry_bytes: 1 << 20,
        max_total_bytes: 4 << 20,
        max_description_bytes: 64 << 10,
        max_entries: 100,
    };
    let load = |f: &Path| {
        let before = list_dir(&s.tmp);
        let o = LoadOptions { temp_parent: Some(s.tmp.clone()), limits, ..Default::default() };
        let e = Fmu::load(f, &o).unwrap_err().to_string();
        assert_eq!(list_dir(&s.tmp), before);
        e
    };
    // 64 MiB of zeros deflate to about 64 KiB: a resource bomb.
    let f = s.root.join("bomb.fmu");
    write_zip(
        &f,
        &[Entry::File("modelDescription.xml", md()), Entry::File("resources/zeros.bin", vec![0u8; 64 << 20])],
    );
    assert!(std::fs::metadata(&f).unwrap().len() < 1 << 20);
    let e = load(&f);
    assert!(e.contains("resources/zeros.bin") && e.contains("decompression bomb"), "{e}");
    // The same in the model description (a tighter bound).
    let mut xml = md();
    xml.extend(std::iter::repeat_n(b' ', 1 << 20));
    let f = s.root.join("xmlbomb.fmu");
    write_zip(&f, &[Entry::File("modelDescription.xml", xml)]);
    let e = load(&f);
    assert!(e.contains("modelDescription.xml") && e.contains(&(64u64 << 10).to_string()), "{e}");
    // Many entries each under the per-entry bound but over the total.
    let f = s.root.join("total.fmu");
    let chunk = vec![0u8; 900 << 10];
    let names: Vec<String> = (0..6).map(|i| format!("resources/part{i}.bin")).collect();
    let mut entries = vec![Entry::File("modelDescription.xml", md())];
    entries.extend(names.iter().map(|n| Entry::File(n.as_str(), chunk.clone())));
    write_zip(&f, &entries);
    let e = load(&f);
    assert!(e.contains("in total"), "{e}");
}

#[test]
fn missing_functions_are_all_named() {
    let s = setup();
    let f = build_test_fmu(&s.root, "Partial", &["OMIT_SOME"]);
    let e = expect_error(&f, &s.tmp, &["fmi2CancelStep", "fmi2GetStringStatus", "2 required"]);
    assert!(matches!(e, FmuError::MissingFunctions { ref missing, .. } if missing.len() == 2));
}

#[test]
fn wrong_guid_is_rejected_at_instantiate_with_the_fmu_log() {
    let s = setup();
    let dir = s.root.join("g");
    std::fs::create_dir(&dir).unwrap();
    let lib = compile_test_library(&dir.join("G.so"), &[]);
    let f = s.root.join("guid.fmu");
    write_zip(
        &f,
        &[
            Entry::File("modelDescription.xml", test_model_description("G", "{another-guid}").into_bytes()),
            Entry::File("binaries/linux64/G.so", std::fs::read(lib).unwrap()),
        ],
    );
    let fmu = Fmu::load(&f, &opts(&s.tmp)).unwrap();
    let e = fmu.instantiate("g1").unwrap_err().to_string();
    assert!(e.contains("fmi2Instantiate returned NULL") && e.contains("wrong GUID {another-guid}"), "{e}");
    // Isolated, the child's refusal comes back with the same words.
    let iso = Fmu::load(&f, &isolated(&s.tmp)).unwrap();
    let e = harness::fmu::host::HostedInstance::spawn(&iso, "g1", &mut Default::default()).err().unwrap().to_string();
    assert!(e.contains("fmi2Instantiate returned NULL") && e.contains("wrong GUID {another-guid}"), "{e}");
    drop(iso);
    drop(fmu);
    assert!(list_dir(&s.tmp).is_empty(), "unpack dir removed with the last handle");
}

#[test]
fn variables_instance_calls_and_cleanup() {
    let s = setup();
    let f = build_test_fmu(&s.root, "Good", &[]);
    let fmu = Fmu::load(&f, &opts(&s.tmp)).unwrap();
    assert_eq!(list_dir(&s.tmp).len(), 1);
    assert!(fmu.unpacked_dir().join("resources/readme.txt").is_file());
    assert_eq!(fmu.model_identifier(), "Good");
    let y = fmu.variable("y").unwrap();
    assert_eq!((y.vr, y.ty, y.causality), (3, VarType::Real, Causality::Output));
    assert!(y.has_no_feedthrough());
    assert!(!fmu.variable("ku").unwrap().has_no_feedthrough());
    assert_eq!(fmu.variable("mode").unwrap().ty, VarType::Enumeration);
    assert_eq!(fmu.variable("mode").unwrap().start, Some(Value::Integer(1)));
    assert_eq!(fmu.variable("enable").unwrap().start, Some(Value::Boolean(true)));
    let e = fmu.variable("ky").unwrap_err().to_string();
    assert!(e.contains("no variable named 'ky'") && e.contains("'ku'"), "{e}");
    assert_eq!(fmu.outputs().count(), 4);

    let mut a = fmu.instantiate("a").unwrap();
    a.setup_experiment(None, 0.0, None).unwrap();
    a.set_real(&[1, 0], &[2.0, 3.0]).unwrap();
    a.set_integer(&[9], &[10]).unwrap();
    a.enter_initialization_mode().unwrap();
    a.exit_initialization_mode().unwrap();
    for k in 0..4 {
        a.do_step(k as f64 * 0.5, 0.5).unwrap();
    }
    let mut r = [0.0; 2];
    a.get_real(&[3, 4], &mut r).unwrap();
    assert_eq!(r, [4.0 * 0.5 * 2.0 * 3.0, 6.0]);
    let mut i = [0];
    a.get_integer(&[5], &mut i).unwrap();
    assert_eq!(i, [14]);
    let mut b = [0];
    a.get_boolean(&[6], &mut b).unwrap();
    assert_eq!(b, [1]);
    // FMU state round trip.
    let st = a.get_fmu_state().unwrap();
    a.do_step(2.0, 0.5).unwrap();
    a.set_fmu_state(&st).unwrap();
    a.get_real(&[3], &mut r[..1]).unwrap();
    assert_eq!(r[0], 12.0);
    a.free_fmu_state(st).unwrap();
    // A bad value reference: fmi2Error with the FMU's message.
    let e = a.get_real(&[77], &mut r[..1]).unwrap_err();
    assert_eq!(e.status(), Some(Status::Error));
    assert!(e.to_string().contains("no Real with value reference 77"), "{e}");
    // Length mismatch is caught before the call.
    assert!(a.set_real(&[0, 1], &[1.0]).is_err());
    drop(a);
    drop(fmu);
    assert!(list_dir(&s.tmp).is_empty());
}

#[test]
fn discard_and_error_carry_the_fmu_log() {
    let s = setup();
    let f = build_test_fmu(&s.root, "Disc", &["DISCARD_AT_STEP=3"]);
    let fmu = Fmu::load(&f, &opts(&s.tmp)).unwrap();
    let mut a = fmu.instantiate("d").unwrap();
    a.setup_experiment(None, 0.0, None).unwrap();
    a.enter_initialization_mode().unwrap();
    a.exit_initialization_mode().unwrap();
    a.do_step(0.0, 0.1).unwrap();
    a.do_step(0.1, 0.1).unwrap();
    let e = a.do_step(0.2, 0.1).unwrap_err();
    assert_eq!(e.status(), Some(Status::Discard));
    // The printf-style message went through the variadic logger ('%%' and '%s' expanded).
    assert!(e.to_string().contains("cannot go on at t=0.2 (100% sure)"), "{e}");
    assert!(a.wants_to_terminate().unwrap());

    let f = build_test_fmu(&s.root, "Err", &["ERROR_AT_STEP=1"]);
    let fmu = Fmu::load(&f, &opts(&s.tmp)).unwrap();
    let mut a = fmu.instantiate("e").unwrap();
    a.setup_experiment(None, 0.0, None).unwrap();
    a.enter_initialization_mode().unwrap();
    a.exit_initialization_mode().unwrap();
    let e = a.do_step(0.0, 0.1).unwrap_err();
    assert_eq!(e.status(), Some(Status::Error));
    assert!(e.to_string().contains("model exploded at t=0"), "{e}");
}

#[test]
fn after_fatal_every_call_but_free_is_refused_without_reaching_the_fmu() {
    let s = setup();
    let f = build_test_fmu(&s.root, "Doomed", &["FATAL_AT_STEP=2"]);
    let fmu = Fmu::load(&f, &opts(&s.tmp)).unwrap();
    let mut a = fmu.instantiate("inst1").unwrap();
    a.setup_experiment(None, 0.0, None).unwrap();
    a.enter_initialization_mode().unwrap();
    a.exit_initialization_mode().unwrap();
    a.do_step(0.0, 0.1).unwrap();
    let st = a.get_fmu_state().unwrap();
    let e = a.do_step(0.1, 0.1).unwrap_err();
    assert_eq!(e.status(), Some(Status::Fatal));
    assert!(e.to_string().contains("internal state corrupt at t=0.1"), "{e}");

    let (mut r, mut i) = ([0.0], [0]);
    let refused: Vec<(&str, FmuError)> = vec![
        ("fmi2DoStep", a.do_step(0.2, 0.1).unwrap_err()),
        ("fmi2GetReal", a.get_real(&[3], &mut r).unwrap_err()),
        ("fmi2SetReal", a.set_real(&[0], &[1.0]).unwrap_err()),
        ("fmi2GetInteger", a.get_integer(&[5], &mut i).unwrap_err()),
        ("fmi2SetInteger", a.set_integer(&[9], &[1]).unwrap_err()),
        ("fmi2GetBoolean", a.get_boolean(&[6], &mut i).unwrap_err()),
        ("fmi2SetBoolean", a.set_boolean(&[7], &[1]).unwrap_err()),
        ("fmi2SetReal", a.set_value(0, Value::Real(2.0)).unwrap_err()),
        ("fmi2GetReal", a.get_value(3, VarType::Real).unwrap_err()),
        ("fmi2GetFMUstate", a.get_fmu_state().unwrap_err()),
        ("fmi2SetFMUstate", a.set_fmu_state(&st).unwrap_err()),
        ("fmi2FreeFMUstate", a.free_fmu_state(st).unwrap_err()),
        ("fmi2GetRealStatus", a.last_successful_time().unwrap_err()),
        ("fmi2GetBooleanStatus", a.wants_to_terminate().unwrap_err()),
        ("fmi2CancelStep", a.cancel_step().unwrap_err()),
        ("fmi2SetupExperiment", a.setup_experiment(None, 0.0, None).unwrap_err()),
        ("fmi2EnterInitializationMode", a.enter_initialization_mode().unwrap_err()),
        ("fmi2ExitInitializationMode", a.exit_initialization_mode().unwrap_err()),
        ("fmi2Reset", a.reset().unwrap_err()),
        ("fmi2Terminate", a.terminate().unwrap_err()),
    ];
    for (call, e) in &refused {
        assert!(matches!(e, FmuError::Refused { .. }), "{call}: {e:?}");
        assert_eq!(
            e.to_string(),
            format!(
                "FMU 'Doomed' (instance 'inst1'): {call} not called: the instance returned fmi2Fatal earlier \
                 (from fmi2DoStep)"
            )
        );
    }
    // None of them reached the FMU, and neither does dropping the instance (fmi2FreeInstance only, no
    // fmi2Terminate or fmi2FreeFMUstate): the library counts every other call made after its fmi2Fatal.
    let so = fmu.unpacked_dir().join("binaries/linux64/Doomed.so");
    // SAFETY: the library the FMU already loaded (dlopen returns the same handle; its constructors have
    // run), and `test_calls_after_fatal` is a C int defined by test_fmu.c under FATAL_AT_STEP.
    let lib = unsafe { libloading::Library::new(&so) }.unwrap();
    // SAFETY: as above: the symbol is an `int` that lives as long as `lib`.
    let calls_after_fatal = unsafe { **lib.get::<*const std::ffi::c_int>(b"test_calls_after_fatal").unwrap() };
    assert_eq!(calls_after_fatal, 0);
    drop(a);
    // SAFETY: as above.
    let calls_after_fatal = unsafe { **lib.get::<*const std::ffi::c_int>(b"test_calls_after_fatal").unwrap() };
    assert_eq!(calls_after_fatal, 0, "Drop called more than fmi2FreeInstance");
    drop(lib);
    drop(fmu);
    assert!(list_dir(&s.tmp).is_empty());
}

#[test]
fn two_loads_of_one_fmu_are_independent() {
    let s = setup();
    let f = build_test_fmu(&s.root, "Twice", &[]);
    let a = Fmu::load(&f, &opts(&s.tmp)).unwrap();
    let b = Fmu::load(&f, &opts(&s.tmp)).unwrap();
    assert_ne!(a.unpacked_dir(), b.unpacked_dir());
    let mut ia = a.instantiate("a").unwrap();
    let mut ib = b.instantiate("b").unwrap();
    for i in [&mut ia, &mut ib] {
        i.setup_experiment(None, 0.0, None).unwrap();
        i.enter_initialization_mode().unwrap();
        i.exit_initialization_mode().unwrap();
    }
    ia.set_real(&[0], &[1.0]).unwrap();
    ia.do_step(0.0, 1.0).unwrap();
    ib.do_step(0.0, 1.0).unwrap();
    let (mut ya, mut yb) = ([0.0], [0.0]);
    ia.get_real(&[3], &mut ya).unwrap();
    ib.get_real(&[3], &mut yb).unwrap();
    assert_eq!((ya[0], yb[0]), (1.0, 0.0));
}

/// An FMI 3.0 description of model "M" with these variables and ModelStructure, Co-Simulation unless
/// `interface` says otherwise.
fn md3(interface: &str, variables: &str, structure: &str) -> Vec<u8> {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="M" instantiationToken="{GUID}">
  <{interface} modelIdentifier="M"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    {variables}
  </ModelVariables>
  <ModelStructure>{structure}</ModelStructure>
</fmiModelDescription>"#
    )
    .into_bytes()
}

const Y: &str =
    r#"<Float64 name="y" valueReference="3" causality="output" variability="continuous" initial="calculated"/>"#;

fn fmi3_zip(s: &Setup, name: &str, xml: Vec<u8>) -> std::path::PathBuf {
    let f = s.root.join(format!("{name}.fmu"));
    write_zip(&f, &[Entry::File("modelDescription.xml", xml)]);
    f
}

#[test]
fn fmi3_description_without_a_binary_names_the_fmi3_platform_folder() {
    let s = setup();
    let f = fmi3_zip(&s, "nobin3", md3("CoSimulation", Y, r#"<Output valueReference="3"/>"#));
    let e = expect_error(&f, &s.tmp, &["binaries/x86_64-linux/M.so", "no binary for this platform"]);
    assert!(matches!(e, FmuError::MissingBinary { .. }));
}

#[test]
fn fmi3_malformed_descriptions_are_named() {
    let s = setup();
    let no_token =
        String::from_utf8(md3("CoSimulation", Y, "")).unwrap().replace(&format!(" instantiationToken=\"{GUID}\""), "");
    let cases: [(&str, Vec<u8>, &[&str]); 7] = [
        ("notoken", no_token.into_bytes(), &["modelDescription.xml", "no instantiationToken"]),
        (
            "float32",
            md3("CoSimulation", r#"<Float32 name="f" valueReference="1" causality="output"/>"#, ""),
            &["variable 'f'", "type Float32 is not supported", "Float64, Int32, Boolean and Enumeration"],
        ),
        (
            "dupvr",
            md3("CoSimulation", &format!("{Y}{}", Y.replace("name=\"y\"", "name=\"z\"")), ""),
            &["<Float64> 'z'", "valueReference 3 is not unique"],
        ),
        ("badvr", md3("CoSimulation", r#"<Float64 name="p" valueReference="-1"/>"#, ""), &["'p'", "valueReference"]),
        (
            "structure",
            md3("CoSimulation", Y, r#"<Output valueReference="99"/>"#),
            &["ModelStructure/Output refers to valueReference 99"],
        ),
        (
            "cs_clock",
            md3(
                "CoSimulation",
                r#"<Clock name="c" valueReference="5" causality="input" intervalVariability="constant" intervalDecimal="0.1"/>"#,
                "",
            ),
            &["variable 'c'", "Clock variables are supported only as the input clock of Scheduled Execution"],
        ),
        ("se_without_clock", md3("ScheduledExecution", Y, ""), &["Scheduled Execution without an input <Clock>"]),
    ];
    for (name, xml, needles) in cases {
        let f = fmi3_zip(&s, name, xml);
        let e = expect_error(&f, &s.tmp, needles);
        assert!(matches!(e, FmuError::Description { .. } | FmuError::Unsupported { .. }), "{name}: {e:?}");
    }
}

#[test]
fn fmi3_binary_without_fmi3_functions_names_every_missing_one() {
    let s = setup();
    // test_fmu.c exports the FMI 2.0 functions only.
    let so = std::fs::read(compile_test_library(&s.root.join("M.so"), &[])).unwrap();
    let f = s.root.join("fmi2bin.fmu");
    let xml = md3("CoSimulation", Y, r#"<Output valueReference="3" dependencies=""/>"#);
    write_zip(&f, &[Entry::File("modelDescription.xml", xml), Entry::File("binaries/x86_64-linux/M.so", so)]);
    let e = expect_error(&f, &s.tmp, &["required FMI 3.0 function(s)", "fmi3GetVersion", "fmi3DoStep", "fmi3GetInt64"]);
    // Co-Simulation: every common and Co-Simulation function the harness calls, not the Scheduled
    // Execution ones.
    let FmuError::MissingFunctions { missing, version, .. } = e else { panic!("{e:?}") };
    assert_eq!(version, "3.0");
    assert_eq!(missing.len(), 19, "{missing:?}");
    assert!(!missing.contains(&"fmi3ActivateModelPartition"), "{missing:?}");
}

/// A third-party FMI 3.0 FMU (test_fmu3.c) in the core: with behaviour 0 it runs to the end and its
/// Boolean, written as the byte 2, reads as true; behaviour 1 (terminateSimulation from t = 0.5) ends the
/// run there as a request to terminate, with the FMU's log; behaviour 2 (eventHandlingNeeded without Event
/// Mode) fails naming the flag.
#[test]
fn fmi3_step_flags_and_booleans_of_a_third_party_fmu() {
    use harness::cosim::{End, Experiment, RunSpec, System};
    use harness::record::{Columns, RecordSpec};
    let s = setup();
    let f = build_test_fmu3(&s.root, "Flags3");
    let fmu = Fmu::load(&f, &opts(&s.tmp)).unwrap();
    assert_eq!(fmu.variable("positive").unwrap().ty, VarType::Boolean);
    let run = |behaviour: i32| {
        let system = System::single("m", fmu.clone(), vec![("behaviour".into(), Value::Integer(behaviour))]);
        let spec = RunSpec::new(Experiment::new(0.0, 1.0, 0.125), RecordSpec::in_memory(Columns::Outputs));
        harness::cosim::run(system, &spec)
    };
    let r = run(0).unwrap();
    assert!(r.end.is_completed(), "{}", r.end.describe());
    let rec = r.record.recording.unwrap();
    assert_eq!(rec.column("y").unwrap().last(), Some(&1.0), "y integrates u = 1 over 1 s");
    assert_eq!(rec.column("positive").unwrap()[1..], [1.0; 8], "the byte 2 is true, read as 1");

    let r = run(1).unwrap();
    let End::TerminatedByFmu { component, time, log } = &r.end else { panic!("{:?}", r.end.describe()) };
    assert_eq!((component.as_str(), *time), ("m", 0.375), "ends at the last step before the request");
    assert!(log.iter().any(|l| l.contains("done at t >= 0.5")), "{log:?}");
    let said = r.end.describe();
    assert!(said.contains("the FMU asked to end the simulation") && !said.contains("fmi2"), "{said}");

    let r = run(2).unwrap();
    let e = r.end.describe();
    assert!(matches!(r.end, End::Fault { time: 0.375, .. }), "{e}");
    assert!(e.contains("fmi3DoStep failed") && e.contains("eventHandlingNeeded = true"), "{e}");
}

#[test]
fn fmi3_wrong_token_is_refused_at_instantiate_with_the_fmu_log() {
    let s = setup();
    let f = build_test_fmu3(&s.root, "Token3");
    let fmu = Fmu::load(&f, &opts(&s.tmp)).unwrap();
    // The FMU checks the token; a clone with another one is what an importer passing a wrong token sees.
    assert_eq!(fmu.guid(), GUID3);
    let inst = fmu.instantiate("ok").unwrap();
    drop(inst);
    let other = s.root.join("other3.fmu");
    let md = test_model_description3("Token3").replace(GUID3, "{someone-else}");
    let so = std::fs::read(s.root.join("Token3.so")).unwrap();
    write_zip(
        &other,
        &[Entry::File("modelDescription.xml", md.into_bytes()), Entry::File("binaries/x86_64-linux/Token3.so", so)],
    );
    let e = Fmu::load(&other, &opts(&s.tmp)).unwrap().instantiate("bad").unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, FmuError::Instantiate { .. }), "{e:?}");
    assert!(
        msg.contains("fmi3InstantiateCoSimulation returned NULL")
            && msg.contains("instantiationToken {someone-else}")
            && msg.contains("unexpected instantiation arguments"),
        "{msg}"
    );
}
