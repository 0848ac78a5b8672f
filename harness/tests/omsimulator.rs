//! OMSimulator's result is reproduced: `harness run` of the `.ssp` in
//! `harness/tests/fixtures/omsimulator/` (exported by the harness, run by OMSimulator 3.0.0, its
//! README says how) gives OMSimulator's trace, every input and output of every component in every
//! row, to 1e-9 relative. The file has OMSimulator's fixed-step master annotation and no harness
//! annotation, so the harness runs it as OMSimulator does: Jacobi, accumulated time, a last step
//! clipped to the stop time.
use std::io::Read;
use std::path::{Path, PathBuf};

fn fixture_dir() -> PathBuf {
    let d = std::env::var_os("HARNESS_OMS_FIXTURE")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/omsimulator"));
    assert!(
        d.join("closed_loop.ssp").is_file() && d.join("closed_loop_oms.csv.gz").is_file(),
        "the OMSimulator fixture is missing at {} (set HARNESS_OMS_FIXTURE to its directory)",
        d.display()
    );
    d
}

/// (header, rows) of OMSimulator's CSV: `closed_loop.root.<component>.<variable>` columns.
fn read_oms(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut text = String::new();
    flate2::read::GzDecoder::new(std::fs::File::open(path).unwrap()).read_to_string(&mut text).unwrap();
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap()
        .split(',')
        .map(|h| h.trim().trim_start_matches("closed_loop.root.").to_string())
        .collect();
    let rows = lines.map(|l| l.split(',').map(|v| v.trim().parse::<f64>().unwrap()).collect()).collect();
    (header, rows)
}

#[test]
fn harness_run_of_the_ssp_reproduces_omsimulator_to_1e_9() {
    let dir = fixture_dir();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("oms");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_harness"))
        .arg("run")
        .arg(dir.join("closed_loop.ssp"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("jacobi, accumulate grid"), "{stdout}");

    let (oh, orows) = read_oms(&dir.join("closed_loop_oms.csv.gz"));
    let ours = harness::record::read_table(&out.join("trace.csv")).unwrap();
    // The same columns (every input and output of the three components), the same rows: t = 0,
    // then 20000 steps of 1e-4 s accumulated, which stop 2e-13 s short of 2 s, then a last
    // step to exactly 2 s.
    let mut a = oh.clone();
    let mut b = ours.names.clone();
    a.sort();
    b.sort();
    assert_eq!(a, b);
    assert_eq!(orows.len(), 20_002);
    assert_eq!(ours.rows(), orows.len());
    let w = ours.names.len();
    let mut worst = (0.0f64, String::new());
    for (j, name) in oh.iter().enumerate() {
        let k = ours.names.iter().position(|n| n == name).unwrap();
        for (i, row) in orows.iter().enumerate() {
            let (x, y) = (row[j], ours.data[i * w + k]);
            // OMSimulator writes 11 significant digits: its rounding is 5e-12 relative.
            let rel = if x == y { 0.0 } else { (x - y).abs() / x.abs().max(y.abs()) };
            if rel > worst.0 {
                worst = (rel, format!("{name} row {i}: OMSimulator {x:e}, harness {y:e}"));
            }
        }
    }
    println!("largest relative difference to OMSimulator: {:.3e} ({})", worst.0, worst.1);
    assert!(worst.0 <= 1e-9, "{}", worst.1);
    // And the loop it ran: the tracking error the fixture's README states, 0.18772690587 µm RMS of
    // x_ref - plant.x over the rows t = 1 .. 1.9999 s, to its 11 digits.
    let col = |n: &str| ours.column(n).unwrap();
    let (xr, x) = (col("trajectory.x_ref"), col("plant.x"));
    let e2: f64 = (10_000..20_000).map(|i| (xr[i] - x[i]).powi(2)).sum();
    let rms = (e2 / 10_000.0).sqrt();
    assert!((rms / 0.18772690587 - 1.0).abs() < 1e-10, "RMS {rms}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["scheme"], "jacobi");
    assert_eq!(m["time_grid"], "accumulate");
}
