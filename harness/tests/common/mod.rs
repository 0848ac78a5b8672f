//! Test support: third-party-like FMUs compiled from C by the tests, and zip archives built
//! entry by entry (hostile ones included).
#![allow(dead_code)]
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

pub const GUID: &str = "{harness-test-fmu}";

/// The modelDescription.xml of test_fmu.c.
pub fn test_model_description(model_identifier: &str, guid: &str) -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{mi}" guid="{guid}" generationTool="harness tests" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{mi}" canHandleVariableCommunicationStepSize="true" canGetAndSetFMUstate="true"/>
  <TypeDefinitions>
    <SimpleType name="Mode"><Enumeration><Item name="integrate" value="1"/><Item name="hold" value="2"/></Enumeration></SimpleType>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.01"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="1" causality="parameter" variability="fixed" initial="exact"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="x0" valueReference="2" causality="parameter" variability="fixed" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="3" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="ku" valueReference="4" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="count" valueReference="5" causality="output" variability="discrete" initial="calculated"><Integer/></ScalarVariable>
    <ScalarVariable name="positive" valueReference="6" causality="output" variability="discrete" initial="calculated"><Boolean/></ScalarVariable>
    <ScalarVariable name="enable" valueReference="7" causality="input" variability="discrete"><Boolean start="true"/></ScalarVariable>
    <ScalarVariable name="mode" valueReference="8" causality="parameter" variability="fixed" initial="exact"><Enumeration declaredType="Mode" start="1"/></ScalarVariable>
    <ScalarVariable name="offset" valueReference="9" causality="parameter" variability="fixed" initial="exact"><Integer start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies="1"/>
      <Unknown index="6" dependencies=""/>
      <Unknown index="7" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="4" dependencies="3"/>
      <Unknown index="5" dependencies="1 2"/>
      <Unknown index="6" dependencies="10"/>
      <Unknown index="7" dependencies="3"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"#,
        mi = model_identifier,
        guid = guid
    )
}

/// Compile test_fmu.c with the given `-D` defines into a shared library.
pub fn compile_test_library(out: &Path, defines: &[&str]) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/common/test_fmu.c");
    let mut cmd = Command::new("gcc");
    cmd.args(["-shared", "-fPIC", "-O1", "-Wall", "-o"]).arg(out).arg(&src);
    cmd.arg(format!("-I{}", src.parent().unwrap().display()));
    for d in defines {
        cmd.arg(format!("-D{d}"));
    }
    cmd.arg("-lm");
    let status = cmd.status().expect("gcc runs (the machine has gcc)");
    assert!(status.success(), "gcc failed for {defines:?}");
    out.to_path_buf()
}

/// A zip entry for `write_zip`.
pub enum Entry<'a> {
    File(&'a str, Vec<u8>),
    Dir(&'a str),
    Symlink(&'a str, &'a str),
}

pub fn write_zip(path: &Path, entries: &[Entry<'_>]) {
    let f = std::fs::File::create(path).unwrap();
    let mut z = zip::ZipWriter::new(f);
    let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    for e in entries {
        match e {
            Entry::File(name, data) => {
                z.start_file(*name, opts).unwrap();
                z.write_all(data).unwrap();
            }
            Entry::Dir(name) => z.add_directory(*name, opts).unwrap(),
            Entry::Symlink(name, target) => z.add_symlink(*name, *target, opts).unwrap(),
        }
    }
    z.finish().unwrap();
}

/// Build a test FMU (`<dir>/<name>.fmu`) from test_fmu.c with the given defines.
pub fn build_test_fmu(dir: &Path, model_identifier: &str, defines: &[&str]) -> PathBuf {
    let lib = compile_test_library(&dir.join(format!("{model_identifier}.so")), defines);
    let so = std::fs::read(&lib).unwrap();
    let fmu = dir.join(format!("{model_identifier}.fmu"));
    let md = test_model_description(model_identifier, GUID);
    let bin = format!("binaries/linux64/{model_identifier}.so");
    write_zip(
        &fmu,
        &[
            Entry::File("modelDescription.xml", md.into_bytes()),
            Entry::Dir("binaries/"),
            Entry::Dir("binaries/linux64/"),
            Entry::File(&bin, so),
            Entry::File("resources/readme.txt", b"test resource".to_vec()),
        ],
    );
    fmu
}

/// Entries of the system temp dir / a directory (to check nothing is left behind).
pub fn list_dir(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

pub const GUID3: &str = "{harness-test-fmu3}";

/// The modelDescription.xml of test_fmu3.c.
pub fn test_model_description3(model_identifier: &str) -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="{model_identifier}" instantiationToken="{GUID3}">
  <CoSimulation modelIdentifier="{model_identifier}" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="u" valueReference="1" causality="input" start="1"/>
    <Float64 name="y" valueReference="2" causality="output" initial="calculated"/>
    <Boolean name="positive" valueReference="4" causality="output" initial="calculated"/>
    <Int32 name="behaviour" valueReference="5" causality="parameter" variability="fixed" start="0"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2"/>
    <Output valueReference="4"/>
  </ModelStructure>
</fmiModelDescription>
"#
    )
}

/// Build an FMI 3.0 test FMU (`<dir>/<name>.fmu`) from test_fmu3.c.
pub fn build_test_fmu3(dir: &Path, model_identifier: &str) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/common/test_fmu3.c");
    let lib = dir.join(format!("{model_identifier}.so"));
    let status = Command::new("gcc")
        .args(["-shared", "-fPIC", "-O1", "-Wall", "-Werror", "-fvisibility=hidden", "-o"])
        .arg(&lib)
        .arg(&src)
        .status()
        .expect("gcc runs (the machine has gcc)");
    assert!(status.success(), "gcc failed for test_fmu3.c");
    let fmu = dir.join(format!("{model_identifier}.fmu"));
    let bin = format!("binaries/x86_64-linux/{model_identifier}.so");
    write_zip(
        &fmu,
        &[
            Entry::File("modelDescription.xml", test_model_description3(model_identifier).into_bytes()),
            Entry::File(&bin, std::fs::read(&lib).unwrap()),
        ],
    );
    fmu
}

/// `harness simulate` and fmpy's `simulate_fmu` on the same FMU, stop time, step and start values
/// (`name=value`): the two recordings (fmpy's written with 17 significant digits, which round-trips every
/// double; its own CSV has 6). fmpy must read the description as `fmi_version`.
pub fn simulate_with_harness_and_fmpy(
    fmu: &Path,
    dir: &Path,
    fmi_version: &str,
    (stop, h): (&str, &str),
    starts: &[&str],
) -> (harness::record::Recording, harness::record::Recording) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let python = root.join(".venv/bin/python");
    assert!(python.is_file(), "{} is missing: run scripts/setup.sh (it installs fmpy)", python.display());
    let script = r#"
import sys, numpy as np
from fmpy import simulate_fmu, read_model_description
fmu, out, version, stop, h = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4]), float(sys.argv[5])
assert read_model_description(fmu).fmiVersion == version, read_model_description(fmu).fmiVersion
starts = dict((kv.split('=')[0], float(kv.split('=')[1])) for kv in sys.argv[6:])
r = simulate_fmu(fmu, fmi_type='CoSimulation', stop_time=stop, output_interval=h, start_values=starts, validate=False)
np.savetxt(out, np.column_stack([r[n] for n in r.dtype.names]).astype(float), delimiter=',',
           header=','.join('"%s"' % n for n in r.dtype.names), comments='', fmt='%.17g')
"#;
    let name = fmu.file_stem().unwrap().to_string_lossy();
    let ours = dir.join(format!("{name}_harness.csv"));
    let theirs = dir.join(format!("{name}_fmpy.csv"));
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_harness"));
    cmd.arg("simulate").arg(fmu).args(["--stop-time", stop, "--step", h, "--output"]).arg(&ours);
    for s in starts {
        cmd.args(["--start", s]);
    }
    let o = cmd.output().unwrap();
    assert!(o.status.success(), "harness simulate {name}: {}", String::from_utf8_lossy(&o.stderr));
    let mut fmpy = Command::new(&python);
    fmpy.args(["-c", script]).arg(fmu).arg(&theirs).args([fmi_version, stop, h]).args(starts);
    let o = fmpy.output().unwrap();
    assert!(o.status.success(), "fmpy on {name}: {}", String::from_utf8_lossy(&o.stderr));
    let read = |p: &Path| harness::record::Recording::read_csv(p).unwrap();
    let (a, b) = (read(&ours), read(&theirs));
    let names = |r: &harness::record::Recording| r.columns().iter().map(|c| c.name.clone()).collect::<Vec<_>>();
    assert_eq!(names(&a), names(&b), "{name}: same columns in the same order");
    assert_eq!(a.len(), b.len(), "{name}: same number of rows");
    (a, b)
}

/// The start values of [`simulate_with_harness_and_fmpy`]'s cases: each of our FMUs, with inputs that move
/// its outputs.
pub const SIMULATE_CASES: [(&str, &[&str]); 3] = [
    ("PiezoStage", &["u=5"]),
    ("StageController", &["x_ref=10", "x_meas=2", "dx_ref=3"]),
    ("TrajectoryGenerator", &[]),
];
