//! Figures of the robust comparison: the test set's RMS CDF per reference (Fig. 14) and the
//! empirical stability margins (Fig. 15).
use std::path::{Path, PathBuf};

use anyhow::Result;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::margins::{Margin, GAIN_SPAN, MAX_EXTRA_DELAY};
use super::plot::{cdf_series, color, finish, label, lighter, log_label, styled, Series};
use super::{study_label, Gains, TEST_REFERENCES, TUNED_CONTROLLERS};
use crate::experiment::robust::{cdf_groups, RobustSpec, SampleRow};

/// Fig. 14: one panel per reference, one CDF per controller and gain set (Table 1's solid, the
/// tuned ones dashed). None when the study has no sample.
pub fn test_cdf_figure(study: &(RobustSpec, Vec<SampleRow>), path: &Path) -> Result<Option<PathBuf>> {
    let (spec, rows) = study;
    if rows.is_empty() {
        return Ok(None);
    }
    let groups = cdf_groups(spec, rows);
    let panels: Vec<Vec<(Series, bool)>> = TEST_REFERENCES
        .iter()
        .map(|f| {
            let mut series = Vec::new();
            for gains in [Gains::Table1, Gains::Tuned] {
                for c in TUNED_CONTROLLERS {
                    let want = study_label(c, gains, *f);
                    if let Some((_, rms, div)) = groups.iter().find(|g| g.0 == want) {
                        series.push((cdf_series(&label(c, gains), rms, *div, color(c)), gains == Gains::Tuned));
                    }
                }
            }
            series
        })
        .collect();
    // One x range for all panels, in whole decades (plotters labels a log axis cleanly then), so
    // the references compare at a glance.
    let (lo, hi) = panels
        .iter()
        .flatten()
        .flat_map(|s| s.0.points.iter())
        .filter(|p| p.0 > 0.0)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let x = if lo < hi { (10f64.powf(lo.log10().floor()), 10f64.powf(hi.log10().ceil())) } else { (1e-3, 10.0) };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1200, 900)).into_drawing_area();
        root.fill(&WHITE)?;
        let areas = root.split_evenly((2, 2));
        for (k, (f, series)) in TEST_REFERENCES.iter().zip(&panels).enumerate() {
            let cap = format!(
                "Fig. 14({}) RMS over {} test stages, {}",
                ["a", "b", "c", "d"][k],
                spec.samples,
                f.map_or("the triangle".to_string(), |f| format!("{f} Hz sine"))
            );
            cdf_panel(&areas[k], &cap, x, series)?;
        }
        root.present()?;
    }
    finish(path, svg).map(Some)
}

/// One CDF panel on a log RMS axis (the RMS spans 1e-3..10 µm across gain sets).
fn cdf_panel(
    area: &DrawingArea<SVGBackend, Shift>,
    caption: &str,
    (lo, hi): (f64, f64),
    series: &[(Series, bool)],
) -> Result<()> {
    let mut ch = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(34)
        .y_label_area_size(54)
        .build_cartesian_2d((lo..hi).log_scale(), 0.0..1.02)?;
    ch.configure_mesh()
        .light_line_style(WHITE)
        .x_label_formatter(&log_label)
        .x_desc("RMS error (µm, log)")
        .y_desc("share of stages <= RMS")
        .draw()?;
    for (s, dashed) in series {
        // A log axis has no place for zero.
        let points = s.points.iter().copied().filter(|p| p.0 > 0.0).collect();
        let s = Series { label: s.label.clone(), color: s.color, points };
        styled(&mut ch, &s, *dashed, 2)?;
    }
    ch.configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()?;
    Ok(())
}

/// A margin row's name on the y axis.
fn row_name(m: &Margin) -> String {
    format!("{} {}", label(m.controller, m.gains), m.stage)
}

/// Table 1's bars in the controller's colour, the tuned ones lighter, both outlined.
fn fill(m: &Margin) -> RGBColor {
    let c = color(m.controller);
    match m.gains {
        Gains::Table1 => c,
        Gains::Tuned => lighter(c),
    }
}

/// Fig. 15: (a) the plant-gain factors each stage holds at, (b) the extra delay it holds with;
/// a stage that fails as it is has a red cross instead of a bar. None without margins.
pub fn margins_figure(rows: &[Margin], path: &Path) -> Result<Option<PathBuf>> {
    if rows.is_empty() {
        return Ok(None);
    }
    let mut svg = String::new();
    {
        let h = 110 + 26 * rows.len() as u32;
        let root = SVGBackend::with_string(&mut svg, (1300, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let (a, b) = root.split_horizontally(780);
        gain_panel(&a, rows)?;
        delay_panel(&b, rows)?;
        root.present()?;
    }
    finish(path, svg).map(Some)
}

/// Row i from the top.
fn row_y(i: usize, n: usize) -> f64 {
    (n - 1 - i) as f64
}

/// The y axis' label of a row centre.
fn row_label(names: &[String], y: f64) -> String {
    let i = y.round();
    if (y - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
        names[names.len() - 1 - i as usize].clone()
    } else {
        String::new()
    }
}

fn note_style(c: RGBColor) -> TextStyle<'static> {
    ("sans-serif", 12).into_font().color(&c).pos(Pos::new(HPos::Left, VPos::Center))
}

/// A bound as found: at the edge of the search it only says the loop held that far.
fn gain_text(v: f64) -> String {
    if v >= GAIN_SPAN {
        format!(">= {GAIN_SPAN}")
    } else if v <= 1.0 / GAIN_SPAN {
        format!("<= 1/{GAIN_SPAN}")
    } else {
        format!("{v:.2}")
    }
}

fn gain_panel(area: &DrawingArea<SVGBackend, Shift>, rows: &[Margin]) -> Result<()> {
    let n = rows.len();
    let names: Vec<String> = rows.iter().map(row_name).collect();
    let fmt = |y: &f64| row_label(&names, *y);
    let mut ch = ChartBuilder::on(area)
        .caption("Fig. 15(a) plant-gain factor k (a1, a2 x k) every reference holds at", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(34)
        .y_label_area_size(170)
        .build_cartesian_2d((0.1..10.0).log_scale(), -0.6..n as f64 - 0.4)?;
    ch.configure_mesh()
        .disable_y_mesh()
        .light_line_style(WHITE)
        .y_labels(n + 1)
        .y_label_formatter(&fmt)
        .x_label_formatter(&log_label)
        .x_desc("k (log; searched 1/8..8)")
        .draw()?;
    gain_set_rules(&mut ch, rows, (0.1, 10.0))?;
    ch.draw_series(LineSeries::new([(1.0, -0.6), (1.0, n as f64 - 0.4)], BLACK.stroke_width(1)))?;
    for (i, m) in rows.iter().enumerate() {
        let y = row_y(i, n);
        if m.gain_down.is_finite() && m.gain_up.is_finite() {
            let c = color(m.controller);
            ch.draw_series([
                Rectangle::new([(m.gain_down, y - 0.32), (m.gain_up, y + 0.32)], fill(m).filled()),
                Rectangle::new([(m.gain_down, y - 0.32), (m.gain_up, y + 0.32)], c.stroke_width(1)),
            ])?;
            let t = format!("{} .. {}", gain_text(m.gain_down), gain_text(m.gain_up));
            ch.draw_series([Text::new(t, (m.gain_up * 1.06, y), note_style(BLACK))])?;
        } else {
            fails_as_is(&mut ch, 1.0, 1.08, y)?;
        }
    }
    Ok(())
}

fn delay_panel(area: &DrawingArea<SVGBackend, Shift>, rows: &[Margin]) -> Result<()> {
    let n = rows.len();
    let names: Vec<String> = rows.iter().map(row_name).collect();
    let fmt = |y: &f64| row_label(&names, *y);
    let top = f64::from(MAX_EXTRA_DELAY) + 3.0;
    let mut ch = ChartBuilder::on(area)
        .caption("Fig. 15(b) extra samples of delay held", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(34)
        .y_label_area_size(170)
        .build_cartesian_2d(-1.0..top, -0.6..n as f64 - 0.4)?;
    ch.configure_mesh()
        .disable_y_mesh()
        .light_line_style(WHITE)
        .y_labels(n + 1)
        .y_label_formatter(&fmt)
        .x_label_formatter(&|x: &f64| format!("{x:.0}"))
        .x_desc(format!("extra delay (samples; searched up to {MAX_EXTRA_DELAY})"))
        .draw()?;
    gain_set_rules(&mut ch, rows, (-1.0, top))?;
    for (i, m) in rows.iter().enumerate() {
        let y = row_y(i, n);
        if m.extra_delay_samples >= 0 {
            let d = m.extra_delay_samples as f64;
            let c = color(m.controller);
            ch.draw_series([
                Rectangle::new([(0.0, y - 0.32), (d, y + 0.32)], fill(m).filled()),
                Rectangle::new([(0.0, y - 0.32), (d, y + 0.32)], c.stroke_width(1)),
            ])?;
            let t = if m.extra_delay_samples >= i64::from(MAX_EXTRA_DELAY) {
                format!(">= {MAX_EXTRA_DELAY}")
            } else {
                m.extra_delay_samples.to_string()
            };
            ch.draw_series([Text::new(t, (d + 0.25, y), note_style(BLACK))])?;
        } else {
            fails_as_is(&mut ch, 0.0, 0.4, y)?;
        }
    }
    Ok(())
}

/// A grey rule where the gain set changes (the rows come gain set by gain set).
fn gain_set_rules<X: Ranged<ValueType = f64>>(
    ch: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<X, RangedCoordf64>>,
    rows: &[Margin],
    (x0, x1): (f64, f64),
) -> Result<()> {
    let n = rows.len();
    for i in (1..n).filter(|&i| rows[i].gains != rows[i - 1].gains) {
        let y = row_y(i, n) + 0.5;
        ch.draw_series(LineSeries::new([(x0, y), (x1, y)], RGBColor(0x99, 0x99, 0x99).stroke_width(1)))?;
    }
    Ok(())
}

/// The mark of a stage that fails before any change: a red cross at `x` and a label at `tx`.
fn fails_as_is<X: Ranged<ValueType = f64>>(
    ch: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<X, RangedCoordf64>>,
    x: f64,
    tx: f64,
    y: f64,
) -> Result<()> {
    let red = RGBColor(0xd6, 0x27, 0x28);
    ch.draw_series([Cross::new((x, y), 6, red.stroke_width(2))])?;
    ch.draw_series([Text::new("fails as is", (tx, y), note_style(red))])?;
    Ok(())
}
