//! The co-simulation core on this workspace's own FMUs (packaged by the test with `harness
//! package` into the test's target tmp dir): the paper's closed loop against the same loop on the
//! pure models, the SSP round trip, a GUID mismatch, and `harness simulate` against fmpy (from the
//! .venv that scripts/setup.sh creates).
mod common;
mod hil_support;

use std::path::{Path, PathBuf};

use harness::cosim::native::{ModelController, ModelPlant, Reference};
use harness::cosim::{Component, Connection, End, Experiment, RunSpec, Scheme, System};
use harness::fmu::{Fmu, LoadOptions};
use harness::record::{Columns, RecordSpec, Recording};
use harness::ssp::{describe, write_ssp, SspPackage, WriteComponent};

/// Package the FMUs once per test binary.
fn fmu_dir() -> &'static Path {
    hil_support::fresh_fmus("harness-real-fmus")
}

fn load(name: &str, tmp: &Path) -> Fmu {
    let o = LoadOptions { temp_parent: Some(tmp.to_path_buf()), ..Default::default() };
    Fmu::load(fmu_dir().join(format!("{name}.fmu")), &o).unwrap()
}

fn closed_loop(tmp: &Path) -> (Vec<WriteComponent>, Vec<Connection>) {
    let comp = |name: &str, fmu: &str| WriteComponent { name: name.into(), fmu: load(fmu, tmp), parameters: vec![] };
    // Gauss-Seidel in declaration order (nothing has feedthrough): the controller samples x(t_k)
    // and x_ref(t_k), the plant gets u_k over the same step, the trajectory goes last.
    let comps = vec![
        comp("controller", "StageController"),
        comp("plant", "PiezoStage"),
        comp("trajectory", "TrajectoryGenerator"),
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
        components: comps.iter().map(|c| Component::fmu(&c.name, c.fmu.clone(), c.parameters.clone())).collect(),
        connections: conns.to_vec(),
    }
}

fn simulate(sys: System, exp: &Experiment, cols: Columns, scheme: Scheme) -> (Recording, Vec<String>) {
    let mut spec = RunSpec::new(*exp, RecordSpec::in_memory(cols));
    spec.scheme = scheme;
    let r = harness::cosim::run(sys, &spec).unwrap();
    assert_eq!(r.end, End::Completed);
    (r.record.recording.unwrap(), r.order)
}

fn cols(list: &[(&str, &str)]) -> Columns {
    Columns::List(list.iter().map(|(c, v)| (format!("{c}.{v}"), (c.to_string(), v.to_string()))).collect())
}

#[test]
fn paper_closed_loop_through_the_fmus_equals_the_model_loop_and_tracks() {
    let tmp = tempfile::tempdir().unwrap();
    let (comps, conns) = closed_loop(tmp.path());
    let ts = 1e-4;
    let exp = Experiment::new(0.0, 1.0, ts);
    let list = [("trajectory", "x_ref"), ("plant", "x"), ("controller", "u"), ("controller", "e")];
    let (rec, order) = simulate(system(&comps, &conns), &exp, cols(&list), Scheme::GaussSeidel);
    assert_eq!(order, ["controller", "plant", "trajectory"]);
    assert_eq!(rec.len(), 10_001);

    // The same loop on the pure models (no FMI): bit for bit.
    let model = System {
        components: vec![
            Component::native(
                "controller",
                Box::new(ModelController::new(piezo_models::control::Controller::new(Default::default(), ts).unwrap())),
            ),
            Component::native(
                "plant",
                Box::new(ModelPlant::new(piezo_models::plant::Plant::new(Default::default()).unwrap())),
            ),
            Component::native(
                "trajectory",
                Box::new(Reference::new(piezo_models::trajectory::Trajectory::paper_sine(1.0))),
            ),
        ],
        connections: conns.clone(),
    };
    let (direct, _) = simulate(model, &exp, cols(&list), Scheme::GaussSeidel);
    assert_eq!(rec, direct, "the FMUs through the core compute what the models compute");

    let (xr, x, u) =
        (rec.column("trajectory.x_ref").unwrap(), rec.column("plant.x").unwrap(), rec.column("controller.u").unwrap());
    // The reference spans 0..36 µm (RMS about 12.7 µm about its mean): an open or miswired loop
    // errs by that much. Closed, on the ideal nominal stage, FOSMC's error is the reaching law's
    // balance point against the ZOH rate deficit through the surface's inverse
    // (hil_support::fosmc_tracking_prediction, within 10 % of the runs); the 1.5 covers what that
    // figure leaves out, so twice the error fails. The window 0.1..1 s leaves out the start from
    // rest, where dx_d and so sigma are small: its RMS is a little above the whole period's.
    let (_, predicted) = hil_support::fosmc_tracking_prediction(ts, 1.0);
    let err: Vec<f64> = xr.iter().zip(&x).skip(1000).map(|(r, y)| r - y).collect();
    let rms = (err.iter().map(|e| e * e).sum::<f64>() / err.len() as f64).sqrt();
    println!("closed loop RMS error {rms:.5} µm (predicted {predicted:.5} µm)");
    assert!(rms < 1.5 * predicted, "RMS error {rms} µm, predicted {predicted} µm");
    assert!(rms > 0.25 * predicted, "RMS error {rms} µm: far below what the sampled loop can do");
    assert!(u.iter().all(|v| (0.0..=10.0).contains(v)), "u stays in its 0-10 V range");
}

#[test]
fn ssp_round_trip_with_the_real_fmus() {
    let tmp = tempfile::tempdir().unwrap();
    let (mut comps, mut conns) = closed_loop(tmp.path());
    comps[0].parameters.push(("algorithm".into(), harness::fmu::Value::Integer(3)));
    conns[3] = conns[3].clone().delayed(1);
    let exp = Experiment::new(0.0, 0.05, 1e-4);
    let ssd = describe("closed_loop", &comps, &conns, &exp, Scheme::GaussSeidel).unwrap();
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
    assert_eq!(pkg.ssd.connections[3].delay, 1, "the delay travels in the harness annotation");
    let a =
        simulate(pkg.system(&o).unwrap(), &pkg.experiment().unwrap(), Columns::InputsAndOutputs, Scheme::GaussSeidel).0;
    let b = simulate(system(&comps, &conns), &exp, Columns::InputsAndOutputs, Scheme::GaussSeidel).0;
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

#[test]
fn simulate_agrees_with_fmpy_to_1e_9() {
    let tmp = tempfile::tempdir().unwrap();
    for (name, starts) in common::SIMULATE_CASES {
        let fmu = fmu_dir().join(format!("{name}.fmu"));
        let (a, b) = common::simulate_with_harness_and_fmpy(&fmu, tmp.path(), "2.0", ("0.05", "1e-4"), starts);
        assert_eq!(a.len(), 501, "{name}: t0 and 500 steps");
        for col in std::iter::once("time".to_string()).chain(a.columns().iter().map(|c| c.name.clone())) {
            let (x, y) = (a.column(&col).unwrap(), b.column(&col).unwrap());
            let scale = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let worst = x.iter().zip(&y).fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
            assert!(
                worst <= 1e-9 * scale.max(1e-300),
                "{name}.{col}: max difference {worst} against max |value| {scale}"
            );
        }
    }
}
