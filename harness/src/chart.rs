//! Plot primitives on plotters' SVG backend (text is SVG text: no fonts needed): line panels,
//! series and their colours, empirical CDFs. Below every figure of the harness (the paper's, the
//! tuner's convergence, a study's CDF), so those layers share them without importing each other.
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

/// Halfway to white.
pub fn lighter(c: RGBColor) -> RGBColor {
    let h = |v: u8| v / 2 + 128;
    RGBColor(h(c.0), h(c.1), h(c.2))
}

/// Min/max decimation to about `bins` columns, so every peak of a long trace stays visible.
pub fn decimate(pts: &[(f64, f64)], bins: usize) -> Vec<(f64, f64)> {
    if pts.len() <= 2 * bins {
        return pts.to_vec();
    }
    let per = pts.len().div_ceil(bins);
    let mut out = Vec::with_capacity(2 * bins + 2);
    for ch in pts.chunks(per) {
        let (mut lo, mut hi) = (0, 0);
        for (i, p) in ch.iter().enumerate() {
            if p.1 < ch[lo].1 {
                lo = i;
            }
            if p.1 > ch[hi].1 {
                hi = i;
            }
        }
        let (a, b) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        out.push(ch[a]);
        if b != a {
            out.push(ch[b]);
        }
    }
    out
}

/// The y range of the series, padded by 5 % (finite values only).
pub fn bounds<'a>(series: impl Iterator<Item = &'a [(f64, f64)]>) -> (f64, f64) {
    let (lo, hi) = series
        .flat_map(|s| s.iter())
        .filter(|p| p.1.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = 0.05 * (hi - lo).max(1e-9);
    (lo - pad, hi + pad)
}

/// A line series with its legend entry.
pub struct Series {
    pub label: String,
    pub color: RGBColor,
    pub points: Vec<(f64, f64)>,
}

/// A colour per series index (the Table 2 colours first).
pub fn palette(k: usize) -> RGBColor {
    const P: [RGBColor; 8] = [
        RGBColor(0x1f, 0x77, 0xb4),
        RGBColor(0xd6, 0x27, 0x28),
        RGBColor(0x2c, 0xa0, 0x2c),
        RGBColor(0x94, 0x67, 0xbd),
        RGBColor(0xff, 0x7f, 0x0e),
        RGBColor(0x8c, 0x56, 0x4b),
        RGBColor(0xe3, 0x77, 0xc2),
        RGBColor(0x7f, 0x7f, 0x7f),
    ];
    P[k % P.len()]
}

/// One panel of lines.
pub fn lines(
    area: &DrawingArea<SVGBackend, Shift>,
    caption: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
) -> Result<()> {
    let (x0, x1) = series
        .iter()
        .flat_map(|s| s.points.iter())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (x0, x1) = if x0 < x1 { (x0, x1) } else { (0.0, 1.0) };
    let (y0, y1) = bounds(series.iter().map(|s| s.points.as_slice()));
    let mut ch = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(34)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    ch.configure_mesh().x_desc(x_desc).y_desc(y_desc).light_line_style(WHITE).draw()?;
    for s in series {
        let c = s.color;
        ch.draw_series(LineSeries::new(decimate(&s.points, 1200), c.stroke_width(1)))?
            .label(s.label.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    if series.len() > 1 {
        ch.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
    }
    Ok(())
}

pub fn finish(path: &Path, svg: String) -> Result<PathBuf> {
    crate::util::write_atomic(path, svg.as_bytes())
        .with_context(|| format!("writing the figure {}", path.display()))?;
    Ok(path.to_path_buf())
}

/// Draw a series with its legend entry: solid for Table 1's gains, dashed for the tuned ones.
pub fn styled<X, Y>(
    ch: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<X, Y>>,
    s: &Series,
    dashed: bool,
    width: u32,
) -> Result<()>
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let st = s.color.stroke_width(width);
    if dashed {
        ch.draw_series(DashedLineSeries::new(s.points.clone(), 6, 4, st))?
            .label(s.label.as_str())
            .legend(move |(x, y)| plotters::element::DashedPathElement::new(vec![(x, y), (x + 20, y)], 6, 4, st));
    } else {
        ch.draw_series(LineSeries::new(s.points.clone(), st))?
            .label(s.label.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], st));
    }
    Ok(())
}

/// One controller's empirical CDF of the RMS as a step curve. Diverged samples count in the total
/// but have no RMS: they are off the right edge (the curve ends below 1) and the legend gives
/// their number.
pub fn cdf_series(label: &str, rms: &[f64], diverged: usize, color: RGBColor) -> Series {
    let mut v: Vec<f64> = rms.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let mut counts: Vec<(f64, u64)> = Vec::new();
    for x in v {
        match counts.last_mut() {
            Some((y, c)) if *y == x => *c += 1,
            _ => counts.push((x, 1)),
        }
    }
    cdf_series_counts(label, &counts, diverged, color)
}

/// The empirical CDF of (value, how many) points in increasing order, the diverged runs off the
/// right edge: a step at each point.
pub fn cdf_series_counts(label: &str, counts: &[(f64, u64)], diverged: usize, color: RGBColor) -> Series {
    let n = (counts.iter().map(|c| c.1).sum::<u64>() + diverged as u64) as f64;
    let mut points = Vec::with_capacity(2 * counts.len());
    let mut below = 0;
    for &(x, c) in counts {
        points.push((x, below as f64 / n));
        below += c;
        points.push((x, below as f64 / n));
    }
    let label = if diverged > 0 { format!("{label} ({diverged} diverged)") } else { label.to_string() };
    Series { label, color, points }
}

/// A log axis' label with as many decimals as its decade needs (0.001, 0.02, 1, 10).
pub fn log_label(v: &f64) -> String {
    let d = (-v.log10().floor()).max(0.0) as usize;
    format!("{v:.d$}")
}
