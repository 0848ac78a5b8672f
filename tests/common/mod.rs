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
    // `harness package` writes every .fmu at once.
    assert_current(&p, &ALL_FMU_CRATES);
    p
}

/// target/fmu3/<file>.fmu, an FMI 3.0 FMU `harness package` writes (StageControllerSE: Scheduled Execution).
pub fn fmu3(file: &str) -> PathBuf {
    let p = target_dir().join("fmu3").join(format!("{file}.fmu"));
    assert!(p.is_file(), "{} is missing: {SETUP_HINT}", p.display());
    assert_current(&p, &ALL_FMU_CRATES);
    p
}

/// The FMI 3.0 FMUs (file names): the three Co-Simulation ones and the controller in Scheduled Execution.
pub const FMUS3: [&str; 4] = ["PiezoStage", "StageController", "StageControllerSE", "TrajectoryGenerator"];

/// The crates an FMU library is built from: the export layer, the models, its own crate.
const ALL_FMU_CRATES: [&str; 5] = ["fmi-export", "models", "fmu-plant", "fmu-controller", "fmu-trajectory"];

fn fmu_crate(name: &str) -> &'static str {
    match name {
        "PiezoStage" => "fmu-plant",
        "StageController" => "fmu-controller",
        "TrajectoryGenerator" => "fmu-trajectory",
        _ => panic!("no FMU crate builds {name}"),
    }
}

/// target/release/lib<name>.so, the cdylib `harness package` zips.
pub fn cdylib(name: &str) -> PathBuf {
    let p = target_dir().join("release").join(format!("lib{name}.so"));
    assert!(p.is_file(), "{} is missing: {SETUP_HINT}", p.display());
    assert_current(&p, &["fmi-export", "models", fmu_crate(name)]);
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
        .env("PIEZO_FMU3_DIR", target_dir().join("fmu3"))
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

/// Panics when `artifact` is older than a source it is built from (the sources, build scripts,
/// resources and manifests of the FMU crates, the export layer and the models): `cargo test` does
/// not rebuild the cdylibs nor repackage the FMUs, and a test of a stale artifact tests old code.
pub fn assert_current(artifact: &std::path::Path, crates: &[&str]) {
    fn newest(p: &std::path::Path, best: &mut Option<(std::time::SystemTime, PathBuf)>) {
        let Ok(m) = std::fs::metadata(p) else { return };
        if m.is_dir() {
            for e in std::fs::read_dir(p).into_iter().flatten().flatten() {
                newest(&e.path(), best);
            }
        } else if let Ok(t) = m.modified() {
            if best.as_ref().is_none_or(|(b, _)| t > *b) {
                *best = Some((t, p.to_path_buf()));
            }
        }
    }
    let mut best = None;
    for c in crates {
        for part in ["src", "build.rs", "resources", "Cargo.toml"] {
            newest(&root().join(c).join(part), &mut best);
        }
    }
    let built = std::fs::metadata(artifact).and_then(|m| m.modified()).expect("the artifact's time");
    if let Some((src, path)) = best {
        assert!(built >= src, "{} is older than {}: {SETUP_HINT}", artifact.display(), path.display());
    }
}
