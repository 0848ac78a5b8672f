//! The FMI 3.0 FMUs (target/fmu3, written by `harness package`) as importers see them: `fmpy validate`, every
//! function the standard declares exported by each binary, each FMU alone in `fmpy.simulate_fmu` equal to
//! its FMI 2.0 twin (tests/python/simulate3.py), and the fmpy closed loop through them equal, bit for bit,
//! to the FMI 2.0 loop: with the controller in Co-Simulation and in Scheduled Execution
//! (tests/python/closed_loop3.py).
mod common;

use common::{cdylib, fmu3, run_python, venv_bin, venv_python, FMUS, FMUS3};
use libloading::Library;
use serde_json::Value;
use std::process::Command;

/// `fmpy validate X.fmu` prints exactly "No problems found." and exits 0 for each FMI 3.0 FMU.
#[test]
fn fmpy_validate_reports_no_problem_on_the_fmi3_fmus() {
    let fmpy = venv_bin("fmpy");
    for name in FMUS3 {
        let path = fmu3(name);
        let out = Command::new(&fmpy).arg("validate").arg(&path).output().expect("run fmpy validate");
        let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        assert!(out.status.success(), "fmpy validate {name}.fmu failed ({}):\n{text}", out.status);
        assert_eq!(text.trim(), "No problems found.", "fmpy validate {name}.fmu:\n{text}");
        // fmpy's stricter checks, which `fmpy validate` leaves off: variable names and ModelStructure.
        let code = "import sys\nfrom fmpy.model_description import read_model_description\n\
                    from fmpy.validation import validate_model_description\n\
                    md = read_model_description(sys.argv[1], validate=False)\n\
                    print(validate_model_description(md, validate_variable_names=True, validate_model_structure=True))";
        let out = Command::new(venv_python()).args(["-c", code]).arg(&path).output().expect("run python");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
        assert_eq!(text.trim(), "[]", "{name}.fmu: fmpy's model structure check:\n{text}");
    }
}

/// The function names of FMI 3.0, from the standard's own fmi3Functions.h (which fmpy ships): each is a
/// `#define fmi3X fmi3FullName(fmi3X)`.
fn fmi3_function_names() -> Vec<String> {
    let py = venv_python();
    let out = Command::new(&py)
        .args(["-c", "import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), 'c-code'))"])
        .output()
        .expect("run the venv's python");
    assert!(out.status.success(), "fmpy cannot be imported: {}", String::from_utf8_lossy(&out.stderr));
    let header = std::path::PathBuf::from(String::from_utf8(out.stdout).unwrap().trim()).join("fmi3Functions.h");
    let text = std::fs::read_to_string(&header).unwrap_or_else(|e| panic!("{}: {e}", header.display()));
    text.lines()
        .filter_map(|l| l.strip_prefix("#define "))
        .filter_map(|l| {
            let mut w = l.split_whitespace();
            let (name, value) = (w.next()?, w.next()?);
            (value == format!("fmi3FullName({name})")).then(|| name.to_string())
        })
        .collect()
}

#[test]
fn every_fmi3_function_is_exported() {
    let names = fmi3_function_names();
    // FMI 3.0 has 75 functions; a header this parser misread would give fewer.
    assert_eq!(names.len(), 75, "{names:?}");
    for lib in FMUS {
        let path = cdylib(lib);
        // SAFETY: loading our own FMU library, whose initialisers do nothing; symbols are only looked up.
        let l = unsafe { Library::new(&path) }.unwrap();
        for name in &names {
            // SAFETY: only the address is taken (never called here).
            let sym = unsafe { l.get::<*const ()>(name.as_bytes()) };
            assert!(sym.is_ok(), "{lib}: {name} is not exported");
        }
    }
}

/// The loops: (algorithm, frequency, the FMI 2.0, FMI 3.0 CS and FMI 3.0 SE series).
fn loops() -> Value {
    run_python("closed_loop3.py", &["--freq", "1", "100", "--json"])
}

fn series(r: &Value, which: &str, name: &str) -> Vec<f64> {
    r[which][name]
        .as_array()
        .unwrap_or_else(|| panic!("no {which}.{name}"))
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

/// The largest |a - b| over two series of equal length, and whether every pair is the same f64.
fn compare(a: &[f64], b: &[f64]) -> (f64, bool) {
    assert_eq!(a.len(), b.len());
    let max = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    (max, a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()))
}

#[test]
fn fmi3_loops_equal_the_fmi2_loop_bit_for_bit() {
    let v = loops();
    let runs = v["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 6, "3 algorithms x 2 frequencies");
    let mut report = String::new();
    for r in runs {
        let (alg, f) = (r["algorithm"].as_str().unwrap(), r["freq_hz"].as_f64().unwrap());
        let (e2, u2) = (series(r, "fmi2", "e"), series(r, "fmi2", "u"));
        // The window of closed_loop.py: one period, then max(1, ceil(f/10)) periods, at 1e-4 s.
        let periods = (0.1 * f).ceil().max(1.0);
        let n = ((1.0 + periods) / (f * 1e-4)).round() as usize;
        assert_eq!(u2.len(), n, "{alg} {f} Hz");
        // A loop that does something: u moves by more than a volt.
        let (lo, hi) = u2.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &u| (l.min(u), h.max(u)));
        assert!(hi - lo > 1.0, "{alg} {f} Hz: u stays in {lo}..{hi}");
        for which in ["fmi3_cs", "fmi3_se"] {
            let (du, same_u) = compare(&series(r, which, "u"), &u2);
            let (de, same_e) = compare(&series(r, which, "e"), &e2);
            report += &format!("{alg:>6} {f:>5} Hz {which}: max |du| = {du:e} V, max |de| = {de:e} um\n");
            assert!(same_u && same_e, "{alg} {f} Hz: {which} differs from FMI 2.0 (max |du| {du}, |de| {de})");
        }
    }
    println!("{report}");
    let msgs = v["fmpy_messages"].as_str().unwrap_or("");
    assert!(!msgs.contains("[ERROR]"), "fmpy reported errors:\n{msgs}");
}

/// fmpy's own master runs each FMI 3.0 Co-Simulation FMU as it runs the FMI 2.0 one: the same samples.
#[test]
fn fmpy_simulate_of_each_fmi3_fmu_equals_its_fmi2_twin() {
    let v = run_python("simulate3.py", &[]);
    for name in FMUS {
        let r = &v["fmus"][name];
        assert_eq!(r["rows"][0], r["rows"][1], "{name}: row counts");
        assert!(r["rows"][0].as_u64().unwrap() > 400, "{name}: {r}");
        for (out, o) in r["outputs"].as_object().unwrap_or_else(|| panic!("{name}: no outputs")) {
            assert_eq!(o["identical"], true, "{name}.{out}: FMI 3.0 differs from FMI 2.0: {o}");
            assert!(o["range"].as_f64().unwrap() > 0.0, "{name}.{out} is constant: nothing compared");
        }
    }
    let msgs = v["fmpy_messages"].as_str().unwrap_or("");
    assert!(msgs.trim().is_empty(), "fmpy printed:\n{msgs}");
}
