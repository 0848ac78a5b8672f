//! `harness identify DATA.csv --out PARAMS.toml`: fit eq. 7 to a measured record.
// Negated comparisons are deliberate: they also reject NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
use std::path::PathBuf;

use anyhow::{bail, Result};

use crate::identify::{self, DataColumns, FitOptions, ReadOptions};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Record to fit: CSV with a header, columns time (s), u (V at the DAC), x (µm); at most
    /// 2,000,000 rows (the fit's memory grows with the record: decimate longer ones)
    pub data: PathBuf,
    /// PARAMS.toml to write ([duhem] and the [fit] report)
    #[arg(long, value_name = "PARAMS.toml")]
    pub out: PathBuf,
    /// Order of f(u) (eq. 6)
    #[arg(long = "p", default_value_t = 3)]
    pub p: usize,
    /// Order of g(u) (eq. 6)
    #[arg(long = "q", default_value_t = 2)]
    pub q: usize,
    /// Name of the time column
    #[arg(long, default_value = "time")]
    pub time_col: String,
    /// Name of the input column (V)
    #[arg(long, default_value = "u")]
    pub u_col: String,
    /// Name of the output column (µm)
    #[arg(long, default_value = "x")]
    pub x_col: String,
    /// Write a figure like the paper's Fig. 6 (SVG)
    #[arg(long, value_name = "FILE.svg")]
    pub figure: Option<PathBuf>,
    /// Range for MAX % (eq. 42), µm
    #[arg(long, default_value_t = 36.0)]
    pub range_um: f64,
    /// Largest allowed deviation of a time step from the mean step, as a fraction of it
    #[arg(long, default_value_t = 0.01)]
    pub dt_tol: f64,
    /// Treat rows as consecutive samples at the mean step (time stamps with jitter)
    #[arg(long)]
    pub assume_uniform: bool,
    /// A second record (different excitation) on which to report the model's prediction error
    #[arg(long, value_name = "DATA.csv")]
    pub holdout: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    check_args(&args)?;
    let _lock = crate::util::OutputLock::acquire(&args.out)?;
    let cols = DataColumns { time: args.time_col.clone(), u: args.u_col.clone(), x: args.x_col.clone() };
    let ropts = ReadOptions { dt_tol: args.dt_tol, assume_uniform: args.assume_uniform };
    let _signals = crate::runtime::safety::SignalGuard::install();
    let rec = identify::read_csv(&args.data, &cols, &ropts)?;
    for w in identify::warnings(&rec) {
        eprintln!("warning: {w}");
    }
    let fit = fit_record(&args, &rec)?;
    print_fit(&args, &rec, &fit);
    let mut sp = identify::stage_params(&fit, args.range_um);
    if let Some(h) = &args.holdout {
        holdout(&args, h, (&cols, &ropts), &fit, &mut sp)?;
    }
    sp.save(&args.out)?;
    outln!("  wrote {}", args.out.display());
    if let Some(fig) = &args.figure {
        identify::write_figure(fig, &rec, &fit)?;
        outln!("  wrote {}", fig.display());
    }
    Ok(())
}

/// The checks made before anything is read: the numbers, the figure's format and the outputs.
fn check_args(args: &Args) -> Result<()> {
    if !(args.range_um.is_finite() && args.range_um > 0.0) {
        bail!("--range-um must be a positive number of µm, got {}", args.range_um);
    }
    if !(args.dt_tol.is_finite() && args.dt_tol >= 0.0) {
        bail!("--dt-tol must be >= 0, got {}", args.dt_tol);
    }
    if let Some(fig) = &args.figure {
        if !fig.extension().is_some_and(|e| e.eq_ignore_ascii_case("svg")) {
            bail!("--figure {}: only SVG is written; name the file *.svg", fig.display());
        }
    }
    // Inputs are never outputs (by canonical path), and the two outputs are different files.
    let mut inputs = vec![args.data.as_path()];
    inputs.extend(args.holdout.as_deref());
    crate::util::refuse_input_as_output(&args.out, &inputs)?;
    if let Some(fig) = &args.figure {
        crate::util::refuse_input_as_output(fig, &inputs)?;
        if crate::util::same_file(fig, &args.out) {
            bail!("--figure and --out are the same file {}: choose two names", fig.display());
        }
    }
    Ok(())
}

/// The fit of `rec`; an interrupt ends the command with its signal's status, nothing written.
fn fit_record(args: &Args, rec: &identify::Record) -> Result<identify::FitResult> {
    let opts =
        FitOptions { p: args.p, q: args.q, range_um: args.range_um, interruptible: true, ..FitOptions::default() };
    // A long fit says that it started (and what stops it), before the first result line.
    outln!("identify: fitting {} samples (Ctrl-C stops the fit; nothing is written before it ends)", rec.len());
    match identify::identify(rec, &opts) {
        Ok(f) => Ok(f),
        Err(identify::FitError::Interrupted { signal, stage }) => Err(crate::cli::Stopped {
            code: 128 + signal,
            message: format!(
                "identify: interrupted ({}) during the fit {stage}: nothing written ({} is written only \
                 for a finished fit{})",
                crate::endpoint::signal_name(signal),
                args.out.display(),
                if args.out.exists() { "; the existing file is left as it was" } else { "" }
            ),
        }
        .into()),
        Err(e) => Err(anyhow::Error::new(e).context(format!("identifying {}", args.data.display()))),
    }
}

/// The fit's report: its error, the parameters with their standard deviations, the optimiser.
fn print_fit(args: &Args, rec: &identify::Record, fit: &identify::FitResult) {
    let m = &fit.metrics;
    let p = &fit.params;
    outln!(
        "identify: {} samples at ts = {} s, p = {}, q = {}: {} parameters (normalisation {})",
        fit.n_samples,
        rec.ts,
        p.p,
        p.q,
        fit.n_params,
        if p.p >= 1 { "a2 = a1, f1 = 0" } else { "a2 = a1" }
    );
    outln!(
        "  fit error: RMS {:.5} µm, MAX {:.4} % of {} µm ({:.5} µm), MA {:.5} µm (initial guess RMS {:.5} µm)",
        m.rms_um,
        m.max_pct,
        args.range_um,
        m.max_um,
        m.ma_um,
        fit.initial_rms_um
    );
    let s = &fit.sigma;
    outln!("  a0    = {:>14.6} +- {:.3e} 1/s", p.a0, s.a0);
    outln!("  a1=a2 = {:>14.6} +- {:.3e} µm/(V s)", p.a1, s.a1);
    outln!("  alpha = {:>14.8} +- {:.3e} 1/V", p.alpha, s.alpha);
    for i in 0..=p.p {
        outln!("  f{i}    = {:>14.8e} +- {:.3e}", p.f[i], s.f[i]);
    }
    for j in 0..=p.q {
        outln!("  g{j}    = {:>14.8e} +- {:.3e}", p.g[j], s.g[j]);
    }
    outln!(
        "  optimiser: {} LM evaluations, {}; {:.3} s in all ({:.3} s initial guess)",
        fit.evaluations,
        fit.termination,
        fit.seconds,
        fit.seconds_initial
    );
}

/// The model's prediction error on the held-out record `h`, printed and added to [fit] of `sp`.
fn holdout(
    args: &Args,
    h: &std::path::Path,
    (cols, ropts): (&DataColumns, &ReadOptions),
    fit: &identify::FitResult,
    sp: &mut crate::params::StageParams,
) -> Result<()> {
    let p = &fit.params;
    let hold = identify::read_csv(h, cols, ropts)?;
    for w in identify::warnings(&hold) {
        eprintln!("warning: {w}");
    }
    identify::check_record(&hold, 1)?;
    // Its initial state was not measured: fit x0 and h0 alone (least squares), the model fixed.
    let init = identify::fit::initial_state(p, &hold.u, &hold.x, hold.ts);
    let xm = identify::predict(p, &hold.u, hold.ts, init);
    let err: Vec<f64> = hold.x.iter().zip(&xm).map(|(x, m)| x - m).collect();
    let hm = piezo_models::metrics::metrics(&err, args.range_um);
    outln!("  held-out {}: RMS {:.5} µm, MAX {:.4} %, MA {:.5} µm", h.display(), hm.rms_um, hm.max_pct, hm.ma_um);
    if let Some(toml::Value::Table(t)) = sp.extra.get_mut("fit") {
        let mut ht = toml::Table::new();
        ht.insert("file".into(), toml::Value::String(h.display().to_string()));
        ht.insert("rms_um".into(), toml::Value::Float(hm.rms_um));
        ht.insert("max_pct".into(), toml::Value::Float(hm.max_pct));
        ht.insert("ma_um".into(), toml::Value::Float(hm.ma_um));
        t.insert("holdout".into(), toml::Value::Table(ht));
    }
    Ok(())
}
