//! Training curves: train loss (per log interval) and validation loss (per epoch)
//! against the optimiser step, log-scaled.
use super::{draw_err, ensure_font};
use crate::error::Result;
use plotters::prelude::*;
use std::path::Path;

pub fn draw(path: &Path, title: &str, train: &[(f64, f64)], val: &[(f64, f64)]) -> Result<()> {
    ensure_font()?;
    let all: Vec<f64> = train.iter().chain(val).map(|p| p.1).filter(|v| v.is_finite() && *v > 0.0).collect();
    if all.is_empty() {
        return Ok(());
    }
    let lo = all.iter().cloned().fold(f64::INFINITY, f64::min) * 0.9;
    let hi = all.iter().cloned().fold(0.0, f64::max) * 1.1;
    let xmax = train.iter().chain(val).map(|p| p.0).fold(1.0, f64::max);
    let root = BitMapBackend::new(path, (900, 550)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..xmax, (lo..hi).log_scale())
        .map_err(draw_err)?;
    chart.configure_mesh().x_desc("optimiser step").y_desc("loss").draw().map_err(draw_err)?;
    let blue = RGBColor(31, 119, 180);
    let orange = RGBColor(255, 127, 14);
    chart
        .draw_series(LineSeries::new(train.iter().cloned(), blue.stroke_width(2)))
        .map_err(draw_err)?
        .label("train")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2)));
    chart
        .draw_series(LineSeries::new(val.iter().cloned(), orange.stroke_width(2)))
        .map_err(draw_err)?
        .label("validation")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], orange.stroke_width(2)));
    chart.draw_series(val.iter().map(|&p| Circle::new(p, 4, orange.filled()))).map_err(draw_err)?;
    chart.configure_series_labels().border_style(BLACK).background_style(WHITE).draw().map_err(draw_err)?;
    root.present().map_err(draw_err)
}
