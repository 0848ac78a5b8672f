//! The harness' layers point only down: a module imports only modules of a lower layer (or
//! itself), and clap lives only in the command line (`cli/`, `main.rs`). Read from the sources
//! (here, in the root package, so that checking them builds nothing), so a new upward `crate::`
//! path fails here, not in review. docs/architecture.md draws the same layers.
use std::path::Path;

/// Bottom to top. A module may use the modules of the layers below its own.
const LAYERS: &[&[&str]] = &[
    &["util"],
    &["record", "params", "chart"],
    &["runtime"],
    &["fmu"],
    &["endpoint"],
    &["cosim"],
    &["hil", "ssp"],
    &["identify"],
    &["excite"],
    &["experiment"],
    &["package"],
    &["paper"],
    &["bench"],
    &["cli"],
];

fn layer(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

/// The top-level modules a source text names as `crate::NAME` (comments skipped).
fn uses(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in text.lines() {
        let code = line.split("//").next().unwrap_or_default();
        let mut rest = code;
        while let Some(i) = rest.find("crate::") {
            rest = &rest[i + "crate::".len()..];
            if let Some(group) = rest.strip_prefix('{') {
                // `use crate::{a::b, c};`
                let end = group.find('}').unwrap_or(group.len());
                for part in group[..end].split(',') {
                    let name: String = part.trim().chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                    if !name.is_empty() {
                        out.push(name);
                    }
                }
            } else {
                let name: String = rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                if !name.is_empty() {
                    out.push(name);
                }
            }
        }
    }
    out
}

fn sources(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn every_import_points_down_and_clap_stays_in_the_cli() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("harness/src");
    let mut files = Vec::new();
    sources(&src, &mut files);
    files.sort();
    let mut problems = Vec::new();
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        let top = rel.components().next().unwrap().as_os_str().to_string_lossy().trim_end_matches(".rs").to_string();
        let text = std::fs::read_to_string(f).unwrap();
        if top == "main" || top == "lib" {
            continue;
        }
        let Some(mine) = layer(&top) else {
            problems.push(format!("{}: module `{top}` has no layer in LAYERS", rel.display()));
            continue;
        };
        for u in uses(&text) {
            if u == top || matches!(u.as_str(), "self" | "super") {
                continue;
            }
            match layer(&u) {
                Some(l) if l < mine => {}
                Some(_) => {
                    problems.push(format!("{}: `{top}` uses `crate::{u}`, which is not below it", rel.display()))
                }
                None => problems.push(format!("{}: uses `crate::{u}`, which has no layer", rel.display())),
            }
        }
        if top != "cli" && text.lines().any(|l| !l.trim_start().starts_with("//") && l.contains("clap::")) {
            problems.push(format!("{}: clap outside the command line", rel.display()));
        }
    }
    assert!(problems.is_empty(), "{} layering problems:\n{}", problems.len(), problems.join("\n"));
}

#[test]
fn the_layers_name_every_module_once() {
    let all: Vec<&str> = LAYERS.iter().flat_map(|l| l.iter().copied()).collect();
    let mut sorted = all.clone();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(sorted.len(), all.len(), "a module in two layers");
    // An upward path is caught: the core may not use the experiments.
    assert!(layer("cosim") < layer("experiment"));
}

#[test]
fn the_scanner_sees_every_form_of_a_path() {
    let text = "use crate::fmu::Fmu;\nuse crate::{cosim::Core, util};\n// crate::paper in a comment\nlet x = crate::hil::rt::now(); // crate::cli\n";
    assert_eq!(uses(text), ["fmu", "cosim", "util", "hil"]);
}
