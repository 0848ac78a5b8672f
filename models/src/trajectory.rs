//! Reference trajectories with their derivative: `eval(t) -> (x_ref µm, dx_ref µm/s)`.

// Negated comparisons are deliberate: they also reject NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use serde::{Deserialize, Serialize};

/// The paper's "complex triangular wave" (section 5.2) is only shown in its Fig. 11; this is our
/// definition: a periodic piecewise-linear wave through `vertices_um`, one vertex every `segment_s`
/// seconds, returning to the first vertex after the last (period = vertices.len() * segment_s).
///
/// The default has 8 vertices 0, 20, 8, 36, 14, 28, 4, 16 µm every 0.2 s: triangles of varying
/// height (peaks 20, 36, 28, 16 µm) and varying valleys within the stage's 0-36 µm, 5 breakpoints
/// per second (2.5 Hz triangles, 1.6 s period), slopes 60-140 µm/s. It starts at 0 µm, the stage's
/// rest position.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ComplexTriangle {
    pub vertices_um: Vec<f64>,
    pub segment_s: f64,
}

impl Default for ComplexTriangle {
    fn default() -> Self {
        Self { vertices_um: vec![0.0, 20.0, 8.0, 36.0, 14.0, 28.0, 4.0, 16.0], segment_s: 0.2 }
    }
}

impl ComplexTriangle {
    pub fn period_s(&self) -> f64 {
        self.vertices_um.len() as f64 * self.segment_s
    }

    fn eval(&self, t: f64) -> (f64, f64) {
        let n = self.vertices_um.len();
        let period = self.period_s();
        let tp = t.rem_euclid(period);
        // Clamp guards tp == period after rounding.
        let i = ((tp / self.segment_s).floor() as usize).min(n - 1);
        let a = self.vertices_um[i];
        let b = self.vertices_um[(i + 1) % n];
        let slope = (b - a) / self.segment_s;
        (a + slope * (tp - i as f64 * self.segment_s), slope)
    }
}

/// A reference signal. Derivatives at breakpoints are the right-hand ones.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Trajectory {
    /// amplitude sin(2 pi f t + phase) + offset.
    Sine {
        amplitude: f64,
        frequency_hz: f64,
        phase: f64,
        offset: f64,
    },
    Triangle(ComplexTriangle),
    /// (t_i, value_i): value_i from t_i on (value_0 before t_0); derivative 0 (ideal steps).
    Steps(Vec<(f64, f64)>),
    /// (t_i, value_i) with linear interpolation and its slope; held constant (slope 0) outside.
    Table(Vec<(f64, f64)>),
}

impl Default for Trajectory {
    fn default() -> Self {
        Self::paper_sine(1.0)
    }
}

impl Trajectory {
    /// The paper's reference (section 5.1): 18 sin(2 pi f t - pi/2) + 18 µm, 0-36 µm from 0 at t = 0.
    pub fn paper_sine(frequency_hz: f64) -> Self {
        Self::Sine { amplitude: 18.0, frequency_hz, phase: -std::f64::consts::FRAC_PI_2, offset: 18.0 }
    }

    /// The complex triangular wave with its default shape ([`ComplexTriangle`]).
    pub fn paper_triangle() -> Self {
        Self::Triangle(ComplexTriangle::default())
    }

    /// Checks the parameters; the message names the problem.
    pub fn validate(&self) -> Result<(), String> {
        match self {
            Self::Sine { amplitude, frequency_hz, phase, offset } => {
                for (name, v) in
                    [("amplitude", amplitude), ("frequency_hz", frequency_hz), ("phase", phase), ("offset", offset)]
                {
                    if !v.is_finite() {
                        return Err(format!("sine {name} must be finite, got {v}"));
                    }
                }
                Ok(())
            }
            Self::Triangle(tr) => {
                if tr.vertices_um.len() < 2 {
                    return Err("triangle wave needs at least 2 vertices".into());
                }
                if let Some(v) = tr.vertices_um.iter().find(|v| !v.is_finite()) {
                    return Err(format!("triangle vertex must be finite, got {v}"));
                }
                if !(tr.segment_s.is_finite() && tr.segment_s > 0.0) {
                    return Err(format!("triangle segment_s must be > 0, got {}", tr.segment_s));
                }
                Ok(())
            }
            Self::Steps(pts) => check_points("steps", pts),
            Self::Table(pts) => check_points("table", pts),
        }
    }

    /// (x_ref µm, dx_ref µm/s) at time t. Call [`Trajectory::validate`] once first: invalid
    /// parameters (empty tables, zero segment) give NaN here rather than a panic.
    pub fn eval(&self, t: f64) -> (f64, f64) {
        match self {
            Self::Sine { amplitude, frequency_hz, phase, offset } => {
                let w = 2.0 * std::f64::consts::PI * frequency_hz;
                let (s, c) = (w * t + phase).sin_cos();
                (amplitude * s + offset, amplitude * w * c)
            }
            Self::Triangle(tr) => {
                if tr.vertices_um.is_empty() || !(tr.segment_s > 0.0) {
                    return (f64::NAN, f64::NAN);
                }
                tr.eval(t)
            }
            Self::Steps(pts) => {
                if pts.is_empty() {
                    return (f64::NAN, f64::NAN);
                }
                // Last i with t_i <= t.
                let k = pts.partition_point(|p| p.0 <= t);
                (pts[k.saturating_sub(1)].1, 0.0)
            }
            Self::Table(pts) => {
                if pts.is_empty() {
                    return (f64::NAN, f64::NAN);
                }
                let k = pts.partition_point(|p| p.0 <= t);
                if k == 0 {
                    return (pts[0].1, 0.0);
                }
                if k == pts.len() {
                    return (pts[k - 1].1, 0.0);
                }
                let (t0, x0) = pts[k - 1];
                let (t1, x1) = pts[k];
                let slope = (x1 - x0) / (t1 - t0);
                (x0 + slope * (t - t0), slope)
            }
        }
    }

    /// Parses a two-column CSV text `time,x` (a header line and `#` comments allowed, further
    /// columns ignored) into a `Table`, validated.
    pub fn table_from_csv(text: &str) -> Result<Self, String> {
        let mut pts = Vec::new();
        for (lineno, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut cols = line.split(',').map(str::trim);
            let (a, b) = (cols.next().unwrap_or(""), cols.next());
            let parsed = b.and_then(|b| Some((a.parse::<f64>().ok()?, b.parse::<f64>().ok()?)));
            match parsed {
                Some(p) => pts.push(p),
                None if pts.is_empty() && lineno == 0 => continue, // header
                None => {
                    return Err(format!(
                        "trajectory table line {}: expected `time,x` numbers, got `{line}`",
                        lineno + 1
                    ))
                }
            }
        }
        let tr = Self::Table(pts);
        tr.validate()?;
        Ok(tr)
    }
}

fn check_points(what: &str, pts: &[(f64, f64)]) -> Result<(), String> {
    if pts.is_empty() {
        return Err(format!("{what} trajectory needs at least one point"));
    }
    for (i, &(t, x)) in pts.iter().enumerate() {
        if !(t.is_finite() && x.is_finite()) {
            return Err(format!("{what} point {i} must be finite, got ({t}, {x})"));
        }
        if i > 0 && !(t > pts[i - 1].0) {
            return Err(format!(
                "{what} times must increase strictly: point {i} at t = {t} after t = {}",
                pts[i - 1].0
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_derivative(tr: &Trajectory, ts: &[f64]) {
        for &t in ts {
            let e = 1e-7;
            let fd = (tr.eval(t + e).0 - tr.eval(t - e).0) / (2.0 * e);
            let d = tr.eval(t).1;
            assert!((d - fd).abs() < 1e-5 * (1.0 + d.abs()), "t {t}: {d} vs fd {fd}");
        }
    }

    #[test]
    fn paper_sine() {
        let tr = Trajectory::paper_sine(50.0);
        tr.validate().unwrap();
        assert!(tr.eval(0.0).0.abs() < 1e-12);
        assert!((tr.eval(0.01).0 - 36.0).abs() < 1e-9); // half a period at 50 Hz
        check_derivative(&tr, &[0.0013, 0.005, 0.0171]);
        let (_, d) = tr.eval(0.005); // quarter period: max slope 18 * 2 pi 50
        assert!((d - 18.0 * 2.0 * std::f64::consts::PI * 50.0).abs() < 1e-6);
    }

    #[test]
    fn triangle() {
        let tr = Trajectory::paper_triangle();
        tr.validate().unwrap();
        let ct = ComplexTriangle::default();
        // Vertices hit at k * segment, periodic, within 0-36 µm.
        for (k, &v) in ct.vertices_um.iter().enumerate() {
            let t = k as f64 * 0.2 + 1e-12;
            assert!((tr.eval(t).0 - v).abs() < 1e-9);
            assert!((tr.eval(t + ct.period_s()).0 - v).abs() < 1e-9);
        }
        for k in 0..1000 {
            let x = tr.eval(k as f64 * 0.0037).0;
            assert!((0.0..=36.0).contains(&x));
        }
        assert!((tr.eval(0.1).0 - 10.0).abs() < 1e-12);
        assert_eq!(tr.eval(0.1).1, 100.0);
        assert_eq!(tr.eval(1.5).1, (0.0 - 16.0) / 0.2); // closing segment back to 0
        check_derivative(&tr, &[0.05, 0.33, 0.77, 1.51]);
    }

    #[test]
    fn table_interpolates() {
        let tr = Trajectory::Table(vec![(0.0, 0.0), (1.0, 10.0), (3.0, 6.0)]);
        tr.validate().unwrap();
        assert_eq!(tr.eval(-1.0), (0.0, 0.0));
        assert_eq!(tr.eval(0.5), (5.0, 10.0));
        assert_eq!(tr.eval(2.0), (8.0, -2.0));
        assert_eq!(tr.eval(5.0), (6.0, 0.0));
        check_derivative(&tr, &[0.3, 1.7]);
    }

    #[test]
    fn steps_hold() {
        let tr = Trajectory::Steps(vec![(0.0, 5.0), (0.1, 20.0), (0.2, 10.0)]);
        assert_eq!(tr.eval(-0.5), (5.0, 0.0));
        assert_eq!(tr.eval(0.05), (5.0, 0.0));
        assert_eq!(tr.eval(0.1), (20.0, 0.0));
        assert_eq!(tr.eval(7.0), (10.0, 0.0));
    }

    #[test]
    fn csv_and_validation() {
        let tr = Trajectory::table_from_csv("time,x\n0,0\n# comment\n0.5, 3\n1,4,extra\n").unwrap();
        assert_eq!(tr, Trajectory::Table(vec![(0.0, 0.0), (0.5, 3.0), (1.0, 4.0)]));
        let e = Trajectory::table_from_csv("0,0\n0.5,abc\n").unwrap_err();
        assert!(e.contains("line 2"), "{e}");
        let e = Trajectory::table_from_csv("0,0\n0,1\n").unwrap_err();
        assert!(e.contains("increase"), "{e}");
        assert!(Trajectory::table_from_csv("").unwrap_err().contains("at least"));
        assert!(Trajectory::Triangle(ComplexTriangle { vertices_um: vec![1.0, 2.0], segment_s: 0.0 })
            .validate()
            .is_err());
        assert!(Trajectory::Table(vec![]).eval(1.0).0.is_nan());
        let json = serde_json::to_string(&Trajectory::paper_triangle()).unwrap();
        assert_eq!(serde_json::from_str::<Trajectory>(&json).unwrap(), Trajectory::paper_triangle());
    }
}
