//! The closed-loop figure: each model's driven path over the reference course.
use super::study_plots::PALETTE;
use super::{draw_err, ensure_font};
use crate::error::Result;
use plotters::prelude::*;
use std::path::Path;

/// Reference (thick grey) and `runs` (label, x-y points), equal scales on both axes.
pub fn driven_paths(
    path: &Path,
    title: &str,
    reference: &[[f64; 2]],
    runs: &[(String, Vec<[f32; 2]>)],
) -> Result<()> {
    ensure_font()?;
    let all = reference
        .iter()
        .copied()
        .chain(runs.iter().flat_map(|r| r.1.iter().map(|p| [p[0] as f64, p[1] as f64])));
    let (mut x0, mut x1, mut y0, mut y1) =
        (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for [x, y] in all {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    let half = ((x1 - x0).max(y1 - y0) * 0.55).max(1.0);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let root = BitMapBackend::new(path, (760, 760)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)
        .map_err(draw_err)?;
    chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").draw().map_err(draw_err)?;
    let grey = RGBColor(190, 190, 190);
    chart
        .draw_series(LineSeries::new(reference.iter().map(|p| (p[0], p[1])), grey.stroke_width(6)))
        .map_err(draw_err)?
        .label("reference")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(6)));
    for (i, (label, xy)) in runs.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(xy.iter().map(|p| (p[0] as f64, p[1] as f64)), c.stroke_width(2)))
            .map_err(draw_err)?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart.configure_series_labels().border_style(BLACK).background_style(WHITE).draw().map_err(draw_err)?;
    root.present().map_err(draw_err)
}
