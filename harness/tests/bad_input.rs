//! The catalogue of bad and extreme inputs, through the `harness` command as a user
//! runs it: each gets a non-zero exit and a message naming the problem (or, where the run can go
//! on, a one-line warning), and nothing is written where it should not be (the working directory
//! and the private temporary directory are compared before and after). Plus the memory bound of a
//! long run, measured as the child's peak resident set size (VmHWM of /proc/self/status).
mod hil_support;
mod work_support;

use std::path::Path;
use std::process::{Command, Output};

use work_support::Work;

fn fmu(name: &str) -> String {
    hil_support::packaged_fmus().join(format!("{name}.fmu")).display().to_string()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Free bytes where the working directory is (for runs sized to exceed it whatever the machine).
fn free_bytes(dir: &Path) -> u64 {
    harness::record::free_bytes(dir).expect("statvfs of the test directory")
}

fn peak_rss_kb(o: &Output) -> u64 {
    let err = stderr(o);
    let line = err.lines().rev().find(|l| l.starts_with("peak RSS: ")).unwrap_or_else(|| panic!("no peak RSS:\n{err}"));
    line.trim_start_matches("peak RSS: ").trim_end_matches(" kB").parse().unwrap()
}

/// `harness run NAME.toml --out NAME` in `w`, which must succeed: its peak resident set size (kB).
fn run_peak_rss_kb(w: &Work, name: &str) -> u64 {
    let o = Command::new(env!("CARGO_BIN_EXE_harness"))
        .current_dir(&w.dir)
        .env("TMPDIR", &w.tmpdir)
        .env(harness::cli::PEAK_RSS_ENV, "1")
        .args(["run", &format!("{name}.toml"), "--out", name])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    peak_rss_kb(&o)
}

// ---- 1. allocation aborts ----

#[test]
fn a_run_larger_than_the_disk_is_a_clear_error_not_an_allocation_abort() {
    let w = Work::new();
    let free = free_bytes(&w.dir);
    // simulate PiezoStage records 4 outputs + time, about 20 characters each: make the file 10x
    // the free space, whatever the machine.
    let step = 1e-9;
    let stop = (10.0 * free as f64 / 100.0 * step).max(1.0).to_string();
    let before = w.snapshot();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_harness"));
    cmd.current_dir(&w.dir).env("TMPDIR", &w.tmpdir).env(harness::cli::PEAK_RSS_ENV, "1");
    let o = cmd
        .args(["simulate", &fmu("PiezoStage"), "--stop-time", &stop, "--step", "1e-9", "--output", "r.csv"])
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("r.csv") && err.contains("are free on that disk"), "{err}");
    assert_eq!(err.matches("are free on that disk").count(), 1, "the cause once: {err}");
    assert_eq!(w.snapshot(), before);
    // Checked before the run, so nothing was allocated for it: the process stays at its base
    // size (a few MB; the old recorder reserved the whole table, 40 GB here).
    assert!(peak_rss_kb(&o) < 64 * 1024, "peak RSS {} kB", peak_rss_kb(&o));

    // excite --duration 1e5 --ts 1e-5 (1e10 samples): time, u, x, 60 bytes a row.
    let duration = (10.0 * free as f64 / 60.0 * 1e-5).max(1e5).to_string();
    let err = w.refused(&["excite", "--out", "d.csv", "--duration", &duration, "--ts", "1e-5"], &["d.csv", "are free"]);
    assert!(!err.contains("memory allocation"), "{err}");
}

// ---- 4. an input is never an output ----

#[test]
fn an_input_is_never_overwritten_by_an_output() {
    let w = Work::new();
    let o = w.harness(&["excite", "--out", "data.csv", "--duration", "3", "--pure-model"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let data = std::fs::read(w.path("data.csv")).unwrap();
    w.refused(&["identify", "data.csv", "--out", "data.csv"], &["data.csv is an input of this command"]);
    // Another spelling of the same file is the same file (canonical paths).
    std::fs::create_dir(w.path("sub")).unwrap();
    w.refused(&["identify", "sub/../data.csv", "--out", "./data.csv"], &["is an input"]);
    w.refused(&["identify", "data.csv", "--out", "h.csv", "--holdout", "h.csv"], &["h.csv is an input"]);
    w.refused(&["identify", "data.csv", "--out", "p.toml", "--figure", "p.toml"], &["only SVG"]);
    w.refused(&["identify", "data.csv", "--out", "f.svg", "--figure", "f.svg"], &["same file"]);
    w.refused(&["excite", "--out", "data.csv", "--pure-model", "--params", "data.csv"], &["is an input"]);
    let fmu_path = fmu("PiezoStage");
    w.refused(
        &["simulate", &fmu_path, "--stop-time", "0.01", "--step", "1e-3", "--output", &fmu_path],
        &["is an input of this command"],
    );
    // A scenario's own directory as --out (it holds the scenario): refused.
    w.write("s.toml", "duration = 0.01\n");
    w.refused(&["run", "s.toml", "--out", "."], &["is an input of this command"]);
    assert_eq!(std::fs::read(w.path("data.csv")).unwrap(), data, "the measured record is intact");
}

// ---- 5. reference tables by column name ----

#[test]
fn reference_tables_are_read_by_column_name() {
    let w = Work::new();
    // x_ref is not the second column, and a decoy column sits before it.
    let mut t = String::from("time,x_meas,x_ref\n");
    for k in 0..=10 {
        t += &format!("{},{},{}\n", k as f64 * 0.001, 99.0, 2.0 * k as f64);
    }
    w.write("ref.csv", &t);
    // Columns the other way round.
    let mut t2 = String::from("\"x_ref\",\"time\"\n");
    for k in 0..=10 {
        t2 += &format!("{},{}\n", 2.0 * k as f64, k as f64 * 0.001);
    }
    w.write("ref2.csv", &t2);
    for (name, file) in [("a", "ref.csv"), ("b", "ref2.csv")] {
        w.write(
            &format!("{name}.toml"),
            &format!("duration = 0.01\nrecord = [\"x_ref\"]\n[reference]\nkind = \"table\"\nfile = \"{file}\"\n"),
        );
        let o = w.harness(&["run", &format!("{name}.toml"), "--out", name]);
        assert!(o.status.success(), "{file}: {}", stderr(&o));
        let rec = harness::record::Recording::read_csv(w.path(&format!("{name}/trace.csv"))).unwrap();
        // Linear in the table: x_ref(t) = 2000 t µm, not the decoy 99 nor the time column.
        for (t, x) in rec.time().iter().zip(rec.column("x_ref").unwrap()) {
            assert!((x - 2000.0 * t).abs() < 1e-9, "{file}: x_ref({t}) = {x}");
        }
    }
    w.write("nox.csv", "time,x\n0,0\n1,1\n");
    w.write("c.toml", "duration = 0.01\n[reference]\nkind = \"table\"\nfile = \"nox.csv\"\n");
    w.refused(&["run", "c.toml", "--out", "c"], &["no column named `x_ref`", "`time`, `x`"]);
    // A table that is no text file at all.
    w.write("z.toml", "duration = 0.01\n[reference]\nkind = \"table\"\nfile = \"/dev/zero\"\n");
    w.refused(&["run", "z.toml", "--out", "z"], &["/dev/zero", "line longer than"]);
}

// ---- CSV reading through the csv crate ----

#[test]
fn quoted_column_names_with_commas_and_quotes_are_one_column() {
    let w = Work::new();
    let o = w.harness(&["excite", "--out", "d.csv", "--duration", "3", "--pure-model"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = w.harness(&["identify", "d.csv", "--out", "plain.toml"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The same record under names a comma split would cut (`x[1,2]`, `u, "V"`), in another order,
    // with a decoy column between them.
    let table = harness::record::read_table(&w.path("d.csv")).unwrap();
    let (t, u, x) = (table.column("time").unwrap(), table.column("u").unwrap(), table.column("x").unwrap());
    let mut s = String::from("\"x[1,2]\",\"t [s]\",\"decoy\",\"u, \"\"V\"\"\"\n");
    for k in 0..t.len() {
        s += &format!("{},{},99,{}\n", x[k], t[k], u[k]);
    }
    w.write("q.csv", &s);
    let cols = ["--time-col", "t [s]", "--u-col", "u, \"V\"", "--x-col", "x[1,2]"];
    let mut args = vec!["identify", "q.csv", "--out", "quoted.toml"];
    args.extend_from_slice(&cols);
    let o = w.harness(&args);
    assert!(o.status.success() && !stderr(&o).contains("warning"), "{}", stderr(&o));
    let duhem = |f: &str| -> toml::Value {
        let v: toml::Value = toml::from_str(&std::fs::read_to_string(w.path(f)).unwrap()).unwrap();
        v["duhem"].clone()
    };
    assert_eq!(duhem("quoted.toml"), duhem("plain.toml"), "the same columns were read");
    // A name that is a piece of a quoted one is not a column; the error lists the names whole.
    let mut args = vec!["identify", "q.csv", "--out", "r.toml", "--time-col", "t [s]", "--u-col", "u, \"V\""];
    args.extend_from_slice(&["--x-col", "x[1"]);
    w.refused(&args, &["q.csv", "no column `x[1`", "`x[1,2]`, `t [s]`, `decoy`, `u, \"V\"`"]);
}

// ---- 6. memory does not grow with the run ----

#[test]
fn memory_does_not_grow_with_the_run_length() {
    let w = Work::new();
    hil_support::packaged_fmus();
    let run = |name: &str, duration: f64| {
        w.write(&format!("{name}.toml"), &format!("duration = {duration}\nrecord = [\"x_meas\"]\n"));
        run_peak_rss_kb(&w, name)
    };
    // 10 k samples, then 20 M (the issue's figure; an hour of HIL at 10 kHz is 36 M).
    let short = run("short", 1.0);
    let long = run("long", 2000.0);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(w.path("long/metrics.json")).unwrap()).unwrap();
    assert_eq!(m["samples"], 20_000_000);
    assert_eq!(m["window_samples"], 20_000_001 - 10_000, "the metrics saw every row after the first period");
    // The trace is complete: its last row is t = 2000 s, newline-terminated.
    let trace = w.path("long/trace.csv");
    let len = std::fs::metadata(&trace).unwrap().len();
    let mut f = std::fs::File::open(&trace).unwrap();
    std::io::Seek::seek(&mut f, std::io::SeekFrom::Start(len - 64)).unwrap();
    let mut tail = String::new();
    std::io::Read::read_to_string(&mut f, &mut tail).unwrap();
    let last = tail.lines().last().unwrap();
    let t_last: f64 = last.split(',').next().unwrap().parse().unwrap();
    assert!(tail.ends_with('\n') && (t_last - 2000.0).abs() < 1e-9, "{tail}");
    std::fs::remove_file(&trace).unwrap();
    // The bound: what a streamed recording holds whatever the length (its chunk pool and the
    // writer's buffers, all of it touched by the long run and only part by the short one), plus
    // 1 MiB for the allocator's page granularity. Holding even 0.1 byte per sample would add 2 MB;
    // the old recorder held 120-190.
    let pool_kb = harness::record::stream_memory_bytes(1) / 1024;
    let bound = short + pool_kb + 1024;
    println!(
        "peak RSS: 10 k samples {short} kB, 20 M samples {long} kB (bound {bound} kB: + pool {pool_kb} kB + 1 MiB)"
    );
    assert!(long <= bound, "20 M samples: peak RSS {long} kB, above {bound} kB ({short} kB for 10 k samples)");
}

/// A long schedule goes in a CSV file (`{ points = "F.csv" }`) and costs its values' memory: a
/// 2 M-row schedule (40 MB of text) adds at most 64 bytes a row (the table's 16, its two columns'
/// 16, the schedule's 16, and as much again for a Vec's growth) to a run with a 2-row one. A
/// scenario file above 1 MiB is refused, naming the way out: a TOML document costs about 60 times
/// its size while parsed (a 14 MB inline schedule took 894 MB).
#[test]
fn a_long_schedule_is_a_csv_file_and_costs_its_values_memory() {
    let w = Work::new();
    hil_support::packaged_fmus();
    let run = |name: &str, rows: usize| {
        let mut csv = String::from("time,phi\n");
        for i in 0..rows {
            csv += &format!("{},{}\n", i as f64 * 1e-5, (i % 1000) as f64);
        }
        w.write(&format!("{name}.csv"), &csv);
        w.write(
            &format!("{name}.toml"),
            &format!(
                "duration = 0.01\nrecord = [\"plant.phi\"]\n[plant.inputs]\nphi = {{ points = \"{name}.csv\" }}\n"
            ),
        );
        run_peak_rss_kb(&w, name)
    };
    let short = run("short", 2);
    let rows = 2_000_000;
    let long = run("long", rows);
    let bound = short + (64 * rows / 1024) as u64;
    println!("peak RSS: 2-row schedule {short} kB, {rows} rows {long} kB (bound {bound} kB)");
    assert!(long <= bound, "{rows}-row schedule: peak RSS {long} kB above {bound} kB");
    // The schedule drove the input: row t holds what the plant got over the step ending at t, the
    // schedule's value at t - 1e-4 s (row i, at i 1e-5 s, holds i mod 1000).
    let t = harness::record::Recording::read_csv(w.path("long/trace.csv")).unwrap();
    let phi = t.column("plant.phi").unwrap();
    assert_eq!((phi[50], phi[51]), (490.0, 500.0), "t = 0.005 and 0.0051 s");
    // A scenario of more than 1 MiB is refused before it is parsed.
    let big = format!("duration = 0.01\n# {}\n", "x".repeat(1 << 20));
    w.write("big.toml", &big);
    w.refused(&["run", "big.toml", "--out", "big"], &["big.toml", "more than the 1 MiB", "points = \"FILE.csv\""]);
}

#[test]
fn record_every_decimates_the_file_not_the_run_or_the_metrics() {
    let w = Work::new();
    let p = fmu("PiezoStage");
    let sim = |every: &str, out: &str| {
        let o = w.harness(&[
            "simulate",
            &p,
            "--stop-time",
            "0.01",
            "--step",
            "1e-4",
            "--start",
            "u=5",
            "--record-every",
            every,
            "--output",
            out,
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        harness::record::read_table(&w.path(out)).unwrap()
    };
    let (all, some) = (sim("1", "all.csv"), sim("7", "some.csv"));
    // Rows 0, 7, ..., 98 and the last (100), each the same as in the full file.
    let keep: Vec<usize> = (0..=100).filter(|k| k % 7 == 0 || *k == 100).collect();
    assert_eq!(some.rows(), keep.len());
    for name in ["time", "x"] {
        let (a, s) = (all.column(name).unwrap(), some.column(name).unwrap());
        let picked: Vec<u64> = keep.iter().map(|&k| a[k].to_bits()).collect();
        assert_eq!(s.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), picked, "{name}");
    }
    w.refused(
        &["simulate", &p, "--stop-time", "0.01", "--record-every", "0", "--output", "z.csv"],
        &["--record-every"],
    );
    // A scenario: trace.csv has every 10th row, the metrics are those of every row.
    hil_support::packaged_fmus();
    w.write("d1.toml", "duration = 0.1\n");
    w.write("d10.toml", "duration = 0.1\nrecord_every = 10\n");
    for name in ["d1", "d10"] {
        let o = w.harness(&["run", &format!("{name}.toml"), "--out", name]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let rows = |d: &str| harness::record::read_table(&w.path(&format!("{d}/trace.csv"))).unwrap().rows();
    assert_eq!((rows("d1"), rows("d10")), (1001, 101));
    let metrics = |d: &str| {
        let mut m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(w.path(&format!("{d}/metrics.json"))).unwrap()).unwrap();
        m.as_object_mut().unwrap().remove("name");
        m
    };
    assert_eq!(metrics("d10"), metrics("d1"));
}

// ---- 7. --jobs is bounded ----

#[test]
fn jobs_is_capped_with_a_message() {
    let w = Work::new();
    hil_support::packaged_fmus();
    let o = w.harness(&["paper", "--quick", "--no-traces", "--jobs", "99999999999", "--out", "p"]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let cap = harness::paper::max_jobs();
    assert!(err.contains(&format!("--jobs 99999999999 is more than 4 per core: using {cap}")), "{err}");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains(&format!("on {cap} thread(s)")), "{out}");
    w.refused(&["paper", "--jobs", "0", "--out", "q"], &["--jobs must be at least 1"]);
    // The other parallel commands take --jobs the same way.
    w.refused(&["tune", "--controller", "SMC", "--jobs", "0", "--out", "t.toml"], &["--jobs must be at least 1"]);
    std::fs::write(w.path("short.toml"), "duration = 0.01\n").unwrap();
    let args = ["robust", "short.toml", "--samples", "2", "--spread", "a1=10%", "--out", "r"];
    w.refused(&[&args[..], &["--jobs", "0"]].concat(), &["--jobs must be at least 1"]);
    let o = w.harness(&[&args[..], &["--jobs", "99999999999"]].concat());
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.contains(&format!("--jobs 99999999999 is more than 4 per core: using {cap}")), "{err}");
    assert!(w.path("r/summary.csv").is_file());
}

// ---- validation: scenario keys, plant sanity, time grid ----

#[test]
fn bad_scenarios_are_errors_naming_the_problem_and_write_nothing() {
    let w = Work::new();
    hil_support::packaged_fmus();
    let cases: &[(&str, &str, &[&str])] = &[
        ("input", "duration = 0.01\n[plant]\nu = 1.0\n", &["[plant] u", "is an input"]),
        ("dup", "duration = 0.01\nrecord = [\"u\", \"e\", \"u\"]\n", &["`u` is listed twice"]),
        (
            "window",
            "duration = 0.01\n[metrics]\nstart = 0.005\nend = 0.02\n",
            &["metric window [0.005, 0.02] s lies partly outside the run [0, 0.01] s"],
        ),
        (
            "unstable",
            "duration = 0.01\n[plant]\na0 = 150.0\n",
            &["a0 = 150 1/s is not a stable pole", "allow_unstable"],
        ),
        ("marginal", "duration = 0.01\n[plant]\na0 = 0.0\n", &["a0 = 0 1/s is not a stable pole"]),
        (
            "nyquist",
            "duration = 0.01\nstep = 1e-3\n[reference]\nkind = \"sine\"\nfrequency_hz = 600.0\n",
            &["frequency_hz = 600 Hz is not below the Nyquist frequency 500 Hz"],
        ),
        ("grid", "duration = 0.01\nstart_time = 1e15\n", &["start_time 1000000000000000 s is too large", "repeat"]),
        // The safe state logs its hold and ramp sample by sample: bounded, not an allocation abort.
        ("hold", "duration = 0.01\n[hil.safety]\nhold_s = 1e12\n", &["safety.hold_s must be in [0, 600] s"]),
        (
            "ramp",
            "duration = 0.01\n[hil.safety]\nramp_v_per_s = 1e-9\n",
            &["safety.ramp_v_per_s = 0.000000001 V/s would take", "more than 600 s"],
        ),
        ("typo", "duration = 0.01\n[reference]\nkind = \"sine\"\nfrequncy_hz = 1.0\n", &["frequncy_hz"]),
        ("empty", "", &["`duration` is missing"]),
    ];
    for (name, body, needles) in cases {
        w.write(&format!("{name}.toml"), body);
        let mut n: Vec<&str> = needles.to_vec();
        n.push(name);
        w.refused(&["run", &format!("{name}.toml"), "--out", &format!("out_{name}")], &n);
    }
    // Forced, the unstable plant runs (and its metrics say what it did).
    w.write("forced.toml", "duration = 0.01\nallow_unstable = true\n[plant]\na0 = 150.0\n");
    let o = w.harness(&["run", "forced.toml", "--out", "forced"]);
    assert!(o.status.success(), "{}", stderr(&o));
    w.write("stable.toml", "duration = 0.01\n");
    let o = w.harness(&["run", "stable.toml", "--out", "stable"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let metrics = |dir: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(w.path(&format!("{dir}/metrics.json"))).unwrap()).unwrap()
    };
    let (forced, stable) = (metrics("forced"), metrics("stable"));
    // The metrics are the trace's: RMS of x_ref - x_meas over the window's rows, every sample run.
    let rec = harness::record::Recording::read_csv(w.path("forced/trace.csv")).unwrap();
    let (r, x) = (rec.column("x_ref").unwrap(), rec.column("x_meas").unwrap());
    let e: Vec<f64> = r.iter().zip(&x).map(|(r, x)| r - x).collect();
    let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
    assert_eq!(forced["window_samples"].as_u64(), Some(e.len() as u64));
    assert_eq!(forced["stopped"], "completed");
    let got = forced["rms_um"].as_f64().unwrap();
    assert!((got - rms).abs() <= 1e-12 * rms, "metrics.json RMS {got} vs the trace's {rms}");
    // ... and they are the unstable plant's: a0 = +150 1/s reached the FMU (the same run on the
    // stable default stage tracks differently).
    assert_ne!(forced["rms_um"], stable["rms_um"], "a0 = 150 changed nothing: {forced} / {stable}");
    // A sine without frequency_hz is the documented default, 18 sin(2 pi 1 Hz t - pi/2) + 18.
    w.write("sine.toml", "duration = 0.01\nrecord = [\"x_ref\"]\n[reference]\nkind = \"sine\"\n");
    let o = w.harness(&["run", "sine.toml", "--out", "sine"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rec = harness::record::Recording::read_csv(w.path("sine/trace.csv")).unwrap();
    for (t, x) in rec.time().iter().zip(rec.column("x_ref").unwrap()) {
        let want = 18.0 * (2.0 * std::f64::consts::PI * t - std::f64::consts::FRAC_PI_2).sin() + 18.0;
        assert!((x - want).abs() < 1e-12, "x_ref({t}) = {x}, want {want}");
    }
    // Text inputs are bounded: a device is not read until memory runs out.
    w.refused(&["run", "/dev/zero", "--out", "zero"], &["/dev/zero", "larger than"]);
}

#[test]
fn an_unstable_stage_is_not_packaged_unless_forced() {
    let w = Work::new();
    let params = "[duhem]\na0 = 50.0\na1 = 6140.0\na2 = 3380.0\nalpha = 0.3\nf = [0.0, 1.0]\ng = [0.1]\n";
    w.write("P.toml", params);
    // --no-build: the check comes before anything is built or written.
    w.refused(
        &["package", "--params", "P.toml", "--out-dir", "fmu", "--no-build"],
        &["P.toml", "a0 = 50 1/s is not a stable pole", "--allow-unstable"],
    );
    // --allow-unstable without --params: a usage error (clap's status 2), nothing written.
    let o = w.harness(&["package", "--allow-unstable", "--out-dir", "fmu", "--no-build"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--params"), "{}", stderr(&o));
    assert!(!w.path("fmu").exists());
}

// ---- validation: simulate ----

#[test]
fn simulate_steps_start_values_and_output() {
    let w = Work::new();
    let p = fmu("PiezoStage");
    w.refused(&["simulate", &p, "--stop-time", "0.1", "--step", "1", "--output", "a.csv"], &["longer than the run"]);
    w.refused(
        &["simulate", &p, "--stop-time", "0.1", "--step", "0.03", "--output", "a.csv"],
        &["does not divide the run", "0.09 s", "--time-grid accumulate"],
    );
    // With the accumulated grid the run goes to the stop time with a last, shorter step.
    let o = w.harness(&[
        "simulate",
        &p,
        "--stop-time",
        "0.1",
        "--step",
        "0.03",
        "--time-grid",
        "accumulate",
        "--output",
        "deep/er/acc.csv",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // --output created its parent directories.
    let t = harness::record::Recording::read_csv(w.path("deep/er/acc.csv")).unwrap().time();
    assert_eq!(t.len(), 5);
    assert_eq!(*t.last().unwrap(), 0.1);
    assert!((t[4] - t[3] - 0.01).abs() < 1e-12, "last step 0.01 s: {t:?}");
    // Enumeration items by name, as scenarios take them; a wrong one lists them.
    let x_of = |model: &str, out: &str| {
        let o = w.harness(&[
            "simulate",
            &p,
            "--stop-time",
            "0.01",
            "--step",
            "1e-3",
            "--start",
            "u=5",
            "--start",
            model,
            "--output",
            out,
        ]);
        assert!(o.status.success(), "{model}: {}", stderr(&o));
        harness::record::Recording::read_csv(w.path(out)).unwrap().column("x").unwrap()
    };
    let by_name = x_of("model=ThirdOrder", "n.csv");
    assert_eq!(by_name, x_of("model=2", "v.csv"), "ThirdOrder is item 2");
    assert_ne!(by_name, x_of("model=Duhem", "d.csv"), "the item reached the FMU");
    w.refused(
        &["simulate", &p, "--stop-time", "0.01", "--step", "1e-3", "--start", "model=Thrid", "--output", "e.csv"],
        &["'model'", "'Thrid'", "Duhem = 1", "ThirdOrder = 2"],
    );
    // Causes once: `No such file or directory (os error 2)` is not repeated.
    let err = w.refused(&["simulate", "missing.fmu"], &["missing.fmu", "No such file or directory"]);
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
}

// ---- validation: identify ----

#[test]
fn identify_warns_about_units_and_columns_and_bounds_its_input() {
    let w = Work::new();
    let o = w.harness(&["excite", "--out", "d.csv", "--duration", "3", "--pure-model"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = harness::record::read_table(&w.path("d.csv")).unwrap();
    let (t, u, x) = (table.column("time").unwrap(), table.column("u").unwrap(), table.column("x").unwrap());
    let write = |name: &str, f: &dyn Fn(usize) -> (f64, f64)| {
        let mut s = String::from("time,u,x\n");
        for (k, tk) in t.iter().enumerate() {
            let (a, b) = f(k);
            s += &format!("{tk},{a},{b}\n");
        }
        w.write(name, &s);
    };
    write("metres.csv", &|k| (u[k], x[k] * 1e-6));
    write("amplified.csv", &|k| (15.0 * u[k], x[k]));
    write("twice.csv", &|k| (u[k], u[k]));
    for (file, needle) in [
        ("metres.csv", "x must be in µm"),
        ("amplified.csv", "outside the stage's 0-10 V"),
        ("twice.csv", "the u and x columns hold the same values"),
    ] {
        let o = w.harness(&["identify", file, "--out", &format!("{file}.toml")]);
        let err = stderr(&o);
        let warnings: Vec<&str> = err.lines().filter(|l| l.starts_with("warning: ")).collect();
        assert!(warnings.len() == 1 && warnings[0].contains(needle) && warnings[0].contains(file), "{file}: {err}");
    }
    // The clean record has no warning.
    let o = w.harness(&["identify", "d.csv", "--out", "clean.toml"]);
    assert!(o.status.success() && !stderr(&o).contains("warning"), "{}", stderr(&o));
    w.refused(&["identify", "d.csv", "--out", "p.toml", "--u-col", "x"], &["--u-col and --x-col both name column `x`"]);
    w.refused(&["identify", "d.csv", "--out", "p.toml", "--x-col", "time"], &["--time-col and --x-col"]);
    // Bounded input: a device with no line ends, a directory.
    w.refused(&["identify", "/dev/zero", "--out", "p.toml"], &["/dev/zero", "line longer than"]);
    w.refused(&["identify", ".", "--out", "p.toml"], &["directory"]);
}

// ---- validation: HIL ----

#[test]
fn hil_options_that_do_not_apply_and_missing_or_stale_hardware_are_named() {
    let w = Work::new();
    hil_support::packaged_fmus();
    w.write("s.toml", "duration = 0.01\n");
    w.refused(&["run", "s.toml", "--out", "o", "--fault", "noise_nm=3"], &["--fault", "--plant emulated", "only"]);
    w.refused(
        &["run", "s.toml", "--out", "o", "--plant", "emulated", "--ai-channel", "99"],
        &["--ai-channel", "Comedi"],
    );
    w.refused(&["excite", "--out", "d.csv", "--plant", "emulated", "--noise-nm", "3"], &["--noise-nm", "--plant fmu"]);
    // The dlopen reason is kept.
    w.refused(
        &["run", "s.toml", "--out", "o", "--plant", "comedi:/dev/comedi0", "--comedi-lib", "/nonexistent/libcomedi.so"],
        &["/nonexistent/libcomedi.so", "cannot open shared object file", "libcomedi0"],
    );
    // A channel the card does not have (the stub libcomedi: 16 AI channels).
    let stub = hil_support::build_stub(&w.tmpdir, &[]);
    let stub_copy = w.path("libcomedi_stub.so");
    std::fs::rename(&stub, &stub_copy).unwrap();
    let lib = stub_copy.display().to_string();
    w.refused(
        &[
            "run",
            "s.toml",
            "--out",
            "o",
            "--plant",
            "comedi:/dev/comedi_stub0",
            "--comedi-lib",
            &lib,
            "--ai-channel",
            "99",
        ],
        &["channel 99 does not exist", "16 channels"],
    );
    // A stale mailbox: its emulator was killed (SIGKILL: it could not remove the file).
    let mailbox = harness::hil::shm::Shm::unique_path();
    let mut child = Command::new(env!("CARGO_BIN_EXE_harness"))
        .args(["daq-emulator", "--profile", "16bit", "--shm"])
        .arg(&mailbox)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    for _ in 0..1000 {
        if mailbox.exists() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    // Ready: the emulator has published its pid.
    let shm = harness::hil::shm::Shm::<harness::hil::shm::Mailbox>::open(&mailbox).unwrap();
    for _ in 0..1000 {
        if shm.mb().emulator_state.load(std::sync::atomic::Ordering::Acquire) == harness::hil::shm::EMU_READY {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    drop(shm);
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(mailbox.exists(), "a killed emulator leaves its mailbox");
    let dev = format!("emulated:{}", mailbox.display());
    w.refused(&["run", "s.toml", "--out", "o", "--plant", &dev], &["is a stale DAQ mailbox", "is gone"]);
    let _ = std::fs::remove_file(&mailbox);
}

// ---- outputs are regular files or directories ----

/// The file type of `p`, without following a link.
fn file_type(p: &Path) -> std::fs::FileType {
    std::fs::symlink_metadata(p).unwrap().file_type()
}

#[test]
fn an_output_that_is_a_device_or_a_fifo_is_refused_and_left_as_it_is() {
    use std::os::unix::fs::FileTypeExt;
    let w = Work::new();
    hil_support::packaged_fmus();
    w.write("s.toml", "duration = 0.01\n");
    let st = Command::new("mkfifo").arg(w.path("pipe")).status().unwrap();
    assert!(st.success());
    // A private null device (1:3) of our own, never the machine's /dev/null.
    let dev = Command::new("mknod").arg(w.path("nul")).args(["c", "1", "3"]).status().unwrap().success();
    if !dev {
        eprintln!("mknod needs root: the character device cases are skipped");
    }
    let p = fmu("PiezoStage");
    for (out, needle) in [("pipe", "is a FIFO (named pipe)"), ("nul", "is a character device")] {
        if out == "nul" && !dev {
            continue;
        }
        let cases: Vec<Vec<&str>> = vec![
            vec!["simulate", &p, "--stop-time", "0.01", "--step", "1e-3", "--output", out],
            vec!["export-ssp", "--stop-time", "0.01", "--out", out],
            vec!["run", "s.toml", "--out", out],
            vec!["tune", "--controller", "SMC", "--scenario", "s.toml", "--nominal", "--budget", "2", "--out", out],
            vec!["robust", "s.toml", "--samples", "2", "--spread", "a1=10%", "--out", out],
            vec!["excite", "--out", out, "--duration", "3", "--pure-model"],
        ];
        for args in cases {
            w.refused(&args, &[out, needle, "not a regular file or directory"]);
            let t = file_type(&w.path(out));
            assert!(if out == "pipe" { t.is_fifo() } else { t.is_char_device() }, "{args:?} replaced {out}");
        }
    }
}

/// Two processes writing one output: the second fails at once, naming the first (an advisory
/// lock beside the output, held for the whole command), and writes nothing; once the first is
/// done its lock is gone and the output is free again.
#[test]
fn a_second_process_writing_the_same_output_is_refused() {
    let w = Work::new();
    hil_support::packaged_fmus();
    w.write("s.toml", "duration = 0.01\n");
    let p = fmu("PiezoStage");
    let me = format!("(pid {})", std::process::id());
    for out in ["a.csv", "a.ssp", "res", "t.toml", "rob", "exc"] {
        // This test process holds the lock, as a long run of another command would.
        let lock = harness::util::OutputLock::acquire(&w.path(out)).unwrap();
        let args: Vec<&str> = match out {
            "a.csv" => vec!["simulate", &p, "--stop-time", "0.01", "--step", "1e-3", "--output", out],
            "a.ssp" => vec!["export-ssp", "--stop-time", "0.01", "--out", out],
            "res" => vec!["run", "s.toml", "--out", out],
            "t.toml" => {
                vec!["tune", "--controller", "SMC", "--scenario", "s.toml", "--nominal", "--budget", "2", "--out", out]
            }
            "rob" => vec!["robust", "s.toml", "--samples", "2", "--spread", "a1=10%", "--out", out],
            _ => vec!["excite", "--out", out, "--duration", "3", "--pure-model"],
        };
        w.refused(&args, &[out, "is being written by another harness process", &me]);
        drop(lock);
        assert!(!w.path(&format!(".{out}.lock")).exists(), "the lock of {out} goes with its holder");
    }
    w.run(&["simulate", &p, "--stop-time", "0.01", "--step", "1e-3", "--output", "a.csv"]);
    assert!(w.path("a.csv").is_file());
    assert!(!w.path(".a.csv.lock").exists(), "a finished run leaves no lock");
}

// ---- every text input is bounded ----

#[test]
fn tuned_parameter_files_are_bounded_inputs() {
    let w = Work::new();
    hil_support::packaged_fmus();
    w.write("s.toml", "duration = 0.01\n");
    w.write("z.toml", "duration = 0.01\ncontroller_params = \"/dev/zero\"\n");
    let needles = ["controller parameters /dev/zero", "larger than"];
    w.refused(&["run", "z.toml", "--out", "z"], &needles);
    w.refused(&["run", "s.toml", "--out", "o", "--controller-params", "/dev/zero"], &needles);
    w.refused(
        &["robust", "s.toml", "--samples", "2", "--spread", "a1=10%", "--controller-params", "/dev/zero", "--out", "r"],
        &needles,
    );
    w.refused(&["paper", "--quick", "--controller-params", "/dev/zero", "--out", "p"], &needles);
}

// ---- an SSP scenario takes the scenario's step ----

#[test]
fn a_scenario_step_overrides_the_step_of_its_ssp() {
    let w = Work::new();
    hil_support::packaged_fmus();
    w.run(&["export-ssp", "--stop-time", "0.01", "--out", "c.ssp"]);
    let step_of = |name: &str, body: &str| {
        w.write(&format!("{name}.toml"), body);
        w.run(&["run", &format!("{name}.toml"), "--out", name]);
        let t = harness::record::read_table(&w.path(&format!("{name}/trace.csv"))).unwrap();
        let time = t.column("time").unwrap();
        (time.len(), time[1] - time[0])
    };
    // The SSP's own step (1e-4 s) without one in the scenario; the scenario's when it gives one,
    // as for its duration and scheme.
    let (n, h) = step_of("own", "[fmu]\nssp = \"c.ssp\"\n");
    assert!(n == 101 && (h - 1e-4).abs() < 1e-12, "{n} rows, step {h}");
    let (n, h) = step_of("given", "step = 5e-4\n[fmu]\nssp = \"c.ssp\"\n");
    assert!(n == 21 && (h - 5e-4).abs() < 1e-12, "{n} rows, step {h}");
}

// ---- a closed stdout ----

#[test]
fn a_closed_stdout_ends_a_good_run_quietly() {
    let w = Work::new();
    hil_support::packaged_fmus();
    w.write("s.toml", "duration = 0.01\n");
    let spread = ["--samples", "2", "--spread", "a1=10%"];
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["run", "s.toml", "--out", "o"], "o/metrics.json"),
        (
            vec![
                "tune",
                "--controller",
                "SMC",
                "--scenario",
                "s.toml",
                "--nominal",
                "--budget",
                "2",
                "--out",
                "t.toml",
            ],
            "t.toml",
        ),
        ([&["robust", "s.toml", "--out", "r0", "--shard", "0/2"][..], &spread].concat(), "r0/samples.csv"),
        ([&["robust", "s.toml", "--out", "r1", "--shard", "1/2"][..], &spread].concat(), "r1/samples.csv"),
        (vec!["merge", "--out", "m", "r0", "r1"], "m/summary.csv"),
    ];
    for (args, result) in cases {
        let mut cmd = w.cmd(&args);
        cmd.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped());
        let mut child = cmd.spawn().unwrap();
        // The reader is gone before the command prints a line (`harness ... | true`).
        drop(child.stdout.take());
        let o = child.wait_with_output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(0), "{args:?}: {err}");
        assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "{args:?}: {err}");
        assert!(w.path(result).is_file(), "{args:?}: no {result}");
    }
}

// ---- a full /dev/shm ----

#[test]
fn a_full_dev_shm_is_a_clear_error_not_a_sigbus() {
    let w = Work::new();
    hil_support::packaged_fmus();
    w.write("s.toml", "duration = 0.01\n");
    let p = fmu("PiezoStage");
    let cases: [(&str, &str); 3] = [
        (&format!("simulate {p} --stop-time 0.01 --step 1e-3 --isolate --output r.csv"), "FMU host mailbox"),
        ("run s.toml --out o --isolate", "FMU host mailbox"),
        ("run s.toml --out o --plant emulated", "DAQ mailbox"),
    ];
    for (args, what) in cases {
        let before = w.snapshot();
        // A 1 MiB /dev/shm, filled: the mailbox file can be made, its pages cannot.
        let script =
            format!("head -c 1048576 /dev/zero > /dev/shm/fill\n\"$H\" {args} >&2\nrc=$?\nls -A /dev/shm\nexit $rc");
        let Some(o) = w.private_shm("1m", &script) else { return };
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{args}: {err}");
        assert!(err.starts_with("error: ") && err.contains(what) && err.contains("/dev/shm is full"), "{args}: {err}");
        assert_eq!(String::from_utf8_lossy(&o.stdout), "fill\n", "{args}: left in /dev/shm");
        assert_eq!(w.snapshot(), before, "{args}: wrote or left files");
    }
}

// ---- scenario grid, call timeout, an SSP where a scenario is expected ----

#[test]
fn grid_timeout_and_ssp_mistakes_are_named() {
    let w = Work::new();
    hil_support::packaged_fmus();
    w.write("d.toml", "duration = 0.01005\n");
    w.refused(&["run", "d.toml", "--out", "d"], &["duration 0.01005 s is not a multiple of the step 0.0001 s"]);
    w.write("s.toml", "duration = 0.01\n");
    for t in ["1e-9", "1e9"] {
        w.refused(
            &["run", "s.toml", "--out", "o", "--isolate", "--call-timeout", t],
            &["--call-timeout must be between 0.001 and 86400 seconds"],
        );
        // simulate's in-process timeout has the same range.
        let fmu = hil_support::packaged_fmus().join("PiezoStage.fmu");
        let fmu = fmu.to_str().unwrap();
        for iso in [&[][..], &["--isolate"][..]] {
            let mut a = vec!["simulate", fmu, "--stop-time", "0.01", "--step", "1e-4", "--output", "x.csv"];
            a.extend_from_slice(&["--call-timeout", t]);
            a.extend_from_slice(iso);
            w.refused(&a, &["--call-timeout must be between 0.001 and 86400 seconds"]);
        }
    }
    w.run(&["export-ssp", "--stop-time", "0.01", "--out", "c.ssp"]);
    let needles = ["c.ssp is an SSP, not a scenario file", "[fmu] ssp"];
    w.refused(
        &["tune", "--controller", "SMC", "--scenario", "c.ssp", "--nominal", "--budget", "2", "--out", "t.toml"],
        &needles,
    );
    w.refused(&["robust", "c.ssp", "--samples", "2", "--spread", "a1=10%", "--out", "r"], &needles);
    // An SSP's error names it once.
    std::fs::write(w.path("bad.ssp"), b"PK\x03\x04garbage").unwrap();
    let err = w.refused(&["run", "bad.ssp", "--out", "b"], &["bad.ssp", "not a readable zip archive"]);
    assert_eq!(err.matches("bad.ssp").count(), 1, "{err}");
}
