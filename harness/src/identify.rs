//! Identification of the Duhem model (eq. 7) from a measured record (paper section 4.2).
//!
//! [`read_csv`] reads and checks `time,u,x`; [`identify`] fits eq. 7 of orders p, q; [`stage_params`]
//! turns the result into a PARAMS.toml (with a `[fit]` report table); [`write_figure`] draws Fig. 6.
//! The normalisation of the non-identifiable directions is explained in [`fit`].
mod data;
mod figure;
pub mod fit;

pub use data::{check_record, read_csv, warnings, DataColumns, DataError, ReadOptions, Record};
pub use figure::write_figure;
pub use fit::{canonical, identify, n_fit_params, predict, FitError, FitOptions, FitResult, Sigmas};

use crate::params::StageParams;

/// The `[fit]` table of PARAMS.toml: metrics, uncertainties, how the fit ran.
pub fn fit_table(fit: &FitResult, range_um: f64) -> toml::Table {
    let mut t = toml::Table::new();
    let m = &fit.metrics;
    let num = |v: f64| toml::Value::Float(v);
    t.insert("rms_um".into(), num(m.rms_um));
    t.insert("max_pct".into(), num(m.max_pct));
    t.insert("max_um".into(), num(m.max_um));
    t.insert("ma_um".into(), num(m.ma_um));
    t.insert("range_um".into(), num(range_um));
    t.insert("n_samples".into(), toml::Value::Integer(fit.n_samples as i64));
    t.insert("p".into(), toml::Value::Integer(fit.params.p as i64));
    t.insert("q".into(), toml::Value::Integer(fit.params.q as i64));
    t.insert("x0_um".into(), num(fit.x0));
    t.insert("h0".into(), num(fit.h0));
    t.insert("residual_sigma_um".into(), num(fit.residual_sigma_um));
    t.insert("initial_rms_um".into(), num(fit.initial_rms_um));
    t.insert(
        "normalisation".into(),
        toml::Value::String(if fit.params.p >= 1 { "a2 = a1, f1 = 0" } else { "a2 = a1" }.into()),
    );
    t.insert(
        "optimiser".into(),
        toml::Value::String(format!(
            "equation-error least squares over an alpha grid (best alpha {}), then levenberg-marquardt \
             on the simulation error: {} evaluations, {}",
            fit.initial_alpha, fit.evaluations, fit.termination
        )),
    );
    t.insert("seconds".into(), num(fit.seconds));
    let s = &fit.sigma;
    let mut u = toml::Table::new();
    u.insert("a0".into(), num(s.a0));
    u.insert("a1".into(), num(s.a1));
    u.insert("a2".into(), num(s.a1));
    u.insert("alpha".into(), num(s.alpha));
    u.insert("f".into(), toml::Value::Array(s.f.iter().map(|&v| num(v)).collect()));
    u.insert("g".into(), toml::Value::Array(s.g.iter().map(|&v| num(v)).collect()));
    u.insert("x0_um".into(), num(s.x0));
    u.insert("h0".into(), num(s.h0));
    t.insert("sigma".into(), toml::Value::Table(u));
    t
}

/// PARAMS.toml contents for a fit: `[duhem]` from the normalised parameters, `[fit]` the report.
pub fn stage_params(fit: &FitResult, range_um: f64) -> StageParams {
    let mut sp = StageParams::from_duhem(&fit.params);
    sp.extra.insert("fit".into(), toml::Value::Table(fit_table(fit, range_um)));
    sp
}
