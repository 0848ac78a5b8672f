//! A figure like the paper's Fig. 6: (a) measured and model output, (b) model error; SVG.
use std::path::Path;

use anyhow::{Context, Result};
use plotters::prelude::*;

use super::data::Record;
use super::fit::FitResult;

/// Min/max decimation to about `bins` columns: keeps every peak of a long record visible.
fn decimate(t: &[f64], y: &[f64], bins: usize) -> Vec<(f64, f64)> {
    let n = y.len();
    if n <= 2 * bins {
        return t.iter().copied().zip(y.iter().copied()).collect();
    }
    let per = n.div_ceil(bins);
    let mut out = Vec::with_capacity(2 * bins + 2);
    for chunk in (0..n).step_by(per) {
        let end = (chunk + per).min(n);
        let (mut imin, mut imax) = (chunk, chunk);
        for i in chunk..end {
            if y[i] < y[imin] {
                imin = i;
            }
            if y[i] > y[imax] {
                imax = i;
            }
        }
        let (a, b) = if imin <= imax { (imin, imax) } else { (imax, imin) };
        out.push((t[a], y[a]));
        if b != a {
            out.push((t[b], y[b]));
        }
    }
    out
}

fn bounds(v: &[f64]) -> (f64, f64) {
    let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    let pad = 0.05 * (hi - lo).max(1e-9);
    (lo - pad, hi + pad)
}

/// Write the figure as SVG (text is emitted as SVG text; no fonts are needed to write it).
pub fn write_figure(path: &Path, rec: &Record, fit: &FitResult) -> Result<()> {
    let t: Vec<f64> = (0..rec.len()).map(|k| rec.time(k)).collect();
    let err_nm: Vec<f64> = rec.x.iter().zip(&fit.model_x).map(|(x, m)| 1e3 * (x - m)).collect();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 720)).into_drawing_area();
        root.fill(&WHITE)?;
        let (top, bottom) = root.split_vertically(420);
        let (t0, t1) = (t[0], t[t.len() - 1]);
        let m = &fit.metrics;

        let mut all = rec.x.clone();
        all.extend_from_slice(&fit.model_x);
        let (y0, y1) = bounds(&all);
        let mut ch = ChartBuilder::on(&top)
            .caption("(a) measured output and Duhem model (eq. 7)", ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(t0..t1, y0..y1)?;
        ch.configure_mesh().x_desc("time (s)").y_desc("x (µm)").draw()?;
        ch.draw_series(LineSeries::new(decimate(&t, &rec.x, 1500), BLUE.stroke_width(1)))?
            .label("measured")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
        ch.draw_series(LineSeries::new(decimate(&t, &fit.model_x, 1500), RED.stroke_width(1)))?
            .label("model")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
        ch.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;

        let (e0, e1) = bounds(&err_nm);
        let mut ch = ChartBuilder::on(&bottom)
            .caption(
                format!(
                    "(b) model error: RMS {:.4} µm, MAX {:.3} %, MA {:.4} µm ({} samples)",
                    m.rms_um, m.max_pct, m.ma_um, fit.n_samples
                ),
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(t0..t1, e0..e1)?;
        ch.configure_mesh().x_desc("time (s)").y_desc("error (nm)").draw()?;
        ch.draw_series(LineSeries::new(decimate(&t, &err_nm, 1500), BLACK.stroke_width(1)))?;
        root.present()?;
    }
    crate::util::write_atomic(path, svg.as_bytes()).with_context(|| format!("writing the figure {}", path.display()))
}
