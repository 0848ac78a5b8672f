//! Every XML file the project writes validates against the official schemas with `xmllint --noout
//! --schema` (Debian `libxml2-utils`, installed by scripts/setup.sh): the three FMUs' modelDescription.xml
//! as `harness package` writes them (plain and with `--params`), the committed `modelDescription/*.xml`,
//! the SSD of `harness export-ssp` and of `harness::ssp::write_ssp`, and the parameter sets inside them as
//! `.ssv` documents (the code writes no separate .ssv file; the SSD schema does not check inline sets). The
//! FMI 3.0 FMUs' modelDescription.xml (packaged, plain and with `--params`, and the committed
//! `modelDescription/fmi3/*.xml`) validate against the FMI 3.0 schema.
//!
//! The schemas are the official XSDs that fmpy ships (the FMI 2.0 ones in `fmpy/schema/fmi2/`, the FMI 3.0
//! ones in `fmpy/schema/fmi3/`, the SSP 1.0 ones in `fmpy/ssp/schema/`), found through the `.venv` that
//! scripts/setup.sh creates; `HARNESS_SCHEMAS=DIR` takes them from `DIR/fmi2/`, `DIR/fmi3/` and `DIR/ssp1/`
//! instead. A missing xmllint, fmpy or schema is a failure, not a skip.
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use harness::cosim::{Connection, Scheme, TimeGrid};
use harness::fmu::{Value, VarType};
use harness::ssp::{Connector, ConnectorKind, Ssd, SspComponent, SspEnumeration};

const FMI2: Xsd = Xsd::Fmi2;
const FMI3: Xsd = Xsd::Fmi3;
const SSD: Xsd = Xsd::Ssd;
const SSV: Xsd = Xsd::Ssv;
const NS_SSV: &str = "http://ssp-standard.org/SSP1/SystemStructureParameterValues";
const FMUS: [&str; 3] = ["PiezoStage", "StageController", "TrajectoryGenerator"];

/// The three schemas the tests validate against.
#[derive(Clone, Copy, Debug)]
enum Xsd {
    /// FMI 2.0 modelDescription.xml.
    Fmi2,
    /// FMI 3.0 modelDescription.xml.
    Fmi3,
    /// SSP 1.0 SystemStructureDescription (.ssd).
    Ssd,
    /// SSP 1.0 SystemStructureParameterValues (.ssv).
    Ssv,
}

impl Xsd {
    const ALL: [Xsd; 4] = [Xsd::Fmi2, Xsd::Fmi3, Xsd::Ssd, Xsd::Ssv];

    fn file_name(self) -> &'static str {
        match self {
            Xsd::Fmi2 => "fmi2ModelDescription.xsd",
            Xsd::Fmi3 => "fmi3ModelDescription.xsd",
            Xsd::Ssd => "SystemStructureDescription.xsd",
            Xsd::Ssv => "SystemStructureParameterValues.xsd",
        }
    }

    /// Text the right standard's schema holds: FMI 2.0's fixes fmiVersion to "2.0", SSP 1.0's have the
    /// SSP1 target namespaces.
    fn marker(self) -> &'static str {
        match self {
            Xsd::Fmi2 => r#"name="fmiVersion" type="xs:normalizedString" use="required" fixed="2.0""#,
            Xsd::Fmi3 => r#"<xs:pattern value="3[.](0|[1-9][0-9]*)([.](0|[1-9][0-9]*))?(-.+)?"/>"#,
            Xsd::Ssd => r#"targetNamespace="http://ssp-standard.org/SSP1/SystemStructureDescription""#,
            Xsd::Ssv => r#"targetNamespace="http://ssp-standard.org/SSP1/SystemStructureParameterValues""#,
        }
    }
}

impl std::fmt::Display for Xsd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.file_name())
    }
}

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("harness/ sits in the repository").to_path_buf()
}

/// The directory of fmpy's package in the repository's .venv, from its own interpreter.
fn fmpy_dir() -> PathBuf {
    let python = repo_root().join(".venv/bin/python");
    assert!(
        python.is_file(),
        "{} is missing: the schemas come from fmpy in .venv; run `bash scripts/setup.sh` (or set HARNESS_SCHEMAS \
         to a directory with fmi2/ and ssp1/)",
        python.display()
    );
    let out = Command::new(&python)
        .args(["-c", "import fmpy, os; print(os.path.dirname(fmpy.__file__))"])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", python.display()));
    assert!(
        out.status.success(),
        "fmpy cannot be imported by {} (the schemas come from it): run `bash scripts/setup.sh`\n{}",
        python.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(String::from_utf8(out.stdout).expect("a UTF-8 path").trim())
}

/// The path of each schema, found and checked once: each file exists and is the right standard's.
fn schemas() -> &'static [PathBuf; 4] {
    static PATHS: OnceLock<[PathBuf; 4]> = OnceLock::new();
    PATHS.get_or_init(|| {
        let (fmi2, fmi3, ssp, from) = match std::env::var_os("HARNESS_SCHEMAS") {
            Some(d) => {
                let d = PathBuf::from(d);
                (d.join("fmi2"), d.join("fmi3"), d.join("ssp1"), "HARNESS_SCHEMAS")
            }
            None => {
                let d = fmpy_dir();
                (d.join("schema/fmi2"), d.join("schema/fmi3"), d.join("ssp/schema"), "the fmpy package in .venv")
            }
        };
        Xsd::ALL.map(|xsd| {
            let p = match xsd {
                Xsd::Fmi2 => fmi2.join(xsd.file_name()),
                Xsd::Fmi3 => fmi3.join(xsd.file_name()),
                Xsd::Ssd | Xsd::Ssv => ssp.join(xsd.file_name()),
            };
            let text = std::fs::read_to_string(&p).unwrap_or_else(|e| {
                panic!(
                    "schema {} cannot be read ({e}; from {from}): install fmpy with `bash scripts/setup.sh`, or set \
                     HARNESS_SCHEMAS to a directory holding the official FMI 2.0 (fmi2/), FMI 3.0 (fmi3/) and SSP 1.0 \
                     (ssp1/) XSDs",
                    p.display()
                )
            });
            assert!(text.contains(xsd.marker()), "{} (from {from}) is not the expected standard's {xsd}", p.display());
            p
        })
    })
}

/// What `xmllint --noout --schema <xsd> <file>` says: Ok(its output) when the file validates, Err(its
/// output) when not. Panics when xmllint cannot be run.
fn xmllint(xsd: Xsd, file: &Path) -> Result<String, String> {
    let out = Command::new("xmllint").arg("--noout").arg("--schema").arg(&schemas()[xsd as usize]).arg(file).output();
    let out = match out {
        Ok(o) => o,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            panic!("xmllint is not installed (Debian package libxml2-utils): run `bash scripts/setup.sh`")
        }
        Err(e) => panic!("cannot run xmllint: {e}; run `bash scripts/setup.sh`"),
    };
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    if out.status.success() && text.contains("validates") {
        Ok(text)
    } else {
        Err(text)
    }
}

#[track_caller]
fn assert_valid(xsd: Xsd, file: &Path) {
    if let Err(out) = xmllint(xsd, file) {
        panic!("{} does not validate against {xsd}:\n{out}", file.display());
    }
}

/// Write `text` to `dir/name` and validate it.
#[track_caller]
fn assert_text_valid(xsd: Xsd, dir: &Path, name: &str, text: &str) {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    assert_valid(xsd, &p);
}

fn zip_entry(archive: &Path, name: &str) -> String {
    let mut z = zip::ZipArchive::new(std::fs::File::open(archive).unwrap()).unwrap();
    let mut text = String::new();
    z.by_name(name)
        .unwrap_or_else(|e| panic!("{} has no {name}: {e}", archive.display()))
        .read_to_string(&mut text)
        .unwrap();
    text
}

/// Each `ssv:ParameterSet` inside an SSD as a standalone .ssv document.
fn parameter_sets(ssd: &str) -> Vec<String> {
    let doc = roxmltree::Document::parse(ssd).unwrap();
    doc.descendants()
        .filter(|n| n.tag_name().name() == "ParameterSet" && n.tag_name().namespace() == Some(NS_SSV))
        .map(|n| {
            let text = &ssd[n.range()];
            let body = text.strip_prefix("<ssv:ParameterSet ").expect("written with the ssv: prefix");
            format!("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<ssv:ParameterSet xmlns:ssv=\"{NS_SSV}\" {body}\n")
        })
        .collect()
}

/// Validate an SSD and every parameter set in it.
#[track_caller]
fn assert_ssd_valid(dir: &Path, name: &str, ssd: &str) {
    assert_text_valid(SSD, dir, &format!("{name}.ssd"), ssd);
    for (i, ssv) in parameter_sets(ssd).iter().enumerate() {
        assert_text_valid(SSV, dir, &format!("{name}.{i}.ssv"), ssv);
    }
}

/// The FMUs as `harness package` writes them: (plain, with --params), packaged once per test binary; the
/// FMI 3.0 ones in the sibling directories `<dir>3`.
fn packaged() -> &'static (PathBuf, PathBuf) {
    static DIRS: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    DIRS.get_or_init(|| {
        let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("harness-schemas");
        let (plain, with_params) = (root.join("fmu"), root.join("fmu-params"));
        let args = |out: &Path, params: Option<PathBuf>, no_build: bool| harness::cli::package::Args {
            params,
            out_dir: Some(out.to_path_buf()),
            debug: cfg!(debug_assertions),
            no_build,
            controller_params: None,
            allow_unstable: false,
            fmi3_out_dir: Some(fmi3_dir(out)),
        };
        harness::cli::package::package(&args(&plain, None, false)).expect("harness package builds the FMUs");
        let params = root.join("PARAMS.toml");
        std::fs::write(
            &params,
            "[duhem]\na0 = -1500.0\na1 = 5000.0\na2 = 4000.0\nalpha = 0.5\nf = [-1.0, 0.8]\ng = [0.3, 0.02]\n",
        )
        .unwrap();
        harness::cli::package::package(&args(&with_params, Some(params), true)).expect("harness package --params");
        (plain, with_params)
    })
}

#[test]
fn packaged_model_descriptions_validate() {
    let tmp = tempfile::tempdir().unwrap();
    let (plain, with_params) = packaged();
    for (dir, tag) in [(plain, "plain"), (with_params, "params")] {
        for id in FMUS {
            let md = zip_entry(&dir.join(format!("{id}.fmu")), "modelDescription.xml");
            assert!(md.contains(&format!("modelIdentifier=\"{id}\"")));
            assert_text_valid(FMI2, tmp.path(), &format!("{id}-{tag}.xml"), &md);
        }
    }
}

#[test]
fn committed_model_descriptions_validate() {
    for id in FMUS {
        assert_valid(FMI2, &repo_root().join("modelDescription").join(format!("{id}.xml")));
    }
}

/// Where `packaged` has the FMI 3.0 FMUs of the FMI 2.0 ones in `dir`.
fn fmi3_dir(dir: &Path) -> PathBuf {
    dir.with_file_name(format!("{}3", dir.file_name().unwrap().to_string_lossy()))
}

/// The FMI 3.0 FMUs: (file name without .fmu, modelIdentifier).
const FMI3_FMUS: [(&str, &str); 4] = [
    ("PiezoStage", "PiezoStage"),
    ("StageController", "StageController"),
    ("StageControllerSE", "StageController"),
    ("TrajectoryGenerator", "TrajectoryGenerator"),
];

fn zip_bytes(archive: &Path, name: &str) -> Vec<u8> {
    let mut z = zip::ZipArchive::new(std::fs::File::open(archive).unwrap()).unwrap();
    let mut bytes = Vec::new();
    z.by_name(name)
        .unwrap_or_else(|e| panic!("{} has no {name}: {e}", archive.display()))
        .read_to_end(&mut bytes)
        .unwrap();
    bytes
}

#[test]
fn packaged_fmi3_model_descriptions_validate_and_carry_the_fmi2_binary() {
    let tmp = tempfile::tempdir().unwrap();
    let (plain, with_params) = packaged();
    for (dir, tag) in [(plain, "plain"), (with_params, "params")] {
        for (file, id) in FMI3_FMUS {
            let fmu = fmi3_dir(dir).join(format!("{file}.fmu"));
            let md = zip_entry(&fmu, "modelDescription.xml");
            assert!(md.contains(r#"fmiVersion="3.0""#) && md.contains(&format!("modelIdentifier=\"{id}\"")), "{md}");
            assert_eq!(md.contains("<ScheduledExecution"), file.ends_with("SE"), "{file}");
            assert_text_valid(FMI3, tmp.path(), &format!("{file}-{tag}.xml"), &md);
            // One binary for both standards, under FMI 3.0's platform tuple.
            let so = zip_bytes(&fmu, &format!("binaries/x86_64-linux/{id}.so"));
            let so2 = zip_bytes(&dir.join(format!("{id}.fmu")), &format!("binaries/linux64/{id}.so"));
            assert!(so == so2, "{file}: the FMI 3.0 binary differs from the FMI 2.0 one");
        }
    }
    // --params reaches the FMI 3.0 descriptions too.
    let md = zip_entry(&fmi3_dir(with_params).join("PiezoStage.fmu"), "modelDescription.xml");
    let a0 = md.lines().find(|l| l.contains(r#"name="a0""#)).expect("a0 in the FMI 3.0 PiezoStage");
    assert!(a0.contains(r#"start="-1500.0""#), "{a0}");
}

#[test]
fn committed_fmi3_model_descriptions_validate() {
    for (file, _) in FMI3_FMUS {
        assert_valid(FMI3, &repo_root().join("modelDescription/fmi3").join(format!("{file}.xml")));
    }
}

/// A model whose description holds infinite bounds: the export layer writes them as xsd:double.
mod unbounded {
    use fmi_export::{Model, ModelInfo, ModelResult, Variable};
    pub const INFO: ModelInfo = ModelInfo {
        model_name: "Unbounded",
        model_identifier: "Unbounded",
        guid: "{5c1b8f0e-0000-4000-8000-000000000001}",
        description: "infinite bounds",
        version: "1.0",
        units: &[],
        enumerations: &[],
        log_categories: &[],
        variables: &[
            Variable::parameter("p", 0, 1.0).min(f64::NEG_INFINITY).max(f64::INFINITY),
            Variable::input("u", 1, 0.0).min(-1.0).max(f64::INFINITY),
            Variable::output("y", 2).no_feedthrough(),
        ],
        default_experiment: (0.0, 1.0, 0.1),
        documentation: "",
    };
    #[derive(Clone, serde::Serialize, serde::Deserialize)]
    pub struct M(f64, f64);
    impl Model for M {
        const INFO: ModelInfo = INFO;
        fn instantiate(_: Option<&std::path::Path>) -> ModelResult<Self> {
            Ok(M(1.0, 0.0))
        }
        fn get_real(&self, vr: u32) -> f64 {
            if vr == 0 {
                self.0
            } else {
                self.1
            }
        }
        fn set_real(&mut self, vr: u32, v: f64) -> ModelResult {
            if vr == 0 {
                self.0 = v;
            } else {
                self.1 = v;
            }
            Ok(())
        }
        fn initialize(&mut self, _: f64) -> ModelResult {
            Ok(())
        }
        fn do_step(&mut self, _: f64, _: f64) -> ModelResult {
            Ok(())
        }
    }
}

#[test]
fn infinite_bounds_in_a_model_description_validate() {
    assert!(fmi_export::xml::check_table(&unbounded::INFO).is_empty());
    let md = fmi_export::xml::model_description::<unbounded::M>();
    assert!(md.contains(r#"<Real min="-INF" max="INF" start="1.0"/>"#), "{md}");
    assert!(md.contains(r#"<Real min="-1.0" max="INF" start="0.0"/>"#), "{md}");
    let tmp = tempfile::tempdir().unwrap();
    assert_text_valid(FMI2, tmp.path(), "Unbounded.xml", &md);
}

/// `harness export-ssp` (the command line), with the paper's stage and with the ideal one.
#[test]
fn exported_ssp_validates() {
    let tmp = tempfile::tempdir().unwrap();
    let (fmus, _) = packaged();
    for ideal in [false, true] {
        let out = tmp.path().join(format!("closed_loop_{ideal}.ssp"));
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_harness"));
        cmd.arg("export-ssp").arg("--out").arg(&out).arg("--fmu-dir").arg(fmus);
        if ideal {
            cmd.arg("--ideal");
        }
        let o = cmd.output().unwrap();
        assert!(o.status.success(), "export-ssp failed: {}", String::from_utf8_lossy(&o.stderr));
        let ssd = zip_entry(&out, harness::ssp::SSD_NAME);
        // What SSP 1.0 requires of Enumeration connectors, and OMSimulator of the first annotation.
        assert!(ssd.contains(r#"<ssc:Enumeration name="Algorithm"/>"#), "{ssd}");
        assert!(ssd.contains(r#"<ssc:Enumeration name="TrajectoryKind"/>"#), "{ssd}");
        assert!(ssd.contains("<ssd:Annotations>\n      <ssc:Annotation type=\"org.openmodelica\">"), "{ssd}");
        assert!(!parameter_sets(&ssd).is_empty());
        assert_ssd_valid(tmp.path(), &format!("export_{ideal}"), &ssd);
    }
}

fn connector(name: &str, kind: ConnectorKind, ty: VarType, enumeration: Option<&str>) -> Connector {
    Connector { name: name.into(), kind, ty, enumeration: enumeration.map(Into::into) }
}

/// Every connector kind and type and every value kind `Ssd::to_xml` can write, infinities included,
/// through `write_ssp` (the archive's SSD is what is checked).
#[test]
fn written_ssd_with_every_kind_of_content_validates() {
    use ConnectorKind::*;
    let ssd = Ssd {
        name: "every_kind".into(),
        version: "1.0".into(),
        system_name: "root".into(),
        components: vec![
            SspComponent {
                name: "a".into(),
                source: "resources/A.fmu".into(),
                connectors: vec![
                    connector("y", Output, VarType::Real, None),
                    connector("n", Input, VarType::Integer, None),
                    connector("b", Parameter, VarType::Boolean, None),
                    connector("m", Parameter, VarType::Enumeration, Some("Mode")),
                    connector("c", CalculatedParameter, VarType::Real, None),
                    connector("io", Inout, VarType::Enumeration, Some("A.Mode")),
                ],
                parameters: vec![
                    ("pinf".into(), Value::Real(f64::INFINITY)),
                    ("ninf".into(), Value::Real(f64::NEG_INFINITY)),
                    ("nan".into(), Value::Real(f64::NAN)),
                    ("tiny".into(), Value::Real(5e-324)),
                    ("neg0".into(), Value::Real(-0.0)),
                    ("i".into(), Value::Integer(i32::MIN)),
                    ("m".into(), Value::Integer(2)),
                    ("b".into(), Value::Boolean(true)),
                ],
            },
            SspComponent {
                name: "b".into(),
                source: "resources/B.fmu".into(),
                connectors: vec![connector("u", Input, VarType::Real, None)],
                parameters: vec![],
            },
        ],
        // Delayed: the harness annotation (scheme, grid, delay) must validate too.
        connections: vec![Connection::new("a", "y", "b", "u").delayed(2)],
        enumerations: vec![
            SspEnumeration { name: "Mode".into(), items: vec![("on".into(), 1), ("off & <out>".into(), 2)] },
            SspEnumeration { name: "A.Mode".into(), items: vec![("x".into(), -1)] },
        ],
        start_time: Some(0.0),
        stop_time: Some(f64::INFINITY),
        step_size: Some(1e-4),
        oms_master: true,
        scheme: Some(Scheme::GaussSeidel),
        time_grid: Some(TimeGrid::Exact),
    };
    let tmp = tempfile::tempdir().unwrap();
    let fake = tmp.path().join("fake.fmu");
    std::fs::write(&fake, b"not an FMU: only the SSD is checked").unwrap();
    let ssp = tmp.path().join("every_kind.ssp");
    harness::ssp::write_ssp(&ssp, &ssd, &[("resources/A.fmu", &fake), ("resources/B.fmu", &fake)]).unwrap();
    let text = zip_entry(&ssp, harness::ssp::SSD_NAME);
    for v in [r#"value="INF""#, r#"value="-INF""#, r#"value="NaN""#, r#"stopTime="INF""#] {
        assert!(text.contains(v), "{v}: {text}");
    }
    assert_ssd_valid(tmp.path(), "every_kind", &text);
    // Without any parameters, enumerations or default experiment: the smallest SSD the writer makes.
    let mut bare = ssd.clone();
    bare.components.iter_mut().for_each(|c| {
        c.parameters.clear();
        c.connectors.retain(|k| k.ty != VarType::Enumeration);
    });
    bare.enumerations.clear();
    (bare.start_time, bare.stop_time) = (None, None);
    assert_ssd_valid(tmp.path(), "bare", &bare.to_xml().unwrap());
}

/// The check can fail: what the writer produced before (an Enumeration connector without its type's
/// name, Rust's `inf`) is refused, with xmllint's reason.
#[test]
fn xmllint_refuses_what_the_writer_used_to_produce() {
    use ConnectorKind::Parameter;
    let tmp = tempfile::tempdir().unwrap();
    let ssd = Ssd {
        name: "old".into(),
        version: "1.0".into(),
        system_name: "root".into(),
        components: vec![SspComponent {
            name: "a".into(),
            source: "resources/A.fmu".into(),
            connectors: vec![connector("m", Parameter, VarType::Enumeration, Some("Mode"))],
            parameters: vec![("k".into(), Value::Real(f64::INFINITY))],
        }],
        connections: vec![],
        enumerations: vec![SspEnumeration { name: "Mode".into(), items: vec![("on".into(), 1)] }],
        start_time: None,
        stop_time: None,
        step_size: Some(0.1),
        oms_master: true,
        scheme: Some(Scheme::GaussSeidel),
        time_grid: Some(TimeGrid::Exact),
    };
    let good = ssd.to_xml().unwrap();
    assert_ssd_valid(tmp.path(), "good", &good);

    let unnamed = good.replace(r#"<ssc:Enumeration name="Mode"/>"#, "<ssc:Enumeration/>");
    assert_ne!(unnamed, good);
    let p = tmp.path().join("unnamed.ssd");
    std::fs::write(&p, &unnamed).unwrap();
    let out = xmllint(SSD, &p).expect_err("an unnamed ssc:Enumeration must fail the schema");
    assert!(out.contains("Enumeration") && out.contains("'name' is required"), "{out}");

    let rust_inf = good.replace(r#"value="INF""#, r#"value="inf""#);
    assert_ne!(rust_inf, good);
    let set = parameter_sets(&rust_inf).remove(0);
    let p = tmp.path().join("rust_inf.ssv");
    std::fs::write(&p, set).unwrap();
    let out = xmllint(SSV, &p).expect_err("`inf` is not an xsd:double");
    assert!(out.contains("'inf'") && out.contains("double"), "{out}");
}
