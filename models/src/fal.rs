//! Han's `fal` function, the two-power reaching law's building block (paper eq. 22, docs/design.md, "Fal").
//!
//! `fal(s, eps, delta) = |s|^eps sgn(s)` for `|s| > delta`, and `s / delta^(1 - eps)` inside the
//! boundary layer. Both branches equal `delta^eps` at `|s| = delta`, so the function is continuous and
//! odd, and linear through zero inside the layer: `sigma = 0` needs no special case.

/// Han's fal function (eq. 22). `delta` must be > 0 (checked by `ControllerConfig::validate`).
///
/// NaN `sigma` gives NaN (the controller rejects non-finite inputs before they reach here).
#[inline]
pub fn fal(sigma: f64, eps: f64, delta: f64) -> f64 {
    let a = sigma.abs();
    if a > delta {
        a.powf(eps).copysign(sigma)
    } else {
        sigma * delta.powf(eps - 1.0)
    }
}

/// `fal` with its boundary-layer slope `delta^(eps - 1)` precomputed, for the controller's per-sample
/// loop (saves one `powf` per call inside the layer). Gives the same values as [`fal`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Fal {
    pub eps: f64,
    pub delta: f64,
    /// `delta^(eps - 1)`: the slope inside the boundary layer.
    pub slope: f64,
}

impl Fal {
    pub fn new(eps: f64, delta: f64) -> Self {
        Self { eps, delta, slope: delta.powf(eps - 1.0) }
    }

    #[inline]
    pub fn eval(&self, sigma: f64) -> f64 {
        let a = sigma.abs();
        if a > self.delta {
            a.powf(self.eps).copysign(sigma)
        } else {
            sigma * self.slope
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CASES: [(f64, f64); 4] = [(2.1, 0.1), (0.9, 0.01), (0.5, 1.0), (1.5, 2.0)];

    #[test]
    fn continuous_at_boundary_layer() {
        for (eps, delta) in CASES {
            for s in [delta, -delta] {
                let inside = fal(s, eps, delta);
                // just outside: |s|^eps, the other branch
                let outside = fal(s * (1.0 + 1e-12), eps, delta);
                let expect = delta.powf(eps).copysign(s);
                assert!((inside - expect).abs() <= 1e-12 * expect.abs(), "{eps} {delta}");
                assert!((outside - expect).abs() <= 1e-10 * expect.abs(), "{eps} {delta}");
            }
        }
    }

    #[test]
    fn slope_inside_layer_is_delta_pow_eps_minus_one() {
        for (eps, delta) in CASES {
            let slope = delta.powf(eps - 1.0);
            for frac in [-0.99, -0.5, -1e-3, 1e-3, 0.3, 0.99] {
                let s = frac * delta;
                assert!((fal(s, eps, delta) - slope * s).abs() <= 1e-14 * slope * delta);
            }
            // numerical slope at 0 from a central difference
            let h = 1e-6 * delta;
            let d = (fal(h, eps, delta) - fal(-h, eps, delta)) / (2.0 * h);
            assert!((d - slope).abs() <= 1e-9 * slope);
        }
        // the paper's layers: eps2 = 0.9 gives a steeper slope than the outer branch just outside
        assert!((fal(0.005, 0.9, 0.01) / 0.005 - 0.01f64.powf(-0.1)).abs() < 1e-12);
    }

    #[test]
    fn slope_outside_layer_is_power_law() {
        let (eps, delta) = (2.1, 0.1);
        let s: f64 = 3.0;
        let h = 1e-6;
        let d = (fal(s + h, eps, delta) - fal(s - h, eps, delta)) / (2.0 * h);
        assert!((d - eps * s.powf(eps - 1.0)).abs() < 1e-6 * d);
    }

    #[test]
    fn odd_symmetric_and_zero_at_zero() {
        for (eps, delta) in CASES {
            assert_eq!(fal(0.0, eps, delta), 0.0);
            for s in [1e-9, 0.003, 0.05, 0.1, 0.7, 3.0, 40.0] {
                assert_eq!(fal(-s, eps, delta), -fal(s, eps, delta));
            }
        }
    }

    #[test]
    fn cached_form_matches() {
        for (eps, delta) in CASES {
            let f = Fal::new(eps, delta);
            for s in [-50.0, -delta, -0.3 * delta, 0.0, 1e-7, delta, 1.1 * delta, 9.0] {
                let a = f.eval(s);
                let b = fal(s, eps, delta);
                assert!((a - b).abs() <= 1e-15 * b.abs().max(1e-300), "{s}: {a} vs {b}");
            }
        }
    }
}
