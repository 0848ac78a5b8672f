//! The master on this workspace's own FMUs (packaged by the test with `harness package --debug`
//! into the test's target tmp dir): the paper's closed loop, the SSP round trip and a GUID
//! mismatch.
mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use harness::fmu::{Fmu, LoadOptions};
use harness::master::{simulate, Component, Connection, Experiment, Master, System};
use harness::ssp::{describe, write_ssp, SspPackage, WriteComponent};

/// Package the FMUs once per test binary.
fn fmu_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("harness-real-fmus");
        let args = harness::cli::package::Args { out_dir: Some(out.clone()), debug: true, ..Default::default() };
        harness::cli::package::package(&args).expect("harness package builds the FMUs");
        out
    })
}

fn load(name: &str, tmp: &Path) -> Fmu {
    let o = LoadOptions { temp_parent: Some(tmp.to_path_buf()), ..Default::default() };
    Fmu::load(fmu_dir().join(format!("{name}.fmu")), &o).unwrap()
}

fn closed_loop(tmp: &Path) -> (Vec<WriteComponent>, Vec<Connection>) {
    let comp = |name: &str, fmu: &str| WriteComponent { name: name.into(), fmu: load(fmu, tmp), parameters: vec![] };
    // Declared plant first: the trajectory must still run first (its outputs feed the
    // controller); controller and plant both declare dependencies="", so their order is the
    // declaration order of the two (controller before plant here).
    let comps = vec![
        comp("trajectory", "TrajectoryGenerator"),
        comp("controller", "StageController"),
        comp("plant", "PiezoStage"),
    ];
    let conns = vec![
        Connection::new("plant", "x", "controller", "x_meas"),
        Connection::new("trajectory", "x_ref", "controller", "x_ref"),
        Connection::new("trajectory", "dx_ref", "controller", "dx_ref"),
        Connection::new("controller", "u", "plant", "u"),
    ];
    (comps, conns)
}

fn system(comps: &[WriteComponent], conns: &[Connection]) -> System {
    System {
        components: comps
            .iter()
            .map(|c| Component { name: c.name.clone(), fmu: c.fmu.clone(), start_values: c.parameters.clone() })
            .collect(),
        connections: conns.to_vec(),
    }
}

#[test]
fn paper_closed_loop_tracks_the_reference() {
    let tmp = tempfile::tempdir().unwrap();
    let (comps, conns) = closed_loop(tmp.path());
    let sys = system(&comps, &conns);
    let rec_vars: Vec<(String, String)> =
        [("trajectory", "x_ref"), ("plant", "x"), ("controller", "u"), ("controller", "e")]
            .iter()
            .map(|(c, v)| (c.to_string(), v.to_string()))
            .collect();
    let mut m = Master::new(&sys, &rec_vars).unwrap();
    assert_eq!(m.order(), ["trajectory", "controller", "plant"]);
    let (rec, _) = m.run(&Experiment::new(0.0, 1.0, 1e-4)).unwrap();
    drop(m);
    let (xr, x, u) = (rec.column("trajectory.x_ref").unwrap(), rec.column("plant.x").unwrap(), rec.column("controller.u").unwrap());
    assert_eq!(rec.len(), 10_001);
    // The reference spans 0..36 µm (RMS about 12.7 µm about its mean): an open or miswired loop
    // errs by that much. Closed, the error stays below 0.1 µm (measured 0.006 µm with the
    // nominal, noise-free defaults; 0.1 µm leaves room for sensor noise of a few nm).
    let err: Vec<f64> = xr.iter().zip(&x).skip(1000).map(|(r, y)| r - y).collect();
    let rms = (err.iter().map(|e| e * e).sum::<f64>() / err.len() as f64).sqrt();
    let ref_rms = {
        let mean = xr.iter().sum::<f64>() / xr.len() as f64;
        (xr.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / xr.len() as f64).sqrt()
    };
    println!("closed loop RMS error {rms:.4} µm (reference RMS {ref_rms:.2} µm)");
    assert!(ref_rms > 12.0);
    assert!(rms < 0.1, "RMS error {rms} µm (reference RMS {ref_rms} µm)");
    assert!(u.iter().all(|v| (0.0..=10.0).contains(v)), "u stays in its 0-10 V range");
}

#[test]
fn ssp_round_trip_with_the_real_fmus() {
    let tmp = tempfile::tempdir().unwrap();
    let (mut comps, conns) = closed_loop(tmp.path());
    comps[1].parameters.push(("algorithm".into(), harness::fmu::Value::Integer(3)));
    let exp = Experiment::new(0.0, 0.05, 1e-4);
    let ssd = describe("closed_loop", &comps, &conns, &exp).unwrap();
    let ssp = tmp.path().join("closed_loop.ssp");
    let files: Vec<(String, PathBuf)> = comps
        .iter()
        .map(|c| (format!("resources/{}.fmu", c.fmu.model_identifier()), c.fmu.path().to_path_buf()))
        .collect();
    let refs: Vec<(&str, &Path)> = files.iter().map(|(s, p)| (s.as_str(), p.as_path())).collect();
    write_ssp(&ssp, &ssd, &refs).unwrap();
    let unpack = tmp.path().join("unpack");
    std::fs::create_dir(&unpack).unwrap();
    let o = LoadOptions { temp_parent: Some(unpack.clone()), ..Default::default() };
    let pkg = SspPackage::open(&ssp, &o).unwrap();
    assert_eq!(pkg.ssd, ssd);
    let a = simulate(&pkg.system(&o).unwrap(), &pkg.experiment().unwrap(), &[]).unwrap().0;
    let b = simulate(&system(&comps, &conns), &exp, &[]).unwrap().0;
    assert_eq!(a, b);
    assert!(a.len() == 501 && a.columns().len() > 6);
    drop(pkg);
    assert!(common::list_dir(&unpack).is_empty());
}

#[test]
fn a_guid_mismatch_in_a_real_fmu_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let src = fmu_dir().join("PiezoStage.fmu");
    let mut z = zip::ZipArchive::new(std::fs::File::open(&src).unwrap()).unwrap();
    let mut entries = Vec::new();
    for i in 0..z.len() {
        let mut f = z.by_index(i).unwrap();
        if f.is_dir() {
            continue;
        }
        let mut data = Vec::new();
        std::io::Read::read_to_end(&mut f, &mut data).unwrap();
        if f.name() == "modelDescription.xml" {
            let xml = String::from_utf8(data).unwrap();
            let start = xml.find("guid=\"").unwrap() + 6;
            let end = start + xml[start..].find('"').unwrap();
            data = format!("{}{{00000000-0000-0000-0000-000000000000}}{}", &xml[..start], &xml[end..]).into_bytes();
        }
        entries.push((f.name().to_owned(), data));
    }
    let bad = tmp.path().join("BadGuid.fmu");
    let e: Vec<common::Entry<'_>> = entries.iter().map(|(n, d)| common::Entry::File(n, d.clone())).collect();
    common::write_zip(&bad, &e);
    let unpack = tmp.path().join("unpack");
    std::fs::create_dir(&unpack).unwrap();
    let fmu = Fmu::load(&bad, &LoadOptions { temp_parent: Some(unpack.clone()), ..Default::default() }).unwrap();
    let err = fmu.instantiate("plant").unwrap_err().to_string();
    assert!(err.contains("BadGuid.fmu") && err.contains("fmi2Instantiate returned NULL"), "{err}");
    drop(fmu);
    assert!(common::list_dir(&unpack).is_empty());
}
