//! Shared by the paper*/scenario*/bench* tests: the workspace's FMUs, packaged once per test
//! binary (debug build) into the test target's tmp dir.
#![allow(dead_code)]
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

pub fn fmu_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("harness-paper-fmus");
        let args = harness::cli::package::Args { out_dir: Some(out.clone()), debug: true, ..Default::default() };
        harness::cli::package::package(&args).expect("harness package builds the FMUs");
        out
    })
}

/// Every file under `dir`, relative, sorted.
pub fn list(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    fn walk(base: &Path, d: &Path, out: &mut Vec<String>) {
        if let Ok(rd) = std::fs::read_dir(d) {
            for e in rd.flatten() {
                let p = e.path();
                if p.is_dir() {
                    walk(base, &p, out);
                } else {
                    out.push(p.strip_prefix(base).unwrap().display().to_string());
                }
            }
        }
    }
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// A scenario file in `dir` that uses the test FMUs: `body`'s top-level keys, then [fmu], then
/// `body`'s tables.
pub fn scenario_file(dir: &Path, name: &str, body: &str) -> PathBuf {
    let d = fmu_dir();
    let split = body.lines().position(|l| l.trim_start().starts_with('[')).unwrap_or(body.lines().count());
    let lines: Vec<&str> = body.lines().collect();
    let text = format!(
        "{}\n[fmu]\nplant = {:?}\ncontroller = {:?}\n\n{}\n",
        lines[..split].join("\n"),
        d.join("PiezoStage.fmu").display().to_string(),
        d.join("StageController.fmu").display().to_string(),
        lines[split..].join("\n")
    );
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}
