//! Study figures: grouped bars (RQ1 per class, RQ2/RQ4 per channel), the RQ3 heatmap and
//! example trajectories (true vs predicted xy over the horizon).
use super::{draw_err, ensure_font};
use crate::error::Result;
use plotters::prelude::*;
use std::path::Path;

/// Series colours of every figure (matplotlib's tab10).
pub(crate) const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// `series[s].1[g]` is the bar of series s in group g (NaN = missing).
pub fn grouped_bars(
    path: &Path,
    title: &str,
    ylabel: &str,
    groups: &[String],
    series: &[(String, Vec<f64>)],
) -> Result<()> {
    ensure_font()?;
    let top = series.iter().flat_map(|s| s.1.iter()).filter(|v| v.is_finite()).fold(0.0f64, |a, &b| a.max(b));
    let root = BitMapBackend::new(path, (1200, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let ng = groups.len().max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..ng as f64, 0.0..(top * 1.15).max(1e-9))
        .map_err(draw_err)?;
    let names = groups.to_vec();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(ng * 2 + 1)
        .x_label_formatter(&|x| {
            let i = x.floor() as usize;
            if (x - i as f64 - 0.5).abs() < 0.26 && i < names.len() {
                names[i].clone()
            } else {
                String::new()
            }
        })
        .y_desc(ylabel)
        .draw()
        .map_err(draw_err)?;
    let ns = series.len().max(1) as f64;
    let w = 0.8 / ns;
    for (si, (label, vals)) in series.iter().enumerate() {
        let color = PALETTE[si % PALETTE.len()];
        let bars = vals.iter().enumerate().filter(|(_, v)| v.is_finite()).map(move |(g, &v)| {
            let x0 = g as f64 + 0.1 + si as f64 * w;
            Rectangle::new([(x0, 0.0), (x0 + w * 0.95, v)], color.filled())
        });
        chart
            .draw_series(bars)
            .map_err(draw_err)?
            .label(label.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()
        .map_err(draw_err)?;
    root.present().map_err(draw_err)
}

/// One line per series of (x, y) points, with a legend (the onset k-curve).
pub fn lines(
    path: &Path,
    title: &str,
    (xlabel, ylabel): (&str, &str),
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<()> {
    ensure_font()?;
    let pts = || series.iter().flat_map(|s| s.1.iter()).filter(|p| p.0.is_finite() && p.1.is_finite());
    let (x1, y1) = pts().fold((0.0f64, 0.0f64), |(a, b), p| (a.max(p.0), b.max(p.1)));
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..x1.max(1.0), 0.0..(y1 * 1.1).max(1e-9))
        .map_err(draw_err)?;
    chart.configure_mesh().x_desc(xlabel).y_desc(ylabel).draw().map_err(draw_err)?;
    for (si, (label, v)) in series.iter().enumerate() {
        let color = PALETTE[si % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(v.iter().copied(), color.stroke_width(2)))
            .map_err(draw_err)?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()
        .map_err(draw_err)?;
    root.present().map_err(draw_err)
}

/// `values[r][c]`, annotated; rows listed top to bottom.
pub fn heatmap(
    path: &Path,
    title: &str,
    rows: &[String],
    cols: &[String],
    values: &[Vec<f64>],
    xlabel: &str,
    ylabel: &str,
) -> Result<()> {
    ensure_font()?;
    let root = BitMapBackend::new(path, (900, 760)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let (nr, nc) = (rows.len(), cols.len());
    let (lo, hi) = values.iter().flatten().fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(20)
        .x_label_area_size(60)
        .y_label_area_size(190)
        .build_cartesian_2d(0.0..nc as f64, 0.0..nr as f64)
        .map_err(draw_err)?;
    let (cn, rn) = (cols.to_vec(), rows.to_vec());
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(nc * 2 + 1)
        .y_labels(nr * 2 + 1)
        .x_label_formatter(&|x| label_at(&cn, *x))
        .y_label_formatter(&|y| label_at(&rn, nr as f64 - *y))
        .x_desc(xlabel)
        .y_desc(ylabel)
        .draw()
        .map_err(draw_err)?;
    for (r, row) in values.iter().enumerate() {
        for (c, &v) in row.iter().enumerate() {
            let t = if hi > lo { (v - lo) / (hi - lo) } else { 0.0 };
            let color = RGBColor((255.0 - 200.0 * t) as u8, (255.0 - 150.0 * t) as u8, 255);
            let y0 = (nr - 1 - r) as f64;
            chart
                .draw_series([Rectangle::new([(c as f64, y0), (c as f64 + 1.0, y0 + 1.0)], color.filled())])
                .map_err(draw_err)?;
            chart
                .draw_series([Text::new(format!("{v:.3}"), (c as f64 + 0.35, y0 + 0.55), ("sans-serif", 20))])
                .map_err(draw_err)?;
        }
    }
    root.present().map_err(draw_err)
}

fn label_at(names: &[String], x: f64) -> String {
    let i = x.floor() as usize;
    if (x - i as f64 - 0.5).abs() < 0.26 && i < names.len() {
        names[i].clone()
    } else {
        String::new()
    }
}

/// True path (black) and each model's predicted path, xy relative to the current pose.
pub fn trajectories(
    path: &Path,
    title: &str,
    truth: &[(f64, f64)],
    preds: &[(String, Vec<(f64, f64)>)],
) -> Result<()> {
    ensure_font()?;
    let pts = truth.iter().chain(preds.iter().flat_map(|p| p.1.iter()));
    let (mut x0, mut x1, mut y0, mut y1) =
        (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in pts {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    // Separate x and y ranges: over 0.5 s the lateral drift is centimetres.
    let (sx, sy) = (((x1 - x0) * 0.6).max(0.1), ((y1 - y0) * 0.6).max(0.05));
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let root = BitMapBackend::new(path, (760, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(cx - sx..cx + sx, cy - sy..cy + sy)
        .map_err(draw_err)?;
    chart.configure_mesh().x_desc("ahead (m)").y_desc("left (m)").draw().map_err(draw_err)?;
    chart
        .draw_series(LineSeries::new(truth.iter().cloned(), BLACK.stroke_width(3)))
        .map_err(draw_err)?
        .label("true")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(3)));
    for (i, (label, xy)) in preds.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(xy.iter().cloned(), color.stroke_width(2)))
            .map_err(draw_err)?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart.configure_series_labels().border_style(BLACK).background_style(WHITE).draw().map_err(draw_err)?;
    root.present().map_err(draw_err)
}
