//! `harness robust` and `harness merge` stream a study: their peak memory does not grow with the
//! sample count. A test binary of its own: a child's `ru_maxrss` includes the memory of the process
//! that spawned it, at the spawn (the exec replaces an address space that was the parent's), so the
//! parent must stay small and the same for every child measured.
mod hil_support;

use std::path::{Path, PathBuf};

/// Run the harness binary; its exit status and its own peak RSS (kB, from wait4).
#[allow(clippy::zombie_processes)] // reaped by wait4, which also gives its rusage
fn run_measured(args: &[&std::ffi::OsStr]) -> (bool, i64) {
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_harness"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // SAFETY: rusage is plain integers, for which all zeros is a value.
    let (mut status, mut usage) = (0, unsafe { std::mem::zeroed::<libc::rusage>() });
    // SAFETY: a child of this process, waited for once (std's Child is dropped unwaited).
    let pid = unsafe { libc::wait4(child.id() as i32, &mut status, 0, &mut usage) };
    assert_eq!(pid, child.id() as i32);
    (libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0, usage.ru_maxrss)
}

#[test]
fn a_study_and_its_merge_take_the_same_memory_at_any_sample_count() {
    let tmp = tempfile::tempdir().unwrap();
    // 1 ms runs (10 steps): 10^5 samples in seconds.
    let d = hil_support::fresh_fmus("harness-study-memory-fmus");
    let sp = tmp.path().join("tiny.toml");
    let text = format!(
        "duration = 0.001\n[fmu]\nplant = {:?}\ncontroller = {:?}\n[reference]\nkind = \"sine\"\nfrequency_hz = 50.0\n",
        d.join("PiezoStage.fmu").display().to_string(),
        d.join("StageController.fmu").display().to_string()
    );
    std::fs::write(&sp, text).unwrap();
    let study = |n: u64, shard: Option<&str>, out: &Path| {
        let n = n.to_string();
        let words = ["robust", "--spread", "a1=20%", "--samples", &n, "--jobs", "2", "--out"];
        let mut a: Vec<&std::ffi::OsStr> = words.iter().map(std::ffi::OsStr::new).collect();
        a.push(out.as_os_str());
        a.push(sp.as_os_str());
        if let Some(k) = shard {
            a.extend([std::ffi::OsStr::new("--shard"), std::ffi::OsStr::new(k)]);
        }
        let (ok, rss) = run_measured(&a);
        assert!(ok, "robust {n} {shard:?}");
        rss
    };
    let small = study(1000, None, &tmp.path().join("small"));
    let big: Vec<PathBuf> = (0..2).map(|k| tmp.path().join(format!("big{k}"))).collect();
    let rss: Vec<i64> = big.iter().enumerate().map(|(k, d)| study(100_000, Some(&format!("{k}/2")), d)).collect();
    let merged = tmp.path().join("merged");
    let (ok, merge_rss) = run_measured(&[
        std::ffi::OsStr::new("merge"),
        big[0].as_os_str(),
        big[1].as_os_str(),
        std::ffi::OsStr::new("--out"),
        merged.as_os_str(),
    ]);
    assert!(ok);
    let (spec, rows) = harness::experiment::study::read_study(&merged).unwrap();
    assert_eq!((spec.samples, rows.len()), (100_000, 100_000));
    assert!(rows.windows(2).all(|w| w[0].sample + 1 == w[1].sample));
    // Rows held in memory cost about 300 bytes each (the in-memory study peaked 15 MB above the
    // small one for a shard of 50 000, and its merge 32 MB). Streamed, a shard or the merge peaks
    // within 1 MB of the 1 000-sample study (a chunk of rows, the histograms); 4 MB allows allocator
    // noise and is still a quarter of what holding a shard's rows takes.
    for (what, r) in [("shard 0/2", rss[0]), ("shard 1/2", rss[1]), ("merge", merge_rss)] {
        assert!(r < small + 4000, "{what}: {r} kB peak against {small} kB for 1 000 samples");
    }
}
