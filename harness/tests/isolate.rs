//! `--isolate`: every FMU instance in a child process. Hostile FMUs (an abort in an ELF
//! constructor, in fmi2Instantiate, a segfault, an abort and a hang in fmi2DoStep) get their
//! message, a non-zero exit, the rows recorded before the failure (complete CSV) and no litter;
//! without `--isolate` a crash while loading is named too. A well-behaved FMU gives the same bytes
//! isolated and in process.
mod common;

use std::path::Path;
use std::process::Command;

use common::*;

fn harness() -> Command {
    Command::new(env!("CARGO_BIN_EXE_harness"))
}

/// Mailboxes of the process `pid` left in /dev/shm.
fn mailboxes_of(pid: u32) -> Vec<String> {
    let prefix = format!("harness-fmu-host-{pid}-");
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default()
}

struct Run {
    code: Option<i32>,
    stderr: String,
    pid: u32,
}

fn simulate(fmu: &Path, out: &Path, tmp: &Path, extra: &[&str]) -> Run {
    let child = harness()
        .arg("simulate")
        .arg(fmu)
        .args(["--stop-time", "1", "--step", "0.1", "--output"])
        .arg(out)
        .arg("--temp-dir")
        .arg(tmp)
        .args(extra)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let o = child.wait_with_output().unwrap();
    Run { code: o.status.code(), stderr: String::from_utf8_lossy(&o.stderr).into_owned(), pid }
}

struct Case {
    name: &'static str,
    define: &'static str,
    message: &'static str,
    /// Rows the CSV keeps (None: the run never started, no file).
    rows: Option<usize>,
    extra: &'static [&'static str],
}

#[test]
fn hostile_fmus_are_named_and_the_master_survives() {
    let e = tempfile::tempdir().unwrap();
    let root = e.path();
    let cases = [
        Case {
            name: "Ctor",
            define: "ABORT_IN_CONSTRUCTOR",
            message: "FMU 'Ctor' (instance 'Ctor') crashed while loading its binary and in fmi2Instantiate (SIGABRT)",
            rows: None,
            extra: &[],
        },
        Case {
            name: "Inst",
            define: "ABORT_IN_INSTANTIATE",
            message: "FMU 'Inst' (instance 'Inst') crashed while loading its binary and in fmi2Instantiate (SIGABRT)",
            rows: None,
            extra: &[],
        },
        Case {
            name: "Segv",
            define: "CRASH_AT_STEP=2",
            // The test FMU counts its steps from 1: step 2 is the one from t = 0.1.
            message: "FMU 'Segv' (instance 'Segv') crashed in fmi2DoStep at t = 0.1 s (SIGSEGV)",
            rows: Some(2),
            extra: &[],
        },
        Case {
            name: "Abrt",
            define: "ABORT_AT_STEP=3",
            message: "FMU 'Abrt' (instance 'Abrt') crashed in fmi2DoStep at t = 0.2 s (SIGABRT)",
            rows: Some(3),
            extra: &[],
        },
        Case {
            name: "Hang",
            define: "HANG_AT_STEP=2",
            // 3 s: the other calls take milliseconds, even on a loaded machine, so only the hang
            // reaches it.
            message: "FMU 'Hang' (instance 'Hang') hung in fmi2DoStep at t = 0.1 s: no return within 3 s",
            rows: Some(2),
            extra: &["--call-timeout", "3"],
        },
    ];
    for c in cases {
        let fmu = build_test_fmu(root, c.name, &[c.define]);
        let tmp = root.join(format!("tmp-{}", c.name));
        std::fs::create_dir(&tmp).unwrap();
        let out = root.join(format!("{}.csv", c.name));
        let mut extra = vec!["--isolate"];
        extra.extend_from_slice(c.extra);
        let r = simulate(&fmu, &out, &tmp, &extra);
        assert!(r.code.is_some_and(|c| c != 0), "{}: exit {:?}: {}", c.name, r.code, r.stderr);
        assert!(r.stderr.contains(c.message), "{}: stderr: {}", c.name, r.stderr);
        match c.rows {
            None => assert!(!out.exists(), "{}: no run, no result file", c.name),
            Some(n) => {
                // A complete CSV of every communication point before the failed step.
                let rec = harness::record::Recording::read_csv(&out).unwrap();
                assert_eq!(rec.len(), n, "{}", c.name);
                assert_eq!(*rec.time().last().unwrap(), (n - 1) as f64 * 0.1, "{}", c.name);
                assert!(r.stderr.contains(&format!("kept {n} complete rows")), "{}: {}", c.name, r.stderr);
            }
        }
        assert!(list_dir(&tmp).is_empty(), "{}: litter {:?}", c.name, list_dir(&tmp));
        assert!(mailboxes_of(r.pid).is_empty(), "{}: mailboxes left {:?}", c.name, mailboxes_of(r.pid));
        let partial: Vec<String> = list_dir(root).into_iter().filter(|f| f.contains(".partial-")).collect();
        assert!(partial.is_empty(), "{}: partial files {partial:?}", c.name);
    }
}

#[test]
fn without_isolation_a_crash_while_loading_is_named() {
    let e = tempfile::tempdir().unwrap();
    let fmu = build_test_fmu(e.path(), "Ctor", &["ABORT_IN_CONSTRUCTOR"]);
    let tmp = e.path().join("tmp");
    std::fs::create_dir(&tmp).unwrap();
    let r = simulate(&fmu, &e.path().join("o.csv"), &tmp, &[]);
    assert_ne!(r.code, Some(0));
    assert!(
        r.stderr.contains(
            "FMU 'Ctor' (loading binaries/linux64/Ctor.so) crashed in dlopen (loading the FMU's binary) (SIGABRT)"
        ),
        "stderr: {}",
        r.stderr
    );
    let fmu = build_test_fmu(e.path(), "Inst", &["ABORT_IN_INSTANTIATE"]);
    let r = simulate(&fmu, &e.path().join("o.csv"), &tmp, &[]);
    assert!(r.stderr.contains("FMU 'Inst' (instance 'Inst') crashed in fmi2Instantiate (SIGABRT)"), "{}", r.stderr);
}

#[test]
fn a_well_behaved_fmu_gives_the_same_bytes_isolated_and_in_process() {
    let e = tempfile::tempdir().unwrap();
    let fmu = build_test_fmu(e.path(), "Good", &[]);
    let tmp = e.path().join("tmp");
    std::fs::create_dir(&tmp).unwrap();
    let (a, b) = (e.path().join("a.csv"), e.path().join("b.csv"));
    let args = ["--start", "u=2", "--start", "k=0.5", "--start", "offset=7"];
    let ra = simulate(&fmu, &a, &tmp, &args);
    let mut iso = args.to_vec();
    iso.push("--isolate");
    let rb = simulate(&fmu, &b, &tmp, &iso);
    assert_eq!((ra.code, rb.code), (Some(0), Some(0)), "{} / {}", ra.stderr, rb.stderr);
    let (x, y) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert!(x.len() > 100);
    assert_eq!(x, y);
    assert!(list_dir(&tmp).is_empty());
}

/// The instances of a run share one host process (so that master and host keep a core each); a
/// crash is named by the instance and call in flight, and every other instance of that host then
/// fails at once with the same message; nothing is left behind.
#[test]
fn the_instances_of_a_run_share_one_host_and_a_crash_names_the_call_in_flight() {
    use harness::fmu::host::{HostGroup, HostIo, HostedInstance};
    use harness::fmu::{Fmu, Isolation, LoadOptions};
    let e = tempfile::tempdir().unwrap();
    let tmp = e.path().join("tmp");
    std::fs::create_dir(&tmp).unwrap();
    let opts = LoadOptions {
        temp_parent: Some(tmp.clone()),
        isolate: Some(Isolation {
            call_timeout: std::time::Duration::from_secs(10),
            exe: env!("CARGO_BIN_EXE_harness").into(),
        }),
        ..Default::default()
    };
    let good = Fmu::load(build_test_fmu(e.path(), "Good", &[]), &opts).unwrap();
    let segv = Fmu::load(build_test_fmu(e.path(), "Segv", &["CRASH_AT_STEP=2"]), &opts).unwrap();
    let mut group = HostGroup::default();
    let mut a = HostedInstance::spawn(&good, "a", &mut group).unwrap();
    let mut b = HostedInstance::spawn(&segv, "b", &mut group).unwrap();
    assert_eq!(a.host_pid(), b.host_pid(), "one host for the run");
    let other = HostedInstance::spawn(&good, "c", &mut HostGroup::default()).unwrap();
    assert_ne!(other.host_pid(), a.host_pid(), "another run, another host");
    drop(other);
    // y (vr 3) of each, after a step with u (vr 0) = 1.
    let io = HostIo { in_real: vec![0], out_real: vec![3], ..Default::default() };
    for h in [&mut a, &mut b] {
        h.setup_experiment(None, 0.0).unwrap();
        h.enter_initialization_mode().unwrap();
        h.exit_initialization_mode().unwrap();
        h.configure(io.clone()).unwrap();
    }
    let mut y = [0.0];
    for h in [&mut a, &mut b] {
        h.stage_inputs(&[1.0], &[], &[]);
        h.step(0.0, 0.1).unwrap();
        h.read_outputs(&mut y, &mut [], &mut []).unwrap();
        assert!(y[0].is_finite());
    }
    a.stage_inputs(&[1.0], &[], &[]);
    a.step(0.1, 0.1).unwrap();
    b.stage_inputs(&[1.0], &[], &[]);
    let m = b.step(0.1, 0.1).unwrap_err().message;
    assert_eq!(m, "FMU 'Segv' (instance 'b') crashed in fmi2DoStep at t = 0.1 s (SIGSEGV)");
    a.stage_inputs(&[1.0], &[], &[]);
    let m = a.step(0.2, 0.1).unwrap_err().message;
    assert_eq!(m, "not called: FMU 'Segv' (instance 'b') crashed in fmi2DoStep at t = 0.1 s (SIGSEGV)");
    let pid = std::process::id();
    drop((a, b, group, good, segv));
    assert!(list_dir(&tmp).is_empty(), "litter {:?}", list_dir(&tmp));
    assert!(mailboxes_of(pid).is_empty(), "mailboxes left {:?}", mailboxes_of(pid));
}
