//! The third-order electromechanical model: the paper's eq. 4 as corrected in docs/design.md, "Eq. 4 (third-order model)",
//!
//! ```text
//! x''' + (1/(R0 C) + b/m) x'' + (b/(m R0 C) + (k C + Gem^2)/(m C)) x' + k/(m R0 C) x
//!      = kv Gem/(m R0 C) (u - H/kv).
//! ```
//!
//! Multiplied by m R0 C / D with D = b + k C R0 + Gem^2 R0 (x in µm) this reads
//!
//! ```text
//! tau3 x''' + tau2 x'' + x' = a0 x + a1 u + a2 h + phi,   tau3 = m R0 C / D,  tau2 = (m + b R0 C) / D,
//! ```
//!
//! with a0 = -k/D, a1 = 1e6 kv Gem/D and a2 h = -1e6 Gem H/D: eq. 5 is exactly this with tau2 = tau3 = 0
//! (the reduction of section 2 neglects m and b R0 C; it gives a1 > 0, a2 < 0 for H, docs/design.md, "Sign of a1";
//! our h is -H up to scale, so a2 > 0 in the nominal set). The plant therefore runs the third-order
//! model with the Duhem operator h and the Duhem set's a0, a1, a2, and takes tau2, tau3 from the
//! physical parameters here. [`ElectromechParams::from_duhem`] picks physical parameters that reduce
//! exactly to a given a0, a1, so that both models share their static map and slow pole.

// Negated comparisons are deliberate: they also reject NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::duhem::DuhemParams;
use serde::{Deserialize, Serialize};

/// Physical parameters of eq. 4 (SI units; x enters in µm through the 1e6 in a1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ElectromechParams {
    /// Moving mass m, kg.
    pub m_kg: f64,
    /// Damping b, N s/m.
    pub b_ns_per_m: f64,
    /// Stiffness k, N/m.
    pub k_n_per_m: f64,
    /// Piezo capacitance C, F.
    pub c_farad: f64,
    /// Amplifier output resistance R0, ohm.
    pub r0_ohm: f64,
    /// Electromechanical coupling Gem, N/V.
    pub gem_n_per_v: f64,
    /// Amplifier gain kv, V/V.
    pub kv: f64,
}

impl Default for ElectromechParams {
    /// Physical parameters matching the nominal Duhem set: k = 4.44e7 N/m and m = 0.5 kg (a 1.5 kHz
    /// mechanical mode, the flexure defaults), zeta 0.3, C = 3.6 µF, kv = 15.
    fn default() -> Self {
        Self::from_duhem(&DuhemParams::nominal(), 15.0, 4.44e7, 3.6e-6, 1500.0, 0.3)
            .expect("nominal electromechanical parameters are consistent")
    }
}

impl ElectromechParams {
    /// Physical parameters whose reduction (tau2, tau3 -> 0) gives exactly `d.a0` and `d.a1`:
    /// m = k/(2 pi f_mech)^2, b = 2 zeta sqrt(k m), Gem = a1 k/(-a0 1e6 kv), R0 = (D - b)/(k C + Gem^2)
    /// with D = -k/a0. Fails if a0 >= 0, or if the damping alone exceeds D (R0 would be negative).
    pub fn from_duhem(
        d: &DuhemParams,
        kv: f64,
        k_n_per_m: f64,
        c_farad: f64,
        f_mech_hz: f64,
        zeta_mech: f64,
    ) -> Result<Self, String> {
        if !(d.a0 < 0.0) {
            return Err(format!("third-order model needs a stable a0 < 0, got {}", d.a0));
        }
        for (name, v) in [("kv", kv), ("k", k_n_per_m), ("C", c_farad), ("f_mech", f_mech_hz)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("electromechanical parameter {name} must be finite and > 0, got {v}"));
            }
        }
        if !(zeta_mech.is_finite() && zeta_mech >= 0.0) {
            return Err(format!("zeta_mech must be finite and >= 0, got {zeta_mech}"));
        }
        let w = 2.0 * std::f64::consts::PI * f_mech_hz;
        let m = k_n_per_m / (w * w);
        let b = 2.0 * zeta_mech * (k_n_per_m * m).sqrt();
        let gem = d.a1 * k_n_per_m / (-d.a0 * 1e6 * kv);
        let big_d = -k_n_per_m / d.a0;
        let r0 = (big_d - b) / (k_n_per_m * c_farad + gem * gem);
        if !(r0 > 0.0) {
            return Err(format!(
                "mechanical damping b = {b} N s/m exceeds D = {big_d}: no R0 > 0 reduces to a0 = {}",
                d.a0
            ));
        }
        Ok(Self { m_kg: m, b_ns_per_m: b, k_n_per_m, c_farad, r0_ohm: r0, gem_n_per_v: gem, kv })
    }

    /// D = b + k C R0 + Gem^2 R0 (N s/m).
    pub fn big_d(&self) -> f64 {
        self.b_ns_per_m
            + self.k_n_per_m * self.c_farad * self.r0_ohm
            + self.gem_n_per_v * self.gem_n_per_v * self.r0_ohm
    }

    /// (tau2, tau3) of the normalised model (s^2, s^3).
    pub fn taus(&self) -> (f64, f64) {
        let d = self.big_d();
        let rc = self.r0_ohm * self.c_farad;
        ((self.m_kg + self.b_ns_per_m * rc) / d, self.m_kg * rc / d)
    }

    /// (a0, a1) implied by the reduction of section 2 (a1 in µm/(V s)).
    pub fn reduced(&self) -> (f64, f64) {
        let d = self.big_d();
        (-self.k_n_per_m / d, 1e6 * self.kv * self.gem_n_per_v / d)
    }

    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("m_kg", self.m_kg),
            ("k_n_per_m", self.k_n_per_m),
            ("c_farad", self.c_farad),
            ("r0_ohm", self.r0_ohm),
            ("gem_n_per_v", self.gem_n_per_v),
            ("kv", self.kv),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("electromechanical parameter {name} must be finite and > 0, got {v}"));
            }
        }
        if !(self.b_ns_per_m.is_finite() && self.b_ns_per_m >= 0.0) {
            return Err(format!(
                "electromechanical parameter b_ns_per_m must be finite and >= 0, got {}",
                self.b_ns_per_m
            ));
        }
        Ok(())
    }

    /// Continuous-time companion form for states [x, x', x''] driven by d = a1 u + a2 h + phi:
    /// x''' = (a0 x - x' - tau2 x'' + d)/tau3. Returns (A, B). Stable iff tau2/tau3 > -a0 > 0
    /// (Routh-Hurwitz).
    pub fn companion(&self, a0: f64) -> ([[f64; 3]; 3], [f64; 3]) {
        let (t2, t3) = self.taus();
        ([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [a0 / t3, -1.0 / t3, -t2 / t3]], [0.0, 0.0, 1.0 / t3])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_duhem_reduces_exactly() {
        let d = DuhemParams::nominal();
        let e = ElectromechParams::default();
        e.validate().unwrap();
        let (a0, a1) = e.reduced();
        assert!((a0 - d.a0).abs() < 1e-9 * d.a0.abs());
        assert!((a1 - d.a1).abs() < 1e-9 * d.a1);
        let (t2, t3) = e.taus();
        // Routh-Hurwitz for tau3 s^3 + tau2 s^2 + s - a0.
        assert!(t2 / t3 > -d.a0, "unstable: tau2 {t2} tau3 {t3}");
        // The inertia terms are small against the slow pole: |a0| tau2 << 1.
        assert!(-d.a0 * t2 < 0.2);
    }

    #[test]
    fn from_duhem_rejects_bad_input() {
        let mut d = DuhemParams::nominal();
        assert!(ElectromechParams::from_duhem(&d, 15.0, -1.0, 3.6e-6, 1500.0, 0.3).unwrap_err().contains('k'));
        // Huge damping: no positive R0.
        assert!(ElectromechParams::from_duhem(&d, 15.0, 4.44e7, 3.6e-6, 1500.0, 50.0).unwrap_err().contains("R0"));
        d.a0 = 1.0;
        assert!(ElectromechParams::from_duhem(&d, 15.0, 4.44e7, 3.6e-6, 1500.0, 0.3).unwrap_err().contains("a0"));
    }
}
