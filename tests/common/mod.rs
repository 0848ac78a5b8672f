//! Shared by the end-to-end tests: where the venv, the FMUs and the cdylibs are, and running the
//! Python scripts of tests/python (one JSON document on stdout each).
#![allow(dead_code)]
use std::path::PathBuf;
use std::process::Command;

pub const SETUP_HINT: &str =
    "run `bash scripts/setup.sh` (creates .venv with fmpy), then `cargo run --release -p harness -- package` \
     (builds the cdylibs and writes target/fmu/*.fmu); `bash scripts/test.sh` does both";

pub const FMUS: [&str; 3] = ["PiezoStage", "StageController", "TrajectoryGenerator"];

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The target directory `harness package` writes into (CARGO_TARGET_DIR, else <workspace>/target).
pub fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).unwrap_or_else(|| root().join("target"))
}

pub fn venv_python() -> PathBuf {
    let py = root().join(".venv/bin/python");
    assert!(py.is_file(), "{} is missing: {SETUP_HINT}", py.display());
    py
}

pub fn venv_bin(name: &str) -> PathBuf {
    let p = venv_python().with_file_name(name);
    assert!(p.is_file(), "{} is missing: {SETUP_HINT}", p.display());
    p
}

pub fn fmu(name: &str) -> PathBuf {
    let p = target_dir().join("fmu").join(format!("{name}.fmu"));
    assert!(p.is_file(), "{} is missing: {SETUP_HINT}", p.display());
    p
}

/// target/release/lib<name>.so, the cdylib `harness package` zips.
pub fn cdylib(name: &str) -> PathBuf {
    let p = target_dir().join("release").join(format!("lib{name}.so"));
    assert!(p.is_file(), "{} is missing: {SETUP_HINT}", p.display());
    p
}

/// Runs `.venv/bin/python tests/python/<script> args...` and parses its stdout as JSON.
pub fn run_python(script: &str, args: &[&str]) -> serde_json::Value {
    for f in FMUS {
        fmu(f);
    }
    let script_path = root().join("tests/python").join(script);
    let out = Command::new(venv_python())
        .arg(&script_path)
        .args(args)
        .env("PIEZO_FMU_DIR", target_dir().join("fmu"))
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}; {SETUP_HINT}", script_path.display()));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{script} {args:?} failed ({}):\nstdout: {}\nstderr: {stderr}",
        out.status,
        head(&stdout)
    );
    serde_json::from_str(&stdout).unwrap_or_else(|e| {
        panic!("{script}: stdout is not one JSON document ({e}):\n{}\nstderr: {stderr}", head(&stdout))
    })
}

fn head(s: &str) -> &str {
    &s[..s.char_indices().nth(4000).map_or(s.len(), |(i, _)| i)]
}

/// A number of a JSON object, with a message naming the path when it is missing.
pub fn num(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut cur = v;
    for p in path {
        // An array is indexed by a number written as a string ("0").
        let next = match cur {
            serde_json::Value::Array(a) => p.parse::<usize>().ok().and_then(|i| a.get(i)),
            _ => cur.get(p),
        };
        cur = next.unwrap_or_else(|| panic!("JSON has no {path:?} (at {p:?}): {}", short(v)));
    }
    cur.as_f64().unwrap_or_else(|| panic!("JSON {path:?} is not a number: {cur}"))
}

pub fn short(v: &serde_json::Value) -> String {
    let s = v.to_string();
    head(&s).to_string()
}
