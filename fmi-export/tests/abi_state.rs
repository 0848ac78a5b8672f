//! FMU state (get/set/free, serialization), fmi2Reset, several instances, start values from resources, the
//! model-description export symbol, and random call sequences against the state machine of the standard.
mod common;
#[path = "common/fmu.rs"]
mod fmu;
#[path = "common/models.rs"]
mod models;

use fmi_export::types::*;
use fmu::*;
use models::{vr, BASIC_GUID};
use proptest::prelude::*;
use std::ffi::CString;
use std::ptr::{null, null_mut};

fmi_export::export_fmu!(models::Basic);

const OUTS: [u32; 4] = [vr::X, vr::Y, vr::GAIN, vr::U];

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Steps with an input that changes every step, so the state carries information.
fn run(f: &Fmu, t0: f64, n: usize, h: f64) -> Vec<u64> {
    let mut out = vec![];
    for k in 0..n {
        let t = t0 + k as f64 * h;
        assert_eq!(f.set_real(&[vr::U], &[(7.0 * t).sin() + 0.3]), OK);
        assert_eq!(f.step(t, h), OK, "{:?}", f.log.entries());
        let (s, v) = f.get_real(&OUTS);
        assert_eq!(s, OK);
        out.extend(bits(&v));
        out.push(f.get_integer(&[vr::COUNT]).1[0] as u64);
    }
    out
}

#[test]
fn get_step_set_gives_bit_identical_outputs() {
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    run(&f, 0.0, 10, 0.013);
    assert_eq!(f.set_real(&[vr::GAIN], &[3.25]), OK);
    let (s, mut state) = f.get_state();
    assert_eq!(s, OK);
    assert!(!state.is_null());
    let first = run(&f, 10.0 * 0.013, 20, 0.013);
    // Overwrite the parameter, then go back: the parameter and the time come back too.
    assert_eq!(f.set_real(&[vr::GAIN], &[9.0]), OK);
    assert_eq!(f.set_state(state), OK);
    assert_eq!(f.real(vr::GAIN), 3.25);
    let again = run(&f, 10.0 * 0.013, 20, 0.013);
    assert_eq!(first, again);
    // GetFMUstate into an existing state overwrites it in place.
    let before = state;
    // SAFETY: `f.c` is the live component `f` owns; `state` is a state it made and has not freed.
    assert_eq!(unsafe { fmi2GetFMUstate(f.c, &mut state) }, OK);
    assert_eq!(state, before);
    let third = run(&f, 30.0 * 0.013, 5, 0.013);
    assert_eq!(f.set_state(state), OK);
    assert_eq!(run(&f, 30.0 * 0.013, 5, 0.013), third);
    assert_eq!(f.free_state(&mut state), OK);
    assert!(state.is_null(), "fmi2FreeFMUstate must null the pointer");
    assert_eq!(f.free_state(&mut state), OK); // freeing NULL is a no-op
                                              // SAFETY: `f.c` is the live component `f` owns; the NULL pointer is what is under test (refused).
    assert_eq!(unsafe { fmi2FreeFMUstate(f.c, null_mut()) }, Error);
    f.log.expect(Error, &["fmi2FreeFMUstate", "NULL"]);
}

#[test]
fn set_state_recovers_from_an_error() {
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    run(&f, 0.0, 3, 0.1);
    let (_, mut state) = f.get_state();
    assert_eq!(f.step(1.0, 0.1), Error);
    assert_eq!(f.step(0.3, 0.1), Error); // in Error now
    assert_eq!(f.set_state(state), OK); // the standard's way back
    assert_eq!(f.step(0.3, 0.1), OK);
    assert_eq!(f.set_state(null_mut()), Error);
    f.log.expect(Error, &["fmi2SetFMUstate", "NULL"]);
    f.free_state(&mut state);
}

#[test]
fn a_state_taken_before_initialisation_restores_the_state_machine() {
    let f = Fmu::new(BASIC_GUID);
    let (s, mut early) = f.get_state();
    assert_eq!(s, OK);
    assert_eq!(f.enter(), OK);
    assert_eq!(f.exit(), OK);
    run(&f, 0.0, 3, 0.1);
    assert_eq!(f.set_state(early), OK);
    // Back in Instantiated: DoStep is illegal, initialisation is legal again.
    assert_eq!(f.step(0.0, 0.1), Error);
    assert_eq!(f.set_state(early), OK);
    assert_eq!(f.enter(), OK);
    f.free_state(&mut early);
}

#[test]
fn serialize_deserialize_round_trip() {
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    run(&f, 0.0, 7, 0.01);
    let (_, mut state) = f.get_state();
    let (s, bytes) = f.serialize(state);
    assert_eq!(s, OK);
    assert!(bytes.len() > 24);
    let expected = run(&f, 0.07, 15, 0.01);

    // Into another instance of the same FMU: a checkpoint travels between processes like this.
    let g = Fmu::initialized(BASIC_GUID, 0.0);
    let (s, mut restored) = g.deserialize(&bytes);
    assert_eq!(s, OK, "{:?}", g.log.entries());
    assert_eq!(g.set_state(restored), OK);
    assert_eq!(run(&g, 0.07, 15, 0.01), expected);
    // Serializing the restored state gives the same bytes.
    assert_eq!(g.serialize(restored), (OK, bytes.clone()));

    // A buffer that is too small is refused, not overrun.
    let mut small = vec![0u8; bytes.len() - 1];
    // SAFETY: `f.c` is the live component `f` owns, `state` a live state of it; `small` has the length
    // passed (the FMU must refuse it as too small, not write past it).
    let st = unsafe { fmi2SerializeFMUstate(f.c, state, small.as_mut_ptr() as *mut fmi2Byte, small.len()) };
    assert_eq!(st, Error);
    f.log.expect(Error, &["fmi2SerializeFMUstate", "too small"]);
    f.free_state(&mut state);
    g.free_state(&mut restored);
}

/// The documented layout of a serialized state: magic | payload length (u64 LE) | FNV-1a 64 (u64 LE) | payload.
fn frame(payload: &[u8]) -> Vec<u8> {
    let sum = payload.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3));
    [&b"PZFMUST1"[..], &(payload.len() as u64).to_le_bytes(), &sum.to_le_bytes(), payload].concat()
}

#[test]
fn deserialize_rejects_garbage_truncation_and_corruption() {
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    run(&f, 0.0, 3, 0.1);
    let (_, mut state) = f.get_state();
    let (_, good) = f.serialize(state);
    f.free_state(&mut state);

    let mut cases: Vec<(String, Vec<u8>)> = vec![
        ("empty".into(), vec![]),
        ("garbage".into(), b"this is not an FMU state at all, just some bytes".to_vec()),
        ("truncated header".into(), good[..10].to_vec()),
        ("truncated payload".into(), good[..good.len() - 1].to_vec()),
        ("padded".into(), [&good[..], b"x"].concat()),
    ];
    // A flipped byte anywhere (header or payload) is caught.
    for i in [0, 9, 17, 24, good.len() / 2, good.len() - 1] {
        let mut b = good.clone();
        b[i] ^= 0x20;
        cases.push((format!("byte {i} flipped"), b));
    }
    for (what, bytes) in cases {
        let g = Fmu::initialized(BASIC_GUID, 0.0);
        let (s, st) = g.deserialize(&bytes);
        assert_eq!(s, Error, "{what}");
        assert!(st.is_null(), "{what}");
        g.log.expect(Error, &["fmi2DeSerializeFMUstate"]);
    }
    // Forged: a consistent header and checksum around a clock in no legal state (0, two states, Fatal).
    let payload: serde_json::Value = serde_json::from_slice(&good[24..]).unwrap();
    for bad_state in [0u64, 0b101, 1 << 8] {
        let mut p = payload.clone();
        p["clock"]["state"] = bad_state.into();
        let bytes = frame(&serde_json::to_vec(&p).unwrap());
        let g = Fmu::initialized(BASIC_GUID, 0.0);
        let (s, st) = g.deserialize(&bytes);
        assert_eq!(s, Error, "state {bad_state:#x}");
        assert!(st.is_null());
        g.log.expect(Error, &["fmi2DeSerializeFMUstate", "impossible clock"]);
    }
    // The same framing around the untouched payload is accepted (so the forgery above is well made).
    let g = Fmu::initialized(BASIC_GUID, 0.0);
    let (s, mut st) = g.deserialize(&frame(&serde_json::to_vec(&payload).unwrap()));
    assert_eq!(s, OK, "{:?}", g.log.entries());
    g.free_state(&mut st);

    let g = Fmu::initialized(BASIC_GUID, 0.0);
    let mut st = null_mut();
    // SAFETY: `g.c` is the live component `g` owns; the NULL buffer is what is under test (refused).
    assert_eq!(unsafe { fmi2DeSerializeFMUstate(g.c, null(), 10, &mut st) }, Error);
    g.log.expect(Error, &["fmi2DeSerializeFMUstate", "NULL"]);
}

#[test]
fn reset_brings_back_just_instantiated() {
    let f = Fmu::new(BASIC_GUID);
    assert_eq!(f.setup(5.0, Some(10.0)), OK);
    assert_eq!(f.set_real(&[vr::OFFSET], &[3.0]), OK);
    assert_eq!(f.set_integer(&[vr::MODE], &[2]), OK);
    assert_eq!(f.enter(), OK);
    assert_eq!(f.exit(), OK);
    run(&f, 5.0, 4, 0.5);
    assert_eq!(f.reset(), OK);
    // State Instantiated: GetReal and DoStep illegal, SetupExperiment legal.
    assert_eq!(f.get_real(&[vr::X]).0, Error);
    assert_eq!(f.reset(), OK);
    assert_eq!(f.step(0.0, 0.1), Error);
    assert_eq!(f.reset(), OK);
    // Start values and time 0 (no SetupExperiment: the default start time).
    assert_eq!(f.enter(), OK);
    assert_eq!(f.get_real(&[vr::OFFSET, vr::GAIN, vr::U, vr::X]), (OK, vec![0.5, 2.0, 0.0, 0.0]));
    assert_eq!(f.get_integer(&[vr::MODE, vr::COUNT]), (OK, vec![1, 0]));
    assert_eq!(f.exit(), OK);
    assert_eq!(f.step(0.0, 0.1), OK);
    assert_eq!(f.last_successful_time(), (OK, 0.1));
    // And a reset run is the same as a fresh one.
    assert_eq!(f.reset(), OK);
    assert_eq!(f.setup(0.0, None), OK);
    assert_eq!(f.enter(), OK);
    assert_eq!(f.exit(), OK);
    let fresh = Fmu::initialized(BASIC_GUID, 0.0);
    assert_eq!(run(&f, 0.0, 10, 0.1), run(&fresh, 0.0, 10, 0.1));
}

#[test]
fn instances_do_not_share_state() {
    let a = Fmu::initialized(BASIC_GUID, 0.0);
    let b = Fmu::new(BASIC_GUID);
    assert_eq!(b.set_real(&[vr::OFFSET], &[-4.0]), OK);
    assert_eq!(b.enter(), OK);
    assert_eq!(b.exit(), OK);
    assert_eq!(a.set_real(&[vr::U], &[1.0]), OK);
    assert_eq!(b.set_real(&[vr::U], &[-1.0]), OK);
    for k in 0..10 {
        assert_eq!(a.step(k as f64 * 0.1, 0.1), OK);
        if k % 2 == 0 {
            assert_eq!(b.step(k as f64 / 2.0 * 0.2, 0.2), OK);
        }
    }
    assert!((a.real(vr::X) - 1.0).abs() < 1e-12);
    assert!((b.real(vr::X) + 1.0).abs() < 1e-12);
    assert_eq!((a.real(vr::Y), b.real(vr::Y)), (2.5, -6.0));
    // An error in one leaves the other alone; freeing one leaves the other alone.
    assert_eq!(a.step(0.0, 0.1), Error);
    assert_eq!(b.step(1.0, 0.2), OK);
    assert!(b.log.entries().is_empty());
    drop(a);
    assert_eq!(b.step(1.2, 0.2), OK);
    // A state of one instance may be set into another of the same FMU.
    let c = Fmu::initialized(BASIC_GUID, 0.0);
    let (_, mut s) = b.get_state();
    assert_eq!(c.set_state(s), OK);
    assert_eq!(c.real(vr::Y), -6.0);
    b.free_state(&mut s);
}

fn file_uri(p: &std::path::Path) -> String {
    format!("file://{}", p.display().to_string().replace('%', "%25").replace(' ', "%20"))
}

#[test]
fn start_values_from_resources_are_applied_at_instantiation() {
    let dir = tempfile::Builder::new().prefix("res with space ").tempdir().unwrap();
    std::fs::write(
        dir.path().join("start_values.txt"),
        "# identified stage\ngain = 3.5\noffset = -1.25  # um\nmode = 2\nn_sub = 4\nflag = true\nu = 0.75\n",
    )
    .unwrap();
    let mut o = Options::new(BASIC_GUID);
    let uri = file_uri(dir.path());
    o.resources = Some(uri.clone());
    let f = try_instantiate(&o).unwrap_or_else(|log| panic!("{:?}", log.entries()));
    assert_eq!(f.enter(), OK);
    assert_eq!(f.get_real(&[vr::GAIN, vr::OFFSET, vr::U]), (OK, vec![3.5, -1.25, 0.75]));
    assert_eq!(f.get_integer(&[vr::MODE, vr::N_SUB]), (OK, vec![2, 4]));
    assert_eq!(f.get_boolean(&[vr::FLAG]), (OK, vec![1]));
    // They are the instance's start values: a reset keeps them.
    assert_eq!(f.set_real(&[vr::GAIN], &[1.0]), OK);
    assert_eq!(f.reset(), OK);
    assert_eq!(f.enter(), OK);
    assert_eq!(f.real(vr::GAIN), 3.5);
    // Both URI spellings of a local path work (file:/path and file://localhost/path).
    for uri in [uri.replacen("file://", "file:", 1), uri.replacen("file://", "file://localhost", 1)] {
        let mut o = Options::new(BASIC_GUID);
        o.resources = Some(uri.clone());
        let f = try_instantiate(&o).unwrap_or_else(|log| panic!("{uri}: {:?}", log.entries()));
        assert_eq!(f.enter(), OK);
        assert_eq!(f.real(vr::GAIN), 3.5, "{uri}");
    }

    // A bad file makes fmi2Instantiate fail with a message naming the line and the problem.
    for (text, parts) in [
        ("gain = 1\nnope = 2\n", vec!["start_values.txt line 2", "unknown variable 'nope'"]),
        ("gain 1\n", vec!["start_values.txt line 1", "cannot read"]),
        ("gain = nan\n", vec!["'gain'", "not finite"]),
        ("mode = 3\n", vec!["not an item of Mode"]),
        ("y = 1\n", vec!["'y'", "cannot be set"]),
        ("n_sub = 2.5\n", vec!["'n_sub'", "2.5"]),
    ] {
        std::fs::write(dir.path().join("start_values.txt"), text).unwrap();
        let log = try_instantiate(&o).err().unwrap_or_else(|| panic!("{text:?} accepted"));
        log.expect(Error, &parts);
        for e in log.entries() {
            assert_eq!(e.format, "%s");
        }
    }
}

#[test]
fn resource_uri_oddities_do_not_crash() {
    for uri in ["", "http://example.com/x", "file://", "file:///no/such/dir", "file:///tmp/%", "file:///tmp/%aé", "%"]
    {
        let mut o = Options::new(BASIC_GUID);
        o.resources = Some(uri.into());
        let f = try_instantiate(&o).unwrap_or_else(|log| panic!("{uri}: {:?}", log.entries()));
        assert_eq!(f.enter(), OK, "{uri}");
    }
}

#[test]
fn model_description_symbol() {
    // SAFETY: no overrides and no buffer: the call only reports the length.
    let n = unsafe { fmi_export_model_description(null(), null_mut(), 0) };
    assert!(n > 0);
    let mut buf = vec![0u8; n as usize];
    // SAFETY: `buf` is writable for the length passed.
    let m = unsafe { fmi_export_model_description(null(), buf.as_mut_ptr() as *mut _, buf.len()) };
    assert_eq!(m, n);
    let xml = String::from_utf8(buf).unwrap();
    assert_eq!(xml, fmi_export::xml::model_description::<models::Basic>());
    // A rejected override: a negative length and the message.
    let ov = CString::new("nope = 1").unwrap();
    let mut buf = vec![0u8; 200];
    // SAFETY: `ov` is a live C string, `buf` writable for the length passed.
    let m = unsafe { fmi_export_model_description(ov.as_ptr(), buf.as_mut_ptr() as *mut _, buf.len()) };
    assert!(m < 0);
    let msg = String::from_utf8_lossy(&buf[..(-m) as usize]).into_owned();
    assert!(msg.contains("'nope'"), "{msg}");
}

#[test]
fn documentation_symbol() {
    // SAFETY: no buffer: the call only reports the length.
    let n = unsafe { fmi_export_documentation(null_mut(), 0) };
    assert!(n > 0);
    let mut buf = vec![0u8; n as usize + 10];
    // SAFETY: `buf` is writable for the length passed.
    assert_eq!(unsafe { fmi_export_documentation(buf.as_mut_ptr() as *mut _, buf.len()) }, n);
    let html = String::from_utf8(buf[..n as usize].to_vec()).unwrap();
    for v in models::BASIC_VARIABLES {
        assert!(html.contains(&format!("<td>{}</td>", v.name)), "{} missing", v.name);
    }
    // The description with markup is escaped, not injected.
    assert!(html.contains("input &lt;with&gt;"), "{html}");
    assert!(html.contains("Frozen") && html.contains("<p>test model</p>"));
}

// ----- random call sequences ------------------------------------------------------------------------------

/// The states of FMI 2.0 co-simulation (section 4.2.4), written out again here from the standard, so that a
/// wrong mask in `state.rs` disagrees with this oracle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum S {
    Instantiated,
    InitMode,
    StepComplete,
    Terminated,
    ErrorState,
}

#[derive(Clone, Debug)]
enum Op {
    /// Reset, then through initialisation to StepComplete: a way out of Error, to keep runs long.
    Restart,
    Setup,
    Enter,
    Exit,
    Step {
        wrong_time: bool,
        h: f64,
    },
    Terminate,
    Reset,
    GetReal {
        bad_vr: bool,
    },
    SetInput {
        nan: bool,
    },
    SetFixed,
    SetTunable,
    GetState,
    SetState,
    Serialize,
    DebugLogging {
        bad: bool,
    },
    Unsupported,
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        3 => Just(Op::Restart),
        1 => Just(Op::Setup),
        1 => Just(Op::Enter),
        1 => Just(Op::Exit),
        12 => (
            prop::bool::weighted(0.05),
            prop_oneof![4 => Just(0.1), 4 => Just(1e-3), 1 => Just(0.0), 1 => Just(-1.0)]
        )
            .prop_map(|(wrong_time, h)| Op::Step { wrong_time, h }),
        1 => Just(Op::Terminate),
        2 => Just(Op::Reset),
        4 => prop::bool::weighted(0.05).prop_map(|bad_vr| Op::GetReal { bad_vr }),
        4 => prop::bool::weighted(0.05).prop_map(|nan| Op::SetInput { nan }),
        1 => Just(Op::SetFixed),
        2 => Just(Op::SetTunable),
        1 => Just(Op::GetState),
        1 => Just(Op::SetState),
        1 => Just(Op::Serialize),
        1 => prop::bool::weighted(0.2).prop_map(|bad| Op::DebugLogging { bad }),
        1 => Just(Op::Unsupported),
    ]
}

use S::*;

/// fmi2GetDirectionalDerivative of y by u, which the FMU refuses (providesDirectionalDerivative="false").
fn get_directional_derivative(f: &Fmu) -> fmi2Status {
    let mut dz = [0.0];
    // SAFETY: `f.c` is the live component `f` owns; each array holds the one element passed.
    unsafe {
        fmi2GetDirectionalDerivative(f.c, [vr::U].as_ptr(), 1, [vr::Y].as_ptr(), 1, [1.0].as_ptr(), dz.as_mut_ptr())
    }
}

/// Runs one op on the FMU and on the oracle; returns (expected, got).
// One table of the oracle's cases, an arm per op: kept whole so that it reads as the list it is.
fn apply(
    f: &Fmu,
    o: &Op,
    s: &mut S,
    time: &mut f64,
    saved: &mut Option<(fmi2FMUstate, S, f64)>,
) -> (fmi2Status, fmi2Status) {
    let gettable = matches!(*s, InitMode | StepComplete | Terminated | ErrorState);
    let settable = matches!(*s, Instantiated | InitMode | StepComplete);
    let any = true;
    // (legal in this state, arguments good, state after success)
    let (legal, good, next, got): (bool, bool, S, fmi2Status) = match o {
        Op::Restart => {
            let got = [f.reset(), f.setup(0.0, None), f.enter(), f.exit()].into_iter().max().unwrap();
            *time = 0.0;
            (any, true, StepComplete, got)
        }
        Op::Setup => (*s == Instantiated, true, Instantiated, f.setup(0.0, None)),
        Op::Enter => (*s == Instantiated, true, InitMode, f.enter()),
        Op::Exit => (*s == InitMode, true, StepComplete, f.exit()),
        Op::Step { wrong_time, h } => {
            let t = if *wrong_time { *time + 1.0 } else { *time };
            let got = f.step(t, *h);
            let ok = !*wrong_time && *h > 0.0;
            if got == OK {
                *time += h;
            }
            (*s == StepComplete, ok, StepComplete, got)
        }
        Op::Terminate => (matches!(*s, StepComplete | ErrorState), true, Terminated, f.terminate()),
        Op::Reset => {
            let got = f.reset();
            if got == OK {
                *time = 0.0;
            }
            (any, true, Instantiated, got)
        }
        Op::GetReal { bad_vr } => {
            let vrs: &[u32] = if *bad_vr { &[vr::X, 99] } else { &[vr::X, vr::Y, vr::C] };
            let (got, v) = f.get_real(vrs);
            if got == OK {
                assert!(v.iter().all(|x| x.is_finite()), "{v:?}");
            }
            (gettable, !bad_vr, *s, got)
        }
        Op::SetInput { nan } => (settable, !nan, *s, f.set_real(&[vr::U], &[if *nan { f64::NAN } else { 0.5 }])),
        // A fixed parameter: only before the end of initialisation.
        Op::SetFixed => (settable, matches!(*s, Instantiated | InitMode), *s, f.set_real(&[vr::OFFSET], &[1.0])),
        Op::SetTunable => (settable, true, *s, f.set_integer(&[vr::N_SUB], &[3])),
        Op::GetState => {
            let (got, st) = f.get_state();
            if got == OK {
                if let Some((mut old, _, _)) = saved.take() {
                    assert_eq!(f.free_state(&mut old), OK);
                }
                *saved = Some((st, *s, *time));
            }
            (any, true, *s, got)
        }
        Op::SetState => match saved {
            Some((st, ss, tt)) => {
                let got = f.set_state(*st);
                if got == OK {
                    *time = *tt;
                }
                (any, true, *ss, got)
            }
            None => (any, false, *s, f.set_state(null_mut())),
        },
        Op::Serialize => match saved {
            Some((st, ..)) => {
                let (got, bytes) = f.serialize(*st);
                if got == OK {
                    let (g2, mut back) = f.deserialize(&bytes);
                    assert_eq!(g2, OK);
                    assert_eq!(f.free_state(&mut back), OK);
                }
                (any, true, *s, got)
            }
            None => (any, true, *s, OK),
        },
        Op::DebugLogging { bad } => {
            (any, !bad, *s, f.debug_logging(true, if *bad { &["nope"] } else { &["logCalls"] }))
        }
        Op::Unsupported => (gettable, false, *s, get_directional_derivative(f)),
    };
    let expected = if legal && good { OK } else { Error };
    *s = if expected == OK { next } else { ErrorState };
    (expected, got)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// Random call sequences never crash, return exactly what the standard's state machine allows, and
    /// every illegal call or bad argument is logged with the function's name.
    #[test]
    fn random_call_sequences_follow_the_standard(
        start in 0..3usize,
        ops in prop::collection::vec(op(), 1..40),
    ) {
        // Start in Instantiated, InitializationMode or StepComplete, so that long runs in every state occur.
        let f = Fmu::new(BASIC_GUID);
        let mut s = [Instantiated, InitMode, StepComplete][start];
        if start >= 1 {
            prop_assert_eq!(f.enter(), OK);
        }
        if start == 2 {
            prop_assert_eq!(f.exit(), OK);
        }
        let mut time = 0.0;
        let mut saved = None;
        for (i, o) in ops.iter().enumerate() {
            let before = s;
            let errors_before = f.log.entries().iter().filter(|e| e.status == Error as i32).count();
            let (expected, got) = apply(&f, o, &mut s, &mut time, &mut saved);
            prop_assert_eq!(got, expected, "op {} {:?} in state {:?}; log {:?}", i, o, before, f.log.entries());
            if got == Error {
                let errors: Vec<_> = f.log.entries().into_iter().filter(|e| e.status == Error as i32).collect();
                prop_assert!(errors.len() > errors_before, "op {:?}: fmi2Error without a message", o);
                prop_assert!(errors.last().unwrap().message.starts_with("fmi2"), "{:?}", errors.last());
            }
        }
        for e in f.log.entries() {
            prop_assert_eq!(e.format.as_str(), "%s");
        }
        if let Some((mut st, ..)) = saved {
            f.free_state(&mut st);
        }
    }
}
