//! The hot path of fmi2GetReal/fmi2SetReal (plain Real fields, state stepComplete): it must behave
//! exactly as the checked path, which still handles every refusal, and check_plain_reals must catch a
//! wrong declaration.
mod common;
#[path = "common/fmu.rs"]
mod fmu;
#[path = "common/models.rs"]
mod models;

use fmi_export::{Model, ModelInfo, ModelResult, PlainReals};
use fmu::*;
use models::{vr, Basic, BASIC_GUID};
use serde::{Deserialize, Serialize};
use std::path::Path;

fmi_export::export_fmu!(models::Basic);

#[test]
fn basic_declares_its_plain_reals_correctly() {
    assert_eq!(fmi_export::check_plain_reals::<Basic>(1e-3), Vec::<String>::new());
}

#[test]
fn hot_and_checked_paths_give_the_same_run() {
    // logCalls on sends every call down the checked path: both instances must end bit-identical.
    let hot = Fmu::initialized(BASIC_GUID, 0.0);
    let checked = Fmu::initialized(BASIC_GUID, 0.0);
    assert_eq!(checked.debug_logging(true, &["logCalls"]), OK);
    for k in 0..200 {
        let u = (k as f64 * 0.1).sin() * 3.0;
        for f in [&hot, &checked] {
            assert_eq!(f.set_real(&[vr::U], &[u]), OK);
            assert_eq!(f.step(k as f64 * 1e-3, 1e-3), OK);
        }
        let (a, b) = (hot.get_real(&[vr::X, vr::U, vr::Y]), checked.get_real(&[vr::X, vr::U, vr::Y]));
        assert_eq!(a.0, OK);
        assert_eq!(b.0, OK);
        assert_eq!(
            a.1.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            b.1.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }
    // the traced instance logged its calls, the hot one nothing
    assert!(checked.log.entries().iter().any(|e| e.category == "logCalls" && e.message.contains("fmi2SetReal")));
    assert!(hot.log.entries().is_empty(), "{:?}", hot.log.entries());
}

#[test]
fn refusals_in_step_complete_still_get_their_message() {
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    assert_eq!(f.set_real(&[vr::U], &[2.0]), OK);
    assert_eq!(f.real(vr::U), 2.0);
    // NaN: refused by name, nothing stored (a plain input, so the hot path saw it first)
    assert_eq!(f.set_real(&[vr::U], &[f64::NAN]), Error);
    f.log.expect(Error, &["fmi2SetReal", "not finite"]);
    assert_eq!(f.reset(), OK);
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    // an unknown value reference after a plain one: the checked path reports it
    assert_eq!(f.set_real(&[vr::U, 77], &[1.0, 1.0]), Error);
    f.log.expect(Error, &["fmi2SetReal", "unknown value reference 77"]);
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    // a parameter (not plain): settable if tunable, through the checked path
    assert_eq!(f.set_real(&[vr::GAIN, vr::U], &[3.0, 1.0]), OK);
    assert_eq!(f.get_real(&[vr::Y]).1, vec![3.5]);
    // NULL arrays with nvr > 0
    // SAFETY: `f.c` is the live component `f` owns; the NULL array is what is under test (the FMU must
    // refuse it before reading), the other array holds the one element passed.
    assert_eq!(unsafe { fmu::fmi2SetReal(f.c, std::ptr::null(), 1, [1.0].as_ptr()) }, Error);
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    // SAFETY: as above.
    assert_eq!(unsafe { fmu::fmi2GetReal(f.c, [vr::X].as_ptr(), 1, std::ptr::null_mut()) }, Error);
    f.log.expect(Error, &["fmi2GetReal", "NULL"]);
    // a computed output that is NaN (sqrt of a negative u) is refused even between steps
    let f = Fmu::initialized(BASIC_GUID, 0.0);
    assert_eq!(f.set_real(&[vr::U], &[-1.0]), OK);
    assert_eq!(f.get_real(&[vr::X, vr::SQRT_U]).0, Error);
    f.log.expect(Error, &["fmi2GetReal", "evaluates to NaN"]);
}

/// Basic with a deliberately wrong PLAIN_REALS: a parameter, a computed output pointing at another
/// field, an unknown value reference, a duplicate. (Wrong in meaning, not in memory: every offset is an
/// f64 field, as `PlainReals::new_unchecked` requires; only `unsafe` code can build such a table.)
#[derive(Clone, Debug, Serialize, Deserialize)]
#[repr(transparent)]
struct Mislabelled(Basic);

impl Model for Mislabelled {
    const INFO: ModelInfo = Basic::INFO;
    // SAFETY: Mislabelled is repr(transparent) over Basic, so Basic's field offsets are its own, and
    // each offset below is offset_of! of an f64 field of Basic (gain, u, x).
    const PLAIN_REALS: PlainReals<Self> = unsafe {
        PlainReals::new_unchecked(&[
            (vr::GAIN, std::mem::offset_of!(Basic, gain)),
            (vr::Y, std::mem::offset_of!(Basic, u)),
            (99, std::mem::offset_of!(Basic, u)),
            (vr::X, std::mem::offset_of!(Basic, x)),
            (vr::X, std::mem::offset_of!(Basic, x)),
        ])
    };
    fn instantiate(r: Option<&Path>) -> ModelResult<Self> {
        Basic::instantiate(r).map(Mislabelled)
    }
    fn get_real(&self, r: u32) -> f64 {
        self.0.get_real(r)
    }
    fn set_real(&mut self, r: u32, v: f64) -> ModelResult {
        self.0.set_real(r, v)
    }
    fn initialize(&mut self, t: f64) -> ModelResult {
        self.0.u = 1.0; // so that y = gain u + offset differs from u
        self.0.initialize(t)
    }
    fn do_step(&mut self, t: f64, h: f64) -> ModelResult {
        self.0.do_step(t, h)
    }
}

#[test]
fn check_plain_reals_reports_every_wrong_entry() {
    let p = fmi_export::check_plain_reals::<Mislabelled>(1e-3);
    let has = |s: &str| p.iter().any(|m| m.contains(s));
    assert!(has("'gain' must be an unbounded input or an output"), "{p:?}");
    assert!(has("plain real 99: no Real variable"), "{p:?}");
    assert!(has("'x' listed twice"), "{p:?}");
    assert!(has("vr 3: field"), "y reads u's field: {p:?}");
}
