//! Packaging the FMUs: build the cdylibs and write target/fmu/<id>.fmu (`harness package`), and the
//! FMI 3.0 FMUs target/fmu3/<id>.fmu (Co-Simulation) and target/fmu3/StageControllerSE.fmu (Scheduled
//! Execution). Each library exports the FMI 2.0 and the FMI 3.0 functions, so both versions of an FMU
//! carry the same binary (FMI 2.0 at binaries/linux64/, FMI 3.0 at binaries/x86_64-linux/).
//!
//! modelDescription.xml and documentation/index.html come from the very binary being packaged (its
//! `fmi_export_model_description` symbol renders the variable table), so an FMU cannot ship a description
//! that disagrees with its code. With `--params`, the identified values become the start values in the XML
//! and `resources/start_values.txt`, which the FMU applies at fmi2Instantiate. With `--controller-params`,
//! the `[controller]` table of a TUNED.toml (`harness tune`) becomes the StageController's start values the
//! same way (enumeration items by name or number).
use crate::params::StageParams;
use crate::util::{default_fmu_dir, target_dir, workspace_root, write_atomic, FMUS};
use anyhow::{bail, Context, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// What to package (`harness package`'s options).
#[derive(Debug, Default, Clone)]
pub struct Options {
    /// Identified stage parameters: both FMUs carry them as defaults.
    pub params: Option<PathBuf>,
    /// A TUNED.toml: its [controller] table becomes the StageController's start values.
    pub controller_params: Option<PathBuf>,
    /// Output directory (default: <target>/fmu).
    pub out_dir: Option<PathBuf>,
    /// Output directory of the FMI 3.0 FMUs. Default: <target>/fmu3 when `out_dir` is the default too;
    /// with an `out_dir` of its own and no `fmi3_out_dir`, no FMI 3.0 FMUs are written.
    pub fmi3_out_dir: Option<PathBuf>,
    /// Build in debug mode instead of release.
    pub debug: bool,
    /// Do not run cargo; package the libraries already built.
    pub no_build: bool,
    /// Accept `params` with an unstable stage (a0 >= 0).
    pub allow_unstable: bool,
}

/// Build (unless `no_build`) and package every FMU; returns the written paths.
pub fn package(args: &Options) -> Result<Vec<PathBuf>> {
    let overrides = match &args.params {
        Some(p) => {
            let sp = StageParams::load(p)?;
            if !args.allow_unstable {
                crate::params::check_stable(sp.duhem.a0, &p.display().to_string(), "pass --allow-unstable")?;
            }
            sp.duhem.overrides_text()
        }
        None => String::new(),
    };
    if !args.no_build {
        build(args.debug)?;
    }
    let lib_dir = target_dir().join(if args.debug { "debug" } else { "release" });
    let out_dir = args.out_dir.clone().unwrap_or_else(default_fmu_dir);
    let fmi3_dir = args.fmi3_out_dir.clone().or_else(|| args.out_dir.is_none().then(default_fmu3_dir));
    // Render every description first, so rejected parameters leave no FMU written.
    let mut parts = Vec::new();
    for (id, krate, takes_params) in FMUS {
        let lib = lib_dir.join(format!("lib{id}.so"));
        let mut ov = if takes_params { overrides.clone() } else { String::new() };
        if let (Some(cp), "StageController") = (&args.controller_params, id) {
            let (xml, _) = describe_library(&lib, &ov).with_context(|| format!("packaging {id}"))?;
            ov += &controller_overrides(cp, &xml)?;
        }
        let context = || match (&args.controller_params, id) {
            (Some(cp), "StageController") => format!("packaging {id} (--controller-params {})", cp.display()),
            _ => format!("packaging {id}"),
        };
        let (xml, doc) = describe_library(&lib, &ov).with_context(context)?;
        let extra = extra_resources(krate);
        let part = |path: PathBuf, fmi3: bool, (xml, doc): (String, String)| Part {
            id,
            path,
            fmi3,
            lib: lib.clone(),
            overrides: ov.clone(),
            xml,
            doc,
            extra: extra.clone(),
        };
        parts.push(part(out_dir.join(format!("{id}.fmu")), false, (xml, doc)));
        if let Some(dir) = &fmi3_dir {
            for (interface, file) in fmi3_interfaces(id) {
                let described = describe_library3(&lib, interface, &ov).with_context(context)?;
                parts.push(part(dir.join(format!("{file}.fmu")), true, described));
            }
        }
    }
    let mut written = Vec::new();
    for p in parts {
        package_one(&p).with_context(|| format!("packaging {}", p.path.display()))?;
        written.push(p.path);
    }
    Ok(written)
}

/// One FMU to write: its archive path, FMI version, binary and rendered contents.
struct Part {
    id: &'static str,
    path: PathBuf,
    fmi3: bool,
    lib: PathBuf,
    overrides: String,
    xml: String,
    doc: String,
    extra: Vec<(String, Vec<u8>)>,
}

/// Where `harness package` puts the FMI 3.0 FMUs by default.
pub fn default_fmu3_dir() -> PathBuf {
    target_dir().join("fmu3")
}

/// The FMI 3.0 FMUs of a model: (interface of `fmi_export_model_description3`, file name). The
/// controller is also a Scheduled Execution FMU, a file of its own: an FMU for both interfaces would need
/// its clock in Co-Simulation too, where without Event Mode nothing could tick it.
pub fn fmi3_interfaces(id: &str) -> Vec<(i32, String)> {
    let mut out = vec![(FMI3_CO_SIMULATION, id.to_string())];
    if id == "StageController" {
        out.push((FMI3_SCHEDULED_EXECUTION, format!("{id}SE")));
    }
    out
}

/// The `interface` argument of `fmi_export_model_description3` (fmi_export::xml3::Interface::from_c).
pub const FMI3_CO_SIMULATION: i32 = 0;
pub const FMI3_SCHEDULED_EXECUTION: i32 = 1;

/// `name = value` lines of a TUNED.toml's `[controller]` table, enumeration items by name resolved
/// with the controller's description `xml`.
fn controller_overrides(path: &Path, xml: &str) -> Result<String> {
    let table = crate::experiment::tune::read_controller_params(path)?;
    let doc = roxmltree::Document::parse(xml).context("the controller's model description")?;
    let items = |var: &str| -> Vec<(String, i64)> {
        let declared = doc
            .descendants()
            .filter(|n| n.has_tag_name("ScalarVariable") && n.attribute("name") == Some(var))
            .flat_map(|n| n.children())
            .find(|c| c.has_tag_name("Enumeration"))
            .and_then(|c| c.attribute("declaredType"));
        let Some(declared) = declared else { return Vec::new() };
        doc.descendants()
            .filter(|n| n.has_tag_name("SimpleType") && n.attribute("name") == Some(declared))
            .flat_map(|n| n.descendants())
            .filter(|n| n.has_tag_name("Item"))
            .filter_map(|n| Some((n.attribute("name")?.to_string(), n.attribute("value")?.parse().ok()?)))
            .collect()
    };
    let mut s = String::new();
    for (k, v) in &table {
        let text = match v {
            toml::Value::Float(f) => format!("{f:?}"),
            toml::Value::Integer(i) => i.to_string(),
            toml::Value::Boolean(b) => b.to_string(),
            toml::Value::String(name) => {
                let it = items(k);
                match it.iter().find(|(n, _)| n.eq_ignore_ascii_case(name)) {
                    Some((_, i)) => i.to_string(),
                    None if it.is_empty() => {
                        bail!("{}: [controller] {k} = \"{name}\": `{k}` is not an enumeration", path.display())
                    }
                    None => bail!(
                        "{}: [controller] {k} = \"{name}\" is not an item ({})",
                        path.display(),
                        it.iter().map(|(n, i)| format!("{n} = {i}")).collect::<Vec<_>>().join(", ")
                    ),
                }
            }
            other => {
                bail!("{}: [controller] {k} = {other}: expected a number, a boolean or an item name", path.display())
            }
        };
        s += &format!("{k} = {text}\n");
    }
    Ok(s)
}

fn build(debug: bool) -> Result<()> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = std::process::Command::new(cargo);
    cmd.current_dir(workspace_root()).arg("build");
    if !debug {
        cmd.arg("--release");
    }
    for (_, krate, _) in FMUS {
        cmd.args(["-p", krate]);
    }
    let status = cmd.status().context("cannot run cargo to build the FMU libraries")?;
    if !status.success() {
        bail!("cargo build of the FMU libraries failed ({status})");
    }
    Ok(())
}

/// Files a crate ships in the FMU's resources/ folder (fmu-<x>/resources/*).
fn extra_resources(krate: &str) -> Vec<(String, Vec<u8>)> {
    let dir = workspace_root().join(krate).join("resources");
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(&dir) {
        for e in entries.flatten() {
            if e.path().is_file() {
                if let Ok(bytes) = std::fs::read(e.path()) {
                    out.push((e.file_name().to_string_lossy().into_owned(), bytes));
                }
            }
        }
    }
    out.sort();
    out
}

type DescribeFn = unsafe extern "C" fn(*const std::os::raw::c_char, *mut std::os::raw::c_char, usize) -> isize;
type DocFn = unsafe extern "C" fn(*mut std::os::raw::c_char, usize) -> isize;

/// Ask the library for its modelDescription.xml (with start-value overrides) and documentation.
pub fn describe_library(lib_path: &Path, overrides: &str) -> Result<(String, String)> {
    // SAFETY: loading our own FMU library, whose initialisers do nothing.
    let lib = unsafe { libloading::Library::new(lib_path) }
        .with_context(|| format!("cannot load {} (build it first: cargo build --release)", lib_path.display()))?;
    let ov = std::ffi::CString::new(overrides).context("overrides contain a NUL byte")?;
    // SAFETY: the two symbols are the export layer's `fmi_export_model_description` and
    // `fmi_export_documentation` (fmi-export/src/lib.rs), with the signatures of DescribeFn and DocFn; `ov` is
    // a live C string, and each buffer is either NULL with length 0 (asking for the length) or a Vec of
    // exactly the length passed. The symbols do not outlive `lib`.
    unsafe {
        let describe: libloading::Symbol<DescribeFn> = lib
            .get(b"fmi_export_model_description")
            .with_context(|| format!("{} lacks fmi_export_model_description", lib_path.display()))?;
        let n = describe(ov.as_ptr(), std::ptr::null_mut(), 0);
        let mut buf = vec![0u8; n.unsigned_abs()];
        describe(ov.as_ptr(), buf.as_mut_ptr() as *mut _, buf.len());
        let text = String::from_utf8(buf).context("model description is not UTF-8")?;
        if n < 0 {
            bail!("parameters rejected: {text}");
        }
        let doc: libloading::Symbol<DocFn> = lib.get(b"fmi_export_documentation")?;
        let m = doc(std::ptr::null_mut(), 0);
        let mut dbuf = vec![0u8; m.max(0) as usize];
        doc(dbuf.as_mut_ptr() as *mut _, dbuf.len());
        Ok((text, String::from_utf8_lossy(&dbuf).into_owned()))
    }
}

type Describe3Fn = unsafe extern "C" fn(i32, *const std::os::raw::c_char, *mut std::os::raw::c_char, usize) -> isize;
type Doc3Fn = unsafe extern "C" fn(i32, *mut std::os::raw::c_char, usize) -> isize;

/// The FMI 3.0 modelDescription.xml of `interface` (with start-value overrides) and documentation,
/// from the library's `fmi_export_model_description3` and `fmi_export_documentation3`.
pub fn describe_library3(lib_path: &Path, interface: i32, overrides: &str) -> Result<(String, String)> {
    // SAFETY: loading our own FMU library, whose initialisers do nothing.
    let lib = unsafe { libloading::Library::new(lib_path) }
        .with_context(|| format!("cannot load {} (build it first: cargo build --release)", lib_path.display()))?;
    let ov = std::ffi::CString::new(overrides).context("overrides contain a NUL byte")?;
    // SAFETY: the two symbols are the export layer's `fmi_export_model_description3` and
    // `fmi_export_documentation3` (fmi-export/src/exports3.rs), with the signatures of Describe3Fn and
    // Doc3Fn; `ov` is a live C string, and each buffer is NULL with length 0 or a Vec of exactly the
    // length passed. The symbols do not outlive `lib`.
    unsafe {
        let describe: libloading::Symbol<Describe3Fn> = lib
            .get(b"fmi_export_model_description3")
            .with_context(|| format!("{} lacks fmi_export_model_description3", lib_path.display()))?;
        let n = describe(interface, ov.as_ptr(), std::ptr::null_mut(), 0);
        let mut buf = vec![0u8; n.unsigned_abs()];
        describe(interface, ov.as_ptr(), buf.as_mut_ptr() as *mut _, buf.len());
        let text = String::from_utf8(buf).context("model description is not UTF-8")?;
        if n < 0 {
            bail!("FMI 3.0 description rejected: {text}");
        }
        let doc: libloading::Symbol<Doc3Fn> = lib.get(b"fmi_export_documentation3")?;
        let m = doc(interface, std::ptr::null_mut(), 0);
        let mut dbuf = vec![0u8; m.max(0) as usize];
        doc(interface, dbuf.as_mut_ptr() as *mut _, dbuf.len());
        Ok((text, String::from_utf8_lossy(&dbuf).into_owned()))
    }
}

fn package_one(part: &Part) -> Result<()> {
    let Part { id, path: out, fmi3, lib, overrides, xml, doc, extra } = part;
    let binary = std::fs::read(lib).with_context(|| format!("cannot read {}", lib.display()))?;
    // The platform folder: FMI 2.0's "linux64", FMI 3.0's platform tuple.
    let platform = if *fmi3 { "x86_64-linux" } else { "linux64" };
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    let mut add = |name: &str, bytes: &[u8]| -> Result<()> {
        zip.start_file(name, opts)?;
        zip.write_all(bytes)?;
        Ok(())
    };
    add("modelDescription.xml", xml.as_bytes())?;
    add(&format!("binaries/{platform}/{id}.so"), &binary)?;
    add("documentation/index.html", doc.as_bytes())?;
    for (name, bytes) in extra {
        add(&format!("resources/{name}"), bytes)?;
    }
    if !overrides.is_empty() {
        add("resources/start_values.txt", overrides.as_bytes())?;
    }
    let bytes = zip.finish()?.into_inner();
    write_atomic(out, &bytes)
}
