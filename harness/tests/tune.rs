//! `harness tune`, `harness robust` and `harness merge`: tuning lowers the cost from Table 1's
//! gains; the tuned PID does not limit-cycle; the same seed gives the same files on one thread or
//! many; bounds hold; each committed `scenarios/tuned/*.toml` is what its recorded command gives;
//! a spread on a parameter the loop ignores spreads nothing; shards merge into the unsharded
//! result byte for byte; bad input is refused, named, and leaves no file.
mod hil_support;

use std::path::{Path, PathBuf};

use clap::Parser;
use harness::experiment::tune::{self, TuneOptions};
use harness::experiment::{prepare, run_prepared, LoadedFmus, RunOptions};
use harness::hil::PlantArgs;

/// The FMUs, packaged once per test binary (release libraries in an optimised test build).
fn fmu_dir() -> &'static Path {
    hil_support::fresh_fmus("harness-tune-fmus")
}

/// Single-stage tuning (`--nominal`), as fast as a run of the optimiser gets.
fn options(controller: &str, out: &Path, budget: usize) -> TuneOptions {
    let mut o = TuneOptions::nominal(controller, out);
    o.fmu_dir = fmu_dir().to_path_buf();
    o.budget = budget;
    o.recorded_out = Some(PathBuf::from("tuned.toml"));
    o
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|r| r.flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

#[test]
fn tuning_from_table1_lowers_the_cost_same_files_for_any_thread_count_within_bounds() {
    let tmp = tempfile::tempdir().unwrap();
    // A small budget: the start and three generations of 10 (FOSMC, 8 free parameters).
    let budget = 31;
    let (a, b) = (tmp.path().join("one"), tmp.path().join("two"));
    let mut serial = options("FOSMC", &a.join("tuned.toml"), budget);
    serial.jobs = Some(1);
    let mut parallel = options("FOSMC", &b.join("tuned.toml"), budget);
    parallel.jobs = Some(2);
    let ra = tune::tune(&serial).unwrap();
    let rb = tune::tune(&parallel).unwrap();
    tune::write_outputs(&ra, &serial).unwrap();
    tune::write_outputs(&rb, &parallel).unwrap();
    for f in ["tuned.toml", "tuned.history.csv", "tuned.convergence.svg"] {
        let (x, y) = (std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap());
        assert!(x == y, "{f} differs between one thread and two");
    }
    let records = &ra.chosen_run().records;
    assert_eq!(records.len(), budget, "the start plus 3 generations of 10");
    // Evaluation 0 is Table 1's gains (the FMU defaults), and the result is strictly better.
    let init = &records[0];
    let fmu = harness::fmu::Fmu::load(fmu_dir().join("StageController.fmu"), &Default::default()).unwrap();
    for (f, v) in ra.problem.free.iter().zip(&init.values) {
        assert_eq!(*v, fmu.variable(&f.name).unwrap().start.unwrap().as_f64(), "{} starts at Table 1's value", f.name);
    }
    let best = ra.best_record();
    assert!(
        best.evaluation.cost < init.evaluation.cost,
        "{} is not below Table 1's {}",
        best.evaluation.cost,
        init.evaluation.cost
    );
    // Every evaluated candidate respects the bounds.
    for r in records {
        for (f, v) in ra.problem.free.iter().zip(&r.values) {
            assert!(*v >= f.lo && *v <= f.hi, "{} = {v} outside [{}, {}]", f.name, f.lo, f.hi);
        }
    }
    // The file holds the [controller] table of the best evaluation and its cost.
    let file = tune::read_tuned(&a.join("tuned.toml")).unwrap();
    assert_eq!(file.tune.final_cost, best.evaluation.cost);
    assert_eq!(file.tune.initial_cost, init.evaluation.cost);
    assert_eq!(file.controller["algorithm"].as_str(), Some("FOSMC"));
    for (f, v) in ra.problem.free.iter().zip(&best.values) {
        assert_eq!(file.controller[&f.name].as_float(), Some(*v), "{}", f.name);
    }
    let hist = std::fs::read_to_string(a.join("tuned.history.csv")).unwrap();
    assert_eq!(hist.lines().count(), budget + 1);
    assert!(hist.starts_with("evaluation,generation,cost,nominal_cost,failed_runs,best_cost,lambda,r,k1,k2,"));
}

/// The paper suite's 1 Hz run (the tuning's first training scenario) with a [controller] table.
fn one_hz_rms(table: Option<&Path>) -> f64 {
    let s = tune::default_training(fmu_dir(), tune::TrainingWindows::Full).into_iter().next().unwrap();
    assert_eq!(s.0, "sine_1hz");
    let mut sc = s.1;
    sc.controller.insert("algorithm".into(), "PID".into());
    if let Some(t) = table {
        sc.apply_controller_params(t).unwrap();
    }
    let fmus = LoadedFmus::load(&fmu_dir().join("PiezoStage.fmu"), &fmu_dir().join("StageController.fmu")).unwrap();
    let p = prepare(&sc, &PlantArgs::default(), Some(&fmus)).unwrap();
    run_prepared(&p, &RunOptions::default()).unwrap().summary.metrics.rms_um
}

#[test]
fn the_tuned_pid_does_not_limit_cycle() {
    let t1 = one_hz_rms(None);
    let tuned = one_hz_rms(Some(&repo().join("scenarios/tuned/pid.toml")));
    // The criterion: below a tenth of Table 1's RMS (which limit-cycles at several µm).
    assert!(tuned < 0.1 * t1, "tuned PID {tuned} µm against Table 1's {t1} µm at 1 Hz");
}

/// Split a recorded command into words (single quotes as `TuneOptions::command` writes them).
fn words(cmd: &str) -> Vec<String> {
    let (mut out, mut cur, mut quoted, mut any) = (Vec::new(), String::new(), false, false);
    for c in cmd.chars() {
        match c {
            '\'' => {
                quoted = !quoted;
                any = true;
            }
            ' ' if !quoted => {
                if any || !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
                any = false;
            }
            c => cur.push(c),
        }
    }
    if any || !cur.is_empty() {
        out.push(cur);
    }
    out
}

#[derive(Parser)]
struct TuneCommand {
    #[command(subcommand)]
    cmd: Sub,
}
#[derive(clap::Subcommand)]
enum Sub {
    Tune(harness::cli::tune::Args),
}

#[test]
fn each_committed_tuned_file_is_what_its_recorded_command_gives() {
    let dir = repo().join("scenarios/tuned");
    let mut seen = Vec::new();
    for rung in tune::RUNGS {
        let c = rung.name;
        let path = dir.join(format!("{}.toml", c.to_lowercase()));
        let file = tune::read_tuned(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
        // The recorded command, parsed as `harness tune` parses it, names these settings.
        let w = words(&file.tune.command);
        assert_eq!(w[0], "harness", "{}", file.tune.command);
        let Sub::Tune(args) =
            TuneCommand::try_parse_from(&w).unwrap_or_else(|e| panic!("{}: {e}", file.tune.command)).cmd;
        let mut o = args.options().unwrap();
        assert_eq!(o.out, PathBuf::from(format!("scenarios/tuned/{}.toml", c.to_lowercase())));
        // The recorded paths are relative to the repository.
        if let tune::Training::Uncertainty(p) = &mut o.training {
            *p = repo().join(&*p);
        }
        assert_eq!((o.controller.as_str(), &o.seeds, o.budget), (c, &file.tune.seeds, file.tune.budget));
        // The rung's algorithm and fixed parameters are in [controller].
        assert_eq!(file.controller["algorithm"].as_str(), Some(rung.algorithm), "{c}");
        for (n, v) in rung.fixed {
            assert_eq!(file.controller[*n], v.toml(), "{c}: {n}");
        }
        assert!(o.seeds.contains(&file.tune.seed), "the kept seed is one of the seeds");
        o.fmu_dir = fmu_dir().to_path_buf();
        let problem = o.problem().unwrap();
        // The bounds and the start the file records are the command's.
        for (f, r) in problem.free.iter().zip(&file.tune.free) {
            assert_eq!((&f.name, f.lo, f.hi, f.scale), (&r.name, r.lo, r.hi, r.scale));
        }
        assert_eq!(problem.initial_values().unwrap(), file.tune.free.iter().map(|f| f.initial).collect::<Vec<_>>());
        // Re-evaluating the file's [controller] values gives the recorded cost and metrics exactly.
        let values: Vec<f64> =
            problem.free.iter().map(|f| file.controller[&f.name].as_float().expect("a number")).collect();
        let e = problem.evaluate(&values);
        assert_eq!(
            e.cost.to_bits(),
            file.tune.final_cost.to_bits(),
            "{c}: {} vs recorded {}",
            e.cost,
            file.tune.final_cost
        );
        for (oc, rec) in e.outcomes.iter().zip(&file.tune.scenario) {
            assert_eq!(oc.label, rec.name);
            assert_eq!(oc.summary.as_ref().unwrap().metrics.rms_um.to_bits(), rec.rms_um.to_bits(), "{c} {}", rec.name);
        }
        // The optimiser's path: a run of the same command cut to the start and two generations
        // reproduces the first rows of the committed history exactly.
        let hist = std::fs::read_to_string(dir.join(&file.tune.history)).unwrap();
        // The first seed's first population (the kept seed's is recorded; all seeds start alike).
        let lambda = file.tune.population;
        let mut short = o.clone();
        short.seeds.truncate(1);
        short.budget = 1 + 2 * lambda;
        short.jobs = None;
        short.recorded_out = Some(o.out.clone());
        let r = tune::tune(&short).unwrap();
        let head: Vec<&str> = hist.lines().take(2 + 2 * lambda).collect();
        let again = r.history_csv();
        let mine: Vec<&str> = again.lines().collect();
        assert_eq!(mine.len(), head.len());
        // Columns except best_cost (the same up to the cut) and everything else bit for bit.
        assert_eq!(mine, head, "{c}: the first generations differ from {}", file.tune.history);
        seen.push(c);
    }
    assert_eq!(seen, tune::RUNGS.map(|r| r.name));
}

/// Each rung runs its algorithm with its fixed variant parameters, none of which is free; a
/// fixed parameter cannot be freed; an unknown name gets a suggestion.
#[test]
fn every_rung_fixes_its_variant_and_tunes_the_rest() {
    let base =
        |c: &str| TuneOptions { fmu_dir: fmu_dir().to_path_buf(), ..TuneOptions::nominal(c, Path::new("x.toml")) };
    let fmus = LoadedFmus::load(&fmu_dir().join("PiezoStage.fmu"), &fmu_dir().join("StageController.fmu")).unwrap();
    let algorithm_item = |p: &harness::experiment::Prepared| {
        p.params("controller").iter().find(|(n, _)| n == "algorithm").map(|(_, v)| v.as_f64() as usize)
    };
    let mut costs = Vec::new();
    for r in tune::RUNGS {
        let p = base(r.name).problem().unwrap_or_else(|e| panic!("{}: {e:#}", r.name));
        let free: Vec<&str> = p.free.iter().map(|f| f.name.as_str()).collect();
        for (n, _) in r.fixed {
            assert!(!free.contains(n), "{}: {n} is fixed, not free", r.name);
        }
        let prepared = &p.items[0].prepared;
        let item = tune::CONTROLLERS.iter().position(|c| *c == r.algorithm).unwrap() + 1;
        assert_eq!(algorithm_item(prepared), Some(item), "{}", r.name);
        for (n, v) in r.fixed {
            let (_, got) =
                prepared.params("controller").iter().find(|(m, _)| m == n).unwrap_or_else(|| panic!("{}: {n}", r.name));
            let want = match v {
                tune::Fixed::Real(x) => *x,
                tune::Fixed::Bool(b) => *b as u8 as f64,
                // the enumeration item's number in the FMU
                tune::Fixed::Item(name) => fmus.controller.enumeration_value(n, name).unwrap() as f64,
            };
            assert_eq!(got.as_f64(), want, "{}: {n}", r.name);
        }
        // The start point runs: a finite cost.
        let start = p.initial_values().unwrap();
        let e = p.evaluate(&start);
        assert!(e.cost.is_finite(), "{}: {}", r.name, e.cost);
        costs.push((r.name, e.cost));
    }
    // The variants change the loop: no two rungs of one algorithm score their start alike.
    for (i, a) in costs.iter().enumerate() {
        for b in &costs[i + 1..] {
            assert_ne!(a.1.to_bits(), b.1.to_bits(), "{} and {} score alike", a.0, b.0);
        }
    }
    let mut o = base("ISMC-2P");
    o.free = vec![tune::parse_free("r=0.1:0.9").unwrap()];
    let e = o.problem().err().expect("r cannot be freed").to_string();
    assert!(e.contains("`r` is fixed by --controller ISMC-2P"), "{e}");
    let e = tune::check_controller("smc-bl").unwrap_err().to_string();
    assert!(e.contains("did you mean SMC-BL?") && e.contains("FOSMC-LIN"), "{e}");
}

/// A short scenario on the test FMUs: `body`'s top-level keys come first, then [fmu], then its tables.
fn scenario(dir: &Path, body: &str) -> PathBuf {
    let d = fmu_dir();
    let split = body.find("\n[").map_or(if body.starts_with('[') { 0 } else { body.len() }, |i| i + 1);
    let split = if body.starts_with('[') { 0 } else { split };
    let (top, tables) = body.split_at(split);
    let text = format!(
        "duration = 0.3\n{top}\n[fmu]\nplant = {:?}\ncontroller = {:?}\n{tables}\n",
        d.join("PiezoStage.fmu").display().to_string(),
        d.join("StageController.fmu").display().to_string()
    );
    let p = dir.join("s.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn robust_args(s: &Path, out: &Path, spread: &str, shard: Option<&str>) -> harness::cli::robust::Args {
    harness::cli::robust::Args {
        scenario: s.to_path_buf(),
        samples: Some(7),
        spread: vec![spread.into()],
        uncertainty: None,
        split: harness::experiment::uncertainty::Split::Test,
        controller_params: Vec::new(),
        controller: vec!["FOSMC".into(), "SMC".into()],
        shard: shard.map(str::to_string),
        seed: 3,
        jobs: Some(2),
        out: out.to_path_buf(),
    }
}

#[test]
fn robust_spreads_only_what_matters_and_shards_merge_into_the_unsharded_result() {
    let tmp = tempfile::tempdir().unwrap();
    // A 50 Hz sine, no flexure mode: the mode's damping zeta cannot affect the loop.
    let s = scenario(
        tmp.path(),
        "[reference]\nkind = \"sine\"\nfrequency_hz = 50.0\n[plant]\nflexure = false\nnoise_rms = 2.0\n",
    );
    let irrelevant = tmp.path().join("zeta");
    harness::cli::robust::run(robust_args(&s, &irrelevant, "zeta=50%", None)).unwrap();
    let (spec, rows) = harness::experiment::study::read_study(&irrelevant).unwrap();
    assert_eq!(rows.len(), 14);
    let zetas: Vec<f64> = rows.iter().filter(|r| r.variant == 0).map(|r| r.values[0]).collect();
    assert!(zetas.windows(2).any(|w| w[0] != w[1]), "zeta was drawn: {zetas:?}");
    assert!(zetas.iter().all(|z| (0.15..=0.45).contains(z)), "within 0.3 +- 50 %: {zetas:?}");
    for j in 0..spec.controllers.len() {
        let rms: Vec<u64> = rows.iter().filter(|r| r.variant == j).map(|r| r.rms_um.to_bits()).collect();
        assert!(rms.windows(2).all(|w| w[0] == w[1]), "{}: zeta changed the RMS", spec.controllers[j]);
    }
    // The same study over a1, which the loop sees, does spread (so the check above can fail).
    let relevant = tmp.path().join("a1");
    harness::cli::robust::run(robust_args(&s, &relevant, "a1=20%", None)).unwrap();
    let (_, rows) = harness::experiment::study::read_study(&relevant).unwrap();
    let rms: Vec<f64> = rows.iter().filter(|r| r.variant == 0).map(|r| r.rms_um).collect();
    assert!(rms.windows(2).any(|w| w[0] != w[1]), "{rms:?}");
    let summary = std::fs::read_to_string(relevant.join("summary.csv")).unwrap();
    assert!(summary.starts_with("controller,samples,median_rms_um,p90_rms_um,p99_rms_um,worst_rms_um,diverged_pct,"));

    // Three shards of the a1 study, merged: the unsharded files byte for byte.
    let shards: Vec<PathBuf> = (0..3).map(|k| tmp.path().join(format!("shard{k}"))).collect();
    for (k, d) in shards.iter().enumerate() {
        harness::cli::robust::run(robust_args(&s, d, "a1=20%", Some(&format!("{k}/3")))).unwrap();
    }
    let merged = tmp.path().join("merged");
    // Given in another order: the result does not depend on it.
    harness::experiment::study::merge(&merged, &[shards[2].clone(), shards[0].clone(), shards[1].clone()]).unwrap();
    for f in ["samples.csv", "summary.csv", "rms_cdf.svg", "robust.json"] {
        let (x, y) = (std::fs::read(relevant.join(f)).unwrap(), std::fs::read(merged.join(f)).unwrap());
        assert!(x == y, "{f}: merged differs from unsharded");
    }
    // A missing shard is refused, and nothing is written.
    let none = tmp.path().join("incomplete");
    let e = harness::experiment::study::merge(&none, &shards[..2]).unwrap_err();
    assert!(format!("{e:#}").contains("missing shard"), "{e:#}");
    assert!(!none.exists());
}

fn tune_args(extra: &[&str], out: &Path) -> harness::cli::tune::Args {
    let mut w = vec!["harness", "tune"];
    w.extend_from_slice(extra);
    let o = out.display().to_string();
    w.extend(["--out", o.as_str()]);
    let Sub::Tune(a) = TuneCommand::try_parse_from(&w).unwrap().cmd;
    let mut a = a;
    a.fmu_dir = Some(fmu_dir().to_path_buf());
    a
}

/// Each bad input: an error naming `needle`, and no file at all in the output directory.
fn refused(extra: &[&str], needles: &[&str]) {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("tuned.toml");
    let e = harness::cli::tune::run(tune_args(extra, &out)).unwrap_err();
    let msg = format!("{e:#}");
    for n in needles {
        assert!(msg.contains(n), "{extra:?}: `{msg}` lacks `{n}`");
    }
    assert_eq!(files(tmp.path()), Vec::<String>::new(), "{extra:?} left files");
}

#[test]
fn bad_input_is_named_and_leaves_no_file() {
    refused(&["--controller", "FOSMC", "--free", "lambdaa=1:10"], &["lambdaa", "lambda"]);
    refused(&["--controller", "FOSMC", "--free", "lambda=10:1"], &["lambda=10:1", "LO = 10", "below HI"]);
    refused(&["--controller", "FOSMC", "--free", "lambda=5:5"], &["lambda=5:5", "below HI"]);
    refused(&["--controller", "PID", "--free", "kp=0:inf"], &["kp=0:inf", "finite"]);
    refused(&["--controller", "PID", "--free", "kp=NaN:1"], &["kp=NaN:1", "finite"]);
    // The controller FMU declares N in [1, 20].
    refused(&["--controller", "FOSMC", "--free", "N=0:30"], &["N=0:30", "declared range of `N` [1, 20]"]);
    refused(&["--controller", "PID", "--budget", "0"], &["--budget", "0"]);
    refused(&["--controller", "FOSCM"], &["FOSCM", "did you mean FOSMC"]);
    refused(&["--controller", "PID", "--robust", "4", "--spread", "a1=-10%"], &["a1=-10%", "negative"]);
    refused(&["--controller", "PID", "--robust", "4", "--spread", "a1=10"], &["a1=10", "%"]);
    refused(&["--controller", "PID", "--robust", "4", "--spread", "a11=10%"], &["a11", "a1"]);

    // robust: a shard K >= N, a negative spread, an unknown parameter: errors, and no directory.
    let tmp = tempfile::tempdir().unwrap();
    let s = scenario(tmp.path(), "");
    for (spread, shard, needles) in [
        ("a1=10%", Some("3/3"), vec!["--shard", "3/3", "below N"]),
        // 7 samples: shard 8 of 9 would hold none (an empty shard's summaries would be NaN).
        ("a1=10%", Some("8/9"), vec!["--shard 8/9", "7 samples has none in shard 8", "at most 7 shards"]),
        ("a1=-5%", None, vec!["a1=-5%", "negative"]),
        ("alph=5%", None, vec!["alph", "alpha"]),
    ] {
        let out = tmp.path().join("out");
        let e = harness::cli::robust::run(robust_args(&s, &out, spread, shard)).unwrap_err();
        let msg = format!("{e:#}");
        for n in needles {
            assert!(msg.contains(n), "`{msg}` lacks `{n}`");
        }
        assert!(!out.exists(), "{spread} {shard:?} left {}", out.display());
    }
    assert_eq!(files(tmp.path()), ["s.toml"]);

    // Through the binary: a non-zero exit status and the message on stderr.
    let exe = env!("CARGO_BIN_EXE_harness");
    let out = tmp.path().join("t.toml");
    let r = std::process::Command::new(exe)
        .args(["tune", "--controller", "PID", "--free", "kd=1:0.5", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("kd=1:0.5"), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(!out.exists());
}

#[test]
fn controller_params_reach_run_and_package() {
    let tmp = tempfile::tempdir().unwrap();
    let tuned = repo().join("scenarios/tuned/smc.toml");
    let table = tune::read_controller_params(&tuned).unwrap();
    // The scenario key and the [controller] table with the same values run the same loop.
    let by_key = scenario(tmp.path(), &format!("controller_params = {:?}\n", tuned.display().to_string()));
    let by_table = tmp.path().join("t.toml");
    let mut text = std::fs::read_to_string(&by_key)
        .unwrap()
        .replace(&format!("controller_params = {:?}\n", tuned.display().to_string()), "");
    text += "[controller]\n";
    for (k, v) in &table {
        text += &format!("{k} = {v}\n");
    }
    std::fs::write(&by_table, text).unwrap();
    let fmus = LoadedFmus::load(&fmu_dir().join("PiezoStage.fmu"), &fmu_dir().join("StageController.fmu")).unwrap();
    let run = |p: &Path| {
        let s = harness::experiment::Scenario::load(p).unwrap();
        let p = prepare(&s, &PlantArgs::default(), Some(&fmus)).unwrap();
        run_prepared(&p, &RunOptions::default()).unwrap().summary
    };
    let (a, b) = (run(&by_key), run(&by_table));
    assert_eq!(a.metrics, b.metrics);
    let plain = scenario(tmp.path(), "");
    assert_ne!(run(&plain).metrics, a.metrics, "the tuned SMC differs from the default FOSMC");

    // package --controller-params: the tuned values are the StageController's start values.
    let out = tmp.path().join("fmu");
    harness::cli::package::package(&harness::cli::package::Args {
        out_dir: Some(out.clone()),
        debug: cfg!(debug_assertions),
        controller_params: Some(tuned.clone()),
        ..Default::default()
    })
    .unwrap();
    let fmu = harness::fmu::Fmu::load(out.join("StageController.fmu"), &Default::default()).unwrap();
    for (k, v) in &table {
        let start = fmu.variable(k).unwrap().start.unwrap().as_f64();
        match v {
            toml::Value::Float(f) => assert_eq!(start, *f, "{k}"),
            toml::Value::String(s) => assert_eq!((k.as_str(), s.as_str(), start), ("algorithm", "SMC", 2.0)),
            _ => panic!("{k} = {v}"),
        }
    }
    // A bad table fails packaging and writes nothing.
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&bad, "[controller]\nalgorithm = \"SMC\"\nsmc_etta = 0.3\n").unwrap();
    let out2 = tmp.path().join("fmu2");
    let e = harness::cli::package::package(&harness::cli::package::Args {
        out_dir: Some(out2.clone()),
        debug: cfg!(debug_assertions),
        controller_params: Some(bad),
        no_build: true,
        ..Default::default()
    })
    .unwrap_err();
    assert!(format!("{e:#}").contains("smc_etta"), "{e:#}");
    assert!(!out2.exists());
}

#[test]
fn robust_tuning_same_files_for_any_thread_count_records_every_seed_and_stage() {
    let tmp = tempfile::tempdir().unwrap();
    // SMC (2 free parameters, population 6): the start and two generations per seed, on the
    // nominal stage and 2 training stages of the committed uncertainty set.
    let (a, b) = (tmp.path().join("one"), tmp.path().join("two"));
    let mk = |dir: &Path, jobs| {
        let mut o = TuneOptions::new("SMC", &dir.join("tuned.toml"));
        o.fmu_dir = fmu_dir().to_path_buf();
        o.budget = 13;
        o.stages = Some(2);
        o.seeds = vec![1, 2];
        o.jobs = Some(jobs);
        o.recorded_out = Some(PathBuf::from("tuned.toml"));
        o
    };
    let (oa, ob) = (mk(&a, 1), mk(&b, 2));
    let (ra, rb) = (tune::tune(&oa).unwrap(), tune::tune(&ob).unwrap());
    tune::write_outputs(&ra, &oa).unwrap();
    tune::write_outputs(&rb, &ob).unwrap();
    for f in ["tuned.toml", "tuned.history.csv", "tuned.convergence.svg"] {
        assert!(
            std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
            "{f} differs between one thread and two"
        );
    }
    let file = tune::read_tuned(&a.join("tuned.toml")).unwrap();
    let t = &file.tune;
    assert_eq!(t.training_mode, "uncertainty");
    assert_eq!(t.uncertainty, "scenarios/uncertainty.toml");
    assert_eq!(t.seeds, [1, 2]);
    assert_eq!(t.seed_run.iter().map(|s| (s.seed, s.evaluations)).collect::<Vec<_>>(), [(1, 13), (2, 13)]);
    // The kept seed is the one with the lower training cost, and its values are the [controller]'s.
    let kept = t.seed_run.iter().min_by(|x, y| x.final_cost.total_cmp(&y.final_cost)).unwrap();
    assert_eq!((t.seed, t.final_cost), (kept.seed, kept.final_cost));
    for (f, v) in ra.problem.free.iter().zip(&kept.values) {
        assert_eq!(file.controller[&f.name].as_float(), Some(*v));
    }
    // The stages it was scored on: the nominal one and train 0, 1 with every drawn value, split and seed.
    assert_eq!(
        t.stage.iter().map(|s| format!("{} {}", s.split, s.index)).collect::<Vec<_>>(),
        ["nominal 0", "train 0", "train 1"]
    );
    assert!(t.stage[1..].iter().all(|s| s.seed == 1 && s.names.len() == 11 && s.values.len() == 11));
    // The cost is the p90 of the stage costs (type 7 over 3: 0.2 of the way from the middle to the
    // largest) when feasible, and more than every feasible cost when not.
    let best = ra.best_record();
    if best.evaluation.feasible() {
        let mut c = best.evaluation.sample_costs.clone();
        c.sort_by(f64::total_cmp);
        assert!((best.evaluation.cost - (c[1] + 0.8 * (c[2] - c[1]))).abs() < 1e-12, "{:?}", best.evaluation);
    }
    let all: Vec<&tune::Evaluation> = ra.runs.iter().flat_map(|r| r.records.iter().map(|x| &x.evaluation)).collect();
    let worst_feasible = all.iter().filter(|e| e.feasible()).map(|e| e.cost).fold(f64::NEG_INFINITY, f64::max);
    for e in all.iter().filter(|e| e.infeasible.is_some()) {
        assert!(e.cost > worst_feasible && e.cost >= 100.0, "{e:?}");
    }
    // The history: each seed's rows with its seed column.
    let hist = std::fs::read_to_string(a.join("tuned.history.csv")).unwrap();
    assert!(hist.lines().next().unwrap().ends_with(",smc_lambda,smc_eta,seed,restart,raced,feasible,runs"));
    assert_eq!(hist.lines().filter(|l| l.split(',').nth(8) == Some("2")).count(), 13);
}

#[test]
fn racing_bounds_and_infeasible_costs() {
    use tune::{infeasible_cost, quantile_lower_bound};
    // The p90 of 17 values (between the third and second largest) is bounded by the same
    // interpolation of any subset's third and second largest: below the quantile, and equal to it
    // once the three largest are known.
    let all: Vec<f64> = (0..17).map(|i| ((i * 7) % 17) as f64).collect();
    let q = harness::experiment::metrics::quantile(&all, 0.9);
    assert_eq!(q, 14.0 + 0.4);
    let mut exact_from = None;
    for k in 3..=17 {
        let lb = quantile_lower_bound(&all[..k], 17, 0.9).unwrap();
        assert!(lb <= q, "{k}: {lb} > {q}");
        if lb == q && exact_from.is_none() {
            exact_from = Some(k);
        }
    }
    // 14, 15 and 16 are 7 i mod 17 for i = 2, 7 and 12: all known from the 13th value on.
    assert_eq!(exact_from, Some(13));
    let hardest_first: Vec<f64> = (0..17).rev().map(f64::from).collect();
    assert_eq!(quantile_lower_bound(&hardest_first[..3], 17, 0.9), Some(q));
    assert_eq!(quantile_lower_bound(&all[..2], 17, 0.9), None);
    assert_eq!(quantile_lower_bound(&all, 17, 1.0), Some(16.0));
    assert_eq!(quantile_lower_bound(&[f64::INFINITY, 3.0, f64::INFINITY], 17, 0.9), Some(f64::INFINITY));
    // An infeasible candidate costs more the sooner it fails and the worse it fails.
    let failed = |v| harness::experiment::metrics::Term {
        value: v,
        normalised: 1.0,
        chattering: 0.0,
        saturation: 0.0,
        failed: Some("x".into()),
    };
    assert!(infeasible_cost(0, 68, &failed(150.0)) > infeasible_cost(10, 68, &failed(150.0)));
    assert!(infeasible_cost(10, 68, &failed(180.0)) > infeasible_cost(10, 68, &failed(150.0)));
    assert!(infeasible_cost(67, 68, &failed(100.0)) > 100.0);
    assert!(infeasible_cost(0, 68, &failed(f64::NAN)) <= 200.0);
}

#[test]
fn outputs_never_replace_inputs_and_numbers_are_checked_before_the_work() {
    let tmp = tempfile::tempdir().unwrap();
    // The scenario's own controller_params file, and the FMU directory's controller FMU, as --out.
    let params = tmp.path().join("params.toml");
    std::fs::write(&params, "[controller]\nalgorithm = \"FOSMC\"\n").unwrap();
    let s = scenario(
        tmp.path(),
        &format!(
            "controller_params = {:?}\n[reference]\nkind = \"sine\"\nfrequency_hz = 50.0\n",
            params.display().to_string()
        ),
    );
    let before = std::fs::read(&params).unwrap();
    let sc = s.display().to_string();
    let e = harness::cli::tune::run(tune_args(&["--controller", "FOSMC", "--nominal", "--scenario", &sc], &params))
        .unwrap_err();
    assert!(format!("{e:#}").contains("is an input of this command"), "{e:#}");
    assert_eq!(std::fs::read(&params).unwrap(), before, "the input is as it was");
    let fmu = fmu_dir().join("StageController.fmu");
    let fmu_before = std::fs::read(&fmu).unwrap();
    let e = harness::cli::tune::run(tune_args(&["--controller", "FOSMC", "--nominal"], &fmu)).unwrap_err();
    assert!(format!("{e:#}").contains("is an input of this command"), "{e:#}");
    assert!(std::fs::read(&fmu).unwrap() == fmu_before);
    // Numbers out of range are refused before anything runs, and nothing is written.
    refused(&["--controller", "PID", "--seed", "18446744073709551615"], &["18446744073709551615", "above"]);
    refused(&["--controller", "PID", "--budget", "9223372036854775808"], &["--budget", "more than"]);
    refused(&["--controller", "PID", "--robust", "100000000"], &["--robust", "more than"]);
    refused(&["--controller", "PID", "--free", "kp=0.1:1", "--free", "kp=0.2:2"], &["kp", "given twice"]);
    refused(&["--controller", "PID", "--robust", "4", "--spread", "m_load=10%"], &["m_load", "is 0"]);
    let e = TuneCommand::try_parse_from([
        "harness",
        "tune",
        "--controller",
        "PID",
        "--nominal",
        "--percentile",
        "50",
        "--out",
        "x.toml",
    ])
    .err()
    .expect("refused");
    assert!(e.to_string().contains("--percentile") && e.to_string().contains("--nominal"), "{e}");
}

#[test]
fn tunes_three_outputs_are_replaced_together_or_not_at_all() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("tuned.toml");
    std::fs::write(&out, "earlier").unwrap();
    std::fs::write(tmp.path().join("tuned.convergence.svg"), "earlier svg").unwrap();
    // The history's place is taken by a directory: the result cannot be written whole.
    std::fs::create_dir(tmp.path().join("tuned.history.csv")).unwrap();
    let mut o = options("PID", &out, 1);
    o.recorded_out = None;
    let r = tune::tune(&o).unwrap();
    let e = tune::write_outputs(&r, &o).unwrap_err();
    let msg = format!("{e:#}");
    assert!(msg.contains("tuned.history.csv") && msg.contains("not a regular file"), "{msg}");
    let tail = msg.replace(&tmp.path().display().to_string(), "DIR");
    assert!(!tail.contains(".tmp"), "the error names the output, not a temporary file: {msg}");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "earlier");
    assert_eq!(std::fs::read_to_string(tmp.path().join("tuned.convergence.svg")).unwrap(), "earlier svg");
    assert_eq!(files(tmp.path()), ["tuned.convergence.svg", "tuned.history.csv", "tuned.toml"]);
}

#[test]
fn merge_refuses_shards_of_edited_inputs_and_rows_no_run_writes() {
    let tmp = tempfile::tempdir().unwrap();
    let s = scenario(tmp.path(), "[reference]\nkind = \"sine\"\nfrequency_hz = 50.0\n[plant]\nflexure = false\n");
    let (a, b) = (tmp.path().join("s0"), tmp.path().join("s1"));
    harness::cli::robust::run(robust_args(&s, &a, "a1=20%", Some("0/2"))).unwrap();
    // The scenario is edited in place before the second shard: the same path, another study.
    let text = std::fs::read_to_string(&s).unwrap().replace("frequency_hz = 50.0", "frequency_hz = 5.0");
    std::fs::write(&s, text).unwrap();
    harness::cli::robust::run(robust_args(&s, &b, "a1=20%", Some("1/2"))).unwrap();
    let m = tmp.path().join("merged");
    let e = harness::experiment::study::merge(&m, &[a.clone(), b.clone()]).unwrap_err();
    assert!(format!("{e:#}").contains("s.toml") && format!("{e:#}").contains("differs in content"), "{e:#}");
    assert!(!m.exists());
    // A tampered row (a negative RMS) is refused by name and line.
    let c = a.join("samples.csv");
    let t = std::fs::read_to_string(&c).unwrap();
    let mut lines: Vec<String> = t.lines().map(str::to_string).collect();
    let mut f: Vec<String> = lines[1].split(',').map(str::to_string).collect();
    f[3] = "-1.0".into();
    lines[1] = f.join(",");
    std::fs::write(&c, lines.join("\n") + "\n").unwrap();
    let e = harness::experiment::study::read_study(&a).unwrap_err();
    assert!(format!("{e:#}").contains("line 2") && format!("{e:#}").contains("not a row"), "{e:#}");
}

/// A deterministic standard normal deviate stream (splitmix64 and Box-Muller).
fn normals(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    let mut next = move || {
        s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    move || {
        let (u1, u2) = (next().max(1e-300), next());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// Candidates around `centre` (values), `sigma` in the normalised coordinates.
fn around(free: &[tune::FreeParam], centre: &[f64], sigma: f64, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut g = normals(seed);
    (0..n).map(|_| free.iter().zip(centre).map(|(f, &v)| f.value(f.z(v) + sigma * g())).collect()).collect()
}

/// Share of the pairs of `a` that `b` orders alike (1: the same ranking).
fn concordance(a: &[f64], b: &[f64]) -> f64 {
    let (mut same, mut all) = (0usize, 0usize);
    for i in 0..a.len() {
        for j in i + 1..a.len() {
            all += 1;
            if (a[i] - a[j]) * (b[i] - b[j]) > 0.0 {
                same += 1;
            }
        }
    }
    same as f64 / all as f64
}

/// The default training windows (one period after a short settling time) against the paper
/// suite's (twice the steps), on 48 FOSMC candidates: 24 spread around Table 1's gains, 24 close
/// to the committed tuned ones. Tolerances: the same verdict (feasible or not) for every
/// candidate; near the optimum, where the selection happens, each cost within ln(1.03) of the
/// full windows' (a term is the log of an RMS, and a held-out noise seed moves the RMS by up to
/// 3 %: the windows must move the cost less than another noise realisation does); and the
/// candidates ranked alike (CMA-ES uses the ranks alone) in at least 95 % of the pairs.
#[test]
fn short_training_windows_score_candidates_as_the_full_ones_do() {
    use rayon::prelude::*;
    let problem = |w| {
        let mut o = TuneOptions::new("FOSMC", Path::new("unused.toml"));
        o.fmu_dir = fmu_dir().to_path_buf();
        o.windows = w;
        o.problem().unwrap()
    };
    let (full, short) = (problem(tune::TrainingWindows::Full), problem(tune::TrainingWindows::Short));
    let tuned = tune::read_tuned(&repo().join("scenarios/tuned/fosmc.toml")).unwrap();
    let best: Vec<f64> = full.free.iter().map(|f| tuned.controller[&f.name].as_float().unwrap()).collect();
    let x0 = full.initial_values().unwrap();
    for (near, cands) in [(false, around(&full.free, &x0, 0.15, 24, 1)), (true, around(&full.free, &best, 0.03, 24, 2))]
    {
        let ev: Vec<(tune::Evaluation, tune::Evaluation)> =
            cands.par_iter().map(|x| (full.evaluate(x), short.evaluate(x))).collect();
        let feasible = ev.iter().filter(|(a, _)| a.feasible()).count();
        assert!(feasible >= 4, "the candidates include feasible ones: {feasible}");
        assert!(feasible < ev.len() || near, "and infeasible ones");
        for (i, (a, b)) in ev.iter().enumerate() {
            assert_eq!(a.feasible(), b.feasible(), "candidate {i}: {:?} vs {:?}", a.infeasible, b.infeasible);
        }
        let (a, b): (Vec<f64>, Vec<f64>) =
            ev.iter().filter(|(a, _)| a.feasible()).map(|(a, b)| (a.cost, b.cost)).unzip();
        let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        let c = concordance(&a, &b);
        eprintln!(
            "near the optimum {near}: {feasible} feasible of 24, |cost difference| <= {worst:.4}, concordance {c:.3}"
        );
        if near {
            assert!(worst <= 1.03f64.ln(), "{a:?} vs {b:?}");
        }
        assert!(c >= 0.95, "{a:?} vs {b:?}");
    }
}
