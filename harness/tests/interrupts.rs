//! SIGINT and SIGTERM sent to a running `harness` (simulate, run, paper, excite, identify, tune,
//! robust, daq-emulator --soak, bench): it stops at the next step boundary, writes complete files
//! of what was done marked as partial (beside an earlier result, which survives), removes its
//! unpack directories, prints one line saying what was kept and exits 130 / 143. No file under a
//! final name is ever truncated.
//!
//! The signal is sent once the child is provably mid-run (its streamed trace has data on disk, a
//! suite run has finished, the fit has used a second of CPU), never after a fixed sleep; timeouts
//! only keep a broken child from hanging the test.
mod hil_support;
mod work_support;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use harness::record::{read_table, Table};
use work_support::Work;

/// Poll `cond` until it holds; a child that never gets there fails the test after a minute.
fn wait_for(what: &str, child: &mut Child, mut cond: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !cond() {
        if let Some(st) = child.try_wait().unwrap() {
            // Its stderr says why (when it was piped).
            let mut err = String::new();
            if let Some(e) = child.stderr.as_mut() {
                let _ = std::io::Read::read_to_string(e, &mut err);
            }
            panic!("the child exited ({st}) before {what}: {err}");
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn signal(child: &Child, sig: &str) {
    let st = Command::new("kill").arg(format!("-{sig}")).arg(child.id().to_string()).status().unwrap();
    assert!(st.success());
}

/// Send `sig`, wait, and check the exit status is `code`: the command's stderr.
fn stop(child: Child, sig: &str, code: i32) -> String {
    signal(&child, sig);
    let (status, err) = finish(child);
    assert_eq!(status, Some(code), "{err}");
    err
}

fn finish(child: Child) -> (Option<i32>, String) {
    let o = child.wait_with_output().unwrap();
    (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
}

/// A streamed file in `dir` that is being written: `.<name>.partial-*` with data on disk.
fn streaming(dir: &Path, name: &str) -> bool {
    let prefix = format!(".{name}.partial-");
    std::fs::read_dir(dir).is_ok_and(|rd| {
        rd.flatten()
            .any(|e| e.file_name().to_string_lossy().starts_with(&prefix) && e.metadata().is_ok_and(|m| m.len() > 0))
    })
}

/// Entries of `dir` whose names start with a dot (the harness' temporary files and directories).
fn hidden(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect()
}

/// The one line the command printed (besides warnings).
fn one_line(stderr: &str) -> &str {
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.starts_with("warning: ")).collect();
    assert_eq!(lines.len(), 1, "one line saying what was kept, got:\n{stderr}");
    lines[0]
}

/// `kept N complete rows up to t = T s` in a message.
fn kept(line: &str) -> (usize, f64) {
    let rest = line.split("kept ").nth(1).unwrap_or_else(|| panic!("no `kept` in {line}"));
    let n: usize = rest.split(' ').next().unwrap().parse().unwrap();
    let t: f64 = rest.split("up to t = ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    (n, t)
}

/// A complete CSV: every line ends, every row has every column, time increases by `step`.
fn complete(path: &Path, step: f64) -> Table {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(bytes.last(), Some(&b'\n'), "{} ends mid-line", path.display());
    let t = read_table(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let time = t.column("time").unwrap();
    for (k, w) in time.windows(2).enumerate() {
        assert!((w[1] - w[0] - step).abs() < 1e-9, "{}: rows {k}, {}: {} -> {}", path.display(), k + 1, w[0], w[1]);
    }
    t
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Every file of a directory with its bytes (to compare before and after).
fn contents(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v = Vec::new();
    fn walk(base: &Path, d: &Path, v: &mut Vec<(String, Vec<u8>)>) {
        for e in std::fs::read_dir(d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(base, &p, v);
            } else {
                v.push((p.strip_prefix(base).unwrap().display().to_string(), std::fs::read(&p).unwrap()));
            }
        }
    }
    walk(dir, dir, &mut v);
    v.sort();
    v
}

#[test]
fn interrupted_simulate_keeps_the_earlier_result_and_writes_a_complete_partial_one() {
    let w = Work::new();
    let fmu = hil_support::packaged_fmus().join("PiezoStage.fmu").display().to_string();
    w.run(&["simulate", &fmu, "--stop-time", "0.01", "--step", "1e-4", "--start", "u=5", "--output", "r.csv"]);
    let earlier = std::fs::read(w.path("r.csv")).unwrap();
    for (sig, code, out) in [("INT", 130, "r.csv"), ("TERM", 143, "fresh.csv"), ("HUP", 129, "hup.csv")] {
        // 1e7 steps: seconds of work, interrupted as soon as the trace has data on disk.
        let mut child =
            w.spawn(&["simulate", &fmu, "--stop-time", "1000", "--step", "1e-4", "--start", "u=5", "--output", out]);
        wait_for("the trace streams", &mut child, || streaming(&w.dir, out));
        let err = stop(child, sig, code);
        let line = one_line(&err);
        assert!(line.contains("interrupted at t = ") && line.contains(&format!("(SIG{sig})")), "{line}");
        let (n, t_end) = kept(line);
        // A fresh name gets the partial result itself; an earlier result stays, the partial one
        // goes beside it.
        let partial = if out == "r.csv" { "r.partial.csv" } else { out };
        assert!(line.ends_with(&format!("in {partial}")) == (out != "r.csv"), "{line}");
        if out == "r.csv" {
            assert!(line.contains("r.partial.csv (r.csv holds an earlier result, left as it was)"), "{line}");
        }
        let table = complete(&w.path(partial), 1e-4);
        assert_eq!(table.rows(), n, "the rows the message says");
        assert!(n > 1000, "interrupted mid-run, after the first flush: {n} rows");
        // The message gives t to the nanosecond (fmt_time).
        assert!((table.column("time").unwrap().last().unwrap() - t_end).abs() < 1e-9);
        assert!(hidden(&w.dir).is_empty(), "temporary files left: {:?}", hidden(&w.dir));
        w.assert_temp_clean();
    }
    assert_eq!(std::fs::read(w.path("r.csv")).unwrap(), earlier, "the earlier result survives, whole");
}

#[test]
fn interrupted_run_writes_partial_files_with_the_true_end_as_metric_window() {
    let w = Work::new();
    hil_support::packaged_fmus();
    std::fs::write(w.path("short.toml"), "duration = 0.01\n").unwrap();
    w.run(&["run", "short.toml", "--out", "out"]);
    let earlier = contents(&w.path("out"));
    // 1000 s of the paper's 1 Hz sine: the metric window starts after the first period.
    std::fs::write(w.path("long.toml"), "duration = 1000.0\n[metrics]\nstart = 0.001\n").unwrap();
    for (sig, code, out) in [("INT", 130, "out"), ("TERM", 143, "fresh")] {
        let mut child = w.spawn(&["run", "long.toml", "--out", out]);
        wait_for("the trace streams", &mut child, || {
            std::fs::read_dir(&w.dir).unwrap().flatten().any(|e| {
                e.file_name().to_string_lossy().starts_with(&format!(".{out}.partial-"))
                    && streaming(&e.path(), "trace.csv")
            })
        });
        let err = stop(child, sig, code);
        let line = one_line(&err);
        assert!(line.contains("interrupted at t = ") && line.contains(&format!("(SIG{sig})")), "{line}");
        let (n, t_end) = kept(line);
        let at = if out == "out" { "out.partial" } else { out };
        assert!(line.contains(&format!("in {at}/trace.csv")), "{line}");
        assert_eq!(line.contains("out holds an earlier result, left as it was"), out == "out", "{line}");
        let dir = w.path(at);
        let m = json(&dir.join("metrics.json"));
        assert_eq!(m["partial"], true);
        assert_eq!(m["stopped"].as_str().unwrap(), format!("interrupted at t = {t_end} s (SIG{sig})"));
        let t_data = m["t_end_s"].as_f64().unwrap();
        assert!((t_data - t_end).abs() < 1e-9, "{t_data} vs {t_end}");
        assert_eq!(m["window_end_s"].as_f64(), Some(t_data), "the metric window ends where the data end");
        assert_eq!(m["samples"].as_u64(), Some(n as u64 - 1));
        let manifest = json(&dir.join("manifest.json"));
        assert_eq!(manifest["stopped"], m["stopped"]);
        let mut files: Vec<&str> = manifest["files"].as_array().unwrap().iter().map(|f| f.as_str().unwrap()).collect();
        files.sort();
        assert_eq!(files, ["metrics.json", "trace.csv"]);
        // The trace is complete, and the metrics are its rows' over [start, true end], exactly.
        let tr = complete(&dir.join("trace.csv"), 1e-4);
        assert_eq!(tr.rows(), n);
        let (time, r, x) = (tr.column("time").unwrap(), tr.column("x_ref").unwrap(), tr.column("x_meas").unwrap());
        let e: Vec<f64> = (0..n).filter(|&i| time[i] >= 0.001 - 1e-7).map(|i| r[i] - x[i]).collect();
        assert_eq!(m["window_samples"].as_u64(), Some(e.len() as u64));
        let mm = piezo_models::metrics::metrics(&e, 36.0);
        assert_eq!(m["rms_um"].as_f64(), Some(mm.rms_um));
        assert_eq!(m["max_um"].as_f64(), Some(mm.max_um));
        assert!(hidden(&w.dir).is_empty(), "temporary files left: {:?}", hidden(&w.dir));
        w.assert_temp_clean();
    }
    assert_eq!(contents(&w.path("out")), earlier, "the earlier result survives, whole");
}

#[test]
fn interrupted_paper_keeps_complete_runs_and_the_earlier_suite() {
    let w = Work::new();
    hil_support::packaged_fmus();
    w.run(&["paper", "--quick", "--out", "p"]);
    let earlier = contents(&w.path("p"));
    // One run at a time: SIGINT as soon as the first one is complete (its trace in place).
    let mut child = w.spawn(&["paper", "--serial", "--out", "p"]);
    wait_for("a run completes", &mut child, || {
        std::fs::read_dir(&w.dir).unwrap().flatten().any(|e| {
            e.file_name().to_string_lossy().starts_with(".p.partial-")
                && std::fs::read_dir(e.path().join("traces"))
                    .is_ok_and(|rd| rd.flatten().any(|t| t.path().extension().is_some_and(|x| x == "csv")))
        })
    });
    let err = stop(child, "INT", 130);
    let line = one_line(&err);
    assert!(line.starts_with("paper: interrupted (SIGINT): kept "), "{line}");
    assert!(line.contains("in p.partial") && line.contains("p holds an earlier result, left as it was"), "{line}");
    assert_eq!(contents(&w.path("p")), earlier, "the earlier suite survives, whole");

    let dir = w.path("p.partial");
    let runs = json(&dir.join("runs.json"));
    assert_eq!(runs["partial"], true);
    let done = runs["runs"].as_array().unwrap();
    let skipped = runs["skipped"].as_array().unwrap();
    // Table 1's gains 56, tuned 12 + 3 + 36, held out 72, the test set 2 x 4 x 4 references x 200, the
    // ablation ladder's other 4 rungs x 4 references x 200, the sweep 8 rungs x 12 frequencies x 2 stages.
    assert_eq!(done.len() + skipped.len(), 56 + 51 + 72 + 6400 + 3200 + 192, "every run is accounted for");
    assert!(
        !done.is_empty() && !skipped.is_empty(),
        "interrupted mid-suite: {} run, {} skipped",
        done.len(),
        skipped.len()
    );
    let partial = done.iter().filter(|r| r["summary"]["partial"] == true).count();
    assert!(partial <= 1, "one run at a time: at most one was cut");
    assert!(
        line.contains(&format!("kept {} complete runs and {partial} partial ones", done.len() - partial)),
        "{line}"
    );
    assert!(line.contains(&format!("{} runs not started", skipped.len())), "{line}");
    // Every trace of a run is complete: its rows are t_0 .. t_k for the k steps it did.
    for r in done {
        let id = r["id"].as_str().unwrap();
        let tr = complete(&dir.join(format!("traces/{id}.csv")), 1e-4);
        assert_eq!(tr.rows() as u64, r["summary"]["samples"].as_u64().unwrap() + 1, "{id}");
        if r["summary"]["partial"] == true {
            assert!(r["summary"]["stopped"].as_str().unwrap().starts_with("interrupted at t = "), "{id}");
            assert_eq!(r["summary"]["window_end_s"], r["summary"]["t_end_s"], "{id}");
        }
    }
    // The manifest lists exactly the files there, and says how the suite ended.
    let manifest = json(&dir.join("manifest.json"));
    assert!(manifest["stopped"].as_str().unwrap().starts_with("interrupted: "), "{manifest}");
    let mut listed: Vec<String> =
        manifest["files"].as_array().unwrap().iter().map(|f| f.as_str().unwrap().to_string()).collect();
    listed.push("manifest.json".into());
    listed.sort();
    let present: Vec<String> = contents(&dir).into_iter().map(|(n, _)| n).collect();
    assert_eq!(listed, present);
    assert!(present.contains(&"report.md".to_string()) && present.contains(&"table2.csv".to_string()));
    assert!(hidden(&w.dir).is_empty(), "temporary files left: {:?}", hidden(&w.dir));
    w.assert_temp_clean();
}

#[test]
fn interrupted_excite_keeps_a_complete_record() {
    let w = Work::new();
    w.run(&["excite", "--out", "d.csv", "--duration", "3", "--pure-model"]);
    let earlier = std::fs::read(w.path("d.csv")).unwrap();
    let mut child = w.spawn(&["excite", "--out", "d.csv", "--duration", "5000", "--pure-model"]);
    wait_for("the record streams", &mut child, || streaming(&w.dir, "d.csv"));
    let err = stop(child, "TERM", 143);
    let line = one_line(&err);
    assert!(line.starts_with("excite: stopped through pure plant model: interrupted at t = "), "{line}");
    assert!(line.contains("in d.partial.csv, of 50000000 planned (d.csv holds an earlier record"), "{line}");
    let (n, t_end) = kept(line);
    let t = complete(&w.path("d.partial.csv"), 1e-4);
    assert_eq!(t.names, ["time", "u", "x"]);
    assert_eq!(t.rows(), n);
    assert!((t.column("time").unwrap().last().unwrap() - t_end).abs() < 1e-9);
    assert_eq!(std::fs::read(w.path("d.csv")).unwrap(), earlier);
    assert!(hidden(&w.dir).is_empty(), "temporary files left: {:?}", hidden(&w.dir));
}

/// CPU time a process has used, from /proc/PID/stat (utime + stime, in clock ticks of 10 ms).
fn cpu_ticks(pid: u32) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // After the command name in parentheses: state is field 3, utime 14, stime 15.
    let rest = s.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    f.get(11).and_then(|u| u.parse::<u64>().ok()).unwrap_or(0)
        + f.get(12).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0)
}

#[test]
fn interrupted_identify_writes_nothing_and_says_so() {
    let w = Work::new();
    // 500 k samples: the fit takes many seconds of CPU (the reading a small part of one).
    w.run(&["excite", "--out", "d.csv", "--duration", "50", "--pure-model"]);
    std::fs::write(w.path("p.toml"), "# an earlier result\n").unwrap();
    let mut child = w.spawn(&["identify", "d.csv", "--out", "p.toml"]);
    // The fit has begun once identify says so (its data read and checked): an event, not an amount
    // of CPU time. The 500 k-sample fit then runs for seconds, far longer than a signal takes.
    let mut out = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut first = String::new();
    std::io::BufRead::read_line(&mut out, &mut first).unwrap();
    assert!(first.starts_with("identify: fitting 500000 samples"), "{first:?}");
    let err = stop(child, "INT", 130);
    let line = one_line(&err);
    assert!(line.starts_with("identify: interrupted (SIGINT) during the fit"), "{line}");
    assert!(line.contains("nothing written") && line.contains("the existing file is left as it was"), "{line}");
    assert_eq!(std::fs::read_to_string(w.path("p.toml")).unwrap(), "# an earlier result\n");
    assert!(hidden(&w.dir).is_empty(), "temporary files left: {:?}", hidden(&w.dir));
}

/// Ctrl-C at a terminal signals the whole foreground process group: the run and the children it
/// started (the DAQ emulator of `--plant emulated`, the FMU hosts of `--isolate`). The run must
/// still stop at a step boundary as interrupted, not as a crashed child or an emulator that went
/// silent.
#[test]
fn ctrl_c_to_the_process_group_interrupts_runs_with_child_processes() {
    use std::os::unix::process::CommandExt;
    let w = Work::new();
    hil_support::packaged_fmus();
    std::fs::write(w.path("long.toml"), "duration = 1000.0\n").unwrap();
    for (out, extra) in [("emulated", &["--plant", "emulated"][..]), ("isolated", &["--isolate"][..])] {
        let mut args = vec!["run", "long.toml", "--out", out];
        args.extend_from_slice(extra);
        let mut cmd = w.cmd(&args);
        cmd.process_group(0).stdout(Stdio::piped()).stderr(Stdio::piped());
        let mut child = cmd.spawn().unwrap();
        wait_for("the trace streams", &mut child, || {
            std::fs::read_dir(&w.dir).unwrap().flatten().any(|e| {
                e.file_name().to_string_lossy().starts_with(&format!(".{out}.partial-"))
                    && streaming(&e.path(), "trace.csv")
            })
        });
        // The group's id is the run's pid (process_group(0)).
        let st = Command::new("kill").arg("-INT").arg("--").arg(format!("-{}", child.id())).status().unwrap();
        assert!(st.success());
        let (status, err) = finish(child);
        assert_eq!(status, Some(130), "{out}: {err}");
        let line =
            err.lines().rev().find(|l| l.starts_with("the run stopped early")).unwrap_or_else(|| panic!("{err}"));
        assert!(line.contains("interrupted at t = ") && line.contains("(SIGINT)"), "{out}: {line}");
        let m = json(&w.path(out).join("metrics.json"));
        assert_eq!(m["partial"], true);
        assert!(m["stopped"].as_str().unwrap().starts_with("interrupted at t = "), "{out}: {m}");
        complete(&w.path(out).join("trace.csv"), 1e-4);
        assert!(hidden(&w.dir).is_empty(), "temporary files left: {:?}", hidden(&w.dir));
        w.assert_temp_clean();
    }
}

/// A wall-clock soak whose trace streams. On a shared machine a host stall can make the loop end
/// itself before the signal is sent: a sensor fault (the stage driven to the ADC's full scale after
/// the stall), which the soak reports as it should. That is the machine, not the interrupt path
/// under test, so such a soak is started again, at most three times in all; any other early exit
/// fails the test.
fn soak_streaming(w: &Work) -> Child {
    for attempt in 1..=3 {
        // What an earlier attempt wrote (its kept rows, or a result directory it was building).
        let _ = std::fs::remove_dir_all(w.path("soak"));
        for e in std::fs::read_dir(&w.dir).unwrap().flatten() {
            if e.file_name().to_string_lossy().starts_with(".soak.") {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
        let mut child = w.spawn(&["daq-emulator", "--soak", "600", "--no-rt", "--rate", "2000", "--out", "soak"]);
        let t0 = Instant::now();
        loop {
            let streams = std::fs::read_dir(&w.dir).unwrap().flatten().any(|e| {
                e.file_name().to_string_lossy().starts_with(".soak.partial-") && streaming(&e.path(), "soak_trace.csv")
            });
            if streams {
                return child;
            }
            if child.try_wait().unwrap().is_some() {
                let (code, err) = finish(child);
                let own_fault = err.contains("the soak ended early: fault `out_of_range`");
                assert!(own_fault && attempt < 3, "the soak exited ({code:?}) before its trace streamed: {err}");
                eprintln!("soak attempt {attempt} ended itself on a sensor fault (a host stall); starting it again");
                break;
            }
            assert!(t0.elapsed() < Duration::from_secs(60), "timed out waiting for the soak trace to stream");
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    unreachable!("the third attempt returns or fails")
}

#[test]
fn interrupted_soak_and_bench_stop_cleanly() {
    let w = Work::new();
    hil_support::packaged_fmus();
    // The wall-clock soak against its emulator, recorded into --out.
    let child = soak_streaming(&w);
    let err = stop(child, "TERM", 143);
    let line = err.lines().rev().find(|l| l.starts_with("the soak ended early")).unwrap_or_else(|| panic!("{err}"));
    assert!(line.contains("interrupted at t = ") && line.contains("in soak/soak_trace.csv"), "{line}");
    let (n, _) = kept(line);
    assert_eq!(complete(&w.path("soak/soak_trace.csv"), 5e-4).rows(), n);
    let manifest = json(&w.path("soak/manifest.json"));
    assert!(manifest["stopped"].as_str().unwrap().starts_with("interrupted at t = "), "{manifest}");
    // bench: stops between its repetitions, reports nothing, leaves nothing (its scratch files
    // and the FMUs' unpack directories are in TMPDIR).
    let mut child = w.spawn(&["bench", "--no-paper", "--repetitions", "1000"]);
    let tmpdir = w.tmpdir.clone();
    wait_for("bench streams its recorded loop", &mut child, || {
        std::fs::read_dir(&tmpdir).unwrap().flatten().any(|e| e.path().is_dir() && streaming(&e.path(), "trace.csv"))
    });
    let err = stop(child, "INT", 130);
    assert_eq!(one_line(&err), "bench: interrupted (SIGINT) between repetitions: nothing measured is reported");
    w.assert_temp_clean();
}

#[test]
fn interrupted_tune_and_robust_keep_the_earlier_result_and_write_theirs_beside_it() {
    let w = Work::new();
    hil_support::packaged_fmus();
    // tune: the best of the generations done, beside an earlier TUNED.toml, marked interrupted.
    std::fs::write(w.path("t.toml"), "# an earlier result\n").unwrap();
    let mut child = w.spawn(&["tune", "--controller", "SMC", "--budget", "100000", "--jobs", "1", "--out", "t.toml"]);
    let pid = child.id();
    // A generation of the default training set takes seconds of CPU: past 2 s one is done.
    wait_for("the tuning runs", &mut child, || cpu_ticks(pid) >= 200);
    let err = stop(child, "INT", 130);
    let line = one_line(&err);
    assert!(
        line.starts_with("tune: interrupted (SIGINT): ") && line.contains("t.partial.toml holds the best of"),
        "{line}"
    );
    assert!(line.contains("t.toml holds an earlier result, left as it was"), "{line}");
    assert_eq!(std::fs::read_to_string(w.path("t.toml")).unwrap(), "# an earlier result\n");
    let tuned: toml::Table = toml::from_str(&std::fs::read_to_string(w.path("t.partial.toml")).unwrap()).unwrap();
    assert!(tuned["tune"]["stopped"].as_str().unwrap().starts_with("interrupted (SIGINT) after "), "{tuned}");
    assert_eq!(tuned["controller"]["algorithm"].as_str(), Some("SMC"));
    let history = complete_csv(&w.path("t.partial.history.csv"));
    assert_eq!(history, tuned["tune"]["evaluations"].as_integer().unwrap() as usize);
    assert!(w.path("t.partial.convergence.svg").is_file());
    assert!(hidden(&w.dir).is_empty(), "temporary files left: {:?}", hidden(&w.dir));
    w.assert_temp_clean();

    // robust: the samples done, beside an earlier study, with a partial robust.json.
    std::fs::write(w.path("s.toml"), "duration = 0.2\n").unwrap();
    let study = ["robust", "s.toml", "--spread", "a1=10%", "--jobs", "1", "--out", "r"];
    w.run(&[&study[..], &["--samples", "2"]].concat());
    let earlier = contents(&w.path("r"));
    let mut child = w.spawn(&[&study[..], &["--samples", "100000"]].concat());
    let pid = child.id();
    wait_for("the study runs", &mut child, || cpu_ticks(pid) >= 100);
    let err = stop(child, "TERM", 143);
    let line = one_line(&err);
    assert!(line.starts_with("robust: interrupted (SIGTERM): kept ") && line.contains("in r.partial"), "{line}");
    assert!(line.contains("r holds an earlier result, left as it was"), "{line}");
    assert_eq!(contents(&w.path("r")), earlier, "the earlier study survives, whole");
    let spec = json(&w.path("r.partial/robust.json"));
    assert_eq!(spec["partial"], true);
    let samples = complete_csv(&w.path("r.partial/samples.csv"));
    let kept: usize = line["robust: interrupted (SIGTERM): kept ".len()..].split(' ').next().unwrap().parse().unwrap();
    assert_eq!(samples, kept);
    assert!(json(&w.path("r.partial/manifest.json"))["stopped"].as_str().unwrap().starts_with("interrupted: "));
    assert!(hidden(&w.dir).is_empty(), "temporary files left: {:?}", hidden(&w.dir));
    w.assert_temp_clean();
}

/// The rows of a CSV file that ends with a whole line and has every column in every row.
fn complete_csv(path: &Path) -> usize {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(bytes.last(), Some(&b'\n'), "{} ends mid-line", path.display());
    // The csv reader refuses a row with another number of fields than the header.
    let mut n = 0;
    for r in csv::Reader::from_reader(&bytes[..]).records() {
        r.unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        n += 1;
    }
    n
}

/// SIGKILL cannot be handled: the run leaves its FMU hosts' mailboxes in /dev/shm and its hidden
/// partial result directory. The next run sweeps both (their process is gone), as it does the
/// unpack directories. In a private /dev/shm, so the machine's is never listed nor touched.
#[test]
fn what_a_killed_run_leaves_is_swept_by_the_next_one() {
    let w = Work::new();
    hil_support::packaged_fmus();
    std::fs::write(w.path("long.toml"), "duration = 1000.0\n").unwrap();
    std::fs::write(w.path("short.toml"), "duration = 0.01\n").unwrap();
    // Killed once its trace streams (its hidden partial file has data; polled, the loop bound
    // only keeps a broken child from hanging the test).
    let script = r#"
"$H" run long.toml --out o --isolate >&2 &
pid=$!
n=0
until [ -n "$(find . -path './.o.partial-*/.trace.csv.partial-*' -size +0c)" ]; do
  kill -0 $pid || exit 96
  n=$((n+1)); [ $n -gt 100000 ] && exit 95
  sleep 0.001
done
kill -KILL $pid
wait $pid
echo "killed:"; ls -A /dev/shm; ls -A
"$H" run short.toml --out o --isolate >&2 || exit 97
echo "after:"; ls -A /dev/shm; ls -A
"#;
    let Some(o) = w.private_shm("64m", script) else { return };
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(0), "{out}\n{err}");
    let (killed, after) = out.split_once("after:\n").unwrap_or_else(|| panic!("{out}"));
    let left = |text: &str, prefix: &str| text.lines().filter(|l| l.starts_with(prefix)).count();
    assert!(left(killed, "harness-fmu-host-") >= 2, "the killed run's mailboxes:\n{killed}");
    assert_eq!(left(killed, ".o.partial-"), 1, "the killed run's partial result:\n{killed}");
    assert_eq!(left(after, "harness-fmu-host-") + left(after, ".harness-"), 0, "swept:\n{after}");
    assert_eq!(left(after, ".o."), 0, "swept:\n{after}");
    assert!(w.path("o/trace.csv").is_file() && w.path("o/manifest.json").is_file());
}
