//! Figures like the paper's Figs. 7-12, as SVG (plotters' SVG backend: text is SVG text, no fonts
//! are needed to write them).
use std::path::{Path, PathBuf};

use anyhow::Result;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

pub(crate) use crate::chart::{bounds, finish, lighter, log_label, styled};
pub use crate::chart::{cdf_series, cdf_series_counts, decimate, lines, palette, Series};
use crate::experiment::robust::{RobustSpec, SampleRow};

use super::{
    Gains, Group, SuiteResults, SuiteRun, CONTROLLERS, FREQUENCIES, LOAD_CONTROLLERS, PAYLOADS_G, TRIANGLE_CONTROLLERS,
};

const REF: RGBColor = RGBColor(0, 0, 0);

pub(crate) fn color(controller: &str) -> RGBColor {
    match controller {
        "PID" => RGBColor(0x1f, 0x77, 0xb4),
        "SMC" => RGBColor(0xd6, 0x27, 0x28),
        "AFOSMC" => RGBColor(0x94, 0x67, 0xbd),
        _ => RGBColor(0x2c, 0xa0, 0x2c),
    }
}

/// A controller's legend label: the tuned gains say so (Table 1's stay the bare name).
pub(crate) fn label(controller: &str, gains: Gains) -> String {
    match gains {
        Gains::Table1 => controller.to_string(),
        Gains::Tuned => format!("{controller} tuned"),
    }
}

/// Appended to captions and file stems: empty for Table 1, so those figures stay as they were.
fn caption_suffix(gains: Gains) -> &'static str {
    match gains {
        Gains::Table1 => "",
        Gains::Tuned => ", tuned gains",
    }
}

fn file_suffix(gains: Gains) -> &'static str {
    match gains {
        Gains::Table1 => "",
        Gains::Tuned => "_tuned",
    }
}

/// The columns the figures draw, from a run's trace kept in memory.
struct Trace {
    time: Vec<f64>,
    x_ref: Vec<f64>,
    x_meas: Vec<f64>,
    u: Vec<f64>,
    sigma: Vec<f64>,
}

impl Trace {
    fn of(r: &SuiteRun) -> Trace {
        let col = |n: &str| r.output.recording().and_then(|rec| rec.column(n)).unwrap_or_default();
        Trace { time: col("time"), x_ref: col("x_ref"), x_meas: col("x_meas"), u: col("u"), sigma: col("sigma") }
    }
    fn len(&self) -> usize {
        self.time.len().min(self.x_ref.len()).min(self.x_meas.len())
    }
}

/// Samples of a trace column within [a, b].
fn pick(tr: &Trace, col: &[f64], a: f64, b: f64) -> Vec<(f64, f64)> {
    tr.time.iter().zip(col).filter(|(t, _)| **t >= a && **t <= b).map(|(t, v)| (*t, *v)).collect()
}

fn err(tr: &Trace, a: f64, b: f64) -> Vec<(f64, f64)> {
    (0..tr.len())
        .filter(|&i| tr.time[i] >= a && tr.time[i] <= b)
        .map(|i| (tr.time[i], tr.x_ref[i] - tr.x_meas[i]))
        .collect()
}

/// Figs. 7-9: tracking, error, control action and a zoom on it, for the three controllers.
fn sine_figure(runs: &[&SuiteRun], f: f64, fig: u32, gains: Gains, path: &Path) -> Result<PathBuf> {
    let sfx = caption_suffix(gains);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 1200)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((4, 1));
        let s0 = runs[0].summary();
        // At most three periods of the metric window, so a 100 Hz sine stays readable.
        let (a, b) = (s0.window_start_s, s0.window_end_s.min(s0.window_start_s + 3.0 / f));
        let tr0 = &Trace::of(runs[0]);
        let mut track = vec![Series { label: "x_d".into(), color: REF, points: pick(tr0, &tr0.x_ref, a, b) }];
        let mut errs = Vec::new();
        let mut us = Vec::new();
        let mut zoom = Vec::new();
        // The zoom: 5 ms from a quarter period into the window (steepest part of the sine).
        let za = a + 0.25 / f;
        for r in runs {
            let tr = &Trace::of(r);
            let c = color(r.spec.controller);
            let l = label(r.spec.controller, gains);
            track.push(Series { label: l.clone(), color: c, points: pick(tr, &tr.x_meas, a, b) });
            errs.push(Series { label: l.clone(), color: c, points: err(tr, a, b) });
            us.push(Series { label: l.clone(), color: c, points: pick(tr, &tr.u, a, b) });
            zoom.push(Series { label: l, color: c, points: pick(tr, &tr.u, za, za + 0.005) });
        }
        lines(&panels[0], &format!("Fig. {fig}(a) tracking, {f} Hz{sfx}"), "time (s)", "x (µm)", &track)?;
        lines(&panels[1], &format!("Fig. {fig}(b) error e = x_d - x{sfx}"), "time (s)", "e (µm)", &errs)?;
        lines(&panels[2], &format!("Fig. {fig}(c) control action{sfx}"), "time (s)", "u (V)", &us)?;
        let zcap = format!("Fig. {fig}(c) zoom: 5 ms of u (chattering){sfx}");
        lines(&panels[3], &zcap, "time (s)", "u (V)", &zoom)?;
        root.present()?;
    }
    finish(path, svg)
}

/// Fig. 10: RMS and MAX % bars, grouped by frequency (None without any Table 2 run of these gains).
fn bars_figure(r: &SuiteResults, gains: Gains, path: &Path) -> Result<Option<PathBuf>> {
    if !r.runs.iter().any(|x| x.spec.gains == gains && x.spec.group == Group::Table2) {
        return Ok(None);
    }
    let sfx = caption_suffix(gains);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 700)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((2, 1));
        for (k, (title, unit)) in
            [("Fig. 10(a) RMS error", "RMS (µm)"), ("Fig. 10(b) MAX error", "MAX (%)")].iter().enumerate()
        {
            let val = |c: &str, f: f64| {
                r.find_gains(gains, Group::Table2, c, Some(f), 0.0).map_or(0.0, |x| {
                    if k == 0 {
                        x.summary().metrics.rms_um
                    } else {
                        x.summary().metrics.max_pct
                    }
                })
            };
            let top = FREQUENCIES
                .iter()
                .flat_map(|f| CONTROLLERS.iter().map(move |c| (c, *f)))
                .map(|(c, f)| val(c, f))
                .filter(|v| v.is_finite())
                .fold(0.0, f64::max)
                .max(1e-6)
                * 1.15;
            let mut ch = ChartBuilder::on(&panels[k])
                .caption(format!("{title}{sfx}"), ("sans-serif", 18))
                .margin(10)
                .x_label_area_size(34)
                .y_label_area_size(64)
                .build_cartesian_2d(0.0..3.0, 0.0..top)?;
            ch.configure_mesh()
                .disable_x_mesh()
                .x_labels(7)
                .x_label_formatter(&|x: &f64| {
                    let x = *x;
                    let i = (x - 0.5).round();
                    if (x - 0.5 - i).abs() < 1e-6 && (0.0..3.0).contains(&i) {
                        format!("{} Hz", FREQUENCIES[i as usize])
                    } else {
                        String::new()
                    }
                })
                .y_desc(*unit)
                .draw()?;
            for (j, c) in CONTROLLERS.iter().enumerate() {
                let col = color(c);
                let bars: Vec<Rectangle<(f64, f64)>> = FREQUENCIES
                    .iter()
                    .enumerate()
                    .map(|(i, f)| {
                        let x = i as f64 + 0.1 + 0.2 * j as f64;
                        let v = val(c, *f);
                        Rectangle::new([(x, 0.0), (x + 0.18, if v.is_finite() { v } else { 0.0 })], col.filled())
                    })
                    .collect();
                ch.draw_series(bars)?
                    .label(label(c, gains))
                    .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], col.filled()));
            }
            ch.configure_series_labels().position(SeriesLabelPosition::UpperLeft).border_style(BLACK).draw()?;
        }
        root.present()?;
    }
    finish(path, svg).map(Some)
}

/// Fig. 11: the complex triangular wave, the sliding-mode controllers.
fn triangle_figure(r: &SuiteResults, gains: Gains, path: &Path) -> Result<Option<PathBuf>> {
    let runs: Vec<&SuiteRun> =
        TRIANGLE_CONTROLLERS.iter().filter_map(|c| r.find_gains(gains, Group::Triangle, c, None, 0.0)).collect();
    let Some(first) = runs.first() else { return Ok(None) };
    let sfx = caption_suffix(gains);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 900)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((3, 1));
        let s0 = first.summary();
        let (a, b) = (s0.window_start_s, s0.window_end_s);
        let tr0 = &Trace::of(first);
        let mut track = vec![Series { label: "x_d".into(), color: REF, points: pick(tr0, &tr0.x_ref, a, b) }];
        let (mut errs, mut sig) = (Vec::new(), Vec::new());
        for x in &runs {
            let tr = &Trace::of(x);
            let c = color(x.spec.controller);
            let l = label(x.spec.controller, gains);
            track.push(Series { label: l.clone(), color: c, points: pick(tr, &tr.x_meas, a, b) });
            errs.push(Series { label: l.clone(), color: c, points: err(tr, a, b) });
            sig.push(Series { label: l, color: c, points: pick(tr, &tr.sigma, a, b) });
        }
        let cap = format!("Fig. 11(a) complex triangular wave: tracking{sfx}");
        lines(&panels[0], &cap, "time (s)", "x (µm)", &track)?;
        lines(&panels[1], &format!("Fig. 11(b) errors{sfx}"), "time (s)", "e (µm)", &errs)?;
        // One panel per surface: SMC's e + lambda int e and FOSMC's fractional surface differ by
        // orders of magnitude.
        let cols = panels[2].split_evenly((1, sig.len().max(1)));
        for (area, s) in cols.iter().zip(sig) {
            // The label already says "tuned".
            let cap = format!("Fig. 11(c) sliding surface, {}", s.label);
            lines(area, &cap, "time (s)", "sigma (µm)", &[s])?;
        }
        root.present()?;
    }
    finish(path, svg).map(Some)
}

/// Fig. 12: RMS and MA against the payload, one panel per frequency.
fn loads_figure(r: &SuiteResults, path: &Path) -> Result<PathBuf> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 900)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((3, 1));
        for (k, f) in FREQUENCIES.iter().enumerate() {
            let col = |c: &str, pick: fn(&piezo_models::metrics::Metrics) -> f64| -> Vec<(f64, f64)> {
                PAYLOADS_G
                    .iter()
                    .filter_map(|m| r.find(Group::Load, c, Some(*f), *m).map(|x| (*m, pick(&x.summary().metrics))))
                    .collect()
            };
            // RMS in the controller's colour, MA in a lighter shade of it.
            let series: Vec<Series> = LOAD_CONTROLLERS
                .iter()
                .flat_map(|c| {
                    let k = color(c);
                    [
                        Series { label: format!("{c} RMS"), color: k, points: col(c, |m| m.rms_um) },
                        Series { label: format!("{c} MA"), color: lighter(k), points: col(c, |m| m.ma_um) },
                    ]
                })
                .filter(|s| !s.points.is_empty())
                .collect();
            let (y0, y1) = bounds(series.iter().map(|s| s.points.as_slice()));
            let (y0, y1) = (y0.min(0.0), y1.max(1e-6) * 1.1);
            let mut ch = ChartBuilder::on(&panels[k])
                .caption(format!("Fig. 12({}) payloads, {f} Hz", ["a", "b", "c"][k]), ("sans-serif", 18))
                .margin(10)
                .x_label_area_size(34)
                .y_label_area_size(64)
                .build_cartesian_2d(-20.0..520.0, y0..y1)?;
            ch.configure_mesh().x_desc("payload (g)").y_desc("error (µm)").draw()?;
            for s in &series {
                let c = s.color;
                ch.draw_series(LineSeries::new(s.points.clone(), c.stroke_width(2)))?
                    .label(s.label.as_str())
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
                ch.draw_series(s.points.iter().map(|p| Circle::new(*p, 4, c.filled())))?;
            }
            ch.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
        }
        root.present()?;
    }
    finish(path, svg)
}

/// Fig. 12 with both gain sets: RMS against the payload, Table 1's gains solid, the tuned ones
/// dashed (None without tuned payload runs, e.g. `--no-tuned`).
fn loads_both_figure(r: &SuiteResults, path: &Path) -> Result<Option<PathBuf>> {
    if !r.runs.iter().any(|x| x.spec.gains == Gains::Tuned && x.spec.group == Group::Load) {
        return Ok(None);
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 900)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((3, 1));
        for (k, f) in FREQUENCIES.iter().enumerate() {
            let mut series = Vec::new();
            for gains in [Gains::Table1, Gains::Tuned] {
                for c in LOAD_CONTROLLERS {
                    let points: Vec<(f64, f64)> = PAYLOADS_G
                        .iter()
                        .filter_map(|m| r.find_gains(gains, Group::Load, c, Some(*f), *m))
                        .map(|x| (x.spec.payload_g, x.summary().metrics.rms_um))
                        .filter(|p| p.1.is_finite() && p.1 > 0.0)
                        .collect();
                    if !points.is_empty() {
                        series
                            .push((Series { label: label(c, gains), color: color(c), points }, gains == Gains::Tuned));
                    }
                }
            }
            let cap = format!("Fig. 12({}) RMS against the payload, {f} Hz, both gain sets", ["a", "b", "c"][k]);
            payload_panel(&panels[k], &cap, &series)?;
        }
        root.present()?;
    }
    finish(path, svg).map(Some)
}

/// One panel of RMS against the payload; log y when the series span more than a decade (the tuned
/// gains can be 100x below Table 1's, or in a limit cycle far above). The top of the y range is
/// headroom for the legend, so it covers no curve.
fn payload_panel(area: &DrawingArea<SVGBackend, Shift>, caption: &str, series: &[(Series, bool)]) -> Result<()> {
    let (lo, hi) = series
        .iter()
        .flat_map(|s| s.0.points.iter())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let (lo, hi) = if lo <= hi { (lo, hi) } else { (1e-3, 1.0) };
    let mut b = ChartBuilder::on(area);
    b.caption(caption, ("sans-serif", 18)).margin(10).x_label_area_size(34).y_label_area_size(64);
    if hi / lo > 10.0 {
        // Whole decades (plotters labels a log axis cleanly then), one more on top.
        let y = 10f64.powf(lo.log10().floor())..10f64.powf(hi.log10().ceil() + 1.0);
        let mut ch = b.build_cartesian_2d(-20.0..520.0, y.log_scale())?;
        ch.configure_mesh()
            .light_line_style(WHITE)
            .x_label_formatter(&|x: &f64| format!("{x:.0}"))
            .y_label_formatter(&log_label)
            .x_desc("payload (g)")
            .y_desc("RMS error (µm, log)")
            .draw()?;
        payload_series(&mut ch, series)?;
    } else {
        let mut ch = b.build_cartesian_2d(-20.0..520.0, 0.0..hi * 1.8)?;
        ch.configure_mesh()
            .light_line_style(WHITE)
            .x_label_formatter(&|x: &f64| format!("{x:.0}"))
            .x_desc("payload (g)")
            .y_desc("RMS error (µm)")
            .draw()?;
        payload_series(&mut ch, series)?;
    }
    Ok(())
}

/// The lines and their markers (filled for Table 1's gains, hollow for the tuned ones).
fn payload_series<'a, 'b: 'a, Y: Ranged<ValueType = f64>>(
    ch: &mut ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, Y>>,
    series: &[(Series, bool)],
) -> Result<()> {
    for (s, dashed) in series {
        styled(ch, s, *dashed, 2)?;
        let st = if *dashed { s.color.stroke_width(2) } else { s.color.filled() };
        ch.draw_series(s.points.iter().map(|p| Circle::new(*p, 4, st)))?;
    }
    ch.configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// Write every figure into `dir`: Figs. 7-13 with Table 1's gains, 7-11 again with the tuned
/// ones, the payloads with both, and, given the test set (`study`), its RMS CDF and the margins.
pub fn write_figures(
    r: &SuiteResults,
    dir: &Path,
    study: Option<&(RobustSpec, Vec<SampleRow>)>,
) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for gains in [Gains::Table1, Gains::Tuned] {
        let fs = file_suffix(gains);
        for (fig, f) in [(7, 1.0), (8, 50.0), (9, 100.0)] {
            let runs: Vec<&SuiteRun> =
                CONTROLLERS.iter().filter_map(|c| r.find_gains(gains, Group::Table2, c, Some(f), 0.0)).collect();
            if !runs.is_empty() {
                out.push(sine_figure(&runs, f, fig, gains, &dir.join(format!("fig{fig}_sine_{f}hz{fs}.svg")))?);
            }
        }
        out.extend(bars_figure(r, gains, &dir.join(format!("fig10_rms_max{fs}.svg")))?);
        out.extend(triangle_figure(r, gains, &dir.join(format!("fig11_triangle{fs}.svg")))?);
        if gains == Gains::Table1 {
            out.push(loads_figure(r, &dir.join("fig12_loads.svg"))?);
            out.extend(super::disturbance::figure(r, &dir.join("fig13_disturbance.svg"))?);
        }
    }
    out.extend(loads_both_figure(r, &dir.join("fig12_loads_both.svg"))?);
    if let Some(study) = study {
        out.extend(super::robust_plot::test_cdf_figure(study, &dir.join("fig14_test_cdf.svg"))?);
    }
    out.extend(super::robust_plot::margins_figure(&r.margins, &dir.join("fig15_margins.svg"))?);
    Ok(out)
}
