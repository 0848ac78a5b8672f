//! `harness package --params PARAMS.toml`: the packaged FMUs carry the identified values as defaults, in
//! modelDescription.xml and at run time (resources/start_values.txt applied at fmi2Instantiate).
use harness::fmu::{Fmu, LoadOptions, Value};
use std::path::Path;

const PARAMS: &str =
    "[duhem]\na0 = -1500.0\na1 = 5000.0\na2 = 4000.0\nalpha = 0.5\nf = [-1.0, 0.8, 0.01]\ng = [0.3, 0.02]\n";

fn package(dir: &Path, params: &str) -> anyhow::Result<Vec<std::path::PathBuf>> {
    let p = dir.join("PARAMS.toml");
    std::fs::write(&p, params).unwrap();
    harness::cli::package::package(&harness::cli::package::Args {
        params: Some(p),
        out_dir: Some(dir.join("fmu")),
        debug: cfg!(debug_assertions),
        ..Default::default()
    })
}

fn start(fmu: &Fmu, name: &str) -> f64 {
    fmu.variable(name).unwrap().start.map(Value::as_f64).unwrap()
}

#[test]
fn identified_parameters_become_the_fmus_defaults() {
    let tmp = tempfile::tempdir().unwrap();
    package(tmp.path(), PARAMS).unwrap();
    let opts = LoadOptions { temp_parent: Some(tmp.path().to_path_buf()), ..Default::default() };
    for (id, a0_vr_name) in [("PiezoStage", "a0"), ("StageController", "a0")] {
        let fmu = Fmu::load(tmp.path().join("fmu").join(format!("{id}.fmu")), &opts).unwrap();
        assert_eq!(start(&fmu, a0_vr_name), -1500.0, "{id}: a0 start in modelDescription.xml");
        assert_eq!(start(&fmu, "f2"), 0.01, "{id}: f2");
        assert_eq!(start(&fmu, "f3"), 0.0, "{id}: coefficients beyond the given order are zero");
        assert_eq!(start(&fmu, "g1"), 0.02, "{id}: g1");
        // The binary applies the same values at instantiation, without the importer setting them.
        let mut inst = fmu.instantiate("check").unwrap();
        inst.setup_experiment(None, 0.0, None).unwrap();
        inst.enter_initialization_mode().unwrap();
        inst.exit_initialization_mode().unwrap();
        let mut v = [0.0; 2];
        let vrs = [fmu.variable("a0").unwrap().vr, fmu.variable("alpha").unwrap().vr];
        inst.get_real(&vrs, &mut v).unwrap();
        assert_eq!(v, [-1500.0, 0.5], "{id}: values inside the instantiated FMU");
    }
}

#[test]
fn rejected_parameters_fail_packaging_and_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let err = package(tmp.path(), &PARAMS.replace("a1 = 5000.0", "a1 = 0.0")).unwrap_err();
    assert!(format!("{err:#}").contains("a1"), "{err:#}");
    assert!(!tmp.path().join("fmu").exists(), "no FMU is written when the parameters are rejected");
    let err = package(tmp.path(), &PARAMS.replace("alpha", "alfa")).unwrap_err();
    assert!(format!("{err:#}").contains("alfa"), "{err:#}");
}
