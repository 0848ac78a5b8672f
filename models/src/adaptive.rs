//! The adaptive part of AFOSMC (`Algorithm::Afosmc`): an online estimate `phi_hat` of the
//! lumped-disturbance bound, the paper's second future item (section 6: "the proposed FOSMC method is
//! ultimately bounded ... an appropriate adaptive law will be designed to estimate the upper bound of
//! the lump disturbance and reduce the system stabilization error bounds"; Remark 2: k1, k2 were found
//! by trial and error because that bound is unknown).
//!
//! # The law
//!
//! AFOSMC is the FOSMC of eqs. 19-22 (fractional-PI surface by default, docs/design.md, "FOSMC surface") with one more
//! term inside the 1/a1, like k1 and k2 (µm/s):
//!
//! ```text
//! a1 u + a2 h_hat(u) = dx_d - a0 x + lambda D^r e + u2(sigma) + u_a             (eqs. 19-21 + A1)
//! u2  = k1 Fal(sigma, eps1, delta1) + k2 Fal(sigma, eps2, delta2)                (eq. 21, 22)
//! u_a = phi_hat fal(sigma, 0, delta) = phi_hat sat(sigma / delta)                (A2)
//! delta = max(delta_a, phi_hat Ts / kappa)
//! d/dt phi_hat = Proj[phi_min, phi_max]( gamma (|sigma| - delta) - leak (phi_hat - phi_min) )   (A3)
//! ```
//!
//! - (A2) is Han's fal (eq. 22) with exponent 0: `sgn(sigma)` outside the boundary layer, linear
//!   inside it, continuous. No bare sign.
//! - (A3) is the dead-zone law of Plestan, Shtessel, Brégeault & Poznyak ("New methodologies for
//!   adaptive sliding mode control", Int. J. Control 83(9), 2010; the issue's starting point) in its
//!   continuous form: phi_hat grows while sigma is outside the boundary layer and shrinks inside it, so
//!   it settles at the smallest gain that keeps |sigma| at the layer's edge and does not overestimate.
//!   Plus the leakage (sigma-modification, Ioannou & Kokotović 1983) and a projection onto
//!   [phi_min, phi_max] (Ioannou & Sun, "Robust Adaptive Control", 1996, section 8.5.5).
//! - **The one boundary layer is both the switching term's layer and the adaptation's dead zone** (the
//!   choice of Slotine & Coetsee, 1986, adaptation on the distance to the layer): once |sigma| is inside
//!   the layer the linear part of u_a handles it and the estimate stops growing. With a dead zone
//!   thinner than the layer the estimate would have no equilibrium (it would grow to phi_max while
//!   |sigma| sat in the linear part); with a thicker one the layer would add nothing.
//! - **Why the layer widens with phi_hat (sampling).** A sampled switching term of gain phi_hat moves
//!   sigma by up to phi_hat Ts per sample: a discrete-time SMC's quasi-sliding band. Inside a layer of
//!   width delta the term is linear with slope phi_hat/delta, a per-sample loop gain phi_hat Ts/delta.
//!   `delta >= phi_hat Ts / kappa` caps that gain at kappa however large phi_hat becomes, so the
//!   adaptive term cannot ring or chatter once kappa is below what the loop tolerates. That limit is
//!   the stage's, not the controller's: with one sample of computation delay alone the loop
//!   sigma_(k+1) = sigma_k - g sigma_(k-1) is critically damped at g = 1/4 (double root of
//!   z^2 - z + 1/4), and a structural mode lowers it. On the paper suite's stage (one sample of delay,
//!   10 % model mismatch, flexure mode 1.5 kHz, zeta 0.3, falling to 1.06 kHz with a 500 g payload,
//!   16-bit converters; 1 Hz sine, no noise) u's total variation equals FOSMC's up to kappa = 0.2 at
//!   every payload, and
//!   at 500 g it is 1.7x FOSMC's at kappa = 0.225 and 2.4x at 1/4 (ringing near the flexure mode). The
//!   default kappa = 0.1 keeps a 2x margin, as the default lambda does (`ControllerConfig::fosmc_lambda`).
//!   A stage without a structural mode near 1 kHz may use up to 1/4. delta_a is the floor of the layer,
//!   set by the sensor noise (below). Above the kink phi_hat = kappa delta_a / Ts the layer's share of
//!   (A3), -gamma (Ts/kappa) phi_hat, is itself a leakage of rate gamma Ts / kappa.
//! - In continuous time (Ts -> 0) delta = delta_a and (A3) is the issue's law exactly.
//!
//! **Units.** sigma, delta, delta_a in µm; phi_hat, phi_min, phi_max, phi_hat0 in µm/s (the units of
//! phi in eq. 7 and of the k1, k2 terms); gamma in 1/s^2 ((µm/s) per (µm s)); leak in 1/s; kappa
//! dimensionless.
//!
//! # Lyapunov argument (bounded signals)
//!
//! With the observer exact (h_hat = h, docs/design.md, "The observer in the control law") and the fractional operators exact
//! (d/dt lambda D^(r-1) e = lambda D^r e), eq. 7 and (A1) give, for the fractional-PI surface
//! sigma = e + lambda D^(r-1) e (e = x_d - x, so phi enters with a minus sign):
//!
//! ```text
//! d sigma/dt = -u2(sigma) - u_a - phi(t)
//! ```
//!
//! Assumptions: (H1) |phi(t)| <= Phi with phi_min <= Phi <= phi_max, where phi lumps the external
//! disturbance, the model errors and what the Oustaloup pair and the observer miss; (H2) |dphi/dt| is
//! bounded (only the sampled version needs it: within one sample phi moves by at most
//! Ts sup|dphi/dt|, which the quasi-sliding band must absorb, and phi_hat can follow a moving bound
//! only as fast as (A3) adapts); (H3) u is not clamped (the adaptation is frozen on samples where it
//! is and e pushes further, the same conditional integration as the fractional operators);
//! (H4) continuous time, so delta = delta_a.
//!
//! 1. **Projection**: phi_hat(t) is in [phi_min, phi_max] for every input whatsoever, so |u_a| <=
//!    phi_max.
//! 2. **Never worse than FOSMC**: outside the layer d|sigma|/dt = -|u2(sigma)| - phi_hat - phi sgn(sigma)
//!    <= -|u2(sigma)| + Phi - phi_min, so |sigma| is ultimately bounded by the paper's region (eqs. 36-39)
//!    with Phi replaced by Phi - phi_min, whatever the adaptation does. This survives noise: noise
//!    perturbs u2 and u_a by bounded amounts.
//! 3. **What the adaptation buys**: with sigma_D = sigma - delta sat(sigma/delta) (the distance from the
//!    layer) take V = sigma_D^2/2 + (Phi - phi_hat)^2/(2 gamma). Outside the layer
//!    sigma_D dsigma/dt <= -|sigma_D| (|u2| + phi_hat - Phi) and, by (A3) unprojected,
//!    -(Phi - phi_hat) dphi_hat/dt / gamma = -(Phi - phi_hat)|sigma_D| + (leak/gamma)(Phi - phi_hat)(phi_hat - phi_min);
//!    the projection only removes terms that would increase V (it acts at phi_max only when pushing
//!    up, at phi_min only when pushing down, and Phi lies in between). So
//!    `dV/dt <= -|sigma_D| u2(delta) + leak (Phi - phi_min)^2 / (4 gamma)` outside the layer; inside it
//!    sigma_D = 0 and phi_hat only decreases, so there V <= max(V on entry, (Phi - phi_min)^2/(2 gamma)).
//!    With leak = 0, V(t) <= max(V(0), (Phi - phi_min)^2/(2 gamma)) for all t: V, phi_hat and sigma are
//!    bounded (a leak adds a term of order leak/gamma). Once sigma has been in the layer with
//!    phi_hat <= Phi (from phi_hat0 = phi_min, the first time it gets there),
//!    `|sigma| <= delta + (Phi - phi_min)/sqrt(gamma)` from then on, independently of k1, k2. e is
//!    bounded because the surface is inverted by a stable
//!    filter (e = s^(1-r) sigma / (s^(1-r) + lambda)), u by the clamp, h and h_hat by the Duhem model
//!    for bounded u.
//! 4. **Only ultimately bounded**: sigma does not go to 0 and phi_hat does not go to Phi. For a constant
//!    phi = +-Phi the equilibrium is |sigma*| = delta + leak (phi_hat* - phi_min)/gamma with
//!    phi_hat* = Phi - u2(sigma*): phi_hat estimates the part of the bound the two-power law leaves at the
//!    layer's edge; FOSMC alone sits at u2(sigma*) = Phi (eq. 36), a larger sigma* (at Phi = 500 µm/s
//!    with the defaults, Ts = 1e-4 s: 0.34 µm against 0.80 µm, phi_hat* = 343 µm/s).
//! 5. **What the leakage and the projection buy**: the projection alone gives boundedness (item 1) and
//!    keeps a faulty or noisy sigma from claiming more than phi_max of control; the leakage gives
//!    boundedness even without projection (sigma-modification: phi_hat <= phi_min + gamma sup(|sigma| -
//!    delta)/leak) and forgetting at rate leak, at the price of the bias leak (phi_hat - phi_min)/gamma
//!    on |sigma*|. Here the (|sigma| - delta) drive already forgets (at least gamma (delta - |sigma|)
//!    inside the layer) and the layer's own share leaks at gamma Ts / kappa above the kink, so the
//!    default leak is 0.
//! 6. **Noise and the dead zone**: the law sees the measured sigma_m = sigma + nu, nu the sensor noise
//!    through the surface filter (RMS s_n = noise x ||1 + lambda D^(r-1)||_2). With no disturbance,
//!    sigma ~ 0 and E|sigma_m| = 0.8 s_n (Gaussian): with delta_a > 0.8 s_n the mean drive at phi_min is
//!    negative, the projection holds phi_hat there, and a sample above delta_a lifts it by
//!    gamma Ts (|sigma_m| - delta_a) for that sample only. Under a disturbance the noise shifts the
//!    equilibrium of item 4 by at most the noise amplitude. Noise never makes phi_hat grow without
//!    bound: above the kink the layer widens with phi_hat, so a noise level E|sigma_m| above delta_a
//!    lifts phi_hat to at most about kappa E|sigma_m| / Ts.
//!
//! # Sampling (exact)
//!
//! Over a sample sigma is held (the controller knows sigma_k only), so (A3) is the scalar ODE
//! `dphi/dt = gamma (s - max(delta_a, phi Ts/kappa)) - leak (phi - phi_min)`, s = |sigma_k|: piecewise
//! linear and decreasing in phi, with a kink at phi_c = kappa delta_a / Ts. [`AdaptiveGain::advance`]
//! integrates it exactly (an exponential per linear piece; the kink crossing time by a logarithm),
//! then clamps. Its solution is monotone in time, so clamping the unprojected solution is exactly the
//! projected solution. Unconditionally stable: any gamma, leak and Ts give a contraction towards the
//! ODE's equilibrium, never an overshoot. The control uses phi_hat_k and delta(phi_hat_k); phi_hat
//! then advances to phi_hat_(k+1).
//!
//! # Defaults (nominal stage, Table 1 gains, Ts = 1e-4 s, 4 nm RMS sensor noise)
//!
//! - `gamma = 6.4e4 1/s^2`: K = k1 delta1^(eps1-1) + k2 delta2^(eps2-1) = 31.8 + 475.5 = 507 1/s is the
//!   two-power law's slope inside its boundary layers, and about its slope at the equilibria of
//!   interest (559 1/s at |sigma| = 0.34 µm). Linearised around an equilibrium, (sigma, phi_hat) obey
//!   s^2 + K s + gamma = 0 (below the kink, leak = 0): gamma = K^2/4 = 6.4e4 makes it critically
//!   damped, a double pole at -K/2 = -254 1/s: phi_hat settles in about 20 ms without overshoot (above
//!   the kink the layer's leak gamma Ts/kappa = 64 1/s adds damping). Larger gamma rings, smaller is
//!   slower (closed loops change little between 1.6e4 and 1e6).
//! - `delta_a = 0.02 µm`: three times s_n = 4 nm x ||1 + lambda D^(r-1)||_2 = 4 nm x 1.650 = 6.6 nm (the
//!   discrete filter's H2 norm at the defaults; 6.7 nm measured in closed loop). The mean drive at
//!   phi_min is then -gamma (3 - 0.8) s_n < 0, 0.27 % of the samples exceed delta_a, and each lifts
//!   phi_hat by gamma Ts (|sigma_m| - delta_a) < 0.13 µm/s (|sigma_m| < 6 s_n).
//! - `leak = 0 1/s`: see item 5.
//! - `phi_min = 0 µm/s`, `phi_hat0 = 0 µm/s`: no adaptive contribution without evidence; AFOSMC starts
//!   as FOSMC (with gamma = 0 it is FOSMC, bit for bit).
//! - `phi_max = 6000 µm/s`: the lumped disturbance of a 10 % error of a1 at full output,
//!   0.1 a1 u_max = 0.1 x 6140 x 10 = 6140 µm/s (the paper suite's stage has a1 -10 %), rounded down; u_a
//!   then claims at most phi_max/a1 = 1 V of the 10 V range. In simulation the estimate stayed below
//!   2400 µm/s in every case tried (1-100 Hz, payloads 0-500 g and phi steps of +-2000 µm/s on the
//!   suite's stage), so the projection is a safety cap, not a working limit.
//! - `kappa = 0.1`: half the largest value at which the adaptive term adds no ringing on the paper
//!   suite's stage with a 500 g payload (0.2; see "Why the layer widens" above).
use serde::{Deserialize, Serialize};

/// The parameters of the adaptive law (the FMU parameters of the same names). Defaults: see the module
/// docs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdaptiveParams {
    /// adaptation gain (1/s^2): d phi_hat/dt per µm of |sigma| outside the layer
    pub gamma: f64,
    /// dead zone and floor of the boundary layer (µm), against sensor noise
    pub delta_a: f64,
    /// leakage towards phi_min (1/s), sigma-modification
    pub leak: f64,
    /// projection bounds of phi_hat (µm/s), 0 <= phi_min <= phi_max
    pub phi_min: f64,
    pub phi_max: f64,
    /// phi_hat at the start and after a reset (µm/s), in [phi_min, phi_max]
    pub phi_hat0: f64,
    /// largest per-sample loop gain of the adaptive term inside its layer, 0 < kappa <= 1: the layer
    /// is max(delta_a, phi_hat Ts / kappa)
    pub kappa: f64,
}

impl Default for AdaptiveParams {
    fn default() -> Self {
        Self { gamma: 6.4e4, delta_a: 0.02, leak: 0.0, phi_min: 0.0, phi_max: 6000.0, phi_hat0: 0.0, kappa: 0.1 }
    }
}

impl AdaptiveParams {
    /// Checks every parameter; the message names the offending one.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("gamma", self.gamma),
            ("delta_a", self.delta_a),
            ("leak", self.leak),
            ("phi_min", self.phi_min),
            ("phi_max", self.phi_max),
            ("phi_hat0", self.phi_hat0),
            ("kappa", self.kappa),
        ] {
            if !v.is_finite() {
                return Err(format!("AFOSMC parameter {name} must be finite, got {v}"));
            }
        }
        for (name, v) in [("gamma", self.gamma), ("delta_a", self.delta_a), ("leak", self.leak)] {
            if v < 0.0 {
                return Err(format!("AFOSMC parameter {name} must be >= 0, got {v}"));
            }
        }
        if self.phi_min < 0.0 {
            return Err(format!(
                "AFOSMC parameter phi_min = {} must be >= 0 (phi_hat is a bound: a negative one would push sigma away)",
                self.phi_min
            ));
        }
        if !(self.kappa > 0.0 && self.kappa <= 1.0) {
            return Err(format!(
                "AFOSMC parameter kappa = {} must lie in (0, 1] (a per-sample gain above 1 is unstable even without delay)",
                self.kappa
            ));
        }
        if self.phi_max < self.phi_min {
            return Err(format!("AFOSMC parameters: phi_max = {} must be >= phi_min = {}", self.phi_max, self.phi_min));
        }
        if !(self.phi_min..=self.phi_max).contains(&self.phi_hat0) {
            return Err(format!(
                "AFOSMC parameter phi_hat0 = {} must lie in [phi_min, phi_max] = [{}, {}]",
                self.phi_hat0, self.phi_min, self.phi_max
            ));
        }
        Ok(())
    }
}

/// `(1 - e^(-l tau)) / l` (tau at l = 0): y' = a - l y gives y(tau) = y0 + (a - l y0) psi(l, tau).
#[inline]
fn psi(l: f64, tau: f64) -> f64 {
    if l > 0.0 {
        -(-l * tau).exp_m1() / l
    } else {
        tau
    }
}

/// The adaptive law discretised at a sample time (rebuilt by the controller when Ts changes).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdaptiveGain {
    p: AdaptiveParams,
    ts: f64,
    /// kappa / Ts (1/s): the largest slope of u_a inside its layer
    slope_max: f64,
    /// phi_hat above which the layer is phi_hat / slope_max rather than delta_a: delta_a slope_max
    phi_kink: f64,
    /// rates of the two linear pieces (below / above the kink): leak, leak + gamma / slope_max
    rate_lo: f64,
    rate_hi: f64,
    /// psi(rate, Ts) of each piece
    psi_lo: f64,
    psi_hi: f64,
}

impl AdaptiveGain {
    /// `p` must satisfy [`AdaptiveParams::validate`], `ts` > 0 (the controller checks both).
    pub fn new(p: &AdaptiveParams, ts: f64) -> Self {
        let slope_max = p.kappa / ts;
        let rate_lo = p.leak;
        let rate_hi = p.leak + p.gamma / slope_max;
        Self {
            p: *p,
            ts,
            slope_max,
            phi_kink: p.delta_a * slope_max,
            rate_lo,
            rate_hi,
            psi_lo: psi(rate_lo, ts),
            psi_hi: psi(rate_hi, ts),
        }
    }

    pub fn params(&self) -> &AdaptiveParams {
        &self.p
    }

    pub fn sample_time(&self) -> f64 {
        self.ts
    }

    /// The boundary layer (and dead zone) for the estimate `phi_hat` (µm): max(delta_a, phi_hat Ts/kappa).
    #[inline]
    pub fn layer(&self, phi_hat: f64) -> f64 {
        self.p.delta_a.max(phi_hat / self.slope_max)
    }

    /// The estimate where the layer stops being delta_a (µm/s): kappa delta_a / Ts.
    pub fn kink(&self) -> f64 {
        self.phi_kink
    }

    /// The switching term u_a = phi_hat fal(sigma, 0, delta) = phi_hat sat(sigma/delta) (µm/s), delta =
    /// [`AdaptiveGain::layer`]. 0 when the layer is 0 (phi_hat = 0 with delta_a = 0).
    #[inline]
    pub fn term(&self, phi_hat: f64, sigma: f64) -> f64 {
        let d = self.layer(phi_hat);
        if d > 0.0 {
            phi_hat * (sigma / d).clamp(-1.0, 1.0)
        } else {
            0.0
        }
    }

    /// The drive a and rate l of the linear piece (`upper`: above the kink), dphi/dt = a - l phi.
    #[inline]
    fn piece(&self, upper: bool, s: f64) -> (f64, f64) {
        let p = &self.p;
        if upper {
            (p.gamma * s + p.leak * p.phi_min, self.rate_hi)
        } else {
            (p.gamma * (s - p.delta_a) + p.leak * p.phi_min, self.rate_lo)
        }
    }

    /// phi_hat one sample later: the exact solution of (A3) over Ts with sigma held, projected onto
    /// [phi_min, phi_max] (see the module docs). `phi_hat` must lie in [phi_min, phi_max] and `sigma`
    /// be finite.
    #[inline]
    pub fn advance(&self, phi_hat: f64, sigma: f64) -> f64 {
        let s = sigma.abs();
        let k = self.phi_kink;
        let upper = if phi_hat != k {
            phi_hat > k
        } else {
            // on the kink: the piece the trajectory moves into (both give the same slope there)
            let (a, l) = self.piece(true, s);
            a - l * k > 0.0
        };
        let (a, l) = self.piece(upper, s);
        let f0 = a - l * phi_hat;
        let mut y = phi_hat + f0 * if upper { self.psi_hi } else { self.psi_lo };
        let crosses = if upper { f0 < 0.0 && y < k } else { f0 > 0.0 && y > k };
        if crosses {
            // Time to reach the kink along this piece, psi(l, tau) = (k - phi_hat)/f0, then the rest of
            // the sample along the other piece from the kink (the solution is monotone: it stays there).
            let q = (k - phi_hat) / f0;
            let tau = if l > 0.0 { -(-l * q).ln_1p() / l } else { q };
            let tau = if tau.is_nan() { self.ts } else { tau.clamp(0.0, self.ts) };
            let (a2, l2) = self.piece(!upper, s);
            y = k + (a2 - l2 * k) * psi(l2, self.ts - tau);
        }
        y.clamp(self.p.phi_min, self.p.phi_max)
    }

    /// The constant-disturbance equilibrium of item 4 of the module docs for a reaching law `u2`
    /// (|sigma| -> |u2|, increasing): the (phi_hat*, |sigma|*) with u2(sigma*) + phi_hat* = phi_abs and
    /// |sigma*| = layer(phi_hat*) + leak (phi_hat* - phi_min)/gamma, projected (gamma > 0). By bisection
    /// on phi_hat; for tests and design (not on the per-sample path).
    pub fn equilibrium(&self, phi_abs: f64, u2: impl Fn(f64) -> f64) -> (f64, f64) {
        let p = &self.p;
        let sigma_of = |ph: f64| self.layer(ph) + if p.gamma > 0.0 { p.leak * (ph - p.phi_min) / p.gamma } else { 0.0 };
        // residual u2(sigma(ph)) + ph - phi_abs is increasing in ph
        let res = |ph: f64| u2(sigma_of(ph)) + ph - phi_abs;
        let (mut lo, mut hi) = (p.phi_min, p.phi_max);
        if res(lo) >= 0.0 {
            return (lo, sigma_of(lo));
        }
        if res(hi) <= 0.0 {
            return (hi, sigma_of(hi));
        }
        for _ in 0..200 {
            let m = 0.5 * (lo + hi);
            if res(m) > 0.0 {
                hi = m
            } else {
                lo = m
            }
        }
        (lo, sigma_of(lo))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const TS: f64 = 1e-4;

    /// RK4 on the unprojected ODE, fine steps, as an independent reference for `advance`.
    fn rk4(g: &AdaptiveGain, phi: f64, s: f64, n: usize) -> f64 {
        let p = g.params();
        let f = |y: f64| p.gamma * (s - g.layer(y)) - p.leak * (y - p.phi_min);
        let h = g.sample_time() / n as f64;
        let mut y = phi;
        for _ in 0..n {
            let k1 = f(y);
            let k2 = f(y + 0.5 * h * k1);
            let k3 = f(y + 0.5 * h * k2);
            let k4 = f(y + h * k3);
            y += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        y
    }

    #[test]
    fn advance_is_the_exact_solution_of_the_sampled_law() {
        // Both pieces, both directions, kink crossings, with and without leak; the large gamma makes
        // each sample move phi a lot, so a first-order scheme would be visibly off. The kink makes f
        // only Lipschitz there, so RK4's error is O(h^2) per crossing: with 20000 substeps of a sample,
        // h f'' jumps ~ (Ts/2e4) gamma Ts/kappa ~ 1e-8 relative, far below the tolerance 1e-6 relative.
        for (gamma, leak, kappa) in
            [(6.4e4, 0.0, 0.1), (6.4e4, 3.0, 0.25), (5e7, 0.0, 0.1), (5e7, 40.0, 1.0), (0.0, 7.0, 0.1)]
        {
            let p = AdaptiveParams { gamma, leak, phi_min: 5.0, phi_max: 1e6, phi_hat0: 5.0, delta_a: 0.02, kappa };
            let g = AdaptiveGain::new(&p, TS);
            let k = g.kink();
            for phi in [5.0, 0.5 * k, 0.999 * k, k, 1.001 * k, 2.0 * k, 300.0, 2e4] {
                for s in [0.0, 0.01, 0.02, 0.0205, 0.1, 0.5, 3.0] {
                    let exact = g.advance(phi, s);
                    let reference = rk4(&g, phi, s, 20_000).clamp(p.phi_min, p.phi_max);
                    let tol = 1e-6 * reference.abs().max(1.0);
                    assert!(
                        (exact - reference).abs() <= tol,
                        "gamma {gamma} leak {leak} phi {phi} s {s}: {exact} vs RK4 {reference}"
                    );
                    // the sign of sigma does not matter
                    assert_eq!(g.advance(phi, -s), exact);
                }
            }
        }
    }

    #[test]
    fn advance_contracts_without_overshoot_for_any_gain() {
        // The ODE's equilibrium for held s: the sampled map moves towards it and never beyond, even
        // for gains at which an explicit (Euler) update would oscillate.
        for gamma in [1e3, 6.4e4, 1e8, 1e12] {
            let p = AdaptiveParams { gamma, phi_max: 1e9, ..Default::default() };
            let g = AdaptiveGain::new(&p, TS);
            for s in [0.03, 0.2, 1.0] {
                // equilibrium of dphi/dt = gamma (s - layer(phi)): layer(phi*) = s
                let eq = (s * p.kappa / TS).max(0.0);
                let mut phi = 0.0;
                for _ in 0..100_000 {
                    let next = g.advance(phi, s);
                    // monotone, to rounding at the equilibrium itself
                    assert!(
                        next >= phi - 1e-12 * eq && next <= eq * (1.0 + 1e-12),
                        "gamma {gamma} s {s}: {phi} -> {next} (eq {eq})"
                    );
                    phi = next;
                }
                let mut phi = 1e8_f64.min(p.phi_max);
                for _ in 0..1000 {
                    let next = g.advance(phi, s);
                    assert!(
                        next <= phi + 1e-12 * eq && next >= eq * (1.0 - 1e-12),
                        "gamma {gamma} s {s}: {phi} -> {next} (eq {eq})"
                    );
                    phi = next;
                }
            }
        }
    }

    #[test]
    fn term_is_fal_with_exponent_zero() {
        let p = AdaptiveParams::default();
        let g = AdaptiveGain::new(&p, TS);
        for phi in [1.0, 19.0, 20.0, 343.0, 6000.0] {
            let d = g.layer(phi);
            let want_d = (0.02f64).max(phi * TS / p.kappa);
            assert!((d - want_d).abs() <= 2.0 * f64::EPSILON * want_d, "phi {phi}: layer {d} vs {want_d}");
            for s in [-10.0, -d, -0.3 * d, 0.0, 1e-9, 0.7 * d, d, 2.0 * d, 5.0] {
                let want = phi * crate::fal::fal(s, 0.0, d);
                let got = g.term(phi, s);
                assert!((got - want).abs() <= 4.0 * f64::EPSILON * phi, "phi {phi} s {s}: {got} vs {want}");
            }
            // the per-sample gain inside the layer never exceeds kappa
            assert!(phi / d * TS <= p.kappa * (1.0 + 1e-15), "phi {phi}");
        }
        let z = AdaptiveGain::new(&AdaptiveParams { delta_a: 0.0, ..Default::default() }, TS);
        assert_eq!(z.term(0.0, 0.0), 0.0);
        assert_eq!(z.term(0.0, 1.0), 0.0);
    }

    #[test]
    fn validate_names_the_bad_parameter() {
        assert_eq!(AdaptiveParams::default().validate(), Ok(()));
        let d = AdaptiveParams::default;
        let cases = [
            (AdaptiveParams { gamma: -1.0, ..d() }, "gamma"),
            (AdaptiveParams { gamma: f64::NAN, ..d() }, "gamma"),
            (AdaptiveParams { delta_a: -0.01, ..d() }, "delta_a"),
            (AdaptiveParams { leak: -1.0, ..d() }, "leak"),
            (AdaptiveParams { leak: f64::INFINITY, ..d() }, "leak"),
            (AdaptiveParams { phi_min: -1.0, phi_hat0: 0.0, ..d() }, "phi_min"),
            (AdaptiveParams { phi_max: f64::INFINITY, ..d() }, "phi_max"),
            (AdaptiveParams { phi_min: 10.0, phi_max: 5.0, phi_hat0: 7.0, ..d() }, "phi_max"),
            (AdaptiveParams { phi_hat0: 7000.0, ..d() }, "phi_hat0"),
            (AdaptiveParams { phi_min: 10.0, phi_hat0: 5.0, ..d() }, "phi_hat0"),
            (AdaptiveParams { kappa: 0.0, ..d() }, "kappa"),
            (AdaptiveParams { kappa: 1.5, ..d() }, "kappa"),
            (AdaptiveParams { kappa: f64::NAN, ..d() }, "kappa"),
        ];
        for (p, name) in cases {
            let e = p.validate().unwrap_err();
            assert!(e.contains(name), "{name}: {e}");
        }
        // the limits themselves are fine
        assert_eq!(AdaptiveParams { gamma: 0.0, delta_a: 0.0, phi_max: 0.0, kappa: 1.0, ..d() }.validate(), Ok(()));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]
        /// Projection: whatever the parameters, sample times and sigma sequence (including huge and
        /// sign-alternating ones), phi_hat never leaves [phi_min, phi_max] and stays finite.
        #[test]
        fn phi_hat_never_leaves_its_bounds(
            gamma in prop_oneof![Just(0.0), 0.0..1e12f64],
            leak in prop_oneof![Just(0.0), 0.0..1e6f64],
            delta_a in prop_oneof![Just(0.0), 0.0..10.0f64],
            phi_min in 0.0..1e4f64,
            width in prop_oneof![Just(0.0), 0.0..1e5f64],
            start in 0.0..=1.0f64,
            kappa in prop_oneof![Just(0.1), Just(1.0), 1e-6..=1.0f64],
            ts in prop_oneof![Just(1e-4), 1e-7..1e-1f64],
            sigmas in proptest::collection::vec(prop_oneof![-1e9..1e9f64, -1.0..1.0f64, Just(0.0)], 1..400),
        ) {
            let phi_max = phi_min + width;
            let p = AdaptiveParams { gamma, leak, delta_a, phi_min, phi_max, phi_hat0: phi_min + start * width, kappa };
            prop_assert!(p.validate().is_ok());
            let g = AdaptiveGain::new(&p, ts);
            let mut phi = p.phi_hat0;
            for s in sigmas {
                phi = g.advance(phi, s);
                prop_assert!(phi.is_finite() && (phi_min..=phi_max).contains(&phi), "phi {phi} outside [{phi_min}, {phi_max}]");
                let u = g.term(phi, s);
                prop_assert!(u.is_finite() && u.abs() <= phi);
            }
        }
    }
}
