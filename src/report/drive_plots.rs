//! The closed-loop figure: on the left each model's driven path over the reference course
//! (equal scales, so the geometry is true); on the right its cross-track error against
//! distance driven, which shows where a model drifts, as the table's means
//! cannot. The legend sits on the right panel, clear of the paths.
use super::study_plots::PALETTE;
use super::{draw_err, ensure_font};
use crate::error::Result;
use plotters::prelude::*;
use std::path::Path;

/// One model's episode in the figure.
pub struct DrivenRun {
    pub label: String,
    /// x-y (m), one point per step.
    pub path: Vec<[f32; 2]>,
    /// (distance driven, cross-track error), m, one per step (`Course::cte_along`).
    pub cte: Vec<(f64, f64)>,
}

/// Reference (thick grey) and `runs`, written as one PNG at `path`.
pub fn driven_paths(path: &Path, title: &str, reference: &[[f64; 2]], runs: &[DrivenRun]) -> Result<()> {
    ensure_font()?;
    let all = reference
        .iter()
        .copied()
        .chain(runs.iter().flat_map(|r| r.path.iter().map(|p| [p[0] as f64, p[1] as f64])));
    let (mut x0, mut x1, mut y0, mut y1) =
        (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for [x, y] in all {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    let half = ((x1 - x0).max(y1 - y0) * 0.55).max(1.0);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let root = BitMapBackend::new(path, (1400, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(draw_err)?;
    let (left, right) = root.split_horizontally(700);

    let mut map = ChartBuilder::on(&left)
        .caption("driven paths (equal scales)", ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)
        .map_err(draw_err)?;
    map.configure_mesh().x_desc("x (m)").y_desc("y (m)").draw().map_err(draw_err)?;
    let grey = RGBColor(190, 190, 190);
    map.draw_series(LineSeries::new(reference.iter().map(|p| (p[0], p[1])), grey.stroke_width(6)))
        .map_err(draw_err)?;
    for (i, r) in runs.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        map.draw_series(LineSeries::new(
            r.path.iter().map(|p| (p[0] as f64, p[1] as f64)),
            c.stroke_width(2),
        ))
        .map_err(draw_err)?;
    }

    let s_max = runs.iter().flat_map(|r| r.cte.iter().map(|p| p.0)).fold(1.0, f64::max);
    let e_max =
        runs.iter().flat_map(|r| r.cte.iter().map(|p| p.1)).filter(|e| e.is_finite()).fold(0.1, f64::max);
    let mut errs = ChartBuilder::on(&right)
        .caption("cross-track error over distance driven", ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..s_max, 0.0..e_max * 1.1)
        .map_err(draw_err)?;
    errs.configure_mesh()
        .x_desc("distance driven (m)")
        .y_desc("cross-track error (m)")
        .draw()
        .map_err(draw_err)?;
    errs.draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
        .map_err(draw_err)?
        .label("reference (left)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(6)));
    for (i, r) in runs.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        errs.draw_series(LineSeries::new(r.cte.iter().copied(), c.stroke_width(2)))
            .map_err(draw_err)?
            .label(r.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    errs.configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .border_style(BLACK)
        .background_style(WHITE.mix(0.85))
        .draw()
        .map_err(draw_err)?;
    root.present().map_err(draw_err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_figure_has_the_path_panel_and_the_error_panel() {
        let dir = std::env::temp_dir().join(format!("zlik-drive-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let png = dir.join("drive.png");
        let run = DrivenRun {
            label: "zlik".into(),
            path: vec![[0.0, 0.1], [1.0, 0.3], [2.0, 0.2]],
            cte: vec![(0.0, 0.1), (1.02, 0.3), (2.02, 0.2)],
        };
        driven_paths(&png, "test", &[[0.0, 0.0], [2.0, 0.0]], &[run]).unwrap();
        let bytes = std::fs::read(&png).unwrap();
        let be = |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
        assert_eq!((be(16), be(20)), (1400, 700), "two 700-pixel panels side by side");
        std::fs::remove_dir_all(&dir).ok();
    }
}
