//! The frequency sweep: every tuned rung of the ablation ladder on the paper's sine
//! 18 sin(2 pi f t - pi/2) + 18 µm at [`POINTS`] log-spaced frequencies from 1 to 200 Hz, on the
//! nominal stage and on the test set's central stage. At each frequency the tracking error's
//! gain |E / X_ref| and phase come from a least-squares fit of e and x_ref to cos, sin and a constant
//! at the reference's frequency over the metric window (whole periods after the first).
//! `sweep.csv` and `fig16_sweep.svg` (Bode-style, one curve per rung).
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Result;
use plotters::prelude::*;

use super::plot::{palette, Series};
use super::{ladder_order, Group, SuiteResults};
use crate::experiment::uncertainty::{Dist, Split, Stage, UncertaintySet};

/// Frequencies of the sweep.
pub const POINTS: usize = 12;
pub const F_LO_HZ: f64 = 1.0;
pub const F_HI_HZ: f64 = 200.0;

/// The sweep's frequencies: log-spaced from [`F_LO_HZ`] to [`F_HI_HZ`], to 3 significant digits.
pub fn frequencies() -> Vec<f64> {
    (0..POINTS)
        .map(|k| {
            let f = F_LO_HZ * (F_HI_HZ / F_LO_HZ).powf(k as f64 / (POINTS - 1) as f64);
            let scale = 10f64.powi(2 - f.log10().floor() as i32);
            (f * scale).round() / scale
        })
        .collect()
}

/// A run's length at frequency `f`: one period to settle, then whole periods covering at least
/// 0.1 s (at least one), rounded up to the 1e-4 s step.
pub fn duration(f: f64) -> f64 {
    let periods = 1.0 + (0.1 * f).ceil().max(1.0);
    (periods / f * 1e4).ceil() / 1e4
}

/// The test stage nearest the set's centre: the least sum of squared distances of its drawn
/// values from each entry's median, each in units of the entry's range (seeds do not count).
pub fn central_stage(set: &UncertaintySet, n: u64) -> Option<Stage> {
    let centre: Vec<Option<(f64, f64)>> = set
        .entries
        .iter()
        .map(|e| match &e.dist {
            Dist::Uniform { lo, hi } => Some((0.5 * (lo + hi), hi - lo)),
            Dist::Choice { values } => {
                let mut v = values.clone();
                v.sort_by(f64::total_cmp);
                let range = v.last().copied().unwrap_or(0.0) - v.first().copied().unwrap_or(0.0);
                Some((v[v.len() / 2], range))
            }
            Dist::Seed => None,
        })
        .collect();
    let distance = |st: &Stage| -> f64 {
        st.values
            .iter()
            .zip(&centre)
            .filter_map(|((_, v), c)| c.map(|(m, r)| if r > 0.0 { ((v - m) / r).powi(2) } else { 0.0 }))
            .sum()
    };
    set.stages(Split::Test, n).into_iter().min_by(|a, b| distance(a).total_cmp(&distance(b)))
}

/// The complex amplitude (re, im) of y's component at angular frequency w over the samples: the
/// least-squares fit y = a cos(w t) + b sin(w t) + c gives a - i b.
pub fn phasor(t: &[f64], y: &[f64], w: f64) -> (f64, f64) {
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    let mut v = nalgebra::Vector3::<f64>::zeros();
    for (&t, &y) in t.iter().zip(y) {
        let b = nalgebra::Vector3::new((w * t).cos(), (w * t).sin(), 1.0);
        m += b * b.transpose();
        v += b * y;
    }
    match m.lu().solve(&v) {
        Some(x) => (x[0], -x[1]),
        None => (f64::NAN, f64::NAN),
    }
}

/// One rung at one frequency on one stage.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    pub rung: &'static str,
    /// `nominal` or `central`.
    pub stage: &'static str,
    pub frequency_hz: f64,
    /// |E / X_ref| at the reference's frequency, and its phase (degrees, in (-180, 180]).
    pub gain: f64,
    pub phase_deg: f64,
    pub rms_um: f64,
    pub saturated_pct: f64,
}

/// The sweep's rows, from the runs' traces.
pub fn rows(r: &SuiteResults) -> Vec<SweepRow> {
    let mut out = Vec::new();
    for x in r.runs.iter().filter(|x| x.spec.group == Group::Sweep) {
        let (Some(f), Some(rec)) = (x.spec.frequency_hz, x.output.recording()) else { continue };
        let (t, e, xr) = (rec.time(), rec.column("e"), rec.column("x_ref"));
        let (Some(e), Some(xr)) = (e, xr) else { continue };
        // The metric window: after the first period.
        let a = 1.0 / f - 1e-9;
        let keep: Vec<usize> = (0..t.len()).filter(|&k| t[k] >= a).collect();
        let pick = |v: &[f64]| keep.iter().map(|&k| v[k]).collect::<Vec<f64>>();
        let w = 2.0 * std::f64::consts::PI * f;
        let tt = pick(&t);
        let (er, ei) = phasor(&tt, &pick(&e), w);
        let (rr, ri) = phasor(&tt, &pick(&xr), w);
        let gain = (er * er + ei * ei).sqrt() / (rr * rr + ri * ri).sqrt();
        let mut phase = (ei.atan2(er) - ri.atan2(rr)).to_degrees();
        if phase <= -180.0 {
            phase += 360.0;
        } else if phase > 180.0 {
            phase -= 360.0;
        }
        let s = x.summary();
        out.push(SweepRow {
            rung: x.spec.controller,
            stage: if x.spec.stage.is_some() { "central" } else { "nominal" },
            frequency_hz: f,
            gain,
            phase_deg: phase,
            rms_um: s.metrics.rms_um,
            saturated_pct: s.saturated_pct,
        });
    }
    out
}

/// sweep.csv.
pub fn csv(rows: &[SweepRow]) -> String {
    let mut s = String::from("controller,stage,frequency_hz,error_gain,error_gain_db,phase_deg,rms_um,saturated_pct\n");
    for x in rows {
        let _ = writeln!(
            s,
            "{},{},{:?},{:?},{:?},{:?},{:?},{:?}",
            x.rung,
            x.stage,
            x.frequency_hz,
            x.gain,
            20.0 * x.gain.log10(),
            x.phase_deg,
            x.rms_um,
            x.saturated_pct
        );
    }
    s
}

/// fig16_sweep.svg: the error gain (dB) and phase against frequency (log), one colour per rung,
/// the nominal stage solid and the central test stage dashed.
pub fn figure(rows: &[SweepRow], path: &Path) -> Result<Option<PathBuf>> {
    if rows.is_empty() {
        return Ok(None);
    }
    let mut gain = Vec::new();
    let mut phase = Vec::new();
    for (k, rung) in ladder_order().into_iter().enumerate() {
        for stage in ["nominal", "central"] {
            let mine: Vec<&SweepRow> = rows.iter().filter(|x| x.rung == rung.name && x.stage == stage).collect();
            if mine.is_empty() {
                continue;
            }
            let label =
                if stage == "nominal" { rung.name.to_string() } else { format!("{} (central test stage)", rung.name) };
            let pts = |f: &dyn Fn(&SweepRow) -> f64| {
                mine.iter().map(|x| (x.frequency_hz, f(x))).filter(|p| p.1.is_finite()).collect()
            };
            gain.push((
                Series { label: label.clone(), color: palette(k), points: pts(&|x| 20.0 * x.gain.log10()) },
                stage != "nominal",
            ));
            phase.push((Series { label, color: palette(k), points: pts(&|x| x.phase_deg) }, stage != "nominal"));
        }
    }
    let span = |s: &[(Series, bool)]| {
        let (lo, hi) = s
            .iter()
            .flat_map(|x| x.0.points.iter())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
        if lo < hi {
            (lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
        } else {
            (lo - 1.0, hi + 1.0)
        }
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1100, 900)).into_drawing_area();
        root.fill(&WHITE)?;
        let areas = root.split_evenly((2, 1));
        let panels = [
            (
                "Fig. 16(a) tracking-error gain |E / X_ref| (dB); solid: nominal stage, dashed: central test stage",
                &gain,
            ),
            ("Fig. 16(b) phase of E / X_ref (degrees)", &phase),
        ];
        for (area, (caption, series)) in areas.iter().zip(panels) {
            let (lo, hi) = span(series);
            let mut ch = ChartBuilder::on(area)
                .caption(caption, ("sans-serif", 18))
                .margin(10)
                .x_label_area_size(34)
                .y_label_area_size(54)
                .build_cartesian_2d((F_LO_HZ * 0.9..F_HI_HZ * 1.1).log_scale(), lo..hi)?;
            ch.configure_mesh().light_line_style(WHITE).x_desc("reference frequency (Hz, log)").draw()?;
            for (s, dashed) in series.iter() {
                let style = ShapeStyle { color: s.color.to_rgba(), filled: false, stroke_width: 2 };
                let pts = s.points.clone();
                let anno = if *dashed {
                    ch.draw_series(DashedLineSeries::new(pts, 6, 4, style))?
                } else {
                    ch.draw_series(LineSeries::new(pts, style))?
                };
                // One legend entry per rung (its colour); the dashed twin is the central test stage.
                if !*dashed {
                    let c = s.color;
                    anno.label(s.label.clone())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
                }
            }
            ch.configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 11))
                .draw()?;
        }
        root.present()?;
    }
    super::plot::finish(path, svg).map(Some)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twelve_log_spaced_points_from_1_to_200_hz() {
        let f = frequencies();
        assert_eq!(f.len(), POINTS);
        assert_eq!((f[0], f[POINTS - 1]), (1.0, 200.0));
        let ratio = (200f64).powf(1.0 / 11.0);
        for w in f.windows(2) {
            // 3 significant digits: within 0.5 % of the exact log spacing
            assert!((w[1] / w[0] / ratio - 1.0).abs() < 0.01, "{w:?}");
        }
        for &x in &f {
            let d = duration(x);
            assert!((d * 1e4 - (d * 1e4).round()).abs() < 1e-6, "a whole number of steps: {d}");
            assert!(d >= 2.0 / x && d - 1.0 / x >= 0.1 - 1e-9, "{x} Hz: {d} s");
        }
    }

    #[test]
    fn phasor_of_a_known_sine() {
        // y = 3 cos(w t + 0.4) + 2 over 1.5 periods (not whole ones): a - i b = 3 e^{i 0.4}
        let w = 2.0 * std::f64::consts::PI * 7.0;
        let t: Vec<f64> = (0..2143).map(|k| k as f64 * 1e-4).collect();
        let y: Vec<f64> = t.iter().map(|t| 3.0 * (w * t + 0.4).cos() + 2.0).collect();
        let (re, im) = phasor(&t, &y, w);
        assert!((re - 3.0 * 0.4f64.cos()).abs() < 1e-9 && (im - 3.0 * 0.4f64.sin()).abs() < 1e-9, "{re} {im}");
    }
}
