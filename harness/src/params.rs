//! PARAMS.toml: a stage's Duhem parameters (written by `harness identify`, read by `run`, `paper` and
//! `package --params`), so the plant FMU and the controller's internal model both use the identified stage.
//!
//! ```toml
//! [duhem]
//! a0 = -2000.0           # 1/s
//! a1 = 6140.0            # µm/(V s)
//! a2 = 3380.0            # µm/(V s)
//! alpha = 0.3            # 1/V
//! f = [-1.975, 0.92, 0.012, -0.0002]   # f0..fp
//! g = [0.28, 0.01, -0.001]             # g0..gq
//! ```
//! Other tables (such as `[fit]`, the identification report) are kept but not interpreted.
use anyhow::{bail, Context, Result};
use piezo_models::duhem::{DuhemParams, MAX_COEFFS};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DuhemToml {
    pub a0: f64,
    pub a1: f64,
    pub a2: f64,
    pub alpha: f64,
    pub f: Vec<f64>,
    pub g: Vec<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StageParams {
    pub duhem: DuhemToml,
    /// Anything else (e.g. `[fit]` written by `identify`), kept verbatim.
    #[serde(flatten)]
    pub extra: toml::Table,
}

impl From<&DuhemParams> for DuhemToml {
    fn from(p: &DuhemParams) -> Self {
        DuhemToml { a0: p.a0, a1: p.a1, a2: p.a2, alpha: p.alpha, f: p.f[..=p.p].to_vec(), g: p.g[..=p.q].to_vec() }
    }
}

impl DuhemToml {
    pub fn to_params(&self) -> Result<DuhemParams> {
        if self.f.is_empty() || self.g.is_empty() {
            bail!("[duhem] f and g need at least one coefficient each");
        }
        if self.f.len() > MAX_COEFFS || self.g.len() > MAX_COEFFS {
            bail!("[duhem] at most {MAX_COEFFS} coefficients for f and g (orders up to {})", MAX_COEFFS - 1);
        }
        let mut p = DuhemParams { p: self.f.len() - 1, q: self.g.len() - 1, ..DuhemParams::nominal() };
        p.a0 = self.a0;
        p.a1 = self.a1;
        p.a2 = self.a2;
        p.alpha = self.alpha;
        p.f = [0.0; MAX_COEFFS];
        p.g = [0.0; MAX_COEFFS];
        p.f[..self.f.len()].copy_from_slice(&self.f);
        p.g[..self.g.len()].copy_from_slice(&self.g);
        if let Some(bad) = self.f.iter().chain(&self.g).find(|v| !v.is_finite()) {
            bail!("[duhem] coefficient {bad} is not finite");
        }
        p.validate().map_err(|e| anyhow::anyhow!(e))?;
        Ok(p)
    }

    /// `name = value` lines for the FMUs' parameters of the same names (both FMUs use a0..g7).
    pub fn overrides_text(&self) -> String {
        let mut s = format!("a0 = {:?}\na1 = {:?}\na2 = {:?}\nalpha = {:?}\n", self.a0, self.a1, self.a2, self.alpha);
        for i in 0..MAX_COEFFS {
            s += &format!("f{i} = {:?}\n", self.f.get(i).copied().unwrap_or(0.0));
        }
        for j in 0..MAX_COEFFS {
            s += &format!("g{j} = {:?}\n", self.g.get(j).copied().unwrap_or(0.0));
        }
        s
    }
}

/// a0 (1/s) must be a stable pole: x' = a0 x + ... grows as e^(a0 t) for a0 >= 0, which no stage
/// does (the nominal one has a0 = -2000 1/s). `what` says where the value came from.
pub fn check_stable(a0: f64, what: &str, how_to_force: &str) -> Result<()> {
    if a0.is_nan() || a0 >= 0.0 {
        bail!(
            "{what}: a0 = {a0} 1/s is not a stable pole: with a0 >= 0 the displacement grows without bound \
             (as e^(a0 t)), which no stage does (the nominal a0 is -2000 1/s); {how_to_force} to use it anyway"
        );
    }
    Ok(())
}

impl StageParams {
    pub fn load(path: &Path) -> Result<StageParams> {
        let text = crate::util::read_text(path, "stage parameters", crate::util::MAX_TEXT_BYTES)?;
        let p: StageParams =
            toml::from_str(&text).with_context(|| format!("{}: not a valid PARAMS.toml", path.display()))?;
        p.duhem.to_params().with_context(|| format!("{}: bad parameters", path.display()))?;
        Ok(p)
    }

    pub fn from_duhem(p: &DuhemParams) -> StageParams {
        StageParams { duhem: p.into(), extra: toml::Table::new() }
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let text = toml::to_string_pretty(self)?;
        crate::util::write_atomic(path, text.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_overrides() {
        let p = DuhemParams::nominal();
        let s = StageParams::from_duhem(&p);
        let text = toml::to_string_pretty(&s).unwrap();
        let back: StageParams = toml::from_str(&text).unwrap();
        assert_eq!(back.duhem.to_params().unwrap(), p);
        let ov = s.duhem.overrides_text();
        assert!(ov.contains("f3 = -0.0002\n") && ov.contains("g7 = 0.0\n"), "{ov}");
    }

    #[test]
    fn rejects_bad_values() {
        let mut d = DuhemToml::from(&DuhemParams::nominal());
        d.a1 = 0.0;
        assert!(d.to_params().unwrap_err().to_string().contains("a1"));
        let bad: Result<StageParams, _> = toml::from_str("[duhem]\na0=1\na1=1\na2=1\nalpha=1\nf=[1]\ng=[1]\nbeta=2\n");
        assert!(bad.is_err(), "unknown key in [duhem] must be rejected");
    }
}
