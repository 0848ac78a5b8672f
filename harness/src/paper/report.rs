//! DIR/report.md: our tables beside the paper's, the improvement percentages the paper quotes
//! computed from our runs, a chattering figure per controller, and what matches and what does not.
use std::fmt::Write as _;

use super::{
    loaded_f_n, Gains, Group, SuiteResults, CONTROLLERS, FREQUENCIES, LOAD_CONTROLLERS, PAPER_CONTROLLERS, PAYLOADS_G,
    TRIANGLE_CONTROLLERS, TUNED_CONTROLLERS,
};

/// The paper's Table 2: (controller, f Hz, RMS µm, MAX %).
pub const PAPER_TABLE2: [(&str, f64, f64, f64); 9] = [
    ("PID", 1.0, 0.4772, 2.64),
    ("PID", 50.0, 0.9100, 4.46),
    ("PID", 100.0, 1.1520, 5.81),
    ("SMC", 1.0, 0.1503, 1.07),
    ("SMC", 50.0, 0.7133, 3.34),
    ("SMC", 100.0, 0.7766, 5.04),
    ("FOSMC", 1.0, 0.0064, 0.19),
    ("FOSMC", 50.0, 0.1409, 0.76),
    ("FOSMC", 100.0, 0.4704, 2.48),
];
/// Section 5.2: triangle RMS (SMC, FOSMC) and sliding-surface bounds (SMC, FOSMC), µm.
pub const PAPER_TRIANGLE_RMS: (f64, f64) = (0.0331, 0.0109);
pub const PAPER_SIGMA_BOUND: (f64, f64) = (0.8446, 0.4775);
/// Section 5.3: fluctuation of MA and RMS over the payloads at 100 Hz, ± µm.
pub const PAPER_LOAD_FLUCT_100HZ: (f64, f64) = (0.0041, 0.0059);
/// The improvements the abstract quotes at 100 Hz: FOSMC vs PID, vs SMC (RMS, %).
pub const PAPER_IMPROVEMENT_100HZ: (f64, f64) = (59.17, 39.42);

pub fn paper_table2(c: &str, f: f64) -> Option<(f64, f64)> {
    PAPER_TABLE2.iter().find(|r| r.0 == c && r.1 == f).map(|r| (r.2, r.3))
}

/// (a - b) / a in percent: how much smaller b is than a.
pub fn improvement(a: f64, b: f64) -> f64 {
    100.0 * (a - b) / a
}

/// The paper's controllers sorted by RMS error at frequency f, best first.
pub fn ranking(r: &SuiteResults, f: f64) -> Vec<(&'static str, f64)> {
    let mut v: Vec<(&'static str, f64)> = PAPER_CONTROLLERS
        .iter()
        .filter_map(|c| r.find(Group::Table2, c, Some(f), 0.0).map(|x| (*c, x.summary().metrics.rms_um)))
        .collect();
    v.sort_by(|a, b| a.1.total_cmp(&b.1));
    v
}

fn rms(r: &SuiteResults, g: Group, c: &str, f: Option<f64>, m: f64) -> f64 {
    r.find(g, c, f, m).map_or(f64::NAN, |x| x.summary().metrics.rms_um)
}

/// Half the spread (max - min)/2 of a controller's load runs at frequency f: (MA, RMS).
pub fn load_fluctuation(r: &SuiteResults, controller: &str, f: f64) -> (f64, f64) {
    let (mut ma, mut rm) = (Vec::new(), Vec::new());
    for m in PAYLOADS_G {
        if let Some(x) = r.find(Group::Load, controller, Some(f), m) {
            ma.push(x.summary().metrics.ma_um);
            rm.push(x.summary().metrics.rms_um);
        }
    }
    let half = |v: &[f64]| {
        let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        (hi - lo) / 2.0
    };
    (half(&ma), half(&rm))
}

pub fn report(
    r: &SuiteResults,
    robustness: &[crate::experiment::robust::SummaryRow],
    ablation: &[super::ablation::AblationRow],
) -> String {
    let mut s = String::new();
    header_section(&mut s, r);
    body(&mut s, r, robustness, ablation, true);
    s
}

/// Every section after the header; the list of figures only where the figures are beside it.
fn body(
    w: &mut String,
    r: &SuiteResults,
    robustness: &[crate::experiment::robust::SummaryRow],
    ablation: &[super::ablation::AblationRow],
    figures: bool,
) {
    stage_section(w, r);
    let all_match = table2_section(w, r);
    improvement_section(w, r);
    chattering_section(w, r);
    let bounds = triangle_section(w, r);
    payload_section(w, r);
    *w += &super::disturbance::section(r);
    if !r.tuned.is_empty() {
        tuned_sections(w, r, robustness, ablation);
    }
    if figures {
        figures_section(w, r);
    }
    matches_section(w, r, all_match, bounds);
}

/// The heading above which a results page is the same on every machine (CI compares it).
pub const TIMINGS_HEADING: &str = "## Timings of this run";

/// DIR/results.md, the repository's docs/results.md (`harness paper --docs`): the report's
/// sections, then the timings of the run (the only part that depends on the machine) and, given a
/// `harness bench --json` file, its figures.
pub fn results_page(
    r: &SuiteResults,
    robustness: &[crate::experiment::robust::SummaryRow],
    ablation: &[super::ablation::AblationRow],
    bench: Option<&serde_json::Value>,
) -> String {
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(w, "# Results\n");
    let _ = writeln!(
        w,
        "Written by `harness paper{} --docs docs/results.md`: every figure on this page comes from that run, none is \
         typed by hand. CI runs the same command and fails when anything above \"{}\" differs from the committed \
         page. The run's files are in its output directory (`results/paper/` by default): the CSV files named below, \
         and `report.md`, which also lists the figures. Back to the [README](../README.md).\n",
        if r.options.quick { " --quick" } else { "" },
        TIMINGS_HEADING.trim_start_matches("## ")
    );
    body(w, r, robustness, ablation, false);
    timings_section(w, r, bench);
    s
}

/// How long the run took, on what; the bench's figures when given.
fn timings_section(w: &mut String, r: &SuiteResults, bench: Option<&serde_json::Value>) {
    let _ = writeln!(w, "{TIMINGS_HEADING}\n");
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let _ = writeln!(
        w,
        "On {} (UTC), a machine with {cores} core(s): {} runs in {:.2} s of simulation wall time on {} worker \
         thread(s), plant endpoint {}.\n",
        crate::util::utc_date(),
        r.runs.len(),
        r.wall_s,
        r.threads,
        r.endpoint
    );
    let Some(b) = bench else {
        let _ = writeln!(w, "No `harness bench` figures (`--bench FILE`, a `harness bench --json` file, adds them).");
        return;
    };
    let f = |k: &str| b.get(k).and_then(serde_json::Value::as_f64);
    let show = |v: Option<f64>, digits: usize| v.map_or("-".to_string(), |v| format!("{v:.digits$}"));
    let _ = writeln!(
        w,
        "`harness bench --json`, given with `--bench` ({} steps per loop, best of {} repetitions; docs/benchmarks.md \
         says what each figure measures):\n",
        show(f("steps"), 0),
        show(f("repetitions"), 0)
    );
    let _ = writeln!(w, "| figure | value | target |\n|---|---|---|");
    for (key, what, digits, target) in BENCH_ROWS {
        let _ = writeln!(w, "| {what} (`{key}`) | {} | {target} |", show(f(key), *digits));
    }
}

/// The bench figures of a results page: key, what it is, digits, target.
const BENCH_ROWS: &[(&str, &str, usize, &str)] = &[
    ("fmu_steps_per_s", "closed loop through the core and the FMUs, steps/s", 0, ""),
    ("direct_steps_per_s", "the same loop calling the models directly, steps/s", 0, ""),
    ("ratio", "FMU / direct time per step, best of each", 3, "<= 1.3"),
    ("ratio_median_pair", "FMU / direct, median over back-to-back pairs", 3, ""),
    ("floor_ratio", "the six FMI calls alone (no core) / direct", 3, ""),
    ("core_over_floor", "FMU loop / the calls alone: the core's share", 3, ""),
    ("record_overhead", "recording every row to CSV, over the loop without", 3, "<= 1.10"),
    ("record_writer_rows_per_s", "the trace writer alone, rows/s", 0, ""),
    ("isolated_steps_per_s", "both FMUs isolated in one child process, steps/s", 0, ">= 1 M"),
    ("isolated_ratio", "isolated over in process", 3, ">= 0.25"),
    ("tune_evals_per_s", "tuner evaluations per second (nominal training set)", 1, ""),
    ("tune_speedup", "tuner speed-up over one thread", 2, ">= 1.8"),
    ("robust_tune_s", "robust tune of FOSMC, s (budget below)", 1, "<= 120 at budget 2000"),
    ("robust_tune_budget", "the robust tune's budget, evaluations", 0, ""),
    ("robust_tune_runs_per_eval", "runs per evaluation of 68 (racing)", 1, ""),
    ("paper_suite_s", "the paper suite inside the bench, s", 2, ""),
];

/// The title, how the run was made, and what it lacks (partial, skipped experiments).
fn header_section(w: &mut String, r: &SuiteResults) {
    let o = &r.options;
    let _ = writeln!(w, "# The paper's experiments on the FMUs\n");
    let _ = writeln!(
        w,
        "Produced by `harness paper{}` ({} runs, plant endpoint: {}, {} worker thread(s), {:.2} s of simulation wall time). \
         Paper: Xu, Wang, Zhou, Tian, fractional-order sliding mode control of a piezoelectric nanopositioning stage, \
         section 5. Every number below comes from this run; the paper's values are quoted beside them.\n",
        if o.quick { " --quick" } else { "" },
        r.runs.len(),
        r.endpoint,
        r.threads,
        r.wall_s
    );
    if r.partial() {
        let _ = writeln!(
            w,
            "**This report is partial**: the suite was interrupted or a run stopped early ({} runs not started); \
             its tables hold the runs that completed.\n",
            r.skipped.len()
        );
    }
    if !r.skipped_experiments.is_empty() {
        let _ = writeln!(w, "**Experiments not run on this plant** (`{}`):\n", r.endpoint);
        for (name, why) in &r.skipped_experiments {
            let _ = writeln!(w, "- {name}: {why}");
        }
        let _ = writeln!(w);
    }
}

/// The simulated stage: the controller's model, the plant's mismatch, flexure, noise, converters, delay.
fn stage_section(w: &mut String, r: &SuiteResults) {
    let o = &r.options;
    let st = &o.stage;
    let _ = writeln!(w, "## The simulated stage\n");
    let model = match &o.params {
        Some(p) => format!("the identified parameters of `{}`", p.display()),
        None => {
            "the nominal set of docs/design.md, \"The nominal stage\" (a0 = -2000 1/s, a1 = 6140, a2 = 3380 µm/(V s), alpha = 0.30 1/V)"
                .into()
        }
    };
    let _ = writeln!(
        w,
        "The controller's internal model uses {model}. The plant is deliberately not that model \
         (docs/design.md, \"The credible stage of `harness paper`\"), so no controller is tested against its own model:\n\n\
         - model mismatch: plant a1 = {:.2} x, a2 = {:.2} x, alpha = {:.2} x the controller's values;\n\
         - flexure mode {}: f_n = {} Hz unloaded, zeta = {}, f_n / sqrt(1 + m_load / m_eff) with m_eff = {} kg \
           ({:.0} Hz at 500 g);\n\
         - sensor noise {} nm RMS (white, Gaussian, seed {}), {}-bit DAC over 0-10 V, {}-bit ADC over -40..40 µm;\n\
         - {} sample(s) of computation delay between the controller and the DAC;\n\
         - controllers at their FMU defaults: Table 1's gains; FOSMC on the fractional-PI surface with lambda = 10 \
           (Table 1's lambda = 2000 diverges with the literal surface, \"FOSMC surface\" in docs/design.md), Oustaloup filter with \
           the standard gain (\"Oustaloup gain\"); SMC sigma = e + lambda int e (\"SMC's surface and eta\"); PID in the per-sample form (\"PID form\"); AFOSMC is that FOSMC \
           plus the adaptive term at its FMU defaults (gamma = 6.4e4 1/s^2, delta_a = 0.02 µm, kappa = 0.1; docs/fmus.md).\n\n\
         Sample time 0.1 ms. Metrics (eqs. 41-43) on e = x_d - x as the sensor reports it, over the run minus its first \
         period of the reference (1 Hz: {} s runs; 50 and 100 Hz: {} s; triangle: {} s); MAX % is max|e| / 36 µm.\n",
        st.a1_factor,
        st.a2_factor,
        st.alpha_factor,
        if st.flexure { "on" } else { "off" },
        st.f_n_hz,
        st.zeta,
        st.m_eff_kg,
        loaded_f_n(st, 500.0),
        st.noise_rms_nm,
        st.seed,
        st.dac_bits,
        st.adc_bits,
        st.delay_samples,
        super::duration(Some(1.0), o.quick),
        super::duration(Some(50.0), o.quick),
        super::duration(None, o.quick),
    );

    if r.endpoint.starts_with("comedi") {
        let _ = writeln!(
            w,
            "**Endpoint `{}`:** the plant options above (mismatch, flexure, noise, converters, payload) are parameters of \
             the simulated plant (the plant FMU, directly or behind the emulated DAQ); with real hardware they do not apply: \
             the stage is what it is. The computation delay and the controller settings still do.\n",
            r.endpoint
        );
    }
}

/// Table 2 and the ranking per frequency; whether every ranking is the paper's.
fn table2_section(w: &mut String, r: &SuiteResults) -> bool {
    let _ = writeln!(w, "## Table 2: sinusoidal tracking (`table2.csv`, Figs. 7-10)\n");
    let _ = writeln!(
        w,
        "| controller | f (Hz) | RMS ours (µm) | RMS paper (µm) | MAX ours (%) | MAX paper (%) | MA ours (µm) |"
    );
    let _ = writeln!(w, "|---|---|---|---|---|---|---|");
    for c in CONTROLLERS {
        for f in FREQUENCIES {
            if let Some(x) = r.find(Group::Table2, c, Some(f), 0.0) {
                let m = &x.summary().metrics;
                let (pr, pm) = match paper_table2(c, f) {
                    Some((a, b)) => (format!("{a:.4}"), format!("{b:.2}")),
                    None => ("-".into(), "-".into()),
                };
                let _ =
                    writeln!(w, "| {c} | {f} | {:.4} | {pr} | {:.2} | {pm} | {:.4} |", m.rms_um, m.max_pct, m.ma_um);
            }
        }
    }
    let _ = writeln!(w);
    let mut all_match = true;
    for f in FREQUENCIES {
        let rk = ranking(r, f);
        let order: Vec<&str> = rk.iter().map(|x| x.0).collect();
        let same = order == ["FOSMC", "SMC", "PID"];
        all_match &= same;
        let afosmc = match (r.find(Group::Table2, "AFOSMC", Some(f), 0.0), rk.iter().find(|x| x.0 == "FOSMC")) {
            (Some(a), Some(fo)) => {
                let a = a.summary().metrics.rms_um;
                format!(
                    "; AFOSMC {a:.4} µm, {:.1} % {} FOSMC",
                    improvement(fo.1, a).abs(),
                    if a < fo.1 { "below" } else { "above" }
                )
            }
            _ => String::new(),
        };
        let _ = writeln!(
            w,
            "- {f} Hz: ranking by RMS {} ({}; the paper: FOSMC < SMC < PID){afosmc}.",
            order.join(" < "),
            if same { "same as the paper" } else { "differs from the paper" }
        );
    }
    let _ = writeln!(w);
    all_match
}

/// FOSMC's improvement in RMS over PID and SMC, ours beside the paper's.
fn improvement_section(w: &mut String, r: &SuiteResults) {
    let _ = writeln!(w, "## Improvement of FOSMC in RMS error\n");
    let _ = writeln!(w, "| f (Hz) | vs PID ours | vs SMC ours | paper vs PID | paper vs SMC |");
    let _ = writeln!(w, "|---|---|---|---|---|");
    for f in FREQUENCIES {
        let (p, sm, fo) = (
            rms(r, Group::Table2, "PID", Some(f), 0.0),
            rms(r, Group::Table2, "SMC", Some(f), 0.0),
            rms(r, Group::Table2, "FOSMC", Some(f), 0.0),
        );
        let (pp, ps, pf) = (
            paper_table2("PID", f).map_or(f64::NAN, |x| x.0),
            paper_table2("SMC", f).map_or(f64::NAN, |x| x.0),
            paper_table2("FOSMC", f).map_or(f64::NAN, |x| x.0),
        );
        let _ = writeln!(
            w,
            "| {f} | {:.2} % | {:.2} % | {:.2} % | {:.2} % |",
            improvement(p, fo),
            improvement(sm, fo),
            improvement(pp, pf),
            improvement(ps, pf)
        );
    }
    let _ = writeln!(
        w,
        "\nThe abstract's figures are the 100 Hz row of the paper's columns ({:.2} % and {:.2} %).\n",
        PAPER_IMPROVEMENT_100HZ.0, PAPER_IMPROVEMENT_100HZ.1
    );
}

/// The chattering figure per controller and reference.
fn chattering_section(w: &mut String, r: &SuiteResults) {
    let _ = writeln!(w, "## Chattering (`chattering.csv`)\n");
    let _ = writeln!(
        w,
        "Total variation of the applied control voltage per second, sum |u(k+1) - u(k)| / T over the metric window (V/s). \
         A smooth sine's own share is 4 A f / g: about 4 x 5.9 V x f, i.e. 23 V/s at 1 Hz, 1.2 kV/s at 50 Hz, 2.3 kV/s at \
         100 Hz; anything above it is chattering or noise feed-through.\n"
    );
    let _ = writeln!(w, "| controller | 1 Hz | 50 Hz | 100 Hz | triangle |");
    let _ = writeln!(w, "|---|---|---|---|---|");
    for c in CONTROLLERS {
        let tv = |f: Option<f64>, g: Group| {
            r.find(g, c, f, 0.0).map_or("-".to_string(), |x| format!("{:.1}", x.summary().tv_u_v_per_s))
        };
        let _ = writeln!(
            w,
            "| {c} | {} | {} | {} | {} |",
            tv(Some(1.0), Group::Table2),
            tv(Some(50.0), Group::Table2),
            tv(Some(100.0), Group::Table2),
            tv(None, Group::Triangle)
        );
    }
    let _ = writeln!(w);
}

/// The complex triangular wave; the sliding surfaces' bounds (SMC, FOSMC).
fn triangle_section(w: &mut String, r: &SuiteResults) -> (f64, f64) {
    let _ = writeln!(w, "## Complex triangular wave (`triangle.csv`, Fig. 11)\n");
    let _ = writeln!(
        w,
        "Our definition (the paper only shows it): vertices 0, 20, 8, 36, 14, 28, 4, 16 µm, one every 0.2 s, periodic \
         (1.6 s), piecewise linear (piezo_models::trajectory::ComplexTriangle).\n"
    );
    let _ = writeln!(
        w,
        "| controller | RMS ours (µm) | RMS paper (µm) | max abs(sigma) ours (µm) | sigma bound paper (µm) |"
    );
    let _ = writeln!(w, "|---|---|---|---|---|");
    let mut bounds = (f64::NAN, f64::NAN);
    for c in TRIANGLE_CONTROLLERS {
        if let Some(x) = r.find(Group::Triangle, c, None, 0.0) {
            let sm = x.summary();
            let paper = match c {
                "SMC" => Some((PAPER_TRIANGLE_RMS.0, PAPER_SIGMA_BOUND.0)),
                "FOSMC" => Some((PAPER_TRIANGLE_RMS.1, PAPER_SIGMA_BOUND.1)),
                _ => None,
            };
            match c {
                "SMC" => bounds.0 = sm.sigma_max_um,
                "FOSMC" => bounds.1 = sm.sigma_max_um,
                _ => {}
            }
            let (pr, pb) = paper.map_or(("-".into(), "-".into()), |(a, b)| (format!("{a:.4}"), format!("+-{b:.4}")));
            let _ = writeln!(w, "| {c} | {:.4} | {pr} | +-{:.4} | {pb} |", sm.metrics.rms_um, sm.sigma_max_um);
        }
    }
    let _ = writeln!(
        w,
        "\nThe paper reports FOSMC narrowing the surface's bound by 43.46 %; ours: {:.2} %. The two surfaces are not \
         the same quantity (SMC: e + 2500 int e; FOSMC: e + 10 D^(-0.4) e), so the bounds compare magnitudes of different \
         signals, in the paper too.\n",
        improvement(bounds.0, bounds.1)
    );
    bounds
}

/// The payloads: RMS and MA per payload, the fluctuation over them.
fn payload_section(w: &mut String, r: &SuiteResults) {
    let o = &r.options;
    let st = &o.stage;
    let _ = writeln!(w, "## Payloads (`loads.csv`, Fig. 12), FOSMC and AFOSMC\n");
    let _ = writeln!(
        w,
        "| controller | payload (g) | f_n (Hz) | RMS 1 Hz | MA 1 Hz | RMS 50 Hz | MA 50 Hz | RMS 100 Hz | MA 100 Hz |"
    );
    let _ = writeln!(w, "|---|---|---|---|---|---|---|---|---|");
    for c in LOAD_CONTROLLERS {
        for m in PAYLOADS_G {
            let cell = |f: f64| {
                r.find(Group::Load, c, Some(f), m).map_or("- | -".to_string(), |x| {
                    let mm = &x.summary().metrics;
                    format!("{:.4} | {:.4}", mm.rms_um, mm.ma_um)
                })
            };
            let _ = writeln!(
                w,
                "| {c} | {m} | {:.0} | {} | {} | {} |",
                loaded_f_n(st, m),
                cell(1.0),
                cell(50.0),
                cell(100.0)
            );
        }
    }
    let _ = writeln!(
        w,
        "\n| controller | f (Hz) | MA fluctuation ours (+- µm) | RMS fluctuation ours (+- µm) | paper (FOSMC, 100 Hz) |"
    );
    let _ = writeln!(w, "|---|---|---|---|---|");
    for c in LOAD_CONTROLLERS {
        for f in FREQUENCIES {
            let (a, b) = load_fluctuation(r, c, f);
            let paper = if f == 100.0 && c == "FOSMC" {
                format!("+-{} / +-{}", PAPER_LOAD_FLUCT_100HZ.0, PAPER_LOAD_FLUCT_100HZ.1)
            } else {
                "-".into()
            };
            let _ = writeln!(w, "| {c} | {f} | {a:.4} | {b:.4} | {paper} |");
        }
    }
    let _ = writeln!(w, "\n(Fluctuation = half the spread, (max - min) / 2, over the six payloads.)\n");
}

/// The list of figures written.
fn figures_section(w: &mut String, r: &SuiteResults) {
    let _ = writeln!(w, "## Figures\n");
    let _ = writeln!(
        w,
        "- `fig7_sine_1hz.svg`, `fig8_sine_50hz.svg`, `fig9_sine_100hz.svg`: (a) tracking, (b) error, (c) control action, \
         (d) a 5 ms zoom on the control action (chattering);\n\
         - `fig10_rms_max.svg`: RMS and MAX bars per controller and frequency;\n\
         - `fig11_triangle.svg`: (a) tracking, (b) errors, (c) sliding surfaces;\n\
         - `fig12_loads.svg`: RMS and MA against the payload at 1, 50 and 100 Hz;\n\
         - `fig13_disturbance.svg`: error and AFOSMC's phi_hat through the phi and payload steps, phi_hat over the noise run;\n\
         - per-run traces: `traces/<run>.csv` (time, x_ref, x_meas, u, e, sigma; phi_hat for AFOSMC; `tuned_*` for the tuned gains);\n\
         - `robustness/rms_cdf.svg`: the Monte Carlo's RMS distribution per controller and gain set.\n"
    );
    tuned_figures(w, r);
}

/// What matches the paper, what does not, and why.
fn matches_section(w: &mut String, r: &SuiteResults, all_match: bool, bounds: (f64, f64)) {
    let _ = writeln!(w, "## What matches the paper, what does not, and why\n");
    let fo1 = rms(r, Group::Table2, "FOSMC", Some(1.0), 0.0);
    let fo100 = rms(r, Group::Table2, "FOSMC", Some(100.0), 0.0);
    let pid1 = rms(r, Group::Table2, "PID", Some(1.0), 0.0);
    let pid100 = rms(r, Group::Table2, "PID", Some(100.0), 0.0);
    let _ = writeln!(
        w,
        "{} Our FOSMC errors grow from {fo1:.4} µm at 1 Hz to {fo100:.4} µm at 100 Hz (the paper: 0.0064 to 0.4704 µm); \
         our PID goes from {pid1:.4} to {pid100:.4} µm (the paper: 0.4772 to 1.1520 µm).\n",
        if all_match {
            "The ranking FOSMC < SMC < PID of the paper holds at every frequency."
        } else {
            "The ranking of the paper (FOSMC < SMC < PID) does not hold at every frequency here (see the rankings above)."
        }
    );
    let _ = writeln!(
        w,
        "Absolute values are not expected to match, for reasons that lie in the paper (docs/design.md, sections 1-2):\n\n\
         1. **No identified parameters.** The paper gives no a0, a1, a2, alpha, f, g for its stage; ours is a nominal \
            36 µm stage chosen to behave plausibly. Every error figure scales with how far the real stage is from the \
            controller's model, and that distance is unknown. Here it is the stated mismatch plus the unmodelled \
            flexure, delay, noise and quantisation.\n\
         2. **The FOSMC as printed cannot run.** With Table 1's lambda = 2000 the literal surface (eq. 8) and its \
            D^(r+1) e term diverge within samples at 10 kHz (\"FOSMC surface\"); we run the fractional-PI variant with lambda = 10. \
            That is a different controller from the paper's, tuned for margin, not for the paper's 6.4 nm at 1 Hz, \
            which is at the level of our sensor noise (4 nm RMS) plus one sample of delay at 1 Hz.\n\
         3. **PID form unstated.** Table 1's gains in the per-sample form are stable on the ideal plant but sit close to \
            a limit cycle with one sample of delay or a flexure mode (\"PID form\"); a PID whose error grows only 2.4x from \
            1 to 100 Hz, as in Table 2, is not what a linear loop does on this kind of plant. {pid_note}\n\
         4. **The SMC surface (eq. 45) is not defined** (\"SMC's surface and eta\"); sigma = e + lambda int e with lambda = 2500 is our \
            choice, so its sigma bound is not comparable with the paper's in absolute terms.\n\
         5. **Loads.** Our payload only lowers the flexure mode (f_n / sqrt(1 + m/m_eff)); the paper's stage may also \
            change its static gain and damping.\n\
         6. **The triangle** is our own definition (the paper only plots it), so its RMS compares shapes of similar \
            slopes, not the same signal.\n\n\
         Chattering, triangle and loads, from the numbers above:",
        pid_note = if pid1 > 1.0 {
            format!(
                "Here it limit-cycles: its error is {pid1:.2} µm RMS at 1 Hz and {pid100:.2} µm at 100 Hz, a sustained oscillation \
                 rather than lag (see Figs. 7-9)."
            )
        } else {
            String::new()
        }
    );
    let tv = |c: &str, f: f64| r.find(Group::Table2, c, Some(f), 0.0).map_or(f64::NAN, |x| x.summary().tv_u_v_per_s);
    let (ts, tf) = (tv("SMC", 100.0), tv("FOSMC", 100.0));
    let _ = writeln!(
        w,
        "\n- Chattering at 100 Hz: TV(u) is {ts:.0} V/s for SMC and {tf:.0} V/s for FOSMC ({}). On this plant both are dominated by the sine \
         itself and by sensor noise fed through the loop; SMC's switching term (eta = 0.225 V) is small against the \
         0-10 V drive.",
        if tf < 0.9 * ts {
            "FOSMC's control action is smoother, as the paper's Fig. 9(c) claims"
        } else if tf > 1.1 * ts {
            "FOSMC's control action varies more than SMC's, contrary to the paper's Fig. 9(c)"
        } else {
            "no material difference: the paper's claim that FOSMC removes SMC's chattering is not visible here"
        }
    );
    let (rs, rf) = (rms(r, Group::Triangle, "SMC", None, 0.0), rms(r, Group::Triangle, "FOSMC", None, 0.0));
    let _ = writeln!(
        w,
        "- Triangle: FOSMC RMS {rf:.4} µm against SMC {rs:.4} µm ({}; the paper: 0.0109 against 0.0331 µm).{}",
        if rf < rs { "FOSMC better, as in the paper" } else { "SMC better, unlike the paper" },
        if bounds.0 > 10.0 * bounds.1 {
            format!(
                " SMC's surface bound (+-{:.1} µm) is not a boundary layer at all: with the model mismatch the mean error \
                 is not zero, so sigma = e + 2500 int e integrates it and drifts for the whole run; the switching gain \
                 cannot pull it back. The paper's +-0.8446 µm implies a plant that SMC's model matched closely.",
                bounds.0
            )
        } else {
            String::new()
        }
    );
    let (_, fl100) = load_fluctuation(r, "FOSMC", 100.0);
    let _ = writeln!(
        w,
        "- Loads: at 100 Hz the RMS error changes by +-{fl100:.4} µm over 0-500 g (the paper: +-0.0059 µm), {}.",
        if fl100 <= 0.0059 {
            "as small as the paper's"
        } else {
            "larger than the paper's: the lowered flexure mode (1.5 kHz to 1.06 kHz) adds phase lag at 100 Hz that the \
             controller's model does not know"
        }
    );
}

/// The figures of the tuned gains, the test set and the margins: listed only when written (each
/// can be absent, e.g. `--no-tuned`).
fn tuned_figures(w: &mut String, r: &SuiteResults) {
    if !r.runs.iter().any(|x| x.spec.gains == Gains::Tuned && x.spec.group == Group::Table2) {
        return;
    }
    let _ = writeln!(
        w,
        "With the tuned gains:\n\n\
         - `fig7_sine_1hz_tuned.svg`, `fig8_sine_50hz_tuned.svg`, `fig9_sine_100hz_tuned.svg`, \
         `fig10_rms_max_tuned.svg`, `fig11_triangle_tuned.svg`: Figs. 7-11 with the tuned gains;"
    );
    if r.runs.iter().any(|x| x.spec.gains == Gains::Tuned && x.spec.group == Group::Load) {
        let _ = writeln!(
            w,
            "- `fig12_loads_both.svg`: RMS against the payload for FOSMC and AFOSMC, Table 1's gains solid, the tuned \
             ones dashed (log axis when they differ by orders of magnitude);"
        );
    }
    if r.runs.iter().any(|x| x.spec.group == Group::Robust) {
        let _ = writeln!(
            w,
            "- `fig14_test_cdf.svg`: the test set's RMS distribution per reference, per controller and gain set \
             (diverged stages are off the right edge, their number in the legend);"
        );
    }
    if !r.margins.is_empty() {
        let _ = writeln!(
            w,
            "- `fig15_margins.svg`: the plant-gain factors and the extra delay each controller, gain set and stage \
             holds at (a cross: the stage fails as it is);"
        );
    }
    let _ = writeln!(w);
}

fn rms_g(r: &SuiteResults, gains: Gains, g: Group, c: &str, f: Option<f64>, m: f64) -> f64 {
    r.find_gains(gains, g, c, f, m).map_or(f64::NAN, |x| x.summary().metrics.rms_um)
}

/// The tuned half of the report: the tuned Table 2 beside Table 1's gains and the paper, the
/// improvements, the gains, the triangle's surface bounds, the payloads, held-out seeds and the
/// Monte Carlo.
fn tuned_sections(
    w: &mut String,
    r: &SuiteResults,
    robustness: &[crate::experiment::robust::SummaryRow],
    ablation: &[super::ablation::AblationRow],
) {
    tuned_table2_section(w, r);
    tuned_improvement_section(w, r);
    tuned_gains_section(w, r);
    tuned_triangle_section(w, r);
    tuned_payload_section(w, r);
    heldout_section(w, r);
    test_set_section(w, r, robustness);
    super::ablation::section(w, r, ablation);
    let _ = writeln!(w);
    tuned_conclusions_section(w, r);
}

/// The tuned Table 2: how the files were tuned, each file, the table beside Table 1's and the paper's,
/// the ranking per frequency.
fn tuned_table2_section(w: &mut String, r: &SuiteResults) {
    let _ = writeln!(w, "## Tuned gains: the comparison on equal terms (`table2_tuned.csv`)\n");
    let budget = r.tuned.iter().filter_map(|e| e.file.as_ref().map(|f| f.tune.budget)).collect::<Vec<_>>();
    let _ = writeln!(
        w,
        "Table 1's gains were never tuned for this stage. Here every controller is tuned by `harness tune` with the same \
         protocol (docs/tuning.md): CMA-ES with IPOP restarts, the same seeds and budget ({} per seed), the same \
         training set (the sines at 1, 50 and 100 Hz and the triangle on the stage above, noise seed {}, and on the \
         uncertainty set's training stages) and the same cost (`harness tune --help`: per stage the mean over the \
         scenarios of ln(RMS / the error of one sample of lag) plus penalties for control variation above the \
         reference's own share and for saturation; the 90th percentile over the stages; a candidate that fails on any \
         stage is infeasible). This table is in-sample: the stage above is one of the training stages; the test set \
         below is not. The files, each with the command that wrote it:\n",
        if budget.windows(2).all(|b| b[0] == b[1]) && !budget.is_empty() {
            format!("{} evaluations each", budget[0])
        } else {
            format!("{budget:?} evaluations")
        },
        r.options.stage.seed
    );
    for e in &r.tuned {
        match &e.file {
            Some(f) => {
                let _ = writeln!(
                    w,
                    "- {}: `{}` (`{}`; cost {:.4} from {:.4} at Table 1's gains, {} evaluations, {})",
                    e.controller,
                    e.shown,
                    f.tune.command,
                    f.tune.final_cost,
                    f.tune.initial_cost,
                    f.tune.evaluations,
                    f.tune.stopped
                );
            }
            None => {
                let _ = writeln!(w, "- {}: `{}` (not written by `harness tune`)", e.controller, e.shown);
            }
        }
    }
    let _ = writeln!(w, "\nRMS µm / MAX %, tuned against Table 1's gains and the paper:\n");
    let _ = writeln!(w, "| controller | f (Hz) | tuned RMS | Table 1 RMS | paper RMS | tuned MAX | Table 1 MAX | paper MAX | tuned MA |");
    let _ = writeln!(w, "|---|---|---|---|---|---|---|---|---|");
    for c in TUNED_CONTROLLERS {
        for f in FREQUENCIES {
            let Some(t) = r.find_gains(Gains::Tuned, Group::Table2, c, Some(f), 0.0) else { continue };
            let tm = &t.summary().metrics;
            let (o1, om) = r.find(Group::Table2, c, Some(f), 0.0).map_or(("-".to_string(), "-".to_string()), |x| {
                (format!("{:.4}", x.summary().metrics.rms_um), format!("{:.2}", x.summary().metrics.max_pct))
            });
            let (pr, pm) = paper_table2(c, f)
                .map_or(("-".to_string(), "-".to_string()), |p| (format!("{:.4}", p.0), format!("{:.2}", p.1)));
            let _ = writeln!(
                w,
                "| {c} | {f} | {:.4} | {o1} | {pr} | {:.2} | {om} | {pm} | {:.4} |",
                tm.rms_um, tm.max_pct, tm.ma_um
            );
        }
    }
    let _ = writeln!(w);
    for f in FREQUENCIES {
        let mut v: Vec<(&str, f64)> =
            PAPER_CONTROLLERS.iter().map(|c| (*c, rms_g(r, Gains::Tuned, Group::Table2, c, Some(f), 0.0))).collect();
        v.sort_by(|a, b| a.1.total_cmp(&b.1));
        let order: Vec<&str> = v.iter().map(|x| x.0).collect();
        let _ = writeln!(
            w,
            "- {f} Hz, tuned: ranking by RMS {} ({}; the paper: FOSMC < SMC < PID); tuned AFOSMC {:.4} µm.",
            order.join(" < "),
            if order == ["FOSMC", "SMC", "PID"] { "same as the paper" } else { "differs from the paper" },
            rms_g(r, Gains::Tuned, Group::Table2, "AFOSMC", Some(f), 0.0)
        );
    }
}

/// The improvements of FOSMC with the tuned gains beside Table 1's and the paper's.
fn tuned_improvement_section(w: &mut String, r: &SuiteResults) {
    let _ = writeln!(w, "\n### Improvement of FOSMC in RMS error, tuned gains\n");
    let _ = writeln!(
        w,
        "| f (Hz) | tuned vs PID | tuned vs SMC | Table 1 vs PID | Table 1 vs SMC | paper vs PID | paper vs SMC |"
    );
    let _ = writeln!(w, "|---|---|---|---|---|---|---|");
    for f in FREQUENCIES {
        let t = |c| rms_g(r, Gains::Tuned, Group::Table2, c, Some(f), 0.0);
        let o = |c| rms_g(r, Gains::Table1, Group::Table2, c, Some(f), 0.0);
        let p = |c| paper_table2(c, f).map_or(f64::NAN, |x| x.0);
        let _ = writeln!(
            w,
            "| {f} | {:.2} % | {:.2} % | {:.2} % | {:.2} % | {:.2} % | {:.2} % |",
            improvement(t("PID"), t("FOSMC")),
            improvement(t("SMC"), t("FOSMC")),
            improvement(o("PID"), o("FOSMC")),
            improvement(o("SMC"), o("FOSMC")),
            improvement(p("PID"), p("FOSMC")),
            improvement(p("SMC"), p("FOSMC"))
        );
    }
    let _ = writeln!(w, "\n(Negative: FOSMC has the larger error.)\n");
}

/// The tuned parameters against Table 1's, with their bounds (and those the search ended on).
fn tuned_gains_section(w: &mut String, r: &SuiteResults) {
    let _ = writeln!(w, "### The tuned gains\n");
    let on_bound: Vec<String> = r
        .tuned
        .iter()
        .filter_map(|e| e.file.as_ref().map(|f| (e.controller, f)))
        .flat_map(|(c, f)| f.tune.at_bound.iter().map(move |b| format!("{c} {b}")))
        .collect();
    if !on_bound.is_empty() {
        let _ = writeln!(
            w,
            "**On a bound** (within 1 % of its range; the search may want beyond it): {}.\n",
            on_bound.join("; ")
        );
    }
    let _ = writeln!(w, "| controller | parameter | Table 1 (FMU default) | tuned | bounds |");
    let _ = writeln!(w, "|---|---|---|---|---|");
    for e in &r.tuned {
        match &e.file {
            Some(f) => {
                for p in &f.tune.free {
                    let _ = writeln!(
                        w,
                        "| {} | {} | {} | {:.6e} | {} .. {} ({}) |",
                        e.controller,
                        p.name,
                        p.initial,
                        p.tuned,
                        p.lo,
                        p.hi,
                        match (p.scale, p.at_bound.as_str()) {
                            (crate::experiment::tune::Scale::Log, "") => "log".to_string(),
                            (crate::experiment::tune::Scale::Lin, "") => "lin".to_string(),
                            (sc, b) => format!(
                                "{}, on the {b} bound",
                                if sc == crate::experiment::tune::Scale::Log { "log" } else { "lin" }
                            ),
                        }
                    );
                }
            }
            None => {
                for (k, v) in &e.table {
                    let _ = writeln!(w, "| {} | {k} | - | {v} | - |", e.controller);
                }
            }
        }
    }
}

/// The triangle and the sliding-surface bounds with the tuned gains.
fn tuned_triangle_section(w: &mut String, r: &SuiteResults) {
    let _ = writeln!(w, "\n### Triangle and sliding-surface bounds, tuned (`triangle_tuned.csv`)\n");
    let _ = writeln!(w, "| controller | tuned RMS (µm) | Table 1 RMS (µm) | tuned max abs(sigma) (µm) | Table 1 max abs(sigma) (µm) | paper bound (µm) |");
    let _ = writeln!(w, "|---|---|---|---|---|---|");
    for c in TRIANGLE_CONTROLLERS {
        let Some(t) = r.find_gains(Gains::Tuned, Group::Triangle, c, None, 0.0) else { continue };
        let o = r.find(Group::Triangle, c, None, 0.0);
        let paper = match c {
            "SMC" => format!("+-{}", PAPER_SIGMA_BOUND.0),
            "FOSMC" => format!("+-{}", PAPER_SIGMA_BOUND.1),
            _ => "-".into(),
        };
        let _ = writeln!(
            w,
            "| {c} | {:.4} | {} | +-{:.4} | {} | {paper} |",
            t.summary().metrics.rms_um,
            o.map_or("-".into(), |x| format!("{:.4}", x.summary().metrics.rms_um)),
            t.summary().sigma_max_um,
            o.map_or("-".into(), |x| format!("+-{:.4}", x.summary().sigma_max_um)),
        );
    }
    let _ = writeln!(
        w,
        "\nThe tuned surfaces are different signals again (each controller's own lambda and r), so the bounds say how \
         tightly each tuned law holds its own surface, not which tracks better.\n"
    );
}

/// The payload fluctuation with the tuned gains.
fn tuned_payload_section(w: &mut String, r: &SuiteResults) {
    let _ = writeln!(w, "### Payloads, tuned (`loads_tuned.csv`)\n");
    let _ =
        writeln!(w, "| controller | f (Hz) | RMS 0 g | RMS 500 g | RMS fluctuation tuned (+- µm) | Table 1 (+- µm) |");
    let _ = writeln!(w, "|---|---|---|---|---|---|");
    for c in LOAD_CONTROLLERS {
        for f in FREQUENCIES {
            let v: Vec<f64> = PAYLOADS_G.iter().map(|m| rms_g(r, Gains::Tuned, Group::Load, c, Some(f), *m)).collect();
            let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
            let _ = writeln!(
                w,
                "| {c} | {f} | {:.4} | {:.4} | {:.4} | {:.4} |",
                v[0],
                v[v.len() - 1],
                (hi - lo) / 2.0,
                load_fluctuation(r, c, f).1
            );
        }
    }
}

/// Held-out noise seeds: Table 1's and the tuned gains' mean RMS.
fn heldout_section(w: &mut String, r: &SuiteResults) {
    let _ = writeln!(w, "\n## Held-out conditions\n");
    let _ = writeln!(
        w,
        "The tuning saw noise seed {} only. Mean RMS (µm) over noise seeds {:?} (`heldout.csv`), Table 1 / tuned:\n",
        r.options.stage.seed,
        super::HELDOUT_SEEDS
    );
    let _ = writeln!(w, "| controller | 1 Hz | 50 Hz | 100 Hz |");
    let _ = writeln!(w, "|---|---|---|---|");
    for c in TUNED_CONTROLLERS {
        let cell = |f| {
            format!(
                "{:.4} / {:.4}",
                super::heldout_mean_rms(r, Gains::Table1, c, f),
                super::heldout_mean_rms(r, Gains::Tuned, c, f)
            )
        };
        let _ = writeln!(w, "| {c} | {} | {} | {} |", cell(1.0), cell(50.0), cell(100.0));
    }
}

/// What the tuned comparison shows, in numbers from this run.
fn tuned_conclusions_section(w: &mut String, r: &SuiteResults) {
    let _ = writeln!(w, "### What the tuned comparison shows\n");
    let t100 = |c| rms_g(r, Gains::Tuned, Group::Table2, c, Some(100.0), 0.0);
    let best100 = PAPER_CONTROLLERS.iter().min_by(|a, b| t100(a).total_cmp(&t100(b))).copied().unwrap_or("-");
    let _ = writeln!(
        w,
        "- On equal terms the paper's ordering {} at 100 Hz: tuned FOSMC {:.4} µm, SMC {:.4} µm, PID {:.4} µm (best: {best100}). \
         Most of Table 1's gap was the gains, not the control law: tuning lowered PID's 100 Hz RMS {:.0}-fold and \
         FOSMC's {:.1}-fold.",
        if best100 == "FOSMC" && t100("SMC") < t100("PID") { "holds" } else { "does not hold" },
        t100("FOSMC"),
        t100("SMC"),
        t100("PID"),
        rms_g(r, Gains::Table1, Group::Table2, "PID", Some(100.0), 0.0) / t100("PID"),
        rms_g(r, Gains::Table1, Group::Table2, "FOSMC", Some(100.0), 0.0) / t100("FOSMC"),
    );
    let (_, fl_t) = {
        let v: Vec<f64> =
            PAYLOADS_G.iter().map(|m| rms_g(r, Gains::Tuned, Group::Load, "FOSMC", Some(1.0), *m)).collect();
        let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        (lo, (hi - lo) / 2.0)
    };
    let kept_mode =
        r.tuned.iter().filter_map(|e| e.file.as_ref()).map(|f| f.tune.training_mode.clone()).collect::<Vec<_>>();
    let _ = writeln!(
        w,
        "- The tuned files were tuned on {} (training mode per file: {}); the test set above is what judges them. \
         The tuned FOSMC's 1 Hz RMS moves by +-{fl_t:.4} µm over the payloads of the suite's stage (Table 1's: +-{:.4} \
         µm), where the flexure mode falls to {:.0} Hz.\n",
        if kept_mode.iter().all(|m| m == "uncertainty") {
            "the nominal stage and the uncertainty set's training stages (p90 of the stage costs, infeasible on any failure)"
        } else {
            "different protocols"
        },
        kept_mode.join(", "),
        load_fluctuation(r, "FOSMC", 1.0).1,
        loaded_f_n(&r.options.stage, 500.0),
    );
}

/// The test set's section: per controller, gains and reference the median, p90 and worst RMS and
/// the failure rates with 95 % intervals; FOSMC's paired improvement over each controller; the
/// ordering; where the in-sample Table 2 disagrees; the acceptance of the tuned files.
fn test_set_section(w: &mut String, r: &SuiteResults, robustness: &[crate::experiment::robust::SummaryRow]) {
    let Some(set) = &r.set else { return };
    test_set_table(w, r, set, robustness);
    test_set_ordering(w, robustness);
    test_set_paired(w, r);
    in_sample_against_test_set(w, r, robustness);
    margins_table(w, r);
    acceptance(w, robustness);
    let _ = writeln!(w);
}

/// (controller, gains, reference) of a summary row (its `controller` is the three, space-separated).
fn summary_key(x: &crate::experiment::robust::SummaryRow) -> (String, String, String) {
    let mut it = x.controller.split(' ');
    (it.next().unwrap_or("").to_string(), it.next().unwrap_or("").to_string(), it.next().unwrap_or("").to_string())
}

/// The summary row of one controller, gain set and reference.
fn find_row<'a>(
    robustness: &'a [crate::experiment::robust::SummaryRow],
    c: &str,
    g: &str,
    f: &str,
) -> Option<&'a crate::experiment::robust::SummaryRow> {
    robustness.iter().find(|x| summary_key(x) == (c.to_string(), g.to_string(), f.to_string()))
}

/// The test references' labels (1 Hz, 50 Hz, 100 Hz, triangle).
fn test_references() -> Vec<String> {
    super::TEST_REFERENCES.iter().map(|f| super::reference_label(*f)).collect()
}

/// The test set, the verdicts' definitions, and the table of medians, tails and failure rates.
fn test_set_table(
    w: &mut String,
    r: &SuiteResults,
    set: &crate::experiment::uncertainty::UncertaintySet,
    robustness: &[crate::experiment::robust::SummaryRow],
) {
    let _ = writeln!(
        w,
        "\n### Judged on stages the tuning never saw (`robustness.csv`, `paired.csv`, `robustness/`)\n\n\
         {} test stages drawn from `{}` (split `test`, seed {}; the tuning's training stages are split `train`, and no \
         test stage equals a training stage), every controller with Table 1's and the tuned gains at 1, 50, 100 Hz and \
         on the triangle. The set: {}. A run is **degraded** when its loop oscillates (more than {:.0} % of u's variance \
         above the reference's band, or TV(u) above {} x the reference's share) and **diverged** when it stops \
         tracking (a fault, a non-finite metric, RMS above {:.0} % of the range, counted as an infinite RMS). Rates \
         with 95 % Clopper-Pearson intervals.\n",
        r.options.robust_samples(),
        set.source,
        set.seed,
        set.entries
            .iter()
            .map(|e| match &e.dist {
                crate::experiment::uncertainty::Dist::Uniform { lo, hi } => format!("{} uniform in [{lo:.4}, {hi:.4}] {}", e.name, e.unit),
                crate::experiment::uncertainty::Dist::Choice { values } => format!("{} one of {values:?} {}", e.name, e.unit),
                crate::experiment::uncertainty::Dist::Seed => format!("{} a fresh seed", e.name),
            })
            .collect::<Vec<_>>()
            .join("; "),
        100.0 * crate::experiment::metrics::HF_SHARE_LIMIT,
        crate::experiment::metrics::LIMIT_CYCLE_TV_RATIO,
        100.0 * crate::experiment::metrics::FAIL_RMS_SHARE,
    );
    let _ = writeln!(w, "| controller | gains | reference | median RMS (µm) | p90 | worst | median true RMS | degraded % [95 % CI] | diverged % [95 % CI] |");
    let _ = writeln!(w, "|---|---|---|---|---|---|---|---|---|");
    for x in robustness {
        let (c, g, f) = summary_key(x);
        let _ = writeln!(
            w,
            "| {c} | {g} | {f} | {:.4} | {:.4} | {:.4} | {:.4} | {:.1} [{:.1}, {:.1}] | {:.1} [{:.1}, {:.1}] |",
            x.median_rms_um,
            x.p90_rms_um,
            x.worst_rms_um,
            x.median_rms_true_um,
            x.degraded_pct,
            x.degraded_ci_lo_pct,
            x.degraded_ci_hi_pct,
            x.diverged_pct,
            x.diverged_ci_lo_pct,
            x.diverged_ci_hi_pct
        );
    }
}

/// The controllers ordered by median RMS, per gain set and reference.
fn test_set_ordering(w: &mut String, robustness: &[crate::experiment::robust::SummaryRow]) {
    let find = |c: &str, g: &str, f: &str| find_row(robustness, c, g, f);
    let refs = test_references();
    let _ = writeln!(w, "\n**Ordering on the test set** (by median RMS, best first):\n");
    for g in ["table1", "tuned"] {
        for f in &refs {
            let mut v: Vec<(&str, f64)> =
                TUNED_CONTROLLERS.iter().filter_map(|c| find(c, g, f).map(|x| (*c, x.median_rms_um))).collect();
            v.sort_by(|a, b| a.1.total_cmp(&b.1));
            let order: Vec<String> = v.iter().map(|(c, m)| format!("{c} {m:.4}")).collect();
            let _ = writeln!(w, "- {g} gains, {f}: {}", order.join(" < "));
        }
    }
}

/// FOSMC against each controller on the same stages (`paired.csv`).
fn test_set_paired(w: &mut String, r: &SuiteResults) {
    let paired = super::paired(r);
    let _ = writeln!(
        w,
        "\n**FOSMC against each controller on the same stages** (`paired.csv`): the median over the stages of that \
         controller's RMS over FOSMC's, with a bootstrap 95 % interval; FOSMC's improvement is 1 - 1/ratio (a diverged \
         run counts as an infinite RMS).\n"
    );
    let _ = writeln!(w, "| versus | gains | reference | median ratio [95 % CI] | FOSMC's improvement [95 % CI] |");
    let _ = writeln!(w, "|---|---|---|---|---|");
    let imp = |x: f64| 100.0 * (1.0 - 1.0 / x);
    for p in &paired {
        let _ = writeln!(
            w,
            "| {} | {} | {} | {:.3} [{:.3}, {:.3}] | {:.1} % [{:.1}, {:.1}] |",
            p.controller,
            p.gains.as_str(),
            p.reference,
            p.median_ratio,
            p.ci_lo,
            p.ci_hi,
            imp(p.median_ratio),
            imp(p.ci_lo),
            imp(p.ci_hi)
        );
    }
}

/// Where the in-sample tuned Table 2 (the nominal stage) and the test set order differently.
fn in_sample_against_test_set(w: &mut String, r: &SuiteResults, robustness: &[crate::experiment::robust::SummaryRow]) {
    let find = |c: &str, g: &str, f: &str| find_row(robustness, c, g, f);
    // Where the in-sample tuned Table 2 (the nominal stage) and the test set order differently.
    let _ = writeln!(w, "\n**In-sample Table 2 against the test set** (tuned gains):\n");
    let mut any = false;
    for f in FREQUENCIES {
        let mut nominal: Vec<(&str, f64)> =
            TUNED_CONTROLLERS.iter().map(|c| (*c, rms_g(r, Gains::Tuned, Group::Table2, c, Some(f), 0.0))).collect();
        nominal.sort_by(|a, b| a.1.total_cmp(&b.1));
        let fl = super::reference_label(Some(f));
        let mut test: Vec<(&str, f64)> =
            TUNED_CONTROLLERS.iter().filter_map(|c| find(c, "tuned", &fl).map(|x| (*c, x.median_rms_um))).collect();
        test.sort_by(|a, b| a.1.total_cmp(&b.1));
        let a: Vec<&str> = nominal.iter().map(|x| x.0).collect();
        let b: Vec<&str> = test.iter().map(|x| x.0).collect();
        if a != b {
            any = true;
            let _ = writeln!(
                w,
                "- {f} Hz: Table 2 (nominal stage) orders {}, the test set's medians {}.",
                a.join(" < "),
                b.join(" < ")
            );
        }
    }
    if !any {
        let _ = writeln!(
            w,
            "- The tuned Table 2 and the test set's medians order the controllers alike at 1, 50 and 100 Hz."
        );
    }
}

/// The empirical stability margins (`margins.csv`).
fn margins_table(w: &mut String, r: &SuiteResults) {
    if !r.margins.is_empty() {
        let _ = writeln!(
            w,
            "\n**Empirical stability margins** (`margins.csv`): the plant's gain (a1 and a2 together) scaled down and up, \
             and samples of delay added, until the first run at any of the four references degrades or diverges \
             (bisection to {:.0} %; searched within 1/{} to {} x and up to {} extra samples; the worst test stage is the \
             one with the largest RMS over the reference's median).\n",
            100.0 * super::margins::GAIN_TOL,
            super::margins::GAIN_SPAN,
            super::margins::GAIN_SPAN,
            super::margins::MAX_EXTRA_DELAY
        );
        let _ = writeln!(w, "| controller | gains | stage | gain down to | gain up to | extra delay (samples) |");
        let _ = writeln!(w, "|---|---|---|---|---|---|");
        for m in &r.margins {
            let (d, u, x) = if m.extra_delay_samples < 0 {
                ("fails as is".to_string(), "-".to_string(), "-".to_string())
            } else {
                (format!("{:.3}", m.gain_down), format!("{:.3}", m.gain_up), m.extra_delay_samples.to_string())
            };
            let _ = writeln!(w, "| {} | {} | {} | {d} | {u} | {x} |", m.controller, m.gains.as_str(), m.stage);
        }
    }
}

/// Whether each tuned file fails on a test stage, and whether its median beats Table 1's.
fn acceptance(w: &mut String, robustness: &[crate::experiment::robust::SummaryRow]) {
    let find = |c: &str, g: &str, f: &str| find_row(robustness, c, g, f);
    let refs = test_references();
    let _ = writeln!(w, "\n**Acceptance of the tuned files on the test set:**\n");
    for c in TUNED_CONTROLLERS {
        let mut fails = Vec::new();
        let mut worse = Vec::new();
        for f in &refs {
            if let Some(x) = find(c, "tuned", f) {
                if x.degraded_pct > 0.0 || x.diverged_pct > 0.0 {
                    fails.push(format!(
                        "{f}: degraded {:.1} % [{:.1}, {:.1}], diverged {:.1} % [{:.1}, {:.1}]",
                        x.degraded_pct,
                        x.degraded_ci_lo_pct,
                        x.degraded_ci_hi_pct,
                        x.diverged_pct,
                        x.diverged_ci_lo_pct,
                        x.diverged_ci_hi_pct
                    ));
                }
                if let Some(t1) = find(c, "table1", f) {
                    if x.median_rms_um.partial_cmp(&t1.median_rms_um) != Some(std::cmp::Ordering::Less) {
                        worse
                            .push(format!("{f} ({:.4} against Table 1's {:.4} µm)", x.median_rms_um, t1.median_rms_um));
                    }
                }
            }
        }
        let _ = writeln!(
            w,
            "- {c}: {}; {}.",
            if fails.is_empty() {
                "no failure on any test stage at any reference".to_string()
            } else {
                format!("fails on test stages at {}", fails.join("; "))
            },
            if worse.is_empty() {
                "its median is below Table 1's at every reference".to_string()
            } else {
                format!("its median is not below Table 1's at {}", worse.join(", "))
            }
        );
    }
}
